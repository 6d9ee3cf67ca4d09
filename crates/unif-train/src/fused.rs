//! The fused part-MLP op as a burn backend extension: one call evaluates the
//! 20 grouped MLPs with their input gradients, `[P, M, I]` × θ `[P, K]` →
//! `[P, M, 4]` (f, ∂f/∂x̄), on the pure-Rust CPU backend with a threaded
//! kernel ([`crate::fused_kernel`]), on burn's Cube backend (wgpu; built
//! with the `wgpu` or `cuda` feature) with CubeCL kernels
//! (`crate::fused_cube`), and a hand-written backward on both. The
//! composite of ordinary burn ops in [`crate::net`] is its reference.
//!
//! burn 0.22.1 is built here without its `fusion` feature, so burn's `Cube`
//! is the undecorated `CubeBackend` and the extension needs no Fusion impl;
//! under autodiff the generic `Autodiff<B>` impl below records the op and
//! calls the inner backend's forward and backward.

use std::borrow::Cow;
use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::tensor::{Tensor, TensorData, read_sync};

use crate::fused_kernel::{self, PackedArch};
use crate::fused_losses::UnionRows;

fn arch(input: usize, width: usize, hidden: usize, skip: usize, beta: f32) -> PackedArch {
    let core = unif_core::mlp::MlpArchitecture {
        input_dim: input,
        hidden: vec![width; hidden],
        output_dim: 1,
        skip_layers: if skip < hidden { vec![skip] } else { vec![] },
        softplus_beta: beta,
    };
    PackedArch {
        dims: core.layer_dims(),
        skip: (skip < hidden).then_some(skip),
        input,
        beta,
    }
}

/// A backend tensor's values on the host, as f32 (the CPU kernels' input).
pub(crate) fn floats<B: Backend>(t: FloatTensor<B>) -> Vec<f32> {
    read_sync(B::float_into_data(t))
        .expect("read tensor")
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("f32 data")
}

/// A CPU tensor's f32 values for the kernels: borrowed from its storage
/// where that is contiguous f32 (the usual case), copied otherwise. Reading
/// through [`floats`] copies a tensor that autodiff also holds two or three
/// times (`into_data`, its alignment, `to_vec`): about 0.7 GB a paper-batch
/// step, on one thread.
pub(crate) fn host_floats(t: &FloatTensor<Flex>) -> Cow<'_, [f32]> {
    match t.as_slice::<f32>() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(floats::<Flex>(t.clone())),
    }
}

/// `buf`, laid out `[parts][per_part][width]`, cut into tasks of at most
/// `per_task` rows of one part: (part, the task's first row, its rows). The
/// CPU ops hand these to rayon one at a time (`with_max_len(1)`), so that
/// no thread waits long for the last one.
pub(crate) fn part_tasks(
    buf: &mut [f32],
    per_part: usize,
    per_task: usize,
    width: usize,
) -> Vec<(usize, usize, &mut [f32])> {
    buf.chunks_mut(per_part * width)
        .enumerate()
        .flat_map(|(p, part)| {
            part.chunks_mut(per_task * width)
                .enumerate()
                .map(move |(c, rows)| (p, c * per_task, rows))
        })
        .collect()
}

/// Grouped IGR MLP with input gradients.
#[backend_extension(Flex, Cube: cfg(any(feature = "wgpu", feature = "cuda")), Autodiff)]
pub trait FusedMlpBackend: Backend {
    /// `x [P, M, input]`, packed θ `[P, K]` → `[P, M, 4]`: f and ∂f/∂x[0..3].
    /// `skip ≥ hidden` means no skip layer. `negligible`: the backward's
    /// row skip on the CPU ([`fused_kernel::backward`]; 0: exactly zero
    /// rows only); the GPU kernels run every row. `union`: rows whose
    /// ∂f/∂x̄ only the soft union reads, left out of the CPU forward's
    /// reverse sweep where a part's share is negligible
    /// ([`fused_kernel::forward_with`]; no ranges: every row swept); the
    /// GPU kernels sweep every row.
    fn fused_mlp(
        x: FloatTensor<Self>,
        theta: FloatTensor<Self>,
        width: usize,
        hidden: usize,
        skip: usize,
        beta: f32,
        negligible: f32,
        union: Arc<UnionRows>,
    ) -> FloatTensor<Self>;

    /// Gradients of a scalar loss with respect to `x` and θ, given its
    /// gradient `[P, M, 4]` with respect to the output.
    fn fused_mlp_backward(
        x: FloatTensor<Self>,
        theta: FloatTensor<Self>,
        grad_out: FloatTensor<Self>,
        width: usize,
        hidden: usize,
        skip: usize,
        beta: f32,
        negligible: f32,
    ) -> (FloatTensor<Self>, FloatTensor<Self>);
}

impl FusedMlpBackend for Flex {
    fn fused_mlp(
        x: FloatTensor<Self>,
        theta: FloatTensor<Self>,
        width: usize,
        hidden: usize,
        skip: usize,
        beta: f32,
        _negligible: f32,
        union: Arc<UnionRows>,
    ) -> FloatTensor<Self> {
        let device = x.device();
        let [p, m, i]: [usize; 3] = x.shape().dims();
        let a = arch(i, width, hidden, skip, beta);
        let t0 = std::time::Instant::now();
        let out = fused_kernel::forward(
            &a,
            p,
            m,
            &host_floats(&x),
            &host_floats(&theta),
            Some(&union),
        );
        tracing::debug!(
            rows = m,
            seconds = t0.elapsed().as_secs_f64(),
            "fused forward"
        );
        Self::float_from_data(TensorData::new(out, [p, m, 4]), &device)
    }

