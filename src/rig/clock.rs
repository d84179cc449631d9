//! When the next tick is stepped: the wall clock for live runs, a virtual one offline and in tests.

use std::time::{Duration, Instant};

/// Waits for each tick's deadline and says how late it woke.
pub trait Clock {
    /// Waits until tick `tick` is due; returns its deadline and how late the caller woke.
    fn wait_for(&mut self, tick: u64) -> (Instant, Duration);
}

/// Ticks on absolute deadlines of the monotonic clock: `start + tick × period` (no drift).
#[derive(Debug, Clone)]
pub struct WallClock {
    start: Instant,
    /// Wall time between ticks, ns (the tick period over the real-time factor).
    period_ns: f64,
}

impl WallClock {
    /// Tick 0 is due now; then one every `period_ns` of wall time.
    pub fn starting_now(period_ns: f64) -> WallClock {
        WallClock {
            start: Instant::now(),
            period_ns,
        }
    }

    pub fn start(&self) -> Instant {
        self.start
    }
}

impl Clock for WallClock {
    fn wait_for(&mut self, tick: u64) -> (Instant, Duration) {
        let deadline = self.start + Duration::from_nanos((self.period_ns * tick as f64) as u64);
        let now = Instant::now();
        if now < deadline {
            std::thread::sleep(deadline - now);
        }
        (deadline, Instant::now().saturating_duration_since(deadline))
    }
}

/// Every tick is due at once and never late: as fast as the work goes, deterministic.
#[derive(Debug, Clone, Copy, Default)]
pub struct VirtualClock;

impl Clock for VirtualClock {
    fn wait_for(&mut self, _tick: u64) -> (Instant, Duration) {
        (Instant::now(), Duration::ZERO)
    }
}
