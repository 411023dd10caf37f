//! Responses of the identified model (method.md section 4): fitted output for
//! any input, impulse response, exact frequency response (eq. 19 evaluated
//! per sample, so the removable poles at s = -beta h never appear).

use num_complex::Complex64 as C64;

use crate::error::{Error, Result};
use crate::input::{Excitation, Kind};
use crate::kernels::{AnyKernel, Kernel};
use crate::kernels::okernel::{cross, map_maybe_par, merged, TrainParts};
use crate::record::check_finite;

/// Above this many pair-of-lag evaluations (n n' m m') predictions may use the sweeps.
pub const FAST_MIN: usize = 1 << 18;

/// The identified model as the responses need it: kernel, lam, the data times
/// and input, and c (eq. 5).
pub struct Model<'a> {
    pub kernel: AnyKernel<f64>,
    pub lam: f64,
    pub t: &'a [f64],
    pub input: &'a Excitation,
    pub c: &'a [f64],
}

impl<'a> Model<'a> {
    pub fn new(kernel: AnyKernel<f64>, lam: f64, t: &'a [f64], input: &'a Excitation, c: &'a [f64]) -> Result<Self> {
        if t.len() != c.len() {
            return Err(Error::Input(format!("{} sample times but {} coefficients", t.len(), c.len())));
        }
        if !(lam.is_finite() && lam > 0.0) {
            return Err(Error::Input(format!("lam must be positive and finite, got {lam}")));
        }
        check_finite("t", t)?;
        check_finite("c", c)?;
        Ok(Self { kernel, lam, t, input, c })
    }

    /// lam * sum_j Cov(y'(t'), y(t_j)) c_j: the posterior mean of an output driven by `other`.
    /// Uses the O((n + n') q) sweeps of [`fast`], one per pair of input components, when the
    /// problem is large (n n' m m' > FAST_MIN) and the training input is made of steps; the
    /// exact sums otherwise (merged O(m) sums for step trains, see [`TrainParts`]).
    fn posterior_mean(&self, other: &Excitation, at: &[f64]) -> Result<Vec<f64>> {
        check_finite("t", at)?;
        if let Some(out) = self.fast_mean(other, at) {
            return Ok(out);
        }
        let par = at.len() * self.t.len() > 1 << 16;
        if merged(&self.kernel, other, at, self.input, self.t) {
            let k = &self.kernel;
            let data: Vec<TrainParts<f64>> = self.t.iter().map(|&tj| TrainParts::new(k, self.input, tj)).collect();
            let one = |&tp: &f64| -> f64 {
                let p = TrainParts::new(k, other, tp);
                self.lam * data.iter().zip(self.c).map(|(d, cj)| p.cross(d, k.rank()) * cj).sum::<f64>()
            };
            return Ok(map_maybe_par(at, par, one));
        }
        let one = |&tp: &f64| -> f64 {
            let mut s = 0.0;
            for (tj, cj) in self.t.iter().zip(self.c) {
                s += cross(&self.kernel, other, tp, self.input, *tj) * cj;
            }
            self.lam * s
        };
        Ok(map_maybe_par(at, par, one))
    }

    fn fast_mean(&self, other: &Excitation, at: &[f64]) -> Option<Vec<f64>> {
        let sorted = self.t.windows(2).all(|p| p[0] <= p[1]);
        let (n, np, m, mp) = (self.t.len(), at.len(), self.input.len(), other.len());
        let work = n.saturating_mul(np).saturating_mul(m).saturating_mul(mp);
        // The sweeps cost (n + n') m m'; the exact sums n n' m m', or n n' (m + m') merged.
        let exact = if merged(&self.kernel, other, at, self.input, self.t) { (m + mp).saturating_mul(n).saturating_mul(np) } else { work };
        let sweeps = (n + np).saturating_mul(m).saturating_mul(mp);
        if self.input.kind != Kind::Step || !sorted || work <= FAST_MIN || sweeps >= exact {
            return None;
        }
        let mut order: Vec<usize> = (0..at.len()).collect();
        order.sort_by(|&i, &j| at[i].total_cmp(&at[j]));
        let mut out = vec![0.0; at.len()];
        // One O(n + n') sweep per pair of input components (superposition).
        for (d, w) in self.input.times.iter().zip(&self.input.weights) {
            // Samples at or before this component do not see it (K2 = 0 there).
            let j0 = self.t.partition_point(|t| t - d <= 0.0);
            let (b, c): (Vec<f64>, &[f64]) = (self.t[j0..].iter().map(|t| t - d).collect(), &self.c[j0..]);
            for (dk, wk) in other.times.iter().zip(&other.weights) {
                let a: Vec<f64> = order.iter().map(|&i| at[i] - dk).collect();
                let sums = match other.kind {
                    Kind::Step => fast::step_step(&self.kernel, &b, c, &a),
                    Kind::Impulse => fast::impulse_step(&self.kernel, &b, c, &a),
                };
                for (&i, s) in order.iter().zip(sums) {
                    out[i] += self.lam * wk * w * s;
                }
            }
        }
        Some(out)
    }

