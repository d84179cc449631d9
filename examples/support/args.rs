//! What the examples' command lines share: number checks and the test that each explains itself.
//! (Each example includes this file as a module; `examples/support/` is not an example itself.)

#![allow(dead_code)] // Each example uses its own part.

/// A finite number > 0.
pub fn positive(v: &str) -> Result<f64, String> {
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        _ => Err(format!("`{v}` is not a positive number")),
    }
}

/// A finite number ≥ 0.
pub fn non_negative(v: &str) -> Result<f64, String> {
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        _ => Err(format!("`{v}` is not a number ≥ 0")),
    }
}

/// The example's `--help` names `word`, and a mistyped option is refused, not ignored.
#[cfg(test)]
pub fn assert_explains_itself<A: clap::Parser>(word: &str) {
    A::command().debug_assert();
    let mut command = A::command();
    let name = command.get_name().to_string();
    let help = command.render_help().to_string();
    assert!(help.contains(word), "{name} --help: {help}");
    let refused = A::try_parse_from([name.as_str(), "--no-such-option"]);
    assert!(refused.is_err(), "{name} took --no-such-option");
    // The defaults alone make a valid command line.
    if let Err(e) = A::try_parse_from([name.as_str()]) {
        panic!("{name} without arguments: {e}");
    }
}
