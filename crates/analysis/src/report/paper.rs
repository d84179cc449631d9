//! Reproducing the paper from simulated runs: every model driven by its chirp through a time-domain
//! engine, recorded, its FFT taken from the bag, and the paper's comparisons drawn from those runs with
//! the exact model overlaid. Every simulated number in the summary comes from the runs just made.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};

use super::plot::{Curve, Figure};
use mountsim_bag::bag::Bag;
use mountsim_bag::msg::topic::{EXCITATION_APPLIED, TOTAL_FORCE};
use mountsim_model::config::{builtin, Component, Config, Hysteresis, Signal};

use crate::spectrum::from_bag::{exact_response, welch_from_bag, Signal as BagSignal};
use crate::spectrum::{
    bands_below, highest_peak_in, lines_in, peaks_in, to_db, Band, DEFAULT_PROMINENCE_DB,
};
use mountsim_bag::run::OfflineRun;
use mountsim_model::linear::{frequency_grid, Damping, LinearModel};
use mountsim_model::sensor::Sensor;
use mountsim_plant::engine::EngineKind;

/// How to reproduce.
#[derive(Debug, Clone)]
pub struct PaperOptions {
    pub out: PathBuf,
    pub engine: EngineKind,
    /// Length of each model's 1–1000 Hz chirp (the paper's runs: 10 s).
    pub chirp_s: f64,
    /// Silence recorded after the chirp, so the response rings down inside the record.
    pub tail_s: f64,
    /// Welch segment length.
    pub nperseg: usize,
    /// Replace earlier output in `out`.
    pub overwrite: bool,
}

impl PaperOptions {
    pub fn new(out: impl Into<PathBuf>) -> PaperOptions {
        PaperOptions {
            out: out.into(),
            engine: EngineKind::Rapier,
            chirp_s: 10.0,
            tail_s: 2.0,
            nperseg: 8192,
            overwrite: false,
        }
    }
}

/// Why reproducing failed.
#[derive(Debug, thiserror::Error)]
pub enum PaperError {
    #[error("{model}: {message}")]
    Model { model: String, message: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Plot(#[from] super::plot::PlotError),
    /// The output folder holds something this command did not write, or an earlier run that was
    /// not asked to be replaced: nothing was written.
    #[error("{path}: {why}; nothing was written")]
    Output { path: PathBuf, why: String },
}

fn model_error(model: &str, e: impl std::fmt::Display) -> PaperError {
    PaperError::Model {
        model: model.to_string(),
        message: e.to_string(),
    }
}

/// The models in the paper's order, each with the excitation component it is driven by.
pub const MODELS: [(&str, &str); 7] = [
    ("a0", "force.z"),
    ("a1", "force.z"),
    ("b0", "torque.x"),
    ("b1", "torque.x"),
    ("b2", "torque.x"),
    ("c0", "torque.x"),
    ("c1", "torque.x"),
];

/// One of the paper's comparison figures.
struct PaperFigure {
    file: &'static str,
    title: &'static str,
    output: &'static str,
    models: &'static [&'static str],
    lo: f64,
    hi: f64,
}

const FIGURES: [PaperFigure; 4] = [
    PaperFigure {
        file: "fig4_a0_vs_a1",
        title: "Fig. 4: transmitted force, A0 vs A1",
        output: "force.z",
        models: &["a0", "a1"],
        lo: 20.0,
        hi: 1000.0,
    },
    PaperFigure {
        file: "fig8_b0_b1_b2_fz",
        title: "Fig. 8: total F_z, B0 vs B1 vs B2",
        output: "force.z",
        models: &["b0", "b1", "b2"],
        lo: 300.0,
        hi: 1000.0,
    },
    PaperFigure {
        file: "fig9_b0_vs_c0_fz",
        title: "Fig. 9: total F_z, B0 (3-point) vs C0 (4-point)",
        output: "force.z",
        models: &["b0", "c0"],
        lo: 20.0,
        hi: 1000.0,
    },
    PaperFigure {
        file: "fig10_c0_vs_c1_fy",
        title: "Fig. 10: total F_y, C0 vs C1",
        output: "force.y",
        models: &["c0", "c1"],
        lo: 300.0,
        hi: 1000.0,
    },
];

/// A measured (from the bag) and an exact response on the same grid.
#[derive(Debug, Clone)]
struct Response {
    frequencies_hz: Vec<f64>,
    measured: Vec<f64>,
    /// The exact ZOH response with the simulation's viscous damping, on the same grid.
    exact: Vec<f64>,
}

/// One line of the summary: a quantity the paper quotes, beside the exact model and the runs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Quantity {
    pub key: String,
    pub description: String,
    pub paper: String,
    /// The exact model with the paper's structural damping (η), on a 0.05 Hz grid.
    #[serde(deserialize_with = "mountsim_model::json::nans_if_null")]
    pub exact_structural: Vec<f64>,
    /// The exact model with the simulation's viscous damping, on a 0.05 Hz grid.
    #[serde(deserialize_with = "mountsim_model::json::nans_if_null")]
    pub exact_viscous: Vec<f64>,
    /// From the recorded runs with viscous damping (Welch H1).
    #[serde(deserialize_with = "mountsim_model::json::nans_if_null")]
    pub simulated: Vec<f64>,
    /// The exact model with the causal hysteresis ([`HYSTERESIS`]: the fitted rubber the
    /// hysteretic runs step), on a 0.05 Hz grid; modes are its damped modes.
    #[serde(deserialize_with = "mountsim_model::json::nans_if_null")]
    pub exact_hysteresis: Vec<f64>,
    /// From the recorded runs with the causal hysteresis.
    #[serde(deserialize_with = "mountsim_model::json::nans_if_null")]
    pub simulated_hysteresis: Vec<f64>,
    pub unit: String,
}

