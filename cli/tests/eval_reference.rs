//! `metriscope eval` against an independent NumPy implementation
//! (tests/interop/eval_reference.py) on the same bags and PLYs: every metric to 1e-6
//! relative.

mod common;

use std::path::Path;

use common::*;
use metriscope_bag::{BagReader, BagWriter, OfferedQos};
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::sensor_msgs::Image;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

fn close(a: f64, b: f64, what: &str) {
    let tol = 1e-6 * a.abs().max(b.abs()) + 1e-12;
    assert!((a - b).abs() <= tol, "{what}: metriscope {a} vs numpy {b}");
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("json")).expect("parse")
}

fn reference(args: &[&str]) -> serde_json::Value {
    let out = run_python("eval_reference.py", args);
    assert!(
        out.status.success(),
        "numpy reference failed: {}",
        text(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("reference json")
}

fn metriscope_ok(args: &[&str]) {
    let out = metriscope().args(args).output().expect("run");
    assert!(out.status.success(), "{args:?}: {}", text(&out.stderr));
}

/// A 6-frame simulated sequence (folds, seed 9) as `dir/gt.mcap`, its surface beside it
/// as `gt.surface.ply`.
fn sim_bag(dir: &Path) -> std::path::PathBuf {
    let gt = dir.join("gt.mcap");
    metriscope_ok(&[
        "sim",
        "--scenario",
        "folds",
        "--seed",
        "9",
        "--frames",
        "6",
        "--out",
        gt.to_str().expect("utf8"),
    ]);
    gt
}

/// A GT sequence from the simulator and a prediction bag derived from it: depth at half
/// resolution, scaled per frame, with a ripple and holes; poses under a similarity plus a
/// wobble.
fn make_bags(dir: &Path) -> (String, String) {
    let gt = sim_bag(dir);
    let pred = dir.join("pred.mcap");
    let mut w = BagWriter::create(&pred).expect("pred");
    let sim = Isometry3::from_parts(
        Translation3::new(0.01, -0.02, 0.005),
        UnitQuaternion::from_euler_angles(0.1, -0.05, 0.3),
    );
    let mut k = 0;
    for m in BagReader::open(&gt).expect("gt") {
        let m = m.expect("msg");
        match m.topic.name.as_str() {
            "/ground_truth/depth" => {
                let g: Image = m.decode().expect("depth");
                let (w0, h0) = (g.width as usize, g.height as usize);
                let (w1, h1) = (w0 / 2, h0 / 2);
                let scale = 1.1 + 0.05 * k as f32;
                let mut data = Vec::with_capacity(w1 * h1 * 4);
                for v in 0..h1 {
                    for u in 0..w1 {
                        let i = (2 * v) * w0 + 2 * u;
                        let d = f32::from_le_bytes([
                            g.data[4 * i],
                            g.data[4 * i + 1],
                            g.data[4 * i + 2],
                            g.data[4 * i + 3],
                        ]);
                        let ripple = 1.0 + 0.03 * ((u as f32 / 7.0).sin() * (v as f32 / 5.0).cos());
                        let hole = (40..60).contains(&u) && (30..45).contains(&v);
                        let p = if hole { f32::NAN } else { d * scale * ripple };
                        data.extend_from_slice(&p.to_le_bytes());
                    }
                }
                let img = Image {
                    width: w1 as u32,
                    height: h1 as u32,
                    step: 4 * w1 as u32,
                    data,
                    ..g
                };
                w.write("/pred/depth", m.log_time, &img, OfferedQos::SENSOR_DATA)
                    .expect("w");
                k += 1;
            }
            "/ground_truth/camera_pose" => {
                let p: PoseStamped = m.decode().expect("pose");
                let o = p.pose.orientation;
                let t = Vector3::new(p.pose.position.x, p.pose.position.y, p.pose.position.z);
                let q =
                    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(o.w, o.x, o.y, o.z));
                // Estimate in another frame and at 0.8 scale, with a small wobble.
                let wob = 1e-4 * (k as f64 * 1.7).sin();
                let tilt = UnitQuaternion::from_euler_angles(wob * 30.0, -wob * 20.0, wob * 10.0);
                let moved = sim
                    * Isometry3::from_parts(
                        Translation3::from(t * 0.8 + Vector3::repeat(wob * 1e-3)),
                        q * tilt,
                    );
                let r = moved.rotation.quaternion();
                let mut e = p.clone();
                e.pose.position.x = moved.translation.x;
                e.pose.position.y = moved.translation.y;
                e.pose.position.z = moved.translation.z;
                e.pose.orientation.x = r.i;
                e.pose.orientation.y = r.j;
                e.pose.orientation.z = r.k;
                e.pose.orientation.w = r.w;
                w.write("/pred/pose", m.log_time, &e, OfferedQos::DEFAULT)
                    .expect("w");
            }
            _ => {}
        }
    }
    w.finish().expect("finish");
    (
        pred.to_str().expect("utf8").to_owned(),
        gt.to_str().expect("utf8").to_owned(),
    )
}

#[test]
fn depth_and_pose_metrics_match_numpy() {
    let dir = tempfile::tempdir().expect("tmp");
    let (pred, gt) = make_bags(dir.path());
    for median in [false, true] {
        let out = dir.path().join(format!("depth_{median}.json"));
        let mut args = vec![
            "eval",
            "depth",
            &pred,
            &gt,
            "--pred-topic",
            "/pred/depth",
            "--json",
            out.to_str().expect("utf8"),
        ];
        if median {
            args.push("--median-scaling");
        }
        metriscope_ok(&args);
        let ours = json(&out);
        let r = reference(&[
            "depth",
            &pred,
            &gt,
            "/pred/depth",
            "/ground_truth/depth",
            if median { "1" } else { "0" },
        ]);
        assert_eq!(ours["frames"].as_u64(), r["frames"].as_u64());
        for key in ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"] {
            let a = ours["mean"][key].as_f64().expect(key);
            let b = r[key].as_f64().expect(key);
            close(a, b, &format!("depth {key} (median scaling {median})"));
        }
        if median {
            // Median scaling removes the per-frame scale: only the ripple is left.
            assert!(ours["mean"]["abs_rel"].as_f64().expect("abs_rel") < 0.03);
        }
    }
    for align in ["se3", "sim3"] {
        let out = dir.path().join(format!("poses_{align}.json"));
        metriscope_ok(&[
            "eval",
            "poses",
            &pred,
            &gt,
            "--pred-topic",
            "/pred/pose",
            "--align",
            align,
            "--json",
            out.to_str().expect("utf8"),
        ]);
        let ours = json(&out);
        let r = reference(&[
            "poses",
            &pred,
            &gt,
            "/pred/pose",
            "/ground_truth/camera_pose",
            align,
        ]);
        for key in ["ate_rmse_m", "rte_m", "rre_rad", "scale", "path_length_m"] {
            close(
                ours[key].as_f64().expect(key),
                r[key].as_f64().expect(key),
                &format!("{align} {key}"),
            );
        }
        if align == "sim3" {
            let s = ours["scale"].as_f64().expect("scale");
            assert!(
                (s - 1.25).abs() < 0.01,
                "sim3 scale {s}, expected about 1/0.8"
            );
        }
    }
}

