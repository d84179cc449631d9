//! Rows of rosbag2's `messages` table read straight from the database's pages, for rows SQLite
//! cannot reach through the table's B-tree: a file cut short loses the interior pages SQLite
//! appended last, which lead to leaves that are still there (a rosbags bag cut at a quarter kept
//! 15 000 rows on its leaf pages and SQLite reached none). What SQLite's own `.recover` does, for
//! the one table shape a bag has (<https://www.sqlite.org/fileformat2.html>, "B-tree Pages").
//!
//! A table-leaf cell whose record is `(NULL, integer, integer, blob)` is a message row: the
//! `INTEGER PRIMARY KEY` id is stored as NULL and is the cell's rowid. No other table of a bag
//! (`topics`, `schema`, `metadata`, `message_definitions`: text columns) has that shape.

use std::fs::File;
use std::io;
use std::os::unix::fs::FileExt;

use crate::bag::reader::RECORD_LIMIT;

/// The b-tree page type of a table's leaf.
const TABLE_LEAF: u8 = 0x0D;

/// A message row read from a page.
pub(super) struct PageRow {
    pub id: i64,
    pub topic_id: i64,
    pub timestamp: i64,
    pub data: Vec<u8>,
}

/// A leaf page holding message rows, and the range of their ids.
struct Leaf {
    page: u32,
    first: i64,
    last: i64,
}

/// The message-row leaves of one database file, found by reading every page once.
pub(super) struct Pages<'f> {
    file: &'f File,
    page_size: usize,
    /// Bytes of a page that hold data (the page size less the reserved tail).
    usable: usize,
    /// Whole pages in the file.
    count: u32,
    leaves: Vec<Leaf>,
}

impl<'f> Pages<'f> {
    /// Indexes `file` (`len` bytes): `None` when its header gives no sound page size.
    pub fn index(file: &'f File, len: u64) -> io::Result<Option<Pages<'f>>> {
        let mut header = [0u8; 100];
        if len < 100 {
            return Ok(None);
        }
        file.read_exact_at(&mut header, 0)?;
        let page_size = match u16::from_be_bytes([header[16], header[17]]) {
            1 => 65_536,
            n if n >= 512 && n.is_power_of_two() => usize::from(n),
            _ => return Ok(None),
        };
        let usable = page_size - usize::from(header[20]);
        if usable < 480 {
            return Ok(None);
        }
        let count = u32::try_from(len / page_size as u64).unwrap_or(u32::MAX);
        let mut pages = Pages {
            file,
            page_size,
            usable,
            count,
            leaves: Vec::new(),
        };
        let mut page = vec![0u8; page_size];
        for number in 1..=count {
            pages.read_page(number, &mut page)?;
            let mut ids = message_cells(&page, number, usable).map(|cell| cell.id);
            if let Some(first) = ids.next() {
                let (first, last) = ids.fold((first, first), |(a, b), id| (a.min(id), b.max(id)));
                pages.leaves.push(Leaf {
                    page: number,
                    first,
                    last,
                });
            }
        }
        Ok(Some(pages))
    }

    /// Every message row with an id in `from..=to` that the pages hold whole, by id (one per
    /// id: the first page's, should a stale copy exist), and how many were found but not whole
    /// (an overflow page lost).
    pub fn rows_in(&self, from: i64, to: i64) -> io::Result<(Vec<PageRow>, u64)> {
        let mut rows: Vec<PageRow> = Vec::new();
        let mut broken = 0;
        let mut page = vec![0u8; self.page_size];
        for leaf in self
            .leaves
            .iter()
            .filter(|l| l.last >= from && l.first <= to)
        {
            self.read_page(leaf.page, &mut page)?;
            for cell in message_cells(&page, leaf.page, self.usable) {
                if !(from..=to).contains(&cell.id) {
                    continue;
                }
                match self.payload(&page, &cell)? {
                    Some(payload) => match message_row(cell.id, &payload) {
                        Some(row) => rows.push(row),
                        None => broken += 1,
                    },
                    None => broken += 1,
                }
            }
        }
        rows.sort_by_key(|r| r.id);
        rows.dedup_by_key(|r| r.id);
        Ok((rows, broken))
    }

    fn read_page(&self, number: u32, page: &mut [u8]) -> io::Result<()> {
        self.file
            .read_exact_at(page, u64::from(number - 1) * self.page_size as u64)
    }

    /// A cell's whole payload: its local part and its overflow chain, `None` when the chain
    /// leads off the file or loops.
    fn payload(&self, page: &[u8], cell: &Cell) -> io::Result<Option<Vec<u8>>> {
        let mut payload = page[cell.local.clone()].to_vec();
        let mut next = cell.overflow;
        let mut overflow = vec![0u8; self.page_size];
        let mut hops = 0u32;
        while payload.len() < cell.payload_len {
            if next == 0 || next > self.count || hops >= self.count {
                return Ok(None);
            }
            self.read_page(next, &mut overflow)?;
            next = u32::from_be_bytes([overflow[0], overflow[1], overflow[2], overflow[3]]);
            let take = (cell.payload_len - payload.len()).min(self.usable - 4);
            payload.extend_from_slice(&overflow[4..4 + take]);
            hops += 1;
        }
        Ok(Some(payload))
    }
}

/// A table-leaf cell whose record has a message row's shape.
struct Cell {
    id: i64,
    payload_len: usize,
    /// Where its payload's local part lies in the page.
    local: std::ops::Range<usize>,
    /// The first overflow page (0 when the payload is all local).
    overflow: u32,
}

/// The message-shaped cells of `page` (page `number`), when it is a table leaf.
fn message_cells(page: &[u8], number: u32, usable: usize) -> impl Iterator<Item = Cell> + '_ {
    let at = if number == 1 { 100 } else { 0 };
    let leaf = page.get(at) == Some(&TABLE_LEAF);
    let cells = if leaf {
        page.get(at + 3..at + 5)
            .map_or(0, |b| usize::from(u16::from_be_bytes([b[0], b[1]])))
    } else {
        0
    };
    (0..cells).filter_map(move |k| {
        let pointer = page.get(at + 8 + 2 * k..at + 10 + 2 * k)?;
        let offset = usize::from(u16::from_be_bytes([pointer[0], pointer[1]]));
        let cell = cell_at(page, offset, usable)?;
        let header = page.get(cell.local.clone())?;
        message_shape(header).then_some(cell)
    })
}

