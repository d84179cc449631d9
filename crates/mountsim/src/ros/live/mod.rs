//! `mountsim run` live: the engine stepped in real time, its samples published as ROS 2 topics.
//!
//! [`run_live`] wires four threads (see the [`crate::ros`] module): `inputs` validates what
//! arrives, the tick thread here steps the engine against absolute deadlines, `outputs` publishes
//! and records, and ros2-client's spinner does graph and discovery work.

mod inputs;
mod outputs;
mod pool;
mod tick;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::sync_channel;
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use ros2_client::{Node, Publisher};

use self::inputs::Source;
use self::outputs::{publish_samples, publish_static_frames, Outputs, PublisherContext};
use self::tick::{run_ticks, Lockstep, TickShared};
use crate::bag::recorder::{Recorder, RecorderThread};
use crate::config::Config;
use crate::engine::Sample;
use crate::histogram::{Histogram, LATENESS_EXACT_US};
use crate::model::{BASE_FRAME, DRIVE_UNIT_FRAME};
use crate::msg::TfMessage;
use crate::rig::clock::{prepare_for_deadlines, set_realtime, Clock, VirtualClock, WallClock};
use crate::rig::schedule::{Command, Target};
use crate::rig::Rig;
pub use crate::ros::node::LiveError;
use crate::ros::node::{dds, wait_for_matches, wrench_subscription, Participant};
use crate::ros::options::{LiveOptions, LockstepOptions};
use crate::ros::parameters::{self, RuntimeControls};

/// With simulation time, a stall of up to this much is caught up (its ticks run back to back);
/// a longer one moves the schedule on, so a controller answering 10 ms or more ahead keeps up.
pub const SIM_TIME_CATCH_UP: Duration = Duration::from_millis(5);

/// How long lock-step waits for its controllers to be discovered before tick 0.
const LOCKSTEP_DISCOVERY: Duration = Duration::from_secs(30);

/// What a live run did (`mountsim run --json` prints it; the bench reads it back).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct LiveReport {
    pub ticks: u64,
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub wall_s: f64,
    /// Wake-up lateness against the absolute deadline, µs.
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub lateness_p50_us: f64,
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub lateness_p99_us: f64,
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub lateness_p999_us: f64,
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub lateness_max_us: f64,
    /// From a tick's deadline to its messages handed to DDS, µs, and how many took over a period.
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub publish_p50_us: f64,
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub publish_p99_us: f64,
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub publish_p999_us: f64,
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub publish_max_us: f64,
    pub published_late: u64,
    /// Ticks that woke more than one period late (caught up, not skipped; with simulation time,
    /// those later than [`SIM_TIME_CATCH_UP`] moved the schedule on instead).
    pub overruns: u64,
    /// Simulation time: stalls after which the schedule moved on, and the wall time they took, ms.
    pub slips: u64,
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub slipped_ms: f64,
    /// Samples the publisher could not take in time (its pool was exhausted).
    pub dropped: u64,
    pub published: u64,
    /// Messages DDS did not take: its socket could not drain for 20 ms.
    pub undelivered: u64,
    pub inputs_accepted: u64,
    pub inputs_rejected: u64,
    /// Accepted inputs lost because a queue to the tick was full.
    pub inputs_dropped: u64,
    /// Actuator commands applied on arrival: ticks from the stamp they carry (the force sample
    /// they answer) to the tick that applied them.
    pub loop_latency_samples: u64,
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub loop_latency_p50_ticks: f64,
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub loop_latency_p99_ticks: f64,
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub loop_latency_max_ticks: f64,
    pub recording_error: Option<String>,
    pub recorded: Option<u64>,
    /// Lock-step: commands stamped for a tick already stepped (applied at the next), and commands
    /// that replaced another for the same tick (the later wins).
    pub lockstep_late: u64,
    pub lockstep_replaced: u64,
    pub rt_enabled: bool,
    /// Whether the publisher (and the inputs) ran at SCHED_FIFO one below the tick.
    pub publishing_rt: bool,
    /// The last tick's stamp, ns (0 without a tick): a reader that drained the stream has it.
    pub last_stamp_ns: u64,
    /// Whether every reliable subscriber acknowledged the last samples before the node ended
    /// (it waits up to [`crate::ros::node::LINGER`]).
    pub acknowledged: bool,
    /// The writers that were not acknowledged in time, each with how far it got.
    pub unacknowledged: Vec<String>,
    /// Each body's largest motion from its unloaded pose.
    pub motion: Vec<crate::engine::BodyMotion>,
}

