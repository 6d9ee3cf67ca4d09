//! CPU kernels of the fused part-MLP op: value and input-gradient forward,
//! and the hand-derived backward of both (a second-order pass written out),
//! so training needs no double backward.
//!
//! Per part and row: `a_0 = x` (input I), layer l: `in_l = a_l` (or
//! `cat(a_l, x)/√2` at the skip layer), `y_l = in_l W_l + b_l`,
//! `a_{l+1} = softplus_β(y_l)`; `f = y_{L−1}`. The spatial gradient
//! `g = ∂f/∂x[0..3]` comes from a reverse sweep `e_l = δ_l W_lᵀ`,
//! `δ_{l−1} = e_l^a ⊙ σ(β y_{l−1})`. Weights of a part are packed as
//! `θ = [W_0 (in×out, row-major), b_0, W_1, b_1, …]`.
//!
//! Three code paths ([`SimdPath`]), the best the CPU supports chosen at run
//! time ([`simd_path`], overridable with [`force_simd_path`]):
//! - `portable`: the `gemm` crate's matmul and plain loops with
//!   [`unif_core::fast_math`] (any CPU; the reference of the other two);
//! - `avx2` (AVX2 + FMA) and `avx512` (AVX-512F): this file's
//!   register-tiled matmul micro-kernels (6 rows × 16 / 64 columns), the
//!   activation phase by phase over chunks of 32 / 16 vectors
//!   (`simd::activate`, bit for bit `fast_math::fma::softplus_sigmoid`)
//!   and the other loops compiled for that instruction set, with fused
//!   multiply-add.
//!
//! A call's work is split into tasks of up to [`CHUNK_ROWS`] rows of one
//! part (each backward task with its own θ̄, summed per part in chunk order
//! afterwards, so results do not depend on the thread count; longer tasks
//! at large widths, [`backward_chunk_rows`]), and a task's
//! rows go through in blocks of [`BLOCK_ROWS`]; every buffer a block needs
//! (all layers' inputs, σ and δ, one layer's e, the backward's adjoints and the transposed
//! weights) lives in one `Workspace` per thread, kept between tasks and
//! calls: the block and layer loops allocate nothing. The backward recomputes the
//! block's forward: keeping a whole batch's activations would take about
//! 10 KiB a row, 12 GiB at the paper batch, and keeping them for a block of
//! rows in all 20 parts at once, with the union and losses in between,
//! made the step slower on a 2-core Zen 3 (docs/training.md). Rows whose
//! output gradient is exactly zero are left out of the backward (they add
//! exactly zero): at a surface point the union gives zero weight to parts
//! far from it (`crate::fused_losses`), about half of the surface rows'
//! parts. So are rows whose output gradient is negligible: in every
//! component at most a fraction ([`NEGLIGIBLE_GRADIENT`], 2⁻²⁴, by
//! default) of that component's largest magnitude over the part's rows,
//! a contribution below f32's rounding of the largest row's (parts more
//! than about 8 cm from a surface point in SDF); 0 skips exactly zero
//! rows alone. The forward, given the rows whose ∂f/∂x only the soft union
//! reads ([`UnionRows`]: surface rows), runs the value alone there for
//! every part, and the reverse sweep again only for the parts whose share
//! of the union's gradient is not negligible (about 85 % of those part
//! rows are left out at the paper batch).

// SIMD dispatch (`#[target_feature]` functions called after run-time
// detection) and the gemm micro-kernels need unsafe; every block says why it
// is sound.
#![allow(unsafe_code)]

use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};
use std::time::Instant;

use rayon::prelude::*;
use unif_core::fast_math;

use crate::fused_losses::UnionRows;

/// Shape of the packed network.
#[derive(Debug, Clone, PartialEq)]
pub struct PackedArch {
    /// (in, out) of every layer.
    pub dims: Vec<(usize, usize)>,
    /// Layer whose input is `cat(a, x)/√2`, if any.
    pub skip: Option<usize>,
    /// Width of the network input x (what a skip layer concatenates again).
    pub input: usize,
    /// β of the Softplus(β) activations.
    pub beta: f32,
}

impl PackedArch {
    /// Floats per part in θ.
    pub fn packed_len(&self) -> usize {
        self.dims.iter().map(|(i, o)| i * o + o).sum()
    }
    /// Offset of every layer's `W` in θ (its `b` follows it).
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
    /// Floating-point operations of the matrix products (2 per
    /// multiply-add) of [`forward`] and of [`backward`] for `rows` rows of
    /// one part: the forward is 2 products a layer (value, reverse sweep),
    /// the backward recomputes it and adds 4 a layer.
    pub fn matmul_flops(&self, rows: usize) -> (u64, u64) {
        let per_row: u64 = self.dims.iter().map(|&(i, o)| 2 * (i * o) as u64).sum();
        let last = self.dims.last().map_or(0, |&(i, o)| 2 * (i * o) as u64);
        // Forward: every layer's value product and reverse-sweep product.
        let fwd = 2 * per_row * rows as u64;
        // Backward: the forward again, ē-sweep (W̄ and δ̄, no δ̄ at the last
        // layer), value backprop (W̄ and the input adjoint).
        let bwd = fwd + (2 * per_row - last) * rows as u64 + 2 * per_row * rows as u64;
        (fwd, bwd)
    }
}

/// Rows processed together: a block's buffers (about 2400 floats a row at
/// width 64, 0.61 MB, beside 0.12 MB of transposed weights) stay in a
/// core's L2 (1 MB on Zen 5, 1.25–2 MB on recent Xeons; 128 rows' 1.45 MB,
/// with e then kept for every layer, did not, and measured 1–2 % slower on
/// a Zen 5; docs/training.md).
pub const BLOCK_ROWS: usize = 64;
/// Rows of one part given to one task (8192, a multiple of
/// [`BLOCK_ROWS`]): a part's rows split into tasks of about 30 ms each at
/// the paper batch, so that no thread waits long for the last one.
pub const CHUNK_ROWS: usize = 128 * BLOCK_ROWS;
/// Most floats the backward's per-task θ̄ take together (64 MiB): at
/// large widths a part's rows go out in fewer, longer tasks.
const PARTIAL_FLOATS: usize = 16 << 20;

/// Rows of one part in one backward task: [`CHUNK_ROWS`], or more where
/// `parts` × chunks × `k` (θ̄ floats a part) would pass 16 M floats;
/// a function of the shapes only, so results do not depend on threads.
pub fn backward_chunk_rows(rows: usize, parts: usize, k: usize) -> usize {
    let max_chunks = (PARTIAL_FLOATS / (parts * k).max(1)).max(1);
    rows.div_ceil(max_chunks)
        .next_multiple_of(BLOCK_ROWS)
        .max(CHUNK_ROWS)
}

/// Rows of a row-major lhs that a product takes at a time (a multiple of
/// the micro-kernels' 6-row tiles).
const SLAB: usize = 48;
const INV_SQRT2: f32 = std::f32::consts::FRAC_1_SQRT_2;

/// `$body` in two copies, `$scale` bound to the skip layer's 1/√2 in one
/// and to 1 in the other, whose multiplies by 1 the compiler drops (x · 1
/// = x exactly): a layer without the skip pays no multiply for it.
macro_rules! skip_scaled {
    ($skip:expr, |$scale:ident| $body:block) => {
        if $skip {
            let $scale = INV_SQRT2;
            $body
        } else {
            let $scale = 1.0f32;
            $body
        }
    };
}

/// The kernel's instruction-set paths.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SimdPath {
    /// The `gemm` crate's matmul and plain loops; any CPU, the reference.
    Portable,
    /// This file's micro-kernels for x86-64 AVX2 + FMA.
    Avx2Fma,
    /// This file's micro-kernels for x86-64 AVX-512F.
    Avx512,
}

impl SimdPath {
    /// Every path, slowest first.
    pub const ALL: [SimdPath; 3] = [SimdPath::Portable, SimdPath::Avx2Fma, SimdPath::Avx512];

