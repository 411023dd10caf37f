//! Forward-mode automatic differentiation for the hyperparameter gradient.
//!
//! Every kernel formula is written once, generic over [`Real`]: with `f64` it
//! gives values, with [`Dual`] it also carries exact tangents (with respect to
//! `ln beta` and `ln r`, method.md section 3 "Gradients"). Special functions
//! whose derivative would cancel catastrophically under the quotient rule are
//! primitives with analytic derivatives ([`Real::chain`]).

use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

pub trait Real:
    Copy
    + Send
    + Sync
    + std::fmt::Debug
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
{
    fn cst(x: f64) -> Self;
    fn val(self) -> f64;
    fn exp(self) -> Self;
    fn ln(self) -> Self;
    /// `f(self)` given the value `f` and derivative `df` of `f` at `self.val()`.
    fn chain(self, f: f64, df: f64) -> Self;
    /// Number of tangent components carried.
    const NT: usize;
    /// Tangent component `i` (< `NT`).
    fn tan(self, i: usize) -> f64;
    /// A value with the given tangents.
    fn with_tangents(v: f64, d: &[f64]) -> Self;
    /// Each component (value, tangents) below 2^-1022 in magnitude set to zero: arithmetic on
    /// subnormals is slow, and where the sweep carries them they stick (method.md 3.4).
    fn flush(self) -> Self;
}

/// How far below its value [`Real::flush`] still looks for subnormal tangents: 2^64.
const TANGENT_SPAN: f64 = 18446744073709551616.0;

/// x, or zero if |x| is subnormal.
#[inline]
fn flush_f64(x: f64) -> f64 {
    if x.abs() < f64::MIN_POSITIVE {
        0.0
    } else {
        x
    }
}

impl Real for f64 {
    #[inline]
    fn cst(x: f64) -> Self {
        x
    }
    #[inline]
    fn val(self) -> f64 {
        self
    }
    #[inline]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline]
    fn ln(self) -> Self {
        f64::ln(self)
    }
    #[inline]
    fn chain(self, f: f64, _df: f64) -> Self {
        f
    }
    const NT: usize = 0;
    #[inline]
    fn tan(self, _i: usize) -> f64 {
        0.0
    }
    #[inline]
    fn with_tangents(v: f64, _d: &[f64]) -> Self {
        v
    }
    #[inline]
    fn flush(self) -> Self {
        flush_f64(self)
    }
}

/// A value with `N` tangent components.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual<const N: usize> {
    pub v: f64,
    pub d: [f64; N],
}

impl<const N: usize> Dual<N> {
    /// The `i`-th independent variable with value `v` and tangent `dv`.
    pub fn var(v: f64, i: usize, dv: f64) -> Self {
        let mut d = [0.0; N];
        d[i] = dv;
        Self { v, d }
    }
    #[inline]
    fn map(self, f: f64, df: f64) -> Self {
        let mut d = self.d;
        for x in &mut d {
            *x *= df;
        }
        Self { v: f, d }
    }
}

impl<const N: usize> Real for Dual<N> {
    #[inline]
    fn cst(x: f64) -> Self {
        Self { v: x, d: [0.0; N] }
    }
    #[inline]
    fn val(self) -> f64 {
        self.v
    }
    #[inline]
    fn exp(self) -> Self {
        let e = self.v.exp();
        self.map(e, e)
    }
    #[inline]
    fn ln(self) -> Self {
        self.map(self.v.ln(), 1.0 / self.v)
    }
    #[inline]
    fn chain(self, f: f64, df: f64) -> Self {
        self.map(f, df)
    }
    const NT: usize = N;
    #[inline]
    fn tan(self, i: usize) -> f64 {
        self.d[i]
    }
    #[inline]
    fn with_tangents(v: f64, d: &[f64]) -> Self {
        let mut t = [0.0; N];
        t.copy_from_slice(d);
        Self { v, d: t }
    }
    /// Tangents only where the value is within 2^64 of the subnormal range (or zero), so that
    /// ordinary values cost one compare.
    #[inline]
    fn flush(self) -> Self {
        if self.v.abs() < f64::MIN_POSITIVE * TANGENT_SPAN {
            Self { v: flush_f64(self.v), d: self.d.map(flush_f64) }
        } else {
            self
        }
    }
}

