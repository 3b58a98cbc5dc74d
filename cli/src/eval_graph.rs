//! `metriscope eval graph REC.mcap`: one table for a launched graph — its timing from the
//! recording (per output topic: messages, rate, latency from the input frame), each node's
//! CPU from the launch's report, and with `--truth` the depth, scale, pose and map metrics.
//!
//! Latency is measured on the recorder's clock: an output's arrival minus the arrival of
//! the `/camera/camera_info` with the same stamp. The player publishes each frame's
//! camera_info beside its image, so that arrival is the frame's input time; the figure
//! includes the nodes' work, their queues, and DDS delivery to a subscriber. The last
//! `/surfel_cloud` is the whole map, published at shutdown: its latency is the linger.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use metriscope_bag::BagReader;
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::metriscope_msgs::ScaleEstimate;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image, PointCloud2};
use serde::Serialize;

use crate::eval_cmd::{self, CloudArgs, DepthArgs, Output, PoseArgs};

/// The input marker: one per frame, with the frame's stamp.
const INPUT_TOPIC: &str = "/camera/camera_info";

/// The graph's stamped outputs in pipeline order, with the node that publishes each and
/// whether it is computed from a frame (its stamp is an image's). The kinematics follow
/// the joint states, whose stamps are not frames': no latency from a frame for them.
const OUTPUTS: [(&str, &str, bool); 7] = [
    ("/kinematics/camera_pose", "kinematics", false),
    ("/depth/relative", "mono_depth", true),
    ("/tracker/pose", "rgbd_tracker", true),
    ("/scale", "ddso_scale", true),
    ("/metric_depth", "metric_depth", true),
    ("/fusion/pose", "surfel_fusion", true),
    ("/surfel_cloud", "surfel_fusion", true),
];

#[derive(Debug, clap::Args)]
pub struct GraphArgs {
    /// The recording of a launched graph (`replay.launch.yaml record:=…`), which holds
    /// `/camera/camera_info` and the outputs.
    pub recording: PathBuf,
    /// The simulated sequence that was played (its ground truth scores the outputs).
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// The true surface (`<sequence>.surface.ply`) for the map's RMSE.
    #[arg(long)]
    pub surface: Option<PathBuf>,
    /// The launch's cost report (`metriscope launch --report FILE.json`) for CPU per node.
    #[arg(long)]
    pub launch_report: Option<PathBuf>,
    /// Write the results as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Default, Serialize)]
struct TopicTiming {
    topic: String,
    node: String,
    messages: usize,
    /// Messages whose stamp is an input frame's.
    matched: usize,
    /// Messages per second of recorder time, first to last.
    rate_hz: f64,
    latency_p50_ms: Option<f64>,
    latency_p95_ms: Option<f64>,
    latency_max_ms: Option<f64>,
    /// The node's CPU over its run, % of one core (from the launch report).
    cpu_percent: Option<f64>,
}

#[derive(Debug, Default, Serialize)]
struct Quality {
    relative_abs_rel: Option<f64>,
    metric_abs_rel: Option<f64>,
    metric_rmse_mm: Option<f64>,
    scale_error_percent: Option<f64>,
    tracker_ate_mm_sim3: Option<f64>,
    fusion_ate_mm_se3: Option<f64>,
    map_rmse_mm_unregistered: Option<f64>,
    map_rmse_mm_registered: Option<f64>,
    /// Share of the seen true surface within 2 mm of the map, after the rigid ICP (how
    /// much of what the camera saw the map holds; an RMSE alone flatters a map that kept
    /// only a few points).
    map_recall_2mm_registered: Option<f64>,
}

#[derive(Debug, Serialize)]
struct GraphReport {
    recording: String,
    input_frames: usize,
    input_rate_hz: f64,
    topics: Vec<TopicTiming>,
    quality: Option<Quality>,
}

/// The `q`-quantile (0..1) of sorted values, nearest rank.
fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    Some(sorted[rank - 1])
}

