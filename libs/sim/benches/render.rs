//! Rendering speed of the simulator (target ≥ 20 fps at 320×256).
//! `cargo bench -p metriscope_sim --bench render` prints a table (release profile).

use std::time::Instant;

use metriscope_sim::{Scenario, SimConfig, Simulation};

fn main() {
    println!("| scenario | size | frames | setup s | render fps |");
    println!("|---|---|---|---|---|");
    for (w, h, frames) in [(320, 256, 100), (1280, 1024, 10)] {
        for scenario in Scenario::ALL {
            let t = Instant::now();
            let mut sim = Simulation::new(SimConfig {
                scenario,
                seed: 1,
                frames,
                width: w,
                height: h,
                ..SimConfig::default()
            })
            .expect("sim");
            let setup = t.elapsed().as_secs_f64();
            let t = Instant::now();
            for i in 0..frames {
                std::hint::black_box(sim.render(i));
            }
            let fps = frames as f64 / t.elapsed().as_secs_f64();
            println!(
                "| {} | {w}x{h} | {frames} | {setup:.2} | {fps:.1} |",
                scenario.name()
            );
        }
    }
}
