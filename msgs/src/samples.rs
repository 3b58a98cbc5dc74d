//! One sample value of every message type, with distinctive values (alignment edge cases,
//! non-trivial floats, empty and non-empty sequences). The same values live in Python in
//! `tests/interop/samples.py`; golden-byte and interop tests compare the two worlds on them.

use crate::builtin_interfaces::Time;
use crate::geometry_msgs::*;
use crate::metriscope_msgs::ScaleEstimate;
use crate::rosgraph_msgs::Clock;
use crate::sensor_msgs::*;
use crate::std_msgs::{self, Header};
use crate::tf2_msgs::TFMessage;
use crate::{CdrError, RosMessage, from_cdr, to_cdr};

pub fn header() -> Header {
    Header {
        stamp: Time {
            sec: 1_700_000_000,
            nanosec: 123_456_789,
        },
        frame_id: "camera_optical_frame".into(),
    }
}

pub fn string() -> std_msgs::String {
    std_msgs::String {
        data: "hello metriscope".into(),
    }
}

pub fn image() -> Image {
    Image {
        header: header(),
        height: 2,
        width: 3,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 9,
        data: (0..18).collect(),
    }
}

pub fn camera_info() -> CameraInfo {
    CameraInfo {
        header: header(),
        height: 256,
        width: 320,
        distortion_model: "plumb_bob".into(),
        d: vec![0.1, -0.2, 0.001, 0.002, 0.0],
        k: [300.0, 0.0, 160.0, 0.0, 301.0, 128.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            300.0, 0.0, 160.0, 0.0, 0.0, 301.0, 128.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest {
            x_offset: 1,
            y_offset: 2,
            height: 3,
            width: 4,
            do_rectify: true,
        },
    }
}

pub fn joint_state() -> JointState {
    JointState {
        header: Header {
            stamp: Time { sec: 5, nanosec: 6 },
            frame_id: String::new(),
        },
        name: vec![
            "yaw".into(),
            "pitch".into(),
            "insertion".into(),
            "roll".into(),
        ],
        position: vec![0.1, -0.2, 0.05, 0.3],
        velocity: vec![],
        effort: vec![],
    }
}

pub fn point_cloud2() -> PointCloud2 {
    PointCloud2 {
        header: header(),
        height: 1,
        width: 1,
        fields: vec![
            PointField::new("x", 0, PointField::FLOAT32),
            PointField::new("rgb", 4, PointField::FLOAT32),
        ],
        is_bigendian: false,
        point_step: 8,
        row_step: 8,
        data: vec![0, 0, 128, 63, 1, 2, 3, 255],
        is_dense: true,
    }
}

pub fn pose_stamped() -> PoseStamped {
    PoseStamped {
        header: header(),
        pose: Pose {
            position: Point {
                x: 0.01,
                y: -0.02,
                z: 0.03,
            },
            orientation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: std::f64::consts::FRAC_1_SQRT_2,
                w: std::f64::consts::FRAC_1_SQRT_2,
            },
        },
    }
}

pub fn transform_stamped() -> TransformStamped {
    TransformStamped {
        header: Header {
            stamp: Time { sec: 7, nanosec: 8 },
            frame_id: "base_link".into(),
        },
        child_frame_id: "yaw_link".into(),
        transform: Transform {
            translation: Vector3 {
                x: 1.0,
                y: 2.0,
                z: 3.0,
            },
            rotation: Quaternion::default(),
        },
    }
}

pub fn tf_message() -> TFMessage {
    TFMessage {
        transforms: vec![transform_stamped()],
    }
}

pub fn clock() -> Clock {
    Clock {
        clock: Time {
            sec: 42,
            nanosec: 999_999_999,
        },
    }
}

pub fn scale_estimate() -> ScaleEstimate {
    ScaleEstimate {
        header: header(),
        raw_ratio: 0.5,
        scale: 0.25,
        window: 15,
        confidence: 0.75,
        valid: true,
    }
}