    /// Predicted output (without baseline) for `input` (eq. 5: O(t', t) c). Linear in the
    /// input, so it is computed for the input scaled to unit peak weight and scaled back:
    /// no intermediate overflow for amplitudes near the float range.
    pub fn predict(&self, input: &Excitation, at: &[f64]) -> Result<Vec<f64>> {
        let peak = input.weights.iter().fold(0.0f64, |m, w| m.max(w.abs()));
        let unit = Excitation { weights: input.weights.iter().map(|w| w / peak).collect(), ..input.clone() };
        Ok(self.posterior_mean(&unit, at)?.into_iter().map(|y| y * peak).collect())
    }

    /// Estimated impulse response g_hat(t) (method.md section 4).
    pub fn impulse_response(&self, at: &[f64]) -> Result<Vec<f64>> {
        let unit = Excitation::impulse(0.0, 1.0)?;
        self.posterior_mean(&unit, at)
    }

    /// Response to a unit step at t = 0.
    pub fn step_response(&self, at: &[f64]) -> Result<Vec<f64>> {
        self.posterior_mean(&Excitation::step(0.0, 1.0)?, at)
    }

    /// The tail of g_hat: beyond the largest lag L every sample's term of g_hat is in its
    /// t > a form, so g_hat(tau) = sum_h coef_h exp(-rate_h (tau - L)) for tau >= L, with
    /// rate_h = mu_h (docs/method.md section 4). Returns (coef, rate, L). Referred to L, each
    /// coefficient is a sum of bounded terms e^(-mu_h (L - a)) psi_h(a) (a step; e^(-B a) for an
    /// impulse), which stays finite where the expansion about tau = 0 overflows (a DC kernel
    /// with gamma > beta / 2 over a long record carries e^(-nu_h a), nu_h < 0).
    pub fn tail(&self) -> Result<(Vec<f64>, Vec<f64>, f64)> {
        let k = &self.kernel;
        let lags = || {
            self.t.iter().zip(self.c).flat_map(move |(tj, cj)| {
                self.input.times.iter().zip(&self.input.weights).map(move |(d, w)| (tj - d, w * cj))
            })
        };
        let active = |a: f64| crate::kernels::okernel::active(self.input.kind, a);
        let big = lags().map(|(a, _)| a).filter(|&a| active(a)).fold(0.0f64, f64::max);
        let mut coef = vec![0.0; k.rank()];
        for (a, wc) in lags().filter(|&(a, _)| active(a)) {
            for (h, ch) in coef.iter_mut().enumerate() {
                // For t > a: k(t, a) = sum_h c_h exp(-mu_h t - nu_h a); a step integrates it over [0, a].
                let x = match self.input.kind {
                    Kind::Impulse => (-k.diag_rate() * a).exp(),
                    Kind::Step => k.decayed_phi(h, a),
                };
                *ch += self.lam * k.c(h) * wc * (-k.mu(h) * (big - a)).exp() * x;
            }
        }
        if coef.iter().any(|c| !c.is_finite()) {
            return Err(Error::Numerical(format!("the tail of the impulse response is not finite ({:?}, {:?})", k.spec(), k.theta())));
        }
        Ok((coef, (0..k.rank()).map(|h| k.mu(h)).collect(), big))
    }

