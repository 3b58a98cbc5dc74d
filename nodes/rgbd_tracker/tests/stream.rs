//! The node's logic (`rgbd_tracker::stream`): matching images with depths by stamp, the
//! restart after repeated failures, and the second track with all pixels.

use metriscope_sim::{Scenario, SimConfig, SimFrame, Simulation};
use nalgebra::Isometry3;
use rgbd_tracker::{
    Camera, DualTracker, Frame, HighlightMask, KeyframePolicy, Odometry, RestartingOdometry,
    StaleFrame, StampMatcher, TrackError, Tracker,
};

#[test]
fn images_and_depths_pair_by_stamp_newest_first_within_a_bound() {
    let mut m: StampMatcher<&str, u32> = StampMatcher::new(4);
    assert!(m.take().is_none(), "nothing yet");
    m.push_image(10, "i10");
    m.push_image(20, "i20");
    m.push_image(30, "i30");
    assert!(m.take().is_none(), "no depth yet");
    m.push_depth(20, 20);
    // The newest common stamp; the older image can no longer be used, the newer waits.
    assert_eq!(m.take(), Some(Ok((20, "i20", 20))));
    assert_eq!(m.waiting(), (1, 0));
    m.push_depth(10, 10);
    assert_eq!(m.waiting(), (1, 1));
    // A depth for an image already dropped never pairs.
    assert!(m.take().is_none());
    // Newer pairs win over older ones.
    m.push_depth(30, 30);
    m.push_image(40, "i40");
    m.push_depth(40, 40);
    assert_eq!(m.take(), Some(Ok((40, "i40", 40))));
    assert_eq!(m.waiting(), (0, 0), "everything older went");
    // A stream without its partner keeps at most `capacity` items, the newest.
    for s in 50..60 {
        m.push_image(s, "i");
    }
    assert_eq!(m.waiting(), (4, 0));
    m.push_depth(55, 55);
    assert!(m.take().is_none(), "image 55 was dropped for newer ones");
    m.push_depth(58, 58);
    assert_eq!(m.take(), Some(Ok((58, "i", 58))));
    // A pair older than the last one taken is refused by name.
    m.push_image(45, "late");
    m.push_depth(45, 45);
    let e = m.take().expect("matched").expect_err("stale pair accepted");
    assert_eq!(
        e,
        StaleFrame {
            stamp: 45,
            last: 58
        }
    );
    assert!(
        e.to_string().contains("not after the last tracked one"),
        "{e}"
    );
}

fn frames(n: usize) -> (Camera, Vec<SimFrame>) {
    let mut sim = Simulation::new(SimConfig {
        scenario: Scenario::Abdomen,
        seed: 3,
        frames: n,
        width: 160,
        height: 128,
        ..SimConfig::default()
    })
    .expect("sim");
    let cam = *sim.camera();
    (cam, (0..n).map(|i| sim.render(i)).collect())
}

const K: f32 = 2.5;

fn frame(cam: &Camera, f: &SimFrame) -> Frame {
    let d: Vec<f32> = f.depth.iter().map(|v| v * K).collect();
    Frame::new(cam, &f.rgb, &d, 3).expect("frame")
}

/// A frame that cannot track against the sequence: another frame's image with its depth
/// turned upside down (rows reversed), so geometry and appearance disagree everywhere.
fn broken(cam: &Camera, f: &SimFrame) -> Frame {
    let mut d: Vec<f32> = f.depth.iter().map(|v| v * K).collect();
    let w = cam.width as usize;
    let rows: Vec<Vec<f32>> = d.chunks(w).rev().map(<[f32]>::to_vec).collect();
    d = rows.concat();
    Frame::new(cam, &f.rgb, &d, 3).expect("frame")
}

fn odometry(max_failures: usize) -> RestartingOdometry {
    RestartingOdometry::new(
        Odometry::new(Tracker::default(), KeyframePolicy::default()),
        max_failures,
    )
}

/// The true motion from frame a to frame b in the tracked unit (depth × K).
fn true_step(fs: &[SimFrame], a: usize, b: usize) -> Isometry3<f64> {
    let mut m = fs[a].camera_pose.inverse() * fs[b].camera_pose;
    m.translation.vector *= f64::from(K);
    m
}

