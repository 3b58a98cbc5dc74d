//! `ddso_scale` node: `/kinematics/camera_pose` + `/tracker/pose` (+ `/camera/image_raw`,
//! `/camera/camera_info` and `depth_topic` for the default `scale_source`) → `/scale`
//! (`metriscope_msgs/ScaleEstimate`: raw ratio, filtered scale, window used, confidence,
//! valid). With `scale_source: ddso`, `mode: online` (default) publishes one causal
//! estimate per tracked frame as soon as the kinematics cover its stamp; `mode: offline`
//! publishes centred-window estimates for the whole sequence at the end of the run. With
//! `estimate_time_offset`, the offset between kinematics and video is found by
//! correlating the relative motions (their rotations when the scope turns) — over the
//! first `offset_warmup` frames online, over the whole sequence offline — and logged;
//! otherwise `time_offset` (s, added to image stamps) is used. When the tracker also
//! publishes `/tracker/pose_with_highlights` (it leaves specular highlights out of
//! `/tracker/pose`), the offset comes from those poses: the highlights carry the rotation
//! of a low-texture view, while the scale needs the translation without them. With
//! `rotation_correction` (on in the shipped params file) it also takes the median of each
//! depth on `depth_topic` (`/depth/relative`, the tracker's input): each pair's rotation
//! then comes from the kinematics, so that the scale does not follow the depth's relief.
//! With `max_roll_disagreement` (rad; 0.01 in the shipped params file, 0 = off) pairs
//! whose tracked roll disagrees with the kinematic one by more are left out of the fit.
//!
//! `scale_source: kinematic_stereo` (the default since ADR 0026: on fresh test blocks it
//! was within 3 % on more sequences than DDSO) publishes another scale on `/scale`: each
//! frame's own, from `/camera/image_raw` and `depth_topic` (matched by stamp),
//! `/camera/camera_info` and the kinematics, without the tracked translations
//! (`ddso_scale::stereo_chain`, ADR 0017). Stereo is tried on every `stereo_every`-th
//! frame and the frames between are chained; with `stereo_prior_range` a stereo frame
//! searches only around the previous frame's scale (cheaper). The tracked poses then
//! serve only the time offset (with `estimate_time_offset`; frames wait for it, at most
//! `max_waiting_frames`). Its estimates come out as frames are processed, in both modes.

use std::cell::RefCell;
use std::rc::Rc;

use anyhow::{Context as _, bail};
use ddso_scale::kinematic_stereo::StereoConfig;
use ddso_scale::stereo_chain::{
    FrameScale, ScaleSource, StereoChainConfig, StereoFilter, StereoFrame, StereoStream,
};
use ddso_scale::stream::Output;
use ddso_scale::{
    DdsoConfig, Estimate, OfflineStream, OffsetOutcome, OffsetSearch, OnlineStream, StampedPose,
};
use metriscope_camera::Camera;
use metriscope_camera::binning::{DEPTH_AGREEMENT, bin_depth, bin_rgb8, working_camera};
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::image_convert::{depth_f32, rgb8, same_size};
use metriscope_msgs::metriscope_msgs::ScaleEstimate;
use metriscope_msgs::pose_convert::isometry;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image};
use metriscope_msgs::std_msgs::Header;
use metriscope_node_kit::{Node, Publisher, Qos};
use rgbd_tracker::StampMatcher;

fn stamped(msg: &PoseStamped) -> anyhow::Result<StampedPose> {
    let pose = isometry(&msg.pose)?;
    Ok(StampedPose {
        stamp_ns: msg.header.stamp.to_nanos(),
        pose,
    })
}

fn message(e: &Estimate, frame_id: &str) -> ScaleEstimate {
    ScaleEstimate {
        header: Header::new(e.stamp_ns, frame_id),
        raw_ratio: e.raw_ratio,
        scale: e.scale,
        window: e.window,
        confidence: e.confidence,
        valid: e.valid,
    }
}

/// A stereo chain frame as `/scale` carries it: `raw_ratio` its own stereo scale (NaN
/// when chained), `window` the frames since the last stereo scale, `confidence`
/// 1 / (1 + that): each link adds the depth's frame-to-frame error.
fn stereo_message(f: &FrameScale, frame_id: &str) -> ScaleEstimate {
    ScaleEstimate {
        header: Header::new(f.stamp_ns, frame_id),
        raw_ratio: f.stereo_scale(),
        scale: f.scale.unwrap_or(f64::NAN),
        window: f.window(),
        confidence: f.confidence(),
        valid: f.scale.is_some(),
    }
}

