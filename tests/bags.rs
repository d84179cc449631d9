//! Recordings: what is written is what the engine produced, byte-reproducible, recoverable after a
//! SIGKILL, finished properly on SIGINT/SIGTERM, and analysable by `mountsim fft`.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use mountsim::bag::{Bag, ReadMode, RUN_METADATA};
use mountsim::config::{builtin, Config};
use mountsim::engine::{build, EngineKind, Sample};
use mountsim::excitation::Excitation;
use mountsim::msg::schema::WRENCH_STAMPED;
use mountsim::msg::topic::{EXCITATION_APPLIED, MOUNT_FORCE, TOTAL_FORCE};
use mountsim::msg::WrenchStamped;
use mountsim::run::{OfflineRun, OFFLINE_EPOCH_NS};

const BIN: &str = env!("CARGO_BIN_EXE_mountsim");

fn config(name: &str) -> Config {
    builtin(name).unwrap().unwrap()
}

fn record(config: &Config, engine: EngineKind, seconds: f64, dir: &Path) {
    OfflineRun {
        config,
        engine,
        substeps: Some(config.simulation.substeps),
        duration_s: seconds,
        record: Some(dir),
        overwrite: true,
    }
    .run(&AtomicBool::new(false), |_, _| {})
    .unwrap();
}

struct Message {
    topic: String,
    log_time: u64,
    stamp: u64,
    frame: String,
    wrench: [f64; 6],
}

fn read_all(dir: &Path) -> Vec<Message> {
    let bag = Bag::open(dir).unwrap();
    let mut out = Vec::new();
    bag.for_each_message(|m| {
        assert_eq!(m.type_name(), WRENCH_STAMPED);
        let w = WrenchStamped::decode_cdr(m.data).unwrap();
        out.push(Message {
            topic: m.topic().to_string(),
            log_time: m.log_time,
            stamp: w.stamp_ns(),
            frame: w.frame_id.to_string(),
            wrench: w.wrench,
        });
        Ok(())
    })
    .unwrap();
    out
}

#[test]
fn the_bag_holds_exactly_what_the_engine_produced() {
    let dir = tempfile::tempdir().unwrap();
    let bag_dir = dir.path().join("run");
    let config = config("b1");
    record(&config, EngineKind::Linear, 0.25, &bag_dir);
    assert!(bag_dir.join("metadata.yaml").exists());
    assert!(
        bag_dir.join("run_0.mcap").exists(),
        "rosbag2 names the file after the folder"
    );

    // The same run, directly.
    let mut engine = build(EngineKind::Linear, &config, None).unwrap();
    let mut excitation = Excitation::new(&config.excitation, 4000.0);
    let mut sample = Sample::new(3);
    let messages = read_all(&bag_dir);
    assert_eq!(
        messages.len(),
        1000 * 5,
        "3 mounts + total + applied per tick"
    );
    for (tick, chunk) in messages.chunks(5).enumerate() {
        engine
            .step(&excitation.sample(tick as u64), &mut sample)
            .unwrap();
        let stamp = OFFLINE_EPOCH_NS + tick as u64 * 250_000;
        for m in chunk {
            assert_eq!(m.stamp, stamp, "stamps exactly 250 µs apart");
            assert_eq!(m.log_time, stamp, "log_time = stamp");
        }
        for (i, name) in ["mount_1", "mount_2", "mount_3"].iter().enumerate() {
            assert_eq!(
                (chunk[i].topic.as_str(), chunk[i].frame.as_str()),
                (MOUNT_FORCE, *name)
            );
            assert_eq!(chunk[i].wrench, sample.mounts[i]);
        }
        assert_eq!(
            (chunk[3].topic.as_str(), chunk[3].frame.as_str()),
            (TOTAL_FORCE, "base")
        );
        assert_eq!(chunk[3].wrench, sample.total);
        assert_eq!(
            (chunk[4].topic.as_str(), chunk[4].frame.as_str()),
            (EXCITATION_APPLIED, "drive_unit")
        );
        assert_eq!(chunk[4].wrench, sample.applied);
    }
}

#[test]
fn the_bag_says_what_produced_it() {
    let dir = tempfile::tempdir().unwrap();
    let bag_dir = dir.path().join("b");
    let config = config("c1");
    record(&config, EngineKind::Rapier, 0.05, &bag_dir);
    let meta = Bag::open(&bag_dir).unwrap().metadata().unwrap();
    let run = &meta[RUN_METADATA];
    assert_eq!(run["config_name"], "c1");
    assert_eq!(run["engine"], "rapier");
    assert_eq!(
        run["substeps"], "10",
        "c1 asks for 10 substeps for its 923 Hz mode"
    );
    let embedded = Config::from_yaml_str(&run["config"], "embedded").unwrap();
    assert_eq!(embedded, config);
    // The distribution this build announces itself to (the default build is Jazzy's).
    let distro = if cfg!(feature = "humble") {
        "humble"
    } else {
        "jazzy"
    };
    assert_eq!(meta["rosbag2"]["ROS_DISTRO"], distro);
}

