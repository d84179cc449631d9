//! A ROS 2 node over ros2-client and what every publisher here shares: topic names under a
//! namespace, the WrenchStamped type and the publisher QoS.

use std::time::Duration;

use futures::stream::FusedStream;
use futures::{FutureExt, StreamExt};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile, Subscription,
};

use crate::msg::schema::WRENCH_STAMPED;
use crate::msg::WrenchStamped;

/// Why the node could not run.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("ROS 2 / DDS: {0}")]
    Dds(#[source] Box<dyn std::error::Error + Send + Sync>),
    #[error(transparent)]
    Engine(#[from] crate::engine::EngineError),
    #[error(transparent)]
    Options(#[from] crate::ros::OptionsError),
    #[error(transparent)]
    Bag(#[from] crate::bag::BagError),
    /// A message that the message types cannot carry (a stamp past 2038).
    #[error(transparent)]
    Message(#[from] crate::msg::CdrError),
    /// The peers a run waits for were not all discovered in time.
    #[error("not matched within {seconds} s: {waiting}")]
    NotMatched { seconds: u64, waiting: String },
    #[error("`{0}` is not a package/msg/Type name")]
    TypeName(String),
    #[error("`{topic}` is not a ROS 2 topic name{why}")]
    TopicName { topic: String, why: String },
    /// A controller heard nothing from the node it controls.
    #[error("no {topic} sample for {seconds} s: is the node running on domain {domain}?")]
    NodeSilent {
        topic: &'static str,
        seconds: f64,
        domain: u16,
    },
    #[error(
        "the run's stamps would reach {last_stamp_ns} ns, beyond what builtin_interfaces/Time \
         holds ({max_ns} ns, January 2038): use simulation time"
    )]
    StampsBeyond2038 { last_stamp_ns: u64, max_ns: u64 },
    #[error(
        "the playback rate must be from {min} to {max} (1 plays as recorded), got {0:e}",
        min = crate::ros::replay::MIN_RATE,
        max = crate::ros::replay::MAX_RATE
    )]
    PlaybackRate(f64),
    #[error("{0}: no {kind} topics to replay", kind = crate::msg::schema::WRENCH_STAMPED)]
    NothingToReplay(std::path::PathBuf),
    #[error("could not start the {name} thread: {source}")]
    Thread {
        name: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("the {0} thread panicked")]
    Panicked(&'static str),
    /// A controller could not learn the node's tick rate.
    #[error("the node's rate: {0}")]
    NodeRate(String),
    /// Lock-step: its controllers were not discovered before tick 0.
    #[error("lock-step: {0}")]
    ControllersMissing(#[source] Box<LiveError>),
    /// Lock-step: a controller fell silent.
    #[error(
        "lock-step: no command for tick {tick} from the controller of {actuators} within \
         {timeout_s} s (the run stopped at tick {stopped}; the recording holds every tick before)"
    )]
    ControllerSilent {
        actuators: String,
        tick: u64,
        stopped: u64,
        timeout_s: f64,
    },
}

