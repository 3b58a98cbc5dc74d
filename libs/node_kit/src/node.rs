//! The node runtime: one setup function, run either live over DDS or offline over bags.
//!
//! A node declares parameters, publishers and subscriptions (with callbacks) in its setup
//! function. Live, callbacks run on one thread as messages arrive. Offline
//! (`NODE --input IN.mcap --output OUT.mcap`), the inputs are merged in log-time order and
//! fed through the same callbacks, deterministically; what the node publishes is written
//! with the log time of the message being handled.

use std::cell::{Cell, RefCell};
use std::collections::HashMap;
use std::path::PathBuf;
use std::rc::Rc;

use anyhow::{Context as _, anyhow, bail};
use metriscope_bag::{BagWriter, MergedReader, TopicId};
use metriscope_msgs::RosMessage;

use crate::dds::{DdsConfig, Qos};
use crate::names;
use crate::params::{FromParam, Params};
use crate::ros_args::{RosArgs, split_args};
use crate::shutdown::Shutdown;

/// Counts errors of one source and logs them rate-limited (the first few, then every
/// hundredth), so one bad stream neither kills the node nor floods the log.
#[derive(Debug)]
pub struct ErrorCounter {
    what: String,
    count: Cell<u64>,
}

impl ErrorCounter {
    pub fn new(what: impl Into<String>) -> Self {
        Self {
            what: what.into(),
            count: Cell::new(0),
        }
    }

    pub fn record(&self, err: &dyn std::fmt::Display) {
        let n = self.count.get() + 1;
        self.count.set(n);
        if n <= 5 || n.is_multiple_of(100) {
            log::error!("{}: {err} ({n} rejected so far)", self.what);
        }
    }

    pub fn count(&self) -> u64 {
        self.count.get()
    }
}

/// The node's notion of now: wall time live; the latest `/clock` live with
/// `use_sim_time: true` (0 until the first arrives, as in ROS 2); the current message's log
/// time offline.
#[derive(Debug, Clone)]
pub struct Clock {
    follows: Option<Rc<Cell<u64>>>,
}

impl Clock {
    fn wall() -> Self {
        Self { follows: None }
    }

    fn following(t: Rc<Cell<u64>>) -> Self {
        Self { follows: Some(t) }
    }

    /// Nanoseconds since the epoch.
    pub fn now_ns(&self) -> u64 {
        match &self.follows {
            Some(t) => t.get(),
            None => std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos() as u64)
                .unwrap_or(0),
        }
    }
}

struct OfflineSink {
    /// `None`: offline without `--output`, allowed for a node that publishes nothing (a
    /// viewer, a recorder of its own format).
    writer: Option<BagWriter>,
    now: Rc<Cell<u64>>,
    /// Published during setup, before any input time is known; written at the first one.
    early: Vec<(TopicId, Vec<u8>)>,
    started: bool,
}

impl OfflineSink {
    fn write(&mut self, id: TopicId, data: Vec<u8>) -> anyhow::Result<()> {
        if !self.started {
            self.early.push((id, data));
            return Ok(());
        }
        let t = self.now.get();
        if let Some(w) = self.writer.as_mut() {
            w.write_raw(id, t, t, &data)?;
        }
        Ok(())
    }

    fn start(&mut self, t: u64) -> anyhow::Result<()> {
        if self.started {
            return Ok(());
        }
        self.started = true;
        for (id, data) in std::mem::take(&mut self.early) {
            if let Some(w) = self.writer.as_mut() {
                w.write_raw(id, t, t, &data)?;
            }
        }
        Ok(())
    }
}

enum PubInner<T: RosMessage> {
    Live(Rc<ros2_client::Publisher<T>>, Rc<LiveStats>),
    Offline {
        sink: Rc<RefCell<OfflineSink>>,
        id: TopicId,
    },
}

/// A typed publisher (cheap to clone).
pub struct Publisher<T: RosMessage> {
    topic: Rc<str>,
    inner: PubInner<T>,
}

