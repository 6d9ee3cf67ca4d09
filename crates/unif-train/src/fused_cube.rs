//! GPU kernels of the fused part-MLP op (CubeCL, for burn's Cube backend:
//! wgpu/Vulkan, lavapipe in the tests): the counterpart of
//! [`crate::fused_kernel`], with the same math and the same packed θ layout
//! (`[W_0 (in×out, row-major), b_0, W_1, b_1, …]` per part).
//!
//! Layout of a launch: a workgroup of [`BLOCK`] invocations serves one part
//! (`CUBE_POS_Y`) and one chunk of its rows (`CUBE_POS_X`): it walks the
//! part's blocks of [`BLOCK`] rows `c, c + C, c + 2C, …` (C chunks a part),
//! one invocation a row. Each invocation keeps its row's activations in a
//! device scratch buffer, workgroup-major, then slot-major
//! (`scratch[(workgroup · slots + slot) · 64 + invocation]`): neighbouring
//! invocations touch neighbouring words and a workgroup's data is one
//! contiguous range (a slot-major layout over the whole launch, slots of
//! a row tens of KiB apart, made the backward ~20 % slower on lavapipe). The
//! workgroup's range is reused block after block, which bounds
//! the scratch (to [`SCRATCH_BYTES`], or 15/16 of the device's largest
//! buffer where that is less) whatever the batch.
//!
//! - forward ([`forward`]): per row the value pass (inputs and
//!   pre-activations of every layer into the scratch) and the reverse sweep
//!   for `∂f/∂x̄` (δ of every layer), each a matrix-vector product with a
//!   register tile of 4 outputs; writes `[P, M, 4]` = (f, ∂f/∂x̄).
//! - backward ([`backward`]): the forward again, then per row the adjoint of
//!   the reverse sweep (ē, the ȳ it injects) and the value backprop (ȳ, the
//!   input gradient, written per row); after a storage barrier the
//!   workgroup reduces the weight and bias gradients of its block over its
//!   rows (`W̄_l += Ē_lᵀ Δ_l + A_lᵀ Ȳ_l`, 4 × 4 register tiles, one tile per
//!   invocation at a time) into its own slice of a `[P, C, K]` buffer, which
//!   one burn `sum_dim` turns into θ̄ `[P, K]`. No atomics.
//!
//! Rows past the batch's end in the last block read x = 0 and carry zero
//! adjoints, so they add nothing to the reductions.

// Kernel code: CubeCL expands `(n + d − 1) / d` but has no `usize::div_ceil`.
#![allow(clippy::manual_div_ceil)]
// The kernels launch unchecked (no bounds test on every load: they cost
// as much as the loads on lavapipe); each launch says why its indices are
// in bounds, and the parity tests run with the checks' absence.
#![allow(unsafe_code)]

use burn::backend::ops::FloatTensorOps;
use burn::backend::{DType, Shape, TensorMetadata};
use burn_cubecl::CubeBackend;
use burn_cubecl::kernel::into_contiguous;
use burn_cubecl::ops::numeric::{empty_device_dtype, zeros_client};
use burn_cubecl::tensor::CubeTensor;
use cubecl::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Rows a workgroup evaluates together (one invocation each).
pub const BLOCK: usize = 64;
/// Upper bound of one call's scratch buffer in bytes (lowered to 15/16 of
/// the device's largest storage binding, e.g. 128 MiB on OpenGL); it sets
/// how many chunks of rows a part is split into, and so how many
/// workgroups run at once.
pub const SCRATCH_BYTES: usize = 1 << 30;
/// Chunks a part's rows are split into at most (workgroups per part).
pub const MAX_CHUNKS: usize = 256;

const INV_SQRT2: f32 = std::f32::consts::FRAC_1_SQRT_2;

/// 0: automatic, else the forced chunk count.
static FORCED_CHUNKS: AtomicUsize = AtomicUsize::new(0);

/// Makes every later launch split a part's rows into at most `chunks`
/// workgroups (`None`: automatic, bounded by [`SCRATCH_BYTES`] and
/// [`MAX_CHUNKS`]); tests use it to make one workgroup walk several blocks.
pub fn force_chunks(chunks: Option<usize>) {
    FORCED_CHUNKS.store(chunks.unwrap_or(0), Ordering::Relaxed);
}

/// The network's shape as the kernels read it (all runtime values).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Dims {
    /// Input width I (3 coordinates + the latent).
    ni: usize,
    /// Hidden width W.
    w: usize,
    /// Hidden layers H (layers: H + 1).
    h: usize,
    /// The skip layer (input `cat(a, x)/√2`), or H + 1 for none.
    skip: usize,
}

