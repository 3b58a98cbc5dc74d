//! The ensemble labels of the paper's section II.C: on a recorded sequence, the shipped
//! chain runs offline in-process — the relative depth network, the RGB-D tracker as the
//! `rgbd_tracker` node runs it (specular highlights left out, a second track with all
//! pixels for the time offset, a restart after `max_failures` failures in a row), and
//! DDSO with the centred window and the time-offset search as `ddso_scale`'s `mode:
//! offline` — and every frame whose scale is valid gets `D_ensem = r̃ · D_unsup`.
//!
//! The scale `r̃` is, as `ddso_scale`'s `scale_source` says, either DDSO's filtered scale
//! or (the default, as the shipped node) the kinematic stereo chain's per-frame scale,
//! run at the time offset DDSO's search found over the sequence. The chain reads the
//! images, the relative depth and the kinematics; the tracker then gives only the offset.
//!
//! Inputs are images, their camera and the kinematic camera poses only: there is no
//! ground-truth input, so labels cannot depend on it.

use ddso_scale::stereo_chain::{FrameScale, StereoChainConfig, StereoFrame, StereoStream};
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
    /// Where each frame's scale comes from.
    pub scale: LabelScale,
}

/// The source of the labels' scale: `ddso_scale`'s two `scale_source`s.
#[derive(Debug, Clone, PartialEq)]
pub enum LabelScale {
    /// DDSO's filtered scale over the centred window (frames where it is valid).
    Ddso,
    /// The kinematic stereo chain (`scale_source: kinematic_stereo`, shipped since ADR
    /// 0026): every frame with a stereo scale of its own or one carried to it.
    KinematicStereo(Box<StereoChainConfig>),
}

impl LabelScale {
    /// The name `ddso_scale`'s `scale_source` parameter gives it.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Ddso => "ddso",
            Self::KinematicStereo(_) => "kinematic_stereo",
        }
    }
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
            scale: LabelScale::KinematicStereo(Box::default()),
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
    #[error("the camera changed within the sequence: {first:?}, then {then:?}")]
    CameraChanged {
        first: Box<Camera>,
        then: Box<Camera>,
    },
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
    /// The stereo chain's result for this frame ([`LabelScale::KinematicStereo`]).
    pub stereo: Option<FrameScale>,
    /// The label's scale from the configured source, where it has a valid one.
    pub label_scale: Option<f64>,
}

impl ChainFrame {
    /// The frame's valid scale from the configured source, if any.
    pub fn scale(&self) -> Option<f64> {
        self.label_scale
    }

    /// DDSO's scale where it is valid (whichever source the labels take: DDSO also runs
    /// for the time offset).
    pub fn ddso_scale(&self) -> Option<f64> {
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
    /// Where the labels' scale came from ([`LabelScale::name`]).
    pub scale_source: &'static str,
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
    scale: LabelScale,
    /// With the stereo chain: each frame prepared for matching, kept until the offset is
    /// known at the end, and the camera they share.
    stereo_frames: Vec<StereoFrame>,
    camera: Option<Camera>,
    /// The configured offset (ns), used where the search finds none.
    configured_offset_ns: i64,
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
            scale: cfg.scale.clone(),
            stereo_frames: Vec::new(),
            camera: None,
            configured_offset_ns: cfg.ddso.time_offset_ns,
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
        match &self.camera {
            None => self.camera = Some(*cam),
            Some(first) if first == cam => {}
            Some(first) => {
                return Err(EnsembleError::CameraChanged {
                    first: Box::new(*first),
                    then: Box::new(*cam),
                });
            }
        }
        let relative = self.net.predict(rgb, w, h)?;
        if let LabelScale::KinematicStereo(stereo) = &self.scale {
            self.stereo_frames.push(StereoFrame::new(
                stamp_ns,
                rgb,
                relative.clone(),
                w,
                h,
                stereo,
            )?);
        }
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
            stereo: None,
            label_scale: None,
        });
        Ok(())
    }

    /// DDSO over the whole sequence (centred windows) and each frame's estimate; with the
    /// stereo chain, then the chain over the frames at the offset DDSO's search found.
    pub fn finish(mut self) -> Result<ChainResult, EnsembleError> {
        self.kinematics.sort_by_key(|p| p.stamp_ns);
        self.kinematics.dedup_by_key(|p| p.stamp_ns);
        let kinematics = std::mem::take(&mut self.kinematics);
        for &p in &kinematics {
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
        match &self.scale {
            LabelScale::Ddso => {
                for f in &mut self.frames {
                    f.label_scale = f.ddso_scale();
                }
            }
            LabelScale::KinematicStereo(cfg) => {
                // As the node offline: the offset found over the whole sequence, else the
                // configured one.
                let offset = r
                    .offset
                    .as_ref()
                    .map_or(self.configured_offset_ns, |o| o.offset_ns());
                let scales = stereo_chain(
                    cfg,
                    self.camera,
                    &kinematics,
                    std::mem::take(&mut self.stereo_frames),
                    offset,
                )?;
                for s in scales {
                    if let Ok(i) = self
                        .frames
                        .binary_search_by_key(&s.stamp_ns, |f| f.stamp_ns)
                    {
                        let f = &mut self.frames[i];
                        f.label_scale = s.scale.filter(|c| c.is_finite() && *c > 0.0);
                        f.stereo = Some(s);
                    }
                }
            }
        }
        Ok(ChainResult {
            frames: self.frames,
            offset: r.offset,
            tracking_failures: self.failures,
            covered_pairs: r.covered_pairs,
            tracked_pairs: r.tracked_pairs,
            scale_source: self.scale.name(),
        })
    }
}

/// The stereo chain over a whole sequence at one offset, as `ddso_scale` runs it offline.
fn stereo_chain(
    cfg: &StereoChainConfig,
    camera: Option<Camera>,
    kinematics: &[StampedPose],
    frames: Vec<StereoFrame>,
    offset_ns: i64,
) -> Result<Vec<FrameScale>, EnsembleError> {
    let Some(cam) = camera else {
        return Ok(Vec::new());
    };
    // Every frame may wait: the offset is already known, so none does for long.
    let mut stream = StereoStream::new(cfg.clone(), frames.len().max(1), usize::MAX)?;
    stream.set_camera(cam)?;
    let mut out = stream.set_offset(offset_ns)?;
    for &p in kinematics {
        out.extend(stream.push_kinematics(p)?);
    }
    for f in frames {
        out.extend(stream.push_frame(f)?);
    }
    out.extend(stream.finish(offset_ns)?);
    Ok(out)
}
