//! Adjacent Part Seaming with "Competing Parts" blending weights.
//!
//! Everything here is in part n's posed local frame (metres, radians).
//! For a group (S, C, N, φ) and a point p:
//! `Q = S + (N − S)·L_s/(L_s + L_n)`, `ρ_s = (p − Q)·(S − Q)/|S − Q|²`,
//! `ρ_n = (p − Q)·(N − Q)/|N − Q|²`, `r_s = exp(α_nm ρ_s + β_nm)`,
//! `r_n = exp(α_mn ρ_n + β_mn)`, `w = r_n/(r_n + r_s)` (the neighbour's weight),
//! `δ = Rot(−wφ)(p − C) + C − p`, and `x̄ = p + Σ δ` over the part's groups.
//!
//! The Jacobian `∂x̄/∂p` is offered with or without the dependence of w on p
//! ([`WeightGradient`]). The authors' code treats w as a constant (no gradient
//! through w); the exact derivative of the function includes it.

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

use crate::parts::LocalGroup;
use crate::rotation::rotate_scaled;

/// Learnable Competing Parts parameters for one ordered pair (n, m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairParams {
    /// α_(n,m) > 0: sharpness of part n's rigidness towards m.
    pub alpha: f32,
    /// β_(n,m): offset of part n's log-rigidness towards m.
    pub beta: f32,
}

impl Default for PairParams {
    /// The initial values of the method: α = 2, β = 0.
    fn default() -> Self {
        Self {
            alpha: 2.0,
            beta: 0.0,
        }
    }
}

/// α = ELU(a − 1) + 1: maps an unconstrained parameter to α > 0, with a = 2
/// giving α = 2.
pub fn alpha_from_raw(a: f32) -> f32 {
    let x = a - 1.0;
    // ELU(x) + 1 = x + 1 for x > 0, e^x otherwise (no cancellation).
    if x > 0.0 { x + 1.0 } else { x.exp() }
}

/// Whether ∂x̄/∂p includes the derivative of the blending weight w.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WeightGradient {
    /// The exact Jacobian of the APS map (default).
    #[default]
    Include,
    /// w treated as a constant, as in the authors' code.
    Exclude,
}

/// The split point Q on the chord S–N and the two axes `a_s = (S − Q)/|S − Q|²`,
/// `a_n = (N − Q)/|N − Q|²`, so that `ρ_s = a_s·(p − Q)` and `ρ_n = a_n·(p − Q)`.
pub fn chord_axes(g: &LocalGroup) -> (Vec3, Vec3, Vec3) {
    let ls = (g.s - g.c).length();
    let ln = (g.n - g.c).length();
    let q = g.s + (g.n - g.s) * (ls / (ls + ln));
    let qs = g.s - q;
    let qn = g.n - q;
    // a_s·(p − Q) = ρ_s, a_n·(p − Q) = ρ_n
    (q, qs / qs.length_squared(), qn / qn.length_squared())
}

/// The neighbour's blending weight w at p and its gradient ∂w/∂p.
pub fn competing_weight(
    g: &LocalGroup,
    own: PairParams,
    other: PairParams,
    p: Vec3,
) -> (f32, Vec3) {
    let (q, a_s, a_n) = chord_axes(g);
    let rho_s = (p - q).dot(a_s);
    let rho_n = (p - q).dot(a_n);
    // w = r_n / (r_n + r_s) = sigmoid(log r_n − log r_s), computed stably.
    let logit = (other.alpha * rho_n + other.beta) - (own.alpha * rho_s + own.beta);
    let w = sigmoid(logit);
    let dw = w * (1.0 - w) * (other.alpha * a_n - own.alpha * a_s);
    (w, dw)
}

