//! DDSO (paper §II.C): the metric scale of relative depth from robot kinematics. For each
//! pair of consecutive tracked frames, the kinematic camera motion between the two image
//! stamps (SE(3)-interpolated from the kinematic pose stream, shifted by the time offset
//! between kinematics and video) gives `r_i = ‖ᴿt‖ / ‖ᴵt‖`; the ratios are filtered over
//! a sliding window of N pairs.
//!
//! The paper's eq. 10 writes `exp(mean(log10 r))`, which mixes bases: for constant ratios
//! r it returns r^(1/ln 10) ≈ r^0.434, not r. The intended filter — a moving average under
//! a multiplicative error model — is the geometric mean `exp(mean(ln r))`, implemented
//! here. Pairs whose kinematic translation is below a gate
//! (the ratio of two tiny, noisy norms is meaningless) are skipped, and ratios far from
//! the window's median in the log domain (MAD) are rejected as outliers.

use std::collections::VecDeque;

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
}

/// A bounded, time-ordered pose history with SE(3) interpolation.
#[derive(Debug, Clone)]
pub struct PoseHistory {
    poses: VecDeque<StampedPose>,
    capacity: usize,
}

impl PoseHistory {
    pub fn new(capacity: usize) -> Self {
        Self {
            poses: VecDeque::new(),
            capacity: capacity.max(2),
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
        let f = (stamp_ns - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns) as f64;
        let t = a
            .pose
            .translation
            .vector
            .lerp(&b.pose.translation.vector, f);
        let r = a.pose.rotation.slerp(&b.pose.rotation, f);
        Some(Isometry3::from_parts(Translation3::from(t), r))
    }

    /// Motion between two stamps in the camera frame of the first (`P(t0)⁻¹ · P(t1)`).
    pub fn relative(&self, t0: i64, t1: i64) -> Option<Isometry3<f64>> {
        Some(self.at(t0)?.inverse() * self.at(t1)?)
    }

    pub fn iter(&self) -> impl Iterator<Item = &StampedPose> {
        self.poses.iter()
    }
}

/// DDSO settings.
#[derive(Debug, Clone, PartialEq)]
pub struct DdsoConfig {
    /// N: frame pairs in the sliding window.
    pub window: usize,
    /// Baseline: each frame's ratio is taken over the most recent earlier frame from
    /// which the kinematic translation is at least this (metres), at most `max_span`
    /// frames back; when even that is shorter, the frame is skipped (scope still). The
    /// paper pairs consecutive frames, but their tracked translation (~0.1 mm at 25 fps)
    /// is so small that tracking noise inflates its norm: their geometric mean came out
    /// 1.6–2.1× the true scale on simulated footage (`tests/sim_scale.rs` prints it).
    pub min_translation_m: f64,
    pub max_span: usize,
    /// Ratios further than this many robust σ (1.4826·MAD of ln r) from the window's
    /// median are rejected.
    pub outlier_sigmas: f64,
    /// Fewest accepted ratios for a valid estimate.
    pub min_ratios: usize,
    /// Added to image stamps to look up kinematics (positive: kinematics stamped late).
    pub time_offset_ns: i64,
}

impl Default for DdsoConfig {
    fn default() -> Self {
        Self {
            window: 40,
            min_translation_m: 1e-3,
            max_span: 25,
            outlier_sigmas: 3.0,
            min_ratios: 15,
            time_offset_ns: 0,
        }
    }
}

impl DdsoConfig {
    pub fn validate(&self) -> Result<(), DdsoError> {
        if self.max_span == 0 {
            return Err(DdsoError::Config("max_span must be at least 1".into()));
        }
        if self.window < 2 || self.min_ratios == 0 || self.min_ratios > self.window {
            return Err(DdsoError::Config(format!(
                "window {} and min_ratios {} must satisfy 1 ≤ min_ratios ≤ window, window ≥ 2",
                self.window, self.min_ratios
            )));
        }
        if !(self.min_translation_m >= 0.0 && self.outlier_sigmas > 0.0) {
            return Err(DdsoError::Config(format!(
                "min_translation_m {} must be ≥ 0 and outlier_sigmas {} > 0",
                self.min_translation_m, self.outlier_sigmas
            )));
        }
        Ok(())
    }
}

/// One frame pair's raw measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairRatio {
    /// Stamp of the later image of the pair.
    pub stamp_ns: i64,
    /// Frames between the two images of the pair (1 = consecutive).
    pub span: usize,
    /// ‖ᴿt‖ (m) and ‖ᴵt‖ (depth units).
    pub kinematic: f64,
    pub image: f64,
}

impl PairRatio {
    /// The ratio, or None when the pair is gated out (too little kinematic motion, or a
    /// zero image translation).
    pub fn ratio(&self, cfg: &DdsoConfig) -> Option<f64> {
        let r = self.kinematic / self.image;
        (self.kinematic >= cfg.min_translation_m && r.is_finite() && r > 0.0).then_some(r)
    }
}

