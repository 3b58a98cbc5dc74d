//! `metriscope labels ensemble` and `metriscope train metric` end to end on a simulated
//! bag: the labels are `scale × the relative network's depth` on the frames whose scale
//! is valid, the same bytes from a copy of the bag without its ground-truth topics (label
//! building reads none), and scored against the truth in labels.json where the bag has
//! it; the student trains on them deterministically and is written as metric weights.

mod common;

use std::path::Path;

use common::*;
use metriscope_bag::{BagReader, BagWriter};
use metriscope_depthnet::inference::DepthEstimator;
use metriscope_msgs::image_convert::rgb8;
use metriscope_msgs::metriscope_msgs::ScaleEstimate;
use metriscope_msgs::sensor_msgs::Image;

/// A copy of `from` without the topics `drop` names.
fn copy_without(from: &Path, to: &Path, drop: impl Fn(&str) -> bool) {
    let mut w = BagWriter::create(to).expect("bag");
    for m in BagReader::open(from).expect("bag") {
        let m = m.expect("message");
        if drop(&m.topic.name) {
            continue;
        }
        let id = w
            .add_topic(
                &m.topic.name,
                &m.topic.type_name,
                &m.topic.definition,
                &m.topic.offered_qos,
            )
            .expect("topic");
        w.write_raw(id, m.log_time, m.publish_time, &m.data)
            .expect("write");
    }
    w.finish().expect("finish");
}

/// (image, label, scale) by stamp, from a label bag; every message's topic is checked.
fn read_labels(path: &Path) -> (Vec<Image>, Vec<Image>, Vec<ScaleEstimate>) {
    let (mut images, mut labels, mut scales) = (Vec::new(), Vec::new(), Vec::new());
    for m in BagReader::open(path).expect("label bag") {
        let m = m.expect("message");
        match m.topic.name.as_str() {
            "/camera/image_raw" => images.push(m.decode().expect("image")),
            "/depth/ensemble" => labels.push(m.decode().expect("label")),
            "/scale" => scales.push(m.decode().expect("scale")),
            "/camera/camera_info" => {}
            other => panic!("unexpected topic {other} in the label bag"),
        }
    }
    (images, labels, scales)
}

