//! Nearest-bone part assignment of surface points, for the NASA-like
//! baseline's reconstruction term (`loss.recon_parts = "nearest_bone"`):
//! each surface point supervises only the part whose bone is closest.
//!
//! A part's bone is the set of segments from its joint to each child joint
//! (to the far end for a leaf); segments of joints without a part belong to
//! the nearest ancestor that has one. World frame, metres.

use glam::Vec3;
pub use unif_core::parts::part_segments;
use unif_core::parts::segment_distance;

/// The part of the bone segment nearest to `p` and its distance (metres),
/// which is also the distance from `p` to that part's whole bone; `None`
/// without segments.
pub fn nearest_bone(segments: &[(Vec3, Vec3, usize)], p: Vec3) -> Option<(usize, f32)> {
    segments
        .iter()
        .map(|&(a, b, part)| (part, segment_distance(p, a, b)))
        .min_by(|x, y| x.1.total_cmp(&y.1))
}

/// The part of the nearest bone segment of each point.
pub fn nearest_bone_parts(segments: &[(Vec3, Vec3, usize)], points: &[Vec3]) -> Vec<usize> {
    points
        .iter()
        .map(|&p| nearest_bone(segments, p).map(|x| x.0).unwrap_or(0))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use unif_core::{PartTable, Pose, Skeleton};

    #[test]
    fn points_on_a_bone_belong_to_its_part() {
        let s = Skeleton::smpl_mean();
        let t = PartTable::smpl(&s).unwrap();
        let pose = Pose::rest(24);
        let segs = part_segments(&s, &t, &pose).unwrap();
        // Every part owns at least one segment.
        for n in 0..t.part_count() {
            assert!(segs.iter().any(|x| x.2 == n), "part {n} has no bone");
        }
        let posed = s.forward_kinematics(&pose).unwrap();
        // Midpoint of the left elbow → left wrist bone: the left elbow's part.
        let elbow = 18;
        let mid = 0.5 * (posed.joints[elbow] + posed.joints[20]);
        let parts = nearest_bone_parts(&segs, &[mid, posed.joints[15] + Vec3::Y * 0.05]);
        assert_eq!(Some(parts[0]), t.joint_part[elbow]);
        // Above the head joint: the head's part.
        assert_eq!(Some(parts[1]), t.joint_part[15]);
    }

    #[test]
    fn nearest_bone_reconstruction_is_a_config_option() {
        use crate::config::TrainConfig;
        use crate::losses::ReconParts;
        use crate::trainer::{TrainData, Trainer};
        let base = "[data]\nkind = \"synthetic_demo\"\n";
        let c: TrainConfig = toml::from_str(base).unwrap();
        assert_eq!(c.loss.recon_parts, ReconParts::Union);
        let mut c: TrainConfig =
            toml::from_str(&format!("{base}[loss]\nrecon_parts = \"nearest_bone\"\n")).unwrap();
        assert_eq!(c.loss.recon_parts, ReconParts::NearestBone);
        assert!(
            toml::from_str::<TrainConfig>(&format!("{base}[loss]\nrecon_parts = \"bone\"\n"))
                .is_err()
        );

        // At initialisation (1 cm spheres on the bones) every surface point
        // is outside every part, and the soft union lies below the minimum:
        // supervising only the owning part gives the larger |f|.
        let s = Skeleton::smpl_mean();
        let t = PartTable::smpl(&s).unwrap();
        let frames = crate::toy::capsule_frames(&s, 2, 2000, 1);
        let data = TrainData::new(s, t, frames).unwrap();
        c.sampling.surface_points = 200;
        c.sampling.near_points = 100;
        c.sampling.uniform_points = 50;
        c.model.width = 16;
        let device = burn::tensor::Device::flex().autodiff();
        let value = |cfg: &TrainConfig| {
            let tr = Trainer::new(cfg.clone(), data.clone(), device.clone());
            let terms = tr.evaluate_losses(0, &[0, 1]);
            terms
                .recon_sdf
                .into_data()
                .convert::<f32>()
                .try_to_vec::<f32>()
                .unwrap()[0]
        };
        let nearest = value(&c);
        c.loss.recon_parts = ReconParts::Union;
        let union = value(&c);
        assert!(nearest.is_finite() && union.is_finite());
        assert!(nearest > union, "nearest bone {nearest} vs union {union}");
    }
}
