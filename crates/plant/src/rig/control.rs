//! Controllers in the loop: a controller sees each tick's published sample and answers with
//! actuator commands, delivered to the rig after a transport delay of whole ticks.

use super::schedule::Command;
use super::{Rig, Scheduled};
use crate::engine::Sample;

/// An active controller, as a subscriber of the node would run it.
pub trait Controller {
    /// Sees the sample of the tick stamped `stamp_ns` (what `/mount/force` and the other topics
    /// carry) and pushes the commands it answers with, each stamped with the time it is meant
    /// for: a stamp at or before the tick it arrives applies on arrival, one ahead waits for its
    /// tick (the live node's rule). Called once per tick, in order.
    fn on_sample(&mut self, stamp_ns: u64, sample: &Sample, commands: &mut Commands);
}

/// The commands a controller answers one sample with: a preallocated list (no allocation per
/// tick up to [`Commands::CAPACITY`]; beyond it the extra commands are refused and counted).
#[derive(Debug)]
pub struct Commands {
    list: Vec<Command>,
    overflow: u64,
}

impl Commands {
    pub const CAPACITY: usize = 64;

    pub fn new() -> Commands {
        Commands {
            list: Vec::with_capacity(Commands::CAPACITY),
            overflow: 0,
        }
    }

    /// Sends a command.
    pub fn push(&mut self, command: Command) {
        if self.list.len() < Commands::CAPACITY {
            self.list.push(command);
        } else {
            self.overflow += 1;
        }
    }

    /// Takes the commands out (for a transport: DDS in a live loop), leaving the list empty.
    pub fn drain(&mut self) -> impl Iterator<Item = Command> + '_ {
        self.overflow = 0;
        self.list.drain(..)
    }
}

impl Default for Commands {
    fn default() -> Commands {
        Commands::new()
    }
}

/// What a closed loop counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct LoopCounts {
    /// Commands that applied on arrival.
    pub applied_on_arrival: u64,
    /// Commands that waited for the tick their stamp names.
    pub applied_at_stamp: u64,
    /// Commands refused (non-finite, beyond the limit, no such actuator, schedule full, or more
    /// than [`Commands::CAPACITY`] in one tick).
    pub refused: u64,
}

/// A controller in the loop of a rig, `delay` ticks away: what it answers after tick k reaches the
/// rig just before tick k + delay (1: the next tick, the best a live loop does).
pub struct ClosedLoop<'c> {
    controller: &'c mut dyn Controller,
    /// In flight: slot `k % delay` holds what was answered after tick k, due before k + delay.
    in_flight: Vec<Commands>,
    pub counts: LoopCounts,
}

/// The longest transport delay a closed loop models, s (at the run's rate, in ticks): as long as
/// the live node's default schedule horizon, and each tick of delay holds a slot of commands in
/// flight (about 4 KB), allocated before the run (a delay of 10⁹ ticks asked 32 GB and aborted).
pub const MAX_DELAY_S: f64 = 1.0;

/// The most ticks of transport delay at `rate_hz`: [`MAX_DELAY_S`] of them, at least 1.
pub fn max_delay_ticks(rate_hz: f64) -> u32 {
    let ticks = (rate_hz * MAX_DELAY_S).floor();
    if ticks.is_finite() && ticks >= 1.0 {
        ticks.min(f64::from(u32::MAX)) as u32
    } else {
        1
    }
}

/// A transport delay a closed loop cannot model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DelayError {
    #[error(
        "the transport delay must be at least 1 tick: an answer to a tick's sample cannot act in \
         that tick"
    )]
    Zero,
    #[error(
        "the transport delay must be at most {max} ticks ({MAX_DELAY_S} s at the run's rate), \
         got {delay}"
    )]
    TooLong { delay: u32, max: u32 },
}

impl<'c> ClosedLoop<'c> {
    /// `delay` ticks of transport, from 1 to [`max_delay_ticks`] of `rate_hz`.
    pub fn new(
        controller: &'c mut dyn Controller,
        delay: u32,
        rate_hz: f64,
    ) -> Result<ClosedLoop<'c>, DelayError> {
        let max = max_delay_ticks(rate_hz);
        if delay == 0 {
            return Err(DelayError::Zero);
        }
        if delay > max {
            return Err(DelayError::TooLong { delay, max });
        }
        Ok(ClosedLoop {
            controller,
            in_flight: (0..delay).map(|_| Commands::new()).collect(),
            counts: LoopCounts::default(),
        })
    }

    /// Hands the rig what is due before its next tick.
    pub fn deliver(&mut self, rig: &mut Rig) {
        let slot = (rig.tick() % self.in_flight.len() as u64) as usize;
        let due = &mut self.in_flight[slot];
        for command in &due.list {
            match rig.command(command) {
                Ok(Scheduled::Now) => self.counts.applied_on_arrival += 1,
                Ok(Scheduled::Ahead) => self.counts.applied_at_stamp += 1,
                Err(_) => self.counts.refused += 1,
            }
        }
        self.counts.refused += due.overflow;
        due.list.clear();
        due.overflow = 0;
    }

    /// Shows the controller the sample of the tick just stepped (`tick`).
    pub fn observe(&mut self, rig: &Rig, tick: u64) {
        let slot = (tick % self.in_flight.len() as u64) as usize;
        let stamp = rig.stamp_ns(tick);
        self.controller
            .on_sample(stamp, rig.sample(), &mut self.in_flight[slot]);
    }
}
