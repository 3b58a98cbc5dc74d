//! Writes `bags/samples.mcap`: every message type metriscope knows, three times each, on
//! `/sample/<type>`, plus 5 s of a 10 Hz `/chatter` and a small `/camera/image_raw` stream
//! for `bag play` demos. Regenerate with
//! `cargo run -p metriscope --example write_sample_bag -- bags/samples.mcap`.

use metriscope_bag::{BagWriter, OfferedQos};
use metriscope_msgs::samples;
use metriscope_msgs::sensor_msgs::Image;
use metriscope_msgs::std_msgs::{Header, String as RosString};

fn main() -> anyhow::Result<()> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "bags/samples.mcap".into());
    let mut w = BagWriter::create(&out)?;
    let t0 = 1_700_000_000_000_000_000u64;
    for i in 0..3u64 {
        for (j, s) in samples::all().iter().enumerate() {
            let id = w.add_topic(
                &s.topic,
                &s.type_name,
                &s.definition,
                &[OfferedQos::DEFAULT],
            )?;
            let t = t0 + i * 10_000_000 + j as u64;
            w.write_raw(id, t, t, &s.cdr)?;
        }
    }
    for k in 0..50u64 {
        let t = t0 + 100_000_000 + k * 100_000_000;
        w.write(
            "/chatter",
            t,
            &RosString {
                data: format!("sample {k}"),
            },
            OfferedQos::DEFAULT,
        )?;
        let img = Image {
            header: Header::new(t as i64, "camera_optical_frame"),
            height: 32,
            width: 40,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 120,
            data: (0..32 * 120)
                .map(|i| ((i as u64 + k * 5) % 256) as u8)
                .collect(),
        };
        w.write("/camera/image_raw", t, &img, OfferedQos::SENSOR_DATA)?;
    }
    let n = w.finish()?;
    println!("wrote {n} messages to {out}");
    Ok(())
}
