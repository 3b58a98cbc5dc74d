//! Conversions between nalgebra poses and ROS messages, and the frame names the CLI
//! writes (REP 105 / the URDF's).

use metriscope_msgs::builtin_interfaces::Time;
use metriscope_msgs::geometry_msgs::{Point, Pose, PoseStamped, Quaternion};
use metriscope_msgs::std_msgs::Header;
use nalgebra::Isometry3;

pub const CAMERA_FRAME: &str = "camera_optical_frame";
pub const BASE_FRAME: &str = "base_link";

pub fn quat(iso: &Isometry3<f64>) -> Quaternion {
    let q = iso.rotation.quaternion();
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

pub fn pose_msg(stamp: Time, frame: &str, iso: &Isometry3<f64>) -> PoseStamped {
    PoseStamped {
        header: Header {
            stamp,
            frame_id: frame.into(),
        },
        pose: Pose {
            position: Point {
                x: iso.translation.x,
                y: iso.translation.y,
                z: iso.translation.z,
            },
            orientation: quat(iso),
        },
    }
}

/// The pose of a PoseStamped (its quaternion normalised).
pub fn isometry(p: &PoseStamped) -> Isometry3<f64> {
    let o = p.pose.orientation;
    let t = p.pose.position;
    Isometry3::from_parts(
        nalgebra::Translation3::new(t.x, t.y, t.z),
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(o.w, o.x, o.y, o.z)),
    )
}
