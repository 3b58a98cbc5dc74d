//! The stereo chain on a rendered textured plane: a link carries a scale through a known
//! motion, the chain gives each moving frame its own scale while the depth's unit drifts
//! from frame to frame, and the stream waits for the camera, the offset and the
//! kinematics, drops (and counts) what overflows, and refuses bad input by name.

use ddso_scale::kinematic_stereo::MatchMiss;
use ddso_scale::stereo_chain::{
    ChainLink, FrameScale, ReferenceMiss, ScaleSource, StereoChain, StereoChainConfig,
    StereoFilter, StereoFrame, StereoMiss, StereoStream, chain_scale,
};
use ddso_scale::{PoseHistory, StampedPose};
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion};

mod common;
use common::{H, Plane, W, camera};

fn in_unit(depth: &[f32], unit: f64) -> Vec<f32> {
    depth
        .iter()
        .map(|&z| (f64::from(z) / unit) as f32)
        .collect()
}

#[test]
fn a_link_carries_the_scale_through_a_known_motion() {
    let (cam, plane) = (camera(), Plane::new());
    let (_, depth_t) = plane.render(&cam, &Isometry3::identity());
    let turn = UnitQuaternion::from_rotation_matrix(&Rotation3::from_euler_angles(0.0, 0.02, 0.0));
    let pose_j = Isometry3::from_parts(Translation3::new(0.003, 0.001, 0.002), turn);
    let (_, depth_j) = plane.render(&cam, &pose_j);
    // Frame j's depth in a unit of 1/50 m, frame t's in 1/40 m: the link must find 1/40.
    let (unit_t, unit_j) = (1.0 / 40.0, 1.0 / 50.0);
    let (rel_t, rel_j) = (in_unit(&depth_t, unit_t), in_unit(&depth_j, unit_j));
    let t_to_j = pose_j.inverse();
    // Each pixel lands on the nearest pixel of j, ±0.5 px: on this plane (depth changes
    // by 0.33 % a pixel at 50 mm) ±0.17 % either way, and the median of a thousand is
    // far closer; 0.5 % bounds it. A guess 5 % off moves the landing by 5 % of the
    // ≈ 9 px parallax, less than a pixel.
    for guess in [unit_t, unit_t * 1.05, unit_t / 1.05] {
        let s = chain_scale(&cam, &rel_t, &rel_j, &t_to_j, unit_j, guess, 4, 100).expect("a scale");
        assert!(
            (s / unit_t - 1.0).abs() < 0.005,
            "{s} for {unit_t}, guess {guess}"
        );
    }
    // The scale carried is the earlier frame's: 10 % more there, 10 % more here (the
    // translation's depth term, 2 mm of 50 mm, is in metres and does not scale: it
    // takes 0.4 % off).
    let s =
        chain_scale(&cam, &rel_t, &rel_j, &t_to_j, unit_j * 1.1, unit_t, 4, 100).expect("a scale");
    assert!((s / (unit_t * 1.1) - 1.0).abs() < 0.01, "{s}");
    // No valid depth in j, or sizes that disagree: none.
    let none = vec![f32::NAN; W * H];
    assert_eq!(
        chain_scale(&cam, &rel_t, &none, &t_to_j, unit_j, unit_t, 4, 100),
        None
    );
    assert_eq!(
        chain_scale(&cam, &rel_t[..100], &rel_j, &t_to_j, unit_j, unit_t, 4, 100),
        None
    );
}

const FRAME_NS: i64 = 40_000_000;
const FRAMES: usize = 16;

/// The scope slides 0.5 mm a frame along x, with a small turn, over the plane; the
/// depth of frame i comes in the unit (1/40 m)·(1 + 2 %·i) (a network's drifting unit).
/// A frame of [`sequence`]: stamp, RGB8 image, relative depth, and its unit (m).
type SequenceFrame = (i64, Vec<u8>, Vec<f32>, f64);

fn sequence() -> (Vec<SequenceFrame>, PoseHistory) {
    render_along((0..FRAMES).map(|i| {
        Isometry3::from_parts(
            Translation3::new(0.0005 * i as f64, 0.0001 * i as f64, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.001 * i as f64, 0.0),
        )
    }))
}

/// Frame i at pose i of `poses`, one frame period apart, with the kinematics sampled at
/// the frames; depth units as in [`sequence`].
fn render_along(poses: impl Iterator<Item = Isometry3<f64>>) -> (Vec<SequenceFrame>, PoseHistory) {
    let (cam, plane) = (camera(), Plane::new());
    let mut kinematics = PoseHistory::new(1000);
    let mut frames = Vec::new();
    for (i, pose) in poses.enumerate() {
        let stamp = 1_000_000_000 + i as i64 * FRAME_NS;
        let (rgb, depth) = plane.render(&cam, &pose);
        let unit = (1.0 / 40.0) * (1.0 + 0.02 * i as f64);
        frames.push((stamp, rgb, in_unit(&depth, unit), unit));
        kinematics
            .push(StampedPose {
                stamp_ns: stamp,
                pose,
            })
            .expect("a pose");
    }
    (frames, kinematics)
}

/// Every frame of `frames` through a chain with `cfg`, the kinematics at offset 0.
fn run_chain(
    frames: &[SequenceFrame],
    kinematics: &PoseHistory,
    cfg: &StereoChainConfig,
) -> Vec<FrameScale> {
    let mut chain = StereoChain::new(camera(), cfg.clone()).expect("config");
    frames
        .iter()
        .map(|(stamp, rgb, depth, _)| {
            let f = StereoFrame::new(*stamp, rgb, depth.clone(), W, H, cfg).expect("a frame");
            chain.push(f, kinematics, 0).expect("valid input")
        })
        .collect()
}

/// The index of a stereo frame's reference in `frames` (None for any other source).
fn reference_index(frames: &[SequenceFrame], f: &FrameScale) -> Option<usize> {
    match f.source {
        Some(ScaleSource::Stereo { reference_ns, .. }) => Some(
            frames
                .iter()
                .position(|x| x.0 == reference_ns)
                .expect("a frame"),
        ),
        _ => None,
    }
}

