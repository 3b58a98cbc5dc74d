//! A ros2-client context that honours the ROS 2 environment (`ROS_DOMAIN_ID`,
//! `ROS_AUTOMATIC_DISCOVERY_RANGE`, `ROS_LOCALHOST_ONLY`) and, unlike ROS 2 itself,
//! defaults to **localhost only**: RustDDS otherwise multicasts discovery and data on every
//! multicast-capable interface, and a surgical perception graph must not appear on a
//! hospital network unless someone asks for it (docs/decisions/0002-localhost-by-default.md).

use std::net::{IpAddr, Ipv4Addr};

use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{Context, QosProfile};
use rustdds::DomainParticipantBuilder;

use metriscope_bag::OfferedQos;

/// How far discovery reaches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DiscoveryRange {
    /// Only this host (127.0.0.1): our default.
    Localhost,
    /// Every interface (RustDDS's and ROS 2's own default). Opt-in.
    Subnet,
}

/// The DDS settings of a process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DdsConfig {
    pub domain_id: u16,
    pub range: DiscoveryRange,
    /// Requested socket buffer size; RustDDS's default is 8 MiB.
    pub socket_buffer_bytes: Option<usize>,
}

/// A bad ROS environment variable.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("environment variable {var}={value:?}: {reason}")]
pub struct EnvError {
    pub var: &'static str,
    pub value: String,
    pub reason: &'static str,
}

impl DdsConfig {
    /// Reads the ROS 2 environment through `get` (so tests need not touch the process env).
    ///
    /// - `ROS_DOMAIN_ID`: 0..=232 (the range rmw accepts for the default port mapping).
    /// - `ROS_AUTOMATIC_DISCOVERY_RANGE`: `LOCALHOST` (default here), `SUBNET` (opt-in,
    ///   every interface), `SYSTEM_DEFAULT` (same as SUBNET: the middleware's default), or
    ///   `OFF`, which RustDDS cannot do (it always discovers same-host peers), so it is
    ///   treated as LOCALHOST with a warning.
    /// - `ROS_LOCALHOST_ONLY=1` (deprecated in Jazzy) forces LOCALHOST; `0` widens nothing.
    pub fn from_env_with(get: impl Fn(&str) -> Option<String>) -> Result<Self, EnvError> {
        let domain_id = match get("ROS_DOMAIN_ID").filter(|v| !v.trim().is_empty()) {
            None => 0,
            Some(v) => match v.trim().parse::<u16>() {
                Ok(d) if d <= 232 => d,
                _ => {
                    return Err(EnvError {
                        var: "ROS_DOMAIN_ID",
                        value: v,
                        reason: "must be an integer in 0..=232",
                    });
                }
            },
        };
        let mut range = match get("ROS_AUTOMATIC_DISCOVERY_RANGE")
            .filter(|v| !v.trim().is_empty())
            .map(|v| v.trim().to_ascii_uppercase())
            .as_deref()
        {
            None | Some("LOCALHOST") => DiscoveryRange::Localhost,
            Some("SUBNET") | Some("SYSTEM_DEFAULT") => DiscoveryRange::Subnet,
            Some("OFF") => {
                log::warn!(
                    "ROS_AUTOMATIC_DISCOVERY_RANGE=OFF is not supported by RustDDS; using LOCALHOST"
                );
                DiscoveryRange::Localhost
            }
            Some(_) => {
                return Err(EnvError {
                    var: "ROS_AUTOMATIC_DISCOVERY_RANGE",
                    value: get("ROS_AUTOMATIC_DISCOVERY_RANGE").unwrap_or_default(),
                    reason: "must be one of LOCALHOST, SUBNET, SYSTEM_DEFAULT, OFF",
                });
            }
        };
        match get("ROS_LOCALHOST_ONLY").as_deref().map(str::trim) {
            None | Some("") | Some("0") => {}
            Some("1") => range = DiscoveryRange::Localhost,
            Some(v) => {
                return Err(EnvError {
                    var: "ROS_LOCALHOST_ONLY",
                    value: v.to_owned(),
                    reason: "must be 0 or 1",
                });
            }
        }
        if get("ROS_STATIC_PEERS").is_some_and(|v| !v.trim().is_empty()) {
            log::warn!("ROS_STATIC_PEERS is not supported by RustDDS and is ignored");
        }
        Ok(Self {
            domain_id,
            range,
            socket_buffer_bytes: None,
        })
    }

    /// Reads the process environment.
    pub fn from_env() -> Result<Self, EnvError> {
        Self::from_env_with(|k| std::env::var(k).ok())
    }

    /// Builds the ros2-client context.
    pub fn context(&self) -> Result<Context, anyhow::Error> {
        let mut builder = DomainParticipantBuilder::new(self.domain_id);
        if self.range == DiscoveryRange::Localhost {
            builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
        }
        if let Some(n) = self.socket_buffer_bytes {
            builder = builder
                .socket_receive_buffer_size(n)
                .socket_send_buffer_size(n);
        }
        let participant = builder.build().map_err(|e| {
            anyhow::anyhow!(
                "cannot create DDS participant on domain {}: {e:?}",
                self.domain_id
            )
        })?;
        Context::from_domain_participant(participant)
            .map_err(|e| anyhow::anyhow!("cannot create ROS 2 context: {e:?}"))
    }
}

