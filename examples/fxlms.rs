//! Filtered-x LMS on the orders of a motor run-up: what an NVH control engineer runs against a
//! drive unit whose excitation follows the shaft.
//!
//! The excitation is a run-up on torque.x (default 1500 → 6000 rpm over 8 s, orders 6 and 12:
//! 150–600 Hz and 300–1200 Hz, through the mounts' resonance near 650 Hz). Per order the controller
//! drives mount_2's actuator with u = a cos θ + b sin θ, θ = 2π · order · shaft revolutions (from a
//! tachometer: the run-up's own law), and adapts (a, b) by filtered-x LMS: the reference is filtered
//! through the secondary path Ŝ(f) (actuator → mount_2.force.z) taken from the exact model, the ZOH
//! form `DiscreteModel::frf` of `mountsim frf --input mount_2.actuator.force.z`, at the order's
//! current frequency; the step is normalised by |Ŝ|². Each command is stamped for the tick it is
//! meant for (`--lead` ahead), so the plant applies it at exactly that tick.
//!
//! ```sh
//! cargo run --release --example fxlms -- --offline
//! mountsim run b0 --sim-time --excitation '[{component: torque.x, signal: {type: motor_runup, speed_rpm: [1500, 6000], duration_s: 8, orders: [{order: 6, amplitude: 10}, {order: 12, amplitude: 5}]}}]' &
//! cargo run --release --example fxlms -- --passes 3
//! ```
//!
//! Offline it runs the run-up twice in-process (control off, then on) and prints the dB removed per
//! order over the second half of the run-up. Live (the node with `--sim-time`, which repeats the
//! run-up every duration + 1 s) it stays off for the first pass and compares it with the last.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use nalgebra::Complex;

use mountsim::config::{Config, Excitation, Input, Order, Signal};
use mountsim::engine::linear::DiscreteModel;
use mountsim::engine::{EngineKind, Sample};
use mountsim::excitation::{runup_revolutions, runup_speed};
use mountsim::linear::LinearModel;
use mountsim::rig::control::{Commands, Controller};
use mountsim::rig::schedule::{Command, Target};
use mountsim::ros::controller::{run_live, LiveControllerOptions};
use mountsim::run::{OfflineRun, OFFLINE_EPOCH_NS};
use mountsim::sensor::Sensor;

#[path = "support/args.rs"]
mod args;
use args::non_negative;

const MOUNT: &str = "mount_2";
const RPM: [f64; 2] = [1500.0, 6000.0];
const RUNUP_S: f64 = 8.0;
const ORDERS: [(f64, f64); 2] = [(6.0, 10.0), (12.0, 5.0)];
/// The grid the secondary path is tabulated on, Hz.
const PATH_STEP_HZ: f64 = 0.5;

/// Filtered-x LMS on the orders of a motor run-up, against mountsim's plant.
#[derive(clap::Parser)]
#[command(name = "fxlms")]
struct Args {
    /// In-process against the library's plant, instead of live against a running node.
    #[arg(long)]
    offline: bool,
    /// The normalised LMS step size.
    #[arg(long, default_value_t = 0.02, value_parser = non_negative)]
    mu: f64,
    /// How far ahead of the sample it answers each command is stamped, s.
    #[arg(long = "lead", default_value_t = 0.01, value_parser = non_negative)]
    lead_s: f64,
    /// Live: run-ups to watch (the first with control off); at least 2.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(2..))]
    passes: u32,
    /// Live: the node's DDS domain.
    #[arg(long, env = "ROS_DOMAIN_ID", default_value_t = 0)]
    domain_id: u16,
}

/// b0 driven by the run-up on torque.x.
fn config() -> Result<Config, String> {
    let mut config = Config::resolve("b0").map_err(|e| e.to_string())?;
    config.excitation = vec![Excitation {
        component: "torque.x".parse().map_err(|e| format!("{e}"))?,
        signal: Signal::MotorRunup {
            speed_rpm: RPM,
            duration_s: RUNUP_S,
            orders: ORDERS
                .iter()
                .map(|&(order, amplitude)| Order { order, amplitude })
                .collect(),
        },
    }];
    Ok(config)
}

/// The secondary path Ŝ(f), actuator → sensor, from the exact ZOH model, on a grid.
struct SecondaryPath {
    values: Vec<Complex<f64>>,
}

impl SecondaryPath {
    fn exact(config: &Config) -> Result<SecondaryPath, String> {
        let input: Input = format!("{MOUNT}.actuator.force.z")
            .parse()
            .map_err(|e| format!("{e}"))?;
        let sensor: Sensor = format!("{MOUNT}.force.z")
            .parse()
            .map_err(|e| format!("{e}"))?;
        let nyquist = config.simulation.rate_hz / 2.0;
        let grid: Vec<f64> = (0..=(nyquist / PATH_STEP_HZ) as usize)
            .map(|i| i as f64 * PATH_STEP_HZ)
            .collect();
        let model = DiscreteModel::new(&LinearModel::new(config), config.simulation.rate_hz)
            .map_err(|e| e.to_string())?;
        let values = model
            .frf(&input, &sensor, &grid)
            .map_err(|e| e.to_string())?;
        Ok(SecondaryPath { values })
    }

