//! Recordings as rosbag2 bags (MCAP storage), readable by `ros2 bag`, rosbags, the mcap tools and
//! Foxglove: the writer, a streaming reader for any rosbag2 bag (MCAP, or SQLite3 as Humble
//! records by default), crash recovery and `info`.

pub mod metadata;
pub mod reader;
pub mod recorder;
pub mod recover;
pub mod reserve;
pub mod sqlite;
pub mod summary;
pub mod writer;

use std::path::{Path, PathBuf};

pub use reader::{Bag, Damage, FileSummary, ReadMode};
pub use writer::{BagWriter, TopicId};

/// Name of the MCAP metadata record holding the run's configuration and settings.
pub const RUN_METADATA: &str = "mountsim";

/// Why a bag could not be written or read; every variant names the path.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{0}: already exists and is not empty, and replacing it was not asked for")]
    Exists(PathBuf),
    #[error("{0}: does not look like a rosbag2 bag (no metadata.yaml, no .mcap or .db3 file)")]
    NotABag(PathBuf),
    #[error("{path}: only a rosbag2 bag is replaced, and {why}; nothing was deleted")]
    NotReplaceable {
        path: PathBuf,
        #[source]
        why: writer::Unreplaceable,
    },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: MCAP: {message}")]
    Mcap { path: PathBuf, message: String },
    #[error("{path}: {message}")]
    Corrupt { path: PathBuf, message: String },
    /// `path` is the metadata.yaml itself.
    #[error("{path}: {message}")]
    Metadata { path: PathBuf, message: String },
    #[error("{0}: the recording is already closed")]
    Closed(PathBuf),
    #[error("message: {0}")]
    Message(String),
    /// A message that the bag's message type cannot hold (a stamp past 2038).
    #[error("{path}: {source}")]
    Unwritable {
        path: PathBuf,
        #[source]
        source: crate::msg::CdrError,
    },
    /// The file system refused the space a bag needs to be closed: it takes no more messages.
    #[error("{path}: the file system has no more space for it ({why})")]
    DiskFull { path: PathBuf, why: String },
    /// A recording that failed was closed at its last complete message: readable, shorter.
    #[error(
        "{dir}: the recording ended early: {cause}; the bag was closed there and is readable, \
         with {messages} messages over {seconds:.3} s"
    )]
    EndedEarly {
        dir: PathBuf,
        cause: String,
        messages: u64,
        seconds: f64,
    },
    /// A recording that failed and could not be closed.
    #[error(
        "{dir}: the recording failed: {cause}; the bag could not be closed: `mountsim bag \
         recover {dir}` rebuilds it from every complete chunk"
    )]
    Unfinished { dir: PathBuf, cause: String },
    /// A visitor of [`Bag::for_each_message`] ended the pass early on purpose (a stop request);
    /// not a failure of the bag.
    #[error("stopped before the end of the bag")]
    Stopped,
}

impl BagError {
    pub fn io(path: &Path, source: std::io::Error) -> BagError {
        BagError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// An MCAP error with its causes spelled out ("I/O error …: No space left on device").
    pub fn mcap(path: &Path, error: mcap::McapError) -> BagError {
        let mut message = error.to_string();
        let mut cause = std::error::Error::source(&error);
        while let Some(e) = cause {
            message = format!("{message}: {e}");
            cause = e.source();
        }
        BagError::Mcap {
            path: path.to_path_buf(),
            message,
        }
    }
}
