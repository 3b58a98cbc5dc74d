//! DDSO (paper §II.C): the metric scale of relative depth from robot kinematics. For each
//! tracked frame, the kinematic camera motion between its image stamp and that of an
//! earlier frame (interpolated in the kinematic pose stream — translation linearly,
//! rotation by slerp — shifted by the time offset between kinematics and video) is compared with the tracked motion over the same
//! frames, and the scale is filtered over a sliding window of N such pairs.
//!
//! The paper takes each pair's ratio of norms `r_i = ‖ᴿt‖ / ‖ᴵt‖` and averages them (its
//! eq. 10 writes `exp(mean(log10 r))`, which mixes bases). Under real kinematic error
//! that estimate is biased: zero-mean jitter n on ᴿt inflates its norm
//! (E‖a + n‖² = ‖a‖² + E‖n‖²), and choosing pairs by their noisy kinematic norm (≥ 1 mm)
//! keeps the pairs whose noise happened to lengthen them. Here instead:
//!
//! - **Pairs never chosen by the kinematics.** By default each frame is paired with the
//!   frame `baseline_frames` (10) earlier. For network depth ([`DdsoConfig::network_depth`])
//!   with the latest earlier frame whose *tracked* translation, at the current scale
//!   estimate, is at least `min_translation_m` (3 mm; at most `max_span` frames back):
//!   short pairs keep a network's drifting depth unit out, at the price of more jitter.
//!   Either way the kinematic motion never chooses a pair, so its noise does not select
//!   itself in.
//! - **Noise-corrected energy ratio**: s² = Σ(‖ᴿt‖² − ν) / Σ‖ᴵt‖² over the window, where ν
//!   is each pair's expected squared kinematic noise, E‖n‖², measured from the kinematic
//!   stream itself (the spread of second differences of its 100 Hz positions, which a
//!   smooth motion leaves at noise level; [`PoseHistory::jitter_variance`]). Subtracting
//!   it makes the numerator unbiased under zero-mean jitter of any size. Norms, not
//!   vectors: the tracked translation's *direction* follows the depth's relief errors.
//!   (`Estimator::Regression`, Σ ᴿt·ᴵt / Σ‖ᴵt‖², which no jitter biases either, did no
//!   better on our tuning seeds: 2.1 % against 2.0 % at worst with true depth in windows
//!   of 40, the same with network depth.)
//! - **The rotation from the kinematics** ([`DdsoConfig::rotation_correction`], on for
//!   network depth with the roll gate below: ADR 0014, 0015). Through a narrow endoscope
//!   a sideways translation and a small turn move the image almost alike; what tells them
//!   apart is parallax, the near pixels moving more than the far ones. A tracker on a network's depth therefore reads its
//!   sideways translation from the depth's *relief*: with the relief at a log-log slope s
//!   (a network on a style it was not trained on), the tracked sideways translation comes
//!   out 1/s too long, the tracked rotation absorbs the difference, and the scale reads
//!   about s × the true one. On three tuning scenes with the true depth's relief set to
//!   0.7 the scale read −15 … −18 %, set to 1.3 +20 … +31 %. The kinematics measure the
//!   rotation directly: replacing the tracked rotation by theirs and moving the difference
//!   δω into the translation at the lever of the frame's median depth m, ᴵt + m · (δω × ẑ)
//!   (the translation that moves the image centre as the tracked motion does, with the
//!   kinematic rotation), reads the translation from the image's overall motion instead:
//!   −7.9 … +4.6 % on the same scenes and reliefs. It needs each frame's median depth
//!   ([`DepthMedians`]). Alone it cannot repair a track whose rotation is wrong for other
//!   reasons (a failing track: two scenes much worse, ADR 0014), hence the gate.
//! - **The roll gate** ([`DdsoConfig::max_roll_disagreement_rad`], 10 mrad for network
//!   depth). The tracker reads its roll, the turn about the optical axis, from the image
//!   alone: no depth unit or relief enters it. A hand-eye error ε moves the kinematic roll
//!   of a pair turning by ω by about ε·ω (under 1 mrad for 7 mrad and 0.1 rad). So a pair
//!   whose tracked roll disagrees with the kinematic one by tens of mrad comes from a
//!   failed track, and is left out of the fit; on working tracks it is mostly under
//!   5 mrad.
//! - **Outliers** (tracking failures): pairs whose ‖ᴿt‖ − s‖ᴵt‖ is further than
//!   `outlier_sigmas` robust σ from 0 are dropped and the ratio recomputed.
//! - **Validity**: an estimate is valid with at least `min_pairs` pairs in its window and a
//!   relative standard error of at most `max_rel_se`. A pair *moves* when its tracked
//!   translation at the window's scale is at least `min_translation_m`; while the scope is
//!   still, the last valid estimate is held.

use std::collections::{BTreeMap, VecDeque};

pub mod kinematic_stereo;
pub mod stereo_chain;
pub mod stream;
pub use stream::{OfflineStream, OffsetOutcome, OffsetSearch, OffsetSource, OnlineStream};

use nalgebra::{Isometry3, Translation3, Vector3};

/// A stamped pose (camera in some fixed frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StampedPose {
    pub stamp_ns: i64,
    pub pose: Isometry3<f64>,
}

/// Why an input was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DdsoError {
    #[error("pose stamped {stamp} ns is not after the previous one ({previous} ns)")]
    OutOfOrder { stamp: i64, previous: i64 },
    #[error("pose stamped {0} ns is not finite")]
    NonFinite(i64),
    #[error("{0}")]
    Config(String),
    #[error(
        "the depth stamped {stamp} ns has no usable median ({median}): no finite positive pixel"
    )]
    NoDepthMedian { stamp: i64, median: f64 },
}

/// The median of each tracked frame's depth, in the depth's own unit (the unit of the
/// tracked translation), by image stamp: the lever of [`DdsoConfig::rotation_correction`].
/// Bounded: the oldest are dropped beyond `capacity`.
#[derive(Debug, Clone)]
pub struct DepthMedians {
    by_stamp: BTreeMap<i64, f64>,
    capacity: usize,
}

impl Default for DepthMedians {
    fn default() -> Self {
        Self::new(usize::MAX)
    }
}

impl DepthMedians {
    pub fn new(capacity: usize) -> Self {
        Self {
            by_stamp: BTreeMap::new(),
            capacity: capacity.max(1),
        }
    }

    /// Records a frame's median depth; it must be finite and positive.
    pub fn push(&mut self, stamp_ns: i64, median: f64) -> Result<(), DdsoError> {
        if !(median.is_finite() && median > 0.0) {
            return Err(DdsoError::NoDepthMedian {
                stamp: stamp_ns,
                median,
            });
        }
        self.by_stamp.insert(stamp_ns, median);
        while self.by_stamp.len() > self.capacity {
            self.by_stamp.pop_first();
        }
        Ok(())
    }

    /// Records the median of a depth image's finite, positive pixels.
    pub fn push_depth(&mut self, stamp_ns: i64, depth: &[f32]) -> Result<(), DdsoError> {
        self.push(stamp_ns, median_depth(depth).unwrap_or(f64::NAN))
    }

    /// The median depth of the frame stamped exactly `stamp_ns`.
    pub fn at(&self, stamp_ns: i64) -> Option<f64> {
        self.by_stamp.get(&stamp_ns).copied()
    }

    pub fn len(&self) -> usize {
        self.by_stamp.len()
    }

