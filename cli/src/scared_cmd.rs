//! `metriscope scared import KEYFRAME_DIR --out BAG`: converts one SCARED keyframe (the
//! real layout, raw or extracted) into a bag: the left eye on `/camera/image_raw`, its
//! calibration on `/camera/camera_info`, the kinematic camera poses on
//! `/kinematics/camera_pose`, and the Z of the scene points on `/ground_truth/depth`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use metriscope_bag::{BagWriter, OfferedQos, TopicId, WriterOptions};
use metriscope_msgs::builtin_interfaces::Time;
use metriscope_msgs::pose_convert;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image, RegionOfInterest};
use metriscope_msgs::std_msgs::Header;
use metriscope_scared::calibration::Calibration;
use metriscope_scared::frames::{self, FrameData};
use metriscope_scared::points::{self, PointSource};
use metriscope_scared::video::{RgbFrame, VideoSource};

use crate::frame_names::CAMERA_FRAME;

#[derive(Debug, clap::Subcommand)]
pub enum ScaredCommand {
    /// Convert one keyframe directory (dataset_N/keyframe_M) into a bag.
    Import(ImportArgs),
}

#[derive(Debug, clap::Args)]
pub struct ImportArgs {
    /// The keyframe directory (holds endoscope_calibration.yaml and data/).
    pub keyframe_dir: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Resize the left eye (intrinsics are scaled; depth is sampled, not interpolated).
    #[arg(long, requires = "height")]
    pub width: Option<u32>,
    #[arg(long, requires = "width")]
    pub height: Option<u32>,
    /// Frame of /kinematics/camera_pose: SCARED poses are relative to the keyframe's left
    /// camera, which plays the robot base here.
    #[arg(long, default_value = "base_link")]
    pub world_frame: String,
}

pub fn run(cmd: &ScaredCommand) -> anyhow::Result<()> {
    match cmd {
        ScaredCommand::Import(a) => import(a),
    }
}

/// The first of `names` under `dir` that exists.
fn first(dir: &Path, names: &[&str]) -> Option<PathBuf> {
    names.iter().map(|n| dir.join(n)).find(|p| p.exists())
}

#[derive(Debug, Default)]
struct Summary {
    frames: u64,
    with_depth: u64,
    skipped: BTreeMap<String, u64>,
}

impl Summary {
    fn skip(&mut self, why: &str, detail: String) {
        log::warn!("{detail}");
        *self.skipped.entry(why.to_owned()).or_default() += 1;
    }
}

struct Writer {
    bag: BagWriter,
    image: TopicId,
    info: TopicId,
    pose: TopicId,
    depth: TopicId,
    k: [f64; 9],
    d: Vec<f64>,
    src: (usize, usize),
    dst: (usize, usize),
    world: String,
}

impl Writer {
    fn header(stamp_ns: i64) -> Header {
        Header {
            stamp: Time::from_nanos(stamp_ns),
            frame_id: CAMERA_FRAME.into(),
        }
    }

    fn scaled_k(&self) -> [f64; 9] {
        let sx = self.dst.0 as f64 / self.src.0 as f64;
        let sy = self.dst.1 as f64 / self.src.1 as f64;
        let k = &self.k;
        // Pixel centres at integers: a centre x maps to (x + 0.5)·s − 0.5.
        [
            k[0] * sx,
            k[1] * sx,
            (k[2] + 0.5) * sx - 0.5,
            0.0,
            k[4] * sy,
            (k[5] + 0.5) * sy - 0.5,
            0.0,
            0.0,
            1.0,
        ]
    }

    fn write_frame(&mut self, f: &RgbFrame, meta: &FrameData) -> anyhow::Result<()> {
        if (f.width, f.height) != self.src {
            bail!(
                "frame {} is {}x{}, the calibration image size is {}x{}",
                f.index,
                f.width,
                f.height,
                self.src.0,
                self.src.1
            );
        }
        let t = meta.stamp_ns as u64;
        let (w, h) = self.dst;
        let rgb = if self.dst == self.src {
            f.rgb.clone()
        } else {
            let img = image::RgbImage::from_raw(f.width as u32, f.height as u32, f.rgb.clone())
                .context("frame buffer size")?;
            image::imageops::resize(
                &img,
                w as u32,
                h as u32,
                image::imageops::FilterType::Triangle,
            )
            .into_raw()
        };
        let header = Self::header(meta.stamp_ns);
        let image = Image {
            header: header.clone(),
            height: h as u32,
            width: w as u32,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 3 * w as u32,
            data: rgb,
        };
        self.bag
            .write_raw(self.image, t, t, &metriscope_msgs::to_cdr(&image)?)?;
        let k = self.scaled_k();
        let info = CameraInfo {
            header,
            height: h as u32,
            width: w as u32,
            distortion_model: "plumb_bob".into(),
            d: self.d.clone(),
            k,
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                k[0], 0.0, k[2], 0.0, 0.0, k[4], k[5], 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 0,
            binning_y: 0,
            roi: RegionOfInterest::default(),
        };
        self.bag
            .write_raw(self.info, t, t, &metriscope_msgs::to_cdr(&info)?)?;
        let pose = pose_convert::pose_stamped(
            Header {
                stamp: Time::from_nanos(meta.stamp_ns),
                frame_id: self.world.clone(),
            },
            &meta.camera_in_keyframe,
        );
        self.bag
            .write_raw(self.pose, t, t, &metriscope_msgs::to_cdr(&pose)?)?;
        Ok(())
    }

