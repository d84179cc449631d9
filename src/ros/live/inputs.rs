//! The node's inputs: excitation and actuator WrenchStamped topics, validated on their own thread
//! as messages arrive, and held by the tick from the tick their stamp names.

use std::collections::{HashSet, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::SyncSender;
use std::time::Duration;

use futures::StreamExt;
use ros2_client::Subscription;

use super::Counters;
use crate::excitation::Wrench;
use crate::ros::messages::WrenchStamped;
use crate::ros::node::next_within;

/// Which input a message feeds.
#[derive(Debug, Clone, Copy)]
pub(super) enum Slot {
    Excitation(usize),
    Actuator(usize),
}

/// A validated input message.
#[derive(Debug, Clone, Copy)]
pub(super) struct Input {
    pub slot: Slot,
    pub stamp_ns: u64,
    pub wrench: Wrench,
}

/// A subscription, the slot it feeds and the frame ids it accepts.
pub(super) struct Source {
    pub slot: Slot,
    pub subscription: Subscription<WrenchStamped>,
    pub frames: Vec<String>,
}

/// Why an input message is refused, or `None` when it may be applied.
fn reject_reason(msg: &WrenchStamped, frames: &[String], limit: f64) -> Option<&'static str> {
    let w = msg.to_array();
    if w.iter().any(|v| !v.is_finite()) {
        Some("a non-finite component (NaN or infinity)")
    } else if w.iter().any(|v| v.abs() > limit) {
        Some("a component beyond --input-limit")
    } else if !frames.contains(&msg.header.frame_id) {
        Some("an unknown frame_id")
    } else {
        None
    }
}

/// How much of a peer's text (a frame id, a decoder's complaint) goes into one log line.
const LOGGED_CHARS: usize = 120;

/// `text` cut to `max` characters, saying how long it was.
fn clip(text: &str, max: usize) -> std::borrow::Cow<'_, str> {
    match text.char_indices().nth(max) {
        None => text.into(),
        Some((end, _)) => format!("{}… ({} bytes in all)", &text[..end], text.len()).into(),
    }
}

