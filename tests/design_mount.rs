//! Mount retuning (the paper's Eqs. 6–9): the returned cylinder keeps the stiffness and gives the
//! target resonance, and a retuned Model A reproduces A1.

use mountsim::config::builtin;
use mountsim::design::CylindricalMount;
use mountsim::linear::LinearModel;

const RUBBER: CylindricalMount = CylindricalMount {
    stiffness: 8.4e6,
    youngs_modulus: 5.0e6,
    density: 1100.0,
    alpha: 0.5,
};

#[test]
fn geometry_keeps_the_stiffness_and_gives_the_target() {
    for target in [533.0, 652.0, 923.0] {
        let g = RUBBER.design(target).unwrap();
        let k = g.stiffness(RUBBER.youngs_modulus);
        assert!(
            (k - RUBBER.stiffness).abs() / RUBBER.stiffness < 1e-9,
            "k back {k}"
        );
        // The mass of the geometry itself (ρ A L), not the formula's m', gives the target.
        let m = g.mass_from_geometry(RUBBER.density);
        assert!((m - g.mass).abs() / g.mass < 1e-9);
        let f = (2.0 * RUBBER.stiffness / m).sqrt() / (2.0 * std::f64::consts::PI);
        assert!(
            (f - target).abs() / target < 1e-9,
            "resonance {f} Hz for target {target}"
        );
        assert!((g.inner_diameter / g.outer_diameter - RUBBER.alpha).abs() < 1e-12);
    }
}

#[test]
fn paper_retuning_gives_the_a1_masses() {
    // The paper retunes to 533 and 923 Hz with m ≈ 1.5 and 0.5 kg.
    let low = RUBBER.design(533.0).unwrap().mass;
    let high = RUBBER.design(923.0).unwrap().mass;
    assert!((low - 1.5).abs() < 0.01, "{low}");
    assert!((high - 0.5).abs() < 0.01, "{high}");
}

#[test]
fn retuned_masses_put_model_a_modes_on_target() {
    let mut config = builtin("a0").unwrap().unwrap();
    config.mounts[0].mass = RUBBER.design(533.0).unwrap().mass;
    config.mounts[1].mass = RUBBER.design(923.0).unwrap().mass;
    let modes = LinearModel::new(&config).modes().unwrap();
    // √(2k/m) ignores the drive unit's small motion: within 0.2 % of the coupled modes.
    assert!(
        (modes[1].frequency_hz - 533.0).abs() / 533.0 < 0.002,
        "{}",
        modes[1].frequency_hz
    );
    assert!(
        (modes[2].frequency_hz - 923.0).abs() / 923.0 < 0.002,
        "{}",
        modes[2].frequency_hz
    );
}

#[test]
fn bad_parameters_name_the_parameter() {
    let bad = CylindricalMount {
        alpha: 1.0,
        ..RUBBER
    };
    assert_eq!(bad.design(500.0).unwrap_err().parameter, "alpha");
    let bad = CylindricalMount {
        density: f64::NAN,
        ..RUBBER
    };
    assert_eq!(bad.design(500.0).unwrap_err().parameter, "density");
    assert_eq!(RUBBER.design(-1.0).unwrap_err().parameter, "target-hz");
    let bad = CylindricalMount {
        stiffness: 0.0,
        ..RUBBER
    };
    assert_eq!(bad.design(500.0).unwrap_err().parameter, "stiffness");
}
