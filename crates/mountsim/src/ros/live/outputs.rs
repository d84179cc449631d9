//! What the node publishes: the sensor topics per tick, `/clock` with sim time, `/diagnostics` once
//! a second, the latched `/tf_static`; and the live recording, fed from the same samples.

use std::io::IsTerminal;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Node, Publisher, QosProfile};

use super::pool::{Next, PublisherSide};
use super::{Counters, LiveOptions};
use crate::bag::recorder::RecorderThread;
use crate::bag::BagError;
use crate::config::Config;
use crate::engine::Sample;
use crate::excitation::Wrench;
use crate::histogram::{Histogram, LATENESS_EXACT_US};
use crate::model::{BASE_FRAME, DRIVE_UNIT_FRAME};
use crate::msg::topic::{self, EXCITATION_APPLIED, MOUNT_FORCE, MOUNT_FORCE_IDEAL, TOTAL_FORCE};
use crate::msg::{
    Clock, DiagnosticArray, DiagnosticStatus, Header, KeyValue, Quaternion, TfMessage, Time,
    Transform, TransformStamped, Vector3, WrenchStamped,
};
use crate::ros::node::{
    dds, publisher, publisher_qos, repair_depth, wrench_publisher, LiveError, WrenchPublisher,
};

/// Per-mount wrenches on one topic (frame_id = mount name) or on one topic per mount.
struct MountTopics {
    /// One publisher shared by every mount, or one per mount in mount order.
    publishers: Vec<WrenchPublisher>,
}

impl MountTopics {
    /// `/mount/force` style `topic`, or `/mount/<name>/<leaf>` per mount.
    fn create(
        node: &mut Node,
        options: &LiveOptions<'_>,
        topic: &str,
        names: &[String],
    ) -> Result<MountTopics, LiveError> {
        let ns = &options.namespace;
        let rate_hz = options.config.simulation.rate_hz;
        let publishers = if options.per_mount_topics {
            let leaf = topic.rsplit('/').next().unwrap_or("force");
            let depth = repair_depth(rate_hz);
            names
                .iter()
                .map(|n| wrench_publisher(node, ns, &topic::per_mount(n, leaf), depth))
                .collect::<Result<_, _>>()?
        } else {
            let depth = repair_depth(rate_hz * names.len() as f64);
            vec![wrench_publisher(node, ns, topic, depth)?]
        };
        Ok(MountTopics { publishers })
    }

    /// Returns how many messages DDS did not take.
    fn publish(&self, stamp: u64, names: &[String], wrenches: &[Wrench]) -> u64 {
        let mut failed = 0;
        for (i, (name, w)) in names.iter().zip(wrenches).enumerate() {
            let publisher = match self.publishers.as_slice() {
                [shared] => shared,
                per_mount => &per_mount[i],
            };
            // A full reliable window only makes this thread wait (bounded); the tick never does.
            let sent = WrenchStamped::new(stamp, name.clone(), *w)
                .is_ok_and(|message| publisher.publish(message).is_ok());
            failed += u64::from(!sent);
        }
        failed
    }
}

/// Every per-tick publisher.
pub(super) struct Outputs {
    names: Vec<String>,
    forces: MountTopics,
    ideal: Option<MountTopics>,
    total: WrenchPublisher,
    applied: WrenchPublisher,
    clock: Option<Publisher<Clock>>,
    diagnostics: Publisher<DiagnosticArray>,
}

impl Outputs {
    /// The fewest subscribers any mount-force publisher has.
    pub(super) fn force_subscribers(&self, node: &Node) -> usize {
        self.forces
            .publishers
            .iter()
            .map(|p| p.get_subscription_count(node))
            .min()
            .unwrap_or(0)
    }

    pub(super) fn create(node: &mut Node, options: &LiveOptions<'_>) -> Result<Outputs, LiveError> {
        let config = options.config;
        let names: Vec<String> = config.mounts.iter().map(|m| m.name.clone()).collect();
        let ns = &options.namespace;
        // The history of a topic with one message a tick.
        let per_tick = repair_depth(config.simulation.rate_hz);
        let forces = MountTopics::create(node, options, MOUNT_FORCE, &names)?;
        let ideal = config
            .has_load_cells()
            .then(|| MountTopics::create(node, options, MOUNT_FORCE_IDEAL, &names))
            .transpose()?;
        let clock = options
            .sim_time
            .then(|| {
                // /clock is global, like /tf_static: a namespaced clock would reach no one.
                publisher(
                    node,
                    "",
                    "/clock",
                    "rosgraph_msgs/msg/Clock",
                    &publisher_qos(per_tick),
                )
            })
            .transpose()?;
        Ok(Outputs {
            forces,
            ideal,
            total: wrench_publisher(node, ns, TOTAL_FORCE, per_tick)?,
            applied: wrench_publisher(node, ns, EXCITATION_APPLIED, per_tick)?,
            clock,
            diagnostics: publisher(
                node,
                ns,
                "/diagnostics",
                "diagnostic_msgs/msg/DiagnosticArray",
                // Once a second.
                &publisher_qos(repair_depth(1.0)),
            )?,
            names,
        })
    }

