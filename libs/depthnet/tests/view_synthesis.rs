//! View synthesis on the simulator's ground truth: warping a source frame into the
//! target with the true depth, the true relative pose and the true (distorted) camera
//! must reproduce the target far better than no warp, the inverse motion or a camera
//! model without distortion. This pins every convention the training loss relies on
//! (direction of the transform, pixel centres, distortion) to data the depth code did
//! not produce.

use candle_core::{DType, Device, Tensor};
use metriscope_depthnet::geometry::{pixel_rays, project_to_source};
use metriscope_depthnet::losses::photometric;
use metriscope_depthnet::sampler::bilinear_sample;
use metriscope_sim::{Camera, Scenario, SimConfig, SimFrame, Simulation, Style};
use nalgebra::Isometry3;

const W: usize = 320;
const H: usize = 256;

fn planes(rgb: &[u8]) -> Tensor {
    let mut p = vec![0f32; 3 * W * H];
    for i in 0..W * H {
        for c in 0..3 {
            p[c * W * H + i] = f32::from(rgb[3 * i + c]) / 255.0;
        }
    }
    Tensor::from_vec(p, (1, 3, H, W), &Device::Cpu).expect("tensor")
}

/// Median photometric error over pixels with ground truth whose warp lands inside the
/// source image.
fn warp_error(target: &SimFrame, source: &SimFrame, k: &Camera, motion: &Isometry3<f64>) -> f64 {
    let dev = Device::Cpu;
    let depth: Vec<f32> = target
        .depth
        .iter()
        .map(|&d| if d.is_finite() { d } else { 1.0 })
        .collect();
    let depth = Tensor::from_vec(depth, (1, 1, H, W), &dev).expect("depth");
    let rays = pixel_rays(k, H, W, DType::F32, &dev).expect("rays");
    let r = motion.rotation.to_rotation_matrix();
    let r: Vec<f32> = (0..9).map(|i| r[(i / 3, i % 3)] as f32).collect();
    let r = Tensor::from_vec(r, (1, 3, 3), &dev).expect("r");
    let t = motion.translation.vector.map(|v| v as f32);
    let t = Tensor::from_vec(t.as_slice().to_vec(), (1, 3), &dev).expect("t");
    let coords = project_to_source(&depth, k, &rays, &r, &t).expect("project");
    let warped = bilinear_sample(&planes(&source.rgb), &coords).expect("sample");
    let err = photometric(&warped, &planes(&target.rgb))
        .expect("photometric")
        .flatten_all()
        .expect("flat")
        .to_vec1::<f32>()
        .expect("err");
    let uv = coords
        .flatten_all()
        .expect("flat")
        .to_vec1::<f32>()
        .expect("uv");
    let mut kept: Vec<f64> = (0..W * H)
        .filter(|&i| {
            let (u, v) = (uv[2 * i], uv[2 * i + 1]);
            target.depth[i].is_finite()
                && (2.0..(W - 3) as f32).contains(&u)
                && (2.0..(H - 3) as f32).contains(&v)
        })
        .map(|i| f64::from(err[i]))
        .collect();
    assert!(kept.len() > W * H / 2, "only {} pixels overlap", kept.len());
    kept.sort_by(f64::total_cmp);
    kept[kept.len() / 2]
}

#[test]
fn true_depth_and_motion_reproduce_the_target() {
    let mut sim = Simulation::new(SimConfig {
        scenario: Scenario::Folds,
        seed: 5,
        frames: 40,
        width: W as u32,
        height: H as u32,
        ..SimConfig::default()
    })
    .expect("sim");
    let c = *sim.camera();
    let k = c;
    assert!(
        c.dist[0].abs() > 0.02,
        "the test needs visible distortion: {:?}",
        c.dist
    );
    let frames: Vec<SimFrame> = (0..40).map(|i| sim.render(i)).collect();
    // The pair (t, t + 6) with the largest camera translation.
    let (t, s) = (0..34)
        .map(|i| (i, i + 6))
        .max_by(|a, b| {
            let d = |(i, j): (usize, usize)| {
                (frames[i].camera_pose.translation.vector
                    - frames[j].camera_pose.translation.vector)
                    .norm()
            };
            d(*a).total_cmp(&d(*b))
        })
        .expect("pair");
    let (target, source) = (&frames[t], &frames[s]);
    // Target-camera points into the source camera.
    let motion = source.camera_pose.inverse() * target.camera_pose;
    let moved = motion.translation.vector.norm();
    assert!(moved > 1e-3, "camera moved only {moved} m");
    let true_warp = warp_error(target, source, &k, &motion);
    let no_warp = warp_error(target, source, &k, &Isometry3::identity());
    let inverse = warp_error(target, source, &k, &motion.inverse());
    let pinhole = warp_error(
        target,
        source,
        &Camera {
            dist: [0.0; 8],
            ..k
        },
        &motion,
    );
    eprintln!(
        "moved {:.2} mm: true {true_warp:.4}, none {no_warp:.4}, inverse {inverse:.4}, \
         pinhole {pinhole:.4}",
        moved * 1e3
    );
    assert!(
        true_warp < 0.5 * no_warp,
        "{true_warp} vs no warp {no_warp}"
    );
    assert!(
        true_warp < 0.5 * inverse,
        "{true_warp} vs inverse {inverse}"
    );
    assert!(true_warp < pinhole, "{true_warp} vs pinhole {pinhole}");
}

