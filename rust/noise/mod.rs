//! The noise model and what the likelihood paths return (docs/method.md sections 3 and 9):
//! the white-noise ratio rho (or its scale-free r), the coloured OU term, the kernel scale,
//! and the terms of eq. 7. Below the paths (dense, structured, grid) that use them.

pub mod correlation;
pub mod student;
pub mod whiten;

use crate::error::{Error, Result};
use crate::kernels::AnyKernel;
use crate::record::Record;
use crate::scalar::Real;

/// How the noise-to-scale ratio rho is given.
#[derive(Clone, Copy, Debug)]
pub enum Noise<T: Real> {
    /// rho itself.
    Rho(T),
    /// rho = r * scale(O1) (see [`kernel_scale`]): scale-free, used by the optimiser so
    /// that the search box in r does not depend on the units of t and u.
    Relative(T),
}

impl<T: Real> Noise<T> {
    /// rho for this record and kernel.
    #[inline]
    pub fn rho(self, k: &AnyKernel<T>, rec: &Record) -> T {
        match self {
            Noise::Rho(rho) => rho,
            Noise::Relative(r) => r * kernel_scale(k, rec),
        }
    }
}

/// The coloured-noise (Ornstein-Uhlenbeck) term rho_ou exp(-|t_i - t_j| / ell) of Sigma at lam = 1.
#[derive(Clone, Copy, Debug)]
pub struct Ou<T: Real> {
    /// rho_ou, given like rho: itself or as r_ou = rho_ou / scale(O1). The optimiser uses the
    /// ratio to the kernel scale, not to rho: when the noise is all coloured, rho falls to its
    /// bound and a ratio to it would drag rho_ou along.
    pub var: Noise<T>,
    /// Correlation time ell, in the units of t.
    pub ell: T,
}

impl<T: Real> Ou<T> {
    /// (rho_ou, 1 / ell), checked: rho_ou >= 0 and ell > 0, both finite.
    pub fn resolve(self, k: &AnyKernel<T>, rec: &Record) -> Result<(T, T)> {
        let rho = self.var.rho(k, rec);
        let ell = self.ell.val();
        if !(rho.val().is_finite() && rho.val() >= 0.0 && ell.is_finite() && ell > 0.0) {
            return Err(Error::Input(format!(
                "the coloured-noise term needs a variance >= 0 and a correlation time > 0, both finite; got {:e} and {ell:e}",
                rho.val()
            )));
        }
        Ok((rho, T::cst(1.0) / self.ell))
    }
}

/// Samples in the subsample that defines the kernel scale.
const SCALE_SAMPLES: usize = 64;

/// The scale of O1: the mean of its diagonal over (at most) 64 evenly spaced
/// samples. O(1) per evaluation, so the structured path needs no extra pass over
/// the data, and identical on both paths.
pub fn kernel_scale<T: Real>(k: &AnyKernel<T>, rec: &Record) -> T {
    let n = rec.len();
    let m = n.min(SCALE_SAMPLES);
    let mut s = T::cst(0.0);
    for j in 0..m {
        let i = if m == 1 { 0 } else { j * (n - 1) / (m - 1) };
        let t = rec.t[i];
        s += crate::kernels::okernel::cross(k, &rec.input, t, &rec.input, t);
    }
    s / m as f64
}

/// The two data-dependent terms of eq. 7 at lam = 1, and alpha1 = (O1 + rho I)^-1 y
/// (always from the dense path; from the structured one when asked for), and the
/// leave-one-out residuals when asked for.
#[derive(Clone, Debug)]
pub struct Terms<T: Real> {
    pub quad: T,
    pub logdet: T,
    pub alpha: Option<Vec<f64>>,
    /// e_i = alpha1_i / [(O1 + rho I)^-1]_ii: y_i minus its GP prediction from the other samples.
    pub loo: Option<Vec<f64>>,
    /// With `loo`: the diagonal of Sigma1^-1.
    pub inv_diag: Option<Vec<f64>>,
    /// With `loo`: L^-1 y for Sigma1 = L L' in time order, the one-step-ahead prediction errors
    /// over their standard deviations (at lam = 1): i.i.d. N(0, 1 / lam) under the model.
    pub innovations: Option<Vec<f64>>,
    /// With an offset to estimate (`Record::offset`): what the likelihood needs of it.
    pub offset: Option<OffsetTerms<T>>,
}

