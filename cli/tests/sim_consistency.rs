//! The simulator's ground truth is self-consistent: back-projecting frame i's GT depth
//! through CameraInfo (with its distortion, by the camera model that is checked against
//! OpenCV), moving it with the GT poses and projecting into frame i+1 lands on frame
//! i+1's GT depth and on the same tissue colour.

mod common;

use std::collections::BTreeMap;

use common::*;
use metriscope_bag::BagReader;
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

struct Frame {
    gray: Vec<f64>,
    depth: Vec<f32>,
    pose: Isometry3<f64>,
}

#[test]
fn gt_depth_and_poses_reproject_consistently() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("sim.mcap");
    let out = metriscope()
        .args([
            "sim",
            "--scenario",
            "folds",
            "--seed",
            "5",
            "--frames",
            "40",
            "--out",
        ])
        .arg(&bag)
        .output()
        .expect("sim");
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(dir.path().join("sim.surface.ply").is_file());

    let mut info = None;
    let mut images: BTreeMap<i64, Vec<f64>> = BTreeMap::new();
    let mut depths: BTreeMap<i64, Vec<f32>> = BTreeMap::new();
    let mut poses: BTreeMap<i64, Isometry3<f64>> = BTreeMap::new();
    let mut kinematic_error = None;
    for m in BagReader::open(&bag).expect("bag") {
        let m = m.expect("msg");
        match m.topic.name.as_str() {
            "/camera/camera_info" => info = Some(m.decode::<CameraInfo>().expect("info")),
            "/camera/image_raw" => {
                let im: Image = m.decode().expect("image");
                assert_eq!(im.encoding, "rgb8");
                let g = im
                    .data
                    .chunks(3)
                    .map(|p| {
                        0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2])
                    })
                    .collect();
                images.insert(im.header.stamp.to_nanos(), g);
            }
            "/ground_truth/depth" => {
                let im: Image = m.decode().expect("depth");
                assert_eq!(im.encoding, "32FC1");
                let d = im
                    .data
                    .chunks(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect();
                depths.insert(im.header.stamp.to_nanos(), d);
            }
            "/ground_truth/kinematic_error" => {
                let s: metriscope_msgs::std_msgs::String = m.decode().expect("record");
                kinematic_error = Some(s.data);
            }
            "/ground_truth/camera_pose" => {
                let p: PoseStamped = m.decode().expect("pose");
                assert_eq!(p.header.frame_id, "base_link");
                let o = p.pose.orientation;
                let t = p.pose.position;
                poses.insert(
                    p.header.stamp.to_nanos(),
                    Isometry3::from_parts(
                        Translation3::new(t.x, t.y, t.z),
                        UnitQuaternion::from_quaternion(Quaternion::new(o.w, o.x, o.y, o.z)),
                    ),
                );
            }
            _ => {}
        }
    }
    // The realistic kinematic error is on by default and recorded as YAML (the values of
    // libs/sim's own draw for this seed: each inside the realistic ranges).
    let record: serde_yaml::Value =
        serde_yaml::from_str(&kinematic_error.expect("/ground_truth/kinematic_error"))
            .expect("YAML");
    let field = |k: &str| {
        record[k]
            .as_f64()
            .unwrap_or_else(|| panic!("{k} in {record:?}"))
    };
    assert!((0.0..=0.05).contains(&field("latency_s")));
    assert!((1e-3..=3e-3).contains(&field("jitter_rad")));
    assert!((0.0..=0.03).contains(&field("drop_rate")));
    let he = record["hand_eye_rotation_vector_rad"]
        .as_sequence()
        .expect("rotation");
    let angle = he
        .iter()
        .map(|v| v.as_f64().expect("f64").powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        (0.2f64.to_radians()..=0.6f64.to_radians()).contains(&angle),
        "{angle}"
    );
    let info = info.expect("camera_info");
    let (w, h) = (info.width as usize, info.height as usize);
    // The camera model checked against OpenCV (libs/camera/tests/opencv.rs).
    let cam = metriscope_sim::Camera::from_camera_info(
        info.width,
        info.height,
        &info.k,
        &info.d,
        &info.distortion_model,
    )
    .expect("calibration");
    let frames: Vec<Frame> = images
        .iter()
        .map(|(t, g)| Frame {
            gray: g.clone(),
            depth: depths[t].clone(),
            pose: poses[t],
        })
        .collect();
    assert_eq!(frames.len(), 40);
    let valid = frames[0].depth.iter().filter(|d| d.is_finite()).count();
    assert!(valid > w * h * 9 / 10, "only {valid} valid depth pixels");
    for d in frames[0].depth.iter().filter(|d| d.is_finite()) {
        assert!(
            (0.02..0.2).contains(d),
            "depth {d} m outside the endoscopic range"
        );
    }

    let bilinear = |img: &[f64], u: f64, v: f64| -> Option<f64> {
        if !(u >= 0.0 && v >= 0.0 && u < (w - 1) as f64 && v < (h - 1) as f64) {
            return None;
        }
        let (i, j) = (u as usize, v as usize);
        let (a, b) = (u - i as f64, v - j as f64);
        let at = |x: usize, y: usize| img[y * w + x];
        Some(
            at(i, j) * (1.0 - a) * (1.0 - b)
                + at(i + 1, j) * a * (1.0 - b)
                + at(i, j + 1) * (1.0 - a) * b
                + at(i + 1, j + 1) * a * b,
        )
    };
    let (mut geo_ok, mut geo_n) = (0usize, 0usize);
    let (mut warped, mut identity) = (Vec::new(), Vec::new());
    for pair in frames.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        let a_to_b = b.pose.inverse() * a.pose;
        // A 4-pixel margin keeps the bilinear samples off the border.
        for v in (4..h - 4).step_by(3) {
            for u in (4..w - 4).step_by(3) {
                let d = f64::from(a.depth[v * w + u]);
                if !d.is_finite() {
                    continue;
                }
                let p = a_to_b * cam.unproject(u as f64, v as f64, d);
                let Some((ub, vb)) = cam.project(&p) else {
                    continue;
                };
                let (ui, vi) = (ub.round(), vb.round());
                if !(ui >= 0.0 && vi >= 0.0 && ui < w as f64 && vi < h as f64) {
                    continue;
                }
                let db = f64::from(b.depth[vi as usize * w + ui as usize]);
                if !db.is_finite() {
                    continue;
                }
                geo_n += 1;
                // Nearest-pixel lookup on a sloped surface: allow the slope over half a pixel.
                if (p.z - db).abs() < 0.6e-3 {
                    geo_ok += 1;
                    if let Some(gb) = bilinear(&b.gray, ub, vb) {
                        warped.push((a.gray[v * w + u] - gb).abs());
                        identity.push((a.gray[v * w + u] - b.gray[v * w + u]).abs());
                    }
                }
            }
        }
    }
    let frac = geo_ok as f64 / geo_n as f64;
    assert!(
        frac > 0.97,
        "only {:.1} % of reprojected points match GT depth",
        frac * 100.0
    );
    let median = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    let (mw, mi) = (median(&mut warped), median(&mut identity));
    println!(
        "geometric agreement {:.2} %, photometric median |ΔI| warped {mw:.2}, identity {mi:.2}",
        frac * 100.0
    );
    // Away from occlusions the warp explains the images: only noise, exposure and the
    // moving light remain.
    assert!(mw < 4.0, "warped photometric error {mw}");
    assert!(
        mw < 0.6 * mi,
        "warping does not beat identity: {mw} vs {mi}"
    );
}
