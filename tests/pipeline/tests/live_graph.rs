//! The whole graph, live, as a user launches it: `metriscope launch
//! launch_configs/replay.launch.yaml` over the shipped bag. Every node is its own process,
//! DDS on loopback (the test command runs in a network namespace with only `lo`), the
//! contract outputs are recorded, and the launch ends by itself. A Cyclone DDS subscriber
//! (Python `cyclonedds`, as an integrator's code would be) receives `/metric_depth` and
//! `/surfel_cloud` at the same time and decodes them. The viz node saves a rerun
//! recording, read back by rerun's own reader (Python `rerun-sdk`), and `metriscope eval
//! graph` times the recording with the launch's CPU report.
//!
//! Checked against data the graph did not make: the same nodes run offline over the same
//! bag (the network's depth and the kinematics must come out the same live), the bag's
//! ground truth (fusion's poses and map) and the Cyclone peer's own decoding.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;

use common::{bin, root};
use metriscope_bag::BagReader;
use metriscope_eval::cloud::{SurfaceIndex, distances, stats};
use metriscope_eval::poses::{Alignment, evaluate};
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::pose_convert::isometry;
use metriscope_msgs::sensor_msgs::{Image, PointCloud2};
use metriscope_msgs::surfel_cloud::from_cloud;
use nalgebra::{Isometry3, Vector3};

/// A domain no other test uses, so this graph meets nobody else's participants.
const DOMAIN: u16 = 71;

