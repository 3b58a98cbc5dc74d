//! Exact serde mirrors of the ROS 2 messages metriscope puts on the wire and in bags.
//!
//! Field order equals wire order (XCDR1, as rmw and rosbag2 use); every `uint8[]` is
//! `serde_bytes` so it (de)serialises as one block; `geometry_msgs/Quaternion` defaults to
//! w = 1 as its `.msg` says. Each type knows its ROS type name and its `ros2msg` definition
//! ([`RosMessage`]); [`full_definition`] appends dependencies exactly as rosbag2 does, so
//! the schema records of our bags are what `ros2 bag record` writes.

mod builtin_interfaces_msgs;
pub mod cdr;
mod definition;
mod geometry_msgs_msgs;
pub mod image_convert;
mod metriscope_msgs_msgs;
#[cfg(feature = "nalgebra")]
pub mod pose_convert;
mod rosgraph_msgs_msgs;
#[cfg(feature = "samples")]
pub mod samples;
mod sensor_msgs_msgs;
mod std_msgs_msgs;
pub mod surfel_cloud;
mod tf2_msgs_msgs;

pub use cdr::{CdrError, from_cdr, to_cdr};
pub use definition::{DefinitionError, full_definition, known_definition};

/// `builtin_interfaces` package.
pub mod builtin_interfaces {
    pub use crate::builtin_interfaces_msgs::*;
}
/// `std_msgs` package.
pub mod std_msgs {
    pub use crate::std_msgs_msgs::*;
}
/// `sensor_msgs` package.
pub mod sensor_msgs {
    pub use crate::sensor_msgs_msgs::*;
}
/// `geometry_msgs` package.
pub mod geometry_msgs {
    pub use crate::geometry_msgs_msgs::*;
}
/// `tf2_msgs` package.
pub mod tf2_msgs {
    pub use crate::tf2_msgs_msgs::*;
}
/// `rosgraph_msgs` package.
pub mod rosgraph_msgs {
    pub use crate::rosgraph_msgs_msgs::*;
}
/// The project's own messages (`metriscope_msgs`).
pub mod metriscope_msgs {
    pub use crate::metriscope_msgs_msgs::*;
}

/// A ROS 2 message type: its name and its `.msg` definition.
pub trait RosMessage:
    serde::Serialize + serde::de::DeserializeOwned + Clone + std::fmt::Debug + PartialEq + 'static
{
    /// Package, e.g. `sensor_msgs`.
    const PACKAGE: &'static str;
    /// Type name inside the package, e.g. `Image`.
    const NAME: &'static str;
    /// The `.msg` text of this type alone (no dependencies).
    const DEFINITION: &'static str;

    /// Full ROS 2 type name as bags and tools spell it, e.g. `sensor_msgs/msg/Image`.
    fn type_name() -> String {
        format!("{}/msg/{}", Self::PACKAGE, Self::NAME)
    }

    /// The `ros2msg` schema text with dependencies appended as rosbag2 does.
    fn full_definition() -> String {
        // Every RosMessage is in the table of known definitions (checked by a test), so
        // this cannot fail for a type of this crate.
        full_definition(&Self::type_name()).unwrap_or_else(|_| Self::DEFINITION.to_owned())
    }
}

/// Implements [`RosMessage`] (and `ros2_client::Message` with the `dds` feature).
macro_rules! ros_message {
    ($t:ty, $pkg:literal, $name:literal, $def:expr) => {
        impl $crate::RosMessage for $t {
            const PACKAGE: &'static str = $pkg;
            const NAME: &'static str = $name;
            const DEFINITION: &'static str = $def;
        }
        #[cfg(feature = "dds")]
        impl ros2_client::Message for $t {}
    };
}
pub(crate) use ros_message;

/// Calls `$m!(Type)` for every message type this crate knows, so tools that must handle
/// "any known type" (record, play, schema tables) list them in one place.
#[macro_export]
macro_rules! for_each_message_type {
    ($m:ident) => {
        $m!($crate::builtin_interfaces::Time);
        $m!($crate::std_msgs::Header);
        $m!($crate::std_msgs::String);
        $m!($crate::sensor_msgs::Image);
        $m!($crate::sensor_msgs::RegionOfInterest);
        $m!($crate::sensor_msgs::CameraInfo);
        $m!($crate::sensor_msgs::JointState);
        $m!($crate::sensor_msgs::PointField);
        $m!($crate::sensor_msgs::PointCloud2);
        $m!($crate::geometry_msgs::Point);
        $m!($crate::geometry_msgs::Vector3);
        $m!($crate::geometry_msgs::Quaternion);
        $m!($crate::geometry_msgs::Pose);
        $m!($crate::geometry_msgs::PoseStamped);
        $m!($crate::geometry_msgs::Transform);
        $m!($crate::geometry_msgs::TransformStamped);
        $m!($crate::tf2_msgs::TFMessage);
        $m!($crate::rosgraph_msgs::Clock);
        $m!($crate::metriscope_msgs::ScaleEstimate);
    };
}

/// Whether `bytes` decode as the known type `type_name` (`pkg/msg/Type`): None for a type
/// this crate does not know, else the decode result (a short or malformed CDR payload is
/// an error naming the type).
pub fn check_cdr(type_name: &str, bytes: &[u8]) -> Option<Result<(), CdrError>> {
    macro_rules! check {
        ($t:ty) => {
            if <$t as RosMessage>::type_name() == type_name {
                return Some(from_cdr::<$t>(bytes).map(|_| ()));
            }
        };
    }
    for_each_message_type!(check);
    None
}

/// Full type names (`pkg/msg/Type`) of every message type this crate knows.
pub fn known_type_names() -> Vec<String> {
    let mut names = Vec::new();
    macro_rules! push {
        ($t:ty) => {
            names.push(<$t as RosMessage>::type_name());
        };
    }
    for_each_message_type!(push);
    names
}