#[test]
fn the_chain_gives_each_moving_frame_its_own_scale() {
    let (frames, kinematics) = sequence();
    for link in [ChainLink::LatestStereo, ChainLink::FixedStep] {
        let cfg = StereoChainConfig {
            stereo_every: 4,
            link,
            // Exact poses: nothing to smooth.
            smoothing_samples: 0,
            ..StereoChainConfig::default()
        };
        let got = run_chain(&frames, &kinematics, &cfg);
        // Stereo needs 3 mm: from frame 6 on (0.5 mm a frame), tried on every 4th frame,
        // so the first stereo scale is frame 8's, the next 12's. The others link back:
        // latest_stereo to the stereo frame before them; fixed_step to the frame 5 back,
        // which has a scale only from 8 on (so 9–11 and 14–15, whose links are 4–6 and
        // 9–10, have none).
        for (i, f) in got.iter().enumerate() {
            let from = match link {
                ChainLink::LatestStereo => (i >= 8).then(|| i - i % 4),
                ChainLink::FixedStep => (i >= 13).then(|| i - 5),
                ChainLink::FixedStepOrNearest | ChainLink::RecentMean => {
                    unreachable!("their own tests")
                }
            };
            let unit = frames[i].3;
            if i >= 8 && i % 4 == 0 {
                assert!(
                    matches!(f.source, Some(ScaleSource::Stereo { .. })),
                    "{link:?} frame {i}: {f:?}"
                );
                assert_eq!(f.links, 0);
            } else if let Some(j) = from.filter(|&j| got[j].scale.is_some()) {
                assert_eq!(
                    f.source,
                    Some(ScaleSource::Chained {
                        from_ns: frames[j].0
                    }),
                    "{link:?} frame {i} chains from frame {j}"
                );
                assert_eq!(f.links as usize, i % 4, "{link:?} frame {i}");
            } else {
                assert_eq!(f.scale, None, "{link:?} frame {i}: {f:?}");
                continue;
            }
            // Stereo within 1 % (its unit tests), a link adds under 0.5 %.
            let s = f.scale.expect("a scale");
            assert!(
                (s / unit - 1.0).abs() < 0.015,
                "{link:?} frame {i}: {s} for {unit}"
            );
        }
        // The unit drifts 2 % a frame: a chain that only held the last scale would be 6 %
        // off three frames on.
        let last_chained = got
            .iter()
            .rposition(|f| matches!(f.source, Some(ScaleSource::Chained { .. })))
            .expect("a chained frame");
        assert!(last_chained >= 11, "{link:?}");
    }
    // fixed_step with stereo_every and chain_step sharing a factor: refused.
    let err = StereoChain::new(
        camera(),
        StereoChainConfig {
            stereo_every: 10,
            link: ChainLink::FixedStep,
            ..StereoChainConfig::default()
        },
    )
    .expect_err("10 and 5");
    assert!(err.to_string().contains("no common factor"), "{err}");
}

#[test]
fn the_stream_waits_for_its_inputs_and_refuses_bad_ones() {
    let (frames, kinematics) = sequence();
    let cfg = StereoChainConfig {
        stereo_every: 4,
        smoothing_samples: 2,
        ..StereoChainConfig::default()
    };
    let frame = |i: usize| {
        let (stamp, rgb, depth, _) = &frames[i];
        StereoFrame::new(*stamp, rgb, depth.clone(), W, H, &cfg).expect("a frame")
    };
    let mut stream = StereoStream::new(cfg.clone(), 100, 1000).expect("config");
    let err = stream.push_frame(frame(0)).expect_err("no camera yet");
    assert!(err.to_string().contains("before any camera"), "{err}");
    stream.set_camera(camera()).expect("a camera");
    let other = metriscope_camera::Camera::pinhole(W as u32, H as u32, 100.0, 100.0, 79.5, 63.5);
    let err = stream.set_camera(other).expect_err("another camera");
    assert!(err.to_string().contains("camera changed"), "{err}");

    // Frames and half the kinematics, no offset: nothing comes out.
    let poses: Vec<StampedPose> = kinematics.iter().copied().collect();
    let mut out = Vec::new();
    for p in &poses[..8] {
        out.extend(stream.push_kinematics(*p).expect("kinematics"));
    }
    for i in 0..FRAMES {
        out.extend(stream.push_frame(frame(i)).expect("a frame"));
    }
    assert!(out.is_empty(), "{out:?}");
    // With the offset, the frames with two samples after them: 0–5.
    out.extend(stream.set_offset(0).expect("offset"));
    assert_eq!(out.len(), 6, "{out:?}");
    for p in &poses[8..] {
        out.extend(stream.push_kinematics(*p).expect("kinematics"));
    }
    assert_eq!(out.len(), FRAMES - 2);
    out.extend(stream.finish(0).expect("the end"));
    let stamps: Vec<i64> = out.iter().map(|f| f.stamp_ns).collect();
    let want: Vec<i64> = frames.iter().map(|f| f.0).collect();
    assert_eq!(stamps, want, "every frame once, in order");
    assert!(out[12].scale.is_some());
    assert_eq!(stream.dropped(), 0);

    // With an offset margin of one frame a frame also waits for the kinematics a frame
    // later (the chain reads its motion there too): 0–4.
    let margin = StereoChainConfig {
        reference_offset_margin_ns: FRAME_NS,
        ..cfg.clone()
    };
    let mut waiting = StereoStream::new(margin, 100, 1000).expect("config");
    waiting.set_camera(camera()).expect("a camera");
    let mut early = Vec::new();
    for p in &poses[..8] {
        early.extend(waiting.push_kinematics(*p).expect("kinematics"));
    }
    for i in 0..FRAMES {
        early.extend(waiting.push_frame(frame(i)).expect("a frame"));
    }
    early.extend(waiting.set_offset(0).expect("offset"));
    assert_eq!(early.len(), 5, "{early:?}");

    // Out of order, the wrong size.
    let err = stream.push_frame(frame(3)).expect_err("an old frame");
    assert!(err.to_string().contains("is not after"), "{err}");
    let small = StereoFrame::new(
        9_000_000_000,
        &[0; 32 * 32 * 3],
        vec![1.0; 32 * 32],
        32,
        32,
        &cfg,
    )
    .expect("a small frame");
    let err = stream.push_frame(small).expect_err("the wrong size");
    assert!(
        err.to_string().contains("32×32, the camera 160×128"),
        "{err}"
    );
    let err =
        StereoFrame::new(0, &frames[0].1, vec![1.0; 10], W, H, &cfg).expect_err("a short depth");
    assert!(err.to_string().contains("10 pixels"), "{err}");

    // More frames waiting than allowed: the oldest go, counted.
    let mut stream = StereoStream::new(cfg.clone(), 3, 1000).expect("config");
    stream.set_camera(camera()).expect("a camera");
    for i in 0..5 {
        assert!(stream.push_frame(frame(i)).expect("a frame").is_empty());
    }
    assert_eq!((stream.pending(), stream.dropped()), (3, 2));
    let rest = stream.finish(0).expect("the end");
    assert_eq!(rest.first().map(|f| f.stamp_ns), Some(frames[2].0));

    for (bad, what) in [
        (
            StereoChainConfig {
                stereo_every: 0,
                ..cfg.clone()
            },
            "stereo_every",
        ),
        (
            StereoChainConfig {
                min_baseline_m: f64::NAN,
                ..cfg.clone()
            },
            "min_baseline",
        ),
        (
            StereoChainConfig {
                reference_offset_margin_ns: -1,
                ..cfg.clone()
            },
            "stereo_reference_offset_margin",
        ),
        (
            StereoChainConfig {
                reference_max_offset_error: f64::NAN,
                ..cfg.clone()
            },
            "stereo_reference_max_offset_error",
        ),
    ] {
        let err = StereoStream::new(bad, 10, 10).expect_err("a bad config");
        assert!(err.to_string().contains(what), "{err}");
    }
}

