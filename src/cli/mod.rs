//! Command-line arguments and the commands they run.

mod analysis;
mod bench;
mod fft;
mod measure;
mod paper;
mod simulate;
mod sweep;
mod waterfall;

use clap::{Parser, Subcommand};

use mountsim::config::{builtin_names, Config, Input, DEFAULT_MODEL};
use mountsim::engine::EngineKind;
use mountsim::linear::{Damping, LinearModel};
use mountsim::sensor::Sensor;

/// Drive unit on massive rubber mounts: modes, frequency responses, mount design, time-domain runs
/// recorded as rosbag2 bags.
///
/// CONFIG is a YAML file or the name of a built-in model (a0, a1, b0, b1, b2, c0, c1); without it the
/// built-in default model (b0) is used.
#[derive(Debug, Parser)]
#[command(name = "mountsim", version, about, long_about = None)]
pub struct Args {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Undamped natural frequencies, each labelled by what moves most.
    Modes {
        config: Option<String>,
        /// Print `{"modes": [{"frequency_hz", "label", "participation"}, …]}`.
        #[arg(long)]
        json: bool,
    },
    /// Frequency response from an excitation on the drive unit to a transmitted-force sensor.
    Frf(FrfArgs),
    /// Mass ring and cylinder geometry that move a mount's resonance at unchanged stiffness.
    DesignMount(DesignArgs),
    /// Validate a configuration and summarise it: masses, static load per mount, rubber fits,
    /// modes, and warnings (a rubber fit that misses its target).
    Check {
        config: Option<String>,
        /// Print the summary as JSON (`model`, `static_loads`, `fits`, `modes`, `warnings`, …).
        #[arg(long)]
        json: bool,
    },
    /// A rubber bushing's target (hysteresis or measured table) against its fitted model:
    /// storage stiffness and loss factor per DOF over the band.
    Bushing {
        config: Option<String>,
        /// The mount's name.
        #[arg(long)]
        mount: String,
        /// Which of its bushings.
        #[arg(long, value_parser = ["base", "unit"])]
        bushing: String,
        /// Write `dof,frequency_hz,target_storage,target_loss_factor,fit_storage,fit_loss_factor`.
        #[arg(long)]
        csv: Option<std::path::PathBuf>,
        /// Plot storage and loss factor against log frequency, target solid and fit dashed, to
        /// .png or .svg.
        #[arg(long, value_parser = plot_path)]
        plot: Option<std::path::PathBuf>,
    },
    /// Simulate in time (`--offline`: as fast as possible) and record a rosbag2 bag.
    Run(simulate::RunArgs),
    /// Frequency response (Welch H1) or spectrum of a recorded bag, with peaks and anti-resonances.
    Fft(fft::FftArgs),
    /// A recorded run-up: waterfall against shaft speed with the orders and modes over it
    /// (Campbell), and order cuts beside the exact model's order response.
    Waterfall(waterfall::WaterfallArgs),
    /// Republish a bag's WrenchStamped topics over DDS with the recorded timing and stamps.
    Replay(simulate::ReplayArgs),
    /// Inspect or repair a recorded bag.
    #[command(subcommand)]
    Bag(simulate::BagCommand),
    /// Reproduce the paper from simulated runs: bags, FFTs, figures and a summary table.
    Paper(paper::PaperArgs),
    /// A design study over mount masses, stiffness or positions on the exact model, in parallel.
    Sweep(sweep::SweepArgs),
    /// Engine speed per launch config, recording cost and memory over run length (figures, not tests).
    Bench(bench::BenchArgs),
    /// A loop-back controller: answers each force sample of one mount with a zero actuator command
    /// carrying the sample's stamp, so the node measures its closed-loop latency (in /diagnostics
    /// and its final report).
    #[command(allow_negative_numbers = true)]
    Loopback {
        #[arg(long, default_value = "mount_1")]
        mount: String,
        /// Stamp each answer this many of the node's ticks after the sample it answers (for a
        /// lock-step node: its --lockstep-delay).
        #[arg(long, default_value_t = 0)]
        ahead: u64,
        /// The node's tick rate, Hz: what one tick of --ahead is. By default the loop-back asks
        /// the node (--node-name in --namespace) for its `rate_hz` parameter.
        #[arg(long)]
        rate: Option<f64>,
        /// The node whose rate_hz parameter gives the tick (its --node-name).
        #[arg(long, default_value = "mount_sim")]
        node_name: String,
        /// Seconds to run.
        #[arg(long, default_value_t = 60.0)]
        duration: f64,
        #[arg(long, env = "ROS_DOMAIN_ID", default_value_t = 0,
          value_parser = clap::value_parser!(u16).range(0..=232))]
        domain_id: u16,
        #[arg(long, default_value = "")]
        namespace: String,
    },
    /// How late this machine wakes a thread that only sleeps to absolute deadlines, on every CPU
    /// at once: the floor under any live run's lateness. Run it beside a node to tell the node's
    /// stalls from the machine's.
    #[command(allow_negative_numbers = true)]
    Floor {
        /// Seconds to measure (at most 600).
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Deadlines this far apart, µs: 250 as the node's tick; longer ones cost the machine less
        /// and still see every stall longer than the period.
        #[arg(long, default_value_t = 250,
          value_parser = clap::value_parser!(u32).range(10..=1_000_000))]
        period_us: u32,
        /// Sleep as SCHED_FIFO at this priority with memory locked, as the node's tick thread
        /// with `run --rt-priority` (root or CAP_SYS_NICE).
        #[arg(long, value_parser = clap::value_parser!(i32).range(1..=99))]
        rt_priority: Option<i32>,
        /// Print `{"cpus": [{"cpu", "realtime", "wake_ups", "p99_us", "max_us", …}, …]}`.
        #[arg(long)]
        json: bool,
    },
    /// List the built-in models.
    Models,
}