pub fn time() -> Time {
    Time {
        sec: -3,
        nanosec: 4_000_000,
    }
}

pub fn region_of_interest() -> RegionOfInterest {
    RegionOfInterest {
        x_offset: 10,
        y_offset: 20,
        height: 30,
        width: 40,
        do_rectify: false,
    }
}

pub fn point_field() -> PointField {
    PointField {
        name: "normal_x".into(),
        offset: 12,
        datatype: PointField::FLOAT64,
        count: 3,
    }
}

pub fn point() -> Point {
    Point {
        x: 1.5,
        y: -2.25,
        z: 1e-9,
    }
}

pub fn vector3() -> Vector3 {
    Vector3 {
        x: -0.0,
        y: f64::MAX,
        z: f64::MIN_POSITIVE,
    }
}

pub fn quaternion() -> Quaternion {
    Quaternion {
        x: 0.5,
        y: -0.5,
        z: 0.5,
        w: -0.5,
    }
}

pub fn pose() -> Pose {
    Pose {
        position: point(),
        orientation: quaternion(),
    }
}

pub fn transform() -> Transform {
    Transform {
        translation: vector3(),
        rotation: quaternion(),
    }
}

/// A sample on its interop topic (`/sample/<key>`), as CDR bytes.
#[derive(Debug, Clone)]
pub struct Sample {
    pub key: &'static str,
    pub topic: String,
    pub type_name: String,
    pub definition: String,
    pub cdr: Vec<u8>,
}

fn sample<T: RosMessage>(key: &'static str, msg: T) -> Sample {
    Sample {
        key,
        topic: format!("/sample/{key}"),
        type_name: T::type_name(),
        definition: T::full_definition(),
        // Encoding our own mirrors cannot fail.
        cdr: to_cdr(&msg).unwrap_or_default(),
    }
}

/// A sample of every message type.
pub fn all() -> Vec<Sample> {
    vec![
        sample("time", time()),
        sample("header", header()),
        sample("region_of_interest", region_of_interest()),
        sample("point_field", point_field()),
        sample("point", point()),
        sample("vector3", vector3()),
        sample("quaternion", quaternion()),
        sample("pose", pose()),
        sample("transform", transform()),
        sample("string", string()),
        sample("image", image()),
        sample("camera_info", camera_info()),
        sample("joint_state", joint_state()),
        sample("point_cloud2", point_cloud2()),
        sample("pose_stamped", pose_stamped()),
        sample("transform_stamped", transform_stamped()),
        sample("tf_message", tf_message()),
        sample("clock", clock()),
        sample("scale_estimate", scale_estimate()),
    ]
}

fn same<T: RosMessage>(bytes: &[u8], expected: T) -> Result<bool, CdrError> {
    Ok(from_cdr::<T>(bytes)? == expected)
}

/// Decodes `bytes` as the sample `key`'s type and compares it with the sample value.
pub fn matches(key: &str, bytes: &[u8]) -> Result<bool, CdrError> {
    match key {
        "time" => same(bytes, time()),
        "header" => same(bytes, header()),
        "region_of_interest" => same(bytes, region_of_interest()),
        "point_field" => same(bytes, point_field()),
        "point" => same(bytes, point()),
        "vector3" => same(bytes, vector3()),
        "quaternion" => same(bytes, quaternion()),
        "pose" => same(bytes, pose()),
        "transform" => same(bytes, transform()),
        "string" => same(bytes, string()),
        "image" => same(bytes, image()),
        "camera_info" => same(bytes, camera_info()),
        "joint_state" => same(bytes, joint_state()),
        "point_cloud2" => same(bytes, point_cloud2()),
        "pose_stamped" => same(bytes, pose_stamped()),
        "transform_stamped" => same(bytes, transform_stamped()),
        "tf_message" => same(bytes, tf_message()),
        "clock" => same(bytes, clock()),
        "scale_estimate" => same(bytes, scale_estimate()),
        _ => Ok(false),
    }
}
