//! The kernels of the impulse-response prior and the one interface every path uses
//! (docs/method.md sections 1, 2 and 13).
//!
//! Every kernel here is a sum of separable exponential terms,
//!     k(a, b) = sum_h c_h exp(-mu_h max(a, b) - nu_h min(a, b)),   a, b >= 0,
//! with mu_h > 0 and mu_h + nu_h = B > 0 the same for every h (the diagonal decays like
//! e^(-B t)). That one family is what the paths need: the output kernels K1, K2 and their
//! split forms (dense, lag grid), semiseparable generators with bounded transport (the
//! structured sweep), exponential tails and Laplace transforms (responses, eq. 19, bands).
//! [`Kernel`] is the interface; [`AnyKernel`] the registry the options choose from.
//!
//! Adding a kernel: implement [`Kernel`] in its own module (closed forms checked against
//! quadrature in tests/kernels.rs), add a variant to [`AnyKernel`] and to [`Family`].

mod dc;
mod stable_spline;
pub mod okernel;

use num_complex::Complex64 as C64;

use crate::error::{Error, Result};
use crate::input::Kind;
use crate::scalar::{g1, Real};

pub use dc::DiagonalCorrelated;
pub use stable_spline::StableSpline;

/// Largest number of terms (the rank of k) any kernel has: the paths size stack arrays by it.
pub const MAX_RANK: usize = stable_spline::MAX_ORDER;
/// Largest state of the structured sweep a kernel may use (the step kernel's rank + 1).
pub const MAX_SWEEP: usize = MAX_RANK + 1;
/// Largest number of exponentials a kernel's sweep carries along the samples.
pub const MAX_CARRIED: usize = 2;

/// What the likelihood paths, responses and bands ask of a kernel (lam = 1 throughout).
pub trait Kernel<T: Real>: Clone + Send + Sync {
    /// Number of terms h.
    fn rank(&self) -> usize;
    /// c_h.
    fn c(&self, h: usize) -> f64;
    /// mu_h, the rate of max(a, b).
    fn mu(&self, h: usize) -> T;
    /// mu_h x, rounded as the kernel's own closed forms round it (the paths' exponentials then
    /// agree with them to the last bit).
    fn mu_times(&self, h: usize, x: f64) -> T {
        self.mu(h) * x
    }
    /// nu_h = B - mu_h, the rate of min(a, b) (may be negative: [`Kernel::decayed_phi`]).
    fn nu(&self, h: usize) -> T;
    /// B: k(t, t) = (sum_h c_h) e^(-B t).
    fn diag_rate(&self) -> T;
    /// The decay rate beta the thresholds of the paths are measured in (beta x lag).
    fn beta(&self) -> T;

    /// k(a, b).
    fn k(&self, a: f64, b: f64) -> T;
    /// K1(t, a) = int_0^a k(t, x) dx.
    fn k1(&self, t: f64, a: f64) -> T;
    /// K2(a, b) = int_0^a int_0^b k, to full relative accuracy for small lags (the dense reference).
    fn k2(&self, a: f64, b: f64) -> T;
    /// K2(b, b).
    fn k2_diag(&self, b: f64) -> T;
    /// e^(-mu_h b) phi_h(b), phi_h(b) = int_0^b e^(-nu_h x) dx: bounded whatever the sign of nu_h.
    fn decayed_phi(&self, h: usize, b: f64) -> T;
    /// The split form K2(a, b) = F(b) + sum_h e^(-mu_h a) G_h(b) for a >= b: returns F(b) and fills
    /// G_h(b) and e^(-mu_h b). G_h grows like e^(-nu_h b) where nu_h < 0: callers use it only
    /// for lags where [`splits`] holds, and the pairwise closed forms elsewhere.
    fn step_split(&self, b: f64, g: &mut [T], e: &mut [T]) -> T;

    /// Exponentials the structured sweep carries from sample to sample: their rates.
    fn carried_rates(&self) -> ([T; MAX_CARRIED], usize);
    /// States of the sweep for a single input of `kind`.
    fn sweep_rank(&self, kind: Kind) -> usize;
    /// Transport factors of the states over a gap, from the carried exponentials over it
    /// (`e[j] = exp(-rate_j gap)`), into `out[..sweep_rank]`; each is <= 1.
    fn transport(&self, kind: Kind, e: &[T], out: &mut [T]);
    /// Bounded right generators at lag `a` into `row[..sweep_rank]` given the carried exponentials at
    /// `a` (`e[j] = exp(-rate_j a)`); returns the diagonal O1(a, a) for a unit input.
    fn generators(&self, kind: Kind, a: f64, e: &[T], row: &mut [T]) -> T;

