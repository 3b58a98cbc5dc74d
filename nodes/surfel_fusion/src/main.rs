//! `surfel_fusion` node: `/camera/image_raw` + `/metric_depth` (matched by stamp; 32FC1
//! metres, 16UC1 millimetres accepted) + `/camera/camera_info`, and optionally
//! `/kinematics/camera_pose` → `/surfel_cloud` (the stable surfels, layout in
//! `docs/topics.md`), `/fusion/pose` (the camera in `map_frame`) and `/tf` (`map_frame` →
//! the camera frame).
//!
//! The map frame is the first fused camera (`map_origin: first_camera`) or, with
//! `map_origin: kinematics`, the robot's base frame: the first fused camera is placed at
//! its kinematic pose.
//!
//! The kinematic pose of a frame is interpolated at its stamp plus `kinematic_time_offset`
//! (the offset `ddso_scale` logs). A frame waits (at most `max_pending` frames) until the
//! kinematics cover its time; a frame the kinematics never cover is fused without them.
//! Live, the inputs keep only the newest few frames, so a node that falls behind drops
//! frames instead of queueing them. A frame that fails to track is logged with its reason
//! and not fused; its pose (the guess) is still published.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::rc::Rc;

use anyhow::{Context as _, bail};
use ddso_scale::{PoseHistory, StampedPose};
use metriscope_camera::Camera;
use metriscope_camera::binning::{DEPTH_AGREEMENT, bin_depth, bin_rgb8, working_camera};
use metriscope_msgs::geometry_msgs::{PoseStamped, TransformStamped};
use metriscope_msgs::image_convert::{depth_f32, rgb8, same_size};
use metriscope_msgs::pose_convert::{isometry, pose_stamped, transform};
use metriscope_msgs::sensor_msgs::{CameraInfo, Image, PointCloud2};
use metriscope_msgs::std_msgs::Header;
use metriscope_msgs::surfel_cloud::{SurfelPoint, to_cloud};
use metriscope_msgs::tf2_msgs::TFMessage;
use metriscope_node_kit::{Node, Publisher, Qos};
use rgbd_tracker::StampMatcher;
use surfel_fusion::{
    CapacityPolicy, Fusion, FusionConfig, FusionFrame, MotionPrior, Surfel, Tracking,
};

/// Images or depths waiting for their partner (by stamp).
const PENDING_PAIRS: usize = 16;
/// Kinematic samples kept (≈ 10 s at 100 Hz).
const KINEMATICS_KEPT: usize = 1024;

/// A matched frame waiting for its kinematics.
struct Pending {
    stamp: i64,
    header: Header,
    rgb: Vec<u8>,
    depth: Vec<f32>,
}

struct Outputs {
    cloud: Publisher<PointCloud2>,
    pose: Publisher<PoseStamped>,
    tf: Publisher<TFMessage>,
}

struct State {
    cfg: FusionConfig,
    fusion: Option<Fusion>,
    camera: Option<Camera>,
    /// Fuse at the input's resolution divided by this (image, depth and camera binned).
    binning: usize,
    matcher: StampMatcher<Image, Image>,
    pending: VecDeque<Pending>,
    max_pending: usize,
    kinematics: Option<PoseHistory>,
    offset_ns: i64,
    out: Outputs,
    map_frame: String,
    /// Place the first fused camera at its kinematic pose (the map in the robot's base
    /// frame) instead of at the origin.
    origin_from_kinematics: bool,
    tf_child: String,
    cloud_period_ns: i64,
    cloud_active_only: bool,
    last_cloud: Option<i64>,
    frames: u64,
    failures: u64,
    /// The depth scales tracking found (with `depth_scale_prior`), for the summary (the
    /// first MAX_SCALES_KEPT).
    depth_scales: Vec<f64>,
}

