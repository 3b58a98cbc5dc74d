//! The kinematic stereo scale as the node runs it (`scale_source: kinematic_stereo`): a
//! scale for every frame, causal, from the images, the relative depth and the kinematics,
//! without the tracker's translations.
//!
//! Stereo ([`crate::kinematic_stereo`]) gives a scale only on frames with parallax, about
//! half of them, and it costs 65–190 ms a frame at 320×256 (ADR 0016), so it is tried on
//! every `stereo_every`-th frame. A frame without a stereo scale is *chained*: the
//! kinematic motion carries an earlier frame's scale to it through the two relative
//! depths ([`chain_scale`]). Chaining from the latest stereo frame, when there is one
//! within `chain_step` frames, keeps a frame at most one link from a stereo scale;
//! without one, the frame `chain_step` back is the link (longer chains then carry the
//! scale across a stretch without parallax).
//!
//! [`StereoStream`] is the node's logic without the middleware: frames wait until the
//! time offset is known (the DDSO stream's offset search gives it, or the configured
//! one) and the kinematics reach far enough past their stamp for the smoothing window.
//! ADR 0017 has the measurements.

use std::collections::VecDeque;

use metriscope_camera::Camera;
use nalgebra::{Isometry3, Point3};

use crate::kinematic_stereo::{
    MatchMiss, StereoConfig, StereoImage, StereoScale, frame_scale_or_miss,
};
use crate::{DdsoError, PoseHistory, StampedPose};

/// The stereo chain's settings: the shipped ones (`launch_configs/ddso_scale.params.yaml`).
/// Stereo's own, the reference frame's and the 5-frame link are ADR 0016's; stereo on
/// every third frame with the fixed link was chosen on the 34 tuning scenes (ADR 0017).
#[derive(Debug, Clone, PartialEq)]
pub struct StereoChainConfig {
    pub stereo: StereoConfig,
    /// Stereo is tried on every `stereo_every`-th frame (1: all); the others are chained.
    pub stereo_every: usize,
    /// The reference frame for stereo: an earlier frame at most `lookback` frames back
    /// and at least `min_baseline_m` away by the smoothed kinematics, the one whose motion
    /// moves the image most (its sideways translation plus a third of the axial one, the
    /// radial flow off-centre).
    pub lookback: usize,
    pub min_baseline_m: f64,
    /// The kinematics are smoothed over ± this many samples (jitter enters the scale in
    /// proportion to its share of the baseline).
    pub smoothing_samples: usize,
    /// A stereo frame and its reference need whole smoothing windows (the kinematics hold
    /// `smoothing_samples` on either side of both); at the start of the history the
    /// window shrinks, and one raw sample's jitter would enter every stereo frame that
    /// takes the first frames as reference.
    pub whole_window: bool,
    /// A stereo frame's reference must come at least this many frames after the previous
    /// stereo frame's reference (0: any). Without it the frame with the most motion is
    /// nearly always the oldest one held, and every stereo frame of a long pan shares it,
    /// so that the jitter of that one reference (a few % of the baseline) is in all of
    /// their scales and no median over frames averages it.
    pub reference_spacing: usize,
    /// Which of the candidate references a stereo frame takes.
    pub reference_rule: ReferenceRule,
    /// With a margin above 0, each candidate's motion is also read with the time offset
    /// `reference_offset_margin_ns` earlier and later, and a candidate whose baseline
    /// changes by more than `reference_max_offset_error` of itself (half the change, in
    /// image motion) is not taken. An offset wrong by δ changes a baseline by δ times
    /// the difference of the two frames' velocities: a frame where the scope has
    /// stopped, matched against one from while it moved, reads a scale that follows the
    /// offset's error, and the chain carries that scale through the stretch without
    /// parallax that follows. 0 (the default): no such test. 10 ms and 2 % put more
    /// tuning scenes within 3 % but gave a scale on fewer frames, and were no more
    /// accurate on a fresh block (ADR 0020).
    pub reference_offset_margin_ns: i64,
    pub reference_max_offset_error: f64,
    /// A candidate reference's baseline over the time between the two frames must be at
    /// least this (m/s; 0: any). The kinematics' drift adds its velocity times that time
    /// to the baseline, so its share of the baseline, and of the scale, is the drift's
    /// velocity over the scope's: slow baselines carry the most.
    pub min_reference_speed_m_per_s: f64,
    /// How far back a chained frame's link reaches (frames), and which frame it takes.
    pub chain_step: usize,
    pub link: ChainLink,
    /// With `vote_window` above 0, a frame's scale is the median of the scales of the
    /// stereo frames within this many frames back (its own included), each carried to it
    /// through links of `chain_step` and of `stereo_every` frames (the path with the
    /// fewest links); the single link above is used only where no stereo frame in the
    /// window reaches the frame. A vote keeps one stereo frame that is off (a jittered
    /// baseline) from being carried alone through every frame that chains from it.
    /// Links of a few frames see nearly the whole image in both frames; one long link
    /// sees only the part that stays in view, where the network's relative depth errs
    /// differently (direct links from each stereo frame measured worse). 0 (shipped): no
    /// vote. On the tuning scenes the latest stereo frame's scale was closer to each
    /// frame's truth than any vote's (a scene's stereo frames err together; ADR 0023).
    pub vote_window: usize,
    /// With `Some`, each frame's log scale is a Kalman filter's along its chain of
    /// `chain_step` links, in place of the link and the vote: the frame `chain_step`
    /// back carries its filtered scale here through the same link the chain uses, and a
    /// stereo frame's own scale updates it, weighed by the error its baseline predicts
    /// ([`StereoFilter`]). A short or slow baseline then moves the scale less than a
    /// long one, and consecutive stereo frames average instead of each one replacing
    /// the last. `None` (shipped): the latest stereo frame's scale is carried alone.
    pub filter: Option<StereoFilter>,
    /// Every `chain_stride`-th pixel in each direction is carried through the link, and
    /// at least `min_chain_pixels` must land on valid depth.
    pub chain_stride: usize,
    pub min_chain_pixels: usize,
    /// Specular highlights (any channel ≥ this, and `highlight_dilation` pixels around)
    /// are not matched: they move with the light.
    pub highlight_threshold: u16,
    pub highlight_dilation: usize,
    /// With `Some(r)`, a stereo frame whose previous frame has a scale searches only
    /// within a factor r of that scale and skips the coarse pass (cheaper: fewer
    /// hypotheses per pixel); `None` searches `stereo.search_range` around a coarse pass
    /// of its own, independent of the chain.
    pub prior_range: Option<f64>,
}

