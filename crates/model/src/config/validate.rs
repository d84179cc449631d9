//! Semantic checks of a parsed configuration. Each problem is reported with the field path that holds
//! it (`mounts[1].base_bushing.stiffness.z`) and what is wrong, so a user can fix the file without
//! reading code.

use std::collections::HashSet;
use std::fmt;

use nalgebra::SymmetricEigen;

use super::{Axes6, Bushing, Config, Dof, Excitation, Inertia, Signal};

/// One problem in a configuration: where, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    /// Path of the offending field, e.g. `drive_unit.inertia`.
    pub field: String,
    pub reason: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "field `{}`: {}", self.field, self.reason)
    }
}

/// One problem on the same line as the origin; several, one per line below it.
pub(super) fn join(errors: &[FieldError]) -> String {
    match errors {
        [one] => one.to_string(),
        many => {
            let lines: Vec<String> = many.iter().map(|e| format!("\n  {e}")).collect();
            format!("{} problems:{}", many.len(), lines.concat())
        }
    }
}

/// Names a mount may not take: they are frames or output selectors of their own.
const RESERVED_NAMES: [&str; 3] = ["base", "drive_unit", "total"];

struct Checker {
    errors: Vec<FieldError>,
}

impl Checker {
    fn fail(&mut self, field: impl Into<String>, reason: impl Into<String>) {
        self.errors.push(FieldError {
            field: field.into(),
            reason: reason.into(),
        });
    }

    /// Finite; returns whether it was, so callers skip checks that would only repeat the complaint.
    fn finite(&mut self, field: &str, value: f64) -> bool {
        if value.is_finite() {
            true
        } else {
            self.fail(field, format!("must be a finite number, got {value:?}"));
            false
        }
    }

    fn positive(&mut self, field: &str, value: f64) {
        if self.finite(field, value) && value <= 0.0 {
            self.fail(field, format!("must be positive, got {value:?}"));
        }
    }

    /// A finite value within [lo, hi]: beyond the physical range the exact model's matrices lose
    /// their digits and every later diagnosis would name the wrong cause.
    fn within(&mut self, field: &str, value: f64, lo: f64, hi: f64, unit: &str) {
        if !self.finite(field, value) || (lo..=hi).contains(&value) {
            return;
        }
        let message = if lo > 0.0 && value <= 0.0 {
            format!("must be positive, got {value:?}")
        } else if lo == 0.0 && value < 0.0 {
            format!("must not be negative, got {value:?}")
        } else {
            format!(
                "must lie within {lo:e}–{hi:e} {unit} (the range this model is sound for), got {value:e}"
            )
        };
        self.fail(field, message);
    }

    /// Every component within ±`limit`.
    fn bounded_vector(&mut self, field: &str, values: &[f64], limit: f64, unit: &str) {
        for (i, v) in values.iter().enumerate() {
            self.within(&format!("{field}[{i}]"), *v, -limit, limit, unit);
        }
    }

    fn non_negative(&mut self, field: &str, value: f64) {
        if self.finite(field, value) && value < 0.0 {
            self.fail(field, format!("must not be negative, got {value:?}"));
        }
    }

    fn load_cell(&mut self, field: &str, cell: &super::LoadCell, rate_hz: f64) {
        if let Some(f) = cell.bandwidth_hz {
            let field = format!("{field}.bandwidth_hz");
            if self.finite(&field, f) && !(f > 0.0 && f < 0.5 * rate_hz) {
                self.fail(
                    field,
                    format!(
                        "must be above 0 and below half the tick rate ({} Hz), got {f:?}",
                        0.5 * rate_hz
                    ),
                );
            }
        }
        self.non_negative(&format!("{field}.noise_std.force"), cell.noise_std.force);
        self.non_negative(&format!("{field}.noise_std.torque"), cell.noise_std.torque);
        self.vector(&format!("{field}.bias.force"), &cell.bias.force);
        self.vector(&format!("{field}.bias.torque"), &cell.bias.torque);
    }

    fn vector(&mut self, field: &str, values: &[f64]) {
        for (i, v) in values.iter().enumerate() {
            self.finite(&format!("{field}[{i}]"), *v);
        }
    }

