//! The soft union of the parts (paper Eq. 4) and every loss term of
//! [`crate::losses`] as one fused op with a hand-written backward, on the
//! CPU (burn-flex). The composite of burn ops (`net::soft_union`, then
//! `losses::losses`) is its reference: it builds about forty `[P, B]`
//! tensors a frame and autodiff keeps them; this op reads the fused MLP's
//! and the APS op's packed outputs directly, keeps nothing but its inputs
//! and recomputes each row in the backward.
//!
//! Inputs (row-major f32):
//! - `mlp [P, M, 4]`: f_n and ∂f_n/∂x̄ (part-local) at every row of the
//!   batch, each frame's B points then its G limit points
//!   ([`crate::fused`]);
//! - `jac [P, ΣB, 12]`: x̄ then the columns ∂x̄/∂x_k for the world
//!   directions k ([`crate::fused_aps`] layout); only the columns are read;
//! - a [`LossPlan`]: each frame's rows and targets (data, not tracked).
//!
//! Per row: world part gradients `g_n = Σ_i (∂f_n/∂x̄_i) ∂x̄_i/∂x`,
//! `s = softmax(−k f)`, `F = Σ s_n f_n`, `c_n = s_n (1 − k (f_n − F))`,
//! `∇F = Σ c_n g_n`. The backward of the union, with `h_n = ∇̄F · g_n`,
//! `H_c = Σ c_n h_n`, `H_s = Σ s_n h_n`:
//! `f̄_n = F̄ c_n + k (s_n H_c + c_n H_s − (c_n + s_n) h_n)`, `ḡ_n = c_n ∇̄F`.
//!
//! Output `[TERMS]`: the ten unweighted terms in [`crate::losses::TERM_NAMES`]
//! order without `total`, each the mean over the frames of its per-frame
//! value, except `section` with [`SectionReduction::AuthorsL2`], which is
//! the batch's sum of squares (its root is taken outside, as in the
//! composite).

use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::tensor::{Tensor, TensorData};
use rayon::prelude::*;

use crate::fused::host_floats;
use crate::fused_aps::OUT_FLOATS as JAC_FLOATS;
use crate::losses::{FrameTargets, LossConfig, SectionReduction, TERM_COUNT};

/// Terms the op returns: every [`crate::losses::LossTerms`] term but `total`.
pub const TERMS: usize = TERM_COUNT - 1;
/// Floats per part and row of the MLP output: f and ∂f/∂x̄.
const MLP_FLOATS: usize = 4;
/// Rows per parallel task.
const CHUNK_ROWS: usize = 256;
/// Inside the square roots of the norms, as in the composite.
const NORM_FLOOR: f64 = 1e-12;

/// One frame's rows and targets on the host.
#[derive(Debug, Clone)]
pub struct FrameData {
    /// S, the surface rows.
    pub surface: usize,
    /// Near + uniform rows after the surface rows.
    pub free: usize,
    /// The frame's first row in `mlp` (its points, then its G limit rows).
    pub mlp_row: usize,
    /// The frame's first row in `jac`.
    pub jac_row: usize,
    /// Surface normals `[S, 3]` (world).
    pub normals: Vec<f32>,
    /// 1 where part n has its k-th limit point `[P, G]`.
    pub limit_mask: Vec<f32>,
    /// Section normals, part-local `[P, G, 3]`.
    pub section_normals: Vec<f32>,
    /// Nearest-bone owner mask `[P, S]` ([`crate::losses::ReconParts::NearestBone`]).
    pub owner: Option<Vec<f32>>,
    /// Interior mask and margin μ (metres) per free row, each `[free]`.
    pub interior: Option<(Vec<f32>, Vec<f32>)>,
    /// Beyond-support mask `[P, free]`.
    pub support: Option<Vec<f32>>,
}

impl FrameData {
    /// The surface normal at surface row r.
    fn normal(&self, r: usize) -> V {
        std::array::from_fn(|i| self.normals[3 * r + i] as f64)
    }
}

/// Everything the op needs besides its two tracked inputs.
#[derive(Debug, Clone)]
pub struct LossPlan {
    /// P, the number of parts.
    pub parts: usize,
    /// G, limit points per part (padded).
    pub groups: usize,
    /// M, rows of `mlp`.
    pub mlp_rows: usize,
    /// ΣB, rows of `jac`.
    pub jac_rows: usize,
    /// k of the soft union, per metre.
    pub union_k: f32,
    /// β of the perimeter's sigmoid, per metre.
    pub perimeter_beta: f32,
    /// One L2 norm over the batch's section residuals (else their mean).
    pub section_l2: bool,
    /// The frames, in row order.
    pub frames: Vec<FrameData>,
}

fn host<const D: usize>(t: &Tensor<D>) -> Vec<f32> {
    crate::net::to_vec(t.clone())
}

/// Rows of the fused MLP's output `[P, M, 4]` whose ∂f_n/∂x̄ only the soft
/// union reads, with when a part's share is negligible there, so that the
/// CPU kernel's forward can leave out that part's reverse sweep
/// ([`crate::fused_kernel::forward_with`]). These are the surface rows of
/// frames without a nearest-bone owner: their terms read F and
/// ∇F = Σ c_n g_n alone, and the backward's `f̄_n` reads g_n through
/// `s_n h_n` and `c_n h_n` alone.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UnionRows {
    /// Ranges of the M rows, sorted and disjoint.
    pub ranges: Vec<std::ops::Range<usize>>,
    /// k of the soft union, per metre.
    pub union_k: f32,
    /// ε, a fraction ([`UnionRows::negligible_share`]); 0: exactly zero
    /// weights only.
    pub negligible: f32,
}

