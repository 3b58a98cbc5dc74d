//! Surfel fusion for endoscopy (paper §II.E): image + metric depth → a surfel map and the
//! camera's pose in it, ElasticFusion's method with its Kinect-scale constants replaced
//! by fractions of the depth, on the CPU, and with the robot's kinematics as the motion
//! prior that ElasticFusion lacks.
//!
//! One call per frame, [`Fusion::integrate`]:
//! 1. **Guess** the pose: the last pose moved by the robot's relative motion when the
//!    frame and the last tracked one carry a kinematic pose, else by the last tracked
//!    motion (constant velocity).
//! 2. **Predict**: splat the active model at the guess ([`predict::render`]).
//! 3. **Track** frame-to-model (ICP + photometric, [`track`]); on a named failure the
//!    pose stays the guess and the frame is not fused (recovery is the next frame's
//!    guess: with kinematics, fusion rides through specular or textureless stretches).
//!    After `restart_after` failures in a row the next frame is fused at its guess
//!    untracked, so that fusion never stays stuck.
//!    Optionally the frame's depth scale is solved for too (`TrackConfig::depth_scale_prior`)
//!    and the frame fused at the model's scale.
//! 4. **Fuse** and **clean** ([`fuse`]).
//!
//! The map frame is the first frame's camera, unless the caller gives an initial pose.
//! Loop closure and deformation are not here; inactive surfels are kept for them.

pub mod frame;
pub mod fuse;
pub mod map;
pub mod ply;
pub mod predict;
pub mod track;

use metriscope_camera::Camera;
use nalgebra::Isometry3;

pub use fuse::{FuseConfig, FuseStats};
pub use map::{CapacityPolicy, Surfel, SurfelMap};
pub use track::{MotionPrior, TrackConfig, TrackFailure, TrackResult};

use frame::{FramePyramid, Rays};

/// All settings. Depth limits are metres; the gates inside are fractions of the depth.
#[derive(Debug, Clone, PartialEq)]
pub struct FusionConfig {
    /// Most surfels kept, and what to do when full.
    pub capacity: usize,
    pub capacity_policy: CapacityPolicy,
    /// Depths outside this range (m) are ignored (ElasticFusion drops everything under
    /// 0.3 m, which is the whole of an endoscopic scene).
    pub min_depth: f32,
    pub max_depth: f32,
    /// Motion weighting of new observations: full weight when still, half from a motion
    /// of this much between frames (fraction of the depth, or radians). ElasticFusion
    /// uses 0.01 m and 0.01 rad.
    pub fast_motion: f64,
    pub pyramid_levels: usize,
    pub track: TrackConfig,
    pub fuse: FuseConfig,
    /// Use the kinematic relative motion, where given, as the initial guess.
    pub kinematic_guess: bool,
    /// And as a weak prior in the solve.
    pub kinematic_prior: Option<MotionPrior>,
    /// Fewest pixels the prediction must show to track against it.
    pub min_model_pixels: usize,
    /// With `track.depth_scale_prior`: the map's unit follows the mean of the frames'
    /// units (each frame's depth scale against the map), over all frames so far and at
    /// most this many (an exponential window), so that the map is as far off in unit as
    /// the depth's mean, not as its first frame.
    pub depth_unit_window: usize,
    /// After this many frames in a row that failed to track, the next frame with depth is
    /// fused at its guessed pose without tracking (the scope may have left the mapped
    /// region, or the model no longer matches): fusion goes on instead of failing forever.
    pub restart_after: usize,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            capacity: 1_500_000,
            capacity_policy: CapacityPolicy::EvictStale,
            min_depth: 0.002,
            max_depth: 0.5,
            fast_motion: 0.01,
            pyramid_levels: 3,
            track: TrackConfig::default(),
            fuse: FuseConfig::default(),
            kinematic_guess: true,
            kinematic_prior: None,
            min_model_pixels: 500,
            depth_unit_window: 300,
            restart_after: 10,
        }
    }
}

/// One input frame.
#[derive(Debug, Clone, Copy)]
pub struct FusionFrame<'a> {
    /// rgb8, the camera's size.
    pub rgb: &'a [u8],
    /// z-depth in metres, the camera's size; NaN, 0 or out of range = invalid.
    pub depth: &'a [f32],
    /// The camera optical frame in the robot's base frame at this image's time, if known.
    pub kinematic_pose: Option<Isometry3<f64>>,
}

