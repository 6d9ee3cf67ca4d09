//! The UNIF losses (paper Eq. 8–12, 22) on one batch of frames.
//!
//! Rows of each frame's points are `[surface (S) | near (Nn) | uniform (U)]`.
//! Gradients are the forward-mode ∇ₓ from [`crate::net`], so every term is an
//! ordinary function of tensors and one backward pass trains them all.

use burn::tensor::Tensor;
use burn::tensor::activation::{relu, sigmoid};
use serde::{Deserialize, Serialize};

use crate::frame::V3;
use crate::net::FrameOutput;

/// How the section normal loss reduces its residuals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SectionReduction {
    /// Mean of ‖∇f_n − n‖ over the limit points (paper Eq. 11; default).
    #[default]
    Mean,
    /// One L2 norm over all residuals of the batch (the authors' code;
    /// about 12× larger at batch 4).
    AuthorsL2,
}

/// Which part SDFs the reconstruction term supervises at a surface point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReconParts {
    /// The soft union F (UNIF; default): the parts divide the surface
    /// among themselves (Partition-from-Motion).
    #[default]
    Union,
    /// Only the part of the nearest posed bone (`crate::assignment`): parts
    /// assigned by the skeleton, as in NASA-like baselines.
    NearestBone,
}

/// Loss weights and switches; `Default` is the paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossConfig {
    /// λ_normal inside the reconstruction term.
    pub normal_weight: f32,
    /// λ_unit (0 switches the term off).
    pub unit: f32,
    /// Include the per-part unit term.
    pub unit_per_part: bool,
    /// λ_lim (bone limit loss).
    pub limit: f32,
    /// λ_sec (section normal loss).
    pub section: f32,
    /// How the section term reduces its residuals.
    pub section_reduction: SectionReduction,
    /// λ_perim (minimal perimeter loss).
    pub perimeter: f32,
    /// Add the per-part perimeter term to the union's.
    pub perimeter_per_part: bool,
    /// β of σ(x) = 1/(1 + e^(−βx)) in the perimeter loss, per metre.
    pub perimeter_beta: f32,
    /// What the reconstruction term supervises (`union` or `nearest_bone`).
    pub recon_parts: ReconParts,
    /// λ_interior: mean max(F + μ, 0) at the near and uniform points that
    /// lie clearly inside the scan, μ = (d − `interior_min_depth_m`)/2 at a
    /// depth d ([`crate::interior`]); removes closed
    /// cavities between parts. Not in the paper: 0 (off) by default.
    pub interior: f32,
    /// Points closer to the scan than this (metres) get no interior hint.
    pub interior_min_depth_m: f32,
    /// λ_support: per near/uniform point, the summed max(−f_n, 0) of the
    /// parts it lies beyond the support of ([`crate::support`]); keeps a
    /// part from hiding inside where its bone does not reach. Not in the
    /// paper: 0 (off) by default.
    pub support: f32,
    /// Added to each part's support radius, metres.
    pub support_margin_m: f32,
}

impl Default for LossConfig {
    fn default() -> Self {
        Self {
            normal_weight: 0.01,
            unit: 0.1,
            unit_per_part: true,
            limit: 1.0,
            section: 0.01,
            section_reduction: SectionReduction::Mean,
            perimeter: 0.001,
            perimeter_per_part: true,
            perimeter_beta: 10.0,
            recon_parts: ReconParts::Union,
            interior: 0.0,
            interior_min_depth_m: 0.005,
            support: 0.0,
            support_margin_m: 0.05,
        }
    }
}

impl LossConfig {
    /// Checks that every weight is finite and non-negative; the error names it.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("normal_weight", self.normal_weight),
            ("unit", self.unit),
            ("limit", self.limit),
            ("section", self.section),
            ("perimeter", self.perimeter),
            ("perimeter_beta", self.perimeter_beta),
            ("interior", self.interior),
            ("interior_min_depth_m", self.interior_min_depth_m),
            ("support", self.support),
            ("support_margin_m", self.support_margin_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("loss.{name} = {v} must be finite and ≥ 0"));
            }
        }
        if !(self.perimeter_beta > 0.0 && self.perimeter_beta <= 1.0e4) {
            return Err(format!(
                "loss.perimeter_beta = {} must be in (0, 10000] per metre",
                self.perimeter_beta
            ));
        }
        Ok(())
    }
}

