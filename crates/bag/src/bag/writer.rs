//! Writing a rosbag2 bag: `DIR/metadata.yaml` + `DIR/<DIR>_0.mcap` (profile `ros2`, `ros2msg` schemas,
//! CDR messages, zstd chunks with message indexes, statistics and summary).

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use super::metadata::{BagInfo, TopicCount, TopicMetadata, OFFERED_QOS};
use super::reader::read_metadata_yaml;
use super::reserve::{Reserve, ReservedFile};
use super::BagError;
use crate::msg::schema::{ros2msg, WRENCH_STAMPED};
use crate::msg::WrenchStamped;
use mountsim_plant::excitation::Wrench;

/// What every bag we write names as its writer (fixed, so identical runs give identical files).
pub const LIBRARY: &str = concat!("mountsim ", env!("CARGO_PKG_VERSION"));

/// Index of a topic added with [`BagWriter::add_topic`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicId(usize);

#[derive(Debug)]
struct Topic {
    name: String,
    channel: u16,
    count: u64,
}

/// An open recording. Messages must be written in stamp order (log_time = stamp).
pub struct BagWriter {
    dir: PathBuf,
    file_name: String,
    mcap: Option<mcap::Writer<BufWriter<ReservedFile>>>,
    /// Low when the file system refused more space: the bag must be closed now.
    reserve: std::sync::Arc<Reserve>,
    schema: u16,
    topics: Vec<Topic>,
    bounds: Option<(u64, u64)>,
    payload: Vec<u8>,
}

/// How every MCAP file we write is written (recordings and recovered bags alike).
pub(crate) fn write_options() -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .profile("ros2")
        .library(LIBRARY)
        .compression(Some(mcap::Compression::Zstd))
        // zstd's fastest level: recording must cost little next to the simulation.
        .compression_level(1)
        // Single-threaded compression: the same run gives the same bytes on any machine.
        .compression_threads(0)
}

/// The name a bag derives from its path: the last component, or `bag` where there is none to use
/// (`.`, `..`, not UTF-8).
pub(crate) fn bag_name(path: &Path, component: fn(&Path) -> Option<&std::ffi::OsStr>) -> &str {
    component(path)
        .and_then(|n| n.to_str())
        .filter(|n| !n.is_empty() && *n != "." && *n != "..")
        .unwrap_or("bag")
}

/// The bag's file name inside DIR: rosbag2 names it after the folder, `DIR_0.mcap`.
pub fn file_name_for(dir: &Path) -> String {
    format!("{}_0.mcap", bag_name(dir, Path::file_name))
}

/// The files `--force` may delete to replace the bag in `dir`: its metadata.yaml and the MCAP
/// files it lists, when that is all the folder holds. Anything else is refused with the reason:
/// a folder is replaced only when it is a rosbag2 bag this reader can open.
fn replaceable_bag(dir: &Path) -> Result<Vec<PathBuf>, Unreplaceable> {
    let metadata = dir.join("metadata.yaml");
    if !metadata.is_file() {
        return Err(Unreplaceable::NoMetadata);
    }
    let info = read_metadata_yaml(&metadata).map_err(|e| Unreplaceable::Metadata(Box::new(e)))?;
    let mut files = vec![metadata];
    for name in &info.relative_file_paths {
        let plain = Path::new(name).file_name().map(Path::new);
        if plain != Some(Path::new(name)) {
            return Err(Unreplaceable::NotInIt(name.clone()));
        }
        let path = dir.join(name);
        let meta = fs::symlink_metadata(&path).map_err(|source| Unreplaceable::Io {
            name: name.clone(),
            source,
        })?;
        let mut magic = [0u8; 8];
        let is_mcap = meta.is_file()
            && File::open(&path)
                .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut magic))
                .is_ok()
            && magic == mcap::MAGIC;
        if !is_mcap {
            return Err(Unreplaceable::NotMcap(name.clone()));
        }
        files.push(path);
    }
    let listing = |source| Unreplaceable::Io {
        name: ".".into(),
        source,
    };
    for entry in fs::read_dir(dir).map_err(listing)? {
        let path = entry.map_err(listing)?.path();
        if !files.contains(&path) {
            let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
            return Err(Unreplaceable::Unlisted(name.unwrap_or_default()));
        }
    }
    Ok(files)
}

