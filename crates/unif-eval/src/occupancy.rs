//! Occupancy of closed triangle meshes by ray parity (three axis-aligned
//! rays, majority vote, accelerated by a grid over each ray's plane), seeded
//! points in a box, and the IoU of two occupancy functions.

use glam::{DVec2, Vec3};
use rayon::prelude::*;
use unif_core::init::SplitMix64;

use unif_mesh::Mesh;

/// Inside/outside of a closed mesh by counting crossings of a +axis ray.
pub struct ParityIndex {
    positions: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
    /// One grid per ray axis: (u, v) axes, origin, cell, dims, cells.
    grids: Vec<AxisGrid>,
}

struct AxisGrid {
    axis: usize,
    u: usize,
    v: usize,
    origin: DVec2,
    cell: f64,
    dims: [usize; 2],
    cells: Vec<Vec<u32>>,
}

impl AxisGrid {
    fn new(positions: &[Vec3], triangles: &[[u32; 3]], axis: usize) -> Self {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        let mut lo = DVec2::splat(f64::INFINITY);
        let mut hi = DVec2::splat(f64::NEG_INFINITY);
        for p in positions {
            let q = DVec2::new(p[u] as f64, p[v] as f64);
            lo = lo.min(q);
            hi = hi.max(q);
        }
        let side = ((triangles.len() as f64).sqrt().ceil() as usize).clamp(1, 512);
        let extent = (hi - lo).max_element().max(1e-9);
        let cell = extent / side as f64 * (1.0 + 1e-9);
        let dims = [
            (((hi.x - lo.x) / cell) as usize + 1).max(1),
            (((hi.y - lo.y) / cell) as usize + 1).max(1),
        ];
        let mut cells = vec![Vec::new(); dims[0] * dims[1]];
        for (t, tri) in triangles.iter().enumerate() {
            let q = tri.map(|i| {
                let p = positions[i as usize];
                DVec2::new(p[u] as f64, p[v] as f64)
            });
            let (a, b) = (q[0].min(q[1]).min(q[2]), q[0].max(q[1]).max(q[2]));
            let i0 = ((a - lo) / cell).floor().max(DVec2::ZERO);
            let i1 = ((b - lo) / cell).floor();
            for i in i0.x as usize..=(i1.x as usize).min(dims[0] - 1) {
                for j in i0.y as usize..=(i1.y as usize).min(dims[1] - 1) {
                    cells[i * dims[1] + j].push(t as u32);
                }
            }
        }
        Self {
            axis,
            u,
            v,
            origin: lo,
            cell,
            dims,
            cells,
        }
    }

    /// Crossings of the ray from `p` along +axis.
    fn crossings(&self, positions: &[Vec3], triangles: &[[u32; 3]], p: Vec3) -> usize {
        let q = DVec2::new(p[self.u] as f64, p[self.v] as f64);
        let g = (q - self.origin) / self.cell;
        if g.x < 0.0 || g.y < 0.0 {
            return 0;
        }
        let (i, j) = (g.x as usize, g.y as usize);
        if i >= self.dims[0] || j >= self.dims[1] {
            return 0;
        }
        let mut count = 0;
        for &t in &self.cells[i * self.dims[1] + j] {
            let tri = triangles[t as usize].map(|k| positions[k as usize]);
            let w = tri.map(|c| DVec2::new(c[self.u] as f64, c[self.v] as f64) - q);
            // Signed areas of the sub-triangles (q, edge i = w[i+1] → w[i+2]):
            // all positive when q is inside the projected triangle, once
            // its winding is made counter-clockwise. q exactly on an edge
            // counts for the triangle that owns the edge by the top-left
            // rule of rasterisers (edge direction pointing up, or left when
            // level): of two triangles sharing an edge side by side, which
            // run it in opposite directions, exactly one; of two folded
            // over it (a silhouette), both or neither. The old half-open
            // test took such a point for both sides: the centre of a cube,
            // on the diagonal of its far faces, read as outside.
            let e = |a: DVec2, b: DVec2| a.x * b.y - a.y * b.x;
            let (e0, e1, e2) = (e(w[1], w[2]), e(w[2], w[0]), e(w[0], w[1]));
            let total = e0 + e1 + e2;
            if total == 0.0 {
                continue;
            }
            let s = total.signum();
            let owns = |i: usize| {
                let d = (w[(i + 2) % 3] - w[(i + 1) % 3]) * s;
                d.y > 0.0 || (d.y == 0.0 && d.x < 0.0)
            };
            let inside = [e0, e1, e2]
                .iter()
                .enumerate()
                .all(|(i, &ei)| ei * s > 0.0 || (ei == 0.0 && owns(i)));
            if !inside {
                continue;
            }
            let hit = (e0 * tri[0][self.axis] as f64
                + e1 * tri[1][self.axis] as f64
                + e2 * tri[2][self.axis] as f64)
                / total;
            if hit > p[self.axis] as f64 {
                count += 1;
            }
        }
        count
    }
}

impl ParityIndex {
    /// Bins the triangles of a closed `surface` for ray casts along x, y and z.
    pub fn new(surface: &Mesh) -> Self {
        let grids = (0..3)
            .map(|a| AxisGrid::new(&surface.positions, &surface.triangles, a))
            .collect();
        Self {
            positions: surface.positions.clone(),
            triangles: surface.triangles.clone(),
            grids,
        }
    }

