//! The node's ROS parameters, as `ros2 param list/get/set /mount_sim` sees them (ros2-client
//! serves the `rcl_interfaces` parameter services).
//!
//! Its settings are declared read-only: they are fixed when the node starts, and a set is refused
//! with the reason. Three make sense while it runs and are writable, with range checks:
//! `excitation.enabled`, `excitation.scale` (the built-in excitation's on/off and amplitude) and
//! `load_cells.noise` (the load cells' white noise on/off). The tick reads them through
//! [`RuntimeControls`]: atomics, so the real-time thread never locks or waits for a parameter.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use ros2_client::parameters::{NumericRange, ParameterDescriptor, ParameterType};
use ros2_client::{NodeOptions, ParameterValue};

use super::options::LiveOptions;

pub const EXCITATION_ENABLED: &str = "excitation.enabled";
pub const EXCITATION_SCALE: &str = "excitation.scale";
pub const LOAD_CELL_NOISE: &str = "load_cells.noise";

/// The largest `excitation.scale`: beyond it the built-in excitation leaves the small motion the
/// exact model rests on for every built-in model.
pub const MAX_EXCITATION_SCALE: f64 = 100.0;

/// What the writable parameters change, read by the tick once per tick.
#[derive(Debug)]
pub struct RuntimeControls {
    excitation_enabled: AtomicBool,
    /// f64 bits.
    excitation_scale: AtomicU64,
    load_cell_noise: AtomicBool,
}

impl RuntimeControls {
    pub fn new(excitation_enabled: bool) -> RuntimeControls {
        RuntimeControls {
            excitation_enabled: AtomicBool::new(excitation_enabled),
            excitation_scale: AtomicU64::new(1.0f64.to_bits()),
            load_cell_noise: AtomicBool::new(true),
        }
    }

    /// The factor on the built-in excitation: its scale, or 0 while it is off.
    pub fn excitation_gain(&self) -> f64 {
        if self.excitation_enabled.load(Ordering::Relaxed) {
            f64::from_bits(self.excitation_scale.load(Ordering::Relaxed))
        } else {
            0.0
        }
    }

    pub fn load_cell_noise(&self) -> bool {
        self.load_cell_noise.load(Ordering::Relaxed)
    }

    /// Applies a value [`check`] accepted.
    fn apply(&self, name: &str, value: &ParameterValue) {
        match (name, value) {
            (EXCITATION_ENABLED, ParameterValue::Boolean(on)) => {
                self.excitation_enabled.store(*on, Ordering::Relaxed)
            }
            (EXCITATION_SCALE, ParameterValue::Double(s)) => {
                self.excitation_scale.store(s.to_bits(), Ordering::Relaxed)
            }
            (LOAD_CELL_NOISE, ParameterValue::Boolean(on)) => {
                self.load_cell_noise.store(*on, Ordering::Relaxed)
            }
            _ => {}
        }
    }
}

/// Why a parameter may not take a value (the reason a parameter client shows).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParameterRefusal {
    #[error("`{name}` is a boolean (true or false), not {value:?}")]
    NotABoolean { name: String, value: ParameterValue },
    #[error(
        "`{name}` must be a number from 0 to {max}, got {0}",
        name = EXCITATION_SCALE,
        max = MAX_EXCITATION_SCALE
    )]
    ScaleOutOfRange(f64),
    #[error("`{name}` is a floating-point number (e.g. 0.5), not {0:?}", name = EXCITATION_SCALE)]
    ScaleNotANumber(ParameterValue),
    #[error(
        "`{0}` is read-only: it is fixed when the node starts (set it on the command line or in \
         the configuration and start the node again)"
    )]
    ReadOnly(String),
}

/// Whether `value` may be set for `name`, and if not, why.
pub fn check(name: &str, value: &ParameterValue) -> Result<(), ParameterRefusal> {
    match (name, value) {
        (EXCITATION_ENABLED | LOAD_CELL_NOISE, ParameterValue::Boolean(_)) => Ok(()),
        (EXCITATION_ENABLED | LOAD_CELL_NOISE, other) => Err(ParameterRefusal::NotABoolean {
            name: name.into(),
            value: other.clone(),
        }),
        (EXCITATION_SCALE, ParameterValue::Double(s))
            if s.is_finite() && (0.0..=MAX_EXCITATION_SCALE).contains(s) =>
        {
            Ok(())
        }
        (EXCITATION_SCALE, ParameterValue::Double(s)) => Err(ParameterRefusal::ScaleOutOfRange(*s)),
        (EXCITATION_SCALE, other) => Err(ParameterRefusal::ScaleNotANumber(other.clone())),
        _ => Err(ParameterRefusal::ReadOnly(name.into())),
    }
}