impl Default for StereoChainConfig {
    fn default() -> Self {
        Self {
            stereo: StereoConfig::default(),
            stereo_every: 3,
            lookback: 45,
            min_baseline_m: 0.003,
            smoothing_samples: 5,
            whole_window: true,
            reference_spacing: 3,
            reference_rule: ReferenceRule::MostMotion,
            reference_offset_margin_ns: 0,
            reference_max_offset_error: 0.02,
            min_reference_speed_m_per_s: 0.0,
            chain_step: 5,
            link: ChainLink::FixedStep,
            vote_window: 0,
            filter: None,
            chain_stride: 4,
            min_chain_pixels: 100,
            highlight_threshold: 245,
            highlight_dilation: 2,
            prior_range: None,
        }
    }
}

/// The variances of [`StereoChainConfig::filter`], in log scale (a fraction of the
/// scale). A stereo frame with kinematic baseline b (smoothed, metres) taken over dt
/// seconds has variance (jitter / b)² + (drift · dt / b)² + floor²: the jitter that
/// smoothing leaves in the two poses enters the scale as its share of the baseline, the
/// kinematics' drift as its velocity over the scope's, and the floor is the network's
/// and the matching's own. Each link adds `link_sigma`².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoFilter {
    /// The jitter left in a smoothed baseline (m).
    pub jitter_m: f64,
    /// The kinematics' drift velocity (m/s).
    pub drift_m_per_s: f64,
    /// A stereo frame's error on any baseline (fraction, above 0).
    pub floor: f64,
    /// What one link adds (fraction).
    pub link_sigma: f64,
}

impl StereoFilter {
    /// Read off the tuning scenes' stereo errors by baseline and speed (printout
    /// `stereo_error_by_baseline`, ADR 0023), not fitted further: 0.18 mm of jitter,
    /// 0.22 mm/s of drift, a 1 % floor, and 1 % a link. The node's defaults for its
    /// `stereo_filter_*` parameters; the filter itself is off (ADR 0024).
    pub const TUNED: Self = Self {
        jitter_m: 0.000_18,
        drift_m_per_s: 0.000_22,
        floor: 0.01,
        link_sigma: 0.01,
    };

    /// Refuses a negative or non-finite variance, and a floor of 0 (a stereo frame would
    /// then override the chain entirely, and two of them divide 0 by 0).
    pub fn validate(&self) -> Result<(), DdsoError> {
        let non_negative = |x: f64| x.is_finite() && x >= 0.0;
        if non_negative(self.jitter_m)
            && non_negative(self.drift_m_per_s)
            && non_negative(self.link_sigma)
            && self.floor.is_finite()
            && self.floor > 0.0
        {
            return Ok(());
        }
        Err(DdsoError::Config(format!(
            "stereo chain: stereo_filter_jitter (m), stereo_filter_drift (m/s) and \
             stereo_filter_link must be at least 0 and stereo_filter_floor above 0, not \
             {} m, {} m/s, {} and {}",
            self.jitter_m, self.drift_m_per_s, self.link_sigma, self.floor
        )))
    }

    /// A stereo frame's variance (log scale) for baseline `baseline_m` over `dt_s`.
    pub fn stereo_variance(&self, baseline_m: f64, dt_s: f64) -> f64 {
        (self.jitter_m / baseline_m).powi(2)
            + (self.drift_m_per_s * dt_s / baseline_m).powi(2)
            + self.floor.powi(2)
    }
}

/// Which earlier frame a chained frame takes its scale from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChainLink {
    /// The frame `chain_step` back (ADR 0016's chain): with stereo on every
    /// `stereo_every`-th frame, keep `stereo_every` and `chain_step` coprime, or some
    /// frames' chains never meet a stereo frame.
    FixedStep,
    /// The latest stereo frame at most `chain_step` back, else the frame `chain_step` back.
    LatestStereo,
    /// The frame `chain_step` back; where that one has no scale, the newest frame with
    /// one at most `chain_step` back. With stereo on a few frames the fixed step leaves
    /// the frames whose chain no stereo frame has reached without a scale (each stereo
    /// frame seeds one chain of `chain_step`); here every frame after the first scale
    /// has a frame to link to, and the chains that have one keep their long links.
    FixedStepOrNearest,
    /// Every frame at most `chain_step` back that has a scale, each carried here through
    /// its own link, and the mean of their log scales. With one link `chain_step` back
    /// the frames form `chain_step` interleaved chains, each seeded by its own stereo
    /// frame and carrying that frame's error: consecutive frames then take scales a few
    /// percent apart (a depth that breathes from frame to frame, which fusion reads as
    /// motion along the axis). Here the chains mix, and the frames with no scale of their
    /// own chain get one from their neighbours. It costs up to `chain_step` links a frame.
    RecentMean,
}

impl std::str::FromStr for ChainLink {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "fixed_step" => Ok(Self::FixedStep),
            "latest_stereo" => Ok(Self::LatestStereo),
            "fixed_step_or_nearest" => Ok(Self::FixedStepOrNearest),
            "recent_mean" => Ok(Self::RecentMean),
            other => Err(format!(
                "chain_link must be fixed_step, latest_stereo, fixed_step_or_nearest or \
                 recent_mean, not {other:?}"
            )),
        }
    }
}

