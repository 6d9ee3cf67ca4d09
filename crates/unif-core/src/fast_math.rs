//! Branch-free f32 exp / log1p / softplus / sigmoid for the hot loops of the
//! part MLPs (training kernel, CPU field), written so that a loop over them
//! vectorises: no calls into libm, selects instead of branches, and every
//! division by β hoistable (`* (1/β)`).
//!
//! Two flavours with the same semantics and the same error bound:
//! - the functions at the top level use plain multiply + add: portable,
//!   vectorise on every target (SSE2, wasm simd128, NEON);
//! - [`fma`] uses fused multiply-add (`f32::mul_add`): for code compiled
//!   with FMA enabled (x86-64 `target_feature(enable = "fma")`, aarch64),
//!   where `mul_add` is one instruction. Elsewhere `mul_add` is a libm call:
//!   do not use [`fma`] there.
//!
//! They also evaluate their polynomials differently: the plain flavour by
//! Estrin's scheme (short dependency chains, for loops bound by one
//! element's latency), [`fma`] by Horner's rule (four multiplies fewer an
//! element, for the training kernel's SIMD activation, which keeps several
//! vectors in flight and is bound by its multiply-add ports); see
//! `exp_poly!`.
//!
//! Error bounds, tested against f64 over the ranges the kernels use
//! (`tests::error_bounds_against_f64`):
//! - [`exp_neg`]: e^x for x ≤ 0, relative error ≤ [`EXP_REL_ERR`] for
//!   x ∈ [−87, 0]; below −87 it returns e^−87 ≈ 1.6·10⁻³⁸ (absolute error
//!   < 2·10⁻³⁸: f32's normal range ends there);
//! - [`ln_1p_unit`]: ln(1 + e) for e ∈ [0, 1], relative error ≤ [`LN1P_REL_ERR`];
//! - [`softplus`]: `ln(1 + e^(βy))/β`, relative error ≤ [`SOFTPLUS_REL_ERR`]
//!   for |βy| ≤ 87 (absolute < 2·10⁻³⁸/β below);
//! - [`sigmoid`]: `1/(1 + e^(−x))`, relative error ≤ [`SIGMOID_REL_ERR`] for
//!   |x| ≤ 87 (absolute < 2·10⁻³⁸ below);
//! - [`softplus_sigmoid`]: both of the above, `σ(βy)` being softplus' slope,
//!   from one exponential and one division; its softplus' relative error is
//!   ≤ [`SOFTPLUS_SIGMOID_REL_ERR`] (the division's rounding adds to it).
//!
//! NaN in gives NaN out (a diverging run is not hidden).

/// Relative error bound of [`exp_neg`] on [−87, 0].
pub const EXP_REL_ERR: f32 = 3.0e-7;
/// Relative error bound of [`ln_1p_unit`] on [0, 1].
pub const LN1P_REL_ERR: f32 = 3.2e-7;
/// Relative error bound of [`softplus`].
pub const SOFTPLUS_REL_ERR: f32 = 5.0e-7;
/// Relative error bound of the first value of [`softplus_sigmoid`] (a
/// per-float scan found 5.3·10⁻⁷ at β = 100, y = −5.724489·10⁻³).
pub const SOFTPLUS_SIGMOID_REL_ERR: f32 = 6.0e-7;
/// Relative error bound of [`sigmoid`] (and of the second value of
/// [`softplus_sigmoid`]).
pub const SIGMOID_REL_ERR: f32 = 4.0e-7;

