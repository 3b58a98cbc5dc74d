//! DDSO with the shipped depth network: on six simulated sequences none of the weights
//! were trained on, the tracker runs on the network's relative depth as the pipeline
//! ships it (`rgbd_tracker`'s `DualTracker` with `TrackerConfig::network_depth`: specular
//! highlights left out, the frames tracked a second time with all pixels for the time
//! offset, each track restarting after five failures in a row), the kinematics carry a
//! real arm's error (the simulator's default) and are delayed by a further 40 ms, and the
//! pipeline must recover the time offset to within one frame and the true scale (median
//! over frames of median(GT depth) / median(relative depth)) to within a guard. These six
//! scenes chose the highlight mask, the photometric weight and the filter's settings:
//! they are tuning scenes, and their numbers are tuning numbers. With the simulator's old,
//! gentle kinematics the filter of the time met 3 % here; under a real arm's error it
//! does not (README, "DDSO scale"). An ignored test prints the error by cause.
//!
//! The held-out checks run the same chain on test scenes of `fatty`, a style nothing was
//! trained or tuned on, face-on `wall` views included, and score the network's depth
//! against a flat depth as well (README, "Held-out checks").

use std::path::Path;

use ddso_scale::{
    DdsoConfig, DepthMedians, PoseHistory, StampedPose, estimate_time_offset, offline, pair_motions,
};
use metriscope_depthnet::inference::DepthEstimator;
use metriscope_eval::poses::{Alignment, evaluate};
use metriscope_sim::{Scenario, SimConfig, Simulation, Style, seeds};
use rgbd_tracker::stream::DualTracker;
use rgbd_tracker::{HighlightMask, KeyframePolicy, Tracker, TrackerConfig};

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The added kinematics delay (on top of the simulator's own latency, 0–50 ms per seed).
const DELAY_NS: i64 = 40_000_000;

/// Frames per simulated sequence.
const FRAMES: usize = 150;

/// What the tracker is given as depth.
#[derive(Debug, Clone, Copy, PartialEq)]
enum DepthSource {
    /// The pipeline: the shipped network's relative depth with the highlights left out
    /// (`HIGHLIGHTS`), and all pixels for the offset poses.
    Network,
    /// The network's depth with all pixels (the pipeline before highlights were masked).
    NetworkAllPixels,
    /// Ground-truth depth divided by each frame's true scale: the network's drifting unit
    /// with the true relief (separates the relief's errors from the drift's).
    TruthInNetworkUnits,
    /// Ground truth with its relief changed to this log-log slope about each frame's
    /// median (a network's compressed, < 1, or stretched relief without its other
    /// errors), in the network's drifting unit, highlights masked as for `Network`.
    TruthWithRelief(f64),
}

/// The pipeline's highlight mask (`rgbd_tracker` `highlight_threshold: 245`,
/// `highlight_dilation: 2`).
const HIGHLIGHTS: HighlightMask = HighlightMask {
    threshold: 245,
    dilation: 2,
};

/// No mask (a threshold above 255).
const NO_MASK: HighlightMask = HighlightMask {
    threshold: 256,
    dilation: 0,
};

/// `rgbd_tracker`'s `max_failures`: after this many failures in a row the odometry
/// restarts from its last good pose.
const MAX_FAILURES: usize = 5;

struct Run {
    frame_ns: f64,
    /// The simulator's latency plus `DELAY_NS`.
    true_offset_ns: i64,
    frames: usize,
    failures: usize,
    tracked: Vec<StampedPose>,
    /// The poses the time offset is estimated from: `rgbd_tracker`'s
    /// `/tracker/pose_with_highlights` for `Network`, else `tracked`.
    offset_poses: Vec<StampedPose>,
    /// What a perfect tracker would output: the true camera motion, each step in its
    /// frame's network unit (divided by that frame's true scale).
    ideal: Vec<StampedPose>,
    kinematics: PoseHistory,
    /// Per-frame median(GT depth) / median(network depth), by image stamp.
    true_scales: Vec<f64>,
    stamps: Vec<i64>,
    /// The true camera pose of every frame, by image stamp.
    camera_poses: Vec<nalgebra::Isometry3<f64>>,
    /// The network's depth on each frame against the truth.
    depth: Vec<DepthScore>,
    /// The median of the depth the tracker was given, per frame (DDSO's
    /// `rotation_correction`).
    depths: DepthMedians,
}

/// One frame's relative depth against the truth.
#[derive(Debug, Clone, Copy)]
struct DepthScore {
    /// Median-scaled Abs Rel of the prediction, and of a flat (constant) depth.
    abs_rel: f64,
    flat_abs_rel: f64,
    /// Least-squares slope of log(predicted) on log(true): 1 = right relief, 0 = flat.
    slope: f64,
}

impl DepthScore {
    /// Scores `pred` against `truth` (pairs with finite, positive truth and prediction).
    fn of(truth: &[f64], pred: &[f64]) -> Self {
        let scale = median(&mut truth.to_vec()) / median(&mut pred.to_vec());
        let flat = median(&mut truth.to_vec());
        let n = truth.len() as f64;
        let abs_rel = truth
            .iter()
            .zip(pred)
            .map(|(t, p)| (p * scale - t).abs() / t)
            .sum::<f64>()
            / n;
        let flat_abs_rel = truth.iter().map(|t| (flat - t).abs() / t).sum::<f64>() / n;
        let (lt, lp): (Vec<f64>, Vec<f64>) = truth
            .iter()
            .zip(pred)
            .map(|(t, p)| (t.ln(), p.ln()))
            .unzip();
        let (mt, mp) = (lt.iter().sum::<f64>() / n, lp.iter().sum::<f64>() / n);
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for (t, p) in lt.iter().zip(&lp) {
            sxy += (t - mt) * (p - mp);
            sxx += (t - mt) * (t - mt);
        }
        Self {
            abs_rel,
            flat_abs_rel,
            slope: sxy / sxx,
        }
    }
}

/// One rendered sequence with the shipped network's depth on every frame: what every
/// tracking of it shares.
struct Scene {
    cam: metriscope_camera::Camera,
    frame_ns: f64,
    /// The simulator's latency plus `DELAY_NS`.
    true_offset_ns: i64,
    frames: Vec<SceneFrame>,
    /// The kinematic camera poses, `DELAY_NS` late.
    kinematics: PoseHistory,
}

impl Scene {
    /// The index of the frame stamped `stamp_ns` (a stamp the chain gave back).
    fn index_of(&self, stamp_ns: i64) -> usize {
        self.frames
            .iter()
            .position(|f| f.stamp_ns == stamp_ns)
            .expect("a frame of the scene")
    }

    /// Frame `i` prepared for the stereo chain: its image and its network depth.
    fn stereo_frame(
        &self,
        i: usize,
        cfg: &ddso_scale::stereo_chain::StereoChainConfig,
    ) -> ddso_scale::stereo_chain::StereoFrame {
        let f = &self.frames[i];
        let (w, h) = (self.cam.width as usize, self.cam.height as usize);
        ddso_scale::stereo_chain::StereoFrame::new(
            f.stamp_ns,
            &f.rgb,
            f.relative.clone(),
            w,
            h,
            cfg,
        )
        .expect("an RGB8 frame and its depth")
    }
}

/// The root mean square of `values` (NaN for none).
fn rms(values: &[f64]) -> f64 {
    (values.iter().map(|e| e * e).sum::<f64>() / values.len() as f64).sqrt()
}

struct SceneFrame {
    stamp_ns: i64,
    rgb: Vec<u8>,
    depth: Vec<f32>,
    relative: Vec<f32>,
    camera_pose: nalgebra::Isometry3<f64>,
}

/// Renders `FRAMES` frames, predicts their depth with the shipped network and records the
/// kinematics `DELAY_NS` late.
fn render_scene(scenario: Scenario, style: Style, seed: u64) -> Scene {
    let weights =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../weights/mono_depth_sim.safetensors");
    let net = DepthEstimator::load(&weights, None).expect("shipped weights");
    let cfg = SimConfig {
        scenario,
        style,
        seed,
        frames: FRAMES,
        ..SimConfig::default()
    };
    let frame_ns = 1e9 / cfg.fps;
    let mut sim = Simulation::new(cfg).expect("sim");
    let cam = *sim.camera();
    let frames = (0..FRAMES)
        .map(|i| {
            let f = sim.render(i);
            let relative = net
                .predict(&f.rgb, cam.width as usize, cam.height as usize)
                .expect("depth");
            SceneFrame {
                stamp_ns: f.stamp_ns,
                rgb: f.rgb,
                depth: f.depth,
                relative,
                camera_pose: f.camera_pose,
            }
        })
        .collect();
    let true_offset_ns = (sim.kinematic_error.latency_s * 1e9).round() as i64 + DELAY_NS;
    let mut kinematics = PoseHistory::new(10_000);
    for j in sim.joint_samples() {
        kinematics
            .push(StampedPose {
                stamp_ns: j.stamp_ns + DELAY_NS,
                pose: sim.arm.camera_pose(&j.positions),
            })
            .expect("kinematics");
    }
    Scene {
        cam,
        frame_ns,
        true_offset_ns,
        frames,
        kinematics,
    }
}

/// Renders `FRAMES` frames, predicts their depth with the shipped network, tracks them
/// (on `depth`) and records the kinematics `DELAY_NS` late.
fn run(scenario: Scenario, seed: u64, tracker: TrackerConfig, depth: DepthSource) -> Run {
    run_styled(scenario, Style::Mottled, seed, tracker, depth)
}

/// [`run`] in an appearance style.
fn run_styled(
    scenario: Scenario,
    style: Style,
    seed: u64,
    tracker: TrackerConfig,
    depth: DepthSource,
) -> Run {
    track_scene(&render_scene(scenario, style, seed), tracker, depth)
}

/// Tracks a rendered scene as the node does, on `depth`.
fn track_scene(scene: &Scene, tracker: TrackerConfig, depth: DepthSource) -> Run {
    let frames = scene.frames.len();
    let cam = scene.cam;
    // The node's tracking: with the network's depth, one track without the highlights and
    // one with all pixels (for the offset), each restarting as the node does.
    let mask = if matches!(
        depth,
        DepthSource::Network | DepthSource::TruthWithRelief(_)
    ) {
        HIGHLIGHTS
    } else {
        NO_MASK
    };
    let mut tracking = DualTracker::new(
        Tracker::new(tracker),
        KeyframePolicy::default(),
        mask,
        MAX_FAILURES,
    );
    let mut offset_poses = Vec::new();
    let mut tracked = Vec::new();
    let mut camera_poses = Vec::new();
    let mut ideal: Vec<StampedPose> = Vec::new();
    let mut previous_truth: Option<nalgebra::Isometry3<f64>> = None;
    let mut true_scales = Vec::new();
    let mut stamps = Vec::new();
    let mut failures = 0;
    let mut scores = Vec::new();
    let mut depths = DepthMedians::default();
    for f in &scene.frames {
        let rel = &f.relative;
        let (gt, mut pr): (Vec<f64>, Vec<f64>) = f
            .depth
            .iter()
            .zip(rel)
            .filter(|(d, r)| d.is_finite() && **d > 0.0 && r.is_finite() && **r > 0.0)
            .map(|(&d, &r)| (f64::from(d), f64::from(r)))
            .unzip();
        let true_median = median(&mut gt.clone());
        scores.push(DepthScore::of(&gt, &pr));
        let true_scale = true_median / median(&mut pr);
        true_scales.push(true_scale);
        stamps.push(f.stamp_ns);
        camera_poses.push(f.camera_pose);
        let pose = match (ideal.last(), previous_truth) {
            (Some(last), Some(prev)) => {
                let mut step = prev.inverse() * f.camera_pose;
                step.translation.vector /= true_scale;
                last.pose * step
            }
            _ => nalgebra::Isometry3::identity(),
        };
        ideal.push(StampedPose {
            stamp_ns: f.stamp_ns,
            pose,
        });
        previous_truth = Some(f.camera_pose);
        let input: Vec<f32> = match depth {
            DepthSource::Network | DepthSource::NetworkAllPixels => rel.clone(),
            DepthSource::TruthInNetworkUnits => {
                f.depth.iter().map(|&d| d / true_scale as f32).collect()
            }
            DepthSource::TruthWithRelief(slope) => {
                let unit = true_median / true_scale;
                f.depth
                    .iter()
                    .map(|&d| (unit * (f64::from(d) / true_median).powf(slope)) as f32)
                    .collect()
            }
        };
        depths
            .push_depth(f.stamp_ns, &input)
            .expect("a depth with valid pixels");
        let poses = tracking.track(&cam, &f.rgb, &input);
        if let Some(Ok(pose)) = poses.with_highlights {
            offset_poses.push(StampedPose {
                stamp_ns: f.stamp_ns,
                pose,
            });
        }
        match poses.main {
            Ok(pose) => tracked.push(StampedPose {
                stamp_ns: f.stamp_ns,
                pose,
            }),
            Err(_) => failures += 1,
        }
    }
    if !matches!(
        depth,
        DepthSource::Network | DepthSource::TruthWithRelief(_)
    ) {
        offset_poses = tracked.clone();
    }
    Run {
        frame_ns: scene.frame_ns,
        true_offset_ns: scene.true_offset_ns,
        frames,
        failures,
        tracked,
        offset_poses,
        ideal,
        kinematics: scene.kinematics.clone(),
        true_scales,
        stamps,
        camera_poses,
        depth: scores,
        depths,
    }
}

/// The time offset `poses` give against the run's kinematics and its depth medians, as
/// the node finds it, and its correlation (searched over ±200 ms in 1 ms steps).
fn offset_of(r: &Run, poses: &[StampedPose]) -> Option<(i64, f64)> {
    offset_with(r, poses, &r.depths)
}

/// [`offset_of`] without depth medians: always from the rotation (before ADR 0019).
fn rotation_offset_of(r: &Run, poses: &[StampedPose]) -> Option<(i64, f64)> {
    offset_with(r, poses, &DepthMedians::default())
}

fn offset_with(r: &Run, poses: &[StampedPose], depths: &DepthMedians) -> Option<(i64, f64)> {
    estimate_time_offset(
        poses,
        &r.kinematics,
        depths,
        200_000_000,
        1_000_000,
        DdsoConfig::network_depth().max_gap_frames,
    )
    .map(|f| (f.offset_ns, f.correlation))
}

/// ATE of `poses` (one run's tracking) after Sim(3) alignment, % of the path.
fn ate_percent(r: &Run, poses: &[StampedPose]) -> f64 {
    let truth: Vec<_> = poses
        .iter()
        .map(|p| {
            let i = r
                .stamps
                .binary_search(&p.stamp_ns)
                .expect("a frame's stamp");
            r.camera_poses[i]
        })
        .collect();
    let first = truth[0].inverse();
    let truth: Vec<_> = truth.iter().map(|t| first * t).collect();
    let est: Vec<_> = poses.iter().map(|p| p.pose).collect();
    let (e, _) = evaluate(&est, &truth, Alignment::Sim3).expect("evaluate");
    e.ate_rmse_m / e.path_length_m * 100.0
}

/// DDSO's filtered scale on a run's `tracked` trajectory: the sequence's median, and the
/// median over valid estimates of |estimate / its own frame's true scale − 1|.
fn filtered_scale(r: &Run, tracked: &[StampedPose], offset: i64) -> (f64, f64) {
    filtered_scale_with(r, tracked, offset, &DdsoConfig::network_depth())
        .expect("no valid estimate")
}

/// [`filtered_scale`] with other DDSO settings; None without a valid estimate.
fn filtered_scale_with(
    r: &Run,
    tracked: &[StampedPose],
    offset: i64,
    dcfg: &DdsoConfig,
) -> Option<(f64, f64)> {
    let est = offline(
        &pair_motions(tracked, &r.kinematics, &r.depths, offset, dcfg),
        dcfg,
    )
    .expect("ddso");
    let mut valid: Vec<f64> = est.iter().filter(|e| e.valid).map(|e| e.scale).collect();
    if valid.is_empty() {
        return None;
    }
    let mut per_frame: Vec<f64> = est
        .iter()
        .filter(|e| e.valid)
        .map(|e| {
            let i = r
                .stamps
                .binary_search(&e.stamp_ns)
                .expect("estimate at an image stamp");
            (e.scale / r.true_scales[i] - 1.0).abs()
        })
        .collect();
    Some((median(&mut valid), median(&mut per_frame)))
}

const SCENES: [(Scenario, u64); 6] = [
    (Scenario::Abdomen, 71),
    (Scenario::Folds, 72),
    (Scenario::Abdomen, 73),
    (Scenario::Folds, 74),
    (Scenario::Cavity, 75),
    (Scenario::Abdomen, 76),
];

/// The filtered scale under a real arm's kinematic error, on these tuning scenes, was
/// +6.1, +2.0, +0.9, −5.9, +12.7 and +3.3 % when the pairing was frozen, and +0.9, −0.5,
/// +0.6, −1.8, −6.2 and +2.9 % with the rotation correction and the roll gate (ADR
/// 0015). The guard sits above both, so that either setting passes and a broken filter
/// does not.
const SCALE_GUARD: f64 = 0.15;

/// The pipeline as shipped: the offset from the all-pixel poses within one frame, the
/// filtered scale from the poses without highlights within the guard.
#[test]
fn network_depth_gives_the_offset_within_one_frame_and_a_guarded_scale() {
    let mut worst = 0.0f64;
    for (scenario, seed) in SCENES {
        let r = run(
            scenario,
            seed,
            TrackerConfig::network_depth(),
            DepthSource::Network,
        );
        assert!(
            r.tracked.len() >= r.frames * 9 / 10 && r.offset_poses.len() >= r.frames * 9 / 10,
            "{} failures",
            r.failures
        );
        let (offset, corr) = offset_of(&r, &r.offset_poses).expect("offset");
        let truth = median(&mut r.true_scales.clone());
        let (filtered, per_frame) = filtered_scale(&r, &r.tracked, offset);
        let err = filtered / truth - 1.0;
        eprintln!(
            "{scenario:?} {seed}: offset {:.1} ms (true {:.0}, correlation {corr:.3}); \
             filtered scale {:+.2} % from the true one (per frame {:.1} %)",
            offset as f64 / 1e6,
            r.true_offset_ns as f64 / 1e6,
            err * 100.0,
            per_frame * 100.0
        );
        assert!(
            ((offset - r.true_offset_ns) as f64).abs() <= r.frame_ns,
            "{scenario:?} {seed}: offset {offset} ns"
        );
        worst = worst.max(err.abs());
    }
    assert!(
        worst <= SCALE_GUARD,
        "filtered scale off by up to {:.2} %",
        worst * 100.0
    );
}

/// Test scenes in `fatty`, a style used neither for training the shipped weights nor for
/// tuning anything, with a real arm's kinematic error (the simulator's default): two of
/// each scene, the face-on `wall` included, from seed `first`. Settings were frozen
/// before a block was run. Used up: 5801–5808 (chose between two weight sets), 5821–5828
/// (seen while the node's restart was brought into this harness), 5831–5838 and
/// 5901–5908 (they chose to leave DDSO's rotation correction off: ADR 0014), 5911–5918
/// (scored with the correction off, and on for information, before the roll gate; ADR
/// 0015). `held_out_blocks_used_up` prints the last three.
fn held_out_block(first: u64) -> [(Scenario, u64); 8] {
    let scenes = [
        Scenario::Wall,
        Scenario::Abdomen,
        Scenario::Folds,
        Scenario::Cavity,
    ];
    std::array::from_fn(|i| (scenes[i % 4], first + i as u64))
}

/// The held-out block of the test command.
const HELD_OUT_FIRST: u64 = seeds::TEST.start + 921;

/// What the shipped pipeline achieved on the held-out block (5921–5928) when it was first
/// run (README, "Held-out checks"): the protocol asks for every scene; it got the depth on
/// five of eight, the offset on seven (wall 5921 122 ms off, the others within 30 ms), and
/// a valid scale on seven, up to 22.2 % off (none within 3 %). Since the offset search
/// falls back on image motion (ADR 0019) it gets the offset on all eight, each within
/// 18 ms (wall 5921 3 ms off), so that guard is the protocol's own. DDSO then has a valid
/// scale on all eight, and cavity 5928, which had none at its offset 29 ms off, reads
/// +31.1 % at 8 ms off (at the true offset it has none again: its validity is a near
/// thing there); the guard on the worst scale sits above that. One scene may lose its
/// valid scale, since validity is a threshold on the window's standard error that another
/// CPU's rounding could cross. The protocol's own verdict is printed per scene.
const HELD_OUT_MIN_DEPTH_OK: usize = 5;
const HELD_OUT_MIN_OFFSET_OK: usize = 8;
const HELD_OUT_MIN_SCALES: usize = 7;
const HELD_OUT_SCALE_GUARD: f64 = 0.35;
/// `scale_source: kinematic_stereo` as shipped on the same block (ADR 0017; the block had
/// been seen by its earlier form, ADR 0016) gave a scale on all eight, within 3 % on five
/// (the nearest to 3 % at 1.9 and 2.2 %), wall 5921 −32.8 % at its offset 122 ms off;
/// with ADR 0018's references the same counts (nearest 1.8 and 1.9 %), wall 5921 −10.0 %;
/// with ADR 0019's offsets within 3 % on four (nearest 1.8 %), wall 5921 −7.0 %, cavity
/// 5928 +6.2 % (−1.9 % at its offset 29 ms off before, +4.3 % at the true one). With
/// ADR 0022's reading of a stereo frame's scale (`stereo_scale_model: quadratic`, chosen
/// on the tuning scenes and a fresh block, then frozen) within 3 % on three (−1.1, +0.0,
/// −2.0 %), abdomen 5922 −3.5 % and cavity 5924 +3.5 % just outside, wall 5921 −7.5 %,
/// cavity 5928 +6.5 %: a scene fewer than the line's four (per frame 2 against 3, the
/// per-frame median 3.6 % either way; ADR 0022). The guards hold that level; the three within 3 % are at least 1.0 point
/// inside it.
const HELD_OUT_MIN_STEREO_SCALES: usize = 8;
const HELD_OUT_MIN_STEREO_WITHIN: usize = 3;

/// Per-scene verdicts of a block: (depth within the protocol, offset within a frame,
/// the scale's error where there is a valid one).
struct BlockScore {
    depth_ok: usize,
    offset_ok: usize,
    scales: Vec<f64>,
    /// `scale_source: kinematic_stereo` as shipped (the node's source of `/scale` since
    /// ADR 0026; `scales` above are DDSO's, the other choice), at the offset found: the
    /// error of its scale over the sequence (the median of the frames' scales), where
    /// there is one.
    stereo: Vec<f64>,
}

/// The held-out checks of the evaluation protocol, per scene of the block from `first`:
/// the shipped network's depth at most 0.6 × a flat depth's Abs Rel (median-scaled, the
/// same frames) with a median relief slope of at least 0.7; the time offset within one
/// frame period; the filtered scale within 3 % of the true one. Printed per scene.
fn score_held_out_block(first: u64) -> BlockScore {
    let (mut depth_ok, mut offset_ok, mut scales, mut stereo) = (0, 0, Vec::new(), Vec::new());
    for (scenario, seed) in held_out_block(first) {
        let scene = render_scene(scenario, Style::Fatty, seed);
        let r = track_scene(&scene, TrackerConfig::network_depth(), DepthSource::Network);
        let n = r.depth.len() as f64;
        let abs_rel = r.depth.iter().map(|d| d.abs_rel).sum::<f64>() / n;
        let flat = r.depth.iter().map(|d| d.flat_abs_rel).sum::<f64>() / n;
        let slope = median(&mut r.depth.iter().map(|d| d.slope).collect::<Vec<_>>());
        let offset = offset_of(&r, &r.offset_poses).map(|(o, _)| o);
        let truth = median(&mut r.true_scales.clone());
        let scale_with = |cfg: &DdsoConfig| {
            offset
                .as_ref()
                .and_then(|&o| filtered_scale_with(&r, &r.tracked, o, cfg))
                .map(|(f, _)| f / truth - 1.0)
        };
        let scale = scale_with(&DdsoConfig::network_depth());
        let stereo_scale = offset.and_then(|o| {
            let shipped = ddso_scale::stereo_chain::StereoChainConfig::default().stereo_every;
            PerFrameScore::of(&stereo_chain_scales(&scene, &r, o, shipped).0, &r)
                .map(|s| s.sequence)
        });
        // The setting before ADR 0015, for information.
        let before = scale_with(&DdsoConfig {
            rotation_correction: false,
            max_roll_disagreement_rad: 0.0,
            ..DdsoConfig::network_depth()
        });

        let depth_pass = abs_rel <= 0.6 * flat && slope >= 0.7;
        let offset_pass =
            offset.is_some_and(|o| ((o - r.true_offset_ns) as f64).abs() <= r.frame_ns);
        let verdict = |ok: bool| if ok { "meets" } else { "misses" };
        let pct = |e: Option<f64>| e.map_or("none".into(), |e| format!("{:+.2} %", e * 100.0));
        eprintln!(
            "fatty {scenario:?} {seed}: depth Abs Rel {abs_rel:.4} ({:.2} × flat {flat:.4}), \
             slope {slope:.2} ({} the protocol); offset {} (true {:.0} ms; {}); filtered \
             scale {} ({}; without the rotation correction and the roll gate {}); \
             kinematic stereo {} ({}); {} + {} tracking failures",
            abs_rel / flat,
            verdict(depth_pass),
            offset.map_or("none".into(), |o| format!("{:.1} ms", o as f64 / 1e6)),
            r.true_offset_ns as f64 / 1e6,
            verdict(offset_pass),
            pct(scale),
            verdict(scale.is_some_and(|e| e.abs() <= 0.03)),
            pct(before),
            pct(stereo_scale),
            verdict(stereo_scale.is_some_and(|e| e.abs() <= 0.03)),
            r.failures,
            r.frames - r.offset_poses.len(),
        );
        depth_ok += usize::from(depth_pass);
        offset_ok += usize::from(offset_pass);
        scales.extend(scale);
        stereo.extend(stereo_scale);
    }
    let summary = |v: &[f64]| {
        format!(
            "a scale on {}/8 (within 3 % on {}, worst {:.2} %)",
            v.len(),
            within_3_percent(v),
            worst_error(v) * 100.0
        )
    };
    eprintln!(
        "depth within the protocol on {depth_ok}/8, offset on {offset_ok}/8; DDSO: {}; \
         kinematic stereo: {}",
        summary(&scales),
        summary(&stereo)
    );
    BlockScore {
        depth_ok,
        offset_ok,
        scales,
        stereo,
    }
}

fn worst_error(errors: &[f64]) -> f64 {
    errors.iter().fold(0.0f64, |w, e| w.max(e.abs()))
}

fn within_3_percent(errors: &[f64]) -> usize {
    errors.iter().filter(|e| e.abs() <= 0.03).count()
}

/// The held-out checks in the test command; the guards above are asserted.
#[test]
fn held_out_style_depth_relief_offset_and_scale() {
    let b = score_held_out_block(HELD_OUT_FIRST);
    let worst = worst_error(&b.scales);
    assert!(
        b.depth_ok >= HELD_OUT_MIN_DEPTH_OK,
        "depth on {}/8",
        b.depth_ok
    );
    assert!(
        b.offset_ok >= HELD_OUT_MIN_OFFSET_OK,
        "offset on {}/8",
        b.offset_ok
    );
    assert!(
        b.scales.len() >= HELD_OUT_MIN_SCALES,
        "a scale on {}/8",
        b.scales.len()
    );
    assert!(
        worst <= HELD_OUT_SCALE_GUARD,
        "scale off by {:.2} %",
        worst * 100.0
    );
    assert!(
        b.stereo.len() >= HELD_OUT_MIN_STEREO_SCALES,
        "a kinematic stereo scale on {}/8",
        b.stereo.len()
    );
    assert!(
        within_3_percent(&b.stereo) >= HELD_OUT_MIN_STEREO_WITHIN,
        "kinematic stereo within 3 % on {}/8",
        within_3_percent(&b.stereo)
    );
}

/// The blocks that chose DDSO's settings (5831–5838, 5901–5908: ADR 0014) or were scored
/// before the last choice (5911–5918: ADR 0015), no longer held out, scored as the test
/// above scores its block (printed; `cargo test -p metriscope_pipeline_tests --test
/// network_scale -- --ignored --nocapture held_out_blocks_used_up`).
#[test]
#[ignore = "printout of used-up blocks"]
fn held_out_blocks_used_up() {
    for first in [831, 901, 911].map(|f| seeds::TEST.start + f) {
        score_held_out_block(first);
    }
}

/// DDSO's rotation correction on the tracker's real output: on a tuning scene, the true
/// depth with its relief compressed (log-log slope 0.7) or stretched (1.3), at the true
/// time offset. Without the correction the scale follows the relief (−18.5 % and +30.3 %
/// when this was written); with it, +1.5 % and +4.4 %. The bounds (≤ 7 % with, ≥ 12 %
/// without) sit between the two, so a correction of the wrong sign or lever, or none,
/// fails.
#[test]
fn the_rotation_correction_takes_a_wrong_relief_out_of_the_scale() {
    let scene = render_scene(Scenario::Abdomen, Style::Mottled, 71);
    for slope in [0.7, 1.3] {
        let r = track_scene(
            &scene,
            TrackerConfig::network_depth(),
            DepthSource::TruthWithRelief(slope),
        );
        let truth = median(&mut r.true_scales.clone());
        let error = |rotation_correction: bool| {
            let cfg = DdsoConfig {
                rotation_correction,
                ..DdsoConfig::network_depth()
            };
            let (f, _) = filtered_scale_with(&r, &r.tracked, r.true_offset_ns, &cfg)
                .expect("a valid estimate");
            f / truth - 1.0
        };
        let (off, on) = (error(false), error(true));
        eprintln!(
            "relief slope {slope}: scale {:+.2} % without the correction, {:+.2} % with it",
            off * 100.0,
            on * 100.0
        );
        assert!(off.abs() >= 0.12, "slope {slope}: {off}");
        assert!(on.abs() <= 0.07, "slope {slope}: {on}");
    }
}

/// Where the error comes from (printed; run with
/// `cargo test --release -p metriscope_pipeline_tests --test network_scale -- --ignored --nocapture`,
/// README "RGB-D tracker and DDSO scale"): the pipeline before the highlights were
/// masked, and each cause at the true offset — DDSO on an ideal trajectory in the
/// network's drifting units (the filter alone), the tracker on true relief in those
/// units, on the network's depth with all pixels (the pipeline's all-pixel track), and
/// without the highlights; also the offset the poses without highlights would give, and
/// the scale there (the reason for the all-pixel poses).
#[test]
#[ignore = "diagnostic printout (three runs, four trackings per scene); the criterion is the test above"]
fn scale_error_by_cause() {
    let (mut worst_pipeline, mut worst_all_pixels) = (0.0f64, 0.0f64);
    for (scenario, seed) in SCENES {
        // The even weighting only for its ATE: the reason for `network_depth`.
        let even = run(
            scenario,
            seed,
            TrackerConfig::default(),
            DepthSource::NetworkAllPixels,
        );
        let true_relief = run(
            scenario,
            seed,
            TrackerConfig::network_depth(),
            DepthSource::TruthInNetworkUnits,
        );
        let r = run(
            scenario,
            seed,
            TrackerConfig::network_depth(),
            DepthSource::Network,
        );
        let truth = median(&mut r.true_scales.clone());
        // How much the network's own scale moves within the sequence: the 10–90 %
        // range of the per-frame true scale, and its typical change from frame to frame.
        let mut sorted = r.true_scales.clone();
        sorted.sort_by(f64::total_cmp);
        let (p10, p90) = (sorted[sorted.len() / 10], sorted[sorted.len() * 9 / 10]);
        let mut steps: Vec<f64> = r
            .true_scales
            .windows(2)
            .map(|w| (w[1] / w[0]).ln().abs())
            .collect();
        let step = median(&mut steps);
        let offset_of = |poses: &[StampedPose]| offset_of(&r, poses).expect("offset");
        let pct = |(f, pf): (f64, f64)| {
            format!("{:+.2} % ({:.1})", (f / truth - 1.0) * 100.0, pf * 100.0)
        };
        // The pipeline's all-pixel track is the tracking before highlights were masked.
        let all = &r.offset_poses;
        let ((offset, corr), (masked_offset, masked_corr)) =
            (offset_of(all), offset_of(&r.tracked));
        let by_cause = [
            filtered_scale(&r, &r.ideal, r.true_offset_ns),
            filtered_scale(&true_relief, &true_relief.tracked, r.true_offset_ns),
            filtered_scale(&r, all, r.true_offset_ns),
            filtered_scale(&r, &r.tracked, r.true_offset_ns),
        ]
        .map(pct);
        let pipeline = filtered_scale(&r, &r.tracked, offset);
        let all_pixels = filtered_scale(&r, all, offset);
        worst_pipeline = worst_pipeline.max((pipeline.0 / truth - 1.0).abs());
        worst_all_pixels = worst_all_pixels.max((all_pixels.0 / truth - 1.0).abs());
        eprintln!(
            "{scenario:?} {seed}: true scale {truth:.5} (per frame: 10–90 % {:+.1} … {:+.1} %, \
             frame-to-frame {:.2} %); pipeline: offset {:.1} ms (correlation {corr:.3}), scale \
             {}, {} + {} tracking failures, ATE {:.2} % of the path; all pixels (before): \
             scale {}, ATE {:.2} % (even weighting {:.2} %); at the true offset: ideal \
             trajectory {}, tracker on true relief {}, on network depth {}, without \
             highlights {}; offset from the poses without highlights {:.1} ms (correlation \
             {masked_corr:.3}), scale there {}",
            (p10 / truth - 1.0) * 100.0,
            (p90 / truth - 1.0) * 100.0,
            step * 100.0,
            offset as f64 / 1e6,
            pct(pipeline),
            r.failures,
            r.frames - r.offset_poses.len(),
            ate_percent(&r, &r.tracked),
            pct(all_pixels),
            ate_percent(&r, all),
            ate_percent(&even, &even.tracked),
            by_cause[0],
            by_cause[1],
            by_cause[2],
            by_cause[3],
            masked_offset as f64 / 1e6,
            pct(filtered_scale(&r, &r.tracked, masked_offset))
        );
    }
    // What the masking is for.
    assert!(
        worst_pipeline < worst_all_pixels,
        "worst scene {:.2} % with the highlights masked, {:.2} % without",
        worst_pipeline * 100.0,
        worst_all_pixels * 100.0
    );
}

/// Tuning scenes in the training styles, the face-on `wall` among them (tuning seeds).
const STYLED_TUNING_SCENES: [(Scenario, Style, u64); 4] = [
    (Scenario::Wall, Style::Glossy, seeds::TUNING.start + 301),
    (Scenario::Wall, Style::Mottled, seeds::TUNING.start + 302),
    (Scenario::Folds, Style::Glossy, seeds::TUNING.start + 303),
    (Scenario::Cavity, Style::Glossy, seeds::TUNING.start + 304),
];

/// How the pairing for network depth was chosen (printed; `cargo test -p metriscope_pipeline_tests --test
/// network_scale -- --ignored --nocapture tuning`): the scale error on these tuning scenes
/// with pairs by tracked motion (1, 2, 3, 5 mm) or fixed, with either estimator.
#[test]
#[ignore = "tuning printout (one tracking per scene)"]
fn tuning_of_the_pairing_on_network_depth() {
    use ddso_scale::{Estimator, Pairing};
    let n = DdsoConfig::network_depth();
    let mm = |m: f64| DdsoConfig {
        min_translation_m: m * 1e-3,
        ..n.clone()
    };
    let variants = [
        ("energy, tracked 1 mm", mm(1.0)),
        ("energy, tracked 2 mm", mm(2.0)),
        ("energy, tracked 3 mm", mm(3.0)),
        ("energy, tracked 5 mm", mm(5.0)),
        (
            "energy, fixed 10",
            DdsoConfig {
                pairing: Pairing::Fixed,
                ..n.clone()
            },
        ),
        (
            "regression, tracked 3 mm",
            DdsoConfig {
                estimator: Estimator::Regression,
                ..n.clone()
            },
        ),
        (
            "regression, fixed 10",
            DdsoConfig {
                estimator: Estimator::Regression,
                pairing: Pairing::Fixed,
                ..n.clone()
            },
        ),
    ];
    let mut lines: Vec<String> = variants.iter().map(|(n, _)| format!("{n:26}:")).collect();
    let scenes: Vec<(Scenario, Style, u64)> = SCENES
        .iter()
        .map(|&(sc, seed)| (sc, Style::Mottled, seed))
        .chain(STYLED_TUNING_SCENES)
        .collect();
    for &(scenario, style, seed) in &scenes {
        let r = run_styled(
            scenario,
            style,
            seed,
            TrackerConfig::network_depth(),
            DepthSource::Network,
        );
        let (offset, _) = offset_of(&r, &r.offset_poses).expect("offset");
        let truth = median(&mut r.true_scales.clone());
        for (k, (_, cfg)) in variants.iter().enumerate() {
            let e = filtered_scale_with(&r, &r.tracked, offset, cfg)
                .map_or(f64::NAN, |(scale, _)| scale / truth - 1.0);
            lines[k] += &format!(" {:+.1}", e * 100.0);
        }
    }
    eprintln!("scale error, %, on {scenes:?}");
    for l in lines {
        eprintln!("{l}");
    }
}

/// How DDSO's `rotation_correction` was chosen (printed; `cargo test -p
/// metriscope_pipeline_tests --test network_scale -- --ignored --nocapture rotation`): on
/// the tuning scenes, the filtered scale's error at the offset found, without and with the
/// correction, for the network's depth and for the true depth with its relief compressed
/// (log-log slope 0.7), kept (1.0) or stretched (1.3), the way a network's relief is wrong
/// on a style it was not trained on.
#[test]
#[ignore = "tuning printout (four trackings per scene)"]
fn tuning_of_the_rotation_correction() {
    let sources = [
        DepthSource::Network,
        DepthSource::TruthWithRelief(0.7),
        DepthSource::TruthWithRelief(1.0),
        DepthSource::TruthWithRelief(1.3),
    ];
    let scenes: Vec<(Scenario, Style, u64)> = SCENES
        .iter()
        .map(|&(sc, seed)| (sc, Style::Mottled, seed))
        .chain(STYLED_TUNING_SCENES)
        .collect();
    let score = |&(scenario, style, seed): &(Scenario, Style, u64)| -> Vec<String> {
        let scene = render_scene(scenario, style, seed);
        let mut lines = Vec::new();
        for source in sources {
            let r = track_scene(&scene, TrackerConfig::network_depth(), source);
            let truth = median(&mut r.true_scales.clone());
            let offset = offset_of(&r, &r.offset_poses).map(|(o, _)| o);
            let mut line = format!(
                "{scenario:?} {style:?} {seed} {source:?}: offset {}",
                offset.map_or("none".into(), |o| format!(
                    "{:+.0} ms",
                    (o - r.true_offset_ns) as f64 / 1e6
                ))
            );
            for (name, rotation_correction, ms) in [
                ("off", false, 0),
                ("on, rotation as sampled", true, 0),
                ("on, mean over ±25 ms", true, 25),
                ("on, ±50 ms", true, 50),
                ("on, ±100 ms", true, 100),
            ] {
                let cfg = DdsoConfig {
                    rotation_correction,
                    rotation_mean_ns: ms * 1_000_000,
                    ..DdsoConfig::network_depth()
                };
                let scale = offset.and_then(|o| filtered_scale_with(&r, &r.tracked, o, &cfg));
                line += &format!(
                    "; {name}: {}",
                    scale.map_or("none".into(), |(f, _)| format!(
                        "{:+.2} %",
                        (f / truth - 1.0) * 100.0
                    ))
                );
            }
            lines.push(line);
        }
        lines
    };
    let (a, b) = scenes.split_at(scenes.len() / 2);
    let (la, lb) = std::thread::scope(|s| {
        let ha = s.spawn(|| a.iter().map(score).collect::<Vec<_>>());
        let lb: Vec<_> = b.iter().map(score).collect();
        (ha.join().expect("thread"), lb)
    });
    eprintln!("filtered scale error at the offset found:");
    for l in la.into_iter().chain(lb).flatten() {
        eprintln!("{l}");
    }
}

/// Tuning data for the roll gate: the tuning scenes and the used-up held-out blocks of
/// `fatty` (5821–5828, 5831–5838, 5901–5908), none of them held out any more.
fn roll_gate_tuning_scenes() -> Vec<(Scenario, Style, u64)> {
    let used_up = [821, 831, 901]
        .into_iter()
        .flat_map(|first| held_out_block(seeds::TEST.start + first))
        .map(|(sc, seed)| (sc, Style::Fatty, seed));
    SCENES
        .iter()
        .map(|&(sc, seed)| (sc, Style::Mottled, seed))
        .chain(STYLED_TUNING_SCENES)
        .chain(used_up)
        .collect()
}

/// The comma-separated numbers the environment variable `var` lists (none when unset).
fn numbers_from_env(var: &str) -> Vec<u64> {
    std::env::var(var)
        .unwrap_or_default()
        .split(',')
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap_or_else(|_| panic!("{var}: numbers")))
        .collect()
}