/// The node's settings as (name, value, what it is), read-only.
fn settings(
    options: &LiveOptions<'_>,
    substeps: Option<u32>,
) -> Vec<(&'static str, ParameterValue, &'static str)> {
    let config = options.config;
    let string = |s: &str| ParameterValue::String(s.to_string());
    let record = options
        .record
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    vec![
        ("model", string(&config.name), "the model simulated"),
        (
            "rate_hz",
            ParameterValue::Double(config.simulation.rate_hz),
            "ticks per second: every sensor topic publishes once a tick",
        ),
        ("engine", string(options.engine.name()), "rapier or linear"),
        (
            "substeps",
            ParameterValue::Integer(substeps.map_or(0, i64::from)),
            "rapier steps per tick (0: the linear engine)",
        ),
        (
            "namespace",
            string(&options.namespace),
            "the namespace of the node and its topics",
        ),
        (
            "excitation_topics",
            ParameterValue::StringArray(options.excitation_topics.clone()),
            "the WrenchStamped topics summed into the drive unit's excitation",
        ),
        (
            "per_mount_topics",
            ParameterValue::Boolean(options.per_mount_topics),
            "whether each mount publishes on /mount/<name>/force",
        ),
        (
            "stale_timeout_s",
            ParameterValue::Double(options.stale_timeout_s),
            "an input silent this long, s, is released to zero",
        ),
        (
            "input_limit",
            ParameterValue::Double(options.input_limit),
            "inputs beyond this magnitude (N, N·m) are refused",
        ),
        (
            "schedule_horizon_s",
            ParameterValue::Double(options.schedule_horizon_s),
            "a command stamped up to this far ahead, s, waits for its tick",
        ),
        (
            "record",
            string(&record),
            "the bag being recorded (empty: none)",
        ),
        (
            "domain_id",
            ParameterValue::Integer(options.domain_id.into()),
            "the DDS domain",
        ),
        (
            "mounts",
            ParameterValue::Integer(config.mounts.len() as i64),
            "how many mounts the model has",
        ),
    ]
}

/// What `ros2 param describe` says of a parameter.
fn descriptor(
    name: &str,
    description: &str,
    read_only: bool,
    range: NumericRange,
) -> ParameterDescriptor {
    ParameterDescriptor {
        name: name.to_string(),
        // The node's value types it (ros2-client fills it in).
        param_type: ParameterType::NotSet,
        description: description.to_string(),
        additional_constraints: if read_only {
            "fixed when the node starts".to_string()
        } else {
            String::new()
        },
        read_only,
        dynamic_typing: false,
        range,
    }
}

/// `node_options` with every parameter declared, the checks above as its validator, and sets
/// applied to `controls`.
pub fn declare(
    node_options: NodeOptions,
    options: &LiveOptions<'_>,
    substeps: Option<u32>,
    controls: &Arc<RuntimeControls>,
) -> NodeOptions {
    let mut fixed = Vec::new();
    let mut node_options = node_options;
    for (name, value, description) in settings(options, substeps) {
        node_options = node_options
            .declare_parameter(name, value.clone())
            .describe_parameter(descriptor(
                name,
                description,
                true,
                NumericRange::NotSpecified,
            ));
        fixed.push((name, value));
    }
    node_options = node_options
        .declare_parameter(
            EXCITATION_ENABLED,
            ParameterValue::Boolean(options.builtin_excitation),
        )
        .describe_parameter(descriptor(
            EXCITATION_ENABLED,
            "the built-in excitation on or off",
            false,
            NumericRange::NotSpecified,
        ))
        .declare_parameter(EXCITATION_SCALE, ParameterValue::Double(1.0))
        .describe_parameter(descriptor(
            EXCITATION_SCALE,
            "factor on the built-in excitation's amplitude",
            false,
            NumericRange::FloatingPointRange {
                from_value: 0.0,
                to_value: MAX_EXCITATION_SCALE,
                step: 0.0,
            },
        ))
        .declare_parameter(LOAD_CELL_NOISE, ParameterValue::Boolean(true))
        .describe_parameter(descriptor(
            LOAD_CELL_NOISE,
            "the load cells' white noise on or off",
            false,
            NumericRange::NotSpecified,
        ));
    if options.sim_time {
        // Its stamps are simulation time, and so is its own clock (what ROS tools read here).
        node_options =
            node_options.declare_parameter("use_sim_time", ParameterValue::Boolean(true));
    }
    // ros2-client validates the declarations too: a read-only setting accepts only the value it
    // was declared with.
    let applied = Arc::clone(controls);
    node_options
        .parameter_validator(Box::new(move |name, value| {
            match fixed.iter().find(|(n, _)| *n == name) {
                Some((_, initial)) if initial == value => Ok(()),
                _ => check(name, value).map_err(|why| why.to_string()),
            }
        }))
        .parameter_set_action(Box::new(move |name, value| {
            applied.apply(name, value);
            Ok(())
        }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writable_parameters_are_range_checked_and_the_rest_is_read_only() {
        assert!(check(EXCITATION_SCALE, &ParameterValue::Double(0.5)).is_ok());
        for bad in [-0.1, 100.5, f64::NAN, f64::INFINITY] {
            let why = check(EXCITATION_SCALE, &ParameterValue::Double(bad)).unwrap_err();
            assert!(matches!(why, ParameterRefusal::ScaleOutOfRange(_)), "{why}");
            assert!(why.to_string().contains("from 0 to 100"), "{why}");
        }
        let why = check(EXCITATION_SCALE, &ParameterValue::Integer(2)).unwrap_err();
        assert!(why.to_string().contains("floating-point"), "{why}");
        assert!(check(LOAD_CELL_NOISE, &ParameterValue::Boolean(false)).is_ok());
        assert!(check(LOAD_CELL_NOISE, &ParameterValue::Double(0.0)).is_err());
        let why = check("rate_hz", &ParameterValue::Double(8000.0)).unwrap_err();
        assert_eq!(why, ParameterRefusal::ReadOnly("rate_hz".into()));
        assert!(why.to_string().contains("read-only"), "{why}");
    }

    #[test]
    fn the_tick_sees_what_was_set() {
        let controls = RuntimeControls::new(true);
        assert_eq!(controls.excitation_gain(), 1.0);
        controls.apply(EXCITATION_SCALE, &ParameterValue::Double(0.25));
        assert_eq!(controls.excitation_gain(), 0.25);
        controls.apply(EXCITATION_ENABLED, &ParameterValue::Boolean(false));
        assert_eq!(controls.excitation_gain(), 0.0);
        controls.apply(LOAD_CELL_NOISE, &ParameterValue::Boolean(false));
        assert!(!controls.load_cell_noise());
    }
}
