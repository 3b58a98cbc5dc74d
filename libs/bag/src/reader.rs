//! Streaming reader: one pass over the file(s), memory bounded by the largest chunk.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::{BagError, OfferedQos};

/// A topic (MCAP channel) of a bag.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicInfo {
    pub name: String,
    /// `pkg/msg/Type`.
    pub type_name: String,
    /// Message encoding (`cdr` in rosbag2 bags).
    pub encoding: String,
    /// The schema text (`ros2msg` or `ros2idl`), possibly empty.
    pub definition: String,
    /// The publishers' QoS profiles, from `offered_qos_profiles` (empty if absent).
    pub offered_qos: Vec<OfferedQos>,
}

/// One message as stored: CDR bytes with the encapsulation header.
#[derive(Debug, Clone)]
pub struct BagMessage {
    pub topic: Arc<TopicInfo>,
    /// Receive (record) time, ns since the epoch. Playback and merging order by it.
    pub log_time: u64,
    /// Send time, ns; equals `log_time` when the recorder did not know it.
    pub publish_time: u64,
    pub data: Vec<u8>,
}

impl BagMessage {
    /// Decodes the payload as `T` (the error names the type; callers add the topic).
    pub fn decode<T: metriscope_msgs::RosMessage>(&self) -> Result<T, metriscope_msgs::CdrError> {
        metriscope_msgs::from_cdr(&self.data)
    }
}

/// Counts the bytes handed to the MCAP reader, so damage can be located.
struct Counting<R> {
    inner: R,
    pos: Arc<std::sync::atomic::AtomicU64>,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.pos
            .fetch_add(n as u64, std::sync::atomic::Ordering::Relaxed);
        Ok(n)
    }
}

struct OpenFile {
    path: PathBuf,
    len: u64,
    pos: Arc<std::sync::atomic::AtomicU64>,
    messages: mcap::io::MessageReader<Counting<BufReader<File>>>,
    topics: HashMap<u16, Arc<TopicInfo>>,
    read: u64,
}

/// Streams the messages of a bag (file or rosbag2 directory) in file order. After an
/// error the iterator ends.
pub struct BagReader {
    path: PathBuf,
    files: std::vec::IntoIter<PathBuf>,
    current: Option<OpenFile>,
    failed: bool,
}

impl std::fmt::Debug for BagReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagReader")
            .field("path", &self.path)
            .finish()
    }
}

