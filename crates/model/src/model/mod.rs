//! The physical model assembled from a configuration: rigid bodies (the drive unit, each mount's mass
//! ring) joined to each other and to the rigid base by 6-DOF bushings.
//!
//! Everything here is in the base frame: positions in m, inertia tensors about each body's centre of
//! mass in base axes, bushing stiffness and damping rotated from the mount frame into base axes. Both
//! engines (the exact linear reference and rapier) are built from this one description.

use nalgebra::{Complex, Matrix3, Matrix6, Rotation3, UnitQuaternion, Vector3, Vector6};

pub mod viscoelastic;

use crate::config::{Config, Dof};

/// Index of the drive unit in [`Model::bodies`]; mount rings follow in configuration order.
pub const DRIVE_UNIT: usize = 0;

/// Frame name of the drive unit (and of the excitation it receives).
pub const DRIVE_UNIT_FRAME: &str = "drive_unit";
/// Frame name of the rigid base.
pub const BASE_FRAME: &str = "base";

/// A rigid body with its mass properties at the operating point.
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    pub name: String,
    /// kg.
    pub mass: f64,
    /// About the centre of mass, base axes, kg·m².
    pub inertia: Matrix3<f64>,
    /// Base frame, m.
    pub center_of_mass: Vector3<f64>,
    /// Locked degrees of freedom, indexed by [`Dof::index`].
    pub locked: [bool; 6],
}

impl Body {
    /// Mass matrix 6×6 for (translation, rotation) about the centre of mass.
    pub fn mass_matrix(&self) -> Matrix6<f64> {
        let mut m = Matrix6::zeros();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Matrix3::identity() * self.mass));
        m.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.inertia);
        m
    }
}

/// The 6×6 map from a body's small motion (translation of the centre of mass, rotation vector) to
/// the motion of a material point at arm `r` from the centre of mass (base axes, m).
pub fn arm_map(r: &Vector3<f64>) -> Matrix6<f64> {
    let mut t = Matrix6::identity();
    // u_point = u + θ × r = u − [r]× θ
    t.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(-r.cross_matrix()));
    t
}

/// The rotation vector of `r` (axis times angle, rad), right down to round-off: nalgebra's
/// `scaled_axis` takes the angle from an arc cosine, which reads 1e-8 rad as zero and a
/// micro-radian to a few per cent; 2·atan2(|v|, w) of the quaternion reads both.
pub fn rotation_vector(r: &Rotation3<f64>) -> Vector3<f64> {
    let q = UnitQuaternion::from_rotation_matrix(r);
    let (v, w) = if q.w < 0.0 {
        (-q.imag(), -q.w)
    } else {
        (q.imag(), q.w)
    };
    let s = v.norm();
    if s < 1e-300 {
        return v * 2.0;
    }
    v * (2.0 * s.atan2(w) / s)
}

/// What the first side of a bushing is fixed to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Anchor {
    Base,
    Body(usize),
}

impl Anchor {
    /// The body, if the side is not the base.
    pub fn body(self) -> Option<usize> {
        match self {
            Anchor::Base => None,
            Anchor::Body(b) => Some(b),
        }
    }
}

/// A zero-length 6-DOF linear spring-damper between `a` and body `b`, acting at `point`.
///
/// Its wrench on `a` is `K (d_b − d_a)` (and minus that on `b`), where `d` is the (translation,
/// rotation) of each side's material point at `point`: a stretched element pulls its ends together.
#[derive(Debug, Clone, PartialEq)]
pub struct Bushing {
    /// `<mount>.base_bushing` or `<mount>.unit_bushing`.
    pub name: String,
    pub a: Anchor,
    pub b: usize,
    /// Base frame, m.
    pub point: Vector3<f64>,
    /// Mount frame → base axes.
    pub rotation: Rotation3<f64>,
    /// Mount frame: N/m (x y z), N·m/rad (rx ry rz).
    pub stiffness: Vector6<f64>,
    /// Mount frame: N·s/m, N·m·s/rad; zero on DOFs with [`dynamics`](Self::dynamics).
    pub damping: Vector6<f64>,
    /// Structural loss factor η.
    pub loss_factor: f64,
    /// Mount frame, per DOF: the fitted dynamic stiffness where the configuration asks for
    /// hysteresis or gives measured data (the DOF's `damping` is then unused).
    pub dynamics: [Option<viscoelastic::Prony>; 6],
}