    fn inertia(&mut self, field: &str, inertia: &Inertia) {
        let entries = [
            ("xx", inertia.xx),
            ("yy", inertia.yy),
            ("zz", inertia.zz),
            ("xy", inertia.xy),
            ("xz", inertia.xz),
            ("yz", inertia.yz),
        ];
        let errors = self.errors.len();
        for (name, value) in entries {
            let lo = if name.len() == 2 && name[..1] == name[1..] {
                0.0
            } else {
                -MAX_INERTIA
            };
            self.within(&format!("{field}.{name}"), value, lo, MAX_INERTIA, "kg·m²");
        }
        if self.errors.len() > errors {
            return;
        }
        let principal = SymmetricEigen::new(inertia.matrix()).eigenvalues;
        let (a, b, c) = (principal[0], principal[1], principal[2]);
        if a.min(b).min(c) <= MIN_PRINCIPAL_INERTIA {
            self.fail(
                field,
                format!(
                    "not positive definite: principal moments {a:.6e}, {b:.6e}, {c:.6e} kg·m² \
                     must all be above {MIN_PRINCIPAL_INERTIA:e}"
                ),
            );
            return;
        }
        // A real body's principal moments obey I1 + I2 ≥ I3 for every ordering.
        let tolerance = 1e-9 * (a + b + c);
        if a + b < c - tolerance || a + c < b - tolerance || b + c < a - tolerance {
            self.fail(
                field,
                format!(
                    "principal moments {a:.6e}, {b:.6e}, {c:.6e} kg·m² break the triangle inequality \
                     (each must be at most the sum of the other two): no rigid body has this inertia"
                ),
            );
        }
    }

    fn locked(&mut self, field: &str, locked: &[Dof]) {
        let mut seen = HashSet::new();
        for dof in locked {
            if !seen.insert(*dof) {
                self.fail(field, format!("`{dof}` is listed twice"));
            }
        }
        if seen.len() == Dof::ALL.len() {
            self.fail(
                field,
                "every degree of freedom is locked: the body cannot move at all",
            );
        }
    }

    fn axes6(&mut self, field: &str, axes: &Axes6, limit: f64, unit: &str) {
        for (dof, value) in Dof::ALL.iter().zip(axes.to_array()) {
            self.within(&format!("{field}.{dof}"), value, 0.0, limit, unit);
        }
    }

    fn bushing(&mut self, field: &str, bushing: &Bushing) {
        for (dof, k) in Dof::ALL.iter().zip(bushing.stiffness.to_array()) {
            let at = format!("{field}.stiffness.{dof}");
            if k.is_nan() {
                // Left out (a NaN written is refused when parsing) and not taken from a table.
                self.fail(
                    at,
                    "is missing: only a DOF with a `dynamic_stiffness` table may leave its \
                     stiffness out",
                );
            } else {
                self.within(&at, k, 0.0, MAX_STIFFNESS, "N/m or N·m/rad");
            }
        }
        self.axes6(
            &format!("{field}.damping"),
            &bushing.damping,
            MAX_DAMPING,
            "N·s/m or N·m·s/rad",
        );
        let eta = format!("{field}.loss_factor");
        if self.finite(&eta, bushing.loss_factor) && !(0.0..=2.0).contains(&bushing.loss_factor) {
            self.fail(
                eta,
                format!(
                    "must lie in [0, 2] (rubber is 0.02–1), got {:?}",
                    bushing.loss_factor
                ),
            );
        }
        self.viscoelastic(field, bushing);
        let translational = bushing.stiffness.x + bushing.stiffness.y + bushing.stiffness.z;
        if translational.is_finite() && translational <= 0.0 {
            self.fail(
                format!("{field}.stiffness"),
                "a bushing needs translational stiffness in at least one axis",
            );
        }
    }

