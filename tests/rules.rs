//! The workspace's rules, checked from `cargo metadata` (no build, no
//! network): dependencies point one way between the workspace's crates,
//! one version each of wgpu, naga, burn, egui and eframe is in the lock,
//! burn and the viewer stack stay in their layers, and binary-only crates
//! (clap, anyhow, indicatif, tracing-subscriber) are never unconditional
//! dependencies of a library crate: they sit behind its `cli` feature,
//! which its binaries require, so the wasm page and other library users do
//! not compile them. `deny.toml` states the same rules for cargo-deny.
//! Also: every link and file the Markdown docs name is in the tree (a path
//! from the document, the root, docs/ or a crate; a bare source name such as
//! `fused_kernel.rs` somewhere in it).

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
    // The machine and statistics benchmarks report (no dependencies).
    ("unif-host", &[]),
    ("unif-mesh", &["unif-core", "unif-host"]),
    ("unif-data", &["unif-core", "unif-mesh"]),
    (
        "unif-train",
        &["unif-core", "unif-host", "unif-mesh", "unif-data"],
    ),
    ("unif-gpu", &["unif-core", "unif-host", "unif-mesh"]),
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

/// The project's files: every file below the root, leaving out hidden
/// folders and the top-level folders `.gitignore` names (`/target`,
/// `/runs`, …: build and run outputs), sorted.
fn tree_files() -> Vec<std::path::PathBuf> {
    fn walk(dir: &Path, skip: &BTreeSet<String>, out: &mut Vec<std::path::PathBuf>) {
        let mut entries: Vec<_> = std::fs::read_dir(dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        entries.sort();
        for p in entries {
            let name = p.file_name().unwrap().to_string_lossy();
            if name.starts_with('.') || skip.contains(name.as_ref()) {
                continue;
            }
            if p.is_dir() {
                walk(&p, &BTreeSet::new(), out);
            } else {
                out.push(p);
            }
        }
    }
    let root = root();
    let gitignore = std::fs::read_to_string(root.join(".gitignore")).expect(".gitignore");
    let ignored: BTreeSet<String> = gitignore
        .lines()
        .filter_map(|l| l.trim().strip_prefix('/'))
        .map(|l| l.trim_end_matches('/').to_string())
        .collect();
    let mut out = Vec::new();
    walk(&root, &ignored, &mut out);
    out
}

/// The Markdown links `](target)` of `text` outside code fences that point
/// into the tree (no URL, no bare `#anchor`), anchors cut off.
fn relative_links(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in prose_lines(text) {
        let mut rest = line;
        while let Some(at) = rest.find("](") {
            rest = &rest[at + 2..];
            let Some(end) = rest.find(')') else { break };
            let target = &rest[..end];
            let is_url = ["http://", "https://", "mailto:", "#"]
                .iter()
                .any(|p| target.starts_with(p));
            if !is_url && !target.contains(char::is_whitespace) {
                out.push(target.split('#').next().unwrap().to_string());
            }
        }
    }
    out
}

/// The lines of `text` outside ``` fences.
fn prose_lines(text: &str) -> Vec<&str> {
    let mut fenced = false;
    let mut out = Vec::new();
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
        } else if !fenced {
            out.push(line);
        }
    }
    out
}

/// Inline-code spans of `text` outside fences that could name a file: a
/// test named after its file (`tests/parity.rs::name`) cut to its file, and
/// no span with a space, glob, placeholder or home-relative path in it.
fn path_spans(text: &str) -> Vec<String> {
    let prose = prose_lines(text).join("\n");
    prose
        .split('`')
        .skip(1)
        .step_by(2)
        .map(|s| s.split_once("::").map_or(s, |(file, _)| file))
        .filter(|s| !s.contains(|c: char| c.is_whitespace() || "*<>{}$…~:".contains(c)))
        .map(str::to_string)
        .collect()
}

/// Whether `name` ends in `.ext` after a non-empty stem, `ext` one of `kinds`.
fn has_kind(name: &str, kinds: &[&str]) -> bool {
    name.rsplit_once('.')
        .is_some_and(|(stem, ext)| !stem.is_empty() && kinds.contains(&ext))
}

