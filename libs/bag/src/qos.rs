//! The QoS a publisher offered, as rosbag2 stores it in `offered_qos_profiles`.
//!
//! We write the integer enum encoding (rosbag2 metadata version < 9): Humble reads only
//! that, and Jazzy and later auto-detect it. Both encodings are read.

use serde_yaml::Value;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum History {
    SystemDefault,
    KeepLast,
    KeepAll,
    Unknown,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    SystemDefault,
    Reliable,
    BestEffort,
    Unknown,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    SystemDefault,
    TransientLocal,
    Volatile,
    Unknown,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Liveliness {
    SystemDefault,
    Automatic,
    ManualByTopic,
    Unknown,
}

/// rosbag2's "infinite" duration: `sec: 9223372036, nsec: 854775807`.
const INFINITE_SEC: i64 = 9_223_372_036;
const INFINITE_NSEC: i64 = 854_775_807;

/// One offered QoS profile (a publisher's), in rmw terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OfferedQos {
    pub history: History,
    pub depth: u32,
    pub reliability: Reliability,
    pub durability: Durability,
    pub liveliness: Liveliness,
}

impl OfferedQos {
    /// rmw `sensor_data`: keep last 5, best effort, volatile.
    pub const SENSOR_DATA: Self = Self {
        history: History::KeepLast,
        depth: 5,
        reliability: Reliability::BestEffort,
        durability: Durability::Volatile,
        liveliness: Liveliness::Automatic,
    };
    /// rmw `default`: keep last 10, reliable, volatile.
    pub const DEFAULT: Self = Self {
        history: History::KeepLast,
        depth: 10,
        reliability: Reliability::Reliable,
        durability: Durability::Volatile,
        liveliness: Liveliness::Automatic,
    };

    /// Keep last `depth`, reliable, volatile.
    pub const fn reliable(depth: u32) -> Self {
        Self {
            depth,
            ..Self::DEFAULT
        }
    }

    /// Latched: keep last `depth`, reliable, transient local (`/tf_static`).
    pub const fn latched(depth: u32) -> Self {
        Self {
            depth,
            durability: Durability::TransientLocal,
            ..Self::DEFAULT
        }
    }

    /// The rosbag2 YAML of a list of profiles (the channel's `offered_qos_profiles`).
    pub fn to_yaml(profiles: &[OfferedQos]) -> String {
        if profiles.is_empty() {
            return "[]".to_owned();
        }
        let mut out = String::new();
        for (i, q) in profiles.iter().enumerate() {
            if i > 0 {
                out.push('\n');
            }
            let history = match q.history {
                History::SystemDefault => 0,
                History::KeepLast => 1,
                History::KeepAll => 2,
                History::Unknown => 3,
            };
            let reliability = match q.reliability {
                Reliability::SystemDefault => 0,
                Reliability::Reliable => 1,
                Reliability::BestEffort => 2,
                Reliability::Unknown => 3,
            };
            let durability = match q.durability {
                Durability::SystemDefault => 0,
                Durability::TransientLocal => 1,
                Durability::Volatile => 2,
                Durability::Unknown => 3,
            };
            let liveliness = match q.liveliness {
                Liveliness::SystemDefault => 0,
                Liveliness::Automatic => 1,
                Liveliness::ManualByTopic => 3,
                Liveliness::Unknown => 4,
            };
            let inf = format!("\n    sec: {INFINITE_SEC}\n    nsec: {INFINITE_NSEC}");
            out.push_str(&format!(
                "- history: {history}\n  depth: {}\n  reliability: {reliability}\n  durability: {durability}\n  deadline:{inf}\n  lifespan:{inf}\n  liveliness: {liveliness}\n  liveliness_lease_duration:{inf}\n  avoid_ros_namespace_conventions: false",
                q.depth
            ));
        }
        out
    }

