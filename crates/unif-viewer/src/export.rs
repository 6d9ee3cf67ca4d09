//! Writing what the viewer shows: the extracted mesh as PLY (unif-data, with
//! normals and part colours) or GLB (unif-mesh), and screenshots as PNG.

use std::path::Path;

use unif_mesh::Mesh;

use crate::ViewerError;

/// Writes `mesh` by the extension of `path`: `.ply` (binary, the model's
/// frame, as the scans) or `.glb`; with `floor_under` (the posed pelvis,
/// world), the GLB's origin goes to the floor under it (x/z of the pelvis and
/// the mesh's lowest point at 0), as `unif mesh` does for GLB.
pub fn export_mesh(
    mesh: &Mesh,
    path: &Path,
    floor_under: Option<glam::Vec3>,
) -> Result<(), ViewerError> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("ply") => Ok(unif_data::export::write_mesh(mesh, path)?),
        Some("glb") => {
            let mut placed = mesh.clone();
            if let (Some(pelvis), Some((lo, _))) = (floor_under, mesh.bounds()) {
                placed.translate(unif_mesh::rig::floor_offset(pelvis, lo.y));
            }
            Ok(unif_mesh::gltf::write_glb(
                std::slice::from_ref(&placed),
                1.0 / 30.0,
                path,
            )?)
        }
        _ => Err(ViewerError::Export {
            path: path.to_path_buf(),
            message: "unknown mesh format (use .ply or .glb)".into(),
        }),
    }
}

/// Writes an egui screenshot as PNG (alpha dropped: the window is opaque).
pub fn write_screenshot(image: &egui::ColorImage, path: &Path) -> Result<(), ViewerError> {
    let [w, h] = image.size;
    let mut rgb = image::RgbImage::new(w as u32, h as u32);
    for (px, c) in rgb.pixels_mut().zip(&image.pixels) {
        *px = image::Rgb([c.r(), c.g(), c.b()]);
    }
    rgb.save_with_format(path, image::ImageFormat::Png)
        .map_err(|source| ViewerError::Image {
            path: path.to_path_buf(),
            source,
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn tetra() -> Mesh {
        Mesh {
            positions: vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z],
            triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            labels: Some(vec![0, 1, 2, 3]),
            ..Mesh::default()
        }
    }

    #[test]
    fn ply_round_trip_keeps_geometry_and_part_colours() {
        let dir = std::env::temp_dir().join("unif-viewer-export-test");
        std::fs::create_dir_all(&dir).unwrap();
        let m = tetra();
        let p = dir.join("t.ply");
        export_mesh(&m, &p, None).unwrap();
        let back = unif_data::ply::read_ply(&p).unwrap();
        assert_eq!(back.positions, m.positions);
        assert_eq!(back.triangles, m.triangles);
        assert_eq!(back.colors.unwrap()[3], unif_mesh::palette::part_colour(3));
        let g = dir.join("t.glb");
        export_mesh(&m, &g, None).unwrap();
        assert_eq!(&std::fs::read(&g).unwrap()[..4], b"glTF");
        // On the floor: the lowest vertex at y = 0, the pelvis's x/z at 0.
        let pelvis = glam::Vec3::new(0.25, 0.5, -0.5);
        export_mesh(&m, &g, Some(pelvis)).unwrap();
        let doc = gltf::Gltf::from_slice(&std::fs::read(&g).unwrap()).unwrap();
        let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
        let blob = doc.blob.as_deref();
        let pos: Vec<[f32; 3]> = prim.reader(|_| blob).read_positions().unwrap().collect();
        let (lo, _) = m.bounds().unwrap();
        for (p, q) in pos.iter().zip(&m.positions) {
            let want = *q + glam::Vec3::new(-0.25, -lo.y, 0.5);
            assert!((glam::Vec3::from_array(*p) - want).length() < 1e-6);
        }
        assert!(pos.iter().map(|p| p[1]).fold(f32::INFINITY, f32::min).abs() < 1e-6);
        let e = export_mesh(&m, &dir.join("t.stl"), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("t.stl"), "{e}");
    }

    #[test]
    fn screenshot_png_has_the_pixels() {
        let dir = std::env::temp_dir().join("unif-viewer-export-test");
        std::fs::create_dir_all(&dir).unwrap();
        let mut img = egui::ColorImage::filled([3, 2], egui::Color32::from_rgb(10, 20, 30));
        img.pixels[4] = egui::Color32::from_rgb(200, 100, 50);
        let p = dir.join("s.png");
        write_screenshot(&img, &p).unwrap();
        let back = image::open(&p).unwrap().to_rgb8();
        assert_eq!(back.dimensions(), (3, 2));
        assert_eq!(back.get_pixel(1, 1).0, [200, 100, 50]);
        assert_eq!(back.get_pixel(0, 0).0, [10, 20, 30]);
    }
}
