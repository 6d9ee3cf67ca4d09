//! The triangle mesh of the workspace (metres, world frame unless its owner
//! says otherwise): extracted surfaces with a part label per vertex, raw
//! scans read from PLY/OBJ (optionally with normals and colours, or a bare
//! point cloud when `triangles` is empty), synthetic bodies.

use std::collections::HashMap;

use glam::Vec3;

use crate::palette::part_colour;

/// Vertices, triangles (counter-clockwise seen from outside, i.e. normals
/// point to F > 0) and optional per-vertex unit normals, sRGB colours and
/// part labels.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions (metres).
    pub positions: Vec<Vec3>,
    /// Vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
    /// Unit normal per vertex, if known (a scan's, or computed on export).
    pub normals: Option<Vec<Vec3>>,
    /// sRGB colour per vertex, if known.
    pub colors: Option<Vec<[u8; 3]>>,
    /// Part label per vertex (the mesher's argmin part), if known.
    pub labels: Option<Vec<u32>>,
}

/// Why a mesh is not well formed (an index out of range, lengths that do
/// not match, a non-finite coordinate).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidMesh(pub String);

impl Mesh {
    /// A mesh from positions and triangles, no normals, colours or labels.
    pub fn new(positions: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Self {
        Self {
            positions,
            triangles,
            ..Self::default()
        }
    }

    /// A mesh with a part label per vertex (what extraction makes).
    pub fn labelled(positions: Vec<Vec3>, triangles: Vec<[u32; 3]>, labels: Vec<u32>) -> Self {
        Self {
            positions,
            triangles,
            labels: Some(labels),
            ..Self::default()
        }
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Checks that triangle indices are in range, the lengths of normals,
    /// colours and labels match the vertices and every coordinate is finite.
    pub fn validate(&self) -> Result<(), InvalidMesh> {
        let n = self.positions.len();
        let bad = |m: String| Err(InvalidMesh(m));
        if let Some(i) = self.positions.iter().position(|v| !v.is_finite()) {
            return bad(format!("vertex {i} is not finite"));
        }
        if let Some(normals) = &self.normals {
            if normals.len() != n {
                return bad(format!("{} normals for {n} vertices", normals.len()));
            }
            if let Some(i) = normals.iter().position(|v| !v.is_finite()) {
                return bad(format!("normal {i} is not finite"));
            }
        }
        if let Some(colors) = &self.colors
            && colors.len() != n
        {
            return bad(format!("{} colours for {n} vertices", colors.len()));
        }
        if let Some(labels) = &self.labels
            && labels.len() != n
        {
            return bad(format!("{} labels for {n} vertices", labels.len()));
        }
        for (f, tri) in self.triangles.iter().enumerate() {
            if let Some(&i) = tri.iter().find(|&&i| i as usize >= n) {
                return bad(format!("face {f} uses vertex {i}, there are {n}"));
            }
        }
        Ok(())
    }

    /// The corners of triangle `t`.
    pub fn triangle(&self, t: usize) -> [Vec3; 3] {
        self.triangles[t].map(|i| self.positions[i as usize])
    }

    /// Unit normal of triangle `t` (counter-clockwise = outward); zero for a
    /// degenerate triangle.
    pub fn face_normal(&self, t: usize) -> Vec3 {
        let [a, b, c] = self.triangle(t);
        (b - a).cross(c - a).normalize_or_zero()
    }

    /// Part label of triangle `t`: the label two or three of its vertices
    /// share, else its first vertex's; `None` without labels.
    pub fn triangle_label(&self, t: usize) -> Option<u32> {
        let labels = self.labels.as_ref()?;
        let [a, b, c] = self.triangles[t].map(|i| labels[i as usize]);
        Some(if b == c { b } else { a })
    }

    /// Part label of vertex `v`, if labelled.
    pub fn label(&self, v: usize) -> Option<u32> {
        self.labels.as_ref().map(|l| l[v])
    }

    /// Surface area, m² (summed in f64).
    pub fn area(&self) -> f64 {
        (0..self.triangles.len())
            .map(|t| triangle_area(self.triangle(t)))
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

    /// Number of [`Mesh::boundary_edges`] (0 for a closed mesh).
    pub fn boundary_edge_count(&self) -> usize {
        self.boundary_edges().len()
    }

    /// Area-weighted vertex normals from the triangles (unit, world frame; a
    /// vertex on no triangle, or only on degenerate ones, gets +y).
    pub fn vertex_normals(&self) -> Vec<Vec3> {
        let mut n = vec![Vec3::ZERO; self.positions.len()];
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.positions[i as usize]);
            // The cross product's length is twice the area: area weighting.
            let face = (b - a).cross(c - a);
            for &i in t {
                n[i as usize] += face;
            }
        }
        n.iter().map(|v| v.normalize_or(Vec3::Y)).collect()
    }

    /// sRGB colour per vertex: the stored colours, else the part palette
    /// of the labels, else none.
    pub fn vertex_colours(&self) -> Option<Vec<[u8; 3]>> {
        if let Some(c) = &self.colors {
            return Some(c.clone());
        }
        self.labels
            .as_ref()
            .map(|l| l.iter().map(|&l| part_colour(l)).collect())
    }

    /// The mesh with what a file wants per vertex filled in: normals
    /// (area-weighted from the triangles when there are none) and colours
    /// (the part palette when there are labels but no colours).
    pub fn with_export_attributes(&self) -> Mesh {
        let mut out = self.clone();
        if out.normals.is_none() && !out.triangles.is_empty() {
            out.normals = Some(self.vertex_normals());
        }
        out.colors = self.vertex_colours();
        out
    }

    /// Moves every vertex by `offset` (metres).
    pub fn translate(&mut self, offset: Vec3) {
        for p in &mut self.positions {
            *p += offset;
        }
    }

    /// Axis-aligned bounds (min, max), or `None` without vertices.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        bounds(&self.positions)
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

/// Area of a triangle, m² (f64).
pub fn triangle_area([a, b, c]: [Vec3; 3]) -> f64 {
    let (a, b, c) = (a.as_dvec3(), b.as_dvec3(), c.as_dvec3());
    0.5 * (b - a).cross(c - a).length()
}

/// Meshes with known measures, for the tests of every crate.
pub mod test_meshes {
    use super::*;

    /// An axis-aligned cube [0, s]³ with outward triangles and labels 0..8.
    pub fn cube(s: f32) -> Mesh {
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
        Mesh::labelled(positions, triangles, (0..8).collect())
    }

    /// The unit cube centred at the origin (side 1), no labels.
    pub fn centred_cube() -> Mesh {
        let mut m = cube(1.0);
        m.translate(Vec3::splat(-0.5));
        m.labels = None;
        m
    }

    /// A closed UV sphere (metres) around `centre`: `rings` latitude bands
    /// (≥ 2) of `segments` quads (≥ 3), the poles shared, every vertex at
    /// distance `radius`; triangles counter-clockwise seen from outside
    /// (outward normals, positive volume). No labels.
    pub fn uv_sphere(centre: Vec3, radius: f32, rings: u32, segments: u32) -> Mesh {
        capsule(centre, Vec3::Z, 0.0, radius, rings, segments)
    }

    /// A closed capsule (metres): the points within `radius` of the segment
    /// from `start` to `start + axis·length` (`axis` is normalised), as a
    /// UV sphere whose upper half is moved `length` along the axis (so
    /// `rings` is made even). Every vertex lies at distance `radius` from
    /// the segment; outward triangles. No labels.
    pub fn capsule(
        start: Vec3,
        axis: Vec3,
        length: f32,
        radius: f32,
        rings: u32,
        segments: u32,
    ) -> Mesh {
        let rings = rings.max(2).next_multiple_of(2);
        let segments = segments.max(3);
        let rot = glam::Quat::from_rotation_arc(Vec3::Z, axis.normalize_or(Vec3::Z));
        let place = |p: Vec3| start + rot * p;
        // Vertex 0: the south pole (−z), then rings 1..rings-1, then the north pole.
        let mut positions = vec![place(Vec3::new(0.0, 0.0, -radius))];
        for i in 1..rings {
            let theta = std::f32::consts::PI * i as f32 / rings as f32;
            // z from −r (south) to +r (north).
            let z = -radius * theta.cos();
            let shift = if 2 * i > rings { length } else { 0.0 };
            let rho = radius * theta.sin();
            for j in 0..segments {
                let phi = std::f32::consts::TAU * j as f32 / segments as f32;
                positions.push(place(Vec3::new(
                    rho * phi.cos(),
                    rho * phi.sin(),
                    z + shift,
                )));
            }
        }
        let north = positions.len() as u32;
        positions.push(place(Vec3::new(0.0, 0.0, radius + length)));
        let ring = |i: u32, j: u32| 1 + (i - 1) * segments + j % segments;
        let mut triangles = Vec::new();
        for j in 0..segments {
            // Seen from outside (−z) the south cap runs clockwise in φ.
            triangles.push([0, ring(1, j + 1), ring(1, j)]);
            triangles.push([north, ring(rings - 1, j), ring(rings - 1, j + 1)]);
        }
        for i in 1..rings - 1 {
            for j in 0..segments {
                let (a, b) = (ring(i, j), ring(i, j + 1));
                let (c, d) = (ring(i + 1, j), ring(i + 1, j + 1));
                triangles.push([a, b, d]);
                triangles.push([a, d, c]);
            }
        }
        Mesh::new(positions, triangles)
    }
}

#[cfg(test)]
mod tests {
    use super::test_meshes::{centred_cube, cube};
    use super::*;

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

    #[test]
    fn cube_normals_point_outward() {
        let m = centred_cube();
        assert!(m.validate().is_ok());
        for (v, n) in m.positions.iter().zip(m.vertex_normals()) {
            assert!((n.length() - 1.0).abs() < 1e-5);
            assert!(n.dot(*v) > 0.0, "normal {n} at {v} points inward");
        }
    }

    #[test]
    fn validate_catches_bad_indices_and_lengths() {
        let mut m = centred_cube();
        m.triangles.push([0, 1, 8]);
        assert!(m.validate().unwrap_err().0.contains("vertex 8"));
        let mut m = centred_cube();
        m.normals = Some(vec![Vec3::Y; 3]);
        assert!(m.validate().is_err());
        let mut m = cube(1.0);
        m.labels.as_mut().unwrap().pop();
        assert!(m.validate().unwrap_err().0.contains("labels"));
    }

    #[test]
    fn export_attributes_fill_normals_and_palette_colours() {
        let m = cube(1.0).with_export_attributes();
        assert_eq!(m.normals.as_ref().map(Vec::len), Some(8));
        assert_eq!(m.colors.as_ref().unwrap()[3], part_colour(3));
        let scan = Mesh::new(vec![Vec3::ZERO], vec![]).with_export_attributes();
        assert!(scan.normals.is_none() && scan.colors.is_none());
    }
}