    pub fn is_empty(&self) -> bool {
        self.by_stamp.is_empty()
    }
}

/// The median of the finite, positive values of a depth image (None without any).
pub fn median_depth(depth: &[f32]) -> Option<f64> {
    let mut v: Vec<f32> = depth
        .iter()
        .copied()
        .filter(|d| d.is_finite() && *d > 0.0)
        .collect();
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f32::total_cmp);
    Some(f64::from(*m))
}

/// The pose at `stamp_ns` between samples `a` and `b` (a ≤ stamp ≤ b): translation
/// interpolated linearly, rotation by slerp.
fn interpolate(a: &StampedPose, b: &StampedPose, stamp_ns: i64) -> Isometry3<f64> {
    let f = (stamp_ns - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns) as f64;
    let t = a
        .pose
        .translation
        .vector
        .lerp(&b.pose.translation.vector, f);
    let r = a.pose.rotation.slerp(&b.pose.rotation, f);
    Isometry3::from_parts(Translation3::from(t), r)
}

/// A bounded, time-ordered pose history with SE(3) interpolation.
#[derive(Debug, Clone)]
pub struct PoseHistory {
    poses: VecDeque<StampedPose>,
    capacity: usize,
    jitter: std::cell::Cell<Option<f64>>,
}

impl PoseHistory {
    pub fn new(capacity: usize) -> Self {
        Self {
            poses: VecDeque::new(),
            capacity: capacity.max(2),
            jitter: std::cell::Cell::new(None),
        }
    }

    pub fn push(&mut self, p: StampedPose) -> Result<(), DdsoError> {
        let finite = p.pose.translation.vector.iter().all(|v| v.is_finite())
            && p.pose.rotation.coords.iter().all(|v| v.is_finite());
        if !finite {
            return Err(DdsoError::NonFinite(p.stamp_ns));
        }
        if let Some(last) = self.poses.back()
            && p.stamp_ns <= last.stamp_ns
        {
            return Err(DdsoError::OutOfOrder {
                stamp: p.stamp_ns,
                previous: last.stamp_ns,
            });
        }
        self.poses.push_back(p);
        self.jitter.set(None);
        while self.poses.len() > self.capacity {
            self.poses.pop_front();
        }
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.poses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// The newest stamp held.
    pub fn latest(&self) -> Option<i64> {
        self.poses.back().map(|p| p.stamp_ns)
    }

    /// The pose at `stamp_ns`: translation interpolated linearly and rotation by slerp
    /// between the two samples around it. None outside the held span.
    pub fn at(&self, stamp_ns: i64) -> Option<Isometry3<f64>> {
        let i = self.poses.partition_point(|p| p.stamp_ns < stamp_ns);
        let b = self.poses.get(i)?;
        if b.stamp_ns == stamp_ns {
            return Some(b.pose);
        }
        let a = self.poses.get(i.checked_sub(1)?)?;
        Some(interpolate(a, b, stamp_ns))
    }

    /// The mean rotation over `half_width_ns` either side of `stamp_ns`: the rotations
    /// interpolated at the stamp and at whole multiples of the local sample spacing
    /// around it (as many on each side, the window shrunk at the ends of the held span),
    /// averaged as sign-aligned quaternions. Symmetric, so a smooth turn is not shifted;
    /// white jitter's σ falls by about √(samples in the window).
    pub fn mean_rotation_at(
        &self,
        stamp_ns: i64,
        half_width_ns: i64,
    ) -> Option<nalgebra::UnitQuaternion<f64>> {
        let centre = self.at(stamp_ns)?.rotation;
        let n = self.poses.len();
        if n < 2 {
            return Some(centre);
        }
        let i = self
            .poses
            .partition_point(|p| p.stamp_ns < stamp_ns)
            .clamp(1, n - 1);
        let spacing = (self.poses[i].stamp_ns - self.poses[i - 1].stamp_ns).max(1);
        let (first, last) = (self.poses.front()?.stamp_ns, self.poses.back()?.stamp_ns);
        let reach = half_width_ns
            .min(stamp_ns - first)
            .min(last - stamp_ns)
            .max(0);
        let h = reach / spacing;
        let mut q = nalgebra::Vector4::zeros();
        for j in -h..=h {
            let c = self.at(stamp_ns + j * spacing)?.rotation.coords;
            q += if c.dot(&centre.coords) < 0.0 { -c } else { c };
        }
        Some(nalgebra::UnitQuaternion::from_quaternion(
            nalgebra::Quaternion::from(q),
        ))
    }

    /// Motion between two stamps in the camera frame of the first (`P(t0)⁻¹ · P(t1)`).
    pub fn relative(&self, t0: i64, t1: i64) -> Option<Isometry3<f64>> {
        Some(self.at(t0)?.inverse() * self.at(t1)?)
    }

    pub fn iter(&self) -> impl Iterator<Item = &StampedPose> {
        self.poses.iter()
    }

    /// How many samples span `duration_ns` at the held stream's median spacing (0 with
    /// fewer than two samples).
    pub fn samples_within(&self, duration_ns: i64) -> usize {
        let mut gaps: Vec<i64> = self
            .poses
            .iter()
            .zip(self.poses.iter().skip(1))
            .map(|(a, b)| b.stamp_ns - a.stamp_ns)
            .collect();
        if gaps.is_empty() {
            return 0;
        }
        let mid = gaps.len() / 2;
        let (_, spacing, _) = gaps.select_nth_unstable(mid);
        (duration_ns as f64 / (*spacing).max(1) as f64).round() as usize
    }

    /// The same stamps with each pose the mean of its `half_width` neighbours on either
    /// side (translation averaged, rotation by the normalised mean of sign-aligned
    /// quaternions, exact to second order for the small spread of neighbouring samples).
    /// A symmetric window does not shift a motion in time; it divides white jitter's σ by
    /// about √(2·half_width + 1).
    pub fn smoothed(&self, half_width: usize) -> PoseHistory {
        let mut out = PoseHistory::new(self.capacity);
        out.poses = (0..self.poses.len())
            .map(|i| self.smoothed_sample(i, half_width))
            .collect();
        out
    }

    /// Sample `i` as [`PoseHistory::smoothed`] gives it.
    fn smoothed_sample(&self, i: usize, half_width: usize) -> StampedPose {
        let n = self.poses.len();
        let (lo, hi) = (i.saturating_sub(half_width), (i + half_width).min(n - 1));
        // Symmetric at the ends too: as many samples on each side.
        let h = (i - lo).min(hi - i);
        let (lo, hi) = (i - h, i + h);
        let q0 = self.poses[i].pose.rotation.coords;
        let (mut t, mut q) = (Vector3::zeros(), nalgebra::Vector4::zeros());
        for p in self.poses.range(lo..=hi) {
            t += p.pose.translation.vector;
            let c = p.pose.rotation.coords;
            q += if c.dot(&q0) < 0.0 { -c } else { c };
        }
        let k = (hi - lo + 1) as f64;
        let rotation = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(q / k));
        StampedPose {
            stamp_ns: self.poses[i].stamp_ns,
            pose: Isometry3::from_parts(Translation3::from(t / k), rotation),
        }
    }

