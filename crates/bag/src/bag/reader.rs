//! Reading any rosbag2 bag as a stream: a bag directory (its metadata.yaml lists the files; a
//! directory without one is scanned for `.mcap` and `.db3` files) or a single file. Records are
//! read one at a time, so memory stays flat however long the bag. MCAP files are read here;
//! SQLite3 ones (Humble's default storage) by [`super::sqlite`], recognised by their first bytes.
//!
//! Every check MCAP provides is made: the magic at both ends, each chunk's CRC and uncompressed
//! size, the data section's CRC and the summary's CRC. [`ReadMode::Strict`] fails on the first
//! damage, naming its offset; [`ReadMode::SkipDamaged`] skips what is damaged (a chunk, or
//! unreadable bytes up to the next record that verifies), goes on with everything after it and
//! reports each skip in [`FileSummary::damage`]. Messages of a chunk are delivered only once the
//! whole chunk has verified, so a damaged chunk never yields a single message.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::{op, Record};

use super::metadata::{BagInfo, MetadataFile};
use super::BagError;

/// The 8 bytes an MCAP file starts and ends with.
const MAGIC: &[u8] = mcap::MAGIC;
/// No record we read may be longer (a longer length field is damage, not data).
pub const RECORD_LIMIT: u64 = 1 << 30;
/// Opcode (1) + length (8).
const RECORD_HEADER: u64 = 9;
/// A footer record: summary_start, summary_offset_start (u64 each), summary_crc (u32).
const FOOTER_BODY: u64 = 20;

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

/// How a pass treats damage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadMode {
    /// The first damage is an error naming its offset; nothing damaged is ever delivered.
    Strict,
    /// Damaged chunks and unreadable bytes are skipped and reported; every later intact record
    /// is still read. A file that ends early (a crashed recording) is not an error.
    SkipDamaged,
}

/// A part of a file that a [`ReadMode::SkipDamaged`] pass skipped.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    /// Byte offset in the file where the skipped part starts.
    pub offset: u64,
    /// Bytes skipped (0 where nothing had to be skipped, e.g. a CRC mismatch of the whole data
    /// section that no chunk's own CRC located).
    pub bytes: u64,
    /// What was wrong.
    pub what: String,
    /// The log-time range (ns) of the messages lost with it, when a chunk header says so.
    pub log_times: Option<(u64, u64)>,
}

impl Damage {
    /// Damage not located by offset (an SQLite3 bag's rows say where they are themselves).
    pub fn unlocated(what: String) -> Damage {
        Damage {
            offset: 0,
            bytes: 0,
            what,
            log_times: None,
        }
    }
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.offset == 0 && self.bytes == 0 {
            // Not located by offset (an SQLite3 bag's rows say where they are themselves).
            write!(f, "{}", self.what)?;
        } else {
            write!(
                f,
                "offset {} ({} bytes): {}",
                self.offset, self.bytes, self.what
            )?;
        }
        if let Some((a, b)) = self.log_times {
            write!(f, "; messages logged {a}..={b} ns lost")?;
        }
        Ok(())
    }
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
    /// The earliest and latest log time (ns) of the messages delivered.
    pub log_times: Option<(u64, u64)>,
    /// Chunks whose messages were delivered.
    pub chunks: u64,
    /// The file ended with a footer and the closing magic (a finished recording).
    pub complete: bool,
    /// The message count in the summary's statistics, when the file has one that verified.
    pub expected_messages: Option<u64>,
    /// With [`ReadMode::SkipDamaged`]: what was skipped, in file order.
    pub damage: Vec<Damage>,
    /// Messages skipped because no channel record for them survived.
    pub orphaned_messages: u64,
}

impl FileSummary {
    /// Counts one message delivered, logged at `log_time` ns.
    pub(crate) fn delivered(&mut self, log_time: u64) {
        self.messages += 1;
        self.log_times = Some(match self.log_times {
            None => (log_time, log_time),
            Some((first, last)) => (first.min(log_time), last.max(log_time)),
        });
    }

    /// What a reader of `file` should be told of this pass: each part skipped, messages without
    /// a channel, a missing footer.
    pub fn problems(&self, file: &Path) -> Vec<String> {
        let file = file.display();
        let mut problems: Vec<String> = self
            .damage
            .iter()
            .map(|damage| format!("{file}: skipped at {damage}"))
            .collect();
        if self.orphaned_messages > 0 {
            problems.push(format!(
                "{file}: skipped {} messages whose channel record is damaged",
                self.orphaned_messages
            ));
        }
        if !self.complete {
            problems.push(format!(
                "{file}: the file ends without a footer (an unfinished recording)"
            ));
        }
        problems
    }

