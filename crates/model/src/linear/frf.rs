//! Frequency response from an input (on the drive unit or an actuator) to a transmitted-force sensor:
//! solve (K̃ − ω² M) X = F at each frequency and read the sensor's row of the base-side bushings.

use nalgebra::{Complex, DMatrix, DVector, RowDVector};
use serde::Serialize;

use super::{LinearError, LinearModel};
use crate::config::Input;
use crate::sensor::Sensor;
use crate::signal::to_db;

/// How energy is lost in the frequency domain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Damping {
    /// Per-element loss factor: k̃ = k(1 + iη) (the paper's Model A).
    #[default]
    Structural,
    /// Per-element viscous damping: k + iωc (what the time-domain engines step where a bushing
    /// is viscous; with rubber, see `Model`).
    Viscous,
    /// The configuration's own model: viscous where a bushing is, and each fitted dynamic
    /// stiffness (`hysteresis`, `dynamic_stiffness`) where it has one.
    Model,
}

/// A complex frequency response on a grid.
#[derive(Debug, Clone, Serialize)]
pub struct Frf {
    pub frequencies_hz: Vec<f64>,
    #[serde(skip)]
    pub values: Vec<Complex<f64>>,
    /// Output unit per input unit, e.g. `N/N·m`.
    pub unit: String,
}

impl Frf {
    /// |H| at each frequency.
    pub fn magnitude(&self) -> Vec<f64> {
        self.values.iter().map(|h| h.norm()).collect()
    }

    /// 20·log10 |H| (dB re 1 unit/unit); −400 dB for an exact zero.
    pub fn magnitude_db(&self) -> Vec<f64> {
        self.values.iter().map(|h| to_db(h.norm())).collect()
    }

    /// Phase in degrees, (−180, 180].
    pub fn phase_deg(&self) -> Vec<f64> {
        self.values.iter().map(|h| h.arg().to_degrees()).collect()
    }
}

/// One base-side bushing's share of a sensor reading, as rows over the coordinates.
struct SensorRow {
    stiffness: RowDVector<f64>,
    damping: RowDVector<f64>,
    loss_factor: f64,
    element: usize,
    shift: nalgebra::Matrix6<f64>,
}

impl LinearModel {
    /// The sensor's output as a row over the coordinates, for stiffness and for damping separately:
    /// the wrench is (a + (1+iη)·…) for structural and (a + iω b) for viscous damping.
    fn sensor_rows(&self, sensor: &Sensor) -> Result<Vec<SensorRow>, LinearError> {
        let row = sensor.component.index();
        Ok(self
            .sensor_elements(sensor)?
            .into_iter()
            .map(|(index, shift)| {
                let e = &self.elements[index];
                let k_row = (shift * e.k).row(row) * &e.g;
                let c_row = (shift * e.c).row(row) * &e.g;
                SensorRow {
                    stiffness: k_row,
                    damping: c_row,
                    loss_factor: e.loss_factor,
                    element: index,
                    shift,
                }
            })
            .collect())
    }

    /// Z(f) = K*(f) − ω²M with each element's dynamic stiffness ([`Damping::Model`]).
    fn model_impedance(&self, f_hz: f64, g: &[DMatrix<Complex<f64>>]) -> DMatrix<Complex<f64>> {
        let omega = 2.0 * std::f64::consts::PI * f_hz;
        let mut z =
            (&self.preload_stiffness - &self.mass * (omega * omega)).map(|v| Complex::new(v, 0.0));
        for (e, g) in self.elements.iter().zip(g) {
            let k = self.model.bushings[e.bushing].dynamic_stiffness_matrix(f_hz);
            let k = DMatrix::from_iterator(6, 6, k.iter().copied());
            z += g.transpose() * k * g;
        }
        z
    }

    /// K̃ assembled with each element's loss factor: Σ (1 + iη_e) G_eᵀ K_e G_e.
    fn structural_stiffness(&self) -> DMatrix<Complex<f64>> {
        let mut k = self.preload_stiffness.map(|v| Complex::new(v, 0.0));
        for e in &self.elements {
            let ke = (e.g.transpose() * e.k * &e.g).map(|v| Complex::new(v, v * e.loss_factor));
            k += ke;
        }
        k
    }

