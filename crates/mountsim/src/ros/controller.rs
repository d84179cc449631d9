//! A [`Controller`] run live: the same trait the offline loop drives, fed from a running node's
//! `/mount/force` over DDS, its commands published on `/mount/<name>/actuator`. Write a controller
//! once, run it in-process (`OfflineRun::run_controlled`) or against the node with [`run_live`].

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use futures::StreamExt;
use ros2_client::NodeOptions;

use super::node::{
    create_node, dds, next_within, wrench_publisher, wrench_subscription, LiveError,
    WrenchPublisher,
};
use crate::engine::Sample;
use crate::msg::topic::{self, MOUNT_FORCE};
use crate::msg::WrenchStamped;
use crate::rig::control::{Commands, Controller};
use crate::rig::schedule::Target;

/// Where a live controller runs.
#[derive(Debug, Clone)]
pub struct LiveControllerOptions {
    pub domain_id: u16,
    pub namespace: String,
    pub node_name: String,
    /// The node's mounts in order (its configuration's), so a sample's `mounts[i]` is mount i.
    pub mounts: Vec<String>,
    /// Give up when no sample arrived for this long.
    pub silence: Duration,
}

/// What a live controller did.
#[derive(Debug, Clone, Copy, Default)]
pub struct LiveControllerReport {
    pub samples: u64,
    pub commands: u64,
    /// Commands DDS did not take, or for an actuator the node does not have.
    pub unsent: u64,
}

/// Feeds `controller` each tick's sample of the node's mounts as it arrives (a tick is complete
/// when its last mount's message came, or the next tick's began), publishes its commands, until
/// `keep_going(stamp)` is false, `stop` is set or the node falls silent.
pub fn run_live(
    controller: &mut dyn Controller,
    options: &LiveControllerOptions,
    mut keep_going: impl FnMut(u64) -> bool,
    stop: &AtomicBool,
) -> Result<LiveControllerReport, LiveError> {
    let (mut node, _) = create_node(
        options.domain_id,
        &options.namespace,
        &options.node_name,
        NodeOptions::new().enable_rosout(false),
    )?;
    let forces = wrench_subscription(&mut node, &options.namespace, MOUNT_FORCE)?;
    let actuators: Vec<WrenchPublisher> = options
        .mounts
        .iter()
        .map(|m| {
            wrench_publisher(
                &mut node,
                &options.namespace,
                &topic::actuator(m),
                crate::ros::node::repair_depth(crate::ros::node::UNKNOWN_RATE),
            )
        })
        .collect::<Result<_, _>>()?;
    let spinner = node.spinner().map_err(dds)?;
    std::thread::spawn(move || {
        let _ = smol::block_on(spinner.spin());
    });
    let last = options.mounts.len().saturating_sub(1);
    let mut sample = Sample::new(options.mounts.len());
    let mut pending: Option<u64> = None;
    let mut commands = Commands::new();
    let mut report = LiveControllerReport::default();
    let mut heard = Instant::now();
    let mut arrivals = forces.async_stream().boxed().fuse();
    smol::block_on(async {
        let mut flush = |stamp: u64, sample: &Sample, report: &mut LiveControllerReport| {
            controller.on_sample(stamp, sample, &mut commands);
            report.samples += 1;
            for c in commands.drain() {
                let to = match c.target {
                    Target::Actuator(i) => actuators.get(i).zip(options.mounts.get(i)),
                    Target::Excitation(_) => None,
                };
                let sent = to.is_some_and(|(p, mount)| {
                    WrenchStamped::new(c.stamp_ns, mount.clone(), c.wrench)
                        .is_ok_and(|message| p.publish(message).is_ok())
                });
                if sent {
                    report.commands += 1;
                } else {
                    report.unsent += 1;
                }
            }
        };
        while !stop.load(Ordering::Relaxed) {
            let next = next_within(&mut arrivals, Duration::from_millis(100)).await;
            let Some(Ok((msg, _))) = next else {
                if heard.elapsed() > options.silence {
                    return Err(LiveError::NodeSilent {
                        topic: MOUNT_FORCE,
                        seconds: options.silence.as_secs_f64(),
                        domain: options.domain_id,
                    });
                }
                continue;
            };
            heard = Instant::now();
            let Some(i) = options.mounts.iter().position(|m| *m == msg.frame_id) else {
                continue;
            };
            let stamp = msg.stamp_ns();
            if let Some(previous) = pending.filter(|p| *p != stamp) {
                flush(previous, &sample, &mut report);
                pending = None;
            }
            if !keep_going(stamp) {
                return Ok(());
            }
            sample.mounts[i] = msg.wrench;
            pending = Some(stamp);
            if i == last {
                flush(stamp, &sample, &mut report);
                pending = None;
            }
        }
        Ok(())
    })?;
    Ok(report)
}
