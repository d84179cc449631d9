//! The library's modules in layers: each uses only those before it in [`LAYERS`], so that the
//! physics builds without DDS and the workspace's crates are cut along these lines. Between
//! crates the compiler holds the order (`crates/model` cannot name what is above it); within a
//! crate this reads the sources: every `crate::<module>` a module names (in paths and
//! `use crate::{…}` lists, outside comments and its tests) must come earlier.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

/// The source folders of the library's crates, bottom first: `crates/model` (from `file` to
/// `linear`), `crates/plant` (from `histogram` to `rig`), `crates/bag` (from `msg` to `run`),
/// `crates/analysis` (from `spectrum` to `design`) and `crates/mountsim` (`ros`, and the
/// re-exports). The binary (`src`: `main`, `cli`) stands above them all.
const ROOTS: &[&str] = &[
    "crates/model/src",
    "crates/plant/src",
    "crates/bag/src",
    "crates/analysis/src",
    "crates/mountsim/src",
];

/// The workspace's crates, bottom first: each may depend only on those before it.
const CRATES: &[&str] = &[
    "mountsim-model",
    "mountsim-plant",
    "mountsim-bag",
    "mountsim-analysis",
    // The Python package: over the layers below the node, never over the node itself.
    "mountsim-python",
    "mountsim",
    "mountsim-cli",
];

/// DDS: only the node's crate and the binary build with it.
const DDS: &[&str] = &["ros2-client", "rustdds"];
/// The command line's own crates: only the binary builds with them.
const COMMAND_LINE: &[&str] = &["clap", "anyhow", "indicatif", "signal-hook"];
/// The recordings' formats: the physics builds without them.
const RECORDING: &[&str] = &["mcap", "rusqlite"];

/// What each crate must build without, however deep the dependency, and what it must not
/// depend on itself.
fn forbidden(krate: &str) -> (Vec<&'static str>, Vec<&'static str>) {
    match krate {
        "mountsim-model" | "mountsim-plant" => ([DDS, COMMAND_LINE, RECORDING].concat(), vec![]),
        "mountsim-bag" | "mountsim-analysis" | "mountsim-python" => {
            ([DDS, COMMAND_LINE].concat(), vec![])
        }
        // ros2-client itself depends on clap (for its examples): the node's crate only
        // promises not to use the command line's crates itself.
        "mountsim" => (vec![], COMMAND_LINE.to_vec()),
        _ => (vec![], vec![]),
    }
}

/// Bottom first. A module may use any module before it.
const LAYERS: &[&str] = &[
    "file",
    "json",
    "signal",
    "config",
    "model",
    "sensor",
    "linear",
    "histogram",
    "excitation",
    "engine",
    "rig",
    "msg",
    "bag",
    "run",
    "spectrum",
    "report",
    "design",
    "ros",
];

/// The source of a module (its file, or every file under its folder) without comments and
/// without what follows its first `#[cfg(test)]` in each file.
fn sources(module: &Path) -> Vec<(String, String)> {
    let files = if module.is_dir() {
        let mut files = Vec::new();
        let mut dirs = vec![module.to_path_buf()];
        while let Some(dir) = dirs.pop() {
            for entry in fs::read_dir(&dir).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    dirs.push(path);
                } else if path.extension().is_some_and(|e| e == "rs") {
                    files.push(path);
                }
            }
        }
        files
    } else {
        vec![module.to_path_buf()]
    };
    files
        .into_iter()
        .map(|f| {
            let text = fs::read_to_string(&f).unwrap();
            let code = text.split("#[cfg(test)]").next().unwrap_or_default();
            let code: String = code
                .lines()
                .map(|l| l.split("//").next().unwrap_or_default())
                .collect::<Vec<_>>()
                .join("\n");
            (f.display().to_string(), code)
        })
        .collect()
}

/// The top-level modules `code` names through `crate::`.
fn uses(code: &str) -> Vec<String> {
    let mut found = Vec::new();
    let mut rest = code;
    while let Some(at) = rest.find("crate::") {
        rest = &rest[at + "crate::".len()..];
        if let Some(list) = rest.strip_prefix('{') {
            // `use crate::{a, b::c, d::{e, f}}`: the first segment of each top-level item.
            let (mut depth, mut item, mut items) = (0, String::new(), Vec::new());
            for c in list.chars() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => items.push(std::mem::take(&mut item)),
                    _ => item.push(c),
                }
            }
            items.push(item);
            found.extend(items.iter().map(|i| first_segment(i.trim())));
        } else {
            found.push(first_segment(rest));
        }
    }
    found
}

fn first_segment(path: &str) -> String {
    path.chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect()
}

