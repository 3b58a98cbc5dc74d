//! DDSO on simulated sequences: the tracker runs on ground-truth depth multiplied by an
//! arbitrary k, the kinematics are the simulator's joint states (encoder noise, 10 ms
//! latency) through forward kinematics, and the filtered scale must come out within 2 %
//! of 1/k (online and offline); delaying the kinematics by 40 ms must be recovered by the
//! time-offset estimate to within one frame.

mod common;

use ddso_scale::{
    DdsoConfig, OnlineFilter, PoseHistory, StampedPose, estimate_time_offset, offline, pair_ratios,
};
use metriscope_sim::{Scenario, SimConfig, Simulation};
use rgbd_tracker::{Frame, KeyframePolicy, Odometry, Tracker};

struct Sequence {
    tracked: Vec<StampedPose>,
    kinematics: Vec<StampedPose>,
    fps: f64,
}

/// Tracks `frames` frames with depth × k; kinematics delayed by `delay_ns`.
fn sequence(scenario: Scenario, seed: u64, frames: usize, k: f32, delay_ns: i64) -> Sequence {
    let cfg = SimConfig {
        scenario,
        seed,
        frames,
        ..SimConfig::default()
    };
    let fps = cfg.fps;
    let mut sim = Simulation::new(cfg).expect("sim");
    let cam = common::tracker_camera(sim.camera());
    let mut odo = Odometry::new(Tracker::default(), KeyframePolicy::default());
    let mut tracked = Vec::new();
    for i in 0..frames {
        let f = sim.render(i);
        let d: Vec<f32> = f.depth.iter().map(|v| v * k).collect();
        let frame = Frame::new(&cam, &f.rgb, &d, 3).expect("frame");
        let (pose, _) = odo.push(frame).expect("track");
        tracked.push(StampedPose {
            stamp_ns: f.stamp_ns,
            pose,
        });
    }
    let kinematics = sim
        .joint_samples()
        .iter()
        .map(|j| StampedPose {
            stamp_ns: j.stamp_ns + delay_ns,
            pose: sim.arm.camera_pose(&j.positions),
        })
        .collect();
    Sequence {
        tracked,
        kinematics,
        fps,
    }
}

fn history(poses: &[StampedPose]) -> PoseHistory {
    let mut h = PoseHistory::new(poses.len());
    for p in poses {
        h.push(*p).expect("in order");
    }
    h
}

#[test]
fn filtered_scale_is_one_over_k_and_the_delay_is_recovered() {
    let k = 3.7f32;
    let want = 1.0 / f64::from(k);
    let cfg = DdsoConfig::default();
    for (scenario, seed) in [(Scenario::Abdomen, 61), (Scenario::Folds, 62)] {
        let seq = sequence(scenario, seed, 150, k, 0);
        let kin = history(&seq.kinematics);
        // The simulator stamps joint states 10 ms after they were measured.
        let pairs = pair_ratios(&seq.tracked, &kin, 10_000_000, &cfg);
        assert!(pairs.len() > 100, "{} pairs", pairs.len());
        let raw: Vec<f64> = pairs.iter().filter_map(|p| p.ratio(&cfg)).collect();
        let consecutive = DdsoConfig {
            max_span: 1,
            min_translation_m: 1e-5,
            ..cfg.clone()
        };
        let paper: Vec<f64> = pair_ratios(&seq.tracked, &kin, 10_000_000, &consecutive)
            .iter()
            .filter_map(|p| p.ratio(&consecutive))
            .collect();
        let off = offline(&pairs, &cfg).expect("offline");
        let mut on = OnlineFilter::new(cfg.clone()).expect("online");
        let online: Vec<_> = pairs.iter().map(|p| on.push(p)).collect();
        let worst = |v: &[ddso_scale::Estimate]| {
            v.iter()
                .filter(|e| e.valid)
                .map(|e| (e.scale / want - 1.0).abs())
                .fold(0.0f64, f64::max)
        };
        let gm = |r: &[f64]| (r.iter().map(|x| x.ln()).sum::<f64>() / r.len() as f64).exp();
        eprintln!(
            "{scenario:?}: {} ratios; geometric mean / (1/k): baseline {:.4}, consecutive pairs (paper) {:.4}; \
             worst valid estimate off by {:.2} % offline, {:.2} % online",
            raw.len(),
            gm(&raw) / want,
            gm(&paper) / want,
            worst(&off) * 100.0,
            worst(&online) * 100.0
        );
        assert!(off.iter().filter(|e| e.valid).count() > 100);
        assert!(online.iter().filter(|e| e.valid).count() > 100);
        assert!(
            worst(&off) <= 0.02,
            "offline scale off by {:.2} %",
            worst(&off) * 100.0
        );
        assert!(
            worst(&online) <= 0.02,
            "online scale off by {:.2} %",
            worst(&online) * 100.0
        );
        assert!(
            online
                .iter()
                .all(|e| e.confidence >= 0.0 && e.confidence <= 1.0)
        );

        // The same sequence with the kinematics 40 ms late: 10 + 40 ms in all.
        let late: Vec<StampedPose> = seq
            .kinematics
            .iter()
            .map(|p| StampedPose {
                stamp_ns: p.stamp_ns + 40_000_000,
                ..*p
            })
            .collect();
        let (found, corr) =
            estimate_time_offset(&seq.tracked, &history(&late), 200_000_000, 1_000_000)
                .expect("offset");
        let frame_ns = 1e9 / seq.fps;
        eprintln!(
            "{scenario:?}: time offset found {:.1} ms (true 50 ms, correlation {corr:.3})",
            found as f64 / 1e6
        );
        assert!(
            ((found - 50_000_000) as f64).abs() <= frame_ns,
            "offset {found} ns"
        );
    }
}

