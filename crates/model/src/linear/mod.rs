//! The exact linear reference: small motion about the operating point.
//!
//! Generalised coordinates are, per body, the translation of its centre of mass and its rotation
//! vector (base axes), minus locked DOFs; the base is rigid. Each bushing contributes
//! `Gᵀ K G` to the stiffness (and `Gᵀ C G` to the damping), where `G` maps the coordinates to the
//! relative motion of its two sides at its point; lever arms come from the geometry, never by hand.
//!
//! From the matrices: [`modes`](LinearModel::modes), [`frf`](LinearModel::frf) and
//! [`static_equilibrium`](LinearModel::static_equilibrium).

pub mod eigen;
mod frf;
mod modes;
mod statics;

use nalgebra::{DMatrix, DVector, Matrix3, Matrix6, Matrix6xX, Rotation3, Vector3, Vector6};

use crate::config::{Config, ConfigError, Dof, FieldError, Input};
use crate::model::{arm_map, wrench_shift, Anchor, Model, DRIVE_UNIT};
use crate::sensor::{Location, Sensor};

pub use frf::{frequency_grid, Damping, Frf, GridError, MAX_GRID_POINTS};
pub use modes::{DampedMode, Mode};
pub use statics::{Deflection, MountLoad, StaticState};

/// A generalised coordinate: one free DOF of one body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Coordinate {
    pub body: usize,
    pub dof: Dof,
}

/// One bushing's contribution, kept for transmitted forces and per-element structural damping.
#[derive(Debug, Clone)]
struct Element {
    /// 6 × n: coordinates → relative motion (b side − a side) at the bushing point.
    g: Matrix6xX<f64>,
    k: Matrix6<f64>,
    /// `k` with each fitted DOF's relaxed k₀ (see [`crate::model::Bushing::relaxed_stiffness_matrix`]).
    k_relaxed: Matrix6<f64>,
    c: Matrix6<f64>,
    loss_factor: f64,
    /// Index in [`Model::bushings`].
    bushing: usize,
}

/// Why a linear computation could not be done.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinearError {
    #[error("{what}: no mount named `{name}` (mounts: {known})")]
    UnknownMount {
        what: String,
        name: String,
        known: String,
    },
    #[error(
        "the dynamic stiffness is singular at {frequency_hz} Hz (an undamped resonance on the grid): \
         add damping or move the grid"
    )]
    Singular { frequency_hz: f64 },
    #[error("the eigenvalue problem of the damped system did not converge")]
    NoEigenvalues,
    #[error("the mass matrix is not positive definite")]
    MassNotPositive,
    #[error("the stiffness matrix is singular: the model is not held in every direction")]
    StiffnessSingular,
    #[error("{what} is not finite ({value}): {cause}")]
    NotFinite {
        what: String,
        value: f64,
        cause: String,
    },
}

/// Mass, stiffness and damping matrices of one configuration, and what they are built from.
#[derive(Debug, Clone)]
pub struct LinearModel {
    pub model: Model,
    pub coordinates: Vec<Coordinate>,
    /// kg and kg·m², n × n.
    pub mass: DMatrix<f64>,
    /// Tangent stiffness about the static equilibrium, N/m, N/rad, N·m/rad, n × n: the bushings'
    /// own ([`elastic_stiffness`](Self::elastic_stiffness)) plus what their gravity preloads add
    /// ([`preload_stiffness`](Self::preload_stiffness)). Modes, FRFs and the linear engine use it.
    pub stiffness: DMatrix<f64>,
    /// The bushings' static (relaxed, zero-frequency) stiffness about the unloaded layout, n × n;
    /// statics solves with it.
    pub elastic_stiffness: DMatrix<f64>,
    /// [`stiffness`](Self::stiffness) with each fitted bushing DOF's relaxed k₀ in place of its
    /// `stiffness` (equal to it for viscous bushings): the springs the time engines step, beside
    /// the Maxwell branches of [`state_space`](Self::state_space).
    pub relaxed_stiffness: DMatrix<f64>,
    /// Geometric stiffness of the static preloads, N·m/rad, n × n (zero without gravity). A bushing
    /// that pushes a body with force F at arm r from its centre of mass tilts with it: F stays,
    /// the arm turns, which adds (F·r)I − ½(F rᵀ + r Fᵀ) to that body's rotations. It is negative
    /// (tipping) where a unit stands on mounts below its centre of mass. The finite-rotation rapier
    /// engine has it by construction (see `linearise_about_static_load` for what leaving it out
    /// cost).
    pub preload_stiffness: DMatrix<f64>,
    /// Viscous, n × n (none from fitted DOFs).
    pub damping: DMatrix<f64>,
    elements: Vec<Element>,
    /// Each body's static rotation vector, about which the coordinates are taken (see [`body_map`]).
    attitude: Vec<Vector3<f64>>,
}

