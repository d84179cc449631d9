//! When the next tick is stepped: the wall clock for live runs, a virtual one offline and in tests.

use std::time::{Duration, Instant};

/// Waits for each tick's deadline and says how late it woke.
pub trait Clock {
    /// Waits until tick `tick` is due; returns its deadline and how late the caller woke.
    fn wait_for(&mut self, tick: u64) -> (Instant, Duration);

    /// How often, and by how much wall time in all, the schedule was moved on instead of caught
    /// up (see [`WallClock::slipping_after`]).
    fn slipped(&self) -> (u64, Duration) {
        (0, Duration::ZERO)
    }

    /// Whether ticks wait for wall time. A clock that never does is never late, and the runtime
    /// does not time its wake-ups.
    fn keeps_wall_time(&self) -> bool {
        true
    }
}

/// Ticks on absolute deadlines of the monotonic clock: `start + tick × period` (no drift), plus
/// whatever the schedule slipped.
#[derive(Debug, Clone)]
pub struct WallClock {
    start: Instant,
    /// Wall time between ticks, ns (the tick period over the real-time factor).
    period_ns: f64,
    slip_after: Option<Duration>,
    slips: u64,
    slipped: Duration,
}

impl WallClock {
    /// Tick 0 is due now; then one every `period_ns` of wall time. A late wake-up is caught up:
    /// the ticks it missed run back to back, so stamps stay on the wall clock.
    pub fn starting_now(period_ns: f64) -> WallClock {
        WallClock {
            start: Instant::now(),
            period_ns,
            slip_after: None,
            slips: 0,
            slipped: Duration::ZERO,
        }
    }

    /// A wake-up later than `late` moves the schedule on by that lateness instead of running
    /// the missed ticks back to back. For simulation time, whose stamps are not the wall clock's:
    /// a burst of ticks after a stall of the machine would reach a controller faster than its
    /// answers can come back, so every command stamped ahead for those ticks would miss them.
    pub fn slipping_after(mut self, late: Duration) -> WallClock {
        self.slip_after = Some(late);
        self
    }

    pub fn start(&self) -> Instant {
        self.start
    }
}

impl Clock for WallClock {
    fn wait_for(&mut self, tick: u64) -> (Instant, Duration) {
        let deadline =
            self.start + self.slipped + Duration::from_nanos((self.period_ns * tick as f64) as u64);
        let now = Instant::now();
        if now < deadline {
            std::thread::sleep(deadline - now);
        }
        let late = Instant::now().saturating_duration_since(deadline);
        if self.slip_after.is_some_and(|after| late > after) {
            self.slips += 1;
            self.slipped += late;
        }
        (deadline, late)
    }

    fn slipped(&self) -> (u64, Duration) {
        (self.slips, self.slipped)
    }
}

/// Readies the calling thread to sleep to deadlines: 1 µs timer slack (a sleep wakes within 1 µs
/// of its deadline, not 50), and with `rt_priority` SCHED_FIFO at that priority and the process's
/// memory locked, so no page fault waits for the disk. Returns whether both of those were
/// permitted (false without `rt_priority`).
pub fn prepare_for_deadlines(rt_priority: Option<i32>) -> bool {
    // SAFETY: prctl with PR_SET_TIMERSLACK and a value, mlockall: plain syscalls; failure only
    // means "not permitted".
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1u64);
        rt_priority.is_some_and(|priority| {
            let fifo = set_realtime(Some(priority));
            // Tried even when SCHED_FIFO was refused: locked memory helps an ordinary thread too.
            let locked = libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0;
            fifo && locked
        })
    }
}

/// Moves the calling thread to SCHED_FIFO at `priority`, or with `None` to the ordinary policy
/// (threads it starts afterwards inherit it); returns whether the change was permitted.
pub fn set_realtime(priority: Option<i32>) -> bool {
    let (policy, priority) = match priority {
        Some(p) => (libc::SCHED_FIFO, p),
        None => (libc::SCHED_OTHER, 0),
    };
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler on the calling thread with an initialised argument.
    unsafe { libc::sched_setscheduler(0, policy, &param) == 0 }
}

/// Every tick is due at once and never late: as fast as the work goes, deterministic. Each
/// deadline is the moment the tick is reached, so that stages can time what follows it (lock-step
/// measures its publishing from there).
#[derive(Debug, Clone, Copy, Default)]
pub struct VirtualClock;

impl Clock for VirtualClock {
    fn wait_for(&mut self, _tick: u64) -> (Instant, Duration) {
        (Instant::now(), Duration::ZERO)
    }

    fn keeps_wall_time(&self) -> bool {
        false
    }
}

/// As [`VirtualClock`], without reading the time at all: every deadline is the moment the clock
/// was made. For runs whose stages time nothing per tick (offline), where reading the clock
/// each tick cost a quarter of a small model's step.
#[derive(Debug, Clone, Copy)]
pub struct UntimedClock {
    start: Instant,
}

impl UntimedClock {
    pub fn new() -> UntimedClock {
        UntimedClock {
            start: Instant::now(),
        }
    }
}

impl Default for UntimedClock {
    fn default() -> Self {
        UntimedClock::new()
    }
}

impl Clock for UntimedClock {
    fn wait_for(&mut self, _tick: u64) -> (Instant, Duration) {
        (self.start, Duration::ZERO)
    }

    fn keeps_wall_time(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PERIOD: Duration = Duration::from_micros(250);

    /// Ticks 0 and 1 on schedule, then a 20 ms stall before tick 2: the deadline tick 3 gets.
    fn deadline_after_a_stall(clock: WallClock) -> (WallClock, Instant, Instant) {
        let mut clock = clock;
        let (zero, _) = clock.wait_for(0);
        clock.wait_for(1);
        std::thread::sleep(Duration::from_millis(20));
        let (_, late) = clock.wait_for(2);
        assert!(late >= Duration::from_millis(19), "{late:?}");
        let (third, _) = clock.wait_for(3);
        (clock, zero, third)
    }

    #[test]
    fn a_stall_is_caught_up_so_stamps_stay_on_the_wall_clock() {
        let (clock, zero, third) =
            deadline_after_a_stall(WallClock::starting_now(PERIOD.as_nanos() as f64));
        assert_eq!(third - zero, 3 * PERIOD);
        assert_eq!(clock.slipped(), (0, Duration::ZERO));
    }

    #[test]
    fn a_stall_longer_than_the_slip_limit_moves_the_schedule_on() {
        let clock = WallClock::starting_now(PERIOD.as_nanos() as f64)
            .slipping_after(Duration::from_millis(5));
        let (clock, zero, third) = deadline_after_a_stall(clock);
        let (slips, slipped) = clock.slipped();
        assert_eq!(slips, 1);
        assert!(slipped >= Duration::from_millis(19), "{slipped:?}");
        // Tick 3 is one period after tick 2 woke, not due at once.
        assert_eq!(third - zero, 3 * PERIOD + slipped);
    }
}
