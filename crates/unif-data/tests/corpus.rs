//! The malformed-input corpus: for every format the project reads (`.unif`
//! models, BVH, PLY, OBJ, npz/npy, pose files, manifests and sequences,
//! joint maps, synthetic-generator configs) a table of cases derived from
//! the valid files in `tests/corpus/` (or written by the crate's writers),
//! each run through the real reader with the error it must give. Every
//! error must also name the file. Special files (`/dev/zero`, a symlink to
//! it, a FIFO, a folder) are refused by every reader.
//!
//! Checkpoints and training configs: `crates/unif-train/tests/corpus.rs`.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::io::Write;
use std::path::{Path, PathBuf};

use glam::Vec3;
use unif_core::skeleton::Pose;
use unif_core::{PartTable, Skeleton};
use unif_data::DataError;
use unif_data::npz::{NpzArray, write_npz};

fn corpus(name: &str) -> Vec<u8> {
    std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/corpus")
            .join(name),
    )
    .unwrap()
}

fn text(name: &str) -> String {
    String::from_utf8(corpus(name)).unwrap()
}

fn scratch(name: &str) -> PathBuf {
    unif_data::test_dir(&format!("corpus-{name}"))
}

type Reader = fn(&Path) -> Result<(), DataError>;

/// One case: file name, its bytes, `Ok(())` or the text the error must hold.
struct Case {
    file: &'static str,
    bytes: Vec<u8>,
    expect: Result<(), &'static str>,
}

fn ok(file: &'static str, bytes: impl Into<Vec<u8>>) -> Case {
    Case {
        file,
        bytes: bytes.into(),
        expect: Ok(()),
    }
}

fn bad(file: &'static str, bytes: impl Into<Vec<u8>>, want: &'static str) -> Case {
    Case {
        file,
        bytes: bytes.into(),
        expect: Err(want),
    }
}

