//! Design studies on the exact linear reference: vary configuration values (mount masses, stiffness,
//! positions) over a grid, and measure for each design how wide a band it isolates better than the
//! baseline and how high its worst peak is. Designs are evaluated in parallel over the cores.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::spectrum::{bands_below, to_db};
use mountsim_model::config::{Config, ConfigError, Input};
use mountsim_model::linear::{frequency_grid, Damping, LinearError, LinearModel};
use mountsim_model::sensor::Sensor;

/// One varied value: a path into the configuration and the values it takes.
#[derive(Debug, Clone, PartialEq)]
pub struct Variation {
    /// Dotted path; list elements by `name` or index: `mounts.mount_1.mass`,
    /// `mounts.mount_2.base_bushing.stiffness.z`, `mounts.0.position.2`.
    pub path: String,
    pub values: Vec<f64>,
}

/// A variation written wrong: its text, and what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{text}`: {problem}")]
pub struct VariationError {
    pub text: String,
    pub problem: VariationProblem,
}

/// What is wrong with a variation's text.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VariationProblem {
    #[error("expected PATH=LO..HI:N or PATH=V1,V2,…")]
    Form,
    #[error("expected LO..HI:N")]
    Range,
    #[error("`{0}` is not a number")]
    NotANumber(String),
    #[error("`{0}` is not a count")]
    NotACount(String),
    #[error("need at least 2 values")]
    TooFew,
    #[error("{0} values, more than the limit of {limit} designs", limit = MAX_DESIGNS)]
    TooMany(usize),
    #[error("needs a path and finite values")]
    Incomplete,
}

impl std::str::FromStr for Variation {
    type Err = VariationError;

    /// `PATH=LO..HI:N` (N evenly spaced values, ends included) or `PATH=V1,V2,…`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let wrong = |problem| VariationError {
            text: s.to_string(),
            problem,
        };
        let (path, spec) = s
            .split_once('=')
            .ok_or_else(|| wrong(VariationProblem::Form))?;
        let number = |t: &str| {
            t.trim()
                .parse::<f64>()
                .map_err(|_| wrong(VariationProblem::NotANumber(t.into())))
        };
        let values = if let Some((range, n)) = spec.split_once(':') {
            let (lo, hi) = range
                .split_once("..")
                .ok_or_else(|| wrong(VariationProblem::Range))?;
            let (lo, hi) = (number(lo)?, number(hi)?);
            let n: usize = n
                .trim()
                .parse()
                .map_err(|_| wrong(VariationProblem::NotACount(n.into())))?;
            if n < 2 {
                return Err(wrong(VariationProblem::TooFew));
            }
            if n > MAX_DESIGNS {
                return Err(wrong(VariationProblem::TooMany(n)));
            }
            (0..n)
                .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
                .collect()
        } else {
            spec.split(',').map(number).collect::<Result<Vec<_>, _>>()?
        };
        if path.trim().is_empty() || values.iter().any(|v| !v.is_finite()) {
            return Err(wrong(VariationProblem::Incomplete));
        }
        Ok(Variation {
            path: path.trim().to_string(),
            values,
        })
    }
}

/// What is measured.
#[derive(Debug, Clone)]
pub struct Study {
    pub input: Input,
    pub output: Sensor,
    pub band: [f64; 2],
    pub step_hz: f64,
    pub damping: Damping,
    /// Vary all parameters together (equal counts) instead of over their full grid.
    pub linked: bool,
}

/// One evaluated design.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Design {
    /// The varied values, in the order of the variations.
    pub values: Vec<f64>,
    /// The widest band inside the study band where this design is below the baseline, Hz.
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub band_from_hz: f64,
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub band_to_hz: f64,
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub band_width_hz: f64,
    /// The highest |H| inside the study band, dB.
    #[serde(deserialize_with = "mountsim_model::json::nan_if_null")]
    pub peak_db: f64,
    /// Why the design could not be evaluated (an invalid configuration), if so.
    pub error: Option<String>,
}

/// Why a study could not run.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("varying `{path}`: {reason}")]
    Path { path: String, reason: PathError },
    /// A design's configuration is not one a file could hold.
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("the exact model: {0}")]
    Model(#[from] LinearError),
    #[error("{0}")]
    Invalid(String),
}

/// Why a variation's path names no number in the configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PathError {
    #[error("no field `{0}`")]
    NoField(String),
    #[error("no list element `{0}`")]
    NoElement(String),
    #[error("`{0}` is below a number")]
    BelowANumber(String),
    #[error("does not name a number")]
    NotANumber,
    #[error("a non-finite value")]
    NotFinite,
}