    /// Parses `offered_qos_profiles` (integer or string enums). Unknown or missing keys
    /// fall back to rmw defaults; `None` if the text is not a YAML list.
    pub fn parse_yaml(text: &str) -> Option<Vec<OfferedQos>> {
        let value: Value = serde_yaml::from_str(text).ok()?;
        let list = match value {
            Value::Sequence(list) => list,
            Value::Null => Vec::new(),
            _ => return None,
        };
        Some(list.iter().map(Self::from_value).collect())
    }

    fn from_value(v: &Value) -> OfferedQos {
        let get = |key: &str| v.get(key);
        let code = |key: &str| -> Option<Result<i64, String>> {
            get(key).map(|x| match x {
                Value::Number(n) => Ok(n.as_i64().unwrap_or(-1)),
                Value::String(s) => Err(s.to_ascii_lowercase()),
                _ => Ok(-1),
            })
        };
        let history = match code("history") {
            Some(Ok(1)) => History::KeepLast,
            Some(Ok(2)) => History::KeepAll,
            Some(Ok(0)) => History::SystemDefault,
            Some(Err(s)) if s == "keep_last" => History::KeepLast,
            Some(Err(s)) if s == "keep_all" => History::KeepAll,
            Some(Err(s)) if s == "system_default" => History::SystemDefault,
            None => History::SystemDefault,
            _ => History::Unknown,
        };
        let reliability = match code("reliability") {
            Some(Ok(1)) => Reliability::Reliable,
            Some(Ok(2)) => Reliability::BestEffort,
            Some(Ok(0)) => Reliability::SystemDefault,
            Some(Err(s)) if s == "reliable" => Reliability::Reliable,
            Some(Err(s)) if s == "best_effort" => Reliability::BestEffort,
            Some(Err(s)) if s == "system_default" => Reliability::SystemDefault,
            None => Reliability::SystemDefault,
            _ => Reliability::Unknown,
        };
        let durability = match code("durability") {
            Some(Ok(1)) => Durability::TransientLocal,
            Some(Ok(2)) => Durability::Volatile,
            Some(Ok(0)) => Durability::SystemDefault,
            Some(Err(s)) if s == "transient_local" => Durability::TransientLocal,
            Some(Err(s)) if s == "volatile" => Durability::Volatile,
            Some(Err(s)) if s == "system_default" => Durability::SystemDefault,
            None => Durability::SystemDefault,
            _ => Durability::Unknown,
        };
        let liveliness = match code("liveliness") {
            Some(Ok(1)) => Liveliness::Automatic,
            Some(Ok(3)) => Liveliness::ManualByTopic,
            Some(Ok(0)) => Liveliness::SystemDefault,
            Some(Err(s)) if s == "automatic" => Liveliness::Automatic,
            Some(Err(s)) if s == "manual_by_topic" => Liveliness::ManualByTopic,
            Some(Err(s)) if s == "system_default" => Liveliness::SystemDefault,
            None => Liveliness::SystemDefault,
            _ => Liveliness::Unknown,
        };
        let depth = get("depth")
            .and_then(Value::as_u64)
            .and_then(|d| u32::try_from(d).ok())
            .unwrap_or(0);
        OfferedQos {
            history,
            depth,
            reliability,
            durability,
            liveliness,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaml_round_trip() {
        let profiles = [OfferedQos::SENSOR_DATA, OfferedQos::latched(1)];
        let text = OfferedQos::to_yaml(&profiles);
        assert_eq!(
            OfferedQos::parse_yaml(&text).as_deref(),
            Some(&profiles[..])
        );
    }

    #[test]
    fn reads_rosbag2_v9_strings() {
        let text = "- history: keep_last\n  depth: 5\n  reliability: best_effort\n  durability: volatile\n  liveliness: automatic\n";
        assert_eq!(
            OfferedQos::parse_yaml(text),
            Some(vec![OfferedQos::SENSOR_DATA])
        );
        assert_eq!(OfferedQos::parse_yaml(""), Some(vec![]));
        assert_eq!(OfferedQos::parse_yaml("just text"), None);
    }
}