impl State {
    fn surfel_points(&self, active_only: bool) -> Vec<SurfelPoint> {
        let Some(f) = &self.fusion else {
            return Vec::new();
        };
        let threshold = f.config().fuse.confidence_threshold;
        f.map()
            .surfels()
            .iter()
            .filter(|s| {
                if active_only {
                    f.is_active_stable(s)
                } else {
                    s.confidence >= threshold
                }
            })
            .map(|s| SurfelPoint {
                position: s.position.coords.into(),
                normal: s.normal.into(),
                rgba: [s.color[0], s.color[1], s.color[2], 255],
                radius: s.radius,
                confidence: s.confidence,
            })
            .collect()
    }

    fn publish_cloud(&mut self, stamp: i64, active_only: bool) -> anyhow::Result<()> {
        let points = self.surfel_points(active_only);
        self.last_cloud = Some(stamp);
        self.out.cloud.publish(to_cloud(
            Header::new(stamp, self.map_frame.as_str()),
            &points,
        ))
    }

    /// Matches the newest image–depth pair and queues it for fusion.
    fn pair(&mut self) -> anyhow::Result<()> {
        let Some(cam) = self.camera else {
            return Ok(());
        };
        let Some(matched) = self.matcher.take() else {
            return Ok(());
        };
        let (stamp, img, depth) = matched?;
        same_size((cam.width, cam.height), &img, &depth)?;
        let rgb = rgb8(&img).context("/camera/image_raw")?;
        let d: Vec<f32> = depth_f32(&depth).context("/metric_depth")?;
        let (w, h, b) = (img.width as usize, img.height as usize, self.binning);
        let (rgb, d) = if b > 1 {
            (
                bin_rgb8(&rgb, w, h, b),
                bin_depth(&d, w, h, b, DEPTH_AGREEMENT),
            )
        } else {
            (rgb, d)
        };
        self.pending.push_back(Pending {
            stamp,
            header: img.header,
            rgb,
            depth: d,
        });
        self.drain(false)
    }

    /// Fuses the queued frames whose kinematics have arrived (all of them with `all`, or
    /// when the queue is full, or without a kinematics stream).
    fn drain(&mut self, all: bool) -> anyhow::Result<()> {
        while let Some(front) = self.pending.front() {
            let t = front.stamp + self.offset_ns;
            let ready = match &self.kinematics {
                None => true,
                Some(k) => {
                    all || self.pending.len() > self.max_pending
                        || k.is_empty()
                        || k.latest().is_some_and(|l| l >= t)
                }
            };
            if !ready {
                break;
            }
            let Some(frame) = self.pending.pop_front() else {
                break;
            };
            let kin = self.kinematics.as_ref().and_then(|k| k.at(t));
            self.fuse(frame, kin)?;
        }
        Ok(())
    }

    fn fuse(
        &mut self,
        frame: Pending,
        kin: Option<nalgebra::Isometry3<f64>>,
    ) -> anyhow::Result<()> {
        let Some(cam) = self.camera.map(|c| c.binned(self.binning as u32)) else {
            return Ok(());
        };
        if self.fusion.as_ref().is_some_and(|f| *f.camera() != cam) {
            bail!(
                "camera_info changed during the run; restart the node to fuse with the new camera"
            );
        }
        if self.fusion.is_none() {
            self.fusion = Some(Fusion::new(cam, self.cfg.clone())?);
        }
        let Some(fusion) = self.fusion.as_mut() else {
            return Ok(());
        };
        if fusion.time() == 0
            && self.origin_from_kinematics
            && let Some(k) = kin
        {
            fusion.set_initial_pose(k);
        }
        let out = fusion.integrate(&FusionFrame {
            rgb: &frame.rgb,
            depth: &frame.depth,
            kinematic_pose: kin,
        })?;
        self.frames += 1;
        let header = Header::new(frame.stamp, self.map_frame.as_str());
        self.out
            .pose
            .publish(pose_stamped(header.clone(), &out.camera_in_map))?;
        let child = if self.tf_child.is_empty() {
            frame.header.frame_id.clone()
        } else {
            self.tf_child.clone()
        };
        self.out.tf.publish(TFMessage {
            transforms: vec![TransformStamped {
                header,
                child_frame_id: child,
                transform: transform(&out.camera_in_map),
            }],
        })?;
        let due = self
            .last_cloud
            .is_none_or(|l| frame.stamp - l >= self.cloud_period_ns);
        if due {
            self.publish_cloud(frame.stamp, self.cloud_active_only)?;
        }
        if let Tracking::Tracked(r) = &out.tracking
            && self.cfg.track.depth_scale_prior.is_some()
            && self.depth_scales.len() < MAX_SCALES_KEPT
        {
            log::debug!("frame {}: depth scale {:.5}", frame.stamp, r.depth_scale);
            self.depth_scales.push(r.depth_scale);
        }
        if let Tracking::Failed(why) = out.tracking {
            self.failures += 1;
            bail!("frame {} not fused: {why}", frame.stamp);
        }
        Ok(())
    }
}

