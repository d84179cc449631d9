//! `mountsim run` live: the engine stepped in real time, its samples published as ROS 2 topics.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile, Subscription,
};

use super::messages::{
    DiagnosticArray, DiagnosticStatus, Header, KeyValue, Quaternion, TfMessage, Time, Transform,
    TransformStamped, Vector3, WrenchStamped,
};
use crate::bag::{EXCITATION_APPLIED, MOUNT_FORCE, TOTAL_FORCE};
use crate::config::Config;
use crate::engine::{self, EngineKind, Sample};
use crate::excitation::{Excitation, Wrench};
use crate::model::{wrench_shift, BASE_FRAME, DRIVE_UNIT_FRAME};
use crate::run::{Recorder, RecorderThread};

/// Settings of a live run.
#[derive(Debug, Clone)]
pub struct LiveOptions<'a> {
    pub config: &'a Config,
    pub engine: EngineKind,
    pub substeps: Option<u32>,
    /// Stop after this long; `None` runs until SIGINT/SIGTERM.
    pub duration_s: Option<f64>,
    pub record: Option<&'a Path>,
    pub overwrite: bool,
    pub domain_id: u16,
    /// Prefix of every topic, e.g. `/rig1` (empty: none).
    pub namespace: String,
    pub node_name: String,
    /// Excitation input topics, summed (default `/excitation/torque`).
    pub excitation_topics: Vec<String>,
    /// An input not refreshed for this long is released to zero, s.
    pub stale_timeout_s: f64,
    /// Inputs with any component beyond this magnitude are rejected (N, N·m).
    pub input_limit: f64,
    /// SCHED_FIFO priority for the tick thread (and locked memory), when permitted.
    pub rt_priority: Option<i32>,
    /// Run the configured excitation as well as the input topics (repeating it).
    pub builtin_excitation: bool,
}

/// What a live run did.
#[derive(Debug, Clone, Default)]
pub struct LiveReport {
    pub ticks: u64,
    pub wall_s: f64,
    /// Wake-up lateness against the absolute deadline, µs.
    pub lateness_p50_us: f64,
    pub lateness_p99_us: f64,
    pub lateness_max_us: f64,
    /// Ticks whose wake-up came more than one period late (they were caught up, not skipped).
    pub overruns: u64,
    /// Samples the publisher could not take in time (its pool was exhausted).
    pub dropped: u64,
    pub published: u64,
    pub inputs_accepted: u64,
    pub inputs_rejected: u64,
    pub recording_error: Option<String>,
    pub recorded: Option<u64>,
    pub rt_enabled: bool,
}

