//! View-synthesis geometry against closed forms, and its gradient against finite
//! differences.

use candle_core::{DType, Device, Tensor, Var};
use metriscope_depthnet::geometry::{Camera, pixel_rays, project_to_source, rodrigues};
use metriscope_depthnet::sampler::bilinear_sample;
use nalgebra::{Rotation3, Vector3};

const K: Camera = Camera {
    width: 12,
    height: 8,
    fx: 20.0,
    fy: 21.0,
    cx: 5.5,
    cy: 3.75,
    dist: [0.0; 8],
};

fn v(x: &Tensor) -> Vec<f64> {
    x.flatten_all().expect("f").to_vec1::<f64>().expect("v")
}

#[test]
fn rodrigues_matches_nalgebra() {
    let aa = [[0.1, -0.2, 0.3], [0.0, 0.0, 1e-9], [1.2, 0.4, -0.7]];
    let t = Tensor::new(&aa, &Device::Cpu).expect("t");
    let r = v(&rodrigues(&t).expect("r"));
    for (i, a) in aa.iter().enumerate() {
        let m = Rotation3::new(Vector3::new(a[0], a[1], a[2]));
        for row in 0..3 {
            for col in 0..3 {
                assert!(
                    (r[i * 9 + row * 3 + col] - m[(row, col)]).abs() < 1e-9,
                    "{i} {row} {col}"
                );
            }
        }
    }
}

#[test]
fn projection_is_the_pinhole_model_and_identity_warp_is_identity() {
    let dev = Device::Cpu;
    let (h, w) = (8, 11);
    let rays = pixel_rays(&K, h, w, DType::F64, &dev).expect("rays");
    let depth = (Tensor::rand(0.5f64, 2.0, (1, 1, h, w), &dev).expect("d"))
        .contiguous()
        .expect("c");
    let eye = Tensor::eye(3, DType::F64, &dev)
        .expect("eye")
        .unsqueeze(0)
        .expect("u");
    let zero = Tensor::zeros((1, 3), DType::F64, &dev).expect("z");
    let c = v(&project_to_source(&depth, &K, &rays, &eye, &zero).expect("proj"));
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) * 2;
            assert!((c[i] - x as f64).abs() < 1e-12 && (c[i + 1] - y as f64).abs() < 1e-12);
        }
    }
    // A translation along x of a fronto-parallel plane at depth d shifts by fx·t/d.
    let plane = Tensor::full(2.0f64, (1, 1, h, w), &dev).expect("plane");
    let t = Tensor::new(&[[0.1f64, 0.0, 0.0]], &dev).expect("t");
    let c = v(&project_to_source(&plane, &K, &rays, &eye, &t).expect("proj"));
    assert!((c[0] - (0.0 + K.fx * 0.1 / 2.0)).abs() < 1e-12);
    // Sampling an image at the identity warp gives the image back.
    let img = Tensor::rand(0f64, 1.0, (1, 3, h, w), &dev).expect("img");
    let coords = project_to_source(&depth, &K, &rays, &eye, &zero).expect("proj");
    let back = bilinear_sample(&img, &coords).expect("sample");
    let diff = (back - &img)
        .expect("d")
        .abs()
        .expect("a")
        .max_all()
        .expect("m")
        .to_scalar::<f64>()
        .expect("s");
    assert!(diff < 1e-12, "{diff}");
}

