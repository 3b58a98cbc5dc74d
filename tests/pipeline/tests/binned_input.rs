//! `input_binning` in `rgbd_tracker` and `surfel_fusion`: a 640×512 rendered sequence
//! (true depth fed as the network's) tracked and fused at 320×256. The trajectories meet
//! the same bounds as at the native size, the first cloud holds at most one surfel per
//! *binned* pixel (so the binning took place) and lies on the rendered depth through the
//! native camera (so the binned camera is consistent with it), and a factor out of range
//! is refused by name.

use std::path::Path;
use std::process::{Command, Output};

mod common;

use common::{bin, eval, root};
use metriscope_bag::BagReader;
use metriscope_camera::Camera;
use metriscope_msgs::image_convert::{cloud_xyz, depth_mm};
use metriscope_msgs::sensor_msgs::{CameraInfo, Image, PointCloud2};
use nalgebra::Point3;

/// Test seeds 5891–5892 (libs/sim's list): nothing was chosen on them.
const TRACKER_SEED: u64 = 5891;
const FUSION_SEED: u64 = 5892;
const FRAMES: &str = "30";

fn render(dir: &Path, scenario: &str, seed: u64) -> std::path::PathBuf {
    let bag = dir.join(format!("{scenario}_{seed}.mcap"));
    let o = Command::new(bin("metriscope"))
        .args(["sim", "--scenario", scenario, "--seed", &seed.to_string()])
        .args(["--frames", FRAMES, "--width", "640", "--height", "512"])
        .arg("--out")
        .arg(&bag)
        .output()
        .expect("metriscope sim");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    bag
}

fn run_node(exe: &str, inputs: &[&Path], output: &Path, args: &[&str]) -> Output {
    let mut c = Command::new(bin(exe));
    for i in inputs {
        c.arg("--input").arg(i);
    }
    c.arg("--output").arg(output);
    c.args(["--ros-args", "--params-file"])
        .arg(root().join(format!("launch_configs/{exe}.params.yaml")));
    c.args(args);
    c.env("METRISCOPE_ROOT", root()).output().expect(exe)
}

/// The bag's first camera_info and its first rendered depth (metres, row-major).
fn first_camera_and_depth(bag: &Path) -> (Camera, Vec<f64>) {
    let (mut camera, mut depth) = (None, None);
    for m in BagReader::open(bag).expect("bag") {
        let m = m.expect("message");
        match m.topic.name.as_str() {
            "/camera/camera_info" if camera.is_none() => {
                let ci: CameraInfo = m.decode().expect("camera_info");
                camera = Some(
                    Camera::from_camera_info(
                        ci.width,
                        ci.height,
                        &ci.k,
                        &ci.d,
                        &ci.distortion_model,
                    )
                    .expect("camera"),
                );
            }
            "/ground_truth/depth" if depth.is_none() => {
                let img: Image = m.decode().expect("depth");
                depth = Some(
                    depth_mm(&img)
                        .expect("depth")
                        .iter()
                        .map(|mm| mm / 1e3)
                        .collect(),
                );
            }
            _ => {}
        }
        if camera.is_some() && depth.is_some() {
            break;
        }
    }
    (camera.expect("a camera_info"), depth.expect("a depth"))
}

/// Bilinear value of a row-major image at (u, v) (pixel centres at integers), if all four
/// neighbours are valid.
fn bilinear(img: &[f64], width: usize, u: f64, v: f64) -> Option<f64> {
    if !(u >= 0.0 && v >= 0.0) {
        return None;
    }
    let (x, y) = (u.floor() as usize, v.floor() as usize);
    let height = img.len() / width;
    if x + 1 >= width || y + 1 >= height {
        return None;
    }
    let (a, b) = (u - x as f64, v - y as f64);
    let at = |x: usize, y: usize| Some(img[y * width + x]).filter(|d| d.is_finite() && *d > 0.0);
    let top = at(x, y)? * (1.0 - a) + at(x + 1, y)? * a;
    let bottom = at(x, y + 1)? * (1.0 - a) + at(x + 1, y + 1)? * a;
    Some(top * (1.0 - b) + bottom * b)
}