    /// Ŝ at `f` Hz, linearly interpolated.
    fn at(&self, f: f64) -> Complex<f64> {
        let x = (f / PATH_STEP_HZ).clamp(0.0, (self.values.len() - 2) as f64);
        let i = x as usize;
        let w = x - i as f64;
        self.values[i] * (1.0 - w) + self.values[i + 1] * w
    }
}

/// The order-tracking FxLMS controller, with what it measures per pass of the run-up.
struct OrderFxlms {
    mount: usize,
    path: SecondaryPath,
    enabled: bool,
    /// The stamp of the run-up's start, ns; the run-up repeats every `period_s` (live) or not.
    origin_ns: u64,
    period_s: Option<f64>,
    lead_ns: u64,
    mu: f64,
    /// (a, b) per order.
    weights: Vec<(f64, f64)>,
    mean: Option<f64>,
    /// Per pass and order, Σ of the order's squared amplitude over the second half of the run-up,
    /// and the number of 0.05 s blocks summed.
    energy: Vec<Vec<(f64, u32)>>,
    /// The current block's demodulated sums per order.
    block: Vec<Complex<f64>>,
    block_n: u32,
}

const BLOCK_S: f64 = 0.05;

impl OrderFxlms {
    fn new(
        config: &Config,
        args: &Args,
        origin_ns: u64,
        period_s: Option<f64>,
    ) -> Result<Self, String> {
        Ok(OrderFxlms {
            mount: config
                .mounts
                .iter()
                .position(|m| m.name == MOUNT)
                .ok_or("b0 has no mount_2")?,
            path: SecondaryPath::exact(config)?,
            enabled: true,
            origin_ns,
            period_s,
            lead_ns: (args.lead_s * 1e9) as u64,
            mu: args.mu,
            weights: vec![(0.0, 0.0); ORDERS.len()],
            mean: None,
            energy: Vec::new(),
            block: vec![Complex::new(0.0, 0.0); ORDERS.len()],
            block_n: 0,
        })
    }

    /// (pass, time into the run-up) of a stamp.
    fn phase_of(&self, stamp: u64) -> (usize, f64) {
        let t = stamp.saturating_sub(self.origin_ns) as f64 * 1e-9;
        match self.period_s {
            Some(p) => ((t / p) as usize, t % p),
            None => (0, t),
        }
    }

    /// The shaft angle per order and the orders' frequencies at `tau` into the run-up.
    fn orders_at(tau: f64) -> impl Iterator<Item = (f64, f64)> {
        let revs = [RPM[0] / 60.0, RPM[1] / 60.0];
        let shaft = runup_revolutions(revs, RUNUP_S, tau);
        let speed = runup_speed(revs, RUNUP_S, tau);
        ORDERS
            .iter()
            .map(move |&(order, _)| (2.0 * std::f64::consts::PI * order * shaft, order * speed))
    }

    /// dB removed per order: the first pass (control off) against `on_pass`.
    fn removed(&self, off: &[(f64, u32)], on: &[(f64, u32)]) -> Vec<f64> {
        off.iter()
            .zip(on)
            .map(|(a, b)| 10.0 * ((a.0 / a.1 as f64) / (b.0 / b.1 as f64)).log10())
            .collect()
    }
}

impl Controller for OrderFxlms {
    fn on_sample(&mut self, stamp: u64, sample: &Sample, commands: &mut Commands) {
        let (pass, tau) = self.phase_of(stamp);
        let y = sample.mounts[self.mount][2];
        let m = self.mean.get_or_insert(y);
        *m += 0.0002 * (y - *m);
        let e = y - *m;
        if tau > RUNUP_S {
            return;
        }
        for (i, (theta, f)) in Self::orders_at(tau).enumerate() {
            let s = self.path.at(f);
            if self.enabled {
                // The response to the order's (a, b) is (a Re, b Im) of Ŝ e^{iθ}: filtered-x.
                let r = s * Complex::from_polar(1.0, theta);
                let step = self.mu / s.norm_sqr().max(1e-4);
                let (a, b) = &mut self.weights[i];
                *a -= step * e * r.re;
                *b -= step * e * r.im;
            }
            // The order's amplitude, demodulated over blocks (second half of the run-up).
            if tau > RUNUP_S / 2.0 {
                self.block[i] += e * Complex::from_polar(1.0, -theta);
            }
        }
        if tau > RUNUP_S / 2.0 {
            self.block_n += 1;
            if f64::from(self.block_n) >= BLOCK_S * 4000.0 {
                while self.energy.len() <= pass {
                    self.energy.push(vec![(0.0, 0); ORDERS.len()]);
                }
                for (acc, z) in self.energy[pass].iter_mut().zip(&self.block) {
                    let amplitude = 2.0 * z.norm() / f64::from(self.block_n);
                    *acc = (acc.0 + amplitude * amplitude, acc.1 + 1);
                }
                self.block
                    .iter_mut()
                    .for_each(|z| *z = Complex::new(0.0, 0.0));
                self.block_n = 0;
            }
        }
        if self.enabled {
            let due = stamp + self.lead_ns;
            let (_, tau) = self.phase_of(due);
            let mut wrench = [0.0; 6];
            if tau <= RUNUP_S {
                for ((theta, _), (a, b)) in Self::orders_at(tau).zip(&self.weights) {
                    wrench[2] += a * theta.cos() + b * theta.sin();
                }
            }
            commands.push(Command {
                target: Target::Actuator(self.mount),
                stamp_ns: due,
                wrench,
            });
        }
    }
}