    /// Exact G(j omega) = int_0^inf g_hat(t) exp(-j omega t) dt.
    pub fn frequency_response(&self, omega: &[f64]) -> Result<Vec<C64>> {
        check_finite("omega", omega)?;
        // Where |omega| * lag overflows, G(j omega) (strictly proper: g is integrable) is 0 to
        // working precision; the closed forms would produce inf * 0.
        let lag_max = self.t.iter().fold(0.0f64, |m, t| {
            self.input.times.iter().fold(m, |m, d| m.max((t - d).abs()))
        });
        let one = |&w: &f64| {
            if (w.abs() * lag_max * 8.0).is_finite() {
                self.laplace(C64::new(0.0, w))
            } else {
                C64::new(0.0, 0.0)
            }
        };
        let out: Vec<C64> =
            map_maybe_par(omega, omega.len() * self.t.len() > 1 << 14, one);
        if out.iter().any(|g| !(g.re.is_finite() && g.im.is_finite())) {
            return Err(Error::Numerical(format!(
                "the frequency response overflows for beta = {:e} (a kernel this slow has no representable \
                 transfer-function terms); identify with a larger lower bound on beta",
                self.kernel.beta()
            )));
        }
        Ok(out)
    }

    /// G(0), real.
    pub fn dc_gain(&self) -> Result<f64> {
        Ok(self.frequency_response(&[0.0])?[0].re)
    }

    /// G(s) as the sum over samples and input components of closed-form
    /// Laplace transforms of k(., a) (impulse) or K1(., a) (step).
    fn laplace(&self, s: C64) -> C64 {
        let mut acc = C64::new(0.0, 0.0);
        for (&tj, cj) in self.t.iter().zip(self.c) {
            acc += laplace_data(&self.kernel, self.input, tj, s) * *cj;
        }
        acc * self.lam
    }
}

/// int_0^inf exp(-s tau) Cov1(g(tau), y(t)) dtau for the output y(t) driven by `input`: the
/// Laplace transform of one sample's kernel section (lam = 1).
pub fn laplace_data(k: &AnyKernel<f64>, input: &Excitation, t: f64, s: C64) -> C64 {
    let mut acc = C64::new(0.0, 0.0);
    for (d, w) in input.times.iter().zip(&input.weights) {
        let a = t - d;
        if crate::kernels::okernel::active(input.kind, a) {
            let l = match input.kind {
                Kind::Step => k.laplace_k1(s, a),
                Kind::Impulse => k.laplace_k(s, a),
            };
            acc += l * *w;
        }
    }
    acc
}

/// Sums over the data of a semiseparable cross kernel, at many query lags, in
/// O((n + m) q) (method.md section 4: "also O(n + m) with two sweeps"). Data
/// lags `b` and query lags `a` must be sorted ascending.
pub mod fast {
    use crate::input::Kind;
    use crate::kernels::{AnyKernel, Kernel, MAX_RANK};

    /// Phi(a) = sum_j c_j K2(a, b_j) (step data, step query; lam = 1, unit weights).
    pub fn step_step(k: &AnyKernel<f64>, b: &[f64], c: &[f64], a: &[f64]) -> Vec<f64> {
        let q = k.rank();
        let rates: Vec<f64> = (0..q).map(|h| k.mu(h)).collect();
        let mut out = vec![0.0; a.len()];
        let mut gen = [0.0; MAX_RANK + 1];
        // Forward: data with b_j <= a: sum c_j [F(b_j) + sum_h e^(-beta m_h (a - b_j)) G^_h(b_j)].
        let (mut f0, mut acc, mut last, mut j) = (0.0, [0.0; MAX_RANK], f64::NAN, 0);
        for (i, &ai) in a.iter().enumerate() {
            while j < b.len() && b[j] <= ai {
                move_to(&mut acc, &rates, &mut last, b[j]);
                step_generators(k, b[j], &mut gen[..q + 1]);
                f0 += c[j] * gen[0];
                for h in 0..q {
                    acc[h] += c[j] * gen[h + 1];
                }
                j += 1;
            }
            move_to(&mut acc, &rates, &mut last, ai);
            out[i] = f0 + acc[..q].iter().sum::<f64>();
        }
        // Backward: data with b_j > a: F(a) sum c_j + sum_h G^_h(a) sum c_j e^(-beta m_h (b_j - a)).
        let (mut c0, mut acc, mut last, mut j) = (0.0, [0.0; MAX_RANK], f64::NAN, b.len());
        for (i, &ai) in a.iter().enumerate().rev() {
            while j > 0 && b[j - 1] > ai {
                move_back(&mut acc, &rates, &mut last, b[j - 1]);
                c0 += c[j - 1];
                for x in acc[..q].iter_mut() {
                    *x += c[j - 1];
                }
                j -= 1;
            }
            if ai > 0.0 {
                move_back(&mut acc, &rates, &mut last, ai);
                step_generators(k, ai, &mut gen[..q + 1]);
                out[i] += gen[0] * c0 + (0..q).map(|h| gen[h + 1] * acc[h]).sum::<f64>();
            } else {
                out[i] = 0.0;
            }
        }
        out
    }

