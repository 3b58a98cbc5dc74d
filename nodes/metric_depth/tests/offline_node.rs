//! `metric_depth --input BAG --output BAG` in both modes.
//!
//! Teacher: synthetic relative depths and scales written as ddso_scale's online output
//! arrives (each scale 26 ms after its frame's depth): every output is exactly the
//! relative depth × the latest valid scale not newer than it, nothing comes out before
//! the first usable scale (one log line says why), a scale older than `max_scale_age` is
//! not used, bad and stale frames are rejected by name. Student: metric weights give the estimator's own output with the image's header
//! and size; relative weights are refused by name.

use std::path::{Path, PathBuf};
use std::process::Command;

use metriscope_bag::{BagReader, BagWriter, OfferedQos};
use metriscope_depthnet::depth_net::DepthNetConfig;
use metriscope_depthnet::inference::{DepthEstimator, export_metric_weights};
use metriscope_depthnet::pose_net::PoseNetConfig;
use metriscope_depthnet::train::{TrainConfig, Trainer};
use metriscope_eval::depth::{DepthMap, evaluate_frame, mean};
use metriscope_msgs::image_convert::{depth_mm, float_image, rgb8};
use metriscope_msgs::metriscope_msgs::ScaleEstimate;
use metriscope_msgs::sensor_msgs::Image;
use metriscope_msgs::std_msgs::Header;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn run(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_metric_depth"))
        .args(args)
        .env("METRISCOPE_ROOT", root())
        .env("RUST_LOG", "info")
        .output()
        .expect("run metric_depth");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn outputs(path: &Path) -> Vec<Image> {
    BagReader::open(path)
        .expect("output bag")
        .map(|m| {
            let m = m.expect("message");
            assert_eq!(m.topic.name, "/metric_depth");
            m.decode::<Image>().expect("image")
        })
        .collect()
}

fn floats(img: &Image) -> Vec<f32> {
    assert_eq!(img.encoding, "32FC1");
    img.data
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

const FRAME_NS: i64 = 40_000_000;
const T0: i64 = 1_700_000_000_000_000_000;

fn stamp(i: usize) -> i64 {
    T0 + i as i64 * FRAME_NS
}

/// A 16×8 relative depth, different per frame, one invalid pixel.
fn relative(i: usize) -> Vec<f32> {
    let mut d: Vec<f32> = (0..128)
        .map(|p| 1.0 + 0.01 * (p % 16) as f32 + 0.1 * i as f32)
        .collect();
    d[5] = f32::NAN;
    d
}

#[test]
fn teacher_multiplies_by_the_latest_valid_scale_not_newer_than_the_depth() {
    let dir = tempfile::tempdir().expect("tmp");
    let input = dir.path().join("in.mcap");
    let mut w = BagWriter::create(&input).expect("bag");
    // (frame, scale, valid): ddso_scale's estimates, each logged 26 ms after its frame's
    // depth (it waits for the kinematics to cover the frame).
    let scales = [(2, 0.07, false), (4, 0.05, true), (7, 0.06, true)];
    for i in 0..10 {
        let log = (stamp(i) + 4_000_000) as u64;
        let header = Header::new(stamp(i), "camera_optical_frame");
        w.write(
            "/depth/relative",
            log,
            &float_image(header.clone(), 16, 8, &relative(i)),
            OfferedQos::SENSOR_DATA,
        )
        .expect("write");
        if i == 6 {
            // An rgb8 image on the depth topic, and a stale depth (frame 3 again).
            let mut bad = float_image(header.clone(), 16, 8, &relative(i));
            bad.encoding = "rgb8".into();
            w.write("/depth/relative", log + 1, &bad, OfferedQos::SENSOR_DATA)
                .expect("write");
            let stale = float_image(
                Header::new(stamp(3), "camera_optical_frame"),
                16,
                8,
                &relative(3),
            );
            w.write("/depth/relative", log + 2, &stale, OfferedQos::SENSOR_DATA)
                .expect("write");
        }
        for &(f, scale, valid) in scales.iter().filter(|s| s.0 == i) {
            let msg = ScaleEstimate {
                header: Header::new(stamp(f), "camera_optical_frame"),
                raw_ratio: scale,
                scale,
                window: 20,
                confidence: if valid { 0.8 } else { 0.0 },
                valid,
            };
            w.write("/scale", log + 26_000_000, &msg, OfferedQos::DEFAULT)
                .expect("write");
        }
    }
    w.finish().expect("finish");
    let output = dir.path().join("out.mcap");
    let params = root().join("launch_configs/metric_depth.params.yaml");
    let teacher = |max_age: &str| {
        run(&[
            "--input",
            input.to_str().expect("utf8"),
            "--output",
            output.to_str().expect("utf8"),
            "--ros-args",
            "--params-file",
            params.to_str().expect("utf8"),
            "-p",
            "mode:=teacher",
            "-p",
            &format!("max_scale_age:={max_age}"),
        ])
    };
    let (ok, stderr) = teacher("5.0");
    assert!(ok, "{stderr}");
    assert_eq!(
        stderr
            .matches("no /metric_depth until a usable scale arrives")
            .count(),
        1,
        "{stderr}"
    );
    assert!(stderr.contains("no valid /scale yet"), "{stderr}");
    assert!(stderr.contains("/depth/relative"), "{stderr}");
    assert!(stderr.contains("image encoding `rgb8`"), "{stderr}");
    assert!(stderr.contains("is older than the last one"), "{stderr}");
    // Frames 0–4 have no usable scale when they arrive (frame 4's comes 26 ms later);
    // 5–7 get frame 4's; 8 and 9 frame 7's.
    let out = outputs(&output);
    let expected = [(5, 0.05), (6, 0.05), (7, 0.05), (8, 0.06), (9, 0.06)];
    assert_eq!(out.len(), expected.len(), "outputs: {}", out.len());
    for (img, &(i, scale)) in out.iter().zip(&expected) {
        assert_eq!(img.header, Header::new(stamp(i), "camera_optical_frame"));
        assert_eq!((img.width, img.height), (16, 8));
        let got = floats(img);
        for (p, (&g, &r)) in got.iter().zip(&relative(i)).enumerate() {
            if p == 5 {
                assert!(g.is_nan(), "an invalid relative pixel must stay invalid");
            } else {
                // The same f64 product rounded to f32 as the node computes it.
                assert_eq!(g, (f64::from(r) * scale) as f32, "frame {i} pixel {p}");
            }
        }
    }

    // A scale older than max_scale_age is not used: with 0.1 s, frame 7 (120 ms after
    // frame 4's scale) gets nothing, and the reason is logged once.
    let (ok, stderr) = teacher("0.1");
    assert!(ok, "{stderr}");
    assert_eq!(
        stderr.matches("more than max_scale_age").count(),
        1,
        "{stderr}"
    );
    let stamps: Vec<i64> = outputs(&output)
        .iter()
        .map(|o| o.header.stamp.to_nanos())
        .collect();
    assert_eq!(stamps, [5, 6, 8, 9].map(stamp));
}

/// Metric student weights for the tests: the shipped relative network's weights (as
/// `--init` would load them) exported with a metric range.
fn student_weights(path: &Path) {
    let mut t = Trainer::new(
        TrainConfig {
            min_depth: 0.02,
            max_depth: 0.2,
            ..TrainConfig::default()
        },
        &DepthNetConfig::fast(),
        &PoseNetConfig::small(),
    )
    .expect("trainer");
    t.init_from(&root().join("weights/mono_depth_sim.safetensors"))
        .expect("init");
    export_metric_weights(&t.varmap, path, 320, 256, 0.02, 0.2).expect("export");
}

#[test]
fn student_gives_the_estimators_metric_depth_and_refuses_relative_weights() {
    let dir = tempfile::tempdir().expect("tmp");
    let weights = dir.path().join("student.safetensors");
    student_weights(&weights);
    let net = DepthEstimator::load(&weights, None).expect("load");
    assert!(net.metric);
    assert_eq!(net.depth_range(), (0.02f32 as f64, 0.2f32 as f64));

    let input = dir.path().join("in.mcap");
    let mut images = Vec::new();
    let mut w = BagWriter::create(&input).expect("bag");
    for m in BagReader::open(root().join("bags/sim_folds_s22.mcap")).expect("shipped bag") {
        let m = m.expect("message");
        if m.topic.name == "/camera/image_raw" && images.len() < 4 {
            let img: Image = m.decode().expect("image");
            w.write(
                "/camera/image_raw",
                m.log_time,
                &img,
                OfferedQos::SENSOR_DATA,
            )
            .expect("write");
            images.push(img);
        }
    }
    w.finish().expect("finish");
    let output = dir.path().join("out.mcap");
    let io = [
        "--input",
        input.to_str().expect("utf8"),
        "--output",
        output.to_str().expect("utf8"),
        "--ros-args",
        "-p",
    ];
    let arg = format!("weights:={}", weights.display());
    let (ok, stderr) = run(&[&io[..], &[arg.as_str()]].concat());
    assert!(ok, "{stderr}");
    let out = outputs(&output);
    assert_eq!(out.len(), images.len());
    for (img, d) in images.iter().zip(&out) {
        assert_eq!(d.header, img.header);
        assert_eq!((d.width, d.height), (img.width, img.height));
        let expected = net
            .predict(
                &rgb8(img).expect("rgb8"),
                img.width as usize,
                img.height as usize,
            )
            .expect("predict");
        let got = floats(d);
        assert_eq!(got, expected);
        assert!(got.iter().all(|&v| (0.02 - 1e-6..=0.2 + 1e-6).contains(&v)));
    }

    // The relative network in student mode, and an unknown mode.
    let (ok, stderr) = run(&[&io[..], &["weights:=weights/mono_depth_sim.safetensors"]].concat());
    assert!(!ok);
    assert!(stderr.contains("relative-depth weights"), "{stderr}");
    let (ok, stderr) = run(&[&io[..], &["mode:=oracle"]].concat());
    assert!(!ok);
    assert!(
        stderr.contains("mode must be student or teacher"),
        "{stderr}"
    );
}

/// The shipped student on a shipped bag (mottled folds, seed 22: a style it was trained
/// on, a seed it was not), through the shipped params file, scored metric (no median
/// scaling) against the bag's ground truth by the library `metriscope eval depth` uses.
#[test]
fn shipped_student_meets_its_bound_on_a_shipped_bag() {
    let bag = root().join("bags/sim_folds_s22.mcap");
    let dir = tempfile::tempdir().expect("tmp");
    let output = dir.path().join("out.mcap");
    let params = root().join("launch_configs/metric_depth.params.yaml");
    let (ok, stderr) = run(&[
        "--input",
        bag.to_str().expect("utf8"),
        "--output",
        output.to_str().expect("utf8"),
        "--ros-args",
        "--params-file",
        params.to_str().expect("utf8"),
    ]);
    assert!(ok, "{stderr}");
    let mut gt = std::collections::BTreeMap::new();
    for m in BagReader::open(&bag).expect("bag") {
        let m = m.expect("message");
        if m.topic.name == "/ground_truth/depth" {
            let d: Image = m.decode().expect("depth");
            gt.insert(d.header.stamp.to_nanos(), d);
        }
    }
    let out = outputs(&output);
    assert_eq!(out.len(), gt.len(), "one metric depth per image");
    let frames: Vec<_> = out
        .iter()
        .map(|d| {
            let map = |mm| DepthMap {
                width: d.width as usize,
                height: d.height as usize,
                mm,
            };
            let truth = depth_mm(&gt[&d.header.stamp.to_nanos()]).expect("gt");
            evaluate_frame(&map(depth_mm(d).expect("32FC1")), &map(truth), false, 0)
                .expect("evaluate")
        })
        .collect();
    let m = mean(&frames);
    eprintln!(
        "student on the shipped folds bag: Abs Rel {:.4}, RMSE {:.2} mm, δ<1.25 {:.3}",
        m.abs_rel, m.rmse, m.a1
    );
    // A guard of the level reached (0.257 when the weights shipped), not the protocol's
    // target (0.06, not met: README, "Metric depth"). Relative weights read as metres, or
    // a wrong range, are off by factors, not by 30 %.
    assert!(m.abs_rel <= 0.35, "metric Abs Rel {}", m.abs_rel);
    assert!(m.rmse <= 35.0, "RMSE {} mm", m.rmse);
}