/// Which earlier frame a stereo frame is matched against, among those within `lookback`,
/// `min_baseline_m` away and `reference_spacing` after the last reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReferenceRule {
    /// The one whose motion moves the image most (ADR 0016).
    MostMotion,
    /// The oldest: the references advance with the stereo frames, and the choice does
    /// not depend on the kinematics' noise beyond the `min_baseline_m` test.
    Oldest,
}

impl std::str::FromStr for ReferenceRule {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "most_motion" => Ok(Self::MostMotion),
            "oldest" => Ok(Self::Oldest),
            other => Err(format!(
                "stereo_reference_rule must be most_motion or oldest, not {other:?}"
            )),
        }
    }
}

/// The greatest common divisor.
fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

impl StereoChainConfig {
    pub fn validate(&self) -> Result<(), DdsoError> {
        let bad = |what: &str| Err(DdsoError::Config(format!("stereo chain: {what}")));
        if self.stereo_every == 0 {
            return bad("stereo_every must be at least 1");
        }
        if self.lookback == 0 || self.chain_step == 0 || self.chain_stride == 0 {
            return bad("lookback, chain_step and chain_stride must be at least 1");
        }
        if !(self.min_baseline_m.is_finite() && self.min_baseline_m > 0.0) {
            return bad("min_baseline must be a positive length (m)");
        }
        if self.link == ChainLink::FixedStep
            && self.stereo_every > 1
            && gcd(self.stereo_every, self.chain_step) != 1
        {
            return Err(DdsoError::Config(format!(
                "stereo chain: with chain_link fixed_step, stereo_every ({}) and chain_step \
                 ({}) must have no common factor, or the frames between never chain from a \
                 stereo frame",
                self.stereo_every, self.chain_step
            )));
        }
        if self.reference_offset_margin_ns < 0
            || !(self.reference_max_offset_error.is_finite()
                && self.reference_max_offset_error > 0.0)
        {
            return bad("stereo_reference_offset_margin must be at least 0 and \
                 stereo_reference_max_offset_error a positive fraction");
        }
        if !(self.min_reference_speed_m_per_s.is_finite()
            && self.min_reference_speed_m_per_s >= 0.0)
        {
            return bad("stereo_min_reference_speed must be at least 0 (m/s)");
        }
        if !(self.stereo.position_ridge.is_finite() && self.stereo.position_ridge >= 0.0) {
            return bad("stereo_position_ridge must be at least 0");
        }
        if let Some(r) = self.prior_range
            && !(r.is_finite() && r > 1.0)
        {
            return Err(DdsoError::Config(format!(
                "stereo chain: stereo_prior_range must be a factor above 1, not {r}"
            )));
        }
        if let Some(f) = &self.filter {
            f.validate()?;
            if self.link != ChainLink::FixedStep {
                return bad("stereo_filter carries each frame's scale along fixed_step \
                     links; set chain_link: fixed_step");
            }
            if self.vote_window > 0 {
                return bad(
                    "stereo_filter and stereo_vote_window are two ways to combine \
                     stereo frames; set one",
                );
            }
        }
        if self.highlight_threshold > 256 {
            return bad("highlight_threshold must be 0–256 (256: no highlight mask)");
        }
        Ok(())
    }
}

/// The scale of frame t carried from frame j, in the unit `t_to_j`'s translation and
/// `scale_j` share (metres for the node; any consistent unit). Per pixel p of t (every
/// `stride`-th) at relative depth d: the point at scale s_t is s_t·d·ray(p), moved into
/// frame j by T = (R, t) it lies at depth s_t·(R q).z + t_z with q = d·ray(p), and that
/// must be `scale_j` times frame j's relative depth where it lands. So each pixel gives
/// s_t = (s_j·d_j − t_z) / (R q).z, and the scale is their median. Where it lands depends
/// on s_t itself: it is placed with `guess` (the previous frame's scale is within a
/// percent or two). None with fewer than `min_pixels` pixels landing on valid depth.
#[allow(clippy::too_many_arguments)]
pub fn chain_scale(
    cam: &Camera,
    depth_t: &[f32],
    depth_j: &[f32],
    t_to_j: &Isometry3<f64>,
    scale_j: f64,
    guess: f64,
    stride: usize,
    min_pixels: usize,
) -> Option<f64> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    if depth_t.len() != w * h || depth_j.len() != w * h || w < 5 || h < 5 || stride == 0 {
        return None;
    }
    let mut ratios = Vec::new();
    for v in (2..h - 2).step_by(stride) {
        for u in (2..w - 2).step_by(stride) {
            let d = f64::from(depth_t[v * w + u]);
            if !(d.is_finite() && d > 0.0) {
                continue;
            }
            let rq = t_to_j.rotation * cam.unproject(u as f64, v as f64, d).coords;
            if rq.z <= 0.0 {
                continue;
            }
            let x = rq * guess + t_to_j.translation.vector;
            let Some((pu, pv)) = cam.project(&Point3::from(x)) else {
                continue;
            };
            let (iu, iv) = (pu.round() as i64, pv.round() as i64);
            if iu < 0 || iv < 0 || iu >= w as i64 || iv >= h as i64 {
                continue;
            }
            let dj = f64::from(depth_j[iv as usize * w + iu as usize]);
            if dj.is_finite() && dj > 0.0 {
                ratios.push((scale_j * dj - t_to_j.translation.vector.z) / rq.z);
            }
        }
    }
    if ratios.len() < min_pixels.max(1) {
        return None;
    }
    let mid = ratios.len() / 2;
    let (_, m, _) = ratios.select_nth_unstable_by(mid, f64::total_cmp);
    Some(*m).filter(|m| m.is_finite() && *m > 0.0)
}

/// The median (the mean of the middle two of an even count); None when empty.
fn median_of(values: &mut [f64]) -> Option<f64> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    values.sort_unstable_by(f64::total_cmp);
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    })
}

/// One frame for the chain: its image prepared for matching and its relative depth.
#[derive(Debug, Clone)]
pub struct StereoFrame {
    pub stamp_ns: i64,
    pub image: StereoImage,
    pub depth: Vec<f32>,
}

