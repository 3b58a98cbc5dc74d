//! Reads a ROS 2 YAML launch file into the processes it starts.
//!
//! The subset node graphs use: `launch`, `arg`, `let`, `include`, `group` (with
//! `push-ros-namespace` for its namespace, `scoped`, `forwarding`, `keep`), `node`,
//! `executable`, `set_parameter`, `set_use_sim_time`, `set_remap`, and `if` / `unless` on
//! every entity. Entities are evaluated in file order, as ROS 2 launch executes them, so
//! an `arg` or `let` is visible to what follows it. An unknown tag or attribute is an
//! error naming the file and line, never ignored: a typo must not silently drop a node.
//!
//! Each node becomes one command line, built as launch_ros builds it:
//! `EXE [args] [--ros-args ros_args] --ros-args -r __node:=NAME -r __ns:=/NS
//! [-p global:=v …] [--params-file F …] [-r from:=to …]`, where every `param` entry with
//! a `name` is written to its own params file (`/NS/NAME: ros__parameters: …`, or `/**`
//! for an unnamed node) and a `from:` entry is passed as it is.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_yaml::{Mapping, Value};

use crate::subst::{Packages, SubstContext, SubstError, parse_bool, substitute, substitute_words};

/// A launch file problem, with where it is.
#[derive(Debug, thiserror::Error)]
#[error("{}{}: {what}", file.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
pub struct LaunchError {
    pub file: PathBuf,
    /// 1-based line of the entity or attribute, where known.
    pub line: Option<usize>,
    pub what: String,
}

/// Where a process's output goes (ROS 2's `output`: `screen`, `log`, `both`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// Prefixed lines on the terminal.
    Screen,
    /// The process's log file only (stderr still on the terminal, as ROS 2 does).
    Log,
    Both,
}

/// One process to run.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessSpec {
    /// The log prefix: the node's name (or the program's) and a launch-wide counter, as
    /// ROS 2 writes it (`mono_depth-2`).
    pub label: String,
    pub program: PathBuf,
    pub args: Vec<String>,
    pub cwd: Option<PathBuf>,
    /// Added to the launcher's environment.
    pub env: Vec<(String, String)>,
    pub output: Output,
    pub respawn: bool,
    pub respawn_delay: Duration,
    /// `respawn_max_retries`: at most this many restarts (`None`: no limit, ROS 2's -1).
    pub respawn_max_retries: Option<usize>,
    /// `on_exit: shutdown`: the launch ends when this process ends (a required process).
    pub shutdown_on_exit: bool,
    pub sigterm_timeout: Duration,
    pub sigkill_timeout: Duration,
}

/// A declared launch argument.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ArgDecl {
    pub name: String,
    pub default: Option<String>,
    pub description: Option<String>,
    pub file: PathBuf,
}

/// What a launch file starts.
#[derive(Debug, Clone, Default)]
pub struct Plan {
    pub processes: Vec<ProcessSpec>,
    /// Every `arg` met, in order (included files too).
    pub args: Vec<ArgDecl>,
}

/// ROS 2's defaults for the shutdown escalation (launch's `sigterm_timeout`,
/// `sigkill_timeout`).
const SIGTERM_TIMEOUT: f64 = 5.0;
const SIGKILL_TIMEOUT: f64 = 5.0;
/// Includes deeper than this are a cycle.
const MAX_INCLUDE_DEPTH: usize = 32;

/// Reads `file` with the command line's `name:=value` arguments. Params files for
/// `param` entries are written into `params_dir`.
pub fn describe(
    file: &Path,
    cli_args: &[(String, String)],
    packages: &Packages,
    params_dir: &Path,
) -> Result<Plan, LaunchError> {
    let mut d = Describer {
        packages,
        params_dir,
        plan: Plan::default(),
        label_counter: 0,
        params_counter: 0,
    };
    let mut scope = Scope::default();
    for (k, v) in cli_args {
        scope.vars.insert(k.clone(), v.clone());
    }
    d.file(file, &mut scope, 0)?;
    // A name:=value that no `arg` declares is a typo until proven otherwise.
    let declared: BTreeSet<&str> = d.plan.args.iter().map(|a| a.name.as_str()).collect();
    for (k, _) in cli_args {
        if !declared.contains(k.as_str()) {
            return Err(LaunchError {
                file: file.to_owned(),
                line: None,
                what: format!(
                    "launch argument `{k}` is given but not declared (declared: {})",
                    declared.iter().copied().collect::<Vec<_>>().join(", ")
                ),
            });
        }
    }
    Ok(d.plan)
}