/// Target data of one frame for the losses.
#[derive(Debug, Clone)]
pub struct FrameTargets {
    /// Surface normals per component, each `[1, S]`.
    pub normals: V3<2>,
    /// S, the surface rows of the frame's points.
    pub surface: usize,
    /// near + uniform rows after the surface rows.
    pub free: usize,
    /// 1 where part n has its k-th limit point `[P, G]`.
    pub limit_mask: Tensor<2>,
    /// Section normals, part-local `[P, G, 3]`.
    pub section_normals: Tensor<3>,
    /// With [`ReconParts::NearestBone`]: 1 where part n owns surface point
    /// s `[P, S]`; the reconstruction term then supervises f_n there
    /// instead of F.
    pub surface_owner: Option<Tensor<2>>,
    /// With `loss.interior` > 0: 1 where near/uniform row r lies clearly
    /// inside the scan, and the margin μ_r (metres) F must stay below zero
    /// by there, each `[1, free]` ([`crate::interior`]).
    pub interior_mask: Option<(Tensor<2>, Tensor<2>)>,
    /// With `loss.support` > 0: 1 where near/uniform row r is beyond part
    /// n's support `[P, free]` ([`crate::support`]).
    pub support_mask: Option<Tensor<2>>,
}

/// Every loss term of a batch (unweighted) and the weighted total.
#[derive(Debug, Clone)]
pub struct LossTerms {
    /// The weighted sum that is minimised.
    pub total: Tensor<1>,
    /// Mean |F| at the surface points.
    pub recon_sdf: Tensor<1>,
    /// Mean ‖∇F − n‖ at the surface points.
    pub recon_normal: Tensor<1>,
    /// Mean (‖∇F‖ − 1)² at the near and uniform points.
    pub unit: Tensor<1>,
    /// Mean (‖∇f_n‖ − 1)² over every part at the near and uniform points.
    pub unit_parts: Tensor<1>,
    /// Mean |f_n| at each part's limit points.
    pub limit: Tensor<1>,
    /// Section normal residual at the limit points ([`SectionReduction`]).
    pub section: Tensor<1>,
    /// Minimal perimeter term of F at the near and uniform points.
    pub perimeter: Tensor<1>,
    /// Minimal perimeter term of every f_n at the near and uniform points.
    pub perimeter_parts: Tensor<1>,
    /// Mean max(F + μ, 0) at the hinted interior points (0 without hints).
    pub interior: Tensor<1>,
    /// Σ_n max(−f_n, 0) beyond the parts' supports, per free point (0 off).
    pub support: Tensor<1>,
}

/// How many terms [`LossTerms`] reports.
pub const TERM_COUNT: usize = 11;

/// One value per term, in [`TERM_NAMES`] order.
pub type TermValues = [f64; TERM_COUNT];

/// Names of [`LossTerms`] fields in log order.
pub const TERM_NAMES: [&str; TERM_COUNT] = [
    "total",
    "recon_sdf",
    "recon_normal",
    "unit",
    "unit_parts",
    "limit",
    "section",
    "perimeter",
    "perimeter_parts",
    "interior",
    "support",
];

impl LossTerms {
    /// The terms in [`TERM_NAMES`] order.
    pub fn tensors(&self) -> [&Tensor<1>; TERM_COUNT] {
        [
            &self.total,
            &self.recon_sdf,
            &self.recon_normal,
            &self.unit,
            &self.unit_parts,
            &self.limit,
            &self.section,
            &self.perimeter,
            &self.perimeter_parts,
            &self.interior,
            &self.support,
        ]
    }
}

fn cols<const D: usize>(v: &V3<D>, from: usize, len: usize) -> V3<D> {
    V3 {
        x: v.x.clone().narrow(D - 1, from, len),
        y: v.y.clone().narrow(D - 1, from, len),
        z: v.z.clone().narrow(D - 1, from, len),
    }
}

/// ‖v‖ with a tiny floor inside the root so its gradient stays finite at 0.
fn norm<const D: usize>(v: &V3<D>) -> Tensor<D> {
    v.norm_sq().add_scalar(1e-12).sqrt()
}