    /// Psi(t) = sum_j c_j K1(t, b_j): the impulse response of a step-identified model.
    pub fn impulse_step(k: &AnyKernel<f64>, b: &[f64], c: &[f64], t: &[f64]) -> Vec<f64> {
        let q = k.rank();
        let rates: Vec<f64> = (0..q).map(|h| k.mu(h)).collect();
        let mut out = vec![0.0; t.len()];
        // Forward (b_j <= t): sum_h gam_h e^(-beta m_h t) phi_h(b_j), transported from b_j.
        let (mut acc, mut last, mut j) = ([0.0; MAX_RANK], f64::NAN, 0);
        for (i, &ti) in t.iter().enumerate() {
            while j < b.len() && b[j] <= ti {
                move_to(&mut acc, &rates, &mut last, b[j]);
                for h in 0..q {
                    acc[h] += c[j] * k.c(h) * k.decayed_phi(h, b[j]);
                }
                j += 1;
            }
            move_to(&mut acc, &rates, &mut last, ti);
            out[i] = acc[..q].iter().sum();
        }
        // Backward (b_j > t): sum_h gam_h [e^(-beta m_h t) phi_h(t) C0 + e^(-B t) D_h / (beta m_h)],
        // C0 = sum c_j, D_h = sum c_j (1 - e^(-beta m_h (b_j - t))) carried without cancellation.
        let (mut c0, mut dh, mut last, mut j) = (0.0, [0.0; MAX_RANK], f64::NAN, b.len());
        let big_b = k.diag_rate();
        for (i, &ti) in t.iter().enumerate().rev() {
            while j > 0 && b[j - 1] > ti {
                carry_d(&mut dh, c0, &rates, &mut last, b[j - 1]);
                c0 += c[j - 1];
                j -= 1;
            }
            if ti >= 0.0 {
                carry_d(&mut dh, c0, &rates, &mut last, ti);
                let eb = (-big_b * ti).exp();
                let mut s = 0.0;
                for h in 0..q {
                    s += k.c(h) * (k.decayed_phi(h, ti) * c0 + eb * dh[h] / rates[h]);
                }
                out[i] += s;
            } else {
                out[i] = 0.0;
            }
        }
        out
    }

    /// The step kernel's generators at lag `b` ([`Kernel::generators`] with its carried exponentials).
    fn step_generators(k: &AnyKernel<f64>, b: f64, out: &mut [f64]) -> f64 {
        let (rates, nc) = k.carried_rates();
        let mut e = [1.0; crate::kernels::MAX_CARRIED];
        for j in 0..nc {
            e[j] = (-rates[j] * b).exp();
        }
        k.generators(Kind::Step, b, &e, out)
    }

    /// Transport forward accumulators from `last` to `x` (x >= last).
    #[inline]
    fn move_to(acc: &mut [f64; MAX_RANK], rates: &[f64], last: &mut f64, x: f64) {
        if last.is_finite() && x > *last {
            for (a, r) in acc.iter_mut().zip(rates) {
                *a *= (-r * (x - *last)).exp();
            }
        }
        *last = x;
    }

    /// Transport backward accumulators from `last` down to `x` (x <= last).
    #[inline]
    fn move_back(acc: &mut [f64; MAX_RANK], rates: &[f64], last: &mut f64, x: f64) {
        if last.is_finite() && x < *last {
            for (a, r) in acc.iter_mut().zip(rates) {
                *a *= (-r * (*last - x)).exp();
            }
        }
        *last = x;
    }

    /// D_h(x) = (1 - e^(-r delta)) C0 + e^(-r delta) D_h(last) for x <= last.
    #[inline]
    fn carry_d(dh: &mut [f64; MAX_RANK], c0: f64, rates: &[f64], last: &mut f64, x: f64) {
        if last.is_finite() && x < *last {
            for (d, r) in dh.iter_mut().zip(rates) {
                let e = (-r * (*last - x)).exp();
                *d = -(-r * (*last - x)).exp_m1() * c0 + e * *d;
            }
        }
        *last = x;
    }
}
