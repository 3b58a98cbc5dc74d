//! Tracker speed at 320×256 on simulated frames (release, one thread):
//! `cargo bench -p rgbd_tracker --bench track` prints a table. Per pair: building the new
//! frame's pyramid (done once per frame) plus tracking it against the previous frame;
//! then as the node ships it (`highlight_threshold: 245`): the highlight mask, and both
//! the masked and the all-pixel frame built and tracked.

use std::time::Instant;

use metriscope_sim::{Scenario, SimConfig, Simulation};
use nalgebra::Isometry3;
use rgbd_tracker::{Frame, HighlightMask, Tracker};

fn main() {
    println!(
        "| scenario | size | pairs | pyramid ms | track ms | pairs/s | with highlights masked: mask ms | both tracks ms | pairs/s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let mask = HighlightMask {
        threshold: 245,
        dilation: 2,
    };
    for scenario in [Scenario::Abdomen, Scenario::Folds, Scenario::Cavity] {
        let n = 41;
        let mut sim = Simulation::new(SimConfig {
            scenario,
            seed: 7,
            frames: n,
            ..SimConfig::default()
        })
        .expect("sim");
        let cam = *sim.camera();
        let frames: Vec<_> = (0..n).map(|i| sim.render(i)).collect();
        let tracker = Tracker::default();
        let (mut t_pyr, mut t_track) = (0.0, 0.0);
        let mut prev = Frame::new(&cam, &frames[0].rgb, &frames[0].depth, 3).expect("frame");
        let mut v = Isometry3::identity();
        for f in &frames[1..] {
            let t0 = Instant::now();
            let cur = Frame::new(&cam, &f.rgb, &f.depth, 3).expect("frame");
            let t1 = Instant::now();
            let m = tracker.track(&prev, &cur, &v).expect("track");
            t_pyr += (t1 - t0).as_secs_f64();
            t_track += t1.elapsed().as_secs_f64();
            v = m.transform;
            prev = cur;
        }
        // The node's two tracks: without the highlights, and with all pixels.
        let (mut t_mask, mut t_both) = (0.0, 0.0);
        let mut masked_prev = {
            let mut d = frames[0].depth.clone();
            mask.mask_depth(
                cam.width as usize,
                cam.height as usize,
                &frames[0].rgb,
                &mut d,
            )
            .expect("mask");
            Frame::new(&cam, &frames[0].rgb, &d, 3).expect("frame")
        };
        let mut prev = Frame::new(&cam, &frames[0].rgb, &frames[0].depth, 3).expect("frame");
        let (mut v, mut vm) = (Isometry3::identity(), Isometry3::identity());
        for f in &frames[1..] {
            let t0 = Instant::now();
            let mut d = f.depth.clone();
            mask.mask_depth(cam.width as usize, cam.height as usize, &f.rgb, &mut d)
                .expect("mask");
            let t1 = Instant::now();
            let cur = Frame::new(&cam, &f.rgb, &f.depth, 3).expect("frame");
            v = tracker.track(&prev, &cur, &v).expect("track").transform;
            let masked = Frame::new(&cam, &f.rgb, &d, 3).expect("frame");
            vm = tracker
                .track(&masked_prev, &masked, &vm)
                .expect("track")
                .transform;
            t_mask += (t1 - t0).as_secs_f64();
            t_both += t1.elapsed().as_secs_f64();
            prev = cur;
            masked_prev = masked;
        }
        let pairs = (n - 1) as f64;
        println!(
            "| {} | {}x{} | {} | {:.2} | {:.2} | {:.0} | {:.2} | {:.2} | {:.0} |",
            scenario.name(),
            cam.width,
            cam.height,
            n - 1,
            t_pyr * 1e3 / pairs,
            t_track * 1e3 / pairs,
            pairs / (t_pyr + t_track),
            t_mask * 1e3 / pairs,
            t_both * 1e3 / pairs,
            pairs / (t_mask + t_both)
        );
    }
}
