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
//! decibels) and [`file`](mod@file) (guards the files a user names); [`histogram`] counts
//! lateness without allocating.
//!
//! Each layer is a crate of the workspace, re-exported here under its own name: the model
//! (`mountsim-model`: [`config`] to [`linear`]), the plant (`mountsim-plant`: [`excitation`] to
//! [`rig`]), the recordings (`mountsim-bag`: [`msg`] to [`run`]) and the analyses
//! (`mountsim-analysis`: [`spectrum`] to [`design`]). Depend on those for the physics, bags or
//! spectra without compiling DDS; this crate adds the node.

pub use mountsim_analysis::{design, report, spectrum};
pub use mountsim_bag::{bag, msg, run};
pub use mountsim_model::{config, file, linear, model, sensor, signal};
pub use mountsim_plant::{engine, excitation, histogram, rig};

pub mod ros;
