//! The DDSO filter's own properties, on synthetic pairs and pose streams: a still scope
//! holds the estimate, zero-mean kinematic noise does not bias the energy ratio, SE(3)
//! interpolation and its refusals, the jitter measured from the stream, the offset
//! smoothing. (The filter on simulated sequences with the tracker in the loop is in the
//! workspace's pipeline tests, `tests/pipeline`.)

use ddso_scale::{
    DdsoConfig, OnlineFilter, PairMotion, PoseHistory, StampedPose, paper_ratio_of_norms,
};

fn pair(stamp_ns: i64, kinematic: [f64; 3], image: [f64; 3]) -> PairMotion {
    PairMotion {
        stamp_ns,
        span: 10,
        kinematic: kinematic.into(),
        kinematic_noise: 0.0,
        image: image.into(),
        roll_disagreement: 0.0,
    }
}

#[test]
fn a_still_scope_holds_the_estimate_and_marks_it() {
    let cfg = DdsoConfig::default();
    let mut f = OnlineFilter::new(cfg.clone()).expect("filter");
    let mut last = None;
    for i in 0..20 {
        // Metric translations of 4 mm in varied directions; the tracked ones at scale 0.5.
        let a = i as f64 * 0.7;
        let t = [4e-3 * a.cos(), 4e-3 * a.sin(), 1e-3];
        let e = f.push(&pair(i, t, t.map(|v| v / 0.5)));
        last = Some(e);
    }
    let held = last.expect("estimates");
    assert!(held.valid && (held.scale - 0.5).abs() < 1e-9, "{held:?}");
    // Still: tiny tracked motion (and a wild kinematic one that must not count).
    let e = f.push(&pair(100, [5e-3, 0.0, 0.0], [1e-5, 0.0, 0.0]));
    assert!(e.raw_ratio.is_nan());
    assert_eq!(
        (e.scale, e.valid, e.window),
        (held.scale, held.valid, held.window)
    );
    assert_eq!(e.stamp_ns, 100);
    // A tracking failure (a translation ten times too long) among consistent pairs is
    // rejected by its residual.
    let e = f.push(&pair(101, [4e-3, 0.0, 0.0], [8e-2, 0.0, 0.0]));
    assert!((e.scale - 0.5).abs() < 1e-9, "{e:?}");
    assert!((e.raw_ratio - 0.05).abs() < 1e-9, "{e:?}");
    assert_eq!(e.window, held.window, "the outlier is not used");
    // Bad settings are refused.
    assert!(
        OnlineFilter::new(DdsoConfig {
            window: 1,
            ..cfg.clone()
        })
        .is_err()
    );
    assert!(
        OnlineFilter::new(DdsoConfig {
            baseline_frames: 0,
            ..cfg
        })
        .is_err()
    );
}

