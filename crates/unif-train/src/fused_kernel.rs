//! CPU kernels of the fused part-MLP op: value and input-gradient forward,
//! and the hand-derived backward of both (a second-order pass written out),
//! so training needs no double backward and no per-op temporaries.
//!
//! Per part and row: `a_0 = x` (input I), layer l: `in_l = a_l` (or
//! `cat(a_l, x)/√2` at the skip layer), `y_l = in_l W_l + b_l`,
//! `a_{l+1} = softplus_β(y_l)`; `f = y_{L−1}`. The spatial gradient
//! `g = ∂f/∂x[0..3]` comes from a reverse sweep `e_l = δ_l W_lᵀ`,
//! `δ_{l−1} = e_l^a ⊙ σ(β y_{l−1})`. Weights of a part are packed as
//! `θ = [W_0 (in×out, row-major), b_0, W_1, b_1, …]`.

// SIMD dispatch (`#[target_feature]` functions called after run-time
// detection) and the gemm micro-kernels need unsafe; every block says why it
// is sound.
#![allow(unsafe_code)]

use rayon::prelude::*;

/// Shape of the packed network.
#[derive(Debug, Clone, PartialEq)]
pub struct PackedArch {
    /// (in, out) of every layer.
    pub dims: Vec<(usize, usize)>,
    /// Layer whose input is `cat(a, x)/√2`, if any.
    pub skip: Option<usize>,
    pub input: usize,
    pub beta: f32,
}

impl PackedArch {
    /// Floats per part in θ.
    pub fn packed_len(&self) -> usize {
        self.dims.iter().map(|(i, o)| i * o + o).sum()
    }
    fn offsets(&self) -> Vec<usize> {
        let mut at = 0;
        self.dims
            .iter()
            .map(|(i, o)| {
                let w = at;
                at += i * o + o;
                w
            })
            .collect()
    }
}

/// Rows processed together (all buffers of a block stay in L1/L2).
const BLOCK: usize = 256;
const INV_SQRT2: f32 = std::f32::consts::FRAC_1_SQRT_2;

/// e^x for x ≤ 0 (x < −87 gives 0), branch-free so loops vectorise:
/// x = n·ln2 + r, |r| ≤ ln2/2, e^r by a degree-6 polynomial (rel. err. < 2e-7).
#[inline(always)]
fn exp_neg(x: f32) -> f32 {
    let x = x.max(-87.0);
    let n = (x * std::f32::consts::LOG2_E + 0.5).floor();
    let r = n.mul_add(-0.693_145_75, x);
    let r = n.mul_add(-1.428_606_8e-6, r);
    let mut p: f32 = 1.0 / 720.0;
    p = p.mul_add(r, 1.0 / 120.0);
    p = p.mul_add(r, 1.0 / 24.0);
    p = p.mul_add(r, 1.0 / 6.0);
    p = p.mul_add(r, 0.5);
    p = p.mul_add(r, 1.0);
    p = p.mul_add(r, 1.0);
    p * f32::from_bits(((n as i32 + 127).max(0) as u32) << 23)
}

/// ln(1 + e) for e in [0, 1] via t = e/(2 + e): 2·atanh(t) series to t¹³.
#[inline(always)]
fn ln_1p_unit(e: f32) -> f32 {
    let t = e / (2.0 + e);
    let t2 = t * t;
    let mut p: f32 = 1.0 / 13.0;
    p = p.mul_add(t2, 1.0 / 11.0);
    p = p.mul_add(t2, 1.0 / 9.0);
    p = p.mul_add(t2, 1.0 / 7.0);
    p = p.mul_add(t2, 1.0 / 5.0);
    p = p.mul_add(t2, 1.0 / 3.0);
    p = p.mul_add(t2, 1.0);
    2.0 * t * p
}

/// Softplus_β(y) and σ(βy) from one exponential: with `e = exp(−|βy|)`,
/// `softplus = max(y, 0) + ln(1 + e)/β` and `σ = 1/(1+e)` or `e/(1+e)`.
#[inline(always)]
fn softplus_sigmoid(y: f32, beta: f32) -> (f32, f32) {
    let by = beta * y;
    let e = exp_neg(-by.abs());
    let inv = 1.0 / (1.0 + e);
    let sp = y.max(0.0) + ln_1p_unit(e) / beta;
    (sp, if by >= 0.0 { inv } else { e * inv })
}