fn log_offset(outcome: &OffsetOutcome) {
    match *outcome {
        OffsetOutcome::Found {
            offset_ns,
            correlation,
            source,
            signal,
            working_distance_m,
        } => log::info!(
            "time offset kinematics − video: {:.1} ms ({} correlation {correlation:.2}{}, {})",
            offset_ns as f64 / 1e6,
            signal.name(),
            working_distance_m
                .map(|d| format!(" at a working distance of {:.0} mm", d * 1e3))
                .unwrap_or_default(),
            source.topic()
        ),
        OffsetOutcome::NotEnoughMotion { frames, used_ns } => log::warn!(
            "{frames} frames do not show enough motion to estimate the time offset; using {:.1} ms",
            used_ns as f64 / 1e6
        ),
    }
}

enum Mode {
    Online(OnlineStream),
    Offline(OfflineStream),
}

/// `scale_source: kinematic_stereo`: the frames matched by stamp, and the chain.
struct Stereo {
    stream: StereoStream,
    matcher: StampMatcher<Image, Image>,
    /// From camera_info; the chain works at its resolution divided by `binning`.
    camera: Option<Camera>,
    binning: usize,
    depth_topic: String,
    /// Dropped frames already warned about.
    told_dropped: usize,
    /// Inputs seen, for one warning when the chain gets no frame (images, depths, frames
    /// taken into the chain), and whether it was given.
    images: usize,
    depths: usize,
    frames: usize,
    told_no_frames: bool,
}

/// Images or depths waiting for their partner (by stamp); older ones are dropped.
const STEREO_MATCHER_CAPACITY: usize = 16;

struct State {
    mode: Mode,
    stereo: Option<Stereo>,
    out: Publisher<ScaleEstimate>,
    frame_id: String,
    /// `rotation_correction`: depth medians received, and whether their absence was told.
    needs_depth: bool,
    depths: usize,
    tracked: usize,
    told_no_depth: bool,
}

impl State {
    /// One warning when pairs wait for depth medians that never come, and one when the
    /// stereo chain has had no frame while the tracker runs (its inputs are not on the
    /// bus, e.g. a graph wired for `scale_source: ddso`).
    fn check_inputs(&mut self) {
        self.tracked += 1;
        if self.needs_depth && self.depths == 0 && self.tracked >= 10 && !self.told_no_depth {
            log::warn!(
                "rotation_correction is on but no depth has arrived: every pair needs its \
                 first frame's median depth, so there is no estimate until one does"
            );
            self.told_no_depth = true;
        }
        if let Some(st) = &mut self.stereo
            && st.frames == 0
            && self.tracked >= 10
            && !st.told_no_frames
        {
            let camera_info = if st.camera.is_some() {
                "camera_info"
            } else {
                "nothing"
            };
            log::warn!(
                "scale_source kinematic_stereo has had no frame after {} tracked poses: {} \
                 images on /camera/image_raw, {} depths on {}, {} on /camera/camera_info; \
                 no /scale until an image, its depth (same stamp) and camera_info have come \
                 (scale_source: ddso needs no images)",
                self.tracked,
                st.images,
                st.depths,
                st.depth_topic,
                camera_info
            );
            st.told_no_frames = true;
        }
    }

    fn publish(&mut self, o: Output) -> anyhow::Result<()> {
        if let Some(outcome) = &o.offset {
            log_offset(outcome);
        }
        if self.stereo.is_some() {
            // The DDSO stream serves the offset only; its estimates are not published.
            if let (Some(outcome), Mode::Online(_)) = (&o.offset, &self.mode) {
                let offset = outcome.offset_ns();
                self.stereo_offset(offset)?;
            }
            return Ok(());
        }
        for stamp in &o.after_gap {
            log::info!(
                "tracking gap before the frame stamped {stamp} ns (the tracker may have \
                 restarted): no pair spans it"
            );
        }
        for stamp in &o.uncovered {
            log::warn!("kinematics do not cover the frame stamped {stamp} ns; no estimate");
        }
        for e in &o.estimates {
            self.out.publish(message(e, &self.frame_id))?;
        }
        Ok(())
    }