/// (σ'(x))² with σ(x) = 1/(1 + e^(−βx)): σ' = β σ (1 − σ).
fn sigmoid_slope_sq<const D: usize>(x: Tensor<D>, beta: f32) -> Tensor<D> {
    let s = sigmoid(x.mul_scalar(beta));
    let d = s.clone() * s.neg().add_scalar(1.0);
    d.powi_scalar(2).mul_scalar(beta * beta)
}

/// Index of `section` in the terms without `total`.
const SECTION: usize = 5;

/// Computes all terms, each averaged over the frames of the batch (the
/// authors' section reduction takes one L2 norm over the whole batch).
pub fn losses(cfg: &LossConfig, outputs: &[FrameOutput], targets: &[FrameTargets]) -> LossTerms {
    let frames = outputs.len() as f32;
    let mut sums: Option<[Tensor<1>; TERM_COUNT - 1]> = None;
    for (o, t) in outputs.iter().zip(targets) {
        let (s, f) = (t.surface, t.free);
        // Reconstruction on surface points.
        let (recon_sdf, recon_normal) = match &t.surface_owner {
            None => (
                o.sdf.clone().narrow(1, 0, s).abs().mean(),
                norm(&cols(&o.grad, 0, s).sub(&t.normals)).mean(),
            ),
            Some(owner) => (
                (o.part_sdf.clone().narrow(1, 0, s).abs() * owner.clone())
                    .sum()
                    .div_scalar(s as f32),
                (norm(&cols(&o.part_grad, 0, s).sub(&t.normals)) * owner.clone())
                    .sum()
                    .div_scalar(s as f32),
            ),
        };
        // Unit gradient and minimal perimeter on near + uniform points.
        let gf = cols(&o.grad, s, f);
        let unit = norm(&gf).sub_scalar(1.0).powi_scalar(2).mean();
        let pf = cols(&o.part_grad, s, f);
        let unit_parts = norm(&pf).sub_scalar(1.0).powi_scalar(2).mean();
        let ff = o.sdf.clone().narrow(1, s, f);
        let perimeter = (sigmoid_slope_sq(ff.clone(), cfg.perimeter_beta) * gf.norm_sq()).mean();
        let pff = o.part_sdf.clone().narrow(1, s, f);
        let perimeter_parts =
            (sigmoid_slope_sq(pff.clone(), cfg.perimeter_beta) * pf.norm_sq()).mean();
        // Bone limit and section normals at each part's adjacent joints.
        let count = t.limit_mask.clone().sum();
        let limit = (o.limit_sdf.clone().abs() * t.limit_mask.clone()).sum() / count.clone();
        let residual_sq: Tensor<2> = (o.limit_grad.clone() - t.section_normals.clone())
            .powi_scalar(2)
            .sum_dim(2)
            .squeeze_dim(2);
        let section = match cfg.section_reduction {
            SectionReduction::Mean => {
                (residual_sq.add_scalar(1e-12).sqrt() * t.limit_mask.clone()).sum() / count
            }
            // Sum of squares here; the root is taken over the batch below.
            SectionReduction::AuthorsL2 => (residual_sq * t.limit_mask.clone()).sum(),
        };
        // max(F + μ, 0) where the scan says the point is inside.
        let interior = match &t.interior_mask {
            None => Tensor::zeros([1], &o.sdf.device()),
            Some((mask, margin)) => {
                (relu(ff + margin.clone()) * mask.clone()).sum() / mask.clone().sum().clamp_min(1.0)
            }
        };
        // max(−f_n, 0) where part n is beyond its support.
        let support = match &t.support_mask {
            None => Tensor::zeros([1], &o.sdf.device()),
            Some(mask) => (relu(pff.neg()) * mask.clone())
                .sum()
                .div_scalar(f.max(1) as f32),
        };
        let terms = [
            recon_sdf,
            recon_normal,
            unit,
            unit_parts,
            limit,
            section,
            perimeter,
            perimeter_parts,
            interior,
            support,
        ];
        sums = Some(match sums {
            None => terms,
            Some(acc) => {
                let mut it = terms.into_iter();
                acc.map(|a| a + it.next().expect("one per term"))
            }
        });
    }
    let sums = sums.expect("at least one frame");
    let section_sum = sums[SECTION].clone();
    let mut batch = sums.map(|t| t.div_scalar(frames));
    if cfg.section_reduction == SectionReduction::AuthorsL2 {
        // One L2 norm over the whole batch: its root is taken in `assemble`.
        batch[SECTION] = section_sum;
    }
    assemble(cfg, batch)
}

