//! `mountsim run` live: the engine stepped in real time, its samples published as ROS 2 topics.
//!
//! [`run_live`] wires four threads (see the [`crate::ros`] module): `inputs` validates what
//! arrives, the tick thread here steps the engine against absolute deadlines, `outputs` publishes
//! and records, and ros2-client's spinner does graph and discovery work.

mod inputs;
mod outputs;
mod stats;

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use ros2_client::Node;

use self::inputs::{Held, Input, Slot, Source};
use self::outputs::{publish_samples, publish_static_frames, Outgoing, Outputs, PublisherContext};
use self::stats::Histogram;
use crate::config::{Config, Signal};
use crate::engine::{self, EngineKind, Sample};
use crate::excitation::Excitation;
use crate::model::{wrench_shift, BASE_FRAME, DRIVE_UNIT_FRAME};
pub use crate::ros::node::LiveError;
use crate::ros::node::{dds, wrench_subscription};
use crate::ros::parameters::{self, RuntimeControls};
use crate::run::{Recorder, RecorderThread};
use crate::sensor::LoadCells;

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
    /// Inputs stamped up to this far ahead of the current tick wait for their tick, s.
    pub schedule_horizon_s: f64,
    /// SCHED_FIFO priority for the tick thread (and locked memory), when permitted.
    pub rt_priority: Option<i32>,
    /// Run the configured excitation as well as the input topics (repeating it).
    pub builtin_excitation: bool,
    /// Publish `/mount/<name>/force` per mount instead of one `/mount/force`.
    pub per_mount_topics: bool,
    /// Stamp with simulation time (from 0) and publish it on `/clock`.
    pub sim_time: bool,
    /// Simulated seconds per wall-clock second (only with `sim_time`; 1 otherwise).
    pub real_time_factor: f64,
}

/// What a live run did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct LiveReport {
    pub ticks: u64,
    pub wall_s: f64,
    /// Wake-up lateness against the absolute deadline, µs.
    pub lateness_p50_us: f64,
    pub lateness_p99_us: f64,
    pub lateness_p999_us: f64,
    pub lateness_max_us: f64,
    /// From a tick's deadline to its messages handed to DDS, µs, and how many took over a period.
    pub publish_p50_us: f64,
    pub publish_p99_us: f64,
    pub publish_p999_us: f64,
    pub publish_max_us: f64,
    pub published_late: u64,
    /// Ticks that woke more than one period late (they were caught up, not skipped).
    pub overruns: u64,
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
    pub loop_latency_p50_ticks: f64,
    pub loop_latency_p99_ticks: f64,
    pub loop_latency_max_ticks: f64,
    pub recording_error: Option<String>,
    pub recorded: Option<u64>,
    pub rt_enabled: bool,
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

fn wall_clock_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// The excitation and actuator subscriptions, with the frame ids each accepts.
fn subscribe(node: &mut Node, options: &LiveOptions<'_>) -> Result<Vec<Source>, LiveError> {
    let mut subscribe =
        |topic: &str, slot: Slot, frames: Vec<String>| -> Result<Source, LiveError> {
            Ok(Source {
                slot,
                subscription: wrench_subscription(node, &options.namespace, topic)?,
                frames,
            })
        };
    let mut sources = Vec::new();
    for (i, topic) in options.excitation_topics.iter().enumerate() {
        let frames = vec![DRIVE_UNIT_FRAME.to_string(), String::new()];
        sources.push(subscribe(topic, Slot::Excitation(i), frames)?);
    }
    for (i, mount) in options.config.mounts.iter().enumerate() {
        let frames = vec![mount.name.clone(), BASE_FRAME.to_string(), String::new()];
        sources.push(subscribe(
            &format!("/mount/{}/actuator", mount.name),
            Slot::Actuator(i),
            frames,
        )?);
    }
    Ok(sources)
}

