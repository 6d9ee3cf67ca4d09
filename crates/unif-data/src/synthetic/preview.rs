//! Preview pictures: shaded meshes (or scan points) of a few frames side by
//! side, written as PNG.

use std::path::Path;

use glam::Vec3;

use super::raster::{Camera, shade};
use crate::error::DataError;
use unif_mesh::Mesh;

/// Smallest picture side, pixels.
pub const MIN_PREVIEW_SIZE: usize = 16;
/// Largest picture side, pixels.
pub const MAX_PREVIEW_SIZE: usize = 4096;
/// Most pixels of the whole row (64 Mi: 192 MB of RGB, as much again for
/// the tiles).
pub const MAX_PREVIEW_PIXELS: usize = 1 << 26;

/// Checks a row of `count` pictures of `size` pixels square: the side in
/// [`MIN_PREVIEW_SIZE`]..=[`MAX_PREVIEW_SIZE`], the whole row at most
/// [`MAX_PREVIEW_PIXELS`] (checked arithmetic). Returns the row's width and
/// height; the error says which bound and the values.
pub fn check_row(size: usize, count: usize) -> Result<(u32, u32), String> {
    if !(MIN_PREVIEW_SIZE..=MAX_PREVIEW_SIZE).contains(&size) {
        return Err(format!(
            "a picture side of {size} pixels is not in {MIN_PREVIEW_SIZE}..={MAX_PREVIEW_SIZE}"
        ));
    }
    let pixels = size
        .checked_mul(size)
        .and_then(|p| p.checked_mul(count.max(1)))
        .filter(|&p| p <= MAX_PREVIEW_PIXELS);
    let width = size
        .checked_mul(count.max(1))
        .and_then(|w| u32::try_from(w).ok());
    match (pixels, width) {
        (Some(_), Some(w)) => Ok((w, size as u32)),
        _ => Err(format!(
            "{count} pictures of {size}² pixels are more than {MAX_PREVIEW_PIXELS} pixels in \
             all; give fewer frames or a smaller size"
        )),
    }
}

/// Renders each mesh from the front-left at `size` pixels square and lays
/// the pictures out in one row; saves as PNG. `path` must end in `.png`;
/// the size is checked by [`check_row`]. Both are checked before anything
/// is rendered, and the picture is written to a temporary file beside
/// `path` and renamed, so a failure leaves no broken file at `path` (and
/// an old one as it was).
pub fn render_row(meshes: &[Mesh], size: usize, path: &Path) -> Result<(), DataError> {
    if crate::output::extension(path).as_deref() != Some("png") {
        return Err(DataError::invalid(
            path,
            "a preview is written as PNG: give a path ending in .png",
        ));
    }
    if path.is_dir() {
        return Err(DataError::invalid(path, "is a folder, not a file"));
    }
    let (w, h) =
        check_row(size, meshes.len()).map_err(|m| DataError::Config(format!("preview: {m}")))?;
    let tiles: Vec<Vec<[u8; 3]>> = meshes.iter().map(|m| render_mesh(m, size)).collect();
    let mut img = image::RgbImage::new(w, h);
    for (t, tile) in tiles.iter().enumerate() {
        for (k, px) in tile.iter().enumerate() {
            img.put_pixel(
                (t * size + k % size) as u32,
                (k / size) as u32,
                image::Rgb(*px),
            );
        }
    }
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| DataError::invalid(path, format!("cannot write PNG: {e}")))?;
    crate::output::atomic_write(path, |w| w.write_all(&png)).map_err(|e| DataError::io(path, e))
}

/// One shaded picture of a mesh (a point cloud is drawn as small splats),
/// `size` pixels square (see [`check_row`] for the sizes [`render_row`]
/// takes).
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

#[cfg(test)]
mod tests {
    use super::*;

    fn triangle() -> Mesh {
        Mesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]])
    }

    fn dir(name: &str) -> std::path::PathBuf {
        crate::test_dir(&format!("preview-{name}"))
    }

    /// `--size 100000` aborted on allocation and `--size 4294967296`
    /// wrapped size × size and panicked.
    #[test]
    fn sizes_are_bounded_with_checked_arithmetic() {
        assert_eq!(check_row(360, 3), Ok((1080, 360)));
        assert_eq!(check_row(16, 0), Ok((16, 16)));
        assert_eq!(check_row(4096, 4), Ok((16384, 4096)));
        for (size, count) in [
            (0, 1),
            (15, 1),
            (4097, 1),
            (100_000, 1),
            (usize::try_from(1u64 << 32).unwrap_or(usize::MAX), 1),
            (usize::MAX, 1),
        ] {
            let e = check_row(size, count).unwrap_err();
            assert!(e.contains("is not in 16..=4096"), "{size}: {e}");
        }
        for count in [5, 1 << 40, usize::MAX] {
            let e = check_row(4096, count).unwrap_err();
            assert!(e.contains("give fewer frames"), "{count}: {e}");
        }
        let d = dir("sizes");
        for size in [100_000, usize::try_from(1u64 << 32).unwrap_or(usize::MAX)] {
            let e = render_row(&[triangle()], size, &d.join("a.png")).unwrap_err();
            assert!(e.to_string().contains("is not in 16..=4096"), "{e}");
        }
        assert!(crate::test_entries(&d).is_empty());
    }

    /// A failing preview left a broken file at the output path: size 0
    /// gave a 12-byte invalid PNG (over an old picture), `z.jpg` a 0-byte
    /// file.
    #[test]
    fn a_failed_preview_leaves_no_file_and_the_old_one_as_it_was() {
        let d = dir("fail");
        let out = d.join("row.png");
        std::fs::write(&out, b"old picture").unwrap();
        assert!(render_row(&[triangle()], 0, &out).is_err());
        assert_eq!(std::fs::read(&out).unwrap(), b"old picture");
        let jpg = d.join("z.jpg");
        let e = render_row(&[triangle()], 32, &jpg).unwrap_err();
        assert!(e.to_string().contains(".png"), "{e}");
        assert!(!jpg.exists());
        // A folder in the way.
        std::fs::create_dir_all(d.join("sub.png")).unwrap();
        assert!(render_row(&[triangle()], 32, &d.join("sub.png")).is_err());
        assert_eq!(crate::test_entries(&d), ["row.png", "sub.png"]);
        // A good one replaces the old file, leaving no temporary file.
        render_row(&[triangle(), triangle()], 32, &out).unwrap();
        let img = image::open(&out).unwrap();
        assert_eq!((img.width(), img.height()), (64, 32));
        assert_eq!(crate::test_entries(&d), ["row.png", "sub.png"]);
    }
}