    /// `self.smoothed(half_width).at(stamp_ns)` without smoothing the whole history: the
    /// two smoothed samples around the stamp, interpolated (what a stream needs per frame).
    pub fn smoothed_at(&self, stamp_ns: i64, half_width: usize) -> Option<Isometry3<f64>> {
        let i = self.poses.partition_point(|p| p.stamp_ns < stamp_ns);
        let b = self.poses.get(i)?;
        if b.stamp_ns == stamp_ns {
            return Some(self.smoothed_sample(i, half_width).pose);
        }
        let i0 = i.checked_sub(1)?;
        let (a, b) = (
            self.smoothed_sample(i0, half_width),
            self.smoothed_sample(i, half_width),
        );
        Some(interpolate(&a, &b, stamp_ns))
    }

    /// Motion between two stamps of the smoothed history ([`PoseHistory::smoothed_at`]),
    /// in the camera frame of the first.
    pub fn smoothed_relative(&self, t0: i64, t1: i64, half_width: usize) -> Option<Isometry3<f64>> {
        Some(self.smoothed_at(t0, half_width)?.inverse() * self.smoothed_at(t1, half_width)?)
    }

    /// Whether [`PoseHistory::smoothed_at`] reads `stamp_ns` from whole windows: the
    /// samples it interpolates between each have `half_width` samples on either side. At
    /// the ends of the history the window shrinks to what is there, down to one raw
    /// sample with the full jitter.
    pub fn whole_window_at(&self, stamp_ns: i64, half_width: usize) -> bool {
        let n = self.poses.len();
        let i = self.poses.partition_point(|p| p.stamp_ns < stamp_ns);
        let Some(b) = self.poses.get(i) else {
            return false;
        };
        // smoothed_at reads sample i alone on an exact stamp, else samples i − 1 and i.
        let lowest = if b.stamp_ns == stamp_ns {
            Some(i)
        } else {
            i.checked_sub(1)
        };
        lowest.is_some_and(|lo| lo >= half_width) && i + half_width < n
    }

    /// Samples held after `stamp_ns` (a stream waits for `half_width` of them before it
    /// reads the smoothed pose there, so that its window is whole).
    pub fn samples_after(&self, stamp_ns: i64) -> usize {
        self.poses.len() - self.poses.partition_point(|p| p.stamp_ns <= stamp_ns)
    }

    /// The white jitter of the held positions, E‖n‖² of one sample (m²): from the
    /// second differences p₊ − 2p + p₋ of evenly spaced consecutive samples, whose
    /// expectation for white noise is 6·E‖n‖² and which a smooth motion leaves near zero
    /// (a min-jerk pan of 5 mm in 0.5 s curves by 0.01 mm per 10 ms sample; jitter is
    /// 0.1–0.3 mm). The median is used (a dropped or repeated sample breaks a triple):
    /// for 3-D Gaussian noise ‖d‖²'s median is 2.366/3 of its mean. Cached until the
    /// next push; 0 with fewer than 8 triples.
    pub fn jitter_variance(&self) -> f64 {
        if let Some(v) = self.jitter.get() {
            return v;
        }
        let mut d2: Vec<f64> = Vec::with_capacity(self.poses.len());
        for w in self.poses.iter().collect::<Vec<_>>().windows(3) {
            let (a, b, c) = (w[0], w[1], w[2]);
            if b.stamp_ns - a.stamp_ns != c.stamp_ns - b.stamp_ns {
                continue;
            }
            let (pa, pb, pc) = (
                a.pose.translation.vector,
                b.pose.translation.vector,
                c.pose.translation.vector,
            );
            d2.push((pc - 2.0 * pb + pa).norm_squared());
        }
        let v = if d2.len() < 8 {
            0.0
        } else {
            let mid = d2.len() / 2;
            d2.select_nth_unstable_by(mid, f64::total_cmp);
            d2[mid] * (3.0 / 2.366) / 6.0
        };
        self.jitter.set(Some(v));
        v
    }

    /// E‖n‖² of the position interpolated at `stamp_ns`: the jitter variance weighted by
    /// the interpolation, (1 − f)² + f² (0 outside the held span).
    pub fn noise_at(&self, stamp_ns: i64) -> f64 {
        let i = self.poses.partition_point(|p| p.stamp_ns < stamp_ns);
        let (Some(b), Some(a)) = (
            self.poses.get(i),
            i.checked_sub(1).and_then(|i| self.poses.get(i)),
        ) else {
            return if self.poses.get(i).is_some_and(|b| b.stamp_ns == stamp_ns) {
                self.jitter_variance()
            } else {
                0.0
            };
        };
        let f = (stamp_ns - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns) as f64;
        self.jitter_variance() * ((1.0 - f).powi(2) + f * f)
    }
}

/// DDSO settings.
#[derive(Debug, Clone, PartialEq)]
pub struct DdsoConfig {
    /// N: frame pairs in the sliding window.
    pub window: usize,
    /// Before a scale is known, each pair spans this many frames (fewer at the start of a
    /// sequence). Consecutive frames (the paper's) move ~0.1 mm at 25 fps, below a real
    /// arm's jitter.
    pub baseline_frames: usize,
    /// Once it is known, the longest baseline (frames) [`pair_at`] may choose.
    pub max_span: usize,
    /// A pair moves when its tracked translation at the fitted scale is at least this (m).
    pub min_translation_m: f64,
    /// Pairs whose residual exceeds this many robust σ are rejected (σ of the norm
    /// residual; per axis of the vector residual for `Estimator::Regression`).
    pub outlier_sigmas: f64,
    /// Fewest pairs in the window for a valid estimate.
    pub min_pairs: usize,
    /// Largest relative standard error of a valid estimate.
    pub max_rel_se: f64,
    /// How the window's scale is computed.
    pub estimator: Estimator,
    /// How each frame's baseline is chosen.
    pub pairing: Pairing,
    /// Added to image stamps to look up kinematics (positive: kinematics stamped late).
    pub time_offset_ns: i64,
    /// A tracking gap: consecutive tracked stamps further apart than this many frame
    /// periods (the median spacing of the tracked stamps nearby). No pair, and no motion
    /// of the offset search, spans one: after `max_failures` failures in a row the
    /// tracker restarts from its last good pose, so a motion across the gap reads the
    /// camera as still while the arm moved. Keep it below the tracker's
    /// `max_failures` + 1; a few skipped frames without a restart are harmless but
    /// also break pairs at the default.
    pub max_gap_frames: f64,
    /// Take each pair's rotation from the kinematics and move the tracked rotation's
    /// difference into the tracked translation at the frame's median depth (module
    /// docs): the scale then no longer follows the depth's relief. Pairs need the median
    /// depth of their first frame ([`DepthMedians`]); a pair without it is left out.
    pub rotation_correction: bool,
    /// Half-width (ns) of the window the kinematic rotation is averaged over for
    /// `rotation_correction` and the roll gate: the correction carries the rotation's
    /// jitter (1–3 mrad a sample on a real arm) at the lever of the depth, where the
    /// pair's translation carries only the position's. 0 takes the interpolated rotation
    /// as it is.
    pub rotation_mean_ns: i64,
    /// Pairs whose tracked roll (the rotation about the optical axis) disagrees with the
    /// kinematic one by more than this (rad) are left out of the fit; 0 keeps every pair.
    /// Roll is the one motion a tracker reads from the image alone, whatever the depth's
    /// unit or relief, and a hand-eye error ε perturbs the kinematic roll by only about
    /// ε·ω (under 1 mrad here); a track that disagrees by tens of mrad has failed, and its
    /// translation with it (ADR 0015).
    pub max_roll_disagreement_rad: f64,
}

