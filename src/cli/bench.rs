//! `mountsim bench`: engine speed per launch config on one core, the cost of recording, and memory
//! over run length. Figures, not pass/fail: the machines are shared and noisy, so each figure is the
//! best of a few repetitions.

use std::path::Path;
use std::process::Command;
use std::sync::atomic::AtomicBool;

use mountsim::config::Config;
use mountsim::engine::EngineKind;
use mountsim::run::OfflineRun;

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Launch configs to time (files or built-in names).
    #[arg(long, value_delimiter = ',', default_value = "a0,a1,b0,c1")]
    configs: Vec<String>,
    /// Simulated seconds per timed run.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Repetitions per figure (the best is reported).
    #[arg(long, default_value_t = 3)]
    repeat: u32,
    /// Skip the 10-minute memory runs.
    #[arg(long)]
    quick: bool,
}

/// Pins this thread to one CPU so "per core" means one core.
fn pin_to_one_core() -> bool {
    // SAFETY: a zeroed cpu_set_t is valid; we set one bit and pass its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(0, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    }
}

/// Best wall time (s) of `repeat` runs.
fn best_time(
    config: &Config,
    engine: EngineKind,
    seconds: f64,
    record: Option<&Path>,
    repeat: u32,
) -> anyhow::Result<f64> {
    let mut best = f64::INFINITY;
    for _ in 0..repeat.max(1) {
        let run = OfflineRun {
            config,
            engine,
            substeps: Some(config.simulation.substeps),
            duration_s: seconds,
            record,
            overwrite: true,
        };
        let report = run.run(&AtomicBool::new(false), |_, _| {})?;
        best = best.min(report.wall.as_secs_f64());
    }
    Ok(best)
}

/// Peak RSS (MiB) that a child `mountsim` reports for these arguments.
fn child_peak_rss(args: &[&str]) -> anyhow::Result<f64> {
    let exe = std::env::current_exe()?;
    let out = Command::new(exe).args(args).output()?;
    anyhow::ensure!(
        out.status.success(),
        "mountsim {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    text.lines()
        .find_map(|l| {
            l.strip_prefix("peak RSS ")
                .and_then(|r| r.split_whitespace().next())
                .and_then(|v| v.parse().ok())
        })
        .ok_or_else(|| anyhow::anyhow!("mountsim {args:?} reported no peak RSS"))
}

pub fn bench(args: &BenchArgs) -> anyhow::Result<()> {
    let pinned = pin_to_one_core();
    println!(
        "engine speed: {} s simulated per run, best of {}, {}",
        args.seconds,
        args.repeat,
        if pinned {
            "pinned to CPU 0"
        } else {
            "not pinned"
        }
    );
    println!(
        "{:<8} {:>9} {:>14} {:>14} {:>13} {:>16} {:>16}",
        "config",
        "substeps",
        "rapier (×RT)",
        "linear (×RT)",
        "linear/rapier",
        "rapier rec. cost",
        "linear rec. cost"
    );
    let scratch = tempfile::tempdir()?;
    for spec in &args.configs {
        let config = super::load(Some(spec))?;
        let bag = scratch.path().join("bench");
        let rapier = best_time(&config, EngineKind::Rapier, args.seconds, None, args.repeat)?;
        let rapier_rec = best_time(
            &config,
            EngineKind::Rapier,
            args.seconds,
            Some(&bag),
            args.repeat,
        )?;
        let linear = best_time(&config, EngineKind::Linear, args.seconds, None, args.repeat)?;
        let linear_rec = best_time(
            &config,
            EngineKind::Linear,
            args.seconds,
            Some(&bag),
            args.repeat,
        )?;
        println!(
            "{:<8} {:>9} {:>14.1} {:>14.0} {:>13.1} {:>15.1}% {:>15.1}%",
            config.name,
            config.simulation.substeps,
            args.seconds / rapier,
            args.seconds / linear,
            rapier / linear,
            100.0 * (rapier_rec - rapier) / rapier,
            100.0 * (linear_rec - linear) / linear,
        );
    }
    println!("(rec. cost: extra wall time of recording every tick as a bag, relative to the same run without)");

    if args.quick {
        return Ok(());
    }
    println!(
        "\nmemory over run length (peak RSS of a separate process, b0, linear engine, recording):"
    );
    let dir = scratch.path();
    for seconds in ["10", "600"] {
        let bag = dir.join(format!("mem_{seconds}"));
        let bag = bag.to_str().unwrap_or_default();
        let run = child_peak_rss(&[
            "run",
            "b0",
            "--offline",
            "--engine",
            "linear",
            "--duration",
            seconds,
            "--record",
            bag,
        ])?;
        let fft = child_peak_rss(&["fft", bag, "--input", "torque.x", "--output", "force.z"])?;
        println!(
            "  {seconds:>4} s run: run + record {run:>6.1} MiB, fft of its bag {fft:>6.1} MiB"
        );
    }
    Ok(())
}