impl StereoFrame {
    /// From an RGB8 image and its relative depth (same size), highlights as `cfg` says.
    pub fn new(
        stamp_ns: i64,
        rgb: &[u8],
        depth: Vec<f32>,
        width: usize,
        height: usize,
        cfg: &StereoChainConfig,
    ) -> Result<Self, DdsoError> {
        if depth.len() != width * height {
            return Err(DdsoError::Config(format!(
                "stereo chain: the depth stamped {stamp_ns} ns has {} pixels, its image \
                 {width}×{height}",
                depth.len()
            )));
        }
        Ok(Self {
            stamp_ns,
            image: StereoImage::from_rgb8(
                rgb,
                width,
                height,
                cfg.highlight_threshold,
                cfg.highlight_dilation,
            )?,
            depth,
        })
    }
}

/// Where a frame's scale came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ScaleSource {
    /// Its own kinematic stereo, against the frame stamped `reference_ns`.
    Stereo {
        reference_ns: i64,
        stereo: StereoScale,
    },
    /// Carried from the frame stamped `from_ns`.
    Chained { from_ns: i64 },
    /// The median of `stereo_frames` stereo frames' scales carried to it (`vote_window`),
    /// the newest stamped `newest_ns`.
    Voted { stereo_frames: u32, newest_ns: i64 },
}

/// Why a frame that stereo was tried on (every `stereo_every`-th) has no stereo scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StereoMiss {
    /// The kinematics do not hold a whole smoothing window about the frame
    /// (`whole_window`).
    PartialWindow,
    /// No earlier frame passed the reference rules.
    NoReference(ReferenceMiss),
    /// A reference was found; matching against it failed.
    Matching(MatchMiss),
}

/// The first of the reference rules ([`StereoChainConfig`]) that left no candidate, in
/// the order they are applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReferenceMiss {
    /// No earlier frame is held within `lookback` (the sequence's start).
    NoEarlierFrame,
    /// Every one comes less than `reference_spacing` frames after the previous stereo
    /// frame's reference.
    Spacing,
    /// The kinematics (whole smoothing windows) cover none of them.
    NoKinematics,
    /// None is `min_baseline_m` away; the longest baseline there was (m).
    Baseline { longest_m: f64 },
    /// None moved at `min_reference_speed_m_per_s`.
    Speed,
    /// None kept its baseline with the offset `reference_offset_margin_ns` off.
    OffsetMargin,
}

impl std::fmt::Display for StereoMiss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::PartialWindow => {
                write!(
                    f,
                    "the kinematics do not hold a whole smoothing window here"
                )
            }
            Self::NoReference(ReferenceMiss::NoEarlierFrame) => {
                write!(f, "no earlier frame within the lookback")
            }
            Self::NoReference(ReferenceMiss::Spacing) => write!(
                f,
                "every earlier frame is too close to the previous stereo frame's reference"
            ),
            Self::NoReference(ReferenceMiss::NoKinematics) => {
                write!(f, "the kinematics cover no earlier frame")
            }
            Self::NoReference(ReferenceMiss::Baseline { longest_m }) => write!(
                f,
                "no earlier frame is far enough (the longest baseline {:.2} mm)",
                longest_m * 1e3
            ),
            Self::NoReference(ReferenceMiss::Speed) => {
                write!(f, "no earlier frame's baseline is fast enough")
            }
            Self::NoReference(ReferenceMiss::OffsetMargin) => write!(
                f,
                "no earlier frame's baseline holds with the time offset off by the margin"
            ),
            Self::Matching(MatchMiss::NoDepth) => write!(f, "the depth has no valid pixel"),
            Self::Matching(MatchMiss::Coarse(t)) => write!(
                f,
                "the coarse pass matched {} of {} pixels",
                t.matched,
                t.tried()
            ),
            Self::Matching(MatchMiss::TooFewPixels(t)) => write!(
                f,
                "{} of {} pixels matched ({} flat, {} glare, {} weak, {} ambiguous, {} \
                 without parallax, {} at the search's edge, {} out of view)",
                t.matched,
                t.tried(),
                t.flat,
                t.glare,
                t.weak,
                t.ambiguous,
                t.no_parallax,
                t.at_search_edge,
                t.out_of_view
            ),
        }
    }
}

/// One frame's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameScale {
    pub stamp_ns: i64,
    /// Metric depth / relative depth (at the frame's median relative depth); None where
    /// neither stereo nor a link gave one (no parallax yet, kinematics not covering it).
    pub scale: Option<f64>,
    pub source: Option<ScaleSource>,
    /// Frames since the last stereo scale (0 on a stereo frame).
    pub links: u32,
    /// With `vote_window`, how many stereo frames' scales the scale is the median of (its
    /// own included); 0 without a vote (a stereo frame's scale is then its own).
    pub votes: u32,
    /// With `filter`, the filter's standard deviation of the log scale (a fraction of
    /// the scale); a stereo frame's scale is then the filtered one, its own in `source`.
    pub sigma: Option<f64>,
    /// On a frame stereo was tried on and gave no scale, why.
    pub stereo_miss: Option<StereoMiss>,
}

impl FrameScale {
    /// Its own stereo scale (NaN when it has none: chained, or no scale at all).
    pub fn stereo_scale(&self) -> f64 {
        match self.source {
            Some(ScaleSource::Stereo { stereo, .. }) => stereo.scale,
            _ => f64::NAN,
        }
    }

    /// Frames since the last stereo scale (0 without a scale).
    pub fn window(&self) -> u32 {
        if self.scale.is_some() { self.links } else { 0 }
    }

    /// 1 / (1 + links) with a scale (each link adds the depth's frame-to-frame error),
    /// 0 without one.
    pub fn confidence(&self) -> f64 {
        if self.scale.is_some() {
            1.0 / (1.0 + f64::from(self.links))
        } else {
            0.0
        }
    }
}

