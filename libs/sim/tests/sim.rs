//! Simulator properties: deterministic per seed, varied across seeds, endoscopic depth
//! range, motion within limits, the kinematic error as configured, PLY round trip, clear
//! errors.

use metriscope_sim::{KinematicErrorModel, Range, Scenario, SimConfig, Simulation, Style, ply};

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
            // Joint samples: on the 100 Hz grid over the video (a few dropped), increasing.
            let js = s.joint_samples();
            let grid = (74.0f64 / 25.0 * 100.0).floor() as usize + 1;
            assert!(
                js.len() <= grid && js.len() * 100 >= grid * 90,
                "{} samples",
                js.len()
            );
            assert!(js.windows(2).all(|w| {
                let d = w[1].stamp_ns - w[0].stamp_ns;
                d > 0 && d % 10_000_000 == 0
            }));
        }
    }
}

/// Mean |d − median| / d over a frame's surface: a flat depth's median-scaled Abs Rel.
fn flat_abs_rel(depth: &[f32]) -> f64 {
    let mut d: Vec<f64> = depth
        .iter()
        .filter(|d| d.is_finite())
        .map(|&d| f64::from(d))
        .collect();
    d.sort_by(f64::total_cmp);
    let m = d[d.len() / 2];
    d.iter().map(|x| (x - m).abs() / x).sum::<f64>() / d.len() as f64
}

/// `wall` is the face-on, low-relief view of laparoscopic keyframes (a flat depth
/// scores a few per cent there); the other scenes are oblique and deep.
#[test]
fn the_wall_is_seen_face_on_with_little_depth_range() {
    // Per seed (0–3), the mean over five frames; and the mean over the seeds.
    let flat_per_seed = |scenario| -> Vec<f64> {
        (0..4)
            .map(|seed| {
                let mut s = sim(scenario, seed, 50);
                (0..50)
                    .step_by(10)
                    .map(|i| flat_abs_rel(&s.render(i).depth))
                    .sum::<f64>()
                    / 5.0
            })
            .collect()
    };
    let mean_flat = |scenario| flat_per_seed(scenario).iter().sum::<f64>() / 4.0;
    let per_seed = flat_per_seed(Scenario::Wall);
    let wall = per_seed.iter().sum::<f64>() / 4.0;
    eprintln!("a flat depth's Abs Rel on wall, seeds 0–3: {per_seed:.3?}");
    assert!(wall < 0.1, "wall: a flat depth scores {wall:.3}");
    for other in [Scenario::Abdomen, Scenario::Folds, Scenario::Cavity] {
        let o = mean_flat(other);
        eprintln!("a flat depth's Abs Rel: wall {wall:.3}, {other:?} {o:.3}");
        assert!(o > 1.5 * wall, "{other:?}: {o:.3}, wall {wall:.3}");
    }
}

/// Sensor noise added at the native 1280×1024 and averaged down to 320×256 is a quarter
/// of a native pixel's (4 × 4 native pixels per output pixel): the same frame rendered
/// with two noise seeds differs by √2 × the output noise.
/// A plain light at the lens: diffuse, no highlights, a little ambient.
fn matte_light_at_the_lens() -> metriscope_sim::render::Lighting {
    metriscope_sim::render::Lighting {
        power: 1.0,
        falloff: 2.0,
        offset: [0.0; 3],
        specular: 0.0,
        shininess: 20.0,
        ambient: 0.02,
        wrap: 0.0,
        fresnel: 0.0,
    }
}

