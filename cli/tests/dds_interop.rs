//! metriscope ⇄ Cyclone DDS (Python `cyclonedds`), both directions, loopback only (the
//! Cyclone side uses tests/interop/cyclonedds.xml; ours defaults to localhost). Each test
//! has its own DDS domain so they can run concurrently.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use metriscope_bag::{BagReader, BagWriter, OfferedQos};
use metriscope_msgs::sensor_msgs::Image;
use metriscope_msgs::std_msgs::{Header, String as RosString};

fn python_peer(args: &[&str]) -> Command {
    let mut c = Command::new(python());
    c.arg(repo_root().join("tests/interop/cyclone_peer.py"))
        .args(args)
        .env("PYTHONUNBUFFERED", "1");
    c
}

fn terminate(child: &Child) {
    let _ = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status();
}

fn wait_timeout(child: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        if let Ok(Some(s)) = child.try_wait() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    None
}

fn our_image(k: u32) -> Image {
    Image {
        header: Header::new(i64::from(k) * 1_000_000_000 + 17, "camera_optical_frame"),
        height: 2,
        width: 5,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 15,
        data: (0..30).map(|i| ((i * 3 + k) % 256) as u8).collect(),
    }
}

#[test]
fn cyclone_subscriber_receives_our_image_and_string() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("play.mcap");
    let mut w = BagWriter::create(&bag).expect("bag");
    for k in 0..10u32 {
        let t = 1_000_000_000 + u64::from(k) * 100_000_000;
        // Reliable, as the Cyclone reader asks (a best-effort writer would not match it).
        w.write(
            "/chatter",
            t,
            &RosString {
                data: format!("metriscope {k}"),
            },
            OfferedQos::DEFAULT,
        )
        .expect("w");
        w.write("/camera/image_raw", t, &our_image(k), OfferedQos::DEFAULT)
            .expect("w");
    }
    w.finish().expect("finish");

    let mut sub = python_peer(&["sub", "--domain", "41", "--count", "5", "--timeout", "60"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("cyclone sub");
    let mut lines = BufReader::new(sub.stdout.take().expect("stdout")).lines();
    assert!(
        lines
            .next()
            .expect("ready line")
            .expect("read")
            .contains("ready")
    );

    // Loop the bag until the Cyclone side has enough, then stop the player with SIGTERM.
    let mut player = metriscope()
        .args(["bag", "play", "--loop"])
        .arg(&bag)
        .env("ROS_DOMAIN_ID", "41")
        .stdout(Stdio::null())
        .spawn()
        .expect("player");
    let received: Vec<String> = lines.map_while(Result::ok).collect();
    let sub_status = wait_timeout(&mut sub, Duration::from_secs(70)).expect("sub hung");
    terminate(&player);
    let player_status = wait_timeout(&mut player, Duration::from_secs(20)).expect("player hung");
    assert!(sub_status.success(), "cyclone got too little: {received:?}");
    assert!(
        player_status.success(),
        "player did not stop cleanly on SIGTERM"
    );

    let mut strings = 0;
    let mut images = 0;
    for line in &received {
        if line.contains("\"/chatter\"") {
            let k: u32 = line
                .split("metriscope ")
                .nth(1)
                .and_then(|r| r.split('"').next())
                .and_then(|n| n.parse().ok())
                .unwrap_or_else(|| panic!("bad string {line}"));
            assert!(k < 10, "{line}");
            strings += 1;
        } else if line.contains("\"/camera/image_raw\"") {
            // Find which frame it is from the stamp, then compare every field.
            let sec: u32 = line
                .split("\"stamp\": [")
                .nth(1)
                .and_then(|r| r.split(',').next())
                .and_then(|n| n.trim().parse().ok())
                .unwrap_or_else(|| panic!("bad image {line}"));
            let img = our_image(sec);
            let data: Vec<String> = img.data.iter().map(u8::to_string).collect();
            let expected = format!(
                "{{\"topic\": \"/camera/image_raw\", \"stamp\": [{sec}, 17], \"frame_id\": \"camera_optical_frame\", \"height\": 2, \"width\": 5, \"encoding\": \"rgb8\", \"step\": 15, \"data\": [{}]}}",
                data.join(", ")
            );
            assert_eq!(line, &expected);
            images += 1;
        }
    }
    assert!(
        strings >= 5 && images >= 5,
        "{strings} strings, {images} images"
    );
}

#[test]
fn cyclone_publisher_reaches_our_recorder() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("rec.mcap");
    let mut recorder = metriscope()
        .args(["bag", "record", "-o"])
        .arg(&out)
        .args(["/chatter", "/camera/image_raw"])
        .env("ROS_DOMAIN_ID", "42")
        .stdout(Stdio::piped())
        .spawn()
        .expect("recorder");
    let mut publisher = python_peer(&["pub", "--domain", "42", "--seconds", "8"])
        .spawn()
        .expect("cyclone pub");
    let pub_status = wait_timeout(&mut publisher, Duration::from_secs(40)).expect("pub hung");
    assert!(pub_status.success());
    // SIGTERM: the recorder must finalise the bag with everything it received.
    terminate(&recorder);
    let rec_status = wait_timeout(&mut recorder, Duration::from_secs(20)).expect("recorder hung");
    let mut log = String::new();
    if let Some(mut o) = recorder.stdout.take() {
        use std::io::Read;
        let _ = o.read_to_string(&mut log);
    }
    assert!(rec_status.success(), "recorder failed: {log}");

    let mut strings = 0;
    let mut images = 0;
    for m in BagReader::open(&out).expect("finalised bag") {
        let m = m.expect("message");
        match m.topic.name.as_str() {
            "/chatter" => {
                assert_eq!(m.topic.type_name, "std_msgs/msg/String");
                let s: RosString = m.decode().expect("string");
                assert!(s.data.starts_with("cyclone "), "{s:?}");
                strings += 1;
            }
            "/camera/image_raw" => {
                assert_eq!(m.topic.type_name, "sensor_msgs/msg/Image");
                let img: Image = m.decode().expect("image");
                let k = img.header.stamp.sec as u32;
                assert_eq!(img.header.stamp.nanosec, 1000 * k);
                assert_eq!(img.header.frame_id, "cam");
                assert_eq!((img.width, img.height, img.step), (4, 3, 12));
                assert_eq!(img.encoding, "rgb8");
                let expected: Vec<u8> = (0..36).map(|i| ((k + i) % 256) as u8).collect();
                assert_eq!(img.data, expected);
                assert!(
                    m.log_time >= m.publish_time || m.publish_time - m.log_time < 1_000_000_000
                );
                images += 1;
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    // 8 s at 10 Hz, minus discovery time.
    assert!(
        strings >= 20 && images >= 20,
        "{strings} strings, {images} images\n{log}"
    );
}
