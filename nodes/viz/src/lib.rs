//! Logs the metriscope contract topics to rerun: what a person looks at to see the graph
//! work. No middleware here: [`Viz`] takes decoded messages; the `viz` node wires it to the
//! topics (live over DDS or offline over bags).
//!
//! The entity tree (`docs/viz.md` has the same in users' words):
//!
//! | entity | archetype | from |
//! |---|---|---|
//! | `world` | ViewCoordinates (right-handed, z up) | the robot's base frame |
//! | `world/camera` | Transform3D | `/kinematics/camera_pose` |
//! | `world/camera/image` | Pinhole | `/camera/camera_info` (K and size) |
//! | `world/camera/image/rgb` | Image | `/camera/image_raw` |
//! | `world/camera/image/metric_depth` | DepthImage (metres) | `/metric_depth` |
//! | `world/surfel_cloud` | Points3D (colours, radii) | `/surfel_cloud` |
//! | `world/fusion_camera` | Transform3D | `/fusion/pose` |
//! | `world/trajectory/kinematics`, `…/fusion` | LineStrips3D | the poses so far |
//! | `relative/camera` | Transform3D | `/tracker/pose` (the tracker's odometry, relative units) |
//! | `relative/camera/image` | Pinhole | `/camera/camera_info` |
//! | `relative/camera/image/depth` | DepthImage (relative units) | `/depth/relative` |
//! | `relative/trajectory/tracker` | LineStrips3D | the tracker's poses so far |
//! | `scale/raw`, `scale/filtered` | Scalars | `/scale` (`raw_ratio`, `scale` while valid) |
//! | `scale/confidence` | Scalars | `/scale` (`confidence`, every message) |
//!
//! Everything is on one timeline, `stamp`, the messages' header stamps. Fusion's map is
//! drawn in the robot's base frame: the launched graph runs fusion with
//! `map_origin: kinematics`, where the two coincide.

use std::collections::BTreeMap;
use std::path::PathBuf;

use metriscope_camera::Camera;
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::image_convert::{PayloadError, depth_mm, rgb8};
use metriscope_msgs::metriscope_msgs::ScaleEstimate;
use metriscope_msgs::pose_convert::isometry;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image, PointCloud2};
use metriscope_msgs::std_msgs::Header;
use metriscope_msgs::surfel_cloud::from_cloud;
use rerun::RecordingStream;
use rerun::blueprint::{
    Blueprint, BlueprintActivation, ContainerLike, Horizontal, Spatial2DView, Spatial3DView, Tabs,
    TimeSeriesView, Vertical,
};
use rerun::external::re_uri;

/// The timeline every message is logged on: its header stamp.
pub const TIMELINE: &str = "stamp";

/// Entity paths, named once (the tests and `docs/viz.md` use the same).
pub mod paths {
    pub const WORLD: &str = "world";
    pub const CAMERA: &str = "world/camera";
    pub const IMAGE_PLANE: &str = "world/camera/image";
    pub const RGB: &str = "world/camera/image/rgb";
    pub const METRIC_DEPTH: &str = "world/camera/image/metric_depth";
    pub const SURFEL_CLOUD: &str = "world/surfel_cloud";
    pub const FUSION_CAMERA: &str = "world/fusion_camera";
    pub const KINEMATIC_TRAJECTORY: &str = "world/trajectory/kinematics";
    pub const FUSION_TRAJECTORY: &str = "world/trajectory/fusion";
    pub const RELATIVE_CAMERA: &str = "relative/camera";
    pub const RELATIVE_IMAGE_PLANE: &str = "relative/camera/image";
    pub const RELATIVE_DEPTH: &str = "relative/camera/image/depth";
    pub const TRACKER_TRAJECTORY: &str = "relative/trajectory/tracker";
    pub const SCALE_RAW: &str = "scale/raw";
    pub const SCALE_FILTERED: &str = "scale/filtered";
    pub const SCALE_CONFIDENCE: &str = "scale/confidence";
}