#[cfg(test)]
#[inline(always)]
fn softplus(y: f32, beta: f32) -> f32 {
    let by = beta * y;
    if by > 20.0 {
        y
    } else if by < -20.0 {
        // e^(βy)/β underflows to 0 long before it matters; no subnormals.
        if by < -80.0 { 0.0 } else { by.exp() / beta }
    } else {
        by.exp().ln_1p() / beta
    }
}

#[cfg(test)]
#[inline(always)]
fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else if x < -80.0 {
        0.0
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// `dst[m×n] (+)= lhs[m×k] · rhs[k×n]` with (row, column) strides, through
/// the `gemm` crate (the CPU matmul burn's Flex backend uses), single-threaded
/// (the caller parallelises over parts).
#[allow(clippy::too_many_arguments)]
fn gemm_f32(
    (m, n, k): (usize, usize, usize),
    dst: &mut [f32],
    (dst_rs, dst_cs): (usize, usize),
    accumulate: bool,
    lhs: &[f32],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[f32],
    (rhs_rs, rhs_cs): (usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    let last = |rs: usize, cs: usize, r: usize, c: usize| (r - 1) * rs + (c - 1) * cs;
    assert!(
        last(dst_rs, dst_cs, m, n) < dst.len(),
        "gemm dst out of bounds"
    );
    if k == 0 {
        if !accumulate {
            dst.iter_mut().for_each(|v| *v = 0.0);
        }
        return;
    }
    assert!(
        last(lhs_rs, lhs_cs, m, k) < lhs.len(),
        "gemm lhs out of bounds"
    );
    assert!(
        last(rhs_rs, rhs_cs, k, n) < rhs.len(),
        "gemm rhs out of bounds"
    );
    // SAFETY: every index the kernel touches is below the asserted maxima of
    // the three slices; dst does not alias lhs or rhs (distinct borrows).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            dst_cs as isize,
            dst_rs as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// `out[r][o] += Σ_i a[r][i] w[i][o]` for `rows` rows.
#[inline(always)]
fn matmul(a: &[f32], w: &[f32], out: &mut [f32], rows: usize, i_dim: usize, o_dim: usize) {
    gemm_f32(
        (rows, o_dim, i_dim),
        out,
        (o_dim, 1),
        true,
        a,
        (i_dim, 1),
        w,
        (o_dim, 1),
    );
}

/// `out[r][i] = Σ_o b[r][o] w[i][o]` (times Wᵀ).
#[inline(always)]
fn matmul_t(b: &[f32], w: &[f32], out: &mut [f32], rows: usize, i_dim: usize, o_dim: usize) {
    gemm_f32(
        (rows, i_dim, o_dim),
        out,
        (i_dim, 1),
        false,
        b,
        (o_dim, 1),
        w,
        (1, o_dim),
    );
}

/// `acc[i][o] += Σ_r a[r][i] b[r][o]`.
#[inline(always)]
fn outer_acc(a: &[f32], b: &[f32], acc: &mut [f32], rows: usize, i_dim: usize, o_dim: usize) {
    gemm_f32(
        (i_dim, o_dim, rows),
        acc,
        (o_dim, 1),
        true,
        a,
        (1, i_dim),
        b,
        (o_dim, 1),
    );
}

/// Per-block forward state kept for the backward sweep.
struct Block {
    /// Input of every layer `[rows][in_l]`.
    inputs: Vec<Vec<f32>>,
    /// σ(β y_l) for hidden layers `[rows][out_l]`.
    sig: Vec<Vec<f32>>,
    /// δ_l of the reverse sweep `[rows][out_l]` and e_l `[rows][in_l]`.
    delta: Vec<Vec<f32>>,
    e: Vec<Vec<f32>>,
    f: Vec<f32>,
    g: Vec<f32>,
}

#[inline(always)]
fn forward_block(arch: &PackedArch, theta: &[f32], x: &[f32], rows: usize, keep: bool) -> Block {
    let offs = arch.offsets();
    let layers = arch.dims.len();
    let ni = arch.input;
    let beta = arch.beta;
    let mut inputs = Vec::with_capacity(layers);
    let mut sig = Vec::with_capacity(layers);
    let mut a = x.to_vec();
    let mut f = vec![0.0; rows];
    for (l, &(i_dim, o_dim)) in arch.dims.iter().enumerate() {
        let input = if arch.skip == Some(l) {
            let prev = i_dim - ni;
            let mut cat = vec![0.0; rows * i_dim];
            for ((cr, ar), xr) in cat
                .chunks_exact_mut(i_dim)
                .zip(a.chunks_exact(prev))
                .zip(x.chunks_exact(ni))
            {
                let (head, tail) = cr.split_at_mut(prev);
                for (c, &v) in head.iter_mut().zip(ar) {
                    *c = v * INV_SQRT2;
                }
                for (c, &v) in tail.iter_mut().zip(xr) {
                    *c = v * INV_SQRT2;
                }
            }
            cat
        } else {
            a
        };
        let w = &theta[offs[l]..offs[l] + i_dim * o_dim];
        let b = &theta[offs[l] + i_dim * o_dim..offs[l] + i_dim * o_dim + o_dim];
        let mut y = Vec::with_capacity(rows * o_dim);
        for _ in 0..rows {
            y.extend_from_slice(b);
        }
        matmul(&input, w, &mut y, rows, i_dim, o_dim);
        if l + 1 < layers {
            let mut s = vec![0.0f32; y.len()];
            a = vec![0.0f32; y.len()];
            // Indexed writes (no push) so this loop vectorises.
            for ((av, sv), &v) in a.iter_mut().zip(s.iter_mut()).zip(&y) {
                let (sp, sg) = softplus_sigmoid(v, beta);
                *av = sp;
                *sv = sg;
            }
            sig.push(s);
        } else {
            f.copy_from_slice(&y[..rows]);
            a = Vec::new();
        }
        inputs.push(input);
    }
    // Reverse sweep for g = ∂f/∂x.
    let mut delta: Vec<Vec<f32>> = vec![Vec::new(); layers];
    let mut e: Vec<Vec<f32>> = vec![Vec::new(); layers];
    delta[layers - 1] = vec![1.0; rows];
    let mut gx = vec![0.0f32; rows * ni];
    for l in (0..layers).rev() {
        let (i_dim, o_dim) = arch.dims[l];
        let w = &theta[offs[l]..offs[l] + i_dim * o_dim];
        let mut el = vec![0.0; rows * i_dim];
        matmul_t(&delta[l], w, &mut el, rows, i_dim, o_dim);
        let prev = if arch.skip == Some(l) {
            i_dim - ni
        } else {
            i_dim
        };
        if arch.skip == Some(l) {
            for r in 0..rows {
                for k in 0..ni {
                    gx[r * ni + k] += el[r * i_dim + prev + k] * INV_SQRT2;
                }
            }
        }
        if l > 0 {
            let s = &sig[l - 1];
            let scale = if arch.skip == Some(l) { INV_SQRT2 } else { 1.0 };
            let mut d = vec![0.0; rows * prev];
            for ((dr, er), sr) in d
                .chunks_exact_mut(prev)
                .zip(el.chunks_exact(i_dim))
                .zip(s.chunks_exact(prev))
            {
                for ((dv, &ev), &sv) in dr.iter_mut().zip(er).zip(sr) {
                    *dv = ev * scale * sv;
                }
            }
            delta[l - 1] = d;
        } else {
            for r in 0..rows {
                for k in 0..ni {
                    gx[r * ni + k] += el[r * i_dim + k];
                }
            }
        }
        e[l] = el;
    }
    let mut g = vec![0.0; rows * 3];
    for r in 0..rows {
        g[r * 3..r * 3 + 3].copy_from_slice(&gx[r * ni..r * ni + 3]);
    }
    if !keep {
        return Block {
            inputs: Vec::new(),
            sig: Vec::new(),
            delta: Vec::new(),
            e: Vec::new(),
            f,
            g,
        };
    }
    Block {
        inputs,
        sig,
        delta,
        e,
        f,
        g,
    }
}

/// Backward of one block: adds to `theta_grad` and writes `x_grad`.
#[inline(always)]
fn backward_block(
    arch: &PackedArch,
    theta: &[f32],
    x: &[f32],
    rows: usize,
    f_bar: &[f32],
    g_bar: &[f32],
    theta_grad: &mut [f32],
    x_grad: &mut [f32],
) {
    let blk = forward_block(arch, theta, x, rows, true);
    let offs = arch.offsets();
    let layers = arch.dims.len();
    let ni = arch.input;
    let beta = arch.beta;
    // ḡ padded to the input width.
    let mut gpad = vec![0.0f32; rows * ni];
    for r in 0..rows {
        gpad[r * ni..r * ni + 3].copy_from_slice(&g_bar[r * 3..r * 3 + 3]);
    }
    // Adjoint of the reverse sweep, l = 0 → L−1.
    let mut y_inj: Vec<Vec<f32>> = vec![Vec::new(); layers];
    let mut e_bar = gpad.clone(); // ē_0 (in_0 = I)
    for l in 0..layers {
        let (i_dim, o_dim) = arch.dims[l];
        let w = &theta[offs[l]..offs[l] + i_dim * o_dim];
        // W̄_l += ē_lᵀ δ_l
        outer_acc(
            &e_bar,
            &blk.delta[l],
            &mut theta_grad[offs[l]..offs[l] + i_dim * o_dim],
            rows,
            i_dim,
            o_dim,
        );
        if l + 1 == layers {
            break;
        }
        // δ̄_l = ē_l W_l
        let mut d_bar = vec![0.0f32; rows * o_dim];
        matmul(&e_bar, w, &mut d_bar, rows, i_dim, o_dim);
        // δ_l = e_{l+1}^a ⊙ σ_l  (e^a = head of e_{l+1}, /√2 at the skip)
        let (ni1, _) = arch.dims[l + 1];
        let skip = arch.skip == Some(l + 1);
        let scale = if skip { INV_SQRT2 } else { 1.0 };
        let e_next = &blk.e[l + 1];
        let s = &blk.sig[l];
        let mut next = vec![0.0f32; rows * ni1];
        let mut inj = vec![0.0f32; rows * o_dim];
        // Row slices zipped (no index arithmetic) so the loops vectorise.
        for ((((nx, ij), db), sv), (ea, gp)) in next
            .chunks_exact_mut(ni1)
            .zip(inj.chunks_exact_mut(o_dim))
            .zip(d_bar.chunks_exact(o_dim))
            .zip(s.chunks_exact(o_dim))
            .zip(e_next.chunks_exact(ni1).zip(gpad.chunks_exact(ni)))
        {
            let (head, tail) = nx.split_at_mut(o_dim);
            for ((((h, i), &d), &sg), &e) in
                head.iter_mut().zip(ij.iter_mut()).zip(db).zip(sv).zip(ea)
            {
                *h = d * sg * scale;
                // σ̄ = δ̄ ⊙ e^a; ȳ += σ̄ β σ (1 − σ)
                *i = d * (e * scale) * beta * sg * (1.0 - sg);
            }
            if skip {
                for (t, &g) in tail.iter_mut().zip(gp) {
                    *t = g * INV_SQRT2;
                }
            }
        }
        y_inj[l] = inj;
        e_bar = next;
    }
    // Value backprop with the injected ȳ, l = L−1 → 0.
    let mut y_bar: Vec<f32> = f_bar[..rows].to_vec(); // out_{L−1} = 1
    let xg = &mut x_grad[..rows * ni];
    xg.iter_mut().for_each(|v| *v = 0.0);
    for l in (0..layers).rev() {
        let (i_dim, o_dim) = arch.dims[l];
        let w = &theta[offs[l]..offs[l] + i_dim * o_dim];
        outer_acc(
            &blk.inputs[l],
            &y_bar,
            &mut theta_grad[offs[l]..offs[l] + i_dim * o_dim],
            rows,
            i_dim,
            o_dim,
        );
        let bg = &mut theta_grad[offs[l] + i_dim * o_dim..offs[l] + i_dim * o_dim + o_dim];
        for yr in y_bar.chunks_exact(o_dim) {
            for (b, &y) in bg.iter_mut().zip(yr) {
                *b += y;
            }
        }
        let mut in_bar = vec![0.0f32; rows * i_dim];
        matmul_t(&y_bar, w, &mut in_bar, rows, i_dim, o_dim);
        let prev = if arch.skip == Some(l) {
            i_dim - ni
        } else {
            i_dim
        };
        let scale = if arch.skip == Some(l) { INV_SQRT2 } else { 1.0 };
        if arch.skip == Some(l) {
            for r in 0..rows {
                for k in 0..ni {
                    xg[r * ni + k] += in_bar[r * i_dim + prev + k] * INV_SQRT2;
                }
            }
        }
        if l == 0 {
            for r in 0..rows {
                for k in 0..ni {
                    xg[r * ni + k] += in_bar[r * i_dim + k];
                }
            }
            break;
        }
        let s = &blk.sig[l - 1];
        let inj = &y_inj[l - 1];
        let mut next = vec![0.0f32; rows * prev];
        for (((nx, ib), sv), ij) in next
            .chunks_exact_mut(prev)
            .zip(in_bar.chunks_exact(i_dim))
            .zip(s.chunks_exact(prev))
            .zip(inj.chunks_exact(prev))
        {
            for (((n, &b), &sg), &j) in nx.iter_mut().zip(ib).zip(sv).zip(ij) {
                *n = (b * scale).mul_add(sg, j);
            }
        }
        y_bar = next;
    }
}

/// [`forward_block`] compiled for AVX2 + FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn forward_block_avx2(arch: &PackedArch, theta: &[f32], x: &[f32], rows: usize) -> Block {
    forward_block(arch, theta, x, rows, false)
}

/// [`backward_block`] compiled for AVX2 + FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn backward_block_avx2(
    arch: &PackedArch,
    theta: &[f32],
    x: &[f32],
    rows: usize,
    f_bar: &[f32],
    g_bar: &[f32],
    theta_grad: &mut [f32],
    x_grad: &mut [f32],
) {
    backward_block(arch, theta, x, rows, f_bar, g_bar, theta_grad, x_grad)
}

fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

fn run_forward_block(
    avx2: bool,
    arch: &PackedArch,
    theta: &[f32],
    x: &[f32],
    rows: usize,
) -> Block {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: the CPU supports AVX2 and FMA (checked by `has_avx2`).
        return unsafe { forward_block_avx2(arch, theta, x, rows) };
    }
    let _ = avx2;
    forward_block(arch, theta, x, rows, false)
}