#[test]
fn a_still_scope_holds_the_estimate_and_marks_it() {
    let cfg = DdsoConfig::default();
    let mut f = OnlineFilter::new(cfg.clone()).expect("filter");
    let mut last = None;
    for i in 0..20 {
        let e = f.push(&ddso_scale::PairRatio {
            stamp_ns: i,
            span: 1,
            kinematic: 2e-3,
            image: 2e-3 / (0.5 + 0.001 * (i % 3) as f64),
        });
        last = Some(e);
    }
    let held = last.expect("estimates");
    assert!(held.valid && (held.scale - 0.501).abs() < 0.002, "{held:?}");
    // Still: tiny kinematic motion (and a wild image ratio that must not count).
    let e = f.push(&ddso_scale::PairRatio {
        stamp_ns: 100,
        span: 25,
        kinematic: 1e-5,
        image: 1.0,
    });
    assert!(e.raw_ratio.is_nan());
    assert_eq!(
        (e.scale, e.valid, e.window),
        (held.scale, held.valid, held.window)
    );
    assert_eq!(e.stamp_ns, 100);
    // One outlier among consistent ratios is rejected in the log domain.
    let e = f.push(&ddso_scale::PairRatio {
        stamp_ns: 101,
        span: 1,
        kinematic: 2e-3,
        image: 2e-3 / 50.0,
    });
    assert!((e.scale - 0.501).abs() < 0.002, "{e:?}");
    assert_eq!(e.raw_ratio, 50.0);
    // Bad settings are refused.
    assert!(OnlineFilter::new(DdsoConfig { window: 1, ..cfg }).is_err());
}

#[test]
fn interpolation_is_se3_and_refuses_bad_input() {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    let mut h = PoseHistory::new(10);
    let a = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.0),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.0)),
    );
    let b = Isometry3::from_parts(
        Translation3::new(1.0, 2.0, 0.0),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 1.0)),
    );
    h.push(StampedPose {
        stamp_ns: 0,
        pose: a,
    })
    .expect("a");
    h.push(StampedPose {
        stamp_ns: 100,
        pose: b,
    })
    .expect("b");
    let m = h.at(25).expect("inside");
    assert!((m.translation.vector - Vector3::new(0.25, 0.5, 0.0)).norm() < 1e-12);
    assert!((m.rotation.angle() - 0.25).abs() < 1e-12);
    assert!(h.at(101).is_none() && h.at(-1).is_none());
    assert!(
        h.push(StampedPose {
            stamp_ns: 50,
            pose: a
        })
        .is_err()
    );
    let mut nan = a;
    nan.translation.vector.x = f64::NAN;
    assert!(
        h.push(StampedPose {
            stamp_ns: 200,
            pose: nan
        })
        .is_err()
    );
}