/// The window's scale from its pairs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Estimator {
    /// √(Σ(‖ᴿt‖² − ν) / Σ‖ᴵt‖²): blind to the tracked translation's direction.
    EnergyRatio,
    /// Σ ᴿt·ᴵt / Σ‖ᴵt‖²: least squares of the vectors; hurt when the tracked direction is
    /// wrong (network depth), not by jitter at all.
    Regression,
}

/// How each frame's baseline is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pairing {
    /// The latest earlier frame whose tracked translation at the current scale reaches
    /// `min_translation_m` (at most `max_span` back).
    TrackedMotion,
    /// Always `baseline_frames` back.
    Fixed,
}

impl std::str::FromStr for Estimator {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "energy_ratio" => Ok(Self::EnergyRatio),
            "regression" => Ok(Self::Regression),
            other => Err(format!(
                "estimator must be energy_ratio or regression, not {other:?}"
            )),
        }
    }
}

impl std::str::FromStr for Pairing {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "tracked_motion" => Ok(Self::TrackedMotion),
            "fixed" => Ok(Self::Fixed),
            other => Err(format!(
                "pairing must be tracked_motion or fixed, not {other:?}"
            )),
        }
    }
}

impl Default for DdsoConfig {
    fn default() -> Self {
        Self {
            window: 60,
            baseline_frames: 10,
            max_span: 25,
            min_translation_m: 3e-3,
            outlier_sigmas: 3.0,
            min_pairs: 15,
            max_rel_se: 0.02,
            estimator: Estimator::EnergyRatio,
            pairing: Pairing::Fixed,
            time_offset_ns: 0,
            max_gap_frames: 3.0,
            rotation_correction: false,
            rotation_mean_ns: 50_000_000,
            max_roll_disagreement_rad: 0.0,
        }
    }
}

impl DdsoConfig {
    /// For depth from a monocular network, whose unit drifts from frame to frame: pairs
    /// chosen by tracked motion (≥ 3 mm), so that each spans as few frames as the jitter
    /// allows, over a window of 40. The default (fixed 10-frame pairs, window 60) is for
    /// depth that keeps its unit (sensor or ground truth). Chosen on tuning seeds under a
    /// real arm's kinematic error (the tuning printouts of `tests/sim_scale.rs` and
    /// `tests/network_scale.rs`): with true depth, fixed pairs were at worst 1.2 % off and
    /// pairs by tracked motion 9 %; with network depth, fixed pairs 15.2 % and pairs by
    /// tracked motion 12.7 % (1, 2 and 5 mm were worse than 3 mm on most scenes).
    ///
    /// With the rotation from the kinematics (`rotation_correction`) and the roll gate at
    /// 10 mrad (`max_roll_disagreement_rad`), chosen together on the tuning data (ADR
    /// 0015): without the gate the correction turned pairs of a failed track into large
    /// errors (ADR 0014); with it, 17 of 34 tuning scenes were within 3 % (8 without
    /// either), the median error 2.9 % (4.8 %).
    pub fn network_depth() -> Self {
        Self {
            pairing: Pairing::TrackedMotion,
            window: 40,
            rotation_correction: true,
            max_roll_disagreement_rad: 0.010,
            ..Self::default()
        }
    }

    pub fn validate(&self) -> Result<(), DdsoError> {
        if self.baseline_frames == 0 || self.max_span == 0 {
            return Err(DdsoError::Config(
                "baseline_frames and max_span must be at least 1".into(),
            ));
        }
        if self.window < 2 || self.min_pairs == 0 || self.min_pairs > self.window {
            return Err(DdsoError::Config(format!(
                "window {} and min_pairs {} must satisfy 1 ≤ min_pairs ≤ window, window ≥ 2",
                self.window, self.min_pairs
            )));
        }
        let finite_nonneg = |x: f64| x.is_finite() && x >= 0.0;
        if !(finite_nonneg(self.min_translation_m)
            && self.outlier_sigmas.is_finite()
            && self.outlier_sigmas > 0.0
            && self.max_rel_se > 0.0
            && self.max_gap_frames.is_finite()
            && self.max_gap_frames >= 1.0
            && self.rotation_mean_ns >= 0
            && finite_nonneg(self.max_roll_disagreement_rad))
        {
            return Err(DdsoError::Config(format!(
                "min_translation_m {} must be ≥ 0, outlier_sigmas {} and max_rel_se {} > 0, \
                 max_gap_frames {} ≥ 1, rotation_mean_ns {} ≥ 0, \
                 max_roll_disagreement_rad {} finite and ≥ 0",
                self.min_translation_m,
                self.outlier_sigmas,
                self.max_rel_se,
                self.max_gap_frames,
                self.rotation_mean_ns,
                self.max_roll_disagreement_rad
            )));
        }
        Ok(())
    }
}

/// One frame pair's motions, both in the camera frame of the pair's first image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairMotion {
    /// Stamp of the later image of the pair.
    pub stamp_ns: i64,
    /// Frames between the two images of the pair.
    pub span: usize,
    /// Kinematic translation ᴿt (m).
    pub kinematic: Vector3<f64>,
    /// Expected squared norm of the kinematic translation's noise, E‖n‖² (m²).
    pub kinematic_noise: f64,
    /// Tracked translation ᴵt (depth units); with `rotation_correction`, corrected to the
    /// kinematic rotation.
    pub image: Vector3<f64>,
    /// The tracked rotation's difference from the kinematic one about the optical axis
    /// (rad; [`DdsoConfig::max_roll_disagreement_rad`]).
    pub roll_disagreement: f64,
}

impl PairMotion {
    /// This pair's own scale, √((‖ᴿt‖² − ν) / ‖ᴵt‖²) (0 when the noise exceeds the motion);
    /// NaN when the tracked translation is zero.
    pub fn ratio(&self) -> f64 {
        let n = self.image.norm_squared();
        if n > 0.0 {
            ((self.kinematic.norm_squared() - self.kinematic_noise).max(0.0) / n).sqrt()
        } else {
            f64::NAN
        }
    }

    /// Whether the pair moves at least `min_translation_m` at scale `scale`.
    pub fn moves(&self, scale: f64, cfg: &DdsoConfig) -> bool {
        self.image.norm() * scale >= cfg.min_translation_m
    }

    /// Finite, and (with a roll gate) a tracked roll that agrees with the kinematics.
    fn usable(&self, cfg: &DdsoConfig) -> bool {
        self.kinematic.iter().all(|v| v.is_finite())
            && self.image.iter().all(|v| v.is_finite())
            && self.kinematic_noise.is_finite()
            && (cfg.max_roll_disagreement_rad == 0.0
                || self.roll_disagreement.abs() <= cfg.max_roll_disagreement_rad)
    }
}

/// A scale estimate (the fields of `metriscope_msgs/ScaleEstimate`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub stamp_ns: i64,
    /// This pair's own scale ([`PairMotion::ratio`]); NaN when the pair does not move.
    pub raw_ratio: f64,
    /// The window's fitted scale (the last one held while the scope is still).
    pub scale: f64,
    /// Pairs the fit used.
    pub window: u32,
    /// 1 − (relative standard error of the scale / 5 %), clamped to [0, 1]; 0 when
    /// invalid.
    pub confidence: f64,
    pub valid: bool,
}

