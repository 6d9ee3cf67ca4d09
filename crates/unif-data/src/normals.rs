//! Normals policy for scans: the file's own normals, else area-weighted
//! normals from its faces, else a k-nearest-neighbour plane fit oriented
//! outward (away from the nearest bone when a posed skeleton is known,
//! otherwise away from the centroid).

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

use unif_mesh::Mesh;

/// Where a scan's normals came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormalSource {
    /// Stored in the file.
    File,
    /// Area-weighted from the file's faces.
    Faces,
    /// Estimated from the k nearest neighbours, oriented outward.
    Estimated,
}

/// Neighbours used by the plane fit.
pub const DEFAULT_NORMAL_K: usize = 12;

/// Unit normals for every vertex of `mesh` by the policy above; `bones` are
/// posed segments (world frame, metres) used to orient estimated normals.
pub fn scan_normals(mesh: &Mesh, bones: &[(Vec3, Vec3)]) -> (Vec<Vec3>, NormalSource) {
    if let Some(n) = &mesh.normals {
        let unit: Option<Vec<Vec3>> = n.iter().map(|v| v.try_normalize()).collect();
        if let Some(unit) = unit {
            return (unit, NormalSource::File);
        }
        // Zero-length normals in the file: fall through to a better source.
    }
    if !mesh.triangles.is_empty() {
        let used = {
            let mut u = vec![false; mesh.positions.len()];
            for f in &mesh.triangles {
                for &i in f {
                    u[i as usize] = true;
                }
            }
            u
        };
        // Vertices no face uses (loose points beside a mesh) take the
        // normal of the nearest face vertex.
        let mut n = mesh.vertex_normals();
        fill_from_nearest(&mesh.positions, &used, &mut n);
        return (n, NormalSource::Faces);
    }
    (
        estimate_normals(&mesh.positions, DEFAULT_NORMAL_K, bones),
        NormalSource::Estimated,
    )
}

/// Gives each point with `known[i] == false` the normal of the nearest
/// point whose normal is known (nothing changes where none is, or all are).
pub(crate) fn fill_from_nearest(points: &[Vec3], known: &[bool], normals: &mut [Vec3]) {
    let with: Vec<usize> = (0..points.len()).filter(|&i| known[i]).collect();
    if with.is_empty() || with.len() == points.len() {
        return;
    }
    let anchors: Vec<Vec3> = with.iter().map(|&i| points[i]).collect();
    let unknown: Vec<usize> = (0..points.len()).filter(|&i| !known[i]).collect();
    // A few stray vertices (often far from the mesh, where the grid's shell
    // search is slow) by brute force; many loose points through the grid.
    let brute = unknown.len() * anchors.len() <= 50_000_000;
    let grid = (!brute).then(|| Grid::new(&anchors, DEFAULT_NORMAL_K));
    for i in unknown {
        let nearest = match &grid {
            Some(g) => g.knn(&anchors, points[i], 1)[0],
            None => (0..anchors.len())
                .min_by(|&a, &b| {
                    let (da, db) = (
                        anchors[a].distance_squared(points[i]),
                        anchors[b].distance_squared(points[i]),
                    );
                    da.total_cmp(&db)
                })
                .expect("at least one anchor"),
        };
        normals[i] = normals[with[nearest]];
    }
}