/// Polls `missing` (the peers not matched yet) until it is empty, then gives the peers' side of
/// the handshake a moment more; an error naming what had not matched within `timeout`.
pub fn wait_for_matches(
    mut missing: impl FnMut() -> Vec<String>,
    timeout: std::time::Duration,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<(), LiveError> {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        let waiting = missing();
        if waiting.is_empty() || stop.load(std::sync::atomic::Ordering::Relaxed) {
            // Our side has matched; the reader's side may be a moment behind.
            std::thread::sleep(std::time::Duration::from_millis(200));
            return Ok(());
        }
        if std::time::Instant::now() > deadline {
            return Err(LiveError::NotMatched {
                seconds: timeout.as_secs(),
                waiting: waiting.join(", "),
            });
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// A ROS 2 / DDS error, its cause kept.
pub fn dds(e: impl std::error::Error + Send + Sync + 'static) -> LiveError {
    LiveError::Dds(Box::new(e))
}

/// The DDS participant behind a node: what [`linger`] waits on.
pub type Participant = ros2_client::dds::rustdds::DomainParticipant;

/// A node on its own DDS participant in `domain_id`, and that participant.
pub fn create_node(
    domain_id: u16,
    namespace: &str,
    name: &str,
    options: NodeOptions,
) -> Result<(Node, Participant), LiveError> {
    let context = Context::with_options(ContextOptions::new().domain_id(domain_id)).map_err(dds)?;
    // The node lives in the namespace its topics do, as a ROS node run with `__ns` would: rclpy
    // and `ros2 node list` show it as `/ns/name`, its parameter services under that name.
    let namespace = match namespace.trim_end_matches('/') {
        "" => "/",
        ns => ns,
    };
    let node = context
        .new_node(NodeName::new(namespace, name).map_err(dds)?, options)
        .map_err(dds)?;
    Ok((node, context.domain_participant()))
}

/// The longest a node that ends waits for its reliable subscribers' acknowledgements.
pub const LINGER: Duration = Duration::from_secs(2);

/// Waits, at most [`LINGER`], until every reliable subscriber has acknowledged what the
/// participant's writers wrote; returns, for each writer that was not, its topic and how far it
/// got (empty when all were). Deleting a writer drops what is still unacknowledged: a
/// subscriber waiting for repair (on a lossy link, or behind on a busy machine) would lose the
/// end of the stream. One that died without a goodbye never answers.
pub fn linger(participant: &Participant) -> Vec<String> {
    participant
        .wait_for_acknowledgments(LINGER)
        .into_iter()
        .map(|w| {
            format!(
                "{}: wrote through {}, sent through {}, acknowledged through {} (furthest behind: {})",
                w.topic_name,
                w.written,
                w.sent,
                w.acknowledged,
                w.laggard.as_deref().unwrap_or("no reader")
            )
        })
        .collect()
}

/// A ROS 2 type name as bags write it (`geometry_msgs/msg/WrenchStamped`), as DDS needs it.
fn message_type(full: &str) -> Result<MessageTypeName, LiveError> {
    let (package, name) = full
        .split_once("/msg/")
        .ok_or_else(|| LiveError::TypeName(full.to_string()))?;
    Ok(MessageTypeName::new(package, name))
}

/// A publisher of `type_name` (`package/msg/Type`) on `namespace` + `topic` with `qos`.
pub fn publisher<M: serde::Serialize>(
    node: &mut Node,
    namespace: &str,
    topic: &str,
    type_name: &str,
    qos: &QosProfile,
) -> Result<Publisher<M>, LiveError> {
    let t = node
        .create_topic(
            &topic_name(namespace, topic)?,
            message_type(type_name)?,
            qos,
        )
        .map_err(dds)?;
    node.create_publisher::<M>(&t, None).map_err(dds)
}

/// What every force topic is published with: samples own their frame id, as DDS serialises them
/// after `publish` returns.
pub type WrenchPublisher = Publisher<WrenchStamped<'static>>;

/// A WrenchStamped publisher on `namespace` + `topic` with the node's publisher QoS and a history
/// of `depth` samples (see [`repair_depth`]).
pub fn wrench_publisher(
    node: &mut Node,
    namespace: &str,
    topic: &str,
    depth: usize,
) -> Result<WrenchPublisher, LiveError> {
    publisher(
        node,
        namespace,
        topic,
        WRENCH_STAMPED,
        &publisher_qos(depth),
    )
}

/// A WrenchStamped subscription on `namespace` + `topic`: best effort, so it matches reliable and
/// best-effort publishers alike, with a history deep enough for bursts at 4 kHz.
pub fn wrench_subscription(
    node: &mut Node,
    namespace: &str,
    topic: &str,
) -> Result<Subscription<WrenchStamped<'static>>, LiveError> {
    let qos = QosProfile::subscription_default()
        .reliability_best_effort()
        .history(History::KeepLast { depth: 1000 });
    let t = node
        .create_topic(
            &topic_name(namespace, topic)?,
            message_type(WRENCH_STAMPED)?,
            &qos,
        )
        .map_err(dds)?;
    node.create_subscription(&t, None).map_err(dds)
}

/// The next item of `stream`, or `None` when none came within `timeout` (or the stream has
/// ended, after waiting `timeout` too), so that a loop can check its stop flag without spinning.
pub async fn next_within<S>(stream: &mut S, timeout: Duration) -> Option<S::Item>
where
    S: FusedStream + Unpin,
{
    futures::select! {
        next = stream.next() => match next {
            Some(item) => Some(item),
            None => {
                smol::Timer::after(timeout).await;
                None
            }
        },
        _ = FutureExt::fuse(smol::Timer::after(timeout)) => None,
    }
}

/// Publishes `message`, trying again while a reliable subscriber's window stays full (each try
/// already waits the QoS's blocking time), for at most `patience` or until `stop`. Returns whether
/// it was published: a reliable writer drops what it cannot admit, so giving up loses the message.
pub fn publish_patiently<M>(
    publisher: &Publisher<M>,
    message: M,
    patience: Duration,
    stop: &std::sync::atomic::AtomicBool,
) -> bool
where
    M: serde::Serialize,
{
    let give_up = std::time::Instant::now() + patience;
    let mut message = message;
    loop {
        match publisher.publish(message) {
            Ok(()) => return true,
            Err(ros2_client::WriteError::WouldBlock { data })
                if std::time::Instant::now() < give_up
                    && !stop.load(std::sync::atomic::Ordering::Relaxed) =>
            {
                message = data;
            }
            Err(_) => return false,
        }
    }
}

/// `/ns` + `/mount/force` as a ros2-client topic name.
pub fn topic_name(namespace: &str, topic: &str) -> Result<Name, LiveError> {
    let full = format!("{}{}", namespace.trim_end_matches('/'), topic);
    let invalid = |why: String| LiveError::TopicName {
        topic: full.clone(),
        why,
    };
    let (ns, base) = full
        .rsplit_once('/')
        .ok_or_else(|| invalid(" (no `/`)".into()))?;
    let ns = if ns.is_empty() { "/" } else { ns };
    Name::new(ns, base).map_err(|e| invalid(format!(": {e:?}")))
}

/// Publishers: reliable (REP 2003: reliable and best-effort subscribers both match) and keep-last
/// `depth`. Keep-last means no reader can hold the writer back: with the patched rustdds
/// (vendor/rustdds/UPSTREAM.md) a reader that falls more than the depth behind (slow, dead, or
/// never acknowledging) loses its own oldest samples and nobody else's. The bounded wait applies
/// only when the socket itself cannot drain (only the publisher thread waits, never the tick).
pub fn publisher_qos(depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(20)))
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth })
}

