//! Bags from Python: every WrenchStamped topic as arrays, and the Welch H1 of `mountsim fft`.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use mountsim_analysis::spectrum::from_bag::{read_wrenches, welch_from_bag, Signal};
use mountsim_analysis::spectrum::welch::MAX_NPERSEG;
use mountsim_bag::bag::{Bag, ReadMode};
use mountsim_model::config::Component;

use crate::{arrays, errors};

fn mode(skip_damaged: bool) -> ReadMode {
    match skip_damaged {
        true => ReadMode::SkipDamaged,
        false => ReadMode::Strict,
    }
}

/// Every `geometry_msgs/msg/WrenchStamped` message of the bag at `path` (a rosbag2 directory,
/// an .mcap or a Humble .db3): a dict with `series` (a list of (topic, frame_id, stamps_ns,
/// wrenches n × 6)), `config` (the embedded configuration's YAML, or None) and
/// `warnings`.
#[pyfunction]
#[pyo3(signature = (path, skip_damaged=false))]
pub fn read_bag<'py>(
    py: Python<'py>,
    path: PathBuf,
    skip_damaged: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let (bag, read) = py
        .detach(|| {
            let bag = Bag::open(&path)?;
            let read = read_wrenches(&bag, mode(skip_damaged))?;
            Ok((bag, read))
        })
        .map_err(|e| errors::fft(&path, e))?;
    let d = PyDict::new(py);
    let series = PyList::empty(py);
    for s in read.series {
        series.append((
            s.topic,
            s.frame_id,
            arrays::vector(py, s.stamps_ns),
            arrays::wrenches(py, &s.wrenches)?,
        ))?;
    }
    d.set_item("series", series)?;
    d.set_item("config", read.config.map(|c| c.to_yaml()))?;
    let mut warnings = read.warnings;
    warnings.extend(bag.problems(&read.files));
    d.set_item("warnings", warnings)?;
    Ok(d)
}

/// `mountsim fft`: the Welch-averaged H1 and coherence from `input` to what `mount` transmits as
/// `output` (or the output's spectrum alone without an input), as a dict of arrays.
#[pyfunction]
#[pyo3(signature = (
    path, output="force.z", input=None, mount="total", nperseg=8192,
    input_topic="/excitation/applied", output_topic=None, skip_damaged=false
))]
#[allow(clippy::too_many_arguments)]
pub fn fft<'py>(
    py: Python<'py>,
    path: PathBuf,
    output: &str,
    input: Option<&str>,
    mount: &str,
    nperseg: usize,
    input_topic: &str,
    output_topic: Option<&str>,
    skip_damaged: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let component = |what: &str, text: &str| -> PyResult<Component> {
        text.parse()
            .map_err(|e| errors::value(format!("{what} `{text}`: {e}")))
    };
    if !(16..=MAX_NPERSEG).contains(&nperseg) {
        return Err(errors::value(format!(
            "nperseg {nperseg}: samples per segment must be 16 to {MAX_NPERSEG}"
        )));
    }
    let (output, _) = Signal::transmitted(mount, component("output", output)?, output_topic);
    let input = input
        .map(|text| -> PyResult<Signal> {
            Ok(Signal {
                topic: input_topic.to_string(),
                frame_id: None,
                component: component("input", text)?,
            })
        })
        .transpose()?;
    let (bag, result) = py
        .detach(|| {
            let bag = Bag::open(&path)?;
            let result =
                welch_from_bag(&bag, input.as_ref(), &output, nperseg, mode(skip_damaged))?;
            Ok((bag, result))
        })
        .map_err(|e| errors::fft(&path, e))?;
    let s = result.spectra;
    let d = PyDict::new(py);
    d.set_item("frequencies_hz", arrays::vector(py, s.frequencies_hz))?;
    d.set_item("h1", arrays::complex(py, s.h1))?;
    d.set_item("coherence", arrays::vector(py, s.coherence))?;
    d.set_item("output_psd", arrays::vector(py, s.output_psd))?;
    d.set_item("segments", s.segments)?;
    d.set_item("rate_hz", result.rate_hz)?;
    d.set_item("samples", result.samples)?;
    d.set_item("irregular_steps", result.irregular_steps)?;
    let mut warnings = result.warnings;
    warnings.extend(bag.problems(&result.files));
    d.set_item("warnings", warnings)?;
    Ok(d)
}
