//! `metadata.yaml` in rosbag2's version-5 (Humble) layout, which Humble and Jazzy tooling and the
//! Python readers all accept, and the QoS string shared by it and the MCAP channels.

use serde::{Deserialize, Serialize};

/// The largest metadata.yaml read, bytes (one of a bag with a thousand topics is ~1 MB).
pub const SIZE_LIMIT: usize = mountsim_model::config::yaml::MAX_BYTES;

/// The offered QoS written for every topic, in Humble's integer enums (reliable, volatile, keep last
/// 100, infinite durations). The same text goes into metadata.yaml and each channel's metadata:
/// rosbags pairs them only when they are equal.
pub const OFFERED_QOS: &str = "- history: 1
  depth: 100
  reliability: 1
  durability: 2
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 9223372036
    nsec: 854775807
  liveliness: 1
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Nanoseconds {
    pub nanoseconds: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartingTime {
    pub nanoseconds_since_epoch: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TopicMetadata {
    pub name: String,
    #[serde(rename = "type")]
    pub type_name: String,
    pub serialization_format: String,
    /// Humble (version 5–8) writes the profiles as one YAML string, Jazzy (version 9) as a YAML
    /// sequence: either reads, kept as YAML text.
    #[serde(default, deserialize_with = "yaml_text")]
    pub offered_qos_profiles: String,
}

fn yaml_text<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<String, D::Error> {
    match serde_json::Value::deserialize(deserializer)? {
        serde_json::Value::String(s) => Ok(s),
        serde_json::Value::Null => Ok(String::new()),
        other => mountsim_model::config::yaml::to_string(&other).map_err(serde::de::Error::custom),
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TopicCount {
    pub topic_metadata: TopicMetadata,
    pub message_count: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FileInfo {
    pub path: String,
    pub starting_time: StartingTime,
    pub duration: Nanoseconds,
    pub message_count: u64,
}

impl FileInfo {
    /// A file of `message_count` messages logged over [start, end] ns (zeros when empty).
    pub fn new(path: &str, start: u64, end: u64, message_count: u64) -> FileInfo {
        let (start, duration) = if message_count == 0 {
            (0, 0)
        } else {
            (start, end - start)
        };
        FileInfo {
            path: path.to_string(),
            starting_time: StartingTime {
                nanoseconds_since_epoch: start,
            },
            duration: Nanoseconds {
                nanoseconds: duration,
            },
            message_count,
        }
    }
}

/// The fields of `rosbag2_bagfile_information` (version 5; later versions' extra keys are ignored
/// when reading).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BagInfo {
    pub version: u32,
    pub storage_identifier: String,
    pub duration: Nanoseconds,
    pub starting_time: StartingTime,
    pub message_count: u64,
    pub topics_with_message_count: Vec<TopicCount>,
    #[serde(default)]
    pub compression_format: String,
    #[serde(default)]
    pub compression_mode: String,
    pub relative_file_paths: Vec<String>,
    #[serde(default)]
    pub files: Vec<FileInfo>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetadataFile {
    pub rosbag2_bagfile_information: BagInfo,
}

impl BagInfo {
    /// Metadata for one file whose messages span [start, end] ns, with per-topic counts.
    pub fn single_file(file: &str, start: u64, end: u64, topics: Vec<TopicCount>) -> BagInfo {
        let message_count = topics.iter().map(|t| t.message_count).sum();
        BagInfo::from_files(vec![FileInfo::new(file, start, end, message_count)], topics)
    }

    /// Metadata for a bag of several files (a split bag), in their order.
    pub fn from_files(files: Vec<FileInfo>, topics: Vec<TopicCount>) -> BagInfo {
        let message_count = topics.iter().map(|t| t.message_count).sum();
        let with_messages = || files.iter().filter(|f| f.message_count > 0);
        let start = with_messages()
            .map(|f| f.starting_time.nanoseconds_since_epoch)
            .min()
            .unwrap_or(0);
        let end = with_messages()
            .map(|f| f.starting_time.nanoseconds_since_epoch + f.duration.nanoseconds)
            .max()
            .unwrap_or(0);
        BagInfo {
            version: 5,
            storage_identifier: "mcap".to_string(),
            duration: Nanoseconds {
                nanoseconds: end - start,
            },
            starting_time: StartingTime {
                nanoseconds_since_epoch: start,
            },
            message_count,
            topics_with_message_count: topics,
            compression_format: String::new(),
            compression_mode: String::new(),
            relative_file_paths: files.iter().map(|f| f.path.clone()).collect(),
            files,
        }
    }

    pub fn to_yaml(&self) -> String {
        let file = MetadataFile {
            rosbag2_bagfile_information: self.clone(),
        };
        mountsim_model::config::yaml::to_string(&file).unwrap_or_default()
    }
}
