//! Marching cubes with a case table generated at start-up from one face
//! rule instead of a hand-copied table.
//!
//! Corners of a cube are `c = x | y<<1 | z<<2`; a corner is inside when its
//! value is below the level. On each face the crossing edges are joined by
//! segments; a face with four crossings (diagonal corners alike) separates
//! its inside corners. The segments of the six faces close into loops that
//! are fanned into triangles, oriented so that normals point outside. The
//! rule depends on a face's four corners only, so neighbouring cubes agree
//! on every shared face and the surface is closed.

use std::collections::HashMap;
use std::sync::OnceLock;

use glam::Vec3;

use crate::mesh::Mesh;

/// The 12 cube edges as (lower corner, upper corner), grouped by axis.
pub const EDGES: [(u8, u8); 12] = [
    (0, 1),
    (2, 3),
    (4, 5),
    (6, 7),
    (0, 2),
    (1, 3),
    (4, 6),
    (5, 7),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
];

/// Axis (0 x, 1 y, 2 z) of edge e.
pub fn edge_axis(e: usize) -> usize {
    e / 4
}

fn corner_position(c: u8) -> Vec3 {
    Vec3::new((c & 1) as f32, ((c >> 1) & 1) as f32, ((c >> 2) & 1) as f32)
}

fn edge_between(a: u8, b: u8) -> usize {
    let (a, b) = (a.min(b), a.max(b));
    EDGES
        .iter()
        .position(|&e| e == (a, b))
        .expect("corners share an edge")
}

/// Triangles (as edge triples) for a corner case (bit c set: corner c inside).
fn triangulate_case(case: u8) -> Vec<[u8; 3]> {
    let inside = |c: u8| case & (1 << c) != 0;
    // Segment graph over crossing edges: two neighbours per crossing edge.
    let mut neighbours: [Vec<usize>; 12] = Default::default();
    for axis in 0..3u8 {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        for side in 0..2u8 {
            let ring: [u8; 4] =
                [(0, 0), (1, 0), (1, 1), (0, 1)].map(|(a, b)| (side << axis) | (a << u) | (b << v));
            let edges: [usize; 4] =
                std::array::from_fn(|i| edge_between(ring[i], ring[(i + 1) % 4]));
            let crossing: Vec<usize> = (0..4)
                .filter(|&i| inside(ring[i]) != inside(ring[(i + 1) % 4]))
                .collect();
            let mut join = |a: usize, b: usize| {
                neighbours[a].push(b);
                neighbours[b].push(a);
            };
            match crossing.len() {
                0 => {}
                2 => join(edges[crossing[0]], edges[crossing[1]]),
                4 => {
                    // Separate the inside corners: cut each one off.
                    for i in 0..4 {
                        if inside(ring[i]) {
                            join(edges[(i + 3) % 4], edges[i]);
                        }
                    }
                }
                _ => unreachable!("a ring has an even number of sign changes"),
            }
        }
    }
    let mut used = [false; 12];
    let mut triangles = Vec::new();
    for start in 0..12 {
        if used[start] || neighbours[start].is_empty() {
            continue;
        }
        debug_assert_eq!(neighbours[start].len(), 2);
        let mut ring = vec![start];
        used[start] = true;
        let mut prev = start;
        let mut cur = neighbours[start][0];
        while cur != start {
            ring.push(cur);
            used[cur] = true;
            let next = if neighbours[cur][0] == prev {
                neighbours[cur][1]
            } else {
                neighbours[cur][0]
            };
            prev = cur;
            cur = next;
        }
        // Orientation: the loop's normal must point from inside to outside.
        let mid = |e: usize| 0.5 * (corner_position(EDGES[e].0) + corner_position(EDGES[e].1));
        let mut normal = Vec3::ZERO;
        let mut outward = Vec3::ZERO;
        for i in 0..ring.len() {
            let (a, b) = (mid(ring[i]), mid(ring[(i + 1) % ring.len()]));
            normal += a.cross(b);
            let (c0, c1) = EDGES[ring[i]];
            let (inner, outer) = if inside(c0) { (c0, c1) } else { (c1, c0) };
            outward += corner_position(outer) - corner_position(inner);
        }
        if normal.dot(outward) < 0.0 {
            ring.reverse();
        }
        for i in 1..ring.len() - 1 {
            triangles.push([ring[0] as u8, ring[i] as u8, ring[i + 1] as u8]);
        }
    }
    triangles
}

