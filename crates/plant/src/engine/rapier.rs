//! The drive unit and mount rings as rigid bodies in `rapier3d-f64`.
//!
//! Each bushing is our own zero-length 6-DOF linear spring-damper, computed from the relative pose and
//! twist of the two bodies it joins and applied as forces and torques before every substep (`n`
//! substeps of h/n per tick). Rapier's joint motors are not used: their backward-Euler formulation
//! damps the mount resonances by 4–10 dB (see the measured notes). f64 throughout, because
//! micrometre vibration on metre-scale positions is lost in f32.
//!
//! This world has no colliders, contacts or joints, so rapier's pipeline (broad and narrow phase,
//! islands, a constraint solver with nothing to solve, CCD) is not run: it was about two thirds of
//! the cost (b0 ran 2.9× faster without it) and allocated in every step. Each substep does what that pipeline does to a free dynamic body, and
//! only that ([`RapierEngine::integrate`]): rapier's symplectic Euler (no numerical damping) with
//! its effective inverse mass and world inertia, its gyroscopic correction
//! ([`RigidBody::angvel_with_gyroscopic_forces`]) and its linearised quaternion update, on the
//! bodies of a rapier [`RigidBodySet`]. Finite rotations and gyroscopic terms stay: that is what
//! this engine is for beside the linear one.
//!
//! A bushing with fitted rubber ([`mountsim_model::model::viscoelastic`]) has its relaxed springs k₀ here
//! and its Maxwell branches beside them ([`Rubber`]), one state per branch, each advanced exactly
//! over each substep.

use nalgebra::{DVector, Matrix3, Vector3};
use rapier3d_f64::math::{Pose, Rotation, Vector};
use rapier3d_f64::prelude::{
    ColliderSet, LockedAxes, MassProperties, RigidBody, RigidBodyBuilder, RigidBodyHandle,
    RigidBodySet,
};

use super::{Engine, EngineError, EngineKind, Sample};
use crate::excitation::Wrench;
use mountsim_model::config::Dof;
use mountsim_model::linear::LinearModel;
use mountsim_model::model::{Anchor, DRIVE_UNIT};

/// 3 × 3 in base axes, row-major, for allocation-free products with glam vectors.
type Mat3 = [[f64; 3]; 3];

fn to_mat3(m: &Matrix3<f64>) -> Mat3 {
    [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ]
}

fn mul(m: &Mat3, v: Vector) -> Vector {
    Vector::new(
        m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z,
        m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
        m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z,
    )
}