#[derive(Debug, clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct FrfArgs {
    config: Option<String>,
    /// Input: force|torque.x|y|z at the drive unit's centre of mass, or an actuator's,
    /// <mount>.actuator.force|torque.x|y|z (the secondary path of active control).
    #[arg(long, default_value = "torque.x")]
    input: Input,
    /// Sensor: `total` or a mount name, then force|torque, then x|y|z.
    #[arg(long, default_value = "total.force.z")]
    output: Sensor,
    /// First frequency, Hz.
    #[arg(long, default_value_t = 1.0)]
    from: f64,
    /// Last frequency, Hz.
    #[arg(long, default_value_t = 1000.0)]
    to: f64,
    /// Grid step, Hz.
    #[arg(long, default_value_t = 0.1)]
    step: f64,
    #[arg(long, value_enum, default_value_t = DampingArg::Structural)]
    damping: DampingArg,
    /// Write `frequency_hz,magnitude,phase_deg` to this file.
    #[arg(long)]
    csv: Option<std::path::PathBuf>,
    /// Plot the magnitude in dB to this .png or .svg file.
    #[arg(long, value_parser = plot_path)]
    plot: Option<std::path::PathBuf>,
    /// Overlay a second model (file or built-in name) and report where it isolates better.
    #[arg(long)]
    compare: Option<String>,
    /// Print the response, peaks and anti-resonances as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct DesignArgs {
    /// Stiffness of one element, kept unchanged, N/m.
    #[arg(long)]
    stiffness: f64,
    /// Young's modulus of the rubber, Pa.
    #[arg(long)]
    youngs_modulus: f64,
    /// Density of the rubber, kg/m³.
    #[arg(long)]
    density: f64,
    /// Inner over outer diameter.
    #[arg(long, default_value_t = 0.5)]
    alpha: f64,
    /// Desired mount resonance √(2k/m)/2π, Hz.
    #[arg(long)]
    target_hz: f64,
    #[arg(long)]
    json: bool,
}

/// `--engine`: which time-domain engine ([`EngineKind`], which the library keeps free of the
/// command line).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum EngineArg {
    /// Rigid bodies and joints stepped by rapier3d-f64.
    Rapier,
    /// The exact zero-order-hold discretisation of the linearised model.
    Linear,
}

impl From<EngineArg> for EngineKind {
    fn from(e: EngineArg) -> EngineKind {
        match e {
            EngineArg::Rapier => EngineKind::Rapier,
            EngineArg::Linear => EngineKind::Linear,
        }
    }
}

