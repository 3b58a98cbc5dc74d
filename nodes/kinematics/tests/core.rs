//! The kinematics core on good and bad input, and the URDF's geometry.

use kinematics::{Config, InputError, Kinematics, LimitPolicy, ModelError, RobotModel};
use nalgebra::Vector3;

fn arm() -> RobotModel {
    RobotModel::from_urdf_file(kinematics::default_urdf_path()).expect("urdf")
}

fn names(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

const JOINTS: [&str; 4] = ["yaw", "pitch", "insertion", "roll"];

#[test]
fn endoscope_urdf_has_the_ecm_joints_and_limits() {
    let m = arm();
    assert_eq!(m.root_link(), "base_link");
    let actuated: Vec<&str> = m.actuated().map(|j| m.joints()[j].name.as_str()).collect();
    assert_eq!(actuated, JOINTS);
    let lim = |n: &str| m.joints()[m.joint(n).expect(n)].limits.expect("limits");
    let deg = |d: f64| d.to_radians();
    assert!((lim("yaw").0 + deg(90.0)).abs() < 1e-9 && (lim("yaw").1 - deg(90.0)).abs() < 1e-9);
    assert!((lim("pitch").0 + deg(44.0)).abs() < 1e-9 && (lim("pitch").1 - deg(65.0)).abs() < 1e-9);
    assert_eq!(lim("insertion"), (0.0, 0.255));
    assert!((lim("roll").1 - deg(88.0)).abs() < 1e-9);
    assert!(m.link("camera_optical_frame").is_some());
}

#[test]
fn remote_centre_of_motion_holds() {
    // For any yaw/pitch/roll the shaft passes through the RCM, and insertion moves the
    // camera along the shaft by exactly the insertion change.
    let m = arm();
    let rcm = m.chain("base_link", "rcm_link").expect("chain");
    let shaft = m.chain("base_link", "roll_link").expect("chain");
    let cam = m.chain("base_link", "camera_optical_frame").expect("chain");
    let mut q = vec![0.0; m.joints().len()];
    for (yaw, pitch, roll) in [(0.3, -0.5, 1.0), (-1.2, 0.9, -0.4), (0.0, 0.0, 0.0)] {
        q[m.joint("yaw").expect("yaw")] = yaw;
        q[m.joint("pitch").expect("pitch")] = pitch;
        q[m.joint("roll").expect("roll")] = roll;
        let mut cams = Vec::new();
        for d in [0.05, 0.15] {
            q[m.joint("insertion").expect("insertion")] = d;
            m.resolve_mimics(&mut q);
            let c = rcm.pose(&q).translation.vector;
            let s = shaft.pose(&q);
            let axis = s.rotation * Vector3::z();
            // Shaft origin = RCM + d along the shaft axis.
            assert!((s.translation.vector - (c + axis * d)).norm() < 1e-12);
            cams.push(cam.pose(&q).translation.vector);
        }
        let along = shaft.pose(&q).rotation * Vector3::z();
        assert!(((cams[1] - cams[0]) - along * 0.1).norm() < 1e-12);
    }
    // At zero joints the shaft points straight down and the 30° scope looks 30° off it.
    let q = vec![0.0; m.joints().len()];
    let s = shaft.pose(&q).rotation * Vector3::z();
    assert!((s - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    let view = cam.pose(&q).rotation * Vector3::z();
    let angle = view.angle(&s).to_degrees();
    assert!((angle - 30.0).abs() < 1.0, "{angle}");
}

#[test]
fn bad_joint_states_are_rejected_naming_the_joint() {
    let mut k = Kinematics::new(arm(), Config::default()).expect("core");
    let good = [0.1, 0.2, 0.05, -0.3];
    k.update(10, &names(&JOINTS), &good).expect("good");
    let cases: Vec<(Vec<String>, Vec<f64>, InputError)> = vec![
        (
            names(&["yaw", "pitch", "insertion"]),
            good.to_vec(),
            InputError::LengthMismatch {
                names: 3,
                positions: 4,
            },
        ),
        (
            names(&["yaw", "pitch", "insertion", "wrist"]),
            good.to_vec(),
            InputError::UnknownJoint("wrist".into()),
        ),
        (
            names(&["yaw", "pitch", "insertion", "yaw"]),
            good.to_vec(),
            InputError::Duplicate("yaw".into()),
        ),
        (
            names(&JOINTS),
            vec![0.1, f64::NAN, 0.05, 0.0],
            InputError::NonFinite {
                joint: "pitch".into(),
                value: f64::NAN,
            },
        ),
        (
            names(&["yaw", "pitch", "roll"]),
            vec![0.1, 0.2, 0.0],
            InputError::Missing("insertion".into()),
        ),
        (
            names(&["yaw", "pitch", "insertion", "roll", "scope_tip"]),
            vec![0.1, 0.2, 0.05, 0.0, 0.0],
            InputError::FixedJoint("scope_tip".into()),
        ),
    ];
    for (i, (n, p, want)) in cases.into_iter().enumerate() {
        let err = k.update(20 + i as i64, &n, &p).expect_err("accepted");
        match (&err, &want) {
            (InputError::NonFinite { joint: a, .. }, InputError::NonFinite { joint: b, .. }) => {
                assert_eq!(a, b)
            }
            _ => assert_eq!(err, want),
        }
    }
    // Stamps: not after the last accepted one → rejected.
    let err = k
        .update(10, &names(&JOINTS), &good)
        .expect_err("same stamp");
    assert_eq!(
        err,
        InputError::NotMonotonic {
            stamp: 10,
            previous: 10
        }
    );
    k.update(11, &names(&JOINTS), &good).expect("next stamp");
    // Mimic joints may be reported; their value is ignored (they follow `pitch`).
    let u = k
        .update(
            12,
            &names(&["yaw", "pitch", "insertion", "roll", "pitch_back"]),
            &[0.1, 0.2, 0.05, 0.0, 9.0],
        )
        .expect("with mimic");
    assert_eq!(u.moving.len(), 7);
}

#[test]
fn limits_clamp_or_reject() {
    let over = [0.0, 0.0, 0.30, 0.0];
    let mut clamp = Kinematics::new(arm(), Config::default()).expect("core");
    let u = clamp.update(1, &names(&JOINTS), &over).expect("clamped");
    assert_eq!(u.clamped, vec![("insertion".to_owned(), 0.30, 0.255)]);
    let at_limit = clamp
        .update(2, &names(&JOINTS), &[0.0, 0.0, 0.255, 0.0])
        .expect("at");
    assert_eq!(u.camera_pose, at_limit.camera_pose);

    let mut reject = Kinematics::new(
        arm(),
        Config {
            limit_policy: LimitPolicy::Reject,
            ..Config::default()
        },
    )
    .expect("core");
    let err = reject
        .update(1, &names(&JOINTS), &over)
        .expect_err("accepted");
    assert_eq!(
        err,
        InputError::OutOfLimits {
            joint: "insertion".into(),
            value: 0.30,
            lower: 0.0,
            upper: 0.255
        }
    );
}

fn urdf_err(body: &str) -> String {
    let text = format!("<robot name=\"t\">{body}</robot>");
    RobotModel::from_urdf_str(&text)
        .expect_err("accepted")
        .to_string()
}

#[test]
fn bad_urdfs_are_clear_errors() {
    let links = "<link name=\"a\"/><link name=\"b\"/>";
    let e = urdf_err(&format!(
        "{links}<joint name=\"j\" type=\"planar\"><parent link=\"a\"/><child link=\"b\"/></joint>"
    ));
    assert!(e.contains("`j`") && e.contains("planar"), "{e}");
    let e = urdf_err(&format!(
        "{links}<joint name=\"j\" type=\"floating\"><parent link=\"a\"/><child link=\"b\"/></joint>"
    ));
    assert!(e.contains("floating"), "{e}");
    let e = urdf_err(&format!(
        "{links}<joint name=\"j\" type=\"fixed\"><parent link=\"a\"/><child link=\"c\"/></joint>"
    ));
    assert!(e.contains("child link `c`"), "{e}");
    let e = urdf_err(&format!(
        "{links}<joint name=\"j\" type=\"revolute\"><parent link=\"a\"/><child link=\"b\"/><axis xyz=\"0 0 1\"/><limit lower=\"1\" upper=\"-1\" effort=\"1\" velocity=\"1\"/></joint>"
    ));
    assert!(e.contains("limits [1, -1]"), "{e}");
    let e = urdf_err(&format!(
        "{links}<joint name=\"j\" type=\"continuous\"><parent link=\"a\"/><child link=\"b\"/><axis xyz=\"0 0 0\"/></joint>"
    ));
    assert!(e.contains("zero or non-finite axis"), "{e}");
    let e = urdf_err(&format!(
        "{links}<joint name=\"j\" type=\"continuous\"><parent link=\"a\"/><child link=\"b\"/><mimic joint=\"nope\"/></joint>"
    ));
    assert!(e.contains("mimics `nope`"), "{e}");
    let e = urdf_err("<link name=\"a\"/><link name=\"b\"/>");
    assert!(e.contains("exactly one root"), "{e}");
    let e = urdf_err(&format!(
        "{links}<link name=\"c\"/><joint name=\"x\" type=\"continuous\"><parent link=\"a\"/><child link=\"b\"/><mimic joint=\"y\"/></joint><joint name=\"y\" type=\"continuous\"><parent link=\"a\"/><child link=\"c\"/><mimic joint=\"x\"/></joint>"
    ));
    assert!(e.contains("cycle"), "{e}");
    assert!(matches!(
        RobotModel::from_urdf_str("not xml"),
        Err(ModelError::Parse(_))
    ));
    let m = arm();
    let e = Kinematics::new(
        m,
        Config {
            camera_frame: "camera_link".into(),
            ..Config::default()
        },
    )
    .expect_err("unknown frame accepted");
    assert!(e.to_string().contains("`camera_link`"), "{e}");
}

#[test]
fn mimic_of_a_mimic_follows_its_source() {
    // (pinocchio cannot model this, so the relation is checked by hand.)
    let text = r#"<robot name="m">
      <link name="a"/><link name="b"/><link name="c"/><link name="d"/>
      <joint name="src" type="revolute"><parent link="a"/><child link="b"/>
        <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="m2" type="prismatic"><parent link="c"/><child link="d"/>
        <axis xyz="1 0 0"/><limit lower="-9" upper="9" effort="1" velocity="1"/>
        <mimic joint="m1" multiplier="0.5" offset="-0.1"/></joint>
      <joint name="m1" type="revolute"><parent link="b"/><child link="c"/>
        <axis xyz="0 1 0"/><limit lower="-9" upper="9" effort="1" velocity="1"/>
        <mimic joint="src" multiplier="-2" offset="0.3"/></joint>
    </robot>"#;
    let m = RobotModel::from_urdf_str(text).expect("urdf");
    let mut q = vec![0.0; 3];
    q[m.joint("src").expect("src")] = 0.4;
    m.resolve_mimics(&mut q);
    let m1 = -2.0 * 0.4 + 0.3;
    assert!((q[m.joint("m1").expect("m1")] - m1).abs() < 1e-15);
    assert!((q[m.joint("m2").expect("m2")] - (0.5 * m1 - 0.1)).abs() < 1e-15);
    let mut k = Kinematics::new(
        m,
        Config {
            base_frame: "a".into(),
            camera_frame: "d".into(),
            ..Config::default()
        },
    )
    .expect("core");
    let u = k.update(1, &["src".to_owned()], &[0.4]).expect("update");
    let expected = nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::identity(),
        nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4),
    ) * nalgebra::UnitQuaternion::from_axis_angle(&Vector3::y_axis(), m1)
        * nalgebra::Translation3::new(0.5 * m1 - 0.1, 0.0, 0.0);
    assert!((u.camera_pose.translation.vector - expected.translation.vector).norm() < 1e-15);
    assert!(u.camera_pose.rotation.angle_to(&expected.rotation) < 1e-15);
}