#[test]
fn native_resolution_noise_averages_down() {
    use metriscope_sim::rng::SimRng;
    use metriscope_sim::texture::Appearance;
    use metriscope_sim::{Camera, HeightField, Mesh, Renderer, Sensor, Shape};
    let field = HeightField::random(Shape::Wall, -0.08, (0.0, 0.0), &mut SimRng::new(3));
    let mesh = Mesh::from_field(&field, 0.12, 161);
    let appearance = Appearance::random_style(&mut SimRng::new(4), (0.0, 0.0), 0.12, Style::Fatty);
    let camera = Camera {
        width: 320,
        height: 256,
        fx: 260.0,
        fy: 260.0,
        cx: 160.0,
        cy: 128.0,
        dist: [0.0; 8],
    };
    let lighting = matte_light_at_the_lens();
    // Looking down at the tissue 80 mm below.
    let pose = nalgebra::Isometry3::rotation(nalgebra::Vector3::x() * std::f64::consts::PI);
    // Output noise σ (8-bit levels) of a sensor with native width `native`.
    let noise = |native: u32| {
        let sensor = Sensor {
            target: 0.25,
            speed: 0.1,
            vignetting: 0.0,
            read_noise: 0.02,
            shot_noise: 0.0,
            exposure_flicker: 0.0,
            native_width: native,
        };
        let render = |seed| {
            Renderer::new(
                camera,
                lighting,
                sensor,
                mesh.clone(),
                appearance.clone(),
                seed,
            )
            .render(&pose)
            .rgb
        };
        let (a, b) = (render(1), render(2));
        let d2: f64 = a
            .iter()
            .zip(&b)
            .map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2))
            .sum();
        (d2 / a.len() as f64 / 2.0).sqrt()
    };
    let (output_size, native) = (noise(0), noise(1280));
    eprintln!("noise σ: {output_size:.2} levels at the output size, {native:.2} from 1280 wide");
    // σ = 0.02 linear is ~5 levels at this brightness; a quarter of it, plus the output's
    // own rounding (0.29 levels rms, in quadrature), is 0.25–0.3 of it.
    assert!(output_size > 3.0, "{output_size}");
    let ratio = native / output_size;
    assert!((0.2..0.33).contains(&ratio), "ratio {ratio}");
}

/// The ground-truth depth of every pixel is the depth along that pixel's own ray. On a
/// tilted plane seen through a distorted lens, the depth of the nearest canvas sample
/// (what the renderer once wrote) is off by up to half a pixel of the depth gradient,
/// here ~2·10⁻³ of the depth; fixed in image coordinates, that error made the tracker
/// read pans 2–3 % short on true depth. The exact value: the plane's intersection with
/// the ray through the pixel, whose projection is checked to land back on the pixel.
#[test]
fn depth_is_the_depth_along_each_pixels_ray() {
    use metriscope_sim::rng::SimRng;
    use metriscope_sim::texture::Appearance;
    use metriscope_sim::{Camera, Mesh, Renderer, Sensor};
    use nalgebra::{Isometry3, Point3, Vector3};
    // The plane z = 0.3·x − 0.2·y in the world, meshed on a 41×41 grid over ±0.1 m (every
    // triangle lies on it, so a planar interpolation inside one is exact).
    let (a, b) = (0.3, -0.2);
    let n = 41;
    let mut vertices = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let (x, y) = (-0.1 + 0.2 * i as f64 / 40.0, -0.1 + 0.2 * j as f64 / 40.0);
            vertices.push(Point3::new(x, y, a * x + b * y));
        }
    }
    let normal = Vector3::new(-a, -b, 1.0).normalize();
    let mut triangles = Vec::new();
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            let k = (j * n + i) as u32;
            let n32 = n as u32;
            triangles.push([k, k + 1, k + n32 + 1]);
            triangles.push([k, k + n32 + 1, k + n32]);
        }
    }
    let mesh = Mesh {
        normals: vec![normal; vertices.len()],
        vertices,
        triangles,
        n,
    };
    let camera = Camera {
        width: 160,
        height: 128,
        fx: 130.0,
        fy: 131.0,
        cx: 81.3,
        cy: 62.6,
        dist: metriscope_sim::plumb_bob([-0.12, 0.05, 0.001, -0.002, 0.0]),
    };
    let lighting = matte_light_at_the_lens();
    let sensor = Sensor {
        target: 0.25,
        speed: 0.1,
        vignetting: 0.0,
        read_noise: 0.0,
        shot_noise: 0.0,
        exposure_flicker: 0.0,
        native_width: 0,
    };
    let appearance = Appearance::random_style(
        &mut SimRng::new(4),
        (0.0, 0.0),
        0.1,
        metriscope_sim::Style::Mottled,
    );
    // 70 mm above the plane, looking down and slightly sideways.
    let pose = Isometry3::new(Vector3::new(0.004, -0.003, 0.07), Vector3::zeros())
        * Isometry3::rotation(Vector3::new(std::f64::consts::PI, 0.0, 0.0))
        * Isometry3::rotation(Vector3::new(0.1, -0.15, 0.0));
    let frame = Renderer::new(camera, lighting, sensor, mesh, appearance, 1).render(&pose);
    let (plane_n, plane_c) = (Vector3::new(-a, -b, 1.0), 0.0);
    let mut worst = 0.0f64;
    let mut seen = 0;
    for v in 1..camera.height - 1 {
        for u in 1..camera.width - 1 {
            let d = f64::from(frame.depth[(v * camera.width + u) as usize]);
            if !d.is_finite() {
                continue;
            }
            seen += 1;
            let (x, y) = camera.ray(f64::from(u), f64::from(v));
            let (pu, pv) = camera.project(&Point3::new(x, y, 1.0)).expect("in front");
            assert!((pu - f64::from(u)).abs() < 1e-6 && (pv - f64::from(v)).abs() < 1e-6);
            // The ray o + z·R·(x, y, 1) meets n·p = c at z = (c − n·o) / n·(R·(x, y, 1)).
            let dir = pose.rotation * Vector3::new(x, y, 1.0);
            let z = (plane_c - plane_n.dot(&pose.translation.vector)) / plane_n.dot(&dir);
            worst = worst.max((d - z).abs() / z);
        }
    }
    assert!(
        seen > 160 * 128 * 9 / 10,
        "the plane fills the view: {seen}"
    );
    // f32 storage: 6·10⁻⁸ relative; the triangle interpolation in f64.
    assert!(worst < 1e-6, "depth off its ray by {worst:e} of the depth");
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
    assert!(e.contains("abdomen, folds, cavity, wall"), "{e}");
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

