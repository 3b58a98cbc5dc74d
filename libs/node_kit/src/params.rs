//! Typed node parameters from `--params-file` YAML (`node: ros__parameters: ...`) and
//! `-p name:=value`, with defaults given by the node where it reads them.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde_yaml::Value;

/// A parameter value, as ROS 2 types them (`rcl_interfaces/ParameterValue`).
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    Bool(bool),
    Integer(i64),
    Double(f64),
    String(String),
    BoolArray(Vec<bool>),
    IntegerArray(Vec<i64>),
    DoubleArray(Vec<f64>),
    StringArray(Vec<String>),
}

impl ParamValue {
    /// Parses a `-p name:=value` value as rcl does: as a YAML scalar or flow list.
    pub fn parse_cli(text: &str) -> Result<Self, String> {
        let v: Value = serde_yaml::from_str(text).unwrap_or(Value::String(text.to_owned()));
        match v {
            // Not a parameter value as YAML (`?`, `a: b`, `~`): take the text literally.
            Value::Null | Value::Mapping(_) => Ok(ParamValue::String(text.to_owned())),
            other => Self::from_yaml(&other),
        }
    }

    /// Converts a YAML value; lists must be homogeneous (integers in a float list widen).
    pub fn from_yaml(v: &Value) -> Result<Self, String> {
        Ok(match v {
            Value::Bool(b) => ParamValue::Bool(*b),
            Value::Number(n) => match n.as_i64() {
                Some(i) => ParamValue::Integer(i),
                None => ParamValue::Double(n.as_f64().ok_or("number out of range")?),
            },
            Value::String(s) => ParamValue::String(s.clone()),
            Value::Sequence(items) => {
                if items.iter().all(Value::is_bool) {
                    ParamValue::BoolArray(items.iter().filter_map(Value::as_bool).collect())
                } else if items.iter().all(Value::is_i64) {
                    ParamValue::IntegerArray(items.iter().filter_map(Value::as_i64).collect())
                } else if items.iter().all(Value::is_number) {
                    ParamValue::DoubleArray(items.iter().filter_map(Value::as_f64).collect())
                } else if items.iter().all(Value::is_string) {
                    ParamValue::StringArray(
                        items
                            .iter()
                            .filter_map(|s| s.as_str().map(str::to_owned))
                            .collect(),
                    )
                } else {
                    return Err("a list must hold values of one type".into());
                }
            }
            Value::Null => return Err("empty value".into()),
            Value::Mapping(_) => return Err("a mapping is not a parameter value".into()),
            Value::Tagged(t) => return Self::from_yaml(&t.value),
        })
    }

    fn kind(&self) -> &'static str {
        match self {
            ParamValue::Bool(_) => "bool",
            ParamValue::Integer(_) => "integer",
            ParamValue::Double(_) => "double",
            ParamValue::String(_) => "string",
            ParamValue::BoolArray(_) => "bool array",
            ParamValue::IntegerArray(_) => "integer array",
            ParamValue::DoubleArray(_) => "double array",
            ParamValue::StringArray(_) => "string array",
        }
    }
}

/// Why a parameter could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    #[error("parameter `{name}`: expected {expected}, got {got} ({value:?})")]
    WrongType {
        name: String,
        expected: &'static str,
        got: &'static str,
        value: ParamValue,
    },
    #[error("parameter `{name}`: {reason}")]
    Invalid { name: String, reason: String },
    #[error("parameter `{name}` is required but not set")]
    Missing { name: String },
    #[error("params file {path}: {reason}")]
    File { path: PathBuf, reason: String },
}

/// A Rust type a parameter can be read as.
pub trait FromParam: Sized {
    const EXPECTED: &'static str;
    fn from_param(v: &ParamValue) -> Option<Result<Self, String>>;
}

macro_rules! from_param {
    ($t:ty, $expected:literal, $($pat:pat => $e:expr),+) => {
        impl FromParam for $t {
            const EXPECTED: &'static str = $expected;
            fn from_param(v: &ParamValue) -> Option<Result<Self, String>> {
                match v {
                    $($pat => Some($e),)+
                    _ => None,
                }
            }
        }
    };
}

from_param!(bool, "bool", ParamValue::Bool(b) => Ok(*b));
from_param!(i64, "integer", ParamValue::Integer(i) => Ok(*i));
from_param!(f64, "double", ParamValue::Double(d) => Ok(*d), ParamValue::Integer(i) => Ok(*i as f64));
from_param!(f32, "double", ParamValue::Double(d) => Ok(*d as f32), ParamValue::Integer(i) => Ok(*i as f32));
from_param!(String, "string", ParamValue::String(s) => Ok(s.clone()));
from_param!(PathBuf, "string (a path)", ParamValue::String(s) => Ok(PathBuf::from(s)));
from_param!(Vec<f64>, "double array",
    ParamValue::DoubleArray(v) => Ok(v.clone()),
    ParamValue::IntegerArray(v) => Ok(v.iter().map(|&i| i as f64).collect()));
