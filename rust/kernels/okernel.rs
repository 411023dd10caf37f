//! Dense output kernels O and cross kernels (method.md section 2), built in
//! parallel. This is the reference path that the structured sweep is tested
//! against, so it evaluates the closed forms directly (no generators).

use faer::Mat;
use rayon::prelude::*;

use crate::input::{Excitation, Kind};
use crate::kernels::{splits, AnyKernel, Kernel, MAX_RANK};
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
pub fn pair_kernel<T: Real>(k: &AnyKernel<T>, ka: Kind, a: f64, kb: Kind, b: f64) -> T {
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
pub fn cross<T: Real>(k: &AnyKernel<T>, e1: &Excitation, t1: f64, e2: &Excitation, t2: f64) -> T {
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

/// `xs.map(f)` in parallel when `par` (work large enough to pay for rayon), serially otherwise.
pub(crate) fn map_maybe_par<X: Sync, R: Send>(xs: &[X], par: bool, f: impl Fn(&X) -> R + Sync + Send) -> Vec<R> {
    if par {
        xs.par_iter().map(f).collect()
    } else {
        xs.iter().map(f).collect()
    }
}

/// Dense cross-kernel matrix C_ij = Cov(y1(t1_i), y2(t2_j)) (lam = 1), rows in parallel.
/// Step trains use the merged sums of [`TrainParts`] (see [`MERGE_MIN_SWITCHES`]).
pub fn cross_matrix(k: &AnyKernel<f64>, e1: &Excitation, t1: &[f64], e2: &Excitation, t2: &[f64]) -> Mat<f64> {
    let n = t2.len();
    let par = t1.len() * n >= PAR_MIN * PAR_MIN;
    let rows: Vec<Vec<f64>> = if merged(k, e1, t1, e2, t2) {
        let p2: Vec<TrainParts<f64>> = t2.iter().map(|&s| TrainParts::new(k, e2, s)).collect();
        let row = |t: &f64| {
            let p1 = TrainParts::new(k, e1, *t);
            p2.iter().map(|p| p1.cross(p, k.rank())).collect::<Vec<f64>>()
        };
        map_maybe_par(t1, par, row)
    } else {
        let row = |t: &f64| t2.iter().map(|s| cross(k, e1, *t, e2, *s)).collect::<Vec<f64>>();
        map_maybe_par(t1, par, row)
    };
    Mat::from_fn(t1.len(), n, |i, j| rows[i][j])
}

/// The split form of [`TrainParts`] cancels like eps / (beta lag) for lags short against
/// 1 / beta; below this beta * (longest lag) the pairwise closed forms are used (the
/// merged sums are tested to 1e-11 of the kernel scale from beta * span = 0.1 on).
pub const MERGE_MIN_BETA_LAG: f64 = 0.1;

/// Whether the cross kernel of outputs to `e1` at `t1` and to `e2` at `t2` is summed by
/// [`TrainParts`]: step trains, and lags long enough against 1 / beta.
pub fn merged<T: Real>(k: &AnyKernel<T>, e1: &Excitation, t1: &[f64], e2: &Excitation, t2: &[f64]) -> bool {
    let longest = |e: &Excitation, t: &[f64]| t.iter().fold(f64::NEG_INFINITY, |m, &x| m.max(x)) - e.start();
    let lag = longest(e1, t1).max(longest(e2, t2));
    e1.kind == Kind::Step
        && e2.kind == Kind::Step
        && e1.len().max(e2.len()) >= MERGE_MIN_SWITCHES
        && k.beta().val() * lag >= MERGE_MIN_BETA_LAG
        && splits(k, lag)
}

/// Per-lag parts of the output kernel, computed once per (sample, input component):
/// for a step, K2(a, b) = K2(lo, lo) + sum_h gam_h phi_h(lo) e^(-beta m_h lo) gap f_1(beta m_h gap)
/// (gap = hi - lo); for an impulse, k(a, b) = e^(-B lo) sum_h gam_h e^(-beta m_h gap).
struct LagParts<T: Real> {
    lag: f64,
    weight: f64,
    diag: T,
    p: [T; MAX_RANK],
}

fn lag_parts<T: Real>(k: &AnyKernel<T>, e: &Excitation, t: f64) -> Vec<LagParts<T>> {
    let mut out = Vec::with_capacity(e.len());
    for (d, w) in e.times.iter().zip(&e.weights) {
        let a = t - d;
        if !active(e.kind, a) {
            continue;
        }
        let mut p = [T::cst(0.0); MAX_RANK];
        let diag = match e.kind {
            Kind::Step => {
                for h in 0..k.rank() {
                    p[h] = k.decayed_phi(h, a) * k.c(h);
                }
                k.k2_diag(a)
            }
            Kind::Impulse => (k.diag_rate() * -a).exp(),
        };
        out.push(LagParts { lag: a, weight: *w, diag, p });
    }
    out
}

#[inline]
fn pair_from_parts<T: Real>(k: &AnyKernel<T>, kind: Kind, x: &LagParts<T>, y: &LagParts<T>) -> T {
    let (lo, gap) = if x.lag <= y.lag { (x, y.lag - x.lag) } else { (y, x.lag - y.lag) };
    let mut s = T::cst(0.0);
    match kind {
        Kind::Step => {
            s += lo.diag;
            if gap > 0.0 {
                for h in 0..k.rank() {
                    s += lo.p[h] * crate::scalar::g1(k.mu_times(h, gap)) * gap;
                }
            }
        }
        Kind::Impulse => {
            for h in 0..k.rank() {
                s += (-k.mu_times(h, gap)).exp() * k.c(h);
            }
            s *= lo.diag;
        }
    }
    s
}

/// A step train of at least this many switches uses the merged sums of [`TrainParts`]
/// (O(m) per entry) instead of the m^2 pairwise closed forms.
pub const MERGE_MIN_SWITCHES: usize = 2;

/// Per-sample parts of a step train (method.md section 2, superposition) for sums
/// over all pairs of lags in O(m): the active lags ascending with their weights,
/// F(a), G_h(a), and suffix sums over the lags >= a of w and of w e^(-beta m_h a).
/// Then sum_(k,l) w_k w_l K2(a_k, b_l) is two merges over sorted lags
/// (K2(a, b) = F(b) + sum_h e^(-beta m_h a) G_h(b) for a >= b).
pub struct TrainParts<T: Real> {
    lag: Vec<f64>,
    w: Vec<f64>,
    f: Vec<T>,
    g: Vec<T>,
    sum_w: Vec<f64>,
    sum_we: Vec<T>,
}

impl<T: Real> TrainParts<T> {
    pub fn new(k: &AnyKernel<T>, e: &Excitation, t: f64) -> Self {
        let q = k.rank();
        let mut lags: Vec<(f64, f64)> =
            e.times.iter().zip(&e.weights).map(|(d, w)| (t - d, *w)).filter(|&(a, _)| active(Kind::Step, a)).collect();
        lags.sort_by(|x, y| x.0.total_cmp(&y.0));
        let n = lags.len();
        let (mut f, mut g, mut ex) = (Vec::with_capacity(n), vec![T::cst(0.0); n * q], vec![T::cst(0.0); n * q]);
        for (i, &(a, _)) in lags.iter().enumerate() {
            f.push(k.step_split(a, &mut g[i * q..(i + 1) * q], &mut ex[i * q..(i + 1) * q]));
        }
        let (mut sum_w, mut sum_we) = (vec![0.0; n + 1], vec![T::cst(0.0); (n + 1) * q]);
        for i in (0..n).rev() {
            let w = lags[i].1;
            sum_w[i] = sum_w[i + 1] + w;
            for h in 0..q {
                sum_we[i * q + h] = sum_we[(i + 1) * q + h] + ex[i * q + h] * w;
            }
        }
        let (lag, w) = lags.into_iter().unzip();
        Self { lag, w, f, g, sum_w, sum_we }
    }

    /// sum over lags b_l of `y` of w_l [F(b_l) W(>= b_l) + sum_h G_h(b_l) WE_h(>= b_l)],
    /// W and WE the suffix sums of `self`; `strict` takes lags > b_l instead.
    #[inline]
    fn half(&self, y: &Self, q: usize, strict: bool) -> T {
        let (mut s, mut p) = (T::cst(0.0), 0);
        for l in 0..y.lag.len() {
            let b = y.lag[l];
            while p < self.lag.len() && (self.lag[p] < b || (strict && self.lag[p] == b)) {
                p += 1;
            }
            if p == self.lag.len() {
                break;
            }
            let mut x = y.f[l] * self.sum_w[p];
            for h in 0..q {
                x += y.g[l * q + h] * self.sum_we[p * q + h];
            }
            s += x * y.w[l];
        }
        s
    }

    /// sum_(k,l) w_k w_l K2(a_k, b_l) over the lags a of `self` and b of `other` (lam = 1).
    #[inline]
    pub fn cross(&self, other: &Self, q: usize) -> T {
        self.half(other, q, false) + other.half(self, q, true)
    }
}

/// Per-sample parts and the pair sum of one of the two ways to build an output kernel.
enum Parts<T: Real> {
    Pairwise(Vec<Vec<LagParts<T>>>),
    Merged(Vec<TrainParts<T>>),
}

impl<T: Real> Parts<T> {
    fn new(k: &AnyKernel<T>, e: &Excitation, t: &[f64], merge: bool) -> Self {
        let par = t.len() >= PAR_MIN;
        if merge {
            let one = |&ti: &f64| TrainParts::new(k, e, ti);
            Parts::Merged(map_maybe_par(t, par, one))
        } else {
            let one = |&ti: &f64| lag_parts(k, e, ti);
            Parts::Pairwise(map_maybe_par(t, par, one))
        }
    }

    #[inline]
    fn entry(&self, k: &AnyKernel<T>, kind: Kind, i: usize, j: usize) -> T {
        match self {
            Parts::Merged(p) => p[i].cross(&p[j], k.rank()),
            Parts::Pairwise(p) => {
                let mut s = T::cst(0.0);
                for x in &p[i] {
                    for y in &p[j] {
                        s += pair_from_parts(k, kind, x, y) * (x.weight * y.weight);
                    }
                }
                s
            }
        }
    }
}

/// Dense output kernel O1 of a record (lam = 1, method.md section 2) with the
/// tangent matrices of a [`Real`] with tangents: lower triangle computed from
/// per-sample parts, in parallel over columns, then mirrored. Step trains of
/// [`MERGE_MIN_SWITCHES`] or more switches cost O(n^2 m), other inputs O(n^2 m^2).
pub fn output_kernel_with<T: Real>(k: &AnyKernel<T>, e: &Excitation, t: &[f64]) -> (Mat<f64>, Vec<Mat<f64>>) {
    build(k, e, t, merged(k, e, t, e, t))
}

/// O1 by the m^2 pairwise closed forms for any input: the reference the merged sums are
/// benchmarked against (benches/likelihood.rs).
pub fn output_kernel_pairwise(k: &AnyKernel<f64>, e: &Excitation, t: &[f64]) -> Mat<f64> {
    build(k, e, t, false).0
}

fn build<T: Real>(k: &AnyKernel<T>, e: &Excitation, t: &[f64], merge: bool) -> (Mat<f64>, Vec<Mat<f64>>) {
    let n = t.len();
    let parts = Parts::new(k, e, t, merge);
    let nt = T::NT;
    // Column-major value and tangent buffers: chunk j is column j of all 1 + nt matrices.
    let mut buf = vec![0.0; n * n * (1 + nt)];
    let fill = |(j, col): (usize, &mut [f64])| {
        for i in j..n {
            let s = parts.entry(k, e.kind, i, j);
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
pub fn output_kernel(k: &AnyKernel<f64>, e: &Excitation, t: &[f64]) -> Mat<f64> {
    output_kernel_with(k, e, t).0
}