/// A scale estimate (the fields of `metriscope_msgs/ScaleEstimate`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub stamp_ns: i64,
    /// This pair's ratio; NaN when the pair was skipped (scope still).
    pub raw_ratio: f64,
    /// Geometric mean of the accepted ratios (the last one held while the scope is still).
    pub scale: f64,
    /// Ratios the filter used.
    pub window: u32,
    /// 1 − (relative standard error of the scale / 5 %), clamped to [0, 1].
    pub confidence: f64,
    pub valid: bool,
}

/// Geometric mean of `ratios` after log-domain outlier rejection: (scale, used, relative
/// standard error). None when nothing is left.
pub fn geometric_mean(ratios: &[f64], outlier_sigmas: f64) -> Option<(f64, usize, f64)> {
    let mut logs: Vec<f64> = ratios.iter().map(|r| r.ln()).collect();
    if logs.is_empty() {
        return None;
    }
    let mut sorted = logs.clone();
    sorted.sort_by(f64::total_cmp);
    let med = sorted[sorted.len() / 2];
    let mut dev: Vec<f64> = sorted.iter().map(|l| (l - med).abs()).collect();
    dev.sort_by(f64::total_cmp);
    // A floor keeps identical ratios (MAD 0) from rejecting everything else.
    let sigma = (1.4826 * dev[dev.len() / 2]).max(1e-3);
    logs.retain(|l| (l - med).abs() <= outlier_sigmas * sigma);
    let n = logs.len();
    if n == 0 {
        return None;
    }
    let mean = logs.iter().sum::<f64>() / n as f64;
    let var = if n > 1 {
        logs.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    Some((mean.exp(), n, (var / n as f64).sqrt()))
}

fn confidence(rel_se: f64, used: usize, cfg: &DdsoConfig) -> f64 {
    if used < cfg.min_ratios {
        return 0.0;
    }
    (1.0 - rel_se / 0.05).clamp(0.0, 1.0)
}

/// Causal filter: each estimate uses the last N pairs (up to and including its own).
#[derive(Debug, Clone)]
pub struct OnlineFilter {
    cfg: DdsoConfig,
    pairs: VecDeque<Option<f64>>,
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

    pub fn push(&mut self, pair: &PairRatio) -> Estimate {
        let r = pair.ratio(&self.cfg);
        self.pairs.push_back(r);
        while self.pairs.len() > self.cfg.window {
            self.pairs.pop_front();
        }
        let est = match r {
            // Scope still: hold the last estimate, marked by a NaN raw ratio.
            None => match self.last {
                Some(l) => Estimate {
                    stamp_ns: pair.stamp_ns,
                    raw_ratio: f64::NAN,
                    ..l
                },
                None => Estimate {
                    stamp_ns: pair.stamp_ns,
                    raw_ratio: f64::NAN,
                    scale: f64::NAN,
                    window: 0,
                    confidence: 0.0,
                    valid: false,
                },
            },
            Some(r) => {
                let rs: Vec<f64> = self.pairs.iter().flatten().copied().collect();
                estimate(pair.stamp_ns, r, &rs, &self.cfg)
            }
        };
        if r.is_some() {
            self.last = Some(est);
        }
        est
    }
}

fn estimate(stamp_ns: i64, raw: f64, ratios: &[f64], cfg: &DdsoConfig) -> Estimate {
    match geometric_mean(ratios, cfg.outlier_sigmas) {
        Some((scale, used, se)) => Estimate {
            stamp_ns,
            raw_ratio: raw,
            scale,
            window: used as u32,
            confidence: confidence(se, used, cfg),
            valid: used >= cfg.min_ratios,
        },
        None => Estimate {
            stamp_ns,
            raw_ratio: raw,
            scale: f64::NAN,
            window: 0,
            confidence: 0.0,
            valid: false,
        },
    }
}

/// Offline (non-causal) filter: each pair's estimate uses the N pairs centred on it
/// (clipped at the ends of the sequence). Still pairs hold the nearest earlier estimate.
pub fn offline(pairs: &[PairRatio], cfg: &DdsoConfig) -> Result<Vec<Estimate>, DdsoError> {
    cfg.validate()?;
    let ratios: Vec<Option<f64>> = pairs.iter().map(|p| p.ratio(cfg)).collect();
    let half = cfg.window / 2;
    let mut out: Vec<Estimate> = Vec::with_capacity(pairs.len());
    for (i, p) in pairs.iter().enumerate() {
        let lo = i.saturating_sub(half);
        let hi = (lo + cfg.window).min(pairs.len());
        let lo = hi.saturating_sub(cfg.window);
        let window: Vec<f64> = ratios[lo..hi].iter().flatten().copied().collect();
        let e = match ratios[i] {
            Some(r) => estimate(p.stamp_ns, r, &window, cfg),
            None => {
                let mut e = out
                    .iter()
                    .rev()
                    .find(|e| !e.raw_ratio.is_nan())
                    .copied()
                    .unwrap_or_else(|| estimate(p.stamp_ns, f64::NAN, &window, cfg));
                e.stamp_ns = p.stamp_ns;
                e.raw_ratio = f64::NAN;
                e
            }
        };
        out.push(e);
    }
    Ok(out)
}

/// One ratio per tracked frame (from the second on): the pair ends at that frame and
/// starts at the most recent earlier frame that gives a kinematic baseline of at least
/// `cfg.min_translation_m`, at most `cfg.max_span` frames back (else the frame's own
/// predecessor, which the ratio gate then skips). Kinematics are looked up at the image
/// stamps shifted by `time_offset_ns`; frames they do not cover are left out.
pub fn pair_ratios(
    tracked: &[StampedPose],
    kinematics: &PoseHistory,
    time_offset_ns: i64,
    cfg: &DdsoConfig,
) -> Vec<PairRatio> {
    (1..tracked.len())
        .filter_map(|i| ratio_at(tracked, i, kinematics, time_offset_ns, cfg))
        .collect()
}

/// The pair of [`pair_ratios`] that ends at frame `i`.
pub fn ratio_at(
    tracked: &[StampedPose],
    i: usize,
    kinematics: &PoseHistory,
    time_offset_ns: i64,
    cfg: &DdsoConfig,
) -> Option<PairRatio> {
    let end = tracked.get(i)?;
    let k_end = kinematics.at(end.stamp_ns + time_offset_ns)?;
    let mut chosen = None;
    for j in (i.saturating_sub(cfg.max_span)..i).rev() {
        let Some(k_start) = kinematics.at(tracked[j].stamp_ns + time_offset_ns) else {
            break;
        };
        let kin = (k_start.inverse() * k_end).translation.vector.norm();
        chosen = Some((j, kin));
        if kin >= cfg.min_translation_m {
            break;
        }
    }
    let (j, kin) = chosen?;
    let img = (tracked[j].pose.inverse() * end.pose)
        .translation
        .vector
        .norm();
    Some(PairRatio {
        stamp_ns: end.stamp_ns,
        span: i - j,
        kinematic: kin,
        image: img,
    })
}

/// Frames between the two poses of each motion `estimate_time_offset` compares: over
/// one frame the tracked rotation is mostly noise; over five (200 ms at 25 fps) it is a
/// clean signal that still changes within a frame period. With network depth, 3 frames
/// put a simulated cavity (whose correlation curve is flat) at 81.5 ms for a true 50;
/// 5 frames at 51.7 ms (`tests/network_scale.rs`).
pub const OFFSET_MOTION_GAP: usize = 5;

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
/// does not matter. Returns (offset, correlation); None when the motion does not vary
/// enough to tell.
pub fn estimate_time_offset(
    tracked: &[StampedPose],
    kinematics: &PoseHistory,
    max_offset_ns: i64,
    step_ns: i64,
) -> Option<(i64, f64)> {
    let gap = OFFSET_MOTION_GAP;
    if step_ns <= 0 || max_offset_ns < 0 || tracked.len() < 8 + gap {
        return None;
    }
    let motions: Vec<Isometry3<f64>> = tracked
        .windows(gap + 1)
        .map(|w| w[0].pose.inverse() * w[gap].pose)
        .collect();
    // Rotation carries the timing when the kinematics turn by more than ~0.05° per
    // motion on average (the tracked rotation's noise is smaller than that).
    let kinematic_rotation = {
        let (sum, n) = tracked
            .windows(gap + 1)
            .filter_map(|w| kinematics.relative(w[0].stamp_ns, w[gap].stamp_ns))
            .fold((0.0, 0usize), |(s, n), k| (s + k.rotation.angle(), n + 1));
        if n == 0 {
            return None;
        }
        sum / n as f64
    };
    let use_rotation = kinematic_rotation > 1e-3;
    let signal = |m: &Isometry3<f64>| -> Vector3<f64> {
        if use_rotation {
            m.rotation.scaled_axis()
        } else {
            m.translation.vector
        }
    };
    let image: Vec<Vector3<f64>> = motions.iter().map(signal).collect();
    let corr_at = |offset: i64| -> Option<f64> {
        let mut a = Vec::new();
        let mut b = Vec::new();
        for (w, im) in tracked.windows(gap + 1).zip(&image) {
            if let Some(k) = kinematics.relative(w[0].stamp_ns + offset, w[gap].stamp_ns + offset) {
                a.push(signal(&k));
                b.push(*im);
            }
        }
        // Every offset must be scored on (nearly) the same motions to be comparable.
        (a.len() * 10 >= image.len() * 9)
            .then(|| vector_correlation(&a, &b))
            .flatten()
    };
    let steps = max_offset_ns / step_ns;
    let scores: Vec<(i64, f64)> = (-steps..=steps)
        .filter_map(|k| corr_at(k * step_ns).map(|c| (k * step_ns, c)))
        .collect();
    let (best, &(off, c)) = scores
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.1.total_cmp(&b.1.1))?;
    if c.is_nan() || c <= 0.3 {
        return None;
    }
    // Parabolic refinement when both neighbours were scored one step away.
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
fn vector_correlation(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Option<f64> {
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