/// Why a message could not be shown, or rerun could not be reached.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error(transparent)]
    Payload(#[from] PayloadError),
    #[error("camera_info: {0}")]
    CameraInfo(String),
    #[error("rerun: {0}")]
    Rerun(#[from] rerun::RecordingStreamError),
    #[error("rerun file {path}: {err}")]
    File {
        path: PathBuf,
        err: rerun::sink::FileSinkError,
    },
    #[error(
        "rerun viewer address {addr:?}: {why} (expected e.g. rerun+http://127.0.0.1:9876/proxy)"
    )]
    Address { addr: String, why: String },
    #[error(
        "could not spawn the rerun viewer: {0} (install it with `pip install rerun-sdk==0.36.3`, or use save / connect)"
    )]
    Spawn(#[from] rerun::SpawnError),
    #[error("nothing to log to: set at least one of save (FILE.rrd), connect (ADDR) and spawn")]
    NoSink,
}

/// Where the recording goes; any combination.
#[derive(Debug, Clone, Default)]
pub struct Sinks {
    /// Write an `.rrd` file.
    pub save: Option<PathBuf>,
    /// Stream to a running viewer (`rerun+http://HOST:PORT/proxy`).
    pub connect: Option<String>,
    /// Start a viewer (the `rerun` program on PATH) and stream to it.
    pub spawn: bool,
}

/// The default address of a local viewer, loopback only.
pub fn default_viewer_address() -> String {
    format!(
        "rerun+http://127.0.0.1:{}/proxy",
        rerun::DEFAULT_SERVER_PORT
    )
}

impl Sinks {
    /// Opens a recording stream to these sinks.
    pub fn open(&self, application_id: &'static str) -> Result<RecordingStream, VizError> {
        let mut sinks: Vec<Box<dyn rerun::sink::LogSink>> = Vec::new();
        if let Some(path) = &self.save {
            let file = rerun::sink::FileSink::new(path.clone()).map_err(|err| VizError::File {
                path: path.clone(),
                err,
            })?;
            sinks.push(Box::new(file));
        }
        let mut addr = self.connect.clone();
        if self.spawn {
            let opts = rerun::SpawnOptions::default();
            rerun::spawn(&opts)?;
            addr.get_or_insert_with(|| format!("rerun+http://127.0.0.1:{}/proxy", opts.port));
        }
        if let Some(addr) = addr {
            let uri = match addr.parse::<re_uri::RedapUri>() {
                Ok(re_uri::RedapUri::Proxy(uri)) => uri,
                Ok(_) => {
                    return Err(VizError::Address {
                        addr,
                        why: "not a viewer's proxy address".into(),
                    });
                }
                Err(e) => {
                    return Err(VizError::Address {
                        addr,
                        why: e.to_string(),
                    });
                }
            };
            sinks.push(Box::new(rerun::sink::GrpcSink::new(uri)));
        }
        if sinks.is_empty() {
            return Err(VizError::NoSink);
        }
        Ok(rerun::RecordingStreamBuilder::new(application_id).set_sinks(sinks)?)
    }
}

/// What [`Viz`] logs and how much.
#[derive(Debug, Clone)]
pub struct VizOptions {
    /// Log every n-th image and depth image (1: all). Images dominate a recording's size
    /// (≈ 1 MB a frame at 320×256 for colour and two depths).
    pub image_every: u64,
    /// Re-log each trajectory every n-th pose (and at the end); a trajectory is one line
    /// strip of all its poses so far.
    pub trajectory_every: usize,
    /// Send the default layout (3D scene beside image, depths and scale).
    pub blueprint: bool,
}

impl Default for VizOptions {
    fn default() -> Self {
        Self {
            image_every: 1,
            trajectory_every: 10,
            blueprint: true,
        }
    }
}

/// How many of each kind were received (images and depths: before `image_every` thins them).
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct VizCounts {
    pub images: u64,
    pub metric_depths: u64,
    pub relative_depths: u64,
    pub kinematic_poses: u64,
    pub tracker_poses: u64,
    pub fusion_poses: u64,
    pub clouds: u64,
    pub scales: u64,
    pub camera_infos: u64,
}

/// A trajectory drawn as one line strip; decimated by 2 when it outgrows `MAX_POINTS`, so
/// that re-logging it stays cheap on long runs.
#[derive(Debug, Default)]
struct Trajectory {
    points: Vec<[f32; 3]>,
    seen: usize,
    stride: usize,
}

impl Trajectory {
    const MAX_POINTS: usize = 4096;

