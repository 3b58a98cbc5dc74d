//! The ensemble labels on simulated sequences of a training style (`mottled`; the chain
//! check's tuning scenes abdomen 71 and folds 72), with a real arm's kinematic error and an extra 40 ms of kinematics delay the
//! chain must find: most frames get a label, and the labels are metric to within the
//! chain's own errors (relative depth and scale) against the simulator's ground truth,
//! which the chain never sees. The printout is what `metriscope labels ensemble`
//! reports; these are tuning numbers.

use std::path::Path;

use ddso_scale::{OffsetOutcome, StampedPose};
use metric_depth::ensemble::{Ensemble, EnsembleConfig};
use metriscope_depthnet::inference::DepthEstimator;
use metriscope_sim::{Scenario, SimConfig, Simulation, Style};

const DELAY_NS: i64 = 40_000_000;

struct Score {
    frames: usize,
    labelled: usize,
    abs_rel: f64,
    scale_error: f64,
    offset_error_ms: f64,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn labels(scenario: Scenario, seed: u64, frames: usize) -> Score {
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
    let offset_error_ms = match r.offset {
        Some(OffsetOutcome::Found { offset_ns, .. }) => offset_ns as f64 / 1e6 - true_offset_ms,
        other => panic!("no offset: {other:?}"),
    };
    let (mut abs_rel, mut scale_errors) = (Vec::new(), Vec::new());
    for (f, gt) in r.frames.iter().zip(&truth) {
        let (Some(scale), Some(label)) = (f.scale(), f.label()) else {
            continue;
        };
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
    let labelled = r.labelled();
    let score = Score {
        frames,
        labelled,
        abs_rel: abs_rel.iter().sum::<f64>() / labelled.max(1) as f64,
        scale_error: if scale_errors.is_empty() {
            f64::NAN
        } else {
            median(&mut scale_errors)
        },
        offset_error_ms,
    };
    eprintln!(
        "{scenario:?} seed {seed}: {} of {} frames labelled, tracking failures {}, label Abs \
         Rel (metric) {:.4}, scale error median |·| {:.2} %, offset error {:+.1} ms",
        score.labelled,
        score.frames,
        r.tracking_failures,
        score.abs_rel,
        100.0 * score.scale_error,
        score.offset_error_ms
    );
    score
}

#[test]
fn ensemble_labels_are_metric_on_a_training_style() {
    // When this was written: 148 and 148 of 150 labelled, label Abs Rel 0.103 and 0.041,
    // scale error 6.4 and 2.1 %, offset error +0.8 and +3.9 ms. The bounds are the chain
    // check's guards on these scenes (`tests/pipeline/tests/network_scale.rs`: scale
    // within 15 %, offset within one frame); a label off by its scale error plus the
    // relative depth's own Abs Rel (0.03–0.04 here) stays under 0.15 + 0.05.
    for (scenario, seed) in [(Scenario::Abdomen, 71), (Scenario::Folds, 72)] {
        let s = labels(scenario, seed, 150);
        assert!(
            s.labelled >= s.frames / 2,
            "{} of {} labelled",
            s.labelled,
            s.frames
        );
        assert!(
            s.offset_error_ms.abs() <= 40.0,
            "offset {} ms off",
            s.offset_error_ms
        );
        assert!(s.scale_error <= 0.15, "scale error {}", s.scale_error);
        assert!(s.abs_rel <= 0.2, "label Abs Rel {}", s.abs_rel);
    }
}
