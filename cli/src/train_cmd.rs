//! `metriscope train depth`: self-supervised training of the depth and pose networks on
//! any bags with images and camera_info (no ground truth), with checkpoints, resume,
//! fine-tuning from given weights, and per-epoch plots.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context as _, bail};
use metriscope_bag::BagReader;
use metriscope_depthnet::depth_net::DepthNetConfig;
use metriscope_depthnet::geometry::Camera;
use metriscope_depthnet::inference::{export_depth_weights, export_metric_weights};
use metriscope_depthnet::pose_net::PoseNetConfig;
use metriscope_depthnet::train::{DepthSample, Snippet, TrainConfig, Trainer};
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::pose_convert;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image};
use serde::{Deserialize, Serialize};

#[derive(Debug, clap::Subcommand)]
pub enum TrainCommand {
    /// Train DepthNet: self-supervised on 3-frame snippets of the bags (with PoseNet, and
    /// optionally AFNet), or against the bags' reference depth (`--supervision depth`).
    Depth(DepthArgs),
    /// Train the metric student (MetricDepthS-Net): a DepthNet whose output is metric
    /// depth in metres, against ensemble labels (`metriscope labels ensemble`), with the
    /// paper's eq. 11 loss. Writes what `metric_depth` (mode: student) loads.
    Metric(MetricArgs),
}

#[derive(Debug, clap::Args)]
pub struct MetricArgs {
    /// Label bags, or directories of them (`*.mcap`): images and `--label-topic`.
    #[arg(long, num_args = 1.., required = true)]
    pub labels: Vec<PathBuf>,
    /// Output directory: checkpoints, state.json, loss and validation plots.
    #[arg(long)]
    pub out: PathBuf,
    /// Bag with /ground_truth/depth: metric Abs Rel (no median scaling) after every epoch.
    #[arg(long)]
    pub val_bag: Option<PathBuf>,
    /// Start from these weights, e.g. the relative network (its relief carries over; the
    /// unit is learnt).
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Continue from OUT/last.safetensors and OUT/state.json.
    #[arg(long)]
    pub resume: bool,
    #[arg(long, default_value_t = 10)]
    pub epochs: usize,
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    #[arg(long, default_value_t = 1)]
    pub batch: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, value_enum, default_value_t = Arch::Fast)]
    pub arch: Arch,
    #[arg(long, default_value_t = 320)]
    pub width: usize,
    #[arg(long, default_value_t = 256)]
    pub height: usize,
    /// The output's bounds in metres (stored in the weights): depth =
    /// 1 / (1/max + (1/min − 1/max)·σ), the relative network's parametrisation, so that
    /// `--init` from it starts from its relief.
    #[arg(long, num_args = 2, value_names = ["MIN", "MAX"], default_values_t = [0.01, 0.3])]
    pub depth_range: Vec<f64>,
    /// θ of eq. 11: (1 − θ)·L1 + θ·(1 − SSIM)/2.
    #[arg(long, default_value_t = 0.85)]
    pub theta: f64,
    /// Probability per frame of a random smooth illumination gain field and gamma.
    #[arg(long, default_value_t = 0.0)]
    pub illumination_jitter: f64,
    #[arg(long, default_value = "/depth/ensemble")]
    pub label_topic: String,
    #[arg(long, default_value = "/camera/image_raw")]
    pub image_topic: String,
}

/// What `train metric` changes in the depth-supervised training.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MetricOptions {
    pub min_depth_m: f64,
    pub max_depth_m: f64,
    pub theta: f64,
}

