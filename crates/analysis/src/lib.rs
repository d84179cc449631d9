//! mountsim's analyses, without DDS: what a user reads from a recorded run or the exact model.
//!
//! [`spectrum`] (peaks, anti-resonances, bands where one response is below another; Welch H1
//! and coherence from bags) → [`report`] (CSV and PNG/SVG plots; the paper reproduced from
//! recorded runs) → [`design`] (mount retuning at unchanged stiffness; design sweeps). The
//! `mountsim` crate re-exports each module under its own name.

pub mod design;
pub mod report;
pub mod spectrum;