/// Matrices of one assembly (see [`assemble`]).
struct Assembly {
    mass: DMatrix<f64>,
    stiffness: DMatrix<f64>,
    relaxed: DMatrix<f64>,
    damping: DMatrix<f64>,
    elements: Vec<Element>,
}

/// One Maxwell branch of a fitted bushing DOF, as the time engines step it.
///
/// Its state e = z − u (m or rad) is the dashpot's elongation z less the DOF's deflection u (both
/// deviations from the static state, mount frame): ė = −u̇ − e/τ, and it adds −k·e to the
/// bushing's force in that DOF (the branch pulls back as a spring stretched by u − z).
#[derive(Debug, Clone)]
pub struct BranchState {
    /// Index in [`Model::bushings`].
    pub bushing: usize,
    /// Mount-frame DOF, 0–5.
    pub dof: usize,
    /// N/m or N·m/rad.
    pub stiffness: f64,
    /// s.
    pub tau_s: f64,
    /// u = pᵀ q: the DOF's deflection from the coordinates (n).
    pub p: DVector<f64>,
}

/// The continuous first-order system the time engines step: ẋ = A x + B w, y = C x, with
/// x = [q − q_static; q̇; e] (coordinates, their rates, then one state per Maxwell branch), w the
/// drive-unit wrench and y the mounts' transmitted-wrench deviations (6 per mount).
#[derive(Debug, Clone)]
pub struct StateSpace {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    /// Coordinates (n); the state has 2n + branches entries.
    pub coordinates: usize,
    pub branches: usize,
}

impl LinearModel {
    pub fn new(config: &Config) -> LinearModel {
        LinearModel::from_model(Model::new(config))
    }

    pub fn from_model(model: Model) -> LinearModel {
        let mut coordinates = Vec::new();
        // Column of each body's first DOF in the full 6·bodies layout, for selecting free DOFs.
        for (body, b) in model.bodies.iter().enumerate() {
            for dof in Dof::ALL {
                if !b.locked[dof.index()] {
                    coordinates.push(Coordinate { body, dof });
                }
            }
        }
        let unloaded = vec![Vector3::zeros(); model.bodies.len()];
        let assembly = assemble(&model, &coordinates, &unloaded);
        let n = coordinates.len();
        let mut linear = LinearModel {
            model,
            coordinates,
            mass: assembly.mass,
            elastic_stiffness: assembly.relaxed.clone(),
            relaxed_stiffness: assembly.relaxed,
            preload_stiffness: DMatrix::zeros(n, n),
            stiffness: assembly.stiffness,
            damping: assembly.damping,
            elements: assembly.elements,
            attitude: unloaded,
        };
        linear.linearise_about_static_load();
        linear
    }