/// The 256-case table: triangles as triples of edge indices.
pub fn case_table() -> &'static [Vec<[u8; 3]>] {
    static TABLE: OnceLock<Vec<Vec<[u8; 3]>>> = OnceLock::new();
    TABLE.get_or_init(|| (0..=255u8).map(triangulate_case).collect())
}

/// A regular grid of nodes `origin + h·(i, j, k)` whose values a closure
/// gives: `(value, label, node id)`; ids must be unique per node.
pub struct GridSource<'a> {
    /// World position of grid node (0, 0, 0), metres.
    pub origin: Vec3,
    /// Node spacing, metres.
    pub h: f32,
    /// Value, label and a unique id of the node at grid coordinates.
    pub node: &'a dyn Fn([u32; 3]) -> (f32, u32, u64),
}

/// Marching cubes over the given cells (lower corner node of each); a
/// vertex is shared by all cells of its grid edge. The vertex label is the
/// inside endpoint's.
pub fn march(cells: &[[u32; 3]], grid: &GridSource<'_>, level: f32) -> Mesh {
    let table = case_table();
    let mut mesh = Mesh::default();
    let mut labels = Vec::new();
    let mut vertex_of_edge: HashMap<(u64, u8), u32> = HashMap::new();
    for &cell in cells {
        let corners: [(f32, u32, u64); 8] = std::array::from_fn(|c| {
            let c = c as u32;
            (grid.node)([
                cell[0] + (c & 1),
                cell[1] + ((c >> 1) & 1),
                cell[2] + ((c >> 2) & 1),
            ])
        });
        let mut case = 0u8;
        for (c, corner) in corners.iter().enumerate() {
            if corner.0 < level {
                case |= 1 << c;
            }
        }
        let tris = &table[case as usize];
        if tris.is_empty() {
            continue;
        }
        let mut vertex = |e: u8| -> u32 {
            let (a, b) = EDGES[e as usize];
            let (ca, cb) = (corners[a as usize], corners[b as usize]);
            *vertex_of_edge
                .entry((ca.2, edge_axis(e as usize) as u8))
                .or_insert_with(|| {
                    let t = ((level - ca.0) / (cb.0 - ca.0)).clamp(0.0, 1.0);
                    let pa = grid.origin
                        + grid.h
                            * (Vec3::new(cell[0] as f32, cell[1] as f32, cell[2] as f32)
                                + corner_position(a));
                    let p = pa + grid.h * t * (corner_position(b) - corner_position(a));
                    mesh.positions.push(p);
                    labels.push(if ca.0 < level { ca.1 } else { cb.1 });
                    (mesh.positions.len() - 1) as u32
                })
        };
        for t in tris {
            let tri = t.map(&mut vertex);
            if tri[0] != tri[1] && tri[1] != tri[2] && tri[0] != tri[2] {
                mesh.triangles.push(tri);
            }
        }
    }
    mesh.labels = Some(labels);
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_has_expected_shape() {
        let t = case_table();
        assert!(t[0].is_empty() && t[255].is_empty());
        // One corner inside: one triangle; its complement too.
        for c in 0..8 {
            assert_eq!(t[1 << c].len(), 1);
            assert_eq!(t[!(1u8 << c) as usize].len(), 1);
        }
        // Half the cube inside (x = 0 face): one quad.
        assert_eq!(t[0b0101_0101].len(), 2);
        // Every crossing edge is used, and no other.
        for case in 0..256usize {
            let inside = |c: u8| case & (1 << c) != 0;
            let mut used = [false; 12];
            for tri in &t[case] {
                for &e in tri {
                    used[e as usize] = true;
                }
            }
            for (e, &(a, b)) in EDGES.iter().enumerate() {
                assert_eq!(used[e], inside(a) != inside(b), "case {case} edge {e}");
            }
        }
    }

    #[test]
    fn single_cube_sphere_piece_is_oriented_outwards() {
        // Corner 0 inside: the triangle's normal points towards +x+y+z.
        let tri = case_table()[1][0];
        let p = tri.map(|e| {
            let (a, b) = EDGES[e as usize];
            0.5 * (corner_position(a) + corner_position(b))
        });
        let n = (p[1] - p[0]).cross(p[2] - p[0]);
        assert!(n.dot(Vec3::ONE) > 0.0);
    }
}