/// The roll gate's tuning scenes, or those whose seeds the environment variable `var`
/// lists (comma-separated).
fn picked_tuning_scenes(var: &str) -> Vec<(Scenario, Style, u64)> {
    let pick = numbers_from_env(var);
    roll_gate_tuning_scenes()
        .into_iter()
        .filter(|s| pick.is_empty() || pick.contains(&s.2))
        .collect()
}

/// One variant's summary over scenes (errors as fractions, None without a valid
/// estimate): how many have an estimate, how many are within 3 %, the worst and the
/// median |error|.
fn print_scale_summary(name: &str, errors: impl Iterator<Item = Option<f64>>) {
    let errors: Vec<Option<f64>> = errors.collect();
    let mut abs: Vec<f64> = errors.iter().flatten().map(|e| e.abs()).collect();
    let within = abs.iter().filter(|e| **e <= 0.03).count();
    let worst = abs.iter().fold(0.0f64, |w, e| w.max(*e));
    let valid = abs.len();
    let med = if abs.is_empty() {
        f64::NAN
    } else {
        median(&mut abs)
    };
    eprintln!(
        "{name:30}: a scale on {valid}/{}, within 3 % on {within}, worst {:.1} %, median {:.1} %",
        errors.len(),
        worst * 100.0,
        med * 100.0
    );
}

