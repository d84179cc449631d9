//! Mount design: retuning a mount's internal resonance without changing its static rate (the paper's
//! Eqs. 6–9), and design studies over the configuration ([`sweep`]).
//!
//! A hollow rubber cylinder of outer diameter d_o, inner diameter d_i = α·d_o and length L has
//! A = π d_o² (1 − α²) / 4, k = E A / L and m = ρ A L. Keeping k fixed, m = ρ k L² / E, so a target
//! resonance Ω' = √(2k/m') fixes m' = 2k/Ω'², then L' = √(m' E / (ρ k)), A' = k L' / E and
//! d_o' = √(4 A' / (π (1 − α²))).

pub mod sweep;

use serde::Serialize;
use std::f64::consts::PI;

/// Material and stiffness of a cylindrical mount element.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CylindricalMount {
    /// Axial stiffness to keep, N/m.
    pub stiffness: f64,
    /// Young's modulus of the rubber, Pa.
    pub youngs_modulus: f64,
    /// Density, kg/m³.
    pub density: f64,
    /// Inner over outer diameter, 0 ≤ α < 1.
    pub alpha: f64,
}

/// The geometry that gives the requested resonance at the unchanged stiffness.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MountGeometry {
    /// kg.
    pub mass: f64,
    /// m.
    pub length: f64,
    /// m.
    pub outer_diameter: f64,
    /// m.
    pub inner_diameter: f64,
    /// m².
    pub area: f64,
    /// √(2k/m)/2π, Hz.
    pub resonance_hz: f64,
}

/// Why a mount cannot be designed: names the parameter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{parameter}: {reason}")]
pub struct DesignError {
    pub parameter: &'static str,
    pub reason: String,
}

fn positive(parameter: &'static str, value: f64) -> Result<(), DesignError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(DesignError {
            parameter,
            reason: format!("must be a positive finite number, got {value}"),
        })
    }
}

/// A mount's internal resonance with its mass `mass` (kg) between two elements of stiffness
/// `stiffness` (N/m) each: √(2k/m)/2π, Hz.
pub fn mount_resonance_hz(stiffness: f64, mass: f64) -> f64 {
    (2.0 * stiffness / mass).sqrt() / (2.0 * PI)
}

impl CylindricalMount {
    fn check(&self) -> Result<(), DesignError> {
        positive("stiffness", self.stiffness)?;
        positive("youngs-modulus", self.youngs_modulus)?;
        positive("density", self.density)?;
        if !(self.alpha.is_finite() && (0.0..1.0).contains(&self.alpha)) {
            return Err(DesignError {
                parameter: "alpha",
                reason: format!("must lie in [0, 1), got {}", self.alpha),
            });
        }
        Ok(())
    }

    /// Mass ring, length and diameters for a mount resonance at `target_hz` with the same stiffness.
    pub fn design(&self, target_hz: f64) -> Result<MountGeometry, DesignError> {
        self.check()?;
        positive("target-hz", target_hz)?;
        let k = self.stiffness;
        let omega = 2.0 * PI * target_hz;
        let mass = 2.0 * k / (omega * omega);
        let length = (mass * self.youngs_modulus / (self.density * k)).sqrt();
        let area = k * length / self.youngs_modulus;
        let outer_diameter = (4.0 * area / (PI * (1.0 - self.alpha * self.alpha))).sqrt();
        let geometry = MountGeometry {
            mass,
            length,
            outer_diameter,
            inner_diameter: self.alpha * outer_diameter,
            area,
            resonance_hz: mount_resonance_hz(k, mass),
        };
        let results = [
            geometry.mass,
            geometry.length,
            geometry.outer_diameter,
            geometry.area,
            geometry.resonance_hz,
        ];
        if results.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            // Each input is finite, but together they leave the range of f64 (e.g. 1e308 N/m).
            return Err(DesignError {
                parameter: "stiffness",
                reason: format!(
                    "{k:e} N/m with E = {:e} Pa, ρ = {:e} kg/m³ and {target_hz} Hz gives a \
                     geometry outside the range of numbers (mass {mass:e} kg, length {length:e} m)",
                    self.youngs_modulus, self.density
                ),
            });
        }
        Ok(geometry)
    }
}

impl MountGeometry {
    /// k = E A / L of this geometry, recomputed from its diameters and length, N/m.
    pub fn stiffness(&self, youngs_modulus: f64) -> f64 {
        let area = PI / 4.0 * (self.outer_diameter.powi(2) - self.inner_diameter.powi(2));
        youngs_modulus * area / self.length
    }

    /// m = ρ A L of this geometry, recomputed from its diameters and length, kg.
    pub fn mass_from_geometry(&self, density: f64) -> f64 {
        let area = PI / 4.0 * (self.outer_diameter.powi(2) - self.inner_diameter.powi(2));
        density * area * self.length
    }
}

/// `base` with its mounts replaced by `count` copies of its first mount on an ellipse around the
/// drive unit's centre of mass (semi-axes 0.32 m and 0.28 m, 0.1 m below it, starting 0.3 rad off
/// the x axis so no layout is mirror-symmetric): layouts of any size for scaling studies. The
/// bushings' rotational stiffness is raised to at least 5 kN·m/rad, so that two mounts (a line)
/// also hold the unit's rotation about it.
pub fn ring_layout(
    base: &mountsim_model::config::Config,
    count: usize,
) -> mountsim_model::config::Config {
    let mut config = base.clone();
    let mut template = base.mounts[0].clone();
    for bushing in [&mut template.base_bushing, &mut template.unit_bushing] {
        let k = &mut bushing.stiffness;
        for v in [&mut k.rx, &mut k.ry, &mut k.rz] {
            *v = v.max(5e3);
        }
    }
    let c = base.drive_unit.center_of_mass;
    config.name = format!("{}_{count}_mounts", base.name);
    config.mounts = (0..count)
        .map(|i| {
            let phi = 0.3 + 2.0 * PI * i as f64 / count as f64;
            let mut m = template.clone();
            m.name = format!("mount_{}", i + 1);
            m.position = [c[0] + 0.32 * phi.cos(), c[1] + 0.28 * phi.sin(), c[2] - 0.1];
            m
        })
        .collect();
    config
}
