//! `mountsim bench`: engine speed per launch config on one core, the cost of recording, and memory
//! over run length. Figures, not pass/fail: the machines are shared and noisy, so each figure is the
//! best of a few repetitions.

use std::path::Path;
use std::process::Command;

use anyhow::Context;
use std::sync::atomic::AtomicBool;

use super::measure::{peak_rss, timer_floor, watch, PrivateNetwork, Watched};
use mountsim::config::Config;
use mountsim::engine::EngineKind;
use mountsim::run::OfflineRun;

#[derive(Debug, clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct BenchArgs {
    /// Launch configs to time (files or built-in names).
    #[arg(long, value_delimiter = ',', default_value = "a0,a1,b0,b0h,c1")]
    configs: Vec<String>,
    /// Simulated seconds per timed run.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Repetitions per figure (the best is reported).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=1000))]
    repeat: u32,
    /// Skip the 10-minute memory runs.
    #[arg(long)]
    quick: bool,
    /// Instead: run the default model live (publishing and recording) and report tick lateness,
    /// CPU per thread, message rate and memory over the run.
    #[arg(long)]
    realtime: bool,
    /// Length of the --realtime run, s.
    #[arg(long, default_value_t = 60.0)]
    realtime_seconds: f64,
    /// Length of the --realtime closed-loop run (with a loop-back controller), s.
    #[arg(long, default_value_t = 20.0)]
    loop_seconds: f64,
    /// Simulated length of the --realtime lock-step run (with a loop-back controller), s.
    #[arg(long, default_value_t = 5.0)]
    lockstep_seconds: f64,
}

/// Who closes the loop in a live bench run.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Loop {
    Open,
    /// `mountsim loopback` on mount_1, the node on the wall clock.
    Loopback,
    /// `mountsim loopback` on mount_1, the node in lock-step with it at this delay.
    Lockstep(u32),
}

/// What one live run printed and how it looked from outside.
struct LiveMeasurement {
    report: mountsim::ros::LiveReport,
    watched: Watched,
}

/// Runs `mountsim run` for `seconds` with recording (and, closing the loop, a loop-back
/// controller on mount_1 beside it), measuring the node's threads from /proc. As root in a
/// private network namespace (loopback only), so the benchmark's DDS traffic stays on this machine.
fn live_run(seconds: f64, closed: Loop) -> anyhow::Result<LiveMeasurement> {
    let scratch = tempfile::tempdir()?;
    let bag = scratch.path().join("live");
    let exe = std::env::current_exe()?;
    let exe = exe.to_str().unwrap_or("mountsim");
    // A lock-step run's wall time is whatever the loop takes: give the controller plenty.
    let (ahead, lockstep, controller_s) = match closed {
        Loop::Open | Loop::Loopback => (0, String::new(), seconds + 5.0),
        Loop::Lockstep(d) => (
            d,
            format!(" --lockstep --lockstep-actuator mount_1 --lockstep-delay {d}"),
            seconds * 100.0 + 30.0,
        ),
    };
    let controller = if closed == Loop::Open {
        String::new()
    } else {
        format!(
            "'{exe}' loopback --mount mount_1 --ahead {ahead} --duration {controller_s} >/dev/null 2>&1 & "
        )
    };
    // `sh -c … exec` runs the node in place: the watched pid is the node's own.
    let script = format!(
        "{controller}exec '{exe}' run --duration {seconds} --record '{}' --json{lockstep}",
        bag.display()
    );
    let network = PrivateNetwork::create("bench");
    let mut command = match &network {
        Some(network) => network.command("sh"),
        None => Command::new("sh"),
    };
    command.args(["-c", &script]);
    println!(
        "\nlive run of the default model for {seconds} s with publishing and recording{}{}",
        match closed {
            Loop::Open => String::new(),
            Loop::Loopback => " and a loop-back controller on mount_1".to_string(),
            Loop::Lockstep(d) =>
                format!(" in lock-step (delay {d} tick) with a loop-back controller on mount_1"),
        },
        if network.is_some() {
            " (in a private network namespace)"
        } else {
            ""
        }
    );
    let watched = watch(command, std::time::Duration::from_millis(500))?;
    anyhow::ensure!(
        watched.status.success(),
        "the live run failed ({}): {}",
        watched.status,
        watched.stderr.trim()
    );
    let report = serde_json::from_str(&watched.stdout)
        .with_context(|| format!("the live run printed no report: {}", watched.stdout))?;
    Ok(LiveMeasurement { report, watched })
}

