//! Launch substitutions, `$(name arg …)`, as ROS 2 launch's frontends write them:
//! `var`, `env`, `find-pkg-share`, `find-pkg-prefix`, `find-exec`, `dirname`, `filename`,
//! `not`, `and`, `or`, `equals`, `not-equals`, `if`. Substitutions nest
//! (`$(var $(var which))`); an argument may be quoted ('…' or "…") to hold spaces.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Why a text could not be substituted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SubstError {
    #[error("`{text}`: {reason}")]
    Syntax { text: String, reason: String },
    #[error("$(var {name}): no launch argument or `let` named `{name}` is set here{known}")]
    UndefinedVar { name: String, known: String },
    #[error("$(env {name}): the environment variable is not set and no default is given")]
    UnsetEnv { name: String },
    #[error("$(find-pkg-…) {pkg}: unknown package (known here: {known})")]
    UnknownPackage { pkg: String, known: String },
    #[error("$(find-exec {name}): not found next to this program or on PATH")]
    ExecNotFound { name: String },
    #[error("$({name} …) takes {expected} argument(s), got {got}")]
    Arity {
        name: String,
        expected: &'static str,
        got: usize,
    },
    #[error("`{value}` is not a boolean (true, false, 1 or 0)")]
    NotBool { value: String },
    #[error(
        "$({name} …) is not supported by metriscope launch (supported: var, env, find-pkg-share, find-pkg-prefix, find-exec, dirname, filename, not, and, or, equals, not-equals, if)"
    )]
    Unsupported { name: String },
}

/// Where packages and programs are (what `find-pkg-share` and `find-exec` look in).
#[derive(Debug, Clone, Default)]
pub struct Packages {
    /// Package name → its share directory.
    pub share: BTreeMap<String, PathBuf>,
    /// Directories searched for programs before `PATH` (the running binary's own first).
    pub bin_dirs: Vec<PathBuf>,
}

impl Packages {
    /// The program `name`: a path as given, else the first match in `bin_dirs`, then `PATH`.
    pub fn find_exec(&self, name: &str) -> Option<PathBuf> {
        if name.contains('/') {
            let p = PathBuf::from(name);
            return p.is_file().then_some(p);
        }
        let path_dirs = std::env::var_os("PATH")
            .map(|p| std::env::split_paths(&p).collect::<Vec<_>>())
            .unwrap_or_default();
        self.bin_dirs
            .iter()
            .chain(path_dirs.iter())
            .map(|d| d.join(name))
            .find(|p| p.is_file())
    }

    fn share_of(&self, pkg: &str) -> Result<&Path, SubstError> {
        self.share
            .get(pkg)
            .map(PathBuf::as_path)
            .ok_or_else(|| SubstError::UnknownPackage {
                pkg: pkg.to_owned(),
                known: self.share.keys().cloned().collect::<Vec<_>>().join(", "),
            })
    }
}

/// What substitutions read: the launch configurations in scope, the current file, packages.
#[derive(Debug, Clone, Copy)]
pub struct SubstContext<'a> {
    pub vars: &'a BTreeMap<String, String>,
    pub file: &'a Path,
    pub packages: &'a Packages,
}

#[derive(Debug, Clone, PartialEq)]
enum Part {
    Lit(String),
    Sub { name: String, args: Vec<Vec<Part>> },
}

/// Substitutes every `$(…)` in `text`.
pub fn substitute(text: &str, ctx: &SubstContext<'_>) -> Result<String, SubstError> {
    let parts = parse(text)?;
    eval_parts(&parts, ctx)
}

/// Splits a command line into words (whitespace outside quotes and outside `$(…)`), then
/// substitutes each word; a substitution never splits a word, as in ROS 2 launch.
pub fn substitute_words(text: &str, ctx: &SubstContext<'_>) -> Result<Vec<String>, SubstError> {
    let mut p = Parser::new(text);
    let mut words = Vec::new();
    loop {
        p.skip_ws();
        if p.at_end() {
            break;
        }
        let word = p.word(false)?;
        words.push(eval_parts(&word, ctx)?);
    }
    Ok(words)
}

