//! mountsim's model layer: what the simulator and the analyses stand on, without a time-domain
//! engine, a recording or DDS.
//!
//! [`config`] (the run as YAML, validated with field paths) → [`model`] (bodies and bushings in
//! the base frame; rubber fitted as Prony series) → [`sensor`] (which transmitted wrench is read)
//! → [`linear`] (the exact small-motion reference: modes, frequency response, statics). Beneath
//! them: [`signal`] (filters, noise, decibels) and [`file`](mod@file) (guards the files a user
//! names). The `mountsim` crate re-exports each module under its own name.

pub mod config;
pub mod file;
pub mod json;
pub mod linear;
pub mod model;
pub mod sensor;
pub mod signal;
