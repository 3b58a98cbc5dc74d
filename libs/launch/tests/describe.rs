//! Launch files → command lines, checked against what launch_ros builds for the same
//! entities (its `Node._perform_substitutions` order: `--ros-args -r __node:= -r __ns:=
//! -p globals --params-file … -r remaps`), and named errors with the line.

use std::path::{Path, PathBuf};

use metriscope_launch::{Packages, Plan, describe};

struct Ws {
    dir: tempfile::TempDir,
    packages: Packages,
}

fn ws() -> Ws {
    let dir = tempfile::tempdir().expect("tempdir");
    let bin = dir.path().join("bin");
    std::fs::create_dir_all(&bin).expect("bin");
    for exe in ["talker", "listener", "metriscope"] {
        std::fs::write(bin.join(exe), "#!/bin/sh\n").expect("exe");
    }
    std::fs::create_dir_all(dir.path().join("params")).expect("params");
    let mut packages = Packages::default();
    packages
        .share
        .insert("metriscope".into(), dir.path().to_owned());
    packages.bin_dirs = vec![bin];
    Ws { dir, packages }
}

impl Ws {
    fn file(&self, name: &str, text: &str) -> PathBuf {
        let p = self.dir.path().join(name);
        std::fs::write(&p, text).expect("write launch file");
        p
    }

    fn describe(&self, file: &Path, args: &[(&str, &str)]) -> Result<Plan, String> {
        let args: Vec<(String, String)> = args
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect();
        describe(file, &args, &self.packages, &self.dir.path().join("params"))
            .map_err(|e| e.to_string())
    }

    fn bin(&self, exe: &str) -> PathBuf {
        self.dir.path().join("bin").join(exe)
    }
}

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

#[test]
fn a_node_gets_the_command_line_launch_ros_gives_it() {
    let w = ws();
    std::fs::write(
        w.dir.path().join("talker.params.yaml"),
        "/**:\n  ros__parameters:\n    rate: 1.0\n",
    )
    .expect("params");
    let f = w.file(
        "a.launch.yaml",
        r#"
launch:
- arg: {name: rate, default: "2.5", description: "publish rate"}
- set_parameter: {name: use_sim_time, value: "true"}
- node:
    pkg: metriscope
    exec: talker
    name: chat
    namespace: left
    args: "--input '$(var rate) x.mcap'"
    output: screen
    respawn: "true"
    respawn_delay: 1.5
    param:
    - name: rate
      value: $(var rate)
    - name: frame
      value: camera
    - name: gains
      param:
      - {name: p, value: 1}
    - from: $(find-pkg-share metriscope)/talker.params.yaml
    remap:
    - {from: chatter, to: /camera/image_raw}
"#,
    );
    let plan = w.describe(&f, &[("rate", "4")]).expect("describe");
    assert_eq!(plan.processes.len(), 1);
    let p = &plan.processes[0];
    assert_eq!(p.label, "chat-1");
    assert_eq!(p.program, w.bin("talker"));
    assert!(p.respawn);
    assert_eq!(p.respawn_delay.as_secs_f64(), 1.5);
    let params = w.dir.path().join("params");
    let pf = |n: usize| {
        params
            .join(format!("launch_params_{n}.yaml"))
            .display()
            .to_string()
    };
    let share = w
        .dir
        .path()
        .join("talker.params.yaml")
        .display()
        .to_string();
    assert_eq!(
        p.args,
        s(&[
            "--input",
            "4 x.mcap",
            "--ros-args",
            "-r",
            "__node:=chat",
            "-r",
            "__ns:=/left",
            "-p",
            "use_sim_time:=true",
            "--params-file",
            &pf(1),
            "--params-file",
            &pf(2),
            "--params-file",
            &pf(3),
            "--params-file",
            &share,
            "-r",
            "chatter:=/camera/image_raw",
        ])
    );
    // One params file per named entry, keyed by the node's full name, typed by YAML.
    let first: serde_yaml::Value =
        serde_yaml::from_str(&std::fs::read_to_string(pf(1)).expect("read")).expect("yaml");
    assert_eq!(
        first["/left/chat"]["ros__parameters"]["rate"].as_i64(),
        Some(4)
    );
    let second: serde_yaml::Value =
        serde_yaml::from_str(&std::fs::read_to_string(pf(2)).expect("read")).expect("yaml");
    assert_eq!(
        second["/left/chat"]["ros__parameters"]["frame"].as_str(),
        Some("camera")
    );
    let third: serde_yaml::Value =
        serde_yaml::from_str(&std::fs::read_to_string(pf(3)).expect("read")).expect("yaml");
    assert_eq!(
        third["/left/chat"]["ros__parameters"]["gains"]["p"].as_i64(),
        Some(1)
    );
    assert_eq!(plan.args.len(), 1);
    assert_eq!(plan.args[0].description.as_deref(), Some("publish rate"));
}

