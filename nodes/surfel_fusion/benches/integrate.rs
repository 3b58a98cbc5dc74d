//! Speed of `Fusion::integrate` at 320×256 on a rendered 300-frame sequence with true
//! depth (the simulator's abdomen, test seed 5871), with and without the kinematic guess,
//! and with the guess and the depth scale solved for (`depth_scale_prior`, ADR 0028):
//! per-phase milliseconds per frame (mean and 95th percentile), fps, and the map size at
//! the end. Run: `cargo bench -p surfel_fusion --bench integrate` (FRAMES=N to shorten).

use metriscope_sim::{Scenario, SimConfig, Simulation};
use surfel_fusion::{Fusion, FusionConfig, FusionFrame, PhaseTimes, Tracking};

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let frames: usize = std::env::var("FRAMES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(300);
    let mut sim = Simulation::new(SimConfig {
        scenario: Scenario::Abdomen,
        seed: 5871,
        frames,
        ..SimConfig::default()
    })
    .expect("sim");
    eprintln!("rendering {frames} frames …");
    let rendered: Vec<_> = (0..frames).map(|i| sim.render(i)).collect();
    let samples = sim.joint_samples();
    let kinematic: Vec<_> = rendered
        .iter()
        .map(|f| {
            let s = samples
                .iter()
                .min_by_key(|s| (s.stamp_ns - f.stamp_ns).abs())
                .expect("samples");
            sim.arm.camera_pose(&s.positions)
        })
        .collect();
    println!(
        "| guess | frames | preprocess ms | predict ms | track ms | fuse ms | total ms (mean / p95) | fps | failures | surfels at end (stable) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (kin, depth_scale) in [(true, false), (false, false), (true, true)] {
        let mut cfg = FusionConfig::default();
        cfg.track.depth_scale_prior = depth_scale.then_some(0.05);
        let mut fusion = Fusion::new(*sim.camera(), cfg).expect("fusion");
        let mut times: Vec<PhaseTimes> = Vec::new();
        let mut totals = Vec::new();
        let mut failures = 0;
        let mut last = None;
        for (f, k) in rendered.iter().zip(&kinematic) {
            let start = std::time::Instant::now();
            let out = fusion
                .integrate(&FusionFrame {
                    rgb: &f.rgb,
                    depth: &f.depth,
                    kinematic_pose: kin.then_some(*k),
                })
                .expect("integrate");
            totals.push(start.elapsed().as_secs_f64() * 1e3);
            if matches!(out.tracking, Tracking::Failed(_)) {
                failures += 1;
            }
            times.push(out.times);
            last = Some(out);
        }
        let n = times.len() as f64;
        let mean = |f: fn(&PhaseTimes) -> f64| times.iter().map(f).sum::<f64>() / n * 1e3;
        let total_mean = totals.iter().sum::<f64>() / n;
        let p95 = percentile(&mut totals, 0.95);
        let last = last.expect("frames");
        println!(
            "| {} | {frames} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} / {:.1} | {:.1} | {failures} | {} ({}) |",
            match (kin, depth_scale) {
                (true, false) => "kinematics",
                (false, _) => "constant velocity",
                (true, true) => "kinematics, depth scale",
            },
            mean(|t| t.preprocess),
            mean(|t| t.predict),
            mean(|t| t.track),
            mean(|t| t.fuse),
            total_mean,
            p95,
            1e3 / total_mean,
            last.surfels,
            last.stable,
        );
    }
}
