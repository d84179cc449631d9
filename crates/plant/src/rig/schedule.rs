//! Commands that name their tick: a value is held from the tick its stamp names until a newer one
//! replaces it or it goes stale. The one scheduling rule every clock shares (offline, live,
//! lock-step).

use std::collections::VecDeque;

use crate::excitation::Wrench;

/// What a command drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// The `i`-th external excitation input (summed with the configured excitation).
    Excitation(usize),
    /// Mount `i`'s actuator.
    Actuator(usize),
}

/// A wrench for a target, stamped with the time (ns) it is meant for: at or before the tick it
/// arrives, it applies on arrival; ahead of it (within the horizon), at the tick of its stamp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    pub target: Target,
    pub stamp_ns: u64,
    /// Force (N) then torque (N·m), base axes; an actuator's at its mount.
    pub wrench: Wrench,
}

/// What became of a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheduled {
    /// It applies from the next tick stepped.
    Now,
    /// It waits for the tick its stamp names.
    Ahead,
}

/// Why a command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    #[error("a non-finite component (NaN or infinity)")]
    NonFinite,
    #[error("a component beyond the input limit")]
    BeyondLimit,
    #[error("a target the rig does not have")]
    UnknownTarget,
    #[error("a full schedule (too many commands waiting for their tick)")]
    ScheduleFull,
}

impl Command {
    /// Whether the wrench may be applied: finite, every component within ±`limit`.
    pub fn check(&self, limit: f64) -> Result<(), Refusal> {
        if self.wrench.iter().any(|v| !v.is_finite()) {
            Err(Refusal::NonFinite)
        } else if self.wrench.iter().any(|v| v.abs() > limit) {
            Err(Refusal::BeyondLimit)
        } else {
            Ok(())
        }
    }
}

/// Commands waiting for their tick, per slot: at most this many.
const PENDING: usize = 4096;

/// One input as the tick holds it. Not `Clone`: a clone of the queue would lose its capacity and
/// then allocate on the tick thread.
#[derive(Debug)]
pub struct Held {
    /// The value in force, and the tick it took effect (for the stale timeout).
    pub wrench: Wrench,
    pub since: u64,
    pub live: bool,
    /// Messages stamped ahead of the tick, in arrival order, each applied at its stamp's tick.
    pending: VecDeque<(u64, Wrench)>,
}

impl Default for Held {
    fn default() -> Held {
        Held::new()
    }
}

impl Held {
    pub fn new() -> Held {
        Held {
            wrench: [0.0; 6],
            since: 0,
            live: false,
            pending: VecDeque::with_capacity(PENDING),
        }
    }

    /// Takes a message at tick `tick` whose stamp is `now_ns`: stamped at or before it (or beyond
    /// the horizon: another clock), it applies now; otherwise it waits for its tick. A full queue
    /// refuses it (it is dropped).
    pub fn take(
        &mut self,
        command: &Command,
        tick: u64,
        now_ns: u64,
        horizon_ns: u64,
    ) -> Result<Scheduled, Refusal> {
        if command.stamp_ns <= now_ns || command.stamp_ns - now_ns > horizon_ns {
            self.apply(command.wrench, tick);
            Ok(Scheduled::Now)
        } else if self.pending.len() < self.pending.capacity() {
            // Within capacity: VecDeque does not reallocate, so the tick never allocates here.
            self.pending.push_back((command.stamp_ns, command.wrench));
            Ok(Scheduled::Ahead)
        } else {
            Err(Refusal::ScheduleFull)
        }
    }

    /// Applies the messages whose tick has come, then releases a stale value. Returns the value
    /// in force, if any.
    pub fn advance(&mut self, tick: u64, now_ns: u64, stale_ticks: u64) -> Option<&Wrench> {
        while let Some(&(stamp, wrench)) = self.pending.front() {
            if stamp > now_ns {
                break;
            }
            self.pending.pop_front();
            self.apply(wrench, tick);
        }
        if self.live && tick - self.since > stale_ticks {
            self.live = false;
        }
        self.live.then_some(&self.wrench)
    }

    fn apply(&mut self, wrench: Wrench, tick: u64) {
        (self.wrench, self.since, self.live) = (wrench, tick, true);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(stamp_ns: u64, value: f64) -> Command {
        Command {
            target: Target::Actuator(0),
            stamp_ns,
            wrench: [value, 0.0, 0.0, 0.0, 0.0, 0.0],
        }
    }

    #[test]
    fn inputs_apply_at_once_or_at_their_stamps_tick() {
        let period = 250_000;
        let mut held = Held::new();
        let at = |tick: u64| 1_000_000_000 + tick * period;
        // Stamped in the past: applies at this tick.
        assert!(held
            .take(&input(at(3), 1.0), 5, at(5), 1_000_000_000)
            .is_ok());
        assert_eq!(
            held.advance(5, at(5), 100),
            Some(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        );
        // Stamped for tick 8 and tick 9: nothing changes before.
        assert!(held
            .take(&input(at(8), 2.0), 6, at(6), 1_000_000_000)
            .is_ok());
        assert!(held
            .take(&input(at(9) - 1, 3.0), 6, at(6), 1_000_000_000)
            .is_ok());
        assert_eq!(held.advance(7, at(7), 100).unwrap()[0], 1.0);
        assert_eq!(held.advance(8, at(8), 100).unwrap()[0], 2.0);
        assert_eq!(held.advance(9, at(9), 100).unwrap()[0], 3.0);
        // A stamp from another clock (far ahead) does not wait forever.
        assert!(held
            .take(&input(u64::MAX / 2, 4.0), 10, at(10), 1_000_000_000)
            .is_ok());
        assert_eq!(held.advance(10, at(10), 100).unwrap()[0], 4.0);
        // Stale after the timeout.
        assert_eq!(held.advance(111, at(111), 100), None);
    }

    #[test]
    fn a_full_queue_drops_without_growing() {
        let mut held = Held::new();
        let capacity = held.pending.capacity();
        for i in 0..capacity as u64 {
            assert!(held.take(&input(10 + i, 0.0), 0, 0, u64::MAX).is_ok());
        }
        assert_eq!(
            held.take(&input(1_000_000, 0.0), 0, 0, u64::MAX),
            Err(Refusal::ScheduleFull)
        );
        assert_eq!(held.pending.capacity(), capacity);
    }
}
