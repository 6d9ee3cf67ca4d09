//! The part MLPs' input rows of a batch as one CPU op with a hand-written
//! backward: every frame's canonical points x̄ (columns 0..3 of the fused
//! APS op's `[P, ΣB, 12]` output, part-local, metres) and its limit points,
//! each followed by the frame's latent code. The composite it replaces
//! (`UnifNet::frame_rows`: a narrow, two expands and two concatenations a
//! frame, then one across frames) is its reference; as burn ops on one
//! thread it took 0.09 s of a paper-batch step's forward (docs/training.md).
//!
//! Layouts (row-major f32), F frames of B_f points, G limit rows a part:
//! - packed `[P, ΣB, 12]`: x̄ (3), then the Jacobian (9, not read);
//! - latent `[P, F, L]`;
//! - limits `[P, F·G, 3]`: frame f's limit points at rows f·G..(f+1)·G;
//! - output `[P, M, 3 + L]`, M = Σ_f (B_f + G): frame by frame, its B_f
//!   point rows then its G limit rows.
//!
//! The backward writes x̄'s gradient into a `[P, ΣB, 12]` tensor (zero in
//! the Jacobian columns), the limits' into `[P, F·G, 3]`, and sums each
//! frame's latent gradient over its B_f + G rows (in f64).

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
// Floats of a packed APS row (x̄, then ∂x̄/∂x).
use crate::fused_aps::OUT_FLOATS as PACKED_FLOATS;

/// The batch's shape: points per frame, limit rows and latent width.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RowPlan {
    /// B_f, frame by frame.
    pub points: Vec<usize>,
    /// G: limit rows of each part and frame.
    pub groups: usize,
    /// L: the latent code's width.
    pub latent: usize,
}

