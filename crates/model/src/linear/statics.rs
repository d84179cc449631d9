//! Static equilibrium under gravity, and the preload each mount carries.
//!
//! The equilibrium is that of the finite-rotation force law, not of its linearisation: K q = F_g
//! is right to first order in the load, and what it leaves out (second order: the arms turn as the
//! unit tilts) was 0.12 % of a mount's preload on a two-mount layout with a locked rotation,
//! several per cent of a chirp's dynamic force, an offset the linear engine kept for the whole run.

use nalgebra::{DVector, Rotation3, Vector3, Vector6};
use serde::Serialize;

use super::{LinearError, LinearModel};
use crate::model::{rotation_vector, Anchor};

/// Newton steps on the finite-rotation residual, from the linear solution, at most: with the
/// tangent stiffness three or four reach round-off.
const NEWTON_STEPS: usize = 12;

/// The static wrench one mount puts on the base (base axes, at the mount).
#[derive(Debug, Clone, Serialize)]
pub struct MountLoad {
    pub name: String,
    /// N, base axes.
    pub force: [f64; 3],
    /// N·m about the mount's position, base axes.
    pub torque: [f64; 3],
}

/// Equilibrium displacement and loads.
#[derive(Debug, Clone)]
pub struct StaticState {
    /// Displacement from the unloaded pose, in [`LinearModel::coordinates`] order (m, rad): each
    /// body's translation of its centre of mass and its rotation vector.
    pub displacement: DVector<f64>,
    pub mount_loads: Vec<MountLoad>,
    /// Per bushing, in [`crate::model::Model::bushings`] order, as it is held at the equilibrium.
    pub bushings: Vec<Deflection>,
}

/// One bushing at a pose of the bodies: its deflection, its wrench and the arms it acts at.
#[derive(Debug, Clone, Copy)]
pub struct Deflection {
    /// Side b's point less side a's, base axes, m.
    pub stretch: Vector3<f64>,
    /// log(R_b R_aᵀ), base axes, rad.
    pub twist: Vector3<f64>,
    /// The wrench on side a (side b feels its opposite), base axes: N, and N·m about the point.
    pub wrench: Vector6<f64>,
    /// From side a's centre of mass to its point (zero on the base) and from side b's, base axes, m.
    pub arm_a: Vector3<f64>,
    pub arm_b: Vector3<f64>,
}

impl LinearModel {
    /// Why statics can leave the range of numbers: the gravity named as the input to blame.
    fn gravity_cause(&self) -> String {
        let g = self.model.gravity;
        format!(
            "gravity ({:e}, {:e}, {:e}) m/s² on these masses and stiffnesses leaves the range of numbers",
            g[0], g[1], g[2]
        )
    }

    /// Generalised gravity force: m·g on each free translation.
    pub fn gravity_force(&self) -> DVector<f64> {
        let g = self.model.gravity;
        DVector::from_iterator(
            self.len(),
            self.coordinates.iter().map(|c| {
                let i = c.dof.index();
                if i < 3 {
                    self.model.bodies[c.body].mass * g[i]
                } else {
                    0.0
                }
            }),
        )
    }

    /// Every body's pose at displacement `q`: its centre of mass (base frame, m) and rotation.
    fn poses(&self, q: &DVector<f64>) -> Vec<(Vector3<f64>, Rotation3<f64>)> {
        let mut pose: Vec<[f64; 6]> = vec![[0.0; 6]; self.model.bodies.len()];
        for (c, v) in self.coordinates.iter().zip(q.iter()) {
            pose[c.body][c.dof.index()] = *v;
        }
        pose.iter()
            .zip(&self.model.bodies)
            .map(|(p, b)| {
                (
                    b.center_of_mass + Vector3::new(p[0], p[1], p[2]),
                    Rotation3::new(Vector3::new(p[3], p[4], p[5])),
                )
            })
            .collect()
    }

    /// Each bushing at displacement `q`, by the force law the rapier engine integrates: the
    /// stretch between its two material points and the rotation vector between its sides, each
    /// times the relaxed (static) stiffness, in base axes.
    pub fn deflections(&self, q: &DVector<f64>) -> Vec<Deflection> {
        let poses = self.poses(q);
        let side = |body: usize, point: &Vector3<f64>| {
            let (x, r) = &poses[body];
            let arm = r * (point - self.model.bodies[body].center_of_mass);
            (x + arm, arm, *r)
        };
        self.model
            .bushings
            .iter()
            .map(|bushing| {
                let (pa, arm_a, ra) = match bushing.a {
                    Anchor::Base => (bushing.point, Vector3::zeros(), Rotation3::identity()),
                    Anchor::Body(a) => side(a, &bushing.point),
                };
                let (pb, arm_b, rb) = side(bushing.b, &bushing.point);
                let stretch = pb - pa;
                let twist = rotation_vector(&(rb * ra.inverse()));
                let wrench = bushing.relaxed_stiffness_matrix()
                    * Vector6::new(
                        stretch[0], stretch[1], stretch[2], twist[0], twist[1], twist[2],
                    );
                Deflection {
                    stretch,
                    twist,
                    wrench,
                    arm_a,
                    arm_b,
                }
            })
            .collect()
    }

