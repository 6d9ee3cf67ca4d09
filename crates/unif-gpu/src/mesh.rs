//! A triangle mesh with a part label per vertex (world frame, metres).

use std::collections::HashMap;

use glam::Vec3;

use crate::palette::part_colour;

#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions (metres).
    pub positions: Vec<Vec3>,
    /// Counter-clockwise seen from outside (normals point to F > 0).
    pub triangles: Vec<[u32; 3]>,
    /// Part label per vertex.
    pub labels: Vec<u32>,
}

impl Mesh {
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Surface area, m².
    pub fn area(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize].as_dvec3());
                0.5 * (b - a).cross(c - a).length()
            })
            .sum()
    }

    /// Enclosed volume by the divergence theorem, m³ (positive for outward
    /// orientation; meaningful for closed meshes).
    pub fn volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize].as_dvec3());
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    /// Edges used by a number of triangles other than two (none for a
    /// closed, edge-manifold mesh), as sorted vertex pairs.
    pub fn boundary_edges(&self) -> Vec<(u32, u32)> {
        let mut count: HashMap<(u32, u32), i32> = HashMap::new();
        for t in &self.triangles {
            for e in 0..3 {
                let (a, b) = (t[e], t[(e + 1) % 3]);
                *count.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        let mut edges: Vec<(u32, u32)> = count
            .into_iter()
            .filter(|&(_, c)| c != 2)
            .map(|(e, _)| e)
            .collect();
        edges.sort_unstable();
        edges
    }

    pub fn boundary_edge_count(&self) -> usize {
        self.boundary_edges().len()
    }

    /// Area-weighted vertex normals (unit; world frame).
    pub fn vertex_normals(&self) -> Vec<Vec3> {
        let mut n = vec![Vec3::ZERO; self.positions.len()];
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.positions[i as usize]);
            let face = (b - a).cross(c - a);
            for &i in t {
                n[i as usize] += face;
            }
        }
        n.iter().map(|v| v.normalize_or(Vec3::Y)).collect()
    }

    /// sRGB colour per vertex from the part palette.
    pub fn vertex_colours(&self) -> Vec<[u8; 3]> {
        self.labels.iter().map(|&l| part_colour(l)).collect()
    }

    /// Moves every vertex by `offset` (metres).
    pub fn translate(&mut self, offset: Vec3) {
        for p in &mut self.positions {
            *p += offset;
        }
    }

    /// Axis-aligned bounds (min, max), or `None` without vertices.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let first = *self.positions.first()?;
        Some(
            self.positions
                .iter()
                .fold((first, first), |(lo, hi), &p| (lo.min(p), hi.max(p))),
        )
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// An axis-aligned cube [0, s]³, outward triangles.
    pub(crate) fn cube(s: f32) -> Mesh {
        let positions = (0..8)
            .map(|i| Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32) * s)
            .collect();
        let quads = [
            [0, 2, 3, 1], // z = 0, normal −z
            [4, 5, 7, 6], // z = s
            [0, 1, 5, 4], // y = 0
            [2, 6, 7, 3], // y = s
            [0, 4, 6, 2], // x = 0
            [1, 3, 7, 5], // x = s
        ];
        let triangles = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        Mesh {
            positions,
            triangles,
            labels: (0..8).collect(),
        }
    }

    #[test]
    fn cube_measures() {
        let m = cube(2.0);
        assert!((m.area() - 24.0).abs() < 1e-9);
        assert!((m.volume() - 8.0).abs() < 1e-9);
        assert_eq!(m.boundary_edge_count(), 0);
        let mut open = m.clone();
        open.triangles.pop();
        assert_eq!(open.boundary_edge_count(), 3);
        let n = m.vertex_normals();
        assert!((n[0] - Vec3::splat(-1.0).normalize()).length() < 1e-5);
    }
}