fn python() -> PathBuf {
    let p = std::env::var_os("METRISCOPE_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".venv/bin/python"));
    assert!(
        p.exists(),
        "{} not found: run scripts/test.sh, which creates the venv with cyclonedds",
        p.display()
    );
    p
}

fn wait_timeout(child: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        if let Ok(Some(s)) = child.try_wait() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let _ = child.kill();
    None
}

/// Messages of some topics of a bag, by topic, in order.
fn read_bag(path: &Path) -> BTreeMap<String, Vec<metriscope_bag::BagMessage>> {
    let mut out: BTreeMap<String, Vec<metriscope_bag::BagMessage>> = BTreeMap::new();
    for m in BagReader::open(path).expect("bag") {
        let m = m.expect("message");
        out.entry(m.topic.name.clone()).or_default().push(m);
    }
    out
}

fn images(bag: &BTreeMap<String, Vec<metriscope_bag::BagMessage>>, topic: &str) -> Vec<Image> {
    bag.get(topic)
        .map(|v| {
            v.iter()
                .map(|m| m.decode::<Image>().expect("image"))
                .collect()
        })
        .unwrap_or_default()
}

fn poses(bag: &BTreeMap<String, Vec<metriscope_bag::BagMessage>>, topic: &str) -> Vec<PoseStamped> {
    bag.get(topic)
        .map(|v| {
            v.iter()
                .map(|m| m.decode::<PoseStamped>().expect("pose"))
                .collect()
        })
        .unwrap_or_default()
}

fn floats(img: &Image) -> Vec<f32> {
    img.data
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

/// Live output images equal the offline ones of the same stamp, to float rounding (the
/// same binary, weights and input; only the thread schedule may differ).
fn same_images(live: &[Image], offline: &[Image], what: &str) {
    let by_stamp: BTreeMap<i64, &Image> = offline
        .iter()
        .map(|i| (i.header.stamp.to_nanos(), i))
        .collect();
    for l in live {
        let o = by_stamp
            .get(&l.header.stamp.to_nanos())
            .unwrap_or_else(|| panic!("{what}: live stamp {:?} not offline", l.header.stamp));
        assert_eq!(
            (l.width, l.height, &l.encoding, &l.header.frame_id),
            (o.width, o.height, &o.encoding, &o.header.frame_id),
            "{what}"
        );
        let worst = floats(l)
            .iter()
            .zip(floats(o))
            .map(|(a, b)| {
                if a.is_nan() || b.is_nan() {
                    if a.is_nan() == b.is_nan() {
                        0.0
                    } else {
                        f32::INFINITY
                    }
                } else {
                    (a - b).abs() / b.abs().max(1e-6)
                }
            })
            .fold(0.0f32, f32::max);
        assert!(
            worst <= 1e-5,
            "{what}: live differs from offline by {worst} (relative)"
        );
    }
}

fn median(mut v: Vec<f32>) -> f64 {
    v.sort_by(f32::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        f64::from(v[n / 2])
    } else {
        (f64::from(v[n / 2 - 1]) + f64::from(v[n / 2])) / 2.0
    }
}

#[test]
fn the_replay_launch_runs_the_whole_graph_over_dds() {
    let dir = tempfile::tempdir().expect("tmp");
    let d = dir.path();
    let bag = root().join("bags/sim_abdomen_s11.mcap");
    let recorded = d.join("graph.mcap");
    let ply = d.join("map.ply");
    let rrd = d.join("graph.rrd");
    let report = d.join("launch.json");

    // The integrator's subscriber first, so it sees the first frames.
    let mut cyclone = Command::new(python())
        .arg(root().join("tests/interop/cyclone_peer.py"))
        .args(["graph-sub", "--domain", &DOMAIN.to_string()])
        .args(["--count", "100000", "--timeout", "170"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("cyclone peer");
    let mut lines = BufReader::new(cyclone.stdout.take().expect("stdout")).lines();
    let ready = lines.next().expect("peer output").expect("line");
    assert!(ready.contains("ready"), "{ready}");
    let reader = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>());

    // A tenth of real time (2.5 frames a second): the nodes keep up on two cores. Faster,
    // a node that falls behind skips to the newest frame (scripts/bench_graph.sh measures
    // that); here every frame should reach every node.
    let launch_log = std::fs::File::create(d.join("launch.txt")).expect("log");
    let mut launch = Command::new(bin("metriscope"))
        .arg("launch")
        .arg(root().join("launch_configs/replay.launch.yaml"))
        .arg(format!("bag:={}", bag.display()))
        .arg(format!("record:={}", recorded.display()))
        .arg(format!("ply:={}", ply.display()))
        .arg(format!("rrd:={}", rrd.display()))
        .args(["rate:=0.1", "--color", "never", "--log-dir"])
        .arg(d.join("log"))
        .arg("--report")
        .arg(&report)
        .env("ROS_DOMAIN_ID", DOMAIN.to_string())
        .stdout(launch_log.try_clone().expect("log"))
        .stderr(launch_log)
        .spawn()
        .expect("metriscope launch");
    let status = wait_timeout(&mut launch, Duration::from_secs(170));
    let log = std::fs::read_to_string(d.join("launch.txt")).unwrap_or_default();
    let _ = Command::new("kill").arg(cyclone.id().to_string()).status();
    let _ = cyclone.wait();
    let peer_lines = reader.join().expect("peer reader");
    eprintln!("{log}");
    let status = status.expect("the launch did not end by itself within 170 s");
    assert!(status.success(), "launch failed");
    // Every process stopped on SIGINT, in order, cleanly.
    assert!(
        !log.contains("did not stop"),
        "a process needed SIGTERM/SIGKILL"
    );
    assert_eq!(log.matches("process has finished cleanly").count(), 9);

    // The same nodes offline over the same bag.
    let configs = root().join("launch_configs");
    let offline = |exe: &str, out: &str, params: &str| {
        let o = Command::new(bin(exe))
            .arg("--input")
            .arg(&bag)
            .arg("--output")
            .arg(d.join(out))
            .args(["--ros-args", "--params-file"])
            .arg(configs.join(params))
            .env("METRISCOPE_ROOT", root())
            .output()
            .expect(exe);
        assert!(
            o.status.success(),
            "{exe}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        read_bag(&d.join(out))
    };
    let mono = offline("mono_depth", "mono.mcap", "mono_depth.params.yaml");
    let metric = offline("metric_depth", "metric.mcap", "metric_depth.params.yaml");
    let kin = offline("kinematics", "kin.mcap", "kinematics.params.yaml");

    let input = read_bag(&bag);
    let live = read_bag(&recorded);
    let n_images = input["/camera/image_raw"].len();
    for (topic, n) in live.iter().map(|(t, v)| (t, v.len())) {
        eprintln!("recorded {topic}: {n}");
    }

    // Relative and metric depth: every frame reached the network nodes at this rate, and
    // each came out as offline.
    let rel = images(&live, "/depth/relative");
    let met = images(&live, "/metric_depth");
    assert!(
        rel.len() * 10 >= n_images * 9,
        "{} of {n_images}",
        rel.len()
    );
    assert!(
        met.len() * 10 >= n_images * 9,
        "{} of {n_images}",
        met.len()
    );
    same_images(&rel, &images(&mono, "/depth/relative"), "/depth/relative");
    same_images(&met, &images(&metric, "/metric_depth"), "/metric_depth");

    // Kinematics: every joint state, each pose as offline (the same f64 arithmetic).
    let kin_live = poses(&live, "/kinematics/camera_pose");
    let kin_off = poses(&kin, "/kinematics/camera_pose");
    assert!(
        kin_live.len() * 10 >= kin_off.len() * 9,
        "{} of {}",
        kin_live.len(),
        kin_off.len()
    );
    for p in &kin_live {
        let o = kin_off
            .iter()
            .find(|o| o.header.stamp == p.header.stamp)
            .expect("same stamp offline");
        assert_eq!(p, o);
    }
    // /tf_static is latched: recorded though published before the recorder started.
    assert_eq!(live.get("/tf_static").map(Vec::len), Some(1));

    // Tracking and fusion keep up with most frames.
    let tracked = poses(&live, "/tracker/pose");
    let fused = poses(&live, "/fusion/pose");
    assert!(
        tracked.len() * 2 >= n_images,
        "{} tracked of {n_images}",
        tracked.len()
    );
    assert!(
        fused.len() * 2 >= n_images,
        "{} fused of {n_images}",
        fused.len()
    );

    // Fusion against the truth, live and offline (the same node over the same bag, the
    // offline depth and kinematics, every frame): poses in the robot's base frame
    // (map_origin: kinematics) and the final map without registration. Live drops frames
    // where a node falls behind, so it may track worse, but not much.
    let mut fusion_offline = Command::new(bin("surfel_fusion"));
    fusion_offline
        .arg("--input")
        .arg(&bag)
        .arg("--input")
        .arg(d.join("metric.mcap"))
        .arg("--input")
        .arg(d.join("kin.mcap"))
        .arg("--output")
        .arg(d.join("fusion.mcap"))
        .args(["--ros-args", "--params-file"])
        .arg(configs.join("surfel_fusion.params.yaml"))
        .args([
            "-p",
            "map_origin:=kinematics",
            "-p",
            "tf_child_frame:=fusion_camera",
        ]);
    let o = fusion_offline.output().expect("surfel_fusion");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let offline_fusion = read_bag(&d.join("fusion.mcap"));
    let truth: BTreeMap<i64, Isometry3<f64>> = poses(&input, "/ground_truth/camera_pose")
        .iter()
        .map(|p| (p.header.stamp.to_nanos(), isometry(&p.pose).expect("pose")))
        .collect();
    let mesh =
        metriscope_sim::ply::read(&root().join("bags/sim_abdomen_s11.surface.ply")).expect("mesh");
    let surface = SurfaceIndex::new(&mesh.vertices, &mesh.triangles).expect("surface");
    let live_scores = fusion_scores(&live, &truth, &surface, "live");
    let offline_scores = fusion_scores(&offline_fusion, &truth, &surface, "offline");
    assert!(
        live_scores.frames * 2 >= n_images,
        "{} fused of {n_images}",
        live_scores.frames
    );
    assert_eq!(offline_scores.frames, n_images);
    assert!(
        live_scores.ate_m <= 1.5 * offline_scores.ate_m + 0.5e-3,
        "fusion ATE live {} m, offline {} m",
        live_scores.ate_m,
        offline_scores.ate_m
    );
    assert!(
        live_scores.cloud_rmse_m <= 1.5 * offline_scores.cloud_rmse_m + 0.5e-3,
        "map RMSE live {} m, offline {} m",
        live_scores.cloud_rmse_m,
        offline_scores.cloud_rmse_m
    );

    // The final cloud is the whole map at shutdown: the PLY holds the same surfels.
    let clouds: Vec<PointCloud2> = live["/surfel_cloud"]
        .iter()
        .map(|m| m.decode::<PointCloud2>().expect("cloud"))
        .collect();
    let last = from_cloud(clouds.last().expect("a cloud")).expect("surfel cloud");
    let ply_text = std::fs::read(&ply).expect("ply");
    let header_end = ply_text
        .windows(10)
        .position(|w| w == b"end_header")
        .expect("ply header");
    let header = String::from_utf8_lossy(&ply_text[..header_end]);
    let vertices: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .and_then(|n| n.trim().parse().ok())
        .expect("vertex count");
    assert!(!last.is_empty());
    assert_eq!(vertices, last.len(), "PLY and the final /surfel_cloud");
    let world: Vec<Vector3<f64>> = last
        .iter()
        .map(|s| Vector3::new(s.position[0], s.position[1], s.position[2]).cast::<f64>())
        .collect();

    // The Cyclone DDS subscriber decoded the products as they were recorded.
    let peer: Vec<serde_json::Value> = peer_lines
        .iter()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
        .collect();
    let depth_msgs: Vec<&serde_json::Value> = peer
        .iter()
        .filter(|v| v["topic"] == "/metric_depth")
        .collect();
    let cloud_msgs: Vec<&serde_json::Value> = peer
        .iter()
        .filter(|v| v["topic"] == "/surfel_cloud")
        .collect();
    eprintln!(
        "cyclone peer: {} /metric_depth, {} /surfel_cloud",
        depth_msgs.len(),
        cloud_msgs.len()
    );
    assert!(
        depth_msgs.len() * 10 >= met.len() * 9,
        "{} of {}",
        depth_msgs.len(),
        met.len()
    );
    for v in &depth_msgs {
        let stamp = (
            v["stamp"][0].as_i64().expect("sec"),
            v["stamp"][1].as_i64().expect("ns"),
        );
        let rec = met
            .iter()
            .find(|m| {
                (
                    i64::from(m.header.stamp.sec),
                    i64::from(m.header.stamp.nanosec),
                ) == stamp
            })
            .expect("the peer's frame was recorded too");
        assert_eq!(v["encoding"], "32FC1");
        assert_eq!(v["width"].as_u64(), Some(u64::from(rec.width)));
        assert_eq!(v["height"].as_u64(), Some(u64::from(rec.height)));
        assert_eq!(v["frame_id"].as_str(), Some(rec.header.frame_id.as_str()));
        let values = floats(rec);
        let nan = values.iter().filter(|x| x.is_nan()).count();
        assert_eq!(v["nan"].as_u64(), Some(nan as u64));
        let finite: Vec<f32> = values.into_iter().filter(|x| x.is_finite()).collect();
        let m = median(finite);
        let peer_median = v["median"].as_f64().expect("median");
        // numpy averages the two middle values in float32: one rounding of f32.
        assert!((peer_median - m).abs() <= 1e-6 * m, "{peer_median} vs {m}");
        assert!((0.01..0.3).contains(&m), "median depth {m} m");
    }
    let fields = [
        "x",
        "y",
        "z",
        "normal_x",
        "normal_y",
        "normal_z",
        "rgba",
        "radius",
        "confidence",
    ];
    assert!(!cloud_msgs.is_empty());
    for v in &cloud_msgs {
        let names: Vec<&str> = v["fields"]
            .as_array()
            .expect("fields")
            .iter()
            .filter_map(|f| f.as_str())
            .collect();
        assert_eq!(names, fields);
        assert_eq!(v["point_step"].as_u64(), Some(36));
        assert_eq!(v["finite"].as_bool(), Some(true));
        assert_eq!(v["frame_id"], "map");
    }
    // The last cloud the peer got is the final map.
    let peer_last = cloud_msgs.last().expect("a cloud");
    assert_eq!(peer_last["points"].as_u64(), Some(last.len() as u64));
    let c = Vector3::from_iterator(
        peer_last["centroid"]
            .as_array()
            .expect("centroid")
            .iter()
            .map(|x| x.as_f64().expect("number")),
    );
    let ours = world.iter().sum::<Vector3<f64>>() / world.len() as f64;
    assert!((c - ours).norm() < 1e-6, "{c} vs {ours}");

    // The rerun recording, read by rerun's own reader: every stream is there, on the
    // stamps' timeline, and its last cloud is the final map.
    let out = Command::new(python())
        .arg(root().join("tests/interop/rrd_summary.py"))
        .arg(&rrd)
        .arg("/world/surfel_cloud|Points3D:positions#len")
        .output()
        .expect("rrd_summary.py");
    assert!(
        out.status.success(),
        "rrd_summary.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rr: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(rr["recordings"], serde_json::json!(["metriscope"]));
    assert_eq!(rr["blueprints"], 1);
    let rows = |p: &str| rr["entities"][p]["rows"].as_u64().unwrap_or(0) as usize;
    for (entity, recorded_n) in [
        ("/world/camera/image/metric_depth", met.len()),
        ("/relative/camera/image/depth", rel.len()),
        ("/world/camera", kin_live.len()),
        ("/relative/camera", tracked.len()),
        ("/world/fusion_camera", fused.len()),
    ] {
        // The viz node is one more subscriber; at this rate it keeps up like the recorder.
        assert!(
            rows(entity) * 10 >= recorded_n * 9,
            "{entity}: {} rows for {recorded_n} recorded messages",
            rows(entity)
        );
    }
    assert!(rows("/world/camera/image/rgb") * 10 >= n_images * 9);
    // ddso_scale's offset warm-up is longer than this bag: its frames wait for the offset
    // and come out when it stops, a burst of which the viz node may drop part. The part it
    // keeps may be the stereo chain's frames before its first stereo scale, which have no
    // raw ratio and no valid scale, but every message has a confidence: /scale is in rerun
    // if and only if it was recorded (nodes/viz/tests/rrd.rs checks the values).
    let scales = live.get("/scale").map_or(0, Vec::len);
    assert_eq!(
        rows("/scale/confidence") > 0,
        scales > 0,
        "{scales} /scale recorded, {} confidences in rerun",
        rows("/scale/confidence")
    );
    assert!(rows("/scale/confidence") <= scales);
    let sizes = rr["values"]["/world/surfel_cloud|Points3D:positions#len"]
        .as_array()
        .expect("clouds");
    assert_eq!(
        sizes.last().and_then(|v| v.as_u64()),
        Some(last.len() as u64),
        "the recording's last cloud is the final map"
    );
    let first_image = input["/camera/image_raw"][0]
        .decode::<Image>()
        .expect("image")
        .header
        .stamp
        .to_nanos();
    let rgb = &rr["entities"]["/world/camera/image/rgb"];
    assert!(
        rgb["first_stamp"]
            .as_i64()
            .is_some_and(|t| t >= first_image)
    );

    // The graph's timing and each node's CPU in one table.
    let timing_json = d.join("timing.json");
    let o = Command::new(bin("metriscope"))
        .args(["eval", "graph"])
        .arg(&recorded)
        .arg("--launch-report")
        .arg(&report)
        .arg("--json")
        .arg(&timing_json)
        .output()
        .expect("eval graph");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    eprintln!("{}", String::from_utf8_lossy(&o.stdout));
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&timing_json).expect("json")).expect("json");
    assert_eq!(t["input_frames"].as_u64(), Some(n_images as u64));
    let topic = |name: &str| {
        t["topics"]
            .as_array()
            .and_then(|a| a.iter().find(|r| r["topic"] == name))
            .unwrap_or_else(|| panic!("{name} not in the table"))
            .clone()
    };
    let md = topic("/metric_depth");
    assert_eq!(md["messages"].as_u64(), Some(met.len() as u64));
    assert_eq!(md["matched"].as_u64(), Some(met.len() as u64));
    let p50 = md["latency_p50_ms"].as_f64().expect("p50");
    let p95 = md["latency_p95_ms"].as_f64().expect("p95");
    // An output comes after its input and well within the run.
    assert!(
        p50 > 0.0 && p50 <= p95 && p95 < 60_000.0,
        "{p50} / {p95} ms"
    );
    // Fusion needs the metric depth first: its latency is the longer.
    let fp50 = topic("/fusion/pose")["latency_p50_ms"]
        .as_f64()
        .expect("fusion p50");
    assert!(fp50 > p50, "fusion {fp50} ms after metric depth {p50} ms");
    // The launch measured every node's CPU; the networks are the busy ones.
    let mono_cpu = topic("/depth/relative")["cpu_percent"]
        .as_f64()
        .expect("cpu");
    let kin_cpu = topic("/kinematics/camera_pose")["cpu_percent"]
        .as_f64()
        .expect("cpu");
    assert!(
        mono_cpu > kin_cpu && mono_cpu > 1.0,
        "mono_depth {mono_cpu} %, kinematics {kin_cpu} %"
    );
    let costs: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&report).expect("report")).expect("json");
    assert_eq!(costs.len(), 9);
    assert!(
        costs
            .iter()
            .all(|c| c["wall_s"].as_f64().is_some_and(|w| w > 1.0))
    );
}

struct FusionScores {
    frames: usize,
    /// Translation RMSE in the base frame, no alignment.
    ate_m: f64,
    /// The last /surfel_cloud's RMSE to the true surface, no registration.
    cloud_rmse_m: f64,
}

fn fusion_scores(
    bag: &BTreeMap<String, Vec<metriscope_bag::BagMessage>>,
    truth: &BTreeMap<i64, Isometry3<f64>>,
    surface: &SurfaceIndex,
    what: &str,
) -> FusionScores {
    let fused = poses(bag, "/fusion/pose");
    let est: Vec<Isometry3<f64>> = fused
        .iter()
        .map(|p| isometry(&p.pose).expect("pose"))
        .collect();
    let gt: Vec<Isometry3<f64>> = fused
        .iter()
        .map(|p| truth[&p.header.stamp.to_nanos()])
        .collect();
    let ate_m = (est
        .iter()
        .zip(&gt)
        .map(|(e, g)| (e.translation.vector - g.translation.vector).norm_squared())
        .sum::<f64>()
        / est.len() as f64)
        .sqrt();
    let (aligned, _) = evaluate(&est, &gt, Alignment::Se3).expect("ate");
    let cloud = bag["/surfel_cloud"]
        .last()
        .expect("a cloud")
        .decode::<PointCloud2>()
        .expect("cloud");
    let points: Vec<Vector3<f64>> = from_cloud(&cloud)
        .expect("surfel cloud")
        .iter()
        .map(|s| Vector3::new(s.position[0], s.position[1], s.position[2]).cast::<f64>())
        .collect();
    let cloud_rmse_m = stats(&distances(&points, surface)).rmse_m;
    eprintln!(
        "fusion {what}: {} frames, ATE {:.3} mm (base frame; {:.3} mm after SE(3) alignment), \
         path {:.1} mm; map {} surfels, RMSE {:.3} mm to the true surface",
        est.len(),
        ate_m * 1e3,
        aligned.ate_rmse_m * 1e3,
        aligned.path_length_m * 1e3,
        points.len(),
        cloud_rmse_m * 1e3
    );
    FusionScores {
        frames: est.len(),
        ate_m,
        cloud_rmse_m,
    }
}
