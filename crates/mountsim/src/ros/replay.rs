//! `mountsim replay`: a bag's WrenchStamped topics republished over DDS with their recorded timing
//! (stamps and frame ids preserved), so controllers can be fed without the simulator. Reads any
//! rosbag2 MCAP bag, including those of `ros2 bag record`.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use ros2_client::NodeOptions;

use super::node::{
    create_node, dds, publish_patiently, wait_for_matches, wrench_publisher, LiveError,
    WrenchPublisher,
};
use crate::bag::{Bag, BagError};
use crate::msg::schema::WRENCH_STAMPED;
use crate::msg::WrenchStamped;

/// Settings of a replay.
#[derive(Debug, Clone)]
pub struct ReplayOptions<'a> {
    pub bag: &'a Path,
    /// Playback speed: 2 plays twice as fast.
    pub rate: f64,
    pub looped: bool,
    /// Only these topics (all WrenchStamped topics when empty).
    pub topics: Vec<String>,
    pub domain_id: u16,
    pub namespace: String,
    pub node_name: String,
    /// Before the first message, wait until every topic has this many matched subscribers (0: only
    /// give discovery [`DISCOVERY_GRACE`]). A reader that matches after a message was sent never gets
    /// it (the topics are volatile, as `ros2 bag play`'s are).
    pub wait_for_subscribers: usize,
}

/// The playback rates accepted.
pub const MIN_RATE: f64 = 1e-3;
pub const MAX_RATE: f64 = 1e3;
/// The longest sleep between looks at the stop flag.
const STOP_POLL: Duration = Duration::from_millis(50);

/// How long discovery gets before the first message when no subscriber count is awaited.
pub const DISCOVERY_GRACE: Duration = Duration::from_millis(1500);
/// The longest wait for `wait_for_subscribers`.
pub const SUBSCRIBER_WAIT: Duration = Duration::from_secs(30);

/// What was replayed.
#[derive(Debug, Clone, Default)]
pub struct ReplayReport {
    pub published: u64,
    /// Messages no subscriber's window admitted within 5 s (lost).
    pub undelivered: u64,
    pub passes: u32,
    /// How late the last message of the last pass left against the recorded timing.
    pub final_lag_ms: f64,
    /// Whether every reliable subscriber acknowledged the last samples before the node ended
    /// (it waits up to [`crate::ros::node::LINGER`]).
    pub acknowledged: bool,
    /// The writers that were not acknowledged in time, each with how far it got.
    pub unacknowledged: Vec<String>,
}

/// Replays until the bag ends (or, looping, until `stop`).
pub fn replay(options: &ReplayOptions<'_>, stop: &AtomicBool) -> Result<ReplayReport, LiveError> {
    if !(MIN_RATE..=MAX_RATE).contains(&options.rate) {
        return Err(LiveError::PlaybackRate(options.rate));
    }
    let bag = Bag::open(options.bag)?;
    // First pass: which topics to publish.
    let mut topics: BTreeMap<String, ()> = BTreeMap::new();
    bag.for_each_message(|m| {
        if m.type_name() == WRENCH_STAMPED
            && (options.topics.is_empty() || options.topics.iter().any(|t| t == m.topic()))
        {
            topics.insert(m.topic().to_string(), ());
        }
        Ok(())
    })?;
    if topics.is_empty() {
        return Err(LiveError::NothingToReplay(options.bag.to_path_buf()));
    }
    let (mut node, participant) = create_node(
        options.domain_id,
        &options.namespace,
        &options.node_name,
        NodeOptions::new().enable_rosout(false),
    )?;
    let mut publishers: BTreeMap<String, WrenchPublisher> = BTreeMap::new();
    for topic in topics.keys() {
        publishers.insert(
            topic.clone(),
            wrench_publisher(
                &mut node,
                &options.namespace,
                topic,
                crate::ros::node::repair_depth(crate::ros::node::UNKNOWN_RATE),
            )?,
        );
    }
    let spinner = node.spinner().map_err(dds)?;
    std::thread::spawn(move || {
        let _ = smol::block_on(spinner.spin());
    });
    let count = options.wait_for_subscribers;
    if count == 0 {
        std::thread::sleep(DISCOVERY_GRACE);
    } else {
        let missing = || -> Vec<String> {
            publishers
                .iter()
                .filter(|(_, p)| p.get_subscription_count(&node) < count)
                .map(|(topic, _)| format!("{topic} (fewer than {count} subscribers)"))
                .collect()
        };
        wait_for_matches(missing, SUBSCRIBER_WAIT, stop)?;
    }

    let mut report = ReplayReport::default();
    loop {
        let start = Instant::now();
        let mut first: Option<u64> = None;
        let result = bag.for_each_message(|m| {
            if stop.load(Ordering::Relaxed) {
                return Err(BagError::Stopped);
            }
            let Some(publisher) = publishers.get(m.topic()) else {
                return Ok(());
            };
            let t0 = *first.get_or_insert(m.log_time);
            let offset = m.log_time.saturating_sub(t0) as f64 * 1e-9 / options.rate;
            // A bag may pause for hours (a recording left paused): wait in slices, so that
            // Ctrl-C ends a replay at once whatever the gap.
            let due = Duration::try_from_secs_f64(offset)
                .ok()
                .and_then(|d| start.checked_add(d));
            loop {
                if stop.load(Ordering::Relaxed) {
                    return Err(BagError::Stopped);
                }
                let now = Instant::now();
                let left = due.map_or(STOP_POLL, |due| due.saturating_duration_since(now));
                if left.is_zero() {
                    break;
                }
                std::thread::sleep(left.min(STOP_POLL));
            }
            let due = due.unwrap_or_else(Instant::now);
            report.final_lag_ms = Instant::now().saturating_duration_since(due).as_secs_f64() * 1e3;
            let w = WrenchStamped::decode_cdr(m.data).map_err(|e| {
                BagError::Message(format!("{} at {} ns: {e}", m.topic(), m.log_time))
            })?;
            // A replay must not lose what a slow reliable subscriber has not acknowledged yet: wait
            // for its window (the recorded timing slips meanwhile), give up only after 5 s.
            if publish_patiently(publisher, w.into_owned(), Duration::from_secs(5), stop) {
                report.published += 1;
            } else {
                report.undelivered += 1;
            }
            Ok(())
        });
        match result {
            Ok(_) => report.passes += 1,
            Err(BagError::Stopped) => break,
            Err(e) => return Err(e.into()),
        }
        if !options.looped || stop.load(Ordering::Relaxed) {
            break;
        }
    }
    report.unacknowledged = crate::ros::node::linger(&participant);
    report.acknowledged = report.unacknowledged.is_empty();
    drop(node);
    Ok(report)
}
