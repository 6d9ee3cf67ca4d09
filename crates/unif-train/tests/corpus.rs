//! The malformed-input corpus of unif-train: checkpoints (derived from one
//! written by `Checkpoint::save`) and training configs (derived from the
//! shipped `configs/demo.toml`), each with the error it must give; special
//! files are refused. The other formats: `crates/unif-data/tests/corpus.rs`.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use unif_core::report::ErrorReport;

use unif_train::checkpoint::{Checkpoint, NamedTensor};
use unif_train::config::TrainConfig;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir()
        .join(format!("unif-train-corpus-{}", std::process::id()))
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn special_paths(dir: &Path, ext: &str) -> Vec<(PathBuf, &'static str)> {
    let link = dir.join(format!("zero.{ext}"));
    std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
    let folder = dir.join(format!("folder.{ext}"));
    std::fs::create_dir_all(&folder).unwrap();
    let mut v = vec![
        (PathBuf::from("/dev/zero"), "character device"),
        (link, "character device"),
        (folder, "directory"),
    ];
    let fifo = dir.join(format!("fifo.{ext}"));
    if std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success())
    {
        v.push((fifo, "FIFO"));
    } else {
        assert!(std::env::var("CI").is_err(), "mkfifo is needed under CI");
    }
    v
}

#[test]
fn checkpoint_corpus() {
    let dir = scratch("ckpt");
    let path = dir.join("good.ckpt");
    Checkpoint {
        epoch: 5,
        step: 50,
        config: serde_json::json!({"x": 1}),
        log: vec![],
        params: vec![NamedTensor {
            name: "w".into(),
            shape: vec![4, 4],
            data: (0..16).map(|i| i as f32 * 0.25).collect(),
        }],
        optimizer: vec![1, 2, 3, 4, 5],
        warnings: vec![],
    }
    .save(&path)
    .unwrap();
    let good = std::fs::read(&path).unwrap();
    let flip = |i: usize| {
        let mut b = good.clone();
        b[i] ^= 0x10;
        b
    };
    let mut trailing = good.clone();
    trailing.extend_from_slice(b"zz");
    let mut v3 = good.clone();
    v3[8] = 3;
    let mut huge = good.clone();
    huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    let cases: Vec<(&str, Vec<u8>, Option<&str>)> = vec![
        ("good.ckpt", good.clone(), None),
        ("weight.ckpt", flip(good.len() - 20), Some("checksum")),
        ("header.ckpt", flip(30), Some("checksum")),
        ("optim.ckpt", flip(good.len() - 6), Some("checksum")),
        (
            "cut.ckpt",
            good[..good.len() - 9].to_vec(),
            Some("checksum"),
        ),
        ("trailing.ckpt", trailing, Some("checksum")),
        ("version.ckpt", v3, Some("version 3")),
        ("hlen.ckpt", huge, Some("checksum")),
        ("short.ckpt", good[..12].to_vec(), Some("too short")),
        (
            "magic.ckpt",
            b"UNIFMDL\0xxxxxxxxxxxxxxxx".to_vec(),
            Some("bad magic"),
        ),
    ];
    for (name, bytes, want) in cases {
        let p = dir.join(name);
        std::fs::write(&p, &bytes).unwrap();
        match (Checkpoint::load(&p), want) {
            (Ok(_), None) => {}
            (Err(e), Some(w)) => {
                let m = e.report();
                assert!(m.contains(w) && m.contains(name), "{name}: {m}");
            }
            (r, w) => panic!("{name}: {:?} vs expected {w:?}", r.map(|c| c.epoch)),
        }
    }
    for (p, want) in special_paths(&dir, "ckpt") {
        let m = Checkpoint::load(&p).unwrap_err().report();
        assert!(m.contains(want) && m.contains(&*p.to_string_lossy()), "{m}");
    }
}