    /// The generalised force on every coordinate at `q` (bushings as `deflections` there, and
    /// gravity): zero at equilibrium. A locked DOF's share is the lock's reaction.
    fn unbalanced(&self, q: &DVector<f64>, deflections: &[Deflection]) -> DVector<f64> {
        let mut net = vec![Vector6::<f64>::zeros(); self.model.bodies.len()];
        for (body, b) in self.model.bodies.iter().enumerate() {
            let weight = b.mass * self.model.gravity;
            net[body].fixed_rows_mut::<3>(0).copy_from(&weight);
        }
        for (bushing, d) in self.model.bushings.iter().zip(deflections) {
            let force = d.wrench.fixed_rows::<3>(0).into_owned();
            let torque = d.wrench.fixed_rows::<3>(3).into_owned();
            // Stretched, it pulls its sides together: +W on side a, −W on side b.
            let mut add = |body: usize, sign: f64, arm: &Vector3<f64>| {
                let w = &mut net[body];
                let f = w.fixed_rows::<3>(0) + sign * force;
                let t = w.fixed_rows::<3>(3) + sign * (torque + arm.cross(&force));
                w.fixed_rows_mut::<3>(0).copy_from(&f);
                w.fixed_rows_mut::<3>(3).copy_from(&t);
            };
            add(bushing.b, -1.0, &d.arm_b);
            if let Anchor::Body(a) = bushing.a {
                add(a, 1.0, &d.arm_a);
            }
        }
        // A rotation coordinate is a rotation-vector component: its generalised force is the
        // torque's work per unit of it, J(r)ᵀτ (see `body_map`), not the torque's component.
        let attitude = self.attitude_at(q);
        net.iter()
            .enumerate()
            .map(|(body, w)| super::body_map(&self.coordinates, &attitude, body).transpose() * w)
            .sum()
    }

    /// Newton steps from the first-order solution `linear` (its bushings `held_linear`), each with the tangent stiffness of the
    /// turned layout (its bushings and its preloads); None when they do not converge (a layout
    /// the load tips over: no small-motion model describes it, the runs say so, and the
    /// first-order state is kept).
    fn finite_rotation_equilibrium(
        &self,
        linear: &DVector<f64>,
        held_linear: &[Deflection],
    ) -> Option<(DVector<f64>, Vec<Deflection>)> {
        let mut q = linear.clone();
        let mut held = held_linear.to_vec();
        let mut last = f64::INFINITY;
        for _ in 0..NEWTON_STEPS {
            let attitude = self.attitude_at(&q);
            let tangent = super::assemble(&self.model, &self.coordinates, &attitude).relaxed
                + self.geometric_stiffness(&held, &attitude);
            let step = tangent.lu().solve(&self.unbalanced(&q, &held))?;
            let size = step.amax();
            if !size.is_finite() {
                return None;
            }
            // Converged: what is left is the residual's round-off, which need not shrink.
            let converged = size <= 1e-12 * q.amax();
            // Otherwise each step must shrink, or it is not converging.
            if !converged && size > 0.5 * last {
                return None;
            }
            q += &step;
            held = self.deflections(&q);
            if converged {
                return Some((q, held));
            }
            last = size;
        }
        None
    }

    /// The static equilibrium of the finite-rotation force law: K q = F_g, then Newton steps on
    /// the net generalised force of the turned layout (see the module's note). A
    /// locked rotation is a rotation-vector component held at zero, its torque the lock's. With
    /// gravity off, everything is zero.
    pub fn static_equilibrium(&self) -> Result<StaticState, LinearError> {
        let stiffness = self
            .elastic_stiffness
            .clone()
            .cholesky()
            .ok_or(LinearError::StiffnessSingular)?;
        let mut displacement = stiffness.solve(&self.gravity_force());
        if let Some(v) = displacement.iter().find(|v| !v.is_finite()) {
            return Err(LinearError::NotFinite {
                what: "the static displacement".into(),
                value: *v,
                cause: self.gravity_cause(),
            });
        }
        let mut bushings = self.deflections(&displacement);
        if self.model.gravity != Vector3::zeros() {
            if let Some((q, held)) = self.finite_rotation_equilibrium(&displacement, &bushings) {
                (displacement, bushings) = (q, held);
            }
        }
        let mount_loads: Vec<MountLoad> = self
            .model
            .mounts
            .iter()
            .map(|m| (&bushings[m.base_bushing].wrench, m))
            .map(|(w, m): (&Vector6<f64>, _)| MountLoad {
                name: m.name.clone(),
                force: [w[0], w[1], w[2]],
                torque: [w[3], w[4], w[5]],
            })
            .collect();
        let unbounded = mount_loads.iter().find_map(|m: &MountLoad| {
            m.force
                .iter()
                .chain(&m.torque)
                .find(|v| !v.is_finite())
                .map(|v| (m.name.clone(), *v))
        });
        if let Some((name, value)) = unbounded {
            return Err(LinearError::NotFinite {
                what: format!("the static load of {name}"),
                value,
                cause: self.gravity_cause(),
            });
        }
        Ok(StaticState {
            displacement,
            mount_loads,
            bushings,
        })
    }
}