    /// `hysteresis` and `dynamic_stiffness`: bands, tables, and that viscous damping is not
    /// given beside hysteresis.
    fn viscoelastic(&mut self, field: &str, bushing: &Bushing) {
        if let Some(h) = &bushing.hysteresis {
            if bushing.damping.to_array().iter().any(|c| *c != 0.0) {
                self.fail(
                    format!("{field}.damping"),
                    format!(
                        "`{field}.damping` and `{field}.hysteresis` exclude each other: \
                         hysteresis is the damping (from `loss_factor`)"
                    ),
                );
            }
            let band = format!("{field}.hysteresis.band_hz");
            let [lo, hi] = h.band_hz;
            if self.finite(&band, lo) && self.finite(&band, hi) && !(lo > 0.0 && lo < hi) {
                self.fail(&band, format!("needs 0 < low < high, got [{lo:?}, {hi:?}]"));
            } else if let Some(why) = band_problem(lo, hi) {
                self.fail(&band, why);
            } else if let Some(r) = h.reference_hz {
                let reference = format!("{field}.hysteresis.reference_hz");
                if self.finite(&reference, r) && !(lo..=hi).contains(&r) {
                    self.fail(
                        reference,
                        format!("must lie inside band_hz [{lo:?}, {hi:?}], got {r:?}"),
                    );
                }
            }
            if bushing.loss_factor <= 0.0 {
                self.fail(
                    format!("{field}.loss_factor"),
                    "hysteresis holds this loss factor over its band: it must be positive",
                );
            }
        }
        for (dof, table) in &bushing.dynamic_stiffness {
            let at = format!("{field}.dynamic_stiffness.{dof}");
            let whole = match &table.file {
                Some(file) => format!("{at}.file ({file})"),
                None => at.clone(),
            };
            if table.table.len() < 2 {
                self.fail(
                    &whole,
                    "needs at least two rows (frequency_hz, storage, loss_factor)",
                );
            }
            if table.table.len() > MAX_TABLE_ROWS {
                self.fail(
                    &at,
                    format!(
                        "{} rows, more than the limit of {MAX_TABLE_ROWS} (a measured dynamic \
                         stiffness needs tens to hundreds)",
                        table.table.len()
                    ),
                );
                continue;
            }
            if let (Some(first), Some(last)) = (table.table.first(), table.table.last()) {
                if let Some(why) = band_problem(first[0], last[0]) {
                    self.fail(&at, format!("its frequencies {why}"));
                }
            }
            let mut previous = 0.0;
            for (i, [f, storage, eta]) in table.table.iter().copied().enumerate() {
                // A row from a CSV is named by its file, as the user wrote it.
                let row = match &table.file {
                    Some(file) => format!("{at}.file ({file}, data row {})", i + 1),
                    None => format!("{at}.table[{i}]"),
                };
                if !(f.is_finite() && storage.is_finite() && eta.is_finite()) {
                    self.fail(
                        &row,
                        format!("must be finite numbers, got [{f:?}, {storage:?}, {eta:?}]"),
                    );
                } else if f <= previous {
                    self.fail(
                        &row,
                        format!("frequencies must be positive and increasing: {f:?} Hz after {previous:?} Hz"),
                    );
                } else if !(MIN_TABLE_STORAGE..=MAX_STIFFNESS).contains(&storage) {
                    // The bushings' own limit, whether or not `stiffness` is given (#33); below
                    // the floor the fit's relative weights overflow.
                    self.fail(
                        &row,
                        format!(
                            "storage stiffness must lie in [{MIN_TABLE_STORAGE:e}, \
                             {MAX_STIFFNESS:e}] N/m or N·m/rad, got {storage:?}"
                        ),
                    );
                } else if !(0.0..=2.0).contains(&eta) {
                    self.fail(&row, format!("loss factor must lie in [0, 2], got {eta:?}"));
                }
                previous = if f.is_finite() { f } else { previous };
            }
        }
    }