impl LiveMeasurement {
    fn print_timing(&self) {
        let r = &self.report;
        let ticks = r.ticks as f64;
        println!(
            "ticks: {ticks:.0} in {:.3} s ({:.2} Hz; deadlines are absolute, stamps start + k·250 µs: no drift)",
            r.wall_s,
            ticks / r.wall_s,
        );
        println!(
            "tick wake-up lateness: p50 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs; {:.3} % within 250 µs",
            r.lateness_p50_us,
            r.lateness_p99_us,
            r.lateness_p999_us,
            r.lateness_max_us,
            100.0 * (1.0 - r.overruns as f64 / ticks.max(1.0)),
        );
        println!(
            "deadline → messages handed to DDS: p50 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs; \
             {:.3} % of ticks published within 250 µs (target ≥ 99.9 %)",
            r.publish_p50_us,
            r.publish_p99_us,
            r.publish_p999_us,
            r.publish_max_us,
            100.0 * (1.0 - r.published_late as f64 / ticks.max(1.0)),
        );
        println!(
            "messages/s: {:.0}; dropped samples {}; recorded {} messages{}",
            r.published as f64 / r.wall_s,
            r.dropped,
            r.recorded.unwrap_or(0),
            r.recording_error
                .as_ref()
                .map(|e| format!(" (recording failed: {e})"))
                .unwrap_or_default()
        );
    }

    fn print_resources(&self) {
        println!("CPU per thread of the node (% of one core; threads of one name summed):");
        for (name, seconds) in &self.watched.cpu_s {
            if seconds / self.watched.wall_s > 0.001 {
                println!(
                    "  {name:<16} {:>6.1} %",
                    100.0 * seconds / self.watched.wall_s
                );
            }
        }
        let share = |names: &[&str]| -> f64 {
            self.watched
                .cpu_s
                .iter()
                .filter(|(n, _)| names.iter().any(|p| n.starts_with(p)))
                .map(|(_, s)| s)
                .sum::<f64>()
                / self.watched.wall_s
        };
        println!(
            "  {:<16} {:>6.1} %  (publishing + recording: publisher, recorder, RustDDS; target < 30 %)",
            "off the tick",
            100.0 * share(&["publisher", "recorder", "RustDDS"])
        );
        println!(
            "  {:<16} {:>6.1} %",
            "all",
            100.0 * self.watched.cpu_s.values().sum::<f64>() / self.watched.wall_s
        );
        if let Some((a, b)) = self.watched.rss_mib {
            println!("resident memory: {a:.1} MiB after 5 s, {b:.1} MiB at the end (target < 100 MiB, flat)");
        }
    }
}

/// `bench --realtime`: the machine's floor, the node as the issue specifies it (publishing and
/// recording), then the closed loop through a loop-back controller.
fn realtime(args: &BenchArgs) -> anyhow::Result<()> {
    let floor_s = 10.0;
    let floor = timer_floor(floor_s, std::time::Duration::from_micros(250), None, None);
    println!(
        "machine floor ({floor_s} s, a thread that only sleeps to 250 µs deadlines): {:.3} % of wake-ups more \
         than 250 µs late; p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs",
        100.0 * floor.overrun_share,
        floor.p99_us,
        floor.p999_us,
        floor.max_us
    );
    let plain = live_run(args.realtime_seconds, Loop::Open)?;
    plain.print_timing();
    plain.print_resources();
    let looped = live_run(args.loop_seconds, Loop::Loopback)?;
    looped.print_timing();
    let r = &looped.report;
    println!(
        "closed loop (force sample stamp → tick applying the answer), {} commands: p50 {:.0}, p99 {:.0}, \
         max {:.0} ticks (target p99 ≤ 2)",
        r.loop_latency_samples,
        r.loop_latency_p50_ticks,
        r.loop_latency_p99_ticks,
        r.loop_latency_max_ticks
    );
    looped.print_resources();
    let lockstep = live_run(args.lockstep_seconds, Loop::Lockstep(1))?;
    let r = &lockstep.report;
    let rate = r.ticks as f64 / r.wall_s;
    println!(
        "lock-step with the loop-back controller (mountsim loopback over RustDDS): {} ticks in {:.2} s, \
         {rate:.0} ticks per second ({:.2}× real time); closed loop p50 {:.0}, max {:.0} ticks over {} \
         commands (exactly the delay), {} late",
        r.ticks,
        r.wall_s,
        rate / 4000.0,
        r.loop_latency_p50_ticks,
        r.loop_latency_max_ticks,
        r.loop_latency_samples,
        r.lockstep_late,
    );
    Ok(())
}

