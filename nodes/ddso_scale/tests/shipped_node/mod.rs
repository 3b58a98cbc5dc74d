//! The `ddso_scale` binary as the node tests run it.

use std::path::Path;
use std::process::Command;

/// The node offline from `input` to `output` with the shipped params file
/// (`launch_configs/ddso_scale.params.yaml`); a test adds its `-p` overrides.
pub fn shipped_node(input: &Path, output: &Path) -> Command {
    let params =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch_configs/ddso_scale.params.yaml");
    let mut c = Command::new(env!("CARGO_BIN_EXE_ddso_scale"));
    c.arg("--input")
        .arg(input)
        .arg("--output")
        .arg(output)
        .args(["--ros-args", "--params-file"])
        .arg(params);
    c
}
