//! Shell checks on a triangle mesh, as pure functions: its connected
//! shells (after welding coincident vertices, which marching cubes and
//! file formats may duplicate), the closed cavities inside it, and how far
//! each labelled part's surface reaches from its posed bone.
//!
//! What they are for: an avatar meshed in a pose should be one shell (no
//! detached hand), hold no closed internal cavities (no bubbles in the
//! chest), and no part should reach far from where its bone can put it.
//! Metres and m² / m³, world frame.

use std::collections::HashMap;

use glam::{DVec3, Vec3};
use serde::Serialize;

use crate::mesh::{InvalidMesh, Mesh, triangle_area};

/// Default weld tolerance, metres (10 µm): far below any cell of the
/// meshing grid, far above f32 rounding of coordinates near 1 m.
pub const WELD_TOLERANCE_M: f32 = 1e-5;

/// Welded vertex ids: vertices closer than `tolerance_m` (metres) to each
/// other, directly or through a chain of such vertices, get the same id.
/// Returns the id of every vertex (ids `0..count`, in order of first
/// appearance) and `count`. A tolerance ≤ 0 welds exact duplicates only.
pub fn weld_vertices(positions: &[Vec3], tolerance_m: f32) -> (Vec<u32>, usize) {
    let mut uf = UnionFind::new(positions.len());
    if tolerance_m > 0.0 {
        let cell = |p: Vec3| (p / tolerance_m).floor().as_i64vec3().to_array();
        let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
        for (i, &p) in positions.iter().enumerate() {
            let [x, y, z] = cell(p);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        if let Some(near) = grid.get(&[x + dx, y + dy, z + dz]) {
                            for &k in near {
                                if positions[k as usize].distance(p) <= tolerance_m {
                                    uf.union(i, k as usize);
                                }
                            }
                        }
                    }
                }
            }
            grid.entry([x, y, z]).or_default().push(i as u32);
        }
    } else {
        let mut seen: HashMap<[u32; 3], usize> = HashMap::new();
        for (i, p) in positions.iter().enumerate() {
            // +0.0 and −0.0 are one point.
            let key = (*p + Vec3::ZERO).to_array().map(f32::to_bits);
            let first = *seen.entry(key).or_insert(i);
            uf.union(i, first);
        }
    }
    uf.compact()
}

/// One connected shell of a mesh: triangles that share (welded) vertices.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Shell {
    /// Triangles in the shell.
    pub triangle_count: usize,
    /// Welded vertices in the shell.
    pub vertex_count: usize,
    /// Surface area, m².
    pub area_m2: f64,
    /// Enclosed volume by the divergence theorem, m³: positive for an
    /// outward-facing closed shell, negative for an inward-facing one (a
    /// cavity's wall); meaningless when not [`Shell::closed`].
    pub signed_volume_m3: f64,
    /// Every (welded) edge of the shell is used by exactly two triangles.
    pub closed: bool,
    /// Axis-aligned bounds (min, max), metres.
    pub bounds: (Vec3, Vec3),
    /// Triangles per part label ([`Mesh::triangle_label`]), most first;
    /// empty for an unlabelled mesh.
    pub labels: Vec<(u32, usize)>,
}

/// The connected shells of a mesh, largest area first.
#[derive(Debug, Clone, PartialEq)]
pub struct Shells {
    /// The shells, largest area first.
    pub shells: Vec<Shell>,
    /// Index into `shells` of each triangle of the mesh.
    pub shell_of_triangle: Vec<u32>,
    /// Vertices after welding.
    pub welded_vertices: usize,
}

impl Shells {
    /// Triangle indices of each shell (in the order of `shells`).
    pub fn triangles_by_shell(&self) -> Vec<Vec<u32>> {
        let mut out = vec![Vec::new(); self.shells.len()];
        for (t, &s) in self.shell_of_triangle.iter().enumerate() {
            out[s as usize].push(t as u32);
        }
        out
    }
}

