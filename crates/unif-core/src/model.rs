//! The reference evaluator of a whole UNIF model (plain Rust, f32).
//!
//! World point x → part-local p = R_nᵀ(x − t_n) → APS x̄ → MLP_n(x̄, z_n) = f_n
//! → soft union F (k per metre) and the argmin label. It is the ground truth
//! for the burn model and the WGSL shaders, and the CPU fallback of the web
//! demo. Gradients are exact forward-mode derivatives (world frame).

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

use crate::aps::{PairParams, WeightGradient, aps};
use crate::condition::{condition_len, pose_conditions};
use crate::mlp::{GroupedMlp, MlpArchitecture};
use crate::parts::{LocalGroup, PartFrame, PartTable, local_groups, part_frames};
use crate::skeleton::{Pose, Skeleton, SkeletonError};
use crate::union::{soft_union, union_partial};

/// Model options that change the function (not just training): stored in
/// the `.unif` file (`options`), embedded in the training config's `[model]`
/// table and in unif-train's `NetSpec`. Missing keys take the defaults (the
/// `.unif` decoder insists on all of them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelOptions {
    /// Apply Adjacent Part Seaming (false: rigid parts).
    pub aps: bool,
    /// Feed the pose condition z to the part networks.
    pub pose_condition: bool,
    /// Soft-union sharpness k, per metre.
    pub union_k: f32,
    /// Whether ∇ₓF includes ∂w/∂x inside APS (training semantics).
    pub aps_weight_gradient: WeightGradient,
}

pub use crate::limits::MAX_UNION_K;

impl ModelOptions {
    /// `union_k` finite in (0, 10⁶] per metre (k ≤ 0 has no surface).
    pub fn validate(&self) -> Result<(), String> {
        let k = self.union_k;
        if !(k.is_finite() && k > 0.0 && k <= MAX_UNION_K) {
            return Err(format!(
                "options.union_k = {k} must be finite and in (0, {MAX_UNION_K}] per metre"
            ));
        }
        Ok(())
    }
}

impl Default for ModelOptions {
    fn default() -> Self {
        Self {
            aps: true,
            pose_condition: true,
            union_k: 200.0,
            aps_weight_gradient: WeightGradient::Include,
        }
    }
}

/// A trained (or initial) UNIF model with effective weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnifModel {
    /// The kinematic tree the parts ride on.
    pub skeleton: Skeleton,
    /// Joint-to-part mapping and APS neighbour groups.
    pub parts: PartTable,
    /// The model contract: APS, pose condition, soft-union k, APS weight gradient.
    pub options: ModelOptions,
    /// Part networks: input `[x̄ (3), z (latent)]`, output 1.
    pub sdf: GroupedMlp,
    /// Pose-condition projectors: input c_n (12·parts), output z (latent).
    pub projector: GroupedMlp,
    /// Competing Parts parameters per ordered adjacent pair.
    pub pair_params: Vec<PairParams>,
}

/// Why a model is inconsistent or cannot be posed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// Weights, part table or options disagree with each other (says which).
    #[error("{0}")]
    Shape(String),
    /// The skeleton or the pose was rejected.
    #[error(transparent)]
    Skeleton(#[from] SkeletonError),
}

impl UnifModel {
    /// Number of parts (20 on SMPL).
    pub fn part_count(&self) -> usize {
        self.parts.part_count()
    }

    /// Length of z.
    pub fn latent_dim(&self) -> usize {
        self.projector.arch.output_dim
    }