/// Bad input (the frame is skipped; the map is unchanged).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FusionError {
    #[error("invalid camera: {0}")]
    Camera(String),
    #[error("{what} has {got} values, the camera ({width}x{height}) needs {needed}")]
    Size {
        what: &'static str,
        got: usize,
        needed: usize,
        width: u32,
        height: u32,
    },
    #[error("the kinematic pose is not finite")]
    KinematicPose,
}

/// How the frame's pose was found.
#[derive(Debug, Clone, PartialEq)]
pub enum Tracking {
    /// The map was empty: the frame started it at the guessed pose.
    Started,
    /// After `restart_after` failures in a row, fused at the guessed pose untracked.
    Restarted {
        after_failures: usize,
    },
    Tracked(Box<TrackResult>),
    /// Not tracked (the pose is the guess) and not fused.
    Failed(TrackFailure),
}

/// Where a frame's time went (seconds).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PhaseTimes {
    /// Depth filtering, normals and pyramids of the input.
    pub preprocess: f64,
    /// Splatting the model at the guess, and its pyramid.
    pub predict: f64,
    pub track: f64,
    /// Association, update, cleaning and new surfels.
    pub fuse: f64,
}

/// The result of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FusionOutput {
    /// Frame index (ElasticFusion's time).
    pub time: u32,
    pub camera_in_map: Isometry3<f64>,
    pub tracking: Tracking,
    pub fuse: FuseStats,
    pub surfels: usize,
    pub active: usize,
    pub stable: usize,
    pub times: PhaseTimes,
}

/// The pose with its quaternion renormalised. nalgebra composes unit quaternions without
/// renormalising, and its inverse is the conjugate: under `pose · (last⁻¹ · pose)` every
/// frame the rounding error of the norm triples, and after ~35 frames the "rotations"
/// shrink the map.
fn renormalized(iso: Isometry3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        iso.translation,
        nalgebra::UnitQuaternion::new_normalize(iso.rotation.into_inner()),
    )
}

/// The fusion state.
#[derive(Debug)]
pub struct Fusion {
    cfg: FusionConfig,
    cam: Camera,
    rays: Rays,
    radial: Vec<f32>,
    map: SurfelMap,
    time: u32,
    pose: Isometry3<f64>,
    /// The last tracked (or started) frame's pose and kinematic pose, and its motion.
    last_tracked: Option<(Isometry3<f64>, Option<Isometry3<f64>>)>,
    velocity: Isometry3<f64>,
    failures_in_a_row: usize,
    /// Frames whose unit the map's unit is the mean of (with the depth scale estimated).
    unit_frames: usize,
}

impl Fusion {
    pub fn new(cam: Camera, cfg: FusionConfig) -> Result<Self, FusionError> {
        cam.validate()
            .map_err(|e| FusionError::Camera(e.to_string()))?;
        let levels = cfg.pyramid_levels.max(1);
        if cam.width >> (levels - 1) < 8 || cam.height >> (levels - 1) < 8 {
            return Err(FusionError::Camera(format!(
                "{}x{} is too small for {levels} pyramid levels",
                cam.width, cam.height
            )));
        }
        let rays = frame::rays(&cam);
        let radial = fuse::radial_confidence(&cam);
        Ok(Self {
            map: SurfelMap::new(cfg.capacity, cfg.capacity_policy),
            cfg,
            cam,
            rays,
            radial,
            time: 0,
            pose: Isometry3::identity(),
            last_tracked: None,
            velocity: Isometry3::identity(),
            failures_in_a_row: 0,
            unit_frames: 0,
        })
    }

    /// Where the map frame is: the first frame's camera is placed at `pose` (default
    /// identity). Only before the first frame.
    pub fn set_initial_pose(&mut self, pose: Isometry3<f64>) {
        if self.time == 0 {
            self.pose = pose;
        }
    }

    pub fn camera(&self) -> &Camera {
        &self.cam
    }

    pub fn config(&self) -> &FusionConfig {
        &self.cfg
    }

    pub fn map(&self) -> &SurfelMap {
        &self.map
    }

    /// The latest camera pose in the map.
    pub fn pose(&self) -> Isometry3<f64> {
        self.pose
    }

    /// Frames integrated so far.
    pub fn time(&self) -> u32 {
        self.time
    }

    /// Consecutive frames that failed to track.
    pub fn failures_in_a_row(&self) -> usize {
        self.failures_in_a_row
    }

    /// Whether a surfel is stable and in the active window now.
    pub fn is_active_stable(&self, s: &Surfel) -> bool {
        s.confidence >= self.cfg.fuse.confidence_threshold
            && fuse::is_active(s, self.time, self.cfg.fuse.time_window)
    }

