//! The O(n p^2) transported sweep for the likelihood (method.md section 3).
//!
//! For a single step or impulse the output kernel is semiseparable: for
//! a_i >= a_j, O1_ij = sum_r v_{j,r} exp(-c_r (a_i - a_j)) with the kernel's
//! state rates c_r (0 and mu_h for a step, mu_h for an impulse) and bounded right
//! generators v_j (rust/kernels: [`Kernel::generators`], [`Kernel::transport`]). The LDL'
//! factorisation of O1 + rho I then runs as a Kalman-like recursion whose state is
//! transported by exp(-c_r Delta) <= 1 between consecutive samples, never split
//! into growing and decaying exponentials.
//!
//! The coloured-noise term rho_ou exp(-|t_i - t_j| / ell) is semiseparable of rank 1
//! (right generator rho_ou, rate 1 / ell): one more state, transported by exp(-Delta / ell).
//! The sweep is monomorphised on its presence, so white noise runs the same code as before.

use crate::error::{Error, Result};
use crate::input::{Excitation, Kind};
use crate::kernels::{AnyKernel, Kernel, MAX_CARRIED, MAX_SWEEP};
use crate::noise::{Noise, OffsetTerms, Ou, Terms, Want};
use crate::record::Record;
use crate::scalar::{KahanSum, LogSum, Real};

/// A pivot below this fraction of its diagonal means numerically not positive definite.
const PIVOT_TOL: f64 = 1e-14;

/// The structured path needs a single step or a single impulse: its (time, weight).
pub fn supports(input: &Excitation) -> Result<(f64, f64)> {
    match input.single() {
        Some(one) => Ok(one),
        None => Err(Error::Input(format!(
            "method \"structured\" supports a single step or impulse; this input has {} switches: use method \"grid\" \
             or \"dense\" (or \"auto\")",
            input.len()
        ))),
    }
}

/// Q, log det and (if wanted) alpha1 = (O1 + rho I)^-1 y and the leave-one-out residuals
/// by the transported sweep, with generators computed on the fly: O(n p^2) time, O(1) extra
/// memory for the value (O(n p) when alpha or the residuals are wanted).
pub fn terms<T: Real>(k: &AnyKernel<T>, rec: &Record, noise: Noise<T>, ou: Option<Ou<T>>, want: Want) -> Result<Terms<T>> {
    Ok(run(k, rec, noise, ou, want, false)?.0)
}

/// The factors Sigma1 = L D L' of the sweep (y is not used): d_i and the right generators w_i
/// of L's columns, with what transports them. The posterior covariances (rust/posterior/bands.rs) solve
/// against them in O(n p) per right-hand side.
pub struct Factors {
    pub d: Vec<f64>,
    /// n x p, row-major.
    pub w: Vec<f64>,
    pub p: usize,
    kernel: AnyKernel<f64>,
    kind: Kind,
    /// 1 / ell of the coloured-noise state (the last one), if any.
    inv_ell: Option<f64>,
}

impl Factors {
    /// Transport factors of the p states from sample i - 1 to i into `out[..p]`.
    #[inline]
    pub fn transport(&self, t: &[f64], i: usize, out: &mut [f64]) {
        let dt = t[i] - t[i - 1];
        transport_gap(&self.kernel, self.kind, dt, out);
        if let Some(inv_ell) = self.inv_ell {
            out[self.p - 1] = (-inv_ell * dt).exp();
        }
    }
}

/// The kernel's carried exponentials exp(-rate_j x) into `e`.
#[inline]
fn carried<T: Real>(k: &AnyKernel<T>, x: f64, e: &mut [T; MAX_CARRIED]) {
    let (rates, nc) = k.carried_rates();
    for j in 0..nc {
        e[j] = (rates[j] * -x).exp();
    }
}

/// Transport factors of the kernel's states over a gap `dt` into `out[..sweep_rank]`.
#[inline]
fn transport_gap<T: Real>(k: &AnyKernel<T>, kind: Kind, dt: f64, out: &mut [T]) {
    let mut e = [T::cst(1.0); MAX_CARRIED];
    carried(k, dt, &mut e);
    k.transport(kind, &e, out);
}