fn write_ply(path: &PathBuf, surfels: &[Surfel], frames: u64) -> anyhow::Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("ply_path {}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    surfel_fusion::ply::write_surfels(
        &mut w,
        surfels,
        &format!("metriscope surfel_fusion, map frame, metres, {frames} frames"),
    )
    .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

fn config(node: &Node) -> anyhow::Result<FusionConfig> {
    let d = FusionConfig::default();
    let policy: String = node.param("capacity_policy", "evict_stale".to_owned())?;
    let capacity_policy = match policy.as_str() {
        "evict_stale" => CapacityPolicy::EvictStale,
        "refuse_new" => CapacityPolicy::RefuseNew,
        other => bail!("capacity_policy must be evict_stale or refuse_new, not {other:?}"),
    };
    let prior_t: f64 = node.param("kinematic_prior_translation", 0.0)?;
    let prior_r: f64 = node.param("kinematic_prior_rotation", 0.0)?;
    let kinematic_prior = match (prior_t, prior_r) {
        (t, r) if t == 0.0 && r == 0.0 => None,
        (t, r) if t > 0.0 && r > 0.0 && t.is_finite() && r.is_finite() => Some(MotionPrior {
            sigma_translation: t,
            sigma_rotation: r,
        }),
        _ => bail!(
            "kinematic_prior_translation and kinematic_prior_rotation must both be 0 (off) or both positive"
        ),
    };
    let mut track = d.track.clone();
    track.photometric_weight = node.param("photometric_weight", track.photometric_weight)?;
    track.finest_stride = node.param("finest_stride", track.finest_stride)?;
    track.icp_distance = node.param("icp_distance", track.icp_distance)?;
    let scale_prior: f64 =
        node.param("depth_scale_prior", track.depth_scale_prior.unwrap_or(0.0))?;
    track.depth_scale_prior = if scale_prior == 0.0 {
        None
    } else if scale_prior > 0.0 && scale_prior.is_finite() {
        Some(scale_prior)
    } else {
        bail!(
            "depth_scale_prior must be 0 (off) or a positive σ of the log scale, not {scale_prior}"
        );
    };
    let mut fuse = d.fuse.clone();
    fuse.depth_gate = node.param("depth_gate", fuse.depth_gate)?;
    fuse.normal_gate = node.param("normal_gate", fuse.normal_gate)?;
    fuse.confidence_threshold = node.param("confidence_threshold", fuse.confidence_threshold)?;
    fuse.unstable_age = node.param("unstable_age", fuse.unstable_age)?;
    fuse.time_window = node.param("time_window", fuse.time_window)?;
    fuse.free_space_gate = node.param("free_space_gate", fuse.free_space_gate)?;
    let cfg = FusionConfig {
        capacity: node.param("capacity", d.capacity)?,
        capacity_policy,
        min_depth: node.param("min_depth", d.min_depth)?,
        max_depth: node.param("max_depth", d.max_depth)?,
        track,
        fuse,
        kinematic_guess: node.param("use_kinematics", true)?,
        kinematic_prior,
        depth_unit_window: node.param("depth_unit_window", d.depth_unit_window)?,
        ..d
    };
    if cfg.capacity == 0 || cfg.track.finest_stride == 0 || cfg.depth_unit_window == 0 {
        bail!("capacity, finest_stride and depth_unit_window must be at least 1");
    }
    if !(cfg.min_depth > 0.0 && cfg.max_depth > cfg.min_depth) {
        bail!("need 0 < min_depth < max_depth (metres)");
    }
    Ok(cfg)
}