/// The constants of the functions below, public so that explicitly
/// vectorised copies (the training kernel's SIMD activation) compute the
/// same arithmetic bit for bit.
pub mod consts {
    /// log₂ e.
    pub const LOG2E: f32 = std::f32::consts::LOG2_E;
    /// ln 2 split so that n·LN2_HI is exact for |n| < 2⁹.
    pub const LN2_HI: f32 = 0.693_145_75;
    /// ln 2 − [`LN2_HI`].
    pub const LN2_LO: f32 = 1.428_606_8e-6;
    /// 1.5·2²³: adding it rounds to the nearest integer, kept in the low
    /// mantissa bits.
    pub const MAGIC: f32 = 12_582_912.0;
    /// Lower clamp of [`super::exp_neg`]'s argument.
    pub const EXP_MIN_ARG: f32 = -87.0;
    /// e^r ≈ Σ cᵢ rⁱ, i = 0..=5, on |r| ≤ ln2/2: minimax for the relative
    /// error with f32 coefficients (c₀ = 1; Lawson's algorithm, each
    /// coefficient rounded to f32 in turn and the higher ones refitted):
    /// 9.2·10⁻⁸ before rounding of the evaluation, against 1.6·10⁻⁷ for the
    /// degree-6 Taylor polynomial in f32 it replaced (one multiply-add more).
    pub const EXP_POLY: [f32; 6] = [
        1.0,
        0.999_999_7,
        0.499_991_5,
        0.166_676_49,
        0.041_897_82,
        0.008_289_589,
    ];
    /// atanh(s)/s ≈ Σ aᵢ s²ⁱ, i = 0..=4, on s ∈ [0, 1/3]: minimax for the
    /// relative error, fitted as [`EXP_POLY`]: 4.5·10⁻⁹, against 1.4·10⁻⁸ for
    /// the series Σ s²ⁱ/(2i + 1) to i = 6 in f32 it replaced (two
    /// multiply-adds more).
    pub const ATANH_POLY: [f32; 5] = [1.0, 0.333_332_1, 0.200_107_19, 0.140_015_13, 0.140_033_93];
}

use consts::{ATANH_POLY as A, EXP_MIN_ARG, EXP_POLY as T, LN2_HI, LN2_LO, LOG2E, MAGIC};

/// e^r ≈ Σ cᵢ rⁱ to i = 5 ([`consts::EXP_POLY`]) by one of two schemes:
/// - `estrin`: pairs in r, then in r² and r⁴: a dependency chain of 3
///   multiply-adds, for loops bound by one element's latency (the plain
///   flavour's auto-vectorised loops), at two multiplies more;
/// - `horner`: 5 multiply-adds in a chain and no multiplies, for callers
///   that keep several independent vectors in flight (the training
///   kernel's SIMD activation), where the multiply-add ports are the bound.
macro_rules! exp_poly {
    (estrin, $madd:path, $r:expr) => {{
        let r = $r;
        let r2 = r * r;
        let a = $madd(r, T[1], T[0]);
        let b = $madd(r, T[3], T[2]);
        let c = $madd(r, T[5], T[4]);
        let r4 = r2 * r2;
        let ab = $madd(b, r2, a);
        $madd(c, r4, ab)
    }};
    (horner, $madd:path, $r:expr) => {{
        let r = $r;
        let p = $madd(r, T[5], T[4]);
        let p = $madd(p, r, T[3]);
        let p = $madd(p, r, T[2]);
        let p = $madd(p, r, T[1]);
        $madd(p, r, T[0])
    }};
}

/// atanh(s)/s ≈ Σ aᵢ s²ⁱ to i = 4 ([`consts::ATANH_POLY`]) from s², by the
/// schemes of [`exp_poly`] (Estrin: a chain of 3, two multiplies more;
/// Horner: a chain of 4 multiply-adds).
macro_rules! atanh_poly {
    (estrin, $madd:path, $s2:expr) => {{
        let s2 = $s2;
        let s4 = s2 * s2;
        let a = $madd(s2, A[1], A[0]);
        let b = $madd(s2, A[3], A[2]);
        let s8 = s4 * s4;
        let ab = $madd(b, s4, a);
        $madd(s8, A[4], ab)
    }};
    (horner, $madd:path, $s2:expr) => {{
        let s2 = $s2;
        let p = $madd(s2, A[4], A[3]);
        let p = $madd(p, s2, A[2]);
        let p = $madd(p, s2, A[1]);
        $madd(p, s2, A[0])
    }};
}

