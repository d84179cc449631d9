//! Undamped normal modes: K φ = ω² M φ, solved as a symmetric eigenproblem after a Cholesky
//! factorisation of M (A = L⁻¹ K L⁻ᵀ, φ = L⁻ᵀ y).

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use serde::{Deserialize, Serialize};

use super::{LinearError, LinearModel};

/// One undamped natural mode.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Mode {
    /// Hz.
    pub frequency_hz: f64,
    /// The coordinate that carries most of the mode's kinetic energy, e.g. `mount_2 z`.
    pub label: String,
    /// That coordinate's share of the kinetic energy, 0–1.
    pub participation: f64,
    /// Mass-normalised shape (φᵀ M φ = 1), in [`LinearModel::coordinates`] order.
    #[serde(skip, default = "no_shape")]
    pub shape: DVector<f64>,
}

/// What a mode read back from a report has: no shape (reports leave it out).
fn no_shape() -> DVector<f64> {
    DVector::zeros(0)
}

/// One damped mode of the system the time engines step: an oscillatory eigenvalue s of
/// [`LinearModel::state_space`]'s A (one of each conjugate pair).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DampedMode {
    /// |s| / 2π, Hz.
    pub frequency_hz: f64,
    /// −Re s / |s|.
    pub damping_ratio: f64,
}

/// Eigenvalues ω² (rad²/s²) ascending and mass-normalised shapes as columns.
struct Eigen {
    omega_squared: Vec<f64>,
    shapes: DMatrix<f64>,
}

/// Below this fraction of the largest ω², an eigenvalue is a rigid-body motion, not a mode.
const RIGID_BODY_RATIO: f64 = 1e-9;

impl LinearModel {
    fn eigen(&self) -> Result<Eigen, LinearError> {
        let n = self.len();
        let l = self
            .mass
            .clone()
            .cholesky()
            .ok_or(LinearError::MassNotPositive)?
            .unpack();
        // A = L⁻¹ K L⁻ᵀ, by two triangular solves.
        let x = l
            .solve_lower_triangular(&self.stiffness)
            .ok_or(LinearError::MassNotPositive)?;
        let a = l
            .solve_lower_triangular(&x.transpose())
            .ok_or(LinearError::MassNotPositive)?;
        let a = (&a + a.transpose()) * 0.5;
        let eig = SymmetricEigen::new(a);
        let lt = l.transpose();
        let y = eig.eigenvectors;
        let phi = lt
            .solve_upper_triangular(&y)
            .ok_or(LinearError::MassNotPositive)?;
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
        let omega_squared = order.iter().map(|&i| eig.eigenvalues[i]).collect();
        let shapes = DMatrix::from_fn(n, n, |r, c| phi[(r, order[c])]);
        Ok(Eigen {
            omega_squared,
            shapes,
        })
    }

    /// Per-coordinate shares of a mode's kinetic energy (φ_j (Mφ)_j, normalised), and the largest.
    fn dominant(&self, shape: &DVector<f64>) -> (usize, f64) {
        let m_phi = &self.mass * shape;
        let energy: Vec<f64> = shape
            .iter()
            .zip(m_phi.iter())
            .map(|(a, b)| (a * b).abs())
            .collect();
        let total: f64 = energy.iter().sum();
        let (j, e) = energy
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(j, e)| (j, *e))
            .unwrap_or((0, 0.0));
        (j, if total > 0.0 { e / total } else { 0.0 })
    }

    /// Natural frequencies and shapes, ascending. Errors if the model is not held in every direction.
    pub fn modes(&self) -> Result<Vec<Mode>, LinearError> {
        let eigen = self.eigen()?;
        let max = eigen.omega_squared.last().copied().unwrap_or(0.0);
        if eigen
            .omega_squared
            .first()
            .is_some_and(|&w2| w2 <= RIGID_BODY_RATIO * max)
        {
            return Err(LinearError::StiffnessSingular);
        }
        Ok(eigen
            .omega_squared
            .iter()
            .enumerate()
            .map(|(i, &w2)| {
                let shape = eigen.shapes.column(i).into_owned();
                let (j, participation) = self.dominant(&shape);
                Mode {
                    frequency_hz: w2.sqrt() / (2.0 * std::f64::consts::PI),
                    label: self.coordinate_label(j),
                    participation,
                    shape,
                }
            })
            .collect())
    }

    /// The damped modes of the time engines' system, ascending in frequency: with fitted
    /// rubber, the springs, dashpots and Maxwell branches together (the branches' own
    /// relaxations are real eigenvalues and not listed).
    pub fn damped_modes(&self) -> Result<Vec<DampedMode>, LinearError> {
        let a = self.state_space()?.a;
        let eigenvalues = super::eigen::eigenvalues(&a).ok_or(LinearError::NoEigenvalues)?;
        let mut modes: Vec<DampedMode> = eigenvalues
            .iter()
            .filter(|s| s.im > 1e-9 * s.norm())
            .map(|s| DampedMode {
                frequency_hz: s.norm() / (2.0 * std::f64::consts::PI),
                damping_ratio: -s.re / s.norm(),
            })
            .collect();
        modes.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
        Ok(modes)
    }

    /// The coordinate that moves most in a rigid-body (zero-frequency) motion, if there is one.
    pub(super) fn softest_coordinate(&self) -> Option<(usize, f64)> {
        let eigen = self.eigen().ok()?;
        let max = eigen.omega_squared.last().copied()?;
        let w2 = eigen.omega_squared.first().copied()?;
        if w2 > RIGID_BODY_RATIO * max && max > 0.0 {
            return None;
        }
        let (j, _) = self.dominant(&eigen.shapes.column(0).into_owned());
        Some((j, w2))
    }
}
