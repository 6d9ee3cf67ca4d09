//! The paper's surface metrics between a raw scan and an extracted mesh, in
//! millimetres: p2s (scan → mesh), Chamfer (mean of the two directions'
//! means), recall / precision within τ and F1, with per-part figures from
//! the mesh's part labels; normal consistency between two meshes.
//!
//! Distances to a mesh are exact point-to-triangle distances
//! ([`TriangleIndex`]): scan → mesh always; mesh → ground truth too
//! ([`compare_mesh_to_mesh`]). Mesh → scan distances are point-to-point to
//! the scan samples (a raw scan is a point cloud). A point cloud would not
//! do for a ground truth: to N samples over an area A the mean
//! nearest-sample distance of a point on the surface itself is about
//! 0.5·√(A/N), 5 mm for 20 000 samples on a 2 m² body, which would bury the
//! model's own error.

use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::surface::point_triangle_distance;
use unif_mesh::sample::SurfaceSamples;
use unif_mesh::{Mesh, PointIndex};

/// Distances from every point of `from` to the point set `to` (metres).
pub fn cloud_distances(from: &[Vec3], to: &PointIndex) -> Vec<f32> {
    from.par_iter().map(|&p| to.nearest(p).1).collect()
}

/// Exact point-to-surface distances to a triangle mesh (world frame,
/// metres). A kd-tree holds the triangles' centroids; the nearest
/// centroid's triangle gives an upper bound d, and every triangle whose
/// centroid lies within d + `reach` (the largest centroid-to-vertex
/// distance of the mesh) is tested, which includes the closest one. Exact
/// for any mesh; fast when its triangles are of similar size (marching
/// cubes, scanned or generated meshes): one huge triangle widens every
/// query's range.
pub struct TriangleIndex<'a> {
    mesh: &'a Mesh,
    centroids: PointIndex,
    reach: f32,
}

impl<'a> TriangleIndex<'a> {
    /// Indexes every triangle of `mesh`.
    pub fn new(mesh: &'a Mesh) -> Self {
        let mut reach = 0.0f32;
        let centroids: Vec<Vec3> = (0..mesh.triangles.len())
            .map(|t| {
                let v = mesh.triangle(t);
                let c = (v[0] + v[1] + v[2]) / 3.0;
                for p in v {
                    reach = reach.max(p.distance(c));
                }
                c
            })
            .collect();
        Self {
            mesh,
            centroids: PointIndex::new(&centroids),
            // Rounding of the centroids and of the distances.
            reach: reach * (1.0 + 1e-5) + 1e-7,
        }
    }

    /// (distance in metres, triangle) of the closest point of the mesh to
    /// `q`; infinite (triangle 0) for a mesh without triangles.
    pub fn nearest(&self, q: Vec3) -> (f32, u32) {
        if self.centroids.is_empty() {
            return (f32::INFINITY, 0);
        }
        let distance = |t: usize| point_triangle_distance(q, self.mesh.triangle(t));
        let first = self.centroids.nearest(q).0;
        let mut best = (distance(first), first as u32);
        // A NaN first distance (a non-finite vertex) searches everything.
        let radius = if best.0.is_nan() {
            f32::INFINITY
        } else {
            best.0 + self.reach
        };
        for t in self.centroids.within(q, radius) {
            let d = distance(t);
            if d < best.0 || best.0.is_nan() {
                best = (d, t as u32);
            }
        }
        best
    }
}

/// For every query point: its exact distance (metres) to `surface` and the
/// triangle that gives it.
pub fn surface_distances(queries: &[Vec3], surface: &TriangleIndex<'_>) -> Vec<(f32, u32)> {
    queries.par_iter().map(|&q| surface.nearest(q)).collect()
}

