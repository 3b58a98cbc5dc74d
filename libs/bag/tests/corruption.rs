//! Damage inside a bag, not only at its end: flipped bytes in a zstd chunk, a bad chunk
//! CRC, a bogus record length, a schema record whose fields do not parse. Each time every
//! message of the chunks before the damaged record is delivered intact, the error names
//! the record kind and the offset where that record starts, and nothing panics.

use metriscope_bag::{BagError, BagReader, BagWriter, OfferedQos, WriterOptions};
use metriscope_msgs::sensor_msgs::Image;

fn image(i: u32) -> Image {
    Image {
        height: 4,
        width: 8,
        encoding: "rgb8".into(),
        step: 24,
        data: (0..96).map(|k| ((k * 7 + i * 13) % 251) as u8).collect(),
        ..Default::default()
    }
}

/// A chunk record of the file: where it starts, where its compressed records are, and
/// the log time of its first message (message i is logged at 1 + i).
#[derive(Debug, Clone, Copy)]
struct Chunk {
    offset: usize,
    body: usize,
    body_len: usize,
    first_log_time: u64,
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

/// The chunk records of an MCAP file (opcode 0x06), walking the top-level records.
fn chunks(b: &[u8]) -> Vec<Chunk> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= b.len() {
        let (op, len) = (b[at], u64_at(b, at + 1) as usize);
        if op == 0x06 {
            out.push(Chunk {
                offset: at,
                body: at + 9,
                body_len: len,
                first_log_time: u64_at(b, at + 9),
            });
        }
        if op == 0x02 {
            break;
        }
        at += 9 + len;
    }
    out
}

/// Field offsets inside a chunk body: start, end, uncompressed size, CRC, then the
/// compression string and the records.
const CRC_AT: usize = 24;
fn records_at(b: &[u8], c: &Chunk) -> (usize, usize) {
    let comp_len = u32::from_le_bytes(b[c.body + 28..c.body + 32].try_into().expect("4")) as usize;
    let len_at = c.body + 32 + comp_len;
    (len_at + 8, u64_at(b, len_at) as usize)
}

