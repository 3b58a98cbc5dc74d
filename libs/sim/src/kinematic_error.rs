//! What is wrong with a real arm's kinematics, so that scale recovery is tested against it.
//!
//! A real endoscope arm reports joint values with per-sample jitter (encoder quantisation,
//! cable stretch, vibration), a slow drift (temperature, cable creep), late (bus and
//! filtering latency, 10–40 ms on a dVRK), sometimes not at all or twice (a dropped or
//! repeated bus sample); and its hand-eye calibration — the camera's pose on the scope —
//! is off by a fraction of a degree and a millimetre. Each of these is drawn per seed from
//! a range of [`KinematicErrorModel`]; the realised values ([`KinematicError`]) are part
//! of the ground truth (the CLI writes them to `/ground_truth/kinematic_error`).
//!
//! The joint-space figures correspond at the camera, about 0.11 m from the remote centre
//! of motion at mid insertion, to: jitter 0.1–0.3 mm per axis; drift 0.5–1.5 mm over 8 s
//! (the three joints' drifts together, each 1/√3 of it); the hand-eye error as stated (it
//! is applied to the camera directly).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::rng::SimRng;

/// A closed range one value is drawn from per seed (`lo == hi`: that value).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub lo: f64,
    pub hi: f64,
}

impl Range {
    pub const fn new(lo: f64, hi: f64) -> Self {
        Self { lo, hi }
    }

    pub const fn fixed(v: f64) -> Self {
        Self { lo: v, hi: v }
    }

    /// The point a fraction `f` (0 = lo, 1 = hi) into the range.
    pub fn at(&self, f: f64) -> f64 {
        self.lo + (self.hi - self.lo) * f
    }

    fn draw(&self, rng: &mut SimRng) -> f64 {
        if self.hi > self.lo {
            rng.uniform(self.lo, self.hi)
        } else {
            self.lo
        }
    }

    fn valid(&self, max: f64) -> bool {
        self.lo.is_finite()
            && self.hi.is_finite()
            && 0.0 <= self.lo
            && self.lo <= self.hi
            && self.hi <= max
    }
}

/// Ranges of the kinematic error, one value per field drawn per seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicErrorModel {
    /// White jitter σ of each reported sample: revolute joints (rad).
    pub jitter_rad: Range,
    /// ... and the insertion joint (m).
    pub jitter_m: Range,
    /// Drift rate of each joint's reading (a ramp from 0 at the first sample, random sign
    /// per joint): revolute (rad/s) and insertion (m/s).
    pub drift_rad_per_s: Range,
    pub drift_m_per_s: Range,
    /// Hand-eye error: the true optical frame is the model's times a fixed error of this
    /// rotation angle (rad, random axis) and translation (m, random direction).
    pub hand_eye_rad: Range,
    pub hand_eye_m: Range,
    /// The joint values stamped t were measured at t − latency (s).
    pub latency_s: Range,
    /// Probability that a sample is not published, and that it repeats the previous
    /// sample's values under its own stamp.
    pub drop_rate: Range,
    pub repeat_rate: Range,
}

impl KinematicErrorModel {
    /// A real arm's (the default): jitter 0.1–0.3 mm, drift 0.5–1.5 mm over 8 s, hand-eye
    /// 0.2–0.6° and 0.4–1.2 mm, latency 0–50 ms, up to 3 % dropped and 3 % repeated samples.
    pub const REALISTIC: Self = Self {
        jitter_rad: Range::new(1e-3, 3e-3),
        jitter_m: Range::new(1e-4, 3e-4),
        drift_rad_per_s: Range::new(3.3e-4, 9.8e-4),
        drift_m_per_s: Range::new(3.6e-5, 1.1e-4),
        hand_eye_rad: Range::new(
            0.2f64 * std::f64::consts::PI / 180.0,
            0.6 * std::f64::consts::PI / 180.0,
        ),
        hand_eye_m: Range::new(4e-4, 1.2e-3),
        latency_s: Range::new(0.0, 0.05),
        drop_rate: Range::new(0.0, 0.03),
        repeat_rate: Range::new(0.0, 0.03),
    };

    /// Encoder noise and 10 ms latency only (the simulator's model before the realistic
    /// one; the shipped bags use it).
    pub const ENCODER: Self = Self {
        jitter_rad: Range::fixed(1e-4),
        jitter_m: Range::fixed(2e-5),
        drift_rad_per_s: Range::fixed(0.0),
        drift_m_per_s: Range::fixed(0.0),
        hand_eye_rad: Range::fixed(0.0),
        hand_eye_m: Range::fixed(0.0),
        latency_s: Range::fixed(0.01),
        drop_rate: Range::fixed(0.0),
        repeat_rate: Range::fixed(0.0),
    };

    /// Exact kinematics, no latency.
    pub const NONE: Self = Self {
        jitter_rad: Range::fixed(0.0),
        jitter_m: Range::fixed(0.0),
        drift_rad_per_s: Range::fixed(0.0),
        drift_m_per_s: Range::fixed(0.0),
        hand_eye_rad: Range::fixed(0.0),
        hand_eye_m: Range::fixed(0.0),
        latency_s: Range::fixed(0.0),
        drop_rate: Range::fixed(0.0),
        repeat_rate: Range::fixed(0.0),
    };

