//! A loop-back controller for measuring the closed loop: it answers every force sample of one
//! mount with a zero actuator command carrying that sample's stamp, as fast as it can. The node
//! then measures, per command, the ticks from the sample to the tick that applies the answer
//! (`mountsim bench --realtime` reports them).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use futures::{FutureExt, StreamExt};
use ros2_client::qos::History;
use ros2_client::QosProfile;

use super::messages::WrenchStamped;
use super::node::{create_node, dds, topic_name, wrench_publisher, LiveError, WRENCH_STAMPED};
use crate::bag::MOUNT_FORCE;

/// Answers `mount`'s samples on `namespace`/mount/force for `duration` (or until `stop`);
/// returns how many commands it sent.
pub fn echo(
    domain_id: u16,
    namespace: &str,
    mount: &str,
    duration: Duration,
    stop: &AtomicBool,
) -> Result<u64, LiveError> {
    let mut node = create_node(domain_id, "mountsim_echo", false)?;
    let qos = QosProfile::subscription_default()
        .reliability_best_effort()
        .history(History::KeepLast { depth: 1000 });
    let topic = node
        .create_topic(
            &topic_name(namespace, MOUNT_FORCE)?,
            ros2_client::MessageTypeName::new(WRENCH_STAMPED.0, WRENCH_STAMPED.1),
            &qos,
        )
        .map_err(dds)?;
    let forces = node
        .create_subscription::<WrenchStamped>(&topic, None)
        .map_err(dds)?;
    let commands = wrench_publisher(&mut node, namespace, &format!("/mount/{mount}/actuator"))?;
    let spinner = node.spinner().map_err(dds)?;
    std::thread::spawn(move || {
        let _ = smol::block_on(spinner.spin());
    });
    let end = Instant::now() + duration;
    let mut sent = 0;
    let mut arrivals = forces.async_stream().boxed().fuse();
    smol::block_on(async {
        while !stop.load(Ordering::Relaxed) && Instant::now() < end {
            let next = futures::select! {
                next = arrivals.next() => next,
                _ = FutureExt::fuse(smol::Timer::after(Duration::from_millis(50))) => continue,
            };
            if let Some(Ok((msg, _))) = next {
                if msg.header.frame_id == mount {
                    let answer = WrenchStamped::new(msg.header.stamp.to_ns(), mount, &[0.0; 6]);
                    if commands.publish(answer).is_ok() {
                        sent += 1;
                    }
                }
            }
        }
    });
    Ok(sent)
}
