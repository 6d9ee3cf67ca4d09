//! Distances to triangles for the metrics (sampling on meshes and scans is
//! `unif_mesh::sample`). World frame, metres.

use glam::{DVec3, Vec3};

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
mod tests {
    use super::*;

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
}
