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

/// A GT sequence from the simulator and a prediction bag derived from it: depth at half
/// resolution, scaled per frame, with a ripple and holes; poses under a similarity plus a
/// wobble.
fn make_bags(dir: &Path) -> (String, String) {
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