/// The constant output offset c of baseline "auto" (docs/method.md section 12): y = c 1 + O g + e,
/// c ~ N(0, lam v) from the mean of the samples at rest (subtracted from y beforehand), or flat
/// when there are none. Integrating c out needs two more numbers from each path.
#[derive(Clone, Copy, Debug)]
pub struct OffsetTerms<T: Real> {
    /// b = 1' Sigma1^-1 y.
    pub b: T,
    /// s = 1' Sigma1^-1 1.
    pub s: T,
    /// v: the prior variance of c at lam = 1, None for a flat prior (no sample at rest).
    pub v: Option<T>,
}

impl<T: Real> OffsetTerms<T> {
    /// The offset's posterior mean and variance at lam = 1: (v b / (1 + v s), v / (1 + v s)), or
    /// (b / s, 1 / s) for a flat prior.
    pub fn posterior(&self) -> (f64, f64) {
        let (b, s) = (self.b.val(), self.s.val());
        match self.v {
            Some(v) => {
                let v = v.val();
                (v * b / (1.0 + v * s), v / (1.0 + v * s))
            }
            None => (b / s, 1.0 / s),
        }
    }
}

impl<T: Real> Terms<T> {
    /// Q, log det and the number of samples with the offset integrated out (identity without
    /// one): Sigma1 + v 1 1' for a prior, Q - v b^2 / (1 + v s) and log det + ln(1 + v s); for a
    /// flat prior the restricted likelihood, Q - b^2 / s, log det + ln s, over n - 1 samples.
    pub fn marginal(&self, n: usize) -> (T, T, usize) {
        match self.offset {
            None => (self.quad, self.logdet, n),
            Some(OffsetTerms { b, s, v: Some(v) }) => {
                let vs = v * s + 1.0;
                (self.quad - v * b * b / vs, self.logdet + vs.ln(), n)
            }
            Some(OffsetTerms { b, s, v: None }) => (self.quad - b * b / s, self.logdet + s.ln(), n - 1),
        }
    }
}

/// The prior variance, at lam = 1, of the mean of the samples at rest at sorted times `pre`
/// under the noise model (rho, and the OU term (rho_ou, 1 / ell) if any); None when there are
/// none. With the OU term the samples at rest are correlated with each other (counted here) and
/// with the first samples after the start (not counted: docs/method.md section 12).
pub fn offset_prior<T: Real>(pre: &[f64], rho: T, ou: Option<(T, T)>) -> Option<T> {
    let n0 = pre.len();
    if n0 == 0 {
        return None;
    }
    let mut var = rho / n0 as f64;
    if let Some((rho_ou, inv_ell)) = ou {
        // sum_ij exp(-|t_i - t_j| / ell) by its recursion over the sorted times: O(n0)
        let (mut acc, mut total) = (T::cst(0.0), T::cst(n0 as f64));
        for w in pre.windows(2) {
            acc = (inv_ell * -(w[1] - w[0])).exp() * (acc + 1.0);
            total += acc * 2.0;
        }
        var += rho_ou * total / (n0 * n0) as f64;
    }
    Some(var)
}

/// A model's residuals on its record (docs/method.md section 9).
#[derive(Clone, Debug)]
pub struct Residuals {
    /// Leave-one-out residuals e_i = [Sigma^-1 y]_i / [Sigma^-1]_ii (units of y).
    pub loo: Vec<f64>,
    /// Standardised innovations L^-1 y at lam = 1 (divide by sqrt(lam) for unit variance).
    pub innovations: Vec<f64>,
}

/// What `likelihood::terms_with` computes beyond Q and log det.
#[derive(Clone, Copy, Debug, Default)]
pub struct Want {
    pub alpha: bool,
    pub loo: bool,
}
