//! Instant feedback while the mesher works: the last extracted mesh moved
//! rigidly with each vertex's part (its label), from the part frames of
//! the pose it was meshed in to those of the pose being edited. Exact for
//! rigid parts, approximate at seams; replaced when the new mesh arrives.

use glam::Vec3;
use unif_core::parts::part_frames;
use unif_core::{PartFrame, Pose, UnifModel};

/// World-from-part frames of `model`'s parts in `pose` (None for a pose
/// that does not fit the skeleton).
pub fn frames_for(model: &UnifModel, pose: &Pose) -> Option<Vec<PartFrame>> {
    let posed = model.skeleton.forward_kinematics(pose).ok()?;
    Some(part_frames(&model.skeleton, &model.parts, &posed))
}

/// The positions to draw for `pose` from a mesh made in `meshed_pose`
/// (whose part frames are `meshed_frames`): the mesh itself when the poses
/// agree, else the mesh carried rigidly (the bool says which).
pub fn display_positions(
    model: &UnifModel,
    positions: &[Vec3],
    labels: &[u32],
    meshed_pose: &Pose,
    meshed_frames: &[PartFrame],
    pose: &Pose,
) -> Option<(Vec<Vec3>, bool)> {
    if meshed_pose == pose {
        return Some((positions.to_vec(), false));
    }
    let to = frames_for(model, pose)?;
    Some((carry_rigidly(positions, labels, meshed_frames, &to), true))
}

/// `positions` (world, metres) labelled with parts, carried from frames
/// `from` to frames `to`: `to[l] · from[l]⁻¹ · p`.
pub fn carry_rigidly(
    positions: &[Vec3],
    labels: &[u32],
    from: &[PartFrame],
    to: &[PartFrame],
) -> Vec<Vec3> {
    positions
        .iter()
        .zip(labels)
        .map(|(&p, &l)| {
            let l = l as usize;
            match (from.get(l), to.get(l)) {
                (Some(a), Some(b)) => b.point_to_world(a.point_to_local(p)),
                _ => p,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_rotated_parts_move_and_rigidly() {
        let model = crate::model_source::initialised_model();
        let rest = Pose::rest(24);
        let mut bent = rest.clone();
        let elbow = model.skeleton.joint_index("left_elbow").unwrap();
        bent.local_axis_angles[elbow] = Vec3::new(0.0, 1.2, 0.0);
        let from = frames_for(&model, &rest).unwrap();
        let to = frames_for(&model, &bent).unwrap();
        // Two points on every part.
        let labels: Vec<u32> = (0..model.part_count() as u32)
            .flat_map(|l| [l, l])
            .collect();
        let positions: Vec<Vec3> = labels
            .iter()
            .enumerate()
            .map(|(i, &l)| from[l as usize].translation + Vec3::splat(0.01 * (i % 2) as f32))
            .collect();
        let moved = carry_rigidly(&positions, &labels, &from, &to);
        let mut moved_parts = 0;
        for l in 0..model.part_count() {
            let (a, b) = (2 * l, 2 * l + 1);
            let d0 = positions[a].distance(positions[b]);
            let d1 = moved[a].distance(moved[b]);
            assert!((d0 - d1).abs() < 1e-5, "part {l} deformed");
            if positions[b].distance(moved[b]) > 1e-4 {
                moved_parts += 1;
            }
        }
        // The elbow moves the forearm and the hand (and nothing else).
        assert_eq!(moved_parts, 2);
    }

    #[test]
    fn display_positions_carry_only_when_the_pose_differs() {
        let model = crate::model_source::initialised_model();
        let rest = Pose::rest(24);
        let mut bent = rest.clone();
        bent.local_axis_angles[model.skeleton.joint_index("right_knee").unwrap()] =
            Vec3::new(0.9, 0.0, 0.0);
        let frames = frames_for(&model, &rest).unwrap();
        let labels: Vec<u32> = (0..model.part_count() as u32).collect();
        let positions: Vec<Vec3> = frames
            .iter()
            .map(|f| f.translation + Vec3::X * 0.01)
            .collect();
        let same = display_positions(&model, &positions, &labels, &rest, &frames, &rest).unwrap();
        assert_eq!(same, (positions.clone(), false));
        let (moved, carried) =
            display_positions(&model, &positions, &labels, &rest, &frames, &bent).unwrap();
        assert!(carried);
        let to = frames_for(&model, &bent).unwrap();
        assert_eq!(moved, carry_rigidly(&positions, &labels, &frames, &to));
        assert_ne!(moved, positions);
    }
}