/// Sets `value` at a dotted path in the configuration's value tree.
fn set_path(root: &mut Value, path: &str, value: f64) -> Result<(), PathError> {
    let mut node = root;
    for segment in path.split('.') {
        node = match node {
            Value::Object(map) => map
                .get_mut(segment)
                .ok_or_else(|| PathError::NoField(segment.into()))?,
            Value::Array(items) => {
                let index = match segment.parse::<usize>() {
                    Ok(i) => Some(i),
                    Err(_) => items
                        .iter()
                        .position(|item| item.get("name").and_then(Value::as_str) == Some(segment)),
                };
                index
                    .and_then(|i| items.get_mut(i))
                    .ok_or_else(|| PathError::NoElement(segment.into()))?
            }
            _ => return Err(PathError::BelowANumber(segment.into())),
        };
    }
    if !node.is_number() {
        return Err(PathError::NotANumber);
    }
    *node = serde_json::Number::from_f64(value)
        .map(Value::Number)
        .ok_or(PathError::NotFinite)?;
    Ok(())
}

/// The configuration as a value tree to edit.
fn value_tree(config: &Config) -> Result<Value, SweepError> {
    serde_json::to_value(config).map_err(|e| SweepError::Invalid(e.to_string()))
}

/// The baseline with the variations' values applied, validated like a file.
pub fn apply(
    baseline: &Config,
    variations: &[Variation],
    values: &[f64],
) -> Result<Config, SweepError> {
    let mut tree = value_tree(baseline)?;
    for (v, x) in variations.iter().zip(values) {
        set_path(&mut tree, &v.path, *x).map_err(|reason| SweepError::Path {
            path: v.path.clone(),
            reason,
        })?;
    }
    // JSON is YAML: the edited tree is validated exactly as a file would be.
    let text = serde_json::to_string(&tree).map_err(|e| SweepError::Invalid(e.to_string()))?;
    Ok(LinearModel::config_from_yaml(&text, "design")?)
}

/// The most designs one study evaluates (each is an exact frequency response).
pub const MAX_DESIGNS: usize = 100_000;

/// Every design point: the full grid, or the variations side by side when linked.
fn design_points(variations: &[Variation], linked: bool) -> Result<Vec<Vec<f64>>, SweepError> {
    let count = if linked {
        variations[0].values.len()
    } else {
        variations
            .iter()
            .try_fold(1usize, |n, v| n.checked_mul(v.values.len()))
            .unwrap_or(usize::MAX)
    };
    if count > MAX_DESIGNS {
        return Err(SweepError::Invalid(format!(
            "{} designs, more than the limit of {MAX_DESIGNS}",
            if count == usize::MAX {
                "too many to count".to_string()
            } else {
                count.to_string()
            }
        )));
    }
    if linked {
        let n = variations[0].values.len();
        if variations.iter().any(|v| v.values.len() != n) {
            return Err(SweepError::Invalid(
                "linked variations need the same number of values each".into(),
            ));
        }
        return Ok((0..n)
            .map(|i| variations.iter().map(|v| v.values[i]).collect())
            .collect());
    }
    let mut points = vec![Vec::new()];
    for v in variations {
        points = points
            .into_iter()
            .flat_map(|p| v.values.iter().map(move |x| [p.clone(), vec![*x]].concat()))
            .collect();
    }
    Ok(points)
}