/// A window's fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    pub scale: f64,
    /// Pairs used (after outlier rejection) and of those, the moving ones.
    pub used: usize,
    pub moving: usize,
    /// Relative standard error of the scale.
    pub rel_se: f64,
}

/// Median of a non-empty slice (upper median).
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// s from the kept pairs.
fn scale_of(pairs: &[PairMotion], keep: &[bool], estimator: Estimator) -> Option<f64> {
    let (mut num, mut den) = (0.0, 0.0);
    for (p, _) in pairs.iter().zip(keep).filter(|(_, k)| **k) {
        num += match estimator {
            Estimator::EnergyRatio => p.kinematic.norm_squared() - p.kinematic_noise,
            Estimator::Regression => p.kinematic.dot(&p.image),
        };
        den += p.image.norm_squared();
    }
    if !(den > 0.0 && num > 0.0) {
        return None;
    }
    Some(match estimator {
        Estimator::EnergyRatio => (num / den).sqrt(),
        Estimator::Regression => num / den,
    })
}

/// A pair's residual under scale s (m): of the norms, or of the vectors.
fn residual(p: &PairMotion, s: f64, estimator: Estimator) -> f64 {
    match estimator {
        Estimator::EnergyRatio => p.kinematic.norm() - s * p.image.norm(),
        Estimator::Regression => (p.kinematic - s * p.image).norm(),
    }
}

/// The paper's filter, the baseline the tests compare with: the geometric mean of
/// ‖ᴿt‖ / ‖ᴵt‖ over the pairs whose *kinematic* translation is at least 1 mm (biased
/// under kinematic jitter, see the crate docs). NaN without such pairs.
pub fn paper_ratio_of_norms(pairs: &[PairMotion]) -> f64 {
    let logs: Vec<f64> = pairs
        .iter()
        .filter(|p| p.kinematic.norm() >= 1e-3)
        .map(|p| (p.kinematic.norm() / p.image.norm()).ln())
        .collect();
    (logs.iter().sum::<f64>() / logs.len() as f64).exp()
}

/// The window's scale (see the crate docs). None when nothing usable is left.
pub fn fit(pairs: &[PairMotion], cfg: &DdsoConfig) -> Option<Fit> {
    let usable: Vec<bool> = pairs.iter().map(|p| p.usable(cfg)).collect();
    let mut keep = usable.clone();
    let est = cfg.estimator;
    let mut s = scale_of(pairs, &keep, est)?;
    let residual = |p: &PairMotion, s: f64| residual(p, s, est);
    // Two rounds of rejection settle: the first ratio is pulled by the outliers, the
    // second is not.
    for _ in 0..2 {
        let mut res: Vec<f64> = pairs
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(p, _)| residual(p, s).abs())
            .collect();
        if res.len() < 3 {
            break;
        }
        // The cut: `outlier_sigmas` robust σ of a scalar residual (1.4826·MAD), or per
        // axis of a 3-D one (whose norm has median 1.538 σ for Gaussian errors; cut at
        // outlier_sigmas·σ·√3). The floor keeps exact data (zero residuals) from
        // rejecting everything.
        let cut = match est {
            Estimator::EnergyRatio => 1.4826 * median(&mut res),
            Estimator::Regression => median(&mut res) / 1.538 * 3f64.sqrt(),
        }
        .max(1e-7)
            * cfg.outlier_sigmas;
        keep = pairs
            .iter()
            .zip(&usable)
            .map(|(p, u)| *u && residual(p, s).abs() <= cut)
            .collect();
        s = scale_of(pairs, &keep, est)?;
    }
    let kept: Vec<&PairMotion> = pairs
        .iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(p, _)| p)
        .collect();
    let used = kept.len();
    if used == 0 || !(s > 0.0 && s.is_finite()) {
        return None;
    }
    let moving = kept.iter().filter(|p| p.moves(s, cfg)).count();
    // Standard error of s from the spread of the residuals: s is (nearly) the least-squares
    // slope of ‖ᴿt‖ on ‖ᴵt‖ (energy ratio), or exactly that of ᴿt on ᴵt (regression, three
    // residuals per pair).
    let ss: f64 = kept.iter().map(|p| residual(p, s).powi(2)).sum();
    let info: f64 = kept.iter().map(|p| p.image.norm_squared()).sum();
    let per_pair = match est {
        Estimator::EnergyRatio => 1,
        Estimator::Regression => 3,
    };
    let dof = (per_pair * used).saturating_sub(1).max(1) as f64;
    let rel_se = ((ss / dof) / info).sqrt() / s;
    Some(Fit {
        scale: s,
        used,
        moving,
        rel_se,
    })
}

/// Enough pairs, and a standard error small enough: a window of slow motion (every pair
/// short against the jitter) is not valid, whatever its pair count.
fn is_valid(fit: &Fit, cfg: &DdsoConfig) -> bool {
    fit.used >= cfg.min_pairs && fit.rel_se <= cfg.max_rel_se
}

fn confidence(fit: &Fit, cfg: &DdsoConfig) -> f64 {
    if !is_valid(fit, cfg) {
        return 0.0;
    }
    (1.0 - fit.rel_se / 0.05).clamp(0.0, 1.0)
}

fn estimate(stamp_ns: i64, pair: &PairMotion, window: &[PairMotion], cfg: &DdsoConfig) -> Estimate {
    match fit(window, cfg) {
        Some(f) => Estimate {
            stamp_ns,
            raw_ratio: if pair.moves(f.scale, cfg) {
                pair.ratio()
            } else {
                f64::NAN
            },
            scale: f.scale,
            window: f.used as u32,
            confidence: confidence(&f, cfg),
            valid: is_valid(&f, cfg),
        },
        None => Estimate {
            stamp_ns,
            raw_ratio: f64::NAN,
            scale: f64::NAN,
            window: 0,
            confidence: 0.0,
            valid: false,
        },
    }
}

/// Holds `last` for a still pair (marked by a NaN raw ratio).
fn held(stamp_ns: i64, last: &Estimate) -> Estimate {
    Estimate {
        stamp_ns,
        raw_ratio: f64::NAN,
        ..*last
    }
}

/// Whether the pair is still at the scale of the last valid estimate (with none yet,
/// nothing is held: every pair goes into the fit).
fn still(pair: &PairMotion, last: Option<&Estimate>, cfg: &DdsoConfig) -> bool {
    match last {
        Some(l) if l.valid => !pair.moves(l.scale, cfg),
        _ => false,
    }
}

/// Causal filter: each estimate uses the last N pairs (up to and including its own).
/// While the scope is still, the last estimate is held.
#[derive(Debug, Clone)]
pub struct OnlineFilter {
    cfg: DdsoConfig,
    pairs: VecDeque<PairMotion>,
    last: Option<Estimate>,
}

impl OnlineFilter {
    pub fn new(cfg: DdsoConfig) -> Result<Self, DdsoError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            pairs: VecDeque::new(),
            last: None,
        })
    }

    pub fn config(&self) -> &DdsoConfig {
        &self.cfg
    }

    /// The scale of the last valid estimate (the baseline hint for [`pair_at`]).
    pub fn scale_hint(&self) -> Option<f64> {
        self.last.filter(|e| e.valid).map(|e| e.scale)
    }

    pub fn push(&mut self, pair: &PairMotion) -> Estimate {
        self.pairs.push_back(*pair);
        while self.pairs.len() > self.cfg.window {
            self.pairs.pop_front();
        }
        if still(pair, self.last.as_ref(), &self.cfg)
            && let Some(l) = &self.last
        {
            return held(pair.stamp_ns, l);
        }
        let window: Vec<PairMotion> = self.pairs.iter().copied().collect();
        let e = estimate(pair.stamp_ns, pair, &window, &self.cfg);
        self.last = Some(e);
        e
    }
}

