//! Runs a plan's processes and supervises them.
//!
//! - Each process runs in its own process group, so a terminal's Ctrl-C reaches only the
//!   launcher, which then stops the processes **one at a time in declaration order**
//!   (SIGINT; SIGTERM after `sigterm_timeout`; SIGKILL after `sigkill_timeout` more).
//!   ROS 2 launch signals all at once; stopping sources before their consumers lets each
//!   node publish its last outputs (a fusion node's final map) to a recorder declared
//!   after it. A second Ctrl-C kills whatever is left at once.
//! - Output is read line by line and printed with a per-process prefix (`[name-N] …`),
//!   coloured on a terminal, and written to `LOG_DIR/name-N.log` for `output: log|both`.
//! - `respawn` restarts a process that ended by itself, after `respawn_delay`;
//!   `on_exit: shutdown` ends the launch when that process ends.
//! - The launch fails (non-zero exit) when a process ends with an error that was not
//!   respawned, or a required (`on_exit: shutdown`) process fails.
//! - Each process's CPU time is read from `/proc/PID/stat` at every poll (Linux; elsewhere
//!   it stays 0), so that a launch can say what each node cost.

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use crate::describe::{Output, ProcessSpec};

/// How the run is shown.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Where `output: log|both` processes write `LABEL.log`.
    pub log_dir: PathBuf,
    /// ANSI colours on the prefixes.
    pub color: bool,
}

/// How one process ended (its last run, if respawned).
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessEnd {
    pub label: String,
    /// Exit code, or `None` when a signal ended it.
    pub code: Option<i32>,
    pub signal: Option<i32>,
    /// Started this many times (1 + respawns).
    pub starts: usize,
    /// Had to be sent SIGTERM or SIGKILL because it ignored SIGINT.
    pub escalated: bool,
    /// Seconds it ran, all runs together.
    pub wall_s: f64,
    /// CPU seconds (user + system) it used, all runs together, as last sampled (at most
    /// one poll, 20 ms, before it ended).
    pub cpu_s: f64,
}

/// What a finished launch did.
#[derive(Debug, Clone, Default)]
pub struct RunReport {
    pub ends: Vec<ProcessEnd>,
    /// Why the launch ended a failure, if it did.
    pub failures: Vec<String>,
}

impl RunReport {
    pub fn success(&self) -> bool {
        self.failures.is_empty()
    }
}

/// Counts SIGINT/SIGTERM arrivals (the first starts the shutdown, the second kills).
#[derive(Debug, Clone, Default)]
pub struct StopSignals {
    count: Arc<AtomicUsize>,
}

impl StopSignals {
    /// Installs the handlers for SIGINT and SIGTERM.
    pub fn install() -> std::io::Result<Self> {
        let me = Self::default();
        let count = me.count.clone();
        let mut signals = signal_hook::iterator::Signals::new([
            signal_hook::consts::SIGINT,
            signal_hook::consts::SIGTERM,
        ])?;
        std::thread::Builder::new()
            .name("launch-signals".into())
            .spawn(move || {
                for _ in signals.forever() {
                    count.fetch_add(1, Ordering::SeqCst);
                }
            })?;
        Ok(me)
    }

    /// As if a signal arrived (embedding and tests).
    pub fn raise(&self) {
        self.count.fetch_add(1, Ordering::SeqCst);
    }

    fn count(&self) -> usize {
        self.count.load(Ordering::SeqCst)
    }
}

enum State {
    Running(Child),
    RespawnAt(Instant),
    Done,
}

struct Slot {
    spec: ProcessSpec,
    state: State,
    starts: usize,
    last: Option<ProcessEnd>,
    escalated: bool,
    /// When the current run started.
    started: Instant,
    /// Wall and CPU seconds of the finished runs.
    wall_done: f64,
    cpu_done: f64,
    /// The current run's CPU seconds, as last sampled.
    cpu_now: f64,
}

