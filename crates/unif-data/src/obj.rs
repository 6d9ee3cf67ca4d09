//! Wavefront OBJ reading (through tobj; all objects merged, polygons
//! triangulated) and writing (`v x y z [r g b]`, `vn`, `f a//a b//b c//c`).

use std::fmt::Write as _;
use std::path::Path;

use glam::Vec3;

use crate::error::DataError;
use unif_mesh::Mesh;
use unif_mesh::mesh::InvalidMesh;

/// Reads an OBJ file; normals and vertex colours are kept when every
/// object has them. A file with `v` lines and no faces is a point cloud
/// (vertices and colours, no normals). A file whose faces leave some `v`
/// lines unused (a partial mesh plus loose points, or a mesh's stray
/// unreferenced vertices) keeps every point: the unused vertices follow the
/// face vertices, in file order, and take the file normal of the nearest
/// face vertex where the faces have file normals (else a scan's normals
/// come from the faces, the loose points again taking the nearest face
/// vertex's, see [`crate::normals`]); colours are kept when every `v` line
/// has them. Material libraries (`mtllib`) are never opened:
/// colours come from the `v` lines, so a `mtllib` naming a device or a huge
/// file costs nothing.
pub fn read_obj(path: &Path) -> Result<Mesh, DataError> {
    let bytes =
        crate::input::read_bytes(path, crate::input::limits::MAX_MESH_FILE_BYTES, "OBJ file")?;
    parse_obj(&bytes, path)
}

/// Parses OBJ bytes; `path` only names the source in errors.
pub fn parse_obj(bytes: &[u8], path: &Path) -> Result<Mesh, DataError> {
    let opts = tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
    };
    let mut reader = std::io::BufReader::new(bytes);
    let (models, _) =
        tobj::load_obj_buf(&mut reader, &opts, |_| Ok((Vec::new(), Default::default())))
            .map_err(|e| DataError::parse(path, "OBJ", e))?;
    let mut mesh = Mesh::default();
    let mut normals = Vec::new();
    let mut colors = Vec::new();
    let (mut all_n, mut all_c) = (true, true);
    for m in &models {
        let m = &m.mesh;
        let base = mesh.positions.len() as u32;
        let n = m.positions.len() / 3;
        mesh.positions.extend(
            m.positions
                .chunks_exact(3)
                .map(|p| Vec3::new(p[0], p[1], p[2])),
        );
        if m.normals.len() == 3 * n {
            normals.extend(
                m.normals
                    .chunks_exact(3)
                    .map(|p| Vec3::new(p[0], p[1], p[2])),
            );
        } else {
            all_n = false;
        }
        if m.vertex_color.len() == 3 * n {
            colors.extend(
                m.vertex_color
                    .chunks_exact(3)
                    .map(|c| [0, 1, 2].map(|k| (c[k].clamp(0.0, 1.0) * 255.0).round() as u8)),
            );
        } else {
            all_c = false;
        }
        if m.indices.len() % 3 != 0 {
            return Err(DataError::malformed(
                path,
                "OBJ",
                "face indices not a multiple of 3",
            ));
        }
        mesh.triangles.extend(
            m.indices
                .chunks_exact(3)
                .map(|f| [f[0] + base, f[1] + base, f[2] + base]),
        );
    }
    if mesh.positions.is_empty() && models.iter().all(|m| m.mesh.indices.is_empty()) {
        // No faces: tobj keeps only vertices that faces use.
        mesh = point_cloud(bytes, path)?;
        all_n = false;
        all_c = mesh.colors.is_some();
        colors = mesh.colors.take().unwrap_or_default();
    } else {
        let used = vertices_in_faces(bytes);
        if used.contains(&false) {
            let cloud = point_cloud(bytes, path)?;
            let loose: Vec<usize> = (0..cloud.positions.len())
                .filter(|&i| used.get(i) == Some(&false))
                .collect();
            let faces_end = mesh.positions.len();
            mesh.positions
                .extend(loose.iter().map(|&i| cloud.positions[i]));
            match &cloud.colors {
                Some(c) if all_c => colors.extend(loose.iter().map(|&i| c[i])),
                _ => all_c = false,
            }
            if all_n {
                let known: Vec<bool> = (0..mesh.positions.len()).map(|i| i < faces_end).collect();
                normals.resize(mesh.positions.len(), Vec3::ZERO);
                crate::normals::fill_from_nearest(&mesh.positions, &known, &mut normals);
            }
        }
    }
    if mesh.positions.is_empty() {
        return Err(DataError::malformed(path, "OBJ", "no vertices"));
    }
    if all_n {
        mesh.normals = Some(normals);
    }
    if all_c {
        mesh.colors = Some(colors);
    }
    mesh.validate()
        .map_err(|m| DataError::malformed(path, "OBJ", m.0))?;
    Ok(mesh)
}