/// The cell at `offset` of a table-leaf page (file format 1.6: payload size, rowid, payload).
fn cell_at(page: &[u8], offset: usize, usable: usize) -> Option<Cell> {
    let mut at = offset;
    let payload_len = usize::try_from(varint(page, &mut at)?).ok()?;
    let id = varint(page, &mut at)? as i64;
    if payload_len as u64 > RECORD_LIMIT + 64 {
        return None;
    }
    // How much of the payload the page holds itself (the rest is in overflow pages).
    let most = usable - 35;
    let local_len = if payload_len <= most {
        payload_len
    } else {
        let least = (usable - 12) * 32 / 255 - 23;
        let k = least + (payload_len - least) % (usable - 4);
        if k <= most {
            k
        } else {
            least
        }
    };
    let local = at..at.checked_add(local_len)?;
    if local.end > usable.min(page.len()) {
        return None;
    }
    let overflow = if local_len < payload_len {
        let b = page.get(local.end..local.end + 4)?;
        u32::from_be_bytes([b[0], b[1], b[2], b[3]])
    } else {
        0
    };
    Some(Cell {
        id,
        payload_len,
        local,
        overflow,
    })
}

/// The serial types of a record (its header), when they fit in `record`.
fn serial_types(record: &[u8]) -> Option<(Vec<u64>, usize)> {
    let mut at = 0;
    let header_len = usize::try_from(varint(record, &mut at)?).ok()?;
    if header_len > record.len() || header_len > 64 {
        return None;
    }
    let mut types = Vec::new();
    while at < header_len {
        types.push(varint(&record[..header_len], &mut at)?);
    }
    Some((types, header_len))
}

/// Whether a record's header says `(NULL, integer, integer, blob)`.
fn message_shape(record: &[u8]) -> bool {
    let integer = |t: u64| matches!(t, 1..=6 | 8 | 9);
    matches!(serial_types(record), Some((types, _))
        if types.len() == 4 && types[0] == 0 && integer(types[1]) && integer(types[2])
            && types[3] >= 12 && types[3] % 2 == 0)
}

