//! `mountsim bench`: engine speed per launch config on one core, the cost of recording, and memory
//! over run length. Figures, not pass/fail: the machines are shared and noisy, so each figure is the
//! best of a few repetitions.

mod report;

use std::path::Path;
use std::process::Command;
use std::sync::atomic::AtomicBool;

use anyhow::Context;

use super::measure::{peak_rss, timer_floor, watch, PrivateNetwork};
use mountsim::config::Config;
use mountsim::engine::EngineKind;
use mountsim::run::OfflineRun;
pub use report::{
    ConfigRow, EngineBench, ExtraTime, LinearAloneRow, LiveRun, MemoryRow, MountCountRow,
    RealtimeBench, RunupTiming, ViscousSpeed,
};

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
    /// Length of the recorded run-up whose analysis is timed, s.
    #[arg(long, default_value_t = 60.0)]
    runup_seconds: f64,
    /// Print the figures as JSON (the report's own fields) instead of text.
    #[arg(long)]
    json: bool,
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

/// Runs `mountsim run` for `seconds` with recording (and, closing the loop, a loop-back
/// controller on mount_1 beside it), measuring the node's threads from /proc. As root in a
/// private network namespace (loopback only), so the benchmark's DDS traffic stays on this machine.
fn live_run(seconds: f64, closed: Loop) -> anyhow::Result<LiveRun> {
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
    eprintln!(
        "live run for {seconds} s ({closed:?}){}",
        if network.is_some() {
            ", in a private network namespace"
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
    Ok(LiveRun {
        seconds,
        private_network: network.is_some(),
        report,
        wall_s: watched.wall_s,
        cpu_s: watched.cpu_s,
        rss_mib: watched.rss_mib,
    })
}

/// `bench --realtime`: the machine's floor, the node as the issue specifies it (publishing and
/// recording), then the closed loop through a loop-back controller, on the wall clock and in
/// lock-step.
fn realtime(args: &BenchArgs) -> anyhow::Result<RealtimeBench> {
    eprintln!("the machine's timer floor for 10 s");
    Ok(RealtimeBench {
        floor: timer_floor(10.0, std::time::Duration::from_micros(250), None, None),
        open: live_run(args.realtime_seconds, Loop::Open)?,
        loopback: live_run(args.loop_seconds, Loop::Loopback)?,
        lockstep: live_run(args.lockstep_seconds, Loop::Lockstep(1))?,
    })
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

/// The linear engine stepping alone on `config` for `seconds` (inputs computed beforehand, the
/// excitation repeated as a live node repeats it), three ways, and then inside an offline run.
fn linear_alone(config: &Config, seconds: f64, repeat: u32) -> anyhow::Result<LinearAloneRow> {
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
    // Wall time, best of the repeats: coordinates read when a bound does not rule out a new
    // largest motion (the default), read every tick, never read.
    let mut best = [f64::INFINITY; 3];
    let mut read_share = 0.0;
    for _ in 0..repeat.max(1) {
        for (variant, slot) in best.iter_mut().enumerate() {
            let engine = LinearEngine::new(&linear, rate)?;
            let mut engine = match variant {
                0 => engine,
                1 => engine.reading_motion_every_tick(),
                _ => engine.without_motion(),
            };
            let mut sample = Sample::new(engine.mounts());
            let started = std::time::Instant::now();
            for u in &inputs {
                engine.step(u, &mut sample)?;
            }
            *slot = slot.min(started.elapsed().as_secs_f64());
            if variant == 0 {
                read_share = engine.motion_reads() as f64 / inputs.len().max(1) as f64;
            }
        }
    }
    let (run, _) = best_time(config, EngineKind::Linear, seconds, None, repeat)?;
    Ok(LinearAloneRow {
        config: config.name.clone(),
        default_rt: seconds / best[0],
        read_share,
        every_tick_rt: seconds / best[1],
        without_motion_rt: seconds / best[2],
        offline_run_rt: seconds / run,
        rate_hz: rate,
    })
}

/// The best (wall, CPU) of runs without recording on both engines: `seconds` on rapier,
/// `linear_seconds` on the linear engine.
fn plain_times(
    config: &Config,
    seconds: f64,
    linear_seconds: f64,
    repeat: u32,
) -> anyhow::Result<((f64, f64), (f64, f64))> {
    Ok((
        best_time(config, EngineKind::Rapier, seconds, None, repeat)?,
        best_time(config, EngineKind::Linear, linear_seconds, None, repeat)?,
    ))
}

/// The worst mount-mode error of `engine` on `config` (its configured substeps), as a fraction;
/// `None` for rapier with rubber: its state reads the branches as of the last substep's start, a
/// substep behind the pose, so a one-step map identified from it would not be the engine's.
fn mode_error(config: &Config, engine: EngineKind) -> anyhow::Result<Option<f64>> {
    if engine == EngineKind::Rapier && config.has_rubber() {
        return Ok(None);
    }
    let mut built = mountsim::engine::build(engine, config, Some(config.simulation.substeps))?;
    let linear = mountsim::linear::LinearModel::new(config);
    Ok(Some(
        mountsim::engine::identify::mode_error(built.as_mut(), &linear)?.mounts,
    ))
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
        ("--runup-seconds", args.runup_seconds),
    ] {
        anyhow::ensure!(
            value.is_finite() && value > 0.0 && value <= MAX_BENCH_SECONDS,
            "{name} must be a number of seconds in (0, {MAX_BENCH_SECONDS}], got {value:e}"
        );
    }
    let text = if args.realtime {
        let report = realtime(args)?;
        if args.json {
            serde_json::to_string_pretty(&report)?
        } else {
            report.to_string()
        }
    } else {
        let report = engines(args)?;
        if args.json {
            serde_json::to_string_pretty(&report)?
        } else {
            report.to_string()
        }
    };
    println!("{}", text.trim_end());
    Ok(())
}

/// `bench` without `--realtime`: every figure of [`EngineBench`], stepping pinned to CPU 0
/// (the recorder gets the other core, as in a real run).
fn engines(args: &BenchArgs) -> anyhow::Result<EngineBench> {
    let pinned = pin_to_one_core(true);
    // A linear run is over in milliseconds: ten times longer, so one stall of this shared machine
    // does not decide the figure.
    let linear_seconds = 10.0 * args.seconds;
    let scratch = tempfile::tempdir()?;
    let mut configs = Vec::new();
    let mut linear = Vec::new();
    for spec in &args.configs {
        let config = super::load(Some(spec))?;
        eprintln!("timing {}", config.name);
        configs.push(config_row(
            &config,
            args,
            linear_seconds,
            &scratch.path().join("bench"),
        )?);
        linear.push(linear_alone(&config, linear_seconds, args.repeat)?);
    }
    let base = super::load(Some("b0"))?;
    let mut mount_counts = Vec::new();
    for mounts in [2, 3, 4, 6, 8] {
        eprintln!("timing {mounts} mounts on a ring");
        let config = mountsim::design::ring_layout(&base, mounts);
        let (rapier, linear) = plain_times(&config, args.seconds, linear_seconds, args.repeat)?;
        let rate = config.simulation.rate_hz;
        mount_counts.push(MountCountRow {
            mounts,
            rapier_rt: args.seconds / rapier.0,
            rapier_mode_error: mode_error(&config, EngineKind::Rapier)?,
            linear_rt: linear_seconds / linear.0,
            us_per_tick_rapier: 1e6 * rapier.0 / (args.seconds * rate),
            us_per_tick_linear: 1e6 * linear.0 / (linear_seconds * rate),
        });
    }
    eprintln!("timing the run-up analysis");
    let runup = runup_analysis(
        &scratch.path().join("runup"),
        args.runup_seconds,
        args.repeat,
    )?;
    let memory = if args.quick {
        Vec::new()
    } else {
        memory(scratch.path())?
    };
    Ok(EngineBench {
        seconds: args.seconds,
        linear_seconds,
        repeat: args.repeat,
        pinned,
        configs,
        linear_alone: linear,
        mount_counts,
        memory,
        runup,
    })
}

/// Records a `seconds` run-up of b0 (linear engine) into `bag`, then times what `waterfall` does
/// with it: reading the signal, and the waterfall with three order cuts against the exact model.
fn runup_analysis(bag: &Path, seconds: f64, repeat: u32) -> anyhow::Result<RunupTiming> {
    use mountsim::report::runup::RunupReport;
    use mountsim::spectrum::from_bag::Signal;
    use mountsim::spectrum::runup::read_runup;
    let mut config = super::load(Some("b0"))?;
    config.excitation = vec![mountsim::config::Excitation {
        component: "torque.x".parse()?,
        signal: mountsim::config::Signal::MotorRunup {
            speed_rpm: [1500.0, 6000.0],
            duration_s: seconds,
            orders: [(6.0, 10.0), (12.0, 5.0), (24.0, 2.0)]
                .iter()
                .map(|&(order, amplitude)| mountsim::config::Order { order, amplitude })
                .collect(),
        },
    }];
    OfflineRun {
        config: &config,
        engine: EngineKind::Linear,
        substeps: None,
        duration_s: seconds,
        record: Some(bag),
        overwrite: true,
    }
    .run(&AtomicBool::new(false), |_, _| {})?;
    let signal = Signal {
        topic: mountsim::msg::topic::TOTAL_FORCE.into(),
        frame_id: None,
        component: "force.z".parse()?,
    };
    let sensor: mountsim::sensor::Sensor = "total.force.z".parse()?;
    let (mut read_s, mut analyse_s) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..repeat.max(1) {
        let started = std::time::Instant::now();
        let recorded = read_runup(
            &mountsim::bag::Bag::open(bag)?,
            &signal,
            None,
            mountsim::bag::ReadMode::Strict,
        )?;
        read_s = read_s.min(started.elapsed().as_secs_f64());
        let started = std::time::Instant::now();
        let report = RunupReport::new(
            "bench",
            &recorded,
            &sensor,
            &signal,
            &[6.0, 12.0, 24.0],
            8.0,
            2.0,
        )?;
        analyse_s = analyse_s.min(started.elapsed().as_secs_f64());
        anyhow::ensure!(
            report.orders.len() == 3,
            "the run-up analysis lost an order"
        );
    }
    Ok(RunupTiming {
        seconds,
        read_s,
        analyse_s,
    })
}

/// One config on both engines: speed, accuracy, the linear engine's form, recording's cost into
/// `bag`, and with rubber the viscous counterpart's speed.
fn config_row(
    config: &Config,
    args: &BenchArgs,
    linear_seconds: f64,
    bag: &Path,
) -> anyhow::Result<ConfigRow> {
    let (seconds, repeat) = (args.seconds, args.repeat);
    let linear_form = mountsim::engine::linear::LinearEngine::new(
        &mountsim::linear::LinearModel::new(config),
        config.simulation.rate_hz,
    )?
    .form();
    let setup = setup_times(config, repeat)?;
    let (rapier, linear) = plain_times(config, seconds, linear_seconds, repeat)?;
    let viscous = match config.has_rubber() {
        true => {
            let (r, l) = plain_times(&config.viscous(), seconds, linear_seconds, repeat)?;
            Some(ViscousSpeed {
                rapier_rt: seconds / r.0,
                linear_rt: linear_seconds / l.0,
            })
        }
        false => None,
    };
    // The recorder thread gets the other core, as in a real run.
    pin_to_one_core(false);
    let rapier_rec = best_time(config, EngineKind::Rapier, seconds, Some(bag), repeat)?;
    let linear_rec = best_time(config, EngineKind::Linear, seconds, Some(bag), repeat)?;
    pin_to_one_core(true);
    let extra = |with: (f64, f64), without: (f64, f64)| ExtraTime {
        wall: (with.0 - without.0) / without.0,
        cpu: (with.1 - without.1) / without.1,
    };
    // The plain linear run was longer: compare per simulated second.
    let per_second = seconds / linear_seconds;
    Ok(ConfigRow {
        config: config.name.clone(),
        substeps: config.simulation.substeps,
        rapier_rt: seconds / rapier.0,
        linear_rt: linear_seconds / linear.0,
        rapier_mode_error: mode_error(config, EngineKind::Rapier)?,
        linear_mode_error: mode_error(config, EngineKind::Linear)?,
        linear_form,
        setup,
        rapier_recording: extra(rapier_rec, rapier),
        linear_recording: extra(linear_rec, (linear.0 * per_second, linear.1 * per_second)),
        viscous,
    })
}

/// The best of `repeat` set-ups of each engine from the configuration (what a run does before its
/// first tick), and of `modes`.
fn setup_times(config: &Config, repeat: u32) -> anyhow::Result<report::Setup> {
    let best = |work: &dyn Fn() -> anyhow::Result<()>| -> anyhow::Result<f64> {
        let mut best = f64::INFINITY;
        for _ in 0..repeat.max(1) {
            let started = std::time::Instant::now();
            work()?;
            best = best.min(started.elapsed().as_secs_f64());
        }
        Ok(best)
    };
    let substeps = Some(config.simulation.substeps);
    let rapier = || mountsim::engine::build(EngineKind::Rapier, config, substeps).map(|_| ());
    let linear = || mountsim::engine::build(EngineKind::Linear, config, substeps).map(|_| ());
    let modes = || mountsim::report::response::ModesReport::of(config).map(|_| ());
    Ok(report::Setup {
        rapier_s: best(&|| Ok(rapier()?))?,
        linear_s: best(&|| Ok(linear()?))?,
        modes_s: best(&|| Ok(modes()?))?,
    })
}

/// Peak resident memory of a 10 s and a 600 s recorded run (b0, linear engine) and of the fft of
/// each bag, in separate processes under `dir`.
fn memory(dir: &Path) -> anyhow::Result<Vec<MemoryRow>> {
    let mut rows = Vec::new();
    for seconds in [10.0, 600.0] {
        eprintln!("memory of a {seconds} s recorded run");
        let bag = dir.join(format!("mem_{seconds}"));
        let bag = bag
            .to_str()
            .context("the scratch directory's path is not UTF-8")?;
        let duration = seconds.to_string();
        let run = child_peak_rss(&[
            "run",
            "b0",
            "--offline",
            "--engine",
            "linear",
            "--duration",
            &duration,
            "--record",
            bag,
        ])?;
        let fft = child_peak_rss(&["fft", bag, "--input", "torque.x", "--output", "force.z"])?;
        rows.push(MemoryRow {
            seconds,
            run_and_record_mib: run,
            fft_of_its_bag_mib: fft,
        });
    }
    Ok(rows)
}
