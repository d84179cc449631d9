//! The `mountsim` command line as a user runs it: outputs, file formats and error messages.

use std::path::Path;
use std::process::{Command, Output};

fn mountsim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mountsim"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn ok(args: &[&str]) -> String {
    let out = mountsim(args);
    assert!(
        out.status.success(),
        "mountsim {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn json(args: &[&str]) -> serde_json::Value {
    serde_json::from_str(&ok(args)).expect("valid JSON")
}

#[test]
fn modes_json_is_sorted_and_labelled() {
    let v = json(&["modes", "a0", "--json"]);
    let modes = v["modes"].as_array().unwrap();
    assert_eq!(modes.len(), 3);
    let f: Vec<f64> = modes
        .iter()
        .map(|m| m["frequency_hz"].as_f64().unwrap())
        .collect();
    assert!(f.windows(2).all(|w| w[0] <= w[1]));
    assert!(
        (f[0] - 29.744).abs() < 0.01
            && (f[1] - 652.34).abs() < 0.01
            && (f[2] - 653.02).abs() < 0.01
    );
    assert_eq!(modes[0]["label"], "drive_unit z");
}

#[test]
fn a_launch_config_file_and_its_builtin_name_give_the_same_modes() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("launch_configs/c1.yaml");
    assert_eq!(
        ok(&["modes", file.to_str().unwrap(), "--json"]),
        ok(&["modes", "c1", "--json"])
    );
}

#[test]
fn no_arguments_checks_the_default_model() {
    let out = ok(&[]);
    assert!(out.contains("model b0: valid"), "{out}");
    assert!(out.contains("static load"), "{out}");
    assert!(out.contains("mount_3"), "{out}");
}

#[test]
fn frf_writes_csv_plot_and_reports_the_compare_band() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("a.csv");
    let png = dir.path().join("a.png");
    let svg = dir.path().join("a.svg");
    let out = ok(&[
        "frf",
        "a0",
        "--input",
        "force.z",
        "--output",
        "total.force.z",
        "--compare",
        "a1",
        "--step",
        "0.05",
        "--csv",
        csv.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert!(out.contains("a1 below a0 from 5"), "{out}");

    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("frequency_hz,magnitude,phase_deg"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 19981);
    assert_eq!(rows[0][0], 1.0);
    assert!(
        (rows[0][1] - 1.0).abs() < 0.01,
        "quasi-static transmissibility is 1"
    );
    assert!(
        dir.path().join("a_a1.csv").exists(),
        "the compared model's CSV is written beside"
    );

    let png_bytes = std::fs::read(&png).unwrap();
    assert_eq!(&png_bytes[1..4], b"PNG");
    assert!(
        png_bytes.len() > 10_000,
        "a real picture, not an empty canvas"
    );

    ok(&["frf", "b0", "--plot", svg.to_str().unwrap(), "--step", "1"]);
    let svg_text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        svg_text.contains("<svg") && svg_text.contains("Frequency (Hz)"),
        "labelled axes"
    );
    assert!(
        svg_text.contains("dB re 1 N/N·m"),
        "magnitude axis in dB with units"
    );
}