/// Zero-mean noise on the kinematic translations leaves the noise-corrected energy ratio
/// at the true scale, while the ratio of norms grows with it: an exact check of the claim
/// the estimator rests on, on synthetic pairs (2 mm motions, 0.4 mm noise per axis).
#[test]
fn kinematic_noise_does_not_bias_the_energy_ratio() {
    let cfg = DdsoConfig {
        window: 20_000,
        min_pairs: 1,
        ..DdsoConfig::default()
    };
    // A deterministic normal sequence (LCG + Box–Muller): what matters is zero mean.
    let mut state = 12345u64;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    let mut normal = move || {
        let (u, v) = (uniform(), uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    let (scale, sigma) = (0.25, 4e-4);
    let pairs: Vec<PairMotion> = (0..20_000)
        .map(|i| {
            let a = i as f64 * 0.37;
            let metric = [2e-3 * a.cos(), 2e-3 * a.sin(), 5e-4 * (2.0 * a).cos()];
            let noisy = metric.map(|v| v + sigma * normal());
            let mut p = pair(i, noisy, metric.map(|v| v / scale));
            p.kinematic_noise = 3.0 * sigma * sigma;
            p
        })
        .collect();
    let f = ddso_scale::fit(&pairs, &cfg).expect("fit");
    // Σ‖ᴿt‖² over 20 000 pairs of ‖a‖² ≈ 4.1e-6 m² plus noise of 4.8e-7: its relative
    // error is ~ 2·‖a‖σ/(‖a‖² √N) ≈ 0.14 %, half that on s; the bound is 0.5 %. Without the
    // correction s would be √(1 + 4.8e-7/4.1e-6) − 1 ≈ +5.7 % high.
    assert!(
        (f.scale / scale - 1.0).abs() < 0.005,
        "energy ratio {}",
        f.scale
    );
    let mut uncorrected = pairs.clone();
    for p in &mut uncorrected {
        p.kinematic_noise = 0.0;
    }
    let u = ddso_scale::fit(&uncorrected, &cfg).expect("fit");
    assert!(u.scale / scale - 1.0 > 0.04, "uncorrected {}", u.scale);
    // The ratio of norms grows with the noise too: +2.3 % here (a Monte Carlo of this
    // setting gives 2.25–2.30 %).
    let ratio = paper_ratio_of_norms(&pairs) / scale - 1.0;
    assert!(ratio > 0.015, "ratio of norms only {ratio:+.4}");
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

/// The jitter the filter subtracts is measured from the kinematic stream itself: white
/// noise of σ = 0.2 mm per axis on a smooth 100 Hz trajectory (a 5 mm, 0.5 s pan) gives
/// E‖n‖² = 3σ² = 1.2e-7 m² per sample; the median of 2 000 second differences is good to a
/// few per cent (bound 10 %). A sample between two is weighted by the interpolation.
#[test]
fn the_kinematic_jitter_is_measured_from_the_stream() {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};
    let sigma = 2e-4;
    let mut state = 99u64;
    let mut normal = move || {
        let mut u = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    };
    let mut h = PoseHistory::new(4000);
    for k in 0..2000i64 {
        let t = k as f64 * 0.01;
        let smooth = 5e-3 * (std::f64::consts::TAU * t / 1.0).sin();
        h.push(StampedPose {
            stamp_ns: k * 10_000_000,
            pose: Isometry3::from_parts(
                Translation3::new(
                    smooth + sigma * normal(),
                    0.5 * smooth + sigma * normal(),
                    sigma * normal(),
                ),
                UnitQuaternion::identity(),
            ),
        })
        .expect("push");
    }
    let v = h.jitter_variance();
    assert!((v / (3.0 * sigma * sigma) - 1.0).abs() < 0.1, "E|n|² {v}");
    assert_eq!(h.noise_at(500_000_000), v);
    assert!((h.noise_at(505_000_000) - 0.5 * v).abs() < 1e-18);
    assert_eq!(h.noise_at(-1), 0.0);
}

/// The ±50 ms average the time offset is found on: a motion at constant velocity and
/// rotation rate passes through unchanged (a symmetric window does not shift it in time),
/// and white jitter's spread shrinks by about √11 at 100 Hz.
#[test]
fn the_offset_smoothing_keeps_motion_and_removes_jitter() {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    let mut line = PoseHistory::new(1000);
    let mut noisy = PoseHistory::new(1000);
    let mut state = 7u64;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64 - 0.5
    };
    for k in 0..500i64 {
        let t = k as f64 * 0.01;
        let pose = |n: Vector3<f64>| {
            Isometry3::from_parts(
                Translation3::new(0.01 * t + n.x, -0.004 * t + n.y, n.z),
                UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.2 * t, 0.0)),
            )
        };
        let stamp_ns = k * 10_000_000;
        line.push(StampedPose {
            stamp_ns,
            pose: pose(Vector3::zeros()),
        })
        .expect("push");
        let n = Vector3::new(uniform(), uniform(), uniform()) * 1e-3;
        noisy
            .push(StampedPose {
                stamp_ns,
                pose: pose(n),
            })
            .expect("push");
    }
    let h = line.samples_within(ddso_scale::OFFSET_SMOOTHING_NS);
    assert_eq!(h, 5);
    let smooth = line.smoothed(h);
    for (a, b) in line.iter().zip(smooth.iter()) {
        assert_eq!(a.stamp_ns, b.stamp_ns);
        assert!((a.pose.translation.vector - b.pose.translation.vector).norm() < 1e-12);
        // The mean of quaternions on a great circle is on it, at the middle angle, up to
        // the second-order shortfall of the chordal mean (< 1e-9 rad for ±0.01 rad).
        assert!(a.pose.rotation.angle_to(&b.pose.rotation) < 1e-9);
    }
    let spread = |hist: &PoseHistory| {
        hist.iter()
            .zip(line.iter())
            .skip(10)
            .take(480)
            .map(|(a, b)| (a.pose.translation.vector - b.pose.translation.vector).norm_squared())
            .sum::<f64>()
            / 480.0
    };
    let ratio = (spread(&noisy.smoothed(h)) / spread(&noisy)).sqrt();
    // 1/√11 = 0.30; 480 samples of 11-sample means: ±15 %.
    assert!((0.22..0.40).contains(&ratio), "jitter kept {ratio:.3}");
}

