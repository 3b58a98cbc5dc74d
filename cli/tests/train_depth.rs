//! `metriscope train depth` end to end on a small simulated bag: checkpoints, state,
//! plots, resume, fine-tuning, and clear errors for unusable bags.

mod common;

use common::*;

#[test]
fn train_resume_and_finetune() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("sim.mcap");
    let o = metriscope()
        .args([
            "sim",
            "--scenario",
            "abdomen",
            "--seed",
            "4",
            "--frames",
            "6",
            "--width",
            "64",
            "--height",
            "64",
            "--out",
        ])
        .arg(&bag)
        .output()
        .expect("sim");
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = dir.path().join("run");
    let train = |epochs: &str, extra: &[&str]| {
        let o = metriscope()
            .args(["train", "depth", "--bags"])
            .arg(&bag)
            .arg("--out")
            .arg(&out)
            .args(["--width", "64", "--height", "64", "--epochs", epochs])
            .args(extra)
            .output()
            .expect("train");
        assert!(
            o.status.success(),
            "{}\n{}",
            text(&o.stdout),
            text(&o.stderr)
        );
        text(&o.stdout)
    };
    let first = train("1", &[]);
    assert!(first.contains("4 snippets"), "{first}");
    for f in [
        "epoch_001.safetensors",
        "last.safetensors",
        "depth.safetensors",
        "state.json",
        "loss.png",
        "val_epoch_001.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let resumed = train("2", &["--resume"]);
    assert!(resumed.contains("resumed at epoch 1, step 4"), "{resumed}");
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("state.json")).expect("state"))
            .expect("json");
    assert_eq!(state["epoch"], 2);
    assert_eq!(state["step"], 8);
    assert_eq!(state["epoch_losses"].as_array().map(Vec::len), Some(2));
    // A frame stride of 2 makes snippets (t−2, t, t+2): 2 of them in 6 frames.
    let o = metriscope()
        .args(["train", "depth", "--bags"])
        .arg(&bag)
        .arg("--out")
        .arg(dir.path().join("stride"))
        .args([
            "--width",
            "64",
            "--height",
            "64",
            "--epochs",
            "1",
            "--frame-stride",
            "2",
        ])
        .output()
        .expect("stride");
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("2 snippets"),
        "{}",
        text(&o.stdout)
    );
    // Fine-tuning from the weights into a fresh directory.
    let init = out.join("last.safetensors");
    let out2 = dir.path().join("ft");
    let o = metriscope()
        .args(["train", "depth", "--bags"])
        .arg(&bag)
        .arg("--out")
        .arg(&out2)
        .args(["--width", "64", "--height", "64", "--epochs", "1", "--init"])
        .arg(&init)
        .output()
        .expect("finetune");
    assert!(o.status.success(), "{}", text(&o.stderr));
    // A bag without images is a clear error.
    let o = metriscope()
        .args(["train", "depth", "--bags"])
        .arg(repo_root().join("bags/samples.mcap"))
        .arg("--out")
        .arg(dir.path().join("bad"))
        .output()
        .expect("bad");
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("camera_info"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn supervised_from_reference_depth_and_its_errors() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("sim.mcap");
    let o = metriscope()
        .args(["sim", "--scenario", "folds", "--seed", "5", "--frames", "3"])
        .args(["--width", "128", "--height", "64", "--out"])
        .arg(&bag)
        .output()
        .expect("sim");
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = dir.path().join("run");
    let o = metriscope()
        .args(["train", "depth", "--supervision", "depth", "--bags"])
        .arg(&bag)
        .arg("--val-bag")
        .arg(&bag)
        .arg("--out")
        .arg(&out)
        .args(["--width", "128", "--height", "64", "--epochs", "1"])
        .args(["--illumination-jitter", "0.5"])
        .output()
        .expect("train");
    let stdout = text(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}", text(&o.stderr));
    assert!(stdout.contains("3 frames with depth"), "{stdout}");
    assert!(stdout.contains("validation Abs Rel"), "{stdout}");
    // The exported network loads with its architecture and size, as mono_depth loads it.
    let est =
        metriscope_depthnet::inference::DepthEstimator::load(&out.join("depth.safetensors"), None)
            .expect("exported weights");
    assert_eq!((est.width, est.height), (128, 64));
    assert_eq!(
        est.config(),
        &metriscope_depthnet::depth_net::DepthNetConfig::fast()
    );
    // The exported depth network (no PoseNet) initialises self-supervised fine-tuning.
    let o = metriscope()
        .args(["train", "depth", "--appearance-flow", "--bags"])
        .arg(&bag)
        .arg("--init")
        .arg(out.join("depth.safetensors"))
        .arg("--out")
        .arg(dir.path().join("ft"))
        .args(["--width", "128", "--height", "64", "--epochs", "1"])
        .output()
        .expect("finetune");
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("initialised"),
        "{}",
        text(&o.stdout)
    );
    // An augmentation probability outside 0..=1 is refused by name, before any loading.
    let o = metriscope()
        .args(["train", "depth", "--bags"])
        .arg(&bag)
        .arg("--out")
        .arg(dir.path().join("bad_jitter"))
        .args(["--illumination-jitter", "1.5"])
        .output()
        .expect("bad jitter");
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("--illumination-jitter 1.5 is not a probability"),
        "{}",
        text(&o.stderr)
    );
    // So is a negative smoothness weight.
    let o = metriscope()
        .args(["train", "depth", "--bags"])
        .arg(&bag)
        .arg("--out")
        .arg(dir.path().join("bad_smoothness"))
        .args(["--smoothness=-1"])
        .output()
        .expect("bad smoothness");
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("--smoothness must be a finite number ≥ 0"),
        "{}",
        text(&o.stderr)
    );
    // The shipped samples bag has no depth on the reference topic.
    let o = metriscope()
        .args(["train", "depth", "--supervision", "depth", "--bags"])
        .arg(repo_root().join("bags/samples.mcap"))
        .arg("--out")
        .arg(dir.path().join("bad"))
        .output()
        .expect("bad");
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("/ground_truth/depth"),
        "{}",
        text(&o.stderr)
    );
}

