//! The robot model shared by the kinematics node and the simulator: a URDF compiled into
//! a [`RobotModel`] (joints with precomputed origins, chains between frames). No
//! middleware; `nodes/kinematics` turns joint states into transforms with it.

mod model;

use std::path::{Path, PathBuf};

pub use model::{Chain, Joint, JointKind, Mimic, ModelError, RobotModel};

/// The default URDF, `urdf/endoscope_arm.urdf` of the workspace (not of the working
/// directory); `METRISCOPE_ROOT` points elsewhere for an installed copy.
pub fn default_urdf_path() -> PathBuf {
    workspace_root().join("urdf/endoscope_arm.urdf")
}

/// The workspace root: `METRISCOPE_ROOT`, else the source tree this was built from.
pub fn workspace_root() -> PathBuf {
    std::env::var_os("METRISCOPE_ROOT")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."))
}
