//! The workspace's rules, checked from `cargo metadata` (no build, no
//! network): dependencies point one way between the workspace's crates,
//! one version each of wgpu, naga, burn, egui and eframe is in the lock,
//! burn and the viewer stack stay in their layers, and binary-only crates
//! (clap, anyhow, indicatif, tracing-subscriber) are never unconditional
//! dependencies of a library crate: they sit behind its `cli` feature,
//! which its binaries require, so the wasm page and other library users do
//! not compile them. `deny.toml` states the same rules for cargo-deny.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;
use std::sync::OnceLock;

use serde_json::Value;

fn root() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The workspace's own packages and their declared dependencies
/// (`cargo metadata --no-deps`: nothing is resolved or downloaded), once
/// per test run.
fn metadata() -> &'static Value {
    static META: OnceLock<Value> = OnceLock::new();
    META.get_or_init(|| {
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let out = Command::new(cargo)
            .args([
                "metadata",
                "--format-version",
                "1",
                "--no-deps",
                "--offline",
            ])
            .arg("--manifest-path")
            .arg(root().join("Cargo.toml"))
            .output()
            .expect("cargo metadata runs");
        assert!(
            out.status.success(),
            "cargo metadata failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON")
    })
}

/// (name, version) of every package in Cargo.lock.
fn locked_packages() -> Vec<(String, String)> {
    let lock = std::fs::read_to_string(root().join("Cargo.lock")).expect("Cargo.lock");
    let mut out = Vec::new();
    let mut name = None;
    for line in lock.lines() {
        if let Some(n) = line.strip_prefix("name = ") {
            name = Some(n.trim_matches('"').to_string());
        } else if let (Some(v), Some(n)) = (line.strip_prefix("version = "), name.take()) {
            out.push((n, v.trim_matches('"').to_string()));
        }
    }
    out
}

/// (name, normal deps (name, optional)) of the workspace's crates.
fn workspace(meta: &Value) -> BTreeMap<String, Vec<(String, bool)>> {
    let members: BTreeSet<&str> = meta["workspace_members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    meta["packages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| members.contains(p["id"].as_str().unwrap()))
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|d| d["kind"].is_null())
                .map(|d| {
                    (
                        d["name"].as_str().unwrap().to_string(),
                        d["optional"].as_bool().unwrap_or(false),
                    )
                })
                .collect();
            (p["name"].as_str().unwrap().to_string(), deps)
        })
        .collect()
}

/// The layers, lowest first: a crate may depend on the workspace crates
/// listed for it and on nothing else of the workspace.
const LAYERS: &[(&str, &[&str])] = &[
    ("unif-core", &[]),
    ("unif-mesh", &["unif-core"]),
    ("unif-data", &["unif-core", "unif-mesh"]),
    ("unif-train", &["unif-core", "unif-mesh", "unif-data"]),
    ("unif-gpu", &["unif-core", "unif-mesh"]),
    (
        "unif-eval",
        &[
            "unif-core",
            "unif-mesh",
            "unif-data",
            "unif-train",
            "unif-gpu",
        ],
    ),
    (
        "unif-viewer",
        &["unif-core", "unif-mesh", "unif-data", "unif-gpu"],
    ),
    (
        "unif-web",
        &[
            "unif-core",
            "unif-mesh",
            "unif-data",
            "unif-gpu",
            "unif-viewer",
        ],
    ),
    (
        "unif-cli",
        &["unif-core", "unif-mesh", "unif-data", "unif-gpu"],
    ),
    (
        "unif-conformance",
        &["unif-core", "unif-mesh", "unif-gpu", "unif-train"],
    ),
];

#[test]
fn dependencies_point_one_way() {
    let ws = workspace(metadata());
    let known: BTreeSet<&str> = LAYERS.iter().map(|l| l.0).collect();
    for name in ws.keys() {
        assert!(
            known.contains(name.as_str()),
            "{name} is not in LAYERS: place it in a layer"
        );
    }
    for (name, allowed) in LAYERS {
        let deps = ws
            .get(*name)
            .unwrap_or_else(|| panic!("{name} is not in the workspace"));
        for (d, _) in deps {
            if known.contains(d.as_str()) {
                assert!(
                    allowed.contains(&d.as_str()),
                    "{name} depends on {d}, a crate of its own layer or above"
                );
            }
        }
    }
}

#[test]
fn binary_only_crates_stay_out_of_libraries() {
    let ws = workspace(metadata());
    // unif-cli is the `unif` binary's crate and unif-conformance holds
    // only checks: neither is a library anyone builds on.
    for (name, deps) in &ws {
        if name == "unif-cli" || name == "unif-conformance" {
            continue;
        }
        for (d, optional) in deps {
            if ["clap", "anyhow", "indicatif", "tracing-subscriber"].contains(&d.as_str()) {
                assert!(
                    *optional,
                    "{name} depends on {d} unconditionally; put it behind the `cli` feature"
                );
            }
        }
    }
}

#[test]
fn burn_and_the_viewer_stack_stay_in_their_layers() {
    let ws = workspace(metadata());
    for (name, deps) in &ws {
        for (d, _) in deps {
            if d == "burn" || d == "burn-flex" {
                assert!(
                    ["unif-train", "unif-eval", "unif-conformance"].contains(&name.as_str()),
                    "{name} depends on {d}: burn belongs to training"
                );
            }
            if d == "eframe" || d == "egui" {
                assert!(
                    ["unif-viewer", "unif-web"].contains(&name.as_str()),
                    "{name} depends on {d}: the UI belongs to the apps"
                );
            }
        }
    }
}

#[test]
fn one_version_of_wgpu_burn_and_egui() {
    let mut versions: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (name, version) in locked_packages() {
        if ["wgpu", "naga", "burn", "egui", "eframe"].contains(&name.as_str()) {
            versions.entry(name).or_default().insert(version);
        }
    }
    for name in ["wgpu", "naga", "burn", "egui", "eframe"] {
        let v = versions
            .get(name)
            .unwrap_or_else(|| panic!("{name} is not in the lock"));
        assert_eq!(v.len(), 1, "{name} in several versions: {v:?}");
    }
}