pub fn factors(k: &AnyKernel<f64>, rec: &Record, noise: Noise<f64>, ou: Option<Ou<f64>>) -> Result<Factors> {
    run(k, rec, noise, ou, Want::default(), true)?.1.ok_or_else(|| Error::Numerical("the sweep kept no factors".into()))
}

fn run<T: Real>(
    k: &AnyKernel<T>,
    rec: &Record,
    noise: Noise<T>,
    ou: Option<Ou<T>>,
    want: Want,
    keep: bool,
) -> Result<(Terms<T>, Option<Factors>)> {
    let (d0, w) = supports(&rec.input)?;
    let kind = rec.input.kind;
    let w2 = w * w;
    let pk = k.sweep_rank(kind);
    let rho = noise.rho(k, rec);
    let ou = ou.map(|o| o.resolve(k, rec)).transpose()?;
    let none = (T::cst(0.0), T::cst(0.0));
    let (terms, kept) = {
        macro_rules! dispatch {
            ($($p:literal)*) => {
                match (pk, ou) {
                    $(($p, None) => sweep::<T, $p, false>(k, kind, w2, rho, none, d0, rec, want, keep),)*
                    $(($p, Some(o)) => sweep::<T, { $p + 1 }, true>(k, kind, w2, rho, o, d0, rec, want, keep),)*
                    (p, _) => Err(Error::Input(format!("unsupported generator rank {p}"))),
                }
            };
        }
        dispatch!(1 2 3 4 5 6 7 8 9)
    }?;
    let factors = kept.map(|(d, w)| Factors {
        p: pk + ou.is_some() as usize,
        d,
        w,
        kernel: k.values(),
        kind,
        inv_ell: ou.map(|o| o.1.val()),
    });
    Ok((terms, factors))
}

/// The carried exponentials e^(-rate_j a_i) are recomputed exactly every this many samples (in
/// between they are products of the transport factors, relative drift <= 32 eps).
const RESYNC: usize = 32;

/// Transport factors of all P states from sample i - 1 to i (f64, for the backward sweeps).
#[inline]
fn transport_at<const P: usize, const OU: bool>(t: &[f64], i: usize, k: &AnyKernel<f64>, kind: Kind, inv_ell: f64) -> [f64; P] {
    let dt = t[i] - t[i - 1];
    let mut phi = [1.0; P];
    transport_gap(k, kind, dt, &mut phi);
    if OU {
        phi[P - 1] = (inv_ell * -dt).exp();
    }
    phi
}