/// The terms from the fused op's `[TERMS]` output ([`crate::fused_losses`]).
pub fn from_terms(cfg: &LossConfig, terms: Tensor<1>) -> LossTerms {
    assemble(cfg, std::array::from_fn(|k| terms.clone().narrow(0, k, 1)))
}

/// The batch's terms, each the mean over its frames (`section` with
/// [`SectionReduction::AuthorsL2`]: the batch's sum of squares), in
/// [`TERM_NAMES`] order without `total` → every term and the weighted total.
fn assemble(cfg: &LossConfig, batch: [Tensor<1>; TERM_COUNT - 1]) -> LossTerms {
    let [
        recon_sdf,
        recon_normal,
        unit,
        unit_parts,
        limit,
        section,
        perimeter,
        perimeter_parts,
        interior,
        support,
    ] = batch;
    let section = match cfg.section_reduction {
        SectionReduction::Mean => section,
        SectionReduction::AuthorsL2 => section.add_scalar(1e-12).sqrt(),
    };
    let mut total = recon_sdf.clone() + recon_normal.clone().mul_scalar(cfg.normal_weight);
    if cfg.unit > 0.0 {
        let mut u = unit.clone();
        if cfg.unit_per_part {
            u = u + unit_parts.clone();
        }
        total = total + u.mul_scalar(cfg.unit);
    }
    if cfg.limit > 0.0 {
        total = total + limit.clone().mul_scalar(cfg.limit);
    }
    if cfg.section > 0.0 {
        total = total + section.clone().mul_scalar(cfg.section);
    }
    if cfg.perimeter > 0.0 {
        let mut p = perimeter.clone();
        if cfg.perimeter_per_part {
            p = p + perimeter_parts.clone();
        }
        total = total + p.mul_scalar(cfg.perimeter);
    }
    if cfg.interior > 0.0 {
        total = total + interior.clone().mul_scalar(cfg.interior);
    }
    if cfg.support > 0.0 {
        total = total + support.clone().mul_scalar(cfg.support);
    }
    LossTerms {
        total,
        recon_sdf,
        recon_normal,
        unit,
        unit_parts,
        limit,
        section,
        perimeter,
        perimeter_parts,
        interior,
        support,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    fn t2(v: Vec<f32>, s: [usize; 2], d: &Device) -> Tensor<2> {
        Tensor::from_data(TensorData::new(v, s), d)
    }

    /// One frame whose limit gradients differ from the section normals by
    /// known residuals: norms 3 and 4 at the two real limit points.
    fn frame(d: &Device) -> (FrameOutput, FrameTargets) {
        let zero = |n: usize| t2(vec![0.0; n], [1, n], d);
        let v3 = |n: usize| V3 {
            x: zero(n),
            y: zero(n),
            z: zero(n),
        };
        let limit_grad = Tensor::<3>::from_data(
            TensorData::new(vec![3.0, 0.0, 0.0, 0.0, 4.0, 0.0, 9.0, 9.0, 9.0], [1, 3, 3]),
            d,
        );
        let out = FrameOutput {
            part_sdf: zero(4),
            part_grad: v3(4),
            sdf: zero(4),
            grad: v3(4),
            limit_sdf: t2(vec![0.5, -0.25, 7.0], [1, 3], d),
            limit_grad,
        };
        let targets = FrameTargets {
            normals: v3(2),
            surface: 2,
            free: 2,
            limit_mask: t2(vec![1.0, 1.0, 0.0], [1, 3], d),
            section_normals: Tensor::zeros([1, 3, 3], d),
            surface_owner: None,
            interior_mask: None,
            support_mask: None,
        };
        (out, targets)
    }

    fn value(t: &Tensor<1>) -> f32 {
        t.clone().into_scalar::<f32>()
    }

    #[test]
    fn support_term_sums_the_inside_of_parts_beyond_their_support() {
        let d = Device::flex();
        let (mut o, mut t) = frame(&d);
        // One part, rows [2 surface | 2 free]; f = −0.1 and +0.2 at the free rows.
        o.part_sdf = t2(vec![0.0, 0.0, -0.1, 0.2], [1, 4], &d);
        let on = LossConfig {
            support: 3.0,
            ..Default::default()
        };
        let off = losses(&on, std::slice::from_ref(&o), std::slice::from_ref(&t));
        assert_eq!(value(&off.support), 0.0);
        // Both free rows beyond the support: 0.1 (inside) + 0 (outside), per free row.
        t.support_mask = Some(t2(vec![1.0, 1.0], [1, 2], &d));
        let on_both = losses(&on, std::slice::from_ref(&o), std::slice::from_ref(&t));
        assert!((value(&on_both.support) - 0.05).abs() < 1e-6);
        assert!((value(&on_both.total) - value(&off.total) - 3.0 * 0.05).abs() < 1e-5);
        // The inside row within the support: nothing.
        t.support_mask = Some(t2(vec![0.0, 1.0], [1, 2], &d));
        assert_eq!(value(&losses(&on, &[o], &[t]).support), 0.0);
    }

    #[test]
    fn interior_term_is_the_mean_positive_part_of_f_at_hinted_rows() {
        let d = Device::flex();
        let (mut o, mut t) = frame(&d);
        // Rows: 2 surface, then free rows with F = +0.3 and −0.2.
        o.sdf = t2(vec![0.0, 0.0, 0.3, -0.2], [1, 4], &d);
        let on = LossConfig {
            interior: 2.0,
            ..Default::default()
        };
        // No mask (off): the term is 0 and the total has no share of it.
        let off = losses(&on, std::slice::from_ref(&o), std::slice::from_ref(&t));
        assert_eq!(value(&off.interior), 0.0);
        let zero = t2(vec![0.0, 0.0], [1, 2], &d);
        // Both rows hinted, no margin: (0.3 + 0) / 2.
        t.interior_mask = Some((t2(vec![1.0, 1.0], [1, 2], &d), zero.clone()));
        let both = losses(&on, std::slice::from_ref(&o), std::slice::from_ref(&t));
        assert!((value(&both.interior) - 0.15).abs() < 1e-6);
        assert!((value(&both.total) - value(&off.total) - 2.0 * 0.15).abs() < 1e-5);
        // Only the negative row hinted: nothing to push without a margin,
        // 0.05 with a margin of 0.25 (F = −0.2 must be ≤ −0.25).
        t.interior_mask = Some((t2(vec![0.0, 1.0], [1, 2], &d), zero.clone()));
        let neg = losses(&on, &[o.clone()], &[t.clone()]);
        assert_eq!(value(&neg.interior), 0.0);
        t.interior_mask = Some((
            t2(vec![0.0, 1.0], [1, 2], &d),
            t2(vec![0.0, 0.25], [1, 2], &d),
        ));
        let deep = losses(&on, &[o.clone()], &[t.clone()]);
        assert!((value(&deep.interior) - 0.05).abs() < 1e-6);
        // No hinted row at all: 0, not NaN.
        t.interior_mask = Some((zero.clone(), zero));
        assert_eq!(value(&losses(&on, &[o], &[t]).interior), 0.0);
    }

    #[test]
    fn limit_and_section_terms_and_both_reductions() {
        assert_eq!(TERM_NAMES[SECTION + 1], "section");
        let d = Device::flex();
        let (o, t) = frame(&d);
        let mean = losses(
            &LossConfig::default(),
            &[o.clone(), o.clone()],
            &[t.clone(), t.clone()],
        );
        // Masked: the padding slot (values 7 and 9) is ignored.
        assert!((value(&mean.limit) - 0.375).abs() < 1e-6);
        assert!((value(&mean.section) - 3.5).abs() < 1e-5);
        let cfg = LossConfig {
            section_reduction: SectionReduction::AuthorsL2,
            ..Default::default()
        };
        let l2 = losses(&cfg, &[o.clone(), o], &[t.clone(), t]);
        // One L2 norm over all residuals of the batch: sqrt(2 · (9 + 16)).
        assert!((value(&l2.section) - 50f32.sqrt()).abs() < 1e-4);
        // Weights: total includes λ_sec · section.
        let no_sec = LossConfig {
            section: 0.0,
            ..Default::default()
        };
        let (o, t) = frame(&d);
        let a = value(&losses(&no_sec, std::slice::from_ref(&o), std::slice::from_ref(&t)).total);
        let b = value(&losses(&LossConfig::default(), &[o], &[t]).total);
        assert!((b - a - 0.01 * 3.5).abs() < 1e-5, "{a} {b}");
    }
}