fn sim_with(seed: u64, frames: usize, model: KinematicErrorModel) -> Simulation {
    Simulation::new(SimConfig {
        scenario: Scenario::Abdomen,
        seed,
        frames,
        width: 32,
        height: 32,
        mesh_resolution: 32,
        kinematic_error: model,
        ..SimConfig::default()
    })
    .expect("sim")
}

/// Each error component on its own, measured against the exact joints: none gives the
/// truth on the 100 Hz grid; jitter has the configured σ; latency shifts; drift ramps;
/// drops and repeats happen at their rates; the hand-eye error moves the true camera
/// (and only it) by the configured angle and distance.
#[test]
fn kinematic_error_components_are_as_configured() {
    let none = KinematicErrorModel::NONE;
    let frames = 751; // 30 s at 25 fps: 3001 samples
    let mut s = sim_with(3, frames, none);
    let exact = s.joint_samples();
    assert_eq!(exact.len(), 3001);
    for j in &exact {
        let t = (j.stamp_ns - s.config.start_ns) as f64 * 1e-9;
        let want = s.trajectory.at(t);
        for k in 0..4 {
            assert!((j.positions[k] - want[k]).abs() < 1e-12);
        }
    }
    let f = s.render(5);
    assert_eq!(f.camera_pose, s.arm.camera_pose(&f.joints));

    // Jitter: σ of the difference to the truth, per joint (3001 samples: σ good to ~3 %).
    let jitter = KinematicErrorModel {
        jitter_rad: Range::fixed(2e-3),
        jitter_m: Range::fixed(2e-4),
        ..none
    };
    let mut s = sim_with(3, frames, jitter);
    let noisy = s.joint_samples();
    for k in 0..4 {
        let want = if k == 2 { 2e-4 } else { 2e-3 };
        let var = noisy
            .iter()
            .zip(&exact)
            .map(|(n, e)| (n.positions[k] - e.positions[k]).powi(2))
            .sum::<f64>()
            / noisy.len() as f64;
        assert!(
            (var.sqrt() / want - 1.0).abs() < 0.1,
            "joint {k}: σ {}",
            var.sqrt()
        );
    }

    // Latency: the values stamped t are the exact ones of t − 30 ms.
    let mut s = sim_with(
        3,
        frames,
        KinematicErrorModel {
            latency_s: Range::fixed(0.03),
            ..none
        },
    );
    for (late, e) in s.joint_samples().iter().skip(3).zip(&exact) {
        assert_eq!(late.stamp_ns - e.stamp_ns, 30_000_000);
        for k in 0..4 {
            assert!((late.positions[k] - e.positions[k]).abs() < 1e-12);
        }
    }

    // Drift: a ramp of the configured rate, sign drawn per joint.
    let drift = KinematicErrorModel {
        drift_rad_per_s: Range::fixed(1e-3),
        drift_m_per_s: Range::fixed(1e-4),
        ..none
    };
    let mut s = sim_with(3, frames, drift);
    let drifted = s.joint_samples();
    let (last, e) = (
        drifted.last().expect("samples"),
        exact.last().expect("samples"),
    );
    for k in 0..4 {
        let want = if k == 2 { 1e-4 } else { 1e-3 } * 30.0;
        let got = (last.positions[k] - e.positions[k]).abs();
        assert!(
            (got - want).abs() < 1e-9,
            "joint {k}: drift {got} after 30 s"
        );
        assert_eq!(s.kinematic_error.drift_per_s[k].abs(), want / 30.0);
    }

    // Drops and repeats: 10 % each (3001 samples: counts within ±3 σ of 300).
    let gaps = KinematicErrorModel {
        drop_rate: Range::fixed(0.1),
        repeat_rate: Range::fixed(0.1),
        ..none
    };
    let mut s = sim_with(3, frames, gaps);
    let js = s.joint_samples();
    let dropped = 3001 - js.len();
    let repeated = js
        .windows(2)
        .filter(|w| w[0].positions == w[1].positions)
        .count();
    assert!((250..=350).contains(&dropped), "{dropped} dropped");
    assert!((200..=330).contains(&repeated), "{repeated} repeated");

    // Hand-eye: the rendered camera is the model's times the error; joints untouched.
    let he = KinematicErrorModel {
        hand_eye_rad: Range::fixed(0.01),
        hand_eye_m: Range::fixed(1e-3),
        ..none
    };
    let mut s = sim_with(3, frames, he);
    assert_eq!(s.joint_samples(), exact);
    let f = s.render(5);
    let err = s.arm.camera_pose(&f.joints).inverse() * f.camera_pose;
    assert!((err.translation.vector.norm() - 1e-3).abs() < 1e-12);
    assert!((err.rotation.angle() - 0.01).abs() < 1e-12);
    let he = s.kinematic_error.hand_eye;
    assert!((err.translation.vector - he.translation.vector).norm() < 1e-12);
    assert!(err.rotation.angle_to(&he.rotation) < 1e-9);
    // The record names every component.
    let yaml = s.kinematic_error.to_yaml();
    for key in [
        "jitter_rad",
        "drift_per_s",
        "hand_eye_translation_m",
        "latency_s",
        "drop_rate",
        "repeat_rate",
    ] {
        assert!(yaml.contains(key), "{key} missing from {yaml}");
    }
}

