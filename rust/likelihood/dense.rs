//! Dense likelihood (eq. 7) by faer Cholesky: the O(n^3) reference path.

use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Mat, Side};

use crate::error::{Error, Result};
use crate::kernels::AnyKernel;
use crate::noise::{Noise, OffsetTerms, Ou, Terms};
use crate::kernels::okernel::output_kernel_with;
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

/// Sigma1 = O1 + rho W^-1 + rho_ou E from O1 in `sigma`, at the record's times and weights W:
/// `ou` = (rho_ou, 1 / ell), E_ij = exp(-|t_i - t_j| / ell).
pub fn add_noise(sigma: &mut Mat<f64>, rec: &Record, rho: f64, ou: Option<(f64, f64)>) {
    let (n, t) = (rec.len(), &rec.t);
    for i in 0..n {
        sigma[(i, i)] += rho * rec.inv_weight(i);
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
/// residuals from the inverse if `want_loo`; the offset's terms when the record has one.
pub fn terms<T: Real>(k: &AnyKernel<T>, rec: &Record, noise: Noise<T>, ou: Option<Ou<T>>, want_loo: bool) -> Result<Terms<T>> {
    let n = rec.len();
    check_size(n, &rec.input)?;
    let (mut sigma, dos) = output_kernel_with(k, &rec.input, &rec.t);
    let rho = noise.rho(k, rec);
    let ou = ou.map(|o| o.resolve(k, rec)).transpose()?;
    add_noise(&mut sigma, rec, rho.val(), ou.map(|(r, ie)| (r.val(), ie.val())));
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
    let solve = |v: &dyn Fn(usize) -> f64| -> Vec<f64> { llt.solve(Mat::from_fn(n, 1, |i, _| v(i))).col(0).iter().copied().collect() };
    let alpha = solve(&|i| rec.y[i]);
    // Sigma1^-1 1 when the offset is estimated (docs/method.md section 12).
    let ones = rec.offset.as_ref().map(|_| solve(&|_| 1.0));
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let q = dot(&rec.y, &alpha);
    let offset_vals = ones.as_ref().map(|a1| (alpha.iter().sum::<f64>(), a1.iter().sum::<f64>()));
    let prior = rec.offset.as_ref().and_then(|pre| crate::noise::offset_prior(pre, rho, ou));
    let offset = |db: &[f64], ds: &[f64]| {
        offset_vals.map(|(b, s)| OffsetTerms { b: T::with_tangents(b, db), s: T::with_tangents(s, ds), v: prior })
    };
    if T::NT == 0 && !want_loo {
        let offset = offset(&[], &[]);
        return Ok(Terms { quad: T::cst(q), logdet: T::cst(logdet), alpha: Some(alpha), loo: None, inv_diag: None, innovations: None, offset });
    }
    let inv = llt.inverse();
    let loo = want_loo.then(|| (0..n).map(|i| alpha[i] / inv[(i, i)]).collect());
    let inv_diag = want_loo.then(|| (0..n).map(|i| inv[(i, i)]).collect());
    // Standardised innovations L^-1 y = L' alpha (Sigma = L L').
    let innovations = want_loo.then(|| (0..n).map(|i| (i..n).map(|j| l[(j, i)] * alpha[j]).sum()).collect());
    if T::NT == 0 {
        let offset = offset(&[], &[]);
        return Ok(Terms { quad: T::cst(q), logdet: T::cst(logdet), alpha: Some(alpha), loo, inv_diag, innovations, offset });
    }
    // d(x' Sigma1^-1 z) = -(Sigma1^-1 x)' dSigma1 (Sigma1^-1 z); d log det = tr(Sigma1^-1 dSigma1).
    // Each tangent t of Sigma1 is dO_t + drho_t I + d(OU entry)_t. One pass over each dO_t (and one
    // over the OU entries) gives every form: (alpha, alpha), with the offset (alpha, 1~) and
    // (1~, 1~) (1~ = Sigma1^-1 1), and the trace.
    let mut forms: Vec<(&[f64], &[f64])> = vec![(&alpha, &alpha)];
    if let Some(a1) = &ones {
        forms.extend([(&alpha[..], &a1[..]), (&a1[..], &a1[..])]);
    }
    // tr(Sigma1^-1 W^-1): the trace term of d rho.
    let tr_inv: f64 = (0..n).map(|i| inv[(i, i)] * rec.inv_weight(i)).sum();
    // tangents[t] = (the forms' x' dSigma1 z, then the trace)
    let mut tangents: Vec<Vec<f64>> = (0..T::NT)
        .map(|t| {
            let d = &dos[t];
            let mut acc = vec![0.0; forms.len() + 1];
            for j in 0..n {
                for i in 0..n {
                    let dij = d[(i, j)];
                    for (a, (x, z)) in acc.iter_mut().zip(&forms) {
                        *a += x[i] * dij * z[j];
                    }
                    acc[forms.len()] += inv[(i, j)] * dij;
                }
            }
            let drho = rho.tan(t);
            for (a, (x, z)) in acc.iter_mut().zip(&forms) {
                *a += drho * (0..n).map(|i| x[i] * z[i] * rec.inv_weight(i)).sum::<f64>();
            }
            acc[forms.len()] += drho * tr_inv;
            acc
        })
        .collect();
    if let Some((rho_ou, inv_ell)) = ou {
        for j in 0..n {
            for i in 0..n {
                let e = rho_ou * (inv_ell * -(rec.t[i] - rec.t[j]).abs()).exp();
                for (t, acc) in tangents.iter_mut().enumerate() {
                    let et = e.tan(t);
                    for (a, (x, z)) in acc.iter_mut().zip(&forms) {
                        *a += x[i] * et * z[j];
                    }
                    acc[forms.len()] += inv[(i, j)] * et;
                }
            }
        }
    }
    let column = |k: usize, sign: f64| tangents.iter().map(|acc| sign * acc[k]).collect::<Vec<f64>>();
    let (dq, dl) = (column(0, -1.0), column(forms.len(), 1.0));
    let offset = if ones.is_some() { offset(&column(1, -1.0), &column(2, -1.0)) } else { None };
    Ok(Terms { quad: T::with_tangents(q, &dq), logdet: T::with_tangents(logdet, &dl), alpha: Some(alpha), loo, inv_diag, innovations, offset })
}
