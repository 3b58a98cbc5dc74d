use serde::{Deserialize, Serialize};

use crate::builtin_interfaces::Time;
use crate::ros_message;

/// `std_msgs/msg/Header`: acquisition time and coordinate frame of the data.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    /// Time the data was acquired (used for all data association).
    pub stamp: Time,
    /// Frame the data is expressed in.
    pub frame_id: std::string::String,
}

ros_message!(
    Header,
    "std_msgs",
    "Header",
    "builtin_interfaces/Time stamp\nstring frame_id\n"
);

impl Header {
    /// A header with the given stamp (nanoseconds) and frame.
    pub fn new(stamp_nanos: i64, frame_id: impl Into<std::string::String>) -> Self {
        Self {
            stamp: Time::from_nanos(stamp_nanos),
            frame_id: frame_id.into(),
        }
    }
}

/// `std_msgs/msg/String`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct String {
    pub data: std::string::String,
}

ros_message!(String, "std_msgs", "String", "string data\n");