/// Takes messages as they arrive (woken by DDS, not polled), validates them and queues them for
/// the tick; logs each cause of rejection once. Returns when `stop` is set.
pub(super) fn forward(
    sources: &[Source],
    to_tick: &SyncSender<Input>,
    limit: f64,
    counters: &Counters,
    stop: &AtomicBool,
) {
    let mut logged = HashSet::new();
    let streams = sources.iter().map(|source| {
        source
            .subscription
            .async_stream()
            .map(move |message| (source, message))
            .boxed()
    });
    let mut arrivals = futures::stream::select_all(streams);
    smol::block_on(async {
        let mut reject = |reason: &'static str, detail: &str| {
            counters.rejected.fetch_add(1, Ordering::Relaxed);
            if logged.insert(reason) {
                eprintln!(
                    "warning: input rejected for {reason} ({}); further ones are only counted",
                    clip(detail, LOGGED_CHARS)
                );
            }
        };
        while !stop.load(Ordering::Relaxed) {
            let Some((source, arrival)) =
                next_within(&mut arrivals, Duration::from_millis(50)).await
            else {
                continue;
            };
            let msg = match arrival {
                Ok((msg, _)) => msg,
                // A struct of another shape, a truncated message, random bytes, a length lie.
                Err(e) => {
                    reject("an undecodable message", &e.to_string());
                    continue;
                }
            };
            match reject_reason(&msg, &source.frames, limit) {
                None => {
                    counters.accepted.fetch_add(1, Ordering::Relaxed);
                    let input = Input {
                        slot: source.slot,
                        stamp_ns: msg.header.stamp.to_ns(),
                        wrench: msg.to_array(),
                    };
                    if to_tick.try_send(input).is_err() {
                        counters.schedule_full.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Some(reason) => reject(reason, &format!("frame `{}`", msg.header.frame_id)),
            }
        }
    });
}

/// Commands waiting for their tick, per slot: at most this many.
const PENDING: usize = 4096;

/// One input as the tick holds it. Not `Clone`: a clone of the queue would lose its capacity and
/// then allocate on the tick thread.
#[derive(Debug)]
pub(super) struct Held {
    /// The value in force, and the tick it took effect (for the stale timeout).
    pub wrench: Wrench,
    pub since: u64,
    pub live: bool,
    /// Messages stamped ahead of the tick, in arrival order, each applied at its stamp's tick.
    pending: VecDeque<(u64, Wrench)>,
}

impl Held {
    pub(super) fn new() -> Held {
        Held {
            wrench: [0.0; 6],
            since: 0,
            live: false,
            pending: VecDeque::with_capacity(PENDING),
        }
    }

    /// Takes a message at tick `tick` whose stamp is `now_ns`: stamped at or before it (or beyond
    /// the horizon: another clock), it applies now; otherwise it waits for its tick. Returns
    /// `false` if it could not be queued (the queue is full; it is dropped).
    pub(super) fn take(&mut self, input: &Input, tick: u64, now_ns: u64, horizon_ns: u64) -> bool {
        if input.stamp_ns <= now_ns || input.stamp_ns - now_ns > horizon_ns {
            self.apply(input.wrench, tick);
            true
        } else if self.pending.len() < self.pending.capacity() {
            // Within capacity: VecDeque does not reallocate, so the tick never allocates here.
            self.pending.push_back((input.stamp_ns, input.wrench));
            true
        } else {
            false
        }
    }

    /// Applies the messages whose tick has come, then releases a stale value. Returns the value
    /// in force, if any.
    pub(super) fn advance(&mut self, tick: u64, now_ns: u64, stale_ticks: u64) -> Option<&Wrench> {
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

    fn input(stamp_ns: u64, value: f64) -> Input {
        Input {
            slot: Slot::Actuator(0),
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
        assert!(held.take(&input(at(3), 1.0), 5, at(5), 1_000_000_000));
        assert_eq!(
            held.advance(5, at(5), 100),
            Some(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        );
        // Stamped for tick 8 and tick 9: nothing changes before.
        assert!(held.take(&input(at(8), 2.0), 6, at(6), 1_000_000_000));
        assert!(held.take(&input(at(9) - 1, 3.0), 6, at(6), 1_000_000_000));
        assert_eq!(held.advance(7, at(7), 100).unwrap()[0], 1.0);
        assert_eq!(held.advance(8, at(8), 100).unwrap()[0], 2.0);
        assert_eq!(held.advance(9, at(9), 100).unwrap()[0], 3.0);
        // A stamp from another clock (far ahead) does not wait forever.
        assert!(held.take(&input(u64::MAX / 2, 4.0), 10, at(10), 1_000_000_000));
        assert_eq!(held.advance(10, at(10), 100).unwrap()[0], 4.0);
        // Stale after the timeout.
        assert_eq!(held.advance(111, at(111), 100), None);
    }

    #[test]
    fn logged_peer_text_is_clipped() {
        assert_eq!(clip("drive_unit", 120), "drive_unit");
        let long = "é".repeat(100_000);
        let clipped = clip(&long, 120);
        assert_eq!(
            clipped.chars().count(),
            120 + " (200000 bytes in all)".len() + 1
        );
        assert!(clipped.ends_with("(200000 bytes in all)"));
    }

    #[test]
    fn a_full_queue_drops_without_growing() {
        let mut held = Held::new();
        let capacity = held.pending.capacity();
        for i in 0..capacity as u64 {
            assert!(held.take(&input(10 + i, 0.0), 0, 0, u64::MAX));
        }
        assert!(!held.take(&input(1_000_000, 0.0), 0, 0, u64::MAX));
        assert_eq!(held.pending.capacity(), capacity);
    }
}
