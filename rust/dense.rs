//! Dense likelihood (eq. 7) by faer Cholesky: the O(n^3) reference path.

use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Mat, Side};

use crate::error::{Error, Result};
use crate::kernel::StableSpline;
use crate::noise::{Noise, Ou, Terms};
use crate::okernel::output_kernel_with;
use crate::record::Record;
use crate::scalar::Real;

/// Largest n the dense path accepts (an n x n matrix of 8-byte floats: 8 n^2 bytes).
pub const DENSE_MAX_SAMPLES: usize = 20_000;

pub fn check_size(n: usize, input: &crate::input::Excitation) -> Result<()> {
    if n > DENSE_MAX_SAMPLES {
        let advice = if input.len() == 1 {
            "use method \"structured\" or \"auto\"".to_string()
        } else if input.kind == crate::input::Kind::Step {
            format!(
                "this input has {} switches: use method \"grid\" (step and piecewise-constant inputs, cost independent of n)",
                input.len()
            )
        } else {
            format!(
                "this input has {} switches and the structured O(n) path supports a single step or impulse only: \
                 decimate the record or split it at the switches",
                input.len()
            )
        };
        return Err(Error::TooLarge(format!(
            "{n} samples is too many for the dense path (limit {DENSE_MAX_SAMPLES}, O(n^2) memory, O(n^3) time); {advice}"
        )));
    }
    Ok(())
}

/// Sigma1 = O1 + rho I + rho_ou E from O1 in `sigma`: `ou` = (rho_ou, 1 / ell), E_ij = exp(-|t_i - t_j| / ell).
pub fn add_noise(sigma: &mut Mat<f64>, t: &[f64], rho: f64, ou: Option<(f64, f64)>) {
    let n = t.len();
    for i in 0..n {
        sigma[(i, i)] += rho;
    }
    if let Some((rho_ou, inv_ell)) = ou {
        for j in 0..n {
            for i in 0..n {
                sigma[(i, j)] += rho_ou * (inv_ell * -(t[i] - t[j]).abs()).exp();
            }
        }
    }
}

/// Q = y' (O1 + rho I + rho_ou E)^-1 y and its log det, with tangents; the leave-one-out
/// residuals from the inverse if `want_loo`.
pub fn terms<T: Real>(k: &StableSpline<T>, rec: &Record, noise: Noise<T>, ou: Option<Ou<T>>, want_loo: bool) -> Result<Terms<T>> {
    let n = rec.len();
    check_size(n, &rec.input)?;
    let (mut sigma, dos) = output_kernel_with(k, &rec.input, &rec.t);
    let rho = noise.rho(k, rec);
    let ou = ou.map(|o| o.resolve(k, rec)).transpose()?;
    add_noise(&mut sigma, &rec.t, rho.val(), ou.map(|(r, ie)| (r.val(), ie.val())));
    // The OU entry rho_ou exp(-|t_i - t_j| / ell) with its tangents.
    let ou_entry = |(rho_ou, inv_ell): (T, T), i: usize, j: usize| rho_ou * (inv_ell * -(rec.t[i] - rec.t[j]).abs()).exp();
    let llt = sigma.llt(Side::Lower).map_err(|_| Error::NotPositiveDefinite { pivot: 0, value: f64::NAN })?;
    let l = llt.L();
    let mut logdet = 0.0;
    for i in 0..n {
        let d = l[(i, i)];
        if !(d > 0.0) || !d.is_finite() {
            return Err(Error::NotPositiveDefinite { pivot: i, value: d * d });
        }
        logdet += 2.0 * d.ln();
    }
    let y = Mat::from_fn(n, 1, |i, _| rec.y[i]);
    let alpha = llt.solve(&y);
    let q: f64 = (0..n).map(|i| rec.y[i] * alpha[(i, 0)]).sum();
    let alpha_vec = || alpha.col(0).iter().copied().collect::<Vec<f64>>();
    if T::NT == 0 && !want_loo {
        return Ok(Terms { quad: T::cst(q), logdet: T::cst(logdet), alpha: Some(alpha_vec()), loo: None, innovations: None });
    }
    let inv = llt.inverse();
    let loo = want_loo.then(|| (0..n).map(|i| alpha[(i, 0)] / inv[(i, i)]).collect());
    // Standardised innovations L^-1 y = L' alpha (Sigma = L L').
    let innovations = want_loo.then(|| (0..n).map(|i| (i..n).map(|j| l[(j, i)] * alpha[(j, 0)]).sum()).collect());
    if T::NT == 0 {
        return Ok(Terms { quad: T::cst(q), logdet: T::cst(logdet), alpha: Some(alpha_vec()), loo, innovations });
    }
    let tr_inv: f64 = (0..n).map(|i| inv[(i, i)]).sum();
    let aa: f64 = (0..n).map(|i| alpha[(i, 0)] * alpha[(i, 0)]).sum();
    let mut dq = vec![0.0; T::NT];
    let mut dl = vec![0.0; T::NT];
    for t in 0..T::NT {
        let (mut quad, mut tr) = (0.0, 0.0);
        let d = &dos[t];
        for j in 0..n {
            let aj = alpha[(j, 0)];
            for i in 0..n {
                let dij = d[(i, j)];
                quad += alpha[(i, 0)] * dij * aj;
                tr += inv[(i, j)] * dij;
            }
        }
        let drho = rho.tan(t);
        dq[t] = -(quad + drho * aa);
        dl[t] = tr + drho * tr_inv;
    }
    if let Some(o) = ou {
        // d Sigma = d(OU entry): one pass, all tangents at once.
        for j in 0..n {
            let aj = alpha[(j, 0)];
            for i in 0..n {
                let e = ou_entry(o, i, j);
                for t in 0..T::NT {
                    dq[t] -= alpha[(i, 0)] * e.tan(t) * aj;
                    dl[t] += inv[(i, j)] * e.tan(t);
                }
            }
        }
    }
    Ok(Terms {
        quad: T::with_tangents(q, &dq),
        logdet: T::with_tangents(logdet, &dl),
        alpha: Some(alpha_vec()),
        loo,
        innovations,
    })
}