    /// Messages per tick.
    fn per_tick(&self) -> u64 {
        let mounts = self.names.len() as u64;
        mounts * (1 + u64::from(self.ideal.is_some())) + 2 + u64::from(self.clock.is_some())
    }

    /// Publishes one tick; returns how many messages DDS did not take (a reliable subscriber's
    /// window stayed full for the QoS's blocking time), or could not be stamped (never: a run
    /// whose stamps would pass [`Time::MAX`] is refused before it starts).
    fn publish(&self, stamp: u64, sample: &Sample) -> u64 {
        let mut failed = 0;
        if let Some(clock) = &self.clock {
            let sent = Time::from_ns(stamp).is_ok_and(|clock_time| {
                let tick = Clock { clock: clock_time };
                clock.publish(tick).is_ok()
            });
            failed += u64::from(!sent);
        }
        failed += self.forces.publish(stamp, &self.names, &sample.mounts);
        if let Some(ideal) = &self.ideal {
            failed += ideal.publish(stamp, &self.names, &sample.ideal);
        }
        for (publisher, frame, wrench) in [
            (&self.total, BASE_FRAME, sample.total),
            (&self.applied, DRIVE_UNIT_FRAME, sample.applied),
        ] {
            let sent = WrenchStamped::new(stamp, frame, wrench)
                .is_ok_and(|message| publisher.publish(message).is_ok());
            failed += u64::from(!sent);
        }
        failed
    }
}

/// Publishes `/tf_static` once, latched (transient local), so RViz draws each wrench at its mount
/// whenever it joins. Each mount's frame is its sensor frame: at its position, in base axes (the
/// axes its wrench is published in).
pub(super) fn publish_static_frames(
    node: &mut Node,
    config: &Config,
    stamp_ns: u64,
) -> Result<Publisher<TfMessage>, LiveError> {
    let qos = QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(100)))
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 });
    let tf = publisher(node, "", "/tf_static", "tf2_msgs/msg/TFMessage", &qos)?;
    let stamp = Time::from_ns(stamp_ns)?;
    let frame = |child: &str, at: [f64; 3]| TransformStamped {
        header: Header {
            stamp,
            frame_id: BASE_FRAME.into(),
        },
        child_frame_id: child.into(),
        transform: Transform {
            translation: Vector3 {
                x: at[0],
                y: at[1],
                z: at[2],
            },
            rotation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            },
        },
    };
    let mut transforms: Vec<TransformStamped> = config
        .mounts
        .iter()
        .map(|m| frame(&m.name, m.position))
        .collect();
    transforms.push(frame(DRIVE_UNIT_FRAME, config.drive_unit.center_of_mass));
    tf.publish(TfMessage { transforms }).map_err(dds)?;
    Ok(tf)
}

/// What the publisher thread shares with the others.
pub(super) struct PublisherContext {
    pub outputs: Outputs,
    pub counters: Arc<Counters>,
    pub loop_latency: Arc<Histogram>,
    /// From each tick's deadline to the moment its messages were handed to DDS, µs.
    pub publish_lateness: Arc<Histogram>,
    pub recorder: Option<RecorderThread>,
    /// Each body's largest motion, set by the tick thread when it ends, recorded with the bag.
    pub motion: Arc<std::sync::OnceLock<Vec<crate::engine::BodyMotion>>>,
    pub node_name: String,
    pub period_ns: u64,
}

/// How the publisher thread ended: the recording's error, how many messages it recorded, and the
/// writers, handed back so that they outlive the node's wait for acknowledgements (a dropped
/// DataWriter takes its RTPS writer with it: nothing more is repaired or acknowledged, and a
/// reader still owed the last samples never gets them).
pub(super) struct PublisherEnd {
    pub recording_error: Option<BagError>,
    pub recorded: Option<Result<u64, BagError>>,
    pub outputs: Outputs,
}

