//! What `bag info` reports: per topic its type, count, span and rate; the files, their profile and
//! the run's metadata records. Every CRC is checked on the way (as every reader here does).

use std::collections::{BTreeMap, BTreeSet};

use super::reader::{Bag, FileSummary, ReadMode};
use super::BagError;
use crate::msg::schema::WRENCH_STAMPED;
use crate::msg::WrenchStamped;

/// One topic of a bag.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicSummary {
    pub type_name: String,
    pub count: u64,
    /// First and last log time, ns.
    pub first_ns: u64,
    pub last_ns: u64,
    /// Distinct frame ids of a WrenchStamped topic (`/mount/force` carries one per mount), else 1.
    pub frames: usize,
}

impl TopicSummary {
    /// Messages per second per frame id over the bag's `duration_s` (one mount's rate on
    /// `/mount/force`, not the sum of all mounts').
    pub fn rate_hz(&self, duration_s: f64) -> f64 {
        if duration_s > 0.0 {
            (self.count as f64 / self.frames.max(1) as f64 - 1.0) / duration_s
        } else {
            0.0
        }
    }
}

/// A bag's summary.
#[derive(Debug, Clone)]
pub struct BagSummary {
    pub topics: BTreeMap<String, TopicSummary>,
    pub files: Vec<FileSummary>,
    /// From the first message to the last, s.
    pub duration_s: f64,
    pub messages: u64,
}

/// Reads every message of `bag` (checked as `mode` says) and sums it up.
pub fn summarize(bag: &Bag, mode: ReadMode) -> Result<BagSummary, BagError> {
    let mut topics: BTreeMap<String, TopicSummary> = BTreeMap::new();
    let mut frames: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let files = bag.for_each_message_in(mode, |m| {
        let entry = topics
            .entry(m.topic().to_string())
            .or_insert_with(|| TopicSummary {
                type_name: m.type_name().to_string(),
                count: 0,
                first_ns: u64::MAX,
                last_ns: 0,
                frames: 1,
            });
        entry.count += 1;
        entry.first_ns = entry.first_ns.min(m.log_time);
        entry.last_ns = entry.last_ns.max(m.log_time);
        if m.type_name() == WRENCH_STAMPED {
            if let Ok(w) = WrenchStamped::decode_cdr(m.data) {
                let set = frames.entry(m.topic().to_string()).or_default();
                if !set.contains(&*w.frame_id) {
                    set.insert(w.frame_id.to_string());
                }
            }
        }
        Ok(())
    })?;
    for (topic, set) in frames {
        if let Some(t) = topics.get_mut(&topic) {
            t.frames = set.len().max(1);
        }
    }
    let start = topics.values().map(|t| t.first_ns).min().unwrap_or(0);
    let end = topics.values().map(|t| t.last_ns).max().unwrap_or(0);
    Ok(BagSummary {
        messages: topics.values().map(|t| t.count).sum(),
        duration_s: end.saturating_sub(start) as f64 * 1e-9,
        topics,
        files,
    })
}
