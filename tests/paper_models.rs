//! The paper's numbers (Zeng et al. 2015) reproduced by the exact linear reference built from the
//! launch configs, and the comparisons between its models.

use mountsim::config::{builtin, Component, Config};
use mountsim::linear::{frequency_grid, Damping, LinearModel};
use mountsim::sensor::Sensor;
use mountsim::spectrum::{bands_below, Band};
use std::f64::consts::PI;

fn model(name: &str) -> LinearModel {
    let config: Config = builtin(name)
        .expect("built-in exists")
        .expect("built-in is valid");
    LinearModel::new(&config)
}

fn frequencies(name: &str) -> Vec<f64> {
    model(name)
        .modes()
        .unwrap()
        .iter()
        .map(|m| m.frequency_hz)
        .collect()
}

fn magnitude(name: &str, input: &str, output: &str, grid: &[f64]) -> Vec<f64> {
    let input: Component = input.parse().unwrap();
    let output: Sensor = output.parse().unwrap();
    model(name)
        .frf(&input.into(), &output, grid, Damping::Structural)
        .unwrap()
        .magnitude()
}

#[test]
fn a0_modes_match_the_paper() {
    let f = frequencies("a0");
    assert_eq!(f.len(), 3, "Model A has three coordinates: x1, x2, x3");
    assert!((f[0] - 29.7).abs() < 0.1, "drive-unit mode {} Hz", f[0]);
    assert!((f[1] - 652.3).abs() < 0.1, "first mount mode {} Hz", f[1]);
    assert!((f[2] - 653.0).abs() < 0.1, "second mount mode {} Hz", f[2]);

    let modes = model("a0").modes().unwrap();
    assert_eq!(modes[0].label, "drive_unit z");
    assert!(modes[1].label.starts_with("mount_") && modes[1].label.ends_with(" z"));
}

#[test]
fn single_dof_estimate_of_the_mount_resonance() {
    let k: f64 = 8.4e6;
    let m: f64 = 1.0;
    let estimate = (2.0 * k / m).sqrt() / (2.0 * PI);
    for f in &frequencies("a0")[1..] {
        assert!(
            (estimate - f).abs() / f < 0.002,
            "√(2k/m) = {estimate} Hz against {f} Hz"
        );
    }
}

#[test]
fn a1_retuned_modes() {
    let f = frequencies("a1");
    assert!((f[0] - 29.7).abs() < 0.1, "{}", f[0]);
    assert!((f[1] - 533.0).abs() < 1.0, "{}", f[1]);
    assert!((f[2] - 923.0).abs() < 1.0, "{}", f[2]);
}

/// The band of `a` below `b` that contains `inside`.
fn band_containing(bands: &[Band], inside: f64) -> Option<Band> {
    bands
        .iter()
        .copied()
        .find(|b| b.from_hz <= inside && inside <= b.to_hz)
}

#[test]
fn a1_isolates_better_than_a0_from_560_to_812_hz() {
    let grid = frequency_grid(1.0, 1000.0, 0.01).unwrap();
    let a0 = magnitude("a0", "force.z", "total.force.z", &grid);
    let a1 = magnitude("a1", "force.z", "total.force.z", &grid);
    let bands = bands_below(&grid, &a1, &a0);
    let band = band_containing(&bands, 700.0).expect("A1 below A0 around 700 Hz");
    assert!(
        (band.from_hz - 560.0).abs() <= 3.0,
        "band starts at {} Hz",
        band.from_hz
    );
    assert!(
        (band.to_hz - 812.0).abs() <= 3.0,
        "band ends at {} Hz",
        band.to_hz
    );

    // Worse just outside the band, on both sides.
    for f in [band.from_hz - 5.0, band.to_hz + 5.0] {
        let i = grid.iter().position(|&g| g >= f).unwrap();
        assert!(
            a1[i] > a0[i],
            "A1 should be above A0 at {f} Hz: {} vs {}",
            a1[i],
            a0[i]
        );
    }
}