/// A frame the chain keeps for later references and links.
#[derive(Debug)]
struct Held {
    frame: StereoFrame,
    index: usize,
    scale: Option<f64>,
    /// Its own stereo scale, where it has one.
    stereo_scale: Option<f64>,
    /// With `vote_window`: the stereo scales carried to it, by stereo frame.
    votes: Vec<Vote>,
    /// With `filter`: the filter's log scale and its variance.
    filtered: Option<(f64, f64)>,
}

/// A stereo frame's scale carried to a later frame.
#[derive(Debug, Clone, Copy)]
struct Vote {
    /// The stereo frame's index and stamp.
    origin: usize,
    origin_ns: i64,
    log_scale: f64,
    links: u32,
}

/// The causal chain over frames given in stamp order, with the kinematics and the time
/// offset (added to image stamps) to read the motion with.
#[derive(Debug)]
pub struct StereoChain {
    cam: Camera,
    cfg: StereoChainConfig,
    /// Stereo's settings when it searches around a prior (`prior_range`).
    prior_stereo: Option<StereoConfig>,
    held: VecDeque<Held>,
    next_index: usize,
    last_stereo_index: Option<usize>,
    /// The index of the last stereo frame's reference.
    last_reference_index: Option<usize>,
}

impl StereoChain {
    pub fn new(cam: Camera, cfg: StereoChainConfig) -> Result<Self, DdsoError> {
        cfg.validate()?;
        let prior_stereo = cfg.prior_range.map(|range| StereoConfig {
            search_range: range,
            ..cfg.stereo.clone()
        });
        Ok(Self {
            cam,
            cfg,
            prior_stereo,
            held: VecDeque::new(),
            next_index: 0,
            last_stereo_index: None,
            last_reference_index: None,
        })
    }

    pub fn config(&self) -> &StereoChainConfig {
        &self.cfg
    }

    pub fn camera(&self) -> &Camera {
        &self.cam
    }

    /// Frame `frame`'s scale. `kinematics` must reach `smoothing_samples` past its stamp
    /// + `offset_ns` for the smoothing to be whole (a stream waits for that).
    pub fn push(
        &mut self,
        frame: StereoFrame,
        kinematics: &PoseHistory,
        offset_ns: i64,
    ) -> Result<FrameScale, DdsoError> {
        let (w, h) = (self.cam.width as usize, self.cam.height as usize);
        if frame.image.width() != w || frame.image.height() != h || frame.depth.len() != w * h {
            return Err(DdsoError::Config(format!(
                "stereo chain: the frame stamped {} ns is {}×{}, the camera {w}×{h}",
                frame.stamp_ns,
                frame.image.width(),
                frame.image.height()
            )));
        }
        if let Some(last) = self.held.back()
            && frame.stamp_ns <= last.frame.stamp_ns
        {
            return Err(DdsoError::OutOfOrder {
                stamp: frame.stamp_ns,
                previous: last.frame.stamp_ns,
            });
        }
        let index = self.next_index;
        self.next_index += 1;
        let half = self.cfg.smoothing_samples;
        let at = frame.stamp_ns + offset_ns;
        let motion_at = |j: &Held, shift_ns: i64| {
            kinematics.smoothed_relative(
                j.frame.stamp_ns + offset_ns + shift_ns,
                at + shift_ns,
                half,
            )
        };
        let motion_to = |j: &Held| motion_at(j, 0);
        let whole = |stamp_ns: i64| {
            !self.cfg.whole_window || kinematics.whole_window_at(stamp_ns + offset_ns, half)
        };
        let stereo_motion_to = |j: &Held, shift_ns: i64| {
            if whole(j.frame.stamp_ns) {
                motion_at(j, shift_ns)
            } else {
                None
            }
        };

        let mut result = FrameScale {
            stamp_ns: frame.stamp_ns,
            scale: None,
            source: None,
            links: self
                .last_stereo_index
                .map_or(u32::MAX, |s| (index - s).min(u32::MAX as usize) as u32),
            votes: 0,
            sigma: None,
            stereo_miss: None,
        };
        let previous_scale = self
            .held
            .back()
            .filter(|p| p.index + 1 == index)
            .and_then(|p| p.scale);
        let prior = self.prior_stereo.as_ref().zip(previous_scale);
        let stereo_cfg = prior.map_or(&self.cfg.stereo, |p| p.0);
        let mut reference_index = None;
        // The stereo frame's smoothed baseline (m) and the time to its reference (s).
        let mut stereo_baseline = None;
        let attempt = if !index.is_multiple_of(self.cfg.stereo_every) {
            None
        } else if !whole(frame.stamp_ns) {
            Some(Err(StereoMiss::PartialWindow))
        } else {
            Some(
                match self.reference(index, frame.stamp_ns, &stereo_motion_to) {
                    Err(miss) => Err(StereoMiss::NoReference(miss)),
                    Ok((reference, motion)) => frame_scale_or_miss(
                        &self.cam,
                        &frame.image,
                        &frame.depth,
                        &reference.frame.image,
                        &motion,
                        prior.map(|p| p.1),
                        stereo_cfg,
                    )?
                    .map(|stereo| (reference, motion, stereo))
                    .map_err(StereoMiss::Matching),
                },
            )
        };
        if let Some(Err(miss)) = attempt {
            result.stereo_miss = Some(miss);
        }
        if let Some(Ok((reference, motion, stereo))) = attempt {
            result.scale = Some(stereo.scale);
            result.source = Some(ScaleSource::Stereo {
                reference_ns: reference.frame.stamp_ns,
                stereo,
            });
            result.links = 0;
            reference_index = Some(reference.index);
            stereo_baseline = Some((
                motion.translation.vector.norm(),
                (frame.stamp_ns - reference.frame.stamp_ns) as f64 * 1e-9,
            ));
        }
        if reference_index.is_some() {
            self.last_reference_index = reference_index;
        }
        let stereo_scale = result.scale;
        let votes = if self.cfg.vote_window > 0 {
            self.vote(index, &frame, previous_scale, &motion_to, &mut result)
        } else {
            Vec::new()
        };
        let filtered = self.cfg.filter.and_then(|f| {
            let measured = stereo_scale
                .zip(stereo_baseline)
                .map(|(s, (b, dt))| (s.ln(), f.stereo_variance(b, dt)));
            self.filter(
                index,
                &frame,
                &f,
                measured,
                previous_scale,
                &motion_to,
                &mut result,
            )
        });
        if result.scale.is_none()
            && self.cfg.filter.is_none()
            && self.cfg.link == ChainLink::RecentMean
        {
            let mut logs = Vec::new();
            let mut newest_ns = None;
            for j in self
                .held
                .iter()
                .rev()
                .take_while(|j| index - j.index <= self.cfg.chain_step)
            {
                let (Some(scale_j), Some(motion)) = (j.scale, motion_to(j)) else {
                    continue;
                };
                if let Some(s) = chain_scale(
                    &self.cam,
                    &frame.depth,
                    &j.frame.depth,
                    &motion,
                    scale_j,
                    previous_scale.unwrap_or(scale_j),
                    self.cfg.chain_stride,
                    self.cfg.min_chain_pixels,
                ) {
                    logs.push(s.ln());
                    newest_ns.get_or_insert(j.frame.stamp_ns);
                }
            }
            if let Some(from_ns) = newest_ns {
                result.scale = Some((logs.iter().sum::<f64>() / logs.len() as f64).exp());
                result.source = Some(ScaleSource::Chained { from_ns });
            }
        } else if result.scale.is_none()
            && self.cfg.filter.is_none()
            && let Some((from, scale_j)) = self.link(index)
            && let Some(motion) = motion_to(from)
        {
            let guess = previous_scale.unwrap_or(scale_j);
            result.scale = chain_scale(
                &self.cam,
                &frame.depth,
                &from.frame.depth,
                &motion,
                scale_j,
                guess,
                self.cfg.chain_stride,
                self.cfg.min_chain_pixels,
            );
            if result.scale.is_some() {
                result.source = Some(ScaleSource::Chained {
                    from_ns: from.frame.stamp_ns,
                });
            }
        }
        if stereo_scale.is_some() {
            self.last_stereo_index = Some(index);
        }
        self.held.push_back(Held {
            frame,
            index,
            scale: result.scale,
            stereo_scale,
            votes,
            filtered,
        });
        let keep = self
            .cfg
            .lookback
            .max(self.cfg.chain_step)
            .max(self.cfg.stereo_every);
        while self.held.len() > keep {
            self.held.pop_front();
        }
        Ok(result)
    }

