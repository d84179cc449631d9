//! Time-domain engines: one trait, two implementations with identical outputs.
//!
//! - [`linear::LinearEngine`]: the exact zero-order-hold discretisation of the linear reference
//!   (the accuracy yardstick and the fast path).
//! - [`rapier::RapierEngine`]: rigid bodies in `rapier3d-f64`, with the bushings as our own 6-DOF
//!   spring-dampers applied as forces, `n` rapier steps per tick.
//!
//! Conventions shared by both: tick k covers [t_k, t_k+1) with t_k = k·h; the input is held over
//! the tick; the sample of tick k holds the transmitted wrenches at t_k and the input applied during
//! the tick. The state is the deviation from static equilibrium in the linear model's coordinates
//! (positions, then velocities), so both engines can be compared state for state.

pub mod identify;
pub mod linear;
pub mod modal;
pub mod rapier;

use nalgebra::DVector;

use crate::excitation::Wrench;
use mountsim_model::linear::{LinearError, LinearModel};

/// What one tick produced. Allocated once, refilled every tick.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub tick: u64,
    /// Each mount's transmitted wrench: its base-side bushing's wrench on the base, base axes, at the
    /// mount's position (N, N·m).
    pub mounts: Vec<Wrench>,
    /// Each mount's ideal transmitted wrench, kept here when a mount has a load cell and `mounts`
    /// holds what the load cells read (see [`crate::rig::LoadCells`]); engines do not write it.
    pub ideal: Vec<Wrench>,
    /// Sum over mounts of the ideal wrenches, moments about the base origin.
    pub total: Wrench,
    /// The wrench applied to the drive unit during this tick (drive_unit frame).
    pub applied: Wrench,
}

impl Sample {
    pub fn new(mounts: usize) -> Self {
        Sample {
            tick: 0,
            mounts: vec![[0.0; 6]; mounts],
            ideal: vec![[0.0; 6]; mounts],
            total: [0.0; 6],
            applied: [0.0; 6],
        }
    }

    /// Fills `total` from `mounts`, moving each moment to the base origin (τ + p × f: what
    /// [`mountsim_model::model::wrench_shift`] does, without building its matrix every tick).
    fn sum_mounts(&mut self, positions: &[nalgebra::Vector3<f64>]) {
        let mut total = [0.0; 6];
        for (w, p) in self.mounts.iter().zip(positions) {
            let moment = p.cross(&nalgebra::Vector3::new(w[0], w[1], w[2]));
            for i in 0..3 {
                total[i] += w[i];
                total[3 + i] += w[3 + i] + moment[i];
            }
        }
        self.total = total;
    }
}

/// Which engine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EngineKind {
    Rapier,
    Linear,
}

impl EngineKind {
    pub fn name(self) -> &'static str {
        match self {
            EngineKind::Rapier => "rapier",
            EngineKind::Linear => "linear",
        }
    }
}

/// Why an engine stopped or refused to start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    #[error(
        "the state of {body} became non-finite at t = {time_s:.6} s (tick {tick}); \
         the run is stopped and what was recorded so far is kept"
    )]
    NonFinite {
        body: String,
        tick: u64,
        time_s: f64,
    },
    #[error(
        "{body} moved {displacement:.3} {unit} from rest at t = {time_s:.6} s (tick {tick}): the run \
         diverged (the small-motion model has no meaning this far out); the run is stopped and what \
         was recorded so far is kept"
    )]
    Diverged {
        body: String,
        tick: u64,
        time_s: f64,
        displacement: f64,
        unit: &'static str,
    },
    #[error(
        "the configuration is too stiff for {substeps} substeps at {rate_hz} Hz: its highest mode \
         ({highest_hz:.1} Hz, {label}) gives ω·h/n = {omega_h:.3} against a limit of {limit} \
         (explicit stepping loses accuracy, and is unstable at 2): step it with {needed} substeps \
         or more (chosen automatically when none are given), or with the linear engine"
    )]
    TooStiff {
        substeps: u32,
        rate_hz: f64,
        highest_hz: f64,
        label: String,
        omega_h: f64,
        limit: f64,
        needed: u32,
    },
    #[error("the model cannot be stepped: {0}")]
    Model(#[from] LinearError),
    #[error("the model has no coordinates to step")]
    NoCoordinates,
    /// A builder's setting out of its range.
    #[error("{setting} must be {rule}, got {value}")]
    Setting {
        setting: &'static str,
        value: f64,
        rule: &'static str,
    },
}

