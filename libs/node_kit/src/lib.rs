//! What every metriscope node shares: `--ros-args` parsing and remapping, typed
//! parameters from params files and `-p`, QoS presets, a DDS context that honours the ROS 2
//! environment and defaults to localhost only, clean shutdown on SIGINT/SIGTERM, and an
//! offline mode over bags that every node gets for free ([`run_main`]).

pub mod dds;
pub mod names;
pub mod node;
pub mod params;
pub mod ros_args;
pub mod shutdown;

pub use dds::{DdsConfig, DiscoveryRange, Qos, new_node, spawn_spinner};
pub use node::{
    Clock, ErrorCounter, Node, Publisher, RunSummary, init_logging, run_main, run_with_args,
    run_with_config, run_with_shutdown,
};
pub use params::{FromParam, ParamValue, Params};
pub use ros_args::{RosArgs, split_args};
pub use shutdown::Shutdown;