/// Writes every case to its own folder and checks the reader's verdict.
fn run(format: &str, read: Reader, cases: Vec<Case>) {
    let dir = scratch(format);
    let mut failures = Vec::new();
    for (i, c) in cases.into_iter().enumerate() {
        let sub = dir.join(format!("case{i}"));
        std::fs::create_dir_all(&sub).unwrap();
        let path = sub.join(c.file);
        std::fs::write(&path, &c.bytes).unwrap();
        let got = read(&path);
        match (&c.expect, got) {
            (Ok(()), Ok(())) => {}
            (Err(want), Err(e)) => {
                let msg = unif_core::report::error_report(&e);
                if !msg.contains(want) || !msg.contains(c.file) {
                    failures.push(format!(
                        "{format} case {i}: error '{msg}' lacks '{want}' or the file name"
                    ));
                }
            }
            (Ok(()), Err(e)) => failures.push(format!("{format} case {i}: unexpected error {e}")),
            (Err(want), Ok(())) => {
                failures.push(format!("{format} case {i}: accepted, expected '{want}'"))
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

fn special_files_refused(format: &str, ext: &str, read: Reader) {
    let dir = scratch(&format!("special-{format}"));
    let link = dir.join(format!("zero.{ext}"));
    std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
    let folder = dir.join(format!("folder.{ext}"));
    std::fs::create_dir_all(&folder).unwrap();
    let fifo = dir.join(format!("fifo.{ext}"));
    let have_fifo = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        have_fifo || std::env::var("CI").is_err(),
        "mkfifo is needed under CI"
    );
    let mut paths = vec![
        (PathBuf::from("/dev/zero"), "character device"),
        (link, "character device"),
        (folder, "directory"),
    ];
    if have_fifo {
        paths.push((fifo, "FIFO"));
    }
    for (p, want) in paths {
        let e = read(&p).expect_err(&format!("{format}: {} accepted", p.display()));
        let msg = e.to_string();
        assert!(
            msg.contains(want) && msg.contains(&*p.to_string_lossy()),
            "{format} {}: {msg}",
            p.display()
        );
    }
}

fn read_bvh(p: &Path) -> Result<(), DataError> {
    unif_data::bvh::read_bvh(p).map(|_| ())
}
fn read_ply(p: &Path) -> Result<(), DataError> {
    unif_data::ply::read_ply(p).map(|_| ())
}
fn read_obj(p: &Path) -> Result<(), DataError> {
    unif_data::obj::read_obj(p).map(|_| ())
}
fn read_pose_file(p: &Path) -> Result<(), DataError> {
    unif_data::pose_file::read_pose_file(p).map(|_| ())
}
fn read_npz_poses(p: &Path) -> Result<(), DataError> {
    unif_data::pose_npz::read_npz_poses(p).map(|_| ())
}
fn read_npy(p: &Path) -> Result<(), DataError> {
    unif_data::npz::read_npy(p).map(|_| ())
}
fn read_manifest(p: &Path) -> Result<(), DataError> {
    unif_data::manifest::Manifest::read(p).map(|_| ())
}
fn read_joint_map(p: &Path) -> Result<(), DataError> {
    unif_data::retarget::JointMapFile::read(p).map(|_| ())
}
fn read_model(p: &Path) -> Result<(), DataError> {
    let bytes = unif_data::input::read_bytes(
        p,
        unif_data::input::limits::MAX_MODEL_FILE_BYTES,
        "model file",
    )?;
    unif_core::model_file::decode_file(&bytes)
        .map(|_| ())
        .map_err(|e| DataError::Invalid {
            path: p.to_path_buf(),
            message: e.to_string(),
        })
}
fn read_synth_config(p: &Path) -> Result<(), DataError> {
    let text = unif_data::input::read_text(
        p,
        unif_data::input::limits::MAX_DOCUMENT_BYTES,
        "generator config",
    )?;
    let cfg: unif_data::synthetic::GeneratorConfig =
        toml::from_str(&text).map_err(|e| DataError::Invalid {
            path: p.to_path_buf(),
            message: e.to_string(),
        })?;
    cfg.validate().map_err(|e| DataError::Invalid {
        path: p.to_path_buf(),
        message: e.to_string(),
    })
}

#[test]
fn bvh_corpus() {
    let good = text("tiny.bvh");
    let r = |from: &str, to: &str| {
        assert!(good.contains(from), "{from}");
        good.replace(from, to).into_bytes()
    };
    let deep = {
        let mut s = String::from(
            "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n",
        );
        for i in 0..5000 {
            s += &format!("JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 0\n");
        }
        s += &"}\n".repeat(5001);
        s += "MOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0\n";
        s
    };
    let wide = {
        let mut s = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 0\n");
        for i in 0..2000 {
            s += &format!("JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 0\n}}\n");
        }
        s += "}\nMOTION\nFrames: 1\nFrame Time: 0.1\n\n";
        s
    };
    run(
        "bvh",
        read_bvh,
        vec![
            ok("tiny.bvh", good.clone()),
            bad(
                "frames.bvh",
                r("Frames: 2", "Frames: 4000000000"),
                "limit of 1000000 frames",
            ),
            bad(
                "frames18.bvh",
                r("Frames: 2", "Frames: 1000000000000000000"),
                "limit",
            ),
            bad(
                "frames30.bvh",
                r("Frames: 2", "Frames: 1000000000000000000000000000000"),
                "not a whole number",
            ),
            bad("fewer.bvh", r("Frames: 2", "Frames: 3"), "truncated"),
            bad("more.bvh", r("Frames: 2", "Frames: 1"), "more frame lines"),
            bad("nan.bvh", r("7 8 9", "7 nan 9"), "not a finite number"),
            bad(
                "dt.bvh",
                r("Frame Time: 0.033333", "Frame Time: 0"),
                "frame time 0 s must be in [0.0001, 3600] s",
            ),
            bad(
                "dt_tiny.bvh",
                r("Frame Time: 0.033333", "Frame Time: 1e-45"),
                "must be in [0.0001, 3600] s",
            ),
            bad(
                "dt_huge.bvh",
                r("Frame Time: 0.033333", "Frame Time: 1e38"),
                "must be in [0.0001, 3600] s",
            ),
            ok(
                "dt_min.bvh",
                r("Frame Time: 0.033333", "Frame Time: 0.0001"),
            ),
            bad(
                "channels.bvh",
                r("CHANNELS 3 Zrotation", "CHANNELS 9 Zrotation"),
                "at most 6",
            ),
            bad(
                "cut.bvh",
                good.as_bytes()[..good.len() / 2].to_vec(),
                "truncated",
            ),
            bad("empty.bvh", "", "HIERARCHY"),
            bad("binary.bvh", vec![0xff, 0xfe, 0, 1], "not UTF-8"),
            bad("deep.bvh", deep, "nested 129 deep"),
            bad("wide.bvh", wide, "limit of 1024 joints"),
        ],
    );
    special_files_refused("bvh", "bvh", read_bvh);
}

#[test]
fn ply_corpus() {
    let good = text("tri.ply");
    let r = |from: &str, to: &str| {
        assert!(good.contains(from), "{from}");
        good.replace(from, to).into_bytes()
    };
    let mut binary = unif_data::ply::encode_ply(
        &unif_mesh::Mesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]),
        unif_data::ply::PlyFormat::BinaryLittleEndian,
    )
    .unwrap();
    let whole = binary.clone();
    binary.truncate(binary.len() - 5);
    run(
        "ply",
        read_ply,
        vec![
            ok("tri.ply", good.clone()),
            ok("tri-bin.ply", whole.clone()),
            // A property-less element reads nothing, whatever its count.
            ok(
                "empty-element.ply",
                r("end_header", "element junk 4000000\nend_header"),
            ),
            bad(
                "count.ply",
                r("element vertex 3", "element vertex 5000000000"),
                "limit of 4294967295",
            ),
            bad(
                "count2.ply",
                r("element vertex 3", "element vertex 3000000"),
                "only",
            ),
            bad(
                "faces.ply",
                r("element face 1", "element face 1000000000"),
                "declares 1000000000",
            ),
            bad("list.ply", r("3 0 1 2", "100000 0 1 2"), "limit of 65536"),
            bad("index.ply", r("3 0 1 2", "3 0 1 9"), "face 0 uses vertex 9"),
            bad("neg.ply", r("3 0 1 2", "3 0 -1 2"), "bad vertex index"),
            bad("nan.ply", r("1 0 0\n", "nan 0 0\n"), "not finite"),
            bad("noend.ply", r("end_header", "end_headr"), "end_header"),
            bad("nofmt.ply", r("format ascii 1.0\n", ""), "no format"),
            bad("word.ply", r("0 1 0\n", "0 one 0\n"), "cannot parse 'one'"),
            bad("cut.ply", binary, "truncated"),
            bad(
                "noxyz.ply",
                r("property float z", "property float w"),
                "lacks x, y or z",
            ),
        ],
    );
    special_files_refused("ply", "ply", read_ply);
}

#[test]
fn obj_corpus() {
    let good = text("tri.obj");
    let r = |from: &str, to: &str| {
        assert!(good.contains(from), "{from}");
        good.replace(from, to).into_bytes()
    };
    let cloud = unif_data::obj::read_obj(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/corpus/cloud.obj"),
    )
    .unwrap();
    assert_eq!(cloud.positions.len(), 4);
    assert!(cloud.triangles.is_empty());
    assert_eq!(cloud.colors.as_ref().unwrap()[1], [0, 255, 0]);
    run(
        "obj",
        read_obj,
        vec![
            ok("tri.obj", good.clone()),
            ok("cloud.obj", corpus("cloud.obj")),
            // The material library is never opened.
            ok("mtl.obj", r("mtllib tri.mtl", "mtllib /dev/zero")),
            bad("index.obj", r("f 1 2 3", "f 1 2 9"), "OBJ"),
            bad("word.obj", r("v 1 0 0", "v 1 zero 0"), "OBJ"),
            bad("empty.obj", "# nothing\n", "no vertices"),
            bad("nan.obj", r("v 1 0 0", "v nan 0 0"), "not finite"),
            bad("cloud-bad.obj", "v 0 0\nv 1 1 1\n", "OBJ"),
            bad(
                "huge.obj",
                r("f 1 2 3", "f 1 2 99999999999999999999999"),
                "OBJ",
            ),
        ],
    );
    special_files_refused("obj", "obj", read_obj);
}

fn poses_npz(arrays: &[NpzArray<'_>]) -> Vec<u8> {
    let dir = scratch("npz-make");
    let p = dir.join(format!("x{}.npz", rand_name()));
    write_npz(&p, arrays).unwrap();
    std::fs::read(&p).unwrap()
}

fn rand_name() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    N.fetch_add(1, Ordering::SeqCst)
}

/// A zip holding `name.npy` whose npy header declares `shape` (f8) and
/// then `data_bytes` zero bytes (deflated: a bomb when large), and a valid
/// `trans.npy`, so the reader gets to the crafted array.
fn npz_with(name: &str, shape: &str, data_bytes: usize) -> Vec<u8> {
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let deflate =
        zip::write::FileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    w.start_file(format!("{name}.npy"), deflate).unwrap();
    w.write_all(&npy_header(&format!(
        "{{'descr': '<f8', 'fortran_order': False, 'shape': {shape}, }}"
    )))
    .unwrap();
    let zeros = vec![0u8; 1 << 20];
    let mut left = data_bytes;
    while left > 0 {
        let n = left.min(zeros.len());
        w.write_all(&zeros[..n]).unwrap();
        left -= n;
    }
    w.start_file("trans.npy", deflate).unwrap();
    let mut trans = npy_header("{'descr': '<f8', 'fortran_order': False, 'shape': (1, 3), }");
    trans.extend_from_slice(&[0u8; 24]);
    w.write_all(&trans).unwrap();
    w.finish().unwrap().into_inner()
}

/// An npy version-1 preamble and header (padded to 64 bytes).
fn npy_header(dict: &str) -> Vec<u8> {
    let mut header = dict.to_string();
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    npy.extend_from_slice(&(header.len() as u16).to_le_bytes());
    npy.extend_from_slice(header.as_bytes());
    npy
}

#[test]
fn npz_corpus() {
    let poses: Vec<f64> = (0..2 * 72).map(|i| i as f64 * 1e-3).collect();
    let trans = vec![0.0; 6];
    let good = poses_npz(&[
        ("poses", vec![2, 72], poses.clone()),
        ("trans", vec![2, 3], trans.clone()),
    ]);
    let mut flipped = good.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x55;
    let mut nan = poses.clone();
    nan[5] = f64::NAN;
    run(
        "npz",
        read_npz_poses,
        vec![
            ok("poses.npz", good.clone()),
            bad(
                "width.npz",
                poses_npz(&[
                    ("poses", vec![2, 70], vec![0.0; 140]),
                    ("trans", vec![2, 3], trans.clone()),
                ]),
                "70 values per frame",
            ),
            bad(
                "notrans.npz",
                poses_npz(&[("poses", vec![2, 72], poses.clone())]),
                "has none of the arrays",
            ),
            bad(
                "nan.npz",
                poses_npz(&[
                    ("poses", vec![2, 72], nan),
                    ("trans", vec![2, 3], trans.clone()),
                ]),
                "non-finite",
            ),
            bad(
                "frames.npz",
                poses_npz(&[
                    ("poses", vec![2, 72], poses.clone()),
                    ("trans", vec![1, 3], vec![0.0; 3]),
                ]),
                "frames",
            ),
            bad("cut.npz", good[..good.len() / 2].to_vec(), "npz"),
            bad("flip.npz", flipped, "npz"),
            bad("notzip.npz", b"PK junk".to_vec(), "npz"),
            bad(
                "shape.npz",
                npz_with("poses", "(1000000000000, 72)", 64),
                "needs more bytes",
            ),
            bad(
                "overflow.npz",
                npz_with("poses", "(18446744073709551615, 18446744073709551615)", 64),
                "poses",
            ),
            // A few hundred KB on disk that inflate to 300 MiB: refused at 256 MiB.
            bad(
                "bomb.npz",
                npz_with("poses", "(39321600, 1)", 300 << 20),
                "more than the limit of 268435456",
            ),
        ],
    );
    special_files_refused("npz", "npz", read_npz_poses);
    special_files_refused("npy", "npy", read_npy);
}

#[test]
fn pose_file_corpus() {
    let good = text("poses.json");
    let r = |from: &str, to: &str| {
        assert!(good.contains(from), "{from}");
        good.replace(from, to).into_bytes()
    };
    run(
        "pose-file",
        read_pose_file,
        vec![
            ok("poses.json", good.clone()),
            bad("format.json", r("unif-poses", "unif-posed"), "pose"),
            bad(
                "version.json",
                r("\"version\": 1", "\"version\": 7"),
                "version",
            ),
            bad(
                "joints.json",
                r("[[0, 0, 0], [0.1, 0, 0]]", "[[0, 0, 0]]"),
                "1 joint rotations for 2",
            ),
            bad("dt.json", r("0.04", "0"), "frame_seconds"),
            bad(
                "huge.json",
                r("[0.1, 0, 0.3]", "[1e30, 0, 0.3]"),
                "more than the limit of 1000",
            ),
            bad(
                "far.json",
                r("[0, 0.1, 0]", "[0, 1e9, 0]"),
                "from the origin",
            ),
            bad(
                "extra.json",
                r("\"frame_seconds\"", "\"fps\": 3, \"frame_seconds\""),
                "fps",
            ),
            bad(
                "cut.json",
                good.as_bytes()[..good.len() / 2].to_vec(),
                "pose",
            ),
            bad("nul.json", vec![0u8; 64], "pose"),
        ],
    );
    special_files_refused("pose-file", "json", read_pose_file);
    special_files_refused("joint-map", "json", read_joint_map);
}

fn two_joint_skeleton() -> Skeleton {
    Skeleton::new(
        vec!["root".into(), "child".into()],
        vec![None, Some(0)],
        vec![Vec3::ZERO, Vec3::Y],
    )
    .unwrap()
}

#[test]
fn manifest_and_sequence_corpus() {
    let dir = scratch("manifest-make");
    let s = two_joint_skeleton();
    let mut w = unif_data::SequenceWriter::new(&dir, "corpus", &s).unwrap();
    let scan = unif_mesh::Mesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![]);
    let pose = Pose::rest(s.len());
    w.add_frame("f0", &scan, &pose, None).unwrap();
    let manifest_path = w.finish().unwrap();
    let good = std::fs::read_to_string(&manifest_path).unwrap();
    let v: serde_json::Value = serde_json::from_str(&good).unwrap();
    let edit = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut v = v.clone();
        f(&mut v);
        serde_json::to_vec_pretty(&v).unwrap()
    };
    run(
        "manifest",
        read_manifest,
        vec![
            ok("sequence.json", good.clone()),
            bad(
                "parent.json",
                edit(&|v| v["skeleton"]["parents"][1] = 5.into()),
                "not an earlier joint",
            ),
            bad(
                "root.json",
                edit(&|v| v["skeleton"]["parents"][0] = 0.into()),
                "root",
            ),
            bad(
                "count.json",
                edit(&|v| v["frame_count"] = 7.into()),
                "frame_count says 7",
            ),
            bad(
                "version.json",
                edit(&|v| v["version"] = 2.into()),
                "not supported",
            ),
            bad(
                "format.json",
                edit(&|v| v["format"] = "x".into()),
                "format is 'x'",
            ),
            bad(
                "field.json",
                edit(&|v| v["extra"] = 1.into()),
                "unknown field",
            ),
            bad(
                "pose.json",
                edit(&|v| v["clips"][0]["frames"][0]["pose"] = serde_json::json!([[0, 0, 0]])),
                "1 joint rotations",
            ),
            bad(
                "huge.json",
                edit(&|v| v["clips"][0]["frames"][0]["pose"][1][0] = 1e30.into()),
                "over 1000 rad",
            ),
            bad(
                "cut.json",
                good.as_bytes()[..good.len() / 2].to_vec(),
                "manifest",
            ),
        ],
    );
    special_files_refused("manifest", "json", read_manifest);
    // A manifest whose scan is a symlink to /dev/zero: the sequence loader
    // refuses it, naming the scan.
    std::os::unix::fs::symlink("/dev/zero", dir.join("zero.ply")).unwrap();
    let mut v2 = v.clone();
    v2["clips"][0]["frames"][0]["scan"] = "zero.ply".into();
    std::fs::write(&manifest_path, serde_json::to_vec(&v2).unwrap()).unwrap();
    let e = unif_data::load_sequence(&manifest_path)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("zero.ply") && e.contains("character device"),
        "{e}"
    );
}

