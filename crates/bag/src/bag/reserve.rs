//! Space held in reserve ahead of a recording, so that a bag can always be closed.
//!
//! Beyond what a bag's file has written, blocks are preallocated for closing it (`fallocate` with
//! `FALLOC_FL_KEEP_SIZE`: the file's size does not change): the rest of the chunk being written,
//! its message index and the summary. When the file system cannot give more (full, over quota),
//! [`Reserve::is_low`] turns true; the writer then takes no more messages and closes the bag in the
//! space it still holds, so a full disk leaves a bag that every reader opens. On a file system
//! without `fallocate` nothing is reserved and a full disk fails the write itself.

use std::fs::File;
use std::io::{self, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

/// Space always held beyond the end of a file, bytes: a whole chunk (768 KiB before compression)
/// with its message index fits, plus what the summary grows by ([`SUMMARY_SHARE`]).
const BASE: u64 = 1 << 20;
/// The summary indexes every chunk (about 120 bytes per 100–300 KB chunk): 1/256 of the file
/// covers it many times over.
const SUMMARY_SHARE: u64 = 256;
/// Reserve in steps this much beyond what is needed, so that `fallocate` is called once per MiB
/// written, not per write.
const STEP: u64 = 1 << 20;

/// Whether the reserve still holds: shared by the file and the writer that must stop.
#[derive(Debug, Default)]
pub struct Reserve {
    low: AtomicBool,
    why: OnceLock<String>,
}

impl Reserve {
    /// The file system refused more space: close the bag now, in the space still reserved.
    pub fn is_low(&self) -> bool {
        self.low.load(Ordering::Acquire)
    }

    /// Why the reserve could not grow (the file system's error).
    pub fn why(&self) -> &str {
        self.why.get().map_or("", String::as_str)
    }

    fn set_low(&self, why: String) {
        let _ = self.why.set(why);
        self.low.store(true, Ordering::Release);
    }
}

/// The space a file of `end` bytes keeps reserved beyond its end.
fn margin(end: u64) -> u64 {
    BASE + end / SUMMARY_SHARE
}

/// A file that keeps [`margin`] bytes allocated beyond the furthest byte written.
#[derive(Debug)]
pub struct ReservedFile {
    file: File,
    pos: u64,
    /// The furthest byte written.
    end: u64,
    /// Allocated up to here.
    allocated: u64,
    /// `false` where the file system has no `fallocate`.
    supported: bool,
    reserve: Arc<Reserve>,
}

impl ReservedFile {
    /// `file`, new and empty, with its first reserve allocated.
    pub fn new(file: File) -> ReservedFile {
        let mut f = ReservedFile {
            file,
            pos: 0,
            end: 0,
            allocated: 0,
            supported: true,
            reserve: Arc::new(Reserve::default()),
        };
        f.grow(0);
        f
    }

    pub fn reserve(&self) -> Arc<Reserve> {
        self.reserve.clone()
    }

    pub fn get_ref(&self) -> &File {
        &self.file
    }

    /// Keeps `margin(end)` allocated beyond `end`, or marks the reserve low.
    fn grow(&mut self, end: u64) {
        let need = end + margin(end);
        if !self.supported || self.reserve.is_low() || need <= self.allocated {
            return;
        }
        let mut last = None;
        for target in [need + STEP, need] {
            match allocate(&self.file, self.allocated, target - self.allocated) {
                Ok(()) => {
                    self.allocated = target;
                    return;
                }
                Err(e) => last = Some(e),
            }
        }
        let e = last.expect("tried at least once");
        match e.raw_os_error() {
            Some(libc::EOPNOTSUPP | libc::ENOSYS) => self.supported = false,
            _ => self.reserve.set_low(e.to_string()),
        }
    }

    /// Gives back the space reserved beyond the end (after the bag is closed): ext4 and XFS free
    /// it on a truncation to the file's own size, tmpfs only when the range is punched out.
    pub fn release(&mut self) {
        if self.supported && self.allocated > self.end {
            // SAFETY: fallocate on an open descriptor; the range lies beyond the file's size.
            unsafe {
                libc::fallocate(
                    self.file.as_raw_fd(),
                    libc::FALLOC_FL_PUNCH_HOLE | libc::FALLOC_FL_KEEP_SIZE,
                    self.end as libc::off_t,
                    (self.allocated - self.end) as libc::off_t,
                );
            }
            let _ = self.file.set_len(self.end);
            self.allocated = self.end;
        }
    }
}

/// Allocates `len` bytes of `file` from `offset` without changing its size.
pub fn allocate(file: &File, offset: u64, len: u64) -> io::Result<()> {
    let (Ok(offset), Ok(len)) = (libc::off_t::try_from(offset), libc::off_t::try_from(len)) else {
        return Err(io::Error::from_raw_os_error(libc::EFBIG));
    };
    // SAFETY: fallocate on an open descriptor with in-range arguments.
    let r = unsafe { libc::fallocate(file.as_raw_fd(), libc::FALLOC_FL_KEEP_SIZE, offset, len) };
    if r == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

impl Write for ReservedFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.grow(self.end.max(self.pos + buf.len() as u64));
        let n = self.file.write(buf)?;
        self.pos += n as u64;
        self.end = self.end.max(self.pos);
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

impl Seek for ReservedFile {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        self.pos = self.file.seek(to)?;
        Ok(self.pos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reserve_stays_ahead_of_the_end_and_is_given_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f");
        let mut f = ReservedFile::new(File::create(&path).unwrap());
        if !f.supported {
            eprintln!("*** this file system has no fallocate: nothing to test here ***");
            return;
        }
        let chunk = vec![7u8; 300_000];
        for _ in 0..10 {
            f.write_all(&chunk).unwrap();
            assert!(f.allocated >= f.end + margin(f.end), "{f:?}");
        }
        f.seek(SeekFrom::Start(10)).unwrap();
        f.write_all(b"back").unwrap();
        assert_eq!((f.pos, f.end), (14, 3_000_000));
        let blocks = |p: &std::path::Path| {
            use std::os::unix::fs::MetadataExt;
            std::fs::metadata(p).unwrap().blocks() * 512
        };
        assert!(blocks(&path) >= 3_000_000 + BASE);
        f.release();
        assert_eq!(std::fs::metadata(&path).unwrap().len(), 3_000_000);
        assert!(blocks(&path) < 3_000_000 + BASE / 2, "{}", blocks(&path));
        assert!(!f.reserve().is_low());
    }
}
