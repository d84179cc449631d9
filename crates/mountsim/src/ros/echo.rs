//! A loop-back controller for measuring the closed loop: it answers every force sample of one
//! mount with a zero actuator command carrying that sample's stamp, as fast as it can. The node
//! then measures, per command, the ticks from the sample to the tick that applies the answer
//! (`mountsim bench --realtime` reports them).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use futures::StreamExt;
use ros2_client::NodeOptions;

use super::node::{
    create_node, dds, next_within, wrench_publisher, wrench_subscription, LiveError,
};
use crate::msg::topic::{self, MOUNT_FORCE};
use crate::msg::WrenchStamped;

/// Answers `mount`'s samples on `namespace`/mount/force for `duration` (or until `stop`), each
/// stamped `ahead` ticks after the sample it answers (0: the sample's own stamp; a lock-step node
/// waits for answers stamped for tick k + its delay); returns how many commands it sent.
pub fn echo(
    domain_id: u16,
    namespace: &str,
    mount: &str,
    ahead_ns: u64,
    duration: Duration,
    stop: &AtomicBool,
) -> Result<u64, LiveError> {
    let (mut node, _) = create_node(
        domain_id,
        "mountsim_echo",
        NodeOptions::new().enable_rosout(false),
    )?;
    let forces = wrench_subscription(&mut node, namespace, MOUNT_FORCE)?;
    let commands = wrench_publisher(&mut node, namespace, &topic::actuator(mount))?;
    let spinner = node.spinner().map_err(dds)?;
    std::thread::spawn(move || {
        let _ = smol::block_on(spinner.spin());
    });
    let end = Instant::now() + duration;
    let mut sent = 0;
    let mut arrivals = forces.async_stream().boxed().fuse();
    smol::block_on(async {
        while !stop.load(Ordering::Relaxed) && Instant::now() < end {
            let next = next_within(&mut arrivals, Duration::from_millis(50)).await;
            if let Some(Ok((msg, _))) = next {
                if msg.frame_id == mount {
                    let stamp = msg.stamp_ns() + ahead_ns;
                    let answer = WrenchStamped::new(stamp, mount.to_string(), [0.0; 6]);
                    if answer.is_ok_and(|answer| commands.publish(answer).is_ok()) {
                        sent += 1;
                    }
                }
            }
        }
    });
    Ok(sent)
}