    /// True when at least two of the three axis rays cross an odd number of
    /// times (robust to a ray grazing an edge or a small hole).
    pub fn inside(&self, p: Vec3) -> bool {
        let odd = self
            .grids
            .iter()
            .filter(|g| g.crossings(&self.positions, &self.triangles, p) % 2 == 1)
            .count();
        odd >= 2
    }
}

/// `count` seeded uniform points in the box `min..max` (metres).
pub fn box_points(min: Vec3, max: Vec3, count: usize, seed: u64) -> Vec<Vec3> {
    let mut r = SplitMix64::new(seed);
    let mut u = || (r.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
    (0..count)
        .map(|_| min + (max - min) * Vec3::new(u(), u(), u()))
        .collect()
}

/// Occupancy IoU of two inside flags over the same points (1 when both
/// are empty).
pub fn iou(a: &[bool], b: &[bool]) -> f64 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (&x, &y) in a.iter().zip(b) {
        inter += (x && y) as usize;
        union += (x || y) as usize;
    }
    if union == 0 {
        1.0
    } else {
        inter as f64 / union as f64
    }
}

/// Inside flags of a closed mesh at `points`.
pub fn mesh_occupancy(surface: &Mesh, points: &[Vec3]) -> Vec<bool> {
    let index = ParityIndex::new(surface);
    points.par_iter().map(|&p| index.inside(p)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Axis-aligned box `lo..hi`, outward triangles.
    pub(crate) fn cuboid(lo: Vec3, hi: Vec3) -> Mesh {
        let positions = (0..8)
            .map(|i| {
                Vec3::new(
                    if i & 1 == 0 { lo.x } else { hi.x },
                    if i & 2 == 0 { lo.y } else { hi.y },
                    if i & 4 == 0 { lo.z } else { hi.z },
                )
            })
            .collect();
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        Mesh {
            positions,
            triangles: quads
                .iter()
                .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
                .collect(),
            ..Mesh::default()
        }
    }

    #[test]
    fn box_iou_with_itself_and_a_half_overlapping_box() {
        let a = cuboid(Vec3::ZERO, Vec3::ONE);
        let b = cuboid(Vec3::new(0.5, 0.0, 0.0), Vec3::new(1.5, 1.0, 1.0));
        let pts = box_points(Vec3::splat(-0.2), Vec3::new(1.7, 1.2, 1.2), 200_000, 7);
        let (oa, ob) = (mesh_occupancy(&a, &pts), mesh_occupancy(&b, &pts));
        assert_eq!(iou(&oa, &oa), 1.0);
        let v = iou(&oa, &ob);
        assert!((v - 1.0 / 3.0).abs() < 0.01, "{v}");
        // The inside share matches the volume share of the sampling box.
        let share = oa.iter().filter(|&&x| x).count() as f64 / pts.len() as f64;
        assert!((share - 1.0 / (1.9 * 1.4 * 1.4)).abs() < 0.01, "{share}");
    }

    #[test]
    fn parity_on_a_sphere() {
        let s = crate::metrics::tests_support::sphere(0.5, 40);
        let index = ParityIndex::new(&s);
        // Generic points (a ray through a vertex of the UV grid is a tie).
        assert!(index.inside(Vec3::new(0.011, 0.013, -0.017)));
        assert!(index.inside(Vec3::new(0.3, -0.2, 0.1)));
        assert!(!index.inside(Vec3::new(0.6, 0.013, 0.007)));
        assert!(!index.inside(Vec3::new(0.4, 0.4, 0.4)));
    }

    /// Rays along an edge two triangles share, through a shared vertex, or
    /// along a face's plane: the points of a cube on its faces' diagonals
    /// (every axis ray from the centre hits the far face on its diagonal)
    /// and on grid lines through its vertices are classified right.
    #[test]
    fn parity_ties_on_shared_edges_and_vertices() {
        let cube = cuboid(Vec3::ZERO, Vec3::ONE);
        let index = ParityIndex::new(&cube);
        for p in [
            Vec3::splat(0.5),
            Vec3::splat(0.25),
            Vec3::new(0.3, 0.3, 0.9),
            Vec3::new(0.5, 0.31, 0.72),
        ] {
            assert!(index.inside(p), "{p} inside");
            let mut grids = index.grids.iter();
            let odd = |g: &AxisGrid| g.crossings(&cube.positions, &cube.triangles, p) % 2 == 1;
            assert!(
                grids.all(odd),
                "{p}: an axis ray counted a tie twice or not at all"
            );
        }
        for p in [
            Vec3::splat(1.5),
            Vec3::new(0.5, 0.5, -0.5),
            Vec3::new(-0.2, 0.5, 0.5),
        ] {
            assert!(!index.inside(p), "{p} outside");
        }
        // A vertex tie: rays through the corners of a fan (the sphere's pole).
        let s = crate::metrics::tests_support::sphere(0.5, 40);
        let index = ParityIndex::new(&s);
        assert!(
            index.inside(Vec3::ZERO),
            "the centre, its y ray through the pole"
        );
    }
}
