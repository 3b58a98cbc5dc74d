//! The stereo chain's cost at 320×256 on simulated frames (release, one thread):
//! `cargo bench -p ddso_scale --bench stereo_chain` prints a table. Per scene, 90 frames
//! with the true depth as relative depth and the simulated kinematics (a real arm's
//! error): the time of a frame with a stereo scale, of a chained one, and per frame over
//! the sequence with stereo tried on every frame and on every third (the shipped
//! `stereo_every`), on every third searching within 1.25 × the previous frame's scale
//! (`prior_range`, ADR 0017), and on every third with the frame's scale read through the
//! line instead of the shipped quadratic (`scale_model`, ADR 0022: what the reading
//! costs), and on every third with a vote of the stereo frames over 200 frames
//! (`vote_window`, ADR 0023: two links a frame). The first frames wait for 3 mm of motion
//! and cost almost nothing.

use std::time::Instant;

use ddso_scale::kinematic_stereo::{ScaleModel, StereoConfig};
use ddso_scale::stereo_chain::{ScaleSource, StereoChain, StereoChainConfig, StereoFrame};
use ddso_scale::{PoseHistory, StampedPose};
use metriscope_sim::{Scenario, SimConfig, Simulation};

fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    println!(
        "| scenario | stereo_every | prior range | scale model | vote window | frames | stereo frames | stereo ms (p50 / p95) | chained or voted ms (p50 / p95) | ms per frame |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for scenario in [Scenario::Abdomen, Scenario::Folds, Scenario::Cavity] {
        let n = 90;
        let mut sim = Simulation::new(SimConfig {
            scenario,
            seed: 7,
            frames: n,
            ..SimConfig::default()
        })
        .expect("sim");
        let cam = *sim.camera();
        let (w, h) = (cam.width as usize, cam.height as usize);
        let frames: Vec<_> = (0..n).map(|i| sim.render(i)).collect();
        let mut kinematics = PoseHistory::new(100_000);
        for j in sim.joint_samples() {
            kinematics
                .push(StampedPose {
                    stamp_ns: j.stamp_ns,
                    pose: sim.arm.camera_pose(&j.positions),
                })
                .expect("kinematics");
        }
        let offset = (sim.kinematic_error.latency_s * 1e9).round() as i64;
        let shipped = StereoConfig::default().scale_model;
        for (every, prior_range, scale_model, vote_window) in [
            (1, None, shipped, 0),
            (3, None, shipped, 0),
            (3, Some(1.25), shipped, 0),
            (3, None, ScaleModel::Line, 0),
            (3, None, shipped, 200),
        ] {
            let d = StereoChainConfig::default();
            let cfg = StereoChainConfig {
                stereo_every: every,
                prior_range,
                vote_window,
                stereo: StereoConfig {
                    scale_model,
                    ..d.stereo.clone()
                },
                ..d
            };
            let mut chain = StereoChain::new(cam, cfg.clone()).expect("config");
            let (mut stereo_ms, mut chained_ms) = (Vec::new(), Vec::new());
            let started = Instant::now();
            for f in &frames {
                let t0 = Instant::now();
                // Building the frame (grey levels, highlight mask) is part of its cost.
                let frame = StereoFrame::new(f.stamp_ns, &f.rgb, f.depth.clone(), w, h, &cfg)
                    .expect("a frame");
                let r = chain.push(frame, &kinematics, offset).expect("chain");
                let ms = t0.elapsed().as_secs_f64() * 1e3;
                match r.source {
                    Some(ScaleSource::Stereo { .. }) => stereo_ms.push(ms),
                    Some(ScaleSource::Chained { .. } | ScaleSource::Voted { .. }) => {
                        chained_ms.push(ms)
                    }
                    None => {}
                }
            }
            let per_frame = started.elapsed().as_secs_f64() * 1e3 / n as f64;
            let stereo_frames = stereo_ms.len();
            println!(
                "| {scenario:?} | {every} | {} | {scale_model:?} | {vote_window} | {n} | {stereo_frames} | {:.0} / {:.0} | {:.1} / {:.1} | {per_frame:.1} |",
                prior_range.map_or("—".to_owned(), |r| format!("{r}")),
                percentile(&mut stereo_ms, 0.5),
                percentile(&mut stereo_ms, 0.95),
                percentile(&mut chained_ms, 0.5),
                percentile(&mut chained_ms, 0.95),
            );
        }
    }
}
