//! Offline runs from Python: the library's [`OfflineRun`], its samples kept in memory as arrays,
//! optionally recorded, optionally with a Python controller in the loop (the Rust [`Controller`]
//! rules: delay, stamps, scheduling).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::{PyKeyboardInterrupt, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use mountsim_bag::run::{ticks_for, OfflineRun, RunError, RunReport, OFFLINE_EPOCH_NS};
use mountsim_plant::engine::{EngineKind, Sample as RigSample};
use mountsim_plant::excitation::Wrench;
use mountsim_plant::rig::control::{Commands, Controller};
use mountsim_plant::rig::runtime::{Stage, Timing};
use mountsim_plant::rig::schedule::{Command, Target};
use mountsim_plant::rig::Rig;

use crate::model::Model;
use crate::{arrays, errors};

/// The most memory a run's kept arrays may take: a longer run is recorded and read in parts.
const MAX_KEPT_BYTES: u64 = 4 << 30;

/// Every tick's sample, appended to buffers sized for the whole run before it starts (no
/// allocation while it steps).
struct Capture {
    load_cells: bool,
    stamps: Vec<u64>,
    force: Vec<f64>,
    ideal: Vec<f64>,
    total: Vec<f64>,
    applied: Vec<f64>,
}

impl Capture {
    fn new(ticks: usize, mounts: usize, load_cells: bool) -> Capture {
        Capture {
            load_cells,
            stamps: buffer(ticks),
            force: buffer(ticks * mounts * 6),
            ideal: buffer(if load_cells { ticks * mounts * 6 } else { 0 }),
            total: buffer(ticks * 6),
            applied: buffer(ticks * 6),
        }
    }

    /// What `new` would allocate, bytes.
    fn bytes(ticks: u64, mounts: u64, load_cells: bool) -> u64 {
        let per_tick = 1 + 6 * mounts * if load_cells { 2 } else { 1 } + 12;
        ticks.saturating_mul(per_tick).saturating_mul(8)
    }
}

/// Room for `len` values, backed by transparent huge pages where the kernel gives them: filling
/// tens of MB tick by tick otherwise costs a page fault per 4 KiB, which on the cheapest engines
/// was a third of the run (python/benches).
fn buffer<T>(len: usize) -> Vec<T> {
    const HUGE: usize = 2 << 20;
    let v = Vec::with_capacity(len);
    let bytes = len * std::mem::size_of::<T>();
    if bytes >= 2 * HUGE {
        let start = (v.as_ptr() as usize).next_multiple_of(HUGE);
        let end = (v.as_ptr() as usize + bytes) / HUGE * HUGE;
        if end > start {
            // SAFETY: advice on pages inside the allocation `v` owns; it changes no contents.
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
    v
}

impl Stage<RunError> for Capture {
    fn after_tick(&mut self, tick: u64, rig: &Rig, _: &Timing) -> Result<(), RunError> {
        let s = rig.sample();
        self.stamps.push(rig.stamp_ns(tick));
        self.force.extend_from_slice(s.mounts.as_flattened());
        if self.load_cells {
            self.ideal.extend_from_slice(s.ideal.as_flattened());
        }
        self.total.extend_from_slice(&s.total);
        self.applied.extend_from_slice(&s.applied);
        Ok(())
    }
}

/// One tick's sample as a controller sees it: what `/mount/force` and the other topics carry.
#[pyclass(module = "mountsim._native", frozen)]
pub struct Sample {
    /// The tick, from 0.
    #[pyo3(get)]
    tick: u64,
    /// Its stamp, ns.
    #[pyo3(get)]
    stamp_ns: u64,
    /// Its time from the run's start, s (as the run's `t`).
    #[pyo3(get)]
    t: f64,
    mounts: Vec<Wrench>,
    ideal: Option<Vec<Wrench>>,
    total: Wrench,
    applied: Wrench,
}

#[pymethods]
impl Sample {
    /// Each mount's transmitted wrench (mounts × 6: force N, torque N·m, base axes).
    #[getter]
    fn force<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arrays::wrenches(py, &self.mounts)
    }

    /// With load cells, the ideal wrenches (`force` is what the cells read).
    #[getter]
    fn force_ideal<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
        self.ideal
            .as_deref()
            .map(|w| arrays::wrenches(py, w))
            .transpose()
    }

    /// The sum over mounts, moments about the base origin (6).
    #[getter]
    fn total<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arrays::vector(py, self.total.to_vec())
    }

    /// The excitation on the drive unit during the tick (6, drive_unit frame).
    #[getter]
    fn applied<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arrays::vector(py, self.applied.to_vec())
    }

    fn __repr__(&self) -> String {
        format!("Sample(tick={}, t={} s)", self.tick, self.t)
    }
}

/// A Python callable in the loop: `step(tick, sample)` answers with commands. Its first error
/// stops the run after that tick, and is kept with the tick.
struct PyController<'py, 'a> {
    step: Bound<'py, PyAny>,
    mounts: Vec<String>,
    load_cells: bool,
    stop: &'a AtomicBool,
    failure: Option<(u64, PyErr)>,
}

