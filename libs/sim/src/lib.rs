//! A SCARED-like endoscopy simulator: what a camera on `urdf/endoscope_arm.urdf` sees of a
//! tissue surface as the arm moves, with exact ground truth (depth, camera pose, surface).
//! Deterministic per seed; appearance randomised per seed so that networks trained on it
//! see variety (colour, texture scale, vessels, fat, wetness, light, exposure, noise, lens).
//!
//! The core has no middleware: [`Simulation`] yields frames and joint samples; the CLI
//! (`metriscope sim`) writes them to a bag.

pub mod kinematic_error;
pub mod ply;
pub mod render;
pub mod rng;
pub mod surface;
pub mod texture;
pub mod trajectory;

use nalgebra::Isometry3;

pub use kinematic_error::{KinematicError, KinematicErrorModel, Range};
pub use metriscope_camera::{Camera, plumb_bob};
pub use render::{Frame, Lighting, Renderer, Sensor};
pub use surface::{HeightField, Mesh, Shape};
pub use texture::Style;
pub use trajectory::{ArmView, JOINTS, Move, Trajectory};

use rng::SimRng;

/// Which seeds are for what (the evaluation protocol). Settings — filter constants,
/// thresholds, training choices — may be chosen on training and tuning seeds; numbers are
/// reported from test seeds, on which nothing is chosen. Seeds below 100 (the shipped bags
/// 11 and 22, and older tests' scenes) have been looked at while choosing settings: they
/// count as tuning seeds.
pub mod seeds {
    use std::ops::Range;

    /// Sequences depth networks are trained on (100–115 the relative weights, 200–202 the
    /// metric student's labels, 300–307 the self-supervised adaptation runs).
    pub const TRAINING: Range<u64> = 100..900;
    /// Validation during training (checkpoint choice).
    pub const VALIDATION: Range<u64> = 900..1000;
    /// Anything may be chosen on these.
    pub const TUNING: Range<u64> = 1000..2000;
    /// Reported numbers; nothing is chosen on these. Blocks in use: 5601–5604 the depth
    /// table per style, 5731–5753 the DDSO sweep on true depth, 5811–5818 self-supervised
    /// adaptation, 5921–5928 the held-out chain check, 5841–5848 self-supervised
    /// adaptation with known poses, 5851–5858 (`fatty`) and 5861–5868 (`mottled`) metric
    /// depth in both modes, 5871–5879 surfel fusion (5871–5878 its tests, 5879 the Open3D
    /// comparison), 5881–5884 surfel fusion from metric depth, 5891–5892 tracking and fusion of binned
    /// 640×512 input, 5931–5938 the kinematic stereo scale's first score, 5941–5948 its
    /// score in the node (`scale_source: kinematic_stereo`), 5951–5958 its score with and
    /// without `stereo_prior_range`, 5961–5998 its later fresh blocks (ADR 0018–0021),
    /// 5611–5618 its score with and without `stereo_scale_model: quadratic` (ADR 0022).
    /// Used up (run while a setting was
    /// being chosen, no longer held out): 5001–5523 (the DDSO filter), 5801–5808 (a
    /// choice between two weight sets), 5821–5828 (seen while the tracker's restart went
    /// into the chain check), 5831–5838 and 5901–5908 (the chain check's blocks that chose
    /// to leave DDSO's rotation correction off), 5911–5918 (the chain check's block scored
    /// with the correction off and on before its roll gate was chosen). Retired: 5701–5723 (the DDSO sweep before the ground-truth
    /// depth was made exact along each pixel's ray).
    pub const TEST: Range<u64> = 5000..6000;
}

/// Named scenes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scenario {
    /// Smooth bumps and dents (abdominal wall, liver).
    Abdomen,
    /// Meandering folds (stomach rugae, colon haustra).
    Folds,
    /// A bowl with walls rising around the view.
    Cavity,
    /// Nearly flat tissue seen face-on: low swellings and narrow creases, a depth range of
    /// a few per cent (a flat depth scores about what it does on laparoscopic keyframes).
    Wall,
}

impl Scenario {
    pub const ALL: [Scenario; 4] = [
        Scenario::Abdomen,
        Scenario::Folds,
        Scenario::Cavity,
        Scenario::Wall,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Scenario::Abdomen => "abdomen",
            Scenario::Folds => "folds",
            Scenario::Cavity => "cavity",
            Scenario::Wall => "wall",
        }
    }

    fn shape(self) -> Shape {
        match self {
            Scenario::Abdomen => Shape::Bumps,
            Scenario::Folds => Shape::Folds,
            Scenario::Cavity => Shape::Bowl,
            Scenario::Wall => Shape::Wall,
        }
    }
}