/// The 10th and 90th percentiles of `values` against their median, in %.
fn spread_10_90(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    let mid = v[v.len() / 2];
    (
        (v[v.len() / 10] / mid - 1.0) * 100.0,
        (v[v.len() * 9 / 10] / mid - 1.0) * 100.0,
    )
}

/// How DDSO's roll gate (`max_roll_disagreement_rad`) was chosen (printed; `cargo test
/// -p metriscope_pipeline_tests --test network_scale -- --ignored --nocapture roll_gate`,
/// ADR 0015): on the tuning data, the filtered scale's error at the offset found without
/// the gate and with 5, 10 and 20 mrad, with the rotation correction off and on, and the
/// share of pairs each gate leaves out; then, per variant, the scenes within 3 %, the
/// worst and the median error.
#[test]
#[ignore = "tuning printout (one tracking per scene, 34 scenes)"]
fn tuning_of_the_roll_gate() {
    let variants: Vec<(String, DdsoConfig)> = [false, true]
        .into_iter()
        .flat_map(|rotation_correction| {
            [0.0, 0.005, 0.010, 0.020].map(|gate| {
                (
                    format!(
                        "correction {}, gate {}",
                        if rotation_correction { "on" } else { "off" },
                        if gate == 0.0 {
                            "none".to_owned()
                        } else {
                            format!("{:.0} mrad", gate * 1e3)
                        }
                    ),
                    DdsoConfig {
                        rotation_correction,
                        max_roll_disagreement_rad: gate,
                        ..DdsoConfig::network_depth()
                    },
                )
            })
        })
        .collect();
    let score = |&(scenario, style, seed): &(Scenario, Style, u64)| -> (String, Vec<Option<f64>>) {
        let r = run_styled(
            scenario,
            style,
            seed,
            TrackerConfig::network_depth(),
            DepthSource::Network,
        );
        let truth = median(&mut r.true_scales.clone());
        let Some((offset, _)) = offset_of(&r, &r.offset_poses) else {
            return (
                format!("{scenario:?} {style:?} {seed}: no offset"),
                vec![None; variants.len()],
            );
        };
        let pairs = pair_motions(&r.tracked, &r.kinematics, &r.depths, offset, &variants[0].1);
        let share = |gate: f64| {
            pairs
                .iter()
                .filter(|p| p.roll_disagreement.abs() > gate)
                .count() as f64
                / pairs.len().max(1) as f64
        };
        let errors: Vec<Option<f64>> = variants
            .iter()
            .map(|(_, cfg)| {
                filtered_scale_with(&r, &r.tracked, offset, cfg).map(|(f, _)| f / truth - 1.0)
            })
            .collect();
        let line = format!(
            "{scenario:?} {style:?} {seed} ({} failures; pairs beyond 5/10/20 mrad {:.0}/{:.0}/{:.0} %): {}",
            r.failures,
            share(0.005) * 100.0,
            share(0.010) * 100.0,
            share(0.020) * 100.0,
            errors
                .iter()
                .map(|e| e.map_or("none".into(), |e| format!("{:+.1}", e * 100.0)))
                .collect::<Vec<_>>()
                .join(" ")
        );
        (line, errors)
    };
    let scenes = roll_gate_tuning_scenes();
    let (a, b) = scenes.split_at(scenes.len() / 2);
    let (ra, rb) = std::thread::scope(|s| {
        let ha = s.spawn(|| a.iter().map(score).collect::<Vec<_>>());
        let rb: Vec<_> = b.iter().map(score).collect();
        (ha.join().expect("thread"), rb)
    });
    let results: Vec<_> = ra.into_iter().chain(rb).collect();
    eprintln!(
        "filtered scale error (%) at the offset found, variants in the order: {}",
        variants
            .iter()
            .map(|(n, _)| n.as_str())
            .collect::<Vec<_>>()
            .join(" | ")
    );
    for (line, _) in &results {
        eprintln!("{line}");
    }
    for (k, (name, _)) in variants.iter().enumerate() {
        print_scale_summary(name, results.iter().map(|(_, e)| e[k]));
    }
}

/// Whether each frame's depth unit can be followed without the tracker (printed; `cargo
/// test -p metriscope_pipeline_tests --test network_scale -- --ignored --nocapture
/// kinematic_unit`, ADR 0015; `KINUNIT=seed,…` picks scenes, `KINUNIT_STEP` the chain's
/// step, 5 frames): on the roll gate's tuning scenes at the true offset, frame t's unit
/// against frame j = t − 5 from the kinematic motion T (metres) and the current scale c:
/// per pixel, the point of frame t at the unit u_t moved by T lands at depth
/// u_t·(R p).z + t_z / c, which must be u_j times the depth of frame j there, so u_t is
/// the median of (u_j·d_j − t_z / c) / (R p).z. Printed per scene: the spread of the true
/// per-frame scale itself and over u_t (constant when u_t follows the network's unit),
/// and DDSO's filtered scale as shipped against DDSO on the tracked trajectory rebuilt in that one
/// consistent unit (each estimate multiplied back by its frame's u_t; two rounds, the
/// first with c from the shipped fit, the second with c from the first).
#[test]
#[ignore = "experiment printout (one tracking per scene, 34 scenes)"]
fn kinematic_unit_experiment() {
    let scenes = picked_tuning_scenes("KINUNIT");
    let k: usize = std::env::var("KINUNIT_STEP")
        .ok()
        .map_or(5, |v| v.parse().expect("KINUNIT_STEP: frames"));
    let one =
        |&(scenario, style, seed): &(Scenario, Style, u64)| -> (String, Option<f64>, Option<f64>) {
            let scene = render_scene(scenario, style, seed);
            let r = track_scene(&scene, TrackerConfig::network_depth(), DepthSource::Network);
            let cam = scene.cam;
            let offset = r.true_offset_ns;
            let cfg = DdsoConfig::network_depth();
            let truth = median(&mut r.true_scales.clone());
            let seq =
                |est: &[ddso_scale::Estimate], unit: &dyn Fn(i64) -> f64| -> Option<(f64, f64)> {
                    let v: Vec<(i64, f64)> = est
                        .iter()
                        .filter(|e| e.valid)
                        .map(|e| (e.stamp_ns, e.scale * unit(e.stamp_ns)))
                        .collect();
                    if v.is_empty() {
                        return None;
                    }
                    let s = median(&mut v.iter().map(|x| x.1).collect::<Vec<_>>()) / truth - 1.0;
                    let pf = median(
                        &mut v
                            .iter()
                            .map(|x| {
                                let i = r.stamps.binary_search(&x.0).expect("an image stamp");
                                (x.1 / r.true_scales[i] - 1.0).abs()
                            })
                            .collect::<Vec<_>>(),
                    );
                    Some((s, pf))
                };
            let today_est = offline(
                &pair_motions(&r.tracked, &r.kinematics, &r.depths, offset, &cfg),
                &cfg,
            )
            .expect("ddso");
            let today = seq(&today_est, &|_| 1.0);
            if today.is_none() {
                return (
                    format!("{scenario:?} {style:?} {seed}: shipped fit none"),
                    None,
                    None,
                );
            }
            let mut c = median(
                &mut today_est
                    .iter()
                    .filter(|e| e.valid)
                    .map(|e| e.scale)
                    .collect::<Vec<_>>(),
            );
            let mut result = None;
            let mut units = vec![1.0f64; scene.frames.len()];
            for _round in 0..2 {
                for t in 1..scene.frames.len() {
                    let j = t.saturating_sub(k);
                    let (ft, fj) = (&scene.frames[t], &scene.frames[j]);
                    let Some(m) = r
                        .kinematics
                        .relative(fj.stamp_ns + offset, ft.stamp_ns + offset)
                    else {
                        units[t] = units[t - 1];
                        continue;
                    };
                    // The link in network units: the metric translation over the
                    // shipped fit's scale c.
                    let in_units = nalgebra::Isometry3::from_parts(
                        nalgebra::Translation3::from(m.translation.vector / c),
                        m.rotation,
                    );
                    units[t] = ddso_scale::stereo_chain::chain_scale(
                        &cam,
                        &ft.relative,
                        &fj.relative,
                        &in_units,
                        units[j],
                        units[t - 1],
                        4,
                        101,
                    )
                    .unwrap_or(units[t - 1]);
                }
                let unit_of =
                    |stamp: i64| units[r.stamps.binary_search(&stamp).expect("an image stamp")];
                // The tracked trajectory rebuilt in the consistent unit: each step (in its end
                // frame's unit) scaled by that frame's unit.
                let mut poses = Vec::with_capacity(r.tracked.len());
                let mut pose = nalgebra::Isometry3::identity();
                for (i, p) in r.tracked.iter().enumerate() {
                    if i > 0 {
                        let mut step = r.tracked[i - 1].pose.inverse() * p.pose;
                        step.translation.vector *= unit_of(p.stamp_ns);
                        pose *= step;
                    }
                    poses.push(StampedPose {
                        stamp_ns: p.stamp_ns,
                        pose,
                    });
                }
                let mut meds = DepthMedians::default();
                for f in &scene.frames {
                    meds.push(
                        f.stamp_ns,
                        ddso_scale::median_depth(&f.relative).expect("a depth with valid pixels")
                            * unit_of(f.stamp_ns),
                    )
                    .expect("a finite positive median");
                }
                let est = offline(
                    &pair_motions(&poses, &r.kinematics, &meds, offset, &cfg),
                    &cfg,
                )
                .expect("ddso");
                let valid: Vec<f64> = est.iter().filter(|e| e.valid).map(|e| e.scale).collect();
                if valid.is_empty() {
                    result = None;
                    break;
                }
                c = median(&mut valid.clone());
                result = seq(&est, &unit_of);
            }
            let over_unit = spread_10_90(units.iter().zip(&r.true_scales).map(|(u, s)| s / u));
            let raw = spread_10_90(r.true_scales.iter().copied());
            let f = |x: Option<(f64, f64)>| {
                x.map_or("none".into(), |(s, p)| {
                    format!("{:+.1} % (per frame {:.1} %)", s * 100.0, p * 100.0)
                })
            };
            (
                format!(
                    "{scenario:?} {style:?} {seed} ({} failures): shipped fit {} | kinematic unit {} | \
                     true scale 10–90 % {:+.1} … {:+.1} %, over the unit {:+.1} … {:+.1} %",
                    r.failures,
                    f(today),
                    f(result),
                    raw.0,
                    raw.1,
                    over_unit.0,
                    over_unit.1,
                ),
                today.map(|x| x.0),
                result.map(|x| x.0),
            )
        };
    let (a, b) = scenes.split_at(scenes.len() / 2);
    let (ra, rb) = std::thread::scope(|s| {
        let ha = s.spawn(|| a.iter().map(one).collect::<Vec<_>>());
        let rb: Vec<_> = b.iter().map(one).collect();
        (ha.join().expect("thread"), rb)
    });
    let all: Vec<_> = ra.into_iter().chain(rb).collect();
    for (l, _, _) in &all {
        eprintln!("{l}");
    }
    print_scale_summary("shipped fit", all.iter().map(|x| x.1));
    print_scale_summary("kinematic unit", all.iter().map(|x| x.2));
}

/// Each frame's scale from `ddso_scale::stereo_chain` as the node runs it (its
/// `StereoStream`, the kinematics at `offset`), stereo tried on every `stereo_every`-th
/// frame: the scales (stereo or chained) and the stereo scales alone.
fn stereo_chain_scales(
    scene: &Scene,
    r: &Run,
    offset: i64,
    stereo_every: usize,
) -> (Vec<Option<f64>>, Vec<Option<f64>>) {
    let out = stereo_chain_frames(scene, &r.kinematics, offset, stereo_every);
    (out.iter().map(|f| f.scale).collect(), stereo_only(&out))
}

/// The frames' own stereo scales (None on the others).
fn stereo_only(out: &[ddso_scale::stereo_chain::FrameScale]) -> Vec<Option<f64>> {
    use ddso_scale::stereo_chain::ScaleSource;
    out.iter()
        .map(|f| match f.source {
            Some(ScaleSource::Stereo { stereo, .. }) => Some(stereo.scale),
            _ => None,
        })
        .collect()
}

/// [`stereo_chain_scales`]' chain, each frame's result as the chain gives it.
fn stereo_chain_frames(
    scene: &Scene,
    kinematics: &PoseHistory,
    offset: i64,
    stereo_every: usize,
) -> Vec<ddso_scale::stereo_chain::FrameScale> {
    use ddso_scale::stereo_chain::StereoChainConfig;
    let d = StereoChainConfig::default();
    let cfg = StereoChainConfig {
        // `STEREO_STRIDE=px` for the tuning printouts (matched pixels' spacing),
        // `STEREO_SCALE_MODEL=line|plane|quadratic` and `STEREO_POSITION_RIDGE=r` (how a
        // frame's scale is read from its matched pixels).
        stereo: ddso_scale::kinematic_stereo::StereoConfig {
            stride: std::env::var("STEREO_STRIDE")
                .ok()
                .map_or(d.stereo.stride, |v| v.parse().expect("STEREO_STRIDE: px")),
            scale_model: std::env::var("STEREO_SCALE_MODEL")
                .ok()
                .map_or(d.stereo.scale_model, |v| {
                    v.parse().expect("STEREO_SCALE_MODEL")
                }),
            position_ridge: std::env::var("STEREO_POSITION_RIDGE")
                .ok()
                .map_or(d.stereo.position_ridge, |v| {
                    v.parse().expect("STEREO_POSITION_RIDGE: a number")
                }),
            ..d.stereo.clone()
        },
        stereo_every,
        // `STEREO_LOOKBACK=frames` and `STEREO_MIN_BASELINE_MM=mm` for the tuning printouts
        // (how far back, and how far away, a stereo reference may be; ADR 0024).
        lookback: std::env::var("STEREO_LOOKBACK")
            .ok()
            .map_or(d.lookback, |v| v.parse().expect("STEREO_LOOKBACK: frames")),
        min_baseline_m: std::env::var("STEREO_MIN_BASELINE_MM")
            .ok()
            .map_or(d.min_baseline_m, |v| {
                v.parse::<f64>().expect("STEREO_MIN_BASELINE_MM: mm") * 1e-3
            }),
        // `STEREO_CHAIN_STEP=frames` for the tuning printouts (how far back a link reaches).
        chain_step: std::env::var("STEREO_CHAIN_STEP")
            .ok()
            .map_or(d.chain_step, |v| {
                v.parse().expect("STEREO_CHAIN_STEP: frames")
            }),
        // `STEREO_LINK=fixed_step|latest_stereo|fixed_step_or_nearest|recent_mean` for the
        // tuning printouts.
        link: std::env::var("STEREO_LINK")
            .ok()
            .map_or(d.link, |v| v.parse().expect("STEREO_LINK")),
        // `STEREO_PRIOR_RANGE=r` for the tuning printouts (search within r of the previous
        // frame's scale).
        prior_range: std::env::var("STEREO_PRIOR_RANGE")
            .ok()
            .map_or(d.prior_range, |v| {
                Some(v.parse().expect("STEREO_PRIOR_RANGE: a factor"))
            }),
        // `STEREO_MIN_SPEED=mm/s` for the tuning printouts (a reference's baseline over
        // the time between the two frames).
        min_reference_speed_m_per_s: std::env::var("STEREO_MIN_SPEED")
            .ok()
            .map_or(d.min_reference_speed_m_per_s, |v| {
                v.parse::<f64>().expect("STEREO_MIN_SPEED: mm/s") * 1e-3
            }),
        whole_window: whole_window_setting(),
        reference_spacing: reference_spacing_setting(),
        reference_rule: reference_rule_setting(),
        // `STEREO_OFFSET_MARGIN_MS=ms` and `STEREO_MAX_OFFSET_ERROR=fraction` for the
        // tuning printouts (references whose baseline holds when the offset is off).
        reference_offset_margin_ns: std::env::var("STEREO_OFFSET_MARGIN_MS")
            .ok()
            .map_or(d.reference_offset_margin_ns, |v| {
                (v.parse::<f64>().expect("STEREO_OFFSET_MARGIN_MS: ms") * 1e6) as i64
            }),
        reference_max_offset_error: std::env::var("STEREO_MAX_OFFSET_ERROR")
            .ok()
            .map_or(d.reference_max_offset_error, |v| {
                v.parse().expect("STEREO_MAX_OFFSET_ERROR: a fraction")
            }),
        // `STEREO_VOTE=frames` for the tuning printouts (the median of the stereo frames
        // within that many frames, carried to each frame).
        vote_window: std::env::var("STEREO_VOTE")
            .ok()
            .map_or(d.vote_window, |v| v.parse().expect("STEREO_VOTE: frames")),
        // `STEREO_FILTER=tuned|off|a_mm,c_mm_per_s,r0,q` for the tuning printouts (the
        // filter of each chain's stereo frames, `StereoFilter`).
        filter: std::env::var("STEREO_FILTER")
            .ok()
            .map_or(d.filter, |v| filter_setting(&v)),
        ..d
    };
    run_stereo_chain(scene, kinematics, offset, &cfg)
}

/// A `StereoFilter` as the printouts' settings spell it: `tuned` (its default numbers),
/// `off`, or `a_mm,c_mm_per_s,r0,q` (jitter in mm, drift in mm/s, floor and link as
/// fractions).
fn filter_setting(text: &str) -> Option<ddso_scale::stereo_chain::StereoFilter> {
    use ddso_scale::stereo_chain::StereoFilter;
    match text.trim() {
        "off" => None,
        "tuned" => Some(StereoFilter::TUNED),
        numbers => {
            let v: Vec<f64> = numbers
                .split(['/', ','])
                .map(|x| x.trim().parse().expect("a filter: tuned, off or a,c,r0,q"))
                .collect();
            assert_eq!(v.len(), 4, "a filter: tuned, off or a,c,r0,q, not {text:?}");
            Some(StereoFilter {
                jitter_m: v[0] * 1e-3,
                drift_m_per_s: v[1] * 1e-3,
                floor: v[2],
                link_sigma: v[3],
            })
        }
    }
}

/// The chain over a scene's frames with `cfg`, one result per frame.
fn run_stereo_chain(
    scene: &Scene,
    kinematics: &PoseHistory,
    offset: i64,
    cfg: &ddso_scale::stereo_chain::StereoChainConfig,
) -> Vec<ddso_scale::stereo_chain::FrameScale> {
    use ddso_scale::stereo_chain::{StereoFrame, StereoStream};
    let cam = scene.cam;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut stream =
        StereoStream::new(cfg.clone(), scene.frames.len(), usize::MAX).expect("config");
    stream.set_camera(cam).expect("a camera");
    for p in kinematics.iter() {
        stream.push_kinematics(*p).expect("kinematics");
    }
    let mut out = stream.set_offset(offset).expect("offset");
    for f in &scene.frames {
        let frame = StereoFrame::new(f.stamp_ns, &f.rgb, f.relative.clone(), w, h, cfg)
            .expect("an RGB8 frame and its depth");
        out.extend(stream.push_frame(frame).expect("stereo chain"));
    }
    out.extend(stream.finish(offset).expect("stereo chain"));
    assert_eq!(out.len(), scene.frames.len(), "a result per frame");
    out
}

/// A per-frame scale against the truth: the sequence's error (median of the frames with
/// a scale over the median true scale, as DDSO's filtered scale is scored), the median
/// per-frame error |s_t / true_t − 1| over the frames with a scale, and their share.
#[derive(Debug, Clone, Copy)]
struct PerFrameScore {
    sequence: f64,
    /// The median over the frames with a scale of s_t / true_t − 1: each frame against its
    /// own true scale, so that frames without a scale do not count against the others
    /// through the network's unit moving within the sequence (ADR 0022).
    matched: f64,
    per_frame: f64,
    share: f64,
    /// The median over consecutive frames that both have a scale of |Δ ln(s_t / true_t)|:
    /// how much the metric depth breathes from one frame to the next, which fusion reads
    /// as motion along the axis (NaN without such a pair).
    step: f64,
}

impl PerFrameScore {
    fn of(scales: &[Option<f64>], r: &Run) -> Option<Self> {
        Self::of_truth(scales, &r.true_scales)
    }

