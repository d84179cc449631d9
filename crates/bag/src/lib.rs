//! mountsim's recordings, without DDS: what a run writes and what the analyses read.
//!
//! [`msg`] (the ROS 2 messages as CDR, their schemas, the topic names) → [`bag`] (rosbag2 bags:
//! the MCAP writer, the recorder thread, a streaming reader of MCAP and of Humble's SQLite3,
//! recovery of a damaged bag) → [`run`] (offline runs: a rig stepped as fast as it goes,
//! recorded). The `mountsim` crate re-exports each module under its own name.

pub mod bag;
pub mod msg;
pub mod run;