/// Counters shared between threads (atomics: no locks).
#[derive(Debug, Default)]
struct Counters {
    accepted: AtomicU64,
    rejected: AtomicU64,
    schedule_full: AtomicU64,
    published: AtomicU64,
    undelivered: AtomicU64,
    overruns: AtomicU64,
    dropped: AtomicU64,
}

fn wall_clock_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// The excitation and actuator subscriptions, with the frame ids each accepts.
fn subscribe(node: &mut Node, options: &LiveOptions<'_>) -> Result<Vec<Source>, LiveError> {
    let mut subscribe =
        |topic: &str, target: Target, frames: Vec<String>| -> Result<Source, LiveError> {
            Ok(Source {
                target,
                subscription: wrench_subscription(node, &options.namespace, topic)?,
                frames,
            })
        };
    let mut sources = Vec::new();
    for (i, topic) in options.excitation_topics.iter().enumerate() {
        let frames = vec![DRIVE_UNIT_FRAME.to_string(), String::new()];
        sources.push(subscribe(topic, Target::Excitation(i), frames)?);
    }
    for (i, mount) in options.config.mounts.iter().enumerate() {
        let frames = vec![mount.name.clone(), BASE_FRAME.to_string(), String::new()];
        sources.push(subscribe(
            &crate::msg::topic::actuator(&mount.name),
            Target::Actuator(i),
            frames,
        )?);
    }
    Ok(sources)
}

/// Runs the node until the duration ends or `stop` is set.
///
/// In order: the rig, the DDS node with its parameters, outputs and subscriptions, the wait for
/// lock-step's controllers, then the threads — inputs, publisher (and recorder), tick — and, once
/// the tick thread is done, the shutdown that lets every sample reach its readers.
pub fn run_live(options: &LiveOptions<'_>, stop: Arc<AtomicBool>) -> Result<LiveReport, LiveError> {
    let config = options.config;
    let period_ns = config.simulation.period_ns();
    let rig = live_rig(options)?;
    let mounts = rig.mounts();
    let lockstep = options.lockstep.as_ref().map(|l| lockstep_gate(l, config));

    // The threads that carry a tick to and from DDS (the publisher and the inputs) run real-time
    // just below the tick when it does. Left ordinary, the publisher fell behind the stream on a
    // machine shared with other work while the tick kept time: one CPU taken by a busy loop
    // delayed samples 1.2 s on their way to DDS. RustDDS's own event loops stay ordinary: made
    // real-time as well, on a link losing 10 % of its packets their repair work kept Fast DDS
    // readers on the same CPU from running, and those stalled for good (4 of 6 runs, 0 of 4 with
    // the event loops ordinary).
    let publishing_priority = options.rt_priority.map(|p| (p - 1).max(1));

    let Dds {
        node,
        participant,
        controls,
        outputs,
        sources,
        _frames,
    } = join_dds(options, &rig)?;
    if let Some(gate) = &lockstep {
        await_controllers(&node, &outputs, &sources, gate, &stop)?;
    }

    let counters = Arc::new(Counters::default());
    let loop_latency = Arc::new(Histogram::new(4001));
    let publish_lateness = Arc::new(Histogram::new(LATENESS_EXACT_US));

    // Inputs: validated as they arrive, queued for the tick.
    let (to_tick, from_inputs) = sync_channel::<Command>(4096);
    let input_thread = {
        let (stop, counters, limit) = (
            Arc::clone(&stop),
            Arc::clone(&counters),
            options.input_limit,
        );
        spawn("inputs", move || {
            set_realtime(publishing_priority);
            inputs::forward(&sources, &to_tick, limit, &counters, &stop);
            // Handed back, not dropped: the publisher may still be sending its last samples
            // through this node's writers, and a write on a dropped participant never returns.
            node
        })?
    };

    // Publisher (and recorder), fed through a pool of preallocated samples.
    const POOL: usize = 8192;
    // Sized for every mount (ideal wrenches included), so clones never allocate on the tick.
    let (tick_side, publisher_side) = pool::pool(POOL, &Sample::new(mounts));
    let motion = Arc::new(std::sync::OnceLock::new());
    let publisher_thread = {
        let cx = PublisherContext {
            outputs,
            counters: Arc::clone(&counters),
            loop_latency: Arc::clone(&loop_latency),
            publish_lateness: Arc::clone(&publish_lateness),
            recorder: start_recorder(options, &rig)?,
            motion: Arc::clone(&motion),
            node_name: options.node_name.clone(),
            period_ns,
        };
        spawn("publisher", move || {
            let realtime = set_realtime(publishing_priority);
            (realtime, publish_samples(cx, publisher_side))
        })?
    };

    let tick = TickThread {
        rig,
        lockstep,
        from_inputs,
        tick_side,
        publisher: publisher_thread.thread().clone(),
        controls,
        counters: Arc::clone(&counters),
        loop_latency: Arc::clone(&loop_latency),
        stop: Arc::clone(&stop),
        motion,
        total_ticks: options
            .duration_s
            .map(|d| (d * config.simulation.rate_hz).round() as u64),
        rt_priority: options.rt_priority,
        sim_time: options.sim_time,
        wall_period_ns: period_ns as f64 / options.real_time_factor,
    };
    let tick_result = spawn("tick", move || tick.run())?
        .join()
        .map_err(|_| LiveError::Panicked("tick"))?;

    // Shutdown, in the order that lets every sample reach its readers.
    stop.store(true, Ordering::Relaxed);
    let (publisher_realtime, end) = publisher_thread
        .join()
        .map_err(|_| LiveError::Panicked("publisher"))?;
    // Only now, with every sample sent and acknowledged (or the wait over), may DDS shut down;
    // the writers live until then.
    let unacknowledged = crate::ros::node::linger(&participant);
    drop(end.outputs);
    drop(input_thread.join());

    let mut report = tick_result?;
    report.publishing_rt = publisher_realtime;
    report.acknowledged = unacknowledged.is_empty();
    report.unacknowledged = unacknowledged;
    report.add_counts(&counters, &loop_latency);
    report.add_publishing(&publish_lateness, period_ns);
    report.recording_error = end.recording_error.map(|e| e.to_string());
    match end.recorded {
        Some(Ok(n)) => report.recorded = Some(n),
        Some(Err(e)) => report.recording_error = Some(e.to_string()),
        None => {}
    }
    Ok(report)
}