    /// [`PerFrameScore::of`] against each frame's true scale.
    fn of_truth(scales: &[Option<f64>], true_scales: &[f64]) -> Option<Self> {
        let have: Vec<(usize, f64)> = scales
            .iter()
            .enumerate()
            .filter_map(|(t, c)| c.map(|c| (t, c)))
            .collect();
        if have.is_empty() {
            return None;
        }
        let truth = median(&mut true_scales.to_vec());
        Some(Self {
            sequence: median(&mut have.iter().map(|x| x.1).collect::<Vec<_>>()) / truth - 1.0,
            matched: median(
                &mut have
                    .iter()
                    .map(|&(t, c)| c / true_scales[t] - 1.0)
                    .collect::<Vec<_>>(),
            ),
            per_frame: median(
                &mut have
                    .iter()
                    .map(|&(t, c)| (c / true_scales[t] - 1.0).abs())
                    .collect::<Vec<_>>(),
            ),
            share: have.len() as f64 / scales.len() as f64,
            step: {
                let mut steps: Vec<f64> = have
                    .windows(2)
                    .filter(|w| w[1].0 == w[0].0 + 1)
                    .map(|w| {
                        ((w[1].1 / true_scales[w[1].0]).ln() - (w[0].1 / true_scales[w[0].0]).ln())
                            .abs()
                    })
                    .collect();
                if steps.is_empty() {
                    f64::NAN
                } else {
                    median(&mut steps)
                }
            },
        })
    }

    fn show(s: Option<Self>) -> String {
        s.map_or("none".into(), |s| {
            format!(
                "{:+.1} % (matched {:+.1} %, per frame {:.1} %, frame to frame {:.1} %, {:.0} % \
                 of frames)",
                s.sequence * 100.0,
                s.matched * 100.0,
                s.per_frame * 100.0,
                s.step * 100.0,
                s.share * 100.0
            )
        })
    }
}

/// DDSO's filtered scale as shipped, per frame (None where not valid).
fn ddso_per_frame(r: &Run, offset: i64) -> Vec<Option<f64>> {
    let cfg = DdsoConfig::network_depth();
    let est = offline(
        &pair_motions(&r.tracked, &r.kinematics, &r.depths, offset, &cfg),
        &cfg,
    )
    .expect("ddso");
    let mut out = vec![None; r.stamps.len()];
    for e in est.iter().filter(|e| e.valid) {
        let i = r
            .stamps
            .binary_search(&e.stamp_ns)
            .expect("estimate at an image stamp");
        out[i] = Some(e.scale);
    }
    out
}

/// DDSO's and the chain's per-frame scales combined: their geometric mean where both
/// have one, else whichever has one. Equal weights, so that nothing is fitted: the
/// printouts ask whether the two estimates' errors cancel (they come from different
/// cues, the tracked translations and the stereo parallax).
fn geometric_mean_per_frame(ddso: &[Option<f64>], chain: &[Option<f64>]) -> Vec<Option<f64>> {
    ddso.iter()
        .zip(chain)
        .map(|(d, c)| match (d, c) {
            (Some(d), Some(c)) => Some((d * c).sqrt()),
            (Some(x), None) | (None, Some(x)) => Some(*x),
            (None, None) => None,
        })
        .collect()
}

/// `STEREO_WHOLE_WINDOW=off` for the printouts: stereo frames and references at the
/// start of the kinematics too, with a shrunken smoothing window (the default before ADR
/// 0018).
fn whole_window_setting() -> bool {
    std::env::var("STEREO_WHOLE_WINDOW").map_or(
        ddso_scale::stereo_chain::StereoChainConfig::default().whole_window,
        |v| v != "off",
    )
}

/// `STEREO_REFERENCE_SPACING=frames` for the printouts (0: the references of ADR 0017,
/// shared by many stereo frames).
fn reference_spacing_setting() -> usize {
    std::env::var("STEREO_REFERENCE_SPACING").map_or(
        ddso_scale::stereo_chain::StereoChainConfig::default().reference_spacing,
        |v| v.parse().expect("STEREO_REFERENCE_SPACING: frames"),
    )
}

/// `STEREO_REFERENCE_RULE=most_motion|oldest` for the printouts.
fn reference_rule_setting() -> ddso_scale::stereo_chain::ReferenceRule {
    std::env::var("STEREO_REFERENCE_RULE").map_or(
        ddso_scale::stereo_chain::StereoChainConfig::default().reference_rule,
        |v| v.parse().expect("STEREO_REFERENCE_RULE"),
    )
}

/// How often the second chain of the printouts tries stereo (`STEREO_EVERY`, default the
/// shipped `stereo_every`; the first tries it on every frame).
fn sparse_stereo_every() -> usize {
    std::env::var("STEREO_EVERY").ok().map_or(
        ddso_scale::stereo_chain::StereoChainConfig::default().stereo_every,
        |v| v.parse().expect("STEREO_EVERY: frames"),
    )
}

/// One scene's scales at the offset found: DDSO as shipped; the stereo chain with stereo
/// on every frame (its stereo frames alone, and all) and on every
/// [`sparse_stereo_every`]-th; and DDSO with the latter combined
/// ([`geometric_mean_per_frame`]).
fn stereo_against_ddso(
    scenario: Scenario,
    style: Style,
    seed: u64,
) -> (String, [Option<PerFrameScore>; 5]) {
    let scene = render_scene(scenario, style, seed);
    let mut r = track_scene(&scene, TrackerConfig::network_depth(), DepthSource::Network);
    // `KINEMATIC_TERM_OFF=drift|jitter|hand_eye`: the chain and DDSO read kinematics
    // without that term of the seed's error (the tracking and the offset search are
    // unchanged; with `OFFSET_SIGNAL=true` the offset is exact): what the term costs.
    if let Ok(term) = std::env::var("KINEMATIC_TERM_OFF") {
        r.kinematics = kinematics_with((scenario, style, seed), |e| match term.as_str() {
            "drift" => e.drift_per_s = [0.0; 4],
            "jitter" => e.jitter = (0.0, 0.0),
            "hand_eye" => e.hand_eye = nalgebra::Isometry3::identity(),
            other => panic!("KINEMATIC_TERM_OFF: drift, jitter or hand_eye, not {other}"),
        })
        .0;
    }
    // `OFFSET_SIGNAL=rotation`: the offset from the rotation alone (before ADR 0019);
    // `OFFSET_SIGNAL=true`: the true offset (what the offset's error costs).
    let signal = std::env::var("OFFSET_SIGNAL").unwrap_or_default();
    let by_rotation = rotation_offset_of(&r, &r.offset_poses);
    let found = match signal.as_str() {
        "rotation" => by_rotation,
        "true" => Some((r.true_offset_ns, f64::NAN)),
        _ => offset_of(&r, &r.offset_poses),
    };
    // `OFFSET_SHIFT_MS=x`: that offset moved by x ms (what an offset error costs).
    let shift_ns = std::env::var("OFFSET_SHIFT_MS").ok().map_or(0, |v| {
        (v.parse::<f64>().expect("OFFSET_SHIFT_MS: ms") * 1e6) as i64
    });
    let found = found.map(|(o, c)| (o + shift_ns, c));
    let Some((offset, _)) = found else {
        return (
            format!("{scenario:?} {style:?} {seed}: no offset"),
            [None; 5],
        );
    };
    let by_rotation = by_rotation.map_or("none".to_owned(), |(o, _)| {
        format!("{:+.0}", (o - r.true_offset_ns) as f64 / 1e6)
    });
    let every = sparse_stereo_every();
    let ms_per_frame = |started: std::time::Instant| {
        started.elapsed().as_secs_f64() * 1e3 / scene.frames.len() as f64
    };
    let started = std::time::Instant::now();
    // `STEREO_DENSE=off` leaves out the chain with stereo on every frame (about half of
    // the printout's time) when only the sparse one's settings are being compared.
    let dense_off = std::env::var("STEREO_DENSE").is_ok_and(|v| v == "off");
    let (dense, stereo) = if dense_off {
        (
            vec![None; scene.frames.len()],
            vec![None; scene.frames.len()],
        )
    } else {
        stereo_chain_scales(&scene, &r, offset, 1)
    };
    let dense_ms = ms_per_frame(started);
    let started = std::time::Instant::now();
    let (sparse, sparse_stereo) = stereo_chain_scales(&scene, &r, offset, every);
    // Without the dense chain, its stereo frames' column shows the sparse chain's.
    let stereo = if dense_off { sparse_stereo } else { stereo };
    let sparse_ms = ms_per_frame(started);
    let ddso = ddso_per_frame(&r, offset);
    let scores = [
        PerFrameScore::of(&ddso, &r),
        PerFrameScore::of(&stereo, &r),
        PerFrameScore::of(&dense, &r),
        PerFrameScore::of(&sparse, &r),
        PerFrameScore::of(&geometric_mean_per_frame(&ddso, &sparse), &r),
    ];
    (
        format!(
            "{scenario:?} {style:?} {seed} ({} failures, offset {:+.0} ms off, by the \
             rotation alone {by_rotation}): DDSO {} | \
             stereo frames {} | chain {} ({dense_ms:.0} ms a frame) | chain, stereo every \
             {every} {} ({sparse_ms:.0} ms a frame) | DDSO and that chain, geometric \
             mean {}",
            r.failures,
            (offset - r.true_offset_ns) as f64 / 1e6,
            PerFrameScore::show(scores[0]),
            PerFrameScore::show(scores[1]),
            PerFrameScore::show(scores[2]),
            PerFrameScore::show(scores[3]),
            PerFrameScore::show(scores[4]),
        ),
        scores,
    )
}

/// The scenes' lines, then per variant the summary of the sequence errors and of the
/// per-frame errors. Two threads.
fn print_stereo_against_ddso(scenes: &[(Scenario, Style, u64)]) {
    let all = on_two_threads(scenes, |&(scenario, style, seed)| {
        stereo_against_ddso(scenario, style, seed)
    });
    for (l, _) in &all {
        eprintln!("{l}");
    }
    let sparse = format!("chain, stereo every {}", sparse_stereo_every());
    let names = [
        "DDSO as shipped",
        if std::env::var("STEREO_DENSE").is_ok_and(|v| v == "off") {
            "stereo frames of that chain"
        } else {
            "stereo frames"
        },
        "chain",
        &sparse,
        "DDSO and chain, geometric mean",
    ];
    for (k, name) in names.iter().enumerate() {
        print_scale_summary(
            &format!("{name}: sequence"),
            all.iter().map(|x| x.1[k].map(|s| s.sequence)),
        );
        print_scale_summary(
            &format!("{name}: matched"),
            all.iter().map(|x| x.1[k].map(|s| s.matched)),
        );
        print_scale_summary(
            &format!("{name}: per frame"),
            all.iter().map(|x| x.1[k].map(|s| s.per_frame)),
        );
        print_scale_summary(
            &format!("{name}: frame to frame"),
            all.iter()
                .map(|x| x.1[k].and_then(|s| Some(s.step).filter(|v| v.is_finite()))),
        );
    }
    // Whether DDSO's and the chain's sequence errors go together or against each other:
    // their correlation over the scenes where both have a scale.
    let both: Vec<(f64, f64)> = all
        .iter()
        .filter_map(|x| Some((x.1[0]?.sequence, x.1[3]?.sequence)))
        .collect();
    eprintln!(
        "DDSO and chain sequence errors: correlation {:+.2} over {} scenes",
        correlation(&both),
        both.len()
    );
}

/// Pearson's correlation of the pairs (NaN under two pairs or without spread).
fn correlation(pairs: &[(f64, f64)]) -> f64 {
    let n = pairs.len() as f64;
    let (mx, my) = pairs
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (x, y) in pairs {
        sxy += (x - mx) * (y - my);
        sxx += (x - mx) * (x - mx);
        syy += (y - my) * (y - my);
    }
    if pairs.len() < 2 {
        f64::NAN
    } else {
        sxy / (sxx * syy).sqrt()
    }
}

/// `one` on every scene, the first half on a second thread; results in scene order.
fn on_two_threads<T: Send>(
    scenes: &[(Scenario, Style, u64)],
    one: impl Fn(&(Scenario, Style, u64)) -> T + Sync,
) -> Vec<T> {
    let (a, b) = scenes.split_at(scenes.len() / 2);
    let (ra, rb) = std::thread::scope(|s| {
        let ha = s.spawn(|| a.iter().map(&one).collect::<Vec<_>>());
        let rb: Vec<_> = b.iter().map(&one).collect();
        (ha.join().expect("thread"), rb)
    });
    ra.into_iter().chain(rb).collect()
}

/// [`print_stereo_against_ddso`] on the `fatty` block of eight test seeds from `first`.
fn print_fatty_block(first: u64) {
    let scenes: Vec<_> = held_out_block(first)
        .into_iter()
        .map(|(sc, seed)| (sc, Style::Fatty, seed))
        .collect();
    print_stereo_against_ddso(&scenes);
}

/// Kinematic stereo's scale against DDSO's on the roll gate's tuning scenes (printed;
/// `cargo test -p metriscope_pipeline_tests --test network_scale -- --ignored
/// --nocapture kinematic_stereo_on_tuning`; `STEREO=seed,…` picks scenes; about 14
/// minutes, 7 with `STEREO_DENSE=off`): per scene, at the offset found, DDSO's filtered
/// scale as shipped and `ddso_scale::stereo_chain` as the node runs it, with stereo on
/// every frame and on every `STEREO_EVERY`-th (default: as shipped), `STEREO_LINK` its
/// link, `STEREO_STRIDE` its pixel spacing, `STEREO_PRIOR_RANGE` its `prior_range`,
/// `STEREO_WHOLE_WINDOW`, `STEREO_REFERENCE_SPACING` and `STEREO_REFERENCE_RULE` its
/// references, and DDSO and the latter combined, each scored over the sequence and per
/// frame (ADR 0016–0018; ADR 0016's tables came from this test's earlier form, commit
/// c8c7d8e). With `STEREO_DENSE=off` the stereo frames' column is the sparse chain's.
#[test]
#[ignore = "experiment printout (one tracking per scene, 34 scenes)"]
fn kinematic_stereo_on_tuning_scenes() {
    print_stereo_against_ddso(&picked_tuning_scenes("STEREO"));
}

/// The same on the held-out block of the test command, 5921–5928 (printed; `cargo test
/// -p metriscope_pipeline_tests --test network_scale -- --ignored --nocapture
/// kinematic_stereo_on_the_held_out`; ADR 0016), with the stereo settings frozen.
#[test]
#[ignore = "printout (one tracking per scene, 8 scenes)"]
fn kinematic_stereo_on_the_held_out_block() {
    print_fatty_block(HELD_OUT_FIRST);
}

/// The same on a block never run before, 5931–5938, scored once when the stereo scale
/// and its chain were frozen (printed; `cargo test -p metriscope_pipeline_tests --test
/// network_scale -- --ignored --nocapture kinematic_stereo_on_a_fresh`; ADR 0016): the
/// block above had been seen by the stereo scale before the chain was added.
#[test]
#[ignore = "printout (one tracking per scene, 8 scenes)"]
fn kinematic_stereo_on_a_fresh_block() {
    print_fatty_block(seeds::TEST.start + 931);
}

/// The same on a block never run before, 5941–5948, scored once with the node's
/// `scale_source: kinematic_stereo` frozen (printed; `cargo test -p
/// metriscope_pipeline_tests --test network_scale -- --ignored --nocapture
/// kinematic_stereo_in_the_node`; ADR 0017): the block above had been seen by the chain
/// of ADR 0016 before it went into the node.
#[test]
#[ignore = "printout (one tracking per scene, 8 scenes)"]
fn kinematic_stereo_in_the_node_on_a_fresh_block() {
    print_fatty_block(seeds::TEST.start + 941);
}

/// The same on a block never run before, 5951–5958, scored once after the search around
/// the previous frame's scale (`stereo_prior_range`) was added as an option and the
/// shipped defaults were left as they were (printed; `cargo test -p
/// metriscope_pipeline_tests --test network_scale -- --ignored --nocapture
/// kinematic_stereo_prior_range`, once as shipped and once with `STEREO_PRIOR_RANGE=1.25`;
/// `STEREO_DENSE=off` leaves out the chain with stereo on every frame; ADR 0017).
#[test]
#[ignore = "printout (one tracking per scene, 8 scenes)"]
fn kinematic_stereo_prior_range_on_a_fresh_block() {
    print_fatty_block(seeds::TEST.start + 951);
}

/// The same on a block never run before, 5961–5968, scored once after stereo frames got
/// whole smoothing windows and references they do not share (`stereo_whole_window`,
/// `stereo_reference_spacing`), frozen on the tuning scenes (printed; `cargo test -p
/// metriscope_pipeline_tests --test network_scale -- --ignored --nocapture
/// kinematic_stereo_unshared`, once as shipped and once with `STEREO_WHOLE_WINDOW=off
/// STEREO_REFERENCE_SPACING=0`, the settings before; `STEREO_DENSE=off`; ADR 0018).
#[test]
#[ignore = "printout (one tracking per scene, 8 scenes)"]
fn kinematic_stereo_unshared_references_on_a_fresh_block() {
    print_fatty_block(seeds::TEST.start + 961);
}

/// The same on a block never run before, 5971–5978, scored once after the offset search
/// fell back on image motion where the tracked rotation does not follow the kinematics
/// (`OFFSET_ROTATION_TRUST`), frozen on the spent blocks 5911–5968 (printed; `cargo test
/// -p metriscope_pipeline_tests --test network_scale -- --ignored --nocapture
/// offset_by_image_motion`, once as shipped and once with `OFFSET_SIGNAL=rotation`, the
/// search before; `STEREO_DENSE=off`; ADR 0019).
#[test]
#[ignore = "printout (one tracking per scene, 8 scenes)"]
fn offset_by_image_motion_on_a_fresh_block() {
    print_fatty_block(seeds::TEST.start + 971);
}

/// The same on a block never run before, 5981–5988, scored once after stereo references
/// whose baseline follows the offset's error were refused (`stereo_reference_offset_margin`
/// 10 ms, `stereo_reference_max_offset_error` 2 %), frozen on the tuning scenes (printed;
/// `cargo test -p metriscope_pipeline_tests --test network_scale -- --ignored --nocapture
/// offset_margin_on_a_fresh_block`, once as shipped and once with
/// `STEREO_OFFSET_MARGIN_MS=0`, the rule before; `STEREO_DENSE=off`; ADR 0020).
#[test]
#[ignore = "printout (one tracking per scene, 8 scenes)"]
fn stereo_reference_offset_margin_on_a_fresh_block() {
    print_fatty_block(seeds::TEST.start + 981);
}

/// The same on a block never run before, 5991–5998, scored once with and once without a
/// least speed of 5 mm/s for a stereo reference's baseline (`STEREO_MIN_SPEED=5`), frozen
/// on the tuning scenes (printed; `cargo test -p metriscope_pipeline_tests --test
/// network_scale -- --ignored --nocapture min_reference_speed_on_a_fresh_block`;
/// `STEREO_DENSE=off`; ADR 0021).
#[test]
#[ignore = "printout (one tracking per scene, 8 scenes)"]
fn stereo_min_reference_speed_on_a_fresh_block() {
    print_fatty_block(seeds::TEST.start + 991);
}

/// The same on a block never run before, 5611–5618, scored once with the frame's scale
/// read through the quadratic model (`stereo_scale_model: quadratic`, chosen on the
/// tuning scenes) and once through ADR 0016's line (printed; `cargo test -p
/// metriscope_pipeline_tests --test network_scale -- --ignored --nocapture
/// stereo_scale_model_on_a_fresh_block`, as shipped and with `STEREO_SCALE_MODEL=line`;
/// `STEREO_DENSE=off`; ADR 0022).
#[test]
#[ignore = "printout (one tracking per scene, 8 scenes)"]
fn stereo_scale_model_on_a_fresh_block() {
    print_fatty_block(seeds::TEST.start + 611);
}

/// The same on a block never run before, 5621–5628, scored once with and once without
/// the filter of each chain's stereo frames (`stereo_filter`, its numbers read off and its
/// rule for shipping written down on the tuning scenes before the run; printed; `cargo
/// test -p metriscope_pipeline_tests --test network_scale -- --ignored --nocapture
/// stereo_filter_on_a_fresh_block`, as shipped and with `STEREO_FILTER=tuned`;
/// `STEREO_DENSE=off`; ADR 0024).
#[test]
#[ignore = "printout (one tracking per scene, 8 scenes)"]
fn stereo_filter_on_a_fresh_block() {
    print_fatty_block(seeds::TEST.start + 621);
}