/// The causal filter over a whole sequence, paired as the node pairs online: each frame's
/// baseline from the filter's scale so far ([`OnlineFilter::scale_hint`]).
pub fn online(
    tracked: &[StampedPose],
    kinematics: &PoseHistory,
    depths: &DepthMedians,
    time_offset_ns: i64,
    cfg: &DdsoConfig,
) -> Result<Vec<Estimate>, DdsoError> {
    let mut filter = OnlineFilter::new(cfg.clone())?;
    Ok((1..tracked.len())
        .filter_map(|i| {
            let hint = filter.scale_hint();
            pair_at(tracked, i, kinematics, depths, time_offset_ns, cfg, hint)
                .map(|p| filter.push(&p))
        })
        .collect())
}

/// Offline (non-causal) filter: each pair's estimate uses the N pairs centred on it
/// (clipped at the ends of the sequence). Still pairs hold the nearest earlier estimate.
pub fn offline(pairs: &[PairMotion], cfg: &DdsoConfig) -> Result<Vec<Estimate>, DdsoError> {
    cfg.validate()?;
    let half = cfg.window / 2;
    let mut out: Vec<Estimate> = Vec::with_capacity(pairs.len());
    let mut last: Option<Estimate> = None;
    for (i, p) in pairs.iter().enumerate() {
        let lo = i.saturating_sub(half);
        let hi = (lo + cfg.window).min(pairs.len());
        let lo = hi.saturating_sub(cfg.window);
        if still(p, last.as_ref(), cfg)
            && let Some(l) = &last
        {
            out.push(held(p.stamp_ns, l));
            continue;
        }
        let e = estimate(p.stamp_ns, p, &pairs[lo..hi], cfg);
        last = Some(e);
        out.push(e);
    }
    Ok(out)
}

/// One pair per tracked frame (from the second on). With `Pairing::TrackedMotion`, in two
/// passes: pairs over the fixed `baseline_frames` give a first scale of the whole
/// sequence, which then sets each frame's baseline by its tracked motion ([`pair_at`]). Kinematics are looked up at the
/// image stamps shifted by `time_offset_ns`; frames they do not cover are left out.
pub fn pair_motions(
    tracked: &[StampedPose],
    kinematics: &PoseHistory,
    depths: &DepthMedians,
    time_offset_ns: i64,
    cfg: &DdsoConfig,
) -> Vec<PairMotion> {
    let pass = |hint: Option<f64>| -> Vec<PairMotion> {
        (1..tracked.len())
            .filter_map(|i| pair_at(tracked, i, kinematics, depths, time_offset_ns, cfg, hint))
            .collect()
    };
    let first = pass(None);
    if cfg.pairing == Pairing::Fixed {
        return first;
    }
    match fit(&first, cfg) {
        Some(f) => pass(Some(f.scale)),
        None => first,
    }
}

/// The pair of [`pair_motions`] that ends at frame `i`. With `Pairing::TrackedMotion` and a
/// scale estimate (`scale_hint`, metres per depth unit), it starts at the most recent earlier frame whose *tracked*
/// translation to frame `i` is at least `min_translation_m` at that scale, at most
/// `max_span` frames back (the longest when none is: the pair is then still). Without one,
/// (and with `Pairing::Fixed`) `baseline_frames` back. Short baselines matter for network
/// depth, whose unit drifts from frame to frame (tracked translations over 10 fixed frames
/// put six simulated tuning scenes 10–15 % off); selecting by the tracked motion, never by the kinematic one, keeps the
/// kinematic noise out of the selection. The start is at least the first frame the
/// kinematics cover, and no earlier than the last tracking gap ([`follows_tracking_gap`]:
/// None for the frame right after one). With `rotation_correction` the pair's first
/// frame needs its median depth in `depths` (None without it).
pub fn pair_at(
    tracked: &[StampedPose],
    i: usize,
    kinematics: &PoseHistory,
    depths: &DepthMedians,
    time_offset_ns: i64,
    cfg: &DdsoConfig,
    scale_hint: Option<f64>,
) -> Option<PairMotion> {
    if i == 0 {
        return None;
    }
    let end = tracked.get(i)?;
    let segment = segment_start(
        tracked,
        i,
        cfg.baseline_frames.max(cfg.max_span),
        cfg.max_gap_frames,
    );
    if segment == i {
        return None;
    }
    let k1 = kinematics.at(end.stamp_ns + time_offset_ns)?;
    let reach = match scale_hint {
        Some(s) if s.is_finite() && s > 0.0 && cfg.pairing == Pairing::TrackedMotion => {
            let first = i.saturating_sub(cfg.max_span);
            (first..i)
                .rev()
                .find(|&j| {
                    (tracked[j].pose.inverse() * end.pose)
                        .translation
                        .vector
                        .norm()
                        * s
                        >= cfg.min_translation_m
                })
                .unwrap_or(first)
        }
        _ => i.saturating_sub(cfg.baseline_frames),
    }
    .max(segment);
    // The first frame of the baseline the kinematics cover (at the start of a sequence
    // they may begin after the first images).
    let (j, k0) =
        (reach..i).find_map(|j| Some((j, kinematics.at(tracked[j].stamp_ns + time_offset_ns)?)))?;
    let start = &tracked[j];
    let k = k0.inverse() * k1;
    let img = start.pose.inverse() * end.pose;
    let mut image = img.translation.vector;
    // The tracked rotation's difference δω from the kinematic one (mean rotations: the
    // kinematic rotation's jitter would otherwise enter δω sample by sample).
    let r0 = kinematics.mean_rotation_at(start.stamp_ns + time_offset_ns, cfg.rotation_mean_ns)?;
    let r1 = kinematics.mean_rotation_at(end.stamp_ns + time_offset_ns, cfg.rotation_mean_ns)?;
    let dw = (img.rotation * (r0.inverse() * r1).inverse()).scaled_axis();
    if cfg.rotation_correction {
        // The tracked motion moves the image centre (the point at the median depth m on
        // the axis) by −(ω × m ẑ) − t to first order; with the kinematic rotation the same
        // image motion takes t + m (δω × ẑ).
        let m = depths.at(start.stamp_ns)?;
        image += m * dw.cross(&Vector3::z());
    }
    let noise = kinematics.noise_at(start.stamp_ns + time_offset_ns)
        + kinematics.noise_at(end.stamp_ns + time_offset_ns);
    Some(PairMotion {
        stamp_ns: end.stamp_ns,
        span: i - j,
        kinematic: k.translation.vector,
        kinematic_noise: noise,
        image,
        roll_disagreement: dw.z,
    })
}

/// Median spacing of consecutive stamps (ns); None for fewer than two.
fn frame_period_ns(poses: &[StampedPose]) -> Option<f64> {
    let mut gaps: Vec<f64> = poses
        .windows(2)
        .map(|w| (w[1].stamp_ns - w[0].stamp_ns) as f64)
        .collect();
    (!gaps.is_empty()).then(|| median(&mut gaps))
}

