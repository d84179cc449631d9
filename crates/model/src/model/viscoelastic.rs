//! Rubber's dynamic stiffness as a causal, passive model: a generalised Maxwell (Prony) model per
//! bushing DOF, fitted to a target over a band.
//!
//! k*(f) = k₀ + Σᵢ kᵢ · iωτᵢ / (1 + iωτᵢ), ω = 2πf: a spring k₀ (the relaxed, zero-frequency
//! stiffness) in parallel with spring–dashpot branches of stiffness kᵢ and relaxation time τᵢ. The τᵢ
//! are log-spaced over the band and every weight is non-negative (non-negative least squares on
//! storage and loss together), so each fit is passive and stable by construction.
//!
//! Targets: a constant loss factor η over a band (the paper's structural damping), whose storage
//! stiffness must then rise as (f / f_ref)^(2·arctan(η)/π) (Kjartansson's constant-Q model: by
//! Kramers–Kronig no causal model has constant storage and constant loss over a band), or a
//! measured table of storage stiffness and loss factor against frequency.

use nalgebra::Complex;

/// The most branches a fit uses.
pub const MAX_BRANCHES: usize = 8;
/// Fit frequencies per decade of the band (and check frequencies: four times as many).
const FIT_PER_DECADE: f64 = 24.0;
/// Branch corner frequencies reach this factor beyond each end of the band: a branch's loss peaks
/// at its corner and falls off over a decade, so corners at the ends alone leave the ends short
/// (constant η over 5–2000 Hz, 8 branches: 3.2 % worst η error with corners at the ends, 0.16 %
/// with 3×).
pub const POLE_SPREAD: f64 = 3.0;
/// A fit stops adding branches once η is within this (relative) and storage within a tenth of it.
const GOOD_ENOUGH: f64 = 0.02;

pub use crate::config::rubber::Target;

/// One spring–dashpot (Maxwell) branch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Branch {
    /// N/m or N·m/rad.
    pub stiffness: f64,
    /// Relaxation time τ = c / k, s.
    pub tau_s: f64,
}

/// A fitted generalised Maxwell model of one DOF.
#[derive(Debug, Clone, PartialEq)]
pub struct Prony {
    /// k₀: the stiffness at zero frequency (statics), N/m or N·m/rad.
    pub relaxed: f64,
    pub branches: Vec<Branch>,
}

/// How well a fit holds its target over the band.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FitQuality {
    /// Largest |storage / target − 1| over the band.
    pub storage_error: f64,
    /// Largest |η / target η − 1| over the band.
    pub loss_factor_error: f64,
}

impl Prony {
    /// k*(f), N/m or N·m/rad.
    pub fn at(&self, f_hz: f64) -> Complex<f64> {
        let omega = 2.0 * std::f64::consts::PI * f_hz;
        self.branches
            .iter()
            .fold(Complex::new(self.relaxed, 0.0), |k, b| {
                let s = Complex::new(0.0, omega * b.tau_s);
                k + s / (s + 1.0) * b.stiffness
            })
    }

    /// The stiffness at infinite frequency (what the branches' springs add to k₀).
    pub fn instantaneous(&self) -> f64 {
        self.relaxed + self.branches.iter().map(|b| b.stiffness).sum::<f64>()
    }

    /// The fit with the fewest branches (2 to [`MAX_BRANCHES`]) that holds the target within
    /// [`GOOD_ENOUGH`], else the best with [`MAX_BRANCHES`]; `band` in Hz, lo < hi, both > 0.
    pub fn fit(target: &Target, band: [f64; 2]) -> (Prony, FitQuality) {
        let mut best: Option<(Prony, FitQuality)> = None;
        for n in 2..=MAX_BRANCHES {
            let fit = Prony::fit_with(target, band, n);
            let quality = fit.quality(target, band);
            let good = quality.loss_factor_error <= GOOD_ENOUGH
                && quality.storage_error <= GOOD_ENOUGH / 10.0;
            best = Some((fit, quality));
            if good {
                break;
            }
        }
        best.expect("at least one fit")
    }

