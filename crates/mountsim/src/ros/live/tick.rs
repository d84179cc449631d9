//! The tick thread's loop: a [`Rig`] stepped on a [`Clock`]'s deadlines, fed the commands the
//! input thread validated, each sample handed to the publisher through a pool of preallocated
//! samples ([`super::pool`]). Nothing here touches DDS, so the loop runs in tests on a virtual
//! clock.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;
use std::time::Duration;

use super::pool::TickSide;
use super::Counters;
use crate::histogram::Histogram;
use crate::rig::clock::Clock;
use crate::rig::runtime::{Runtime, Stage, Timing};
use crate::rig::schedule::{Command, Refusal, Target};
use crate::rig::Rig;
use crate::ros::node::LiveError;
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

/// What the tick loop shares with the other threads.
pub(super) struct TickShared<'a> {
    pub commands: &'a Receiver<Command>,
    /// The publisher's thread, woken after each sample (it polls the pool and parks; `unpark`
    /// takes no lock).
    pub publisher: Option<&'a std::thread::Thread>,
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

/// Steps `rig` on `clock` until `total_ticks` (or forever) or `stop`, each sample into `pool`;
/// `wall_period` is the wall time between ticks (a wake-up later than that is an overrun).
pub(super) fn run_ticks(
    rig: &mut Rig,
    clock: &mut dyn Clock,
    wall_period: Duration,
    total_ticks: Option<u64>,
    pool: &mut TickSide,
    shared: &TickShared<'_>,
) -> Result<TickReport, LiveError> {
    let mut inputs = Inputs {
        gate: Gate::new(rig.mounts(), shared.lockstep.is_some()),
        shared,
    };
    let mut publishing = Publishing {
        pool,
        shared,
        overruns: 0,
        dropped: 0,
    };
    let run = Runtime::new(clock, shared.stop)
        .until_tick(total_ticks)
        .overrun_after(wall_period)
        .run::<LiveError>(rig, &mut [&mut inputs, &mut publishing])?;
    Ok(TickReport {
        ticks: run.ticks,
        lateness_p50_us: run.lateness_p50_us,
        lateness_p99_us: run.lateness_p99_us,
        lateness_p999_us: run.lateness_p999_us,
        lateness_max_us: run.lateness_max_us,
        overruns: run.overruns,
        dropped: publishing.dropped,
        late: inputs.gate.late,
        replaced: inputs.gate.replaced,
        slips: run.slips,
        slipped: run.slipped,
    })
}

/// Before each tick: the commands the input thread queued, and in lock-step the controllers'
/// answers to the last tick, waited for; the run-time controls.
struct Inputs<'s, 'a> {
    gate: Gate,
    shared: &'s TickShared<'a>,
}