impl UnionRows {
    /// The union-only rows of `plan`'s frames: each frame's surface rows
    /// unless it has a nearest-bone owner (whose terms read every owned
    /// part's g). `negligible` as in [`UnionRows::negligible`].
    pub fn of(plan: &LossPlan, negligible: f32) -> UnionRows {
        UnionRows {
            ranges: plan
                .frames
                .iter()
                .filter(|f| f.owner.is_none() && f.surface > 0)
                .map(|f| f.mlp_row..f.mlp_row + f.surface)
                .collect(),
            union_k: plan.union_k,
            negligible,
        }
    }

    /// Whether a part with value `f` at a row whose smallest part value is
    /// `f_min` has a negligible share of the union's gradient there: with
    /// x = k (f − f_min), its weight is s = e^(−x)/Z and its coefficient
    /// |c| = s |1 − k (f − F)| ≤ e^(−x) (1 + x)/Z, while the nearest part's
    /// is at least 1/Z; negligible when e^(−x) (1 + x) ≤ ε, its
    /// c · g then below f32's rounding of the nearest part's for ε = 2⁻²⁴
    /// (x ≥ 19.5: 97 mm above the nearest part at k = 200 per metre).
    /// e^(−x) is the union's own unnormalised weight, so with ε = 0 only
    /// parts whose weight is exactly zero are negligible
    /// (x > [`WEIGHT_CUTOFF`]): then c = s = 0 and g is not read at all.
    /// NaN (and an infinite x) is never negligible.
    pub fn negligible_share(&self, f: f32, f_min: f32) -> bool {
        let x = self.union_k as f64 * (f as f64 - f_min as f64);
        unnormalised_weight(x) * (1.0 + x) <= self.negligible as f64
    }
}

impl LossPlan {
    /// The plan of a batch whose frames have `sizes[i]` points each, laid
    /// out as the fused MLP's rows (points, then `groups` limit rows, per
    /// frame) and as `jac`'s (points only).
    pub fn new(
        cfg: &LossConfig,
        union_k: f32,
        parts: usize,
        groups: usize,
        targets: &[FrameTargets],
    ) -> LossPlan {
        let mut frames = Vec::with_capacity(targets.len());
        let (mut mlp_row, mut jac_row) = (0, 0);
        for t in targets {
            let b = t.surface + t.free;
            let [nx, ny, nz] = [&t.normals.x, &t.normals.y, &t.normals.z].map(host::<2>);
            let normals = (0..t.surface).flat_map(|s| [nx[s], ny[s], nz[s]]).collect();
            let section_normals = host(&t.section_normals);
            frames.push(FrameData {
                surface: t.surface,
                free: t.free,
                mlp_row,
                jac_row,
                normals,
                limit_mask: host(&t.limit_mask),
                section_normals,
                owner: t.surface_owner.as_ref().map(host::<2>),
                interior: t.interior_mask.as_ref().map(|(m, mu)| (host(m), host(mu))),
                support: t.support_mask.as_ref().map(host::<2>),
            });
            mlp_row += b + groups;
            jac_row += b;
        }
        LossPlan {
            parts,
            groups,
            mlp_rows: mlp_row,
            jac_rows: jac_row,
            union_k,
            perimeter_beta: cfg.perimeter_beta,
            section_l2: cfg.section_reduction == SectionReduction::AuthorsL2,
            frames,
        }
    }

    fn check(&self, mlp: &[f32], jac: &[f32]) {
        assert_eq!(
            mlp.len(),
            self.parts * self.mlp_rows * MLP_FLOATS,
            "fused losses: mlp is not [P, M, 4]"
        );
        assert_eq!(
            jac.len(),
            self.parts * self.jac_rows * JAC_FLOATS,
            "fused losses: jac is not [P, ΣB, 12]"
        );
        for f in &self.frames {
            assert_eq!(f.normals.len(), 3 * f.surface, "fused losses: normals");
            assert_eq!(f.limit_mask.len(), self.parts * self.groups);
            assert_eq!(f.section_normals.len(), 3 * self.parts * self.groups);
        }
    }
}

type V = [f64; 3];

fn dot(a: V, b: V) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm(v: V) -> f64 {
    (dot(v, v) + NORM_FLOOR).sqrt()
}

