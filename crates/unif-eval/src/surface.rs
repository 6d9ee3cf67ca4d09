//! Seeded point sets on the surfaces being compared: area-weighted samples
//! on a triangle mesh (with the source triangle, its normal and part label)
//! and resampling of a raw scan (a point cloud, or its faces when it has
//! them). World frame, metres.

use glam::{DVec3, Vec3};
use unif_core::init::SplitMix64;

/// A triangle surface with an optional part label per vertex.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriangleSurface {
    pub positions: Vec<Vec3>,
    pub triangles: Vec<[u32; 3]>,
    /// Part label per vertex (the mesher's argmin part), if known.
    pub labels: Option<Vec<u32>>,
}

impl TriangleSurface {
    /// From a unif-gpu mesh (labels per vertex).
    pub fn from_extracted(mesh: &unif_gpu::Mesh) -> Self {
        Self {
            positions: mesh.positions.clone(),
            triangles: mesh.triangles.clone(),
            labels: Some(mesh.labels.clone()),
        }
    }

    /// From a unif-data mesh (no labels).
    pub fn from_data(mesh: &unif_data::Mesh) -> Self {
        Self {
            positions: mesh.vertices.clone(),
            triangles: mesh.faces.clone(),
            labels: None,
        }
    }

    pub fn triangle(&self, t: usize) -> [Vec3; 3] {
        self.triangles[t].map(|i| self.positions[i as usize])
    }

    /// Unit normal of triangle `t` (counter-clockwise = outward).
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

    /// Total area, m².
    pub fn area(&self) -> f64 {
        (0..self.triangles.len())
            .map(|t| triangle_area(self.triangle(t)))
            .sum()
    }
}

fn triangle_area([a, b, c]: [Vec3; 3]) -> f64 {
    let (a, b, c) = (a.as_dvec3(), b.as_dvec3(), c.as_dvec3());
    0.5 * (b - a).cross(c - a).length()
}

/// Points on a surface with where they came from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SurfaceSamples {
    pub points: Vec<Vec3>,
    /// Unit normal at each point (the face normal, or the scan's normal).
    pub normals: Vec<Vec3>,
    /// Source triangle per point (`None` for point-cloud resampling).
    pub triangles: Option<Vec<u32>>,
}