/// The [`path_spans`] of `text` that name a file of the tree by a relative
/// path (`dir/name.ext`, one of the project's file kinds; nothing under
/// `runs/`, which is where runs write their outputs).
fn file_references(text: &str) -> Vec<String> {
    const KINDS: [&str; 15] = [
        "rs", "md", "txt", "json", "png", "gif", "toml", "sh", "wgsl", "py", "bvh", "unif", "csv",
        "glb", "npz",
    ];
    path_spans(text)
        .into_iter()
        .filter(|s| {
            s.contains('/') && !s.starts_with('/') && !s.starts_with("runs/") && has_kind(s, &KINDS)
        })
        .collect()
}

/// The [`path_spans`] of `text` that name a source file or document by its
/// bare name (`fused_kernel.rs`, `data-format.md`: no folder; Rust, WGSL,
/// shell, Python or Markdown). Other kinds are left out: a bare `log.csv`,
/// `config.toml` or `.unif` names what a run writes or a format, not a file
/// of the tree.
fn bare_source_names(text: &str) -> Vec<String> {
    const KINDS: [&str; 5] = ["rs", "wgsl", "sh", "py", "md"];
    path_spans(text)
        .into_iter()
        .filter(|s| !s.contains('/') && has_kind(s, &KINDS))
        .collect()
}

#[test]
fn the_docs_links_and_file_references_resolve() {
    let root = root();
    let crates: Vec<std::path::PathBuf> = std::fs::read_dir(root.join("crates"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    // Besides the document's own folder, a file named in code resolves
    // from the root, docs/ or one crate (a crate's doc says `tests/parity.rs`).
    let mut bases = vec![root.clone(), root.join("docs")];
    bases.extend(crates);
    // One walk of the tree gives the Markdown files to read and the names a
    // bare source name (`fused_kernel.rs`) must be among: a renamed or
    // removed file leaves the docs' bare names behind too.
    let files = tree_files();
    let names: BTreeSet<String> = files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    let markdown = files
        .iter()
        .filter(|p| p.extension().is_some_and(|x| x == "md"));
    let (mut links, mut refs, mut bare, mut missing) = (0, 0, 0, Vec::new());
    for file in markdown {
        let text = std::fs::read_to_string(file).unwrap();
        let dir = file.parent().unwrap();
        let name = file
            .strip_prefix(&root)
            .unwrap_or(file)
            .display()
            .to_string();
        for target in relative_links(&text) {
            links += 1;
            if !dir.join(&target).exists() {
                missing.push(format!("{name}: link ({target})"));
            }
        }
        for r in file_references(&text) {
            refs += 1;
            if !dir.join(&r).exists() && !bases.iter().any(|b| b.join(&r).exists()) {
                missing.push(format!("{name}: `{r}`"));
            }
        }
        for r in bare_source_names(&text) {
            bare += 1;
            if !names.contains(&r) {
                missing.push(format!("{name}: `{r}` (no file of that name)"));
            }
        }
    }
    // The docs cite well over a hundred files: a parser that finds none
    // would pass vacuously.
    assert!(
        links >= 10 && refs >= 100 && bare >= 20,
        "only {links} links, {refs} file references and {bare} bare source names found"
    );
    assert!(
        missing.is_empty(),
        "{} of {links} links, {refs} file references and {bare} bare source names name nothing in the tree:\n{}",
        missing.len(),
        missing.join("\n")
    );
}

#[test]
fn doc_references_are_found_outside_fences_only() {
    let text = "See [the plot](pictures/a.png#top), [site](https://x.y) and `docs/b.txt`,\n\
                not `a b/c.rs`, `runs/demo/demo.unif` or `crates/*/x.rs`; `t/p.rs::case`.\n\
                ```sh\ncat `docs/c.txt` [x](d.md)\n```\n`e/f.json` [y](g.md)";
    assert_eq!(relative_links(text), ["pictures/a.png", "g.md"]);
    assert_eq!(file_references(text), ["docs/b.txt", "t/p.rs", "e/f.json"]);
    let bare = "`fused.rs::case`, `data-format.md` and `a.wgsl`, not `log.csv`, `.md`,\n\
                `docs/b.md`, `*.rs` or `a b.rs`.\n```\n`c.rs`\n```";
    assert_eq!(
        bare_source_names(bare),
        ["fused.rs", "data-format.md", "a.wgsl"]
    );
}