    /// The stereo reference for frame `index` and the motion to it (frame t → frame j),
    /// or the first rule that left none. `motion_to(j, shift)`: the motion read with the
    /// offset moved by `shift` ns.
    fn reference(
        &self,
        index: usize,
        stamp_ns: i64,
        motion_to: &dyn Fn(&Held, i64) -> Option<Isometry3<f64>>,
    ) -> Result<(&Held, Isometry3<f64>), ReferenceMiss> {
        let flow_of = |v: nalgebra::Vector3<f64>| v.xy().norm() + v.z.abs() / 3.0;
        let flow = |m: &Isometry3<f64>| flow_of(m.translation.vector);
        let margin = self.cfg.reference_offset_margin_ns;
        // Whether the baseline holds when the offset is `margin` off either way (see
        // `reference_offset_margin_ns`); kinematics that do not reach the shifted stamps
        // give no evidence against it.
        let steady = |j: &Held, m: &Isometry3<f64>| {
            if margin == 0 {
                return true;
            }
            match (motion_to(j, margin), motion_to(j, -margin)) {
                (Some(late), Some(early)) => {
                    flow_of((late.translation.vector - early.translation.vector) / 2.0)
                        <= self.cfg.reference_max_offset_error * flow(m)
                }
                _ => true,
            }
        };
        // The rules in order; each stage's survivors are counted so that an empty
        // stage names the rule that emptied it.
        let in_lookback: Vec<&Held> = self
            .held
            .iter()
            .filter(|j| index - j.index <= self.cfg.lookback)
            .collect();
        if in_lookback.is_empty() {
            return Err(ReferenceMiss::NoEarlierFrame);
        }
        let spaced: Vec<&Held> = in_lookback
            .into_iter()
            .filter(|j| {
                self.last_reference_index
                    .is_none_or(|r| j.index >= r + self.cfg.reference_spacing)
            })
            .collect();
        if spaced.is_empty() {
            return Err(ReferenceMiss::Spacing);
        }
        let moved: Vec<(&Held, Isometry3<f64>)> = spaced
            .into_iter()
            .filter_map(|j| motion_to(j, 0).map(|m| (j, m)))
            .collect();
        if moved.is_empty() {
            return Err(ReferenceMiss::NoKinematics);
        }
        let longest_m = moved
            .iter()
            .map(|(_, m)| m.translation.vector.norm())
            .fold(0.0, f64::max);
        let far: Vec<(&Held, Isometry3<f64>)> = moved
            .into_iter()
            .filter(|(_, m)| m.translation.vector.norm() >= self.cfg.min_baseline_m)
            .collect();
        if far.is_empty() {
            return Err(ReferenceMiss::Baseline { longest_m });
        }
        let fast: Vec<(&Held, Isometry3<f64>)> = far
            .into_iter()
            .filter(|(j, m)| {
                let dt = (stamp_ns - j.frame.stamp_ns) as f64 * 1e-9;
                m.translation.vector.norm() >= self.cfg.min_reference_speed_m_per_s * dt
            })
            .collect();
        if fast.is_empty() {
            return Err(ReferenceMiss::Speed);
        }
        let mut candidates = fast.into_iter().filter(|(j, m)| steady(j, m)).peekable();
        if candidates.peek().is_none() {
            return Err(ReferenceMiss::OffsetMargin);
        }
        match self.cfg.reference_rule {
            ReferenceRule::MostMotion => {
                candidates.max_by(|a, b| flow(&a.1).total_cmp(&flow(&b.1)))
            }
            // `held` is in time order.
            ReferenceRule::Oldest => candidates.next(),
        }
        .ok_or(ReferenceMiss::OffsetMargin)
    }