impl LiveReport {
    /// The threads' counters and the closed loop's latency.
    fn add_counts(&mut self, counters: &Counters, loop_latency: &Histogram) {
        let load = |c: &AtomicU64| c.load(Ordering::Relaxed);
        self.published = load(&counters.published);
        self.undelivered = load(&counters.undelivered);
        self.inputs_accepted = load(&counters.accepted);
        self.inputs_rejected = load(&counters.rejected);
        self.inputs_dropped = load(&counters.schedule_full);
        self.loop_latency_samples = loop_latency.count();
        self.loop_latency_p50_ticks = loop_latency.percentile(0.5);
        self.loop_latency_p99_ticks = loop_latency.percentile(0.99);
        self.loop_latency_max_ticks = loop_latency.max();
    }

    /// Deadline → messages handed to DDS, and how many ticks took longer than a period.
    fn add_publishing(&mut self, publish_lateness: &Histogram, period_ns: u64) {
        self.publish_p50_us = publish_lateness.percentile(0.5);
        self.publish_p99_us = publish_lateness.percentile(0.99);
        self.publish_p999_us = publish_lateness.percentile(0.999);
        self.publish_max_us = publish_lateness.max();
        self.published_late = publish_lateness.above(period_ns as f64 * 1e-3);
    }
}

/// The node on DDS: its participant, runtime parameters, publishers and subscriptions.
struct Dds {
    node: Node,
    participant: Participant,
    controls: Arc<RuntimeControls>,
    outputs: Outputs,
    sources: Vec<Source>,
    /// The latched `/tf_static`, published for as long as the node lives.
    _frames: Publisher<TfMessage>,
}