/// `--damping`: how the frequency response loses energy ([`Damping`], which the library keeps free
/// of the command line).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum DampingArg {
    /// Per-element loss factor: k̃ = k(1 + iη) (the paper's Model A).
    Structural,
    /// Per-element viscous damping: k + iωc (what the time-domain engines step where a bushing
    /// is viscous).
    Viscous,
    /// The configuration's own model: viscous where a bushing is, each fitted dynamic stiffness
    /// where it has one.
    Model,
}

impl From<DampingArg> for Damping {
    fn from(d: DampingArg) -> Damping {
        match d {
            DampingArg::Structural => Damping::Structural,
            DampingArg::Viscous => Damping::Viscous,
            DampingArg::Model => Damping::Model,
        }
    }
}

/// `--plot`'s value: a `.png` or `.svg` name in a directory that exists, checked before any work.
/// The flags that get past what the library refused, where the library (which knows no flags)
/// could only name the remedy.
pub(crate) fn flag_hint(error: &anyhow::Error) -> Option<String> {
    use mountsim::engine::EngineError;
    use mountsim::ros::live::LiveError;
    use mountsim::ros::{LiveSetting, OptionsError};
    use mountsim::run::RunError;
    error.chain().find_map(|cause| {
        let engine = cause
            .downcast_ref::<EngineError>()
            .or_else(|| match cause.downcast_ref::<RunError>()? {
                RunError::Engine(e) => Some(e),
                _ => None,
            })
            .or_else(|| match cause.downcast_ref::<LiveError>()? {
                LiveError::Engine(e) => Some(e),
                _ => None,
            });
        if let Some(EngineError::TooStiff { needed, .. }) = engine {
            return Some(format!(
                "--substeps {needed} (or --substeps auto), or --engine linear"
            ));
        }
        let options = cause.downcast_ref::<OptionsError>().or_else(|| {
            match cause.downcast_ref::<LiveError>()? {
                LiveError::Options(e) => Some(e),
                _ => None,
            }
        })?;
        Some(
            match options.setting() {
                LiveSetting::StaleTimeout => "--stale-timeout",
                LiveSetting::InputLimit => "--input-limit",
                LiveSetting::ScheduleHorizon => "--schedule-horizon",
                LiveSetting::RealTimeFactor => "--real-time-factor",
                LiveSetting::SimTime => "--sim-time",
                LiveSetting::Duration => "--duration",
                LiveSetting::Priority => "--rt-priority",
                LiveSetting::ExcitationTopics => "--excitation-topic",
                LiveSetting::LockstepActuators => "--lockstep-actuator NAME",
                LiveSetting::LockstepDelay => "--lockstep-delay",
                LiveSetting::LockstepTimeout => "--lockstep-timeout",
            }
            .to_string(),
        )
    })
}

pub(crate) fn plot_path(value: &str) -> Result<std::path::PathBuf, String> {
    let path = std::path::PathBuf::from(value);
    mountsim::report::plot::check_path(&path).map_err(|e| e.to_string())?;
    Ok(path)
}

/// Writes `path` with `write`, buffered and flushed; every error names the file (a full disk
/// surfaces at a write or the flush, not at the create).
fn write_file(
    path: &std::path::Path,
    write: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
) -> anyhow::Result<()> {
    use anyhow::Context;
    use std::io::Write;
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut out = std::io::BufWriter::new(file);
    write(&mut out)
        .and_then(|()| out.flush())
        .with_context(|| format!("writing {}", path.display()))
}

/// Refuses any of `outputs` that is one of `inputs` (see [`mountsim::file::check_not_an_input`]).
fn check_outputs(
    outputs: &[&Option<std::path::PathBuf>],
    inputs: &[std::path::PathBuf],
) -> anyhow::Result<()> {
    for output in outputs.iter().copied().flatten() {
        mountsim::file::check_not_an_input(output, inputs)?;
    }
    Ok(())
}

