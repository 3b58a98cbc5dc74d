//! `metriscope bag info | play | record`: the `ros2 bag` verbs, over our bag library and
//! the node kit's DDS context.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use metriscope_bag::{BagReader, BagWriter, OfferedQos, TopicId, bag_info};
use metriscope_msgs::RosMessage;
use metriscope_msgs::rosgraph_msgs::Clock;
use metriscope_node_kit::{DdsConfig, Qos, Shutdown};

use crate::dyn_topics;

fn fmt_bytes(n: u64) -> String {
    const UNITS: [&str; 4] = ["B", "KiB", "MiB", "GiB"];
    let mut v = n as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    format!("{v:.1} {}", UNITS[u])
}

fn fmt_time(ns: u64) -> String {
    format!("{}.{:09} s", ns / 1_000_000_000, ns % 1_000_000_000)
}

/// `bag info`: like `ros2 bag info`. Exit non-zero if the bag is damaged (after listing
/// what was readable).
pub fn info(path: &PathBuf) -> anyhow::Result<()> {
    let info = bag_info(path)?;
    let files: Vec<String> = info.files.iter().map(|f| f.display().to_string()).collect();
    println!("Files:             {}", files.join(", "));
    println!("Bag size:          {}", fmt_bytes(info.size_bytes));
    println!("Storage id:        mcap");
    println!(
        "Duration:          {:.9} s",
        info.duration_ns() as f64 * 1e-9
    );
    if let (Some(s), Some(e)) = (info.start, info.end) {
        println!("Start:             {}", fmt_time(s));
        println!("End:               {}", fmt_time(e));
    }
    println!("Messages:          {}", info.message_count);
    let width = info.topics.keys().map(String::len).max().unwrap_or(0);
    for (i, (name, t)) in info.topics.iter().enumerate() {
        let label = if i == 0 {
            "Topic information: "
        } else {
            "                   "
        };
        println!(
            "{label}Topic: {name:<width$} | Type: {} | Count: {} | Serialization Format: {}",
            t.type_name, t.count, t.encoding
        );
    }
    if let Some(damage) = info.damage {
        bail!("{damage}; the listing above covers the readable part");
    }
    Ok(())
}

/// Options of `bag play`.
#[derive(Debug, clap::Args)]
pub struct PlayArgs {
    /// The bag (file or rosbag2 directory).
    pub bag: PathBuf,
    /// Playback speed factor.
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Play the bag again and again until interrupted.
    #[arg(long = "loop")]
    pub looping: bool,
    /// Skip this many seconds from the start of the bag.
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    pub start_offset: f64,
    /// Only these topics (default: all).
    #[arg(long, num_args = 1.., value_name = "TOPIC")]
    pub topics: Vec<String>,
    /// Publish rosgraph_msgs/msg/Clock on /clock at this rate (Hz) with the bag's time.
    #[arg(long, num_args = 0..=1, default_missing_value = "40", value_name = "HZ")]
    pub clock: Option<f64>,
    /// Wait this long after creating publishers before playing (lets discovery finish).
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    pub delay: f64,
    /// Keep the participant this long after the last message (at least 0.3 s): a lost
    /// reliable sample is repaired from the writer's history, and a launch that ends when
    /// the player ends gives its nodes this long to finish.
    #[arg(long, default_value_t = 0.3, value_name = "SECONDS")]
    pub linger: f64,
}

/// `bag play`: publishes each message at its recorded log time (scaled by `--rate`), with
/// the QoS its publisher offered when recorded.
/// The shortest time `play` keeps its participant after the last message.
const MIN_LINGER: f64 = 0.3;