    /// Under gravity the operating point is the loaded layout, not the drawing: each body has
    /// turned by its static rotation (up to a few mrad on soft layouts), which turns its lever arms
    /// and its inertia, and the preloads add their geometric stiffness. Both are first order in the
    /// load, and the finite-rotation rapier engine has both by construction: without them a
    /// two-mount unit's rigid-body modes were off by up to 0.13 %, enough to move the ringing of
    /// a mode with Q ≈ 500 by several per cent in a few seconds. Statics keeps the unloaded stiffness
    /// ([`elastic_stiffness`](Self::elastic_stiffness)): the load is what it solves for.
    fn linearise_about_static_load(&mut self) {
        if self.model.gravity == Vector3::zeros() {
            return;
        }
        let Ok(statics) = self.static_equilibrium() else {
            // Reported by the checks that follow (statics, validation).
            return;
        };
        self.attitude = self.attitude_at(&statics.displacement);
        let preload = self.geometric_stiffness(&statics.bushings, &self.attitude);
        let assembly = assemble(&self.model, &self.coordinates, &self.attitude);
        self.mass = assembly.mass;
        self.stiffness = assembly.stiffness + &preload;
        self.relaxed_stiffness = assembly.relaxed + &preload;
        self.preload_stiffness = preload;
        self.damping = assembly.damping;
        self.elements = assembly.elements;
    }

    /// The geometric stiffness of the preloads the bushings carry as `held` at the equilibrium
    /// (see [`preload_stiffness`](Self::preload_stiffness)), with the arms as they have turned.
    ///
    /// It is the linearisation of the force law the rapier engine integrates, about the loaded
    /// layout: a force f at arm r gives torque r × f with r turning, δτ = [f]×[r]× θ; a rotational
    /// bushing's torque k_r·log(R_b R_aᵀ) changes at second order by ½ k_r [φ₀]× (θ_a + θ_b). Its
    /// symmetric part is kept: at equilibrium with isotropic rotational bushings the whole term is
    /// symmetric (the antisymmetric parts sum to the body's net static moment, zero); an
    /// anisotropic one makes that force law non-conservative at second order.
    fn geometric_stiffness(
        &self,
        held: &[statics::Deflection],
        attitude: &Attitude,
    ) -> DMatrix<f64> {
        // Over every body's three rotations first, then onto the free coordinates.
        let bodies = self.model.bodies.len();
        let mut full = DMatrix::<f64>::zeros(3 * bodies, 3 * bodies);
        let mut add = |row: usize, col: usize, block: &Matrix3<f64>| {
            let mut view = full.fixed_view_mut::<3, 3>(3 * row, 3 * col);
            view += block;
        };
        for ((bushing, element), d) in self.model.bushings.iter().zip(&self.elements).zip(held) {
            // Its wrench on side a; side b feels the opposite.
            let force = d.wrench.fixed_rows::<3>(0).into_owned();
            let a = bushing.a.body();
            for (body, f, r) in [(Some(bushing.b), -force, d.arm_b), (a, force, d.arm_a)] {
                let Some(body) = body else { continue };
                add(
                    body,
                    body,
                    &(Matrix3::identity() * f.dot(&r) - r * f.transpose()),
                );
            }
            let k_r = element.k.fixed_view::<3, 3>(3, 3).into_owned();
            let half = 0.5 * k_r * d.twist.cross_matrix();
            add(bushing.b, bushing.b, &-half);
            if let Some(a) = a {
                add(bushing.b, a, &-half);
                add(a, bushing.b, &half);
                add(a, a, &half);
            }
        }
        let turn: Vec<_> = (0..bodies)
            .map(|body| {
                body_map(&self.coordinates, attitude, body)
                    .rows(3, 3)
                    .into_owned()
            })
            .collect();
        let n = self.len();
        let mut k = DMatrix::zeros(n, n);
        for (p, turn_p) in turn.iter().enumerate() {
            for (q, turn_q) in turn.iter().enumerate() {
                k += turn_p.transpose() * full.fixed_view::<3, 3>(3 * p, 3 * q) * turn_q;
            }
        }
        0.5 * (&k + k.transpose())
    }

    /// Each body's rotation vector at displacement `q` (rad, base axes).
    pub(crate) fn attitude_at(&self, q: &DVector<f64>) -> Vec<Vector3<f64>> {
        let mut attitude = vec![Vector3::zeros(); self.model.bodies.len()];
        for (c, v) in self.coordinates.iter().zip(q.iter()) {
            if c.dof.index() >= 3 {
                attitude[c.body][c.dof.index() - 3] = *v;
            }
        }
        attitude
    }

    /// Number of generalised coordinates.
    pub fn len(&self) -> usize {
        self.coordinates.len()
    }