    fn write_depth(&mut self, d: &points::DepthFrame, meta: &FrameData) -> anyhow::Result<()> {
        if (d.width, d.height) != self.src {
            bail!(
                "scene points {} are {}x{} per eye, the images {}x{}",
                d.index,
                d.width,
                d.height,
                self.src.0,
                self.src.1
            );
        }
        let (w, h) = self.dst;
        let mut data = Vec::with_capacity(w * h * 4);
        for v in 0..h {
            // Nearest source pixel of each target pixel centre: GT values are not blended.
            let sv = (((v as f64 + 0.5) * d.height as f64 / h as f64) as usize).min(d.height - 1);
            for u in 0..w {
                let su = (((u as f64 + 0.5) * d.width as f64 / w as f64) as usize).min(d.width - 1);
                let mm = d.z_mm[sv * d.width + su];
                let m = if mm.is_finite() {
                    mm / 1000.0
                } else {
                    f32::NAN
                };
                data.extend_from_slice(&m.to_le_bytes());
            }
        }
        let img = Image {
            header: Self::header(meta.stamp_ns),
            height: h as u32,
            width: w as u32,
            encoding: "32FC1".into(),
            is_bigendian: 0,
            step: 4 * w as u32,
            data,
        };
        let t = meta.stamp_ns as u64;
        self.bag
            .write_raw(self.depth, t, t, &metriscope_msgs::to_cdr(&img)?)?;
        Ok(())
    }
}