    fn excitation(&mut self, field: &str, excitation: &Excitation) {
        let field = format!("{field}.signal");
        match &excitation.signal {
            Signal::Chirp {
                f0_hz,
                f1_hz,
                duration_s,
                amplitude,
            } => {
                self.non_negative(&format!("{field}.f0_hz"), *f0_hz);
                self.non_negative(&format!("{field}.f1_hz"), *f1_hz);
                self.positive(&format!("{field}.duration_s"), *duration_s);
                self.finite(&format!("{field}.amplitude"), *amplitude);
            }
            Signal::Sine {
                frequency_hz,
                amplitude,
                phase_deg,
            } => {
                self.non_negative(&format!("{field}.frequency_hz"), *frequency_hz);
                self.finite(&format!("{field}.amplitude"), *amplitude);
                self.finite(&format!("{field}.phase_deg"), *phase_deg);
            }
            Signal::MultiSine { tones } => {
                if tones.is_empty() {
                    self.fail(format!("{field}.tones"), "needs at least one tone");
                }
                for (i, tone) in tones.iter().enumerate() {
                    let f = format!("{field}.tones[{i}]");
                    self.non_negative(&format!("{f}.frequency_hz"), tone.frequency_hz);
                    self.finite(&format!("{f}.amplitude"), tone.amplitude);
                    self.finite(&format!("{f}.phase_deg"), tone.phase_deg);
                }
            }
            Signal::Noise { band_hz, rms, .. } => {
                let f = format!("{field}.band_hz");
                self.vector(&f, band_hz);
                if band_hz.iter().all(|v| v.is_finite())
                    && !(0.0 <= band_hz[0] && band_hz[0] < band_hz[1])
                {
                    self.fail(
                        f,
                        format!("must be [low, high] with 0 ≤ low < high, got {band_hz:?}"),
                    );
                }
                self.non_negative(&format!("{field}.rms"), *rms);
            }
            Signal::MotorRunup {
                speed_rpm,
                duration_s,
                orders,
            } => {
                let f = format!("{field}.speed_rpm");
                self.vector(&f, speed_rpm);
                if speed_rpm.iter().any(|v| *v < 0.0) {
                    self.fail(f, format!("speeds must not be negative, got {speed_rpm:?}"));
                }
                self.positive(&format!("{field}.duration_s"), *duration_s);
                if orders.is_empty() {
                    self.fail(format!("{field}.orders"), "needs at least one order");
                }
                for (i, order) in orders.iter().enumerate() {
                    let f = format!("{field}.orders[{i}]");
                    self.positive(&format!("{f}.order"), order.order);
                    self.finite(&format!("{f}.amplitude"), order.amplitude);
                }
            }
        }
    }
}