    /// Name used by `--simd` and in reports: `portable`, `avx2`, `avx512`.
    pub fn name(self) -> &'static str {
        match self {
            SimdPath::Portable => "portable",
            SimdPath::Avx2Fma => "avx2",
            SimdPath::Avx512 => "avx512",
        }
    }

    /// The path named `s` ([`SimdPath::name`]), if any.
    pub fn parse(s: &str) -> Option<SimdPath> {
        SimdPath::ALL.into_iter().find(|p| p.name() == s)
    }

    /// CPU features the path needs.
    pub fn needs(self) -> &'static str {
        match self {
            SimdPath::Portable => "nothing",
            SimdPath::Avx2Fma => "x86-64 with AVX2 and FMA",
            SimdPath::Avx512 => "x86-64 with AVX-512F, AVX2 and FMA",
        }
    }

    /// Whether this CPU (and OS) can run the path.
    pub fn is_supported(self) -> bool {
        match self {
            SimdPath::Portable => true,
            #[cfg(target_arch = "x86_64")]
            SimdPath::Avx2Fma => {
                std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            SimdPath::Avx512 => {
                SimdPath::Avx2Fma.is_supported() && std::is_x86_feature_detected!("avx512f")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The fastest supported path.
    pub fn detected() -> SimdPath {
        SimdPath::ALL
            .into_iter()
            .rev()
            .find(|p| p.is_supported())
            .unwrap_or(SimdPath::Portable)
    }

    /// Supported paths, slowest first.
    pub fn supported() -> Vec<SimdPath> {
        SimdPath::ALL
            .into_iter()
            .filter(|p| p.is_supported())
            .collect()
    }
}

impl std::fmt::Display for SimdPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A forced path this CPU cannot run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "the fused kernel's '{path}' path needs {needs}, which this CPU does not have; supported here: {supported}"
)]
pub struct UnsupportedPath {
    /// The path that was forced.
    pub path: SimdPath,
    needs: &'static str,
    supported: String,
}

/// 0: automatic, else 1 + index in [`SimdPath::ALL`].
static FORCED: AtomicU8 = AtomicU8::new(0);

/// Makes [`forward`] and [`backward`] use `path` (`None`: the detected best)
/// for the rest of the process; refuses a path the CPU cannot run.
pub fn force_simd_path(path: Option<SimdPath>) -> Result<(), UnsupportedPath> {
    let code = match path {
        None => 0,
        Some(p) if p.is_supported() => 1 + SimdPath::ALL.iter().position(|&q| q == p).unwrap_or(0),
        Some(p) => {
            return Err(UnsupportedPath {
                path: p,
                needs: p.needs(),
                supported: SimdPath::supported()
                    .iter()
                    .map(|p| p.name())
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
    };
    FORCED.store(code as u8, Ordering::Relaxed);
    Ok(())
}

/// The path [`forward`] and [`backward`] use.
pub fn simd_path() -> SimdPath {
    match FORCED.load(Ordering::Relaxed) {
        0 => SimdPath::detected(),
        k => SimdPath::ALL[(k as usize - 1).min(2)],
    }
}

static MATMUL_FLOPS: AtomicU64 = AtomicU64::new(0);
static FORWARD_NS: AtomicU64 = AtomicU64::new(0);
static BACKWARD_NS: AtomicU64 = AtomicU64::new(0);
static BACKWARD_ROWS: AtomicU64 = AtomicU64::new(0);
static SKIPPED_ROWS: AtomicU64 = AtomicU64::new(0);
static UNION_ROWS: AtomicU64 = AtomicU64::new(0);
static UNION_SKIPPED: AtomicU64 = AtomicU64::new(0);

/// Totals over every [`forward`] / [`backward`] call since the last
/// [`reset_kernel_stats`] (all threads).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct KernelStats {
    /// Floating-point operations of the matrix products actually issued.
    pub matmul_flops: u64,
    /// Wall time inside [`forward`], seconds.
    pub forward_seconds: f64,
    /// Wall time inside [`backward`], seconds.
    pub backward_seconds: f64,
    /// Rows (part × row) the backward was given.
    pub backward_rows: u64,
    /// Of those, rows skipped because their output gradient is exactly zero.
    pub skipped_rows: u64,
    /// Part rows the forward was given as union rows ([`UnionRows`]).
    pub union_rows: u64,
    /// Of those, rows whose reverse sweep was left out (negligible share).
    pub union_skipped: u64,
}

/// The totals since the last [`reset_kernel_stats`].
pub fn kernel_stats() -> KernelStats {
    KernelStats {
        matmul_flops: MATMUL_FLOPS.load(Ordering::Relaxed),
        forward_seconds: FORWARD_NS.load(Ordering::Relaxed) as f64 * 1e-9,
        backward_seconds: BACKWARD_NS.load(Ordering::Relaxed) as f64 * 1e-9,
        backward_rows: BACKWARD_ROWS.load(Ordering::Relaxed),
        skipped_rows: SKIPPED_ROWS.load(Ordering::Relaxed),
        union_rows: UNION_ROWS.load(Ordering::Relaxed),
        union_skipped: UNION_SKIPPED.load(Ordering::Relaxed),
    }
}

/// Sets the totals to zero (call before a measured step).
pub fn reset_kernel_stats() {
    MATMUL_FLOPS.store(0, Ordering::Relaxed);
    FORWARD_NS.store(0, Ordering::Relaxed);
    BACKWARD_NS.store(0, Ordering::Relaxed);
    BACKWARD_ROWS.store(0, Ordering::Relaxed);
    SKIPPED_ROWS.store(0, Ordering::Relaxed);
    UNION_ROWS.store(0, Ordering::Relaxed);
    UNION_SKIPPED.store(0, Ordering::Relaxed);
}

/// `dst[m×n] (+)= lhs[m×k] · rhs[k×n]` with (row, column) strides, through
/// the `gemm` crate (the CPU matmul burn's Flex backend uses), single-threaded
/// (the caller parallelises over parts).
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

/// Largest index a strided `rows × cols` operand touches, plus one.
fn extent(rows: usize, cols: usize, rs: usize, cs: usize) -> usize {
    (rows - 1) * rs + (cols - 1) * cs + 1
}

/// Checks a [`Isa::gemm`] call's operands against their slices.
fn check_gemm(
    (m, n, k): (usize, usize, usize),
    dst: &[f32],
    drs: usize,
    add: Addend<'_>,
    lhs: &[f32],
    (lrs, lcs): (usize, usize),
    rhs: &[f32],
    rrs: usize,
) {
    assert!(extent(m, n, drs, 1) <= dst.len(), "gemm dst out of bounds");
    if let Addend::Row(b) = add {
        assert!(n <= b.len(), "gemm addend row shorter than n");
    }
    if k > 0 {
        assert!(
            extent(m, k, lrs, lcs) <= lhs.len(),
            "gemm lhs out of bounds"
        );
        assert!(extent(k, n, rrs, 1) <= rhs.len(), "gemm rhs out of bounds");
    }
}

/// What differs between the paths: the matmul and the activation's
/// arithmetic (plain or fused multiply-add).
trait Isa: Copy {
    /// `dst[m×n] = lhs[m×k] · rhs[k×n] + add` (the product summed first,
    /// then the addend added once); dst and rhs rows are contiguous with
    /// row strides `drs`, `rrs`; lhs element (i, p) is `lhs[i·lrs + p·lcs]`.
    fn gemm(
        self,
        mnk: (usize, usize, usize),
        dst: &mut [f32],
        drs: usize,
        add: Addend<'_>,
        lhs: &[f32],
        lstrides: (usize, usize),
        rhs: &[f32],
        rrs: usize,
    );
    /// `h = scale · softplus_β(y)`, `sig = σ(βy)` elementwise over slices
    /// of one length.
    fn activate(self, y: &[f32], beta: f32, scale: f32, h: &mut [f32], sig: &mut [f32]);
    /// a·b + c.
    fn madd(self, a: f32, b: f32, c: f32) -> f32;
}

/// What a product's result is added to ([`Isa::gemm`]).
#[derive(Clone, Copy)]
enum Addend<'a> {
    /// Nothing: dst is overwritten.
    Zero,
    /// dst's own values (accumulate).
    Dst,
    /// One row of at least n values, the same for every row of dst (a
    /// layer's bias): the same sums as dst filled with it and accumulated,
    /// without writing dst first.
    Row(&'a [f32]),
}

#[derive(Clone, Copy)]
struct Portable;

impl Isa for Portable {
    #[inline(always)]
    fn gemm(
        self,
        (m, n, k): (usize, usize, usize),
        dst: &mut [f32],
        drs: usize,
        add: Addend<'_>,
        lhs: &[f32],
        lstrides: (usize, usize),
        rhs: &[f32],
        rrs: usize,
    ) {
        if m == 0 || n == 0 {
            return;
        }
        let accumulate = match add {
            Addend::Zero => false,
            Addend::Dst => true,
            Addend::Row(b) => {
                // The gemm crate adds dst only: the row copied into it first.
                for i in 0..m {
                    dst[i * drs..i * drs + n].copy_from_slice(&b[..n]);
                }
                true
            }
        };
        gemm_f32(
            (m, n, k),
            dst,
            (drs, 1),
            accumulate,
            lhs,
            lstrides,
            rhs,
            (rrs, 1),
        );
    }
    #[inline(always)]
    fn activate(self, y: &[f32], beta: f32, scale: f32, h: &mut [f32], sig: &mut [f32]) {
        activate_portable(y, beta, scale, h, sig)
    }
    #[inline(always)]
    fn madd(self, a: f32, b: f32, c: f32) -> f32 {
        a * b + c
    }
}

/// `dst[i] (+)= Σ_p lhs[i·lrs + p] · rhs[p]`: the n = 1 products (the output
/// layer), as dot products over contiguous rows in 16 lanes.
#[inline(always)]
fn dot_rows(
    m: usize,
    k: usize,
    dst: &mut [f32],
    drs: usize,
    add: Addend<'_>,
    lhs: &[f32],
    lrs: usize,
    rhs: &[f32],
) {
    for i in 0..m {
        let row = &lhs[i * lrs..i * lrs + k];
        let mut acc = [0.0f32; 16];
        let mut rc = row.chunks_exact(16);
        let mut wc = rhs[..k].chunks_exact(16);
        for (a, w) in (&mut rc).zip(&mut wc) {
            for j in 0..16 {
                acc[j] = a[j].mul_add(w[j], acc[j]);
            }
        }
        let mut s: f32 = acc.iter().sum();
        for (&a, &w) in rc.remainder().iter().zip(wc.remainder()) {
            s = a.mul_add(w, s);
        }
        let d = &mut dst[i * drs];
        *d = match add {
            Addend::Zero => s,
            Addend::Dst => *d + s,
            Addend::Row(b) => b[0] + s,
        };
    }
}

macro_rules! simd_isa {
    ($name:ident, $gemm:path, $activate:path) => {
        /// Exists only once [`SimdPath::is_supported`] said yes (built in
        /// [`run_part`] and the rate measurements, after that check).
        #[cfg(target_arch = "x86_64")]
        #[derive(Clone, Copy)]
        struct $name(());

        #[cfg(target_arch = "x86_64")]
        impl Isa for $name {
            #[inline(always)]
            fn gemm(
                self,
                (m, n, k): (usize, usize, usize),
                dst: &mut [f32],
                drs: usize,
                add: Addend<'_>,
                lhs: &[f32],
                (lrs, lcs): (usize, usize),
                rhs: &[f32],
                rrs: usize,
            ) {
                if m == 0 || n == 0 {
                    return;
                }
                check_gemm((m, n, k), dst, drs, add, lhs, (lrs, lcs), rhs, rrs);
                if n == 1 && lcs == 1 && rrs == 1 {
                    return dot_rows(m, k, dst, drs, add, lhs, lrs, rhs);
                }
                // The addend as a pointer and row stride (null: none); dst's
                // from the same pointer the kernel writes through.
                let dp = dst.as_mut_ptr();
                let (ap, ars) = match add {
                    Addend::Zero => (std::ptr::null(), 0),
                    Addend::Dst => (dp.cast_const(), drs),
                    Addend::Row(b) => (b.as_ptr(), 0),
                };
                // SAFETY: the CPU has the path's features (a value of this
                // type exists only then) and every element the micro-kernels
                // touch is inside the bounds just checked (masked lanes
                // beyond a row's n columns are neither read nor written; an
                // addend row holds at least n values, and dst as its own
                // addend is read at each element before that is written).
                unsafe {
                    $gemm(
                        (m, n, k),
                        dp,
                        drs,
                        (ap, ars),
                        lhs.as_ptr(),
                        (lrs, lcs),
                        rhs.as_ptr(),
                        rrs,
                    )
                }
            }
            #[inline(always)]
            fn activate(self, y: &[f32], beta: f32, scale: f32, h: &mut [f32], sig: &mut [f32]) {
                // SAFETY: the CPU has the path's features (as above).
                unsafe { $activate(y, beta, scale, h, sig) }
            }
            #[inline(always)]
            fn madd(self, a: f32, b: f32, c: f32) -> f32 {
                a.mul_add(b, c)
            }
        }
    };
}

simd_isa!(Avx2, simd::gemm_avx2, simd::activate_avx2);
simd_isa!(Avx512, simd::gemm_avx512, simd::activate_avx512);

/// Register-tiled matmul micro-kernels: a tile of MR rows × NV vectors of
/// dst stays in registers over the whole k loop (one rhs row of NV vectors
/// loaded, MR lhs values broadcast, MR·NV fused multiply-adds per step); the
/// last vector of a tile is masked to the columns left.
#[cfg(target_arch = "x86_64")]
// The intrinsics wrappers and micro-kernels below are unsafe one-liners
// whose common contract is stated once on each impl and kernel (`SAFETY
// (all methods)`, `# Safety`) rather than above every block.
#[allow(clippy::undocumented_unsafe_blocks)]
mod simd {
    use std::arch::x86_64::*;
    use std::mem::MaybeUninit;
    use unif_core::fast_math::consts::{
        ATANH_POLY as A, EXP_MIN_ARG, EXP_POLY as T, LN2_HI, LN2_LO, LOG2E, MAGIC,
    };

    pub(super) trait Lanes {
        type V: Copy;
        type M: Copy;
        /// f32 lanes of a vector.
        const N: usize;
        /// Vectors per tile row (dst tile: 6 rows × NV·N columns).
        const NV: usize;
        unsafe fn zero() -> Self::V;
        unsafe fn splat(x: f32) -> Self::V;
        unsafe fn load(p: *const f32) -> Self::V;
        unsafe fn load_m(p: *const f32, m: Self::M) -> Self::V;
        unsafe fn store(p: *mut f32, v: Self::V);
        unsafe fn store_m(p: *mut f32, m: Self::M, v: Self::V);
        unsafe fn fmadd(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
        unsafe fn add(a: Self::V, b: Self::V) -> Self::V;
        /// The first `n` lanes (1 ≤ n ≤ N).
        unsafe fn mask(n: usize) -> Self::M;
        unsafe fn sub(a: Self::V, b: Self::V) -> Self::V;
        unsafe fn mul(a: Self::V, b: Self::V) -> Self::V;
        unsafe fn div(a: Self::V, b: Self::V) -> Self::V;
        unsafe fn or(a: Self::V, b: Self::V) -> Self::V;
        /// `b` where it is NaN, else max(a, b) (`maxps` semantics).
        unsafe fn max(a: Self::V, b: Self::V) -> Self::V;
        /// `a·b` in the lanes where `sel`'s sign bit is set, `a` elsewhere.
        unsafe fn mul_where_negative(sel: Self::V, a: Self::V, b: Self::V) -> Self::V;
        /// `p·2ⁿ`, n an integer in [−126, 127] held as a float (exact while
        /// the result is a normal number, as it always is for e^x, x ≥ −87).
        unsafe fn mul_pow2(p: Self::V, n: Self::V) -> Self::V;
    }

    pub(super) struct Ymm;
    pub(super) struct Zmm;

    static YMM_MASKS: [i32; 16] = [-1, -1, -1, -1, -1, -1, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0];

    // SAFETY (all methods): callers run with AVX2 + FMA enabled and pass
    // pointers valid for the lanes they access.
    impl Lanes for Ymm {
        type V = __m256;
        type M = __m256i;
        const N: usize = 8;
        const NV: usize = 2;
        #[inline(always)]
        unsafe fn zero() -> __m256 {
            unsafe { _mm256_setzero_ps() }
        }
        #[inline(always)]
        unsafe fn splat(x: f32) -> __m256 {
            unsafe { _mm256_set1_ps(x) }
        }
        #[inline(always)]
        unsafe fn load(p: *const f32) -> __m256 {
            unsafe { _mm256_loadu_ps(p) }
        }
        #[inline(always)]
        unsafe fn load_m(p: *const f32, m: __m256i) -> __m256 {
            unsafe { _mm256_maskload_ps(p, m) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: __m256) {
            unsafe { _mm256_storeu_ps(p, v) }
        }
        #[inline(always)]
        unsafe fn store_m(p: *mut f32, m: __m256i, v: __m256) {
            unsafe { _mm256_maskstore_ps(p, m, v) }
        }
        #[inline(always)]
        unsafe fn fmadd(a: __m256, b: __m256, c: __m256) -> __m256 {
            unsafe { _mm256_fmadd_ps(a, b, c) }
        }
        #[inline(always)]
        unsafe fn add(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_add_ps(a, b) }
        }
        #[inline(always)]
        unsafe fn mask(n: usize) -> __m256i {
            unsafe { _mm256_loadu_si256(YMM_MASKS.as_ptr().add(8 - n) as *const __m256i) }
        }
        #[inline(always)]
        unsafe fn sub(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_sub_ps(a, b) }
        }
        #[inline(always)]
        unsafe fn mul(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_mul_ps(a, b) }
        }
        #[inline(always)]
        unsafe fn div(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_div_ps(a, b) }
        }
        #[inline(always)]
        unsafe fn or(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_or_ps(a, b) }
        }
        #[inline(always)]
        unsafe fn max(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_max_ps(a, b) }
        }
        #[inline(always)]
        unsafe fn mul_where_negative(sel: __m256, a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_blendv_ps(a, _mm256_mul_ps(a, b), sel) }
        }
        /// n added to p's exponent bits: no multiply (NaN's n converts to
        /// 0x80000000, which the shift makes 0, so p's NaN stays).
        #[inline(always)]
        unsafe fn mul_pow2(p: __m256, n: __m256) -> __m256 {
            unsafe {
                let k = _mm256_slli_epi32::<23>(_mm256_cvtps_epi32(n));
                _mm256_castsi256_ps(_mm256_add_epi32(_mm256_castps_si256(p), k))
            }
        }
    }

    // SAFETY (all methods): callers run with AVX-512F enabled and pass
    // pointers valid for the lanes they access.
    impl Lanes for Zmm {
        type V = __m512;
        type M = __mmask16;
        const N: usize = 16;
        const NV: usize = 4;
        #[inline(always)]
        unsafe fn zero() -> __m512 {
            unsafe { _mm512_setzero_ps() }
        }
        #[inline(always)]
        unsafe fn splat(x: f32) -> __m512 {
            unsafe { _mm512_set1_ps(x) }
        }
        #[inline(always)]
        unsafe fn load(p: *const f32) -> __m512 {
            unsafe { _mm512_loadu_ps(p) }
        }
        #[inline(always)]
        unsafe fn load_m(p: *const f32, m: __mmask16) -> __m512 {
            unsafe { _mm512_maskz_loadu_ps(m, p) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: __m512) {
            unsafe { _mm512_storeu_ps(p, v) }
        }
        #[inline(always)]
        unsafe fn store_m(p: *mut f32, m: __mmask16, v: __m512) {
            unsafe { _mm512_mask_storeu_ps(p, m, v) }
        }
        #[inline(always)]
        unsafe fn fmadd(a: __m512, b: __m512, c: __m512) -> __m512 {
            unsafe { _mm512_fmadd_ps(a, b, c) }
        }
        #[inline(always)]
        unsafe fn add(a: __m512, b: __m512) -> __m512 {
            unsafe { _mm512_add_ps(a, b) }
        }
        #[inline(always)]
        unsafe fn mask(n: usize) -> __mmask16 {
            ((1u32 << n) - 1) as __mmask16
        }
        #[inline(always)]
        unsafe fn sub(a: __m512, b: __m512) -> __m512 {
            unsafe { _mm512_sub_ps(a, b) }
        }
        #[inline(always)]
        unsafe fn mul(a: __m512, b: __m512) -> __m512 {
            unsafe { _mm512_mul_ps(a, b) }
        }
        #[inline(always)]
        unsafe fn div(a: __m512, b: __m512) -> __m512 {
            unsafe { _mm512_div_ps(a, b) }
        }
        #[inline(always)]
        unsafe fn or(a: __m512, b: __m512) -> __m512 {
            unsafe {
                _mm512_castsi512_ps(_mm512_or_si512(
                    _mm512_castps_si512(a),
                    _mm512_castps_si512(b),
                ))
            }
        }
        #[inline(always)]
        unsafe fn max(a: __m512, b: __m512) -> __m512 {
            unsafe { _mm512_max_ps(a, b) }
        }
        /// One masked multiply (the product only in the negative lanes)
        /// instead of a multiply and a blend.
        #[inline(always)]
        unsafe fn mul_where_negative(sel: __m512, a: __m512, b: __m512) -> __m512 {
            unsafe {
                let neg = _mm512_cmplt_epi32_mask(_mm512_castps_si512(sel), _mm512_setzero_si512());
                _mm512_mask_mul_ps(a, neg, a, b)
            }
        }
        /// `vscalefps`: p·2^⌊n⌋ in one instruction, in place of the
        /// exponent's integer add, shift and multiply (the same product:
        /// scaling a normal result by a power of two is exact either way).
        #[inline(always)]
        unsafe fn mul_pow2(p: __m512, n: __m512) -> __m512 {
            unsafe { _mm512_scalef_ps(p, n) }
        }
    }

    /// One MR × NV tile: `dst = lhs[MR × k] · rhs[k × cols] + add`, the
    /// addend `(pointer, row stride)` read after the sum (null: none; it
    /// may be dst itself).
    #[inline(always)]
    unsafe fn tile<L: Lanes, const MR: usize, const NV: usize, const MASKED: bool>(
        k: usize,
        dst: *mut f32,
        drs: usize,
        (add, ars): (*const f32, usize),
        lhs: *const f32,
        (lrs, lcs): (usize, usize),
        rhs: *const f32,
        rrs: usize,
        mask: L::M,
    ) {
        unsafe {
            let mut c = [[L::zero(); NV]; MR];
            let (mut a, mut b) = (lhs, rhs);
            for _ in 0..k {
                let mut w = [L::zero(); NV];
                for (v, wv) in w.iter_mut().enumerate() {
                    *wv = if MASKED && v + 1 == NV {
                        L::load_m(b.add(v * L::N), mask)
                    } else {
                        L::load(b.add(v * L::N))
                    };
                }
                for (r, cr) in c.iter_mut().enumerate() {
                    let s = L::splat(*a.add(r * lrs));
                    for (cv, &wv) in cr.iter_mut().zip(&w) {
                        *cv = L::fmadd(s, wv, *cv);
                    }
                }
                a = a.wrapping_add(lcs);
                b = b.wrapping_add(rrs);
            }
            for (r, cr) in c.iter().enumerate() {
                let d = dst.add(r * drs);
                let q = add.wrapping_add(r * ars);
                for (v, &cv) in cr.iter().enumerate() {
                    let p = d.add(v * L::N);
                    let a = q.wrapping_add(v * L::N);
                    if MASKED && v + 1 == NV {
                        let x = if !add.is_null() {
                            L::add(cv, L::load_m(a, mask))
                        } else {
                            cv
                        };
                        L::store_m(p, mask, x);
                    } else {
                        let x = if !add.is_null() {
                            L::add(cv, L::load(a))
                        } else {
                            cv
                        };
                        L::store(p, x);
                    }
                }
            }
        }
    }

    /// Tiles of 6 rows × NV vectors over dst (columns outer within a slab
    /// of rows, so one rhs column panel stays in L1 across the rows). Every
    /// output is the same FMA chain over k whatever the tile it falls in.
    #[inline(always)]
    unsafe fn gemm<L: Lanes>(
        (m, n, k): (usize, usize, usize),
        dst: *mut f32,
        drs: usize,
        (add, ars): (*const f32, usize),
        lhs: *const f32,
        (lrs, lcs): (usize, usize),
        rhs: *const f32,
        rrs: usize,
    ) {
        const MR: usize = 6;
        let cols = L::N * L::NV;
        // Slabs of SLAB rows when lhs rows are contiguous: a slab's lhs rows
        // (48 × 64 floats, 12 KiB) stay in L1 across the column panels
        // beside the rhs panel and the dst tile rows.
        let slab = if lcs == 1 { super::SLAB } else { m.max(1) };
        let mut s0 = 0;
        while s0 < m {
            let s1 = m.min(s0 + slab);
            let mut c0 = 0;
            while c0 < n {
                let w = cols.min(n - c0);
                let nv = w.div_ceil(L::N);
                unsafe {
                    let mask = L::mask(w - (nv - 1) * L::N);
                    let mut r0 = s0;
                    while r0 < s1 {
                        // 7 or 8 rows left: two tiles of 4 (3), not 6 and a
                        // latency-bound tile of 1 or 2 rows.
                        let left = s1 - r0;
                        let mr = if left > MR && left <= MR + 2 {
                            left.div_ceil(2)
                        } else {
                            MR.min(left)
                        };
                        let d = dst.add(r0 * drs + c0);
                        // The tile's addend; null stays null (no addend).
                        let ap = if add.is_null() {
                            add
                        } else {
                            add.add(r0 * ars + c0)
                        };
                        let ad = (ap, ars);
                        let a = lhs.add(r0 * lrs);
                        let b = rhs.add(c0);
                        let s = (lrs, lcs);
                        macro_rules! rows {
                            ($nv:literal, $m:literal) => {
                                match mr {
                                    1 => tile::<L, 1, $nv, $m>(k, d, drs, ad, a, s, b, rrs, mask),
                                    2 => tile::<L, 2, $nv, $m>(k, d, drs, ad, a, s, b, rrs, mask),
                                    3 => tile::<L, 3, $nv, $m>(k, d, drs, ad, a, s, b, rrs, mask),
                                    4 => tile::<L, 4, $nv, $m>(k, d, drs, ad, a, s, b, rrs, mask),
                                    5 => tile::<L, 5, $nv, $m>(k, d, drs, ad, a, s, b, rrs, mask),
                                    _ => tile::<L, 6, $nv, $m>(k, d, drs, ad, a, s, b, rrs, mask),
                                }
                            };
                        }
                        // Masked loads and stores (slow on some CPUs, and the
                        // mask takes a register) only where the last vector is
                        // partial.
                        match (nv.min(L::NV), w % L::N != 0) {
                            (1, false) => rows!(1, false),
                            (2, false) => rows!(2, false),
                            (3, false) => rows!(3, false),
                            (_, false) => rows!(4, false),
                            (1, true) => rows!(1, true),
                            (2, true) => rows!(2, true),
                            (3, true) => rows!(3, true),
                            (_, true) => rows!(4, true),
                        }
                        r0 += mr;
                    }
                }
                c0 += w;
            }
            s0 = s1;
        }
    }

    /// The activation ([`super::Isa::activate`]) over `y.len()` elements:
    /// the arithmetic of `fast_math::fma::softplus_sigmoid` (then
    /// `· scale`), bit for bit the scalar function's results (the same
    /// operations in the same order, `max` and a sign-bit select standing
    /// in for its selects: equal on every input, NaN and −0 included).
    ///
    /// Whole vectors go through in chunks of up to `C`, phase by phase
    /// (range reduction, e^r, the division and σ, ln(1 + e) and the
    /// output), each phase a loop over the chunk's vectors with its results
    /// in stack arrays: many short independent chains in flight, which the
    /// out-of-order core overlaps up to the FMA pipes' throughput. Each
    /// vector's whole chain (about 90 cycles of latency) written out for a
    /// fixed few vectors at once had too few chains in flight (4 AVX-512
    /// vectors) or more live values than AVX2's 16 registers (8 vectors,
    /// spilled where the compiler chose): 25 % (AVX2) and 15 % (AVX-512)
    /// slower on a Zen 5 (docs/training.md). The elements after the last
    /// whole vector take the scalar function. A scale of 1 and any other
    /// take two copies of the loops (the test once a vector inside the
    /// last phase's loop was not hoisted by the compiler).
    #[inline(always)]
    unsafe fn activate<L: Lanes, const C: usize>(
        y: &[f32],
        beta: f32,
        scale: f32,
        h: &mut [f32],
        sig: &mut [f32],
    ) {
        assert!(
            h.len() == y.len() && sig.len() == y.len(),
            "activate: lengths differ"
        );
        // β > 0 (the model refuses any other): βy has y's sign bit, which
        // σ's select reads from y itself rather than from a stored βy.
        assert!(beta > 0.0, "activate: β = {beta} is not positive");
        unsafe {
            if scale == 1.0 {
                activate_scaled::<L, C, false>(y, beta, scale, h, sig)
            } else {
                activate_scaled::<L, C, true>(y, beta, scale, h, sig)
            }
        }
    }

    /// [`activate`] with `SCALED` = whether `scale` is not 1; [`activate`]
    /// checked the lengths and β.
    #[inline(always)]
    unsafe fn activate_scaled<L: Lanes, const C: usize, const SCALED: bool>(
        y: &[f32],
        beta: f32,
        scale: f32,
        h: &mut [f32],
        sig: &mut [f32],
    ) {
        let (yp, hp, sp) = (y.as_ptr(), h.as_mut_ptr(), sig.as_mut_ptr());
        let whole = y.len() / L::N;
        unsafe {
            let c = L::splat;
            let madd = L::fmadd;
            let zero = L::zero();
            // Left uninitialised: zeroing them took longer than a 64-element
            // call's arithmetic. Each phase writes element v of its outputs
            // before any later phase reads it, for every v < cnt.
            // The exponent n = round(x·log₂e), an integer held as a float.
            let mut nk = [const { MaybeUninit::<L::V>::uninit() }; C];
            // r (the reduced argument), then s = e/(2 + e).
            let mut rs = [const { MaybeUninit::<L::V>::uninit() }; C];
            let mut e = [const { MaybeUninit::<L::V>::uninit() }; C];
            let mut v0 = 0;
            while v0 < whole {
                // A run-time count: the phases stay loops (not unrolled).
                let cnt = (whole - v0).min(C);
                let (yb, hb, sb) = (yp.add(v0 * L::N), hp.add(v0 * L::N), sp.add(v0 * L::N));
                for v in 0..cnt {
                    let byv = L::mul(c(beta), L::load(yb.add(v * L::N)));
                    // −|βy| clamped at −87 (maxps keeps the argument's NaN).
                    let x = L::max(c(EXP_MIN_ARG), L::or(byv, c(-0.0)));
                    let tv = madd(x, c(LOG2E), c(MAGIC));
                    let k = nk[v].write(L::sub(tv, c(MAGIC)));
                    rs[v].write(madd(*k, c(-LN2_LO), madd(*k, c(-LN2_HI), x)));
                }
                for v in 0..cnt {
                    // Horner's rule, as the scalar `fma` flavour (`exp_poly!`).
                    let r1 = rs[v].assume_init();
                    let p = madd(r1, c(T[5]), c(T[4]));
                    let p = madd(p, r1, c(T[3]));
                    let p = madd(p, r1, c(T[2]));
                    let p = madd(p, r1, c(T[1]));
                    e[v].write(L::mul_pow2(madd(p, r1, c(T[0])), nk[v].assume_init()));
                }
                for v in 0..cnt {
                    let ev = e[v].assume_init();
                    let one_e = L::add(c(1.0), ev);
                    let two_e = L::add(c(2.0), ev);
                    let d = L::div(c(1.0), L::mul(one_e, two_e));
                    let inv = L::mul(two_e, d);
                    rs[v].write(L::mul(L::mul(ev, one_e), d));
                    // σ(βy): 1/(1+e) for βy ≥ 0 (−0 included: e = 1 there), e/(1+e)
                    // below; βy's sign bit is y's (β > 0), so y is read again
                    // (a load in place of a store and a load of βy).
                    let g = L::mul_where_negative(L::load(yb.add(v * L::N)), inv, ev);
                    L::store(sb.add(v * L::N), g);
                }
                for v in 0..cnt {
                    let s1 = rs[v].assume_init();
                    let s2 = L::mul(s1, s1);
                    let p = madd(s2, c(A[4]), c(A[3]));
                    let p = madd(p, s2, c(A[2]));
                    let p = madd(p, s2, c(A[1]));
                    // The scalar's 2s·p·(1/β) as s·p·(2/β): scaling by 2 is
                    // exact, so the product rounds the same (one multiply less).
                    let half_series = L::mul(s1, madd(p, s2, c(A[0])));
                    // relu(y) keeping NaN (maxps returns its second operand then).
                    let relu = L::max(zero, L::load(yb.add(v * L::N)));
                    let sp = madd(half_series, c(2.0 * (1.0 / beta)), relu);
                    // x · 1 = x: no multiply where there is nothing to scale.
                    let out = if SCALED { L::mul(sp, c(scale)) } else { sp };
                    L::store(hb.add(v * L::N), out);
                }
                v0 += cnt;
            }
        }
        let i = whole * L::N;
        for ((&v, hv), sv) in y[i..].iter().zip(&mut h[i..]).zip(&mut sig[i..]) {
            let (a, b) = unif_core::fast_math::fma::softplus_sigmoid(v, beta);
            *hv = a * scale;
            *sv = b;
        }
    }

    /// [`activate`] with 8-lane vectors, in chunks of 32 (256 elements).
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn activate_avx2(
        y: &[f32],
        beta: f32,
        scale: f32,
        h: &mut [f32],
        sig: &mut [f32],
    ) {
        unsafe { activate::<Ymm, 32>(y, beta, scale, h, sig) }
    }

    /// [`activate`] with 16-lane vectors, in chunks of 16 (256 elements).
    ///
    /// # Safety
    /// The CPU has AVX-512F.
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn activate_avx512(
        y: &[f32],
        beta: f32,
        scale: f32,
        h: &mut [f32],
        sig: &mut [f32],
    ) {
        unsafe { activate::<Zmm, 16>(y, beta, scale, h, sig) }
    }

    /// [`gemm`] with 8-lane vectors, 6 × 16 tiles.
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA; the operands are valid for the strided
    /// extents of an m × k, k × n and m × n product.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn gemm_avx2(
        mnk: (usize, usize, usize),
        dst: *mut f32,
        drs: usize,
        add: (*const f32, usize),
        lhs: *const f32,
        ls: (usize, usize),
        rhs: *const f32,
        rrs: usize,
    ) {
        unsafe { gemm::<Ymm>(mnk, dst, drs, add, lhs, ls, rhs, rrs) }
    }

    /// [`gemm`] with 16-lane vectors, 6 × 64 tiles.
    ///
    /// # Safety
    /// The CPU has AVX-512F; the operands are valid for the strided extents
    /// of an m × k, k × n and m × n product.
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn gemm_avx512(
        mnk: (usize, usize, usize),
        dst: *mut f32,
        drs: usize,
        add: (*const f32, usize),
        lhs: *const f32,
        ls: (usize, usize),
        rhs: *const f32,
        rrs: usize,
    ) {
        unsafe { gemm::<Zmm>(mnk, dst, drs, add, lhs, ls, rhs, rrs) }
    }

    /// Test only: 16-lane vectors made of two AVX2 vectors, so that the
    /// code the AVX-512 path instantiates (16 lanes, tiles 4 vectors wide,
    /// masks of up to 16 lanes, the activation in chunks of 16 vectors) runs,
    /// and is compared with the portable path, on hosts without AVX-512.
    /// Only the one-line intrinsics wrappers of [`Zmm`] are left out.
    #[cfg(test)]
    pub(super) struct Ymm2;

    /// Methods of [`Ymm2`] that apply `Ymm`'s to each half.
    #[cfg(test)]
    macro_rules! halves {
        ($($f:ident($($a:ident),+);)+) => {$(
            #[inline(always)]
            unsafe fn $f($($a: Self::V),+) -> Self::V {
                unsafe { [Ymm::$f($($a[0]),+), Ymm::$f($($a[1]),+)] }
            }
        )+};
    }

    // SAFETY (all methods): as `Ymm`'s (AVX2 + FMA enabled; pointers valid
    // for the lanes accessed: a masked-off half is neither read nor written,
    // and its address is formed with wrapping arithmetic).
    #[cfg(test)]
    impl Lanes for Ymm2 {
        type V = [__m256; 2];
        type M = [__m256i; 2];
        const N: usize = 16;
        const NV: usize = 4;
        halves! {
            fmadd(a, b, c);
            add(a, b);
            sub(a, b);
            mul(a, b);
            div(a, b);
            or(a, b);
            max(a, b);
            mul_where_negative(sel, a, b);
            mul_pow2(p, n);
        }
        #[inline(always)]
        unsafe fn zero() -> Self::V {
            unsafe { [Ymm::zero(); 2] }
        }
        #[inline(always)]
        unsafe fn splat(x: f32) -> Self::V {
            unsafe { [Ymm::splat(x); 2] }
        }
        #[inline(always)]
        unsafe fn load(p: *const f32) -> Self::V {
            unsafe { [Ymm::load(p), Ymm::load(p.add(8))] }
        }
        #[inline(always)]
        unsafe fn load_m(p: *const f32, m: Self::M) -> Self::V {
            unsafe { [Ymm::load_m(p, m[0]), Ymm::load_m(p.wrapping_add(8), m[1])] }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: Self::V) {
            unsafe {
                Ymm::store(p, v[0]);
                Ymm::store(p.add(8), v[1]);
            }
        }
        #[inline(always)]
        unsafe fn store_m(p: *mut f32, m: Self::M, v: Self::V) {
            unsafe {
                Ymm::store_m(p, m[0], v[0]);
                Ymm::store_m(p.wrapping_add(8), m[1], v[1]);
            }
        }
        #[inline(always)]
        unsafe fn mask(n: usize) -> Self::M {
            unsafe {
                let hi = if n > 8 {
                    Ymm::mask(n - 8)
                } else {
                    _mm256_setzero_si256()
                };
                [Ymm::mask(n.min(8)), hi]
            }
        }
    }

    /// [`activate_avx512`]'s code on [`Ymm2`] (test only).
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA.
    #[cfg(test)]
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn activate_avx512_emulated(
        y: &[f32],
        beta: f32,
        scale: f32,
        h: &mut [f32],
        sig: &mut [f32],
    ) {
        unsafe { activate::<Ymm2, 16>(y, beta, scale, h, sig) }
    }

    /// [`gemm_avx512`]'s code on [`Ymm2`] (test only).
    ///
    /// # Safety
    /// As [`gemm_avx2`].
    #[cfg(test)]
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn gemm_avx512_emulated(
        mnk: (usize, usize, usize),
        dst: *mut f32,
        drs: usize,
        add: (*const f32, usize),
        lhs: *const f32,
        ls: (usize, usize),
        rhs: *const f32,
        rrs: usize,
    ) {
        unsafe { gemm::<Ymm2>(mnk, dst, drs, add, lhs, ls, rhs, rrs) }
    }
}

