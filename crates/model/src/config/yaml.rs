//! The one YAML parser every input goes through (configurations, excitation lists, a bag's
//! metadata.yaml), bounded in size and nesting, and the one file reader that feeds it: only
//! regular files, only up to a size limit, so a FIFO or `/dev/zero` is refused, not read forever.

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
///
/// serde-saphyr is panic-free and budgets what it parses (nesting to [`MAX_DEPTH`], nodes,
/// aliases, scalar bytes): a pathological text is refused in linear time.
pub fn from_str<T: DeserializeOwned>(text: &str) -> Result<T, YamlError> {
    if text.len() > MAX_BYTES {
        return Err(whole(format!(
            "{} bytes of YAML, more than the {MAX_BYTES}-byte limit",
            text.len()
        )));
    }
    let mut budget = serde_saphyr::Budget::default();
    budget.max_depth = MAX_DEPTH;
    budget.flow_nesting_limit = MAX_DEPTH;
    let mut options = serde_saphyr::Options::default();
    options.budget = Some(budget);
    options.with_snippet = false;
    let mut path = None;
    serde_saphyr::with_deserializer_from_str_with_options(text, options, |deserializer| {
        serde_path_to_error::deserialize(deserializer).map_err(|e| {
            path = Some(e.path().to_string());
            e.into_inner()
        })
    })
    .map_err(|e| YamlError {
        path: match path.as_deref() {
            None | Some(".") => "(document)".to_string(),
            Some(p) => p.to_string(),
        },
        message: describe(&e, text),
    })
}

/// The parser's message, with the offending text where it leaves it out ("invalid floating
/// point" says neither what was written nor that a number was expected).
fn describe(error: &serde_saphyr::Error, text: &str) -> String {
    let message = error.to_string();
    if message.contains("recursion limit") {
        return format!("nested deeper than {MAX_DEPTH} levels: {message}");
    }
    if let serde_saphyr::Error::Budget { breach, location } = error.original_error() {
        use serde_saphyr::budget::BudgetBreach;
        let what = match breach {
            BudgetBreach::Depth { .. } => format!("nested deeper than {MAX_DEPTH} levels"),
            BudgetBreach::Nodes { .. } => format!(
                "more than {} values (mappings, sequences and scalars) in one document, the \
                 parser's limit",
                serde_saphyr::Budget::default().max_nodes
            ),
            other => format!("beyond the parser's limits ({other:?})"),
        };
        return format!(
            "{what}, at line {}, column {}",
            location.line(),
            location.column()
        );
    }
    let serde_saphyr::Error::InvalidScalar { ty, location } = error.original_error() else {
        return message;
    };
    let written = usize::try_from(location.line())
        .ok()
        .and_then(|line| text.lines().nth(line.checked_sub(1)?))
        .and_then(|line| {
            let column = usize::try_from(location.column()).ok()?.checked_sub(1)?;
            let rest = line.get(column..)?;
            let end = rest.find([',', ']', '}', '#']).unwrap_or(rest.len());
            Some(rest[..end].trim().to_string())
        })
        .unwrap_or_default();
    format!(
        "invalid type: `{written}` where a {ty} number belongs, at line {}, column {}",
        location.line(),
        location.column()
    )
}

/// Serialises `value` as YAML.
pub fn to_string<T: Serialize>(value: &T) -> Result<String, serde_saphyr::SerializeError> {
    serde_saphyr::to_string(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deep_nesting_is_refused_by_the_parsers_budget() {
        let deep = "[".repeat(80_000) + &"]".repeat(80_000);
        let e = from_str::<serde_json::Value>(&deep).unwrap_err();
        assert_eq!(e.path, "(document)");
        let block: String = (0..2_000)
            .map(|i| format!("{}k{i}:\n", " ".repeat(i)))
            .collect();
        assert!(from_str::<serde_json::Value>(&block).is_err());
        // A long list breaks the node budget, and says so (not "nesting").
        let long = format!("[{}]", vec!["1"; 300_000].join(","));
        let e = from_str::<serde_json::Value>(&long).unwrap_err();
        assert!(
            e.message.starts_with("more than 250000 values") && !e.message.contains("nest"),
            "{e}"
        );
        let fine = "a:\n  b:\n    c: [1, [2, {d: 3}]]\n";
        assert!(from_str::<serde_json::Value>(fine).is_ok());
    }
}
