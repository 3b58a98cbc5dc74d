//! A URDF compiled once into index-based joints with precomputed origins, so that a pose
//! query is a handful of isometry products.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

/// Why a URDF cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("cannot read URDF {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("URDF does not parse: {0}")]
    Parse(String),
    #[error(
        "joint `{joint}` is of type {kind}, which is not supported (supported: revolute, continuous, prismatic, fixed)"
    )]
    UnsupportedJoint { joint: String, kind: String },
    #[error("joint `{joint}` names {role} link `{link}`, which the URDF does not define")]
    UnknownLink {
        joint: String,
        role: &'static str,
        link: String,
    },
    #[error(
        "link `{link}` is the child of two joints (`{first}` and `{second}`); a URDF is a tree"
    )]
    TwoParents {
        link: String,
        first: String,
        second: String,
    },
    #[error("the URDF must have exactly one root link, found {0:?}")]
    Roots(Vec<String>),
    #[error("joint names are not unique: `{0}`")]
    DuplicateJoint(String),
    #[error("link names are not unique: `{0}`")]
    DuplicateLink(String),
    #[error("joint `{joint}` has a zero or non-finite axis {axis:?}")]
    BadAxis { joint: String, axis: [f64; 3] },
    #[error("joint `{joint}` has limits [{lower}, {upper}], an empty or non-finite range")]
    BadLimits {
        joint: String,
        lower: f64,
        upper: f64,
    },
    #[error("joint `{joint}` mimics `{source_joint}`, {reason}")]
    Mimic {
        joint: String,
        source_joint: String,
        reason: &'static str,
    },
    #[error("joint `{joint}` has a non-finite origin")]
    BadOrigin { joint: String },
    #[error("no link named `{0}` in the URDF")]
    UnknownFrame(String),
}

/// How a joint moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
}

/// `q(joint) = multiplier · q(source) + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mimic {
    pub source: usize,
    pub multiplier: f64,
    pub offset: f64,
}

/// A compiled joint.
#[derive(Debug, Clone)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    pub parent: usize,
    pub child: usize,
    /// Pose of the joint frame in the parent link (the URDF `<origin>`).
    pub origin: Isometry3<f64>,
    pub axis: Unit<Vector3<f64>>,
    /// `[lower, upper]` for revolute and prismatic joints.
    pub limits: Option<(f64, f64)>,
    pub mimic: Option<Mimic>,
}

impl Joint {
    /// Pose of the child link in the parent link at position `q`.
    #[inline]
    pub fn transform(&self, q: f64) -> Isometry3<f64> {
        match self.kind {
            JointKind::Fixed => self.origin,
            JointKind::Revolute | JointKind::Continuous => {
                self.origin * UnitQuaternion::from_axis_angle(&self.axis, q)
            }
            JointKind::Prismatic => self.origin * Translation3::from(self.axis.into_inner() * q),
        }
    }

    /// True for joints whose value comes from a joint state (not fixed, not mimic).
    pub fn is_actuated(&self) -> bool {
        self.kind != JointKind::Fixed && self.mimic.is_none()
    }
}

/// A robot model: links, joints, the tree between them.
#[derive(Debug, Clone)]
pub struct RobotModel {
    pub name: String,
    links: Vec<String>,
    link_index: HashMap<String, usize>,
    joints: Vec<Joint>,
    joint_index: HashMap<String, usize>,
    /// The joint whose child each link is (None for the root).
    parent_joint: Vec<Option<usize>>,
    /// Joints in an order where every mimic source precedes its mimics.
    mimic_order: Vec<usize>,
    root: usize,
}

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let r = UnitQuaternion::from_euler_angles(p.rpy[0], p.rpy[1], p.rpy[2]);
    Isometry3::from_parts(Translation3::new(p.xyz[0], p.xyz[1], p.xyz[2]), r)
}

impl RobotModel {
    /// Reads and compiles a URDF file.
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Self, ModelError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::Read {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_urdf_str(&text)
    }