fn run_backward_block(
    avx2: bool,
    arch: &PackedArch,
    theta: &[f32],
    x: &[f32],
    rows: usize,
    f_bar: &[f32],
    g_bar: &[f32],
    theta_grad: &mut [f32],
    x_grad: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: the CPU supports AVX2 and FMA (checked by `has_avx2`).
        return unsafe {
            backward_block_avx2(arch, theta, x, rows, f_bar, g_bar, theta_grad, x_grad)
        };
    }
    let _ = avx2;
    backward_block(arch, theta, x, rows, f_bar, g_bar, theta_grad, x_grad)
}

/// Forward for all parts: `x [P][M][I]`, `theta [P][K]` → `[P][M][4]`
/// (f, ∂f/∂x₀, ∂f/∂x₁, ∂f/∂x₂).
pub fn forward(arch: &PackedArch, parts: usize, rows: usize, x: &[f32], theta: &[f32]) -> Vec<f32> {
    let ni = arch.input;
    let k = arch.packed_len();
    let mut out = vec![0.0f32; parts * rows * 4];
    let avx2 = has_avx2();
    out.par_chunks_mut(rows * 4).enumerate().for_each(|(p, o)| {
        let _ftz = crate::runtime::FlushSubnormals::on_this_thread();
        let th = &theta[p * k..(p + 1) * k];
        let xp = &x[p * rows * ni..(p + 1) * rows * ni];
        let mut start = 0;
        while start < rows {
            let n = BLOCK.min(rows - start);
            let blk = run_forward_block(avx2, arch, th, &xp[start * ni..(start + n) * ni], n);
            for r in 0..n {
                o[(start + r) * 4] = blk.f[r];
                o[(start + r) * 4 + 1..(start + r) * 4 + 4]
                    .copy_from_slice(&blk.g[r * 3..r * 3 + 3]);
            }
            start += n;
        }
    });
    out
}

