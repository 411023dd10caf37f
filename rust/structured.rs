//! The O(n p^2) transported sweep for the likelihood (method.md section 3).
//!
//! For a single step or impulse the output kernel is semiseparable: for
//! a_i >= a_j, O1_ij = sum_r v_{j,r} exp(-beta kappa_r (a_i - a_j)) with
//! integer rate multipliers kappa_r (0 and m_h for a step, m_h for an
//! impulse) and bounded right generators v_j. The LDL' factorisation of
//! O1 + rho I then runs as a Kalman-like recursion whose state is transported
//! by exp(-beta kappa_r Delta) <= 1 between consecutive samples, never split
//! into growing and decaying exponentials.

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::input::{Excitation, Kind};
use crate::kernel::StableSpline;
use crate::likelihood::{Noise, Terms};
use crate::record::Record;
use crate::scalar::{KahanSum, Real};

/// A pivot below this fraction of its diagonal means numerically not positive definite.
const PIVOT_TOL: f64 = 1e-14;

/// Samples per parallel chunk when building generators.
const CHUNK: usize = 4096;

/// The structured path needs a single step or a single impulse.
pub fn supports(input: &Excitation) -> Result<()> {
    if input.len() == 1 {
        Ok(())
    } else {
        Err(Error::Input(format!(
            "method=\"structured\" supports a single step or impulse; this input has {} switches: use method=\"dense\" \
             (or \"auto\")",
            input.len()
        )))
    }
}

/// Semiseparable generators of O1 for sorted lags (see the module docs).
pub struct Generators<T: Real> {
    /// Rate multipliers kappa_r (rates are beta * kappa_r).
    pub kappa: Vec<u32>,
    /// Right generators, n x p row-major.
    pub v: Vec<T>,
    /// Diagonal of O1.
    pub diag: Vec<T>,
}

impl<T: Real> Generators<T> {
    pub fn new(k: &StableSpline<T>, input: &Excitation, t: &[f64]) -> Result<Self> {
        let (d, w) = input.single().ok_or_else(|| supports(input).unwrap_err())?;
        let w2 = w * w;
        let q = k.q;
        let (kappa, p): (Vec<u32>, usize) = match input.kind {
            Kind::Step => (std::iter::once(0).chain((0..q).map(|h| (2 * q - h - 1) as u32)).collect(), q + 1),
            Kind::Impulse => ((0..q).map(|h| (2 * q - h - 1) as u32).collect(), q),
        };
        let n = t.len();
        let mut v = vec![T::cst(0.0); n * p];
        let mut diag = vec![T::cst(0.0); n];
        let fill = |(vc, (dc, tc)): (&mut [T], (&mut [T], &[f64]))| {
            for (i, &ti) in tc.iter().enumerate() {
                let a = ti - d;
                let row = &mut vc[i * p..(i + 1) * p];
                match input.kind {
                    Kind::Step => {
                        row[0] = k.f_gen(a) * w2;
                        for h in 0..q {
                            row[h + 1] = k.g_gen(h, a) * w2;
                        }
                        dc[i] = k.k2_diag(a) * w2;
                    }
                    Kind::Impulse => {
                        let eb = (k.big_b() * -a).exp() * w2;
                        let mut s = T::cst(0.0);
                        for h in 0..q {
                            row[h] = eb * k.gam[h];
                            s += row[h];
                        }
                        dc[i] = s;
                    }
                }
            }
        };
        v.par_chunks_mut(CHUNK * p).zip(diag.par_chunks_mut(CHUNK).zip(t.par_chunks(CHUNK))).for_each(fill);
        Ok(Self { kappa, v, diag })
    }

    pub fn p(&self) -> usize {
        self.kappa.len()
    }
}

/// Q, log det and (values of) alpha1 = (O1 + rho I)^-1 y by the transported sweep.
pub fn terms<T: Real>(k: &StableSpline<T>, rec: &Record, noise: Noise<T>) -> Result<Terms<T>> {
    supports(&rec.input)?;
    let gens = Generators::new(k, &rec.input, &rec.t)?;
    let n = rec.len();
    let mut mean = T::cst(0.0);
    for &d in &gens.diag {
        mean += d;
    }
    let rho = noise.rho(mean / n as f64);
    let d0 = rec.input.start();
    let a: Vec<f64> = rec.t.iter().map(|t| t - d0).collect();
    macro_rules! dispatch {
        ($($p:literal)*) => {
            match gens.p() {
                $($p => sweep::<T, $p>(k.beta, &gens, rho, &a, &rec.y),)*
                p => Err(Error::Input(format!("unsupported generator rank {p}"))),
            }
        };
    }
    dispatch!(1 2 3 4 5 6 7 8 9)
}