/// The connected shells of `mesh` after welding vertices closer than
/// `weld_tolerance_m` (metres; [`WELD_TOLERANCE_M`] suits meshes from the
/// mesher). Vertices on no triangle belong to no shell. Errors on a
/// malformed mesh ([`Mesh::validate`]).
pub fn shells(mesh: &Mesh, weld_tolerance_m: f32) -> Result<Shells, InvalidMesh> {
    mesh.validate()?;
    let (weld, welded_vertices) = weld_vertices(&mesh.positions, weld_tolerance_m);
    let tris: Vec<[u32; 3]> = mesh
        .triangles
        .iter()
        .map(|t| t.map(|i| weld[i as usize]))
        .collect();
    let mut uf = UnionFind::new(welded_vertices);
    for t in &tris {
        uf.union(t[0] as usize, t[1] as usize);
        uf.union(t[0] as usize, t[2] as usize);
    }
    let (root, _) = uf.compact();
    // Number the shells in order of their first triangle, then sort by area.
    let mut shell_id: HashMap<u32, usize> = HashMap::new();
    let mut raw_of_triangle = Vec::with_capacity(tris.len());
    for t in &tris {
        let r = root[t[0] as usize];
        let next = shell_id.len();
        raw_of_triangle.push(*shell_id.entry(r).or_insert(next));
    }
    let n = shell_id.len();
    let mut area = vec![0.0f64; n];
    let mut volume = vec![0.0f64; n];
    let mut count = vec![0usize; n];
    let mut lo = vec![Vec3::INFINITY; n];
    let mut hi = vec![Vec3::NEG_INFINITY; n];
    let mut verts: Vec<Vec<u32>> = vec![Vec::new(); n];
    let mut labels: Vec<HashMap<u32, usize>> = vec![HashMap::new(); n];
    let mut edges: Vec<HashMap<(u32, u32), u32>> = vec![HashMap::new(); n];
    // Volumes about a point near the mesh keep f64 sums precise.
    let origin = mesh
        .bounds()
        .map(|(l, h)| (0.5 * (l + h)).as_dvec3())
        .unwrap_or(DVec3::ZERO);
    for (t, (&s, w)) in raw_of_triangle.iter().zip(&tris).enumerate() {
        let corners = mesh.triangle(t);
        area[s] += triangle_area(corners);
        let [a, b, c] = corners.map(|p| p.as_dvec3() - origin);
        volume[s] += a.dot(b.cross(c)) / 6.0;
        count[s] += 1;
        for p in corners {
            lo[s] = lo[s].min(p);
            hi[s] = hi[s].max(p);
        }
        verts[s].extend_from_slice(w);
        if let Some(l) = mesh.triangle_label(t) {
            *labels[s].entry(l).or_default() += 1;
        }
        // Degenerate after welding: no edges of its own.
        if w[0] != w[1] && w[1] != w[2] && w[0] != w[2] {
            for e in 0..3 {
                let (a, b) = (w[e], w[(e + 1) % 3]);
                *edges[s].entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
    }
    let mut shells: Vec<(usize, Shell)> = (0..n)
        .map(|s| {
            verts[s].sort_unstable();
            verts[s].dedup();
            let mut l: Vec<(u32, usize)> = labels[s].iter().map(|(&k, &v)| (k, v)).collect();
            l.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            let closed = !edges[s].is_empty() && edges[s].values().all(|&c| c == 2);
            (
                s,
                Shell {
                    triangle_count: count[s],
                    vertex_count: verts[s].len(),
                    area_m2: area[s],
                    signed_volume_m3: volume[s],
                    closed,
                    bounds: (lo[s], hi[s]),
                    labels: l,
                },
            )
        })
        .collect();
    shells.sort_by(|a, b| b.1.area_m2.total_cmp(&a.1.area_m2).then(a.0.cmp(&b.0)));
    let mut rank = vec![0u32; n];
    for (r, (s, _)) in shells.iter().enumerate() {
        rank[*s] = r as u32;
    }
    Ok(Shells {
        shells: shells.into_iter().map(|(_, s)| s).collect(),
        shell_of_triangle: raw_of_triangle.iter().map(|&s| rank[s]).collect(),
        welded_vertices,
    })
}

/// A closed internal cavity: a closed, inward-facing shell (negative
/// signed volume) that lies inside another closed shell (odd ray parity).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Cavity {
    /// Index of the cavity's wall in [`Shells::shells`].
    pub shell: usize,
    /// The innermost closed shell that encloses it (index in
    /// [`Shells::shells`]).
    pub enclosed_by: usize,
    /// Volume of the cavity, m³ (positive).
    pub volume_m3: f64,
    /// Centre of the cavity's bounds, metres.
    pub centre: Vec3,
}

/// Ray directions of the parity test: irrational-looking, so that a ray
/// rarely runs exactly through an edge or a vertex; the majority of three
/// decides.
const PARITY_DIRECTIONS: [[f64; 3]; 3] = [
    [0.5714, 0.6321, 0.5239],
    [-0.7093, 0.1427, 0.6925],
    [0.2113, -0.9111, 0.3539],
];

/// Whether `point` lies inside the closed surface made of `triangles` of
/// `mesh`, by the parity of ray crossings (majority of three directions).
pub fn inside_by_parity(mesh: &Mesh, triangles: &[u32], point: Vec3) -> bool {
    let o = point.as_dvec3();
    let odd = PARITY_DIRECTIONS
        .iter()
        .filter(|d| {
            let d = DVec3::from_array(**d).normalize();
            let hits = triangles
                .iter()
                .filter(|&&t| {
                    let [a, b, c] = mesh.triangle(t as usize).map(|p| p.as_dvec3());
                    ray_hits_triangle(o, d, a, b, c)
                })
                .count();
            hits % 2 == 1
        })
        .count();
    odd >= 2
}

/// Möller–Trumbore: the ray `o + t·d`, t > 0, crosses triangle `abc`.
fn ray_hits_triangle(o: DVec3, d: DVec3, a: DVec3, b: DVec3, c: DVec3) -> bool {
    let (e1, e2) = (b - a, c - a);
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-18 {
        return false;
    }
    let inv = 1.0 / det;
    let s = o - a;
    let u = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let q = s.cross(e1);
    let v = d.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    e2.dot(q) * inv > 0.0
}

/// The closed internal cavities of `mesh` (its `shells` from [`shells`]):
/// every closed shell with negative signed volume that lies inside
/// another closed shell. The test point is the centroid of the wall's
/// largest triangle; only closed shells whose bounds hold it are tried,
/// the innermost (smallest volume) that holds it by parity encloses it.
pub fn cavities(mesh: &Mesh, shells: &Shells) -> Vec<Cavity> {
    let by_shell = shells.triangles_by_shell();
    let mut out = Vec::new();
    for (s, shell) in shells.shells.iter().enumerate() {
        if !shell.closed || shell.signed_volume_m3 >= 0.0 {
            continue;
        }
        let Some(&largest) = by_shell[s].iter().max_by(|&&a, &&b| {
            triangle_area(mesh.triangle(a as usize))
                .total_cmp(&triangle_area(mesh.triangle(b as usize)))
        }) else {
            continue;
        };
        let [a, b, c] = mesh.triangle(largest as usize);
        let point = (a + b + c) / 3.0;
        let enclosing = shells
            .shells
            .iter()
            .enumerate()
            .filter(|&(o, other)| {
                o != s
                    && other.closed
                    && other.signed_volume_m3 > 0.0
                    && point.cmpge(other.bounds.0).all()
                    && point.cmple(other.bounds.1).all()
                    && inside_by_parity(mesh, &by_shell[o], point)
            })
            .min_by(|x, y| x.1.signed_volume_m3.total_cmp(&y.1.signed_volume_m3));
        if let Some((o, _)) = enclosing {
            out.push(Cavity {
                shell: s,
                enclosed_by: o,
                volume_m3: -shell.signed_volume_m3,
                centre: 0.5 * (shell.bounds.0 + shell.bounds.1),
            });
        }
    }
    out
}

/// How far one part's surface reaches from its posed bone.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PartReach {
    /// The part (a vertex label).
    pub part: u32,
    /// Vertices labelled with the part.
    pub vertices: usize,
    /// The largest distance of those vertices from the part's bone
    /// segments (the nearest of them), metres.
    pub reach_m: f32,
    /// The vertex at that distance, world frame, metres.
    pub farthest_m: Vec3,
    /// The largest excess, over those vertices, of the distance to the own
    /// bone over the distance to the nearest bone of any part, metres (0
    /// where the own bone is the nearest): how far a part's surface
    /// intrudes where another bone is closer.
    pub excess_m: f32,
}

