//! The plant, one tick at a time: what every clock (offline, live, lock-step) steps.
//!
//! A [`Rig`] owns one tick: the configured excitation (on the drive unit and on actuators),
//! external excitation wrenches and actuator commands held from the tick their stamp names (see
//! [`schedule`]), the engine step, the actuators' reactions on the base, the load cells, and the
//! output sample. Nothing in it allocates per tick. Time is the caller's: a tick's stamp is
//! `start_ns + tick × period`, and the caller decides when the next tick is stepped ([`clock`]).
//!
//! An actuator acts between the drive unit and the base at its mount's position: on the unit as
//! its wrench moved to the centre of mass, on the base as the reaction, which the mount's force
//! sensor and the total read directly (the same maps the exact model uses, see
//! [`mountsim_model::model::Model::actuator_on_unit`]).

pub mod clock;
pub mod control;
mod load_cell;
pub mod runtime;
pub mod schedule;

use nalgebra::{Matrix6, Vector6};

pub use self::load_cell::LoadCells;
pub use self::schedule::Scheduled;
use self::schedule::{Command, Held, Refusal, Target};
use crate::engine::{self, BodyMotion, Engine, EngineError, EngineKind, Sample};
use crate::excitation::Excitation;
use mountsim_model::config::{Config, Signal};
use mountsim_model::model::Model;

/// Offline runs start at this stamp (2023-11-14T22:13:20Z) so that the same run gives the same bag.
pub const OFFLINE_EPOCH_NS: u64 = 1_700_000_000_000_000_000;

/// How a [`Rig`] is built: the engine, its external inputs and their scheduling rules.
#[derive(Debug, Clone)]
pub struct RigBuilder<'a> {
    config: &'a Config,
    engine: EngineKind,
    substeps: Option<u32>,
    external_excitations: usize,
    stale_timeout_s: f64,
    schedule_horizon_s: f64,
    input_limit: f64,
    start_ns: u64,
    repeat_excitation: bool,
}

/// The names [`EngineError::Setting`] gives the rig's input settings (a front end that sets
/// them, such as the live node's options, reports them under the same names).
pub const STALE_TIMEOUT: &str = "the stale timeout (s)";
pub const SCHEDULE_HORIZON: &str = "the schedule horizon (s)";
pub const INPUT_LIMIT: &str = "the input limit";

/// The input settings' defaults, for every front end that sets them (the rig builder, the live
/// options, the command line).
pub const DEFAULT_STALE_TIMEOUT_S: f64 = 0.5;
pub const DEFAULT_SCHEDULE_HORIZON_S: f64 = 1.0;
pub const DEFAULT_INPUT_LIMIT: f64 = 1e5;

/// The check [`RigBuilder::build`] makes of its input settings: a positive stale timeout (s), a
/// schedule horizon ≥ 0 (s) and a positive input limit, all finite.
pub fn check_input_settings(
    stale_timeout_s: f64,
    schedule_horizon_s: f64,
    input_limit: f64,
) -> Result<(), EngineError> {
    const POSITIVE: &str = "a positive number";
    for (setting, value, ok, rule) in [
        (
            STALE_TIMEOUT,
            stale_timeout_s,
            stale_timeout_s > 0.0,
            POSITIVE,
        ),
        (
            SCHEDULE_HORIZON,
            schedule_horizon_s,
            schedule_horizon_s >= 0.0,
            "a number ≥ 0",
        ),
        (INPUT_LIMIT, input_limit, input_limit > 0.0, POSITIVE),
    ] {
        if !(value.is_finite() && ok) {
            return Err(EngineError::Setting {
                setting,
                value,
                rule,
            });
        }
    }
    Ok(())
}

impl<'a> RigBuilder<'a> {
    /// The engine (default rapier) and its substeps (`None`: enough for the highest mode).
    pub fn engine(mut self, kind: EngineKind, substeps: Option<u32>) -> Self {
        (self.engine, self.substeps) = (kind, substeps);
        self
    }

    /// How many external excitation inputs are summed with the configured excitation (default 0).
    pub fn external_excitations(mut self, count: usize) -> Self {
        self.external_excitations = count;
        self
    }

    /// An input not refreshed for this long is released to zero, s (default [`DEFAULT_STALE_TIMEOUT_S`]).
    pub fn stale_timeout_s(mut self, seconds: f64) -> Self {
        self.stale_timeout_s = seconds;
        self
    }

