//! A small CPU rasteriser: perspective pinhole cameras, z-buffered
//! triangles with per-pixel face id and barycentrics. Used for the scan
//! simulation (depth from virtual viewpoints) and for preview pictures.

use glam::{Mat3, Vec3};

use unif_mesh::Mesh;

/// A pinhole camera looking from `eye` at `target` (world frame, metres).
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    /// Camera position, metres, world frame.
    pub eye: Vec3,
    /// The point looked at, metres, world frame.
    pub target: Vec3,
    /// Vertical field of view, radians.
    pub fov_y: f32,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
}

impl Camera {
    /// Rows of the world-to-camera rotation: right, up, forward.
    fn basis(&self) -> Mat3 {
        let f = (self.target - self.eye).normalize();
        let r = f.cross(Vec3::Y).try_normalize().unwrap_or(Vec3::X);
        let u = r.cross(f);
        Mat3::from_cols(r, u, f).transpose()
    }

    /// Pixel coordinates (x right, y down) and depth along the view axis.
    pub fn project(&self, p: Vec3) -> Option<(f32, f32, f32)> {
        let c = self.basis() * (p - self.eye);
        if c.z <= 1e-4 {
            return None;
        }
        let f = 0.5 * self.height as f32 / (0.5 * self.fov_y).tan();
        Some((
            0.5 * self.width as f32 + f * c.x / c.z,
            0.5 * self.height as f32 - f * c.y / c.z,
            c.z,
        ))
    }

    /// Unit ray direction through pixel centre (x, y).
    pub fn ray(&self, x: f32, y: f32) -> Vec3 {
        let f = 0.5 * self.height as f32 / (0.5 * self.fov_y).tan();
        let c = Vec3::new(
            (x - 0.5 * self.width as f32) / f,
            -(y - 0.5 * self.height as f32) / f,
            1.0,
        );
        (self.basis().transpose() * c).normalize()
    }
}

/// What each pixel sees: depth, face and barycentric coordinates.
pub struct Frame {
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Depth along the view axis per pixel, row-major, metres (∞: nothing hit).
    pub depth: Vec<f32>,
    /// Triangle index per pixel (`u32::MAX`: nothing hit).
    pub face: Vec<u32>,
    /// Perspective-correct barycentric coordinates in that triangle per pixel.
    pub bary: Vec<[f32; 3]>,
}

/// Rasterises the mesh's faces (both sides) from the camera.
pub fn rasterise(mesh: &Mesh, cam: &Camera) -> Frame {
    let (w, h) = (cam.width, cam.height);
    let mut fr = Frame {
        width: w,
        height: h,
        depth: vec![f32::INFINITY; w * h],
        face: vec![u32::MAX; w * h],
        bary: vec![[0.0; 3]; w * h],
    };
    let proj: Vec<Option<(f32, f32, f32)>> =
        mesh.positions.iter().map(|&v| cam.project(v)).collect();
    for (fi, f) in mesh.triangles.iter().enumerate() {
        let [Some(a), Some(b), Some(c)] = f.map(|i| proj[i as usize]) else {
            continue;
        };
        let area = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
        if area.abs() < 1e-9 {
            continue;
        }
        let x0 = a.0.min(b.0).min(c.0).floor().max(0.0) as usize;
        let x1 = (a.0.max(b.0).max(c.0).ceil() as isize).min(w as isize - 1);
        let y0 = a.1.min(b.1).min(c.1).floor().max(0.0) as usize;
        let y1 = (a.1.max(b.1).max(c.1).ceil() as isize).min(h as isize - 1);
        if x1 < 0 || y1 < 0 {
            continue;
        }
        for y in y0..=y1 as usize {
            for x in x0..=x1 as usize {
                let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
                let wa = ((b.0 - px) * (c.1 - py) - (b.1 - py) * (c.0 - px)) / area;
                let wb = ((c.0 - px) * (a.1 - py) - (c.1 - py) * (a.0 - px)) / area;
                let wc = 1.0 - wa - wb;
                if wa < 0.0 || wb < 0.0 || wc < 0.0 {
                    continue;
                }
                // Perspective-correct barycentrics.
                let (ia, ib, ic) = (wa / a.2, wb / b.2, wc / c.2);
                let s = ia + ib + ic;
                let z = 1.0 / s;
                let k = y * w + x;
                if z < fr.depth[k] {
                    fr.depth[k] = z;
                    fr.face[k] = fi as u32;
                    fr.bary[k] = [ia / s, ib / s, ic / s];
                }
            }
        }
    }
    fr
}

/// A shaded RGB picture of a coloured mesh (Lambert + ambient, headlight).
pub fn shade(mesh: &Mesh, cam: &Camera, background: [u8; 3]) -> Vec<[u8; 3]> {
    let fr = rasterise(mesh, cam);
    let normals = mesh
        .normals
        .clone()
        .unwrap_or_else(|| mesh.vertex_normals());
    let light = (Vec3::new(0.4, 0.8, 0.0) + (cam.eye - cam.target).normalize()).normalize();
    (0..fr.depth.len())
        .map(|k| {
            let fi = fr.face[k];
            if fi == u32::MAX {
                return background;
            }
            let f = mesh.triangles[fi as usize];
            let b = fr.bary[k];
            let n = (normals[f[0] as usize] * b[0]
                + normals[f[1] as usize] * b[1]
                + normals[f[2] as usize] * b[2])
                .normalize_or_zero();
            let view = -cam.ray((k % fr.width) as f32 + 0.5, (k / fr.width) as f32 + 0.5);
            let n = if n.dot(view) < 0.0 { -n } else { n };
            let lambert = n.dot(light).max(0.0);
            let col = match &mesh.colors {
                Some(c) => {
                    let mut acc = Vec3::ZERO;
                    for i in 0..3 {
                        let ci = c[f[i] as usize];
                        acc += Vec3::new(ci[0] as f32, ci[1] as f32, ci[2] as f32) * b[i];
                    }
                    acc
                }
                None => Vec3::splat(200.0),
            };
            let s = 0.3 + 0.75 * lambert;
            let o = (col * s).min(Vec3::splat(255.0));
            [o.x as u8, o.y as u8, o.z as u8]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use unif_mesh::mesh::test_meshes::centred_cube as cube;

    #[test]
    fn cube_seen_from_front_has_depth_of_its_front_face() {
        let cam = Camera {
            eye: Vec3::new(0.0, 0.0, 3.0),
            target: Vec3::ZERO,
            fov_y: 0.8,
            width: 64,
            height: 64,
        };
        let fr = rasterise(&cube(), &cam);
        let centre = fr.depth[32 * 64 + 32];
        assert!((centre - 2.5).abs() < 1e-3, "{centre}");
        assert!(fr.depth[0].is_infinite());
        // Projection and ray agree.
        let (x, y, _) = cam.project(Vec3::new(0.3, 0.2, 0.5)).unwrap();
        let r = cam.ray(x, y);
        let want = (Vec3::new(0.3, 0.2, 0.5) - cam.eye).normalize();
        assert!((r - want).length() < 1e-4);
        // +x of the world is on the right of the picture seen from +z.
        let (xr, _, _) = cam.project(Vec3::new(0.5, 0.0, 0.0)).unwrap();
        assert!(xr > 32.0);
    }
}
