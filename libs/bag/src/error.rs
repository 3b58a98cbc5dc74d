use std::path::PathBuf;

/// What can go wrong with a bag.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The bag is damaged (truncated, corrupt record, bad CRC). Every message of the
    /// records before the damaged `record`, which starts at `offset`, was delivered.
    #[error(
        "{path}: damaged at byte {offset} of {file_len}, in the {record} record there: {reason}; {messages_read} messages before it were read"
    )]
    Damaged {
        path: PathBuf,
        /// Where the damaged record starts (its opcode byte).
        offset: u64,
        file_len: u64,
        messages_read: u64,
        /// Its kind: `chunk`, `schema`, `channel`, `data end`, … (`record` when unknown).
        record: String,
        reason: String,
    },
    /// A message whose payload does not decode as its topic's type (the container is
    /// intact; `bag info` checks every message of a type it knows).
    #[error(
        "{path}: message {index} (log time {log_time} ns) on `{topic}` does not decode: {reason}"
    )]
    BadMessage {
        path: PathBuf,
        topic: String,
        /// Its place in the bag, from 0.
        index: u64,
        log_time: u64,
        reason: String,
    },
    #[error("{path}: not a rosbag2 bag: {reason}")]
    NotABag { path: PathBuf, reason: String },
    #[error("{path}: topic `{topic}`: {reason}")]
    Topic {
        path: PathBuf,
        topic: String,
        reason: String,
    },
    #[error("{path}: cannot write: {reason}")]
    Write { path: PathBuf, reason: String },
}

impl BagError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}
