//! The ROS 2 node: real-time ticks publishing virtual mount-force sensors over DDS (ros2-client on
//! RustDDS), excitation and actuator inputs, live recording.
//!
//! Threads and what they own:
//! - **tick** (the only real-time one): steps the engine against absolute deadlines, drains the input
//!   queue, hands each sample to the publisher through a pool of preallocated samples on lock-free
//!   rings (`live::pool`). It never allocates, locks a mutex, or does I/O; if the pool is exhausted
//!   the sample is dropped and counted.
//! - **publisher**: turns samples into messages, publishes them, feeds the recorder.
//! - **inputs**: woken by DDS as excitation and actuator messages arrive; validates them, queues
//!   them for the tick, which applies each at once or, stamped ahead, at its stamp's tick.
//! - **spinner**: ros2-client's graph, parameter and discovery work; [`parameters`] are what
//!   `ros2 param` sees, and the few writable ones reach the tick through atomics.
//!
//! [`node`] holds what every publisher here shares (topic names, QoS); [`replay`] republishes bags;
//! [`echo`] is the loop-back controller that lets the node measure its closed loop; [`controller`]
//! runs a [`crate::rig::control::Controller`] against a live node.

pub mod controller;
pub mod echo;
pub mod live;
pub mod node;
pub mod options;
pub mod parameters;
pub mod replay;

pub use live::LiveReport;
pub use options::{LiveOptions, LiveOptionsBuilder, LiveSetting, LockstepOptions, OptionsError};