    fn publish_stereo(&mut self, frames: Vec<FrameScale>) -> anyhow::Result<()> {
        for f in &frames {
            match f.source {
                Some(ScaleSource::Stereo {
                    reference_ns,
                    stereo,
                }) => log::debug!(
                    "frame {}: stereo scale {:.5} against {reference_ns} ({} pixels, spread \
                     {:.3}, relief slope {:+.3}), scale {:.5}{}",
                    f.stamp_ns,
                    stereo.scale,
                    stereo.pixels,
                    stereo.spread,
                    stereo.relief_slope,
                    f.scale.unwrap_or(f64::NAN),
                    f.sigma.map_or(String::new(), |s| format!(
                        " (filtered, ± {:.2} %)",
                        s * 100.0
                    ))
                ),
                Some(ScaleSource::Chained { from_ns }) => log::debug!(
                    "frame {}: scale {:.5} chained from {from_ns}",
                    f.stamp_ns,
                    f.scale.unwrap_or(f64::NAN)
                ),
                Some(ScaleSource::Voted {
                    stereo_frames,
                    newest_ns,
                }) => log::debug!(
                    "frame {}: scale {:.5}, the median of {stereo_frames} stereo frames \
                     carried to it (the newest {newest_ns})",
                    f.stamp_ns,
                    f.scale.unwrap_or(f64::NAN)
                ),
                None => log::debug!("frame {}: no scale", f.stamp_ns),
            }
            if let Some(miss) = &f.stereo_miss {
                log::debug!("frame {}: no stereo scale: {miss}", f.stamp_ns);
            }
            self.out.publish(stereo_message(f, &self.frame_id))?;
        }
        if let Some(st) = &mut self.stereo {
            let dropped = st.stream.dropped();
            if dropped > st.told_dropped {
                log::warn!(
                    "{dropped} frames dropped unprocessed: more than max_waiting_frames waited \
                     for the time offset or the kinematics"
                );
                st.told_dropped = dropped;
            }
        }
        Ok(())
    }

    fn stereo_offset(&mut self, offset_ns: i64) -> anyhow::Result<()> {
        let Some(st) = &mut self.stereo else {
            return Ok(());
        };
        let frames = st.stream.set_offset(offset_ns)?;
        self.publish_stereo(frames)
    }

    fn stereo_kinematics(&mut self, p: StampedPose) -> anyhow::Result<()> {
        let Some(st) = &mut self.stereo else {
            return Ok(());
        };
        let frames = st.stream.push_kinematics(p)?;
        self.publish_stereo(frames)
    }

    fn stereo_camera(&mut self, ci: &CameraInfo) -> anyhow::Result<()> {
        let Some(st) = &mut self.stereo else {
            return Ok(());
        };
        let cam = Camera::from_camera_info(ci.width, ci.height, &ci.k, &ci.d, &ci.distortion_model)
            .context("/camera/camera_info")?;
        let small = working_camera(&cam, st.binning as u32).context("input_binning")?;
        st.stream.set_camera(small).context("/camera/camera_info")?;
        if st.camera.is_none() {
            st.camera = Some(cam);
        }
        self.stereo_pair()
    }

    /// Takes the newest image–depth pair, if any, into the chain.
    fn stereo_pair(&mut self) -> anyhow::Result<()> {
        let Some(st) = &mut self.stereo else {
            return Ok(());
        };
        // Frames wait (bounded) for the first camera_info rather than being lost.
        let Some(cam) = st.camera else {
            return Ok(());
        };
        let Some(matched) = st.matcher.take() else {
            return Ok(());
        };
        let (stamp, img, depth) = matched?;
        same_size((cam.width, cam.height), &img, &depth)?;
        let rgb = rgb8(&img).context("/camera/image_raw")?;
        let d: Vec<f32> = depth_f32(&depth).with_context(|| st.depth_topic.clone())?;
        let (w, h, b) = (img.width as usize, img.height as usize, st.binning);
        let (rgb, d, w, h) = if b > 1 {
            (
                bin_rgb8(&rgb, w, h, b),
                bin_depth(&d, w, h, b, DEPTH_AGREEMENT),
                w / b,
                h / b,
            )
        } else {
            (rgb, d, w, h)
        };
        let frame = StereoFrame::new(stamp, &rgb, d, w, h, st.stream.config())?;
        st.frames += 1;
        let frames = st.stream.push_frame(frame)?;
        self.publish_stereo(frames)
    }
}

