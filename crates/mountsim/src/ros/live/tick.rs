//! The tick thread's loop: a [`Rig`] stepped on a [`Clock`]'s deadlines, fed the commands the
//! input thread validated, each sample handed to the publisher through a pool of preallocated
//! samples. Nothing here touches DDS, so the loop runs in tests on a virtual clock.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::time::Duration;

use super::outputs::Outgoing;
use super::Counters;
use crate::engine::{EngineError, Sample};
use crate::histogram::{Histogram, LATENESS_EXACT_US};
use crate::rig::clock::Clock;
use crate::rig::schedule::{Command, Refusal, Target};
use crate::rig::Rig;
use crate::ros::parameters::RuntimeControls;

/// Lock-step: after publishing tick k, wait for a command stamped for tick k + `delay` from each
/// of these actuators before stepping on.
#[derive(Debug, Clone)]
pub(super) struct Lockstep {
    /// (mount index, mount name) of each actuator waited for.
    pub actuators: Vec<(usize, String)>,
    pub delay: u64,
    /// A controller silent this long stops the run.
    pub timeout: Duration,
}

/// Why the tick loop stopped early.
#[derive(Debug, thiserror::Error)]
pub(super) enum TickError {
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error(
        "lock-step: no command for tick {tick} from the controller of {actuators} within {timeout_s} s \
         (the run stopped at tick {stopped}; the recording holds every tick before)"
    )]
    Silent {
        actuators: String,
        tick: u64,
        stopped: u64,
        timeout_s: f64,
    },
}

/// What the tick loop shares with the other threads.
pub(super) struct TickShared<'a> {
    pub commands: &'a Receiver<Command>,
    pub to_publisher: &'a SyncSender<Outgoing>,
    /// The publisher's thread, woken after each sample. It polls `to_publisher` and parks instead
    /// of blocking in `recv`: a receiver blocked in a std channel makes every `try_send` take the
    /// channel's waker mutex, and a publisher preempted while holding it (on a loaded machine, for
    /// tens of ms) would hold the real-time tick back with it. `unpark` takes no lock.
    pub publisher: Option<&'a std::thread::Thread>,
    /// Empty samples back from the publisher.
    pub free: &'a Receiver<Sample>,
    pub controls: &'a RuntimeControls,
    pub counters: &'a Counters,
    /// Ticks from the stamp of an actuator command applied on arrival to the tick applying it.
    pub loop_latency: &'a Histogram,
    pub stop: &'a AtomicBool,
    pub lockstep: Option<&'a Lockstep>,
}

/// What the tick loop measured.
#[derive(Debug, Clone, Default)]
pub(super) struct TickReport {
    pub ticks: u64,
    pub lateness_p50_us: f64,
    pub lateness_p99_us: f64,
    pub lateness_p999_us: f64,
    pub lateness_max_us: f64,
    pub overruns: u64,
    pub dropped: u64,
    /// Lock-step: commands stamped for a tick already stepped (applied at the next), and commands
    /// that replaced another for the same tick.
    pub late: u64,
    pub replaced: u64,
    /// How often the clock moved its schedule on after a stall, and by how much in all.
    pub slips: u64,
    pub slipped: Duration,
}

