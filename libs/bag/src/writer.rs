//! rosbag2-exact MCAP writer.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use metriscope_msgs::RosMessage;

use crate::{BagError, MESSAGE_ENCODING, OfferedQos, PROFILE, SCHEMA_ENCODING};

/// Handle of a topic added to a [`BagWriter`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TopicId(usize);

/// Writer settings. Defaults follow rosbag2's `zstd_small`-like preset.
#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// zstd level (rosbag2's default is 1, "fast"; 3 is zstd's default).
    pub zstd_level: u32,
    /// Target uncompressed chunk size in bytes.
    pub chunk_size: u64,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            zstd_level: 3,
            chunk_size: 4 << 20,
        }
    }
}

struct Topic {
    name: String,
    type_name: String,
    qos: Vec<OfferedQos>,
    channel: u16,
    count: u64,
    sequence: u32,
}

/// Writes a bag: a single `.mcap` file when the path ends in `.mcap`, else a rosbag2
/// directory (`PATH/metadata.yaml` + `PATH/<name>_0.mcap`) as `ros2 bag record -o PATH`.
/// Finishing (explicitly, or on drop) writes the summary, the `rosbag2` metadata record
/// and `metadata.yaml`; a bag that was never finished (process killed) is still readable
/// up to its last complete chunk.
pub struct BagWriter {
    path: PathBuf,
    mcap_path: PathBuf,
    dir: Option<PathBuf>,
    mcap: Option<mcap::Writer<BufWriter<File>>>,
    topics: Vec<Topic>,
    by_name: HashMap<String, TopicId>,
    schemas: HashMap<String, u16>,
    start: Option<u64>,
    end: u64,
}

impl std::fmt::Debug for BagWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagWriter")
            .field("path", &self.path)
            .finish()
    }
}

impl BagWriter {
    /// Creates the bag with default options. An existing file is replaced; an existing
    /// directory is refused (as `ros2 bag record` does).
    pub fn create(path: impl AsRef<Path>) -> Result<Self, BagError> {
        Self::with_options(path, WriterOptions::default())
    }

