//! The diagonal/correlated (DC) kernel in continuous time (docs/method.md section 13):
//!     k(t, s) = exp(-beta (t + s) / 2) exp(-gamma |t - s|),   beta > 0, gamma >= 0,
//! one term of the family with c = 1, mu = beta / 2 + gamma, nu = beta / 2 - gamma, B = beta.
//! gamma = beta / 2 is the order-1 stable spline (TC); gamma -> 0 the rank-one prior
//! g(t) = x exp(-beta t / 2). It is searched as (beta, ratio = gamma / beta).
//!
//! nu < 0 once gamma > beta / 2: every closed form below is written in the bounded pieces
//! e^(-mu b) phi(b) = (e^(-mu b) - e^(-B b)) / nu, never as a growing e^(-nu b) times a decaying
//! factor. Near gamma = beta / 2 (nu -> 0) the divided differences use their series.

use num_complex::Complex64 as C64;

use super::{fk_c, fk_c_series, phi, Kernel, MAX_CARRIED};
use crate::error::{Error, Result};
use crate::input::Kind;
use crate::scalar::{fk, g1, Real};

#[derive(Clone, Debug)]
pub struct DiagonalCorrelated<T: Real> {
    pub beta: T,
    /// gamma / beta.
    pub ratio: T,
    mu: T,
    nu: T,
}

impl<T: Real> DiagonalCorrelated<T> {
    pub fn new(beta: T, ratio: T) -> Result<Self> {
        let (b, r) = (beta.val(), ratio.val());
        if !(b.is_finite() && b > 0.0) {
            return Err(Error::Input(format!("beta must be positive and finite, got {b}")));
        }
        if !(r.is_finite() && r >= 0.0) {
            return Err(Error::Input(format!("gamma / beta of the DC kernel must be >= 0 and finite, got {r}")));
        }
        let gamma = beta * ratio;
        Ok(Self { beta, ratio, mu: beta * 0.5 + gamma, nu: beta * 0.5 - gamma })
    }

    /// e^(-mu b) phi(b) from e_mu = e^(-mu b) and e_b = e^(-beta b): e_mu b f_1(nu b) for nu >= 0,
    /// e_b b f_1(-nu b) for nu < 0, so no growing factor is formed.
    fn psi(&self, b: f64, e_mu: T, e_b: T) -> T {
        if self.nu.val() >= 0.0 {
            e_mu * g1(self.nu * b) * b
        } else {
            e_b * g1(-self.nu * b) * b
        }
    }

    /// S(b) = K2(b, b) = 2 b^2 D(mu b, B b), D the divided difference of f_1.
    fn s(&self, b: f64) -> T {
        divided_f1(self.mu * b, self.beta * b) * (2.0 * b * b)
    }
}

/// D(x, y) = (f_1(x) - f_1(y)) / (y - x) = int_0^1 u e^(-lo u) f_1((hi - lo) u) du for x, y >= 0
/// (f_1' = -f_2 at x = y). Where hi - lo < max(1, lo) / 2, the series
/// sum_j (-(hi - lo))^j / (j + 1)! f_(j+2)(lo) (ratio of terms <= 1/2); the difference otherwise,
/// which then cancels at most a factor ~3.
pub(crate) fn divided_f1<T: Real>(x: T, y: T) -> T {
    let (lo, gap) = if x.val() <= y.val() { (x, y - x) } else { (y, x - y) };
    if gap.val() < 0.5 * lo.val().max(1.0) {
        // Terms the sum takes: each is at most gap / max(j + 2, lo) times the one before
        // (f_(k+1) <= min(1, k / x) f_k) and the sum at least half the first, so it stops by the
        // first term below 5e-18 times the first; only the f_k up to there are formed.
        let (g, l) = (gap.val(), lo.val());
        let (mut bound, mut terms) = (1.0, 1);
        while terms < SERIES_TERMS && bound > 5e-18 {
            bound *= g / ((terms + 1) as f64).max(l);
            terms += 1;
        }
        let f = fk_table(l, terms + 2);
        let mut acc = T::cst(0.0);
        let mut pw = T::cst(1.0);
        let mut fact = 1.0;
        for j in 0..terms {
            fact *= (j + 1) as f64;
            let term = pw * lo.chain(f[j + 2], -f[j + 3]) / fact;
            acc += term;
            if term.val().abs() <= 1e-17 * acc.val().abs() {
                break;
            }
            pw = pw * -gap;
        }
        acc
    } else {
        (g1(x) - g1(y)) / (y - x)
    }
}

/// Terms of the series of [`divided_f1`] at most (ratio of terms <= 1/2: 2^-60 ~ 1e-18).
const SERIES_TERMS: usize = 60;