impl PyController<'_, '_> {
    fn mount(&self, key: &Bound<'_, PyAny>) -> PyResult<usize> {
        if let Ok(name) = key.extract::<String>() {
            return self.mounts.iter().position(|m| *m == name).ok_or_else(|| {
                errors::value(format!(
                    "no mount `{name}` (mounts: {})",
                    self.mounts.join(", ")
                ))
            });
        }
        match key.extract::<usize>() {
            Ok(i) if i < self.mounts.len() => Ok(i),
            _ => Err(PyTypeError::new_err(format!(
                "a command's mount is a mount's name or index below {}, got {}",
                self.mounts.len(),
                key.repr()?
            ))),
        }
    }

    fn wrench(value: &Bound<'_, PyAny>) -> PyResult<Wrench> {
        value.extract::<Wrench>().map_err(|_| {
            PyTypeError::new_err(format!(
                "a command's wrench is 6 numbers (force N, torque N·m, base axes), got {}",
                value
                    .repr()
                    .map(|r| r.to_string())
                    .unwrap_or_else(|_| "?".into())
            ))
        })
    }

    /// The answer's commands: None; a dict mount → wrench (stamped with the sample's stamp, so
    /// each applies on arrival); or a list of (mount, stamp_ns, wrench), each applied at its stamp.
    fn push(
        &self,
        answer: &Bound<'_, PyAny>,
        stamp_ns: u64,
        commands: &mut Commands,
    ) -> PyResult<()> {
        if answer.is_none() {
            return Ok(());
        }
        if let Ok(dict) = answer.cast::<PyDict>() {
            for (key, value) in dict.iter() {
                commands.push(Command {
                    target: Target::Actuator(self.mount(&key)?),
                    stamp_ns,
                    wrench: Self::wrench(&value)?,
                });
            }
            return Ok(());
        }
        if answer.cast::<PyList>().is_ok() || answer.cast::<PyTuple>().is_ok() {
            for item in answer.try_iter()? {
                let item = item?;
                let (mount, stamp, wrench): (Bound<'_, PyAny>, u64, Bound<'_, PyAny>) =
                    item.extract().map_err(|_| {
                        PyTypeError::new_err(
                            "a stamped command is a tuple (mount, stamp_ns, wrench)",
                        )
                    })?;
                commands.push(Command {
                    target: Target::Actuator(self.mount(&mount)?),
                    stamp_ns: stamp,
                    wrench: Self::wrench(&wrench)?,
                });
            }
            return Ok(());
        }
        Err(PyTypeError::new_err(format!(
            "a controller answers None, a dict mount → wrench, or a list of (mount, stamp_ns, \
             wrench); got {}",
            answer.get_type().name()?
        )))
    }
}

impl Controller for PyController<'_, '_> {
    fn on_sample(&mut self, stamp_ns: u64, sample: &RigSample, commands: &mut Commands) {
        if self.failure.is_some() {
            return;
        }
        let tick = sample.tick;
        let seen = Sample {
            tick,
            stamp_ns,
            t: (stamp_ns - OFFLINE_EPOCH_NS) as f64 * 1e-9,
            mounts: sample.mounts.clone(),
            ideal: self.load_cells.then(|| sample.ideal.clone()),
            total: sample.total,
            applied: sample.applied,
        };
        let answered = self
            .step
            .call1((tick, seen))
            .and_then(|answer| self.push(&answer, stamp_ns, commands));
        if let Err(e) = answered {
            self.failure = Some((tick, e));
            self.stop.store(true, Ordering::Relaxed);
        }
    }
}

/// Runs `model` offline for `duration` s: returns a dict of arrays (and the run's report), the
/// same numbers as `mountsim run --offline` records.
/// The most ticks of transport delay a run at `rate_hz` takes (the library's bound: a second).
#[pyfunction]
pub fn max_delay_ticks(rate_hz: f64) -> u32 {
    mountsim_plant::rig::control::max_delay_ticks(rate_hz)
}

