//! Rubber bushings (`hysteresis`, `dynamic_stiffness`): the causal Prony fit against the paper's
//! ideal structural damping in the exact model, measured tables, and bad input named by field.

use mountsim::config::{builtin, Config, Input};
use mountsim::linear::{Damping, LinearModel};
use mountsim::model::viscoelastic::{fits, Branch, Prony, Target, MAX_BRANCHES};
use mountsim::sensor::Sensor;
use mountsim::spectrum;
use nalgebra::{Complex, DMatrix};

fn b0h() -> Config {
    builtin("b0h").unwrap().unwrap()
}

/// (frequency Hz, dB) of each peak on a 0.05 Hz grid from 1 to 1000 Hz, as `frf` lists them.
fn peaks(config: &Config, damping: Damping) -> Vec<(f64, f64)> {
    let linear = LinearModel::new(config);
    let grid: Vec<f64> = (20..=20_000).map(|i| i as f64 * 0.05).collect();
    let input: Input = "torque.x".parse().unwrap();
    let sensor: Sensor = "total.force.z".parse().unwrap();
    let h = linear
        .frf(&input, &sensor, &grid, damping)
        .unwrap()
        .magnitude();
    spectrum::peaks(&grid, &h, spectrum::DEFAULT_PROMINENCE_DB)
        .into_iter()
        .map(|p| (p.frequency_hz, spectrum::to_db(p.magnitude)))
        .collect()
}

#[test]
fn hysteresis_matches_structural_damping_peak_for_peak_within_what_causality_allows() {
    let config = b0h();
    let structural = peaks(&config, Damping::Structural);
    let model = peaks(&config, Damping::Model);
    assert_eq!(structural.len(), model.len(), "{structural:?}\n{model:?}");
    assert!(structural.len() >= 5, "{structural:?}");
    let eta = 0.05;
    for ((fs, ds), (fm, dm)) in structural.iter().zip(&model) {
        assert!(
            (ds - dm).abs() < 1.0,
            "peak at {fs} Hz: {ds:.2} dB structural, {dm:.2} dB model"
        );
        // A constant-η causal model's storage stiffness is (f/f_ref)^(2η/π) of the ideal's.
        let allowed = eta / std::f64::consts::PI * (fs / 650.0).ln().abs() + 0.005;
        assert!(
            (fm / fs - 1.0).abs() <= allowed,
            "peak at {fs} Hz moved to {fm} Hz: more than {:.2} %",
            100.0 * allowed
        );
    }
    // Viscous dashpots with b0's 112 N·s/m leave the rigid-body peaks some 25 dB sharper.
    let viscous = peaks(&builtin("b0").unwrap().unwrap(), Damping::Viscous);
    assert!(viscous[0].1 - structural[0].1 > 20.0, "{viscous:?}");
}

#[test]
fn every_fit_of_b0h_holds_its_loss_factor_within_5_percent_with_at_most_8_branches() {
    let fitted = fits(&b0h());
    assert_eq!(fitted.len(), 3 * 2 * 6);
    for f in &fitted {
        assert!(f.fit.branches.len() <= MAX_BRANCHES, "{f:?}");
        assert!(f.quality.loss_factor_error < 0.05, "{f:?}");
        assert!(f.quality.storage_error < 0.01, "{f:?}");
    }
}

#[test]
fn viscous_bushings_are_unchanged_by_the_model_damping() {
    let config = builtin("b0").unwrap().unwrap();
    let linear = LinearModel::new(&config);
    let grid = [30.0, 300.0, 650.0, 900.0];
    let input: Input = "torque.x".parse().unwrap();
    let sensor: Sensor = "mount_2.force.z".parse().unwrap();
    let a = linear
        .frf(&input, &sensor, &grid, Damping::Viscous)
        .unwrap();
    let b = linear.frf(&input, &sensor, &grid, Damping::Model).unwrap();
    for (x, y) in a.values.iter().zip(&b.values) {
        assert!((x - y).norm() <= 1e-9 * x.norm(), "{x} vs {y}");
    }
}