macro_rules! kernels {
    ($madd:path, $scheme:ident) => {
        /// e^x for x ≤ 0 (clamped at −87): x = n·ln2 + r, |r| ≤ ln2/2, e^r
        /// by a degree-5 minimax polynomial ([`consts::EXP_POLY`]), 2ⁿ from
        /// the exponent bits.
        #[inline(always)]
        pub fn exp_neg(x: f32) -> f32 {
            // A select, not `max`, so that NaN stays NaN.
            let x = if x < EXP_MIN_ARG { EXP_MIN_ARG } else { x };
            let t = $madd(x, LOG2E, MAGIC);
            let n = t - MAGIC;
            let r = $madd(n, -LN2_HI, x);
            let r = $madd(n, -LN2_LO, r);
            let p = exp_poly!($scheme, $madd, r);
            // n ∈ [−126, 0] here, so the biased exponent is ≥ 1.
            let k = t.to_bits() as i32 - MAGIC.to_bits() as i32;
            p * f32::from_bits(((k + 127) << 23) as u32)
        }

        /// ln(1 + e) for e ∈ [0, 1] without forming 1 + e: 2·atanh(s),
        /// s = e/(2 + e) ≤ 1/3, by a degree-4 minimax polynomial in s²
        /// ([`consts::ATANH_POLY`]).
        #[inline(always)]
        pub fn ln_1p_unit(e: f32) -> f32 {
            atanh_series(e / (2.0 + e))
        }

        #[inline(always)]
        fn atanh_series(s: f32) -> f32 {
            let p = atanh_poly!($scheme, $madd, s * s);
            2.0 * s * p
        }

        /// Softplus_β(y) = ln(1 + e^(βy))/β = max(y, 0) + ln(1 + e^(−|βy|))/β.
        #[inline(always)]
        pub fn softplus(y: f32, beta: f32) -> f32 {
            let e = exp_neg(-(beta * y).abs());
            $madd(ln_1p_unit(e), 1.0 / beta, relu(y))
        }

        /// σ(x) = 1/(1 + e^(−x)), from e = e^(−|x|): 1/(1+e) or e/(1+e).
        #[inline(always)]
        pub fn sigmoid(x: f32) -> f32 {
            let e = exp_neg(-x.abs());
            let inv = 1.0 / (1.0 + e);
            if x >= 0.0 { inv } else { e * inv }
        }

        /// (Softplus_β(y), σ(βy)) from one exponential and one division:
        /// with e = e^(−|βy|) and d = 1/((1 + e)(2 + e)), 1/(1+e) = (2+e)·d
        /// and e/(2+e) = e(1+e)·d.
        #[inline(always)]
        pub fn softplus_sigmoid(y: f32, beta: f32) -> (f32, f32) {
            let by = beta * y;
            let e = exp_neg(-by.abs());
            let one_e = 1.0 + e;
            let two_e = 2.0 + e;
            let d = 1.0 / (one_e * two_e);
            let inv = two_e * d;
            let s = (e * one_e) * d;
            let sp = $madd(atanh_series(s), 1.0 / beta, relu(y));
            (sp, if by >= 0.0 { inv } else { e * inv })
        }
    };
}

/// max(y, 0) keeping NaN.
#[inline(always)]
fn relu(y: f32) -> f32 {
    if y < 0.0 { 0.0 } else { y }
}

#[inline(always)]
fn madd_plain(a: f32, b: f32, c: f32) -> f32 {
    a * b + c
}

kernels!(madd_plain, estrin);

/// The same functions with fused multiply-add; only for code compiled with
/// FMA (see the module documentation).
pub mod fma {
    use super::{A, EXP_MIN_ARG, LN2_HI, LN2_LO, LOG2E, MAGIC, T, relu};

    #[inline(always)]
    fn madd_fused(a: f32, b: f32, c: f32) -> f32 {
        a.mul_add(b, c)
    }

