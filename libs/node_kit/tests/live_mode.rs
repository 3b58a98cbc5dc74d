//! Live mode: the node kit's runtime over real DDS (localhost only), with remaps and
//! parameters, a bad message counted without stopping the node, and clean shutdown.

use std::time::{Duration, Instant};

use metriscope_msgs::std_msgs::String as RosString;
use metriscope_node_kit::{DdsConfig, DiscoveryRange, Node, Qos, Shutdown, run_with_config};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions};

fn shout(node: &mut Node) -> anyhow::Result<()> {
    let suffix: String = node.param("suffix", "!".to_owned())?;
    let out = node.publisher::<RosString>("shout", Qos::RELIABLE)?;
    node.subscribe::<RosString, _>("chatter", Qos::RELIABLE, move |m| {
        anyhow::ensure!(!m.data.is_empty(), "empty message");
        out.publish(RosString {
            data: format!("{}{suffix}", m.data.to_uppercase()),
        })
    })
}

#[test]
fn live_node_over_dds() {
    // A domain of its own, so it cannot meet any other test's participants.
    let dds = DdsConfig {
        domain_id: 43,
        range: DiscoveryRange::Localhost,
        socket_buffer_bytes: None,
    };
    let shutdown = Shutdown::never();
    let node_shutdown = shutdown.clone();
    let node_dds = dds.clone();
    let node_thread = std::thread::spawn(move || {
        let args: Vec<String> = [
            "shout",
            "--ros-args",
            "-r",
            "__ns:=/live",
            "-r",
            "shout:=/loud",
            "-p",
            "suffix:=?",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        run_with_config("shout", &args, node_shutdown, Some(node_dds), shout)
    });

    // The test's own participant: publishes /live/chatter, listens on /loud.
    let context = dds.context().expect("context");
    let mut node = context
        .new_node(
            NodeName::new("/", "tester").expect("name"),
            NodeOptions::new(),
        )
        .expect("node");
    let qos = Qos::RELIABLE.profile();
    let chatter = node
        .create_topic(
            &Name::parse("/live/chatter").expect("name"),
            MessageTypeName::new("std_msgs", "String"),
            &qos,
        )
        .expect("topic");
    let loud = node
        .create_topic(
            &Name::parse("/loud").expect("name"),
            MessageTypeName::new("std_msgs", "String"),
            &qos,
        )
        .expect("topic");
    let publisher = node
        .create_publisher::<RosString>(&chatter, Some(qos.clone()))
        .expect("publisher");
    let subscription = node
        .create_subscription::<RosString>(&loud, Some(qos))
        .expect("subscription");
    let executor = smol::LocalExecutor::new();
    let spinner = node.spinner().expect("spinner");
    executor
        .spawn(async move {
            let _ = spinner.spin().await;
        })
        .detach();

    let mut heard = Vec::new();
    smol::block_on(executor.run(async {
        let t0 = Instant::now();
        let mut k = 0;
        while t0.elapsed() < Duration::from_secs(30) && heard.len() < 3 {
            // An empty message (rejected by the node) between good ones.
            let text = if k % 2 == 1 {
                String::new()
            } else {
                format!("m{k}")
            };
            let _ = publisher.publish(RosString { data: text });
            k += 1;
            smol::Timer::after(Duration::from_millis(100)).await;
            while let Ok(Some((m, _))) = subscription.take() {
                heard.push(m.data);
            }
        }
    }));
    shutdown.trigger();
    let summary = node_thread.join().expect("node thread").expect("node run");
    assert!(heard.len() >= 3, "heard {heard:?}");
    for h in &heard {
        let n: u32 = h
            .strip_prefix('M')
            .and_then(|r| r.strip_suffix('?'))
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("unexpected {h}"));
        assert_eq!(n % 2, 0, "{h}");
    }
    assert!(summary.rejected >= 1, "{summary:?}");
    assert!(summary.messages_out >= 3, "{summary:?}");
    assert!(summary.messages_in >= summary.messages_out + summary.rejected - 1);
}

