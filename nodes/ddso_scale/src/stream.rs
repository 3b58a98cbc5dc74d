//! The node's logic without the middleware: poses in as they arrive, estimates out.
//!
//! [`OnlineStream`] is `mode: online`. It buffers tracked poses until the kinematics
//! cover their stamps. With the offset search on, it first waits for a warm-up of
//! tracked frames, estimates the kinematics–video offset from them, and then turns every
//! buffered pose into a causal estimate. [`OfflineStream`] is `mode: offline`: it keeps
//! everything and gives centred-window estimates at the end. Both estimate the offset
//! from `/tracker/pose_with_highlights` when the tracker publishes it (the highlights
//! carry the rotation of a low-texture view; online, only if at least 90 % of the
//! warm-up frames have one), else from `/tracker/pose`, and use the depth medians pushed
//! by then where the rotation does not tell the offset ([`crate::estimate_time_offset`]).

use crate::{
    DdsoConfig, DdsoError, DepthMedians, Estimate, OffsetSignal, OnlineFilter, PoseHistory,
    StampedPose, estimate_time_offset, follows_tracking_gap, offline, pair_at, pair_motions,
};

/// Which poses the time offset was estimated from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OffsetSource {
    /// `/tracker/pose_with_highlights`.
    WithHighlights,
    /// `/tracker/pose`.
    Tracked,
}

impl OffsetSource {
    pub fn topic(self) -> &'static str {
        match self {
            Self::WithHighlights => "/tracker/pose_with_highlights",
            Self::Tracked => "/tracker/pose",
        }
    }
}

/// What the offset search concluded (the node logs it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OffsetOutcome {
    Found {
        offset_ns: i64,
        correlation: f64,
        source: OffsetSource,
        /// What was correlated, and for image motion the working distance that fitted
        /// (m): [`crate::OffsetFit`].
        signal: OffsetSignal,
        working_distance_m: Option<f64>,
    },
    /// Too little motion: the configured `time_offset_ns` is used.
    NotEnoughMotion { frames: usize, used_ns: i64 },
}

impl OffsetOutcome {
    /// The offset in use after the search (ns, added to image stamps).
    pub fn offset_ns(&self) -> i64 {
        match *self {
            Self::Found { offset_ns, .. } => offset_ns,
            Self::NotEnoughMotion { used_ns, .. } => used_ns,
        }
    }
}

/// The time-offset search settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetSearch {
    /// Estimate the offset (else `DdsoConfig::time_offset_ns` is used throughout).
    pub enabled: bool,
    /// Online: tracked frames to wait for before estimating it (at least 8).
    pub warmup: usize,
    /// Searched over ±this (ns).
    pub max_offset_ns: i64,
}

/// The search step online (ns): coarser than offline's 1 ms, as it runs in a callback.
const ONLINE_STEP_NS: i64 = 2_000_000;
const OFFLINE_STEP_NS: i64 = 1_000_000;
/// The fewest warm-up frames: the correlation compares motions five frames apart.
const MIN_WARMUP: usize = 8;
/// Kinematic samples kept online: the offset search plus the nodes' latency.
const ONLINE_KINEMATIC_CAPACITY: usize = 20_000;
/// Depth medians kept online: far more frames than the longest baseline and the frames
/// waiting for kinematics.
const ONLINE_DEPTH_CAPACITY: usize = 2_000;

/// What one input produced.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Output {
    /// New estimates, in stamp order.
    pub estimates: Vec<Estimate>,
    /// Set by the input that ended the warm-up.
    pub offset: Option<OffsetOutcome>,
    /// Stamps of tracked frames whose pair the kinematics history does not reach (it
    /// starts later, or was trimmed), or, with `rotation_correction`, whose pair's first
    /// frame has no depth median: no estimate for them.
    pub uncovered: Vec<i64>,
    /// Stamps of tracked frames right after a tracking gap (`DdsoConfig::max_gap_frames`:
    /// the tracker may have restarted): no pair ends at them.
    pub after_gap: Vec<i64>,
}

fn ensure_after(last: Option<&StampedPose>, p: &StampedPose) -> Result<(), DdsoError> {
    match last {
        Some(last) if p.stamp_ns <= last.stamp_ns => Err(DdsoError::OutOfOrder {
            stamp: p.stamp_ns,
            previous: last.stamp_ns,
        }),
        _ => Ok(()),
    }
}

