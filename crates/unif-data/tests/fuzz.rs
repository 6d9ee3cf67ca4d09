//! Fuzz targets (proptest) for the readers of `.unif` models, BVH, PLY,
//! OBJ, npz and manifests: valid inputs corrupted by byte edits (set, flip,
//! delete, insert, truncate) and, for the text formats, numbers replaced by
//! extreme values (huge counts, 1e30, NaN, negatives). Each reader must give
//! an error or a value — never a panic, an abort (a huge allocation, a stack
//! overflow) or a hang. The normal test run uses proptest's default case
//! count (256 per target); longer runs:
//! `PROPTEST_CASES=20000 cargo test --release -p unif-data --test fuzz`.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::path::Path;

use glam::Vec3;
use proptest::prelude::*;

/// Byte edits: (position, byte, kind).
fn edits() -> impl Strategy<Value = Vec<(prop::sample::Index, u8, u8)>> {
    prop::collection::vec((any::<prop::sample::Index>(), any::<u8>(), 0u8..5), 1..8)
}

fn apply(mut bytes: Vec<u8>, edits: &[(prop::sample::Index, u8, u8)]) -> Vec<u8> {
    for (at, byte, kind) in edits {
        if bytes.is_empty() {
            bytes.push(*byte);
            continue;
        }
        let i = at.index(bytes.len());
        match kind {
            0 => bytes[i] = *byte,
            1 => bytes[i] ^= 1 << (byte % 8),
            2 => {
                bytes.remove(i);
            }
            3 => bytes.insert(i, *byte),
            _ => bytes.truncate(i),
        }
    }
    bytes
}

const EXTREMES: [&str; 12] = [
    "4000000000",
    "1000000000000000000",
    "99999999999999999999999",
    "-1",
    "0",
    "1e30",
    "-1e30",
    "nan",
    "inf",
    "65537",
    "2147483648",
    "18446744073709551615",
];

/// Replaces some numbers of a text with extreme values.
fn extreme_numbers(text: &str, picks: &[(prop::sample::Index, usize)]) -> String {
    let mut words: Vec<String> = text.split(' ').map(str::to_string).collect();
    let numeric: Vec<usize> = (0..words.len())
        .filter(|&i| {
            let w = words[i].trim_matches(|c: char| !c.is_ascii_digit() && c != '.' && c != '-');
            !w.is_empty() && w.parse::<f64>().is_ok()
        })
        .collect();
    if numeric.is_empty() {
        return text.to_string();
    }
    for (at, k) in picks {
        let i = numeric[at.index(numeric.len())];
        let w = &words[i];
        let lead: String = w
            .chars()
            .take_while(|c| !c.is_ascii_digit() && *c != '-' && *c != '.')
            .collect();
        let tail: String = w
            .chars()
            .rev()
            .take_while(|c| !c.is_ascii_digit() && *c != '.')
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        words[i] = format!("{lead}{}{tail}", EXTREMES[k % EXTREMES.len()]);
    }
    words.join(" ")
}

fn picks() -> impl Strategy<Value = Vec<(prop::sample::Index, usize)>> {
    prop::collection::vec((any::<prop::sample::Index>(), 0usize..EXTREMES.len()), 1..4)
}

fn corpus(name: &str) -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/corpus")
            .join(name),
    )
    .unwrap()
}

/// Spaces around line breaks so numbers at line ends are words too.
fn spaced(text: &str) -> String {
    text.replace('\n', " \n ")
}

fn small_model_bytes() -> Vec<u8> {
    static BYTES: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    BYTES.get_or_init(make_model_bytes).clone()
}

fn make_model_bytes() -> Vec<u8> {
    let s = unif_core::Skeleton::smpl_mean();
    let t = unif_core::PartTable::smpl(&s).unwrap();
    let m = unif_core::init::init_model(
        s,
        t,
        &unif_core::init::InitConfig {
            width: 8,
            ..Default::default()
        },
    );
    unif_core::model_file::encode(&m, serde_json::json!({"epoch": 1}))
}

/// The header JSON of a model file re-sealed with a valid checksum, so that
/// header edits reach the decoder's checks instead of the checksum.
fn resealed(bytes: &[u8], header: &[u8]) -> Vec<u8> {
    let hlen = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let start = (16 + hlen).div_ceil(4) * 4;
    let weights = &bytes[start..bytes.len() - 4];
    let mut out = bytes[..8].to_vec();
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    out.extend_from_slice(header);
    while !out.len().is_multiple_of(4) {
        out.push(0);
    }
    out.extend_from_slice(weights);
    let c = unif_core::model_file::crc32(&out);
    out.extend_from_slice(&c.to_le_bytes());
    out
}