/// Evaluates every design against the baseline, in parallel.
pub fn sweep(
    baseline: &Config,
    variations: &[Variation],
    study: &Study,
) -> Result<Vec<Design>, SweepError> {
    if variations.is_empty() {
        return Err(SweepError::Invalid(
            "nothing to vary: give at least one variation".into(),
        ));
    }
    let [lo, hi] = study.band;
    let grid = frequency_grid(lo, hi, study.step_hz)
        .map_err(|e| SweepError::Invalid(format!("the band: {e}")))?;
    if grid.len() < 2 {
        return Err(SweepError::Invalid(format!(
            "the band {lo}–{hi} Hz with step {} Hz is an empty grid",
            study.step_hz
        )));
    }
    // Paths are checked once on the baseline, so a typo is one clear error rather than N failures.
    for v in variations {
        let mut tree = value_tree(baseline)?;
        set_path(&mut tree, &v.path, v.values[0]).map_err(|reason| SweepError::Path {
            path: v.path.clone(),
            reason,
        })?;
    }
    let response = |config: &Config| -> Result<Vec<f64>, SweepError> {
        Ok(LinearModel::new(config)
            .frf(&study.input, &study.output, &grid, study.damping)?
            .magnitude())
    };
    let reference = response(baseline)?;
    let points = design_points(variations, study.linked)?;
    Ok(points
        .into_par_iter()
        .map(|values| {
            let evaluated = apply(baseline, variations, &values).and_then(|c| response(&c));
            match evaluated {
                Ok(magnitude) => {
                    let widest = bands_below(&grid, &magnitude, &reference)
                        .into_iter()
                        .max_by(|a, b| a.width_hz().total_cmp(&b.width_hz()));
                    let peak = magnitude.iter().copied().fold(0.0, f64::max);
                    Design {
                        values,
                        band_from_hz: widest.map_or(f64::NAN, |b| b.from_hz),
                        band_to_hz: widest.map_or(f64::NAN, |b| b.to_hz),
                        band_width_hz: widest.map_or(0.0, |b| b.width_hz()),
                        peak_db: to_db(peak),
                        error: None,
                    }
                }
                Err(error) => Design {
                    values,
                    band_from_hz: f64::NAN,
                    band_to_hz: f64::NAN,
                    band_width_hz: 0.0,
                    peak_db: f64::NAN,
                    error: Some(error.to_string()),
                },
            }
        })
        .collect())
}

/// Which number makes a design best.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    /// The widest improved-isolation band.
    Band,
    /// The lowest worst peak.
    Peak,
}

impl Metric {
    /// What the metric reads of a design: Hz of improved band, or dB of worst peak.
    pub fn of(self, design: &Design) -> f64 {
        match self {
            Metric::Band => design.band_width_hz,
            Metric::Peak => design.peak_db,
        }
    }

    /// Its name and unit, e.g. for an axis.
    pub fn label(self) -> (&'static str, &'static str) {
        match self {
            Metric::Band => ("widest improved band", "Hz"),
            Metric::Peak => ("worst peak", "dB"),
        }
    }
}

/// A study and every design it evaluated: what `mountsim sweep` prints as text, JSON or CSV.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepReport {
    /// The baseline configuration's name.
    pub baseline: String,
    pub input: String,
    pub output: String,
    /// The study band, Hz.
    pub band_hz: [f64; 2],
    pub step_hz: f64,
    pub damping: String,
    /// The varied values' paths, in the order of each design's `values`, and their units.
    pub parameters: Vec<String>,
    pub units: Vec<String>,
    pub linked: bool,
    pub metric: Metric,
    pub designs: Vec<Design>,
    /// The index in `designs` of the best valid design by `metric` (`None`: none was valid).
    pub best: Option<usize>,
}

impl SweepReport {
    /// Runs the study ([`sweep`]) and picks the best design by `metric`.
    pub fn run(
        baseline: &Config,
        variations: &[Variation],
        study: &Study,
        metric: Metric,
    ) -> Result<SweepReport, SweepError> {
        let designs = sweep(baseline, variations, study)?;
        let best = best_index(&designs, metric);
        Ok(SweepReport {
            baseline: baseline.name.clone(),
            input: study.input.to_string(),
            output: study.output.to_string(),
            band_hz: study.band,
            step_hz: study.step_hz,
            damping: format!("{:?}", study.damping).to_lowercase(),
            parameters: variations.iter().map(|v| v.path.clone()).collect(),
            units: variations
                .iter()
                .map(|v| unit_of(&v.path).to_string())
                .collect(),
            linked: study.linked,
            metric,
            designs,
            best,
        })
    }

    pub fn best(&self) -> Option<&Design> {
        self.best.and_then(|i| self.designs.get(i))
    }

    /// Designs that could not be evaluated.
    pub fn invalid(&self) -> usize {
        self.designs.iter().filter(|d| d.error.is_some()).count()
    }

    /// Every design as CSV: the varied values, then the band, the worst peak and the error.
    pub fn write_csv(&self, mut out: impl std::io::Write) -> std::io::Result<()> {
        writeln!(
            out,
            "{},band_from_hz,band_to_hz,band_width_hz,peak_db,error",
            self.parameters.join(",")
        )?;
        for d in &self.designs {
            let values: Vec<String> = d.values.iter().map(|v| show_value(*v)).collect();
            writeln!(
                out,
                "{},{},{},{},{},{}",
                values.join(","),
                d.band_from_hz,
                d.band_to_hz,
                d.band_width_hz,
                d.peak_db,
                d.error.as_deref().unwrap_or("").replace(',', ";")
            )?;
        }
        out.flush()
    }
}