    /// `vote_window`'s median: the frame's own stereo scale (in `result`, if any) and
    /// the votes of the frames `chain_step` and `stereo_every` back, each carried here
    /// by its link; of two ways from one stereo frame the one with fewer links. Sets
    /// `result`'s scale where there is a vote and returns the frame's votes.
    fn vote(
        &self,
        index: usize,
        frame: &StereoFrame,
        previous_scale: Option<f64>,
        motion_to: &dyn Fn(&Held) -> Option<Isometry3<f64>>,
        result: &mut FrameScale,
    ) -> Vec<Vote> {
        let mut votes: Vec<Vote> = result
            .scale
            .map(|s| Vote {
                origin: index,
                origin_ns: frame.stamp_ns,
                log_scale: s.ln(),
                links: 0,
            })
            .into_iter()
            .collect();
        let mut steps = vec![self.cfg.chain_step, self.cfg.stereo_every];
        steps.dedup();
        for step in steps {
            let Some(parent) = self.held_back(index, step) else {
                continue;
            };
            let Some(scale_p) = parent.scale else {
                continue;
            };
            if parent.votes.is_empty() {
                continue;
            }
            let Some(motion) = motion_to(parent) else {
                continue;
            };
            // The link's ratio at the parent's scale carries every vote: the axial
            // translation's term is a fraction of a percent of the ratio, and the votes
            // differ by a few percent, so the ratio at a vote differs by far less.
            let Some(carried) = chain_scale(
                &self.cam,
                &frame.depth,
                &parent.frame.depth,
                &motion,
                scale_p,
                result.scale.or(previous_scale).unwrap_or(scale_p),
                self.cfg.chain_stride,
                self.cfg.min_chain_pixels,
            ) else {
                continue;
            };
            let log_ratio = (carried / scale_p).ln();
            for v in &parent.votes {
                if index - v.origin > self.cfg.vote_window {
                    continue;
                }
                let v = Vote {
                    origin: v.origin,
                    origin_ns: v.origin_ns,
                    log_scale: v.log_scale + log_ratio,
                    links: v.links + 1,
                };
                match votes.iter_mut().find(|w| w.origin == v.origin) {
                    Some(w) if w.links > v.links => *w = v,
                    Some(_) => {}
                    None => votes.push(v),
                }
            }
        }
        let mut logs: Vec<f64> = votes.iter().map(|v| v.log_scale).collect();
        let Some(median) = median_of(&mut logs) else {
            return votes;
        };
        if result.scale.is_none() {
            result.source =
                votes
                    .iter()
                    .max_by_key(|v| v.origin)
                    .map(|newest| ScaleSource::Voted {
                        stereo_frames: votes.len() as u32,
                        newest_ns: newest.origin_ns,
                    });
        }
        result.scale = Some(median.exp());
        result.votes = votes.len() as u32;
        votes
    }

    /// `filter`'s step for frame `index`: the filtered log scale of the frame
    /// `chain_step` back carried here through its link (the link's ratio read at that
    /// scale, its variance grown by `link_sigma`²), updated by the frame's own stereo
    /// scale `measured` (log scale, variance). The link's pixels are placed with the
    /// previous frame's scale, as the chain's are (`guess`: five frames back is a few
    /// percent further off where the scale changes along the sequence). Sets `result`'s
    /// scale and returns the frame's state; None where neither exists.
    #[allow(clippy::too_many_arguments)]
    fn filter(
        &self,
        index: usize,
        frame: &StereoFrame,
        f: &StereoFilter,
        measured: Option<(f64, f64)>,
        previous_scale: Option<f64>,
        motion_to: &dyn Fn(&Held) -> Option<Isometry3<f64>>,
        result: &mut FrameScale,
    ) -> Option<(f64, f64)> {
        let predicted = self
            .held_back(index, self.cfg.chain_step)
            .and_then(|parent| {
                let (x, p) = parent.filtered?;
                let motion = motion_to(parent)?;
                let s = chain_scale(
                    &self.cam,
                    &frame.depth,
                    &parent.frame.depth,
                    &motion,
                    x.exp(),
                    previous_scale.unwrap_or(x.exp()),
                    self.cfg.chain_stride,
                    self.cfg.min_chain_pixels,
                )?;
                Some((parent.frame.stamp_ns, s.ln(), p + f.link_sigma.powi(2)))
            });
        let state = match (predicted, measured) {
            (Some((_, x, p)), Some((z, r))) => {
                let gain = p / (p + r);
                Some((x + gain * (z - x), (1.0 - gain) * p))
            }
            (Some((_, x, p)), None) => Some((x, p)),
            (None, Some(m)) => Some(m),
            (None, None) => None,
        };
        if measured.is_none()
            && let Some((from_ns, ..)) = predicted
        {
            result.source = Some(ScaleSource::Chained { from_ns });
        }
        result.scale = state.map(|(x, _)| x.exp());
        result.sigma = state.map(|(_, p)| p.sqrt());
        state
    }

    /// The link for frame `index` ([`ChainLink`]), if that frame has a scale.
    fn link(&self, index: usize) -> Option<(&Held, f64)> {
        let step = self.cfg.chain_step;
        let within_step = || {
            self.held
                .iter()
                .rev()
                .take_while(move |j| index - j.index <= step)
        };
        let from = match self.cfg.link {
            ChainLink::FixedStep => self.held_back(index, step),
            ChainLink::LatestStereo => within_step()
                .find(|j| j.stereo_scale.is_some())
                .or_else(|| self.held_back(index, step)),
            ChainLink::FixedStepOrNearest => self
                .held_back(index, step)
                .filter(|j| j.scale.is_some())
                .or_else(|| within_step().find(|j| j.scale.is_some())),
            // Several links, in `push`.
            ChainLink::RecentMean => None,
        }?;
        Some((from, from.scale?))
    }