fn is_identifier(name: &str) -> bool {
    let mut chars = name.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Physical ranges: far beyond any drive unit, well inside what f64 matrices resolve.
const MIN_MASS: f64 = 1e-6;
const MAX_MASS: f64 = 1e6;
const MAX_INERTIA: f64 = 1e6;
const MIN_PRINCIPAL_INERTIA: f64 = 1e-12;
const MAX_DISTANCE: f64 = 100.0;
const MAX_STIFFNESS: f64 = 1e12;
/// The least storage stiffness a table row may give (far below any rubber element).
const MIN_TABLE_STORAGE: f64 = 1e-3;
const MAX_DAMPING: f64 = 1e9;
const MAX_GRAVITY: f64 = 1e4;

/// The band a rubber model is fitted over: `MIN_BAND_HZ`…`MAX_BAND_HZ`, at most `MAX_BAND_DECADES`
/// wide. Its branches' relaxation times span the band (and a factor 3 beyond each end), and the
/// fit has at most 8 of them: a wider band is fitted badly, and one of tens of decades gives time
/// constants no engine steps (a band of [1, 1e300] ran 20 s to a non-finite state at tick 1,
/// [1e-300, 1e300] overflowed the fit's grid). 1 mHz to 100 kHz holds every drive-unit question.
pub const MIN_BAND_HZ: f64 = 1e-3;
pub const MAX_BAND_HZ: f64 = 1e5;
pub const MAX_BAND_DECADES: f64 = 5.0;

/// Why a rubber band `[lo, hi]` (0 < lo < hi, finite) cannot be fitted, or None.
fn band_problem(lo: f64, hi: f64) -> Option<String> {
    if !(lo > 0.0 && lo < hi && hi.is_finite()) {
        return None; // the caller's own check names this
    }
    if lo < MIN_BAND_HZ || hi > MAX_BAND_HZ {
        Some(format!(
            "must lie within [{MIN_BAND_HZ}, {MAX_BAND_HZ}] Hz, got [{lo:?}, {hi:?}]"
        ))
    } else if (hi / lo).log10() > MAX_BAND_DECADES {
        Some(format!(
            "may span at most {MAX_BAND_DECADES} decades (a rubber fit holds 8 branches), got \
             [{lo}, {hi}]: {:.1} decades",
            (hi / lo).log10()
        ))
    } else {
        None
    }
}

/// The most rows one `dynamic_stiffness` table may have, and all of a configuration's tables
/// together: enough for any measurement, and a recorded configuration stays within the YAML limit
/// ([`super::yaml::MAX_BYTES`]) its bag is read back with.
pub const MAX_TABLE_ROWS: usize = 4096;
pub const MAX_TABLE_ROWS_IN_ALL: usize = 32768;

/// The most mounts a configuration may have: the exact model's matrices grow with the square of
/// 6 + 6·mounts coordinates (200 mounts: 1206, a 12 MB stiffness matrix and a 47 MB ZOH state map).
pub const MAX_MOUNTS: usize = 200;

/// Every problem found; empty when the configuration is usable.
/// Reads each `dynamic_stiffness` entry given as a `file` (relative to `folder`) into its
/// `table`; each problem names the field, or the file and its row.
pub(super) fn read_stiffness_tables(
    config: &mut Config,
    folder: &std::path::Path,
) -> Vec<FieldError> {
    let mut errors = Vec::new();
    for (m, mount) in config.mounts.iter_mut().enumerate() {
        for (side, bushing) in mount.bushings_mut() {
            for (dof, table) in bushing.dynamic_stiffness.iter_mut() {
                let field = format!("mounts[{m}].{side}.dynamic_stiffness.{dof}");
                match (&table.file, table.table.is_empty()) {
                    (Some(_), false) => errors.push(FieldError {
                        field,
                        reason: "give `file` or `table`, not both".into(),
                    }),
                    (None, true) => errors.push(FieldError {
                        field,
                        reason: "needs `file` (a CSV) or `table` (rows of frequency_hz, storage, \
                                 loss_factor)"
                            .into(),
                    }),
                    (Some(file), true) => match read_stiffness_csv(&folder.join(file), folder) {
                        Ok(rows) => table.table = rows,
                        Err(e) => errors.push(FieldError {
                            field: format!("{field}.file"),
                            reason: e.to_string(),
                        }),
                    },
                    (None, false) => {}
                }
            }
            // A table DOF whose `stiffness` entry was left out takes the table's storage at the
            // geometric middle of its frequencies.
            let mut stiffness = bushing.stiffness.to_array();
            for (dof, table) in &bushing.dynamic_stiffness {
                let (Some(first), Some(last)) = (table.table.first(), table.table.last()) else {
                    continue;
                };
                let k = &mut stiffness[dof.index()];
                if k.is_nan() {
                    let middle = (first[0] * last[0]).sqrt();
                    *k = super::rubber::Target::Table(table.table.clone())
                        .at(middle)
                        .0;
                }
            }
            bushing.stiffness = super::Axes6::from_array(stiffness);
        }
    }
    errors
}

/// Why a dynamic-stiffness CSV could not be read.
#[derive(Debug, thiserror::Error)]
enum StiffnessCsvError {
    #[error("{path}: {source}")]
    File {
        path: std::path::PathBuf,
        #[source]
        source: crate::file::FileError,
    },
    #[error(
        "{path} line {line}: expected three numbers `frequency_hz,storage,loss_factor`, got `{text}`"
    )]
    Row {
        path: std::path::PathBuf,
        line: usize,
        text: String,
    },
    /// A row of a file outside the configuration's folder: not quoted.
    #[error("{path} line {line}: expected three numbers `frequency_hz,storage,loss_factor`")]
    RowUnquoted {
        path: std::path::PathBuf,
        line: usize,
    },
    #[error("{path} line {line}: a NUL byte: not a text CSV")]
    Binary {
        path: std::path::PathBuf,
        line: usize,
    },
}