    /// Checks that all shapes agree with each other.
    pub fn validate(&self) -> Result<(), ModelError> {
        self.parts
            .check_against(&self.skeleton)
            .map_err(|e| ModelError::Shape(format!("parts: {e}")))?;
        self.options.validate().map_err(ModelError::Shape)?;
        for (i, p) in self.pair_params.iter().enumerate() {
            if !(p.alpha.is_finite() && p.alpha > 0.0) {
                return Err(ModelError::Shape(format!(
                    "pair_params[{i}].alpha = {} must be finite and > 0",
                    p.alpha
                )));
            }
            if !p.beta.is_finite() {
                return Err(ModelError::Shape(format!(
                    "pair_params[{i}].beta = {} must be finite",
                    p.beta
                )));
            }
        }
        let parts = self.part_count();
        self.sdf
            .check_shapes()
            .map_err(|e| ModelError::Shape(format!("sdf: {e}")))?;
        self.projector
            .check_shapes()
            .map_err(|e| ModelError::Shape(format!("projector: {e}")))?;
        if self.sdf.parts != parts || self.projector.parts != parts {
            return Err(ModelError::Shape(format!(
                "{} parts in the table, {} sdf networks, {} projectors",
                parts, self.sdf.parts, self.projector.parts
            )));
        }
        if self.sdf.arch.input_dim != 3 + self.latent_dim() || self.sdf.arch.output_dim != 1 {
            return Err(ModelError::Shape(format!(
                "sdf input {} must be 3 + latent {} and output 1",
                self.sdf.arch.input_dim,
                self.latent_dim()
            )));
        }
        if self.projector.arch.input_dim != condition_len(parts) {
            return Err(ModelError::Shape(format!(
                "projector input {} must be 12 × parts = {}",
                self.projector.arch.input_dim,
                condition_len(parts)
            )));
        }
        if self.pair_params.len() != self.parts.pair_count() {
            return Err(ModelError::Shape(format!(
                "{} pair parameters for {} adjacent pairs",
                self.pair_params.len(),
                self.parts.pair_count()
            )));
        }
        Ok(())
    }

    /// Everything that depends on the pose but not on the point.
    pub fn pose(&self, pose: &Pose) -> Result<PosedModel<'_>, ModelError> {
        let posed = self.skeleton.forward_kinematics(pose)?;
        let frames = part_frames(&self.skeleton, &self.parts, &posed);
        let groups = local_groups(&self.skeleton, &self.parts, &posed, &frames);
        let conditions = pose_conditions(&self.parts, &posed, &frames);
        let latents = conditions
            .iter()
            .enumerate()
            .map(|(n, c)| {
                if self.options.pose_condition {
                    self.projector.forward(n, c, &[]).0
                } else {
                    vec![0.0; self.latent_dim()]
                }
            })
            .collect();
        Ok(PosedModel {
            model: self,
            frames,
            groups,
            latents,
            joints: posed.joints,
        })
    }
}

/// A model in one pose.
#[derive(Debug, Clone)]
pub struct PosedModel<'a> {
    /// The model being evaluated.
    pub model: &'a UnifModel,
    /// World from part frames (R_n, t_n).
    pub frames: Vec<PartFrame>,
    /// APS groups in each part's local frame.
    pub groups: Vec<Vec<LocalGroup>>,
    /// z_n per part.
    pub latents: Vec<Vec<f32>>,
    /// Posed joint positions (world, metres).
    pub joints: Vec<Vec3>,
}

/// One part's SDF at a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartEval {
    /// f_n (metres).
    pub sdf: f32,
    /// ∇ₓ f_n in the world frame.
    pub gradient: Vec3,
    /// x̄⁽ⁿ⁾, the canonical point after APS (part-local).
    pub canonical: Vec3,
}

/// The union at a point.
#[derive(Debug, Clone, PartialEq)]
pub struct PointEval {
    /// F (metres).
    pub sdf: f32,
    /// ∇ₓF in the world frame.
    pub gradient: Vec3,
    /// argmin_n f_n.
    pub label: usize,
    /// Every part's own value and gradient at the point, indexed by part.
    pub parts: Vec<PartEval>,
}

