//! The one YAML parser every input goes through (configurations, excitation lists, a bag's
//! metadata.yaml), bounded in size and nesting, and the one file reader that feeds it: only
//! regular files, only up to a size limit, so a FIFO or `/dev/zero` is refused, not read forever.

use std::io::Read;
use std::path::Path;

use serde::de::DeserializeOwned;
use serde::Serialize;

/// The largest YAML text parsed, bytes (a configuration of hundreds of mounts is ~100 kB).
pub const MAX_BYTES: usize = 4 << 20;
/// The deepest nesting of mappings and sequences parsed (a configuration needs 6).
pub const MAX_DEPTH: usize = 64;

/// Why YAML text could not be read into the expected type.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("field `{path}`: {message}")]
pub struct YamlError {
    /// Where in the document, e.g. `mounts[1].sensor.noise_std` (`(document)` for the top).
    pub path: String,
    pub message: String,
}

fn whole(message: impl Into<String>) -> YamlError {
    YamlError {
        path: "(document)".into(),
        message: message.into(),
    }
}

/// Parses `text` as a `T`, naming the field of the first error.
pub fn from_str<T: DeserializeOwned>(text: &str) -> Result<T, YamlError> {
    if text.len() > MAX_BYTES {
        return Err(whole(format!(
            "{} bytes of YAML, more than the {MAX_BYTES}-byte limit",
            text.len()
        )));
    }
    let depth = nesting_depth(text);
    if depth > MAX_DEPTH {
        return Err(whole(format!(
            "nested {depth} levels deep, more than the limit of {MAX_DEPTH}"
        )));
    }
    let deserializer = serde_yaml::Deserializer::from_str(text);
    serde_path_to_error::deserialize(deserializer).map_err(|e| YamlError {
        path: match e.path().to_string() {
            p if p == "." => "(document)".to_string(),
            p => p,
        },
        message: e.inner().to_string(),
    })
}

/// Serialises `value` as YAML.
pub fn to_string<T: Serialize>(value: &T) -> Result<String, String> {
    serde_yaml::to_string(value).map_err(|e| e.to_string())
}

/// An upper bound of the nesting depth of a YAML text: flow brackets and block indentation
/// levels, counted without parsing (so that a pathological text is refused in linear time).
fn nesting_depth(text: &str) -> usize {
    let mut deepest = 0usize;
    let mut flow = 0usize;
    let mut indents: Vec<usize> = Vec::new();
    for line in text.lines() {
        let content = line.trim_start_matches([' ', '-']);
        if content.is_empty() || content.starts_with('#') {
            continue;
        }
        // Block nesting: each deeper indentation (a `- ` counts as indentation) opens a level.
        let indent = line.len() - content.len();
        while indents.last().is_some_and(|&i| i >= indent) && flow == 0 {
            indents.pop();
        }
        if flow == 0 {
            indents.push(indent);
        }
        let dashes = line
            .trim_start()
            .bytes()
            .take_while(|&b| b == b'-' || b == b' ');
        let block = indents.len() + dashes.filter(|&b| b == b'-').count();
        for b in content.bytes() {
            match b {
                b'[' | b'{' => {
                    flow += 1;
                    deepest = deepest.max(block + flow);
                }
                b']' | b'}' => flow = flow.saturating_sub(1),
                _ => {}
            }
        }
        deepest = deepest.max(block + flow);
    }
    deepest
}

/// Reads a text file of at most `limit` bytes; refuses anything but a regular file.
pub fn read_text_file(path: &Path, limit: usize) -> Result<String, String> {
    // Before opening: opening a FIFO blocks until someone writes to it.
    let meta = std::fs::metadata(path).map_err(|e| e.to_string())?;
    if !meta.is_file() {
        return Err("not a regular file (a FIFO, device or directory is not read)".into());
    }
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    if meta.len() > limit as u64 {
        return Err(format!(
            "{} bytes, more than the {limit}-byte limit",
            meta.len()
        ));
    }
    let mut text = String::new();
    file.take(limit as u64 + 1)
        .read_to_string(&mut text)
        .map_err(|e| e.to_string())?;
    if text.len() > limit {
        return Err(format!("more than the {limit}-byte limit"));
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_counts_blocks_and_flows() {
        assert_eq!(nesting_depth("a: 1\nb: 2\n"), 1);
        assert!(nesting_depth("a:\n  b:\n    c: 1\n") >= 3);
        assert!(nesting_depth("a: [[[[1]]]]\n") >= 5);
        let deep = "[".repeat(80_000) + &"]".repeat(80_000);
        assert!(nesting_depth(&deep) > MAX_DEPTH);
        let e = from_str::<serde_yaml::Value>(&deep).unwrap_err();
        assert!(e.message.contains("nested"), "{e}");
    }
}