    pub fn is_empty(&self) -> bool {
        self.coordinates.is_empty()
    }

    /// `drive_unit rx`, `mount_2 z`, …
    pub fn coordinate_label(&self, j: usize) -> String {
        let c = self.coordinates[j];
        format!("{} {}", self.model.bodies[c.body].name, c.dof)
    }

    /// Generalised force of a unit input (see [`unit_wrench`]). A locked component is carried by
    /// the lock and excites nothing.
    pub fn input_vector(&self, input: &Input) -> Result<DVector<f64>, LinearError> {
        Ok(self.excitation_matrix() * unit_wrench(&self.model, input)?)
    }

    /// The share of a unit input that a sensor reads directly (see [`feedthrough`]).
    pub fn feedthrough(&self, input: &Input, sensor: &Sensor) -> Result<f64, LinearError> {
        feedthrough(&self.model, input, sensor)
    }

    fn mount_names(&self) -> String {
        mount_names(&self.model)
    }

    /// The base-side bushings read by a sensor location, each with the map that moves its wrench to
    /// the reporting point (identity for one mount, the shift to the base origin for the total).
    fn sensor_elements(&self, sensor: &Sensor) -> Result<Vec<(usize, Matrix6<f64>)>, LinearError> {
        match &sensor.location {
            Location::Total => Ok(self
                .model
                .mounts
                .iter()
                .map(|m| (m.base_bushing, wrench_shift(&m.position)))
                .collect()),
            Location::Mount(name) => match self.model.mount_index(name) {
                Some(i) => Ok(vec![(
                    self.model.mounts[i].base_bushing,
                    Matrix6::identity(),
                )]),
                None => Err(LinearError::UnknownMount {
                    what: format!("sensor `{sensor}`"),
                    name: name.clone(),
                    known: self.mount_names(),
                }),
            },
        }
    }

    /// Generalised forces of the six excitation components (n × 6, columns force.x … torque.z).
    pub fn excitation_matrix(&self) -> DMatrix<f64> {
        let p = body_map(&self.coordinates, &self.attitude, DRIVE_UNIT);
        DMatrix::from_fn(self.len(), 6, |j, i| p[(i, j)])
    }

    /// Every Maxwell branch of the fitted bushing DOFs, bushing by bushing.
    pub fn branches(&self) -> Vec<BranchState> {
        let mut out = Vec::new();
        for e in &self.elements {
            let bushing = &self.model.bushings[e.bushing];
            let local = rotate_to_mount(bushing.rotation.matrix()) * &e.g;
            for (dof, branch) in bushing.branches() {
                out.push(BranchState {
                    bushing: e.bushing,
                    dof,
                    stiffness: branch.stiffness,
                    tau_s: branch.tau_s,
                    p: local.row(dof).transpose(),
                });
            }
        }
        out
    }

