//! DDSO with the shipped depth network: on a simulated sequence none of the weights were
//! trained on, the tracker runs on the network's relative depth, the kinematics are
//! delayed by 40 ms, and the pipeline must recover the time offset to within one frame
//! and the true scale (median over frames of median(GT depth) / median(relative depth))
//! to within 3 %. Currently failing, so ignored: see the note on the test.

use std::path::Path;

use ddso_scale::{
    DdsoConfig, PoseHistory, StampedPose, estimate_time_offset, offline, pair_ratios,
};
use metriscope_depthnet::inference::DepthEstimator;
use metriscope_sim::{Scenario, SimConfig, Simulation};
use rgbd_tracker::{Camera, Frame, KeyframePolicy, Odometry, Tracker};

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

// Not met yet (issue 6 stays open): with the shipped weights the filtered scale is 19 %
// below the true scale on Abdomen seed 71 and the offset search finds 114 ms: the
// tracked translation follows the depth's relief, which the network flattens (README,
// "RGB-D tracker and DDSO scale"). Run with
// `cargo test --release -p ddso_scale --test network_scale -- --ignored`.
#[test]
#[ignore = "issue 6: scale from network depth is 19 % off (3 % required); see README"]
fn scale_from_network_depth_is_the_true_scale() {
    let weights =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../weights/mono_depth_sim.safetensors");
    let net = DepthEstimator::load(&weights, None).expect("shipped weights");
    for (scenario, seed) in [(Scenario::Abdomen, 71), (Scenario::Folds, 72)] {
        let cfg = SimConfig {
            scenario,
            seed,
            frames: 150,
            ..SimConfig::default()
        };
        let frame_ns = 1e9 / cfg.fps;
        let n = cfg.frames;
        let mut sim = Simulation::new(cfg).expect("sim");
        let c = *sim.camera();
        let cam = Camera {
            width: c.width as usize,
            height: c.height as usize,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            dist: c.dist,
        };
        let mut odo = Odometry::new(Tracker::default(), KeyframePolicy::default());
        let mut tracked = Vec::new();
        let mut true_scales = Vec::new();
        let mut failures = 0;
        for i in 0..n {
            let f = sim.render(i);
            let rel = net.predict(&f.rgb, cam.width, cam.height).expect("depth");
            let mut gt: Vec<f64> = f
                .depth
                .iter()
                .filter(|d| d.is_finite())
                .map(|&d| f64::from(d))
                .collect();
            let mut pr: Vec<f64> = f
                .depth
                .iter()
                .zip(&rel)
                .filter(|(d, _)| d.is_finite())
                .map(|(_, &r)| f64::from(r))
                .collect();
            true_scales.push(median(&mut gt) / median(&mut pr));
            let frame = Frame::new(&cam, &f.rgb, &rel, 3).expect("frame");
            match odo.push(frame) {
                Ok((pose, _)) => tracked.push(StampedPose {
                    stamp_ns: f.stamp_ns,
                    pose,
                }),
                Err(_) => failures += 1,
            }
        }
        let truth = median(&mut true_scales.clone());
        let spread = true_scales
            .iter()
            .map(|s| (s / truth - 1.0).abs())
            .fold(0.0, f64::max);
        // The simulator stamps joint states 10 ms late; the test adds 40 ms.
        let mut kin = PoseHistory::new(10_000);
        for j in sim.joint_samples() {
            kin.push(StampedPose {
                stamp_ns: j.stamp_ns + 40_000_000,
                pose: sim.arm.camera_pose(&j.positions),
            })
            .expect("kinematics");
        }
        let (offset, corr) =
            estimate_time_offset(&tracked, &kin, 200_000_000, 1_000_000).expect("offset");
        let dcfg = DdsoConfig::default();
        let est = offline(&pair_ratios(&tracked, &kin, offset, &dcfg), &dcfg).expect("ddso");
        let mut valid: Vec<f64> = est.iter().filter(|e| e.valid).map(|e| e.scale).collect();
        let worst = valid
            .iter()
            .map(|s| (s / truth - 1.0).abs())
            .fold(0.0, f64::max);
        let filtered = median(&mut valid);
        eprintln!(
            "{scenario:?}: {failures} tracking failures; true scale {truth:.5} (per-frame spread {:.1} %), \
             filtered {filtered:.5} ({:+.2} %), worst valid {:.2} %; offset {:.1} ms (true 50, corr {corr:.2})",
            spread * 100.0,
            (filtered / truth - 1.0) * 100.0,
            worst * 100.0,
            offset as f64 / 1e6
        );
        assert!(tracked.len() >= n * 9 / 10, "{failures} failures");
        assert!(
            ((offset - 50_000_000) as f64).abs() <= frame_ns,
            "offset {offset}"
        );
        assert!(
            (filtered / truth - 1.0).abs() <= 0.03,
            "filtered scale {filtered} vs {truth}"
        );
    }
}
