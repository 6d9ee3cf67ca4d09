//! PLY (binary little-endian) and OBJ writers with per-vertex part colours.
//!
//! Minimal writers local to this crate (unif-data's mesh IO had not landed
//! when this was written). PLY: `x y z` float, `red green blue` uchar,
//! `label` uint per vertex, faces as `uchar`-counted `int` lists. OBJ: `v x
//! y z r g b` (colours in [0, 1], the common vertex-colour extension) and
//! 1-based `f` lines.

use std::io::Write;
use std::path::Path;

use crate::GpuError;
use crate::mesh::Mesh;

/// The mesh as a binary PLY file.
pub fn ply_bytes(mesh: &Mesh) -> Vec<u8> {
    let mut out = Vec::new();
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment unif mesh, metres, per-vertex part colours\n\
         element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uint label\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.positions.len(),
        mesh.triangles.len()
    );
    out.extend_from_slice(header.as_bytes());
    for ((p, c), l) in mesh
        .positions
        .iter()
        .zip(mesh.vertex_colours())
        .zip(&mesh.labels)
    {
        for v in p.to_array() {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&c);
        out.extend_from_slice(&l.to_le_bytes());
    }
    for t in &mesh.triangles {
        out.push(3);
        for &i in t {
            out.extend_from_slice(&(i as i32).to_le_bytes());
        }
    }
    out
}

/// The mesh as OBJ text with vertex colours.
pub fn obj_string(mesh: &Mesh) -> String {
    use std::fmt::Write as _;
    let mut s = String::from("# unif mesh, metres, per-vertex part colours (v x y z r g b)\n");
    for (p, c) in mesh.positions.iter().zip(mesh.vertex_colours()) {
        let _ = writeln!(
            s,
            "v {} {} {} {:.4} {:.4} {:.4}",
            p.x,
            p.y,
            p.z,
            c[0] as f32 / 255.0,
            c[1] as f32 / 255.0,
            c[2] as f32 / 255.0
        );
    }
    for t in &mesh.triangles {
        let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s
}

pub(crate) fn write_file(path: &Path, bytes: &[u8]) -> Result<(), GpuError> {
    let mut f = std::fs::File::create(path).map_err(|e| GpuError::io(path, e))?;
    f.write_all(bytes).map_err(|e| GpuError::io(path, e))
}

/// Writes a PLY or OBJ file, chosen by the extension (`.ply`, `.obj`).
pub fn write_mesh(mesh: &Mesh, path: &Path) -> Result<(), GpuError> {
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("ply") => write_file(path, &ply_bytes(mesh)),
        Some(e) if e.eq_ignore_ascii_case("obj") => write_file(path, obj_string(mesh).as_bytes()),
        Some(e) if e.eq_ignore_ascii_case("glb") => {
            crate::gltf::write_glb(std::slice::from_ref(mesh), 1.0, path)
        }
        _ => Err(GpuError::io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "unknown mesh extension (use .ply, .obj or .glb)",
            ),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::tests::cube;

    #[test]
    fn ply_layout_round_trips() {
        let m = cube(1.0);
        let bytes = ply_bytes(&m);
        let end = b"end_header\n";
        let start = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
        let header = std::str::from_utf8(&bytes[..start]).unwrap();
        assert!(header.contains("element vertex 8\n") && header.contains("element face 12\n"));
        let body = &bytes[start..];
        assert_eq!(body.len(), 8 * (12 + 3 + 4) + 12 * 13);
        // Vertex 7: position (1, 1, 1), colour of label 7.
        let v7 = &body[7 * 19..8 * 19];
        let x = f32::from_le_bytes(v7[0..4].try_into().unwrap());
        assert_eq!(x, 1.0);
        assert_eq!(&v7[12..15], &crate::palette::part_colour(7));
        assert_eq!(u32::from_le_bytes(v7[15..19].try_into().unwrap()), 7);
        // Last face.
        let f = &body[8 * 19 + 11 * 13..];
        assert_eq!(f[0], 3);
        let idx: Vec<i32> = (0..3)
            .map(|k| i32::from_le_bytes(f[1 + 4 * k..5 + 4 * k].try_into().unwrap()))
            .collect();
        assert_eq!(idx, m.triangles[11].map(|i| i as i32).to_vec());
    }

    #[test]
    fn obj_has_colours_and_one_based_faces() {
        let m = cube(1.0);
        let s = obj_string(&m);
        let v: Vec<&str> = s.lines().filter(|l| l.starts_with("v ")).collect();
        let f: Vec<&str> = s.lines().filter(|l| l.starts_with("f ")).collect();
        assert_eq!((v.len(), f.len()), (8, 12));
        assert_eq!(v[1].split_whitespace().count(), 7);
        let first: Vec<u32> = f[0]
            .split_whitespace()
            .skip(1)
            .map(|x| x.parse().unwrap())
            .collect();
        assert_eq!(first, m.triangles[0].map(|i| i + 1).to_vec());
        let err = write_mesh(&m, Path::new("/nonexistent-dir/x.ply")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent-dir/x.ply"));
    }
}