/// PCA normals from the `k` nearest neighbours of each point, oriented away
/// from the nearest of `bones` (segments) or, without bones, the centroid.
/// Degenerate sets still get unit normals, quickly: across the line for
/// collinear points, the plane's normal for coplanar ones, +Y where the
/// neighbours coincide (a single point, duplicates).
pub fn estimate_normals(points: &[Vec3], k: usize, bones: &[(Vec3, Vec3)]) -> Vec<Vec3> {
    use rayon::prelude::*;
    if points.is_empty() {
        return Vec::new();
    }
    let grid = Grid::new(points, k);
    let centroid = points.iter().copied().sum::<Vec3>() / points.len() as f32;
    points
        .par_iter()
        .map(|&p| {
            let nn = grid.knn(points, p, k);
            let mean = nn.iter().map(|&i| points[i]).sum::<Vec3>() / nn.len() as f32;
            let mut c = Mat3::ZERO;
            for &i in &nn {
                let d = points[i] - mean;
                c += Mat3::from_cols(d * d.x, d * d.y, d * d.z);
            }
            let mut n = smallest_eigenvector(c);
            let anchor = if bones.is_empty() {
                centroid
            } else {
                nearest_on_segments(bones, p)
            };
            if n.dot(p - anchor) < 0.0 {
                n = -n;
            }
            n
        })
        .collect()
}

/// The closest point to `p` on any of the segments.
pub fn nearest_on_segments(segments: &[(Vec3, Vec3)], p: Vec3) -> Vec3 {
    let mut best = (f32::INFINITY, p);
    for &(a, b) in segments {
        let ab = b - a;
        let t = ((p - a).dot(ab) / ab.length_squared().max(1e-12)).clamp(0.0, 1.0);
        let q = a + ab * t;
        let d = (p - q).length_squared();
        if d < best.0 {
            best = (d, q);
        }
    }
    best.1
}

/// Unit eigenvector of the smallest eigenvalue of a symmetric positive
/// semi-definite 3×3 matrix: power iteration on `(I − C/tr)⁸`.
fn smallest_eigenvector(c: Mat3) -> Vec3 {
    let tr = c.x_axis.x + c.y_axis.y + c.z_axis.z;
    if tr <= 0.0 {
        return Vec3::Y;
    }
    // Largest eigenvector of (tr·I − C) is the smallest of C.
    let m = Mat3::IDENTITY - c * (1.0 / tr);
    let m2 = m * m;
    let m8 = {
        let m4 = m2 * m2;
        m4 * m4
    };
    let mut v = Vec3::new(0.577, 0.578, 0.576);
    for _ in 0..12 {
        v = (m8 * v).try_normalize().unwrap_or(Vec3::Y);
    }
    v
}

