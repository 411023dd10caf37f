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

/// Dense cross-kernel matrix C_ij = Cov(y1(t1_i), y2(t2_j)) (lam = 1), rows in parallel.
pub fn cross_matrix(k: &StableSpline<f64>, e1: &Excitation, t1: &[f64], e2: &Excitation, t2: &[f64]) -> Mat<f64> {
    let n = t2.len();
    let row = |t: &f64| t2.iter().map(|s| cross(k, e1, *t, e2, *s)).collect::<Vec<f64>>();
    let rows: Vec<Vec<f64>> =
        if t1.len() * n >= PAR_MIN * PAR_MIN { t1.par_iter().map(row).collect() } else { t1.iter().map(row).collect() };
    Mat::from_fn(t1.len(), n, |i, j| rows[i][j])
}

/// Per-lag parts of the output kernel, computed once per (sample, input component):
/// for a step, K2(a, b) = K2(lo, lo) + sum_h gam_h phi_h(lo) e^(-beta m_h lo) gap f_1(beta m_h gap)
/// (gap = hi - lo); for an impulse, k(a, b) = e^(-B lo) sum_h gam_h e^(-beta m_h gap).
struct LagParts<T: Real> {
    lag: f64,
    weight: f64,
    diag: T,
    p: [T; crate::kernel::MAX_ORDER],
}

fn lag_parts<T: Real>(k: &StableSpline<T>, e: &Excitation, t: f64) -> Vec<LagParts<T>> {
    let mut out = Vec::with_capacity(e.len());
    for (d, w) in e.times.iter().zip(&e.weights) {
        let a = t - d;
        if !active(e.kind, a) {
            continue;
        }
        let mut p = [T::cst(0.0); crate::kernel::MAX_ORDER];
        let diag = match e.kind {
            Kind::Step => {
                for h in 0..k.q {
                    p[h] = k.phi(h, a) * (k.beta * -(k.m[h] * a)).exp() * k.gam[h];
                }
                k.k2_diag(a)
            }
            Kind::Impulse => (k.big_b() * -a).exp(),
        };
        out.push(LagParts { lag: a, weight: *w, diag, p });
    }
    out
}

#[inline]
fn pair_from_parts<T: Real>(k: &StableSpline<T>, kind: Kind, x: &LagParts<T>, y: &LagParts<T>) -> T {
    let (lo, gap) = if x.lag <= y.lag { (x, y.lag - x.lag) } else { (y, x.lag - y.lag) };
    let mut s = T::cst(0.0);
    match kind {
        Kind::Step => {
            s += lo.diag;
            if gap > 0.0 {
                for h in 0..k.q {
                    s += lo.p[h] * crate::scalar::g1(k.beta * (k.m[h] * gap)) * gap;
                }
            }
        }
        Kind::Impulse => {
            for h in 0..k.q {
                s += (k.beta * -(k.m[h] * gap)).exp() * k.gam[h];
            }
            s *= lo.diag;
        }
    }
    s
}

/// Dense output kernel O1 of a record (lam = 1, method.md section 2) with the
/// tangent matrices of a [`Real`] with tangents: lower triangle computed from
/// per-lag parts, in parallel over columns, then mirrored.
pub fn output_kernel_with<T: Real>(k: &StableSpline<T>, e: &Excitation, t: &[f64]) -> (Mat<f64>, Vec<Mat<f64>>) {
    let n = t.len();
    let parts: Vec<Vec<LagParts<T>>> = if n >= PAR_MIN {
        t.par_iter().map(|&ti| lag_parts(k, e, ti)).collect()
    } else {
        t.iter().map(|&ti| lag_parts(k, e, ti)).collect()
    };
    let nt = T::NT;
    // Column-major value and tangent buffers: chunk j is column j of all 1 + nt matrices.
    let mut buf = vec![0.0; n * n * (1 + nt)];
    let fill = |(j, col): (usize, &mut [f64])| {
        for i in j..n {
            let mut s = T::cst(0.0);
            for x in &parts[i] {
                for y in &parts[j] {
                    s += pair_from_parts(k, e.kind, x, y) * (x.weight * y.weight);
                }
            }
            col[i * (1 + nt)] = s.val();
            for r in 0..nt {
                col[i * (1 + nt) + 1 + r] = s.tan(r);
            }
        }
    };
    if n >= PAR_MIN {
        buf.par_chunks_mut(n * (1 + nt)).enumerate().for_each(fill);
    } else {
        buf.chunks_mut((n * (1 + nt)).max(1)).enumerate().for_each(fill);
    }
    let at = |r: usize| {
        let buf = &buf;
        move |i: usize, j: usize| {
            let (i, j) = if i >= j { (i, j) } else { (j, i) };
            buf[j * n * (1 + nt) + i * (1 + nt) + r]
        }
    };
    let value = Mat::from_fn(n, n, at(0));
    let tangents = (0..nt).map(|r| Mat::from_fn(n, n, at(1 + r))).collect();
    (value, tangents)
}

/// Dense output kernel O_ij = Cov(y(t_i), y(t_j)) at lam = 1 (method.md section 2).
pub fn output_kernel(k: &StableSpline<f64>, e: &Excitation, t: &[f64]) -> Mat<f64> {
    output_kernel_with(k, e, t).0
}