/// A launch boolean: true/false/1/0, any case (ROS 2's condition rule).
pub fn parse_bool(value: &str) -> Result<bool, SubstError> {
    match value.trim().to_ascii_lowercase().as_str() {
        "true" | "1" => Ok(true),
        "false" | "0" => Ok(false),
        _ => Err(SubstError::NotBool {
            value: value.to_owned(),
        }),
    }
}

fn parse(text: &str) -> Result<Vec<Part>, SubstError> {
    let mut p = Parser::new(text);
    let mut parts = Vec::new();
    let mut lit = String::new();
    while let Some(c) = p.peek() {
        if p.starts_sub() {
            if !lit.is_empty() {
                parts.push(Part::Lit(std::mem::take(&mut lit)));
            }
            parts.push(p.sub()?);
        } else {
            lit.push(c);
            p.pos += c.len_utf8();
        }
    }
    if !lit.is_empty() {
        parts.push(Part::Lit(lit));
    }
    Ok(parts)
}

struct Parser<'t> {
    text: &'t str,
    pos: usize,
}

impl<'t> Parser<'t> {
    fn new(text: &'t str) -> Self {
        Self { text, pos: 0 }
    }

    fn peek(&self) -> Option<char> {
        self.text[self.pos..].chars().next()
    }

    fn at_end(&self) -> bool {
        self.pos >= self.text.len()
    }

    fn starts_sub(&self) -> bool {
        self.text[self.pos..].starts_with("$(")
    }

    fn error(&self, reason: impl Into<String>) -> SubstError {
        SubstError::Syntax {
            text: self.text.to_owned(),
            reason: reason.into(),
        }
    }

    fn skip_ws(&mut self) {
        while let Some(c) = self.peek() {
            if !c.is_whitespace() {
                break;
            }
            self.pos += c.len_utf8();
        }
    }

    /// `$(name args…)`, the cursor on `$`.
    fn sub(&mut self) -> Result<Part, SubstError> {
        self.pos += 2;
        self.skip_ws();
        let start = self.pos;
        while let Some(c) = self.peek() {
            if c.is_whitespace() || c == ')' {
                break;
            }
            self.pos += c.len_utf8();
        }
        let name = self.text[start..self.pos].to_owned();
        if name.is_empty() {
            return Err(self.error("`$(` without a substitution name"));
        }
        let mut args = Vec::new();
        loop {
            self.skip_ws();
            match self.peek() {
                None => return Err(self.error(format!("`$({name}` is not closed by `)`"))),
                Some(')') => {
                    self.pos += 1;
                    return Ok(Part::Sub { name, args });
                }
                Some(_) => args.push(self.word(true)?),
            }
        }
    }

    /// One word: literal characters, quoted strings and substitutions up to whitespace
    /// (or an unquoted `)` inside a substitution).
    fn word(&mut self, in_sub: bool) -> Result<Vec<Part>, SubstError> {
        let mut parts = Vec::new();
        let mut lit = String::new();
        while let Some(c) = self.peek() {
            if c.is_whitespace() || (in_sub && c == ')') {
                break;
            }
            if self.starts_sub() {
                if !lit.is_empty() {
                    parts.push(Part::Lit(std::mem::take(&mut lit)));
                }
                parts.push(self.sub()?);
                continue;
            }
            if c == '\'' || c == '"' {
                self.pos += 1;
                let start = self.pos;
                let Some(len) = self.text[start..].find(c) else {
                    return Err(self.error(format!("quote {c} is not closed")));
                };
                // Quoted text may itself hold substitutions.
                let inner = parse(&self.text[start..start + len])?;
                if !lit.is_empty() {
                    parts.push(Part::Lit(std::mem::take(&mut lit)));
                }
                parts.extend(inner);
                // An empty quoted argument ('') is still an argument.
                parts.push(Part::Lit(String::new()));
                self.pos = start + len + 1;
                continue;
            }
            lit.push(c);
            self.pos += c.len_utf8();
        }
        if !lit.is_empty() || parts.is_empty() {
            parts.push(Part::Lit(lit));
        }
        Ok(parts)
    }
}

