//! Inputs that would exhaust memory, time or the disk, or give non-finite results, are refused
//! before any work with a message naming the input and the limit; the whole record is analysed.

use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use mountsim::bag::BagWriter;
use mountsim::excitation::Wrench;
use mountsim::msg::topic::{MOUNT_FORCE, TOTAL_FORCE};

const BIN: &str = env!("CARGO_BIN_EXE_mountsim");

/// Runs mountsim; a run that outlives `limit` is killed and fails the test (a hang).
fn mountsim_within(args: &[&str], limit: Duration) -> Output {
    let mut child = Command::new(BIN)
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            child.kill().unwrap();
            panic!("mountsim {args:?} still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.wait_with_output().unwrap()
}

fn mountsim(args: &[&str]) -> Output {
    mountsim_within(args, Duration::from_secs(60))
}

/// The command failed cleanly (exit 1 or 2, not a panic or a signal) saying each of `words`.
fn refused(args: &[&str], words: &[&str]) {
    let out = mountsim(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        matches!(out.status.code(), Some(1) | Some(2)),
        "{args:?}: exit {:?}: {stderr}",
        out.status
    );
    for word in words {
        assert!(stderr.contains(word), "{args:?}: `{word}` not in: {stderr}");
    }
    // Each cause is said once: none repeats what an earlier line already said.
    let mut said = String::new();
    for line in stderr.lines() {
        if let Some(cause) = line.trim_start().strip_prefix("caused by: ") {
            assert!(!said.contains(cause), "{args:?}: said twice: {stderr}");
        }
        said += line;
    }
}

fn b0_with(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> String {
    let text = edit(std::fs::read_to_string("launch_configs/b0.yaml").unwrap());
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_string()
}

/// An offline linear-engine run of `model` for `seconds`, recorded to `bag`.
fn record(model: &str, seconds: &str, bag: &Path) {
    let out = mountsim(&[
        "run",
        model,
        "--offline",
        "--engine",
        "linear",
        "--duration",
        seconds,
        "--record",
        bag.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn sizes_are_checked_before_anything_is_allocated() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("short");
    record("a0", "0.5", &bag);
    let bag = bag.to_str().unwrap();
    refused(
        &["fft", bag, "--nperseg", "18446744073709551615"],
        &["samples per segment", "1048576"],
    );
    refused(
        &["fft", bag, "--nperseg", "1000000"],
        &["fewer than one segment"],
    );
    refused(
        &["frf", "--step", "1e-6"],
        &["more than the limit of 1000000"],
    );
    refused(
        &[
            "sweep",
            "b0",
            "--vary",
            "mounts.mount_1.mass=0.5..1.5:1000000000000",
        ],
        &["limit"],
    );
    refused(
        &[
            "sweep",
            "b0",
            "--vary",
            "mounts.mount_1.mass=0.5..1.5:100000",
            "--vary",
            "mounts.mount_2.mass=0.5..1.5:100000",
        ],
        &["10000000000 designs", "limit of 100000"],
    );
    // Many mounts: refused by count, before the exact model's matrices (10 000 mounts would need
    // 28.8 GB; their 6 MB file is already refused by its size).
    let mut config: serde_json::Value =
        serde_json::to_value(mountsim::config::builtin("b0").unwrap().unwrap()).unwrap();
    let mount = config["mounts"][0].clone();
    config["mounts"] = serde_json::Value::Array(
        (0..300)
            .map(|i| {
                let mut m = mount.clone();
                m["name"] = format!("m{i}").into();
                m
            })
            .collect(),
    );
    let path = dir.path().join("many.yaml");
    std::fs::write(&path, serde_json::to_string(&config).unwrap()).unwrap();
    refused(
        &["check", path.to_str().unwrap()],
        &["mounts", "300 mounts", "limit of 200"],
    );
    let huge = dir.path().join("huge.yaml");
    std::fs::write(&huge, "x".repeat(6 << 20)).unwrap();
    refused(&["check", huge.to_str().unwrap()], &["4194304-byte limit"]);
}

#[test]
fn time_and_disk_are_bounded() {
    let dir = tempfile::tempdir().unwrap();
    // b0's chirp replaced by band noise, whose setup filters 20 s of samples at the rate.
    let noisy = b0_with(dir.path(), "noisy.yaml", |t| {
        let head = t.split("\nexcitation:").next().unwrap().to_string();
        head + "\nsimulation: {rate_hz: 1.0e9}\nexcitation:\n  - component: torque.x\n    \
                signal: {type: noise, band_hz: [20.0, 1000.0], rms: 1.0, seed: 1}\n"
    });
    refused(&["check", &noisy], &["simulation.rate_hz", "1 MHz"]);
    refused(
        &["run", "--offline", "--rate", "1e9"],
        &["simulation.rate_hz"],
    );
    refused(
        &["run", "b0", "--offline", "--duration", "1e308"],
        &["duration", "limit"],
    );
    let bag = dir.path().join("huge");
    refused(
        &[
            "run",
            "b0",
            "--offline",
            "--duration",
            "9000000",
            "--record",
            bag.to_str().unwrap(),
        ],
        &["needs about", "MB free"],
    );
    assert!(!bag.exists(), "nothing is written for a refused run");
    refused(
        &["run", "b0", "--offline", "--duration", "1e-6"],
        &["less than one tick"],
    );
}

#[test]
fn only_regular_files_of_bounded_size_and_depth_are_read() {
    let dir = tempfile::tempdir().unwrap();
    refused(
        &["check", "/dev/zero"],
        &["/dev/zero", "not a regular file"],
    );
    let fifo = dir.path().join("fifo.yaml");
    mkfifo(&fifo);
    refused(&["check", fifo.to_str().unwrap()], &["not a regular file"]);
    let deep = dir.path().join("deep.yaml");
    std::fs::write(&deep, "[".repeat(80_000) + &"]".repeat(80_000)).unwrap();
    refused(&["check", deep.to_str().unwrap()], &["nested", "limit"]);
    let deep_block = dir.path().join("deep_block.yaml");
    let text: String = (0..2_000)
        .map(|i| format!("{}k{i}:\n", " ".repeat(i)))
        .collect();
    std::fs::write(&deep_block, text).unwrap();
    // A streaming parser refuses it at its first key, before any depth is reached.
    refused(
        &["check", deep_block.to_str().unwrap()],
        &["unknown field `k0`"],
    );
    let big = dir.path().join("big.yaml");
    std::fs::write(&big, "# padding\n".repeat(600_000)).unwrap();
    refused(&["check", big.to_str().unwrap()], &["limit"]);
    // The excitation option's file goes through the same reader.
    refused(
        &["run", "--offline", "--excitation", "/dev/zero"],
        &["--excitation", "not a regular file"],
    );
}

fn mkfifo(path: &Path) {
    let c = std::ffi::CString::new(path.to_str().unwrap()).unwrap();
    // SAFETY: a NUL-terminated path we own.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
}

/// Opening a FIFO for reading waits for a writer: every bag reader must refuse one unopened,
/// whether it is the bag, a file the bag lists, or its metadata.yaml. A YAML alias bomb in
/// metadata.yaml (a billion strings from 300 bytes) is stopped by the parser's budget.
#[test]
fn a_bag_made_of_fifos_or_an_alias_bomb_is_refused_without_blocking() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    record("b0", "0.05", &bag);
    let piped = dir.path().join("piped");
    std::fs::create_dir(&piped).unwrap();
    std::fs::copy(bag.join("metadata.yaml"), piped.join("metadata.yaml")).unwrap();
    mkfifo(&piped.join("bag_0.mcap"));
    let lone = dir.path().join("lone.mcap");
    mkfifo(&lone);
    let no_metadata = dir.path().join("no_metadata");
    std::fs::create_dir(&no_metadata).unwrap();
    std::fs::copy(bag.join("bag_0.mcap"), no_metadata.join("bag_0.mcap")).unwrap();
    mkfifo(&no_metadata.join("metadata.yaml"));
    let limit = Duration::from_secs(20);
    let out = dir.path().join("recovered");
    let out = out.to_str().unwrap();
    for target in [&piped, &lone, &no_metadata] {
        let target = target.to_str().unwrap();
        for args in [
            &["bag", "info", target][..],
            &["fft", target, "--nperseg", "16"],
            &["bag", "recover", target, "--out", out],
            &["replay", target, "--domain-id", "231"],
        ] {
            let output = mountsim_within(args, limit);
            let said =
                String::from_utf8_lossy(&output.stderr) + String::from_utf8_lossy(&output.stdout);
            assert!(said.contains("not a regular file"), "{args:?}: {said}");
            if args[1] == "recover" && target.ends_with("no_metadata") {
                // Recovery does not need metadata.yaml: it says so and finds the .mcap by name.
                assert!(output.status.success(), "{args:?}: {said}");
                assert!(said.contains("metadata.yaml not used"), "{said}");
                assert!(said.contains("kept 1000 messages"), "{said}");
            } else {
                assert_eq!(output.status.code(), Some(2), "{args:?}: {said}");
            }
        }
    }
    let bomb = dir.path().join("bomb");
    std::fs::create_dir(&bomb).unwrap();
    std::fs::copy(bag.join("bag_0.mcap"), bomb.join("bag_0.mcap")).unwrap();
    let mut yaml =
        String::from("rosbag2_bagfile_information:\n  l0: &l0 [x, x, x, x, x, x, x, x, x, x]\n");
    for level in 1..9 {
        let p = level - 1;
        yaml += &format!(
            "  l{level}: &l{level} [{}]\n",
            vec![format!("*l{p}"); 10].join(", ")
        );
    }
    let metadata = std::fs::read_to_string(bag.join("metadata.yaml")).unwrap();
    yaml += metadata
        .strip_prefix("rosbag2_bagfile_information:\n")
        .unwrap();
    std::fs::write(bomb.join("metadata.yaml"), yaml).unwrap();
    let bomb = bomb.to_str().unwrap();
    let out = mountsim_within(&["bag", "info", bomb], limit);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("metadata.yaml") && stderr.contains("parser's limit"),
        "{stderr}"
    );
}

#[test]
fn non_finite_results_are_errors_that_name_their_cause() {
    let dir = tempfile::tempdir().unwrap();
    let heavy = b0_with(dir.path(), "heavy.yaml", |t| {
        t.replace("gravity: true", "gravity: [0.0, 0.0, -1.0e308]")
    });
    assert!(std::fs::read_to_string(&heavy)
        .unwrap()
        .contains("-1.0e308"));
    refused(
        &["check", &heavy],
        &["gravity[2]", "range this model is sound for"],
    );
    refused(
        &[
            "design-mount",
            "--stiffness",
            "1e308",
            "--youngs-modulus",
            "5e6",
            "--density",
            "1100",
            "--target-hz",
            "600",
        ],
        &["stiffness", "range of numbers"],
    );
    // One NaN sample in a bag: fft says where, instead of returning empty peaks.
    let bag = total_force_bag(dir.path(), "nan", Some(f64::NAN));
    refused(
        &["fft", bag.to_str().unwrap()],
        &["/mount/total_force", "message 12345", "NaN"],
    );
    // One finite sample of 1e308: the spectrum would overflow (fft used to exit 0 with no peaks).
    let bag = total_force_bag(dir.path(), "huge", Some(1e308));
    refused(
        &["fft", bag.to_str().unwrap()],
        &[
            "/mount/total_force",
            "message 12345",
            &format!("stamp {} ns", STAMP0 + 12_345 * 250_000),
            "overflows",
        ],
    );
}

const STAMP0: u64 = 1_700_000_000_000_000_000;

/// A 4 kHz bag of 20 000 `/mount/total_force` samples (a tone in force.z), sample 12 345 set to
/// `odd` if given.
fn total_force_bag(dir: &Path, name: &str, odd: Option<f64>) -> std::path::PathBuf {
    let bag = dir.join(name);
    let mut writer = BagWriter::create(&bag, false).unwrap();
    let total = writer.add_topic(TOTAL_FORCE).unwrap();
    let _ = writer.add_topic(MOUNT_FORCE).unwrap();
    for k in 0..20_000u64 {
        let mut w: Wrench = [0.0; 6];
        w[2] = (k as f64 * 0.3).sin();
        if k == 12_345 {
            w[2] = odd.unwrap_or(w[2]);
        }
        writer
            .write_wrench(total, STAMP0 + k * 250_000, "base", &w)
            .unwrap();
    }
    writer.finish().unwrap();
    bag
}

#[test]
fn what_used_to_pass_silently_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let bag = total_force_bag(dir.path(), "tone", None);
    let bag = bag.to_str().unwrap();
    // A band above the bag's Nyquist frequency (2 kHz) printed an empty analysis.
    refused(
        &["fft", bag, "--band", "1e6", "2e6"],
        &["--band 1000000 2000000", "Nyquist", "2000 Hz"],
    );
    refused(&["fft", bag, "--band", "100", "2001"], &["Nyquist"]);
    // Narrower than the spectrum's line spacing (4000 / 4096 Hz): no line in it.
    refused(
        &["fft", bag, "--band", "100.1", "100.2", "--nperseg", "4096"],
        &["holds no frequency", "--nperseg"],
    );
    // metadata.yaml that lists no file beside a recording: said, not read as an empty bag.
    let metadata = Path::new(bag).join("metadata.yaml");
    let text = std::fs::read_to_string(&metadata).unwrap();
    let mut emptied = Vec::new();
    let mut in_list = false;
    for line in text.lines() {
        if line.trim_start() == "relative_file_paths:" {
            emptied.push(line.replace("relative_file_paths:", "relative_file_paths: []"));
            in_list = true;
        } else if !(in_list && line.trim_start().starts_with("- ")) {
            in_list = false;
            emptied.push(line.to_string());
        }
    }
    let emptied = emptied.join("\n") + "\n";
    assert!(!emptied.contains("- tone_0.mcap"), "{emptied}");
    std::fs::write(&metadata, emptied).unwrap();
    refused(
        &["bag", "info", bag],
        &["lists no files", "tone_0.mcap", "mountsim bag recover"],
    );
    // A noise band of three frequencies is not a band.
    let noisy = b0_with(dir.path(), "noisy.yaml", |t| {
        let start = t.find("excitation:").unwrap();
        format!(
            "{}excitation:\n  - component: torque.x\n    signal: {{type: noise, band_hz: [10, 100, 1000], rms: 1, seed: 1}}\n",
            &t[..start]
        )
    });
    refused(&["check", &noisy], &["band_hz"]);
}

#[test]
fn fft_covers_the_whole_record() {
    // A 10 s a1 chirp (1–1000 Hz) recorded for 10 s: with 8192-sample segments the last full
    // segment of a plain 50 % overlap ends at 9.216 s, before the chirp reaches the 923 Hz mode.
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("a1");
    record("a1", "10", &bag);
    let bag = bag.to_str().unwrap();
    let out = mountsim(&["fft", bag, "--input", "force.z", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let peaks: Vec<f64> = json["peaks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["frequency_hz"].as_f64().unwrap())
        .collect();
    assert!(
        peaks.iter().any(|f| (f - 922.8).abs() < 5.0),
        "no 923 Hz peak in {peaks:?}"
    );
    assert!(peaks.iter().any(|f| (f - 533.1).abs() < 5.0), "{peaks:?}");
    assert!(json["warnings"].as_array().unwrap().is_empty());

    // A record shorter than the chirp is analysed, with a warning that says what is not excited.
    let short = dir.path().join("short");
    record("a1", "5", &short);
    let out = mountsim(&["fft", short.to_str().unwrap(), "--input", "force.z"]);
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("reaches only"), "{stderr}");
}

#[test]
fn a_run_outside_small_motion_says_so_and_its_bag_keeps_it() {
    // b0 without mount_3: two mounts leave a 0.6 Hz roll held only by the bushings' rotational
    // stiffness, and b0's 10 N·m chirp swings it far beyond small motion.
    let dir = tempfile::tempdir().unwrap();
    let two = b0_with(dir.path(), "two.yaml", |t| {
        let i = t.find("  - name: mount_3").unwrap();
        let j = t.find("excitation:").unwrap();
        format!("{}{}", &t[..i], &t[j..])
    });
    let bag = dir.path().join("two");
    let out = mountsim(&[
        "run",
        &two,
        "--offline",
        "--engine",
        "linear",
        "--duration",
        "4",
        "--record",
        bag.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("warning: drive_unit moved"), "{stderr}");
    assert!(stderr.contains("does not describe this run"), "{stderr}");
    let info = mountsim(&["bag", "info", bag.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&info.stdout).contains("largest motion: drive_unit"));
    assert!(String::from_utf8_lossy(&info.stderr).contains("warning: drive_unit moved"));

    // b0 itself stays within small motion: no warning.
    let out = mountsim(&[
        "run",
        "b0",
        "--offline",
        "--engine",
        "linear",
        "--duration",
        "2",
    ]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("largest motion: drive_unit"));
    assert!(!String::from_utf8_lossy(&out.stderr).contains("warning"));
}

#[test]
fn arguments_are_diagnosed_by_their_real_cause() {
    // A negative number is a value (then refused by range), not an unknown flag.
    refused(&["frf", "--from", "-5"], &["--from", "need 0 ≤ from ≤ to"]);
    // A path that does not exist is said to be missing, not parsed as inline YAML.
    refused(
        &["run", "--offline", "--excitation", "/missing.yaml"],
        &["--excitation /missing.yaml", "No such file"],
    );
    // DDS has no ports for a domain beyond 232.
    refused(&["run", "--domain-id", "300"], &["300 is not in 0..=232"]);
    refused(
        &["replay", "bags/b0_chirp_3s", "--domain-id", "233"],
        &["0..=232"],
    );
    // SCHED_FIFO has priorities 1-99: anything else used to be tried, fail, and run unprivileged.
    for priority in ["0", "100", "-1"] {
        refused(
            &["run", "--duration", "1", "--rt-priority", priority],
            &["--rt-priority", "1..=99"],
        );
    }
    // Durations and rates of every command are bounded before anything starts: a replay at
    // 1e-300 × speed panicked converting its first gap to a Duration, a loop-back controller of
    // 1e308 s likewise, and the bench ran whatever it was given. All are refused before DDS.
    for rate in ["1e-300", "0", "-1", "NaN", "1e9"] {
        refused(
            &["replay", "bags/b0_chirp_3s", "--rate", rate],
            &["playback rate", "0.001 to 1000"],
        );
    }
    refused(
        &["loopback", "--duration", "1e308"],
        &["--duration", "got 1e308"],
    );
    // --ahead counts the node's ticks, which `--rate` says the length of (it used to assume
    // 250 µs whatever the node's rate).
    for rate in ["3", "0", "NaN", "2e6"] {
        refused(
            &["loopback", "--ahead", "2", "--rate", rate],
            &["--rate", "whole-nanosecond period"],
        );
    }
    refused(
        &["floor", "--seconds", "1e308"],
        &["--seconds", "got 1e308"],
    );
    for seconds in ["-1", "1e308", "NaN"] {
        refused(
            &["bench", "--seconds", seconds],
            &["--seconds", "(0, 3600]"],
        );
    }
    refused(
        &["bench", "--realtime", "--realtime-seconds", "1e9"],
        &["--realtime-seconds"],
    );
    refused(&["bench", "--repeat", "0"], &["--repeat", "1..=1000"]);
    refused(
        &["run", "--offline", "--duration", "1e308"],
        &["a duration of 1e308 s", "limit"],
    );
}

/// An output option naming one of the command's own inputs is refused, whatever the path says
/// (`fft BAG --csv BAG/BAG_0.mcap` used to write the CSV over the recording).
#[test]
fn no_output_is_written_over_an_input() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    record("b0", "0.5", &bag);
    let config = dir.path().join("mine.yaml");
    std::fs::copy("launch_configs/b0.yaml", &config).unwrap();
    let link = dir.path().join("link.csv");
    std::os::unix::fs::symlink(bag.join("bag_0.mcap"), &link).unwrap();
    let before = |p: &Path| std::fs::read(p).unwrap();
    let (mcap, yaml, metadata) = (
        before(&bag.join("bag_0.mcap")),
        before(&config),
        before(&bag.join("metadata.yaml")),
    );
    // A plot must be named .png or .svg: a configuration named so, to reach the input guard.
    let svg_config = dir.path().join("mine.svg");
    std::fs::copy("launch_configs/b0.yaml", &svg_config).unwrap();
    let svg_yaml = before(&svg_config);
    let (b, c, s) = (
        bag.to_str().unwrap(),
        config.to_str().unwrap(),
        svg_config.to_str().unwrap(),
    );
    let inside = format!("{b}/../bag/bag_0.mcap");
    let metadata_path = format!("{b}/metadata.yaml");
    for (args, input) in [
        (
            vec!["fft", b, "--nperseg", "1024", "--csv", &inside],
            "bag_0.mcap",
        ),
        (
            vec![
                "fft",
                b,
                "--nperseg",
                "1024",
                "--csv",
                link.to_str().unwrap(),
            ],
            "bag_0.mcap",
        ),
        (vec!["frf", c, "--csv", c], "mine.yaml"),
        (vec!["frf", "b0", "--compare", s, "--plot", s], "mine.svg"),
        (
            vec![
                "sweep",
                c,
                "--vary",
                "mounts.mount_1.mass=0.5,1",
                "--csv",
                c,
            ],
            "mine.yaml",
        ),
    ] {
        refused(&args, &["an input of this command", input]);
    }
    refused(
        &["fft", b, "--nperseg", "1024", "--plot", &metadata_path],
        &["--plot", "metadata.yaml", "must be .png or .svg"],
    );
    assert!(
        before(&bag.join("bag_0.mcap")) == mcap,
        "the recording was written over"
    );
    assert!(before(&bag.join("metadata.yaml")) == metadata);
    assert!(before(&config) == yaml);
    assert!(before(&svg_config) == svg_yaml);
}

/// A stamp that builtin_interfaces/Time cannot hold is refused by the bag writer, naming the bag,
/// and what was written before stays a valid bag.
#[test]
fn a_stamp_past_2038_is_refused_and_the_bag_stays_valid() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("late");
    let mut writer = BagWriter::create(&bag, false).unwrap();
    let total = writer.add_topic(TOTAL_FORCE).unwrap();
    writer.write_wrench(total, 5, "base", &[1.0; 6]).unwrap();
    let last = mountsim::msg::Time::MAX.to_ns();
    writer.write_wrench(total, last, "base", &[1.0; 6]).unwrap();
    let error = writer
        .write_wrench(total, last + 1, "base", &[1.0; 6])
        .unwrap_err();
    let text = error.to_string();
    assert!(
        text.contains("late") && text.contains("builtin_interfaces/Time"),
        "{text}"
    );
    assert!(
        std::error::Error::source(&error).is_some(),
        "the cause is kept"
    );
    assert_eq!(writer.finish().unwrap().message_count, 2);
}
