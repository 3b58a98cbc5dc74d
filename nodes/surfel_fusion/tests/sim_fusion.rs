//! Fusion on rendered sequences (the simulator's images, depth and the kinematic poses a
//! real arm reports, its error model on); scored against the simulator's true camera poses
//! and surface mesh, which fusion never sees.
//!
//! Scenes: test seeds 5871–5876 (settings were chosen on tuning seeds 1001–1005 first).
//! The bounds are the targets (ATE ≤ 1 mm, reconstruction RMSE ≤ 0.5 mm from true
//! depth), and tighter regression bounds where said.

mod common;

use common::{Sequence, run, score, sequence};
use metriscope_sim::{Scenario, SimFrame, Style};
use surfel_fusion::{
    CapacityPolicy, Fusion, FusionConfig, FusionError, FusionFrame, TrackFailure, Tracking,
};

/// With true depth the only errors are the splatted prediction's and f32 rounding:
/// measured 2–25 µm ATE and 1–50 µm RMSE on tuning scenes. The bounds (1 mm,
/// 0.5 mm) hold with a wide margin; 0.2 mm would still catch a tracker that drifts by a
/// fraction of a millimetre.
#[test]
fn true_depth_meets_the_bounds_with_and_without_kinematics() {
    for (scenario, style, seed) in [
        (Scenario::Abdomen, Style::Mottled, 5871),
        (Scenario::Folds, Style::Fatty, 5872),
        (Scenario::Cavity, Style::Glossy, 5873),
    ] {
        let seq = sequence(scenario, style, seed, 80);
        for kinematics in [true, false] {
            let r = run(&seq, FusionConfig::default(), kinematics, |f| {
                f.depth.clone()
            });
            let s = score(&seq, &r);
            eprintln!(
                "{scenario:?} {style:?} {seed} kinematics {kinematics}: ATE {:.4} mm, RMSE {:.4} mm \
                 ({:.4} registered), {} stable surfels, {} failures",
                s.ate_m * 1e3,
                s.rmse_m * 1e3,
                s.rmse_registered_m * 1e3,
                s.stable,
                s.failures
            );
            assert_eq!(s.failures, 0);
            assert!(s.ate_m <= 0.2e-3, "ATE {} m", s.ate_m);
            assert!(s.rmse_m <= 0.2e-3, "RMSE {} m", s.rmse_m);
            assert!(s.rmse_registered_m <= s.rmse_m + 1e-6);
            // The scene is about one image of surface: at least half a surfel per pixel.
            assert!(s.stable >= 40_000, "{} stable surfels", s.stable);
        }
    }
}

