//! `ddso_scale --input BAG --output OUT` (online and offline mode) on a shipped simulated
//! bag's stamps: kinematics = its ground-truth camera poses, tracker poses = the same
//! poses in a depth unit k times the metre. One `/scale` per tracked frame after the
//! first, with its stamp; every valid scale at 1/k; bad poses rejected by name. The
//! depth on `/depth/relative` (ground truth × k) gives the rotation correction, switched
//! on here, its medians.

use std::path::Path;
use std::process::Command;

use metriscope_bag::{BagReader, BagWriter, OfferedQos};
use metriscope_msgs::geometry_msgs::{PoseStamped, Quaternion};
use metriscope_msgs::metriscope_msgs::ScaleEstimate;
use metriscope_msgs::pose_convert::{isometry, pose_stamped};
use metriscope_msgs::sensor_msgs::Image;
use metriscope_msgs::std_msgs::Header;

mod shipped_node;
use shipped_node::shipped_node;

fn pose_msg(stamp: i64, p: &nalgebra::Isometry3<f64>) -> PoseStamped {
    pose_stamped(Header::new(stamp, "tracker_odom"), p)
}

#[test]
fn offline_node_publishes_the_scale_of_the_shipped_bag() {
    let k = 2.5f32;
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../bags/sim_folds_s22.mcap");
    let dir = tempfile::tempdir().expect("tmp");
    let input = dir.path().join("in.mcap");
    let mut w = BagWriter::create(&input).expect("bag");
    // The tracked poses: the true ones in a depth unit k times the metre (what the
    // tracker gives on ground-truth depth × k, without its small error; the tracker on
    // that depth is tested in `tests/pipeline`).
    let mut truth: Vec<PoseStamped> = Vec::new();
    for m in BagReader::open(&shipped).expect("shipped") {
        let m = m.expect("message");
        if m.topic.name == "/ground_truth/camera_pose" {
            let p: PoseStamped = m.decode().expect("pose");
            w.write(
                "/kinematics/camera_pose",
                m.log_time,
                &p,
                OfferedQos::reliable(10),
            )
            .expect("write");
            truth.push(p);
        }
        if m.topic.name == "/ground_truth/depth" {
            // The depth the tracker would have been given: the truth in a unit k times
            // the metre (32FC1, little endian).
            let mut d: Image = m.decode().expect("depth");
            assert_eq!(d.encoding, "32FC1");
            for c in d.data.chunks_exact_mut(4) {
                let v = f32::from_le_bytes([c[0], c[1], c[2], c[3]]) * k;
                c.copy_from_slice(&v.to_le_bytes());
            }
            w.write("/depth/relative", m.log_time, &d, OfferedQos::SENSOR_DATA)
                .expect("write");
        }
    }
    let mut stamps = Vec::new();
    for p in &truth {
        let mut pose = isometry(&p.pose).expect("pose");
        pose.translation.vector *= f64::from(k);
        let stamp = p.header.stamp.to_nanos();
        stamps.push(stamp);
        // Tracker poses come out a little after their image.
        let t = (stamp + 30_000_000) as u64;
        w.write(
            "/tracker/pose",
            t,
            &pose_msg(stamp, &pose),
            OfferedQos::reliable(10),
        )
        .expect("write");
        if stamps.len() == 12 {
            // The same stamp again.
            w.write(
                "/tracker/pose",
                t + 1,
                &pose_msg(stamp, &pose),
                OfferedQos::reliable(10),
            )
            .expect("write");
        }
        if stamps.len() == 10 {
            let mut bad = pose_msg(stamp + 1, &pose);
            bad.pose.orientation = Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 0.0,
            };
            w.write("/tracker/pose", t + 1, &bad, OfferedQos::reliable(10))
                .expect("write");
        }
    }
    w.finish().expect("finish");

    for mode in ["offline", "online"] {
        let output = dir.path().join(format!("{mode}.mcap"));
        // The shipped params file, with the mode and a shorter warm-up for this 1.3 s bag.
        let out = shipped_node(&input, &output)
            .args(["-p", &format!("mode:={mode}")])
            // DDSO, not the shipped source (kinematic stereo, which needs images).
            .args(["-p", "scale_source:=ddso"])
            .args(["-p", "min_pairs:=8"])
            // These kinematics are the exact 25 Hz poses: no jitter to average, and a
            // mean over three samples 40 ms apart would move a turning rotation by its
            // curvature (0.13 % in the scale here).
            .args(["-p", "rotation_mean:=0.0"])
            // The correction is off in the shipped file; on, the node reads the depth.
            .args(["-p", "rotation_correction:=true"])
            .output()
            .expect("run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{mode}: {stderr}");
        assert!(stderr.contains("zero quaternion"), "{mode}: {stderr}");
        assert!(
            stderr.contains("is not after the previous one"),
            "{mode}: {stderr}"
        );
        assert!(!stderr.contains("not used"), "{mode}: {stderr}");
        let mut got = Vec::new();
        for m in BagReader::open(&output).expect("output") {
            let m = m.expect("message");
            assert_eq!(m.topic.name, "/scale");
            got.push(m.decode::<ScaleEstimate>().expect("scale"));
        }
        let got_stamps: Vec<i64> = got.iter().map(|e| e.header.stamp.to_nanos()).collect();
        assert_eq!(
            got_stamps,
            stamps[1..].to_vec(),
            "{mode}: one estimate per frame pair"
        );
        let valid: Vec<&ScaleEstimate> = got.iter().filter(|e| e.valid).collect();
        let want = 1.0 / f64::from(k);
        let worst = valid
            .iter()
            .map(|e| (e.scale / want - 1.0).abs())
            .fold(0.0, f64::max);
        eprintln!(
            "{mode}: {} estimates, {} valid, worst {:.5} % from 1/k",
            got.len(),
            valid.len(),
            worst * 100.0
        );
        assert!(valid.len() >= 10, "{mode}: {} valid", valid.len());
        // Exact poses: what is left is the jitter variance the filter measures from this
        // smooth 25 Hz stream (its curvature, ~10⁻⁹ m² against pairs of millimetres).
        assert!(worst <= 1e-4, "{mode}: {:.4} %", worst * 100.0);
    }

    // The shipped source, kinematic stereo, on a bag with poses and depth but no images:
    // no scale, and one warning that names what did not come.
    let output = dir.path().join("stereo.mcap");
    let out = shipped_node(&input, &output).output().expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let warnings: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("kinematic_stereo has had no frame"))
        .collect();
    assert_eq!(warnings.len(), 1, "{stderr}");
    assert!(
        warnings[0].contains("0 images on /camera/image_raw")
            && warnings[0].contains("on /depth/relative")
            && warnings[0].contains("nothing on /camera/camera_info"),
        "{}",
        warnings[0]
    );
    let scales = BagReader::open(&output)
        .expect("output")
        .filter(|m| m.as_ref().expect("message").topic.name == "/scale")
        .count();
    assert_eq!(scales, 0, "a scale without images");
}