    /// The first-order system the time engines step (see [`StateSpace`]): the relaxed springs,
    /// the viscous dashpots and one state per Maxwell branch. Its response C (iωI − A)⁻¹ B is
    /// [`frf`](Self::frf) with [`Damping::Model`].
    pub fn state_space(&self) -> Result<StateSpace, LinearError> {
        let n = self.len();
        let branches = self.branches();
        let nb = branches.len();
        let m_inv = self
            .mass
            .clone()
            .cholesky()
            .ok_or(LinearError::MassNotPositive)?
            .inverse();
        let states = 2 * n + nb;
        let mut a = DMatrix::zeros(states, states);
        a.view_mut((0, n), (n, n)).fill_with_identity();
        a.view_mut((n, 0), (n, n))
            .copy_from(&(-&m_inv * &self.relaxed_stiffness));
        a.view_mut((n, n), (n, n))
            .copy_from(&(-&m_inv * &self.damping));
        for (j, branch) in branches.iter().enumerate() {
            let column = 2 * n + j;
            // −k·e in the DOF's force is +k·e·p in the generalised force.
            a.view_mut((n, column), (n, 1))
                .copy_from(&(&m_inv * &branch.p * branch.stiffness));
            a.view_mut((column, n), (1, n))
                .copy_from(&(-branch.p.transpose()));
            a[(column, column)] = -1.0 / branch.tau_s;
        }
        let mut b = DMatrix::zeros(states, 6);
        b.view_mut((n, 0), (n, 6))
            .copy_from(&(&m_inv * self.excitation_matrix()));
        let mut c = DMatrix::zeros(6 * self.model.mounts.len(), states);
        for (i, mount) in self.model.mounts.iter().enumerate() {
            let e = &self.elements[mount.base_bushing];
            c.view_mut((6 * i, 0), (6, n))
                .copy_from(&(e.k_relaxed * &e.g));
            c.view_mut((6 * i, n), (6, n)).copy_from(&(e.c * &e.g));
            let rotation =
                rotate_to_mount(self.model.bushings[e.bushing].rotation.matrix()).transpose();
            for (j, branch) in branches.iter().enumerate() {
                if branch.bushing == mount.base_bushing {
                    c.view_mut((6 * i, 2 * n + j), (6, 1))
                        .copy_from(&(rotation.column(branch.dof) * -branch.stiffness));
                }
            }
        }
        Ok(StateSpace {
            a,
            b,
            c,
            coordinates: n,
            branches: nb,
        })
    }

    /// Index of the coordinate of this body and DOF; `None` where the DOF is locked.
    pub fn coordinate_index(&self, body: usize, dof: Dof) -> Option<usize> {
        self.coordinates
            .iter()
            .position(|c| c.body == body && c.dof == dof)
    }

    /// `config` (whose fields [`Config::from_yaml_str`] has checked) if its exact model can be
    /// solved; else an error from `origin` naming the field to fix. Every configuration from a
    /// user goes through this before an engine sees it: the field checks live with the
    /// configuration, this one with the model it needs, so neither module depends on the other.
    pub fn solvable(config: Config, origin: &str) -> Result<Config, ConfigError> {
        match LinearModel::unconstrained(&config) {
            None => Ok(config),
            Some(error) => Err(ConfigError::Invalid {
                origin: origin.to_string(),
                errors: vec![error],
            }),
        }
    }

    /// YAML text as a configuration an engine can run: [`Config::from_yaml_str`], then
    /// [`LinearModel::solvable`].
    pub fn config_from_yaml(text: &str, origin: &str) -> Result<Config, ConfigError> {
        LinearModel::solvable(Config::from_yaml_str(text, origin)?, origin)
    }

    /// A file or built-in model as a configuration an engine can run: [`Config::resolve`], then
    /// [`LinearModel::solvable`].
    pub fn resolve_config(spec: &str) -> Result<Config, ConfigError> {
        LinearModel::solvable(Config::resolve(spec)?, spec)
    }

    /// `config` as a run overrides it: its excitation replaced by `excitation` (YAML, a list of
    /// `{component, signal}` as under `excitation:`) and its output rate by `rate_hz`, then
    /// validated again exactly as a file would be. `origin` names the override in errors.
    pub fn overridden(
        config: &Config,
        excitation: Option<&str>,
        rate_hz: Option<f64>,
        origin: &str,
    ) -> Result<Config, ConfigError> {
        let mut config = config.clone();
        if let Some(text) = excitation {
            config.excitation =
                crate::config::yaml::from_str(text).map_err(|e| ConfigError::Parse {
                    origin: origin.to_string(),
                    field: e.path,
                    message: e.message,
                })?;
        }
        if let Some(rate) = rate_hz {
            config.simulation.rate_hz = rate;
        }
        // Checked as it stands, not written out and read back: its tables were read from their
        // files already (#33).
        LinearModel::solvable(config.revalidated(origin)?, origin)
    }