    /// Commands stamped up to this far ahead wait for their tick; further is another clock and
    /// applies on arrival, s (default [`DEFAULT_SCHEDULE_HORIZON_S`]).
    pub fn schedule_horizon_s(mut self, seconds: f64) -> Self {
        self.schedule_horizon_s = seconds;
        self
    }

    /// Commands with a component beyond this magnitude are refused, N and N·m (default [`DEFAULT_INPUT_LIMIT`]).
    pub fn input_limit(mut self, limit: f64) -> Self {
        self.input_limit = limit;
        self
    }

    /// The stamp of tick 0, ns (default [`OFFLINE_EPOCH_NS`]).
    pub fn start_ns(mut self, stamp: u64) -> Self {
        self.start_ns = stamp;
        self
    }

    /// Repeat a sweeping configured excitation (its duration plus a second of rest) instead of
    /// letting it end (default: no).
    pub fn repeat_excitation(mut self, repeat: bool) -> Self {
        self.repeat_excitation = repeat;
        self
    }

    pub fn build(self) -> Result<Rig, EngineError> {
        let config = self.config;
        let rate = config.simulation.rate_hz;
        check_input_settings(
            self.stale_timeout_s,
            self.schedule_horizon_s,
            self.input_limit,
        )?;
        let engine = engine::build(self.engine, config, self.substeps)?;
        let mounts = engine.mounts();
        let model = Model::new(config);
        let actuators: Vec<Actuator> = (0..mounts)
            .map(|i| {
                let (own, total) = model.actuator_reaction(i);
                Actuator {
                    excitation: Excitation::of_actuator(
                        &config.excitation,
                        &config.mounts[i].name,
                        rate,
                    ),
                    held: Held::new(),
                    in_force: Vector6::zeros(),
                    on_unit: model.actuator_on_unit(i),
                    on_own: own,
                    on_total: total,
                }
            })
            .collect();
        Ok(Rig {
            engine,
            excitation: Excitation::new(&config.excitation, rate),
            repeat: if self.repeat_excitation {
                excitation_period(config, rate)
            } else {
                None
            },
            external: (0..self.external_excitations)
                .map(|_| Held::new())
                .collect(),
            actuators,
            load_cells: LoadCells::new(config),
            gain: 1.0,
            stale_ticks: (self.stale_timeout_s * rate).round().max(1.0) as u64,
            horizon_ns: (self.schedule_horizon_s * 1e9) as u64,
            input_limit: self.input_limit,
            period_ns: config.simulation.period_ns(),
            start_ns: self.start_ns,
            tick: 0,
            sample: Sample::new(mounts),
        })
    }
}

/// One mount's actuator: its configured signal, its held command, and where its wrench goes.
struct Actuator {
    excitation: Excitation,
    held: Held,
    /// The wrench acting this tick (configured signal plus command).
    in_force: Vector6<f64>,
    /// Its wrench at the mount → the wrench on the drive unit at the centre of mass.
    on_unit: Matrix6<f64>,
    /// Its wrench → what its own mount's sensor and the total read directly (the reaction).
    on_own: Matrix6<f64>,
    on_total: Matrix6<f64>,
}

/// The plant: engine, inputs, sensors. See the [module documentation](self).
pub struct Rig {
    engine: Box<dyn Engine>,
    excitation: Excitation,
    repeat: Option<u64>,
    external: Vec<Held>,
    actuators: Vec<Actuator>,
    load_cells: LoadCells,
    gain: f64,
    stale_ticks: u64,
    horizon_ns: u64,
    input_limit: f64,
    period_ns: u64,
    start_ns: u64,
    tick: u64,
    sample: Sample,
}