/// Test only: the AVX-512 path's code on two AVX2 vectors a lane group
/// ([`simd::Ymm2`]), taken by [`run_part`] in place of the `avx512` path
/// on the threads where [`emulated_avx512::ON`] is set.
#[cfg(all(test, target_arch = "x86_64"))]
mod emulated_avx512 {
    use super::*;

    simd_isa!(
        Avx512Emulated,
        simd::gemm_avx512_emulated,
        simd::activate_avx512_emulated
    );

    thread_local! {
        /// Set on the threads of a test's own pool (never the global one).
        pub(super) static ON: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    }

    /// Parts run through the emulation (the test checks that it ran).
    pub(super) static CALLS: AtomicU64 = AtomicU64::new(0);

    /// # Safety
    /// The CPU has AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn part_emulated(
        arch: &PackedArch,
        offs: &[usize],
        ws: &mut Workspace,
        theta: &[f32],
        x: &[f32],
        rows: usize,
        job: PartJob<'_>,
    ) {
        CALLS.fetch_add(1, Ordering::Relaxed);
        part(Avx512Emulated(()), arch, offs, ws, theta, x, rows, job)
    }
}

/// Every buffer a task's blocks need; one per thread, kept between tasks and calls.
struct Workspace {
    /// Per layer: offset of its `[BLOCK_ROWS][in_l]` region in `inputs`,
    /// and of its `[BLOCK_ROWS][out_l]` region in `sig`/`delta`/`inj`.
    in_off: Vec<usize>,
    out_off: Vec<usize>,
    /// Input of every layer.
    inputs: Vec<f32>,
    /// e_l = δ_l W_lᵀ of the reverse sweep, one layer's at a time
    /// (`[BLOCK_ROWS][in_l]`): only δ_{l−1} and ∂f/∂x are formed from it,
    /// and the backward reads δ, not e.
    e: Vec<f32>,
    /// σ(β y_l) of the hidden layers.
    sig: Vec<f32>,
    /// δ_l of the reverse sweep.
    delta: Vec<f32>,
    /// ȳ injected by the adjoint of the reverse sweep (backward).
    inj: Vec<f32>,
    /// y of the current layer; after a forward block, f.
    y: Vec<f32>,
    /// ∂f/∂x (all inputs) of a block.
    gx: Vec<f32>,
    /// ḡ padded to the input width.
    gpad: Vec<f32>,
    /// Ping-pong adjoints (ē, then ȳ) and a scratch product (δ̄, in̄).
    bar_a: Vec<f32>,
    bar_b: Vec<f32>,
    /// Scratch of one layer: δ̄ and in̄ in the backward, a skip layer's
    /// activation block in the forward.
    tmp: Vec<f32>,
    /// W_lᵀ (out × in) at the offsets of W_l in θ.
    theta_t: Vec<f32>,
    /// Matrix-product flops issued.
    flops: u64,
    /// Backward rows, and those skipped for a zero output gradient.
    backward_rows: u64,
    skipped_rows: u64,
}

