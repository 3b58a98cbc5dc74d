//! Fusion from metric depth, both modes of `metric_depth`, against the simulator's truth:
//! a table per scene of the fused poses' ATE (SE(3)) and the stable surfels' distance to
//! the true surface (the map placed by the first fused frame's true pose, then after a
//! rigid ICP). Teacher depth is the label builder's (`metric_depth::ensemble` with its
//! defaults: relative depth × the stereo chain's scale, frames with a valid scale only);
//! student depth is the shipped metric student's. True depth is the reference row. Fusion
//! gets the arm's reported kinematics, and solves each frame's depth unit where the launch
//! files have it do so (`depth_scale_prior` 0.05 on the teacher's depth, off otherwise;
//! ADR 0028).
//!
//! `cargo bench -p metriscope_pipeline_tests --bench fusion_metric_depth`
//! (SCENES=abdomen:mottled:1011,folds:fatty:1012 FRAMES=150 by default: tuning seeds;
//! PHOTOMETRIC=w1,w2,… runs fusion once per photometric weight, default the node's;
//! DEPTH_SCALE=σ sets depth_scale_prior on every row, 0 for off).

use std::path::PathBuf;

use ddso_scale::StampedPose;
use metric_depth::ensemble::{Ensemble, EnsembleConfig};
use metriscope_depthnet::inference::DepthEstimator;
use metriscope_eval::cloud::{SurfaceIndex, distances, icp, stats};
use metriscope_eval::poses::{Alignment, evaluate};
use metriscope_sim::{Scenario, SimConfig, Simulation, Style};
use nalgebra::{Isometry3, Point3, Vector3};
use surfel_fusion::{Fusion, FusionConfig, FusionFrame, Tracking};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn main() {
    let frames: usize = std::env::var("FRAMES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(150);
    let scenes = std::env::var("SCENES").unwrap_or("abdomen:mottled:1011,folds:fatty:1012".into());
    let weights: Vec<f64> = match std::env::var("PHOTOMETRIC") {
        Ok(list) => list
            .split(',')
            .map(|w| {
                w.trim()
                    .parse()
                    .expect("PHOTOMETRIC: numbers, comma-separated")
            })
            .collect(),
        Err(_) => vec![FusionConfig::default().track.photometric_weight],
    };
    let depth_scale: Option<f64> = std::env::var("DEPTH_SCALE")
        .ok()
        .map(|v| v.trim().parse().expect("DEPTH_SCALE: a number (0 for off)"));
    let load = |w: &str| DepthEstimator::load(&root().join(w), None).expect("weights");
    let student = load("weights/metric_depth_sim.safetensors");
    let relative = load("weights/mono_depth_sim.safetensors");
    println!(
        "| scene | depth | photometric weight | depth scale σ | frames fused | failures | ATE mm | cloud RMSE mm | after rigid ICP mm | median after ICP mm | stable surfels |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for scene in scenes.split(',') {
        let parts: Vec<&str> = scene.split(':').collect();
        let [sc, st, seed] = parts.as_slice() else {
            panic!("SCENES entries are scenario:style:seed, not {scene}");
        };
        let scenario: Scenario = sc.parse().expect("scenario");
        let style: Style = st.parse().expect("style");
        let seed: u64 = seed.parse().expect("seed");
        let mut sim = Simulation::new(SimConfig {
            scenario,
            style,
            seed,
            frames,
            ..SimConfig::default()
        })
        .expect("sim");
        let rendered: Vec<_> = (0..frames).map(|i| sim.render(i)).collect();
        let samples = sim.joint_samples();
        let cam = *sim.camera();
        let kin: Vec<Isometry3<f64>> = rendered
            .iter()
            .map(|f| {
                let s = samples
                    .iter()
                    .min_by_key(|s| (s.stamp_ns - f.stamp_ns).abs())
                    .expect("samples");
                sim.arm.camera_pose(&s.positions)
            })
            .collect();
        let mut chain = Ensemble::new(&relative, &EnsembleConfig::default()).expect("chain");
        for s in &samples {
            chain.push_kinematics(StampedPose {
                stamp_ns: s.stamp_ns,
                pose: sim.arm.camera_pose(&s.positions),
            });
        }
        for f in &rendered {
            chain.push_frame(f.stamp_ns, &cam, &f.rgb).expect("frame");
        }
        let chain = chain.finish().expect("chain");
        let mesh = sim.mesh();
        let surface = SurfaceIndex::new(&mesh.vertices, &mesh.triangles).expect("mesh");
        for (mode, w) in ["true", "teacher", "student"]
            .into_iter()
            .flat_map(|m| weights.iter().map(move |w| (m, *w)))
        {
            let mut cfg = FusionConfig::default();
            cfg.track.photometric_weight = w;
            let sigma = depth_scale.unwrap_or(if mode == "teacher" { 0.05 } else { 0.0 });
            cfg.track.depth_scale_prior = (sigma > 0.0).then_some(sigma);
            let mut fusion = Fusion::new(cam, cfg).expect("fusion");
            let (mut est, mut gt, mut failures) = (Vec::new(), Vec::new(), 0);
            let mut first: Option<Isometry3<f64>> = None;
            for (i, f) in rendered.iter().enumerate() {
                let depth = match mode {
                    "true" => f.depth.clone(),
                    "student" => student
                        .predict(&f.rgb, cam.width as usize, cam.height as usize)
                        .expect("student"),
                    _ => match chain.frames[i].label() {
                        Some(l) => l,
                        None => continue,
                    },
                };
                let origin = *first.get_or_insert(f.camera_pose);
                let out = fusion
                    .integrate(&FusionFrame {
                        rgb: &f.rgb,
                        depth: &depth,
                        kinematic_pose: Some(kin[i]),
                    })
                    .expect("integrate");
                if matches!(out.tracking, Tracking::Failed(_)) {
                    failures += 1;
                }
                est.push(out.camera_in_map);
                gt.push(origin.inverse() * f.camera_pose);
            }
            let Some(origin) = first else {
                println!(
                    "| {sc} {st} {seed} | {mode} | {w} | {sigma} | 0 | – | – | – | – | – | – |"
                );
                continue;
            };
            let ate = evaluate(&est, &gt, Alignment::Se3).map_or(f64::NAN, |(e, _)| e.ate_rmse_m);
            let threshold = fusion.config().fuse.confidence_threshold;
            let points: Vec<Vector3<f64>> = fusion
                .map()
                .surfels()
                .iter()
                .filter(|s| s.confidence >= threshold)
                .map(|s| (origin * Point3::from(s.position.coords.cast::<f64>())).coords)
                .collect();
            let raw = stats(&distances(&points, &surface));
            let (_, moved) = icp(&points, &surface, 50, 1e-9).expect("icp");
            let reg = stats(&distances(&moved, &surface));
            println!(
                "| {sc} {st} {seed} | {mode} | {w} | {sigma} | {} | {failures} | {:.3} | {:.3} | {:.3} | {:.3} | {} |",
                est.len(),
                ate * 1e3,
                raw.rmse_m * 1e3,
                reg.rmse_m * 1e3,
                reg.median_m * 1e3,
                points.len()
            );
        }
    }
}