impl Bushing {
    /// Whether any DOF has a fitted dynamic stiffness.
    pub fn is_viscoelastic(&self) -> bool {
        self.dynamics.iter().any(Option::is_some)
    }

    /// The dynamic stiffness k*(f) in base axes (6×6): each DOF's fit where it has one, else
    /// k + iωc (ω = 2πf).
    pub fn dynamic_stiffness_matrix(&self, f_hz: f64) -> Matrix6<Complex<f64>> {
        let omega = 2.0 * std::f64::consts::PI * f_hz;
        let diagonal: [Complex<f64>; 6] = std::array::from_fn(|i| match &self.dynamics[i] {
            Some(fit) => fit.at(f_hz),
            None => Complex::new(self.stiffness[i], omega * self.damping[i]),
        });
        let r = self.rotation.matrix().map(|v| Complex::new(v, 0.0));
        let mut out = Matrix6::zeros();
        for offset in [0, 3] {
            let d = Matrix3::from_diagonal(&Vector3::from_fn(|i, _| diagonal[offset + i]));
            out.fixed_view_mut::<3, 3>(offset, offset)
                .copy_from(&(r * d * r.transpose()));
        }
        out
    }

    fn to_base_axes(&self, diagonal: &Vector6<f64>) -> Matrix6<f64> {
        let r = self.rotation.matrix();
        let mut out = Matrix6::zeros();
        let t = r * Matrix3::from_diagonal(&diagonal.fixed_rows::<3>(0)) * r.transpose();
        let w = r * Matrix3::from_diagonal(&diagonal.fixed_rows::<3>(3)) * r.transpose();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&t);
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&w);
        out
    }

    /// Stiffness in base axes (6×6, translation then rotation).
    pub fn stiffness_matrix(&self) -> Matrix6<f64> {
        self.to_base_axes(&self.stiffness)
    }

    /// Viscous damping in base axes (6×6).
    pub fn damping_matrix(&self) -> Matrix6<f64> {
        self.to_base_axes(&self.damping)
    }

    /// The zero-frequency stiffness in base axes (6×6): each fitted DOF's relaxed k₀ in place of
    /// its `stiffness`. What statics solves with and what the time engines' springs are; the
    /// branches ([`branches`](Self::branches)) add the rest.
    pub fn relaxed_stiffness_matrix(&self) -> Matrix6<f64> {
        let relaxed = Vector6::from_fn(|i, _| match &self.dynamics[i] {
            Some(fit) => fit.relaxed,
            None => self.stiffness[i],
        });
        self.to_base_axes(&relaxed)
    }

    /// Every Maxwell branch with its DOF (mount frame, 0–5), DOF by DOF.
    pub fn branches(&self) -> impl Iterator<Item = (usize, viscoelastic::Branch)> + '_ {
        self.dynamics.iter().enumerate().flat_map(|(dof, fit)| {
            fit.iter()
                .flat_map(move |fit| fit.branches.iter().map(move |b| (dof, *b)))
        })
    }
}

/// Where a mount's pieces sit in the model.
#[derive(Debug, Clone, PartialEq)]
pub struct MountRef {
    pub name: String,
    /// Index of the ring in [`Model::bodies`].
    pub ring: usize,
    /// Index of its base-side bushing in [`Model::bushings`] (the transmitted-force element).
    pub base_bushing: usize,
    pub unit_bushing: usize,
    /// Base frame, m: where the transmitted wrench is reported.
    pub position: Vector3<f64>,
}

/// Bodies and bushings of one configuration, base frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    pub name: String,
    pub bodies: Vec<Body>,
    pub bushings: Vec<Bushing>,
    pub mounts: Vec<MountRef>,
    /// m/s², base frame.
    pub gravity: Vector3<f64>,
}

fn lock_mask(locked: &[Dof]) -> [bool; 6] {
    let mut mask = [false; 6];
    for dof in locked {
        mask[dof.index()] = true;
    }
    mask
}