/// Logistic function, stable for large |x|.
pub fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// One group's offset δ = Rot(−wφ)(p − C) + C − p and its Jacobian.
fn group_offset(
    g: &LocalGroup,
    own: PairParams,
    other: PairParams,
    p: Vec3,
    grad: WeightGradient,
) -> (Vec3, Mat3) {
    let (w, dw) = competing_weight(g, own, other, p);
    let (v, dv_dw_neg) = rotate_scaled(g.phi, -w, p - g.c);
    let rot = crate::rotation::rodrigues(-w * g.phi);
    let delta = v + g.c - p;
    let mut jac = rot - Mat3::IDENTITY;
    if grad == WeightGradient::Include {
        // d/dw Rot(−wφ) u = −φ × (Rot(−wφ) u) = −(d/ds at s = −w)
        let dv_dw = -dv_dw_neg;
        // outer product dv_dw ⊗ dw: column k = dv_dw * dw[k]
        jac += Mat3::from_cols(dv_dw * dw.x, dv_dw * dw.y, dv_dw * dw.z);
    }
    (delta, jac)
}

/// APS for one part: x̄ = p + Σ δ_g, and ∂x̄/∂p (column k = ∂x̄/∂p_k).
///
/// `params` is indexed by ordered-pair index (`LocalGroup::pair`).
pub fn aps(
    groups: &[LocalGroup],
    params: &[PairParams],
    p: Vec3,
    grad: WeightGradient,
) -> (Vec3, Mat3) {
    let mut x = p;
    let mut jac = Mat3::IDENTITY;
    for g in groups {
        let (d, j) = group_offset(g, params[g.pair], params[g.reverse_pair], p, grad);
        x += d;
        jac += j;
    }
    (x, jac)
}

