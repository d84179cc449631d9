//! The node's inputs: excitation and actuator WrenchStamped topics, validated on their own thread
//! as messages arrive, and held by the tick from the tick their stamp names.

use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError};
use std::time::Duration;

use futures::StreamExt;
use ros2_client::Subscription;

use super::Counters;
use crate::msg::WrenchStamped;
use crate::rig::schedule::{Command, Target};
use crate::ros::node::next_within;

/// A subscription, the input it feeds and the frame ids it accepts.
pub(super) struct Source {
    pub target: Target,
    pub subscription: Subscription<WrenchStamped<'static>>,
    pub frames: Vec<String>,
}

/// Why an input message is refused, or `None` when it may be applied.
fn reject_reason(command: &Command, frame: &str, frames: &[String], limit: f64) -> Option<String> {
    if let Err(refusal) = command.check(limit) {
        Some(refusal.to_string())
    } else if !frames.iter().any(|f| f == frame) {
        Some("an unknown frame_id".into())
    } else {
        None
    }
}

/// How much of a peer's text (a frame id, a decoder's complaint) goes into one log line.
const LOGGED_CHARS: usize = 120;

/// Takes messages as they arrive (woken by DDS, not polled), validates them and queues them for
/// the tick; logs each cause of rejection once. Returns when `stop` is set.
pub(super) fn forward(
    sources: &[Source],
    to_tick: &SyncSender<Command>,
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
        let mut reject = |reason: String, detail: &str| {
            counters.rejected.fetch_add(1, Ordering::Relaxed);
            if !logged.contains(&reason) {
                logged.insert(reason.clone());
                eprintln!(
                    "warning: input rejected for {reason} ({}); further ones are only counted",
                    mountsim_model::file::clip(detail, LOGGED_CHARS)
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
                    reject("an undecodable message".into(), &e.to_string());
                    continue;
                }
            };
            let command = Command {
                target: source.target,
                stamp_ns: msg.stamp_ns(),
                wrench: msg.wrench,
            };
            match reject_reason(&command, &msg.frame_id, &source.frames, limit) {
                None => {
                    counters.accepted.fetch_add(1, Ordering::Relaxed);
                    // Disconnected: the tick thread has ended the run; what comes after is not lost.
                    if let Err(TrySendError::Full(_)) = to_tick.try_send(command) {
                        counters.schedule_full.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Some(reason) => reject(reason, &format!("frame `{}`", msg.frame_id)),
            }
        }
    });
}