fn sub(a: V, b: V) -> V {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn scaled(a: V, s: f64) -> V {
    [a[0] * s, a[1] * s, a[2] * s]
}

fn add_to(acc: &mut V, a: V, s: f64) {
    acc[0] += a[0] * s;
    acc[1] += a[1] * s;
    acc[2] += a[2] * s;
}

/// The sign as burn's `abs` differentiates it: 0 at 0.
fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// (σ'(x))² with σ(x) = 1/(1 + e^(−βx)), and its derivative in x.
fn slope_sq(x: f64, beta: f64) -> (f64, f64) {
    let s = 1.0 / (1.0 + (-beta * x).exp());
    let q = s * (1.0 - s);
    (
        beta * beta * q * q,
        2.0 * beta * beta * beta * q * q * (1.0 - 2.0 * s),
    )
}

/// One part at one row: f, ∂f/∂x̄, the Jacobian columns and g = ∇ₓ f (world).
#[derive(Debug, Clone, Copy, Default)]
struct PartRow {
    f: f64,
    gc: V,
    /// `d[k]` = ∂x̄/∂x_k.
    d: [V; 3],
    g: V,
}

impl LossPlan {
    fn part_row(
        &self,
        mlp: &[f32],
        jac: &[f32],
        n: usize,
        mlp_row: usize,
        jac_row: usize,
    ) -> PartRow {
        let m = &mlp[(n * self.mlp_rows + mlp_row) * MLP_FLOATS..][..MLP_FLOATS];
        let j = &jac[(n * self.jac_rows + jac_row) * JAC_FLOATS..][..JAC_FLOATS];
        let gc = [m[1] as f64, m[2] as f64, m[3] as f64];
        let d: [V; 3] = std::array::from_fn(|k| std::array::from_fn(|i| j[3 + 3 * k + i] as f64));
        PartRow {
            f: m[0] as f64,
            gc,
            d,
            g: [dot(gc, d[0]), dot(gc, d[1]), dot(gc, d[2])],
        }
    }
}

/// The soft union at one row, from every part's f and g.
#[derive(Debug, Clone, Copy)]
struct Union {
    f_min: f64,
    /// Σ exp(−k (f_n − f_min)).
    z: f64,
    value: f64,
    grad: V,
}

/// k (f_n − f_min) beyond which e^(−k (f_n − f_min)) is below f32's
/// smallest normal number, −ln(`f32::MIN_POSITIVE`): such a part's union
/// weight is exactly zero, as in the composite's f32 softmax with
/// subnormals flushed (training flushes them, `crate::runtime`). Its
/// gradient at a surface row is then exactly zero, and the MLP kernel's
/// backward skips the row.
const WEIGHT_CUTOFF: f64 = 87.336_544_750_553_1;

/// e^(−e) for e = k (f_n − f_min) ≥ 0, zero beyond [`WEIGHT_CUTOFF`].
fn unnormalised_weight(e: f64) -> f64 {
    if e > WEIGHT_CUTOFF { 0.0 } else { (-e).exp() }
}

impl Union {
    fn weight(&self, k: f64, f: f64) -> f64 {
        unnormalised_weight(k * (f - self.f_min)) / self.z
    }
    fn coef(&self, k: f64, f: f64, s: f64) -> f64 {
        s * (1.0 - k * (f - self.value))
    }
    fn of(rows: &[PartRow], k: f64) -> Union {
        let f_min = rows.iter().map(|r| r.f).fold(f64::INFINITY, f64::min);
        let mut u = Union {
            f_min,
            z: 0.0,
            value: 0.0,
            grad: [0.0; 3],
        };
        u.z = rows
            .iter()
            .map(|r| unnormalised_weight(k * (r.f - f_min)))
            .sum();
        u.value = rows.iter().map(|r| u.weight(k, r.f) * r.f).sum();
        let mut g = [0.0; 3];
        for r in rows {
            let s = u.weight(k, r.f);
            add_to(&mut g, r.g, u.coef(k, r.f, s));
        }
        u.grad = g;
        u
    }
}

/// Per-frame sums of the row terms (before their normalisation).
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    recon_sdf: f64,
    recon_normal: f64,
    unit: f64,
    unit_parts: f64,
    perimeter: f64,
    perimeter_parts: f64,
    interior: f64,
    interior_rows: f64,
    support: f64,
}

impl Sums {
    fn add(mut self, o: Sums) -> Sums {
        self.recon_sdf += o.recon_sdf;
        self.recon_normal += o.recon_normal;
        self.unit += o.unit;
        self.unit_parts += o.unit_parts;
        self.perimeter += o.perimeter;
        self.perimeter_parts += o.perimeter_parts;
        self.interior += o.interior;
        self.interior_rows += o.interior_rows;
        self.support += o.support;
        self
    }
}

/// Each term's factor from its per-frame sum to the op's output.
#[derive(Debug, Clone, Copy)]
struct Scales {
    recon: f64,
    unit: f64,
    parts_free: f64,
    interior: f64,
    support: f64,
    limit: f64,
    section: f64,
}

impl LossPlan {
    fn scales(&self, f: &FrameData, interior_rows: f64) -> Scales {
        let frames = self.frames.len() as f64;
        let count: f64 = f.limit_mask.iter().map(|&m| m as f64).sum();
        let (s, free, p) = (f.surface as f64, f.free as f64, self.parts as f64);
        Scales {
            recon: 1.0 / (s * frames),
            unit: 1.0 / (free * frames),
            parts_free: 1.0 / (p * free * frames),
            interior: 1.0 / (interior_rows.max(1.0) * frames),
            support: 1.0 / ((f.free.max(1) as f64) * frames),
            limit: 1.0 / (count * frames),
            section: if self.section_l2 {
                1.0
            } else {
                1.0 / (count * frames)
            },
        }
    }

    fn interior_rows(f: &FrameData) -> f64 {
        f.interior
            .as_ref()
            .map_or(0.0, |(m, _)| m.iter().map(|&v| v as f64).sum())
    }

    /// The frame's row terms over rows `rows` (surface rows first).
    fn row_sums(
        &self,
        mlp: &[f32],
        jac: &[f32],
        f: &FrameData,
        rows: std::ops::Range<usize>,
    ) -> Sums {
        let k = self.union_k as f64;
        let beta = self.perimeter_beta as f64;
        let mut parts = vec![PartRow::default(); self.parts];
        let mut sums = Sums::default();
        for r in rows {
            self.load_row(mlp, jac, f, r, &mut parts);
            let u = Union::of(&parts, k);
            if r < f.surface {
                let nrm = f.normal(r);
                match &f.owner {
                    None => {
                        sums.recon_sdf += u.value.abs();
                        sums.recon_normal += norm(sub(u.grad, nrm));
                    }
                    Some(owner) => {
                        for (n, pr) in parts.iter().enumerate() {
                            let o = owner[n * f.surface + r] as f64;
                            sums.recon_sdf += o * pr.f.abs();
                            sums.recon_normal += o * norm(sub(pr.g, nrm));
                        }
                    }
                }
                continue;
            }
            let j = r - f.surface;
            sums.unit += (norm(u.grad) - 1.0).powi(2);
            sums.perimeter += slope_sq(u.value, beta).0 * dot(u.grad, u.grad);
            for (n, pr) in parts.iter().enumerate() {
                sums.unit_parts += (norm(pr.g) - 1.0).powi(2);
                sums.perimeter_parts += slope_sq(pr.f, beta).0 * dot(pr.g, pr.g);
                if let Some(mask) = &f.support {
                    sums.support += mask[n * f.free + j] as f64 * (-pr.f).max(0.0);
                }
            }
            if let Some((mask, margin)) = &f.interior {
                sums.interior += mask[j] as f64 * (u.value + margin[j] as f64).max(0.0);
            }
        }
        sums
    }