    /// When the configuration leaves a rigid-body motion unresisted, the field to fix and why.
    pub fn unconstrained(config: &Config) -> Option<FieldError> {
        let linear = LinearModel::new(config);
        if let Some(error) = linear.mass_problem() {
            return Some(error);
        }
        if let Some(error) = linear.relaxed_problem(config) {
            return Some(error);
        }
        let (j, _) = linear.softest_coordinate()?;
        let c = linear.coordinates[j];
        let field = if c.body == DRIVE_UNIT {
            "drive_unit".to_string()
        } else {
            format!("mounts[{}]", c.body - 1)
        };
        Some(FieldError {
            reason: format!(
                "the model is unconstrained: nothing resists `{}` of {} (a free rigid-body motion \
                 at 0 Hz); lock it in `{field}.locked` or give its bushings stiffness in that direction",
                c.dof, linear.model.bodies[c.body].name
            ),
            field,
        })
    }
}

impl LinearModel {
    /// Statics, and the springs the engines step, are each fitted rubber DOF's relaxed k₀: a fit
    /// whose k₀ is nothing (a table that breaks Kramers–Kronig, a very high η: the least-squares
    /// fit puts all its stiffness into branches) can leave nothing to hold the model at 0 Hz
    /// although its storage stiffness holds it at every frequency of its band.
    fn relaxed_problem(&self, config: &Config) -> Option<FieldError> {
        // The factorisation first: the fits are the model's own, done again only to name one.
        if self.relaxed_stiffness.clone().cholesky().is_some() {
            return None;
        }
        let soft: Vec<_> = crate::model::viscoelastic::fits(config)
            .into_iter()
            .filter(|f| f.fit.relaxed <= 1e-9 * f.target.at(f.band[0]).0)
            .collect();
        let first = soft.first()?;
        let (mount, side) = first.bushing.split_once('.')?;
        let index = config.mounts.iter().position(|m| m.name == mount)?;
        let source = if first.is_measured() {
            format!("dynamic_stiffness.{}", first.dof)
        } else {
            "hysteresis".to_string()
        };
        let names: Vec<String> = soft
            .iter()
            .map(|f| format!("{} {}", f.bushing, f.dof))
            .collect();
        Some(FieldError {
            field: format!("mounts[{index}].{side}.{source}"),
            reason: format!(
                "the fitted rubber has no stiffness at 0 Hz (k₀ = 0 in {}), so nothing holds the \
                 model statically: a storage stiffness that does not rise with its loss factor \
                 breaks Kramers–Kronig (see `mountsim bushing`); give a table whose storage \
                 falls towards low frequency, or a lower loss factor",
                names.join(", ")
            ),
        })
    }
}

/// Base axes → mount frame for a bushing's 6-vectors: blockdiag(Rᵀ, Rᵀ).
fn rotate_to_mount(r: &Matrix3<f64>) -> Matrix6<f64> {
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&r.transpose());
    out.fixed_view_mut::<3, 3>(3, 3).copy_from(&r.transpose());
    out
}

/// Each body's static rotation vector (rad, base axes; zero unloaded).
type Attitude = [Vector3<f64>];

/// The body motion (translation of the centre of mass, rotation in base axes) per unit of each
/// coordinate: 6 × n. A rotation coordinate is a component of the rotation vector r, so about an
/// attitude r₀ its unit rate turns the body at J(r₀)·e (`spin`): the identity unloaded, and what
/// makes a locked component a constraint that turns with the body (holding r_x at zero at a
/// tilted attitude lets the body turn about base x by ½(r₀ × δr)_x, which moved a two-mount
/// unit's rigid-body modes 0.02 % away from those of the exact Lagrangian).
fn body_map(coordinates: &[Coordinate], attitude: &Attitude, body: usize) -> Matrix6xX<f64> {
    let spin = spin(&attitude[body]);
    let mut p = Matrix6xX::zeros(coordinates.len());
    for (j, c) in coordinates.iter().enumerate() {
        if c.body != body {
            continue;
        }
        match c.dof.index() {
            i @ 0..3 => p[(i, j)] = 1.0,
            i => p
                .fixed_view_mut::<3, 1>(3, j)
                .copy_from(&spin.column(i - 3)),
        }
    }
    p
}

