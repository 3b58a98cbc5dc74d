//! A node killed mid-bag is restarted by `metriscope launch` (`respawn:=true`) and the
//! graph recovers: the replay launch over the shipped bag, DDS on loopback, with
//! `metric_depth` killed (SIGKILL, as a crash would) a few frames in.

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

mod common;

use common::{bin, root};
use metriscope_bag::BagReader;
use metriscope_msgs::sensor_msgs::Image;

/// A domain no other test uses.
const DOMAIN: u16 = 72;
/// Slow enough that the outage (respawn delay, weights, discovery) is a few frames of the
/// 32, leaving frames after it: 1.5 frames a second.
const RATE: f64 = 0.05;
/// The most frames the outage may cost: 1 s respawn delay, ≈ 1 s to load the weights and
/// a few seconds for the new participant to be discovered, at 1.5 frames a second.
const MAX_OUTAGE_FRAMES: usize = 12;

/// The launch, killed and reaped if the test ends early.
struct Launched(std::process::Child);

impl Drop for Launched {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(None)) {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

fn stamps(bag: &std::path::Path, topic: &str) -> Vec<i64> {
    BagReader::open(bag)
        .expect("bag")
        .filter_map(|m| {
            let m = m.expect("message");
            (m.topic.name == topic)
                .then(|| m.decode::<Image>().expect("image").header.stamp.to_nanos())
        })
        .collect()
}

#[test]
fn a_killed_node_is_respawned_and_its_output_resumes() {
    let dir = tempfile::tempdir().expect("tmp");
    let d = dir.path();
    let bag = root().join("bags/sim_abdomen_s11.mcap");
    let recorded = d.join("graph.mcap");
    let report = d.join("launch.json");
    let mut launch = Launched(
        Command::new(bin("metriscope"))
            .arg("launch")
            .arg(root().join("launch_configs/replay.launch.yaml"))
            .arg(format!("bag:={}", bag.display()))
            .arg(format!("record:={}", recorded.display()))
            .arg(format!("rate:={RATE}"))
            .args(["respawn:=true", "--color", "never", "--log-dir"])
            .arg(d.join("log"))
            .arg("--report")
            .arg(&report)
            .env("ROS_DOMAIN_ID", DOMAIN.to_string())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("metriscope launch"),
    );
    let started = Instant::now();
    let (tx, rx) = mpsc::channel::<String>();
    let stdout = launch.0.stdout.take().expect("stdout");
    let reader = std::thread::spawn(move || {
        let mut all = Vec::new();
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line.clone());
            all.push(line);
        }
        all
    });
    // metric_depth's pid, from the launcher's "process started with pid [N]" line.
    let mut pid = None;
    while pid.is_none() && started.elapsed() < Duration::from_secs(30) {
        if let Ok(line) = rx.recv_timeout(Duration::from_millis(200))
            && line.contains("metric_depth-")
            && let Some(p) = line.split("pid [").nth(1).and_then(|r| r.split(']').next())
        {
            pid = Some(p.to_owned());
        }
    }
    let pid = pid.expect("the launch started metric_depth");
    // The player starts after start_delay (3 s); 4 s later about 6 frames have played.
    std::thread::sleep(Duration::from_secs(7).saturating_sub(started.elapsed()));
    let killed = Command::new("kill")
        .args(["-KILL", &pid])
        .status()
        .expect("kill");
    assert!(killed.success(), "kill -KILL {pid}");
    let mut status = None;
    while started.elapsed() < Duration::from_secs(90) {
        if let Ok(Some(s)) = launch.0.try_wait() {
            status = Some(s);
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    if status.is_none() {
        drop(launch);
    }
    let log = reader.join().expect("reader").join("\n");
    eprintln!("{log}");
    let status = status.expect("the launch did not end by itself within 90 s");
    // A respawned node is not a failure.
    assert!(status.success(), "launch failed");
    assert!(
        log.contains("metric_depth-") && log.contains(": respawning in 1.0 s"),
        "no respawn in the log"
    );
    let costs: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&report).expect("report")).expect("json");
    let md = costs
        .iter()
        .find(|c| {
            c["label"]
                .as_str()
                .is_some_and(|l| l.starts_with("metric_depth-"))
        })
        .expect("metric_depth in the report");
    assert_eq!(md["starts"].as_u64(), Some(2), "{md}");

    // The outputs: frames before the kill, one gap, frames again after it.
    let frames = stamps(&bag, "/camera/image_raw");
    let out: BTreeSet<i64> = stamps(&recorded, "/metric_depth").into_iter().collect();
    let present: Vec<bool> = frames.iter().map(|s| out.contains(s)).collect();
    eprintln!(
        "/metric_depth per frame: {}",
        present
            .iter()
            .map(|&p| if p { '#' } else { '.' })
            .collect::<String>()
    );
    let first_missing = present
        .iter()
        .position(|&p| !p)
        .expect("the kill cost at least one frame");
    assert!(first_missing > 0, "no frame before the kill");
    let resumed = present[first_missing..]
        .iter()
        .position(|&p| p)
        .map(|k| first_missing + k)
        .expect("metric_depth never published again after its respawn");
    let outage = resumed - first_missing;
    eprintln!("outage: frames {first_missing}..{resumed} ({outage} frames)");
    assert!(
        outage <= MAX_OUTAGE_FRAMES,
        "the outage cost {outage} frames (at most {MAX_OUTAGE_FRAMES})"
    );
    // After the gap the node keeps up again: nearly every remaining frame.
    let after = present[resumed..].iter().filter(|&&p| p).count();
    let remaining = frames.len() - resumed;
    assert!(
        after * 10 >= remaining * 9,
        "{after} of the {remaining} frames after the respawn"
    );
    // Downstream recovered too: fusion fused frames after the outage.
    let fused: BTreeSet<i64> = BagReader::open(&recorded)
        .expect("bag")
        .filter_map(|m| {
            let m = m.expect("message");
            (m.topic.name == "/fusion/pose").then(|| {
                m.decode::<metriscope_msgs::geometry_msgs::PoseStamped>()
                    .expect("pose")
                    .header
                    .stamp
                    .to_nanos()
            })
        })
        .collect();
    assert!(
        frames[resumed..].iter().any(|s| fused.contains(s)),
        "fusion fused nothing after the respawn"
    );
}