/// Steps `rig` on `clock` until `total_ticks` (or forever) or `stop`; `wall_period` is the wall
/// time between ticks (a wake-up later than that is an overrun).
pub(super) fn run_ticks(
    rig: &mut Rig,
    clock: &mut dyn Clock,
    wall_period: Duration,
    total_ticks: Option<u64>,
    shared: &TickShared<'_>,
) -> Result<TickReport, TickError> {
    let lateness = Histogram::new(LATENESS_EXACT_US);
    let period_ns = rig.period_ns();
    let (mut overruns, mut dropped) = (0u64, 0u64);
    let counters = shared.counters;
    let mut tick = rig.tick();
    let mut gate = Gate::new(rig.mounts(), shared.lockstep.is_some());
    while !shared.stop.load(Ordering::Relaxed) && total_ticks.is_none_or(|t| tick < t) {
        let (deadline, late) = clock.wait_for(tick);
        let late_us = late.as_secs_f64() * 1e6;
        lateness.add(late_us);
        if late > wall_period {
            overruns += 1;
            counters.overruns.store(overruns, Ordering::Relaxed);
        }
        let now_ns = rig.stamp_ns(tick);
        // Lock-step, after tick − 1 was published: its answers, meant for tick − 1 + delay.
        let gated = shared
            .lockstep
            .filter(|_| tick > 0)
            .map(|l| (l, rig.stamp_ns(tick - 1 + l.delay)));
        let mut take = |command: Command, gate: &mut Gate| {
            if let Target::Actuator(i) = command.target {
                gate.saw(i, command.stamp_ns, now_ns, period_ns, shared);
                // The loop latency: from the force sample a command answers (its stamp) to this
                // tick, for commands that apply on arrival.
                let age = now_ns.wrapping_sub(command.stamp_ns);
                if command.stamp_ns <= now_ns && age < 1_000_000_000 && !gate.on {
                    shared.loop_latency.add((age / period_ns) as f64);
                }
            }
            match rig.command(&command) {
                Ok(_) => {}
                Err(Refusal::ScheduleFull) => {
                    counters.schedule_full.fetch_add(1, Ordering::Relaxed);
                }
                // The input thread checked it already; a refusal here is still a rejection.
                Err(_) => {
                    counters.rejected.fetch_add(1, Ordering::Relaxed);
                }
            }
        };
        while let Ok(command) = shared.commands.try_recv() {
            take(command, &mut gate);
        }
        if let Some((lockstep, due)) = gated {
            let deadline = std::time::Instant::now() + lockstep.timeout;
            while let Some(missing) = gate.missing(due, lockstep) {
                let left = deadline.saturating_duration_since(std::time::Instant::now());
                match shared.commands.recv_timeout(left) {
                    Ok(command) => take(command, &mut gate),
                    Err(_) if shared.stop.load(Ordering::Relaxed) => break,
                    Err(_) => {
                        return Err(TickError::Silent {
                            actuators: missing,
                            tick: tick - 1 + lockstep.delay,
                            stopped: tick,
                            timeout_s: lockstep.timeout.as_secs_f64(),
                        })
                    }
                }
            }
        }
        rig.set_excitation_gain(shared.controls.excitation_gain());
        rig.set_load_cell_noise(shared.controls.load_cell_noise());
        let sample = rig.step()?;
        match shared.free.try_recv() {
            Ok(mut buffer) => {
                buffer.clone_from(sample);
                if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = shared
                    .to_publisher
                    .try_send((now_ns, late_us, deadline, buffer))
                {
                    dropped += 1;
                    counters.dropped.store(dropped, Ordering::Relaxed);
                }
                if let Some(publisher) = shared.publisher {
                    publisher.unpark();
                }
            }
            Err(_) => {
                dropped += 1;
                counters.dropped.store(dropped, Ordering::Relaxed);
            }
        }
        tick += 1;
    }
    let (slips, slipped) = clock.slipped();
    Ok(TickReport {
        ticks: tick,
        lateness_p50_us: lateness.percentile(0.5),
        lateness_p99_us: lateness.percentile(0.99),
        lateness_p999_us: lateness.percentile(0.999),
        lateness_max_us: lateness.max(),
        overruns,
        dropped,
        late: gate.late,
        replaced: gate.replaced,
        slips,
        slipped,
    })
}

/// Lock-step bookkeeping: the latest stamp seen per actuator.
struct Gate {
    on: bool,
    latest: Vec<Option<u64>>,
    late: u64,
    replaced: u64,
}

impl Gate {
    fn new(mounts: usize, on: bool) -> Gate {
        Gate {
            on,
            latest: vec![None; mounts],
            late: 0,
            replaced: 0,
        }
    }

    /// Notes a command from actuator `i` stamped `stamp`, taken before tick `tick` (stamped `now`).
    fn saw(&mut self, i: usize, stamp: u64, now: u64, period: u64, shared: &TickShared<'_>) {
        if !self.on {
            return;
        }
        if stamp < now {
            self.late += 1;
        }
        if self.latest[i] == Some(stamp) {
            self.replaced += 1;
            if self.replaced == 1 {
                // Once: the tick thread must not do I/O per tick, and one line says it happens.
                let name = shared
                    .lockstep
                    .and_then(|l| l.actuators.iter().find(|(j, _)| *j == i))
                    .map_or("an actuator", |(_, name)| name.as_str());
                eprintln!(
                    "warning: lock-step: a second command from the controller of {name} for \
                     tick {} (the later one applies); further ones are only counted",
                    stamp / period
                );
            }
        }
        if self.latest[i].is_none_or(|l| stamp > l) {
            self.latest[i] = Some(stamp);
        }
        // The closed-loop latency: from the last tick published (the sample answered) to the
        // tick the command is for.
        if stamp >= now {
            shared.loop_latency.add(((stamp - now) / period + 1) as f64);
        }
    }

