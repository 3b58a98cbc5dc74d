//! `input_binning` in `rgbd_tracker` and `surfel_fusion`: a 640×512 rendered sequence
//! (true depth fed as the network's) tracked and fused at 320×256. The trajectories meet
//! the same bounds as at the native size, the map lies on the rendered surface, the first
//! cloud holds at most one surfel per *binned* pixel (so the binning took place), and a
//! factor out of range is refused by name.

use std::path::Path;
use std::process::{Command, Output};

mod common;

use common::{bin, root};
use metriscope_bag::BagReader;
use metriscope_msgs::sensor_msgs::PointCloud2;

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

fn eval(args: &[&str], json: &Path) -> serde_json::Value {
    let o = Command::new(bin("metriscope"))
        .arg("eval")
        .args(args)
        .arg("--json")
        .arg(json)
        .output()
        .expect("metriscope eval");
    assert!(
        o.status.success(),
        "eval {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    eprintln!("{}", String::from_utf8_lossy(&o.stdout));
    serde_json::from_str(&std::fs::read_to_string(json).expect("json")).expect("json")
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
    let out = dir.path().join("fusion.mcap");
    let o = run_node(
        "surfel_fusion",
        &[&bag],
        &out,
        &[
            "-r",
            "/metric_depth:=/ground_truth/depth",
            "-p",
            "input_binning:=2",
            "-p",
            "use_kinematics:=false",
            "-p",
            "cloud_rate:=0.0",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let first_cloud = BagReader::open(&out)
        .expect("fusion output")
        .map(|m| m.expect("message"))
        .find(|m| m.topic.name == "/surfel_cloud")
        .expect("a cloud");
    let cloud: PointCloud2 = first_cloud.decode().expect("cloud");
    let points = (cloud.width * cloud.height) as usize;
    assert!(
        points > 320 * 256 / 2 && points <= 320 * 256,
        "the first frame's cloud has {points} surfels: one per 320x256 pixel at most"
    );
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
    let surface = bag.with_extension("surface.ply");
    let c = eval(
        &["cloud", &out_s, &surface.display().to_string()],
        &dir.path().join("cloud.json"),
    );
    let rmse = c["registered"]["rmse_m"].as_f64().expect("rmse") * 1e3;
    assert!(rmse <= 0.2, "map RMSE {rmse} mm");
}