/// CPU seconds (user + system) of a running process, from `/proc/PID/stat`; `None` where
/// that cannot be read (not Linux, or the process is gone).
fn cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) may hold spaces and parentheses: count from the last ')'.
    let rest = stat.get(stat.rfind(')')? + 1..)?;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // Fields 14 and 15 of proc(5) (utime, stime), 0-based 11 and 12 after field 2.
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some(ticks as f64 / clock_ticks_per_second())
}

fn clock_ticks_per_second() -> f64 {
    match nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK) {
        Ok(Some(t)) if t > 0 => t as f64,
        // USER_HZ, which Linux fixes at 100 for /proc on every architecture it runs on.
        _ => 100.0,
    }
}

/// Where the sequential shutdown is.
struct Stopping {
    /// Index of the process being stopped now.
    current: usize,
    phase: Phase,
    since: Instant,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Phase {
    NotSignalled,
    Interrupted,
    Terminated,
    Killed,
}

const POLL: Duration = Duration::from_millis(20);
const COLORS: [u8; 6] = [32, 33, 34, 35, 36, 31];

/// Runs every process of the plan until they have all ended; returns how they ended.
pub fn run(
    specs: &[ProcessSpec],
    opts: &RunOptions,
    stop: &StopSignals,
) -> std::io::Result<RunReport> {
    std::fs::create_dir_all(&opts.log_dir)?;
    let mut report = RunReport::default();
    let mut slots: Vec<Slot> = specs
        .iter()
        .map(|s| Slot {
            spec: s.clone(),
            state: State::Done,
            starts: 0,
            last: None,
            escalated: false,
            started: Instant::now(),
            wall_done: 0.0,
            cpu_done: 0.0,
            cpu_now: 0.0,
        })
        .collect();
    let mut stopping: Option<Stopping> = None;
    for i in 0..slots.len() {
        if let Err(e) = start(&mut slots[i], i, opts) {
            report
                .failures
                .push(format!("{}: {e}", slots[i].spec.label));
            launch_log(opts, "ERROR", &format!("{}: {e}", slots[i].spec.label));
            stopping = Some(begin_stop(opts, "a process could not be started"));
            break;
        }
    }
    let mut seen_signals = stop.count();
    loop {
        let signals = stop.count();
        if signals > seen_signals {
            seen_signals = signals;
            if stopping.is_none() {
                stopping = Some(begin_stop(opts, "signal received"));
            } else {
                launch_log(opts, "WARN", "second signal: killing every process now");
                for slot in slots.iter_mut() {
                    if let State::Running(child) = &slot.state {
                        slot.escalated = true;
                        let _ = send(child, Signal::SIGKILL);
                    }
                }
            }
        }
        for i in 0..slots.len() {
            let slot = &mut slots[i];
            match &mut slot.state {
                State::Running(child) => {
                    if let Some(c) = cpu_seconds(child.id()) {
                        slot.cpu_now = c;
                    }
                    let Some(status) = child.try_wait()? else {
                        continue;
                    };
                    let pid = child.id();
                    slot.wall_done += slot.started.elapsed().as_secs_f64();
                    slot.cpu_done += slot.cpu_now;
                    slot.cpu_now = 0.0;
                    let end = ProcessEnd {
                        label: slot.spec.label.clone(),
                        code: status.code(),
                        signal: exit_signal(&status),
                        starts: slot.starts,
                        escalated: slot.escalated,
                        wall_s: slot.wall_done,
                        cpu_s: slot.cpu_done,
                    };
                    log_exit(opts, &slot.spec, pid, &status);
                    slot.last = Some(end);
                    let failed = status.code().is_some_and(|c| c != 0)
                        || (stopping.is_none() && !status.success());
                    if stopping.is_some() {
                        slot.state = State::Done;
                        if failed {
                            report.failures.push(format!(
                                "{} failed while stopping ({})",
                                slot.spec.label,
                                describe_status(&status)
                            ));
                        }
                    } else if slot.spec.shutdown_on_exit {
                        slot.state = State::Done;
                        if failed {
                            report.failures.push(format!(
                                "{}, a required process (on_exit: shutdown), failed ({})",
                                slot.spec.label,
                                describe_status(&status)
                            ));
                        }
                        stopping = Some(begin_stop(
                            opts,
                            &format!("{} ended (on_exit: shutdown)", slot.spec.label),
                        ));
                    } else if slot.spec.respawn
                        && slot
                            .spec
                            .respawn_max_retries
                            .is_none_or(|max| slot.starts <= max)
                    {
                        launch_log(
                            opts,
                            "INFO",
                            &format!(
                                "{}: respawning in {:.1} s",
                                slot.spec.label,
                                slot.spec.respawn_delay.as_secs_f64()
                            ),
                        );
                        slot.state = State::RespawnAt(Instant::now() + slot.spec.respawn_delay);
                    } else {
                        slot.state = State::Done;
                        if failed {
                            report.failures.push(format!(
                                "{} died ({})",
                                slot.spec.label,
                                describe_status(&status)
                            ));
                        }
                    }
                }
                State::RespawnAt(at) => {
                    if stopping.is_some() {
                        slot.state = State::Done;
                    } else if Instant::now() >= *at
                        && let Err(e) = start(slot, i, opts)
                    {
                        report
                            .failures
                            .push(format!("{}: respawn failed: {e}", slot.spec.label));
                        slot.state = State::Done;
                    }
                }
                State::Done => {}
            }
        }
        if let Some(s) = &mut stopping {
            advance_stop(s, &mut slots, opts);
        }
        if slots.iter().all(|s| matches!(s.state, State::Done)) {
            break;
        }
        std::thread::sleep(POLL);
    }
    report.ends = slots.into_iter().filter_map(|s| s.last).collect();
    Ok(report)
}

fn begin_stop(opts: &RunOptions, why: &str) -> Stopping {
    launch_log(
        opts,
        "INFO",
        &format!("{why}: stopping every process, in launch order"),
    );
    Stopping {
        current: 0,
        phase: Phase::NotSignalled,
        since: Instant::now(),
    }
}

/// One step of the sequential stop: signal the current process, escalate on timeouts,
/// move on once it is gone.
fn advance_stop(s: &mut Stopping, slots: &mut [Slot], opts: &RunOptions) {
    while s.current < slots.len() {
        let slot = &mut slots[s.current];
        let State::Running(child) = &slot.state else {
            s.current += 1;
            s.phase = Phase::NotSignalled;
            continue;
        };
        let elapsed = s.since.elapsed();
        let next = match s.phase {
            Phase::NotSignalled => Some((Signal::SIGINT, Phase::Interrupted)),
            Phase::Interrupted if elapsed >= slot.spec.sigterm_timeout => {
                Some((Signal::SIGTERM, Phase::Terminated))
            }
            Phase::Terminated if elapsed >= slot.spec.sigkill_timeout => {
                Some((Signal::SIGKILL, Phase::Killed))
            }
            _ => None,
        };
        if let Some((sig, phase)) = next {
            if sig != Signal::SIGINT {
                slot.escalated = true;
                launch_log(
                    opts,
                    "WARN",
                    &format!(
                        "{} did not stop after {:.1} s: sending {sig}",
                        slot.spec.label,
                        elapsed.as_secs_f64()
                    ),
                );
            }
            let _ = send(child, sig);
            s.phase = phase;
            s.since = Instant::now();
        }
        return;
    }
}

fn send(child: &Child, sig: Signal) -> nix::Result<()> {
    let pid = i32::try_from(child.id()).map_err(|_| nix::errno::Errno::ESRCH)?;
    kill(Pid::from_raw(pid), sig)
}

fn exit_signal(status: &ExitStatus) -> Option<i32> {
    use std::os::unix::process::ExitStatusExt;
    status.signal()
}

fn describe_status(status: &ExitStatus) -> String {
    match (status.code(), exit_signal(status)) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!(
            "signal {}",
            Signal::try_from(s)
                .map(|s| s.to_string())
                .unwrap_or_else(|_| s.to_string())
        ),
        _ => "unknown status".into(),
    }
}