    /// Whether the pass read everything: no damage, a complete file.
    pub fn is_intact(&self) -> bool {
        self.damage.is_empty() && self.orphaned_messages == 0 && self.complete
    }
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
            return Err(BagError::io(path, mountsim_model::file::not_a_bag(path)));
        }
        let metadata = path.join("metadata.yaml");
        if metadata.exists() {
            let info = read_metadata_yaml(&metadata)?;
            if info.relative_file_paths.is_empty() {
                // Reading nothing would report an empty bag where a recording may well be.
                let found = storage_files_in(path).map_err(io)?;
                if !found.is_empty() {
                    let names: Vec<String> = found
                        .iter()
                        .map(|f| {
                            f.file_name()
                                .unwrap_or_default()
                                .to_string_lossy()
                                .into_owned()
                        })
                        .collect();
                    return Err(BagError::Metadata {
                        path: metadata,
                        message: format!(
                            "lists no files; found {}: `mountsim bag recover {}` rebuilds a bag \
                             that lists them",
                            names.join(", "),
                            path.display()
                        ),
                    });
                }
            }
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
        let files = storage_files_in(path).map_err(io)?;
        if files.is_empty() {
            return Err(BagError::NotABag(path.to_path_buf()));
        }
        Ok(Bag {
            path: path.to_path_buf(),
            files,
            info: None,
        })
    }

    /// What a reader of this bag should be told of a pass over it (`files`: each file's summary,
    /// in file order): what each file's pass skipped, then where the files' messages disagree
    /// with metadata.yaml (its count, its span of log times). A bag without metadata.yaml says so.
    pub fn problems(&self, files: &[FileSummary]) -> Vec<String> {
        let mut problems: Vec<String> = files
            .iter()
            .zip(&self.files)
            .flat_map(|(summary, file)| summary.problems(file))
            .collect();
        let metadata = self.path.join("metadata.yaml");
        let Some(info) = &self.info else {
            if self.path.is_dir() {
                problems.push(format!(
                    "{}: no metadata.yaml (ros2 bag play needs one: `mountsim bag recover` \
                     rebuilds one)",
                    self.path.display()
                ));
            }
            return problems;
        };
        if files.len() != self.files.len() {
            return problems;
        }
        let read: u64 = files.iter().map(|f| f.messages).sum();
        let skipped = files.iter().any(|f| !f.is_intact());
        if read != info.message_count && !skipped {
            problems.push(format!(
                "{}: says {} messages; the bag's files hold {read}",
                metadata.display(),
                info.message_count
            ));
        }
        let first = info.starting_time.nanoseconds_since_epoch;
        let last = first.saturating_add(info.duration.nanoseconds);
        let span = files
            .iter()
            .filter_map(|f| f.log_times)
            .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)));
        if let Some((early, late)) = span {
            // A millisecond of slack for writers that round the span; a stamp years away is not that.
            let slack = 1_000_000;
            if early.saturating_add(slack) < first || late > last.saturating_add(slack) {
                problems.push(format!(
                    "{}: says the messages were logged from {first} to {last} ns; the bag's files \
                     hold messages logged from {early} to {late} ns",
                    metadata.display()
                ));
            }
        }
        problems
    }

    /// Streams every message of every file, in file order, to `visit`; any damage is an error.
    pub fn for_each_message(
        &self,
        visit: impl FnMut(MessageRef<'_>) -> Result<(), BagError>,
    ) -> Result<Vec<FileSummary>, BagError> {
        self.for_each_message_in(ReadMode::Strict, visit)
    }

    /// Like [`Bag::for_each_message`], treating damage as `mode` says.
    pub fn for_each_message_in(
        &self,
        mode: ReadMode,
        mut visit: impl FnMut(MessageRef<'_>) -> Result<(), BagError>,
    ) -> Result<Vec<FileSummary>, BagError> {
        self.files
            .iter()
            .map(|f| read_file(f, mode, &mut visit))
            .collect()
    }
}

impl Bag {
    /// The MCAP metadata records of the first file (a pass over the whole file).
    pub fn metadata(&self) -> Result<BTreeMap<String, BTreeMap<String, String>>, BagError> {
        match self.files.first() {
            Some(f) => Ok(read_file(f, ReadMode::Strict, &mut |_| Ok(()))?.metadata),
            None => Ok(BTreeMap::new()),
        }
    }
}

/// The storage files (`.mcap`, `.db3`) directly inside `dir`, sorted by name.
pub(crate) fn storage_files_in(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.extension().is_some_and(|e| e == "mcap" || e == "db3"))
        .collect();
    files.sort();
    Ok(files)
}