/// f_k(x), k = 1..=top <= SERIES_TERMS + 2, for x >= 0 (entry 0 unused), from one pass: the forward
/// recurrence f_k = ((k - 1) f_(k-1) - e^-x) / x while k <= x (stable there, `scalar::fk`'s),
/// above it the downward one f_(k-1) = (x f_k + e^-x) / (k - 1) from [`fk_stable`] at the top
/// (positive terms). The series used to take each f_k from scratch (per term an 18-term series,
/// a forward recurrence or a positive series of up to 2000 terms).
fn fk_table(x: f64, top: usize) -> [f64; SERIES_TERMS + 3] {
    let mut f = [0.0; SERIES_TERMS + 3];
    let e = (-x).exp();
    let forward = (x.floor() as usize).min(top);
    if forward >= 1 {
        f[1] = -(-x).exp_m1() / x;
        for k in 2..=forward {
            f[k] = ((k - 1) as f64 * f[k - 1] - e) / x;
        }
    }
    if forward < top {
        f[top] = fk_stable(top as u32, x);
        for k in (forward + 2..=top).rev() {
            f[k - 1] = (x * f[k] + e) / (k - 1) as f64;
        }
    }
    f
}

/// f_k(x) for any k >= 1, x >= 0: `scalar::fk` (series below 0.5, forward recurrence, stable
/// while k <= x) where it is accurate, else the all-positive series
/// f_k(x) = e^(-x) sum_m x^m / (k (k + 1) .. (k + m)).
fn fk_stable(k: u32, x: f64) -> f64 {
    if x < 0.5 || x >= k as f64 {
        return fk(k, x);
    }
    let (mut term, mut sum) = (1.0 / k as f64, 1.0 / k as f64);
    for m in 1..2000u32 {
        term *= x / (k + m) as f64;
        sum += term;
        if term < 1e-17 * sum {
            break;
        }
    }
    (-x).exp() * sum
}

/// f_k(z) for complex z (Re z >= 0), k = 1..=kmax into `out[k - 1]`: the power series below
/// |z| = 1, the forward recurrence f_k = ((k - 1) f_(k-1) - e^(-z)) / z while k <= |z| (stable
/// there), and the backward one from far above for k > |z| (stable there).
fn fk_complex(z: C64, out: &mut [C64]) {
    let kmax = out.len();
    let r = z.norm();
    if r < 1.0 {
        for (i, o) in out.iter_mut().enumerate() {
            *o = fk_c_series(i as u32 + 1, z);
        }
        return;
    }
    let e = (-z).exp();
    let forward = (r.floor() as usize).min(kmax);
    let mut f = (1.0 - e) / z;
    for (i, o) in out.iter_mut().take(forward).enumerate() {
        if i > 0 {
            f = (f * i as f64 - e) / z;
        }
        *o = f;
    }
    if forward < kmax {
        let top = 2 * kmax + 40;
        let mut f = C64::new(0.0, 0.0);
        for j in (forward + 1..=top).rev() {
            if j <= kmax {
                out[j - 1] = f;
            }
            // f_(j-1) = (z f_j + e^(-z)) / (j - 1)
            if j > 1 {
                f = (z * f + e) / (j - 1) as f64;
            }
        }
    }
}

impl<T: Real> DiagonalCorrelated<T> {
    /// int_0^a e^(-s t) e^(-mu t) phi(t) dt (the part of L[K1] before the lag), complex form of S/2.
    fn near(&self, s: C64, a: f64) -> C64 {
        let (mu, nu, b) = (self.mu.val(), self.nu.val(), self.beta.val());
        let (z1, z2) = ((s + mu) * a, (s + b) * a);
        let delta = nu * a;
        if delta.abs() <= 2.0 {
            // a^2 sum_j (-delta)^j / (j + 1)! f_(j+2)(z1): terms below 2^j / ((j + 1)! (j + 2)).
            let mut f = [C64::new(0.0, 0.0); 24];
            fk_complex(z1, &mut f);
            let (mut acc, mut pw, mut fact) = (C64::new(0.0, 0.0), 1.0, 1.0);
            for j in 0..22usize {
                fact *= (j + 1) as f64;
                acc += f[j + 1] * (pw / fact);
                pw *= -delta;
            }
            acc * (a * a)
        } else {
            // (a / nu) [f_1(z1) - f_1(z2)] = a^2 / (z1 z2) - (a / nu) (e^-z1 / z1 - e^-z2 / z2).
            (a * a) / (z1 * z2) - ((-z1).exp() / z1 - (-z2).exp() / z2) * (a / nu)
        }
    }

