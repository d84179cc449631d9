//! Reading rosbag2's SQLite3 storage (`NAME_0.db3`, Humble's default) through SQLite itself
//! (rusqlite, bundled), opened read-only so that analysing a bag never writes beside it.
//!
//! Every layout from metadata version 4 (Foxy) to 9 (Jazzy) has `topics(id, name, type,
//! serialization_format, …)` and `messages(id, topic_id, timestamp, data)`; later versions add
//! columns and tables (`offered_qos_profiles`, `message_definitions`, `metadata`, `schema`), so
//! columns are looked up by name and every addition is optional. Payloads are the same CDR as in
//! MCAP. [`ReadMode::Strict`] first runs SQLite's `quick_check` (every page and index of the
//! database) and fails on anything it reports; [`ReadMode::SkipDamaged`] reads every row it can
//! reach by id and reports the ranges it could not.

use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::Path;

use rusqlite::{Connection, OpenFlags};

use super::reader::{Channel, Damage, FileSummary, MessageRef, ReadMode, Schema, RECORD_LIMIT};
use super::BagError;

mod pages;

/// The 16 bytes every SQLite 3 database starts with.
pub(crate) const MAGIC: &[u8; 16] = b"SQLite format 3\0";
/// `quick_check` lines reported in an error (SQLite stops at 100 by itself).
const CHECK_LINES: usize = 3;

/// Whether `path` is an SQLite 3 database (by its first bytes, whatever its name).
pub fn is_sqlite(path: &Path) -> std::io::Result<bool> {
    let (file, _) = mountsim_model::file::open_regular(path)?;
    let mut magic = [0u8; 16];
    let n = file.take(16).read(&mut magic)?;
    Ok(n == 16 && &magic == MAGIC)
}