/// The `scale_source: kinematic_stereo` settings (defaults: ADR 0016's).
fn stereo_config(node: &Node) -> anyhow::Result<StereoChainConfig> {
    let d = StereoChainConfig::default();
    let threshold: usize = node.param("highlight_threshold", 245usize)?;
    let cfg = StereoChainConfig {
        stereo: StereoConfig {
            stride: node.param("stereo_stride", d.stereo.stride)?,
            min_zncc: node.param("stereo_min_correlation", d.stereo.min_zncc)?,
            scale_model: match node.param_opt::<String>("stereo_scale_model")? {
                Some(v) => v.parse().map_err(anyhow::Error::msg)?,
                None => d.stereo.scale_model,
            },
            position_ridge: node.param("stereo_position_ridge", d.stereo.position_ridge)?,
            ..d.stereo
        },
        stereo_every: node.param("stereo_every", d.stereo_every)?,
        lookback: node.param("stereo_lookback", d.lookback)?,
        min_baseline_m: node.param("stereo_min_baseline", d.min_baseline_m)?,
        smoothing_samples: node.param("kinematic_smoothing", d.smoothing_samples)?,
        whole_window: node.param("stereo_whole_window", d.whole_window)?,
        reference_spacing: node.param("stereo_reference_spacing", d.reference_spacing)?,
        reference_rule: match node.param_opt::<String>("stereo_reference_rule")? {
            Some(v) => v.parse().map_err(anyhow::Error::msg)?,
            None => d.reference_rule,
        },
        reference_offset_margin_ns: {
            let margin_s: f64 = node.param(
                "stereo_reference_offset_margin",
                d.reference_offset_margin_ns as f64 * 1e-9,
            )?;
            if !(margin_s.is_finite() && (0.0..=1.0).contains(&margin_s)) {
                bail!("stereo_reference_offset_margin must be 0–1 s, not {margin_s}");
            }
            (margin_s * 1e9).round() as i64
        },
        reference_max_offset_error: node.param(
            "stereo_reference_max_offset_error",
            d.reference_max_offset_error,
        )?,
        min_reference_speed_m_per_s: node
            .param("stereo_min_reference_speed", d.min_reference_speed_m_per_s)?,
        chain_step: node.param("chain_step", d.chain_step)?,
        link: match node.param_opt::<String>("chain_link")? {
            Some(v) => v.parse().map_err(anyhow::Error::msg)?,
            None => d.link,
        },
        vote_window: node.param("stereo_vote_window", d.vote_window)?,
        filter: {
            let t = StereoFilter::TUNED;
            let f = StereoFilter {
                jitter_m: node.param("stereo_filter_jitter", t.jitter_m)?,
                drift_m_per_s: node.param("stereo_filter_drift", t.drift_m_per_s)?,
                floor: node.param("stereo_filter_floor", t.floor)?,
                link_sigma: node.param("stereo_filter_link", t.link_sigma)?,
            };
            // Checked even when off: a value set wrong is wrong before it is switched on.
            f.validate()?;
            node.param("stereo_filter", d.filter.is_some())?
                .then_some(f)
        },
        highlight_threshold: threshold.min(257) as u16,
        highlight_dilation: node.param("highlight_dilation", d.highlight_dilation)?,
        // 0 (the params file's) is off.
        prior_range: match node.param_opt::<f64>("stereo_prior_range")? {
            Some(0.0) => None,
            Some(r) => Some(r),
            None => d.prior_range,
        },
        ..d
    };
    cfg.validate()?;
    Ok(cfg)
}