/// The rows of a `frequency_hz,storage,loss_factor` CSV: `#` comments and blank lines anywhere,
/// an optional header (a first line of three cells none of them a number, after any comments), lines
/// ended by LF, CRLF or CR, a UTF-8 byte-order mark ignored. Any other line that is not three
/// numbers is an error naming the file and line; its text is quoted only from a file inside
/// `folder` (the configuration's), as a path elsewhere may be anything.
fn read_stiffness_csv(
    path: &std::path::Path,
    folder: &std::path::Path,
) -> Result<Vec<[f64; 3]>, StiffnessCsvError> {
    let text = super::read_text_file(path, super::yaml::MAX_BYTES).map_err(|source| {
        StiffnessCsvError::File {
            path: path.to_path_buf(),
            source,
        }
    })?;
    let quotable = inside(path, folder);
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let mut rows = Vec::new();
    let mut header_allowed = true;
    for (at, line) in lines(text) {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if line.contains('\0') {
            return Err(StiffnessCsvError::Binary {
                path: path.to_path_buf(),
                line: at,
            });
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let numbers: Vec<Option<f64>> = cells.iter().map(|c| c.parse::<f64>().ok()).collect();
        let is_header = header_allowed && cells.len() == 3 && numbers.iter().all(Option::is_none);
        header_allowed = false;
        match numbers.as_slice() {
            [Some(f), Some(k), Some(eta)] => rows.push([*f, *k, *eta]),
            _ if is_header => continue,
            _ if quotable => {
                return Err(StiffnessCsvError::Row {
                    path: path.to_path_buf(),
                    line: at,
                    text: crate::file::clip(line, 120).into_owned(),
                })
            }
            _ => {
                return Err(StiffnessCsvError::RowUnquoted {
                    path: path.to_path_buf(),
                    line: at,
                })
            }
        }
    }
    Ok(rows)
}

/// `text`'s lines with their 1-based numbers, ended by LF, CRLF or a lone CR.
fn lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    let mut rest = text;
    let mut number = 0;
    std::iter::from_fn(move || {
        if rest.is_empty() {
            return None;
        }
        number += 1;
        let end = rest.find(['\n', '\r']).unwrap_or(rest.len());
        let line = &rest[..end];
        let skip = match rest.as_bytes().get(end) {
            Some(b'\r') if rest.as_bytes().get(end + 1) == Some(&b'\n') => 2,
            Some(_) => 1,
            None => 0,
        };
        rest = &rest[end + skip..];
        Some((number, line))
    })
}

/// Whether `path` lies inside `folder` (both as given, made absolute where they can be).
fn inside(path: &std::path::Path, folder: &std::path::Path) -> bool {
    match (path.canonicalize(), folder.canonicalize()) {
        (Ok(p), Ok(f)) => p.starts_with(f),
        _ => false,
    }
}

/// A tick rate the product cannot keep (see [`check_rate_hz`]), Hz.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error(
    "must be between 1 Hz and 1 MHz with a whole-nanosecond period (4000 Hz → 250000 ns), got {0}"
)]
pub struct RateError(pub f64);

/// A tick rate the product can keep: 1 Hz to 1 MHz with a whole-nanosecond period.
pub fn check_rate_hz(rate_hz: f64) -> Result<(), RateError> {
    let period = 1e9 / rate_hz;
    // 1 MHz is 250 times the product's rate; beyond it every tick's setup (e.g. 20 s of a
    // noise filter's impulse response) becomes billions of steps.
    if rate_hz.is_finite()
        && (1.0..=1e6).contains(&rate_hz)
        && (period - period.round()).abs() <= 1e-6
    {
        Ok(())
    } else {
        Err(RateError(rate_hz))
    }
}

