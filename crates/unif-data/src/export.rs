//! Mesh files by extension: PLY (binary little-endian: `x y z`, `nx ny nz`
//! float, `red green blue` uchar per vertex, `uchar`-counted `int` faces),
//! OBJ (`v x y z r g b` with colours in [0, 1], `vn` normals, 1-based
//! `f a//a …`) and GLB (`unif_mesh::gltf`). Normals are the mesh's or
//! area-weighted from its triangles; colours are the mesh's or the part
//! palette of its labels, so the part label survives in the colour.

use std::path::Path;

use unif_mesh::Mesh;

use crate::DataError;
use crate::ply::PlyFormat;

fn invalid(path: &Path, source: unif_mesh::mesh::InvalidMesh) -> DataError {
    DataError::InvalidMesh {
        path: path.to_path_buf(),
        source,
    }
}

/// The mesh as a binary PLY file's bytes.
pub fn ply_bytes(mesh: &Mesh) -> Result<Vec<u8>, unif_mesh::mesh::InvalidMesh> {
    crate::ply::encode_ply(
        &mesh.with_export_attributes(),
        PlyFormat::BinaryLittleEndian,
    )
}

/// The mesh as OBJ text with vertex colours and normals.
pub fn obj_string(mesh: &Mesh) -> Result<String, unif_mesh::mesh::InvalidMesh> {
    crate::obj::encode_obj(&mesh.with_export_attributes())
}

/// Writes `bytes` to `path` (the folder must exist; the error names the file).
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), DataError> {
    std::fs::write(path, bytes).map_err(|e| DataError::io(path, e))
}

/// Writes a PLY, OBJ or GLB file, chosen by the extension (any case).
pub fn write_mesh(mesh: &Mesh, path: &Path) -> Result<(), DataError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let bytes = match ext.as_deref() {
        Some("ply") => ply_bytes(mesh).map_err(|e| invalid(path, e))?,
        Some("obj") => obj_string(mesh).map_err(|e| invalid(path, e))?.into_bytes(),
        Some("glb") => {
            unif_mesh::gltf::glb_bytes(std::slice::from_ref(mesh), 1.0).map_err(|source| {
                DataError::Glb {
                    path: path.to_path_buf(),
                    source,
                }
            })?
        }
        _ => {
            return Err(DataError::MeshExtension {
                path: path.to_path_buf(),
            });
        }
    };
    write_file(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use unif_mesh::mesh::test_meshes::cube;
    use unif_mesh::palette::part_colour;

    #[test]
    fn ply_round_trips() {
        let m = cube(1.0);
        let bytes = ply_bytes(&m).unwrap();
        let end = b"end_header\n";
        let start = bytes.windows(end.len()).position(|w| w == end).unwrap();
        let header = std::str::from_utf8(&bytes[..start]).unwrap();
        assert!(header.contains("binary_little_endian") && header.contains("element vertex 8\n"));
        let back = crate::ply::parse_ply(&bytes, Path::new("cube.ply")).unwrap();
        assert_eq!(back.positions, m.positions);
        assert_eq!(back.triangles, m.triangles);
        let colours = back.colors.unwrap();
        for (c, &l) in colours.iter().zip(m.labels.as_ref().unwrap()) {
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
        let dir = crate::test_dir("export-obj");
        let path = dir.join("cube.obj");
        write_mesh(&m, &path).unwrap();
        let back = crate::obj::read_obj(&path).unwrap();
        assert_eq!(back.triangles.len(), 12);
        // The OBJ reader may reorder vertices: compare the sets of colours.
        let mut got = back.colors.unwrap();
        let mut want: Vec<[u8; 3]> = m
            .labels
            .as_ref()
            .unwrap()
            .iter()
            .map(|&l| part_colour(l))
            .collect();
        got.sort_unstable();
        want.sort_unstable();
        assert_eq!(got, want);
        let err = write_mesh(&m, Path::new("/nonexistent-dir/x.ply")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent-dir/x.ply"));
        let err = write_mesh(&m, &dir.join("x.stl")).unwrap_err();
        assert!(matches!(err, DataError::MeshExtension { .. }), "{err}");
    }
}