/// The sweep over P states: the kernel's sweep_rank and, if `OU`, the coloured-noise one
/// last, with `ou` = (rho_ou, 1 / ell) (ignored otherwise).
#[allow(clippy::too_many_arguments)]
fn sweep<T: Real, const P: usize, const OU: bool>(
    k: &AnyKernel<T>,
    kind: Kind,
    w2: f64,
    rho: T,
    ou: (T, T),
    d0: f64,
    rec: &Record,
    want: Want,
    keep: bool,
) -> Result<(Terms<T>, Option<(Vec<f64>, Vec<f64>)>)> {
    let (t, y) = (&rec.t, &rec.y);
    let n = t.len();
    let pk = k.sweep_rank(kind);
    let (rates, nc) = k.carried_rates();
    let (rho_ou, inv_ell) = ou;
    let want_alpha = want.alpha || want.loo;
    let mut s_mat = [[T::cst(0.0); P]; P];
    let mut f = [T::cst(0.0); P];
    // The same forward solve for the right-hand side 1 when the offset is estimated.
    let with_ones = rec.offset.is_some();
    let mut f1 = [T::cst(0.0); P];
    let mut z1_prev = T::cst(0.0);
    let (mut b, mut s1) = (T::cst(0.0), T::cst(0.0));
    let (mut b_c, mut s1_c) = (KahanSum::default(), KahanSum::default());
    let mut w_prev = [T::cst(0.0); P];
    let mut v = [T::cst(0.0); MAX_SWEEP];
    let (mut d_prev, mut z_prev) = (T::cst(0.0), T::cst(0.0));
    // d, z and w of every row, kept only for the backward sweeps.
    let stored = want_alpha || keep;
    let rows = if stored { n } else { 0 };
    let (mut dv, mut zv, mut wv) = (vec![0.0; rows], vec![0.0; rows], vec![0.0; rows * P]);
    // Values by compensated sums; tangents (d ln d = d'/d) by plain sums.
    let (mut quad, mut dlog) = (T::cst(0.0), T::cst(0.0));
    let (mut quad_c, mut logdet_c) = (KahanSum::default(), LogSum::default());
    let mut e_a = [T::cst(1.0); MAX_CARRIED];
    // The states S, f are flushed below 2^-1022 at every sample: the decaying ones underflow once
    // beta a is large, and a subnormal transported by a factor near 1 rounds back to itself, so it
    // would stay for the rest of the record (method.md 3.4). e_a is flushed where it is resynced
    // (in between it only passes through the subnormal range), the stored w for the backward sweeps.
    for i in 0..n {
        if i % RESYNC == 0 {
            carried(k, t[i] - d0, &mut e_a);
            for x in &mut e_a[..nc] {
                *x = x.flush();
            }
        }
        if i > 0 {
            let mut e = [T::cst(1.0); MAX_CARRIED];
            for j in 0..nc {
                e[j] = (rates[j] * -(t[i] - t[i - 1])).exp();
                if i % RESYNC != 0 {
                    e_a[j] *= e[j];
                }
            }
            let mut phi = [T::cst(1.0); P];
            k.transport(kind, &e, &mut phi);
            if OU {
                phi[P - 1] = (inv_ell * -(t[i] - t[i - 1])).exp();
            }
            for r in 0..P {
                let dw = d_prev * w_prev[r];
                for c in 0..=r {
                    let x = (phi[r] * phi[c] * (s_mat[r][c] + dw * w_prev[c])).flush();
                    s_mat[r][c] = x;
                    s_mat[c][r] = x;
                }
                f[r] = (phi[r] * (f[r] + w_prev[r] * z_prev)).flush();
                if with_ones {
                    f1[r] = (phi[r] * (f1[r] + w_prev[r] * z1_prev)).flush();
                }
            }
        }
        let mut diag = k.generators(kind, t[i] - d0, &e_a, &mut v[..pk]) * w2 + rho * rec.inv_weight(i);
        if OU {
            diag += rho_ou;
        }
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
        for r in 0..pk {
            w_prev[r] = (v[r] * w2 - s[r]) * inv_d;
        }
        if OU {
            w_prev[P - 1] = (rho_ou - s[P - 1]) * inv_d;
        }
        let z = uf * -1.0 + y[i];
        let zd = z * z * inv_d;
        quad += zd;
        quad_c.add(zd.val());
        if with_ones {
            let z1 = f1.iter().fold(T::cst(1.0), |acc, &x| acc - x);
            let (bd, sd) = (z * z1 * inv_d, z1 * z1 * inv_d);
            b += bd;
            s1 += sd;
            b_c.add(bd.val());
            s1_c.add(sd.val());
            z1_prev = z1;
        }
        if T::NT > 0 {
            dlog += d * inv_d.val();
        }
        logdet_c.add(d.val());
        if stored {
            dv[i] = d.val();
            zv[i] = z.val();
            for r in 0..P {
                wv[i * P + r] = w_prev[r].val().flush();
            }
        }
        d_prev = d;
        z_prev = z;
    }
    let (kv, inv_ell_v) = (k.values(), inv_ell.val());
    // The two backward sweeps are independent: in parallel (a core left idle by the caller's
    // parallel tasks, e.g. the third of three reweightings on two cores, takes one).
    let backward_alpha = || {
        // Backward sweep: alpha = L^-T D^-1 z with g_i = sum_{j>i} exp(-c (a_j - a_i)) alpha_j.
        let mut alpha = vec![0.0; n];
        let mut gsum = [0.0f64; P];
        alpha[n - 1] = zv[n - 1] / dv[n - 1];
        for i in (0..n - 1).rev() {
            let phi = transport_at::<P, OU>(t, i + 1, &kv, kind, inv_ell_v);
            let mut acc = 0.0;
            for r in 0..P {
                gsum[r] = phi[r] * (gsum[r] + alpha[i + 1]);
                acc += wv[i * P + r] * gsum[r];
            }
            alpha[i] = zv[i] / dv[i] - acc;
        }
        alpha
    };
    let (alpha, inv_diag) = rayon::join(
        || want_alpha.then(backward_alpha),
        || want.loo.then(|| inverse_diagonal::<P, OU>(t, &dv, &wv, &kv, kind, inv_ell_v)),
    );
    let loo = match (&alpha, &inv_diag) {
        (Some(alpha), Some(x)) => Some(x.iter().zip(alpha).map(|(x, a)| a / x).collect()),
        _ => None,
    };
    // The sweep's z_i / sqrt(d_i) are the standardised one-step-ahead prediction errors.
    let innovations = want.loo.then(|| zv.iter().zip(&dv).map(|(z, d)| z / d.sqrt()).collect());
    let tangents = |x: T| (0..T::NT).map(|i| x.tan(i)).collect::<Vec<_>>();
    let offset = rec.offset.as_ref().map(|pre| OffsetTerms {
        b: T::with_tangents(b_c.value(), &tangents(b)),
        s: T::with_tangents(s1_c.value(), &tangents(s1)),
        v: crate::noise::offset_prior(pre, rho, OU.then_some((rho_ou, inv_ell))),
    });
    let terms = Terms {
        quad: T::with_tangents(quad_c.value(), &tangents(quad)),
        logdet: T::with_tangents(logdet_c.value(), &tangents(dlog)),
        alpha,
        loo,
        inv_diag,
        innovations,
        offset,
    };
    Ok((terms, keep.then_some((dv, wv))))
}