/// A time-domain engine.
pub trait Engine: Send {
    fn kind(&self) -> EngineKind;

    /// The tick period, s.
    fn period(&self) -> f64;

    /// Number of mounts (entries of [`Sample::mounts`]).
    fn mounts(&self) -> usize;

    /// Rapier steps per tick; `None` for an engine that does not substep.
    fn substeps(&self) -> Option<u32> {
        None
    }

    /// What a user should know about how this engine steps this model, if anything (the linear
    /// engine falling back to its dense form, and why).
    fn caveat(&self) -> Option<String> {
        None
    }

    /// Advances one tick with `input` (drive-unit wrench) held over it and fills `out` for this tick.
    fn step(&mut self, input: &Wrench, out: &mut Sample) -> Result<(), EngineError>;

    /// The state as deviation from static equilibrium, linear-model coordinates: q, then q̇, then
    /// the rubber's branch states in [`mountsim_model::linear::LinearModel::branches`] order.
    fn state(&self) -> DVector<f64>;

    /// Sets the state (same layout as [`Engine::state`]); the tick counter is kept.
    fn set_state(&mut self, state: &DVector<f64>);

    /// The largest motion of each body from its unloaded pose over the ticks stepped so far.
    fn motion(&self) -> &[BodyMotion];
}

/// The exact model holds for small motions: beyond these a run's rapier and linear results part
/// (finite rotations, moving lever arms), and the run says so.
pub const SMALL_TRANSLATION_M: f64 = 1e-3;
/// Rotation beyond which the small-angle assumption is reported as broken (0.57°), rad.
pub const SMALL_ROTATION_RAD: f64 = 0.01;

/// How far one body moved from its unloaded pose over a run (static sag included).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BodyMotion {
    pub body: String,
    /// Largest |translation| of its centre of mass, m.
    pub translation_m: f64,
    /// Largest rotation angle, rad.
    pub rotation_rad: f64,
}

impl BodyMotion {
    /// Why this motion breaks the exact model's small-motion assumption, if it does.
    pub fn small_motion_warning(&self) -> Option<String> {
        let over_t = self.translation_m > SMALL_TRANSLATION_M;
        let over_r = self.rotation_rad > SMALL_ROTATION_RAD;
        (over_t || over_r).then(|| {
            format!(
                "{} moved {:.3} mm and turned {:.4} rad (small motion: up to {} mm and {} rad): \
                 the exact (linear) model does not describe this run, and the engines may disagree",
                self.body,
                self.translation_m * 1e3,
                self.rotation_rad,
                SMALL_TRANSLATION_M * 1e3,
                SMALL_ROTATION_RAD
            )
        })
    }

    /// `translation_m,rotation_rad`, as recorded in a bag's metadata.
    pub fn to_record(&self) -> String {
        format!("{:e},{:e}", self.translation_m, self.rotation_rad)
    }

    /// The inverse of [`BodyMotion::to_record`].
    pub fn from_record(body: &str, text: &str) -> Option<BodyMotion> {
        let (t, r) = text.split_once(',')?;
        Some(BodyMotion {
            body: body.to_string(),
            translation_m: t.trim().parse().ok()?,
            rotation_rad: r.trim().parse().ok()?,
        })
    }
}