#[test]
fn cloud_metrics_match_numpy() {
    let dir = tempfile::tempdir().expect("tmp");
    // A small wavy mesh and a cloud near it, displaced rigidly by 2° and 1.5 mm.
    let n = 12;
    let mut verts = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let (x, y) = (i as f64 * 0.004, j as f64 * 0.004);
            verts.push(Point3::new(
                x,
                y,
                0.003 * (x * 150.0).sin() * (y * 120.0).cos(),
            ));
        }
    }
    let mut tris = Vec::new();
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            let a = (j * n + i) as u32;
            tris.push([a, a + 1, a + n as u32 + 1]);
            tris.push([a, a + n as u32 + 1, a + n as u32]);
        }
    }
    let mesh = dir.path().join("mesh.ply");
    metriscope_sim::ply::write(&mesh, &verts, None, &tris).expect("mesh");
    let motion = Isometry3::from_parts(
        Translation3::new(0.0015, -0.001, 0.0005),
        UnitQuaternion::from_euler_angles(0.02, 0.0, 0.035),
    );
    let mut pts = Vec::new();
    for k in 0..150 {
        let (x, y) = (
            0.005 + (k % 15) as f64 * 0.0025,
            0.005 + (k / 15) as f64 * 0.0028,
        );
        let z = 0.003 * (x * 150.0).sin() * (y * 120.0).cos() + 2e-4 * ((k as f64) * 0.7).sin();
        pts.push(motion * Point3::new(x, y, z));
    }
    let cloud = dir.path().join("cloud.ply");
    metriscope_sim::ply::write(&cloud, &pts, None, &[]).expect("cloud");
    let out = dir.path().join("cloud.json");
    let (c, m) = (cloud.to_str().expect("utf8"), mesh.to_str().expect("utf8"));
    metriscope_ok(&[
        "eval",
        "cloud",
        c,
        m,
        "--icp-iterations",
        "30",
        "--json",
        out.to_str().expect("utf8"),
    ]);
    let ours = json(&out);
    let r = reference(&["cloud", c, m, "30"]);
    for which in ["unregistered", "registered"] {
        for key in ["rmse_m", "mean_m", "median_m"] {
            close(
                ours[which][key].as_f64().expect(key),
                r[which][key].as_f64().expect(key),
                &format!("cloud {which} {key}"),
            );
        }
    }
    // ICP undoes most of the displacement.
    assert!(
        ours["registered"]["rmse_m"].as_f64().expect("r")
            < 0.5 * ours["unregistered"]["rmse_m"].as_f64().expect("u")
    );
}