/// A uniform hash grid over the points for k-nearest-neighbour queries.
struct Grid {
    origin: Vec3,
    cell: f32,
    dims: [usize; 3],
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl Grid {
    fn new(points: &[Vec3], k: usize) -> Self {
        let (lo, hi) =
            unif_mesh::mesh::bounds(points).expect("the grid is built for at least one point");
        let ext = (hi - lo).max(Vec3::splat(1e-6));
        // About k/2 points per cell on a surface-like set.
        let target_cells = (points.len() as f32 / (k as f32 * 0.5).max(1.0)).max(1.0);
        let area_like = ext.x * ext.y + ext.y * ext.z + ext.x * ext.z;
        // A thin set (collinear or nearly so) has almost no area: bound the
        // cell below by extent / points, so a line of n points gets about n
        // cells along it, not millions of empty ones.
        let mut cell = (area_like / target_cells)
            .sqrt()
            .max(ext.max_element() / points.len() as f32)
            .max(1e-6);
        let max_cells = 1u64 << 24;
        loop {
            let d = ((ext / cell).ceil().as_uvec3() + 1).as_u64vec3();
            if d.x * d.y * d.z <= max_cells {
                break;
            }
            cell *= 1.5;
        }
        let dims = {
            let d = (ext / cell).ceil().as_uvec3() + 1;
            [d.x as usize, d.y as usize, d.z as usize]
        };
        let mut counts = vec![0u32; dims[0] * dims[1] * dims[2] + 1];
        let idx = |p: Vec3| -> usize {
            let c = ((p - lo) / cell).floor().as_uvec3();
            let c = [
                (c.x as usize).min(dims[0] - 1),
                (c.y as usize).min(dims[1] - 1),
                (c.z as usize).min(dims[2] - 1),
            ];
            (c[2] * dims[1] + c[1]) * dims[0] + c[0]
        };
        for &p in points {
            counts[idx(p) + 1] += 1;
        }
        for i in 1..counts.len() {
            counts[i] += counts[i - 1];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; points.len()];
        for (i, &p) in points.iter().enumerate() {
            let c = idx(p);
            items[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        Self {
            origin: lo,
            cell,
            dims,
            starts: counts,
            items,
        }
    }

    /// Indices of the k nearest points to `p` (including p itself when it is
    /// one of the points); fewer when there are fewer points.
    fn knn(&self, points: &[Vec3], p: Vec3, k: usize) -> Vec<usize> {
        let k = k.min(points.len());
        let c = ((p - self.origin) / self.cell).floor();
        let c = [c.x as i64, c.y as i64, c.z as i64];
        let mut best: Vec<(f32, usize)> = Vec::with_capacity(k + 1);
        // Far enough for the cube about c to cover the whole grid, from a
        // query inside it or outside (`fill_from_nearest`'s loose points).
        let max_r = (0..3)
            .map(|a| c[a].abs().max((self.dims[a] as i64 - 1 - c[a]).abs()))
            .max()
            .expect("three dims");
        let dims = self.dims.map(|d| d as i64);
        let visit = |best: &mut Vec<(f32, usize)>, x: i64, y: i64, z: i64| {
            let (x, y, z) = (x as usize, y as usize, z as usize);
            let cell = (z * self.dims[1] + y) * self.dims[0] + x;
            for &i in &self.items[self.starts[cell] as usize..self.starts[cell + 1] as usize] {
                let d = (points[i as usize] - p).length_squared();
                if best.len() < k || d < best[k - 1].0 {
                    let at = best.partition_point(|b| b.0 <= d);
                    best.insert(at, (d, i as usize));
                    best.truncate(k);
                }
            }
        };
        for r in 0..=max_r {
            // Only the shell of cells at Chebyshev distance r from c, clipped
            // to the grid, in z, y, x order (the order of a full cube scan,
            // so ties between equal distances resolve the same way).
            let range = |a: usize| (c[a] - r).max(0)..=(c[a] + r).min(dims[a] - 1);
            for z in range(2) {
                for y in range(1) {
                    if (z - c[2]).abs() == r || (y - c[1]).abs() == r {
                        for x in range(0) {
                            visit(&mut best, x, y, z);
                        }
                    } else {
                        // Inside the z and y faces only the two x ends are on it.
                        for x in [c[0] - r, c[0] + r] {
                            if range(0).contains(&x) {
                                visit(&mut best, x, y, z);
                            }
                        }
                    }
                }
            }
            // Every point outside the searched cube is farther than r·cell.
            if best.len() == k && best[k - 1].0.sqrt() <= r as f32 * self.cell {
                break;
            }
            // The cube covers the whole grid: every point has been seen.
            if (0..3).all(|a| c[a] - r <= 0 && c[a] + r >= dims[a] - 1) {
                break;
            }
        }
        best.into_iter().map(|b| b.1).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn sphere(n: usize, r: f32, seed: u64) -> Vec<Vec3> {
        let mut rng = Rng::new(seed);
        (0..n).map(|_| rng.unit3() * r).collect()
    }

    #[test]
    fn knn_matches_brute_force() {
        let mut rng = Rng::new(3);
        let pts: Vec<Vec3> = (0..500)
            .map(|_| {
                Vec3::new(
                    rng.range(-1.0, 1.0),
                    rng.range(0.0, 0.1),
                    rng.range(-2.0, 2.0),
                )
            })
            .collect();
        let grid = Grid::new(&pts, 8);
        for q in 0..50 {
            let p = pts[q * 7];
            let got = grid.knn(&pts, p, 8);
            let mut all: Vec<(f32, usize)> = pts
                .iter()
                .enumerate()
                .map(|(i, x)| ((*x - p).length_squared(), i))
                .collect();
            all.sort_by(|a, b| a.0.total_cmp(&b.0));
            let want: Vec<f32> = all[..8].iter().map(|a| a.0).collect();
            let got_d: Vec<f32> = got.iter().map(|&i| (pts[i] - p).length_squared()).collect();
            assert_eq!(got_d, want);
        }
    }

    /// `fill_from_nearest` (its brute force, at these sizes) and the grid's
    /// `knn` it uses for many loose points both find the nearest known
    /// point, for points inside and far outside the known ones' box.
    #[test]
    fn unknown_normals_come_from_the_nearest_known_point() {
        let mut rng = Rng::new(4);
        let known_pts: Vec<Vec3> = (0..400)
            .map(|_| {
                Vec3::new(
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                )
            })
            .collect();
        let loose: Vec<Vec3> = (0..300)
            .map(|i| {
                let p = Vec3::new(
                    rng.range(-1.2, 1.2),
                    rng.range(-1.2, 1.2),
                    rng.range(-1.2, 1.2),
                );
                if i % 50 == 0 { p * 40.0 } else { p }
            })
            .collect();
        let points: Vec<Vec3> = known_pts.iter().chain(&loose).copied().collect();
        let known: Vec<bool> = (0..points.len()).map(|i| i < known_pts.len()).collect();
        let normals: Vec<Vec3> = (0..points.len())
            .map(|i| {
                if i < known_pts.len() {
                    Vec3::new(i as f32, 0.0, 1.0)
                } else {
                    Vec3::ZERO
                }
            })
            .collect();
        let want: Vec<Vec3> = loose
            .iter()
            .map(|q| {
                let j = (0..known_pts.len())
                    .min_by(|&a, &b| {
                        known_pts[a]
                            .distance_squared(*q)
                            .total_cmp(&known_pts[b].distance_squared(*q))
                    })
                    .unwrap();
                normals[j]
            })
            .collect();
        let mut brute = normals.clone();
        fill_from_nearest(&points, &known, &mut brute);
        assert_eq!(&brute[known_pts.len()..], &want[..]);
        // The grid path, on the same points (forced by building it here).
        let grid = Grid::new(&known_pts, DEFAULT_NORMAL_K);
        for (q, w) in loose.iter().zip(&want) {
            let j = grid.knn(&known_pts, *q, 1)[0];
            assert_eq!(normals[j], *w, "query {q}");
        }
    }

    fn brute_force_distances(pts: &[Vec3], p: Vec3, k: usize) -> Vec<f32> {
        let mut all: Vec<f32> = pts.iter().map(|x| (*x - p).length_squared()).collect();
        all.sort_by(f32::total_cmp);
        all.truncate(k);
        all
    }

    #[test]
    fn knn_on_thin_sets_matches_brute_force_with_a_grid_the_size_of_the_set() {
        // Collinear points (two, and 300 unevenly spaced with one far
        // outlier) and a flat sheet: the cell from the set's "area" would be
        // microscopic and the grid millions of cells long.
        let mut rng = Rng::new(9);
        let mut line: Vec<Vec3> = (0..300)
            .map(|_| Vec3::new(rng.range(0.0, 1.0).powi(3), 0.0, 0.0))
            .collect();
        line.push(Vec3::new(40.0, 0.0, 0.0));
        let sheet: Vec<Vec3> = (0..400)
            .map(|_| Vec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), 0.0))
            .collect();
        let two = vec![Vec3::ZERO, Vec3::X];
        for pts in [two, line, sheet] {
            let grid = Grid::new(&pts, DEFAULT_NORMAL_K);
            let cells = grid.dims.iter().product::<usize>();
            assert!(
                cells <= 4 * (pts.len() + 2),
                "{:?} cells for {}",
                grid.dims,
                pts.len()
            );
            for &p in &pts {
                let got: Vec<f32> = grid
                    .knn(&pts, p, DEFAULT_NORMAL_K)
                    .iter()
                    .map(|&i| (pts[i] - p).length_squared())
                    .collect();
                assert_eq!(got, brute_force_distances(&pts, p, DEFAULT_NORMAL_K));
            }
        }
    }

    #[test]
    fn degenerate_sets_get_unit_normals_across_their_span() {
        let line = |n: usize| -> Vec<Vec3> {
            (0..n)
                .map(|i| Vec3::new(i as f32 * 0.01, 0.0, 0.0))
                .collect()
        };
        let flat: Vec<Vec3> = (0..100)
            .map(|i| Vec3::new((i % 10) as f32 * 0.1, (i / 10) as f32 * 0.1, 0.5))
            .collect();
        // (points, the direction the normals must be perpendicular to, if any)
        let cases: Vec<(Vec<Vec3>, Option<Vec3>)> = vec![
            (vec![Vec3::ONE], None),
            (vec![Vec3::ZERO, Vec3::X], Some(Vec3::X)),
            (line(3), Some(Vec3::X)),
            (line(100), Some(Vec3::X)),
            (vec![Vec3::splat(0.25); 40], None),
            (flat.clone(), Some(Vec3::X)),
            (flat, Some(Vec3::Y)),
        ];
        for (pts, across) in cases {
            let n = estimate_normals(&pts, DEFAULT_NORMAL_K, &[]);
            assert_eq!(n.len(), pts.len());
            for n in &n {
                assert!(n.is_finite() && (n.length() - 1.0).abs() < 1e-4, "{n}");
                if let Some(d) = across {
                    assert!(
                        n.dot(d).abs() < 1e-3,
                        "{n} not across {d} ({} points)",
                        pts.len()
                    );
                }
            }
        }
        // Through the scan policy: a two-point scan without faces or normals.
        let m = Mesh::new(vec![Vec3::ZERO, Vec3::X], vec![]);
        let (n, s) = scan_normals(&m, &[]);
        assert_eq!((n.len(), s), (2, NormalSource::Estimated));
    }

    #[test]
    fn estimated_sphere_normals_are_radial_and_outward() {
        let pts = sphere(3000, 0.3, 1);
        let n = estimate_normals(&pts, 12, &[]);
        let mut worst: f32 = 1.0;
        for (p, n) in pts.iter().zip(&n) {
            assert!((n.length() - 1.0).abs() < 1e-4);
            worst = worst.min(n.dot(p.normalize()));
        }
        assert!(worst > 0.9, "worst cosine {worst}");
    }

    #[test]
    fn bones_orient_normals_of_a_thin_cylinder_outward() {
        // A long thin cylinder off-centre: the centroid rule would fail on
        // the far side, the bone rule must not.
        let mut rng = Rng::new(5);
        let pts: Vec<Vec3> = (0..3000)
            .map(|_| {
                let a = rng.range(0.0, std::f32::consts::TAU);
                Vec3::new(0.05 * a.cos(), rng.range(0.0, 1.0), 0.05 * a.sin())
            })
            .collect();
        let bone = [(Vec3::ZERO, Vec3::Y)];
        let n = estimate_normals(&pts, 12, &bone);
        for (p, n) in pts.iter().zip(&n) {
            let radial = Vec3::new(p.x, 0.0, p.z).normalize();
            assert!(n.dot(radial) > 0.8, "{n} at {p}");
        }
    }

    #[test]
    fn policy_prefers_file_then_faces_then_estimate() {
        let mut m = unif_mesh::mesh::test_meshes::centred_cube();
        assert_eq!(scan_normals(&m, &[]).1, NormalSource::Faces);
        m.normals = Some(vec![Vec3::new(0.0, 2.0, 0.0); 8]);
        let (n, s) = scan_normals(&m, &[]);
        assert_eq!(s, NormalSource::File);
        assert_eq!(n[0], Vec3::Y, "file normals are normalised");
        m.normals = None;
        m.triangles.clear();
        assert_eq!(scan_normals(&m, &[]).1, NormalSource::Estimated);
    }
}
