//! What `ros2 bag info` shows, computed by one streaming pass (works on damaged bags too).

use std::collections::BTreeMap;
use std::path::Path;

use crate::{BagError, BagReader};

/// Per-topic statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicStats {
    pub type_name: String,
    pub encoding: String,
    pub count: u64,
    pub first_log_time: u64,
    pub last_log_time: u64,
    /// The publishers' QoS as recorded (`offered_qos_profiles`).
    pub offered_qos: Vec<crate::OfferedQos>,
}

/// Contents of a bag. `damage` is set when the bag could be read only up to some point;
/// the statistics then cover what was readable.
#[derive(Debug)]
pub struct BagInfo {
    pub files: Vec<std::path::PathBuf>,
    pub size_bytes: u64,
    pub topics: BTreeMap<String, TopicStats>,
    pub message_count: u64,
    pub start: Option<u64>,
    pub end: Option<u64>,
    pub damage: Option<BagError>,
}

impl BagInfo {
    /// `end - start` in ns.
    pub fn duration_ns(&self) -> u64 {
        match (self.start, self.end) {
            (Some(s), Some(e)) => e.saturating_sub(s),
            _ => 0,
        }
    }
}

/// Reads the whole bag once and summarises it, decoding every message of a known type.
/// Errors only if the bag cannot be opened at all; damage further in (or the first message
/// that does not decode) is returned in [`BagInfo::damage`].
pub fn bag_info(path: impl AsRef<Path>) -> Result<BagInfo, BagError> {
    let path = path.as_ref();
    let files = crate::reader::bag_files(path)?;
    let size_bytes = files
        .iter()
        .filter_map(|f| std::fs::metadata(f).ok())
        .map(|m| m.len())
        .sum();
    let mut info = BagInfo {
        files,
        size_bytes,
        topics: BTreeMap::new(),
        message_count: 0,
        start: None,
        end: None,
        damage: None,
    };
    for item in BagReader::open(path)? {
        let msg = match item {
            Ok(m) => m,
            Err(e) => {
                info.damage = Some(e);
                break;
            }
        };
        // The first message that does not decode is reported; counting goes on.
        if info.damage.is_none()
            && let Some(Err(e)) = metriscope_msgs::check_cdr(&msg.topic.type_name, &msg.data)
        {
            info.damage = Some(BagError::BadMessage {
                path: path.to_owned(),
                topic: msg.topic.name.clone(),
                index: info.message_count,
                log_time: msg.log_time,
                reason: e.to_string(),
            });
        }
        info.message_count += 1;
        info.start = Some(info.start.map_or(msg.log_time, |s| s.min(msg.log_time)));
        info.end = Some(info.end.map_or(msg.log_time, |e| e.max(msg.log_time)));
        let stats = info
            .topics
            .entry(msg.topic.name.clone())
            .or_insert_with(|| TopicStats {
                type_name: msg.topic.type_name.clone(),
                encoding: msg.topic.encoding.clone(),
                count: 0,
                first_log_time: msg.log_time,
                last_log_time: msg.log_time,
                offered_qos: msg.topic.offered_qos.clone(),
            });
        stats.count += 1;
        stats.first_log_time = stats.first_log_time.min(msg.log_time);
        stats.last_log_time = stats.last_log_time.max(msg.log_time);
    }
    Ok(info)
}