/// Per-part reach of a labelled mesh.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Reach {
    /// One entry per part label that has a bone segment, by part.
    pub parts: Vec<PartReach>,
    /// Vertices whose label has no segment in the table given (not
    /// measured).
    pub unboned_vertices: usize,
}

/// For each part label of `mesh`, the largest distance (metres) of its
/// vertices from the part's posed bone: the segments `(start, end, part)`
/// of [`unif_core::parts::part_segments`] in the mesh's pose, world frame.
/// Errors on a malformed mesh or one without part labels.
pub fn part_reach(mesh: &Mesh, segments: &[(Vec3, Vec3, usize)]) -> Result<Reach, InvalidMesh> {
    mesh.validate()?;
    let Some(labels) = &mesh.labels else {
        return Err(InvalidMesh(
            "the mesh has no part labels (part reach needs them)".into(),
        ));
    };
    let mut by_part: HashMap<u32, PartReach> = HashMap::new();
    let mut unboned = 0;
    for (&p, &l) in mesh.positions.iter().zip(labels) {
        let mut own = f32::INFINITY;
        let mut any = f32::INFINITY;
        for &(a, b, part) in segments {
            let d = unif_core::parts::segment_distance(p, a, b);
            any = any.min(d);
            if part as u32 == l {
                own = own.min(d);
            }
        }
        if !own.is_finite() {
            unboned += 1;
            continue;
        }
        let e = by_part.entry(l).or_insert(PartReach {
            part: l,
            vertices: 0,
            reach_m: 0.0,
            farthest_m: p,
            excess_m: 0.0,
        });
        e.vertices += 1;
        if own > e.reach_m {
            e.reach_m = own;
            e.farthest_m = p;
        }
        e.excess_m = e.excess_m.max(own - any);
    }
    let mut parts: Vec<PartReach> = by_part.into_values().collect();
    parts.sort_by_key(|r| r.part);
    Ok(Reach {
        parts,
        unboned_vertices: unboned,
    })
}