#[test]
fn the_smoothed_pose_at_a_stamp_is_the_smoothed_history_there() {
    // A curving, turning path sampled every 10 ms.
    let mut h = PoseHistory::new(1000);
    for i in 0..60 {
        let t = i as f64 * 0.01;
        h.push(StampedPose {
            stamp_ns: (t * 1e9) as i64,
            pose: Isometry3::from_parts(
                Translation3::new(0.01 * t.sin(), 0.02 * t * t, 0.001 * i as f64),
                UnitQuaternion::from_euler_angles(0.3 * t, -0.1 * t, 0.05 * (3.0 * t).sin()),
            ),
        })
        .expect("a pose");
    }
    let whole = h.smoothed(5);
    // At samples, between them, and near both ends (where the window shrinks).
    for stamp in [
        0,
        3_000_000,
        10_000_000,
        215_000_000,
        400_000_000,
        587_000_000,
        590_000_000,
    ] {
        let (a, b) = (
            whole.at(stamp).expect("inside"),
            h.smoothed_at(stamp, 5).expect("inside"),
        );
        assert!(
            (a.translation.vector - b.translation.vector).norm() < 1e-15
                && a.rotation.angle_to(&b.rotation) < 1e-12,
            "at {stamp}: {a:?} against {b:?}"
        );
    }
    assert_eq!(h.smoothed_at(600_000_000, 5), None, "after the last sample");
    assert_eq!(h.samples_after(585_000_000), 1);
}

#[test]
fn a_prior_range_searches_around_the_previous_frames_scale() {
    let (frames, kinematics) = sequence();
    let run = |prior_range: Option<f64>| {
        let cfg = StereoChainConfig {
            stereo_every: 4,
            link: ChainLink::LatestStereo,
            smoothing_samples: 0,
            prior_range,
            ..StereoChainConfig::default()
        };
        run_chain(&frames, &kinematics, &cfg)
    };
    // Frame 8 is the first stereo frame (no scale before it: a full search); frame 12's
    // previous frame, 11, has a scale chained from 8, so frame 12 searches around it.
    let free = run(None);
    let wide = run(Some(1.25));
    let unit = |i: usize| frames[i].3;
    for (i, f) in wide.iter().enumerate().skip(8) {
        let s = f.scale.expect("a scale");
        assert!(
            (s / unit(i) - 1.0).abs() < 0.015,
            "frame {i}: {s} for {}",
            unit(i)
        );
    }
    assert!(matches!(wide[12].source, Some(ScaleSource::Stereo { .. })));
    // Without a prior frame 12 finds its own unit, 1.6 % above frame 11's.
    let s12_free = free[12].scale.expect("frame 12");
    assert!((s12_free / unit(12) - 1.0).abs() < 0.01, "{s12_free}");
    assert!(matches!(free[12].source, Some(ScaleSource::Stereo { .. })));
    // A window too narrow for that step (±0.5 % around frame 11's scale) does not hold
    // frame 12 at the prior: every pixel's best match lies at the window's edge, which
    // matching refuses, so frame 12 has no stereo scale and is chained instead. (Pixels
    // whose own scale lies outside a window are lost the same way: in a deep view, whose
    // pixels' scales spread with a wrong relief, a narrow window keeps those near the
    // prior.)
    let narrow = run(Some(1.005));
    assert_eq!(
        narrow[12].source,
        Some(ScaleSource::Chained {
            from_ns: frames[8].0
        }),
        "{:?}",
        narrow[12]
    );
    let s12 = narrow[12].scale.expect("frame 12, chained");
    assert!((s12 / unit(12) - 1.0).abs() < 0.015, "{s12}");
    // A range must be a factor above 1.
    for bad in [1.0, f64::NAN, 0.5] {
        let err = StereoChain::new(
            camera(),
            StereoChainConfig {
                prior_range: Some(bad),
                ..StereoChainConfig::default()
            },
        )
        .expect_err("a bad prior range");
        assert!(err.to_string().contains("stereo_prior_range"), "{err}");
    }
}