/// Reads a number written by serde_json, where NaN and ±∞ became `null`,
/// back as NaN.
pub fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Metrics of one comparison (millimetres and percent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurfaceMetrics {
    /// Mean scan → mesh distance, mm.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub p2s_mm: f64,
    /// Mean mesh → scan distance, mm.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub s2p_mm: f64,
    /// (p2s + s2p) / 2, mm.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub chamfer_mm: f64,
    /// Share of scan points within τ of the mesh, %.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub recall_pct: f64,
    /// Share of mesh samples within τ of the scan, %.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub precision_pct: f64,
    /// Harmonic mean of recall and precision, %.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub f1_pct: f64,
    /// τ of recall, precision and F1, mm.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub tau_mm: f64,
    /// Scan points compared.
    pub scan_points: usize,
    /// Mesh samples compared.
    pub mesh_points: usize,
}

/// Figures of one part label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartMetrics {
    /// The part label.
    pub part: u32,
    /// The part's name: the skeleton joint that owns it (empty where the
    /// comparison had no model, filled in by the evaluator).
    #[serde(default)]
    pub name: String,
    /// Scan points whose nearest mesh triangle has this label.
    pub scan_points: usize,
    /// Mesh samples on triangles with this label.
    pub mesh_points: usize,
    /// Mean scan → mesh distance of those scan points, mm (NaN if none).
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub p2s_mm: f64,
    /// Mean mesh → scan distance of those mesh samples, mm (NaN if none).
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub s2p_mm: f64,
    /// Share of those scan points within τ of the mesh, %.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub recall_pct: f64,
    /// Share of those mesh samples within τ of the scan, %.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub precision_pct: f64,
}

/// All surface figures of one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// Whole-surface figures.
    pub metrics: SurfaceMetrics,
    /// Figures per part label present.
    pub parts: Vec<PartMetrics>,
}

fn mean_mm(d: impl Iterator<Item = f32>) -> f64 {
    let (mut s, mut n) = (0.0f64, 0usize);
    for x in d {
        s += x as f64;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        1000.0 * s / n as f64
    }
}

fn share_within(d: impl Iterator<Item = f32>, tau_m: f32) -> f64 {
    let (mut k, mut n) = (0usize, 0usize);
    for x in d {
        k += (x < tau_m) as usize;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        100.0 * k as f64 / n as f64
    }
}

/// F1 (%) from recall and precision (%); 0 when both are 0.
pub fn f1(recall_pct: f64, precision_pct: f64) -> f64 {
    if recall_pct + precision_pct > 0.0 {
        2.0 * recall_pct * precision_pct / (recall_pct + precision_pct)
    } else {
        0.0
    }
}

/// Summary figures from the two directions' distances (metres).
pub fn summarise(scan_to_mesh_m: &[f32], mesh_to_scan_m: &[f32], tau_mm: f64) -> SurfaceMetrics {
    let tau = (tau_mm / 1000.0) as f32;
    let p2s = mean_mm(scan_to_mesh_m.iter().copied());
    let s2p = mean_mm(mesh_to_scan_m.iter().copied());
    let recall = share_within(scan_to_mesh_m.iter().copied(), tau);
    let precision = share_within(mesh_to_scan_m.iter().copied(), tau);
    SurfaceMetrics {
        p2s_mm: p2s,
        s2p_mm: s2p,
        chamfer_mm: 0.5 * (p2s + s2p),
        recall_pct: recall,
        precision_pct: precision,
        f1_pct: f1(recall, precision),
        tau_mm,
        scan_points: scan_to_mesh_m.len(),
        mesh_points: mesh_to_scan_m.len(),
    }
}

/// The two directions of a comparison, metres: for every reference sample
/// its distance to `mesh`'s surface and the triangle that gave it, and for
/// every one of `mesh_samples` its distance to the reference: to the
/// surface of `reference_mesh` when given, else to the nearest reference
/// sample. Both sample sets must be non-empty.
pub fn two_way_distances(
    reference: &SurfaceSamples,
    reference_mesh: Option<&Mesh>,
    mesh: &Mesh,
    mesh_samples: &SurfaceSamples,
) -> (Vec<(f32, u32)>, Vec<f32>) {
    let to_mesh = surface_distances(&reference.points, &TriangleIndex::new(mesh));
    let to_reference = match reference_mesh {
        Some(surface) => surface_distances(&mesh_samples.points, &TriangleIndex::new(surface))
            .into_iter()
            .map(|d| d.0)
            .collect(),
        None => cloud_distances(&mesh_samples.points, &PointIndex::new(&reference.points)),
    };
    (to_mesh, to_reference)
}