#[test]
fn every_module_uses_only_the_layers_below_it() {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    let rank: BTreeMap<&str, usize> = LAYERS.iter().enumerate().map(|(i, m)| (*m, i)).collect();
    // Every library module is placed.
    let mut found = BTreeMap::new();
    for root in ROOTS {
        for entry in fs::read_dir(here.join(root)).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            let module = name.trim_end_matches(".rs").to_string();
            if module != "lib" {
                assert!(
                    rank.contains_key(module.as_str()),
                    "{root}/{name} is in no layer of LAYERS"
                );
                found.insert(module, path);
            }
        }
    }
    let mut upward = Vec::new();
    for (i, module) in LAYERS.iter().enumerate() {
        let path = &found[*module];
        for (file, code) in sources(path) {
            for used in uses(&code) {
                if let Some(&j) = rank.get(used.as_str()) {
                    if j > i {
                        upward.push(format!("{file}: {module} uses {used}"));
                    }
                }
            }
        }
    }
    upward.sort();
    upward.dedup();
    assert!(
        upward.is_empty(),
        "modules using a layer above their own:\n{}",
        upward.join("\n")
    );
}

#[test]
fn the_scan_sees_paths_and_use_lists() {
    let code = "use crate::config::Config;\nuse crate::{engine::{Sample, X}, rig};\nlet t = crate::ros::node::f();";
    assert_eq!(uses(code), ["config", "engine", "rig", "ros"]);
}

/// The crate graph as cargo resolves it: for each package name, the names of what it needs to
/// build (normal and build dependencies, not dev).
fn crate_graph() -> BTreeMap<String, Vec<String>> {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    // This machine's platform only: the others' dependencies may not be downloaded.
    let rustc = std::process::Command::new("rustc")
        .arg("-vV")
        .output()
        .unwrap();
    let rustc = String::from_utf8(rustc.stdout).unwrap();
    let host = rustc
        .lines()
        .find_map(|l| l.strip_prefix("host: "))
        .expect("rustc -vV names the host");
    let out = std::process::Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--offline"])
        .args(["--filter-platform", host])
        .current_dir(here)
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let name_of: BTreeMap<&str, &str> = meta["packages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p["id"].as_str().unwrap(), p["name"].as_str().unwrap()))
        .collect();
    let mut graph = BTreeMap::new();
    for node in meta["resolve"]["nodes"].as_array().unwrap() {
        let deps = node["deps"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|d| {
                d["dep_kinds"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|k| k["kind"].as_str() != Some("dev"))
            })
            .map(|d| name_of[d["pkg"].as_str().unwrap()].to_string())
            .collect();
        graph.insert(name_of[node["id"].as_str().unwrap()].to_string(), deps);
    }
    graph
}

#[test]
fn every_crate_depends_only_on_those_below_it_and_builds_without_what_is_above_it() {
    let graph = crate_graph();
    let rank: BTreeMap<&str, usize> = CRATES.iter().enumerate().map(|(i, c)| (*c, i)).collect();
    let members = |name: &str| -> Vec<String> {
        graph[name]
            .iter()
            .filter(|d| rank.contains_key(d.as_str()))
            .cloned()
            .collect()
    };
    let mut upward = Vec::new();
    for (i, krate) in CRATES.iter().enumerate() {
        for dep in members(krate) {
            if rank[dep.as_str()] >= i {
                upward.push(format!("{krate} -> {dep}"));
            }
        }
    }
    assert!(
        upward.is_empty(),
        "crates depending on their own layer or one above: {upward:?}"
    );
    for krate in CRATES {
        let (mut seen, mut todo) = (std::collections::BTreeSet::new(), vec![krate.to_string()]);
        while let Some(name) = todo.pop() {
            if seen.insert(name.clone()) {
                todo.extend(graph[&name].iter().cloned());
            }
        }
        let (deep, direct) = forbidden(krate);
        let built: Vec<_> = deep.into_iter().filter(|c| seen.contains(*c)).collect();
        assert!(built.is_empty(), "{krate} builds with {built:?}");
        let named: Vec<_> = direct
            .into_iter()
            .filter(|c| graph[*krate].iter().any(|d| d == c))
            .collect();
        assert!(named.is_empty(), "{krate} depends on {named:?}");
    }
    // The scan above looked at the real graph: the library and the Python package stand on
    // every layer below the node, the binary on the library alone.
    let mut layers = CRATES[..CRATES.len() - 3].to_vec();
    layers.sort();
    assert_eq!(members("mountsim"), layers);
    assert_eq!(members("mountsim-python"), layers);
    assert_eq!(members("mountsim-cli"), ["mountsim"]);
    assert!(graph["mountsim"].iter().any(|d| d == "ros2-client"));
    assert!(graph["mountsim-cli"].iter().any(|d| d == "clap"));
}