impl Model {
    /// Assembles the model. Infallible for any configuration of finite numbers; whether it is
    /// physically usable (constrained, positive masses) is [`crate::config`]'s validation.
    pub fn new(config: &Config) -> Model {
        let du = &config.drive_unit;
        let mut bodies = vec![Body {
            name: DRIVE_UNIT_FRAME.to_string(),
            mass: du.mass,
            inertia: du.inertia.matrix(),
            center_of_mass: Vector3::from(du.center_of_mass),
            locked: lock_mask(&du.locked),
        }];
        let mut bushings = Vec::with_capacity(2 * config.mounts.len());
        let mut mounts = Vec::with_capacity(config.mounts.len());
        for mount in &config.mounts {
            let [roll, pitch, yaw] = mount.orientation_deg.map(f64::to_radians);
            let rotation = Rotation3::from_euler_angles(roll, pitch, yaw);
            let position = Vector3::from(mount.position);
            let ring = bodies.len();
            let r = rotation.matrix();
            bodies.push(Body {
                name: mount.name.clone(),
                mass: mount.mass,
                inertia: r * mount.inertia.matrix() * r.transpose(),
                center_of_mass: position,
                locked: lock_mask(&mount.locked),
            });
            let bushing = |name: &str, a: Anchor, spec: &crate::config::Bushing| {
                let dynamics = spec
                    .viscoelastic_targets()
                    .map(|t| t.map(|(target, band)| viscoelastic::Prony::fit(&target, band).0));
                let damping = spec.damping.to_array();
                Bushing {
                    name: format!("{}.{name}", mount.name),
                    a,
                    b: ring,
                    point: position,
                    rotation,
                    stiffness: Vector6::from(spec.stiffness.to_array()),
                    damping: Vector6::from_fn(|i, _| {
                        if dynamics[i].is_some() {
                            0.0
                        } else {
                            damping[i]
                        }
                    }),
                    loss_factor: spec.loss_factor,
                    dynamics,
                }
            };
            let base_bushing = bushings.len();
            bushings.push(bushing("base_bushing", Anchor::Base, &mount.base_bushing));
            // Unit side: the drive unit is `a`, so the ring (`b`) is shared by both bushings.
            bushings.push(bushing(
                "unit_bushing",
                Anchor::Body(DRIVE_UNIT),
                &mount.unit_bushing,
            ));
            mounts.push(MountRef {
                name: mount.name.clone(),
                ring,
                base_bushing,
                unit_bushing: base_bushing + 1,
                position,
            });
        }
        Model {
            name: config.name.clone(),
            bodies,
            bushings,
            mounts,
            gravity: Vector3::from(config.gravity.acceleration()),
        }
    }

    /// Index of the mount with this name.
    pub fn mount_index(&self, name: &str) -> Option<usize> {
        self.mounts.iter().position(|m| m.name == name)
    }

    /// The map from mount `i`'s actuator wrench (at the mount's position, base axes) to the
    /// wrench it puts on the drive unit at its centre of mass (the arm as drawn: the static tilt
    /// turns it by micro-radians, a second-order change of a small input).
    pub fn actuator_on_unit(&self, i: usize) -> Matrix6<f64> {
        wrench_shift(&(self.mounts[i].position - self.bodies[DRIVE_UNIT].center_of_mass))
    }

    /// What mount `i`'s actuator wrench `w` adds to the transmitted wrenches the base reads: −w
    /// to that mount's, −[[I, 0], [[p]×, I]] w to the total about the base origin (the reaction;
    /// the unit's response to it comes through the bushings).
    pub fn actuator_reaction(&self, i: usize) -> (Matrix6<f64>, Matrix6<f64>) {
        (
            -Matrix6::identity(),
            -wrench_shift(&self.mounts[i].position),
        )
    }

    /// Total mass of all bodies, kg.
    pub fn total_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.mass).sum()
    }
}

/// The 6×6 map that moves a wrench at `point` to the base origin: `[[I, 0], [[p]×, I]]`.
pub fn wrench_shift(point: &Vector3<f64>) -> Matrix6<f64> {
    let mut s = Matrix6::identity();
    s.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&point.cross_matrix());
    s
}
