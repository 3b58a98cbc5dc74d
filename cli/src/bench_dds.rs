//! DDS throughput bench: a publisher (this process) and a subscriber (a child process) on
//! loopback, image streams at endoscope sizes; delivered rate, loss, latency p50/p95.
//! Latency is receive time minus the `header.stamp` the publisher set just before
//! publishing (same host, same clock).

use std::io::BufRead;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context as _, anyhow, bail};
use metriscope_bag::OfferedQos;
use metriscope_msgs::sensor_msgs::Image;
use metriscope_msgs::std_msgs::Header;
use metriscope_node_kit::{DdsConfig, Qos, Shutdown};
use ros2_client::{MessageTypeName, Name};

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Seconds per scenario.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// DDS domain for the bench (keeps it apart from anything else running).
    #[arg(long, default_value_t = 77)]
    pub domain: u16,
    /// Only the scenarios whose name contains this.
    #[arg(long)]
    pub only: Option<String>,
    /// Socket buffer size in bytes (RustDDS default 8 MiB).
    #[arg(long)]
    pub socket_buffer: Option<usize>,
}

#[derive(Debug, clap::Args)]
pub struct PeerArgs {
    /// topic:count pairs to expect.
    #[arg(long = "expect", required = true)]
    pub expect: Vec<String>,
    #[arg(long)]
    pub best_effort: bool,
    /// Give up this many seconds after the start.
    #[arg(long)]
    pub timeout: f64,
    #[arg(long)]
    pub socket_buffer: Option<usize>,
}

struct Stream {
    topic: &'static str,
    width: u32,
    height: u32,
    encoding: &'static str,
    bpp: u32,
}

struct Scenario {
    name: &'static str,
    hz: f64,
    streams: Vec<Stream>,
}

fn scenarios() -> Vec<Scenario> {
    vec![
        Scenario {
            name: "320x256 rgb8 + 32FC1",
            hz: 30.0,
            streams: vec![
                Stream {
                    topic: "/bench/image",
                    width: 320,
                    height: 256,
                    encoding: "rgb8",
                    bpp: 3,
                },
                Stream {
                    topic: "/bench/depth",
                    width: 320,
                    height: 256,
                    encoding: "32FC1",
                    bpp: 4,
                },
            ],
        },
        Scenario {
            name: "1280x1024 rgb8",
            hz: 25.0,
            streams: vec![Stream {
                topic: "/bench/image",
                width: 1280,
                height: 1024,
                encoding: "rgb8",
                bpp: 3,
            }],
        },
    ]
}

fn now_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as i64)
        .unwrap_or(0)
}

fn qos(best_effort: bool) -> Qos {
    if best_effort {
        Qos::SENSOR_DATA
    } else {
        // Reliable with a deeper history so retransmissions have something to resend.
        Qos {
            bag: OfferedQos::reliable(5),
        }
    }
}

fn context(domain: u16, socket_buffer: Option<usize>) -> anyhow::Result<ros2_client::Context> {
    let mut cfg = DdsConfig::from_env()?;
    cfg.domain_id = domain;
    cfg.socket_buffer_bytes = socket_buffer;
    cfg.context()
}

fn image_topic(node: &ros2_client::Node, topic: &str, q: &Qos) -> anyhow::Result<rustdds::Topic> {
    node.create_topic(
        &Name::parse(topic).map_err(|e| anyhow!("{e:?}"))?,
        MessageTypeName::new("sensor_msgs", "Image"),
        &q.profile(),
    )
    .map_err(|e| anyhow!("{e:?}"))
}

/// One result row.
struct Row {
    scenario: &'static str,
    qos: &'static str,
    bytes: usize,
    hz: f64,
    streams: usize,
    sent: u64,
    received: u64,
    seconds: f64,
    p50_ms: f64,
    p95_ms: f64,
}

pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("locating own executable")?;
    let mut rows = Vec::new();
    for sc in scenarios() {
        if args.only.as_deref().is_some_and(|o| !sc.name.contains(o)) {
            continue;
        }
        for best_effort in [true, false] {
            rows.push(run_one(&exe, args, &sc, best_effort)?);
        }
    }
    println!();
    println!(
        "| streams | QoS | bytes per frame | target Hz | messages sent | received | loss | delivered Hz per stream | latency p50 ms | latency p95 ms |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let loss = 1.0 - r.received as f64 / r.sent.max(1) as f64;
        println!(
            "| {} | {} | {} | {:.0} | {} | {} | {:.1} % | {:.1} | {:.2} | {:.2} |",
            r.scenario,
            r.qos,
            r.bytes,
            r.hz,
            r.sent,
            r.received,
            loss * 100.0,
            r.received as f64 / r.streams as f64 / r.seconds,
            r.p50_ms,
            r.p95_ms
        );
    }
    Ok(())
}

fn run_one(
    exe: &std::path::Path,
    args: &BenchArgs,
    sc: &Scenario,
    best_effort: bool,
) -> anyhow::Result<Row> {
    let frames = (args.seconds * sc.hz).round().max(1.0) as u64;
    let q = qos(best_effort);
    let context = context(args.domain, args.socket_buffer)?;
    let mut node = metriscope_node_kit::new_node(&context, "/", "metriscope_bench_pub")?;
    let mut pubs = Vec::new();
    for s in &sc.streams {
        let t = image_topic(&node, s.topic, &q)?;
        pubs.push(
            node.create_publisher::<Image>(&t, Some(q.profile()))
                .map_err(|e| anyhow!("{e:?}"))?,
        );
    }
    let mut cmd = Command::new(exe);
    cmd.args(["bench", "dds-peer", "--timeout"])
        .arg(format!("{}", args.seconds + 20.0))
        .env("ROS_DOMAIN_ID", args.domain.to_string())
        .stdout(Stdio::piped());
    if let Some(b) = args.socket_buffer {
        cmd.arg("--socket-buffer").arg(b.to_string());
    }
    if best_effort {
        cmd.arg("--best-effort");
    }
    for s in &sc.streams {
        cmd.arg("--expect").arg(format!("{}:{frames}", s.topic));
    }
    let mut child = cmd.spawn().context("starting the bench peer")?;
    let stdout = child
        .stdout
        .take()
        .ok_or_else(|| anyhow!("no peer stdout"))?;
    let mut lines = std::io::BufReader::new(stdout).lines();

    let executor = smol::LocalExecutor::new();
    metriscope_node_kit::spawn_spinner(&mut node, &executor)?;

    // Wait until the peer says it is ready and its readers are matched.
    match lines.next() {
        Some(Ok(l)) if l.trim() == "ready" => {}
        other => bail!("bench peer did not start: {other:?}"),
    }
    let images: Vec<Image> = sc
        .streams
        .iter()
        .map(|s| Image {
            header: Header::default(),
            height: s.height,
            width: s.width,
            encoding: s.encoding.into(),
            is_bigendian: 0,
            step: s.width * s.bpp,
            data: (0..(s.width * s.height * s.bpp))
                .map(|i| (i % 251) as u8)
                .collect(),
        })
        .collect();
    let bytes: usize = images.iter().map(|i| i.data.len()).sum();
    let sent = smol::block_on(executor.run(async {
        for p in &pubs {
            let matched = smol::future::or(
                async {
                    p.wait_for_subscription(&node).await;
                    true
                },
                async {
                    smol::Timer::after(Duration::from_secs(15)).await;
                    false
                },
            )
            .await;
            if !matched {
                return Err(anyhow!("the bench peer was not discovered within 15 s"));
            }
        }
        // Let the reliable handshake (heartbeats, acknacks) settle.
        smol::Timer::after(Duration::from_millis(500)).await;
        let start = Instant::now();
        let period = Duration::from_secs_f64(1.0 / sc.hz);
        let mut sent = 0u64;
        for k in 0..frames {
            smol::Timer::at(start + period.mul_f64(k as f64)).await;
            for (p, img) in pubs.iter().zip(&images) {
                let mut m = img.clone();
                m.header = Header::new(now_ns(), format!("{k}"));
                match p.publish(m) {
                    Ok(()) => sent += 1,
                    Err(e) => log::warn!("publish: {e}"),
                }
            }
        }
        // Give the last frames (and retransmissions) time to arrive.
        smol::Timer::after(Duration::from_millis(1500)).await;
        Ok(sent)
    }))?;
    let result = lines
        .next()
        .ok_or_else(|| anyhow!("bench peer gave no result"))?
        .context("reading the bench peer")?;
    let _ = child.wait();
    drop(pubs);
    drop(node);
    drop(executor);
    drop(context);
    // "received p50_ns p95_ns"
    let v: Vec<f64> = result
        .split_whitespace()
        .map(|x| x.parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("bad peer result {result:?}"))?;
    let [received, p50, p95] = v[..] else {
        bail!("bad peer result {result:?}");
    };
    Ok(Row {
        scenario: sc.name,
        qos: if best_effort {
            "best effort"
        } else {
            "reliable"
        },
        bytes,
        hz: sc.hz,
        streams: sc.streams.len(),
        sent,
        received: received as u64,
        seconds: frames as f64 / sc.hz,
        p50_ms: p50 * 1e-6,
        p95_ms: p95 * 1e-6,
    })
}

