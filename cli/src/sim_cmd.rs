//! `metriscope sim`: renders a simulated sequence into a bag (+ the true surface as PLY).

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use kinematics::{Config as KinConfig, Kinematics, RobotModel};
use metriscope_bag::{BagWriter, OfferedQos};
use metriscope_msgs::builtin_interfaces::Time;
use metriscope_msgs::geometry_msgs::TransformStamped;
use metriscope_msgs::pose_convert;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image, JointState, RegionOfInterest};
use metriscope_msgs::std_msgs::Header;
use metriscope_msgs::std_msgs::String as StringMsg;
use metriscope_msgs::tf2_msgs::TFMessage;
use metriscope_sim::{JOINTS, KinematicErrorModel, Scenario, SimConfig, Simulation, Style};

use crate::frame_names::{BASE_FRAME, CAMERA_FRAME};

/// Options of `metriscope sim`.
#[derive(Debug, clap::Args)]
pub struct SimArgs {
    /// Scene: abdomen, folds, cavity or wall.
    #[arg(long, default_value = "abdomen")]
    pub scenario: Scenario,
    /// Appearance family: mottled (the shipped bags'), glossy (wet red mucosa, cellular
    /// texture, strong highlights) or fatty (pale lobules, rough diffuse, sub-surface
    /// light). Glossy and fatty add their sensor noise at the native 1280×1024 and
    /// average it down; mottled adds it at the output size.
    #[arg(long, default_value = "mottled")]
    pub style: Style,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 100)]
    pub frames: usize,
    #[arg(long, default_value_t = 320)]
    pub width: u32,
    #[arg(long, default_value_t = 256)]
    pub height: u32,
    /// Frames per second of the video.
    #[arg(long, default_value_t = 25.0)]
    pub fps: f64,
    /// Output bag (`.mcap` file or rosbag2 directory). The surface goes beside it as
    /// `<name>.surface.ply`.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write frame 0 (image | depth) as a PNG.
    #[arg(long)]
    pub preview: Option<PathBuf>,
    /// Kinematic error model: realistic (a real arm's jitter, drift, hand-eye error,
    /// 0–50 ms latency, dropped and repeated samples; each drawn per seed from its range),
    /// encoder (encoder noise and 10 ms latency only) or none.
    #[arg(long, default_value = "realistic", value_parser = KinematicErrorModel::named)]
    pub kinematic_error: KinematicErrorModel,
    /// Fix every kinematic error range at this fraction into it (0 = low end, 1 = high
    /// end) instead of drawing per seed: one point of the range, for sweeps.
    #[arg(long, value_parser = unit_fraction)]
    pub kinematic_error_level: Option<f64>,
    /// Also write `/kinematics/camera_pose`, as the `kinematics` node computes it from each
    /// `/joint_states` (with their errors): a bag that photometric training with known
    /// poses (`metriscope train depth --pose-topic`) can read on its own.
    #[arg(long)]
    pub kinematic_pose: bool,
    /// zstd level of the bag's chunks (19 for the shipped bags: smallest, slower).
    #[arg(long, default_value_t = 3)]
    pub compression_level: u32,
}

/// Ground-truth depth is rounded to multiples of 2^-16 m (15 µm, far below any error we
/// report): the low mantissa bits become zero and the depth stream compresses ~9×.
pub const DEPTH_QUANTUM_M: f32 = 1.0 / 65536.0;

/// The PLY path beside a bag.
pub fn surface_path(bag: &Path) -> PathBuf {
    let stem = bag
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "sim".into());
    bag.with_file_name(format!("{stem}.surface.ply"))
}

fn unit_fraction(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(f) if (0.0..=1.0).contains(&f) => Ok(f),
        _ => Err(format!("`{s}` is not a number in [0, 1]")),
    }
}