/// The one of `all` named `s`, or an error naming `what` and the known names (the
/// parser of every named choice of the simulator).
pub(crate) fn parse_named<T: Copy>(
    s: &str,
    what: &str,
    all: &[T],
    name: fn(T) -> &'static str,
) -> Result<T, String> {
    all.iter().copied().find(|x| name(*x) == s).ok_or_else(|| {
        let known: Vec<&str> = all.iter().map(|x| name(*x)).collect();
        format!("unknown {what} `{s}` (known: {})", known.join(", "))
    })
}

impl std::str::FromStr for Scenario {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        parse_named(s, "scenario", &Self::ALL, Scenario::name)
    }
}

/// What to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub scenario: Scenario,
    /// Appearance family (texture, reflectance, colour, lighting).
    pub style: Style,
    pub seed: u64,
    pub frames: usize,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    /// Joint state rate (Hz).
    pub joint_rate: f64,
    /// What is wrong with the reported kinematics (jitter, drift, hand-eye error,
    /// latency, dropped and repeated samples), drawn per seed.
    pub kinematic_error: KinematicErrorModel,
    /// Stamp of the first frame, ns since the epoch.
    pub start_ns: i64,
    /// Mesh grid vertices per side.
    pub mesh_resolution: usize,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            scenario: Scenario::Abdomen,
            style: Style::Mottled,
            seed: 0,
            frames: 100,
            width: 320,
            height: 256,
            fps: 25.0,
            joint_rate: 100.0,
            kinematic_error: KinematicErrorModel::REALISTIC,
            start_ns: 1_700_000_000_000_000_000,
            mesh_resolution: 321,
        }
    }
}

/// A bad configuration.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("invalid simulation setting: {0}")]
    Config(String),
    #[error("robot model: {0}")]
    Model(#[from] metriscope_robot::ModelError),
}

impl SimConfig {
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |m: String| Err(SimError::Config(m));
        if self.frames == 0 {
            return bad("frames must be at least 1".into());
        }
        if self.width < 16 || self.height < 16 || self.width > 8192 || self.height > 8192 {
            return bad(format!(
                "image size {}x{} is out of 16..=8192",
                self.width, self.height
            ));
        }
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if !(positive(self.fps) && positive(self.joint_rate)) {
            return bad("fps and joint_rate must be positive".into());
        }
        self.kinematic_error.validate().map_err(SimError::Config)?;
        if self.mesh_resolution < 8 {
            return bad("mesh_resolution must be at least 8".into());
        }
        Ok(())
    }
}

/// One simulated video frame with its ground truth.
#[derive(Debug, Clone)]
pub struct SimFrame {
    pub index: usize,
    pub stamp_ns: i64,
    pub rgb: Vec<u8>,
    /// z-depth, metres, NaN = no surface.
    pub depth: Vec<f32>,
    /// True camera optical frame in `base_link` (the model's optical frame at the true
    /// joints, times the hand-eye error).
    pub camera_pose: Isometry3<f64>,
    /// True joints (yaw, pitch, insertion, roll).
    pub joints: [f64; 4],
}

/// A joint state as the robot reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct JointSample {
    pub stamp_ns: i64,
    pub positions: [f64; 4],
}

/// A configured simulation.
#[derive(Debug)]
pub struct Simulation {
    pub config: SimConfig,
    pub arm: ArmView,
    pub field: HeightField,
    pub trajectory: Trajectory,
    /// This sequence's kinematic error (ground truth).
    pub kinematic_error: KinematicError,
    renderer: Renderer,
    noise_rng: SimRng,
}

/// Width of the sensor the newer styles' noise is added at (SCARED's 1280×1024).
pub const NATIVE_WIDTH: u32 = 1280;

/// Base intrinsics at 320×256 (about 64° horizontal field of view, like a 0° scope's).
fn base_camera(rng: &mut SimRng) -> Camera {
    let f = rng.uniform(245.0, 275.0);
    Camera {
        width: 320,
        height: 256,
        fx: f,
        fy: f * rng.uniform(0.995, 1.005),
        cx: 160.0 + rng.uniform(-4.0, 4.0),
        cy: 128.0 + rng.uniform(-4.0, 4.0),
        dist: plumb_bob([
            rng.uniform(-0.12, 0.06),
            rng.uniform(-0.03, 0.05),
            0.0,
            0.0,
            0.0,
        ]),
    }
}

