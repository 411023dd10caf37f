//! The stable-spline kernel of order q (paper eq. 10, method.md section 1) and
//! its integrals K1, K2 (method.md section 2).
//!
//! k_q(a, b) = lam * sum_{h=0}^{q-1} gam_h exp(-beta (m_h max(a,b) + h min(a,b))),
//! m_h = 2q - h - 1, gam_h = (-1)^(q+h-1) / (h! (2q-h-1)!). Everything here is
//! at lam = 1: the scale is profiled out (method.md section 3).

use num_complex::Complex64 as C64;

use super::{fk_c, Kernel, MAX_CARRIED};
use crate::error::{Error, Result};
use crate::input::Kind;
use crate::scalar::{f123_small, g1, g2, Real};

/// Largest kernel order accepted (gam_h and the series below are checked to it).
pub const MAX_ORDER: usize = 8;

/// Below this value of (2q-1) beta b the S_h of method.md section 2 use their series.
const SERIES_LIMIT: f64 = 0.5;
/// From this beta b on, the semiseparable generators use the closed forms in e^(-beta b).
const FAST_LIMIT: f64 = 0.5;

fn factorial(k: usize) -> f64 {
    (1..=k).map(|i| i as f64).product()
}

/// Stable-spline kernel of order `q` at decay rate `beta` (lam = 1).
#[derive(Clone, Debug)]
pub struct StableSpline<T: Real> {
    pub q: usize,
    pub beta: T,
    /// gam_h, h = 0..q-1.
    pub gam: Vec<f64>,
    /// m_h = 2q - h - 1.
    pub m: Vec<f64>,
    /// Series coefficients of S_h (h >= 1): sum_k (-1)^k z^(k-1) (m_h^k - B'^k)/(k+1)!.
    series: Vec<Vec<f64>>,
    /// 1/(beta m_h), 1/(beta h) (h >= 1; entry 0 unused) and 1/(beta (2q-1)): the
    /// generators are evaluated per sample, so divisions are hoisted here.
    inv_bm: Vec<T>,
    inv_bh: Vec<T>,
    inv_bb: T,
    /// The generators below FAST_LIMIT as positive sums of E^n = e^(-n beta b), n <= 2q - 3
    /// (method.md section 2.4): entry 0 holds (n + 1) 2/B'^2 (V of S_0), entry h >= 1 the
    /// coefficients of W_h times 2/(h m_h B'); `two_inv_b2` = 2/B'^2, `inv_h` = 1/h (entry 0 unused).
    shared: Vec<Vec<f64>>,
    two_inv_b2: f64,
    inv_h: Vec<f64>,
}

impl<T: Real> StableSpline<T> {
    pub fn new(q: usize, beta: T) -> Result<Self> {
        if q == 0 || q > MAX_ORDER {
            return Err(Error::Input(format!(
                "kernel order q must be between 1 and {MAX_ORDER}, got {q}"
            )));
        }
        let b = beta.val();
        if !(b.is_finite() && b > 0.0) {
            return Err(Error::Input(format!("beta must be positive and finite, got {b}")));
        }
        let gam = (0..q)
            .map(|h| {
                let sign = if (q + h - 1) % 2 == 0 { 1.0 } else { -1.0 };
                sign / (factorial(h) * factorial(2 * q - h - 1))
            })
            .collect();
        let m: Vec<f64> = (0..q).map(|h| (2 * q - h - 1) as f64).collect();
        let big_b = (2 * q - 1) as f64;
        let series = (0..q)
            .map(|h| {
                if h == 0 {
                    return Vec::new();
                }
                // 30 terms: (B' beta b)^k/(k+1)! with B' beta b < 0.5 is < 1e-40 by k = 30.
                (1..=30)
                    .map(|k: i32| {
                        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                        sign * (m[h].powi(k) - big_b.powi(k)) / factorial(k as usize + 1)
                    })
                    .collect()
            })
            .collect();
        let one = T::cst(1.0);
        let inv_bm = m.iter().map(|&mh| one / (beta * mh)).collect();
        let inv_bh = (0..q).map(|h| if h == 0 { T::cst(0.0) } else { one / (beta * h as f64) }).collect();
        let inv_bb = one / (beta * big_b);
        let two_inv_b2 = 2.0 / (big_b * big_b);
        let shared = (0..q)
            .map(|h| {
                (0..2 * q - 2)
                    .map(|n| {
                        if h == 0 {
                            (n + 1) as f64 * two_inv_b2
                        } else {
                            let mh = 2 * q - h - 1;
                            // #{(j, k, l): j < m_h, k < h, l < m_h + k - j, j + l = n}
                            let count = (n + 1).min(mh) * (h - (n + 1).saturating_sub(mh));
                            2.0 * count as f64 / (h as f64 * m[h] * big_b)
                        }
                    })
                    .collect()
            })
            .collect();
        let inv_h = (0..q).map(|h| if h == 0 { 0.0 } else { 1.0 / h as f64 }).collect();
        Ok(Self { q, beta, gam, m, series, inv_bm, inv_bh, inv_bb, shared, two_inv_b2, inv_h })
    }

