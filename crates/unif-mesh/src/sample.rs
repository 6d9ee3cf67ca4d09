//! Seeded point sets on a surface: area-weighted samples on a triangle
//! mesh (with the source triangle, its normal) and resampling of a raw scan
//! (a point cloud, or its triangles when it has them). World frame, metres.
//! The one sampler of the workspace: eval's metrics and the tests use it.

use glam::{DVec3, Vec3};
use unif_core::init::SplitMix64;

use crate::Mesh;

/// Points on a surface with where they came from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SurfaceSamples {
    /// The sampled points (metres, world).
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
pub fn sample_mesh(surface: &Mesh, count: usize, seed: u64) -> SurfaceSamples {
    let mut cumulative = Vec::with_capacity(surface.triangles.len());
    let mut total = 0.0f64;
    for t in 0..surface.triangles.len() {
        total += crate::mesh::triangle_area(surface.triangle(t));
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

/// At most `count` distinct points of a point cloud: all of them, in order,
/// when `count` is at least the cloud's size, else `count` drawn without
/// replacement (seeded). Drawing with replacement kept only ~63 % of the
/// points when `count` was near the cloud's size, which thinned the
/// reference that mesh-to-scan distances are measured against.
pub fn resample_cloud(
    points: &[Vec3],
    normals: &[Vec3],
    count: usize,
    seed: u64,
) -> SurfaceSamples {
    let normal = |i: usize| normals.get(i).copied().unwrap_or(Vec3::ZERO);
    if count >= points.len() {
        return SurfaceSamples {
            points: points.to_vec(),
            normals: (0..points.len()).map(normal).collect(),
            triangles: None,
        };
    }
    // A partial Fisher–Yates shuffle of the indices; the first `count`.
    let mut order: Vec<u32> = (0..points.len() as u32).collect();
    let mut rng = SplitMix64::new(seed);
    for k in 0..count {
        let j = k + (rng.next_u64() % (points.len() - k) as u64) as usize;
        order.swap(k, j);
    }
    let picked = &order[..count];
    SurfaceSamples {
        points: picked.iter().map(|&i| points[i as usize]).collect(),
        normals: picked.iter().map(|&i| normal(i as usize)).collect(),
        triangles: None,
    }
}

/// Samples a raw scan: its surface when it has faces, else its points.
pub fn sample_scan(scan: &Mesh, count: usize, seed: u64) -> SurfaceSamples {
    if scan.triangles.is_empty() {
        let normals = scan.normals.clone().unwrap_or_default();
        resample_cloud(&scan.positions, &normals, count, seed)
    } else {
        sample_mesh(scan, count, seed)
    }
}

/// Meshes for the tests of every crate.
pub mod test_surfaces {
    use super::*;

    /// A square in z = 0 as two triangles, normal +z.
    pub fn square(size: f32, z: f32) -> Mesh {
        Mesh {
            positions: vec![
                Vec3::new(0.0, 0.0, z),
                Vec3::new(size, 0.0, z),
                Vec3::new(size, size, z),
                Vec3::new(0.0, size, z),
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            labels: Some(vec![0, 0, 1, 1]),
            ..Mesh::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::test_surfaces::square;
    use super::*;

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
        // Degenerate triangles are never chosen; no area, no points.
        let flat = Mesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::X * 2.0], vec![[0, 1, 2]]);
        assert!(sample_mesh(&flat, 10, 1).points.is_empty());
    }

    /// Fewer points than the cloud holds are distinct points of it, seeded;
    /// as many or more are the whole cloud in order (one point more than
    /// the cloud used to draw 200 with replacement, ~63 % of them distinct).
    #[test]
    fn cloud_resampling_is_seeded_and_draws_distinct_points_of_the_cloud() {
        let pts: Vec<Vec3> = (0..50).map(|i| Vec3::splat(i as f32)).collect();
        let a = resample_cloud(&pts, &[], 20, 1);
        assert_eq!(a.points.len(), 20);
        assert_eq!(a, resample_cloud(&pts, &[], 20, 1));
        assert_ne!(a, resample_cloud(&pts, &[], 20, 2));
        assert!(a.points.iter().all(|p| pts.contains(p)));
        let mut bits: Vec<u32> = a.points.iter().map(|p| p.x.to_bits()).collect();
        bits.sort_unstable();
        bits.dedup();
        assert_eq!(bits.len(), 20, "drawn with replacement");
        for count in [50, 51, 200] {
            let all = resample_cloud(&pts, &[], count, 9);
            assert_eq!(all.points, pts, "{count}");
            assert_eq!(all.normals.len(), 50);
        }
    }
}