/// Creates the node (its parameters declared, its spinner on a thread of its own), the mount
/// force publishers, the static frames and the input subscriptions.
fn join_dds(options: &LiveOptions<'_>, rig: &Rig) -> Result<Dds, LiveError> {
    let controls = Arc::new(RuntimeControls::new(options.builtin_excitation));
    let node_options = parameters::declare(
        ros2_client::NodeOptions::new().enable_rosout(true),
        options,
        rig.substeps(),
        &controls,
    );
    let (mut node, participant) = crate::ros::node::create_node(
        options.domain_id,
        &options.namespace,
        &options.node_name,
        node_options,
    )?;
    let outputs = Outputs::create(&mut node, options)?;
    let tf_stamp = if options.sim_time { 0 } else { wall_clock_ns() };
    let frames = publish_static_frames(&mut node, options.config, tf_stamp)?;
    let sources = subscribe(&mut node, options)?;
    // On /rosout (latched for its 10 s lifespan): what `ros2 node info` users read first.
    ros2_client::rosout!(
        node,
        ros2_client::log::LogLevel::Info,
        "simulating {} at {} Hz ({} engine, {} mounts): forces on {}",
        options.config.name,
        options.config.simulation.rate_hz,
        options.engine.name(),
        options.config.mounts.len(),
        crate::ros::node::topic_name(&options.namespace, crate::msg::topic::MOUNT_FORCE)
            .map(|n| n.to_string())
            .unwrap_or_default(),
    );
    let spinner = node.spinner().map_err(dds)?;
    spawn("ros-spinner", move || {
        let _ = smol::block_on(spinner.spin());
    })?;
    Ok(Dds {
        node,
        participant,
        controls,
        outputs,
        sources,
        _frames: frames,
    })
}

/// A named thread of the node.
fn spawn<T: Send + 'static>(
    name: &'static str,
    body: impl FnOnce() -> T + Send + 'static,
) -> Result<std::thread::JoinHandle<T>, LiveError> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(body)
        .map_err(|source| LiveError::Thread { name, source })
}

/// The live rig: inputs from the topics, the configured excitation repeated, stamps from 0 with
/// simulation time or else from the wall clock on a whole period (so that stamps of different
/// runs interleave). Refuses a duration whose last stamp `builtin_interfaces/Time` cannot hold.
fn live_rig(options: &LiveOptions<'_>) -> Result<Rig, LiveError> {
    let config = options.config;
    let period_ns = config.simulation.period_ns();
    let rig = Rig::builder(config)
        .engine(options.engine, options.substeps)
        .external_excitations(options.excitation_topics.len())
        .stale_timeout_s(options.stale_timeout_s)
        .schedule_horizon_s(options.schedule_horizon_s)
        .input_limit(options.input_limit)
        .repeat_excitation(true)
        .start_ns(if options.sim_time {
            0
        } else {
            wall_clock_ns().div_ceil(period_ns) * period_ns
        })
        .build()?;
    let last_tick = options
        .duration_s
        .map_or(0, |d| (d * config.simulation.rate_hz).round() as u64);
    let last_stamp = rig
        .stamp_ns(0)
        .saturating_add(last_tick.saturating_mul(period_ns));
    if crate::msg::Time::from_ns(last_stamp).is_err() {
        return Err(LiveError::StampsBeyond2038 {
            last_stamp_ns: last_stamp,
            max_ns: crate::msg::Time::MAX.to_ns(),
        });
    }
    Ok(rig)
}

/// Lock-step sends tick 0 once: waits until every controller is listening to the mount forces
/// and publishing on its actuator topic (or `stop`, or [`LOCKSTEP_DISCOVERY`] is over).
fn await_controllers(
    node: &Node,
    outputs: &Outputs,
    sources: &[Source],
    gate: &Lockstep,
    stop: &AtomicBool,
) -> Result<(), LiveError> {
    let missing = || -> Vec<String> {
        let mut missing = Vec::new();
        if outputs.force_subscribers(node) == 0 {
            missing.push("a subscriber of the mount forces".to_string());
        }
        for (i, name) in &gate.actuators {
            let source = sources
                .iter()
                .find(|s| matches!(s.target, Target::Actuator(j) if j == *i));
            if source.is_some_and(|s| s.subscription.get_publisher_count(node) == 0) {
                missing.push(format!("a publisher on /mount/{name}/actuator"));
            }
        }
        missing
    };
    wait_for_matches(missing, LOCKSTEP_DISCOVERY, stop)
        .map_err(|e| LiveError::ControllersMissing(Box::new(e)))
}

/// The recorder on its own thread, when the run records.
fn start_recorder(
    options: &LiveOptions<'_>,
    rig: &Rig,
) -> Result<Option<RecorderThread>, LiveError> {
    let Some(dir) = options.record else {
        return Ok(None);
    };
    let clock = if options.sim_time { "sim" } else { "wall" };
    let extra = [("mode", "live".to_string()), ("clock", clock.to_string())];
    let recorder = Recorder::create(
        dir,
        options.overwrite,
        options.config,
        options.engine,
        rig.substeps(),
        &extra,
    )?;
    Ok(Some(RecorderThread::start_nonblocking(
        recorder,
        rig.mounts(),
    )))
}