/// The photometric error of warping with the true depth and with a constant one at the
/// true median, both with the true motion, at strides 1, 4 and 16 frames (mean over
/// snippets); returns the constant depth's excess at each stride.
fn depth_structure_gaps(scenario: Scenario, style: Style, seed: u64) -> Vec<f64> {
    let n = 120;
    let mut sim = Simulation::new(SimConfig {
        scenario,
        style,
        seed,
        frames: n,
        width: W as u32,
        height: H as u32,
        ..SimConfig::default()
    })
    .expect("sim");
    let c = *sim.camera();
    let k = c;
    let frames: Vec<SimFrame> = (0..n).map(|i| sim.render(i)).collect();
    let mut gaps = Vec::new();
    for stride in [1usize, 4, 16] {
        let (mut true_sum, mut flat_sum, mut count) = (0.0, 0.0, 0.0);
        for t in (0..n - stride).step_by(20) {
            let (target, source) = (&frames[t], &frames[t + stride]);
            let motion = source.camera_pose.inverse() * target.camera_pose;
            let mut d: Vec<f32> = target
                .depth
                .iter()
                .copied()
                .filter(|v| v.is_finite())
                .collect();
            d.sort_by(f32::total_cmp);
            let med = d[d.len() / 2];
            let mut flat = target.clone();
            for v in flat.depth.iter_mut().filter(|v| v.is_finite()) {
                *v = med;
            }
            true_sum += warp_error(target, source, &k, &motion);
            flat_sum += warp_error(&flat, source, &k, &motion);
            count += 1.0;
        }
        let (tw, fw) = (true_sum / count, flat_sum / count);
        eprintln!(
            "{scenario:?} {style:?} {seed}, stride {stride:2}: photometric error with true depth \
             {tw:.4}, constant depth {fw:.4} (+{:.2} %)",
            (fw / tw - 1.0) * 100.0
        );
        gaps.push(fw / tw - 1.0);
    }
    gaps
}

/// What view synthesis can learn from at the training size, 320×256 (ADR 0005, README):
/// with the true motion, how much worse a constant depth at the true median explains the
/// source than the true depth. With noise added at the output size (`mottled`) the
/// structure signal is about one per cent of the error; noise added at the native
/// 1280×1024 and averaged down, as on real footage (`glossy`, `fatty`), leaves more of
/// it. `cargo test -p metriscope_depthnet --test view_synthesis -- --nocapture` prints it.
#[test]
fn depth_structure_signal_grows_with_parallax_and_without_output_size_noise() {
    let mottled = depth_structure_gaps(Scenario::Abdomen, Style::Mottled, 31);
    let fatty = depth_structure_gaps(Scenario::Abdomen, Style::Fatty, 31);
    let wall = depth_structure_gaps(Scenario::Wall, Style::Fatty, 31);
    for g in [&mottled, &fatty, &wall] {
        assert!(g[0] < g[2], "no more signal with more parallax: {g:?}");
    }
    assert!(
        mottled[0].abs() < 0.01,
        "mottled stride 1 gap {}",
        mottled[0]
    );
    assert!(
        mottled[2] > 0.005 && mottled[2] < 0.05,
        "mottled stride 16 gap {}",
        mottled[2]
    );
    assert!(
        fatty[2] > mottled[2],
        "fatty {fatty:?}, mottled {mottled:?}"
    );
}