/// Why the node could not run.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("ROS 2 / DDS: {0}")]
    Dds(String),
    #[error(transparent)]
    Engine(#[from] engine::EngineError),
    #[error(transparent)]
    Bag(#[from] crate::bag::BagError),
    #[error("{0}")]
    Invalid(String),
}

pub(crate) fn dds(e: impl std::fmt::Debug) -> LiveError {
    LiveError::Dds(format!("{e:?}"))
}

/// Which input a message feeds.
#[derive(Debug, Clone, Copy)]
enum Slot {
    Excitation(usize),
    Actuator(usize),
}

#[derive(Debug, Clone, Copy)]
struct Input {
    slot: Slot,
    wrench: Wrench,
}

/// Counters shared between threads (atomics: no locks).
#[derive(Debug, Default)]
struct Counters {
    accepted: AtomicU64,
    rejected: AtomicU64,
    published: AtomicU64,
    overruns: AtomicU64,
    dropped: AtomicU64,
}

/// Lateness histogram with 1 µs bins up to 20 ms, allocated once.
struct Lateness {
    bins: Vec<u64>,
    max_us: f64,
    count: u64,
}

impl Lateness {
    fn new() -> Self {
        Lateness {
            bins: vec![0; 20_001],
            max_us: 0.0,
            count: 0,
        }
    }

    fn add(&mut self, us: f64) {
        let i = (us.max(0.0) as usize).min(self.bins.len() - 1);
        self.bins[i] += 1;
        self.max_us = self.max_us.max(us);
        self.count += 1;
    }

    fn clear(&mut self) {
        self.bins.iter_mut().for_each(|b| *b = 0);
        self.max_us = 0.0;
        self.count = 0;
    }

    fn percentile(&self, p: f64) -> f64 {
        let target = (p * self.count as f64).ceil() as u64;
        let mut seen = 0;
        for (i, n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= target.max(1) {
                return i as f64;
            }
        }
        self.max_us
    }
}

/// A node on its own DDS participant in `domain_id`, with rosout when asked for.
pub(crate) fn create_node(domain_id: u16, name: &str, rosout: bool) -> Result<Node, LiveError> {
    let context = Context::with_options(ContextOptions::new().domain_id(domain_id)).map_err(dds)?;
    context
        .new_node(
            NodeName::new("/", name).map_err(dds)?,
            NodeOptions::new().enable_rosout(rosout),
        )
        .map_err(dds)
}

/// A WrenchStamped publisher on `namespace` + `topic` with the node's publisher QoS.
pub(crate) fn wrench_publisher(
    node: &mut Node,
    namespace: &str,
    topic: &str,
) -> Result<Publisher<WrenchStamped>, LiveError> {
    let t = node
        .create_topic(
            &topic_name(namespace, topic)?,
            wrench_type(),
            &publisher_qos(),
        )
        .map_err(dds)?;
    node.create_publisher::<WrenchStamped>(&t, None)
        .map_err(dds)
}

/// `/ns` + `/mount/force` as a ros2-client topic name.
pub(crate) fn topic_name(namespace: &str, topic: &str) -> Result<Name, LiveError> {
    let full = format!("{}{}", namespace.trim_end_matches('/'), topic);
    let (ns, base) = full
        .rsplit_once('/')
        .ok_or_else(|| LiveError::Invalid(format!("bad topic `{full}`")))?;
    let ns = if ns.is_empty() { "/" } else { ns };
    Name::new(ns, base).map_err(|e| LiveError::Invalid(format!("topic `{full}`: {e:?}")))
}

pub(crate) fn wrench_type() -> MessageTypeName {
    MessageTypeName::new("geometry_msgs", "WrenchStamped")
}

/// Publishers: reliable (REP 2003: reliable and best-effort subscribers both match), a deep history
/// so that RustDDS never evicts unsent samples at 4 kHz, and a bounded wait on a full window (only
/// the publisher thread waits, never the tick).
pub(crate) fn publisher_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(20)))
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 4096 })
}

fn subscription_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability_best_effort()
        .history(History::KeepLast { depth: 1000 })
}

/// Why an input message is refused, or `None` when it may be applied.
fn reject_reason(msg: &WrenchStamped, frames: &[String], limit: f64) -> Option<&'static str> {
    let w = msg.to_array();
    if w.iter().any(|v| !v.is_finite()) {
        Some("a non-finite component (NaN or infinity)")
    } else if w.iter().any(|v| v.abs() > limit) {
        Some("a component beyond --input-limit")
    } else if !frames.contains(&msg.header.frame_id) {
        Some("an unknown frame_id")
    } else {
        None
    }
}

/// Tries to run this thread with SCHED_FIFO at `priority` and lock the process's memory.
fn enable_realtime(priority: i32) -> bool {
    // SAFETY: plain syscalls with valid arguments; failure only means "not permitted".
    unsafe {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        let fifo = libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0;
        let locked = libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0;
        fifo && locked
    }
}