#[test]
fn a_window_is_whole_where_the_samples_around_a_stamp_each_have_their_neighbours() {
    // Samples every 10 ms from 0 to 100 ms (11 of them); windows of ±2 samples.
    let mut h = PoseHistory::new(100);
    for i in 0..11 {
        h.push(StampedPose {
            stamp_ns: i * 10_000_000,
            pose: Isometry3::translation(0.001 * i as f64, 0.0, 0.0),
        })
        .expect("a pose");
    }
    let ms = 1_000_000;
    // Sample 2 has samples 0–4 around it; a stamp between 1 and 2 reads sample 1 too,
    // whose window lacks a sample before it. At the far end sample 8 reaches 10, 9 does
    // not; outside the history nothing is read.
    for (stamp, whole) in [
        (20 * ms, true),
        (25 * ms, true),
        (15 * ms, false),
        (0, false),
        (80 * ms, true),
        (85 * ms, false),
        (90 * ms, false),
        (-5 * ms, false),
        (105 * ms, false),
    ] {
        assert_eq!(h.whole_window_at(stamp, 2), whole, "at {} ms", stamp / ms);
    }
    // With no smoothing every stamp inside the history is whole.
    assert!(h.whole_window_at(0, 0) && h.whole_window_at(95 * ms, 0));
    assert!(!h.whole_window_at(105 * ms, 0));
}

#[test]
fn stereo_takes_no_frame_without_a_whole_smoothing_window() {
    let (frames, kinematics) = sequence();
    let run = |whole_window: bool| {
        let cfg = StereoChainConfig {
            stereo_every: 1,
            link: ChainLink::LatestStereo,
            // The kinematics are sampled at the frames: ±2 samples is ±2 frames (the path
            // is straight and turns at a constant rate, so smoothing leaves it as it is).
            smoothing_samples: 2,
            whole_window,
            // Any reference, so that only the window decides.
            reference_spacing: 0,
            ..StereoChainConfig::default()
        };
        run_chain(&frames, &kinematics, &cfg)
    };
    let reference_of = |f: &FrameScale| reference_index(&frames, f);
    // Without the rule every stereo frame takes frame 0, whose smoothed pose is sample 0
    // alone (the first, 3 mm from it, is frame 7), and the last frames are stereo frames
    // too.
    let shrunk = run(false);
    let first = shrunk
        .iter()
        .position(|f| reference_of(f).is_some())
        .expect("a stereo frame");
    assert!((6..=7).contains(&first), "first stereo frame {first}");
    assert_eq!(reference_of(&shrunk[first]), Some(0));
    assert!(reference_of(&shrunk[FRAMES - 1]).is_some());
    // With it, references start at frame 2 (the first with two samples before it), so
    // stereo frames start 6 frames later; frames 14 and 15, without two samples after
    // them, are chained.
    let whole = run(true);
    let mut stereo = 0;
    for (i, f) in whole.iter().enumerate() {
        if let Some(j) = reference_of(f) {
            assert!(j >= 2 && (8..=13).contains(&i), "frame {i} from {j}");
            stereo += 1;
        }
    }
    assert!(stereo >= 4, "{stereo} stereo frames among 8–13");
    for i in [14, 15] {
        assert!(
            matches!(whole[i].source, Some(ScaleSource::Chained { .. })),
            "frame {i}: {:?}",
            whole[i]
        );
        assert_eq!(whole[i].stereo_miss, Some(StereoMiss::PartialWindow));
        let s = whole[i].scale.expect("chained");
        assert!((s / frames[i].3 - 1.0).abs() < 0.015, "frame {i}: {s}");
    }
}

#[test]
fn stereo_frames_do_not_share_a_reference() {
    let (frames, kinematics) = sequence();
    let run = |reference_spacing: usize| {
        let cfg = StereoChainConfig {
            stereo_every: 1,
            link: ChainLink::LatestStereo,
            smoothing_samples: 0,
            reference_spacing,
            ..StereoChainConfig::default()
        };
        run_chain(&frames, &kinematics, &cfg)
            .iter()
            .enumerate()
            .filter_map(|(i, got)| {
                let j = reference_index(&frames, got)?;
                let (s, unit) = (got.scale.expect("a stereo scale"), frames[i].3);
                assert!((s / unit - 1.0).abs() < 0.015, "frame {i}: {s} for {unit}");
                Some((i, j))
            })
            .collect::<Vec<_>>()
    };
    // The scope moves steadily, so the oldest frame has the most motion: without spacing
    // every stereo frame takes frame 0.
    let shared = run(0);
    assert!(shared.len() >= 8, "{shared:?}");
    assert!(shared.iter().all(|&(_, j)| j == 0), "{shared:?}");
    // With a spacing of 3 each reference is at least 3 frames after the last one, and
    // still at least 3 mm (6 frames) back.
    let spaced = run(3);
    assert!(spaced.len() >= 3, "{spaced:?}");
    for w in spaced.windows(2) {
        assert!(w[1].1 >= w[0].1 + 3, "{spaced:?}");
    }
    assert!(spaced.iter().all(|&(i, j)| i >= j + 6), "{spaced:?}");
}

#[test]
fn a_chain_no_stereo_frame_reached_links_to_the_nearest_frame_with_a_scale() {
    let (frames, kinematics) = sequence();
    // Stereo on frames 0, 7 and 14: frame 0 has nothing before it, 7 and 14 have frame
    // 0 3.6 mm and more back. Each stereo frame seeds one fixed-step chain of 5.
    let run = |link: ChainLink| {
        let cfg = StereoChainConfig {
            stereo_every: 7,
            link,
            smoothing_samples: 0,
            ..StereoChainConfig::default()
        };
        run_chain(&frames, &kinematics, &cfg)
    };
    let stereo_at = |got: &[FrameScale]| -> Vec<usize> {
        (0..FRAMES)
            .filter(|&i| matches!(got[i].source, Some(ScaleSource::Stereo { .. })))
            .collect()
    };
    let fixed = run(ChainLink::FixedStep);
    assert_eq!(stereo_at(&fixed), [7, 14]);
    let with_scale: Vec<usize> = (0..FRAMES).filter(|&i| fixed[i].scale.is_some()).collect();
    assert_eq!(with_scale, [7, 12, 14], "{fixed:?}");
    // Every frame from 7 on has one with the fallback: the fixed step where the frame 5
    // back has a scale (12 from 7, 13 from 8, …), else the newest frame with one.
    let nearest = run(ChainLink::FixedStepOrNearest);
    assert_eq!(stereo_at(&nearest), [7, 14]);
    for (i, f) in nearest.iter().enumerate() {
        let from = match f.source {
            Some(ScaleSource::Chained { from_ns }) => {
                Some(frames.iter().position(|x| x.0 == from_ns).expect("a frame"))
            }
            _ => None,
        };
        match i {
            0..=6 => assert_eq!(f.scale, None, "frame {i}"),
            7 | 14 => assert_eq!(from, None, "frame {i}"),
            8..=11 => assert_eq!(from, Some(i - 1), "frame {i}"),
            _ => assert_eq!(from, Some(i - 5), "frame {i}"),
        }
        if i >= 7 {
            // Links carry the drifting unit (2 % a frame) to within a link's error.
            let s = f.scale.expect("a scale");
            assert!((s / frames[i].3 - 1.0).abs() < 0.015, "frame {i}: {s}");
        }
    }
    // The stereo frames are the same; frame 12 keeps its link (its landing is placed
    // with frame 11's scale now, so its scale is not the same to the bit).
    for i in [7, 14] {
        assert_eq!(nearest[i].scale, fixed[i].scale, "frame {i}");
    }
    assert_eq!(nearest[12].source, fixed[12].source);
}

