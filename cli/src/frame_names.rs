//! The frame names the CLI writes (REP 105 / the URDF's). Pose conversions are in
//! `metriscope_msgs::pose_convert`.

pub const CAMERA_FRAME: &str = "camera_optical_frame";
pub const BASE_FRAME: &str = "base_link";