/// `/tracker/pose_with_highlights` when there are any (`require_most`: when nearly all,
/// ≥ 90 %, of the tracked frames have one — online, where the warm-up must not be judged
/// on the few that arrived first), else `/tracker/pose`.
fn offset_poses<'a>(
    tracked: &'a [StampedPose],
    with_highlights: &'a [StampedPose],
    require_most: bool,
) -> (&'a [StampedPose], OffsetSource) {
    let enough = if require_most {
        with_highlights.len() * 10 >= tracked.len() * 9
    } else {
        true
    };
    if !with_highlights.is_empty() && enough {
        (with_highlights, OffsetSource::WithHighlights)
    } else {
        (tracked, OffsetSource::Tracked)
    }
}

/// The offset search on the tracked poses and those with highlights.
fn search(
    (tracked, with_highlights): (&[StampedPose], &[StampedPose]),
    kinematics: &PoseHistory,
    depths: &DepthMedians,
    search: &OffsetSearch,
    online: bool,
    fallback_ns: i64,
    max_gap_frames: f64,
) -> OffsetOutcome {
    let (poses, source) = offset_poses(tracked, with_highlights, online);
    let step_ns = if online {
        ONLINE_STEP_NS
    } else {
        OFFLINE_STEP_NS
    };
    match estimate_time_offset(
        poses,
        kinematics,
        depths,
        search.max_offset_ns,
        step_ns,
        max_gap_frames,
    ) {
        Some(fit) => OffsetOutcome::Found {
            offset_ns: fit.offset_ns,
            correlation: fit.correlation,
            source,
            signal: fit.signal,
            working_distance_m: fit.working_distance_m,
        },
        None => OffsetOutcome::NotEnoughMotion {
            frames: poses.len(),
            used_ns: fallback_ns,
        },
    }
}

fn chosen(outcome: &OffsetOutcome) -> i64 {
    outcome.offset_ns()
}

/// `mode: online`.
#[derive(Debug)]
pub struct OnlineStream {
    filter: OnlineFilter,
    kinematics: PoseHistory,
    offset_ns: i64,
    search: OffsetSearch,
    /// The offset search is still to run.
    warming_up: bool,
    /// Tracked poses not yet turned into estimates.
    pending: Vec<StampedPose>,
    /// Poses with highlights received during the warm-up.
    with_highlights: Vec<StampedPose>,
    /// The latest processed tracked poses (enough for the longest baseline).
    history: Vec<StampedPose>,
    /// The depths' medians (`rotation_correction`, and the offset search's image motion).
    depths: DepthMedians,
}

impl OnlineStream {
    pub fn new(cfg: DdsoConfig, search: OffsetSearch) -> Result<Self, DdsoError> {
        let offset_ns = cfg.time_offset_ns;
        Ok(Self {
            filter: OnlineFilter::new(cfg)?,
            kinematics: PoseHistory::new(ONLINE_KINEMATIC_CAPACITY),
            offset_ns,
            search: OffsetSearch {
                warmup: search.warmup.max(MIN_WARMUP),
                ..search
            },
            warming_up: search.enabled,
            pending: Vec::new(),
            with_highlights: Vec::new(),
            history: Vec::new(),
            depths: DepthMedians::new(ONLINE_DEPTH_CAPACITY),
        })
    }

    /// The offset in use (ns, added to image stamps).
    pub fn offset_ns(&self) -> i64 {
        self.offset_ns
    }

    pub fn warming_up(&self) -> bool {
        self.warming_up
    }

    /// Tracked poses waiting for kinematics (or for the warm-up to end).
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    pub fn push_kinematics(&mut self, p: StampedPose) -> Result<Output, DdsoError> {
        self.kinematics.push(p)?;
        self.drain()
    }

    pub fn push_tracked(&mut self, p: StampedPose) -> Result<Output, DdsoError> {
        ensure_after(self.pending.last().or(self.history.last()), &p)?;
        self.pending.push(p);
        self.drain()
    }

    /// The depth of the frame stamped `stamp_ns` (the tracker's input, in its unit): its
    /// median is kept for `rotation_correction` (it must come before the frame's tracked
    /// pose is paired) and, during the warm-up, for the offset search; otherwise nothing
    /// is done.
    pub fn push_depth(&mut self, stamp_ns: i64, depth: &[f32]) -> Result<(), DdsoError> {
        let for_offset = self.search.enabled && self.warming_up;
        if !(self.filter.config().rotation_correction || for_offset) {
            return Ok(());
        }
        self.depths.push_depth(stamp_ns, depth)
    }

    /// Only kept while warming up; later ones are ignored.
    pub fn push_with_highlights(&mut self, p: StampedPose) -> Result<(), DdsoError> {
        if !self.warming_up {
            return Ok(());
        }
        ensure_after(self.with_highlights.last(), &p)?;
        self.with_highlights.push(p);
        Ok(())
    }

