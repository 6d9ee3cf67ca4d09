//! A triangle mesh (or a bare point cloud when `faces` is empty), metres,
//! world frame unless its owner says otherwise.

use glam::Vec3;

use crate::rng::Rng;

/// Vertices, triangles (counter-clockwise seen from outside) and optional
/// per-vertex unit normals and RGB colours.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    pub vertices: Vec<Vec3>,
    pub faces: Vec<[u32; 3]>,
    pub normals: Option<Vec<Vec3>>,
    pub colors: Option<Vec<[u8; 3]>>,
}

impl Mesh {
    /// A mesh from vertices and faces, no normals or colours.
    pub fn new(vertices: Vec<Vec3>, faces: Vec<[u32; 3]>) -> Self {
        Self {
            vertices,
            faces,
            normals: None,
            colors: None,
        }
    }

    /// Checks that face indices are in range, lengths of normals/colours
    /// match the vertices and every coordinate is finite.
    pub fn validate(&self) -> Result<(), String> {
        let n = self.vertices.len();
        if let Some(i) = self.vertices.iter().position(|v| !v.is_finite()) {
            return Err(format!("vertex {i} is not finite"));
        }
        if let Some(normals) = &self.normals {
            if normals.len() != n {
                return Err(format!("{} normals for {n} vertices", normals.len()));
            }
            if let Some(i) = normals.iter().position(|v| !v.is_finite()) {
                return Err(format!("normal {i} is not finite"));
            }
        }
        if let Some(colors) = &self.colors
            && colors.len() != n
        {
            return Err(format!("{} colours for {n} vertices", colors.len()));
        }
        for (f, face) in self.faces.iter().enumerate() {
            if let Some(&i) = face.iter().find(|&&i| i as usize >= n) {
                return Err(format!("face {f} uses vertex {i}, there are {n}"));
            }
        }
        Ok(())
    }

    /// Area-weighted vertex normals from the faces (unit length; a vertex on
    /// no face, or only on degenerate faces, gets +y).
    pub fn vertex_normals_from_faces(&self) -> Vec<Vec3> {
        let mut acc = vec![Vec3::ZERO; self.vertices.len()];
        for f in &self.faces {
            let [a, b, c] = f.map(|i| self.vertices[i as usize]);
            // Cross product length is twice the area: area weighting.
            let n = (b - a).cross(c - a);
            for &i in f {
                acc[i as usize] += n;
            }
        }
        acc.into_iter()
            .map(|n| n.try_normalize().unwrap_or(Vec3::Y))
            .collect()
    }

    /// Total surface area, square metres.
    pub fn area(&self) -> f32 {
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| self.vertices[i as usize]);
                0.5 * (b - a).cross(c - a).length()
            })
            .sum()
    }

    /// Axis-aligned bounding box (min, max); `None` without vertices.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        bounds(&self.vertices)
    }

    /// `count` points uniformly distributed by area on the surface, with the
    /// faces' geometric unit normals; seeded. Empty without faces.
    pub fn sample_surface(&self, count: usize, seed: u64) -> (Vec<Vec3>, Vec<Vec3>) {
        if self.faces.is_empty() || count == 0 {
            return (Vec::new(), Vec::new());
        }
        let mut cdf = Vec::with_capacity(self.faces.len());
        let mut total = 0.0f64;
        for f in &self.faces {
            let [a, b, c] = f.map(|i| self.vertices[i as usize]);
            total += 0.5 * (b - a).cross(c - a).length() as f64;
            cdf.push(total);
        }
        let mut rng = Rng::new(seed);
        let mut points = Vec::with_capacity(count);
        let mut normals = Vec::with_capacity(count);
        for _ in 0..count {
            let t = rng.uniform() * total;
            let fi = cdf.partition_point(|&c| c < t).min(self.faces.len() - 1);
            let [a, b, c] = self.faces[fi].map(|i| self.vertices[i as usize]);
            let (mut u, mut v) = (rng.uniform() as f32, rng.uniform() as f32);
            if u + v > 1.0 {
                u = 1.0 - u;
                v = 1.0 - v;
            }
            points.push(a + (b - a) * u + (c - a) * v);
            normals.push((b - a).cross(c - a).try_normalize().unwrap_or(Vec3::Y));
        }
        (points, normals)
    }
}

/// Axis-aligned bounding box (min, max) of points; `None` when empty.
pub fn bounds(points: &[Vec3]) -> Option<(Vec3, Vec3)> {
    let first = *points.first()?;
    Some(
        points
            .iter()
            .fold((first, first), |(lo, hi), &p| (lo.min(p), hi.max(p))),
    )
}

#[cfg(test)]
pub(crate) mod test_meshes {
    use super::*;

    /// A unit cube (side 1, centred at the origin), outward CCW faces.
    pub fn cube() -> Mesh {
        let v: Vec<Vec3> = (0..8)
            .map(|i| {
                Vec3::new(
                    (i & 1) as f32 - 0.5,
                    ((i >> 1) & 1) as f32 - 0.5,
                    ((i >> 2) & 1) as f32 - 0.5,
                )
            })
            .collect();
        let quads = [
            [0, 2, 3, 1], // -z
            [4, 5, 7, 6], // +z
            [0, 1, 5, 4], // -y
            [2, 6, 7, 3], // +y
            [0, 4, 6, 2], // -x
            [1, 3, 7, 5], // +x
        ];
        let mut faces = Vec::new();
        for q in quads {
            faces.push([q[0], q[1], q[2]]);
            faces.push([q[0], q[2], q[3]]);
        }
        Mesh::new(v, faces)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use test_meshes::cube;

    #[test]
    fn cube_normals_point_outward_and_area_is_six() {
        let m = cube();
        assert!(m.validate().is_ok());
        assert!((m.area() - 6.0).abs() < 1e-5);
        for (v, n) in m.vertices.iter().zip(m.vertex_normals_from_faces()) {
            assert!((n.length() - 1.0).abs() < 1e-5);
            assert!(n.dot(*v) > 0.0, "normal {n} at {v} points inward");
        }
    }

    #[test]
    fn surface_samples_lie_on_the_cube_with_outward_normals() {
        let m = cube();
        let (p, n) = m.sample_surface(2000, 7);
        assert_eq!(p.len(), 2000);
        for (p, n) in p.iter().zip(&n) {
            let m = p.abs().max_element();
            assert!((m - 0.5).abs() < 1e-5, "{p} not on the surface");
            assert!(n.dot(*p) > 0.0);
        }
        // Area-uniform: each of the 6 faces gets about 1/6.
        let top = p.iter().filter(|p| p.y > 0.4999).count();
        assert!((top as f32 - 2000.0 / 6.0).abs() < 60.0, "{top}");
        assert_eq!(m.sample_surface(2000, 7).0, p, "seeded");
    }

    #[test]
    fn validate_catches_bad_indices_and_lengths() {
        let mut m = cube();
        m.faces.push([0, 1, 8]);
        assert!(m.validate().unwrap_err().contains("vertex 8"));
        let mut m = cube();
        m.normals = Some(vec![Vec3::Y; 3]);
        assert!(m.validate().is_err());
    }
}
