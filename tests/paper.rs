//! `mountsim paper` on shortened runs: every simulated number of the summary agrees with the exact
//! model within stated tolerances, and the exact numbers with the paper.

use std::path::{Path, PathBuf};
use std::process::Command;

fn quantity<'a>(summary: &'a serde_json::Value, key: &str) -> &'a serde_json::Value {
    summary["quantities"]
        .as_array()
        .unwrap()
        .iter()
        .find(|q| q["key"] == key)
        .unwrap_or_else(|| panic!("no {key}"))
}

fn values(q: &serde_json::Value, column: &str) -> Vec<f64> {
    q[column]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

#[test]
fn paper_summary_from_shortened_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("paper");
    let status = Command::new(env!("CARGO_BIN_EXE_mountsim"))
        .args([
            "paper",
            "--out",
            out.to_str().unwrap(),
            "--chirp-seconds",
            "4",
            "--nperseg",
            "4096",
        ])
        .status()
        .unwrap();
    assert!(status.success());
    let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let summary: serde_json::Value = serde_json::from_str(&text).unwrap();
    // The file reads back as the library's report, NaN (written as null) included.
    let typed: mountsim::report::paper::PaperSummary = serde_json::from_str(&text).unwrap();
    assert_eq!(
        typed.quantities.len(),
        summary["quantities"].as_array().unwrap().len()
    );
    assert_eq!(
        typed.peaks.len(),
        summary["peaks"].as_array().unwrap().len()
    );
    let df = summary["resolution_hz"].as_f64().unwrap();
    assert!((df - 4000.0 / 4096.0).abs() < 1e-9);

    // Resonances: the measured peak within two bins (A0's rigid mode) or 1 % (mount modes).
    let q = quantity(&summary, "a0_drive_unit_mode");
    let (exact, sim) = (values(q, "exact_viscous"), values(q, "simulated"));
    assert!((exact[0] - 29.7).abs() < 0.1, "paper: 29.7 Hz");
    assert!(
        (sim[0] - exact[0]).abs() <= 2.0 * df,
        "{sim:?} vs {exact:?}"
    );
    let q = quantity(&summary, "a0_mount_modes");
    let (exact, sim) = (values(q, "exact_viscous"), values(q, "simulated"));
    assert!((exact[0] - 652.3).abs() < 0.1 && (exact[1] - 653.0).abs() < 0.1);
    assert!((sim[0] - 652.7).abs() < 0.01 * 652.7, "{sim:?}");
    let q = quantity(&summary, "a1_mount_modes");
    let (exact, sim) = (values(q, "exact_viscous"), values(q, "simulated"));
    assert!((exact[0] - 533.0).abs() < 1.0 && (exact[1] - 923.0).abs() < 1.0);
    for (s, e) in sim.iter().zip(&exact) {
        assert!((s - e).abs() < 0.01 * e, "{sim:?} vs {exact:?}");
    }
    let q = quantity(&summary, "b0_peak");
    let (exact, sim) = (values(q, "exact_viscous"), values(q, "simulated"));
    assert!((sim[0] - exact[0]).abs() < 0.01 * exact[0] && (exact[0] - 650.0).abs() < 15.0);

    // Bands: edges within 5 Hz of the exact model with the same (viscous) damping.
    for key in ["a1_band", "b1_band", "c1_band"] {
        let q = quantity(&summary, key);
        let (exact, sim) = (values(q, "exact_viscous"), values(q, "simulated"));
        assert_eq!(sim.len(), 3, "{key}: no simulated band");
        assert!(
            (sim[0] - exact[0]).abs() < 5.0 && (sim[1] - exact[1]).abs() < 5.0,
            "{key}: {sim:?} vs {exact:?}"
        );
    }
    // The exact model against the paper's numbers.
    let band = values(quantity(&summary, "a1_band"), "exact_structural");
    assert!(
        (band[0] - 561.0).abs() <= 3.0 && (band[1] - 812.0).abs() <= 3.0,
        "{band:?}"
    );
    let c1 = values(quantity(&summary, "c1_band"), "simulated");
    assert!(c1[2] >= 200.0, "C1 band {c1:?}");
    let b2 = quantity(&summary, "b2_band_width");
    assert!(values(b2, "exact_viscous")[0] < 1.0 && values(b2, "simulated")[0] < 5.0);
    let c0 = quantity(&summary, "c0_fz_below_b0");
    assert!(values(c0, "exact_structural")[0] > 200.0);
    assert!(
        values(c0, "simulated")[0] > 60.0,
        "C0's F_z must sit far below B0's in the runs too"
    );

    // The hysteretic runs: the same mount modes and bands as their exact model.
    for key in ["a0_mount_modes", "a1_mount_modes", "b0_peak"] {
        let q = quantity(&summary, key);
        let (exact, sim) = (
            values(q, "exact_hysteresis"),
            values(q, "simulated_hysteresis"),
        );
        assert!(!sim.is_empty() && !exact.is_empty(), "{key}: {q}");
        for s in &sim {
            let nearest = exact
                .iter()
                .map(|e| (s - e).abs() / e)
                .fold(f64::INFINITY, f64::min);
            assert!(nearest < 0.01, "{key}: {sim:?} vs {exact:?}");
        }
    }
    for key in ["a1_band", "b1_band", "c1_band"] {
        let q = quantity(&summary, key);
        let (exact, sim) = (
            values(q, "exact_hysteresis"),
            values(q, "simulated_hysteresis"),
        );
        assert!(
            sim.len() == 3 && (sim[0] - exact[0]).abs() < 5.0 && (sim[1] - exact[1]).abs() < 5.0,
            "{key}: {sim:?} vs {exact:?}"
        );
    }

    // Peaks under the three dampings: viscous dashpots leave the rigid-body modes 20 dB or more
    // too sharp; the causal hysteresis matches the ideal η's heights within 1 dB, its frequencies
    // lower by the Kramers–Kronig shift (η/π)·|ln(f/650 Hz)| + 0.5 %; the runs' mount peaks meet
    // their exact models within 1 dB and 1 %.
    let rows = summary["peaks"].as_array().unwrap();
    assert_eq!(rows.len(), 14, "two peaks for each of seven models");
    let pair = |row: &serde_json::Value, column: &str| -> (f64, f64) {
        let v = values(row, column);
        assert_eq!(v.len(), 2, "{column}: {row}");
        (v[0], v[1])
    };
    for row in rows {
        let (fs, ds) = pair(row, "structural");
        let (_, dv) = pair(row, "viscous");
        let (fh, dh) = pair(row, "hysteresis");
        assert!((dh - ds).abs() < 1.0, "hysteresis against ideal η: {row}");
        let shift = 0.05 / std::f64::consts::PI * (fs / 650.0).ln().abs() + 0.005;
        assert!((fh - fs).abs() <= shift * fs, "{row}");
        if row["kind"] == "rigid-body" {
            assert!(
                dv - ds > 20.0,
                "viscous rigid-body peak not 20 dB too sharp: {row}"
            );
            assert!(values(row, "simulated_hysteresis").is_empty(), "{row}");
        } else {
            for (exact, sim) in [
                ("viscous", "simulated_viscous"),
                ("hysteresis", "simulated_hysteresis"),
            ] {
                let ((fe, de), (f, d)) = (pair(row, exact), pair(row, sim));
                assert!(
                    (d - de).abs() < 1.0 && (f - fe).abs() < 0.01 * fe,
                    "{sim}: {row}"
                );
            }
        }
    }

    // What a reader gets.
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("| A1 below A0 in transmitted force"), "{md}");
    assert!(md.contains("| B0 | total.force.z | rigid-body |"), "{md}");
    // Two header rows, one row per quantity and one per peak.
    assert_eq!(
        md.lines().filter(|l| l.starts_with("| ")).count(),
        2 + summary["quantities"].as_array().unwrap().len() + rows.len()
    );
    for figure in [
        "fig4_a0_vs_a1",
        "fig8_b0_b1_b2_fz",
        "fig9_b0_vs_c0_fz",
        "fig10_c0_vs_c1_fy",
        "damping_b0_fz",
    ] {
        for ext in ["png", "svg", "csv"] {
            let path = out.join(format!("{figure}.{ext}"));
            assert!(
                std::fs::metadata(&path)
                    .map(|m| m.len() > 1000)
                    .unwrap_or(false),
                "{}",
                path.display()
            );
        }
        let svg = std::fs::read_to_string(out.join(format!("{figure}.svg"))).unwrap();
        assert!(
            svg.contains("Frequency (Hz)") && svg.contains("dB re 1 N/"),
            "{figure}: axes labelled with units"
        );
        assert!(
            svg.contains("simulated") && svg.contains("exact"),
            "{figure}: legend names the curves"
        );
    }
    for model in ["a0", "a1", "b0", "b1", "b2", "c0", "c1"] {
        for bag in [model.to_string(), format!("{model}_hysteresis")] {
            assert!(out.join("bags").join(bag).join("metadata.yaml").exists());
        }
    }
    output_folder_is_checked_before_anything_is_written(&out);
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                files.push((path.clone(), std::fs::read(&path).unwrap()));
            }
        }
    }
    files.sort();
    files
}

