//! `ros2msg` schema text, built the way rosbag2 builds it
//! (`rosbag2_cpp/.../local_message_definition_source.cpp`): the type's own `.msg` text,
//! then each dependency not yet emitted, depth first, dependencies of one type in sorted
//! order, each preceded by `"\n" + 80 × "=" + "\nMSG: pkg/Type\n"`.

use std::collections::{BTreeSet, HashSet};

use crate::RosMessage;

/// Field types rosbag2 does not expand.
const PRIMITIVES: &[&str] = &[
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
];

/// A type whose definition is not known.
#[derive(Debug, thiserror::Error)]
pub enum DefinitionError {
    #[error("no message definition is known for `{0}` (known: {1})")]
    Unknown(String, String),
    #[error("message definition of `{0}` nests deeper than {1} levels (a cycle?)")]
    TooDeep(String, usize),
}

/// `pkg/msg/Type` or `pkg/Type` → `pkg/Type`.
fn short_name(type_name: &str) -> String {
    type_name.replacen("/msg/", "/", 1)
}

/// The `.msg` text of a known type (`pkg/msg/Type` or `pkg/Type`).
pub fn known_definition(type_name: &str) -> Option<&'static str> {
    let wanted = short_name(type_name);
    macro_rules! check {
        ($t:ty) => {
            if wanted == format!("{}/{}", <$t>::PACKAGE, <$t>::NAME) {
                return Some(<$t>::DEFINITION);
            }
        };
    }
    crate::for_each_message_type!(check);
    None
}

/// Types a `.msg` text refers to, package-qualified, sorted (rosbag2 keeps a `std::set`).
fn dependencies(package: &str, text: &str) -> BTreeSet<String> {
    let mut deps = BTreeSet::new();
    for line in text.lines() {
        let line = line.trim_start();
        let token_len = line
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '/'))
            .unwrap_or(line.len());
        if token_len == 0 {
            continue;
        }
        let token = &line[..token_len];
        // rosbag2's regex wants the type (and an optional [..] bound) followed by whitespace.
        let rest = &line[token_len..];
        let rest = if rest.starts_with('[') {
            match rest.find(']') {
                Some(end) => &rest[end + 1..],
                None => continue,
            }
        } else {
            rest
        };
        if !rest.starts_with(char::is_whitespace) {
            continue;
        }
        if PRIMITIVES.contains(&token) {
            continue;
        }
        let qualified = if token.contains('/') {
            short_name(token)
        } else {
            format!("{package}/{token}")
        };
        deps.insert(qualified);
    }
    deps
}

/// The full `ros2msg` schema text of a known type, as stored in rosbag2 MCAP schemas.
pub fn full_definition(type_name: &str) -> Result<String, DefinitionError> {
    const MAX_DEPTH: usize = 32;
    fn append(
        name: &str,
        depth: usize,
        seen: &mut HashSet<String>,
        out: &mut String,
    ) -> Result<(), DefinitionError> {
        if depth == 0 {
            return Err(DefinitionError::TooDeep(name.to_owned(), MAX_DEPTH));
        }
        let text = known_definition(name).ok_or_else(|| {
            DefinitionError::Unknown(name.to_owned(), crate::known_type_names().join(", "))
        })?;
        out.push_str(text);
        let package = name.split('/').next().unwrap_or_default();
        for dep in dependencies(package, text) {
            if seen.insert(dep.clone()) {
                out.push('\n');
                out.push_str(&"=".repeat(80));
                out.push_str("\nMSG: ");
                out.push_str(&dep);
                out.push('\n');
                append(&dep, depth - 1, seen, out)?;
            }
        }
        Ok(())
    }
    let mut out = String::new();
    append(
        &short_name(type_name),
        MAX_DEPTH,
        &mut HashSet::new(),
        &mut out,
    )?;
    Ok(out)
}