    kernels!(madd_fused, horner);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Softplus of the f32 product βy (both sides round it the same way: the
    /// bound is the approximation's, not the argument's rounding, which
    /// alone is |βy|·2⁻²⁴ relative for negative βy).
    fn softplus64(y: f32, beta: f32) -> f64 {
        let by = (beta * y) as f64;
        (by.max(0.0) + (-by.abs()).exp().ln_1p()) / beta as f64
    }

    fn sigmoid64(x: f64) -> f64 {
        if x >= 0.0 {
            1.0 / (1.0 + (-x).exp())
        } else {
            let e = x.exp();
            e / (1.0 + e)
        }
    }

    /// Largest relative error of `got` against `want` over the samples.
    fn worst(samples: impl Iterator<Item = (f32, f64)>) -> f64 {
        samples.fold(0.0, |m, (got, want)| {
            m.max((got as f64 - want).abs() / want.abs().max(1e-37))
        })
    }

    type Fns = (
        fn(f32) -> f32,
        fn(f32) -> f32,
        fn(f32, f32) -> f32,
        fn(f32) -> f32,
        fn(f32, f32) -> (f32, f32),
    );

    fn check(name: &str, (exp, ln1p, sp, sig, spsig): Fns) {
        // exp on [−87, 0] (the kernels' argument is −|βy|), 10⁶ samples.
        let n = 1_000_000;
        let e = worst((0..=n).map(|k| {
            let x = -87.0 * k as f32 / n as f32;
            (exp(x), (x as f64).exp())
        }));
        let l = worst((0..=n).map(|k| {
            let v = k as f32 / n as f32;
            (ln1p(v), (v as f64).ln_1p())
        }));
        // Softplus(β) for the β the models use (1, 10, 100, 1000) over
        // βy ∈ [−86.9, 86.9], on a grid and at 10⁶ random floats (the
        // worst cases sit between grid points), and σ(x) over the same
        // range.
        let (mut s, mut g, mut s2, mut g2) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut uniform = move || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        for beta in [1.0f32, 10.0, 100.0, 1000.0] {
            let grid = (-86_900..=86_900).map(|k| k as f32 * 1e-3 / beta);
            let random: Vec<f32> = (0..1_000_000).map(|_| uniform() * 86.9 / beta).collect();
            // The worst float a per-float scan found.
            for y in grid.chain(random).chain([-5.724489e-3]) {
                let want = softplus64(y, beta);
                let want_s = sigmoid64((beta * y) as f64);
                let rel = |a: f32, w: f64| (a as f64 - w).abs() / w.max(1e-37);
                s = s.max(rel(sp(y, beta), want));
                g = g.max(rel(sig(beta * y), want_s));
                let (a, b) = spsig(y, beta);
                s2 = s2.max(rel(a, want));
                g2 = g2.max(rel(b, want_s));
            }
        }
        println!(
            "{name}: exp {e:.2e}, ln1p {l:.2e}, softplus {s:.2e} / {s2:.2e}, sigmoid {g:.2e} / {g2:.2e} (relative)"
        );
        assert!(e <= EXP_REL_ERR as f64, "{name} exp_neg: {e:e}");
        assert!(l <= LN1P_REL_ERR as f64, "{name} ln_1p_unit: {l:e}");
        assert!(s <= SOFTPLUS_REL_ERR as f64, "{name} softplus: {s:e}");
        assert!(
            s2 <= SOFTPLUS_SIGMOID_REL_ERR as f64,
            "{name} softplus_sigmoid: {s2:e}"
        );
        assert!(
            g.max(g2) <= SIGMOID_REL_ERR as f64,
            "{name} sigmoid: {g:e} {g2:e}"
        );
        // A test that cannot fail is a defect: the approximations are not exact.
        assert!(e > 0.0 && l > 0.0, "{name}: compared with itself?");
    }

    #[test]
    fn error_bounds_against_f64() {
        check(
            "plain",
            (exp_neg, ln_1p_unit, softplus, sigmoid, softplus_sigmoid),
        );
        check(
            "fma",
            (
                fma::exp_neg,
                fma::ln_1p_unit,
                fma::softplus,
                fma::sigmoid,
                fma::softplus_sigmoid,
            ),
        );
    }

    #[test]
    fn limits() {
        assert_eq!(exp_neg(0.0), 1.0);
        assert_eq!(exp_neg(-200.0), exp_neg(-87.0));
        assert!(exp_neg(-87.0) < 2e-38);
        assert_eq!(sigmoid(0.0), 0.5);
        assert_eq!(softplus(50.0, 100.0), 50.0);
        assert!(softplus(-1.0, 100.0) < 1e-37);
        assert!(exp_neg(f32::NEG_INFINITY) < 2e-38);
        for f in [exp_neg, ln_1p_unit, sigmoid, fma::exp_neg, fma::sigmoid] {
            assert!(f(f32::NAN).is_nan());
        }
        assert!(softplus(f32::NAN, 100.0).is_nan());
        let (a, b) = softplus_sigmoid(f32::NAN, 100.0);
        assert!(a.is_nan() && b.is_nan());
    }
}