/// Compares scan samples with an extracted mesh (sampled `mesh_samples`);
/// mesh → scan distances are to the nearest scan sample.
/// An empty mesh gives infinite distances and zero recall/precision.
pub fn compare_scan_to_mesh(
    scan: &SurfaceSamples,
    mesh: &Mesh,
    mesh_samples: &SurfaceSamples,
    tau_mm: f64,
) -> Comparison {
    compare(scan, None, mesh, mesh_samples, tau_mm)
}

/// Compares a reference mesh (a ground truth; `reference_samples` drawn on
/// it) with an extracted mesh, point-to-triangle both ways.
/// An empty mesh gives infinite distances and zero recall/precision.
pub fn compare_mesh_to_mesh(
    reference: &Mesh,
    reference_samples: &SurfaceSamples,
    mesh: &Mesh,
    mesh_samples: &SurfaceSamples,
    tau_mm: f64,
) -> Comparison {
    compare(
        reference_samples,
        Some(reference),
        mesh,
        mesh_samples,
        tau_mm,
    )
}

/// Both comparisons: `reference` are the scan's or the reference mesh's
/// samples, `reference_mesh` that mesh (None for a scan).
fn compare(
    reference: &SurfaceSamples,
    reference_mesh: Option<&Mesh>,
    mesh: &Mesh,
    mesh_samples: &SurfaceSamples,
    tau_mm: f64,
) -> Comparison {
    if mesh_samples.points.is_empty() || reference.points.is_empty() {
        // Nothing to compare with: every distance is infinite, and the
        // counts say how many samples each side had (0 for the empty one).
        let inf = [f32::INFINITY];
        let mut metrics = summarise(&inf, &inf, tau_mm);
        metrics.scan_points = reference.points.len();
        metrics.mesh_points = mesh_samples.points.len();
        return Comparison {
            metrics,
            parts: Vec::new(),
        };
    }
    let (s2m, m2s) = two_way_distances(reference, reference_mesh, mesh, mesh_samples);
    let s2m_d: Vec<f32> = s2m.iter().map(|d| d.0).collect();
    let metrics = summarise(&s2m_d, &m2s, tau_mm);
    let mut parts = Vec::new();
    if mesh.labels.is_some() {
        let tris = mesh_samples.triangles.as_ref().expect("mesh samples");
        let sample_label: Vec<u32> = tris
            .iter()
            .map(|&t| mesh.triangle_label(t as usize).expect("labels"))
            .collect();
        let scan_label: Vec<u32> = s2m
            .iter()
            .map(|&(_, t)| mesh.triangle_label(t as usize).expect("labels"))
            .collect();
        let max = sample_label
            .iter()
            .chain(&scan_label)
            .copied()
            .max()
            .unwrap_or(0);
        let tau = (tau_mm / 1000.0) as f32;
        for part in 0..=max {
            let s: Vec<f32> = s2m_d
                .iter()
                .zip(&scan_label)
                .filter(|(_, l)| **l == part)
                .map(|(d, _)| *d)
                .collect();
            let m: Vec<f32> = m2s
                .iter()
                .zip(&sample_label)
                .filter(|(_, l)| **l == part)
                .map(|(d, _)| *d)
                .collect();
            if s.is_empty() && m.is_empty() {
                continue;
            }
            parts.push(PartMetrics {
                part,
                name: String::new(),
                scan_points: s.len(),
                mesh_points: m.len(),
                p2s_mm: mean_mm(s.iter().copied()),
                s2p_mm: mean_mm(m.iter().copied()),
                recall_pct: share_within(s.iter().copied(), tau),
                precision_pct: share_within(m.iter().copied(), tau),
            });
        }
    }
    Comparison { metrics, parts }
}