/// A deterministic ±`amount` relative perturbation.
fn noise(i: usize, amount: f64) -> f64 {
    let x = ((i as f64 + 1.0) * 12.9898).sin() * 43758.5453;
    1.0 + amount * (2.0 * (x - x.floor()) - 1.0)
}

fn table_of(k: impl Fn(f64) -> (f64, f64), noisy: f64) -> Vec<[f64; 3]> {
    (0..=30)
        .map(|i| {
            let f = 5.0 * (400.0f64).powf(i as f64 / 30.0);
            let (storage, eta) = k(f);
            [
                f,
                storage * noise(2 * i, noisy),
                eta * noise(2 * i + 1, noisy),
            ]
        })
        .collect()
}

#[test]
fn measured_tables_are_fitted_within_0_2_db_of_their_own_complex_stiffness() {
    let constant_q = Target::ConstantQ {
        stiffness: 8.4e6,
        loss_factor: 0.08,
        reference_hz: 300.0,
    };
    let three = Prony {
        relaxed: 5.0e6,
        branches: [(1.5e6, 15.0), (1.0e6, 150.0), (2.0e6, 1200.0)]
            .map(|(k, f)| Branch {
                stiffness: k,
                tau_s: 1.0 / (2.0 * std::f64::consts::PI * f),
            })
            .to_vec(),
    };
    let tables = [
        table_of(|f| constant_q.at(f), 0.0),
        table_of(
            |f| {
                let k = three.at(f);
                (k.re, k.im / k.re)
            },
            0.01,
        ),
    ];
    for rows in tables {
        let band = [rows[0][0], rows[rows.len() - 1][0]];
        let target = Target::Table(rows);
        let (fit, _) = Prony::fit(&target, band);
        for i in 0..=200 {
            let f = band[0] * (band[1] / band[0]).powf(i as f64 / 200.0);
            let (want, got) = (target.complex_at(f), fit.at(f));
            let db = 20.0 * (got.norm() / want.norm()).log10();
            assert!(db.abs() < 0.2, "{db:.3} dB at {f:.1} Hz");
            let phase = (got.arg() - want.arg()).abs();
            assert!(
                phase < 0.2 * want.arg().max(0.01),
                "phase {phase} at {f:.1} Hz"
            );
        }
    }
}

fn with_base_bushing(extra: &str) -> String {
    let mut text = include_str!("../launch_configs/b0h.yaml").to_string();
    text = text.replace(
        "      hysteresis: {band_hz: [5.0, 2000.0], reference_hz: 650.0}",
        &format!("      hysteresis: {{band_hz: [5.0, 2000.0], reference_hz: 650.0}}\n{extra}"),
    );
    text
}