impl Stage<LiveError> for Inputs<'_, '_> {
    fn before_tick(&mut self, tick: u64, rig: &mut Rig) -> Result<(), LiveError> {
        let shared = self.shared;
        let counters = shared.counters;
        let period_ns = rig.period_ns();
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
            take(command, &mut self.gate);
        }
        if let Some((lockstep, due)) = gated {
            let deadline = std::time::Instant::now() + lockstep.timeout;
            while let Some(missing) = self.gate.missing(due, lockstep) {
                let left = deadline.saturating_duration_since(std::time::Instant::now());
                match shared.commands.recv_timeout(left) {
                    Ok(command) => take(command, &mut self.gate),
                    Err(_) if shared.stop.load(Ordering::Relaxed) => break,
                    Err(_) => {
                        return Err(LiveError::ControllerSilent {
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
        Ok(())
    }
}

/// After each tick: its sample into the pool for the publisher, which it wakes; the overruns
/// and dropped samples counted where the diagnostics read them.
struct Publishing<'p, 's, 'a> {
    pool: &'p mut TickSide,
    shared: &'s TickShared<'a>,
    overruns: u64,
    dropped: u64,
}

impl Stage<LiveError> for Publishing<'_, '_, '_> {
    fn after_tick(&mut self, tick: u64, rig: &Rig, timing: &Timing) -> Result<(), LiveError> {
        let counters = self.shared.counters;
        if timing.overrun {
            self.overruns += 1;
            counters.overruns.store(self.overruns, Ordering::Relaxed);
        }
        let late_us = timing.late.as_secs_f64() * 1e6;
        if self
            .pool
            .send(rig.stamp_ns(tick), late_us, timing.deadline, rig.sample())
        {
            if let Some(publisher) = self.shared.publisher {
                publisher.unpark();
            }
        } else {
            self.dropped += 1;
            counters.dropped.store(self.dropped, Ordering::Relaxed);
        }
        Ok(())
    }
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

/// What a tick borrows beside the rig, owned by a test ([`TickShared`] is all references).
#[cfg(test)]
struct Owned {
    controls: RuntimeControls,
    counters: Counters,
    loop_latency: Histogram,
    stop: AtomicBool,
}

#[cfg(test)]
impl Owned {
    /// Actuator gains on or off; the loop latency over 4000 ticks.
    fn new(gains_on: bool) -> Owned {
        Owned {
            controls: RuntimeControls::new(gains_on),
            counters: Counters::default(),
            loop_latency: Histogram::new(4001),
            stop: AtomicBool::new(false),
        }
    }

    /// No publisher thread to wake.
    fn shared<'a>(
        &'a self,
        commands: &'a Receiver<Command>,
        lockstep: Option<&'a Lockstep>,
    ) -> TickShared<'a> {
        TickShared {
            commands,
            publisher: None,
            controls: &self.controls,
            counters: &self.counters,
            loop_latency: &self.loop_latency,
            stop: &self.stop,
            lockstep,
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::mpsc::{sync_channel, SyncSender};
    use std::time::Instant;

    use super::*;
    use crate::config::builtin;
    use crate::engine::EngineKind;
    use crate::engine::Sample;
    use crate::rig::clock::VirtualClock;
    use crate::ros::live::pool::{pool, Next, PublisherSide};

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
        let (mut tick_side, mut samples) = pool(ticks as usize, &Sample::new(rig.mounts()));
        let owned = Owned::new(!gain_off);
        let shared = owned.shared(&commands, None);
        let mut clock = Scripted { script, to_tick };
        let period = Duration::from_micros(250);
        let report = run_ticks(
            &mut rig,
            &mut clock,
            period,
            Some(ticks),
            &mut tick_side,
            &shared,
        )
        .unwrap();
        assert_eq!(
            (report.ticks, report.dropped, report.overruns),
            (ticks, 0, 0)
        );
        drop(tick_side);
        let mut values = Vec::new();
        while let Next::Sample((stamp, _, _, sample)) = samples.next() {
            assert_eq!(
                stamp,
                values.len() as u64 * 250_000,
                "stamped with its tick"
            );
            values.push(sample.mounts[1][2]);
        }
        assert_eq!(values.len() as u64, ticks);
        (values, owned.counters)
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
    ) -> (Result<TickReport, LiveError>, Vec<f64>, Histogram) {
        let config = builtin("b0").unwrap().unwrap();
        let mut rig = Rig::builder(&config)
            .engine(EngineKind::Linear, None)
            .start_ns(0)
            .build()
            .unwrap();
        let (to_tick, commands) = sync_channel(64);
        let (mut tick_side, samples) = pool(ticks as usize, &Sample::new(rig.mounts()));
        let controller = std::thread::spawn(move || answer(samples, to_tick, delay, answers));
        let owned = Owned::new(true);
        let lockstep = Lockstep {
            actuators: vec![(1, "mount_2".into())],
            delay,
            timeout: Duration::from_millis(300),
        };
        let shared = owned.shared(&commands, Some(&lockstep));
        let period = Duration::from_micros(250);
        let result = run_ticks(
            &mut rig,
            &mut VirtualClock,
            period,
            Some(ticks),
            &mut tick_side,
            &shared,
        );
        drop(tick_side);
        (result, controller.join().unwrap(), owned.loop_latency)
    }

    /// The controller of [`lockstep_run`]: each sample's mount_2 force.z, answered `answers` times.
    fn answer(
        mut samples: PublisherSide,
        to_tick: SyncSender<Command>,
        delay: u64,
        answers: usize,
    ) -> Vec<f64> {
        let mut seen = Vec::new();
        loop {
            match samples.next() {
                Next::Sample((stamp, _, _, sample)) => {
                    let y = sample.mounts[1][2];
                    seen.push(y);
                    if seen.len() <= answers {
                        let u = -0.05 * (y - seen[0]);
                        let _ = to_tick.send(actuator(stamp / 250_000 + delay, u));
                    }
                }
                Next::Empty => std::thread::yield_now(),
                Next::Ended => return seen,
            }
        }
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

/// The tick thread must not allocate: [`run_ticks`] — the clock, commands from the inputs, the
/// lock-step gate, the rig's tick and the pool to the publisher — allocates nothing per tick, on
/// either engine. Counted with a global allocator that tallies this thread's allocations (the
/// engines alone: tests/no_allocation.rs).
#[cfg(test)]
mod no_allocation {
    use std::sync::mpsc::{sync_channel, SyncSender};
    use std::time::Instant;

    use super::*;
    use crate::config::builtin;
    use crate::engine::{EngineKind, Sample};
    use crate::ros::live::pool::pool;

    #[global_allocator]
    static GLOBAL: mountsim_testkit::CountingAllocator = mountsim_testkit::CountingAllocator;
    use mountsim_testkit::allocations as thread_allocations;

    /// As the input thread would: each tick, an answer for a later tick from mount_2's controller
    /// (it keeps the lock-step gate open) and, now and then, an excitation input.
    struct Answering {
        to_tick: SyncSender<Command>,
        delay: u64,
    }

    impl Clock for Answering {
        fn wait_for(&mut self, tick: u64) -> (Instant, Duration) {
            let stamp = |k: u64| k * 250_000;
            let answer = Command {
                target: Target::Actuator(1),
                stamp_ns: stamp(tick + self.delay - 1),
                wrench: [0.0, 0.0, (tick % 7) as f64, 0.0, 0.0, 0.0],
            };
            self.to_tick.send(answer).unwrap();
            if tick.is_multiple_of(100) {
                let torque = Command {
                    target: Target::Excitation(0),
                    stamp_ns: stamp(tick + 40),
                    wrench: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
                };
                self.to_tick.send(torque).unwrap();
            }
            (Instant::now(), Duration::ZERO)
        }
    }

    /// Allocations on this thread while [`run_ticks`] steps `ticks` ticks.
    fn allocations(engine: EngineKind, ticks: u64, lockstep: bool) -> u64 {
        let config = builtin("b0h").unwrap().unwrap();
        let mut rig = Rig::builder(&config)
            .engine(engine, Some(8))
            .external_excitations(1)
            .start_ns(0)
            .build()
            .unwrap();
        // A pool smaller than the run: the publisher (this test) never takes a sample, so most
        // ticks find it exhausted and drop theirs, as a stalled publisher would make them.
        let (mut tick_side, _publisher) = pool(64, &Sample::new(rig.mounts()));
        let (to_tick, commands) = sync_channel(256);
        let owned = Owned::new(true);
        let gate = Lockstep {
            actuators: vec![(1, "mount_2".into())],
            delay: 2,
            timeout: Duration::from_secs(5),
        };
        let shared = owned.shared(&commands, lockstep.then_some(&gate));
        let mut clock = Answering { to_tick, delay: 2 };
        let period = Duration::from_micros(250);
        let before = thread_allocations();
        let report = run_ticks(
            &mut rig,
            &mut clock,
            period,
            Some(ticks),
            &mut tick_side,
            &shared,
        )
        .unwrap();
        let counted = thread_allocations() - before;
        assert_eq!(report.ticks, ticks);
        assert!(report.dropped > 0, "the exhausted pool was exercised");
        assert_eq!(owned.counters.rejected.load(Ordering::Relaxed), 0);
        counted
    }

    #[test]
    fn the_tick_loop_allocates_nothing_per_tick() {
        for engine in [EngineKind::Linear, EngineKind::Rapier] {
            for lockstep in [false, true] {
                // What run_ticks allocates once (its histogram, the gate's table) is the same for
                // any length: a run 4 000 ticks longer must allocate exactly as often.
                let short = allocations(engine, 200, lockstep);
                let long = allocations(engine, 4200, lockstep);
                assert_eq!(
                    long,
                    short,
                    "{engine:?}, lock-step {lockstep}: {} allocations over 4 000 more ticks",
                    long as i64 - short as i64
                );
            }
        }
    }
}
