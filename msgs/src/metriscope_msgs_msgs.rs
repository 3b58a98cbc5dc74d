use serde::{Deserialize, Serialize};

use crate::ros_message;
use crate::std_msgs::Header;

/// `metriscope_msgs/msg/ScaleEstimate` (on `/scale`): metric depth = `scale` × relative
/// depth. Definition: `msgs/msg/ScaleEstimate.msg`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ScaleEstimate {
    pub header: Header,
    /// This frame pair's own scale, t_robot·t_image / ‖t_image‖² (NaN when the pair does
    /// not move).
    pub raw_ratio: f64,
    /// Filtered scale: least-squares scale of the robot translations on the tracked ones
    /// over the window.
    pub scale: f64,
    /// Number of frame pairs the filter used.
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
