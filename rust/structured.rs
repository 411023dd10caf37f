//! The O(n p^2) transported sweep for the likelihood (method.md section 3).
//!
//! For a single step or impulse the output kernel is semiseparable: for
//! a_i >= a_j, O1_ij = sum_r v_{j,r} exp(-beta kappa_r (a_i - a_j)) with
//! integer rate multipliers kappa_r (0 and m_h for a step, m_h for an
//! impulse) and bounded right generators v_j. The LDL' factorisation of
//! O1 + rho I then runs as a Kalman-like recursion whose state is transported
//! by exp(-beta kappa_r Delta) <= 1 between consecutive samples, never split
//! into growing and decaying exponentials.

use crate::error::{Error, Result};
use crate::input::{Excitation, Kind};
use crate::kernel::StableSpline;
use crate::likelihood::{Noise, Terms};
use crate::record::Record;
use crate::scalar::{KahanSum, LogSum, Real};

/// A pivot below this fraction of its diagonal means numerically not positive definite.
const PIVOT_TOL: f64 = 1e-14;

/// The structured path needs a single step or a single impulse: its (time, weight).
pub fn supports(input: &Excitation) -> Result<(f64, f64)> {
    match input.single() {
        Some(one) => Ok(one),
        None => Err(Error::Input(format!(
            "method=\"structured\" supports a single step or impulse; this input has {} switches: use method=\"dense\" \
             (or \"auto\")",
            input.len()
        ))),
    }
}

/// Generator layout of a single-component input: rate multipliers kappa_r
/// (rates beta * kappa_r) with kappa = [0, m_0, .., m_(q-1)] for a step and
/// [m_0, .., m_(q-1)] for an impulse.
fn kappa(kind: Kind, q: usize) -> Vec<u32> {
    let m = (0..q).map(|h| (2 * q - h - 1) as u32);
    match kind {
        Kind::Step => std::iter::once(0).chain(m).collect(),
        Kind::Impulse => m.collect(),
    }
}

/// Right generators v (bounded) of sample lag `a` into `row`, returning diag O1(a, a)
/// (unit weight; the caller scales by w^2); `e` = e^(-beta a).
#[inline]
fn generators<T: Real>(k: &StableSpline<T>, kind: Kind, a: f64, e: T, row: &mut [T]) -> T {
    match kind {
        Kind::Step => k.step_generators_with(a, e, row),
        Kind::Impulse => {
            let mut eb = T::cst(1.0);
            for _ in 0..2 * k.q - 1 {
                eb *= e;
            }
            let mut s = T::cst(0.0);
            for h in 0..k.q {
                row[h] = eb * k.gam[h];
                s += row[h];
            }
            s
        }
    }
}

/// Q, log det and (if `want_alpha`) alpha1 = (O1 + rho I)^-1 y by the transported sweep,
/// with generators computed on the fly: O(n p^2) time, O(1) extra memory for the value
/// (O(n p) when alpha is wanted).
pub fn terms<T: Real>(k: &StableSpline<T>, rec: &Record, noise: Noise<T>, want_alpha: bool) -> Result<Terms<T>> {
    let (d0, w) = supports(&rec.input)?;
    let kind = rec.input.kind;
    let w2 = w * w;
    let kap = kappa(kind, k.q);
    let rho = noise.rho(k, rec);
    macro_rules! dispatch {
        ($($p:literal)*) => {
            match kap.len() {
                $($p => sweep::<T, $p>(k, kind, &kap, w2, rho, d0, rec, want_alpha),)*
                p => Err(Error::Input(format!("unsupported generator rank {p}"))),
            }
        };
    }
    dispatch!(1 2 3 4 5 6 7 8 9)
}

/// The carried e^(-beta a_i) is recomputed exactly every this many samples (in
/// between it is the product of transport factors, relative drift <= 32 eps).
const RESYNC: usize = 32;

/// Transport factors exp(-beta kappa_r delta) as powers of e = exp(-beta delta).
#[inline]
fn transport<T: Real, const P: usize>(e: T, kappa: &[u32]) -> [T; P] {
    let mut pows = [T::cst(1.0); 18];
    let max = kappa.iter().copied().max().unwrap_or(0) as usize;
    for j in 1..=max {
        pows[j] = pows[j - 1] * e;
    }
    let mut out = [T::cst(1.0); P];
    for r in 0..P {
        out[r] = pows[kappa[r] as usize];
    }
    out
}