/// Replies on `time` with the node clock's now, in nanoseconds, to every `ask`.
fn timekeeper(node: &mut Node) -> anyhow::Result<()> {
    let clock = node.clock();
    let out = node.publisher::<RosString>("time", Qos::RELIABLE)?;
    node.subscribe::<RosString, _>("ask", Qos::RELIABLE, move |_| {
        out.publish(RosString {
            data: clock.now_ns().to_string(),
        })
    })
}

/// Runs `timekeeper` with `extra` ROS args on its own domain, publishes /clock at
/// `sim_ns`, and returns the first answer.
fn ask_time(domain_id: u16, extra: &[&str], sim_ns: i64) -> u64 {
    use metriscope_msgs::builtin_interfaces::Time;
    use metriscope_msgs::rosgraph_msgs::Clock;
    let dds = DdsConfig {
        domain_id,
        range: DiscoveryRange::Localhost,
        socket_buffer_bytes: None,
    };
    let shutdown = Shutdown::never();
    let node_shutdown = shutdown.clone();
    let node_dds = dds.clone();
    let args: Vec<String> = ["timekeeper", "--ros-args"]
        .iter()
        .chain(extra)
        .map(|s| s.to_string())
        .collect();
    let node_thread = std::thread::spawn(move || {
        run_with_config(
            "timekeeper",
            &args,
            node_shutdown,
            Some(node_dds),
            timekeeper,
        )
    });
    let context = dds.context().expect("context");
    let mut node = context
        .new_node(
            NodeName::new("/", "asker").expect("name"),
            NodeOptions::new(),
        )
        .expect("node");
    let qos = Qos::RELIABLE.profile();
    let topic = |node: &mut ros2_client::Node, name: &str, pkg: &str, ty: &str| {
        node.create_topic(
            &Name::parse(name).expect("name"),
            MessageTypeName::new(pkg, ty),
            &qos,
        )
        .expect("topic")
    };
    let ask_t = topic(&mut node, "/ask", "std_msgs", "String");
    let time_t = topic(&mut node, "/time", "std_msgs", "String");
    let clock_t = topic(&mut node, "/clock", "rosgraph_msgs", "Clock");
    let ask = node
        .create_publisher::<RosString>(&ask_t, Some(qos.clone()))
        .expect("publisher");
    let clock = node
        .create_publisher::<Clock>(&clock_t, Some(qos.clone()))
        .expect("publisher");
    let answers = node
        .create_subscription::<RosString>(&time_t, Some(qos.clone()))
        .expect("subscription");
    let executor = smol::LocalExecutor::new();
    let spinner = node.spinner().expect("spinner");
    executor
        .spawn(async move {
            let _ = spinner.spin().await;
        })
        .detach();
    let mut answer = None;
    smol::block_on(executor.run(async {
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(30) && answer.is_none() {
            let _ = clock.publish(Clock {
                clock: Time::from_nanos(sim_ns),
            });
            smol::Timer::after(Duration::from_millis(50)).await;
            let _ = ask.publish(RosString {
                data: "now?".into(),
            });
            smol::Timer::after(Duration::from_millis(100)).await;
            while let Ok(Some((m, _))) = answers.take() {
                let t: u64 = m.data.parse().expect("a number");
                // Before the node has seen a /clock its sim time is 0: ask again.
                if t != 0 {
                    answer = Some(t);
                }
            }
        }
    }));
    shutdown.trigger();
    node_thread.join().expect("node thread").expect("node run");
    answer.expect("no answer within 30 s")
}

#[test]
fn use_sim_time_makes_the_clock_follow_clock_messages() {
    let sim_ns = 1_234_500_000_000;
    assert_eq!(
        ask_time(44, &["-p", "use_sim_time:=true"], sim_ns),
        sim_ns as u64
    );
    // Without it, the wall clock (some time after 2023).
    let wall = ask_time(45, &[], sim_ns);
    assert!(wall > 1_700_000_000_000_000_000, "{wall}");
}

