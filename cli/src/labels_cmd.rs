//! `metriscope labels ensemble`: the metric student's labels (the paper's section II.C),
//! built offline from recorded bags with the shipped cores in-process — relative depth,
//! the RGB-D tracker, DDSO with the centred window and its time-offset search, and (the
//! default, as `ddso_scale` ships) the kinematic stereo chain at that offset — as
//! `D_ensem = r̃ · D_unsup` per frame whose scale is valid. One bag out per bag in, with
//! the images, their camera_info, `/depth/ensemble` (32FC1 metres, the image's header) and
//! `/scale` (every frame's scale as `ddso_scale` publishes it from the same source).
//! Label building reads images, camera_info and the kinematics
//! only; the report afterwards scores the labels against `/ground_truth/depth` where the
//! bag has it, which the student can hardly beat.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use ddso_scale::{OffsetOutcome, StampedPose};
use kinematics::{Config as KinConfig, Kinematics, RobotModel};
use metric_depth::ensemble::{ChainFrame, ChainResult, Ensemble, EnsembleConfig, LabelScale};
use metriscope_bag::{BagReader, BagWriter, OfferedQos};
use metriscope_depthnet::inference::DepthEstimator;
use metriscope_eval::depth::{DepthErrors, DepthMap, evaluate_frame, mean};
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::image_convert::{depth_mm, float_image, rgb8};
use metriscope_msgs::metriscope_msgs::ScaleEstimate;
use metriscope_msgs::pose_convert;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image, JointState};
use metriscope_msgs::std_msgs::Header;
use rgbd_tracker::Camera;
use serde::Serialize;

#[derive(Debug, clap::Subcommand)]
pub enum LabelsCommand {
    /// DDSO ensemble labels for the metric student: relative depth × the kinematic scale
    /// of each frame whose scale is valid, one bag out per bag in.
    Ensemble(EnsembleArgs),
}

#[derive(Debug, clap::Args)]
pub struct EnsembleArgs {
    /// Bags with images, camera_info and the kinematics (`--pose-topic`, else
    /// `--joint-topic` through the URDF).
    #[arg(long, num_args = 1.., required = true)]
    pub bags: Vec<PathBuf>,
    /// Output directory: one label bag per input (same file name), and labels.json.
    #[arg(long)]
    pub out: PathBuf,
    /// The relative depth network (mono_depth's weights).
    #[arg(long, default_value = "weights/mono_depth_sim.safetensors")]
    pub weights: PathBuf,
    #[arg(long, default_value = "/camera/image_raw")]
    pub image_topic: String,
    #[arg(long, default_value = "/camera/camera_info")]
    pub info_topic: String,
    /// Kinematic camera poses (PoseStamped, metres), used when the bag has them.
    #[arg(long, default_value = "/kinematics/camera_pose")]
    pub pose_topic: String,
    /// Otherwise joint states, turned into camera poses by the kinematics node's core.
    #[arg(long, default_value = "/joint_states")]
    pub joint_topic: String,
    /// The robot description for `--joint-topic` (default: the shipped URDF).
    #[arg(long)]
    pub urdf: Option<PathBuf>,
    /// A known kinematics-to-video offset (s, added to image stamps) instead of the search.
    #[arg(long, allow_negative_numbers = true)]
    pub time_offset: Option<f64>,
    /// Only for the report: the reference depth the labels are scored against, if present.
    #[arg(long, default_value = "/ground_truth/depth")]
    pub eval_depth_topic: String,
    /// Where the scale comes from, as `ddso_scale`'s `scale_source`: kinematic_stereo
    /// (shipped) or ddso (the tracked translations against the kinematic ones).
    #[arg(long, value_enum, default_value_t = ScaleSourceArg::KinematicStereo)]
    pub scale_source: ScaleSourceArg,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ScaleSourceArg {
    #[value(name = "kinematic_stereo")]
    KinematicStereo,
    #[value(name = "ddso")]
    Ddso,
}

pub fn run(cmd: &LabelsCommand) -> anyhow::Result<()> {
    match cmd {
        LabelsCommand::Ensemble(a) => ensemble(a),
    }
}

/// One bag's numbers in labels.json.
#[derive(Debug, Serialize)]
struct BagReport {
    input: PathBuf,
    output: PathBuf,
    frames: usize,
    labelled: usize,
    /// `ddso` or `kinematic_stereo`.
    scale_source: &'static str,
    tracking_failures: usize,
    /// Found by the search (ms, kinematics − video), or the one given.
    time_offset_ms: Option<f64>,
    kinematics: String,
    /// Against the bag's reference depth, where it has one (labelled frames, no median
    /// scaling: the labels are metric).
    quality: Option<Quality>,
}

#[derive(Debug, Serialize)]
struct Quality {
    frames: usize,
    errors: DepthErrors,
    /// Per labelled frame: its scale / the true one − 1, where the true one is
    /// median(reference) / median(relative); the median of |·| and the mean.
    scale_error_median_abs: f64,
    scale_error_mean: f64,
}

fn resolve(path: &Path) -> PathBuf {
    if path.is_relative() && !path.exists() {
        let root = std::env::var_os("METRISCOPE_ROOT")
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".."));
        root.join(path)
    } else {
        path.to_path_buf()
    }
}