impl Dims {
    fn new(ni: usize, w: usize, h: usize, skip: usize) -> Dims {
        let skip = if skip < h { skip } else { h + 1 };
        assert!(ni >= 3, "fused MLP (GPU): the input needs 3 coordinates");
        assert!(h >= 1, "fused MLP (GPU): at least one hidden layer");
        assert!(
            skip >= 1,
            "fused MLP (GPU): a skip at layer 0 is not an IGR network"
        );
        assert!(skip > h || w > ni, "fused MLP (GPU): skip wider than W");
        Dims { ni, w, h, skip }
    }
    fn in_dim(&self, l: usize) -> usize {
        if l == 0 { self.ni } else { self.w }
    }
    fn out_dim(&self, l: usize) -> usize {
        if l == self.h {
            1
        } else if l + 1 == self.skip {
            self.w - self.ni
        } else {
            self.w
        }
    }
    /// Floats per part in θ (as `PackedArch::packed_len`).
    fn packed_len(&self) -> usize {
        (0..=self.h)
            .map(|l| (self.in_dim(l) + 1) * self.out_dim(l))
            .sum()
    }
    /// Σ in_l: the slots of all layers' inputs.
    fn sum_in(&self) -> usize {
        self.ni + self.h * self.w
    }
    /// Scratch slots a row needs: the forward's (A, Y, D, EA, f and ∂f/∂x̄)
    /// and the backward's (those, then Ē, the injected ȳ, Ȳ).
    fn slots(&self, backward: bool) -> usize {
        let fwd = self.sum_in() + 3 * self.h * self.w + 4;
        if backward {
            fwd + self.sum_in() + 2 * self.h * self.w + 1
        } else {
            fwd
        }
    }
}

/// The scratch budget in bytes on the device of `t`.
fn scratch_budget(t: &CubeTensor) -> usize {
    let page = t.client.properties().memory.max_page_size;
    let page = usize::try_from(page - page / 16).unwrap_or(usize::MAX);
    page.min(SCRATCH_BYTES)
}

/// Workgroups per part for `blocks` blocks of rows, `slots` scratch floats a
/// row, `parts` parts and a scratch of at most `budget` bytes.
fn chunks(blocks: usize, parts: usize, slots: usize, budget: usize) -> usize {
    let per_chunk = parts * BLOCK * slots * 4;
    let mut c = (budget / per_chunk.max(1)).clamp(1, MAX_CHUNKS);
    let forced = FORCED_CHUNKS.load(Ordering::Relaxed);
    if forced > 0 {
        c = c.min(forced);
    }
    c.min(blocks).max(1)
}

// ---------------------------------------------------------------- kernels --

#[cube]
fn in_dim(l: usize, ni: usize, w: usize) -> usize {
    let mut d = w;
    if l == 0 {
        d = ni;
    }
    d
}

#[cube]
fn out_dim(l: usize, ni: usize, w: usize, h: usize, skip: usize) -> usize {
    let mut d = w;
    if l + 1 == skip {
        d = w - ni;
    }
    if l == h {
        d = 1;
    }
    d
}

/// Offset of layer l's input in the A / Ē regions: Σ_{k<l} in_k.
#[cube]
fn in_off(l: usize, ni: usize, w: usize) -> usize {
    let mut o = 0;
    if l > 0 {
        o = ni + (l - 1) * w;
    }
    o
}

/// Offset of layer l's W in a part's θ (its b follows at + in·out).
#[cube]
fn w_off(l: usize, ni: usize, w: usize, h: usize, skip: usize) -> usize {
    let mut o = 0;
    for k in 0..l {
        o += (in_dim(k, ni, w) + 1) * out_dim(k, ni, w, h, skip);
    }
    o
}

/// Input scale of layer l: 1/√2 at the skip layer.
#[cube]
fn scale_of(l: usize, skip: usize) -> f32 {
    let mut s = 1.0f32;
    if l == skip {
        s = INV_SQRT2;
    }
    s
}

/// σ(β y), without overflow.
#[cube]
fn sigm(y: f32, beta: f32) -> f32 {
    let t = y * beta;
    let e = (-t.abs()).exp();
    let mut s = 1.0 / (1.0 + e);
    if t < 0.0 {
        s *= e;
    }
    s
}

/// Softplus_β(y) = ln(1 + e^{βy})/β, without overflow: y itself where
/// βy > 20, as `unif_core::mlp::softplus` (βy overflows to ∞ for
/// |y| > 3.4e38/β, and ∞/β would carry on as ∞ or NaN).
#[cube]
fn softplus(y: f32, beta: f32) -> f32 {
    let t = y * beta;
    let e = (-t.abs()).exp();
    let mut m = 0.0f32;
    if t > 0.0 {
        m = t;
    }
    let mut v = (m + (1.0 + e).ln()) / beta;
    if t > 20.0 {
        v = y;
    }
    v
}

/// `k` clamped to `n − 1` (the lanes of a register tile past an edge
/// compute a duplicate that is not written).
#[cube]
fn clamp_to(k: usize, n: usize) -> usize {
    let mut v = k;
    if v >= n {
        v = n - 1;
    }
    v
}

/// Scratch region bases (in slots), one a function: A (every layer's
/// input), Y (pre-activations), D (δ), EA (scaled heads of e), F (f and
/// ∂f/∂x̄), then the backward's Ē, the injected ȳ and Ȳ.
#[cube]
fn reg_y(ni: usize, w: usize, h: usize) -> usize {
    ni + h * w
}

#[cube]
fn reg_d(ni: usize, w: usize, h: usize) -> usize {
    reg_y(ni, w, h) + h * w
}