/// Runs the node until the duration ends or `stop` is set.
pub fn run_live(options: &LiveOptions<'_>, stop: Arc<AtomicBool>) -> Result<LiveReport, LiveError> {
    let config = options.config;
    let rate = config.simulation.rate_hz;
    let period_ns = config.simulation.period_ns();
    let mut engine = engine::build(options.engine, config, options.substeps)?;
    let mounts = engine.mounts();
    let mount_names: Vec<String> = config.mounts.iter().map(|m| m.name.clone()).collect();
    let positions: Vec<nalgebra::Vector3<f64>> = config
        .mounts
        .iter()
        .map(|m| nalgebra::Vector3::from(m.position))
        .collect();
    let com = nalgebra::Vector3::from(config.drive_unit.center_of_mass);

    // DDS.
    let mut node = create_node(options.domain_id, &options.node_name, true)?;
    let publisher =
        |node: &mut Node, topic: &str| wrench_publisher(node, &options.namespace, topic);
    let force_pub = publisher(&mut node, MOUNT_FORCE)?;
    let total_pub = publisher(&mut node, TOTAL_FORCE)?;
    let applied_pub = publisher(&mut node, EXCITATION_APPLIED)?;
    let diagnostics_topic = node
        .create_topic(
            &topic_name(&options.namespace, "/diagnostics")?,
            MessageTypeName::new("diagnostic_msgs", "DiagnosticArray"),
            &publisher_qos(),
        )
        .map_err(dds)?;
    let diagnostics_pub = node
        .create_publisher::<DiagnosticArray>(&diagnostics_topic, None)
        .map_err(dds)?;
    // /tf_static: latched (transient local), so RViz draws each wrench at its mount whenever it joins.
    let tf_qos = QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(100)))
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 });
    let tf_topic = node
        .create_topic(
            &topic_name("", "/tf_static")?,
            MessageTypeName::new("tf2_msgs", "TFMessage"),
            &tf_qos,
        )
        .map_err(dds)?;
    let tf_pub = node
        .create_publisher::<TfMessage>(&tf_topic, None)
        .map_err(dds)?;
    let now_stamp = Time::from_ns(
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0),
    );
    let mut transforms: Vec<TransformStamped> = config
        .mounts
        .iter()
        .map(|m| {
            let [r, p, y] = m.orientation_deg.map(f64::to_radians);
            let q = nalgebra::UnitQuaternion::from_euler_angles(r, p, y);
            TransformStamped {
                header: Header {
                    stamp: now_stamp,
                    frame_id: BASE_FRAME.into(),
                },
                child_frame_id: m.name.clone(),
                transform: Transform {
                    translation: Vector3 {
                        x: m.position[0],
                        y: m.position[1],
                        z: m.position[2],
                    },
                    rotation: Quaternion {
                        x: q.i,
                        y: q.j,
                        z: q.k,
                        w: q.w,
                    },
                },
            }
        })
        .collect();
    let c = config.drive_unit.center_of_mass;
    transforms.push(TransformStamped {
        header: Header {
            stamp: now_stamp,
            frame_id: BASE_FRAME.into(),
        },
        child_frame_id: DRIVE_UNIT_FRAME.into(),
        transform: Transform {
            translation: Vector3 {
                x: c[0],
                y: c[1],
                z: c[2],
            },
            rotation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            },
        },
    });
    tf_pub.publish(TfMessage { transforms }).map_err(dds)?;
    let mut subscriptions: Vec<(Slot, Subscription<WrenchStamped>, Vec<String>)> = Vec::new();
    for (i, topic) in options.excitation_topics.iter().enumerate() {
        let t = node
            .create_topic(
                &topic_name(&options.namespace, topic)?,
                wrench_type(),
                &subscription_qos(),
            )
            .map_err(dds)?;
        subscriptions.push((
            Slot::Excitation(i),
            node.create_subscription(&t, None).map_err(dds)?,
            vec![DRIVE_UNIT_FRAME.to_string(), String::new()],
        ));
    }
    for (i, name) in mount_names.iter().enumerate() {
        let topic = format!("/mount/{name}/actuator");
        let t = node
            .create_topic(
                &topic_name(&options.namespace, &topic)?,
                wrench_type(),
                &subscription_qos(),
            )
            .map_err(dds)?;
        subscriptions.push((
            Slot::Actuator(i),
            node.create_subscription(&t, None).map_err(dds)?,
            vec![name.clone(), BASE_FRAME.to_string(), String::new()],
        ));
    }
    let spinner = node.spinner().map_err(dds)?;
    std::thread::Builder::new()
        .name("ros-spinner".into())
        .spawn(move || {
            let _ = smol::block_on(spinner.spin());
        })
        .map_err(|e| LiveError::Invalid(e.to_string()))?;

    let counters = Arc::new(Counters::default());

    // Inputs: validated on their own thread, queued for the tick.
    let (to_tick, inputs): (SyncSender<Input>, Receiver<Input>) = sync_channel(4096);
    let input_stop = Arc::clone(&stop);
    let input_counters = Arc::clone(&counters);
    let limit = options.input_limit;
    let input_thread = std::thread::Builder::new()
        .name("inputs".into())
        .spawn(move || {
            let mut logged = std::collections::HashSet::new();
            while !input_stop.load(Ordering::Relaxed) {
                let mut idle = true;
                for (slot, sub, frames) in &subscriptions {
                    while let Ok(Some((msg, _))) = sub.take() {
                        idle = false;
                        match reject_reason(&msg, frames, limit) {
                            None => {
                                input_counters.accepted.fetch_add(1, Ordering::Relaxed);
                                let _ = to_tick.try_send(Input { slot: *slot, wrench: msg.to_array() });
                            }
                            Some(reason) => {
                                input_counters.rejected.fetch_add(1, Ordering::Relaxed);
                                if logged.insert(reason) {
                                    eprintln!("warning: input rejected for {reason} (frame `{}`); further ones are only counted", msg.header.frame_id);
                                }
                            }
                        }
                    }
                }
                if idle {
                    std::thread::sleep(Duration::from_micros(100));
                }
            }
            drop(node);
        })
        .map_err(|e| LiveError::Invalid(e.to_string()))?;

    // Publisher (and recorder) side, fed through a pool of preallocated samples.
    const POOL: usize = 8192;
    let (to_publisher, samples) = sync_channel::<(u64, f64, Sample)>(POOL);
    let (to_free, free) = sync_channel::<Sample>(POOL);
    for _ in 0..POOL {
        let _ = to_free.send(Sample::new(mounts));
    }
    let mut recorder = match options.record {
        Some(dir) => {
            let mut effective = config.clone();
            if let Some(n) = engine.substeps() {
                effective.simulation.substeps = n;
            }
            let settings = BTreeMap::from([
                ("engine".to_string(), options.engine.name().to_string()),
                ("rate_hz".to_string(), rate.to_string()),
                (
                    "substeps".to_string(),
                    engine.substeps().map_or("-".into(), |n| n.to_string()),
                ),
                ("mode".to_string(), "live".to_string()),
            ]);
            let r = Recorder::create(dir, options.overwrite, &effective, settings)?;
            Some(RecorderThread::start_nonblocking(r, mounts))
        }
        None => None,
    };
    let pub_counters = Arc::clone(&counters);
    let names = mount_names.clone();
    let status = std::io::stderr().is_terminal();
    let recording = options.record.is_some();
    let node_name = options.node_name.clone();
    let publisher_thread = std::thread::Builder::new()
        .name("publisher".into())
        .spawn(move || {
            let mut recording_error = None;
            let mut peaks = vec![0.0f64; names.len()];
            let mut last_status = Instant::now();
            let mut seen = 0u64;
            let mut second = Lateness::new();
            let (mut last_seen, mut last_overruns) = (0u64, 0u64);
            for (stamp, late_us, sample) in samples {
                second.add(late_us);
                for ((name, w), peak) in names.iter().zip(&sample.mounts).zip(peaks.iter_mut()) {
                    let _ = force_pub.publish(WrenchStamped::new(stamp, name, w));
                    *peak = peak.max(w[0].hypot(w[1]).hypot(w[2]));
                }
                let _ = total_pub.publish(WrenchStamped::new(stamp, BASE_FRAME, &sample.total));
                let _ = applied_pub.publish(WrenchStamped::new(
                    stamp,
                    DRIVE_UNIT_FRAME,
                    &sample.applied,
                ));
                pub_counters
                    .published
                    .fetch_add(names.len() as u64 + 2, Ordering::Relaxed);
                if let Some(r) = recorder.as_mut() {
                    if let Err(e) = r.record(stamp, &sample) {
                        eprintln!("error: recording stopped: {e}; the simulation keeps publishing");
                        recording_error = Some(e.to_string());
                        recorder = None;
                    }
                }
                seen += 1;
                let elapsed = last_status.elapsed();
                if elapsed >= Duration::from_secs(1) {
                    last_status = Instant::now();
                    let rate = (seen - last_seen) as f64 / elapsed.as_secs_f64();
                    let overruns = pub_counters.overruns.load(Ordering::Relaxed);
                    let dropped = pub_counters.dropped.load(Ordering::Relaxed);
                    let (p50, p99, max) = (second.percentile(0.5), second.percentile(0.99), second.max_us);
                    let recording_state = match (&recording_error, recording) {
                        (Some(_), _) => "failed",
                        (None, true) => "recording",
                        (None, false) => "off",
                    };
                    let kv = |k: &str, v: String| KeyValue { key: k.into(), value: v };
                    let worrying = overruns > last_overruns || dropped > 0 || recording_error.is_some();
                    let diagnostics = DiagnosticArray {
                        header: Header { stamp: Time::from_ns(stamp), frame_id: String::new() },
                        status: vec![DiagnosticStatus {
                            level: u8::from(worrying),
                            name: format!("{node_name}: tick loop"),
                            message: if worrying { "late or dropped ticks".into() } else { "OK".into() },
                            hardware_id: "mountsim".into(),
                            values: vec![
                                kv("tick_rate_hz", format!("{rate:.1}")),
                                kv("lateness_p50_us", format!("{p50:.0}")),
                                kv("lateness_p99_us", format!("{p99:.0}")),
                                kv("lateness_max_us", format!("{max:.0}")),
                                kv("overruns", overruns.to_string()),
                                kv("dropped", dropped.to_string()),
                                kv("inputs_accepted", pub_counters.accepted.load(Ordering::Relaxed).to_string()),
                                kv("inputs_rejected", pub_counters.rejected.load(Ordering::Relaxed).to_string()),
                                kv("messages_published", pub_counters.published.load(Ordering::Relaxed).to_string()),
                                kv("recording", recording_state.into()),
                            ],
                        }],
                    };
                    let _ = diagnostics_pub.publish(diagnostics);
                    if status {
                        let peaks: Vec<String> =
                            names.iter().zip(&peaks).map(|(n, p)| format!("{n} {p:.1} N")).collect();
                        eprint!(
                            "\r\x1b[2Kticks {seen}  {rate:.0} Hz  late p50/p99/max {p50:.0}/{p99:.0}/{max:.0} µs  \
                             overruns {overruns}  real time ×{:.2}  peak |F|: {}",
                            rate * period_ns as f64 * 1e-9,
                            peaks.join(", ")
                        );
                    }
                    second.clear();
                    last_seen = seen;
                    last_overruns = overruns;
                }
                let _ = to_free.send(sample);
            }
            if status {
                eprintln!();
            }
            let recorded = recorder.map(|r| r.finish().map(|info| info.message_count));
            (recording_error, recorded)
        })
        .map_err(|e| LiveError::Invalid(e.to_string()))?;

    // The tick thread.
    let excitation_count = options.excitation_topics.len();
    let stale_ticks = (options.stale_timeout_s * rate).round().max(1.0) as u64;
    let total_ticks = options.duration_s.map(|d| (d * rate).round() as u64);
    let mut builtin = options
        .builtin_excitation
        .then(|| Excitation::new(&config.excitation, rate));
    let builtin_period = config
        .excitation
        .iter()
        .map(|e| match &e.signal {
            crate::config::Signal::Chirp { duration_s, .. }
            | crate::config::Signal::MotorRunup { duration_s, .. } => Some(*duration_s),
            _ => None,
        })
        .try_fold(0.0f64, |acc, d| d.map(|d| acc.max(d)))
        .map(|d| ((d + 1.0) * rate).round() as u64)
        .filter(|&p| p > 0);
    let rt_priority = options.rt_priority;
    let tick_stop = Arc::clone(&stop);
    let tick_counters = Arc::clone(&counters);
    let tick_thread = std::thread::Builder::new()
        .name("tick".into())
        .spawn(move || -> Result<LiveReport, engine::EngineError> {
            // SAFETY: prctl with PR_SET_TIMERSLACK and a value: sleeps wake within 1 µs, not 50.
            unsafe {
                libc::prctl(libc::PR_SET_TIMERSLACK, 1u64);
            }
            let rt_enabled = rt_priority.is_some_and(enable_realtime);
            let mut lateness = Lateness::new();
            let mut sample = Sample::new(mounts);
            let mut excitations = vec![([0.0; 6], 0u64, false); excitation_count];
            let mut actuators = vec![([0.0; 6], 0u64, false); mounts];
            let (mut overruns, mut dropped) = (0u64, 0u64);
            let tick_counters = tick_counters;
            let period = Duration::from_nanos(period_ns);
            let start = Instant::now();
            let epoch = SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map(|d| d.as_nanos() as u64)
                .unwrap_or(0);
            let start_ns = epoch.div_ceil(period_ns) * period_ns;
            let mut tick = 0u64;
            while !tick_stop.load(Ordering::Relaxed) && total_ticks.is_none_or(|t| tick < t) {
                let deadline = start + Duration::from_nanos(period_ns * tick);
                let now = Instant::now();
                if now < deadline {
                    std::thread::sleep(deadline - now);
                }
                let late = Instant::now().saturating_duration_since(deadline);
                let late_us = late.as_secs_f64() * 1e6;
                lateness.add(late_us);
                if late > period {
                    overruns += 1;
                    tick_counters.overruns.store(overruns, Ordering::Relaxed);
                }
                while let Ok(input) = inputs.try_recv() {
                    let entry = match input.slot {
                        Slot::Excitation(i) => &mut excitations[i],
                        Slot::Actuator(i) => &mut actuators[i],
                    };
                    *entry = (input.wrench, tick, true);
                }
                let mut applied = match builtin.as_mut() {
                    Some(b) => b.sample(builtin_period.map_or(tick, |p| tick % p)),
                    None => [0.0; 6],
                };
                for (w, since, live) in excitations.iter_mut() {
                    if *live && tick - *since > stale_ticks {
                        *live = false;
                    }
                    if *live {
                        for c in 0..6 {
                            applied[c] += w[c];
                        }
                    }
                }
                // Actuators act between the drive unit and the base at their mounts: on the unit
                // as a wrench moved to its centre of mass, on the base as their reaction.
                let mut input = applied;
                for (i, (w, since, live)) in actuators.iter_mut().enumerate() {
                    if *live && tick - *since > stale_ticks {
                        *live = false;
                    }
                    if *live {
                        let arm = positions[i] - com;
                        let f = nalgebra::Vector3::new(w[0], w[1], w[2]);
                        let m = arm.cross(&f);
                        for c in 0..3 {
                            input[c] += w[c];
                            input[3 + c] += w[3 + c] + m[c];
                        }
                    }
                }
                engine.step(&input, &mut sample)?;
                sample.applied = applied;
                for (i, (w, _, live)) in actuators.iter().enumerate() {
                    if *live {
                        let reaction =
                            wrench_shift(&positions[i]) * nalgebra::Vector6::from_column_slice(w);
                        for c in 0..6 {
                            sample.mounts[i][c] -= w[c];
                            sample.total[c] -= reaction[c];
                        }
                    }
                }
                match free.try_recv() {
                    Ok(mut buffer) => {
                        buffer.clone_from(&sample);
                        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) =
                            to_publisher.try_send((start_ns + tick * period_ns, late_us, buffer))
                        {
                            dropped += 1;
                            tick_counters.dropped.store(dropped, Ordering::Relaxed);
                        }
                    }
                    Err(_) => {
                        dropped += 1;
                        tick_counters.dropped.store(dropped, Ordering::Relaxed);
                    }
                }
                tick += 1;
            }
            Ok(LiveReport {
                ticks: tick,
                wall_s: start.elapsed().as_secs_f64(),
                lateness_p50_us: lateness.percentile(0.5),
                lateness_p99_us: lateness.percentile(0.99),
                lateness_max_us: lateness.max_us,
                overruns,
                dropped,
                rt_enabled,
                ..LiveReport::default()
            })
        })
        .map_err(|e| LiveError::Invalid(e.to_string()))?;

    let tick_result = tick_thread
        .join()
        .map_err(|_| LiveError::Invalid("the tick thread panicked".into()))?;
    stop.store(true, Ordering::Relaxed);
    let (recording_error, recorded) = publisher_thread
        .join()
        .map_err(|_| LiveError::Invalid("the publisher thread panicked".into()))?;
    let _ = input_thread.join();
    let mut report = tick_result?;
    report.published = counters.published.load(Ordering::Relaxed);
    report.inputs_accepted = counters.accepted.load(Ordering::Relaxed);
    report.inputs_rejected = counters.rejected.load(Ordering::Relaxed);
    report.recording_error = recording_error;
    match recorded {
        Some(Ok(n)) => report.recorded = Some(n),
        Some(Err(e)) => report.recording_error = Some(e.to_string()),
        None => {}
    }
    Ok(report)
}