fn manifest_text() -> String {
    serde_json::json!({
        "format": "unif-sequence",
        "version": 1,
        "name": "fuzz",
        "units": "m",
        "frame_count": 2,
        "skeleton": {
            "joint_names": ["root", "a", "b"],
            "parents": [null, 0, 1],
            "rest_joints_m": [[0, 0, 0], [0, 0.5, 0], [0, 1, 0]]
        },
        "clips": [{
            "name": "c",
            "frames": [
                {"name": "f0", "scan": "f0.ply", "pose": [[0, 0, 0], [0.1, 0, 0], [0, 0, 0.2]],
                 "root_translation_m": [0, 0, 0]},
                {"name": "f1", "scan": "f1.ply", "pose": [[0, 0, 0], [0.3, 0, 0], [0, 0, 0.1]],
                 "root_translation_m": [0, 0.1, 0]}
            ]
        }]
    })
    .to_string()
}

fn npz_bytes() -> Vec<u8> {
    static BYTES: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    BYTES.get_or_init(make_npz_bytes).clone()
}

fn make_npz_bytes() -> Vec<u8> {
    let dir = unif_data::test_dir("fuzz-npz");
    let p = dir.join("p.npz");
    let poses: Vec<f64> = (0..3 * 72).map(|i| (i as f64 * 0.01).sin()).collect();
    unif_data::npz::write_npz(
        &p,
        &[
            ("poses", vec![3, 72], poses),
            ("trans", vec![3, 3], vec![0.1; 9]),
        ],
    )
    .unwrap();
    std::fs::read(&p).unwrap()
}

fn read_npz(bytes: Vec<u8>) {
    let path = Path::new("fuzz.npz");
    if let Ok(mut npz) = unif_data::npz::NpzFile::from_bytes(bytes, path) {
        let names: Vec<String> = npz.array_names().map(str::to_string).collect();
        for n in names {
            let _ = npz.array(&n);
        }
    }
}

proptest! {
    #[test]
    fn unif_models_never_panic(e in edits()) {
        let bytes = apply(small_model_bytes(), &e);
        let _ = unif_core::model_file::decode_file(&bytes);
    }

    #[test]
    fn unif_headers_never_panic(e in edits(), p in picks()) {
        // Edits inside the header, checksum re-sealed.
        let bytes = small_model_bytes();
        let hlen = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        let header = String::from_utf8(bytes[16..16 + hlen].to_vec()).unwrap();
        let header = extreme_numbers(&header.replace(',', " , ").replace(':', ": "), &p);
        let header = apply(header.into_bytes(), &e[..e.len().min(2)]);
        let _ = unif_core::model_file::decode_file(&resealed(&bytes, &header));
    }

    #[test]
    fn bvh_never_panics(e in edits(), p in picks()) {
        let text = extreme_numbers(&spaced(&corpus("tiny.bvh")), &p);
        let bytes = apply(text.into_bytes(), &e);
        if let Ok(t) = std::str::from_utf8(&bytes) {
            let _ = unif_data::bvh::parse_bvh(t, Path::new("fuzz.bvh"));
        }
    }

    #[test]
    fn ply_headers_never_panic(e in edits(), p in picks()) {
        let text = extreme_numbers(&spaced(&corpus("tri.ply")), &p);
        let bytes = apply(text.into_bytes(), &e[..e.len().min(2)]);
        let _ = unif_data::ply::parse_ply(&bytes, Path::new("fuzz.ply"));
    }

    #[test]
    fn obj_never_panics(e in edits(), p in picks(), cloud in any::<bool>()) {
        let base = corpus(if cloud { "cloud.obj" } else { "tri.obj" });
        let text = extreme_numbers(&spaced(&base), &p);
        let bytes = apply(text.into_bytes(), &e);
        if let Ok(m) = unif_data::obj::parse_obj(&bytes, Path::new("fuzz.obj")) {
            prop_assert!(m.validate().is_ok());
        }
    }

    #[test]
    fn npz_never_panics(e in edits()) {
        read_npz(apply(npz_bytes(), &e));
    }

    #[test]
    fn manifests_never_panic(e in edits(), p in picks()) {
        let text = extreme_numbers(&manifest_text().replace(',', " , "), &p);
        let bytes = apply(text.into_bytes(), &e[..e.len().min(2)]);
        if let Ok(t) = std::str::from_utf8(&bytes)
            && let Ok(m) = unif_data::manifest::Manifest::parse(t, Path::new("fuzz.json"))
        {
            // What is accepted is consistent.
            let joints = m.skeleton.joint_names.len();
            prop_assert!(m.clips.iter().flat_map(|c| &c.frames).all(|f| f.pose.len() == joints));
            prop_assert!(unif_core::Skeleton::new(
                m.skeleton.joint_names.clone(),
                m.skeleton.parents.clone(),
                m.skeleton.rest_joints_m.iter().map(|&r| Vec3::from(r)).collect(),
            ).is_ok());
        }
    }
}