fn load(spec: Option<&str>) -> anyhow::Result<Config> {
    Ok(LinearModel::resolve_config(spec.unwrap_or(DEFAULT_MODEL))?)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        None => analysis::check(&load(None)?, false),
        Some(Command::Check { config, json }) => analysis::check(&load(config.as_deref())?, json),
        Some(Command::Bushing {
            config,
            mount,
            bushing,
            csv,
            plot,
        }) => {
            let inputs: Vec<std::path::PathBuf> = config.iter().map(Into::into).collect();
            check_outputs(&[&csv, &plot], &inputs)?;
            analysis::bushing(
                &load(config.as_deref())?,
                &mount,
                &bushing,
                csv.as_deref(),
                plot.as_deref(),
            )
        }
        Some(Command::Modes { config, json }) => analysis::modes(&load(config.as_deref())?, json),
        Some(Command::Frf(frf)) => analysis::frf(&frf),
        Some(Command::DesignMount(design)) => analysis::design_mount(&design),
        Some(Command::Run(run)) => simulate::run(&run),
        Some(Command::Bag(bag)) => simulate::bag(&bag),
        Some(Command::Replay(args)) => simulate::replay(&args),
        Some(Command::Fft(args)) => fft::fft(&args),
        Some(Command::Waterfall(args)) => waterfall::waterfall(&args),
        Some(Command::Bench(args)) => bench::bench(&args),
        Some(Command::Paper(args)) => paper::paper(&args),
        Some(Command::Sweep(args)) => sweep::run(&args),
        Some(Command::Loopback {
            mount,
            ahead,
            rate,
            node_name,
            duration,
            domain_id,
            namespace,
        }) => {
            let most = mountsim::run::MAX_DURATION_S;
            anyhow::ensure!(
                duration.is_finite() && duration > 0.0 && duration <= most,
                "--duration must be a number of seconds in (0, {most}], got {duration:e}"
            );
            let rate = match rate {
                Some(hz) => {
                    mountsim::config::check_rate_hz(hz)
                        .map_err(|e| anyhow::anyhow!("--rate {e}"))?;
                    mountsim::ros::echo::NodeRate::Given(hz)
                }
                None => mountsim::ros::echo::NodeRate::Ask(format!(
                    "{}/{node_name}",
                    namespace.trim_end_matches('/')
                )),
            };
            let stop = simulate::stop_on_signals()?;
            let (rate_hz, sent) = mountsim::ros::echo::echo(
                domain_id,
                &namespace,
                &mount,
                ahead,
                &rate,
                std::time::Duration::from_secs_f64(duration),
                &stop,
            )?;
            eprintln!("the node ticks at {rate_hz} Hz");
            println!("answered {sent} force samples of {mount}");
            Ok(())
        }
        Some(Command::Floor {
            seconds,
            period_us,
            rt_priority,
            json,
        }) => floor(seconds, period_us, rt_priority, json),
        Some(Command::Models) => {
            for name in builtin_names() {
                let config = load(Some(name))?;
                let marker = if name == DEFAULT_MODEL {
                    " (default)"
                } else {
                    ""
                };
                println!("{name}{marker}: {}", config.description);
            }
            Ok(())
        }
    }
}

fn floor(seconds: f64, period_us: u32, rt_priority: Option<i32>, json: bool) -> anyhow::Result<()> {
    use measure::{timer_floor_per_cpu, FLOOR_MAX_SECONDS};
    anyhow::ensure!(
        seconds.is_finite() && seconds > 0.0 && seconds <= FLOOR_MAX_SECONDS,
        "--seconds must be a number of seconds in (0, {FLOOR_MAX_SECONDS}], got {seconds:e}"
    );
    let period = std::time::Duration::from_micros(u64::from(period_us));
    let cpus = timer_floor_per_cpu(seconds, period, rt_priority);
    if json {
        println!(
            "{}",
            serde_json::json!({ "seconds": seconds, "cpus": cpus })
        );
    } else {
        for f in &cpus {
            println!(
                "cpu {}{}: {} wake-ups, {:.3} % more than {period_us} µs late; p99 {:.0} µs, \
                 p99.9 {:.0} µs, max {:.0} µs; {} stalls over 10 ms",
                f.cpu.map_or("any".to_string(), |c| c.to_string()),
                if f.realtime { " (SCHED_FIFO)" } else { "" },
                f.wake_ups,
                100.0 * f.overrun_share,
                f.p99_us,
                f.p999_us,
                f.max_us,
                f.stalls_over_10ms
            );
        }
    }
    if rt_priority.is_some() && !cpus.iter().all(|f| f.realtime) {
        eprintln!("warning: SCHED_FIFO was not permitted; the floor is that of ordinary threads");
    }
    Ok(())
}
