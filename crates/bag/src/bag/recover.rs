//! Rebuilding a damaged or unfinished bag into a new one, never touching the original.
//!
//! Every message of every chunk that verifies is copied, in order, into fresh, fully indexed MCAP
//! files in a new bag directory: damaged chunks and unreadable bytes are skipped and every later
//! intact chunk is still kept (see [`ReadMode::SkipDamaged`]). Any compression MCAP allows and
//! unchunked files are read; a split bag gives one output file per input file. The new bag is
//! built in a temporary folder beside the output, read back with every CRC checked and compared
//! message for message with what was copied, and only then renamed into place. The input bag is
//! only ever opened for reading.

use std::collections::{BTreeMap, HashMap};
use std::fs::{self, File};
use std::io::{BufWriter, Read};
use std::path::{Path, PathBuf};

use super::metadata::{BagInfo, FileInfo, TopicCount, TopicMetadata};
use super::reader::{
    read_file, read_metadata_yaml, storage_files_in, Damage, MessageRef, ReadMode,
};
use super::writer::{bag_name, file_name_for, write_metadata_yaml, write_options};
use super::BagError;

/// What recovery found in one input file.
#[derive(Debug, Clone)]
pub struct FileReport {
    pub source: PathBuf,
    /// The file written for it inside the output bag; `None` when nothing was kept.
    pub output: Option<String>,
    /// Messages kept.
    pub messages: u64,
    /// The first and last log time kept, ns.
    pub log_times: Option<(u64, u64)>,
    /// Chunks kept.
    pub chunks: u64,
    /// What the file's own statistics say it held, when its summary survived.
    pub expected_messages: Option<u64>,
    /// What was skipped, with offsets.
    pub damage: Vec<Damage>,
    /// Messages skipped because no record of their channel survived.
    pub orphaned_messages: u64,
    /// The file had its footer (it was finished).
    pub complete: bool,
    /// Why the file was not read at all (e.g. metadata.yaml names a file that is not MCAP).
    pub not_read: Option<String>,
}

/// What [`recover`] wrote.
#[derive(Debug, Clone)]
pub struct Recovered {
    /// The new bag directory.
    pub output: PathBuf,
    pub files: Vec<FileReport>,
    /// Messages kept over all files.
    pub messages: u64,
    pub info: BagInfo,
    /// Why the input folder's metadata.yaml was not used to find its files, when it was not
    /// (missing, unreadable or not a rosbag2 one): they were then found by their `.mcap` names.
    pub metadata_not_used: Option<String>,
}

/// The files to recover, each with why it cannot be read (if so), and why the folder's
/// metadata.yaml was not used (if so).
type Sources = (Vec<(PathBuf, Option<String>)>, Option<String>);

/// Where [`recover`] writes when no output is named: `NAME-recovered` beside the input.
pub fn default_output(input: &Path) -> PathBuf {
    let name = format!("{}-recovered", bag_name(input, Path::file_stem));
    match input.parent() {
        Some(parent) => parent.join(name),
        None => PathBuf::from(name),
    }
}

/// The input's MCAP files, in bag order: those metadata.yaml lists (when it can be read), then
/// any other `.mcap` file in the folder (a file the crash left out of metadata.yaml).
fn source_files(input: &Path) -> Result<Sources, BagError> {
    if input.is_file() {
        return Ok((vec![(input.to_path_buf(), None)], None));
    }
    if !input.is_dir() {
        return Err(BagError::io(input, mountsim_model::file::not_a_bag(input)));
    }
    let mut files: Vec<(PathBuf, Option<String>)> = Vec::new();
    let metadata = input.join("metadata.yaml");
    let listed = if fs::symlink_metadata(&metadata).is_ok() {
        read_metadata_yaml(&metadata).map_err(|e| e.to_string())
    } else {
        Err("there is none".to_string())
    };
    let metadata_not_used = listed.as_ref().err().cloned();
    if let Ok(info) = listed {
        for name in &info.relative_file_paths {
            let path = input.join(Path::new(name).file_name().unwrap_or_default());
            let not_read = match is_storage_file(&path) {
                Ok(true) => None,
                Ok(false) => Some(
                    "neither MCAP nor SQLite3 (no .mcap name, no MCAP or SQLite magic)".to_string(),
                ),
                Err(e) => Some(format!("cannot be read: {e}")),
            };
            if !files.iter().any(|(p, _)| *p == path) {
                files.push((path, not_read));
            }
        }
    }
    for path in storage_files_in(input).map_err(|e| BagError::io(input, e))? {
        if !files.iter().any(|(p, _)| *p == path) {
            files.push((path, None));
        }
    }
    if files.is_empty() {
        return Err(BagError::NotABag(input.to_path_buf()));
    }
    Ok((files, metadata_not_used))
}

