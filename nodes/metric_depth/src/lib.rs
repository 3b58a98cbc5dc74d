//! Metric depth from a monocular endoscope and the robot's kinematics (the paper's
//! sections II.C–II.D), without middleware:
//!
//! - [`teacher`]: relative depth × the kinematic scale (`ddso_scale`'s `/scale`), the
//!   `metric_depth` node's `mode: teacher`;
//! - [`ensemble`]: the offline chain that builds the metric student's labels from a
//!   recorded sequence — relative depth → RGB-D tracking → DDSO with the centred window →
//!   `D_ensem = r̃ · D_unsup` per frame whose scale is valid. Nothing in it reads ground
//!   truth.
//!
//! The student itself is a DepthNet whose weights are marked metric
//! (`metriscope_depthnet::inference::export_metric_weights`), run by
//! `metriscope_depthnet::inference::DepthEstimator`.

pub mod ensemble;
pub mod teacher;