    fn push(&mut self, p: [f32; 3]) {
        self.stride = self.stride.max(1);
        if self.seen.is_multiple_of(self.stride) {
            self.points.push(p);
            if self.points.len() > Self::MAX_POINTS {
                self.points = self.points.iter().step_by(2).copied().collect();
                self.stride *= 2;
            }
        }
        self.seen += 1;
    }

    /// The positions so far as one line strip, 0.3 mm thick (scene scale).
    fn strip(&self) -> rerun::LineStrips3D {
        rerun::LineStrips3D::new([self.points.clone()]).with_radii([0.0003])
    }
}

/// Logs decoded metriscope messages to a rerun recording.
pub struct Viz {
    rec: RecordingStream,
    opts: VizOptions,
    /// The last camera logged, to log the pinhole only on change.
    camera: Option<Camera>,
    trajectories: BTreeMap<&'static str, Trajectory>,
    last_stamp: i64,
    counts: VizCounts,
}

impl std::fmt::Debug for Viz {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Viz").field("counts", &self.counts).finish()
    }
}

fn stamp_ns(h: &Header) -> i64 {
    h.stamp.to_nanos()
}

/// A pose as rerun's translation and unit quaternion, checked as every node checks poses.
fn translation_rotation(p: &PoseStamped) -> Result<([f32; 3], [f32; 4]), VizError> {
    let iso = isometry(&p.pose)?;
    let t = iso.translation.vector.cast::<f32>();
    let q = iso.rotation.coords.cast::<f32>();
    Ok(([t.x, t.y, t.z], [q.x, q.y, q.z, q.w]))
}

/// Depth (REP 118, 32FC1 or 16UC1) as f32 in the image's own unit (metres, or the
/// relative unit), invalid pixels NaN, as little-endian bytes.
fn depth_f32_bytes(img: &Image) -> Result<Vec<u8>, VizError> {
    let mm = depth_mm(img)?;
    let mut out = Vec::with_capacity(4 * mm.len());
    for v in mm {
        out.extend_from_slice(&((v / 1000.0) as f32).to_le_bytes());
    }
    Ok(out)
}

