//! ROS 2 messages as mountsim speaks them, over DDS and in bags: the types as serde structs, fields
//! in `.msg` order (CDR is positional); [`WrenchStamped`]'s own CDR codec for the bags' hot path
//! ([`cdr`]); the `ros2msg` schema text the bags carry ([`schema`]); and the topic names
//! ([`topic`]).

pub mod cdr;
pub mod schema;
pub mod topic;

use std::borrow::Cow;

use serde::{Deserialize, Serialize};

pub use cdr::CdrError;

use mountsim_plant::excitation::Wrench as WrenchArray;

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds since the epoch.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// The last stamp a `builtin_interfaces/Time` holds (its `int32 sec` ends in January 2038).
    pub const MAX: Time = Time {
        sec: i32::MAX,
        nanosec: 999_999_999,
    };

    /// The stamp of `ns` since the epoch; an error beyond [`Time::MAX`], which is not truncated
    /// into an earlier time.
    pub fn from_ns(ns: u64) -> Result<Time, CdrError> {
        let sec = i32::try_from(ns / 1_000_000_000).map_err(|_| CdrError::Stamp(ns))?;
        Ok(Time {
            sec,
            nanosec: (ns % 1_000_000_000) as u32,
        })
    }

    /// ns since the epoch (stamps before the epoch clamp to 0).
    pub fn to_ns(self) -> u64 {
        (i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)).max(0) as u64
    }
}

/// `sensor_msgs/msg/JointState`: joints' positions (rad), velocities (rad/s) and efforts, by
/// name; for a run-up recorded elsewhere, the shaft's angle or speed. Header flattened, fields in
/// `.msg` order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub stamp: Time,
    pub frame_id: String,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// `geometry_msgs/msg/WrenchStamped`, the message of every force topic, over DDS and in bags.
///
/// The header is flattened: CDR is positional, so `stamp`, `frame_id`, then the wrench's six
/// `float64` are exactly the `.msg`'s `header.stamp`, `header.frame_id`, `wrench.force`,
/// `wrench.torque`. The frame id borrows from a decoded bag payload ([`WrenchStamped::decode_cdr`])
/// or is owned (a DDS sample, `WrenchStamped<'static>`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WrenchStamped<'a> {
    pub stamp: Time,
    pub frame_id: Cow<'a, str>,
    /// Force x y z (N), torque x y z (N·m), in the axes of `frame_id`.
    pub wrench: WrenchArray,
}

impl<'a> WrenchStamped<'a> {
    /// A message stamped `stamp_ns` since the epoch; an error past [`Time::MAX`].
    pub fn new(
        stamp_ns: u64,
        frame_id: impl Into<Cow<'a, str>>,
        wrench: WrenchArray,
    ) -> Result<WrenchStamped<'a>, CdrError> {
        Ok(WrenchStamped {
            stamp: Time::from_ns(stamp_ns)?,
            frame_id: frame_id.into(),
            wrench,
        })
    }

    /// The header stamp in ns since the epoch (stamps before the epoch clamp to 0).
    pub fn stamp_ns(&self) -> u64 {
        self.stamp.to_ns()
    }

    /// The same message owning its frame id, e.g. to publish a sample read from a bag.
    pub fn into_owned(self) -> WrenchStamped<'static> {
        WrenchStamped {
            stamp: self.stamp,
            frame_id: Cow::Owned(self.frame_id.into_owned()),
            wrench: self.wrench,
        }
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus` (level: 0 OK, 1 WARN, 2 ERROR, 3 STALE).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}

/// `rosgraph_msgs/msg/Clock`: the simulation time, published on `/clock` with `--sim-time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    pub clock: Time,
}
