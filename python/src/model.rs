//! `Model`: a configuration and its exact small-motion model (modes, statics, frequency responses,
//! the discrete state space the linear engine steps).

use nalgebra::DMatrix;
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;

use mountsim_model::config::{Config, Input};
use mountsim_model::linear::{Damping, LinearError, LinearModel};
use mountsim_model::sensor::Sensor;
use mountsim_plant::engine::linear::DiscreteModel;

use crate::arrays::{self, Array1, Array2};
use crate::errors;

/// A configuration, validated, with its linear model built once.
#[pyclass(module = "mountsim._native", frozen)]
pub struct Model {
    pub config: Config,
    linear: LinearModel,
}

impl Model {
    pub fn of(config: Config) -> Model {
        let linear = LinearModel::new(&config);
        Model { config, linear }
    }
}

/// A linear computation's failure: an argument that names nothing or meets a singularity is the
/// caller's ValueError; a model the mathematics cannot take is its configuration's.
fn linear_error(e: LinearError) -> PyErr {
    match e {
        LinearError::UnknownMount { .. } | LinearError::Singular { .. } => errors::value(e),
        other => errors::config(other),
    }
}

/// `text` parsed as `what`, or a ValueError naming the argument.
fn selector<T: std::str::FromStr>(what: &str, text: &str) -> PyResult<T>
where
    T::Err: std::fmt::Display,
{
    text.parse()
        .map_err(|e: T::Err| errors::value(format!("{what} `{text}`: {e}")))
}

#[pymethods]
impl Model {
    /// A built-in model's name (`b0`) or a YAML file's path.
    #[new]
    fn new(py: Python<'_>, spec: &str) -> PyResult<Model> {
        let config = py
            .detach(|| LinearModel::resolve_config(spec))
            .map_err(errors::config)?;
        Ok(Model::of(config))
    }

    /// YAML text; `origin` names it in errors.
    #[staticmethod]
    fn from_yaml_text(text: &str, origin: &str) -> PyResult<Model> {
        let config = LinearModel::config_from_yaml(text, origin).map_err(errors::config)?;
        Ok(Model::of(config))
    }

    /// This model with its excitation replaced (YAML text) and its output rate, validated again.
    #[pyo3(signature = (excitation=None, rate_hz=None))]
    fn with_overrides(&self, excitation: Option<&str>, rate_hz: Option<f64>) -> PyResult<Model> {
        let config = LinearModel::overridden(&self.config, excitation, rate_hz, "excitation")
            .map_err(errors::config)?;
        Ok(Model::of(config))
    }

    #[getter]
    fn name(&self) -> &str {
        &self.config.name
    }

    #[getter]
    fn description(&self) -> &str {
        &self.config.description
    }

    #[getter]
    fn mounts(&self) -> Vec<String> {
        self.config.mounts.iter().map(|m| m.name.clone()).collect()
    }

    /// The generalised coordinates' labels (`drive_unit rx`, `mount_2 z`), in state order.
    #[getter]
    fn coordinates(&self) -> Vec<String> {
        (0..self.linear.len())
            .map(|j| self.linear.coordinate_label(j))
            .collect()
    }

    #[getter]
    fn rate_hz(&self) -> f64 {
        self.config.simulation.rate_hz
    }

    #[getter]
    fn has_load_cells(&self) -> bool {
        self.config.has_load_cells()
    }

    fn to_yaml(&self) -> String {
        self.config.to_yaml()
    }