pub fn run(args: &SimArgs) -> anyhow::Result<()> {
    let kinematic_error = match args.kinematic_error_level {
        Some(f) => args.kinematic_error.at_level(f),
        None => args.kinematic_error,
    };
    let cfg = SimConfig {
        kinematic_error,
        style: args.style,
        scenario: args.scenario,
        seed: args.seed,
        frames: args.frames,
        width: args.width,
        height: args.height,
        fps: args.fps,
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(cfg.clone())?;
    let cam = *sim.camera();
    let mut w = BagWriter::with_options(
        &args.out,
        metriscope_bag::WriterOptions {
            zstd_level: args.compression_level,
            ..Default::default()
        },
    )?;
    let ply = surface_path(&args.out);
    // Vertices and faces only: the surface is the ground truth; its normals follow from it.
    metriscope_sim::ply::write(&ply, &sim.mesh().vertices, None, &sim.mesh().triangles)
        .context("writing the surface PLY")?;

    // Static transforms of the arm, as the kinematics node would publish them.
    let model = RobotModel::from_urdf_file(kinematics::default_urdf_path())?;
    let mut kin = Kinematics::new(model, KinConfig::default())?;
    let start = Time::from_nanos(cfg.start_ns);
    let statics = TFMessage {
        transforms: kin
            .fixed_transforms()
            .iter()
            .map(|t| TransformStamped {
                header: Header {
                    stamp: start,
                    frame_id: t.parent.clone(),
                },
                child_frame_id: t.child.clone(),
                transform: pose_convert::transform(&t.transform),
            })
            .collect(),
    };
    let t0 = cfg.start_ns as u64;
    w.write("/tf_static", t0, &statics, OfferedQos::latched(1))?;
    // What is wrong with /joint_states (ground truth, so that tests can check against it).
    w.write(
        "/ground_truth/kinematic_error",
        t0,
        &StringMsg {
            data: sim.kinematic_error.to_yaml(),
        },
        OfferedQos::latched(1),
    )?;
    let info = CameraInfo {
        header: Header {
            stamp: start,
            frame_id: CAMERA_FRAME.into(),
        },
        height: cam.height,
        width: cam.width,
        distortion_model: cam.camera_info_distortion().0.into(),
        d: cam.camera_info_distortion().1,
        k: cam.k(),
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    };

    // Joint states arrive 2 ms after their stamp; frames 4 ms after theirs. Messages are
    // written in log-time order, as a recorder would.
    const JOINT_TRANSPORT_NS: i64 = 2_000_000;
    const FRAME_TRANSPORT_NS: i64 = 4_000_000;
    let joints = sim.joint_samples();
    let mut next_joint = 0;
    let (wd, hd) = (cam.width as usize, cam.height as usize);
    let t_render = std::time::Instant::now();
    for i in 0..cfg.frames {
        let f = sim.render(i);
        let frame_log = f.stamp_ns + FRAME_TRANSPORT_NS;
        while next_joint < joints.len()
            && joints[next_joint].stamp_ns + JOINT_TRANSPORT_NS <= frame_log
        {
            let j = &joints[next_joint];
            let msg = JointState {
                header: Header::new(j.stamp_ns, ""),
                name: JOINTS.iter().map(|s| s.to_string()).collect(),
                position: j.positions.to_vec(),
                velocity: vec![],
                effort: vec![],
            };
            w.write(
                "/joint_states",
                (j.stamp_ns + JOINT_TRANSPORT_NS) as u64,
                &msg,
                OfferedQos::SENSOR_DATA,
            )?;
            if args.kinematic_pose {
                // A sample the node would refuse (a repeated stamp) gets no pose, as there.
                if let Ok(u) = kin.update(j.stamp_ns, &msg.name, &msg.position) {
                    w.write(
                        "/kinematics/camera_pose",
                        (j.stamp_ns + JOINT_TRANSPORT_NS) as u64,
                        &pose_convert::pose_stamped(
                            Header {
                                stamp: msg.header.stamp,
                                frame_id: kin.config().base_frame.clone(),
                            },
                            &u.camera_pose,
                        ),
                        OfferedQos::DEFAULT,
                    )?;
                }
            }
            next_joint += 1;
        }
        let stamp = Time::from_nanos(f.stamp_ns);
        let header = Header {
            stamp,
            frame_id: CAMERA_FRAME.into(),
        };
        let log = frame_log as u64;
        w.write(
            "/camera/image_raw",
            log,
            &Image {
                header: header.clone(),
                height: cam.height,
                width: cam.width,
                encoding: "rgb8".into(),
                is_bigendian: 0,
                step: cam.width * 3,
                data: f.rgb.clone(),
            },
            OfferedQos::SENSOR_DATA,
        )?;
        let mut ci = info.clone();
        ci.header = header.clone();
        w.write("/camera/camera_info", log, &ci, OfferedQos::SENSOR_DATA)?;
        let mut depth_bytes = Vec::with_capacity(wd * hd * 4);
        for d in &f.depth {
            let q = (d / DEPTH_QUANTUM_M).round() * DEPTH_QUANTUM_M;
            depth_bytes.extend_from_slice(&q.to_le_bytes());
        }
        w.write(
            "/ground_truth/depth",
            log,
            &Image {
                header: header.clone(),
                height: cam.height,
                width: cam.width,
                encoding: "32FC1".into(),
                is_bigendian: 0,
                step: cam.width * 4,
                data: depth_bytes,
            },
            OfferedQos::SENSOR_DATA,
        )?;
        w.write(
            "/ground_truth/camera_pose",
            log,
            &pose_convert::pose_stamped(
                Header {
                    stamp,
                    frame_id: BASE_FRAME.into(),
                },
                &f.camera_pose,
            ),
            OfferedQos::DEFAULT,
        )?;
        if i == 0
            && let Some(p) = &args.preview
        {
            write_preview(p, &f.rgb, &f.depth, wd, hd)?;
        }
        if (i + 1) % 50 == 0 || i + 1 == cfg.frames {
            eprintln!("rendered {}/{} frames", i + 1, cfg.frames);
        }
    }
    let render_s = t_render.elapsed().as_secs_f64();
    let n = w.finish()?;
    println!(
        "{}: {n} messages, {} frames {}x{} ({} s of video, {:.1} frames/s incl. writing); surface {}",
        args.out.display(),
        cfg.frames,
        cam.width,
        cam.height,
        cfg.frames as f64 / cfg.fps,
        cfg.frames as f64 / render_s,
        ply.display()
    );
    Ok(())
}

/// Image and a colour-mapped depth side by side.
fn write_preview(path: &Path, rgb: &[u8], depth: &[f32], w: usize, h: usize) -> anyhow::Result<()> {
    let valid: Vec<f32> = depth.iter().copied().filter(|d| d.is_finite()).collect();
    let lo = valid.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = valid.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut out = image::RgbImage::new((2 * w) as u32, h as u32);
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            out.put_pixel(
                x as u32,
                y as u32,
                image::Rgb([rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]]),
            );
            let d = depth[i];
            let c = if d.is_finite() && hi > lo {
                // Near = warm, far = cool.
                let t = ((d - lo) / (hi - lo)).clamp(0.0, 1.0);
                [
                    (255.0 * (1.0 - t)) as u8,
                    (255.0 * (1.0 - (2.0 * t - 1.0).abs())) as u8,
                    (255.0 * t) as u8,
                ]
            } else {
                [0, 0, 0]
            };
            out.put_pixel((w + x) as u32, y as u32, image::Rgb(c));
        }
    }
    out.save(path)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
