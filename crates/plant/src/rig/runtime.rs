//! One loop for every way the rig is stepped: offline on a virtual clock as fast as it goes, in
//! lock-step with controllers, and live on the wall clock. What differs between them is the
//! [`Clock`], and the [`Stage`]s around each tick: where commands come from before it (a
//! controller in the loop, DDS inputs, the lock-step gate) and where its sample goes after (a
//! recorder, the publisher, the controller again). The loop itself allocates nothing per tick.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::clock::Clock;
use super::Rig;
use crate::engine::EngineError;
use crate::histogram::{Histogram, LATENESS_EXACT_US};

/// When a tick ran.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    /// The tick's deadline on its clock.
    pub deadline: Instant,
    /// How late the loop woke for it.
    pub late: Duration,
    /// Woken later than one wall period ([`Runtime::overrun_after`]).
    pub overrun: bool,
}

/// A part of the loop around each tick: a source of commands (before it), a sink of samples
/// (after it), or both (a controller in the loop). An error from either ends the run.
pub trait Stage<E> {
    /// Applies to `rig` what is due before tick `tick` (it may wait for it: lock-step).
    fn before_tick(&mut self, tick: u64, rig: &mut Rig) -> Result<(), E> {
        let _ = (tick, rig);
        Ok(())
    }

    /// Takes the tick just stepped: its values are `rig.sample()`, its stamp `rig.stamp_ns(tick)`.
    fn after_tick(&mut self, tick: u64, rig: &Rig, timing: &Timing) -> Result<(), E> {
        let _ = (tick, rig, timing);
        Ok(())
    }
}

/// How a run went.
#[derive(Debug, Clone, Default)]
pub struct RuntimeReport {
    /// The rig's tick counter at the end: ticks stepped, those before the run included.
    pub ticks: u64,
    /// The run ended on the stop request, before its last tick.
    pub stopped: bool,
    /// Wake-up lateness against each deadline, µs (NaN without a tick).
    pub lateness_p50_us: f64,
    pub lateness_p99_us: f64,
    pub lateness_p999_us: f64,
    pub lateness_max_us: f64,
    /// Ticks woken later than one wall period.
    pub overruns: u64,
    /// How often the clock moved its schedule on after a stall, and by how much in all.
    pub slips: u64,
    pub slipped: Duration,
}

/// Steps a rig on a clock, tick after tick, until a given tick or a stop request, its stages
/// around each tick (in order, before and after).
pub struct Runtime<'a> {
    clock: &'a mut dyn Clock,
    stop: &'a AtomicBool,
    until: Option<u64>,
    overrun_after: Duration,
}

impl<'a> Runtime<'a> {
    /// Runs until `stop` is set.
    pub fn new(clock: &'a mut dyn Clock, stop: &'a AtomicBool) -> Runtime<'a> {
        Runtime {
            clock,
            stop,
            until: None,
            overrun_after: Duration::MAX,
        }
    }

    /// Ends before tick `tick` (the rig's counter: a rig that has stepped k ticks runs
    /// `tick − k` more); `None` runs until stopped.
    pub fn until_tick(mut self, tick: Option<u64>) -> Self {
        self.until = tick;
        self
    }

    /// A wake-up later than `period` (the wall time between ticks) is an overrun.
    pub fn overrun_after(mut self, period: Duration) -> Self {
        self.overrun_after = period;
        self
    }

    /// Steps `rig` until the end; the first error of the engine or a stage ends it.
    pub fn run<E: From<EngineError>>(
        self,
        rig: &mut Rig,
        stages: &mut [&mut dyn Stage<E>],
    ) -> Result<RuntimeReport, E> {
        let lateness = Histogram::new(LATENESS_EXACT_US);
        // A clock without wall time is never late: nothing to count per tick.
        let timed = self.clock.keeps_wall_time();
        let mut overruns = 0;
        let first = rig.tick();
        let mut tick = first;
        let mut stopped = false;
        while self.until.is_none_or(|end| tick < end) {
            if self.stop.load(Ordering::Relaxed) {
                stopped = true;
                break;
            }
            let (deadline, late) = self.clock.wait_for(tick);
            let overrun = timed && late > self.overrun_after;
            if timed {
                lateness.add(late.as_secs_f64() * 1e6);
                overruns += u64::from(overrun);
            }
            for stage in stages.iter_mut() {
                stage.before_tick(tick, rig)?;
            }
            rig.step()?;
            let timing = Timing {
                deadline,
                late,
                overrun,
            };
            for stage in stages.iter_mut() {
                stage.after_tick(tick, rig, &timing)?;
            }
            tick += 1;
        }
        let (slips, slipped) = self.clock.slipped();
        let untimed = |measured: f64| match (timed, tick > first) {
            (true, _) => measured,
            (false, true) => 0.0,
            (false, false) => f64::NAN,
        };
        Ok(RuntimeReport {
            ticks: tick,
            stopped,
            lateness_p50_us: untimed(lateness.percentile(0.5)),
            lateness_p99_us: untimed(lateness.percentile(0.99)),
            lateness_p999_us: untimed(lateness.percentile(0.999)),
            lateness_max_us: untimed(lateness.max()),
            overruns,
            slips,
            slipped,
        })
    }
}

