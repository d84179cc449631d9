//! The package's exceptions, each carrying the Rust error's message whole.

use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::PyErr;

use mountsim_analysis::spectrum::from_bag::FftError;
use mountsim_bag::run::RunError;

create_exception!(
    mountsim,
    MountsimError,
    PyException,
    "What every mountsim error is."
);
create_exception!(
    mountsim,
    ConfigError,
    MountsimError,
    "A configuration (file, text or override) that is not a model: the message names the field."
);
create_exception!(
    mountsim,
    BagError,
    MountsimError,
    "A bag that cannot be read or written: the message names the file."
);
create_exception!(
    mountsim,
    SimulationError,
    MountsimError,
    "The engine could not step the model (it diverged, or rapier refused it)."
);
create_exception!(
    mountsim,
    ControllerError,
    MountsimError,
    "A controller raised or answered wrongly: the message names the tick, the cause is its own \
     exception."
);

/// A configuration that is not a model.
pub fn config(e: impl std::fmt::Display) -> PyErr {
    ConfigError::new_err(e.to_string())
}

/// A bad argument (a selector, a frequency, a duration): Python's own ValueError.
pub fn value(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A bag that could not be read, `path` named first when the message does not name it.
pub fn bag(path: &std::path::Path, e: impl std::fmt::Display) -> PyErr {
    let message = e.to_string();
    let shown = path.display().to_string();
    match message.contains(&shown) {
        true => BagError::new_err(message),
        false => BagError::new_err(format!("{shown}: {message}")),
    }
}

/// A bag's analysis failed: its file, or the signals asked of it.
pub fn fft(path: &std::path::Path, e: FftError) -> PyErr {
    match e {
        FftError::Bag(e) => bag(path, e),
        FftError::Signals(message) => bag(path, message),
    }
}

/// A run failed: the engine, the recording, or its settings.
pub fn run(e: RunError) -> PyErr {
    match e {
        RunError::Engine(e) => SimulationError::new_err(e.to_string()),
        RunError::Bag(e) => BagError::new_err(e.to_string()),
        RunError::NoSpace { .. } => BagError::new_err(e.to_string()),
        other => value(other),
    }
}