pub fn play(args: &PlayArgs, shutdown: &Shutdown) -> anyhow::Result<()> {
    if !(args.rate.is_finite() && args.rate > 0.0) {
        bail!("--rate must be a positive number, got {}", args.rate);
    }
    if !(args.start_offset.is_finite() && args.start_offset >= 0.0) {
        bail!(
            "--start-offset must be >= 0 seconds, got {}",
            args.start_offset
        );
    }
    if !(args.linger.is_finite() && args.linger >= 0.0) {
        bail!("--linger must be >= 0 seconds, got {}", args.linger);
    }
    if let Some(hz) = args.clock
        && !(hz.is_finite() && hz > 0.0)
    {
        bail!("--clock must be a positive rate in Hz, got {hz}");
    }
    let info = bag_info(&args.bag)?;
    if let Some(d) = &info.damage {
        log::warn!("{d}; playing the readable part");
    }
    let wanted: BTreeSet<&str> = args.topics.iter().map(String::as_str).collect();
    for t in &wanted {
        if !info.topics.contains_key(*t) {
            log::warn!("topic {t} is not in {}", args.bag.display());
        }
    }
    let Some(bag_start) = info.start else {
        println!("{}: no messages to play", args.bag.display());
        return Ok(());
    };
    let dds = DdsConfig::from_env()?;
    let context = dds.context()?;
    let mut node = metriscope_node_kit::new_node(
        &context,
        "/",
        &format!("metriscope_player_{}", std::process::id()),
    )?;

    // One publisher per topic, with the recorded QoS (first offered profile).
    let mut publishers: HashMap<String, Box<dyn dyn_topics::DynPublisher>> = HashMap::new();
    let reader = BagReader::open(&args.bag)?;
    // The info pass already read every topic's type and recorded QoS (first profile).
    for (name, stats) in &info.topics {
        if !wanted.is_empty() && !wanted.contains(name.as_str()) {
            continue;
        }
        let type_name = &stats.type_name;
        let qos = stats
            .offered_qos
            .first()
            .copied()
            .unwrap_or(OfferedQos::DEFAULT);
        match dyn_topics::publisher(&mut node, name, type_name, Qos::profile_of(&qos))? {
            Some(p) => {
                publishers.insert(name.clone(), p);
            }
            None => log::warn!("{name}: type {type_name} is not known to metriscope; not played"),
        }
    }
    let clock_pub = match args.clock {
        Some(_) => dyn_topics::publisher(
            &mut node,
            "/clock",
            &Clock::type_name(),
            Qos::profile_of(&OfferedQos::reliable(1)),
        )?,
        None => None,
    };

    let executor = smol::LocalExecutor::new();
    metriscope_node_kit::spawn_spinner(&mut node, &executor)?;

    let offset_ns = (args.start_offset * 1e9) as u64;
    let play_start = bag_start + offset_ns;
    let mut played = 0u64;
    let result = smol::block_on(executor.run(async {
        if args.delay > 0.0 {
            smol::Timer::after(Duration::from_secs_f64(args.delay)).await;
        }
        let mut reader = Some(reader);
        loop {
            let wall0 = Instant::now();
            let mut next_clock = Instant::now();
            let clock_period = args.clock.map(|hz| Duration::from_secs_f64(1.0 / hz));
            let iter = match reader.take() {
                Some(r) => r,
                None => BagReader::open(&args.bag)?,
            };
            for item in iter {
                if shutdown.requested() {
                    return Ok(());
                }
                let msg = item?;
                if msg.log_time < play_start {
                    continue;
                }
                let Some(p) = publishers.get(&msg.topic.name) else {
                    continue;
                };
                let due = wall0
                    + Duration::from_secs_f64(
                        (msg.log_time - play_start) as f64 * 1e-9 / args.rate,
                    );
                // Sleep until due, publishing /clock on its period meanwhile.
                loop {
                    let now = Instant::now();
                    if let (Some(cp), Some(period)) = (&clock_pub, clock_period)
                        && now >= next_clock
                    {
                        let bag_now =
                            play_start + ((now - wall0).as_secs_f64() * args.rate * 1e9) as u64;
                        let c = Clock {
                            clock: metriscope_msgs::builtin_interfaces::Time::from_nanos(
                                bag_now as i64,
                            ),
                        };
                        cp.publish_cdr(&metriscope_msgs::to_cdr(&c)?)?;
                        next_clock = now + period;
                    }
                    if now >= due || shutdown.requested() {
                        break;
                    }
                    let wake = match clock_period {
                        Some(_) => due.min(next_clock),
                        None => due,
                    };
                    smol::Timer::at(wake).await;
                }
                if let Err(e) = p.publish_cdr(&msg.data) {
                    log::error!("{e:#}");
                }
                played += 1;
            }
            if !args.looping {
                return Ok::<(), anyhow::Error>(());
            }
        }
    }));
    println!("played {played} messages from {}", args.bag.display());
    // The participant stays a moment after the last message: a reliable sample lost on
    // the wire is repaired from the writer's history (heartbeat, NACK, resend), which
    // goes with the process. Without this, the last sample was seen to go missing under
    // load (ros2-client's publisher cannot wait for acknowledgments).
    if result.is_ok() {
        std::thread::sleep(std::time::Duration::from_secs_f64(
            args.linger.max(MIN_LINGER),
        ));
    }
    drop(node);
    drop(executor);
    result
}