impl PosedModel<'_> {
    /// x̄⁽ⁿ⁾ and ∂x̄/∂x (world) for part n.
    pub fn canonical_point(&self, part: usize, point_in_world: Vec3) -> (Vec3, Mat3) {
        let frame = &self.frames[part];
        let p = frame.point_to_local(point_in_world);
        let rt = frame.rotation.transpose();
        if self.model.options.aps {
            let (x, j) = aps(
                &self.groups[part],
                &self.model.pair_params,
                p,
                self.model.options.aps_weight_gradient,
            );
            (x, j * rt)
        } else {
            (p, rt)
        }
    }

    /// f_n and its world gradient.
    pub fn part_sdf(&self, part: usize, point_in_world: Vec3) -> PartEval {
        let (x, jac) = self.canonical_point(part, point_in_world);
        let latent = &self.latents[part];
        let mut input = Vec::with_capacity(3 + latent.len());
        input.extend_from_slice(&x.to_array());
        input.extend_from_slice(latent);
        // Tangents in canonical space; chain with the Jacobian afterwards.
        let tangents: Vec<Vec<f32>> = (0..3)
            .map(|k| {
                let mut t = vec![0.0; input.len()];
                t[k] = 1.0;
                t
            })
            .collect();
        let (out, t) = self.model.sdf.forward(part, &input, &tangents);
        let grad_canonical = Vec3::new(t[0][0], t[1][0], t[2][0]);
        PartEval {
            sdf: out[0],
            gradient: jac.transpose() * grad_canonical,
            canonical: x,
        }
    }

    /// F, ∇ₓF and the label at a world point.
    pub fn evaluate(&self, point_in_world: Vec3) -> PointEval {
        let parts: Vec<PartEval> = (0..self.model.part_count())
            .map(|n| self.part_sdf(n, point_in_world))
            .collect();
        let f: Vec<f32> = parts.iter().map(|p| p.sdf).collect();
        let k = self.model.options.union_k;
        let (value, s, label) = soft_union(&f, k);
        let gradient = parts
            .iter()
            .zip(&s)
            .map(|(p, &si)| p.gradient * union_partial(si, p.sdf, value, k))
            .sum();
        PointEval {
            sdf: value,
            gradient,
            label,
            parts,
        }
    }

    /// F and the label only.
    pub fn sdf(&self, point_in_world: Vec3) -> (f32, usize) {
        let e = self.evaluate(point_in_world);
        (e.sdf, e.label)
    }
}