/// Where a stereo frame's scale error comes from (printed; `cargo test -p
/// metriscope_pipeline_tests --test network_scale -- --ignored --nocapture
/// stereo_error_by_cause`; the tuning scenes, `STEREO_CAUSE=seed,…` picks some). The chain
/// as shipped runs at the offset found; on each of its stereo frames, against the frame's
/// true scale (median GT depth / median relative depth), per scene the median of:
/// - `stereo`: the frame's stereo scale as the chain got it;
/// - `oracle`: the same line read at the median ([`scale_at_median`]) through the same
///   matched pixels, each with its true scale (GT depth / relative depth) instead of its
///   match: what the choice of pixels and the reading leave, without any matching error;
/// - `true motion`: stereo with the true camera motion in place of the smoothed
///   kinematics: what the kinematic error adds;
/// - `reference by true motion`: stereo with the smoothed kinematics, against the
///   reference frame the chain's rule (at least `min_baseline`, the most image motion)
///   picks from the true motion instead of the kinematic one: what choosing the reference
///   by the noisy kinematics adds (the largest of noisy baselines is too long).
///
/// If `oracle` carries the error, the depth's error on the matched (textured, moving)
/// pixels is not the frame's, and no better matching fixes it.
///
/// [`scale_at_median`]: ddso_scale::kinematic_stereo::scale_at_median
#[test]
#[ignore = "diagnostic printout (one tracking per scene)"]
fn stereo_error_by_cause() {
    use ddso_scale::kinematic_stereo::{frame_matches, frame_scale, scale_at_median};
    use ddso_scale::stereo_chain::{ScaleSource, StereoChain, StereoChainConfig, StereoFrame};
    let one = |&(scenario, style, seed): &(Scenario, Style, u64)| -> String {
        let scene = render_scene(scenario, style, seed);
        let r = track_scene(&scene, TrackerConfig::network_depth(), DepthSource::Network);
        let Some((offset, _)) = offset_of(&r, &r.offset_poses) else {
            return format!("{scenario:?} {style:?} {seed}: no offset");
        };
        let cam = scene.cam;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let cfg = StereoChainConfig::default();
        let frame = |i: usize| {
            let f = &scene.frames[i];
            StereoFrame::new(f.stamp_ns, &f.rgb, f.relative.clone(), w, h, &cfg)
                .expect("an RGB8 frame and its depth")
        };
        let mut chain = StereoChain::new(cam, cfg.clone()).expect("config");
        let (mut stereo, mut oracle, mut true_motion) = (Vec::new(), Vec::new(), Vec::new());
        let mut true_reference = Vec::new();
        let mut scales = Vec::new();
        for t in 0..scene.frames.len() {
            let got = chain.push(frame(t), &r.kinematics, offset).expect("chain");
            scales.push(got.scale);
            let Some(ScaleSource::Stereo {
                reference_ns,
                stereo: s,
            }) = got.source
            else {
                continue;
            };
            let j = r.stamps.binary_search(&reference_ns).expect("a frame");
            let truth = r.true_scales[t];
            stereo.push(s.scale / truth - 1.0);
            let (ft, fj) = (frame(t), frame(j));
            let kinematic = r
                .kinematics
                .smoothed_relative(
                    reference_ns + offset,
                    scene.frames[t].stamp_ns + offset,
                    cfg.smoothing_samples,
                )
                .expect("kinematics cover the frames");
            let (matched, m) = frame_matches(
                &cam,
                &ft.image,
                &ft.depth,
                &fj.image,
                &kinematic,
                None,
                &cfg.stereo,
            )
            .expect("valid input")
            .expect("the chain's stereo frame matches");
            let true_pixels: Vec<(f64, f64)> = matched
                .iter()
                .filter_map(|p| {
                    let z = f64::from(scene.frames[t].depth[p.v * w + p.u]);
                    (z.is_finite() && z > 0.0).then(|| (p.relative_depth, z / p.relative_depth))
                })
                .collect();
            oracle.push(scale_at_median(&true_pixels, m).0 / truth - 1.0);
            let exact = r.camera_poses[j].inverse() * r.camera_poses[t];
            if let Some(e) = frame_scale(
                &cam,
                &ft.image,
                &ft.depth,
                &fj.image,
                &exact,
                None,
                &cfg.stereo,
            )
            .expect("valid input")
            {
                true_motion.push(e.scale / truth - 1.0);
            }
            // The chain's reference rule on the true motion.
            let flow = |m: &nalgebra::Isometry3<f64>| {
                let v = m.translation.vector;
                v.xy().norm() + v.z.abs() / 3.0
            };
            let chosen = (t.saturating_sub(cfg.lookback)..t)
                .map(|k| (k, r.camera_poses[k].inverse() * r.camera_poses[t]))
                .filter(|(_, m)| m.translation.vector.norm() >= cfg.min_baseline_m)
                .max_by(|a, b| flow(&a.1).total_cmp(&flow(&b.1)));
            if let Some((k, _)) = chosen
                && let Some(motion) = r.kinematics.smoothed_relative(
                    r.stamps[k] + offset,
                    scene.frames[t].stamp_ns + offset,
                    cfg.smoothing_samples,
                )
                && let Some(e) = frame_scale(
                    &cam,
                    &ft.image,
                    &ft.depth,
                    &frame(k).image,
                    &motion,
                    None,
                    &cfg.stereo,
                )
                .expect("valid input")
            {
                true_reference.push(e.scale / truth - 1.0);
            }
        }
        let med = |v: &[f64]| {
            if v.is_empty() {
                f64::NAN
            } else {
                median(&mut v.to_vec()) * 100.0
            }
        };
        format!(
            "{scenario:?} {style:?} {seed}: chain {} | {} stereo frames: stereo {:+.1} %, \
             oracle {:+.1} %, true motion {:+.1} % ({} frames), reference by true motion \
             {:+.1} % ({} frames)",
            PerFrameScore::show(PerFrameScore::of(&scales, &r)),
            stereo.len(),
            med(&stereo),
            med(&oracle),
            med(&true_motion),
            true_motion.len(),
            med(&true_reference),
            true_reference.len(),
        )
    };
    for l in on_two_threads(&picked_tuning_scenes("STEREO_CAUSE"), one) {
        eprintln!("{l}");
    }
}

/// The camera poses the arm reports for `scene`'s seed with the kinematic error `error`
/// (the seed's own realisation with some terms removed), `DELAY_NS` late as in
/// [`render_scene`], and the time offset they carry. Without the hand-eye term the
/// reported pose includes the true hand-eye transform.
fn kinematics_with(
    (scenario, style, seed): (Scenario, Style, u64),
    error: impl FnOnce(&mut metriscope_sim::KinematicError),
) -> (PoseHistory, i64) {
    let mut sim = Simulation::new(SimConfig {
        scenario,
        style,
        seed,
        frames: FRAMES,
        ..SimConfig::default()
    })
    .expect("sim");
    let realised = sim.kinematic_error;
    error(&mut sim.kinematic_error);
    // The reported pose is off the true one (model × realised hand-eye) by the error's
    // hand-eye term.
    let reported_from_model = realised.hand_eye * sim.kinematic_error.hand_eye.inverse();
    let mut kinematics = PoseHistory::new(10_000);
    for j in sim.joint_samples() {
        kinematics
            .push(StampedPose {
                stamp_ns: j.stamp_ns + DELAY_NS,
                pose: sim.arm.camera_pose(&j.positions) * reported_from_model,
            })
            .expect("kinematics");
    }
    let offset = (sim.kinematic_error.latency_s * 1e9).round() as i64 + DELAY_NS;
    (kinematics, offset)
}