/// One resonance peak of a model's transmitted force under each damping: the ideal structural
/// η (non-causal, frequency domain only), viscous dashpots (the paper's multibody setting) and
/// the causal hysteresis, exact and simulated. Each entry is `[frequency Hz, height dB]`, empty
/// where no peak was found.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PeakRow {
    pub model: String,
    /// `total.force.z` and the like.
    pub output: String,
    /// `rigid-body` or `mount`.
    pub kind: String,
    #[serde(deserialize_with = "mountsim_model::json::nans_if_null")]
    pub structural: Vec<f64>,
    #[serde(deserialize_with = "mountsim_model::json::nans_if_null")]
    pub viscous: Vec<f64>,
    #[serde(deserialize_with = "mountsim_model::json::nans_if_null")]
    pub simulated_viscous: Vec<f64>,
    #[serde(deserialize_with = "mountsim_model::json::nans_if_null")]
    pub hysteresis: Vec<f64>,
    #[serde(deserialize_with = "mountsim_model::json::nans_if_null")]
    pub simulated_hysteresis: Vec<f64>,
}

/// Everything `paper` produced.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PaperSummary {
    pub engine: String,
    pub chirp_s: f64,
    pub nperseg: usize,
    pub resolution_hz: f64,
    pub quantities: Vec<Quantity>,
    /// Rigid-body and mount peaks under the three dampings, side by side.
    pub peaks: Vec<PeakRow>,
    pub figures: Vec<String>,
}

/// The damping a time-domain run steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Setting {
    /// The launch configs' dashpots, as the paper's multibody software had to.
    Viscous,
    /// [`HYSTERESIS`] on every bushing.
    Hysteresis,
}

impl Setting {
    const BOTH: [Setting; 2] = [Setting::Viscous, Setting::Hysteresis];

    /// The bag folder of `model`'s run.
    fn bag(self, model: &str) -> String {
        match self {
            Setting::Viscous => model.to_string(),
            Setting::Hysteresis => format!("{model}_hysteresis"),
        }
    }
}

/// The causal hysteresis of the hysteretic runs: each bushing's η held over 5–2000 Hz, its
/// stiffness the storage at 650 Hz (the mount resonances), as in the `b0h` launch config.
pub const HYSTERESIS: Hysteresis = Hysteresis {
    band_hz: [5.0, 2000.0],
    reference_hz: Some(650.0),
};

/// Where a model's rigid-body and mount peaks are looked for, Hz.
const RIGID_BODY_BAND: [f64; 2] = [5.0, 150.0];
const MOUNT_BAND: [f64; 2] = [300.0, 1000.0];

fn config_for(name: &str, chirp_s: f64) -> Result<Config, PaperError> {
    let mut config = builtin(name)
        .ok_or_else(|| model_error(name, "not a built-in model"))?
        .map_err(|e| model_error(name, e))?;
    for e in &mut config.excitation {
        if let Signal::Chirp { duration_s, .. } = &mut e.signal {
            *duration_s = chirp_s;
        }
    }
    Ok(config)
}

/// The frequency of the largest peak of `magnitude` inside [lo, hi].
fn peak_in(frequencies: &[f64], magnitude: &[f64], lo: f64, hi: f64) -> Option<f64> {
    highest_peak_in(frequencies, magnitude, DEFAULT_PROMINENCE_DB, [lo, hi]).map(|p| p.frequency_hz)
}

/// The `count` largest peaks in [lo, hi], ascending in frequency.
fn top_peaks(frequencies: &[f64], magnitude: &[f64], lo: f64, hi: f64, count: usize) -> Vec<f64> {
    let mut found = peaks_in(frequencies, magnitude, DEFAULT_PROMINENCE_DB, [lo, hi]);
    found.sort_by(|a, b| b.magnitude.total_cmp(&a.magnitude));
    let mut f: Vec<f64> = found.iter().take(count).map(|p| p.frequency_hz).collect();
    f.sort_by(f64::total_cmp);
    f
}

/// The values of `v` at the `frequencies` inside [lo, hi].
fn in_band(frequencies: &[f64], v: &[f64], lo: f64, hi: f64) -> Vec<f64> {
    lines_in(frequencies, lo, hi)
        .iter()
        .filter_map(|&k| v.get(k).copied())
        .collect()
}