#[test]
fn groups_includes_lets_and_conditions_scope_as_ros2_launch_does() {
    let w = ws();
    w.file(
        "inner.launch.yaml",
        r#"
launch:
- arg: {name: who, default: nobody}
- let: {name: leaked, value: "yes"}
- node: {pkg: metriscope, exec: listener, name: "$(var who)"}
"#,
    );
    let f = w.file(
        "outer.launch.yaml",
        r#"
launch:
- arg: {name: record, default: ""}
- let: {name: base, value: robot}
- group:
  - push-ros-namespace: {namespace: $(var base)}
  - push-ros-namespace: {namespace: left}
  - node: {pkg: metriscope, exec: talker, name: a}
  - let: {name: base, value: changed}
- group:
    scoped: false
    children:
    - let: {name: unscoped, value: seen}
- include:
    file: $(dirname)/inner.launch.yaml
    arg:
    - {name: who, value: "$(var base)_$(var unscoped)"}
- node: {pkg: metriscope, exec: talker, name: b, if: "$(not-equals '$(var record)' '')"}
- node: {pkg: metriscope, exec: talker, name: c, unless: "$(var record)"}
- executable:
    cmd: metriscope bag record --all -o '$(var record)'
    if: $(not-equals '$(var record)' '')
    on_exit: shutdown
"#,
    );
    // `record` empty: b and the recorder are skipped; `unless: ""` is not a boolean.
    let err = w.describe(&f, &[]).expect_err("unless '' is not a bool");
    assert!(err.contains("is not a boolean"), "{err}");
    assert!(err.contains("outer.launch.yaml:19"), "{err}");

    let f = w.file(
        "outer2.launch.yaml",
        &std::fs::read_to_string(&f).expect("read").replace(
            "unless: \"$(var record)\"",
            "unless: \"$(equals '$(var record)' '')\"",
        ),
    );
    let plan = w.describe(&f, &[]).expect("describe");
    let labels: Vec<&str> = plan.processes.iter().map(|p| p.label.as_str()).collect();
    // The group's namespace and its `let` stay inside it; the unscoped group's leak out;
    // the include's own `let` does not.
    assert_eq!(labels, vec!["a-1", "robot_seen-2"]);
    assert_eq!(
        plan.processes[0].args,
        s(&["--ros-args", "-r", "__node:=a", "-r", "__ns:=/robot/left"])
    );
    assert_eq!(
        plan.processes[1].args,
        s(&["--ros-args", "-r", "__node:=robot_seen"])
    );
    let plan = w
        .describe(&f, &[("record", "/tmp/o.mcap")])
        .expect("describe");
    let labels: Vec<&str> = plan.processes.iter().map(|p| p.label.as_str()).collect();
    assert_eq!(
        labels,
        vec!["a-1", "robot_seen-2", "b-3", "c-4", "metriscope-5"]
    );
    let rec = &plan.processes[4];
    assert_eq!(rec.program, w.bin("metriscope"));
    assert_eq!(
        rec.args,
        s(&["bag", "record", "--all", "-o", "/tmp/o.mcap"])
    );
    assert!(rec.shutdown_on_exit);
}

