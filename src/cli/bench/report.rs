//! What `mountsim bench` measured, as data: Serialize + Deserialize (`bench --json`), and the
//! text the command prints by default. Real-time factors are simulated seconds per wall second;
//! shares and errors are fractions (0.01 = 1 %).

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::cli::measure::TimerFloor;
use mountsim::ros::LiveReport;

/// `bench` (without `--realtime`): engine speed and accuracy per config, the linear engine's
/// motion cost, the cost against the number of mounts, memory over run length.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EngineBench {
    /// Simulated seconds per rapier run (and per recorded run).
    pub seconds: f64,
    /// Simulated seconds per linear run: longer, as one is over in milliseconds.
    pub linear_seconds: f64,
    /// Repetitions per figure: each figure is the best.
    pub repeat: u32,
    /// Whether stepping was pinned to CPU 0.
    pub pinned: bool,
    pub configs: Vec<ConfigRow>,
    pub linear_alone: Vec<LinearAloneRow>,
    pub mount_counts: Vec<MountCountRow>,
    /// Empty with `--quick`.
    pub memory: Vec<MemoryRow>,
    pub runup: RunupTiming,
}

/// `mountsim waterfall`'s work on a recorded run-up of b0 at 4 kHz (`--runup-seconds`, 60 by
/// default; a waterfall at 2 Hz, orders 6, 12 and 24 at 8 revolutions), on one core: best of the
/// repeats, s.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct RunupTiming {
    /// Simulated seconds of the recording.
    pub seconds: f64,
    /// Reading the signal from the bag.
    pub read_s: f64,
    /// The waterfall, the order cuts and the exact model's order responses.
    pub analyse_s: f64,
}

/// One launch config on both engines.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ConfigRow {
    pub config: String,
    pub substeps: u32,
    /// Real-time factors of offline runs without recording.
    pub rapier_rt: f64,
    pub linear_rt: f64,
    /// The worst mount-mode frequency error of the engine's own one-step map, identified by
    /// finite differences, against the exact model. `None`: rapier with rubber, whose branch
    /// states are a substep behind its pose, so that no one-step map is its own.
    pub rapier_mode_error: Option<f64>,
    pub linear_mode_error: Option<f64>,
    /// The linear engine's state form (modal with its condition, or dense and why).
    pub linear_form: String,
    /// Seconds before the first tick, best of the repeats: the model and each engine built from
    /// the configuration, and `modes` (undamped and, with rubber, damped).
    pub setup: Setup,
    /// Recording every tick as a bag (the writer on its own thread) against the same run without.
    pub rapier_recording: ExtraTime,
    pub linear_recording: ExtraTime,
    /// With rubber: the same layout with viscous bushings of the same storage and loss at the
    /// middle of each band (the Maxwell branches are the difference).
    pub viscous: Option<ViscousSpeed>,
}

/// Set-up times, seconds.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct Setup {
    pub rapier_s: f64,
    pub linear_s: f64,
    pub modes_s: f64,
}

/// Extra time relative to the same run without, as fractions.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct ExtraTime {
    pub wall: f64,
    pub cpu: f64,
}

/// Real-time factors of the viscous counterpart of a config with rubber.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct ViscousSpeed {
    pub rapier_rt: f64,
    pub linear_rt: f64,
}

/// The linear engine stepping alone (inputs computed beforehand, the excitation repeated as a
/// live node repeats it), against the same engine inside an offline run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LinearAloneRow {
    pub config: String,
    /// The exact largest motion, the coordinates read where a bound on the modal amplitudes
    /// does not rule out a new largest motion (the default).
    pub default_rt: f64,
    /// Share of ticks whose coordinates the default read.
    pub read_share: f64,
    /// The coordinates read every tick (the same motion).
    pub every_tick_rt: f64,
    /// No motion at all.
    pub without_motion_rt: f64,
    /// The same engine in an offline run without recording: the rig (excitation, inputs,
    /// actuators, load cells) and the runtime's loop around it.
    pub offline_run_rt: f64,
    /// Ticks per second of simulated time.
    pub rate_hz: f64,
}

impl LinearAloneRow {
    /// µs per tick of the offline run and of the engine alone.
    pub fn us_per_tick(&self) -> (f64, f64) {
        let us = |factor: f64| 1e6 / (factor * self.rate_hz);
        (us(self.offline_run_rt), us(self.default_rt))
    }

    /// What the offline run costs beyond the engine alone, as a fraction of the engine's cost.
    pub fn runtime_overhead(&self) -> f64 {
        self.default_rt / self.offline_run_rt - 1.0
    }
}

/// b0's unit and mount on a ring of `mounts`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MountCountRow {
    pub mounts: usize,
    pub rapier_rt: f64,
    pub rapier_mode_error: Option<f64>,
    pub linear_rt: f64,
    pub us_per_tick_rapier: f64,
    pub us_per_tick_linear: f64,
}