from_param!(Vec<i64>, "integer array", ParamValue::IntegerArray(v) => Ok(v.clone()));
from_param!(Vec<String>, "string array", ParamValue::StringArray(v) => Ok(v.clone()));
from_param!(Vec<bool>, "bool array", ParamValue::BoolArray(v) => Ok(v.clone()));
from_param!(u32, "non-negative integer",
    ParamValue::Integer(i) => u32::try_from(*i).map_err(|_| format!("{i} is out of range 0..={}", u32::MAX)));
from_param!(usize, "non-negative integer",
    ParamValue::Integer(i) => usize::try_from(*i).map_err(|_| format!("{i} is negative")));
from_param!(u16, "non-negative integer",
    ParamValue::Integer(i) => u16::try_from(*i).map_err(|_| format!("{i} is out of range 0..={}", u16::MAX)));

/// Does a params-file node key (`/ns/node`, `node`, `/**`, `/ns/*`) match this node?
fn key_matches(key: &str, fqn: &str) -> bool {
    let key = if key.starts_with('/') {
        key.to_owned()
    } else {
        format!("/{key}")
    };
    let pat: Vec<&str> = key.split('/').filter(|s| !s.is_empty()).collect();
    let name: Vec<&str> = fqn.split('/').filter(|s| !s.is_empty()).collect();
    fn go(p: &[&str], n: &[&str]) -> bool {
        match (p.first(), n.first()) {
            (None, None) => true,
            (Some(&"**"), _) => go(&p[1..], n) || (!n.is_empty() && go(p, &n[1..])),
            (Some(&"*"), Some(_)) => go(&p[1..], &n[1..]),
            (Some(a), Some(b)) if a == b => go(&p[1..], &n[1..]),
            _ => false,
        }
    }
    go(&pat, &name)
}

/// Flattens nested mappings into dotted names (`a: {b: 1}` → `a.b`).
fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, Value)>) {
    match v {
        Value::Mapping(m) => {
            for (k, v) in m {
                let k = match k {
                    Value::String(s) => s.clone(),
                    other => serde_yaml::to_string(other)
                        .unwrap_or_default()
                        .trim()
                        .to_owned(),
                };
                let name = if prefix.is_empty() {
                    k
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&name, v, out);
            }
        }
        other => out.push((prefix.to_owned(), other.clone())),
    }
}

