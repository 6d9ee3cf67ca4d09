//! `unif-eval eval` from the command line: settings and the report's folder
//! are checked before any meshing, and the split is the one the model was
//! trained with (from its metadata), so frames it trained on are never
//! reported as held out. Uses the shipped avatar re-encoded with chosen
//! metadata, on the embedded demo sequence, at 16³ and one frame.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("unif-eval-cli-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The shipped avatar with `metadata` instead of its own, written to `path`.
fn model_with_metadata(path: &Path, metadata: serde_json::Value) {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/demo.unif");
    let decoded = unif_core::model_file::decode_file(&std::fs::read(shipped).unwrap()).unwrap();
    std::fs::write(
        path,
        unif_core::model_file::encode(&decoded.model, metadata),
    )
    .unwrap();
}

/// Runs `unif-eval eval`; (success, stdout + stderr).
fn eval(model: &Path, manifest: &Path, out: &Path, extra: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_unif-eval"))
        .arg("eval")
        .arg(model)
        .arg("--manifest")
        .arg(manifest)
        .arg("--out")
        .arg(out)
        .args(extra)
        // Small settings, where `extra` does not set them.
        .args(
            [
                ("--resolution", "16"),
                ("--points", "1000"),
                ("--iou-points", "0"),
            ]
            .iter()
            .filter(|(flag, _)| !extra.contains(flag))
            .flat_map(|(flag, v)| [*flag, *v]),
        )
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!text.contains("panicked"), "{text}");
    (o.status.success(), text)
}