    /// Part n's j-th limit row: its mask, f and the residual ∂f/∂x̄ − section
    /// normal (part-local).
    fn limit_row(&self, mlp: &[f32], f: &FrameData, n: usize, j: usize) -> (f64, f64, V) {
        let row = f.mlp_row + f.surface + f.free + j;
        let m = &mlp[(n * self.mlp_rows + row) * MLP_FLOATS..][..MLP_FLOATS];
        let sn = &f.section_normals[(n * self.groups + j) * 3..][..3];
        (
            f.limit_mask[n * self.groups + j] as f64,
            m[0] as f64,
            std::array::from_fn(|i| m[1 + i] as f64 - sn[i] as f64),
        )
    }

    /// Every part's values at row r of frame f, into `parts`.
    fn load_row(&self, mlp: &[f32], jac: &[f32], f: &FrameData, r: usize, parts: &mut [PartRow]) {
        for (n, pr) in parts.iter_mut().enumerate() {
            *pr = self.part_row(mlp, jac, n, f.mlp_row + r, f.jac_row + r);
        }
    }

    /// Σ |f| and the section residuals over the frame's limit rows.
    fn limit_sums(&self, mlp: &[f32], f: &FrameData) -> (f64, f64) {
        let (mut limit, mut section) = (0.0, 0.0);
        for n in 0..self.parts {
            for j in 0..self.groups {
                let (mask, value, res) = self.limit_row(mlp, f, n, j);
                limit += mask * value.abs();
                section += mask
                    * if self.section_l2 {
                        dot(res, res)
                    } else {
                        norm(res)
                    };
            }
        }
        (limit, section)
    }
}

fn chunks(rows: usize) -> Vec<std::ops::Range<usize>> {
    (0..rows.div_ceil(CHUNK_ROWS))
        .map(|c| c * CHUNK_ROWS..((c + 1) * CHUNK_ROWS).min(rows))
        .collect()
}

/// The op's forward: the [`TERMS`] terms (module documentation).
pub fn forward(plan: &LossPlan, mlp: &[f32], jac: &[f32]) -> [f32; TERMS] {
    forward_f64(plan, mlp, jac).map(|v| v as f32)
}

/// [`forward`] before its rounding to f32.
fn forward_f64(plan: &LossPlan, mlp: &[f32], jac: &[f32]) -> [f64; TERMS] {
    plan.check(mlp, jac);
    let mut out = [0.0f64; TERMS];
    for f in &plan.frames {
        // Each chunk's sums in parallel, added in chunk order: rayon's
        // `reduce` associates as its work splits, which depends on the
        // threads and on what else runs, and moved the f32 terms by an ulp
        // from one call to the next.
        let sums = chunks(f.surface + f.free)
            .into_par_iter()
            .map(|rows| plan.row_sums(mlp, jac, f, rows))
            .collect::<Vec<_>>()
            .into_iter()
            .fold(Sums::default(), Sums::add);
        let (limit, section) = plan.limit_sums(mlp, f);
        let sc = plan.scales(f, LossPlan::interior_rows(f));
        let terms = [
            sums.recon_sdf * sc.recon,
            sums.recon_normal * sc.recon,
            sums.unit * sc.unit,
            sums.unit_parts * sc.parts_free,
            limit * sc.limit,
            section * sc.section,
            sums.perimeter * sc.unit,
            sums.perimeter_parts * sc.parts_free,
            if f.interior.is_some() {
                sums.interior * sc.interior
            } else {
                0.0
            },
            if f.support.is_some() {
                sums.support * sc.support
            } else {
                0.0
            },
        ];
        for (o, t) in out.iter_mut().zip(terms) {
            *o += t;
        }
    }
    out
}

/// Per-row adjoints of the union's value and gradient, and the sums the
/// union's backward needs: ∇̄F, F̄, H_c, H_s.
#[derive(Debug, Clone, Copy, Default)]
struct RowAdjoint {
    value: f64,
    grad: V,
    h_c: f64,
    h_s: f64,
}

/// Weights of each term's rows: the upstream gradient times its scale.
#[derive(Debug, Clone, Copy)]
struct Weights {
    recon_sdf: f64,
    recon_normal: f64,
    unit: f64,
    unit_parts: f64,
    limit: f64,
    section: f64,
    perimeter: f64,
    perimeter_parts: f64,
    interior: f64,
    support: f64,
}

impl Weights {
    fn of(up: &[f32; TERMS], sc: Scales) -> Weights {
        let u = up.map(|v| v as f64);
        Weights {
            recon_sdf: u[0] * sc.recon,
            recon_normal: u[1] * sc.recon,
            unit: u[2] * sc.unit,
            unit_parts: u[3] * sc.parts_free,
            limit: u[4] * sc.limit,
            section: u[5] * sc.section,
            perimeter: u[6] * sc.unit,
            perimeter_parts: u[7] * sc.parts_free,
            interior: u[8] * sc.interior,
            support: u[9] * sc.support,
        }
    }
}

