//! mountsim: an EV drive unit on rubber mounts that have their own mass.
//!
//! Data flows through the modules in this order:
//! [`config`] (the run as YAML) → [`model`] (bodies and bushings in the base frame) →
//! [`linear`] (the exact small-motion reference: modes, frequency response, statics) →
//! [`sensor`] (which transmitted wrench is read) → [`spectrum`] and [`report`] (peaks, bands,
//! CSV, plots). [`design`] retunes a mount's resonance at unchanged stiffness.

pub mod bag;
pub mod config;
pub mod design;
pub mod engine;
pub mod excitation;
pub mod linear;
pub mod model;
pub mod report;
pub mod ros;
pub mod run;
pub mod sensor;
pub mod spectrum;
