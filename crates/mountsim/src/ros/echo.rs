//! A loop-back controller for measuring the closed loop: it answers every force sample of one
//! mount with a zero actuator command carrying that sample's stamp, as fast as it can. The node
//! then measures, per command, the ticks from the sample to the tick that applies the answer
//! (`mountsim bench --realtime` reports them).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use futures::{FutureExt, StreamExt};
use ros2_client::rcl_interfaces::{GetParametersRequest, GetParametersResponse};
use ros2_client::service::ServiceMapping;
use ros2_client::{Name, Node, NodeOptions, ParameterValue, QosProfile, ServiceTypeName};

use super::node::{
    create_node, dds, next_within, repair_depth, wrench_publisher, wrench_subscription, LiveError,
};
use crate::msg::topic::{self, MOUNT_FORCE};
use crate::msg::WrenchStamped;

/// How the loop-back knows one tick of the node it answers.
#[derive(Debug, Clone)]
pub enum NodeRate {
    /// Ask the node named so (`/ns/name`) for its `rate_hz` parameter.
    Ask(String),
    /// This rate, Hz.
    Given(f64),
}

/// How long the loop-back waits for the node's parameter service.
const ASK_TIMEOUT: Duration = Duration::from_secs(30);

/// Answers `mount`'s samples on `namespace`/mount/force for `duration` (or until `stop`), each
/// stamped `ahead_ticks` of the node's ticks after the sample it answers (0: the sample's own
/// stamp; a lock-step node waits for answers stamped for tick k + its delay); returns the node's
/// rate and how many commands it sent.
pub fn echo(
    domain_id: u16,
    namespace: &str,
    mount: &str,
    ahead_ticks: u64,
    rate: &NodeRate,
    duration: Duration,
    stop: &AtomicBool,
) -> Result<(f64, u64), LiveError> {
    let (mut node, _) = create_node(
        domain_id,
        namespace,
        "mountsim_echo",
        NodeOptions::new().enable_rosout(false),
    )?;
    let forces = wrench_subscription(&mut node, namespace, MOUNT_FORCE)?;
    // The rate given, or the client to ask for it: made before the spinner starts, so that the
    // spinner sees it match.
    let rate_or_client = match rate {
        NodeRate::Given(hz) => Ok(*hz),
        NodeRate::Ask(name) => Err((name, parameter_client(&mut node, name)?)),
    };
    let spinner = node.spinner().map_err(dds)?;
    std::thread::spawn(move || {
        let _ = smol::block_on(spinner.spin());
    });
    let rate_hz = match rate_or_client {
        Ok(hz) => hz,
        Err((name, client)) => ask_rate_hz(&node, &client, name)?,
    };
    crate::config::check_rate_hz(rate_hz)
        .map_err(|e| LiveError::NodeRate(format!("the node's rate_hz {e}")))?;
    let ahead_ns = ahead_ticks.saturating_mul((1e9 / rate_hz).round() as u64);
    // One answer a tick.
    let commands = wrench_publisher(
        &mut node,
        namespace,
        &topic::actuator(mount),
        repair_depth(rate_hz),
    )?;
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
    Ok((rate_hz, sent))
}

type ParameterClient = ros2_client::service::Client<GetParametersRequest, GetParametersResponse>;

/// A client of `node_name`'s `get_parameters` service (`/ns/name`), mapped as the node's
/// ros2-client server and rmw_fastrtps_cpp map it.
fn parameter_client(node: &mut Node, node_name: &str) -> Result<ParameterClient, LiveError> {
    let name = Name::parse(&format!(
        "{}/get_parameters",
        node_name.trim_end_matches('/')
    ))
    .map_err(|e| LiveError::NodeRate(format!("`{node_name}` is not a node name: {e:?}")))?;
    let qos =
        QosProfile::publisher_default().history(ros2_client::qos::History::KeepLast { depth: 1 });
    node.create_client(
        ServiceMapping::Enhanced,
        &name,
        &ServiceTypeName::new("rcl_interfaces", "GetParameters"),
        qos.clone(),
        qos,
    )
    .map_err(dds)
}

/// The node's `rate_hz` parameter, asked over its parameter service.
fn ask_rate_hz(node: &Node, client: &ParameterClient, node_name: &str) -> Result<f64, LiveError> {
    let silent = || {
        LiveError::NodeRate(format!(
        "{node_name} did not answer for its rate_hz parameter within {} s (is it running on this \
         domain? --rate gives the rate instead)",
        ASK_TIMEOUT.as_secs()
    ))
    };
    smol::block_on(async {
        futures::select! {
            _ = FutureExt::fuse(client.wait_for_service(node)) => {},
            _ = FutureExt::fuse(smol::Timer::after(ASK_TIMEOUT)) => return Err(silent()),
        }
        let request = GetParametersRequest {
            names: vec!["rate_hz".into()],
        };
        let response = futures::select! {
            r = FutureExt::fuse(client.async_call_service(request)) => r.map_err(|e| LiveError::NodeRate(format!("{node_name}: {e:?}")))?,
            _ = FutureExt::fuse(smol::Timer::after(ASK_TIMEOUT)) => return Err(silent()),
        };
        match response.values.into_iter().next().map(ParameterValue::from) {
            Some(ParameterValue::Integer(hz)) => Ok(hz as f64),
            Some(ParameterValue::Double(hz)) => Ok(hz),
            other => Err(LiveError::NodeRate(format!(
                "{node_name} has no numeric rate_hz parameter (it answered {other:?})"
            ))),
        }
    })
}