impl<T: RosMessage> Clone for Publisher<T> {
    fn clone(&self) -> Self {
        Self {
            topic: self.topic.clone(),
            inner: match &self.inner {
                PubInner::Live(p, stats) => PubInner::Live(p.clone(), stats.clone()),
                PubInner::Offline { sink, id } => PubInner::Offline {
                    sink: sink.clone(),
                    id: *id,
                },
            },
        }
    }
}

impl<T: RosMessage> std::fmt::Debug for Publisher<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher")
            .field("topic", &self.topic)
            .finish()
    }
}

impl<T: RosMessage> Publisher<T> {
    /// The resolved topic name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    pub fn publish(&self, msg: T) -> anyhow::Result<()> {
        match &self.inner {
            PubInner::Live(p, stats) => {
                p.publish(msg)
                    .map_err(|e| anyhow!("publishing on {}: {e}", self.topic))?;
                stats.messages_out.set(stats.messages_out.get() + 1);
                Ok(())
            }
            PubInner::Offline { sink, id } => {
                let data = metriscope_msgs::to_cdr(&msg)?;
                sink.borrow_mut().write(*id, data)
            }
        }
    }
}

/// Message counts of a live run.
#[derive(Debug, Default)]
struct LiveStats {
    messages_in: Cell<u64>,
    messages_out: Cell<u64>,
    rejected: Cell<u64>,
    /// Samples skipped because newer ones had arrived beyond the reader's keep-last depth.
    dropped: Cell<u64>,
}

type RawHandler = Box<dyn FnMut(&[u8]) -> anyhow::Result<()>>;
type LiveSpawn = Box<dyn FnOnce(&smol::LocalExecutor<'static>)>;

struct OfflineSub {
    topic: String,
    type_name: String,
    handler: RawHandler,
    errors: Rc<ErrorCounter>,
    type_warned: bool,
}

enum Backend {
    Live {
        node: Box<ros2_client::Node>,
        spawns: Vec<LiveSpawn>,
        stats: Rc<LiveStats>,
        /// Every publisher, held until shutdown: one used only in setup (a latched
        /// `/tf_static`) would otherwise be dropped with its sample before anyone matched it.
        publishers: Vec<Rc<dyn std::any::Any>>,
    },
    Offline {
        inputs: Vec<PathBuf>,
        sink: Rc<RefCell<OfflineSink>>,
        subs: Vec<OfflineSub>,
    },
}

/// What a node's setup function gets: parameters, publishers, subscriptions.
pub struct Node {
    name: String,
    namespace: String,
    ros: RosArgs,
    params: Params,
    clock: Clock,
    backend: Backend,
    finish: Vec<FinishHook>,
}

type FinishHook = Box<dyn FnOnce() -> anyhow::Result<()>>;

impl std::fmt::Debug for Node {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Node")
            .field("name", &self.name)
            .field("namespace", &self.namespace)
            .finish()
    }
}

