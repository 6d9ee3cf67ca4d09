//! Property tests of the PLY reader: random meshes round-trip in every
//! encoding, and arbitrary corruption of valid files (bit flips, truncation,
//! spliced bytes, random headers) gives an error or a valid mesh — never a
//! panic. Longer runs: `PROPTEST_CASES=20000 cargo test --release -p
//! unif-data --test ply_fuzz`.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::path::Path;

use glam::Vec3;
use proptest::prelude::*;
use unif_data::ply::{PlyFormat, encode_ply, parse_ply};
use unif_mesh::Mesh;

fn mesh_strategy() -> impl Strategy<Value = Mesh> {
    (1usize..40, any::<bool>(), any::<bool>(), 0usize..30).prop_flat_map(
        |(n, normals, colors, faces)| {
            (
                prop::collection::vec(prop::array::uniform3(-1.0e4f32..1.0e4), n),
                prop::collection::vec(prop::array::uniform3(-1.0f32..1.0), n),
                prop::collection::vec(prop::array::uniform3(any::<u8>()), n),
                prop::collection::vec(prop::array::uniform3(0..n as u32), faces),
            )
                .prop_map(move |(v, nr, c, f)| Mesh {
                    positions: v.into_iter().map(Vec3::from_array).collect(),
                    triangles: f,
                    normals: normals.then(|| nr.into_iter().map(Vec3::from_array).collect()),
                    colors: colors.then_some(c),
                    labels: None,
                })
        },
    )
}

fn format_strategy() -> impl Strategy<Value = PlyFormat> {
    prop_oneof![
        Just(PlyFormat::Ascii),
        Just(PlyFormat::BinaryLittleEndian),
        Just(PlyFormat::BinaryBigEndian)
    ]
}

proptest! {
    #[test]
    fn random_meshes_round_trip(m in mesh_strategy(), f in format_strategy()) {
        let back = parse_ply(&encode_ply(&m, f).unwrap(), Path::new("p.ply")).unwrap();
        prop_assert_eq!(back, m);
    }

    #[test]
    fn corrupted_files_never_panic(
        m in mesh_strategy(),
        f in format_strategy(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>(), 0u8..4), 1..8),
    ) {
        let mut bytes = encode_ply(&m, f).unwrap();
        for (at, byte, kind) in edits {
            if bytes.is_empty() { break; }
            let i = at.index(bytes.len());
            match kind {
                0 => bytes[i] = byte,
                1 => bytes[i] ^= 1 << (byte % 8),
                2 => bytes.truncate(i),
                _ => bytes.insert(i, byte),
            }
        }
        if let Ok(mesh) = parse_ply(&bytes, Path::new("p.ply")) {
            prop_assert!(mesh.validate().is_ok());
        }
    }

    #[test]
    fn random_headers_never_panic(lines in prop::collection::vec(
        prop_oneof![
            Just("element vertex 3".to_string()),
            Just("element face 2".to_string()),
            Just("property float x".to_string()),
            Just("property float y".to_string()),
            Just("property float z".to_string()),
            Just("property list uchar int vertex_indices".to_string()),
            Just("property list float int vertex_indices".to_string()),
            Just("element vertex 18446744073709551615".to_string()),
            "[a-z ]{0,20}",
        ], 0..10),
        body in prop::collection::vec(any::<u8>(), 0..200),
        ascii in any::<bool>(),
    ) {
        let mut text = format!("ply\nformat {} 1.0\n", if ascii { "ascii" } else { "binary_little_endian" });
        for l in lines { text += &l; text.push('\n'); }
        text += "end_header\n";
        let mut bytes = text.into_bytes();
        bytes.extend(body);
        let _ = parse_ply(&bytes, Path::new("p.ply"));
    }
}