fn rate(first: u64, last: u64, n: usize) -> f64 {
    if n < 2 || last <= first {
        return 0.0;
    }
    (n - 1) as f64 / ((last - first) as f64 * 1e-9)
}

/// The header stamp of a stamped message of the graph, by type; `None` for other types.
fn header_stamp(type_name: &str, data: &[u8]) -> anyhow::Result<Option<i64>> {
    let h = match type_name {
        "sensor_msgs/msg/Image" => metriscope_msgs::from_cdr::<Image>(data)?.header,
        "sensor_msgs/msg/CameraInfo" => metriscope_msgs::from_cdr::<CameraInfo>(data)?.header,
        "sensor_msgs/msg/PointCloud2" => metriscope_msgs::from_cdr::<PointCloud2>(data)?.header,
        "geometry_msgs/msg/PoseStamped" => metriscope_msgs::from_cdr::<PoseStamped>(data)?.header,
        "metriscope_msgs/msg/ScaleEstimate" => {
            metriscope_msgs::from_cdr::<ScaleEstimate>(data)?.header
        }
        _ => return Ok(None),
    };
    Ok(Some(h.stamp.to_nanos()))
}

#[derive(Default)]
struct Arrivals {
    /// (stamp, recorder time) in arrival order.
    items: Vec<(i64, u64)>,
}

fn read_arrivals(rec: &Path) -> anyhow::Result<BTreeMap<String, Arrivals>> {
    let mut by_topic: BTreeMap<String, Arrivals> = BTreeMap::new();
    for m in BagReader::open(rec)? {
        let m = m?;
        let Some(stamp) = header_stamp(&m.topic.type_name, &m.data)
            .with_context(|| format!("{}: {}", rec.display(), m.topic.name))?
        else {
            continue;
        };
        by_topic
            .entry(m.topic.name.clone())
            .or_default()
            .items
            .push((stamp, m.log_time));
    }
    Ok(by_topic)
}

/// Per-node CPU % from a launch report (labels are `name-N`).
fn cpu_by_node(path: &Path) -> anyhow::Result<HashMap<String, f64>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let rows: Vec<serde_json::Value> = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a launch report", path.display()))?;
    let mut out = HashMap::new();
    for r in rows {
        let (Some(label), Some(cpu)) = (r["label"].as_str(), r["cpu_percent"].as_f64()) else {
            bail!(
                "{}: a row without label or cpu_percent: {r}",
                path.display()
            );
        };
        let name = label.rsplit_once('-').map_or(label, |(n, _)| n);
        out.insert(name.to_owned(), cpu);
    }
    Ok(out)
}

fn timing(a: &GraphArgs) -> anyhow::Result<(usize, f64, Vec<TopicTiming>)> {
    let arrivals = read_arrivals(&a.recording)?;
    let Some(input) = arrivals.get(INPUT_TOPIC) else {
        bail!(
            "{}: no {INPUT_TOPIC}; record it with the outputs (replay.launch.yaml does) to time the graph",
            a.recording.display()
        );
    };
    let mut input_at: HashMap<i64, u64> = HashMap::new();
    for &(stamp, t) in &input.items {
        input_at.entry(stamp).or_insert(t);
    }
    let in_first = input.items.iter().map(|i| i.1).min().unwrap_or(0);
    let in_last = input.items.iter().map(|i| i.1).max().unwrap_or(0);
    let input_rate = rate(in_first, in_last, input.items.len());
    let cpu = match &a.launch_report {
        Some(p) => cpu_by_node(p)?,
        None => HashMap::new(),
    };
    let mut rows = Vec::new();
    for (topic, node, from_frame) in OUTPUTS {
        let items = arrivals.get(topic).map_or(&[][..], |a| &a.items[..]);
        let mut lat: Vec<f64> = items
            .iter()
            .filter(|_| from_frame)
            .filter_map(|(s, t)| input_at.get(s).map(|t0| (*t as f64 - *t0 as f64) * 1e-6))
            .collect();
        lat.sort_by(f64::total_cmp);
        let first = items.iter().map(|i| i.1).min().unwrap_or(0);
        let last = items.iter().map(|i| i.1).max().unwrap_or(0);
        rows.push(TopicTiming {
            topic: topic.into(),
            node: node.into(),
            messages: items.len(),
            matched: lat.len(),
            rate_hz: rate(first, last, items.len()),
            latency_p50_ms: quantile(&lat, 0.5),
            latency_p95_ms: quantile(&lat, 0.95),
            latency_max_ms: lat.last().copied(),
            cpu_percent: cpu.get(node).copied(),
        });
    }
    Ok((input_at.len(), input_rate, rows))
}