/// Transport factors exp(-beta kappa_r delta) as powers of one exponential.
#[inline]
fn transport<T: Real, const P: usize>(beta: T, kappa: &[u32], delta: f64) -> [T; P] {
    let e = (beta * -delta).exp();
    let mut out = [T::cst(1.0); P];
    let max = kappa.iter().copied().max().unwrap_or(0) as usize;
    let mut pows = [T::cst(1.0); 18];
    for j in 1..=max {
        pows[j] = pows[j - 1] * e;
    }
    for r in 0..P {
        out[r] = pows[kappa[r] as usize];
    }
    out
}

fn sweep<T: Real, const P: usize>(
    beta: T,
    g: &Generators<T>,
    rho: T,
    a: &[f64],
    y: &[f64],
) -> Result<Terms<T>> {
    let n = a.len();
    let mut s_mat = [[T::cst(0.0); P]; P];
    let mut f = [T::cst(0.0); P];
    let mut w_prev = [T::cst(0.0); P];
    let (mut d_prev, mut z_prev) = (T::cst(0.0), T::cst(0.0));
    // Values of d, w, z kept for the backward solve of alpha.
    let mut dv = vec![0.0; n];
    let mut zv = vec![0.0; n];
    let mut wv = vec![0.0; n * P];
    let (mut quad, mut logdet) = (T::cst(0.0), T::cst(0.0));
    let (mut quad_c, mut logdet_c) = (KahanSum::default(), KahanSum::default());
    for i in 0..n {
        if i > 0 {
            let phi = transport::<T, P>(beta, &g.kappa, a[i] - a[i - 1]);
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
        let mut s = [T::cst(0.0); P];
        let mut us = T::cst(0.0);
        let mut uf = T::cst(0.0);
        for r in 0..P {
            for c in 0..P {
                s[r] += s_mat[r][c];
            }
            us += s[r];
            uf += f[r];
        }
        let diag = g.diag[i] + rho;
        let d = diag - us;
        if !(d.val() > PIVOT_TOL * diag.val()) {
            return Err(Error::NotPositiveDefinite { pivot: i, value: d.val() });
        }
        let v = &g.v[i * P..(i + 1) * P];
        for r in 0..P {
            w_prev[r] = (v[r] - s[r]) / d;
            wv[i * P + r] = w_prev[r].val();
        }
        let z = uf * -1.0 + y[i];
        let zd = z * z / d;
        let ld = d.ln();
        quad += zd;
        logdet += ld;
        quad_c.add(zd.val());
        logdet_c.add(ld.val());
        dv[i] = d.val();
        zv[i] = z.val();
        d_prev = d;
        z_prev = z;
    }
    // Backward sweep: alpha = L^-T D^-1 z with g_i = sum_{j>i} exp(-c (a_j - a_i)) alpha_j.
    let beta_v = beta.val();
    let mut alpha = vec![0.0; n];
    let mut gsum = [0.0f64; P];
    alpha[n - 1] = zv[n - 1] / dv[n - 1];
    for i in (0..n - 1).rev() {
        let phi = transport::<f64, P>(beta_v, &g.kappa, a[i + 1] - a[i]);
        let mut acc = 0.0;
        for r in 0..P {
            gsum[r] = phi[r] * (gsum[r] + alpha[i + 1]);
            acc += wv[i * P + r] * gsum[r];
        }
        alpha[i] = zv[i] / dv[i] - acc;
    }
    let quad = T::with_tangents(quad_c.value(), &(0..T::NT).map(|i| quad.tan(i)).collect::<Vec<_>>());
    let logdet = T::with_tangents(logdet_c.value(), &(0..T::NT).map(|i| logdet.tan(i)).collect::<Vec<_>>());
    Ok(Terms { quad, logdet, alpha })
}