impl Node {
    /// Registers work for the end of the run — after the last input message offline,
    /// at shutdown live — while publishers still work (e.g. a smoother's last outputs).
    pub fn on_finish<F: FnOnce() -> anyhow::Result<()> + 'static>(&mut self, f: F) {
        self.finish.push(Box::new(f));
    }

    /// Node name (after `__node` remapping).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Fully qualified name, e.g. `/left/depth`.
    pub fn fully_qualified_name(&self) -> String {
        if self.namespace == "/" {
            format!("/{}", self.name)
        } else {
            format!("{}/{}", self.namespace, self.name)
        }
    }

    /// True when running over bags.
    pub fn is_offline(&self) -> bool {
        matches!(self.backend, Backend::Offline { .. })
    }

    pub fn clock(&self) -> Clock {
        self.clock.clone()
    }

    /// A parameter with a default.
    pub fn param<T: FromParam>(&self, name: &str, default: T) -> anyhow::Result<T> {
        Ok(self.params.get(name, default)?)
    }

    /// A parameter that must be given.
    pub fn param_required<T: FromParam>(&self, name: &str) -> anyhow::Result<T> {
        Ok(self.params.require(name)?)
    }

    /// A parameter that may be absent.
    pub fn param_opt<T: FromParam>(&self, name: &str) -> anyhow::Result<Option<T>> {
        Ok(self.params.get_opt(name)?)
    }

    /// Resolves a topic name (namespace, `~`, remaps).
    pub fn resolve(&self, topic: &str) -> anyhow::Result<String> {
        Ok(names::resolve(
            topic,
            &self.namespace,
            &self.name,
            &self.ros.remaps,
        )?)
    }

    fn dds_topic<T: RosMessage>(
        node: &ros2_client::Node,
        resolved: &str,
        qos: &Qos,
    ) -> anyhow::Result<rustdds::Topic> {
        let name =
            ros2_client::Name::parse(resolved).map_err(|e| anyhow!("topic {resolved}: {e:?}"))?;
        node.create_topic(
            &name,
            ros2_client::MessageTypeName::new(T::PACKAGE, T::NAME),
            &qos.profile(),
        )
        .map_err(|e| anyhow!("creating topic {resolved}: {e:?}"))
    }

    /// Declares a publisher.
    pub fn publisher<T: RosMessage + ros2_client::Message>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> anyhow::Result<Publisher<T>> {
        let resolved = self.resolve(topic)?;
        let inner = match &mut self.backend {
            Backend::Live {
                node,
                stats,
                publishers,
                ..
            } => {
                let t = Self::dds_topic::<T>(node, &resolved, &qos)?;
                let p = Rc::new(
                    node.create_publisher::<T>(&t, Some(qos.profile()))
                        .map_err(|e| anyhow!("creating publisher on {resolved}: {e:?}"))?,
                );
                publishers.push(p.clone());
                PubInner::Live(p, stats.clone())
            }
            Backend::Offline { sink, .. } => {
                let mut sink_ref = sink.borrow_mut();
                let Some(writer) = sink_ref.writer.as_mut() else {
                    bail!(
                        "offline without --output: this node publishes {resolved}; give --output OUT.mcap"
                    );
                };
                let id = writer.add_topic_of::<T>(&resolved, &[qos.bag])?;
                drop(sink_ref);
                PubInner::Offline {
                    sink: sink.clone(),
                    id,
                }
            }
        };
        Ok(Publisher {
            topic: resolved.into(),
            inner,
        })
    }

    /// Declares a subscription. The callback's errors are counted and logged (rate
    /// limited) with the topic name; the node keeps running.
    pub fn subscribe<T, F>(&mut self, topic: &str, qos: Qos, callback: F) -> anyhow::Result<()>
    where
        T: RosMessage + ros2_client::Message,
        F: FnMut(T) -> anyhow::Result<()> + 'static,
    {
        self.subscribe_counted(topic, qos, true, callback)
    }

    /// `subscribe`, with the messages counted in the run summary or not (the runtime's
    /// own `/clock`).
    fn subscribe_counted<T, F>(
        &mut self,
        topic: &str,
        qos: Qos,
        counted: bool,
        mut callback: F,
    ) -> anyhow::Result<()>
    where
        T: RosMessage + ros2_client::Message,
        F: FnMut(T) -> anyhow::Result<()> + 'static,
    {
        let resolved = self.resolve(topic)?;
        let errors = Rc::new(ErrorCounter::new(format!("{} on {resolved}", self.name)));
        match &mut self.backend {
            Backend::Live {
                node,
                spawns,
                stats,
                ..
            } => {
                let stats = stats.clone();
                // Subscribers ask for no more than they need: a best-effort reader matches
                // reliable and best-effort writers alike.
                let t = Self::dds_topic::<T>(node, &resolved, &qos)?;
                let sub = node
                    .create_subscription::<T>(&t, Some(qos.profile()))
                    .map_err(|e| anyhow!("creating subscription on {resolved}: {e:?}"))?;
                // RustDDS hands a reader every sample it has not taken yet, whatever the
                // keep-last depth; a node slower than its input would then work through an
                // ever longer queue (seen: 3 s behind at 7 fps). So the depth is applied
                // here, as an rmw reader's history would: of the samples waiting, only
                // the newest `depth` are handled.
                let keep = match qos.bag.history {
                    metriscope_bag::History::KeepAll => usize::MAX,
                    _ => qos.bag.depth.max(1) as usize,
                };
                spawns.push(Box::new(move |ex: &smol::LocalExecutor<'static>| {
                    ex.spawn(async move {
                        use futures::{FutureExt as _, StreamExt};
                        let stream = sub.async_stream();
                        futures::pin_mut!(stream);
                        let mut waiting = std::collections::VecDeque::new();
                        while let Some(first) = stream.next().await {
                            waiting.push_back(first);
                            while let Some(Some(next)) = stream.next().now_or_never() {
                                waiting.push_back(next);
                                if waiting.len() > keep {
                                    waiting.pop_front();
                                    if counted {
                                        stats.dropped.set(stats.dropped.get() + 1);
                                    }
                                }
                            }
                            while let Some(item) = waiting.pop_front() {
                                match item {
                                    Ok((msg, _info)) => {
                                        if counted {
                                            stats.messages_in.set(stats.messages_in.get() + 1);
                                        }
                                        if let Err(e) = callback(msg) {
                                            stats.rejected.set(stats.rejected.get() + 1);
                                            errors.record(&format!("{e:#}"));
                                        }
                                    }
                                    Err(e) => {
                                        stats.rejected.set(stats.rejected.get() + 1);
                                        errors.record(&format!("cannot read message: {e}"));
                                    }
                                }
                            }
                        }
                    })
                    .detach();
                }));
            }
            Backend::Offline { subs, .. } => {
                let type_name = T::type_name();
                subs.push(OfflineSub {
                    topic: resolved,
                    type_name,
                    handler: Box::new(move |bytes: &[u8]| {
                        let msg: T = metriscope_msgs::from_cdr(bytes)?;
                        callback(msg)
                    }),
                    errors,
                    type_warned: false,
                });
            }
        }
        Ok(())
    }
}

