//! Bags across implementations: what Python `rosbags` writes, metriscope reads and lists;
//! what metriscope writes, `rosbags` and `mcap-ros2-support` decode to equal values.

mod common;

use common::*;
use metriscope_bag::BagReader;
use metriscope_msgs::samples;

#[test]
fn our_bags_decode_in_rosbags_and_mcap_ros2() {
    let dir = tempfile::tempdir().expect("tmp");
    for name in ["ours.mcap", "ours_dir"] {
        let bag = dir.path().join(name);
        write_sample_bag(&bag);
        let out = run_python("check_bag.py", &[bag.to_str().expect("utf8")]);
        let stdout = text(&out.stdout);
        assert!(
            out.status.success(),
            "{name}: python check failed:\n{stdout}\n{}",
            text(&out.stderr)
        );
        // Both readers checked every sample.
        let n = samples::all().len();
        assert_eq!(stdout.matches("ok mcap_ros2 ").count(), n, "{stdout}");
        assert_eq!(stdout.matches("ok rosbags ").count(), n, "{stdout}");
    }
}

#[test]
fn rosbags_bag_is_listed_and_decoded() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("py_bag");
    let out = run_python("write_bag.py", &[bag.to_str().expect("utf8")]);
    assert!(out.status.success(), "{}", text(&out.stderr));

    let out = metriscope()
        .args(["bag", "info"])
        .arg(&bag)
        .output()
        .expect("run");
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", text(&out.stderr));
    // write_bag.py: each sample three times, 10 ms apart, samples 1 ns apart.
    let n = samples::all().len();
    assert!(
        stdout.contains(&format!("Messages:          {}\n", 3 * n)),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("Duration:          0.0200000{:02} s", n - 1)),
        "{stdout}"
    );
    for s in samples::all() {
        let line = stdout
            .lines()
            .find(|l| l.contains(&format!("Topic: {} ", s.topic)))
            .unwrap_or_else(|| panic!("{} not listed:\n{stdout}", s.topic));
        assert!(line.contains(&format!("Type: {} |", s.type_name)), "{line}");
        assert!(line.contains("Count: 3 |"), "{line}");
        assert!(line.contains("Serialization Format: cdr"), "{line}");
    }

    // And every message decodes to the sample value.
    let mut count = 0;
    for m in BagReader::open(&bag).expect("open") {
        let m = m.expect("message");
        let key = m.topic.name.strip_prefix("/sample/").expect("sample topic");
        assert!(
            samples::matches(key, &m.data).expect("decode"),
            "{key} differs"
        );
        count += 1;
    }
    assert_eq!(count, 3 * n);
}

#[test]
fn truncated_bag_info_names_the_offset_and_lists_what_was_readable() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("full.mcap");
    let mut w = metriscope_bag::BagWriter::with_options(
        &bag,
        metriscope_bag::WriterOptions {
            chunk_size: 4096,
            ..Default::default()
        },
    )
    .expect("create");
    for i in 0..400u64 {
        let img = metriscope_msgs::sensor_msgs::Image {
            data: (0..300).map(|k| ((k * 31 + i * 7) % 253) as u8).collect(),
            height: 10,
            width: 10,
            step: 30,
            encoding: "rgb8".into(),
            ..Default::default()
        };
        w.write(
            "/camera/image_raw",
            1_000 + i,
            &img,
            metriscope_bag::OfferedQos::SENSOR_DATA,
        )
        .expect("write");
    }
    w.finish().expect("finish");
    let bytes = std::fs::read(&bag).expect("read");
    let cut = dir.path().join("cut.mcap");
    let keep = bytes.len() / 2;
    std::fs::write(&cut, &bytes[..keep]).expect("write");

    let out = metriscope()
        .args(["bag", "info"])
        .arg(&cut)
        .output()
        .expect("run");
    let stdout = text(&out.stdout);
    let stderr = text(&out.stderr);
    assert!(!out.status.success(), "damaged bag reported success");
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.contains("damaged at byte"), "{stderr}");
    assert!(stderr.contains(&format!("of {keep}")), "{stderr}");
    // The readable part is listed with its count.
    let line = stdout
        .lines()
        .find(|l| l.contains("/camera/image_raw"))
        .unwrap_or_else(|| panic!("topic not listed:\n{stdout}"));
    let count: u64 = line
        .split("Count: ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|c| c.parse().ok())
        .expect("count");
    assert!(count > 100 && count < 400, "{line}");
}

/// The case: 64 bytes flipped in the middle of a shipped bag used to pass
/// silently. `bag info` now exits 1, naming the damaged chunk and where it starts, and
/// lists the messages of the chunks before it.
#[test]
fn flipped_bytes_in_a_chunk_fail_bag_info_with_the_chunk_named() {
    let shipped =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../bags/sim_folds_s22.mcap");
    let mut bytes = std::fs::read(&shipped).expect("shipped bag");
    let mid = bytes.len() / 2;
    for b in &mut bytes[mid..mid + 64] {
        *b ^= 0xFF;
    }
    let dir = tempfile::tempdir().expect("tmp");
    let bad = dir.path().join("flipped.mcap");
    std::fs::write(&bad, &bytes).expect("write");
    let out = metriscope()
        .args(["bag", "info"])
        .arg(&bad)
        .output()
        .expect("run");
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.contains("in the chunk record"), "{stderr}");
    // The damaged chunk starts before the flipped bytes.
    let at: usize = stderr
        .split("damaged at byte ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no offset: {stderr}"));
    assert!(
        at < mid && bytes[at] == 0x06,
        "offset {at} is not a chunk's start"
    );
}
