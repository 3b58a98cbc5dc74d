//! `rgbd_tracker --input BAG --output OUT` on a shipped simulated bag, with its
//! ground-truth depth remapped onto `/depth/relative`: one `/tracker/pose` per matched
//! frame with the image's stamp, a trajectory that matches the ground truth after
//! Sim(3) alignment, and bad frames rejected by name without stopping the node.

use std::path::Path;
use std::process::Command;

use metriscope_bag::{BagReader, BagWriter, OfferedQos};
use metriscope_eval::poses::{Alignment, evaluate};
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::pose_convert::isometry;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image};
use nalgebra::Isometry3;

fn iso(p: &PoseStamped) -> Isometry3<f64> {
    isometry(&p.pose).expect("valid pose")
}

#[test]
fn offline_node_tracks_the_shipped_bag() {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../bags/sim_abdomen_s11.mcap");
    let dir = tempfile::tempdir().expect("tmp");
    let input = dir.path().join("in.mcap");
    let mut w = BagWriter::create(&input).expect("bag");
    let mut gt = std::collections::BTreeMap::new();
    let mut image_stamps = Vec::new();
    for m in BagReader::open(&shipped).expect("shipped") {
        let m = m.expect("message");
        match m.topic.name.as_str() {
            "/camera/image_raw" => {
                let img: Image = m.decode().expect("image");
                image_stamps.push(img.header.stamp.to_nanos());
                w.write(&m.topic.name, m.log_time, &img, OfferedQos::SENSOR_DATA)
                    .expect("write");
                if image_stamps.len() == 5 {
                    // A newer frame whose depth map has the wrong size, complete before
                    // frame 5's own depth arrives: it is rejected, and frame 5, overtaken
                    // by a newer pair, is dropped as stale.
                    let mut bad = img.clone();
                    bad.header.stamp = metriscope_msgs::builtin_interfaces::Time::from_nanos(
                        img.header.stamp.to_nanos() + 1,
                    );
                    w.write(&m.topic.name, m.log_time + 1, &bad, OfferedQos::SENSOR_DATA)
                        .expect("write");
                    let mut d = Image {
                        width: 10,
                        height: 10,
                        encoding: "32FC1".into(),
                        step: 40,
                        data: vec![0; 400],
                        ..bad.clone()
                    };
                    d.header = bad.header.clone();
                    w.write(
                        "/ground_truth/depth",
                        m.log_time + 2,
                        &d,
                        OfferedQos::SENSOR_DATA,
                    )
                    .expect("write");
                }
            }
            "/ground_truth/camera_pose" => {
                let p: PoseStamped = m.decode().expect("pose");
                gt.insert(p.header.stamp.to_nanos(), iso(&p));
            }
            "/camera/camera_info" => {
                let ci: CameraInfo = m.decode().expect("info");
                w.write(&m.topic.name, m.log_time, &ci, OfferedQos::SENSOR_DATA)
                    .expect("write");
            }
            "/ground_truth/depth" => {
                let d: Image = m.decode().expect("depth");
                w.write(&m.topic.name, m.log_time, &d, OfferedQos::SENSOR_DATA)
                    .expect("write");
            }
            _ => {}
        }
    }
    w.finish().expect("finish");

    let output = dir.path().join("out.mcap");
    let out = Command::new(env!("CARGO_BIN_EXE_rgbd_tracker"))
        .args(["--input", input.to_str().expect("utf8")])
        .args(["--output", output.to_str().expect("utf8")])
        .args(["--ros-args", "-r", "/depth/relative:=/ground_truth/depth"])
        .arg("--params-file")
        .arg(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../launch_configs/rgbd_tracker.params.yaml"),
        )
        // The shipped file weights the photometric term for network depth; this run
        // feeds ground-truth depth, for which the even weighting is the right one.
        .args(["-p", "photometric_weight:=1.0"])
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("sizes disagree"), "{stderr}");
    assert!(!stderr.contains("not used"), "{stderr}");

    let mut est = Vec::new();
    let mut truth = Vec::new();
    let mut stamps = Vec::new();
    let mut with_highlights = Vec::new();
    for m in BagReader::open(&output).expect("output") {
        let m = m.expect("message");
        let p: PoseStamped = m.decode().expect("pose");
        if m.topic.name == "/tracker/pose_with_highlights" {
            // The shipped file masks highlights: the all-pixel track comes alongside.
            with_highlights.push(p.header.stamp.to_nanos());
            continue;
        }
        assert_eq!(m.topic.name, "/tracker/pose");
        assert_eq!(p.header.frame_id, "tracker_odom");
        let stamp = p.header.stamp.to_nanos();
        stamps.push(stamp);
        est.push(iso(&p));
        truth.push(gt[&stamp]);
    }
    let expected: Vec<i64> = image_stamps
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != 4)
        .map(|(_, s)| *s)
        .collect();
    assert_eq!(
        stamps, expected,
        "one pose per matched frame, with its stamp"
    );
    assert_eq!(with_highlights, expected, "and one with the highlights");
    assert!(est[0].translation.vector.norm() == 0.0);
    let first = truth[0].inverse();
    let truth: Vec<_> = truth.iter().map(|t| first * t).collect();
    let (e, _) = evaluate(&est, &truth, Alignment::Sim3).expect("evaluate");
    eprintln!(
        "ATE {:.4} mm over {:.2} mm",
        e.ate_rmse_m * 1e3,
        e.path_length_m * 1e3
    );
    assert!(e.ate_rmse_m <= 0.01 * e.path_length_m);
}

/// `highlight_threshold` reaches the tracker: at 0 every pixel is a highlight, so every
/// frame is refused by name on `/tracker/pose` while the all-pixel track still runs; at
/// 245 both track every frame; at 256 (off) only `/tracker/pose` is published.
#[test]
fn highlight_threshold_masks_what_it_names() {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../bags/sim_abdomen_s11.mcap");
    let images = BagReader::open(&shipped)
        .expect("shipped")
        .filter(|m| m.as_ref().expect("message").topic.name == "/camera/image_raw")
        .count();
    let dir = tempfile::tempdir().expect("tmp");
    for (threshold, poses, all_pixel_poses) in
        [(0, 0, images), (245, images, images), (256, images, 0)]
    {
        let output = dir.path().join(format!("out_{threshold}.mcap"));
        let out = Command::new(env!("CARGO_BIN_EXE_rgbd_tracker"))
            .args(["--input", shipped.to_str().expect("utf8")])
            .args(["--output", output.to_str().expect("utf8")])
            .args(["--ros-args", "-r", "/depth/relative:=/ground_truth/depth"])
            .args(["-p", "photometric_weight:=1.0"])
            .args(["-p", &format!("highlight_threshold:={threshold}")])
            .output()
            .expect("run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
        assert_eq!(
            stderr.contains("depth values are valid"),
            threshold == 0,
            "{stderr}"
        );
        let count = |topic: &str| {
            BagReader::open(&output)
                .expect("output")
                .filter(|m| m.as_ref().expect("message").topic.name == topic)
                .count()
        };
        assert_eq!(
            count("/tracker/pose"),
            poses,
            "threshold {threshold}: {stderr}"
        );
        assert_eq!(
            count("/tracker/pose_with_highlights"),
            all_pixel_poses,
            "threshold {threshold}: {stderr}"
        );
    }
}