/// Pins this thread (and threads it starts) to CPU 0, or with `false` lets it run on every CPU.
fn pin_to_one_core(pin: bool) -> bool {
    // SAFETY: a zeroed cpu_set_t is valid; we set bits and pass its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        let cpus = if pin { 1 } else { libc::CPU_SETSIZE as usize };
        for cpu in 0..cpus {
            libc::CPU_SET(cpu, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    }
}

/// CPU time (user + system) of this process so far, s.
fn cpu_time() -> f64 {
    // SAFETY: getrusage fills the struct we pass.
    unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_SELF, &mut usage);
        let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
        t(usage.ru_utime) + t(usage.ru_stime)
    }
}

/// Best wall time and the CPU time of that run (s) over `repeat` runs.
fn best_time(
    config: &Config,
    engine: EngineKind,
    seconds: f64,
    record: Option<&Path>,
    repeat: u32,
) -> anyhow::Result<(f64, f64)> {
    let mut best = (f64::INFINITY, 0.0);
    for _ in 0..repeat.max(1) {
        let cpu = cpu_time();
        let run = OfflineRun {
            config,
            engine,
            substeps: Some(config.simulation.substeps),
            duration_s: seconds,
            record,
            overwrite: true,
        };
        let report = run.run(&AtomicBool::new(false), |_, _| {})?;
        let wall = report.wall.as_secs_f64();
        if wall < best.0 {
            best = (wall, cpu_time() - cpu);
        }
    }
    Ok(best)
}

/// What the linear engine's motion costs, stepping alone on `config` for `seconds` (inputs
/// computed beforehand, the excitation repeated as a live node repeats it).
struct MotionCost {
    /// Real-time factors, best of the repeats: coordinates read every tick, read when a bound
    /// does not rule out a new largest motion (the default), never read.
    every_tick: f64,
    bounded: f64,
    without: f64,
    /// Share of ticks whose coordinates the default read.
    read_share: f64,
}

fn linear_motion_cost(config: &Config, seconds: f64, repeat: u32) -> anyhow::Result<MotionCost> {
    use mountsim::engine::linear::LinearEngine;
    use mountsim::engine::{Engine, Sample};
    let rate = config.simulation.rate_hz;
    // The configured excitation repeated as a live node repeats it, so that a short sweep is
    // not followed by a long silence, where the motion is cheap.
    let mut excitation = mountsim::excitation::Excitation::new(&config.excitation, rate);
    let period = mountsim::rig::excitation_period(config, rate).unwrap_or(u64::MAX);
    let inputs: Vec<_> = (0..(seconds * rate) as u64)
        .map(|k| excitation.sample(k % period))
        .collect();
    let linear = mountsim::linear::LinearModel::new(config);
    let mut best = [f64::INFINITY; 3];
    let mut read_share = 0.0;
    for _ in 0..repeat.max(1) {
        for (variant, slot) in best.iter_mut().enumerate() {
            let engine = LinearEngine::new(&linear, rate)?;
            let mut engine = match variant {
                0 => engine.reading_motion_every_tick(),
                1 => engine,
                _ => engine.without_motion(),
            };
            let mut sample = Sample::new(engine.mounts());
            let started = std::time::Instant::now();
            for u in &inputs {
                engine.step(u, &mut sample)?;
            }
            *slot = slot.min(started.elapsed().as_secs_f64());
            if variant == 1 {
                read_share = engine.motion_reads() as f64 / inputs.len().max(1) as f64;
            }
        }
    }
    Ok(MotionCost {
        every_tick: seconds / best[0],
        bounded: seconds / best[1],
        without: seconds / best[2],
        read_share,
    })
}

/// The best (wall, CPU) of runs without recording on both engines: `args.seconds` on rapier,
/// `linear_seconds` on the linear engine.
fn plain_times(
    config: &Config,
    args: &BenchArgs,
    linear_seconds: f64,
) -> anyhow::Result<((f64, f64), (f64, f64))> {
    Ok((
        best_time(config, EngineKind::Rapier, args.seconds, None, args.repeat)?,
        best_time(
            config,
            EngineKind::Linear,
            linear_seconds,
            None,
            args.repeat,
        )?,
    ))
}