/// Peak resident memory of separate processes (b0, linear engine, recording), MiB.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MemoryRow {
    pub seconds: f64,
    pub run_and_record_mib: f64,
    pub fft_of_its_bag_mib: f64,
}

/// `bench --realtime`: the machine's floor, then the live node measured from outside.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RealtimeBench {
    /// A thread that only sleeps to 250 µs deadlines.
    pub floor: TimerFloor,
    /// Publishing and recording, nobody answering.
    pub open: LiveRun,
    /// With a loop-back controller on mount_1, the node on the wall clock.
    pub loopback: LiveRun,
    /// With the loop-back controller, the node in lock-step with it (delay 1 tick).
    pub lockstep: LiveRun,
}

/// One live run of the default model with publishing and recording.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LiveRun {
    /// `--duration`, s (simulated in lock-step).
    pub seconds: f64,
    /// Whether its DDS traffic ran in a private network namespace.
    pub private_network: bool,
    /// What the node itself reported (`run --json`).
    pub report: LiveReport,
    /// Wall time of the process, s.
    pub wall_s: f64,
    /// CPU time per thread name of the node (threads of one name summed), s.
    pub cpu_s: BTreeMap<String, f64>,
    /// Resident memory 5 s in and at the end, MiB.
    pub rss_mib: Option<(f64, f64)>,
}

impl LiveRun {
    /// CPU share of one core of the threads whose names start with one of `prefixes`.
    pub fn cpu_share(&self, prefixes: &[&str]) -> f64 {
        self.cpu_s
            .iter()
            .filter(|(n, _)| prefixes.iter().any(|p| n.starts_with(p)))
            .map(|(_, s)| s)
            .sum::<f64>()
            / self.wall_s
    }

    /// Ticks per wall second.
    pub fn tick_rate(&self) -> f64 {
        self.report.ticks as f64 / self.report.wall_s
    }
}

/// `x` as a percentage with `digits` decimals, or `n/a`.
fn percent(x: Option<f64>, digits: usize) -> String {
    x.map_or_else(|| "n/a".into(), |x| format!("{:.digits$}%", 100.0 * x))
}

impl fmt::Display for EngineBench {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.fmt_configs(f)?;
        self.fmt_linear_alone(f)?;
        self.fmt_mount_counts_and_more(f)
    }
}

impl EngineBench {
    /// Speed and accuracy per config, the linear engine's forms, rubber against viscous.
    fn fmt_configs(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (seconds, linear_seconds, repeat) = (self.seconds, self.linear_seconds, self.repeat);
        writeln!(
            f,
            "engine speed: {seconds} s simulated per run ({linear_seconds} s for the linear engine), \
             best of {repeat}, stepping {}",
            if self.pinned { "pinned to CPU 0" } else { "not pinned" }
        )?;
        writeln!(
            f,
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
        )?;
        let extra = |e: ExtraTime| format!("{:+.1}% / {:+.1}%", 100.0 * e.wall, 100.0 * e.cpu);
        for row in &self.configs {
            writeln!(
                f,
                "{:<8} {:>9} {:>13.1} {:>14} {:>13.0} {:>14} {:>14.1} {:>22} {:>22}",
                row.config,
                row.substeps,
                row.rapier_rt,
                percent(row.rapier_mode_error, 3),
                row.linear_rt,
                row.linear_mode_error
                    .map_or_else(|| "n/a".into(), |e| format!("{:.1e}%", 100.0 * e)),
                row.linear_rt / row.rapier_rt,
                extra(row.rapier_recording),
                extra(row.linear_recording),
            )?;
        }
        writeln!(
            f,
            "(modes: the worst mount-mode frequency error of the engine's own one-step map, identified \
             by finite differences, against the exact model (n/a: rapier with rubber, whose branch \
             states in its state vector are a substep behind its pose); rec.: extra wall time / extra \
             CPU time of recording every tick as a bag, the writer on its own thread, relative to the \
             same run without)"
        )?;
        let forms: Vec<String> = self
            .configs
            .iter()
            .map(|r| format!("{} {}", r.config, r.linear_form))
            .collect();
        writeln!(f, "linear engine's form per config: {}", forms.join("; "))?;
        if let Some(first) = self.configs.first() {
            let rows: Vec<String> = self
                .configs
                .iter()
                .map(|r| {
                    format!(
                        "{}: rapier {:.3} s, linear {:.3} s ({:.0}× {}'s), modes {:.3} s ({:.0}×)",
                        r.config,
                        r.setup.rapier_s,
                        r.setup.linear_s,
                        r.setup.linear_s / first.setup.linear_s,
                        first.config,
                        r.setup.modes_s,
                        r.setup.modes_s / first.setup.modes_s,
                    )
                })
                .collect();
            writeln!(
                f,
                "set-up before the first tick (model and engine from the configuration), and `modes`:\n  {}",
                rows.join("\n  ")
            )?;
        }
        let rubber: Vec<String> = self
            .configs
            .iter()
            .filter_map(|r| {
                let v = r.viscous?;
                Some(format!(
                    "{}: rapier at {:.0}% of the viscous speed ({:.1} against {:.1} ×RT), linear at \
                     {:.0}% ({:.0} against {:.0} ×RT)",
                    r.config,
                    100.0 * r.rapier_rt / v.rapier_rt,
                    r.rapier_rt,
                    v.rapier_rt,
                    100.0 * r.linear_rt / v.linear_rt,
                    r.linear_rt,
                    v.linear_rt,
                ))
            })
            .collect();
        if !rubber.is_empty() {
            writeln!(
                f,
                "rubber against the same layout with viscous bushings of the same storage and loss at \
                 the middle of each band (the Maxwell branches are the difference):\n  {}",
                rubber.join("\n  ")
            )?;
        }
        Ok(())
    }