#[test]
fn a_stereo_try_without_a_scale_says_why() {
    let (frames, kinematics) = sequence();
    let cfg = StereoChainConfig {
        stereo_every: 1,
        link: ChainLink::LatestStereo,
        smoothing_samples: 0,
        ..StereoChainConfig::default()
    };
    let got = run_chain(&frames, &kinematics, &cfg);
    // Frame 0 has nothing before it. Frames 1–5 have frame 0 at most (0.5, 0.1) mm a
    // frame away, under the 3 mm least baseline: the exact kinematics give that
    // longest baseline to rounding.
    assert_eq!(
        got[0].stereo_miss,
        Some(StereoMiss::NoReference(ReferenceMiss::NoEarlierFrame))
    );
    for (i, f) in got.iter().enumerate().take(6).skip(1) {
        let expected = 0.0005f64.hypot(0.0001) * i as f64;
        match f.stereo_miss {
            Some(StereoMiss::NoReference(ReferenceMiss::Baseline { longest_m })) => assert!(
                (longest_m - expected).abs() < 1e-12,
                "frame {i}: {longest_m} m for {expected}"
            ),
            other => panic!("frame {i}: {other:?}"),
        }
    }
    // From frame 6 on, a try is either a stereo frame or says why not: the spacing of 3
    // keeps a stereo frame's successors from its reference's neighbours, the nearer
    // ones under 3 mm away, and at 3 mm (frame 6) a 10 % change of scale moves a pixel
    // 1.8 px, under the least parallax of 2 px, so that too few pixels match.
    let (mut stereo, mut spaced, mut too_few) = (0, 0, 0);
    for (i, f) in got.iter().enumerate().skip(6) {
        match (f.source, f.stereo_miss) {
            (Some(ScaleSource::Stereo { .. }), None) => stereo += 1,
            (_, Some(StereoMiss::NoReference(ReferenceMiss::Baseline { longest_m }))) => {
                assert!(longest_m < cfg.min_baseline_m, "frame {i}: {longest_m}");
                spaced += 1;
            }
            (_, Some(StereoMiss::Matching(MatchMiss::TooFewPixels(t)))) => {
                assert!(t.matched < cfg.stereo.min_pixels, "frame {i}: {t:?}");
                assert!(t.no_parallax > t.tried() / 2, "frame {i}: {t:?}");
                too_few += 1;
            }
            other => panic!("frame {i}: {other:?}"),
        }
    }
    assert!(stereo >= 3 && spaced > 0 && too_few > 0, "{got:?}");
    // Only the tries say why: with stereo on every fourth frame the others say nothing.
    let every_4 = StereoChainConfig {
        stereo_every: 4,
        ..cfg.clone()
    };
    for (i, f) in run_chain(&frames, &kinematics, &every_4).iter().enumerate() {
        if i % 4 != 0 {
            assert_eq!(f.stereo_miss, None, "frame {i}");
        }
    }
    // A flat grey image: the reference rules pass and the coarse pass matches nothing,
    // every pixel too flat.
    let grey: Vec<SequenceFrame> = frames
        .iter()
        .map(|(stamp, rgb, depth, unit)| (*stamp, vec![128; rgb.len()], depth.clone(), *unit))
        .collect();
    let flat = run_chain(&grey, &kinematics, &cfg);
    for (i, f) in flat.iter().enumerate().skip(6) {
        match f.stereo_miss {
            Some(StereoMiss::Matching(MatchMiss::Coarse(tally))) => {
                assert_eq!(tally.flat, tally.tried(), "frame {i}: {tally:?}");
                assert!(tally.flat > 0);
            }
            Some(StereoMiss::NoReference(ReferenceMiss::Spacing)) => {
                panic!("frame {i}: no stereo frame, so no reference to space from")
            }
            other => panic!("frame {i}: {other:?}"),
        }
        // The reason reads as what failed.
        let text = f.stereo_miss.expect("a miss").to_string();
        assert!(text.contains("coarse pass matched 0 of"), "{text}");
    }
}

/// The scope slides 0.6 mm a frame along x up to frame 13, then 0.03 mm a frame (it has
/// all but stopped); depth units as in [`sequence`].
fn stopping_sequence() -> (Vec<SequenceFrame>, PoseHistory) {
    const KNEE: usize = 13;
    render_along((0..30).map(|i: usize| {
        let x = 0.0006 * i.min(KNEE) as f64 + 0.00003 * i.saturating_sub(KNEE) as f64;
        Isometry3::translation(x, 0.0, 0.0)
    }))
}

