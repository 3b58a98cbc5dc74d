//! The whole graph offline over the shipped bag, node after node as the replay launch
//! wires them (the same params files and overrides): every output scored against the
//! bag's ground truth with `metriscope eval`, and the whole chain run twice to identical
//! output messages (every node is deterministic offline).
//!
//! The bounds are regression guards on this 32-frame bag, 1.5–2× what was measured when
//! they were set (README, "Launching the graph"); the accuracy targets themselves are
//! measured on test seeds elsewhere. Fusion's error here is the student's depth's.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

mod common;

use common::{bin, eval, root};
use metriscope_bag::BagReader;

/// Runs one node offline: `inputs` (file names in `dir`, or absolute) → `dir/output`.
fn node(dir: &Path, exe: &str, inputs: &[&Path], output: &str, params: &[&str]) {
    let mut c = Command::new(bin(exe));
    for i in inputs {
        c.arg("--input").arg(i);
    }
    c.arg("--output").arg(dir.join(output));
    c.args(["--ros-args", "--params-file"])
        .arg(root().join(format!("launch_configs/{exe}.params.yaml")));
    for p in params {
        c.args(["-p", p]);
    }
    let o = c.env("METRISCOPE_ROOT", root()).output().expect(exe);
    assert!(
        o.status.success(),
        "{exe}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The graph of `launch_configs/live.launch.yaml`, offline, into `dir`.
fn run_graph(dir: &Path, bag: &Path) {
    let p = |name: &str| dir.join(name);
    node(dir, "kinematics", &[bag], "kinematics.mcap", &[]);
    node(dir, "mono_depth", &[bag], "relative.mcap", &[]);
    node(
        dir,
        "rgbd_tracker",
        &[bag, &p("relative.mcap")],
        "tracker.mcap",
        &[],
    );
    // The bag (32 frames) is shorter than the online warm-up: offline (the offset over the
    // whole run), and fewer pairs for DDSO's offset search. The shipped source, kinematic
    // stereo, reads the bag's images and camera_info.
    node(
        dir,
        "ddso_scale",
        &[
            bag,
            &p("kinematics.mcap"),
            &p("tracker.mcap"),
            &p("relative.mcap"),
        ],
        "scale.mcap",
        &[
            "mode:=offline",
            "min_pairs:=8",
            "estimate_time_offset:=true",
        ],
    );
    node(dir, "metric_depth", &[bag], "metric.mcap", &[]);
    node(
        dir,
        "surfel_fusion",
        &[bag, &p("metric.mcap"), &p("kinematics.mcap")],
        "fusion.mcap",
        &["map_origin:=kinematics", "tf_child_frame:=fusion_camera"],
    );
}

/// Every message of a bag: (topic, log time, bytes), in order.
fn messages(path: &Path) -> Vec<(String, u64, Vec<u8>)> {
    BagReader::open(path)
        .expect("bag")
        .map(|m| {
            let m = m.expect("message");
            (m.topic.name.clone(), m.log_time, m.data.to_vec())
        })
        .collect()
}

#[test]
fn the_graph_offline_meets_its_bounds_and_is_deterministic() {
    let bag = root().join("bags/sim_abdomen_s11.mcap");
    let mesh = root().join("bags/sim_abdomen_s11.surface.ply");
    let a = tempfile::tempdir().expect("tmp");
    let b = tempfile::tempdir().expect("tmp");
    run_graph(a.path(), &bag);
    run_graph(b.path(), &bag);

    let out = |name: &str| a.path().join(name).display().to_string();
    let bag_s = bag.display().to_string();
    let j = |name: &str| a.path().join(name);
    let mut measured: BTreeMap<&str, f64> = BTreeMap::new();

    let kin = eval(
        &[
            "poses",
            &out("kinematics.mcap"),
            &bag_s,
            "--pred-topic",
            "/kinematics/camera_pose",
            "--align",
            "se3",
        ],
        &j("kin.json"),
    );
    measured.insert(
        "kinematics ATE mm",
        kin["ate_rmse_mm"].as_f64().expect("ate"),
    );

    let rel = eval(
        &[
            "depth",
            &out("relative.mcap"),
            &bag_s,
            "--pred-topic",
            "/depth/relative",
            "--median-scaling",
        ],
        &j("rel.json"),
    );
    assert_eq!(rel["frames"].as_u64(), Some(32));
    measured.insert(
        "relative Abs Rel (median-scaled)",
        rel["mean"]["abs_rel"].as_f64().expect("abs_rel"),
    );

    let trk = eval(
        &[
            "poses",
            &out("tracker.mcap"),
            &bag_s,
            "--pred-topic",
            "/tracker/pose",
            "--align",
            "sim3",
        ],
        &j("trk.json"),
    );
    assert_eq!(trk["matched"].as_u64(), Some(32));
    measured.insert(
        "tracker ATE mm (Sim3)",
        trk["ate_rmse_mm"].as_f64().expect("ate"),
    );

    let met = eval(&["depth", &out("metric.mcap"), &bag_s], &j("met.json"));
    assert_eq!(met["frames"].as_u64(), Some(32));
    measured.insert(
        "metric Abs Rel (student)",
        met["mean"]["abs_rel"].as_f64().expect("abs_rel"),
    );

    let fus = eval(
        &[
            "poses",
            &out("fusion.mcap"),
            &bag_s,
            "--pred-topic",
            "/fusion/pose",
            "--align",
            "se3",
        ],
        &j("fus.json"),
    );
    assert_eq!(fus["matched"].as_u64(), Some(32));
    measured.insert(
        "fusion ATE mm (SE3)",
        fus["ate_rmse_mm"].as_f64().expect("ate"),
    );
    let cloud = eval(
        &["cloud", &out("fusion.mcap"), &mesh.display().to_string()],
        &j("cloud.json"),
    );
    measured.insert(
        "map RMSE mm (unregistered)",
        cloud["unregistered"]["rmse_m"].as_f64().expect("rmse") * 1e3,
    );
    measured.insert(
        "map RMSE mm (registered)",
        cloud["registered"]["rmse_m"].as_f64().expect("rmse") * 1e3,
    );

    // The scale: the median of the valid estimates, against the depth's true unit.
    let scales: Vec<metriscope_msgs::metriscope_msgs::ScaleEstimate> =
        BagReader::open(a.path().join("scale.mcap"))
            .expect("scale bag")
            .filter_map(|m| {
                let m = m.expect("message");
                (m.topic.name == "/scale").then(|| m.decode().expect("scale"))
            })
            .collect();
    let mut valid: Vec<f64> = scales.iter().filter(|s| s.valid).map(|s| s.scale).collect();
    valid.sort_by(f64::total_cmp);
    assert!(
        !valid.is_empty(),
        "no valid scale in {} estimates",
        scales.len()
    );
    let true_ratio = rel["ratio_mean"].as_f64().expect("ratio");
    let scale_error = (valid[valid.len() / 2] / true_ratio - 1.0).abs();
    measured.insert("scale error", scale_error);

    for (k, v) in &measured {
        eprintln!("{k}: {v:.4}");
    }
    let bounds: [(&str, f64); 8] = [
        ("kinematics ATE mm", 0.1),
        ("relative Abs Rel (median-scaled)", 0.06),
        ("tracker ATE mm (Sim3)", 0.1),
        ("metric Abs Rel (student)", 0.15),
        ("fusion ATE mm (SE3)", 0.6),
        ("map RMSE mm (unregistered)", 11.0),
        ("map RMSE mm (registered)", 1.5),
        ("scale error", 0.05),
    ];
    for (k, bound) in bounds {
        let v = measured[k];
        assert!(v <= bound, "{k}: {v} > {bound}");
    }

    // Twice → the same messages, topic by topic, byte for byte.
    for bag_name in [
        "kinematics.mcap",
        "relative.mcap",
        "tracker.mcap",
        "scale.mcap",
        "metric.mcap",
        "fusion.mcap",
    ] {
        let (x, y) = (
            messages(&a.path().join(bag_name)),
            messages(&b.path().join(bag_name)),
        );
        assert_eq!(x.len(), y.len(), "{bag_name}: message counts differ");
        for (m, n) in x.iter().zip(&y) {
            assert!(
                m == n,
                "{bag_name}: {} at {} differs between runs",
                m.0,
                m.1
            );
        }
    }
}