/// Handles each `frames` message slowly (300 ms) and echoes it on `handled`.
fn slow(node: &mut Node) -> anyhow::Result<()> {
    let out = node.publisher::<RosString>("handled", Qos::RELIABLE.with_depth(100))?;
    node.subscribe::<RosString, _>("frames", Qos::SENSOR_DATA.with_depth(1), move |m| {
        std::thread::sleep(Duration::from_millis(300));
        out.publish(m)
    })
}

#[test]
fn a_node_behind_its_input_skips_to_the_newest_sample() {
    let dds = DdsConfig {
        domain_id: 46,
        range: DiscoveryRange::Localhost,
        socket_buffer_bytes: None,
    };
    let shutdown = Shutdown::never();
    let node_shutdown = shutdown.clone();
    let node_dds = dds.clone();
    let node_thread = std::thread::spawn(move || {
        let args = vec!["slow".to_owned()];
        run_with_config("slow", &args, node_shutdown, Some(node_dds), slow)
    });
    let context = dds.context().expect("context");
    let mut node = context
        .new_node(
            NodeName::new("/", "feeder").expect("name"),
            NodeOptions::new(),
        )
        .expect("node");
    let sensor = Qos::SENSOR_DATA.profile();
    let reliable = Qos::RELIABLE.with_depth(100).profile();
    let frames_t = node
        .create_topic(
            &Name::parse("/frames").expect("name"),
            MessageTypeName::new("std_msgs", "String"),
            &sensor,
        )
        .expect("topic");
    let handled_t = node
        .create_topic(
            &Name::parse("/handled").expect("name"),
            MessageTypeName::new("std_msgs", "String"),
            &reliable,
        )
        .expect("topic");
    let frames = node
        .create_publisher::<RosString>(&frames_t, Some(sensor))
        .expect("publisher");
    let handled = node
        .create_subscription::<RosString>(&handled_t, Some(reliable))
        .expect("subscription");
    let executor = smol::LocalExecutor::new();
    let spinner = node.spinner().expect("spinner");
    executor
        .spawn(async move {
            let _ = spinner.spin().await;
        })
        .detach();
    let burst = 40;
    let mut heard: Vec<String> = Vec::new();
    smol::block_on(executor.run(async {
        // Until the node is matched and answering.
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(30) && heard.is_empty() {
            let _ = frames.publish(RosString {
                data: "warm-up".into(),
            });
            smol::Timer::after(Duration::from_millis(400)).await;
            while let Ok(Some((m, _))) = handled.take() {
                heard.push(m.data);
            }
        }
        // Wait out the warm-ups still being handled, then a burst of 40 at 100 Hz: the
        // node handles one in 300 ms, so it is far behind.
        smol::Timer::after(Duration::from_millis(1500)).await;
        while let Ok(Some(_)) = handled.take() {}
        heard.clear();
        for k in 0..burst {
            let _ = frames.publish(RosString {
                data: format!("b{k}"),
            });
            smol::Timer::after(Duration::from_millis(10)).await;
        }
        // Queued, the last would come 12 s later; skipped to, within about 0.6 s.
        let t1 = Instant::now();
        let last = format!("b{}", burst - 1);
        while t1.elapsed() < Duration::from_secs(6) && !heard.contains(&last) {
            smol::Timer::after(Duration::from_millis(50)).await;
            while let Ok(Some((m, _))) = handled.take() {
                heard.push(m.data);
            }
        }
    }));
    shutdown.trigger();
    let summary = node_thread.join().expect("node thread").expect("node run");
    eprintln!("handled {heard:?}; {summary:?}");
    assert!(
        heard.contains(&format!("b{}", burst - 1)),
        "the newest sample was not handled within 6 s: {heard:?}"
    );
    assert!(
        heard.len() <= 10,
        "{} of {burst} handled: {heard:?}",
        heard.len()
    );
    assert!(summary.dropped >= 20, "{summary:?}");
}
