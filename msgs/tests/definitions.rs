//! Schema texts follow rosbag2's algorithm (`local_message_definition_source.cpp`).

use metriscope_msgs::geometry_msgs::Quaternion;
use metriscope_msgs::sensor_msgs::Image;
use metriscope_msgs::{RosMessage, full_definition, known_definition, known_type_names};

fn sep(name: &str) -> String {
    format!("\n{}\nMSG: {name}\n", "=".repeat(80))
}

#[test]
fn image_definition_matches_rosbag2_layout() {
    // Image, then its dependency std_msgs/Header, then Header's dependency Time (depth first).
    let expected = format!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n{}builtin_interfaces/Time stamp\nstring frame_id\n{}int32 sec\nuint32 nanosec\n",
        sep("std_msgs/Header"),
        sep("builtin_interfaces/Time")
    );
    assert_eq!(Image::full_definition(), expected);
}

#[test]
fn dependencies_are_sorted_and_emitted_once() {
    let text = full_definition("tf2_msgs/msg/TFMessage").expect("known");
    let order: Vec<&str> = text
        .lines()
        .filter_map(|l| l.strip_prefix("MSG: "))
        .collect();
    // TransformStamped needs Header (→ Time) and Transform (→ Quaternion, Vector3), sorted.
    assert_eq!(
        order,
        [
            "geometry_msgs/TransformStamped",
            "geometry_msgs/Transform",
            "geometry_msgs/Quaternion",
            "geometry_msgs/Vector3",
            "std_msgs/Header",
            "builtin_interfaces/Time",
        ]
    );
    // Unqualified names resolve in the message's own package.
    let cam = full_definition("sensor_msgs/msg/CameraInfo").expect("known");
    assert!(cam.contains("MSG: sensor_msgs/RegionOfInterest\n"));
    // Constants are not dependencies.
    let pc = full_definition("sensor_msgs/msg/PointCloud2").expect("known");
    assert_eq!(pc.matches("MSG: ").count(), 3, "{pc}");
}

#[test]
fn every_known_type_has_a_complete_definition() {
    for name in known_type_names() {
        assert!(known_definition(&name).is_some(), "{name}");
        full_definition(&name).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    let err = full_definition("nav_msgs/msg/Odometry").expect_err("unknown type accepted");
    assert!(err.to_string().contains("nav_msgs/Odometry"), "{err}");
}

#[test]
fn quaternion_defaults_to_identity() {
    assert_eq!(Quaternion::default().w, 1.0);
    assert_eq!(
        Quaternion::DEFINITION,
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
    );
}

#[test]
fn time_nanos_round_trip() {
    use metriscope_msgs::builtin_interfaces::Time;
    for ns in [
        0_i64,
        1,
        999_999_999,
        1_000_000_000,
        1_700_000_000_123_456_789,
        -1,
    ] {
        assert_eq!(Time::from_nanos(ns).to_nanos(), ns);
    }
    assert_eq!(
        Time::from_nanos(-1),
        Time {
            sec: -1,
            nanosec: 999_999_999
        }
    );
    assert_eq!(Time::from_nanos(i64::MAX).sec, i32::MAX);
}
