//! The trainer on simulated frames: deterministic per seed, the loss falls, and weights
//! survive a safetensors round trip exactly.

use metriscope_depthnet::depth_net::DepthNetConfig;
use metriscope_depthnet::pose_net::PoseNetConfig;
use metriscope_depthnet::train::{DepthSample, Snippet, TrainConfig, Trainer};
use metriscope_sim::{Scenario, SimConfig, Simulation};

/// The simulation the snippets are rendered from.
fn simulation(n: usize) -> Simulation {
    Simulation::new(SimConfig {
        scenario: Scenario::Folds,
        seed: 3,
        frames: n + 2,
        width: 64,
        height: 64,
        ..SimConfig::default()
    })
    .expect("sim")
}

fn snippets(n: usize) -> Vec<Snippet> {
    let mut sim = simulation(n);
    let k = *sim.camera();
    let frames: Vec<Vec<u8>> = (0..n + 2).map(|i| sim.render(i).rgb).collect();
    (1..=n)
        .map(|i| Snippet {
            frames: [
                frames[i - 1].clone(),
                frames[i].clone(),
                frames[i + 1].clone(),
            ],
            k,
            motions: None,
        })
        .collect()
}

/// `snippets` with the true camera motions as known motions (target → each source).
fn snippets_with_motions(n: usize) -> Vec<Snippet> {
    let mut sim = simulation(n);
    let poses: Vec<_> = (0..n + 2).map(|i| sim.render(i).camera_pose).collect();
    snippets(n)
        .into_iter()
        .enumerate()
        .map(|(j, mut s)| {
            let i = j + 1;
            s.motions = Some([
                poses[i - 1].inverse() * poses[i],
                poses[i + 1].inverse() * poses[i],
            ]);
            s
        })
        .collect()
}

fn trainer(seed: u64) -> Trainer {
    Trainer::new(
        TrainConfig {
            width: 64,
            height: 64,
            learning_rate: 1e-3,
            seed,
            ..TrainConfig::default()
        },
        &DepthNetConfig::small(),
        &PoseNetConfig::small(),
    )
    .expect("trainer")
}

/// The losses of 24 single-snippet steps over `data`, in turn.
fn losses(data: &[Snippet], seed: u64) -> Vec<f64> {
    let mut t = trainer(seed);
    (0..24)
        .map(|s| {
            t.train_step(&data[s % data.len()..s % data.len() + 1], 24)
                .expect("step")
                .loss
        })
        .collect()
}

#[test]
fn training_is_deterministic_and_reduces_the_loss() {
    let data = snippets(6);
    let a = losses(&data, 1);
    let b = losses(&data, 1);
    assert_eq!(a, b, "same seed, different losses");
    let first: f64 = a[..6].iter().sum::<f64>() / 6.0;
    let last: f64 = a[18..].iter().sum::<f64>() / 6.0;
    assert!(last < first, "loss did not fall: {first} → {last} ({a:?})");
}

/// Known motions (`Snippet::motions`, here the simulator's true ones) drive the warp:
/// training with them is deterministic and lowers the loss, a snippet's loss changes
/// with them, and motions too short to give a direction (a still scope) leave it exactly
/// to PoseNet.
#[test]
fn known_motions_drive_the_warp() {
    let data = snippets_with_motions(6);
    let a = losses(&data, 1);
    assert_eq!(a, losses(&data, 1), "same seed, different losses");
    let first: f64 = a[..6].iter().sum::<f64>() / 6.0;
    let last: f64 = a[18..].iter().sum::<f64>() / 6.0;
    assert!(last < first, "loss did not fall: {first} → {last} ({a:?})");
    // One snippet's loss from fresh trainers of one seed (same weights, same
    // augmentation draw): without motions, with still ones, with the true ones.
    let loss_of = |s: &Snippet| -> f64 {
        let (l, _) = trainer(5).loss(s).expect("loss");
        f64::from(l.to_scalar::<f32>().expect("scalar"))
    };
    let plain = snippets(1).remove(0);
    let mut still = plain.clone();
    still.motions = Some([nalgebra::Isometry3::identity(); 2]);
    let moving = data[0].clone();
    assert_eq!(
        loss_of(&plain),
        loss_of(&still),
        "still motions are PoseNet's"
    );
    assert_ne!(
        loss_of(&plain),
        loss_of(&moving),
        "the known motions were not used"
    );
}