/// The `arg`s at the top level of a file as written (no substitution, no includes): what
/// `--show-args` lists when the file cannot be described without its required arguments.
pub fn declared_args(file: &Path) -> Result<Vec<ArgDecl>, LaunchError> {
    let err = |what: String| LaunchError {
        file: file.to_owned(),
        line: None,
        what,
    };
    let text = std::fs::read_to_string(file).map_err(|e| err(format!("cannot read: {e}")))?;
    let doc: Value =
        serde_yaml::from_str(&text).map_err(|e| err(format!("not valid YAML: {e}")))?;
    let items = doc
        .get("launch")
        .and_then(Value::as_sequence)
        .ok_or_else(|| err("no top-level `launch:` list".into()))?;
    Ok(items
        .iter()
        .filter_map(|i| i.get("arg"))
        .filter_map(|a| {
            Some(ArgDecl {
                name: a.get("name").and_then(scalar_text)?,
                default: a.get("default").and_then(scalar_text),
                description: a.get("description").and_then(scalar_text),
                file: file.to_owned(),
            })
        })
        .collect())
}

/// What entities see from the ones before them.
#[derive(Debug, Clone, Default)]
struct Scope {
    /// Launch configurations: `arg`, `let`, include args.
    vars: BTreeMap<String, String>,
    /// From `push-ros-namespace`.
    namespace: Option<String>,
    /// From `set_parameter` / `set_use_sim_time`: `-p` for every later node.
    global_params: Vec<(String, String)>,
    /// From `set_remap`.
    remaps: Vec<(String, String)>,
}

struct Describer<'a> {
    packages: &'a Packages,
    params_dir: &'a Path,
    plan: Plan,
    label_counter: usize,
    params_counter: usize,
}

/// Finds the line of each entity and attribute: the walk visits them in file order, so
/// the next line (from a cursor) that holds `key:` as a mapping key is the one.
struct Lines<'t> {
    lines: Vec<&'t str>,
    cursor: usize,
}

impl<'t> Lines<'t> {
    fn new(text: &'t str) -> Self {
        Self {
            lines: text.lines().collect(),
            cursor: 0,
        }
    }

    /// 1-based line of the next `key:` at or after `from` (0-based).
    fn find_from(&self, from: usize, key: &str) -> Option<usize> {
        (from..self.lines.len()).find(|&i| is_key_line(self.lines[i], key))
    }

    /// Advances the cursor to the next entity `- tag:` (entities are list items); its
    /// 1-based line.
    fn entity(&mut self, tag: &str) -> Option<usize> {
        let i = (self.cursor..self.lines.len()).find(|&i| {
            let l = self.lines[i];
            (l.trim_start().starts_with('-') || tag == "launch") && is_key_line(l, tag)
        })?;
        self.cursor = i + 1;
        Some(i + 1)
    }
}

fn is_key_line(line: &str, key: &str) -> bool {
    let mut rest = line.trim_start();
    while let Some(r) = rest.strip_prefix('-') {
        rest = r.trim_start();
    }
    for quote in ["", "\"", "'"] {
        if let Some(r) = rest
            .strip_prefix(quote)
            .and_then(|r| r.strip_prefix(key))
            .and_then(|r| r.strip_prefix(quote))
            && r.trim_start().starts_with(':')
        {
            return true;
        }
    }
    false
}

/// The attributes of one entity; tracks which were read so that the rest can be named.
struct Attrs<'m> {
    tag: String,
    map: &'m Mapping,
    read: BTreeSet<String>,
    line: Option<usize>,
}

impl<'m> Attrs<'m> {
    fn new(tag: &str, map: &'m Mapping, line: Option<usize>) -> Self {
        Self {
            tag: tag.to_owned(),
            map,
            read: BTreeSet::new(),
            line,
        }
    }

    fn get(&mut self, name: &str) -> Option<&'m Value> {
        let v = self.map.get(name)?;
        self.read.insert(name.to_owned());
        Some(v)
    }

    fn unread(&self) -> Vec<String> {
        self.map
            .keys()
            .map(key_text)
            .filter(|k| !self.read.contains(k))
            .collect()
    }
}

fn key_text(k: &Value) -> String {
    match k {
        Value::String(s) => s.clone(),
        other => serde_yaml::to_string(other)
            .unwrap_or_default()
            .trim()
            .to_owned(),
    }
}

/// A scalar's text (YAML booleans and numbers as written by YAML).
fn scalar_text(v: &Value) -> Option<String> {
    match v {
        Value::String(s) => Some(s.clone()),
        Value::Bool(b) => Some(b.to_string()),
        Value::Number(n) => Some(n.to_string()),
        _ => None,
    }
}

struct FileCtx<'t> {
    path: PathBuf,
    lines: Lines<'t>,
}