impl Simulation {
    /// Sets up the scene, the camera and the motion (uses `urdf/endoscope_arm.urdf`).
    pub fn new(config: SimConfig) -> Result<Self, SimError> {
        config.validate()?;
        let model =
            metriscope_robot::RobotModel::from_urdf_file(metriscope_robot::default_urdf_path())?;
        let arm = ArmView::new(model, "base_link", "camera_optical_frame")?;
        let seed = config.seed;
        let mut scene_rng = SimRng::derive(seed, config.scenario.name());
        // The tissue lies ~20 cm below the RCM, centred where the scope looks at rest.
        let rest = arm.camera_pose(&[0.0, 0.05, 0.1, 0.0]);
        let dir = rest.rotation * nalgebra::Vector3::z();
        let o = rest.translation.vector;
        let z0 = 0.1016 - scene_rng.uniform(0.2, 0.23);
        let t = (z0 - o.z) / dir.z;
        let centre = (o.x + dir.x * t, o.y + dir.y * t);
        let mut field = HeightField::random(config.scenario.shape(), z0, centre, &mut scene_rng);
        if config.scenario == Scenario::Wall {
            // Face the scope at rest (the plane's normal along −dir), give or take a few
            // degrees, so the view is frontal rather than the oblique one of the floor.
            let mut face = |d: f64| -d / dir.z + scene_rng.uniform(-0.1, 0.1);
            field = field.tilted(face(dir.x), face(dir.y));
        }
        let half_extent = 0.12;
        let mesh = Mesh::from_field(&field, half_extent, config.mesh_resolution);
        let mut look_rng = SimRng::derive(seed, "appearance");
        let style = config.style;
        let appearance =
            texture::Appearance::random_style(&mut look_rng, centre, half_extent, style);
        let camera = base_camera(&mut look_rng).scaled(config.width, config.height);
        let (lighting, sensor) = match style {
            // The first family's draws, unchanged (its renders are byte for byte those
            // before styles existed).
            Style::Mottled => (
                Lighting {
                    power: look_rng.uniform(0.6, 1.4),
                    falloff: look_rng.uniform(1.85, 2.15),
                    offset: [
                        look_rng.uniform(-2e-3, 2e-3),
                        look_rng.uniform(-2e-3, 2e-3),
                        0.0,
                    ],
                    specular: look_rng.uniform(0.05, 0.6),
                    shininess: look_rng.uniform(20.0, 120.0),
                    ambient: look_rng.uniform(0.005, 0.03),
                    wrap: 0.0,
                    fresnel: 0.0,
                },
                Sensor {
                    target: look_rng.uniform(0.18, 0.32),
                    speed: look_rng.uniform(0.05, 0.25),
                    vignetting: look_rng.uniform(0.15, 0.5),
                    read_noise: look_rng.uniform(0.002, 0.01),
                    shot_noise: look_rng.uniform(0.0002, 0.002),
                    exposure_flicker: 0.0,
                    // At the output size: the shipped bags stay byte for byte as rendered.
                    native_width: 0,
                },
            ),
            // Newer families: a wider light power and fall-off, a light further off the
            // lens, exposure flicker — brightness alone must not tell distance — and
            // noise at the native resolution, averaged down as real footage is.
            Style::Glossy | Style::Fatty => {
                let glossy = style == Style::Glossy;
                (
                    Lighting {
                        power: look_rng.uniform(0.4, 2.0),
                        falloff: look_rng.uniform(1.7, 2.3),
                        offset: [
                            look_rng.uniform(-4e-3, 4e-3),
                            look_rng.uniform(-4e-3, 4e-3),
                            0.0,
                        ],
                        specular: if glossy {
                            look_rng.uniform(0.5, 1.2)
                        } else {
                            look_rng.uniform(0.02, 0.15)
                        },
                        shininess: if glossy {
                            look_rng.uniform(30.0, 250.0)
                        } else {
                            look_rng.uniform(8.0, 40.0)
                        },
                        ambient: if glossy {
                            look_rng.uniform(0.005, 0.03)
                        } else {
                            look_rng.uniform(0.03, 0.08)
                        },
                        wrap: if glossy {
                            0.0
                        } else {
                            look_rng.uniform(0.3, 0.8)
                        },
                        fresnel: if glossy {
                            look_rng.uniform(0.5, 2.0)
                        } else {
                            0.0
                        },
                    },
                    Sensor {
                        target: look_rng.uniform(0.15, 0.35),
                        speed: look_rng.uniform(0.05, 0.3),
                        vignetting: look_rng.uniform(0.2, 0.6),
                        read_noise: look_rng.uniform(0.003, 0.012),
                        shot_noise: look_rng.uniform(0.0005, 0.003),
                        exposure_flicker: look_rng.uniform(0.03, 0.1),
                        native_width: NATIVE_WIDTH,
                    },
                )
            }
        };
        let renderer = Renderer::new(camera, lighting, sensor, mesh, appearance, seed);
        let mut motion_rng = SimRng::derive(seed, "motion");
        let duration = config.frames as f64 / config.fps + 0.5;
        let trajectory = Trajectory::random(&arm, &field, duration, &mut motion_rng);
        let kinematic_error = config
            .kinematic_error
            .draw(&mut SimRng::derive(seed, "kinematic error"));
        Ok(Self {
            config,
            arm,
            field,
            trajectory,
            kinematic_error,
            renderer,
            noise_rng: SimRng::derive(seed, "encoders"),
        })
    }