    fn fused_mlp_backward(
        x: FloatTensor<Self>,
        theta: FloatTensor<Self>,
        grad_out: FloatTensor<Self>,
        width: usize,
        hidden: usize,
        skip: usize,
        beta: f32,
        negligible: f32,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        let device = x.device();
        let [p, m, i]: [usize; 3] = x.shape().dims();
        let k: usize = theta.shape().dims::<2>()[1];
        let a = arch(i, width, hidden, skip, beta);
        let t0 = std::time::Instant::now();
        let (xg, tg) = fused_kernel::backward(
            &a,
            p,
            m,
            &host_floats(&x),
            &host_floats(&theta),
            &host_floats(&grad_out),
            negligible,
        );
        tracing::debug!(
            rows = m,
            seconds = t0.elapsed().as_secs_f64(),
            "fused backward"
        );
        (
            Self::float_from_data(TensorData::new(xg, [p, m, i]), &device),
            Self::float_from_data(TensorData::new(tg, [p, k]), &device),
        )
    }
}

#[cfg(any(feature = "wgpu", feature = "cuda"))]
impl FusedMlpBackend for burn::backend::Cube {
    fn fused_mlp(
        x: FloatTensor<Self>,
        theta: FloatTensor<Self>,
        width: usize,
        hidden: usize,
        skip: usize,
        beta: f32,
        // The GPU kernels run every row (the row skips are the CPU kernel's).
        _negligible: f32,
        _union: Arc<UnionRows>,
    ) -> FloatTensor<Self> {
        crate::fused_cube::forward(x, theta, width, hidden, skip, beta)
    }

    fn fused_mlp_backward(
        x: FloatTensor<Self>,
        theta: FloatTensor<Self>,
        grad_out: FloatTensor<Self>,
        width: usize,
        hidden: usize,
        skip: usize,
        beta: f32,
        _negligible: f32,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        crate::fused_cube::backward(x, theta, grad_out, width, hidden, skip, beta)
    }
}

#[derive(Debug)]
struct FusedMlpGrad;

#[derive(Debug, Clone)]
struct FusedState<B: Backend> {
    x: FloatTensor<B>,
    theta: FloatTensor<B>,
    meta: (usize, usize, usize, f32, f32),
}

impl<B: Backend + FusedMlpBackend> Backward<B, 2> for FusedMlpGrad {
    type State = FusedState<B>;

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad_out = grads.consume::<B>(&ops.node);
        let (w, h, s, b, n) = ops.state.meta;
        let (xg, tg) = B::fused_mlp_backward(ops.state.x, ops.state.theta, grad_out, w, h, s, b, n);
        let [px, pt] = ops.parents;
        if let Some(node) = px {
            grads.register::<B>(node.id, xg);
        }
        if let Some(node) = pt {
            grads.register::<B>(node.id, tg);
        }
    }
}

impl<B: Backend + FusedMlpBackend, C: CheckpointStrategy> FusedMlpBackend for Autodiff<B, C> {
    fn fused_mlp(
        x: FloatTensor<Self>,
        theta: FloatTensor<Self>,
        width: usize,
        hidden: usize,
        skip: usize,
        beta: f32,
        negligible: f32,
        union: Arc<UnionRows>,
    ) -> FloatTensor<Self> {
        let meta = (width, hidden, skip, beta, negligible);
        match FusedMlpGrad
            .prepare::<C>([x.node(), theta.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let xi = x.into_primitive();
                let ti = theta.into_primitive();
                let out = B::fused_mlp(
                    xi.clone(),
                    ti.clone(),
                    width,
                    hidden,
                    skip,
                    beta,
                    negligible,
                    union,
                );
                prep.finish(
                    FusedState {
                        x: xi,
                        theta: ti,
                        meta,
                    },
                    out,
                )
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_mlp(
                x.into_primitive(),
                theta.into_primitive(),
                width,
                hidden,
                skip,
                beta,
                negligible,
                union,
            )),
        }
    }

    fn fused_mlp_backward(
        _x: FloatTensor<Self>,
        _theta: FloatTensor<Self>,
        _grad_out: FloatTensor<Self>,
        _width: usize,
        _hidden: usize,
        _skip: usize,
        _beta: f32,
        _negligible: f32,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        unreachable!(
            "the fused MLP's backward runs on the inner backend; it is not differentiated again"
        )
    }
}

/// High-level call on `Tensor`s: `[P, M, I]`, θ `[P, K]` → `[P, M, 4]`;
/// `negligible` and `union` as in [`FusedMlpBackend::fused_mlp`].
pub fn fused_mlp(
    x: Tensor<3>,
    theta: Tensor<2>,
    width: usize,
    hidden: usize,
    skip: usize,
    beta: f32,
    negligible: f32,
    union: Arc<UnionRows>,
) -> Tensor<3> {
    Tensor::from_dispatch(<Dispatch as FusedMlpBackend>::fused_mlp(
        x.into_dispatch(),
        theta.into_dispatch(),
        width,
        hidden,
        skip,
        beta,
        negligible,
        union,
    ))
}