#[test]
fn a_reference_whose_baseline_follows_the_offset_is_refused() {
    let (frames, kinematics) = stopping_sequence();
    let run = |margin_ms: i64, offset_ms: i64| {
        let cfg = StereoChainConfig {
            stereo_every: 3,
            lookback: 10,
            // 2.5 mm: frame 18's baseline as read 15 ms late, 2.94 mm, still counts.
            min_baseline_m: 0.0025,
            smoothing_samples: 0,
            reference_spacing: 0,
            reference_offset_margin_ns: margin_ms * 1_000_000,
            reference_max_offset_error: 0.02,
            ..StereoChainConfig::default()
        };
        let mut chain = StereoChain::new(camera(), cfg.clone()).expect("config");
        frames
            .iter()
            .map(|(stamp, rgb, depth, _)| {
                let f = StereoFrame::new(*stamp, rgb, depth.clone(), W, H, &cfg).expect("a frame");
                chain
                    .push(f, &kinematics, offset_ms * 1_000_000)
                    .expect("valid input")
            })
            .collect::<Vec<_>>()
    };
    let error = |got: &[FrameScale], i: usize| got[i].scale.map(|s| s / frames[i].3 - 1.0);
    // The kinematics read 15 ms late. Frame 15 (stopped) against its reference, frame 5
    // (moving at 15 mm/s; 4.86 mm between them), reads a baseline short by 15 ms × 14.25
    // mm/s = 0.21 mm: a scale 4.4 % low, which the chain carries on to frames 20 and 25.
    // Frames 6, 9 and 12 and their references all move at 15 mm/s: the offset costs
    // them nothing.
    let plain = run(0, 15);
    assert_eq!(reference_index(&frames, &plain[15]), Some(5));
    let e = error(&plain, 15).expect("a stereo scale");
    assert!((e + 0.044).abs() < 0.01, "frame 15: {e:+.4}, not −0.044");
    for i in [20, 25] {
        assert_eq!(
            plain[i].links as usize,
            i - 15,
            "frame {i} carries frame 15's scale"
        );
        let e = error(&plain, i).expect("a chained scale");
        assert!(e < -0.03, "frame {i}: {e:+.4}");
    }
    // With a margin of 10 ms its baseline changes by ±10 ms × 14.25 mm/s, 2.9 %, over the
    // 2 % allowed, and it is not taken, nor is any other from the knee on; the moving
    // frames' do not change and are taken as before, at the wrong offset and the right.
    for offset_ms in [15, 0] {
        let gated = run(10, offset_ms);
        for (i, j) in [(6, 0), (9, 0), (12, 2)] {
            assert_eq!(reference_index(&frames, &gated[i]), Some(j), "frame {i}");
        }
        for (i, f) in gated.iter().enumerate().skip(13) {
            assert_eq!(reference_index(&frames, f), None, "frame {i}");
        }
    }
    // What stops carries the moving frames' scales: stereo within 1 %, and at most three
    // links of 5 frames from frame 12 to 27, each within 0.5 % (the link's lateral error of
    // 0.2 mm moves its landing by under a pixel): within 2.5 %.
    let gated = run(10, 15);
    let mut carried = 0;
    for i in 13..frames.len() {
        if let Some(e) = error(&gated, i) {
            assert!(e.abs() < 0.025, "frame {i}: {e:+.4}");
            carried += 1;
        }
    }
    assert!(carried >= 8, "{carried} frames carried");
}

#[test]
fn a_reference_slower_than_the_least_speed_is_not_taken() {
    // The scope moves 0.5 mm a frame along x and 0.1 mm along y, 12.7 mm/s at 25 frames a
    // second, so every baseline is that fast whatever its length: a least speed of 10 mm/s
    // changes nothing, 15 mm/s refuses every reference, and the chain then has no scale.
    let (frames, kinematics) = sequence();
    let cfg = |speed: f64| StereoChainConfig {
        stereo_every: 4,
        smoothing_samples: 0,
        min_reference_speed_m_per_s: speed,
        ..StereoChainConfig::default()
    };
    let without = run_chain(&frames, &kinematics, &cfg(0.0));
    assert!(
        without
            .iter()
            .any(|f| matches!(f.source, Some(ScaleSource::Stereo { .. }))),
        "{without:?}"
    );
    assert_eq!(run_chain(&frames, &kinematics, &cfg(0.010)), without);
    let refused = run_chain(&frames, &kinematics, &cfg(0.015));
    assert!(refused.iter().all(|f| f.scale.is_none()), "{refused:?}");
    // Frame 8 on (3 mm back there is frame 2) the speed is what refuses them.
    for i in (8..FRAMES).step_by(4) {
        assert_eq!(
            refused[i].stereo_miss,
            Some(StereoMiss::NoReference(ReferenceMiss::Speed)),
            "frame {i}"
        );
    }
    // Not a speed: refused by name.
    let err = StereoChain::new(camera(), cfg(-0.001)).expect_err("a negative speed");
    assert!(
        err.to_string().contains("stereo_min_reference_speed"),
        "{err}"
    );
}

/// `n` frames of a slow sideways motion (0.5 mm a frame) rendered along the true poses,
/// and kinematics that put frame `bad` 0.4 mm further along x than it was (one sample's
/// jitter), so that its stereo baseline, and those that take it as reference, are off.
fn jittered_sequence(n: usize, bad: usize) -> (Vec<SequenceFrame>, PoseHistory) {
    let pose = |i: usize| {
        Isometry3::from_parts(
            Translation3::new(0.0005 * i as f64, 0.0001 * i as f64, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.001 * i as f64, 0.0),
        )
    };
    let (frames, _) = render_along((0..n).map(pose));
    let mut kinematics = PoseHistory::new(1000);
    for (i, f) in frames.iter().enumerate() {
        let jitter = if i == bad { 0.0004 } else { 0.0 };
        kinematics
            .push(StampedPose {
                stamp_ns: f.0,
                pose: Translation3::new(jitter, 0.0, 0.0) * pose(i),
            })
            .expect("a pose");
    }
    (frames, kinematics)
}