    /// The non-negative least-squares fit with `n` branches, τᵢ = 1/(2π fᵢ), fᵢ log-spaced from
    /// [`POLE_SPREAD`] below the band's low end to as far above its high end. Storage and loss modulus are fitted relative to the
    /// target's, so each frequency counts alike.
    pub fn fit_with(target: &Target, band: [f64; 2], n: usize) -> Prony {
        let [lo, hi] = [band[0] / POLE_SPREAD, band[1] * POLE_SPREAD];
        let taus: Vec<f64> = (0..n)
            .map(|i| {
                let f = lo * (hi / lo).powf(i as f64 / (n - 1).max(1) as f64);
                1.0 / (2.0 * std::f64::consts::PI * f)
            })
            .collect();
        let freqs = log_grid(band, FIT_PER_DECADE);
        let mut a = ndarray::Array2::<f64>::zeros((2 * freqs.len(), n + 1));
        let mut b = ndarray::Array1::<f64>::zeros(2 * freqs.len());
        for (j, &f) in freqs.iter().enumerate() {
            let (storage, eta) = target.at(f);
            // Loss is fitted relative to the target's; a lossless target asks for none, its
            // rows weighted as a loss factor of 0.1 % would be.
            let loss_scale = storage * eta.max(1e-3);
            let omega = 2.0 * std::f64::consts::PI * f;
            a[[2 * j, 0]] = 1.0 / storage;
            b[2 * j] = 1.0;
            b[2 * j + 1] = storage * eta / loss_scale;
            for (i, tau) in taus.iter().enumerate() {
                let wt = omega * tau;
                let d = 1.0 + wt * wt;
                a[[2 * j, i + 1]] = wt * wt / d / storage;
                a[[2 * j + 1, i + 1]] = wt / d / loss_scale;
            }
        }
        let (x, _) = nnls::nnls(a.view(), b.view());
        Prony {
            relaxed: x[0],
            branches: taus
                .iter()
                .zip(x.iter().skip(1))
                .filter(|(_, k)| **k > 0.0)
                .map(|(tau, k)| Branch {
                    stiffness: *k,
                    tau_s: *tau,
                })
                .collect(),
        }
    }

    /// The fit's worst storage and loss-factor errors against `target` over `band`.
    pub fn quality(&self, target: &Target, band: [f64; 2]) -> FitQuality {
        let mut q = FitQuality {
            storage_error: 0.0,
            loss_factor_error: 0.0,
        };
        for f in log_grid(band, 4.0 * FIT_PER_DECADE) {
            let (storage, eta) = target.at(f);
            let k = self.at(f);
            q.storage_error = q.storage_error.max((k.re / storage - 1.0).abs());
            let fitted_eta = k.im / k.re;
            let error = if eta > 0.0 {
                (fitted_eta / eta - 1.0).abs()
            } else {
                fitted_eta.abs()
            };
            q.loss_factor_error = q.loss_factor_error.max(error);
        }
        q
    }
}

/// One fitted bushing DOF of a configuration.
#[derive(Debug, Clone)]
pub struct FittedDof {
    /// `<mount>.base_bushing` or `<mount>.unit_bushing`.
    pub bushing: String,
    pub dof: crate::config::Dof,
    /// What was fitted (a measured table, or hysteresis' constant loss factor), and over what
    /// band, Hz.
    pub target: Target,
    pub band: [f64; 2],
    pub fit: Prony,
    pub quality: FitQuality,
}

/// A fit that misses its target by more than this (relative, in storage or in loss factor, anywhere
/// in its band) is reported: the built-in rubber is within 2 %, and beyond 5 % the time engines
/// and `--damping model` no longer step what the configuration asks for.
pub const FIT_MISS_BOUND: f64 = 0.05;

impl FittedDof {
    /// Fitted to measured data (else to hysteresis' constant loss factor).
    pub fn is_measured(&self) -> bool {
        matches!(self.target, Target::Table(_))
    }

    /// What to tell the user when the fit misses its target by more than [`FIT_MISS_BOUND`].
    pub fn miss(&self) -> Option<String> {
        let q = self.quality;
        if q.storage_error <= FIT_MISS_BOUND && q.loss_factor_error <= FIT_MISS_BOUND {
            return None;
        }
        let why = if self.is_measured() {
            "the table may break Kramers–Kronig (no causal model has a storage that does not \
             rise with its loss factor), or change faster than 8 branches follow"
        } else {
            "a loss factor this high makes the storage the constant-Q law asks for rise faster \
             over the band than 8 branches follow"
        };
        Some(format!(
            "{} {}: the fitted rubber misses its target by up to {:.1} % in storage and {:.1} % \
             in loss factor over {}–{} Hz (more than {:.0} %): {why}; what the engines step is \
             the fit (`mountsim bushing` shows both)",
            self.bushing,
            self.dof,
            100.0 * q.storage_error,
            100.0 * q.loss_factor_error,
            self.band[0],
            self.band[1],
            100.0 * FIT_MISS_BOUND
        ))
    }
}