#[cube]
fn reg_ea(ni: usize, w: usize, h: usize) -> usize {
    reg_d(ni, w, h) + h * w
}

#[cube]
fn reg_f(ni: usize, w: usize, h: usize) -> usize {
    reg_ea(ni, w, h) + h * w
}

#[cube]
fn reg_eb(ni: usize, w: usize, h: usize) -> usize {
    reg_f(ni, w, h) + 4
}

#[cube]
fn reg_inj(ni: usize, w: usize, h: usize) -> usize {
    reg_eb(ni, w, h) + ni + h * w
}

#[cube]
fn reg_yb(ni: usize, w: usize, h: usize) -> usize {
    reg_inj(ni, w, h) + h * w
}

/// Stores layer l's pre-activation y_j and the next layer's input.
#[cube]
fn store_value(
    scratch: &mut [f32],
    l: usize,
    j: usize,
    y: f32,
    nt: usize,
    col: usize,
    ni: usize,
    w: usize,
    h: usize,
    skip: usize,
    beta: f32,
) {
    if l == h {
        scratch[reg_f(ni, w, h) * nt + col] = y;
    } else {
        scratch[(reg_y(ni, w, h) + l * w + j) * nt + col] = y;
        let next = in_off(l + 1, ni, w) + j;
        scratch[next * nt + col] = softplus(y, beta) * scale_of(l + 1, skip);
    }
}

/// Reverse-sweep entry e_l[i] (i < in_l): the head feeds δ_{l−1}, the
/// skip tail and layer 0 feed ∂f/∂x̄ (its first 3 entries only).
#[cube]
fn store_e(
    scratch: &mut [f32],
    l: usize,
    i: usize,
    e: f32,
    nt: usize,
    col: usize,
    ni: usize,
    w: usize,
    h: usize,
    skip: usize,
    beta: f32,
) {
    if l == 0 {
        if i < 3 {
            let s = (reg_f(ni, w, h) + 1 + i) * nt + col;
            scratch[s] += e;
        }
    } else {
        let prev = out_dim(l - 1, ni, w, h, skip);
        if i < prev {
            let ea = e * scale_of(l, skip);
            let at = (l - 1) * w + i;
            scratch[(reg_ea(ni, w, h) + at) * nt + col] = ea;
            let y = scratch[(reg_y(ni, w, h) + at) * nt + col];
            scratch[(reg_d(ni, w, h) + at) * nt + col] = ea * sigm(y, beta);
        } else if i < prev + 3 {
            let s = (reg_f(ni, w, h) + 1 + i - prev) * nt + col;
            scratch[s] += e * INV_SQRT2;
        }
    }
}

/// The value pass and the reverse sweep of one row: A (inputs), Y, D (δ),
/// EA (the scaled head of e_{l+1}), f and ∂f/∂x̄ (slots f..f+4).
#[cube]
fn row_forward(
    x: &[f32],
    theta: &[f32],
    scratch: &mut [f32],
    xb: usize,
    valid: bool,
    tb: usize,
    nt: usize,
    col: usize,
    ni: usize,
    w: usize,
    h: usize,
    skip: usize,
    beta: f32,
) {
    for i in 0..ni {
        let mut v = 0.0f32;
        if valid {
            v = x[xb + i];
        }
        scratch[(i) * nt + col] = v;
    }
    for q in 0..4 {
        scratch[(reg_f(ni, w, h) + q) * nt + col] = 0.0;
    }
    // Value pass: y_l = in_l W_l + b_l, a 4-output register tile at a time.
    for l in 0..h + 1 {
        let di = in_dim(l, ni, w);
        let dout = out_dim(l, ni, w, h, skip);
        let ia = in_off(l, ni, w);
        let wo = tb + w_off(l, ni, w, h, skip);
        let bo = wo + di * dout;
        let tiles = (dout + 3) / 4;
        for ot in 0..tiles {
            let o0 = ot * 4;
            let o1 = clamp_to(o0 + 1, dout);
            let o2 = clamp_to(o0 + 2, dout);
            let o3 = clamp_to(o0 + 3, dout);
            let mut y0 = theta[bo + o0];
            let mut y1 = theta[bo + o1];
            let mut y2 = theta[bo + o2];
            let mut y3 = theta[bo + o3];
            for i in 0..di {
                let a = scratch[(ia + i) * nt + col];
                let row = wo + i * dout;
                y0 += a * theta[row + o0];
                y1 += a * theta[row + o1];
                y2 += a * theta[row + o2];
                y3 += a * theta[row + o3];
            }
            store_value(scratch, l, o0, y0, nt, col, ni, w, h, skip, beta);
            if o0 + 1 < dout {
                store_value(scratch, l, o1, y1, nt, col, ni, w, h, skip, beta);
            }
            if o0 + 2 < dout {
                store_value(scratch, l, o2, y2, nt, col, ni, w, h, skip, beta);
            }
            if o0 + 3 < dout {
                store_value(scratch, l, o3, y3, nt, col, ni, w, h, skip, beta);
            }
        }
        if l < h && l + 1 == skip {
            let tail = in_off(l + 1, ni, w) + dout;
            for k in 0..ni {
                let v = scratch[(k) * nt + col];
                scratch[(tail + k) * nt + col] = v * INV_SQRT2;
            }
        }
    }
    // Reverse sweep, δ_H = 1: e_l = δ_l W_lᵀ, only the entries used.
    for q in 0..h + 1 {
        let l = h - q;
        let dout = out_dim(l, ni, w, h, skip);
        let wo = tb + w_off(l, ni, w, h, skip);
        // Entries of e_l that are used: layer 0's first 3 (∂f/∂x̄), else
        // the head (δ_{l−1}), and 3 of the tail at the skip layer.
        let mut need = 3;
        if l > 0 {
            need = out_dim(l - 1, ni, w, h, skip);
            if l == skip {
                need += 3;
            }
        }
        let tiles = (need + 3) / 4;
        for it in 0..tiles {
            let i0 = it * 4;
            let i1 = clamp_to(i0 + 1, need);
            let i2 = clamp_to(i0 + 2, need);
            let i3 = clamp_to(i0 + 3, need);
            let mut e0 = 0.0f32;
            let mut e1 = 0.0f32;
            let mut e2 = 0.0f32;
            let mut e3 = 0.0f32;
            for o in 0..dout {
                let mut d = 1.0f32;
                if l < h {
                    d = scratch[(reg_d(ni, w, h) + l * w + o) * nt + col];
                }
                e0 += d * theta[wo + i0 * dout + o];
                e1 += d * theta[wo + i1 * dout + o];
                e2 += d * theta[wo + i2 * dout + o];
                e3 += d * theta[wo + i3 * dout + o];
            }
            store_e(scratch, l, i0, e0, nt, col, ni, w, h, skip, beta);
            if i0 + 1 < need {
                store_e(scratch, l, i1, e1, nt, col, ni, w, h, skip, beta);
            }
            if i0 + 2 < need {
                store_e(scratch, l, i2, e2, nt, col, ni, w, h, skip, beta);
            }
            if i0 + 3 < need {
                store_e(scratch, l, i3, e3, nt, col, ni, w, h, skip, beta);
            }
        }
    }
}

