//! Forward kinematics of the endoscope arm: a URDF compiled into a [`RobotModel`], and the
//! [`Kinematics`] core that turns joint states into joint transforms (robot_state_publisher
//! semantics) and the camera pose. No middleware in here; `src/main.rs` is the ROS node.

use nalgebra::Isometry3;
use serde::Deserialize;

pub use metriscope_robot::{
    Chain, Joint, JointKind, Mimic, ModelError, RobotModel, default_urdf_path, workspace_root,
};

/// What to do with a joint position outside its URDF limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LimitPolicy {
    /// Clamp to the limit and report it (encoders overshoot by a hair at the stops).
    #[default]
    Clamp,
    /// Reject the whole joint state.
    Reject,
}

impl std::str::FromStr for LimitPolicy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "clamp" => Ok(Self::Clamp),
            "reject" => Ok(Self::Reject),
            other => Err(format!(
                "limit_policy must be `clamp` or `reject`, got `{other}`"
            )),
        }
    }
}

/// Configuration of the kinematics core.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    pub base_frame: String,
    pub camera_frame: String,
    pub limit_policy: LimitPolicy,
    /// Positions within this of a limit count as inside (float noise at the stops).
    pub limit_tolerance: f64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            base_frame: "base_link".into(),
            camera_frame: "camera_optical_frame".into(),
            limit_policy: LimitPolicy::Clamp,
            limit_tolerance: 1e-9,
        }
    }
}

impl Config {
    pub fn validate(&self) -> Result<(), String> {
        if self.base_frame.is_empty() || self.camera_frame.is_empty() {
            return Err("base_frame and camera_frame must not be empty".into());
        }
        if !(self.limit_tolerance.is_finite() && self.limit_tolerance >= 0.0) {
            return Err(format!(
                "limit_tolerance must be >= 0, got {}",
                self.limit_tolerance
            ));
        }
        Ok(())
    }
}

/// A joint state that was rejected, naming what was wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    #[error("{names} joint names but {positions} positions")]
    LengthMismatch { names: usize, positions: usize },
    #[error("unknown joint `{0}` (not in the URDF)")]
    UnknownJoint(String),
    #[error("joint `{0}` is fixed and cannot be commanded")]
    FixedJoint(String),
    #[error("joint `{0}` appears twice")]
    Duplicate(String),
    #[error("joint `{joint}` has non-finite position {value}")]
    NonFinite { joint: String, value: f64 },
    #[error("joint `{joint}` at {value} is outside its limits [{lower}, {upper}]")]
    OutOfLimits {
        joint: String,
        value: f64,
        lower: f64,
        upper: f64,
    },
    #[error("missing joint(s) needed for the camera pose: {0}")]
    Missing(String),
    #[error("stamp {stamp} ns is not after the previous joint state's {previous} ns")]
    NotMonotonic { stamp: i64, previous: i64 },
}

/// One joint's transform for `/tf` or `/tf_static`.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTransform {
    pub parent: String,
    pub child: String,
    pub transform: Isometry3<f64>,
}

/// What one joint state gives.
#[derive(Debug, Clone, PartialEq)]
pub struct Update {
    /// Transforms of the moving joints whose values are known (given or mimicked).
    pub moving: Vec<JointTransform>,
    /// `camera_frame` in `base_frame`.
    pub camera_pose: Isometry3<f64>,
    /// Joints that were clamped to a limit: (name, given value, clamped value).
    pub clamped: Vec<(String, f64, f64)>,
}

/// Joint states in, transforms and camera pose out.
#[derive(Debug, Clone)]
pub struct Kinematics {
    model: RobotModel,
    cfg: Config,
    camera: Chain,
    previous_stamp: Option<i64>,
}