/// diag(Sigma^-1) from the factors Sigma = L D L' of the sweep, L_ki = sum_r e_r(k, i) w_ir
/// (k > i, e_r(k, i) = exp(-c_r (a_k - a_i))), in O(n P^2).
///
/// With X = Sigma^-1, L' X = D^-1 L^-1 is diagonal on and above the diagonal, so
/// X_ii = 1/d_i - sum_{k>i} L_ki X_ki = 1/d_i + w_i' H_i w_i, where
/// H_i[r][s] = sum_{k,m>i} e_r(k, i) e_s(m, i) X_mk obeys the backward recursion
/// H_i = phi_r phi_s (X_{i+1,i+1} + G_r + G_s + H_{i+1}[r][s]), G = -H_{i+1} w_{i+1}
/// (phi the transport from i to i+1, <= 1, so nothing grows).
fn inverse_diagonal<const P: usize, const OU: bool>(
    t: &[f64],
    dv: &[f64],
    wv: &[f64],
    k: &AnyKernel<f64>,
    kind: Kind,
    inv_ell: f64,
) -> Vec<f64> {
    let n = t.len();
    let mut x = vec![0.0; n];
    let mut h = [[0.0f64; P]; P];
    x[n - 1] = 1.0 / dv[n - 1];
    for i in (0..n - 1).rev() {
        let wn = &wv[(i + 1) * P..(i + 2) * P];
        let mut g = [0.0f64; P];
        for r in 0..P {
            for c in 0..P {
                g[r] -= h[r][c] * wn[c];
            }
        }
        let phi = transport_at::<P, OU>(t, i + 1, k, kind, inv_ell);
        let xn = x[i + 1];
        for r in 0..P {
            for c in 0..=r {
                let v = phi[r] * phi[c] * (xn + g[r] + g[c] + h[r][c]);
                h[r][c] = v;
                h[c][r] = v;
            }
        }
        let w = &wv[i * P..(i + 1) * P];
        let mut quad = 0.0;
        for r in 0..P {
            for c in 0..P {
                quad += w[r] * h[r][c] * w[c];
            }
        }
        x[i] = 1.0 / dv[i] + quad;
    }
    x
}