/// `x [P, M, I]`, θ `[P, K]` → `out [P, M, 4]` (f, ∂f/∂x̄₀..₂).
#[cube(launch_unchecked)]
fn fused_forward_kernel(
    x: &[f32],
    theta: &[f32],
    scratch: &mut [f32],
    out: &mut [f32],
    rows: usize,
    parts: usize,
    chunks: usize,
    slots: usize,
    k: usize,
    ni: usize,
    w: usize,
    h: usize,
    skip: usize,
    beta: f32,
) {
    let block = CUBE_DIM as usize;
    let t = UNIT_POS as usize;
    let c = CUBE_POS_X as usize;
    let p = CUBE_POS_Y as usize;
    let nb = (rows + block - 1) / block;
    // Workgroup-major scratch: a workgroup's slots are contiguous, slot s
    // of invocation t at base + s · block + t.
    let _ = parts;
    let nt = block;
    let col = (p * chunks + c) * slots * block + t;
    let iters = (nb - c + chunks - 1) / chunks;
    for s in 0..iters {
        let b = c + s * chunks;
        let row = b * block + t;
        let valid = row < rows;
        let xb = (p * rows + row) * ni;
        row_forward(
            x,
            theta,
            scratch,
            xb,
            valid,
            p * k,
            nt,
            col,
            ni,
            w,
            h,
            skip,
            beta,
        );
        if valid {
            let ob = (p * rows + row) * 4;
            for q in 0..4 {
                out[ob + q] = scratch[(reg_f(ni, w, h) + q) * nt + col];
            }
        }
    }
}

/// Adjoint-sweep entry δ̄_l[j]: ē_{l+1}[j] and the ȳ_l it injects.
#[cube]
fn store_dbar(
    scratch: &mut [f32],
    l: usize,
    j: usize,
    db: f32,
    nt: usize,
    col: usize,
    ni: usize,
    w: usize,
    h: usize,
    skip: usize,
    beta: f32,
) {
    let at = l * w + j;
    let sg = sigm(scratch[(reg_y(ni, w, h) + at) * nt + col], beta);
    let ea = scratch[(reg_ea(ni, w, h) + at) * nt + col];
    let next = reg_eb(ni, w, h) + in_off(l + 1, ni, w) + j;
    scratch[next * nt + col] = db * sg * scale_of(l + 1, skip);
    scratch[(reg_inj(ni, w, h) + at) * nt + col] = db * ea * beta * sg * (1.0 - sg);
}

/// Value-backprop entry in̄_l[i]: ȳ_{l−1} (head) and the input gradient
/// (skip tail, layer 0).
#[cube]
fn store_inbar(
    scratch: &mut [f32],
    x_grad: &mut [f32],
    l: usize,
    i: usize,
    v: f32,
    valid: bool,
    xb: usize,
    nt: usize,
    col: usize,
    ni: usize,
    w: usize,
    h: usize,
    skip: usize,
    beta: f32,
) {
    if l == 0 {
        if valid {
            x_grad[xb + i] += v;
        }
    } else {
        let prev = out_dim(l - 1, ni, w, h, skip);
        if i < prev {
            let at = (l - 1) * w + i;
            let sg = sigm(scratch[(reg_y(ni, w, h) + at) * nt + col], beta);
            let inj = scratch[(reg_inj(ni, w, h) + at) * nt + col];
            scratch[(reg_yb(ni, w, h) + at) * nt + col] = v * scale_of(l, skip) * sg + inj;
        } else if valid {
            x_grad[xb + i - prev] += v * INV_SQRT2;
        }
    }
}