/// The first frame of the tracking segment that frame `i` belongs to, looking at most
/// `lookback` frames back: the frame after the latest gap longer than `max_gap_frames`
/// times the median spacing of those frames' stamps (see [`DdsoConfig::max_gap_frames`]).
fn segment_start(tracked: &[StampedPose], i: usize, lookback: usize, max_gap_frames: f64) -> usize {
    let lo = i.saturating_sub(lookback);
    let Some(period) = frame_period_ns(&tracked[lo..=i]) else {
        return i;
    };
    let limit = period * max_gap_frames;
    let mut j = i;
    while j > lo && ((tracked[j].stamp_ns - tracked[j - 1].stamp_ns) as f64) <= limit {
        j -= 1;
    }
    j
}

/// Whether tracked frame `i` comes right after a tracking gap (or is the first): no pair
/// ends at it, since none may span the gap ([`DdsoConfig::max_gap_frames`]).
pub fn follows_tracking_gap(tracked: &[StampedPose], i: usize, cfg: &DdsoConfig) -> bool {
    i < tracked.len()
        && segment_start(
            tracked,
            i,
            cfg.baseline_frames.max(cfg.max_span),
            cfg.max_gap_frames,
        ) == i
}

/// Frames between the two poses of each motion `estimate_time_offset` compares: over
/// one frame the tracked rotation is mostly noise; over five (200 ms at 25 fps) it is a
/// clean signal that still changes within a frame period. With network depth, 3 frames
/// put a simulated cavity (whose correlation curve is flat) at 81.5 ms for a true 50;
/// 5 frames at 51.7 ms (`tests/network_scale.rs`).
pub const OFFSET_MOTION_GAP: usize = 5;

/// Half-width of the moving average of the kinematic poses before their motions are
/// correlated with the tracked ones (`estimate_time_offset`): ±50 ms, 11 samples at 100 Hz.
pub const OFFSET_SMOOTHING_NS: i64 = 50_000_000;

/// Below this correlation between the tracked and the kinematic rotation (at the best
/// offset), [`estimate_time_offset`] compares image motion instead. Face-on views let the
/// tracker trade a sideways translation for a turn: on the spent `fatty` blocks and the
/// tuning scenes (50 scenes) the four whose offset the rotation put 41–82 ms off had
/// rotation correlations of 0.51–0.87, while image motion found three of them within
/// 13 ms; of the 42 scenes at 0.95 or above, the rotation found every one within 12 ms
/// (ADR 0019).
pub const OFFSET_ROTATION_TRUST: f64 = 0.95;

/// The working distances (m, the sequence's median depth) [`estimate_time_offset`] tries
/// when it compares image motion: the metric depth is not known before the scale, and
/// the kinematic translation must be put at some depth to move the image. 20–200 mm
/// covers endoscopic scenes (30–150 mm away; SCARED evaluations cap depth at 150 mm), in
/// 24 logarithmic steps (10 % apart).
pub const OFFSET_WORKING_DISTANCE_M: (f64, f64) = (0.02, 0.2);
const OFFSET_WORKING_DISTANCE_STEPS: usize = 24;

/// What [`estimate_time_offset`] correlated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OffsetSignal {
    /// The rotation vectors of the motions: depth-free, preferred.
    Rotation,
    /// Their translations: when the kinematics hardly turn.
    Translation,
    /// The image motion they make ([`image_motion`]): when the tracked rotation does not
    /// follow the kinematic one ([`OFFSET_ROTATION_TRUST`]).
    ImageMotion,
}

impl OffsetSignal {
    pub fn name(self) -> &'static str {
        match self {
            Self::Rotation => "rotation",
            Self::Translation => "translation",
            Self::ImageMotion => "image motion",
        }
    }
}

/// A time offset found by [`estimate_time_offset`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetFit {
    /// ns, to add to image stamps.
    pub offset_ns: i64,
    /// The vector correlation at that offset (1 = the same motion up to a scale).
    pub correlation: f64,
    pub signal: OffsetSignal,
    /// With [`OffsetSignal::ImageMotion`]: the working distance (m) that fitted best.
    pub working_distance_m: Option<f64>,
}

/// Where a motion moves the image: the point on the optical axis at depth `z` in the
/// first camera, seen from the second (normalised image coordinates; it starts at 0, 0),
/// and the roll about the axis as the third component. A tracker fits image motion, so
/// this is well determined even where its split into a turn and a sideways translation
/// is not (a face-on view moves the image alike for both).
pub fn image_motion(motion: &Isometry3<f64>, z: f64) -> Vector3<f64> {
    let q = motion.inverse() * nalgebra::Point3::new(0.0, 0.0, z);
    Vector3::new(q.x / q.z, q.y / q.z, motion.rotation.scaled_axis().z)
}

/// The time offset (ns, to add to image stamps) that best aligns the tracked motion with
/// the kinematic one, searched over ±`max_offset_ns` in `step_ns` steps and refined by a
/// parabola through the best three.
///
/// The score is the vector correlation (centred, normalised: Σ(a−ā)·(b−b̄) /
/// √(Σ|a−ā|²·Σ|b−b̄|²)) of the relative motions over `OFFSET_MOTION_GAP` frames in the
/// camera frame: of their rotation vectors when the kinematics rotate enough, else of
/// their translations. Rotation is preferred because it does not depend on the depth at
/// all, while the tracked translation's direction and size follow the depth's errors:
/// with depth from the shipped network, correlating translation magnitudes (our first
/// estimator) found 114 ms for a true 50 ms; the rotation finds 47.6–52.7 ms on six
/// scenes (`tests/network_scale.rs`). Both scores are scale-free, so the unknown depth scale
/// does not matter. Motions that span a tracking gap (longer than `max_gap_frames` frame
/// periods, [`DdsoConfig::max_gap_frames`]) are left out.
///
/// When the tracked rotation does not follow the kinematic one (correlation below
/// [`OFFSET_ROTATION_TRUST`]) and `depths` has the median depth of at least 8 motions'
/// first frames, the image motion they make ([`image_motion`], the tracked one at the frame's
/// median depth, the kinematic one at that depth times a unit that puts the sequence at
/// a working distance in [`OFFSET_WORKING_DISTANCE_M`], the best of those) is correlated
/// instead. None when the motion does not vary enough to tell.
pub fn estimate_time_offset(
    tracked: &[StampedPose],
    kinematics: &PoseHistory,
    depths: &DepthMedians,
    max_offset_ns: i64,
    step_ns: i64,
    max_gap_frames: f64,
) -> Option<OffsetFit> {
    // A real arm's rotation jitter (1–3 mrad per sample) moved the offset found by up to
    // 15 ms on tuning seeds with true depth; averaging the kinematics over ±50 ms first,
    // by up to 7 ms (with network depth, on six tuning scenes: 13 → 9.5 ms at worst).
    let smoothed = kinematics.smoothed(kinematics.samples_within(OFFSET_SMOOTHING_NS));
    let kinematics = &smoothed;
    let gap = OFFSET_MOTION_GAP;
    if step_ns <= 0 || max_offset_ns < 0 || tracked.len() < 8 + gap {
        return None;
    }
    let limit = frame_period_ns(tracked)? * max_gap_frames;
    let windows: Vec<&[StampedPose]> = tracked
        .windows(gap + 1)
        .filter(|w| {
            w.windows(2)
                .all(|p| ((p[1].stamp_ns - p[0].stamp_ns) as f64) <= limit)
        })
        .collect();
    if windows.len() < 8 {
        return None;
    }
    let motions: Vec<Isometry3<f64>> = windows
        .iter()
        .map(|w| w[0].pose.inverse() * w[gap].pose)
        .collect();
    // Rotation carries the timing when the kinematics turn by more than ~0.05° per
    // motion on average (the tracked rotation's noise is smaller than that).
    let kinematic_rotation = {
        let (sum, n) = windows
            .iter()
            .filter_map(|w| kinematics.relative(w[0].stamp_ns, w[gap].stamp_ns))
            .fold((0.0, 0usize), |(s, n), k| (s + k.rotation.angle(), n + 1));
        if n == 0 {
            return None;
        }
        sum / n as f64
    };
    let signal = if kinematic_rotation > 1e-3 {
        OffsetSignal::Rotation
    } else {
        OffsetSignal::Translation
    };
    let plain = |m: &Isometry3<f64>| -> Vector3<f64> {
        if signal == OffsetSignal::Rotation {
            m.rotation.scaled_axis()
        } else {
            m.translation.vector
        }
    };
    let steps = max_offset_ns / step_ns;
    let offsets: Vec<i64> = (-steps..=steps).map(|k| k * step_ns).collect();
    let image: Vec<Vector3<f64>> = motions.iter().map(plain).collect();
    let scores = scores_over_offsets(&windows, kinematics, &offsets, &image, 1, |_, _, k| {
        plain(k)
    });
    let fit = best_offset(&scores[0], step_ns).map(|(offset_ns, correlation)| OffsetFit {
        offset_ns,
        correlation,
        signal,
        working_distance_m: None,
    });
    let trusted = fit.is_some_and(|f| f.correlation >= OFFSET_ROTATION_TRUST);
    if signal == OffsetSignal::Rotation
        && !trusted
        && let Some(by_image) =
            image_motion_offset(&windows, &motions, kinematics, depths, &offsets, step_ns)
    {
        return Some(by_image);
    }
    fit
}