/// Backward for all parts: `grad_out [P][M][4]` → (`x_grad [P][M][I]`, `theta_grad [P][K]`).
pub fn backward(
    arch: &PackedArch,
    parts: usize,
    rows: usize,
    x: &[f32],
    theta: &[f32],
    grad_out: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    let ni = arch.input;
    let k = arch.packed_len();
    let mut xg = vec![0.0f32; parts * rows * ni];
    let mut tg = vec![0.0f32; parts * k];
    let avx2 = has_avx2();
    xg.par_chunks_mut(rows * ni)
        .zip(tg.par_chunks_mut(k))
        .enumerate()
        .for_each(|(p, (xgp, tgp))| {
            let _ftz = crate::runtime::FlushSubnormals::on_this_thread();
            let th = &theta[p * k..(p + 1) * k];
            let xp = &x[p * rows * ni..(p + 1) * rows * ni];
            let go = &grad_out[p * rows * 4..(p + 1) * rows * 4];
            let mut start = 0;
            let mut fb = vec![0.0f32; BLOCK];
            let mut gb = vec![0.0f32; BLOCK * 3];
            while start < rows {
                let n = BLOCK.min(rows - start);
                for r in 0..n {
                    fb[r] = go[(start + r) * 4];
                    gb[r * 3..r * 3 + 3]
                        .copy_from_slice(&go[(start + r) * 4 + 1..(start + r) * 4 + 4]);
                }
                run_backward_block(
                    avx2,
                    arch,
                    th,
                    &xp[start * ni..(start + n) * ni],
                    n,
                    &fb,
                    &gb,
                    tgp,
                    &mut xgp[start * ni..(start + n) * ni],
                );
                start += n;
            }
        });
    (xg, tg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_and_log_are_accurate() {
        for k in 0..=8700 {
            let x = -(k as f32) * 0.01;
            let (a, b) = (exp_neg(x), x.exp());
            assert!((a - b).abs() <= 3e-7 * b + 1e-37, "exp({x}): {a} vs {b}");
        }
        for k in 0..=1000 {
            let e = k as f32 * 1e-3;
            let (a, b) = (ln_1p_unit(e), e.ln_1p());
            assert!(
                (a - b).abs() <= 3e-7 * b.max(1e-30),
                "ln1p({e}): {a} vs {b}"
            );
        }
    }

    #[test]
    fn fused_activation_matches_separate_formulas() {
        for &beta in &[10.0f32, 100.0] {
            for k in -400..400 {
                let y = k as f32 * 1e-3;
                let (sp, sg) = softplus_sigmoid(y, beta);
                assert!((sp - softplus(y, beta)).abs() < 1e-6, "softplus at {y}");
                assert!((sg - sigmoid(beta * y)).abs() < 1e-6, "sigmoid at {y}");
            }
        }
    }

    #[test]
    fn simd_and_portable_paths_agree() {
        let arch = PackedArch {
            dims: vec![(7, 16), (16, 9), (16, 16), (16, 1)],
            skip: Some(2),
            input: 7,
            beta: 100.0,
        };
        let k = arch.packed_len();
        let mut r = unif_core::init::SplitMix64::new(5);
        let theta: Vec<f32> = (0..k).map(|_| (r.normal() * 0.3) as f32).collect();
        let x: Vec<f32> = (0..7 * 50).map(|_| (r.normal() * 0.1) as f32).collect();
        let a = forward_block(&arch, &theta, &x, 50, false);
        let b = run_forward_block(has_avx2(), &arch, &theta, &x, 50);
        for (u, v) in a.f.iter().chain(&a.g).zip(b.f.iter().chain(&b.g)) {
            assert!((u - v).abs() < 1e-5);
        }
    }
}