/// The per-row part of the backward: the forward, then Ē (all layers), the
/// injected ȳ and Ȳ into the scratch and the row's input gradient.
#[cube]
fn row_backward(
    x: &[f32],
    theta: &[f32],
    grad_out: &[f32],
    scratch: &mut [f32],
    x_grad: &mut [f32],
    row_index: usize,
    valid: bool,
    tb: usize,
    nt: usize,
    col: usize,
    ni: usize,
    w: usize,
    h: usize,
    skip: usize,
    beta: f32,
) {
    let xb = row_index * ni;
    row_forward(
        x, theta, scratch, xb, valid, tb, nt, col, ni, w, h, skip, beta,
    );
    let gb = row_index * 4;
    let mut gv = 0.0f32;
    let mut g0 = 0.0f32;
    let mut g1 = 0.0f32;
    let mut g2 = 0.0f32;
    if valid {
        gv = grad_out[gb];
        g0 = grad_out[gb + 1];
        g1 = grad_out[gb + 2];
        g2 = grad_out[gb + 3];
    }
    // ē_0 = (ḡ, 0, …).
    for i in 0..ni {
        scratch[(reg_eb(ni, w, h) + i) * nt + col] = 0.0;
    }
    scratch[reg_eb(ni, w, h) * nt + col] = g0;
    scratch[(reg_eb(ni, w, h) + 1) * nt + col] = g1;
    scratch[(reg_eb(ni, w, h) + 2) * nt + col] = g2;
    // Adjoint of the reverse sweep, l = 0 → H−1: δ̄_l = ē_l W_l.
    for l in 0..h {
        let di = in_dim(l, ni, w);
        let dout = out_dim(l, ni, w, h, skip);
        let wo = tb + w_off(l, ni, w, h, skip);
        let eb = reg_eb(ni, w, h) + in_off(l, ni, w);
        let tiles = (dout + 3) / 4;
        for jt in 0..tiles {
            let j0 = jt * 4;
            let j1 = clamp_to(j0 + 1, dout);
            let j2 = clamp_to(j0 + 2, dout);
            let j3 = clamp_to(j0 + 3, dout);
            let mut d0 = 0.0f32;
            let mut d1 = 0.0f32;
            let mut d2 = 0.0f32;
            let mut d3 = 0.0f32;
            for i in 0..di {
                let e = scratch[(eb + i) * nt + col];
                let row = wo + i * dout;
                d0 += e * theta[row + j0];
                d1 += e * theta[row + j1];
                d2 += e * theta[row + j2];
                d3 += e * theta[row + j3];
            }
            store_dbar(scratch, l, j0, d0, nt, col, ni, w, h, skip, beta);
            if j0 + 1 < dout {
                store_dbar(scratch, l, j1, d1, nt, col, ni, w, h, skip, beta);
            }
            if j0 + 2 < dout {
                store_dbar(scratch, l, j2, d2, nt, col, ni, w, h, skip, beta);
            }
            if j0 + 3 < dout {
                store_dbar(scratch, l, j3, d3, nt, col, ni, w, h, skip, beta);
            }
        }
        if l + 1 == skip {
            let tail = reg_eb(ni, w, h) + in_off(l + 1, ni, w) + dout;
            for k in 0..ni {
                scratch[(tail + k) * nt + col] = 0.0;
            }
            scratch[tail * nt + col] = g0 * INV_SQRT2;
            scratch[(tail + 1) * nt + col] = g1 * INV_SQRT2;
            scratch[(tail + 2) * nt + col] = g2 * INV_SQRT2;
        }
    }
    // Value backprop, l = H → 0: in̄ = ȳ_l W_lᵀ.
    scratch[(reg_yb(ni, w, h) + h * w) * nt + col] = gv;
    for q in 0..h + 1 {
        let l = h - q;
        let di = in_dim(l, ni, w);
        let dout = out_dim(l, ni, w, h, skip);
        let wo = tb + w_off(l, ni, w, h, skip);
        let yb = reg_yb(ni, w, h) + l * w;
        let tiles = (di + 3) / 4;
        for it in 0..tiles {
            let i0 = it * 4;
            let i1 = clamp_to(i0 + 1, di);
            let i2 = clamp_to(i0 + 2, di);
            let i3 = clamp_to(i0 + 3, di);
            let mut v0 = 0.0f32;
            let mut v1 = 0.0f32;
            let mut v2 = 0.0f32;
            let mut v3 = 0.0f32;
            for o in 0..dout {
                let y = scratch[(yb + o) * nt + col];
                v0 += y * theta[wo + i0 * dout + o];
                v1 += y * theta[wo + i1 * dout + o];
                v2 += y * theta[wo + i2 * dout + o];
                v3 += y * theta[wo + i3 * dout + o];
            }
            store_inbar(
                scratch, x_grad, l, i0, v0, valid, xb, nt, col, ni, w, h, skip, beta,
            );
            if i0 + 1 < di {
                store_inbar(
                    scratch, x_grad, l, i1, v1, valid, xb, nt, col, ni, w, h, skip, beta,
                );
            }
            if i0 + 2 < di {
                store_inbar(
                    scratch, x_grad, l, i2, v2, valid, xb, nt, col, ni, w, h, skip, beta,
                );
            }
            if i0 + 3 < di {
                store_inbar(
                    scratch, x_grad, l, i3, v3, valid, xb, nt, col, ni, w, h, skip, beta,
                );
            }
        }
    }
}

