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
//! view, while the scale needs the translation without them.

use std::cell::RefCell;
use std::rc::Rc;

use anyhow::{Context as _, bail};
use ddso_scale::{
    DdsoConfig, Estimate, OnlineFilter, PoseHistory, StampedPose, estimate_time_offset, offline,
    pair_at, pair_motions,
};
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::metriscope_msgs::ScaleEstimate;
use metriscope_msgs::pose_convert::isometry;
use metriscope_msgs::std_msgs::Header;
use metriscope_node_kit::{Node, Publisher, Qos};

fn stamped(msg: &PoseStamped) -> anyhow::Result<StampedPose> {
    let pose = isometry(&msg.pose)?;
    Ok(StampedPose {
        stamp_ns: msg.header.stamp.to_nanos(),
        pose,
    })
}

/// Refuses a pose that is not newer than the last one received on its topic.
fn ensure_after(last: Option<&StampedPose>, p: &StampedPose, what: &str) -> anyhow::Result<()> {
    match last {
        Some(last) if p.stamp_ns <= last.stamp_ns => bail!(
            "{what} stamped {} ns is not after the previous one",
            p.stamp_ns
        ),
        _ => Ok(()),
    }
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

struct Online {
    filter: OnlineFilter,
    offset_ns: i64,
    /// Estimate the offset before the first output.
    find_offset: bool,
    warmup: usize,
    max_offset_ns: i64,
    /// Tracked poses not yet turned into estimates.
    pending: Vec<StampedPose>,
    /// `/tracker/pose_with_highlights` poses received before the offset was estimated.
    with_highlights: Vec<StampedPose>,
    /// The latest processed tracked poses (enough for the longest baseline).
    history: Vec<StampedPose>,
    cfg: DdsoConfig,
}

struct State {
    kinematics: PoseHistory,
    tracked: Vec<StampedPose>,
    /// Offline: the `/tracker/pose_with_highlights` poses, if any.
    with_highlights: Vec<StampedPose>,
    online: Option<Online>,
    out: Publisher<ScaleEstimate>,
    frame_id: String,
}

impl State {
    /// Online: emit every pending pair the kinematics now cover.
    fn drain(&mut self) -> anyhow::Result<()> {
        let Some(on) = &mut self.online else {
            return Ok(());
        };
        let Some(latest) = self.kinematics.latest() else {
            return Ok(());
        };
        if on.find_offset {
            if on.pending.len() < on.warmup {
                return Ok(());
            }
            // The all-pixel poses when (nearly) all of the warm-up's frames have one.
            let (poses, source) = if on.with_highlights.len() * 10 >= on.warmup * 9 {
                (&on.with_highlights, "/tracker/pose_with_highlights")
            } else {
                (&on.pending, "/tracker/pose")
            };
            match estimate_time_offset(poses, &self.kinematics, on.max_offset_ns, 2_000_000) {
                Some((off, c)) => {
                    log::info!(
                        "time offset kinematics − video: {:.1} ms (motion correlation {c:.2}, {source})",
                        off as f64 / 1e6
                    );
                    on.offset_ns = off;
                }
                None => log::warn!(
                    "the first {} frames do not show enough motion to estimate the time offset; using {:.1} ms",
                    on.warmup,
                    on.offset_ns as f64 / 1e6
                ),
            }
            on.find_offset = false;
            on.with_highlights = Vec::new();
        }
        while !on.pending.is_empty() && on.pending[0].stamp_ns + on.offset_ns <= latest {
            on.history.push(on.pending.remove(0));
            let longest = on.cfg.baseline_frames.max(on.cfg.max_span);
            let excess = on.history.len().saturating_sub(longest + 1);
            on.history.drain(..excess);
            let i = on.history.len() - 1;
            if i == 0 {
                continue;
            }
            let hint = on.filter.scale_hint();
            match pair_at(
                &on.history,
                i,
                &self.kinematics,
                on.offset_ns,
                &on.cfg,
                hint,
            ) {
                Some(p) => {
                    let e = on.filter.push(&p);
                    self.out.publish(message(&e, &self.frame_id))?;
                }
                None => bail!(
                    "kinematics do not cover the frame stamped {} ns (their history starts later)",
                    on.history[i].stamp_ns
                ),
            }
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
    };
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
    let online = match mode.as_str() {
        "online" => Some(Online {
            filter: OnlineFilter::new(cfg.clone())?,
            offset_ns: cfg.time_offset_ns,
            find_offset,
            warmup: warmup.max(8),
            max_offset_ns,
            pending: Vec::new(),
            with_highlights: Vec::new(),
            history: Vec::new(),
            cfg: cfg.clone(),
        }),
        "offline" => None,
        other => bail!("mode must be online or offline, not {other:?}"),
    };
    // Online, kinematics must cover the offset search plus the nodes' latency; offline,
    // the whole sequence is kept.
    let capacity = if online.is_some() { 20_000 } else { usize::MAX };
    let state = Rc::new(RefCell::new(State {
        kinematics: PoseHistory::new(capacity),
        tracked: Vec::new(),
        with_highlights: Vec::new(),
        online,
        out,
        frame_id: node.param("frame_id", "camera_optical_frame".to_owned())?,
    }));

    let s = state.clone();
    node.subscribe::<PoseStamped, _>(
        "/kinematics/camera_pose",
        Qos::RELIABLE.with_depth(200),
        move |msg| {
            let p = stamped(&msg).context("/kinematics/camera_pose")?;
            let mut st = s.borrow_mut();
            st.kinematics.push(p)?;
            st.drain()
        },
    )?;
    let s = state.clone();
    node.subscribe::<PoseStamped, _>("/tracker/pose", Qos::RELIABLE.with_depth(50), move |msg| {
        let p = stamped(&msg).context("/tracker/pose")?;
        let mut st = s.borrow_mut();
        let last = match &st.online {
            Some(on) => on.pending.last().or(on.history.last()),
            None => st.tracked.last(),
        };
        ensure_after(last, &p, "tracker pose")?;
        if let Some(on) = &mut st.online {
            on.pending.push(p);
        } else {
            st.tracked.push(p);
        }
        st.drain()
    })?;
    let s = state.clone();
    node.subscribe::<PoseStamped, _>(
        "/tracker/pose_with_highlights",
        Qos::RELIABLE.with_depth(50),
        move |msg| {
            let p = stamped(&msg).context("/tracker/pose_with_highlights")?;
            let mut st = s.borrow_mut();
            let list = match &mut st.online {
                // Only needed until the offset is known.
                Some(on) if !on.find_offset => return Ok(()),
                Some(on) => &mut on.with_highlights,
                None => &mut st.with_highlights,
            };
            ensure_after(list.last(), &p, "pose with highlights")?;
            list.push(p);
            Ok(())
        },
    )?;
    let s = state;
    node.on_finish(move || {
        let st = s.borrow();
        if st.online.is_some() {
            return Ok(());
        }
        let mut offset = cfg.time_offset_ns;
        if find_offset {
            let (poses, source) = if st.with_highlights.is_empty() {
                (&st.tracked, "/tracker/pose")
            } else {
                (&st.with_highlights, "/tracker/pose_with_highlights")
            };
            match estimate_time_offset(poses, &st.kinematics, max_offset_ns, 1_000_000) {
                Some((off, c)) => {
                    log::info!(
                        "time offset kinematics − video: {:.1} ms (motion correlation {c:.2}, {source})",
                        off as f64 / 1e6
                    );
                    offset = off;
                }
                None => log::warn!("not enough motion to estimate the time offset"),
            }
        }
        let pairs = pair_motions(&st.tracked, &st.kinematics, offset, &cfg);
        if pairs.len() + 1 < st.tracked.len() {
            log::warn!(
                "kinematics cover {} of {} frame pairs",
                pairs.len(),
                st.tracked.len().saturating_sub(1)
            );
        }
        for e in offline(&pairs, &cfg)? {
            st.out.publish(message(&e, &st.frame_id))?;
        }
        Ok(())
    });
    Ok(())
}

fn main() -> std::process::ExitCode {
    metriscope_node_kit::run_main("ddso_scale", setup)
}
