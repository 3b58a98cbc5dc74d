//! What the whole-graph tests share: the repository, the workspace's binaries.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .expect("repository root")
}

/// A workspace binary, next to this test's own (`target/<profile>/`); `cargo test
/// --workspace` builds them all before running any test.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    let p = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>")
        .join(name);
    assert!(
        p.is_file(),
        "{} is not built: run the test command (scripts/test.sh), which builds every binary first",
        p.display()
    );
    p
}

/// `metriscope eval ARGS --json JSON`: its table on stderr (shown with --nocapture), the
/// JSON it wrote.
pub fn eval(args: &[&str], json: &Path) -> serde_json::Value {
    let o = Command::new(bin("metriscope"))
        .arg("eval")
        .args(args)
        .arg("--json")
        .arg(json)
        .output()
        .expect("metriscope eval");
    assert!(
        o.status.success(),
        "eval {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    eprintln!("{}", String::from_utf8_lossy(&o.stdout));
    serde_json::from_str(&std::fs::read_to_string(json).expect("json")).expect("json")
}
