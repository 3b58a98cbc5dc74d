//! The ensemble labels of the paper's section II.C: on a recorded sequence, the shipped
//! chain runs offline in-process — the relative depth network, the RGB-D tracker as the
//! `rgbd_tracker` node runs it (specular highlights left out, a second track with all
//! pixels for the time offset, a restart after `max_failures` failures in a row), and
//! DDSO with the centred window and the time-offset search as `ddso_scale`'s `mode:
//! offline` — and every frame whose scale is valid gets `D_ensem = r̃ · D_unsup`.
//!
//! Inputs are images, their camera and the kinematic camera poses only: there is no
//! ground-truth input, so labels cannot depend on it.

use ddso_scale::{
    DdsoConfig, DdsoError, Estimate, OfflineStream, OffsetOutcome, OffsetSearch, StampedPose,
};
use metriscope_depthnet::inference::{DepthEstimator, InferenceError};
use rgbd_tracker::{Camera, DualTracker, HighlightMask, KeyframePolicy, Tracker, TrackerConfig};

use crate::teacher::to_metric;

/// The chain's settings; the default is the shipped nodes' (their params files in
/// `launch_configs/`), with the time offset estimated over ±200 ms.
#[derive(Debug, Clone, PartialEq)]
pub struct EnsembleConfig {
    pub tracker: TrackerConfig,
    pub keyframes: KeyframePolicy,
    pub highlights: HighlightMask,
    /// Failures in a row before the odometry restarts from its last pose.
    pub max_failures: usize,
    pub ddso: DdsoConfig,
    pub offset: OffsetSearch,
}

impl Default for EnsembleConfig {
    fn default() -> Self {
        Self {
            tracker: TrackerConfig::network_depth(),
            keyframes: KeyframePolicy::default(),
            highlights: HighlightMask {
                threshold: 245,
                dilation: 2,
            },
            max_failures: 5,
            ddso: DdsoConfig::network_depth(),
            offset: OffsetSearch {
                enabled: true,
                warmup: 60,
                max_offset_ns: 200_000_000,
            },
        }
    }
}

/// Why a sequence or a frame could not be used.
#[derive(Debug, thiserror::Error)]
pub enum EnsembleError {
    #[error("relative depth: {0}")]
    Depth(#[from] InferenceError),
    #[error("ddso: {0}")]
    Ddso(#[from] DdsoError),
    #[error("frame stamped {stamp} ns is not after the previous one ({previous} ns)")]
    OutOfOrder { stamp: i64, previous: i64 },
    #[error("frame is {got} bytes, its camera {width}x{height} needs {expected} (rgb8)")]
    FrameSize {
        width: u32,
        height: u32,
        got: usize,
        expected: usize,
    },
}

/// One frame of the sequence after the chain.
#[derive(Debug, Clone)]
pub struct ChainFrame {
    pub stamp_ns: i64,
    /// The network's relative depth at the image's size.
    pub relative: Vec<f32>,
    /// DDSO's estimate for this frame (none when it was not tracked, the kinematics do
    /// not cover its pair, or it follows a tracking gap).
    pub estimate: Option<Estimate>,
}

impl ChainFrame {
    /// The frame's valid scale, if any.
    pub fn scale(&self) -> Option<f64> {
        self.estimate
            .filter(|e| e.valid && e.scale.is_finite() && e.scale > 0.0)
            .map(|e| e.scale)
    }

    /// `D_ensem = r̃ · D_unsup` in metres (NaN where the relative depth is invalid), for a
    /// frame whose scale is valid.
    pub fn label(&self) -> Option<Vec<f32>> {
        self.scale().map(|s| to_metric(&self.relative, s))
    }
}

/// The whole sequence after the chain.
#[derive(Debug, Clone)]
pub struct ChainResult {
    pub frames: Vec<ChainFrame>,
    /// The time-offset search's outcome (with the search on).
    pub offset: Option<OffsetOutcome>,
    /// Frames the main track (without highlights) failed on.
    pub tracking_failures: usize,
    /// Frame pairs the kinematics covered, of those tracked.
    pub covered_pairs: usize,
    pub tracked_pairs: usize,
}

impl ChainResult {
    /// Frames with a label (a valid scale).
    pub fn labelled(&self) -> usize {
        self.frames.iter().filter(|f| f.scale().is_some()).count()
    }
}

/// The chain over one sequence: frames and kinematic poses in, labels at the end.
#[derive(Debug)]
pub struct Ensemble<'a> {
    net: &'a DepthEstimator,
    tracking: DualTracker,
    ddso: OfflineStream,
    kinematics: Vec<StampedPose>,
    frames: Vec<ChainFrame>,
    failures: usize,
}

impl<'a> Ensemble<'a> {
    pub fn new(net: &'a DepthEstimator, cfg: &EnsembleConfig) -> Result<Self, EnsembleError> {
        Ok(Self {
            net,
            tracking: DualTracker::new(
                Tracker::new(cfg.tracker.clone()),
                cfg.keyframes.clone(),
                cfg.highlights,
                cfg.max_failures.max(1),
            ),
            ddso: OfflineStream::new(cfg.ddso.clone(), cfg.offset)?,
            kinematics: Vec::new(),
            frames: Vec::new(),
            failures: 0,
        })
    }