pub fn import(a: &ImportArgs) -> anyhow::Result<()> {
    let dir = &a.keyframe_dir;
    if !dir.is_dir() {
        bail!(
            "{} is not a directory (expected dataset_N/keyframe_M)",
            dir.display()
        );
    }
    let data = dir.join("data");
    let frame_data = first(&data, &["frame_data.tar.gz", "frame_data"])
        .or_else(|| first(dir, &["frame_data"]))
        .with_context(|| {
            format!(
                "{}: no data/frame_data.tar.gz or frame_data/ folder",
                dir.display()
            )
        })?;
    let video_path = first(&data, &["rgb.mp4", "left", "left_rgb"])
        .or_else(|| first(dir, &["left"]))
        .with_context(|| format!("{}: no data/rgb.mp4 or left/ PNG folder", dir.display()))?;
    let points_path = first(&data, &["scene_points.tar.gz", "scene_points"])
        .or_else(|| first(dir, &["scene_points"]));
    let (metas, bad) = frames::read_all(&frame_data)?;
    if metas.is_empty() {
        bail!(
            "{}: no readable frame_data JSON ({} malformed)",
            frame_data.display(),
            bad.len()
        );
    }
    let mut summary = Summary::default();
    for b in &bad {
        summary.skip("malformed JSON", format!("skipping: {b}"));
    }
    // Calibration: the YAML, else the first frame's KL/DL.
    let calib_path = dir.join("endoscope_calibration.yaml");
    let (k, d) = if calib_path.is_file() {
        let c = Calibration::from_file(&calib_path)?;
        (c.k_left, c.d_left)
    } else {
        let m = metas.values().next().context("no frames")?;
        match (&m.k_left, &m.d_left) {
            (Some(k), d) => {
                log::warn!(
                    "{}: no endoscope_calibration.yaml; using KL/DL of frame {}",
                    dir.display(),
                    m.index
                );
                (*k, d.clone().unwrap_or_else(|| vec![0.0; 5]))
            }
            _ => bail!(
                "{}: no endoscope_calibration.yaml and no KL in the frame JSON",
                dir.display()
            ),
        }
    };
    let mut video = if video_path.is_dir() {
        VideoSource::pngs(&video_path)?
    } else {
        VideoSource::ffmpeg(&video_path)?
    };
    // The first frame fixes the eye size.
    let Some(first_frame) = video.next_frame()? else {
        bail!("{}: the video has no frames", video_path.display());
    };
    let src = (first_frame.width, first_frame.height);
    let dst = match (a.width, a.height) {
        (Some(w), Some(h)) if w > 0 && h > 0 => (w as usize, h as usize),
        (Some(_), Some(_)) => bail!("--width and --height must be positive"),
        _ => src,
    };
    let mut bag = BagWriter::with_options(&a.out, WriterOptions::default())?;
    let image = bag.add_topic_of::<Image>("/camera/image_raw", &[OfferedQos::SENSOR_DATA])?;
    let info = bag.add_topic_of::<CameraInfo>("/camera/camera_info", &[OfferedQos::SENSOR_DATA])?;
    let pose = bag.add_topic_of::<metriscope_msgs::geometry_msgs::PoseStamped>(
        "/kinematics/camera_pose",
        &[OfferedQos::DEFAULT],
    )?;
    let depth = bag.add_topic_of::<Image>("/ground_truth/depth", &[OfferedQos::SENSOR_DATA])?;
    let mut w = Writer {
        bag,
        image,
        info,
        pose,
        depth,
        k,
        d,
        src,
        dst,
        world: a.world_frame.clone(),
    };

    let progress = indicatif::ProgressBar::new(metas.len() as u64);
    progress.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} frames [{elapsed_precise}, eta {eta}]",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut pending = Some(first_frame);
    // Writes video frames up to and including `upto` (all when None).
    let mut advance =
        |w: &mut Writer, summary: &mut Summary, upto: Option<usize>| -> anyhow::Result<bool> {
            loop {
                let frame = match pending.take() {
                    Some(f) => f,
                    None => match video.next_frame()? {
                        Some(f) => f,
                        None => return Ok(false),
                    },
                };
                if upto.is_some_and(|u| frame.index > u) {
                    pending = Some(frame);
                    return Ok(true);
                }
                match metas.get(&frame.index) {
                    Some(m) => {
                        w.write_frame(&frame, m)?;
                        summary.frames += 1;
                    }
                    None => summary.skip(
                        "no JSON",
                        format!("frame {}: no frame_data JSON; skipped", frame.index),
                    ),
                }
                progress.inc(1);
                if upto == Some(frame.index) {
                    return Ok(true);
                }
            }
        };
    let mut failure: Option<anyhow::Error> = None;
    if let Some(pp) = &points_path {
        let mut source = PointSource::open(pp)?;
        let mut last_depth: Option<usize> = None;
        source.for_each(|item| {
            let (name, index, bytes) = match item {
                Ok(m) => m,
                Err(e) => {
                    summary.skip("unreadable TIFF", format!("skipping: {e}"));
                    return true;
                }
            };
            if last_depth.is_some_and(|l| index <= l) {
                summary.skip(
                    "TIFF out of order",
                    format!(
                        "{name}: comes after frame {}; skipped",
                        last_depth.unwrap_or(0)
                    ),
                );
                return true;
            }
            match advance(&mut w, &mut summary, Some(index)) {
                Ok(true) => {}
                Ok(false) => {
                    summary.skip(
                        "TIFF without video frame",
                        format!("{name}: the video ended before frame {index}; skipped"),
                    );
                    return true;
                }
                Err(e) => {
                    failure = Some(e);
                    return false;
                }
            }
            last_depth = Some(index);
            let Some(meta) = metas.get(&index) else {
                return true;
            };
            match points::decode(&name, index, &bytes, Some(src.1)) {
                Ok(d) => match w.write_depth(&d, meta) {
                    Ok(()) => summary.with_depth += 1,
                    Err(e) => summary.skip("TIFF size mismatch", format!("{e:#}; skipped")),
                },
                Err(e) => summary.skip("malformed TIFF", format!("{e}; skipped")),
            }
            true
        })?;
    } else {
        log::warn!(
            "{}: no scene_points: the bag has no /ground_truth/depth",
            dir.display()
        );
    }
    if let Some(e) = failure {
        return Err(e);
    }
    advance(&mut w, &mut summary, None)?;
    progress.finish_and_clear();
    let n = w.bag.finish()?;
    println!(
        "{}: {n} messages; {} frames ({} with GT depth) at {}x{} from {}",
        a.out.display(),
        summary.frames,
        summary.with_depth,
        dst.0,
        dst.1,
        dir.display()
    );
    let skipped: u64 = summary.skipped.values().sum();
    if skipped > 0 {
        println!("skipped {skipped}:");
        for (why, count) in &summary.skipped {
            println!("  {why}: {count}");
        }
    }
    Ok(())
}