    /// Undamped modes ascending: frequencies (Hz), labels, participations and mass-normalised
    /// shapes (modes × coordinates).
    fn modes<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Array1<'py>, Vec<String>, Array1<'py>, Array2<'py>)> {
        let modes = py.detach(|| self.linear.modes()).map_err(linear_error)?;
        let shapes = DMatrix::from_fn(modes.len(), self.linear.len(), |i, j| modes[i].shape[j]);
        Ok((
            arrays::vector(py, modes.iter().map(|m| m.frequency_hz).collect()),
            modes.iter().map(|m| m.label.clone()).collect(),
            arrays::vector(py, modes.iter().map(|m| m.participation).collect()),
            arrays::matrix(py, &shapes)?,
        ))
    }

    /// With rubber, the damped modes the engines step: frequencies (Hz) and damping ratios.
    fn damped_modes<'py>(&self, py: Python<'py>) -> PyResult<Option<(Array1<'py>, Array1<'py>)>> {
        if !self.config.has_rubber() {
            return Ok(None);
        }
        let modes = py
            .detach(|| self.linear.damped_modes())
            .map_err(linear_error)?;
        Ok(Some((
            arrays::vector(py, modes.iter().map(|m| m.frequency_hz).collect()),
            arrays::vector(py, modes.iter().map(|m| m.damping_ratio).collect()),
        )))
    }

    /// Static equilibrium under gravity: the displacement (m, rad; coordinates order) and each
    /// mount's load on the base (mounts × 6: force N, torque N·m about the mount, base axes).
    fn statics<'py>(&self, py: Python<'py>) -> PyResult<(Array1<'py>, Array2<'py>)> {
        let statics = self.linear.static_equilibrium().map_err(linear_error)?;
        let loads: Vec<[f64; 6]> = statics
            .mount_loads
            .iter()
            .map(|l| {
                let (f, t) = (l.force, l.torque);
                [f[0], f[1], f[2], t[0], t[1], t[2]]
            })
            .collect();
        Ok((
            arrays::column(py, &statics.displacement),
            arrays::wrenches(py, &loads)?,
        ))
    }

    /// H(f) from `input` to `output` at `frequencies_hz`, and its unit.
    fn frf<'py>(
        &self,
        py: Python<'py>,
        input: &str,
        output: &str,
        frequencies_hz: PyReadonlyArray1<'py, f64>,
        damping: &str,
    ) -> PyResult<(Bound<'py, PyArray1<nalgebra::Complex<f64>>>, String)> {
        let input: Input = selector("input", input)?;
        let sensor: Sensor = selector("output", output)?;
        let damping = match damping {
            "structural" => Damping::Structural,
            "viscous" => Damping::Viscous,
            "model" => Damping::Model,
            other => {
                return Err(errors::value(format!(
                    "damping `{other}`: expected structural, viscous or model"
                )))
            }
        };
        let grid = checked_frequencies(frequencies_hz.as_slice()?)?;
        let frf = py
            .detach(|| self.linear.frf(&input, &sensor, &grid, damping))
            .map_err(linear_error)?;
        Ok((arrays::complex(py, frf.values), frf.unit))
    }

    /// The zero-order-hold state space at `rate_hz` from `inputs` to `outputs`, as the linear
    /// engine steps it: (A, B, C, D, offset, dt).
    fn discrete<'py>(
        &self,
        py: Python<'py>,
        rate_hz: f64,
        inputs: Vec<String>,
        outputs: Vec<String>,
    ) -> PyResult<(
        Array2<'py>,
        Array2<'py>,
        Array2<'py>,
        Array2<'py>,
        Array1<'py>,
        f64,
    )> {
        // The rates a run may have (the CLI's rule): 1 Hz to 1 MHz, a whole-nanosecond period.
        mountsim_model::config::check_rate_hz(rate_hz)
            .map_err(|e| errors::value(format!("rate_hz {e}")))?;
        let inputs: Vec<Input> = inputs
            .iter()
            .map(|s| selector("input", s))
            .collect::<PyResult<_>>()?;
        let sensors: Vec<Sensor> = outputs
            .iter()
            .map(|s| selector("output", s))
            .collect::<PyResult<_>>()?;
        let r = py
            .detach(|| DiscreteModel::new(&self.linear, rate_hz)?.realization(&inputs, &sensors))
            .map_err(linear_error)?;
        Ok((
            arrays::matrix(py, &r.a)?,
            arrays::matrix(py, &r.b)?,
            arrays::matrix(py, &r.c)?,
            arrays::matrix(py, &r.d)?,
            arrays::column(py, &r.offset),
            r.period_s,
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "Model({:?}: {} mounts, {} coordinates)",
            self.config.name,
            self.config.mounts.len(),
            self.linear.len()
        )
    }
}

/// The names of the built-in models (the paper's A, B and C families).
#[pyfunction]
pub fn builtin_models() -> Vec<&'static str> {
    mountsim_model::config::builtin_names()
}

/// Frequencies a response can be evaluated at: finite and not negative.
fn checked_frequencies(f: &[f64]) -> PyResult<Vec<f64>> {
    use mountsim_model::linear::MAX_GRID_POINTS;
    if f.len() > MAX_GRID_POINTS {
        return Err(errors::value(format!(
            "frequencies_hz: {} frequencies, more than the limit of {MAX_GRID_POINTS} (the CLI's)",
            f.len()
        )));
    }
    if let Some((i, v)) = f
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
    {
        return Err(errors::value(format!(
            "frequencies_hz[{i}] is {v}: frequencies must be finite and not negative"
        )));
    }
    Ok(f.to_vec())
}
