//! `metriscope eval depth | poses | cloud` (and `graph`, in `eval_graph.rs`): reads bags (or PLY files), computes the
//! metrics of `metriscope_eval`, prints a table, and writes JSON and a PNG plot.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use metriscope_bag::BagReader;
use metriscope_eval::cloud;
use metriscope_eval::depth::{self, DepthMap, FrameResult};
use metriscope_eval::poses::{self, Alignment};
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::image_convert;
use metriscope_msgs::pose_convert::isometry;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image, PointCloud2};
use nalgebra::Vector3;

use serde::Serialize;

#[derive(Debug, clap::Subcommand)]
pub enum EvalCommand {
    /// Depth errors (mm) of predicted depth maps against ground truth, matched by stamp.
    Depth(DepthArgs),
    /// Trajectory errors (ATE after alignment, RTE, RRE) against ground-truth poses.
    Poses(PoseArgs),
    /// Distance of a cloud (PLY, or the last /surfel_cloud of a bag) to the true surface.
    Cloud(CloudArgs),
    /// A launched graph's recording in one table: per-node rate, latency and CPU, and (with
    /// --truth) depth, scale, pose and map errors.
    Graph(crate::eval_graph::GraphArgs),
}

#[derive(Debug, clap::Args)]
pub struct Output {
    /// Write the results as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write a PNG plot here.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct DepthArgs {
    pub pred_bag: PathBuf,
    pub gt_bag: PathBuf,
    #[arg(long, default_value = "/metric_depth")]
    pub pred_topic: String,
    #[arg(long, default_value = "/ground_truth/depth")]
    pub gt_topic: String,
    /// Scale each prediction by median(GT)/median(pred) first (for relative depth).
    #[arg(long)]
    pub median_scaling: bool,
    #[command(flatten)]
    pub out: Output,
}

#[derive(Debug, clap::Args)]
pub struct PoseArgs {
    pub pred_bag: PathBuf,
    pub gt_bag: PathBuf,
    #[arg(long, default_value = "/fusion/pose")]
    pub pred_topic: String,
    #[arg(long, default_value = "/ground_truth/camera_pose")]
    pub gt_topic: String,
    /// se3 for metric estimates, sim3 for up-to-scale ones.
    #[arg(long, default_value = "se3")]
    pub align: String,
    #[command(flatten)]
    pub out: Output,
}

#[derive(Debug, clap::Args)]
pub struct CloudArgs {
    /// A PLY file, or a bag whose last /surfel_cloud is evaluated.
    pub cloud: PathBuf,
    /// The true surface (PLY mesh, e.g. the simulator's `<bag>.surface.ply`).
    pub gt_mesh: PathBuf,
    #[arg(long, default_value = "/surfel_cloud")]
    pub topic: String,
    /// Maximum ICP iterations for the registered figure.
    #[arg(long, default_value_t = 50)]
    pub icp_iterations: usize,
    #[command(flatten)]
    pub seen: SeenArgs,
    #[command(flatten)]
    pub out: Output,
}

/// The surface the camera saw, for a map's completeness (precision, recall, F-score).
#[derive(Debug, Clone, clap::Args)]
pub struct SeenArgs {
    /// The sequence's bag with its true depth, camera poses and camera_info (the
    /// simulator's, or an imported SCARED keyframe's): adds precision (the map's share
    /// within τ of the surface), recall (the seen surface's share within τ of the map)
    /// and F-score at each --tau-mm, unregistered and after the ICP.
    #[arg(long)]
    pub seen: Option<PathBuf>,
    /// Distances τ (mm) for precision and recall.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub tau_mm: Vec<f64>,
    /// Every n-th true depth frame is back-projected.
    #[arg(long, default_value_t = 5)]
    pub seen_frame_stride: usize,
    /// Every n-th pixel of a row and column is back-projected.
    #[arg(long, default_value_t = 2)]
    pub seen_pixel_stride: usize,
    /// The seen points are thinned to one per cube of this side (mm), so that each
    /// area of the surface counts once however often it was seen.
    #[arg(long, default_value_t = 0.5)]
    pub seen_cell_mm: f64,
    /// Write the thinned seen surface here as PLY (to look at what recall counts).
    #[arg(long)]
    pub seen_ply: Option<PathBuf>,
    #[arg(long, default_value = "/ground_truth/depth")]
    pub seen_depth_topic: String,
    #[arg(long, default_value = "/ground_truth/camera_pose")]
    pub seen_pose_topic: String,
    #[arg(long, default_value = "/camera/camera_info")]
    pub seen_info_topic: String,
}

