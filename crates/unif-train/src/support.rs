//! Part support (`loss.support`): how far from its own bone each part may
//! put inside, and the mask of free training points beyond that.
//!
//! The union supervises a part only where it is the smallest: a region of
//! part n's local space that in every training pose lies inside another
//! part (the upper arm's space above the shoulder, inside the head or the
//! torso while the arms hang) may keep f_n < 0 at no cost, and in a new pose
//! (arms overhead) that region moves into the open as a sheet of surface
//! where the person is not. Part n's support radius R_n is the largest
//! distance from its bone of the scan points whose nearest bone is n, over
//! all training frames, plus a margin; the support term asks f_n ≥ 0 at the
//! near and uniform samples farther than R_n from part n's posed bone, so
//! a part cannot hide inside where its bone does not reach. World frame,
//! metres.

use glam::Vec3;
use unif_core::parts::{part_segments, segment_distance};
use unif_core::skeleton::SkeletonError;
use unif_core::{PartTable, Pose, Skeleton};
use unif_data::ScanFrame;

use crate::assignment::nearest_bone;

/// Every part's support radius.
#[derive(Debug, Clone, PartialEq)]
pub struct PartSupport {
    /// R_n per part, metres (margin included).
    pub radius_m: Vec<f32>,
}

/// Distance from `p` to a bone given as its segments, metres (∞ without).
fn bone_distance(bone: &[(Vec3, Vec3)], p: Vec3) -> f32 {
    bone.iter()
        .map(|&(a, b)| segment_distance(p, a, b))
        .fold(f32::INFINITY, f32::min)
}

impl PartSupport {
    /// R_n from the training scans: the largest distance of a point owned
    /// by part n (nearest bone) from that bone, plus `margin_m`. A part that
    /// owns no point gets the margin alone.
    pub fn from_frames(
        skeleton: &Skeleton,
        table: &PartTable,
        frames: &[ScanFrame],
        margin_m: f32,
    ) -> Result<Self, SkeletonError> {
        let parts = table.part_count();
        let mut reach = vec![0.0f32; parts];
        for f in frames {
            let segs = part_segments(skeleton, table, &f.pose)?;
            for &p in &f.points {
                if let Some((n, d)) = nearest_bone(&segs, p) {
                    reach[n] = reach[n].max(d);
                }
            }
        }
        Ok(Self {
            radius_m: reach.into_iter().map(|r| r + margin_m).collect(),
        })
    }

    /// `[P, points]` row-major: 1.0 where the point is farther than R_n
    /// from part n's bone in `pose`.
    pub fn mask(
        &self,
        skeleton: &Skeleton,
        table: &PartTable,
        pose: &Pose,
        points: &[Vec3],
    ) -> Result<Vec<f32>, SkeletonError> {
        use rayon::prelude::*;
        let parts = self.radius_m.len();
        let mut bones = vec![Vec::new(); parts];
        for (a, b, n) in part_segments(skeleton, table, pose)? {
            bones[n].push((a, b));
        }
        let mut out = vec![0.0f32; parts * points.len()];
        out.par_chunks_mut(points.len().max(1))
            .zip(&bones)
            .zip(&self.radius_m)
            .for_each(|((row, bone), &r)| {
                for (m, &p) in row.iter_mut().zip(points) {
                    if bone_distance(bone, p) > r {
                        *m = 1.0;
                    }
                }
            });
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assignment::nearest_bone_parts;
    use crate::config::TrainConfig;
    use crate::trainer::{TrainData, Trainer};

    /// Parts initialised as 0.3 m spheres are inside far beyond their
    /// bones; training with the support term takes most of that back, and
    /// more than the same training with the term weighted ~0 (reported, not
    /// trained on).
    #[test]
    fn the_support_term_pulls_inflated_parts_back_towards_their_bones() {
        let s = Skeleton::smpl_mean();
        let t = PartTable::smpl(&s).unwrap();
        let frames = crate::toy::capsule_frames(&s, 2, 2000, 3);
        let data = TrainData::new(s, t, frames).unwrap();
        let k = crate::losses::TERM_NAMES
            .iter()
            .position(|&n| n == "support")
            .unwrap();
        let run = |weight: f32| {
            let mut c: TrainConfig = toml::from_str("[data]\nkind = \"synthetic_demo\"\n").unwrap();
            c.sampling.surface_points = 200;
            c.sampling.near_points = 200;
            c.sampling.uniform_points = 200;
            c.model.width = 16;
            c.model.init_radius = 0.3;
            c.schedule.lr = 3e-3;
            c.loss.support = weight;
            let device = burn::tensor::Device::flex().autodiff();
            let mut tr = Trainer::new(c, data.clone(), device);
            let first = tr.train_step(0, &[0, 1]).unwrap()[k];
            let mut last = first;
            for e in 1..25 {
                last = tr.train_step(e, &[0, 1]).unwrap()[k];
            }
            (first, last)
        };
        let (on_first, on_last) = run(1.0);
        let (off_first, off_last) = run(1e-9);
        eprintln!(
            "support term over 25 steps: with it {on_first:.4} → {on_last:.4}, without {off_first:.4} → {off_last:.4}"
        );
        assert!(
            on_first > 0.01 && off_first > 0.01,
            "{on_first} {off_first}"
        );
        assert!(
            on_last < 0.3 * on_first && on_last < 0.5 * off_last,
            "support term: with it {on_first} → {on_last}, without {off_first} → {off_last}"
        );
    }

    #[test]
    fn radii_cover_the_owned_points_and_the_mask_lies_beyond_them() {
        let s = Skeleton::smpl_mean();
        let t = PartTable::smpl(&s).unwrap();
        let frames = crate::toy::capsule_frames(&s, 2, 3000, 5);
        let support = PartSupport::from_frames(&s, &t, &frames, 0.05).unwrap();
        assert_eq!(support.radius_m.len(), t.part_count());
        // Capsules of a few cm around the bones: every radius is the margin
        // plus a few cm, never less than the margin.
        for (n, r) in support.radius_m.iter().enumerate() {
            assert!((0.05..0.35).contains(r), "part {n}: {r} m");
        }
        // No scan point is masked for the part whose bone is nearest to it.
        let f = &frames[0];
        let segs = part_segments(&s, &t, &f.pose).unwrap();
        let owner = nearest_bone_parts(&segs, &f.points);
        let mask = support.mask(&s, &t, &f.pose, &f.points).unwrap();
        let rows = f.points.len();
        for (i, &n) in owner.iter().enumerate() {
            assert_eq!(mask[n * rows + i], 0.0, "point {i} of part {n}");
        }
        // A point 1 m above the head is beyond every part's support; the
        // head joint itself is within the head's.
        let posed = s.forward_kinematics(&f.pose).unwrap();
        let head = posed.joints[15];
        let m = support
            .mask(&s, &t, &f.pose, &[head + Vec3::Y, head])
            .unwrap();
        let head_part = t.joint_part[15].unwrap();
        for n in 0..t.part_count() {
            assert_eq!(m[n * 2], 1.0, "part {n} reaches 1 m above the head");
        }
        assert_eq!(m[head_part * 2 + 1], 0.0);
    }
}