/// A parameter value as a person writes it (no binary-fraction noise): `0.30000000000000004` → `0.3`.
pub fn show_value(v: f64) -> String {
    let s = format!("{v:.9}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() || s == "-" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

/// The best evaluated design by `metric`.
pub fn best(designs: &[Design], metric: Metric) -> Option<&Design> {
    best_index(designs, metric).map(|i| &designs[i])
}

fn best_index(designs: &[Design], metric: Metric) -> Option<usize> {
    let valid = designs
        .iter()
        .enumerate()
        .filter(|(_, d)| d.error.is_none());
    let by = |a: &(usize, &Design), b: &(usize, &Design)| metric.of(a.1).total_cmp(&metric.of(b.1));
    match metric {
        Metric::Band => valid.max_by(by),
        Metric::Peak => valid.min_by(by),
    }
    .map(|(i, _)| i)
}

/// The SI unit of a configuration value, from its path (`mounts[0].mass` → kg).
pub fn unit_of(path: &str) -> &'static str {
    let last = path.rsplit('.').next().unwrap_or("");
    let rotational = last.starts_with('r');
    if path.ends_with(".mass") {
        "kg"
    } else if path.contains("inertia") {
        "kg·m²"
    } else if path.contains("stiffness") {
        if rotational {
            "N·m/rad"
        } else {
            "N/m"
        }
    } else if path.contains("damping") {
        if rotational {
            "N·m·s/rad"
        } else {
            "N·s/m"
        }
    } else if path.contains("position") || path.contains("center_of_mass") {
        "m"
    } else if path.contains("orientation") {
        "°"
    } else {
        "-"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_ranges_and_lists() {
        let v: Variation = "mounts.mount_1.mass=0.3..1.7:15".parse().unwrap();
        assert_eq!(v.values.len(), 15);
        assert!((v.values[14] - 1.7).abs() < 1e-12 && (v.values[0] - 0.3).abs() < 1e-12);
        let v: Variation = "mounts.0.position.2=-0.1,0.0".parse().unwrap();
        assert_eq!(v.values, vec![-0.1, 0.0]);
        let problem = |s: &str| s.parse::<Variation>().unwrap_err().problem;
        assert_eq!(problem("mass"), VariationProblem::Form);
        assert_eq!(problem("x=1..2:1"), VariationProblem::TooFew);
        assert_eq!(
            problem("x=1..2"),
            VariationProblem::NotANumber("1..2".into())
        );
        assert_eq!(
            problem("x=1..2:many"),
            VariationProblem::NotACount("many".into())
        );
        assert_eq!(problem("x=1:3"), VariationProblem::Range);
        assert_eq!(
            problem("x=1..2:1000000"),
            VariationProblem::TooMany(1_000_000)
        );
        assert_eq!(problem("=1,2"), VariationProblem::Incomplete);
        assert_eq!(
            "x=1..2:1".parse::<Variation>().unwrap_err().to_string(),
            "`x=1..2:1`: need at least 2 values"
        );
    }

    #[test]
    fn applies_by_name_and_index() {
        let base = mountsim_model::config::builtin("b0").unwrap().unwrap();
        let vars: Vec<Variation> = vec![
            "mounts.mount_2.mass=0.5".parse().unwrap(),
            "mounts.2.position.1=-0.3".parse().unwrap(),
            "mounts.mount_1.base_bushing.stiffness.z=9e6"
                .parse()
                .unwrap(),
        ];
        let c = apply(&base, &vars, &[0.5, -0.3, 9e6]).unwrap();
        assert_eq!(c.mounts[1].mass, 0.5);
        assert_eq!(c.mounts[2].position[1], -0.3);
        assert_eq!(c.mounts[0].base_bushing.stiffness.z, 9e6);
        assert_eq!(
            c.mounts[0].unit_bushing.stiffness.z, 8.4e6,
            "anchors are expanded: one bushing changes"
        );
        let bad: Vec<Variation> = vec!["mounts.mount_9.mass=1".parse().unwrap()];
        assert!(matches!(
            apply(&base, &bad, &[1.0]),
            Err(SweepError::Path { reason: PathError::NoElement(e), .. }) if e == "mount_9"
        ));
        let invalid: Vec<Variation> = vec!["mounts.mount_1.mass=-1".parse().unwrap()];
        let e = apply(&base, &invalid, &[-1.0]).unwrap_err();
        assert!(
            matches!(&e, SweepError::Config(c) if c.fields() == ["mounts[0].mass"]),
            "{e}"
        );
        assert!(e.to_string().contains("positive"), "{e}");
    }
}