/// The left Jacobian of the rotation vector: ω = J(r)·ṙ for R = exp([r]×), base axes.
fn spin(r: &Vector3<f64>) -> Matrix3<f64> {
    let angle = r.norm();
    let x = r.cross_matrix();
    // Series below 1e-4 rad: exact to round-off there, where the closed form cancels.
    let (a, b) = if angle < 1e-4 {
        (
            0.5 - angle * angle / 24.0,
            1.0 / 6.0 - angle * angle / 120.0,
        )
    } else {
        (
            (1.0 - angle.cos()) / (angle * angle),
            (angle - angle.sin()) / (angle * angle * angle),
        )
    };
    Matrix3::identity() + x * a + x * x * b
}

/// Mass, stiffness (reference and relaxed) and damping matrices and the bushing elements, with
/// each body at its `attitude` (its lever arms and inertia turn with it; the bushings' axes stay
/// with the base).
fn assemble(model: &Model, coordinates: &[Coordinate], attitude: &Attitude) -> Assembly {
    let n = coordinates.len();
    let tilt: Vec<Rotation3<f64>> = attitude.iter().map(|r| Rotation3::new(*r)).collect();
    let select = |body: usize| body_map(coordinates, attitude, body);
    let arm_map = |body: usize, point: &Vector3<f64>| {
        let b = &model.bodies[body];
        arm_map(&(tilt[body] * (point - b.center_of_mass))) * select(body)
    };

    let mut mass = DMatrix::zeros(n, n);
    for (body, b) in model.bodies.iter().enumerate() {
        let p = select(body);
        let r = tilt[body].matrix();
        let mut m = b.mass_matrix();
        m.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(r * b.inertia * r.transpose()));
        mass += p.transpose() * m * &p;
    }

    let mut stiffness = DMatrix::zeros(n, n);
    let mut relaxed = DMatrix::zeros(n, n);
    let mut damping = DMatrix::zeros(n, n);
    let mut elements = Vec::with_capacity(model.bushings.len());
    for (index, bushing) in model.bushings.iter().enumerate() {
        let b_side = arm_map(bushing.b, &bushing.point);
        let g = match bushing.a {
            Anchor::Base => b_side,
            Anchor::Body(a) => b_side - arm_map(a, &bushing.point),
        };
        let k = bushing.stiffness_matrix();
        let k_relaxed = bushing.relaxed_stiffness_matrix();
        let c = bushing.damping_matrix();
        stiffness += g.transpose() * k * &g;
        relaxed += g.transpose() * k_relaxed * &g;
        damping += g.transpose() * c * &g;
        elements.push(Element {
            g,
            k,
            k_relaxed,
            c,
            loss_factor: bushing.loss_factor,
            bushing: index,
        });
    }
    Assembly {
        mass,
        stiffness,
        relaxed,
        damping,
        elements,
    }
}

impl LinearModel {
    /// The body whose block of the mass matrix is not positive definite in floating point (each
    /// inertia is checked positive definite on its own, but a mass, an inertia and a centre of
    /// mass orders of magnitude apart can still defeat the Cholesky factorisation the modes need).
    fn mass_problem(&self) -> Option<FieldError> {
        let drawing = vec![Vector3::zeros(); self.model.bodies.len()];
        (0..self.model.bodies.len()).find_map(|body| {
            let rows: Vec<usize> = (0..self.len())
                .filter(|&j| self.coordinates[j].body == body)
                .collect();
            // As drawn and as loaded: the turned inertia can factor where the drawn one does not
            // (or the reverse), and a body the drawing cannot factor is wrong whatever the load.
            let p = body_map(&self.coordinates, &drawing, body);
            let drawn = (p.transpose() * self.model.bodies[body].mass_matrix() * &p)
                .select_rows(&rows)
                .select_columns(&rows);
            let loaded = self.mass.select_rows(&rows).select_columns(&rows);
            if rows.is_empty() || (drawn.cholesky().is_some() && loaded.cholesky().is_some()) {
                return None;
            }
            let field = if body == DRIVE_UNIT {
                "drive_unit.inertia".to_string()
            } else {
                format!("mounts[{}].inertia", body - 1)
            };
            Some(FieldError {
                reason: format!(
                    "the mass matrix of {} is not positive definite in floating point: its mass, \
                     inertia and centre of mass are too many orders of magnitude apart",
                    self.model.bodies[body].name
                ),
                field,
            })
        })
    }
}