/// Normal consistency of two sample sets: the mean over both directions of
/// |n · n'| with n' the normal of the nearest sample of the other set (the
/// Occupancy Networks convention: orientation-agnostic, so 1 means the
/// normals are parallel everywhere, and an inside-out sheet scores as its
/// right-side-out twin).
pub fn normal_consistency(a: &SurfaceSamples, b: &SurfaceSamples) -> f64 {
    if a.points.is_empty() || b.points.is_empty() {
        return f64::NAN;
    }
    let one_way = |from: &SurfaceSamples, to: &SurfaceSamples| -> f64 {
        let index = PointIndex::new(&to.points);
        // Summed in point order (a parallel sum associates as rayon splits
        // the work, so its last digits would vary from run to run).
        let s: f64 = from
            .points
            .par_iter()
            .zip(&from.normals)
            .map(|(&p, n)| n.dot(to.normals[index.nearest(p).0]).abs() as f64)
            .collect::<Vec<_>>()
            .iter()
            .sum();
        s / from.points.len() as f64
    };
    0.5 * (one_way(a, b) + one_way(b, a))
}

#[cfg(test)]
pub(crate) mod tests_support {
    use super::*;

    /// A UV sphere of radius r (outward triangles).
    pub fn sphere(r: f32, n: u32) -> Mesh {
        let mut positions = Vec::new();
        let mut triangles = Vec::new();
        let rings = n;
        let segs = 2 * n;
        for i in 0..=rings {
            let th = std::f32::consts::PI * i as f32 / rings as f32;
            for j in 0..segs {
                let ph = std::f32::consts::TAU * j as f32 / segs as f32;
                positions.push(r * Vec3::new(th.sin() * ph.cos(), th.cos(), th.sin() * ph.sin()));
            }
        }
        for i in 0..rings {
            for j in 0..segs {
                let a = i * segs + j;
                let b = i * segs + (j + 1) % segs;
                let c = a + segs;
                let d = b + segs;
                triangles.push([a, b, d]);
                triangles.push([a, d, c]);
            }
        }
        Mesh {
            positions,
            triangles,
            ..Mesh::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::tests_support::sphere;
    use super::*;
    use unif_mesh::Mesh;
    use unif_mesh::sample::sample_mesh;
    use unif_mesh::sample::test_surfaces::square;

    /// Concentric UV spheres, whose pole triangles have two equal corners:
    /// CD is the 7 mm gap (their NaN distances made it NaN), and an empty
    /// side reports its own count, 0.
    #[test]
    fn concentric_uv_spheres_and_empty_sides() {
        let (a, b) = (sphere(0.5, 300), sphere(0.507, 300));
        let degenerate = (0..a.triangles.len())
            .filter(|&t| {
                let [x, y, z] = a.triangle(t);
                x == y || y == z || x == z
            })
            .count();
        assert!(degenerate > 0, "no pole triangles: the case tests nothing");
        let (sa, sb) = (sample_mesh(&a, 30_000, 1), sample_mesh(&b, 30_000, 2));
        let m = compare_mesh_to_mesh(&a, &sa, &b, &sb, 10.0).metrics;
        assert!((m.chamfer_mm - 7.0).abs() < 0.05, "{m:?}");
        assert!(m.precision_pct == 100.0 && m.recall_pct == 100.0, "{m:?}");
        let empty = compare_scan_to_mesh(&sa, &Mesh::default(), &SurfaceSamples::default(), 10.0);
        assert_eq!(
            (empty.metrics.scan_points, empty.metrics.mesh_points),
            (30_000, 0)
        );
        assert!(empty.metrics.chamfer_mm.is_infinite());
        let none = compare_scan_to_mesh(&SurfaceSamples::default(), &b, &sb, 10.0);
        assert_eq!(
            (none.metrics.scan_points, none.metrics.mesh_points),
            (0, 30_000)
        );
    }

    #[test]
    fn identical_surfaces_give_zero_and_full_f1() {
        let s = square(1.0, 0.0);
        let samples = sample_mesh(&s, 5000, 1);
        let c = compare_scan_to_mesh(&samples, &s, &samples, 10.0);
        assert!(c.metrics.p2s_mm < 1e-4, "{:?}", c.metrics);
        assert!(c.metrics.chamfer_mm < 1e-4);
        assert_eq!(c.metrics.f1_pct, 100.0);
        assert_eq!(c.metrics.tau_mm, 10.0);
        // Per part: the square's two triangles carry labels 0 and 1.
        assert_eq!(c.parts.len(), 2);
        assert!(c.parts.iter().all(|p| p.recall_pct == 100.0));
        assert!((normal_consistency(&samples, &samples) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn concentric_spheres_are_their_radius_gap_apart() {
        // Scan: points on the sphere r = 1.0 m (exactly on it); mesh: a
        // fine triangulated sphere r = 1.02 m (chord error < 0.2 mm).
        let (r1, r2) = (1.0f32, 1.02f32);
        let mesh = sphere(r2, 200);
        let mesh_samples = sample_mesh(&mesh, 100_000, 2);
        let mut rng = unif_core::init::SplitMix64::new(5);
        let scan_pts: Vec<Vec3> = (0..20_000)
            .map(|_| {
                let v = Vec3::new(
                    (rng.next_u64() % 2001) as f32 - 1000.0,
                    (rng.next_u64() % 2001) as f32 - 1000.0,
                    (rng.next_u64() % 2001) as f32 - 1000.0,
                );
                r1 * v.normalize_or(Vec3::X)
            })
            .collect();
        let scan = SurfaceSamples {
            normals: scan_pts.clone(),
            points: scan_pts,
            triangles: None,
        };
        let c = compare_scan_to_mesh(&scan, &mesh, &mesh_samples, 10.0);
        let gap_mm = 1000.0 * (r2 - r1) as f64;
        // Point-to-triangle: within the chord error (≤ 0.2 mm) of 20 mm.
        assert!((c.metrics.p2s_mm - gap_mm).abs() < 0.3, "{:?}", c.metrics);
        // Mesh → scan is point-to-point to 20 000 scan points (spacing
        // ≈ 25 mm): at least the gap, and not much more.
        assert!(c.metrics.s2p_mm >= gap_mm - 0.3 && c.metrics.s2p_mm < gap_mm + 10.0);
        // τ = 10 mm < 20 mm: nothing is within τ; τ = 30 mm: the scan is.
        assert_eq!(c.metrics.recall_pct, 0.0);
        assert_eq!(c.metrics.f1_pct, 0.0);
        let c30 = compare_scan_to_mesh(&scan, &mesh, &mesh_samples, 30.0);
        assert_eq!(c30.metrics.recall_pct, 100.0);
    }

    #[test]
    fn triangle_index_matches_brute_force() {
        // A coarse sphere with jittered vertices (triangles of mixed size and
        // shape) plus one large triangle beside it; queries near and far.
        let mut mesh = sphere(0.3, 12);
        let mut rng = unif_core::init::SplitMix64::new(11);
        let mut u = || (rng.next_u64() % 20_001) as f32 / 10_000.0 - 1.0;
        for p in &mut mesh.positions {
            *p += 0.03 * Vec3::new(u(), u(), u());
        }
        let n = mesh.positions.len() as u32;
        mesh.positions.extend([
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(0.5, 0.0, 0.9),
        ]);
        mesh.triangles.push([n, n + 1, n + 2]);
        let index = TriangleIndex::new(&mesh);
        for _ in 0..3000 {
            let q = Vec3::new(u(), u(), u()) * 1.5;
            let brute = (0..mesh.triangles.len())
                .map(|t| point_triangle_distance(q, mesh.triangle(t)))
                .fold(f32::INFINITY, f32::min);
            let (d, t) = index.nearest(q);
            assert_eq!(d, brute, "{q}");
            assert_eq!(point_triangle_distance(q, mesh.triangle(t as usize)), d);
        }
        assert_eq!(
            TriangleIndex::new(&Mesh::default()).nearest(Vec3::ZERO).0,
            f32::INFINITY
        );
    }

    #[test]
    fn mesh_to_mesh_distances_do_not_depend_on_the_sample_count() {
        // Two concentric fine spheres 5 mm apart, compared with only 2 000
        // samples each (spacing ≈ 80 mm on the 12.6 m² sphere): the
        // point-to-triangle comparison gives the gap both ways; the same
        // samples taken as a point cloud give mostly their spacing.
        let (r1, r2) = (1.0f32, 1.005f32);
        let (gt, mesh) = (sphere(r1, 200), sphere(r2, 200));
        let gap_mm = 1000.0 * (r2 - r1) as f64;
        for n in [2_000, 20_000] {
            let gt_samples = sample_mesh(&gt, n, 7);
            let mesh_samples = sample_mesh(&mesh, n, 8);
            let c = compare_mesh_to_mesh(&gt, &gt_samples, &mesh, &mesh_samples, 10.0).metrics;
            assert!((c.p2s_mm - gap_mm).abs() < 0.3, "{n}: {c:?}");
            assert!((c.s2p_mm - gap_mm).abs() < 0.3, "{n}: {c:?}");
            assert!((c.chamfer_mm - gap_mm).abs() < 0.3, "{n}: {c:?}");
            assert_eq!(c.f1_pct, 100.0, "{n}: every sample within 10 mm");
            let cloud = compare_scan_to_mesh(&gt_samples, &mesh, &mesh_samples, 10.0).metrics;
            assert_eq!(cloud.p2s_mm, c.p2s_mm, "the scan → mesh side is the same");
            assert!(cloud.s2p_mm > gap_mm + 3.0, "{n}: {cloud:?}");
        }
    }

    #[test]
    fn shifted_plane_gives_the_shift() {
        let mesh = square(1.0, 0.0);
        let mesh_samples = sample_mesh(&mesh, 20_000, 3);
        // Scan: the central part of the same square lifted by 4 mm.
        let scan_pts: Vec<Vec3> = sample_mesh(&square(0.8, 0.004), 5000, 4)
            .points
            .iter()
            .map(|p| *p + Vec3::new(0.1, 0.1, 0.0))
            .collect();
        let scan = SurfaceSamples {
            normals: vec![Vec3::Z; scan_pts.len()],
            points: scan_pts,
            triangles: None,
        };
        let c = compare_scan_to_mesh(&scan, &mesh, &mesh_samples, 10.0);
        assert!((c.metrics.p2s_mm - 4.0).abs() < 1e-3, "{:?}", c.metrics);
        assert_eq!(c.metrics.recall_pct, 100.0);
        // τ = 1 mm: the 4 mm shift is outside.
        let c1 = compare_scan_to_mesh(&scan, &mesh, &mesh_samples, 1.0);
        assert_eq!(c1.metrics.recall_pct, 0.0);
        assert!(c1.metrics.precision_pct < 1.0);
    }

    #[test]
    fn f1_is_the_harmonic_mean() {
        assert_eq!(f1(100.0, 100.0), 100.0);
        assert!((f1(50.0, 100.0) - 200.0 / 3.0).abs() < 1e-12);
        assert_eq!(f1(0.0, 0.0), 0.0);
    }

    #[test]
    fn empty_mesh_is_reported_not_hidden() {
        let scan = sample_mesh(&square(1.0, 0.0), 100, 1);
        let c = compare_scan_to_mesh(&scan, &Mesh::default(), &SurfaceSamples::default(), 10.0);
        assert!(c.metrics.p2s_mm.is_infinite());
        assert_eq!(c.metrics.f1_pct, 0.0);
    }
}
