//! Seeded, time-bounded fuzzing of the command line with mutated configurations, damaged bags and
//! absurd arguments. For every input: no panic, no abort, no hang; a refusal is a non-zero exit
//! with a message that says what is wrong; and no input file is ever modified.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::Rng;

const BIN: &str = env!("CARGO_BIN_EXE_mountsim");
/// Longer than any of these commands needs on a loaded 2-core machine; beyond it, a hang.
const LIMIT: Duration = Duration::from_secs(60);

/// Runs mountsim and checks the contract; returns its exit code.
fn check(args: &[String], inputs: &[&Path]) -> i32 {
    let before: Vec<Vec<u8>> = inputs.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let mut child = Command::new(BIN)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Read stderr while the child runs: a child that fills the pipe (64 KiB) would otherwise
    // block on it, and the loop below would call that a hang.
    let mut pipe = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        std::io::Read::read_to_string(&mut pipe, &mut text).map(|_| text)
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > LIMIT {
            child.kill().unwrap();
            panic!("hang: mountsim {args:?} ran for {LIMIT:?}");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let stderr = reader.join().unwrap().unwrap();
    let code = status
        .code()
        .unwrap_or_else(|| panic!("mountsim {args:?} was killed by a signal: {stderr}"));
    assert!(
        matches!(code, 0..=2),
        "mountsim {args:?} exited {code} (a panic is 101): {stderr}"
    );
    if code != 0 {
        assert!(
            stderr.contains("error:") && stderr.trim().len() > "error:".len() + 5,
            "mountsim {args:?} failed without saying why: {stderr:?}"
        );
        assert!(!stderr.contains("panicked"), "mountsim {args:?}: {stderr}");
    }
    for (path, bytes) in inputs.iter().zip(&before) {
        assert!(
            std::fs::read(path).unwrap() == *bytes,
            "mountsim {args:?} modified its input {}",
            path.display()
        );
    }
    code
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

const NASTY: &[&str] = &[
    "NaN",
    ".nan",
    ".inf",
    "-.inf",
    "1e308",
    "-1e308",
    "1e-300",
    "0",
    "-1",
    "0.0",
    "\"x\"",
    "null",
    "[]",
    "{}",
    "[1, 2]",
    "18446744073709551616",
    "~",
    "!!binary AAAA",
    "*anchor",
    "&a [*a]",
];

/// One mutation of a configuration's text.
fn mutate(text: &str, rng: &mut Rng) -> String {
    let lines: Vec<&str> = text.lines().collect();
    let mut lines: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    match rng.below(6) {
        // A value replaced by a nasty one.
        0 | 1 => {
            let candidates: Vec<usize> = (0..lines.len())
                .filter(|&i| lines[i].contains(": ") && !lines[i].trim_start().starts_with('#'))
                .collect();
            let i = candidates[rng.below(candidates.len())];
            let (key, _) = lines[i].split_once(": ").unwrap();
            lines[i] = format!("{key}: {}", rng.pick(NASTY));
        }
        // A number inside a flow list replaced.
        2 => {
            let i = rng.below(lines.len());
            if let Some(start) = lines[i].find(|c: char| c.is_ascii_digit()) {
                let end = lines[i][start..]
                    .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == 'e' || c == '-'))
                    .map_or(lines[i].len(), |e| start + e);
                lines[i].replace_range(start..end, rng.pick(NASTY));
            }
        }
        // A line dropped or doubled.
        3 => {
            let i = rng.below(lines.len());
            if rng.below(2) == 0 {
                lines.remove(i);
            } else {
                let l = lines[i].clone();
                lines.insert(i, l);
            }
        }
        // Truncated anywhere.
        4 => {
            let joined = lines.join("\n");
            let mut cut = rng.below(joined.len());
            while !joined.is_char_boundary(cut) {
                cut -= 1;
            }
            return joined[..cut].to_string();
        }
        // Indentation broken.
        _ => {
            let i = rng.below(lines.len());
            lines[i] = format!("{}{}", " ".repeat(rng.below(7)), lines[i].trim_start());
        }
    }
    lines.join("\n")
}

#[test]
fn mutated_configurations_are_refused_cleanly_or_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng(0xc0ff_ee00_1234_5678);
    let sources: Vec<String> = ["a0", "b0", "c1"]
        .iter()
        .map(|n| std::fs::read_to_string(format!("launch_configs/{n}.yaml")).unwrap())
        .collect();
    let (mut refused, mut accepted) = (0, 0);
    for case in 0..120 {
        let text = mutate(&sources[case % sources.len()], &mut rng);
        let path = dir.path().join(format!("case{case}.yaml"));
        std::fs::write(&path, &text).unwrap();
        let p = path.to_str().unwrap();
        let command = match rng.below(3) {
            0 => strings(&["check", p]),
            1 => strings(&["modes", p, "--json"]),
            _ => strings(&["frf", p, "--from", "10", "--to", "1000", "--step", "10"]),
        };
        match check(&command, &[&path]) {
            0 => accepted += 1,
            _ => refused += 1,
        }
    }
    assert!(
        refused > 30 && accepted > 10,
        "{refused} refused, {accepted} accepted"
    );
}

