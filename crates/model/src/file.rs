//! The files a user names: inputs opened only when regular and never with a blocking open, and
//! no output that is one of the inputs.

use std::fs::{File, OpenOptions};
use std::io::{self, Read};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

/// Why a file a user named was not read, or may not be written.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// It could not be opened or read, or it is not a regular file.
    #[error("{0}")]
    Io(#[from] io::Error),
    /// It holds more than its reader takes.
    #[error("{len} bytes, more than the {limit}-byte limit")]
    TooLarge { len: u64, limit: usize },
    /// It grew past the limit while it was read.
    #[error("more than the {limit}-byte limit")]
    GrewTooLarge { limit: usize },
    /// The output to write is one of the command's inputs.
    #[error("{}: is {}, an input of this command: choose another file to write", .output.display(), .input.display())]
    IsAnInput { output: PathBuf, input: PathBuf },
}

/// Why a FIFO, device or directory is refused.
pub const NOT_REGULAR: &str = "not a regular file (a FIFO, device or directory is not read)";

/// Opens `path` for reading and returns it with its length in bytes, if it is a regular file.
///
/// The open is non-blocking: opening a FIFO would otherwise wait for a writer, and the check
/// is made on the opened file, so nothing can swap the path in between. `O_NONBLOCK` has no
/// effect on reads from a regular file.
pub fn open_regular(path: &Path) -> io::Result<(File, u64)> {
    let file = OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)?;
    let meta = file.metadata()?;
    if !meta.is_file() {
        return Err(io::Error::new(io::ErrorKind::InvalidInput, NOT_REGULAR));
    }
    Ok((file, meta.len()))
}

/// Reads a text file of at most `limit` bytes; refuses anything but a regular file.
pub fn read_text_file(path: &Path, limit: usize) -> Result<String, FileError> {
    let (file, len) = open_regular(path)?;
    if len > limit as u64 {
        return Err(FileError::TooLarge { len, limit });
    }
    let mut text = String::new();
    file.take(limit as u64 + 1).read_to_string(&mut text)?;
    if text.len() > limit {
        return Err(FileError::GrewTooLarge { limit });
    }
    Ok(text)
}

/// Why a path that is neither a bag folder nor a file is not a bag: it is missing, or it is a
/// FIFO or device.
pub fn not_a_bag(path: &Path) -> io::Error {
    match std::fs::metadata(path) {
        Ok(_) => io::Error::new(io::ErrorKind::InvalidInput, NOT_REGULAR),
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            io::Error::new(io::ErrorKind::NotFound, "no such bag")
        }
        Err(e) => e,
    }
}

/// Refuses to write `output` when it is one of `inputs`: the same file, by device and inode,
/// whatever the paths say. A slip of the keyboard must not turn a recording into a CSV.
pub fn check_not_an_input(output: &Path, inputs: &[PathBuf]) -> Result<(), FileError> {
    use std::os::unix::fs::MetadataExt;
    let Ok(target) = std::fs::metadata(output) else {
        return Ok(()); // a new file cannot be an input
    };
    for input in inputs {
        if let Ok(m) = std::fs::metadata(input) {
            if (m.dev(), m.ino()) == (target.dev(), target.ino()) {
                return Err(FileError::IsAnInput {
                    output: output.to_path_buf(),
                    input: input.clone(),
                });
            }
        }
    }
    Ok(())
}

/// `text` from outside (a peer's frame id, a line of a user's file) cut to `max` characters for
/// a message, saying how long it was.
pub fn clip(text: &str, max: usize) -> std::borrow::Cow<'_, str> {
    match text.char_indices().nth(max) {
        None => text.into(),
        Some((end, _)) => format!("{}… ({} bytes in all)", &text[..end], text.len()).into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outside_text_is_clipped_saying_how_long_it_was() {
        assert_eq!(clip("drive_unit", 120), "drive_unit");
        let long = "é".repeat(100_000);
        let clipped = clip(&long, 120);
        assert_eq!(
            clipped.chars().count(),
            120 + " (200000 bytes in all)".len() + 1
        );
        assert!(clipped.ends_with("(200000 bytes in all)"));
    }

    #[test]
    fn a_fifo_is_refused_without_blocking_and_a_file_is_opened() {
        let dir = std::env::temp_dir().join(format!("mountsim-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("pipe");
        let c = std::ffi::CString::new(fifo.as_os_str().as_encoded_bytes()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = open_regular(&fifo).unwrap_err();
        assert_eq!(e.to_string(), NOT_REGULAR);
        assert_eq!(open_regular(&dir).unwrap_err().to_string(), NOT_REGULAR);
        assert!(open_regular(Path::new("/dev/zero")).is_err());
        let plain = dir.join("plain");
        std::fs::write(&plain, b"12345").unwrap();
        assert_eq!(open_regular(&plain).unwrap().1, 5);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
