//! The pose condition c_n ∈ R^(12·parts) of Eq. 13 (240-d on SMPL).
//!
//! For each kept joint k in part order: `vec(R_nᵀ G_k)` (9 values, row-major),
//! then for each kept joint: `R_nᵀ (J_k − t_n)` (3 values). First all
//! rotations (180), then all positions (60).

use glam::Mat3;

use crate::parts::{PartFrame, PartTable};
use crate::skeleton::PosedSkeleton;

/// Length of the pose condition for `parts` parts.
pub fn condition_len(parts: usize) -> usize {
    12 * parts
}

/// c_n for every part, `[part][12·parts]`.
pub fn pose_conditions(
    table: &PartTable,
    posed: &PosedSkeleton,
    frames: &[PartFrame],
) -> Vec<Vec<f32>> {
    let parts = table.part_count();
    frames
        .iter()
        .map(|f| {
            let rt: Mat3 = f.rotation.transpose();
            let mut c = Vec::with_capacity(condition_len(parts));
            for &k in &table.part_joint {
                let m = rt * posed.global_rotations[k];
                // row-major: row r = (m.x_axis[r], m.y_axis[r], m.z_axis[r])
                for r in 0..3 {
                    c.push(m.x_axis[r]);
                    c.push(m.y_axis[r]);
                    c.push(m.z_axis[r]);
                }
            }
            for &k in &table.part_joint {
                let p = rt * (posed.joints[k] - f.translation);
                c.extend_from_slice(&p.to_array());
            }
            c
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parts::part_frames;
    use crate::rotation::rodrigues;
    use crate::skeleton::tests::random_pose;
    use crate::skeleton::{Pose, Skeleton};
    use glam::Vec3;
    use rand::{SeedableRng, rngs::StdRng};

    #[test]
    fn condition_is_240_and_invariant_to_global_motion() {
        let s = Skeleton::smpl_mean();
        let t = PartTable::smpl(&s).unwrap();
        let mut rng = StdRng::seed_from_u64(51);
        let pose = random_pose(&mut rng, 24, 0.8);
        let posed = s.forward_kinematics(&pose).unwrap();
        let c = pose_conditions(&t, &posed, &part_frames(&s, &t, &posed));
        assert_eq!(c.len(), 20);
        assert!(c.iter().all(|v| v.len() == 240));
        // Own rotation block is the identity.
        let own = &c[3][3 * 9..4 * 9];
        assert!((own[0] - 1.0).abs() < 1e-6 && (own[4] - 1.0).abs() < 1e-6 && own[1].abs() < 1e-6);
        // A global rotation and translation of the whole body change nothing.
        let mut moved = pose.clone();
        let extra = rodrigues(Vec3::new(0.0, 1.3, 0.4));
        let g0 = extra * rodrigues(pose.local_axis_angles[0]);
        moved.local_axis_angles[0] = crate::rotation::axis_angle_from_matrix(g0);
        moved.root_translation += Vec3::new(2.0, -1.0, 0.5);
        let posed2 = s.forward_kinematics(&moved).unwrap();
        let c2 = pose_conditions(&t, &posed2, &part_frames(&s, &t, &posed2));
        for (a, b) in c.iter().zip(&c2) {
            for (x, y) in a.iter().zip(b) {
                assert!((x - y).abs() < 1e-4);
            }
        }
        // Rest and posed conditions differ.
        let rest = s.forward_kinematics(&Pose::rest(24)).unwrap();
        let c0 = pose_conditions(&t, &rest, &part_frames(&s, &t, &rest));
        assert!(c0[5].iter().zip(&c[5]).any(|(a, b)| (a - b).abs() > 1e-2));
    }
}
