//! Rebuilding a bag after a crash: every message of every complete chunk is copied into a fresh,
//! fully indexed MCAP file, and metadata.yaml is written from what was found.

use std::collections::{BTreeMap, HashMap};
use std::fs::{self, File};
use std::io::BufWriter;
use std::path::Path;

use super::metadata::{BagInfo, TopicCount, TopicMetadata};
use super::reader::{read_file, Bag, MessageRef};
use super::writer::{file_name_for, write_metadata_yaml, write_options};
use super::BagError;

/// What recovery kept.
#[derive(Debug, Clone)]
pub struct Recovered {
    pub messages: u64,
    /// Why the original stopped being readable, if it did.
    pub damaged_tail: Option<String>,
    pub info: BagInfo,
}

/// Recovers the bag in `dir` in place.
pub fn recover(dir: &Path) -> Result<Recovered, BagError> {
    let source = match Bag::open(dir) {
        Ok(bag) => bag
            .files
            .first()
            .cloned()
            .ok_or_else(|| BagError::NotABag(dir.to_path_buf()))?,
        // A crashed recording has no metadata.yaml, or one that lists nothing useful.
        Err(_) => dir.join(file_name_for(dir)),
    };
    if !source.exists() {
        return Err(BagError::NotABag(dir.to_path_buf()));
    }
    let target_name = source
        .file_name()
        .and_then(|n| n.to_str())
        .map(str::to_string)
        .unwrap_or_else(|| file_name_for(dir));
    let tmp = dir.join(format!("{target_name}.recovering"));
    let file = File::create(&tmp).map_err(|e| BagError::io(&tmp, e))?;
    let mut out = write_options()
        .create(BufWriter::new(file))
        .map_err(|e| BagError::mcap(&tmp, e))?;

    let mut channel_ids: HashMap<u16, u16> = HashMap::new();
    let mut topics: BTreeMap<String, (String, String, u64)> = BTreeMap::new();
    let mut bounds: Option<(u64, u64)> = None;
    let mut copy = |m: MessageRef<'_>| -> Result<(), BagError> {
        let channel = match channel_ids.get(&m.channel.id) {
            Some(id) => *id,
            None => {
                let s = &m.channel.schema;
                let schema = out
                    .add_schema(&s.name, &s.encoding, &s.data)
                    .map_err(|e| BagError::mcap(&tmp, e))?;
                let id = out
                    .add_channel(
                        schema,
                        &m.channel.topic,
                        &m.channel.message_encoding,
                        &m.channel.metadata,
                    )
                    .map_err(|e| BagError::mcap(&tmp, e))?;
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
            .map_err(|e| BagError::mcap(&tmp, e))?;
        let qos = m
            .channel
            .metadata
            .get("offered_qos_profiles")
            .cloned()
            .unwrap_or_default();
        topics
            .entry(m.channel.topic.clone())
            .or_insert((m.channel.schema.name.clone(), qos, 0))
            .2 += 1;
        bounds = Some(match bounds {
            None => (m.log_time, m.log_time),
            Some((a, b)) => (a.min(m.log_time), b.max(m.log_time)),
        });
        Ok(())
    };
    let summary = read_file(&source, true, &mut copy)?;
    for (name, entries) in &summary.metadata {
        let record = mcap::records::Metadata {
            name: name.clone(),
            metadata: entries.clone(),
        };
        out.write_metadata(&record)
            .map_err(|e| BagError::mcap(&tmp, e))?;
    }
    out.finish().map_err(|e| BagError::mcap(&tmp, e))?;
    drop(out);
    fs::rename(&tmp, dir.join(&target_name)).map_err(|e| BagError::io(&tmp, e))?;

    let (start, end) = bounds.unwrap_or((0, 0));
    let topics = topics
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
        .collect();
    let info = BagInfo::single_file(&target_name, start, end, topics);
    write_metadata_yaml(dir, &info)?;
    Ok(Recovered {
        messages: summary.messages,
        damaged_tail: summary.stopped_early,
        info,
    })
}
