//! Smooth joint-space motion of the endoscope arm: waypoints joined by minimum-jerk
//! segments (insertion/retraction, pans, rolls, near-stationary stretches, a revisit of an
//! earlier view), always within the URDF limits and keeping the tissue 35–130 mm in front
//! of the camera.

use metriscope_robot::{Chain, RobotModel};
use nalgebra::{Point3, Vector3};

use crate::rng::SimRng;
use crate::surface::HeightField;

/// Joint order of the trajectory: yaw, pitch, insertion, roll.
pub const JOINTS: [&str; 4] = ["yaw", "pitch", "insertion", "roll"];

/// What a segment does (for logs and tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Move {
    Start,
    Pan,
    Insert,
    Roll,
    Still,
    Revisit,
}

#[derive(Debug, Clone)]
pub struct Waypoint {
    pub t: f64,
    pub q: [f64; 4],
    pub kind: Move,
}

/// A joint trajectory over time (seconds from the start).
#[derive(Debug, Clone)]
pub struct Trajectory {
    pub waypoints: Vec<Waypoint>,
}

/// Maps trajectory joints to the model and evaluates the camera pose.
#[derive(Debug, Clone)]
pub struct ArmView {
    pub model: RobotModel,
    pub chain: Chain,
    index: [usize; 4],
    limits: [(f64, f64); 4],
}

impl ArmView {
    pub fn new(
        model: RobotModel,
        base: &str,
        camera: &str,
    ) -> Result<Self, metriscope_robot::ModelError> {
        let chain = model.chain(base, camera)?;
        let mut index = [0; 4];
        let mut limits = [(0.0, 0.0); 4];
        for (k, name) in JOINTS.iter().enumerate() {
            let j = model
                .joint(name)
                .ok_or_else(|| metriscope_robot::ModelError::UnknownFrame((*name).to_owned()))?;
            index[k] = j;
            limits[k] = model.joints()[j].limits.unwrap_or((-3.0, 3.0));
        }
        Ok(Self {
            model,
            chain,
            index,
            limits,
        })
    }

    pub fn limits(&self) -> [(f64, f64); 4] {
        self.limits
    }

    /// Camera optical frame in the base frame.
    pub fn camera_pose(&self, q: &[f64; 4]) -> nalgebra::Isometry3<f64> {
        let mut all = vec![0.0; self.model.joints().len()];
        for k in 0..4 {
            all[self.index[k]] = q[k];
        }
        self.model.resolve_mimics(&mut all);
        self.chain.pose(&all)
    }

    /// Distance along the optical axis to the tissue, if it is seen.
    pub fn centre_depth(&self, q: &[f64; 4], field: &HeightField) -> Option<f64> {
        let pose = self.camera_pose(q);
        let o: Point3<f64> = pose * Point3::origin();
        let d: Vector3<f64> = pose.rotation * Vector3::z();
        field.ray_hit(&o, &d, 0.4)
    }
}

fn min_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

impl Trajectory {
    /// Joint values at time `t` (clamped to the trajectory's span).
    pub fn at(&self, t: f64) -> [f64; 4] {
        let w = &self.waypoints;
        if t <= w[0].t {
            return w[0].q;
        }
        for pair in w.windows(2) {
            let (a, b) = (&pair[0], &pair[1]);
            if t <= b.t {
                let s = min_jerk((t - a.t) / (b.t - a.t));
                let mut q = [0.0; 4];
                for k in 0..4 {
                    q[k] = a.q[k] + (b.q[k] - a.q[k]) * s;
                }
                return q;
            }
        }
        w[w.len() - 1].q
    }

    pub fn duration(&self) -> f64 {
        self.waypoints.last().map_or(0.0, |w| w.t)
    }

