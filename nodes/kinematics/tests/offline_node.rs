//! `kinematics --input BAG --output OUT`: one camera pose per valid joint state, with the
//! joint state's stamp; bad joint states are skipped; /tf_static once.

use std::process::Command;

use kinematics::{Config, Kinematics, RobotModel};
use metriscope_bag::{BagReader, BagWriter, OfferedQos};
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::sensor_msgs::JointState;
use metriscope_msgs::std_msgs::Header;
use metriscope_msgs::tf2_msgs::TFMessage;

fn js(stamp_ns: i64, names: &[&str], pos: &[f64]) -> JointState {
    JointState {
        header: Header::new(stamp_ns, ""),
        name: names.iter().map(|s| s.to_string()).collect(),
        position: pos.to_vec(),
        velocity: vec![],
        effort: vec![],
    }
}

const J: [&str; 4] = ["yaw", "pitch", "insertion", "roll"];

#[test]
fn offline_node_writes_one_pose_per_valid_joint_state() {
    let dir = tempfile::tempdir().expect("tmp");
    let input = dir.path().join("joints.mcap");
    let mut w = BagWriter::create(&input).expect("bag");
    let mut valid = Vec::new();
    let t0 = 1_700_000_000_000_000_000i64;
    for k in 0..40i64 {
        let stamp = t0 + k * 10_000_000;
        let f = k as f64 / 40.0;
        let mut msg = js(
            stamp,
            &J,
            &[0.3 * f - 0.1, 0.2 * f, 0.02 + 0.1 * f, -0.5 * f],
        );
        match k {
            5 => msg.position[1] = f64::NAN,
            9 => msg.name[3] = "wrist".into(),
            13 => {
                msg.position.pop();
            }
            // A stamp from the past (after k = 16 was accepted).
            17 => msg.header = Header::new(t0, ""),
            _ => valid.push(msg.clone()),
        }
        // Received 2 ms after its stamp.
        w.write(
            "/joint_states",
            (stamp + 2_000_000) as u64,
            &msg,
            OfferedQos::SENSOR_DATA,
        )
        .expect("write");
    }
    w.finish().expect("finish");

    let output = dir.path().join("out.mcap");
    let out = Command::new(env!("CARGO_BIN_EXE_kinematics"))
        .arg("--input")
        .arg(&input)
        .arg("--output")
        .arg(&output)
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // Each rejection is logged with what was wrong.
    assert!(
        stderr.contains("`pitch` has non-finite position NaN"),
        "{stderr}"
    );
    assert!(stderr.contains("unknown joint `wrist`"), "{stderr}");
    assert!(stderr.contains("4 joint names but 3 positions"), "{stderr}");
    assert!(stderr.contains("is not after the previous"), "{stderr}");

    let model = RobotModel::from_urdf_file(kinematics::default_urdf_path()).expect("urdf");
    let mut reference = Kinematics::new(model, Config::default()).expect("core");
    let mut poses = Vec::new();
    let mut tf = 0;
    let mut tf_static = Vec::new();
    for m in BagReader::open(&output).expect("output") {
        let m = m.expect("msg");
        match m.topic.name.as_str() {
            "/kinematics/camera_pose" => poses.push(m.decode::<PoseStamped>().expect("pose")),
            "/tf" => tf += 1,
            "/tf_static" => tf_static.push(m.decode::<TFMessage>().expect("tf")),
            other => panic!("unexpected {other}"),
        }
    }
    assert_eq!(poses.len(), valid.len());
    assert_eq!(tf, valid.len());
    assert_eq!(tf_static.len(), 1);
    let mut children: Vec<&str> = tf_static[0]
        .transforms
        .iter()
        .map(|t| t.child_frame_id.as_str())
        .collect();
    children.sort();
    assert_eq!(
        children,
        ["camera_optical_frame", "rcm_link", "scope_tip_link"]
    );
    for (p, j) in poses.iter().zip(&valid) {
        assert_eq!(p.header.stamp, j.header.stamp);
        assert_eq!(p.header.frame_id, "base_link");
        let u = reference
            .update(j.header.stamp.to_nanos(), &j.name, &j.position)
            .expect("reference");
        let t = u.camera_pose.translation;
        assert_eq!(
            (p.pose.position.x, p.pose.position.y, p.pose.position.z),
            (t.x, t.y, t.z)
        );
    }
}

#[test]
fn params_file_and_robot_description_are_honoured() {
    let dir = tempfile::tempdir().expect("tmp");
    let input = dir.path().join("joints.mcap");
    let mut w = BagWriter::create(&input).expect("bag");
    // insertion 0.3 is past its 0.255 limit: rejected under limit_policy reject.
    w.write(
        "/joint_states",
        10,
        &js(10, &J, &[0.0, 0.0, 0.3, 0.0]),
        OfferedQos::SENSOR_DATA,
    )
    .expect("w");
    w.write(
        "/joint_states",
        20,
        &js(20, &J, &[0.0, 0.0, 0.1, 0.0]),
        OfferedQos::SENSOR_DATA,
    )
    .expect("w");
    w.finish().expect("finish");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let output = dir.path().join("out.mcap");
    let out = Command::new(env!("CARGO_BIN_EXE_kinematics"))
        .arg("--input")
        .arg(&input)
        .arg("--output")
        .arg(&output)
        .args(["--ros-args", "--params-file"])
        .arg(root.join("launch_configs/kinematics.params.yaml"))
        .args([
            "-p",
            "limit_policy:=reject",
            "-p",
            "camera_frame:=scope_tip_link",
        ])
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("outside its limits [0, 0.255]"), "{stderr}");
    let poses: Vec<PoseStamped> = BagReader::open(&output)
        .expect("out")
        .filter_map(|m| {
            let m = m.expect("msg");
            (m.topic.name == "/kinematics/camera_pose").then(|| m.decode().expect("pose"))
        })
        .collect();
    assert_eq!(poses.len(), 1);
    assert_eq!(poses[0].header.stamp.to_nanos(), 20);
    // camera_frame = scope_tip_link: 0.7 mm past the RCM plus 0.1 m of insertion, straight down.
    assert!((poses[0].pose.position.z - (0.1016 - 0.1007)).abs() < 1e-12);

    // robot_description instead of a file; a bad one is a clear startup error.
    let out = Command::new(env!("CARGO_BIN_EXE_kinematics"))
        .arg("--input")
        .arg(&input)
        .arg("--output")
        .arg(dir.path().join("bad.mcap"))
        .args([
            "--ros-args",
            "-p",
            "robot_description:=<robot name=\"x\"><link name=\"a\"/></robot>",
        ])
        .output()
        .expect("run");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("no link named `base_link`"), "{stderr}");
    let out = Command::new(env!("CARGO_BIN_EXE_kinematics"))
        .arg("--input")
        .arg(&input)
        .arg("--output")
        .arg(dir.path().join("bad2.mcap"))
        .args(["--ros-args", "-p", "robot_description:=<robot name="])
        .output()
        .expect("run");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("parameter robot_description: URDF does not parse"),
        "{stderr}"
    );
}