/// Keeps the running maxima of [`BodyMotion`] without allocating per tick.
#[derive(Debug, Clone)]
pub(crate) struct MotionTracker {
    bodies: Vec<BodyMotion>,
    /// The maxima squared, so that a tick that sets no new maximum takes no square root.
    squared: Vec<[f64; 2]>,
}

impl MotionTracker {
    pub(crate) fn new(names: impl IntoIterator<Item = String>) -> MotionTracker {
        let bodies: Vec<BodyMotion> = names
            .into_iter()
            .map(|body| BodyMotion {
                body,
                translation_m: 0.0,
                rotation_rad: 0.0,
            })
            .collect();
        let squared = vec![[0.0; 2]; bodies.len()];
        MotionTracker { bodies, squared }
    }

    /// Takes one body's squared translation and rotation magnitudes at a tick.
    pub(crate) fn observe_squared(&mut self, body: usize, translation_m2: f64, rotation_rad2: f64) {
        let [t2, r2] = &mut self.squared[body];
        if translation_m2 > *t2 {
            *t2 = translation_m2;
            self.bodies[body].translation_m = translation_m2.sqrt();
        }
        if rotation_rad2 > *r2 {
            *r2 = rotation_rad2;
            self.bodies[body].rotation_rad = rotation_rad2.sqrt();
        }
    }

    pub(crate) fn motion(&self) -> &[BodyMotion] {
        &self.bodies
    }

    /// A body's largest translation² and rotation² so far.
    pub(crate) fn largest_squared(&self, body: usize) -> [f64; 2] {
        self.squared[body]
    }
}

/// Beyond these a run is declared diverged: mounts deflect by millimetres, not decimetres.
pub const DIVERGED_TRANSLATION_M: f64 = 0.1;
/// Rotation from rest beyond which a run is declared diverged, rad.
pub const DIVERGED_ROTATION_RAD: f64 = 0.5;

/// The largest ω·h/n accepted before a run: (ωh)²/24 ≈ 1 % frequency error at that mode.
pub const STIFFNESS_LIMIT: f64 = 0.5;
/// What `--substeps auto` aims for: about 0.1 % frequency error at the highest mode.
pub const AUTO_SUBSTEP_TARGET: f64 = 0.155;

/// Checks the highest natural frequency against the substep, or (with `substeps = None`) chooses
/// enough substeps. Returns the substep count to use.
pub fn choose_substeps(
    linear: &LinearModel,
    rate_hz: f64,
    substeps: Option<u32>,
) -> Result<u32, EngineError> {
    let modes = linear.modes()?;
    let highest = modes.last().ok_or(EngineError::NoCoordinates)?;
    let omega_h = 2.0 * std::f64::consts::PI * highest.frequency_hz / rate_hz;
    match substeps {
        None => Ok(((omega_h / AUTO_SUBSTEP_TARGET).ceil() as u32).max(1)),
        Some(n) => {
            if omega_h / f64::from(n) > STIFFNESS_LIMIT {
                Err(EngineError::TooStiff {
                    substeps: n,
                    rate_hz,
                    highest_hz: highest.frequency_hz,
                    label: highest.label.clone(),
                    omega_h: omega_h / f64::from(n),
                    limit: STIFFNESS_LIMIT,
                    needed: (omega_h / STIFFNESS_LIMIT).ceil() as u32,
                })
            } else {
                Ok(n)
            }
        }
    }
}

/// Builds the engine of that kind for a configuration.
pub fn build(
    kind: EngineKind,
    config: &mountsim_model::config::Config,
    substeps: Option<u32>,
) -> Result<Box<dyn Engine>, EngineError> {
    let linear = LinearModel::new(config);
    let rate = config.simulation.rate_hz;
    Ok(match kind {
        EngineKind::Linear => Box::new(linear::LinearEngine::new(&linear, rate)?),
        EngineKind::Rapier => {
            let n = choose_substeps(&linear, rate, substeps)?;
            Box::new(rapier::RapierEngine::new(&linear, rate, n)?)
        }
    })
}