/// The storage files of a bag: the file itself, or a rosbag2 directory's files in order.
pub(crate) fn bag_files(path: &Path) -> Result<Vec<PathBuf>, BagError> {
    let meta = std::fs::metadata(path).map_err(|e| BagError::io(path, e))?;
    if meta.is_file() {
        return Ok(vec![path.to_owned()]);
    }
    let yaml = path.join("metadata.yaml");
    if yaml.is_file() {
        let text = std::fs::read_to_string(&yaml).map_err(|e| BagError::io(&yaml, e))?;
        let doc: serde_yaml::Value =
            serde_yaml::from_str(&text).map_err(|e| BagError::NotABag {
                path: yaml.clone(),
                reason: format!("metadata.yaml is not YAML: {e}"),
            })?;
        let info = &doc["rosbag2_bagfile_information"];
        let storage = info["storage_identifier"].as_str().unwrap_or("mcap");
        if storage != "mcap" {
            return Err(BagError::NotABag {
                path: path.to_owned(),
                reason: format!("storage `{storage}` is not supported (only mcap)"),
            });
        }
        if let Some(files) = info["relative_file_paths"].as_sequence() {
            let files: Vec<PathBuf> = files
                .iter()
                .filter_map(|f| f.as_str())
                .map(|f| path.join(f))
                .collect();
            if !files.is_empty() {
                return Ok(files);
            }
        }
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| BagError::io(path, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(BagError::NotABag {
            path: path.to_owned(),
            reason: "directory holds no .mcap file".into(),
        });
    }
    Ok(files)
}

fn topic_info(channel: &mcap::Channel<'_>) -> TopicInfo {
    let (type_name, definition) = match &channel.schema {
        Some(s) => (
            s.name.clone(),
            String::from_utf8_lossy(&s.data).into_owned(),
        ),
        None => (String::new(), String::new()),
    };
    TopicInfo {
        name: channel.topic.clone(),
        type_name,
        encoding: channel.message_encoding.clone(),
        definition,
        offered_qos: channel
            .metadata
            .get("offered_qos_profiles")
            .and_then(|t| OfferedQos::parse_yaml(t))
            .unwrap_or_default(),
    }
}

impl BagReader {
    /// Opens a bag. Fails now if the path does not exist or is not a bag; damage further in
    /// is reported by the iterator when it is reached.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, BagError> {
        let path = path.as_ref().to_owned();
        let files = bag_files(&path)?;
        let mut reader = Self {
            path,
            files: files.into_iter(),
            current: None,
            failed: false,
        };
        reader.open_next()?;
        Ok(reader)
    }

    /// The bag's path as given.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn open_next(&mut self) -> Result<bool, BagError> {
        let Some(path) = self.files.next() else {
            self.current = None;
            return Ok(false);
        };
        let file = File::open(&path).map_err(|e| BagError::io(&path, e))?;
        let len = file.metadata().map_err(|e| BagError::io(&path, e))?.len();
        let mut magic = [0u8; 8];
        let mut probe = File::open(&path).map_err(|e| BagError::io(&path, e))?;
        if probe.read_exact(&mut magic).is_err() || magic != *mcap::MAGIC {
            return Err(BagError::NotABag {
                path,
                reason: "no MCAP magic at the start of the file".into(),
            });
        }
        let pos = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let counting = Counting {
            inner: BufReader::with_capacity(1 << 16, file),
            pos: pos.clone(),
        };
        // Every CRC the format has is checked (a chunk's before any of its messages is
        // delivered). CRC-32 runs at GB/s, far faster than the zstd decompression every
        // chunk needs anyway. A record claiming more than 1 GiB, or 64 × the file (a
        // chunk decompresses to more than it stores), is damage, not an allocation.
        let limit = usize::try_from(len.saturating_mul(64))
            .unwrap_or(usize::MAX)
            .max(1 << 30);
        let options = mcap::sans_io::linear_reader::LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_record_length_limit(limit);
        self.current = Some(OpenFile {
            path,
            len,
            pos,
            messages: mcap::io::MessageReader::new_with_options(counting, options),
            topics: HashMap::new(),
            read: 0,
        });
        Ok(true)
    }
}

impl Iterator for BagReader {
    type Item = Result<BagMessage, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        loop {
            let cur = self.current.as_mut()?;
            match cur.messages.next() {
                Some(Ok(msg)) => {
                    cur.read += 1;
                    let topic = cur
                        .topics
                        .entry(msg.channel.id)
                        .or_insert_with(|| Arc::new(topic_info(&msg.channel)))
                        .clone();
                    return Some(Ok(BagMessage {
                        topic,
                        log_time: msg.log_time,
                        publish_time: msg.publish_time,
                        data: msg.data.into_owned(),
                    }));
                }
                Some(Err(e)) => {
                    self.failed = true;
                    // The reader's own position is past the damage (it reads ahead): the
                    // walk over the records finds the damaged one.
                    let (record, offset, reason) = match crate::damage::locate(&cur.path, cur.len) {
                        Some(d) => (d.record, d.offset, d.reason),
                        None => {
                            let consumed = cur.pos.load(std::sync::atomic::Ordering::Relaxed);
                            let reason = match e {
                                mcap::McapError::UnexpectedEof => {
                                    "file ends inside a record (truncated)".to_owned()
                                }
                                mcap::McapError::Io(io)
                                    if io.kind() == std::io::ErrorKind::UnexpectedEof =>
                                {
                                    "file ends inside a record (truncated)".to_owned()
                                }
                                other => other.to_string(),
                            };
                            ("record".to_owned(), consumed.min(cur.len), reason)
                        }
                    };
                    return Some(Err(BagError::Damaged {
                        path: cur.path.clone(),
                        offset,
                        file_len: cur.len,
                        messages_read: cur.read,
                        record,
                        reason,
                    }));
                }
                None => match self.open_next() {
                    Ok(true) => continue,
                    Ok(false) => return None,
                    Err(e) => {
                        self.failed = true;
                        return Some(Err(e));
                    }
                },
            }
        }
    }
}