    /// Emits every pending pair the kinematics now cover.
    fn drain(&mut self) -> Result<Output, DdsoError> {
        let mut out = Output::default();
        let Some(latest) = self.kinematics.latest() else {
            return Ok(out);
        };
        if self.warming_up {
            if self.pending.len() < self.search.warmup {
                return Ok(out);
            }
            let outcome = search(
                (&self.pending, &self.with_highlights),
                &self.kinematics,
                &self.depths,
                &self.search,
                true,
                self.offset_ns,
                self.filter.config().max_gap_frames,
            );
            self.offset_ns = chosen(&outcome);
            out.offset = Some(outcome);
            self.warming_up = false;
            self.with_highlights = Vec::new();
        }
        let cfg = self.filter.config().clone();
        let longest = cfg.baseline_frames.max(cfg.max_span);
        let covered = self
            .pending
            .iter()
            .take_while(|p| p.stamp_ns + self.offset_ns <= latest)
            .count();
        for p in self.pending.drain(..covered) {
            self.history.push(p);
            let excess = self.history.len().saturating_sub(longest + 1);
            self.history.drain(..excess);
            let i = self.history.len() - 1;
            if i == 0 {
                continue;
            }
            if follows_tracking_gap(&self.history, i, &cfg) {
                out.after_gap.push(self.history[i].stamp_ns);
                continue;
            }
            let hint = self.filter.scale_hint();
            match pair_at(
                &self.history,
                i,
                &self.kinematics,
                &self.depths,
                self.offset_ns,
                &cfg,
                hint,
            ) {
                Some(pair) => out.estimates.push(self.filter.push(&pair)),
                // It stays in the history: a later pair may start at it.
                None => out.uncovered.push(self.history[i].stamp_ns),
            }
        }
        Ok(out)
    }
}

/// `mode: offline`: everything kept, estimates at the end.
#[derive(Debug)]
pub struct OfflineStream {
    cfg: DdsoConfig,
    search: OffsetSearch,
    kinematics: PoseHistory,
    tracked: Vec<StampedPose>,
    with_highlights: Vec<StampedPose>,
    depths: DepthMedians,
}

/// The offline result.
#[derive(Debug, Clone, PartialEq)]
pub struct OfflineResult {
    pub estimates: Vec<Estimate>,
    /// With the offset search on.
    pub offset: Option<OffsetOutcome>,
    /// Frame pairs the kinematics covered, of those tracked.
    pub covered_pairs: usize,
    pub tracked_pairs: usize,
}

impl OfflineStream {
    pub fn new(cfg: DdsoConfig, search: OffsetSearch) -> Result<Self, DdsoError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            search,
            kinematics: PoseHistory::new(usize::MAX),
            tracked: Vec::new(),
            with_highlights: Vec::new(),
            depths: DepthMedians::default(),
        })
    }

    /// The depth of the frame stamped `stamp_ns`: its median is kept for
    /// `rotation_correction` and the offset search; with neither nothing is done.
    pub fn push_depth(&mut self, stamp_ns: i64, depth: &[f32]) -> Result<(), DdsoError> {
        if !(self.cfg.rotation_correction || self.search.enabled) {
            return Ok(());
        }
        self.depths.push_depth(stamp_ns, depth)
    }

    pub fn push_kinematics(&mut self, p: StampedPose) -> Result<(), DdsoError> {
        self.kinematics.push(p)
    }

    pub fn push_tracked(&mut self, p: StampedPose) -> Result<(), DdsoError> {
        ensure_after(self.tracked.last(), &p)?;
        self.tracked.push(p);
        Ok(())
    }

    pub fn push_with_highlights(&mut self, p: StampedPose) -> Result<(), DdsoError> {
        ensure_after(self.with_highlights.last(), &p)?;
        self.with_highlights.push(p);
        Ok(())
    }

    pub fn finish(&self) -> Result<OfflineResult, DdsoError> {
        let mut offset_ns = self.cfg.time_offset_ns;
        let mut offset = None;
        if self.search.enabled {
            let outcome = search(
                (&self.tracked, &self.with_highlights),
                &self.kinematics,
                &self.depths,
                &self.search,
                false,
                offset_ns,
                self.cfg.max_gap_frames,
            );
            offset_ns = chosen(&outcome);
            offset = Some(outcome);
        }
        let pairs = pair_motions(
            &self.tracked,
            &self.kinematics,
            &self.depths,
            offset_ns,
            &self.cfg,
        );
        Ok(OfflineResult {
            estimates: offline(&pairs, &self.cfg)?,
            offset,
            covered_pairs: pairs.len(),
            tracked_pairs: self.tracked.len().saturating_sub(1),
        })
    }
}