fn vec(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

/// The rotation vector of a quaternion. glam's `to_scaled_axis` returns zero below about 1e-8 rad
/// (it uses acos(w)); 2·atan2(|v|, w) reads micro-radians correctly.
pub fn rotation_vector(q: Rotation) -> Vector {
    let (v, w) = if q.w < 0.0 {
        (Vector::new(-q.x, -q.y, -q.z), -q.w)
    } else {
        (Vector::new(q.x, q.y, q.z), q.w)
    };
    let s = v.length();
    if s < 1e-300 {
        return v * 2.0;
    }
    v * (2.0 * s.atan2(w) / s)
}

/// A bushing ready for force evaluation.
#[derive(Debug, Clone)]
struct Element {
    /// Index into the engine's bodies; `None` for the base.
    a: Option<usize>,
    b: usize,
    /// The attachment point in each side's body frame (at rest the same world point).
    local_a: Vector,
    local_b: Vector,
    /// World point for the base side.
    point: Vector,
    k_t: Mat3,
    k_r: Mat3,
    c_t: Mat3,
    c_r: Mat3,
    /// Index of the mount whose transmitted wrench this is (base-side bushings only).
    mount: Option<usize>,
    /// Index in [`RapierEngine::rubber`] where the bushing has fitted DOFs.
    rubber: Option<usize>,
}

/// One Maxwell branch's exact update over a substep (see [`Rubber`]).
#[derive(Debug, Clone, Copy)]
struct BranchStep {
    /// N/m or N·m/rad.
    stiffness: f64,
    /// e^(−dt/τ).
    decay: f64,
    /// What the deflection's change over the substep and its rate at the end add to −e.
    per_change: f64,
    per_rate: f64,
}

impl BranchStep {
    /// For a branch of relaxation time `tau_s` and substeps of `dt` s.
    ///
    /// ė = −u̇ − e/τ over [0, dt] with u quadratic through its value at both ends and its rate w
    /// at the end (rapier's positions and the velocity the damping is read at): e(dt) =
    /// a·e(0) − 2(φ₁ − φ₂)·Δu − dt(2φ₂ − φ₁)·w, with a = e^(−x), x = dt/τ, φ₁ = (1 − a)/x and
    /// φ₂ = (x − 1 + a)/x². Exact for such u, so a fast branch (τ ≪ dt) is the dashpot kτ at the
    /// current rate and a slow one a spring, with no step-size limit of its own.
    fn new(stiffness: f64, tau_s: f64, dt: f64) -> BranchStep {
        let x = dt / tau_s;
        let phi1 = -(-x).exp_m1() / x;
        let phi2 = if x < 1e-3 {
            0.5 - x / 6.0 + x * x / 24.0 - x * x * x / 120.0
        } else {
            (x + (-x).exp_m1()) / (x * x)
        };
        BranchStep {
            stiffness,
            decay: (-x).exp(),
            per_change: 2.0 * (phi1 - phi2),
            per_rate: dt * (2.0 * phi2 - phi1),
        }
    }
}

/// The Maxwell branches of one bushing's fitted DOFs, stepped beside its relaxed springs.
///
/// Each branch's state e = z − u (its dashpot's elongation less the DOF's deflection, mount
/// frame) adds −k·e to that DOF's force; it starts at zero (relaxed at the static state).
#[derive(Debug, Clone)]
struct Rubber {
    /// Base axes → mount frame.
    to_mount: Mat3,
    /// Mount frame → base axes.
    to_base: Mat3,
    /// (DOF 0–5, its branches' range in `steps` and `states`).
    dofs: Vec<(usize, std::ops::Range<usize>)>,
    steps: Vec<BranchStep>,
    states: Vec<f64>,
    /// The deflection (mount frame) when the states were last advanced; `None` before the first
    /// substep.
    previous: Option<[f64; 6]>,
    /// The branches' force per DOF (mount frame) at their states.
    force: [f64; 6],
}

impl Rubber {
    /// Sets the states (zero: relaxed) from `states`, in order; the next substep starts from them.
    fn set(&mut self, states: &mut impl Iterator<Item = f64>) {
        for e in self.states.iter_mut() {
            *e = states.next().unwrap_or(0.0);
        }
        self.previous = None;
        for (dof, range) in &self.dofs {
            self.force[*dof] = -self.steps[range.clone()]
                .iter()
                .zip(&self.states[range.clone()])
                .map(|(step, e)| step.stiffness * e)
                .sum::<f64>();
        }
    }

    /// Advances the states to deflection `u` with rate `w` (mount frame) and returns the
    /// change of the branches' force (mount frame).
    /// On the first call after [`relax`](Self::relax) or a set state the states are already
    /// those at `u`: they are kept, and only the force is read.
    fn advance(&mut self, u: [f64; 6], w: [f64; 6]) -> [f64; 6] {
        let previous = self.previous.replace(u);
        let mut change = [0.0; 6];
        for (dof, range) in &self.dofs {
            let mut force = 0.0;
            for (step, e) in self.steps[range.clone()]
                .iter()
                .zip(&mut self.states[range.clone()])
            {
                if let Some(previous) = previous {
                    let delta = u[*dof] - previous[*dof];
                    *e = step.decay * *e - step.per_change * delta - step.per_rate * w[*dof];
                }
                // A state left alone decays into subnormal numbers, which cost ~100× each.
                if e.abs() < super::modal::FLUSH_BELOW {
                    *e = 0.0;
                }
                force -= step.stiffness * *e;
            }
            change[*dof] = force - self.force[*dof];
            self.force[*dof] = force;
        }
        change
    }
}

fn split(v: [f64; 6]) -> (Vector, Vector) {
    (Vector::new(v[0], v[1], v[2]), Vector::new(v[3], v[4], v[5]))
}

fn join(t: Vector, r: Vector) -> [f64; 6] {
    [t.x, t.y, t.z, r.x, r.y, r.z]
}

/// Per-tick working values of a body (reused; no allocation per tick).
#[derive(Debug, Clone, Copy)]
struct BodyScratch {
    position: Vector,
    rotation: Rotation,
    velocity: Vector,
    angular_velocity: Vector,
    force: Vector,
    torque: Vector,
}

impl Default for BodyScratch {
    fn default() -> Self {
        BodyScratch {
            position: Vector::ZERO,
            rotation: Rotation::IDENTITY,
            velocity: Vector::ZERO,
            angular_velocity: Vector::ZERO,
            force: Vector::ZERO,
            torque: Vector::ZERO,
        }
    }
}

/// Per-tick working values of a bushing: its attachment points and its wrench on side a.
#[derive(Debug, Clone, Copy, Default)]
struct ElementScratch {
    pa: Vector,
    pb: Vector,
    /// Its deflection: the translation pb − pa and the rotation vector, base axes.
    stretch: Vector,
    twist: Vector,
    force: Vector,
    torque: Vector,
}

/// Constant mass properties used to advance velocities half a step.
#[derive(Debug, Clone, Copy)]
struct BodyProps {
    inv_mass: f64,
    inv_inertia: Mat3,
    locked: [bool; 6],
}

impl BodyProps {
    /// Some rotations locked and some free: held by [`hold_rotation`](Self::hold_rotation), not
    /// by rapier's locked axes.
    fn turns_partly(&self) -> bool {
        turns_partly(&self.locked)
    }

    /// Zeroes the locked components of a linear and an angular rate (velocity or acceleration);
    /// a partly locked rotation is left to [`hold_rotation`](Self::hold_rotation).
    fn hold_locked(&self, linear: &mut Vector, angular: &mut Vector) {
        let partly = self.turns_partly();
        for i in 0..3 {
            if self.locked[i] {
                linear[i] = 0.0;
            }
            if self.locked[3 + i] && !partly {
                angular[i] = 0.0;
            }
        }
    }

    /// Holds a partly locked rotation as the exact model does: a locked rotation-vector component
    /// r_l stays zero, so the angular rate (velocity or acceleration) must keep ṙ_l = (J(r)⁻¹ ω)_l
    /// at zero, J the rotation vector's left Jacobian at the attitude `r`. The rate is projected
    /// onto that constraint through the inverse inertia `inverse` (base axes): the lock's reaction
    /// torque, which is the exact constrained dynamics, products of inertia and all. Rapier's own
    /// locked axes zero a base axis of the inverse inertia instead, which gives the free axes
    /// (J⁻¹)_ff where a constrained body has (J_ff)⁻¹ (8.6 % of a mount force on a random layout
    /// with ry locked), and at a tilted attitude holds ω_l rather than ṙ_l: 0.01 % on the
    /// rigid-body modes of a two-mount unit under gravity, against the Lagrangian.
    fn hold_rotation(&self, r: Vector, angular: &mut Vector, inverse: impl Fn(Vector) -> Vector) {
        if !self.turns_partly() {
            return;
        }
        let angle2 = r.length_squared();
        let c = if angle2 < 1e-8 {
            1.0 / 12.0 + angle2 / 720.0
        } else {
            let angle = angle2.sqrt();
            1.0 / angle2 - (1.0 + angle.cos()) / (2.0 * angle * angle.sin())
        };
        // Row l of J⁻¹ = I − ½[r]× + c[r]×², as a vector: e_l + ½ r × e_l + c r × (r × e_l).
        let row = |l: usize| {
            let e = [Vector::X, Vector::Y, Vector::Z][l];
            e + 0.5 * r.cross(e) + c * r.cross(r.cross(e))
        };
        // One or two locked (`turns_partly`), found without allocating: this runs every substep.
        let mut locked = (0..3).filter(|&l| self.locked[3 + l]);
        match (locked.next(), locked.next()) {
            (Some(l), None) => {
                let (a, g) = (row(l), inverse(row(l)));
                *angular -= g * (a.dot(*angular) / a.dot(g));
            }
            (Some(l), Some(m)) => {
                let (a, b) = (row(l), row(m));
                let (ga, gb) = (inverse(a), inverse(b));
                let (saa, sab, sba, sbb) = (a.dot(ga), a.dot(gb), b.dot(ga), b.dot(gb));
                let (ua, ub) = (a.dot(*angular), b.dot(*angular));
                let det = saa * sbb - sab * sba;
                let (la, lb) = ((sbb * ua - sab * ub) / det, (saa * ub - sba * ua) / det);
                *angular -= ga * la + gb * lb;
            }
            _ => {}
        }
    }
}

/// Whether a body with these locked DOFs has some rotations locked and some free.
fn turns_partly(locked: &[bool; 6]) -> bool {
    let rotations = &locked[3..];
    rotations.contains(&true) && rotations.contains(&false)
}

/// Adds a bushing's wrench (on side a, at its points) to both sides' accumulators.
fn accumulate(
    bodies: &mut [BodyScratch],
    e: &Element,
    s: &ElementScratch,
    force: Vector,
    torque: Vector,
) {
    // A stretched element pulls its ends together: +W on side a, −W on side b.
    let b = &mut bodies[e.b];
    let arm_b = s.pb - b.position;
    b.force -= force;
    b.torque -= torque + arm_b.cross(force);
    if let Some(a) = e.a {
        let a = &mut bodies[a];
        let arm_a = s.pa - a.position;
        a.force += force;
        a.torque += torque + arm_a.cross(force);
    }
}

/// The branches of `bushing`'s fitted DOFs, relaxed, for substeps of `dt` s.
fn rubber_of(bushing: &mountsim_model::model::Bushing, dt: f64) -> Rubber {
    let r = bushing.rotation.matrix();
    let (mut dofs, mut steps) = (Vec::new(), Vec::new());
    for dof in 0..6 {
        let start = steps.len();
        steps.extend(
            bushing
                .branches()
                .filter(|(d, _)| *d == dof)
                .map(|(_, b)| BranchStep::new(b.stiffness, b.tau_s, dt)),
        );
        if steps.len() > start {
            dofs.push((dof, start..steps.len()));
        }
    }
    Rubber {
        to_mount: to_mat3(&r.transpose()),
        to_base: to_mat3(r),
        dofs,
        states: vec![0.0; steps.len()],
        steps,
        previous: None,
        force: [0.0; 6],
    }
}

/// Rapier bodies for one configuration.
pub struct RapierEngine {
    bodies_set: RigidBodySet,
    gravity: Vector,
    /// Substep length h/n, s.
    dt: f64,
    handles: Vec<RigidBodyHandle>,
    names: Vec<String>,
    /// Rest centre of mass per body.
    rest: Vec<Vector>,
    /// Static-equilibrium offset of each body (translation, rotation vector), for the state.
    equilibrium: Vec<[f64; 6]>,
    /// (body, dof) of each linear-model coordinate.
    coordinates: Vec<(usize, Dof)>,
    elements: Vec<Element>,
    rubber: Vec<Rubber>,
    props: Vec<BodyProps>,
    bodies: Vec<BodyScratch>,
    scratch: Vec<ElementScratch>,
    mount_positions: Vec<Vector3<f64>>,
    substeps: u32,
    period: f64,
    tick: u64,
    /// The input of the tick before (zero before the first): see [`Engine::step`].
    held: Wrench,
    motion: super::MotionTracker,
}

impl RapierEngine {
    pub fn new(
        linear: &LinearModel,
        rate_hz: f64,
        substeps: u32,
    ) -> Result<RapierEngine, EngineError> {
        let model = &linear.model;
        let period = 1.0 / rate_hz;
        let mut bodies_set = RigidBodySet::new();

        let statics = linear.static_equilibrium()?;
        let mut equilibrium = vec![[0.0; 6]; model.bodies.len()];
        for (j, c) in linear.coordinates.iter().enumerate() {
            equilibrium[c.body][c.dof.index()] = statics.displacement[j];
        }

        let mut handles = Vec::with_capacity(model.bodies.len());
        let mut rest = Vec::with_capacity(model.bodies.len());
        for (i, body) in model.bodies.iter().enumerate() {
            let mut mask = 0u8;
            let partly = turns_partly(&body.locked);
            for dof in Dof::ALL {
                // A partly locked rotation is held by `hold_rotation`.
                if body.locked[dof.index()] && !(partly && dof.index() >= 3) {
                    mask |= 1 << dof.index();
                }
            }
            let e = equilibrium[i];
            let com = vec(&body.center_of_mass);
            let j = body.inertia;
            let inertia = rapier3d_f64::math::Matrix::from_cols_array(&[
                j[(0, 0)],
                j[(1, 0)],
                j[(2, 0)],
                j[(0, 1)],
                j[(1, 1)],
                j[(2, 1)],
                j[(0, 2)],
                j[(1, 2)],
                j[(2, 2)],
            ]);
            let builder = RigidBodyBuilder::dynamic()
                .translation(com + Vector::new(e[0], e[1], e[2]))
                .rotation(Vector::new(e[3], e[4], e[5]))
                .additional_mass_properties(MassProperties::with_inertia_matrix(
                    Vector::ZERO,
                    body.mass,
                    inertia,
                ))
                .locked_axes(LockedAxes::from_bits_truncate(mask))
                .can_sleep(false)
                .ccd_enabled(false);
            let handle = bodies_set.insert(builder);
            // What the pipeline would do on its first step: the local and world mass properties
            // from the (here only additional) mass, which the integration reads.
            bodies_set[handle].recompute_mass_properties_from_colliders(&ColliderSet::new());
            handles.push(handle);
            rest.push(com);
        }

        let mount_of = |bushing: usize| model.mounts.iter().position(|m| m.base_bushing == bushing);
        let dt = period / f64::from(substeps);
        let mut rubber = Vec::new();
        let elements: Vec<Element> = model
            .bushings
            .iter()
            .enumerate()
            .map(|(i, bushing)| {
                let k = bushing.relaxed_stiffness_matrix();
                let c = bushing.damping_matrix();
                let block = |m: &nalgebra::Matrix6<f64>, r: usize| {
                    to_mat3(&m.fixed_view::<3, 3>(r, r).into_owned())
                };
                let point = vec(&bushing.point);
                let a = match bushing.a {
                    Anchor::Base => None,
                    Anchor::Body(a) => Some(a),
                };
                Element {
                    a,
                    b: bushing.b,
                    local_a: a.map_or(point, |a| point - rest[a]),
                    local_b: point - rest[bushing.b],
                    point,
                    k_t: block(&k, 0),
                    k_r: block(&k, 3),
                    c_t: block(&c, 0),
                    c_r: block(&c, 3),
                    mount: mount_of(i),
                    rubber: bushing.is_viscoelastic().then(|| {
                        rubber.push(rubber_of(bushing, dt));
                        rubber.len() - 1
                    }),
                }
            })
            .collect();

        let props = model
            .bodies
            .iter()
            .map(|b| BodyProps {
                inv_mass: 1.0 / b.mass,
                inv_inertia: to_mat3(&b.inertia.try_inverse().unwrap_or_else(Matrix3::zeros)),
                locked: b.locked,
            })
            .collect();
        let scratch = vec![ElementScratch::default(); elements.len()];
        Ok(RapierEngine {
            bodies_set,
            gravity: vec(&model.gravity),
            dt,
            props,
            rubber,
            bodies: vec![BodyScratch::default(); model.bodies.len()],
            scratch,
            handles,
            names: model.bodies.iter().map(|b| b.name.clone()).collect(),
            rest,
            equilibrium,
            coordinates: linear.coordinates.iter().map(|c| (c.body, c.dof)).collect(),
            elements,
            mount_positions: model.mounts.iter().map(|m| m.position).collect(),
            substeps,
            period,
            tick: 0,
            held: [0.0; 6],
            motion: super::MotionTracker::new(model.bodies.iter().map(|b| b.name.clone())),
        })
    }

    /// Rapier locks an axis at the velocity level: the angular velocity about it stays zero, but
    /// rotations about the free axes do not commute, so the attitude about a locked axis drifts
    /// (coning) and nothing restores it. On b0 with rz locked, the mount preloads drifted by 120 N in
    /// a 10 s chirp. In the exact model a locked rotation is a coordinate held at zero: hold it there.
    fn hold_locked_rotations(&mut self) {
        for (props, &h) in self.props.iter().zip(&self.handles) {
            let locked = &props.locked[3..];
            // None locked: nothing to hold; all locked: the attitude cannot change at all.
            if !props.turns_partly() {
                continue;
            }
            let rb = &mut self.bodies_set[h];
            let mut r = rotation_vector(*rb.rotation());
            let mut drifted = false;
            for (i, _) in locked.iter().enumerate().filter(|(_, &l)| l) {
                drifted |= r[i] != 0.0;
                r[i] = 0.0;
            }
            if drifted {
                rb.set_rotation(Rotation::from_scaled_axis(r), false);
            }
        }
    }

    /// Applies the bushing forces and the input; records the base-side wrenches into `out` if given.
    ///
    /// Rapier's symplectic Euler holds velocities half a step behind positions, which makes an
    /// explicit damping force lag and shifts the damped modes up (+0.25 % for the 652 Hz mount modes
    /// at 8 substeps). So the damping is evaluated at the velocity advanced half a step by the
    /// non-dissipative forces, which removes that first-order error at the cost of one more pass.
    fn apply_forces(&mut self, input: &Wrench, mut out: Option<&mut Sample>) {
        let half = 0.5 * self.dt;
        let gravity = self.gravity;
        for (state, &h) in self.bodies.iter_mut().zip(&self.handles) {
            let rb = &self.bodies_set[h];
            state.position = rb.translation();
            state.rotation = *rb.rotation();
            state.velocity = rb.linvel();
            state.angular_velocity = rb.angvel();
            state.force = Vector::ZERO;
            state.torque = Vector::ZERO;
        }
        let excitation_force = Vector::new(input[0], input[1], input[2]);
        let excitation_torque = Vector::new(input[3], input[4], input[5]);
        self.bodies[DRIVE_UNIT].force += excitation_force;
        self.bodies[DRIVE_UNIT].torque += excitation_torque;

        // Pass 1: elastic wrenches from the relative pose.
        for (e, scratch) in self.elements.iter().zip(self.scratch.iter_mut()) {
            let (pa, qa) = match e.a {
                None => (e.point, Rotation::IDENTITY),
                Some(a) => {
                    let s = &self.bodies[a];
                    (s.position + s.rotation * e.local_a, s.rotation)
                }
            };
            let b = &self.bodies[e.b];
            let pb = b.position + b.rotation * e.local_b;
            let (stretch, twist) = (pb - pa, rotation_vector(b.rotation * qa.inverse()));
            let mut force = mul(&e.k_t, stretch);
            let mut torque = mul(&e.k_r, twist);
            if let Some(r) = e.rubber {
                // The branches as they were: the half-step velocities see their force too.
                let (f, t) = split(self.rubber[r].force);
                force += mul(&self.rubber[r].to_base, f);
                torque += mul(&self.rubber[r].to_base, t);
            }
            *scratch = ElementScratch {
                pa,
                pb,
                stretch,
                twist,
                force,
                torque,
            };
            accumulate(&mut self.bodies, e, scratch, force, torque);
        }

        // Pass 2: each body's acceleration without damping, and its velocity half a step on.
        for (state, props) in self.bodies.iter_mut().zip(&self.props) {
            let mut a = state.force * props.inv_mass + gravity;
            let mut alpha = mul(&props.inv_inertia, state.torque);
            props.hold_locked(&mut a, &mut alpha);
            props.hold_rotation(rotation_vector(state.rotation), &mut alpha, |v| {
                mul(&props.inv_inertia, v)
            });
            state.velocity += a * half;
            state.angular_velocity += alpha * half;
        }

        // Pass 3: damping at those velocities; apply everything to rapier.
        for (e, scratch) in self.elements.iter().zip(self.scratch.iter_mut()) {
            let point_velocity =
                |s: &BodyScratch, p: Vector| s.velocity + s.angular_velocity.cross(p - s.position);
            let (va, wa) = match e.a {
                None => (Vector::ZERO, Vector::ZERO),
                Some(a) => {
                    let s = &self.bodies[a];
                    (point_velocity(s, scratch.pa), s.angular_velocity)
                }
            };
            let b = &self.bodies[e.b];
            let vb = point_velocity(b, scratch.pb);
            let (rate, spin) = (vb - va, b.angular_velocity - wa);
            scratch.force += mul(&e.c_t, rate);
            scratch.torque += mul(&e.c_r, spin);
            if let Some(r) = e.rubber {
                let rubber = &mut self.rubber[r];
                let m = &rubber.to_mount;
                let u = join(mul(m, scratch.stretch), mul(m, scratch.twist));
                let w = join(mul(m, rate), mul(m, spin));
                let (f, t) = split(rubber.advance(u, w));
                scratch.force += mul(&rubber.to_base, f);
                scratch.torque += mul(&rubber.to_base, t);
            }
            if let (Some(i), Some(out)) = (e.mount, out.as_deref_mut()) {
                let (f, t) = (scratch.force, scratch.torque);
                out.mounts[i] = [f.x, f.y, f.z, t.x, t.y, t.z];
            }
        }
        for s in self.bodies.iter_mut() {
            s.force = Vector::ZERO;
            s.torque = Vector::ZERO;
        }
        self.bodies[DRIVE_UNIT].force += excitation_force;
        self.bodies[DRIVE_UNIT].torque += excitation_torque;
        for (e, scratch) in self.elements.iter().zip(&self.scratch) {
            accumulate(&mut self.bodies, e, scratch, scratch.force, scratch.torque);
        }
    }

    /// Advances every body one substep under the wrench [`apply_forces`](Self::apply_forces) left
    /// in its scratch: what rapier's pipeline does to a free dynamic body, in its order. The
    /// velocity takes the force and gravity through the effective inverse mass and world inverse
    /// inertia (zero on locked axes), then rapier's gyroscopic correction at the current attitude;
    /// the pose follows with the new velocity (symplectic Euler), the rotation by rapier's
    /// linearised quaternion step, renormalised. A locked axis's velocity is held at zero (the
    /// gyroscopic term can reach it), as the exact model holds the coordinate.
    fn integrate(&mut self) {
        let dt = self.dt;
        for ((state, props), &h) in self.bodies.iter().zip(&self.props).zip(&self.handles) {
            let rb: &mut RigidBody = &mut self.bodies_set[h];
            let mass_props = rb.mass_properties();
            let inverse = mass_props.effective_world_inv_inertia;
            let force = state.force + self.gravity / props.inv_mass;
            let linvel = rb.linvel() + force * mass_props.effective_inv_mass * dt;
            let angvel = rb.angvel() + mass_props.effective_world_inv_inertia * state.torque * dt;
            rb.set_angvel(angvel, false);
            let (mut linvel, mut angvel) = (linvel, rb.angvel_with_gyroscopic_forces(dt));
            props.hold_locked(&mut linvel, &mut angvel);
            props.hold_rotation(rotation_vector(*rb.rotation()), &mut angvel, |v| {
                inverse * v
            });
            let Pose {
                translation,
                rotation,
            } = *rb.position();
            let half_turn = angvel * (0.5 * dt);
            let turned = Rotation::from_xyzw(half_turn.x, half_turn.y, half_turn.z, 1.0) * rotation;
            rb.set_position(
                Pose {
                    translation: translation + linvel * dt,
                    rotation: turned.normalize(),
                },
                false,
            );
            rb.set_linvel(linvel, false);
            rb.set_angvel(angvel, false);
        }
    }

    /// A non-finite or runaway state, as the error that stops the run.
    fn check_state(&mut self) -> Result<(), EngineError> {
        let (tick, time_s) = (self.tick, self.tick as f64 * self.period);
        for (i, ((&h, name), rest)) in self
            .handles
            .iter()
            .zip(&self.names)
            .zip(&self.rest)
            .enumerate()
        {
            let rb = &self.bodies_set[h];
            let finite = rb.translation().is_finite()
                && rb.linvel().is_finite()
                && rb.angvel().is_finite()
                && rb.rotation().is_finite();
            if !finite {
                return Err(EngineError::NonFinite {
                    body: name.clone(),
                    tick,
                    time_s,
                });
            }
            let moved2 = (rb.translation() - *rest).length_squared();
            let turned2 = rotation_vector(*rb.rotation()).length_squared();
            self.motion.observe_squared(i, moved2, turned2);
            let diverged = |displacement, unit| EngineError::Diverged {
                body: name.clone(),
                tick,
                time_s,
                displacement,
                unit,
            };
            if moved2 > super::DIVERGED_TRANSLATION_M.powi(2) {
                return Err(diverged(moved2.sqrt(), "m"));
            }
            if turned2 > super::DIVERGED_ROTATION_RAD.powi(2) {
                return Err(diverged(turned2.sqrt(), "rad"));
            }
        }
        Ok(())
    }
}

impl Engine for RapierEngine {
    fn kind(&self) -> EngineKind {
        EngineKind::Rapier
    }

    fn period(&self) -> f64 {
        self.period
    }

    fn mounts(&self) -> usize {
        self.mount_positions.len()
    }

    fn substeps(&self) -> Option<u32> {
        Some(self.substeps)
    }

    fn motion(&self) -> &[super::BodyMotion] {
        self.motion.motion()
    }

    fn step(&mut self, input: &Wrench, out: &mut Sample) -> Result<(), EngineError> {
        out.tick = self.tick;
        out.applied = *input;
        // Symplectic Euler's kick at a substep's start stands for the half substeps either side
        // of it (velocities live at half steps): the first kick of a tick spans half a substep
        // of the tick before, whose input was still held. Given the new input there, the input
        // led the exact zero-order hold by half a substep (15.6 µs at 8 substeps: +2.25° at
        // 400 Hz, #34); the mean of the two puts each input where the hold has it.
        let first: Wrench = std::array::from_fn(|i| 0.5 * (self.held[i] + input[i]));
        self.held = *input;
        for substep in 0..self.substeps {
            let applied = if substep == 0 { &first } else { input };
            self.apply_forces(applied, (substep == 0).then_some(&mut *out));
            self.integrate();
            self.hold_locked_rotations();
        }
        out.sum_mounts(&self.mount_positions);
        self.tick += 1;
        self.check_state()
    }

    /// [q − q_static; q̇; e], as the linear engine's: the branch states in
    /// [`LinearModel::branches`] order, as of the last substep's start (they are advanced with
    /// the forces, a substep behind the pose the state reads).
    fn state(&self) -> DVector<f64> {
        let n = self.coordinates.len();
        let branches: usize = self.rubber.iter().map(|r| r.states.len()).sum();
        let mut x = DVector::zeros(2 * n + branches);
        for (slot, e) in x
            .iter_mut()
            .skip(2 * n)
            .zip(self.rubber.iter().flat_map(|r| &r.states))
        {
            *slot = *e;
        }
        for (j, &(body, dof)) in self.coordinates.iter().enumerate() {
            let rb = &self.bodies_set[self.handles[body]];
            let i = dof.index();
            let (pos, vel) = if i < 3 {
                ((rb.translation() - self.rest[body])[i], rb.linvel()[i])
            } else {
                (rotation_vector(*rb.rotation())[i - 3], rb.angvel()[i - 3])
            };
            x[j] = pos - self.equilibrium[body][i];
            x[n + j] = vel;
        }
        x
    }

    /// Sets the bodies' pose and twist and the rubber's branch states (relaxed where `state` ends
    /// before them).
    fn set_state(&mut self, state: &DVector<f64>) {
        let n = self.coordinates.len();
        let mut branches = state.iter().skip(2 * n).copied();
        for rubber in &mut self.rubber {
            rubber.set(&mut branches);
        }
        let mut pose = self.equilibrium.clone();
        let mut twist = vec![[0.0; 6]; self.handles.len()];
        for (j, &(body, dof)) in self.coordinates.iter().enumerate() {
            pose[body][dof.index()] += state[j];
            twist[body][dof.index()] = state[n + j];
        }
        for (body, &h) in self.handles.iter().enumerate() {
            let (p, t) = (pose[body], twist[body]);
            let rb = &mut self.bodies_set[h];
            rb.set_translation(self.rest[body] + Vector::new(p[0], p[1], p[2]), false);
            rb.set_rotation(
                Rotation::from_scaled_axis(Vector::new(p[3], p[4], p[5])),
                false,
            );
            rb.set_linvel(Vector::new(t[0], t[1], t[2]), false);
            rb.set_angvel(Vector::new(t[3], t[4], t[5]), false);
        }
    }
}