impl LossPlan {
    /// F̄ and ∇̄F at row r from the union terms, with H_c and H_s.
    fn row_adjoint(
        &self,
        f: &FrameData,
        w: &Weights,
        parts: &[PartRow],
        u: &Union,
        r: usize,
    ) -> RowAdjoint {
        let k = self.union_k as f64;
        let beta = self.perimeter_beta as f64;
        let mut a = RowAdjoint::default();
        if r < f.surface {
            if f.owner.is_some() {
                return a;
            }
            let nrm = f.normal(r);
            a.value = w.recon_sdf * sign(u.value);
            let d = sub(u.grad, nrm);
            a.grad = scaled(d, w.recon_normal / norm(d));
        } else {
            let j = r - f.surface;
            let gn = norm(u.grad);
            a.grad = scaled(u.grad, w.unit * 2.0 * (gn - 1.0) / gn);
            let (sl, dsl) = slope_sq(u.value, beta);
            add_to(&mut a.grad, u.grad, w.perimeter * sl * 2.0);
            a.value = w.perimeter * dot(u.grad, u.grad) * dsl;
            if let Some((mask, margin)) = &f.interior
                && u.value + margin[j] as f64 > 0.0
            {
                a.value += w.interior * mask[j] as f64;
            }
        }
        for p in parts {
            let s = u.weight(k, p.f);
            let c = u.coef(k, p.f, s);
            let h = dot(a.grad, p.g);
            a.h_c += c * h;
            a.h_s += s * h;
        }
        a
    }

    /// (f̄, ∂̄f/∂x̄, ∂̄x̄/∂x) of part `n` at row r.
    #[allow(clippy::too_many_arguments)]
    fn part_adjoint(
        &self,
        f: &FrameData,
        w: &Weights,
        u: &Union,
        a: &RowAdjoint,
        p: &PartRow,
        n: usize,
        r: usize,
    ) -> (f64, V, [V; 3]) {
        let k = self.union_k as f64;
        let beta = self.perimeter_beta as f64;
        let s = u.weight(k, p.f);
        let c = u.coef(k, p.f, s);
        let h = dot(a.grad, p.g);
        let mut fbar = a.value * c + k * (s * a.h_c + c * a.h_s - (c + s) * h);
        let mut gbar = scaled(a.grad, c);
        if r < f.surface {
            if let Some(owner) = &f.owner {
                let o = owner[n * f.surface + r] as f64;
                let nrm = f.normal(r);
                fbar += w.recon_sdf * o * sign(p.f);
                let d = sub(p.g, nrm);
                add_to(&mut gbar, d, w.recon_normal * o / norm(d));
            }
        } else {
            let j = r - f.surface;
            let gn = norm(p.g);
            add_to(&mut gbar, p.g, w.unit_parts * 2.0 * (gn - 1.0) / gn);
            let (sl, dsl) = slope_sq(p.f, beta);
            add_to(&mut gbar, p.g, w.perimeter_parts * sl * 2.0);
            fbar += w.perimeter_parts * dot(p.g, p.g) * dsl;
            if let Some(mask) = &f.support
                && p.f < 0.0
            {
                fbar -= w.support * mask[n * f.free + j] as f64;
            }
        }
        // g_k = Σ_i gc_i d_k,i
        let gcbar = std::array::from_fn(|i| (0..3).map(|kk| gbar[kk] * p.d[kk][i]).sum());
        let dbar = std::array::from_fn(|kk| scaled(p.gc, gbar[kk]));
        (fbar, gcbar, dbar)
    }
}