#[derive(Debug, clap::Args)]
pub struct DepthArgs {
    /// Bags with images and camera_info (and, for `--supervision depth`, the reference
    /// depth on `--depth-topic`; photometric training does not read it).
    #[arg(long, num_args = 1.., required = true)]
    pub bags: Vec<PathBuf>,
    /// Output directory: checkpoints, state.json, loss and validation plots.
    #[arg(long)]
    pub out: PathBuf,
    /// Depth network architecture: `fast` (every convolution at ≤ 1/8 resolution; 80 fps
    /// inference at 320×256 on 2 cores) or `small` (≤ 1/4; finer disparity, 28 fps).
    #[arg(long, value_enum, default_value_t = Arch::Fast)]
    pub arch: Arch,
    #[arg(long, default_value_t = 320)]
    pub width: usize,
    #[arg(long, default_value_t = 256)]
    pub height: usize,
    #[arg(long, default_value_t = 20)]
    pub epochs: usize,
    #[arg(long, default_value_t = 1)]
    pub batch: usize,
    /// Snippets are frames (t − k, t, t + k): a larger k gives more parallax per snippet.
    #[arg(long, default_value_t = 1)]
    pub frame_stride: usize,
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Start from these weights (fine-tuning).
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Continue from OUT/last.safetensors and OUT/state.json.
    #[arg(long)]
    pub resume: bool,
    /// Held-out bag with /ground_truth/depth: median-scaled Abs Rel after every epoch.
    #[arg(long)]
    pub val_bag: Option<PathBuf>,
    /// What the depth network learns from: `photometric` (self-supervised view synthesis
    /// of t from t ± k, no ground truth) or `depth` (scale-invariant log loss against the
    /// bags' reference depth on --depth-topic, e.g. the simulator's ground truth).
    #[arg(long, value_enum, default_value_t = Supervision::Photometric)]
    pub supervision: Supervision,
    /// With --supervision photometric: also train AFNet (appearance flow) and compare the
    /// warped sources with the brightness-refined target, as AF-SfMLearner.
    #[arg(long)]
    pub appearance_flow: bool,
    /// With --supervision depth: weight of the gradient-matching term (keeps relief) and
    /// of edge-aware disparity smoothness (flattens; 0 = off).
    #[arg(long, default_value_t = 0.5)]
    pub gradient_matching: f64,
    #[arg(long, default_value_t = 0.0)]
    pub depth_smoothness: f64,
    /// With --supervision photometric: weight of the edge-aware disparity smoothness
    /// (Monodepth2's 1e-3; it pulls the relief towards flat).
    #[arg(long, default_value_t = 1e-3)]
    pub smoothness: f64,
    /// Probability per snippet of a random smooth illumination gain field and gamma
    /// (augmentation against depth read from brightness; 0 = off).
    #[arg(long, default_value_t = 0.0)]
    pub illumination_jitter: f64,
    /// Reference depth for --supervision depth and --val-bag (16UC1 mm or 32FC1 m).
    #[arg(long, default_value = "/ground_truth/depth")]
    pub depth_topic: String,
    #[arg(long, default_value = "/camera/image_raw")]
    pub image_topic: String,
    /// With --supervision photometric: the camera poses of a known motion
    /// (geometry_msgs/PoseStamped, translation in metres; e.g. `/kinematics/camera_pose`
    /// from the robot, or SCARED's imported poses). Each warp then takes its rotation and
    /// translation direction from them, and PoseNet only the depth's unit. Snippets the
    /// poses do not cover are left out (and counted).
    #[arg(long)]
    pub pose_topic: Option<String>,
    /// Added to image stamps to look the poses up (s; positive: poses stamped late), e.g.
    /// the offset `ddso_scale` found.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub pose_time_offset: f64,
    #[arg(long, default_value = "/camera/camera_info")]
    pub info_topic: String,
    /// Set by `train metric`: labels in metres, eq. 11, metric validation and weights.
    #[arg(skip)]
    pub metric: Option<MetricOptions>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Arch {
    Fast,
    Small,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Supervision {
    Photometric,
    Depth,
}

#[derive(Debug, Default, Serialize, Deserialize)]
struct State {
    epoch: usize,
    step: usize,
    epoch_losses: Vec<f64>,
    /// Abs Rel on --val-bag after each epoch: median-scaled for `train depth`, metric
    /// (no median scaling) for `train metric`.
    val_abs_rel: Vec<f64>,
    seconds: f64,
}

/// Frames of a bag at the training size with the reference depth (mm) of the same stamp.
fn load_with_depth(
    path: &Path,
    args: &DepthArgs,
    depth_topic: &str,
) -> anyhow::Result<Vec<(Vec<u8>, metriscope_eval::depth::DepthMap)>> {
    let mut gt = std::collections::BTreeMap::new();
    for m in BagReader::open(path)? {
        let m = m?;
        if m.topic.name == depth_topic {
            let d: Image = m.decode()?;
            let map = metriscope_eval::depth::DepthMap {
                width: d.width as usize,
                height: d.height as usize,
                mm: metriscope_msgs::image_convert::depth_mm(&d)?,
            };
            gt.insert(d.header.stamp.to_nanos(), map);
        }
    }
    let mut out = Vec::new();
    for m in BagReader::open(path)? {
        let m = m?;
        if m.topic.name != args.image_topic {
            continue;
        }
        let img: Image = m.decode()?;
        let Some(g) = gt.remove(&img.header.stamp.to_nanos()) else {
            continue;
        };
        let rgb = rgb_of(&img)?;
        let im = image::RgbImage::from_raw(img.width, img.height, rgb).context("image size")?;
        let rgb = image::imageops::resize(
            &im,
            args.width as u32,
            args.height as u32,
            image::imageops::FilterType::Triangle,
        )
        .into_raw();
        out.push((rgb, g));
    }
    if out.is_empty() {
        bail!(
            "{}: no image with {depth_topic} at its stamp",
            path.display()
        );
    }
    Ok(out)
}

/// One value per epoch (epoch 1 first) as a line plot.
fn plot_per_epoch(path: &Path, title: &str, what: &str, values: &[f64]) -> anyhow::Result<()> {
    let curve: Vec<(f64, f64)> = values
        .iter()
        .enumerate()
        .map(|(i, v)| ((i + 1) as f64, *v))
        .collect();
    crate::plot::line_plot(path, title, "epoch", what, &[(what, &curve)])
}

/// Whether a bag has any message on `topic`.
fn has_topic(path: &Path, topic: &str) -> anyhow::Result<bool> {
    for m in BagReader::open(path)? {
        if m?.topic.name == topic {
            return Ok(true);
        }
    }
    Ok(false)
}

/// Mean Abs Rel of the network's depth on the validation frames: median-scaled, or for
/// a metric network (`metric`: its depth is in metres) as it is.
fn validate(
    trainer: &Trainer,
    val: &[(Vec<u8>, metriscope_eval::depth::DepthMap)],
    w: usize,
    h: usize,
    metric: bool,
) -> anyhow::Result<f64> {
    let mut frames = Vec::new();
    let to_mm = if metric { 1e3 } else { 1.0 };
    for (rgb, gt) in val {
        let disp = trainer.predict_disparity(rgb)?;
        let (lo, hi) = (1.0 / trainer.cfg.max_depth, 1.0 / trainer.cfg.min_depth);
        let pred = metriscope_eval::depth::DepthMap {
            width: w,
            height: h,
            mm: disp
                .iter()
                .map(|&s| to_mm / (lo + (hi - lo) * f64::from(s)))
                .collect(),
        }
        .resized(gt.width, gt.height);
        if let Ok(f) = metriscope_eval::depth::evaluate_frame(&pred, gt, !metric, 0) {
            frames.push(f);
        }
    }
    Ok(metriscope_eval::depth::mean(&frames).abs_rel)
}

fn rgb_of(img: &Image) -> anyhow::Result<Vec<u8>> {
    Ok(metriscope_msgs::image_convert::rgb8(img)?)
}

/// One bag's frames at the training size, in stamp order: their stamps, the camera (from
/// the camera_info nearest in stamp; its size must be the image's) and, with
/// `--pose-topic`, the poses on it.
struct BagFrames {
    stamps: Vec<i64>,
    frames: Vec<Vec<u8>>,
    camera: Camera,
    poses: Option<ddso_scale::PoseHistory>,
}

fn load_bag(path: &Path, args: &DepthArgs) -> anyhow::Result<BagFrames> {
    let mut infos: Vec<(i64, CameraInfo)> = Vec::new();
    let mut poses: Vec<ddso_scale::StampedPose> = Vec::new();
    // (stamp, original size, rgb at the training size)
    let mut frames: Vec<(i64, (u32, u32), Vec<u8>)> = Vec::new();
    for m in BagReader::open(path)? {
        let m = m?;
        if m.topic.name == args.info_topic {
            let ci: CameraInfo = m
                .decode()
                .with_context(|| format!("{}: {}", path.display(), args.info_topic))?;
            infos.push((ci.header.stamp.to_nanos(), ci));
        } else if m.topic.name == args.image_topic {
            let img: Image = m
                .decode()
                .with_context(|| format!("{}: {}", path.display(), args.image_topic))?;
            let rgb = rgb_of(&img).with_context(|| format!("{}", path.display()))?;
            let rgb = if (img.width as usize, img.height as usize) == (args.width, args.height) {
                rgb
            } else {
                let im =
                    image::RgbImage::from_raw(img.width, img.height, rgb).context("image size")?;
                image::imageops::resize(
                    &im,
                    args.width as u32,
                    args.height as u32,
                    image::imageops::FilterType::Triangle,
                )
                .into_raw()
            };
            frames.push((img.header.stamp.to_nanos(), (img.width, img.height), rgb));
        } else if Some(&m.topic.name) == args.pose_topic.as_ref() {
            let p: PoseStamped = m
                .decode()
                .with_context(|| format!("{}: {}", path.display(), m.topic.name))?;
            let pose = pose_convert::isometry(&p.pose)
                .with_context(|| format!("{}: {}", path.display(), m.topic.name))?;
            poses.push(ddso_scale::StampedPose {
                stamp_ns: p.header.stamp.to_nanos(),
                pose,
            });
        }
    }
    let Some((stamp, size, _)) = frames.first() else {
        bail!("{}: no images on {}", path.display(), args.image_topic);
    };
    let ci = infos
        .iter()
        .min_by_key(|(t, _)| (t - stamp).abs())
        .map(|(_, c)| c)
        .with_context(|| format!("{}: no camera_info on {}", path.display(), args.info_topic))?;
    if (ci.width, ci.height) != *size {
        bail!(
            "{}: camera_info is {}x{} but the images are {}x{}",
            path.display(),
            ci.width,
            ci.height,
            size.0,
            size.1
        );
    }
    if ci.k[0] <= 0.0 {
        bail!("{}: camera_info is uncalibrated (K[0] = 0)", path.display());
    }
    if frames.iter().any(|f| f.1 != *size) {
        bail!("{}: the image size changes within the bag", path.display());
    }
    let k = Camera::from_camera_info(size.0, size.1, &ci.k, &ci.d, &ci.distortion_model)
        .with_context(|| format!("{}: camera_info", path.display()))?
        .scaled(args.width as u32, args.height as u32);
    frames.sort_by_key(|f| f.0);
    let poses = match &args.pose_topic {
        None => None,
        Some(topic) => {
            if poses.is_empty() {
                bail!("{}: no poses on {topic}", path.display());
            }
            poses.sort_by_key(|p| p.stamp_ns);
            // Repeated stamps (a recorder's duplicates) keep their first pose.
            poses.dedup_by_key(|p| p.stamp_ns);
            let mut h = ddso_scale::PoseHistory::new(usize::MAX);
            for p in poses {
                h.push(p)
                    .with_context(|| format!("{}: {topic}", path.display()))?;
            }
            Some(h)
        }
    };
    let (stamps, frames) = frames.into_iter().map(|f| (f.0, f.2)).unzip();
    Ok(BagFrames {
        stamps,
        frames,
        camera: k,
        poses,
    })
}

/// The motion from the target frame's camera to a source frame's (points in the target's
/// frame to the source's, metres), from poses looked up at the stamps plus `offset_ns`.
fn known_motion(
    poses: &ddso_scale::PoseHistory,
    target_ns: i64,
    source_ns: i64,
    offset_ns: i64,
) -> Option<nalgebra::Isometry3<f64>> {
    let target = poses.at(target_ns + offset_ns)?;
    let source = poses.at(source_ns + offset_ns)?;
    Some(source.inverse() * target)
}

pub fn run(cmd: &TrainCommand) -> anyhow::Result<()> {
    match cmd {
        TrainCommand::Depth(a) => train_depth(a),
        TrainCommand::Metric(a) => train_depth(&metric_as_depth(a)?),
    }
}

/// `train metric` as the depth-supervised training with metric options.
fn metric_as_depth(a: &MetricArgs) -> anyhow::Result<DepthArgs> {
    let (lo, hi) = (a.depth_range[0], a.depth_range[1]);
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
        bail!("--depth-range {lo} {hi}: need 0 < MIN < MAX (metres)");
    }
    if !(0.0..=1.0).contains(&a.theta) {
        bail!("--theta {} must lie in [0, 1]", a.theta);
    }
    let mut bags = Vec::new();
    for p in &a.labels {
        if p.is_dir() {
            let mut in_dir: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("--labels {}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "mcap"))
                .collect();
            if in_dir.is_empty() {
                bail!("--labels {}: no .mcap bags in it", p.display());
            }
            in_dir.sort();
            bags.extend(in_dir);
        } else {
            bags.push(p.clone());
        }
    }
    Ok(DepthArgs {
        bags,
        out: a.out.clone(),
        arch: a.arch,
        width: a.width,
        height: a.height,
        epochs: a.epochs,
        batch: a.batch,
        frame_stride: 1,
        lr: a.lr,
        seed: a.seed,
        init: a.init.clone(),
        resume: a.resume,
        val_bag: a.val_bag.clone(),
        supervision: Supervision::Depth,
        appearance_flow: false,
        gradient_matching: 0.0,
        depth_smoothness: 0.0,
        smoothness: 0.0,
        illumination_jitter: a.illumination_jitter,
        depth_topic: a.label_topic.clone(),
        image_topic: a.image_topic.clone(),
        pose_topic: None,
        pose_time_offset: 0.0,
        info_topic: "/camera/camera_info".into(),
        metric: Some(MetricOptions {
            min_depth_m: lo,
            max_depth_m: hi,
            theta: a.theta,
        }),
    })
}

fn train_depth(a: &DepthArgs) -> anyhow::Result<()> {
    if !(0.0..=1.0).contains(&a.illumination_jitter) {
        bail!(
            "--illumination-jitter {} is not a probability (0..=1)",
            a.illumination_jitter
        );
    }
    for (name, v) in [
        ("--lr", a.lr),
        ("--gradient-matching", a.gradient_matching),
        ("--depth-smoothness", a.depth_smoothness),
        ("--smoothness", a.smoothness),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            bail!("{name} must be a finite number ≥ 0, not {v}");
        }
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut snippets = Vec::new();
    let mut samples = Vec::new();
    if a.pose_time_offset.abs() > 1.0 || !a.pose_time_offset.is_finite() {
        bail!(
            "--pose-time-offset {} s is not a plausible offset (|·| ≤ 1 s)",
            a.pose_time_offset
        );
    }
    if a.pose_topic.is_some() && a.supervision != Supervision::Photometric {
        bail!("--pose-topic is for --supervision photometric");
    }
    // Snippets the poses do not cover.
    let mut uncovered = 0usize;
    let mut preview = None;
    // Label pixels outside the metric output's range (it cannot reach them), and all.
    let (mut outside, mut labelled) = (0usize, 0usize);
    if a.supervision == Supervision::Depth {
        // Metric labels in metres (depth_mm gives millimetres); else any unit.
        let unit = if a.metric.is_some() { 1e-3 } else { 1.0 };
        for b in &a.bags {
            let frames = match load_with_depth(b, a, &a.depth_topic) {
                // A label bag may have no label: the chain found no valid scale on it.
                Err(e) if a.metric.is_some() && !has_topic(b, &a.depth_topic)? => {
                    log::warn!("{e:#}; skipped");
                    continue;
                }
                r => r?,
            };
            for (rgb, gt) in frames {
                let d = gt.resized(a.width, a.height);
                if preview.is_none() {
                    preview = Some(rgb.clone());
                }
                let depth: Vec<f32> = d.mm.iter().map(|&v| (v * unit) as f32).collect();
                if let Some(m) = &a.metric {
                    for &v in depth.iter().filter(|v| v.is_finite() && **v > 0.0) {
                        labelled += 1;
                        let v = f64::from(v);
                        if v < m.min_depth_m || v > m.max_depth_m {
                            outside += 1;
                        }
                    }
                }
                samples.push(DepthSample { rgb, depth });
            }
        }
    }
    if outside > 0 {
        log::warn!(
            "{outside} of {labelled} label pixels lie outside --depth-range: the student \
             cannot reach them"
        );
    }
    for b in a
        .bags
        .iter()
        .filter(|_| a.supervision == Supervision::Photometric)
    {
        let BagFrames {
            stamps,
            frames,
            camera: cam,
            poses,
        } = load_bag(b, a)?;
        let k = a.frame_stride.max(1);
        if frames.len() < 2 * k + 1 {
            log::warn!("{}: fewer than {} frames; skipped", b.display(), 2 * k + 1);
            continue;
        }
        if preview.is_none() {
            preview = Some(frames[frames.len() / 2].clone());
        }
        let offset_ns = (a.pose_time_offset * 1e9).round() as i64;
        for i in k..frames.len() - k {
            let motions = match &poses {
                None => None,
                Some(p) => {
                    let m =
                        [i - k, i + k].map(|j| known_motion(p, stamps[i], stamps[j], offset_ns));
                    match m {
                        [Some(prev), Some(next)] => Some([prev, next]),
                        _ => {
                            uncovered += 1;
                            continue;
                        }
                    }
                }
            };
            snippets.push(Snippet {
                frames: [
                    frames[i - k].clone(),
                    frames[i].clone(),
                    frames[i + k].clone(),
                ],
                k: cam,
                motions,
            });
        }
    }
    if uncovered > 0 {
        log::warn!("{uncovered} snippets left out: the poses do not cover their stamps");
    }
    let n_items = match a.supervision {
        Supervision::Photometric => snippets.len(),
        Supervision::Depth => samples.len(),
    };
    if n_items == 0 {
        bail!("no training items in the bags (3-frame snippets or frames with depth)");
    }
    let val = match &a.val_bag {
        // The metric student's labels are not ground truth: it is validated on the truth.
        Some(v) if a.metric.is_some() => Some(load_with_depth(v, a, "/ground_truth/depth")?),
        Some(v) => Some(load_with_depth(v, a, &a.depth_topic)?),
        None => None,
    };
    let cfg = TrainConfig {
        width: a.width,
        height: a.height,
        learning_rate: a.lr,
        seed: a.seed,
        appearance_flow: a.appearance_flow,
        gradient_matching: a.gradient_matching,
        depth_smoothness: a.depth_smoothness,
        smoothness: a.smoothness,
        illumination: a.illumination_jitter,
        ..TrainConfig::default()
    };
    let cfg = match &a.metric {
        Some(m) => TrainConfig {
            min_depth: m.min_depth_m,
            max_depth: m.max_depth_m,
            metric_theta: m.theta,
            ..cfg
        },
        None => cfg,
    };
    let arch = match a.arch {
        Arch::Fast => DepthNetConfig::fast(),
        Arch::Small => DepthNetConfig::small(),
    };
    let mut trainer = Trainer::new(cfg, &arch, &PoseNetConfig::small())?;
    let state_path = a.out.join("state.json");
    let last = a.out.join("last.safetensors");
    let mut state = State::default();
    if a.resume {
        trainer
            .load(&last)
            .with_context(|| format!("resuming from {}", last.display()))?;
        state = serde_json::from_str(&std::fs::read_to_string(&state_path)?)?;
        trainer.step = state.step;
        println!(
            "resumed at epoch {}, step {} (Adam moments restart)",
            state.epoch, state.step
        );
    } else if let Some(init) = &a.init {
        let n = trainer
            .init_from(init)
            .with_context(|| format!("--init {}", init.display()))?;
        println!("initialised {n} tensors from {}", init.display());
    }
    let steps_per_epoch = n_items.div_ceil(a.batch);
    let total = steps_per_epoch * a.epochs;
    println!(
        "{n_items} {}, {steps_per_epoch} steps per epoch, {} epochs, {}x{}",
        match a.supervision {
            Supervision::Photometric => "snippets",
            Supervision::Depth if a.metric.is_some() => "labelled frames",
            Supervision::Depth => "frames with depth",
        },
        a.epochs,
        a.width,
        a.height
    );
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} steps {msg} [{elapsed_precise}, eta {eta}]",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_position(state.step as u64);
    // A fixed shuffle per epoch from the seed.
    let mut order: Vec<usize> = (0..n_items).collect();
    let t0 = Instant::now();
    let start_step = state.step;
    for epoch in state.epoch..a.epochs {
        let epoch_start = Instant::now();
        let mut h = a.seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        for i in (1..order.len()).rev() {
            h = h
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            order.swap(i, (h >> 33) as usize % (i + 1));
        }
        let mut sum = 0.0;
        for chunk in order.chunks(a.batch) {
            let s = match a.supervision {
                Supervision::Photometric => {
                    let batch: Vec<Snippet> = chunk.iter().map(|&i| snippets[i].clone()).collect();
                    trainer.train_step(&batch, total)?
                }
                Supervision::Depth => {
                    let batch: Vec<DepthSample> =
                        chunk.iter().map(|&i| samples[i].clone()).collect();
                    if a.metric.is_some() {
                        trainer.train_step_metric(&batch, total)?
                    } else {
                        trainer.train_step_depth(&batch, total)?
                    }
                }
            };
            sum += s.loss;
            let rate = (trainer.step - start_step) as f64 / t0.elapsed().as_secs_f64().max(1e-9);
            bar.set_message(format!(
                "loss {:.4} kept {:.2} {:.2} it/s",
                s.loss, s.kept, rate
            ));
            bar.inc(1);
            // Without a terminal the bar is hidden: a line every 100 steps instead.
            if bar.is_hidden() && trainer.step.is_multiple_of(100) {
                println!(
                    "step {}/{total}: loss {:.4}, {:.2} it/s",
                    trainer.step, s.loss, rate
                );
            }
        }
        state.epoch = epoch + 1;
        state.step = trainer.step;
        state.epoch_losses.push(sum / steps_per_epoch as f64);
        state.seconds += epoch_start.elapsed().as_secs_f64();
        trainer.save(&a.out.join(format!("epoch_{:03}.safetensors", epoch + 1)))?;
        trainer.save(&last)?;
        // The depth network alone with its input size: what `mono_depth` (or, marked
        // metric, `metric_depth`) loads.
        let export = if a.metric.is_some() {
            export_metric_weights
        } else {
            export_depth_weights
        };
        export(
            &trainer.varmap,
            &a.out.join("depth.safetensors"),
            a.width,
            a.height,
            trainer.cfg.min_depth,
            trainer.cfg.max_depth,
        )?;
        std::fs::write(&state_path, serde_json::to_string_pretty(&state)?)?;
        plot_per_epoch(
            &a.out.join("loss.png"),
            "Training loss",
            "loss",
            &state.epoch_losses,
        )?;
        if let Some(p) = &preview {
            let d = trainer.predict_disparity(p)?;
            let (lo, hi) = d
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
                    (l.min(v), h.max(v))
                });
            let mut img = image::RgbImage::new(2 * a.width as u32, a.height as u32);
            for y in 0..a.height {
                for x in 0..a.width {
                    let i = y * a.width + x;
                    img.put_pixel(
                        x as u32,
                        y as u32,
                        image::Rgb([p[3 * i], p[3 * i + 1], p[3 * i + 2]]),
                    );
                    let t = if hi > lo {
                        (d[i] - lo) / (hi - lo)
                    } else {
                        0.0
                    };
                    // Near (high disparity) = warm.
                    let c = [
                        (255.0 * t) as u8,
                        (255.0 * (1.0 - (2.0 * t - 1.0).abs())) as u8,
                        (255.0 * (1.0 - t)) as u8,
                    ];
                    img.put_pixel((a.width + x) as u32, y as u32, image::Rgb(c));
                }
            }
            img.save(a.out.join(format!("val_epoch_{:03}.png", epoch + 1)))?;
        }
        let mut line = format!(
            "epoch {}: mean loss {:.5}",
            epoch + 1,
            state.epoch_losses[epoch]
        );
        if let Some(v) = &val {
            let metric = a.metric.is_some();
            let abs_rel = validate(&trainer, v, a.width, a.height, metric)?;
            state.val_abs_rel.push(abs_rel);
            std::fs::write(&state_path, serde_json::to_string_pretty(&state)?)?;
            let kind = if metric { "metric" } else { "median-scaled" };
            line.push_str(&format!(", validation Abs Rel ({kind}) {abs_rel:.4}"));
            plot_per_epoch(
                &a.out.join("val_abs_rel.png"),
                &format!("Validation Abs Rel ({kind})"),
                "Abs Rel",
                &state.val_abs_rel,
            )?;
        }
        if bar.is_hidden() {
            println!("{line}");
        } else {
            bar.println(line);
        }
    }
    bar.finish_and_clear();
    println!(
        "trained {} steps in {:.0} s; checkpoint {}, depth network {}",
        trainer.step,
        state.seconds,
        last.display(),
        a.out.join("depth.safetensors").display()
    );
    Ok(())
}