/// Publishes each sample, records it, returns its buffer to the pool; once a second publishes
/// `/diagnostics` and, on a terminal, the status line.
pub(super) fn publish_samples(mut cx: PublisherContext, mut pool: PublisherSide) -> PublisherEnd {
    let status = std::io::stderr().is_terminal();
    let recording = cx.recorder.is_some();
    let names = cx.outputs.names.clone();
    let per_tick = cx.outputs.per_tick();
    let mut recording_error = None;
    let mut peaks = vec![0.0f64; names.len()];
    let mut last_status = Instant::now();
    let mut seen = 0u64;
    let second = Histogram::new(LATENESS_EXACT_US);
    let (mut last_seen, mut last_overruns) = (0u64, 0u64);
    loop {
        // Polled: the tick unparks us after each sample.
        let (stamp, late_us, deadline, sample) = match pool.next() {
            Next::Sample(outgoing) => outgoing,
            Next::Empty => {
                std::thread::park_timeout(Duration::from_millis(1));
                continue;
            }
            Next::Ended => break,
        };
        second.add(late_us);
        let failed = cx.outputs.publish(stamp, &sample);
        if failed > 0 {
            cx.counters.undelivered.fetch_add(failed, Ordering::Relaxed);
        }
        cx.publish_lateness
            .add(deadline.elapsed().as_secs_f64() * 1e6);
        for (w, peak) in sample.mounts.iter().zip(peaks.iter_mut()) {
            *peak = peak.max(w[0].hypot(w[1]).hypot(w[2]));
        }
        cx.counters.published.fetch_add(per_tick, Ordering::Relaxed);
        if let Some(r) = cx.recorder.as_mut() {
            if let Err(e) = r.record(stamp, &sample) {
                eprintln!("error: recording stopped: {e}; the simulation keeps publishing");
                recording_error = Some(e);
                cx.recorder = None;
            }
        }
        seen += 1;
        let elapsed = last_status.elapsed();
        if elapsed >= Duration::from_secs(1) {
            last_status = Instant::now();
            let rate = (seen - last_seen) as f64 / elapsed.as_secs_f64();
            let overruns = cx.counters.overruns.load(Ordering::Relaxed);
            let dropped = cx.counters.dropped.load(Ordering::Relaxed);
            let (p50, p99, max) = (
                second.percentile(0.5),
                second.percentile(0.99),
                second.max(),
            );
            let recording_state = match (&recording_error, recording) {
                (Some(_), _) => "failed",
                (None, true) => "recording",
                (None, false) => "off",
            };
            let undelivered = cx.counters.undelivered.load(Ordering::Relaxed);
            let worrying = overruns > last_overruns
                || dropped > 0
                || undelivered > 0
                || recording_error.is_some();
            let load = |c: &std::sync::atomic::AtomicU64| c.load(Ordering::Relaxed).to_string();
            let kv = |k: &str, v: String| KeyValue {
                key: k.into(),
                value: v,
            };
            let mut values = vec![
                kv("tick_rate_hz", format!("{rate:.1}")),
                kv("lateness_p50_us", format!("{p50:.0}")),
                kv("lateness_p99_us", format!("{p99:.0}")),
                kv("lateness_max_us", format!("{max:.0}")),
                kv("overruns", overruns.to_string()),
                kv("dropped", dropped.to_string()),
                kv("inputs_accepted", load(&cx.counters.accepted)),
                kv("inputs_rejected", load(&cx.counters.rejected)),
                kv(
                    "inputs_dropped_queue_full",
                    load(&cx.counters.schedule_full),
                ),
                kv("messages_published", load(&cx.counters.published)),
                kv("messages_undelivered", load(&cx.counters.undelivered)),
                kv("recording", recording_state.into()),
            ];
            if cx.loop_latency.count() > 0 {
                values.push(kv(
                    "actuator_loop_latency_p50_ticks",
                    format!("{:.0}", cx.loop_latency.percentile(0.5)),
                ));
                values.push(kv(
                    "actuator_loop_latency_p99_ticks",
                    format!("{:.0}", cx.loop_latency.percentile(0.99)),
                ));
            }
            let diagnostics = Time::from_ns(stamp).map(|stamp| DiagnosticArray {
                header: Header {
                    stamp,
                    frame_id: String::new(),
                },
                status: vec![DiagnosticStatus {
                    level: u8::from(worrying),
                    name: format!("{}: tick loop", cx.node_name),
                    message: if worrying {
                        "late or dropped ticks".into()
                    } else {
                        "OK".into()
                    },
                    hardware_id: "mountsim".into(),
                    values,
                }],
            });
            if let Ok(diagnostics) = diagnostics {
                let _ = cx.outputs.diagnostics.publish(diagnostics);
            }
            if status {
                let peaks: Vec<String> = names
                    .iter()
                    .zip(&peaks)
                    .map(|(n, p)| format!("{n} {p:.1} N"))
                    .collect();
                eprint!(
                    "\r\x1b[2Kticks {seen}  {rate:.0} Hz  late p50/p99/max {p50:.0}/{p99:.0}/{max:.0} µs  \
                     overruns {overruns}  real time ×{:.2}  peak |F|: {}",
                    rate * cx.period_ns as f64 * 1e-9,
                    peaks.join(", ")
                );
            }
            second.clear();
            last_seen = seen;
            last_overruns = overruns;
        }
        pool.give_back(sample);
    }
    if status {
        eprintln!();
    }
    let motion = cx.motion.get().cloned().unwrap_or_default();
    let recorded = cx.recorder.map(|r| {
        r.finish_with(crate::bag::recorder::motion_record(&motion))
            .map(|info| info.message_count)
    });
    PublisherEnd {
        recording_error,
        recorded,
        outputs: cx.outputs,
    }
}
