//! What a live run is asked to do: the settings the node runs with and declares as parameters,
//! checked once, when they are built ([`LiveOptions::builder`]).

use std::path::Path;

use crate::config::Config;
use crate::engine::{EngineError, EngineKind};
use crate::rig::{self, check_input_settings, INPUT_LIMIT, SCHEDULE_HORIZON, STALE_TIMEOUT};
use crate::run::RunError;

/// Settings of a live run; made by [`LiveOptionsBuilder::build`], so every one is valid.
#[derive(Debug, Clone)]
pub struct LiveOptions<'a> {
    pub(crate) config: &'a Config,
    pub(crate) engine: EngineKind,
    pub(crate) substeps: Option<u32>,
    /// Stop after this long, s; `None` runs until stopped.
    pub(crate) duration_s: Option<f64>,
    pub(crate) record: Option<&'a Path>,
    pub(crate) overwrite: bool,
    pub(crate) domain_id: u16,
    /// Prefix of every topic, e.g. `/rig1` (empty: none).
    pub(crate) namespace: String,
    pub(crate) node_name: String,
    /// Excitation input topics, summed.
    pub(crate) excitation_topics: Vec<String>,
    /// An input not refreshed for this long is released to zero, s.
    pub(crate) stale_timeout_s: f64,
    /// Inputs with any component beyond this magnitude are rejected (N, N·m).
    pub(crate) input_limit: f64,
    /// Inputs stamped up to this far ahead of the current tick wait for their tick, s.
    pub(crate) schedule_horizon_s: f64,
    /// SCHED_FIFO priority for the tick thread (and locked memory), when permitted; the publisher
    /// and the inputs run one below it.
    pub(crate) rt_priority: Option<i32>,
    /// Run the configured excitation as well as the input topics (repeating it).
    pub(crate) builtin_excitation: bool,
    /// Publish `/mount/<name>/force` per mount instead of one `/mount/force`.
    pub(crate) per_mount_topics: bool,
    /// Stamp with simulation time (from 0) and publish it on `/clock`.
    pub(crate) sim_time: bool,
    /// Simulated seconds per wall-clock second (1 unless `sim_time`).
    pub(crate) real_time_factor: f64,
    /// Step in lock-step with external controllers instead of on the clock.
    pub(crate) lockstep: Option<LockstepOptions>,
}

/// Lock-step with external controllers: after publishing tick k, wait for the command of every
/// named actuator stamped for tick k + `delay_ticks`, then step on, as fast as the loop goes.
#[derive(Debug, Clone)]
pub struct LockstepOptions {
    /// Mount names whose actuator commands are waited for.
    pub actuators: Vec<String>,
    /// At least 1: an answer to tick k acts from tick k + `delay_ticks` on.
    pub delay_ticks: u32,
    /// A controller silent this long stops the run with an error naming it, s.
    pub timeout_s: f64,
}

/// A live run's setting that cannot be run.
#[derive(Debug, thiserror::Error)]
pub enum OptionsError {
    #[error("{setting} must be {rule}, got {value}")]
    Setting {
        setting: &'static str,
        value: f64,
        rule: &'static str,
    },
    #[error("the duration: {0}")]
    Duration(#[source] RunError),
    #[error(
        "a real-time factor of {0} needs simulation time: wall-clock stamps cannot run faster or \
         slower than the wall clock"
    )]
    FactorWithoutSimTime(f64),
    #[error("the real-time priority must be 1 to 99 (SCHED_FIFO), got {0}")]
    Priority(i32),
    #[error("at least one excitation topic is needed (the default is `{default}`)", default = crate::msg::topic::EXCITATION_TORQUE)]
    NoExcitationTopics,
    #[error("lock-step needs simulation time: its ticks are not the wall clock's")]
    LockstepOnWallTime,
    #[error("lock-step: name the actuators whose controllers it waits for")]
    NoActuators,
    #[error(
        "lock-step: the delay must be at least 1 tick: an answer to tick k acts from tick k + 1 on"
    )]
    ZeroDelay,
    #[error(
        "lock-step: the delay must be at most {max} ticks (a second at the model's rate), got \
         {delay}"
    )]
    DelayTooLong { delay: u32, max: u32 },
    #[error("lock-step: no mount `{name}` (mounts: {known})")]
    UnknownActuator { name: String, known: String },
}

