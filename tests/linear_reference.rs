//! The assembled linear model against computations written out independently in the test: the 3×3
//! Model A system of the paper, a hand-derived lever-arm stiffness, and eigenvalue identities.

use mountsim::config::{builtin, Component, Config};
use mountsim::linear::{Damping, LinearModel};
use mountsim::sensor::Sensor;
use nalgebra::{Complex, Matrix3, Vector3};

fn config(name: &str) -> Config {
    builtin(name).unwrap().unwrap()
}

/// Paper Eq. for Model A, solved directly: [-ω² M + K̃] X = F with K̃ = k(1+iη)[[2,0,-1],[0,2,-1],[-1,-1,2]]
/// and F_T = k̃ (x1 + x2).
fn model_a_by_hand(m1: f64, m2: f64, f_hz: f64) -> Complex<f64> {
    let (big_m, k, eta) = (240.0, 8.4e6, 0.05);
    let kt = Complex::new(k, k * eta);
    let w2 = Complex::from((2.0 * std::f64::consts::PI * f_hz).powi(2));
    let z = Matrix3::new(
        kt * 2.0 - w2 * m1,
        Complex::from(0.0),
        -kt,
        Complex::from(0.0),
        kt * 2.0 - w2 * m2,
        -kt,
        -kt,
        -kt,
        kt * 2.0 - w2 * big_m,
    );
    let x = z
        .lu()
        .solve(&Vector3::new(0.0.into(), 0.0.into(), 1.0.into()))
        .unwrap();
    kt * (x[0] + x[1])
}

#[test]
fn model_a_frf_equals_the_hand_written_3x3_solve() {
    let grid = [5.0, 29.7, 100.0, 400.0, 533.0, 652.5, 700.0, 923.0, 1000.0];
    for (name, m1, m2) in [("a0", 1.0, 1.0), ("a1", 1.5, 0.5)] {
        let linear = LinearModel::new(&config(name));
        let frf = linear
            .frf(
                &"force.z".parse().unwrap(),
                &"total.force.z".parse().unwrap(),
                &grid,
                Damping::Structural,
            )
            .unwrap();
        for (f, h) in grid.iter().zip(&frf.values) {
            let expected = model_a_by_hand(m1, m2, *f);
            let err = (h - expected).norm() / expected.norm();
            assert!(
                err < 1e-10,
                "{name} at {f} Hz: {h} vs {expected} (rel {err:e})"
            );
        }
    }
}

#[test]
fn matrices_are_symmetric_and_positive_definite() {
    for name in mountsim::config::builtin_names() {
        let linear = LinearModel::new(&config(name));
        for (label, m) in [
            ("mass", &linear.mass),
            ("stiffness", &linear.stiffness),
            ("damping", &linear.damping),
        ] {
            let asym = (m - m.transpose()).abs().max();
            assert!(
                asym <= 1e-12 * m.abs().max(),
                "{name}: {label} not symmetric ({asym:e})"
            );
        }
        assert!(
            linear.mass.clone().cholesky().is_some(),
            "{name}: mass not positive definite"
        );
        assert!(
            linear.stiffness.clone().cholesky().is_some(),
            "{name}: stiffness not positive definite"
        );
    }
}

#[test]
fn drive_unit_rotational_stiffness_comes_from_lever_arms() {
    // Roll stiffness of the drive unit alone (rings held still): Σ over the unit-side bushings of
    // k_y z² + k_z y² plus the bushing's own rotational stiffness, with (y, z) the lever arm from the
    // centre of mass. Written out here from the configuration, not from the assembly code. That
    // is the stiffness of the layout as drawn; gravity's tilt and preloads come on top of it.
    let config = config("b0");
    let linear = LinearModel::new(&config);
    let rx = linear
        .coordinates
        .iter()
        .position(|c| c.body == 0 && c.dof == mountsim::config::Dof::Rx)
        .unwrap();
    let mut expected = 0.0;
    for mount in &config.mounts {
        let k = mount.unit_bushing.stiffness;
        let r = Vector3::from(mount.position) - Vector3::from(config.drive_unit.center_of_mass);
        expected += k.y * r.z * r.z + k.z * r.y * r.y + k.rx;
    }
    let got = linear.elastic_stiffness[(rx, rx)];
    assert!(
        (got - expected).abs() < 1e-9 * expected,
        "K[rx,rx] = {got}, by hand {expected}"
    );
}

#[test]
fn modes_are_mass_orthonormal() {
    let linear = LinearModel::new(&config("c1"));
    let modes = linear.modes().unwrap();
    for (i, a) in modes.iter().enumerate() {
        for (j, b) in modes.iter().enumerate() {
            let mij = (a.shape.transpose() * &linear.mass * &b.shape)[(0, 0)];
            let expected = if i == j { 1.0 } else { 0.0 };
            assert!((mij - expected).abs() < 1e-8, "φ{i}ᵀ M φ{j} = {mij}");
        }
        let kii = (a.shape.transpose() * &linear.stiffness * &a.shape)[(0, 0)];
        let w = 2.0 * std::f64::consts::PI * a.frequency_hz;
        assert!(
            (kii - w * w).abs() < 1e-8 * w * w,
            "Rayleigh quotient of mode {i}"
        );
    }
}