#[test]
fn the_same_run_gives_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let config = config("b0");
    let mut files = Vec::new();
    for name in ["x", "y"] {
        let bag_dir = dir.path().join(name).join("bag");
        record(&config, EngineKind::Rapier, 0.5, &bag_dir);
        files.push((
            std::fs::read(bag_dir.join("bag_0.mcap")).unwrap(),
            std::fs::read(bag_dir.join("metadata.yaml")).unwrap(),
        ));
    }
    assert!(files[0].0.len() > 100_000);
    assert!(
        files[0] == files[1],
        "two identical runs must give byte-identical bags"
    );
}

#[test]
fn existing_output_is_kept_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    let bag_dir = dir.path().join("bag");
    let args = [
        "run",
        "a0",
        "--offline",
        "--duration",
        "0.01",
        "--engine",
        "linear",
        "--record",
        bag_dir.to_str().unwrap(),
    ];
    assert!(Command::new(BIN).args(args).status().unwrap().success());
    let out = Command::new(BIN).args(args).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
    let mut forced = args.to_vec();
    forced.push("--force");
    assert!(Command::new(BIN).args(&forced).status().unwrap().success());
    // --force never deletes a folder that is not a bag.
    let other = dir.path().join("notes");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("important.txt"), "keep me").unwrap();
    let out = Command::new(BIN)
        .args([
            "run",
            "a0",
            "--offline",
            "--duration",
            "0.01",
            "--record",
            other.to_str().unwrap(),
            "--force",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(other.join("important.txt").exists());
}

/// Starts a long offline run recording to `dir` and waits until the bag has grown past `bytes`.
fn start_long_run(dir: &Path, bytes: u64) -> std::process::Child {
    let child = Command::new(BIN)
        .args([
            "run",
            "b0",
            "--offline",
            "--duration",
            "600",
            "--record",
            dir.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let file = dir.join(format!(
        "{}_0.mcap",
        dir.file_name().unwrap().to_str().unwrap()
    ));
    let deadline = Instant::now() + Duration::from_secs(120);
    while std::fs::metadata(&file).map(|m| m.len()).unwrap_or(0) < bytes {
        assert!(
            Instant::now() < deadline,
            "the run did not write {bytes} bytes in 120 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    child
}

fn assert_contiguous_prefix(messages: &[Message]) {
    assert!(!messages.is_empty());
    for (i, m) in messages.iter().enumerate() {
        let tick = (i / 5) as u64;
        assert_eq!(
            m.stamp,
            OFFLINE_EPOCH_NS + tick * 250_000,
            "message {i} out of sequence"
        );
    }
}

#[test]
fn a_killed_recording_is_recovered_up_to_its_last_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let bag_dir: PathBuf = dir.path().join("killed");
    let mut child = start_long_run(&bag_dir, 3_000_000);
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(
        !bag_dir.join("metadata.yaml").exists(),
        "a killed run leaves no metadata.yaml"
    );

    let original = std::fs::read(bag_dir.join("killed_0.mcap")).unwrap();
    let out = Command::new(BIN)
        .args(["bag", "recover", bag_dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        std::fs::read(bag_dir.join("killed_0.mcap")).unwrap(),
        original,
        "recovery never modifies its input"
    );
    let recovered = dir.path().join("killed-recovered");
    let messages = read_all(&recovered);
    // At ~1 MiB of uncompressed messages per chunk (~10 000 messages), at least two chunks were complete.
    assert!(messages.len() > 10_000, "recovered only {}", messages.len());
    assert_contiguous_prefix(&messages);
    let info = Bag::open(&recovered).unwrap().info.unwrap();
    assert_eq!(
        info.message_count,
        messages.len() as u64,
        "metadata.yaml agrees with the file"
    );
}

#[test]
fn sigint_and_sigterm_finish_the_bag() {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        let dir = tempfile::tempdir().unwrap();
        let bag_dir = dir.path().join("stopped");
        let child = start_long_run(&bag_dir, 1_500_000);
        // SAFETY: sending a signal to our own child.
        unsafe { libc::kill(child.id() as i32, signal) };
        let out = child.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "signal {signal}: exit {:?}",
            out.status
        );
        let messages = read_all(&bag_dir);
        assert_eq!(messages.len() % 5, 0, "whole ticks only");
        assert_contiguous_prefix(&messages);
        let info = Bag::open(&bag_dir).unwrap().info.unwrap();
        assert_eq!(info.message_count, messages.len() as u64);
    }
}

fn fft_json(args: &[&str]) -> serde_json::Value {
    let out = Command::new(BIN)
        .arg("fft")
        .args(args)
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn peak_frequencies(v: &serde_json::Value, key: &str) -> Vec<f64> {
    v[key]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["frequency_hz"].as_f64().unwrap())
        .collect()
}

#[test]
fn fft_of_chirp_bags_finds_the_paper_resonances() {
    let dir = tempfile::tempdir().unwrap();
    let a1 = dir.path().join("a1");
    record(&config("a1"), EngineKind::Rapier, 11.0, &a1);
    let v = fft_json(&[
        a1.to_str().unwrap(),
        "--input",
        "force.z",
        "--output",
        "force.z",
        "--band",
        "300",
        "1000",
    ]);
    let peaks = peak_frequencies(&v, "peaks");
    for target in [533.0, 923.0] {
        assert!(
            peaks.iter().any(|f| (f - target).abs() < 0.01 * target),
            "no peak near {target} Hz: {peaks:?}"
        );
    }
    let anti = peak_frequencies(&v, "antiresonances");
    assert!(
        anti.iter().any(|f| *f > 533.0 && *f < 923.0),
        "anti-resonance between the peaks: {anti:?}"
    );
    assert!(v["coherence_min_in_band"].as_f64().unwrap() > 0.99);

    let b0 = dir.path().join("b0");
    record(&config("b0"), EngineKind::Rapier, 11.0, &b0);
    let v = fft_json(&[
        b0.to_str().unwrap(),
        "--input",
        "torque.x",
        "--output",
        "force.z",
        "--band",
        "300",
        "1000",
    ]);
    let peaks = peak_frequencies(&v, "peaks");
    assert!(
        peaks.iter().any(|f| (f - 650.0).abs() < 15.0),
        "b0 mount resonance: {peaks:?}"
    );
    let b0_peak = v["peaks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["magnitude"].as_f64().unwrap())
        .fold(0.0, f64::max);

    let c0 = dir.path().join("c0");
    record(&config("c0"), EngineKind::Rapier, 11.0, &c0);
    let out = Command::new(BIN)
        .args([
            "fft",
            c0.to_str().unwrap(),
            "--input",
            "torque.x",
            "--output",
            "force.z",
            "--band",
            "300",
            "1000",
            "--csv",
        ])
        .arg(dir.path().join("c0.csv"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = std::fs::read_to_string(dir.path().join("c0.csv")).unwrap();
    let c0_max = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse::<f64>().unwrap())
        .fold(0.0, f64::max);
    // Symmetry: only rapier's rounding and second-order kinematics are left, ≥ 80 dB below B0.
    let below = 20.0 * (b0_peak / c0_max).log10();
    assert!(
        below > 80.0,
        "c0 total F_z only {below:.1} dB below b0's peak"
    );
}

#[test]
fn fft_names_what_is_missing() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("b");
    record(&config("a0"), EngineKind::Linear, 3.0, &bag);
    let out = Command::new(BIN)
        .args(["fft", bag.to_str().unwrap(), "--mount", "mount_9"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("mount_9") && !stderr.contains("panicked"),
        "{stderr}"
    );
    let out = Command::new(BIN)
        .args(["fft", "/no/such/bag"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("/no/such/bag"));
    // The output spectrum alone, without an input.
    let v = fft_json(&[
        bag.to_str().unwrap(),
        "--mount",
        "mount_1",
        "--nperseg",
        "4096",
    ]);
    assert!(v["input"].is_null());
    assert_eq!(v["unit"], "N/√Hz");
}

#[test]
fn bag_info_summarises() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("b");
    record(&config("a1"), EngineKind::Linear, 0.5, &bag);
    let out = Command::new(BIN)
        .args(["bag", "info", bag.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("config:    a1 (engine linear, 4000 Hz"),
        "{text}"
    );
    assert!(
        text.contains("/mount/force") && text.contains("4000"),
        "{text}"
    );
    // The rate is per frame id: one mount's 4 kHz, not the sum over the mounts.
    let mounts = config("a1").mounts.len();
    let line = text
        .lines()
        .find(|l| l.starts_with("/mount/force "))
        .unwrap();
    let fields: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(fields[fields.len() - 2], mounts.to_string(), "{line}");
    assert_eq!(fields[fields.len() - 1], "4000.0", "{line}");
    assert!(text.contains("messages:  8000"), "{text}");
}

#[test]
fn load_cells_publish_what_a_sensor_reads_and_the_bag_keeps_the_ideal_force() {
    use mountsim::config::{ForceTorque, LoadCell};
    use mountsim::msg::topic::MOUNT_FORCE_IDEAL;
    use mountsim::rig::LoadCells;
    use mountsim::spectrum::from_bag::{welch_from_bag, Signal};

    let mut config = config("b0");
    config.mounts[0].sensor = Some(LoadCell {
        bandwidth_hz: Some(500.0),
        // Small next to the force spectrum's floor, so that H is estimated to 0.1 dB in 4 s
        // where the coherence is above 0.9999 (statistical error ≈ √(1 − γ²)/√(2·segments) ≈ 0.03 dB).
        noise_std: ForceTorque {
            force: 1e-4,
            torque: 1e-5,
        },
        bias: ForceTorque {
            force: [0.0, 0.0, 3.0],
            torque: [0.0; 3],
        },
    });
    config.simulation.seed = 11;
    // Stationary broadband excitation: a chirp's sweep would bias the ratio by the filter's delay.
    config.excitation = mountsim::config::yaml::from_str(
        "[{component: torque.x, signal: {type: noise, band_hz: [20.0, 1500.0], rms: 10.0, seed: 3}}]",
    )
    .unwrap();
    let mut ideal_config = config.clone();
    ideal_config.mounts[0].sensor = None;
    let dir = tempfile::tempdir().unwrap();
    let bag_dir = dir.path().join("cells");
    record(&config, EngineKind::Linear, 4.0, &bag_dir);
    let plain = dir.path().join("plain");
    record(&ideal_config, EngineKind::Linear, 0.5, &plain);
    assert!(
        read_all(&plain)
            .iter()
            .all(|m| m.topic != MOUNT_FORCE_IDEAL),
        "ideal sensors: no second topic"
    );

    let messages = read_all(&bag_dir);
    let on =
        |topic: &str| -> Vec<&Message> { messages.iter().filter(|m| m.topic == topic).collect() };
    let (measured, ideal) = (on(MOUNT_FORCE), on(MOUNT_FORCE_IDEAL));
    assert_eq!(measured.len(), ideal.len());
    assert_eq!(measured.len(), 3 * 16_000);
    // The ideal topic is the engine's output, as the sensor-free run records it on /mount/force.
    let plain_forces: Vec<[f64; 6]> = read_all(&plain)
        .into_iter()
        .filter(|m| m.topic == MOUNT_FORCE)
        .map(|m| m.wrench)
        .collect();
    for (i, (m, p)) in ideal.iter().zip(&plain_forces).enumerate() {
        assert_eq!(m.wrench, *p, "ideal message {i}");
    }
    // Mounts without a sensor read the ideal force; mount_1's reading is the load cell applied to it.
    let mut cells = LoadCells::new(&config);
    let mut sample = Sample::new(3);
    for (tick, (m, i)) in measured.chunks(3).zip(ideal.chunks(3)).enumerate() {
        for k in 0..3 {
            assert_eq!((m[k].stamp, &m[k].frame), (i[k].stamp, &i[k].frame));
            sample.mounts[k] = i[k].wrench;
        }
        cells.measure(&mut sample);
        for (k, (m, expected)) in m.iter().zip(&sample.mounts).enumerate() {
            assert_eq!(m.wrench, *expected, "tick {tick} mount {k}");
        }
        assert_eq!(m[1].wrench, i[1].wrench);
    }

    // Offline FFT sees the load cell's low-pass: from ideal to measured force, H = the Butterworth's.
    let bag = Bag::open(&bag_dir).unwrap();
    let signal = |topic: &str| Signal {
        topic: topic.into(),
        frame_id: Some("mount_1".into()),
        component: "force.z".parse().unwrap(),
    };
    let s = welch_from_bag(
        &bag,
        Some(&signal(MOUNT_FORCE_IDEAL)),
        &signal(MOUNT_FORCE),
        4096,
        ReadMode::Strict,
    )
    .unwrap()
    .spectra;
    let mut checked = 0;
    for k in 0..s.frequencies_hz.len() {
        let f = s.frequencies_hz[k];
        if !(50.0..=1400.0).contains(&f) || s.coherence[k] < 0.9999 {
            continue;
        }
        let exact = cells.gain(0, f, config.simulation.rate_hz);
        let db = 20.0 * (s.h1[k].norm() / exact).log10();
        assert!(
            db.abs() < 0.1,
            "{f} Hz: |H| {:.4}, exact {exact:.4}",
            s.h1[k].norm()
        );
        checked += 1;
    }
    assert!(checked > 500, "only {checked} bins compared");
}