/// The workgroup's reduction of one block: for every layer
/// `W̄_l[i][o] += Σ_r Ē_l[i][r] Δ_l[o][r] + A_l[i][r] Ȳ_l[o][r]` and
/// `b̄_l[o] += Σ_r Ȳ_l[o][r]` (Δ_H = 1), into `partial[pb..pb + K]`.
#[cube]
fn block_reduce(
    scratch: &mut [f32],
    partial: &mut [f32],
    pb: usize,
    base: usize,
    nt: usize,
    ni: usize,
    w: usize,
    h: usize,
    skip: usize,
) {
    let block = CUBE_DIM as usize;
    let t = UNIT_POS as usize;
    for l in 0..h + 1 {
        let di = in_dim(l, ni, w);
        let dout = out_dim(l, ni, w, h, skip);
        let wo = pb + w_off(l, ni, w, h, skip);
        let ea = reg_eb(ni, w, h) + in_off(l, ni, w);
        let aa = in_off(l, ni, w);
        let da = reg_d(ni, w, h) + l * w;
        let ya = reg_yb(ni, w, h) + l * w;
        let ti = (di + 3) / 4;
        let to = (dout + 3) / 4;
        let ntiles = ti * to;
        let iters = (ntiles + block - 1) / block;
        for s in 0..iters {
            let tile = s * block + t;
            if tile < ntiles {
                let i0 = (tile / to) * 4;
                let o0 = (tile % to) * 4;
                let i1 = clamp_to(i0 + 1, di);
                let i2 = clamp_to(i0 + 2, di);
                let i3 = clamp_to(i0 + 3, di);
                let o1 = clamp_to(o0 + 1, dout);
                let o2 = clamp_to(o0 + 2, dout);
                let o3 = clamp_to(o0 + 3, dout);
                let mut c00 = 0.0f32;
                let mut c01 = 0.0f32;
                let mut c02 = 0.0f32;
                let mut c03 = 0.0f32;
                let mut c10 = 0.0f32;
                let mut c11 = 0.0f32;
                let mut c12 = 0.0f32;
                let mut c13 = 0.0f32;
                let mut c20 = 0.0f32;
                let mut c21 = 0.0f32;
                let mut c22 = 0.0f32;
                let mut c23 = 0.0f32;
                let mut c30 = 0.0f32;
                let mut c31 = 0.0f32;
                let mut c32 = 0.0f32;
                let mut c33 = 0.0f32;
                for rr in 0..block {
                    let cc = base + rr;
                    let e0 = scratch[(ea + i0) * nt + cc];
                    let e1 = scratch[(ea + i1) * nt + cc];
                    let e2 = scratch[(ea + i2) * nt + cc];
                    let e3 = scratch[(ea + i3) * nt + cc];
                    let a0 = scratch[(aa + i0) * nt + cc];
                    let a1 = scratch[(aa + i1) * nt + cc];
                    let a2 = scratch[(aa + i2) * nt + cc];
                    let a3 = scratch[(aa + i3) * nt + cc];
                    let mut d0 = 1.0f32;
                    let mut d1 = 1.0f32;
                    let mut d2 = 1.0f32;
                    let mut d3 = 1.0f32;
                    if l < h {
                        d0 = scratch[(da + o0) * nt + cc];
                        d1 = scratch[(da + o1) * nt + cc];
                        d2 = scratch[(da + o2) * nt + cc];
                        d3 = scratch[(da + o3) * nt + cc];
                    }
                    let y0 = scratch[(ya + o0) * nt + cc];
                    let y1 = scratch[(ya + o1) * nt + cc];
                    let y2 = scratch[(ya + o2) * nt + cc];
                    let y3 = scratch[(ya + o3) * nt + cc];
                    c00 += e0 * d0 + a0 * y0;
                    c01 += e0 * d1 + a0 * y1;
                    c02 += e0 * d2 + a0 * y2;
                    c03 += e0 * d3 + a0 * y3;
                    c10 += e1 * d0 + a1 * y0;
                    c11 += e1 * d1 + a1 * y1;
                    c12 += e1 * d2 + a1 * y2;
                    c13 += e1 * d3 + a1 * y3;
                    c20 += e2 * d0 + a2 * y0;
                    c21 += e2 * d1 + a2 * y1;
                    c22 += e2 * d2 + a2 * y2;
                    c23 += e2 * d3 + a2 * y3;
                    c30 += e3 * d0 + a3 * y0;
                    c31 += e3 * d1 + a3 * y1;
                    c32 += e3 * d2 + a3 * y2;
                    c33 += e3 * d3 + a3 * y3;
                }
                let ri0 = wo + i0 * dout;
                let ri1 = wo + i1 * dout;
                let ri2 = wo + i2 * dout;
                let ri3 = wo + i3 * dout;
                let ok_o1 = o0 + 1 < dout;
                let ok_o2 = o0 + 2 < dout;
                let ok_o3 = o0 + 3 < dout;
                partial[ri0 + o0] += c00;
                if ok_o1 {
                    partial[ri0 + o1] += c01;
                }
                if ok_o2 {
                    partial[ri0 + o2] += c02;
                }
                if ok_o3 {
                    partial[ri0 + o3] += c03;
                }
                if i0 + 1 < di {
                    partial[ri1 + o0] += c10;
                    if ok_o1 {
                        partial[ri1 + o1] += c11;
                    }
                    if ok_o2 {
                        partial[ri1 + o2] += c12;
                    }
                    if ok_o3 {
                        partial[ri1 + o3] += c13;
                    }
                }
                if i0 + 2 < di {
                    partial[ri2 + o0] += c20;
                    if ok_o1 {
                        partial[ri2 + o1] += c21;
                    }
                    if ok_o2 {
                        partial[ri2 + o2] += c22;
                    }
                    if ok_o3 {
                        partial[ri2 + o3] += c23;
                    }
                }
                if i0 + 3 < di {
                    partial[ri3 + o0] += c30;
                    if ok_o1 {
                        partial[ri3 + o1] += c31;
                    }
                    if ok_o2 {
                        partial[ri3 + o2] += c32;
                    }
                    if ok_o3 {
                        partial[ri3 + o3] += c33;
                    }
                }
            }
        }
        // Bias: b̄_l[o] += Σ_r Ȳ_l[o][r].
        let bo = wo + di * dout;
        let biters = (dout + block - 1) / block;
        for s in 0..biters {
            let o = s * block + t;
            if o < dout {
                let mut acc = 0.0f32;
                for rr in 0..block {
                    acc += scratch[(ya + o) * nt + base + rr];
                }
                partial[bo + o] += acc;
            }
        }
    }
}