#[test]
fn the_odometry_restarts_after_max_failures_in_a_row_at_the_last_good_pose() {
    let (cam, fs) = frames(8);
    let mut odo = odometry(3);
    for f in &fs[..3] {
        odo.push(frame(&cam, f)).expect("tracks");
    }
    let good = odo.pose();
    // Three failures in a row; the third restarts.
    for n in 1..=3 {
        let e = odo
            .push(broken(&cam, &fs[3]))
            .expect_err("a broken frame tracked");
        assert_eq!((e.failures, e.restarted), (n, n == 3), "{e}");
        assert!(matches!(e.error, TrackError::Failed(_)), "{e}");
        assert_eq!(odo.pose(), good, "a failure keeps the last good pose");
        if n == 3 {
            assert!(
                e.to_string()
                    .contains("3 failures in a row: odometry restarted")
            );
        }
    }
    // The next frame starts a new keyframe at the last good pose ...
    let restarted = odo.push(frame(&cam, &fs[4])).expect("restarts");
    assert_eq!(restarted, good);
    // ... and the one after moves on from it by the true motion 4 → 5. Tolerance: the
    // tracker is within 1 % of the path on true depth (tests/sim_tracking.rs); the step
    // is about a millimetre, so 0.05 of it (and 0.1° of rotation) is loose for a right
    // step and tight for the step 2 → 5 a missed restart would give.
    let next = odo.push(frame(&cam, &fs[5])).expect("tracks");
    let step = restarted.inverse() * next;
    let truth = true_step(&fs, 4, 5);
    let err = (step.translation.vector - truth.translation.vector).norm();
    assert!(
        err < 0.05 * truth.translation.vector.norm().max(1e-4),
        "step off by {err:e} for {:e}",
        truth.translation.vector.norm()
    );
    assert!((step.rotation.inverse() * truth.rotation).angle() < 0.1f64.to_radians());
}

#[test]
fn failures_that_are_not_in_a_row_do_not_restart() {
    let (cam, fs) = frames(6);
    let mut odo = odometry(2);
    odo.push(frame(&cam, &fs[0])).expect("first");
    for i in 1..6 {
        let e = odo
            .push(broken(&cam, &fs[i]))
            .expect_err("broken frame tracked");
        assert_eq!((e.failures, e.restarted), (1, false), "frame {i}: {e}");
        odo.push(frame(&cam, &fs[i])).expect("tracks");
    }
    // Never restarted: the last pose is the composed motion 0 → 5, not a restart pose.
    let truth = true_step(&fs, 0, 5);
    let err = (odo.pose().translation.vector - truth.translation.vector).norm();
    assert!(err < 0.05 * truth.translation.vector.norm(), "{err:e}");
}

#[test]
fn with_highlights_masked_both_tracks_run_and_without_only_one() {
    let (cam, fs) = frames(3);
    let tracker = || Tracker::default();
    let mask = HighlightMask {
        threshold: 245,
        dilation: 2,
    };
    let off = HighlightMask {
        threshold: 256,
        dilation: 0,
    };
    assert!(mask.is_on() && !off.is_on());
    let mut dual = DualTracker::new(tracker(), KeyframePolicy::default(), mask, 5);
    let mut single = DualTracker::new(tracker(), KeyframePolicy::default(), off, 5);
    for f in &fs {
        let d: Vec<f32> = f.depth.iter().map(|v| v * K).collect();
        let both = dual.track(&cam, &f.rgb, &d);
        let one = single.track(&cam, &f.rgb, &d);
        assert!(both.main.is_ok() && one.main.is_ok());
        assert!(one.with_highlights.is_none());
        // With all pixels, the same as the unmasked single track.
        assert_eq!(
            both.with_highlights.expect("second track").expect("tracks"),
            one.main.expect("tracks")
        );
    }
    // Bad input is each track's error and no tracking failure: it does not count
    // towards a restart.
    let short = dual.track(&cam, &fs[0].rgb, &fs[0].depth[..10]);
    for r in [short.main, short.with_highlights.expect("second track")] {
        let e = r.expect_err("short depth accepted");
        assert!(matches!(e.error, TrackError::Input(_)), "{e}");
        assert!(e.to_string().contains("depth has 10 values"), "{e}");
        assert_eq!((e.failures, e.restarted), (0, false));
    }
    // Everything masked (threshold 0): the main track has no valid depth, the all-pixel
    // track still tracks.
    let mut all_masked = DualTracker::new(
        tracker(),
        KeyframePolicy::default(),
        HighlightMask {
            threshold: 0,
            dilation: 0,
        },
        5,
    );
    let d: Vec<f32> = fs[0].depth.iter().map(|v| v * K).collect();
    let r = all_masked.track(&cam, &fs[0].rgb, &d);
    let e = r.main.expect_err("tracked without depth");
    assert!(e.to_string().contains("depth values are valid"), "{e}");
    assert!(r.with_highlights.expect("second track").is_ok());
}

#[test]
fn the_two_trackings_on_two_threads_give_exactly_what_they_give_in_turn() {
    let (cam, fs) = frames(4);
    let mask = HighlightMask {
        threshold: 200,
        dilation: 2,
    };
    let dual = || DualTracker::new(Tracker::default(), KeyframePolicy::default(), mask, 5);
    let (mut in_turn, mut side_by_side) = (dual(), dual().parallel(true));
    for (i, f) in fs.iter().enumerate() {
        let d: Vec<f32> = f.depth.iter().map(|v| v * K).collect();
        // A frame with a short depth in the middle: each track's input error, in both.
        let d = if i == 2 { d[..10].to_vec() } else { d };
        let a = in_turn.track(&cam, &f.rgb, &d);
        let b = side_by_side.track(&cam, &f.rgb, &d);
        assert!(a.with_highlights.is_some());
        assert_eq!(a, b, "frame {i}");
    }
}