/// Deterministic per-pixel Gaussian noise (a counter-based hash, Box–Muller).
fn noise(seed: u64, i: usize) -> f32 {
    let h = |x: u64| {
        let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    let a = (h(seed.wrapping_mul(1_000_003) ^ (2 * i as u64)) >> 11) as f64 / (1u64 << 53) as f64;
    let b =
        (h(seed.wrapping_mul(1_000_003) ^ (2 * i as u64 + 1)) >> 11) as f64 / (1u64 << 53) as f64;
    ((-2.0 * (a.max(1e-300)).ln()).sqrt() * (std::f64::consts::TAU * b).cos()) as f32
}

/// One view fused N times with independent white depth noise (σ = 0.1 % of the depth,
/// 60 µm here, a quarter of a pixel's footprint: more would randomise the normals of a
/// 3×3 neighbourhood and fail the normal gate, as it would in ElasticFusion): the map
/// stops growing after the first frame and its error falls as the observations average.
/// A pixel's weight is the same in every frame, so after N frames a surfel is the mean of
/// N observations, σ/√N: after 40 frames 0.16 of the first frame's error, ideally. The
/// bound, 0.35, leaves room for the poses' own noise.
#[test]
fn a_static_view_fused_many_times_converges() {
    let seq = sequence(Scenario::Abdomen, Style::Mottled, 5874, 1);
    let f = &seq.frames[0];
    let mut fusion = Fusion::new(*seq.sim.camera(), FusionConfig::default()).expect("fusion");
    let mut rmse_at = Vec::new();
    let mut sizes = Vec::new();
    let pixels = f.depth.len();
    for t in 0..40u64 {
        let depth: Vec<f32> = f
            .depth
            .iter()
            .enumerate()
            .map(|(i, d)| d * (1.0 + 0.001 * noise(t + 1, i)))
            .collect();
        let out = fusion
            .integrate(&FusionFrame {
                rgb: &f.rgb,
                depth: &depth,
                kinematic_pose: None,
            })
            .expect("integrate");
        assert!(
            !matches!(out.tracking, Tracking::Failed(_)),
            "frame {t}: {:?}",
            out.tracking
        );
        if t > 0 {
            // Pixels whose noise exceeds the 3 % gate (30 σ) or turns the normal by 0.5 rad
            // make new surfels: a few.
            assert!(out.fuse.created < pixels / 100, "frame {t}: {:?}", out.fuse);
        }
        sizes.push(out.surfels);
        let (rmse, _, _, _) = common::cloud_errors(&seq.sim, &f.camera_pose, &fusion, 0.0, false);
        rmse_at.push((t, rmse));
    }
    let (t0, first) = rmse_at[0];
    let (_, last) = *rmse_at.last().expect("stable frames");
    eprintln!(
        "RMSE {:.4} mm at frame {t0}, {:.4} mm at frame 39; map sizes {:?} … {:?}",
        first * 1e3,
        last * 1e3,
        &sizes[..3],
        sizes.last()
    );
    assert!(last < 0.35 * first, "RMSE {first} → {last}");
    // The map does not grow: the last frame's map is within 1 % of the first's.
    let (a, b) = (sizes[0] as f64, *sizes.last().expect("sizes") as f64);
    assert!((b - a).abs() <= 0.01 * a, "map {a} → {b}");
}

/// A stretch of broken frames (no depth at all, then depth 30 % too far with another
/// image) is reported frame by frame with its reason and not fused; with the kinematic
/// guess the pose follows the robot through it and tracking resumes after it.
#[test]
fn broken_frames_are_named_not_fused_and_survived() {
    let seq = sequence(Scenario::Folds, Style::Mottled, 5875, 70);
    let mut frames: Vec<SimFrame> = seq.frames.clone();
    for f in &mut frames[30..34] {
        f.depth.iter_mut().for_each(|d| *d = f32::NAN);
    }
    let other = frames[0].rgb.clone();
    for f in &mut frames[34..38] {
        f.depth.iter_mut().for_each(|d| *d *= 1.3);
        f.rgb = other.clone();
    }
    let broken = Sequence {
        frames,
        kinematic: seq.kinematic.clone(),
        sim: seq.sim,
    };
    let r = run(&broken, FusionConfig::default(), true, |f| f.depth.clone());
    for (t, o) in r.outputs.iter().enumerate() {
        let failed = matches!(o.tracking, Tracking::Failed(_));
        match t {
            30..34 => assert!(
                matches!(
                    o.tracking,
                    Tracking::Failed(TrackFailure::NoDepth { valid: 0 })
                ),
                "frame {t}: {:?}",
                o.tracking
            ),
            34..38 => assert!(
                matches!(
                    o.tracking,
                    Tracking::Failed(
                        TrackFailure::TooFewInliers { .. } | TrackFailure::StepTooLarge { .. }
                    )
                ),
                "frame {t}: {:?}",
                o.tracking
            ),
            _ => assert!(!failed, "frame {t}: {:?}", o.tracking),
        }
        if failed {
            assert_eq!(o.fuse, Default::default(), "frame {t} was fused");
            assert_eq!(o.surfels, r.outputs[t - 1].surfels);
        }
    }
    let s = score(&broken, &r);
    eprintln!("ATE {:.4} mm, RMSE {:.4} mm", s.ate_m * 1e3, s.rmse_m * 1e3);
    assert!(s.ate_m <= 1e-3, "ATE {} m", s.ate_m);
    assert!(s.rmse_m <= 0.5e-3, "RMSE {} m", s.rmse_m);
}

/// A map capped below what the sequence needs never exceeds the cap: under `EvictStale`
/// fusion keeps tracking (it evicts unstable and inactive surfels first, never the active
/// stable ones it tracks against); under `RefuseNew` new surfels are dropped and counted.
#[test]
fn capacity_is_a_hard_bound() {
    let seq = sequence(Scenario::Abdomen, Style::Mottled, 5876, 60);
    for policy in [CapacityPolicy::EvictStale, CapacityPolicy::RefuseNew] {
        let cfg = FusionConfig {
            capacity: 78_000,
            capacity_policy: policy,
            ..FusionConfig::default()
        };
        let r = run(&seq, cfg, true, |f| f.depth.clone());
        let mut evicted = 0;
        let mut dropped = 0;
        for o in &r.outputs {
            assert!(o.surfels <= 78_000, "{} surfels", o.surfels);
            evicted += o.fuse.evicted;
            dropped += o.fuse.dropped_full;
        }
        let s = score(&seq, &r);
        eprintln!(
            "{policy:?}: evicted {evicted}, dropped {dropped}, failures {}, ATE {:.4} mm",
            s.failures,
            s.ate_m * 1e3
        );
        // The first frame alone has 81 920 valid pixels.
        assert!(dropped > 0);
        if policy == CapacityPolicy::RefuseNew {
            assert_eq!(evicted, 0);
        }
        assert_eq!(s.failures, 0);
        assert!(s.ate_m <= 1e-3, "ATE {} m", s.ate_m);
    }
}

/// Specular spikes: every frame, random 6×6 patches of the depth are 20 % too near or
/// 25 % too far. None of them may survive as stable surfels: at the end no stable surfel
/// lies more than 1 mm from the true surface (a spike is 10 mm off at this depth).
#[test]
fn depth_spikes_leave_no_persistent_surfels() {
    let seq = sequence(Scenario::Abdomen, Style::Glossy, 5877, 70);
    let (w, h) = (
        seq.sim.camera().width as usize,
        seq.sim.camera().height as usize,
    );
    let r = run(&seq, FusionConfig::default(), true, |f| {
        let mut d = f.depth.clone();
        for k in 0..40 {
            let a = (noise(f.index as u64 * 97 + k, 0).abs() * 1e4) as usize;
            let (x0, y0) = (a % (w - 6), (a / 7) % (h - 6));
            let gain = if k % 2 == 0 { 0.8 } else { 1.25 };
            for y in y0..y0 + 6 {
                for x in x0..x0 + 6 {
                    d[y * w + x] *= gain;
                }
            }
        }
        d
    });
    let s = score(&seq, &r);
    let removed: usize = r
        .outputs
        .iter()
        .map(|o| o.fuse.removed_free_space + o.fuse.removed_unstable)
        .sum();
    eprintln!(
        "ATE {:.4} mm, RMSE {:.4} mm, worst {:.4} mm, {removed} removed",
        s.ate_m * 1e3,
        s.rmse_m * 1e3,
        s.worst_m * 1e3
    );
    assert!(
        s.worst_m <= 1e-3,
        "a stable surfel {} m off the surface",
        s.worst_m
    );
    assert!(s.rmse_m <= 0.5e-3);
    assert!(removed > 0);
}

#[test]
fn bad_input_is_named() {
    let seq = sequence(Scenario::Wall, Style::Mottled, 5878, 1);
    let cam = *seq.sim.camera();
    let mut fusion = Fusion::new(cam, FusionConfig::default()).expect("fusion");
    let f = &seq.frames[0];
    let short = &f.depth[..100];
    let e = fusion
        .integrate(&FusionFrame {
            rgb: &f.rgb,
            depth: short,
            kinematic_pose: None,
        })
        .expect_err("short depth");
    assert!(
        matches!(
            e,
            FusionError::Size {
                what: "the depth image",
                got: 100,
                ..
            }
        ),
        "{e}"
    );
    let e = fusion
        .integrate(&FusionFrame {
            rgb: &f.rgb[..30],
            depth: &f.depth,
            kinematic_pose: None,
        })
        .expect_err("short image");
    assert!(e.to_string().contains("rgb8"), "{e}");
    let mut nan = seq.kinematic[0];
    nan.translation.vector.x = f64::NAN;
    let e = fusion
        .integrate(&FusionFrame {
            rgb: &f.rgb,
            depth: &f.depth,
            kinematic_pose: Some(nan),
        })
        .expect_err("NaN pose");
    assert_eq!(e, FusionError::KinematicPose);
    // Nothing was integrated by the rejected frames.
    assert_eq!(fusion.time(), 0);
    assert!(fusion.map().is_empty());
    let tiny = metriscope_camera::Camera::pinhole(20, 16, 20.0, 20.0, 10.0, 8.0);
    assert!(matches!(
        Fusion::new(tiny, FusionConfig::default()),
        Err(FusionError::Camera(_))
    ));
}

/// The unit a breathing metric depth has at frame `i`: five interleaved units, as the
/// stereo chain's fixed 5-frame link gives (±4–5 %, what the teacher's depth shows on
/// the fusion tuning scenes), their logs summing to 0 so that their mean is the truth.
fn breathing_unit(i: usize) -> f64 {
    [0.0f64, 0.05, -0.05, 0.04, -0.04][i % 5].exp()
}

/// True depth whose unit jumps from frame to frame by a few percent (the teacher's, ADR
/// 0027): without the depth scale ICP reads each jump as motion along the axis, or finds
/// no inliers where a jump passes its gate; with it every frame tracks, the poses keep
/// their true-depth accuracy, each frame's scale undoes its unit, and the map's unit is
/// the frames' mean (here the truth), not the first frame's.
///
/// Bounds. Every frame is consistent once rescaled, so the poses and the map are as good
/// as from true depth (≤ 0.2 mm, the bound above) but for how far the map's unit is from
/// the mean: the pattern's logs sum to 0, 0.05, 0, 0.04, 0 over a period, so the running
/// mean of n frames is off by at most 0.05 / n (0.25 % at frame 20, 0.06 % at 80, 0.05 mm
/// at 80 mm), so 0.3 mm for the cloud. Each frame's scale times its unit is the map's
/// unit: within 1 % of 1 after the first 20 frames (the running mean's 0.25 % there,
/// and room for the solve's noise).
#[test]
fn a_breathing_depth_unit_is_absorbed() {
    let seq = sequence(Scenario::Abdomen, Style::Mottled, 5877, 80);
    let breathing = |f: &SimFrame| {
        let u = breathing_unit(f.index) as f32;
        f.depth.iter().map(|d| d * u).collect::<Vec<f32>>()
    };
    let mut cfg = FusionConfig::default();
    let off = score(&seq, &run(&seq, cfg.clone(), true, breathing));
    cfg.track.depth_scale_prior = Some(0.05);
    let r = run(&seq, cfg, true, breathing);
    let on = score(&seq, &r);
    eprintln!(
        "breathing unit: without the depth scale ATE {:.4} mm, RMSE {:.4} mm, {} failures; \
         with it ATE {:.4} mm, RMSE {:.4} mm ({:.4} registered), {} failures",
        off.ate_m * 1e3,
        off.rmse_m * 1e3,
        off.failures,
        on.ate_m * 1e3,
        on.rmse_m * 1e3,
        on.rmse_registered_m * 1e3,
        on.failures
    );
    // The problem is real: without the depth scale fusion is several times worse.
    assert!(
        off.failures > 0 || off.ate_m > 3.0 * on.ate_m.max(0.05e-3),
        "without the depth scale: {} failures, ATE {} m",
        off.failures,
        off.ate_m
    );
    assert_eq!(on.failures, 0);
    assert!(on.ate_m <= 0.2e-3, "ATE {} m", on.ate_m);
    assert!(on.rmse_m <= 0.3e-3, "RMSE {} m", on.rmse_m);
    for (i, o) in r.outputs.iter().enumerate().skip(20) {
        let Tracking::Tracked(t) = &o.tracking else {
            panic!("frame {i} not tracked: {:?}", o.tracking);
        };
        let unit = t.depth_scale * breathing_unit(i);
        assert!((unit - 1.0).abs() <= 0.01, "frame {i}: scale × unit {unit}");
    }
}

/// The depth scale on true depth finds nothing to correct: the same bounds as without it.
#[test]
fn the_depth_scale_leaves_true_depth_alone() {
    let seq = sequence(Scenario::Folds, Style::Fatty, 5878, 60);
    let cfg = FusionConfig {
        track: surfel_fusion::TrackConfig {
            depth_scale_prior: Some(0.05),
            ..Default::default()
        },
        ..FusionConfig::default()
    };
    let r = run(&seq, cfg, true, |f| f.depth.clone());
    let s = score(&seq, &r);
    assert_eq!(s.failures, 0);
    assert!(s.ate_m <= 0.2e-3, "ATE {} m", s.ate_m);
    assert!(s.rmse_m <= 0.2e-3, "RMSE {} m", s.rmse_m);
    for o in &r.outputs[1..] {
        let Tracking::Tracked(t) = &o.tracking else {
            panic!("not tracked: {:?}", o.tracking);
        };
        // The map's unit is the truth; a scale off by 0.2 % would move the 80 mm scene's
        // points by 0.16 mm along their rays, which ICP sees.
        assert!(
            (t.depth_scale - 1.0).abs() <= 2e-3,
            "scale {}",
            t.depth_scale
        );
    }
}
