//! Signed distance primitives and smooth unions (metres; negative inside).

use glam::Vec3;

/// Polynomial smooth minimum with blend radius `k` (metres).
pub fn smin(a: f32, b: f32, k: f32) -> f32 {
    if k <= 0.0 || !a.is_finite() || !b.is_finite() {
        return a.min(b);
    }
    let h = (0.5 + 0.5 * (b - a) / k).clamp(0.0, 1.0);
    b + (a - b) * h - k * h * (1.0 - h)
}

/// A capsule whose radius tapers linearly from `ra` at `a` to `rb` at `b`.
#[derive(Debug, Clone, Copy)]
pub struct Capsule {
    /// One end, metres.
    pub a: Vec3,
    /// The other end, metres.
    pub b: Vec3,
    /// Radius at `a`, metres.
    pub ra: f32,
    /// Radius at `b`, metres.
    pub rb: f32,
}

impl Capsule {
    /// Signed distance from `p`, metres: exact sign, and the exact distance
    /// where `ra = rb`; tapered, the radius is interpolated at the nearest
    /// axis point, which overstates the distance's slope by up to
    /// √(1 + ((rb − ra)/|b − a|)²) (a fraction of a percent for the limbs).
    pub fn sdf(&self, p: Vec3) -> f32 {
        let ab = self.b - self.a;
        let t = ((p - self.a).dot(ab) / ab.length_squared().max(1e-12)).clamp(0.0, 1.0);
        (p - (self.a + ab * t)).length() - (self.ra + (self.rb - self.ra) * t)
    }
}

/// An axis-aligned ellipsoid (approximate distance, exact sign).
#[derive(Debug, Clone, Copy)]
pub struct Ellipsoid {
    /// Centre, metres.
    pub centre: Vec3,
    /// Semi-axes along x, y, z, metres.
    pub radii: Vec3,
}

impl Ellipsoid {
    /// Approximate signed distance from `p`, metres (exact sign).
    pub fn sdf(&self, p: Vec3) -> f32 {
        let q = (p - self.centre) / self.radii;
        let k0 = q.length();
        let k1 = (q / self.radii).length();
        if k1 < 1e-9 {
            return -self.radii.min_element();
        }
        k0 * (k0 - 1.0) / k1
    }
}

/// A primitive of the body.
#[derive(Debug, Clone, Copy)]
pub enum Shape {
    /// A tapered capsule.
    Capsule(Capsule),
    /// An ellipsoid.
    Ellipsoid(Ellipsoid),
}

impl Shape {
    /// Signed distance of the primitive at `p`, metres.
    pub fn sdf(&self, p: Vec3) -> f32 {
        match self {
            Shape::Capsule(c) => c.sdf(p),
            Shape::Ellipsoid(e) => e.sdf(p),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_have_the_right_sign_and_distance() {
        let c = Capsule {
            a: Vec3::ZERO,
            b: Vec3::Y,
            ra: 0.1,
            rb: 0.1,
        };
        assert!((c.sdf(Vec3::new(0.3, 0.5, 0.0)) - 0.2).abs() < 1e-6);
        assert!((c.sdf(Vec3::new(0.0, 1.5, 0.0)) - 0.4).abs() < 1e-6);
        assert!(c.sdf(Vec3::new(0.0, 0.5, 0.0)) < 0.0);
        let e = Ellipsoid {
            centre: Vec3::ZERO,
            radii: Vec3::new(0.2, 0.1, 0.3),
        };
        assert!(e.sdf(Vec3::new(0.2, 0.0, 0.0)).abs() < 1e-6);
        assert!(e.sdf(Vec3::new(0.0, 0.0, 0.3)).abs() < 1e-6);
        assert!(e.sdf(Vec3::ZERO) < 0.0 && e.sdf(Vec3::new(0.0, 0.5, 0.0)) > 0.0);
        // smin is below both and equals min far from the blend.
        assert!(smin(0.1, 0.1, 0.05) < 0.1);
        assert_eq!(smin(0.0, 1.0, 0.05), 0.0);
    }
}