#[test]
fn the_tracker_tracks_binned_input() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = render(dir.path(), "abdomen", TRACKER_SEED);
    let out = dir.path().join("tracker.mcap");
    let o = run_node(
        "rgbd_tracker",
        &[&bag],
        &out,
        &[
            "-r",
            "/depth/relative:=/ground_truth/depth",
            // True depth: the even weighting (the file's 100 is for network depth).
            "-p",
            "photometric_weight:=1.0",
            "-p",
            "input_binning:=2",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e = eval(
        &[
            "poses",
            &out.display().to_string(),
            &bag.display().to_string(),
            "--pred-topic",
            "/tracker/pose",
            "--align",
            "sim3",
        ],
        &dir.path().join("trk.json"),
    );
    assert_eq!(e["matched"].as_u64(), Some(30));
    let percent = e["ate_percent_of_path"].as_f64().expect("ate %");
    // The bound of the native-size test (offline_node.rs): 1 % of the path.
    assert!(percent <= 1.0, "ATE {percent} % of the path");

    for bad in ["0", "17"] {
        let o = run_node(
            "rgbd_tracker",
            &[&bag],
            &dir.path().join("bad.mcap"),
            &["-p", &format!("input_binning:={bad}")],
        );
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{stderr}");
        assert!(
            stderr.contains(&format!("input_binning must be 1 to 16, not {bad}")),
            "{stderr}"
        );
    }
}

#[test]
fn fusion_fuses_binned_input() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = render(dir.path(), "folds", FUSION_SEED);
    let fuse = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "-r",
            "/metric_depth:=/ground_truth/depth",
            "-p",
            "input_binning:=2",
            "-p",
            "use_kinematics:=false",
            "-p",
            "cloud_rate:=0.0",
        ];
        args.extend_from_slice(extra);
        let o = run_node("surfel_fusion", &[&bag], out, &args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let out = dir.path().join("fusion.mcap");
    fuse(&out, &[]);
    // The binning took place: with every surfel counted as stable, the cloud after the
    // first frame holds one surfel per valid pixel of the 320x256 working image.
    let counted = dir.path().join("first.mcap");
    fuse(&counted, &["-p", "confidence_threshold:=0.0"]);
    let first_cloud = BagReader::open(&counted)
        .expect("fusion output")
        .map(|m| m.expect("message"))
        .find(|m| m.topic.name == "/surfel_cloud")
        .expect("a cloud");
    let cloud: PointCloud2 = first_cloud.decode().expect("cloud");
    let points = cloud_xyz(&cloud).expect("cloud points");
    assert!(
        points.len() > 320 * 256 / 2 && points.len() <= 320 * 256,
        "the first frame's cloud has {} surfels: one per 320x256 pixel at most",
        points.len()
    );
    // ... and the binned camera is the native one's: those surfels (in the first camera's
    // frame, map_origin first_camera) projected through the native 640x512 camera land on
    // the centres of their 2x2 blocks, where the bilinear rendered depth *is* the block's
    // mean, the binned depth. So they agree to the cloud's f32 rounding (~1e-7); an error
    // of a fraction of a pixel in the binned camera moves each point off its block's
    // centre, by the surface's depth slope per pixel (~1e-3 here) times that fraction.
    let (camera, truth) = first_camera_and_depth(&bag);
    let mut rel: Vec<f64> = points
        .iter()
        .filter_map(|p| {
            let p = Point3::new(p[0], p[1], p[2]);
            let (u, v) = camera.project(&p)?;
            let d = bilinear(&truth, camera.width as usize, u, v)?;
            Some((p.z - d).abs() / d)
        })
        .collect();
    assert!(
        rel.len() > points.len() * 9 / 10,
        "{} of {} projected",
        rel.len(),
        points.len()
    );
    rel.sort_by(f64::total_cmp);
    let (median, p90) = (rel[rel.len() / 2], rel[rel.len() * 9 / 10]);
    eprintln!("surfel depth against the render: median {median:.2e}, p90 {p90:.2e} (relative)");
    assert!(median <= 1e-5 && p90 <= 1e-4, "median {median}, p90 {p90}");
    let bag_s = bag.display().to_string();
    let out_s = out.display().to_string();
    let e = eval(
        &[
            "poses",
            &out_s,
            &bag_s,
            "--pred-topic",
            "/fusion/pose",
            "--align",
            "se3",
        ],
        &dir.path().join("fus.json"),
    );
    assert_eq!(e["matched"].as_u64(), Some(30));
    let ate = e["ate_rmse_mm"].as_f64().expect("ate");
    // sim_fusion.rs's bound for true depth at the native size.
    assert!(ate <= 0.2, "fusion ATE {ate} mm");
}