    /// int_0^inf e^(-s t) k(t, a) dt for Re s = 0.
    fn laplace_k(&self, s: C64, a: f64) -> C64;
    /// int_0^inf e^(-s t) K1(t, a) dt for Re s = 0.
    fn laplace_k1(&self, s: C64, a: f64) -> C64;
}

/// The kernel families, as the options name them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Family {
    /// The stable spline of order q (paper eq. 10).
    StableSpline,
    /// The diagonal/correlated kernel exp(-beta (t + s) / 2) exp(-gamma |t - s|).
    DiagonalCorrelated,
}

impl Family {
    /// Hyperparameters of the kernel besides lam: beta, and gamma / beta for DC.
    pub fn parameters(self) -> usize {
        match self {
            Family::StableSpline => 1,
            Family::DiagonalCorrelated => 2,
        }
    }

    /// The name the options and model files use.
    pub fn name(self) -> &'static str {
        match self {
            Family::StableSpline => "ss",
            Family::DiagonalCorrelated => "dc",
        }
    }

    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "ss" => Ok(Family::StableSpline),
            "dc" => Ok(Family::DiagonalCorrelated),
            other => Err(Error::Input(format!("kernel must be \"ss\" or \"dc\", got {other:?}"))),
        }
    }
}

/// One candidate prior: a family and, for the stable spline, its order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Spec {
    pub family: Family,
    /// The stable spline's q; 1 for DC (which contains the q = 1 spline at gamma = beta / 2).
    pub order: usize,
}

impl Spec {
    pub fn stable_spline(order: usize) -> Self {
        Self { family: Family::StableSpline, order }
    }

    pub fn dc() -> Self {
        Self { family: Family::DiagonalCorrelated, order: 1 }
    }

    /// The spec a model file or an option names: a family and its order (1 for DC).
    pub fn new(family: Family, order: usize) -> Result<Self> {
        match family {
            Family::StableSpline => Ok(Self::stable_spline(order)),
            Family::DiagonalCorrelated if order == 1 => Ok(Self::dc()),
            Family::DiagonalCorrelated => Err(Error::Input(format!("the dc kernel has order 1, got order {order}"))),
        }
    }

    /// Checks the spec without building a kernel.
    pub fn check(self) -> Result<()> {
        self.build(&[1.0, 0.5][..self.family.parameters()]).map(|_| ())
    }

    /// The kernel at hyperparameters `theta` = (beta) or (beta, gamma / beta), exactly.
    pub fn build<T: Real>(self, theta: &[T]) -> Result<AnyKernel<T>> {
        let want = self.family.parameters();
        if theta.len() != want {
            return Err(Error::Input(format!("the {} kernel takes {want} hyperparameters, got {}", self.family.name(), theta.len())));
        }
        Ok(match self.family {
            Family::StableSpline => AnyKernel::StableSpline(StableSpline::new(self.order, theta[0])?),
            Family::DiagonalCorrelated => AnyKernel::DiagonalCorrelated(DiagonalCorrelated::new(theta[0], theta[1])?),
        })
    }
}

/// The registry: every kernel the options can choose. Paths take `&AnyKernel<T>` (one
/// monomorphisation per scalar type, not one per kernel).
#[derive(Clone, Debug)]
pub enum AnyKernel<T: Real> {
    StableSpline(StableSpline<T>),
    DiagonalCorrelated(DiagonalCorrelated<T>),
}

impl<T: Real> AnyKernel<T> {
    pub fn spec(&self) -> Spec {
        match self {
            AnyKernel::StableSpline(k) => Spec::stable_spline(k.q),
            AnyKernel::DiagonalCorrelated(_) => Spec::dc(),
        }
    }

    /// The hyperparameters (beta[, gamma / beta]) as values.
    pub fn theta(&self) -> Vec<f64> {
        match self {
            AnyKernel::StableSpline(k) => vec![k.beta.val()],
            AnyKernel::DiagonalCorrelated(k) => vec![k.beta.val(), k.ratio.val()],
        }
    }