    /// The model rendered at a pose (for viewers and tests): stable active surfels.
    pub fn render(&self, camera_in_map: &Isometry3<f64>) -> predict::Prediction {
        predict::render(
            self.map.surfels(),
            |s| self.is_active_stable(s),
            &self.cam,
            &self.rays,
            camera_in_map,
            self.cfg.fuse.depth_gate,
        )
    }

    fn guess(&self, kinematic: Option<&Isometry3<f64>>) -> Isometry3<f64> {
        let guess = match self.last_tracked {
            None => self.pose,
            Some((pose, last_kin)) => match (self.cfg.kinematic_guess, last_kin, kinematic) {
                (true, Some(k0), Some(k1)) => pose * (k0.inverse() * k1),
                _ => pose * self.velocity,
            },
        };
        renormalized(guess)
    }

    /// Integrates one frame: pose, then (when tracked) fusion and cleaning.
    pub fn integrate(&mut self, input: &FusionFrame<'_>) -> Result<FusionOutput, FusionError> {
        let (w, h) = (self.cam.width, self.cam.height);
        let n = w as usize * h as usize;
        let size = |what, got, needed| FusionError::Size {
            what,
            got,
            needed,
            width: w,
            height: h,
        };
        if input.rgb.len() != 3 * n {
            return Err(size("the rgb8 image", input.rgb.len(), 3 * n));
        }
        if input.depth.len() != n {
            return Err(size("the depth image", input.depth.len(), n));
        }
        if let Some(k) = &input.kinematic_pose
            && !(k.translation.vector.iter().all(|x| x.is_finite())
                && k.rotation.coords.iter().all(|x| x.is_finite()))
        {
            return Err(FusionError::KinematicPose);
        }
        let (lo, hi) = (self.cfg.min_depth, self.cfg.max_depth);
        let depth: Vec<f32> = input
            .depth
            .iter()
            .map(|&d| {
                if d.is_finite() && d >= lo && d <= hi {
                    d
                } else {
                    f32::NAN
                }
            })
            .collect();
        let now = self.time;
        self.time += 1;
        let valid = depth.iter().filter(|d| d.is_finite()).count();
        let guess = self.guess(input.kinematic_pose.as_ref());
        if valid < self.cfg.track.min_inliers {
            return Ok(self.failed(
                now,
                guess,
                input.kinematic_pose,
                TrackFailure::NoDepth { valid },
            ));
        }
        let mut times = PhaseTimes::default();
        let clock = std::time::Instant::now();
        let mut frame = FramePyramid::new(
            &self.cam,
            &self.rays,
            input.rgb,
            &depth,
            self.cfg.pyramid_levels,
        );
        let mut scale = frame.median_depth;
        times.preprocess = clock.elapsed().as_secs_f64();
        let (pose, tracking) = if self.map.is_empty() {
            (guess, Tracking::Started)
        } else if self.failures_in_a_row >= self.cfg.restart_after.max(1) {
            let after_failures = self.failures_in_a_row;
            (guess, Tracking::Restarted { after_failures })
        } else {
            // The model to track against: stable active surfels, and those seen in the
            // last fused frames (so that the first frames, all unstable, can be tracked).
            // Where that shows too little (a restart after failures), every active surfel.
            let recent = now.saturating_sub(2);
            let window = self.cfg.fuse.time_window;
            let threshold = self.cfg.fuse.confidence_threshold;
            let layer = self.cfg.fuse.depth_gate;
            let mut prediction = predict::render(
                self.map.surfels(),
                |s| {
                    fuse::is_active(s, now, window)
                        && (s.confidence >= threshold || s.last_update >= recent)
                },
                &self.cam,
                &self.rays,
                &guess,
                layer,
            );
            if prediction.coverage() < self.cfg.min_model_pixels {
                prediction = predict::render(
                    self.map.surfels(),
                    |s| fuse::is_active(s, now, window),
                    &self.cam,
                    &self.rays,
                    &guess,
                    layer,
                );
            }
            let coverage = prediction.coverage();
            if coverage < self.cfg.min_model_pixels {
                return Ok(self.failed(
                    now,
                    guess,
                    input.kinematic_pose,
                    TrackFailure::NoModel { coverage },
                ));
            }
            let mut model = vec![prediction.level];
            for l in 1..self.cfg.pyramid_levels {
                let next = model[l - 1].downsampled(frame::EDGE_JUMP);
                model.push(next);
            }
            times.predict = clock.elapsed().as_secs_f64() - times.preprocess;
            let prior = if input.kinematic_pose.is_some()
                && self.last_tracked.is_some_and(|(_, k)| k.is_some())
            {
                self.cfg.kinematic_prior
            } else {
                None
            };
            match track::track(&model, &frame.levels, scale, &self.cfg.track, prior) {
                Ok(r) => {
                    // The frame is fused in the model's unit, as it was tracked.
                    if r.depth_scale != 1.0 {
                        frame.scale_depth(r.depth_scale as f32);
                        scale = frame.median_depth;
                    }
                    (
                        renormalized(guess * r.correction),
                        Tracking::Tracked(Box::new(r)),
                    )
                }
                Err(e) => return Ok(self.failed(now, guess, input.kinematic_pose, e)),
            }
        };
        let before_fuse = clock.elapsed().as_secs_f64();
        times.track = before_fuse - times.preprocess - times.predict;
        // Motion weighting from this frame's motion against the last fused pose.
        let weight = match self.last_tracked {
            Some((last, _)) => {
                let m = last.inverse() * pose;
                let v = (m.translation.vector.norm() / scale).max(m.rotation.angle());
                let f = (v / self.cfg.fast_motion).min(1.0);
                (1.0 - f).max(0.5) as f32
            }
            None => 1.0,
        };
        let stats = fuse::fuse(
            &mut self.map,
            &frame,
            input.rgb,
            &self.rays,
            &self.radial,
            &pose,
            now,
            weight,
            &self.cfg.fuse,
        );
        if let Some((last, _)) = self.last_tracked {
            self.velocity = renormalized(last.inverse() * pose);
        }
        if self.cfg.track.depth_scale_prior.is_some() {
            self.follow_depth_unit(&tracking, &pose);
        }
        times.fuse = clock.elapsed().as_secs_f64() - before_fuse;
        self.last_tracked = Some((pose, input.kinematic_pose));
        self.pose = pose;
        self.failures_in_a_row = 0;
        let mut out = self.output(now, tracking, stats);
        out.times = times;
        Ok(out)
    }