fn eval_parts(parts: &[Part], ctx: &SubstContext<'_>) -> Result<String, SubstError> {
    let mut out = String::new();
    for part in parts {
        match part {
            Part::Lit(s) => out.push_str(s),
            Part::Sub { name, args } => {
                let args = args
                    .iter()
                    .map(|a| eval_parts(a, ctx))
                    .collect::<Result<Vec<_>, _>>()?;
                out.push_str(&eval_sub(name, &args, ctx)?);
            }
        }
    }
    Ok(out)
}

fn arity(name: &str, args: &[String], expected: &'static str, ok: bool) -> Result<(), SubstError> {
    if ok {
        Ok(())
    } else {
        Err(SubstError::Arity {
            name: name.to_owned(),
            expected,
            got: args.len(),
        })
    }
}

fn bool_text(b: bool) -> String {
    if b { "true" } else { "false" }.to_owned()
}

fn eval_sub(name: &str, args: &[String], ctx: &SubstContext<'_>) -> Result<String, SubstError> {
    let n = args.len();
    match name {
        "var" => {
            arity(name, args, "1", n == 1)?;
            ctx.vars
                .get(&args[0])
                .cloned()
                .ok_or_else(|| SubstError::UndefinedVar {
                    name: args[0].clone(),
                    known: if ctx.vars.is_empty() {
                        String::new()
                    } else {
                        format!(
                            " (set: {})",
                            ctx.vars.keys().cloned().collect::<Vec<_>>().join(", ")
                        )
                    },
                })
        }
        "env" => {
            arity(name, args, "1 or 2", n == 1 || n == 2)?;
            match std::env::var(&args[0]) {
                Ok(v) => Ok(v),
                Err(_) => args.get(1).cloned().ok_or_else(|| SubstError::UnsetEnv {
                    name: args[0].clone(),
                }),
            }
        }
        "find-pkg-share" | "find-pkg-prefix" => {
            arity(name, args, "1", n == 1)?;
            Ok(ctx.packages.share_of(&args[0])?.display().to_string())
        }
        "find-exec" => {
            arity(name, args, "1", n == 1)?;
            ctx.packages
                .find_exec(&args[0])
                .map(|p| p.display().to_string())
                .ok_or_else(|| SubstError::ExecNotFound {
                    name: args[0].clone(),
                })
        }
        "dirname" => {
            arity(name, args, "0", n == 0)?;
            Ok(ctx
                .file
                .parent()
                .unwrap_or(Path::new("."))
                .display()
                .to_string())
        }
        "filename" => {
            arity(name, args, "0", n == 0)?;
            Ok(ctx.file.display().to_string())
        }
        "not" => {
            arity(name, args, "1", n == 1)?;
            Ok(bool_text(!parse_bool(&args[0])?))
        }
        "and" | "or" => {
            arity(name, args, "2", n == 2)?;
            let (a, b) = (parse_bool(&args[0])?, parse_bool(&args[1])?);
            Ok(bool_text(if name == "and" { a && b } else { a || b }))
        }
        "equals" | "not-equals" => {
            arity(name, args, "2", n == 2)?;
            let equal = values_equal(&args[0], &args[1]);
            Ok(bool_text(if name == "equals" { equal } else { !equal }))
        }
        "if" => {
            arity(name, args, "2 or 3", n == 2 || n == 3)?;
            Ok(if parse_bool(&args[0])? {
                args[1].clone()
            } else {
                args.get(2).cloned().unwrap_or_default()
            })
        }
        _ => Err(SubstError::Unsupported {
            name: name.to_owned(),
        }),
    }
}