/// Reads one rosbag2 SQLite3 file: messages in the order `ros2 bag play` plays them (by
/// timestamp, then as written) when strict; by row id when skipping damage, so that one
/// unreadable page costs only its own rows.
pub fn read_file(
    path: &Path,
    mode: ReadMode,
    visit: &mut dyn FnMut(MessageRef<'_>) -> Result<(), BagError>,
) -> Result<FileSummary, BagError> {
    // Refuse what is not a regular file before SQLite opens it (a FIFO would block).
    let (mut file, len) =
        mountsim_model::file::open_regular(path).map_err(|e| BagError::io(path, e))?;
    let corrupt = |what: String| BagError::Corrupt {
        path: path.to_path_buf(),
        message: format!("SQLite3 bag: {what}"),
    };
    let sql = |e: rusqlite::Error| corrupt(e.to_string());
    let mut summary = FileSummary {
        profile: "rosbag2 sqlite3".into(),
        library: format!("SQLite {}", rusqlite::version()),
        ..FileSummary::default()
    };
    let declared = declared_size(&mut file).map_err(|e| BagError::io(path, e))?;
    let truncated = declared.filter(|&d| d > len).map(|d| {
        format!("the file ends at byte {len} of the {d} its header gives (it was cut short)")
    });
    // SQLite refuses a database shorter than its header says, even its schema: a skipping pass
    // reads a copy padded with zeros to that size instead (the input is never written).
    let mut _padded = None;
    let mut _with_wal = None;
    let wal = wal_beside(path);
    let open_path = match (&truncated, declared, mode, &wal) {
        (Some(why), Some(size), ReadMode::SkipDamaged, _) => {
            let copy = padded_copy(&mut file, size).map_err(|e| BagError::io(path, e))?;
            summary.damage.push(Damage {
                offset: len,
                bytes: size - len,
                what: format!("{why}; what is left was read"),
                log_times: None,
            });
            let p = copy.path().to_path_buf();
            _padded = Some(copy);
            p
        }
        // Its last transactions are in the write-ahead log beside it: SQLite reads those only
        // with a `-shm` index it would write beside the input, so it reads a copy of the two.
        (.., Some(wal)) => {
            let copy = copy_with_wal(path, wal).map_err(|e| BagError::io(path, e))?;
            let p = copy.path().join("bag.db3");
            _with_wal = Some(copy);
            p
        }
        _ => path.to_path_buf(),
    };
    // Immutable (no `-shm`, no `-wal`, no lock written beside the input) unless it is a copy.
    let (target, flags) = if open_path == path {
        (
            immutable_uri(path),
            OpenFlags::SQLITE_OPEN_READ_ONLY
                | OpenFlags::SQLITE_OPEN_NO_MUTEX
                | OpenFlags::SQLITE_OPEN_URI,
        )
    } else {
        (
            open_path.to_string_lossy().into_owned(),
            OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
    };
    let db = Connection::open_with_flags(&target, flags).map_err(sql)?;
    if mode == ReadMode::Strict {
        let damaged = |what: String| {
            let what = match &truncated {
                Some(why) => format!("{why}; {what}"),
                None => what,
            };
            corrupt(format!(
                "SQLite's quick_check failed: {what} (`mountsim bag recover` copies every \
                 readable row into a new bag)"
            ))
        };
        let problems = quick_check(&db).map_err(|e| damaged(e.to_string()))?;
        if !problems.is_empty() {
            return Err(damaged(problems.join("; ")));
        }
        // Cut short by less than a page (its last byte, say), the check may find nothing amiss.
        if let Some(why) = &truncated {
            return Err(corrupt(format!(
                "{why} (`mountsim bag recover` copies every readable row into a new bag)"
            )));
        }
    }
    let channels = read_topics(&db).map_err(|e| match e {
        TopicsError::Sql(e) => corrupt(format!("its topics table cannot be read: {e}")),
        TopicsError::Invalid(what) => corrupt(what),
    })?;
    summary.expected_messages = db
        .query_row("SELECT count(*) FROM messages", [], |r| r.get::<_, i64>(0))
        .ok()
        .and_then(|n| u64::try_from(n).ok());

    match mode {
        ReadMode::Strict => {
            let result = scan(&db, "ORDER BY timestamp, id", None, &mut |row| {
                deliver(&row, &channels, &mut summary, mode, visit)
            });
            match result {
                Ok(()) => {}
                Err(Stop::Sql(e)) => return Err(sql(e)),
                Err(Stop::Row(Undeliverable::Fatal(e))) => return Err(e),
                Err(Stop::Row(Undeliverable::Invalid(what))) => return Err(corrupt(what)),
            }
        }
        ReadMode::SkipDamaged => {
            let file = (&file, len);
            read_skipping_damage(&db, file, &channels, &mut summary, visit).map_err(
                |e| match e {
                    Skipping::Bag(e) => e,
                    Skipping::Pages(e) => BagError::io(path, e),
                },
            )?
        }
    }
    summary.complete = true;
    Ok(summary)
}

/// SQLite's own structural check of every page and index: its first lines, none when it says
/// `ok`.
fn quick_check(db: &Connection) -> rusqlite::Result<Vec<String>> {
    let mut stmt = db.prepare("PRAGMA quick_check")?;
    let rows: Vec<String> = stmt
        .query_map([], |r| r.get::<_, String>(0))?
        .collect::<rusqlite::Result<_>>()?;
    if rows.len() == 1 && rows[0] == "ok" {
        return Ok(Vec::new());
    }
    Ok(rows
        .iter()
        .flat_map(|r| r.lines())
        .filter(|l| !l.starts_with("***"))
        .take(CHECK_LINES)
        .map(str::to_string)
        .collect())
}

/// The database size its header gives (page size × page count), bytes; `None` when the header
/// does not say (a count SQLite itself would not trust).
fn declared_size(file: &mut std::fs::File) -> std::io::Result<Option<u64>> {
    use std::io::{Seek, SeekFrom};
    let mut header = [0u8; 100];
    file.seek(SeekFrom::Start(0))?;
    if file.read(&mut header)? < header.len() {
        return Ok(None);
    }
    let word = |at: usize| u32::from_be_bytes(header[at..at + 4].try_into().expect("4 bytes"));
    let page_size = match u16::from_be_bytes([header[16], header[17]]) {
        1 => 65536,
        n => u64::from(n),
    };
    // The count is valid only when the change counter matches `version-valid-for`.
    let pages = u64::from(word(28));
    Ok((word(24) == word(92) && pages > 0 && page_size >= 512).then(|| page_size * pages))
}

/// A temporary copy of `file`, padded with zeros to `size` bytes.
/// The non-empty write-ahead log beside a bag (`NAME-wal`), if there is one.
fn wal_beside(path: &Path) -> Option<std::path::PathBuf> {
    let mut wal = path.as_os_str().to_owned();
    wal.push("-wal");
    let wal = std::path::PathBuf::from(wal);
    let meta = std::fs::symlink_metadata(&wal).ok()?;
    (meta.is_file() && meta.len() > 0).then_some(wal)
}

/// A folder holding copies of the bag and its write-ahead log, as `bag.db3` and `bag.db3-wal`.
fn copy_with_wal(path: &Path, wal: &Path) -> std::io::Result<tempfile::TempDir> {
    let dir = tempfile::Builder::new().prefix("mountsim-db3-").tempdir()?;
    std::fs::copy(path, dir.path().join("bag.db3"))?;
    std::fs::copy(wal, dir.path().join("bag.db3-wal"))?;
    Ok(dir)
}

/// `path` as an SQLite URI opened immutable: every byte but the unreserved ones and `/`
/// percent-encoded (a `?` or `#` in a name would end the path).
fn immutable_uri(path: &Path) -> String {
    use std::fmt::Write;
    use std::os::unix::ffi::OsStrExt;
    let mut uri = String::from("file:");
    for &b in path.as_os_str().as_bytes() {
        if b.is_ascii_alphanumeric() || b"/-._~".contains(&b) {
            uri.push(b as char);
        } else {
            let _ = write!(uri, "%{b:02X}");
        }
    }
    uri.push_str("?immutable=1");
    uri
}

fn padded_copy(file: &mut std::fs::File, size: u64) -> std::io::Result<tempfile::NamedTempFile> {
    use std::io::{Seek, SeekFrom};
    let mut copy = tempfile::Builder::new()
        .prefix("mountsim-db3-")
        .suffix(".db3")
        .tempfile()?;
    file.seek(SeekFrom::Start(0))?;
    std::io::copy(file, copy.as_file_mut())?;
    copy.as_file().set_len(size)?;
    Ok(copy)
}

enum TopicsError {
    Sql(rusqlite::Error),
    Invalid(String),
}

impl From<rusqlite::Error> for TopicsError {
    fn from(e: rusqlite::Error) -> Self {
        TopicsError::Sql(e)
    }
}

/// The topics, by their row id, as channels; each schema from `message_definitions` where the
/// bag has one (metadata version 8 on), else the definition mountsim knows for the type.
fn read_topics(db: &Connection) -> Result<HashMap<i64, Channel>, TopicsError> {
    let definitions = message_definitions(db).unwrap_or_default();
    let mut stmt = db.prepare("SELECT * FROM topics")?;
    let names: Vec<String> = stmt.column_names().map(str::to_string).collect();
    let column = |name: &str| names.iter().position(|n| n == name);
    let required = |name: &str| {
        column(name)
            .ok_or_else(|| TopicsError::Invalid(format!("its topics table has no `{name}` column")))
    };
    let (id, topic, type_name, format) = (
        required("id")?,
        required("name")?,
        required("type")?,
        required("serialization_format")?,
    );
    let qos = column("offered_qos_profiles");
    let mut channels = HashMap::new();
    let mut rows = stmt.query([])?;
    while let Some(row) = rows.next()? {
        let key: i64 = row.get(id)?;
        let type_name: String = row.get(type_name)?;
        let mut metadata = BTreeMap::new();
        if let Some(q) = qos {
            let text: Option<String> = row.get(q)?;
            metadata.insert("offered_qos_profiles".to_string(), text.unwrap_or_default());
        }
        let schema = match definitions.get(&type_name) {
            Some((encoding, text)) => Schema {
                name: type_name.clone(),
                encoding: encoding.clone(),
                data: text.clone().into_bytes(),
            },
            None => Schema {
                name: type_name.clone(),
                encoding: "ros2msg".into(),
                data: crate::msg::schema::ros2msg(&type_name)
                    .unwrap_or_default()
                    .into_bytes(),
            },
        };
        let channel_id = u16::try_from(channels.len())
            .map_err(|_| TopicsError::Invalid("more than 65 536 topics in one file".to_string()))?;
        channels.insert(
            key,
            Channel {
                id: channel_id,
                topic: row.get(topic)?,
                message_encoding: row.get(format)?,
                metadata,
                schema,
            },
        );
    }
    Ok(channels)
}

/// `topic_type` → (encoding, definition) from the `message_definitions` table (version 8 on).
fn message_definitions(db: &Connection) -> rusqlite::Result<HashMap<String, (String, String)>> {
    let mut stmt = db.prepare(
        "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions",
    )?;
    let rows = stmt.query_map([], |r| {
        Ok((
            r.get::<_, String>(0)?,
            (r.get::<_, String>(1)?, r.get::<_, String>(2)?),
        ))
    })?;
    Ok(rows
        .filter_map(Result::ok)
        .filter(|(_, (_, text))| !text.is_empty())
        .collect())
}

/// One row of `messages`, borrowed from SQLite.
struct Row<'a> {
    id: i64,
    topic_id: i64,
    timestamp: i64,
    data: &'a [u8],
}

/// Why a pass over `messages` stopped.
enum Stop {
    /// SQLite could not read on (damage, or an I/O error).
    Sql(rusqlite::Error),
    /// The row could not be delivered.
    Row(Undeliverable),
}

/// Why a row was not delivered.
enum Undeliverable {
    /// The visitor (or the disk) failed: every pass stops.
    Fatal(BagError),
    /// The row itself is wrong (a topic id no topic has, a negative timestamp).
    Invalid(String),
}

/// Every row of `messages` from id `from_id` on (all when `None`), in `order`, to `visit`.
fn scan(
    db: &Connection,
    order: &str,
    from_id: Option<i64>,
    visit: &mut dyn FnMut(Row<'_>) -> Result<(), Undeliverable>,
) -> Result<(), Stop> {
    let filter = if from_id.is_some() {
        "WHERE id >= ?1"
    } else {
        ""
    };
    let mut stmt = db
        .prepare(&format!(
            "SELECT id, topic_id, timestamp, data FROM messages {filter} {order}"
        ))
        .map_err(Stop::Sql)?;
    let mut rows = match from_id {
        Some(id) => stmt.query([id]),
        None => stmt.query([]),
    }
    .map_err(Stop::Sql)?;
    while let Some(r) = rows.next().map_err(Stop::Sql)? {
        let data = match r.get_ref(3).map_err(Stop::Sql)? {
            rusqlite::types::ValueRef::Blob(b) => b,
            rusqlite::types::ValueRef::Null => &[],
            other => {
                return Err(Stop::Sql(rusqlite::Error::InvalidColumnType(
                    3,
                    "data".into(),
                    other.data_type(),
                )))
            }
        };
        let row = Row {
            id: r.get(0).map_err(Stop::Sql)?,
            topic_id: r.get(1).map_err(Stop::Sql)?,
            timestamp: r.get(2).map_err(Stop::Sql)?,
            data,
        };
        visit(row).map_err(Stop::Row)?;
    }
    Ok(())
}

/// Hands one row to `visit` as a message of its topic's channel.
fn deliver(
    row: &Row<'_>,
    channels: &HashMap<i64, Channel>,
    summary: &mut FileSummary,
    mode: ReadMode,
    visit: &mut dyn FnMut(MessageRef<'_>) -> Result<(), BagError>,
) -> Result<(), Undeliverable> {
    let Some(channel) = channels.get(&row.topic_id) else {
        if mode == ReadMode::SkipDamaged {
            summary.orphaned_messages += 1;
            return Ok(());
        }
        return Err(Undeliverable::Invalid(format!(
            "message row {} names topic id {}, which the topics table does not have",
            row.id, row.topic_id
        )));
    };
    let Ok(time) = u64::try_from(row.timestamp) else {
        return Err(Undeliverable::Invalid(format!(
            "message row {} has a negative timestamp ({} ns)",
            row.id, row.timestamp
        )));
    };
    if row.data.len() as u64 > RECORD_LIMIT {
        return Err(Undeliverable::Invalid(format!(
            "message row {} holds {} bytes, more than any message read here ({RECORD_LIMIT})",
            row.id,
            row.data.len()
        )));
    }
    visit(MessageRef {
        channel,
        log_time: time,
        publish_time: time,
        data: row.data,
    })
    .map_err(Undeliverable::Fatal)?;
    summary.delivered(time);
    Ok(())
}

/// Why a lenient pass stopped.
enum Skipping {
    Bag(BagError),
    /// Reading the file's pages failed (an I/O error).
    Pages(std::io::Error),
}

/// Reads every row that SQLite can reach, by id: after a read fails, it reads the rows it
/// cannot reach from the file's pages ([`pages`]), goes on from the first later row id that
/// reads, and reports what it skipped. `file` is the database as found, and its length.
fn read_skipping_damage(
    db: &Connection,
    file: (&std::fs::File, u64),
    channels: &HashMap<i64, Channel>,
    summary: &mut FileSummary,
    visit: &mut dyn FnMut(MessageRef<'_>) -> Result<(), BagError>,
) -> Result<(), Skipping> {
    let mut index = None;
    let mut from = i64::MIN;
    loop {
        let mut last = None;
        let mut invalid = Vec::new();
        let result = scan(db, "ORDER BY id", Some(from), &mut |row| {
            last = Some(row.id);
            match deliver(&row, channels, summary, ReadMode::SkipDamaged, visit) {
                Err(Undeliverable::Invalid(what)) => {
                    invalid.push(what);
                    Ok(())
                }
                other => other,
            }
        });
        summary
            .damage
            .extend(invalid.into_iter().map(Damage::unlocated));
        let error = match result {
            Ok(()) => return Ok(()),
            Err(Stop::Row(Undeliverable::Fatal(e))) => return Err(Skipping::Bag(e)),
            Err(Stop::Row(Undeliverable::Invalid(_))) => unreachable!("collected above"),
            Err(Stop::Sql(e)) => e,
        };
        let failed_from = match last {
            Some(id) => id.saturating_add(1),
            None => from,
        };
        let resume = first_readable_after(db, failed_from);
        if index.is_none() {
            index = Some(pages::Pages::index(file.0, file.1).map_err(Skipping::Pages)?);
        }
        let (found, broken) = match index.as_ref().and_then(Option::as_ref) {
            Some(pages) => pages
                .rows_in(failed_from, resume.map_or(i64::MAX, |id| id - 1))
                .map_err(Skipping::Pages)?,
            None => (Vec::new(), 0),
        };
        let rows = match resume {
            Some(id) => format!("message rows {failed_from} to {}", id - 1),
            None if failed_from == i64::MIN => "every message row".to_string(),
            None => format!("message rows from {failed_from} on"),
        };
        let mut what = format!("{rows} unreadable through SQLite ({error})");
        if !found.is_empty() || broken > 0 {
            what.push_str(&format!(
                "; {} of them read from the file's pages instead",
                found.len()
            ));
        }
        if broken > 0 {
            what.push_str(&format!(
                ", {broken} more found there without the pages that held the rest of them"
            ));
        }
        summary.damage.push(Damage::unlocated(what));
        let mut invalid = Vec::new();
        for row in &found {
            let row = Row {
                id: row.id,
                topic_id: row.topic_id,
                timestamp: row.timestamp,
                data: &row.data,
            };
            match deliver(&row, channels, summary, ReadMode::SkipDamaged, visit) {
                Ok(()) => {}
                Err(Undeliverable::Invalid(what)) => invalid.push(what),
                Err(Undeliverable::Fatal(e)) => return Err(Skipping::Bag(e)),
            }
        }
        summary
            .damage
            .extend(invalid.into_iter().map(Damage::unlocated));
        match resume {
            Some(id) => from = id,
            None => return Ok(()),
        }
    }
}

/// The smallest row id above `failed` from which rows read again (found by doubling the
/// distance, then halving it back), or `None` when nothing later reads.
fn first_readable_after(db: &Connection, failed: i64) -> Option<i64> {
    /// What a pass from one row id on meets first.
    enum Probe {
        Reads(i64),
        NoRows,
        Unreadable,
    }
    let probe = |from: i64| {
        let mut first = None;
        match scan(db, "ORDER BY id LIMIT 1", Some(from), &mut |row| {
            first = Some(row.id);
            Ok(())
        }) {
            Ok(()) => first.map_or(Probe::NoRows, Probe::Reads),
            Err(_) => Probe::Unreadable,
        }
    };
    // `bad` fails; `upper` reads or has no rows after it: readable rows, if any, start in
    // between or at `upper`.
    let mut bad = failed;
    let mut step: i64 = 1;
    let mut upper = loop {
        let at = failed.checked_add(step)?;
        match probe(at) {
            Probe::Unreadable => step = step.checked_mul(2)?,
            found => break (at, found),
        }
    };
    while upper.0 - bad > 1 {
        let mid = bad + (upper.0 - bad) / 2;
        match probe(mid) {
            Probe::Unreadable => bad = mid,
            found => upper = (mid, found),
        }
    }
    match upper.1 {
        Probe::Reads(id) => Some(id),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A Humble-layout bag (metadata version 5: `topics` without a hash, `messages`) of three
    /// rows, the second of which names a topic the bag does not have.
    fn humble_bag(dir: &Path) -> std::path::PathBuf {
        let path = dir.join("h_0.db3");
        let db = Connection::open(&path).unwrap();
        db.execute_batch(
            "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                                 serialization_format TEXT NOT NULL,
                                 offered_qos_profiles TEXT NOT NULL);
             CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
                                   timestamp INTEGER NOT NULL, data BLOB NOT NULL);
             INSERT INTO topics VALUES (1, '/a', 'std_msgs/msg/String', 'cdr', '');
             INSERT INTO messages VALUES (1, 1, 30, x'0001');
             INSERT INTO messages VALUES (2, 7, 20, x'0002');
             INSERT INTO messages VALUES (3, 1, 10, x'0003');",
        )
        .unwrap();
        path
    }

    /// Log time and payload of each message read.
    type Messages = Vec<(u64, Vec<u8>)>;

    fn read(path: &Path, mode: ReadMode) -> Result<(FileSummary, Messages), BagError> {
        let mut got = Vec::new();
        let summary = read_file(path, mode, &mut |m| {
            assert_eq!(m.topic(), "/a");
            got.push((m.log_time, m.data.to_vec()));
            Ok(())
        })?;
        Ok((summary, got))
    }

    /// Names of what is in `dir`, sorted.
    fn listing(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    /// Reading writes nothing beside the bag (#33: a WAL-mode bag got SQLite's `-shm` and could
    /// get a `-wal`), and a bag whose last rows are still in its write-ahead log is read whole,
    /// from copies, the log untouched.
    #[test]
    fn reading_writes_nothing_beside_the_bag_and_reads_its_write_ahead_log() {
        let dir = tempfile::tempdir().unwrap();
        let path = humble_bag(dir.path());
        {
            let db = Connection::open(&path).unwrap();
            db.query_row("PRAGMA journal_mode=WAL", [], |_| Ok(()))
                .unwrap();
        }
        let before = listing(dir.path());
        assert_eq!(before, ["h_0.db3"]);
        for mode in [ReadMode::Strict, ReadMode::SkipDamaged] {
            let _ = read(&path, mode);
            assert_eq!(listing(dir.path()), before, "{mode:?}");
        }
        // A writer that has not checkpointed: its rows live in `-wal` (and `-shm`) beside it.
        let writer = Connection::open(&path).unwrap();
        writer
            .execute_batch(
                "PRAGMA wal_autocheckpoint=0;
                 INSERT INTO messages VALUES (4, 1, 40, x'0004');",
            )
            .unwrap();
        let wal = dir.path().join("h_0.db3-wal");
        let log = std::fs::read(&wal).unwrap();
        assert!(!log.is_empty());
        let beside = listing(dir.path());
        let (_, got) = read(&path, ReadMode::SkipDamaged).unwrap();
        assert!(
            got.contains(&(40, vec![0, 4])),
            "the row in the log was read: {got:?}"
        );
        assert_eq!(listing(dir.path()), beside);
        assert_eq!(std::fs::read(&wal).unwrap(), log, "the log is untouched");
        drop(writer);
    }

    #[test]
    fn a_row_of_no_topic_is_an_error_when_strict_and_counted_when_skipping() {
        let dir = tempfile::tempdir().unwrap();
        let path = humble_bag(dir.path());
        assert!(is_sqlite(&path).unwrap());
        let err = read(&path, ReadMode::Strict).unwrap_err().to_string();
        assert!(
            err.contains("h_0.db3") && err.contains("row 2 names topic id 7"),
            "{err}"
        );
        let (summary, got) = read(&path, ReadMode::SkipDamaged).unwrap();
        assert_eq!(got, [(30, vec![0, 1]), (10, vec![0, 3])]);
        assert_eq!((summary.messages, summary.orphaned_messages), (2, 1));
        assert_eq!(summary.expected_messages, Some(3));
    }

    #[test]
    fn strict_reading_plays_in_timestamp_order_and_never_writes_beside_the_bag() {
        let dir = tempfile::tempdir().unwrap();
        let path = humble_bag(dir.path());
        let db = Connection::open(&path).unwrap();
        db.execute("DELETE FROM messages WHERE topic_id = 7", [])
            .unwrap();
        drop(db);
        let before = std::fs::read(&path).unwrap();
        let (summary, got) = read(&path, ReadMode::Strict).unwrap();
        assert_eq!(got, [(10, vec![0, 3]), (30, vec![0, 1])]);
        assert!(summary.is_intact());
        assert_eq!(std::fs::read(&path).unwrap(), before);
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["h_0.db3"]);
    }

    #[test]
    fn a_file_that_is_not_a_database_is_not_taken_for_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.db3");
        std::fs::write(&path, b"SQLite format 2\0 and more").unwrap();
        assert!(!is_sqlite(&path).unwrap());
    }
}
