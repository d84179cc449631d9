//! ROS 2 message types as serde structs, fields in `.msg` order (CDR is positional).

use crate::bag::cdr::{join_stamp, split_stamp, MAX_STAMP_NS};
use serde::{Deserialize, Serialize};

use crate::excitation::Wrench as WrenchArray;

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// The stamp of `ns` since the epoch, as the bags write it ([`split_stamp`]). Beyond
    /// [`MAX_STAMP_NS`] it holds the last representable stamp: runs whose stamps would go past it
    /// are refused before they start (see `run_live`), so a published stamp never does.
    pub fn from_ns(ns: u64) -> Time {
        let (sec, nanosec) = split_stamp(ns.min(MAX_STAMP_NS)).unwrap_or((i32::MAX, 999_999_999));
        Time { sec, nanosec }
    }

    pub fn to_ns(self) -> u64 {
        join_stamp(self.sec, self.nanosec)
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
pub struct Wrench {
    pub force: Vector3,
    pub torque: Vector3,
}

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct WrenchStamped {
    pub header: Header,
    pub wrench: Wrench,
}

impl WrenchStamped {
    pub fn new(stamp_ns: u64, frame_id: &str, w: &WrenchArray) -> WrenchStamped {
        WrenchStamped {
            header: Header {
                stamp: Time::from_ns(stamp_ns),
                frame_id: frame_id.to_string(),
            },
            wrench: Wrench {
                force: Vector3 {
                    x: w[0],
                    y: w[1],
                    z: w[2],
                },
                torque: Vector3 {
                    x: w[3],
                    y: w[4],
                    z: w[5],
                },
            },
        }
    }

    pub fn to_array(&self) -> WrenchArray {
        let (f, t) = (self.wrench.force, self.wrench.torque);
        [f.x, f.y, f.z, t.x, t.y, t.z]
    }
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