#[test]
fn mistakes_are_named_with_their_line() {
    let w = ws();
    let cases: &[(&str, &str, &str)] = &[
        (
            "launch:\n- arg: {name: a, default: x}\n- nodee:\n    exec: talker\n",
            ":3: unknown launch entity `nodee`",
            "",
        ),
        (
            "launch:\n- node:\n    exec: talker\n    remaps:\n    - {from: a, to: b}\n",
            ":4: `node` has no attribute `remaps` here",
            "",
        ),
        (
            "launch:\n- arg: {name: bag}\n- node: {exec: talker}\n",
            ":2: launch argument `bag` has no default; give it as bag:=VALUE",
            "",
        ),
        (
            "launch:\n- node: {exec: talker, name: \"$(var nope)\"}\n",
            ":2: $(var nope): no launch argument",
            "",
        ),
        (
            "launch:\n- node: {exec: no_such_node}\n",
            ":2: node executable `no_such_node` not found",
            "",
        ),
        (
            "launch:\n- arg: {name: mode, default: student, choice: [{value: student}, {value: teacher}]}\n",
            ":2: launch argument `mode` is `tutor`, not one of student | teacher",
            "tutor",
        ),
        (
            "launch:\n\n- node:\n    exec: talker\n    output: loud\n",
            ":5: `output` is screen, log or both, not `loud`",
            "",
        ),
        (
            "launch:\n- node:\n    exec: talker\n    param:\n    - {from: /no/such/file.yaml}\n",
            ":4: param from: no params file /no/such/file.yaml",
            "",
        ),
        (
            "launch:\n- include: {file: /no/such.launch.yaml}\n",
            ":2: include: no file /no/such.launch.yaml",
            "",
        ),
        (
            "launch:\n  node: {exec: talker}\n",
            "holds a list of entities",
            "",
        ),
        ("launch: [\n", "not valid YAML", ""),
        (
            "lunch:\n- node: {exec: talker}\n",
            "no top-level `launch:` key",
            "",
        ),
    ];
    for (i, (text, expected, mode)) in cases.iter().enumerate() {
        let f = w.file(&format!("bad{i}.launch.yaml"), text);
        let args: Vec<(&str, &str)> = if mode.is_empty() {
            vec![]
        } else {
            vec![("mode", mode)]
        };
        let err = w.describe(&f, &args).expect_err(expected);
        assert!(
            err.contains(expected),
            "case {i}: {err}\nexpected: {expected}"
        );
        assert!(
            err.contains(&format!("bad{i}.launch.yaml")),
            "case {i}: {err}"
        );
    }
    // A command-line argument that nothing declares.
    let f = w.file(
        "ok.launch.yaml",
        "launch:\n- arg: {name: bag, default: x}\n",
    );
    let err = w.describe(&f, &[("bga", "y")]).expect_err("typo");
    assert!(
        err.contains("`bga` is given but not declared (declared: bag)"),
        "{err}"
    );
}

