//! Reading any rosbag2 MCAP bag as a stream: a bag directory (its metadata.yaml lists the files; a
//! directory without one is scanned for `.mcap` files) or a single `.mcap` file. Records are read
//! through a fixed-size window, so memory stays flat however long the bag.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::metadata::{BagInfo, MetadataFile};
use super::BagError;

/// One message as stored.
#[derive(Debug, Clone, Copy)]
pub struct MessageRef<'a> {
    pub channel: &'a Channel,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: &'a [u8],
}

impl MessageRef<'_> {
    pub fn topic(&self) -> &str {
        &self.channel.topic
    }

    /// Schema name, e.g. `geometry_msgs/msg/WrenchStamped`.
    pub fn type_name(&self) -> &str {
        &self.channel.schema.name
    }
}

/// A schema record.
#[derive(Debug, Clone, Default)]
pub struct Schema {
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

/// A channel record with its schema.
#[derive(Debug, Clone)]
pub struct Channel {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
    pub schema: Schema,
}

/// What a pass over a file saw besides messages.
#[derive(Debug, Clone, Default)]
pub struct FileSummary {
    pub profile: String,
    pub library: String,
    /// MCAP metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Messages delivered.
    pub messages: u64,
    /// In lenient mode: why reading stopped early (a truncated or damaged tail).
    pub stopped_early: Option<String>,
}

/// A bag on disk.
#[derive(Debug, Clone)]
pub struct Bag {
    pub path: PathBuf,
    pub files: Vec<PathBuf>,
    /// Its metadata.yaml, when it has one.
    pub info: Option<BagInfo>,
}

impl Bag {
    pub fn open(path: &Path) -> Result<Bag, BagError> {
        let io = |e| BagError::io(path, e);
        if path.is_file() {
            return Ok(Bag {
                path: path.to_path_buf(),
                files: vec![path.to_path_buf()],
                info: None,
            });
        }
        if !path.is_dir() {
            return Err(BagError::io(
                path,
                std::io::Error::new(std::io::ErrorKind::NotFound, "no such bag"),
            ));
        }
        let metadata = path.join("metadata.yaml");
        if metadata.exists() {
            let text =
                std::fs::read_to_string(&metadata).map_err(|e| BagError::io(&metadata, e))?;
            let file: MetadataFile =
                serde_yaml::from_str(&text).map_err(|e| BagError::Metadata {
                    path: metadata.clone(),
                    message: e.to_string(),
                })?;
            let info = file.rosbag2_bagfile_information;
            let files = info
                .relative_file_paths
                .iter()
                .map(|p| path.join(Path::new(p).file_name().unwrap_or_default()))
                .collect();
            return Ok(Bag {
                path: path.to_path_buf(),
                files,
                info: Some(info),
            });
        }
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(io)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(BagError::NotABag(path.to_path_buf()));
        }
        Ok(Bag {
            path: path.to_path_buf(),
            files,
            info: None,
        })
    }

    /// Streams every message of every file, in file order, to `visit`.
    pub fn for_each_message(
        &self,
        mut visit: impl FnMut(MessageRef<'_>) -> Result<(), BagError>,
    ) -> Result<Vec<FileSummary>, BagError> {
        self.files
            .iter()
            .map(|f| read_file(f, false, &mut visit))
            .collect()
    }

    /// The MCAP metadata records of the first file (a pass over the whole file).
    pub fn metadata(&self) -> Result<BTreeMap<String, BTreeMap<String, String>>, BagError> {
        match self.files.first() {
            Some(f) => Ok(read_file(f, true, &mut |_| Ok(()))?.metadata),
            None => Ok(BTreeMap::new()),
        }
    }
}

/// Reads one MCAP file from start to end. With `lenient`, a truncated or damaged tail ends the pass
/// (recorded in [`FileSummary::stopped_early`]) instead of failing it, and a chunk is delivered only
/// once its CRC has been checked whole — what recovery after a crash needs.
pub fn read_file(
    path: &Path,
    lenient: bool,
    visit: &mut dyn FnMut(MessageRef<'_>) -> Result<(), BagError>,
) -> Result<FileSummary, BagError> {
    let mut file = File::open(path).map_err(|e| BagError::io(path, e))?;
    let options = LinearReaderOptions::default()
        .with_skip_end_magic(lenient)
        .with_prevalidate_chunk_crcs(lenient)
        .with_record_length_limit(1 << 30);
    let mut reader = LinearReader::new_with_options(options);
    let mut schemas: HashMap<u16, Schema> = HashMap::new();
    let mut channels: HashMap<u16, Channel> = HashMap::new();
    let mut summary = FileSummary::default();
    let mut at_eof = false;
    while let Some(event) = reader.next_event() {
        let event = match event {
            Ok(e) => e,
            Err(e) if lenient => {
                summary.stopped_early = Some(e.to_string());
                break;
            }
            Err(e) => return Err(BagError::mcap(path, e)),
        };
        match event {
            LinearReadEvent::ReadRequest(need) => {
                if at_eof {
                    // The reader wants more than the file has: a truncated file.
                    let message = "the file ends inside a record (truncated)".to_string();
                    if lenient {
                        summary.stopped_early = Some(message);
                        break;
                    }
                    return Err(BagError::Corrupt {
                        path: path.to_path_buf(),
                        message,
                    });
                }
                let read = file
                    .read(reader.insert(need))
                    .map_err(|e| BagError::io(path, e))?;
                at_eof = read == 0;
                reader.notify_read(read);
            }
            LinearReadEvent::Record { opcode, data } => {
                let record = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(e) if lenient => {
                        summary.stopped_early = Some(e.to_string());
                        break;
                    }
                    Err(e) => return Err(BagError::mcap(path, e)),
                };
                match record {
                    Record::Header(h) => {
                        summary.profile = h.profile;
                        summary.library = h.library;
                    }
                    Record::Schema { header, data } => {
                        let schema = Schema {
                            name: header.name,
                            encoding: header.encoding,
                            data: data.into_owned(),
                        };
                        schemas.insert(header.id, schema);
                    }
                    Record::Channel(c) => {
                        let schema = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                        let channel = Channel {
                            id: c.id,
                            topic: c.topic,
                            message_encoding: c.message_encoding,
                            metadata: c.metadata,
                            schema,
                        };
                        channels.insert(c.id, channel);
                    }
                    Record::Message { header, data } => {
                        let channel =
                            channels
                                .get(&header.channel_id)
                                .ok_or_else(|| BagError::Corrupt {
                                    path: path.to_path_buf(),
                                    message: format!(
                                        "message on unknown channel {}",
                                        header.channel_id
                                    ),
                                })?;
                        visit(MessageRef {
                            channel,
                            log_time: header.log_time,
                            publish_time: header.publish_time,
                            data: &data,
                        })?;
                        summary.messages += 1;
                    }
                    Record::Metadata(m) => {
                        summary.metadata.insert(m.name, m.metadata);
                    }
                    Record::Footer(_) => break,
                    _ => {}
                }
            }
        }
    }
    Ok(summary)
}
