//! The tracker on simulated sequences (rendered here by the simulator, whose ground truth
//! the tracker never sees) with ground-truth depth multiplied by an arbitrary k: after
//! Sim(3) alignment the trajectory's ATE is ≤ 1 % of the path length, the recovered
//! translation scale is 1/k, and broken input is reported as a failure, not a pose.

use metriscope_eval::poses::{Alignment, evaluate};
use metriscope_sim::{Scenario, SimConfig, SimFrame, Simulation};
use nalgebra::Isometry3;
use rgbd_tracker::{Camera, Frame, KeyframePolicy, Odometry, TrackError, Tracker};

fn render(scenario: Scenario, seed: u64, n: usize) -> (Camera, Vec<SimFrame>) {
    let mut sim = Simulation::new(SimConfig {
        scenario,
        seed,
        frames: n,
        ..SimConfig::default()
    })
    .expect("sim");
    let cam = *sim.camera();
    (cam, (0..n).map(|i| sim.render(i)).collect())
}

/// Tracks the sequence with depth × k (keyframe odometry); returns camera poses (first =
/// identity).
fn track(cam: &Camera, frames: &[SimFrame], k: f32) -> Vec<Isometry3<f64>> {
    let mut odo = Odometry::new(Tracker::default(), KeyframePolicy::default());
    let mut worst = (0f64, 0f64);
    let poses = frames
        .iter()
        .map(|f| {
            let d: Vec<f32> = f.depth.iter().map(|v| v * k).collect();
            let frame = Frame::new(cam, &f.rgb, &d, odo.tracker.cfg.levels).expect("frame");
            let (pose, m) = odo.push(frame).expect("track");
            if let Some(m) = m {
                worst.0 = worst.0.max(m.geometric_sigma);
                worst.1 = worst.1.max(m.photometric_sigma);
            }
            pose
        })
        .collect();
    eprintln!(
        "largest residual spreads: geometric {:.5}, photometric {:.4}",
        worst.0, worst.1
    );
    poses
}

#[test]
fn trajectory_in_scaled_depth_matches_ground_truth() {
    for (scenario, seed, k) in [(Scenario::Folds, 42, 0.02f32), (Scenario::Abdomen, 41, 7.3)] {
        let (cam, frames) = render(scenario, seed, 60);
        let est = track(&cam, &frames, k);
        // Ground truth relative to the first camera.
        let first = frames[0].camera_pose.inverse();
        let gt: Vec<Isometry3<f64>> = frames.iter().map(|f| first * f.camera_pose).collect();
        let (e, sim) = evaluate(&est, &gt, Alignment::Sim3).expect("evaluate");
        let rel = e.ate_rmse_m / e.path_length_m;
        eprintln!(
            "{scenario:?} k={k}: path {:.2} mm, ATE {:.4} mm = {:.2} %, scale {:.5} (1/k = {:.5})",
            e.path_length_m * 1e3,
            e.ate_rmse_m * 1e3,
            rel * 100.0,
            sim.scale,
            1.0 / k
        );
        assert!(e.path_length_m > 5e-3, "the scope hardly moved");
        assert!(rel <= 0.01, "ATE {:.2} % of the path", rel * 100.0);
        assert!(
            (sim.scale * f64::from(k) - 1.0).abs() < 0.02,
            "scale {} vs 1/k {}",
            sim.scale,
            1.0 / k
        );
    }
}

#[test]
fn failures_are_reported_not_returned_as_poses() {
    let (cam, frames) = render(Scenario::Folds, 43, 2);
    let tracker = Tracker::default();
    let good = Frame::new(&cam, &frames[0].rgb, &frames[0].depth, 3).expect("frame");
    // Another scene entirely: the images do not overlap consistently.
    let (_, other) = render(Scenario::Cavity, 99, 1);
    let wrong = Frame::new(&cam, &other[0].rgb, &other[0].depth, 3).expect("frame");
    match tracker.track(&good, &wrong, &Isometry3::identity()) {
        Err(TrackError::Failed(why)) => eprintln!("unrelated frames: {why}"),
        Err(e) => panic!("unexpected {e}"),
        Ok(m) => panic!(
            "unrelated frames tracked: σ_geo {} σ_photo {} {m:?}",
            m.geometric_sigma, m.photometric_sigma
        ),
    }
    // A black frame (lens covered) has no photometric information and matches nothing.
    let black = vec![0u8; frames[1].rgb.len()];
    let blank = Frame::new(&cam, &black, &frames[1].depth, 3).expect("frame");
    assert!(
        tracker
            .track(&good, &blank, &Isometry3::identity())
            .is_err()
    );
    // Bad input is an input error naming what was wrong.
    let e = Frame::new(&cam, &frames[0].rgb[1..], &frames[0].depth, 3).expect_err("size");
    assert!(e.to_string().contains("image has"), "{e}");
    let nan = vec![f32::NAN; frames[0].depth.len()];
    let e = Frame::new(&cam, &frames[0].rgb, &nan, 3).expect_err("nan");
    assert!(e.to_string().contains("valid"), "{e}");
    let bad = Camera {
        fx: f64::NAN,
        ..cam
    };
    assert!(Frame::new(&bad, &frames[0].rgb, &frames[0].depth, 3).is_err());
}

/// Depth whose scale drifts through the sequence (as a monocular network's does with the
/// view): the motion over the last frames must come out in the *current* frame's depth
/// unit, because that is the depth DDSO's scale is applied to. In keyframe units it lags
/// by the drift since the keyframe: the pooled ratio below came out 0.944 that way.
#[test]
fn trajectory_follows_a_drifting_depth_scale() {
    let n = 60;
    let (cam, frames) = render(Scenario::Abdomen, 41, n);
    let k = 2.0f64;
    // 1 % more per frame: 1.0 at the first frame, 1.59 at the last.
    let drift = |i: usize| 1.0 + 0.01 * i as f64;
    let mut odo = Odometry::new(Tracker::default(), KeyframePolicy::default());
    let poses: Vec<Isometry3<f64>> = frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let d: Vec<f32> = f.depth.iter().map(|v| v * (k * drift(i)) as f32).collect();
            let frame = Frame::new(&cam, &f.rgb, &d, 3).expect("frame");
            odo.push(frame).expect("track").0
        })
        .collect();
    // Over each 10-frame span, the tracked length in metres (depth units / the depth
    // factor at the span's middle) against the true length, pooled over the sequence.
    let span = 10;
    let (mut tracked, mut truth) = (0.0, 0.0);
    for i in span..n {
        let t = (poses[i - span].inverse() * poses[i])
            .translation
            .vector
            .norm();
        let g = (frames[i - span].camera_pose.inverse() * frames[i].camera_pose)
            .translation
            .vector
            .norm();
        tracked += t / (k * drift(i - span / 2));
        truth += g;
    }
    let ratio = tracked / truth;
    eprintln!("drifting depth scale: tracked / true length {ratio:.4}");
    assert!((ratio - 1.0).abs() < 0.02, "ratio {ratio}");
}