#[test]
fn viscous_and_structural_agree_where_c_equals_eta_k_over_omega() {
    // The configs set c = η k / ω at 600 Hz, so at 600 Hz both dampings give the same response.
    let linear = LinearModel::new(&config("a0"));
    let input: Component = "force.z".parse().unwrap();
    let output: Sensor = "mount_1.force.z".parse().unwrap();
    // 112 N·s/m is η k / ω at 596.9 Hz exactly.
    let f = 0.05 * 8.4e6 / (2.0 * std::f64::consts::PI * 112.0);
    let s = linear
        .frf(&input.into(), &output, &[f], Damping::Structural)
        .unwrap()
        .values[0];
    let v = linear
        .frf(&input.into(), &output, &[f], Damping::Viscous)
        .unwrap()
        .values[0];
    assert!((s - v).norm() < 1e-9 * s.norm(), "{s} vs {v}");
    // Away from it they differ (damping scales differently with frequency).
    let s = linear
        .frf(&input.into(), &output, &[100.0], Damping::Structural)
        .unwrap()
        .values[0];
    let v = linear
        .frf(&input.into(), &output, &[100.0], Damping::Viscous)
        .unwrap()
        .values[0];
    assert!((s - v).norm() > 1e-6 * s.norm());
}

#[test]
fn per_mount_forces_sum_to_the_total() {
    let linear = LinearModel::new(&config("b1"));
    let input: Component = "torque.x".parse().unwrap();
    let grid = [50.0, 300.0, 650.0, 900.0];
    let total = linear
        .frf(
            &input.into(),
            &"total.force.y".parse().unwrap(),
            &grid,
            Damping::Viscous,
        )
        .unwrap();
    let mut sum = vec![Complex::new(0.0, 0.0); grid.len()];
    for mount in ["mount_1", "mount_2", "mount_3"] {
        let sensor: Sensor = format!("{mount}.force.y").parse().unwrap();
        let h = linear
            .frf(&input.into(), &sensor, &grid, Damping::Viscous)
            .unwrap();
        for (s, v) in sum.iter_mut().zip(&h.values) {
            *s += v;
        }
    }
    for (t, s) in total.values.iter().zip(&sum) {
        assert!((t - s).norm() < 1e-12 * t.norm());
    }
}

#[test]
fn low_frequency_limit_is_static_equilibrium() {
    // Quasi-statically the mounts carry the applied force: F_T → F for a force input (Model A) and
    // zero net force with a moment equal to the torque for a torque input (Model B).
    let a = LinearModel::new(&config("a0"));
    let h = a
        .frf(
            &"force.z".parse().unwrap(),
            &"total.force.z".parse().unwrap(),
            &[1e-3],
            Damping::Viscous,
        )
        .unwrap();
    assert!((h.values[0] - 1.0).norm() < 1e-6, "{}", h.values[0]);
    // Under gravity the moment of the weights that the torque moves adds to it: Σ u_c × m g.
    let mut weightless = config("b0");
    weightless.gravity = mountsim::config::Gravity::Enabled(false);
    for (b, expected) in [
        (LinearModel::new(&weightless), Complex::new(1.0, 0.0)),
        (
            LinearModel::new(&config("b0")),
            weight_moment_x(&config("b0")),
        ),
    ] {
        let m = b
            .frf(
                &"torque.x".parse().unwrap(),
                &"total.torque.x".parse().unwrap(),
                &[1e-3],
                Damping::Viscous,
            )
            .unwrap();
        assert!(
            (m.values[0] - expected).norm() < 1e-6,
            "total moment {}, expected {expected}",
            m.values[0]
        );
    }
    let b = LinearModel::new(&config("b0"));
    let fz = b
        .frf(
            &"torque.x".parse().unwrap(),
            &"total.force.z".parse().unwrap(),
            &[1e-3],
            Damping::Viscous,
        )
        .unwrap();
    assert!(fz.values[0].norm() < 1e-6, "net force {}", fz.values[0]);
}

/// 1 + Σ (u_c × m g)_x over the bodies, for the static displacement u of a unit torque about x.
fn weight_moment_x(config: &Config) -> Complex<f64> {
    let linear = LinearModel::new(config);
    let q = linear
        .stiffness
        .clone()
        .lu()
        .solve(&linear.input_vector(&"torque.x".parse().unwrap()).unwrap())
        .unwrap();
    let g = Vector3::from(config.gravity.acceleration());
    let mut moment = 1.0;
    for (body, b) in linear.model.bodies.iter().enumerate() {
        let mut u = Vector3::zeros();
        for (j, c) in linear.coordinates.iter().enumerate() {
            if c.body == body && c.dof.index() < 3 {
                u[c.dof.index()] = q[j];
            }
        }
        moment += u.cross(&(b.mass * g)).x;
    }
    Complex::new(moment, 0.0)
}