/// The subscriber: counts messages and latencies, prints `ready`, then one result line.
pub fn peer(args: &PeerArgs, shutdown: &Shutdown) -> anyhow::Result<()> {
    let domain = DdsConfig::from_env()?.domain_id;
    let context = context(domain, args.socket_buffer)?;
    let mut node = metriscope_node_kit::new_node(&context, "/", "metriscope_bench_sub")?;
    let q = qos(args.best_effort);
    let mut expected = 0u64;
    let mut subs = Vec::new();
    for e in &args.expect {
        let (topic, n) = e
            .rsplit_once(':')
            .ok_or_else(|| anyhow!("--expect {e}: want topic:count"))?;
        expected += n.parse::<u64>().with_context(|| format!("--expect {e}"))?;
        let t = image_topic(&node, topic, &q)?;
        subs.push(
            node.create_subscription::<Image>(&t, Some(q.profile()))
                .map_err(|e| anyhow!("{e:?}"))?,
        );
    }
    let executor = smol::LocalExecutor::new();
    metriscope_node_kit::spawn_spinner(&mut node, &executor)?;
    println!("ready");
    let deadline = Instant::now() + Duration::from_secs_f64(args.timeout);
    let latencies = std::cell::RefCell::new(Vec::<i64>::new());
    smol::block_on(executor.run(async {
        use futures::StreamExt;
        let streams = subs.iter().map(|s| Box::pin(s.async_stream()));
        let mut all = futures::stream::select_all(streams);
        while (latencies.borrow().len() as u64) < expected
            && Instant::now() < deadline
            && !shutdown.requested()
        {
            let next = smol::future::or(async { all.next().await.map(Some) }, async {
                smol::Timer::after(Duration::from_millis(200)).await;
                Some(None)
            })
            .await;
            match next {
                Some(Some(Ok((msg, _)))) => {
                    let lat = now_ns() - msg.header.stamp.to_nanos();
                    latencies.borrow_mut().push(lat);
                }
                Some(Some(Err(e))) => log::warn!("read: {e}"),
                Some(None) => {}
                None => break,
            }
        }
    }));
    let mut l = latencies.into_inner();
    l.sort_unstable();
    let pct = |p: f64| -> i64 {
        if l.is_empty() {
            0
        } else {
            l[((l.len() - 1) as f64 * p).round() as usize]
        }
    };
    println!("{} {} {}", l.len(), pct(0.5), pct(0.95));
    drop(subs);
    drop(node);
    drop(executor);
    Ok(())
}
