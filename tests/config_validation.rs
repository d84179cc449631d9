//! Every launch config loads; malformed configurations are rejected with the field that is wrong.

use std::path::Path;

use mountsim::config::{builtin, builtin_names, Config, ConfigError};
use mountsim::linear::LinearModel;

#[test]
fn every_launch_config_loads_and_matches_its_builtin() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("launch_configs");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "yaml")
            && path.file_stem().is_some_and(|s| s != "mount_sim_params")
        {
            let config = Config::load(&path)
                .and_then(|config| LinearModel::solvable(config, "launch config"))
                .unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(
                Some(config.name.as_str()),
                path.file_stem().and_then(|s| s.to_str())
            );
            count += 1;
        }
    }
    assert!(count >= 7, "found {count} launch configs");
    for name in builtin_names() {
        let from_file = Config::load(&dir.join(format!("{name}.yaml"))).unwrap();
        assert_eq!(builtin(name).unwrap().unwrap(), from_file);
    }
}

#[test]
fn the_configuration_round_trips_through_yaml() {
    let config = builtin("c1").unwrap().unwrap();
    let again = Config::from_yaml_str(&config.to_yaml(), "round trip").unwrap();
    assert_eq!(config, again);
}

const BASE: &str = include_str!("../launch_configs/b0.yaml");

/// Applies a textual edit to b0 and returns the error it must cause.
fn reject(from: &str, to: &str) -> ConfigError {
    assert!(
        BASE.contains(from),
        "test edit `{from}` not found in b0.yaml"
    );
    let text = BASE.replacen(from, to, 1);
    match Config::from_yaml_str(&text, "edited.yaml") {
        Ok(_) => panic!("accepted a config with `{from}` → `{to}`"),
        Err(e) => e,
    }
}

/// Applies a textual edit to b0 whose every field is sound, and returns the error the model's own
/// check ([`LinearModel::solvable`]) must then give.
fn reject_model(from: &str, to: &str) -> ConfigError {
    assert!(
        BASE.contains(from),
        "test edit `{from}` not found in b0.yaml"
    );
    let text = BASE.replacen(from, to, 1);
    let config = Config::from_yaml_str(&text, "edited.yaml")
        .unwrap_or_else(|e| panic!("the fields of `{from}` → `{to}` are sound, yet: {e}"));
    match LinearModel::solvable(config, "edited.yaml") {
        Ok(_) => panic!("the model accepted `{from}` → `{to}`"),
        Err(e) => e,
    }
}

fn assert_names(error: &ConfigError, field: &str, words: &str) {
    let message = error.to_string();
    assert!(
        message.starts_with("edited.yaml: "),
        "origin missing: {message}"
    );
    assert!(
        error.fields().iter().any(|f| f == field),
        "expected field `{field}` in {:?}: {message}",
        error.fields()
    );
    assert!(
        message.contains(field),
        "message does not name `{field}`: {message}"
    );
    assert!(
        message.contains(words),
        "message lacks `{words}`: {message}"
    );
}

#[test]
fn negative_drive_unit_mass() {
    let e = reject("  mass: 240.0", "  mass: -240.0");
    assert_names(&e, "drive_unit.mass", "positive");
}

#[test]
fn zero_mount_mass() {
    let e = reject("    mass: 1.0\n    # A 1 kg", "    mass: 0.0\n    # A 1 kg");
    assert_names(&e, "mounts[0].mass", "positive");
}

#[test]
fn nan_stiffness() {
    // Refused while parsing (a `stiffness` entry may be left out, never NaN), at the first
    // bushing that has it.
    let e = reject(
        "{x: 8.4e6, y: 8.4e6, z: 8.4e6,",
        "{x: 8.4e6, y: 8.4e6, z: .nan,",
    );
    assert_names(
        &e,
        "mounts[0].base_bushing.stiffness",
        "`z` is not a number",
    );
}

#[test]
fn missing_stiffness_entry() {
    // Only a DOF with a `dynamic_stiffness` table may leave its entry out.
    let e = reject("{x: 8.4e6, y: 8.4e6, z: 8.4e6,", "{x: 8.4e6, y: 8.4e6,");
    assert_names(&e, "mounts[0].base_bushing.stiffness.z", "is missing");
    assert_names(&e, "mounts[2].unit_bushing.stiffness.z", "is missing");
}

/// The error b0 must give with hysteresis in place of its dampers and `tables` as every bushing's
/// `dynamic_stiffness`.
fn reject_tables(tables: &str) -> ConfigError {
    reject(
        "damping: {x: 112.0, y: 112.0, z: 112.0, rx: 2.65e-3, ry: 2.65e-3, rz: 2.65e-3}",
        &format!("hysteresis: {{band_hz: [5, 2000]}}\n      dynamic_stiffness: {tables}"),
    )
}

