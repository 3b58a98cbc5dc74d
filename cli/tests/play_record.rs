//! `bag play` options, checked end to end through our own recorder over DDS (loopback):
//! `--rate`, `--start-offset`, `--topics` and `--clock`.

mod common;

use std::process::Stdio;
use std::time::{Duration, Instant};

use common::*;
use metriscope_bag::{BagReader, BagWriter, OfferedQos};
use metriscope_msgs::rosgraph_msgs::Clock;
use metriscope_msgs::std_msgs::String as RosString;

#[test]
fn play_honours_rate_offset_topics_and_clock() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("in.mcap");
    let t0 = 1_000_000_000_000_000_000u64;
    let mut w = BagWriter::create(&bag).expect("bag");
    for k in 0..20u64 {
        let t = t0 + k * 100_000_000;
        w.write(
            "/chatter",
            t,
            &RosString {
                data: k.to_string(),
            },
            OfferedQos::DEFAULT,
        )
        .expect("w");
        w.write(
            "/other",
            t,
            &RosString { data: "x".into() },
            OfferedQos::DEFAULT,
        )
        .expect("w");
    }
    w.finish().expect("finish");

    let out = dir.path().join("rec.mcap");
    let mut recorder = metriscope()
        .args(["bag", "record", "--all", "-o"])
        .arg(&out)
        .env("ROS_DOMAIN_ID", "44")
        .stdout(Stdio::null())
        .spawn()
        .expect("recorder");
    let status = metriscope()
        .args([
            "bag",
            "play",
            "--rate",
            "2",
            "--start-offset",
            "0.5",
            "--topics",
            "/chatter",
        ])
        .args(["--clock", "50", "--delay", "3"])
        .arg(&bag)
        .env("ROS_DOMAIN_ID", "44")
        .stdout(Stdio::null())
        .status()
        .expect("player");
    assert!(status.success());
    std::thread::sleep(Duration::from_millis(500));
    let _ = std::process::Command::new("kill")
        .arg("-INT")
        .arg(recorder.id().to_string())
        .status();
    let t = Instant::now();
    while recorder.try_wait().expect("wait").is_none() {
        assert!(t.elapsed() < Duration::from_secs(20), "recorder hung");
        std::thread::sleep(Duration::from_millis(50));
    }

    let mut chatter = Vec::new();
    let mut clocks = Vec::new();
    for m in BagReader::open(&out).expect("recorded bag") {
        let m = m.expect("msg");
        match m.topic.name.as_str() {
            "/chatter" => chatter.push((m.log_time, m.decode::<RosString>().expect("s").data)),
            "/clock" => clocks.push(m.decode::<Clock>().expect("clock").clock.to_nanos() as u64),
            "/other" => panic!("--topics did not filter /other"),
            _ => {}
        }
    }
    // --start-offset 0.5 s skips frames 0..4.
    let values: Vec<String> = chatter.iter().map(|(_, v)| v.clone()).collect();
    let expected: Vec<String> = (5..20).map(|k: u32| k.to_string()).collect();
    assert_eq!(values, expected);
    // --rate 2: 14 gaps of 100 ms of bag time take 0.7 s of wall time.
    let span = (chatter[chatter.len() - 1].0 - chatter[0].0) as f64 * 1e-9;
    assert!((span - 0.7).abs() < 0.2, "span {span} s");
    // --clock: bag time, monotonic, from the offset to the end, ~50 Hz of wall time.
    assert!(clocks.len() >= 20, "{} clock messages", clocks.len());
    assert!(
        clocks.windows(2).all(|w| w[0] <= w[1]),
        "clock not monotonic"
    );
    let first = clocks[0];
    let last = clocks[clocks.len() - 1];
    assert!(first >= t0 + 500_000_000, "clock started before the offset");
    assert!(last <= t0 + 1_950_000_000, "clock ran past the bag");
}