/// Which setting an [`OptionsError`] is about (so a front end can name its own option for it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LiveSetting {
    StaleTimeout,
    InputLimit,
    ScheduleHorizon,
    RealTimeFactor,
    /// Simulation time rather than the wall clock.
    SimTime,
    Duration,
    Priority,
    ExcitationTopics,
    LockstepActuators,
    LockstepDelay,
    LockstepTimeout,
}

impl OptionsError {
    pub fn setting(&self) -> LiveSetting {
        match self {
            OptionsError::Setting { setting, .. } => match *setting {
                STALE_TIMEOUT => LiveSetting::StaleTimeout,
                INPUT_LIMIT => LiveSetting::InputLimit,
                SCHEDULE_HORIZON => LiveSetting::ScheduleHorizon,
                LOCKSTEP_TIMEOUT => LiveSetting::LockstepTimeout,
                _ => LiveSetting::RealTimeFactor,
            },
            OptionsError::Duration(_) => LiveSetting::Duration,
            OptionsError::FactorWithoutSimTime(_) | OptionsError::LockstepOnWallTime => {
                LiveSetting::SimTime
            }
            OptionsError::Priority(_) => LiveSetting::Priority,
            OptionsError::NoExcitationTopics => LiveSetting::ExcitationTopics,
            OptionsError::NoActuators | OptionsError::UnknownActuator { .. } => {
                LiveSetting::LockstepActuators
            }
            OptionsError::ZeroDelay | OptionsError::DelayTooLong { .. } => {
                LiveSetting::LockstepDelay
            }
        }
    }
}

const REAL_TIME_FACTOR: &str = "the real-time factor";
const LOCKSTEP_TIMEOUT: &str = "the lock-step timeout (s)";

impl<'a> LiveOptions<'a> {
    /// The settings of `mountsim run` with no options: the rapier engine with the configuration's
    /// substeps, until stopped, not recorded, domain 0, node `mount_sim` without a namespace, the
    /// built-in excitation beside `/excitation/torque`, wall-clock stamps.
    pub fn builder(config: &'a Config) -> LiveOptionsBuilder<'a> {
        LiveOptionsBuilder {
            options: LiveOptions {
                config,
                engine: EngineKind::Rapier,
                substeps: Some(config.simulation.substeps),
                duration_s: None,
                record: None,
                overwrite: false,
                domain_id: 0,
                namespace: String::new(),
                node_name: "mount_sim".into(),
                excitation_topics: vec![crate::msg::topic::EXCITATION_TORQUE.into()],
                stale_timeout_s: rig::DEFAULT_STALE_TIMEOUT_S,
                input_limit: rig::DEFAULT_INPUT_LIMIT,
                schedule_horizon_s: rig::DEFAULT_SCHEDULE_HORIZON_S,
                rt_priority: None,
                builtin_excitation: true,
                per_mount_topics: false,
                sim_time: false,
                real_time_factor: 1.0,
                lockstep: None,
            },
        }
    }

    pub fn config(&self) -> &'a Config {
        self.config
    }
}

/// Builds [`LiveOptions`]; [`LiveOptionsBuilder::build`] checks them all at once.
#[derive(Debug, Clone)]
pub struct LiveOptionsBuilder<'a> {
    options: LiveOptions<'a>,
}

impl<'a> LiveOptionsBuilder<'a> {
    /// The engine, and its substeps (`None` chooses enough for the highest mode).
    pub fn engine(mut self, engine: EngineKind, substeps: Option<u32>) -> Self {
        self.options.engine = engine;
        self.options.substeps = substeps;
        self
    }

    /// Stops after `seconds` of ticks (`None`: until stopped).
    pub fn duration_s(mut self, seconds: Option<f64>) -> Self {
        self.options.duration_s = seconds;
        self
    }

    /// Records the run as a rosbag2 bag in `dir`, replacing a bag there when `overwrite`.
    pub fn record(mut self, dir: Option<&'a Path>, overwrite: bool) -> Self {
        self.options.record = dir;
        self.options.overwrite = overwrite;
        self
    }

    pub fn domain_id(mut self, domain_id: u16) -> Self {
        self.options.domain_id = domain_id;
        self
    }

    /// Prefix of every topic, e.g. `/rig1`.
    pub fn namespace(mut self, namespace: impl Into<String>) -> Self {
        self.options.namespace = namespace.into();
        self
    }