impl Viz {
    /// Starts logging to `rec`: the world's axes, the scale series' styles and (with
    /// `opts.blueprint`) the default layout.
    pub fn new(rec: RecordingStream, opts: VizOptions) -> Result<Self, VizError> {
        rec.log_static(paths::WORLD, &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        rec.log_static(
            paths::SCALE_RAW,
            &rerun::SeriesPoints::new()
                .with_names(["raw ratio"])
                .with_marker_sizes([1.5]),
        )?;
        rec.log_static(
            paths::SCALE_FILTERED,
            &rerun::SeriesLines::new().with_names(["scale (filtered)"]),
        )?;
        rec.log_static(
            paths::SCALE_CONFIDENCE,
            &rerun::SeriesLines::new().with_names(["confidence"]),
        )?;
        rec.log_static(
            paths::KINEMATIC_TRAJECTORY,
            &rerun::LineStrips3D::update_fields()
                .with_colors([rerun::Color::from_rgb(40, 160, 255)]),
        )?;
        if opts.blueprint {
            default_blueprint().send(
                &rec,
                BlueprintActivation {
                    make_active: true,
                    make_default: true,
                },
            )?;
        }
        Ok(Self {
            rec,
            opts,
            camera: None,
            trajectories: BTreeMap::new(),
            last_stamp: 0,
            counts: VizCounts::default(),
        })
    }

    pub fn counts(&self) -> &VizCounts {
        &self.counts
    }

    fn at(&mut self, h: &Header) {
        let t = stamp_ns(h);
        self.last_stamp = self.last_stamp.max(t);
        self.rec.set_timestamp_nanos_since_epoch(TIMELINE, t);
    }

    /// The camera model of both image planes (metric and relative); logged when it changes.
    pub fn camera_info(&mut self, ci: &CameraInfo) -> Result<(), VizError> {
        let cam = Camera::from_camera_info(ci.width, ci.height, &ci.k, &ci.d, &ci.distortion_model)
            .map_err(|e| VizError::CameraInfo(e.to_string()))?;
        if self.camera == Some(cam) {
            return Ok(());
        }
        self.camera = Some(cam);
        self.counts.camera_infos += 1;
        self.at(&ci.header);
        let pinhole = rerun::Pinhole::from_focal_length_and_resolution(
            [cam.fx as f32, cam.fy as f32],
            [cam.width as f32, cam.height as f32],
        )
        .with_principal_point([cam.cx as f32, cam.cy as f32])
        .with_camera_xyz(rerun::components::ViewCoordinates::RDF)
        // The image plane drawn a few millimetres in front of the camera (scene scale).
        .with_image_plane_distance(0.01);
        self.rec.log(paths::IMAGE_PLANE, &pinhole)?;
        self.rec.log(paths::RELATIVE_IMAGE_PLANE, &pinhole)?;
        Ok(())
    }

    fn image_due(&self, n: u64) -> bool {
        n.is_multiple_of(self.opts.image_every.max(1))
    }

    /// `/camera/image_raw` (rgb8, bgr8, rgba8, bgra8, mono8).
    pub fn image(&mut self, img: &Image) -> Result<(), VizError> {
        let n = self.counts.images;
        self.counts.images += 1;
        if !self.image_due(n) {
            return Ok(());
        }
        let rgb = rgb8(img)?;
        self.at(&img.header);
        self.rec.log(
            paths::RGB,
            &rerun::Image::from_rgb24(rgb, [img.width, img.height]),
        )?;
        Ok(())
    }

    fn depth(&mut self, path: &str, img: &Image, n: u64) -> Result<(), VizError> {
        if !self.image_due(n) {
            return Ok(());
        }
        let bytes = depth_f32_bytes(img)?;
        self.at(&img.header);
        self.rec.log(
            path,
            &rerun::DepthImage::from_data_type_and_bytes(
                bytes,
                [img.width, img.height],
                rerun::ChannelDatatype::F32,
            )
            .with_meter(1.0)
            .with_colormap(rerun::components::Colormap::Turbo),
        )?;
        Ok(())
    }

    /// `/metric_depth` (32FC1 metres or 16UC1 millimetres): back-projected at the
    /// kinematic camera pose, in metres.
    pub fn metric_depth(&mut self, img: &Image) -> Result<(), VizError> {
        let n = self.counts.metric_depths;
        self.counts.metric_depths += 1;
        self.depth(paths::METRIC_DEPTH, img, n)
    }

    /// `/depth/relative`: back-projected at the tracker's pose, in its own unit.
    pub fn relative_depth(&mut self, img: &Image) -> Result<(), VizError> {
        let n = self.counts.relative_depths;
        self.counts.relative_depths += 1;
        self.depth(paths::RELATIVE_DEPTH, img, n)
    }

    fn pose(
        &mut self,
        entity: &str,
        trajectory: &'static str,
        p: &PoseStamped,
    ) -> Result<(), VizError> {
        let (t, q) = translation_rotation(p)?;
        self.at(&p.header);
        self.rec.log(
            entity,
            &rerun::Transform3D::from_translation_rotation(t, rerun::Quaternion::from_xyzw(q)),
        )?;
        let every = self.opts.trajectory_every.max(1);
        let traj = self.trajectories.entry(trajectory).or_default();
        traj.push(t);
        if traj.seen.is_multiple_of(every) {
            self.rec.log(trajectory, &traj.strip())?;
        }
        Ok(())
    }

    /// `/kinematics/camera_pose`: moves the metric camera.
    pub fn kinematic_pose(&mut self, p: &PoseStamped) -> Result<(), VizError> {
        self.pose(paths::CAMERA, paths::KINEMATIC_TRAJECTORY, p)?;
        self.counts.kinematic_poses += 1;
        Ok(())
    }

    /// `/tracker/pose`: moves the relative camera (relative units).
    pub fn tracker_pose(&mut self, p: &PoseStamped) -> Result<(), VizError> {
        self.pose(paths::RELATIVE_CAMERA, paths::TRACKER_TRAJECTORY, p)?;
        self.counts.tracker_poses += 1;
        Ok(())
    }

    /// `/fusion/pose`: fusion's camera in its map.
    pub fn fusion_pose(&mut self, p: &PoseStamped) -> Result<(), VizError> {
        self.pose(paths::FUSION_CAMERA, paths::FUSION_TRAJECTORY, p)?;
        self.counts.fusion_poses += 1;
        Ok(())
    }

    /// `/surfel_cloud`: the surfels as discs of their radius, in their colour.
    pub fn surfel_cloud(&mut self, cloud: &PointCloud2) -> Result<(), VizError> {
        let points = from_cloud(cloud)?;
        self.at(&cloud.header);
        let positions = points.iter().map(|p| p.position);
        let colors = points
            .iter()
            .map(|p| rerun::Color::from_unmultiplied_rgba(p.rgba[0], p.rgba[1], p.rgba[2], 255));
        let radii = points.iter().map(|p| p.radius);
        self.rec.log(
            paths::SURFEL_CLOUD,
            &rerun::Points3D::new(positions)
                .with_colors(colors)
                .with_radii(radii),
        )?;
        self.counts.clouds += 1;
        Ok(())
    }

    /// `/scale`: the pair's raw ratio (when finite), the filtered scale (while valid) and
    /// the confidence of every message. The confidence is what shows a stretch without a
    /// scale: the stereo chain's frames before its first stereo scale have neither of the
    /// other two.
    pub fn scale(&mut self, s: &ScaleEstimate) -> Result<(), VizError> {
        self.at(&s.header);
        if s.confidence.is_finite() {
            self.rec.log(
                paths::SCALE_CONFIDENCE,
                &rerun::Scalars::new([s.confidence]),
            )?;
        }
        if s.raw_ratio.is_finite() {
            self.rec
                .log(paths::SCALE_RAW, &rerun::Scalars::new([s.raw_ratio]))?;
        }
        if s.valid && s.scale.is_finite() {
            self.rec
                .log(paths::SCALE_FILTERED, &rerun::Scalars::new([s.scale]))?;
        }
        self.counts.scales += 1;
        Ok(())
    }

    /// Logs the trajectories' last state and flushes everything to the sinks.
    pub fn finish(mut self) -> Result<VizCounts, VizError> {
        self.rec
            .set_timestamp_nanos_since_epoch(TIMELINE, self.last_stamp);
        for (path, traj) in &self.trajectories {
            if !traj.points.is_empty() {
                self.rec.log(*path, &traj.strip())?;
            }
        }
        if let Err(e) = self.rec.flush_blocking() {
            log::warn!("rerun: flushing the recording: {e}");
        }
        Ok(std::mem::take(&mut self.counts))
    }
}

/// The first view: the 3D scene in the robot's frame (camera, back-projected metric depth,
/// surfels, trajectories; a second tab has the tracker's relative scene) beside the image,
/// both depths and the scale.
pub fn default_blueprint() -> Blueprint {
    Blueprint::new(Horizontal::new([
        ContainerLike::from(Tabs::new([
            ContainerLike::from(
                Spatial3DView::new("3D: robot base frame")
                    .with_origin(format!("/{}", paths::WORLD)),
            ),
            ContainerLike::from(
                Spatial3DView::new("3D: tracker (relative units)").with_origin("/relative"),
            ),
        ])),
        ContainerLike::from(Vertical::new([
            ContainerLike::from(
                Spatial2DView::new("image")
                    .with_origin(format!("/{}", paths::IMAGE_PLANE))
                    .with_contents([format!("/{}", paths::RGB)]),
            ),
            ContainerLike::from(
                Spatial2DView::new("metric depth (m)")
                    .with_origin(format!("/{}", paths::IMAGE_PLANE))
                    .with_contents([format!("/{}", paths::METRIC_DEPTH)]),
            ),
            ContainerLike::from(
                Spatial2DView::new("relative depth")
                    .with_origin(format!("/{}", paths::RELATIVE_IMAGE_PLANE))
                    .with_contents([format!("/{}", paths::RELATIVE_DEPTH)]),
            ),
            ContainerLike::from(
                TimeSeriesView::new("scale")
                    .with_origin("/scale")
                    .with_contents([
                        format!("/{}", paths::SCALE_RAW),
                        format!("/{}", paths::SCALE_FILTERED),
                    ]),
            ),
            // Its own axis: 0..1 beside scales of a few hundredths would flatten them.
            ContainerLike::from(
                TimeSeriesView::new("scale confidence")
                    .with_origin(format!("/{}", paths::SCALE_CONFIDENCE)),
            ),
        ])),
    ]))
    .with_auto_views(false)
}