/// A ROS node `namespace/name` on `context`, without rosout.
pub fn new_node(
    context: &Context,
    namespace: &str,
    name: &str,
) -> anyhow::Result<ros2_client::Node> {
    let node_name = ros2_client::NodeName::new(namespace, name)
        .map_err(|e| anyhow::anyhow!("node name {namespace}/{name}: {e:?}"))?;
    context
        .new_node(
            node_name,
            ros2_client::NodeOptions::new().enable_rosout(false),
        )
        .map_err(|e| anyhow::anyhow!("creating node {namespace}/{name}: {e:?}"))
}

/// Runs the node's spinner (discovery, parameter services) on `executor`. Drop the node
/// before the executor, and both before the context, so RustDDS can announce the exit.
pub fn spawn_spinner(
    node: &mut ros2_client::Node,
    executor: &smol::LocalExecutor<'_>,
) -> anyhow::Result<()> {
    let spinner = node
        .spinner()
        .map_err(|e| anyhow::anyhow!("starting the node spinner: {e:?}"))?;
    executor
        .spawn(async move {
            if let Err(e) = spinner.spin().await {
                log::error!("spinner stopped: {e:?}");
            }
        })
        .detach();
    Ok(())
}

/// A QoS preset: the DDS profile and what a bag records for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub bag: OfferedQos,
}

impl Qos {
    /// Camera, depth and cloud streams (rmw `sensor_data`): best effort, keep last 5, so a
    /// slow node drops old frames instead of queueing them.
    pub const SENSOR_DATA: Qos = Qos {
        bag: OfferedQos::SENSOR_DATA,
    };
    /// Low-rate results (poses, scale): reliable, keep last 10.
    pub const RELIABLE: Qos = Qos {
        bag: OfferedQos::DEFAULT,
    };
    /// `/tf` (tf2_ros DynamicBroadcasterQoS): reliable, keep last 100.
    pub const TF: Qos = Qos {
        bag: OfferedQos::reliable(100),
    };
    /// `/tf_static` and other latched topics: reliable, transient local, keep last 1.
    pub const LATCHED: Qos = Qos {
        bag: OfferedQos::latched(1),
    };

    /// The same preset with another depth.
    pub const fn with_depth(self, depth: u32) -> Qos {
        let mut bag = self.bag;
        bag.depth = depth;
        Qos { bag }
    }

    /// The ros2-client profile.
    pub fn profile(&self) -> QosProfile {
        Self::profile_of(&self.bag)
    }

    /// The ros2-client profile for a recorded offer (used when replaying a bag).
    pub fn profile_of(q: &OfferedQos) -> QosProfile {
        use metriscope_bag::{Durability as D, History as H, Reliability as R};
        let history = match q.history {
            H::KeepAll => History::KeepAll,
            _ => History::KeepLast {
                depth: q.depth.max(1) as usize,
            },
        };
        let reliability = match q.reliability {
            R::BestEffort => Reliability::BestEffort,
            // A reliable writer waits a little for a slow reader, then drops.
            _ => Reliability::Reliable {
                when_full: WhenFull::DEFAULT,
            },
        };
        let durability = match q.durability {
            D::TransientLocal => Durability::TransientLocal,
            _ => Durability::Volatile,
        };
        QosProfile::publisher_default()
            .history(history)
            .reliability(reliability)
            .durability(durability)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let pairs: Vec<(String, String)> = pairs
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect();
        move |k| pairs.iter().find(|(a, _)| a == k).map(|(_, b)| b.clone())
    }

    #[test]
    fn defaults_to_localhost_domain_0() {
        let c = DdsConfig::from_env_with(env(&[])).expect("cfg");
        assert_eq!((c.domain_id, c.range), (0, DiscoveryRange::Localhost));
    }

    #[test]
    fn honours_ros_environment() {
        let c = DdsConfig::from_env_with(env(&[
            ("ROS_DOMAIN_ID", "42"),
            ("ROS_AUTOMATIC_DISCOVERY_RANGE", "subnet"),
        ]))
        .expect("cfg");
        assert_eq!((c.domain_id, c.range), (42, DiscoveryRange::Subnet));
        let c = DdsConfig::from_env_with(env(&[
            ("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET"),
            ("ROS_LOCALHOST_ONLY", "1"),
        ]))
        .expect("cfg");
        assert_eq!(c.range, DiscoveryRange::Localhost);
        let e = DdsConfig::from_env_with(env(&[("ROS_DOMAIN_ID", "300")])).expect_err("300");
        assert_eq!(e.var, "ROS_DOMAIN_ID");
        let e = DdsConfig::from_env_with(env(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "WAN")]))
            .expect_err("WAN");
        assert!(e.to_string().contains("WAN"));
    }
}