    /// B = beta (2q - 1): m_h + h = 2q - 1 for every h.
    #[inline]
    pub fn big_b(&self) -> T {
        self.beta * (2 * self.q - 1) as f64
    }

    /// k(a, b) at lam = 1 for a, b >= 0.
    pub fn k(&self, a: f64, b: f64) -> T {
        let (hi, lo) = if a >= b { (a, b) } else { (b, a) };
        let mut s = T::cst(0.0);
        for h in 0..self.q {
            s += (self.beta * -(self.m[h] * hi + h as f64 * lo)).exp() * self.gam[h];
        }
        s
    }

    /// phi_h(b) = int_0^b exp(-beta h x) dx.
    #[inline]
    pub fn phi(&self, h: usize, b: f64) -> T {
        if h == 0 {
            T::cst(b)
        } else {
            g1(self.beta * (h as f64 * b)) * b
        }
    }

    /// S_h(b) of method.md section 2 (series for small beta b).
    pub fn s_h(&self, h: usize, b: f64) -> T {
        let big_b = (2 * self.q - 1) as f64;
        if h == 0 {
            return g2(self.beta * (big_b * b)) * (2.0 * b * b);
        }
        let z = self.beta * b;
        if big_b * z.val() < SERIES_LIMIT {
            let c = &self.series[h];
            let mut acc = T::cst(c[c.len() - 1]);
            for &ck in c.iter().rev().skip(1) {
                acc = acc * z + ck;
            }
            acc * (2.0 * b * b / h as f64)
        } else {
            (g1(self.beta * (self.m[h] * b)) - g1(self.beta * (big_b * b))) * (2.0 * b / h as f64) / self.beta
        }
    }

    /// K2(b, b) = int_0^b int_0^b k: the diagonal of the step output kernel.
    pub fn k2_diag(&self, b: f64) -> T {
        let mut s = T::cst(0.0);
        for h in 0..self.q {
            s += self.s_h(h, b) * self.gam[h];
        }
        s
    }

    /// K2(a, b) = int_0^a int_0^b k(x, y) dy dx for a, b >= 0 (zero if either is 0).
    ///
    /// Written without the 1/beta generators of the semiseparable form, so it
    /// keeps full relative accuracy for small beta*a: the dense reference.
    pub fn k2(&self, a: f64, b: f64) -> T {
        let (hi, lo) = if a >= b { (a, b) } else { (b, a) };
        if lo <= 0.0 {
            return T::cst(0.0);
        }
        let mut s = T::cst(0.0);
        let gap = hi - lo;
        for h in 0..self.q {
            let decay = (self.beta * -(self.m[h] * lo)).exp();
            let tail = g1(self.beta * (self.m[h] * gap)) * gap;
            s += (self.s_h(h, lo) + self.phi(h, lo) * decay * tail) * self.gam[h];
        }
        s
    }

    /// K1(t, a) = int_0^a k(t, x) dx: covariance of g(t) with a unit step response at lag a.
    pub fn k1(&self, t: f64, a: f64) -> T {
        if a <= 0.0 || t < 0.0 {
            return T::cst(0.0);
        }
        let mut s = T::cst(0.0);
        if t >= a {
            for h in 0..self.q {
                s += (self.beta * -(self.m[h] * t)).exp() * self.phi(h, a) * self.gam[h];
            }
        } else {
            let eb = (self.big_b() * -t).exp();
            let gap = a - t;
            for h in 0..self.q {
                let near = (self.beta * -(self.m[h] * t)).exp() * self.phi(h, t);
                let far = eb * g1(self.beta * (self.m[h] * gap)) * gap;
                s += (near + far) * self.gam[h];
            }
        }
        s
    }

    /// F(b), G_h(b) and e^(-beta m_h b) of method.md section 2, so that
    /// K2(a, b) = F(b) + sum_h e^(-beta m_h a) G_h(b) for a >= b: the split form for sums
    /// over many lags. G_h(b) = -gam_h phi_h(b) / (beta m_h) is bounded for h >= 1
    /// (phi_h <= 1/(beta h)) and grows like b for h = 0, where it only meets
    /// e^(-beta m_0 a) with a >= b: no product grows. F(b) comes from
    /// [`Self::step_generators`] (its series for small beta b).
    pub fn step_split(&self, b: f64, g: &mut [T], e: &mut [T]) -> T {
        let mut gen = [T::cst(0.0); MAX_ORDER + 1];
        self.step_generators(b, &mut gen[..self.q + 1]);
        for h in 0..self.q {
            g[h] = self.phi(h, b) * self.inv_bm[h] * -self.gam[h];
            e[h] = (self.beta * -(self.m[h] * b)).exp();
        }
        gen[0]
    }