    /// A kinematic camera pose (metres, any order: they are sorted at the end, and a
    /// repeated stamp keeps its first pose, as a recorder's duplicates should).
    pub fn push_kinematics(&mut self, p: StampedPose) {
        self.kinematics.push(p);
    }

    /// One rgb8 image of `cam`'s size, in stamp order: its relative depth, then tracked.
    pub fn push_frame(
        &mut self,
        stamp_ns: i64,
        cam: &Camera,
        rgb: &[u8],
    ) -> Result<(), EnsembleError> {
        if let Some(last) = self.frames.last()
            && stamp_ns <= last.stamp_ns
        {
            return Err(EnsembleError::OutOfOrder {
                stamp: stamp_ns,
                previous: last.stamp_ns,
            });
        }
        let (w, h) = (cam.width as usize, cam.height as usize);
        if rgb.len() != 3 * w * h {
            return Err(EnsembleError::FrameSize {
                width: cam.width,
                height: cam.height,
                got: rgb.len(),
                expected: 3 * w * h,
            });
        }
        let relative = self.net.predict(rgb, w, h)?;
        // The lever of DDSO's rotation correction (kept only when it is on).
        self.ddso.push_depth(stamp_ns, &relative)?;
        let poses = self.tracking.track(cam, rgb, &relative);
        if let Some(Ok(pose)) = poses.with_highlights {
            self.ddso
                .push_with_highlights(StampedPose { stamp_ns, pose })?;
        }
        match poses.main {
            Ok(pose) => self.ddso.push_tracked(StampedPose { stamp_ns, pose })?,
            Err(_) => self.failures += 1,
        }
        self.frames.push(ChainFrame {
            stamp_ns,
            relative,
            estimate: None,
        });
        Ok(())
    }

    /// DDSO over the whole sequence (centred windows) and each frame's estimate.
    pub fn finish(mut self) -> Result<ChainResult, EnsembleError> {
        self.kinematics.sort_by_key(|p| p.stamp_ns);
        self.kinematics.dedup_by_key(|p| p.stamp_ns);
        for p in self.kinematics.drain(..) {
            self.ddso.push_kinematics(p)?;
        }
        let r = self.ddso.finish()?;
        for e in r.estimates {
            if let Ok(i) = self
                .frames
                .binary_search_by_key(&e.stamp_ns, |f| f.stamp_ns)
            {
                self.frames[i].estimate = Some(e);
            }
        }
        Ok(ChainResult {
            frames: self.frames,
            offset: r.offset,
            tracking_failures: self.failures,
            covered_pairs: r.covered_pairs,
            tracked_pairs: r.tracked_pairs,
        })
    }
}
