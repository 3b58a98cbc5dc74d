//! Offline mode: the same callbacks over bags, deterministic, remaps and params applied.

use std::path::Path;

use metriscope_bag::{BagReader, BagWriter, OfferedQos};
use metriscope_msgs::sensor_msgs::JointState;
use metriscope_msgs::std_msgs::String as RosString;
use metriscope_node_kit::{Node, Qos, Shutdown, run_with_shutdown};

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

/// A node that shouts what it hears on `chatter` (with a suffix parameter) and rejects
/// empty strings.
fn shout(node: &mut Node) -> anyhow::Result<()> {
    let suffix: String = node.param("suffix", "!".to_owned())?;
    let out = node.publisher::<RosString>("shout", Qos::RELIABLE)?;
    // Published during setup: written at the first input's log time.
    out.publish(RosString {
        data: "hello".into(),
    })?;
    node.subscribe::<RosString, _>("chatter", Qos::RELIABLE, move |m| {
        anyhow::ensure!(!m.data.is_empty(), "empty message");
        out.publish(RosString {
            data: format!("{}{suffix}", m.data.to_uppercase()),
        })
    })
}

fn input_bag(path: &Path) {
    let mut w = BagWriter::create(path).expect("create");
    for (i, text) in ["a", "", "b", "c"].iter().enumerate() {
        let t = 1_000 + i as u64 * 10;
        w.write(
            "/ns/chatter",
            t,
            &RosString {
                data: text.to_string(),
            },
            OfferedQos::DEFAULT,
        )
        .expect("write");
        // A topic nobody subscribes to is ignored.
        w.write(
            "/joint_states",
            t + 1,
            &JointState::default(),
            OfferedQos::SENSOR_DATA,
        )
        .expect("write");
    }
    w.finish().expect("finish");
}

fn read_strings(path: &Path) -> Vec<(String, u64, String)> {
    BagReader::open(path)
        .expect("open")
        .map(|m| {
            let m = m.expect("msg");
            let v: RosString = m.decode().expect("decode");
            (m.topic.name.clone(), m.log_time, v.data)
        })
        .collect()
}

#[test]
fn offline_run_uses_the_same_callbacks() {
    let dir = tempfile::tempdir().expect("tmp");
    let input = dir.path().join("in.mcap");
    let output = dir.path().join("out.mcap");
    let params = dir.path().join("params.yaml");
    input_bag(&input);
    std::fs::write(
        &params,
        "/ns/shouter:\n  ros__parameters:\n    suffix: \"?!\"\n",
    )
    .expect("params");
    let args = s(&[
        "shout",
        "--input",
        input.to_str().expect("utf8"),
        "--output",
        output.to_str().expect("utf8"),
        "--ros-args",
        "-r",
        "__node:=shouter",
        "-r",
        "__ns:=/ns",
        "-r",
        "shout:=/loud",
        "--params-file",
        params.to_str().expect("utf8"),
    ]);
    let summary = run_with_shutdown("shout", &args, Shutdown::never(), shout).expect("run");
    assert_eq!(summary.messages_in, 4);
    assert_eq!(summary.rejected, 1);
    assert_eq!(summary.messages_out, 4);
    let out = read_strings(&output);
    assert_eq!(
        out,
        vec![
            ("/loud".to_owned(), 1_000, "hello".to_owned()),
            ("/loud".to_owned(), 1_000, "A?!".to_owned()),
            ("/loud".to_owned(), 1_020, "B?!".to_owned()),
            ("/loud".to_owned(), 1_030, "C?!".to_owned()),
        ]
    );

    // Deterministic: a second run gives the same messages.
    let output2 = dir.path().join("out2.mcap");
    let mut args2 = args.clone();
    args2[4] = output2.to_str().expect("utf8").to_owned();
    run_with_shutdown("shout", &args2, Shutdown::never(), shout).expect("run 2");
    assert_eq!(read_strings(&output2), out);
}

