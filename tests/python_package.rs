//! The Python package (`python/`) is built alone, by maturin, after the Rust tests compiled the
//! workspace. Cargo resolves a build's features from the packages it builds: every dependency the
//! package shares with the workspace must come with the workspace's features, or that build
//! compiles it, and all above it, again (37 crates and 4 minutes of `.ci/test`, rapier among
//! them). python/Cargo.toml lists what the rest of the workspace turns on; this says when that
//! list no longer matches as far as `cargo tree` tells: it shows a package's build-script and
//! library uses as one, so a difference between those two (`either`'s default features were
//! one, found in the fingerprints of a fresh-clone run) is for python/Cargo.toml's comments.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Each package in a build's graph (`name version`) with its features, as `cargo tree` resolves them.
fn features(selection: &[&str]) -> BTreeMap<String, BTreeSet<String>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .args([
            "tree",
            "--offline",
            "-e",
            "normal,build,dev",
            "--prefix",
            "none",
        ])
        .args(["-f", "{p} [{f}]"])
        .args(selection)
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")))
        .output()
        .expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for line in String::from_utf8(out.stdout).unwrap().lines() {
        // A package seen before is marked, not repeated.
        let line = line.trim_end_matches(" (*)");
        let Some((package, features)) = line.rsplit_once(" [") else {
            continue;
        };
        let mut words = package.split_whitespace();
        let (Some(name), Some(version)) = (words.next(), words.next()) else {
            continue;
        };
        graph
            .entry(format!("{name} {version}"))
            .or_default()
            .extend(
                features
                    .trim_end_matches(']')
                    .split(',')
                    .filter(|f| !f.is_empty())
                    .map(str::to_string),
            );
    }
    graph
}

#[test]
fn the_python_package_alone_builds_its_dependencies_as_the_workspace_does() {
    let alone = features(&["-p", "mountsim-python"]);
    let workspace = features(&["--workspace", "--exclude", "mountsim-python"]);
    assert!(
        alone.keys().any(|k| k.starts_with("rapier3d-f64 ")),
        "the package's graph holds the physics: {:?}",
        alone.keys().take(5).collect::<Vec<_>>()
    );
    let differ: Vec<String> = alone
        .iter()
        .filter_map(|(package, own)| {
            let theirs = workspace.get(package)?;
            (own != theirs).then(|| {
                let missing: Vec<_> = theirs.difference(own).collect();
                let extra: Vec<_> = own.difference(theirs).collect();
                format!("{package}: the workspace adds {missing:?}, the package alone {extra:?}")
            })
        })
        .collect();
    assert!(
        differ.is_empty(),
        "add these features to python/Cargo.toml's list (or drop them from it):\n{}",
        differ.join("\n")
    );
}