impl<const N: usize> Add for Dual<N> {
    type Output = Self;
    #[inline]
    fn add(mut self, o: Self) -> Self {
        self.v += o.v;
        for i in 0..N {
            self.d[i] += o.d[i];
        }
        self
    }
}
impl<const N: usize> Sub for Dual<N> {
    type Output = Self;
    #[inline]
    fn sub(mut self, o: Self) -> Self {
        self.v -= o.v;
        for i in 0..N {
            self.d[i] -= o.d[i];
        }
        self
    }
}
impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    #[inline]
    fn mul(self, o: Self) -> Self {
        let mut d = [0.0; N];
        for i in 0..N {
            d[i] = self.v * o.d[i] + o.v * self.d[i];
        }
        Self { v: self.v * o.v, d }
    }
}
impl<const N: usize> Div for Dual<N> {
    type Output = Self;
    #[inline]
    fn div(self, o: Self) -> Self {
        let inv = 1.0 / o.v;
        let v = self.v * inv;
        let mut d = [0.0; N];
        for i in 0..N {
            d[i] = (self.d[i] - v * o.d[i]) * inv;
        }
        Self { v, d }
    }
}
impl<const N: usize> Neg for Dual<N> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        self * -1.0
    }
}
impl<const N: usize> Add<f64> for Dual<N> {
    type Output = Self;
    #[inline]
    fn add(mut self, o: f64) -> Self {
        self.v += o;
        self
    }
}
impl<const N: usize> Sub<f64> for Dual<N> {
    type Output = Self;
    #[inline]
    fn sub(mut self, o: f64) -> Self {
        self.v -= o;
        self
    }
}
impl<const N: usize> Mul<f64> for Dual<N> {
    type Output = Self;
    #[inline]
    fn mul(mut self, o: f64) -> Self {
        self.v *= o;
        for x in &mut self.d {
            *x *= o;
        }
        self
    }
}
impl<const N: usize> Div<f64> for Dual<N> {
    type Output = Self;
    #[inline]
    fn div(self, o: f64) -> Self {
        self * (1.0 / o)
    }
}
impl<const N: usize> AddAssign for Dual<N> {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}
impl<const N: usize> SubAssign for Dual<N> {
    #[inline]
    fn sub_assign(&mut self, o: Self) {
        *self = *self - o;
    }
}
impl<const N: usize> MulAssign for Dual<N> {
    #[inline]
    fn mul_assign(&mut self, o: Self) {
        *self = *self * o;
    }
}

/// `f_k(x) = int_0^1 s^(k-1) exp(-x s) ds` for x >= 0 (k >= 1).
///
/// f_1(x) = (1 - e^-x)/x, f_2(x) = (1 - e^-x (1 + x))/x^2, ...: the closed
/// forms cancel for small x, so a series is used below x = 0.5 (where the
/// closed form loses at most a factor ~10 to cancellation).
pub fn fk(k: u32, x: f64) -> f64 {
    if k == 1 && x > 0.0 {
        return -(-x).exp_m1() / x;
    }
    if x < 0.5 {
        // sum_j (-x)^j / (j! (j + k)); 0.5^18/18! ~ 6e-22.
        let mut term = 1.0;
        let mut sum = 1.0 / k as f64;
        for j in 1..18u32 {
            term *= -x / j as f64;
            sum += term / (j + k) as f64;
        }
        sum
    } else {
        // Integration by parts: f_k = ((k-1) f_{k-1} - e^-x) / x, f_1 = -expm1(-x)/x.
        let e = (-x).exp();
        let mut f = -(-x).exp_m1() / x;
        for j in 2..=k {
            f = ((j - 1) as f64 * f - e) / x;
        }
        f
    }
}

