//! What an engine really computes, identified from its own response: the one-step map
//! x(k+1) = A x(k) + B u(k) by finite differences of the state, and its modes (s = ln λ / h).

use nalgebra::{DMatrix, DVector};

use super::{Engine, EngineError, Sample};

/// A discrete mode of an identified step map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscreteMode {
    /// |s|/2π, Hz.
    pub frequency_hz: f64,
    /// −Re s / |s|.
    pub damping_ratio: f64,
}

/// The engine's one-step map A (2n × 2n), by central differences of size `delta` around the
/// equilibrium with zero input. The engine's state is left at equilibrium.
pub fn step_map(engine: &mut dyn Engine, delta: f64) -> Result<DMatrix<f64>, EngineError> {
    let n2 = engine.state().len();
    let mut sample = Sample::new(engine.mounts());
    let mut a = DMatrix::zeros(n2, n2);
    let zero = [0.0; 6];
    for j in 0..n2 {
        let mut column = DVector::zeros(n2);
        for sign in [1.0, -1.0] {
            let mut x = DVector::zeros(n2);
            x[j] = sign * delta;
            engine.set_state(&x);
            engine.step(&zero, &mut sample)?;
            column += engine.state() * sign;
        }
        a.set_column(j, &(column / (2.0 * delta)));
    }
    engine.set_state(&DVector::zeros(n2));
    Ok(a)
}

/// Oscillatory modes of a step map with period `h`, ascending in frequency (one per conjugate pair).
pub fn modes(a: &DMatrix<f64>, h: f64) -> Vec<DiscreteMode> {
    // None (did not converge) leaves no modes, which `mode_error` reports as a mismatch.
    let eigenvalues = mountsim_model::linear::eigen::eigenvalues(a).unwrap_or_default();
    let mut modes: Vec<DiscreteMode> = eigenvalues
        .iter()
        .filter(|l| l.im > 0.0)
        .map(|l| {
            let s = l.ln() / h;
            DiscreteMode {
                frequency_hz: s.norm() / (2.0 * std::f64::consts::PI),
                damping_ratio: -s.re / s.norm(),
            }
        })
        .collect();
    modes.sort_by(|x, y| x.frequency_hz.total_cmp(&y.frequency_hz));
    modes
}

/// How far an engine's own modes are from the exact model's, relative.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModeError {
    /// Worst over the modes a mount ring carries most of (the highest, the hardest to integrate).
    pub mounts: f64,
    /// Worst over every mode.
    pub all: f64,
}

/// The modes of `engine`'s identified step map against the exact ones of `linear` (paired in
/// ascending order; the engine must have been built from the same configuration).
pub fn mode_error(
    engine: &mut dyn Engine,
    linear: &mountsim_model::linear::LinearModel,
) -> Result<ModeError, EngineError> {
    let h = engine.period();
    let identified = modes(&step_map(engine, 1e-7)?, h);
    let exact = linear.modes()?;
    // With rubber the engines step a damped system whose modes sit apart from the undamped ones:
    // its own modes are the reference, each labelled as the undamped mode of its rank.
    let frequencies: Vec<f64> = if linear.branches().is_empty() {
        exact.iter().map(|m| m.frequency_hz).collect()
    } else {
        let damped = linear.damped_modes()?;
        damped.iter().map(|m| m.frequency_hz).collect()
    };
    let unit = &linear.model.bodies[mountsim_model::model::DRIVE_UNIT].name;
    let mut error = ModeError {
        mounts: 0.0,
        all: 0.0,
    };
    for ((m, e), f) in identified.iter().zip(&exact).zip(&frequencies) {
        let relative = (m.frequency_hz - f).abs() / f;
        error.all = error.all.max(relative);
        if !e.label.starts_with(unit.as_str()) {
            error.mounts = error.mounts.max(relative);
        }
    }
    if identified.len() != exact.len() || frequencies.len() != exact.len() {
        error.all = f64::INFINITY;
    }
    Ok(error)
}