/// `paper --out` writes into a missing or empty folder, or over an earlier run with `--force`;
/// a folder holding anything else is refused before any run, even with `--force`, and left as it
/// was (a summary.md of someone else's used to be written over).
fn output_folder_is_checked_before_anything_is_written(earlier: &Path) {
    let paper = |out: &Path, force: bool| {
        let mut args = vec![
            "paper",
            "--out",
            out.to_str().unwrap(),
            "--chirp-seconds",
            "1",
        ];
        if force {
            args.push("--force");
        }
        Command::new(env!("CARGO_BIN_EXE_mountsim"))
            .args(args)
            .output()
            .unwrap()
    };
    let refused = |out: &Path, force: bool, words: &[&str]| {
        let before = snapshot(out);
        let result = paper(out, force);
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert_eq!(result.status.code(), Some(2), "{stderr}");
        for word in words {
            assert!(stderr.contains(word), "`{word}` not in {stderr}");
        }
        assert!(snapshot(out) == before, "{}: modified", out.display());
    };
    refused(earlier, false, &["earlier run", "--force"]);
    std::fs::write(earlier.join("notes.txt"), "mine").unwrap();
    refused(earlier, true, &["`notes.txt`", "does not write"]);
    std::fs::remove_file(earlier.join("notes.txt")).unwrap();

    let theirs = earlier.parent().unwrap().join("theirs");
    std::fs::create_dir(&theirs).unwrap();
    std::fs::write(theirs.join("summary.md"), "# My thesis\n").unwrap();
    refused(&theirs, true, &["summary.md", "did not write"]);
    std::fs::remove_file(theirs.join("summary.md")).unwrap();
    std::fs::write(theirs.join("summary.json"), "{\"grade\": 1}").unwrap();
    refused(&theirs, true, &["summary.json", "did not write"]);
}