#[allow(clippy::too_many_arguments)]
fn sweep<T: Real, const P: usize>(
    k: &StableSpline<T>,
    kind: Kind,
    kappa: &[u32],
    w2: f64,
    rho: T,
    d0: f64,
    rec: &Record,
    want_alpha: bool,
) -> Result<Terms<T>> {
    let (t, y) = (&rec.t, &rec.y);
    let n = t.len();
    let beta = k.beta;
    let mut s_mat = [[T::cst(0.0); P]; P];
    let mut f = [T::cst(0.0); P];
    let mut w_prev = [T::cst(0.0); P];
    let mut v = [T::cst(0.0); 9];
    let (mut d_prev, mut z_prev) = (T::cst(0.0), T::cst(0.0));
    // d, z and w of every row, kept only for the backward solve of alpha.
    let keep = if want_alpha { n } else { 0 };
    let (mut dv, mut zv, mut wv) = (vec![0.0; keep], vec![0.0; keep], vec![0.0; keep * P]);
    // Values by compensated sums; tangents (d ln d = d'/d) by plain sums.
    let (mut quad, mut dlog) = (T::cst(0.0), T::cst(0.0));
    let (mut quad_c, mut logdet_c) = (KahanSum::default(), LogSum::default());
    let mut e_a = T::cst(1.0);
    for i in 0..n {
        if i % RESYNC == 0 {
            e_a = (beta * -(t[i] - d0)).exp();
        }
        if i > 0 {
            let e = (beta * -(t[i] - t[i - 1])).exp();
            if i % RESYNC != 0 {
                e_a *= e;
            }
            let phi = transport::<T, P>(e, kappa);
            for r in 0..P {
                let dw = d_prev * w_prev[r];
                for c in 0..=r {
                    let x = phi[r] * phi[c] * (s_mat[r][c] + dw * w_prev[c]);
                    s_mat[r][c] = x;
                    s_mat[c][r] = x;
                }
                f[r] = phi[r] * (f[r] + w_prev[r] * z_prev);
            }
        }
        let diag = generators(k, kind, t[i] - d0, e_a, &mut v[..P]) * w2 + rho;
        let (mut us, mut uf) = (T::cst(0.0), T::cst(0.0));
        let mut s = [T::cst(0.0); P];
        for r in 0..P {
            for c in 0..P {
                s[r] += s_mat[r][c];
            }
            us += s[r];
            uf += f[r];
        }
        let d = diag - us;
        if !(d.val() > PIVOT_TOL * diag.val()) {
            return Err(Error::NotPositiveDefinite { pivot: i, value: d.val() });
        }
        let inv_d = T::cst(1.0) / d;
        for r in 0..P {
            w_prev[r] = (v[r] * w2 - s[r]) * inv_d;
        }
        let z = uf * -1.0 + y[i];
        let zd = z * z * inv_d;
        quad += zd;
        quad_c.add(zd.val());
        if T::NT > 0 {
            dlog += d * inv_d.val();
        }
        logdet_c.add(d.val());
        if want_alpha {
            dv[i] = d.val();
            zv[i] = z.val();
            for r in 0..P {
                wv[i * P + r] = w_prev[r].val();
            }
        }
        d_prev = d;
        z_prev = z;
    }
    let alpha = want_alpha.then(|| {
        // Backward sweep: alpha = L^-T D^-1 z with g_i = sum_{j>i} exp(-c (a_j - a_i)) alpha_j.
        let beta_v = beta.val();
        let mut alpha = vec![0.0; n];
        let mut gsum = [0.0f64; P];
        alpha[n - 1] = zv[n - 1] / dv[n - 1];
        for i in (0..n - 1).rev() {
            let phi = transport::<f64, P>((-beta_v * (t[i + 1] - t[i])).exp(), kappa);
            let mut acc = 0.0;
            for r in 0..P {
                gsum[r] = phi[r] * (gsum[r] + alpha[i + 1]);
                acc += wv[i * P + r] * gsum[r];
            }
            alpha[i] = zv[i] / dv[i] - acc;
        }
        alpha
    });
    let tangents = |x: T| (0..T::NT).map(|i| x.tan(i)).collect::<Vec<_>>();
    Ok(Terms {
        quad: T::with_tangents(quad_c.value(), &tangents(quad)),
        logdet: T::with_tangents(logdet_c.value(), &tangents(dlog)),
        alpha,
    })
}
