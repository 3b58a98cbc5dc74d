//! The node's logic (`ddso_scale::stream`), fed as the node feeds it: poses in arrival
//! order, on a synthetic motion whose scale and kinematics–video offset are known.

use ddso_scale::{
    DdsoConfig, DdsoError, DepthMedians, OfflineStream, OffsetOutcome, OffsetSearch, OffsetSource,
    OnlineStream, PoseHistory, StampedPose, offline, online, pair_motions,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// Metres per depth unit of the tracked poses.
const SCALE: f64 = 0.27;
/// Kinematics stamped this late (ns): the offset to find.
const LATENCY_NS: i64 = 30_000_000;
const FRAME_NS: i64 = 40_000_000;
const KIN_NS: i64 = 10_000_000;

/// The true camera pose at `t` (s): a few millimetres of smooth translation and a few
/// degrees of rotation about changing axes, so that the offset and scale are observable.
fn truth(t: f64) -> Isometry3<f64> {
    let p = Vector3::new(
        0.012 * (0.9 * t).sin(),
        0.008 * (1.3 * t + 0.4).sin(),
        0.006 * (0.7 * t + 1.0).sin(),
    );
    let r = UnitQuaternion::from_scaled_axis(Vector3::new(
        0.10 * (1.1 * t).sin(),
        0.08 * (0.8 * t + 0.3).sin(),
        0.05 * (1.7 * t).sin(),
    ));
    Isometry3::from_parts(Translation3::from(p), r)
}

fn secs(ns: i64) -> f64 {
    ns as f64 / 1e9
}

/// The kinematic sample stamped `stamp`: the pose of `LATENCY_NS` earlier.
fn kinematic(stamp: i64) -> StampedPose {
    StampedPose {
        stamp_ns: stamp,
        pose: truth(secs(stamp - LATENCY_NS)),
    }
}

/// A tracked pose at image stamp `stamp`, translation in depth units, of the motion
/// `lag_ns` in the past (0: the true one).
fn tracked(stamp: i64, lag_ns: i64) -> StampedPose {
    let mut pose = truth(secs(stamp - lag_ns));
    pose.translation.vector /= SCALE;
    StampedPose {
        stamp_ns: stamp,
        pose,
    }
}

/// Arrival order: each frame's tracked pose arrives 15 ms after its stamp, kinematics at
/// their stamps; `frames` frames from 0, kinematics from `kin_start` to 0.3 s past the
/// last frame.
enum Input {
    Kinematics(StampedPose),
    Tracked(StampedPose),
}

fn arrivals(frames: usize, kin_start: i64) -> Vec<(i64, Input)> {
    let end = frames as i64 * FRAME_NS + 300_000_000;
    let mut v: Vec<(i64, Input)> = (0..)
        .map(|k| kin_start + k * KIN_NS)
        .take_while(|&s| s <= end)
        .map(|s| (s, Input::Kinematics(kinematic(s))))
        .collect();
    v.extend((0..frames as i64).map(|i| {
        let s = i * FRAME_NS;
        (s + 15_000_000, Input::Tracked(tracked(s, 0)))
    }));
    v.sort_by_key(|(t, _)| *t);
    v
}

/// The same estimates, or the first that differs: stamps, windows and validity exactly;
/// scales to `rel` (online, the jitter variance comes from the kinematic samples received
/// so far, not from the whole sequence's, so it differs in the last digits).
fn assert_same(a: &[ddso_scale::Estimate], b: &[ddso_scale::Estimate], rel: f64) {
    assert_eq!(a.len(), b.len(), "estimate counts");
    let close = |x: f64, y: f64| (x.is_nan() && y.is_nan()) || (x - y).abs() <= rel * y.abs();
    if let Some(i) = (0..a.len()).find(|&i| {
        let (x, y) = (&a[i], &b[i]);
        (x.stamp_ns, x.window, x.valid) != (y.stamp_ns, y.window, y.valid)
            || !close(x.scale, y.scale)
            || !close(x.raw_ratio, y.raw_ratio)
    }) {
        panic!("estimate {i} differs: {:?} against {:?}", a[i], b[i]);
    }
}

fn search(warmup: usize) -> OffsetSearch {
    OffsetSearch {
        enabled: true,
        warmup,
        max_offset_ns: 200_000_000,
    }
}

#[test]
fn online_waits_for_the_warm_up_then_gives_what_the_batch_filter_gives() {
    let cfg = DdsoConfig::default();
    let mut stream = OnlineStream::new(cfg.clone(), search(60)).expect("stream");
    let (mut estimates, mut outcome, mut tracked_in) = (Vec::new(), None, 0usize);
    let mut kin = PoseHistory::new(100_000);
    let mut all_tracked = Vec::new();
    for (_, input) in arrivals(200, 0) {
        let out = match input {
            Input::Kinematics(p) => {
                kin.push(p).expect("in order");
                stream.push_kinematics(p)
            }
            Input::Tracked(p) => {
                tracked_in += 1;
                all_tracked.push(p);
                stream.push_tracked(p)
            }
        }
        .expect("accepted");
        if tracked_in < 60 {
            assert!(
                out.estimates.is_empty() && out.offset.is_none(),
                "during the warm-up"
            );
            assert!(stream.warming_up());
        }
        if let Some(o) = out.offset {
            assert!(outcome.is_none(), "the offset is estimated once");
            assert_eq!(tracked_in, 60, "at the end of the warm-up");
            outcome = Some(o);
        }
        assert!(out.uncovered.is_empty());
        estimates.extend(out.estimates);
    }
    let Some(OffsetOutcome::Found {
        offset_ns, source, ..
    }) = outcome
    else {
        panic!("no offset: {outcome:?}");
    };
    assert_eq!(
        source,
        OffsetSource::Tracked,
        "no poses with highlights came"
    );
    // The search runs in 2 ms steps with a sub-step refinement.
    assert!(
        (offset_ns - LATENCY_NS).abs() <= 2_000_000,
        "offset {offset_ns}"
    );
    assert_eq!(stream.offset_ns(), offset_ns);
    // Every frame but the first has its estimate, and they are exactly the causal
    // filter's over the whole sequence at that offset.
    assert_eq!(estimates.len(), 199);
    let batch = online(
        &all_tracked,
        &kin,
        &DepthMedians::default(),
        offset_ns,
        &cfg,
    )
    .expect("batch");
    assert_same(&estimates, &batch, 1e-6);
    let last = estimates.last().expect("estimates");
    assert!(last.valid, "{last:?}");
    // Exact kinematics: only the offset's residual error (≤ 2 ms of a ≤ 20 mm/s motion)
    // separates the estimate from the truth.
    assert!(
        (last.scale / SCALE - 1.0).abs() < 0.01,
        "scale {}",
        last.scale
    );
}

#[test]
fn the_offset_comes_from_the_poses_with_highlights_when_nearly_every_frame_has_one() {
    // `/tracker/pose` shows the motion 40 ms late (as if the masked tracking lagged), the
    // poses with highlights the true one: which was used shows in the offset found.
    let run = |with_highlights_every: Option<usize>| {
        let mut stream = OnlineStream::new(DdsoConfig::default(), search(60)).expect("stream");
        let mut outcome = None;
        for (_, input) in arrivals(120, 0) {
            let out = match input {
                Input::Kinematics(p) => stream.push_kinematics(p),
                Input::Tracked(p) => {
                    let i = (p.stamp_ns / FRAME_NS) as usize;
                    if with_highlights_every.is_some_and(|n| !i.is_multiple_of(n)) {
                        stream.push_with_highlights(p).expect("with highlights");
                    }
                    stream.push_tracked(tracked(p.stamp_ns, 40_000_000))
                }
            }
            .expect("accepted");
            outcome = outcome.or(out.offset);
        }
        match outcome {
            Some(OffsetOutcome::Found {
                offset_ns, source, ..
            }) => (offset_ns, source),
            other => panic!("{other:?}"),
        }
    };
    // All but every 20th frame (95 %): the poses with highlights.
    let (offset, source) = run(Some(20));
    assert_eq!(source, OffsetSource::WithHighlights);
    assert!((offset - LATENCY_NS).abs() <= 2_000_000, "{offset}");
    // Half of the frames: not enough, the tracked poses (40 ms late, so 40 ms less).
    let (offset, source) = run(Some(2));
    assert_eq!(source, OffsetSource::Tracked);
    assert!(
        (offset - (LATENCY_NS - 40_000_000)).abs() <= 2_000_000,
        "{offset}"
    );
}

#[test]
fn a_still_warm_up_keeps_the_configured_offset() {
    let cfg = DdsoConfig {
        time_offset_ns: 12_000_000,
        ..DdsoConfig::default()
    };
    let mut stream = OnlineStream::new(cfg, search(20)).expect("stream");
    let still = Isometry3::identity();
    let mut outcome = None;
    for k in 0..300 {
        let out = stream
            .push_kinematics(StampedPose {
                stamp_ns: k * KIN_NS,
                pose: still,
            })
            .expect("kinematics");
        outcome = outcome.or(out.offset);
        if k % 4 == 0 && k < 200 {
            let out = stream
                .push_tracked(StampedPose {
                    stamp_ns: k * KIN_NS,
                    pose: still,
                })
                .expect("tracked");
            outcome = outcome.or(out.offset);
        }
    }
    assert_eq!(
        outcome,
        Some(OffsetOutcome::NotEnoughMotion {
            frames: 20,
            used_ns: 12_000_000
        })
    );
    assert_eq!(stream.offset_ns(), 12_000_000);
}

#[test]
fn a_pose_out_of_order_is_refused_and_the_stream_goes_on() {
    let no_search = OffsetSearch {
        enabled: false,
        warmup: 0,
        max_offset_ns: 0,
    };
    let mut stream = OnlineStream::new(DdsoConfig::default(), no_search).expect("stream");
    stream.push_tracked(tracked(80_000_000, 0)).expect("first");
    let e = stream
        .push_tracked(tracked(40_000_000, 0))
        .expect_err("accepted an older pose");
    assert_eq!(
        e,
        DdsoError::OutOfOrder {
            stamp: 40_000_000,
            previous: 80_000_000
        }
    );
    assert!(e.to_string().contains("not after the previous one"), "{e}");
    stream
        .push_tracked(tracked(120_000_000, 0))
        .expect("goes on");
    assert_eq!(stream.pending(), 2);
    let mut bad = kinematic(0);
    bad.pose.translation.vector.x = f64::NAN;
    assert_eq!(
        stream.push_kinematics(bad).expect_err("NaN accepted"),
        DdsoError::NonFinite(0)
    );
    let out = stream
        .push_kinematics(kinematic(200_000_000))
        .expect("goes on");
    // Kinematics begin after both frames: both are named, neither has an estimate.
    assert_eq!(out.uncovered, vec![120_000_000]);
    assert!(out.estimates.is_empty());
}

#[test]
fn frames_before_the_kinematics_begin_are_named_and_the_rest_get_estimates() {
    let no_search = OffsetSearch {
        enabled: false,
        warmup: 0,
        max_offset_ns: 0,
    };
    let cfg = DdsoConfig {
        time_offset_ns: LATENCY_NS,
        ..DdsoConfig::default()
    };
    let mut stream = OnlineStream::new(cfg, no_search).expect("stream");
    let (mut uncovered, mut estimates) = (Vec::new(), Vec::new());
    // Kinematics start 1 s into the video.
    for (_, input) in arrivals(100, 1_000_000_000) {
        let out = match input {
            Input::Kinematics(p) => stream.push_kinematics(p),
            Input::Tracked(p) => stream.push_tracked(p),
        }
        .expect("accepted");
        uncovered.extend(out.uncovered);
        estimates.extend(out.estimates);
    }
    // Frames stamped before 1 s − 30 ms (looked up 30 ms later) have no kinematics: frames
    // 1–24 (frame 0 never has a pair). Frame 25 is covered but no earlier frame is, so it
    // has no pair either; frame 26 pairs with it.
    let expected: Vec<i64> = (1..=25).map(|i| i * FRAME_NS).collect();
    assert_eq!(uncovered, expected);
    assert_eq!(estimates.len(), 99 - expected.len());
    assert!(estimates.last().is_some_and(|e| e.valid));
}

#[test]
fn offline_gives_the_centred_filter_with_the_offset_from_any_poses_with_highlights() {
    let cfg = DdsoConfig::default();
    let mut stream = OfflineStream::new(cfg.clone(), search(0)).expect("stream");
    let mut kin = PoseHistory::new(100_000);
    let mut all_tracked = Vec::new();
    for (_, input) in arrivals(150, 0) {
        match input {
            Input::Kinematics(p) => {
                kin.push(p).expect("in order");
                stream.push_kinematics(p).expect("kinematics");
            }
            Input::Tracked(p) => {
                // Poses with highlights for a third of the frames only: offline, any.
                if (p.stamp_ns / FRAME_NS).rem_euclid(3) == 0 {
                    stream.push_with_highlights(p).expect("with highlights");
                }
                let lagged = tracked(p.stamp_ns, 40_000_000);
                all_tracked.push(lagged);
                stream.push_tracked(lagged).expect("tracked");
            }
        }
    }
    let r = stream.finish().expect("finish");
    let Some(OffsetOutcome::Found {
        offset_ns, source, ..
    }) = r.offset
    else {
        panic!("{:?}", r.offset);
    };
    assert_eq!(source, OffsetSource::WithHighlights);
    assert!((offset_ns - LATENCY_NS).abs() <= 1_000_000, "{offset_ns}");
    assert_eq!((r.covered_pairs, r.tracked_pairs), (149, 149));
    let pairs = pair_motions(
        &all_tracked,
        &kin,
        &DepthMedians::default(),
        offset_ns,
        &cfg,
    );
    assert_same(&r.estimates, &offline(&pairs, &cfg).expect("offline"), 0.0);
}

/// A tracker that loses frames 80–86 and restarts: frame 87 becomes a new keyframe at the
/// last good pose (frame 79's), as `rgbd_tracker` restarts after `max_failures` failures,
/// so its poses from then on are offset by the motion it missed.
fn restarting_track(frames: usize) -> Vec<StampedPose> {
    let (lost, resumed) = (80i64, 87i64);
    let last_good = tracked(79 * FRAME_NS, 0).pose;
    let restart = tracked(resumed * FRAME_NS, 0).pose;
    (0..frames as i64)
        .filter(|i| !(lost..resumed).contains(i))
        .map(|i| {
            let p = tracked(i * FRAME_NS, 0);
            if i < lost {
                p
            } else {
                StampedPose {
                    stamp_ns: p.stamp_ns,
                    pose: last_good * restart.inverse() * p.pose,
                }
            }
        })
        .collect()
}

/// No pair spans a tracking restart: with exact kinematics every estimate stays at the
/// true scale, online and offline, and the frame after the gap is named. With the gap
/// rule switched off (`max_gap_frames` larger than the gap) the pairs across the restart
/// read the camera as still while the arm moved: the check that the rule is what keeps
/// them out.
#[test]
fn no_pair_spans_a_tracking_restart() {
    let frames = 200;
    let track = restarting_track(frames);
    let mut kin = PoseHistory::new(100_000);
    for (_, input) in arrivals(frames, 0) {
        if let Input::Kinematics(p) = input {
            kin.push(p).expect("in order");
        }
    }
    let worst = |estimates: &[ddso_scale::Estimate]| {
        estimates
            .iter()
            .filter(|e| e.valid)
            .map(|e| (e.scale / SCALE - 1.0).abs())
            .fold(0.0f64, f64::max)
    };
    for pairing in [
        ddso_scale::Pairing::Fixed,
        ddso_scale::Pairing::TrackedMotion,
    ] {
        let cfg = DdsoConfig {
            pairing,
            time_offset_ns: LATENCY_NS,
            ..DdsoConfig::default()
        };
        let off = DdsoConfig {
            max_gap_frames: 100.0,
            ..cfg.clone()
        };
        let pairs = pair_motions(&track, &kin, &DepthMedians::default(), LATENCY_NS, &cfg);
        // One pair per tracked frame but the first and the one after the gap.
        assert_eq!(pairs.len(), track.len() - 2, "{pairing:?}");
        assert!(pairs.iter().all(|p| p.stamp_ns != 87 * FRAME_NS));
        let offline_est = offline(&pairs, &cfg).expect("offline");
        let online_est =
            online(&track, &kin, &DepthMedians::default(), LATENCY_NS, &cfg).expect("online");
        // Exact kinematics and poses. The only error is the jitter the energy ratio
        // subtracts, measured from the samples' second differences: on this smooth motion
        // (≤ 0.015 m/s², 10 ms samples) about 1e-6 mm², against ≥ 9 mm² per pair: ≤ 1e-6.
        assert!(
            worst(&offline_est) < 1e-6,
            "{pairing:?} offline {}",
            worst(&offline_est)
        );
        assert!(
            worst(&online_est) < 1e-6,
            "{pairing:?} online {}",
            worst(&online_est)
        );
        // Without the rule, the pairs across the restart are far off. (On these exact
        // data the filter's outlier rejection still drops them; under a real arm's
        // jitter it cannot tell them from the rest.)
        let ratio_error = |pairs: &[ddso_scale::PairMotion]| {
            pairs
                .iter()
                .map(|p| (p.ratio() / SCALE - 1.0).abs())
                .fold(0.0f64, f64::max)
        };
        // A pair's own ratio carries the subtracted jitter against its own motion, which
        // for a pair of one frame (the first after the gap) can be 0.1 mm: ≤ 1e-4.
        assert!(
            ratio_error(&pairs) < 1e-4,
            "{pairing:?} {}",
            ratio_error(&pairs)
        );
        let across = pair_motions(&track, &kin, &DepthMedians::default(), LATENCY_NS, &off);
        assert_eq!(across.len(), track.len() - 1);
        assert!(
            ratio_error(&across) > 0.3,
            "{pairing:?}: the restart did not matter ({})",
            ratio_error(&across)
        );
    }
    // The node's streams say which frame came after the gap, and find the offset.
    let mut stream = OnlineStream::new(DdsoConfig::default(), search(60)).expect("stream");
    let mut after_gap = Vec::new();
    let mut kept = track.iter().peekable();
    for (_, input) in arrivals(frames, 0) {
        let out = match input {
            Input::Kinematics(p) => stream.push_kinematics(p),
            // The lost frames never arrive; the others arrive as the restarted track.
            Input::Tracked(p) => match kept.peek() {
                Some(k) if k.stamp_ns == p.stamp_ns => {
                    stream.push_tracked(*kept.next().expect("peeked"))
                }
                _ => continue,
            },
        }
        .expect("accepted");
        after_gap.extend(out.after_gap);
    }
    assert_eq!(after_gap, vec![87 * FRAME_NS]);
    assert!(
        (stream.offset_ns() - LATENCY_NS).abs() <= 2_000_000,
        "offset {}",
        stream.offset_ns()
    );
}