/// ROS 2's `equals` compares as booleans or numbers where both sides are such, else as text.
fn values_equal(a: &str, b: &str) -> bool {
    if let (Ok(x), Ok(y)) = (parse_bool(a), parse_bool(b)) {
        return x == y;
    }
    if let (Ok(x), Ok(y)) = (a.trim().parse::<f64>(), b.trim().parse::<f64>()) {
        return x == y;
    }
    a == b
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ctx_with<'a>(
        vars: &'a BTreeMap<String, String>,
        packages: &'a Packages,
    ) -> SubstContext<'a> {
        SubstContext {
            vars,
            file: Path::new("/ws/launch_configs/replay.launch.yaml"),
            packages,
        }
    }

    fn sub(text: &str, c: &SubstContext<'_>) -> String {
        substitute(text, c).unwrap_or_else(|e| panic!("{text}: {e}"))
    }

    fn vars(pairs: &[(&str, &str)]) -> BTreeMap<String, String> {
        pairs
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect()
    }

    #[test]
    fn substitutes_nested_and_quoted() {
        let v = vars(&[("which", "bag"), ("bag", "/data/a b.mcap"), ("rate", "2")]);
        let mut packages = Packages::default();
        packages
            .share
            .insert("metriscope".into(), PathBuf::from("/ws"));
        let c = ctx_with(&v, &packages);
        assert_eq!(sub("$(var $(var which))", &c), "/data/a b.mcap");
        assert_eq!(
            sub("$(find-pkg-share metriscope)/weights/x", &c),
            "/ws/weights/x"
        );
        assert_eq!(sub("$(dirname)/p.yaml", &c), "/ws/launch_configs/p.yaml");
        assert_eq!(sub("a $ b $", &c), "a $ b $");
        assert_eq!(
            sub("$(env METRISCOPE_SURELY_UNSET_VAR 'de fault')", &c),
            "de fault"
        );
        assert_eq!(sub("$(equals $(var rate) 2.0)", &c), "true");
        assert_eq!(sub("$(not-equals '' '')", &c), "false");
        assert_eq!(sub("$(not-equals $(var bag) '')", &c), "true");
        assert_eq!(sub("$(if $(not 0) yes no)", &c), "yes");
        assert_eq!(sub("$(and true $(or 0 1))", &c), "true");
        // Words: a substitution that expands to spaces stays one argument.
        assert_eq!(
            substitute_words("play $(var bag)  --rate '$(var rate)' ''", &c).expect("words"),
            vec!["play", "/data/a b.mcap", "--rate", "2", ""]
        );
    }

    #[test]
    fn errors_name_what_is_wrong() {
        let v = vars(&[("bag", "x")]);
        let packages = Packages::default();
        let c = ctx_with(&v, &packages);
        assert_eq!(
            substitute("$(var rate)", &c),
            Err(SubstError::UndefinedVar {
                name: "rate".into(),
                known: " (set: bag)".into()
            })
        );
        assert!(matches!(
            substitute("$(find-pkg-share nope)", &c),
            Err(SubstError::UnknownPackage { .. })
        ));
        assert!(matches!(
            substitute("$(var bag", &c),
            Err(SubstError::Syntax { .. })
        ));
        assert!(matches!(
            substitute("$(command ls)", &c),
            Err(SubstError::Unsupported { .. })
        ));
        assert!(matches!(
            substitute("$(var)", &c),
            Err(SubstError::Arity { .. })
        ));
        assert!(matches!(
            substitute("$(not maybe)", &c),
            Err(SubstError::NotBool { .. })
        ));
        assert!(matches!(
            substitute("$(env METRISCOPE_SURELY_UNSET_VAR)", &c),
            Err(SubstError::UnsetEnv { .. })
        ));
    }
}
