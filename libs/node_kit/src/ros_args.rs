//! The `--ros-args` that `ros2 run` and `ros2 launch` pass to a node
//! (`<exe> [args] --ros-args -r __node:=N -r __ns:=/ns --params-file F -p k:=v -r a:=b`).
//! ros2-client parses none of them, so every metriscope node does it here.

use std::path::PathBuf;

use crate::params::ParamValue;

/// One `-r from:=to` rule; `node` is set for `node:from:=to` (applies to that node only).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Remap {
    pub node: Option<String>,
    pub from: String,
    pub to: String,
}

/// Parsed ROS arguments. Later rules win, as in rcl.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RosArgs {
    pub remaps: Vec<Remap>,
    pub node_name: Option<String>,
    pub namespace: Option<String>,
    /// `-p name:=value` in order.
    pub params: Vec<(String, ParamValue)>,
    pub params_files: Vec<PathBuf>,
    /// `--log-level [logger:=]level`, the last given.
    pub log_level: Option<String>,
}

/// Why the ROS arguments could not be parsed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RosArgsError {
    #[error("--ros-args: `{flag}` needs a value")]
    MissingValue { flag: String },
    #[error("--ros-args: `{flag} {value}` is not of the form name:=value")]
    NotAssignment { flag: String, value: String },
    #[error(
        "--ros-args: unknown argument `{0}` (supported: -r/--remap, -p/--param, --params-file, --log-level, -e/--enclave, --disable-rosout-logs, --disable-stdout-logs, --disable-external-lib-logs)"
    )]
    Unknown(String),
    #[error("--ros-args: parameter `{name}`: {reason}")]
    BadParam { name: String, reason: String },
}

/// Splits a command line into the node's own arguments and its ROS arguments. ROS
/// arguments run from each `--ros-args` to the next `--` (or the end), as in rcl; several
/// `--ros-args` blocks are allowed.
pub fn split_args(args: &[String]) -> Result<(Vec<String>, RosArgs), RosArgsError> {
    let mut own = Vec::new();
    let mut ros = RosArgs::default();
    let mut i = 0;
    while i < args.len() {
        if args[i] != "--ros-args" {
            own.push(args[i].clone());
            i += 1;
            continue;
        }
        i += 1;
        while i < args.len() && args[i] != "--" && args[i] != "--ros-args" {
            let flag = args[i].as_str();
            let mut value = || -> Result<String, RosArgsError> {
                i += 1;
                args.get(i)
                    .cloned()
                    .ok_or_else(|| RosArgsError::MissingValue {
                        flag: flag.to_owned(),
                    })
            };
            match flag {
                "-r" | "--remap" => {
                    let v = value()?;
                    let (lhs, to) = assignment(flag, &v)?;
                    match lhs.as_str() {
                        "__node" | "__name" => ros.node_name = Some(to),
                        "__ns" => ros.namespace = Some(to),
                        _ => {
                            // `node:from` targets one node; a leading `/` or `~` cannot
                            // be a node prefix.
                            let (node, from) = match lhs.split_once(':') {
                                Some((n, f)) if !n.is_empty() => (Some(n.to_owned()), f.to_owned()),
                                _ => (None, lhs.clone()),
                            };
                            ros.remaps.push(Remap { node, from, to });
                        }
                    }
                }
                "-p" | "--param" => {
                    let v = value()?;
                    let (name, text) = assignment(flag, &v)?;
                    let value =
                        ParamValue::parse_cli(&text).map_err(|reason| RosArgsError::BadParam {
                            name: name.clone(),
                            reason,
                        })?;
                    ros.params.push((name, value));
                }
                "--params-file" => ros.params_files.push(PathBuf::from(value()?)),
                "--log-level" => ros.log_level = Some(value()?),
                "-e" | "--enclave" => {
                    value()?;
                }
                "--disable-rosout-logs"
                | "--enable-rosout-logs"
                | "--disable-stdout-logs"
                | "--enable-stdout-logs"
                | "--disable-external-lib-logs"
                | "--enable-external-lib-logs" => {}
                other => return Err(RosArgsError::Unknown(other.to_owned())),
            }
            i += 1;
        }
        if i < args.len() && args[i] == "--" {
            i += 1;
        }
    }
    Ok((own, ros))
}

fn assignment(flag: &str, v: &str) -> Result<(String, String), RosArgsError> {
    match v.split_once(":=") {
        Some((a, b)) if !a.is_empty() => Ok((a.to_owned(), b.to_owned())),
        _ => Err(RosArgsError::NotAssignment {
            flag: flag.to_owned(),
            value: v.to_owned(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn parses_what_ros2_launch_passes() {
        let (own, ros) = split_args(&s(&[
            "--input",
            "a.mcap",
            "--ros-args",
            "-r",
            "__node:=depth",
            "-r",
            "__ns:=/left",
            "--params-file",
            "/tmp/p.yaml",
            "-p",
            "rate:=2.5",
            "-r",
            "/image:=/camera/image_raw",
            "-r",
            "depth:chatter:=talk",
            "--log-level",
            "debug",
            "--",
            "--output",
            "b.mcap",
        ]))
        .expect("parse");
        assert_eq!(own, s(&["--input", "a.mcap", "--output", "b.mcap"]));
        assert_eq!(ros.node_name.as_deref(), Some("depth"));
        assert_eq!(ros.namespace.as_deref(), Some("/left"));
        assert_eq!(ros.params_files, vec![PathBuf::from("/tmp/p.yaml")]);
        assert_eq!(
            ros.params,
            vec![("rate".to_owned(), ParamValue::Double(2.5))]
        );
        assert_eq!(
            ros.remaps,
            vec![
                Remap {
                    node: None,
                    from: "/image".into(),
                    to: "/camera/image_raw".into()
                },
                Remap {
                    node: Some("depth".into()),
                    from: "chatter".into(),
                    to: "talk".into()
                },
            ]
        );
        assert_eq!(ros.log_level.as_deref(), Some("debug"));
    }

    #[test]
    fn bad_arguments_are_named() {
        assert_eq!(
            split_args(&s(&["--ros-args", "-r"])),
            Err(RosArgsError::MissingValue { flag: "-r".into() })
        );
        assert!(matches!(
            split_args(&s(&["--ros-args", "-p", "novalue"])),
            Err(RosArgsError::NotAssignment { .. })
        ));
        assert_eq!(
            split_args(&s(&["--ros-args", "--bogus"])),
            Err(RosArgsError::Unknown("--bogus".into()))
        );
    }
}