fn error_of(text: &str) -> String {
    match Config::from_yaml_str(text, "test") {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_rubber_input_is_refused_naming_the_field() {
    let cases = [
        (
            "      damping: {x: 112, y: 0, z: 0, rx: 0, ry: 0, rz: 0}",
            "exclude each other",
        ),
        (
            "      dynamic_stiffness: {z: {table: [[10, 8e6, 0.05]]}}",
            "dynamic_stiffness.z`: needs at least two rows",
        ),
        (
            "      dynamic_stiffness: {z: {table: [[100, 8e6, 0.05], [10, 8e6, 0.05]]}}",
            "dynamic_stiffness.z.table[1]`: frequencies must be positive and increasing",
        ),
        (
            "      dynamic_stiffness: {z: {table: [[10, -8e6, 0.05], [100, 8e6, 0.05]]}}",
            "table[0]`: storage stiffness must lie in",
        ),
        (
            "      dynamic_stiffness: {z: {table: [[10, 8e6, -0.05], [100, 8e6, 0.05]]}}",
            "table[0]`: loss factor must lie in [0, 2]",
        ),
        (
            "      dynamic_stiffness: {z: {file: no-such-table.csv}}",
            "dynamic_stiffness.z.file`",
        ),
        (
            "      dynamic_stiffness: {z: {file: no-such-table.csv, table: [[1, 1, 0], [2, 1, 0]]}}",
            "not both",
        ),
    ];
    for (extra, expected) in cases {
        let e = error_of(&with_base_bushing(extra));
        assert!(
            e.contains(expected) && e.contains("mounts[0].base_bushing"),
            "{expected}: {e}"
        );
    }
    for (band, expected) in [
        (
            "[2000.0, 5.0], reference_hz: 650.0",
            "band_hz`: needs 0 < low < high",
        ),
        (
            "[5.0, 2000.0], reference_hz: 3000.0",
            "reference_hz`: must lie inside band_hz",
        ),
    ] {
        let text = include_str!("../launch_configs/b0h.yaml").replacen(
            "[5.0, 2000.0], reference_hz: 650.0",
            band,
            1,
        );
        let e = error_of(&text);
        assert!(e.contains(expected), "{expected}: {e}");
    }
}

/// A DOF with a table may leave its `stiffness` entry out (it becomes the table's storage at the
/// geometric middle of the table's frequencies); any other may not, and a NaN is refused.
#[test]
fn a_table_dof_may_leave_its_stiffness_out() {
    let stiffness =
        "      stiffness: {x: 8.4e6, y: 8.4e6, z: 8.4e6, rx: 200.0, ry: 200.0, rz: 200.0}";
    let without_z = "      stiffness: {x: 8.4e6, y: 8.4e6, rx: 200.0, ry: 200.0, rz: 200.0}";
    let rows = [[10.0, 7.0e6, 0.05], [1000.0, 9.0e6, 0.07]];
    let table = "      dynamic_stiffness: {z: {table: [[10, 7.0e6, 0.05], [1000, 9.0e6, 0.07]]}}";
    let text = with_base_bushing(table).replacen(stiffness, without_z, 1);
    let config = Config::from_yaml_str(&text, "test").unwrap();
    let k = config.mounts[0].base_bushing.stiffness.z;
    let expected = mountsim::model::viscoelastic::Target::Table(rows.to_vec())
        .at(100.0)
        .0;
    assert!(k == expected && 7.0e6 < k && k < 9.0e6, "{k} vs {expected}");
    // What a bag embeds is complete: the filled-in entry is written out.
    let again = Config::from_yaml_str(&config.to_yaml(), "again").unwrap();
    assert_eq!(
        again.mounts[0].base_bushing.stiffness,
        config.mounts[0].base_bushing.stiffness
    );

    let e = error_of(&with_base_bushing("").replacen(stiffness, without_z, 1));
    assert!(
        e.contains("mounts[0].base_bushing.stiffness.z") && e.contains("is missing"),
        "{e}"
    );
    let nan = "      stiffness: {x: 8.4e6, y: 8.4e6, z: .nan, rx: 200.0, ry: 200.0, rz: 200.0}";
    let e = error_of(&with_base_bushing(table).replacen(stiffness, nan, 1));
    assert!(e.contains("`z` is not a number"), "{e}");
}

#[test]
fn a_table_read_from_csv_equals_the_same_table_inline_and_bad_csv_names_its_line() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("mount_z.csv"),
        "frequency_hz,storage,loss_factor\n10,7.9e6,0.04\n100,8.4e6,0.05\n1000,9.6e6,0.07\n",
    )
    .unwrap();
    let write = |name: &str, table: &str| {
        let path = dir.path().join(name);
        std::fs::write(
            &path,
            with_base_bushing(&format!("      dynamic_stiffness: {{z: {table}}}")),
        )
        .unwrap();
        path
    };
    let from_file = Config::load(&write("file.yaml", "{file: mount_z.csv}")).unwrap();
    let inline = Config::load(&write(
        "inline.yaml",
        "{table: [[10, 7.9e6, 0.04], [100, 8.4e6, 0.05], [1000, 9.6e6, 0.07]]}",
    ))
    .unwrap();
    assert_eq!(
        from_file.mounts[0].base_bushing.dynamic_stiffness[&mountsim::config::Dof::Z].table,
        inline.mounts[0].base_bushing.dynamic_stiffness[&mountsim::config::Dof::Z].table
    );
    std::fs::write(
        dir.path().join("bad.csv"),
        "frequency_hz,storage,loss_factor\n10,7.9e6\n",
    )
    .unwrap();
    let e = Config::load(&write("bad.yaml", "{file: bad.csv}"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("bad.csv line 2") && e.contains("dynamic_stiffness.z.file"),
        "{e}"
    );
}

/// The first-order system the time engines step has exactly the response `frf --damping model`
/// computes: C (iωI − A)⁻¹ B against the model's dynamic stiffness, per mount and DOF.
#[test]
fn the_time_engines_state_space_is_the_exact_models_frf() {
    let linear = LinearModel::new(&b0h());
    let system = linear.state_space().unwrap();
    let branches: usize = fits(&b0h()).iter().map(|f| f.fit.branches.len()).sum();
    assert_eq!(system.branches, branches);
    let states = system.a.nrows();
    let a = system.a.map(|v| Complex::new(v, 0.0));
    let input: Input = "torque.x".parse().unwrap();
    for f in [3.0, 29.7, 120.0, 653.0, 1500.0] {
        let omega = 2.0 * std::f64::consts::PI * f;
        let z = DMatrix::<Complex<f64>>::identity(states, states) * Complex::new(0.0, omega) - &a;
        let x = z
            .lu()
            .solve(&system.b.column(3).map(|v| Complex::new(v, 0.0)))
            .unwrap();
        let y = system.c.map(|v| Complex::new(v, 0.0)) * x;
        for (mount, name) in ["mount_1", "mount_2", "mount_3"].iter().enumerate() {
            for (c, component) in ["force.x", "force.y", "force.z", "torque.x"]
                .iter()
                .enumerate()
            {
                let sensor: Sensor = format!("{name}.{component}").parse().unwrap();
                let exact = linear
                    .frf(&input, &sensor, &[f], Damping::Model)
                    .unwrap()
                    .values[0];
                let found = y[6 * mount + c];
                assert!(
                    (found - exact).norm() <= 1e-7 * exact.norm().max(1e-12),
                    "{sensor} at {f} Hz: state space {found}, frf {exact}"
                );
            }
        }
    }
}

/// Statics holds the unit on the relaxed (zero-frequency) springs, where the time engines settle
/// once the branches have relaxed: softer than the reference `stiffness`, so it sags further.
#[test]
fn statics_use_the_relaxed_stiffness() {
    let viscous = LinearModel::new(&builtin("b0").unwrap().unwrap());
    let rubber = LinearModel::new(&b0h());
    let sag = |l: &LinearModel| l.static_equilibrium().unwrap().displacement[2];
    let ratio = sag(&rubber) / sag(&viscous);
    let fit = &fits(&b0h())[2].fit;
    // docs/configuration.md: "b0h sags 25.7 % further than b0".
    assert!(
        (ratio - 1.257).abs() < 0.0005,
        "sag ratio {ratio}, relaxed k0 {}",
        fit.relaxed
    );
    // The same loads carried either way: the unit's weight.
    let total = |l: &LinearModel| -> f64 {
        l.static_equilibrium()
            .unwrap()
            .mount_loads
            .iter()
            .map(|m| m.force[2])
            .sum()
    };
    assert!((total(&rubber) / total(&viscous) - 1.0).abs() < 1e-9);
}

#[test]
fn the_bushing_command_writes_target_and_fit_side_by_side() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("fit.csv");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mountsim"))
        .args([
            "bushing",
            "b0h",
            "--mount",
            "mount_2",
            "--bushing",
            "unit",
            "--csv",
        ])
        .arg(&csv)
        .arg("--plot")
        .arg(dir.path().join("fit.svg"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').skip(1).map(|v| v.parse().unwrap()).collect())
        .collect();
    assert!(rows.len() > 6 * 100, "{}", rows.len());
    for r in &rows {
        assert!(
            (r[3] / r[1] - 1.0).abs() < 0.005 && (r[4] / r[2] - 1.0).abs() < 0.05,
            "{r:?}"
        );
    }
    // The plot: storage and loss factor over a log frequency axis, every DOF's target and fit.
    let svg = std::fs::read_to_string(dir.path().join("fit.svg")).unwrap();
    for text in [
        "storage stiffness, target and fit",
        "loss factor, target and fit",
        "Frequency (Hz)",
        "rz fit",
        "\n1000\n", // a log axis labels its decades
    ] {
        assert!(svg.contains(text), "`{text}` not in the plot");
    }
    let viscous = std::process::Command::new(env!("CARGO_BIN_EXE_mountsim"))
        .args(["bushing", "b0", "--mount", "mount_2", "--bushing", "base"])
        .output()
        .unwrap();
    assert!(!viscous.status.success());
    assert!(String::from_utf8_lossy(&viscous.stderr).contains("is viscous"));
}

/// A measured table read from a CSV runs as it is checked (#33: `run --offline` refused every
/// such configuration, on both engines, for the `file` still beside the table it had filled in):
/// both engines step it, the recorded bag embeds the table, not the file, so it reads back without
/// the CSV, and the same run from the bag's configuration gives the same forces.
#[test]
fn a_table_from_a_csv_file_runs_on_both_engines_and_its_bag_carries_the_table() {
    use mountsim::bag::{Bag, ReadMode};
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("z.csv"),
        "frequency_hz,storage,loss_factor\n5,7.9e6,0.04\n100,8.4e6,0.05\n2000,9.6e6,0.07\n",
    )
    .unwrap();
    let config = dir.path().join("table.yaml");
    std::fs::write(
        &config,
        with_base_bushing("      dynamic_stiffness: {z: {file: z.csv}}"),
    )
    .unwrap();
    let loaded = Config::load(&config).unwrap();
    let table = &loaded.mounts[0].base_bushing.dynamic_stiffness[&mountsim::config::Dof::Z];
    for engine in ["linear", "rapier"] {
        let bag = dir.path().join(format!("run_{engine}"));
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_mountsim"))
            .args([
                "run",
                config.to_str().unwrap(),
                "--offline",
                "--duration",
                "0.05",
            ])
            .args(["--engine", engine, "--record", bag.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{engine}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        // Read back with the CSV gone: the bag must not need it.
        std::fs::remove_file(dir.path().join("z.csv")).ok();
        let read = mountsim::spectrum::from_bag::read_wrenches(
            &Bag::open(&bag).unwrap(),
            ReadMode::Strict,
        )
        .unwrap();
        assert!(read.warnings.is_empty(), "{engine}: {:?}", read.warnings);
        let embedded = read.config.expect("the bag embeds its configuration");
        let recorded =
            &embedded.mounts[0].base_bushing.dynamic_stiffness[&mountsim::config::Dof::Z];
        assert_eq!(recorded.table, table.table, "{engine}");
        assert_eq!(
            recorded.file, None,
            "{engine}: the bag carries the table, not the file"
        );
        std::fs::write(
            dir.path().join("z.csv"),
            "frequency_hz,storage,loss_factor\n5,7.9e6,0.04\n100,8.4e6,0.05\n2000,9.6e6,0.07\n",
        )
        .unwrap();
    }
    // An override (what `run --excitation` and `--rate` do) checks the loaded configuration as it
    // stands, its table already read.
    LinearModel::overridden(&loaded, None, Some(2000.0), "override").unwrap();
}

/// A band or a table whose frequencies the rubber fit cannot represent is refused by field, in
/// every command alike, before any work (#33: a ratio that overflowed panicked with "capacity
/// overflow" in five commands; `[1, 1e300]` ran 20 s to a non-finite state at tick 1).
#[test]
fn a_rubber_band_beyond_what_the_fit_represents_is_refused_by_every_command() {
    let dir = tempfile::tempdir().unwrap();
    // b0h with every hysteresis band `band` (its reference at `reference`), run as `mountsim
    // COMMAND b0h.yaml ARGS…`.
    let run = |band: &str, reference: &str, command: &[&str]| {
        let text = include_str!("../launch_configs/b0h.yaml").replacen(
            "[5.0, 2000.0], reference_hz: 650.0",
            &format!("{band}, reference_hz: {reference}"),
            1,
        );
        let path = dir.path().join("band.yaml");
        std::fs::write(&path, &text).unwrap();
        let mut args = vec![command[0], path.to_str().unwrap()];
        args.extend(&command[1..]);
        std::process::Command::new(env!("CARGO_BIN_EXE_mountsim"))
            .args(&args)
            .current_dir(dir.path())
            .output()
            .unwrap()
    };
    let offline = |engine| vec!["run", "--offline", "--engine", engine, "--duration", "0.02"];
    let bands = [
        ("[1.0e-300, 1.0e300]", "must lie within"),
        ("[5.0e-324, 1.0]", "must lie within"),
        ("[1.0, 1.0e300]", "must lie within"),
        ("[1.0e-150, 1.0e150]", "must lie within"),
        ("[0.001, 1000000.0]", "must lie within"),
        ("[0.001, 10000.0]", "at most 5 decades"),
    ];
    for (band, says) in bands {
        for command in [
            vec!["check"],
            vec!["modes"],
            vec!["frf", "--input", "torque.x", "--output", "total.force.z"],
            vec!["bushing", "--mount", "mount_1", "--bushing", "base"],
            offline("linear"),
            offline("rapier"),
        ] {
            let out = run(band, "1.0", &command);
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(
                !out.status.success() && out.status.code() != Some(101),
                "{band} {command:?}: a refusal, not a panic: {err}"
            );
            assert!(
                err.contains("hysteresis.band_hz") && err.contains(says),
                "{band} {command:?}: {err}"
            );
        }
    }
    // The widest bands accepted, at both ends: their damped modes are solved, and both engines
    // step them to a finite state.
    for band in ["[0.001, 100.0]", "[1.0, 100000.0]"] {
        let reference = if band.starts_with("[0.001") {
            "1.0"
        } else {
            "100.0"
        };
        for command in [vec!["modes"], offline("linear"), offline("rapier")] {
            let out = run(band, reference, &command);
            assert!(
                out.status.success(),
                "{band} {command:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
}

/// CSV files read as written (#33): a first line that is not a header is a row (a typo in it is an
/// error, not a header dropped), a header may follow comments and blank lines, a byte-order mark
/// and CR line endings are read, a NUL is refused by file and line, a bad row of a file outside the
/// configuration's folder is not quoted, and a row's value beyond the bushings' limits is named by
/// the file and its data row.
#[test]
fn stiffness_csvs_are_read_as_written_and_every_refusal_names_the_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let rows = "5,7.9e6,0.04\n100,8.4e6,0.05\n2000,9.6e6,0.07\n";
    let load = |name: &str, csv: &[u8]| {
        std::fs::write(dir.path().join(format!("{name}.csv")), csv).unwrap();
        let config = dir.path().join(format!("{name}.yaml"));
        std::fs::write(
            &config,
            with_base_bushing(&format!(
                "      dynamic_stiffness: {{z: {{file: {name}.csv}}}}"
            )),
        )
        .unwrap();
        Config::load(&config).map(|c| {
            c.mounts[0].base_bushing.dynamic_stiffness[&mountsim::config::Dof::Z]
                .table
                .clone()
        })
    };
    let expected = load("plain", rows.as_bytes()).unwrap();
    assert_eq!(expected.len(), 3);
    for (name, csv) in [
        ("bom", format!("\u{feff}{rows}")),
        ("cr", rows.replace('\n', "\r")),
        ("crlf", rows.replace('\n', "\r\n")),
        (
            "header_late",
            format!("# measured 2026-12\n\nfrequency_hz,storage,loss_factor\n{rows}"),
        ),
    ] {
        assert_eq!(load(name, csv.as_bytes()).unwrap(), expected, "{name}");
    }
    for (name, csv, says) in [
        (
            "typo",
            "5x,7.9e6,0.04\n100,8.4e6,0.05\n2000,9.6e6,0.07\n".to_string(),
            "typo.csv line 1",
        ),
        (
            "bom_typo",
            "\u{feff}5x,7.9e6,0.04\n100,8.4e6,0.05\n".to_string(),
            "bom_typo.csv line 1",
        ),
        (
            "nul",
            "5,7.9e6,0.04\n100,8.4\0e6,0.05\n".to_string(),
            "nul.csv line 2: a NUL byte",
        ),
        (
            "cr_bad",
            "5,7.9e6,0.04\r100,8.4e6\r2000,9.6e6,0.07\r".to_string(),
            "cr_bad.csv line 2",
        ),
        (
            "nan",
            "5,7.9e6,0.04\n100,8.4e6,0.05\n200,NaN,0.05\n300,8.6e6,0.05\n2000,9.6e6,0.07\n"
                .to_string(),
            "file (nan.csv, data row 3)`: must be finite",
        ),
        (
            "stiff",
            "5,7.9e6,0.04\n100,8.4e13,0.05\n2000,9.6e6,0.07\n".to_string(),
            "file (stiff.csv, data row 2)`: storage stiffness must lie in",
        ),
    ] {
        let e = load(name, csv.as_bytes()).unwrap_err().to_string();
        assert!(e.contains(says), "{name}: {e}");
    }
    // Outside the configuration's folder: named, not quoted.
    let elsewhere = tempfile::tempdir().unwrap();
    let secret = elsewhere.path().join("secret.csv");
    std::fs::write(&secret, "password=hunter2\n").unwrap();
    let config = dir.path().join("outside.yaml");
    std::fs::write(
        &config,
        with_base_bushing(&format!(
            "      dynamic_stiffness: {{z: {{file: {}}}}}",
            secret.display()
        )),
    )
    .unwrap();
    let e = Config::load(&config).unwrap_err().to_string();
    assert!(
        e.contains("secret.csv line 1") && !e.contains("hunter2"),
        "{e}"
    );
}

/// `check` (text and `--json`) warns where a fit misses its target by more than 5 % (#34): a
/// constant-Q η of 2, a table that breaks Kramers–Kronig; never on the built-in rubber, nor on η = 1,
/// which the exact constant-Q law fits within 2.5 %. A table whose fit keeps no stiffness at 0 Hz is
/// refused naming it.
#[test]
fn a_fit_that_misses_its_target_is_told_and_one_without_static_stiffness_refused() {
    let dir = tempfile::tempdir().unwrap();
    let check = |name: &str, text: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_mountsim"))
            .args(["check", "--json"])
            .arg(&path)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        if !out.status.success() {
            return Err(stderr);
        }
        let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let warnings: Vec<String> = report["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w.as_str().unwrap().to_string())
            .collect();
        assert_eq!(report["fits"].as_array().unwrap().len(), 36, "{report}");
        Ok(warnings)
    };
    let b0h = include_str!("../launch_configs/b0h.yaml");
    for builtin in ["b0h", "b0m"] {
        let config = LinearModel::resolve_config(builtin).unwrap();
        assert!(
            fits(&config).iter().all(|f| f.miss().is_none()),
            "{builtin}"
        );
    }
    let eta = |v: &str| b0h.replace("loss_factor: 0.05", &format!("loss_factor: {v}"));
    assert_eq!(
        check("eta1.yaml", &eta("1.0")).unwrap(),
        Vec::<String>::new()
    );
    let warnings = check("eta2.yaml", &eta("2.0")).unwrap();
    assert_eq!(warnings.len(), 36, "{warnings:?}");
    assert!(
        warnings[0].starts_with("mount_1.base_bushing x: the fitted rubber misses its target")
            && warnings[0].contains("more than 5 %"),
        "{warnings:?}"
    );
    let constant = |eta: f64| {
        with_base_bushing(&format!(
            "      dynamic_stiffness: {{z: {{table: [[5, 8.4e6, {eta}], [2000, 8.4e6, {eta}]]}}}}"
        ))
    };
    let warnings = check("kk.yaml", &constant(0.1)).unwrap();
    assert!(
        warnings.len() == 6 && warnings.iter().all(|w| w.contains("Kramers–Kronig")),
        "{warnings:?}"
    );
    let refused = check("k0.yaml", &constant(0.3)).unwrap_err();
    assert!(
        refused.contains("dynamic_stiffness.z`: the fitted rubber has no stiffness at 0 Hz"),
        "{refused}"
    );
    // A run says so too, once, not 36 times.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mountsim"))
        .args([
            "run",
            "--offline",
            "--duration",
            "0.01",
            "--engine",
            "linear",
        ])
        .arg(dir.path().join("kk.yaml"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let told: Vec<&str> = stderr.lines().filter(|l| l.contains("rubber")).collect();
    assert!(
        told.len() == 2
            && told[0].contains("misses its target")
            && told[1].contains("and 5 more rubber fits miss their targets"),
        "{stderr}"
    );
}
