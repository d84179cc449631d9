//! `mountsim waterfall` on recorded run-ups: order cuts against the exact model, the waterfall,
//! and the errors for bags it cannot analyse.

use std::path::Path;
use std::process::{Command, Output};

fn mountsim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mountsim"))
        .args(args)
        .output()
        .expect("the binary runs")
}

/// Records `seconds` of b0 on the linear engine into `dir`, driven by `signal` on torque.x
/// (`None`: b0's own chirp).
fn record(dir: &Path, signal: Option<&str>, seconds: &str) {
    let mut args = vec![
        "run".to_string(),
        "b0".into(),
        "--offline".into(),
        "--engine".into(),
        "linear".into(),
        "--duration".into(),
        seconds.into(),
        "--record".into(),
        dir.to_str().unwrap().into(),
    ];
    if let Some(signal) = signal {
        args.push("--excitation".into());
        args.push(format!("[{{component: torque.x, signal: {signal}}}]"));
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = mountsim(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

const RUNUP: &str = "{type: motor_runup, speed_rpm: [1500, 6000], duration_s: 8, \
                     orders: [{order: 6, amplitude: 10}, {order: 12, amplitude: 5}]}";

/// A run-up through b0's mount resonance: each order cut within 1 dB of the exact order response
/// away from ±2 % of every mode, order 12's peak where 12·rpm/60 meets the resonance within the
/// cut's speed span; the waterfall's lines, plots and CSV written.
#[test]
fn a_recorded_runup_agrees_with_the_exact_order_response() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("runup");
    record(&bag, Some(RUNUP), "8");
    let (plot, cuts, csv) = (
        dir.path().join("campbell.png"),
        dir.path().join("orders.svg"),
        dir.path().join("orders.csv"),
    );
    let out = mountsim(&[
        "waterfall",
        bag.to_str().unwrap(),
        "--revolutions",
        "4",
        "--plot",
        plot.to_str().unwrap(),
        "--orders-plot",
        cuts.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["input"], "torque.x");
    assert_eq!(v["unit"], "N");
    let orders = v["orders"].as_array().unwrap();
    assert_eq!(orders.len(), 2, "the run-up's own orders by default");
    for o in orders {
        let worst = o["worst_db_off_resonance"].as_f64().unwrap();
        assert!(worst.abs() < 1.0, "order {}: {worst} dB", o["order"]);
        assert!(o["amplitude"].as_array().unwrap().len() > 100);
    }
    // Order 12 meets the mount modes (≈653 Hz) at ≈3265 rpm.
    let peak = &orders[1]["peak"];
    let (rpm, span) = (
        peak["speed_rpm"].as_f64().unwrap(),
        peak["speed_span_rpm"].as_f64().unwrap(),
    );
    let modes: Vec<f64> = v["modes_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_f64().unwrap())
        .collect();
    let mount_modes: Vec<&f64> = modes
        .iter()
        .filter(|f| (600.0..700.0).contains(*f))
        .collect();
    assert!(!mount_modes.is_empty());
    assert!(
        mount_modes
            .iter()
            .any(|f| (rpm - 60.0 * **f / 12.0).abs() <= span),
        "order 12 peaks at {rpm} rpm (±{span}); mount modes {mount_modes:?}"
    );
    let fall = &v["waterfall"];
    assert_eq!(fall["resolution_hz"], 2.0);
    let lines = fall["frequencies_hz"].as_array().unwrap().len();
    let segments = fall["amplitude"].as_array().unwrap();
    assert!(segments.len() > 20);
    assert!(segments
        .iter()
        .all(|s| s.as_array().unwrap().len() == lines));
    for file in [&plot, &cuts, &csv] {
        assert!(
            std::fs::metadata(file).unwrap().len() > 1000,
            "{}",
            file.display()
        );
    }
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.starts_with("order,speed_rpm,frequency_hz,amplitude,exact,phase_deg\n"));
}

#[test]
fn what_it_cannot_analyse_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let refused = |bag: &Path, extra: &[&str], expect: &[&str]| {
        let mut args = vec!["waterfall", bag.to_str().unwrap()];
        args.extend_from_slice(extra);
        let out = mountsim(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        for e in expect {
            assert!(stderr.contains(e), "{args:?}: {stderr}");
        }
        assert!(!stderr.contains("panicked"), "{stderr}");
    };
    // The default excitation is a chirp: no shaft.
    let chirp = dir.path().join("chirp");
    record(&chirp, None, "1");
    refused(&chirp, &[], &["no speed information", "motor_runup"]);

    // A constant speed is a stationary tone: no waterfall against speed.
    let steady = dir.path().join("steady");
    record(
        &steady,
        Some("{type: motor_runup, speed_rpm: [3000, 3000], duration_s: 2, orders: [{order: 6, amplitude: 10}]}"),
        "2",
    );
    refused(
        &steady,
        &[],
        &["3000 rpm from start to end", "waterfall against speed"],
    );

    let runup = dir.path().join("runup");
    record(&runup, Some(RUNUP), "8");
    // 200 × 1500 rpm is 5 kHz, above the 2 kHz Nyquist frequency from the start.
    refused(
        &runup,
        &["--orders", "200"],
        &["order 200", "Nyquist", "whole run"],
    );
    refused(&runup, &["--orders", "-3"], &["order -3"]);
    refused(
        &runup,
        &["--resolution-hz", "0"],
        &["--resolution-hz", "0 Hz"],
    );
    refused(&runup, &["--resolution-hz", "1e-6"], &["--resolution-hz"]);
    refused(&runup, &["--revolutions", "NaN"], &["--revolutions"]);
    refused(
        &runup,
        &["--revolutions", "1e9"],
        &["fewer than one window"],
    );
    // A CSV that cannot be written names its file (#33).
    refused(&runup, &["--csv", "/dev/full"], &["writing /dev/full"]);
    // Less than one cycle of the order per window (#33: 0.001 exited 0 "within 400 dB" of the
    // exact model, 1e-9 computed for 45 s).
    for revolutions in ["0.001", "1e-9"] {
        refused(
            &runup,
            &["--orders", "6", "--revolutions", revolutions],
            &["cycles of order 6", "at least one"],
        );
    }
}

/// A recording cut off mid-write (a crash, a full disk): read strictly, the error names the file
/// and the damage; with --skip-damaged the intact first part is analysed, nothing invented.
#[test]
fn a_truncated_runup_is_named_or_read_as_far_as_it_is_intact() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("runup");
    record(&bag, Some(RUNUP), "8");
    let file = std::fs::read_dir(&bag)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .unwrap();
    let len = std::fs::metadata(&file).unwrap().len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&file)
        .unwrap()
        .set_len(len / 2)
        .unwrap();
    let strict = mountsim(&["waterfall", bag.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&strict.stderr);
    assert!(!strict.status.success());
    assert!(
        stderr.contains("runup_0.mcap") && stderr.contains("truncated"),
        "{stderr}"
    );
    let skipping = mountsim(&[
        "waterfall",
        bag.to_str().unwrap(),
        "--revolutions",
        "4",
        "--skip-damaged",
        "--json",
    ]);
    assert!(
        skipping.status.success(),
        "{}",
        String::from_utf8_lossy(&skipping.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&skipping.stdout).unwrap();
    for o in v["orders"].as_array().unwrap() {
        let last = o["time_s"]
            .as_array()
            .unwrap()
            .last()
            .unwrap()
            .as_f64()
            .unwrap();
        assert!(
            last < 6.0,
            "order {} reaches {last} s of a half-kept 8 s run",
            o["order"]
        );
        assert!(o["worst_db_off_resonance"].as_f64().unwrap().abs() < 1.0);
    }
}