impl Rig {
    /// A rig of `config` on the rapier engine at the configuration's substeps, no external inputs.
    pub fn builder(config: &Config) -> RigBuilder<'_> {
        RigBuilder {
            config,
            engine: EngineKind::Rapier,
            substeps: Some(config.simulation.substeps),
            external_excitations: 0,
            stale_timeout_s: DEFAULT_STALE_TIMEOUT_S,
            schedule_horizon_s: DEFAULT_SCHEDULE_HORIZON_S,
            input_limit: DEFAULT_INPUT_LIMIT,
            start_ns: OFFLINE_EPOCH_NS,
            repeat_excitation: false,
        }
    }

    /// The tick the next [`Rig::step`] simulates.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The stamp of `tick`, ns.
    pub fn stamp_ns(&self, tick: u64) -> u64 {
        self.start_ns + tick * self.period_ns
    }

    /// The tick period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Number of mounts (and actuators).
    pub fn mounts(&self) -> usize {
        self.actuators.len()
    }

    pub fn engine_kind(&self) -> EngineKind {
        self.engine.kind()
    }

    /// The engine's substeps per tick (`None` for the exact engine).
    pub fn substeps(&self) -> Option<u32> {
        self.engine.substeps()
    }

    /// What a user should know about how the engine steps this model ([`Engine::caveat`]).
    pub fn engine_caveat(&self) -> Option<String> {
        self.engine.caveat()
    }

    /// Each body's largest motion so far.
    pub fn motion(&self) -> &[BodyMotion] {
        self.engine.motion()
    }

    /// The last sample stepped (zeros before the first step).
    pub fn sample(&self) -> &Sample {
        &self.sample
    }

    /// Scales the configured excitation, drive unit's and actuators' (1: as configured, 0: off).
    pub fn set_excitation_gain(&mut self, gain: f64) {
        self.gain = gain;
    }

    /// Load-cell noise on or off (filters and bias stay).
    pub fn set_load_cell_noise(&mut self, on: bool) {
        self.load_cells.set_noise(on);
    }

    /// Takes a command before the next tick: checked, then applied from that tick or held for the
    /// tick its stamp names. Never allocates.
    pub fn command(&mut self, command: &Command) -> Result<Scheduled, Refusal> {
        command.check(self.input_limit)?;
        let now_ns = self.stamp_ns(self.tick);
        let held = match command.target {
            Target::Excitation(i) => self.external.get_mut(i),
            Target::Actuator(i) => self.actuators.get_mut(i).map(|a| &mut a.held),
        }
        .ok_or(Refusal::UnknownTarget)?;
        held.take(command, self.tick, now_ns, self.horizon_ns)
    }

    /// Steps one tick and returns its sample (what the sensors publish).
    pub fn step(&mut self) -> Result<&Sample, EngineError> {
        let tick = self.tick;
        let now_ns = self.stamp_ns(tick);
        let source_tick = self.repeat.map_or(tick, |p| tick % p);
        let mut applied = [0.0; 6];
        if self.gain != 0.0 {
            let w = self.excitation.sample(source_tick);
            for (a, w) in applied.iter_mut().zip(w) {
                *a = self.gain * w;
            }
        }
        for held in self.external.iter_mut() {
            if let Some(w) = held.advance(tick, now_ns, self.stale_ticks) {
                for (a, w) in applied.iter_mut().zip(w) {
                    *a += w;
                }
            }
        }
        let mut on_unit = Vector6::from(applied);
        for a in self.actuators.iter_mut() {
            let mut w = Vector6::zeros();
            let mut acting = false;
            if self.gain != 0.0 && !a.excitation.is_silent() {
                w += self.gain * Vector6::from(a.excitation.sample(source_tick));
                acting = true;
            }
            if let Some(held) = a.held.advance(tick, now_ns, self.stale_ticks) {
                w += Vector6::from(*held);
                acting = true;
            }
            a.in_force = w;
            // An idle actuator costs nothing (most runs have no actuator input at all).
            if acting {
                on_unit += a.on_unit * w;
            }
        }
        self.engine.step(&on_unit.into(), &mut self.sample)?;
        self.sample.applied = applied;
        for (i, a) in self.actuators.iter().enumerate() {
            let w = a.in_force;
            if w != Vector6::zeros() {
                let own = a.on_own * w;
                let total = a.on_total * w;
                for c in 0..6 {
                    self.sample.mounts[i][c] += own[c];
                    self.sample.total[c] += total[c];
                }
            }
        }
        self.load_cells.measure(&mut self.sample);
        self.tick += 1;
        Ok(&self.sample)
    }
}

/// Ticks after which a sweeping configured excitation repeats (in a live node, or a rig built with
/// [`RigBuilder::repeat_excitation`]): its sweep plus a second of rest.
pub fn excitation_period(config: &Config, rate: f64) -> Option<u64> {
    config
        .excitation
        .iter()
        .map(|e| match &e.signal {
            Signal::Chirp { duration_s, .. } | Signal::MotorRunup { duration_s, .. } => {
                Some(*duration_s)
            }
            _ => None,
        })
        .try_fold(0.0f64, |acc, d| d.map(|d| acc.max(d)))
        .map(|d| ((d + 1.0) * rate).round() as u64)
        .filter(|&p| p > 0)
}