fn mount_names(model: &Model) -> String {
    let names: Vec<&str> = model.mounts.iter().map(|m| m.name.as_str()).collect();
    names.join(", ")
}

fn actuator_index(model: &Model, input: &Input, mount: &str) -> Result<usize, LinearError> {
    model
        .mount_index(mount)
        .ok_or_else(|| LinearError::UnknownMount {
            what: format!("input `{input}`"),
            name: mount.to_string(),
            known: mount_names(model),
        })
}

/// The wrench on the drive unit at its centre of mass (base axes) of a unit input: the component
/// itself, or an actuator's moved there from its mount.
pub fn unit_wrench(model: &Model, input: &Input) -> Result<Vector6<f64>, LinearError> {
    let column = input.component.index();
    Ok(match &input.actuator {
        None => Vector6::ith(column, 1.0),
        Some(mount) => {
            let i = actuator_index(model, input, mount)?;
            model.actuator_on_unit(i).column(column).into_owned()
        }
    })
}

/// The share of a unit input that a sensor reads directly, not through the bodies' motion: an
/// actuator's reaction on the base, at its own mount and in the total; 0 otherwise.
pub fn feedthrough(model: &Model, input: &Input, sensor: &Sensor) -> Result<f64, LinearError> {
    let Some(mount) = &input.actuator else {
        return Ok(0.0);
    };
    let i = actuator_index(model, input, mount)?;
    let (own, total) = model.actuator_reaction(i);
    let map = match &sensor.location {
        Location::Total => total,
        Location::Mount(name) if *name == model.mounts[i].name => own,
        Location::Mount(_) => return Ok(0.0),
    };
    Ok(map[(sensor.component.index(), input.component.index())])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arm_map_is_rigid_motion() {
        let config = crate::config::builtin("b0").unwrap().unwrap();
        let model = Model::new(&config);
        let du = &model.bodies[DRIVE_UNIT];
        let p = nalgebra::Vector3::new(0.3, -0.2, 0.1);
        let r = p - du.center_of_mass;
        let t = arm_map(&r);
        // A rotation about z by θ moves a point at r by θ ẑ × r.
        let q = nalgebra::Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 1e-3);
        let moved = t * q;
        let expected = nalgebra::Vector3::new(0.0, 0.0, 1e-3).cross(&r);
        assert!((moved.fixed_rows::<3>(0) - expected).norm() < 1e-15);
    }

    /// A unit standing on mounts a height h below its centre of mass tips like an inverted
    /// pendulum: the preloads (its weight m·g) add −m·g·h to its pitch stiffness.
    #[test]
    fn preloads_below_the_centre_of_mass_soften_pitch_by_m_g_h() {
        let mut config = crate::config::builtin("a0").unwrap().unwrap();
        config.drive_unit.locked = vec![Dof::X, Dof::Y, Dof::Rx, Dof::Rz];
        for mount in &mut config.mounts {
            mount.locked = Dof::ALL.to_vec();
        }
        let linear = LinearModel::new(&config);
        let pitch = linear.coordinate_index(DRIVE_UNIT, Dof::Ry).unwrap();
        let height =
            linear.model.mounts[0].position.z - linear.model.bodies[DRIVE_UNIT].center_of_mass.z;
        let expected = config.drive_unit.mass * linear.model.gravity.z.abs() * height;
        let found = linear.preload_stiffness[(pitch, pitch)];
        assert!(
            (found - expected).abs() < 1e-9 * expected.abs(),
            "{found} vs {expected}"
        );
        assert!(expected < 0.0);
        // Nothing else carries a preload at an arm, and without gravity there is none at all.
        assert_eq!(
            linear
                .preload_stiffness
                .iter()
                .filter(|v| **v != 0.0)
                .count(),
            1
        );
        config.gravity = crate::config::Gravity::Enabled(false);
        assert!(LinearModel::new(&config)
            .preload_stiffness
            .iter()
            .all(|v| *v == 0.0));
    }
}
