//! What `unif-train` does to its run folder across runs: a refused resume
//! changes nothing, only the run's own temporaries are cleaned up, a
//! checkpoint past the asked-for epochs is refused, a cosine schedule is
//! not silently stretched, and a 0-epoch run names no log it did not write.
//! Each run is a tiny model (width 16, 500 points a frame, ~1 s).

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("unif-run-folder-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A tiny config in `dir` (`extra` lines go to `[schedule]`).
fn config(dir: &Path, file: &str, width: usize, schedule: &str) -> PathBuf {
    let p = dir.join(file);
    std::fs::write(
        &p,
        format!(
            "[data]\nkind = \"synthetic_demo\"\n[sampling]\nsurface_points = 200\n\
             near_points = 200\nuniform_points = 100\n[model]\nwidth = {width}\n\
             [schedule]\nepochs = 4\nframes_per_batch = 4\nlr = 2e-3\n{schedule}\n\
             [run]\nname = \"tiny\"\nout_dir = \"run\"\nseed = 0\ncheckpoint_every = 2\n"
        ),
    )
    .unwrap();
    p
}

/// Runs unif-train; (success, stdout, stderr).
fn train(config: &Path, args: &[&str]) -> (bool, String, String) {
    train_in(Path::new("."), config, args)
}

/// Runs unif-train in the folder `cwd`; (success, stdout, stderr).
fn train_in(cwd: &Path, config: &Path, args: &[&str]) -> (bool, String, String) {
    // Without XDG_RUNTIME_DIR, a Vulkan device opened by mistake says so on
    // stderr (Mesa's device-select layer): a CPU run must open none.
    let o = Command::new(env!("CARGO_BIN_EXE_unif-train"))
        .current_dir(cwd)
        .arg(config)
        .args(args)
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("BURN_DEVICE")
        .output()
        .unwrap();
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(!err.contains("XDG_RUNTIME_DIR"), "a GPU was opened: {err}");
    (o.status.success(), out, err)
}

/// A file where the run folder should be: said in words, not as
/// "File exists (os error 17)".
#[test]
fn a_file_as_the_run_folder_is_refused_in_words() {
    let dir = scratch("file-folder");
    std::fs::write(dir.join("run"), "not a folder").unwrap();
    let (ok, _, err) = train_in(&dir, &config(&dir, "a.toml", 16, ""), &[]);
    assert!(!ok);
    assert!(err.contains("is a file, not a folder"), "{err}");
    assert_eq!(
        std::fs::read_to_string(dir.join("run")).unwrap(),
        "not a folder"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Data that does not load (here a manifest that is not there) leaves no
/// run folder: it used to leave one holding only run.lock.
#[test]
fn data_that_does_not_load_leaves_no_run_folder() {
    let dir = scratch("no-data");
    let cfg = dir.join("missing.toml");
    std::fs::write(
        &cfg,
        "[data]\nkind = \"sequence\"\nmanifest = \"nope/sequence.json\"\n\
         [run]\nname = \"tiny\"\nout_dir = \"run\"\n",
    )
    .unwrap();
    let (ok, _, err) = train_in(&dir, &cfg, &[]);
    assert!(!ok && err.contains("nope/sequence.json"), "{err}");
    assert!(!dir.join("run").exists(), "a run folder was left: {err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_refused_resume_leaves_the_folder_as_it_was() {
    let dir = scratch("refused");
    let run = dir.join("run");
    let (ok, _, err) = train(&config(&dir, "a.toml", 16, "lr_milestones = [3]"), &[]);
    assert!(ok, "{err}");
    let before = std::fs::read(run.join("config.toml")).unwrap();
    // Another model: refused, and config.toml still describes the checkpoint.
    let (ok, _, err) = train(&config(&dir, "wide.toml", 32, "lr_milestones = [3]"), &[]);
    assert!(!ok && err.contains("model.width: 16 → 32"), "{err}");
    assert_eq!(std::fs::read(run.join("config.toml")).unwrap(), before);
    // Another learning rate without --allow-config-change: the same.
    let (ok, _, err) = train(&config(&dir, "lr.toml", 16, "lr_milestones = [2]"), &[]);
    assert!(!ok && err.contains("schedule.lr_milestones"), "{err}");
    assert_eq!(std::fs::read(run.join("config.toml")).unwrap(), before);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn only_the_runs_own_temporaries_are_removed() {
    let dir = scratch("temporaries");
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("thesis.tmp"), b"a user's draft").unwrap();
    std::fs::write(run.join("checkpoint.ckpt.tmp"), b"half a checkpoint").unwrap();
    std::fs::write(run.join("tiny.unif.tmp"), b"half a model").unwrap();
    let (ok, _, err) = train(&config(&dir, "a.toml", 16, "lr_milestones = [3]"), &[]);
    assert!(ok, "{err}");
    assert!(
        err.contains("checkpoint.ckpt.tmp (left by an earlier run)")
            && err.contains("tiny.unif.tmp (left by an earlier run)"),
        "{err}"
    );
    assert!(!err.contains("thesis.tmp"), "{err}");
    assert_eq!(
        std::fs::read(run.join("thesis.tmp")).unwrap(),
        b"a user's draft"
    );
    assert!(!run.join("checkpoint.ckpt.tmp").exists());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn fewer_epochs_than_the_checkpoint_is_refused_and_a_cosine_is_not_stretched() {
    let dir = scratch("epochs");
    let step = config(&dir, "a.toml", 16, "lr_milestones = [3]");
    let (ok, _, err) = train(&step, &[]);
    assert!(ok, "{err}");
    let model = std::fs::read(dir.join("run/tiny.unif")).unwrap();
    let (ok, _, err) = train(&step, &["--epochs", "2"]);
    assert!(
        !ok && err.contains("at epoch 4, past schedule.epochs = 2 (--epochs)"),
        "{err}"
    );
    assert_eq!(std::fs::read(dir.join("run/tiny.unif")).unwrap(), model);
    // The step schedule's rates do not depend on the count: extended freely.
    let (ok, out, err) = train(&step, &["--epochs", "5"]);
    assert!(ok && out.contains("trained 5 epochs"), "{out}{err}");

    let cos = config(
        &dir,
        "cos.toml",
        16,
        "lr_schedule = \"cosine\"\nlr_min = 1e-5",
    );
    let (ok, _, err) = train(&cos, &["--out-dir", dir.join("cos").to_str().unwrap()]);
    assert!(ok, "{err}");
    let (ok, _, err) = train(
        &cos,
        &[
            "--out-dir",
            dir.join("cos").to_str().unwrap(),
            "--epochs",
            "8",
        ],
    );
    assert!(!ok && err.contains("schedule.epochs: 4 → 8"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_zero_epoch_run_exports_the_initialisation_and_names_no_log() {
    let dir = scratch("zero");
    let (ok, out, err) = train(
        &config(&dir, "a.toml", 16, "lr_milestones = [3]"),
        &["--epochs", "0"],
    );
    assert!(ok, "{err}");
    assert!(dir.join("run/tiny.unif").exists());
    assert!(!dir.join("run/log.csv").exists());
    assert!(out.contains("log:   none"), "{out}");
    std::fs::remove_dir_all(&dir).ok();
}

/// One config named from its own folder as `a.toml` and as `./a.toml` (and
/// from the folder above) resumes one checkpoint: its relative data path is
/// resolved to the same file each time (it was `demo/…` against `./demo/…`,
/// refused as a changed data source).
#[test]
fn one_config_named_by_different_paths_resumes_one_checkpoint() {
    let dir = scratch("paths");
    let demo = unif_data::synthetic::demo_sequence_dir().unwrap();
    std::os::unix::fs::symlink(&demo, dir.join("demo")).unwrap();
    let text = std::fs::read_to_string(config(&dir, "a.toml", 16, "lr_milestones = [3]"))
        .unwrap()
        .replace(
            "kind = \"synthetic_demo\"",
            "kind = \"sequence\"\nmanifest = \"demo/sequence.json\"",
        );
    std::fs::write(dir.join("a.toml"), text).unwrap();
    let (ok, _, err) = train_in(&dir, Path::new("a.toml"), &[]);
    assert!(ok, "{err}");
    let (ok, out, err) = train_in(&dir, Path::new("./a.toml"), &["--epochs", "5"]);
    assert!(ok && err.contains("resumed from"), "{out}{err}");
    let name = dir.file_name().unwrap().to_str().unwrap().to_string();
    let above = dir.parent().unwrap();
    let (ok, out, err) = train_in(above, &Path::new(&name).join("a.toml"), &["--epochs", "6"]);
    assert!(ok && out.contains("trained 6 epochs"), "{out}{err}");
    std::fs::remove_dir_all(&dir).ok();
}
