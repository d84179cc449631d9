//! An active-control prototype against mountsim: an adaptive notch (LMS) that cancels a tonal
//! transmitted force at one mount through that mount's actuator input.
//!
//! The controller is written once, as a [`Controller`] (it sees each tick's sample and answers with
//! commands), and runs two ways:
//! - `--offline`: in-process, in the loop of the library's plant ([`OfflineRun::run_controlled`]),
//!   as fast as it goes and bit-reproducibly, commands reaching the plant one tick later;
//! - live (default): against a running `mountsim run`, over DDS: it subscribes to `/mount/force`
//!   and publishes on `/mount/<name>/actuator`.
//!
//! It answers the sample at stamp t with the command for t + lead, **stamped t + lead**: the plant
//! applies a command stamped ahead at exactly its tick, so the transport's jitter (milliseconds over
//! DDS) does not reach the loop as long as it stays below the lead. The command is
//! u = w·[sin ωt, cos ωt] along one axis; the actuator's reaction on the base is most of that mount's
//! secondary path (e = d − u, up to the unit's response), so the weights follow w += μ e x(t).
//!
//! ```sh
//! cargo run --release --example active_notch -- --offline --duration 10 --record notch_bag
//! mountsim run b0 --excitation '[{component: torque.x, signal: {type: sine, frequency_hz: 300, amplitude: 10}}]' &
//! cargo run --release --example active_notch -- --mount mount_2 --frequency 300 --duration 10
//! ```
//!
//! It prints the tonal force (amplitude at ω, by projection over each second) with control off for
//! the first `--off` seconds, then on, and the reduction.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use mountsim::config::{Config, Excitation, Signal};
use mountsim::engine::{EngineKind, Sample};
use mountsim::linear::LinearModel;
use mountsim::rig::control::{Commands, Controller};
use mountsim::rig::schedule::{Command, Target};
use mountsim::ros::controller::{run_live, LiveControllerOptions};
use mountsim::run::OfflineRun;

#[path = "support/args.rs"]
mod args;
use args::{non_negative, positive};

