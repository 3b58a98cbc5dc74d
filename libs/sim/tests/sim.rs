//! Simulator properties: deterministic per seed, varied across seeds, endoscopic depth
//! range, motion within limits, PLY round trip, clear errors.

use metriscope_sim::{Scenario, SimConfig, Simulation, ply};

fn sim(scenario: Scenario, seed: u64, frames: usize) -> Simulation {
    Simulation::new(SimConfig {
        scenario,
        seed,
        frames,
        width: 96,
        height: 80,
        ..SimConfig::default()
    })
    .expect("sim")
}

#[test]
fn same_seed_same_frames_other_seed_other_frames() {
    let mut a = sim(Scenario::Folds, 4, 3);
    let mut b = sim(Scenario::Folds, 4, 3);
    let mut c = sim(Scenario::Folds, 5, 3);
    for i in 0..3 {
        let (fa, fb, fc) = (a.render(i), b.render(i), c.render(i));
        assert_eq!(fa.rgb, fb.rgb);
        assert_eq!(
            fa.depth.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
            fb.depth.iter().map(|d| d.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(fa.camera_pose, fb.camera_pose);
        assert_ne!(fa.rgb, fc.rgb);
    }
    assert_eq!(a.joint_samples(), b.joint_samples());
}

#[test]
fn every_scenario_stays_endoscopic_and_within_limits() {
    for scenario in Scenario::ALL {
        for seed in 0..3 {
            let mut s = sim(scenario, seed, 75);
            let limits = s.arm.limits();
            for i in (0..75).step_by(15) {
                let f = s.render(i);
                let valid: Vec<f32> = f.depth.iter().copied().filter(|d| d.is_finite()).collect();
                assert!(
                    valid.len() > f.depth.len() / 2,
                    "{scenario:?} seed {seed}: little surface seen"
                );
                let mut sorted = valid.clone();
                sorted.sort_by(f32::total_cmp);
                let median = sorted[sorted.len() / 2];
                assert!(
                    (0.025..0.16).contains(&median),
                    "{scenario:?} seed {seed} frame {i}: median depth {median} m"
                );
                for (k, q) in f.joints.iter().enumerate() {
                    assert!(*q >= limits[k].0 && *q <= limits[k].1, "joint {k} = {q}");
                }
            }
            // Joint samples: 100 Hz over the video, inside the limits.
            let js = s.joint_samples();
            assert_eq!(js.len(), (74.0f64 / 25.0 * 100.0).floor() as usize + 1);
            assert!(
                js.windows(2)
                    .all(|w| w[1].stamp_ns - w[0].stamp_ns == 10_000_000)
            );
        }
    }
}

#[test]
fn ply_round_trip() {
    let s = sim(Scenario::Abdomen, 1, 1);
    let dir = tempfile::tempdir().expect("tmp");
    let p = dir.path().join("m.ply");
    ply::write(&p, &s.mesh().vertices, None, &s.mesh().triangles).expect("write");
    let back = ply::read(&p).expect("read");
    assert_eq!(back.triangles, s.mesh().triangles);
    assert_eq!(back.vertices.len(), s.mesh().vertices.len());
    for (a, b) in back.vertices.iter().zip(&s.mesh().vertices) {
        assert!((a - b).norm() < 1e-7, "float32 storage");
    }
    std::fs::write(&p, b"ply\nformat binary_big_endian 1.0\nend_header\n").expect("w");
    let err = ply::read(&p).expect_err("big endian accepted");
    assert!(err.to_string().contains("binary_little_endian"), "{err}");
}

#[test]
fn bad_settings_are_named() {
    let e = "tunnel".parse::<Scenario>().expect_err("accepted");
    assert!(e.contains("abdomen, folds, cavity"), "{e}");
    let e = Simulation::new(SimConfig {
        frames: 0,
        ..SimConfig::default()
    })
    .expect_err("0 frames accepted");
    assert!(e.to_string().contains("frames"), "{e}");
}

#[test]
fn trajectories_cover_every_kind_of_motion() {
    use metriscope_sim::Move;
    for seed in 0..3 {
        let s = sim(Scenario::Abdomen, seed, 300);
        let kinds: Vec<Move> = s.trajectory.waypoints.iter().map(|w| w.kind).collect();
        for k in [
            Move::Pan,
            Move::Insert,
            Move::Roll,
            Move::Still,
            Move::Revisit,
        ] {
            assert!(kinds.contains(&k), "seed {seed}: no {k:?} in {kinds:?}");
        }
        // The revisit returns to an earlier waypoint's joints exactly.
        let w = &s.trajectory.waypoints;
        let r = w
            .iter()
            .position(|x| x.kind == Move::Revisit)
            .expect("revisit");
        assert!(
            w[1..r].iter().any(|x| x.q == w[r].q),
            "revisit is not an earlier view"
        );
        // Smooth: joint steps between frames stay small.
        let lim = s.arm.limits();
        let mut prev = s.trajectory.at(0.0);
        for i in 1..300 {
            let q = s.trajectory.at(i as f64 / 25.0);
            for k in 0..4 {
                assert!(
                    (q[k] - prev[k]).abs() < 0.03,
                    "jump in joint {k} at frame {i}"
                );
                assert!(q[k] >= lim[k].0 && q[k] <= lim[k].1);
            }
            prev = q;
        }
    }
}