    /// Compiles a URDF document.
    pub fn from_urdf_str(text: &str) -> Result<Self, ModelError> {
        let robot =
            urdf_rs::read_from_string(text).map_err(|e| ModelError::Parse(e.to_string()))?;
        let mut link_index = HashMap::new();
        let mut links = Vec::new();
        for l in &robot.links {
            if link_index.insert(l.name.clone(), links.len()).is_some() {
                return Err(ModelError::DuplicateLink(l.name.clone()));
            }
            links.push(l.name.clone());
        }
        let mut joint_index = HashMap::new();
        let mut joints = Vec::new();
        let mut parent_joint: Vec<Option<usize>> = vec![None; links.len()];
        for j in &robot.joints {
            let kind = match &j.joint_type {
                urdf_rs::JointType::Revolute => JointKind::Revolute,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                other => {
                    return Err(ModelError::UnsupportedJoint {
                        joint: j.name.clone(),
                        kind: format!("{other:?}").to_lowercase(),
                    });
                }
            };
            let link = |name: &str, role| {
                link_index
                    .get(name)
                    .copied()
                    .ok_or_else(|| ModelError::UnknownLink {
                        joint: j.name.clone(),
                        role,
                        link: name.to_owned(),
                    })
            };
            let parent = link(&j.parent.link, "parent")?;
            let child = link(&j.child.link, "child")?;
            let origin = pose(&j.origin);
            if !(origin.translation.vector.iter().all(|v| v.is_finite())
                && origin.rotation.coords.iter().all(|v| v.is_finite()))
            {
                return Err(ModelError::BadOrigin {
                    joint: j.name.clone(),
                });
            }
            let raw = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
            let axis = if kind == JointKind::Fixed {
                Vector3::x_axis()
            } else {
                Unit::try_new(raw, 1e-12)
                    .filter(|a| a.iter().all(|v| v.is_finite()))
                    .ok_or_else(|| ModelError::BadAxis {
                        joint: j.name.clone(),
                        axis: *j.axis.xyz,
                    })?
            };
            let limits = match kind {
                JointKind::Revolute | JointKind::Prismatic => {
                    let (lo, hi) = (j.limit.lower, j.limit.upper);
                    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                        return Err(ModelError::BadLimits {
                            joint: j.name.clone(),
                            lower: lo,
                            upper: hi,
                        });
                    }
                    Some((lo, hi))
                }
                _ => None,
            };
            let idx = joints.len();
            if joint_index.insert(j.name.clone(), idx).is_some() {
                return Err(ModelError::DuplicateJoint(j.name.clone()));
            }
            if let Some(first) = parent_joint[child] {
                return Err(ModelError::TwoParents {
                    link: links[child].clone(),
                    first: robot.joints[first].name.clone(),
                    second: j.name.clone(),
                });
            }
            parent_joint[child] = Some(idx);
            joints.push(Joint {
                name: j.name.clone(),
                kind,
                parent,
                child,
                origin,
                axis,
                limits,
                mimic: None,
            });
        }
        // Mimics, once every joint is known.
        for j in &robot.joints {
            let Some(m) = &j.mimic else { continue };
            let idx = joint_index[&j.name];
            let err = |reason| ModelError::Mimic {
                joint: j.name.clone(),
                source_joint: m.joint.clone(),
                reason,
            };
            let source = *joint_index
                .get(&m.joint)
                .ok_or_else(|| err("which does not exist"))?;
            if joints[source].kind == JointKind::Fixed {
                return Err(err("which is fixed"));
            }
            if joints[idx].kind == JointKind::Fixed {
                return Err(err("but is itself fixed"));
            }
            let multiplier = m.multiplier.unwrap_or(1.0);
            let offset = m.offset.unwrap_or(0.0);
            if !(multiplier.is_finite() && offset.is_finite()) {
                return Err(err("with a non-finite multiplier or offset"));
            }
            joints[idx].mimic = Some(Mimic {
                source,
                multiplier,
                offset,
            });
        }
        // Order for mimic resolution (a mimic of a mimic follows its source); cycles fail.
        let mut mimic_order = Vec::new();
        let mut done = vec![false; joints.len()];
        for start in 0..joints.len() {
            let mut path = Vec::new();
            let mut on_path = HashSet::new();
            let mut j = start;
            while !done[j] {
                if !on_path.insert(j) {
                    return Err(ModelError::Mimic {
                        joint: joints[j].name.clone(),
                        source_joint: joints[joints[j].mimic.map_or(j, |m| m.source)].name.clone(),
                        reason: "and the mimic relations form a cycle",
                    });
                }
                path.push(j);
                match joints[j].mimic {
                    Some(m) => j = m.source,
                    None => break,
                }
            }
            for &p in path.iter().rev() {
                if !done[p] {
                    done[p] = true;
                    mimic_order.push(p);
                }
            }
        }
        let roots: Vec<usize> = (0..links.len())
            .filter(|&l| parent_joint[l].is_none())
            .collect();
        if roots.len() != 1 {
            return Err(ModelError::Roots(
                roots.iter().map(|&r| links[r].clone()).collect(),
            ));
        }
        // One root and one parent per link: a cycle would leave a link unreachable from it.
        let model = Self {
            name: robot.name.clone(),
            links,
            link_index,
            joints,
            joint_index,
            parent_joint,
            mimic_order,
            root: roots[0],
        };
        for l in 0..model.links.len() {
            let mut seen = 0;
            let mut cur = l;
            while let Some(j) = model.parent_joint[cur] {
                cur = model.joints[j].parent;
                seen += 1;
                if seen > model.links.len() {
                    return Err(ModelError::Roots(vec![]));
                }
            }
        }
        Ok(model)
    }

    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    pub fn joint(&self, name: &str) -> Option<usize> {
        self.joint_index.get(name).copied()
    }

    pub fn links(&self) -> &[String] {
        &self.links
    }

    pub fn link(&self, name: &str) -> Option<usize> {
        self.link_index.get(name).copied()
    }

    pub fn root_link(&self) -> &str {
        &self.links[self.root]
    }

    /// Actuated joints (not fixed, not mimic), in URDF order.
    pub fn actuated(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.joints.len()).filter(|&j| self.joints[j].is_actuated())
    }

    /// Fills the mimic joints of `q` (one value per joint, by index) from their sources.
    pub fn resolve_mimics(&self, q: &mut [f64]) {
        for &j in &self.mimic_order {
            if let Some(m) = self.joints[j].mimic {
                q[j] = m.multiplier * q[m.source] + m.offset;
            }
        }
    }

    /// Joints from the root to `link`, root first.
    fn path_from_root(&self, link: usize) -> Vec<usize> {
        let mut path = Vec::new();
        let mut cur = link;
        while let Some(j) = self.parent_joint[cur] {
            path.push(j);
            cur = self.joints[j].parent;
        }
        path.reverse();
        path
    }

    /// A compiled query for the pose of link `target` expressed in link `reference`.
    pub fn chain(&self, reference: &str, target: &str) -> Result<Chain, ModelError> {
        let r = self
            .link(reference)
            .ok_or_else(|| ModelError::UnknownFrame(reference.to_owned()))?;
        let t = self
            .link(target)
            .ok_or_else(|| ModelError::UnknownFrame(target.to_owned()))?;
        let pr = self.path_from_root(r);
        let pt = self.path_from_root(t);
        let common = pr.iter().zip(&pt).take_while(|(a, b)| a == b).count();
        let up: Vec<usize> = pr[common..].iter().rev().copied().collect();
        let down: Vec<usize> = pt[common..].to_vec();
        let steps = up
            .iter()
            .map(|&j| (j, true))
            .chain(down.iter().map(|&j| (j, false)))
            .map(|(j, inverse)| Step {
                joint: j,
                inverse,
                kind: self.joints[j].kind,
                origin: self.joints[j].origin,
                axis: self.joints[j].axis,
            })
            .collect();
        let mut needs: Vec<usize> = up.iter().chain(&down).copied().collect();
        needs.sort_unstable();
        needs.dedup();
        Ok(Chain {
            steps,
            joints: needs,
        })
    }

    /// Pose of link `target` in link `reference` for joint values `q` (one per joint, mimics
    /// already resolved).
    pub fn pose(
        &self,
        reference: &str,
        target: &str,
        q: &[f64],
    ) -> Result<Isometry3<f64>, ModelError> {
        Ok(self.chain(reference, target)?.pose(q))
    }
}

#[derive(Debug, Clone)]
struct Step {
    joint: usize,
    inverse: bool,
    kind: JointKind,
    origin: Isometry3<f64>,
    axis: Unit<Vector3<f64>>,
}

/// The joints between two links, compiled for repeated evaluation.
#[derive(Debug, Clone)]
pub struct Chain {
    steps: Vec<Step>,
    joints: Vec<usize>,
}

impl Chain {
    /// Joint indices whose values this chain reads.
    pub fn joints(&self) -> &[usize] {
        &self.joints
    }

    /// The pose for joint values `q` (indexed by joint, mimics resolved).
    #[inline]
    pub fn pose(&self, q: &[f64]) -> Isometry3<f64> {
        let mut out = Isometry3::identity();
        for s in &self.steps {
            let t = match s.kind {
                JointKind::Fixed => s.origin,
                JointKind::Revolute | JointKind::Continuous => {
                    s.origin * UnitQuaternion::from_axis_angle(&s.axis, q[s.joint])
                }
                JointKind::Prismatic => {
                    s.origin * Translation3::from(s.axis.into_inner() * q[s.joint])
                }
            };
            out = if s.inverse {
                out * t.inverse()
            } else {
                out * t
            };
        }
        out
    }
}