fn start(slot: &mut Slot, index: usize, opts: &RunOptions) -> std::io::Result<()> {
    use std::os::unix::process::CommandExt;
    let spec = &slot.spec;
    let mut cmd = Command::new(&spec.program);
    cmd.args(&spec.args)
        .envs(spec.env.iter().map(|(k, v)| (k, v)))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        // Its own process group: a terminal's Ctrl-C reaches the launcher only, which
        // then stops the processes in order.
        .process_group(0);
    if let Some(d) = &spec.cwd {
        cmd.current_dir(d);
    }
    let mut child = cmd.spawn().map_err(|e| {
        std::io::Error::new(
            e.kind(),
            format!("cannot start {}: {e}", spec.program.display()),
        )
    })?;
    slot.starts += 1;
    slot.started = Instant::now();
    slot.cpu_now = 0.0;
    launch_log(
        opts,
        "INFO",
        &format!(
            "{}: process started with pid [{}]: {}",
            spec.label,
            child.id(),
            command_line(spec)
        ),
    );
    let log_file = match spec.output {
        Output::Screen => None,
        Output::Log | Output::Both => {
            let path = opts.log_dir.join(format!("{}.log", spec.label));
            let f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)?;
            Some(Arc::new(std::sync::Mutex::new(f)))
        }
    };
    let prefix = if opts.color {
        format!(
            "\x1b[{}m[{}]\x1b[0m",
            COLORS[index % COLORS.len()],
            spec.label
        )
    } else {
        format!("[{}]", spec.label)
    };
    let streams: [(Box<dyn std::io::Read + Send>, bool); 2] = [
        (
            Box::new(child.stdout.take().expect("piped stdout")),
            spec.output != Output::Log,
        ),
        (Box::new(child.stderr.take().expect("piped stderr")), true),
    ];
    for (stream, to_screen) in streams {
        let prefix = prefix.clone();
        let log_file = log_file.clone();
        std::thread::Builder::new()
            .name(format!("out-{}", spec.label))
            .spawn(move || forward(stream, &prefix, to_screen, log_file))?;
    }
    slot.escalated = false;
    slot.state = State::Running(child);
    Ok(())
}

