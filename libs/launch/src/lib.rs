//! `metriscope launch`: runs a node graph from a ROS 2 YAML launch file, each node its own
//! process with the `--ros-args` launch_ros would give it. [`describe`] reads the file
//! (no processes), [`supervise::run`] starts and supervises what it describes.

pub mod describe;
pub mod subst;
pub mod supervise;

pub use describe::{ArgDecl, LaunchError, Output, Plan, ProcessSpec, describe};
pub use subst::{Packages, SubstError};
pub use supervise::{ProcessEnd, RunOptions, RunReport, StopSignals, run};

/// Splits `name:=value` launch arguments from the command line.
pub fn parse_launch_args(args: &[String]) -> Result<Vec<(String, String)>, String> {
    args.iter()
        .map(|a| match a.split_once(":=") {
            Some((k, v)) if !k.is_empty() => Ok((k.to_owned(), v.to_owned())),
            _ => Err(format!(
                "launch argument `{a}` is not of the form name:=value"
            )),
        })
        .collect()
}
