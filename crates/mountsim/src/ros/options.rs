//! What a live run is asked to do: the settings the node runs with and declares as parameters.

use crate::config::Config;
use crate::engine::EngineKind;
use std::path::Path;

/// Settings of a live run.
#[derive(Debug, Clone)]
pub struct LiveOptions<'a> {
    pub config: &'a Config,
    pub engine: EngineKind,
    pub substeps: Option<u32>,
    /// Stop after this long; `None` runs until SIGINT/SIGTERM.
    pub duration_s: Option<f64>,
    pub record: Option<&'a Path>,
    pub overwrite: bool,
    pub domain_id: u16,
    /// Prefix of every topic, e.g. `/rig1` (empty: none).
    pub namespace: String,
    pub node_name: String,
    /// Excitation input topics, summed (default `/excitation/torque`).
    pub excitation_topics: Vec<String>,
    /// An input not refreshed for this long is released to zero, s.
    pub stale_timeout_s: f64,
    /// Inputs with any component beyond this magnitude are rejected (N, N·m).
    pub input_limit: f64,
    /// Inputs stamped up to this far ahead of the current tick wait for their tick, s.
    pub schedule_horizon_s: f64,
    /// SCHED_FIFO priority for the tick thread (and locked memory), when permitted; the publisher
    /// and the inputs run one below it.
    pub rt_priority: Option<i32>,
    /// Run the configured excitation as well as the input topics (repeating it).
    pub builtin_excitation: bool,
    /// Publish `/mount/<name>/force` per mount instead of one `/mount/force`.
    pub per_mount_topics: bool,
    /// Stamp with simulation time (from 0) and publish it on `/clock`.
    pub sim_time: bool,
    /// Simulated seconds per wall-clock second (only with `sim_time`; 1 otherwise).
    pub real_time_factor: f64,
    /// Step in lock-step with external controllers instead of on the clock (needs `sim_time`).
    pub lockstep: Option<LockstepOptions>,
}

/// Lock-step with external controllers: after publishing tick k, wait for the command of every
/// named actuator stamped for tick k + `delay_ticks`, then step on, as fast as the loop goes.
#[derive(Debug, Clone)]
pub struct LockstepOptions {
    /// Mount names whose actuator commands are waited for.
    pub actuators: Vec<String>,
    pub delay_ticks: u32,
    /// A controller silent this long stops the run with an error naming it, s.
    pub timeout_s: f64,
}