/// `grad_out [P, M, 4]` → `x_grad [P, M, I]` (pre-zeroed, added to) and the
/// per-chunk θ gradients `partial [P, C, K]` (pre-zeroed, added to), for
/// the blocks `round · C + c` (one a workgroup: the host launches one round
/// after the other; a loop over the rounds inside the kernel, with its
/// barriers, gave wrong results on lavapipe from the third round on).
#[cube(launch_unchecked)]
fn fused_backward_kernel(
    x: &[f32],
    theta: &[f32],
    grad_out: &[f32],
    scratch: &mut [f32],
    x_grad: &mut [f32],
    partial: &mut [f32],
    rows: usize,
    round: usize,
    parts: usize,
    chunks: usize,
    slots: usize,
    k: usize,
    ni: usize,
    w: usize,
    h: usize,
    skip: usize,
    beta: f32,
) {
    let block = CUBE_DIM as usize;
    let t = UNIT_POS as usize;
    let c = CUBE_POS_X as usize;
    let p = CUBE_POS_Y as usize;
    let _ = parts;
    let nt = block;
    let base = (p * chunks + c) * slots * block;
    let col = base + t;
    let pb = (p * chunks + c) * k;
    let b = round * chunks + c;
    let row = b * block + t;
    let valid = row < rows;
    row_backward(
        x,
        theta,
        grad_out,
        scratch,
        x_grad,
        p * rows + row,
        valid,
        p * k,
        nt,
        col,
        ni,
        w,
        h,
        skip,
        beta,
    );
    sync_storage();
    block_reduce(scratch, partial, pb, base, nt, ni, w, h, skip);
}

// ------------------------------------------------------------------ host --

fn f32_contiguous(t: CubeTensor, what: &str) -> CubeTensor {
    assert_eq!(
        t.dtype,
        DType::F32,
        "fused MLP (GPU): {what} must be f32, is {:?}",
        t.dtype
    );
    into_contiguous(t)
}

/// Checks the shapes and returns (P, M, dims, K).
fn shapes(
    x: &CubeTensor,
    theta: &CubeTensor,
    width: usize,
    hidden: usize,
    skip: usize,
) -> (usize, usize, Dims, usize) {
    let [p, m, ni]: [usize; 3] = x.shape().dims();
    let [pt, k]: [usize; 2] = theta.shape().dims();
    let dims = Dims::new(ni, width, hidden, skip);
    assert_eq!(pt, p, "fused MLP (GPU): θ has {pt} parts, x {p}");
    assert_eq!(
        k,
        dims.packed_len(),
        "fused MLP (GPU): θ has {k} floats a part, the network needs {}",
        dims.packed_len()
    );
    (p, m, dims, k)
}