fn bag(dir: &std::path::Path) -> (std::path::PathBuf, Vec<u8>) {
    let path = dir.join("clean.mcap");
    let mut w = BagWriter::with_options(
        &path,
        WriterOptions {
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
    (path, bytes)
}

/// Reads `bytes` as a bag: the messages delivered (checked intact) and the error.
fn read(dir: &std::path::Path, name: &str, bytes: &[u8]) -> (u64, BagError) {
    let path = dir.join(name);
    std::fs::write(&path, bytes).expect("write");
    let mut good = 0u64;
    for item in BagReader::open(&path).expect("open") {
        match item {
            Ok(m) => {
                let img: Image = m.decode().expect("delivered messages are intact");
                assert_eq!(img, image(good as u32), "{name}: message {good}");
                assert_eq!(m.log_time, 1 + good);
                good += 1;
            }
            Err(e) => return (good, e),
        }
    }
    panic!("{name}: the damage went unnoticed ({good} messages read)");
}

fn expect_damage(name: &str, (good, e): (u64, BagError), record: &str, offset: usize, before: u64) {
    let text = e.to_string();
    match e {
        BagError::Damaged {
            offset: at,
            record: ref kind,
            messages_read,
            ..
        } => {
            assert_eq!(kind, record, "{name}: {text}");
            assert_eq!(at, offset as u64, "{name}: {text}");
            assert_eq!(messages_read, good, "{name}");
            assert_eq!(
                good, before,
                "{name}: every message before the damage: {text}"
            );
            assert!(
                text.contains(&format!("damaged at byte {offset}")),
                "{text}"
            );
            assert!(text.contains(&format!("in the {record} record")), "{text}");
        }
        other => panic!("{name}: {other}"),
    }
}

#[test]
fn damage_inside_the_file_is_found_and_located() {
    let dir = tempfile::tempdir().expect("tmp");
    let (clean_path, clean) = bag(dir.path());
    let mut n = 0;
    for m in BagReader::open(&clean_path).expect("open") {
        m.expect("the clean bag reads");
        n += 1;
    }
    assert_eq!(n, 200);
    let cs = chunks(&clean);
    assert!(cs.len() >= 8, "{} chunks", cs.len());
    let c = cs[cs.len() / 2];
    let before = c.first_log_time - 1;

    // 64 flipped bytes in the middle of the chunk's zstd data.
    let mut b = clean.clone();
    let (rec, rec_len) = records_at(&b, &c);
    let mid = rec + rec_len / 2 - 32;
    for x in &mut b[mid..mid + 64] {
        *x ^= 0xA5;
    }
    let got = read(dir.path(), "flipped.mcap", &b);
    assert!(
        got.1.to_string().contains("decompress") || got.1.to_string().contains("CRC"),
        "{}",
        got.1
    );
    expect_damage("flipped", got, "chunk", c.offset, before);

    // The chunk's CRC field off by one bit: the data decompresses, the CRC says no.
    let mut b = clean.clone();
    b[c.body + CRC_AT] ^= 0x01;
    let got = read(dir.path(), "crc.mcap", &b);
    assert!(got.1.to_string().contains("CRC mismatch"), "{}", got.1);
    expect_damage("crc", got, "chunk", c.offset, before);

    // A bogus record length: the chunk claims 2⁴⁰ bytes.
    let mut b = clean.clone();
    b[c.offset + 1..c.offset + 9].copy_from_slice(&(1u64 << 40).to_le_bytes());
    let got = read(dir.path(), "length.mcap", &b);
    assert!(got.1.to_string().contains("bogus length"), "{}", got.1);
    expect_damage("length", got, "chunk", c.offset, before);

    // A schema record whose name claims more bytes than the record has, in the first
    // chunk, re-compressed with a correct CRC (so only the schema is wrong).
    let first = cs[0];
    let (rec, rec_len) = records_at(&clean, &first);
    let mut data = zstd::decode_all(&clean[rec..rec + rec_len]).expect("decompress");
    assert_eq!(data[0], 0x03, "the first chunk starts with the schema");
    // Schema body: id u16, then the name's u32 length.
    data[9 + 2..9 + 6].copy_from_slice(&10_000u32.to_le_bytes());
    let packed = zstd::encode_all(&data[..], 3).expect("compress");
    let mut body = clean[first.body..rec - 8].to_vec();
    body[CRC_AT..CRC_AT + 4].copy_from_slice(&crc32fast::hash(&data).to_le_bytes());
    body.extend_from_slice(&(packed.len() as u64).to_le_bytes());
    body.extend_from_slice(&packed);
    let mut b = clean[..first.offset].to_vec();
    b.push(0x06);
    b.extend_from_slice(&(body.len() as u64).to_le_bytes());
    b.extend_from_slice(&body);
    b.extend_from_slice(&clean[first.body + first.body_len..]);
    let got = read(dir.path(), "schema.mcap", &b);
    assert!(got.1.to_string().contains("schema name"), "{}", got.1);
    expect_damage("schema", got, "schema (inside a chunk)", first.offset, 0);
}

/// A message whose CDR is short: the container is intact, so every message is delivered,
/// but it does not decode (the error names the type), and `bag_info` reports it by topic,
/// place and log time while still counting everything.
#[test]
fn a_short_cdr_message_is_named_by_bag_info() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("short.mcap");
    let mut w = BagWriter::create(&path).expect("create");
    for i in 0..10u32 {
        w.write(
            "/camera/image_raw",
            1 + u64::from(i),
            &image(i),
            OfferedQos::SENSOR_DATA,
        )
        .expect("write");
    }
    let full = metriscope_msgs::to_cdr(&image(10)).expect("cdr");
    let topic = w.topic_id("/camera/image_raw").expect("topic");
    w.write_raw(topic, 11, 11, &full[..full.len() / 2])
        .expect("write");
    w.write("/camera/image_raw", 12, &image(11), OfferedQos::SENSOR_DATA)
        .expect("write");
    w.finish().expect("finish");

    let msgs: Vec<_> = BagReader::open(&path)
        .expect("open")
        .map(|m| m.expect("the container is intact"))
        .collect();
    assert_eq!(msgs.len(), 12);
    let e = msgs[10].decode::<Image>().expect_err("short CDR decoded");
    assert!(e.to_string().contains("sensor_msgs/msg/Image"), "{e}");
    assert_eq!(msgs[11].decode::<Image>().expect("after it"), image(11));

    let info = metriscope_bag::bag_info(&path).expect("info");
    assert_eq!(info.message_count, 12);
    match info.damage {
        Some(BagError::BadMessage {
            ref topic,
            index,
            log_time,
            ..
        }) => {
            assert_eq!(
                (topic.as_str(), index, log_time),
                ("/camera/image_raw", 10, 11)
            );
            let text = info
                .damage
                .as_ref()
                .map(ToString::to_string)
                .unwrap_or_default();
            assert!(
                text.contains("does not decode") && text.contains("Image"),
                "{text}"
            );
        }
        other => panic!("{other:?}"),
    }
}
