//! Rotations: Rodrigues' formula (axis-angle → matrix) and its inverse.
//!
//! Axis-angles are `Vec3`s whose direction is the axis and whose length is the
//! angle in radians. Matrices act on column vectors (`R * v`).

use glam::{Mat3, Quat, Vec3};

/// Below this angle (radians) the first-order series is used.
const SMALL_ANGLE: f32 = 1e-6;

/// Skew-symmetric cross-product matrix: `skew(a) * v == a.cross(v)`.
pub fn skew(a: Vec3) -> Mat3 {
    Mat3::from_cols(
        Vec3::new(0.0, a.z, -a.y),
        Vec3::new(-a.z, 0.0, a.x),
        Vec3::new(a.y, -a.x, 0.0),
    )
}

/// Rodrigues' formula: the rotation matrix of axis-angle `aa` (radians).
pub fn rodrigues(aa: Vec3) -> Mat3 {
    let angle = aa.length();
    if angle < SMALL_ANGLE {
        // exp([a]x) = I + [a]x + O(|a|^2)
        Mat3::IDENTITY + skew(aa)
    } else {
        Mat3::from_axis_angle(aa / angle, angle)
    }
}

/// Inverse of [`rodrigues`]: the axis-angle of a rotation matrix, angle in [0, π].
///
/// Goes through a unit quaternion (Shepperd's method in glam) and
/// `angle = 2·atan2(|v|, w)`, which stays accurate near 0 and near π where
/// the `acos` of the trace loses all precision.
pub fn axis_angle_from_matrix(m: Mat3) -> Vec3 {
    let mut q = Quat::from_mat3(&m).normalize();
    if q.w < 0.0 {
        q = -q;
    }
    let v = Vec3::new(q.x, q.y, q.z);
    let s = v.length();
    if s < SMALL_ANGLE {
        // angle ≈ 2 s, axis = v / s → aa ≈ 2 v / w
        return v * (2.0 / q.w);
    }
    let angle = 2.0 * s.atan2(q.w);
    v * (angle / s)
}

/// The axis-angle of the same rotation as `aa` with its angle in [0, π]:
/// whole turns dropped, and past π the other way round the flipped axis.
/// `aa` itself, bit for bit, where |aa| ≤ π (f32's π, a hair above π). Whatever reads an axis-angle
/// as such (APS blends φ and scales it by the seam weights) needs this: a
/// pose and the same pose plus a turn are one rotation.
pub fn canonical_axis_angle(aa: Vec3) -> Vec3 {
    use std::f64::consts::{PI, TAU};
    let angle = aa.length();
    // In f32: f32's π (3.14159274) is above the real one, and a pose of
    // exactly it stays as written.
    if angle <= std::f32::consts::PI {
        return aa;
    }
    let axis = aa / angle;
    let a = (angle as f64).rem_euclid(TAU);
    if a <= PI {
        axis * a as f32
    } else {
        -axis * (TAU - a) as f32
    }
}

