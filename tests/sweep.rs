//! Design studies: the sweep answers the paper's open question on Model A — a larger mass difference
//! widens the improved-isolation band — as a monotone trend, and its outputs are usable.

use std::process::Command;

use mountsim::config::builtin;
use mountsim::design::sweep::{best, sweep, Metric, Study, Variation};
use mountsim::linear::Damping;

#[test]
fn a_larger_mass_difference_widens_the_improved_band_of_model_a() {
    let a0 = builtin("a0").unwrap().unwrap();
    // m1 = 1 + d, m2 = 1 − d for d = 0.05 … 0.7.
    let vary: Vec<Variation> = vec![
        "mounts.mount_1.mass=1.05..1.7:14".parse().unwrap(),
        "mounts.mount_2.mass=0.95..0.3:14".parse().unwrap(),
    ];
    let study = Study {
        input: "force.z".parse().unwrap(),
        output: "total.force.z".parse().unwrap(),
        band: [300.0, 1000.0],
        step_hz: 0.25,
        damping: Damping::Structural,
        linked: true,
    };
    let designs = sweep(&a0, &vary, &study).unwrap();
    assert_eq!(designs.len(), 14);
    let widths: Vec<f64> = designs.iter().map(|d| d.band_width_hz).collect();
    assert!(
        widths.windows(2).all(|w| w[1] > w[0]),
        "not monotone: {widths:?}"
    );
    assert!(widths[0] > 0.0 && widths[13] > 300.0, "{widths:?}");
    // The paper's A1 (1.5 / 0.5 kg) is on this line: its band is 561–812 Hz.
    let a1 = designs
        .iter()
        .find(|d| (d.values[0] - 1.5).abs() < 1e-9)
        .unwrap();
    assert!(
        (a1.band_from_hz - 560.0).abs() < 3.0 && (a1.band_to_hz - 812.0).abs() < 3.0,
        "{a1:?}"
    );
    assert!((best(&designs, Metric::Band).unwrap().values[0] - 1.7).abs() < 1e-9);
    // The trade-off: the worst peak (the lighter mount's resonance region) grows with the split.
    let peaks: Vec<f64> = designs.iter().map(|d| d.peak_db).collect();
    assert!(peaks[13] > peaks[1], "{peaks:?}");
}

#[test]
fn grid_sweeps_cover_every_combination_and_flag_invalid_designs() {
    let b0 = builtin("b0").unwrap().unwrap();
    let vary: Vec<Variation> = vec![
        "mounts.mount_2.mass=-0.5,0.6,1.0".parse().unwrap(),
        "mounts.mount_3.mass=0.8,1.2".parse().unwrap(),
    ];
    let study = Study {
        input: "torque.x".parse().unwrap(),
        output: "total.force.z".parse().unwrap(),
        band: [300.0, 650.0],
        step_hz: 1.0,
        damping: Damping::Structural,
        linked: false,
    };
    let designs = sweep(&b0, &vary, &study).unwrap();
    assert_eq!(designs.len(), 6);
    assert_eq!(
        designs.iter().filter(|d| d.error.is_some()).count(),
        2,
        "negative masses are rejected"
    );
    assert!(designs[0].error.as_deref().unwrap().contains("positive"));
    // The baseline itself (1.0, … ) is never below itself.
    let same = designs.iter().find(|d| d.values == vec![1.0, 0.8]).unwrap();
    assert!(same.error.is_none());
    let bad: Vec<Variation> = vec!["mounts.mount_7.mass=1,2".parse().unwrap()];
    let e = sweep(&b0, &bad, &study).unwrap_err().to_string();
    assert!(e.contains("mount_7"), "{e}");
}

#[test]
fn the_command_writes_csv_plot_and_retuned_geometry() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("s.csv");
    let png = dir.path().join("s.png");
    let heat = dir.path().join("h.svg");
    let out = Command::new(env!("CARGO_BIN_EXE_mountsim"))
        .args([
            "sweep",
            "a0",
            "--vary",
            "mounts.mount_1.mass=1.1..1.5:5",
            "--vary",
            "mounts.mount_2.mass=0.9..0.5:5",
            "--link",
        ])
        .args([
            "--band",
            "300",
            "1000",
            "--retune",
            "--csv",
            csv.to_str().unwrap(),
            "--plot",
            png.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("mounts.mount_1.mass = 1.5 kg"), "{text}");
    assert!(
        text.contains("mount_1") && text.contains("length") && text.contains("outer Ø"),
        "{text}"
    );
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert!(rows.starts_with("mounts.mount_1.mass,mounts.mount_2.mass,band_from_hz,band_to_hz,band_width_hz,peak_db,error"));
    assert_eq!(rows.lines().count(), 6);
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);

    let out = Command::new(env!("CARGO_BIN_EXE_mountsim"))
        .args([
            "sweep",
            "b0",
            "--vary",
            "mounts.mount_2.mass=0.5..1.5:4",
            "--vary",
            "mounts.mount_3.mass=0.5..1.5:3",
        ])
        .args([
            "--band",
            "300",
            "650",
            "--metric",
            "peak",
            "--plot",
            heat.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let svg = std::fs::read_to_string(&heat).unwrap();
    assert!(
        svg.contains("mounts.mount_2.mass (kg)") && svg.contains("worst peak (dB)"),
        "axes and scale labelled"
    );
}

#[test]
fn the_study_as_json_names_its_best_design() {
    let out = Command::new(env!("CARGO_BIN_EXE_mountsim"))
        .args([
            "sweep",
            "a0",
            "--vary",
            "mounts.mount_2.mass=0.5..1.0:6",
            "--vary",
            "mounts.mount_1.mass=1.0,1.5",
            "--band",
            "300",
            "1000",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: mountsim::design::sweep::SweepReport =
        serde_json::from_slice(&out.stdout).expect("the report reads back as its own type");
    assert_eq!(
        report.parameters,
        ["mounts.mount_2.mass", "mounts.mount_1.mass"]
    );
    assert_eq!(report.units, ["kg", "kg"]);
    assert_eq!(report.designs.len(), 12, "the full grid");
    let best = report.best().expect("a0's designs are all valid");
    let widest = report
        .designs
        .iter()
        .map(|d| d.band_width_hz)
        .fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(best.band_width_hz, widest);
    assert!(
        widest > 100.0,
        "a mass difference widens the band: {widest} Hz"
    );
}
