//! Helpers shared by the CLI's integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use metriscope_bag::{BagWriter, OfferedQos};
use metriscope_msgs::samples;

pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("repo root")
        .to_owned()
}

/// The Python of the test venv (`METRISCOPE_PYTHON`, else `.venv/bin/python`), which has
/// rosbags, mcap, mcap-ros2-support and cyclonedds. `scripts/test.sh` creates it.
pub fn python() -> PathBuf {
    let p = std::env::var_os("METRISCOPE_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv/bin/python"));
    assert!(
        p.exists(),
        "{} not found: run scripts/test.sh, which creates the Python venv the interop tests need",
        p.display()
    );
    p
}

pub fn run_python(script: &str, args: &[&str]) -> Output {
    Command::new(python())
        .arg(repo_root().join("tests/interop").join(script))
        .args(args)
        .env("PYTHONUNBUFFERED", "1")
        .output()
        .expect("running python")
}

pub fn metriscope() -> Command {
    Command::new(env!("CARGO_BIN_EXE_metriscope"))
}

pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Every sample on `/sample/<key>`, three times each, through our bag writer.
pub fn write_sample_bag(path: &Path) {
    let mut w = BagWriter::create(path).expect("create");
    let t0 = 1_700_000_000_000_000_000u64;
    for i in 0..3u64 {
        for (j, s) in samples::all().iter().enumerate() {
            let id = w
                .add_topic(
                    &s.topic,
                    &s.type_name,
                    &s.definition,
                    &[OfferedQos::DEFAULT],
                )
                .expect("topic");
            let t = t0 + i * 10_000_000 + j as u64;
            w.write_raw(id, t, t, &s.cdr).expect("write");
        }
    }
    w.finish().expect("finish");
}
