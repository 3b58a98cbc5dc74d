//! Network shapes and parameter counts (weights from `VarBuilder::zeros` / a VarMap).

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use metriscope_depthnet::depth_net::{DepthNet, DepthNetConfig, upsample2};

#[test]
fn depth_net_outputs_four_scales_of_sigmoid_disparity() {
    let dev = Device::Cpu;
    let cfg = DepthNetConfig::small();
    let map = VarMap::new();
    let vb = VarBuilder::from_varmap(&map, DType::F32, &dev);
    let net = DepthNet::new(&cfg, vb).expect("net");
    let params: usize = map.all_vars().iter().map(|v| v.elem_count()).sum();
    assert!(
        params < 2_500_000,
        "{params} parameters (≤ 10 MB in f32 is the budget)"
    );
    let x = Tensor::rand(0f32, 1.0, (2, 3, 256, 320), &dev).expect("x");
    let outs = net.forward(&x).expect("forward");
    let dims: Vec<Vec<usize>> = outs.iter().map(|o| o.dims().to_vec()).collect();
    assert_eq!(
        dims,
        vec![
            vec![2, 1, 256, 320],
            vec![2, 1, 128, 160],
            vec![2, 1, 64, 80],
            vec![2, 1, 32, 40]
        ]
    );
    for o in &outs {
        let (lo, hi) = (
            o.min_all().expect("min").to_scalar::<f32>().expect("s"),
            o.max_all().expect("max").to_scalar::<f32>().expect("s"),
        );
        assert!(lo >= 0.0 && hi <= 1.0);
    }
    // A size that is not a multiple of 64 is refused with the reason.
    let bad = Tensor::zeros((1, 3, 250, 320), DType::F32, &dev).expect("bad");
    let err = net.forward(&bad).expect_err("accepted");
    assert!(err.to_string().contains("multiple of 64"), "{err}");
    // Gradients reach every parameter.
    let loss = outs
        .iter()
        .map(|o| o.mean_all().expect("m"))
        .reduce(|a, b| (a + b).expect("+"))
        .expect("loss");
    let grads = loss.backward().expect("backward");
    for v in map.all_vars() {
        assert!(grads.get(&v).is_some(), "a parameter gets no gradient");
    }
}

#[test]
fn upsample2_is_nearest_and_its_gradient_sums() {
    let dev = Device::Cpu;
    let x = candle_core::Var::from_tensor(
        &Tensor::new(&[[[[1f64, 2.0], [3.0, 4.0]]]], &dev).expect("x"),
    )
    .expect("var");
    let y = upsample2(x.as_tensor()).expect("up");
    assert_eq!(
        y.flatten_all().expect("f").to_vec1::<f64>().expect("v"),
        vec![
            1.0, 1.0, 2.0, 2.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0, 4.0, 3.0, 3.0, 4.0, 4.0
        ]
    );
    // The input has a second consumer: the gradient of both must add up (4 + 1 each).
    let loss = (y.sum_all().expect("s") + x.as_tensor().sum_all().expect("s")).expect("+");
    let g = loss.backward().expect("backward");
    let gx = g
        .get(x.as_tensor())
        .expect("grad")
        .flatten_all()
        .expect("f")
        .to_vec1::<f64>()
        .expect("v");
    assert_eq!(gx, vec![5.0; 4]);
}

#[test]
fn pose_net_outputs_small_motions_with_gradients() {
    use metriscope_depthnet::pose_net::{PoseNet, PoseNetConfig};
    let dev = Device::Cpu;
    let map = VarMap::new();
    let net = PoseNet::new(
        &PoseNetConfig::small(),
        VarBuilder::from_varmap(&map, DType::F32, &dev),
    )
    .expect("net");
    let a = Tensor::rand(0f32, 1.0, (2, 3, 128, 192), &dev).expect("a");
    let b = Tensor::rand(0f32, 1.0, (2, 3, 128, 192), &dev).expect("b");
    let odd = Tensor::rand(0f32, 1.0, (2, 3, 128, 160), &dev).expect("odd");
    let err = net.forward(&odd, &odd).expect_err("160 wide accepted");
    assert!(err.to_string().contains("multiple of 64"), "{err}");
    let (aa, t) = net.forward(&a, &b).expect("forward");
    assert_eq!(aa.dims(), &[2, 3]);
    assert_eq!(t.dims(), &[2, 3]);
    // Scaled by 0.01: motions start small.
    let m = aa
        .abs()
        .expect("a")
        .max_all()
        .expect("m")
        .to_scalar::<f32>()
        .expect("s");
    assert!(m < 0.1, "{m}");
    let loss = (aa.sum_all().expect("s") + t.sum_all().expect("s")).expect("+");
    let g = loss.backward().expect("backward");
    assert!(map.all_vars().iter().all(|v| g.get(v).is_some()));
}
