//! The exact model's answers as reports: what `modes` and `frf` print, computed here once and
//! rendered by the binary as text or JSON.

use serde::{Deserialize, Serialize};

use crate::spectrum::from_bag::{BagSpectra, InBand};
use crate::spectrum::{
    antiresonances, bands_below, peaks, Band, Extremum, DEFAULT_PROMINENCE_DB,
    MEASURED_PROMINENCE_DB,
};
use mountsim_model::config::{Component, Config, Dof, Input};
use mountsim_model::linear::{DampedMode, Damping, Frf, LinearError, LinearModel, Mode, MountLoad};
use mountsim_model::model::viscoelastic::{fits, FitQuality, FittedDof};
use mountsim_model::sensor::Sensor;

/// A configuration's natural modes (`mountsim modes`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ModesReport {
    pub model: String,
    /// Undamped, ascending.
    pub modes: Vec<Mode>,
    /// With rubber: the damped modes of what the engines step (frequency and ζ), ascending.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damped_modes: Option<Vec<DampedMode>>,
}

impl ModesReport {
    pub fn of(config: &Config) -> Result<ModesReport, LinearError> {
        ModesReport::of_model(config, &LinearModel::new(config))
    }

    /// Of `linear`, the model built from `config`.
    pub fn of_model(config: &Config, linear: &LinearModel) -> Result<ModesReport, LinearError> {
        Ok(ModesReport {
            model: config.name.clone(),
            modes: linear.modes()?,
            damped_modes: match config.has_rubber() {
                true => Some(linear.damped_modes()?),
                false => None,
            },
        })
    }
}

/// A configuration's summary (`mountsim check`): its masses, the static load on each mount, each
/// rubber fit, its modes, and what its user should be told (a fit that misses its target).
#[derive(Debug, Clone, Serialize)]
pub struct CheckReport {
    pub model: String,
    pub description: String,
    /// Every body, kg.
    pub total_mass_kg: f64,
    pub coordinates: usize,
    /// m/s², base axes.
    pub gravity: [f64; 3],
    /// Under gravity, per mount.
    pub static_loads: Vec<MountLoad>,
    /// Every bushing DOF that is not viscous.
    pub fits: Vec<FitReport>,
    pub modes: ModesReport,
    pub warnings: Vec<String>,
}

/// One fitted bushing DOF, as `check` lists it.
#[derive(Debug, Clone, Serialize)]
pub struct FitReport {
    /// `<mount>.base_bushing` or `<mount>.unit_bushing`.
    pub bushing: String,
    pub dof: Dof,
    /// Fitted to a measured table (else to hysteresis' constant loss factor).
    pub measured: bool,
    pub band_hz: [f64; 2],
    pub branches: usize,
    #[serde(flatten)]
    pub quality: FitQuality,
}

impl CheckReport {
    pub fn of(config: &Config) -> Result<CheckReport, LinearError> {
        let linear = LinearModel::new(config);
        let statics = linear.static_equilibrium()?;
        let fitted = fits(config);
        let g = linear.model.gravity;
        Ok(CheckReport {
            model: config.name.clone(),
            description: config.description.clone(),
            total_mass_kg: linear.model.total_mass(),
            coordinates: linear.len(),
            gravity: [g.x, g.y, g.z],
            static_loads: statics.mount_loads,
            warnings: fitted.iter().filter_map(FittedDof::miss).collect(),
            fits: fitted
                .into_iter()
                .map(|f| FitReport {
                    measured: f.is_measured(),
                    branches: f.fit.branches.len(),
                    bushing: f.bushing,
                    dof: f.dof,
                    band_hz: f.band,
                    quality: f.quality,
                })
                .collect(),
            modes: ModesReport::of_model(config, &linear)?,
        })
    }
}

/// One model's response on the report's grid, and where it peaks and dips (by
/// [`DEFAULT_PROMINENCE_DB`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Response {
    pub model: String,
    /// |H|, output unit per input unit.
    pub magnitude: Vec<f64>,
    pub phase_deg: Vec<f64>,
    pub peaks: Vec<Extremum>,
    pub antiresonances: Vec<Extremum>,
}

impl Response {
    pub fn new(model: &str, frf: &Frf) -> Response {
        let magnitude = frf.magnitude();
        let f = &frf.frequencies_hz;
        Response {
            model: model.to_string(),
            peaks: peaks(f, &magnitude, DEFAULT_PROMINENCE_DB),
            antiresonances: antiresonances(f, &magnitude, DEFAULT_PROMINENCE_DB),
            phase_deg: frf.phase_deg(),
            magnitude,
        }
    }
}

/// A second model against the first: its response and the bands where it is below.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Comparison {
    #[serde(flatten)]
    pub response: Response,
    pub bands_below: Vec<Band>,
}

/// A frequency response of the exact model (`mountsim frf`), optionally against another model.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FrfReport {
    pub input: String,
    pub output: String,
    pub damping: String,
    /// Output unit per input unit, e.g. `N/N·m`.
    pub unit: String,
    pub frequencies_hz: Vec<f64>,
    #[serde(flatten)]
    pub response: Response,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compare: Option<Comparison>,
}

impl FrfReport {
    /// `frf` of the model named `model`; `compare`, another model's response on the same grid.
    pub fn new(
        model: &str,
        input: &Input,
        output: &Sensor,
        damping: Damping,
        frf: &Frf,
        compare: Option<(&str, &Frf)>,
    ) -> FrfReport {
        let response = Response::new(model, frf);
        let compare = compare.map(|(name, other)| {
            let other = Response::new(name, other);
            Comparison {
                bands_below: bands_below(
                    &frf.frequencies_hz,
                    &other.magnitude,
                    &response.magnitude,
                ),
                response: other,
            }
        });
        FrfReport {
            input: input.to_string(),
            output: output.to_string(),
            damping: format!("{damping:?}").to_lowercase(),
            unit: frf.unit.clone(),
            frequencies_hz: frf.frequencies_hz.clone(),
            response,
            compare,
        }
    }
}