/// With `/tracker/pose_with_highlights` present, the time offset comes from it: here
/// `/tracker/pose` is the true trajectory five frames late (an offset found from it
/// would be ~200 ms off), the poses with highlights are the true trajectory, and the
/// kinematics are 40 ms late.
#[test]
fn time_offset_comes_from_the_poses_with_highlights() {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../bags/sim_folds_s22.mcap");
    let dir = tempfile::tempdir().expect("tmp");
    let mut truth = Vec::new();
    let mut kinematics = Vec::new();
    for m in BagReader::open(&shipped).expect("shipped") {
        let m = m.expect("message");
        if m.topic.name == "/ground_truth/camera_pose" {
            let p: PoseStamped = m.decode().expect("pose");
            kinematics.push(p.clone());
            truth.push(p);
        }
    }
    let delay = 40_000_000i64;
    for (with_highlights, want_ms) in [(true, 40.0), (false, f64::NAN)] {
        let input = dir.path().join(format!("in_{with_highlights}.mcap"));
        let mut w = BagWriter::create(&input).expect("bag");
        for p in &kinematics {
            let mut p = p.clone();
            let s = p.header.stamp.to_nanos() + delay;
            p.header.stamp = metriscope_msgs::builtin_interfaces::Time::from_nanos(s);
            w.write(
                "/kinematics/camera_pose",
                s as u64,
                &p,
                OfferedQos::reliable(10),
            )
            .expect("write");
        }
        for (i, p) in truth.iter().enumerate() {
            let stamp = p.header.stamp.to_nanos();
            let t = (stamp + 30_000_000) as u64;
            if with_highlights {
                let mut q = p.clone();
                q.header.frame_id = "tracker_odom".into();
                w.write(
                    "/tracker/pose_with_highlights",
                    t,
                    &q,
                    OfferedQos::reliable(10),
                )
                .expect("write");
            }
            let Some(late) = truth.get(i + 5) else { break };
            let mut q = late.clone();
            q.header = Header::new(stamp, "tracker_odom");
            w.write("/tracker/pose", t + 1, &q, OfferedQos::reliable(10))
                .expect("write");
        }
        w.finish().expect("finish");
        let output = dir.path().join(format!("out_{with_highlights}.mcap"));
        let out = Command::new(env!("CARGO_BIN_EXE_ddso_scale"))
            .args(["--input", input.to_str().expect("utf8")])
            .args(["--output", output.to_str().expect("utf8")])
            .args(["--ros-args", "-p", "mode:=offline", "-p", "min_pairs:=8"])
            .args([
                "-p",
                "estimate_time_offset:=true",
                "-p",
                "scale_source:=ddso",
            ])
            .output()
            .expect("run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
        let line = stderr
            .lines()
            .find(|l| l.contains("time offset kinematics − video"))
            .unwrap_or_else(|| panic!("no offset logged: {stderr}"));
        let ms: f64 = line
            .split("video: ")
            .nth(1)
            .and_then(|r| r.split(" ms").next())
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("unparsable: {line}"));
        if with_highlights {
            assert!(line.contains("/tracker/pose_with_highlights"), "{line}");
            assert!((ms - want_ms).abs() <= 2.0, "{line}");
        } else {
            // From the late poses: far from the true 40 ms.
            assert!(line.contains("/tracker/pose)"), "{line}");
            assert!((ms - 40.0).abs() >= 100.0, "{line}");
        }
    }
}