    pub fn with_options(path: impl AsRef<Path>, opts: WriterOptions) -> Result<Self, BagError> {
        let path = path.as_ref().to_owned();
        let (mcap_path, dir) = if path.extension().is_some_and(|e| e == "mcap") {
            if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
                std::fs::create_dir_all(parent).map_err(|e| BagError::io(parent, e))?;
            }
            (path.clone(), None)
        } else {
            if path.exists() {
                return Err(BagError::Write {
                    path,
                    reason: "output directory already exists".into(),
                });
            }
            std::fs::create_dir_all(&path).map_err(|e| BagError::io(&path, e))?;
            let stem = path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "bag".into());
            (path.join(format!("{stem}_0.mcap")), Some(path.clone()))
        };
        let file = File::create(&mcap_path).map_err(|e| BagError::io(&mcap_path, e))?;
        let mcap = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(concat!("metriscope_bag ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(opts.zstd_level)
            .chunk_size(Some(opts.chunk_size))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| BagError::Write {
                path: mcap_path.clone(),
                reason: e.to_string(),
            })?;
        Ok(Self {
            path,
            mcap_path,
            dir,
            mcap: Some(mcap),
            topics: Vec::new(),
            by_name: HashMap::new(),
            schemas: HashMap::new(),
            start: None,
            end: 0,
        })
    }

    /// The path given at creation.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn err(&self, e: impl std::fmt::Display) -> BagError {
        BagError::Write {
            path: self.mcap_path.clone(),
            reason: e.to_string(),
        }
    }

    fn writer(&mut self) -> Result<&mut mcap::Writer<BufWriter<File>>, BagError> {
        let path = self.mcap_path.clone();
        self.mcap.as_mut().ok_or(BagError::Write {
            path,
            reason: "bag already finished".into(),
        })
    }

    /// Adds a topic (idempotent for the same name and type). `definition` is the full
    /// `ros2msg` text.
    pub fn add_topic(
        &mut self,
        name: &str,
        type_name: &str,
        definition: &str,
        qos: &[OfferedQos],
    ) -> Result<TopicId, BagError> {
        if let Some(&id) = self.by_name.get(name) {
            let existing = &self.topics[id.0];
            if existing.type_name != type_name {
                return Err(BagError::Topic {
                    path: self.path.clone(),
                    topic: name.to_owned(),
                    reason: format!(
                        "already written with type {}, now {type_name}",
                        existing.type_name
                    ),
                });
            }
            return Ok(id);
        }
        let schema = match self.schemas.get(type_name) {
            Some(&s) => s,
            None => {
                let s = self
                    .writer()?
                    .add_schema(type_name, SCHEMA_ENCODING, definition.as_bytes())
                    .map_err(|e| self.err(e))?;
                self.schemas.insert(type_name.to_owned(), s);
                s
            }
        };
        let mut metadata = BTreeMap::new();
        metadata.insert("offered_qos_profiles".to_owned(), OfferedQos::to_yaml(qos));
        // rosbag2 writes the REP-2011 hash here; it may be empty.
        metadata.insert("topic_type_hash".to_owned(), String::new());
        let channel = self
            .writer()?
            .add_channel(schema, name, MESSAGE_ENCODING, &metadata)
            .map_err(|e| self.err(e))?;
        let id = TopicId(self.topics.len());
        self.topics.push(Topic {
            name: name.to_owned(),
            type_name: type_name.to_owned(),
            qos: qos.to_vec(),
            channel,
            count: 0,
            sequence: 0,
        });
        self.by_name.insert(name.to_owned(), id);
        Ok(id)
    }

    /// Adds a topic of a known message type.
    pub fn add_topic_of<T: RosMessage>(
        &mut self,
        name: &str,
        qos: &[OfferedQos],
    ) -> Result<TopicId, BagError> {
        self.add_topic(name, &T::type_name(), &T::full_definition(), qos)
    }

    /// The topic id of a topic already added.
    pub fn topic_id(&self, name: &str) -> Option<TopicId> {
        self.by_name.get(name).copied()
    }

    /// Writes CDR bytes (with encapsulation header). Times in ns since the epoch.
    pub fn write_raw(
        &mut self,
        topic: TopicId,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), BagError> {
        let t = self
            .topics
            .get_mut(topic.0)
            .ok_or_else(|| BagError::Write {
                path: self.mcap_path.clone(),
                reason: format!("unknown topic id {}", topic.0),
            })?;
        t.count += 1;
        t.sequence = t.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: t.channel,
            sequence: t.sequence,
            log_time,
            publish_time,
        };
        self.start = Some(self.start.map_or(log_time, |s| s.min(log_time)));
        self.end = self.end.max(log_time);
        let path = self.mcap_path.clone();
        self.writer()?
            .write_to_known_channel(&header, data)
            .map_err(|e| BagError::Write {
                path,
                reason: e.to_string(),
            })
    }

    /// Serialises and writes a message; the topic is added with `qos` on first use.
    pub fn write<T: RosMessage>(
        &mut self,
        topic: &str,
        log_time: u64,
        msg: &T,
        qos: OfferedQos,
    ) -> Result<(), BagError> {
        let id = self.add_topic_of::<T>(topic, &[qos])?;
        let data = metriscope_msgs::to_cdr(msg).map_err(|e| self.err(e))?;
        self.write_raw(id, log_time, log_time, &data)
    }

    /// Messages written so far.
    pub fn message_count(&self) -> u64 {
        self.topics.iter().map(|t| t.count).sum()
    }

    /// rosbag2's `rosbag2_bagfile_information` YAML for what was written (version 8: the
    /// QoS list is one YAML string, with integer enums).
    fn metadata_yaml(&self) -> String {
        let start = self.start.unwrap_or(0);
        let duration = self.end.saturating_sub(start);
        let file_name = self
            .mcap_path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let count = self.message_count();
        let info = meta::Info {
            rosbag2_bagfile_information: meta::Bagfile {
                version: 8,
                storage_identifier: "mcap",
                duration: meta::Duration {
                    nanoseconds: duration,
                },
                starting_time: meta::Start {
                    nanoseconds_since_epoch: start,
                },
                message_count: count,
                topics_with_message_count: self
                    .topics
                    .iter()
                    .map(|t| meta::TopicCount {
                        topic_metadata: meta::TopicMetadata {
                            name: t.name.clone(),
                            type_name: t.type_name.clone(),
                            serialization_format: "cdr",
                            offered_qos_profiles: OfferedQos::to_yaml(&t.qos),
                            type_description_hash: String::new(),
                        },
                        message_count: t.count,
                    })
                    .collect(),
                compression_format: "",
                compression_mode: "",
                relative_file_paths: vec![file_name.clone()],
                files: vec![meta::FileInfo {
                    path: file_name,
                    starting_time: meta::Start {
                        nanoseconds_since_epoch: start,
                    },
                    duration: meta::Duration {
                        nanoseconds: duration,
                    },
                    message_count: count,
                }],
                custom_data: None,
                ros_distro: "jazzy",
            },
        };
        serde_yaml::to_string(&info).unwrap_or_default()
    }

    /// Writes the summary, footer, embedded metadata and (for directories)
    /// `metadata.yaml`. Returns the number of messages written.
    pub fn finish(mut self) -> Result<u64, BagError> {
        self.close()
    }

    /// [`Self::finish`] through a reference (for writers shared by handles); later writes
    /// fail. Idempotent.
    pub fn close(&mut self) -> Result<u64, BagError> {
        if self.mcap.is_none() {
            return Ok(self.message_count());
        }
        let yaml = self.metadata_yaml();
        let mut meta = BTreeMap::new();
        meta.insert("serialized_metadata".to_owned(), yaml.clone());
        let record = mcap::records::Metadata {
            name: "rosbag2".into(),
            metadata: meta,
        };
        let path = self.mcap_path.clone();
        let mut writer = self.mcap.take().ok_or_else(|| self.err("finished twice"))?;
        let result = writer
            .write_metadata(&record)
            .and_then(|_| writer.finish().map(|_| ()))
            .map_err(|e| BagError::Write {
                path: path.clone(),
                reason: e.to_string(),
            });
        let inner = writer.into_inner();
        result?;
        inner
            .into_inner()
            .map_err(|e| BagError::io(&path, e.into_error()))?
            .sync_all()
            .map_err(|e| BagError::io(&path, e))?;
        if let Some(dir) = &self.dir {
            let yaml_path = dir.join("metadata.yaml");
            std::fs::write(&yaml_path, yaml).map_err(|e| BagError::io(&yaml_path, e))?;
        }
        Ok(self.message_count())
    }
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        if self.mcap.is_some()
            && let Err(e) = self.close()
        {
            log::error!("{e}");
        }
    }
}