/// How far behind a reliable reader may fall before it loses its own oldest samples, s: a keep-all
/// Cyclone DDS reader on a link dropping 10 % of packets was measured up to 2.3 s behind (it
/// re-requests everything after 128 samples out of order), more than the 1.4 s that 16 384 samples
/// of `/mount/force` held; 5.5 s keeps it lossless with room.
pub const REPAIR_WINDOW_S: f64 = 5.5;

/// The fewest samples a publisher keeps for repair, however slowly it publishes.
const MIN_HISTORY: usize = 64;

/// The history that holds [`REPAIR_WINDOW_S`] of a topic published `messages_per_s`: what a
/// reliable reader needs repaired, sized per topic, so that the node holds 5.5 s of each stream
/// and no more (one depth for every topic kept 5.5 s of `/mount/force` and 16 s of the others:
/// 116 MiB resident on b0).
pub fn repair_depth(messages_per_s: f64) -> usize {
    let depth = (messages_per_s * REPAIR_WINDOW_S).ceil();
    if depth.is_finite() && depth > MIN_HISTORY as f64 {
        // A rate is at most 1 MHz (`check_rate_hz`) times a few dozen topics' messages.
        depth.min(1e8) as usize
    } else {
        MIN_HISTORY
    }
}

/// The rate assumed for a publisher whose rate is not known (a replayed bag's topic, a
/// controller's commands), messages/s: `/mount/force`'s for three mounts at 4 kHz.
pub const UNKNOWN_RATE: f64 = 12_000.0;