#[test]
fn the_shipped_launch_files_describe_the_whole_graph() {
    // The repository's own launch files, with the binaries they name present.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let root = root.canonicalize().expect("repo root");
    let w = ws();
    for exe in [
        "kinematics",
        "mono_depth",
        "rgbd_tracker",
        "ddso_scale",
        "metric_depth",
        "surfel_fusion",
    ] {
        std::fs::write(w.bin(exe), "#!/bin/sh\n").expect("exe");
    }
    let mut packages = w.packages.clone();
    packages.share.insert("metriscope".into(), root.clone());
    let params = w.dir.path().join("params");
    let replay = root.join("launch_configs/replay.launch.yaml");
    let args: Vec<(String, String)> = vec![
        ("bag".into(), "/data/in.mcap".into()),
        ("record".into(), "/data/out.mcap".into()),
        ("metric_mode".into(), "teacher".into()),
        ("rate".into(), "0.5".into()),
    ];
    let plan = describe(&replay, &args, &packages, &params).expect("replay");
    let labels: Vec<String> = plan
        .processes
        .iter()
        .map(|p| {
            p.label
                .rsplit_once('-')
                .map(|(a, _)| a.to_owned())
                .unwrap_or_default()
        })
        .collect();
    assert_eq!(
        labels,
        s(&[
            "player",
            "kinematics",
            "mono_depth",
            "rgbd_tracker",
            "ddso_scale",
            "metric_depth",
            "surfel_fusion",
            "recorder",
        ])
    );
    let player = &plan.processes[0];
    assert!(player.shutdown_on_exit);
    let joined = player.args.join(" ");
    assert!(joined.contains("bag play /data/in.mcap"), "{joined}");
    assert!(joined.contains("--clock"), "{joined}");
    assert!(joined.contains("--rate 0.5"), "{joined}");
    // Every node gets use_sim_time and its params file from the repository.
    for p in &plan.processes[1..7] {
        let a = p.args.join(" ");
        assert!(a.contains("--params-file"), "{a}");
        assert!(
            a.contains(&root.join("launch_configs").display().to_string()),
            "{a}"
        );
    }
    let metric = plan.processes[5].args.join(" ");
    let params_files: Vec<String> = plan.processes[5]
        .args
        .windows(2)
        .filter(|w| w[0] == "--params-file")
        .map(|w| std::fs::read_to_string(&w[1]).expect("params file"))
        .collect();
    assert!(
        params_files.iter().any(|t| t.contains("mode: teacher")),
        "{metric}: {params_files:?}"
    );
    assert!(
        params_files
            .iter()
            .any(|t| t.contains("use_sim_time: true")),
        "{params_files:?}"
    );
    // Fusion solves for each frame's depth unit on the teacher's depth, not the student's
    // (ADR 0028), unless told otherwise.
    let fusion_params = |plan: &Plan| -> String {
        plan.processes[6]
            .args
            .windows(2)
            .filter(|w| w[0] == "--params-file")
            .map(|w| std::fs::read_to_string(&w[1]).expect("params file"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert!(
        fusion_params(&plan).contains("depth_scale_prior: 0.05"),
        "{}",
        fusion_params(&plan)
    );
    for (extra, want) in [
        (None, "depth_scale_prior: 0.0"),
        (Some("0.02"), "depth_scale_prior: 0.02"),
    ] {
        let mut a = args.clone();
        a[2].1 = "student".into();
        if let Some(v) = extra {
            a.push(("fusion_depth_scale_prior".into(), v.into()));
        }
        let p = describe(&replay, &a, &packages, &params).expect("replay, student");
        assert!(fusion_params(&p).contains(want), "{}", fusion_params(&p));
    }
    // The networks run one inference thread each, and fusion at a lower priority (it
    // skips frames when the CPU is short; the depth path must not).
    for i in [2, 5] {
        assert_eq!(
            plan.processes[i].env,
            vec![("RAYON_NUM_THREADS".to_owned(), "1".to_owned())],
            "{}",
            plan.processes[i].label
        );
    }
    let fusion = &plan.processes[6];
    assert_eq!(fusion.program, PathBuf::from("nice"));
    assert_eq!(fusion.args[..2], s(&["-n", "10"])[..]);
    assert!(
        fusion.args[2].ends_with("surfel_fusion"),
        "{:?}",
        fusion.args
    );
    let recorder = plan.processes[7].args.join(" ");
    for topic in ["/metric_depth", "/surfel_cloud", "/fusion/pose", "/scale"] {
        assert!(recorder.contains(topic), "{recorder}");
    }
    // Without record:=, no recorder.
    let plan = describe(&replay, &args[..1], &packages, &params).expect("replay");
    assert_eq!(plan.processes.len(), 7);

    let live = root.join("launch_configs/live.launch.yaml");
    let plan = describe(&live, &[], &packages, &params).expect("live");
    assert_eq!(plan.processes.len(), 6);
    assert!(plan.processes.iter().all(|p| !p.shutdown_on_exit));
    // Both are arguments: an empty prefix runs fusion itself, and a machine with more
    // cores gives the networks more threads.
    let args: Vec<(String, String)> = vec![
        ("fusion_prefix".into(), String::new()),
        ("network_threads".into(), "4".into()),
    ];
    let plan = describe(&live, &args, &packages, &params).expect("live");
    assert!(
        plan.processes[5].program.ends_with("surfel_fusion"),
        "{:?}",
        plan.processes[5].program
    );
    assert_eq!(
        plan.processes[1].env,
        vec![("RAYON_NUM_THREADS".to_owned(), "4".to_owned())]
    );
}