/// Why a folder is not a bag that `--force` may replace ([`BagError::NotReplaceable`]).
#[derive(Debug, thiserror::Error)]
pub enum Unreplaceable {
    #[error(
        "it has no metadata.yaml, so it is not a finished bag (a crashed recording can be \
         rebuilt with `mountsim bag recover`)"
    )]
    NoMetadata,
    #[error("its {0}")]
    Metadata(#[source] Box<BagError>),
    #[error("its metadata.yaml lists `{0}`, which is not a file in it")]
    NotInIt(String),
    #[error("`{name}`: {source}")]
    Io {
        name: String,
        #[source]
        source: std::io::Error,
    },
    #[error("`{0}`, which its metadata.yaml lists, is not an MCAP file")]
    NotMcap(String),
    #[error("it holds `{0}`, which its metadata.yaml does not list")]
    Unlisted(String),
}

impl BagWriter {
    /// Creates DIR (which must not exist, or be empty, unless `overwrite` and it holds a bag).
    pub fn create(dir: &Path, overwrite: bool) -> Result<BagWriter, BagError> {
        let io = |e: std::io::Error| BagError::io(dir, e);
        if dir.exists() {
            let empty = fs::read_dir(dir).map_err(io)?.next().is_none();
            if !empty {
                if !overwrite {
                    return Err(BagError::Exists(dir.to_path_buf()));
                }
                let files = replaceable_bag(dir).map_err(|why| BagError::NotReplaceable {
                    path: dir.to_path_buf(),
                    why,
                })?;
                for file in files {
                    fs::remove_file(&file).map_err(|e| BagError::io(&file, e))?;
                }
            }
        }
        fs::create_dir_all(dir).map_err(io)?;
        let file_name = file_name_for(dir);
        let path = dir.join(&file_name);
        let file = File::create(&path).map_err(|e| BagError::io(&path, e))?;
        let file = ReservedFile::new(file);
        let reserve = file.reserve();
        // metadata.yaml's space too, so that closing on a full disk can write it.
        let tmp = metadata_tmp(dir);
        let placeholder = File::create(&tmp).map_err(|e| BagError::io(&tmp, e))?;
        let _ = super::reserve::allocate(&placeholder, 0, METADATA_RESERVE);
        let mut mcap = write_options()
            .create(BufWriter::with_capacity(1 << 16, file))
            .map_err(|e| BagError::mcap(&path, e))?;
        let text = ros2msg(WRENCH_STAMPED).unwrap_or_default();
        let schema = mcap
            .add_schema(WRENCH_STAMPED, "ros2msg", text.as_bytes())
            .map_err(|e| BagError::mcap(&path, e))?;
        Ok(BagWriter {
            dir: dir.to_path_buf(),
            file_name,
            mcap: Some(mcap),
            reserve,
            schema,
            topics: Vec::new(),
            bounds: None,
            payload: Vec::with_capacity(256),
        })
    }

    fn path(&self) -> PathBuf {
        self.dir.join(&self.file_name)
    }

