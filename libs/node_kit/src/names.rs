//! ROS 2 name resolution and remapping (rcl semantics), which ros2-client leaves to us.

use crate::ros_args::Remap;

/// Why a name is not a valid ROS 2 name.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("`{name}` is not a valid ROS 2 {what}: {reason}")]
pub struct NameError {
    pub name: String,
    pub what: &'static str,
    pub reason: &'static str,
}

fn check_tokens(name: &str, what: &'static str) -> Result<(), NameError> {
    let err = |reason| NameError {
        name: name.to_owned(),
        what,
        reason,
    };
    let body = name.strip_prefix('/').unwrap_or(name);
    if body.is_empty() {
        return if what == "namespace" {
            Ok(())
        } else {
            Err(err("it is empty"))
        };
    }
    for token in body.split('/') {
        if token.is_empty() {
            return Err(err("it has an empty token (`//` or a trailing `/`)"));
        }
        if !token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(err("tokens may hold only letters, digits and `_`"));
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return Err(err("a token may not start with a digit"));
        }
    }
    Ok(())
}

/// Checks a node name (one token, no `/`).
pub fn validate_node_name(name: &str) -> Result<(), NameError> {
    if name.contains('/') {
        return Err(NameError {
            name: name.to_owned(),
            what: "node name",
            reason: "it may not contain `/`",
        });
    }
    check_tokens(name, "node name")
}

/// Normalises a namespace to an absolute one (`left` → `/left`, `` → `/`).
pub fn normalize_namespace(ns: &str) -> Result<String, NameError> {
    let abs = if ns.starts_with('/') {
        ns.to_owned()
    } else {
        format!("/{ns}")
    };
    let abs = if abs.len() > 1 {
        abs.trim_end_matches('/').to_owned()
    } else {
        abs
    };
    check_tokens(&abs, "namespace")?;
    Ok(abs)
}

/// Expands a topic name for a node: absolute names stay, `~/x` is private to the node,
/// anything else is relative to the namespace.
pub fn expand(name: &str, namespace: &str, node: &str) -> Result<String, NameError> {
    let join = |a: &str, b: &str| {
        if a == "/" {
            format!("/{b}")
        } else {
            format!("{a}/{b}")
        }
    };
    let full = if name.starts_with('/') {
        name.to_owned()
    } else if let Some(rest) = name.strip_prefix('~') {
        let private = join(namespace, node);
        let rest = rest.strip_prefix('/').unwrap_or(rest);
        if rest.is_empty() {
            private
        } else {
            join(&private, rest)
        }
    } else {
        join(namespace, name)
    };
    check_tokens(&full, "topic name")?;
    Ok(full)
}

/// Resolves a topic name: expand, then apply the first matching remap rule (rcl applies
/// the first rule that matches; node-specific rules only for that node).
pub fn resolve(
    name: &str,
    namespace: &str,
    node: &str,
    remaps: &[Remap],
) -> Result<String, NameError> {
    let expanded = expand(name, namespace, node)?;
    for r in remaps {
        if r.node.as_deref().is_some_and(|n| n != node) {
            continue;
        }
        if expand(&r.from, namespace, node)? == expanded {
            return expand(&r.to, namespace, node);
        }
    }
    Ok(expanded)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expansion() {
        assert_eq!(expand("/a/b", "/ns", "n").as_deref(), Ok("/a/b"));
        assert_eq!(expand("a", "/ns", "n").as_deref(), Ok("/ns/a"));
        assert_eq!(expand("a", "/", "n").as_deref(), Ok("/a"));
        assert_eq!(expand("~/a", "/ns", "n").as_deref(), Ok("/ns/n/a"));
        assert_eq!(expand("~", "/", "n").as_deref(), Ok("/n"));
        assert!(expand("a//b", "/", "n").is_err());
        assert!(expand("1a", "/", "n").is_err());
        assert_eq!(normalize_namespace("left/").as_deref(), Ok("/left"));
        assert_eq!(normalize_namespace("").as_deref(), Ok("/"));
        assert!(validate_node_name("a/b").is_err());
    }

    #[test]
    fn remapping() {
        let remaps = vec![
            Remap {
                node: Some("other".into()),
                from: "image".into(),
                to: "/x".into(),
            },
            Remap {
                node: None,
                from: "image".into(),
                to: "/camera/image_raw".into(),
            },
            Remap {
                node: None,
                from: "/abs".into(),
                to: "rel".into(),
            },
        ];
        assert_eq!(
            resolve("image", "/", "me", &remaps).as_deref(),
            Ok("/camera/image_raw")
        );
        assert_eq!(resolve("image", "/", "other", &remaps).as_deref(), Ok("/x"));
        assert_eq!(
            resolve("/abs", "/ns", "me", &remaps).as_deref(),
            Ok("/ns/rel")
        );
        assert_eq!(resolve("/keep", "/", "me", &remaps).as_deref(), Ok("/keep"));
    }
}