impl<'a> Describer<'a> {
    fn file(&mut self, path: &Path, scope: &mut Scope, depth: usize) -> Result<(), LaunchError> {
        let err = |line: Option<usize>, what: String| LaunchError {
            file: path.to_owned(),
            line,
            what,
        };
        if depth > MAX_INCLUDE_DEPTH {
            return Err(err(
                None,
                format!("includes nest deeper than {MAX_INCLUDE_DEPTH} files (a cycle?)"),
            ));
        }
        let text = std::fs::read_to_string(path)
            .map_err(|e| err(None, format!("cannot read the launch file: {e}")))?;
        let doc: Value = serde_yaml::from_str(&text).map_err(|e| {
            err(
                e.location().map(|l| l.line()),
                format!("not valid YAML: {e}"),
            )
        })?;
        let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_owned());
        let mut fc = FileCtx {
            path: abs,
            lines: Lines::new(&text),
        };
        let Some(top) = doc.as_mapping() else {
            return Err(err(
                Some(1),
                "a YAML launch file is a mapping with one key, `launch`".into(),
            ));
        };
        let Some(list) = top.get("launch") else {
            return Err(err(Some(1), "no top-level `launch:` key".into()));
        };
        if let Some(other) = top.keys().map(key_text).find(|k| k != "launch") {
            let line = fc.lines.find_from(0, &other).map(|i| i + 1);
            return Err(err(
                line,
                format!("unknown top-level key `{other}` (only `launch`)"),
            ));
        }
        fc.lines.entity("launch");
        self.entities(list, scope, &mut fc, "launch", depth)
    }

    fn entities(
        &mut self,
        list: &Value,
        scope: &mut Scope,
        fc: &mut FileCtx<'_>,
        parent: &str,
        depth: usize,
    ) -> Result<(), LaunchError> {
        let items = match list {
            Value::Sequence(items) => items.as_slice(),
            Value::Null => &[],
            _ => {
                return Err(self.err(
                    fc,
                    None,
                    format!("`{parent}` holds a list of entities (`- node: …`)"),
                ));
            }
        };
        for item in items {
            let entity = item.as_mapping().filter(|m| m.len() == 1).ok_or_else(|| {
                self.err(
                    fc,
                    Some(fc.lines.cursor + 1),
                    format!(
                        "each entry under `{parent}` is a mapping with one key, the entity type (`- node: …`)"
                    ),
                )
            })?;
            let Some((tag, body)) = entity.iter().next() else {
                continue;
            };
            let tag = key_text(tag);
            let line = fc.lines.entity(&tag);
            self.entity(&tag, body, line, scope, fc, depth)?;
        }
        Ok(())
    }

    fn err(&self, fc: &FileCtx<'_>, line: Option<usize>, what: String) -> LaunchError {
        LaunchError {
            file: fc.path.clone(),
            line,
            what,
        }
    }

    fn subst(
        &self,
        fc: &FileCtx<'_>,
        line: Option<usize>,
        scope: &Scope,
        text: &str,
    ) -> Result<String, LaunchError> {
        substitute(text, &self.ctx(fc, scope)).map_err(|e| self.subst_err(fc, line, e))
    }

    fn ctx<'s>(&'s self, fc: &'s FileCtx<'_>, scope: &'s Scope) -> SubstContext<'s> {
        SubstContext {
            vars: &scope.vars,
            file: &fc.path,
            packages: self.packages,
        }
    }

    fn subst_err(&self, fc: &FileCtx<'_>, line: Option<usize>, e: SubstError) -> LaunchError {
        self.err(fc, line, e.to_string())
    }

    /// An attribute's text after substitution.
    fn text(
        &self,
        a: &mut Attrs<'_>,
        name: &str,
        scope: &Scope,
        fc: &FileCtx<'_>,
    ) -> Result<Option<String>, LaunchError> {
        let Some(v) = a.get(name) else {
            return Ok(None);
        };
        let line = self.attr_line(a, name, fc);
        let raw = scalar_text(v).ok_or_else(|| {
            self.err(
                fc,
                line,
                format!("`{}`'s `{name}` must be a string, number or boolean", a.tag),
            )
        })?;
        self.subst(fc, line, scope, &raw).map(Some)
    }

    fn required(
        &self,
        a: &mut Attrs<'_>,
        name: &str,
        scope: &Scope,
        fc: &FileCtx<'_>,
    ) -> Result<String, LaunchError> {
        self.text(a, name, scope, fc)?
            .ok_or_else(|| self.err(fc, a.line, format!("`{}` needs `{name}`", a.tag)))
    }

    fn flag(
        &self,
        a: &mut Attrs<'_>,
        name: &str,
        scope: &Scope,
        fc: &FileCtx<'_>,
    ) -> Result<Option<bool>, LaunchError> {
        let Some(t) = self.text(a, name, scope, fc)? else {
            return Ok(None);
        };
        parse_bool(&t)
            .map(Some)
            .map_err(|e| self.err(fc, self.attr_line(a, name, fc), format!("`{name}`: {e}")))
    }

    fn seconds(
        &self,
        a: &mut Attrs<'_>,
        name: &str,
        default: f64,
        scope: &Scope,
        fc: &FileCtx<'_>,
    ) -> Result<Duration, LaunchError> {
        let Some(t) = self.text(a, name, scope, fc)? else {
            return Ok(Duration::from_secs_f64(default));
        };
        match t.trim().parse::<f64>() {
            Ok(s) if s.is_finite() && s >= 0.0 => Ok(Duration::from_secs_f64(s)),
            _ => Err(self.err(
                fc,
                self.attr_line(a, name, fc),
                format!("`{name}` must be a number of seconds ≥ 0, got `{t}`"),
            )),
        }
    }

    fn attr_line(&self, a: &Attrs<'_>, name: &str, fc: &FileCtx<'_>) -> Option<usize> {
        a.line
            .and_then(|l| fc.lines.find_from(l - 1, name))
            .map(|i| i + 1)
            .or(a.line)
    }

    /// A list-of-mappings attribute (`param`, `remap`, `env`, include's `arg`).
    fn list<'m>(
        &self,
        a: &mut Attrs<'m>,
        name: &str,
        fc: &FileCtx<'_>,
    ) -> Result<Vec<&'m Mapping>, LaunchError> {
        let Some(v) = a.get(name) else {
            return Ok(Vec::new());
        };
        let line = self.attr_line(a, name, fc);
        let items = v.as_sequence().ok_or_else(|| {
            self.err(
                fc,
                line,
                format!("`{name}` is a list of mappings (`- name: …`)"),
            )
        })?;
        items
            .iter()
            .map(|i| {
                i.as_mapping()
                    .ok_or_else(|| self.err(fc, line, format!("each `{name}` entry is a mapping")))
            })
            .collect()
    }

    /// A list of `{name, value}` entries (include's `arg`, group's `keep`, `env`).
    fn name_values(
        &self,
        a: &mut Attrs<'_>,
        key: &str,
        scope: &Scope,
        fc: &FileCtx<'_>,
    ) -> Result<Vec<(String, String)>, LaunchError> {
        let line = self.attr_line(a, key, fc);
        let mut out = Vec::new();
        for m in self.list(a, key, fc)? {
            let mut sub = Attrs::new(&format!("{} {key}", a.tag), m, line);
            let name = self.required(&mut sub, "name", scope, fc)?;
            let value = self.required(&mut sub, "value", scope, fc)?;
            self.finish(&sub, fc, &["name", "value"])?;
            out.push((name, value));
        }
        Ok(out)
    }

    /// Named error for attributes nothing read.
    fn finish(&self, a: &Attrs<'_>, fc: &FileCtx<'_>, known: &[&str]) -> Result<(), LaunchError> {
        if let Some(k) = a.unread().first() {
            return Err(self.err(
                fc,
                self.attr_line(a, k, fc),
                format!(
                    "`{}` has no attribute `{k}` here (known: {})",
                    a.tag,
                    known.join(", ")
                ),
            ));
        }
        Ok(())
    }

    fn entity(
        &mut self,
        tag: &str,
        body: &Value,
        line: Option<usize>,
        scope: &mut Scope,
        fc: &mut FileCtx<'_>,
        depth: usize,
    ) -> Result<(), LaunchError> {
        // `group: [children]` is a group without attributes.
        let empty = Mapping::new();
        let (map, bare_children) = match body {
            Value::Mapping(m) => (m, None),
            Value::Sequence(_) if tag == "group" => (&empty, Some(body)),
            _ => {
                return Err(self.err(fc, line, format!("`{tag}` must be a mapping of attributes")));
            }
        };
        let mut a = Attrs::new(tag, map, line);
        // Conditions first: a skipped entity is not evaluated at all, as in ROS 2.
        let if_cond = self.flag(&mut a, "if", scope, fc)?;
        let unless_cond = self.flag(&mut a, "unless", scope, fc)?;
        let run = if_cond.unwrap_or(true) && !unless_cond.unwrap_or(false);
        match tag {
            "arg" => {
                let name = self.required(&mut a, "name", scope, fc)?;
                let default = self.text(&mut a, "default", scope, fc)?;
                let description = self.text(&mut a, "description", scope, fc)?;
                // `choice: [{value: …}, …]`, the standard tag's list of allowed values.
                let mut choices = Vec::new();
                for m in self.list(&mut a, "choice", fc)? {
                    let mut sub = Attrs::new("arg choice", m, self.attr_line(&a, "choice", fc));
                    choices.push(self.required(&mut sub, "value", scope, fc)?);
                    self.finish(&sub, fc, &["value"])?;
                }
                self.finish(
                    &a,
                    fc,
                    &["name", "default", "description", "choice", "if", "unless"],
                )?;
                if !run {
                    return Ok(());
                }
                self.plan.args.push(ArgDecl {
                    name: name.clone(),
                    default: default.clone(),
                    description,
                    file: fc.path.clone(),
                });
                let value = match (scope.vars.get(&name), default) {
                    (Some(v), _) => v.clone(),
                    (None, Some(d)) => d,
                    (None, None) => {
                        return Err(self.err(
                            fc,
                            line,
                            format!(
                                "launch argument `{name}` has no default; give it as {name}:=VALUE"
                            ),
                        ));
                    }
                };
                if !choices.is_empty() && !choices.contains(&value) {
                    return Err(self.err(
                        fc,
                        line,
                        format!(
                            "launch argument `{name}` is `{value}`, not one of {}",
                            choices.join(" | ")
                        ),
                    ));
                }
                scope.vars.insert(name, value);
            }
            "let" => {
                let name = self.required(&mut a, "name", scope, fc)?;
                let value = self.required(&mut a, "value", scope, fc)?;
                self.finish(&a, fc, &["name", "value", "if", "unless"])?;
                if run {
                    scope.vars.insert(name, value);
                }
            }
            "push-ros-namespace" | "push_ros_namespace" => {
                let ns = self.required(&mut a, "namespace", scope, fc)?;
                self.finish(&a, fc, &["namespace", "if", "unless"])?;
                if run {
                    scope.namespace = Some(prefix_namespace(scope.namespace.as_deref(), &ns));
                }
            }
            "set_parameter" => {
                let name = self.required(&mut a, "name", scope, fc)?;
                let value = self.required(&mut a, "value", scope, fc)?;
                self.finish(&a, fc, &["name", "value", "if", "unless"])?;
                if run {
                    scope.global_params.push((name, value));
                }
            }
            "set_use_sim_time" => {
                let value = self.required(&mut a, "value", scope, fc)?;
                self.finish(&a, fc, &["value", "if", "unless"])?;
                parse_bool(&value).map_err(|e| self.err(fc, line, format!("`value`: {e}")))?;
                if run {
                    scope.global_params.push(("use_sim_time".into(), value));
                }
            }
            "set_remap" => {
                let from = self.required(&mut a, "from", scope, fc)?;
                let to = self.required(&mut a, "to", scope, fc)?;
                self.finish(&a, fc, &["from", "to", "if", "unless"])?;
                if run {
                    scope.remaps.push((from, to));
                }
            }
            "include" => {
                let file = self.required(&mut a, "file", scope, fc)?;
                let arg_values = self.name_values(&mut a, "arg", scope, fc)?;
                self.finish(&a, fc, &["file", "arg", "if", "unless"])?;
                if !run {
                    return Ok(());
                }
                // The included file sees a copy of this scope plus its args; what it sets
                // stays inside it.
                let mut inner = scope.clone();
                inner.vars.extend(arg_values);
                let path = PathBuf::from(&file);
                if !path.is_file() {
                    return Err(self.err(fc, line, format!("include: no file {file}")));
                }
                self.file(&path, &mut inner, depth + 1)?;
            }
            "group" => {
                let scoped = self.flag(&mut a, "scoped", scope, fc)?.unwrap_or(true);
                let forwarding = self.flag(&mut a, "forwarding", scope, fc)?.unwrap_or(true);
                let kept = self.name_values(&mut a, "keep", scope, fc)?;
                let children = match bare_children {
                    Some(c) => c,
                    None => a.get("children").ok_or_else(|| {
                        self.err(
                            fc,
                            line,
                            "`group` needs `children` (or is a list of entities)".into(),
                        )
                    })?,
                };
                self.finish(
                    &a,
                    fc,
                    &["scoped", "forwarding", "keep", "children", "if", "unless"],
                )?;
                if !run {
                    return Ok(());
                }
                if scoped {
                    let mut inner = if forwarding {
                        scope.clone()
                    } else {
                        Scope::default()
                    };
                    inner.vars.extend(kept);
                    self.entities(children, &mut inner, fc, "group", depth)?;
                } else {
                    scope.vars.extend(kept);
                    self.entities(children, scope, fc, "group", depth)?;
                }
            }
            "node" => {
                let spec = self.node(&mut a, scope, fc, run)?;
                if let Some(s) = spec {
                    self.plan.processes.push(s);
                }
            }
            "executable" => {
                let spec = self.executable(&mut a, scope, fc, run)?;
                if let Some(s) = spec {
                    self.plan.processes.push(s);
                }
            }
            other => {
                return Err(self.err(
                    fc,
                    line,
                    format!(
                        "unknown launch entity `{other}` (metriscope launch knows: arg, let, include, group, push-ros-namespace, node, executable, set_parameter, set_use_sim_time, set_remap)"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Attributes shared by `node` and `executable` (launch's ExecuteProcess).
    fn process_common(
        &mut self,
        a: &mut Attrs<'_>,
        scope: &Scope,
        fc: &FileCtx<'_>,
        default_output: Output,
    ) -> Result<ProcessCommon, LaunchError> {
        let cwd = self.text(a, "cwd", scope, fc)?.map(PathBuf::from);
        let output = match self.text(a, "output", scope, fc)?.as_deref() {
            None => default_output,
            Some("screen") => Output::Screen,
            Some("log") => Output::Log,
            Some("both") => Output::Both,
            Some(other) => {
                return Err(self.err(
                    fc,
                    self.attr_line(a, "output", fc),
                    format!("`output` is screen, log or both, not `{other}`"),
                ));
            }
        };
        let respawn = self.flag(a, "respawn", scope, fc)?.unwrap_or(false);
        let respawn_delay = self.seconds(a, "respawn_delay", 0.0, scope, fc)?;
        let respawn_max_retries = match self.text(a, "respawn_max_retries", scope, fc)? {
            None => None,
            Some(t) => match t.trim().parse::<i64>() {
                Ok(n) if n < 0 => None,
                Ok(n) => Some(n as usize),
                Err(_) => {
                    return Err(self.err(
                        fc,
                        self.attr_line(a, "respawn_max_retries", fc),
                        format!("`respawn_max_retries` must be an integer, got `{t}`"),
                    ));
                }
            },
        };
        let on_exit = self.text(a, "on_exit", scope, fc)?;
        let shutdown_on_exit = match on_exit.as_deref() {
            None => false,
            Some("shutdown") => true,
            Some(other) => {
                return Err(self.err(
                    fc,
                    self.attr_line(a, "on_exit", fc),
                    format!("`on_exit` supports only `shutdown`, not `{other}`"),
                ));
            }
        };
        let sigterm_timeout = self.seconds(a, "sigterm_timeout", SIGTERM_TIMEOUT, scope, fc)?;
        let sigkill_timeout = self.seconds(a, "sigkill_timeout", SIGKILL_TIMEOUT, scope, fc)?;
        let prefix = match self.text(a, "launch-prefix", scope, fc)? {
            Some(p) => substitute_words(&p, &self.ctx(fc, scope))
                .map_err(|e| self.subst_err(fc, a.line, e))?,
            None => Vec::new(),
        };
        // Accepted for compatibility; output is always read line by line here.
        self.flag(a, "emulate_tty", scope, fc)?;
        let env = self.name_values(a, "env", scope, fc)?;
        Ok(ProcessCommon {
            cwd,
            output,
            respawn,
            respawn_delay,
            respawn_max_retries,
            shutdown_on_exit,
            sigterm_timeout,
            sigkill_timeout,
            prefix,
            env,
        })
    }

    fn next_label(&mut self, base: &str) -> String {
        self.label_counter += 1;
        format!("{base}-{}", self.label_counter)
    }

    fn resolve_program(
        &self,
        fc: &FileCtx<'_>,
        line: Option<usize>,
        name: &str,
        what: &str,
    ) -> Result<PathBuf, LaunchError> {
        self.packages.find_exec(name).ok_or_else(|| {
            self.err(
                fc,
                line,
                format!(
                    "{what} `{name}` not found (searched {} and PATH; build it with cargo build)",
                    self.packages
                        .bin_dirs
                        .iter()
                        .map(|d| d.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )
        })
    }

    const COMMON: [&'static str; 13] = [
        "cwd",
        "output",
        "respawn",
        "respawn_delay",
        "respawn_max_retries",
        "on_exit",
        "sigterm_timeout",
        "sigkill_timeout",
        "launch-prefix",
        "emulate_tty",
        "env",
        "if",
        "unless",
    ];

    fn executable(
        &mut self,
        a: &mut Attrs<'_>,
        scope: &Scope,
        fc: &FileCtx<'_>,
        run: bool,
    ) -> Result<Option<ProcessSpec>, LaunchError> {
        let cmd = a.get("cmd").and_then(scalar_text).ok_or_else(|| {
            self.err(
                fc,
                a.line,
                "`executable` needs `cmd` (a command line)".into(),
            )
        })?;
        let name = self.text(a, "name", scope, fc)?;
        let shell = self.flag(a, "shell", scope, fc)?.unwrap_or(false);
        let common = self.process_common(a, scope, fc, Output::Log)?;
        let mut known = vec!["cmd", "name", "shell"];
        known.extend(Self::COMMON);
        self.finish(a, fc, &known)?;
        if !run {
            return Ok(None);
        }
        let line = self.attr_line(a, "cmd", fc);
        let words = substitute_words(&cmd, &self.ctx(fc, scope))
            .map_err(|e| self.subst_err(fc, line, e))?;
        let (program, args) = if shell {
            (
                PathBuf::from("/bin/sh"),
                vec!["-c".to_owned(), words.join(" ")],
            )
        } else {
            let Some((first, rest)) = words.split_first() else {
                return Err(self.err(fc, line, "`cmd` is empty".into()));
            };
            (
                self.resolve_program(fc, line, first, "program")?,
                rest.to_vec(),
            )
        };
        let base = name.unwrap_or_else(|| {
            program
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_else(|| "process".into())
        });
        let label = self.next_label(&base);
        Ok(Some(common.into_spec(label, program, args)))
    }

    fn node(
        &mut self,
        a: &mut Attrs<'_>,
        scope: &Scope,
        fc: &FileCtx<'_>,
        run: bool,
    ) -> Result<Option<ProcessSpec>, LaunchError> {
        let pkg = self.text(a, "pkg", scope, fc)?;
        let exec = self.required(a, "exec", scope, fc)?;
        let name = match self.text(a, "name", scope, fc)? {
            Some(n) => Some(n),
            None => self.text(a, "node-name", scope, fc)?,
        };
        let exec_name = self.text(a, "exec_name", scope, fc)?;
        let namespace = self.text(a, "namespace", scope, fc)?;
        let ctx_words =
            |d: &Self, a: &mut Attrs<'_>, key: &str| -> Result<Vec<String>, LaunchError> {
                match d.text(a, key, scope, fc)? {
                    Some(t) => substitute_words(&t, &d.ctx(fc, scope))
                        .map_err(|e| d.subst_err(fc, d.attr_line(a, key, fc), e)),
                    None => Ok(Vec::new()),
                }
            };
        let args = ctx_words(self, a, "args")?;
        let ros_args = ctx_words(self, a, "ros_args")?;
        let params = self.list(a, "param", fc)?;
        let param_line = self.attr_line(a, "param", fc);
        let remaps = self.list(a, "remap", fc)?;
        let remap_line = self.attr_line(a, "remap", fc);
        let common = self.process_common(a, scope, fc, Output::Log)?;
        let mut known = vec![
            "pkg",
            "exec",
            "name",
            "node-name",
            "exec_name",
            "namespace",
            "args",
            "ros_args",
            "param",
            "remap",
        ];
        known.extend(Self::COMMON);
        self.finish(a, fc, &known)?;
        if !run {
            return Ok(None);
        }
        let what = match &pkg {
            Some(p) => format!("node executable of package `{p}`"),
            None => "node executable".into(),
        };
        let program = self.resolve_program(fc, a.line, &exec, &what)?;
        let ns = match (&scope.namespace, &namespace) {
            (None, None) => None,
            (base, own) => Some(prefix_namespace(
                base.as_deref(),
                own.as_deref().unwrap_or(""),
            )),
        };
        let fqn = name.as_ref().map(|n| match ns.as_deref() {
            None | Some("/") => format!("/{n}"),
            Some(ns) => format!("{ns}/{n}"),
        });
        let mut argv = args;
        if !ros_args.is_empty() {
            argv.push("--ros-args".into());
            argv.extend(ros_args);
        }
        argv.push("--ros-args".into());
        if let Some(n) = &name {
            argv.extend(["-r".into(), format!("__node:={n}")]);
        }
        if let Some(ns) = &ns {
            argv.extend(["-r".into(), format!("__ns:={ns}")]);
        }
        for (k, v) in &scope.global_params {
            argv.extend(["-p".into(), format!("{k}:={v}")]);
        }
        for m in params {
            let mut p = Attrs::new("param", m, param_line);
            if let Some(from) = self.text(&mut p, "from", scope, fc)? {
                self.finish(&p, fc, &["from"])?;
                if !Path::new(&from).is_file() {
                    return Err(self.err(
                        fc,
                        param_line,
                        format!("param from: no params file {from}"),
                    ));
                }
                argv.extend(["--params-file".into(), from]);
                continue;
            }
            let mut values = Mapping::new();
            self.param_entry(&mut p, scope, fc, &mut values)?;
            let path = self.write_params_file(fc, param_line, fqn.as_deref(), values)?;
            argv.extend(["--params-file".into(), path.display().to_string()]);
        }
        let mut all_remaps = scope.remaps.clone();
        for m in remaps {
            let mut r = Attrs::new("remap", m, remap_line);
            let from = self.required(&mut r, "from", scope, fc)?;
            let to = self.required(&mut r, "to", scope, fc)?;
            self.finish(&r, fc, &["from", "to"])?;
            all_remaps.push((from, to));
        }
        for (from, to) in all_remaps {
            argv.extend(["-r".into(), format!("{from}:={to}")]);
        }
        let base = exec_name
            .or(name)
            .unwrap_or_else(|| exec.rsplit('/').next().unwrap_or(&exec).to_owned());
        let label = self.next_label(&base);
        Ok(Some(common.into_spec(label, program, argv)))
    }

    /// One `param` entry with a name: a value (typed as YAML types it), or nested `param`s.
    fn param_entry(
        &self,
        p: &mut Attrs<'_>,
        scope: &Scope,
        fc: &FileCtx<'_>,
        out: &mut Mapping,
    ) -> Result<(), LaunchError> {
        let name = self.required(p, "name", scope, fc)?;
        let value = p.get("value");
        let nested = self.list(p, "param", fc)?;
        self.finish(p, fc, &["name", "value", "param", "from"])?;
        match (value, nested.is_empty()) {
            (Some(_), false) => Err(self.err(
                fc,
                p.line,
                format!("param `{name}`: `value` and nested `param` exclude each other"),
            )),
            (None, true) => Err(self.err(
                fc,
                p.line,
                format!("param `{name}` needs a `value` (or nested `param`s)"),
            )),
            (Some(v), true) => {
                let typed = self.param_value(v, scope, fc, p.line, &name)?;
                out.insert(Value::String(name), typed);
                Ok(())
            }
            (None, false) => {
                let mut inner = Mapping::new();
                for m in nested {
                    let mut sub = Attrs::new("param", m, p.line);
                    self.param_entry(&mut sub, scope, fc, &mut inner)?;
                }
                out.insert(Value::String(name), Value::Mapping(inner));
                Ok(())
            }
        }
    }

    /// A string value is substituted, then typed by YAML's rules (`"$(var rate)"` → 2.0),
    /// as launch_ros does; lists are substituted item by item.
    fn param_value(
        &self,
        v: &Value,
        scope: &Scope,
        fc: &FileCtx<'_>,
        line: Option<usize>,
        name: &str,
    ) -> Result<Value, LaunchError> {
        Ok(match v {
            Value::String(s) => {
                let text = self.subst(fc, line, scope, s)?;
                match serde_yaml::from_str::<Value>(&text) {
                    Ok(
                        typed @ (Value::Bool(_)
                        | Value::Number(_)
                        | Value::String(_)
                        | Value::Sequence(_)),
                    ) => typed,
                    _ => Value::String(text),
                }
            }
            Value::Sequence(items) => Value::Sequence(
                items
                    .iter()
                    .map(|i| self.param_value(i, scope, fc, line, name))
                    .collect::<Result<_, _>>()?,
            ),
            Value::Bool(_) | Value::Number(_) => v.clone(),
            _ => {
                return Err(self.err(
                    fc,
                    line,
                    format!("param `{name}`: a value is a scalar or a list"),
                ));
            }
        })
    }

    fn write_params_file(
        &mut self,
        fc: &FileCtx<'_>,
        line: Option<usize>,
        fqn: Option<&str>,
        values: Mapping,
    ) -> Result<PathBuf, LaunchError> {
        self.params_counter += 1;
        let path = self
            .params_dir
            .join(format!("launch_params_{}.yaml", self.params_counter));
        let mut node = Mapping::new();
        node.insert("ros__parameters".into(), Value::Mapping(values));
        let mut doc = Mapping::new();
        doc.insert(fqn.unwrap_or("/**").into(), Value::Mapping(node));
        let text = serde_yaml::to_string(&doc)
            .map_err(|e| self.err(fc, line, format!("writing params: {e}")))?;
        std::fs::write(&path, text).map_err(|e| {
            self.err(
                fc,
                line,
                format!("cannot write params file {}: {e}", path.display()),
            )
        })?;
        Ok(path)
    }
}

struct ProcessCommon {
    cwd: Option<PathBuf>,
    output: Output,
    respawn: bool,
    respawn_delay: Duration,
    respawn_max_retries: Option<usize>,
    shutdown_on_exit: bool,
    sigterm_timeout: Duration,
    sigkill_timeout: Duration,
    prefix: Vec<String>,
    env: Vec<(String, String)>,
}

impl ProcessCommon {
    fn into_spec(self, label: String, program: PathBuf, args: Vec<String>) -> ProcessSpec {
        // A launch-prefix (e.g. `valgrind`, `taskset -c 1`) runs the command.
        let (program, args) = match self.prefix.split_first() {
            Some((p, rest)) => {
                let mut a = rest.to_vec();
                a.push(program.display().to_string());
                a.extend(args);
                (PathBuf::from(p), a)
            }
            None => (program, args),
        };
        ProcessSpec {
            label,
            program,
            args,
            cwd: self.cwd,
            env: self.env,
            output: self.output,
            respawn: self.respawn,
            respawn_delay: self.respawn_delay,
            respawn_max_retries: self.respawn_max_retries,
            shutdown_on_exit: self.shutdown_on_exit,
            sigterm_timeout: self.sigterm_timeout,
            sigkill_timeout: self.sigkill_timeout,
        }
    }
}

/// launch_ros's `prefix_namespace` + `make_namespace_absolute`: an absolute namespace
/// replaces the base, a relative one is appended to it.
fn prefix_namespace(base: Option<&str>, ns: &str) -> String {
    let ns = ns.trim_end_matches('/');
    let joined = if ns.starts_with('/') {
        ns.to_owned()
    } else {
        match base.map(|b| b.trim_end_matches('/')) {
            Some(b) if !b.is_empty() && !ns.is_empty() => format!("{b}/{ns}"),
            Some(b) if !b.is_empty() => b.to_owned(),
            _ => ns.to_owned(),
        }
    };
    if joined.starts_with('/') {
        joined
    } else {
        format!("/{joined}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn namespaces_compose_as_launch_ros_does() {
        assert_eq!(prefix_namespace(None, "a"), "/a");
        assert_eq!(prefix_namespace(Some("/a"), "b"), "/a/b");
        assert_eq!(prefix_namespace(Some("/a"), "/c"), "/c");
        assert_eq!(prefix_namespace(Some("/a"), ""), "/a");
        assert_eq!(prefix_namespace(None, ""), "/");
    }

    #[test]
    fn key_lines() {
        assert!(is_key_line("- node:", "node"));
        assert!(is_key_line("    - - node :", "node"));
        assert!(is_key_line("  \"name\": x", "name"));
        assert!(!is_key_line("  nodes: x", "node"));
        assert!(!is_key_line("  # node: x", "node"));
    }
}