/// The layout of rosbag2's `metadata.yaml` (`rosbag2_storage/yaml.hpp`).
mod meta {
    use serde::Serialize;

    #[derive(Serialize)]
    pub struct Info {
        pub rosbag2_bagfile_information: Bagfile,
    }
    #[derive(Serialize)]
    pub struct Bagfile {
        pub version: u32,
        pub storage_identifier: &'static str,
        pub duration: Duration,
        pub starting_time: Start,
        pub message_count: u64,
        pub topics_with_message_count: Vec<TopicCount>,
        pub compression_format: &'static str,
        pub compression_mode: &'static str,
        pub relative_file_paths: Vec<String>,
        pub files: Vec<FileInfo>,
        pub custom_data: Option<()>,
        pub ros_distro: &'static str,
    }
    #[derive(Serialize)]
    pub struct Duration {
        pub nanoseconds: u64,
    }
    #[derive(Serialize)]
    pub struct Start {
        pub nanoseconds_since_epoch: u64,
    }
    #[derive(Serialize)]
    pub struct TopicCount {
        pub topic_metadata: TopicMetadata,
        pub message_count: u64,
    }
    #[derive(Serialize)]
    pub struct TopicMetadata {
        pub name: String,
        #[serde(rename = "type")]
        pub type_name: String,
        pub serialization_format: &'static str,
        pub offered_qos_profiles: String,
        pub type_description_hash: String,
    }
    #[derive(Serialize)]
    pub struct FileInfo {
        pub path: String,
        pub starting_time: Start,
        pub duration: Duration,
        pub message_count: u64,
    }
}