fn no_output() -> Output {
    Output {
        json: None,
        plot: None,
    }
}

/// Runs one metric, keeping the graph's table going when an output is missing.
fn soft<T>(what: &str, r: anyhow::Result<T>) -> Option<T> {
    match r {
        Ok(v) => Some(v),
        Err(e) => {
            eprintln!("{what}: not scored: {e:#}");
            None
        }
    }
}

fn quality(a: &GraphArgs, truth: &Path) -> Quality {
    let depth = |topic: &str, median_scaling: bool| {
        eval_cmd::depth_report(&DepthArgs {
            pred_bag: a.recording.clone(),
            gt_bag: truth.to_path_buf(),
            pred_topic: topic.into(),
            gt_topic: "/ground_truth/depth".into(),
            median_scaling,
            out: no_output(),
        })
    };
    let pose = |topic: &str, align: &str| {
        eval_cmd::pose_report(&PoseArgs {
            pred_bag: a.recording.clone(),
            gt_bag: truth.to_path_buf(),
            pred_topic: topic.into(),
            gt_topic: "/ground_truth/camera_pose".into(),
            align: align.into(),
            out: no_output(),
        })
        .map(|(r, _, _)| r.ate_rmse_mm)
    };
    let rel = soft("relative depth", depth("/depth/relative", true));
    let metric = soft("metric depth", depth("/metric_depth", false));
    // The scale against the relative depth's true unit (the median-scaling ratio): the
    // median of the valid online estimates.
    let scale_error = rel
        .as_ref()
        .and_then(|r| r.ratio_mean)
        .and_then(|truth_ratio| {
            let mut valid = Vec::new();
            let read = BagReader::open(&a.recording).map(|reader| {
                for m in reader.flatten() {
                    if m.topic.name == "/scale"
                        && let Ok(s) = m.decode::<ScaleEstimate>()
                        && s.valid
                        && s.scale.is_finite()
                    {
                        valid.push(s.scale);
                    }
                }
            });
            soft("scale", read.map_err(anyhow::Error::from))?;
            valid.sort_by(f64::total_cmp);
            let median = quantile(&valid, 0.5)?;
            Some(100.0 * (median / truth_ratio - 1.0))
        });
    let map = a.surface.as_ref().and_then(|surface| {
        let mut map = soft(
            "map",
            eval_cmd::cloud_report(&CloudArgs {
                cloud: a.recording.clone(),
                gt_mesh: surface.clone(),
                topic: "/surfel_cloud".into(),
                icp_iterations: 50,
                seen: eval_cmd::SeenArgs::none(),
                out: no_output(),
            }),
        )?;
        // Recall needs the truth's depth, poses and camera_info; without them the map
        // keeps its RMSE rows.
        let seen = eval_cmd::SeenArgs {
            tau_mm: vec![2.0],
            ..eval_cmd::SeenArgs::none()
        };
        soft(
            "map recall",
            eval_cmd::add_completeness(&mut map, &seen, truth),
        );
        Some(map)
    });
    Quality {
        relative_abs_rel: rel.as_ref().map(|r| r.mean.abs_rel),
        metric_abs_rel: metric.as_ref().map(|r| r.mean.abs_rel),
        metric_rmse_mm: metric.as_ref().map(|r| r.mean.rmse),
        scale_error_percent: scale_error,
        tracker_ate_mm_sim3: soft("tracker poses", pose("/tracker/pose", "sim3")),
        fusion_ate_mm_se3: soft("fusion poses", pose("/fusion/pose", "se3")),
        map_rmse_mm_unregistered: map.as_ref().map(|m| m.report.unregistered_rmse_mm),
        map_rmse_mm_registered: map.as_ref().map(|m| m.report.registered_rmse_mm),
        map_recall_2mm_registered: map
            .as_ref()
            .and_then(|m| m.report.completeness.as_ref())
            .map(|c| c.registered[0].recall),
    }
}