thread_local! {
    /// This thread's workspace, kept between tasks and calls: allocating
    /// and zeroing 0.73 MB for each task of a call would fault its pages in
    /// again every time.
    static WORKSPACE: std::cell::RefCell<Option<(PackedArch, Workspace)>> =
        const { std::cell::RefCell::new(None) };
}

/// Runs `f` with this thread's workspace for `arch` (made on first use).
fn with_workspace<R>(arch: &PackedArch, f: impl FnOnce(&mut Workspace) -> R) -> R {
    let cached = WORKSPACE.with_borrow_mut(Option::take);
    let (a, mut ws) = match cached {
        Some((a, ws)) if a == *arch => (a, ws),
        _ => (arch.clone(), Workspace::new(arch)),
    };
    let r = f(&mut ws);
    WORKSPACE.with_borrow_mut(|c| *c = Some((a, ws)));
    r
}

impl Workspace {
    fn new(arch: &PackedArch) -> Workspace {
        let mut in_off = Vec::with_capacity(arch.dims.len());
        let mut out_off = Vec::with_capacity(arch.dims.len());
        let (mut ia, mut oa) = (0, 0);
        for &(i, o) in &arch.dims {
            in_off.push(ia);
            out_off.push(oa);
            ia += BLOCK_ROWS * i;
            oa += BLOCK_ROWS * o;
        }
        let wide = arch
            .dims
            .iter()
            .map(|&(i, o)| i.max(o))
            .max()
            .unwrap_or(1)
            .max(arch.input);
        let z = |n: usize| vec![0.0f32; n];
        Workspace {
            in_off,
            out_off,
            inputs: z(ia),
            e: z(BLOCK_ROWS * wide),
            sig: z(oa),
            delta: z(oa),
            inj: z(oa),
            y: z(BLOCK_ROWS * wide),
            gx: z(BLOCK_ROWS * arch.input),
            gpad: z(BLOCK_ROWS * arch.input),
            bar_a: z(BLOCK_ROWS * wide),
            bar_b: z(BLOCK_ROWS * wide),
            tmp: z(BLOCK_ROWS * wide),
            theta_t: z(arch.packed_len()),
            flops: 0,
            backward_rows: 0,
            skipped_rows: 0,
        }
    }

    /// W_lᵀ of every layer of θ.
    fn transpose_weights(&mut self, arch: &PackedArch, offs: &[usize], theta: &[f32]) {
        for (&(i_dim, o_dim), &at) in arch.dims.iter().zip(offs) {
            let w = &theta[at..at + i_dim * o_dim];
            let wt = &mut self.theta_t[at..at + i_dim * o_dim];
            for (i, wr) in w.chunks_exact(o_dim).enumerate() {
                for (o, &v) in wr.iter().enumerate() {
                    wt[o * i_dim + i] = v;
                }
            }
        }
    }
}

/// `gemm` that counts its flops.
#[inline(always)]
fn mm<I: Isa>(
    isa: I,
    flops: &mut u64,
    (m, n, k): (usize, usize, usize),
    dst: &mut [f32],
    drs: usize,
    add: Addend<'_>,
    lhs: &[f32],
    ls: (usize, usize),
    rhs: &[f32],
    rrs: usize,
) {
    *flops += 2 * (m * n * k) as u64;
    isa.gemm((m, n, k), dst, drs, add, lhs, ls, rhs, rrs);
}

/// `acc[i][o] += Σ_r a[r][i] b[r][o]` (a: rows × i_dim, b: rows × o_dim).
#[inline(always)]
fn outer_acc<I: Isa>(
    isa: I,
    flops: &mut u64,
    a: &[f32],
    b: &[f32],
    acc: &mut [f32],
    rows: usize,
    i_dim: usize,
    o_dim: usize,
) {
    if o_dim == 1 {
        // acc is then one contiguous row: acc[i] += Σ_r b[r] a[r][i].
        mm(
            isa,
            flops,
            (1, i_dim, rows),
            acc,
            i_dim,
            Addend::Dst,
            b,
            (0, 1),
            a,
            i_dim,
        );
    } else {
        mm(
            isa,
            flops,
            (i_dim, o_dim, rows),
            acc,
            o_dim,
            Addend::Dst,
            a,
            (1, i_dim),
            b,
            o_dim,
        );
    }
}

/// The portable path's activation: `h = scale · softplus_β(y)`,
/// `sig = σ(βy)` with [`fast_math`]'s plain functions, 16 elements at a time
/// (two or more vectors' dependency chains side by side; the SIMD paths
/// write out their phases over chunks of vectors, `simd::activate`).
#[inline(always)]
fn activate_portable(y: &[f32], beta: f32, scale: f32, h: &mut [f32], sig: &mut [f32]) {
    const LANES: usize = 16;
    assert!(
        h.len() == y.len() && sig.len() == y.len(),
        "activate: lengths differ"
    );
    let mut yc = y.chunks_exact(LANES);
    let mut hc = h.chunks_exact_mut(LANES);
    let mut sc = sig.chunks_exact_mut(LANES);
    for ((y16, h16), s16) in (&mut yc).zip(&mut hc).zip(&mut sc) {
        let mut a = [0.0f32; LANES];
        let mut b = [0.0f32; LANES];
        for j in 0..LANES {
            let (sp, sg) = fast_math::softplus_sigmoid(y16[j], beta);
            a[j] = sp * scale;
            b[j] = sg;
        }
        h16.copy_from_slice(&a);
        s16.copy_from_slice(&b);
    }
    for ((&v, hv), sv) in yc
        .remainder()
        .iter()
        .zip(hc.into_remainder())
        .zip(sc.into_remainder())
    {
        let (sp, sg) = fast_math::softplus_sigmoid(v, beta);
        *hv = sp * scale;
        *sv = sg;
    }
}

/// Forward of one block of `rows ≤ BLOCK_ROWS` rows: leaves every layer's
/// input, σ, δ and e in `ws`, f in `ws.y[..rows]` and ∂f/∂x in `ws.gx`.
/// Without `sweep`, the value alone (f; no reverse sweep, δ, e and `ws.gx`
/// left as they were). Needs `ws.theta_t` of θ.
#[inline(always)]
fn forward_block<I: Isa>(
    isa: I,
    arch: &PackedArch,
    offs: &[usize],
    ws: &mut Workspace,
    theta: &[f32],
    x: &[f32],
    rows: usize,
    sweep: bool,
) {
    let layers = arch.dims.len();
    let ni = arch.input;
    let beta = arch.beta;
    let Workspace {
        in_off,
        out_off,
        inputs,
        e,
        sig,
        delta,
        y,
        gx,
        tmp,
        theta_t,
        flops,
        ..
    } = ws;
    inputs[..rows * ni].copy_from_slice(&x[..rows * ni]);
    for (l, &(i_dim, o_dim)) in arch.dims.iter().enumerate() {
        let w = &theta[offs[l]..offs[l] + i_dim * o_dim];
        let b = &theta[offs[l] + i_dim * o_dim..offs[l] + i_dim * o_dim + o_dim];
        let y = &mut y[..rows * o_dim];
        let (cur, next) = inputs.split_at_mut(in_off[l] + BLOCK_ROWS * i_dim);
        let input = &cur[in_off[l]..in_off[l] + rows * i_dim];
        // y = in W + b: the bias added to each row's product.
        mm(
            isa,
            flops,
            (rows, o_dim, i_dim),
            y,
            o_dim,
            Addend::Row(b),
            input,
            (i_dim, 1),
            w,
            o_dim,
        );
        if l + 1 == layers {
            break;
        }
        let i1 = arch.dims[l + 1].0;
        let skip = arch.skip == Some(l + 1);
        let scale = if skip { INV_SQRT2 } else { 1.0 };
        let s = &mut sig[out_off[l]..out_off[l] + rows * o_dim];
        if i1 == o_dim {
            // The next layer's input is the activation alone: one call
            // over the whole block.
            isa.activate(y, beta, scale, &mut next[..rows * i1], s);
            continue;
        }
        // The next layer's rows are [activation | x/√2]: the activation of
        // the whole block in one call into `tmp`, then copied into the rows
        // (a call per row, 64 elements, ran the SIMD activation's chunks
        // too short: slower than the copy). Row slices zipped (no index
        // arithmetic) so the loops vectorise.
        let h = &mut tmp[..rows * o_dim];
        isa.activate(y, beta, scale, h, s);
        for ((nr, hr), xr) in next[..rows * i1]
            .chunks_exact_mut(i1)
            .zip(h.chunks_exact(o_dim))
            .zip(x.chunks_exact(ni))
        {
            let (head, tail) = nr.split_at_mut(o_dim);
            head.copy_from_slice(hr);
            if skip {
                for (t, &v) in tail.iter_mut().zip(xr) {
                    *t = v * INV_SQRT2;
                }
            }
        }
    }
    if !sweep {
        return;
    }
    // Reverse sweep for g = ∂f/∂x, δ_{L−1} = 1.
    let last = layers - 1;
    delta[out_off[last]..out_off[last] + rows * arch.dims[last].1].fill(1.0);
    let gx = &mut gx[..rows * ni];
    gx.fill(0.0);
    for l in (0..layers).rev() {
        let (i_dim, o_dim) = arch.dims[l];
        let wt = &theta_t[offs[l]..offs[l] + i_dim * o_dim];
        let el = &mut e[..rows * i_dim];
        let (dlo, dhi) = delta.split_at_mut(out_off[l]);
        mm(
            isa,
            flops,
            (rows, i_dim, o_dim),
            el,
            i_dim,
            Addend::Zero,
            &dhi[..rows * o_dim],
            (o_dim, 1),
            wt,
            i_dim,
        );
        let skip = arch.skip == Some(l);
        let prev = if skip { i_dim - ni } else { i_dim };
        if skip {
            for (gr, er) in gx.chunks_exact_mut(ni).zip(el.chunks_exact(i_dim)) {
                for (g, &v) in gr.iter_mut().zip(&er[prev..]) {
                    *g += v * INV_SQRT2;
                }
            }
        }
        if l > 0 {
            let s = &sig[out_off[l - 1]..out_off[l - 1] + rows * prev];
            let d = &mut dlo[out_off[l - 1]..out_off[l - 1] + rows * prev];
            // δ_{l−1} = e_l^a (/√2 at the skip) ⊙ σ_{l−1}.
            let rows_of = d
                .chunks_exact_mut(prev)
                .zip(el.chunks_exact(i_dim))
                .zip(s.chunks_exact(prev));
            skip_scaled!(skip, |scale| {
                for ((dr, er), sr) in rows_of {
                    for ((dv, &ev), &sv) in dr.iter_mut().zip(er).zip(sr) {
                        *dv = ev * scale * sv;
                    }
                }
            });
        } else {
            for (gr, er) in gx.chunks_exact_mut(ni).zip(el.chunks_exact(i_dim)) {
                for (g, &v) in gr.iter_mut().zip(er) {
                    *g += v;
                }
            }
        }
    }
}