#[test]
fn a_vote_of_the_stereo_frames_outvotes_one_bad_baseline() {
    // 48 frames of `sequence`'s motion; the kinematics put frame 24 0.4 mm further along
    // x than it was (one sample's jitter), so that its stereo baseline, and those that
    // take it as reference, are 0.4 mm off a few mm: its scale ~10 % off.
    const N: usize = 48;
    const BAD: usize = 24;
    let (frames, kinematics) = jittered_sequence(N, BAD);
    let run = |vote_window: usize| {
        let cfg = StereoChainConfig {
            stereo_every: 4,
            smoothing_samples: 0,
            vote_window,
            ..StereoChainConfig::default()
        };
        run_chain(&frames, &kinematics, &cfg)
    };
    let error = |f: &FrameScale, i: usize| f.scale.map(|s| s / frames[i].3 - 1.0);
    // Without a vote the frames that chain from the bad stereo frame carry its error.
    let chain = run(0);
    let bad = error(&chain[BAD], BAD).expect("a stereo scale at the bad frame");
    assert!(bad.abs() > 0.05, "the bad baseline gives {:+.3}", bad);
    let carried = (BAD + 1..N)
        .filter(|&i| error(&chain[i], i).is_some_and(|e| e.abs() > 0.04))
        .count();
    assert!(carried >= 2, "{carried} frames carry the bad scale");
    // With a vote over 24 frames (6 stereo frames, some taking the bad one's pose as
    // a reference), every frame from the bad one on is within 1 % of its unit: stereo
    // within 1 % (the tests above), and each link adds under 0.5 %. A stereo frame keeps
    // its own scale in its source (what `/scale` carries as the raw ratio).
    let voted = run(24);
    for (i, f) in voted.iter().enumerate().skip(BAD) {
        let e = error(f, i).unwrap_or_else(|| panic!("frame {i} has no scale: {f:?}"));
        assert!(e.abs() < 0.01, "frame {i}: {e:+.4} ({f:?})");
        assert!(f.votes >= 2, "frame {i}: {f:?}");
        match f.source {
            Some(ScaleSource::Stereo { stereo, .. }) => {
                let own = chain[i].source.map(|s| match s {
                    ScaleSource::Stereo { stereo, .. } => stereo.scale,
                    _ => f64::NAN,
                });
                assert_eq!(Some(stereo.scale), own, "frame {i}");
            }
            Some(ScaleSource::Voted { stereo_frames, .. }) => {
                assert_eq!(stereo_frames, f.votes, "frame {i}")
            }
            other => panic!("frame {i}: {other:?}"),
        }
    }
    // Before any stereo frame there is nothing to vote with.
    assert!(voted[..8].iter().all(|f| f.scale.is_none() && f.votes == 0));
}

#[test]
fn recent_mean_links_mix_the_interleaved_chains() {
    // The vote test's sequence: frame 24's kinematic pose 0.4 mm off, so its stereo scale
    // is ~10 % off. With fixed_step every fifth frame after it (29, 34, 39) carries that
    // error while its neighbours do not: the scale jumps by ~10 % from frame to frame.
    const N: usize = 48;
    const BAD: usize = 24;
    let (frames, kinematics) = jittered_sequence(N, BAD);
    let run = |link: ChainLink| {
        let cfg = StereoChainConfig {
            stereo_every: 4,
            smoothing_samples: 0,
            link,
            ..StereoChainConfig::default()
        };
        run_chain(&frames, &kinematics, &cfg)
    };
    let error = |got: &[FrameScale], i: usize| got[i].scale.map(|s| s / frames[i].3 - 1.0);
    // Between consecutive chained frames (a stereo frame keeps its own scale either way).
    let chained = |f: &FrameScale| matches!(f.source, Some(ScaleSource::Chained { .. }));
    let largest_step = |got: &[FrameScale]| {
        (BAD + 1..N)
            .filter(|&i| chained(&got[i]) && chained(&got[i - 1]))
            .filter_map(|i| Some((error(got, i)? - error(got, i - 1)?).abs()))
            .fold(0.0f64, f64::max)
    };
    let fixed = run(ChainLink::FixedStep);
    let mean = run(ChainLink::RecentMean);
    let bad = error(&fixed, BAD).expect("a stereo scale at the bad frame");
    assert!(bad.abs() > 0.05, "the bad baseline gives {bad:+.3}");
    assert!(
        largest_step(&fixed) > 0.05,
        "fixed_step: {}",
        largest_step(&fixed)
    );
    // Each chained frame averages the five before it, so one bad scale enters with a
    // fifth of its error and is diluted further by the frames after; the stereo frames
    // after it (28, 32, …) pull the chained ones back. When this was written: 0.8 % at
    // most against 5.9 %; half the fixed step's jump is asked.
    assert!(
        largest_step(&mean) < largest_step(&fixed) / 2.0,
        "recent_mean {} against fixed_step {}",
        largest_step(&mean),
        largest_step(&fixed)
    );
    for (i, f) in mean.iter().enumerate() {
        match f.source {
            // Stereo is independent of the links: the same scales.
            Some(ScaleSource::Stereo { .. }) => {
                assert_eq!(f.scale, fixed[i].scale, "frame {i}")
            }
            Some(ScaleSource::Chained { from_ns }) => {
                // Named by the newest frame it was carried from: the one before it.
                assert_eq!(from_ns, frames[i - 1].0, "frame {i}");
                if i < BAD {
                    // Before the bad frame: within a link's error of the unit.
                    let e = error(&mean, i).expect("a scale");
                    assert!(e.abs() < 0.015, "frame {i}: {e:+.4}");
                }
            }
            Some(other) => panic!("frame {i}: {other:?}"),
            // Only before the first stereo scale.
            None => assert!(
                mean[i..]
                    .iter()
                    .any(|g| matches!(g.source, Some(ScaleSource::Stereo { .. }))),
                "frame {i} has no scale"
            ),
        }
    }
    // From the first stereo scale on every frame has one (fixed_step leaves the frames of
    // chains no stereo frame has reached without).
    let first = mean
        .iter()
        .position(|f| f.scale.is_some())
        .expect("a scale");
    assert!(mean[first..].iter().all(|f| f.scale.is_some()));
    assert!("recent_mean".parse::<ChainLink>() == Ok(ChainLink::RecentMean));
}