#[test]
fn weights_round_trip_through_safetensors() {
    let data = snippets(2);
    let mut t = trainer(2);
    t.train_step(&data[..1], 10).expect("step");
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("w.safetensors");
    t.save(&path).expect("save");
    let before = t.predict_disparity(&data[1].frames[1]).expect("predict");
    let mut u = trainer(99);
    assert_ne!(
        u.predict_disparity(&data[1].frames[1]).expect("predict"),
        before
    );
    u.load(&path).expect("load");
    assert_eq!(
        u.predict_disparity(&data[1].frames[1]).expect("predict"),
        before
    );
}

#[test]
fn appearance_flow_trains_with_the_rest() {
    let data = snippets(3);
    let mut t = Trainer::new(
        TrainConfig {
            width: 64,
            height: 64,
            learning_rate: 1e-3,
            seed: 5,
            appearance_flow: true,
            ..TrainConfig::default()
        },
        &DepthNetConfig::small(),
        &PoseNetConfig::small(),
    )
    .expect("trainer");
    let af_vars = |t: &Trainer| -> Vec<Vec<f32>> {
        let data = t.varmap.data().lock().expect("lock");
        let mut names: Vec<&String> = data.keys().filter(|k| k.starts_with("af.")).collect();
        names.sort();
        names
            .iter()
            .map(|n| {
                data[*n]
                    .flatten_all()
                    .expect("f")
                    .to_vec1::<f32>()
                    .expect("v")
            })
            .collect()
    };
    let before = af_vars(&t);
    assert!(!before.is_empty(), "no AFNet weights");
    // The output layer starts at zero: no correction before training.
    let out_w = {
        let data = t.varmap.data().lock().expect("lock");
        data["af.out.weight"]
            .flatten_all()
            .expect("f")
            .to_vec1::<f32>()
            .expect("v")
    };
    assert!(out_w.iter().all(|&v| v == 0.0));
    for s in 0..4 {
        let st = t.train_step(&data[s % 3..s % 3 + 1], 4).expect("step");
        assert!(st.loss.is_finite());
    }
    let after = af_vars(&t);
    // Every AFNet tensor moved: the gradient reaches the whole network.
    for (i, (a, b)) in before.iter().zip(&after).enumerate() {
        assert!(a != b, "AFNet tensor {i} did not change");
    }
}

#[test]
fn depth_supervision_learns_the_shape_not_the_unit() {
    let mut sim = Simulation::new(SimConfig {
        scenario: Scenario::Abdomen,
        seed: 8,
        frames: 3,
        width: 64,
        height: 64,
        ..SimConfig::default()
    })
    .expect("sim");
    let samples: Vec<metriscope_depthnet::train::DepthSample> = (0..3)
        .map(|i| {
            let f = sim.render(i);
            metriscope_depthnet::train::DepthSample {
                rgb: f.rgb,
                depth: f.depth,
            }
        })
        .collect();
    let scaled = |unit: f32| -> Vec<metriscope_depthnet::train::DepthSample> {
        samples
            .iter()
            .map(|s| metriscope_depthnet::train::DepthSample {
                rgb: s.rgb.clone(),
                depth: s.depth.iter().map(|d| d * unit).collect(),
            })
            .collect()
    };
    // Training reduces the loss.
    let mut t = trainer(6);
    let metres = scaled(1.0);
    let losses: Vec<f64> = (0..18)
        .map(|k| {
            t.train_step_depth(&metres[k % 3..k % 3 + 1], 18)
                .expect("step")
                .loss
        })
        .collect();
    let first: f64 = losses[..3].iter().sum::<f64>() / 3.0;
    let last: f64 = losses[15..].iter().sum::<f64>() / 3.0;
    assert!(last < 0.7 * first, "loss did not fall: {first} → {last}");
    // Scale-invariant: one loss evaluation of the same network on the same frame gives the
    // same value for depth in metres and in millimetres. (Compared after training steps,
    // rounding grows through the optimiser and the comparison held to 1 % on one CPU and
    // not on another.) The network's output is bit-identical in both; only ln(reference)
    // differs, by ln 1000 plus ≤ ~3e-7 of f32 rounding per pixel. The offset cancels in the
    // variance and in the gradient term exactly; the rounding moves the loss (≈ 0.01–0.1)
    // by at most ~2·σ·3e-7 + 4·3e-7 ≈ 2e-6, so 1e-4 relative is a safe bound. A loss that
    // saw the unit would differ by ~(ln 1000)² ≈ 48.
    for (i, (m, mm)) in metres.iter().zip(&scaled(1000.0)).enumerate() {
        let loss = |s: &metriscope_depthnet::train::DepthSample| -> f64 {
            let mut t = trainer(6);
            let (l, _) = t.depth_loss(s).expect("loss");
            f64::from(l.to_scalar::<f32>().expect("scalar"))
        };
        let (a, b) = (loss(m), loss(mm));
        assert!(a > 1e-4, "frame {i}: degenerate loss {a}");
        assert!((a - b).abs() <= 1e-4 * a, "frame {i}: {a} (m) vs {b} (mm)");
    }
}