    /// e^(-mu a) int_0^a e^(-(s + nu) t) dt, bounded for either sign of nu.
    fn decayed_integral(&self, s: C64, a: f64) -> C64 {
        let (mu, nu, b) = (self.mu.val(), self.nu.val(), self.beta.val());
        if nu >= 0.0 {
            fk_c(1, (s + nu) * a) * ((-mu * a).exp() * a)
        } else {
            // = e^(-(B + s) a) int_0^a e^((s + nu) u) du
            fk_c(1, -(s + nu) * a) * (-(s + b) * a).exp() * a
        }
    }
}

impl<T: Real> Kernel<T> for DiagonalCorrelated<T> {
    fn rank(&self) -> usize {
        1
    }
    fn c(&self, _h: usize) -> f64 {
        1.0
    }
    fn mu(&self, _h: usize) -> T {
        self.mu
    }
    fn nu(&self, _h: usize) -> T {
        self.nu
    }
    fn diag_rate(&self) -> T {
        self.beta
    }
    fn beta(&self) -> T {
        self.beta
    }
    fn k(&self, a: f64, b: f64) -> T {
        let (hi, lo) = if a >= b { (a, b) } else { (b, a) };
        (self.mu * -(hi - lo) - self.beta * lo).exp()
    }
    fn k1(&self, t: f64, a: f64) -> T {
        if a <= 0.0 || t < 0.0 {
            return T::cst(0.0);
        }
        if t >= a {
            (self.mu * -(t - a)).exp() * self.decayed_phi(0, a)
        } else {
            let gap = a - t;
            self.decayed_phi(0, t) + (self.beta * -t).exp() * g1(self.mu * gap) * gap
        }
    }
    fn k2(&self, a: f64, b: f64) -> T {
        let (hi, lo) = if a >= b { (a, b) } else { (b, a) };
        if lo <= 0.0 {
            return T::cst(0.0);
        }
        let gap = hi - lo;
        self.s(lo) + self.decayed_phi(0, lo) * g1(self.mu * gap) * gap
    }
    fn k2_diag(&self, b: f64) -> T {
        self.s(b)
    }
    fn decayed_phi(&self, _h: usize, b: f64) -> T {
        // only the factor the branch uses is computed
        if self.nu.val() >= 0.0 {
            self.psi(b, (self.mu * -b).exp(), T::cst(0.0))
        } else {
            self.psi(b, T::cst(0.0), (self.beta * -b).exp())
        }
    }
    /// F(b) = S(b) + e^(-mu b) phi(b) / mu, G(b) = -phi(b) / mu: G grows like e^(|nu| b) for nu < 0.
    fn step_split(&self, b: f64, g: &mut [T], e: &mut [T]) -> T {
        g[0] = -phi(self.nu, b) / self.mu;
        e[0] = (self.mu * -b).exp();
        self.s(b) + self.decayed_phi(0, b) / self.mu
    }
    fn carried_rates(&self) -> ([T; MAX_CARRIED], usize) {
        ([self.beta, self.mu], 2)
    }
    fn sweep_rank(&self, kind: Kind) -> usize {
        match kind {
            Kind::Step => 2,
            Kind::Impulse => 1,
        }
    }
    fn transport(&self, kind: Kind, e: &[T], out: &mut [T]) {
        match kind {
            Kind::Step => {
                out[0] = T::cst(1.0);
                out[1] = e[1];
            }
            Kind::Impulse => out[0] = e[1],
        }
    }
    /// Step: O1(a_i, a_j) = F(a_j) + e^(-mu (a_i - a_j)) (-e^(-mu a_j) phi(a_j) / mu) for a_i >= a_j;
    /// impulse: e^(-mu (a_i - a_j)) e^(-B a_j).
    fn generators(&self, kind: Kind, a: f64, e: &[T], row: &mut [T]) -> T {
        match kind {
            Kind::Step => {
                let dphi = self.psi(a, e[1], e[0]);
                let s = self.s(a);
                let g = dphi / self.mu;
                row[0] = s + g;
                row[1] = -g;
                s
            }
            Kind::Impulse => {
                row[0] = e[0];
                e[0]
            }
        }
    }
    fn laplace_k(&self, s: C64, a: f64) -> C64 {
        let (mu, b) = (self.mu.val(), self.beta.val());
        self.decayed_integral(s, a) + (-(s + b) * a).exp() / (s + mu)
    }
    fn laplace_k1(&self, s: C64, a: f64) -> C64 {
        let (mu, b) = (self.mu.val(), self.beta.val());
        let far = (fk_c(1, (s + b) * a) * a - self.decayed_integral(s, a)) / mu;
        let tail = (-s * a).exp() * self.decayed_phi(0, a).val() / (s + mu);
        self.near(s, a) + far + tail
    }
}
