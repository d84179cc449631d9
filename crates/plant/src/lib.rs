//! mountsim's plant: the model of `mountsim-model` stepped in time, without a recording or DDS.
//!
//! [`excitation`] (time signals on the drive unit, built once, sampled per tick) → [`engine`]
//! (one trait, two engines with identical outputs: the exact zero-order hold of the linear
//! reference and rapier) → [`rig`] (one tick of the plant: engine, inputs, actuators, load cells;
//! controllers in its loop; the clocks that step it). [`histogram`] counts a tick's lateness
//! without allocating. The `mountsim` crate re-exports each module under its own name.

pub mod engine;
pub mod excitation;
pub mod histogram;
pub mod rig;