    /// The actuators (names) with nothing yet stamped `due` or later; `None` when all have.
    fn missing(&self, due: u64, lockstep: &Lockstep) -> Option<String> {
        let names: Vec<&str> = lockstep
            .actuators
            .iter()
            .filter(|(i, _)| self.latest[*i].is_none_or(|l| l < due))
            .map(|(_, name)| name.as_str())
            .collect();
        (!names.is_empty()).then(|| names.join(", "))
    }
}

#[cfg(test)]
mod tests {
    use std::sync::mpsc::sync_channel;
    use std::time::Instant;

    use super::*;
    use crate::config::builtin;
    use crate::engine::EngineKind;
    use crate::rig::clock::VirtualClock;

    /// A virtual clock that, as tick k comes due, sends what the script holds for k: commands
    /// arriving while the loop runs, as from the input thread.
    struct Scripted {
        script: Vec<(u64, Command)>,
        to_tick: SyncSender<Command>,
    }

    impl Clock for Scripted {
        fn wait_for(&mut self, tick: u64) -> (Instant, Duration) {
            for (_, command) in self.script.iter().filter(|(k, _)| *k == tick) {
                self.to_tick.send(*command).unwrap();
            }
            (Instant::now(), Duration::ZERO)
        }
    }

    /// mount_2's force.z per tick, from the samples the loop handed to the publisher.
    fn run(script: Vec<(u64, Command)>, ticks: u64, gain_off: bool) -> (Vec<f64>, Counters) {
        let config = builtin("b0").unwrap().unwrap();
        let mut rig = Rig::builder(&config)
            .engine(EngineKind::Linear, None)
            .stale_timeout_s(0.01)
            .start_ns(0)
            .build()
            .unwrap();
        let (to_tick, commands) = sync_channel(64);
        let (to_publisher, samples) = sync_channel(ticks as usize);
        let (to_free, free) = sync_channel(ticks as usize);
        for _ in 0..ticks {
            to_free.send(Sample::new(rig.mounts())).unwrap();
        }
        let controls = RuntimeControls::new(!gain_off);
        let counters = Counters::default();
        let loop_latency = Histogram::new(4001);
        let stop = AtomicBool::new(false);
        let shared = TickShared {
            commands: &commands,
            to_publisher: &to_publisher,
            publisher: None,
            free: &free,
            controls: &controls,
            counters: &counters,
            loop_latency: &loop_latency,
            stop: &stop,
            lockstep: None,
        };
        let mut clock = Scripted { script, to_tick };
        let period = Duration::from_micros(250);
        let report = run_ticks(&mut rig, &mut clock, period, Some(ticks), &shared).unwrap();
        assert_eq!(
            (report.ticks, report.dropped, report.overruns),
            (ticks, 0, 0)
        );
        let values = samples
            .try_iter()
            .enumerate()
            .map(|(k, (stamp, _, _, sample))| {
                assert_eq!(stamp, k as u64 * 250_000, "stamped with its tick");
                sample.mounts[1][2]
            })
            .collect();
        (values, counters)
    }

    fn actuator(tick: u64, fz: f64) -> Command {
        Command {
            target: Target::Actuator(1),
            stamp_ns: tick * 250_000,
            wrench: [0.0, 0.0, fz, 0.0, 0.0, 0.0],
        }
    }

    #[test]
    fn the_live_loop_schedules_by_stamp_releases_stale_inputs_and_counts_refusals() {
        // Arrives at tick 10, stamped 0.5 s ahead: applies at exactly tick 2010, is released
        // 0.01 s (40 ticks) later without a refresh.
        let ahead = (10, actuator(2010, 50.0));
        let refreshes = (2011..2100).map(|k| (k, actuator(k, 50.0)));
        let (plain, _) = run(Vec::new(), 2600, false);
        let (once, _) = run(vec![ahead], 2600, false);
        let (refreshed, _) = run(
            std::iter::once(ahead).chain(refreshes).collect(),
            2600,
            false,
        );
        let diff =
            |a: &[f64], b: &[f64]| -> Vec<f64> { a.iter().zip(b).map(|(x, y)| x - y).collect() };
        let d = diff(&once, &plain);
        assert!(d[..2010].iter().all(|v| *v == 0.0));
        assert!((d[2010] + 50.0).abs() < 1e-9, "{}", d[2010]);
        let d = diff(&once, &refreshed);
        assert!(d[..=2050].iter().all(|v| *v == 0.0));
        assert!(
            (d[2051] - 50.0).abs() < 1e-9,
            "released at 2051: {}",
            d[2051]
        );
        // Arrives at tick 2500 stamped for tick 3 (late): applies at once. A NaN is refused,
        // counted, and changes nothing.
        let script = vec![(2500, actuator(3, 20.0)), (2520, actuator(2520, f64::NAN))];
        let (late, counters) = run(script, 2600, false);
        let d = diff(&late, &plain);
        assert!(d[..2500].iter().all(|v| *v == 0.0));
        assert!((d[2500] + 20.0).abs() < 1e-9, "{}", d[2500]);
        let (late_only, _) = run(vec![(2500, actuator(3, 20.0))], 2600, false);
        assert_eq!(late, late_only, "the NaN changed nothing");
        assert_eq!(counters.rejected.load(Ordering::Relaxed), 1, "the NaN");
        assert_eq!(counters.schedule_full.load(Ordering::Relaxed), 0);
    }

