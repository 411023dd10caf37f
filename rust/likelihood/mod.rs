//! The marginal likelihood (eq. 7) with lam profiled out (method.md section 3),
//! on either path.
//!
//! Sigma = lam (O1 + rho I), rho = tau / lam, O1 = O at lam = 1. With
//! Q = y' (O1 + rho I)^-1 y:  l = Q / lam + n ln lam + log det (O1 + rho I),
//! minimised over lam by lam_hat = Q / n, giving
//! l_p(beta, rho) = n + n ln(Q / n) + log det (O1 + rho I).
//!
//! Coloured noise (issue 13): Sigma = lam (O1 + rho I + rho_ou E), E_ij = exp(-|t_i - t_j| / ell),
//! an Ornstein-Uhlenbeck term profiled in the same way (rho_ou = tau_ou / lam); everywhere
//! below, "O1 + rho I" then reads "O1 + rho I + rho_ou E".

pub mod dense;
pub mod grid;
pub mod structured;

use crate::error::{Error, Result};
use crate::kernels::AnyKernel;
use crate::record::Record;
use crate::scalar::Real;
pub use crate::noise::{kernel_scale, offset_prior, Noise, OffsetTerms, Ou, Residuals, Terms, Want};

/// Which linear algebra evaluates the likelihood.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// faer Cholesky of the n x n matrix: O(n^3) time, O(n^2) memory.
    Dense,
    /// The transported semiseparable sweep: O(n p^2) time, O(n p) memory.
    Structured,
    /// The step response on a lag grid (rust/likelihood/grid.rs): one O(n p^2) pass over the data, then
    /// O(p^3) per evaluation (p knots), for step and piecewise-constant inputs.
    Grid,
}

/// Below this many samples `auto` uses the dense reference path. Measured
/// (benches/bench_ratio.py, one evaluation, q = 2): structured is faster at every n
/// tried, 55x at n = 100, 860x at 1000, 38000x at 8000; below 64 samples both take
/// microseconds, so the exact dense path costs nothing there.
pub const AUTO_DENSE_BELOW: usize = 64;

/// From this many samples `auto` uses the lag grid for step trains (below it, dense).
/// Measured (tests/grid.rs auto_threshold_timing, identify with orders 1-3, G0, random
/// samples over 10 s): for the 4-level staircase dense takes 0.05 / 0.09 / 0.24 / 1.0 / 3.6 s
/// at n = 50 / 100 / 200 / 400 / 800 and the grid 0.16 / 0.25 / 0.24 / 0.29 / 0.27 s; with 40
/// switches the grid wins from n = 50 (0.14 s against 1.3 s). Likelihood within 0.21 nats of
/// the dense optimum and FIT within 0.02 points at every n.
pub const AUTO_GRID_FROM: usize = 200;

/// From this many switches `auto` prefers the grid whatever its size (see [`AUTO_GRID_FROM`]).
pub const AUTO_GRID_SWITCHES: usize = 10;

impl Method {
    /// Parse "dense" | "structured" | "grid" | "auto" (auto resolved for `n` samples and this
    /// input: structured for a single step or impulse, grid for step trains from
    /// [`AUTO_GRID_FROM`] samples on, dense otherwise).
    pub fn parse(s: &str, n: usize, rec: &Record) -> Result<Self> {
        if s == "auto" {
            return Ok(if n >= AUTO_DENSE_BELOW && structured::supports(&rec.input).is_ok() {
                Method::Structured
            } else if n >= AUTO_GRID_FROM && grid_pays(n, rec) {
                Method::Grid
            } else {
                Method::Dense
            });
        }
        let m = Self::named(s).map_err(|_| {
            Error::Input(format!("method must be \"dense\", \"structured\", \"grid\" or \"auto\", got {s:?}"))
        })?;
        match m {
            Method::Dense => {}
            Method::Structured => structured::supports(&rec.input).map(|_| ())?,
            Method::Grid => grid::supports(&rec.input)?,
        }
        Ok(m)
    }

    /// A path by its name, "dense" | "structured" | "grid" ("auto" needs the record: [`Method::parse`]).
    pub fn named(s: &str) -> Result<Self> {
        match s {
            "dense" => Ok(Method::Dense),
            "structured" => Ok(Method::Structured),
            "grid" => Ok(Method::Grid),
            other => Err(Error::Input(format!("method must be \"dense\", \"structured\" or \"grid\", got {other:?}"))),
        }
    }

    /// The name [`Method::named`] reads.
    pub fn name(self) -> &'static str {
        match self {
            Method::Dense => "dense",
            Method::Structured => "structured",
            Method::Grid => "grid",
        }
    }
}

/// Whether the lag grid beats the dense path for this record (with n >= AUTO_GRID_FROM): a step
/// input whose default grid has at most n / 2 knots (an evaluation costs ~5 p^3 against
/// ~(4/3) n^3 + the O build), or with AUTO_GRID_SWITCHES switches or more (the dense O build
/// grows with them). Measured on DaISy (n = 500, 5 switches, exact lattice p = 500): dense
/// 5 s, grid 75 s; see AUTO_GRID_FROM for the others.
fn grid_pays(n: usize, rec: &Record) -> bool {
    grid::supports(&rec.input).is_ok()
        && (rec.input.len() >= AUTO_GRID_SWITCHES
            || grid::GridSpec::default().build(rec).is_ok_and(|g| 2 * g.p() <= n))
}