    pub fn node_name(mut self, name: impl Into<String>) -> Self {
        self.options.node_name = name.into();
        self
    }

    /// The excitation input topics, summed.
    pub fn excitation_topics(mut self, topics: Vec<String>) -> Self {
        self.options.excitation_topics = topics;
        self
    }

    /// An input not refreshed for this long is released to zero, s (> 0).
    pub fn stale_timeout_s(mut self, seconds: f64) -> Self {
        self.options.stale_timeout_s = seconds;
        self
    }

    /// Inputs with any component beyond this magnitude are rejected, N and N·m (> 0).
    pub fn input_limit(mut self, limit: f64) -> Self {
        self.options.input_limit = limit;
        self
    }

    /// Inputs stamped up to this far ahead wait for their tick, s (≥ 0).
    pub fn schedule_horizon_s(mut self, seconds: f64) -> Self {
        self.options.schedule_horizon_s = seconds;
        self
    }

    /// The tick thread's SCHED_FIFO priority (1–99) when permitted; `None` runs it ordinary.
    pub fn rt_priority(mut self, priority: Option<i32>) -> Self {
        self.options.rt_priority = priority;
        self
    }

    /// Whether the configured excitation runs beside the input topics (default: yes).
    pub fn builtin_excitation(mut self, on: bool) -> Self {
        self.options.builtin_excitation = on;
        self
    }

    /// One `/mount/<name>/force` topic per mount instead of one `/mount/force`.
    pub fn per_mount_topics(mut self, on: bool) -> Self {
        self.options.per_mount_topics = on;
        self
    }

    /// Simulation time from 0, published on `/clock`, at `real_time_factor` simulated seconds
    /// per wall-clock second.
    pub fn sim_time(mut self, real_time_factor: f64) -> Self {
        self.options.sim_time = true;
        self.options.real_time_factor = real_time_factor;
        self
    }

    /// Wall-clock stamps at `real_time_factor` (only 1 is valid; the default).
    pub fn wall_time(mut self, real_time_factor: f64) -> Self {
        self.options.sim_time = false;
        self.options.real_time_factor = real_time_factor;
        self
    }

    /// Lock-step with external controllers; it runs on simulation time.
    pub fn lockstep(mut self, lockstep: Option<LockstepOptions>) -> Self {
        if lockstep.is_some() {
            self.options.sim_time = true;
        }
        self.options.lockstep = lockstep;
        self
    }

    /// The options, or the first setting that cannot be run.
    pub fn build(self) -> Result<LiveOptions<'a>, OptionsError> {
        let o = self.options;
        // The rig's own settings, checked as the rig checks them.
        if let Err(EngineError::Setting {
            setting,
            value,
            rule,
        }) = check_input_settings(o.stale_timeout_s, o.schedule_horizon_s, o.input_limit)
        {
            return Err(OptionsError::Setting {
                setting,
                value,
                rule,
            });
        }
        const POSITIVE: &str = "a positive number";
        let mut settings = vec![(
            REAL_TIME_FACTOR,
            o.real_time_factor,
            o.real_time_factor > 0.0,
            POSITIVE,
        )];
        if let Some(l) = &o.lockstep {
            settings.push((LOCKSTEP_TIMEOUT, l.timeout_s, l.timeout_s > 0.0, POSITIVE));
        }
        for (setting, value, ok, rule) in settings {
            if !(value.is_finite() && ok) {
                return Err(OptionsError::Setting {
                    setting,
                    value,
                    rule,
                });
            }
        }
        if let Some(d) = o.duration_s {
            crate::run::ticks_for(d, o.config.simulation.rate_hz)
                .map_err(OptionsError::Duration)?;
        }
        if !o.sim_time && o.real_time_factor != 1.0 {
            return Err(OptionsError::FactorWithoutSimTime(o.real_time_factor));
        }
        if let Some(p) = o.rt_priority {
            if !(1..=99).contains(&p) {
                return Err(OptionsError::Priority(p));
            }
        }
        if o.excitation_topics.is_empty() {
            return Err(OptionsError::NoExcitationTopics);
        }
        if let Some(l) = &o.lockstep {
            if !o.sim_time {
                return Err(OptionsError::LockstepOnWallTime);
            }
            if l.actuators.is_empty() {
                return Err(OptionsError::NoActuators);
            }
            if l.delay_ticks == 0 {
                return Err(OptionsError::ZeroDelay);
            }
            let max = crate::rig::control::max_delay_ticks(o.config.simulation.rate_hz);
            if l.delay_ticks > max {
                return Err(OptionsError::DelayTooLong {
                    delay: l.delay_ticks,
                    max,
                });
            }
            for name in &l.actuators {
                if !o.config.mounts.iter().any(|m| &m.name == name) {
                    let known: Vec<&str> =
                        o.config.mounts.iter().map(|m| m.name.as_str()).collect();
                    return Err(OptionsError::UnknownActuator {
                        name: name.clone(),
                        known: known.join(", "),
                    });
                }
            }
        }
        Ok(o)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b0() -> Config {
        crate::config::builtin("b0").unwrap().unwrap()
    }