/// Bands of `a` below `b` clipped to [lo, hi].
fn bands_in(frequencies: &[f64], a: &[f64], b: &[f64], lo: f64, hi: f64) -> Vec<Band> {
    let pick = |v: &[f64]| in_band(frequencies, v, lo, hi);
    bands_below(&pick(frequencies), &pick(a), &pick(b))
}

/// The widest band, as [from, to, width].
fn widest(bands: &[Band]) -> Vec<f64> {
    bands
        .iter()
        .max_by(|x, y| x.width_hz().total_cmp(&y.width_hz()))
        .map(|b| vec![b.from_hz, b.to_hz, b.width_hz()])
        .unwrap_or_default()
}

fn total_width(bands: &[Band]) -> f64 {
    bands.iter().map(Band::width_hz).sum()
}

/// The band containing `f`, as [from, to, width].
fn band_around(bands: &[Band], f: f64) -> Vec<f64> {
    bands
        .iter()
        .find(|b| b.from_hz <= f && f <= b.to_hz)
        .map(|b| vec![b.from_hz, b.to_hz, b.width_hz()])
        .unwrap_or_default()
}

fn max_db(v: &[f64]) -> f64 {
    to_db(v.iter().copied().fold(0.0, f64::max))
}

/// Runs, records, analyses and draws everything; `progress(model, done, total)` after each run.
pub fn reproduce(
    options: &PaperOptions,
    mut progress: impl FnMut(&str, usize, usize),
) -> Result<PaperSummary, PaperError> {
    let out = &options.out;
    check_output(out, options.overwrite)?;
    std::fs::create_dir_all(out.join("bags")).map_err(io(out))?;
    let r = simulate(options, &mut progress)?;
    let mut figures = response_figures(&r, options)?;
    figures.push(damping_figure(&r, options)?);
    let summary = PaperSummary {
        engine: options.engine.name().to_string(),
        chirp_s: options.chirp_s,
        nperseg: options.nperseg,
        resolution_hz: r.grid().get(1).copied().unwrap_or(0.0),
        quantities: quantities(&r),
        peaks: peak_rows(&r),
        figures,
    };
    let path = out.join("summary.md");
    std::fs::write(&path, summary.to_markdown()).map_err(io(&path))?;
    let path = out.join("summary.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&summary).unwrap_or_default(),
    )
    .map_err(io(&path))?;
    Ok(summary)
}

/// Every response the summary reads, by model, output and damping.
struct Results {
    /// The exact model's grid, 1–1000 Hz in 0.05 Hz steps.
    fine: Vec<f64>,
    /// The runs' H1 and the exact ZOH response on the runs' grid, by (model, output, damping).
    responses: BTreeMap<(String, String, Setting), Response>,
    /// The exact |H| on `fine` by (model, output, `structural` | `viscous` | `hysteresis`).
    analytic: BTreeMap<(String, String, &'static str), Vec<f64>>,
    linear_models: BTreeMap<(String, Setting), LinearModel>,
}

impl Results {
    fn run(&self, model: &str, output: &str, setting: Setting) -> &Response {
        &self.responses[&(model.to_string(), output.to_string(), setting)]
    }

    /// The run with the launch configs' (viscous) damping.
    fn measured(&self, model: &str, output: &str) -> &Response {
        self.run(model, output, Setting::Viscous)
    }

    fn exact(&self, model: &str, output: &str, damping: &'static str) -> &[f64] {
        &self.analytic[&(model.to_string(), output.to_string(), damping)]
    }

    /// The undamped modes, Hz.
    fn modes(&self, model: &str) -> Vec<f64> {
        self.linear_models[&(model.to_string(), Setting::Viscous)]
            .modes()
            .map(|v| v.iter().map(|x| x.frequency_hz).collect())
            .unwrap_or_default()
    }

    /// The damped modes of the hysteretic system, Hz.
    fn damped_modes(&self, model: &str) -> Vec<f64> {
        self.linear_models[&(model.to_string(), Setting::Hysteresis)]
            .damped_modes()
            .map(|v| v.iter().map(|x| x.frequency_hz).collect())
            .unwrap_or_default()
    }