/// The worst mount-mode error of `engine` on `config` (its configured substeps).
fn mode_error(config: &Config, engine: EngineKind) -> anyhow::Result<f64> {
    if engine == EngineKind::Rapier && config.has_rubber() {
        // Its state reads the branches as of the last substep's start, a substep behind the pose:
        // a one-step map identified from it would not be the engine's.
        return Ok(f64::NAN);
    }
    let mut built = mountsim::engine::build(engine, config, Some(config.simulation.substeps))?;
    let linear = mountsim::linear::LinearModel::new(config);
    Ok(mountsim::engine::identify::mode_error(built.as_mut(), &linear)?.mounts)
}

/// Peak resident memory (MiB) of a separate `mountsim` process with these arguments, as the
/// kernel accounted it.
fn child_peak_rss(args: &[&str]) -> anyhow::Result<f64> {
    let mut command = Command::new(std::env::current_exe()?);
    command.args(args);
    let (status, stderr, mib) = peak_rss(command)?;
    anyhow::ensure!(status.success(), "mountsim {args:?}: {}", stderr.trim());
    Ok(mib)
}

/// The longest run any bench figure takes, s.
const MAX_BENCH_SECONDS: f64 = 3600.0;

pub fn bench(args: &BenchArgs) -> anyhow::Result<()> {
    for (name, value) in [
        ("--seconds", args.seconds),
        ("--realtime-seconds", args.realtime_seconds),
        ("--loop-seconds", args.loop_seconds),
        ("--lockstep-seconds", args.lockstep_seconds),
    ] {
        anyhow::ensure!(
            value.is_finite() && value > 0.0 && value <= MAX_BENCH_SECONDS,
            "{name} must be a number of seconds in (0, {MAX_BENCH_SECONDS}], got {value:e}"
        );
    }
    if args.realtime {
        return realtime(args);
    }
    let pinned = pin_to_one_core(true);
    // A linear run is over in milliseconds: ten times longer, so one stall of this shared machine
    // does not decide the figure.
    let linear_seconds = 10.0 * args.seconds;
    println!(
        "engine speed: {} s simulated per run ({linear_seconds} s for the linear engine), best of {}, stepping {}",
        args.seconds,
        args.repeat,
        if pinned {
            "pinned to CPU 0"
        } else {
            "not pinned"
        }
    );
    println!(
        "{:<8} {:>9} {:>13} {:>14} {:>13} {:>14} {:>14} {:>22} {:>22}",
        "config",
        "substeps",
        "rapier (×RT)",
        "rapier modes",
        "linear (×RT)",
        "linear modes",
        "linear/rapier",
        "rapier rec. wall/CPU",
        "linear rec. wall/CPU"
    );
    let scratch = tempfile::tempdir()?;
    let mut forms = Vec::new();
    let mut rubber = Vec::new();
    for spec in &args.configs {
        let config = super::load(Some(spec))?;
        let linear_engine = mountsim::engine::linear::LinearEngine::new(
            &mountsim::linear::LinearModel::new(&config),
            config.simulation.rate_hz,
        )?;
        forms.push(format!("{} {}", config.name, linear_engine.form()));
        let bag = scratch.path().join("bench");
        let (rapier, linear) = plain_times(&config, args, linear_seconds)?;
        if config.has_rubber() {
            let (viscous_rapier, viscous_linear) =
                plain_times(&config.viscous(), args, linear_seconds)?;
            rubber.push(format!(
                "{}: rapier at {:.0}% of the viscous speed ({:.1} against {:.1} ×RT), linear at \
                 {:.0}% ({:.0} against {:.0} ×RT)",
                config.name,
                100.0 * viscous_rapier.0 / rapier.0,
                args.seconds / rapier.0,
                args.seconds / viscous_rapier.0,
                100.0 * viscous_linear.0 / linear.0,
                linear_seconds / linear.0,
                linear_seconds / viscous_linear.0,
            ));
        }
        // The recorder thread gets the other core, as in a real run.
        pin_to_one_core(false);
        let rapier_rec = best_time(
            &config,
            EngineKind::Rapier,
            args.seconds,
            Some(&bag),
            args.repeat,
        )?;
        let linear_rec = best_time(
            &config,
            EngineKind::Linear,
            args.seconds,
            Some(&bag),
            args.repeat,
        )?;
        pin_to_one_core(true);
        let (rapier_modes, linear_modes) = (
            mode_error(&config, EngineKind::Rapier)?,
            mode_error(&config, EngineKind::Linear)?,
        );

        let cost = |with: (f64, f64), without: (f64, f64)| {
            format!(
                "{:+.1}% / {:+.1}%",
                100.0 * (with.0 - without.0) / without.0,
                100.0 * (with.1 - without.1) / without.1
            )
        };
        println!(
            "{:<8} {:>9} {:>13.1} {:>14} {:>13.0} {:>13.1e}% {:>14.1} {:>22} {:>22}",
            config.name,
            config.simulation.substeps,
            args.seconds / rapier.0,
            if rapier_modes.is_nan() {
                "n/a".to_string()
            } else {
                format!("{:.3}%", 100.0 * rapier_modes)
            },
            linear_seconds / linear.0,
            100.0 * linear_modes,
            (rapier.0 / args.seconds) / (linear.0 / linear_seconds),
            cost(rapier_rec, rapier),
            // The plain linear run was longer: compare per simulated second.
            cost(
                linear_rec,
                (
                    linear.0 * args.seconds / linear_seconds,
                    linear.1 * args.seconds / linear_seconds
                )
            ),
        );
    }
    println!(
        "(modes: the worst mount-mode frequency error of the engine's own one-step map, identified by \
         finite differences, against the exact model (n/a: rapier with rubber, whose branch \
         states in its state vector are a substep behind its pose); rec.: extra wall time / extra CPU time of \
         recording every tick as a bag, the writer on its own thread, relative to the same run without)"
    );
    println!("linear engine's form per config: {}", forms.join("; "));
    if !rubber.is_empty() {
        println!(
            "rubber against the same layout with viscous bushings of the same storage and loss at \
             the middle of each band (the Maxwell branches are the difference):\n  {}",
            rubber.join("\n  ")
        );
    }
    println!(
        "\nlinear engine stepping alone ({linear_seconds} s, the excitation repeated as live, best of {}): \
         the exact largest motion with the coordinates read only where a bound on the modal \
         amplitudes does not rule out a new largest motion (the default), read every tick (the \
         same motion), and without the motion:",
        args.repeat
    );
    println!(
        "{:<8} {:>14} {:>10} {:>16} {:>16} {:>18} {:>20}",
        "config",
        "default (×RT)",
        "read on",
        "every tick (×RT)",
        "no motion (×RT)",
        "offline run (×RT)",
        "µs/tick run/engine"
    );
    for spec in &args.configs {
        let config = super::load(Some(spec))?;
        let cost = linear_motion_cost(&config, linear_seconds, args.repeat)?;
        // The same engine in an offline run without recording: the rig (excitation, inputs,
        // actuators, load cells) and the runtime's loop around it.
        let (run, _) = best_time(
            &config,
            EngineKind::Linear,
            linear_seconds,
            None,
            args.repeat,
        )?;
        let us_per_tick = |factor: f64| 1e6 / (factor * config.simulation.rate_hz);
        let run_factor = linear_seconds / run;
        println!(
            "{:<8} {:>14.0} {:>9.1}% {:>16.0} {:>16.0} {:>18.0} {:>9.3}/{:.3} {:+.0}%",
            config.name,
            cost.bounded,
            100.0 * cost.read_share,
            cost.every_tick,
            cost.without,
            run_factor,
            us_per_tick(run_factor),
            us_per_tick(cost.bounded),
            100.0 * (cost.bounded / run_factor - 1.0),
        );
    }

    let base = super::load(Some("b0"))?;
    println!(
        "\ncost against the number of mounts (b0's unit and mount on a ring of N, {} s per run, best of {}):",
        args.seconds, args.repeat
    );
    println!(
        "{:>7} {:>13} {:>14} {:>13} {:>14} {:>16}",
        "mounts",
        "rapier (×RT)",
        "rapier modes",
        "linear (×RT)",
        "µs/tick rapier",
        "µs/tick linear"
    );
    for count in [2, 3, 4, 6, 8] {
        let config = mountsim::design::ring_layout(&base, count);
        let (rapier, linear) = plain_times(&config, args, linear_seconds)?;
        let ticks = args.seconds * config.simulation.rate_hz;
        let linear_ticks = linear_seconds * config.simulation.rate_hz;
        println!(
            "{count:>7} {:>13.1} {:>13.3}% {:>13.0} {:>14.2} {:>16.3}",
            args.seconds / rapier.0,
            100.0 * mode_error(&config, EngineKind::Rapier)?,
            linear_seconds / linear.0,
            1e6 * rapier.0 / ticks,
            1e6 * linear.0 / linear_ticks,
        );
    }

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