    /// The same kernel without tangents (for the backward sweeps and the responses).
    pub fn values(&self) -> AnyKernel<f64> {
        self.spec().build(&self.theta()).expect("a kernel built once rebuilds at its own values")
    }
}

impl<T: Real> From<StableSpline<T>> for AnyKernel<T> {
    fn from(k: StableSpline<T>) -> Self {
        AnyKernel::StableSpline(k)
    }
}

impl<T: Real> From<DiagonalCorrelated<T>> for AnyKernel<T> {
    fn from(k: DiagonalCorrelated<T>) -> Self {
        AnyKernel::DiagonalCorrelated(k)
    }
}

macro_rules! delegate {
    ($($name:ident($($arg:ident: $ty:ty),*) -> $ret:ty;)*) => {
        impl<T: Real> Kernel<T> for AnyKernel<T> {
            $(
                #[inline]
                fn $name(&self, $($arg: $ty),*) -> $ret {
                    match self {
                        AnyKernel::StableSpline(k) => k.$name($($arg),*),
                        AnyKernel::DiagonalCorrelated(k) => k.$name($($arg),*),
                    }
                }
            )*
        }
    };
}

delegate! {
    rank() -> usize;
    c(h: usize) -> f64;
    mu(h: usize) -> T;
    mu_times(h: usize, x: f64) -> T;
    nu(h: usize) -> T;
    diag_rate() -> T;
    beta() -> T;
    k(a: f64, b: f64) -> T;
    k1(t: f64, a: f64) -> T;
    k2(a: f64, b: f64) -> T;
    k2_diag(b: f64) -> T;
    decayed_phi(h: usize, b: f64) -> T;
    step_split(b: f64, g: &mut [T], e: &mut [T]) -> T;
    carried_rates() -> ([T; MAX_CARRIED], usize);
    sweep_rank(kind: Kind) -> usize;
    transport(kind: Kind, e: &[T], out: &mut [T]) -> ();
    generators(kind: Kind, a: f64, e: &[T], row: &mut [T]) -> T;
    laplace_k(s: C64, a: f64) -> C64;
    laplace_k1(s: C64, a: f64) -> C64;
}

/// phi(b) = int_0^b e^(-nu x) dx for either sign of nu: b f_1(nu b), or e^(|nu| b) b f_1(|nu| b)
/// for nu < 0 (f_1 is accurate for arguments >= 0 only).
pub fn phi<T: Real>(nu: T, b: f64) -> T {
    if nu.val() >= 0.0 {
        g1(nu * b) * b
    } else {
        (nu * -b).exp() * g1(-nu * b) * b
    }
}

/// Largest growth e^(-nu_h b) the split form may carry (far from overflow, and the products it
/// meets then lose at most e^(-nu_h b) eps of the kernel scale relative to the largest term).
pub const SPLIT_MAX_GROWTH: f64 = 30.0;

/// Whether [`Kernel::step_split`] is usable for lags up to `longest`: every nu_h >= 0, or the
/// growth e^(-nu_h longest) within e^SPLIT_MAX_GROWTH.
pub fn splits<T: Real>(k: &impl Kernel<T>, longest: f64) -> bool {
    (0..k.rank()).all(|h| {
        let nu = k.nu(h).val();
        nu >= 0.0 || -nu * longest <= SPLIT_MAX_GROWTH
    })
}

/// f_k(z) = int_0^1 u^(k-1) e^(-z u) du for complex z with Re z >= 0, k = 1, 2 (series below |z| = 1).
pub(crate) fn fk_c(k: u32, z: C64) -> C64 {
    if z.norm() < 1.0 {
        fk_c_series(k, z)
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

/// f_k(z) = sum_j (-z)^j / (j! (j + k)) for |z| < 1 (30 terms: the rest is below 1 / 30!).
pub(crate) fn fk_c_series(k: u32, z: C64) -> C64 {
    let mut term = C64::new(1.0, 0.0);
    let mut sum = C64::new(1.0 / k as f64, 0.0);
    for j in 1..30u32 {
        term *= -z / j as f64;
        sum += term / (j + k) as f64;
    }
    sum
}