    /// The runs' frequency grid (Welch's), Hz.
    fn grid(&self) -> &[f64] {
        &self.measured("a0", "force.z").frequencies_hz
    }
}

/// An I/O error on `path`.
fn io(path: &Path) -> impl FnOnce(std::io::Error) -> PaperError {
    let path = path.to_path_buf();
    move |source| PaperError::Io { path, source }
}

/// Runs every model under both dampings, recording each run, and computes what the summary
/// reads: the runs' H1 beside the exact response on their grid, and the exact model on the fine
/// grid under each damping.
fn simulate(
    options: &PaperOptions,
    progress: &mut dyn FnMut(&str, usize, usize),
) -> Result<Results, PaperError> {
    let out = &options.out;
    let fine = frequency_grid(1.0, 1000.0, 0.05).expect("a fixed, valid grid");
    let stop = AtomicBool::new(false);

    // Measured and exact responses per (model, output, damping of the run).
    let mut responses: BTreeMap<(String, String, Setting), Response> = BTreeMap::new();
    let mut analytic: BTreeMap<(String, String, &'static str), Vec<f64>> = BTreeMap::new();
    let mut linear_models: BTreeMap<(String, Setting), LinearModel> = BTreeMap::new();
    let runs = MODELS.len() * Setting::BOTH.len();
    for (i, (name, input)) in MODELS.iter().enumerate() {
        let viscous = config_for(name, options.chirp_s)?;
        let hysteretic = viscous.hysteretic(HYSTERESIS);
        let input: Component = input.parse().map_err(|e| model_error(name, e))?;
        for (j, (setting, config)) in Setting::BOTH
            .into_iter()
            .zip([&viscous, &hysteretic])
            .enumerate()
        {
            let bag_dir = out.join("bags").join(setting.bag(name));
            OfflineRun {
                config,
                engine: options.engine,
                substeps: Some(config.simulation.substeps),
                duration_s: options.chirp_s + options.tail_s,
                record: Some(&bag_dir),
                overwrite: options.overwrite,
            }
            .run(&stop, |_, _| {})
            .map_err(|e| model_error(name, e))?;
            progress(name, 2 * i + j + 1, runs);
            let bag = Bag::open(&bag_dir).map_err(|e| model_error(name, e))?;
            for output in ["force.z", "force.y"] {
                let component: Component = output.parse().map_err(|e| model_error(name, e))?;
                let sensor: Sensor = format!("total.{output}")
                    .parse()
                    .map_err(|e| model_error(name, e))?;
                let result = welch_from_bag(
                    &bag,
                    Some(&BagSignal {
                        topic: EXCITATION_APPLIED.into(),
                        frame_id: None,
                        component: input,
                    }),
                    &BagSignal {
                        topic: TOTAL_FORCE.into(),
                        frame_id: None,
                        component,
                    },
                    options.nperseg,
                    mountsim_bag::bag::ReadMode::Strict,
                )
                .map_err(|e| model_error(name, e))?;
                let s = result.spectra;
                let (exact, _) = exact_response(
                    config,
                    config.simulation.rate_hz,
                    &input.into(),
                    &sensor,
                    TOTAL_FORCE,
                    &s.frequencies_hz,
                )
                .map_err(|e| model_error(name, e))?;
                responses.insert(
                    (name.to_string(), output.to_string(), setting),
                    Response {
                        measured: s.h1.iter().map(|h| h.norm()).collect(),
                        exact,
                        frequencies_hz: s.frequencies_hz,
                    },
                );
            }
            linear_models.insert((name.to_string(), setting), LinearModel::new(config));
        }
        for output in ["force.z", "force.y"] {
            let sensor: Sensor = format!("total.{output}")
                .parse()
                .map_err(|e| model_error(name, e))?;
            for (setting, damping, label) in [
                (Setting::Viscous, Damping::Structural, "structural"),
                (Setting::Viscous, Damping::Viscous, "viscous"),
                (Setting::Hysteresis, Damping::Model, "hysteresis"),
            ] {
                let frf = linear_models[&(name.to_string(), setting)]
                    .frf(&input.into(), &sensor, &fine, damping)
                    .map_err(|e| model_error(name, e))?;
                analytic.insert(
                    (name.to_string(), output.to_string(), label),
                    frf.magnitude(),
                );
            }
        }
    }

    Ok(Results {
        fine,
        responses,
        analytic,
        linear_models,
    })
}

/// The quantities the paper quotes, beside the exact model and the runs.
fn quantities(r: &Results) -> Vec<Quantity> {
    let fine = &r.fine;
    let grid = r.grid();
    let run = |m: &str, o: &str, setting: Setting| r.run(m, o, setting);
    let exact = |m: &str, o: &str, d: &'static str| r.exact(m, o, d);
    let modes = |m: &str| r.modes(m);
    let damped_modes = |m: &str| r.damped_modes(m);
    let mut quantities = Vec::new();
    let mut add = |key: &str,
                   description: &str,
                   paper: &str,
                   unit: &str,
                   exact: [Vec<f64>; 3],
                   simulated: [Vec<f64>; 2]| {
        let [exact_structural, exact_viscous, exact_hysteresis] = exact;
        let [simulated, simulated_hysteresis] = simulated;
        quantities.push(Quantity {
            key: key.into(),
            description: description.into(),
            paper: paper.into(),
            exact_structural,
            exact_viscous,
            simulated,
            exact_hysteresis,
            simulated_hysteresis,
            unit: unit.into(),
        })
    };
    // A quantity of the exact model under each damping (structural, viscous, hysteresis), and of
    // the runs under each of theirs (viscous, hysteresis).
    let all =
        |f: &dyn Fn(&'static str) -> Vec<f64>| [f("structural"), f("viscous"), f("hysteresis")];
    let runs = |f: &dyn Fn(Setting) -> Vec<f64>| [f(Setting::Viscous), f(Setting::Hysteresis)];
    // The widest band of `a` below `b` within [lo, hi]: exact on the fine grid, and in the runs.
    let exact_band = |a: &str, b: &str, output: &str, lo: f64, hi: f64| {
        all(&|d| {
            widest(&bands_in(
                fine,
                exact(a, output, d),
                exact(b, output, d),
                lo,
                hi,
            ))
        })
    };
    let run_band = |a: &str, b: &str, output: &str, lo: f64, hi: f64| {
        runs(&|setting| {
            widest(&bands_in(
                grid,
                &run(a, output, setting).measured,
                &run(b, output, setting).measured,
                lo,
                hi,
            ))
        })
    };

    // A0: drive-unit and mount modes (undamped with structural or viscous damping; the damped
    // modes of the hysteretic system, which the Kramers–Kronig storage drop moves down).
    let (a0m, a0d) = (modes("a0"), damped_modes("a0"));
    let tail = |v: &[f64]| v.get(1..).unwrap_or_default().to_vec();
    add(
        "a0_drive_unit_mode",
        "A0 drive-unit mode",
        "29.7",
        "Hz",
        [
            vec![a0m[0]],
            vec![a0m[0]],
            a0d.first().copied().into_iter().collect(),
        ],
        runs(&|setting| {
            let r = run("a0", "force.z", setting);
            peak_in(&r.frequencies_hz, &r.measured, 10.0, 60.0)
                .into_iter()
                .collect()
        }),
    );
    add(
        "a0_mount_modes",
        "A0 mount modes (one peak in F_T)",
        "≈653",
        "Hz",
        [tail(&a0m), tail(&a0m), tail(&a0d)],
        runs(&|setting| {
            let r = run("a0", "force.z", setting);
            peak_in(&r.frequencies_hz, &r.measured, 500.0, 800.0)
                .into_iter()
                .collect()
        }),
    );
    let (a1m, a1d) = (modes("a1"), damped_modes("a1"));
    add(
        "a1_mount_modes",
        "A1 mount modes after retuning",
        "533 / 923",
        "Hz",
        [tail(&a1m), tail(&a1m), tail(&a1d)],
        runs(&|setting| {
            let r = run("a1", "force.z", setting);
            top_peaks(&r.frequencies_hz, &r.measured, 400.0, 1000.0, 2)
        }),
    );
    add(
        "a1_band",
        "A1 below A0 in transmitted force (from, to, width)",
        "561–812",
        "Hz",
        all(&|d| {
            band_around(
                &bands_below(fine, exact("a1", "force.z", d), exact("a0", "force.z", d)),
                700.0,
            )
        }),
        runs(&|setting| {
            band_around(
                &bands_below(
                    grid,
                    &run("a1", "force.z", setting).measured,
                    &run("a0", "force.z", setting).measured,
                ),
                700.0,
            )
        }),
    );

    // B: 3-point.
    add(
        "b0_peak",
        "B0 mount resonance in total F_z",
        "≈650",
        "Hz",
        all(&|d| {
            peak_in(fine, exact("b0", "force.z", d), 300.0, 1000.0)
                .into_iter()
                .collect()
        }),
        runs(&|setting| {
            let r = run("b0", "force.z", setting);
            peak_in(&r.frequencies_hz, &r.measured, 300.0, 1000.0)
                .into_iter()
                .collect()
        }),
    );
    add(
        "b1_band",
        "B1 below B0 in total F_z within 300–650 Hz (from, to, width)",
        "~300–630",
        "Hz",
        exact_band("b1", "b0", "force.z", 300.0, 650.0),
        run_band("b1", "b0", "force.z", 300.0, 650.0),
    );
    add(
        "b2_band_width",
        "B2 below B0 in total F_z within 300–650 Hz (total width)",
        "none (worse)",
        "Hz",
        all(&|d| {
            vec![total_width(&bands_in(
                fine,
                exact("b2", "force.z", d),
                exact("b0", "force.z", d),
                300.0,
                650.0,
            ))]
        }),
        runs(&|setting| {
            vec![total_width(&bands_in(
                grid,
                &run("b2", "force.z", setting).measured,
                &run("b0", "force.z", setting).measured,
                300.0,
                650.0,
            ))]
        }),
    );

    // C: 4-point.
    let fine_pick = |v: &[f64], lo: f64, hi: f64| in_band(fine, v, lo, hi);
    add(
        "c0_fz_below_b0",
        "C0 total F_z below B0's (peaks over 300–1000 Hz)",
        "noise floor",
        "dB",
        all(&|d| {
            vec![
                max_db(&fine_pick(exact("b0", "force.z", d), 300.0, 1000.0))
                    - max_db(&fine_pick(exact("c0", "force.z", d), 300.0, 1000.0)),
            ]
        }),
        runs(&|setting| {
            let pick = |m: &str| {
                let r = run(m, "force.z", setting);
                in_band(&r.frequencies_hz, &r.measured, 300.0, 1000.0)
            };
            vec![max_db(&pick("b0")) - max_db(&pick("c0"))]
        }),
    );
    add(
        "c1_band",
        "C1 below C0 in total F_y within 300–1000 Hz (from, to, width)",
        "~250 wide",
        "Hz",
        exact_band("c1", "c0", "force.y", 300.0, 1000.0),
        run_band("c1", "c0", "force.y", 300.0, 1000.0),
    );

    quantities
}

/// Rigid-body and mount peaks of each model under each damping, side by side.
fn peak_rows(r: &Results) -> Vec<PeakRow> {
    let fine = &r.fine;
    let run = |m: &str, o: &str, setting: Setting| r.run(m, o, setting);
    let exact = |m: &str, o: &str, d: &'static str| r.exact(m, o, d);
    let mut peak_rows = Vec::new();
    for (model, output) in [
        ("a0", "force.z"),
        ("a1", "force.z"),
        ("b0", "force.z"),
        ("b1", "force.z"),
        ("b2", "force.z"),
        ("c0", "force.y"),
        ("c1", "force.y"),
    ] {
        for (kind, [lo, hi]) in [("rigid-body", RIGID_BODY_BAND), ("mount", MOUNT_BAND)] {
            let highest = |f: &[f64], v: &[f64]| -> Vec<f64> {
                highest_peak_in(f, v, DEFAULT_PROMINENCE_DB, [lo, hi])
                    .map(|p| vec![p.frequency_hz, to_db(p.magnitude)])
                    .unwrap_or_default()
            };
            let exact_peak = |d| highest(fine, exact(model, output, d));
            // Not for the rigid-body peaks: the chirp sweeps past them within the first Welch
            // segment's rising taper while their ring-down fills the segment, so H1 reads them
            // high (A0 with hysteresis: 39.5 dB against the model's 26.1; a 28 Hz sine run gives
            // the model's 25.4). The engines meet the model there in tests/engines.rs.
            let run_peak = |setting| {
                let r = run(model, output, setting);
                if kind == "mount" {
                    highest(&r.frequencies_hz, &r.measured)
                } else {
                    Vec::new()
                }
            };
            peak_rows.push(PeakRow {
                model: model.to_string(),
                output: format!("total.{output}"),
                kind: kind.to_string(),
                structural: exact_peak("structural"),
                viscous: exact_peak("viscous"),
                simulated_viscous: run_peak(Setting::Viscous),
                hysteresis: exact_peak("hysteresis"),
                simulated_hysteresis: run_peak(Setting::Hysteresis),
            });
        }
    }

    peak_rows
}

/// The paper's figures, the runs beside the exact model, and the CSVs behind them; their names.
fn response_figures(r: &Results, options: &PaperOptions) -> Result<Vec<String>, PaperError> {
    let out = &options.out;
    let measured = |m: &str, o: &str| r.measured(m, o);
    let mut figures = Vec::new();
    for PaperFigure {
        file,
        title,
        output,
        models,
        lo,
        hi,
    } in FIGURES
    {
        let mut curves = Vec::new();
        let mut csv = String::from("frequency_hz");
        for m in models {
            let _ = write!(csv, ",{m}_simulated,{m}_exact");
        }
        csv.push('\n');
        let first = measured(models[0], output);
        let rows = lines_in(&first.frequencies_hz, lo, hi);
        for &k in &rows {
            let _ = write!(csv, "{}", first.frequencies_hz[k]);
            for m in models {
                let r = measured(m, output);
                let _ = write!(csv, ",{:e},{:e}", r.measured[k], r.exact[k]);
            }
            csv.push('\n');
        }
        for (color, m) in models.iter().enumerate() {
            let r = measured(m, output);
            let f: Vec<f64> = rows.iter().map(|&k| r.frequencies_hz[k]).collect();
            let db = |v: &[f64]| rows.iter().map(|&k| to_db(v[k])).collect::<Vec<_>>();
            curves.push(
                Curve::new(
                    format!("{} simulated ({})", m.to_uppercase(), options.engine.name()),
                    f.clone(),
                    db(&r.measured),
                )
                .color(color),
            );
            curves.push(
                Curve::new(format!("{} exact", m.to_uppercase()), f, db(&r.exact))
                    .dashed()
                    .color(color),
            );
        }
        let input = if models[0].starts_with('a') {
            "F"
        } else {
            "T_x"
        };
        let figure = Figure {
            x_label: None,
            title: title.to_string(),
            y_label: format!(
                "|total.{output} / {input}| (dB re 1 N/{})",
                if input == "F" { "N" } else { "N·m" }
            ),
            curves,
            log_x: false,
        };
        for ext in ["png", "svg"] {
            figure.write(&out.join(format!("{file}.{ext}")))?;
        }
        let path = out.join(format!("{file}.csv"));
        std::fs::write(&path, csv).map_err(io(&path))?;
        figures.push(file.to_string());
    }

    Ok(figures)
}

/// B0 under the three dampings: the exact model on the fine grid (the largest value of each
/// 0.5 Hz, so a viscous rigid-body peak 0.08 Hz wide is drawn at its height), and the runs above
/// the rigid-body band. Returns the figure's name.
fn damping_figure(r: &Results, options: &PaperOptions) -> Result<String, PaperError> {
    let out = &options.out;
    let fine = &r.fine;
    let run = |m: &str, o: &str, setting: Setting| r.run(m, o, setting);
    let exact = |m: &str, o: &str, d: &'static str| r.exact(m, o, d);
    let (model, output) = ("b0", "force.z");
    let envelope = |v: &[f64]| -> (Vec<f64>, Vec<f64>) {
        fine.chunks(10)
            .zip(v.chunks(10))
            .filter(|(f, _)| f[0] >= RIGID_BODY_BAND[0])
            .map(|(f, v)| {
                let (k, x) = v
                    .iter()
                    .enumerate()
                    .max_by(|a, b| a.1.total_cmp(b.1))
                    .expect("chunks are not empty");
                (f[k], to_db(*x))
            })
            .unzip()
    };
    let mut curves = Vec::new();
    let mut csv = String::from("frequency_hz,structural_exact,viscous_exact,hysteresis_exact\n");
    for (k, f) in fine.iter().enumerate() {
        let _ = writeln!(
            csv,
            "{f},{:e},{:e},{:e}",
            exact(model, output, "structural")[k],
            exact(model, output, "viscous")[k],
            exact(model, output, "hysteresis")[k]
        );
    }
    for (color, (label, d)) in [
        ("ideal structural η (non-causal), exact", "structural"),
        ("viscous, exact", "viscous"),
        ("causal hysteresis, exact", "hysteresis"),
    ]
    .into_iter()
    .enumerate()
    {
        let (f, db) = envelope(exact(model, output, d));
        curves.push(Curve::new(label, f, db).dashed().color(color));
    }
    for (color, (label, setting)) in [
        ("viscous", Setting::Viscous),
        ("causal hysteresis", Setting::Hysteresis),
    ]
    .into_iter()
    .enumerate()
    {
        let r = run(model, output, setting);
        let (f, db): (Vec<f64>, Vec<f64>) = r
            .frequencies_hz
            .iter()
            .zip(&r.measured)
            // Above the rigid-body band only: below it a chirp's H1 is biased (see the peaks).
            .filter(|(f, _)| **f >= RIGID_BODY_BAND[1] && **f <= 1000.0)
            .map(|(f, m)| (*f, to_db(*m)))
            .unzip();
        curves.push(
            Curve::new(
                format!("{label}, simulated ({})", options.engine.name()),
                f,
                db,
            )
            .color(color + 1),
        );
    }
    let figure = Figure {
        x_label: None,
        title: "B0 total F_z under three dampings: ideal structural, viscous, causal hysteresis"
            .to_string(),
        y_label: "|total.force.z / T_x| (dB re 1 N/N·m)".to_string(),
        curves,
        log_x: false,
    };
    for ext in ["png", "svg"] {
        figure.write(&out.join(format!("{DAMPING_FIGURE}.{ext}")))?;
    }
    let path = out.join(format!("{DAMPING_FIGURE}.csv"));
    std::fs::write(&path, csv).map_err(io(&path))?;
    Ok(DAMPING_FIGURE.to_string())
}

/// The first line of summary.md: how an earlier run's summary is told from someone else's.
const SUMMARY_HEADING: &str = "# The paper's numbers, reproduced from simulated runs";

/// Whether `out`'s summary.md and summary.json, where present, are ones [`reproduce`] wrote.
fn summaries_are_ours(out: &Path) -> bool {
    let read = |name: &str| mountsim_model::config::read_text_file(&out.join(name), 1 << 22);
    let markdown = !out.join("summary.md").exists()
        || read("summary.md").is_ok_and(|t| t.lines().next() == Some(SUMMARY_HEADING));
    let json = !out.join("summary.json").exists()
        || read("summary.json").is_ok_and(|t| {
            serde_json::from_str::<serde_json::Value>(&t).is_ok_and(|v| {
                ["engine", "chirp_s", "nperseg", "quantities", "figures"]
                    .iter()
                    .all(|k| v.get(k).is_some())
            })
        });
    markdown && json
}

/// The figure of B0 under the three dampings.
const DAMPING_FIGURE: &str = "damping_b0_fz";

/// What [`reproduce`] writes in its output folder.
fn written_here(name: &str) -> bool {
    matches!(name, "bags" | "summary.md" | "summary.json")
        || FIGURES
            .iter()
            .map(|f| f.file)
            .chain([DAMPING_FIGURE])
            .any(|file| {
                ["png", "svg", "csv"]
                    .iter()
                    .any(|ext| name == format!("{file}.{ext}"))
            })
}

/// `out` may be missing, empty, or hold only an earlier run's files (replaced when `overwrite`):
/// a file of someone else's that happens to be called summary.md is never written over.
fn check_output(out: &Path, overwrite: bool) -> Result<(), PaperError> {
    let refuse = |why: String| PaperError::Output {
        path: out.to_path_buf(),
        why,
    };
    let entries = match std::fs::read_dir(out) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(PaperError::Io {
                path: out.to_path_buf(),
                source,
            })
        }
    };
    let mut names = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|source| PaperError::Io {
            path: out.to_path_buf(),
            source,
        })?;
        names.push(entry.file_name().to_string_lossy().into_owned());
    }
    names.sort();
    let foreign: Vec<&String> = names.iter().filter(|n| !written_here(n)).collect();
    if !foreign.is_empty() {
        let shown: Vec<String> = foreign.iter().take(5).map(|n| format!("`{n}`")).collect();
        return Err(refuse(format!(
            "holds {} that this command does not write ({}{}); give it an empty or a new folder",
            if foreign.len() == 1 {
                "a file"
            } else {
                "files"
            },
            shown.join(", "),
            if foreign.len() > 5 { ", …" } else { "" }
        )));
    }
    if !summaries_are_ours(out) {
        return Err(refuse(
            "holds a summary.md or summary.json that this command did not write; give it an \
             empty or a new folder"
                .into(),
        ));
    }
    if !names.is_empty() && !overwrite {
        return Err(refuse(
            "holds an earlier run, and replacing it was not asked for".into(),
        ));
    }
    Ok(())
}

