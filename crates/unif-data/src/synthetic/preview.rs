//! Preview pictures: shaded meshes (or scan points) of a few frames side by
//! side, written as PNG.

use std::path::Path;

use glam::Vec3;

use super::raster::{Camera, shade};
use crate::error::DataError;
use unif_mesh::Mesh;

/// Renders each mesh from the front-left at `size` pixels square and lays
/// the pictures out in one row; saves as PNG.
pub fn render_row(meshes: &[Mesh], size: usize, path: &Path) -> Result<(), DataError> {
    let tiles: Vec<Vec<[u8; 3]>> = meshes.iter().map(|m| render_mesh(m, size)).collect();
    let w = size * tiles.len().max(1);
    let mut img = image::RgbImage::new(w as u32, size as u32);
    for (t, tile) in tiles.iter().enumerate() {
        for (k, px) in tile.iter().enumerate() {
            img.put_pixel(
                (t * size + k % size) as u32,
                (k / size) as u32,
                image::Rgb(*px),
            );
        }
    }
    img.save(path)
        .map_err(|e| DataError::invalid(path, format!("cannot write PNG: {e}")))
}

/// One shaded picture of a mesh (a point cloud is drawn as small splats).
pub fn render_mesh(mesh: &Mesh, size: usize) -> Vec<[u8; 3]> {
    let (lo, hi) = mesh.bounds().unwrap_or((Vec3::ZERO, Vec3::ONE));
    let centre = (lo + hi) * 0.5;
    let eye = centre + Vec3::new(1.2, 0.1, 3.6);
    let cam = Camera {
        eye,
        target: centre,
        fov_y: 0.62,
        width: size,
        height: size,
    };
    let bg = [236, 236, 240];
    if !mesh.triangles.is_empty() {
        return shade(mesh, &cam, bg);
    }
    // Point splats with headlight shading from the normals.
    let mut img = vec![bg; size * size];
    let mut depth = vec![f32::INFINITY; size * size];
    let light = (eye - centre).normalize();
    for (i, p) in mesh.positions.iter().enumerate() {
        let Some((x, y, z)) = cam.project(*p) else {
            continue;
        };
        let n = mesh.normals.as_ref().map_or(Vec3::Z, |n| n[i]);
        let s = 0.25 + 0.75 * n.dot(light).abs();
        let c = [(90.0 * s) as u8, (140.0 * s) as u8, (200.0 * s) as u8];
        for dy in -1i32..=1 {
            for dx in -1i32..=1 {
                let (px, py) = (x as i32 + dx, y as i32 + dy);
                if px < 0 || py < 0 || px >= size as i32 || py >= size as i32 {
                    continue;
                }
                let k = py as usize * size + px as usize;
                if z < depth[k] {
                    depth[k] = z;
                    img[k] = c;
                }
            }
        }
    }
    img
}