/// Options of `bag record`.
#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// Output: a `.mcap` file, or a rosbag2 directory (created; must not exist).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Topics to record.
    #[arg(required_unless_present = "all")]
    pub topics: Vec<String>,
    /// Record every topic that appears.
    #[arg(short, long)]
    pub all: bool,
    /// Stop after this many seconds (default: until Ctrl-C / SIGTERM).
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// Stop after this many messages in total.
    #[arg(long, value_name = "N")]
    pub max_messages: Option<u64>,
}

/// How a discovered topic is recorded.
struct Recording {
    id: TopicId,
    count: u64,
}

/// `bag record`: learns each topic's type from DDS discovery (as `ros2 bag record`), for
/// every type metriscope knows; a topic of an unknown type is reported, never dropped
/// silently. The bag is finalised on Ctrl-C / SIGTERM with everything received.
pub fn record(args: &RecordArgs, shutdown: &Shutdown) -> anyhow::Result<()> {
    use rustdds::policy::{Durability as DdsDurability, Reliability as DdsReliability};
    let wanted: BTreeSet<String> = args.topics.iter().cloned().collect();
    let dds = DdsConfig::from_env()?;
    let context = dds.context()?;
    let mut node = metriscope_node_kit::new_node(
        &context,
        "/",
        &format!("metriscope_recorder_{}", std::process::id()),
    )?;
    let mut writer = BagWriter::create(&args.output)?;
    let executor = smol::LocalExecutor::new();
    metriscope_node_kit::spawn_spinner(&mut node, &executor)?;
    let (tx, rx) = smol::channel::unbounded::<dyn_topics::Received>();
    let mut recording: HashMap<String, Recording> = HashMap::new();
    let mut reported: BTreeSet<String> = BTreeSet::new();
    let own = rustdds::RTPSEntity::guid(&context.domain_participant()).prefix;
    let started = Instant::now();
    let deadline = args.duration.map(|s| started + Duration::from_secs_f64(s));
    let mut total = 0u64;
    println!(
        "recording to {} (domain {}); Ctrl-C to stop",
        args.output.display(),
        dds.domain_id
    );

    let result: anyhow::Result<()> = smol::block_on(executor.run(async {
        let mut next_scan = Instant::now();
        loop {
            if shutdown.requested() || deadline.is_some_and(|d| Instant::now() >= d) {
                break;
            }
            if args.max_messages.is_some_and(|m| total >= m) {
                break;
            }
            if Instant::now() >= next_scan {
                next_scan = Instant::now() + Duration::from_millis(100);
                // Discovered writers, grouped by ROS topic, with their offered QoS.
                let mut offers: BTreeMap<String, (String, Vec<OfferedQos>)> = BTreeMap::new();
                for w in context.domain_participant().discovered_writers() {
                    let p = &w.publication_topic_data;
                    if p.key.prefix == own {
                        continue;
                    }
                    let (Some(topic), Some(ty)) = (
                        dyn_topics::ros_topic_from_dds(&p.topic_name),
                        dyn_topics::ros_type_from_dds(&p.type_name),
                    ) else {
                        continue;
                    };
                    if !args.all && !wanted.contains(&topic) {
                        continue;
                    }
                    let mut q = OfferedQos::DEFAULT;
                    q.reliability = match p.reliability {
                        Some(DdsReliability::BestEffort) => metriscope_bag::Reliability::BestEffort,
                        _ => metriscope_bag::Reliability::Reliable,
                    };
                    q.durability = match p.durability {
                        Some(DdsDurability::Volatile) | None => metriscope_bag::Durability::Volatile,
                        Some(_) => metriscope_bag::Durability::TransientLocal,
                    };
                    let e = offers.entry(topic).or_insert_with(|| (ty, Vec::new()));
                    e.1.push(q);
                }
                for (topic, (ty, qos)) in offers {
                    if recording.contains_key(&topic) || reported.contains(&topic) {
                        continue;
                    }
                    // As rosbag2: reliable only if every writer is, transient local only if
                    // every writer is, so the subscription matches them all.
                    let all_reliable = qos
                        .iter()
                        .all(|q| q.reliability == metriscope_bag::Reliability::Reliable);
                    let all_latched = qos
                        .iter()
                        .all(|q| q.durability == metriscope_bag::Durability::TransientLocal);
                    let mut sub_qos = if all_reliable {
                        OfferedQos::reliable(100)
                    } else {
                        OfferedQos {
                            depth: 100,
                            ..OfferedQos::SENSOR_DATA
                        }
                    };
                    if all_latched {
                        sub_qos.durability = metriscope_bag::Durability::TransientLocal;
                    }
                    let definition = metriscope_msgs::full_definition(&ty);
                    let subscribed = definition.is_ok()
                        && dyn_topics::subscribe(
                            &mut node,
                            &topic,
                            &ty,
                            Qos::profile_of(&sub_qos),
                            &executor,
                            tx.clone(),
                        )?;
                    if !subscribed {
                        eprintln!(
                            "warning: topic {topic} has type {ty}, which metriscope does not know; it is NOT recorded"
                        );
                        reported.insert(topic);
                        continue;
                    }
                    let id = writer.add_topic(
                        &topic,
                        &ty,
                        &definition.unwrap_or_default(),
                        &qos,
                    )?;
                    println!("subscribed to {topic} ({ty})");
                    recording.insert(topic, Recording { id, count: 0 });
                }
            }
            // Drain what arrived, then wait a little for more.
            let got = smol::future::or(async { rx.recv().await.ok() }, async {
                smol::Timer::after(Duration::from_millis(50)).await;
                None
            })
            .await;
            let mut batch: Vec<dyn_topics::Received> = got.into_iter().collect();
            while let Ok(r) = rx.try_recv() {
                batch.push(r);
            }
            for r in batch {
                let Some(rec) = recording.get_mut(&*r.topic) else {
                    continue;
                };
                let now_ns = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_nanos() as i64)
                    .unwrap_or(0);
                let log_time = r.received_ns.unwrap_or(now_ns).max(0) as u64;
                let publish_time = r.source_ns.map_or(log_time, |t| t.max(0) as u64);
                writer.write_raw(rec.id, log_time, publish_time, &r.data)?;
                rec.count += 1;
                total += 1;
            }
        }
        Ok(())
    }));
    // Whatever is still queued was received: keep it.
    while let Ok(r) = rx.try_recv() {
        if let Some(rec) = recording.get_mut(&*r.topic) {
            let t = r.received_ns.unwrap_or(0).max(0) as u64;
            writer.write_raw(
                rec.id,
                t,
                r.source_ns.map_or(t, |s| s.max(0) as u64),
                &r.data,
            )?;
            rec.count += 1;
        }
    }
    let n = writer
        .finish()
        .with_context(|| format!("finalising {}", args.output.display()))?;
    println!("recorded {n} messages to {}", args.output.display());
    for t in &wanted {
        match recording.get(t) {
            Some(r) => println!("  {t}: {}", r.count),
            None if reported.contains(t) => println!("  {t}: not recorded (unknown type)"),
            None => println!("  {t}: never seen"),
        }
    }
    drop(node);
    drop(executor);
    result
}