    fn lockstep(actuators: &[&str], delay_ticks: u32, timeout_s: f64) -> Option<LockstepOptions> {
        Some(LockstepOptions {
            actuators: actuators.iter().map(|s| s.to_string()).collect(),
            delay_ticks,
            timeout_s,
        })
    }

    #[test]
    fn the_defaults_build_and_lockstep_runs_on_simulation_time() {
        let config = b0();
        let o = LiveOptions::builder(&config).build().unwrap();
        assert!(!o.sim_time && o.real_time_factor == 1.0 && o.lockstep.is_none());
        let o = LiveOptions::builder(&config)
            .lockstep(lockstep(&["mount_2"], 1, 1.0))
            .build()
            .unwrap();
        assert!(o.sim_time);
    }

    #[test]
    fn each_bad_setting_is_named() {
        let config = b0();
        let b = || LiveOptions::builder(&config);
        let cases: Vec<(LiveOptionsBuilder<'_>, &str)> = vec![
            (b().stale_timeout_s(0.0), "stale timeout"),
            (b().stale_timeout_s(f64::NAN), "stale timeout"),
            (b().input_limit(-1.0), "input limit"),
            (b().input_limit(f64::INFINITY), "input limit"),
            (b().schedule_horizon_s(-0.1), "schedule horizon"),
            (b().sim_time(0.0), "real-time factor"),
            (b().sim_time(f64::NAN), "real-time factor"),
            (b().wall_time(2.0), "needs simulation time"),
            (
                b().lockstep(lockstep(&["mount_2"], 1, 1.0)).wall_time(1.0),
                "needs simulation time",
            ),
            (b().duration_s(Some(0.0)), "duration"),
            (b().duration_s(Some(f64::NAN)), "duration"),
            (b().rt_priority(Some(0)), "priority"),
            (b().rt_priority(Some(100)), "priority"),
            (b().excitation_topics(Vec::new()), "excitation topic"),
            (b().lockstep(lockstep(&[], 1, 1.0)), "name the actuators"),
            (
                b().lockstep(lockstep(&["mount_2"], 0, 1.0)),
                "at least 1 tick",
            ),
            (
                b().lockstep(lockstep(&["mount_2"], 1, 0.0)),
                "lock-step timeout",
            ),
            (
                b().lockstep(lockstep(&["mount_9"], 1, 1.0)),
                "no mount `mount_9`",
            ),
        ];
        for (builder, what) in cases {
            let e = builder.build().expect_err(what);
            assert!(e.to_string().contains(what), "{what}: {e}");
            let named = match e.setting() {
                LiveSetting::StaleTimeout => "stale timeout",
                LiveSetting::InputLimit => "input limit",
                LiveSetting::ScheduleHorizon => "schedule horizon",
                LiveSetting::RealTimeFactor => "real-time factor",
                LiveSetting::SimTime => "needs simulation time",
                LiveSetting::Duration => "duration",
                LiveSetting::Priority => "priority",
                LiveSetting::ExcitationTopics => "excitation topic",
                LiveSetting::LockstepActuators => "lock-step: ",
                LiveSetting::LockstepDelay => "delay",
                LiveSetting::LockstepTimeout => "lock-step timeout",
            };
            assert!(e.to_string().contains(named), "{e:?} is about {named}");
        }
        // The horizon may be 0: inputs then act at once.
        b().schedule_horizon_s(0.0).build().unwrap();
    }
}