impl Kinematics {
    pub fn new(model: RobotModel, cfg: Config) -> Result<Self, ModelError> {
        cfg.validate().map_err(ModelError::Parse)?;
        let camera = model.chain(&cfg.base_frame, &cfg.camera_frame)?;
        Ok(Self {
            model,
            cfg,
            camera,
            previous_stamp: None,
        })
    }

    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Transforms of the fixed joints (for `/tf_static`, published once).
    pub fn fixed_transforms(&self) -> Vec<JointTransform> {
        let links = self.model.links();
        self.model
            .joints()
            .iter()
            .filter(|j| j.kind == JointKind::Fixed)
            .map(|j| JointTransform {
                parent: links[j.parent].clone(),
                child: links[j.child].clone(),
                transform: j.origin,
            })
            .collect()
    }

    /// Applies one joint state. A rejected state changes nothing.
    pub fn update(
        &mut self,
        stamp_ns: i64,
        names: &[String],
        positions: &[f64],
    ) -> Result<Update, InputError> {
        if names.len() != positions.len() {
            return Err(InputError::LengthMismatch {
                names: names.len(),
                positions: positions.len(),
            });
        }
        if let Some(previous) = self.previous_stamp
            && stamp_ns <= previous
        {
            return Err(InputError::NotMonotonic {
                stamp: stamp_ns,
                previous,
            });
        }
        let joints = self.model.joints();
        let mut q = vec![0.0; joints.len()];
        let mut given = vec![false; joints.len()];
        let mut clamped = Vec::new();
        for (name, &value) in names.iter().zip(positions) {
            let j = self
                .model
                .joint(name)
                .ok_or_else(|| InputError::UnknownJoint(name.clone()))?;
            let joint = &joints[j];
            if joint.kind == JointKind::Fixed {
                return Err(InputError::FixedJoint(name.clone()));
            }
            if given[j] {
                return Err(InputError::Duplicate(name.clone()));
            }
            if !value.is_finite() {
                return Err(InputError::NonFinite {
                    joint: name.clone(),
                    value,
                });
            }
            given[j] = true;
            // A mimic joint's reported value is ignored: it follows its source.
            if joint.mimic.is_some() {
                continue;
            }
            let mut v = value;
            if let Some((lo, hi)) = joint.limits {
                let tol = self.cfg.limit_tolerance;
                if v < lo - tol || v > hi + tol {
                    match self.cfg.limit_policy {
                        LimitPolicy::Reject => {
                            return Err(InputError::OutOfLimits {
                                joint: name.clone(),
                                value: v,
                                lower: lo,
                                upper: hi,
                            });
                        }
                        LimitPolicy::Clamp => {
                            let c = v.clamp(lo, hi);
                            clamped.push((name.clone(), v, c));
                            v = c;
                        }
                    }
                }
            }
            q[j] = v;
        }
        // Mimic joints are known when their (ultimate) source is.
        let mut known = given.clone();
        for (j, joint) in joints.iter().enumerate() {
            if joint.mimic.is_some() {
                known[j] = false;
            }
        }
        self.model.resolve_mimics(&mut q);
        loop {
            let mut changed = false;
            for (j, joint) in joints.iter().enumerate() {
                if let Some(m) = joint.mimic
                    && known[m.source]
                    && !known[j]
                {
                    known[j] = true;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        let missing: Vec<&str> = self
            .camera
            .joints()
            .iter()
            .filter(|&&j| joints[j].kind != JointKind::Fixed && !known[j])
            .map(|&j| {
                // Name the joint the user must send: a mimic's ultimate source.
                let mut s = j;
                while let Some(m) = joints[s].mimic {
                    s = m.source;
                }
                joints[s].name.as_str()
            })
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect();
        if !missing.is_empty() {
            return Err(InputError::Missing(missing.join(", ")));
        }
        let links = self.model.links();
        let moving = joints
            .iter()
            .enumerate()
            .filter(|(j, joint)| joint.kind != JointKind::Fixed && known[*j])
            .map(|(j, joint)| JointTransform {
                parent: links[joint.parent].clone(),
                child: links[joint.child].clone(),
                transform: joint.transform(q[j]),
            })
            .collect();
        let camera_pose = self.camera.pose(&q);
        self.previous_stamp = Some(stamp_ns);
        Ok(Update {
            moving,
            camera_pose,
            clamped,
        })
    }
}