/// The message row a whole record holds.
fn message_row(id: i64, record: &[u8]) -> Option<PageRow> {
    let (types, mut at) = serial_types(record)?;
    if !message_shape(record) {
        return None;
    }
    let mut integer = |t: u64| -> Option<i64> {
        let width = match t {
            8 => return Some(0),
            9 => return Some(1),
            1..=4 => t as usize,
            5 => 6,
            6 => 8,
            _ => return None,
        };
        let bytes = record.get(at..at + width)?;
        at += width;
        // Big-endian two's complement of `width` bytes, sign-extended.
        let unsigned = bytes.iter().fold(0u64, |v, &b| v << 8 | u64::from(b));
        let shift = 64 - 8 * width as u32;
        Some(((unsigned << shift) as i64) >> shift)
    };
    let topic_id = integer(types[1])?;
    let timestamp = integer(types[2])?;
    let len = usize::try_from((types[3] - 12) / 2).ok()?;
    let data = record.get(at..at.checked_add(len)?)?.to_vec();
    Some(PageRow {
        id,
        topic_id,
        timestamp,
        data,
    })
}

/// SQLite's variable-length integer at `*at` (1 to 9 bytes, big-endian, 7 bits a byte but the
/// ninth's 8), advancing `*at`.
fn varint(bytes: &[u8], at: &mut usize) -> Option<u64> {
    let mut value = 0u64;
    for k in 0..9 {
        let b = *bytes.get(*at)?;
        *at += 1;
        if k == 8 {
            return Some(value << 8 | u64::from(b));
        }
        value = value << 7 | u64::from(b & 0x7f);
        if b & 0x80 == 0 {
            return Some(value);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use rusqlite::Connection;

    #[test]
    fn varints_read_as_sqlite_writes_them() {
        let read = |b: &[u8]| varint(b, &mut 0);
        assert_eq!(read(&[0x05]), Some(5));
        assert_eq!(read(&[0x81, 0x00]), Some(128));
        assert_eq!(read(&[0xff; 9]), Some(u64::MAX));
        assert_eq!(read(&[0x81]), None);
    }

    /// Every row of an intact bag's `messages`, read from its pages, equals what SQLite reads:
    /// small rows, rows with negative and 8-byte integers, and rows spilling into overflow pages.
    #[test]
    fn the_pages_hold_what_sqlite_reads() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("b_0.db3");
        let db = Connection::open(&path).unwrap();
        db.execute_batch(
            "PRAGMA page_size=1024;
             CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                                 serialization_format TEXT NOT NULL);
             CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
                                   timestamp INTEGER NOT NULL, data BLOB NOT NULL);
             CREATE INDEX timestamp_idx ON messages (timestamp ASC);
             INSERT INTO topics VALUES (1, '/a', 'std_msgs/msg/String', 'cdr');",
        )
        .unwrap();
        let mut expected = Vec::new();
        for k in 0..600i64 {
            let len = match k % 50 {
                0 => 5000,
                7 => 1013,
                _ => (k % 90) as usize,
            };
            let data: Vec<u8> = (0..len).map(|i| (i as i64 * 7 + k) as u8).collect();
            let (topic, stamp) = (k % 3 - 1, 1_700_000_000_000_000_000 + k * 250_000);
            let stamp = if k == 5 { -3 } else { stamp };
            db.execute(
                "INSERT INTO messages(topic_id, timestamp, data) VALUES (?1, ?2, ?3)",
                rusqlite::params![topic, stamp, data],
            )
            .unwrap();
            expected.push((k + 1, topic, stamp, data));
        }
        drop(db);
        let file = File::open(&path).unwrap();
        let len = file.metadata().unwrap().len();
        let pages = Pages::index(&file, len).unwrap().expect("a sound header");
        let (rows, broken) = pages.rows_in(i64::MIN, i64::MAX).unwrap();
        assert_eq!(broken, 0);
        let got: Vec<_> = rows
            .into_iter()
            .map(|r| (r.id, r.topic_id, r.timestamp, r.data))
            .collect();
        assert_eq!(got, expected);
        let (some, _) = pages.rows_in(100, 119).unwrap();
        assert_eq!(
            some.iter().map(|r| r.id).collect::<Vec<_>>(),
            (100..120).collect::<Vec<_>>()
        );
    }
}
