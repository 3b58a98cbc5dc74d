//! `ddso_scale` node: `/kinematics/camera_pose` + `/tracker/pose` → `/scale`
//! (`metriscope_msgs/ScaleEstimate`: raw ratio, filtered scale, window used, confidence,
//! valid). `mode: online` (default) publishes one causal estimate per tracked frame as
//! soon as the kinematics cover its stamp; `mode: offline` publishes centred-window
//! estimates for the whole sequence at the end of the run. With `estimate_time_offset`,
//! the offset between kinematics and video is found by correlating the relative motions
//! (their rotations when the scope turns) — over the first `offset_warmup` frames
//! online, over the whole sequence offline — and logged; otherwise `time_offset` (s,
//! added to image stamps) is used. When the tracker also publishes
//! `/tracker/pose_with_highlights` (it leaves specular highlights out of `/tracker/pose`),
//! the offset comes from those poses: the highlights carry the rotation of a low-texture
//! view, while the scale needs the translation without them. With
//! `rotation_correction` (on in the shipped params file) it also takes the median of each
//! depth on `depth_topic` (`/depth/relative`, the tracker's input): each pair's rotation
//! then comes from the kinematics, so that the scale does not follow the depth's relief.
//! With `max_roll_disagreement` (rad; 0.01 in the shipped params file, 0 = off) pairs
//! whose tracked roll disagrees with the kinematic one by more are left out of the fit.

use std::cell::RefCell;
use std::rc::Rc;

use anyhow::{Context as _, bail};
use ddso_scale::stream::Output;
use ddso_scale::{
    DdsoConfig, Estimate, OfflineStream, OffsetOutcome, OffsetSearch, OnlineStream, StampedPose,
};
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::image_convert::depth_mm;
use metriscope_msgs::metriscope_msgs::ScaleEstimate;
use metriscope_msgs::pose_convert::isometry;
use metriscope_msgs::sensor_msgs::Image;
use metriscope_msgs::std_msgs::Header;
use metriscope_node_kit::{Node, Publisher, Qos};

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

fn log_offset(outcome: &OffsetOutcome) {
    match *outcome {
        OffsetOutcome::Found {
            offset_ns,
            correlation,
            source,
        } => log::info!(
            "time offset kinematics − video: {:.1} ms (motion correlation {correlation:.2}, {})",
            offset_ns as f64 / 1e6,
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

struct State {
    mode: Mode,
    out: Publisher<ScaleEstimate>,
    frame_id: String,
    /// `rotation_correction`: depth medians received, and whether their absence was told.
    needs_depth: bool,
    depths: usize,
    tracked: usize,
    told_no_depth: bool,
}

impl State {
    /// One warning when pairs wait for depth medians that never come.
    fn check_depth(&mut self) {
        self.tracked += 1;
        if self.needs_depth && self.depths == 0 && self.tracked >= 10 && !self.told_no_depth {
            log::warn!(
                "rotation_correction is on but no depth has arrived: every pair needs its \
                 first frame's median depth, so there is no estimate until one does"
            );
            self.told_no_depth = true;
        }
    }

    fn publish(&self, o: Output) -> anyhow::Result<()> {
        if let Some(outcome) = &o.offset {
            log_offset(outcome);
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
    let mode = match mode.as_str() {
        "online" => Mode::Online(OnlineStream::new(cfg, search)?),
        "offline" => Mode::Offline(OfflineStream::new(cfg, search)?),
        other => bail!("mode must be online or offline, not {other:?}"),
    };
    let state = Rc::new(RefCell::new(State {
        mode,
        out,
        frame_id: node.param("frame_id", "camera_optical_frame".to_owned())?,
        needs_depth: cfg_rotation,
        depths: 0,
        tracked: 0,
        told_no_depth: false,
    }));

    if cfg_rotation {
        let s = state.clone();
        let topic = depth_topic.clone();
        // The depth comes before the pose the tracker computes from it; keep-last 1 is
        // enough, a lost median leaves out only the pairs that start at that frame.
        node.subscribe::<Image, _>(&depth_topic, Qos::SENSOR_DATA.with_depth(1), move |img| {
            let stamp = img.header.stamp.to_nanos();
            // depth_mm reads 32FC1 as metres → mm; undo it so the median keeps the
            // depth's own unit (the tracked translation's).
            let d: Vec<f32> = depth_mm(&img)
                .with_context(|| topic.clone())?
                .iter()
                .map(|&v| (v / 1000.0) as f32)
                .collect();
            let mut st = s.borrow_mut();
            match &mut st.mode {
                Mode::Online(on) => on.push_depth(stamp, &d),
                Mode::Offline(off) => off.push_depth(stamp, &d),
            }
            .with_context(|| topic.clone())?;
            st.depths += 1;
            Ok(())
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
                    st.publish(o)
                }
                Mode::Offline(off) => Ok(off.push_kinematics(p)?),
            }
        },
    )?;
    let s = state.clone();
    node.subscribe::<PoseStamped, _>("/tracker/pose", Qos::RELIABLE.with_depth(50), move |msg| {
        let p = stamped(&msg).context("/tracker/pose")?;
        let mut st = s.borrow_mut();
        st.check_depth();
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
        let st = s.borrow();
        let Mode::Offline(off) = &st.mode else {
            return Ok(());
        };
        let r = off.finish()?;
        if let Some(outcome) = &r.offset {
            log_offset(outcome);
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
