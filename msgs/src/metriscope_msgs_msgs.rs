use serde::{Deserialize, Serialize};

use crate::ros_message;
use crate::std_msgs::Header;

/// `metriscope_msgs/msg/ScaleEstimate` (on `/scale`): metric depth = `scale` × relative
/// depth. Definition: `msgs/msg/ScaleEstimate.msg`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ScaleEstimate {
    pub header: Header,
    /// Latest raw ratio ‖t_robot‖ / ‖t_image‖ of one frame pair (NaN when skipped).
    pub raw_ratio: f64,
    /// Filtered scale: geometric mean of the accepted ratios in the window.
    pub scale: f64,
    /// Number of ratios the filter used.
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
