use metriscope_bag::{BagError, BagReader, BagWriter, MergedReader, OfferedQos, bag_info};
use metriscope_msgs::RosMessage;
use metriscope_msgs::sensor_msgs::Image;
use metriscope_msgs::std_msgs::{Header, String as RosString};

fn image(i: u32) -> Image {
    Image {
        header: Header::new(i64::from(i) * 40_000_000, "camera_optical_frame"),
        height: 4,
        width: 5,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 15,
        // Varying bytes so chunks do not compress to nothing.
        data: (0..60).map(|k| ((k * 7 + i * 13) % 251) as u8).collect(),
    }
}

fn write_bag(path: &std::path::Path, n: u32) {
    let mut w = BagWriter::create(path).expect("create");
    for i in 0..n {
        let t = 1_000_000_000 + u64::from(i) * 40_000_000;
        w.write("/camera/image_raw", t, &image(i), OfferedQos::SENSOR_DATA)
            .expect("write image");
        if i % 10 == 0 {
            let s = RosString {
                data: format!("tick {i}"),
            };
            w.write("/note", t + 1, &s, OfferedQos::DEFAULT)
                .expect("write");
        }
    }
    assert_eq!(w.finish().expect("finish"), u64::from(n + n.div_ceil(10)));
}

#[test]
fn file_round_trip_preserves_everything() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("a.mcap");
    write_bag(&path, 50);
    let msgs: Vec<_> = BagReader::open(&path)
        .expect("open")
        .collect::<Result<_, _>>()
        .expect("read");
    assert_eq!(msgs.len(), 55);
    let images: Vec<Image> = msgs
        .iter()
        .filter(|m| m.topic.name == "/camera/image_raw")
        .map(|m| m.decode().expect("decode"))
        .collect();
    assert_eq!(images.len(), 50);
    for (i, img) in images.iter().enumerate() {
        assert_eq!(*img, image(i as u32));
    }
    let first = &msgs[0];
    assert_eq!(first.topic.type_name, "sensor_msgs/msg/Image");
    assert_eq!(first.topic.encoding, "cdr");
    assert_eq!(first.topic.definition, Image::full_definition());
    assert_eq!(first.topic.offered_qos, vec![OfferedQos::SENSOR_DATA]);
    assert_eq!(first.log_time, 1_000_000_000);
    assert_eq!(first.publish_time, 1_000_000_000);

    let info = bag_info(&path).expect("info");
    assert!(info.damage.is_none());
    assert_eq!(info.message_count, 55);
    assert_eq!(info.topics["/camera/image_raw"].count, 50);
    assert_eq!(info.topics["/note"].type_name, "std_msgs/msg/String");
    assert_eq!(info.duration_ns(), 49 * 40_000_000 + 1 - 1);
}

#[test]
fn directory_layout_is_rosbag2s() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("rec");
    write_bag(&path, 12);
    assert!(path.join("rec_0.mcap").is_file());
    let yaml = std::fs::read_to_string(path.join("metadata.yaml")).expect("metadata.yaml");
    assert!(yaml.contains("storage_identifier: mcap"), "{yaml}");
    assert!(yaml.contains("message_count: 14"), "{yaml}");
    assert!(yaml.contains("- rec_0.mcap"), "{yaml}");
    assert_eq!(bag_info(&path).expect("info").message_count, 14);
    // Recording into an existing directory is refused, as ros2 bag does.
    let err = BagWriter::create(&path).expect_err("existing dir accepted");
    assert!(err.to_string().contains("already exists"), "{err}");
}

#[test]
fn truncated_bag_reads_up_to_the_damage_and_says_where() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("full.mcap");
    // Small chunks so a cut leaves complete chunks before it.
    let mut w = BagWriter::with_options(
        &path,
        metriscope_bag::WriterOptions {
            chunk_size: 2048,
            ..Default::default()
        },
    )
    .expect("create");
    for i in 0..200 {
        w.write(
            "/camera/image_raw",
            1 + u64::from(i),
            &image(i),
            OfferedQos::SENSOR_DATA,
        )
        .expect("write");
    }
    w.finish().expect("finish");
    let bytes = std::fs::read(&path).expect("read");
    let mut cuts: Vec<usize> = (1..40).map(|k| bytes.len() * k / 40).collect();
    cuts.extend([9, 20, bytes.len() - 1]);
    for cut in cuts {
        let cut_path = dir.path().join(format!("cut_{cut}.mcap"));
        std::fs::write(&cut_path, &bytes[..cut]).expect("write cut");
        let mut good = 0u64;
        let mut err = None;
        for item in BagReader::open(&cut_path).expect("open cut") {
            match item {
                Ok(m) => {
                    let img: Image = m.decode().expect("delivered messages are intact");
                    assert_eq!(img, image(good as u32));
                    good += 1;
                }
                Err(e) => {
                    err = Some(e);
                    break;
                }
            }
        }
        match err {
            Some(BagError::Damaged {
                offset,
                file_len,
                messages_read,
                ref reason,
                ..
            }) => {
                assert_eq!(file_len, cut as u64);
                assert!(offset <= file_len);
                assert_eq!(messages_read, good);
                assert!(!reason.is_empty());
                let text = err.as_ref().map(|e| e.to_string()).unwrap_or_default();
                assert!(text.contains(&format!("of {cut}")), "{text}");
            }
            // Cutting inside the summary section leaves every message readable and the end
            // magic missing: that is damage too.
            other => panic!("cut at {cut}: expected damage, got {other:?} after {good}"),
        }
        // Most of the bag before a cut in the data section is recovered.
        if cut > bytes.len() / 2 && cut < bytes.len() * 3 / 4 {
            assert!(good > 50, "cut at {cut}: only {good} messages recovered");
        }
        let info = bag_info(&cut_path).expect("info of cut");
        assert!(info.damage.is_some());
        assert_eq!(info.message_count, good);
    }
}

#[test]
fn not_a_bag_is_a_clear_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("x.mcap");
    std::fs::write(&path, b"hello world, not an mcap").expect("write");
    let err = BagReader::open(&path).expect_err("accepted");
    assert!(err.to_string().contains("no MCAP magic"), "{err}");
    let err = BagReader::open(dir.path().join("missing.mcap")).expect_err("accepted");
    assert!(err.to_string().contains("missing.mcap"), "{err}");
}

#[test]
fn merge_orders_by_log_time() {
    let dir = tempfile::tempdir().expect("tmp");
    let a = dir.path().join("a.mcap");
    let b = dir.path().join("b.mcap");
    let mut wa = BagWriter::create(&a).expect("a");
    let mut wb = BagWriter::create(&b).expect("b");
    for i in 0..20u64 {
        let s = RosString {
            data: i.to_string(),
        };
        if i % 3 == 0 {
            wb.write("/b", i * 10, &s, OfferedQos::DEFAULT).expect("b");
        } else {
            wa.write("/a", i * 10, &s, OfferedQos::DEFAULT).expect("a");
        }
    }
    wa.finish().expect("a");
    wb.finish().expect("b");
    let merged: Vec<_> = MergedReader::open(&[a, b])
        .expect("merge")
        .map(|m| m.expect("msg"))
        .collect();
    let values: Vec<String> = merged
        .iter()
        .map(|m| m.decode::<RosString>().expect("decode").data)
        .collect();
    let expected: Vec<String> = (0..20).map(|i: u32| i.to_string()).collect();
    assert_eq!(values, expected);
}