/// The metric student's loss (eq. 11 with a relative L1 and SSIM on label-normalised
/// depth) is unit-free where that is exact, and training on metric labels moves the
/// output to their unit.
#[test]
fn metric_loss_is_unit_free_and_training_learns_the_unit() {
    let mut sim = Simulation::new(SimConfig {
        scenario: Scenario::Abdomen,
        seed: 8,
        frames: 2,
        width: 64,
        height: 64,
        ..SimConfig::default()
    })
    .expect("sim");
    let samples: Vec<DepthSample> = (0..2)
        .map(|i| {
            let f = sim.render(i);
            DepthSample {
                rgb: f.rgb,
                depth: f.depth,
            }
        })
        .collect();
    let student = |range: (f64, f64)| {
        Trainer::new(
            TrainConfig {
                width: 64,
                height: 64,
                learning_rate: 1e-3,
                seed: 4,
                min_depth: range.0,
                max_depth: range.1,
                flip: 0.0,
                jitter: 0.0,
                ..TrainConfig::default()
            },
            &DepthNetConfig::small(),
            &PoseNetConfig::small(),
        )
        .expect("trainer")
    };
    // Same weights, the range and the labels in millimetres instead of metres: the
    // sigmoid outputs are bit-identical and the depth is 1000× (1/(a + b·σ) with a, b
    // divided by 1000), up to a few f32 roundings (~1e-7 relative) per value. Both terms
    // are ratios of depths, so the loss (≈ 0.1–1) moves by ~1e-6 relative at most; 1e-4
    // is safe. A loss that saw the unit (the paper's L1 in metres) would differ 1000×.
    let in_mm = DepthSample {
        rgb: samples[0].rgb.clone(),
        depth: samples[0].depth.iter().map(|d| d * 1000.0).collect(),
    };
    let loss = |t: &mut Trainer, s: &DepthSample| -> f64 {
        let (l, _) = t.metric_loss(s).expect("loss");
        f64::from(l.to_scalar::<f32>().expect("scalar"))
    };
    let a = loss(&mut student((0.01, 0.3)), &samples[0]);
    let b = loss(&mut student((10.0, 300.0)), &in_mm);
    assert!(a > 1e-3, "degenerate loss {a}");
    assert!((a - b).abs() <= 1e-4 * a, "{a} (m) vs {b} (mm)");

    // Training: the metric error against the labels (no median scaling) falls. At the
    // seeded start σ ≈ 0.5 gives ≈ 20 mm where the labels are 40–120 mm.
    let abs_rel = |t: &Trainer, s: &DepthSample| -> f64 {
        let disp = t.predict_disparity(&s.rgb).expect("predict");
        let (lo, hi) = (1.0 / t.cfg.max_depth, 1.0 / t.cfg.min_depth);
        let (mut sum, mut n) = (0.0, 0.0);
        for (&s, &d) in disp.iter().zip(&s.depth) {
            if d.is_finite() && d > 0.0 {
                let p = 1.0 / (lo + (hi - lo) * f64::from(s));
                sum += (p - f64::from(d)).abs() / f64::from(d);
                n += 1.0;
            }
        }
        sum / n
    };
    let mut t = student((0.01, 0.3));
    let before = abs_rel(&t, &samples[1]);
    for k in 0..30 {
        t.train_step_metric(&samples[k % 2..k % 2 + 1], 30)
            .expect("step");
    }
    let after = abs_rel(&t, &samples[1]);
    assert!(
        after < 0.5 * before && after < 0.25,
        "metric Abs Rel {before:.3} → {after:.3}"
    );
}