/// A regular file named `.mcap`, or one that starts with the MCAP or the SQLite magic; an error
/// for anything but a regular file.
fn is_storage_file(path: &Path) -> std::io::Result<bool> {
    let (file, _) = mountsim_model::file::open_regular(path)?;
    if path.extension().is_some_and(|e| e == "mcap") {
        return Ok(true);
    }
    let mut start = Vec::with_capacity(16);
    file.take(16).read_to_end(&mut start)?;
    Ok(start.starts_with(mcap::MAGIC) || start.starts_with(super::sqlite::MAGIC))
}

/// A temporary folder that is removed unless it was renamed into place.
struct Staging {
    path: PathBuf,
    kept: bool,
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.kept {
            let _ = fs::remove_dir_all(&self.path);
        }
    }
}

/// The order-sensitive fingerprint of a message stream: what was copied must read back the same.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
struct Fingerprint {
    messages: u64,
    crc: u32,
}

impl Fingerprint {
    fn add(&mut self, m: &MessageRef<'_>) {
        let mut h = crc32fast::Hasher::new_with_initial(self.crc);
        h.update(m.channel.topic.as_bytes());
        h.update(&m.log_time.to_le_bytes());
        h.update(&m.publish_time.to_le_bytes());
        h.update(&(m.data.len() as u64).to_le_bytes());
        h.update(m.data);
        self.crc = h.finalize();
        self.messages += 1;
    }
}

/// Per-topic counts in the order topics were first seen.
#[derive(Default)]
struct Topics(BTreeMap<String, (String, String, u64)>);

impl Topics {
    fn count(&mut self, m: &MessageRef<'_>) {
        let qos = m
            .channel
            .metadata
            .get("offered_qos_profiles")
            .cloned()
            .unwrap_or_default();
        self.0
            .entry(m.channel.topic.clone())
            .or_insert((m.channel.schema.name.clone(), qos, 0))
            .2 += 1;
    }

    fn into_counts(self) -> Vec<TopicCount> {
        self.0
            .into_iter()
            .map(|(name, (type_name, qos, count))| TopicCount {
                topic_metadata: TopicMetadata {
                    name,
                    type_name,
                    serialization_format: "cdr".into(),
                    offered_qos_profiles: qos,
                },
                message_count: count,
            })
            .collect()
    }
}

