//! How well the learned parts follow the bones: the share of scan points
//! whose argmin part (the union's label) is the part of the nearest bone.
//! Bone of part n: the segment from its joint J_j to its far end e(j).
//! A random partition scores about 1/20; parts that follow the skeleton
//! score high. Evaluated with the unif-core reference evaluator.

use glam::Vec3;
use unif_core::UnifModel;
use unif_core::parts::{far_end, segment_distance};
use unif_data::ScanFrame;

/// Share in [0, 1] of up to `max_points` scan points (evenly strided) whose
/// label equals the nearest bone's part.
pub fn nearest_bone_agreement(model: &UnifModel, frame: &ScanFrame, max_points: usize) -> f32 {
    let Ok(posed) = model.pose(&frame.pose) else {
        return f32::NAN;
    };
    let Ok(skel) = model.skeleton.forward_kinematics(&frame.pose) else {
        return f32::NAN;
    };
    let bones: Vec<(Vec3, Vec3)> = model
        .parts
        .part_joint
        .iter()
        .map(|&j| (skel.joints[j], far_end(&model.skeleton, &skel, j)))
        .collect();
    let step = (frame.points.len() / max_points.max(1)).max(1);
    let (mut hit, mut total) = (0usize, 0usize);
    for p in frame.points.iter().step_by(step) {
        let nearest = bones
            .iter()
            .enumerate()
            .map(|(n, &(a, b))| (n, segment_distance(*p, a, b)))
            .fold(
                (0, f32::INFINITY),
                |best, c| if c.1 < best.1 { c } else { best },
            )
            .0;
        let (_, label) = posed.sdf(*p);
        hit += usize::from(label == nearest);
        total += 1;
    }
    hit as f32 / total.max(1) as f32
}