/// What a recorded run's spectrum shows in a band (`mountsim fft`): the peaks and dips of H1
/// (or of the output's spectrum alone), by [`MEASURED_PROMINENCE_DB`], and the lowest coherence.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FftReport {
    pub bag: String,
    pub output: String,
    pub input: Option<String>,
    /// Of the magnitudes: output per input unit, or output per √Hz.
    pub unit: String,
    pub sample_rate_hz: f64,
    pub samples: u64,
    pub segments: usize,
    pub nperseg: usize,
    pub irregular_steps: u64,
    /// `[from, to]`, Hz.
    pub band: [f64; 2],
    pub peaks: Vec<Extremum>,
    pub antiresonances: Vec<Extremum>,
    /// With an input: the lowest coherence over the band.
    pub coherence_min_in_band: Option<f64>,
    pub warnings: Vec<String>,
}

impl FftReport {
    /// `spectra` of the bag named `bag`, read over `lines` ([`BagSpectra::in_band`]); `input`,
    /// the excitation component H1 was taken from, if any.
    pub fn new(
        bag: &str,
        output: &Sensor,
        input: Option<Component>,
        nperseg: usize,
        spectra: &BagSpectra,
        lines: &InBand,
    ) -> FftReport {
        let (f, m) = (&lines.frequencies_hz, &lines.magnitude);
        let unit = match input {
            Some(input) => format!("{}/{}", output.component.unit(), input.unit()),
            None => format!("{}/√Hz", output.component.unit()),
        };
        FftReport {
            bag: bag.to_string(),
            output: output.to_string(),
            input: input.map(|c| c.to_string()),
            unit,
            sample_rate_hz: spectra.rate_hz,
            samples: spectra.samples,
            segments: spectra.spectra.segments,
            nperseg,
            irregular_steps: spectra.irregular_steps,
            band: lines.band,
            peaks: peaks(f, m, MEASURED_PROMINENCE_DB),
            antiresonances: antiresonances(f, m, MEASURED_PROMINENCE_DB),
            coherence_min_in_band: input.map(|_| {
                lines
                    .lines
                    .iter()
                    .map(|&k| spectra.spectra.coherence[k])
                    .fold(f64::INFINITY, f64::min)
            }),
            warnings: spectra.warnings.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mountsim_model::linear::frequency_grid;

    /// The paper's A0 against A1 as a report, through JSON and back: A1 isolates better from
    /// 559.8 to 812.5 Hz (the exact model's figures; the paper's are 561–812 Hz).
    #[test]
    fn a0_against_a1_reads_back_with_its_band() {
        let grid = frequency_grid(300.0, 1000.0, 0.1).unwrap();
        let input: Input = "force.z".parse().unwrap();
        let output: Sensor = "total.force.z".parse().unwrap();
        let frf = |name: &str| {
            let config = LinearModel::resolve_config(name).unwrap();
            LinearModel::new(&config)
                .frf(&input, &output, &grid, Damping::Structural)
                .unwrap()
        };
        let (a0, a1) = (frf("a0"), frf("a1"));
        let report = FrfReport::new(
            "a0",
            &input,
            &output,
            Damping::Structural,
            &a0,
            Some(("a1", &a1)),
        );
        let text = serde_json::to_string(&report).unwrap();
        let back: FrfReport = serde_json::from_str(&text).unwrap();
        let compare = back.compare.expect("the comparison reads back");
        assert_eq!(compare.response.model, "a1");
        let band = compare
            .bands_below
            .iter()
            .max_by(|a, b| a.width_hz().total_cmp(&b.width_hz()))
            .unwrap();
        assert!(
            (band.from_hz - 559.8).abs() < 0.15 && (band.to_hz - 812.5).abs() < 0.15,
            "{band:?}"
        );
        // Each mount mode shows as a peak of the transmitted force within 0.5 % (the loss factor
        // moves |F_T|'s maximum off the undamped frequency): A0's at 652.3 Hz, A1's split to
        // 533.1 and 922.8 Hz.
        let near = |peaks: &[Extremum], mode: f64| {
            peaks
                .iter()
                .any(|p| (p.frequency_hz - mode).abs() < 0.005 * mode)
        };
        assert!(
            near(&back.response.peaks, 652.34),
            "{:?}",
            back.response.peaks
        );
        for mode in [533.05, 922.79] {
            assert!(
                near(&compare.response.peaks, mode),
                "{mode}: {:?}",
                compare.response.peaks
            );
        }
        assert_eq!(back.damping, "structural");
        assert_eq!(back.response.magnitude.len(), grid.len());
    }

    #[test]
    fn modes_read_back_without_their_shapes() {
        let config = LinearModel::resolve_config("a0").unwrap();
        let report = ModesReport::of(&config).unwrap();
        let back: ModesReport =
            serde_json::from_str(&serde_json::to_string(&report).unwrap()).unwrap();
        assert_eq!(back.modes.len(), report.modes.len());
        assert!(
            (back.modes[0].frequency_hz - 29.744).abs() < 1e-3,
            "{:?}",
            back.modes[0]
        );
        assert!(back.damped_modes.is_none(), "a0 has no rubber");
    }
}