pub(super) fn validate(config: &Config) -> Vec<FieldError> {
    let mut check = Checker { errors: Vec::new() };
    let rows: usize = config
        .mounts
        .iter()
        .flat_map(|m| [&m.base_bushing, &m.unit_bushing])
        .flat_map(|b| b.dynamic_stiffness.values())
        .map(|t| t.table.len())
        .sum();
    if rows > MAX_TABLE_ROWS_IN_ALL {
        check.fail(
            "mounts",
            format!(
                "{rows} rows of dynamic_stiffness tables in all, more than the limit of \
                 {MAX_TABLE_ROWS_IN_ALL}"
            ),
        );
        return check.errors;
    }
    if config.mounts.len() > MAX_MOUNTS {
        // Checked first and alone: every other check would already cost time and memory.
        check.fail(
            "mounts",
            format!(
                "{} mounts, more than the limit of {MAX_MOUNTS}",
                config.mounts.len()
            ),
        );
        return check.errors;
    }
    if config.name.trim().is_empty() {
        check.fail("name", "must not be empty");
    }
    if let super::Gravity::Vector(g) = &config.gravity {
        check.bounded_vector("gravity", g, MAX_GRAVITY, "m/s²");
    }

    let du = &config.drive_unit;
    check.within("drive_unit.mass", du.mass, MIN_MASS, MAX_MASS, "kg");
    check.inertia("drive_unit.inertia", &du.inertia);
    check.bounded_vector(
        "drive_unit.center_of_mass",
        &du.center_of_mass,
        MAX_DISTANCE,
        "m",
    );
    check.locked("drive_unit.locked", &du.locked);

    if config.mounts.is_empty() {
        check.fail("mounts", "needs at least one mount");
    }
    let mut names = HashSet::new();
    for (i, mount) in config.mounts.iter().enumerate() {
        let field = format!("mounts[{i}]");
        if !is_identifier(&mount.name) {
            check.fail(
                format!("{field}.name"),
                format!(
                    "`{}` is not a valid name: use letters, digits and `_`, not starting with a digit \
                     (it becomes a ROS frame id and topic name)",
                    mount.name
                ),
            );
        } else if RESERVED_NAMES.contains(&mount.name.as_str()) {
            check.fail(
                format!("{field}.name"),
                format!("`{}` is reserved", mount.name),
            );
        } else if !names.insert(mount.name.as_str()) {
            check.fail(
                format!("{field}.name"),
                format!("duplicate mount name `{}`", mount.name),
            );
        }
        check.bounded_vector(
            &format!("{field}.position"),
            &mount.position,
            MAX_DISTANCE,
            "m",
        );
        check.bounded_vector(
            &format!("{field}.orientation_deg"),
            &mount.orientation_deg,
            360.0,
            "°",
        );
        check.within(
            &format!("{field}.mass"),
            mount.mass,
            MIN_MASS,
            MAX_MASS,
            "kg",
        );
        check.inertia(&format!("{field}.inertia"), &mount.inertia);
        check.locked(&format!("{field}.locked"), &mount.locked);
        for (side, bushing) in mount.bushings() {
            check.bushing(&format!("{field}.{side}"), bushing);
        }
        if let Some(cell) = &mount.sensor {
            check.load_cell(&format!("{field}.sensor"), cell, config.simulation.rate_hz);
        }
    }

    let sim = &config.simulation;
    if check.finite("simulation.rate_hz", sim.rate_hz) {
        if let Err(why) = check_rate_hz(sim.rate_hz) {
            check.fail("simulation.rate_hz", why.to_string());
        }
    }
    if sim.substeps == 0 || sim.substeps > 1024 {
        check.fail(
            "simulation.substeps",
            format!("must be 1–1024, got {}", sim.substeps),
        );
    }

    for (i, excitation) in config.excitation.iter().enumerate() {
        check.excitation(&format!("excitation[{i}]"), excitation);
        if let Some(mount) = &excitation.component.actuator {
            if !config.mounts.iter().any(|m| &m.name == mount) {
                let known: Vec<&str> = config.mounts.iter().map(|m| m.name.as_str()).collect();
                check.fail(
                    format!("excitation[{i}].component"),
                    format!(
                        "`{}`: there is no mount `{mount}` (mounts: {})",
                        excitation.component,
                        known.join(", ")
                    ),
                );
            }
        }
    }

    check.errors
}
