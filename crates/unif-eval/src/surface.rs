//! Distances to triangles for the metrics (sampling on meshes and scans is
//! `unif_mesh::sample`). World frame, metres.

use glam::{DVec3, Vec3};

/// Distance (metres) from `p` to the closest point of triangle `abc`
/// (Ericson, *Real-Time Collision Detection*, §5.1.5), in f64. A
/// degenerate triangle (collinear corners, two or three of them equal) is
/// the segments between its corners, whose distance is used instead (the
/// region tests divide by zero on it: two equal corners gave NaN).
pub fn point_triangle_distance(p: Vec3, [a, b, c]: [Vec3; 3]) -> f32 {
    let (p, a, b, c) = (p.as_dvec3(), a.as_dvec3(), b.as_dvec3(), c.as_dvec3());
    let (ab, ac) = (b - a, c - a);
    let scale = ab.length_squared().max(ac.length_squared());
    if ab.cross(ac).length_squared() <= 1e-24 * scale * scale {
        let segment = |s: DVec3, e: DVec3| {
            let d = e - s;
            let t = if d.length_squared() > 0.0 {
                ((p - s).dot(d) / d.length_squared()).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (s + d * t).distance(p)
        };
        return segment(a, b).min(segment(b, c)).min(segment(a, c)) as f32;
    }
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
        // Degenerate triangles are their segments: collinear corners, and
        // two equal corners in every order (the first order gave NaN).
        let line = [Vec3::ZERO, Vec3::X, Vec3::X * 2.0];
        assert!((point_triangle_distance(Vec3::new(3.0, 0.0, 0.0), line) - 1.0).abs() < 1e-6);
        assert!((point_triangle_distance(Vec3::new(1.5, 0.3, 0.0), line) - 0.3).abs() < 1e-6);
        let (a, c, q) = (Vec3::ZERO, Vec3::X, Vec3::new(0.5, 0.1, 0.0));
        for t in [[a, a, c], [a, c, c], [a, c, a], [c, a, a], [a, a, a]] {
            let want = if t == [a, a, a] { q.length() } else { 0.1 };
            let d = point_triangle_distance(q, t);
            assert!((d - want).abs() < 1e-6, "{t:?}: {d}");
        }
    }
}