#[test]
fn warp_gradient_reaches_depth_and_pose() {
    let dev = Device::Cpu;
    let (h, w) = (5, 7);
    let rays = pixel_rays(&K, h, w, DType::F64, &dev).expect("rays");
    let d0: Vec<f64> = (0..h * w).map(|i| 1.0 + 0.03 * i as f64).collect();
    let a0 = vec![0.02, -0.01, 0.015];
    let t0 = vec![0.01, 0.02, -0.03];
    let weights = Tensor::rand(-1f64, 1.0, (1, h, w, 2), &dev).expect("w");
    let loss = |d: &Tensor, a: &Tensor, t: &Tensor| -> Tensor {
        let r = rodrigues(a).expect("r");
        let c = project_to_source(d, &K, &rays, &r, t).expect("p");
        (c * &weights).expect("*").sum_all().expect("s")
    };
    let mk = |x: &[f64], s: &[usize]| Tensor::from_vec(x.to_vec(), s, &dev).expect("t");
    let dv = Var::from_tensor(&mk(&d0, &[1, 1, h, w])).expect("v");
    let av = Var::from_tensor(&mk(&a0, &[1, 3])).expect("v");
    let tv = Var::from_tensor(&mk(&t0, &[1, 3])).expect("v");
    let g = loss(dv.as_tensor(), av.as_tensor(), tv.as_tensor())
        .backward()
        .expect("bwd");
    let fd = |which: usize, i: usize| -> f64 {
        let h_ = 1e-6;
        let mut vals = [d0.clone(), a0.clone(), t0.clone()];
        let mut lo = vals.clone();
        vals[which][i] += h_;
        lo[which][i] -= h_;
        let f = |v: &[Vec<f64>; 3]| {
            loss(
                &mk(&v[0], &[1, 1, h, w]),
                &mk(&v[1], &[1, 3]),
                &mk(&v[2], &[1, 3]),
            )
            .to_scalar::<f64>()
            .expect("s")
        };
        (f(&vals) - f(&lo)) / (2.0 * h_)
    };
    for (which, var, n) in [(0, &dv, h * w), (1, &av, 3), (2, &tv, 3)] {
        let grad = v(g.get(var.as_tensor()).expect("grad"));
        for i in 0..n {
            let num = fd(which, i);
            assert!(
                (num - grad[i]).abs() < 1e-5 * (1.0 + num.abs()),
                "input {which} element {i}: {num} vs {}",
                grad[i]
            );
        }
    }
}

/// The tensor projection is the camera model's: random rays through both, plumb_bob and
/// rational_polynomial, in f64 (the same formula in another order: 10⁻⁹ px) and in f32,
/// the training dtype (relative rounding 6·10⁻⁸ on ~10³ px coordinates, amplified by the
/// distortion polynomial's few operations: 10⁻³ px).
#[test]
fn the_tensor_projection_is_the_camera_models() {
    let dev = Device::Cpu;
    let cams = [
        Camera {
            dist: metriscope_camera::plumb_bob([-0.32, 0.11, 0.001, -0.0015, -0.02]),
            ..Camera::pinhole(1280, 1024, 1050.0, 1048.0, 640.3, 511.2)
        },
        Camera {
            dist: [2.1, 1.3, 0.0012, -0.0007, 0.08, 2.35, 1.6, 0.21],
            ..Camera::pinhole(1280, 1024, 980.0, 981.5, 643.1, 508.7)
        },
    ];
    let n = 64;
    let mut xy = Vec::with_capacity(2 * n);
    let mut state = 7u64;
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for _ in 0..n {
        xy.push((next() * 1.2, next() * 0.9));
    }
    for cam in cams {
        for (dtype, tol) in [(DType::F64, 1e-9), (DType::F32, 1e-3)] {
            let rays: Vec<f64> = [
                xy.iter().map(|p| p.0).collect::<Vec<_>>(),
                xy.iter().map(|p| p.1).collect(),
                vec![1.0; n],
            ]
            .concat();
            let rays = Tensor::from_vec(rays, (3, n), &dev)
                .and_then(|t| t.to_dtype(dtype))
                .expect("rays");
            let depth = Tensor::ones((1, 1, 1, n), dtype, &dev).expect("depth");
            let rot = Tensor::eye(3, dtype, &dev)
                .and_then(|t| t.unsqueeze(0))
                .expect("rotation");
            let trans = Tensor::zeros((1, 3), dtype, &dev).expect("translation");
            let px = project_to_source(&depth, &cam, &rays, &rot, &trans)
                .and_then(|t| t.to_dtype(DType::F64))
                .expect("project");
            let px = v(&px);
            for (i, &(x, y)) in xy.iter().enumerate() {
                let (u, w) = cam
                    .project(&nalgebra::Point3::new(x, y, 1.0))
                    .expect("front");
                let (du, dv) = ((px[2 * i] - u).abs(), (px[2 * i + 1] - w).abs());
                assert!(
                    du < tol && dv < tol,
                    "{dtype:?} ray {i}: off by ({du:e}, {dv:e}) px"
                );
            }
        }
    }
}
