//! Static equilibrium under gravity: K q = F_g, and the preload each mount carries.

use nalgebra::{DVector, Vector6};
use serde::Serialize;

use super::{LinearError, LinearModel};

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
    /// Displacement from the unloaded pose, in [`LinearModel::coordinates`] order (m, rad).
    pub displacement: DVector<f64>,
    pub mount_loads: Vec<MountLoad>,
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

    /// Solves K q = F_g. With gravity off, everything is zero.
    pub fn static_equilibrium(&self) -> Result<StaticState, LinearError> {
        let f = self.gravity_force();
        let displacement = self
            .elastic_stiffness
            .clone()
            .cholesky()
            .ok_or(LinearError::StiffnessSingular)?
            .solve(&f);
        if let Some(v) = displacement.iter().find(|v| !v.is_finite()) {
            return Err(LinearError::NotFinite {
                what: "the static displacement".into(),
                value: *v,
                cause: self.gravity_cause(),
            });
        }
        let mount_loads: Vec<MountLoad> = self
            .mount_wrenches(&displacement)
            .iter()
            .zip(&self.model.mounts)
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
        })
    }
}
