//! Responses of the identified model (method.md section 4): fitted output for
//! any input, impulse response, exact frequency response (eq. 19 evaluated
//! per sample, so the removable poles at s = -beta h never appear).

use num_complex::Complex64 as C64;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::input::{Excitation, Kind};
use crate::kernel::StableSpline;
use crate::okernel::cross;
use crate::record::check_finite;

/// The identified model as the responses need it: kernel, lam, the data times
/// and input, and c (eq. 5).
pub struct Model<'a> {
    pub kernel: StableSpline<f64>,
    pub lam: f64,
    pub t: &'a [f64],
    pub input: &'a Excitation,
    pub c: &'a [f64],
}

impl<'a> Model<'a> {
    pub fn new(q: usize, lam: f64, beta: f64, t: &'a [f64], input: &'a Excitation, c: &'a [f64]) -> Result<Self> {
        if t.len() != c.len() {
            return Err(Error::Input(format!("{} sample times but {} coefficients", t.len(), c.len())));
        }
        if !(lam.is_finite() && lam > 0.0) {
            return Err(Error::Input(format!("lam must be positive and finite, got {lam}")));
        }
        check_finite("t", t)?;
        check_finite("c", c)?;
        Ok(Self { kernel: StableSpline::new(q, beta)?, lam, t, input, c })
    }

    /// lam * sum_j Cov(y'(t'), y(t_j)) c_j: the posterior mean of an output driven by `other`.
    fn posterior_mean(&self, other: &Excitation, at: &[f64]) -> Result<Vec<f64>> {
        check_finite("t", at)?;
        let one = |&tp: &f64| -> f64 {
            let mut s = 0.0;
            for (tj, cj) in self.t.iter().zip(self.c) {
                s += cross(&self.kernel, other, tp, self.input, *tj) * cj;
            }
            self.lam * s
        };
        Ok(if at.len() * self.t.len() > 1 << 16 { at.par_iter().map(one).collect() } else { at.iter().map(one).collect() })
    }

    /// Predicted output (without baseline) for `input` (eq. 5: O(t', t) c).
    pub fn predict(&self, input: &Excitation, at: &[f64]) -> Result<Vec<f64>> {
        self.posterior_mean(input, at)
    }

    /// Estimated impulse response g_hat(t) (method.md section 4).
    pub fn impulse_response(&self, at: &[f64]) -> Result<Vec<f64>> {
        let unit = Excitation::impulse(0.0, 1.0)?;
        self.posterior_mean(&unit, at)
    }

    /// Exact G(j omega) = int_0^inf g_hat(t) exp(-j omega t) dt.
    pub fn frequency_response(&self, omega: &[f64]) -> Result<Vec<C64>> {
        check_finite("omega", omega)?;
        let one = |&w: &f64| self.laplace(C64::new(0.0, w));
        Ok(if omega.len() * self.t.len() > 1 << 14 {
            omega.par_iter().map(one).collect()
        } else {
            omega.iter().map(one).collect()
        })
    }

    /// G(0), real.
    pub fn dc_gain(&self) -> f64 {
        self.laplace(C64::new(0.0, 0.0)).re
    }

    /// G(s) as the sum over samples and input components of closed-form
    /// Laplace transforms of k(., a) (impulse) or K1(., a) (step).
    fn laplace(&self, s: C64) -> C64 {
        let k = &self.kernel;
        let mut acc = C64::new(0.0, 0.0);
        for (tj, cj) in self.t.iter().zip(self.c) {
            for (d, w) in self.input.times.iter().zip(&self.input.weights) {
                let a = tj - d;
                if crate::okernel::active(self.input.kind, a) {
                    let l = match self.input.kind {
                        Kind::Step => laplace_k1(k, s, a),
                        Kind::Impulse => laplace_k(k, s, a),
                    };
                    acc += l * (cj * w);
                }
            }
        }
        acc * self.lam
    }
}

/// f_k(z) = int_0^1 u^(k-1) exp(-z u) du for complex z (Re z >= 0), k = 1, 2.
fn fk_c(k: u32, z: C64) -> C64 {
    if z.norm() < 1.0 {
        let mut term = C64::new(1.0, 0.0);
        let mut sum = C64::new(1.0 / k as f64, 0.0);
        for j in 1..30u32 {
            term *= -z / j as f64;
            sum += term / (j + k) as f64;
        }
        sum
    } else {
        let e = (-z).exp();
        let f1 = (1.0 - e) / z;
        if k == 1 {
            f1
        } else {
            (f1 - e) / z
        }
    }
}

/// int_0^inf exp(-s t) k(t, a) dt (lam = 1).
fn laplace_k(k: &StableSpline<f64>, s: C64, a: f64) -> C64 {
    let beta = k.beta;
    let mut acc = C64::new(0.0, 0.0);
    for h in 0..k.q {
        let (mh, hf) = (k.m[h], h as f64);
        let inner = fk_c(1, (s + beta * hf) * a) * ((-beta * mh * a).exp() * a);
        let outer = (-(s + beta * mh) * a).exp() * (-beta * hf * a).exp() / (s + beta * mh);
        acc += (inner + outer) * k.gam[h];
    }
    acc
}

/// int_0^inf exp(-s t) K1(t, a) dt (lam = 1), K1(t, a) = int_0^a k(t, x) dx.
fn laplace_k1(k: &StableSpline<f64>, s: C64, a: f64) -> C64 {
    let beta = k.beta;
    let big_b = k.big_b();
    let mut acc = C64::new(0.0, 0.0);
    for h in 0..k.q {
        let (mh, hf) = (k.m[h], h as f64);
        // t < a, first part: int_0^a exp(-(s + beta m_h) t) phi_h(t) dt.
        let near = if h == 0 {
            fk_c(2, (s + beta * mh) * a) * (a * a)
        } else {
            (fk_c(1, (s + beta * mh) * a) - fk_c(1, (s + big_b) * a)) * (a / (beta * hf))
        };
        // t < a, second part: int_0^a exp(-s t) exp(-beta h t) (exp(-beta m_h t) - exp(-beta m_h a)) / (beta m_h) dt.
        let far = (fk_c(1, (s + big_b) * a) - fk_c(1, (s + beta * hf) * a) * (-beta * mh * a).exp()) * (a / (beta * mh));
        // t >= a: phi_h(a) int_a^inf exp(-(s + beta m_h) t) dt.
        let tail = (-(s + beta * mh) * a).exp() / (s + beta * mh) * k.phi(h, a);
        acc += (near + far + tail) * k.gam[h];
    }
    acc
}
