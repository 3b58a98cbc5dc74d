//! `mono_depth --input BAG --output OUT` with the shipped weights on a shipped simulated
//! bag whose seed the weights were not trained on: one `/depth/relative` per valid image
//! with its stamp, frame and size; bad images are rejected by name and the node goes on;
//! the depth meets the bound (median-scaled Abs Rel ≤ 0.08) against the bag's
//! ground truth, scored by the same library as `metriscope eval depth`.

use std::path::{Path, PathBuf};
use std::process::Command;

use metriscope_bag::{BagReader, BagWriter, OfferedQos};
use metriscope_eval::depth::{DepthMap, evaluate_frame, mean};
use metriscope_msgs::image_convert::depth_mm;
use metriscope_msgs::sensor_msgs::Image;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn run(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mono_depth"))
        .args(args)
        .env("METRISCOPE_ROOT", root())
        .output()
        .expect("run mono_depth");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn offline_node_writes_relative_depth_that_meets_the_bound() {
    let shipped = root().join("bags/sim_folds_s22.mcap");
    let mut images = Vec::new();
    let mut gt = std::collections::BTreeMap::new();
    for m in BagReader::open(&shipped).expect("shipped bag") {
        let m = m.expect("message");
        match m.topic.name.as_str() {
            "/camera/image_raw" => images.push((m.log_time, m.decode::<Image>().expect("img"))),
            "/ground_truth/depth" => {
                let d: Image = m.decode().expect("depth");
                gt.insert(d.header.stamp.to_nanos(), d);
            }
            _ => {}
        }
    }
    assert!(images.len() >= 30, "{} images", images.len());

    let dir = tempfile::tempdir().expect("tmp");
    let input = dir.path().join("in.mcap");
    let mut w = BagWriter::create(&input).expect("bag");
    for (k, (t, img)) in images.iter().enumerate() {
        w.write("/camera/image_raw", *t, img, OfferedQos::SENSOR_DATA)
            .expect("write");
        if k == 3 {
            // A depth image on the colour topic, and a truncated frame.
            let mut bad = gt.values().next().expect("gt").clone();
            bad.header = img.header.clone();
            w.write("/camera/image_raw", *t + 1, &bad, OfferedQos::SENSOR_DATA)
                .expect("write");
            let mut short = img.clone();
            short.data.truncate(short.data.len() / 2);
            w.write("/camera/image_raw", *t + 2, &short, OfferedQos::SENSOR_DATA)
                .expect("write");
        }
    }
    w.finish().expect("finish");

    let output = dir.path().join("out.mcap");
    let params = root().join("launch_configs/mono_depth.params.yaml");
    let (ok, stderr) = run(&[
        "--input",
        input.to_str().expect("utf8"),
        "--output",
        output.to_str().expect("utf8"),
        "--ros-args",
        "--params-file",
        params.to_str().expect("utf8"),
    ]);
    assert!(ok, "{stderr}");
    assert!(!stderr.contains("not used"), "{stderr}");
    assert!(
        stderr.contains("image encoding `32FC1` is not supported"),
        "{stderr}"
    );
    assert!(
        stderr.contains("needs 245760 data bytes, has 122880"),
        "{stderr}"
    );

    let mut frames = Vec::new();
    let mut outputs = Vec::new();
    for m in BagReader::open(&output).expect("output bag") {
        let m = m.expect("message");
        assert_eq!(m.topic.name, "/depth/relative");
        outputs.push(m.decode::<Image>().expect("depth"));
    }
    assert_eq!(outputs.len(), images.len(), "one depth per valid image");
    for ((_, img), d) in images.iter().zip(&outputs) {
        assert_eq!(d.header, img.header);
        assert_eq!(
            (d.width, d.height, d.encoding.as_str()),
            (img.width, img.height, "32FC1")
        );
        let pred = depth_mm(d).expect("32FC1");
        assert!(pred.iter().all(|v| v.is_finite() && *v > 0.0));
        let truth = depth_mm(&gt[&img.header.stamp.to_nanos()]).expect("gt");
        let map = |mm| DepthMap {
            width: d.width as usize,
            height: d.height as usize,
            mm,
        };
        frames.push(evaluate_frame(&map(pred), &map(truth), true, 0).expect("evaluate"));
    }
    let m = mean(&frames);
    eprintln!("median-scaled Abs Rel {:.4}, δ<1.25 {:.4}", m.abs_rel, m.a1);
    assert!(m.abs_rel <= 0.08, "Abs Rel {}", m.abs_rel);
}

#[test]
fn bad_weights_are_a_clear_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let input = root().join("bags/sim_folds_s22.mcap");
    let output = dir.path().join("out.mcap");
    let io = [
        "--input",
        input.to_str().expect("utf8"),
        "--output",
        output.to_str().expect("utf8"),
        "--ros-args",
        "-p",
    ];
    let missing = dir.path().join("nope.safetensors");
    let arg = format!("weights:={}", missing.display());
    let (ok, stderr) = run(&[&io[..], &[arg.as_str()]].concat());
    assert!(!ok);
    assert!(stderr.contains("nope.safetensors"), "{stderr}");

    let garbage = dir.path().join("garbage.safetensors");
    std::fs::write(&garbage, b"not a safetensors file").expect("write");
    let arg = format!("weights:={}", garbage.display());
    let (ok, stderr) = run(&[&io[..], &[arg.as_str()]].concat());
    assert!(!ok);
    assert!(stderr.contains("garbage.safetensors"), "{stderr}");

    // A network input size that the architecture cannot take.
    let (ok, stderr) = run(&[&io[..], &["input_width:=100", "-p", "input_height:=64"]].concat());
    assert!(!ok);
    assert!(
        stderr.contains("must be a positive multiple of 64"),
        "{stderr}"
    );
}
