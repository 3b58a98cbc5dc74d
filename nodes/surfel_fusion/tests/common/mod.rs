//! Simulated sequences for the fusion tests: the simulator's renders, its true depth and
//! camera poses, the kinematic poses a real arm would report (its error model on), and
//! the true surface mesh. Fusion sees only images, depth and kinematic poses.
#![allow(dead_code)]

use metriscope_eval::cloud::{SurfaceIndex, distances, icp, stats};
use metriscope_eval::poses::{Alignment, evaluate};
use metriscope_sim::{Scenario, SimConfig, SimFrame, Simulation, Style};
use nalgebra::{Isometry3, Point3, Vector3};
use surfel_fusion::{Fusion, FusionConfig, FusionFrame, FusionOutput, Tracking};

pub struct Sequence {
    pub sim: Simulation,
    pub frames: Vec<SimFrame>,
    /// The arm's reported camera pose at each frame (nearest joint sample).
    pub kinematic: Vec<Isometry3<f64>>,
}

pub fn sequence(scenario: Scenario, style: Style, seed: u64, n: usize) -> Sequence {
    let mut sim = Simulation::new(SimConfig {
        scenario,
        style,
        seed,
        frames: n,
        ..SimConfig::default()
    })
    .expect("sim");
    let frames: Vec<SimFrame> = (0..n).map(|i| sim.render(i)).collect();
    let samples = sim.joint_samples();
    let kinematic = frames
        .iter()
        .map(|f| {
            let s = samples
                .iter()
                .min_by_key(|s| (s.stamp_ns - f.stamp_ns).abs())
                .expect("samples");
            sim.arm.camera_pose(&s.positions)
        })
        .collect();
    Sequence {
        sim,
        frames,
        kinematic,
    }
}

pub struct Run {
    pub outputs: Vec<FusionOutput>,
    pub fusion: Fusion,
    pub seconds: f64,
}

/// Fuses the sequence with `depth_of(frame)` as depth.
pub fn run(
    seq: &Sequence,
    cfg: FusionConfig,
    kinematics: bool,
    depth_of: impl Fn(&SimFrame) -> Vec<f32>,
) -> Run {
    let mut fusion = Fusion::new(*seq.sim.camera(), cfg).expect("fusion");
    let start = std::time::Instant::now();
    let mut outputs = Vec::new();
    for (f, k) in seq.frames.iter().zip(&seq.kinematic) {
        let depth = depth_of(f);
        let out = fusion
            .integrate(&FusionFrame {
                rgb: &f.rgb,
                depth: &depth,
                kinematic_pose: kinematics.then_some(*k),
            })
            .expect("integrate");
        outputs.push(out);
    }
    Run {
        outputs,
        fusion,
        seconds: start.elapsed().as_secs_f64(),
    }
}

pub struct Scores {
    pub ate_m: f64,
    pub rmse_m: f64,
    pub rmse_registered_m: f64,
    /// The farthest stable surfel from the surface (no registration).
    pub worst_m: f64,
    pub stable: usize,
    pub failures: usize,
}

/// The surfels of at least `min_confidence` in the world (the map frame is the first
/// camera, placed at its true pose): RMSE, the largest distance, RMSE after rigid ICP
/// (NaN unless `register`), and their number.
pub fn cloud_errors(
    sim: &Simulation,
    first: &Isometry3<f64>,
    fusion: &Fusion,
    min_confidence: f32,
    register: bool,
) -> (f64, f64, f64, usize) {
    let mesh = sim.mesh();
    let surface = SurfaceIndex::new(&mesh.vertices, &mesh.triangles).expect("mesh");
    let points: Vec<Vector3<f64>> = fusion
        .map()
        .surfels()
        .iter()
        .filter(|s| s.confidence >= min_confidence)
        .map(|s| (first * Point3::from(s.position.coords.cast::<f64>())).coords)
        .collect();
    if points.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN, 0);
    }
    let d = distances(&points, &surface);
    let worst = d.iter().copied().fold(0.0, f64::max);
    let raw = stats(&d);
    let registered = if register {
        let (_, moved) = icp(&points, &surface, 30, 1e-7).expect("icp");
        stats(&distances(&moved, &surface)).rmse_m
    } else {
        f64::NAN
    };
    (raw.rmse_m, worst, registered, points.len())
}

/// ATE (SE(3)) of the fused poses, and the stable surfels' distance to the true surface,
/// placed in the world by the first true camera pose (no registration) and after rigid
/// ICP to the surface.
pub fn score(seq: &Sequence, run: &Run) -> Scores {
    let first = seq.frames[0].camera_pose;
    let est: Vec<Isometry3<f64>> = run.outputs.iter().map(|o| o.camera_in_map).collect();
    let gt: Vec<Isometry3<f64>> = seq
        .frames
        .iter()
        .map(|f| first.inverse() * f.camera_pose)
        .collect();
    let (e, _) = evaluate(&est, &gt, Alignment::Se3).expect("poses");
    let (rmse, worst, registered, stable) = cloud_errors(
        &seq.sim,
        &first,
        &run.fusion,
        run.fusion.config().fuse.confidence_threshold,
        true,
    );
    let failures = run
        .outputs
        .iter()
        .filter(|o| matches!(o.tracking, Tracking::Failed(_)))
        .count();
    Scores {
        ate_m: e.ate_rmse_m,
        rmse_m: rmse,
        rmse_registered_m: registered,
        worst_m: worst,
        stable,
        failures,
    }
}
