//! The supervisor on real processes (small sh scripts): stop order, escalation, respawn,
//! required processes, signals, log files.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use metriscope_launch::{Packages, RunOptions, RunReport, StopSignals, describe, run};

/// A script that waits until interrupted, then appends its name to `order` and exits 0.
const POLITE: &str = r#"trap 'echo "$1" >> "$2"; kill $pid 2>/dev/null; exit 0' INT
echo "$1 up"
sleep 30 & pid=$!
wait $pid
"#;

/// Ignores SIGINT; stops on SIGTERM.
const STUBBORN: &str = r#"trap '' INT
trap 'echo "$1 terminated" >> "$2"; kill $pid 2>/dev/null; exit 0' TERM
sleep 30 & pid=$!
wait $pid
wait $pid
"#;

struct Case {
    dir: tempfile::TempDir,
}

impl Case {
    fn new() -> Self {
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::write(dir.path().join("polite.sh"), POLITE).expect("script");
        std::fs::write(dir.path().join("stubborn.sh"), STUBBORN).expect("script");
        Self { dir }
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    fn launch(&self, text: &str, stop: &StopSignals) -> (RunReport, Duration) {
        let file = self.path("t.launch.yaml");
        std::fs::write(&file, text).expect("launch file");
        let packages = Packages {
            share: Default::default(),
            bin_dirs: vec![],
        };
        let params = self.path("params");
        std::fs::create_dir_all(&params).expect("params dir");
        let plan = describe(&file, &[], &packages, &params).expect("describe");
        let opts = RunOptions {
            log_dir: self.path("log"),
            color: false,
        };
        let t0 = Instant::now();
        let report = run(&plan.processes, &opts, stop).expect("run");
        (report, t0.elapsed())
    }

    fn read(&self, name: &str) -> String {
        std::fs::read_to_string(self.path(name)).unwrap_or_default()
    }
}

fn script(dir: &Path, name: &str) -> String {
    dir.join(name).display().to_string()
}

#[test]
fn a_required_process_ending_stops_the_rest_in_launch_order() {
    let c = Case::new();
    let d = c.dir.path();
    let order = script(d, "order.txt");
    let text = format!(
        r#"
launch:
- executable: {{name: source, cmd: "sh -c 'sleep 1.5; echo played'", on_exit: shutdown, output: screen}}
- executable: {{name: first, cmd: "sh {p} first {order}", output: screen}}
- executable: {{name: second, cmd: "sh {p} second {order}", output: screen}}
- executable: {{name: recorder, cmd: "sh {p} recorder {order}", output: screen}}
"#,
        p = script(d, "polite.sh"),
    );
    let (report, took) = c.launch(&text, &StopSignals::default());
    assert!(report.success(), "{:?}", report.failures);
    assert_eq!(c.read("order.txt"), "first\nsecond\nrecorder\n");
    assert_eq!(report.ends.len(), 4);
    assert!(
        report
            .ends
            .iter()
            .all(|e| e.code == Some(0) && !e.escalated)
    );
    assert!(took < Duration::from_secs(10), "{took:?}");
}

#[test]
fn a_process_that_ignores_sigint_gets_sigterm_after_its_timeout() {
    let c = Case::new();
    let d = c.dir.path();
    let order = script(d, "order.txt");
    let text = format!(
        r#"
launch:
- executable: {{name: source, cmd: "sh -c 'sleep 1.5'", on_exit: shutdown}}
- executable: {{name: stubborn, cmd: "sh {s} stubborn {order}", sigterm_timeout: 0.5}}
- executable: {{name: after, cmd: "sh {p} after {order}"}}
"#,
        s = script(d, "stubborn.sh"),
        p = script(d, "polite.sh"),
    );
    let (report, took) = c.launch(&text, &StopSignals::default());
    assert!(report.success(), "{:?}", report.failures);
    assert_eq!(c.read("order.txt"), "stubborn terminated\nafter\n");
    let stubborn = report
        .ends
        .iter()
        .find(|e| e.label == "stubborn-2")
        .expect("end");
    assert!(stubborn.escalated);
    // SIGINT, then 0.5 s, then SIGTERM: well under SIGKILL's default 5 s more.
    assert!(took >= Duration::from_millis(1950), "{took:?}");
    assert!(took < Duration::from_secs(7), "{took:?}");
}

#[test]
fn respawn_restarts_up_to_its_limit_and_a_dead_process_fails_the_launch() {
    let c = Case::new();
    let text = r#"
launch:
- executable: {name: flaky, cmd: "sh -c 'echo try >> $0; exit 3' COUNT", respawn: "true", respawn_delay: 0.1, respawn_max_retries: 2, cwd: DIR}
"#
    .replace("DIR", &c.dir.path().display().to_string())
    .replace("COUNT", &script(c.dir.path(), "count.txt"));
    let (report, _) = c.launch(&text, &StopSignals::default());
    assert_eq!(c.read("count.txt"), "try\ntry\ntry\n");
    assert_eq!(report.ends[0].starts, 3);
    assert_eq!(report.ends[0].code, Some(3));
    assert!(!report.success());
    assert!(
        report.failures[0].contains("flaky-1 died (exit code 3)"),
        "{:?}",
        report.failures
    );
}

#[test]
fn a_failing_required_process_fails_the_launch() {
    let c = Case::new();
    let d = c.dir.path();
    let text = format!(
        r#"
launch:
- executable: {{name: source, cmd: "sh -c 'sleep 1.5; exit 4'", on_exit: shutdown}}
- executable: {{name: node, cmd: "sh {p} node {o}"}}
"#,
        p = script(d, "polite.sh"),
        o = script(d, "order.txt"),
    );
    let (report, _) = c.launch(&text, &StopSignals::default());
    assert!(!report.success());
    assert!(
        report.failures[0]
            .contains("source-1, a required process (on_exit: shutdown), failed (exit code 4)"),
        "{:?}",
        report.failures
    );
    assert_eq!(c.read("order.txt"), "node\n");
}

#[test]
fn a_signal_stops_everything_and_log_output_goes_to_the_log_file() {
    let c = Case::new();
    let d = c.dir.path();
    let text = format!(
        r#"
launch:
- executable: {{name: a, cmd: "sh {p} a {o}", output: log}}
- executable: {{name: b, cmd: "sh {p} b {o}", output: both}}
"#,
        p = script(d, "polite.sh"),
        o = script(d, "order.txt"),
    );
    let stop = StopSignals::default();
    let raiser = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(1500));
            stop.raise();
        })
    };
    let (report, _) = c.launch(&text, &stop);
    raiser.join().expect("raiser");
    assert!(report.success(), "{:?}", report.failures);
    assert_eq!(c.read("order.txt"), "a\nb\n");
    assert_eq!(c.read("log/a-1.log"), "a up\n");
    assert_eq!(c.read("log/b-2.log"), "b up\n");
}

#[test]
fn a_program_that_cannot_start_is_named() {
    let c = Case::new();
    let file = c.path("t.launch.yaml");
    std::fs::write(
        &file,
        "launch:\n- executable: {cmd: no-such-program-here}\n",
    )
    .expect("write");
    let err = describe(&file, &[], &Packages::default(), c.dir.path()).expect_err("missing");
    assert!(
        err.to_string()
            .contains(":2: program `no-such-program-here` not found"),
        "{err}"
    );
}