    /// A random trajectory of at least `duration` seconds.
    pub fn random(arm: &ArmView, field: &HeightField, duration: f64, rng: &mut SimRng) -> Self {
        let lim = arm.limits();
        let clamp = |q: [f64; 4]| {
            let mut out = q;
            for k in 0..4 {
                // Stay a little inside the limits.
                let (lo, hi) = lim[k];
                let pad = (hi - lo) * 0.02;
                out[k] = q[k].clamp(lo + pad, hi - pad);
            }
            out
        };
        // Adjust insertion so the tissue is at a comfortable distance; None if unseen.
        let fit = |q: [f64; 4], want: f64| -> Option<[f64; 4]> {
            let mut q = clamp(q);
            for _ in 0..8 {
                let d = arm.centre_depth(&q, field)?;
                if (d - want).abs() < 2e-3 {
                    break;
                }
                q[2] += d - want;
                q = clamp(q);
            }
            let d = arm.centre_depth(&q, field)?;
            (0.035..=0.13).contains(&d).then_some(q)
        };
        let mut start = None;
        for _ in 0..200 {
            let q = [
                rng.uniform(-0.15, 0.15),
                rng.uniform(-0.1, 0.2),
                0.1,
                rng.uniform(-0.4, 0.4),
            ];
            if let Some(q) = fit(q, rng.uniform(0.06, 0.09)) {
                start = Some(q);
                break;
            }
        }
        let q0 = start.unwrap_or([0.0, 0.05, 0.1, 0.0]);
        // The video starts part-way into a first pan, so even a short sequence moves.
        let mut waypoints = vec![Waypoint {
            t: -0.6,
            q: q0,
            kind: Move::Start,
        }];
        while waypoints.last().map_or(0.0, |w| w.t) < duration {
            let last = waypoints[waypoints.len() - 1].clone();
            let roll_dice = rng.uniform(0.0, 1.0);
            let can_revisit = waypoints.len() >= 4;
            // The first segments cover every kind of motion once (a pan first, so even a
            // short sequence moves; the revisit after five); then they are random.
            let scripted = [
                Move::Pan,
                Move::Insert,
                Move::Roll,
                Move::Still,
                Move::Pan,
                Move::Revisit,
            ];
            let kind = match scripted.get(waypoints.len() - 1) {
                Some(&k) => k,
                None if can_revisit && roll_dice < 0.1 => Move::Revisit,
                None if roll_dice < 0.45 => Move::Pan,
                None if roll_dice < 0.65 => Move::Insert,
                None if roll_dice < 0.82 => Move::Roll,
                None => Move::Still,
            };
            let span = match kind {
                Move::Revisit => rng.uniform(1.5, 2.5),
                Move::Pan => rng.uniform(1.2, 2.5),
                Move::Insert | Move::Roll => rng.uniform(1.0, 2.0),
                Move::Still | Move::Start => rng.uniform(0.8, 1.5),
            };
            let mut next = None;
            for _ in 0..50 {
                let mut q = last.q;
                let candidate = match kind {
                    Move::Pan => {
                        q[0] += rng.uniform(-0.12, 0.12);
                        q[1] += rng.uniform(-0.1, 0.1);
                        let d = arm.centre_depth(&q, field).unwrap_or(0.08);
                        fit(q, d.clamp(0.045, 0.11))
                    }
                    Move::Insert => {
                        let d = arm.centre_depth(&q, field).unwrap_or(0.08);
                        let target = (d + rng.uniform(-0.03, 0.03)).clamp(0.04, 0.12);
                        fit(q, target)
                    }
                    Move::Roll => {
                        q[3] += rng.uniform(0.2, 0.5) * if rng.chance(0.5) { 1.0 } else { -1.0 };
                        let d = arm.centre_depth(&q, field).unwrap_or(0.08);
                        fit(q, d.clamp(0.045, 0.11))
                    }
                    Move::Still => {
                        for v in q.iter_mut() {
                            *v += rng.normal() * 2e-4;
                        }
                        Some(clamp(q))
                    }
                    Move::Revisit => {
                        let i = 1 + rng.index(waypoints.len() - 2);
                        Some(waypoints[i].q)
                    }
                    Move::Start => None,
                };
                if candidate.is_some() {
                    next = candidate;
                    break;
                }
            }
            let q = next.unwrap_or(last.q);
            // Slow enough for an endoscope: a minimum-jerk segment peaks at 1.875·Δ/T.
            const MAX_SPEED: [f64; 4] = [0.35, 0.35, 0.03, 0.5];
            let span = (0..4).fold(span, |s, k| {
                s.max(1.875 * (q[k] - last.q[k]).abs() / MAX_SPEED[k])
            });
            waypoints.push(Waypoint {
                t: last.t + span,
                q,
                kind,
            });
        }
        Self { waypoints }
    }
}