/// An adaptive notch (LMS) that cancels a tonal force at one mount through its actuator.
#[derive(clap::Parser)]
#[command(name = "active_notch")]
struct Args {
    /// The model: a YAML file or a built-in name (offline; live, the node's own).
    #[arg(long, default_value = "b0")]
    config: String,
    /// The mount whose force is cancelled, through its own actuator.
    #[arg(long, default_value = "mount_2")]
    mount: String,
    /// The tone's frequency, Hz.
    #[arg(long = "frequency", default_value_t = 300.0, value_parser = positive)]
    frequency_hz: f64,
    /// The force component cancelled (and the actuator's axis).
    #[arg(long, value_enum, default_value_t = Axis::Z)]
    axis: Axis,
    /// The LMS step size.
    #[arg(long, default_value_t = 0.01, value_parser = positive)]
    mu: f64,
    /// How far ahead of the sample it answers each command is stamped, s.
    #[arg(long = "lead", default_value_t = 0.01, value_parser = non_negative)]
    lead_s: f64,
    /// Control stays off for this long first, s.
    #[arg(long = "off", default_value_t = 2.0, value_parser = non_negative)]
    off_s: f64,
    /// How long to run, s.
    #[arg(long = "duration", default_value_t = 10.0, value_parser = positive)]
    duration_s: f64,
    /// Live: the node's DDS domain.
    #[arg(long, env = "ROS_DOMAIN_ID", default_value_t = 0)]
    domain_id: u16,
    /// In-process against the library's plant, instead of live against a running node.
    #[arg(long)]
    offline: bool,
    /// Offline: the engine.
    #[arg(long, value_enum, default_value_t = Engine::Rapier)]
    engine: Engine,
    /// Offline: record the run as a rosbag2 bag in this directory.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Offline: the tone's amplitude on the drive unit (torque.x), N·m.
    #[arg(long, default_value_t = 10.0, value_parser = non_negative)]
    amplitude: f64,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Axis {
    X,
    Y,
    Z,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Engine {
    Rapier,
    Linear,
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let result = if args.offline {
        offline(&args)
    } else {
        live(&args)
    };
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

/// The tone's amplitude in one second of samples, by projection on sin and cos.
#[derive(Default)]
struct Tone {
    s: f64,
    c: f64,
    n: usize,
}

impl Tone {
    fn add(&mut self, phase: f64, v: f64) {
        self.s += v * phase.sin();
        self.c += v * phase.cos();
        self.n += 1;
    }

    fn amplitude(&self) -> f64 {
        2.0 * self.s.hypot(self.c) / self.n.max(1) as f64
    }
}

/// The adaptive notch: one mount, one axis, one frequency.
struct Notch {
    mount: usize,
    name: String,
    axis: usize,
    omega: f64,
    mu: f64,
    lead_ns: u64,
    off_s: f64,
    weights: (f64, f64),
    /// The static preload is removed with a slow running mean (the tone is far above it).
    mean: Option<f64>,
    second: Tone,
    first_stamp: Option<u64>,
    last_second: u64,
    baseline: Option<f64>,
    last: Option<f64>,
}

impl Notch {
    fn new(args: &Args, mount: usize) -> Notch {
        Notch {
            mount,
            name: args.mount.clone(),
            axis: args.axis as usize,
            omega: 2.0 * std::f64::consts::PI * args.frequency_hz,
            mu: args.mu,
            lead_ns: (args.lead_s * 1e9) as u64,
            off_s: args.off_s,
            weights: (0.0, 0.0),
            mean: None,
            second: Tone::default(),
            first_stamp: None,
            last_second: 0,
            baseline: None,
            last: None,
        }
    }

    /// The tonal force with control off, at the end, and the dB removed.
    fn summary(&self) -> Result<String, String> {
        match (self.baseline, self.last) {
            (Some(b), Some(a)) => Ok(format!(
                "tonal force at {}: {b:.4e} N with control off, {a:.4e} N at the end: {:.1} dB removed",
                self.name,
                20.0 * (b / a).log10()
            )),
            _ => Err(format!(
                "no whole second of {} with control off and on: is the run long enough \
                 (and, live, is `mountsim run` on this domain)?",
                self.name
            )),
        }
    }
}

impl Controller for Notch {
    fn on_sample(&mut self, stamp: u64, sample: &Sample, commands: &mut Commands) {
        let t0 = *self.first_stamp.get_or_insert(stamp);
        let t = (stamp - t0) as f64 * 1e-9;
        let y = sample.mounts[self.mount][self.axis];
        let m = self.mean.get_or_insert(y);
        *m += 0.0005 * (y - *m);
        let e = y - *m;
        let phase = self.omega * stamp as f64 * 1e-9;
        self.second.add(phase, e);
        let on = t >= self.off_s;
        if on {
            // The command in force at this sample was w·x(t): the gradient of e² is −2 e x(t).
            let (ws, wc) = &mut self.weights;
            *ws += self.mu * e * phase.sin();
            *wc += self.mu * e * phase.cos();
            let due = stamp + self.lead_ns;
            let ahead = self.omega * due as f64 * 1e-9;
            let mut wrench = [0.0; 6];
            wrench[self.axis] = *ws * ahead.sin() + *wc * ahead.cos();
            commands.push(Command {
                target: Target::Actuator(self.mount),
                stamp_ns: due,
                wrench,
            });
        }
        if t as u64 > self.last_second {
            self.last_second = t as u64;
            let a = self.second.amplitude();
            self.second = Tone::default();
            if !on {
                self.baseline = Some(a);
            }
            self.last = Some(a);
            let reduction = self.baseline.map(|b| 20.0 * (b / a).log10()).unwrap_or(0.0);
            println!(
                "{t:>5.1} s: control {}; {:.1} Hz force at {} {:.4e} N ({reduction:+.1} dB removed); weights {:.3}, {:.3}",
                if on { "on " } else { "off" },
                self.omega / (2.0 * std::f64::consts::PI),
                self.name,
                a,
                self.weights.0,
                self.weights.1,
            );
        }
    }
}

fn config_and_mount(args: &Args) -> Result<(Config, usize), String> {
    let config = LinearModel::resolve_config(&args.config).map_err(|e| e.to_string())?;
    let mount = config
        .mounts
        .iter()
        .position(|m| m.name == args.mount)
        .ok_or_else(|| format!("{}: no mount `{}`", config.name, args.mount))?;
    Ok((config, mount))
}

/// In-process: the notch in the loop of the plant, one tick of transport delay, on a tone of
/// `--amplitude` N·m about x.
fn run_offline(args: &Args) -> Result<(Notch, mountsim::run::RunReport), String> {
    let (mut config, mount) = config_and_mount(args)?;
    config.excitation = vec![Excitation {
        component: "torque.x".parse().map_err(|e| format!("{e}"))?,
        signal: Signal::Sine {
            frequency_hz: args.frequency_hz,
            amplitude: args.amplitude,
            phase_deg: 0.0,
        },
    }];
    let run = OfflineRun {
        config: &config,
        engine: match args.engine {
            Engine::Rapier => EngineKind::Rapier,
            Engine::Linear => EngineKind::Linear,
        },
        substeps: Some(config.simulation.substeps),
        duration_s: args.duration_s,
        record: args.record.as_deref(),
        overwrite: true,
    };
    let mut notch = Notch::new(args, mount);
    let stop = AtomicBool::new(false);
    let report = run
        .run_controlled(&stop, |_, _| {}, &mut notch, 1)
        .map_err(|e| e.to_string())?;
    Ok((notch, report))
}

fn offline(args: &Args) -> Result<(), String> {
    let (notch, report) = run_offline(args)?;
    let counts = report.commands.unwrap_or_default();
    println!(
        "offline, {} engine: {:.1} s simulated in {:.2} s, {:.1}× real time (the controller \
         included); {} commands applied at their stamp, {} on arrival, {} refused",
        report.engine.name(),
        report.simulated_s,
        report.wall.as_secs_f64(),
        report.real_time_factor(),
        counts.applied_at_stamp,
        counts.applied_on_arrival,
        counts.refused
    );
    println!("{}", notch.summary()?);
    Ok(())
}

/// Over DDS, against a running `mountsim run`.
fn live(args: &Args) -> Result<(), String> {
    let (config, mount) = config_and_mount(args)?;
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).map_err(|e| e.to_string())?;
    }
    let options = LiveControllerOptions {
        domain_id: args.domain_id,
        namespace: String::new(),
        node_name: "active_notch".into(),
        mounts: config.mounts.iter().map(|m| m.name.clone()).collect(),
        silence: Duration::from_secs(20),
    };
    let mut notch = Notch::new(args, mount);
    let start = Instant::now();
    let until = |_| start.elapsed().as_secs_f64() < args.duration_s;
    run_live(&mut notch, &options, until, &stop).map_err(|e| e.to_string())?;
    println!("{}", notch.summary()?);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_explains_itself() {
        args::assert_explains_itself::<Args>("--frequency");
    }

    fn offline_args(record: PathBuf) -> Args {
        Args {
            config: "b0".into(),
            mount: "mount_2".into(),
            frequency_hz: 300.0,
            axis: Axis::Z,
            mu: 0.01,
            lead_s: 0.01,
            off_s: 2.0,
            duration_s: 6.0,
            domain_id: 0,
            offline: true,
            engine: Engine::Rapier,
            record: Some(record),
            amplitude: 10.0,
        }
    }

    /// The notch offline on b0's rapier engine: at least 60 dB of the 300 Hz tone removed, and two
    /// runs record byte-identical bags.
    #[test]
    fn offline_the_notch_removes_60_db_and_runs_are_byte_identical() {
        let dir = std::env::temp_dir().join(format!("active_notch_test_{}", std::process::id()));
        let bags: Vec<PathBuf> = ["a", "b"].iter().map(|n| dir.join(n)).collect();
        let mut removed = Vec::new();
        for bag in &bags {
            let (notch, _) = run_offline(&offline_args(bag.clone())).unwrap();
            let (b, a) = (notch.baseline.unwrap(), notch.last.unwrap());
            removed.push(20.0 * (b / a).log10());
        }
        assert!(
            removed.iter().all(|db| *db > 60.0),
            "{removed:?} dB removed"
        );
        let mcap = |dir: &PathBuf| -> Vec<u8> {
            let file = std::fs::read_dir(dir)
                .unwrap()
                .map(|e| e.unwrap().path())
                .find(|p| p.extension().is_some_and(|e| e == "mcap"))
                .unwrap();
            std::fs::read(file).unwrap()
        };
        assert!(mcap(&bags[0]) == mcap(&bags[1]), "the two bags differ");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