    /// The linear engine alone against the offline run.
    fn fmt_linear_alone(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (linear_seconds, repeat) = (self.linear_seconds, self.repeat);
        writeln!(
            f,
            "\nlinear engine stepping alone ({linear_seconds} s, the excitation repeated as live, best of \
             {repeat}): the exact largest motion with the coordinates read only where a bound on the \
             modal amplitudes does not rule out a new largest motion (the default), read every tick \
             (the same motion), and without the motion; then the same engine in an offline run \
             without recording (the rig and the runtime around it):"
        )?;
        writeln!(
            f,
            "{:<8} {:>14} {:>10} {:>16} {:>16} {:>18} {:>26}",
            "config",
            "default (×RT)",
            "read on",
            "every tick (×RT)",
            "no motion (×RT)",
            "offline run (×RT)",
            "µs/tick run/engine (cost)"
        )?;
        for row in &self.linear_alone {
            let (run_us, engine_us) = row.us_per_tick();
            writeln!(
                f,
                "{:<8} {:>14.0} {:>9.1}% {:>16.0} {:>16.0} {:>18.0} {:>13.3}/{:.3} ({:+.0}%)",
                row.config,
                row.default_rt,
                100.0 * row.read_share,
                row.every_tick_rt,
                row.without_motion_rt,
                row.offline_run_rt,
                run_us,
                engine_us,
                100.0 * row.runtime_overhead(),
            )?;
        }
        Ok(())
    }

    /// The cost against the number of mounts, the run-up analysis, memory.
    fn fmt_mount_counts_and_more(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (seconds, repeat) = (self.seconds, self.repeat);
        writeln!(
            f,
            "\ncost against the number of mounts (b0's unit and mount on a ring of N, {seconds} s per run, \
             best of {repeat}):"
        )?;
        writeln!(
            f,
            "{:>7} {:>13} {:>14} {:>13} {:>14} {:>16}",
            "mounts",
            "rapier (×RT)",
            "rapier modes",
            "linear (×RT)",
            "µs/tick rapier",
            "µs/tick linear"
        )?;
        for row in &self.mount_counts {
            writeln!(
                f,
                "{:>7} {:>13.1} {:>14} {:>13.0} {:>14.2} {:>16.3}",
                row.mounts,
                row.rapier_rt,
                percent(row.rapier_mode_error, 3),
                row.linear_rt,
                row.us_per_tick_rapier,
                row.us_per_tick_linear,
            )?;
        }
        let r = &self.runup;
        writeln!(
            f,
            "\nrun-up analysis (b0, {} s recorded at 4 kHz; a 2 Hz waterfall and orders 6, 12, 24 \
             against the exact model, one core): read {:.3} s + analyse {:.3} s = {:.3} s",
            r.seconds,
            r.read_s,
            r.analyse_s,
            r.read_s + r.analyse_s
        )?;
        if !self.memory.is_empty() {
            writeln!(
                f,
                "\nmemory over run length (peak RSS of a separate process, b0, linear engine, recording):"
            )?;
            for row in &self.memory {
                writeln!(
                    f,
                    "  {:>4} s run: run + record {:>6.1} MiB, fft of its bag {:>6.1} MiB",
                    row.seconds, row.run_and_record_mib, row.fft_of_its_bag_mib
                )?;
            }
        }
        Ok(())
    }
}

