//! FK speed on one core: camera-pose solves per second for the 4-DoF endoscope arm.
//! `cargo bench -p kinematics --bench fk` prints a table (release profile).

use std::hint::black_box;
use std::time::Instant;

use kinematics::{Config, Kinematics, RobotModel};

/// A small deterministic generator (no rand dependency for a bench).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn main() {
    let model = RobotModel::from_urdf_file(kinematics::default_urdf_path()).expect("urdf");
    let names: Vec<String> = model
        .actuated()
        .map(|j| model.joints()[j].name.clone())
        .collect();
    let mut rng = Lcg(7);
    let configs: Vec<Vec<f64>> = (0..4096)
        .map(|_| {
            let mut q = vec![0.0; model.joints().len()];
            for j in model.actuated() {
                let (lo, hi) = model.joints()[j].limits.unwrap_or((-3.0, 3.0));
                q[j] = lo + (hi - lo) * rng.next();
            }
            model.resolve_mimics(&mut q);
            q
        })
        .collect();
    let chain = model
        .chain("base_link", "camera_optical_frame")
        .expect("chain");

    println!("| what | iterations | time s | per second |");
    println!("|---|---|---|---|");
    let n = 5_000_000;
    let t = Instant::now();
    let mut acc = 0.0;
    for i in 0..n {
        acc += chain
            .pose(black_box(&configs[i % configs.len()]))
            .translation
            .z;
    }
    let dt = t.elapsed().as_secs_f64();
    black_box(acc);
    println!(
        "| camera pose (compiled chain) | {n} | {dt:.3} | {:.2e} |",
        n as f64 / dt
    );

    let positions: Vec<Vec<f64>> = configs
        .iter()
        .map(|q| model.actuated().map(|j| q[j]).collect())
        .collect();
    let mut core = Kinematics::new(model.clone(), Config::default()).expect("core");
    let n = 1_000_000;
    let t = Instant::now();
    for i in 0..n {
        let u = core
            .update(
                i as i64 + 1,
                &names,
                black_box(&positions[i % positions.len()]),
            )
            .expect("update");
        black_box(u);
    }
    let dt = t.elapsed().as_secs_f64();
    println!(
        "| full joint state update (validation, all /tf transforms, camera pose) | {n} | {dt:.3} | {:.2e} |",
        n as f64 / dt
    );
}