/// `eval cloud --seen`: the seen surface, back-projected from the simulator's true depth
/// through its true poses and distorted camera, lies on the true mesh; precision, recall
/// and F-score of a partial, displaced map match NumPy (OpenCV's undistortion, brute-force
/// neighbours); and the seen surface itself, as a map, is complete.
#[test]
fn completeness_matches_numpy() {
    let dir = tempfile::tempdir().expect("tmp");
    let gt = sim_bag(dir.path());
    let gt_s = gt.to_str().expect("utf8");
    let mesh = dir.path().join("gt.surface.ply");
    let mesh_s = mesh.to_str().expect("utf8");
    let seen = dir.path().join("seen.ply");
    let seen_s = seen.to_str().expect("utf8");
    let eval = |cloud: &str, json: &Path, extra: &[&str]| {
        let mut args = vec![
            "eval",
            "cloud",
            cloud,
            mesh_s,
            "--icp-iterations",
            "0",
            "--seen",
            gt_s,
            "--seen-frame-stride",
            "2",
            "--json",
            json.to_str().expect("utf8"),
        ];
        args.extend_from_slice(extra);
        metriscope_ok(&args);
    };
    // The mesh's own vertices as the map, writing the seen surface.
    let mesh_json = dir.path().join("mesh.json");
    eval(
        mesh_s,
        &mesh_json,
        &["--tau-mm", "0.1", "--seen-ply", seen_s],
    );
    let ours = json(&mesh_json);
    let c = &ours["completeness"];
    assert_eq!(c["unregistered"][0]["precision"].as_f64(), Some(1.0));
    // True depth is stored in steps of 2^-16 m (±7.6 µm along the ray) and the mesh
    // is a triangulation of the rendered surface (tens of µm off it where it curves), so
    // the back-projected points lie a few µm from the mesh, a few at occlusion edges
    // further; a wrong pose, intrinsic or lens model would put most of them tenths of a
    // millimetre off.
    let median = c["seen_to_surface"]["median_m"].as_f64().expect("median");
    assert!(
        median < 7.6e-6,
        "seen points a median {median} m from the mesh"
    );
    let n_seen = c["seen_points"].as_u64().expect("n") as usize;
    assert_eq!(c["seen_frames"].as_u64(), Some(3));
    assert!(n_seen > 5000, "{n_seen} seen points");
    // The seen surface, written as PLY (f32, a few nm of rounding), read back as the map:
    // 99 % of it within 0.05 mm of the mesh (99.3 % on this scene), and every seen point
    // has itself.
    let self_json = dir.path().join("self.json");
    eval(seen_s, &self_json, &["--tau-mm", "0.05"]);
    let ours = json(&self_json);
    let row = &ours["completeness"]["unregistered"][0];
    let precision = row["precision"].as_f64().expect("precision");
    assert!(
        precision >= 0.99,
        "{precision} of the seen points within 0.05 mm"
    );
    assert_eq!(row["recall"].as_f64(), Some(1.0));

    // A partial map: every 100th seen point, 0 to 2.4 mm off along z, so that precision
    // and recall at 0.5, 1 and 2 mm are each somewhere between 0 and 1.
    let pts = metriscope_sim::ply::read(&seen).expect("seen ply").vertices;
    let map: Vec<Point3<f64>> = pts
        .iter()
        .step_by(100)
        .enumerate()
        .map(|(k, p)| p + Vector3::new(0.0, 0.0, 2.4e-3 * ((k * 7) % 13) as f64 / 12.0))
        .collect();
    let map_ply = dir.path().join("map.ply");
    metriscope_sim::ply::write(&map_ply, &map, None, &[]).expect("map");
    let map_s = map_ply.to_str().expect("utf8");
    let map_json = dir.path().join("map.json");
    eval(map_s, &map_json, &["--tau-mm", "0.5,1,2"]);
    let ours = json(&map_json);
    let r = reference(&[
        "completeness",
        map_s,
        mesh_s,
        gt_s,
        "0.5,1,2",
        "2",
        "2",
        "0.5",
    ]);
    let c = &ours["completeness"];
    assert_eq!(c["seen_frames"], r["seen_frames"]);
    // The two back-projections agree to ~1e-15 m; a point that close to a cube's face
    // could fall on the other side, so the counts may differ by a point or two.
    let r_seen = r["seen_points"].as_u64().expect("n") as usize;
    assert!(n_seen.abs_diff(r_seen) <= 2, "{n_seen} vs numpy {r_seen}");
    let (n_map, n) = (map.len() as f64, n_seen as f64);
    for (i, tau) in ["0.5", "1", "2"].iter().enumerate() {
        let (o, x) = (&c["unregistered"][i], &r["unregistered"][i]);
        let get = |v: &serde_json::Value, k: &str| v[k].as_f64().expect(k);
        let (p, rec) = (get(o, "precision"), get(o, "recall"));
        assert!(
            (p - get(x, "precision")).abs() <= 0.5 / n_map,
            "precision at {tau} mm: {p} vs numpy {}",
            get(x, "precision")
        );
        assert!(
            (rec - get(x, "recall")).abs() <= 3.0 / n,
            "recall at {tau} mm: {rec} vs numpy {}",
            get(x, "recall")
        );
        assert!(
            p > 0.0 && p < 1.0 && rec > 0.0 && rec < 1.0,
            "at {tau} mm precision {p}, recall {rec}: the map should be neither"
        );
        close(get(o, "f_score"), 2.0 * p * rec / (p + rec), "F-score");
    }
}
