//! What a bushing DOF's rubber should do: the dynamic stiffness that [`crate::model::viscoelastic`]
//! fits a causal model to, as the configuration states it.

use nalgebra::Complex;

/// What a bushing DOF's dynamic stiffness should be.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// η constant over the band; storage `stiffness` at `reference_hz`, rising as
    /// (f / f_ref)^(2η/π) (N/m or N·m/rad).
    ConstantQ {
        stiffness: f64,
        loss_factor: f64,
        reference_hz: f64,
    },
    /// Measured (frequency Hz, storage N/m or N·m/rad, loss factor) rows, frequencies increasing:
    /// interpolated linearly in log frequency, held at the end values beyond.
    Table(Vec<[f64; 3]>),
}

impl Target {
    /// (storage, loss factor) at `f_hz`.
    pub fn at(&self, f_hz: f64) -> (f64, f64) {
        match self {
            Target::ConstantQ {
                stiffness,
                loss_factor,
                reference_hz,
            } => {
                let exponent = 2.0 * loss_factor / std::f64::consts::PI;
                (
                    stiffness * (f_hz / reference_hz).powf(exponent),
                    *loss_factor,
                )
            }
            Target::Table(rows) => {
                let first = rows[0];
                let last = rows[rows.len() - 1];
                if f_hz <= first[0] {
                    return (first[1], first[2]);
                }
                if f_hz >= last[0] {
                    return (last[1], last[2]);
                }
                let i = rows.partition_point(|r| r[0] <= f_hz).max(1);
                let (a, b) = (rows[i - 1], rows[i]);
                let t = (f_hz / a[0]).ln() / (b[0] / a[0]).ln();
                (a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2]))
            }
        }
    }

    /// The complex stiffness k'(1 + iη) at `f_hz`.
    pub fn complex_at(&self, f_hz: f64) -> Complex<f64> {
        let (storage, eta) = self.at(f_hz);
        Complex::new(storage, storage * eta)
    }
}
