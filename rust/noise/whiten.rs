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
    /// log det (W^-1 + kappa E).
    pub logdet: f64,
    /// Whether the filter carries a state (the OU term); without it each sample is only scaled
    /// by inv_sd, so rows can be whitened independently.
    pub memory: bool,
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

    /// The filter's gains at the ascending times `t` (unit white variance at every sample).
    pub fn gains(self, t: &[f64]) -> Gains {
        kalman(Some(self), t, |_| 1.0)
    }

    /// L^-1 x at the ascending times `t`.
    pub fn whiten(self, t: &[f64], x: &[f64]) -> Vec<f64> {
        self.gains(t).whiten(x)
    }
}

/// The noise the lag-grid statistics are whitened by, relative to the white variance tau:
/// Sigma_n = tau (W^-1 + kappa E), with W the Student-t weights of docs/method.md section 14
/// (None: I) and the OU term (None: none). Weights alone scale each sample by sqrt(w_i).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GridNoise {
    pub weights: Option<Vec<f64>>,
    pub ou: Option<Whitening>,
}

impl GridNoise {
    /// The noise of unit weights and the OU term `ou`.
    pub fn ou(ou: Option<Whitening>) -> Self {
        Self { weights: None, ou }
    }

    /// The filter's gains at the ascending times `t`, None when Sigma_n = tau I; the weights
    /// checked (one per sample, positive and finite).
    pub fn gains(&self, t: &[f64]) -> Result<Option<Gains>> {
        if let Some(w) = &self.weights {
            if w.len() != t.len() || !w.iter().all(|x| x.is_finite() && *x > 0.0) {
                return Err(Error::Input(format!(
                    "{} noise weights for {} samples: give one positive, finite weight per sample",
                    w.len(),
                    t.len()
                )));
            }
        }
        Ok(match (&self.weights, self.ou) {
            (None, None) => None,
            (None, Some(ou)) => Some(ou.gains(t)),
            (Some(w), ou) => Some(kalman(ou, t, |i| 1.0 / w[i])),
        })
    }
}

/// The Kalman filter of the OU state (variance kappa; none: a state of variance 0) observed in
/// white noise of variance `white(i)` at sample i.
fn kalman(ou: Option<Whitening>, t: &[f64], white: impl Fn(usize) -> f64) -> Gains {
    let n = t.len();
    let (kappa, ell) = ou.map_or((0.0, 1.0), |w| (w.kappa, w.ell));
    let (mut phi, mut gain, mut inv_sd) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
    let (mut post, mut logdet) = (0.0f64, 0.0f64);
    for i in 0..n {
        // The state's prior variance at t_i: kappa at the first sample, else decayed from the
        // last posterior (1 - phi^2 by expm1: no cancellation at short gaps).
        let (f, prior) = if i == 0 {
            (0.0, kappa)
        } else {
            let x = (t[i] - t[i - 1]) / ell;
            let f = (-x).exp();
            (f, f * f * post - kappa * (-2.0 * x).exp_m1())
        };
        let v = white(i);
        let s = prior + v;
        post = prior * v / s;
        phi.push(f);
        gain.push(prior / s);
        inv_sd.push(1.0 / s.sqrt());
        logdet += s.ln();
    }
    Gains { phi, gain, inv_sd, logdet, memory: ou.is_some() }
}

impl Gains {
    /// L^-1 x.
    pub fn whiten(&self, x: &[f64]) -> Vec<f64> {
        let mut m = [0.0];
        x.iter()
            .enumerate()
            .map(|(i, &xi)| {
                let mut v = [xi];
                self.step(i, &mut m, &mut v);
                v[0]
            })
            .collect()
    }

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