impl LiveRun {
    fn fmt_timing(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = &self.report;
        let ticks = r.ticks as f64;
        writeln!(
            f,
            "ticks: {ticks:.0} in {:.3} s ({:.2} Hz; deadlines are absolute, stamps start + k·250 µs: no drift)",
            r.wall_s,
            self.tick_rate(),
        )?;
        writeln!(
            f,
            "tick wake-up lateness: p50 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs; {:.3} % within 250 µs",
            r.lateness_p50_us,
            r.lateness_p99_us,
            r.lateness_p999_us,
            r.lateness_max_us,
            100.0 * (1.0 - r.overruns as f64 / ticks.max(1.0)),
        )?;
        writeln!(
            f,
            "deadline → messages handed to DDS: p50 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs; \
             {:.3} % of ticks published within 250 µs (target ≥ 99.9 %)",
            r.publish_p50_us,
            r.publish_p99_us,
            r.publish_p999_us,
            r.publish_max_us,
            100.0 * (1.0 - r.published_late as f64 / ticks.max(1.0)),
        )?;
        writeln!(
            f,
            "messages/s: {:.0}; dropped samples {}; recorded {} messages{}",
            r.published as f64 / r.wall_s,
            r.dropped,
            r.recorded.unwrap_or(0),
            r.recording_error
                .as_ref()
                .map(|e| format!(" (recording failed: {e})"))
                .unwrap_or_default()
        )
    }

    fn fmt_resources(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "CPU per thread of the node (% of one core; threads of one name summed):"
        )?;
        for (name, seconds) in &self.cpu_s {
            if seconds / self.wall_s > 0.001 {
                writeln!(f, "  {name:<16} {:>6.1} %", 100.0 * seconds / self.wall_s)?;
            }
        }
        writeln!(
            f,
            "  {:<16} {:>6.1} %  (publishing + recording: publisher, recorder, RustDDS; target < 30 %)",
            "off the tick",
            100.0 * self.cpu_share(&["publisher", "recorder", "RustDDS"])
        )?;
        writeln!(
            f,
            "  {:<16} {:>6.1} %",
            "all",
            100.0 * self.cpu_share(&[""])
        )?;
        if let Some((a, b)) = self.rss_mib {
            writeln!(
                f,
                "resident memory: {a:.1} MiB after 5 s, {b:.1} MiB at the end (target < 100 MiB, flat)"
            )?;
        }
        Ok(())
    }

    fn fmt_heading(&self, f: &mut fmt::Formatter<'_>, how: &str) -> fmt::Result {
        writeln!(
            f,
            "\nlive run of the default model for {} s with publishing and recording{how}{}",
            self.seconds,
            if self.private_network {
                " (in a private network namespace)"
            } else {
                ""
            }
        )
    }
}

impl fmt::Display for RealtimeBench {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let floor = &self.floor;
        writeln!(
            f,
            "machine floor ({} wake-ups of a thread that only sleeps to {} µs deadlines): {:.3} % more \
             than a period late; p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs",
            floor.wake_ups,
            floor.period_us,
            100.0 * floor.overrun_share,
            floor.p99_us,
            floor.p999_us,
            floor.max_us
        )?;
        self.open.fmt_heading(f, "")?;
        self.open.fmt_timing(f)?;
        self.open.fmt_resources(f)?;

        self.loopback
            .fmt_heading(f, " and a loop-back controller on mount_1")?;
        self.loopback.fmt_timing(f)?;
        let r = &self.loopback.report;
        writeln!(
            f,
            "closed loop (force sample stamp → tick applying the answer), {} commands: p50 {:.0}, p99 \
             {:.0}, max {:.0} ticks (target p99 ≤ 2)",
            r.loop_latency_samples,
            r.loop_latency_p50_ticks,
            r.loop_latency_p99_ticks,
            r.loop_latency_max_ticks
        )?;
        self.loopback.fmt_resources(f)?;

        let lockstep = &self.lockstep;
        lockstep.fmt_heading(
            f,
            " in lock-step (delay 1 tick) with a loop-back controller on mount_1",
        )?;
        let r = &lockstep.report;
        let rate = lockstep.tick_rate();
        writeln!(
            f,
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
        )?;
        // Where a lock-step tick's wall time goes: the node's own work against the wait for the
        // controller's answer (two DDS hops and the controller's wake-up, in another process).
        let per_tick_us = 1e6 / rate;
        let cpu_us = |prefixes: &[&str]| 1e6 * lockstep.cpu_share(prefixes) / rate;
        let tick_us = cpu_us(&["tick"]);
        let all_us = cpu_us(&[""]);
        writeln!(
            f,
            "a lock-step tick takes {per_tick_us:.0} µs of wall time: the tick thread computes for \
             {tick_us:.0} µs, all of the node's threads together for {all_us:.0} µs (publishing, \
             recording and RustDDS's send and receive); so for at least {:.0} µs the node waits for \
             the answer (the controller's wake-up and work, and the DDS hops)",
            (per_tick_us - all_us).max(0.0),
        )?;
        lockstep.fmt_resources(f)
    }
}
