//! What a bushing DOF's rubber should do: the dynamic stiffness that [`crate::model::viscoelastic`]
//! fits a causal model to, as the configuration states it.

use nalgebra::Complex;

/// What a bushing DOF's dynamic stiffness should be.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// η constant over the band; storage `stiffness` at `reference_hz`, rising as
    /// (f / f_ref)^(2·arctan(η)/π) (N/m or N·m/rad): Kjartansson's constant-Q law, the one causal
    /// complex stiffness with a constant phase, k* ∝ (iω)^(2γ) with tan(πγ) = η.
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
                // Exact for any η (#34: 2η/π, its small-η form, was 10.7 % off at η = 0.5).
                let exponent = 2.0 * loss_factor.atan() / std::f64::consts::PI;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The constant-Q target is (iω)^(2γ) up to a real factor, for every loss factor the
    /// configuration accepts: its phase is arctan η and its storage grows with the exponent 2γ
    /// that phase gives (Kramers–Kronig for a power law).
    #[test]
    fn the_constant_q_target_is_a_causal_power_law_for_any_loss_factor() {
        for eta in [0.05, 0.2, 0.5, 1.0, 2.0] {
            let target = Target::ConstantQ {
                stiffness: 1e6,
                loss_factor: eta,
                reference_hz: 100.0,
            };
            let (k1, k2) = (target.complex_at(10.0), target.complex_at(1000.0));
            let gamma = k1.arg() / std::f64::consts::PI;
            assert!((k1.arg() - eta.atan()).abs() < 1e-12);
            let ratio = k2 / k1;
            let power = 100f64.powf(2.0 * gamma);
            assert!(
                (ratio.re / power - 1.0).abs() < 1e-12 && ratio.im.abs() < 1e-9,
                "η {eta}"
            );
        }
    }
}