/// The node's own command line (before `--ros-args`).
#[derive(Debug, clap::Parser)]
#[command(
    about = "A metriscope ROS 2 node. Live over DDS by default; with --input/--output it runs offline over bags.",
    after_help = "ROS arguments follow --ros-args: -r from:=to, -r __node:=NAME, -r __ns:=/NS, -p name:=value, --params-file FILE.\nEnvironment: ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE (default here: LOCALHOST), ROS_LOCALHOST_ONLY."
)]
struct NodeCli {
    /// Offline mode: read the subscribed topics from these bags (merged by log time).
    #[arg(long = "input", value_name = "BAG")]
    inputs: Vec<PathBuf>,
    /// Offline mode: write what the node publishes to this bag (needed by every node that
    /// publishes).
    #[arg(long, value_name = "BAG")]
    output: Option<PathBuf>,
}

/// What a finished run did.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct RunSummary {
    pub messages_in: u64,
    pub messages_out: u64,
    pub rejected: u64,
    /// Live: samples skipped unread because the node was behind (keep-last QoS).
    pub dropped: u64,
}

/// Runs a node from the process's command line and environment; returns the exit code.
/// This is the whole `main` of a node binary.
pub fn run_main<F>(default_name: &str, setup: F) -> std::process::ExitCode
where
    F: FnOnce(&mut Node) -> anyhow::Result<()>,
{
    let args: Vec<String> = std::env::args().collect();
    match run_with_args(default_name, &args, setup) {
        Ok(s) => {
            log::info!(
                "{default_name}: done ({} messages in, {} out, {} rejected, {} dropped behind)",
                s.messages_in,
                s.messages_out,
                s.rejected,
                s.dropped
            );
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{default_name}: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Initialises logging once: `RUST_LOG` or `--log-level`, default info.
pub fn init_logging(level: Option<&str>) {
    let level = level.map(|l| l.rsplit(":=").next().unwrap_or(l).to_ascii_lowercase());
    let mut b = env_logger::Builder::from_env(env_logger::Env::default().default_filter_or(
        match level.as_deref() {
            Some("fatal") => "error",
            Some(l) => l,
            None => "info",
        },
    ));
    // RustDDS is chatty at info about discovery, and warns about every datagram over
    // 1500 bytes (normal on loopback, whose MTU is 64 KiB); keep it quiet unless asked.
    if std::env::var_os("RUST_LOG").is_none() {
        b.filter_module("rustdds", log::LevelFilter::Warn)
            .filter_module("rustdds::network::udp_sender", log::LevelFilter::Error)
            .filter_module("ros2_client", log::LevelFilter::Warn);
        // ros2-client 0.12 announces /clock as builtin_interfaces/Time in every
        // participant; a real /clock (rosgraph_msgs/Clock, the same bytes) then makes
        // RustDDS log an "inconsistent topic" error in every node on every launch.
        b.filter_module("rustdds::discovery::discovery_db", log::LevelFilter::Off);
        // Without a ROS install there is no ROS_DISTRO to compare with.
        if std::env::var_os("ROS_DISTRO").is_none() {
            b.filter_module("ros2_client::distributions", log::LevelFilter::Error);
        }
    }
    let _ = b.try_init();
}

/// Runs a node with an explicit command line (`args[0]` is the program name), stopping on
/// SIGINT/SIGTERM.
pub fn run_with_args<F>(default_name: &str, args: &[String], setup: F) -> anyhow::Result<RunSummary>
where
    F: FnOnce(&mut Node) -> anyhow::Result<()>,
{
    let shutdown = Shutdown::install().context("installing signal handlers")?;
    run_with_shutdown(default_name, args, shutdown, setup)
}

/// Runs a node with an explicit command line and shutdown handle (for embedding and tests).
pub fn run_with_shutdown<F>(
    default_name: &str,
    args: &[String],
    shutdown: Shutdown,
    setup: F,
) -> anyhow::Result<RunSummary>
where
    F: FnOnce(&mut Node) -> anyhow::Result<()>,
{
    run_with_config(default_name, args, shutdown, None, setup)
}

/// Like [`run_with_shutdown`], with the DDS settings given instead of read from the
/// environment (`None`: from the environment).
pub fn run_with_config<F>(
    default_name: &str,
    args: &[String],
    shutdown: Shutdown,
    dds: Option<DdsConfig>,
    setup: F,
) -> anyhow::Result<RunSummary>
where
    F: FnOnce(&mut Node) -> anyhow::Result<()>,
{
    use clap::Parser;
    let (own, ros) = split_args(args)?;
    init_logging(ros.log_level.as_deref());
    let cli = NodeCli::try_parse_from(&own).map_err(|e| {
        if matches!(
            e.kind(),
            clap::error::ErrorKind::DisplayHelp | clap::error::ErrorKind::DisplayVersion
        ) {
            let _ = e.print();
            std::process::exit(0);
        }
        anyhow!("{e}")
    })?;
    let name = ros
        .node_name
        .clone()
        .unwrap_or_else(|| default_name.to_owned());
    names::validate_node_name(&name)?;
    let namespace = names::normalize_namespace(ros.namespace.as_deref().unwrap_or("/"))?;
    let fqn = if namespace == "/" {
        format!("/{name}")
    } else {
        format!("{namespace}/{name}")
    };
    let params = Params::load(&ros.params_files, &ros.params, &fqn)?;

    match (cli.inputs.is_empty(), cli.output) {
        (true, None) => {
            let dds = match dds {
                Some(d) => d,
                None => DdsConfig::from_env()?,
            };
            run_live(name, namespace, ros, params, dds, shutdown, setup)
        }
        (false, output) => run_offline(
            name, namespace, ros, params, cli.inputs, output, shutdown, setup,
        ),
        (true, Some(_)) => bail!("offline mode needs at least one --input BAG"),
    }
}

fn warn_unused(params: &Params, fqn: &str) {
    for p in params.unused() {
        log::warn!("{fqn}: parameter `{p}` is set but not used by this node (typo?)");
    }
}

fn run_live<F>(
    name: String,
    namespace: String,
    ros: RosArgs,
    params: Params,
    dds: DdsConfig,
    shutdown: Shutdown,
    setup: F,
) -> anyhow::Result<RunSummary>
where
    F: FnOnce(&mut Node) -> anyhow::Result<()>,
{
    let context = dds.context()?;
    let ros_node = crate::dds::new_node(&context, &namespace, &name)?;
    let mut node = Node {
        name,
        namespace,
        ros,
        params,
        clock: Clock::wall(),
        backend: Backend::Live {
            node: Box::new(ros_node),
            spawns: Vec::new(),
            stats: Rc::new(LiveStats::default()),
            publishers: Vec::new(),
        },
        finish: Vec::new(),
    };
    // ROS 2's `use_sim_time`, which every node has: follow /clock (e.g. `bag play
    // --clock`) instead of the wall clock.
    if node.param("use_sim_time", false)? {
        let sim_now = Rc::new(Cell::new(0u64));
        node.clock = Clock::following(sim_now.clone());
        node.subscribe_counted(
            "/clock",
            Qos::SENSOR_DATA.with_depth(1),
            false,
            move |c: metriscope_msgs::rosgraph_msgs::Clock| {
                sim_now.set(u64::try_from(c.clock.to_nanos()).unwrap_or(0));
                Ok(())
            },
        )?;
        log::info!(
            "{}: use_sim_time: following /clock",
            node.fully_qualified_name()
        );
    }
    setup(&mut node)?;
    warn_unused(&node.params, &node.fully_qualified_name());
    let fqn = node.fully_qualified_name();
    let finish = std::mem::take(&mut node.finish);
    let Backend::Live {
        node: mut ros_node,
        spawns,
        stats,
        publishers,
    } = node.backend
    else {
        unreachable!("live backend")
    };
    // A local executor, dropped before the context, lets RustDDS announce our departure.
    let executor = smol::LocalExecutor::new();
    crate::dds::spawn_spinner(&mut ros_node, &executor)?;
    for spawn in spawns {
        spawn(&executor);
    }
    log::info!(
        "{fqn}: running on DDS domain {} ({:?})",
        dds.domain_id,
        dds.range
    );
    smol::block_on(executor.run(shutdown.wait()));
    log::info!("{fqn}: shutting down");
    let published = stats.messages_out.get();
    run_finish(&fqn, finish);
    // What the finish hooks published (a fusion node's whole map) is repaired from the
    // writer's history if a fragment is lost, and that history goes with the process
    // (ros2-client's publisher cannot wait for acknowledgments): stay a moment.
    if stats.messages_out.get() > published {
        std::thread::sleep(FINISH_LINGER);
    }
    // Publishers, then the node (its drop tells the spinner to stop), then the executor,
    // then the context, whose drop lets RustDDS announce that we leave.
    drop(publishers);
    drop(ros_node);
    drop(executor);
    drop(context);
    Ok(RunSummary {
        messages_in: stats.messages_in.get(),
        messages_out: stats.messages_out.get(),
        rejected: stats.rejected.get(),
        dropped: stats.dropped.get(),
    })
}

/// How long a live node stays after its finish hooks published.
const FINISH_LINGER: std::time::Duration = std::time::Duration::from_secs(1);

fn run_finish(fqn: &str, hooks: Vec<FinishHook>) {
    for hook in hooks {
        if let Err(e) = hook() {
            log::error!("{fqn}: at the end of the run: {e:#}");
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn run_offline<F>(
    name: String,
    namespace: String,
    ros: RosArgs,
    params: Params,
    inputs: Vec<PathBuf>,
    output: Option<PathBuf>,
    shutdown: Shutdown,
    setup: F,
) -> anyhow::Result<RunSummary>
where
    F: FnOnce(&mut Node) -> anyhow::Result<()>,
{
    let reader = MergedReader::open(&inputs)?;
    let now = Rc::new(Cell::new(0u64));
    let writer = output.as_deref().map(BagWriter::create).transpose()?;
    let output_name = output
        .as_ref()
        .map_or_else(|| "(no --output)".to_owned(), |p| p.display().to_string());
    let sink = Rc::new(RefCell::new(OfflineSink {
        writer,
        now: now.clone(),
        early: Vec::new(),
        started: false,
    }));
    let mut node = Node {
        name,
        namespace,
        ros,
        params,
        clock: Clock::following(now.clone()),
        backend: Backend::Offline {
            inputs,
            sink: sink.clone(),
            subs: Vec::new(),
        },
        finish: Vec::new(),
    };
    // Offline, the clock is the bag's time whatever `use_sim_time` says.
    node.param("use_sim_time", false)?;
    setup(&mut node)?;
    let fqn = node.fully_qualified_name();
    let finish = std::mem::take(&mut node.finish);
    warn_unused(&node.params, &fqn);
    let Backend::Offline {
        inputs, mut subs, ..
    } = node.backend
    else {
        unreachable!("offline backend")
    };
    let mut by_topic: HashMap<String, Vec<usize>> = HashMap::new();
    for (i, s) in subs.iter().enumerate() {
        by_topic.entry(s.topic.clone()).or_default().push(i);
    }
    let mut summary = RunSummary::default();
    let mut seen_topics = std::collections::BTreeSet::new();
    let mut damage = None;
    for item in reader {
        if shutdown.requested() {
            log::warn!("{fqn}: interrupted; finalising {output_name}");
            break;
        }
        let msg = match item {
            Ok(m) => m,
            Err(e) => {
                damage = Some(e);
                break;
            }
        };
        seen_topics.insert(msg.topic.name.clone());
        let Some(targets) = by_topic.get(&msg.topic.name) else {
            continue;
        };
        now.set(msg.log_time);
        sink.borrow_mut().start(msg.log_time)?;
        summary.messages_in += 1;
        for &i in targets {
            let sub = &mut subs[i];
            if msg.topic.type_name != sub.type_name {
                if !sub.type_warned {
                    sub.type_warned = true;
                    log::error!(
                        "{fqn}: input topic {} has type {}, this node expects {}; skipping it",
                        sub.topic,
                        msg.topic.type_name,
                        sub.type_name
                    );
                }
                sub.errors.record(&"wrong message type");
                continue;
            }
            if let Err(e) = (sub.handler)(&msg.data) {
                sub.errors.record(&format!("{e:#}"));
            }
        }
    }
    for s in &subs {
        if !seen_topics.contains(&s.topic) {
            log::warn!(
                "{fqn}: no input bag has topic {} ({}); inputs: {}",
                s.topic,
                s.type_name,
                inputs
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
    }
    summary.rejected = subs.iter().map(|s| s.errors.count()).sum();
    sink.borrow_mut().start(now.get())?;
    run_finish(&fqn, finish);
    // Setup may have published (e.g. static transforms) with no input at all.
    let first = now.get();
    sink.borrow_mut().start(first)?;
    drop(subs);
    if let Some(mut w) = sink.borrow_mut().writer.take() {
        summary.messages_out = w.close()?;
    }
    if let Some(e) = damage {
        return Err(anyhow::Error::new(e).context(format!(
            "input damaged; output {output_name} holds what was processed before it"
        )));
    }
    Ok(summary)
}