    /// Semiseparable generators of the step output kernel at lag `b` (method.md
    /// section 2): fills `out = [F(b), e^(-beta m_0 b) G_0(b), ..., e^(-beta m_(q-1) b) G_(q-1)(b)]`
    /// (the transported, bounded right generators) and returns K2(b, b).
    ///
    /// For beta b >= FAST_LIMIT everything follows from one exponential E = e^(-beta b) and
    /// its powers (cancellation there costs at most a factor ~10). Below it, phi_h and S_h are
    /// sums of positive terms in f_1(beta b), f_2(beta b) (one series for every h) and powers
    /// of E (method.md section 2.4): full relative accuracy, and tangents that do not cancel.
    pub fn step_generators(&self, b: f64, out: &mut [T]) -> T {
        self.step_generators_with(b, (self.beta * -b).exp(), out)
    }

    /// sum_n shared[h][n] E^n from the powers `pw`.
    #[inline]
    fn powers_sum(&self, h: usize, pw: &[T]) -> T {
        self.shared[h].iter().zip(pw).fold(T::cst(0.0), |acc, (&c, &w)| acc + w * c)
    }

    /// [`Self::step_generators`] given `e` = e^(-beta b) (the sweep carries it along).
    pub fn step_generators_with(&self, b: f64, e: T, out: &mut [T]) -> T {
        let q = self.q;
        let big = (2 * q - 1) as f64;
        let x = self.beta * b;
        let mut pw = [T::cst(1.0); 2 * MAX_ORDER];
        for j in 1..2 * q {
            pw[j] = pw[j - 1] * e;
        }
        let one = T::cst(1.0);
        let fast = x.val() >= FAST_LIMIT;
        // f_1(x), f_2(x) with their tangents: only the small-lag sums use them.
        let (f1, f2) = if fast {
            (one, one)
        } else {
            let [f1, f2, f3] = f123_small(x.val(), e.val());
            (x.chain(f1, -f2), x.chain(f2, -f3))
        };
        // P_h = 1 + E + .. + E^(h-1): 1 - E^h = (1 - E) P_h.
        let mut p = T::cst(0.0);
        let (mut f, mut diag) = (T::cst(0.0), T::cst(0.0));
        for h in 0..q {
            let em = pw[2 * q - 1 - h];
            let (phi, s) = if fast {
                let ib = self.inv_bb;
                if h == 0 {
                    (T::cst(b), (one - pw[2 * q - 1] * (x * big + 1.0)) * (ib * ib * 2.0))
                } else {
                    let ibh = self.inv_bh[h];
                    ((one - pw[h]) * ibh, ((one - em) * self.inv_bm[h] - (one - pw[2 * q - 1]) * ib) * (ibh * 2.0))
                }
            } else if h == 0 {
                // 1 - E^B'(1 + B' x) = x^2 (f_2 P_B' + E f_1 V), V = sum_n (n + 1) E^n.
                let p_b = pw[..2 * q - 1].iter().fold(T::cst(0.0), |acc, &w| acc + w);
                let v = self.powers_sum(0, &pw);
                (T::cst(b), (f2 * p_b * self.two_inv_b2 + pw[1] * f1 * v) * (b * b))
            } else {
                // phi_h = b f_1(h x) = b f_1(x) P_h / h; S_h = 2 b^2 f_1(x)^2 W_h / (h m_h B'), from
                // h P_m - m E^m P_h = sum_(j<m, k<h) (E^j - E^(m+k)), each term (1 - E) times a P.
                p += pw[h - 1];
                (f1 * p * (b * self.inv_h[h]), f1 * f1 * self.powers_sum(h, &pw) * (b * b))
            };
            let g = em * phi * self.inv_bm[h];
            f += (s + g) * self.gam[h];
            diag += s * self.gam[h];
            out[h + 1] = -g * self.gam[h];
        }
        out[0] = f;
        diag
    }
}

