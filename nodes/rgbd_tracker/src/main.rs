//! `rgbd_tracker` node: `/camera/image_raw` + `/depth/relative` (matched by stamp) +
//! `/camera/camera_info` → `/tracker/pose`, the camera pose in the depth's scale relative
//! to the first tracked frame (frame `odom_frame`). Frames are tracked against a keyframe
//! that moves on with the scope. A frame that fails to track is logged with its reason
//! and skipped (the next one is tracked against the same keyframe); after
//! `max_failures` failures in a row the odometry restarts at the newest frame from the
//! last published pose, so downstream sees one implausible step, never garbage.
//!
//! With `highlight_threshold` ≤ 255 the specular highlights are left out of the tracking
//! behind `/tracker/pose` (they bias the translation, hence the scale), and the frames
//! are tracked a second time with all pixels onto `/tracker/pose_with_highlights`, whose
//! rotation `ddso_scale` uses to find the time offset (without the highlights a
//! low-texture view's rotation is too weak for that). This doubles the tracking cost.

use anyhow::{Context as _, bail};
use metriscope_camera::binning::{DEPTH_AGREEMENT, bin_depth, bin_rgb8, working_camera};
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::image_convert::{depth_f32, rgb8, same_size};
use metriscope_msgs::pose_convert::pose_stamped;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image};
use metriscope_msgs::std_msgs::Header;
use metriscope_node_kit::{Node, Publisher, Qos};
use nalgebra::Isometry3;
use rgbd_tracker::{
    Camera, DualTracker, Failure, HighlightMask, KeyframePolicy, StampMatcher, Tracker,
    TrackerConfig,
};
use std::cell::RefCell;
use std::rc::Rc;

/// Images or depths waiting for their partner (by stamp); older ones are dropped.
const PENDING: usize = 16;

struct State {
    tracker: DualTracker,
    matcher: StampMatcher<Image, Image>,
    camera: Option<Camera>,
    /// Track at the input's resolution divided by this (image, depth and camera binned).
    binning: usize,
    pose_out: Publisher<PoseStamped>,
    with_highlights_out: Option<Publisher<PoseStamped>>,
    frame_id: String,
}

fn publish(
    out: &Publisher<PoseStamped>,
    header: &Header,
    r: Result<Isometry3<f64>, Failure>,
) -> anyhow::Result<()> {
    out.publish(pose_stamped(header.clone(), &r?))
}

impl State {
    /// Tracks the newest image–depth pair, if any, and publishes its pose(s).
    fn pair(&mut self) -> anyhow::Result<()> {
        // Frames wait (bounded) for the first camera_info rather than being lost.
        let Some(cam) = self.camera else {
            return Ok(());
        };
        let Some(matched) = self.matcher.take() else {
            return Ok(());
        };
        let (stamp, img, depth) = matched?;
        same_size((cam.width, cam.height), &img, &depth)?;
        let rgb = rgb8(&img).context("/camera/image_raw")?;
        let d: Vec<f32> = depth_f32(&depth).context("/depth/relative")?;
        let (w, h, b) = (img.width as usize, img.height as usize, self.binning);
        let poses = if b > 1 {
            let rgb = bin_rgb8(&rgb, w, h, b);
            let d = bin_depth(&d, w, h, b, DEPTH_AGREEMENT);
            self.tracker.track(&cam.binned(b as u32), &rgb, &d)
        } else {
            self.tracker.track(&cam, &rgb, &d)
        };
        let header = Header::new(stamp, self.frame_id.as_str());
        // The all-pixel pose first, so that it is out even when the main track fails.
        let with_highlights = match (&self.with_highlights_out, poses.with_highlights) {
            (Some(out), Some(r)) => {
                publish(out, &header, r).context("tracking with the highlights")
            }
            _ => Ok(()),
        };
        publish(&self.pose_out, &header, poses.main)?;
        with_highlights
    }
}

fn setup(node: &mut Node) -> anyhow::Result<()> {
    let d = TrackerConfig::default();
    let cfg = TrackerConfig {
        levels: node.param("pyramid_levels", d.levels)?,
        finest_stride: node.param("finest_stride", d.finest_stride)?,
        photometric_weight: node.param("photometric_weight", d.photometric_weight)?,
        max_translation: node.param("max_translation", d.max_translation)?,
        max_rotation: node.param("max_rotation", d.max_rotation)?,
        ..d
    };
    if cfg.levels == 0 || cfg.finest_stride == 0 {
        bail!("pyramid_levels and finest_stride must be at least 1");
    }
    let kd = KeyframePolicy::default();
    let policy = KeyframePolicy {
        max_translation: node.param("keyframe_translation", kd.max_translation)?,
        max_rotation: node.param("keyframe_rotation", kd.max_rotation)?,
        min_overlap: node.param("keyframe_overlap", kd.min_overlap)?,
    };
    // 245 with 2 px: README, "Specular highlights".
    let threshold: usize = node.param("highlight_threshold", 245usize)?;
    let highlights = HighlightMask {
        threshold: threshold.min(256) as u16,
        dilation: node.param("highlight_dilation", 2usize)?,
    };
    // 1280×1024 endoscope frames are tracked at 320×256 with 4.
    let binning: usize = node.param("input_binning", 1usize)?;
    if !(1..=16).contains(&binning) {
        bail!("input_binning must be 1 to 16, not {binning}");
    }
    let tracker = DualTracker::new(
        Tracker::new(cfg),
        policy,
        highlights,
        node.param("max_failures", 5usize)?.max(1),
    )
    // Off by default: on two cores shared with two networks the second thread takes
    // their CPU (README, rgbd_tracker).
    .parallel(node.param("parallel_trackings", false)?);
    let state = Rc::new(RefCell::new(State {
        tracker,
        matcher: StampMatcher::new(PENDING),
        camera: None,
        binning,
        pose_out: node.publisher::<PoseStamped>("/tracker/pose", Qos::RELIABLE)?,
        with_highlights_out: if highlights.is_on() {
            Some(node.publisher::<PoseStamped>("/tracker/pose_with_highlights", Qos::RELIABLE)?)
        } else {
            None
        },
        frame_id: node.param("odom_frame", "tracker_odom".to_owned())?,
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
    for topic in ["/camera/image_raw", "/depth/relative"] {
        let s = state.clone();
        let is_image = topic == "/camera/image_raw";
        // An image waits for its depth, which comes a network's latency later (≈ 0.2 s,
        // 5 frames at 25 fps): keep enough images that its partner is still there. An
        // image is cheap to hold; the depth is what starts the work, so of the depths
        // only the newest is taken: a tracker behind its input skips to the present
        // instead of tracking each waiting frame in turn (measured in the graph at 25 fps:
        // keeping 5, its poses came 0.3 s after their image).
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
    Ok(())
}

fn main() -> std::process::ExitCode {
    metriscope_node_kit::run_main("rgbd_tracker", setup)
}
