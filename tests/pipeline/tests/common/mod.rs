//! What the whole-graph tests share: the repository, the workspace's binaries.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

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
