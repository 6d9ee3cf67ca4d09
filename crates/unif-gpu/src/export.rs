//! PLY and OBJ files of meshes with per-vertex part colours, through
//! unif-data's writers (`unif_data::ply`, `unif_data::obj`): binary
//! little-endian PLY with `x y z`, `nx ny nz` (float) and `red green blue`
//! (uchar) per vertex and `uchar`-counted `int` faces; OBJ with `v x y z r g
//! b` (colours in [0, 1]), `vn` normals and 1-based `f a//a …` faces. The part
//! label is carried by the colour ([`crate::palette`]); GLB goes through
//! [`crate::gltf`].

use std::io::Write;
use std::path::Path;

use unif_data::ply::PlyFormat;

use crate::GpuError;
use crate::mesh::Mesh;

impl Mesh {
    /// The mesh as unif-data's mesh: positions, triangles, area-weighted
    /// vertex normals and part colours (sRGB).
    pub fn to_data_mesh(&self) -> unif_data::Mesh {
        unif_data::Mesh {
            vertices: self.positions.clone(),
            faces: self.triangles.clone(),
            normals: Some(self.vertex_normals()),
            colors: Some(self.vertex_colours()),
        }
    }
}

fn invalid(m: String) -> GpuError {
    GpuError::Config(format!("mesh cannot be written: {m}"))
}

/// The mesh as a binary PLY file.
pub fn ply_bytes(mesh: &Mesh) -> Result<Vec<u8>, GpuError> {
    unif_data::ply::encode_ply(&mesh.to_data_mesh(), PlyFormat::BinaryLittleEndian).map_err(invalid)
}

/// The mesh as OBJ text with vertex colours and normals.
pub fn obj_string(mesh: &Mesh) -> Result<String, GpuError> {
    unif_data::obj::encode_obj(&mesh.to_data_mesh()).map_err(invalid)
}

pub(crate) fn write_file(path: &Path, bytes: &[u8]) -> Result<(), GpuError> {
    let mut f = std::fs::File::create(path).map_err(|e| GpuError::io(path, e))?;
    f.write_all(bytes).map_err(|e| GpuError::io(path, e))
}

/// Writes a PLY, OBJ or GLB file, chosen by the extension.
pub fn write_mesh(mesh: &Mesh, path: &Path) -> Result<(), GpuError> {
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("ply") => write_file(path, &ply_bytes(mesh)?),
        Some(e) if e.eq_ignore_ascii_case("obj") => write_file(path, obj_string(mesh)?.as_bytes()),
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
    use crate::palette::part_colour;

    #[test]
    fn ply_round_trips_through_unif_data() {
        let m = cube(1.0);
        let bytes = ply_bytes(&m).unwrap();
        let end = b"end_header\n";
        let start = bytes.windows(end.len()).position(|w| w == end).unwrap();
        let header = std::str::from_utf8(&bytes[..start]).unwrap();
        assert!(header.contains("binary_little_endian") && header.contains("element vertex 8\n"));
        let back = unif_data::ply::parse_ply(&bytes, Path::new("cube.ply")).unwrap();
        assert_eq!(back.vertices, m.positions);
        assert_eq!(back.faces, m.triangles);
        let colours = back.colors.unwrap();
        for (c, &l) in colours.iter().zip(&m.labels) {
            assert_eq!(*c, part_colour(l));
        }
        let n = back.normals.unwrap();
        assert!((n[0] - glam::Vec3::splat(-1.0).normalize()).length() < 1e-5);
    }

    #[test]
    fn obj_has_colours_normals_and_one_based_faces() {
        let m = cube(1.0);
        let s = obj_string(&m).unwrap();
        let v: Vec<&str> = s.lines().filter(|l| l.starts_with("v ")).collect();
        let f: Vec<&str> = s.lines().filter(|l| l.starts_with("f ")).collect();
        assert_eq!((v.len(), f.len()), (8, 12));
        assert_eq!(v[1].split_whitespace().count(), 7);
        let first: Vec<u32> = f[0]
            .split_whitespace()
            .skip(1)
            .map(|x| x.split('/').next().unwrap().parse().unwrap())
            .collect();
        assert_eq!(first, m.triangles[0].map(|i| i + 1).to_vec());
        let dir = std::env::temp_dir().join(format!("unif-gpu-export-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cube.obj");
        write_mesh(&m, &path).unwrap();
        let back = unif_data::obj::read_obj(&path).unwrap();
        assert_eq!(back.faces.len(), 12);
        // The OBJ reader may reorder vertices: compare the sets of colours.
        let mut got = back.colors.unwrap();
        let mut want: Vec<[u8; 3]> = m.labels.iter().map(|&l| part_colour(l)).collect();
        got.sort_unstable();
        want.sort_unstable();
        assert_eq!(got, want);
        let err = write_mesh(&m, Path::new("/nonexistent-dir/x.ply")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent-dir/x.ply"));
    }
}