/// For each `v` line, whether a face uses it: the `f` (and `l`) lines of
/// three or more vertices, the ones tobj keeps. Indices are 1-based or,
/// when negative, relative to the `v` lines above; tobj has checked them.
fn vertices_in_faces(bytes: &[u8]) -> Vec<bool> {
    let mut used = Vec::new();
    for line in bytes.split(|&b| b == b'\n') {
        let line = String::from_utf8_lossy(line);
        let mut tok = line.split_whitespace();
        match tok.next() {
            Some("v") => used.push(false),
            Some("f" | "l") => {
                let corners: Vec<&str> = tok.collect();
                if corners.len() < 3 {
                    continue;
                }
                for c in corners {
                    let v = c.split('/').next().and_then(|v| v.parse::<i64>().ok());
                    let i = match v {
                        Some(v) if v < 0 => used.len() as i64 + v,
                        Some(v) => v - 1,
                        None => continue,
                    };
                    if let Some(u) = usize::try_from(i).ok().and_then(|i| used.get_mut(i)) {
                        *u = true;
                    }
                }
            }
            _ => {}
        }
    }
    used
}

/// The `v x y z [w] [r g b]` lines of an OBJ, all of them (a `w` divides
/// `x y z`, as tobj does).
fn point_cloud(bytes: &[u8], path: &Path) -> Result<Mesh, DataError> {
    let text = std::str::from_utf8(bytes)
        .map_err(|e| DataError::malformed(path, "OBJ", format!("not UTF-8 text: {e}")))?;
    let mut mesh = Mesh::default();
    let mut colors = Vec::new();
    let mut all_c = true;
    for (i, line) in text.lines().enumerate() {
        let mut tok = line.split_whitespace();
        if tok.next() != Some("v") {
            continue;
        }
        let mut vals = tok
            .map(|t| t.parse::<f32>())
            .collect::<Result<Vec<f32>, _>>()
            .map_err(|e| DataError::malformed(path, "OBJ", format!("line {}: {e}", i + 1)))?;
        match vals.len() {
            3 => all_c = false,
            4 => {
                // tobj refuses w = 0.
                let w = vals[3];
                vals[..3].iter_mut().for_each(|x| *x /= w);
                all_c = false;
            }
            6 | 7 => {
                let c = if vals.len() == 7 {
                    &vals[4..7]
                } else {
                    &vals[3..6]
                };
                colors.push([0, 1, 2].map(|k| (c[k].clamp(0.0, 1.0) * 255.0).round() as u8));
            }
            n => {
                return Err(DataError::malformed(
                    path,
                    "OBJ",
                    format!("line {}: a 'v' line with {n} numbers", i + 1),
                ));
            }
        }
        mesh.positions.push(Vec3::new(vals[0], vals[1], vals[2]));
    }
    if all_c && !mesh.positions.is_empty() {
        mesh.colors = Some(colors);
    }
    Ok(mesh)
}

/// Encodes a mesh as OBJ text (colours as `v x y z r g b` in [0, 1]).
pub fn encode_obj(mesh: &Mesh) -> Result<String, InvalidMesh> {
    mesh.validate()?;
    let mut s = String::from("# written by unif-data\n");
    for (i, v) in mesh.positions.iter().enumerate() {
        let _ = write!(s, "v {} {} {}", v.x, v.y, v.z);
        if let Some(c) = &mesh.colors {
            let c = c[i].map(|x| x as f32 / 255.0);
            let _ = write!(s, " {} {} {}", c[0], c[1], c[2]);
        }
        s.push('\n');
    }
    if let Some(n) = &mesh.normals {
        for n in n {
            let _ = writeln!(s, "vn {} {} {}", n.x, n.y, n.z);
        }
    }
    for f in &mesh.triangles {
        let [a, b, c] = f.map(|i| i + 1);
        if mesh.normals.is_some() {
            let _ = writeln!(s, "f {a}//{a} {b}//{b} {c}//{c}");
        } else {
            let _ = writeln!(s, "f {a} {b} {c}");
        }
    }
    Ok(s)
}

