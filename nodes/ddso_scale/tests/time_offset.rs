//! `estimate_time_offset` when the tracked rotation cannot be trusted: a face-on view lets
//! a tracker trade a sideways translation for a turn, keeping the image motion right and
//! getting the rotation wrong (ADR 0019). Synthetic motions with a known offset.

use ddso_scale::{
    DepthMedians, OFFSET_ROTATION_TRUST, OffsetSignal, PoseHistory, StampedPose,
    estimate_time_offset, image_motion,
};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

/// Metres per depth unit of the tracked poses.
const SCALE: f64 = 0.27;
/// Kinematics stamped this late (ns): the offset to find.
const LATENCY_NS: i64 = 70_000_000;
const FRAME_NS: i64 = 40_000_000;
const KIN_NS: i64 = 10_000_000;
const FRAMES: i64 = 150;
/// The depth of the face-on view (m).
const DEPTH_M: f64 = 0.06;

/// The true camera pose at `t` (s): millimetres of sideways translation and a few degrees
/// of turn about changing axes.
fn truth(t: f64) -> Isometry3<f64> {
    let p = Vector3::new(
        0.012 * (0.9 * t).sin(),
        0.008 * (1.3 * t + 0.4).sin(),
        0.004 * (0.7 * t + 1.0).sin(),
    );
    let r = UnitQuaternion::from_scaled_axis(Vector3::new(
        0.10 * (1.1 * t).sin(),
        0.08 * (0.8 * t + 0.3).sin(),
        0.05 * (1.7 * t).sin(),
    ));
    Isometry3::from_parts(Translation3::from(p), r)
}

/// What a tracker that misreads a face-on view reports: the true pose turned by a
/// tilt δ(t) about the point on the optical axis at the view's depth. That point, and so
/// the image motion near the centre, stays where it was (to first order in δ), while the
/// rotation is off by δ, whose timing is its own.
fn pivoted(t: f64, tilt: f64) -> Isometry3<f64> {
    let c = Vector3::new(0.0, 0.0, DEPTH_M);
    let delta = UnitQuaternion::from_scaled_axis(Vector3::new(
        tilt * (2.3 * t + 0.5).sin(),
        tilt * (1.9 * t).cos(),
        0.0,
    ));
    let pivot = Isometry3::from_parts(Translation3::from(c), UnitQuaternion::identity())
        * Isometry3::from_parts(Translation3::identity(), delta)
        * Isometry3::from_parts(Translation3::from(-c), UnitQuaternion::identity());
    truth(t) * pivot
}

fn secs(ns: i64) -> f64 {
    ns as f64 / 1e9
}

/// Kinematics (true poses, `LATENCY_NS` late, 100 Hz), the tracked poses in depth units
/// (pivoted by `tilt` rad) and their depth medians (the view's depth in depth units).
fn sequence(tilt: f64) -> (PoseHistory, Vec<StampedPose>, DepthMedians) {
    let mut kinematics = PoseHistory::new(100_000);
    let end = FRAMES * FRAME_NS + 500_000_000;
    let mut stamp = -300_000_000;
    while stamp <= end {
        kinematics
            .push(StampedPose {
                stamp_ns: stamp,
                pose: truth(secs(stamp - LATENCY_NS)),
            })
            .expect("in order");
        stamp += KIN_NS;
    }
    let mut depths = DepthMedians::default();
    let tracked = (0..FRAMES)
        .map(|i| {
            let stamp_ns = i * FRAME_NS;
            let mut pose = pivoted(secs(stamp_ns), tilt);
            pose.translation.vector /= SCALE;
            depths.push(stamp_ns, DEPTH_M / SCALE).expect("a median");
            StampedPose { stamp_ns, pose }
        })
        .collect();
    (kinematics, tracked, depths)
}

fn find(
    kinematics: &PoseHistory,
    tracked: &[StampedPose],
    depths: &DepthMedians,
) -> ddso_scale::OffsetFit {
    estimate_time_offset(tracked, kinematics, depths, 200_000_000, 1_000_000, 3.0)
        .expect("an offset")
}

#[test]
fn the_pivot_keeps_the_image_motion_and_changes_the_rotation() {
    // The premise of the test below, checked on one five-frame motion: the same image
    // motion at the view's depth to a small fraction of its size, and a rotation that
    // differs by far more than its own size.
    let (t0, t1) = (1.0, 1.2);
    let m = truth(t0).inverse() * truth(t1);
    let p = pivoted(t0, 0.03).inverse() * pivoted(t1, 0.03);
    let (a, b) = (image_motion(&m, DEPTH_M), image_motion(&p, DEPTH_M));
    assert!((a - b).norm() < 0.1 * a.norm(), "{a} against {b}");
    let turn = m.rotation.scaled_axis();
    assert!(
        (p.rotation.scaled_axis() - turn).norm() > turn.norm(),
        "{turn}"
    );
    // The first camera's axis point is fixed by the pivot.
    let c = Point3::new(0.0, 0.0, DEPTH_M);
    let moved = (truth(t0).inverse() * pivoted(t0, 0.03)) * c;
    assert!((moved - c).norm() < 1e-12);
}

