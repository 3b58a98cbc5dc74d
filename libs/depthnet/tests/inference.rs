//! Inference path: the forward-only convolution equals candle's `conv2d`; exported
//! weights load back (architecture from the shapes) and predict exactly what the trainer's
//! network predicts; bad weight files are clear errors.

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Conv2dConfig, VarBuilder, VarMap};
use metriscope_depthnet::depth_net::DepthNetConfig;
use metriscope_depthnet::inference::{DepthEstimator, InferenceError, export_depth_weights};
use metriscope_depthnet::layers::conv3x3_forward;
use metriscope_depthnet::pose_net::PoseNetConfig;
use metriscope_depthnet::train::{TrainConfig, Trainer};

#[test]
fn forward_only_convolution_equals_candle_conv2d() {
    let dev = Device::Cpu;
    for (stride, (h, w)) in [(1, (6, 10)), (2, (6, 10)), (2, (7, 9)), (1, (1, 1))] {
        let map = VarMap::new();
        let vb = VarBuilder::from_varmap(&map, DType::F32, &dev);
        let conv = candle_nn::conv2d(
            5,
            4,
            3,
            Conv2dConfig {
                padding: 1,
                stride,
                ..Default::default()
            },
            vb,
        )
        .expect("conv");
        let x = Tensor::randn(0f32, 1.0, (2, 5, h, w), &dev).expect("x");
        let want = conv.forward(&x).expect("candle");
        let got = conv3x3_forward(&x, conv.weight(), conv.bias(), stride).expect("ours");
        assert_eq!(got.dims(), want.dims(), "stride {stride} {h}x{w}");
        let err = (got - &want)
            .expect("sub")
            .abs()
            .expect("abs")
            .max_all()
            .expect("max")
            .to_scalar::<f32>()
            .expect("scalar");
        let scale = want
            .abs()
            .expect("abs")
            .max_all()
            .expect("max")
            .to_scalar::<f32>()
            .expect("scalar");
        assert!(
            err <= 1e-5 * scale.max(1.0),
            "stride {stride} {h}x{w}: {err}"
        );
    }
}

#[test]
fn exported_weights_predict_what_the_trainer_predicts() {
    let (w, h) = (128, 64);
    for arch in [DepthNetConfig::fast(), DepthNetConfig::small()] {
        let cfg = TrainConfig {
            width: w,
            height: h,
            seed: 4,
            ..TrainConfig::default()
        };
        let trainer = Trainer::new(cfg.clone(), &arch, &PoseNetConfig::small()).expect("trainer");
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("depth.safetensors");
        export_depth_weights(&trainer.varmap, &path, w, h, cfg.min_depth, cfg.max_depth)
            .expect("export");
        let est = DepthEstimator::load(&path, None).expect("load");
        assert_eq!(est.config(), &arch);
        assert_eq!((est.width, est.height), (w, h));
        let rgb: Vec<u8> = (0..3 * w * h).map(|i| ((i * 37) % 251) as u8).collect();
        let disp = trainer.predict_disparity(&rgb).expect("trainer");
        let (lo, hi) = (1.0 / cfg.max_depth, 1.0 / cfg.min_depth);
        let got = est.predict(&rgb, w, h).expect("predict");
        for (i, (&s, &d)) in disp.iter().zip(&got).enumerate() {
            let want = 1.0 / (lo + (hi - lo) * f64::from(s));
            assert!(
                (f64::from(d) - want).abs() <= 1e-4 * want,
                "pixel {i}: {d} vs {want}"
            );
        }
        // Any frame size: resized in, and the depth comes back at the frame's size.
        let big: Vec<u8> = (0..3 * 200 * 90).map(|i| (i % 256) as u8).collect();
        assert_eq!(est.predict(&big, 200, 90).expect("resized").len(), 200 * 90);
        assert!(matches!(
            est.predict(&big[1..], 200, 90),
            Err(InferenceError::FrameSize { .. })
        ));
    }
}

#[test]
fn bad_weight_files_are_named_errors() {
    let dir = tempfile::tempdir().expect("tmp");
    let missing = dir.path().join("missing.safetensors");
    let e = DepthEstimator::load(&missing, None).expect_err("missing");
    assert!(e.to_string().contains("missing.safetensors"), "{e}");

    let garbage = dir.path().join("garbage.safetensors");
    std::fs::write(&garbage, b"\x08\0\0\0\0\0\0\0{}garbage").expect("write");
    let e = DepthEstimator::load(&garbage, None).expect_err("garbage");
    assert!(e.to_string().contains("garbage.safetensors"), "{e}");

    // Another model's file: no DepthNet tensors.
    let other = dir.path().join("other.safetensors");
    let t = std::collections::HashMap::from([(
        "encoder.conv.weight".to_owned(),
        Tensor::zeros((2, 2), DType::F32, &Device::Cpu).expect("t"),
    )]);
    candle_core::safetensors::save(&t, &other).expect("save");
    let e = DepthEstimator::load(&other, None).expect_err("other");
    assert!(e.to_string().contains("depth.encoder.0.a.weight"), "{e}");

    // A checkpoint without a stored size needs one; a wrong size is refused.
    let trainer = Trainer::new(
        TrainConfig {
            width: 64,
            height: 64,
            ..TrainConfig::default()
        },
        &DepthNetConfig::fast(),
        &PoseNetConfig::small(),
    )
    .expect("trainer");
    let ckpt = dir.path().join("ckpt.safetensors");
    trainer.save(&ckpt).expect("save");
    let e = DepthEstimator::load(&ckpt, None).expect_err("no size");
    assert!(e.to_string().contains("input size"), "{e}");
    let e = DepthEstimator::load(&ckpt, Some((96, 64))).expect_err("bad size");
    assert!(e.to_string().contains("multiple of 64"), "{e}");
    let est = DepthEstimator::load(&ckpt, Some((128, 64))).expect("checkpoint with a size");
    assert_eq!((est.width, est.height), (128, 64));
}