/// Q, log det and (if `want_alpha`) alpha1 by the chosen method, white noise. For [`Method::Grid`]
/// this builds the grid statistics of the record on the default grid (one O(n p^2) pass) and
/// alpha is None; repeated evaluations should build [`grid::Stats`] once and call [`grid_terms`].
pub fn terms<T: Real>(
    method: Method,
    k: &AnyKernel<T>,
    rec: &Record,
    noise: Noise<T>,
    want_alpha: bool,
) -> Result<Terms<T>> {
    terms_with(method, k, rec, noise, None, Want { alpha: want_alpha, loo: false })
}

/// Q, log det and what `want` asks for, with the coloured-noise term `ou` if given.
pub fn terms_with<T: Real>(
    method: Method,
    k: &AnyKernel<T>,
    rec: &Record,
    noise: Noise<T>,
    ou: Option<Ou<T>>,
    want: Want,
) -> Result<Terms<T>> {
    let out = match method {
        Method::Dense => dense::terms(k, rec, noise, ou, want.loo),
        Method::Structured => structured::terms(k, rec, noise, ou, want),
        Method::Grid => {
            if ou.is_some() || want.alpha || want.loo {
                return Err(Error::Input(
                    "the lag-grid path (method grid) has white noise only and no per-sample alpha or leave-one-out \
                     residuals; use method dense or structured for them"
                        .into(),
                ));
            }
            let st = grid::Stats::new(rec, &grid::GridSpec::default().build(rec)?)?;
            grid::terms(k, &st, noise, false).map(|(t, _)| t)
        }
    }?;
    checked(out)
}

/// Q, log det and (if `want_w`) w = A'(A K2 A' + rho I)^-1 y on the grid statistics.
pub fn grid_terms<T: Real>(
    k: &AnyKernel<T>,
    st: &grid::Stats,
    noise: Noise<T>,
    want_w: bool,
) -> Result<(Terms<T>, Option<Vec<f64>>)> {
    let (t, w) = grid::terms(k, st, noise, want_w)?;
    Ok((checked(t)?, w))
}

/// Terms that can enter the profiled cost (Q > 0, both finite, with the offset integrated out
/// when there is one), or a numerical error.
pub(crate) fn checked<T: Real>(out: Terms<T>) -> Result<Terms<T>> {
    let (quad, logdet, _) = out.marginal(2);
    if !(quad.val() > 0.0 && quad.val().is_finite() && logdet.val().is_finite()) {
        return Err(Error::Numerical(format!(
            "likelihood terms not finite (Q = {:e}, log det = {:e}); the data or hyperparameters are degenerate",
            quad.val(),
            logdet.val()
        )));
    }
    Ok(out)
}

/// Leave-one-out residuals e_i = [Sigma^-1 y]_i / [Sigma^-1]_ii (lam cancels): exact from the
/// inverse on the dense path, O(n p^2) from the diagonal of the semiseparable inverse on the
/// structured one. In the record's (sorted) order.
pub fn loo_residuals(
    method: Method,
    k: &AnyKernel<f64>,
    rec: &Record,
    noise: Noise<f64>,
    ou: Option<Ou<f64>>,
) -> Result<Vec<f64>> {
    Ok(residuals(method, k, rec, noise, ou)?.loo)
}

/// The leave-one-out residuals and the standardised innovations (see [`Residuals`]), both
/// O(n p^2) on the structured path; the whiteness test uses the innovations, which are
/// independent under the model whatever its noise term, while the leave-one-out residuals are
/// correlated (their covariance is Sigma^-1 scaled by its diagonal).
pub fn residuals(method: Method, k: &AnyKernel<f64>, rec: &Record, noise: Noise<f64>, ou: Option<Ou<f64>>) -> Result<Residuals> {
    let t = terms_with(method, k, rec, noise, ou, Want { alpha: true, loo: true })?;
    let (Some(loo), Some(innovations)) = (t.loo, t.innovations) else {
        return Err(Error::Numerical("the residuals were not computed".into()));
    };
    for (what, v) in [("leave-one-out residual", &loo), ("innovation", &innovations)] {
        if let Some(i) = v.iter().position(|e| !e.is_finite()) {
            return Err(Error::Numerical(format!("{what} {i} is not finite: Sigma is numerically singular")));
        }
    }
    Ok(Residuals { loo, innovations })
}

/// Profiled cost l_p = n + n ln(Q/n) + log det (O1 + rho I), with the offset integrated out
/// when the record has one ([`Terms::marginal`]).
pub fn profiled<T: Real>(n: usize, t: &Terms<T>) -> T {
    let (quad, logdet, n) = t.marginal(n);
    let nf = n as f64;
    (quad / nf).ln() * nf + logdet + nf
}

/// Eq. 7 at given lam (tau = rho lam): Q / lam + n ln lam + log det (O1 + rho I).
pub fn neg_log_likelihood(method: Method, k: &AnyKernel<f64>, lam: f64, tau: f64, rec: &Record) -> Result<f64> {
    for (name, v) in [("lam", lam), ("tau", tau)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::Input(format!("{name} must be positive and finite, got {v}")));
        }
    }
    let t = terms(method, k, rec, Noise::Rho(tau / lam), false)?;
    Ok(t.quad / lam + rec.len() as f64 * lam.ln() + t.logdet)
}
