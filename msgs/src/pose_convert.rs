//! nalgebra poses ↔ `geometry_msgs` (feature `nalgebra`): one copy for the nodes and the
//! CLI, with the check every received pose needs (finite values, a non-zero quaternion).

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use crate::geometry_msgs::{Point, Pose, PoseStamped, Quaternion, Transform, Vector3};
use crate::image_convert::PayloadError;
use crate::std_msgs::Header;

/// The rotation of `iso` as a message quaternion.
pub fn quaternion(iso: &Isometry3<f64>) -> Quaternion {
    let q = iso.rotation.quaternion();
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

pub fn pose(iso: &Isometry3<f64>) -> Pose {
    Pose {
        position: Point {
            x: iso.translation.x,
            y: iso.translation.y,
            z: iso.translation.z,
        },
        orientation: quaternion(iso),
    }
}

pub fn transform(iso: &Isometry3<f64>) -> Transform {
    Transform {
        translation: Vector3 {
            x: iso.translation.x,
            y: iso.translation.y,
            z: iso.translation.z,
        },
        rotation: quaternion(iso),
    }
}

pub fn pose_stamped(header: Header, iso: &Isometry3<f64>) -> PoseStamped {
    PoseStamped {
        header,
        pose: pose(iso),
    }
}

/// The isometry of a received pose, its quaternion normalised; an error when a value is
/// not finite or the quaternion is (nearly) zero.
pub fn isometry(p: &Pose) -> Result<Isometry3<f64>, PayloadError> {
    let (t, o) = (&p.position, &p.orientation);
    let q = nalgebra::Quaternion::new(o.w, o.x, o.y, o.z);
    let n = q.norm();
    let finite = [t.x, t.y, t.z].iter().all(|v| v.is_finite());
    if !(finite && n.is_finite() && n > 1e-9) {
        return Err(PayloadError::Pose(format!(
            "position ({}, {}, {}), orientation (x {}, y {}, z {}, w {}): not finite or a zero quaternion",
            t.x, t.y, t.z, o.x, o.y, o.z, o.w
        )));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(t.x, t.y, t.z),
        UnitQuaternion::from_quaternion(q),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_bad_poses() {
        let iso = Isometry3::from_parts(
            Translation3::new(0.1, -0.2, 0.3),
            UnitQuaternion::from_euler_angles(0.3, -0.1, 1.2),
        );
        let back = isometry(&pose(&iso)).expect("valid");
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-15);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-12);
        // A scaled quaternion is normalised, as tf2 does.
        let mut p = pose(&iso);
        p.orientation.w *= 2.0;
        p.orientation.x *= 2.0;
        p.orientation.y *= 2.0;
        p.orientation.z *= 2.0;
        assert!(
            isometry(&p)
                .expect("scaled")
                .rotation
                .angle_to(&iso.rotation)
                < 1e-12
        );
        let mut zero = pose(&iso);
        zero.orientation = Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 0.0,
        };
        assert!(
            isometry(&zero)
                .expect_err("zero quaternion")
                .to_string()
                .contains("zero quaternion")
        );
        let mut nan = pose(&iso);
        nan.position.y = f64::NAN;
        assert!(isometry(&nan).is_err());
    }
}