    /// Moves the map's unit towards this frame's: the frame was fused at the map's unit
    /// (its depth scaled by s), so in logs the map's unit is the frame's + ln s; the
    /// running mean over n frames moves it by −ln s / n. The map is scaled about the
    /// camera, so the camera's pose in it stays.
    fn follow_depth_unit(&mut self, tracking: &Tracking, pose: &Isometry3<f64>) {
        let log_scale = match tracking {
            Tracking::Started => 0.0,
            Tracking::Tracked(r) => r.depth_scale.ln(),
            // Fused at its guess without a check of its unit: not counted.
            Tracking::Restarted { .. } | Tracking::Failed(_) => return,
        };
        self.unit_frames += 1;
        let gamma =
            (1.0 / self.unit_frames as f64).max(1.0 / self.cfg.depth_unit_window.max(1) as f64);
        let lambda = (-gamma * log_scale).exp();
        if lambda != 1.0 {
            let c = pose.translation.vector.cast::<f32>();
            self.map
                .scale_about(nalgebra::Point3::from(c), lambda as f32);
            self.velocity.translation.vector *= lambda;
        }
    }

    fn failed(
        &mut self,
        now: u32,
        guess: Isometry3<f64>,
        kinematic: Option<Isometry3<f64>>,
        why: TrackFailure,
    ) -> FusionOutput {
        self.pose = guess;
        self.failures_in_a_row += 1;
        // The guess stands in for the last tracked pose, so that the next guess chains
        // the robot's motion from here; the velocity of an untracked frame is unknown.
        if self.last_tracked.is_some() {
            self.last_tracked = Some((guess, kinematic));
        }
        self.velocity = Isometry3::identity();
        self.output(now, Tracking::Failed(why), FuseStats::default())
    }

    fn output(&self, now: u32, tracking: Tracking, fuse: FuseStats) -> FusionOutput {
        let threshold = self.cfg.fuse.confidence_threshold;
        let window = self.cfg.fuse.time_window;
        let (mut active, mut stable) = (0, 0);
        for s in self.map.surfels() {
            if fuse::is_active(s, now, window) {
                active += 1;
            }
            if s.confidence >= threshold {
                stable += 1;
            }
        }
        FusionOutput {
            time: now,
            camera_in_map: self.pose,
            tracking,
            fuse,
            surfels: self.map.len(),
            active,
            stable,
            times: PhaseTimes::default(),
        }
    }
}