#[test]
fn offline_mode_reports_bad_usage_and_bad_input() {
    let dir = tempfile::tempdir().expect("tmp");
    let input = dir.path().join("in.mcap");
    input_bag(&input);
    let inp = input.to_str().expect("utf8");

    let err = run_with_shutdown(
        "shout",
        &s(&["shout", "--input", inp]),
        Shutdown::never(),
        shout,
    )
    .expect_err("no output accepted");
    assert!(err.to_string().contains("--output"), "{err}");

    // A wrongly typed parameter is an error naming it.
    let out = dir.path().join("o.mcap");
    let err = run_with_shutdown(
        "shout",
        &s(&[
            "shout",
            "--input",
            inp,
            "--output",
            out.to_str().expect("utf8"),
            "--ros-args",
            "-p",
            "suffix:=3",
        ]),
        Shutdown::never(),
        shout,
    )
    .expect_err("int for string accepted");
    assert!(format!("{err:#}").contains("`suffix`"), "{err:#}");

    // A truncated input: what came before the damage is processed and written, and the run
    // fails with the offset.
    let bytes = std::fs::read(&input).expect("read");
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).expect("write");
    let out = dir.path().join("o2.mcap");
    let err = run_with_shutdown(
        "shout",
        &s(&[
            "shout",
            "--input",
            cut.to_str().expect("utf8"),
            "--output",
            out.to_str().expect("utf8"),
        ]),
        Shutdown::never(),
        shout,
    )
    .expect_err("damage ignored");
    let text = format!("{err:#}");
    assert!(text.contains("damaged at byte"), "{text}");
    assert!(
        BagReader::open(&out)
            .expect("output finalised")
            .all(|m| m.is_ok())
    );

    // Damage inside the file (64 bytes flipped in its chunk's compressed data, which no
    // truncation check sees): the run fails naming the chunk and where it starts, and the
    // output is still a readable bag.
    let mut flipped = bytes.clone();
    let len_at = |at: usize| {
        u64::from_le_bytes(flipped[at + 1..at + 9].try_into().expect("8 bytes")) as usize
    };
    let mut chunk = 8;
    while flipped[chunk] != 0x06 {
        chunk += 9 + len_at(chunk);
    }
    let mid = chunk + 9 + len_at(chunk) / 2;
    for b in &mut flipped[mid..mid + 64] {
        *b ^= 0x5A;
    }
    let bad = dir.path().join("flipped.mcap");
    std::fs::write(&bad, &flipped).expect("write");
    let out = dir.path().join("o3.mcap");
    let err = run_with_shutdown(
        "shout",
        &s(&[
            "shout",
            "--input",
            bad.to_str().expect("utf8"),
            "--output",
            out.to_str().expect("utf8"),
        ]),
        Shutdown::never(),
        shout,
    )
    .expect_err("flipped bytes ignored");
    let text = format!("{err:#}");
    assert!(
        text.contains(&format!("damaged at byte {chunk} ")) && text.contains("in the chunk record"),
        "{text}"
    );
    assert!(
        BagReader::open(&out)
            .expect("output finalised")
            .all(|m| m.is_ok())
    );
}

/// A message whose CDR is short is rejected by name, and the run goes on with the rest
/// (a node never dies because of one bad message).
#[test]
fn a_short_cdr_message_is_rejected_and_the_rest_processed() {
    let dir = tempfile::tempdir().expect("tmp");
    let input = dir.path().join("short.mcap");
    let mut w = BagWriter::create(&input).expect("create");
    let good = |t: &str| RosString { data: t.into() };
    w.write("/chatter", 1_000, &good("a"), OfferedQos::DEFAULT)
        .expect("write");
    let full = metriscope_msgs::to_cdr(&good("a long enough text")).expect("cdr");
    let topic = w.topic_id("/chatter").expect("topic");
    w.write_raw(topic, 1_010, 1_010, &full[..9]).expect("write");
    w.write("/chatter", 1_020, &good("b"), OfferedQos::DEFAULT)
        .expect("write");
    w.finish().expect("finish");
    let output = dir.path().join("out.mcap");
    let summary = run_with_shutdown(
        "shout",
        &s(&[
            "shout",
            "--input",
            input.to_str().expect("utf8"),
            "--output",
            output.to_str().expect("utf8"),
        ]),
        Shutdown::never(),
        shout,
    )
    .expect("one bad message is not fatal");
    assert_eq!((summary.messages_in, summary.rejected), (3, 1));
    // The node's greeting, then the two good messages shouted.
    let texts: Vec<String> = read_strings(&output).into_iter().map(|m| m.2).collect();
    assert_eq!(texts, ["hello", "A!", "B!"]);
}

#[test]
fn a_node_that_publishes_nothing_runs_offline_without_output() {
    let dir = tempfile::tempdir().expect("tmp");
    let input = dir.path().join("in.mcap");
    input_bag(&input);
    let args = s(&[
        "listen",
        "--input",
        input.to_str().expect("utf-8"),
        "--ros-args",
        "-r",
        "__ns:=/ns",
    ]);
    let heard = std::rc::Rc::new(std::cell::RefCell::new(Vec::new()));
    let h = heard.clone();
    let summary = run_with_shutdown("listen", &args, Shutdown::never(), move |node| {
        node.subscribe::<RosString, _>("chatter", Qos::RELIABLE, move |m| {
            h.borrow_mut().push(m.data);
            Ok(())
        })
    })
    .expect("a subscriber-only node needs no --output");
    assert_eq!(*heard.borrow(), vec!["a", "", "b", "c"]);
    assert_eq!(summary.messages_in, 4);
    assert_eq!(summary.messages_out, 0);
    // One that publishes is told to give --output, by topic.
    let err = run_with_shutdown("shout", &args, Shutdown::never(), shout)
        .expect_err("a publisher needs --output");
    let text = format!("{err:#}");
    assert!(
        text.contains("--output") && text.contains("/ns/shout"),
        "{text}"
    );
}