fn fmt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{v:.digits$}"))
}

pub fn eval_graph(a: &GraphArgs) -> anyhow::Result<()> {
    let (frames, input_rate, topics) = timing(a)?;
    let quality = a.truth.as_ref().map(|t| quality(a, t));
    println!(
        "graph: {frames} input frames at {input_rate:.2} Hz (recorder time); latency = output arrival − the frame's {INPUT_TOPIC} arrival"
    );
    println!(
        "| node | topic | messages | with an input stamp | rate Hz | latency p50 ms | p95 ms | max ms | CPU % of a core |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for t in &topics {
        println!(
            "| {} | {} | {} | {} | {:.2} | {} | {} | {} | {} |",
            t.node,
            t.topic,
            t.messages,
            t.matched,
            t.rate_hz,
            fmt(t.latency_p50_ms, 1),
            fmt(t.latency_p95_ms, 1),
            fmt(t.latency_max_ms, 1),
            fmt(t.cpu_percent, 0)
        );
    }
    if let Some(q) = &quality {
        println!("| quality against the truth | value |");
        println!("|---|---|");
        let rows = [
            (
                "relative depth Abs Rel (median-scaled)",
                fmt(q.relative_abs_rel, 4),
            ),
            ("metric depth Abs Rel", fmt(q.metric_abs_rel, 4)),
            ("metric depth RMSE mm", fmt(q.metric_rmse_mm, 3)),
            (
                "scale error % (median valid /scale)",
                fmt(q.scale_error_percent, 2),
            ),
            ("tracker ATE mm (Sim(3))", fmt(q.tracker_ate_mm_sim3, 3)),
            ("fusion ATE mm (SE(3))", fmt(q.fusion_ate_mm_se3, 3)),
            (
                "map RMSE mm, unregistered",
                fmt(q.map_rmse_mm_unregistered, 3),
            ),
            (
                "map RMSE mm, after rigid ICP",
                fmt(q.map_rmse_mm_registered, 3),
            ),
            (
                "map recall (seen surface within 2 mm), after rigid ICP",
                fmt(q.map_recall_2mm_registered, 3),
            ),
        ];
        for (k, v) in rows {
            println!("| {k} | {v} |");
        }
    }
    if let Some(p) = &a.json {
        let report = GraphReport {
            recording: a.recording.display().to_string(),
            input_frames: frames,
            input_rate_hz: input_rate,
            topics,
            quality,
        };
        std::fs::write(p, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", p.display()))?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), Some(10.0));
        assert_eq!(quantile(&v, 0.95), Some(19.0));
        assert_eq!(quantile(&v, 1.0), Some(20.0));
        assert_eq!(quantile(&[], 0.5), None);
        assert_eq!(quantile(&[3.0], 0.95), Some(3.0));
    }

    #[test]
    fn rate_counts_intervals() {
        // 31 messages over 1 s: 30 Hz.
        assert!((rate(0, 1_000_000_000, 31) - 30.0).abs() < 1e-9);
        assert_eq!(rate(5, 5, 3), 0.0);
        assert_eq!(rate(0, 10, 1), 0.0);
    }
}