    /// The bag's folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn writer(&mut self) -> Result<&mut mcap::Writer<BufWriter<ReservedFile>>, BagError> {
        let path = self.path();
        self.mcap.as_mut().ok_or(BagError::Closed(path))
    }

    /// Adds a `geometry_msgs/msg/WrenchStamped` topic.
    pub fn add_topic(&mut self, name: &str) -> Result<TopicId, BagError> {
        let path = self.path();
        let schema = self.schema;
        let metadata =
            BTreeMap::from([("offered_qos_profiles".to_string(), OFFERED_QOS.to_string())]);
        let channel = self
            .writer()?
            .add_channel(schema, name, "cdr", &metadata)
            .map_err(|e| BagError::mcap(&path, e))?;
        self.topics.push(Topic {
            name: name.to_string(),
            channel,
            count: 0,
        });
        Ok(TopicId(self.topics.len() - 1))
    }

    /// Adds an MCAP metadata record (e.g. the configuration that produced the run).
    pub fn add_metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), BagError> {
        let path = self.path();
        let record = mcap::records::Metadata {
            name: name.to_string(),
            metadata: entries,
        };
        self.writer()?
            .write_metadata(&record)
            .map_err(|e| BagError::mcap(&path, e))
    }

    /// Writes one message; log_time = publish_time = the header stamp.
    pub fn write_wrench(
        &mut self,
        topic: TopicId,
        stamp_ns: u64,
        frame_id: &str,
        wrench: &Wrench,
    ) -> Result<(), BagError> {
        WrenchStamped::new(stamp_ns, frame_id, *wrench)
            .map_err(|source| BagError::Unwritable {
                path: self.path(),
                source,
            })?
            .encode_cdr(&mut self.payload);
        let channel = self.topics[topic.0].channel;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: stamp_ns,
            publish_time: stamp_ns,
        };
        let path = self.path();
        let mcap = self
            .mcap
            .as_mut()
            .ok_or_else(|| BagError::Closed(path.clone()))?;
        mcap.write_to_known_channel(&header, &self.payload)
            .map_err(|e| BagError::mcap(&path, e))?;
        self.topics[topic.0].count += 1;
        self.bounds = Some(match self.bounds {
            None => (stamp_ns, stamp_ns),
            Some((start, end)) => (start.min(stamp_ns), end.max(stamp_ns)),
        });
        Ok(())
    }

    /// An error once the file system refused the space that closing the bag needs: write no
    /// more then (the space still reserved holds what is written) and finish the bag.
    pub fn ensure_space(&self) -> Result<(), BagError> {
        if self.reserve.is_low() {
            return Err(BagError::DiskFull {
                path: self.path(),
                why: self.reserve.why().to_string(),
            });
        }
        Ok(())
    }

    /// Messages written so far.
    pub fn message_count(&self) -> u64 {
        self.topics.iter().map(|t| t.count).sum()
    }

    /// Writes the summary and metadata.yaml. The bag is complete and valid afterwards.
    pub fn finish(mut self) -> Result<BagInfo, BagError> {
        let path = self.path();
        let mut mcap = self
            .mcap
            .take()
            .ok_or_else(|| BagError::Closed(path.clone()))?;
        mcap.finish().map_err(|e| BagError::mcap(&path, e))?;
        let mut inner = mcap.into_inner();
        std::io::Write::flush(&mut inner).map_err(|e| BagError::io(&path, e))?;
        inner.get_mut().release();
        inner
            .get_ref()
            .get_ref()
            .sync_all()
            .map_err(|e| BagError::io(&path, e))?;
        let (start, end) = self.bounds.unwrap_or((0, 0));
        let topics = self
            .topics
            .iter()
            .map(|t| TopicCount {
                topic_metadata: TopicMetadata {
                    name: t.name.clone(),
                    type_name: WRENCH_STAMPED.to_string(),
                    serialization_format: "cdr".to_string(),
                    offered_qos_profiles: OFFERED_QOS.to_string(),
                },
                message_count: t.count,
            })
            .collect();
        let info = BagInfo::single_file(&self.file_name, start, end, topics);
        write_metadata_yaml(&self.dir, &info)?;
        Ok(info)
    }
}

/// Space reserved for metadata.yaml when a recording starts, bytes (one with a hundred topics
/// is about 50 KB).
const METADATA_RESERVE: u64 = 64 << 10;

/// Where metadata.yaml is written before it is renamed into place.
fn metadata_tmp(dir: &Path) -> PathBuf {
    dir.join(".metadata.yaml.tmp")
}

/// Writes DIR/metadata.yaml atomically (temporary file, then rename). The temporary file is
/// written over in place, not recreated: a recording reserved its space when it started.
pub fn write_metadata_yaml(dir: &Path, info: &BagInfo) -> Result<(), BagError> {
    let path = dir.join("metadata.yaml");
    let tmp = metadata_tmp(dir);
    let text = info.to_yaml();
    let write = || -> std::io::Result<()> {
        let mut file = fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .open(&tmp)?;
        std::io::Write::write_all(&mut file, text.as_bytes())?;
        file.set_len(text.len() as u64)?;
        file.sync_all()
    };
    write().map_err(|e| BagError::io(&tmp, e))?;
    fs::rename(&tmp, &path).map_err(|e| BagError::io(&path, e))
}
