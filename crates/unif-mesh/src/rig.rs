//! A rigged avatar: one rest-pose mesh bound to the model's skeleton by
//! linear-blend-skinning (LBS) weights that come from the model itself.
//!
//! **The weight rule.** At a rest-pose vertex `v` with part values `f_n(v)`
//! (metres), part n's weight is the soft-min weight of the union,
//! `s_n = exp(−k (f_n − min_m f_m)) / Σ_m exp(−k (f_m − min_m f_m))`, with a
//! skinning sharpness `k` (per metre; the model's own union `k` gives its
//! seams, a smaller `k` blends over a wider band). Each part's weight goes to
//! the joint that owns the part ([`PartTable::part_joint`]); the four largest
//! are kept (ties to the lower part index) and renormalised to sum to 1.
//! Joints without a part (SMPL's feet and hands) get no weight, as in the
//! model, where their rotations move no surface.
//!
//! **Skinning.** Joint j's skinning matrix is `[G_j | J_j − G_j·rest_j]`
//! (world from rest world), so `v ↦ Σ_j w_j (G_j (v − rest_j) + J_j)`; in
//! glTF terms the joint nodes carry `translation = rest_j − rest_parent` and
//! the inverse bind matrices are `translate(−rest_j)`.
//!
//! What skinning loses: the pose-dependent shape UNIF learns (clothing
//! folds, the pose condition z, APS's seam blending) — see `docs/rig.md`.
//!
//! Units: metres, world frame (y up) unless [`Rig::shifted`] moved the origin.

use glam::{Mat3, Mat4, Vec3};
use unif_core::{PartTable, Pose, Skeleton};

use crate::MeshError;
use crate::field::{FieldValues, SKIPPED};
use crate::mesh::Mesh;

/// The default skinning sharpness k, per metre (see the module docs and
/// `docs/rig.md` for the measurement behind it).
pub const DEFAULT_SHARPNESS_PER_M: f32 = 50.0;

/// Most joints that move one vertex (glTF's `JOINTS_0`/`WEIGHTS_0`).
pub const MAX_INFLUENCES: usize = 4;

/// A mesh bound to a skeleton (the same frame for both).
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// The mesh in the rest pose.
    pub mesh: Mesh,
    /// The skeleton whose rest joints the mesh is bound to.
    pub skeleton: Skeleton,
    /// Per vertex: up to four joint indices (unused slots: 0 with weight 0).
    pub joints: Vec<[u16; MAX_INFLUENCES]>,
    /// Per vertex: their weights, non-increasing, summing to 1.
    pub weights: Vec<[f32; MAX_INFLUENCES]>,
}

/// One vertex's joints and weights from its part values by the module's
/// rule; `part_values[n]` is f_n (metres, [`SKIPPED`] for a part not
/// evaluated), `part_joint[n]` the joint of part n.
pub fn vertex_skin(
    part_values: &[f32],
    part_joint: &[usize],
    sharpness_per_m: f32,
) -> ([u16; MAX_INFLUENCES], [f32; MAX_INFLUENCES]) {
    let min = part_values.iter().copied().fold(f32::INFINITY, f32::min);
    let mut s: Vec<(usize, f32)> = part_values
        .iter()
        .enumerate()
        .filter(|&(_, &f)| f < SKIPPED)
        .map(|(n, &f)| (n, (-sharpness_per_m * (f - min)).exp()))
        .collect();
    // Largest first; equal weights keep the lower part first (stable sort).
    s.sort_by(|a, b| b.1.total_cmp(&a.1));
    s.truncate(MAX_INFLUENCES);
    let total: f32 = s.iter().map(|&(_, w)| w).sum();
    let mut joints = [0u16; MAX_INFLUENCES];
    let mut weights = [0f32; MAX_INFLUENCES];
    for (slot, &(n, w)) in s.iter().enumerate() {
        joints[slot] = part_joint[n] as u16;
        weights[slot] = w / total;
    }
    (joints, weights)
}

impl Rig {
    /// Binds `mesh` (rest pose of `skeleton`) with weights from `values`, the
    /// field's part values at the mesh's vertices (every part evaluated).
    pub fn new(
        mesh: Mesh,
        skeleton: Skeleton,
        parts: &PartTable,
        values: &FieldValues,
        sharpness_per_m: f32,
    ) -> Result<Self, MeshError> {
        let n_parts = parts.part_count();
        if values.parts.len() != mesh.vertex_count() * n_parts {
            return Err(MeshError::Config(format!(
                "skin weights: {} part values for {} vertices × {n_parts} parts",
                values.parts.len(),
                mesh.vertex_count()
            )));
        }
        if !(sharpness_per_m.is_finite() && sharpness_per_m > 0.0) {
            return Err(MeshError::Config(format!(
                "skinning sharpness must be a finite number > 0 per metre, got {sharpness_per_m}"
            )));
        }
        if skeleton.len() > u16::MAX as usize {
            return Err(MeshError::Config(format!(
                "{} joints do not fit glTF's 16-bit joint indices",
                skeleton.len()
            )));
        }
        if let Some(k) = values.parts.iter().position(|f| !f.is_finite()) {
            return Err(MeshError::Config(format!(
                "skin weights: part {} is {} at vertex {} (a model whose weights overflow f32, \
                 or a degenerate skeleton)",
                k % n_parts,
                values.parts[k],
                k / n_parts
            )));
        }
        let (joints, weights): (Vec<_>, Vec<[f32; MAX_INFLUENCES]>) = values
            .parts
            .chunks(n_parts)
            .map(|v| vertex_skin(v, &parts.part_joint, sharpness_per_m))
            .unzip();
        // A vertex whose part values are all skipped has no weights that sum
        // to 1 (glTF requires it).
        if let Some(i) = weights.iter().position(|w| {
            let sum: f32 = w.iter().sum();
            (sum - 1.0).abs() > 1e-3
        }) {
            return Err(MeshError::Config(format!(
                "skin weights: vertex {i} has no evaluated part to weight its joints by"
            )));
        }
        Ok(Self {
            mesh,
            skeleton,
            joints,
            weights,
        })
    }