/// Copies what survives of one file into `target`; returns its report and the fingerprint of
/// what it wrote.
fn copy_file(
    source: &Path,
    target: &Path,
    topics: &mut Topics,
) -> Result<(FileReport, Fingerprint), BagError> {
    let file = File::create(target).map_err(|e| BagError::io(target, e))?;
    let mut out = write_options()
        .create(BufWriter::new(file))
        .map_err(|e| BagError::mcap(target, e))?;
    let mut channel_ids: HashMap<u16, u16> = HashMap::new();
    let mut fingerprint = Fingerprint::default();
    let mut bounds: Option<(u64, u64)> = None;
    let mut copy = |m: MessageRef<'_>| -> Result<(), BagError> {
        let channel = match channel_ids.get(&m.channel.id) {
            Some(id) => *id,
            None => {
                let s = &m.channel.schema;
                let schema = out
                    .add_schema(&s.name, &s.encoding, &s.data)
                    .map_err(|e| BagError::mcap(target, e))?;
                let id = out
                    .add_channel(
                        schema,
                        &m.channel.topic,
                        &m.channel.message_encoding,
                        &m.channel.metadata,
                    )
                    .map_err(|e| BagError::mcap(target, e))?;
                channel_ids.insert(m.channel.id, id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        out.write_to_known_channel(&header, m.data)
            .map_err(|e| BagError::mcap(target, e))?;
        topics.count(&m);
        fingerprint.add(&m);
        bounds = Some(match bounds {
            None => (m.log_time, m.log_time),
            Some((a, b)) => (a.min(m.log_time), b.max(m.log_time)),
        });
        Ok(())
    };
    let summary = read_file(source, ReadMode::SkipDamaged, &mut copy)?;
    for (name, entries) in &summary.metadata {
        let record = mcap::records::Metadata {
            name: name.clone(),
            metadata: entries.clone(),
        };
        out.write_metadata(&record)
            .map_err(|e| BagError::mcap(target, e))?;
    }
    out.finish().map_err(|e| BagError::mcap(target, e))?;
    let mut inner = out.into_inner();
    std::io::Write::flush(&mut inner).map_err(|e| BagError::io(target, e))?;
    inner
        .get_ref()
        .sync_all()
        .map_err(|e| BagError::io(target, e))?;
    let report = FileReport {
        source: source.to_path_buf(),
        output: None,
        messages: summary.messages,
        log_times: bounds,
        chunks: summary.chunks,
        expected_messages: summary.expected_messages,
        damage: summary.damage,
        orphaned_messages: summary.orphaned_messages,
        complete: summary.complete,
        not_read: None,
    };
    Ok((report, fingerprint))
}

/// Recovers the bag (a directory or one `.mcap` file) at `input` into a new bag directory
/// `output` (default: [`default_output`]), which must not exist yet. `input` is only read.
pub fn recover(input: &Path, output: Option<&Path>) -> Result<Recovered, BagError> {
    let output = output.map_or_else(|| default_output(input), Path::to_path_buf);
    let refuse = |message: String| BagError::Corrupt {
        path: output.clone(),
        message,
    };
    if output.exists() {
        return Err(refuse(
            "already exists: recovery writes a new bag and never replaces anything".into(),
        ));
    }
    let (sources, metadata_not_used) = source_files(input)?;
    let input_abs = fs::canonicalize(input).map_err(|e| BagError::io(input, e))?;
    let parent = match output.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let parent_abs = fs::canonicalize(&parent).map_err(|e| BagError::io(&parent, e))?;
    if parent_abs.starts_with(&input_abs) {
        return Err(refuse(format!(
            "is inside the bag being recovered ({}): it must stay untouched",
            input.display()
        )));
    }

    let staging = Staging {
        path: parent.join(format!(
            ".{}.recovering-{}",
            output.file_name().and_then(|n| n.to_str()).unwrap_or("bag"),
            std::process::id()
        )),
        kept: false,
    };
    fs::create_dir(&staging.path).map_err(|e| BagError::io(&staging.path, e))?;
    let base = file_name_for(&output);
    let base = base.trim_end_matches("_0.mcap");

    let mut topics = Topics::default();
    let mut reports = Vec::new();
    let mut written: Vec<(String, Fingerprint)> = Vec::new();
    let mut files_info = Vec::new();
    for (source, not_read) in sources {
        if let Some(why) = not_read {
            reports.push(FileReport {
                source,
                output: None,
                messages: 0,
                log_times: None,
                chunks: 0,
                expected_messages: None,
                damage: Vec::new(),
                orphaned_messages: 0,
                complete: false,
                not_read: Some(why),
            });
            continue;
        }
        let name = format!("{base}_{}.mcap", written.len());
        let target = staging.path.join(&name);
        let (mut report, fingerprint) = copy_file(&source, &target, &mut topics)?;
        if report.messages == 0 {
            fs::remove_file(&target).map_err(|e| BagError::io(&target, e))?;
        } else {
            let (start, end) = report.log_times.unwrap_or((0, 0));
            files_info.push(FileInfo::new(&name, start, end, report.messages));
            report.output = Some(name.clone());
            written.push((name, fingerprint));
        }
        reports.push(report);
    }
    let messages: u64 = reports.iter().map(|r| r.messages).sum();
    if messages == 0 {
        let why: Vec<String> = reports
            .iter()
            .map(|r| {
                let what = r
                    .not_read
                    .clone()
                    .or_else(|| r.damage.first().map(|d| d.to_string()))
                    .unwrap_or_else(|| "no messages".into());
                format!("{}: {what}", r.source.display())
            })
            .collect();
        return Err(BagError::Corrupt {
            path: input.to_path_buf(),
            message: format!(
                "no intact message to recover; nothing was written ({})",
                why.join("; ")
            ),
        });
    }
    let info = BagInfo::from_files(files_info, topics.into_counts());
    write_metadata_yaml(&staging.path, &info)?;
    verify(&staging.path, &written, &info)?;

    fs::rename(&staging.path, &output).map_err(|e| BagError::io(&output, e))?;
    let mut staging = staging;
    staging.kept = true;
    Ok(Recovered {
        output,
        files: reports,
        messages,
        info,
        metadata_not_used,
    })
}

/// Reads the rebuilt bag back strictly (every CRC) and compares it with what was copied.
fn verify(dir: &Path, written: &[(String, Fingerprint)], info: &BagInfo) -> Result<(), BagError> {
    let bag = super::Bag::open(dir)?;
    let failed = |message: String| BagError::Corrupt {
        path: dir.to_path_buf(),
        message: format!("the rebuilt bag did not verify, so nothing was kept: {message}"),
    };
    if bag.files.len() != written.len() {
        return Err(failed(format!(
            "{} files listed, {} written",
            bag.files.len(),
            written.len()
        )));
    }
    for (file, (name, expected)) in bag.files.iter().zip(written) {
        let mut read_back = Fingerprint::default();
        let summary = read_file(file, ReadMode::Strict, &mut |m| {
            read_back.add(&m);
            Ok(())
        })?;
        if read_back != *expected || !summary.complete {
            return Err(failed(format!(
                "{name} reads back {} messages (fingerprint {:#010x}), {} were written ({:#010x})",
                read_back.messages, read_back.crc, expected.messages, expected.crc
            )));
        }
    }
    let total: u64 = written.iter().map(|(_, f)| f.messages).sum();
    if info.message_count != total {
        return Err(failed(format!(
            "metadata.yaml counts {}, {} were written",
            info.message_count, total
        )));
    }
    Ok(())
}
