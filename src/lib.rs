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

pub use mountsim_model::{config, file, linear, model, sensor, signal};

pub mod bag;
pub mod design;
pub mod engine;
pub mod excitation;
mod histogram;
pub mod measure;
pub mod msg;
pub mod report;
pub mod rig;
pub mod ros;
pub mod run;
pub mod spectrum;
