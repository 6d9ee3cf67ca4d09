//! Min and median of a run's timings (benchmarks report both over ≥ 5
//! steps after a warm-up: a shared host's timings vary ±15 % in one run).

/// The median of `values` (the mean of the two middle ones of an even
/// count; NaN when empty).
pub fn median(values: &[f64]) -> f64 {
    let mut s = values.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

/// The smallest of `values` (NaN when empty; NaNs in it are skipped).
pub fn min(values: &[f64]) -> f64 {
    values.iter().copied().fold(f64::NAN, f64::min)
}

/// `(min, median)` of `values` (both NaN when empty).
pub fn min_median(values: &[f64]) -> (f64, f64) {
    (min(values), median(values))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_counts() {
        assert!(median(&[]).is_nan());
        assert_eq!(median(&[3.0]), 3.0);
        assert_eq!(median(&[2.0, 1.0]), 1.5);
        assert_eq!(median(&[4.0, 1.0, 3.0]), 3.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
    }

    #[test]
    fn min_and_median_together() {
        let (lo, mid) = min_median(&[]);
        assert!(lo.is_nan() && mid.is_nan());
        assert_eq!(min_median(&[5.0, 2.0, 9.0, 4.0]), (2.0, 4.5));
        assert_eq!(min(&[f64::NAN, 3.0, 1.0]), 1.0);
    }
}