fn uniform01(r: &mut SplitMix64) -> f64 {
    (r.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// `count` points uniformly distributed over the area of `surface` (seeded).
/// Degenerate triangles are never chosen; an empty or zero-area surface
/// gives no points.
pub fn sample_mesh(surface: &TriangleSurface, count: usize, seed: u64) -> SurfaceSamples {
    let mut cumulative = Vec::with_capacity(surface.triangles.len());
    let mut total = 0.0f64;
    for t in 0..surface.triangles.len() {
        total += triangle_area(surface.triangle(t));
        cumulative.push(total);
    }
    let mut out = SurfaceSamples {
        triangles: Some(Vec::with_capacity(count)),
        ..Default::default()
    };
    if total.is_nan() || total <= 0.0 {
        return out;
    }
    let mut rng = SplitMix64::new(seed);
    let tris = out.triangles.as_mut().expect("set above");
    for _ in 0..count {
        let target = uniform01(&mut rng) * total;
        let t = cumulative
            .partition_point(|&c| c <= target)
            .min(cumulative.len() - 1);
        let [a, b, c] = surface.triangle(t).map(|v| v.as_dvec3());
        let (mut u, mut v) = (uniform01(&mut rng), uniform01(&mut rng));
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        let p: DVec3 = a + (b - a) * u + (c - a) * v;
        out.points.push(p.as_vec3());
        out.normals.push(surface.face_normal(t));
        tris.push(t as u32);
    }
    out
}

/// `count` points drawn from a point cloud with replacement (seeded); all
/// points in order when `count` equals the cloud's size.
pub fn resample_cloud(
    points: &[Vec3],
    normals: &[Vec3],
    count: usize,
    seed: u64,
) -> SurfaceSamples {
    let mut out = SurfaceSamples::default();
    if points.is_empty() {
        return out;
    }
    if count == points.len() {
        out.points = points.to_vec();
        out.normals = normals.to_vec();
        return out;
    }
    let mut rng = SplitMix64::new(seed);
    for _ in 0..count {
        let i = (rng.next_u64() % points.len() as u64) as usize;
        out.points.push(points[i]);
        out.normals
            .push(normals.get(i).copied().unwrap_or(Vec3::ZERO));
    }
    out
}

/// Samples a raw scan: its surface when it has faces, else its points.
pub fn sample_scan(scan: &unif_data::Mesh, count: usize, seed: u64) -> SurfaceSamples {
    if scan.faces.is_empty() {
        let normals = scan.normals.clone().unwrap_or_default();
        resample_cloud(&scan.vertices, &normals, count, seed)
    } else {
        sample_mesh(&TriangleSurface::from_data(scan), count, seed)
    }
}

/// Distance (metres) from `p` to the closest point of triangle `abc`
/// (Ericson, *Real-Time Collision Detection*, §5.1.5), in f64.
pub fn point_triangle_distance(p: Vec3, [a, b, c]: [Vec3; 3]) -> f32 {
    let (p, a, b, c) = (p.as_dvec3(), a.as_dvec3(), b.as_dvec3(), c.as_dvec3());
    let closest = || -> DVec3 {
        let (ab, ac, ap) = (b - a, c - a, p - a);
        let (d1, d2) = (ab.dot(ap), ac.dot(ap));
        if d1 <= 0.0 && d2 <= 0.0 {
            return a;
        }
        let bp = p - b;
        let (d3, d4) = (ab.dot(bp), ac.dot(bp));
        if d3 >= 0.0 && d4 <= d3 {
            return b;
        }
        let vc = d1 * d4 - d3 * d2;
        if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
            return a + ab * (d1 / (d1 - d3));
        }
        let cp = p - c;
        let (d5, d6) = (ab.dot(cp), ac.dot(cp));
        if d6 >= 0.0 && d5 <= d6 {
            return c;
        }
        let vb = d5 * d2 - d1 * d6;
        if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
            return a + ac * (d2 / (d2 - d6));
        }
        let va = d3 * d6 - d5 * d4;
        if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
            return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
        }
        let denom = 1.0 / (va + vb + vc);
        if !denom.is_finite() {
            // Degenerate triangle: nearest of its vertices.
            return [a, b, c]
                .into_iter()
                .min_by(|x, y| x.distance(p).total_cmp(&y.distance(p)))
                .expect("three vertices");
        }
        a + ab * (vb * denom) + ac * (vc * denom)
    };
    closest().distance(p) as f32
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Unit square in z = 0 as two triangles, normal +z.
    pub(crate) fn square(size: f32, z: f32) -> TriangleSurface {
        TriangleSurface {
            positions: vec![
                Vec3::new(0.0, 0.0, z),
                Vec3::new(size, 0.0, z),
                Vec3::new(size, size, z),
                Vec3::new(0.0, size, z),
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            labels: Some(vec![0, 0, 1, 1]),
        }
    }

    #[test]
    fn mesh_samples_lie_on_the_surface_and_are_seeded() {
        let s = square(2.0, 0.5);
        let a = sample_mesh(&s, 2000, 3);
        assert_eq!(a, sample_mesh(&s, 2000, 3));
        assert_ne!(a.points, sample_mesh(&s, 2000, 4).points);
        assert!(a.points.iter().all(|p| (p.z - 0.5).abs() < 1e-6
            && (0.0..=2.0).contains(&p.x)
            && (0.0..=2.0).contains(&p.y)));
        assert!(a.normals.iter().all(|n| (*n - Vec3::Z).length() < 1e-6));
        // Area-weighted: each half of the square holds about half the points.
        let left = a.points.iter().filter(|p| p.x < 1.0).count();
        assert!((left as f64 / 2000.0 - 0.5).abs() < 0.05, "{left}");
        assert!((s.area() - 4.0).abs() < 1e-9);
    }

    #[test]
    fn point_triangle_distance_regions() {
        let t = [Vec3::ZERO, Vec3::X, Vec3::Y];
        assert!((point_triangle_distance(Vec3::new(0.2, 0.2, 0.3), t) - 0.3).abs() < 1e-6);
        assert!(
            (point_triangle_distance(Vec3::new(-1.0, -1.0, 0.0), t) - 2f32.sqrt()).abs() < 1e-6
        );
        assert!((point_triangle_distance(Vec3::new(0.5, -2.0, 0.0), t) - 2.0).abs() < 1e-6);
        let d = point_triangle_distance(Vec3::new(1.0, 1.0, 0.0), t);
        assert!((d - 0.5f32.sqrt()).abs() < 1e-6, "{d}");
        // Degenerate triangle.
        let line = [Vec3::ZERO, Vec3::X, Vec3::X * 2.0];
        assert!(point_triangle_distance(Vec3::new(3.0, 0.0, 0.0), line).is_finite());
    }

    #[test]
    fn cloud_resampling_is_seeded_and_draws_from_the_cloud() {
        let pts: Vec<Vec3> = (0..50).map(|i| Vec3::splat(i as f32)).collect();
        let a = resample_cloud(&pts, &[], 200, 1);
        assert_eq!(a.points.len(), 200);
        assert_eq!(a, resample_cloud(&pts, &[], 200, 1));
        assert!(a.points.iter().all(|p| pts.contains(p)));
        assert_eq!(resample_cloud(&pts, &[], 50, 9).points, pts);
    }
}