struct UnionFind {
    parent: Vec<usize>,
}

impl UnionFind {
    fn new(n: usize) -> Self {
        Self {
            parent: (0..n).collect(),
        }
    }
    fn find(&mut self, mut i: usize) -> usize {
        while self.parent[i] != i {
            self.parent[i] = self.parent[self.parent[i]];
            i = self.parent[i];
        }
        i
    }
    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            // The smaller index is the root: ids follow first appearance.
            self.parent[ra.max(rb)] = ra.min(rb);
        }
    }
    /// Compact ids `0..count` of every element's set, in order of first
    /// appearance.
    fn compact(mut self) -> (Vec<u32>, usize) {
        let n = self.parent.len();
        let mut id = vec![u32::MAX; n];
        let mut out = Vec::with_capacity(n);
        let mut count = 0;
        for i in 0..n {
            let r = self.find(i);
            if id[r] == u32::MAX {
                id[r] = count as u32;
                count += 1;
            }
            out.push(id[r]);
        }
        (out, count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::{capsule, uv_sphere};
    use std::f64::consts::PI;

    fn sphere_volume(r: f64) -> f64 {
        4.0 / 3.0 * PI * r.powi(3)
    }

    /// Appends `b` to `a` (indices shifted).
    fn join(a: &Mesh, b: &Mesh) -> Mesh {
        let n = a.positions.len() as u32;
        let mut out = a.clone();
        out.positions.extend_from_slice(&b.positions);
        out.triangles
            .extend(b.triangles.iter().map(|t| t.map(|i| i + n)));
        out
    }

    fn flipped(m: &Mesh) -> Mesh {
        let mut out = m.clone();
        for t in &mut out.triangles {
            t.swap(1, 2);
        }
        out
    }

    #[test]
    fn one_sphere_is_one_closed_shell_without_cavities() {
        let m = uv_sphere(Vec3::new(0.1, 1.0, -0.2), 0.1, 48, 64);
        let s = shells(&m, WELD_TOLERANCE_M).unwrap();
        assert_eq!(s.shells.len(), 1);
        let sh = &s.shells[0];
        assert!(sh.closed);
        assert_eq!(sh.triangle_count, m.triangles.len());
        assert_eq!(sh.vertex_count, m.positions.len());
        let v = sphere_volume(0.1);
        assert!(
            (sh.signed_volume_m3 - v).abs() < 0.01 * v,
            "{}",
            sh.signed_volume_m3
        );
        assert!((sh.area_m2 - 4.0 * PI * 0.01).abs() < 0.01 * 4.0 * PI * 0.01);
        assert!(cavities(&m, &s).is_empty());
    }

    #[test]
    fn two_disjoint_spheres_are_two_shells_largest_first() {
        let small = uv_sphere(Vec3::ZERO, 0.05, 16, 24);
        let big = uv_sphere(Vec3::new(0.5, 0.0, 0.0), 0.1, 16, 24);
        let m = join(&small, &big);
        let s = shells(&m, WELD_TOLERANCE_M).unwrap();
        assert_eq!(s.shells.len(), 2);
        assert!(s.shells[0].area_m2 > s.shells[1].area_m2);
        assert!(
            s.shells
                .iter()
                .all(|x| x.closed && x.signed_volume_m3 > 0.0)
        );
        // The first triangles are the small sphere's: shell 1.
        assert_eq!(s.shell_of_triangle[0], 1);
        assert_eq!(*s.shell_of_triangle.last().unwrap(), 0);
        // Two touching-close spheres (1 mm apart) stay two shells.
        let near = join(&big, &uv_sphere(Vec3::new(0.651, 0.0, 0.0), 0.05, 16, 24));
        assert_eq!(shells(&near, WELD_TOLERANCE_M).unwrap().shells.len(), 2);
        assert!(cavities(&m, &s).is_empty());
    }

    #[test]
    fn an_inward_sphere_inside_a_larger_one_is_a_cavity_of_its_volume() {
        let outer = uv_sphere(Vec3::new(0.0, 1.2, 0.0), 0.15, 32, 48);
        let inner = flipped(&uv_sphere(Vec3::new(0.02, 1.21, 0.0), 0.04, 32, 48));
        let m = join(&outer, &inner);
        let s = shells(&m, WELD_TOLERANCE_M).unwrap();
        assert_eq!(s.shells.len(), 2);
        assert!(s.shells[1].signed_volume_m3 < 0.0);
        let c = cavities(&m, &s);
        assert_eq!(c.len(), 1, "{c:?}");
        assert_eq!((c[0].shell, c[0].enclosed_by), (1, 0));
        let v = sphere_volume(0.04);
        assert!(
            (c[0].volume_m3 - v).abs() < 0.03 * v,
            "{} vs {v}",
            c[0].volume_m3
        );
        assert!((c[0].centre - Vec3::new(0.02, 1.21, 0.0)).length() < 1e-3);
        // An inward sphere outside the body is no cavity; an outward one
        // inside (an island) is none either.
        let outside = join(
            &outer,
            &flipped(&uv_sphere(Vec3::new(0.5, 1.2, 0.0), 0.04, 32, 48)),
        );
        assert!(cavities(&outside, &shells(&outside, WELD_TOLERANCE_M).unwrap()).is_empty());
        let island = join(&outer, &uv_sphere(Vec3::new(0.0, 1.2, 0.0), 0.04, 32, 48));
        assert!(cavities(&island, &shells(&island, WELD_TOLERANCE_M).unwrap()).is_empty());
    }

    #[test]
    fn duplicated_vertices_are_welded() {
        let m = uv_sphere(Vec3::ZERO, 0.1, 12, 16);
        // A triangle soup: three own vertices per triangle, some nudged by
        // less than the tolerance.
        let mut soup = Mesh::default();
        for (t, tri) in m.triangles.iter().enumerate() {
            let base = soup.positions.len() as u32;
            for (k, &i) in tri.iter().enumerate() {
                let nudge = if (t + k) % 3 == 0 { 2e-6 } else { 0.0 };
                soup.positions
                    .push(m.positions[i as usize] + Vec3::splat(nudge));
            }
            soup.triangles.push([base, base + 1, base + 2]);
        }
        let s = shells(&soup, WELD_TOLERANCE_M).unwrap();
        assert_eq!(s.shells.len(), 1);
        assert!(s.shells[0].closed);
        assert_eq!(s.welded_vertices, m.positions.len());
        // Without welding (exact duplicates only), the nudged copies split
        // the soup into open pieces.
        let loose = shells(&soup, 0.0).unwrap();
        assert!(loose.welded_vertices > m.positions.len());
        assert!(loose.shells.iter().any(|x| !x.closed));
        let (ids, n) = weld_vertices(&[Vec3::ZERO, Vec3::X, -Vec3::ZERO, Vec3::X * 1.000001], 0.0);
        assert_eq!((ids, n), (vec![0, 1, 0, 2], 3));
    }

    #[test]
    fn part_reach_of_a_capsule_on_a_bone() {
        use unif_core::parts::part_segments;
        use unif_core::{PartTable, Pose, Skeleton};
        let skel = Skeleton::smpl_mean();
        let table = PartTable::smpl(&skel).unwrap();
        let mut pose = Pose::rest(24);
        pose.local_axis_angles[18] = Vec3::new(0.0, -1.2, 0.0); // left elbow bent
        let segments = part_segments(&skel, &table, &pose).unwrap();
        let posed = skel.forward_kinematics(&pose).unwrap();
        let (elbow, wrist) = (posed.joints[18], posed.joints[20]);
        let part = table.joint_part[18].unwrap() as u32;
        // A capsule of radius 4 cm on the middle 60 % of the forearm's bone.
        let dir = (wrist - elbow).normalize();
        let length = elbow.distance(wrist);
        let start = elbow + dir * (0.2 * length);
        let mut m = capsule(start, dir, 0.6 * length, 0.04, 24, 24);
        m.labels = Some(vec![part; m.positions.len()]);
        let r = part_reach(&m, &segments).unwrap();
        assert_eq!(r.unboned_vertices, 0);
        assert_eq!(r.parts.len(), 1);
        let p = &r.parts[0];
        assert_eq!((p.part, p.vertices), (part, m.positions.len()));
        assert!((p.reach_m - 0.04).abs() < 1e-4, "{}", p.reach_m);
        // No other bone is nearer than the own one anywhere on it.
        assert!(p.excess_m < 1e-4, "{}", p.excess_m);
        // A spike: one vertex pulled 10 cm further out, radially.
        let mid = m.positions.len() / 2;
        let q = m.positions[mid] - start;
        let radial = (q - dir * q.dot(dir)).normalize();
        let spike_at = m.positions[mid] + radial * 0.10;
        m.positions[mid] = spike_at;
        let p = part_reach(&m, &segments).unwrap().parts[0].clone();
        assert!((p.reach_m - 0.14).abs() < 1e-3, "{}", p.reach_m);
        assert_eq!(p.farthest_m, spike_at);
        // Labelled as the head, the forearm's vertices are far from the head's bone.
        m.labels = Some(vec![
            table.joint_part[15].unwrap() as u32;
            m.positions.len()
        ]);
        let p = part_reach(&m, &segments).unwrap().parts[0].clone();
        assert!(p.reach_m > 0.3 && p.excess_m > 0.25, "{p:?}");
        // A label without a bone is counted, not measured; no labels is an error.
        m.labels = Some(vec![99; m.positions.len()]);
        let r = part_reach(&m, &segments).unwrap();
        assert!(r.parts.is_empty() && r.unboned_vertices == m.positions.len());
        m.labels = None;
        assert!(part_reach(&m, &segments).is_err());
    }
}