fn setup(node: &mut Node) -> anyhow::Result<()> {
    let cfg = config(node)?;
    let use_kinematics = cfg.kinematic_guess || cfg.kinematic_prior.is_some();
    let offset_s: f64 = node.param("kinematic_time_offset", 0.0)?;
    if !offset_s.is_finite() {
        bail!("kinematic_time_offset must be finite (seconds)");
    }
    let rate: f64 = node.param("cloud_rate", 1.0)?;
    if !(rate.is_finite() && rate >= 0.0) {
        bail!("cloud_rate must be ≥ 0 Hz (0: every frame)");
    }
    let content: String = node.param("cloud_content", "all".to_owned())?;
    let cloud_active_only = match content.as_str() {
        "all" => false,
        "active" => true,
        other => bail!("cloud_content must be all or active, not {other:?}"),
    };
    let ply: String = node.param("ply_path", String::new())?;
    let origin: String = node.param("map_origin", "first_camera".to_owned())?;
    let origin_from_kinematics = match origin.as_str() {
        "first_camera" => false,
        "kinematics" => true,
        other => bail!("map_origin must be first_camera or kinematics, not {other:?}"),
    };
    log::info!(
        "{}: capacity {} surfels, depth {:.0}–{:.0} mm, kinematics {}, cloud at {rate} Hz ({content})",
        node.name(),
        cfg.capacity,
        cfg.min_depth * 1e3,
        cfg.max_depth * 1e3,
        if use_kinematics {
            format!("on (offset {:.1} ms)", offset_s * 1e3)
        } else {
            "off".into()
        }
    );
    // 1280×1024 endoscope frames are fused at 320×256 with 4.
    let binning: usize = node.param("input_binning", 1usize)?;
    if !(1..=16).contains(&binning) {
        bail!("input_binning must be 1 to 16, not {binning}");
    }
    let state = Rc::new(RefCell::new(State {
        cfg,
        fusion: None,
        camera: None,
        binning,
        matcher: StampMatcher::new(PENDING_PAIRS),
        pending: VecDeque::new(),
        max_pending: node.param("max_pending", 3usize)?,
        kinematics: use_kinematics.then(|| PoseHistory::new(KINEMATICS_KEPT)),
        offset_ns: (offset_s * 1e9).round() as i64,
        out: Outputs {
            cloud: node.publisher::<PointCloud2>("/surfel_cloud", Qos::RELIABLE)?,
            pose: node.publisher::<PoseStamped>("/fusion/pose", Qos::RELIABLE)?,
            tf: node.publisher::<TFMessage>("/tf", Qos::TF)?,
        },
        map_frame: node.param("map_frame", "map".to_owned())?,
        origin_from_kinematics,
        tf_child: node.param("tf_child_frame", String::new())?,
        cloud_period_ns: if rate > 0.0 { (1e9 / rate) as i64 } else { 0 },
        cloud_active_only,
        last_cloud: None,
        frames: 0,
        failures: 0,
        depth_scales: Vec::new(),
    }));

    let s = state.clone();
    node.subscribe::<CameraInfo, _>("/camera/camera_info", Qos::SENSOR_DATA, move |ci| {
        let cam = Camera::from_camera_info(ci.width, ci.height, &ci.k, &ci.d, &ci.distortion_model)
            .context("/camera/camera_info")?;
        let mut st = s.borrow_mut();
        working_camera(&cam, st.binning as u32).context("input_binning")?;
        let first = st.camera.is_none();
        st.camera = Some(cam);
        if first {
            st.pair()?;
        }
        Ok(())
    })?;
    for topic in ["/camera/image_raw", "/metric_depth"] {
        let s = state.clone();
        let is_image = topic == "/camera/image_raw";
        // An image waits for its metric depth (a network's latency later, ≈ 0.2 s at
        // 25 fps): keep enough images for its partner to be there; of the depths, fusion
        // behind its input takes only the newest (it skips frames, never queues them).
        let depth = if is_image { 12 } else { 1 };
        node.subscribe::<Image, _>(topic, Qos::SENSOR_DATA.with_depth(depth), move |img| {
            let mut st = s.borrow_mut();
            let stamp = img.header.stamp.to_nanos();
            if is_image {
                st.matcher.push_image(stamp, img);
            } else {
                st.matcher.push_depth(stamp, img);
            }
            st.pair()
        })?;
    }
    if use_kinematics {
        let s = state.clone();
        node.subscribe::<PoseStamped, _>(
            "/kinematics/camera_pose",
            Qos::SENSOR_DATA.with_depth(50),
            move |p| {
                let pose = isometry(&p.pose).context("/kinematics/camera_pose")?;
                let mut st = s.borrow_mut();
                if let Some(k) = st.kinematics.as_mut() {
                    k.push(StampedPose {
                        stamp_ns: p.header.stamp.to_nanos(),
                        pose,
                    })
                    .context("/kinematics/camera_pose")?;
                }
                st.drain(false)
            },
        )?;
    }
    let s = state.clone();
    node.on_finish(move || {
        let mut st = s.borrow_mut();
        let drained = st.drain(true);
        // The whole map, last: a recording's last /surfel_cloud is the final map.
        if let Some(stamp) = st.last_cloud.or(st.pending.back().map(|p| p.stamp)) {
            st.publish_cloud(stamp, false)?;
        }
        if !ply.is_empty() {
            let path = PathBuf::from(&ply);
            let surfels: Vec<Surfel> = st
                .fusion
                .as_ref()
                .map(|f| {
                    let threshold = f.config().fuse.confidence_threshold;
                    f.map()
                        .surfels()
                        .iter()
                        .filter(|s| s.confidence >= threshold)
                        .copied()
                        .collect()
                })
                .unwrap_or_default();
            write_ply(&path, &surfels, st.frames)?;
            log::info!("wrote {} surfels to {}", surfels.len(), path.display());
        }
        log::info!(
            "fused {} frames ({} not tracked), {} surfels",
            st.frames,
            st.failures,
            st.fusion.as_ref().map_or(0, |f| f.map().len())
        );
        if let Some(summary) = scale_summary(&mut st.depth_scales) {
            log::info!("depth scale against the model: {summary}");
        }
        drained
    });
    Ok(())
}

/// About an hour at 30 fps, 800 kB.
const MAX_SCALES_KEPT: usize = 100_000;

/// Median and 5th–95th percentiles of the depth scales found.
fn scale_summary(scales: &mut [f64]) -> Option<String> {
    if scales.is_empty() {
        return None;
    }
    scales.sort_by(f64::total_cmp);
    let at = |q: f64| scales[((scales.len() - 1) as f64 * q).round() as usize];
    Some(format!(
        "median {:.4}, 5–95 % {:.4}–{:.4} over {} frames",
        at(0.5),
        at(0.05),
        at(0.95),
        scales.len()
    ))
}

fn main() -> std::process::ExitCode {
    metriscope_node_kit::run_main("surfel_fusion", setup)
}