    #[test]
    fn excitation_off_at_run_time_silences_the_configured_excitation() {
        let (on, _) = run(Vec::new(), 400, false);
        let (off, _) = run(Vec::new(), 400, true);
        let spread = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max((x - v[0]).abs()));
        assert!(spread(&on) > 1e-6, "the chirp moves the force");
        assert_eq!(
            spread(&off),
            0.0,
            "nothing moves without it (gravity at rest)"
        );
    }

    /// Lock-step with a controller on its own thread: proportional feedback on mount_2's force,
    /// answering each sample for tick k + delay; it falls silent after `answers` samples.
    fn lockstep_run(
        delay: u64,
        answers: usize,
        ticks: u64,
    ) -> (Result<TickReport, TickError>, Vec<f64>, Histogram) {
        let config = builtin("b0").unwrap().unwrap();
        let mut rig = Rig::builder(&config)
            .engine(EngineKind::Linear, None)
            .start_ns(0)
            .build()
            .unwrap();
        let (to_tick, commands) = sync_channel(64);
        let (to_publisher, samples) = sync_channel::<Outgoing>(ticks as usize);
        let (to_free, free) = sync_channel(ticks as usize);
        for _ in 0..ticks {
            to_free.send(Sample::new(rig.mounts())).unwrap();
        }
        let controller = std::thread::spawn(move || {
            let mut seen = Vec::new();
            for (stamp, _, _, sample) in samples.iter() {
                let y = sample.mounts[1][2];
                seen.push(y);
                if seen.len() <= answers {
                    let u = -0.05 * (y - seen[0]);
                    let _ = to_tick.send(actuator(stamp / 250_000 + delay, u));
                }
            }
            seen
        });
        let controls = RuntimeControls::new(true);
        let counters = Counters::default();
        let loop_latency = Histogram::new(4001);
        let stop = AtomicBool::new(false);
        let lockstep = Lockstep {
            actuators: vec![(1, "mount_2".into())],
            delay,
            timeout: Duration::from_millis(300),
        };
        let shared = TickShared {
            commands: &commands,
            to_publisher: &to_publisher,
            publisher: None,
            free: &free,
            controls: &controls,
            counters: &counters,
            loop_latency: &loop_latency,
            stop: &stop,
            lockstep: Some(&lockstep),
        };
        let period = Duration::from_micros(250);
        let result = run_ticks(&mut rig, &mut VirtualClock, period, Some(ticks), &shared);
        drop(to_publisher);
        (result, controller.join().unwrap(), loop_latency)
    }

    #[test]
    fn lockstep_waits_for_each_answer_and_is_deterministic() {
        let (first, a, latency) = lockstep_run(2, usize::MAX, 2000);
        let report = first.unwrap();
        assert_eq!((report.ticks, report.late, report.replaced), (2000, 0, 0));
        assert_eq!(
            latency.count(),
            1999,
            "every answer counted (the last tick's comes after the end)"
        );
        assert_eq!(
            (latency.percentile(0.0), latency.max()),
            (2.0, 2.0),
            "exactly the delay"
        );
        let (_, b, _) = lockstep_run(2, usize::MAX, 2000);
        assert!(
            a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
            "bit-identical"
        );
        let (_, open_loop, _) = lockstep_run(2, 0, 1);
        assert_eq!(open_loop.len(), 1);
    }

    #[test]
    fn lockstep_stops_with_the_name_of_a_silent_controller() {
        let (result, seen, _) = lockstep_run(1, 100, 2000);
        let e = result.unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("mount_2") && text.contains("tick 101"),
            "{text}"
        );
        assert_eq!(
            seen.len(),
            101,
            "tick 100 was published, tick 101 never stepped"
        );
    }
}
