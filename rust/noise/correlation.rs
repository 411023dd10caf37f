//! The binned cross-correlation of two series on irregular times, behind the residual whiteness and
//! input cross-correlation tests (docs/method.md section 9). O(n S), S the most samples within the
//! widest lag; the shifts run in parallel and are summed in order, so the result does not depend on
//! the thread count.

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::record::check_finite;

/// Sums of a_i b_j and the pair counts N_k over the pairs (i, j) whose time difference t_j - t_i,
/// divided by `spacing` and rounded half to even, is `lags[k]` (integers of either sign; `t` sorted).
/// Each pair once: the shift s = j - i >= 0 takes lag +rint(d / spacing), and for s > 0 the pair
/// (j, i) takes -rint(d / spacing). Per shift the products are summed in sample order, then the
/// shifts in increasing order: the order of the numpy reference (tests/test_residuals.py).
pub fn binned_correlation(t: &[f64], a: &[f64], b: &[f64], spacing: f64, lags: &[i64]) -> Result<(Vec<f64>, Vec<f64>)> {
    let n = t.len();
    if a.len() != n || b.len() != n {
        return Err(Error::Input(format!("t, a and b must have equal lengths, got {n}, {} and {}", a.len(), b.len())));
    }
    check_finite("t", t)?;
    check_finite("a", a)?;
    check_finite("b", b)?;
    if !(spacing.is_finite() && spacing > 0.0) {
        return Err(Error::Input(format!("spacing must be finite and > 0, got {spacing}")));
    }
    crate::record::check_sorted("t", t)?;
    let (Some(&lo), Some(&hi)) = (lags.iter().min(), lags.iter().max()) else {
        return Err(Error::Input("lags is empty: give at least one lag".into()));
    };
    let width = hi.checked_sub(lo).filter(|&w| w < 1 << 24).ok_or_else(|| {
        Error::Input(format!("lags from {lo} to {hi}: at most 2^24 consecutive integers"))
    })?;
    // the position of each lag (the last of repeated ones), None for the integers between
    let mut slot = vec![None; width as usize + 1];
    for (i, &k) in lags.iter().enumerate() {
        slot[(k - lo) as usize] = Some(i);
    }
    let reach = (lo.abs().max(hi.abs()) as f64 + 0.5) * spacing;
    // the widest shift: from each i, the first j with t_j >= t_i + reach
    let mut span = 0;
    let mut j = 0;
    for (i, &ti) in t.iter().enumerate() {
        j = j.max(i);
        while j < n && t[j] < ti + reach {
            j += 1;
        }
        span = span.max(j - i);
    }
    let m = lags.len();
    // one shift, one sign: the products of its pairs summed in sample order, and their count
    let pass = |s: usize, sign: f64, pair: &dyn Fn(usize) -> f64| {
        let mut sums = vec![0.0; m];
        let mut counts = vec![0usize; m];
        for i in 0..n - s {
            let k = (sign * (t[i + s] - t[i]) / spacing).round_ties_even();
            if k >= lo as f64 && k <= hi as f64 {
                if let Some(p) = slot[(k as i64 - lo) as usize] {
                    sums[p] += pair(i);
                    counts[p] += 1;
                }
            }
        }
        (sums, counts)
    };
    let per: Vec<Vec<(Vec<f64>, Vec<usize>)>> = (0..=span.min(n.saturating_sub(1)))
        .into_par_iter()
        .map(|s| {
            let mut v = vec![pass(s, 1.0, &|i| a[i] * b[i + s])];
            if s > 0 {
                v.push(pass(s, -1.0, &|i| a[i + s] * b[i]));
            }
            v
        })
        .collect();
    let mut sums = vec![0.0; m];
    let mut counts = vec![0.0; m];
    for (s, c) in per.into_iter().flatten() {
        for p in 0..m {
            sums[p] += s[p];
            counts[p] += c[p] as f64;
        }
    }
    Ok((sums, counts))
}