fn floats(img: &Image) -> Vec<f32> {
    img.data
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

#[test]
fn ensemble_labels_and_a_student_trained_on_them() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("seq.mcap");
    let o = metriscope()
        .args([
            "sim",
            "--scenario",
            "folds",
            "--seed",
            "72",
            "--frames",
            "120",
        ])
        .arg("--out")
        .arg(&bag)
        .output()
        .expect("sim");
    assert!(o.status.success(), "{}", text(&o.stderr));
    std::fs::create_dir(dir.path().join("stripped")).expect("dir");
    let stripped = dir.path().join("stripped/seq.mcap");
    copy_without(&bag, &stripped, |t| t.starts_with("/ground_truth/"));

    let build = |input: &Path, out: &Path| -> String {
        let o = metriscope()
            .args(["labels", "ensemble", "--bags"])
            .arg(input)
            .arg("--out")
            .arg(out)
            .output()
            .expect("labels");
        assert!(
            o.status.success(),
            "{}\n{}",
            text(&o.stdout),
            text(&o.stderr)
        );
        text(&o.stdout)
    };
    let (out_a, out_b) = (
        dir.path().join("labels"),
        dir.path().join("labels_stripped"),
    );
    let report = build(&bag, &out_a);
    eprintln!("{report}");
    assert!(
        report.contains("labels against the reference depth"),
        "{report}"
    );
    let report_b = build(&stripped, &out_b);
    assert!(
        !report_b.contains("labels against the reference depth"),
        "{report_b}"
    );

    // Byte-identical label bags: nothing in label building read the ground truth.
    let a = std::fs::read(out_a.join("seq.mcap")).expect("labels");
    let b = std::fs::read(out_b.join("seq.mcap")).expect("labels");
    assert!(a == b, "labels differ without the ground-truth topics");

    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out_a.join("labels.json")).expect("labels.json"),
    )
    .expect("json");
    let r = &json[0];
    let (frames, labelled) = (r["frames"].as_u64(), r["labelled"].as_u64());
    assert_eq!(frames, Some(120));
    let labelled = labelled.expect("labelled") as usize;
    assert!(labelled >= 60, "{labelled} of 120 labelled");
    let abs_rel = r["quality"]["errors"]["abs_rel"].as_f64().expect("quality");
    assert!(abs_rel > 0.0 && abs_rel <= 0.15, "label Abs Rel {abs_rel}");
    let json_b: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out_b.join("labels.json")).expect("labels.json"),
    )
    .expect("json");
    assert!(
        json_b[0]["quality"].is_null(),
        "no reference depth, no quality"
    );

    // Each label is its frame's valid scale × the relative network's depth of its image,
    // with the image's header.
    let (images, labels, scales) = read_labels(&out_a.join("seq.mcap"));
    assert_eq!(images.len(), 120);
    assert_eq!(labels.len(), labelled);
    assert!(scales.iter().filter(|s| s.valid).count() == labelled);
    let net = DepthEstimator::load(
        &repo_root().join("weights/mono_depth_sim.safetensors"),
        None,
    )
    .expect("weights");
    for l in labels.iter().step_by(labels.len() / 3) {
        let img = images
            .iter()
            .find(|i| i.header == l.header)
            .expect("the label's image");
        let s = scales
            .iter()
            .find(|s| s.header.stamp == l.header.stamp && s.valid)
            .expect("the label's scale");
        let rel = net
            .predict(
                &rgb8(img).expect("rgb8"),
                img.width as usize,
                img.height as usize,
            )
            .expect("predict");
        let expected: Vec<f32> = rel
            .iter()
            .map(|&r| (f64::from(r) * s.scale) as f32)
            .collect();
        assert_eq!(floats(l), expected);
        assert_eq!(
            (l.width, l.height, l.encoding.as_str()),
            (img.width, img.height, "32FC1")
        );
    }

    // The student: tiny and short, but the whole command.
    let train = |out: &Path| -> String {
        let o = metriscope()
            .args(["train", "metric", "--labels"])
            .arg(&out_a)
            .arg("--out")
            .arg(out)
            .arg("--val-bag")
            .arg(&bag)
            .args([
                "--width", "64", "--height", "64", "--epochs", "2", "--lr", "1e-3",
            ])
            .output()
            .expect("train");
        assert!(
            o.status.success(),
            "{}\n{}",
            text(&o.stdout),
            text(&o.stderr)
        );
        text(&o.stdout)
    };
    let run = dir.path().join("student");
    let log = train(&run);
    assert!(
        log.contains(&format!("{labelled} labelled frames")),
        "{log}"
    );
    assert!(log.contains("validation Abs Rel (metric)"), "{log}");
    for f in [
        "epoch_001.safetensors",
        "epoch_002.safetensors",
        "last.safetensors",
        "depth.safetensors",
        "state.json",
        "loss.png",
        "val_abs_rel.png",
    ] {
        assert!(run.join(f).is_file(), "{f} missing");
    }
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("state.json")).expect("state"))
            .expect("json");
    let losses: Vec<f64> = state["epoch_losses"]
        .as_array()
        .expect("losses")
        .iter()
        .filter_map(|v| v.as_f64())
        .collect();
    assert_eq!(losses.len(), 2);
    assert!(losses[1] < losses[0], "loss did not fall: {losses:?}");
    assert_eq!(state["val_abs_rel"].as_array().map(Vec::len), Some(2));
    let student = DepthEstimator::load(&run.join("depth.safetensors"), None).expect("student");
    assert!(student.metric);
    assert_eq!((student.width, student.height), (64, 64));
    assert_eq!(student.depth_range(), (0.01f32 as f64, 0.3f32 as f64));
    // Deterministic for a seed.
    let again = dir.path().join("student_again");
    train(&again);
    assert!(
        std::fs::read(run.join("depth.safetensors")).expect("w")
            == std::fs::read(again.join("depth.safetensors")).expect("w"),
        "two runs with one seed differ"
    );
}

#[test]
fn unusable_inputs_are_named() {
    let dir = tempfile::tempdir().expect("tmp");
    // A bag without kinematics.
    let bag = dir.path().join("no_kinematics.mcap");
    let o = metriscope()
        .args([
            "sim",
            "--scenario",
            "abdomen",
            "--seed",
            "4",
            "--frames",
            "3",
        ])
        .arg("--out")
        .arg(&bag)
        .output()
        .expect("sim");
    assert!(o.status.success(), "{}", text(&o.stderr));
    let stripped = dir.path().join("stripped.mcap");
    copy_without(&bag, &stripped, |t| t == "/joint_states");
    let o = metriscope()
        .args(["labels", "ensemble", "--bags"])
        .arg(&stripped)
        .arg("--out")
        .arg(dir.path().join("l"))
        .output()
        .expect("labels");
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains("no kinematics") && e.contains("stripped.mcap"),
        "{e}"
    );
    // A scale source that does not exist: the two that do are named.
    let o = metriscope()
        .args(["labels", "ensemble", "--scale-source", "stereo", "--bags"])
        .arg(&bag)
        .arg("--out")
        .arg(dir.path().join("l"))
        .output()
        .expect("labels");
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains("stereo") && e.contains("kinematic_stereo") && e.contains("ddso"),
        "{e}"
    );
    // A range the student cannot have, and a label directory without bags.
    let o = metriscope()
        .args(["train", "metric", "--labels"])
        .arg(dir.path())
        .arg("--out")
        .arg(dir.path().join("s"))
        .args(["--depth-range", "0.3", "0.01"])
        .output()
        .expect("train");
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("need 0 < MIN < MAX"),
        "{}",
        text(&o.stderr)
    );
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).expect("dir");
    let o = metriscope()
        .args(["train", "metric", "--labels"])
        .arg(&empty)
        .arg("--out")
        .arg(dir.path().join("s"))
        .output()
        .expect("train");
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("no .mcap bags in it"),
        "{}",
        text(&o.stderr)
    );
}