#[test]
fn a_table_error_names_its_dof_key() {
    // The DOF keying a table is named in the path, as every other key is (it used to print `?`).
    let e = reject_tables("{ry: {table: [[10, 1, 0.1], [20, 2]]}}");
    assert_names(
        &e,
        "mounts[0].base_bushing.dynamic_stiffness.ry.table[1]",
        "length 2",
    );
    let e = reject_tables("{x: {table: [[10, 1, 0.1], [20, 2, abc]]}}");
    assert_names(
        &e,
        "mounts[0].base_bushing.dynamic_stiffness.x.table[1][2]",
        "`abc`",
    );
    let e = reject_tables("{q: {table: [[10, 1, 0.1]]}}");
    assert_names(
        &e,
        "mounts[0].base_bushing.dynamic_stiffness.q",
        "unknown variant `q`",
    );
}

#[test]
fn extreme_numbers_are_quoted_as_written_not_as_hundreds_of_digits() {
    let e = reject_tables("{z: {table: [[5e-324, 1e300, 0.1], [10, 1, 0.1]]}}");
    assert_names(
        &e,
        "mounts[0].base_bushing.dynamic_stiffness.z",
        "got [5e-324, 10.0]",
    );
    assert_names(
        &e,
        "mounts[0].base_bushing.dynamic_stiffness.z.table[0]",
        "got 1e300",
    );
    assert!(e.to_string().lines().all(|l| l.len() < 200), "{e}");
}

#[test]
fn infinite_position() {
    let e = reject("[-0.22, 0.30, -0.02]", "[-0.22, .inf, -0.02]");
    assert_names(&e, "mounts[1].position[1]", "finite");
}

#[test]
fn inertia_not_positive_definite() {
    let e = reject(
        "{xx: 4.044, yy: 16.702, zz: 16.068}",
        "{xx: 4.044, yy: 16.702, zz: 16.068, xy: 9.0}",
    );
    assert_names(&e, "drive_unit.inertia", "positive definite");
}

#[test]
fn inertia_breaks_the_triangle_inequality() {
    let e = reject(
        "{xx: 4.044, yy: 16.702, zz: 16.068}",
        "{xx: 4.044, yy: 16.702, zz: 30.0}",
    );
    assert_names(&e, "drive_unit.inertia", "triangle inequality");
}

#[test]
fn duplicate_mount_names() {
    let e = reject("  - name: mount_3", "  - name: mount_1");
    assert_names(&e, "mounts[2].name", "duplicate");
}

#[test]
fn invalid_mount_name() {
    let e = reject("  - name: mount_2", "  - name: mount 2");
    assert_names(&e, "mounts[1].name", "not a valid name");
}

#[test]
fn unknown_key() {
    let e = reject(
        "  center_of_mass: [0.0, 0.0, 0.0]",
        "  centre_of_mass: [0.0, 0.0, 0.0]",
    );
    assert_names(&e, "drive_unit.centre_of_mass", "unknown field");
}

#[test]
fn unconstrained_model() {
    // Without rotational stiffness nothing holds the ring's rotations.
    let e = reject_model(
        "rx: 200.0, ry: 200.0, rz: 200.0",
        "rx: 0.0, ry: 0.0, rz: 0.0",
    );
    let message = e.to_string();
    assert!(message.contains("unconstrained"), "{message}");
    let field = &e.fields()[0];
    assert!(field.starts_with("mounts["), "{field}");
    assert!(
        message.contains("locked"),
        "the message says how to fix it: {message}"
    );
}

#[test]
fn negative_damping() {
    let e = reject("damping: {x: 112.0,", "damping: {x: -112.0,");
    assert_names(&e, "mounts[0].base_bushing.damping.x", "negative");
}

#[test]
fn loss_factor_out_of_range() {
    let e = reject("      loss_factor: 0.05", "      loss_factor: 5.0");
    assert_names(&e, "mounts[0].base_bushing.loss_factor", "[0, 2]");
}

#[test]
fn wrong_type() {
    let e = reject("  mass: 240.0", "  mass: heavy");
    assert_names(&e, "drive_unit.mass", "invalid type");
}

#[test]
fn unknown_excitation_component() {
    let e = reject("  - component: torque.x", "  - component: torque.w");
    assert_names(&e, "excitation[0].component", "axis `w`");
}

#[test]
fn bad_chirp_duration() {
    let e = reject("duration_s: 10.0", "duration_s: 0.0");
    assert_names(&e, "excitation[0].signal.duration_s", "positive");
}

#[test]
fn every_dof_locked() {
    let e = reject(
        "  center_of_mass: [0.0, 0.0, 0.0]\n",
        "  center_of_mass: [0.0, 0.0, 0.0]\n  locked: [x, y, z, rx, ry, rz]\n",
    );
    assert_names(&e, "drive_unit.locked", "every degree of freedom");
}