fn setup(node: &mut Node) -> anyhow::Result<()> {
    let d = DdsoConfig::default();
    let offset_s: f64 = node.param("time_offset", 0.0)?;
    if !offset_s.is_finite() {
        bail!("time_offset must be finite");
    }
    let cfg = DdsoConfig {
        window: node.param("window", d.window)?,
        baseline_frames: node.param("baseline_frames", d.baseline_frames)?,
        max_span: node.param("max_span", d.max_span)?,
        min_translation_m: node.param("min_translation", d.min_translation_m)?,
        outlier_sigmas: node.param("outlier_sigmas", d.outlier_sigmas)?,
        min_pairs: node.param("min_pairs", d.min_pairs)?,
        max_rel_se: node.param("max_relative_error", d.max_rel_se)?,
        estimator: node
            .param("estimator", "energy_ratio".to_owned())?
            .parse()
            .map_err(anyhow::Error::msg)?,
        pairing: node
            .param("pairing", "fixed".to_owned())?
            .parse()
            .map_err(anyhow::Error::msg)?,
        time_offset_ns: (offset_s * 1e9).round() as i64,
        max_gap_frames: node.param("max_gap_frames", d.max_gap_frames)?,
        rotation_correction: node.param("rotation_correction", d.rotation_correction)?,
        rotation_mean_ns: {
            let s: f64 = node.param("rotation_mean", d.rotation_mean_ns as f64 / 1e9)?;
            if !(s.is_finite() && s >= 0.0) {
                bail!("rotation_mean must be ≥ 0 s, not {s}");
            }
            (s * 1e9).round() as i64
        },
        max_roll_disagreement_rad: node
            .param("max_roll_disagreement", d.max_roll_disagreement_rad)?,
    };
    let depth_topic: String = node.param("depth_topic", "/depth/relative".to_owned())?;
    cfg.validate()?;
    let mode: String = node.param("mode", "online".to_owned())?;
    let offline = mode == "offline";
    // The shipped source (ADR 0026); `ddso` needs no images.
    let source: String = node.param("scale_source", "kinematic_stereo".to_owned())?;
    // Read (and checked) whatever the source, so that the shipped params file's stereo
    // settings are not reported as unused.
    let stereo_cfg = stereo_config(node)?;
    let binning: usize = node.param("input_binning", 1usize)?;
    if !(1..=16).contains(&binning) {
        bail!("input_binning must be 1 to 16, not {binning}");
    }
    // Offline every message is handled, so frames wait only for the offset (about 0.75 MB
    // a frame at 320×256); online also for the kinematics' latency.
    let waiting: usize = node.param("max_waiting_frames", if offline { 2000 } else { 300 })?;
    let stereo = match source.as_str() {
        "ddso" => None,
        "kinematic_stereo" => {
            let kinematic_capacity = if offline { usize::MAX } else { 20_000 };
            Some(Stereo {
                stream: StereoStream::new(stereo_cfg, waiting, kinematic_capacity)?,
                matcher: StampMatcher::new(STEREO_MATCHER_CAPACITY),
                camera: None,
                binning,
                depth_topic: depth_topic.clone(),
                told_dropped: 0,
                images: 0,
                depths: 0,
                frames: 0,
                told_no_frames: false,
            })
        }
        other => bail!("scale_source must be ddso or kinematic_stereo, not {other:?}"),
    };
    let find_offset: bool = node.param("estimate_time_offset", false)?;
    let max_offset_s: f64 = node.param("max_time_offset", 0.2)?;
    if !(max_offset_s.is_finite() && max_offset_s >= 0.0) {
        bail!("max_time_offset must be ≥ 0 s");
    }
    let max_offset_ns = (max_offset_s * 1e9) as i64;
    let warmup: usize = node.param("offset_warmup", 60usize)?;
    let out = node.publisher::<ScaleEstimate>("/scale", Qos::RELIABLE)?;
    let search = OffsetSearch {
        enabled: find_offset,
        warmup,
        max_offset_ns,
    };
    let cfg_rotation = cfg.rotation_correction;
    let time_offset_ns = cfg.time_offset_ns;
    let mode = match mode.as_str() {
        "online" => Mode::Online(OnlineStream::new(cfg, search)?),
        "offline" => Mode::Offline(OfflineStream::new(cfg, search)?),
        other => bail!("mode must be online or offline, not {other:?}"),
    };
    let fixed_offset = (!find_offset).then_some(time_offset_ns);
    let state = Rc::new(RefCell::new(State {
        mode,
        stereo,
        out,
        frame_id: node.param("frame_id", "camera_optical_frame".to_owned())?,
        needs_depth: cfg_rotation,
        depths: 0,
        tracked: 0,
        told_no_depth: false,
    }));

    let with_stereo = state.borrow().stereo.is_some();
    if let Some(offset) = fixed_offset {
        state.borrow_mut().stereo_offset(offset)?;
    }
    // The medians serve the rotation correction and the offset search (image motion,
    // where the tracked rotation does not follow the kinematics).
    let wants_medians = cfg_rotation || find_offset;
    if wants_medians || with_stereo {
        let s = state.clone();
        let topic = depth_topic.clone();
        // The depth comes before the pose the tracker computes from it; keep-last 1 is
        // enough for the medians, a lost one leaves out only the pairs that start at that
        // frame. The stereo chain pairs it with its image, which comes a network's
        // latency earlier: the image queue holds those.
        node.subscribe::<Image, _>(&depth_topic, Qos::SENSOR_DATA.with_depth(1), move |img| {
            let stamp = img.header.stamp.to_nanos();
            let mut st = s.borrow_mut();
            if wants_medians {
                let d: Vec<f32> = depth_f32(&img).with_context(|| topic.clone())?;
                match &mut st.mode {
                    Mode::Online(on) => on.push_depth(stamp, &d),
                    Mode::Offline(off) => off.push_depth(stamp, &d),
                }
                .with_context(|| topic.clone())?;
                st.depths += 1;
            }
            if let Some(stereo) = &mut st.stereo {
                stereo.depths += 1;
                stereo.matcher.push_depth(stamp, img);
                st.stereo_pair()?;
            }
            Ok(())
        })?;
    }
    if with_stereo {
        let s = state.clone();
        node.subscribe::<Image, _>(
            "/camera/image_raw",
            Qos::SENSOR_DATA.with_depth(12),
            move |img| {
                let mut st = s.borrow_mut();
                if let Some(stereo) = &mut st.stereo {
                    stereo.images += 1;
                    stereo.matcher.push_image(img.header.stamp.to_nanos(), img);
                }
                st.stereo_pair()
            },
        )?;
        let s = state.clone();
        node.subscribe::<CameraInfo, _>("/camera/camera_info", Qos::SENSOR_DATA, move |ci| {
            s.borrow_mut().stereo_camera(&ci)
        })?;
    }

    let s = state.clone();
    node.subscribe::<PoseStamped, _>(
        "/kinematics/camera_pose",
        Qos::RELIABLE.with_depth(200),
        move |msg| {
            let p = stamped(&msg).context("/kinematics/camera_pose")?;
            let mut st = s.borrow_mut();
            match &mut st.mode {
                Mode::Online(on) => {
                    let o = on.push_kinematics(p)?;
                    st.publish(o)?;
                }
                Mode::Offline(off) => off.push_kinematics(p)?,
            }
            st.stereo_kinematics(p).context("/kinematics/camera_pose")
        },
    )?;
    let s = state.clone();
    node.subscribe::<PoseStamped, _>("/tracker/pose", Qos::RELIABLE.with_depth(50), move |msg| {
        let p = stamped(&msg).context("/tracker/pose")?;
        let mut st = s.borrow_mut();
        st.check_inputs();
        match &mut st.mode {
            Mode::Online(on) => {
                let o = on.push_tracked(p).context("/tracker/pose")?;
                st.publish(o)
            }
            Mode::Offline(off) => Ok(off.push_tracked(p).context("/tracker/pose")?),
        }
    })?;
    let s = state.clone();
    node.subscribe::<PoseStamped, _>(
        "/tracker/pose_with_highlights",
        Qos::RELIABLE.with_depth(50),
        move |msg| {
            let p = stamped(&msg).context("/tracker/pose_with_highlights")?;
            let mut st = s.borrow_mut();
            match &mut st.mode {
                Mode::Online(on) => on.push_with_highlights(p),
                Mode::Offline(off) => off.push_with_highlights(p),
            }
            .context("/tracker/pose_with_highlights")
        },
    )?;
    let s = state;
    node.on_finish(move || {
        let mut st = s.borrow_mut();
        let Mode::Offline(off) = &st.mode else {
            // Online, the frames still waiting for kinematics past their stamp are
            // processed with what has come (the smoothing window shrinks at the end).
            if let Some(stereo) = &mut st.stereo {
                let offset = stereo.stream.offset_ns().unwrap_or(time_offset_ns);
                let frames = stereo.stream.finish(offset)?;
                return st.publish_stereo(frames);
            }
            return Ok(());
        };
        let r = off.finish()?;
        if let Some(outcome) = &r.offset {
            log_offset(outcome);
        }
        if let Some(stereo) = &mut st.stereo {
            // The offset found over the whole sequence (or the configured one, which the
            // frames already use).
            let offset = r.offset.map_or(time_offset_ns, |o| o.offset_ns());
            let frames = stereo.stream.finish(offset)?;
            return st.publish_stereo(frames);
        }
        if r.covered_pairs < r.tracked_pairs {
            log::warn!(
                "kinematics cover {} of {} frame pairs",
                r.covered_pairs,
                r.tracked_pairs
            );
        }
        for e in &r.estimates {
            st.out.publish(message(e, &st.frame_id))?;
        }
        Ok(())
    });
    Ok(())
}

fn main() -> std::process::ExitCode {
    metriscope_node_kit::run_main("ddso_scale", setup)
}
