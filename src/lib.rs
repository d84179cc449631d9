//! mountsim: an EV drive unit on rubber mounts that have their own mass.
//!
//! Data flows through the modules in this order, and each uses only those before it
//! (`tests/layering.rs` holds them to it): [`config`] (the run as YAML) → [`model`] (bodies and
//! bushings in the base frame) → [`sensor`] (which transmitted wrench is read) → [`linear`] (the
//! exact small-motion reference: modes, frequency response, statics) → [`engine`] (time-domain:
//! exact ZOH or rapier, driven by [`excitation`]) → [`rig`] (the plant, one tick: engine, inputs,
//! actuators, load cells; controllers in its loop) → [`bag`] (rosbag2 recordings in the ROS 2
//! messages of [`msg`]) → [`run`] (offline runs) → [`spectrum`] and [`report`] (FFT, peaks, bands,
//! CSV, plots, the paper reproduced) → [`design`] (retuned mounts, design sweeps) → [`ros`] (the
//! live ROS 2 node: nothing below it needs DDS). Beneath them all: [`signal`] (filters, noise,
//! decibels) and [`file`](mod@file) (guards the files a user names); [`measure`] watches a
//! mountsim process from outside for the benchmarks.
//!
//! The modules from [`config`] to [`linear`] are the crate `mountsim-model`, those from
//! [`excitation`] to [`rig`] the crate `mountsim-plant`: use those two for the physics without
//! compiling DDS. This crate re-exports them under their own names.

pub use mountsim_analysis::{design, report, spectrum};
pub use mountsim_bag::{bag, msg, run};
pub use mountsim_model::{config, file, linear, model, sensor, signal};
use mountsim_plant::histogram;
pub use mountsim_plant::{engine, excitation, rig};

pub mod measure;
pub mod ros;