fn cell(values: &[f64], unit: &str) -> String {
    // + 0.0 turns a −0.0 (an empty band's width) into 0.0.
    let values: Vec<f64> = values.iter().map(|v| v + 0.0).collect();
    match values.as_slice() {
        [] => "—".to_string(),
        [one] => format!("{one:.1} {unit}"),
        [from, to, width] if unit == "Hz" => format!("{from:.1}–{to:.1} ({width:.1} wide)"),
        many => {
            many.iter()
                .map(|v| format!("{v:.1}"))
                .collect::<Vec<_>>()
                .join(" / ")
                + &format!(" {unit}")
        }
    }
}

impl PaperSummary {
    pub fn to_markdown(&self) -> String {
        let mut md = String::new();
        let _ = writeln!(md, "{SUMMARY_HEADING}\n");
        let _ = writeln!(
            md,
            "Each model driven by a {} s 1–1000 Hz chirp through the **{}** engine at 4 kHz, twice: with the \
             launch configs' viscous dashpots (c = 112 N·s/m ≈ η k / ω at 600 Hz: the setting the paper's \
             multibody software was limited to) and with the causal hysteresis (η = 0.05 held over {}–{} Hz \
             by a fitted Prony model, k' = k at {} Hz). Each run is recorded as a bag and its H1 taken from the \
             bag (Welch, {} samples per segment, {:.3} Hz resolution). \"Exact\" is the linear reference on a \
             0.05 Hz grid: with the paper's ideal structural damping (η = 0.05, non-causal: frequency domain \
             only), with the viscous dashpots, and with the fitted hysteresis the runs step.\n",
            self.chirp_s,
            self.engine,
            HYSTERESIS.band_hz[0],
            HYSTERESIS.band_hz[1],
            HYSTERESIS.reference(),
            self.nperseg,
            self.resolution_hz
        );
        let _ = writeln!(
            md,
            "| quantity | paper | exact (η) | exact (viscous) | simulated (viscous) | exact (hysteresis) | simulated (hysteresis) |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|");
        for q in &self.quantities {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} |",
                q.description,
                q.paper,
                cell(&q.exact_structural, &q.unit),
                cell(&q.exact_viscous, &q.unit),
                cell(&q.simulated, &q.unit),
                cell(&q.exact_hysteresis, &q.unit),
                cell(&q.simulated_hysteresis, &q.unit)
            );
        }
        let _ = writeln!(
            md,
            "\n## Peaks under the three dampings\n\nThe highest peak of each model's transmitted force \
             in {}–{} Hz (rigid-body) and {}–{} Hz (mount), as frequency and height (dB re 1 N per unit \
             input). Viscous dashpots tuned near the mount resonance leave the rigid-body modes almost \
             undamped; the causal hysteresis holds the loss factor at both, its peaks a few per cent \
             lower in frequency than the ideal η's (the storage stiffness a causal constant loss factor \
             must lose below `reference_hz`). The runs' rigid-body peaks are not measured: a chirp \
             passes them inside the first Welch segment's taper, which biases H1 there.\n",
            RIGID_BODY_BAND[0], RIGID_BODY_BAND[1], MOUNT_BAND[0], MOUNT_BAND[1]
        );
        let _ = writeln!(
            md,
            "| model | output | peak | ideal η (exact) | viscous (exact) | viscous (simulated) | hysteresis (exact) | hysteresis (simulated) |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
        let peak = |v: &[f64]| match v {
            [f, db] => format!("{f:.1} Hz, {db:.1} dB"),
            _ => "—".to_string(),
        };
        for p in &self.peaks {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                p.model.to_uppercase(),
                p.output,
                p.kind,
                peak(&p.structural),
                peak(&p.viscous),
                peak(&p.simulated_viscous),
                peak(&p.hysteresis),
                peak(&p.simulated_hysteresis)
            );
        }
        let _ = writeln!(
            md,
            "\nFigures: {}.",
            self.figures
                .iter()
                .map(|f| format!("`{f}.png`"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        md
    }
}