fn small_model() -> unif_core::UnifModel {
    let s = Skeleton::smpl_mean();
    let t = PartTable::smpl(&s).unwrap();
    unif_core::init::init_model(
        s,
        t,
        &unif_core::init::InitConfig {
            width: 16,
            ..Default::default()
        },
    )
}

#[test]
fn model_file_corpus() {
    let good = unif_core::model_file::encode(&small_model(), serde_json::json!({"k": 1}));
    let demo = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/demo.unif"))
        .unwrap();
    let flip = |at: usize| {
        let mut b = good.clone();
        b[at] ^= 0x04;
        b
    };
    let mut trailing = good.clone();
    trailing.extend_from_slice(b"junk");
    let mut v9 = good.clone();
    v9[8] = 9;
    let mut demo_trailing = demo.clone();
    demo_trailing.extend_from_slice(&[0; 4]);
    run(
        "unif",
        read_model,
        vec![
            ok("m.unif", good.clone()),
            // The shipped demo (version 2 since 2026-12-18; version 1 files
            // and their trailing-data refusal are covered in unif-core).
            ok("demo.unif", demo.clone()),
            bad("header-digit.unif", flip(40), "checksum"),
            bad("weight.unif", flip(good.len() - 100), "checksum"),
            bad("exponent.unif", flip(good.len() - 7), "checksum"),
            bad("trailing.unif", trailing, "checksum"),
            bad("demo-trailing.unif", demo_trailing, "checksum"),
            bad("cut.unif", good[..good.len() / 3].to_vec(), "checksum"),
            bad("short.unif", good[..10].to_vec(), "truncated"),
            bad(
                "magic.unif",
                b"NOTAMODEL_______________".to_vec(),
                "bad magic",
            ),
            bad("version.unif", v9, "version 9"),
        ],
    );
    special_files_refused("unif", "unif", read_model);
}