fn report(removed: &[f64], how: &str) {
    let per_order: Vec<String> = ORDERS
        .iter()
        .zip(removed)
        .map(|((order, _), db)| format!("order {order}: {db:.1} dB"))
        .collect();
    println!(
        "FxLMS on mount_2, {how}: removed over the second half of the run-up ({} → {} rpm): {}",
        RPM[0],
        RPM[1],
        per_order.join(", ")
    );
}

/// Offline: the run-up with control off, then on, in-process.
fn offline(args: &Args) -> Result<Vec<f64>, String> {
    let config = config()?;
    let run = OfflineRun {
        config: &config,
        engine: EngineKind::Rapier,
        substeps: Some(config.simulation.substeps),
        duration_s: RUNUP_S,
        record: None,
        overwrite: false,
    };
    let mut passes = Vec::new();
    for enabled in [false, true] {
        let mut controller = OrderFxlms::new(&config, args, OFFLINE_EPOCH_NS, None)?;
        controller.enabled = enabled;
        let report = run
            .run_controlled(&AtomicBool::new(false), |_, _| {}, &mut controller, 1)
            .map_err(|e| e.to_string())?;
        eprintln!(
            "control {}: {:.1} s in {:.2} s ({:.1}× real time, the controller included)",
            if enabled { "on" } else { "off" },
            report.simulated_s,
            report.wall.as_secs_f64(),
            report.real_time_factor()
        );
        passes.push(
            controller
                .energy
                .first()
                .cloned()
                .ok_or("no pass measured")?,
        );
    }
    let c = OrderFxlms::new(&config, args, 0, None)?;
    Ok(c.removed(&passes[0], &passes[1]))
}

/// Live: against `mountsim run b0 --sim-time --excitation <the run-up>`, over DDS.
fn live(args: &Args) -> Result<Vec<f64>, String> {
    let config = config()?;
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).map_err(|e| e.to_string())?;
    }
    let options = LiveControllerOptions {
        domain_id: args.domain_id,
        namespace: String::new(),
        node_name: "fxlms".into(),
        mounts: config.mounts.iter().map(|m| m.name.clone()).collect(),
        silence: Duration::from_secs(30),
    };
    // The node repeats a run-up every duration + 1 s from stamp 0 (simulation time).
    let mut controller = OrderFxlms::new(&config, args, 0, Some(RUNUP_S + 1.0))?;
    let mut wall_clock_stamps = false;
    let until = |stamp: u64| {
        wall_clock_stamps = stamp > 1_000_000_000_000_000;
        !wall_clock_stamps && stamp < u64::from(args.passes) * ((RUNUP_S + 1.0) * 1e9) as u64
    };
    // Control stays off for the first pass: the reference.
    let mut gated = FirstPassOff(&mut controller);
    run_live(&mut gated, &options, until, &stop).map_err(|e| e.to_string())?;
    if wall_clock_stamps {
        return Err("the node stamps with the wall clock: start it with --sim-time (the run-up's phase is its simulation time)".into());
    }
    let energy = &controller.energy;
    if energy.len() < 2 {
        return Err("fewer than two passes of the run-up were measured".into());
    }
    Ok(controller.removed(&energy[0], &energy[energy.len() - 1]))
}

/// The controller with its control off during the run-up's first pass.
struct FirstPassOff<'a>(&'a mut OrderFxlms);

impl Controller for FirstPassOff<'_> {
    fn on_sample(&mut self, stamp: u64, sample: &Sample, commands: &mut Commands) {
        let (pass, _) = self.0.phase_of(stamp);
        self.0.enabled = pass > 0;
        self.0.on_sample(stamp, sample, commands);
    }
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let result = if args.offline {
        offline(&args).map(|r| report(&r, "offline, in-process"))
    } else {
        live(&args).map(|r| report(&r, "live over DDS (first pass off, last on)"))
    };
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_explains_itself() {
        args::assert_explains_itself::<Args>("--passes");
    }

    /// Offline on b0's rapier engine, the run-up twice in-process: FxLMS with the exact model's
    /// secondary path removes most of both orders (measured 42.6 and 29.2 dB).
    #[test]
    fn offline_fxlms_removes_both_orders() {
        let args = Args {
            offline: true,
            mu: 0.02,
            lead_s: 0.01,
            passes: 2,
            domain_id: 0,
        };
        let removed = offline(&args).unwrap();
        assert!(removed[0] > 35.0 && removed[1] > 22.0, "{removed:?} dB");
    }
}