#[test]
fn frf_json_lists_peaks() {
    let v = json(&[
        "frf",
        "a1",
        "--input",
        "force.z",
        "--output",
        "total.force.z",
        "--json",
        "--from",
        "400",
        "--to",
        "1000",
    ]);
    let peaks: Vec<f64> = v["peaks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["frequency_hz"].as_f64().unwrap())
        .collect();
    assert!(peaks.iter().any(|f| (f - 533.0).abs() < 3.0), "{peaks:?}");
    assert!(peaks.iter().any(|f| (f - 923.0).abs() < 3.0), "{peaks:?}");
    assert_eq!(
        v["frequencies_hz"].as_array().unwrap().len(),
        v["magnitude"].as_array().unwrap().len()
    );
    assert_eq!(v["unit"], "N/N");
}

/// The secondary path of active control: mount_2's actuator to mount_2's force. Far above the
/// modes the bodies stay put and the sensor reads the actuator's reaction alone (−1 N/N).
#[test]
fn frf_from_an_actuator_is_the_secondary_path() {
    let v = json(&[
        "frf",
        "b0",
        "--input",
        "mount_2.actuator.force.z",
        "--output",
        "mount_2.force.z",
        "--damping",
        "viscous",
        "--json",
        "--from",
        "1900",
        "--to",
        "1900",
    ]);
    assert_eq!(v["input"], "mount_2.actuator.force.z");
    let m = v["magnitude"][0].as_f64().unwrap();
    assert!((m - 1.0).abs() < 0.02, "{m}");
    let phase = v["phase_deg"][0].as_f64().unwrap();
    assert!((phase.abs() - 180.0).abs() < 2.0, "{phase}");
}

#[test]
fn design_mount_json() {
    let v = json(&[
        "design-mount",
        "--stiffness",
        "8.4e6",
        "--youngs-modulus",
        "5e6",
        "--density",
        "1100",
        "--alpha",
        "0.5",
        "--target-hz",
        "533",
        "--json",
    ]);
    let mass = v["mass"].as_f64().unwrap();
    assert!((mass - 1.498).abs() < 0.001, "{mass}");
    assert!((v["resonance_hz"].as_f64().unwrap() - 533.0).abs() < 1e-9);
}

#[test]
fn errors_are_messages_not_panics() {
    for args in [
        &["modes", "no_such_model"][..],
        &["frf", "--output", "mount_9.force.z"],
        &["frf", "--input", "torque.q"],
        &["frf", "--input", "mount_9.actuator.force.z"],
        &["frf", "--from", "10", "--to", "1"],
        &["frf", "--plot", "/tmp/plot.jpg"],
        &[
            "design-mount",
            "--stiffness",
            "-1",
            "--youngs-modulus",
            "5e6",
            "--density",
            "1100",
            "--target-hz",
            "500",
        ],
    ] {
        let out = mountsim(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} should fail");
        assert!(stderr.contains("error"), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
    }
    let stderr = String::from_utf8(
        mountsim(&[
            "design-mount",
            "--stiffness",
            "-1",
            "--youngs-modulus",
            "5e6",
            "--density",
            "1100",
            "--target-hz",
            "500",
        ])
        .stderr,
    )
    .unwrap();
    assert!(stderr.contains("stiffness"), "{stderr}");
}

#[test]
fn every_command_refuses_a_model_nothing_holds() {
    // Every field is sound, but nothing resists the mounts' rotations: the model's own check,
    // which runs apart from the field checks, must still stop each command that takes a config.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("loose.yaml");
    let text = include_str!("../launch_configs/b0.yaml").replacen(
        "rx: 200.0, ry: 200.0, rz: 200.0",
        "rx: 0.0, ry: 0.0, rz: 0.0",
        1,
    );
    std::fs::write(&path, text).unwrap();
    let config = path.to_str().unwrap();
    let bag = dir.path().join("bag");
    for args in [
        &["check", config][..],
        &["modes", config],
        &["frf", config],
        &[
            "run",
            config,
            "--offline",
            "--duration",
            "0.01",
            "--record",
            bag.to_str().unwrap(),
        ],
    ] {
        let out = mountsim(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} accepted a loose model");
        assert!(
            stderr.contains("unconstrained") && stderr.contains("loose.yaml"),
            "{args:?}: {stderr}"
        );
    }
    assert!(!bag.exists(), "a refused run left a recording");
}

#[test]
fn a_too_stiff_model_is_refused_with_the_flags_that_run_it() {
    // b0 with a tiny ring inertia: a mode far above what 8 rapier substeps can step. The library
    // names the remedy; the command line names its flags (the library knows none).
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("too_stiff.yaml");
    let text = include_str!("../launch_configs/b0.yaml").replace(
        "{xx: 7.0e-4, yy: 7.0e-4, zz: 1.0e-3}",
        "{xx: 7.0e-9, yy: 7.0e-9, zz: 1.0e-8}",
    );
    std::fs::write(&path, text).unwrap();
    let out = mountsim(&[
        "run",
        path.to_str().unwrap(),
        "--offline",
        "--engine",
        "rapier",
        "--substeps",
        "8",
        "--duration",
        "0.01",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains("too stiff for 8 substeps"), "{stderr}");
    let hint = stderr
        .lines()
        .find_map(|l| l.trim().strip_prefix("hint: "))
        .unwrap_or_else(|| panic!("no hint: {stderr}"));
    assert!(
        hint.contains("--substeps auto") && hint.contains("--engine linear"),
        "{hint}"
    );
    let needed: u32 = hint
        .strip_prefix("--substeps ")
        .and_then(|h| h.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{hint}"));
    assert!(needed > 8, "{hint}");
}

#[test]
fn a_live_run_with_a_bad_setting_names_it_and_its_flag_before_joining_dds() {
    // Refused while the options are built, before any DDS participant exists (no network
    // namespace needed): the library names the setting, the command line its flag.
    for (args, what, flag) in [
        (
            &["--stale-timeout", "0"][..],
            "stale timeout",
            "--stale-timeout",
        ),
        (&["--input-limit", "NaN"], "input limit", "--input-limit"),
        (
            &["--schedule-horizon", "-1"],
            "schedule horizon",
            "--schedule-horizon",
        ),
        (&["--duration", "0"], "duration", "--duration"),
        (&["--lockstep"], "name the actuators", "--lockstep-actuator"),
        (
            &["--lockstep", "--lockstep-actuator", "mount_9"],
            "no mount `mount_9`",
            "--lockstep-actuator",
        ),
    ] {
        let out = mountsim(&[&["run", "b0"][..], args].concat());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} accepted: {stderr}");
        assert!(stderr.contains(what), "{args:?}: {stderr}");
        assert!(
            stderr.contains(&format!("hint: {flag}")),
            "{args:?}: {stderr}"
        );
        assert!(
            !stderr.contains("node /"),
            "{args:?} started the node: {stderr}"
        );
    }
}

#[test]
fn floor_measures_every_cpu_and_refuses_absurd_durations() {
    let out = mountsim(&["floor", "--seconds", "0.2", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let cpus = report["cpus"].as_array().unwrap();
    assert!(!cpus.is_empty());
    for cpu in cpus {
        // 0.2 s of 250 µs deadlines, each woken no earlier than due.
        assert_eq!(cpu["wake_ups"], 800, "{cpu}");
        let (p99, max) = (
            cpu["p99_us"].as_f64().unwrap(),
            cpu["max_us"].as_f64().unwrap(),
        );
        assert!(p99 >= 0.0 && p99 <= max, "{cpu}");
    }
    for (seconds, says) in [("0", "--seconds"), ("nan", "--seconds"), ("601", "600")] {
        let out = mountsim(&["floor", "--seconds", seconds]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && stderr.contains(says),
            "{seconds}: {stderr}"
        );
    }
}

/// A `--plot` name that cannot be written is refused before any work, naming the flag: every
/// command that plots used to finish its work (and print its tables) first.
#[test]
fn every_plot_path_is_checked_before_the_work() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no_such_dir").join("plot.png");
    let missing = missing.to_str().unwrap();
    for plot in ["plot.jpg", "plot", missing] {
        for command in [
            &["frf", "b0"][..],
            &["bushing", "b0h", "--mount", "mount_2", "--bushing", "unit"],
            &["fft", "bags/b0_chirp_3s"],
            &["sweep", "b0", "--vary", "mounts.mount_2.mass=0.5..1.5:3"],
        ] {
            let out = mountsim(&[command, &["--plot", plot]].concat());
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(
                out.status.code(),
                Some(2),
                "{command:?} --plot {plot}: {stderr}"
            );
            assert!(
                stderr.contains("--plot") && stderr.contains(plot),
                "{command:?}: {stderr}"
            );
            assert!(out.stdout.is_empty(), "{command:?} worked first");
        }
    }
}

/// `bench --json` is the text report's data: every section, and figures that are physics, not
/// timing (the engines' mode errors against the exact model, the linear engine's form). The
/// speeds themselves are only checked to be figures: this machine is shared and noisy.
#[test]
fn bench_json_holds_every_figure() {
    let v = json(&[
        "bench",
        "--quick",
        "--configs",
        "a0,b0h",
        "--seconds",
        "0.05",
        "--repeat",
        "1",
        "--runup-seconds",
        "2",
        "--json",
    ]);
    let figure = |x: &serde_json::Value| x.as_f64().is_some_and(|x| x.is_finite() && x > 0.0);
    let configs = v["configs"].as_array().unwrap();
    assert_eq!(
        configs
            .iter()
            .map(|c| c["config"].as_str().unwrap())
            .collect::<Vec<_>>(),
        ["a0", "b0h"]
    );
    for c in configs {
        assert!(figure(&c["rapier_rt"]) && figure(&c["linear_rt"]), "{c}");
        assert!(c["linear_mode_error"].as_f64().unwrap() < 1e-6, "{c}");
        assert!(
            c["linear_form"].as_str().unwrap().starts_with("modal"),
            "{c}"
        );
    }
    // a0 is viscous; b0h has rubber: no one-step map of rapier's, and a viscous counterpart.
    assert!(configs[0]["rapier_mode_error"].as_f64().unwrap() < 2e-3);
    assert!(configs[0]["viscous"].is_null());
    assert!(configs[1]["rapier_mode_error"].is_null());
    assert!(figure(&configs[1]["viscous"]["rapier_rt"]));
    let alone = v["linear_alone"].as_array().unwrap();
    assert_eq!(alone.len(), 2);
    for row in alone {
        assert!(
            figure(&row["offline_run_rt"]) && figure(&row["default_rt"]),
            "{row}"
        );
        let read = row["read_share"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&read), "{row}");
    }
    let rings = v["mount_counts"].as_array().unwrap();
    assert_eq!(
        rings
            .iter()
            .map(|r| r["mounts"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        [2, 3, 4, 6, 8]
    );
    assert!(rings
        .iter()
        .all(|r| r["rapier_mode_error"].as_f64().unwrap() < 2e-3));
    assert_eq!(
        v["memory"].as_array().unwrap().len(),
        0,
        "--quick skips memory"
    );
    assert_eq!(v["runup"]["seconds"], 2.0);
    assert!(figure(&v["runup"]["read_s"]) && figure(&v["runup"]["analyse_s"]));
}

/// A CSV that cannot be written (a full disk) is an error naming the file, in every command that
/// writes one (#33: `waterfall --csv /dev/full` named none).
#[test]
fn an_unwritable_csv_names_its_file() {
    let bag = concat!(env!("CARGO_MANIFEST_DIR"), "/bags/b0_chirp_3s");
    for args in [
        &["fft", bag, "--input", "torque.x", "--csv", "/dev/full"][..],
        &["frf", "a0", "--csv", "/dev/full"],
        &[
            "sweep",
            "a1",
            "--vary",
            "mounts.mount_2.mass=0.4..0.6:2",
            "--csv",
            "/dev/full",
        ],
    ] {
        let out = mountsim(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(stderr.contains("/dev/full"), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}