/// Ticks after which the built-in excitation repeats: a sweep plus a second of rest.
fn builtin_period(config: &Config, rate: f64) -> Option<u64> {
    config
        .excitation
        .iter()
        .map(|e| match &e.signal {
            Signal::Chirp { duration_s, .. } | Signal::MotorRunup { duration_s, .. } => {
                Some(*duration_s)
            }
            _ => None,
        })
        .try_fold(0.0f64, |acc, d| d.map(|d| acc.max(d)))
        .map(|d| ((d + 1.0) * rate).round() as u64)
        .filter(|&p| p > 0)
}

/// Runs the node until the duration ends or `stop` is set.
pub fn run_live(options: &LiveOptions<'_>, stop: Arc<AtomicBool>) -> Result<LiveReport, LiveError> {
    let config = options.config;
    let rate = config.simulation.rate_hz;
    let period_ns = config.simulation.period_ns();
    let factor = options.real_time_factor;
    if !(factor.is_finite() && factor > 0.0) || (!options.sim_time && factor != 1.0) {
        return Err(LiveError::Invalid(format!(
            "--real-time-factor {factor}: must be a positive number, and other than 1 only with \
             --sim-time (wall-clock stamps cannot run faster or slower than the wall clock)"
        )));
    }
    let mut engine = engine::build(options.engine, config, options.substeps)?;
    let mounts = engine.mounts();
    let positions: Vec<nalgebra::Vector3<f64>> = config
        .mounts
        .iter()
        .map(|m| nalgebra::Vector3::from(m.position))
        .collect();
    let com = nalgebra::Vector3::from(config.drive_unit.center_of_mass);

    // DDS.
    let controls = Arc::new(RuntimeControls::new(options.builtin_excitation));
    let node_options = parameters::declare(
        ros2_client::NodeOptions::new().enable_rosout(true),
        options,
        engine.substeps(),
        &controls,
    );
    let mut node =
        crate::ros::node::create_node(options.domain_id, &options.node_name, node_options)?;
    let outputs = Outputs::create(&mut node, options)?;
    let tf_stamp = if options.sim_time { 0 } else { wall_clock_ns() };
    let _tf = publish_static_frames(&mut node, config, tf_stamp)?;
    let sources = subscribe(&mut node, options)?;
    let spinner = node.spinner().map_err(dds)?;
    std::thread::Builder::new()
        .name("ros-spinner".into())
        .spawn(move || {
            let _ = smol::block_on(spinner.spin());
        })
        .map_err(|e| LiveError::Invalid(e.to_string()))?;

    let counters = Arc::new(Counters::default());
    let loop_latency = Arc::new(Histogram::new(4001));
    let publish_lateness = Arc::new(Histogram::new(20_001));

    // Inputs: validated as they arrive, queued for the tick.
    let (to_tick, from_inputs) = sync_channel::<Input>(4096);
    let input_thread = {
        let (stop, counters, limit) = (
            Arc::clone(&stop),
            Arc::clone(&counters),
            options.input_limit,
        );
        std::thread::Builder::new()
            .name("inputs".into())
            .spawn(move || {
                inputs::forward(&sources, &to_tick, limit, &counters, &stop);
                drop(node);
            })
            .map_err(|e| LiveError::Invalid(e.to_string()))?
    };

    // Publisher (and recorder), fed through a pool of preallocated samples.
    const POOL: usize = 8192;
    // Sized for every mount (ideal wrenches included), so clones never allocate on the tick.
    let template = Sample::new(mounts);
    let mut load_cells = LoadCells::new(config);
    let (to_publisher, samples) = sync_channel::<Outgoing>(POOL);
    let (to_free, free) = sync_channel::<Sample>(POOL);
    for _ in 0..POOL {
        let _ = to_free.send(template.clone());
    }
    let recorder = match options.record {
        Some(dir) => {
            let clock = if options.sim_time { "sim" } else { "wall" };
            let extra = [("mode", "live".to_string()), ("clock", clock.to_string())];
            let r = Recorder::create(
                dir,
                options.overwrite,
                config,
                options.engine,
                engine.substeps(),
                &extra,
            )?;
            Some(RecorderThread::start_nonblocking(r, mounts))
        }
        None => None,
    };
    let motion = Arc::new(std::sync::OnceLock::new());
    let tick_motion = Arc::clone(&motion);
    let publisher_thread = {
        let cx = PublisherContext {
            outputs,
            counters: Arc::clone(&counters),
            loop_latency: Arc::clone(&loop_latency),
            publish_lateness: Arc::clone(&publish_lateness),
            recorder,
            motion: Arc::clone(&motion),
            node_name: options.node_name.clone(),
            period_ns,
        };
        std::thread::Builder::new()
            .name("publisher".into())
            .spawn(move || publish_samples(cx, samples, to_free))
            .map_err(|e| LiveError::Invalid(e.to_string()))?
    };

    // The tick thread.
    let excitation_count = options.excitation_topics.len();
    let stale_ticks = (options.stale_timeout_s * rate).round().max(1.0) as u64;
    let horizon_ns = (options.schedule_horizon_s.max(0.0) * 1e9) as u64;
    let total_ticks = options.duration_s.map(|d| (d * rate).round() as u64);
    // Built even with --no-excitation: `ros2 param set … excitation.enabled true` turns it on.
    let mut builtin = Excitation::new(&config.excitation, rate);
    let tick_controls = Arc::clone(&controls);
    let repeat = builtin_period(config, rate);
    let rt_priority = options.rt_priority;
    let sim_time = options.sim_time;
    // Wall time between ticks, ns (the tick period scaled by the real-time factor).
    let wall_period_ns = period_ns as f64 / factor;
    let tick_stop = Arc::clone(&stop);
    let tick_counters = Arc::clone(&counters);
    let tick_latency = Arc::clone(&loop_latency);
    let tick_thread = std::thread::Builder::new()
        .name("tick".into())
        .spawn(move || -> Result<LiveReport, engine::EngineError> {
            // SAFETY: prctl with PR_SET_TIMERSLACK and a value: sleeps wake within 1 µs, not 50.
            unsafe {
                libc::prctl(libc::PR_SET_TIMERSLACK, 1u64);
            }
            let rt_enabled = rt_priority.is_some_and(enable_realtime);
            let lateness = Histogram::new(20_001);
            let mut sample = template;
            let mut excitations: Vec<Held> = (0..excitation_count).map(|_| Held::new()).collect();
            let mut actuators: Vec<Held> = (0..mounts).map(|_| Held::new()).collect();
            let (mut overruns, mut dropped) = (0u64, 0u64);
            let wall_period = Duration::from_nanos(wall_period_ns.round() as u64);
            let start = Instant::now();
            // Wall-clock stamps start on a whole period, so stamps of different runs interleave.
            let start_ns = if sim_time {
                0
            } else {
                wall_clock_ns().div_ceil(period_ns) * period_ns
            };
            let mut tick = 0u64;
            while !tick_stop.load(Ordering::Relaxed) && total_ticks.is_none_or(|t| tick < t) {
                let deadline = start + Duration::from_nanos((wall_period_ns * tick as f64) as u64);
                let now = Instant::now();
                if now < deadline {
                    std::thread::sleep(deadline - now);
                }
                let late = Instant::now().saturating_duration_since(deadline);
                let late_us = late.as_secs_f64() * 1e6;
                lateness.add(late_us);
                if late > wall_period {
                    overruns += 1;
                    tick_counters.overruns.store(overruns, Ordering::Relaxed);
                }
                let now_ns = start_ns + tick * period_ns;
                while let Ok(input) = from_inputs.try_recv() {
                    let held = match input.slot {
                        Slot::Excitation(i) => &mut excitations[i],
                        Slot::Actuator(i) => {
                            // The loop latency: from the force sample a command answers (its
                            // stamp) to this tick, for commands that apply on arrival.
                            let age = now_ns.wrapping_sub(input.stamp_ns);
                            if input.stamp_ns <= now_ns && age < 1_000_000_000 {
                                tick_latency.add((age / period_ns) as f64);
                            }
                            &mut actuators[i]
                        }
                    };
                    if !held.take(&input, tick, now_ns, horizon_ns) {
                        tick_counters.schedule_full.fetch_add(1, Ordering::Relaxed);
                    }
                }
                let gain = tick_controls.excitation_gain();
                let mut applied = [0.0; 6];
                if gain != 0.0 {
                    let b = builtin.sample(repeat.map_or(tick, |p| tick % p));
                    for c in 0..6 {
                        applied[c] = gain * b[c];
                    }
                }
                for held in excitations.iter_mut() {
                    if let Some(w) = held.advance(tick, now_ns, stale_ticks) {
                        for c in 0..6 {
                            applied[c] += w[c];
                        }
                    }
                }
                // Actuators act between the drive unit and the base at their mounts: on the unit
                // as a wrench moved to its centre of mass, on the base as their reaction.
                let mut input = applied;
                for (i, held) in actuators.iter_mut().enumerate() {
                    if let Some(w) = held.advance(tick, now_ns, stale_ticks) {
                        let f = nalgebra::Vector3::new(w[0], w[1], w[2]);
                        let m = (positions[i] - com).cross(&f);
                        for c in 0..3 {
                            input[c] += w[c];
                            input[3 + c] += w[3 + c] + m[c];
                        }
                    }
                }
                engine.step(&input, &mut sample)?;
                sample.applied = applied;
                for (i, held) in actuators.iter().enumerate() {
                    if held.live {
                        let w = &held.wrench;
                        let reaction =
                            wrench_shift(&positions[i]) * nalgebra::Vector6::from_column_slice(w);
                        for c in 0..6 {
                            sample.mounts[i][c] -= w[c];
                            sample.total[c] -= reaction[c];
                        }
                    }
                }
                load_cells.set_noise(tick_controls.load_cell_noise());
                load_cells.measure(&mut sample);
                match free.try_recv() {
                    Ok(mut buffer) => {
                        buffer.clone_from(&sample);
                        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) =
                            to_publisher.try_send((now_ns, late_us, deadline, buffer))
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
            let _ = tick_motion.set(engine.motion().to_vec());
            Ok(LiveReport {
                ticks: tick,
                wall_s: start.elapsed().as_secs_f64(),
                lateness_p50_us: lateness.percentile(0.5),
                lateness_p99_us: lateness.percentile(0.99),
                lateness_p999_us: lateness.percentile(0.999),
                lateness_max_us: lateness.max(),
                overruns,
                dropped,
                rt_enabled,
                motion: engine.motion().to_vec(),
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
    let load = |c: &AtomicU64| c.load(Ordering::Relaxed);
    report.published = load(&counters.published);
    report.undelivered = load(&counters.undelivered);
    report.inputs_accepted = load(&counters.accepted);
    report.inputs_rejected = load(&counters.rejected);
    report.inputs_dropped = load(&counters.schedule_full);
    report.publish_p50_us = publish_lateness.percentile(0.5);
    report.publish_p99_us = publish_lateness.percentile(0.99);
    report.publish_p999_us = publish_lateness.percentile(0.999);
    report.publish_max_us = publish_lateness.max();
    report.published_late = publish_lateness.above(period_ns as f64 * 1e-3);
    report.loop_latency_samples = loop_latency.count();
    report.loop_latency_p50_ticks = loop_latency.percentile(0.5);
    report.loop_latency_p99_ticks = loop_latency.percentile(0.99);
    report.loop_latency_max_ticks = loop_latency.max();
    report.recording_error = recording_error;
    match recorded {
        Some(Ok(n)) => report.recorded = Some(n),
        Some(Err(e)) => report.recording_error = Some(e),
        None => {}
    }
    Ok(report)
}