#[test]
fn settings_and_the_report_folder_are_checked_before_meshing() {
    let dir = scratch("checks");
    let manifest = unif_data::synthetic::demo_manifest().unwrap();
    let model = dir.join("m.unif");
    model_with_metadata(&model, serde_json::json!({}));
    let out = dir.join("r.json");
    for (args, says) in [
        (
            vec!["--points", "10000000000000"],
            "--points 10000000000000",
        ),
        (vec!["--iou-points", "10000000000000"], "--iou-points"),
        (vec!["--resolution", "48"], "--resolution 48"),
        (
            vec!["--resolution", "0"],
            "--resolution 0: at least 2 cells",
        ),
        (vec!["--tau-mm=-1"], "--tau-mm -1"),
    ] {
        let (ok, text) = eval(&model, &manifest, &out, &args);
        assert!(!ok && text.contains(says), "{args:?}: {text}");
        assert!(!text.contains("CD "), "{args:?} meshed first: {text}");
    }
    let missing = dir.join("no/such/folder/r.json");
    let (ok, text) = eval(&model, &manifest, &missing, &[]);
    assert!(!ok && text.contains("does not exist"), "{text}");
    assert!(!text.contains("CD "), "meshed before refusing: {text}");
    // The report over the manifest it reads (it replaced the manifest).
    let copy = dir.join("sequence.json");
    std::fs::copy(&manifest, &copy).unwrap();
    let before = std::fs::read(&copy).unwrap();
    let (ok, text) = eval(&model, &copy, &copy, &[]);
    assert!(
        !ok && text.contains("is the same file as --manifest"),
        "{text}"
    );
    assert_eq!(std::fs::read(&copy).unwrap(), before);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_split_is_the_one_the_model_trained_with() {
    let dir = scratch("split");
    let manifest = unif_data::synthetic::demo_manifest().unwrap();
    let out = dir.join("r.json");
    // Trained with every frame of the training clips (stride 1): nothing is
    // left to interpolate, and eval says so instead of using the
    // manifest's split, whose interpolation frames this model saw.
    let all = dir.join("all.unif");
    model_with_metadata(
        &all,
        serde_json::json!({"config": {"split": {"stride": 1}}}),
    );
    let (ok, text) = eval(&all, &manifest, &out, &["--split", "interpolation"]);
    assert!(
        !ok && text.contains("interpolation split") && text.contains("was trained with"),
        "{text}"
    );
    // No split in the metadata: the manifest's. A frame named among the
    // model's training frames is pointed out.
    let index = unif_data::sequence::load_sequence_filtered(&manifest, |_| false).unwrap();
    let names: Vec<String> = index
        .split(None)
        .interpolation
        .iter()
        .map(|&g| index.frames[g].name.clone())
        .collect();
    let named = dir.join("named.unif");
    model_with_metadata(&named, serde_json::json!({"frames": names}));
    let (ok, text) = eval(
        &named,
        &manifest,
        &out,
        &["--split", "interpolation", "--max-frames", "1"],
    );
    assert!(ok, "{text}");
    assert!(
        text.contains("1 of the 1 interpolation frames have the names of frames")
            && text.contains("not held out"),
        "{text}"
    );
    assert!(out.exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// A model trained on a ClothSeq sequence and measured through a manifest
/// of it is split by the ClothSeq protocol (the first 80 % of the frames,
/// stride 10, train), as its training was, not by the manifest's clips; a
/// manifest whose frames under that protocol are not the ones the model
/// trained on is pointed out.
#[test]
fn a_clothseq_model_is_split_by_the_clothseq_protocol() {
    let dir = scratch("clothseq");
    let manifest = unif_data::synthetic::demo_manifest().unwrap();
    let out = dir.join("r.json");
    let index = unif_data::sequence::load_sequence_filtered(&manifest, |_| false).unwrap();
    let cfg = unif_data::SplitConfig::default();
    let protocol = unif_data::splits::clothseq_split(index.frames.len(), &cfg);
    let name = |g: usize| index.frames[g].name.clone();
    let expected = name(unif_eval::bench::evenly(&protocol.interpolation, 1)[0]);
    let by_clips = name(unif_eval::bench::evenly(&index.split(None).interpolation, 1)[0]);
    assert_ne!(
        expected, by_clips,
        "the demo cannot tell the protocols apart"
    );
    let trained: Vec<String> = protocol.train.iter().map(|&g| name(g)).collect();
    let model = dir.join("clothseq.unif");
    model_with_metadata(
        &model,
        serde_json::json!({"config": {"data": {"kind": "clothseq"}}, "frames": trained}),
    );
    let args = ["--split", "interpolation", "--max-frames", "1"];
    let (ok, text) = eval(&model, &manifest, &out, &args);
    assert!(ok, "{text}");
    assert!(text.contains("ClothSeq protocol"), "{text}");
    assert!(
        text.contains(&format!("] {expected}: CD")),
        "not {expected}: {text}"
    );
    assert!(!text.contains("warning"), "{text}");
    // Trained on a subset of them (`run.max_train_frames`): nothing to say.
    model_with_metadata(
        &model,
        serde_json::json!({"config": {"data": {"kind": "clothseq"}}, "frames": trained[..2]}),
    );
    let (ok, text) = eval(&model, &manifest, &out, &args);
    assert!(ok && !text.contains("warning"), "{text}");
    // Trained on other frames than the protocol's: said.
    model_with_metadata(
        &model,
        serde_json::json!({"config": {"data": {"kind": "clothseq"}}, "frames": ["elsewhere"]}),
    );
    let (ok, text) = eval(&model, &manifest, &out, &args);
    assert!(ok, "{text}");
    assert!(
        text.contains("1 of the 1 frames") && text.contains("are not among the manifest's"),
        "{text}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A model with no surface anywhere (every part's last bias +100 m) gave
/// infinite distances and a NaN normal consistency without a word.
#[test]
fn a_model_that_meshes_to_nothing_is_said() {
    let dir = scratch("empty");
    let manifest = unif_data::synthetic::demo_manifest().unwrap();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/demo.unif");
    let decoded = unif_core::model_file::decode_file(&std::fs::read(shipped).unwrap()).unwrap();
    let mut m = decoded.model;
    for b in &mut m.sdf.layers.last_mut().unwrap().bias {
        *b = 100.0;
    }
    let model = dir.join("outside.unif");
    std::fs::write(&model, unif_core::model_file::encode(&m, decoded.metadata)).unwrap();
    let out = dir.join("r.json");
    let (ok, text) = eval(&model, &manifest, &out, &["--max-frames", "1"]);
    assert!(ok, "{text}");
    assert!(text.contains("the model meshed to nothing"), "{text}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert!(report.to_string().contains("meshed to nothing"), "{report}");
    std::fs::remove_dir_all(&dir).ok();
}

/// `unif-eval bench`'s training config is checked as `unif-train` checks a
/// config file, and a table of untrained models (`--epochs 0`) is refused,
/// both before anything is generated or written.
#[test]
fn bench_refuses_a_training_config_unif_train_would_refuse() {
    let dir = scratch("bench-epochs");
    let (out, work) = (dir.join("out"), dir.join("work"));
    for (epochs, says) in [
        ("0", "epochs = 0 trains nothing"),
        (
            "999999999",
            "schedule.epochs = 999999999 must be in 0..=10000000",
        ),
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_unif-eval"))
            .args(["bench", "--budget", "tiny", "--epochs", epochs, "--out"])
            .arg(&out)
            .arg("--work")
            .arg(&work)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && text.contains(says),
            "{epochs}: {text}"
        );
        assert!(!out.exists() && !work.exists(), "{epochs}: wrote files");
    }
    // A subject twice (every variant trained twice into one folder) and a
    // table.md that cannot be written (found after all the training).
    let bench = |extra: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_unif-eval"))
            .args(["bench", "--budget", "tiny", "--out"])
            .arg(&out)
            .arg("--work")
            .arg(&work)
            .args(extra)
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (ok, text) = bench(&["--subject", "long", "--subject", "long"]);
    assert!(
        !ok && text.contains("the long-sleeve subject is asked for twice"),
        "{text}"
    );
    std::fs::create_dir_all(out.join("table.md")).unwrap();
    let (ok, text) = bench(&[]);
    assert!(
        !ok && text.contains("table.md") && text.contains("is a folder"),
        "{text}"
    );
    assert!(!work.exists(), "generated before refusing: {text}");
    std::fs::remove_dir_all(&dir).ok();
}