impl SeenArgs {
    /// No completeness (the map's distances only).
    pub(crate) fn none() -> Self {
        Self {
            seen: None,
            tau_mm: vec![1.0, 2.0],
            seen_frame_stride: 5,
            seen_pixel_stride: 2,
            seen_cell_mm: 0.5,
            seen_ply: None,
            seen_depth_topic: "/ground_truth/depth".into(),
            seen_pose_topic: "/ground_truth/camera_pose".into(),
            seen_info_topic: "/camera/camera_info".into(),
        }
    }
}

pub fn run(cmd: &EvalCommand) -> anyhow::Result<()> {
    match cmd {
        EvalCommand::Depth(a) => eval_depth(a),
        EvalCommand::Poses(a) => eval_poses(a),
        EvalCommand::Cloud(a) => eval_cloud(a),
        EvalCommand::Graph(a) => crate::eval_graph::eval_graph(a),
    }
}

fn write_json<T: Serialize>(path: &Option<PathBuf>, value: &T) -> anyhow::Result<()> {
    if let Some(p) = path {
        let text = serde_json::to_string_pretty(value)?;
        std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// Streams the messages of one topic, decoded, to `f`. Errors name the bag and topic.
fn for_each_on_topic<T: metriscope_msgs::RosMessage>(
    bag: &Path,
    topic: &str,
    mut f: impl FnMut(T) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let mut seen = false;
    for m in BagReader::open(bag)? {
        let m = m?;
        if m.topic.name != topic {
            continue;
        }
        if m.topic.type_name != T::type_name() {
            bail!(
                "{}: topic {topic} has type {}, expected {}",
                bag.display(),
                m.topic.type_name,
                T::type_name()
            );
        }
        seen = true;
        let msg: T = m
            .decode()
            .with_context(|| format!("{}: {topic}", bag.display()))?;
        f(msg)?;
    }
    if !seen {
        bail!("{}: no messages on topic {topic}", bag.display());
    }
    Ok(())
}

/// Messages of one topic keyed by header stamp.
fn read_topic<T: metriscope_msgs::RosMessage>(
    bag: &Path,
    topic: &str,
    stamp: impl Fn(&T) -> i64,
) -> anyhow::Result<BTreeMap<i64, T>> {
    let mut out = BTreeMap::new();
    for_each_on_topic(bag, topic, |m: T| {
        out.insert(stamp(&m), m);
        Ok(())
    })?;
    Ok(out)
}

#[derive(Debug, Serialize)]
pub(crate) struct DepthReport {
    pred_bag: String,
    gt_bag: String,
    median_scaling: bool,
    pub(crate) frames: usize,
    unmatched_gt: usize,
    unmatched_pred: usize,
    pub(crate) mean: depth::DepthErrors,
    pub(crate) ratio_mean: Option<f64>,
    ratio_std: Option<f64>,
    per_frame: Vec<FrameResult>,
}

/// Depth errors of `a.pred_bag` against `a.gt_bag` (no printing).
pub(crate) fn depth_report(a: &DepthArgs) -> anyhow::Result<DepthReport> {
    // Predictions are held (by stamp); the ground truth is streamed past them.
    let pred = read_topic::<Image>(&a.pred_bag, &a.pred_topic, |m| m.header.stamp.to_nanos())?;
    let mut frames = Vec::new();
    let mut gt_count = 0;
    for_each_on_topic::<Image>(&a.gt_bag, &a.gt_topic, |g| {
        gt_count += 1;
        let stamp = &g.header.stamp.to_nanos();
        let Some(p) = pred.get(stamp) else {
            return Ok(());
        };
        let gmap = DepthMap {
            width: g.width as usize,
            height: g.height as usize,
            mm: image_convert::depth_mm(&g).with_context(|| format!("GT depth at {stamp}"))?,
        };
        let pmap = DepthMap {
            width: p.width as usize,
            height: p.height as usize,
            mm: image_convert::depth_mm(p)
                .with_context(|| format!("predicted depth at {stamp}"))?,
        }
        .resized(gmap.width, gmap.height);
        match depth::evaluate_frame(&pmap, &gmap, a.median_scaling, *stamp) {
            Ok(f) => frames.push(f),
            Err(e) => log::warn!("frame {stamp}: {e}; skipped"),
        }
        Ok(())
    })?;
    if frames.is_empty() {
        bail!(
            "no frame of {} on {} matches a stamp of {} on {}",
            a.pred_bag.display(),
            a.pred_topic,
            a.gt_bag.display(),
            a.gt_topic
        );
    }
    let matched = frames.len();
    let mean = depth::mean(&frames);
    let (ratio_mean, ratio_std) = if a.median_scaling {
        let r: Vec<f64> = frames.iter().map(|f| f.ratio).collect();
        let m = r.iter().sum::<f64>() / r.len() as f64;
        let s = (r.iter().map(|x| (x - m).powi(2)).sum::<f64>() / r.len() as f64).sqrt();
        (Some(m), Some(s))
    } else {
        (None, None)
    };
    Ok(DepthReport {
        pred_bag: a.pred_bag.display().to_string(),
        gt_bag: a.gt_bag.display().to_string(),
        median_scaling: a.median_scaling,
        frames: matched,
        unmatched_gt: gt_count - matched,
        unmatched_pred: pred.len().saturating_sub(matched),
        mean,
        ratio_mean,
        ratio_std,
        per_frame: frames,
    })
}

fn eval_depth(a: &DepthArgs) -> anyhow::Result<()> {
    let report = depth_report(a)?;
    let (matched, mean) = (report.frames, report.mean);
    println!(
        "depth: {matched} frames ({}), GT capped to (1e-3, 150] mm, errors in mm",
        if a.median_scaling {
            "median-scaled"
        } else {
            "metric"
        }
    );
    println!("| abs_rel | sq_rel | rmse | rmse_log | a1 | a2 | a3 |");
    println!("|---|---|---|---|---|---|---|");
    println!(
        "| {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
        mean.abs_rel, mean.sq_rel, mean.rmse, mean.rmse_log, mean.a1, mean.a2, mean.a3
    );
    if let (Some(m), Some(s)) = (report.ratio_mean, report.ratio_std) {
        println!("median-scaling ratio: mean {m:.6}, std {s:.6}");
    }
    write_json(&a.out.json, &report)?;
    if let Some(p) = &a.out.plot {
        let series: Vec<(f64, f64)> = report
            .per_frame
            .iter()
            .enumerate()
            .map(|(i, f)| (i as f64, f.errors.abs_rel))
            .collect();
        crate::plot::line_plot(
            p,
            "Abs Rel per frame",
            "frame",
            "abs rel",
            &[("abs rel", &series)],
        )?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

#[derive(Debug, Serialize)]
pub(crate) struct PoseReport {
    pred_bag: String,
    gt_bag: String,
    #[serde(flatten)]
    pub(crate) errors: poses::PoseErrors,
    pub(crate) ate_rmse_mm: f64,
    rte_mm: f64,
    rre_deg: f64,
    ate_percent_of_path: f64,
}

type Trajectories = (Vec<nalgebra::Isometry3<f64>>, Vec<nalgebra::Isometry3<f64>>);

/// Trajectory errors of `a.pred_bag` against `a.gt_bag`, with the matched estimated and
/// true poses and the alignment (no printing).
pub(crate) fn pose_report(
    a: &PoseArgs,
) -> anyhow::Result<(PoseReport, Trajectories, poses::Similarity)> {
    let alignment = match a.align.as_str() {
        "se3" => Alignment::Se3,
        "sim3" => Alignment::Sim3,
        other => bail!("--align must be se3 or sim3, got {other}"),
    };
    let st = |m: &PoseStamped| m.header.stamp.to_nanos();
    let pred = read_topic::<PoseStamped>(&a.pred_bag, &a.pred_topic, st)?;
    let gt = read_topic::<PoseStamped>(&a.gt_bag, &a.gt_topic, st)?;
    let (mut e, mut g) = (Vec::new(), Vec::new());
    for (stamp, gp) in &gt {
        if let Some(pp) = pred.get(stamp) {
            e.push(isometry(&pp.pose).with_context(|| {
                format!(
                    "{}: {} at stamp {stamp}",
                    a.pred_bag.display(),
                    a.pred_topic
                )
            })?);
            g.push(isometry(&gp.pose).with_context(|| {
                format!("{}: {} at stamp {stamp}", a.gt_bag.display(), a.gt_topic)
            })?);
        }
    }
    let (errors, sim) = poses::evaluate(&e, &g, alignment).context("pose evaluation")?;
    let report = PoseReport {
        pred_bag: a.pred_bag.display().to_string(),
        gt_bag: a.gt_bag.display().to_string(),
        errors,
        ate_rmse_mm: errors.ate_rmse_m * 1e3,
        rte_mm: errors.rte_m * 1e3,
        rre_deg: errors.rre_rad.to_degrees(),
        ate_percent_of_path: 100.0 * errors.ate_rmse_m / errors.path_length_m.max(1e-12),
    };
    Ok((report, (e, g), sim))
}

fn eval_poses(a: &PoseArgs) -> anyhow::Result<()> {
    let (report, (e, g), sim) = pose_report(a)?;
    let errors = report.errors;
    println!(
        "poses: {} matched, {} alignment (scale {:.6}), GT path {:.2} mm",
        errors.matched,
        a.align,
        errors.scale,
        errors.path_length_m * 1e3
    );
    println!("| ATE RMSE mm | ATE % of path | RTE mm | RRE deg |");
    println!("|---|---|---|---|");
    println!(
        "| {:.4} | {:.3} | {:.4} | {:.4} |",
        report.ate_rmse_mm, report.ate_percent_of_path, report.rte_mm, report.rre_deg
    );
    write_json(&a.out.json, &report)?;
    if let Some(p) = &a.out.plot {
        let gt_xy: Vec<(f64, f64)> = g
            .iter()
            .map(|x| (x.translation.x * 1e3, x.translation.y * 1e3))
            .collect();
        let est_xy: Vec<(f64, f64)> = e
            .iter()
            .map(|x| {
                let v = sim.apply(&x.translation.vector);
                (v.x * 1e3, v.y * 1e3)
            })
            .collect();
        crate::plot::line_plot(
            p,
            "Trajectory, top view (aligned)",
            "x mm",
            "y mm",
            &[("ground truth", &gt_xy), ("estimate", &est_xy)],
        )?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

#[derive(Debug, Serialize)]
pub(crate) struct CloudReport {
    cloud: String,
    gt_mesh: String,
    unregistered: cloud::CloudErrors,
    registered: cloud::CloudErrors,
    pub(crate) unregistered_rmse_mm: f64,
    pub(crate) registered_rmse_mm: f64,
    icp_rotation_deg: f64,
    icp_translation_mm: f64,
    /// With --seen: the thinned seen surface's size and the completeness at each τ.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) completeness: Option<CompletenessReport>,
}

#[derive(Debug, Serialize)]
pub(crate) struct CompletenessReport {
    seen_bag: String,
    seen_frames: usize,
    seen_points: usize,
    /// The seen points' distances to the true surface (a check of the depth, poses and
    /// intrinsics against the mesh: a few µm on the simulator's bags).
    seen_to_surface: cloud::CloudErrors,
    pub(crate) unregistered: Vec<cloud::Completeness>,
    pub(crate) registered: Vec<cloud::Completeness>,
}

/// The true surface the camera saw: every `frame_stride`-th true depth frame
/// back-projected (every `pixel_stride`-th pixel) through its true pose, thinned to one
/// point per `cell_mm` cube. Returns the points and the frames used.
pub(crate) fn seen_surface(a: &SeenArgs, bag: &Path) -> anyhow::Result<(Vec<Vector3<f64>>, usize)> {
    if a.seen_frame_stride == 0 || a.seen_pixel_stride == 0 {
        bail!("--seen-frame-stride and --seen-pixel-stride must be at least 1");
    }
    if !(a.seen_cell_mm.is_finite() && a.seen_cell_mm > 0.0) {
        bail!(
            "--seen-cell-mm must be a positive number, not {}",
            a.seen_cell_mm
        );
    }
    let mut info: Option<CameraInfo> = None;
    for_each_on_topic::<CameraInfo>(bag, &a.seen_info_topic, |ci| {
        info.get_or_insert(ci);
        Ok(())
    })?;
    let ci = info.context("no camera_info")?;
    let cam = metriscope_sim::Camera::from_camera_info(
        ci.width,
        ci.height,
        &ci.k,
        &ci.d,
        &ci.distortion_model,
    )
    .with_context(|| format!("{}: {}", bag.display(), a.seen_info_topic))?;
    let poses = read_topic::<PoseStamped>(bag, &a.seen_pose_topic, |m| m.header.stamp.to_nanos())?;
    let mut points = Vec::new();
    let (mut index, mut frames) = (0usize, 0usize);
    let mut unposed = 0usize;
    for_each_on_topic::<Image>(bag, &a.seen_depth_topic, |img| {
        index += 1;
        if (index - 1) % a.seen_frame_stride != 0 {
            return Ok(());
        }
        let stamp = img.header.stamp.to_nanos();
        if (img.width, img.height) != (ci.width, ci.height) {
            bail!(
                "{}: {} at {stamp} is {}×{}, the camera_info {}×{}",
                bag.display(),
                a.seen_depth_topic,
                img.width,
                img.height,
                ci.width,
                ci.height
            );
        }
        let Some(pose) = poses.get(&stamp) else {
            unposed += 1;
            return Ok(());
        };
        let to_world =
            isometry(&pose.pose).with_context(|| format!("{} at {stamp}", a.seen_pose_topic))?;
        let mm = image_convert::depth_mm(&img)
            .with_context(|| format!("{} at {stamp}", a.seen_depth_topic))?;
        let w = img.width as usize;
        for v in (0..img.height as usize).step_by(a.seen_pixel_stride) {
            for u in (0..w).step_by(a.seen_pixel_stride) {
                let d = mm[v * w + u] / 1000.0;
                if d.is_finite() && d > 0.0 {
                    let p = cam.unproject(u as f64, v as f64, d);
                    points.push((to_world * p).coords);
                }
            }
        }
        frames += 1;
        Ok(())
    })?;
    if unposed > 0 {
        log::warn!(
            "{}: {unposed} depth frames without a pose of the same stamp on {}; left out",
            bag.display(),
            a.seen_pose_topic
        );
    }
    let points = cloud::thin(&points, a.seen_cell_mm * 1e-3);
    if points.is_empty() {
        bail!(
            "{}: no valid depth with a pose on {} / {}",
            bag.display(),
            a.seen_depth_topic,
            a.seen_pose_topic
        );
    }
    Ok((points, frames))
}

fn load_cloud(path: &Path, topic: &str) -> anyhow::Result<Vec<Vector3<f64>>> {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("ply"))
    {
        let ply = metriscope_sim::ply::read(path)?;
        return Ok(ply.vertices.iter().map(|p| p.coords).collect());
    }
    let mut last: Option<PointCloud2> = None;
    for m in BagReader::open(path)? {
        let m = m?;
        if m.topic.name == topic {
            last = Some(
                m.decode()
                    .with_context(|| format!("{}: {topic}", path.display()))?,
            );
        }
    }
    let cloud = last.with_context(|| format!("{}: no message on {topic}", path.display()))?;
    Ok(image_convert::cloud_xyz(&cloud)?
        .into_iter()
        .map(|p| Vector3::new(p[0], p[1], p[2]))
        .collect())
}

/// A cloud's distances to the true surface before and after a rigid ICP.
pub(crate) struct CloudResult {
    pub(crate) report: CloudReport,
    points: usize,
    triangles: usize,
    before: Vec<f64>,
    after: Vec<f64>,
    index: cloud::SurfaceIndex,
    /// The cloud as read, and after the rigid ICP.
    cloud: Vec<Vector3<f64>>,
    moved: Vec<Vector3<f64>>,
}

pub(crate) fn cloud_report(a: &CloudArgs) -> anyhow::Result<CloudResult> {
    let points = load_cloud(&a.cloud, &a.topic)?;
    if points.is_empty() {
        bail!("{}: the cloud has no finite points", a.cloud.display());
    }
    let mesh = metriscope_sim::ply::read(&a.gt_mesh)?;
    if mesh.triangles.is_empty() {
        bail!(
            "{}: the ground-truth PLY has no faces (a surface mesh is needed)",
            a.gt_mesh.display()
        );
    }
    let index = cloud::SurfaceIndex::new(&mesh.vertices, &mesh.triangles)?;
    let before = cloud::distances(&points, &index);
    let (tf, moved) = cloud::icp(&points, &index, a.icp_iterations, 1e-12)?;
    let after = cloud::distances(&moved, &index);
    let (s0, s1) = (cloud::stats(&before), cloud::stats(&after));
    let report = CloudReport {
        cloud: a.cloud.display().to_string(),
        gt_mesh: a.gt_mesh.display().to_string(),
        unregistered: s0,
        registered: s1,
        unregistered_rmse_mm: s0.rmse_m * 1e3,
        registered_rmse_mm: s1.rmse_m * 1e3,
        icp_rotation_deg: poses::rotation_angle(&tf.rotation).to_degrees(),
        icp_translation_mm: tf.translation.norm() * 1e3,
        completeness: None,
    };
    let mut result = CloudResult {
        report,
        points: points.len(),
        triangles: mesh.triangles.len(),
        before,
        after,
        index,
        cloud: points,
        moved,
    };
    if let Some(bag) = &a.seen.seen {
        add_completeness(&mut result, &a.seen, bag)?;
    }
    Ok(result)
}

/// Adds precision, recall and F-score at each of `seen.tau_mm` to a cloud's report, the
/// seen surface read from `bag` ([`seen_surface`]).
pub(crate) fn add_completeness(
    r: &mut CloudResult,
    seen_args: &SeenArgs,
    bag: &Path,
) -> anyhow::Result<()> {
    let taus: Vec<f64> = seen_args.tau_mm.iter().map(|t| t * 1e-3).collect();
    if let Some(t) = taus.iter().find(|t| !(t.is_finite() && **t > 0.0)) {
        bail!("--tau-mm must be positive numbers, not {}", t * 1e3);
    }
    let (seen, seen_frames) = seen_surface(seen_args, bag)?;
    if let Some(p) = &seen_args.seen_ply {
        let pts: Vec<nalgebra::Point3<f64>> =
            seen.iter().map(|v| nalgebra::Point3::from(*v)).collect();
        metriscope_sim::ply::write(p, &pts, None, &[])
            .with_context(|| format!("writing {}", p.display()))?;
    }
    r.report.completeness = Some(CompletenessReport {
        seen_bag: bag.display().to_string(),
        seen_frames,
        seen_points: seen.len(),
        seen_to_surface: cloud::stats(&cloud::distances(&seen, &r.index)),
        unregistered: taus
            .iter()
            .map(|&t| cloud::completeness(&r.cloud, &r.before, &seen, t))
            .collect(),
        registered: taus
            .iter()
            .map(|&t| cloud::completeness(&r.moved, &r.after, &seen, t))
            .collect(),
    });
    Ok(())
}

fn eval_cloud(a: &CloudArgs) -> anyhow::Result<()> {
    let CloudResult {
        report,
        points,
        triangles,
        before,
        after,
        ..
    } = cloud_report(a)?;
    let (s0, s1) = (report.unregistered, report.registered);
    println!("cloud: {points} points against {triangles} triangles");
    println!("| | RMSE mm | mean mm | median mm |");
    println!("|---|---|---|---|");
    println!(
        "| unregistered | {:.4} | {:.4} | {:.4} |",
        s0.rmse_m * 1e3,
        s0.mean_m * 1e3,
        s0.median_m * 1e3
    );
    println!(
        "| after rigid ICP | {:.4} | {:.4} | {:.4} |",
        s1.rmse_m * 1e3,
        s1.mean_m * 1e3,
        s1.median_m * 1e3
    );
    println!(
        "ICP moved the cloud by {:.4} mm and {:.4} deg",
        report.icp_translation_mm, report.icp_rotation_deg
    );
    if let Some(c) = &report.completeness {
        println!(
            "seen surface: {} points from {} frames (their distance to the mesh: median {:.4} mm)",
            c.seen_points,
            c.seen_frames,
            c.seen_to_surface.median_m * 1e3
        );
        println!("| τ mm | | precision | recall | F-score |");
        println!("|---|---|---|---|---|");
        for (which, rows) in [
            ("unregistered", &c.unregistered),
            ("after rigid ICP", &c.registered),
        ] {
            for r in rows {
                println!(
                    "| {:.3} | {which} | {:.4} | {:.4} | {:.4} |",
                    r.tau_m * 1e3,
                    r.precision,
                    r.recall,
                    r.f_score
                );
            }
        }
    }
    write_json(&a.out.json, &report)?;
    if let Some(p) = &a.out.plot {
        // Sorted distances (a cumulative view of the error distribution).
        let mut d0: Vec<f64> = before.iter().map(|d| d * 1e3).collect();
        let mut d1: Vec<f64> = after.iter().map(|d| d * 1e3).collect();
        d0.sort_by(f64::total_cmp);
        d1.sort_by(f64::total_cmp);
        let n = d0.len().max(1) as f64;
        let c0: Vec<(f64, f64)> = d0
            .iter()
            .enumerate()
            .map(|(i, d)| (*d, (i + 1) as f64 / n))
            .collect();
        let c1: Vec<(f64, f64)> = d1
            .iter()
            .enumerate()
            .map(|(i, d)| (*d, (i + 1) as f64 / n))
            .collect();
        crate::plot::line_plot(
            p,
            "Cloud to surface distance (CDF)",
            "distance mm",
            "fraction of points",
            &[("unregistered", &c0), ("after ICP", &c1)],
        )?;
        println!("wrote {}", p.display());
    }
    Ok(())
}