#[test]
fn b0_mount_modes_and_torque_leaks_into_vertical_force() {
    let f = frequencies("b0");
    let near_650 = f.iter().filter(|&&f| (f - 650.0).abs() < 15.0).count();
    assert!(near_650 >= 3, "expected mount modes near 650 Hz, got {f:?}");

    let grid = frequency_grid(300.0, 1000.0, 0.1).unwrap();
    let fz = magnitude("b0", "torque.x", "total.force.z", &grid);
    let (i_peak, peak) = fz
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, m)| (i, *m))
        .unwrap();
    assert!(
        peak > 1e-3,
        "a 3-point layout must pass torque about x into F_z: {peak} N/N·m"
    );
    assert!(
        (grid[i_peak] - 650.0).abs() < 15.0,
        "F_z peak at {} Hz",
        grid[i_peak]
    );
}

#[test]
fn c0_vertical_force_is_at_the_noise_floor() {
    let grid = frequency_grid(1.0, 1000.0, 0.5).unwrap();
    let max = |m: &[f64]| m.iter().copied().fold(0.0, f64::max);
    let b0 = max(&magnitude("b0", "torque.x", "total.force.z", &grid));
    let c0 = max(&magnitude("c0", "torque.x", "total.force.z", &grid));
    let below_db = 20.0 * (b0 / c0.max(1e-300)).log10();
    assert!(below_db >= 200.0, "C0 F_z only {below_db:.1} dB below B0");
    // It is symmetry, not a lack of response: C0's F_y is of the same order as B0's F_z.
    let c0_fy = max(&magnitude("c0", "torque.x", "total.force.y", &grid));
    assert!(c0_fy > 1e-2 * b0);
}

/// Bands of `a` below `b` restricted to [lo, hi].
fn bands_in(name_a: &str, name_b: &str, output: &str, lo: f64, hi: f64) -> Vec<Band> {
    let grid = frequency_grid(lo, hi, 0.1).unwrap();
    let a = magnitude(name_a, "torque.x", output, &grid);
    let b = magnitude(name_b, "torque.x", output, &grid);
    bands_below(&grid, &a, &b)
}

#[test]
fn b1_isolates_better_below_650_hz_and_b2_does_not() {
    let b1 = bands_in("b1", "b0", "total.force.z", 300.0, 650.0);
    let widest = b1.iter().map(Band::width_hz).fold(0.0, f64::max);
    assert!(
        widest >= 100.0,
        "B1 should beat B0 over a band in 300–650 Hz: {b1:?}"
    );
    let b2 = bands_in("b2", "b0", "total.force.z", 300.0, 650.0);
    assert!(
        b2.is_empty(),
        "B2 should be nowhere better than B0 in 300–650 Hz: {b2:?}"
    );
}

#[test]
fn c1_isolates_better_over_a_band_at_least_200_hz_wide() {
    let c1 = bands_in("c1", "c0", "total.force.y", 300.0, 1000.0);
    let widest = c1
        .iter()
        .copied()
        .max_by(|a, b| a.width_hz().total_cmp(&b.width_hz()))
        .unwrap();
    assert!(widest.width_hz() >= 200.0, "C1 bands {c1:?}");
    assert!(
        widest.from_hz > 500.0 && widest.to_hz < 900.0,
        "band around the split peaks: {widest:?}"
    );
}

#[test]
fn static_loads_carry_the_weight() {
    for name in ["b0", "c0", "c1"] {
        let linear = model(name);
        let statics = linear.static_equilibrium().unwrap();
        let total_z: f64 = statics.mount_loads.iter().map(|l| l.force[2]).sum();
        let weight = linear.model.total_mass() * 9.80665;
        assert!(
            (total_z + weight).abs() < 1e-9 * weight,
            "{name}: mounts carry {total_z} N against a weight of {weight} N"
        );
        assert!(
            statics.mount_loads.iter().all(|l| l.force[2] < 0.0),
            "{name}: every mount in compression"
        );
        // Horizontal loads cancel: the weight is vertical.
        for axis in 0..2 {
            let sum: f64 = statics.mount_loads.iter().map(|l| l.force[axis]).sum();
            assert!(sum.abs() < 1e-9 * weight, "{name}: horizontal load {sum} N");
        }
    }
}