#[test]
fn the_realistic_model_is_the_default_and_levels_fix_the_ranges() {
    let m = KinematicErrorModel::REALISTIC;
    assert_eq!(SimConfig::default().kinematic_error, m);
    let lo = m.at_level(0.0);
    let hi = m.at_level(1.0);
    assert_eq!((lo.latency_s.lo, lo.latency_s.hi), (0.0, 0.0));
    assert_eq!((hi.latency_s.lo, hi.latency_s.hi), (0.05, 0.05));
    let s = sim_with(4, 2, hi);
    assert_eq!(s.kinematic_error.latency_s, 0.05);
    assert!((s.kinematic_error.hand_eye.rotation.angle() - 0.6f64.to_radians()).abs() < 1e-12);
    // Drawn per seed inside the range.
    let draws: Vec<f64> = (0..20)
        .map(|seed| sim_with(seed, 2, m).kinematic_error.latency_s)
        .collect();
    assert!(draws.iter().all(|l| (0.0..=0.05).contains(l)));
    assert!(
        draws.iter().any(|l| *l < 0.02) && draws.iter().any(|l| *l > 0.03),
        "{draws:?}"
    );
    // Bad ranges are named.
    let e = Simulation::new(SimConfig {
        kinematic_error: KinematicErrorModel {
            drop_rate: Range::new(0.2, 0.1),
            ..m
        },
        ..SimConfig::default()
    })
    .expect_err("inverted range accepted");
    assert!(e.to_string().contains("drop_rate"), "{e}");
    assert!(
        KinematicErrorModel::named("wobbly")
            .expect_err("accepted")
            .contains("realistic")
    );
}