/// Every non-viscous bushing DOF of `config`, fitted (what [`crate::model::Model`] steps).
pub fn fits(config: &crate::config::Config) -> Vec<FittedDof> {
    let mut out = Vec::new();
    for mount in &config.mounts {
        for (side, bushing) in mount.bushings() {
            for (dof, target) in crate::config::Dof::ALL
                .iter()
                .zip(bushing.viscoelastic_targets())
            {
                let Some((target, band)) = target else {
                    continue;
                };
                let (fit, quality) = Prony::fit(&target, band);
                out.push(FittedDof {
                    bushing: format!("{}.{side}", mount.name),
                    dof: *dof,
                    target,
                    band,
                    fit,
                    quality,
                });
            }
        }
    }
    out
}

/// What to tell a user of `config` about its rubber: each fit that misses its target by more than
/// [`FIT_MISS_BOUND`] (see [`FittedDof::miss`]).
pub fn misses(config: &crate::config::Config) -> Vec<String> {
    fits(config).iter().filter_map(FittedDof::miss).collect()
}

/// Frequencies log-spaced over `band` (both ends included), `per_decade` of them per decade.
///
/// A band validation refuses ([`crate::config::MAX_BAND_DECADES`]) still gives a grid, of at most
/// 100 decades' points: the ratio of a band such as [5e-324, 1] overflows, and its point count
/// was a capacity overflow.
pub fn log_grid(band: [f64; 2], per_decade: f64) -> Vec<f64> {
    let [lo, hi] = band;
    let decades = (hi / lo).log10();
    let decades = if decades.is_finite() {
        decades.clamp(0.0, 100.0)
    } else {
        100.0
    };
    let n = (decades * per_decade).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| lo * (hi / lo).powf(i as f64 / n as f64))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn constant_q() -> Target {
        Target::ConstantQ {
            stiffness: 8.4e6,
            loss_factor: 0.05,
            reference_hz: 650.0,
        }
    }

    #[test]
    fn a_constant_loss_factor_is_held_within_5_percent_with_at_most_8_branches() {
        let band = [5.0, 2000.0];
        let (fit, q) = Prony::fit(&constant_q(), band);
        assert!(fit.branches.len() <= MAX_BRANCHES);
        assert!(q.loss_factor_error < 0.05, "{q:?} {fit:?}");
        assert!(q.storage_error < 0.005, "{q:?}");
        assert!(fit.relaxed > 0.0 && fit.relaxed < 8.4e6);
        // Storage rises with frequency, as Kramers–Kronig demands of a constant η.
        assert!(fit.at(2000.0).re > fit.at(650.0).re && fit.at(650.0).re > fit.at(5.0).re);
    }

    #[test]
    fn a_table_from_a_known_prony_model_is_fitted_back() {
        let truth = Prony {
            relaxed: 6.0e6,
            branches: vec![
                Branch {
                    stiffness: 1.0e6,
                    tau_s: 1.0 / (2.0 * std::f64::consts::PI * 20.0),
                },
                Branch {
                    stiffness: 0.8e6,
                    tau_s: 1.0 / (2.0 * std::f64::consts::PI * 200.0),
                },
                Branch {
                    stiffness: 1.2e6,
                    tau_s: 1.0 / (2.0 * std::f64::consts::PI * 1500.0),
                },
            ],
        };
        let rows: Vec<[f64; 3]> = log_grid([5.0, 2000.0], 10.0)
            .into_iter()
            .map(|f| {
                let k = truth.at(f);
                [f, k.re, k.im / k.re]
            })
            .collect();
        let target = Target::Table(rows);
        let (fit, q) = Prony::fit(&target, [5.0, 2000.0]);
        assert!(
            q.storage_error < 0.01 && q.loss_factor_error < 0.05,
            "{q:?} {fit:?}"
        );
    }

    #[test]
    fn every_fit_is_passive() {
        for target in [
            constant_q(),
            Target::Table(vec![
                [10.0, 7.9e6, 0.04],
                [100.0, 8.4e6, 0.05],
                [1000.0, 9.6e6, 0.07],
            ]),
            Target::Table(vec![[10.0, 1.0e6, 0.0], [1000.0, 1.0e6, 0.0]]),
        ] {
            let (fit, _) = Prony::fit(&target, [5.0, 2000.0]);
            assert!(fit.relaxed >= 0.0);
            assert!(fit
                .branches
                .iter()
                .all(|b| b.stiffness > 0.0 && b.tau_s > 0.0));
            for f in log_grid([0.1, 1e5], 10.0) {
                assert!(fit.at(f).im >= 0.0, "negative loss at {f} Hz");
            }
        }
    }
}
