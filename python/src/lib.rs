//! mountsim's Python extension, `mountsim._native`: the exact model, offline runs, bags and
//! spectra of the Rust layers below the node, as numpy arrays. The package `mountsim` (the
//! Python beside this crate) wraps it in typed classes; this crate converts and nothing more:
//! every number comes from the same library functions the command line calls.

use pyo3::prelude::*;

mod arrays;
mod bag;
mod errors;
mod model;
mod run;

/// The compiled part of mountsim (use the package `mountsim`, which wraps it).
#[pymodule]
mod _native {
    #[pymodule_export]
    use super::bag::{fft, read_bag};
    #[pymodule_export]
    use super::errors::{BagError, ConfigError, ControllerError, MountsimError, SimulationError};
    #[pymodule_export]
    use super::model::{builtin_models, Model};
    #[pymodule_export]
    use super::run::{max_delay_ticks, run, Sample};
}