#[pyfunction]
#[pyo3(signature = (
    model, duration, engine="rapier", substeps=None, auto_substeps=false, record=None,
    overwrite=false, controller=None, delay=1, keep=true
))]
#[allow(clippy::too_many_arguments)]
pub fn run<'py>(
    py: Python<'py>,
    model: &Model,
    duration: f64,
    engine: &str,
    substeps: Option<u32>,
    auto_substeps: bool,
    record: Option<PathBuf>,
    overwrite: bool,
    controller: Option<Bound<'py, PyAny>>,
    delay: u32,
    keep: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let config = &model.config;
    let engine = match engine {
        "rapier" => EngineKind::Rapier,
        "linear" => EngineKind::Linear,
        other => {
            return Err(errors::value(format!(
                "engine `{other}`: expected rapier or linear"
            )))
        }
    };
    let substeps = match (substeps, auto_substeps) {
        (_, true) => None,
        (None, false) => Some(config.simulation.substeps),
        (Some(n), false) if (1..=1024).contains(&n) => Some(n),
        (Some(n), false) => {
            return Err(errors::value(format!(
                "substeps {n}: expected a whole number 1–1024 or \"auto\""
            )))
        }
    };
    let rate_hz = config.simulation.rate_hz;
    let ticks = ticks_for(duration, rate_hz).map_err(errors::run)?;
    let (mounts, load_cells) = (config.mounts.len(), config.has_load_cells());
    let bytes = Capture::bytes(ticks, mounts as u64, load_cells);
    if keep && bytes > MAX_KEPT_BYTES {
        return Err(errors::value(format!(
            "duration {duration} s: {ticks} ticks keep {:.1} GB of arrays, over the {:.1} GB \
             limit; record the run (record=DIR, keep=False) and read it with fft",
            bytes as f64 / 1e9,
            MAX_KEPT_BYTES as f64 / 1e9
        )));
    }
    let offline = OfflineRun {
        config,
        engine,
        substeps,
        duration_s: duration,
        record: record.as_deref(),
        overwrite,
    };
    let mut capture = keep.then(|| Capture::new(ticks as usize, mounts, load_cells));
    let stop = AtomicBool::new(false);
    // Ctrl-C reaches Python's handler, which only runs when asked: asked every 4096 ticks, it
    // stops the run cleanly (the bag finished) and is raised after.
    let mut interrupt: Option<PyErr> = None;
    let mut progress = |_: u64, _: u64| {
        if interrupt.is_none() {
            if let Err(e) = Python::attach(|py| py.check_signals()) {
                interrupt = Some(e);
                stop.store(true, Ordering::Relaxed);
            }
        }
    };
    let (result, failure) = match controller {
        // Without Python in the loop, the run steps without the GIL.
        None => (
            py.detach(|| {
                let sink = capture.as_mut().map(|c| c as &mut dyn Stage<RunError>);
                offline.run_with(&stop, &mut progress, None, sink)
            }),
            None,
        ),
        Some(obj) => {
            let step = match obj.getattr("step") {
                Ok(step) => step,
                Err(_) if obj.is_callable() => obj,
                Err(_) => {
                    return Err(PyTypeError::new_err(
                        "controller: expected an object with step(tick, sample), or a callable",
                    ))
                }
            };
            let mut controller = PyController {
                step,
                mounts: config.mounts.iter().map(|m| m.name.clone()).collect(),
                load_cells,
                stop: &stop,
                failure: None,
            };
            let sink = capture.as_mut().map(|c| c as &mut dyn Stage<RunError>);
            let result =
                offline.run_with(&stop, &mut progress, Some((&mut controller, delay)), sink);
            (result, controller.failure)
        }
    };
    if let Some((tick, cause)) = failure {
        // Ctrl-C while the controller's Python ran is the user's stop, not the controller's fault.
        if cause.is_instance_of::<PyKeyboardInterrupt>(py) {
            return Err(cause);
        }
        let e =
            errors::ControllerError::new_err(format!(
            "the controller failed at tick {tick} (t = {} s): {cause}; the run stopped after that \
             tick{}",
            tick as f64 / rate_hz,
            if offline.record.is_some() { ", its bag finished" } else { "" }
        ));
        e.set_cause(py, Some(cause));
        return Err(e);
    }
    if let Some(e) = interrupt {
        return Err(e);
    }
    let report = result.map_err(errors::run)?;
    outcome(py, &report, capture, mounts)
}

/// The run's arrays and report as a dict.
fn outcome<'py>(
    py: Python<'py>,
    report: &RunReport,
    capture: Option<Capture>,
    mounts: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("ticks", report.ticks)?;
    d.set_item("simulated_s", report.simulated_s)?;
    d.set_item("wall_s", report.wall.as_secs_f64())?;
    d.set_item("engine", report.engine.name())?;
    d.set_item("substeps", report.substeps)?;
    d.set_item("caveat", report.caveat.clone())?;
    d.set_item("messages", report.messages)?;
    let motion = PyList::empty(py);
    for m in &report.motion {
        let item = PyDict::new(py);
        item.set_item("body", &m.body)?;
        item.set_item("translation_m", m.translation_m)?;
        item.set_item("rotation_rad", m.rotation_rad)?;
        item.set_item("warning", m.small_motion_warning())?;
        motion.append(item)?;
    }
    d.set_item("motion", motion)?;
    if let Some(c) = report.commands {
        let counts = PyDict::new(py);
        counts.set_item("applied_on_arrival", c.applied_on_arrival)?;
        counts.set_item("applied_at_stamp", c.applied_at_stamp)?;
        counts.set_item("refused", c.refused)?;
        d.set_item("commands", counts)?;
    }
    if let Some(c) = capture {
        let n = c.stamps.len();
        d.set_item("stamp_ns", arrays::vector(py, c.stamps))?;
        d.set_item("force", arrays::shaped(py, c.force, &[n, mounts, 6])?)?;
        if c.load_cells {
            d.set_item("force_ideal", arrays::shaped(py, c.ideal, &[n, mounts, 6])?)?;
        }
        d.set_item("total", arrays::shaped(py, c.total, &[n, 6])?)?;
        d.set_item("applied", arrays::shaped(py, c.applied, &[n, 6])?)?;
    }
    Ok(d)
}
