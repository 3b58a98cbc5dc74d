//! `metriscope launch FILE [name:=value …]`: the node graph of a ROS 2 YAML launch file,
//! each node its own process (`metriscope_launch`).

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::{Context as _, bail};
use metriscope_launch::{Packages, RunOptions, StopSignals};

/// Options of `launch`.
#[derive(Debug, clap::Args)]
pub struct LaunchArgs {
    /// The launch file (`*.launch.yaml`).
    pub file: PathBuf,
    /// Launch arguments, `name:=value`.
    #[arg(value_name = "NAME:=VALUE")]
    pub args: Vec<String>,
    /// List the file's launch arguments (with defaults and descriptions) and exit.
    #[arg(short = 's', long)]
    pub show_args: bool,
    /// Print each process's command line and exit without starting anything.
    #[arg(long)]
    pub print: bool,
    /// Where process logs and the generated params files go (default: $ROS_LOG_DIR, else
    /// $ROS_HOME/log, else ~/.ros/log, in a directory per launch).
    #[arg(long, value_name = "DIR")]
    pub log_dir: Option<PathBuf>,
    /// Colour the per-process prefixes: auto (on a terminal), always, never.
    #[arg(long, default_value = "auto", value_parser = ["auto", "always", "never"])]
    pub color: String,
    /// Write what each process cost (wall and CPU seconds, exit) as JSON here when the
    /// launch ends (it is printed as a table either way).
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
}

/// One process's line of the launch report.
#[derive(Debug, serde::Serialize)]
struct ProcessCost {
    label: String,
    starts: usize,
    exit: String,
    wall_s: f64,
    cpu_s: f64,
    /// CPU time over wall time, in % of one core.
    cpu_percent: f64,
}

fn costs(report: &metriscope_launch::RunReport) -> Vec<ProcessCost> {
    report
        .ends
        .iter()
        .map(|e| ProcessCost {
            label: e.label.clone(),
            starts: e.starts,
            exit: match (e.code, e.signal) {
                (Some(c), _) => format!("code {c}"),
                (None, Some(s)) => format!("signal {s}"),
                _ => "?".into(),
            },
            wall_s: e.wall_s,
            cpu_s: e.cpu_s,
            cpu_percent: if e.wall_s > 0.0 {
                100.0 * e.cpu_s / e.wall_s
            } else {
                0.0
            },
        })
        .collect()
}

fn default_log_root() -> PathBuf {
    if let Some(d) = std::env::var_os("ROS_LOG_DIR") {
        return PathBuf::from(d);
    }
    if let Some(h) = std::env::var_os("ROS_HOME") {
        return PathBuf::from(h).join("log");
    }
    std::env::var_os("HOME")
        .map(|h| PathBuf::from(h).join(".ros/log"))
        .unwrap_or_else(|| std::env::temp_dir().join("ros_log"))
}

/// `find-pkg-share metriscope` is the workspace (or `METRISCOPE_ROOT`); programs are
/// looked for next to this binary first, where cargo builds the nodes.
fn packages() -> Packages {
    let mut p = Packages::default();
    let root = metriscope_robot::workspace_root();
    p.share
        .insert("metriscope".into(), root.canonicalize().unwrap_or(root));
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(PathBuf::from))
    {
        p.bin_dirs.push(dir);
    }
    p
}

pub fn run(a: &LaunchArgs) -> anyhow::Result<()> {
    let cli_args = metriscope_launch::parse_launch_args(&a.args).map_err(anyhow::Error::msg)?;
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let log_dir = a.log_dir.clone().unwrap_or_else(|| {
        default_log_root().join(format!("metriscope-launch-{stamp}-{}", std::process::id()))
    });
    let params_dir = log_dir.join("params");
    std::fs::create_dir_all(&params_dir)
        .with_context(|| format!("creating {}", params_dir.display()))?;
    let plan = metriscope_launch::describe(&a.file, &cli_args, &packages(), &params_dir);
    // `--show-args` works even when required arguments are missing.
    if a.show_args {
        let args = match &plan {
            Ok(p) => p.args.clone(),
            Err(_) => metriscope_launch::describe::declared_args(&a.file)?,
        };
        println!("Arguments (pass arguments as '<name>:=<value>'):");
        for d in args {
            println!("\n    '{}':", d.name);
            println!(
                "        {}",
                d.description.as_deref().unwrap_or("no description given")
            );
            match &d.default {
                Some(v) => println!("        (default: '{v}')"),
                None => println!("        (required)"),
            }
        }
        return Ok(());
    }
    let plan = plan?;
    if a.print {
        for p in &plan.processes {
            println!("[{}] {} {}", p.label, p.program.display(), p.args.join(" "));
        }
        return Ok(());
    }
    if plan.processes.is_empty() {
        bail!("{} starts no process", a.file.display());
    }
    let color = match a.color.as_str() {
        "always" => true,
        "never" => false,
        _ => std::io::stdout().is_terminal(),
    };
    println!(
        "[INFO] [launch]: {} processes; logs and params files in {}",
        plan.processes.len(),
        log_dir.display()
    );
    let stop = StopSignals::install().context("installing signal handlers")?;
    let report = metriscope_launch::run(&plan.processes, &RunOptions { log_dir, color }, &stop)?;
    let costs = costs(&report);
    println!("[INFO] [launch]: what each process cost (CPU % of one core over its run)");
    println!("| process | starts | exit | wall s | CPU s | CPU % |");
    println!("|---|---|---|---|---|---|");
    for c in &costs {
        println!(
            "| {} | {} | {} | {:.1} | {:.1} | {:.0} |",
            c.label, c.starts, c.exit, c.wall_s, c.cpu_s, c.cpu_percent
        );
    }
    if let Some(path) = &a.report {
        std::fs::write(path, serde_json::to_string_pretty(&costs)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if !report.success() {
        bail!("launch failed: {}", report.failures.join("; "));
    }
    Ok(())
}
