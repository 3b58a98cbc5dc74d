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
    /// The bag is damaged (truncated, corrupt record, bad CRC). Everything before `offset`
    /// was delivered.
    #[error(
        "{path}: damaged at byte {offset} of {file_len} ({reason}); {messages_read} messages before it were read"
    )]
    Damaged {
        path: PathBuf,
        offset: u64,
        file_len: u64,
        messages_read: u64,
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