#[test]
fn a_filter_weighs_a_jittered_baseline_against_the_scale_carried_to_it() {
    // The vote test's sequence: frame 28's kinematic pose 0.4 mm off along x (a stereo
    // frame whose fixed-step chain, 8, 13, …, 23, already carries a scale).
    const N: usize = 48;
    const BAD: usize = 28;
    let (frames, kinematics) = jittered_sequence(N, BAD);
    let config = |filter: Option<StereoFilter>| StereoChainConfig {
        stereo_every: 4,
        smoothing_samples: 0,
        filter,
        ..StereoChainConfig::default()
    };
    let error = |f: &FrameScale, i: usize| f.scale.map(|s| s / frames[i].3 - 1.0);
    let chain = run_chain(&frames, &kinematics, &config(None));
    let bad = error(&chain[BAD], BAD).expect("a stereo scale at the bad frame");
    assert!(bad.abs() > 0.05, "the bad baseline gives {bad:+.3}");

    let f = StereoFilter::TUNED;
    let filtered = run_chain(&frames, &kinematics, &config(Some(f)));
    let own = |x: &FrameScale| match x.source {
        Some(ScaleSource::Stereo { stereo, .. }) => Some(stereo.scale),
        _ => None,
    };
    let step = StereoChainConfig::default().chain_step;
    for (i, x) in filtered.iter().enumerate() {
        // Stereo does not depend on the chain's scale (no prior range): the filter
        // takes the same stereo frames, and keeps each one's own scale in its source.
        assert_eq!(own(x), own(&chain[i]), "frame {i}");
        let Some(scale) = x.scale else {
            assert!(x.sigma.is_none(), "frame {i}: {x:?}");
            continue;
        };
        let sigma = x.sigma.expect("a filtered frame has a sigma");
        let parent = (i >= step)
            .then(|| &filtered[i - step])
            .filter(|p| p.scale.is_some());
        // What the frame `step` back carries here, recomputed through the public link,
        // its pixels placed with the previous frame's scale.
        let carried = parent.map(|p| {
            let s_p = p.scale.expect("a parent with a scale");
            let sigma_p = p.sigma.expect("a filtered parent has a sigma");
            let guess = filtered[i - 1].scale.unwrap_or(s_p);
            let motion = kinematics
                .smoothed_relative(frames[i - step].0, frames[i].0, 0)
                .expect("kinematics at both frames");
            let s = chain_scale(
                &camera(),
                &frames[i].2,
                &frames[i - step].2,
                &motion,
                s_p,
                guess,
                4,
                100,
            )
            .expect("the link holds on the plane");
            (s.ln(), sigma_p.powi(2) + f.link_sigma.powi(2))
        });
        match (carried, own(x)) {
            (Some((x_c, p)), Some(z)) => {
                // The update, re-derived: its variance r from the baseline to the
                // reference, the gain p / (p + r), the posterior (1 − gain)·p.
                let Some(ScaleSource::Stereo { reference_ns, .. }) = x.source else {
                    unreachable!()
                };
                let motion = kinematics
                    .smoothed_relative(reference_ns, frames[i].0, 0)
                    .expect("kinematics");
                let dt = (frames[i].0 - reference_ns) as f64 * 1e-9;
                let r = f.stereo_variance(motion.translation.vector.norm(), dt);
                let gain = p / (p + r);
                let expected = x_c + gain * (z.ln() - x_c);
                assert!(
                    (scale.ln() - expected).abs() < 1e-9,
                    "frame {i}: {scale} vs {}",
                    expected.exp()
                );
                assert!(
                    (sigma.powi(2) - (1.0 - gain) * p).abs() < 1e-12,
                    "frame {i}"
                );
            }
            (Some((x_c, p)), None) => {
                assert!((scale.ln() - x_c).abs() < 1e-9, "frame {i}");
                assert!((sigma.powi(2) - p).abs() < 1e-12, "frame {i}");
                assert!(
                    matches!(x.source, Some(ScaleSource::Chained { from_ns }) if from_ns == frames[i - step].0)
                );
            }
            (None, Some(z)) => assert_eq!(scale, z, "frame {i}: the first of its chain"),
            (None, None) => panic!("frame {i} has a scale from nowhere: {x:?}"),
        }
    }
    // The jittered frame's own scale (about 6.5 mm to its reference over 0.52 s:
    // variance (0.18/6.5)² + (0.22/12.5)² + 1 %², σ ≈ 3.4 %) meets the scale carried from
    // frame 8, the last stereo frame of its fixed-step chain, through four links (frame
    // 8's 4 mm over 0.32 s, σ ≈ 4.9 %, plus four link variances of 1 %²): the gain is
    // about 0.7, so the filter keeps about 0.7 of the jitter's error, and the frames
    // chained from it carry that. [0.55, 0.85] leaves room for the error the carried
    // scale brings (0.1–0.2 %) and the stereo frames referenced to the jittered pose.
    let worst_after = (BAD..N)
        .filter_map(|i| error(&filtered[i], i))
        .fold(0.0f64, |m, e| m.max(e.abs()));
    let worst_chain = (BAD..N)
        .filter_map(|i| error(&chain[i], i))
        .fold(0.0f64, |m, e| m.max(e.abs()));
    assert!(
        (0.55 * worst_chain..0.85 * worst_chain).contains(&worst_after),
        "filtered frames from {BAD} on are up to {worst_after:.4} off; the chain's {worst_chain:.4}"
    );
    // With links that carry nothing (a huge link variance) a stereo frame's scale is its own.
    let forgetful = run_chain(
        &frames,
        &kinematics,
        &config(Some(StereoFilter {
            link_sigma: 10.0,
            ..f
        })),
    );
    for (i, x) in forgetful.iter().enumerate() {
        if let Some(z) = own(x) {
            assert!(
                (x.scale.expect("a stereo frame has a scale") / z - 1.0).abs() < 1e-4,
                "frame {i}: {x:?}"
            );
        }
    }
}

#[test]
fn a_filter_that_cannot_run_is_refused_by_name() {
    let f = StereoFilter::TUNED;
    for (cfg, name) in [
        (
            StereoChainConfig {
                filter: Some(StereoFilter { floor: 0.0, ..f }),
                ..StereoChainConfig::default()
            },
            "stereo_filter_floor",
        ),
        (
            StereoChainConfig {
                filter: Some(StereoFilter {
                    jitter_m: f64::NAN,
                    ..f
                }),
                ..StereoChainConfig::default()
            },
            "stereo_filter_jitter",
        ),
        (
            StereoChainConfig {
                filter: Some(f),
                vote_window: 30,
                ..StereoChainConfig::default()
            },
            "stereo_vote_window",
        ),
        (
            StereoChainConfig {
                filter: Some(f),
                link: ChainLink::LatestStereo,
                ..StereoChainConfig::default()
            },
            "fixed_step",
        ),
    ] {
        let e = StereoChain::new(camera(), cfg).expect_err(name).to_string();
        assert!(e.contains(name), "{name}: {e}");
    }
}