/// The stable spline in the family of docs/method.md section 13: c_h = gam_h, mu_h = beta m_h,
/// nu_h = beta h >= 0, B = beta (2q - 1). Every rate is an integer multiple of beta, so the sweep
/// carries the one exponential e^(-beta a) and its transport factors are powers of e^(-beta gap).
impl<T: Real> Kernel<T> for StableSpline<T> {
    fn rank(&self) -> usize {
        self.q
    }
    fn c(&self, h: usize) -> f64 {
        self.gam[h]
    }
    fn mu(&self, h: usize) -> T {
        self.beta * self.m[h]
    }
    fn mu_times(&self, h: usize, x: f64) -> T {
        self.beta * (self.m[h] * x)
    }
    fn nu(&self, h: usize) -> T {
        self.beta * h as f64
    }
    fn diag_rate(&self) -> T {
        self.big_b()
    }
    fn beta(&self) -> T {
        self.beta
    }
    fn k(&self, a: f64, b: f64) -> T {
        StableSpline::k(self, a, b)
    }
    fn k1(&self, t: f64, a: f64) -> T {
        StableSpline::k1(self, t, a)
    }
    fn k2(&self, a: f64, b: f64) -> T {
        StableSpline::k2(self, a, b)
    }
    fn k2_diag(&self, b: f64) -> T {
        StableSpline::k2_diag(self, b)
    }
    fn decayed_phi(&self, h: usize, b: f64) -> T {
        self.phi(h, b) * (self.beta * -(self.m[h] * b)).exp()
    }
    fn step_split(&self, b: f64, g: &mut [T], e: &mut [T]) -> T {
        StableSpline::step_split(self, b, g, e)
    }
    fn carried_rates(&self) -> ([T; MAX_CARRIED], usize) {
        ([self.beta, T::cst(0.0)], 1)
    }
    fn sweep_rank(&self, kind: Kind) -> usize {
        match kind {
            Kind::Step => self.q + 1,
            Kind::Impulse => self.q,
        }
    }
    /// kappa = [0, m_0, .., m_(q-1)] for a step, [m_0, .., m_(q-1)] for an impulse: the factors are
    /// e^(-beta kappa_r gap), powers of the one carried exponential.
    fn transport(&self, kind: Kind, e: &[T], out: &mut [T]) {
        let mut pows = [T::cst(1.0); 2 * MAX_ORDER];
        for j in 1..2 * self.q {
            pows[j] = pows[j - 1] * e[0];
        }
        let first = match kind {
            Kind::Step => {
                out[0] = T::cst(1.0);
                1
            }
            Kind::Impulse => 0,
        };
        for h in 0..self.q {
            out[first + h] = pows[2 * self.q - 1 - h];
        }
    }
    fn generators(&self, kind: Kind, a: f64, e: &[T], row: &mut [T]) -> T {
        match kind {
            Kind::Step => self.step_generators_with(a, e[0], row),
            Kind::Impulse => {
                let mut eb = T::cst(1.0);
                for _ in 0..2 * self.q - 1 {
                    eb *= e[0];
                }
                let mut s = T::cst(0.0);
                for h in 0..self.q {
                    row[h] = eb * self.gam[h];
                    s += row[h];
                }
                s
            }
        }
    }
    fn laplace_k(&self, s: C64, a: f64) -> C64 {
        let beta = self.beta.val();
        let mut acc = C64::new(0.0, 0.0);
        for h in 0..self.q {
            let (mh, hf) = (self.m[h], h as f64);
            let inner = fk_c(1, (s + beta * hf) * a) * ((-beta * mh * a).exp() * a);
            let outer = (-(s + beta * mh) * a).exp() * (-beta * hf * a).exp() / (s + beta * mh);
            acc += (inner + outer) * self.gam[h];
        }
        acc
    }
    fn laplace_k1(&self, s: C64, a: f64) -> C64 {
        let beta = self.beta.val();
        let big_b = self.big_b().val();
        let mut acc = C64::new(0.0, 0.0);
        for h in 0..self.q {
            let (mh, hf) = (self.m[h], h as f64);
            // t < a, first part: int_0^a exp(-(s + beta m_h) t) phi_h(t) dt.
            let near = if h == 0 {
                fk_c(2, (s + beta * mh) * a) * (a * a)
            } else {
                (fk_c(1, (s + beta * mh) * a) - fk_c(1, (s + big_b) * a)) * (a / (beta * hf))
            };
            // t < a, second part: int_0^a exp(-s t) exp(-beta h t) (exp(-beta m_h t) - exp(-beta m_h a)) / (beta m_h) dt.
            let far = (fk_c(1, (s + big_b) * a) - fk_c(1, (s + beta * hf) * a) * (-beta * mh * a).exp()) * (a / (beta * mh));
            // t >= a: phi_h(a) int_a^inf exp(-(s + beta m_h) t) dt.
            let tail = (-(s + beta * mh) * a).exp() / (s + beta * mh) * self.phi(h, a).val();
            acc += (near + far + tail) * self.gam[h];
        }
        acc
    }
}