    /// H(f) from `input` (force or torque on the drive unit at its centre of mass, or of an
    /// actuator) to `sensor`.
    pub fn frf(
        &self,
        input: &Input,
        sensor: &Sensor,
        frequencies_hz: &[f64],
        damping: Damping,
    ) -> Result<Frf, LinearError> {
        let rows = self.sensor_rows(sensor)?;
        let force = self.input_vector(input)?.map(|v| Complex::new(v, 0.0));
        let direct = Complex::new(self.feedthrough(input, sensor)?, 0.0);
        let mass = self.mass.map(|v| Complex::new(v, 0.0));
        let k_structural = self.structural_stiffness();
        let k_real = self.stiffness.map(|v| Complex::new(v, 0.0));
        let c = self.damping.map(|v| Complex::new(0.0, v));
        let g: Vec<DMatrix<Complex<f64>>> = match damping {
            Damping::Model => self
                .elements
                .iter()
                .map(|e| {
                    DMatrix::from_iterator(
                        6,
                        e.g.ncols(),
                        e.g.iter().map(|v| Complex::new(*v, 0.0)),
                    )
                })
                .collect(),
            _ => Vec::new(),
        };

        // Each frequency is its own solve: in parallel over the cores, in grid order.
        let at = |f: f64| -> Result<Complex<f64>, LinearError> {
            let omega = 2.0 * std::f64::consts::PI * f;
            let z = match damping {
                Damping::Structural => &k_structural - &mass * Complex::from(omega * omega),
                Damping::Viscous => {
                    &k_real + &c * Complex::from(omega) - &mass * Complex::from(omega * omega)
                }
                Damping::Model => self.model_impedance(f, &g),
            };
            let x: DVector<Complex<f64>> = z
                .lu()
                .solve(&force)
                .ok_or(LinearError::Singular { frequency_hz: f })?;
            let mut h = direct;
            for row in &rows {
                let kx: Complex<f64> = row
                    .stiffness
                    .iter()
                    .zip(x.iter())
                    .map(|(a, b)| b * *a)
                    .sum();
                h += match damping {
                    Damping::Structural => kx * Complex::new(1.0, row.loss_factor),
                    Damping::Viscous => {
                        let cx: Complex<f64> =
                            row.damping.iter().zip(x.iter()).map(|(a, b)| b * *a).sum();
                        kx + cx * Complex::new(0.0, omega)
                    }
                    Damping::Model => {
                        let e = &self.elements[row.element];
                        let k = self.model.bushings[e.bushing].dynamic_stiffness_matrix(f);
                        let shift = row.shift.map(|v| Complex::new(v, 0.0));
                        let wrench = shift * k;
                        let sensed = wrench.row(sensor.component.index());
                        let motion = &g[row.element] * &x;
                        (0..6).map(|i| sensed[i] * motion[i]).sum()
                    }
                };
            }
            if !h.re.is_finite() || !h.im.is_finite() {
                return Err(LinearError::Singular { frequency_hz: f });
            }
            Ok(h)
        };
        use rayon::prelude::*;
        let values = frequencies_hz
            .par_iter()
            .map(|&f| at(f))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Frf {
            frequencies_hz: frequencies_hz.to_vec(),
            values,
            unit: format!("{}/{}", sensor.component.unit(), input.component.unit()),
        })
    }
}

/// An evenly spaced grid from `from` to `to` inclusive (to within half a step), Hz; an error for
/// a grid that is empty or larger than [`MAX_GRID_POINTS`].
pub fn frequency_grid(from: f64, to: f64, step: f64) -> Result<Vec<f64>, GridError> {
    if !(from.is_finite() && to.is_finite() && step.is_finite())
        || step <= 0.0
        || from < 0.0
        || to < from
    {
        return Err(GridError::Invalid { from, to, step });
    }
    let n = ((to - from) / step + 0.5).floor() + 1.0;
    if n > MAX_GRID_POINTS as f64 {
        return Err(GridError::TooLarge {
            from,
            to,
            step,
            points: n,
        });
    }
    Ok((0..n as usize).map(|i| from + i as f64 * step).collect())
}

/// A frequency grid [`frequency_grid`] refuses (Hz).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum GridError {
    #[error(
        "from {from} Hz to {to} Hz in steps of {step} Hz: need 0 ≤ from ≤ to and a positive step"
    )]
    Invalid { from: f64, to: f64, step: f64 },
    #[error(
        "from {from} Hz to {to} Hz in steps of {step} Hz is {points:.0} frequencies, more than \
         the limit of {MAX_GRID_POINTS}"
    )]
    TooLarge {
        from: f64,
        to: f64,
        step: f64,
        points: f64,
    },
}

/// The most frequencies one response is evaluated at (each costs a complex solve).
pub const MAX_GRID_POINTS: usize = 1_000_000;