#[test]
fn a_rotation_that_does_not_follow_the_kinematics_hands_over_to_image_motion() {
    let (kinematics, tracked, depths) = sequence(0.03);
    let by_rotation = find(&kinematics, &tracked, &DepthMedians::default());
    assert_eq!(
        by_rotation.signal,
        OffsetSignal::Rotation,
        "no depths to use"
    );
    assert!(
        by_rotation.correlation < OFFSET_ROTATION_TRUST,
        "the tilt must spoil the rotation: {by_rotation:?}"
    );
    let fit = find(&kinematics, &tracked, &depths);
    eprintln!("rotation alone: {by_rotation:?}; with depths: {fit:?}");
    assert_eq!(fit.signal, OffsetSignal::ImageMotion, "{fit:?}");
    // Exact kinematics and the pivot's second-order image error: within 3 ms (a frame is
    // 40); the rotation alone is further off.
    assert!(
        (fit.offset_ns - LATENCY_NS).abs() <= 3_000_000,
        "offset {:.1} ms for {} ({fit:?}); the rotation gave {:.1}",
        fit.offset_ns as f64 / 1e6,
        LATENCY_NS / 1_000_000,
        by_rotation.offset_ns as f64 / 1e6,
    );
    assert!((by_rotation.offset_ns - LATENCY_NS).abs() > 3 * (fit.offset_ns - LATENCY_NS).abs());
    // The kinematic translation is put at the view's depth: the working distance that
    // fits best is the true one to within the search's steps (10 %) and the flatness of
    // the correlation around it.
    let d = fit.working_distance_m.expect("a working distance");
    assert!((d / DEPTH_M).ln().abs() < 0.35_f64.ln_1p(), "{d} m");
}

#[test]
fn a_rotation_that_follows_the_kinematics_is_kept_with_depths_at_hand() {
    let (kinematics, tracked, depths) = sequence(0.0);
    let fit = find(&kinematics, &tracked, &depths);
    assert_eq!(fit.signal, OffsetSignal::Rotation, "{fit:?}");
    assert!(fit.correlation > 0.999, "{fit:?}");
    assert!((fit.offset_ns - LATENCY_NS).abs() <= 1_000_000, "{fit:?}");
    assert_eq!(fit.working_distance_m, None);
}

#[test]
fn image_motion_needs_depth_medians_for_eight_motions() {
    // Depth medians of five frames only: the rotation's answer stands.
    let (kinematics, tracked, all) = sequence(0.03);
    let mut few = DepthMedians::default();
    for p in tracked.iter().take(5) {
        few.push(p.stamp_ns, all.at(p.stamp_ns).expect("a median"))
            .expect("a median");
    }
    let fit = find(&kinematics, &tracked, &few);
    assert_eq!(fit.signal, OffsetSignal::Rotation, "{fit:?}");
}

/// The node's online stream keeps the depth medians of its warm-up for the offset even
/// without `rotation_correction` (which alone used to keep them), and so finds the offset
/// of a misread face-on view from its image motion.
#[test]
fn the_online_warm_up_keeps_depth_medians_for_the_offset() {
    use ddso_scale::{DdsoConfig, OffsetOutcome, OffsetSearch, OnlineStream};
    let cfg = DdsoConfig::default();
    assert!(!cfg.rotation_correction);
    let search = OffsetSearch {
        enabled: true,
        warmup: 100,
        max_offset_ns: 200_000_000,
    };
    let mut stream = OnlineStream::new(cfg, search).expect("stream");
    let (kinematics, tracked, depths) = sequence(0.03);
    // Arrival order: kinematics at their stamps, each frame's depth at its stamp and its
    // pose 15 ms later.
    let mut events: Vec<(i64, u8, StampedPose)> = kinematics
        .iter()
        .map(|p| (p.stamp_ns, 0, *p))
        .chain(tracked.iter().map(|p| (p.stamp_ns + 15_000_000, 1, *p)))
        .collect();
    events.sort_by_key(|e| (e.0, e.1));
    let depth = |stamp: i64| vec![depths.at(stamp).expect("a median") as f32; 4];
    let mut outcome = None;
    for (_, kind, p) in events {
        let out = if kind == 0 {
            stream.push_kinematics(p)
        } else {
            stream
                .push_depth(p.stamp_ns, &depth(p.stamp_ns))
                .expect("a depth");
            stream.push_tracked(p)
        }
        .expect("accepted");
        if out.offset.is_some() {
            outcome = out.offset;
        }
    }
    let Some(OffsetOutcome::Found {
        offset_ns, signal, ..
    }) = outcome
    else {
        panic!("no offset: {outcome:?}");
    };
    assert_eq!(signal, OffsetSignal::ImageMotion);
    // 2 ms steps online, with the sub-step refinement.
    assert!(
        (offset_ns - LATENCY_NS).abs() <= 4_000_000,
        "offset {:.1} ms",
        offset_ns as f64 / 1e6
    );
}