    /// Named models, for the CLI.
    pub fn named(name: &str) -> Result<Self, String> {
        match name {
            "realistic" => Ok(Self::REALISTIC),
            "encoder" => Ok(Self::ENCODER),
            "none" => Ok(Self::NONE),
            other => Err(format!(
                "unknown kinematic error model `{other}` (known: realistic, encoder, none)"
            )),
        }
    }

    /// Every range fixed at the fraction `f` into it (0 = each range's low end, 1 = its
    /// high end): one point of the error range, for sweeps. Directions and signs are still
    /// drawn per seed.
    pub fn at_level(&self, f: f64) -> Self {
        let p = |r: Range| Range::fixed(r.at(f));
        Self {
            jitter_rad: p(self.jitter_rad),
            jitter_m: p(self.jitter_m),
            drift_rad_per_s: p(self.drift_rad_per_s),
            drift_m_per_s: p(self.drift_m_per_s),
            hand_eye_rad: p(self.hand_eye_rad),
            hand_eye_m: p(self.hand_eye_m),
            latency_s: p(self.latency_s),
            drop_rate: p(self.drop_rate),
            repeat_rate: p(self.repeat_rate),
        }
    }

    /// The first field outside its physical bounds, named.
    pub fn validate(&self) -> Result<(), String> {
        let fields = [
            ("jitter_rad", self.jitter_rad, 0.1),
            ("jitter_m", self.jitter_m, 0.01),
            ("drift_rad_per_s", self.drift_rad_per_s, 0.1),
            ("drift_m_per_s", self.drift_m_per_s, 0.01),
            ("hand_eye_rad", self.hand_eye_rad, 0.5),
            ("hand_eye_m", self.hand_eye_m, 0.05),
            ("latency_s", self.latency_s, 1.0),
            ("drop_rate", self.drop_rate, 0.5),
            ("repeat_rate", self.repeat_rate, 0.5),
        ];
        for (name, r, max) in fields {
            if !r.valid(max) {
                return Err(format!(
                    "kinematic error {name} range [{}, {}] must satisfy 0 ≤ lo ≤ hi ≤ {max}",
                    r.lo, r.hi
                ));
            }
        }
        Ok(())
    }

    /// This seed's realisation.
    pub fn draw(&self, rng: &mut SimRng) -> KinematicError {
        let jitter = (self.jitter_rad.draw(rng), self.jitter_m.draw(rng));
        let (rev, pri) = (self.drift_rad_per_s.draw(rng), self.drift_m_per_s.draw(rng));
        let mut sign = || if rng.chance(0.5) { 1.0 } else { -1.0 };
        let drift_per_s = [rev * sign(), rev * sign(), pri * sign(), rev * sign()];
        let angle = self.hand_eye_rad.draw(rng);
        let shift = self.hand_eye_m.draw(rng);
        let axis = random_direction(rng);
        let dir = random_direction(rng);
        let hand_eye = Isometry3::from_parts(
            Translation3::from(dir * shift),
            UnitQuaternion::from_scaled_axis(axis * angle),
        );
        KinematicError {
            jitter,
            drift_per_s,
            hand_eye,
            latency_s: self.latency_s.draw(rng),
            drop_rate: self.drop_rate.draw(rng),
            repeat_rate: self.repeat_rate.draw(rng),
        }
    }
}

impl Default for KinematicErrorModel {
    fn default() -> Self {
        Self::REALISTIC
    }
}

fn random_direction(rng: &mut SimRng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        let n = v.norm();
        if n > 1e-6 {
            return v / n;
        }
    }
}

/// One sequence's kinematic error (ground truth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicError {
    /// Jitter σ: revolute (rad), insertion (m).
    pub jitter: (f64, f64),
    /// Drift rate of each joint (yaw, pitch, insertion, roll): rad/s or m/s.
    pub drift_per_s: [f64; 4],
    /// The true optical frame in the model's optical frame.
    pub hand_eye: Isometry3<f64>,
    pub latency_s: f64,
    pub drop_rate: f64,
    pub repeat_rate: f64,
}

impl KinematicError {
    /// A YAML record of these values (what `/ground_truth/kinematic_error` carries).
    pub fn to_yaml(&self) -> String {
        let t = self.hand_eye.translation.vector;
        let r = self.hand_eye.rotation.scaled_axis();
        format!(
            "jitter_rad: {:e}\njitter_m: {:e}\ndrift_per_s: [{:e}, {:e}, {:e}, {:e}]  # yaw, pitch (rad/s), insertion (m/s), roll (rad/s)\n\
             hand_eye_translation_m: [{:e}, {:e}, {:e}]  # true optical frame in the model's\n\
             hand_eye_rotation_vector_rad: [{:e}, {:e}, {:e}]\nlatency_s: {:e}\ndrop_rate: {:e}\nrepeat_rate: {:e}\n",
            self.jitter.0,
            self.jitter.1,
            self.drift_per_s[0],
            self.drift_per_s[1],
            self.drift_per_s[2],
            self.drift_per_s[3],
            t.x,
            t.y,
            t.z,
            r.x,
            r.y,
            r.z,
            self.latency_s,
            self.drop_rate,
            self.repeat_rate
        )
    }
}
