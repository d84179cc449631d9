//! The paper's models, compiled into the binary so `mountsim` runs with no file at hand.

use super::{Config, ConfigError};

/// The model used when no configuration is given.
pub const DEFAULT_MODEL: &str = "b0";

const BUILTIN: [(&str, &str); 9] = [
    ("a0", include_str!("../../../../launch_configs/a0.yaml")),
    ("a1", include_str!("../../../../launch_configs/a1.yaml")),
    ("b0", include_str!("../../../../launch_configs/b0.yaml")),
    ("b0h", include_str!("../../../../launch_configs/b0h.yaml")),
    ("b0m", include_str!("../../../../launch_configs/b0m.yaml")),
    ("b1", include_str!("../../../../launch_configs/b1.yaml")),
    ("b2", include_str!("../../../../launch_configs/b2.yaml")),
    ("c0", include_str!("../../../../launch_configs/c0.yaml")),
    ("c1", include_str!("../../../../launch_configs/c1.yaml")),
];

/// Names of the built-in models, in the paper's order.
pub fn builtin_names() -> Vec<&'static str> {
    BUILTIN.iter().map(|(name, _)| *name).collect()
}

/// The built-in model of that name, parsed and validated; `None` for an unknown name.
pub fn builtin(name: &str) -> Option<Result<Config, ConfigError>> {
    BUILTIN
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(n, text)| Config::from_yaml_str(text, &format!("built-in {n}")))
}
