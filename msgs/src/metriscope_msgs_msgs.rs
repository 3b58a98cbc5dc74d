use serde::{Deserialize, Serialize};

use crate::ros_message;
use crate::std_msgs::Header;

/// `metriscope_msgs/msg/ScaleEstimate` (on `/scale`): metric depth = `scale` × relative
/// depth. Definition: `msgs/msg/ScaleEstimate.msg`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ScaleEstimate {
    pub header: Header,
    /// `scale_source: ddso`: this frame pair's own scale, t_robot·t_image / ‖t_image‖²
    /// (NaN when the pair does not move). `kinematic_stereo`: the frame's own stereo scale
    /// (NaN when chained).
    pub raw_ratio: f64,
    /// `ddso`: filtered scale, the least-squares scale of the robot translations on the
    /// tracked ones over the window. `kinematic_stereo`: the frame's stereo scale or the
    /// one chained to it.
    pub scale: f64,
    /// `ddso`: frame pairs the filter used. `kinematic_stereo`: frames since the last
    /// stereo scale.
    pub window: u32,
    /// Confidence in [0, 1].
    pub confidence: f64,
    /// False while no trustworthy estimate exists.
    pub valid: bool,
}

ros_message!(
    ScaleEstimate,
    "metriscope_msgs",
    "ScaleEstimate",
    include_str!("../msg/ScaleEstimate.msg")
);