impl RowPlan {
    fn frames(&self) -> usize {
        self.points.len()
    }
    fn packed_rows(&self) -> usize {
        self.points.iter().sum()
    }
    /// M: output rows a part.
    pub fn rows(&self) -> usize {
        self.packed_rows() + self.frames() * self.groups
    }
    /// 3 + L.
    pub fn width(&self) -> usize {
        3 + self.latent
    }
    /// Panics unless the inputs' lengths agree with the plan and `parts`.
    fn check(&self, parts: usize, packed: &[f32], latent: &[f32], limits: &[f32]) {
        self.check_frames();
        let (f, g, l) = (self.frames(), self.groups, self.latent);
        let pb = self.packed_rows() * PACKED_FLOATS;
        assert_eq!(
            packed.len(),
            parts * pb,
            "fused rows: packed must be [P, ΣB, 12]"
        );
        assert_eq!(
            latent.len(),
            parts * f * l,
            "fused rows: latent must be [P, F, L]"
        );
        assert_eq!(
            limits.len(),
            parts * f * g * 3,
            "fused rows: limits must be [P, F·G, 3]"
        );
    }
    /// Every frame has points (training refuses frames without them).
    fn check_frames(&self) {
        assert!(
            !self.points.is_empty() && self.points.iter().all(|&b| b > 0),
            "fused rows: every frame needs points, got {:?}",
            self.points
        );
    }
    /// Calls `visit(frame, source, out_row)` for every output row of a
    /// part: `source` is `Point(i)` (row i of packed) or `Limit(i)` (row i
    /// of limits).
    fn each_row(&self, mut visit: impl FnMut(usize, Source, usize)) {
        let (mut row, mut b0) = (0, 0);
        for (f, &b) in self.points.iter().enumerate() {
            for r in 0..b {
                visit(f, Source::Point(b0 + r), row);
                row += 1;
            }
            for j in 0..self.groups {
                visit(f, Source::Limit(f * self.groups + j), row);
                row += 1;
            }
            b0 += b;
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Source {
    Point(usize),
    Limit(usize),
}

/// Forward: `[P, M, 3 + L]` from the layouts in the module documentation
/// (P = `parts`).
pub fn forward(
    plan: &RowPlan,
    parts: usize,
    packed: &[f32],
    latent: &[f32],
    limits: &[f32],
) -> Vec<f32> {
    plan.check(parts, packed, latent, limits);
    let (w, m, l, f_count) = (plan.width(), plan.rows(), plan.latent, plan.frames());
    let (pb, lg) = (plan.packed_rows(), f_count * plan.groups);
    // m > 0: `check` requires every frame to have points.
    let mut out = vec![0.0f32; parts * m * w];
    out.par_chunks_mut(m * w).enumerate().for_each(|(p, o)| {
        plan.each_row(|f, src, row| {
            let dst = &mut o[row * w..(row + 1) * w];
            let xyz = match src {
                Source::Point(i) => &packed[(p * pb + i) * PACKED_FLOATS..][..3],
                Source::Limit(i) => &limits[(p * lg + i) * 3..][..3],
            };
            dst[..3].copy_from_slice(xyz);
            dst[3..].copy_from_slice(&latent[(p * f_count + f) * l..][..l]);
        });
    });
    out
}

/// Backward: (packed `[P, ΣB, 12]`, latent `[P, F, L]`, limits
/// `[P, F·G, 3]`) gradients from the output's gradient `[P, M, 3 + L]`.
pub fn backward(plan: &RowPlan, parts: usize, grad: &[f32]) -> [Vec<f32>; 3] {
    plan.check_frames();
    let (w, m, l, f_count) = (plan.width(), plan.rows(), plan.latent, plan.frames());
    let (pb, lg) = (plan.packed_rows(), f_count * plan.groups);
    assert_eq!(
        grad.len(),
        parts * m * w,
        "fused rows: grad must be [P, M, 3 + L]"
    );
    let mut packed = vec![0.0f32; parts * pb * PACKED_FLOATS];
    // Per part: its latent sums (F·L) and limit rows' gradient (F·G·3),
    // small; the packed gradient is written in place.
    let small: Vec<(Vec<f32>, Vec<f32>)> = packed
        .par_chunks_mut(pb * PACKED_FLOATS)
        .enumerate()
        .map(|(p, pk)| {
            let g = &grad[p * m * w..(p + 1) * m * w];
            let mut sums = vec![0.0f64; f_count * l];
            let mut lm = vec![0.0f32; lg * 3];
            plan.each_row(|f, src, row| {
                let gr = &g[row * w..(row + 1) * w];
                let dst = match src {
                    Source::Point(i) => &mut pk[i * PACKED_FLOATS..i * PACKED_FLOATS + 3],
                    Source::Limit(i) => &mut lm[i * 3..i * 3 + 3],
                };
                dst.copy_from_slice(&gr[..3]);
                for (s, &v) in sums[f * l..(f + 1) * l].iter_mut().zip(&gr[3..]) {
                    *s += v as f64;
                }
            });
            (sums.into_iter().map(|s| s as f32).collect(), lm)
        })
        .collect();
    let latent = small
        .iter()
        .flat_map(|(lt, _)| lt.iter().copied())
        .collect();
    let limits = small
        .iter()
        .flat_map(|(_, lm)| lm.iter().copied())
        .collect();
    [packed, latent, limits]
}

/// The input rows, on the CPU backend only (elsewhere the composite in
/// [`crate::net`]).
#[backend_extension(Flex, Autodiff)]
pub trait FusedRowsBackend: Backend {
    /// packed `[P, ΣB, 12]`, latent `[P, F, L]`, limits `[P, F·G, 3]` →
    /// `[P, M, 3 + L]` (module documentation).
    fn fused_rows(
        packed: FloatTensor<Self>,
        latent: FloatTensor<Self>,
        limits: FloatTensor<Self>,
        plan: Arc<RowPlan>,
    ) -> FloatTensor<Self>;

    /// Gradients with respect to packed, latent and limits, given the
    /// output's gradient; `parts` is P.
    fn fused_rows_backward(
        grad: FloatTensor<Self>,
        parts: usize,
        plan: Arc<RowPlan>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
}

impl FusedRowsBackend for Flex {
    fn fused_rows(
        packed: FloatTensor<Self>,
        latent: FloatTensor<Self>,
        limits: FloatTensor<Self>,
        plan: Arc<RowPlan>,
    ) -> FloatTensor<Self> {
        let device = packed.device();
        let p = packed.shape().dims::<3>()[0];
        let t0 = std::time::Instant::now();
        let out = forward(
            &plan,
            p,
            &host_floats(&packed),
            &host_floats(&latent),
            &host_floats(&limits),
        );
        tracing::debug!(seconds = t0.elapsed().as_secs_f64(), "fused rows forward");
        Self::float_from_data(
            TensorData::new(out, [p, plan.rows(), plan.width()]),
            &device,
        )
    }

    fn fused_rows_backward(
        grad: FloatTensor<Self>,
        parts: usize,
        plan: Arc<RowPlan>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        let device = grad.device();
        let t0 = std::time::Instant::now();
        let [pk, lt, lm] = backward(&plan, parts, &host_floats(&grad));
        tracing::debug!(seconds = t0.elapsed().as_secs_f64(), "fused rows backward");
        let (b, f, g) = (plan.packed_rows(), plan.frames(), plan.groups);
        (
            Self::float_from_data(TensorData::new(pk, [parts, b, PACKED_FLOATS]), &device),
            Self::float_from_data(TensorData::new(lt, [parts, f, plan.latent]), &device),
            Self::float_from_data(TensorData::new(lm, [parts, f * g, 3]), &device),
        )
    }
}

#[derive(Debug)]
struct FusedRowsGrad;

#[derive(Debug, Clone)]
struct RowsState {
    parts: usize,
    plan: Arc<RowPlan>,
}

impl<B: Backend + FusedRowsBackend> Backward<B, 3> for FusedRowsGrad {
    type State = RowsState;

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<B>(&ops.node);
        let s = ops.state;
        let (pk, lt, lm) = B::fused_rows_backward(grad, s.parts, s.plan);
        let [a, b, c] = ops.parents;
        for (node, g) in [(a, pk), (b, lt), (c, lm)] {
            if let Some(node) = node {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

impl<B: Backend + FusedRowsBackend, C: CheckpointStrategy> FusedRowsBackend for Autodiff<B, C> {
    fn fused_rows(
        packed: FloatTensor<Self>,
        latent: FloatTensor<Self>,
        limits: FloatTensor<Self>,
        plan: Arc<RowPlan>,
    ) -> FloatTensor<Self> {
        let parts = packed.shape().dims::<3>()[0];
        match FusedRowsGrad
            .prepare::<C>([packed.node(), latent.node(), limits.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let out = B::fused_rows(
                    packed.into_primitive(),
                    latent.into_primitive(),
                    limits.into_primitive(),
                    plan.clone(),
                );
                prep.finish(RowsState { parts, plan }, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_rows(
                packed.into_primitive(),
                latent.into_primitive(),
                limits.into_primitive(),
                plan,
            )),
        }
    }

    fn fused_rows_backward(
        _grad: FloatTensor<Self>,
        _parts: usize,
        _plan: Arc<RowPlan>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        unreachable!(
            "the fused rows' backward runs on the inner backend; it is not differentiated again"
        )
    }
}

/// High-level call: packed `[P, ΣB, 12]`, latent `[P, F, L]`, limits
/// `[P, F·G, 3]` → the MLP's rows `[P, M, 3 + L]`. CPU (burn-flex) tensors only.
pub fn fused_rows(
    packed: Tensor<3>,
    latent: Tensor<3>,
    limits: Tensor<3>,
    plan: Arc<RowPlan>,
) -> Tensor<3> {
    Tensor::from_dispatch(<Dispatch as FusedRowsBackend>::fused_rows(
        packed.into_dispatch(),
        latent.into_dispatch(),
        limits.into_dispatch(),
        plan,
    ))
}