/// A controller in the loop: its answers delivered before a tick, each sample shown to it after.
impl<E> Stage<E> for super::control::ClosedLoop<'_> {
    fn before_tick(&mut self, _tick: u64, rig: &mut Rig) -> Result<(), E> {
        self.deliver(rig);
        Ok(())
    }

    fn after_tick(&mut self, tick: u64, rig: &Rig, _timing: &Timing) -> Result<(), E> {
        self.observe(rig, tick);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::EngineKind;
    use crate::rig::clock::VirtualClock;
    use crate::rig::control::{ClosedLoop, Commands, Controller};
    use crate::rig::schedule::{Command, Target};
    use mountsim_model::config::builtin;

    /// Counts what it is shown; stops the run (with an error) at `fail_at`.
    struct Counter {
        seen: Vec<u64>,
        fail_at: Option<u64>,
    }

    impl Stage<EngineError> for Counter {
        fn after_tick(&mut self, tick: u64, _rig: &Rig, t: &Timing) -> Result<(), EngineError> {
            assert!(
                !t.overrun && t.late == Duration::ZERO,
                "a virtual clock is never late"
            );
            if self.fail_at == Some(tick) {
                return Err(EngineError::NoCoordinates);
            }
            self.seen.push(tick);
            Ok(())
        }
    }

    /// Pushes mount_2's actuator up by 1 N for every tick it has seen.
    struct Push;

    impl Controller for Push {
        fn on_sample(
            &mut self,
            stamp_ns: u64,
            _sample: &crate::engine::Sample,
            out: &mut Commands,
        ) {
            out.push(Command {
                target: Target::Actuator(1),
                stamp_ns,
                wrench: [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
            });
        }
    }

    fn rig() -> Rig {
        let config = builtin("b0").unwrap().unwrap();
        Rig::builder(&config)
            .engine(EngineKind::Linear, None)
            .build()
            .unwrap()
    }

    #[test]
    fn it_runs_to_its_tick_resumes_and_stops_on_request_or_error() {
        let stop = AtomicBool::new(false);
        let mut rig = rig();
        let mut counter = Counter {
            seen: Vec::new(),
            fail_at: None,
        };
        let report = Runtime::new(&mut VirtualClock, &stop)
            .until_tick(Some(10))
            .run::<EngineError>(&mut rig, &mut [&mut counter])
            .unwrap();
        assert_eq!(
            (report.ticks, report.stopped, report.overruns),
            (10, false, 0)
        );
        assert_eq!(report.lateness_max_us, 0.0);
        // The same rig goes on from its tick.
        let report = Runtime::new(&mut VirtualClock, &stop)
            .until_tick(Some(15))
            .run::<EngineError>(&mut rig, &mut [&mut counter])
            .unwrap();
        assert_eq!(report.ticks, 15);
        assert_eq!(counter.seen, (0..15).collect::<Vec<_>>());
        // A sink's error ends the run there.
        let mut failing = Counter {
            seen: Vec::new(),
            fail_at: Some(17),
        };
        let e = Runtime::new(&mut VirtualClock, &stop)
            .run::<EngineError>(&mut rig, &mut [&mut failing])
            .unwrap_err();
        assert_eq!(e, EngineError::NoCoordinates);
        assert_eq!(failing.seen, [15, 16]);
        // A stop request before the first tick: nothing is stepped.
        stop.store(true, Ordering::Relaxed);
        let report = Runtime::new(&mut VirtualClock, &stop)
            .run::<EngineError>(&mut rig, &mut [])
            .unwrap();
        assert!(report.stopped);
        assert_eq!(report.ticks, rig.tick());
        assert!(report.lateness_p50_us.is_nan(), "no tick, no lateness");
    }

    #[test]
    fn a_closed_loop_is_a_source_and_a_sink_of_the_same_run() {
        let stop = AtomicBool::new(false);
        let mut controller = Push;
        let mut closed = ClosedLoop::new(&mut controller, 1, 4000.0).unwrap();
        let mut rig = rig();
        let report = Runtime::new(&mut VirtualClock, &stop)
            .until_tick(Some(20))
            .run::<EngineError>(&mut rig, &mut [&mut closed])
            .unwrap();
        assert_eq!(report.ticks, 20);
        // Every tick's answer reached the next tick.
        assert_eq!(closed.counts.applied_on_arrival, 19);
    }
}