#[test]
fn no_mounts() {
    let text = BASE.split("mounts:\n").next().unwrap().to_string() + "mounts: []\n";
    let e = Config::from_yaml_str(&text, "edited.yaml").unwrap_err();
    assert_names(&e, "mounts", "at least one mount");
}

#[test]
fn missing_field() {
    let e = reject("  inertia: {xx: 4.044, yy: 16.702, zz: 16.068}\n", "");
    assert_names(&e, "drive_unit", "missing field `inertia`");
}

#[test]
fn unknown_file_or_model_is_an_error_not_a_panic() {
    let e = Config::resolve("no_such_model").unwrap_err();
    assert!(e.to_string().contains("built-in"), "{e}");
    let e = Config::from_yaml_str(": : :", "garbage.yaml").unwrap_err();
    assert!(e.to_string().starts_with("garbage.yaml"), "{e}");
}

const MOUNT_2: &str = "  - name: mount_2                      # rear left, high\n";

fn with_sensor(sensor: &str) -> String {
    format!("{MOUNT_2}    sensor: {sensor}\n")
}

#[test]
fn load_cell_bandwidth_must_be_below_nyquist() {
    let e = reject(MOUNT_2, &with_sensor("{bandwidth_hz: 2000.0}"));
    assert_names(
        &e,
        "mounts[1].sensor.bandwidth_hz",
        "below half the tick rate (2000 Hz)",
    );
    let e = reject(MOUNT_2, &with_sensor("{bandwidth_hz: .nan}"));
    assert_names(&e, "mounts[1].sensor.bandwidth_hz", "finite");
}

#[test]
fn load_cell_noise_and_bias_must_be_sound() {
    let e = reject(MOUNT_2, &with_sensor("{noise_std: {force: -1.0}}"));
    assert_names(&e, "mounts[1].sensor.noise_std.force", "negative");
    let e = reject(MOUNT_2, &with_sensor("{bias: {torque: [0.0, .inf, 0.0]}}"));
    assert_names(&e, "mounts[1].sensor.bias.torque[1]", "finite");
    let e = reject(MOUNT_2, &with_sensor("{noise: 1.0}"));
    assert!(e.to_string().contains("unknown field `noise`"), "{e}");
}

#[test]
fn a_load_cell_config_loads_and_round_trips() {
    let text = BASE.replacen(
        MOUNT_2,
        &with_sensor("{bandwidth_hz: 1000.0, noise_std: {force: 0.5, torque: 0.01}, bias: {force: [0.0, 0.0, 2.0]}}"),
        1,
    ) + "simulation: {seed: 42}\n";
    let config = Config::from_yaml_str(&text, "sensor.yaml").unwrap();
    let cell = config.mounts[1].sensor.unwrap();
    assert_eq!(
        (cell.bandwidth_hz, cell.noise_std.force, cell.bias.force[2]),
        (Some(1000.0), 0.5, 2.0)
    );
    assert_eq!(config.simulation.seed, 42);
    assert!(config.has_load_cells());
    assert_eq!(
        Config::from_yaml_str(&config.to_yaml(), "again").unwrap(),
        config
    );
}

#[test]
fn a_wrong_type_inside_a_signal_names_its_field() {
    let e = reject("amplitude: 10.0}", "amplitude: loud}");
    assert_names(&e, "excitation[0].signal", "field `amplitude`");
    let e = reject("duration_s: 10.0,", "duration_s: 10.0, loudness: 3,");
    assert_names(&e, "excitation[0].signal", "loudness");
    let e = reject("type: chirp", "type: chirpy");
    assert_names(&e, "excitation[0].signal", "chirpy");
}

#[test]
fn a_name_must_be_a_string() {
    let e = reject("name: b0", "name: null");
    assert_names(&e, "name", "expected a name");
    let e = reject("  - name: mount_1", "  - name: 12");
    assert_names(&e, "mounts[0].name", "expected a name");
}

#[test]
fn a_mass_matrix_that_floating_point_cannot_factor_is_named_by_validation() {
    // Principal moments 2e-12 and 1e6 kg·m² in a rotated frame: each check passes on its own, yet
    // the modes' Cholesky factorisation fails; `check` used to call this valid.
    let e = reject_model(
        "inertia: &ring_inertia {xx: 7.0e-4, yy: 7.0e-4, zz: 1.0e-3}",
        "inertia: &ring_inertia {xx: 2.0e-12, yy: 1.0e6, zz: 1.0e6}\n    orientation_deg: [30.0, 40.0, 50.0]",
    );
    assert_names(
        &e,
        "mounts[0].inertia",
        "not positive definite in floating point",
    );
}