fn styled(style: Style, scenario: Scenario, seed: u64) -> Simulation {
    Simulation::new(SimConfig {
        scenario,
        style,
        seed,
        frames: 20,
        width: 96,
        height: 80,
        ..SimConfig::default()
    })
    .expect("sim")
}

/// Mean linear chromaticity (r, g) over valid pixels, and the correlation across pixels of
/// luminance with inverse depth (the "brightness says distance" cue).
fn colour_and_cue(f: &metriscope_sim::SimFrame) -> ([f64; 2], f64) {
    let (mut r, mut g, mut n) = (0.0, 0.0, 0.0);
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for (p, d) in f.rgb.chunks(3).zip(&f.depth) {
        if !d.is_finite() {
            continue;
        }
        let c = p.iter().map(|&v| f64::from(v)).collect::<Vec<_>>();
        let sum = c[0] + c[1] + c[2] + 1e-9;
        r += c[0] / sum;
        g += c[1] / sum;
        n += 1.0;
        xs.push(0.3 * c[0] + 0.59 * c[1] + 0.11 * c[2]);
        ys.push(1.0 / f64::from(*d));
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (mx, my) = (mean(&xs), mean(&ys));
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (x, y) in xs.iter().zip(&ys) {
        sxy += (x - mx) * (y - my);
        sxx += (x - mx).powi(2);
        syy += (y - my).powi(2);
    }
    ([r / n, g / n], sxy / (sxx * syy).sqrt())
}

/// The styles are selectable, deterministic, and clearly different in colour: glossy is
/// the reddest, fatty the most yellow (highest green share). The surface and the motion
/// are the seed's, whatever the style (the lens is drawn after the appearance, so it is
/// not).
#[test]
fn styles_differ_in_appearance_not_in_geometry() {
    assert_eq!(SimConfig::default().style, Style::Mottled);
    assert!(
        "velvet"
            .parse::<Style>()
            .expect_err("accepted")
            .contains("mottled, glossy, fatty")
    );
    let mut chroma = Vec::new();
    for style in Style::ALL {
        let (mut rs, mut gs, mut cues) = (0.0, 0.0, Vec::new());
        for (k, scenario) in Scenario::ALL.into_iter().enumerate() {
            let seed = 40 + k as u64;
            let (mut a, mut b) = (styled(style, scenario, seed), styled(style, scenario, seed));
            let mut plain = styled(Style::Mottled, scenario, seed);
            assert_eq!(
                a.mesh().vertices,
                plain.mesh().vertices,
                "{style:?} changed the surface"
            );
            for i in [0, 10] {
                let (fa, fb, fp) = (a.render(i), b.render(i), plain.render(i));
                assert_eq!(fa.rgb, fb.rgb, "{style:?} not deterministic");
                assert_eq!(fa.camera_pose, fp.camera_pose, "{style:?} moved the camera");
                let valid = fa.depth.iter().filter(|d| d.is_finite()).count();
                assert!(valid > fa.depth.len() / 2, "{style:?}: little surface seen");
                let ([r, g], cue) = colour_and_cue(&fa);
                rs += r;
                gs += g;
                cues.push(cue);
            }
        }
        eprintln!(
            "{style:?}: chromaticity r {:.3} g {:.3}; luminance–inverse-depth correlation {:?}",
            rs / 6.0,
            gs / 6.0,
            cues.iter().map(|c| format!("{c:.2}")).collect::<Vec<_>>()
        );
        chroma.push((rs / 6.0, gs / 6.0));
    }
    let (mottled, glossy, fatty) = (chroma[0], chroma[1], chroma[2]);
    assert!(
        glossy.0 > mottled.0 + 0.03 && glossy.0 > fatty.0 + 0.05,
        "{chroma:?}"
    );
    assert!(
        fatty.1 > mottled.1 + 0.03 && fatty.1 > glossy.1 + 0.05,
        "{chroma:?}"
    );
}
