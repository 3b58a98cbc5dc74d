//! The ensemble labels on simulated sequences of a training style (`mottled`; the chain
//! check's tuning scenes abdomen 71 and folds 72), with a real arm's kinematic error and
//! an extra 40 ms of kinematics delay the chain must find: most frames get a label, and
//! the labels are metric to within the chain's own errors (relative depth and scale)
//! against the simulator's ground truth, which the chain never sees. Both scale sources
//! are scored from one run: the labels take the stereo chain's (the default), and DDSO,
//! which runs for the time offset, has its own estimate on every frame. The printout is
//! what `metriscope labels ensemble` reports; these are tuning numbers.

use std::path::Path;

use ddso_scale::{OffsetOutcome, StampedPose};
use metric_depth::ensemble::{ChainFrame, Ensemble, EnsembleConfig, LabelScale};
use metric_depth::teacher::to_metric;
use metriscope_depthnet::inference::DepthEstimator;
use metriscope_sim::{Scenario, SimConfig, Simulation, Style};

const DELAY_NS: i64 = 40_000_000;

#[derive(Debug)]
struct Score {
    frames: usize,
    labelled: usize,
    abs_rel: f64,
    scale_error: f64,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Labels of one source against the truth: mean metric Abs Rel over the labelled frames
/// and the median |scale / true scale − 1|, the true scale median(truth) / median(relative).
fn score(
    frames: &[ChainFrame],
    truth: &[Vec<f32>],
    scale_of: impl Fn(&ChainFrame) -> Option<f64>,
) -> Score {
    let (mut abs_rel, mut scale_errors) = (Vec::new(), Vec::new());
    for (f, gt) in frames.iter().zip(truth) {
        let Some(scale) = scale_of(f) else {
            continue;
        };
        let label = to_metric(&f.relative, scale);
        let (mut sum, mut n) = (0.0, 0.0);
        let (mut g, mut p) = (Vec::new(), Vec::new());
        for ((&l, &t), &rel) in label.iter().zip(gt).zip(&f.relative) {
            if t.is_finite() && t > 0.0 && l.is_finite() {
                sum += (f64::from(l) - f64::from(t)).abs() / f64::from(t);
                n += 1.0;
                g.push(f64::from(t));
                p.push(f64::from(rel));
            }
        }
        abs_rel.push(sum / n);
        scale_errors.push((scale / (median(&mut g) / median(&mut p)) - 1.0).abs());
    }
    Score {
        frames: frames.len(),
        labelled: abs_rel.len(),
        abs_rel: abs_rel.iter().sum::<f64>() / abs_rel.len().max(1) as f64,
        scale_error: if scale_errors.is_empty() {
            f64::NAN
        } else {
            median(&mut scale_errors)
        },
    }
}

/// The stereo chain's labels, DDSO's, and the offset's error (ms).
fn labels(scenario: Scenario, seed: u64, frames: usize) -> (Score, Score, f64) {
    let weights =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../weights/mono_depth_sim.safetensors");
    let net = DepthEstimator::load(&weights, None).expect("shipped weights");
    let mut sim = Simulation::new(SimConfig {
        scenario,
        style: Style::Mottled,
        seed,
        frames,
        ..SimConfig::default()
    })
    .expect("sim");
    let cam = *sim.camera();
    let mut chain = Ensemble::new(&net, &EnsembleConfig::default()).expect("chain");
    let mut truth = Vec::new();
    for i in 0..frames {
        let f = sim.render(i);
        chain.push_frame(f.stamp_ns, &cam, &f.rgb).expect("frame");
        truth.push(f.depth);
    }
    for j in sim.joint_samples() {
        chain.push_kinematics(StampedPose {
            stamp_ns: j.stamp_ns + DELAY_NS,
            pose: sim.arm.camera_pose(&j.positions),
        });
    }
    let true_offset_ms = sim.kinematic_error.latency_s * 1e3 + DELAY_NS as f64 / 1e6;
    let r = chain.finish().expect("finish");
    assert_eq!(r.scale_source, "kinematic_stereo", "the default source");
    let offset_error_ms = match r.offset {
        Some(OffsetOutcome::Found { offset_ns, .. }) => offset_ns as f64 / 1e6 - true_offset_ms,
        other => panic!("no offset: {other:?}"),
    };
    let stereo = score(&r.frames, &truth, ChainFrame::scale);
    assert_eq!(stereo.labelled, r.labelled());
    assert!(
        r.frames.iter().all(|f| f.stereo.is_some()),
        "the chain gives every frame a result"
    );
    let ddso = score(&r.frames, &truth, ChainFrame::ddso_scale);
    for (name, s) in [("stereo chain", &stereo), ("DDSO", &ddso)] {
        eprintln!(
            "{scenario:?} seed {seed}, {name}: {} of {} frames labelled, tracking failures \
             {}, label Abs Rel (metric) {:.4}, scale error median |·| {:.2} %, offset \
             error {offset_error_ms:+.1} ms",
            s.labelled,
            s.frames,
            r.tracking_failures,
            s.abs_rel,
            100.0 * s.scale_error,
        );
    }
    (stereo, ddso, offset_error_ms)
}

#[test]
fn ensemble_labels_are_metric_on_a_training_style() {
    // When this was written, the stereo chain: 133 and 115 of 150 labelled, label Abs Rel
    // 0.039 and 0.032, scale error 4.1 and 1.3 %; DDSO: 126 and 148, 0.058 and 0.044,
    // 2.2 and 3.3 %; offset error +0.8 and +3.9 ms. The bounds are the chain check's
    // guards on these scenes (`tests/pipeline/tests/network_scale.rs`: scale within 15 %,
    // offset within one frame); a label off by its scale error plus the relative depth's
    // own Abs Rel (0.03–0.04 here) stays under 0.15 + 0.05. The chain needs parallax
    // before its first scale, so it labels fewer frames: at least half.
    for (scenario, seed) in [(Scenario::Abdomen, 71), (Scenario::Folds, 72)] {
        let (stereo, ddso, offset_error_ms) = labels(scenario, seed, 150);
        assert!(
            offset_error_ms.abs() <= 40.0,
            "offset {offset_error_ms} ms off"
        );
        for s in [&stereo, &ddso] {
            assert!(s.labelled >= s.frames / 2, "{s:?}");
            assert!(s.scale_error <= 0.15, "{s:?}");
            assert!(s.abs_rel <= 0.2, "{s:?}");
        }
    }
}

#[test]
fn the_ddso_source_labels_by_ddso_alone() {
    let weights =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../weights/mono_depth_sim.safetensors");
    let net = DepthEstimator::load(&weights, None).expect("shipped weights");
    let frames = 80;
    let mut sim = Simulation::new(SimConfig {
        scenario: Scenario::Folds,
        style: Style::Mottled,
        seed: 72,
        frames,
        ..SimConfig::default()
    })
    .expect("sim");
    let cam = *sim.camera();
    let cfg = EnsembleConfig {
        scale: LabelScale::Ddso,
        ..EnsembleConfig::default()
    };
    let mut chain = Ensemble::new(&net, &cfg).expect("chain");
    for i in 0..frames {
        let f = sim.render(i);
        chain.push_frame(f.stamp_ns, &cam, &f.rgb).expect("frame");
    }
    for j in sim.joint_samples() {
        chain.push_kinematics(StampedPose {
            stamp_ns: j.stamp_ns,
            pose: sim.arm.camera_pose(&j.positions),
        });
    }
    let r = chain.finish().expect("finish");
    assert_eq!(r.scale_source, "ddso");
    assert!(r.labelled() > 0, "DDSO gives most frames a scale here");
    for f in &r.frames {
        assert!(f.stereo.is_none(), "the chain did not run");
        assert_eq!(f.scale(), f.ddso_scale());
        assert_eq!(f.label(), f.ddso_scale().map(|s| to_metric(&f.relative, s)));
    }
}