/// Writes a mesh as OBJ (see [`encode_obj`]).
pub fn write_obj(path: &Path, mesh: &Mesh) -> Result<(), DataError> {
    let text = encode_obj(mesh).map_err(|source| DataError::InvalidMesh {
        path: path.to_path_buf(),
        source,
    })?;
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    std::fs::write(path, text).map_err(|e| DataError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use unif_mesh::mesh::test_meshes::centred_cube as cube;

    #[test]
    fn round_trips_with_normals_and_colours() {
        let dir = crate::test_dir("obj_round_trip");
        let mut m = cube();
        m.normals = Some(m.vertex_normals());
        m.colors = Some((0..8).map(|i| [i as u8 * 36, 0, 255]).collect());
        let path = dir.join("cube.obj");
        write_obj(&path, &m).unwrap();
        let back = read_obj(&path).unwrap();
        assert_eq!(back.triangles.len(), 12);
        // tobj may reorder vertices with single_index; compare geometry per face.
        for (fa, fb) in m.triangles.iter().zip(&back.triangles) {
            for k in 0..3 {
                assert_eq!(m.positions[fa[k] as usize], back.positions[fb[k] as usize]);
                assert_eq!(
                    m.normals.as_ref().unwrap()[fa[k] as usize],
                    back.normals.as_ref().unwrap()[fb[k] as usize]
                );
                assert_eq!(
                    m.colors.as_ref().unwrap()[fa[k] as usize],
                    back.colors.as_ref().unwrap()[fb[k] as usize]
                );
            }
        }
        m.normals = None;
        m.colors = None;
        write_obj(&path, &m).unwrap();
        let back = read_obj(&path).unwrap();
        assert!(back.normals.is_none() && back.colors.is_none());
        assert_eq!(back.triangles.len(), m.triangles.len());
        for (fa, fb) in m.triangles.iter().zip(&back.triangles) {
            for k in 0..3 {
                assert_eq!(m.positions[fa[k] as usize], back.positions[fb[k] as usize]);
            }
        }
    }

    #[test]
    fn vertices_no_face_uses_are_kept_as_points() {
        // A triangle (with normals, one corner by a negative index) and two
        // loose points, one between the face's vertices in the file.
        let text = "v 0 0 0 1 0 0\nv 9 9 9 0 1 0\nv 1 0 0 0 0 1\nv 0 1 0 1 1 1\n\
                    vn 0 0 1\nf 1//1 3//1 -1//1\nv 2 4 6 0.5 0.5 0.5\n";
        let m = parse_obj(text.as_bytes(), Path::new("partial.obj")).unwrap();
        assert_eq!(m.triangles.len(), 1);
        assert_eq!(m.positions.len(), 5);
        assert_eq!(
            &m.positions[3..],
            &[Vec3::new(9.0, 9.0, 9.0), Vec3::new(2.0, 4.0, 6.0)],
            "the loose points follow the face vertices, in file order"
        );
        let face: Vec<Vec3> = m.triangles[0].map(|i| m.positions[i as usize]).to_vec();
        assert_eq!(face, [Vec3::ZERO, Vec3::X, Vec3::Y]);
        let colors = m.colors.as_ref().unwrap();
        assert_eq!((colors[3], colors[4]), ([0, 255, 0], [128, 128, 128]));
        // The face vertices keep their file normals; the loose points take
        // the nearest face vertex's (here every one is +z).
        assert_eq!(m.normals.as_deref(), Some(&[Vec3::Z; 5][..]));
        let (_, source) = crate::normals::scan_normals(&m, &[]);
        assert_eq!(source, crate::normals::NormalSource::File);
        // Without vn the faces give the normals, the loose points again the
        // nearest face vertex's: a stray vertex does not send the whole
        // mesh to the plane fit.
        let text =
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 5\nv 1 1 0\nv 3 0 0\nf 1 2 3\nf 2 5 3\nf 5 2 6\n";
        let m = parse_obj(text.as_bytes(), Path::new("stray.obj")).unwrap();
        assert!(m.normals.is_none() && m.positions.len() == 6);
        let (n, source) = crate::normals::scan_normals(&m, &[]);
        assert_eq!(source, crate::normals::NormalSource::Faces);
        assert!(n.iter().all(|v| (*v - Vec3::Z).length() < 1e-6), "{n:?}");
        // A point and a line statement are not faces: their vertices stay points.
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nv 6 6 6\nf 1 2 3\nl 4 5\n";
        let m = parse_obj(text.as_bytes(), Path::new("lines.obj")).unwrap();
        assert_eq!(m.positions.len(), 5);
        assert!(m.colors.is_none());
        // A `w` divides a loose point as tobj divides a face vertex.
        let text = "v 0 0 0 2\nv 2 0 0 2\nv 0 2 0 2\nv 2 4 6 2\nf 1 2 3\n";
        let m = parse_obj(text.as_bytes(), Path::new("w.obj")).unwrap();
        assert_eq!(
            m.positions[1..],
            [Vec3::X, Vec3::Y, Vec3::new(1.0, 2.0, 3.0)]
        );
        // A file whose faces use every vertex is read as before.
        let m = parse_obj(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", Path::new("t.obj")).unwrap();
        assert_eq!(m.positions.len(), 3);
    }

    #[test]
    fn malformed_obj_is_an_error_naming_the_file() {
        let dir = crate::test_dir("obj_bad");
        let path = dir.join("bad.obj");
        std::fs::write(&path, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n").unwrap();
        let err = read_obj(&path).unwrap_err().to_string();
        assert!(err.contains("bad.obj"), "{err}");
        std::fs::write(&path, "v 0 zero 0\n").unwrap();
        let err = read_obj(&path).unwrap_err().to_string();
        assert!(err.contains("bad.obj"), "{err}");
        let err = read_obj(&dir.join("missing.obj")).unwrap_err().to_string();
        assert!(err.contains("missing.obj"), "{err}");
    }
}