/// Backward of one block: recomputes its forward, adds to `theta_grad`
/// and writes `x_grad` (`rows × input`) from `grad_out` (`rows × 4`).
#[inline(always)]
fn backward_block<I: Isa>(
    isa: I,
    arch: &PackedArch,
    offs: &[usize],
    ws: &mut Workspace,
    theta: &[f32],
    x: &[f32],
    rows: usize,
    grad_out: &[f32],
    theta_grad: &mut [f32],
    x_grad: &mut [f32],
) {
    forward_block(isa, arch, offs, ws, theta, x, rows, true);
    let layers = arch.dims.len();
    let ni = arch.input;
    let beta = arch.beta;
    let Workspace {
        in_off,
        out_off,
        inputs,
        sig,
        delta,
        inj,
        gpad,
        bar_a,
        bar_b,
        tmp,
        theta_t,
        flops,
        ..
    } = ws;
    let grad_out = &grad_out[..rows * 4];
    // ḡ padded to the input width: ē_0 (in_0 = I).
    let gpad = &mut gpad[..rows * ni];
    for (gp, go) in gpad.chunks_exact_mut(ni).zip(grad_out.chunks_exact(4)) {
        gp.fill(0.0);
        gp[..3].copy_from_slice(&go[1..4]);
    }
    let (mut cur, mut next) = (bar_a.as_mut_slice(), bar_b.as_mut_slice());
    cur[..rows * ni].copy_from_slice(gpad);
    // Adjoint of the reverse sweep, l = 0 → L−1.
    for l in 0..layers {
        let (i_dim, o_dim) = arch.dims[l];
        let e_bar = &cur[..rows * i_dim];
        let dl = &delta[out_off[l]..out_off[l] + rows * o_dim];
        // W̄_l += ē_lᵀ δ_l
        outer_acc(
            isa,
            flops,
            e_bar,
            dl,
            &mut theta_grad[offs[l]..offs[l] + i_dim * o_dim],
            rows,
            i_dim,
            o_dim,
        );
        if l + 1 == layers {
            break;
        }
        // δ̄_l = ē_l W_l
        let w = &theta[offs[l]..offs[l] + i_dim * o_dim];
        let d_bar = &mut tmp[..rows * o_dim];
        mm(
            isa,
            flops,
            (rows, o_dim, i_dim),
            d_bar,
            o_dim,
            Addend::Zero,
            e_bar,
            (i_dim, 1),
            w,
            o_dim,
        );
        // δ_l = e_{l+1}^a ⊙ σ_l (e^a = head of e_{l+1}, /√2 at the skip),
        // so ē_{l+1} = [δ̄ ⊙ σ_l (/√2), ḡ/√2 at the skip] and the injected
        // ȳ_l = σ̄ β σ (1 − σ) with σ̄ = δ̄ ⊙ e^a (/√2): t − t σ with
        // t = β δ̄ ⊙ δ_l, δ_l the forward's. A copy of the loop for the
        // skip's scale, so that the others multiply by no scale of 1
        // (written out, not in `skip_scaled!`: the skip's copy also fills
        // the tail, and one body with an empty tail loop off the skip
        // measured 0.6 % slower on avx512; docs/training.md).
        let i1 = arch.dims[l + 1].0;
        let skip = arch.skip == Some(l + 1);
        let s = &sig[out_off[l]..out_off[l] + rows * o_dim];
        let ij = &mut inj[out_off[l]..out_off[l] + rows * o_dim];
        let injected = |d: f32, dv: f32, sg: f32| {
            let t = d * dv * beta;
            isa.madd(-t, sg, t)
        };
        let rows_of = next[..rows * i1]
            .chunks_exact_mut(i1)
            .zip(ij.chunks_exact_mut(o_dim))
            .zip(d_bar.chunks_exact(o_dim))
            .zip(s.chunks_exact(o_dim))
            .zip(dl.chunks_exact(o_dim));
        if skip {
            for (((((nx, ir), db), sv), dr), gp) in rows_of.zip(gpad.chunks_exact(ni)) {
                let (head, tail) = nx.split_at_mut(o_dim);
                for ((((h, i), &d), &sg), &dv) in
                    head.iter_mut().zip(ir.iter_mut()).zip(db).zip(sv).zip(dr)
                {
                    *h = d * sg * INV_SQRT2;
                    *i = injected(d, dv, sg);
                }
                for (t, &g) in tail.iter_mut().zip(gp) {
                    *t = g * INV_SQRT2;
                }
            }
        } else {
            for ((((nx, ir), db), sv), dr) in rows_of {
                for ((((h, i), &d), &sg), &dv) in
                    nx.iter_mut().zip(ir.iter_mut()).zip(db).zip(sv).zip(dr)
                {
                    *h = d * sg;
                    *i = injected(d, dv, sg);
                }
            }
        }
        std::mem::swap(&mut cur, &mut next);
    }
    // Value backprop with the injected ȳ, l = L−1 → 0 (out_{L−1} = 1).
    for (v, go) in cur[..rows].iter_mut().zip(grad_out.chunks_exact(4)) {
        *v = go[0];
    }
    let xg = &mut x_grad[..rows * ni];
    xg.fill(0.0);
    for l in (0..layers).rev() {
        let (i_dim, o_dim) = arch.dims[l];
        let y_bar = &cur[..rows * o_dim];
        let (wg, bg) =
            theta_grad[offs[l]..offs[l] + i_dim * o_dim + o_dim].split_at_mut(i_dim * o_dim);
        outer_acc(
            isa,
            flops,
            &inputs[in_off[l]..in_off[l] + rows * i_dim],
            y_bar,
            wg,
            rows,
            i_dim,
            o_dim,
        );
        add_column_sums(bg, y_bar);
        let wt = &theta_t[offs[l]..offs[l] + i_dim * o_dim];
        let in_bar = &mut tmp[..rows * i_dim];
        mm(
            isa,
            flops,
            (rows, i_dim, o_dim),
            in_bar,
            i_dim,
            Addend::Zero,
            y_bar,
            (o_dim, 1),
            wt,
            i_dim,
        );
        let skip = arch.skip == Some(l);
        let prev = if skip { i_dim - ni } else { i_dim };
        if skip {
            for (gr, ir) in xg.chunks_exact_mut(ni).zip(in_bar.chunks_exact(i_dim)) {
                for (g, &v) in gr.iter_mut().zip(&ir[prev..]) {
                    *g += v * INV_SQRT2;
                }
            }
        }
        if l == 0 {
            for (gr, ir) in xg.chunks_exact_mut(ni).zip(in_bar.chunks_exact(i_dim)) {
                for (g, &v) in gr.iter_mut().zip(ir) {
                    *g += v;
                }
            }
            break;
        }
        let s = &sig[out_off[l - 1]..out_off[l - 1] + rows * prev];
        let ij = &inj[out_off[l - 1]..out_off[l - 1] + rows * prev];
        // ȳ_{l−1} = in̄^a (/√2 at the skip) ⊙ σ + the injected ȳ.
        let rows_of = next[..rows * prev]
            .chunks_exact_mut(prev)
            .zip(in_bar.chunks_exact(i_dim))
            .zip(s.chunks_exact(prev))
            .zip(ij.chunks_exact(prev));
        skip_scaled!(skip, |scale| {
            for (((nx, ib), sv), jr) in rows_of {
                for (((n, &b), &sg), &j) in nx.iter_mut().zip(ib).zip(sv).zip(jr) {
                    *n = isa.madd(b * scale, sg, j);
                }
            }
        });
        std::mem::swap(&mut cur, &mut next);
    }
}

/// `sum[c] += Σ_r rows[r][c]` over the rows of a row-major `[·][sum.len()]`
/// array, row after row (the same additions in the same order as adding
/// one row at a time), each group of up to [`COLUMN_GROUP`] running sums
/// held in registers across the rows: added into `sum` in place, each
/// row's sums went through a store and a reload (a layer's bias gradient).
#[inline(always)]
fn add_column_sums(sum: &mut [f32], rows: &[f32]) {
    let width = sum.len();
    for c0 in (0..width).step_by(COLUMN_GROUP) {
        let group = &mut sum[c0..width.min(c0 + COLUMN_GROUP)];
        if group.len() == COLUMN_GROUP {
            // A whole group: fixed-size arrays of 8 (the loops unrolled
            // before the compiler's scalar replacement, which then keeps
            // them in registers: 8 AVX2 or 4 AVX-512 vectors).
            let mut a = [[0.0f32; 8]; COLUMN_GROUP / 8];
            for (av, g) in a.iter_mut().zip(group.chunks_exact(8)) {
                av.copy_from_slice(g);
            }
            for r in rows.chunks_exact(width) {
                let r = &r[c0..c0 + COLUMN_GROUP];
                for (av, rv) in a.iter_mut().zip(r.chunks_exact(8)) {
                    for k in 0..8 {
                        av[k] += rv[k];
                    }
                }
            }
            for (av, g) in a.iter().zip(group.chunks_exact_mut(8)) {
                g.copy_from_slice(av);
            }
        } else {
            for r in rows.chunks_exact(width) {
                for (v, &y) in group.iter_mut().zip(&r[c0..]) {
                    *v += y;
                }
            }
        }
    }
}

/// Columns [`add_column_sums`] keeps in registers at a time.
const COLUMN_GROUP: usize = 64;

/// Rows `0..rows` cut at the edges of `value_only` (sorted, disjoint,
/// within `0..rows`): (first, end, whether the rows get the reverse sweep).
fn segments(rows: usize, value_only: &[std::ops::Range<usize>]) -> Vec<(usize, usize, bool)> {
    let mut out = Vec::with_capacity(2 * value_only.len() + 1);
    let mut at = 0;
    for r in value_only {
        if r.start > at {
            out.push((at, r.start, true));
        }
        if r.end > r.start {
            out.push((r.start, r.end, false));
        }
        at = r.end;
    }
    if rows > at {
        out.push((at, rows, true));
    }
    out
}

/// One part's forward or backward.
enum PartJob<'a> {
    /// → `out [rows][4]`; the rows in `value_only` (sorted, disjoint) get f
    /// alone and ∂f/∂x = 0.
    Forward {
        out: &'a mut [f32],
        value_only: &'a [std::ops::Range<usize>],
    },
    /// `grad_out [rows][4]` → `theta_grad [K]` (added), `x_grad [rows][I]`;
    /// rows whose `|grad_out|` is at most `floor` in all four components
    /// are skipped (`x_grad` 0).
    Backward {
        floor: [f32; 4],
        grad_out: &'a [f32],
        theta_grad: &'a mut [f32],
        x_grad: &'a mut [f32],
    },
}

#[inline(always)]
fn part<I: Isa>(
    isa: I,
    arch: &PackedArch,
    offs: &[usize],
    ws: &mut Workspace,
    theta: &[f32],
    x: &[f32],
    rows: usize,
    job: PartJob<'_>,
) {
    ws.transpose_weights(arch, offs, theta);
    let ni = arch.input;
    match job {
        PartJob::Forward { out, value_only } => {
            for (lo, hi, sweep) in segments(rows, value_only) {
                for start in (lo..hi).step_by(BLOCK_ROWS) {
                    let n = BLOCK_ROWS.min(hi - start);
                    forward_block(
                        isa,
                        arch,
                        offs,
                        ws,
                        theta,
                        &x[start * ni..(start + n) * ni],
                        n,
                        sweep,
                    );
                    let o = &mut out[start * 4..(start + n) * 4];
                    if sweep {
                        for ((o, &f), g) in o
                            .chunks_exact_mut(4)
                            .zip(&ws.y[..n])
                            .zip(ws.gx.chunks_exact(ni))
                        {
                            o[0] = f;
                            o[1..4].copy_from_slice(&g[..3]);
                        }
                    } else {
                        for (o, &f) in o.chunks_exact_mut(4).zip(&ws.y[..n]) {
                            o.copy_from_slice(&[f, 0.0, 0.0, 0.0]);
                        }
                    }
                }
            }
        }
        PartJob::Backward {
            floor,
            grad_out,
            theta_grad,
            x_grad,
        } => {
            // A row whose output gradient is exactly zero adds exactly zero
            // to θ̄ and has x̄ = 0 (every adjoint is linear in it), one at or
            // below the floor next to nothing: only the other rows go
            // through, gathered into full blocks. A NaN keeps its row.
            let active: Vec<usize> = (0..rows)
                .filter(|&r| {
                    grad_out[r * 4..r * 4 + 4]
                        .iter()
                        .zip(&floor)
                        .any(|(&g, &t)| g.abs() > t || g.is_nan())
                })
                .collect();
            ws.backward_rows += rows as u64;
            ws.skipped_rows += (rows - active.len()) as u64;
            if active.len() == rows {
                backward_blocks(isa, arch, offs, ws, theta, x, grad_out, theta_grad, x_grad);
            } else {
                let xs = gather_rows(x, ni, &active);
                let gs = gather_rows(grad_out, 4, &active);
                let mut xg = vec![0.0f32; active.len() * ni];
                backward_blocks(isa, arch, offs, ws, theta, &xs, &gs, theta_grad, &mut xg);
                for (k, &r) in active.iter().enumerate() {
                    x_grad[r * ni..(r + 1) * ni].copy_from_slice(&xg[k * ni..(k + 1) * ni]);
                }
            }
        }
    }
}

/// Rows `rows` of a row-major `[·][width]` array, in that order, as one
/// contiguous array (the kernel's gathered blocks).
fn gather_rows(src: &[f32], width: usize, rows: &[usize]) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows.len() * width);
    for &r in rows {
        out.extend_from_slice(&src[r * width..(r + 1) * width]);
    }
    out
}