    pub fn camera(&self) -> &Camera {
        &self.renderer.camera
    }

    pub fn mesh(&self) -> &Mesh {
        self.renderer.mesh()
    }

    /// Seconds from the start of frame `i`.
    pub fn frame_time(&self, i: usize) -> f64 {
        i as f64 / self.config.fps
    }

    fn stamp(&self, t: f64) -> i64 {
        self.config.start_ns + (t * 1e9).round() as i64
    }

    /// Renders frame `i` (frames must be rendered in order for the auto exposure).
    pub fn render(&mut self, i: usize) -> SimFrame {
        let t = self.frame_time(i);
        let joints = self.trajectory.at(t);
        let camera_pose = self.true_camera_pose(&joints);
        let frame = self.renderer.render(&camera_pose);
        SimFrame {
            index: i,
            stamp_ns: self.stamp(t),
            rgb: frame.rgb,
            depth: frame.depth,
            camera_pose,
            joints,
        }
    }

    /// The true optical frame at joints `q`: the model's, times the hand-eye error.
    pub fn true_camera_pose(&self, q: &[f64; 4]) -> Isometry3<f64> {
        self.arm.camera_pose(q) * self.kinematic_error.hand_eye
    }

    /// Joint states over the video's span at `joint_rate`, as the arm reports them:
    /// stamped t, measured at t − latency, with drift and jitter; a dropped sample is
    /// missing, a repeated one carries the previous sample's values (the first is never
    /// dropped or repeated). Values are clamped to the joint limits, as encoders report.
    pub fn joint_samples(&mut self) -> Vec<JointSample> {
        let end = self.frame_time(self.config.frames - 1);
        let n = (end * self.config.joint_rate).floor() as usize + 1;
        let e = self.kinematic_error;
        let (rev, pri) = e.jitter;
        let limits = self.arm.limits();
        let mut out: Vec<JointSample> = Vec::with_capacity(n);
        let mut previous: Option<[f64; 4]> = None;
        for k in 0..n {
            let t = k as f64 / self.config.joint_rate;
            let mut q = self.trajectory.at(t - e.latency_s);
            for (j, v) in q.iter_mut().enumerate() {
                let sigma = if j == 2 { pri } else { rev };
                *v += e.drift_per_s[j] * t + sigma * self.noise_rng.normal();
                let (lo, hi) = limits[j];
                *v = v.clamp(lo, hi);
            }
            // No draw for a zero rate, so that the encoder-only model reproduces the
            // shipped bags byte for byte.
            let drop = e.drop_rate > 0.0 && self.noise_rng.chance(e.drop_rate);
            let repeat = e.repeat_rate > 0.0 && self.noise_rng.chance(e.repeat_rate);
            let positions = match previous {
                None => q,
                Some(_) if drop => continue,
                Some(p) if repeat => p,
                Some(_) => q,
            };
            previous = Some(positions);
            out.push(JointSample {
                stamp_ns: self.stamp(t),
                positions,
            });
        }
        out
    }
}