#[test]
fn damaged_bags_are_refused_cleanly_and_never_modified() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    let record = strings(&[
        "run",
        "a0",
        "--offline",
        "--engine",
        "linear",
        "--duration",
        "1",
        "--record",
        bag.to_str().unwrap(),
    ]);
    assert_eq!(check(&record, &[]), 0);
    let file = bag.join("bag_0.mcap");
    let pristine = std::fs::read(&file).unwrap();
    let mut rng = Rng(0x0bad_f00d_0000_0001);
    for case in 0..40 {
        let mut bytes = pristine.clone();
        match rng.below(3) {
            0 => {
                let at = rng.below(bytes.len());
                bytes[at] ^= 1 << rng.below(8);
            }
            1 => bytes.truncate(rng.below(bytes.len())),
            _ => {
                let at = rng.below(bytes.len());
                let n = (1 + rng.below(64)).min(bytes.len() - at);
                for b in &mut bytes[at..at + n] {
                    *b = rng.next_u64() as u8;
                }
            }
        }
        let case_dir = dir.path().join(format!("case{case}"));
        std::fs::create_dir(&case_dir).unwrap();
        std::fs::copy(bag.join("metadata.yaml"), case_dir.join("metadata.yaml")).unwrap();
        let damaged = case_dir.join("bag_0.mcap");
        std::fs::write(&damaged, &bytes).unwrap();
        // metadata.yaml lists bag_0.mcap by name, so the copy reads as the same bag.
        let metadata = case_dir.join("metadata.yaml");
        let d = case_dir.to_str().unwrap();
        let out = dir.path().join(format!("out{case}"));
        let inputs = [damaged.as_path(), metadata.as_path()];
        check(&strings(&["bag", "info", d]), &inputs);
        check(&strings(&["bag", "info", d, "--skip-damaged"]), &inputs);
        check(&strings(&["fft", d, "--input", "force.z"]), &inputs);
        check(
            &strings(&["bag", "recover", d, "--out", out.to_str().unwrap()]),
            &inputs,
        );
        if out.exists() {
            // Whatever recovery wrote reads back strictly.
            assert_eq!(
                check(&strings(&["bag", "info", out.to_str().unwrap()]), &[]),
                0
            );
        }
    }
}

#[test]
fn absurd_arguments_are_refused_cleanly() {
    let mut rng = Rng(0x5a5a_1234_dead_beef);
    let numbers = [
        "NaN",
        "inf",
        "-inf",
        "1e308",
        "-1e308",
        "0",
        "-5",
        "1e-9",
        "18446744073709551615",
        "x",
        "",
        "0x10",
        "1e-300",
    ];
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    let record = strings(&[
        "run",
        "b0",
        "--offline",
        "--engine",
        "linear",
        "--duration",
        "0.5",
        "--record",
        bag.to_str().unwrap(),
    ]);
    assert_eq!(check(&record, &[]), 0);
    let b = bag.to_str().unwrap().to_string();
    for _ in 0..120 {
        let v = rng.pick(&numbers).to_string();
        let w = rng.pick(&numbers).to_string();
        let args: Vec<String> = match rng.below(7) {
            0 => strings(&["frf", "b0", rng.pick(&["--from", "--to", "--step"]), &v]),
            1 => strings(&["fft", &b, rng.pick(&["--nperseg", "--band"]), &v, &w]),
            2 => strings(&[
                "design-mount",
                "--stiffness",
                &v,
                "--youngs-modulus",
                "5e6",
                "--density",
                &w,
                "--target-hz",
                "600",
            ]),
            3 => strings(&[
                "sweep",
                "b0",
                "--vary",
                &format!("mounts.mount_1.mass={v}..{w}:5"),
            ]),
            4 => strings(&[
                "run",
                "a0",
                "--offline",
                "--engine",
                "linear",
                rng.pick(&["--duration", "--rate"]),
                &v,
            ])
            .into_iter()
            // An accepted rate with the default 10 s is still a short run for a0's linear engine.
            .chain(if v == "1e-9" {
                strings(&["--duration", "0.01"])
            } else {
                vec![]
            })
            .collect(),
            5 => strings(&[
                "modes",
                rng.pick(&["a9", "/nonexistent", "/dev/null", "/", ""]),
            ]),
            _ => strings(&[
                "run",
                "--offline",
                "--excitation",
                rng.pick(&["[", "{}", "- x", "/dev/zero", "[{component: torque.x}]"]),
            ]),
        };
        // Runs that are accepted must stay short: only tiny durations or refused values are drawn.
        if args.first().is_some_and(|a| a == "run") && args.contains(&"--duration".to_string()) {
            let d: f64 = args[args.iter().position(|a| a == "--duration").unwrap() + 1]
                .parse()
                .unwrap_or(f64::NAN);
            if d.is_finite() && d > 1.0 && d <= 1e7 {
                continue;
            }
        }
        check(&args, &[]);
    }
}
