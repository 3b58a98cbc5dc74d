//! The workspace's pipeline tests (`tests/*.rs`): cores of several nodes run together on
//! simulated sequences, as the recorded-bag regression tests of the design will. No code
//! of its own: each node's tests stay in its crate. `tests/live_graph.rs` and
//! `tests/offline_graph.rs` run the whole graph from the built binaries.