#[test]
fn synth_config_corpus() {
    let good = toml::Value::try_from(unif_data::synthetic::GeneratorConfig::demo()).unwrap();
    // The demo config with `key` (dotted, `clips.0.frames`) set to `value`.
    let with = |key: &str, value: toml::Value| {
        let mut v = good.clone();
        let mut at = &mut v;
        for k in key.split('.') {
            at = match k.parse::<usize>() {
                Ok(i) => &mut at.as_array_mut().unwrap()[i],
                Err(_) => at
                    .as_table_mut()
                    .unwrap()
                    .entry(k)
                    .or_insert(toml::Value::Integer(0)),
            };
        }
        *at = value;
        toml::to_string(&v).unwrap().into_bytes()
    };
    use toml::Value::{Float, Integer};
    run(
        "synth",
        read_synth_config,
        vec![
            ok("demo.toml", toml::to_string(&good).unwrap()),
            bad(
                "res.toml",
                with("scan.resolution", Integer(1_000_000)),
                "scan.resolution = 1000000",
            ),
            bad("views.toml", with("scan.views", Integer(0)), "scan.views"),
            bad(
                "noise.toml",
                with("scan.noise_mm", Float(f64::NAN)),
                "scan.noise_mm",
            ),
            bad(
                "dist.toml",
                with("scan.distance_m", Float(-1.0)),
                "scan.distance_m",
            ),
            bad(
                "points.toml",
                with("scan.points", Integer(1_000_000_000_000)),
                "scan.points",
            ),
            bad(
                "frames.toml",
                with("clips.0.frames", Integer(0)),
                "clips[0].frames",
            ),
            bad(
                "amp.toml",
                with("clips.1.amplitude", Float(f64::INFINITY)),
                "clips[1].amplitude",
            ),
            bad("cell.toml", with("mesh_cell_m", Float(0.0)), "mesh_cell_m"),
            bad(
                "shirt_nan.toml",
                with("outfit.shirt_looseness_m", Float(f64::NAN)),
                "outfit.shirt_looseness_m = NaN",
            ),
            bad(
                "shirt_neg.toml",
                with("outfit.shirt_looseness_m", Float(-0.5)),
                "outfit.shirt_looseness_m = -0.5",
            ),
            bad(
                "shirt_big.toml",
                with("outfit.shirt_looseness_m", Float(50.0)),
                "outfit.shirt_looseness_m = 50",
            ),
            bad(
                "trousers_big.toml",
                with("outfit.trouser_looseness_m", Float(0.2)),
                "outfit.trouser_looseness_m = 0.2",
            ),
            ok("loose.toml", with("outfit.trouser_looseness_m", Float(0.1))),
            bad("key.toml", with("sead", Integer(1)), "sead"),
        ],
    );
    special_files_refused("synth", "toml", read_synth_config);
}