/// Which term of the kinematic error biases a stereo frame's scale (printed; `cargo test
/// -p metriscope_pipeline_tests --test network_scale -- --ignored --nocapture
/// stereo_error_by_kinematic_term`; the tuning scenes, `STEREO_TERM=seed,…` picks some).
/// The chain as shipped runs at the offset found; each of its stereo frames is matched
/// again against the same reference with the kinematics of the same seed carrying only
/// one term of its error (at that term's true offset), none, or all, and with the true
/// camera motion; per scene the median error of each against the frame's true scale.
#[test]
#[ignore = "diagnostic printout (one tracking per scene)"]
fn stereo_error_by_kinematic_term() {
    use ddso_scale::kinematic_stereo::frame_scale;
    use ddso_scale::stereo_chain::{ScaleSource, StereoChain, StereoChainConfig, StereoFrame};
    use metriscope_sim::KinematicError;
    type Term = (&'static str, fn(&mut KinematicError));
    fn none(e: &mut KinematicError) {
        e.jitter = (0.0, 0.0);
        e.drift_per_s = [0.0; 4];
        e.hand_eye = nalgebra::Isometry3::identity();
        e.latency_s = 0.0;
        e.drop_rate = 0.0;
        e.repeat_rate = 0.0;
    }
    let terms: [Term; 7] = [
        ("all", |_| {}),
        ("none", none),
        ("jitter", |e| {
            let j = e.jitter;
            none(e);
            e.jitter = j;
        }),
        ("drift", |e| {
            let d = e.drift_per_s;
            none(e);
            e.drift_per_s = d;
        }),
        ("hand-eye", |e| {
            let h = e.hand_eye;
            none(e);
            e.hand_eye = h;
        }),
        ("latency", |e| {
            let l = e.latency_s;
            none(e);
            e.latency_s = l;
        }),
        ("drops", |e| {
            let (d, r) = (e.drop_rate, e.repeat_rate);
            none(e);
            (e.drop_rate, e.repeat_rate) = (d, r);
        }),
    ];
    let split_name = std::env::var("STEREO_TERM_SPLIT").unwrap_or_else(|_| "jitter".into());
    let split = terms
        .iter()
        .position(|t| t.0 == split_name)
        .unwrap_or_else(|| panic!("STEREO_TERM_SPLIT: one of the terms, not {split_name}"));
    let per_frame = std::env::var("STEREO_TERM_FRAMES").is_ok_and(|v| v == "1");
    let one = |&(scenario, style, seed): &(Scenario, Style, u64)| -> String {
        let scene = render_scene(scenario, style, seed);
        let r = track_scene(&scene, TrackerConfig::network_depth(), DepthSource::Network);
        let Some((offset, _)) = offset_of(&r, &r.offset_poses) else {
            return format!("{scenario:?} {style:?} {seed}: no offset");
        };
        let variants: Vec<(PoseHistory, i64)> = terms
            .iter()
            .map(|(_, term)| kinematics_with((scenario, style, seed), term))
            .collect();
        let cam = scene.cam;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let cfg = StereoChainConfig {
            whole_window: whole_window_setting(),
            reference_spacing: reference_spacing_setting(),
            reference_rule: reference_rule_setting(),
            ..StereoChainConfig::default()
        };
        let frame = |i: usize| {
            let f = &scene.frames[i];
            StereoFrame::new(f.stamp_ns, &f.rgb, f.relative.clone(), w, h, &cfg)
                .expect("an RGB8 frame and its depth")
        };
        let mut chain = StereoChain::new(cam, cfg.clone()).expect("config");
        let mut stereo = Vec::new();
        let mut errors = vec![Vec::new(); terms.len() + 5];
        for t in 0..scene.frames.len() {
            let got = chain.push(frame(t), &r.kinematics, offset).expect("chain");
            let Some(ScaleSource::Stereo {
                reference_ns,
                stereo: s,
            }) = got.source
            else {
                continue;
            };
            let j = r.stamps.binary_search(&reference_ns).expect("a frame");
            let truth = r.true_scales[t];
            stereo.push(s.scale / truth - 1.0);
            let (ft, fj) = (frame(t), frame(j));
            let exact = r.camera_poses[j].inverse() * r.camera_poses[t];
            let kinematic: Vec<_> = variants
                .iter()
                .map(|(k, o)| {
                    k.smoothed_relative(
                        reference_ns + o,
                        scene.frames[t].stamp_ns + o,
                        cfg.smoothing_samples,
                    )
                })
                .collect();
            // The split term's error in parts: its rotation alone, its translation
            // alone, and the translation's error along and across the true translation.
            let kinematic_split = kinematic[split];
            let split = kinematic_split.map(|m| {
                let (te, tk) = (exact.translation.vector, m.translation.vector);
                let u = te.normalize();
                let along = u * (tk - te).dot(&u);
                let with_t = |t: nalgebra::Vector3<f64>, r| {
                    nalgebra::Isometry3::from_parts(nalgebra::Translation3::from(t), r)
                };
                [
                    with_t(te, m.rotation),
                    with_t(tk, exact.rotation),
                    with_t(te + along, exact.rotation),
                    with_t(tk - along, exact.rotation),
                ]
            });
            let motions = kinematic
                .into_iter()
                .chain([Some(exact)])
                .chain((0..4).map(|i| split.map(|s| s[i])));
            let mut row = Vec::new();
            for (e, motion) in errors.iter_mut().zip(motions) {
                let got = motion.and_then(|motion| {
                    frame_scale(
                        &cam,
                        &ft.image,
                        &ft.depth,
                        &fj.image,
                        &motion,
                        None,
                        &cfg.stereo,
                    )
                    .expect("valid input")
                    .map(|m| m.scale / truth - 1.0)
                });
                e.extend(got);
                row.push(got.map_or("-".into(), |g| format!("{:+.1}", g * 100.0)));
            }
            if per_frame {
                let te = exact.translation.vector;
                let err = kinematic_split.map(|m| {
                    let d = m.translation.vector - te;
                    let along = d.dot(&te.normalize());
                    let rot = (m.rotation * exact.rotation.inverse()).angle();
                    format!(
                        "along {:+.1} %, across {:.1} %, rotation {:.2} mrad",
                        along / te.norm() * 100.0,
                        (d - te.normalize() * along).norm() / te.norm() * 100.0,
                        rot * 1e3
                    )
                });
                eprintln!(
                    "{seed} frame {t} ref {j}: |t| {:.2} mm, {} | {}",
                    te.norm() * 1e3,
                    err.unwrap_or_default(),
                    row.join(" ")
                );
            }
        }
        let med = |v: &[f64]| {
            if v.is_empty() {
                f64::NAN
            } else {
                median(&mut v.to_vec()) * 100.0
            }
        };
        let names = terms.iter().map(|t| t.0).chain([
            "true motion",
            "its rotation",
            "its translation",
            "along",
            "across",
        ]);
        let columns: Vec<String> = names
            .zip(&errors)
            .map(|(n, e)| format!("{n} {:+.1}", med(e)))
            .collect();
        format!(
            "{scenario:?} {style:?} {seed}: {} stereo frames, chain's {:+.1} % | {} %",
            stereo.len(),
            med(&stereo),
            columns.join(", ")
        )
    };
    for l in on_two_threads(&picked_tuning_scenes("STEREO_TERM"), one) {
        eprintln!("{l}");
    }
}

/// A time-offset search as [`estimate_time_offset`] runs it (kinematics smoothed over
/// ±50 ms, motions over `OFFSET_MOTION_GAP` frames, none across a tracking gap, ±200 ms in
/// 1 ms steps, an offset scored only if ≥ 90 % of the motions are), with the signal of
/// each tracked motion (`image(start, motion)`) and of the kinematic one over the same
/// stamps (`kin(start, motion)`) chosen by the caller. No parabola: whole milliseconds.
fn offset_by_signal(
    r: &Run,
    poses: &[StampedPose],
    image: impl Fn(&StampedPose, &nalgebra::Isometry3<f64>) -> nalgebra::Vector3<f64>,
    kin: impl Fn(&StampedPose, &nalgebra::Isometry3<f64>) -> nalgebra::Vector3<f64>,
) -> Option<(i64, f64)> {
    best_of_curve(&curve_by_signal(
        r,
        poses,
        ddso_scale::OFFSET_MOTION_GAP,
        image,
        kin,
    ))
}

/// The offsets searched by [`curve_by_signal`]: −200 … 200 ms in 1 ms steps.
const CURVE_MS: std::ops::RangeInclusive<i64> = -200..=200;

/// [`offset_by_signal`]'s correlation at every offset of [`CURVE_MS`], with motions over
/// `gap` frames.
fn curve_by_signal(
    r: &Run,
    poses: &[StampedPose],
    gap: usize,
    image: impl Fn(&StampedPose, &nalgebra::Isometry3<f64>) -> nalgebra::Vector3<f64>,
    kin: impl Fn(&StampedPose, &nalgebra::Isometry3<f64>) -> nalgebra::Vector3<f64>,
) -> Vec<Option<f64>> {
    use ddso_scale::OFFSET_SMOOTHING_NS;
    let kinematics = r
        .kinematics
        .smoothed(r.kinematics.samples_within(OFFSET_SMOOTHING_NS));
    let limit = r.frame_ns * DdsoConfig::network_depth().max_gap_frames;
    let windows: Vec<&[StampedPose]> = poses
        .windows(gap + 1)
        .filter(|w| {
            w.windows(2)
                .all(|p| ((p[1].stamp_ns - p[0].stamp_ns) as f64) <= limit)
        })
        .collect();
    let tracked: Vec<_> = windows
        .iter()
        .map(|w| image(&w[0], &(w[0].pose.inverse() * w[gap].pose)))
        .collect();
    let score = |offset: i64| -> Option<f64> {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for (w, t) in windows.iter().zip(&tracked) {
            if let Some(k) = kinematics.relative(w[0].stamp_ns + offset, w[gap].stamp_ns + offset) {
                a.push(kin(&w[0], &k));
                b.push(*t);
            }
        }
        (a.len() * 10 >= tracked.len() * 9)
            .then(|| ddso_scale::vector_correlation(&a, &b))
            .flatten()
    };
    CURVE_MS.map(|ms| score(ms * 1_000_000)).collect()
}

/// The best offset (ns) of a [`curve_by_signal`] curve, and its correlation.
fn best_of_curve(curve: &[Option<f64>]) -> Option<(i64, f64)> {
    CURVE_MS
        .zip(curve)
        .filter_map(|(ms, c)| c.map(|c| (ms * 1_000_000, c)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
}

/// The mean of curves where all are scored.
fn mean_curve(curves: &[Vec<Option<f64>>]) -> Vec<Option<f64>> {
    (0..curves[0].len())
        .map(|i| {
            let v: Option<Vec<f64>> = curves.iter().map(|c| c[i]).collect();
            v.map(|v| v.iter().sum::<f64>() / v.len() as f64)
        })
        .collect()
}

/// Where the time offset's error comes from (printed; `cargo test -p
/// metriscope_pipeline_tests --test network_scale -- --ignored --nocapture
/// offset_error_by_signal`; the tuning scenes, `OFFSET=seed,…` picks some,
/// `OFFSET_BLOCKS=911,…` takes spent `fatty` blocks instead; ADR 0019). Per scene, the
/// error of the offset (ms, with its correlation) found from the all-pixel poses:
/// - `shipped`: [`estimate_time_offset`] as the node runs it, and the signal it used;
/// - `rotation`: the same without depth medians, so always from the rotation (before
///   ADR 0019);
/// - `truth`: that with the true camera poses in place of the tracked ones (what the
///   kinematic error alone leaves);
/// - `translation`: the translations alone, whole milliseconds;
/// - `image motion, true z`: [`ddso_scale::image_motion`] at the frame's median depth,
///   the kinematic one at that depth in metres (the true scale), whole milliseconds;
///
/// and how well the tracked 5-frame rotation and image motion follow the true ones
/// (vector correlation at the true stamps), with the mean true turn per motion. A second
/// line per scene, and a summary over the scenes, give the offset's precision with other
/// signals ([`PRECISION_VARIANTS`]): the rotation over 3, 5, 8 and 12 frames, the mean of
/// those correlation curves, and the mean of the rotation's and image motion's (at the
/// true depth).
#[test]
#[ignore = "diagnostic printout (one tracking per scene)"]
fn offset_error_by_signal() {
    use ddso_scale::{OFFSET_MOTION_GAP, image_motion};
    let one = |&(scenario, style, seed): &(Scenario, Style, u64)| -> (String, Vec<Option<f64>>) {
        let r = run_styled(
            scenario,
            style,
            seed,
            TrackerConfig::network_depth(),
            DepthSource::Network,
        );
        let poses = &r.offset_poses;
        let index = |p: &StampedPose| {
            r.stamps
                .binary_search(&p.stamp_ns)
                .expect("a frame's stamp")
        };
        let z_at = |p: &StampedPose| r.depths.at(p.stamp_ns).expect("a depth median");
        let err = |o: Option<(i64, f64)>| match o {
            Some((off, c)) => format!("{:+.0} ({c:.2})", (off - r.true_offset_ns) as f64 / 1e6),
            None => "none".into(),
        };
        let max_gap = DdsoConfig::network_depth().max_gap_frames;
        let shipped = estimate_time_offset(
            poses,
            &r.kinematics,
            &r.depths,
            200_000_000,
            1_000_000,
            max_gap,
        );
        let shipped = match shipped {
            Some(f) => format!(
                "{} by {}{}",
                err(Some((f.offset_ns, f.correlation))),
                f.signal.name(),
                f.working_distance_m
                    .map(|d| format!(
                        " at {:.0} mm (true median {:.0})",
                        d * 1e3,
                        median(
                            &mut poses
                                .iter()
                                .map(|p| z_at(p) * r.true_scales[index(p)])
                                .collect::<Vec<_>>()
                        ) * 1e3
                    ))
                    .unwrap_or_default()
            ),
            None => "none".into(),
        };
        let rotation = rotation_offset_of(&r, poses);
        let truth_poses: Vec<StampedPose> = r
            .stamps
            .iter()
            .zip(&r.camera_poses)
            .map(|(&stamp_ns, &pose)| StampedPose { stamp_ns, pose })
            .collect();
        let truth = rotation_offset_of(&r, &truth_poses);
        let translation = offset_by_signal(
            &r,
            poses,
            |_, m| m.translation.vector,
            |_, k| k.translation.vector,
        );
        let image_true_z = offset_by_signal(
            &r,
            poses,
            |p, m| image_motion(m, z_at(p)),
            |p, k| image_motion(k, z_at(p) * r.true_scales[index(p)]),
        );
        // Offset precision where the rotation works: other motion gaps, the mean of the
        // curves over gaps, and rotation with image motion (at the working distance the
        // shipped search would pick, else the true median).
        let rotation_curve = |gap: usize| {
            curve_by_signal(
                &r,
                poses,
                gap,
                |_, m| m.rotation.scaled_axis(),
                |_, k| k.rotation.scaled_axis(),
            )
        };
        let curves: Vec<Vec<Option<f64>>> = [3, 5, 8, 12].into_iter().map(rotation_curve).collect();
        let z_median = median(&mut poses.iter().map(&z_at).collect::<Vec<_>>());
        let true_metres = z_median * median(&mut r.true_scales.clone());
        let image_curve = curve_by_signal(
            &r,
            poses,
            OFFSET_MOTION_GAP,
            |p, m| image_motion(m, z_at(p)),
            |p, k| image_motion(k, z_at(p) * true_metres / z_median),
        );
        let ms_err =
            |o: Option<(i64, f64)>| o.map(|(off, _)| (off - r.true_offset_ns) as f64 / 1e6);
        let precision = vec![
            ms_err(best_of_curve(&curves[0])),
            ms_err(best_of_curve(&curves[1])),
            ms_err(best_of_curve(&curves[2])),
            ms_err(best_of_curve(&curves[3])),
            ms_err(best_of_curve(&mean_curve(&curves[..3]))),
            ms_err(best_of_curve(&mean_curve(&curves))),
            ms_err(best_of_curve(&mean_curve(&[
                curves[1].clone(),
                image_curve.clone(),
            ]))),
            ms_err(best_of_curve(&image_curve)),
        ];
        // How the tracked motions follow the true ones at the same stamps.
        let gap = OFFSET_MOTION_GAP;
        let (mut rt, mut rr, mut ft, mut fr, mut turn) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for w in poses.windows(gap + 1) {
            let m = w[0].pose.inverse() * w[gap].pose;
            let t = r.camera_poses[index(&w[0])].inverse() * r.camera_poses[index(&w[gap])];
            rt.push(t.rotation.scaled_axis());
            rr.push(m.rotation.scaled_axis());
            ft.push(image_motion(&t, z_at(&w[0]) * r.true_scales[index(&w[0])]));
            fr.push(image_motion(&m, z_at(&w[0])));
            turn.push(t.rotation.angle().to_degrees());
        }
        let c = |a: &[nalgebra::Vector3<f64>], b: &[nalgebra::Vector3<f64>]| {
            ddso_scale::vector_correlation(a, b).unwrap_or(f64::NAN)
        };
        let show = |e: &Option<f64>| e.map_or("none".to_owned(), |e| format!("{e:+.0}"));
        let line = format!(
            "{scenario:?} {style:?} {seed}: true {:.0} ms; shipped {shipped}; rotation {}, \
             truth {}, translation {}, image motion true z {} | tracked~true rotation {:.2}, \
             image motion {:.2}; turn {:.2}° per motion",
            r.true_offset_ns as f64 / 1e6,
            err(rotation),
            err(truth),
            err(translation),
            err(image_true_z),
            c(&rr, &rt),
            c(&fr, &ft),
            turn.iter().sum::<f64>() / turn.len().max(1) as f64,
        );
        let names = PRECISION_VARIANTS;
        let columns: Vec<String> = names
            .iter()
            .zip(&precision)
            .map(|(n, e)| format!("{n} {}", show(e)))
            .collect();
        (format!("{line}\n    {}", columns.join(", ")), precision)
    };
    // `OFFSET_BLOCKS=911,931,…`: spent `fatty` blocks (scored once each, no longer held
    // out) instead of the tuning scenes.
    let blocks = numbers_from_env("OFFSET_BLOCKS");
    let scenes: Vec<(Scenario, Style, u64)> = if blocks.is_empty() {
        picked_tuning_scenes("OFFSET")
    } else {
        blocks
            .iter()
            .flat_map(|&b| held_out_block(seeds::TEST.start + b))
            .map(|(sc, seed)| (sc, Style::Fatty, seed))
            .collect()
    };
    let all = on_two_threads(&scenes, one);
    for (l, _) in &all {
        eprintln!("{l}");
    }
    for (k, name) in PRECISION_VARIANTS.iter().enumerate() {
        let e: Vec<f64> = all.iter().filter_map(|(_, p)| p[k]).collect();
        let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len().max(1) as f64).sqrt();
        let good: Vec<f64> = e.iter().map(|x| x.abs()).filter(|x| *x <= 40.0).collect();
        eprintln!(
            "{name}: {} of {} within a frame; rms {rms:.1} ms; mean |error| within a frame \
             {:.1} ms; within 5 ms on {}",
            good.len(),
            all.len(),
            good.iter().sum::<f64>() / good.len().max(1) as f64,
            e.iter().filter(|x| x.abs() <= 5.0).count()
        );
    }
}

/// The offset-precision columns of `offset_error_by_signal` (whole ms).
const PRECISION_VARIANTS: [&str; 8] = [
    "rotation gap 3",
    "gap 5",
    "gap 8",
    "gap 12",
    "mean curve gaps 3-8",
    "mean curve gaps 3-12",
    "mean of rotation and image motion (true z)",
    "image motion (true z)",
];

/// What an error in the time offset does to the stereo chain, frame by frame (printed;
/// `CHAIN_TRACE=seed,… cargo test -p metriscope_pipeline_tests --test network_scale --
/// --ignored --nocapture chain_offset_trace`; tuning or spent seeds of `fatty` only):
/// per frame, where its scale came from (stereo, or the links since the last stereo
/// frame) and its error at the true offset −10, ±0 and +10 ms, with the true camera's
/// velocity (mm/s, in the camera frame) and turn rate (°/s).
#[test]
#[ignore = "experiment printout"]
fn chain_offset_trace() {
    use ddso_scale::stereo_chain::ScaleSource;
    for seed in numbers_from_env("CHAIN_TRACE") {
        let scenario = held_out_block(seed - (seed - seeds::TEST.start - 1) % 10)
            .into_iter()
            .find(|s| s.1 == seed)
            .expect("a fatty block seed")
            .0;
        let scene = render_scene(scenario, Style::Fatty, seed);
        let r = track_scene(&scene, TrackerConfig::network_depth(), DepthSource::Network);
        let every = sparse_stereo_every();
        let runs: Vec<_> = [-10i64, 0, 10]
            .iter()
            .map(|ms| {
                stereo_chain_frames(
                    &scene,
                    &r.kinematics,
                    r.true_offset_ns + ms * 1_000_000,
                    every,
                )
            })
            .collect();
        eprintln!(
            "{scenario:?} {seed}: frame, source at ±0, error at −10 / ±0 / +10 ms, v (mm/s), turn (°/s)"
        );
        for t in 0..scene.frames.len() {
            let (v, w) = if t > 0 && t + 1 < scene.frames.len() {
                let m = r.camera_poses[t - 1].inverse() * r.camera_poses[t + 1];
                let dt = (r.stamps[t + 1] - r.stamps[t - 1]) as f64 * 1e-9;
                (
                    m.translation.vector * 1e3 / dt,
                    m.rotation.angle().to_degrees() / dt,
                )
            } else {
                (nalgebra::Vector3::zeros(), 0.0)
            };
            let src = match runs[1][t].source {
                Some(ScaleSource::Stereo { .. }) => "S".to_owned(),
                Some(ScaleSource::Chained { .. }) => format!("C{}", runs[1][t].links),
                Some(ScaleSource::Voted { stereo_frames, .. }) => format!("V{stereo_frames}"),
                None => "-".to_owned(),
            };
            let err = |k: usize| {
                runs[k][t].scale.map_or("   —  ".to_owned(), |c| {
                    format!("{:+6.1}", (c / r.true_scales[t] - 1.0) * 100.0)
                })
            };
            eprintln!(
                "{t:3} {src:4} {} {} {} | v {:+6.1} {:+6.1} {:+6.1} turn {:5.1}",
                err(0),
                err(1),
                err(2),
                v.x,
                v.y,
                v.z,
                w
            );
        }
    }
}

/// What one fixed-step link (`chain_step` frames back) adds to the scale it carries, on
/// the roll gate's tuning scenes (printed; `LINK=seed,…` picks scenes; `cargo test -p
/// metriscope_pipeline_tests --test network_scale -- --ignored --nocapture
/// chain_link_bias`; ADR 0021). Each link carries frame j's true scale to frame t, and its
/// error against t's true scale is the link's own: with the network's depth and the
/// smoothed kinematics at the true offset (as the chain runs), with the network's depth
/// and the true motion, and with the true depth and the true motion (the link's
/// arithmetic alone). Per scene the median and mean link error, split by whether the
/// scope translated under 0.5 mm over the link, and the median compounded over 20 links
/// (100 frames, a stretch without parallax).
#[test]
#[ignore = "experiment printout (no tracking, 34 scenes)"]
fn chain_link_bias() {
    /// One link's error, carried with the kinematics, with the true motion, and with the
    /// true depth and motion; whether the scope moved under 0.5 mm over it.
    struct LinkError {
        kinematics: Option<f64>,
        true_motion: Option<f64>,
        true_depth_and_motion: Option<f64>,
        still: bool,
    }
    use ddso_scale::stereo_chain::{StereoChainConfig, chain_scale};
    let cfg = StereoChainConfig::default();
    let step = cfg.chain_step;
    let rows = on_two_threads(&picked_tuning_scenes("LINK"), |&(scenario, style, seed)| {
        let scene = render_scene(scenario, style, seed);
        let cam = scene.cam;
        let scales = true_scales_of(&scene);
        let mut links: Vec<LinkError> = Vec::new();
        for t in step..scene.frames.len() {
            let (ft, fj) = (&scene.frames[t], &scene.frames[t - step]);
            let truth = fj.camera_pose.inverse() * ft.camera_pose;
            let kin = scene.kinematics.smoothed_relative(
                fj.stamp_ns + scene.true_offset_ns,
                ft.stamp_ns + scene.true_offset_ns,
                cfg.smoothing_samples,
            );
            let link = |dt: &[f32], dj: &[f32], m: &nalgebra::Isometry3<f64>, sj: f64, st: f64| {
                chain_scale(
                    &cam,
                    dt,
                    dj,
                    m,
                    sj,
                    sj,
                    cfg.chain_stride,
                    cfg.min_chain_pixels,
                )
                .map(|s| s / st - 1.0)
            };
            let (st, sj) = (scales[t], scales[t - step]);
            links.push(LinkError {
                kinematics: kin.and_then(|m| link(&ft.relative, &fj.relative, &m, sj, st)),
                true_motion: link(&ft.relative, &fj.relative, &truth, sj, st),
                true_depth_and_motion: link(&ft.depth, &fj.depth, &truth, 1.0, 1.0),
                still: truth.translation.vector.norm() < 0.0005,
            });
        }
        let stats = |pick: &dyn Fn(&LinkError) -> Option<f64>, still: Option<bool>| {
            let mut v: Vec<f64> = links
                .iter()
                .filter(|l| still.is_none_or(|s| l.still == s))
                .filter_map(pick)
                .collect();
            if v.is_empty() {
                return (f64::NAN, f64::NAN, 0);
            }
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            (median(&mut v), mean, v.len())
        };
        let kin = stats(&|l| l.kinematics, None);
        let kin_moving = stats(&|l| l.kinematics, Some(false));
        let kin_still = stats(&|l| l.kinematics, Some(true));
        let net_true = stats(&|l| l.true_motion, None);
        let gt_true = stats(&|l| l.true_depth_and_motion, None);
        let line = format!(
            "{scenario:?} {style:?} {seed}: link error, median / mean (%): kinematics \
             {:+.2} / {:+.2} (moving {:+.2} on {}, still {:+.2} on {}; over 20 links \
             {:+.1}); true motion {:+.2} / {:+.2}; true depth and motion {:+.3} / {:+.3}",
            kin.0 * 100.0,
            kin.1 * 100.0,
            kin_moving.0 * 100.0,
            kin_moving.2,
            kin_still.0 * 100.0,
            kin_still.2,
            ((1.0 + kin.0).powi(20) - 1.0) * 100.0,
            net_true.0 * 100.0,
            net_true.1 * 100.0,
            gt_true.0 * 100.0,
            gt_true.1 * 100.0,
        );
        eprintln!("{line}");
        (kin.0, net_true.0, gt_true.0)
    });
    let mean = |f: &dyn Fn(&(f64, f64, f64)) -> f64| {
        rows.iter().map(f).filter(|x| x.is_finite()).sum::<f64>() / rows.len() as f64 * 100.0
    };
    eprintln!(
        "over {} scenes, the mean of the scenes' median link error: kinematics {:+.2} %, \
         true motion {:+.2} %, true depth and motion {:+.3} %; mean |median| with the \
         kinematics {:.2} %",
        rows.len(),
        mean(&|r| r.0),
        mean(&|r| r.1),
        mean(&|r| r.2),
        mean(&|r| r.0.abs()),
    );
}

/// Each frame's true scale, median(true depth) / median(relative depth), as [`Run`]'s.
fn true_scales_of(scene: &Scene) -> Vec<f64> {
    scene
        .frames
        .iter()
        .map(|f| {
            let (mut gt, mut pr): (Vec<f64>, Vec<f64>) = f
                .depth
                .iter()
                .zip(&f.relative)
                .filter(|(d, r)| d.is_finite() && **d > 0.0 && r.is_finite() && **r > 0.0)
                .map(|(&d, &r)| (f64::from(d), f64::from(r)))
                .unzip();
            median(&mut gt) / median(&mut pr)
        })
        .collect()
}

/// How much of each stereo frame's error is the kinematics' drift, and whether a first
/// order model predicts it (printed; `STEREO_DRIFT=seed,…` picks scenes; `cargo test -p
/// metriscope_pipeline_tests --test network_scale -- --ignored --nocapture
/// stereo_drift_share`; ADR 0021). The chain as shipped runs at the true offset on the
/// seed's kinematics (no tracking). Each stereo frame is matched again against its
/// reference with the same seed's kinematics without the drift: the difference of the
/// two log scales is what the drift did. The model: the drift adds δ to the baseline b,
/// so the scale reads ln(1 + δ·b/|b|²) high. Per scene: the stereo frames' median error
/// with and without the drift, the median drift effect and the model's, their
/// correlation over the frames, and the slope of effect on model (1: the model is
/// right). `DRIFT_SIGN=-1` negates the seed's drift rates (the effect follows them).
#[test]
#[ignore = "experiment printout (no tracking, 34 scenes)"]
fn stereo_drift_share() {
    use ddso_scale::kinematic_stereo::frame_scale;
    use ddso_scale::stereo_chain::{ScaleSource, StereoChainConfig};
    let cfg = StereoChainConfig::default();
    let rows = on_two_threads(
        &picked_tuning_scenes("STEREO_DRIFT"),
        |&(scenario, style, seed)| {
            let scene = render_scene(scenario, style, seed);
            let cam = scene.cam;
            let scales = true_scales_of(&scene);
            let (no_drift, no_drift_offset) =
                kinematics_with((scenario, style, seed), |e| e.drift_per_s = [0.0; 4]);
            assert_eq!(no_drift_offset, scene.true_offset_ns, "the same latency");
            // `DRIFT_SIGN=-1`: the seed's drift with every joint's rate negated, the rest of
            // its error as drawn (does the effect follow the drift's sign?).
            let kinematics = if std::env::var("DRIFT_SIGN").is_ok_and(|v| v == "-1") {
                kinematics_with((scenario, style, seed), |e| {
                    e.drift_per_s = e.drift_per_s.map(|d| -d)
                })
                .0
            } else {
                scene.kinematics.clone()
            };
            let out = stereo_chain_frames(&scene, &kinematics, scene.true_offset_ns, 3);
            let index = |ns: i64| scene.index_of(ns);
            let frame = |i: usize| scene.stereo_frame(i, &cfg);
            // Per stereo frame: error with the drift, without it, the effect, the model.
            let mut rows: Vec<[f64; 4]> = Vec::new();
            for (t, f) in out.iter().enumerate() {
                let Some(ScaleSource::Stereo {
                    reference_ns,
                    stereo,
                }) = f.source
                else {
                    continue;
                };
                let j = index(reference_ns);
                let at = |k: &PoseHistory| {
                    k.smoothed_relative(
                        reference_ns + scene.true_offset_ns,
                        scene.frames[t].stamp_ns + scene.true_offset_ns,
                        cfg.smoothing_samples,
                    )
                };
                let (Some(with), Some(without)) = (at(&kinematics), at(&no_drift)) else {
                    continue;
                };
                let (ft, fj) = (frame(t), frame(j));
                let Some(clean) = frame_scale(
                    &cam,
                    &ft.image,
                    &ft.depth,
                    &fj.image,
                    &without,
                    None,
                    &cfg.stereo,
                )
                .expect("stereo") else {
                    continue;
                };
                let b = without.translation.vector;
                let delta = with.translation.vector - b;
                let truth = scales[t];
                rows.push([
                    (stereo.scale / truth).ln(),
                    (clean.scale / truth).ln(),
                    (stereo.scale / clean.scale).ln(),
                    (1.0 + delta.dot(&b) / b.norm_squared()).ln(),
                ]);
            }
            let col = |c: usize| rows.iter().map(|r| r[c]).collect::<Vec<_>>();
            let pairs: Vec<(f64, f64)> = rows.iter().map(|r| (r[3], r[2])).collect();
            let slope = {
                let (sxy, sxx) = pairs
                    .iter()
                    .fold((0.0, 0.0), |(a, b), (x, y)| (a + x * y, b + x * x));
                sxy / sxx
            };
            let med = |c: usize| {
                if rows.is_empty() {
                    f64::NAN
                } else {
                    median(&mut col(c)) * 100.0
                }
            };
            eprintln!(
                "{scenario:?} {style:?} {seed}: {} stereo frames; error {:+.2} %, without \
                 the drift {:+.2} %; drift effect {:+.2} %, model {:+.2} %; correlation \
                 {:+.2}, slope {:.2}",
                rows.len(),
                med(0),
                med(1),
                med(2),
                med(3),
                correlation(&pairs),
                slope,
            );
            rows
        },
    );
    let all: Vec<[f64; 4]> = rows.into_iter().flatten().collect();
    let pairs: Vec<(f64, f64)> = all.iter().map(|r| (r[3], r[2])).collect();
    let rms =
        |c: usize| (all.iter().map(|r| r[c] * r[c]).sum::<f64>() / all.len() as f64).sqrt() * 100.0;
    eprintln!(
        "over {} stereo frames: rms error {:.2} %, without the drift {:.2} %; rms drift \
         effect {:.2} %, model {:.2} %; correlation of effect and model {:+.2}",
        all.len(),
        rms(0),
        rms(1),
        rms(2),
        rms(3),
        correlation(&pairs),
    );
}

/// A stereo frame's drift regressor: its kinematic baseline b (frame t → its reference)
/// over |b|², times the time between the two frames (s/m). A drift of the kinematic
/// position at a steady rate u (m/s, in the camera frame) adds about u·Δt to b, so the
/// stereo frame's log scale reads about u·(Δt·b/|b|²) high (ADR 0021).
fn drift_regressor(b: &nalgebra::Vector3<f64>, dt_s: f64) -> nalgebra::Vector3<f64> {
    b * (dt_s / b.norm_squared())
}

/// The ridge fit of y = μ + x·u over `rows` (x, y): noise σ `sigma_y` per row, a prior
/// u ~ N(0, `sigma_u`² I) and none on μ. Returns (μ, u); None without rows.
fn drift_ridge_fit(
    rows: &[(nalgebra::Vector3<f64>, f64)],
    sigma_y: f64,
    sigma_u: f64,
) -> Option<(f64, nalgebra::Vector3<f64>)> {
    use nalgebra::{Matrix4, Vector4};
    if rows.is_empty() {
        return None;
    }
    let mut a = Matrix4::<f64>::zeros();
    let mut rhs = Vector4::<f64>::zeros();
    for (x, y) in rows {
        let z = Vector4::new(1.0, x.x, x.y, x.z);
        a += z * z.transpose() / (sigma_y * sigma_y);
        rhs += z * (*y / (sigma_y * sigma_y));
    }
    for k in 1..4 {
        a[(k, k)] += 1.0 / (sigma_u * sigma_u);
    }
    let sol = a.lu().solve(&rhs)?;
    Some((sol[0], nalgebra::Vector3::new(sol[1], sol[2], sol[3])))
}

/// Whether fitting the drift with the scale takes the drift out of the chain (printed;
/// `STEREO_FIT=seed,…` picks scenes; `cargo test -p metriscope_pipeline_tests --test
/// network_scale -- --ignored --nocapture stereo_drift_fit`; ADR 0022). The chain as
/// shipped runs at the true offset on the seed's kinematics (no tracking). Every frame is
/// also linked to the one before it ([`ddso_scale::stereo_chain::chain_scale`]), which
/// gives each frame's log scale up to one constant, U_t; at each stereo frame k, y_k =
/// ln c_k − U_k = μ + x_k·u + noise with x_k its [`drift_regressor`]. Causally, at each
/// stereo frame, a ridge fit over the stereo frames so far (σ_y `DRIFT_FIT_SIGMA_Y` %,
/// default 3; prior σ_u `DRIFT_FIT_SIGMA_U` mm/s, default 0.3; 0: no drift, μ̂ the median
/// of the y_k) over the stereo frames at most `DRIFT_FIT_WINDOW` frames back (default
/// all) gives û, and then:
/// - `corrected`: the stereo frame's scale times exp(−x_k·û), carried to the frames
///   chained from it as the chain carries it;
/// - `fitted`: every frame's scale exp(μ̂ + U_t) with the latest fit.
///
/// Both also with U_t from the true scales (`oracle`: what a perfect link would give).
/// And `hold`: every frame the latest stereo frame's scale, without links. Where a link
/// fails (no motion, too few pixels landing), U_t starts again at 0 from the next frame
/// with a scale while the earlier stereo frames stay in the fit (a limit of this
/// printout; its `oracle` rows, on the true scales, do not have it).
#[test]
#[ignore = "experiment printout (no tracking, 34 scenes)"]
fn stereo_drift_fit() {
    use ddso_scale::stereo_chain::{ScaleSource, StereoChainConfig, chain_scale};
    let cfg = StereoChainConfig::default();
    let env_f64 = |var: &str, default: f64| {
        std::env::var(var).ok().map_or(default, |v| {
            v.parse().unwrap_or_else(|_| panic!("{var}: a number"))
        })
    };
    let sigma_y = env_f64("DRIFT_FIT_SIGMA_Y", 3.0) * 1e-2;
    let sigma_u = env_f64("DRIFT_FIT_SIGMA_U", 0.3) * 1e-3;
    let window = env_f64("DRIFT_FIT_WINDOW", f64::INFINITY).min(1e9) as usize;
    let rows = on_two_threads(
        &picked_tuning_scenes("STEREO_FIT"),
        |&(scenario, style, seed)| {
            let scene = render_scene(scenario, style, seed);
            let cam = scene.cam;
            let truth_scales = true_scales_of(&scene);
            let off = scene.true_offset_ns;
            let k = &scene.kinematics;
            let out = stereo_chain_frames(&scene, k, off, 3);
            let n = out.len();
            let motion = |from: usize, to: usize| {
                k.smoothed_relative(
                    scene.frames[from].stamp_ns + off,
                    scene.frames[to].stamp_ns + off,
                    cfg.smoothing_samples,
                )
            };
            // U_t from links t → t − 1 at the chain's scales, from the first frame with one.
            let mut unit: Vec<Option<f64>> = vec![None; n];
            for t in 0..n {
                let Some(prev) = t.checked_sub(1) else {
                    continue;
                };
                match (unit[prev], out[prev].scale) {
                    (None, Some(_)) => unit[prev] = Some(0.0),
                    (None, None) => continue,
                    _ => {}
                }
                let (Some(u_prev), Some(s_prev)) = (unit[prev], out[prev].scale) else {
                    continue;
                };
                let Some(m) = motion(prev, t) else { continue };
                if let Some(s) = chain_scale(
                    &cam,
                    &scene.frames[t].relative,
                    &scene.frames[prev].relative,
                    &m,
                    s_prev,
                    s_prev,
                    cfg.chain_stride,
                    cfg.min_chain_pixels,
                ) {
                    unit[t] = Some(u_prev + (s / s_prev).ln());
                }
            }
            let index = |ns: i64| scene.index_of(ns);
            // The four variants' per-frame scales: (links, oracle) × (corrected, fitted).
            let mut scales = vec![vec![None; n]; 4];
            for (v, oracle) in [(0, false), (2, true)] {
                let mut fit_rows = Vec::new();
                let mut factor = vec![1.0; n];
                let mut latest: Option<(f64, nalgebra::Vector3<f64>)> = None;
                for t in 0..n {
                    let u_t = if oracle {
                        Some(truth_scales[t].ln())
                    } else {
                        unit[t]
                    };
                    match out[t].source {
                        Some(ScaleSource::Stereo {
                            reference_ns,
                            stereo,
                        }) => {
                            let j = index(reference_ns);
                            let x = motion(j, t).map(|m| {
                                drift_regressor(
                                    &m.translation.vector,
                                    (scene.frames[t].stamp_ns - reference_ns) as f64 * 1e-9,
                                )
                            });
                            if let (Some(x), Some(u_t)) = (x, u_t) {
                                fit_rows.push((t, x, stereo.scale.ln() - u_t));
                                let rows: Vec<_> = fit_rows
                                    .iter()
                                    .filter(|r| t - r.0 <= window)
                                    .map(|r| (r.1, r.2))
                                    .collect();
                                latest = if sigma_u > 0.0 {
                                    drift_ridge_fit(&rows, sigma_y, sigma_u)
                                } else {
                                    let mut y: Vec<f64> = rows.iter().map(|r| r.1).collect();
                                    Some((median(&mut y), nalgebra::Vector3::zeros()))
                                };
                                factor[t] = (-x.dot(&latest.expect("a fit").1)).exp();
                            }
                        }
                        Some(ScaleSource::Chained { from_ns }) => {
                            factor[t] = factor[index(from_ns)];
                        }
                        // The drift fit is of the chain without a vote.
                        Some(ScaleSource::Voted { .. }) | None => {}
                    }
                    scales[v][t] = out[t].scale.map(|s| s * factor[t]);
                    scales[v + 1][t] = latest.zip(u_t).map(|((mu, _), u)| (mu + u).exp());
                }
            }
            let shipped = PerFrameScore::of_truth(
                &out.iter().map(|f| f.scale).collect::<Vec<_>>(),
                &truth_scales,
            );
            // `hold`: each frame the latest stereo frame's scale, not carried by links.
            let mut held = None;
            let hold: Vec<Option<f64>> = out
                .iter()
                .map(|f| {
                    if let Some(ScaleSource::Stereo { stereo, .. }) = f.source {
                        held = Some(stereo.scale);
                    }
                    held
                })
                .collect();
            scales.push(hold);
            let scores: Vec<Option<PerFrameScore>> = scales
                .iter()
                .map(|s| PerFrameScore::of_truth(s, &truth_scales))
                .collect();
            eprintln!(
                "{scenario:?} {style:?} {seed}: shipped {}; corrected {}; fitted {}; oracle \
                 corrected {}; oracle fitted {}; hold {}",
                PerFrameScore::show(shipped),
                PerFrameScore::show(scores[0]),
                PerFrameScore::show(scores[1]),
                PerFrameScore::show(scores[2]),
                PerFrameScore::show(scores[3]),
                PerFrameScore::show(scores[4]),
            );
            std::iter::once(shipped).chain(scores).collect::<Vec<_>>()
        },
    );
    for (v, name) in [
        "shipped",
        "corrected",
        "fitted",
        "oracle corrected",
        "oracle fitted",
        "hold",
    ]
    .into_iter()
    .enumerate()
    {
        let seq: Vec<Option<f64>> = rows.iter().map(|r| r[v].map(|s| s.sequence)).collect();
        print_scale_summary(name, seq.iter().copied());
        print_scale_summary(
            &format!("{name}, matched"),
            rows.iter().map(|r| r[v].map(|s| s.matched)),
        );
        let have: Vec<f64> = seq.iter().flatten().copied().collect();
        let per_frame: Vec<f64> = rows
            .iter()
            .filter_map(|r| r[v].map(|s| s.per_frame))
            .collect();
        eprintln!(
            "{:30}  rms {:.2} %, per-frame median error, mean over scenes {:.2} %",
            "",
            rms(&have) * 100.0,
            per_frame.iter().sum::<f64>() / per_frame.len() as f64 * 100.0
        );
    }
}

/// How to read a stereo frame's scale from its matched pixels (printed; `STEREO_READ=seed,…`
/// picks scenes; `cargo test -p metriscope_pipeline_tests --test network_scale --
/// --ignored --nocapture stereo_scale_readers`; ADR 0022). The chain as shipped runs at
/// the true offset on the seed's kinematics (no tracking); each of its stereo frames is
/// matched again ([`ddso_scale::kinematic_stereo::frame_matches`]) and its scale read by
/// [`ddso_scale::kinematic_stereo::scale_over_frame`]'s models from the matched pixels, once from their matches
/// (`stereo`) and once from their true scales, GT depth / relative depth (`oracle`: what
/// the reading leaves without any matching error). Also the shipped line from only the
/// pixels whose patch's relative depth stays within 2 % of the centre's (`no edges`: no
/// occlusion edge in the patch, where the network's depth is blurred). Per scene the
/// median error over its stereo frames; over scenes the rms of those medians, since a
/// scene's stereo frames err together. `STEREO_READ_RIDGE` (default 0.01) is the
/// position terms' ridge.
#[test]
#[ignore = "experiment printout (no tracking, 34 scenes)"]
fn stereo_scale_readers() {
    use ddso_scale::kinematic_stereo::{PixelMatch, ScaleModel, frame_matches, scale_over_frame};
    use ddso_scale::stereo_chain::{ScaleSource, StereoChainConfig};
    let cfg = StereoChainConfig::default();
    let ridge: f64 = std::env::var("STEREO_READ_RIDGE")
        .ok()
        .map_or(0.01, |v| v.parse().expect("STEREO_READ_RIDGE: a number"));
    let names = ["line", "no edges", "plane", "quadratic"];
    let per_scene = on_two_threads(
        &picked_tuning_scenes("STEREO_READ"),
        |&(scenario, style, seed)| {
            let scene = render_scene(scenario, style, seed);
            let cam = scene.cam;
            let w = cam.width as usize;
            let truth_scales = true_scales_of(&scene);
            let off = scene.true_offset_ns;
            let out = stereo_chain_frames(&scene, &scene.kinematics, off, 3);
            let r = cfg.stereo.patch_radius;
            // Per variant, per stereo frame: (stereo, oracle) log errors.
            let mut errors: Vec<Vec<(f64, f64)>> = vec![Vec::new(); names.len()];
            for (t, f) in out.iter().enumerate() {
                let Some(ScaleSource::Stereo { reference_ns, .. }) = f.source else {
                    continue;
                };
                let j = scene.index_of(reference_ns);
                let Some(motion) = scene.kinematics.smoothed_relative(
                    reference_ns + off,
                    scene.frames[t].stamp_ns + off,
                    cfg.smoothing_samples,
                ) else {
                    continue;
                };
                let (ft, fj) = (scene.stereo_frame(t, &cfg), scene.stereo_frame(j, &cfg));
                let Some((matched, _)) = frame_matches(
                    &cam,
                    &ft.image,
                    &ft.depth,
                    &fj.image,
                    &motion,
                    None,
                    &cfg.stereo,
                )
                .expect("stereo") else {
                    continue;
                };
                let gt = &scene.frames[t].depth;
                let truth = truth_scales[t];
                let depth = &ft.depth;
                let no_edge = |u: usize, v: usize| {
                    let c = f64::from(depth[v * w + u]);
                    (v - r..=v + r).all(|y| {
                        (u - r..=u + r)
                            .all(|x| (f64::from(depth[y * w + x]) / c - 1.0).abs() <= 0.02)
                    })
                };
                let with = |oracle: bool| -> Vec<PixelMatch> {
                    matched
                        .iter()
                        .map(|p| PixelMatch {
                            scale: if oracle {
                                f64::from(gt[p.v * w + p.u]) / p.relative_depth
                            } else {
                                p.scale
                            },
                            ..*p
                        })
                        .collect()
                };
                let read = |v: usize, oracle: bool| -> Option<f64> {
                    let px = with(oracle);
                    let s = match v {
                        0 => scale_over_frame(&px, depth, w, ScaleModel::Line, ridge),
                        1 => {
                            let kept: Vec<_> =
                                px.into_iter().filter(|p| no_edge(p.u, p.v)).collect();
                            (kept.len() >= cfg.stereo.min_pixels)
                                .then(|| scale_over_frame(&kept, depth, w, ScaleModel::Line, ridge))
                                .flatten()
                        }
                        2 => scale_over_frame(&px, depth, w, ScaleModel::Plane, ridge),
                        _ => scale_over_frame(&px, depth, w, ScaleModel::Quadratic, ridge),
                    };
                    s.map(|s| (s / truth).ln())
                };
                for (v, e) in errors.iter_mut().enumerate() {
                    if let (Some(s), Some(o)) = (read(v, false), read(v, true)) {
                        e.push((s, o));
                    }
                }
            }
            let med = |v: &[(f64, f64)], k: usize| {
                (!v.is_empty()).then(|| {
                    median(
                        &mut v
                            .iter()
                            .map(|e| if k == 0 { e.0 } else { e.1 })
                            .collect::<Vec<_>>(),
                    )
                })
            };
            let row: Vec<(Option<f64>, Option<f64>, usize)> = errors
                .iter()
                .map(|e| (med(e, 0), med(e, 1), e.len()))
                .collect();
            eprintln!(
                "{scenario:?} {style:?} {seed}: {}",
                names
                    .iter()
                    .zip(&row)
                    .map(|(n, (s, o, k))| format!(
                        "{n} {} / {} ({k})",
                        s.map_or("-".into(), |s| format!("{:+.1}", s * 100.0)),
                        o.map_or("-".into(), |o| format!("{:+.1}", o * 100.0)),
                    ))
                    .collect::<Vec<_>>()
                    .join("; ")
            );
            row
        },
    );
    for (v, name) in names.iter().enumerate() {
        let col = |k: usize| -> Vec<f64> {
            per_scene
                .iter()
                .filter_map(|r| if k == 0 { r[v].0 } else { r[v].1 })
                .collect()
        };
        let (s, o) = (col(0), col(1));
        eprintln!(
            "{name:10}: scenes {}; stereo rms {:.2} %, within 3 % on {}; oracle rms {:.2} %, \
             within 3 % on {}; stereo frames {}",
            s.len(),
            rms(&s) * 100.0,
            within_3_percent(&s),
            rms(&o) * 100.0,
            within_3_percent(&o),
            per_scene.iter().map(|r| r[v].2).sum::<usize>(),
        );
    }
}

/// Where the chain loses against its own stereo frames (printed; `CHAIN_LOSS=seed,…`
/// picks scenes; `cargo test -p metriscope_pipeline_tests --test network_scale --
/// --ignored --nocapture chain_error_by_links`; ADR 0022). The chain as shipped at the
/// true offset (no tracking). Each chained frame is traced back along its links to the
/// stereo frame its scale came from (its anchor). Per scene, each frame against its own
/// true scale (signed medians): the stereo frames alone; every frame with its anchor's
/// error (what the chain would give with perfect links: the anchors weighted by the
/// frames they carry); the chain. Over all chained frames, what the links add to the
/// anchor's log error, by the number of links back to it.
#[test]
#[ignore = "diagnostic printout (no tracking, 34 scenes)"]
fn chain_error_by_links() {
    use ddso_scale::stereo_chain::ScaleSource;
    const BINS: [(u32, u32); 4] = [(1, 2), (3, 5), (6, 12), (13, u32::MAX)];
    let rows = on_two_threads(
        &picked_tuning_scenes("CHAIN_LOSS"),
        |&(scenario, style, seed)| {
            let scene = render_scene(scenario, style, seed);
            let truth = true_scales_of(&scene);
            let out = stereo_chain_frames(&scene, &scene.kinematics, scene.true_offset_ns, 3);
            let index = |ns: i64| scene.index_of(ns);
            // Per frame: (its log error, its anchor's log error, links back to it).
            let mut traced: Vec<Option<(f64, f64, u32)>> = vec![None; out.len()];
            for (t, f) in out.iter().enumerate() {
                let Some(s) = f.scale else { continue };
                let e = (s / truth[t]).ln();
                traced[t] = match f.source {
                    Some(ScaleSource::Stereo { .. }) => Some((e, e, 0)),
                    Some(ScaleSource::Chained { from_ns }) => {
                        traced[index(from_ns)].map(|(_, anchor, links)| (e, anchor, links + 1))
                    }
                    // A vote has no one anchor.
                    Some(ScaleSource::Voted { .. }) | None => None,
                };
            }
            let have: Vec<(f64, f64, u32)> = traced.iter().flatten().copied().collect();
            let med = |mut v: Vec<f64>| {
                if v.is_empty() {
                    f64::NAN
                } else {
                    median(&mut v)
                }
            };
            let stereo = med(have.iter().filter(|x| x.2 == 0).map(|x| x.0).collect());
            let anchored = med(have.iter().map(|x| x.1).collect());
            let chain = med(have.iter().map(|x| x.0).collect());
            eprintln!(
                "{scenario:?} {style:?} {seed}: stereo frames {:+.1} %, anchors weighted by \
                 the frames they carry {:+.1} %, chain {:+.1} % ({} frames)",
                stereo * 100.0,
                anchored * 100.0,
                chain * 100.0,
                have.len()
            );
            (stereo, anchored, chain, have)
        },
    );
    for (name, pick) in [("stereo frames", 0), ("anchors, weighted", 1), ("chain", 2)] {
        let v: Vec<f64> = rows
            .iter()
            .map(|r| [r.0, r.1, r.2][pick])
            .filter(|e| e.is_finite())
            .collect();
        eprintln!(
            "{name:18}: within 3 % on {} of {}, rms {:.2} %",
            within_3_percent(&v),
            v.len(),
            rms(&v) * 100.0
        );
    }
    let all: Vec<(f64, f64, u32)> = rows.iter().flat_map(|r| r.3.iter().copied()).collect();
    for (lo, hi) in BINS {
        let mut added: Vec<f64> = all
            .iter()
            .filter(|x| x.2 >= lo && x.2 <= hi)
            .map(|x| x.0 - x.1)
            .collect();
        if added.is_empty() {
            continue;
        }
        let n = added.len();
        let mut abs: Vec<f64> = added.iter().map(|e| e.abs()).collect();
        eprintln!(
            "links {lo}–{}: {n} frames, added to the anchor's error: median {:+.2} %, median \
             |·| {:.2} %",
            if hi == u32::MAX {
                "".to_owned()
            } else {
                hi.to_string()
            },
            median(&mut added) * 100.0,
            median(&mut abs) * 100.0
        );
    }
}

/// What became of one scene's stereo tries and frames ([`stereo_misses`]).
#[derive(Debug, Default, Clone)]
struct StereoMisses {
    frames: usize,
    with_scale: usize,
    /// Frames before the first with a scale, and after it without one.
    before_first: usize,
    gaps: usize,
    tries: usize,
    stereo: usize,
    partial_window: usize,
    no_earlier_frame: usize,
    spacing: usize,
    no_kinematics: usize,
    /// The longest baseline (m) of each try that had none long enough.
    short_baselines: Vec<f64>,
    speed: usize,
    offset_margin: usize,
    no_depth: usize,
    coarse: usize,
    /// The matched pixels of each try with too few.
    too_few: Vec<usize>,
    /// The pixels of the tries that matched too few, by what became of them.
    tally: ddso_scale::kinematic_stereo::PixelTally,
    /// The stereo frames' matched pixels.
    stereo_pixels: Vec<usize>,
}

impl StereoMisses {
    fn of(out: &[ddso_scale::stereo_chain::FrameScale]) -> Self {
        use ddso_scale::kinematic_stereo::MatchMiss;
        use ddso_scale::stereo_chain::{ReferenceMiss, ScaleSource, StereoMiss};
        let mut m = Self {
            frames: out.len(),
            ..Self::default()
        };
        let first = out.iter().position(|f| f.scale.is_some());
        for (t, f) in out.iter().enumerate() {
            match (f.scale, first) {
                (Some(_), _) => m.with_scale += 1,
                (None, Some(first)) if t > first => m.gaps += 1,
                (None, _) => m.before_first += 1,
            }
            if let Some(ScaleSource::Stereo { stereo, .. }) = f.source {
                m.tries += 1;
                m.stereo += 1;
                m.stereo_pixels.push(stereo.pixels);
            }
            let Some(miss) = f.stereo_miss else { continue };
            m.tries += 1;
            match miss {
                StereoMiss::PartialWindow => m.partial_window += 1,
                StereoMiss::NoReference(r) => match r {
                    ReferenceMiss::NoEarlierFrame => m.no_earlier_frame += 1,
                    ReferenceMiss::Spacing => m.spacing += 1,
                    ReferenceMiss::NoKinematics => m.no_kinematics += 1,
                    ReferenceMiss::Baseline { longest_m } => m.short_baselines.push(longest_m),
                    ReferenceMiss::Speed => m.speed += 1,
                    ReferenceMiss::OffsetMargin => m.offset_margin += 1,
                },
                StereoMiss::Matching(MatchMiss::NoDepth) => m.no_depth += 1,
                StereoMiss::Matching(MatchMiss::Coarse(_)) => m.coarse += 1,
                StereoMiss::Matching(MatchMiss::TooFewPixels(t)) => {
                    m.too_few.push(t.matched);
                    m.tally.add(&t);
                }
            }
        }
        m
    }

    fn add(&mut self, o: &Self) {
        self.frames += o.frames;
        self.with_scale += o.with_scale;
        self.before_first += o.before_first;
        self.gaps += o.gaps;
        self.tries += o.tries;
        self.stereo += o.stereo;
        self.partial_window += o.partial_window;
        self.no_earlier_frame += o.no_earlier_frame;
        self.spacing += o.spacing;
        self.no_kinematics += o.no_kinematics;
        self.short_baselines.extend(&o.short_baselines);
        self.speed += o.speed;
        self.offset_margin += o.offset_margin;
        self.no_depth += o.no_depth;
        self.coarse += o.coarse;
        self.too_few.extend(&o.too_few);
        self.tally.add(&o.tally);
        self.stereo_pixels.extend(&o.stereo_pixels);
    }

    fn line(&self) -> String {
        let pc = |n: usize, of: usize| 100.0 * n as f64 / of.max(1) as f64;
        let med = |v: &[f64]| {
            if v.is_empty() {
                f64::NAN
            } else {
                median(&mut v.to_vec())
            }
        };
        let as_f = |v: &[usize]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
        format!(
            "scale on {:.1} % of frames ({:.1} % before the first, {:.1} % in gaps); {} tries, \
             stereo {:.1} %; no whole window {:.1} %; no reference: none held {:.1} %, \
             spacing {:.1} %, no kinematics {:.1} %, baseline {:.1} % (longest median \
             {:.2} mm), speed {:.1} %, margin {:.1} %; matching: no depth {:.1} %, coarse \
             {:.1} %, too few pixels {:.1} % (median {} matched; stereo frames {})",
            pc(self.with_scale, self.frames),
            pc(self.before_first, self.frames),
            pc(self.gaps, self.frames),
            self.tries,
            pc(self.stereo, self.tries),
            pc(self.partial_window, self.tries),
            pc(self.no_earlier_frame, self.tries),
            pc(self.spacing, self.tries),
            pc(self.no_kinematics, self.tries),
            pc(self.short_baselines.len(), self.tries),
            med(&self.short_baselines) * 1e3,
            pc(self.speed, self.tries),
            pc(self.offset_margin, self.tries),
            pc(self.no_depth, self.tries),
            pc(self.coarse, self.tries),
            pc(self.too_few.len(), self.tries),
            med(&as_f(&self.too_few)),
            med(&as_f(&self.stereo_pixels)),
        )
    }
}

/// Why the stereo chain's tries give no scale, on the roll gate's tuning scenes at the
/// true offset (printed; `cargo test -p metriscope_pipeline_tests --test network_scale --
/// --ignored --nocapture stereo_misses`; `STEREO_MISSES=seed,…` picks scenes; the chain
/// as [`stereo_chain_frames`] sets it, so that its knobs apply): per scene and over all,
/// the frames with a scale and where those without lie, each try's outcome by the first
/// rule or test that failed ([`ddso_scale::stereo_chain::StereoMiss`]), and, over the
/// tries that matched too few pixels, what became of their pixels (ADR 0025).
#[test]
#[ignore = "diagnostic printout (no tracking, 34 scenes)"]
fn stereo_misses() {
    let rows = on_two_threads(
        &picked_tuning_scenes("STEREO_MISSES"),
        |&(scenario, style, seed)| {
            let scene = render_scene(scenario, style, seed);
            let out = stereo_chain_frames(
                &scene,
                &scene.kinematics,
                scene.true_offset_ns,
                sparse_stereo_every(),
            );
            let m = StereoMisses::of(&out);
            eprintln!("{scenario:?} {style:?} {seed}: {}", m.line());
            m
        },
    );
    let mut all = StereoMisses::default();
    for r in &rows {
        all.add(r);
    }
    eprintln!("all {} scenes: {}", rows.len(), all.line());
    let t = all.tally;
    let pc = |n: usize| 100.0 * n as f64 / t.tried().max(1) as f64;
    eprintln!(
        "pixels of the tries with too few matched ({}): matched {:.1} %, no depth {:.1} %, \
         glare {:.1} %, flat {:.1} %, out of view {:.1} %, weak {:.1} %, at the search's \
         edge {:.1} %, ambiguous {:.1} %, no parallax {:.1} %",
        t.tried(),
        pc(t.matched),
        pc(t.no_depth),
        pc(t.glare),
        pc(t.flat),
        pc(t.out_of_view),
        pc(t.weak),
        pc(t.at_search_edge),
        pc(t.ambiguous),
        pc(t.no_parallax)
    );
    let coverage: Vec<f64> = rows
        .iter()
        .map(|r| r.with_scale as f64 / r.frames.max(1) as f64)
        .collect();
    eprintln!(
        "scenes with a scale on under 60 % of frames: {}",
        coverage.iter().filter(|&&c| c < 0.6).count()
    );
}

/// Over scenes' scores: how many within 3 % over the sequence and matched, their worst
/// and rms, and the median per-frame error (the printouts' summary lines).
fn score_summary(got: &[PerFrameScore]) -> String {
    let seq: Vec<f64> = got.iter().map(|s| s.sequence).collect();
    let matched: Vec<f64> = got.iter().map(|s| s.matched).collect();
    let mut per_frame: Vec<f64> = got.iter().map(|s| s.per_frame).collect();
    format!(
        "sequence within 3 % on {} of {} (worst {:.1} %, rms {:.2} %), matched within 3 % on \
         {} (worst {:.1} %, rms {:.2} %), per frame median {:.2} %",
        within_3_percent(&seq),
        got.len(),
        worst_error(&seq) * 100.0,
        rms(&seq) * 100.0,
        within_3_percent(&matched),
        worst_error(&matched) * 100.0,
        rms(&matched) * 100.0,
        median(&mut per_frame) * 100.0
    )
}

/// A chain setting of [`stereo_chain_variants`]: its label and what it changes.
#[derive(Debug, Clone)]
struct ChainVariant {
    label: String,
    vote_window: usize,
    filter: Option<ddso_scale::stereo_chain::StereoFilter>,
}

impl ChainVariant {
    /// `vote=frames`, `filter=tuned|off|a/c/r0/q` ([`filter_setting`] with `/` between the
    /// numbers); the rest as shipped (ADR 0023's weak-stereo patch adds `baseline=mm` and
    /// `speed=mm/s`).
    fn parse(text: &str) -> Self {
        let d = ddso_scale::stereo_chain::StereoChainConfig::default();
        let mut v = Self {
            label: text.trim().to_owned(),
            vote_window: d.vote_window,
            filter: d.filter,
        };
        for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (key, value) = part
                .split_once('=')
                .unwrap_or_else(|| panic!("STEREO_VARIANTS: key=value, not {part:?}"));
            let number = || -> f64 {
                value
                    .parse()
                    .unwrap_or_else(|_| panic!("STEREO_VARIANTS: {key}={value} is no number"))
            };
            match key {
                "vote" => v.vote_window = number() as usize,
                "filter" => v.filter = filter_setting(value),
                other => panic!("STEREO_VARIANTS: vote or filter, not {other:?}"),
            }
        }
        v
    }

    /// Its label, or "as shipped" for the empty one.
    fn name(&self) -> &str {
        if self.label.is_empty() {
            "as shipped"
        } else {
            &self.label
        }
    }

    fn config(
        &self,
        base: &ddso_scale::stereo_chain::StereoChainConfig,
    ) -> ddso_scale::stereo_chain::StereoChainConfig {
        ddso_scale::stereo_chain::StereoChainConfig {
            vote_window: self.vote_window,
            filter: self.filter,
            ..base.clone()
        }
    }
}

/// Tuning printout (true offsets, the scenes' own kinematics, no tracking): chain settings
/// side by side, each frame against its own true scale (`matched`, `per frame`) and the
/// sequence's median against the median truth. `STEREO_VARIANTS` lists the settings,
/// `;`-separated, each as [`ChainVariant::parse`] reads it (an empty one is the shipped
/// chain); without it `STEREO_VOTES=frames,…` gives one per vote window (0: the shipped
/// chain). The first setting is the one the others are also scored against on its
/// frames. `VOTE_SCENES=seed,…` picks tuning scenes.
#[test]
#[ignore = "tuning printout, minutes"]
fn stereo_chain_variants() {
    let variants: Vec<ChainVariant> = match std::env::var("STEREO_VARIANTS") {
        Ok(list) => list.split(';').map(ChainVariant::parse).collect(),
        Err(_) => std::env::var("STEREO_VOTES")
            .unwrap_or_else(|_| "0,15,30,45".into())
            .split(',')
            .map(|w| ChainVariant::parse(&format!("vote={}", w.trim())))
            .collect(),
    };
    let rows = on_two_threads(
        &picked_tuning_scenes("VOTE_SCENES"),
        |&(scenario, style, seed)| {
            let scene = render_scene(scenario, style, seed);
            let truth = true_scales_of(&scene);
            let base = ddso_scale::stereo_chain::StereoChainConfig {
                reference_rule: reference_rule_setting(),
                ..Default::default()
            };
            // Per setting: each frame's scale, and each frame's own stereo scale.
            type Scales = Vec<Option<f64>>;
            let scores: Vec<(Scales, Scales)> = variants
                .iter()
                .map(|w| {
                    let cfg = w.config(&base);
                    let out =
                        run_stereo_chain(&scene, &scene.kinematics, scene.true_offset_ns, &cfg);
                    let scales: Vec<Option<f64>> = out.iter().map(|f| f.scale).collect();
                    (scales, stereo_only(&out))
                })
                .collect();
            // The stereo frames' own scales (the same in every setting), and each setting's
            // scales on the frames where the first setting's have one (the vote reaches frames
            // that the chain does not: those alone would move the scores).
            let stereo = PerFrameScore::of_truth(&scores[0].1, &truth);
            let on_first: Vec<Option<PerFrameScore>> = scores
                .iter()
                .map(|(s, _)| {
                    let same: Vec<Option<f64>> = s
                        .iter()
                        .zip(&scores[0].0)
                        .map(|(v, first)| first.and(*v))
                        .collect();
                    PerFrameScore::of_truth(&same, &truth)
                })
                .collect();
            let scores: Vec<(Option<PerFrameScore>, Option<PerFrameScore>)> = scores
                .iter()
                .zip(on_first)
                .map(|((s, _), f)| (PerFrameScore::of_truth(s, &truth), f))
                .collect();
            let line = variants
                .iter()
                .zip(&scores)
                .map(|(w, s)| {
                    format!(
                        "{}: {}, on the first's frames matched {}",
                        w.name(),
                        PerFrameScore::show(s.0),
                        s.1.map_or("none".into(), |f| format!("{:+.1} %", f.matched * 100.0))
                    )
                })
                .collect::<Vec<_>>()
                .join(" | ");
            eprintln!(
                "{scenario:?} {style:?} {seed}: stereo frames {} | {line}",
                PerFrameScore::show(stereo)
            );
            scores
        },
    );
    for (i, w) in variants.iter().enumerate() {
        let got: Vec<PerFrameScore> = rows.iter().filter_map(|r| r[i].0).collect();
        let on_first: Vec<f64> = rows
            .iter()
            .filter_map(|r| r[i].1)
            .map(|f| f.matched)
            .collect();
        eprintln!(
            "{:24}: {}; on the first's frames matched within 3 % on {} (rms {:.2} %)",
            w.name(),
            score_summary(&got),
            within_3_percent(&on_first),
            rms(&on_first) * 100.0
        );
    }
}

/// Tuning printout (true offsets, the scenes' own kinematics, no tracking; `BASELINE_SCENES=seed,…`
/// picks scenes): the shipped chain's stereo frames binned by their kinematic baseline
/// and by its speed (baseline over the time to the reference), each bin's error against
/// the frame's true scale, and how many frames a bin's stereo frames carry (themselves
/// included; each chained frame traced back along its links to its stereo frame), with
/// the rms over those frames of their stereo frame's error. Which stereo frames the chain
/// leans on, and whether those are the worse ones.
#[test]
#[ignore = "tuning printout, minutes"]
fn stereo_error_by_baseline() {
    use ddso_scale::stereo_chain::{ScaleSource, StereoChainConfig};
    let half = StereoChainConfig::default().smoothing_samples;
    // Per stereo frame: (log error, baseline m, speed m/s, frames it carries).
    type Row = (f64, f64, f64, usize);
    let rows = on_two_threads(
        &picked_tuning_scenes("BASELINE_SCENES"),
        |&(scenario, style, seed)| {
            let scene = render_scene(scenario, style, seed);
            let truth = true_scales_of(&scene);
            let offset = scene.true_offset_ns;
            let out = stereo_chain_frames(&scene, &scene.kinematics, offset, 3);
            let mut anchor: Vec<Option<usize>> = vec![None; out.len()];
            let mut carried = vec![0usize; out.len()];
            let mut stereo = Vec::new();
            for (t, f) in out.iter().enumerate() {
                match f.source {
                    Some(ScaleSource::Stereo {
                        reference_ns,
                        stereo: s,
                    }) => {
                        anchor[t] = Some(t);
                        let b = scene
                            .kinematics
                            .smoothed_relative(reference_ns + offset, f.stamp_ns + offset, half)
                            .map_or(f64::NAN, |m| m.translation.vector.norm());
                        let dt = (f.stamp_ns - reference_ns) as f64 * 1e-9;
                        stereo.push((t, (s.scale / truth[t]).ln(), b, b / dt));
                    }
                    Some(ScaleSource::Chained { from_ns }) => {
                        anchor[t] = anchor[scene.index_of(from_ns)];
                    }
                    _ => {}
                }
                if let Some(a) = anchor[t] {
                    carried[a] += 1;
                }
            }
            stereo
                .into_iter()
                .map(|(t, e, b, v)| (e, b, v, carried[t]))
                .collect::<Vec<_>>()
        },
    );
    let all: Vec<Row> = rows.into_iter().flatten().collect();
    let show = |name: &str, pick: &dyn Fn(&Row) -> bool| {
        let bin: Vec<&Row> = all.iter().filter(|x| pick(x)).collect();
        if bin.is_empty() {
            return;
        }
        let errors: Vec<f64> = bin.iter().map(|x| x.0).collect();
        let frames: usize = bin.iter().map(|x| x.3).sum();
        let weighted =
            (bin.iter().map(|x| x.0 * x.0 * x.3 as f64).sum::<f64>() / frames.max(1) as f64).sqrt();
        let mut abs: Vec<f64> = errors.iter().map(|e| e.abs()).collect();
        eprintln!(
            "{name:24}: {:4} stereo frames, rms {:.2} %, median |·| {:.2} %, mean {:+.2} %; \
             they carry {frames} frames ({:.1} each), rms over those {:.2} %",
            bin.len(),
            rms(&errors) * 100.0,
            median(&mut abs) * 100.0,
            errors.iter().sum::<f64>() / errors.len() as f64 * 100.0,
            frames as f64 / bin.len() as f64,
            weighted * 100.0
        );
    };
    show("all", &|_| true);
    for (lo, hi) in [(3.0, 4.0), (4.0, 6.0), (6.0, 10.0), (10.0, f64::INFINITY)] {
        show(&format!("baseline {lo}–{hi} mm"), &|x| {
            x.1 * 1e3 >= lo && x.1 * 1e3 < hi
        });
    }
    for (lo, hi) in [(0.0, 3.0), (3.0, 6.0), (6.0, 12.0), (12.0, f64::INFINITY)] {
        show(&format!("speed {lo}–{hi} mm/s"), &|x| {
            x.2 * 1e3 >= lo && x.2 * 1e3 < hi
        });
    }
    for (lo, hi) in [(0, 3), (3, 6), (6, 15), (15, usize::MAX)] {
        let name = if hi == usize::MAX {
            format!("carrying {lo} frames or more")
        } else {
            format!("carrying {lo}–{hi} frames")
        };
        show(&name, &|x| x.3 >= lo && x.3 < hi);
    }
}

/// Tuning printout (true offsets, the scenes' own kinematics, no tracking;
/// `FILTER_SCENES=seed,…` picks scenes): the shipped chain against a filter of its own
/// stereo frames, each weighed by the error its baseline predicts. Per frame the log scale
/// is carried from the frame `chain_step` back through the same link the chain uses
/// (variance + q² a link); a stereo frame's own scale updates it with variance
/// (a / |b|)² + (c / speed)² + r0² (b its kinematic baseline, speed b over the time to
/// its reference: the jitter's and the drift's shares, ADR 0023). `FILTER_SETS=a_mm,c_mm_per_s,r0,q;…`
/// lists the parameter sets.
#[test]
#[ignore = "tuning printout, minutes"]
fn stereo_weighted_filter() {
    use ddso_scale::stereo_chain::{ScaleSource, StereoChainConfig, chain_scale};
    let sets: Vec<[f64; 4]> = std::env::var("FILTER_SETS")
        .unwrap_or_else(|_| "0.18,0.22,0.01,0.003".into())
        .split(';')
        .map(|set| {
            let v: Vec<f64> = set
                .split(',')
                .map(|x| x.trim().parse().expect("FILTER_SETS: numbers"))
                .collect();
            [v[0] * 1e-3, v[1] * 1e-3, v[2], v[3]]
        })
        .collect();
    let cfg = StereoChainConfig::default();
    let rows = on_two_threads(
        &picked_tuning_scenes("FILTER_SCENES"),
        |&(scenario, style, seed)| {
            let scene = render_scene(scenario, style, seed);
            let truth = true_scales_of(&scene);
            let offset = scene.true_offset_ns;
            let out = stereo_chain_frames(&scene, &scene.kinematics, offset, 3);
            let chain: Vec<Option<f64>> = out.iter().map(|f| f.scale).collect();
            let motion = |from: usize, to: usize| {
                scene.kinematics.smoothed_relative(
                    scene.frames[from].stamp_ns + offset,
                    scene.frames[to].stamp_ns + offset,
                    cfg.smoothing_samples,
                )
            };
            let mut scores = vec![PerFrameScore::of_truth(&chain, &truth)];
            for &[a, c, r0, q] in &sets {
                let n = out.len();
                let mut state: Vec<Option<(f64, f64)>> = vec![None; n];
                for t in 0..n {
                    let step = cfg.chain_step;
                    let predicted =
                        (t >= step)
                            .then(|| state[t - step])
                            .flatten()
                            .and_then(|(x, p)| {
                                // The motion from frame t to the frame it links to.
                                let m = motion(t - step, t)?;
                                let s = chain_scale(
                                    &scene.cam,
                                    &scene.frames[t].relative,
                                    &scene.frames[t - step].relative,
                                    &m,
                                    x.exp(),
                                    x.exp(),
                                    cfg.chain_stride,
                                    cfg.min_chain_pixels,
                                )?;
                                Some((s.ln(), p + q * q))
                            });
                    let measured = match out[t].source {
                        Some(ScaleSource::Stereo {
                            reference_ns,
                            stereo,
                        }) => {
                            let j = scene.index_of(reference_ns);
                            motion(j, t).map(|m| {
                                let b = m.translation.vector.norm();
                                let dt = (scene.frames[t].stamp_ns - reference_ns) as f64 * 1e-9;
                                let r = (a / b).powi(2) + (c * dt / b).powi(2) + r0 * r0;
                                (stereo.scale.ln(), r)
                            })
                        }
                        _ => None,
                    };
                    state[t] = match (predicted, measured) {
                        (Some((x, p)), Some((z, r))) => {
                            let k = p / (p + r);
                            Some((x + k * (z - x), (1.0 - k) * p))
                        }
                        (Some(s), None) | (None, Some(s)) => Some(s),
                        (None, None) => None,
                    };
                }
                let filtered: Vec<Option<f64>> =
                    state.iter().map(|s| s.map(|(x, _)| x.exp())).collect();
                scores.push(PerFrameScore::of_truth(&filtered, &truth));
            }
            eprintln!(
                "{scenario:?} {style:?} {seed}: {}",
                scores
                    .iter()
                    .map(|s| PerFrameScore::show(*s))
                    .collect::<Vec<_>>()
                    .join(" | ")
            );
            scores
        },
    );
    for i in 0..=sets.len() {
        let got: Vec<PerFrameScore> = rows.iter().filter_map(|r| r[i]).collect();
        let name = if i == 0 {
            "the chain as shipped".to_owned()
        } else {
            let [a, c, r0, q] = sets[i - 1];
            format!(
                "a {:.2} mm, c {:.2} mm/s, r0 {:.1} %, q {:.2} %",
                a * 1e3,
                c * 1e3,
                r0 * 100.0,
                q * 100.0
            )
        };
        eprintln!("{name:44}: {}", score_summary(&got));
    }
}
