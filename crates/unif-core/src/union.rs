//! The "improved union": a soft-min-weighted average of the part SDFs,
//! `F = Σ_n softmax_n(−k f_n) · f_n` (k per metre), computed stably.
//!
//! `∂F/∂f_i = s_i (1 − k (f_i − F))` with `s = softmax(−k f)`.

/// The value F, the softmax weights s_n and the argmin label. A part at +∞
/// (nothing there) has weight 0 and adds nothing; all parts at +∞ give +∞
/// with the weight on the first.
pub fn soft_union(f: &[f32], k: f32) -> (f32, Vec<f32>, usize) {
    let (label, min) =
        f.iter()
            .copied()
            .enumerate()
            .fold(
                (0, f32::INFINITY),
                |(bi, bv), (i, v)| if v < bv { (i, v) } else { (bi, bv) },
            );
    if f.iter().all(|&v| v == f32::INFINITY) {
        let mut s = vec![0.0; f.len()];
        if let Some(first) = s.first_mut() {
            *first = 1.0;
        }
        return (f32::INFINITY, s, label);
    }
    let mut s: Vec<f32> = f.iter().map(|&v| (-k * (v - min)).exp()).collect();
    let total: f32 = s.iter().sum();
    s.iter_mut().for_each(|v| *v /= total);
    // 0 · ∞ would be NaN: a part with no weight adds nothing (a NaN
    // weight, from a NaN or −∞ part, still makes F NaN).
    let value = s
        .iter()
        .zip(f)
        .filter(|(a, _)| **a != 0.0)
        .map(|(a, b)| a * b)
        .sum();
    (value, s, label)
}

/// `∂F/∂f_i` for every part.
pub fn soft_union_partials(f: &[f32], k: f32) -> Vec<f32> {
    let (value, s, _) = soft_union(f, k);
    s.iter()
        .zip(f)
        .map(|(&si, &fi)| union_partial(si, fi, value, k))
        .collect()
}

/// `∂F/∂f_i = s_i (1 − k (f_i − F))` from one part's weight and value; 0
/// for a part without weight (also at f_i = +∞, where the product is 0 · ∞);
/// NaN stays NaN.
pub fn union_partial(s_i: f32, f_i: f32, value: f32, k: f32) -> f32 {
    if s_i == 0.0 {
        0.0
    } else if f_i == value {
        s_i // also both +∞
    } else {
        s_i * (1.0 - k * (f_i - value))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng, rngs::StdRng};

    #[test]
    fn soft_union_is_above_min_and_tends_to_it() {
        let mut rng = StdRng::seed_from_u64(41);
        for _ in 0..100 {
            let f: Vec<f32> = (0..20).map(|_| rng.random_range(-0.2..0.5)).collect();
            let min = f.iter().copied().fold(f32::INFINITY, f32::min);
            let (v, s, label) = soft_union(&f, 200.0);
            assert!(v >= min - 1e-6, "{v} < {min}");
            assert_eq!(f[label], min);
            assert!((s.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            let mut prev = f32::INFINITY;
            for k in [10.0, 100.0, 1e3, 1e4, 1e5] {
                let gap = soft_union(&f, k).0 - min;
                assert!(gap <= prev + 1e-6);
                prev = gap;
            }
            assert!(prev < 1e-4);
        }
    }

    #[test]
    fn soft_union_partials_match_finite_differences() {
        let mut rng = StdRng::seed_from_u64(42);
        for _ in 0..50 {
            let f: Vec<f32> = (0..6).map(|_| rng.random_range(-0.02..0.02)).collect();
            let d = soft_union_partials(&f, 200.0);
            for i in 0..f.len() {
                let h = 1e-4;
                let mut fp = f.clone();
                let mut fm = f.clone();
                fp[i] += h;
                fm[i] -= h;
                let fd = (soft_union(&fp, 200.0).0 - soft_union(&fm, 200.0).0) / (2.0 * h);
                assert!((fd - d[i]).abs() < 5e-3, "{fd} vs {}", d[i]);
            }
            // The partials sum to one (shifting all f by c shifts F by c).
            assert!((d.iter().sum::<f32>() - 1.0).abs() < 1e-4);
        }
    }

    #[test]
    fn parts_at_infinity_add_nothing() {
        let (v, s, label) = soft_union(&[0.01, f32::INFINITY, 0.02], 200.0);
        let (w, _, _) = soft_union(&[0.01, 0.02], 200.0);
        assert!((v - w).abs() < 1e-7, "{v} vs {w}");
        assert_eq!((s[1], label), (0.0, 0));
        let d = soft_union_partials(&[0.01, f32::INFINITY, 0.02], 200.0);
        assert!(d.iter().all(|x| x.is_finite()), "{d:?}");
        assert_eq!(d[1], 0.0);
        let (v, s, _) = soft_union(&[f32::INFINITY; 3], 200.0);
        assert_eq!(v, f32::INFINITY);
        assert_eq!(s, [1.0, 0.0, 0.0]);
    }

    #[test]
    fn nan_and_minus_infinity_stay_visible() {
        for bad in [f32::NAN, f32::NEG_INFINITY] {
            let (v, _, _) = soft_union(&[0.01, bad, 0.02], 200.0);
            assert!(v.is_nan(), "{bad}: {v}");
            let d = soft_union_partials(&[0.01, bad, 0.02], 200.0);
            assert!(d.iter().all(|x| x.is_nan()), "{bad}: {d:?}");
        }
        let (v, _, _) = soft_union(&[f32::NAN, f32::INFINITY], 200.0);
        assert!(v.is_nan(), "{v}");
        let (v, _, _) = soft_union(&[f32::NAN; 3], 200.0);
        assert!(v.is_nan(), "{v}");
    }

    #[test]
    fn far_parts_do_not_matter() {
        let (v, _, label) = soft_union(&[0.01, 5.0, 7.0], 200.0);
        assert!((v - 0.01).abs() < 1e-7);
        assert_eq!(label, 0);
    }
}