/// Coefficients (-1)^j / (j! (j + 3)) of the series of f_3, j < 16: for x < 0.5 the first omitted
/// term is below 1e-19 relative. Precomputed, so the series is a Horner loop without divisions.
const F3_SERIES: [f64; 16] = {
    let mut c = [0.0; 16];
    let mut fact = 1.0;
    let mut j = 0;
    while j < 16 {
        if j > 0 {
            fact *= j as f64;
        }
        let sign = if j % 2 == 0 { 1.0 } else { -1.0 };
        c[j] = sign / (fact * (j + 3) as f64);
        j += 1;
    }
    c
};

/// [f_1, f_2, f_3](x) for 0 <= x < 0.5 given e = e^-x: one series (f_3), then the downward
/// recurrence f_(k-1) = (x f_k + e^-x) / (k - 1), whose terms are all positive, so every f_k keeps
/// full relative accuracy (the upward recurrence would cancel like eps / x^k).
#[inline]
pub fn f123_small(x: f64, e: f64) -> [f64; 3] {
    // Estrin's scheme: pairs in x, x^2, x^4, x^8, so the chain of dependent multiply-adds is 4 long,
    // not Horner's 15 (which set the cost of the whole small-lag path).
    let c = &F3_SERIES;
    let x2 = x * x;
    let x4 = x2 * x2;
    let a: [f64; 8] = std::array::from_fn(|i| c[2 * i] + c[2 * i + 1] * x);
    let b: [f64; 4] = std::array::from_fn(|i| a[2 * i] + a[2 * i + 1] * x2);
    let f3 = (b[0] + b[1] * x4) + (b[2] + b[3] * x4) * (x4 * x4);
    let f2 = 0.5 * (x * f3 + e);
    [x * f2 + e, f2, f3]
}

/// `f_1` on [`Real`]: (1 - e^-x)/x with exact tangent -f_2.
#[inline]
pub fn g1<T: Real>(x: T) -> T {
    let xv = x.val();
    let df = if T::NT == 0 { 0.0 } else { -fk(2, xv) };
    x.chain(fk(1, xv), df)
}

/// `f_2` on [`Real`] with exact tangent -f_3.
#[inline]
pub fn g2<T: Real>(x: T) -> T {
    let xv = x.val();
    let df = if T::NT == 0 { 0.0 } else { -fk(3, xv) };
    x.chain(fk(2, xv), df)
}

/// Neumaier-compensated sum, for likelihood accumulations over 1e6+ terms.
#[derive(Clone, Copy, Default, Debug)]
pub struct KahanSum {
    sum: f64,
    comp: f64,
}

impl KahanSum {
    #[inline]
    pub fn add(&mut self, x: f64) {
        let t = self.sum + x;
        if self.sum.abs() >= x.abs() {
            self.comp += (self.sum - t) + x;
        } else {
            self.comp += (x - t) + self.sum;
        }
        self.sum = t;
    }
    #[inline]
    pub fn value(&self) -> f64 {
        self.sum + self.comp
    }
}

/// Sum of logarithms of positive numbers without one `ln` per term: mantissas are
/// multiplied in blocks (exponents summed exactly), one `ln` per block.
#[derive(Clone, Copy, Debug)]
pub struct LogSum {
    mant: f64,
    exp: i64,
    count: u32,
    sum: KahanSum,
}

impl Default for LogSum {
    fn default() -> Self {
        Self { mant: 1.0, exp: 0, count: 0, sum: KahanSum::default() }
    }
}

impl LogSum {
    /// Block length: 16 mantissas in [1, 2) stay below 2^16.
    const BLOCK: u32 = 16;

    #[inline]
    pub fn add(&mut self, x: f64) {
        if !(x.is_normal() && x > 0.0) {
            self.sum.add(x.ln());
            return;
        }
        let bits = x.to_bits();
        let e = ((bits >> 52) & 0x7ff) as i64 - 1023;
        self.exp += e;
        self.mant *= f64::from_bits((bits & ((1u64 << 52) - 1)) | (1023u64 << 52));
        self.count += 1;
        if self.count == Self::BLOCK {
            self.sum.add(self.mant.ln());
            self.mant = 1.0;
            self.count = 0;
        }
    }

    pub fn value(&self) -> f64 {
        let mut s = self.sum;
        s.add(self.mant.ln());
        s.add(self.exp as f64 * std::f64::consts::LN_2);
        s.value()
    }
}