/// The op's backward: gradients `[P, M, 4]` and `[P, ΣB, 12]` (zero in the
/// x̄ columns) of Σ_t up_t · term_t.
pub fn backward(
    plan: &LossPlan,
    mlp: &[f32],
    jac: &[f32],
    up: &[f32; TERMS],
) -> (Vec<f32>, Vec<f32>) {
    plan.check(mlp, jac);
    let p_count = plan.parts;
    let k = plan.union_k as f64;
    let mut mlp_grad = vec![0.0f32; mlp.len()];
    let mut jac_grad = vec![0.0f32; jac.len()];
    for f in &plan.frames {
        let b = f.surface + f.free;
        let w = Weights::of(up, plan.scales(f, LossPlan::interior_rows(f)));
        // Pass 1, over rows: the union and its adjoints at every row.
        let rows: Vec<(Union, RowAdjoint)> = chunks(b)
            .into_par_iter()
            .flat_map_iter(|range| {
                let mut parts = vec![PartRow::default(); p_count];
                range
                    .map(|r| {
                        plan.load_row(mlp, jac, f, r, &mut parts);
                        let u = Union::of(&parts, k);
                        (u, plan.row_adjoint(f, &w, &parts, &u, r))
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        // Pass 2, over parts: each part's rows of both gradients.
        mlp_grad
            .par_chunks_mut(plan.mlp_rows * MLP_FLOATS)
            .zip(jac_grad.par_chunks_mut(plan.jac_rows * JAC_FLOATS))
            .enumerate()
            .for_each(|(n, (mg, jg))| {
                for (r, (u, a)) in rows.iter().enumerate() {
                    let p = plan.part_row(mlp, jac, n, f.mlp_row + r, f.jac_row + r);
                    let (fbar, gcbar, dbar) = plan.part_adjoint(f, &w, u, a, &p, n, r);
                    let m = &mut mg[(f.mlp_row + r) * MLP_FLOATS..][..MLP_FLOATS];
                    m[0] = fbar as f32;
                    for i in 0..3 {
                        m[1 + i] = gcbar[i] as f32;
                    }
                    let jr = &mut jg[(f.jac_row + r) * JAC_FLOATS..][..JAC_FLOATS];
                    for (kk, col) in dbar.iter().enumerate() {
                        for i in 0..3 {
                            jr[3 + 3 * kk + i] = col[i] as f32;
                        }
                    }
                }
                // The limit rows: |f| and the section residual, part-local.
                for j in 0..plan.groups {
                    let (mask, value, res) = plan.limit_row(mlp, f, n, j);
                    let scale = if plan.section_l2 {
                        2.0
                    } else {
                        1.0 / norm(res)
                    };
                    let out = &mut mg[(f.mlp_row + b + j) * MLP_FLOATS..][..MLP_FLOATS];
                    out[0] = (w.limit * mask * sign(value)) as f32;
                    for i in 0..3 {
                        out[1 + i] = (w.section * mask * scale * res[i]) as f32;
                    }
                }
            });
    }
    (mlp_grad, jac_grad)
}

/// The soft union and the losses, on the CPU backend only (the Cube
/// backends use the composite in [`crate::net`] and [`crate::losses`]).
#[backend_extension(Flex, Autodiff)]
pub trait FusedLossBackend: Backend {
    /// `mlp [P, M, 4]`, `jac [P, ΣB, 12]` → the terms `[TERMS]` (module
    /// documentation).
    fn fused_losses(
        mlp: FloatTensor<Self>,
        jac: FloatTensor<Self>,
        plan: Arc<LossPlan>,
    ) -> FloatTensor<Self>;

    /// Gradients with respect to `mlp` and `jac`, given the loss gradient
    /// `[TERMS]` with respect to the terms.
    fn fused_losses_backward(
        mlp: FloatTensor<Self>,
        jac: FloatTensor<Self>,
        grad_terms: FloatTensor<Self>,
        plan: Arc<LossPlan>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>);
}

impl FusedLossBackend for Flex {
    fn fused_losses(
        mlp: FloatTensor<Self>,
        jac: FloatTensor<Self>,
        plan: Arc<LossPlan>,
    ) -> FloatTensor<Self> {
        let device = mlp.device();
        let t0 = std::time::Instant::now();
        let out = forward(&plan, &host_floats(&mlp), &host_floats(&jac));
        tracing::debug!(seconds = t0.elapsed().as_secs_f64(), "fused losses forward");
        Self::float_from_data(TensorData::new(out.to_vec(), [TERMS]), &device)
    }

    fn fused_losses_backward(
        mlp: FloatTensor<Self>,
        jac: FloatTensor<Self>,
        grad_terms: FloatTensor<Self>,
        plan: Arc<LossPlan>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        let device = mlp.device();
        let up: [f32; TERMS] = host_floats(&grad_terms)[..]
            .try_into()
            .expect("one gradient per term");
        let t0 = std::time::Instant::now();
        let (mg, jg) = backward(&plan, &host_floats(&mlp), &host_floats(&jac), &up);
        tracing::debug!(
            seconds = t0.elapsed().as_secs_f64(),
            "fused losses backward"
        );
        (
            Self::float_from_data(
                TensorData::new(mg, [plan.parts, plan.mlp_rows, MLP_FLOATS]),
                &device,
            ),
            Self::float_from_data(
                TensorData::new(jg, [plan.parts, plan.jac_rows, JAC_FLOATS]),
                &device,
            ),
        )
    }
}

#[derive(Debug)]
struct FusedLossGrad;

#[derive(Debug, Clone)]
struct LossState<B: Backend> {
    mlp: FloatTensor<B>,
    jac: FloatTensor<B>,
    plan: Arc<LossPlan>,
}

impl<B: Backend + FusedLossBackend> Backward<B, 2> for FusedLossGrad {
    type State = LossState<B>;

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad_terms = grads.consume::<B>(&ops.node);
        let s = ops.state;
        let (mg, jg) = B::fused_losses_backward(s.mlp, s.jac, grad_terms, s.plan);
        let [pm, pj] = ops.parents;
        if let Some(node) = pm {
            grads.register::<B>(node.id, mg);
        }
        if let Some(node) = pj {
            grads.register::<B>(node.id, jg);
        }
    }
}

impl<B: Backend + FusedLossBackend, C: CheckpointStrategy> FusedLossBackend for Autodiff<B, C> {
    fn fused_losses(
        mlp: FloatTensor<Self>,
        jac: FloatTensor<Self>,
        plan: Arc<LossPlan>,
    ) -> FloatTensor<Self> {
        match FusedLossGrad
            .prepare::<C>([mlp.node(), jac.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let mlp = mlp.into_primitive();
                let jac = jac.into_primitive();
                let out = B::fused_losses(mlp.clone(), jac.clone(), plan.clone());
                prep.finish(LossState { mlp, jac, plan }, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_losses(
                mlp.into_primitive(),
                jac.into_primitive(),
                plan,
            )),
        }
    }

    fn fused_losses_backward(
        _mlp: FloatTensor<Self>,
        _jac: FloatTensor<Self>,
        _grad_terms: FloatTensor<Self>,
        _plan: Arc<LossPlan>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        unreachable!(
            "the fused losses' backward runs on the inner backend; it is not differentiated again"
        )
    }
}

/// High-level call: `mlp [P, M, 4]`, `jac [P, ΣB, 12]` → the terms
/// `[TERMS]`. CPU (burn-flex) tensors only.
pub fn fused_losses(mlp: Tensor<3>, jac: Tensor<3>, plan: Arc<LossPlan>) -> Tensor<1> {
    Tensor::from_dispatch(<Dispatch as FusedLossBackend>::fused_losses(
        mlp.into_dispatch(),
        jac.into_dispatch(),
        plan,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Uniform numbers in [−1, 1) and 0/1 masks from unif-core's generator.
    struct Rng(unif_core::init::SplitMix64);
    impl Rng {
        fn new(seed: u64) -> Rng {
            Rng(unif_core::init::SplitMix64::new(seed))
        }
        fn next(&mut self) -> f32 {
            (self.0.uniform() * 2.0 - 1.0) as f32
        }
        fn mask(&mut self) -> f32 {
            if self.next() > 0.0 { 1.0 } else { 0.0 }
        }
        fn vec(&mut self, n: usize, f: impl Fn(f32) -> f32) -> Vec<f32> {
            (0..n).map(|_| f(self.next())).collect()
        }
    }

    /// Two frames of 3 parts, 2 limit points each: random f (spread so that
    /// no part dominates every row), part gradients, Jacobians and targets,
    /// with or without every optional term.
    fn case(seed: u64, optional: bool, section_l2: bool) -> (LossPlan, Vec<f32>, Vec<f32>) {
        case_of(seed, optional, section_l2, &[(4, 5), (3, 6)])
    }

    /// [`case`] with frames of (surface, free) rows `sizes`.
    fn case_of(
        seed: u64,
        optional: bool,
        section_l2: bool,
        sizes: &[(usize, usize)],
    ) -> (LossPlan, Vec<f32>, Vec<f32>) {
        let (parts, groups) = (3, 2);
        let mut rng = Rng::new(seed);
        let mut frames = Vec::new();
        let (mut mlp_row, mut jac_row) = (0, 0);
        for &(surface, free) in sizes {
            let mut owner = None;
            let mut interior = None;
            let mut support = None;
            if optional {
                // One owner per surface point.
                let mut o = vec![0.0; parts * surface];
                for s in 0..surface {
                    o[(s % parts) * surface + s] = 1.0;
                }
                owner = Some(o);
                interior = Some((
                    (0..free).map(|_| rng.mask()).collect(),
                    rng.vec(free, |v| 0.02 * (v + 1.0)),
                ));
                support = Some((0..parts * free).map(|_| rng.mask()).collect());
            }
            frames.push(FrameData {
                surface,
                free,
                mlp_row,
                jac_row,
                normals: rng.vec(3 * surface, |v| v),
                limit_mask: (0..parts * groups)
                    .map(|i| if i == 1 { 0.0 } else { 1.0 })
                    .collect(),
                section_normals: rng.vec(3 * parts * groups, |v| v),
                owner,
                interior,
                support,
            });
            mlp_row += surface + free + groups;
            jac_row += surface + free;
        }
        let plan = LossPlan {
            parts,
            groups,
            mlp_rows: mlp_row,
            jac_rows: jac_row,
            union_k: 40.0,
            perimeter_beta: 10.0,
            section_l2,
            frames,
        };
        let mlp = (0..parts * mlp_row * MLP_FLOATS)
            .map(|i| {
                let v = rng.next();
                if i % MLP_FLOATS == 0 { 0.08 * v } else { v }
            })
            .collect();
        let jac = rng.vec(parts * jac_row * JAC_FLOATS, |v| v);
        (plan, mlp, jac)
    }

    /// Σ_t up_t · term_t in f64.
    fn weighted(plan: &LossPlan, mlp: &[f32], jac: &[f32], up: &[f32; TERMS]) -> f64 {
        forward_f64(plan, mlp, jac)
            .iter()
            .zip(up)
            .map(|(t, u)| t * *u as f64)
            .sum()
    }

    /// Central differences of the weighted terms in every input float,
    /// against the backward; returns the worst error relative to the
    /// largest gradient.
    fn check_case(seed: u64, optional: bool, section_l2: bool) -> f64 {
        let (plan, mlp, jac) = case(seed, optional, section_l2);
        let mut rng = Rng::new(seed + 100);
        let up: [f32; TERMS] = std::array::from_fn(|_| rng.next() + 1.5);
        let (mg, jg) = backward(&plan, &mlp, &jac, &up);
        let fd = |which: usize, i: usize| -> f64 {
            let (mut a, mut b) = (mlp.clone(), jac.clone());
            let v = if which == 0 { &mut a } else { &mut b };
            let x = v[i];
            let h = 1e-4 * (1.0 + x.abs());
            v[i] = x + h;
            let hp = v[i] as f64 - x as f64;
            let lp = weighted(&plan, &a, &b, &up);
            let v = if which == 0 { &mut a } else { &mut b };
            v[i] = x - h;
            let hm = x as f64 - v[i] as f64;
            let lm = weighted(&plan, &a, &b, &up);
            (lp - lm) / (hp + hm)
        };
        let scale = mg
            .iter()
            .chain(&jg)
            .fold(0.0f64, |m, v| m.max(v.abs() as f64));
        assert!(scale > 1e-3, "the gradients are not all zero");
        let mut worst = 0.0f64;
        for (which, grads) in [(0, &mg), (1, &jg)] {
            for (i, &g) in grads.iter().enumerate() {
                if which == 1 && i % JAC_FLOATS < 3 {
                    // x̄ is not read: exactly zero.
                    assert_eq!(g, 0.0);
                    continue;
                }
                worst = worst.max((fd(which, i) - g as f64).abs());
            }
        }
        worst / scale
    }

    #[test]
    fn backward_matches_finite_differences() {
        for (seed, optional, l2) in [
            (1, false, false),
            (2, true, false),
            (3, true, true),
            (4, false, true),
        ] {
            let err = check_case(seed, optional, l2);
            println!("seed {seed}, optional terms {optional}, section L2 {l2}: worst {err:.2e}");
            assert!(
                err < 2e-4,
                "seed {seed}: backward differs from central differences by {err}"
            );
        }
    }

    /// ∂f/∂x̄ zeroed where [`UnionRows::negligible_share`] calls a part's
    /// share of the union negligible (what the MLP kernel's forward leaves
    /// out on those rows): with ε = 0 (weights exactly zero) the terms and
    /// the backward are bit for bit the same as with every gradient; with
    /// ε = 2⁻²⁴ the terms move by at most 10⁻⁷ of their size and the
    /// gradients by 10⁻⁶ of theirs. Rows of both kinds occur in each.
    #[test]
    fn union_rows_need_no_gradient_of_parts_with_a_negligible_share() {
        let (mut plan, mut mlp, jac) = case_of(6, false, false, &[(400, 50), (300, 60)]);
        // f over ±0.3 m at k = 200 per metre: x = k (f − f_min) up to 120,
        // across both 19.5 (ε = 2⁻²⁴) and 87.3 (exactly zero weight).
        plan.union_k = 200.0;
        for v in mlp.iter_mut().step_by(MLP_FLOATS) {
            *v *= 0.3 / 0.08;
        }
        let mut rng = Rng::new(60);
        let up: [f32; TERMS] = std::array::from_fn(|_| rng.next() + 1.5);
        let exact = forward_f64(&plan, &mlp, &jac);
        let (mg, jg) = backward(&plan, &mlp, &jac, &up);
        for negligible in [0.0, crate::fused_kernel::NEGLIGIBLE_GRADIENT] {
            let union = UnionRows::of(&plan, negligible);
            assert_eq!(union.ranges, [0..400, 452..752]);
            let mut zeroed = mlp.clone();
            let (mut left_out, mut kept) = (0, 0);
            for r in union.ranges.iter().flat_map(|r| r.clone()) {
                let f = |n: usize| mlp[(n * plan.mlp_rows + r) * MLP_FLOATS];
                let f_min = (0..plan.parts).map(f).fold(f32::INFINITY, f32::min);
                for n in 0..plan.parts {
                    if union.negligible_share(f(n), f_min) {
                        left_out += 1;
                        zeroed[(n * plan.mlp_rows + r) * MLP_FLOATS..][1..MLP_FLOATS].fill(0.0);
                    } else if f(n) > f_min {
                        kept += 1;
                    }
                }
            }
            assert!(
                left_out > 50 && kept > 50,
                "ε {negligible}: {left_out} left out, {kept} kept"
            );
            let terms = forward_f64(&plan, &zeroed, &jac);
            let (zg, zj) = backward(&plan, &zeroed, &jac, &up);
            if negligible == 0.0 {
                assert_eq!(terms, exact, "ε = 0: the terms changed");
                assert_eq!((&zg, &zj), (&mg, &jg), "ε = 0: the gradients changed");
                continue;
            }
            for (t, (a, b)) in terms.iter().zip(&exact).enumerate() {
                assert!((a - b).abs() <= 1e-7 * b.abs(), "term {t}: {a} against {b}");
            }
            assert_ne!(terms, exact, "nothing was left out that mattered at all");
            for (name, a, b) in [("mlp", &zg, &mg), ("jac", &zj, &jg)] {
                let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                let worst = a
                    .iter()
                    .zip(b)
                    .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
                assert!(
                    worst <= 1e-6 * scale,
                    "{name} gradient moved by {worst} of {scale}"
                );
            }
        }
    }

    /// The terms come out bit for bit the same in pools of 1 to 7 threads
    /// (frames of several row chunks each): the chunks' sums are added in
    /// their order, whatever way the work was split.
    #[test]
    fn forward_does_not_depend_on_the_threads() {
        let (plan, mlp, jac) = case_of(5, true, false, &[(700, 900), (300, 1100)]);
        assert!(
            plan.frames
                .iter()
                .all(|f| chunks(f.surface + f.free).len() >= 5)
        );
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| forward_f64(&plan, &mlp, &jac).map(f64::to_bits))
        };
        let one = run(1);
        for threads in [2, 3, 4, 7] {
            for _ in 0..3 {
                assert_eq!(run(threads), one, "{threads} threads against 1");
            }
        }
    }

    #[test]
    fn weight_cutoff_is_the_f32_normal_limit() {
        assert!((WEIGHT_CUTOFF - -(f32::MIN_POSITIVE as f64).ln()).abs() < 1e-9);
    }

    /// A part whose f is far above the nearest part's gets exactly zero
    /// gradient at the surface rows (union weight below f32's normal range)
    /// and a non-zero one at the free rows (its own unit and perimeter
    /// terms), and the backward still matches central differences.
    #[test]
    fn far_parts_get_exactly_zero_gradient_at_surface_rows() {
        let (plan, mut mlp, jac) = case(6, false, false);
        let far = 2;
        let margin = WEIGHT_CUTOFF / plan.union_k as f64;
        for r in 0..plan.mlp_rows {
            mlp[(far * plan.mlp_rows + r) * MLP_FLOATS] = (1.5 * margin) as f32;
        }
        let (mg, _) = backward(&plan, &mlp, &jac, &[1.0; TERMS]);
        let row = |n: usize, r: usize| &mg[(n * plan.mlp_rows + r) * MLP_FLOATS..][..MLP_FLOATS];
        for f in &plan.frames {
            for r in 0..f.surface + f.free {
                let g = row(far, f.mlp_row + r);
                if r < f.surface {
                    assert!(g.iter().all(|&v| v == 0.0), "surface row {r}: {g:?}");
                    assert!(row(0, f.mlp_row + r).iter().any(|&v| v != 0.0));
                } else {
                    assert!(g.iter().any(|&v| v != 0.0), "free row {r}: {g:?}");
                }
            }
        }
    }

    #[test]
    fn optional_terms_are_zero_without_their_masks() {
        let (plan, mlp, jac) = case(5, false, false);
        let t = forward(&plan, &mlp, &jac);
        assert_eq!(t[8], 0.0, "interior");
        assert_eq!(t[9], 0.0, "support");
        assert!(t.iter().take(8).all(|v| v.is_finite() && *v > 0.0), "{t:?}");
    }
}
