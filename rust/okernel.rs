//! Dense output kernels O and cross kernels (method.md section 2), built in
//! parallel. This is the reference path that the structured sweep is tested
//! against, so it evaluates the closed forms directly (no generators).

use faer::Mat;
use rayon::prelude::*;

use crate::input::{Excitation, Kind};
use crate::kernel::StableSpline;
use crate::scalar::Real;

/// Whether an output at `lag` after an elementary input of `kind` depends on it:
/// a step response is 0 at lag 0, an impulse response is g(0) there.
#[inline]
pub fn active(kind: Kind, lag: f64) -> bool {
    match kind {
        Kind::Step => lag > 0.0,
        Kind::Impulse => lag >= 0.0,
    }
}

/// Cov of two outputs at lags a, b driven by unit elementary inputs of
/// kinds `ka`, `kb` (lam = 1): k, K1 or K2; 0 before either input acts.
#[inline]
pub fn pair_kernel<T: Real>(k: &StableSpline<T>, ka: Kind, a: f64, kb: Kind, b: f64) -> T {
    if !active(ka, a) || !active(kb, b) {
        return T::cst(0.0);
    }
    match (ka, kb) {
        (Kind::Step, Kind::Step) => k.k2(a, b),
        (Kind::Impulse, Kind::Impulse) => k.k(a, b),
        (Kind::Impulse, Kind::Step) => k.k1(a, b),
        (Kind::Step, Kind::Impulse) => k.k1(b, a),
    }
}

/// Cov(y1(t1), y2(t2)) at lam = 1 for outputs driven by inputs `e1`, `e2`
/// (superposition, method.md section 2).
#[inline]
pub fn cross<T: Real>(k: &StableSpline<T>, e1: &Excitation, t1: f64, e2: &Excitation, t2: f64) -> T {
    let mut s = T::cst(0.0);
    for (d1, w1) in e1.times.iter().zip(&e1.weights) {
        let a = t1 - d1;
        if !active(e1.kind, a) {
            continue;
        }
        for (d2, w2) in e2.times.iter().zip(&e2.weights) {
            let b = t2 - d2;
            if active(e2.kind, b) {
                s += pair_kernel(k, e1.kind, a, e2.kind, b) * (w1 * w2);
            }
        }
    }
    s
}

/// Rows of at least this many samples are built in parallel.
const PAR_MIN: usize = 256;

/// Dense cross-kernel matrix C_ij = Cov(y1(t1_i), y2(t2_j)) (lam = 1), as
/// value and, for [`Real`] types with tangents, tangent matrices via `split`.
pub fn cross_matrix_with<T: Real, const N: usize>(
    k: &StableSpline<T>,
    e1: &Excitation,
    t1: &[f64],
    e2: &Excitation,
    t2: &[f64],
    split: impl Fn(T) -> (f64, [f64; N]) + Sync,
) -> (Mat<f64>, Vec<Mat<f64>>) {
    let (m, n) = (t1.len(), t2.len());
    let mut vals = vec![0.0; m * n];
    let mut tans = vec![[0.0; N]; m * n];
    let fill = |(i, (vrow, trow)): (usize, (&mut [f64], &mut [[f64; N]]))| {
        for j in 0..n {
            let (v, d) = split(cross(k, e1, t1[i], e2, t2[j]));
            vrow[j] = v;
            trow[j] = d;
        }
    };
    if m * n >= PAR_MIN * PAR_MIN / 4 {
        vals.par_chunks_mut(n.max(1)).zip(tans.par_chunks_mut(n.max(1))).enumerate().for_each(fill);
    } else {
        vals.chunks_mut(n.max(1)).zip(tans.chunks_mut(n.max(1))).enumerate().for_each(fill);
    }
    let value = Mat::from_fn(m, n, |i, j| vals[i * n + j]);
    let tangents = (0..N).map(|r| Mat::from_fn(m, n, |i, j| tans[i * n + j][r])).collect();
    (value, tangents)
}

/// Dense cross-kernel matrix (values only).
pub fn cross_matrix(k: &StableSpline<f64>, e1: &Excitation, t1: &[f64], e2: &Excitation, t2: &[f64]) -> Mat<f64> {
    cross_matrix_with::<f64, 0>(k, e1, t1, e2, t2, |v| (v, [])).0
}

/// Dense output kernel O_ij = Cov(y(t_i), y(t_j)) at lam = 1 (method.md section 2).
pub fn output_kernel(k: &StableSpline<f64>, e: &Excitation, t: &[f64]) -> Mat<f64> {
    cross_matrix(k, e, t, e, t)
}