/// Rotation of `v` by the scaled axis-angle `s·aa`, and its derivative with
/// respect to the scale `s`: `d/ds Rot(s·aa) v = aa × (Rot(s·aa) v)`.
pub fn rotate_scaled(aa: Vec3, s: f32, v: Vec3) -> (Vec3, Vec3) {
    let rv = rodrigues(aa * s) * v;
    (rv, aa.cross(rv))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The canonical axis-angle is the same rotation with an angle in
    /// [0, π], and the identity up to π.
    #[test]
    fn canonical_axis_angles_are_the_same_rotation_within_pi() {
        let axis = Vec3::new(0.3, -0.5, 0.8).normalize();
        for angle in [0.0f32, 0.4, 3.0, std::f32::consts::PI] {
            assert_eq!(canonical_axis_angle(axis * angle), axis * angle);
        }
        // Exactly f32's π about an axis (above the real π) stays as written.
        let half_turn = Vec3::new(0.0, std::f32::consts::PI, 0.0);
        assert_eq!(canonical_axis_angle(half_turn), half_turn);
        for angle in [
            3.2f32,
            4.0,
            6.0,
            6.3,
            7.3,
            1.0 + 160.0 * std::f32::consts::PI,
            999.0,
        ] {
            let c = canonical_axis_angle(axis * angle);
            assert!(c.length() <= std::f32::consts::PI + 1e-6, "{angle}: {c}");
            let (a, b) = (rodrigues(axis * angle), rodrigues(c));
            // f32's angle at 1000 rad is good to ~6e-5.
            let tol = 1e-5 + angle * 1e-7;
            assert!(a.abs_diff_eq(b, tol), "{angle}: {a} vs {b}");
        }
        let c = canonical_axis_angle(axis * (1.0 + std::f32::consts::TAU));
        assert!(c.abs_diff_eq(axis, 1e-6), "{c}");
    }
    use rand::{RngExt, SeedableRng, rngs::StdRng};

    fn random_unit(rng: &mut StdRng) -> Vec3 {
        loop {
            let v = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            if v.length() > 0.1 && v.length() < 1.0 {
                return v.normalize();
            }
        }
    }

    #[test]
    fn skew_is_cross_product() {
        let a = Vec3::new(0.3, -1.2, 2.0);
        let v = Vec3::new(-0.7, 0.4, 1.1);
        assert!((skew(a) * v - a.cross(v)).length() < 1e-6);
    }

    #[test]
    fn rodrigues_is_orthonormal_and_matches_quaternion() {
        let mut rng = StdRng::seed_from_u64(1);
        for _ in 0..200 {
            let aa = random_unit(&mut rng) * rng.random_range(0.0..3.1);
            let r = rodrigues(aa);
            let rtr = r.transpose() * r;
            assert!(rtr.abs_diff_eq(Mat3::IDENTITY, 1e-5));
            assert!((r.determinant() - 1.0).abs() < 1e-5);
            // The axis is fixed by the rotation.
            assert!((r * aa - aa).length() < 1e-5);
        }
    }

    #[test]
    fn axis_angle_round_trip_including_near_zero_and_pi() {
        let mut rng = StdRng::seed_from_u64(2);
        use std::f32::consts::PI;
        let angles = [
            0.0,
            1e-7,
            1e-4,
            0.5,
            1.0,
            2.0,
            3.0,
            PI - 1e-2,
            PI - 1e-3,
            PI - 1e-5,
            PI,
        ];
        for &angle in &angles {
            for _ in 0..50 {
                let aa = random_unit(&mut rng) * angle;
                let back = axis_angle_from_matrix(rodrigues(aa));
                // Compare rotations (axis-angle at exactly π is ambiguous in sign).
                let err = (rodrigues(back) - rodrigues(aa))
                    .to_cols_array()
                    .iter()
                    .fold(0.0f32, |m, x| m.max(x.abs()));
                assert!(err < 2e-5, "angle {angle}: matrix error {err}");
                if angle < 3.1 {
                    assert!(
                        (back - aa).length() < 1e-4,
                        "angle {angle}: {aa:?} -> {back:?}"
                    );
                }
                assert!(back.length() <= std::f32::consts::PI + 1e-5);
            }
        }
    }

    #[test]
    fn rotate_scaled_derivative_matches_finite_difference() {
        let mut rng = StdRng::seed_from_u64(3);
        for _ in 0..50 {
            let aa = random_unit(&mut rng) * rng.random_range(0.1..2.5);
            let v = random_unit(&mut rng);
            let s = rng.random_range(0.0..1.0);
            let h = 1e-3;
            let (_, d) = rotate_scaled(aa, s, v);
            let fd = (rotate_scaled(aa, s + h, v).0 - rotate_scaled(aa, s - h, v).0) / (2.0 * h);
            assert!((d - fd).length() < 1e-3, "{d:?} vs {fd:?}");
        }
    }
}