/// Builds an empty-weight model of the paper's shape on a skeleton (20 parts
/// on SMPL, IGR width `width`, projector 240→16→16→4).
pub fn zero_model(skeleton: Skeleton, parts: PartTable, width: usize, latent: usize) -> UnifModel {
    let n = parts.part_count();
    let sdf = GroupedMlp::zeros(MlpArchitecture::igr(3 + latent, width), n);
    let projector = GroupedMlp::zeros(MlpArchitecture::projector(condition_len(n), 16, latent), n);
    let pair_params = vec![PairParams::default(); parts.pair_count()];
    UnifModel {
        skeleton,
        parts,
        options: ModelOptions::default(),
        sdf,
        projector,
        pair_params,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::aps::alpha_from_raw;
    use crate::mlp::tests::random_mlp;
    use crate::skeleton::tests::random_pose;
    use rand::{RngExt, SeedableRng, rngs::StdRng};

    pub(crate) fn random_model(seed: u64, beta: f32) -> UnifModel {
        let mut rng = StdRng::seed_from_u64(seed);
        let s = Skeleton::smpl_mean();
        let t = PartTable::smpl(&s).unwrap();
        let mut m = zero_model(s, t, 16, 4);
        m.sdf = random_mlp(&mut rng, m.sdf.arch.clone(), 20, 1.2);
        m.sdf.arch.softplus_beta = beta;
        m.projector = random_mlp(&mut rng, m.projector.arch.clone(), 20, 0.5);
        for p in &mut m.pair_params {
            p.alpha = alpha_from_raw(rng.random_range(1.0..3.0));
            p.beta = rng.random_range(-0.5..0.5);
        }
        m.validate().unwrap();
        m
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let m = random_model(61, 10.0);
        let mut rng = StdRng::seed_from_u64(62);
        let h = 1e-3;
        for _ in 0..5 {
            let pose = random_pose(&mut rng, 24, 0.6);
            let posed = m.pose(&pose).unwrap();
            for _ in 0..10 {
                let x = posed.joints[rng.random_range(0..24)]
                    + Vec3::new(
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                    );
                let e = posed.evaluate(x);
                for k in 0..3 {
                    let d = Vec3::AXES[k] * h;
                    let fd = (posed.sdf(x + d).0 - posed.sdf(x - d).0) / (2.0 * h);
                    assert!(
                        (fd - e.gradient[k]).abs() < 2e-2 * (1.0 + fd.abs()),
                        "dir {k}: {fd} vs {}",
                        e.gradient[k]
                    );
                    for (n, p) in e.parts.iter().enumerate().take(20) {
                        let fdn = (posed.part_sdf(n, x + d).sdf - posed.part_sdf(n, x - d).sdf)
                            / (2.0 * h);
                        assert!(
                            (fdn - p.gradient[k]).abs() < 1e-2 * (1.0 + fdn.abs()),
                            "part {n} dir {k}: {fdn} vs {}",
                            p.gradient[k]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn union_is_at_least_the_min_and_label_is_argmin() {
        let m = random_model(63, 100.0);
        let posed = m.pose(&Pose::rest(24)).unwrap();
        let mut rng = StdRng::seed_from_u64(64);
        for _ in 0..50 {
            let x = Vec3::new(
                rng.random_range(-0.8..0.8),
                rng.random_range(-1.2..0.6),
                rng.random_range(-0.3..0.3),
            );
            let e = posed.evaluate(x);
            let min = e.parts.iter().map(|p| p.sdf).fold(f32::INFINITY, f32::min);
            assert!(e.sdf >= min - 1e-6);
            assert_eq!(e.parts[e.label].sdf, min);
        }
    }

    #[test]
    fn without_aps_parts_move_rigidly() {
        let mut m = random_model(65, 100.0);
        m.options.aps = false;
        m.options.pose_condition = false;
        let rest = m.pose(&Pose::rest(24)).unwrap();
        let mut pose = Pose::rest(24);
        pose.local_axis_angles[18] = Vec3::new(0.0, 0.0, 1.0);
        let posed = m.pose(&pose).unwrap();
        let forearm = m.parts.joint_part[18].unwrap();
        let local = Vec3::new(0.05, 0.03, -0.02);
        let a = rest
            .part_sdf(forearm, rest.frames[forearm].point_to_world(local))
            .sdf;
        let b = posed
            .part_sdf(forearm, posed.frames[forearm].point_to_world(local))
            .sdf;
        assert!((a - b).abs() < 1e-5);
    }

    /// A pose and the same pose with a joint turned once more are one
    /// rotation and one surface: APS reads the canonical axis-angle, not
    /// the pose's numbers (a bent elbow plus 2π moved the surface by 7 cm).
    #[test]
    fn whole_turns_in_a_pose_do_not_change_the_surface() {
        // The shipped avatar: trained seams (a random model's APS weights
        // barely move anything).
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/demo.unif");
        let m = crate::model_file::decode(&std::fs::read(path).unwrap())
            .unwrap()
            .0;
        assert!(m.options.aps);
        let mut a = Pose::rest(24);
        a.local_axis_angles[18] = Vec3::new(0.0, 0.0, 1.0);
        a.local_axis_angles[4] = Vec3::new(2.0, 0.5, 0.0);
        let mut b = a.clone();
        b.local_axis_angles[18].z += std::f32::consts::TAU;
        // Past π: the same rotation written the long way round.
        let l = a.local_axis_angles[4].length();
        b.local_axis_angles[4] *= (l - std::f32::consts::TAU) / l;
        let (pa, pb) = (m.pose(&a).unwrap(), m.pose(&b).unwrap());
        let mut worst = 0.0f32;
        for joint in [4, 18] {
            for i in 0..200 {
                let t = i as f32 * 0.618;
                let d = Vec3::new(t.sin(), (1.7 * t).cos(), (2.3 * t).sin()) * 0.08;
                let x = pa.joints[joint] + d;
                worst = worst.max((pa.sdf(x).0 - pb.sdf(x).0).abs());
            }
        }
        assert!(worst < 1e-4, "one rotation, two surfaces: {worst} m apart");
    }

    #[test]
    fn validate_catches_mismatches() {
        let mut m = random_model(66, 100.0);
        m.pair_params.pop();
        assert!(m.validate().is_err());
        let mut m = random_model(66, 100.0);
        m.sdf.layers[0].weight[3] = f32::NAN;
        assert!(m.validate().is_err());
    }
}