/// Forward on the Cube backend: `x [P, M, I]`, θ `[P, K]` → `[P, M, 4]`.
pub fn forward(
    x: CubeTensor,
    theta: CubeTensor,
    width: usize,
    hidden: usize,
    skip: usize,
    beta: f32,
) -> CubeTensor {
    let x = f32_contiguous(x, "x");
    let theta = f32_contiguous(theta, "θ");
    let (p, m, d, k) = shapes(&x, &theta, width, hidden, skip);
    let client = x.client.clone();
    let device = x.device.clone();
    let out = empty_device_dtype(
        client.clone(),
        device.clone(),
        Shape::new([p, m, 4]),
        DType::F32,
    );
    if p == 0 || m == 0 {
        return out;
    }
    let blocks = m.div_ceil(BLOCK);
    let slots = d.slots(false);
    let c = chunks(blocks, p, slots, scratch_budget(&x));
    let scratch = empty_device_dtype(
        client.clone(),
        device,
        Shape::new([slots * p * c * BLOCK]),
        DType::F32,
    );
    // SAFETY: every index the kernel forms is in bounds: θ (tile columns
    // clamped to the layer), x and out only for rows < M, the scratch
    // below `slots · P · C · BLOCK` by construction (`Dims::slots`).
    unsafe {
        fused_forward_kernel::launch_unchecked(
            &client,
            CubeCount::Static(c as u32, p as u32, 1),
            CubeDim::new_1d(BLOCK as u32),
            x.into_buffer_arg(),
            theta.into_buffer_arg(),
            scratch.into_buffer_arg(),
            out.clone().into_buffer_arg(),
            m,
            p,
            c,
            slots,
            k,
            d.ni,
            d.w,
            d.h,
            d.skip,
            beta,
        );
    }
    out
}

/// Backward on the Cube backend: the gradients `(x̄ [P, M, I], θ̄ [P, K])`
/// of a loss whose gradient with respect to the output is `grad_out
/// [P, M, 4]`.
pub fn backward(
    x: CubeTensor,
    theta: CubeTensor,
    grad_out: CubeTensor,
    width: usize,
    hidden: usize,
    skip: usize,
    beta: f32,
) -> (CubeTensor, CubeTensor) {
    let x = f32_contiguous(x, "x");
    let theta = f32_contiguous(theta, "θ");
    let grad_out = f32_contiguous(grad_out, "the output gradient");
    let (p, m, d, k) = shapes(&x, &theta, width, hidden, skip);
    assert_eq!(
        grad_out.shape().dims::<3>(),
        [p, m, 4],
        "fused MLP (GPU): output gradient shape"
    );
    let client = x.client.clone();
    let device = x.device.clone();
    let x_grad = zeros_client(
        client.clone(),
        device.clone(),
        Shape::new([p, m, d.ni]),
        DType::F32,
    );
    if p == 0 || m == 0 {
        let tg = zeros_client(client, device, Shape::new([p, k]), DType::F32);
        return (x_grad, tg);
    }
    let blocks = m.div_ceil(BLOCK);
    let slots = d.slots(true);
    let c = chunks(blocks, p, slots, scratch_budget(&x));
    let scratch = empty_device_dtype(
        client.clone(),
        device.clone(),
        Shape::new([slots * p * c * BLOCK]),
        DType::F32,
    );
    let partial = zeros_client(client.clone(), device, Shape::new([p, c, k]), DType::F32);
    for round in 0..blocks.div_ceil(c) {
        let groups = c.min(blocks - round * c);
        // SAFETY: as in `forward`; x̄ and grad_out only for rows < M, the
        // partial θ̄ below `P · C · K` (`w_off` of the layers of one part).
        unsafe {
            fused_backward_kernel::launch_unchecked(
                &client,
                CubeCount::Static(groups as u32, p as u32, 1),
                CubeDim::new_1d(BLOCK as u32),
                x.clone().into_buffer_arg(),
                theta.clone().into_buffer_arg(),
                grad_out.clone().into_buffer_arg(),
                scratch.clone().into_buffer_arg(),
                x_grad.clone().into_buffer_arg(),
                partial.clone().into_buffer_arg(),
                m,
                round,
                p,
                c,
                slots,
                k,
                d.ni,
                d.w,
                d.h,
                d.skip,
                beta,
            );
        }
    }
    let theta_grad = if c == 1 {
        CubeBackend::float_reshape(partial, Shape::new([p, k]))
    } else {
        let summed = CubeBackend::float_sum_dim(partial, 1);
        CubeBackend::float_reshape(summed, Shape::new([p, k]))
    };
    (x_grad, theta_grad)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dims_follow_the_packed_layout() {
        for (ni, w, h, skip) in [(7, 16, 8, 4), (7, 64, 8, 4), (7, 16, 8, 8), (3, 8, 2, 1)] {
            let d = Dims::new(ni, w, h, skip);
            let core = unif_core::mlp::MlpArchitecture {
                input_dim: ni,
                hidden: vec![w; h],
                output_dim: 1,
                skip_layers: if skip < h { vec![skip] } else { vec![] },
                softplus_beta: 100.0,
            };
            let dims = core.layer_dims();
            for (l, &(i, o)) in dims.iter().enumerate() {
                assert_eq!((d.in_dim(l), d.out_dim(l)), (i, o), "layer {l}");
            }
            let len: usize = dims.iter().map(|(i, o)| i * o + o).sum();
            assert_eq!(d.packed_len(), len);
        }
    }
}