fn ensemble(a: &EnsembleArgs) -> anyhow::Result<()> {
    if let Some(t) = a.time_offset
        && !(t.is_finite() && t.abs() <= 1.0)
    {
        bail!("--time-offset {t} s is not a plausible offset (|·| ≤ 1 s)");
    }
    let weights = resolve(&a.weights);
    let net = DepthEstimator::load(&weights, None)
        .with_context(|| format!("--weights {}", weights.display()))?;
    if net.metric {
        bail!(
            "--weights {}: a metric student's weights; labels need the relative network",
            weights.display()
        );
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut reports = Vec::new();
    let mut names = std::collections::HashSet::new();
    for bag in &a.bags {
        let name = bag
            .file_name()
            .with_context(|| format!("{}: not a file", bag.display()))?;
        if !names.insert(name.to_owned()) {
            bail!("two input bags are named {}", name.to_string_lossy());
        }
        let output = a.out.join(name);
        let t0 = std::time::Instant::now();
        let (result, kinematics) =
            build(bag, a, &net).with_context(|| format!("{}: building labels", bag.display()))?;
        write_labels(bag, &output, a, &result)
            .with_context(|| format!("writing {}", output.display()))?;
        let quality = score(bag, a, &result)
            .with_context(|| format!("{}: scoring the labels", bag.display()))?;
        let time_offset_ms = match (a.time_offset, &result.offset) {
            (Some(t), _) => Some(t * 1e3),
            (None, Some(OffsetOutcome::Found { offset_ns, .. })) => Some(*offset_ns as f64 / 1e6),
            _ => None,
        };
        let r = BagReport {
            input: bag.clone(),
            output,
            frames: result.frames.len(),
            labelled: result.labelled(),
            scale_source: result.scale_source,
            tracking_failures: result.tracking_failures,
            time_offset_ms,
            kinematics,
            quality,
        };
        print_report(&r, t0.elapsed().as_secs_f64());
        reports.push(r);
    }
    let json = a.out.join("labels.json");
    std::fs::write(&json, serde_json::to_string_pretty(&reports)?)
        .with_context(|| format!("writing {}", json.display()))?;
    let (frames, labelled) = reports
        .iter()
        .fold((0, 0), |(f, l), r| (f + r.frames, l + r.labelled));
    println!(
        "{labelled} of {frames} frames labelled in {} bags; report {}",
        reports.len(),
        json.display()
    );
    if labelled == 0 {
        bail!("no frame got a valid scale: no labels");
    }
    Ok(())
}

fn print_report(r: &BagReport, seconds: f64) {
    let offset = r
        .time_offset_ms
        .map_or("none".to_owned(), |t| format!("{t:.1} ms"));
    let mut line = format!(
        "{}: {} of {} frames labelled by the {} scale ({} not: warm-up, still scope, no \
         parallax yet or low confidence), tracking failures {}, time offset {offset}, \
         kinematics from {}, {seconds:.0} s",
        r.input.display(),
        r.labelled,
        r.frames,
        r.scale_source,
        r.frames - r.labelled,
        r.tracking_failures,
        r.kinematics
    );
    if let Some(q) = &r.quality {
        line.push_str(&format!(
            "\n  labels against the reference depth ({} frames, metric): Abs Rel {:.4}, \
             RMSE {:.2} mm, δ<1.25 {:.3}; scale error median |·| {:.2} %, mean {:+.2} %",
            q.frames,
            q.errors.abs_rel,
            q.errors.rmse,
            q.errors.a1,
            100.0 * q.scale_error_median_abs,
            100.0 * q.scale_error_mean
        ));
    }
    println!("{line}");
}

/// The camera of the bag's images: the first camera_info (its size must be the images').
fn camera_of(bag: &Path, a: &EnsembleArgs) -> anyhow::Result<Camera> {
    for m in BagReader::open(bag)? {
        let m = m?;
        if m.topic.name == a.info_topic {
            let ci: CameraInfo = m.decode().context(a.info_topic.clone())?;
            if ci.k[0] <= 0.0 {
                bail!("{} is uncalibrated (K[0] = 0)", a.info_topic);
            }
            return Camera::from_camera_info(
                ci.width,
                ci.height,
                &ci.k,
                &ci.d,
                &ci.distortion_model,
            )
            .with_context(|| a.info_topic.clone());
        }
    }
    bail!("no camera_info on {}", a.info_topic)
}

/// Runs the chain over one bag; returns it and where the kinematics came from.
fn build(
    bag: &Path,
    a: &EnsembleArgs,
    net: &DepthEstimator,
) -> anyhow::Result<(ChainResult, String)> {
    let cam = camera_of(bag, a)?;
    let mut cfg = EnsembleConfig {
        scale: match a.scale_source {
            ScaleSourceArg::KinematicStereo => LabelScale::KinematicStereo(Box::default()),
            ScaleSourceArg::Ddso => LabelScale::Ddso,
        },
        ..EnsembleConfig::default()
    };
    if let Some(t) = a.time_offset {
        cfg.offset.enabled = false;
        cfg.ddso.time_offset_ns = (t * 1e9).round() as i64;
    }
    let mut chain = Ensemble::new(net, &cfg)?;
    let urdf = a.urdf.clone().unwrap_or_else(kinematics::default_urdf_path);
    let mut kin: Option<Kinematics> = None;
    let mut poses = Vec::new();
    let mut from_joints = Vec::new();
    let (mut skipped, mut bad_joints) = (0usize, 0usize);
    for m in BagReader::open(bag)? {
        let m = m?;
        let topic = m.topic.name.as_str();
        if topic == a.pose_topic {
            let p: PoseStamped = m.decode().context(a.pose_topic.clone())?;
            let pose = pose_convert::isometry(&p.pose).context(a.pose_topic.clone())?;
            poses.push(StampedPose {
                stamp_ns: p.header.stamp.to_nanos(),
                pose,
            });
        } else if topic == a.joint_topic && poses.is_empty() {
            let j: JointState = m.decode().context(a.joint_topic.clone())?;
            if kin.is_none() {
                let model = RobotModel::from_urdf_file(&urdf)
                    .with_context(|| format!("--urdf {}", urdf.display()))?;
                kin = Some(Kinematics::new(model, KinConfig::default())?);
            }
            let Some(k) = kin.as_mut() else { continue };
            let stamp = j.header.stamp.to_nanos();
            match k.update(stamp, &j.name, &j.position) {
                Ok(u) => from_joints.push(StampedPose {
                    stamp_ns: stamp,
                    pose: u.camera_pose,
                }),
                Err(e) => {
                    bad_joints += 1;
                    if bad_joints <= 3 {
                        log::warn!("{}: joint state at {stamp} ns refused: {e}", a.joint_topic);
                    }
                }
            }
        } else if topic == a.image_topic {
            let img: Image = m.decode().context(a.image_topic.clone())?;
            let stamp = img.header.stamp.to_nanos();
            let frame = rgb8(&img).map_err(anyhow::Error::from).and_then(|rgb| {
                if (img.width, img.height) != (cam.width, cam.height) {
                    bail!(
                        "image is {}x{}, camera_info {}x{}",
                        img.width,
                        img.height,
                        cam.width,
                        cam.height
                    );
                }
                Ok(chain.push_frame(stamp, &cam, &rgb)?)
            });
            if let Err(e) = frame {
                skipped += 1;
                if skipped <= 3 {
                    log::warn!("{}: frame at {stamp} ns skipped: {e:#}", a.image_topic);
                }
            }
        }
    }
    if skipped > 0 {
        log::warn!("{skipped} frames skipped");
    }
    let source = if !poses.is_empty() {
        a.pose_topic.clone()
    } else if !from_joints.is_empty() {
        poses = from_joints;
        format!("{} ({} refused)", a.joint_topic, bad_joints)
    } else {
        bail!(
            "no kinematics: neither {} nor {} has a usable message",
            a.pose_topic,
            a.joint_topic
        );
    };
    for p in poses {
        chain.push_kinematics(p);
    }
    Ok((chain.finish()?, source))
}

/// The label bag: images and camera_info as recorded, `/depth/ensemble` and `/scale`
/// with each image's log time.
fn write_labels(
    bag: &Path,
    output: &Path,
    a: &EnsembleArgs,
    r: &ChainResult,
) -> anyhow::Result<()> {
    let mut w = BagWriter::create(output)?;
    for m in BagReader::open(bag)? {
        let m = m?;
        if m.topic.name == a.info_topic {
            let ci: CameraInfo = m.decode()?;
            w.write(
                "/camera/camera_info",
                m.log_time,
                &ci,
                OfferedQos::SENSOR_DATA,
            )?;
        } else if m.topic.name == a.image_topic {
            let img: Image = m.decode()?;
            let stamp = img.header.stamp.to_nanos();
            let Ok(i) = r.frames.binary_search_by_key(&stamp, |f| f.stamp_ns) else {
                continue;
            };
            let f = &r.frames[i];
            w.write(
                "/camera/image_raw",
                m.log_time,
                &img,
                OfferedQos::SENSOR_DATA,
            )?;
            if let Some(msg) = scale_message(f, &img.header) {
                w.write("/scale", m.log_time, &msg, OfferedQos::DEFAULT)?;
            }
            if let Some(label) = f.label() {
                w.write(
                    "/depth/ensemble",
                    m.log_time,
                    &float_image(img.header.clone(), img.width, img.height, &label),
                    OfferedQos::SENSOR_DATA,
                )?;
            }
        }
    }
    w.finish()?;
    Ok(())
}

/// The frame's `/scale` as `ddso_scale` publishes it from the same source, if it has one:
/// the stereo chain's result where the chain ran (it gives every frame one), else DDSO's.
fn scale_message(f: &ChainFrame, image: &Header) -> Option<ScaleEstimate> {
    let header = Header::new(f.stamp_ns, image.frame_id.as_str());
    if let Some(s) = f.stereo {
        return Some(ScaleEstimate {
            header,
            raw_ratio: s.stereo_scale(),
            scale: s.scale.unwrap_or(f64::NAN),
            window: s.window(),
            confidence: s.confidence(),
            valid: s.scale.is_some(),
        });
    }
    f.estimate.map(|e| ScaleEstimate {
        header,
        raw_ratio: e.raw_ratio,
        scale: e.scale,
        window: e.window,
        confidence: e.confidence,
        valid: e.valid,
    })
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The labels against the bag's reference depth, if it has one.
fn score(bag: &Path, a: &EnsembleArgs, r: &ChainResult) -> anyhow::Result<Option<Quality>> {
    let mut frames = Vec::new();
    let mut scale_errors = Vec::new();
    for m in BagReader::open(bag)? {
        let m = m?;
        if m.topic.name != a.eval_depth_topic {
            continue;
        }
        let d: Image = m.decode()?;
        let stamp = d.header.stamp.to_nanos();
        let Ok(i) = r.frames.binary_search_by_key(&stamp, |f| f.stamp_ns) else {
            continue;
        };
        let f = &r.frames[i];
        let (Some(scale), Some(label)) = (f.scale(), f.label()) else {
            continue;
        };
        let gt = DepthMap {
            width: d.width as usize,
            height: d.height as usize,
            mm: depth_mm(&d)?,
        };
        if gt.mm.len() != label.len() {
            bail!(
                "{} is {}x{}, the images another size",
                a.eval_depth_topic,
                d.width,
                d.height
            );
        }
        let pred = DepthMap {
            width: gt.width,
            height: gt.height,
            mm: label.iter().map(|&v| f64::from(v) * 1e3).collect(),
        };
        if let Ok(e) = evaluate_frame(&pred, &gt, false, stamp) {
            frames.push(e);
        }
        let (mut g, mut p): (Vec<f64>, Vec<f64>) = gt
            .mm
            .iter()
            .zip(&f.relative)
            .filter(|(g, p)| g.is_finite() && **g > 0.0 && p.is_finite() && **p > 0.0)
            .map(|(&g, &p)| (g / 1e3, f64::from(p)))
            .unzip();
        if !g.is_empty() {
            scale_errors.push(scale / (median(&mut g) / median(&mut p)) - 1.0);
        }
    }
    if frames.is_empty() {
        return Ok(None);
    }
    let n = scale_errors.len().max(1) as f64;
    let mean_err = scale_errors.iter().sum::<f64>() / n;
    let mut abs: Vec<f64> = scale_errors.iter().map(|e| e.abs()).collect();
    Ok(Some(Quality {
        frames: frames.len(),
        errors: mean(&frames),
        scale_error_median_abs: if abs.is_empty() {
            f64::NAN
        } else {
            median(&mut abs)
        },
        scale_error_mean: mean_err,
    }))
}