/// [`estimate_time_offset`]'s image-motion search over the motions whose first frame has
/// a depth median (online, keep-last-1 delivery may lose a few): None with fewer than 8
/// of them, or without a correlation above 0.3.
fn image_motion_offset(
    windows: &[&[StampedPose]],
    motions: &[Isometry3<f64>],
    kinematics: &PoseHistory,
    depths: &DepthMedians,
    offsets: &[i64],
    step_ns: i64,
) -> Option<OffsetFit> {
    let (windows, motions, z): (Vec<&[StampedPose]>, Vec<Isometry3<f64>>, Vec<f64>) = windows
        .iter()
        .zip(motions)
        .filter_map(|(w, m)| Some((*w, *m, depths.at(w[0].stamp_ns)?)))
        .fold(
            (Vec::new(), Vec::new(), Vec::new()),
            |(mut a, mut b, mut c), (w, m, z)| {
                a.push(w);
                b.push(m);
                c.push(z);
                (a, b, c)
            },
        );
    if windows.len() < 8 {
        return None;
    }
    let z_median = median(&mut z.clone());
    let (near, far) = OFFSET_WORKING_DISTANCE_M;
    let distances: Vec<f64> = (0..OFFSET_WORKING_DISTANCE_STEPS)
        .map(|k| near * (far / near).powf(k as f64 / (OFFSET_WORKING_DISTANCE_STEPS - 1) as f64))
        .collect();
    let image: Vec<Vector3<f64>> = motions
        .iter()
        .zip(&z)
        .map(|(m, &z)| image_motion(m, z))
        .collect();
    let scores = scores_over_offsets(
        &windows,
        kinematics,
        offsets,
        &image,
        distances.len(),
        |d, i, k| image_motion(k, z[i] * distances[d] / z_median),
    );
    scores
        .iter()
        .zip(&distances)
        .filter_map(|(s, &d)| {
            best_offset(s, step_ns).map(|(offset_ns, correlation)| OffsetFit {
                offset_ns,
                correlation,
                signal: OffsetSignal::ImageMotion,
                working_distance_m: Some(d),
            })
        })
        .max_by(|a, b| a.correlation.total_cmp(&b.correlation))
}

/// For each of `variants` kinematic signals, the correlation of the tracked motions'
/// signals (`image`, one per window) with `kinematic(variant, window, motion)` at each
/// offset. Each kinematic motion is interpolated once per offset. Only offsets at which
/// at least 90 % of the windows are covered are scored: every offset must be scored on
/// (nearly) the same motions to be comparable.
fn scores_over_offsets(
    windows: &[&[StampedPose]],
    kinematics: &PoseHistory,
    offsets: &[i64],
    image: &[Vector3<f64>],
    variants: usize,
    kinematic: impl Fn(usize, usize, &Isometry3<f64>) -> Vector3<f64>,
) -> Vec<Vec<(i64, f64)>> {
    let gap = OFFSET_MOTION_GAP;
    let mut scores = vec![Vec::new(); variants];
    for &offset in offsets {
        let covered: Vec<(usize, Isometry3<f64>)> = windows
            .iter()
            .enumerate()
            .filter_map(|(i, w)| {
                kinematics
                    .relative(w[0].stamp_ns + offset, w[gap].stamp_ns + offset)
                    .map(|k| (i, k))
            })
            .collect();
        if covered.len() * 10 < windows.len() * 9 {
            continue;
        }
        let b: Vec<Vector3<f64>> = covered.iter().map(|&(i, _)| image[i]).collect();
        for (v, row) in scores.iter_mut().enumerate() {
            let a: Vec<Vector3<f64>> = covered.iter().map(|(i, k)| kinematic(v, *i, k)).collect();
            if let Some(c) = vector_correlation(&a, &b) {
                row.push((offset, c));
            }
        }
    }
    scores
}

/// The best-scoring offset, refined by a parabola through it and its neighbours when both
/// were scored one step away; None when the best correlation is not above 0.3.
fn best_offset(scores: &[(i64, f64)], step_ns: i64) -> Option<(i64, f64)> {
    let (best, &(off, c)) = scores
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.1.total_cmp(&b.1.1))?;
    if c.is_nan() || c <= 0.3 {
        return None;
    }
    let refined = match (
        best.checked_sub(1).and_then(|i| scores.get(i)),
        scores.get(best + 1),
    ) {
        (Some(&(o0, c0)), Some(&(o2, c2))) if off - o0 == step_ns && o2 - off == step_ns => {
            let den = c0 - 2.0 * c + c2;
            if den < 0.0 {
                off + ((0.5 * (c0 - c2) / den) * step_ns as f64).round() as i64
            } else {
                off
            }
        }
        _ => off,
    };
    Some((refined, c))
}

/// Centred vector correlation of two equally long vector series (1 = same up to a
/// positive scale); None when either does not vary.
pub fn vector_correlation(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Option<f64> {
    let n = a.len();
    if n < 3 {
        return None;
    }
    let ma = a.iter().sum::<Vector3<f64>>() / n as f64;
    let mb = b.iter().sum::<Vector3<f64>>() / n as f64;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        let (x, y) = (x - ma, y - mb);
        sab += x.dot(&y);
        saa += x.norm_squared();
        sbb += y.norm_squared();
    }
    (saa > 0.0 && sbb > 0.0).then(|| sab / (saa * sbb).sqrt())
}