    /// The held frame `step` frames before frame `index`, if it is still held.
    fn held_back(&self, index: usize, step: usize) -> Option<&Held> {
        self.held
            .iter()
            .rev()
            .find(|j| index.checked_sub(step) == Some(j.index))
    }
}

/// `scale_source: kinematic_stereo` without the middleware. The camera
/// ([`StereoStream::set_camera`], from the first camera_info), frames (an image and its
/// relative depth, matched by stamp) and kinematic samples come in as they arrive; a
/// frame is processed once the offset is set and the kinematics hold
/// `smoothing_samples` samples past its stamp. At most `max_pending` frames wait (the
/// oldest are dropped, and counted, beyond that); [`StereoStream::finish`] processes the
/// rest at the end of the input.
#[derive(Debug)]
pub struct StereoStream {
    cfg: StereoChainConfig,
    chain: Option<StereoChain>,
    kinematics: PoseHistory,
    offset_ns: Option<i64>,
    pending: VecDeque<StereoFrame>,
    max_pending: usize,
    dropped: usize,
}

impl StereoStream {
    /// `kinematic_capacity`: kinematic samples kept (online, enough for the frames
    /// waiting; offline, all).
    pub fn new(
        cfg: StereoChainConfig,
        max_pending: usize,
        kinematic_capacity: usize,
    ) -> Result<Self, DdsoError> {
        cfg.validate()?;
        if max_pending == 0 {
            return Err(DdsoError::Config(
                "stereo chain: at least one frame must be able to wait".into(),
            ));
        }
        Ok(Self {
            cfg,
            chain: None,
            kinematics: PoseHistory::new(kinematic_capacity),
            offset_ns: None,
            pending: VecDeque::new(),
            max_pending,
            dropped: 0,
        })
    }

    /// The camera of the frames (at the resolution they are given in). The first one is
    /// kept; a different one later is refused (the held frames were taken with it).
    pub fn set_camera(&mut self, cam: Camera) -> Result<(), DdsoError> {
        match &self.chain {
            None => {
                self.chain = Some(StereoChain::new(cam, self.cfg.clone())?);
                Ok(())
            }
            Some(chain) if *chain.camera() == cam => Ok(()),
            Some(chain) => Err(DdsoError::Config(format!(
                "stereo chain: the camera changed from {:?} to {cam:?}; the first is kept",
                chain.camera()
            ))),
        }
    }

    pub fn camera(&self) -> Option<&Camera> {
        self.chain.as_ref().map(StereoChain::camera)
    }

    pub fn config(&self) -> &StereoChainConfig {
        &self.cfg
    }

    /// Frames dropped because too many waited (the offset or the kinematics were late).
    pub fn dropped(&self) -> usize {
        self.dropped
    }

    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    pub fn offset_ns(&self) -> Option<i64> {
        self.offset_ns
    }

    /// The kinematics–video offset (ns, added to image stamps); frames wait until it is
    /// set. Set once: later calls change nothing (the chain's frames share one offset).
    pub fn set_offset(&mut self, offset_ns: i64) -> Result<Vec<FrameScale>, DdsoError> {
        if self.offset_ns.is_none() {
            self.offset_ns = Some(offset_ns);
        }
        self.drain(false)
    }

    pub fn push_kinematics(&mut self, p: StampedPose) -> Result<Vec<FrameScale>, DdsoError> {
        self.kinematics.push(p)?;
        self.drain(false)
    }

    /// A frame, after the camera; refused when it is not after the last one or not the
    /// camera's size.
    pub fn push_frame(&mut self, frame: StereoFrame) -> Result<Vec<FrameScale>, DdsoError> {
        let Some(cam) = self.camera() else {
            return Err(DdsoError::Config(format!(
                "stereo chain: the frame stamped {} ns came before any camera",
                frame.stamp_ns
            )));
        };
        if frame.image.width() != cam.width as usize || frame.image.height() != cam.height as usize
        {
            return Err(DdsoError::Config(format!(
                "stereo chain: the frame stamped {} ns is {}×{}, the camera {}×{}",
                frame.stamp_ns,
                frame.image.width(),
                frame.image.height(),
                cam.width,
                cam.height
            )));
        }
        if let Some(last) = self.pending.back()
            && frame.stamp_ns <= last.stamp_ns
        {
            return Err(DdsoError::OutOfOrder {
                stamp: frame.stamp_ns,
                previous: last.stamp_ns,
            });
        }
        self.pending.push_back(frame);
        while self.pending.len() > self.max_pending {
            self.pending.pop_front();
            self.dropped += 1;
        }
        self.drain(false)
    }

    /// The end of the input: every waiting frame is processed with the kinematics held
    /// (the smoothing window shrinks at their end) and the offset set, or `fallback_ns`.
    pub fn finish(&mut self, fallback_ns: i64) -> Result<Vec<FrameScale>, DdsoError> {
        if self.offset_ns.is_none() {
            self.offset_ns = Some(fallback_ns);
        }
        self.drain(true)
    }

    fn drain(&mut self, all: bool) -> Result<Vec<FrameScale>, DdsoError> {
        let mut out = Vec::new();
        let (Some(offset), Some(chain)) = (self.offset_ns, self.chain.as_mut()) else {
            return Ok(out);
        };
        let half = self.cfg.smoothing_samples;
        // With a reference offset margin the chain also reads the kinematics that much
        // later (`reference_offset_margin_ns`): wait until they are there too.
        let reach = offset + self.cfg.reference_offset_margin_ns;
        while let Some(f) = self.pending.front() {
            if !all && self.kinematics.samples_after(f.stamp_ns + reach) < half.max(1) {
                break;
            }
            let Some(f) = self.pending.pop_front() else {
                break;
            };
            out.push(chain.push(f, &self.kinematics, offset)?);
        }
        Ok(out)
    }
}