/// Copies a child's stream line by line to the terminal (prefixed) and its log file.
fn forward(
    stream: Box<dyn std::io::Read + Send>,
    prefix: &str,
    to_screen: bool,
    log_file: Option<Arc<std::sync::Mutex<std::fs::File>>>,
) {
    let mut reader = BufReader::new(stream);
    let mut buf = Vec::new();
    loop {
        buf.clear();
        match reader.read_until(b'\n', &mut buf) {
            Ok(0) | Err(_) => break,
            Ok(_) => {}
        }
        let line = String::from_utf8_lossy(&buf);
        let line = line.trim_end_matches(['\n', '\r']);
        if to_screen {
            let mut out = std::io::stdout().lock();
            let _ = writeln!(out, "{prefix} {line}");
        }
        if let Some(f) = &log_file
            && let Ok(mut f) = f.lock()
        {
            let _ = writeln!(f, "{line}");
        }
    }
}

fn command_line(spec: &ProcessSpec) -> String {
    std::iter::once(spec.program.display().to_string())
        .chain(spec.args.iter().cloned())
        .map(|w| {
            if w.is_empty() || w.contains(char::is_whitespace) {
                format!("'{w}'")
            } else {
                w
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn log_exit(opts: &RunOptions, spec: &ProcessSpec, pid: u32, status: &ExitStatus) {
    if status.success() {
        launch_log(
            opts,
            "INFO",
            &format!("{}: process has finished cleanly [pid {pid}]", spec.label),
        );
    } else {
        launch_log(
            opts,
            "ERROR",
            &format!(
                "{}: process has died [pid {pid}, {}]",
                spec.label,
                describe_status(status)
            ),
        );
    }
}

/// The launcher's own lines, in ROS 2 launch's shape (`[INFO] [launch]: …`).
fn launch_log(opts: &RunOptions, level: &str, msg: &str) {
    let mut out = std::io::stdout().lock();
    if opts.color && level != "INFO" {
        let _ = writeln!(out, "\x1b[1m[{level}] [launch]: {msg}\x1b[0m");
    } else {
        let _ = writeln!(out, "[{level}] [launch]: {msg}");
    }
}
