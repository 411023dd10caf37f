//! The OU term on the lag grid (docs/method.md section 10.4): at unit white variance the noise
//! covariance Sigma_n = I + kappa E, E_ij = exp(-|t_i - t_j| / ell), is that of an OU state of
//! variance kappa observed in unit white noise, so its Cholesky factor (Sigma_n = L L') is that
//! state's Kalman filter: (L^-1 x)_i = (x_i - phi_i m_(i-1)) / sqrt(s_i), with m the filtered
//! state and s_i the innovation variance, and log det Sigma_n = sum_i ln s_i. The gains do not
//! depend on the data: one O(n) pass gives them, then any vector is whitened in O(n).
//!
//! kappa = tau_ou / tau is a ratio to the white variance (not to the kernel scale, as the
//! sample paths' r_ou is): the lag grid whitens its statistics once per (kappa, ell), and the
//! white variance then scales both terms together.

use crate::error::{Error, Result};

/// The coloured-noise term as a ratio to the white noise: Sigma_n = tau (I + kappa E).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Whitening {
    /// tau_ou / tau (> 0).
    pub kappa: f64,
    /// Correlation time ell (> 0, units of t).
    pub ell: f64,
}

/// The filter's data-free coefficients, per sample: the prediction of x_i is phi_i m_(i-1), the
/// update m_i = prediction + gain_i (x_i - prediction), the whitened value (x_i - prediction) inv_sd_i.
#[derive(Clone, Debug)]
pub struct Gains {
    pub phi: Vec<f64>,
    pub gain: Vec<f64>,
    pub inv_sd: Vec<f64>,
    /// log det (I + kappa E).
    pub logdet: f64,
}

impl Whitening {
    /// The term, checked: kappa and ell positive and finite.
    pub fn new(kappa: f64, ell: f64) -> Result<Self> {
        if !(kappa.is_finite() && kappa > 0.0 && ell.is_finite() && ell > 0.0) {
            return Err(Error::Input(format!(
                "the coloured-noise term needs a variance ratio and a correlation time both positive and finite; got \
                 {kappa:e} and {ell:e}"
            )));
        }
        Ok(Self { kappa, ell })
    }

    /// The term of white variance `tau` and OU variance `tau_ou` (0: none, then None) with
    /// correlation time `ell`, as the bindings receive it.
    pub fn from_variances(tau: f64, tau_ou: f64, ell: f64) -> Result<Option<Self>> {
        if !(tau > 0.0 && tau.is_finite() && tau_ou >= 0.0) {
            return Err(Error::Input(format!(
                "the noise needs tau > 0 and tau_ou >= 0, finite; got tau = {tau:e}, tau_ou = {tau_ou:e}"
            )));
        }
        if tau_ou == 0.0 { Ok(None) } else { Self::new(tau_ou / tau, ell).map(Some) }
    }

    /// The filter's gains at the ascending times `t`.
    pub fn gains(self, t: &[f64]) -> Gains {
        let n = t.len();
        let (mut phi, mut gain, mut inv_sd) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
        let (mut post, mut logdet) = (0.0f64, 0.0f64);
        for i in 0..n {
            // The state's prior variance at t_i: kappa at the first sample, else decayed from the
            // last posterior (1 - phi^2 by expm1: no cancellation at short gaps).
            let (f, prior) = if i == 0 {
                (0.0, self.kappa)
            } else {
                let x = (t[i] - t[i - 1]) / self.ell;
                let f = (-x).exp();
                (f, f * f * post - self.kappa * (-2.0 * x).exp_m1())
            };
            let s = prior + 1.0;
            post = prior / s;
            phi.push(f);
            gain.push(prior / s);
            inv_sd.push(1.0 / s.sqrt());
            logdet += s.ln();
        }
        Gains { phi, gain, inv_sd, logdet }
    }

    /// L^-1 x at the ascending times `t`.
    pub fn whiten(self, t: &[f64], x: &[f64]) -> Vec<f64> {
        let g = self.gains(t);
        let mut m = [0.0];
        x.iter()
            .enumerate()
            .map(|(i, &xi)| {
                let mut v = [xi];
                g.step(i, &mut m, &mut v);
                v[0]
            })
            .collect()
    }
}

impl Gains {
    /// Whiten sample i of several columns at once: `x` holds sample i's values (overwritten by
    /// the whitened ones), `m` each column's filtered state (updated).
    #[inline]
    pub fn step(&self, i: usize, m: &mut [f64], x: &mut [f64]) {
        let (phi, gain, isd) = (self.phi[i], self.gain[i], self.inv_sd[i]);
        for (mr, xr) in m.iter_mut().zip(x.iter_mut()) {
            let pred = phi * *mr;
            let innov = *xr - pred;
            *mr = pred + gain * innov;
            *xr = innov * isd;
        }
    }
}
