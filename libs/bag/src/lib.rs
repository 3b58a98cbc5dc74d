//! rosbag2-exact MCAP bags: what `ros2 bag record` writes with the MCAP storage plugin
//! (profile `ros2`, schema encoding `ros2msg`, message encoding `cdr`,
//! `offered_qos_profiles` channel metadata, `log_time` = receive time, zstd chunks, the
//! `rosbag2` metadata record), read back as a stream that never holds the bag in memory and
//! stops at damage with an error that says where.
//!
//! A bag is either a single `.mcap` file or a rosbag2 directory (`metadata.yaml` plus
//! `<dir>_0.mcap`, ...), as `ros2 bag` and Python `rosbags` write it.

mod damage;
mod error;
mod info;
mod merge;
mod qos;
mod reader;
mod writer;

pub use error::BagError;
pub use info::{BagInfo, TopicStats, bag_info};
pub use merge::MergedReader;
pub use qos::{Durability, History, Liveliness, OfferedQos, Reliability};
pub use reader::{BagMessage, BagReader, TopicInfo};
pub use writer::{BagWriter, TopicId, WriterOptions};

/// Message encoding of every rosbag2 channel.
pub const MESSAGE_ENCODING: &str = "cdr";
/// Schema encoding of every rosbag2 schema.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// MCAP header profile of rosbag2.
pub const PROFILE: &str = "ros2";