/// Reads and decodes a metadata.yaml.
pub(crate) fn read_metadata_yaml(path: &Path) -> Result<BagInfo, BagError> {
    let text =
        mountsim_model::config::read_text_file(path, super::metadata::SIZE_LIMIT).map_err(|e| {
            BagError::Metadata {
                path: path.to_path_buf(),
                message: e.to_string(),
            }
        })?;
    let file: MetadataFile =
        mountsim_model::config::yaml::from_str(&text).map_err(|e| BagError::Metadata {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    Ok(file.rosbag2_bagfile_information)
}

/// Why one record could not be used.
#[derive(Debug)]
enum Fault {
    /// Damage at this offset; a skipping pass goes on after it.
    Damaged {
        offset: u64,
        bytes: u64,
        what: String,
        log_times: Option<(u64, u64)>,
    },
    /// The record's framing itself is lost: a skipping pass searches for the next good record.
    Framing { offset: u64, what: String },
    /// Not damage: the visitor (or the disk) failed; every pass stops.
    Fatal(BagError),
}

impl From<BagError> for Fault {
    fn from(e: BagError) -> Fault {
        Fault::Fatal(e)
    }
}

/// The file as a stream of records, with the CRC of the data section computed as it goes.
struct Source {
    path: PathBuf,
    file: BufReader<File>,
    pos: u64,
    len: u64,
    /// Running CRC of every byte from the start of the file, while in the data section.
    data_crc: Option<crc32fast::Hasher>,
}

impl Source {
    fn open(path: &Path) -> Result<Source, BagError> {
        let (file, len) =
            mountsim_model::file::open_regular(path).map_err(|e| BagError::io(path, e))?;
        Ok(Source {
            path: path.to_path_buf(),
            file: BufReader::with_capacity(1 << 16, file),
            pos: 0,
            len,
            data_crc: Some(crc32fast::Hasher::new()),
        })
    }

    fn read_exact(&mut self, buf: &mut [u8]) -> Result<(), BagError> {
        self.file
            .read_exact(buf)
            .map_err(|e| BagError::io(&self.path, e))?;
        self.pos += buf.len() as u64;
        if let Some(crc) = &mut self.data_crc {
            crc.update(buf);
        }
        Ok(())
    }

    fn seek(&mut self, pos: u64) -> Result<(), BagError> {
        self.file
            .seek(SeekFrom::Start(pos))
            .map_err(|e| BagError::io(&self.path, e))?;
        self.pos = pos;
        // The data section's CRC cannot be checked across a jump.
        self.data_crc = None;
        Ok(())
    }

    /// Reads the record at the current position into `body`; returns its opcode and offset.
    fn next_record(&mut self, body: &mut Vec<u8>) -> Result<(u8, u64), Fault> {
        let offset = self.pos;
        let remaining = self.len - self.pos;
        if remaining < RECORD_HEADER {
            return Err(Fault::Framing {
                offset,
                what: format!(
                    "the file ends inside a record header ({remaining} bytes left: truncated)"
                ),
            });
        }
        let mut head = [0u8; RECORD_HEADER as usize];
        self.read_exact(&mut head)?;
        let opcode = head[0];
        let length = u64::from_le_bytes(head[1..].try_into().expect("8 bytes"));
        if !is_known_opcode(opcode) {
            return Err(Fault::Framing {
                offset,
                what: format!("unknown record opcode 0x{opcode:02x}"),
            });
        }
        if length > remaining - RECORD_HEADER || length > RECORD_LIMIT {
            return Err(Fault::Framing {
                offset,
                what: format!(
                    "a record of {length} bytes where the file has {} left (truncated or a damaged length)",
                    remaining - RECORD_HEADER
                ),
            });
        }
        body.resize(length as usize, 0);
        self.read_exact(body)?;
        Ok((opcode, offset))
    }
}

fn is_known_opcode(opcode: u8) -> bool {
    (op::HEADER..=op::DATA_END).contains(&opcode)
}

/// Channels and schemas seen so far in a file.
#[derive(Default)]
struct Catalogue {
    schemas: HashMap<u16, Schema>,
    channels: HashMap<u16, Channel>,
}

impl Catalogue {
    fn add(&mut self, record: &Record<'_>) {
        match record {
            Record::Schema { header, data } => {
                self.schemas.insert(
                    header.id,
                    Schema {
                        name: header.name.clone(),
                        encoding: header.encoding.clone(),
                        data: data.to_vec(),
                    },
                );
            }
            Record::Channel(c) => {
                if self.channels.contains_key(&c.id) {
                    return;
                }
                let schema = self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                self.channels.insert(
                    c.id,
                    Channel {
                        id: c.id,
                        topic: c.topic.clone(),
                        message_encoding: c.message_encoding.clone(),
                        metadata: c.metadata.clone(),
                        schema,
                    },
                );
            }
            _ => {}
        }
    }
}

/// What a chunk, a summary or a footer was found to get wrong. Reported as [`Damage::what`] (a
/// skipping pass) or in [`BagError::Corrupt`] (a strict one).
#[derive(Debug, thiserror::Error)]
enum Defect {
    #[error("uncompressed size {0} is beyond the {RECORD_LIMIT}-byte limit")]
    OversizedChunk(u64),
    #[error("unsupported chunk compression `{0}`")]
    UnknownCompression(String),
    #[error("{compression} decompression failed: {source}")]
    Decompression {
        compression: String,
        #[source]
        source: std::io::Error,
    },
    #[error("decompresses to {got} bytes, the chunk header says {expected}")]
    WrongSize { got: usize, expected: usize },
    #[error(
        "CRC mismatch: the records hash to {computed:#010x}, the {what} says {expected:#010x}"
    )]
    Crc {
        what: &'static str,
        computed: u32,
        expected: u32,
    },
    #[error("a chunk ends inside a record header")]
    CutRecordHeader,
    #[error("a record of {length} bytes in a chunk with {left} left")]
    RecordOverrun { length: u64, left: usize },
    #[error("the footer's summary_start {0} is not before the footer")]
    SummaryAfterFooter(u64),
    #[error("too short for a footer")]
    NoRoomForFooter,
    #[error("no footer")]
    NoFooter,
    #[error("no summary")]
    NoSummary,
    #[error("summary of {0} bytes is beyond the {RECORD_LIMIT}-byte limit")]
    OversizedSummary(u64),
    #[error(transparent)]
    Record(#[from] mcap::McapError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

/// Decompresses and verifies one chunk's records (size and, where written, CRC).
fn chunk_records(
    header: &mcap::records::ChunkHeader,
    compressed: &[u8],
    out: &mut Vec<u8>,
) -> Result<(), Defect> {
    if header.uncompressed_size > RECORD_LIMIT {
        return Err(Defect::OversizedChunk(header.uncompressed_size));
    }
    let size = header.uncompressed_size as usize;
    out.clear();
    let failed = |source| Defect::Decompression {
        compression: header.compression.clone(),
        source,
    };
    let read = |out: &mut Vec<u8>, decoder: &mut dyn Read| -> Result<(), Defect> {
        out.reserve(size.min(64 << 20));
        decoder
            .take(size as u64 + 1)
            .read_to_end(out)
            .map(|_| ())
            .map_err(failed)
    };
    match header.compression.as_str() {
        "" => out.extend_from_slice(compressed),
        "zstd" => {
            let mut decoder = zstd::stream::read::Decoder::new(compressed).map_err(failed)?;
            read(out, &mut decoder)?;
        }
        "lz4" => {
            let mut decoder = lz4::Decoder::new(compressed).map_err(failed)?;
            read(out, &mut decoder)?;
        }
        other => return Err(Defect::UnknownCompression(other.to_string())),
    }
    if out.len() != size {
        return Err(Defect::WrongSize {
            got: out.len(),
            expected: size,
        });
    }
    if header.uncompressed_crc != 0 {
        let crc = crc32fast::hash(out);
        if crc != header.uncompressed_crc {
            return Err(Defect::Crc {
                what: "chunk header",
                computed: crc,
                expected: header.uncompressed_crc,
            });
        }
    }
    Ok(())
}

/// Splits a run of records (a chunk's content) into (opcode, body) pairs.
fn split_records(mut bytes: &[u8]) -> impl Iterator<Item = Result<(u8, &[u8]), Defect>> {
    std::iter::from_fn(move || {
        if bytes.is_empty() {
            return None;
        }
        if bytes.len() < RECORD_HEADER as usize {
            bytes = &[];
            return Some(Err(Defect::CutRecordHeader));
        }
        let opcode = bytes[0];
        let length = u64::from_le_bytes(bytes[1..9].try_into().expect("8 bytes"));
        let rest = &bytes[9..];
        if length > rest.len() as u64 {
            bytes = &[];
            return Some(Err(Defect::RecordOverrun {
                length,
                left: rest.len(),
            }));
        }
        let (body, after) = rest.split_at(length as usize);
        bytes = after;
        Some(Ok((opcode, body)))
    })
}

/// Reads one storage file from start to end: an SQLite3 database (by its first bytes) through
/// [`super::sqlite`], anything else as MCAP.
pub fn read_file(
    path: &Path,
    mode: ReadMode,
    visit: &mut dyn FnMut(MessageRef<'_>) -> Result<(), BagError>,
) -> Result<FileSummary, BagError> {
    if super::sqlite::is_sqlite(path).map_err(|e| BagError::io(path, e))? {
        return super::sqlite::read_file(path, mode, visit);
    }
    read_mcap_file(path, mode, visit)
}

/// Reads one MCAP file from start to end, checking everything MCAP lets a reader check.
fn read_mcap_file(
    path: &Path,
    mode: ReadMode,
    visit: &mut dyn FnMut(MessageRef<'_>) -> Result<(), BagError>,
) -> Result<FileSummary, BagError> {
    let mut source = Source::open(path)?;
    let mut summary = FileSummary::default();
    let mut catalogue = Catalogue::default();
    if mode == ReadMode::SkipDamaged {
        // Channels are written once, in the first chunk: the summary's copies let the messages of
        // later chunks be read when that chunk is damaged.
        if let Ok(c) = summary_catalogue(path) {
            catalogue = c;
        }
    }
    let corrupt = |offset: u64, what: &str| BagError::Corrupt {
        path: path.to_path_buf(),
        message: format!("at offset {offset}: {what}"),
    };

    let mut magic = [0u8; 8];
    let short = source.len < MAGIC.len() as u64;
    if short || {
        source.read_exact(&mut magic)?;
        magic != MAGIC
    } {
        let what = if short {
            "shorter than the MCAP magic".to_string()
        } else {
            "the file does not start with the MCAP magic".to_string()
        };
        match mode {
            ReadMode::Strict => return Err(corrupt(0, &what)),
            ReadMode::SkipDamaged => {
                summary.damage.push(Damage::unlocated(what));
                if short {
                    return Ok(summary);
                }
            }
        }
    }

    let mut body = Vec::new();
    let mut chunk = Vec::new();
    let mut in_data_section = true;
    loop {
        if source.pos == source.len {
            let what = "the file ends without a footer (the recording did not finish)";
            match mode {
                ReadMode::Strict => return Err(corrupt(source.pos, what)),
                ReadMode::SkipDamaged => break,
            }
        }
        let result = next(
            &mut source,
            &mut body,
            &mut chunk,
            &mut catalogue,
            &mut summary,
            &mut in_data_section,
            mode,
            visit,
        );
        let fault = match result {
            Ok(Step::Go) => continue,
            Ok(Step::Footer) => {
                summary.complete = true;
                break;
            }
            Err(fault) => fault,
        };
        match (fault, mode) {
            (Fault::Fatal(e), _) => return Err(e),
            (Fault::Damaged { offset, what, .. }, ReadMode::Strict)
            | (Fault::Framing { offset, what }, ReadMode::Strict) => {
                return Err(corrupt(offset, &what))
            }
            (
                Fault::Damaged {
                    offset,
                    bytes,
                    what,
                    log_times,
                },
                ReadMode::SkipDamaged,
            ) => {
                summary.damage.push(Damage {
                    offset,
                    bytes,
                    what,
                    log_times,
                });
                let after = offset + bytes;
                if after != source.pos {
                    source.seek(after)?;
                }
            }
            (Fault::Framing { offset, what }, ReadMode::SkipDamaged) => {
                let resume = resync(path, offset + 1, source.len, &catalogue)?;
                let end = resume.unwrap_or(source.len);
                let what = match resume {
                    Some(_) => format!("{what}; skipped to the next record that verifies"),
                    None => format!("{what}; no intact record after it"),
                };
                summary.damage.push(Damage {
                    offset,
                    bytes: end - offset,
                    what,
                    log_times: None,
                });
                match resume {
                    Some(at) => source.seek(at)?,
                    None => break,
                }
            }
        }
    }
    Ok(summary)
}

enum Step {
    Go,
    Footer,
}

/// Reads and applies the record at the source's position.
#[allow(clippy::too_many_arguments)]
fn next(
    source: &mut Source,
    body: &mut Vec<u8>,
    chunk: &mut Vec<u8>,
    catalogue: &mut Catalogue,
    summary: &mut FileSummary,
    in_data_section: &mut bool,
    mode: ReadMode,
    visit: &mut dyn FnMut(MessageRef<'_>) -> Result<(), BagError>,
) -> Result<Step, Fault> {
    // The data section's CRC covers every byte before the DataEnd record.
    let crc_before = source.data_crc.as_ref().map(|c| c.clone().finalize());
    let (opcode, offset) = source.next_record(body)?;
    let bytes = source.pos - offset;
    let damaged = |what: String| Fault::Damaged {
        offset,
        bytes,
        what,
        log_times: None,
    };
    let record = mcap::parse_record(opcode, body)
        .map_err(|e| damaged(format!("unreadable record (opcode 0x{opcode:02x}): {e}")))?;
    match record {
        Record::Header(h) => {
            summary.profile = h.profile;
            summary.library = h.library;
        }
        Record::Schema { .. } | Record::Channel(_) => catalogue.add(&record),
        Record::Message { header, data } if *in_data_section => {
            deliver(catalogue, summary, mode, visit, &header, &data).map_err(|e| match e {
                Fault::Damaged { what, .. } => damaged(what),
                other => other,
            })?;
        }
        Record::Chunk { header, data } => {
            let log_times = Some((header.message_start_time, header.message_end_time));
            let chunk_fault = |what: String| Fault::Damaged {
                offset,
                bytes,
                what: format!("chunk: {what}"),
                log_times,
            };
            let defect = |e: Defect| chunk_fault(e.to_string());
            chunk_records(&header, &data, chunk).map_err(defect)?;
            // Verify the whole chunk before delivering any of it.
            for item in split_records(chunk) {
                let (op, inner) = item.map_err(defect)?;
                mcap::parse_record(op, inner).map_err(|e| defect(e.into()))?;
            }
            for item in split_records(chunk) {
                let (op, inner) = item.map_err(defect)?;
                let record = mcap::parse_record(op, inner).map_err(|e| defect(e.into()))?;
                match record {
                    Record::Message { header, data } => {
                        if let Err(fault) = deliver(catalogue, summary, mode, visit, &header, &data)
                        {
                            return Err(match fault {
                                Fault::Damaged { what, .. } => chunk_fault(what),
                                other => other,
                            });
                        }
                    }
                    other => catalogue.add(&other),
                }
            }
            summary.chunks += 1;
        }
        Record::Metadata(m) => {
            summary.metadata.insert(m.name, m.metadata);
        }
        Record::DataEnd(end) => {
            *in_data_section = false;
            let computed = crc_before;
            source.data_crc = None;
            if let (Some(computed), true) = (computed, end.data_section_crc != 0) {
                if computed != end.data_section_crc && summary.damage.is_empty() {
                    return Err(Fault::Damaged {
                        offset,
                        bytes: 0,
                        what: format!(
                            "data section CRC mismatch ({computed:#010x}, DataEnd says {:#010x}): \
                             damage outside every chunk's own CRC",
                            end.data_section_crc
                        ),
                        log_times: None,
                    });
                }
            }
        }
        Record::Statistics(s) => summary.expected_messages = Some(s.message_count),
        Record::Footer(footer) => {
            let mut end = [0u8; 8];
            let trailing = source.len - source.pos;
            if trailing != MAGIC.len() as u64 || {
                source.read_exact(&mut end)?;
                end != MAGIC
            } {
                return Err(damaged(
                    "the footer is not followed by the closing MCAP magic".into(),
                ));
            }
            if footer.summary_crc != 0 && footer.summary_start != 0 {
                verify_summary_crc(source, &footer, offset).map_err(|e| damaged(e.to_string()))?;
            }
            return Ok(Step::Footer);
        }
        _ => {}
    }
    Ok(Step::Go)
}

fn deliver(
    catalogue: &Catalogue,
    summary: &mut FileSummary,
    mode: ReadMode,
    visit: &mut dyn FnMut(MessageRef<'_>) -> Result<(), BagError>,
    header: &mcap::records::MessageHeader,
    data: &[u8],
) -> Result<(), Fault> {
    match catalogue.channels.get(&header.channel_id) {
        Some(channel) => {
            visit(MessageRef {
                channel,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data,
            })?;
            summary.delivered(header.log_time);
            Ok(())
        }
        None if mode == ReadMode::SkipDamaged => {
            summary.orphaned_messages += 1;
            Ok(())
        }
        None => Err(Fault::Damaged {
            offset: 0,
            bytes: 0,
            what: format!(
                "a message on channel {}, which no record defines",
                header.channel_id
            ),
            log_times: None,
        }),
    }
}

/// Checks the footer's CRC over the summary section (which the pass has already read).
fn verify_summary_crc(
    source: &Source,
    footer: &mcap::records::Footer,
    footer_offset: u64,
) -> Result<(), Defect> {
    if footer.summary_start >= footer_offset {
        return Err(Defect::SummaryAfterFooter(footer.summary_start));
    }
    let (mut file, _) = mountsim_model::file::open_regular(&source.path)?;
    file.seek(SeekFrom::Start(footer.summary_start))?;
    let mut crc = crc32fast::Hasher::new();
    // Everything from the summary's start through the footer's summary_offset_start field.
    let mut left = footer_offset + RECORD_HEADER + 16 - footer.summary_start;
    let mut buf = vec![0u8; 1 << 16];
    while left > 0 {
        let n = (left as usize).min(buf.len());
        file.read_exact(&mut buf[..n])?;
        crc.update(&buf[..n]);
        left -= n as u64;
    }
    let computed = crc.finalize();
    if computed != footer.summary_crc {
        return Err(Defect::Crc {
            what: "footer (over the summary)",
            computed,
            expected: footer.summary_crc,
        });
    }
    Ok(())
}

/// The schemas and channels of a finished file's summary section (its CRC verified).
fn summary_catalogue(path: &Path) -> Result<Catalogue, Defect> {
    let (mut file, len) = mountsim_model::file::open_regular(path)?;
    let footer_at = len
        .checked_sub(MAGIC.len() as u64 + RECORD_HEADER + FOOTER_BODY)
        .ok_or(Defect::NoRoomForFooter)?;
    file.seek(SeekFrom::Start(footer_at))?;
    let mut tail = vec![0u8; (RECORD_HEADER + FOOTER_BODY) as usize + MAGIC.len()];
    file.read_exact(&mut tail)?;
    if tail[0] != op::FOOTER || &tail[tail.len() - 8..] != MAGIC {
        return Err(Defect::NoFooter);
    }
    let u64_at = |i: usize| u64::from_le_bytes(tail[i..i + 8].try_into().expect("8 bytes"));
    let summary_start = u64_at(9);
    let summary_crc = u32::from_le_bytes(tail[25..29].try_into().expect("4 bytes"));
    if summary_start == 0 || summary_start >= footer_at {
        return Err(Defect::NoSummary);
    }
    let length = footer_at - summary_start;
    if length > RECORD_LIMIT {
        return Err(Defect::OversizedSummary(length));
    }
    file.seek(SeekFrom::Start(summary_start))?;
    let mut section = vec![0u8; length as usize];
    file.read_exact(&mut section)?;
    if summary_crc != 0 {
        let mut crc = crc32fast::Hasher::new();
        crc.update(&section);
        crc.update(&tail[..25]);
        let computed = crc.finalize();
        if computed != summary_crc {
            return Err(Defect::Crc {
                what: "footer (over the summary)",
                computed,
                expected: summary_crc,
            });
        }
    }
    let mut catalogue = Catalogue::default();
    for item in split_records(&section) {
        let (op, body) = item?;
        let record = mcap::parse_record(op, body)?;
        catalogue.add(&record);
    }
    Ok(catalogue)
}

/// The offset of the next record at or after `from` that verifies: a chunk that decompresses to
/// its size and CRC, or a run of records whose framing holds to the file's end or for several
/// records. Searched in windows, so memory stays bounded.
fn resync(
    path: &Path,
    from: u64,
    len: u64,
    catalogue: &Catalogue,
) -> Result<Option<u64>, BagError> {
    let (mut file, _) =
        mountsim_model::file::open_regular(path).map_err(|e| BagError::io(path, e))?;
    let mut window = vec![0u8; 1 << 20];
    let mut start = from;
    let mut scratch = Vec::new();
    let mut chunk = Vec::new();
    while start < len {
        file.seek(SeekFrom::Start(start))
            .map_err(|e| BagError::io(path, e))?;
        let n = ((len - start) as usize).min(window.len());
        file.read_exact(&mut window[..n])
            .map_err(|e| BagError::io(path, e))?;
        for (i, &opcode) in window[..n].iter().enumerate() {
            if !matches!(
                opcode,
                op::CHUNK | op::MESSAGE | op::SCHEMA | op::CHANNEL | op::METADATA | op::DATA_END
            ) {
                continue;
            }
            let at = start + i as u64;
            if verifies_at(&mut file, at, len, catalogue, &mut scratch, &mut chunk)
                .map_err(|e| BagError::io(path, e))?
            {
                return Ok(Some(at));
            }
        }
        start += n as u64;
    }
    Ok(None)
}

/// The longest record other than a chunk that a resynchronising search reads as a candidate.
const RESYNC_RECORD_LIMIT: u64 = 16 << 20;

/// Whether the chunk header just after a record header (the file is positioned there) is
/// consistent with a record of `length` bytes: a known compression, a plausible uncompressed size
/// and a compressed size that fills the record exactly.
fn chunk_header_fits(file: &mut File, length: u64) -> std::io::Result<bool> {
    // start, end, uncompressed_size (u64 each), uncompressed_crc (u32), compression length (u32).
    let mut head = [0u8; 32];
    if length < 32 + 8 {
        return Ok(false);
    }
    file.read_exact(&mut head)?;
    let uncompressed = u64::from_le_bytes(head[16..24].try_into().expect("8 bytes"));
    let name_len = u32::from_le_bytes(head[28..32].try_into().expect("4 bytes")) as u64;
    if uncompressed > RECORD_LIMIT || name_len > 4 || 32 + name_len + 8 > length {
        return Ok(false);
    }
    let mut name = [0u8; 4];
    file.read_exact(&mut name[..name_len as usize])?;
    if !matches!(&name[..name_len as usize], b"" | b"zstd" | b"lz4") {
        return Ok(false);
    }
    let mut size = [0u8; 8];
    file.read_exact(&mut size)?;
    Ok(32 + name_len + 8 + u64::from_le_bytes(size) == length)
}

/// Reads the framing (opcode, length) of the record at `at`, if it fits in the file.
fn framing_at(file: &mut File, at: u64, len: u64) -> std::io::Result<Option<(u8, u64)>> {
    if at + RECORD_HEADER > len {
        return Ok(None);
    }
    let mut head = [0u8; RECORD_HEADER as usize];
    file.seek(SeekFrom::Start(at))?;
    file.read_exact(&mut head)?;
    let length = u64::from_le_bytes(head[1..].try_into().expect("8 bytes"));
    if !is_known_opcode(head[0]) || length > len - at - RECORD_HEADER || length > RECORD_LIMIT {
        return Ok(None);
    }
    Ok(Some((head[0], length)))
}

fn verifies_at(
    file: &mut File,
    at: u64,
    len: u64,
    catalogue: &Catalogue,
    body: &mut Vec<u8>,
    chunk: &mut Vec<u8>,
) -> std::io::Result<bool> {
    let Some((opcode, length)) = framing_at(file, at, len)? else {
        return Ok(false);
    };
    // Most candidates are chance bytes: check what a few bytes can tell before reading a body
    // that a chance length field could make a gigabyte long.
    if opcode == op::CHUNK && !chunk_header_fits(file, length)? {
        return Ok(false);
    }
    if opcode != op::CHUNK && length > RESYNC_RECORD_LIMIT {
        return Ok(false);
    }
    file.seek(SeekFrom::Start(at + RECORD_HEADER))?;
    body.resize(length as usize, 0);
    file.read_exact(body)?;
    let Ok(record) = mcap::parse_record(opcode, body) else {
        return Ok(false);
    };
    match record {
        // A chunk proves itself: its size and CRC.
        Record::Chunk { header, data } => {
            if header.uncompressed_crc == 0 {
                return framing_holds(file, at, len, 4);
            }
            Ok(chunk_records(&header, &data, chunk).is_ok())
        }
        Record::Message { header, .. } if !catalogue.channels.contains_key(&header.channel_id) => {
            Ok(false)
        }
        // Anything else: the records after it must frame too.
        _ => framing_holds(file, at, len, 4),
    }
}

/// Whether `count` records starting at `at` frame one after another (or reach the closing magic).
fn framing_holds(file: &mut File, mut at: u64, len: u64, count: usize) -> std::io::Result<bool> {
    for _ in 0..count {
        if at + MAGIC.len() as u64 == len {
            let mut end = [0u8; 8];
            file.seek(SeekFrom::Start(at))?;
            file.read_exact(&mut end)?;
            return Ok(end == MAGIC);
        }
        match framing_at(file, at, len)? {
            Some((_, length)) => at += RECORD_HEADER + length,
            None => return Ok(false),
        }
    }
    Ok(true)
}