/// `rotation_correction`: a tracker that traded part of a sideways translation for a turn
/// (what parallax-poor views and wrong relief make it do) has its rotation replaced by the
/// kinematic one and the difference moved into the translation at the median depth, which
/// gives back the true translation in depth units; without the correction the pair is off
/// by that lever; a pair whose first frame has no median is left out.
#[test]
fn the_rotation_correction_moves_the_rotation_error_into_the_translation() {
    use ddso_scale::{DepthMedians, pair_at};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    const SCALE: f64 = 0.4; // metres per depth unit
    let m = 0.05 / SCALE; // the median depth (50 mm) in depth units
    let mut kinematics = PoseHistory::new(100);
    let k0 = Isometry3::from_parts(
        Translation3::new(0.01, -0.02, 0.03),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.1, 0.2, -0.1)),
    );
    let motion = Isometry3::from_parts(
        Translation3::new(3e-3, -1e-3, 1.5e-3),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.02, -0.03, 0.01)),
    );
    for (stamp, pose) in [(0, k0), (40_000_000, k0 * motion)] {
        kinematics
            .push(StampedPose {
                stamp_ns: stamp,
                pose,
            })
            .expect("kinematics");
    }
    // The tracked motion: the rotation off by δω, the translation (depth units) off by
    // the sideways shift that moves the image centre as δω does.
    let dw = Vector3::new(0.004, -0.006, 0.002);
    let rotation = UnitQuaternion::from_scaled_axis(dw) * motion.rotation;
    let t = motion.translation.vector / SCALE - m * dw.cross(&Vector3::z());
    let tracked = [
        StampedPose {
            stamp_ns: 0,
            pose: Isometry3::identity(),
        },
        StampedPose {
            stamp_ns: 40_000_000,
            pose: Isometry3::from_parts(Translation3::from(t), rotation),
        },
    ];
    let cfg = DdsoConfig {
        baseline_frames: 1,
        rotation_correction: true,
        ..DdsoConfig::default()
    };
    let mut depths = DepthMedians::default();
    assert!(pair_at(&tracked, 1, &kinematics, &depths, 0, &cfg, None).is_none());
    depths.push(0, m).expect("median");
    let p = pair_at(&tracked, 1, &kinematics, &depths, 0, &cfg, None).expect("pair");
    let want = motion.translation.vector / SCALE;
    // Exact up to rounding (values of order 1e-2, a few operations): 1e-12.
    assert!((p.image - want).norm() < 1e-12, "{} vs {want}", p.image);
    assert!((p.ratio() - SCALE).abs() < 1e-9, "{}", p.ratio());
    // The roll disagreement is δω's component on the optical axis (exact: the tracked
    // rotation is δω composed with the kinematic one).
    assert!(
        (p.roll_disagreement - dw.z).abs() < 1e-12,
        "{}",
        p.roll_disagreement
    );
    let off = DdsoConfig {
        rotation_correction: false,
        ..cfg
    };
    let raw = pair_at(&tracked, 1, &kinematics, &depths, 0, &off, None).expect("pair");
    // The lever, 0.125 depth units, × the 7.2 mrad of δω across the axis: 9e-4 units, 10 %
    // of the 8.7e-3 units of the translation.
    assert!(
        (raw.image - want).norm() > 0.05 * want.norm(),
        "{}",
        raw.image
    );
}

/// `max_roll_disagreement_rad`: a third of the window's pairs come from a failed track,
/// their translation 40 % long and their roll 30 mrad off the kinematic one. Too many and
/// too mild for the outlier cut, they pull the scale; the roll gate leaves them out and
/// the scale is the good pairs' own. A disagreement within the gate keeps its pair.
#[test]
fn the_roll_gate_leaves_out_pairs_whose_roll_disagrees() {
    use ddso_scale::fit;
    let pairs: Vec<PairMotion> = (0..30)
        .map(|i| {
            let a = i as f64 * 0.7;
            let t = [4e-3 * a.cos(), 4e-3 * a.sin(), 1e-3];
            let failed = i % 3 == 0;
            let long = if failed { 1.4 } else { 1.0 };
            PairMotion {
                roll_disagreement: if failed { 0.03 } else { 0.008 },
                ..pair(i, t, t.map(|v| v / 0.5 * long))
            }
        })
        .collect();
    let off = DdsoConfig::default();
    let on = DdsoConfig {
        max_roll_disagreement_rad: 0.01,
        ..off.clone()
    };
    let pulled = fit(&pairs, &off).expect("fit").scale;
    assert!(pulled < 0.47, "without the gate {pulled}");
    let gated = fit(&pairs, &on).expect("fit");
    assert!((gated.scale - 0.5).abs() < 1e-9, "{gated:?}");
    assert_eq!(gated.used, 20);
    let negative = DdsoConfig {
        max_roll_disagreement_rad: -0.01,
        ..off
    };
    assert!(negative.validate().is_err());
}

#[test]
fn depth_medians_refuse_what_has_no_median() {
    use ddso_scale::{DdsoError, DepthMedians, median_depth};
    assert_eq!(
        median_depth(&[f32::NAN, 3.0, 0.0, 1.0, 2.0, -1.0]),
        Some(2.0)
    );
    assert_eq!(median_depth(&[f32::NAN, 0.0]), None);
    let mut d = DepthMedians::new(2);
    assert!(matches!(
        d.push_depth(7, &[f32::NAN, -2.0]),
        Err(DdsoError::NoDepthMedian { stamp: 7, .. })
    ));
    assert!(d.push(1, f64::INFINITY).is_err());
    for s in 1..=3 {
        d.push(s, s as f64).expect("median");
    }
    // Bounded: the oldest went.
    assert_eq!((d.len(), d.at(1), d.at(3)), (2, None, Some(3.0)));
}
