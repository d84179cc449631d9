//! mountsim: an EV drive unit on rubber mounts that have their own mass.
//!
//! Data flows through the modules in this order:
//! [`config`] (the run as YAML) → [`model`] (bodies and bushings in the base frame) →
//! [`linear`] (the exact small-motion reference: modes, frequency response, statics) and
//! [`engine`] (time-domain: exact ZOH or rapier, driven by [`excitation`]) → [`sensor`] (which
//! transmitted wrench is read, and what a load cell would read of it; both use [`signal`]) →
//! [`rig`] (the plant, one tick: engine, inputs, actuators, sensors; controllers in its loop) →
//! [`run`] and [`ros`] (offline runs; the live ROS 2 node) → [`bag`] (rosbag2 MCAP recordings;
//! both speak the ROS 2 messages and topics of [`msg`]) →
//! [`spectrum`] and [`report`] (FFT, peaks, bands, CSV, plots,
//! the paper reproduced). [`design`] retunes mounts and sweeps designs; [`measure`] watches a
//! mountsim process from outside for the benchmarks; [`file`](mod@file) guards the files a user names.

pub mod bag;
pub mod config;
pub mod design;
pub mod engine;
pub mod excitation;
pub mod file;
mod histogram;
pub mod linear;
pub mod measure;
pub mod model;
pub mod msg;
pub mod report;
pub mod rig;
pub mod ros;
pub mod run;
pub mod sensor;
pub mod signal;
pub mod spectrum;