/// The backward of `grad_out.len() / 4` rows in blocks of [`BLOCK_ROWS`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn backward_blocks<I: Isa>(
    isa: I,
    arch: &PackedArch,
    offs: &[usize],
    ws: &mut Workspace,
    theta: &[f32],
    x: &[f32],
    grad_out: &[f32],
    theta_grad: &mut [f32],
    x_grad: &mut [f32],
) {
    let ni = arch.input;
    let rows = grad_out.len() / 4;
    for start in (0..rows).step_by(BLOCK_ROWS) {
        let n = BLOCK_ROWS.min(rows - start);
        backward_block(
            isa,
            arch,
            offs,
            ws,
            theta,
            &x[start * ni..(start + n) * ni],
            n,
            &grad_out[start * 4..(start + n) * 4],
            theta_grad,
            &mut x_grad[start * ni..(start + n) * ni],
        );
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn part_avx2(
    arch: &PackedArch,
    offs: &[usize],
    ws: &mut Workspace,
    theta: &[f32],
    x: &[f32],
    rows: usize,
    job: PartJob<'_>,
) {
    part(Avx2(()), arch, offs, ws, theta, x, rows, job)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn part_avx512(
    arch: &PackedArch,
    offs: &[usize],
    ws: &mut Workspace,
    theta: &[f32],
    x: &[f32],
    rows: usize,
    job: PartJob<'_>,
) {
    part(Avx512(()), arch, offs, ws, theta, x, rows, job)
}

/// Runs one part on `path` (which must be supported).
fn run_part(
    path: SimdPath,
    arch: &PackedArch,
    offs: &[usize],
    ws: &mut Workspace,
    theta: &[f32],
    x: &[f32],
    rows: usize,
    job: PartJob<'_>,
) {
    #[cfg(all(test, target_arch = "x86_64"))]
    if path == SimdPath::Avx512 && emulated_avx512::ON.get() {
        // SAFETY: set only by a test that checked for AVX2 + FMA.
        return unsafe { emulated_avx512::part_emulated(arch, offs, ws, theta, x, rows, job) };
    }
    assert!(
        path.is_supported(),
        "fused kernel: the '{path}' path needs {}",
        path.needs()
    );
    match path {
        // SAFETY: the CPU supports the path's features (asserted above).
        #[cfg(target_arch = "x86_64")]
        SimdPath::Avx2Fma => unsafe { part_avx2(arch, offs, ws, theta, x, rows, job) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        SimdPath::Avx512 => unsafe { part_avx512(arch, offs, ws, theta, x, rows, job) },
        _ => part(Portable, arch, offs, ws, theta, x, rows, job),
    }
}

/// Forward for all parts: `x [P][M][I]`, `theta [P][K]` → `[P][M][4]`
/// (f, ∂f/∂x₀, ∂f/∂x₁, ∂f/∂x₂), on [`simd_path`]; `union` as in
/// [`forward_with`].
pub fn forward(
    arch: &PackedArch,
    parts: usize,
    rows: usize,
    x: &[f32],
    theta: &[f32],
    union: Option<&UnionRows>,
) -> Vec<f32> {
    forward_with(simd_path(), arch, parts, rows, x, theta, union)
}

/// [`forward`] on a given (supported) path. With `union`, its rows (whose
/// ∂f/∂x only the soft union reads) first get every part's f alone; a part
/// whose share of the union's gradient is negligible there
/// ([`UnionRows::negligible_share`]) keeps ∂f/∂x = 0, and the others' rows
/// are gathered and run again with the reverse sweep (f is kept from the
/// first pass).
pub fn forward_with(
    path: SimdPath,
    arch: &PackedArch,
    parts: usize,
    rows: usize,
    x: &[f32],
    theta: &[f32],
    union: Option<&UnionRows>,
) -> Vec<f32> {
    let t0 = Instant::now();
    let (out, counts) = forward_counted(path, arch, parts, rows, x, theta, union);
    MATMUL_FLOPS.fetch_add(counts.flops, Ordering::Relaxed);
    UNION_ROWS.fetch_add(counts.union_rows, Ordering::Relaxed);
    UNION_SKIPPED.fetch_add(counts.union_skipped, Ordering::Relaxed);
    FORWARD_NS.fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
    out
}

/// What one forward call issued: matrix-product flops, union part rows and
/// those left out of the sweep.
#[derive(Debug, Default)]
struct ForwardCounts {
    flops: u64,
    union_rows: u64,
    union_skipped: u64,
}

/// [`forward_with`], returning its counts instead of adding them to the
/// process totals.
fn forward_counted(
    path: SimdPath,
    arch: &PackedArch,
    parts: usize,
    rows: usize,
    x: &[f32],
    theta: &[f32],
    union: Option<&UnionRows>,
) -> (Vec<f32>, ForwardCounts) {
    let flops = AtomicU64::new(0);
    let ni = arch.input;
    let k = arch.packed_len();
    let offs = arch.offsets();
    let mut out = vec![0.0f32; parts * rows * 4];
    if rows == 0 {
        return (out, ForwardCounts::default());
    }
    let value_only: &[std::ops::Range<usize>] = union.map_or(&[], |u| &u.ranges);
    assert!(
        value_only
            .windows(2)
            .all(|w| w[0].end <= w[1].start && w[0].start <= w[0].end)
            && value_only
                .last()
                .is_none_or(|r| r.start <= r.end && r.end <= rows),
        "fused forward: union rows must be sorted, disjoint ranges within the {rows} rows"
    );
    // Tasks of (part, chunk of rows): the rows are independent, so the
    // split changes no output, and the last task is short.
    crate::fused::part_tasks(&mut out, rows, CHUNK_ROWS, 4)
        .into_par_iter()
        .with_max_len(1)
        .for_each(|(p, start, o)| {
            let _ftz = crate::runtime::FlushSubnormals::on_this_thread();
            let n = o.len() / 4;
            let th = &theta[p * k..(p + 1) * k];
            let xp = &x[(p * rows + start) * ni..(p * rows + start + n) * ni];
            // The task's own rows of `value_only`, from its first row.
            let local: Vec<std::ops::Range<usize>> = value_only
                .iter()
                .map(|r| {
                    r.start.clamp(start, start + n) - start..r.end.clamp(start, start + n) - start
                })
                .filter(|r| !r.is_empty())
                .collect();
            with_workspace(arch, |ws| {
                run_part(
                    path,
                    arch,
                    &offs,
                    ws,
                    th,
                    xp,
                    n,
                    PartJob::Forward {
                        out: o,
                        value_only: &local,
                    },
                );
                flops.fetch_add(std::mem::take(&mut ws.flops), Ordering::Relaxed);
            });
        });
    let mut counts = ForwardCounts::default();
    if let Some(u) = union.filter(|u| !u.ranges.is_empty()) {
        counts = sweep_union_rows(path, arch, &offs, parts, rows, x, theta, u, &mut out);
    }
    counts.flops += flops.into_inner();
    (out, counts)
}

/// The second pass of [`forward_with`] over `union`'s rows, whose f every
/// part has in `out`: the reverse sweep of the parts whose share of the
/// union's gradient is not negligible, on their rows gathered into tasks of
/// [`CHUNK_ROWS`]; ∂f/∂x written into `out`. Returns the pass's counts.
fn sweep_union_rows(
    path: SimdPath,
    arch: &PackedArch,
    offs: &[usize],
    parts: usize,
    rows: usize,
    x: &[f32],
    theta: &[f32],
    union: &UnionRows,
    out: &mut [f32],
) -> ForwardCounts {
    let ni = arch.input;
    let k = arch.packed_len();
    let union_rows: Vec<usize> = union.ranges.iter().flat_map(|r| r.clone()).collect();
    // Per part, its rows that keep the sweep, in row order (chunk lists
    // concatenated in chunk order).
    let per_chunk: Vec<Vec<Vec<usize>>> = union_rows
        .par_chunks(4096)
        .map(|chunk| {
            let mut live = vec![Vec::new(); parts];
            for &r in chunk {
                let f = |p: usize| out[(p * rows + r) * 4];
                let f_min = (0..parts).map(f).fold(f32::INFINITY, f32::min);
                for (p, l) in live.iter_mut().enumerate() {
                    if !union.negligible_share(f(p), f_min) {
                        l.push(r);
                    }
                }
            }
            live
        })
        .collect();
    let mut live = vec![Vec::new(); parts];
    for chunk in per_chunk {
        for (l, c) in live.iter_mut().zip(chunk) {
            l.extend(c);
        }
    }
    let kept: usize = live.iter().map(Vec::len).sum();
    let flops = AtomicU64::new(0);
    let tasks: Vec<(usize, &[usize])> = live
        .iter()
        .enumerate()
        .flat_map(|(p, l)| l.chunks(CHUNK_ROWS).map(move |c| (p, c)))
        .collect();
    let swept: Vec<Vec<f32>> = tasks
        .par_iter()
        .with_max_len(1)
        .map(|&(p, task_rows)| {
            let _ftz = crate::runtime::FlushSubnormals::on_this_thread();
            let xp = &x[p * rows * ni..(p + 1) * rows * ni];
            let xs = gather_rows(xp, ni, task_rows);
            let mut o = vec![0.0f32; task_rows.len() * 4];
            with_workspace(arch, |ws| {
                run_part(
                    path,
                    arch,
                    offs,
                    ws,
                    &theta[p * k..(p + 1) * k],
                    &xs,
                    task_rows.len(),
                    PartJob::Forward {
                        out: &mut o,
                        value_only: &[],
                    },
                );
                flops.fetch_add(std::mem::take(&mut ws.flops), Ordering::Relaxed);
            });
            o
        })
        .collect();
    for (&(p, task_rows), o) in tasks.iter().zip(&swept) {
        for (&r, g) in task_rows.iter().zip(o.chunks_exact(4)) {
            out[(p * rows + r) * 4 + 1..(p * rows + r) * 4 + 4].copy_from_slice(&g[1..4]);
        }
    }
    ForwardCounts {
        flops: flops.into_inner(),
        union_rows: (parts * union_rows.len()) as u64,
        union_skipped: (parts * union_rows.len() - kept) as u64,
    }
}

/// The default `negligible` of [`backward`]: 2⁻²⁴, f32's unit roundoff.
pub const NEGLIGIBLE_GRADIENT: f32 = 1.0 / 16_777_216.0;

/// Per part, the four output components' floors of the backward's row
/// skip: `negligible` × the component's largest `|grad_out|` over the
/// part's rows; 0 (exactly zero rows only) where that largest is not
/// finite.
fn negligible_floors(
    parts: usize,
    rows: usize,
    grad_out: &[f32],
    negligible: f32,
) -> Vec<[f32; 4]> {
    grad_out
        .par_chunks(rows * 4)
        .take(parts)
        .map(|g| {
            let mut top = [0.0f32; 4];
            for r in g.chunks_exact(4) {
                for (t, &v) in top.iter_mut().zip(r) {
                    *t = t.max(v.abs());
                }
            }
            top.map(|t| if t.is_finite() { t * negligible } else { 0.0 })
        })
        .collect()
}

/// Backward for all parts: `grad_out [P][M][4]` → (`x_grad [P][M][I]`,
/// `theta_grad [P][K]`), on [`simd_path`]. A part's row whose `|grad_out|`
/// is, in each of the four components, at most `negligible` (a fraction,
/// [`NEGLIGIBLE_GRADIENT`] by default; 0: exactly zero) times that
/// component's largest over the part's rows is skipped: it adds nothing to
/// θ̄ and gets x̄ = 0.
pub fn backward(
    arch: &PackedArch,
    parts: usize,
    rows: usize,
    x: &[f32],
    theta: &[f32],
    grad_out: &[f32],
    negligible: f32,
) -> (Vec<f32>, Vec<f32>) {
    backward_with(
        simd_path(),
        arch,
        parts,
        rows,
        x,
        theta,
        grad_out,
        negligible,
    )
}

/// [`backward`] on a given (supported) path.
pub fn backward_with(
    path: SimdPath,
    arch: &PackedArch,
    parts: usize,
    rows: usize,
    x: &[f32],
    theta: &[f32],
    grad_out: &[f32],
    negligible: f32,
) -> (Vec<f32>, Vec<f32>) {
    let t0 = Instant::now();
    let ni = arch.input;
    let k = arch.packed_len();
    let offs = arch.offsets();
    let mut xg = vec![0.0f32; parts * rows * ni];
    let mut tg = vec![0.0f32; parts * k];
    if rows == 0 {
        return (xg, tg);
    }
    // Tasks of (part, chunk of rows), each with its own θ̄, summed per part
    // in chunk order afterwards: the sum does not depend on the threads,
    // and the last task is short. One chunk a part writes θ̄ directly.
    let floors = negligible_floors(parts, rows, grad_out, negligible);
    let per_task = backward_chunk_rows(rows, parts, k);
    let chunks = rows.div_ceil(per_task);
    let mut partial = vec![0.0f32; if chunks > 1 { parts * chunks * k } else { 0 }];
    let sums = if chunks > 1 { &mut partial } else { &mut tg };
    let tasks: Vec<(usize, usize, &mut [f32], &mut [f32])> =
        crate::fused::part_tasks(&mut xg, rows, per_task, ni)
            .into_iter()
            .zip(sums.chunks_mut(k))
            .map(|((p, start, xgc), tgc)| (p, start, xgc, tgc))
            .collect();
    tasks
        .into_par_iter()
        .with_max_len(1)
        .for_each(|(p, start, xgc, tgc)| {
            let _ftz = crate::runtime::FlushSubnormals::on_this_thread();
            let n = xgc.len() / ni;
            let th = &theta[p * k..(p + 1) * k];
            let xp = &x[(p * rows + start) * ni..(p * rows + start + n) * ni];
            let go = &grad_out[(p * rows + start) * 4..(p * rows + start + n) * 4];
            let job = PartJob::Backward {
                floor: floors[p],
                grad_out: go,
                theta_grad: tgc,
                x_grad: xgc,
            };
            with_workspace(arch, |ws| {
                run_part(path, arch, &offs, ws, th, xp, n, job);
                MATMUL_FLOPS.fetch_add(std::mem::take(&mut ws.flops), Ordering::Relaxed);
                BACKWARD_ROWS.fetch_add(std::mem::take(&mut ws.backward_rows), Ordering::Relaxed);
                SKIPPED_ROWS.fetch_add(std::mem::take(&mut ws.skipped_rows), Ordering::Relaxed);
            });
        });
    if chunks > 1 {
        tg.par_chunks_mut(k).enumerate().for_each(|(p, tgp)| {
            for c in partial[p * chunks * k..(p + 1) * chunks * k].chunks_exact(k) {
                for (t, &v) in tgp.iter_mut().zip(c) {
                    *t += v;
                }
            }
        });
    }
    BACKWARD_NS.fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
    (xg, tg)
}

/// Units of work a second over all of rayon's threads, one stream of
/// `step` a thread for about `seconds`, as the kernel runs (FTZ/DAZ on):
/// `setup` makes a thread's step from the thread's own seeded generator
/// (its operands), and a step returns the units it did.
fn rate_per_thread<S: FnMut() -> u64>(
    seconds: f64,
    setup: impl Fn(&mut unif_core::init::SplitMix64) -> S + Sync,
) -> f64 {
    let threads = rayon::current_num_threads();
    let t0 = Instant::now();
    let units: u64 = (0..threads)
        .into_par_iter()
        .map(|t| {
            let _ftz = crate::runtime::FlushSubnormals::on_this_thread();
            let mut r = unif_core::init::SplitMix64::new(t as u64 + 1);
            let mut step = setup(&mut r);
            let mut done = 0u64;
            while t0.elapsed().as_secs_f64() < seconds {
                for _ in 0..50 {
                    done += step();
                }
            }
            done
        })
        .sum();
    units as f64 / t0.elapsed().as_secs_f64()
}

/// One block's value product `y = a·w` and weight-gradient product
/// `acc += aᵀ·y` ([`matmul_rate`]'s step); adds their flops to `flops`.
#[allow(clippy::too_many_arguments)]
fn product_pair<I: Isa>(
    isa: I,
    flops: &mut u64,
    a: &[f32],
    w: &[f32],
    y: &mut [f32],
    acc: &mut [f32],
    width: usize,
) {
    mm(
        isa,
        flops,
        (BLOCK_ROWS, width, width),
        y,
        width,
        Addend::Zero,
        a,
        (width, 1),
        w,
        width,
    );
    outer_acc(isa, flops, a, y, acc, BLOCK_ROWS, width, width);
}

/// Measured rate of the matmul implementation a path uses, on the shapes of
/// the kernel's products (a block of [`BLOCK_ROWS`] rows × width × width,
/// and the weight-gradient product width × width over the block), one
/// product stream per rayon thread as in the kernel: GFLOP/s of all threads
/// together, over about `seconds`.
pub fn matmul_rate(path: SimdPath, width: usize, seconds: f64) -> f64 {
    assert!(path.is_supported(), "matmul_rate: '{path}' not supported");
    let flops_per_second = rate_per_thread(seconds, |r| {
        let mut v = |n: usize| -> Vec<f32> { (0..n).map(|_| r.normal() as f32).collect() };
        let a = v(BLOCK_ROWS * width);
        let w = v(width * width);
        let mut y = vec![0.0f32; BLOCK_ROWS * width];
        let mut acc = vec![0.0f32; width * width];
        move || {
            let mut flops = 0u64;
            let (a, w, y, acc, f) = (&a, &w, &mut y, &mut acc, &mut flops);
            match path {
                #[cfg(target_arch = "x86_64")]
                SimdPath::Avx2Fma => product_pair(Avx2(()), f, a, w, y, acc, width),
                #[cfg(target_arch = "x86_64")]
                SimdPath::Avx512 => product_pair(Avx512(()), f, a, w, y, acc, width),
                _ => product_pair(Portable, f, a, w, y, acc, width),
            }
            std::hint::black_box((&y, &acc));
            flops
        }
    });
    flops_per_second * 1e-9
}

/// The activation's rate on this machine for `path`, in 10⁹ elements a
/// second over all of rayon's threads: each thread activates a block of
/// [`BLOCK_ROWS`] × `width` pre-activations (standard normal / β, β = 100:
/// the kernel's shapes and the Softplus arguments' scale) for about
/// `seconds`. Shown beside the step, it says what the activation costs
/// per element on each machine.
pub fn activation_rate(path: SimdPath, width: usize, seconds: f64) -> f64 {
    assert!(
        path.is_supported(),
        "activation_rate: '{path}' not supported"
    );
    const BETA: f32 = 100.0;
    let elements_per_second = rate_per_thread(seconds, |r| {
        let n = BLOCK_ROWS * width;
        let y: Vec<f32> = (0..n).map(|_| r.normal() as f32 / BETA).collect();
        let (mut h, mut sig) = (vec![0.0f32; n], vec![0.0f32; n]);
        move || {
            let (y, h, sig) = (&y, &mut h, &mut sig);
            match path {
                #[cfg(target_arch = "x86_64")]
                SimdPath::Avx2Fma => Avx2(()).activate(y, BETA, 1.0, h, sig),
                #[cfg(target_arch = "x86_64")]
                SimdPath::Avx512 => Avx512(()).activate(y, BETA, 1.0, h, sig),
                _ => Portable.activate(y, BETA, 1.0, h, sig),
            }
            std::hint::black_box((&h, &sig));
            n as u64
        }
    });
    elements_per_second * 1e-9
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's part MLP: 7 inputs, 8 hidden layers of 64, skip at 4, β 100.
    fn paper_arch() -> PackedArch {
        arch_of_width(64)
    }

    /// The paper's part MLP with hidden layers of `width`.
    fn arch_of_width(width: usize) -> PackedArch {
        let core = unif_core::mlp::MlpArchitecture {
            input_dim: 7,
            hidden: vec![width; 8],
            output_dim: 1,
            skip_layers: vec![4],
            softplus_beta: 100.0,
        };
        PackedArch {
            dims: core.layer_dims(),
            skip: Some(4),
            input: 7,
            beta: 100.0,
        }
    }

    /// Random weights in the range training produces (pre-activations
    /// spread over the softplus knee), points, and an output gradient.
    fn random_case(arch: &PackedArch, parts: usize, rows: usize, seed: u64) -> [Vec<f32>; 3] {
        let mut r = unif_core::init::SplitMix64::new(seed);
        let mut theta = Vec::with_capacity(parts * arch.packed_len());
        for _ in 0..parts {
            for &(i, o) in &arch.dims {
                let s = (2.0 / i as f64).sqrt();
                theta.extend((0..i * o).map(|_| (r.normal() * s) as f32));
                theta.extend((0..o).map(|_| (r.normal() * 0.02) as f32));
            }
        }
        let x = (0..parts * rows * arch.input)
            .map(|_| (r.normal() * 0.1) as f32)
            .collect();
        let go = (0..parts * rows * 4).map(|_| r.normal() as f32).collect();
        [x, theta, go]
    }

    /// Largest |a − b| relative to the largest |b|, and whether any differ.
    fn diff(a: &[f32], b: &[f32]) -> (f32, bool) {
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-30);
        let worst = a
            .iter()
            .zip(b)
            .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
        assert!(worst.is_finite(), "non-finite difference");
        (worst / scale, a != b)
    }

    /// Row counts below, at and above the block size, and several blocks
    /// with a partial last one.
    fn row_counts() -> [usize; 6] {
        [
            1,
            5,
            BLOCK_ROWS - 1,
            BLOCK_ROWS,
            BLOCK_ROWS + 1,
            2 * BLOCK_ROWS + 37,
        ]
    }

    /// Whether this host is meant to run `path`: its /proc/cpuinfo flags
    /// advertise the features, or `UNIF_REQUIRE_SIMD` (comma-separated
    /// names) lists it; on x86-64, AVX2 + FMA always (every machine this
    /// project runs on has them).
    fn host_should_have(path: SimdPath) -> Option<String> {
        if let Ok(list) = std::env::var("UNIF_REQUIRE_SIMD")
            && list.split(',').any(|n| n.trim() == path.name())
        {
            return Some(format!("UNIF_REQUIRE_SIMD={list} requires it"));
        }
        let flags = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("flags"))
                    .map(|l| l.to_owned())
            })
            .unwrap_or_default();
        let has = |f: &str| flags.split_whitespace().any(|w| w == f);
        match path {
            SimdPath::Portable => Some("every host runs it".into()),
            SimdPath::Avx2Fma if cfg!(target_arch = "x86_64") => {
                Some("every x86-64 machine of this project has AVX2 + FMA".into())
            }
            SimdPath::Avx512 if has("avx512f") => {
                Some("/proc/cpuinfo lists avx512f (the OS may not enable it)".into())
            }
            _ => None,
        }
    }

    /// Whether `path` runs on this host; says NOT RUN when not, and fails
    /// under `CI=true` where the host should have it.
    fn runs_here(path: SimdPath) -> bool {
        if path.is_supported() {
            return true;
        }
        let msg = format!(
            "NOT RUN: the fused kernel's {path} path needs {}, which this host lacks",
            path.needs()
        );
        eprintln!("{msg}");
        if let (true, Some(why)) = (unif_core::fixtures::in_ci(), host_should_have(path)) {
            panic!("{msg}, but this host should have it: {why}");
        }
        false
    }

    /// The SIMD activation against `fast_math::fma::softplus_sigmoid` (then
    /// `· scale`), its scalar reference: bit for bit, over βy from −120 to
    /// 120, around 0, and at ±0, ±∞, NaN (with payloads too) and subnormals, for lengths that
    /// take every branch (whole chunks of vectors, a partial chunk, the
    /// scalar tail).
    fn check_activation(path: SimdPath) {
        if !runs_here(path) {
            return;
        }
        let act: Activation = match path {
            SimdPath::Avx2Fma => simd::activate_avx2,
            SimdPath::Avx512 => simd::activate_avx512,
            SimdPath::Portable => unreachable!("the reference itself"),
        };
        check_activation_fn(&path.to_string(), act);
    }

    /// A SIMD activation: `(y, β, scale, h, σ)`.
    type Activation = unsafe fn(&[f32], f32, f32, &mut [f32], &mut [f32]);

    /// [`check_activation`] of `act`, named `name`; the caller checked that
    /// the CPU has its features.
    fn check_activation_fn(name: &str, act: Activation) {
        let mut ys: Vec<f32> = (-12_000..=12_000).map(|k| k as f32 * 1e-2).collect();
        ys.extend((-2000..=2000).map(|k| k as f32 * 1e-6));
        ys.extend([
            0.0,
            -0.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
            // NaNs with payloads (low mantissa bits set) stay NaN too.
            f32::from_bits(0x7fc0_0123),
            f32::from_bits(0xffc0_01ff),
            f32::MIN_POSITIVE / 8.0,
            -f32::MIN_POSITIVE / 8.0,
            f32::MAX,
            f32::MIN,
        ]);
        let mut checked = 0usize;
        for beta in [1.0f32, 100.0] {
            for scale in [1.0f32, INV_SQRT2] {
                for len in [
                    0usize,
                    1,
                    7,
                    8,
                    15,
                    16,
                    17,
                    63,
                    64,
                    65,
                    127,
                    128,
                    200,
                    255,
                    256,
                    257,
                    264,
                    519,
                    ys.len(),
                ] {
                    let y: Vec<f32> = ys.iter().map(|v| v / beta).cycle().take(len).collect();
                    let (mut h, mut sig) = (vec![0.0f32; len], vec![0.0f32; len]);
                    // SAFETY: the caller checked that the CPU has its features.
                    unsafe { act(&y, beta, scale, &mut h, &mut sig) };
                    for (k, &v) in y.iter().enumerate() {
                        let (sp, sg) = fast_math::fma::softplus_sigmoid(v, beta);
                        let same = |a: f32, b: f32| {
                            a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
                        };
                        assert!(
                            same(h[k], sp * scale) && same(sig[k], sg),
                            "{name} activation at y = {v:e} (β {beta}, scale {scale}, length {len}, \
                             element {k}): ({}, {}) against the scalar ({}, {})",
                            h[k],
                            sig[k],
                            sp * scale,
                            sg
                        );
                        checked += 1;
                    }
                }
            }
        }
        println!("{name} activation: {checked} elements bit for bit equal to the scalar function");
    }

    #[test]
    fn avx2_activation_equals_the_scalar_function() {
        check_activation(SimdPath::Avx2Fma);
    }

    #[test]
    fn avx512_activation_equals_the_scalar_function() {
        check_activation(SimdPath::Avx512);
    }

    /// Forward and backward of `path` against the portable path at every
    /// row count; fails if the outputs are bit-identical everywhere (then
    /// the same code would have run twice).
    fn check_against_portable(path: SimdPath) {
        if runs_here(path) {
            compare_with_portable(path, "");
        }
    }

    fn compare_with_portable(path: SimdPath, how: &str) {
        assert_ne!(path, SimdPath::Portable);
        let arch = paper_arch();
        let parts = 3;
        let mut any_diff = false;
        let mut worst = [0.0f32; 3];
        for (n, rows) in row_counts().into_iter().enumerate() {
            let [x, theta, go] = random_case(&arch, parts, rows, 40 + n as u64);
            let a = forward_with(SimdPath::Portable, &arch, parts, rows, &x, &theta, None);
            let b = forward_with(path, &arch, parts, rows, &x, &theta, None);
            let n = NEGLIGIBLE_GRADIENT;
            let (xa, ta) =
                backward_with(SimdPath::Portable, &arch, parts, rows, &x, &theta, &go, n);
            let (xb, tb) = backward_with(path, &arch, parts, rows, &x, &theta, &go, n);
            for (k, (u, v)) in [(&b, &a), (&xb, &xa), (&tb, &ta)].into_iter().enumerate() {
                let (d, differs) = diff(u, v);
                worst[k] = worst[k].max(d);
                any_diff |= differs;
                assert!(
                    d < 2e-4,
                    "{path} vs portable, {rows} rows, output {k}: relative difference {d:e}"
                );
            }
        }
        println!(
            "compared the {path} path{how} with the portable path at {:?} rows (block {BLOCK_ROWS}): \
             worst relative difference forward {:.1e}, x̄ {:.1e}, θ̄ {:.1e}",
            row_counts(),
            worst[0],
            worst[1],
            worst[2]
        );
        assert!(
            any_diff,
            "{path} and portable gave bit-identical results: the same code ran twice"
        );
    }

    #[test]
    fn avx2_path_matches_the_portable_path() {
        check_against_portable(SimdPath::Avx2Fma);
    }

    #[test]
    fn avx512_path_matches_the_portable_path() {
        check_against_portable(SimdPath::Avx512);
    }

    /// The `avx512` path's code (16-lane tiles 4 vectors wide, 16-lane
    /// masks, the activation in chunks of 16 vectors) with each 16-lane vector
    /// made of two AVX2 vectors, against the portable path: what the real
    /// path runs, but for `Zmm`'s one-line intrinsics wrappers, checked on
    /// hosts without AVX-512 too. Its own 2-thread pool takes the emulation
    /// (a thread-local flag), so no other test's `avx512` runs are affected.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn avx512_code_emulated_on_avx2_matches_the_portable_path() {
        if !runs_here(SimdPath::Avx2Fma) {
            return;
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .start_handler(|_| super::emulated_avx512::ON.set(true))
            .build()
            .expect("a 2-thread pool");
        let before = super::emulated_avx512::CALLS.load(Ordering::Relaxed);
        pool.install(|| compare_with_portable(SimdPath::Avx512, " (emulated on AVX2)"));
        let calls = super::emulated_avx512::CALLS.load(Ordering::Relaxed) - before;
        assert!(calls > 0, "the emulated avx512 code never ran");
        println!("{calls} part tasks ran the avx512 code emulated on AVX2");
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn avx512_activation_emulated_on_avx2_equals_the_scalar_function() {
        if runs_here(SimdPath::Avx2Fma) {
            check_activation_fn("avx512 (emulated on AVX2)", simd::activate_avx512_emulated);
        }
    }

    /// The portable path against a plain f64 evaluation of the network and
    /// of ∂f/∂x by central differences, at every row count.
    #[test]
    fn portable_path_matches_an_f64_reference() {
        let arch = paper_arch();
        let offs = arch.offsets();
        let f64_net = |theta: &[f32], x: &[f64]| -> f64 {
            let mut a: Vec<f64> = x.to_vec();
            for (l, &(i_dim, o_dim)) in arch.dims.iter().enumerate() {
                let input: Vec<f64> = if arch.skip == Some(l) {
                    a.iter()
                        .chain(x.iter())
                        .map(|v| v * std::f64::consts::FRAC_1_SQRT_2)
                        .collect()
                } else {
                    a.clone()
                };
                assert_eq!(input.len(), i_dim);
                let w = &theta[offs[l]..];
                let mut y: Vec<f64> = (0..o_dim).map(|o| w[i_dim * o_dim + o] as f64).collect();
                for (i, &v) in input.iter().enumerate() {
                    for (o, yo) in y.iter_mut().enumerate() {
                        *yo += v * w[i * o_dim + o] as f64;
                    }
                }
                let b = arch.beta as f64;
                a = if l + 1 < arch.dims.len() {
                    y.iter()
                        .map(|&v| (b * v).max(0.0) / b + (-(b * v).abs()).exp().ln_1p() / b)
                        .collect()
                } else {
                    y
                };
            }
            a[0]
        };
        for rows in row_counts() {
            let [x, theta, _] = random_case(&arch, 1, rows, 7 + rows as u64);
            let out = forward_with(SimdPath::Portable, &arch, 1, rows, &x, &theta, None);
            for r in (0..rows).step_by(rows.div_ceil(16)) {
                let xr: Vec<f64> = x[r * 7..r * 7 + 7].iter().map(|&v| v as f64).collect();
                let f = f64_net(&theta, &xr);
                assert!(
                    (out[r * 4] as f64 - f).abs() < 2e-5,
                    "f row {r}: {} vs {f}",
                    out[r * 4]
                );
                for d in 0..3 {
                    let h = 1e-5;
                    let mut p = xr.clone();
                    let mut m = xr.clone();
                    p[d] += h;
                    m[d] -= h;
                    let g = (f64_net(&theta, &p) - f64_net(&theta, &m)) / (2.0 * h);
                    let got = out[r * 4 + 1 + d] as f64;
                    assert!(
                        (got - g).abs() < 2e-3 * g.abs().max(1.0),
                        "g{d} row {r}: {got} vs {g}"
                    );
                }
            }
        }
    }

    /// A part's rows split into tasks of [`CHUNK_ROWS`]: the forward and x̄
    /// equal one pass over all rows bit for bit, θ̄ (summed per chunk, then
    /// over chunks) equals one pass's accumulation within rounding, and
    /// every result is the same bit for bit on 1 and 2 threads.
    #[test]
    fn chunked_tasks_match_one_pass_and_do_not_depend_on_threads() {
        let arch = paper_arch();
        let offs = arch.offsets();
        let path = simd_path();
        let (parts, rows) = (2, 2 * CHUNK_ROWS + 300);
        let [x, theta, mut go] = random_case(&arch, parts, rows, 21);
        // Some zero rows, so that chunks gather different row counts.
        for r in (0..parts * rows).filter(|r| r % 5 == 0) {
            go[r * 4..r * 4 + 4].fill(0.0);
        }
        let k = arch.packed_len();
        let ni = arch.input;
        let (mut f1, mut x1, mut t1) = (vec![], vec![], vec![0.0f32; parts * k]);
        // The floors of the whole part, whatever the chunk.
        let floors = negligible_floors(parts, rows, &go, NEGLIGIBLE_GRADIENT);
        for p in 0..parts {
            let th = &theta[p * k..(p + 1) * k];
            let xp = &x[p * rows * ni..(p + 1) * rows * ni];
            let mut out = vec![0.0f32; rows * 4];
            let mut ws = Workspace::new(&arch);
            run_part(
                path,
                &arch,
                &offs,
                &mut ws,
                th,
                xp,
                rows,
                PartJob::Forward {
                    out: &mut out,
                    value_only: &[],
                },
            );
            f1.extend(out);
            let mut xg = vec![0.0f32; rows * ni];
            let job = PartJob::Backward {
                floor: floors[p],
                grad_out: &go[p * rows * 4..(p + 1) * rows * 4],
                theta_grad: &mut t1[p * k..(p + 1) * k],
                x_grad: &mut xg,
            };
            run_part(path, &arch, &offs, &mut ws, th, xp, rows, job);
            x1.extend(xg);
        }
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let f = forward_with(path, &arch, parts, rows, &x, &theta, None);
                let (xg, tg) = backward_with(
                    path,
                    &arch,
                    parts,
                    rows,
                    &x,
                    &theta,
                    &go,
                    NEGLIGIBLE_GRADIENT,
                );
                (f, xg, tg)
            })
        };
        let (f2, x2, t2) = run(2);
        assert!(f2 == f1, "chunked forward differs from one pass");
        assert!(x2 == x1, "chunked x̄ differs from one pass");
        let (d, differs) = diff(&t2, &t1);
        assert!(d < 1e-5, "chunked θ̄ vs one pass: relative difference {d:e}");
        println!(
            "θ̄ over {} chunks vs one pass: {d:.1e} (bit-identical: {})",
            rows.div_ceil(CHUNK_ROWS),
            !differs
        );
        let (f3, x3, t3) = run(1);
        assert!(f3 == f2 && x3 == x2 && t3 == t2, "1 and 2 threads disagree");
    }

    /// Backward tasks: 8192 rows at the paper's width; at width 1024 (θ̄
    /// of 8.4 M floats a part) one task a part, so the per-task θ̄ stay
    /// within their budget; always whole blocks.
    #[test]
    fn backward_tasks_keep_their_gradient_sums_within_budget() {
        let arch = paper_arch();
        let k = arch.packed_len();
        assert_eq!(backward_chunk_rows(60_016, 20, k), CHUNK_ROWS);
        let kw = arch_of_width(1024).packed_len();
        for (rows, parts) in [(60_016, 20), (1_000, 20), (300_000, 1)] {
            let per = backward_chunk_rows(rows, parts, kw);
            let chunks = rows.div_ceil(per);
            assert!(
                per.is_multiple_of(BLOCK_ROWS) && per >= CHUNK_ROWS,
                "{per} rows a task"
            );
            assert!(
                chunks == 1 || parts * chunks * kw <= PARTIAL_FLOATS,
                "{rows} rows × {parts} parts: {chunks} chunks of θ̄ ({kw} floats) pass the budget"
            );
        }
        assert_eq!(
            backward_chunk_rows(60_016, 20, kw),
            60_016usize.next_multiple_of(BLOCK_ROWS)
        );
    }

    /// Rows whose output gradient is exactly zero are skipped in the
    /// backward (fewer products issued), and the gradients equal those of
    /// the same rows with a tiny non-zero output gradient (which run), on
    /// every path this CPU has.
    #[test]
    fn rows_with_zero_output_gradient_are_skipped_exactly() {
        let arch = paper_arch();
        let offs = arch.offsets();
        let rows = 2 * BLOCK_ROWS + 37;
        let [x, theta, go] = random_case(&arch, 1, rows, 8);
        // Every third row keeps its gradient, the rest are zero.
        let keep = |r: usize| r.is_multiple_of(3);
        let active = (0..rows).filter(|&r| keep(r)).count();
        let with = |v: f32| -> Vec<f32> {
            go.iter()
                .enumerate()
                .map(|(i, &g)| if keep(i / 4) { g } else { v })
                .collect()
        };
        let (zero, tiny) = (with(0.0), with(1e-30));
        for path in SimdPath::supported() {
            let run = |go: &[f32]| {
                let mut ws = Workspace::new(&arch);
                let mut tg = vec![0.0; arch.packed_len()];
                let mut xg = vec![0.0; rows * arch.input];
                let job = PartJob::Backward {
                    floor: [0.0; 4],
                    grad_out: go,
                    theta_grad: &mut tg,
                    x_grad: &mut xg,
                };
                run_part(path, &arch, &offs, &mut ws, &theta, &x, rows, job);
                (tg, xg, ws.flops, ws.skipped_rows)
            };
            let (ts, xs, flops_s, skipped) = run(&zero);
            let (tr, xr, flops_r, none) = run(&tiny);
            assert_eq!((skipped, none), ((rows - active) as u64, 0), "{path}");
            assert_eq!(
                flops_s,
                arch.matmul_flops(active).1,
                "{path}: products issued"
            );
            assert_eq!(flops_r, arch.matmul_flops(rows).1, "{path}");
            let (d, _) = diff(&ts, &tr);
            assert!(d < 1e-5, "{path}: θ̄ differs by {d:e}");
            let (d, _) = diff(&xs, &xr);
            assert!(d < 1e-5, "{path}: x̄ differs by {d:e}");
            for r in (0..rows).filter(|&r| !keep(r)) {
                assert!(
                    xs[r * arch.input..(r + 1) * arch.input]
                        .iter()
                        .all(|&v| v == 0.0)
                );
            }
        }
    }

    /// The forward with union rows: rows outside them are the plain
    /// forward's bit for bit, and so is f on them; ∂f/∂x is the plain
    /// forward's (bit for bit, the same per-row arithmetic on gathered
    /// rows) where the part's share of the union is not negligible and 0
    /// where it is, by [`UnionRows::negligible_share`] of the plain f;
    /// both kinds occur, the products issued fall by the sweeps left out,
    /// and ε = 0 leaves out only parts whose union weight is exactly zero.
    #[test]
    fn union_rows_leave_out_the_sweep_of_parts_with_a_negligible_share() {
        let arch = paper_arch();
        let (parts, rows) = (6, 3 * BLOCK_ROWS + 41);
        let [x, theta, _] = random_case(&arch, parts, rows, 21);
        let ranges = vec![
            3..BLOCK_ROWS + 9,
            2 * BLOCK_ROWS..2 * BLOCK_ROWS + 70,
            rows - 5..rows,
        ];
        let in_union = |r: usize| ranges.iter().any(|u| u.contains(&r));
        let plain = forward_with(SimdPath::Portable, &arch, parts, rows, &x, &theta, None);
        let f = |o: &[f32], p: usize, r: usize| o[(p * rows + r) * 4];
        // k such that the parts' median distance above the nearest one is
        // x = 19.5, where ε = 2⁻²⁴ falls: about half are left out.
        let plain = &plain;
        let mut d: Vec<f32> = (0..rows)
            .filter(|&r| in_union(r))
            .flat_map(|r| {
                let f_min = (0..parts)
                    .map(|p| f(plain, p, r))
                    .fold(f32::INFINITY, f32::min);
                (0..parts).map(move |p| f(plain, p, r) - f_min)
            })
            .filter(|&v| v > 0.0)
            .collect();
        d.sort_by(f32::total_cmp);
        let k = 19.5 / d[d.len() / 2];
        for (negligible, k) in [(NEGLIGIBLE_GRADIENT, k), (0.0, 87.0 / d[d.len() / 2])] {
            let union = UnionRows {
                ranges: ranges.clone(),
                union_k: k,
                negligible,
            };
            for path in SimdPath::supported() {
                let (out, stats) =
                    forward_counted(path, &arch, parts, rows, &x, &theta, Some(&union));
                let reference = forward_with(path, &arch, parts, rows, &x, &theta, None);
                let (mut left_out, mut kept) = (0, 0);
                for r in 0..rows {
                    let f_min = (0..parts)
                        .map(|p| f(&out, p, r))
                        .fold(f32::INFINITY, f32::min);
                    for p in 0..parts {
                        let (o, e) = (
                            &out[(p * rows + r) * 4..][..4],
                            &reference[(p * rows + r) * 4..][..4],
                        );
                        let skip = in_union(r) && union.negligible_share(o[0], f_min);
                        if skip {
                            left_out += 1;
                            assert_eq!(o, [e[0], 0.0, 0.0, 0.0], "{path}: part {p} row {r}");
                            if negligible == 0.0 {
                                let x = k as f64 * (o[0] as f64 - f_min as f64);
                                assert!(x > 87.33, "{path}: ε = 0 left out x = {x}");
                            }
                        } else {
                            kept += usize::from(in_union(r));
                            assert_eq!(
                                o,
                                e,
                                "{path}: part {p} row {r} (union row: {})",
                                in_union(r)
                            );
                        }
                    }
                }
                assert!(
                    left_out > 0 && kept > 0,
                    "{path} ε {negligible}: {left_out} left out, {kept} kept"
                );
                assert_eq!(stats.union_skipped, left_out as u64, "{path}");
                let union_rows: usize = ranges.iter().map(|r| r.len()).sum();
                assert_eq!(stats.union_rows, (parts * union_rows) as u64, "{path}");
                // Left out: one product a layer per part row; run again:
                // the value's products of every kept union row.
                let value: u64 = arch.dims.iter().map(|&(i, o)| 2 * (i * o) as u64).sum();
                let all = arch.matmul_flops(rows).0 * parts as u64;
                assert_eq!(
                    stats.flops,
                    all - value * left_out as u64 + value * kept as u64,
                    "{path}: products issued"
                );
            }
        }
    }

    /// A row whose output gradient is negligible in all four components
    /// (at most [`NEGLIGIBLE_GRADIENT`] × the component's largest over the
    /// part's rows) is skipped like a zero row: the backward equals, bit
    /// for bit, the exact backward of the gradient with those rows zeroed,
    /// and differs from the exact backward of the gradient itself. A row
    /// with one component above its floor, or a NaN, runs.
    #[test]
    fn rows_with_negligible_output_gradient_are_skipped_like_zero_rows() {
        let arch = paper_arch();
        let (parts, rows) = (2, 2 * BLOCK_ROWS + 37);
        let [x, theta, mut go] = random_case(&arch, parts, rows, 12);
        // Rows 1 mod 3: every component 10⁻⁹ of its value (negligible);
        // rows 2 mod 9: the same but the last component (runs).
        let negligible = |r: usize| r % 3 == 1;
        for (i, g) in go.iter_mut().enumerate() {
            let (r, c) = ((i / 4) % rows, i % 4);
            if negligible(r) || (r % 9 == 2 && c < 3) {
                *g *= 1e-9;
            }
        }
        let zeroed: Vec<f32> = go
            .iter()
            .enumerate()
            .map(|(i, &g)| if negligible((i / 4) % rows) { 0.0 } else { g })
            .collect();
        let expected = (0..rows).filter(|&r| negligible(r)).count();
        let offs = arch.offsets();
        let floors = negligible_floors(parts, rows, &go, NEGLIGIBLE_GRADIENT);
        for path in SimdPath::supported() {
            let skip = backward_with(
                path,
                &arch,
                parts,
                rows,
                &x,
                &theta,
                &go,
                NEGLIGIBLE_GRADIENT,
            );
            let exact_zeroed = backward_with(path, &arch, parts, rows, &x, &theta, &zeroed, 0.0);
            let exact = backward_with(path, &arch, parts, rows, &x, &theta, &go, 0.0);
            assert!(
                skip == exact_zeroed,
                "{path}: not the backward of the zeroed gradient"
            );
            assert!(skip != exact, "{path}: nothing was skipped");
            let (d, _) = diff(&skip.1, &exact.1);
            assert!(d < 1e-6, "{path}: θ̄ moved by {d:e}");
            for p in 0..parts {
                let mut ws = Workspace::new(&arch);
                let (mut tg, mut xg) = (vec![0.0; arch.packed_len()], vec![0.0; rows * arch.input]);
                let job = PartJob::Backward {
                    floor: floors[p],
                    grad_out: &go[p * rows * 4..(p + 1) * rows * 4],
                    theta_grad: &mut tg,
                    x_grad: &mut xg,
                };
                let xp = &x[p * rows * arch.input..(p + 1) * rows * arch.input];
                let th = &theta[p * arch.packed_len()..(p + 1) * arch.packed_len()];
                run_part(path, &arch, &offs, &mut ws, th, xp, rows, job);
                assert_eq!(ws.skipped_rows, expected as u64, "{path}, part {p}");
            }
        }
        // A NaN keeps its row (and reaches θ̄); a non-finite largest value
        // leaves that component at exact zeros only.
        let mut nan = go.clone();
        nan[4 + 2] = f32::NAN;
        let (_, tg) = backward_with(
            SimdPath::Portable,
            &arch,
            parts,
            rows,
            &x,
            &theta,
            &nan,
            NEGLIGIBLE_GRADIENT,
        );
        assert!(
            tg[..arch.packed_len()].iter().any(|v| v.is_nan()),
            "the NaN row was skipped"
        );
        let g = [1.0, f32::INFINITY, f32::NAN, -2.0, 0.5, 3.0, 1.0, 0.0];
        let f = negligible_floors(1, 2, &g, 0.5);
        assert_eq!(f, vec![[0.5, 0.0, 0.5, 1.0]]);
        assert_eq!(negligible_floors(1, 2, &g, 0.0), vec![[0.0, 0.0, 0.0, 0.0]]);
    }

    #[test]
    fn flop_count_matches_the_products_issued() {
        let arch = paper_arch();
        let offs = arch.offsets();
        for rows in row_counts() {
            let [x, theta, go] = random_case(&arch, 1, rows, 3);
            let mut ws = Workspace::new(&arch);
            let mut out = vec![0.0; rows * 4];
            part(
                Portable,
                &arch,
                &offs,
                &mut ws,
                &theta,
                &x,
                rows,
                PartJob::Forward {
                    out: &mut out,
                    value_only: &[],
                },
            );
            let fwd = ws.flops;
            let mut tg = vec![0.0; arch.packed_len()];
            let mut xg = vec![0.0; rows * 7];
            let job = PartJob::Backward {
                floor: [0.0; 4],
                grad_out: &go,
                theta_grad: &mut tg,
                x_grad: &mut xg,
            };
            part(Portable, &arch, &offs, &mut ws, &theta, &x, rows, job);
            assert_eq!(
                (fwd, ws.flops - fwd),
                arch.matmul_flops(rows),
                "{rows} rows"
            );
        }
    }

    #[test]
    fn column_sums_are_row_by_row_sums_bit_for_bit() {
        let mut r = unif_core::init::SplitMix64::new(11);
        // Whole groups of 64, a remainder, and widths below one group.
        for width in [1, 7, 64, 100, 128, 130] {
            for rows in [0, 1, 5, 64] {
                let y: Vec<f32> = (0..rows * width).map(|_| r.normal() as f32).collect();
                let start: Vec<f32> = (0..width).map(|_| r.normal() as f32).collect();
                let mut want = start.clone();
                for yr in y.chunks_exact(width) {
                    for (w, &v) in want.iter_mut().zip(yr) {
                        *w += v;
                    }
                }
                let mut got = start.clone();
                add_column_sums(&mut got, &y);
                let same = got
                    .iter()
                    .zip(&want)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "width {width}, rows {rows}: {got:?} vs {want:?}");
                if rows > 0 {
                    assert_ne!(got, start, "width {width}, rows {rows}: nothing added");
                }
            }
        }
    }

    #[test]
    fn path_names_and_selection() {
        for p in SimdPath::ALL {
            assert_eq!(SimdPath::parse(p.name()), Some(p));
        }
        assert_eq!(SimdPath::parse("sse"), None);
        assert!(SimdPath::detected().is_supported());
        assert!(SimdPath::Portable.is_supported());
        for p in SimdPath::ALL {
            if !p.is_supported() {
                let e = force_simd_path(Some(p)).unwrap_err();
                assert!(e.to_string().contains(p.needs()), "{e}");
            }
        }
        println!(
            "supported paths here: {:?}, chosen: {}",
            SimdPath::supported(),
            simd_path()
        );
    }
}