/// Everything the tick thread owns.
struct TickThread {
    rig: Rig,
    lockstep: Option<Lockstep>,
    from_inputs: std::sync::mpsc::Receiver<Command>,
    tick_side: pool::TickSide,
    /// Woken after each sample.
    publisher: std::thread::Thread,
    controls: Arc<RuntimeControls>,
    counters: Arc<Counters>,
    loop_latency: Arc<Histogram>,
    stop: Arc<AtomicBool>,
    /// The largest motion, handed to the publisher's last report.
    motion: Arc<std::sync::OnceLock<Vec<crate::engine::BodyMotion>>>,
    /// `None`: until `stop`.
    total_ticks: Option<u64>,
    rt_priority: Option<i32>,
    sim_time: bool,
    /// Wall time between ticks, ns (the tick period scaled by the real-time factor).
    wall_period_ns: f64,
}

impl TickThread {
    /// Steps the rig on its clock — the wall clock, or in lock-step the virtual one gated by the
    /// controllers' answers — until the last tick or `stop`.
    fn run(mut self) -> Result<LiveReport, LiveError> {
        let rt_enabled = prepare_for_deadlines(self.rt_priority);
        let mut wall = WallClock::starting_now(self.wall_period_ns);
        if self.sim_time {
            wall = wall.slipping_after(SIM_TIME_CATCH_UP);
        }
        let started = wall.start();
        let mut clock: Box<dyn Clock> = if self.lockstep.is_some() {
            Box::new(VirtualClock)
        } else {
            Box::new(wall)
        };
        let shared = TickShared {
            lockstep: self.lockstep.as_ref(),
            commands: &self.from_inputs,
            publisher: Some(&self.publisher),
            controls: &self.controls,
            counters: &self.counters,
            loop_latency: &self.loop_latency,
            stop: &self.stop,
        };
        let wall_period = Duration::from_nanos(self.wall_period_ns.round() as u64);
        let ticks = run_ticks(
            &mut self.rig,
            clock.as_mut(),
            wall_period,
            self.total_ticks,
            &mut self.tick_side,
            &shared,
        )?;
        let rig = &self.rig;
        let _ = self.motion.set(rig.motion().to_vec());
        let last_stamp_ns = ticks.ticks.checked_sub(1).map_or(0, |t| rig.stamp_ns(t));
        Ok(LiveReport {
            ticks: ticks.ticks,
            wall_s: started.elapsed().as_secs_f64(),
            lockstep_late: ticks.late,
            lockstep_replaced: ticks.replaced,
            slips: ticks.slips,
            slipped_ms: ticks.slipped.as_secs_f64() * 1e3,
            lateness_p50_us: ticks.lateness_p50_us,
            lateness_p99_us: ticks.lateness_p99_us,
            lateness_p999_us: ticks.lateness_p999_us,
            lateness_max_us: ticks.lateness_max_us,
            overruns: ticks.overruns,
            dropped: ticks.dropped,
            rt_enabled,
            last_stamp_ns,
            motion: rig.motion().to_vec(),
            ..LiveReport::default()
        })
    }
}

/// Checks lock-step's settings against the configuration.
/// The gate for options [`LiveOptionsBuilder::build`](crate::ros::LiveOptionsBuilder::build)
/// has checked: every actuator names a mount.
fn lockstep_gate(options: &LockstepOptions, config: &Config) -> Lockstep {
    let actuators = options
        .actuators
        .iter()
        .filter_map(|name| {
            let i = config.mounts.iter().position(|m| &m.name == name)?;
            Some((i, name.clone()))
        })
        .collect();
    Lockstep {
        actuators,
        delay: u64::from(options.delay_ticks),
        timeout: Duration::from_secs_f64(options.timeout_s),
    }
}

#[cfg(test)]
mod tests {
    use super::LiveReport;

    #[test]
    fn a_report_reads_back_what_it_printed_even_its_nans() {
        // No actuator command: the loop latency percentiles are NaN, printed as null.
        let report = LiveReport {
            ticks: 4000,
            wall_s: 1.0,
            loop_latency_p50_ticks: f64::NAN,
            recorded: Some(12_000),
            ..LiveReport::default()
        };
        let text = serde_json::to_string(&report).unwrap();
        assert!(text.contains("\"loop_latency_p50_ticks\":null"), "{text}");
        let back: LiveReport = serde_json::from_str(&text).unwrap();
        assert!(back.loop_latency_p50_ticks.is_nan());
        assert_eq!(
            (back.ticks, back.wall_s, back.recorded),
            (4000, 1.0, Some(12_000))
        );
    }
}