    /// The same rig with its origin moved: every vertex and rest joint is
    /// translated by `offset` (metres). Poses are unchanged (their root
    /// translation is relative to the rest root). An error where f32
    /// rounding of the moved joints takes the skeleton past
    /// `Skeleton::new`'s limits (a bone at the 1 mm minimum, joints near
    /// ±10 km).
    pub fn shifted(mut self, offset: Vec3) -> Result<Self, MeshError> {
        self.mesh.translate(offset);
        let rest: Vec<Vec3> = self
            .skeleton
            .rest_joints()
            .iter()
            .map(|&j| j + offset)
            .collect();
        self.skeleton = Skeleton::new(
            self.skeleton.names().to_vec(),
            self.skeleton.parents().to_vec(),
            rest,
        )
        .map_err(|e| {
            MeshError::RigSkeleton(format!(
                "the rig's skeleton moved by {offset} m (its origin) is no longer valid: {e}"
            ))
        })?;
        Ok(self)
    }

    /// The mesh's vertices in `pose` by LBS (metres, the rig's frame).
    pub fn skin(&self, pose: &Pose) -> Result<Vec<Vec3>, MeshError> {
        let m = skinning_matrices(&self.skeleton, pose)?;
        Ok(self
            .mesh
            .positions
            .iter()
            .zip(self.joints.iter().zip(&self.weights))
            .map(|(&v, (j, w))| {
                (0..MAX_INFLUENCES)
                    .filter(|&i| w[i] > 0.0)
                    .map(|i| w[i] * m[j[i] as usize].transform_point3(v))
                    .sum()
            })
            .collect())
    }
}

/// Joint j's LBS matrix in `pose`: `[G_j | J_j − G_j·rest_j]` (posed world
/// from rest world).
pub fn skinning_matrices(skeleton: &Skeleton, pose: &Pose) -> Result<Vec<Mat4>, MeshError> {
    let posed = skeleton
        .forward_kinematics(pose)
        .map_err(|e| MeshError::Pose(e.into()))?;
    Ok(posed
        .global_rotations
        .iter()
        .zip(&posed.joints)
        .zip(skeleton.rest_joints())
        .map(|((&g, &j), &r)| affine(g, j - g * r))
        .collect())
}

fn affine(r: Mat3, t: Vec3) -> Mat4 {
    Mat4::from_cols(
        r.x_axis.extend(0.0),
        r.y_axis.extend(0.0),
        r.z_axis.extend(0.0),
        t.extend(1.0),
    )
}