/// The blending weights of every group at p (the neighbours' weights).
pub fn group_weights(groups: &[LocalGroup], params: &[PairParams], p: Vec3) -> Vec<f32> {
    groups
        .iter()
        .map(|g| competing_weight(g, params[g.pair], params[g.reverse_pair], p).0)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parts::{PartTable, local_groups, part_frames};
    use crate::skeleton::tests::random_pose;
    use crate::skeleton::{Pose, Skeleton};
    use rand::{RngExt, SeedableRng, rngs::StdRng};

    fn random_params(rng: &mut StdRng, n: usize) -> Vec<PairParams> {
        (0..n)
            .map(|_| PairParams {
                alpha: alpha_from_raw(rng.random_range(0.0..4.0)),
                beta: rng.random_range(-1.0..1.0),
            })
            .collect()
    }

    fn random_point(rng: &mut StdRng, scale: f32) -> Vec3 {
        Vec3::new(
            rng.random_range(-scale..scale),
            rng.random_range(-scale..scale),
            rng.random_range(-scale..scale),
        )
    }

    #[test]
    fn alpha_parameterisation() {
        assert!((alpha_from_raw(2.0) - 2.0).abs() < 1e-7);
        assert!(alpha_from_raw(-20.0) > 0.0);
        assert!((alpha_from_raw(1.0) - 1.0).abs() < 1e-7);
    }

    #[test]
    fn competing_weights_of_a_pair_sum_to_one() {
        let s = Skeleton::smpl_mean();
        let t = PartTable::smpl(&s).unwrap();
        let mut rng = StdRng::seed_from_u64(21);
        for _ in 0..20 {
            let pose = random_pose(&mut rng, 24, 1.0);
            let posed = s.forward_kinematics(&pose).unwrap();
            let frames = part_frames(&s, &t, &posed);
            let groups = local_groups(&s, &t, &posed, &frames);
            let params = random_params(&mut rng, t.pair_count());
            for (n, gs) in groups.iter().enumerate() {
                for (gi, g) in gs.iter().enumerate() {
                    let m = t.groups[n][gi].neighbour;
                    let back = t.groups[m].iter().position(|h| h.neighbour == n).unwrap();
                    let g_back = &groups[m][back];
                    for _ in 0..10 {
                        let x = posed.joints[0] + random_point(&mut rng, 1.0);
                        let w_nm = competing_weight(
                            g,
                            params[g.pair],
                            params[g.reverse_pair],
                            frames[n].point_to_local(x),
                        )
                        .0;
                        let w_mn = competing_weight(
                            g_back,
                            params[g_back.pair],
                            params[g_back.reverse_pair],
                            frames[m].point_to_local(x),
                        )
                        .0;
                        assert!(
                            (w_nm + w_mn - 1.0).abs() < 1e-4,
                            "pair ({n},{m}): {w_nm} + {w_mn}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn aps_is_identity_in_rest_pose_and_for_zero_phi() {
        let s = Skeleton::smpl_mean();
        let t = PartTable::smpl(&s).unwrap();
        let mut rng = StdRng::seed_from_u64(22);
        let posed = s.forward_kinematics(&Pose::rest(24)).unwrap();
        let frames = part_frames(&s, &t, &posed);
        let groups = local_groups(&s, &t, &posed, &frames);
        let params = random_params(&mut rng, t.pair_count());
        for gs in &groups {
            for _ in 0..20 {
                let p = random_point(&mut rng, 0.5);
                let (x, j) = aps(gs, &params, p, WeightGradient::Include);
                assert!((x - p).length() < 1e-6);
                assert!(j.abs_diff_eq(Mat3::IDENTITY, 1e-6));
            }
        }
        // A posed skeleton with φ zeroed (translation and root rotation only).
        let mut pose = Pose::rest(24);
        pose.local_axis_angles[0] = Vec3::new(0.3, 1.0, -0.2);
        pose.root_translation = Vec3::new(0.5, 0.1, -0.3);
        let posed = s.forward_kinematics(&pose).unwrap();
        let frames = part_frames(&s, &t, &posed);
        let groups = local_groups(&s, &t, &posed, &frames);
        for gs in &groups {
            // φ is a local rotation of a non-root joint: all zero here.
            for g in gs {
                assert_eq!(g.phi, Vec3::ZERO);
            }
            let p = random_point(&mut rng, 0.5);
            assert!((aps(gs, &params, p, WeightGradient::Include).0 - p).length() < 1e-6);
        }
    }

    #[test]
    fn aps_jacobian_matches_central_differences() {
        let s = Skeleton::smpl_mean();
        let t = PartTable::smpl(&s).unwrap();
        let mut rng = StdRng::seed_from_u64(23);
        let h = 1e-3;
        let mut worst = 0.0f32;
        for _ in 0..10 {
            let pose = random_pose(&mut rng, 24, 0.8);
            let posed = s.forward_kinematics(&pose).unwrap();
            let frames = part_frames(&s, &t, &posed);
            let groups = local_groups(&s, &t, &posed, &frames);
            let params = random_params(&mut rng, t.pair_count());
            for gs in &groups {
                for _ in 0..5 {
                    let p = random_point(&mut rng, 0.3);
                    let (_, j) = aps(gs, &params, p, WeightGradient::Include);
                    for k in 0..3 {
                        let e = Vec3::AXES[k] * h;
                        let fd = (aps(gs, &params, p + e, WeightGradient::Include).0
                            - aps(gs, &params, p - e, WeightGradient::Include).0)
                            / (2.0 * h);
                        let err = (j.col(k) - fd).length();
                        worst = worst.max(err);
                        assert!(err < 2e-3, "column {k}: {:?} vs {fd:?}", j.col(k));
                    }
                }
            }
        }
        assert!(worst > 0.0);
    }

    #[test]
    fn excluding_the_weight_gradient_differs_where_weights_vary() {
        let s = Skeleton::smpl_mean();
        let t = PartTable::smpl(&s).unwrap();
        let mut pose = Pose::rest(24);
        pose.local_axis_angles[4] = Vec3::new(1.2, 0.0, 0.0); // bend the left knee
        let posed = s.forward_kinematics(&pose).unwrap();
        let frames = part_frames(&s, &t, &posed);
        let groups = local_groups(&s, &t, &posed, &frames);
        let params = vec![PairParams::default(); t.pair_count()];
        let thigh = t.joint_part[1].unwrap();
        let p = frames[thigh].point_to_local(posed.joints[4]) + Vec3::new(0.05, 0.02, 0.0);
        let (_, with) = aps(&groups[thigh], &params, p, WeightGradient::Include);
        let (_, without) = aps(&groups[thigh], &params, p, WeightGradient::Exclude);
        assert!(!with.abs_diff_eq(without, 1e-3));
    }
}