/// `metriscope sim --kinematic-pose` writes the kinematics node's camera pose for every
/// joint state it would accept, near the true pose (the error model's jitter, drift,
/// hand-eye error and ≤ 50 ms latency keep it within a few millimetres on this slow
/// motion; a wrong frame or a missing hand-eye transform would put it centimetres off),
/// and `train depth --pose-topic` trains on it, or names the topic a bag lacks.
#[test]
fn training_with_the_robots_poses() {
    use metriscope_msgs::geometry_msgs::PoseStamped;
    use metriscope_msgs::sensor_msgs::JointState;
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("sim.mcap");
    let o = metriscope()
        .args(["sim", "--scenario", "folds", "--seed", "6", "--frames", "6"])
        .args([
            "--width",
            "64",
            "--height",
            "64",
            "--kinematic-pose",
            "--out",
        ])
        .arg(&bag)
        .output()
        .expect("sim");
    assert!(o.status.success(), "{}", text(&o.stderr));
    let (mut joint_stamps, mut kinematic, mut truth) = (Vec::new(), Vec::new(), Vec::new());
    for m in metriscope_bag::BagReader::open(&bag).expect("bag") {
        let m = m.expect("message");
        match m.topic.name.as_str() {
            "/joint_states" => {
                let j: JointState = m.decode().expect("joint state");
                joint_stamps.push(j.header.stamp.to_nanos());
            }
            "/kinematics/camera_pose" | "/ground_truth/camera_pose" => {
                let p: PoseStamped = m.decode().expect("pose");
                let iso = metriscope_msgs::pose_convert::isometry(&p.pose).expect("pose");
                let v = if m.topic.name.starts_with("/kin") {
                    &mut kinematic
                } else {
                    &mut truth
                };
                v.push((p.header.stamp.to_nanos(), iso));
            }
            _ => {}
        }
    }
    // One pose per joint state with a new stamp (repeated samples are refused).
    joint_stamps.dedup();
    assert_eq!(kinematic.len(), joint_stamps.len());
    for (stamp, pose) in &truth {
        let (_, nearest) = kinematic
            .iter()
            .min_by_key(|(s, _)| (s - stamp).abs())
            .expect("poses");
        let off = (nearest.translation.vector - pose.translation.vector).norm();
        assert!(off < 5e-3, "kinematic pose {off} m from the true one");
    }
    let train = |b: &std::path::Path, name: &str| {
        metriscope()
            .args(["train", "depth", "--bags"])
            .arg(b)
            .arg("--out")
            .arg(dir.path().join(name))
            .args(["--width", "64", "--height", "64", "--epochs", "1"])
            .args(["--pose-topic", "/kinematics/camera_pose"])
            .output()
            .expect("train")
    };
    let o = train(&bag, "run");
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("4 snippets"),
        "{}",
        text(&o.stdout)
    );
    // The same scene without the poses.
    let plain = dir.path().join("plain.mcap");
    let o = metriscope()
        .args(["sim", "--scenario", "folds", "--seed", "6", "--frames", "6"])
        .args(["--width", "64", "--height", "64", "--out"])
        .arg(&plain)
        .output()
        .expect("sim");
    assert!(o.status.success(), "{}", text(&o.stderr));
    let o = train(&plain, "bad");
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("no poses on /kinematics/camera_pose"),
        "{}",
        text(&o.stderr)
    );
}