/// The offset that puts the origin on the floor under the pelvis: x and z of
/// `pelvis` go to 0 and `floor_y` (the lowest point of the surface) to y = 0.
pub fn floor_offset(pelvis: Vec3, floor_y: f32) -> Vec3 {
    Vec3::new(-pelvis.x, -floor_y, -pelvis.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_follow_the_soft_min_and_sum_to_one() {
        // Part 2 is nearest; parts 0 and 3 are 5 mm and 1 cm further.
        let f = [0.005, 0.2, 0.0, 0.01, 0.3, 0.25];
        let part_joint = [0, 1, 2, 3, 4, 5];
        let (j, w) = vertex_skin(&f, &part_joint, 200.0);
        assert_eq!(j, [2, 0, 3, 1]);
        let e = |d: f32| (-200.0 * d).exp();
        let total = e(0.0) + e(0.005) + e(0.01) + e(0.2);
        assert!((w[0] - 1.0 / total).abs() < 1e-6);
        assert!((w[1] - e(0.005) / total).abs() < 1e-6);
        assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!(w.windows(2).all(|p| p[0] >= p[1]));
        // A very sharp rule is one-hot; parts map to their joints.
        let (j, w) = vertex_skin(&f, &[9, 8, 7, 6, 5, 4], 1e5);
        assert_eq!((j[0], w[0]), (7, 1.0));
        assert_eq!(&w[1..], &[0.0; 3]);
    }

    #[test]
    fn skipped_parts_get_no_weight() {
        let f = [SKIPPED, 0.01, SKIPPED];
        let (j, w) = vertex_skin(&f, &[5, 6, 7], 100.0);
        assert_eq!((j[0], w[0]), (6, 1.0));
        assert_eq!(&w[1..], &[0.0; 3]);
    }

    #[test]
    fn rest_pose_skins_to_the_rest_mesh_and_rigid_parts_move_rigidly() {
        let skeleton = Skeleton::smpl_mean();
        let parts = PartTable::smpl(&skeleton).unwrap();
        // Two vertices near the left elbow's part, one near the pelvis.
        let positions = vec![
            Vec3::new(0.55, 0.22, -0.04),
            Vec3::new(0.6, 0.25, -0.04),
            Vec3::new(0.0, -0.2, 0.05),
        ];
        let mesh = Mesh {
            positions: positions.clone(),
            triangles: vec![[0, 1, 2]],
            labels: Some(vec![0; 3]),
            ..Mesh::default()
        };
        let n = parts.part_count();
        let elbow_part = parts.joint_part[18].unwrap();
        let pelvis_part = parts.joint_part[0].unwrap();
        let mut values = vec![1.0; 3 * n];
        values[elbow_part] = 0.0;
        values[n + elbow_part] = 0.0;
        values[2 * n + pelvis_part] = 0.0;
        let fv = FieldValues {
            sdf: vec![0.0; 3],
            label: vec![0; 3],
            parts: values,
        };
        let rig = Rig::new(mesh, skeleton.clone(), &parts, &fv, 200.0).unwrap();
        let rest = rig.skin(&Pose::rest(24)).unwrap();
        for (a, b) in rest.iter().zip(&positions) {
            assert!((*a - *b).length() < 1e-6);
        }
        // Bend the left elbow 90° about y and move the root: the elbow's
        // vertices turn about the posed elbow joint.
        let mut pose = Pose::rest(24);
        pose.local_axis_angles[18] = Vec3::new(0.0, std::f32::consts::FRAC_PI_2, 0.0);
        pose.root_translation = Vec3::new(0.1, 0.0, 0.2);
        let posed = skeleton.forward_kinematics(&pose).unwrap();
        let skinned = rig.skin(&pose).unwrap();
        let r = posed.global_rotations[18];
        for i in 0..2 {
            let want = r * (positions[i] - skeleton.rest_joints()[18]) + posed.joints[18];
            assert!(
                (skinned[i] - want).length() < 1e-5,
                "{} vs {want}",
                skinned[i]
            );
        }
        assert!((skinned[2] - (positions[2] + pose.root_translation)).length() < 1e-5);
        // Shifting the origin shifts rest and posed vertices alike.
        let o = Vec3::new(0.3, 1.1, -0.2);
        let moved = rig.clone().shifted(o).unwrap().skin(&pose).unwrap();
        for (a, b) in moved.iter().zip(&skinned) {
            assert!((*a - (*b + o)).length() < 1e-5);
        }
        // A shift that takes joints past the skeleton's ±10 km is an error
        // (it was an `expect`, a panic in `unif export-rig`).
        let e = rig.clone().shifted(Vec3::X * 9_999.9).unwrap_err();
        assert!(e.to_string().contains("no longer valid"), "{e}");
    }

    #[test]
    fn bad_inputs_are_errors() {
        let skeleton = Skeleton::smpl_mean();
        let parts = PartTable::smpl(&skeleton).unwrap();
        let mesh = Mesh {
            positions: vec![Vec3::ZERO],
            triangles: vec![],
            labels: Some(vec![0]),
            ..Mesh::default()
        };
        let fv = FieldValues {
            sdf: vec![0.0],
            label: vec![0],
            parts: vec![0.0; 3],
        };
        assert!(Rig::new(mesh.clone(), skeleton.clone(), &parts, &fv, 200.0).is_err());
        let fv = FieldValues {
            parts: vec![0.0; 20],
            ..fv
        };
        let e = Rig::new(mesh.clone(), skeleton.clone(), &parts, &fv, f32::NAN).unwrap_err();
        assert!(e.to_string().contains("sharpness"), "{e}");
        // A non-finite part value would give NaN or all-zero weights (glTF
        // wants them to sum to 1); a vertex with no part evaluated, zeros.
        let mut nan = fv.clone();
        nan.parts[3] = f32::NAN;
        let e = Rig::new(mesh.clone(), skeleton.clone(), &parts, &nan, 200.0).unwrap_err();
        assert!(e.to_string().contains("part 3 is NaN at vertex 0"), "{e}");
        let skipped = FieldValues {
            parts: vec![SKIPPED; 20],
            ..fv
        };
        let e = Rig::new(mesh, skeleton, &parts, &skipped, 200.0).unwrap_err();
        assert!(e.to_string().contains("no evaluated part"), "{e}");
    }

    #[test]
    fn floor_offset_puts_the_feet_at_zero() {
        let o = floor_offset(Vec3::new(0.02, -0.2, 0.03), -1.2);
        assert_eq!(o, Vec3::new(-0.02, 1.2, -0.03));
    }
}