#[test]
fn train_config_corpus() {
    let dir = scratch("config");
    let demo = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/demo.toml"),
    )
    .unwrap();
    let r = |from: &str, to: &str| {
        assert!(demo.contains(from), "{from}");
        demo.replace(from, to)
    };
    let cases: Vec<(&str, String, Option<&str>)> = vec![
        ("demo.toml", demo.clone(), None),
        (
            "name.toml",
            r("name = \"demo\"", "name = \"../../escaped\""),
            Some("run.name"),
        ),
        (
            "subdir.toml",
            r("name = \"demo\"", "name = \"sub/dir/x\""),
            Some("run.name"),
        ),
        (
            "width.toml",
            r("width = 64", "width = 100000"),
            Some("model.width = 100000"),
        ),
        (
            "surface.toml",
            r("surface_points = 1000", "surface_points = 1000000000000"),
            Some("sampling.surface_points"),
        ),
        (
            "lr.toml",
            r("lr = 2e-3", "lr = -2e-3"),
            Some("schedule.lr ="),
        ),
        (
            "lrnan.toml",
            r("lr = 2e-3", "lr = nan"),
            Some("schedule.lr ="),
        ),
        (
            "decay.toml",
            r("lr = 2e-3", "lr = 2e-3\nlr_decay = -0.3"),
            Some("schedule.lr_decay"),
        ),
        (
            "decaynan.toml",
            r("lr = 2e-3", "lr = 2e-3\nlr_decay = nan"),
            Some("schedule.lr_decay"),
        ),
        (
            "eps.toml",
            r("lr = 2e-3", "lr = 2e-3\nadam_epsilon = -1e-8"),
            Some("schedule.adam_epsilon"),
        ),
        (
            "radius.toml",
            r("width = 64", "width = 64\ninit_radius = -0.01"),
            Some("model.init_radius"),
        ),
        (
            "unionk.toml",
            r("width = 64", "width = 64\nunion_k = nan"),
            Some("model.union_k"),
        ),
        (
            "unionk0.toml",
            r("width = 64", "width = 64\nunion_k = 0.0"),
            Some("model.union_k"),
        ),
        (
            "batch.toml",
            r("frames_per_batch = 4", "frames_per_batch = 0"),
            Some("schedule.frames_per_batch"),
        ),
        (
            "every.toml",
            r("checkpoint_every = 10", "checkpoint_every = 0"),
            Some("run.checkpoint_every"),
        ),
        (
            "key.toml",
            r("seed = 0", "seed = 0\nsede = 1"),
            Some("sede"),
        ),
        (
            "type.toml",
            r("width = 64", "width = \"wide\""),
            Some("width"),
        ),
        (
            "cut.toml",
            demo[..demo.find("frames_per_batch").unwrap() + 10].to_string(),
            Some("not valid"),
        ),
    ];
    for (name, text, want) in cases {
        let p = dir.join(name);
        std::fs::write(&p, &text).unwrap();
        match (TrainConfig::load(&p), want) {
            (Ok(_), None) => {}
            (Err(e), Some(w)) => {
                let m = e.report();
                assert!(
                    m.contains(w) && m.contains(name),
                    "{name}: '{m}' lacks '{w}'"
                );
            }
            (Ok(_), Some(w)) => panic!("{name}: accepted, expected '{w}'"),
            (Err(e), None) => panic!("{name}: {e}"),
        }
    }
    for (p, want) in special_paths(&dir, "toml") {
        let m = TrainConfig::load(&p).unwrap_err().report();
        assert!(m.contains(want) && m.contains(&*p.to_string_lossy()), "{m}");
    }
    // A config whose manifest is /dev/zero (or a symlink to it) is refused
    // when the data is loaded, naming the file.
    for manifest in [
        "/dev/zero".to_string(),
        dir.join("zero.toml").display().to_string(),
    ] {
        let p = dir.join("seq.toml");
        std::fs::write(
            &p,
            format!("[data]\nkind = \"sequence\"\nmanifest = \"{manifest}\"\n"),
        )
        .unwrap();
        let cfg = TrainConfig::load(&p).unwrap();
        let e =
            unif_core::report::error_report(&unif_train::data::load(&cfg).err().expect("refused"));
        assert!(
            e.contains(&manifest) && e.contains("character device"),
            "{e}"
        );
    }
}