/// The `ros__parameters` of a params file that apply to `fqn`, in file order.
pub fn load_params_file(path: &Path, fqn: &str) -> Result<Vec<(String, ParamValue)>, ParamError> {
    let file_err = |reason: String| ParamError::File {
        path: path.to_owned(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| file_err(e.to_string()))?;
    let doc: Value = serde_yaml::from_str(&text).map_err(|e| file_err(e.to_string()))?;
    let Value::Mapping(top) = doc else {
        return Err(file_err("top level is not a mapping of node names".into()));
    };
    let mut found = Vec::new();
    // Walk node keys, joining nested namespace keys (`/ns: {node: {ros__parameters}}`).
    fn walk(
        key: String,
        v: &Value,
        fqn: &str,
        found: &mut Vec<(String, Value)>,
    ) -> Result<(), String> {
        let Value::Mapping(m) = v else {
            return Err(format!("`{key}` is not a mapping"));
        };
        for (k, child) in m {
            let k = k
                .as_str()
                .ok_or_else(|| format!("non-string key under `{key}`"))?;
            if k == "ros__parameters" {
                if key_matches(&key, fqn) {
                    flatten("", child, found);
                }
            } else {
                let joined = format!(
                    "{}/{}",
                    key.trim_end_matches('/'),
                    k.trim_start_matches('/')
                );
                walk(joined, child, fqn, found)?;
            }
        }
        Ok(())
    }
    for (k, v) in &top {
        let k = k
            .as_str()
            .ok_or_else(|| file_err("non-string node key".into()))?;
        walk(k.to_owned(), v, fqn, &mut found).map_err(file_err)?;
    }
    found
        .into_iter()
        .map(|(name, v)| {
            ParamValue::from_yaml(&v)
                .map(|pv| (name.clone(), pv))
                .map_err(|reason| file_err(format!("parameter `{name}`: {reason}")))
        })
        .collect()
}

/// The parameters given to one node; reading one marks it used, so parameters that were
/// set but never read can be reported (usually a typo).
#[derive(Debug, Default, Clone)]
pub struct Params {
    values: BTreeMap<String, ParamValue>,
    used: std::cell::RefCell<BTreeSet<String>>,
}

impl Params {
    /// Parameters from files (in order) then `-p` overrides (later wins).
    pub fn load(
        files: &[PathBuf],
        overrides: &[(String, ParamValue)],
        fqn: &str,
    ) -> Result<Self, ParamError> {
        let mut values = BTreeMap::new();
        for f in files {
            for (k, v) in load_params_file(f, fqn)? {
                values.insert(k, v);
            }
        }
        for (k, v) in overrides {
            values.insert(k.clone(), v.clone());
        }
        Ok(Self {
            values,
            used: Default::default(),
        })
    }

    /// Sets a value (for tests and programmatic configuration).
    pub fn set(&mut self, name: &str, value: ParamValue) {
        self.values.insert(name.to_owned(), value);
    }

    /// The value of `name` as `T`, or `default` if it is not set.
    pub fn get<T: FromParam>(&self, name: &str, default: T) -> Result<T, ParamError> {
        Ok(self.get_opt(name)?.unwrap_or(default))
    }

    /// The value of `name`, which must be set.
    pub fn require<T: FromParam>(&self, name: &str) -> Result<T, ParamError> {
        self.get_opt(name)?.ok_or_else(|| ParamError::Missing {
            name: name.to_owned(),
        })
    }

    /// The value of `name` if set.
    pub fn get_opt<T: FromParam>(&self, name: &str) -> Result<Option<T>, ParamError> {
        self.used.borrow_mut().insert(name.to_owned());
        let Some(v) = self.values.get(name) else {
            return Ok(None);
        };
        match T::from_param(v) {
            Some(Ok(x)) => Ok(Some(x)),
            Some(Err(reason)) => Err(ParamError::Invalid {
                name: name.to_owned(),
                reason,
            }),
            None => Err(ParamError::WrongType {
                name: name.to_owned(),
                expected: T::EXPECTED,
                got: v.kind(),
                value: v.clone(),
            }),
        }
    }

    /// Names that were set but never read.
    pub fn unused(&self) -> Vec<String> {
        let used = self.used.borrow();
        self.values
            .keys()
            // `use_sim_time` is set by launch files for every node.
            .filter(|k| !used.contains(*k) && *k != "use_sim_time")
            .cloned()
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_match_like_rcl() {
        assert!(key_matches("/**", "/a/b"));
        assert!(key_matches("depth", "/depth"));
        assert!(!key_matches("depth", "/left/depth"));
        assert!(key_matches("/left/depth", "/left/depth"));
        assert!(key_matches("/left/*", "/left/depth"));
        assert!(key_matches("/**/depth", "/a/b/depth"));
        assert!(!key_matches("/right/depth", "/left/depth"));
    }

    #[test]
    fn params_file_nesting_wildcards_and_overrides() {
        let dir = std::env::temp_dir().join(format!("mk_params_{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let f = dir.join("p.yaml");
        std::fs::write(
            &f,
            "/**:\n  ros__parameters:\n    shared: wild\n    rate: 1\n/left:\n  depth:\n    ros__parameters:\n      rate: 2.5\n      model:\n        path: w.safetensors\n        sizes: [1, 2, 3]\nother:\n  ros__parameters:\n    rate: 99\n",
        )
        .expect("write");
        let p = Params::load(
            std::slice::from_ref(&f),
            &[("shared".into(), ParamValue::String("cli".into()))],
            "/left/depth",
        )
        .expect("load");
        assert_eq!(p.get("rate", 0.0).expect("rate"), 2.5);
        assert_eq!(p.get("shared", String::new()).expect("shared"), "cli");
        assert_eq!(
            p.require::<PathBuf>("model.path").expect("path"),
            PathBuf::from("w.safetensors")
        );
        assert_eq!(
            p.get::<Vec<i64>>("model.sizes", vec![]).expect("sizes"),
            vec![1, 2, 3]
        );
        assert_eq!(p.get("absent", 7_i64).expect("default"), 7);
        let err = p
            .get::<bool>("rate", false)
            .expect_err("wrong type accepted");
        assert!(
            err.to_string()
                .contains("`rate`: expected bool, got double"),
            "{err}"
        );
        assert!(matches!(
            p.require::<i64>("nope"),
            Err(ParamError::Missing { .. })
        ));
        assert!(p.unused().is_empty(), "{:?}", p.unused());

        std::fs::write(&f, "- not a mapping\n").expect("write");
        let err = Params::load(&[f], &[], "/x").expect_err("bad file accepted");
        assert!(err.to_string().contains("p.yaml"), "{err}");
    }

    #[test]
    fn cli_values_are_yaml_typed() {
        assert_eq!(ParamValue::parse_cli("true"), Ok(ParamValue::Bool(true)));
        assert_eq!(ParamValue::parse_cli("3"), Ok(ParamValue::Integer(3)));
        assert_eq!(ParamValue::parse_cli("3.5"), Ok(ParamValue::Double(3.5)));
        assert_eq!(
            ParamValue::parse_cli("abc"),
            Ok(ParamValue::String("abc".into()))
        );
        assert_eq!(
            ParamValue::parse_cli("[1.0, 2]"),
            Ok(ParamValue::DoubleArray(vec![1.0, 2.0]))
        );
        assert!(ParamValue::parse_cli("[1, a]").is_err());
        assert_eq!(
            ParamValue::parse_cli("?"),
            Ok(ParamValue::String("?".into()))
        );
        let neg = Params {
            values: [("n".to_owned(), ParamValue::Integer(-1))].into(),
            used: Default::default(),
        };
        assert!(neg.get::<u32>("n", 0).is_err());
    }
}
