//! Hyperparameter search (method.md section 3): lam profiled out, (beta, r)
//! optimised on a log scale by a box-constrained quasi-Newton method (BFGS
//! with projected gradients and an Armijo line search) using the exact
//! gradient, from the best points of a coarse grid; the order q is chosen
//! over the candidates by the likelihood. Candidates and starts run in
//! parallel (rayon).
//!
//! The noise ratio is searched as r = rho / scale(O1) (likelihood::kernel_scale), which makes the
//! search box independent of the units of t, u and y.
//!
//! With the coloured-noise term (issue 13, [`NoiseModel`]) the search is over
//! (ln beta, ln r, ln r_ou, ln ell): r_ou = rho_ou / scale(O1) like r, and ell in a box set by
//! the record (from half the median spacing to the span), so neither box depends on units.

pub mod miso;

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::likelihood::grid::{self, GridSpec, LagGrid};
use crate::input::Excitation;
use crate::kernels::{AnyKernel, Family, Spec};
use crate::likelihood::{grid_terms, loo_residuals, profiled, terms_with, Method, Noise, Ou, Terms, Want};
use crate::record::Record;
use crate::scalar::{Dual, Real};

/// Default lower bound of beta as a multiple of 1 / (record span): at 2, the prior
/// standard deviation of a q = 1 impulse response, e^(-beta t / 2), may decay by no
/// less than 1/e over the record.
///
/// Why a bound at all: on slow thermal records the profiled likelihood keeps
/// improving as beta -> 0 and the extrapolated DC gain drifts (method.md
/// section 3, "Real data warning"). Why 2: measured on the bundled TCLab and DaISy
/// records (benches/beta_bound_table.py, README "Choice of the beta bound").
pub const BETA_LO_SPAN: f64 = 2.0;
/// Default upper bound of beta as a multiple of 1 / (median sample spacing).
pub const BETA_HI_SPACING: f64 = 10.0;
/// Default search box of r = rho / scale(O1).
pub const R_BOUNDS: (f64, f64) = (1e-10, 1e2);
/// Default search box of r_ou = rho_ou / scale(O1).
pub const R_OU_BOUNDS: (f64, f64) = (1e-10, 1e2);
/// Default lower bound of ell as a multiple of the median sample spacing: well below one
/// spacing the OU term is white noise again and (r, r_ou) are not identifiable.
pub const ELL_LO_SPACING: f64 = 0.5;
/// Default upper bound of ell as a multiple of the record span: beyond it the term is a
/// constant offset over the record.
pub const ELL_HI_SPAN: f64 = 1.0;
/// Grid points in ell (and in r_ou) for the starting points of the OU search.
pub const OU_GRID: (usize, usize) = (5, 3);
/// Search box of gamma / beta for the DC kernel: from a nearly rank-one prior (gamma -> 0,
/// g = x e^(-beta t / 2)) to one whose correlation time 1 / gamma is 1 % of its decay time 2 / beta.
pub const RATIO_BOUNDS: (f64, f64) = (1e-3, 1e2);
/// Starting values of gamma / beta (0.5 is the order-1 stable spline).
pub const RATIO_STARTS: [f64; 3] = [0.05, 0.5, 5.0];

/// Where each hyperparameter lives in the search vector x: (ln theta_kernel.., ln r[, ln r_ou,
/// ln ell]), theta = (beta) for the stable spline and (beta, gamma / beta) for DC.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    /// Kernel hyperparameters, first.
    pub kernel: usize,
    /// Whether the OU pair (r_ou, ell) follows r.
    pub ou: bool,
}

impl Layout {
    pub fn new(family: Family, ou: bool) -> Self {
        Self { kernel: family.parameters(), ou }
    }
    /// The layout of a search vector of length n.
    fn of(family: Family, n: usize) -> Self {
        Self::new(family, n > family.parameters() + 1)
    }
    pub fn r(self) -> usize {
        self.kernel
    }
    pub fn r_ou(self) -> usize {
        self.kernel + 1
    }
    pub fn ell(self) -> usize {
        self.kernel + 2
    }
}

/// The noise model of Sigma.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NoiseModel {
    /// tau I (paper eq. 2).
    White,
    /// tau I + tau_ou exp(-|t_i - t_j| / ell): Ornstein-Uhlenbeck coloured noise on top.
    Ou,
    /// White noise with Student-t tails, e_i ~ t_nu(0, tau), nu estimated (rust/noise/student.rs):
    /// fitted as tau W^-1 with the weights of its posterior mode.
    Student,
    /// The OU term plus Student-t white noise.
    OuStudent,
    /// Choose by the cost with BIC's ln n per hyperparameter beyond white noise (the OU term
    /// adds 2, the t tails 1: [`NoiseModel::parameters`]). The cost l_p is eq. 7, i.e. -2 ln L
    /// up to a constant. The t models are fitted only when the Gaussian model's residuals show
    /// a sample it does not expect (student::screen_threshold).
    Auto,
}

impl NoiseModel {
    /// Parse "white" | "ou" | "student" | "ou+student" | "auto".
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "white" => Ok(NoiseModel::White),
            "ou" => Ok(NoiseModel::Ou),
            "student" => Ok(NoiseModel::Student),
            "ou+student" => Ok(NoiseModel::OuStudent),
            "auto" => Ok(NoiseModel::Auto),
            other => Err(Error::Input(format!(
                "noise must be \"white\", \"ou\", \"student\", \"ou+student\" or \"auto\", got {other:?}"
            ))),
        }
    }

    /// The name [`NoiseModel::parse`] reads.
    pub fn name(self) -> &'static str {
        match self {
            NoiseModel::White => "white",
            NoiseModel::Ou => "ou",
            NoiseModel::Student => "student",
            NoiseModel::OuStudent => "ou+student",
            NoiseModel::Auto => "auto",
        }
    }

    /// Whether Sigma has the OU term.
    pub fn has_ou(self) -> bool {
        matches!(self, NoiseModel::Ou | NoiseModel::OuStudent)
    }

    /// Whether the white noise has Student-t tails.
    pub fn heavy_tailed(self) -> bool {
        matches!(self, NoiseModel::Student | NoiseModel::OuStudent)
    }

    /// Hyperparameters beyond white noise's tau: 2 for the OU term, 1 for nu.
    pub fn parameters(self) -> usize {
        2 * self.has_ou() as usize + self.heavy_tailed() as usize
    }

    /// The Gaussian search this model starts from: White, Ou, or Auto (both).
    fn gaussian(self) -> NoiseModel {
        match self {
            NoiseModel::White | NoiseModel::Student => NoiseModel::White,
            NoiseModel::Ou | NoiseModel::OuStudent => NoiseModel::Ou,
            NoiseModel::Auto => NoiseModel::Auto,
        }
    }

    /// Whether `auto` keeps the OU term for a record of `n` samples (the BIC rule above).
    pub fn bic_prefers_ou(n: usize, cost_white: f64, cost_ou: f64) -> bool {
        cost_white - cost_ou > 2.0 * (n as f64).ln()
    }

    /// The cost `auto` compares: l_p plus ln n per hyperparameter beyond white noise.
    pub fn penalised(self, n: usize, cost: f64) -> f64 {
        cost + self.parameters() as f64 * (n as f64).ln()
    }
}

#[derive(Clone, Debug)]
pub struct Options {
    /// Stable-spline orders tried when `families` has the stable spline.
    pub orders: Vec<usize>,
    /// Kernel families tried; with several, the best by the likelihood with BIC's ln n per extra
    /// hyperparameter (docs/method.md section 13).
    pub families: Vec<Family>,
    pub method: Method,
    /// (lo, hi) for beta; `None`: from the record (BETA_LO_SPAN, BETA_HI_SPACING).
    pub beta_bounds: Option<(f64, f64)>,
    pub r_bounds: (f64, f64),
    /// Grid points in beta and in r for the starting points.
    pub grid: (usize, usize),
    /// Quasi-Newton runs per order, from the best distinct grid points.
    pub starts: usize,
    pub max_iter: usize,
    pub noise: NoiseModel,
    pub r_ou_bounds: (f64, f64),
    /// (lo, hi) for ell; `None`: from the record (ELL_LO_SPACING, ELL_HI_SPAN).
    pub ell_bounds: Option<(f64, f64)>,
    /// The lag grid of [`Method::Grid`] (default: from the record, see [`GridSpec`]).
    pub lag_grid: GridSpec,
    /// Above this many samples the search (and the Student-t fit) runs first on an evenly spaced
    /// subsample of this size, then on the record from there; None: [`COARSE_SAMPLES`]
    /// ([`COARSE_SAMPLES_DENSE`] on the dense path). The grid path has no subsample stage.
    pub subsample: Option<usize>,
}

impl Options {
    pub fn new(orders: Vec<usize>, method: Method) -> Self {
        Self {
            orders,
            families: vec![Family::StableSpline],
            method,
            beta_bounds: None,
            r_bounds: R_BOUNDS,
            grid: (6, 5),
            starts: 2,
            max_iter: 200,
            noise: NoiseModel::White,
            r_ou_bounds: R_OU_BOUNDS,
            ell_bounds: None,
            lag_grid: GridSpec::default(),
            subsample: None,
        }
    }

    /// The candidate priors: every order of the stable spline, the DC kernel once.
    pub fn candidates(&self) -> Result<Vec<Spec>> {
        if self.families.is_empty() {
            return Err(Error::Input("no kernel family to search; pass kernel \"ss\", \"dc\" or \"auto\"".into()));
        }
        let mut out = Vec::new();
        for &f in &self.families {
            match f {
                Family::StableSpline => {
                    if self.orders.is_empty() {
                        return Err(Error::Input("orders is empty; pass at least one kernel order, e.g. orders=(1, 2, 3)".into()));
                    }
                    out.extend(self.orders.iter().map(|&q| Spec::stable_spline(q)));
                }
                Family::DiagonalCorrelated => out.push(Spec::dc()),
            }
        }
        for s in &out {
            s.check()?;
        }
        Ok(out)
    }
}

/// Which bounds the optimum of one order touches.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AtBound {
    pub beta_lower: bool,
    pub beta_upper: bool,
    pub r_lower: bool,
    pub r_upper: bool,
    /// gamma / beta of the DC kernel (false for the stable spline).
    pub ratio_lower: bool,
    pub ratio_upper: bool,
    /// The OU hyperparameters (false for white noise).
    pub r_ou_lower: bool,
    pub r_ou_upper: bool,
    pub ell_lower: bool,
    pub ell_upper: bool,
}

/// The optimum for one candidate prior (a stable-spline order, or the DC kernel).
#[derive(Clone, Debug)]
pub struct OrderFit {
    pub family: Family,
    pub q: usize,
    pub beta: f64,
    /// gamma / beta of the DC kernel (0 for the stable spline).
    pub ratio: f64,
    /// r = rho / scale(O1) at the optimum.
    pub r: f64,
    /// Ou or White (never Auto): the noise model of this fit.
    pub noise: NoiseModel,
    /// r_ou = rho_ou / scale(O1) at the optimum (0 for white noise).
    pub r_ou: f64,
    /// OU correlation time ell in the units of t (0 for white noise).
    pub ell: f64,
    /// Profiled cost l_p: eq. 7 at (lam_hat, tau_hat).
    pub cost: f64,
    pub converged: bool,
    pub iterations: usize,
    pub evaluations: usize,
    pub at_bound: AtBound,
    pub grad_norm: f64,
}

impl OrderFit {
    pub fn spec(&self) -> Spec {
        Spec { family: self.family, order: self.q }
    }
    /// The kernel hyperparameters (beta[, gamma / beta]).
    pub fn theta(&self) -> Vec<f64> {
        match self.family {
            Family::StableSpline => vec![self.beta],
            Family::DiagonalCorrelated => vec![self.beta, self.ratio],
        }
    }
    /// The search vector of its own layout (with the OU pair when it has the OU term).
    fn x<const N: usize>(&self) -> [f64; N] {
        let mut x = [0.0; N];
        let ou = self.noise.has_ou().then_some([self.r_ou, self.ell]).into_iter().flatten();
        for (xi, v) in x.iter_mut().zip(self.theta().into_iter().chain([self.r]).chain(ou)) {
            *xi = v.ln();
        }
        x
    }
}

/// The identified hyperparameters and coefficients.
#[derive(Clone, Debug)]
pub struct Fit {
    pub family: Family,
    pub q: usize,
    pub lam: f64,
    pub beta: f64,
    /// gamma / beta of the DC kernel (0 for the stable spline).
    pub ratio: f64,
    pub tau: f64,
    pub rho: f64,
    /// eq. 7 at the optimum.
    pub neg_log_likelihood: f64,
    /// c* = (O + tau I)^-1 y (eq. 5), in the record's (sorted) order. For [`Method::Grid`]: the
    /// coefficients of the knot model, one per knot k_1..k_p (see [`Fit::model_support`]).
    pub c: Vec<f64>,
    pub beta_bounds: (f64, f64),
    pub r_bounds: (f64, f64),
    pub per_order: Vec<OrderFit>,
    pub method: Method,
    /// The noise model chosen (White or Ou; Auto resolved), as in `best().noise`.
    pub noise: NoiseModel,
    /// OU hyperparameters at the optimum, all 0 for white noise: r_ou = rho_ou / scale(O1),
    /// rho_ou = tau_ou / lam, tau_ou the variance of the OU noise (units of y^2), ell its
    /// correlation time (units of t).
    pub r_ou: f64,
    pub rho_ou: f64,
    pub tau_ou: f64,
    pub ell: f64,
    /// The best white-noise cost over the orders (`best().cost` when white is chosen).
    pub cost_white: f64,
    /// The lag-grid estimate, for [`Method::Grid`].
    pub grid: Option<GridFit>,
    /// With `Record::offset`: the offset's posterior mean (taken off y before `c`) and std, in
    /// the units of y (docs/method.md section 12); both 0 without.
    pub offset: f64,
    pub offset_std: f64,
    /// With Student-t noise ([`NoiseModel::heavy_tailed`]): the degrees of freedom nu and the
    /// weights w_i of the white noise (tau / w_i per sample, in the record's order); 0 and None
    /// for Gaussian noise.
    pub nu: f64,
    pub weights: Option<Vec<f64>>,
}

/// What the lag-grid path adds to a fit. The model is the paper's continuous-time model with the
/// structure of a unit step at 0 "sampled" at the knots: E[g(t) | y] = lam sum_j c_j K1(t, k_j)
/// (c = Fit::c), so every response of `response::Model` applies unchanged.
#[derive(Clone, Debug)]
pub struct GridFit {
    /// The knots used, 0 = k_0 < ... < k_p = L.
    pub grid: LagGrid,
    /// Posterior mean of the step response at k_1..k_p (`posterior.s_hat`) and beyond L.
    pub posterior: grid::Posterior,
}

impl GridFit {
    /// Predicted output (without baseline) for a step input at `at`, O((n' + m) p): the
    /// interpolated step response up to L, its exact posterior mean beyond (grid::predict).
    pub fn predict(&self, input: &Excitation, at: &[f64]) -> Result<Vec<f64>> {
        grid::predict(&self.grid, &self.posterior, input, at)
    }
}

impl Fit {
    pub fn best(&self) -> &OrderFit {
        self.per_order.iter().find(|o| o.q == self.q && o.family == self.family).expect("best order is among the candidates")
    }

    /// The identified kernel.
    pub fn kernel(&self) -> Result<AnyKernel<f64>> {
        self.best().spec().build(&self.best().theta())
    }

    /// Leave-one-out residuals of the fitted model on `rec` (the record it was fitted to),
    /// in the record's (sorted) order: see [`loo_residuals`].
    pub fn residuals(&self, rec: &Record) -> Result<Vec<f64>> {
        let k = self.kernel()?;
        let ou = self.noise.has_ou().then_some(Ou { var: Noise::Rho(self.rho_ou), ell: self.ell });
        let rec = rec.clone().with_weights(self.weights.clone())?;
        loo_residuals(self.method, &k, &rec, Noise::Rho(self.rho), ou)
    }

    /// The sample times and input that `response::Model` takes with `c`: the record's, or for
    /// the grid path the knots k_1..k_p and a unit step at 0.
    pub fn model_support(&self, rec: &Record) -> Result<(Vec<f64>, Excitation)> {
        Ok(match &self.grid {
            Some(g) => (g.grid.knots()[1..].to_vec(), Excitation::step(0.0, 1.0)?),
            None => (rec.t.clone(), rec.input.clone()),
        })
    }
}

/// The likelihood terms on the grid statistics when given (built once per record), else by
/// `method` on the record; the grid path has no OU term (see [`fit`]).
fn eval_terms<T: Real>(
    method: Method,
    k: &AnyKernel<T>,
    rec: &Record,
    st: Option<&grid::Stats>,
    noise: Noise<T>,
    ou: Option<Ou<T>>,
) -> Result<Terms<T>> {
    match (st, ou) {
        (Some(st), None) => grid_terms(k, st, noise, false).map(|(t, _)| t),
        (Some(_), Some(_)) => Err(Error::Input(OU_ON_GRID.into())),
        (None, ou) => terms_with(method, k, rec, noise, ou, Want::default()),
    }
}

/// Why this search has no coloured-noise term on the lag grid: its statistics fold the noise in as
/// rho I. The several-input search whitens them (search/miso.rs), for the stable spline; Python's
/// identify sends one input with noise "ou" there.
const OU_ON_GRID: &str = "the coloured (OU) noise term is not available on the lag-grid path (method grid) for this \
     kernel: the grid's OU term is fitted with the stable spline only; use kernel 'ss', noise 'white', or method \
     dense for a short record";

/// Profiled cost and gradient in x (see [`Layout`]: the kernel's log hyperparameters, ln r, and
/// with the OU term ln r_ou, ln ell); +inf where the matrix is numerically not positive definite
/// (never NaN). `st`: the grid statistics of `rec` for [`Method::Grid`].
fn objective<const N: usize>(
    method: Method,
    spec: Spec,
    rec: &Record,
    st: Option<&grid::Stats>,
    x: [f64; N],
    grad: bool,
) -> (f64, [f64; N]) {
    let p = x.map(f64::exp);
    let lay = Layout::of(spec.family, N);
    let eval = || -> Result<(f64, [f64; N])> {
        if grad {
            let v = |i: usize| Dual::<N>::var(p[i], i, p[i]);
            let theta: Vec<Dual<N>> = (0..lay.kernel).map(v).collect();
            let k = spec.build(&theta)?;
            let ou = lay.ou.then(|| Ou { var: Noise::Relative(v(lay.r_ou())), ell: v(lay.ell()) });
            let t = eval_terms(method, &k, rec, st, Noise::Relative(v(lay.r())), ou)?;
            let l = profiled(rec.len(), &t);
            Ok((l.v, l.d))
        } else {
            let k = spec.build(&p[..lay.kernel])?;
            let ou = lay.ou.then(|| Ou { var: Noise::Relative(p[lay.r_ou()]), ell: p[lay.ell()] });
            let t = eval_terms(method, &k, rec, st, Noise::Relative(p[lay.r()]), ou)?;
            Ok((profiled(rec.len(), &t), [0.0; N]))
        }
    };
    finite_or_inf(eval())
}

/// What the minimiser sees of a cost and gradient: +inf where either is not finite (never NaN).
pub(crate) fn finite_or_inf<const N: usize>(out: Result<(f64, [f64; N])>) -> (f64, [f64; N]) {
    match out {
        Ok((v, g)) if v.is_finite() && g.iter().all(|x| x.is_finite()) => (v, g),
        _ => (f64::INFINITY, [0.0; N]),
    }
}

pub(crate) struct Minimum<const N: usize> {
    pub(crate) x: [f64; N],
    pub(crate) f: f64,
    pub(crate) converged: bool,
    pub(crate) iterations: usize,
    pub(crate) evaluations: usize,
    pub(crate) grad_norm: f64,
}

fn project<const N: usize>(x: [f64; N], lo: [f64; N], hi: [f64; N]) -> [f64; N] {
    std::array::from_fn(|i| x[i].clamp(lo[i], hi[i]))
}

fn dot<const N: usize>(a: &[f64; N], b: &[f64; N]) -> f64 {
    (0..N).fold(0.0, |s, i| s + a[i] * b[i])
}

fn max_abs<const N: usize>(a: &[f64; N]) -> f64 {
    a.iter().fold(0.0, |m, v| m.max(v.abs()))
}

/// Free variables (not pinned at a bound by an outward gradient) and the gradient
/// projected on them.
fn projected_gradient<const N: usize>(x: [f64; N], g: [f64; N], lo: [f64; N], hi: [f64; N]) -> ([bool; N], [f64; N]) {
    let free: [bool; N] = std::array::from_fn(|i| !((x[i] <= lo[i] && g[i] > 0.0) || (x[i] >= hi[i] && g[i] < 0.0)));
    (free, std::array::from_fn(|i| if free[i] { g[i] } else { 0.0 }))
}

fn identity<const N: usize>() -> [[f64; N]; N] {
    std::array::from_fn(|i| std::array::from_fn(|j| if i == j { 1.0 } else { 0.0 }))
}

/// Projected BFGS on an N-D box. `f(x, true)` returns value and gradient,
/// `f(x, false)` the value only: line-search trials skip the gradient, which
/// on the dense path costs an O(n^3) inverse.
pub(crate) fn minimize<const N: usize>(
    f: impl Fn([f64; N], bool) -> (f64, [f64; N]),
    x0: [f64; N],
    lo: [f64; N],
    hi: [f64; N],
    max_iter: usize,
) -> Minimum<N> {
    let mut x = project(x0, lo, hi);
    let (mut fx, mut g) = f(x, true);
    let mut evals = 1;
    let mut h = identity::<N>();
    let mut converged = false;
    let mut pg_norm = f64::INFINITY;
    let mut it = 0;
    while it < max_iter && fx.is_finite() {
        it += 1;
        let (free, pg) = projected_gradient(x, g, lo, hi);
        pg_norm = max_abs(&pg);
        if pg_norm <= 1e-7 * (1.0 + fx.abs()) {
            converged = true;
            break;
        }
        let mut d: [f64; N] = std::array::from_fn(|i| if free[i] { -dot(&h[i], &pg) } else { 0.0 });
        if dot(&d, &g) >= 0.0 {
            h = identity::<N>();
            d = pg.map(|v| -v);
        }
        // Cap the step at a factor e^3 in any hyperparameter.
        let dn = max_abs(&d);
        if dn > 3.0 {
            d = d.map(|v| v * 3.0 / dn);
        }
        let mut t = 1.0;
        let mut accepted = None;
        for _ in 0..40 {
            let xn = project(std::array::from_fn(|i| x[i] + t * d[i]), lo, hi);
            let (fn_, _) = f(xn, false);
            evals += 1;
            let decrease = dot(&g, &std::array::from_fn(|i| xn[i] - x[i]));
            if fn_.is_finite() && fn_ <= fx + 1e-4 * decrease {
                let (fg, gn) = f(xn, true);
                evals += 1;
                if fg.is_finite() {
                    accepted = Some((xn, fg, gn));
                }
                break;
            }
            // This step already predicts a gain at the resolution of l (1e-12 (1 + |l|)): values judge
            // neither it nor a shorter one ([`newton`] stops one halving later, at max(|l_p|, n)
            // scale). Measured, lag grid, P3, PRBS, 10^5 samples, q = 3: 40 trials for the last search.
            if fn_.is_finite() && -decrease <= FLAT_DECREASE * (1.0 + fx.abs()) {
                break;
            }
            t *= 0.5;
        }
        let Some((xn, fn_, gn)) = accepted else {
            // No decrease along a descent direction: at a minimum to working precision.
            converged = pg_norm <= 1e-3 * (1.0 + fx.abs());
            break;
        };
        let s: [f64; N] = std::array::from_fn(|i| xn[i] - x[i]);
        let yv: [f64; N] = std::array::from_fn(|i| gn[i] - g[i]);
        let sy = dot(&s, &yv);
        let small_step = max_abs(&s) < 1e-10;
        let small_change = (fx - fn_).abs() <= 1e-14 * (1.0 + fx.abs());
        x = xn;
        fx = fn_;
        g = gn;
        if small_step || small_change {
            let (_, pg) = projected_gradient(x, g, lo, hi);
            pg_norm = max_abs(&pg);
            converged = pg_norm <= 1e-3 * (1.0 + fx.abs());
            break;
        }
        if sy > 1e-12 * dot(&s, &s).sqrt() * dot(&yv, &yv).sqrt() {
            // BFGS update of the inverse Hessian: H <- (I - rho s y') H (I - rho y s') + rho s s'.
            let rho = 1.0 / sy;
            let hy: [f64; N] = std::array::from_fn(|i| dot(&h[i], &yv));
            let yhy = dot(&yv, &hy);
            for i in 0..N {
                for j in 0..N {
                    h[i][j] += -rho * (hy[i] * s[j] + s[i] * hy[j]) + (rho * rho * yhy + rho) * s[i] * s[j];
                }
            }
        }
    }
    Minimum { x, f: fx, converged, iterations: it, evaluations: evals, grad_norm: pg_norm }
}

/// Geometric grid of `k` points on [lo, hi] in log space.
pub(crate) fn grid(lo: f64, hi: f64, k: usize) -> Vec<f64> {
    if k <= 1 {
        return vec![0.5 * (lo + hi)];
    }
    (0..k).map(|i| lo + (hi - lo) * i as f64 / (k - 1) as f64).collect()
}

fn check_options(opts: &Options, rec: &Record) -> Result<((f64, f64), (f64, f64))> {
    let beta_bounds = match opts.beta_bounds {
        Some(b) => b,
        None => (BETA_LO_SPAN / rec.span(), BETA_HI_SPACING / rec.median_spacing()),
    };
    check_box("beta_bounds", beta_bounds)?;
    check_box("r_bounds", opts.r_bounds)?;
    if opts.subsample.is_some_and(|m| m < MIN_SUBSAMPLE) {
        return Err(Error::Input(format!("subsample must be at least {MIN_SUBSAMPLE} samples (or None for the default)")));
    }
    Ok((beta_bounds, opts.r_bounds))
}

/// A search box: 0 < lo < hi < inf.
pub(crate) fn check_box(name: &str, (lo, hi): (f64, f64)) -> Result<()> {
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
        return Err(Error::Input(format!("{name} must satisfy 0 < lo < hi < inf, got ({lo}, {hi})")));
    }
    Ok(())
}

/// The OU search box: the white one of `NW` entries, then (ln r_ou, ln ell).
fn ou_box<const NW: usize, const NO: usize>(opts: &Options, rec: &Record, lo: [f64; NW], hi: [f64; NW]) -> Result<([f64; NO], [f64; NO])> {
    let ell_bounds = match opts.ell_bounds {
        Some(b) => b,
        None => (ELL_LO_SPACING * rec.median_spacing(), ELL_HI_SPAN * rec.span()),
    };
    check_box("r_ou_bounds", opts.r_ou_bounds)?;
    check_box("ell_bounds", ell_bounds)?;
    let (r_ou, ell) = (opts.r_ou_bounds, ell_bounds);
    let extend = |w: [f64; NW], a: f64, b: f64| std::array::from_fn(|i| if i < NW { w[i] } else if i == NW { a } else { b });
    Ok((extend(lo, r_ou.0.ln(), ell.0.ln()), extend(hi, r_ou.1.ln(), ell.1.ln())))
}

/// Above this many samples the search runs first on an evenly spaced subsample of this size.
pub const COARSE_SAMPLES: usize = 20_000;
/// On the lag grid (one input or several), the search's first stage runs on that subsample with
/// coarser lag grids ([`GridSpec::coarser`]) when those have at most this fraction of the record's
/// knots. An evaluation costs O(p^3) whatever n, so the coarse search then costs at most half as
/// much, and the record's own runs (one per order) start near their optimum. Measured, 10^6 samples,
/// an input and the free-response channel (568 knots; 210 on the subsample): the search from 8.2 s
/// to 0.7 s + 1.8-2.5 s; -2 log L within 0.04 nats of the one-stage search's on four of five records
/// and 0.8 lower on the fifth (docs/method.md 3.6).
pub const COARSE_KNOTS: f64 = 0.8;
/// The same for the dense path, whose evaluations cost O(n^3).
pub const COARSE_SAMPLES_DENSE: usize = 500;
/// The least [`Options::subsample`]: a start grid's optimum on fewer samples says little of the record's.
pub const MIN_SUBSAMPLE: usize = 100;

/// Starting points: the best distinct points of a log grid, per candidate (one family).
fn starts<const N: usize>(
    rec: &Record,
    st: Option<&grid::Stats>,
    opts: &Options,
    specs: &[Spec],
    lo: [f64; N],
    hi: [f64; N],
) -> Result<Vec<(Spec, [f64; N])>> {
    let lay = Layout::of(specs[0].family, N);
    let axes: Vec<Vec<f64>> = (0..N)
        .map(|i| match i {
            0 => grid(lo[0], hi[0], opts.grid.0),
            i if i == lay.r() => grid(lo[i], hi[i], opts.grid.1),
            _ => RATIO_STARTS.iter().map(|r| r.ln().clamp(lo[i], hi[i])).collect(),
        })
        .collect();
    let mut points: Vec<(Spec, [f64; N])> = Vec::new();
    for &spec in specs {
        let mut idx = [0usize; N];
        loop {
            points.push((spec, std::array::from_fn(|i| axes[i][idx[i]])));
            let Some(i) = (0..N).find(|&i| idx[i] + 1 < axes[i].len()) else { break };
            idx[i] += 1;
            idx[..i].fill(0);
        }
    }
    best_points(rec, st, opts, specs, &points)
}

/// r_ou of the OU starting grid: noise-to-signal variance ratios from 1e-4 to 1.
const OU_START_R: (f64, f64) = (1e-4, 1.0);

/// OU starting points: each candidate's white optimum with r_ou and ell on a log grid
/// (OU_GRID points over OU_START_R and the ell box), and with r_ou at its lower bound (the
/// white optimum itself, to working precision: the OU search then never ends above white).
fn starts_ou<const NW: usize, const NO: usize>(
    rec: &Record,
    opts: &Options,
    specs: &[Spec],
    white: &[OrderFit],
    lo: [f64; NO],
    hi: [f64; NO],
) -> Result<Vec<(Spec, [f64; NO])>> {
    let rgrid = grid(OU_START_R.0.ln().max(lo[NW]), OU_START_R.1.ln().min(hi[NW]), OU_GRID.1);
    let egrid = grid(lo[NW + 1], hi[NW + 1], OU_GRID.0);
    let at = |w: &OrderFit, r: f64, e: f64| -> [f64; NO] {
        let xw: [f64; NW] = w.x();
        std::array::from_fn(|i| if i < NW { xw[i] } else if i == NW { r } else { e })
    };
    let mut points = Vec::new();
    for w in white {
        for &e in &egrid {
            points.extend(rgrid.iter().map(|&r| (w.spec(), at(w, r, e))));
        }
        points.push((w.spec(), at(w, lo[NW], egrid[egrid.len() / 2])));
    }
    best_points(rec, None, opts, specs, &points)
}

/// The best `opts.starts` finite points of each candidate.
fn best_points<const N: usize>(
    rec: &Record,
    st: Option<&grid::Stats>,
    opts: &Options,
    specs: &[Spec],
    points: &[(Spec, [f64; N])],
) -> Result<Vec<(Spec, [f64; N])>> {
    best_starts(points, specs, opts.starts, |q, x| objective(opts.method, q, rec, st, x, false).0)
}

/// The `starts` lowest finite points of `cost` for each candidate key (a kernel spec, or a MISO
/// order), evaluated in parallel: where every search, one input or several, begins.
pub(crate) fn best_starts<K: Copy + PartialEq + Sync, const N: usize>(
    points: &[(K, [f64; N])],
    keys: &[K],
    starts: usize,
    cost: impl Fn(K, [f64; N]) -> f64 + Sync,
) -> Result<Vec<(K, [f64; N])>> {
    let values: Vec<f64> = points.par_iter().map(|&(q, x)| cost(q, x)).collect();
    let mut runs = Vec::new();
    for &q in keys {
        let mut cand: Vec<(f64, [f64; N])> = points
            .iter()
            .zip(&values)
            .filter(|((pq, _), v)| *pq == q && v.is_finite())
            .map(|((_, x), &v)| (v, *x))
            .collect();
        cand.sort_by(|a, b| a.0.total_cmp(&b.0));
        runs.extend(cand.into_iter().take(starts.max(1)).map(|(_, x)| (q, x)));
    }
    if runs.is_empty() {
        return Err(Error::Numerical(
            "the likelihood is not finite anywhere on the search grid: the output kernel is numerically singular \
             for every hyperparameter tried (check for a constant or degenerate record)"
                .into(),
        ));
    }
    Ok(runs)
}

/// Quasi-Newton from each start, in parallel.
fn descend<const N: usize>(
    rec: &Record,
    st: Option<&grid::Stats>,
    opts: &Options,
    runs: &[(Spec, [f64; N])],
    lo: [f64; N],
    hi: [f64; N],
) -> Vec<(Spec, Minimum<N>)> {
    runs.par_iter()
        .map(|&(q, x0)| (q, minimize(|x, grad| objective(opts.method, q, rec, st, x, grad), x0, lo, hi, opts.max_iter)))
        .collect()
}

/// The lowest finite minimum of candidate `q` (a kernel spec, or a MISO order).
pub(crate) fn best_of<K: PartialEq, const N: usize>(minima: &[(K, Minimum<N>)], q: K) -> Option<&Minimum<N>> {
    minima.iter().filter(|(mq, m)| *mq == q && m.f.is_finite()).map(|(_, m)| m).min_by(|a, b| a.f.total_cmp(&b.f))
}

/// Identify (q, lam, beta, tau) and c for a record (method.md section 3): each kernel family
/// searched in its own layout, then the best candidate by the cost with BIC's ln n per
/// hyperparameter beyond the stable spline's one (docs/method.md section 13).
pub fn fit(rec: &Record, opts: &Options) -> Result<Fit> {
    let (beta_bounds, r_bounds) = check_options(opts, rec)?;
    let specs = opts.candidates()?;
    if opts.method == Method::Dense {
        crate::likelihood::dense::check_size(rec.len(), &rec.input)?;
    }
    if opts.method == Method::Grid && opts.noise == NoiseModel::OuStudent {
        return Err(Error::Input(OU_STUDENT_ON_GRID.into()));
    }
    if opts.method == Method::Grid && opts.noise.has_ou() {
        return Err(Error::Input(OU_ON_GRID.into()));
    }
    // The grid statistics are built once; evaluations on them cost O(p^3) whatever n, so the grid
    // path's subsample stage is on coarser grids (Search::family). Its Student-t stage reweights
    // them (one pass over the data per reweighting, Search::reweight).
    let st = match opts.method {
        Method::Grid => Some(grid::Stats::new(rec, &opts.lag_grid.build(rec)?)?),
        _ => None,
    };
    let st = st.as_ref();
    let coarse_n = match opts.method {
        Method::Dense => opts.subsample.unwrap_or(COARSE_SAMPLES_DENSE),
        Method::Structured | Method::Grid => opts.subsample.unwrap_or(COARSE_SAMPLES),
    };
    let search = Search { rec, opts, st, coarse_n, max_reweight: crate::noise::student::MAX_REWEIGHT, steps: crate::noise::student::REWEIGHT_STEPS, cost_stall: 0.0, beta_bounds, r_bounds };
    let mut found: Vec<FamilyFit> = Vec::new();
    for &family in &opts.families {
        let fam: Vec<Spec> = specs.iter().copied().filter(|s| s.family == family).collect();
        let out = match family {
            Family::StableSpline => search.family::<2, 4>(&fam),
            Family::DiagonalCorrelated => search.family::<3, 5>(&fam),
        };
        match out {
            Ok(f) => found.push(f),
            // with several families, one that reaches no finite likelihood leaves the others
            Err(e) if opts.families.len() == 1 => return Err(e),
            Err(_) => {}
        }
    }
    let penalty = |b: &OrderFit| b.cost + (b.family.parameters() - 1) as f64 * (rec.len() as f64).ln();
    let FamilyFit { mut per_order, mut best, ou, whites } = found
        .into_iter()
        .min_by(|a, b| penalty(&a.best).total_cmp(&penalty(&b.best)))
        .ok_or_else(|| Error::Convergence("no kernel reached a finite likelihood".into()))?;
    let white = best_order(&whites)?;
    let cost_white = white.cost;
    // Heavy tails for the chosen prior.
    let heavy = search.heavy(&best, &white, ou.as_ref(), &whites)?;
    let Some(per) = heavy else {
        return finish(rec, st, opts.method, &best, per_order, beta_bounds, r_bounds, cost_white);
    };
    let n = rec.len();
    let (b, Reweighted { weighted, st: wst }, nu) = lowest(&per, |f| f.0.noise.penalised(n, f.0.cost))?;
    per_order = per.into_iter().map(|f| f.0).collect();
    best = b;
    let mut fit = finish(&weighted, wst.as_ref(), opts.method, &best, per_order, beta_bounds, r_bounds, cost_white)?;
    // finish's cost is the weighted Gaussian's; the model's is the t model's (student::cost).
    fit.neg_log_likelihood = best.cost;
    fit.nu = nu;
    Ok(fit)
}

/// One kernel family's search: every candidate's optimum (`per_order`, of the noise model
/// chosen), the best, and the best of the white and OU searches (None when it did not run).
struct FamilyFit {
    per_order: Vec<OrderFit>,
    best: OrderFit,
    ou: Option<OrderFit>,
    /// Every candidate's white optimum (the best of them: the white one).
    whites: Vec<OrderFit>,
}

/// Why the lag-grid path has no Student-t noise with the OU term: the OU term on the grid is the
/// several-input search's, whose statistics are unweighted.
pub(crate) const OU_STUDENT_ON_GRID: &str = "Student-t noise with the OU term (noise ou+student) is not available on the lag-grid path \
     (method grid); use noise student (or auto), or method structured or dense (step and impulse inputs)";

/// How [`Search::reweight`] starts.
enum Start {
    /// The weights from the candidate's residuals on the record.
    Residuals,
    /// These weights (a fit's own, of this record).
    Weights(Vec<f64>),
    /// The weights from the residuals on the record weighted with these: a long record's subsample
    /// weights, 1 elsewhere (as first weights, every sample the subsample left out would count as a
    /// unit residual and the first pass would be spent).
    Weighted(Vec<f64>),
    /// Another candidate's fixed point on this record, as first weights with their statistics: a
    /// long record's other candidates start from the lead's (the weights mark the same glitches
    /// whatever the order), so their first pass needs no pass over the data.
    Fixed(Reweighted),
}

/// A Student-t fit's record: the record weighted as the fit left it, with its lag-grid statistics
/// (None off the grid).
#[derive(Clone)]
struct Reweighted {
    weighted: Record,
    st: Option<grid::Stats>,
}

/// What [`Search::dispatch`] runs for a candidate in its layout.
enum Step {
    /// The leave-one-out z^2 of the screen.
    Residuals,
    /// The Student-t fit by reweighting, walking these nu (student::walk), from this start.
    Reweight(Vec<f64>, Start),
    /// The OU search from a white optimum (on this search's record).
    Ou,
}

/// What one likelihood pass gives the E step and the screen ([`Search::posterior_pass`]).
struct PosteriorPass {
    alpha: Vec<f64>,
    inv_diag: Vec<f64>,
    lam: f64,
    cost: f64,
    rho: f64,
}

struct Stepped {
    u: Vec<f64>,
    fit: Option<(OrderFit, Reweighted, f64)>,
}

/// One record's search, shared by the kernel families.
struct Search<'a> {
    rec: &'a Record,
    opts: &'a Options,
    st: Option<&'a grid::Stats>,
    coarse_n: usize,
    /// Reweightings per nu of the Student-t fit (student::MAX_REWEIGHT; fewer on a long record's
    /// full pass, which starts from its subsample's fixed point).
    max_reweight: usize,
    /// Newton steps per reweighting (student::REWEIGHT_STEPS; one on that full pass).
    steps: usize,
    /// A reweighting also stops when the weighted cost changes by less than this relative to
    /// max(|l_p|, n): 0 (weights only), student::COST_STALL on that full pass.
    cost_stall: f64,
    beta_bounds: (f64, f64),
    r_bounds: (f64, f64),
}

impl Search<'_> {
    /// The lag grid's statistics of `rec` (a subsample, or reweighted) on this search's grid; None
    /// off the grid.
    fn stats_of(&self, rec: &Record) -> Result<Option<grid::Stats>> {
        self.st.map(|st| grid::Stats::new(rec, st.grid())).transpose()
    }

    /// The white search box of a family with `NW` entries (see [`Layout`]).
    fn white_box<const NW: usize>(&self) -> ([f64; NW], [f64; NW]) {
        let (b, r) = (self.beta_bounds, self.r_bounds);
        let at = |i: usize, lo: bool| -> f64 {
            let (l, h) = match i {
                0 => b,
                i if i == NW - 1 => r,
                _ => RATIO_BOUNDS,
            };
            if lo { l.ln() } else { h.ln() }
        };
        (std::array::from_fn(|i| at(i, true)), std::array::from_fn(|i| at(i, false)))
    }

    /// The candidates of one family (NW: its white layout's length, NO = NW + 2 with the OU term):
    /// every candidate's optimum, the best, and the best white cost.
    fn family<const NW: usize, const NO: usize>(&self, specs: &[Spec]) -> Result<FamilyFit> {
        let (rec, opts, st, coarse_n) = (self.rec, self.opts, self.st, self.coarse_n);
        let (lo, hi) = self.white_box::<NW>();
        let each = |minima: &[(Spec, Minimum<NW>)]| -> Vec<(Spec, [f64; NW])> {
            specs.iter().filter_map(|&q| best_of(minima, q).map(|m| (q, m.x))).collect()
        };
        let one_stage = || -> Result<Vec<(Spec, Minimum<NW>)>> { Ok(descend(rec, st, opts, &starts(rec, st, opts, specs, lo, hi)?, lo, hi)) };
        let minima = match st {
            _ if rec.len() <= coarse_n => one_stage()?,
            // The lag grid on a long record: the statistics of a subsample on coarser grids, when those
            // have at most COARSE_KNOTS of the record's knots (else, or when the subsample cannot hold
            // them, the search on the record's); the search there, then one BFGS run per candidate on
            // the record from its coarse optimum (as for several inputs, miso.rs).
            Some(full) => {
                let coarse = rec.subsample(coarse_n);
                let cst = opts.lag_grid.coarser().build(&coarse).and_then(|g| grid::Stats::new(&coarse, &g)).ok();
                match cst.filter(|c| c.p() as f64 <= COARSE_KNOTS * full.p() as f64) {
                    Some(cst) => {
                        let coarse_minima = descend(&coarse, Some(&cst), opts, &starts(&coarse, Some(&cst), opts, specs, lo, hi)?, lo, hi);
                        descend(rec, st, opts, &each(&coarse_minima), lo, hi)
                    }
                    None => one_stage()?,
                }
            }
            // Long record: search on an evenly spaced subsample, then Newton on the full
            // record from each candidate's coarse optimum (a few full-data evaluations).
            None => {
                let coarse = rec.subsample(coarse_n);
                let runs = starts(&coarse, None, opts, specs, lo, hi)?;
                let coarse_minima = descend(&coarse, None, opts, &runs, lo, hi);
                refine(rec, opts, &each(&coarse_minima), lo, hi)
            }
        };
        let mut per_order = order_fits(specs, &minima, lo, hi);
        let whites = per_order.clone();
        let white = best_order(&per_order)?;
        let (mut best, mut ou_best) = (white.clone(), None);
        // The grid path has white noise only: "auto" keeps it, "ou" was refused above.
        let gauss = opts.noise.gaussian();
        if gauss != NoiseModel::White && st.is_none() {
            let (lo_ou, hi_ou) = ou_box::<NW, NO>(opts, rec, lo, hi)?;
            let ou = self.ou::<NW, NO>(specs, &per_order, lo_ou, hi_ou).and_then(|p| best_order(&p).map(|b| (p, b)));
            match ou {
                Ok((p, b)) => {
                    if gauss == NoiseModel::Ou || NoiseModel::bic_prefers_ou(rec.len(), white.cost, b.cost) {
                        per_order = p;
                        best = b.clone();
                    }
                    ou_best = Some(b);
                }
                Err(e) if gauss == NoiseModel::Ou => return Err(e),
                // auto: white noise stays when no OU optimum is finite
                Err(_) => {}
            }
        }
        Ok(FamilyFit { per_order, best, ou: ou_best, whites })
    }

    /// The search box of a candidate's layout: white, or with the OU pair.
    fn layout_box<const NW: usize, const N: usize>(&self) -> Result<([f64; N], [f64; N])> {
        let (lo, hi) = self.white_box::<NW>();
        if N == NW {
            return Ok((std::array::from_fn(|i| lo[i]), std::array::from_fn(|i| hi[i])));
        }
        ou_box::<NW, N>(self.opts, self.rec, lo, hi)
    }

    /// The Student-t model of the chosen prior (method.md section 14): forced by the noise model,
    /// or under "auto" when the Gaussian optimum `best` leaves a sample it does not expect, from
    /// the white optimum and (when searched) the OU one, kept when its penalised cost is lower.
    /// The weighted record and nu with it.
    fn heavy(&self, best: &OrderFit, white: &OrderFit, ou: Option<&OrderFit>, whites: &[OrderFit]) -> Result<Option<Vec<(OrderFit, Reweighted, f64)>>> {
        let (rec, noise) = (self.rec, self.opts.noise);
        let n = rec.len();
        let auto = noise == NoiseModel::Auto;
        if !auto && !noise.heavy_tailed() {
            return Ok(None);
        }
        let long = n > self.coarse_n;
        // The samples a Gaussian optimum (white or OU) does not expect, by their leave-one-out
        // residuals: the screen of "auto" (the posterior mean follows a glitch part of the way; an OU
        // term can absorb one that white noise shows), and what a long record's subsample keeps.
        let mut flagged: Vec<usize> = Vec::new();
        if auto || long {
            let threshold = crate::noise::student::screen_threshold(n);
            for f in std::iter::once(white).chain(ou) {
                let z2 = self.dispatch(f, Step::Residuals)?.u;
                flagged.extend(z2.iter().enumerate().filter(|(_, &z)| z > threshold).map(|(i, _)| i));
            }
            flagged.sort_unstable();
            flagged.dedup();
            if auto && flagged.is_empty() {
                return Ok(None);
            }
        }
        let per = if long {
            // A long record: every candidate, nu and the OU term on the evenly spaced subsample and the
            // flagged samples, then each candidate once more on the full record from there.
            let m = self.coarse_n;
            let mut idx: Vec<usize> = (0..m).map(|j| j * (n - 1) / (m - 1)).chain(flagged).collect();
            idx.sort_unstable();
            idx.dedup();
            let sub_rec = rec.subset(&idx);
            let sub_st = self.stats_of(&sub_rec)?;
            let sub = Search { rec: &sub_rec, st: sub_st.as_ref(), coarse_n: usize::MAX, ..*self };
            let full = Search { max_reweight: crate::noise::student::FULL_REWEIGHT, steps: 1, cost_stall: crate::noise::student::COST_STALL, ..*self };
            let fits = sub.heavy_fits(white, ou, whites)?;
            // the subsample's weights where it has them (every flagged sample), 1 elsewhere, to start
            let start = |sub_fit: &Reweighted| {
                let mut w = vec![1.0; n];
                for (&i, &wi) in idx.iter().zip(sub_fit.weighted.weights.iter().flatten()) {
                    w[i] = wi;
                }
                Start::Weighted(w)
            };
            // nu is chosen on the full record: the subsample keeps every flagged sample, so it holds a
            // larger share of outliers than the record and its nu is too small (measured: 8 against 16
            // on 6 x 10^4 samples, 16 against 32 at 10^6; the t cost 465 and 3077 above the full
            // search's). The candidate of lowest cost on the subsample walks nu up from the
            // subsample's on the full record (student::walk_from); the others then take its nu, in
            // parallel (each reweighting's Newton step is mostly one sweep at a time), from the lead's
            // fixed point (measured at 10^6 samples: 6 passes each from their subsample weights).
            let penalised = |f: &(OrderFit, Reweighted, f64)| f.0.noise.penalised(sub_rec.len(), f.0.cost);
            let lead = (0..fits.len()).min_by(|&a, &b| penalised(&fits[a]).total_cmp(&penalised(&fits[b])));
            let mut lead_run = lead.map(|l| {
                let (f, weighted, nu) = &fits[l];
                full.dispatch(f, Step::Reweight(crate::noise::student::walk_from(*nu), start(weighted)))
            });
            let lead_fit = lead_run.as_ref().and_then(|r| r.as_ref().ok()).and_then(|r| r.fit.as_ref());
            let nu_full = lead_fit.map(|f| f.2);
            // From the lead's weights a candidate's hyperparameters start far from their optimum
            // there, while the weights are close to its fixed point: each pass takes the full Newton
            // steps (one step a pass stopped beta 2.5e-4 short on tests/student.rs's record).
            let from_lead = Search { steps: crate::noise::student::REWEIGHT_STEPS, ..full };
            let others: Vec<Option<Result<Stepped>>> = fits
                .par_iter()
                .enumerate()
                .map(|(i, (f, sub_fit, nu))| {
                    (Some(i) != lead).then(|| {
                        let step = |from| Step::Reweight(vec![nu_full.unwrap_or(*nu)], from);
                        match lead_fit {
                            Some(l) => from_lead.dispatch(f, step(Start::Fixed(l.1.clone()))),
                            None => full.dispatch(f, step(start(sub_fit))),
                        }
                    })
                })
                .collect();
            // in the candidates' order
            let runs = others.into_iter().map(|r| r.or_else(|| lead_run.take()).expect("the lead's run fills its place"));
            let mut per = Vec::new();
            for run in runs {
                match run {
                    Ok(r) => per.extend(r.fit),
                    Err(e) if !auto => return Err(e),
                    Err(_) => {}
                }
            }
            per
        } else {
            self.heavy_fits(white, ou, whites)?
        };
        if per.is_empty() {
            return if auto { Ok(None) } else { Err(Error::Convergence("the Student-t fit reached no finite likelihood".into())) };
        }
        let top = per.iter().map(|f| f.0.noise.penalised(n, f.0.cost)).fold(f64::INFINITY, f64::min);
        let keep = !auto || top < best.noise.penalised(n, best.cost);
        Ok(keep.then_some(per))
    }

    /// The Student-t fit of every candidate (the better of it with and without the OU term under
    /// "auto"), with its weighted record and nu.
    fn heavy_fits(&self, white: &OrderFit, ou: Option<&OrderFit>, whites: &[OrderFit]) -> Result<Vec<(OrderFit, Reweighted, f64)>> {
        let (rec, noise) = (self.rec, self.opts.noise);
        let n = rec.len();
        let auto = noise == NoiseModel::Auto;
        let with_ou = noise != NoiseModel::Student && (ou.is_some() || noise == NoiseModel::OuStudent);
        let penalised = |f: &(OrderFit, Reweighted, f64)| f.0.noise.penalised(n, f.0.cost);
        // Every candidate, each from its white optimum: Student-t white noise by reweighting; with
        // the OU term, the OU search (its grid of starts) on the record weighted as that fit left it,
        // then reweighting from there. From the Gaussian OU optimum instead, the OU term keeps the
        // glitches it absorbed (measured on the raw TCLab file). nu is searched on the grid for the
        // best Gaussian candidate (white, and OU's for the OU term), and the other candidates are
        // refitted at that nu (a sixth of the cost; their costs still compare), Student-t white noise
        // from the lead's fixed point (its weights mark the glitches whatever the order).
        let first = |lead: Spec| -> Vec<&OrderFit> {
            let mut v: Vec<&OrderFit> = whites.iter().collect();
            v.sort_by_key(|w| w.spec() != lead);
            v
        };
        let mut students: Vec<(OrderFit, Reweighted, f64)> = Vec::new();
        let student = |w: &OrderFit, lead: Option<&(OrderFit, Reweighted, f64)>| {
            let step = match lead {
                None => Step::Reweight(crate::noise::student::walk(None), Start::Residuals),
                Some(l) => Step::Reweight(vec![l.2], Start::Fixed(l.1.clone())),
            };
            self.dispatch(w, step).and_then(|r| {
                r.fit.map(Some).ok_or_else(|| Error::Convergence("the Student-t fit reached no finite likelihood".into()))
            })
        };
        for f in at_shared_nu(&first(white.spec()), student) {
            match f {
                Ok(f) => students.extend(f),
                Err(e) if !auto => return Err(e),
                Err(_) => {}
            }
        }
        let mut with_ous: Vec<(OrderFit, Reweighted, f64)> = Vec::new();
        if with_ou {
            // the candidates with a Student-t fit, each searched for the OU term on the record as it left it
            let cands: Vec<&OrderFit> = first(ou.map_or(white.spec(), |o| o.spec()))
                .into_iter()
                .filter(|w| students.iter().any(|s| s.0.spec() == w.spec()))
                .collect();
            let with_ou_fit = |w: &OrderFit, lead: Option<&(OrderFit, Reweighted, f64)>| {
                let nu = lead.map(|l| l.2);
                let student = students.iter().find(|s| s.0.spec() == w.spec()).expect("a candidate with a Student-t fit");
                let sub = Search { rec: &student.1.weighted, ..*self };
                sub.dispatch(w, Step::Ou).and_then(|o| {
                    let (o, _, _) = o.fit.ok_or_else(|| Error::Convergence("the OU search reached no finite likelihood".into()))?;
                    Ok(self.dispatch(&o, Step::Reweight(crate::noise::student::walk(nu), student.1.weighted.weights.clone().map_or(Start::Residuals, Start::Weights)))?.fit)
                })
            };
            for f in at_shared_nu(&cands, with_ou_fit) {
                match f {
                    Ok(f) => with_ous.extend(f),
                    Err(e) if noise == NoiseModel::OuStudent => return Err(e),
                    Err(_) => {}
                }
            }
        }
        if noise == NoiseModel::OuStudent {
            students.clear();
        }
        let mut per: Vec<(OrderFit, Reweighted, f64)> = Vec::new();
        for w in whites {
            let of_spec = students.iter().chain(&with_ous).filter(|f| f.0.spec() == w.spec());
            per.extend(of_spec.min_by(|a, b| penalised(a).total_cmp(&penalised(b))).cloned());
        }
        Ok(per)
    }

    fn dispatch(&self, f: &OrderFit, step: Step) -> Result<Stepped> {
        match (f.family, f.noise.has_ou()) {
            (Family::StableSpline, false) => self.step::<2, 2, 4>(f, step),
            (Family::StableSpline, true) => self.step::<2, 4, 4>(f, step),
            (Family::DiagonalCorrelated, false) => self.step::<3, 3, 5>(f, step),
            (Family::DiagonalCorrelated, true) => self.step::<3, 5, 5>(f, step),
        }
    }

    /// `step` in the layout of length N (NW white, NO with the OU pair).
    fn step<const NW: usize, const N: usize, const NO: usize>(&self, f: &OrderFit, step: Step) -> Result<Stepped> {
        let x: [f64; N] = f.x();
        Ok(match step {
            Step::Residuals => Stepped { u: self.loo_standardised(f.spec(), x)?, fit: None },
            Step::Reweight(nus, start) => {
                let (lo, hi) = self.layout_box::<NW, N>()?;
                Stepped { u: Vec::new(), fit: Some(self.reweight(f, x, lo, hi, start, nus)?) }
            }
            Step::Ou => {
                let (lo, hi) = self.white_box::<NW>();
                let (lo_ou, hi_ou) = ou_box::<NW, NO>(self.opts, self.rec, lo, hi)?;
                let ou = best_order(&self.ou::<NW, NO>(&[f.spec()], std::slice::from_ref(f), lo_ou, hi_ou)?)?;
                Stepped { u: Vec::new(), fit: Some((ou, Reweighted { weighted: self.rec.clone(), st: None }, 0.0)) }
            }
        })
    }

    /// z_i^2 = e_i^2 / var(e_i) of the leave-one-out residuals e_i at x on the record (offset at its
    /// posterior mean): e_i = alpha1_i / [Sigma1^-1]_ii, var(e_i) = lam / [Sigma1^-1]_ii, so z_i^2 = alpha1_i^2 / (lam [Sigma1^-1]_ii), N(0, 1)^2 under the model.
    /// For the screen (student::screen_threshold): on the lag grid, a sample certified below the
    /// threshold gets an upper bound of its z_i^2 (grid::noise_posterior).
    fn loo_standardised<const N: usize>(&self, spec: Spec, x: [f64; N]) -> Result<Vec<f64>> {
        let screen = crate::noise::student::screen_threshold(self.rec.len());
        let p = self.posterior_pass(spec, x, self.rec, self.st, Some(screen))?;
        let z2: Vec<f64> = p.alpha.iter().zip(&p.inv_diag).map(|(a, d)| a * a / (d * p.lam)).collect();
        if !z2.iter().all(|v| v.is_finite()) {
            return Err(Error::Numerical("the leave-one-out residuals of the Gaussian model are not finite".into()));
        }
        Ok(z2)
    }

    /// alpha1 = Sigma1^-1 y, diag Sigma1^-1, lam_hat, l_p and rho at x on `rec` (with its lag-grid
    /// statistics `st` on the grid): one pass without an offset; with one, a second on y less the
    /// offset's posterior mean (lam_hat and l_p keep its terms). `screen`: on the lag grid, where
    /// z_i^2 = alpha1_i^2 / (lam [Sigma1^-1]_ii) is certified at or below this, a lower bound of
    /// [Sigma1^-1]_ii that keeps it there (grid::noise_posterior).
    fn posterior_pass<const N: usize>(
        &self,
        spec: Spec,
        x: [f64; N],
        rec: &Record,
        st: Option<&grid::Stats>,
        screen: Option<f64>,
    ) -> Result<PosteriorPass> {
        let (k, noise, ou) = self.at(spec, x)?;
        let method = self.opts.method;
        if let Some(st) = st {
            // the lag grid: the terms from its statistics, then one pass over the samples
            let t = eval_terms(method, &k, rec, Some(st), noise, ou)?;
            let n = rec.len();
            let (quad, _, n_eff) = t.marginal(n);
            let (lam, cost, rho) = (quad.val() / n_eff as f64, profiled(n, &t), grid::rho(&k, st, noise)?);
            if !(lam > 0.0 && cost.is_finite()) {
                return Err(Error::Numerical("the Gaussian model's noise scale or cost is not positive and finite".into()));
            }
            let bound = screen.map(|z2| z2 * lam);
            let (alpha, inv_diag) = match t.offset {
                Some(off) => {
                    let delta = off.posterior().0;
                    grid::noise_posterior(&k, &st.shifted(delta), &rec.shifted(delta), rho, bound)?
                }
                None => grid::noise_posterior(&k, st, rec, rho, bound)?,
            };
            return Ok(PosteriorPass { alpha, inv_diag, lam, cost, rho });
        }
        let want = Want { alpha: true, loo: true };
        let t = terms_with(method, &k, rec, noise, ou, if rec.offset.is_some() { Want::default() } else { want })?;
        let n = rec.len();
        let (quad, _, n_eff) = t.marginal(n);
        let (lam, cost) = (quad.val() / n_eff as f64, profiled(n, &t));
        let t = match t.offset {
            Some(off) => terms_with(method, &k, &rec.shifted(off.posterior().0), noise, ou, want)?,
            None => t,
        };
        let (Some(alpha), Some(inv_diag)) = (t.alpha, t.inv_diag) else {
            return Err(Error::Numerical("the posterior of the noise was not computed".into()));
        };
        if !(lam > 0.0 && cost.is_finite()) {
            return Err(Error::Numerical("the Gaussian model's noise scale or cost is not positive and finite".into()));
        }
        Ok(PosteriorPass { alpha, inv_diag, lam, cost, rho: noise.rho(&k, rec) })
    }

    /// The kernel and noise at search vector x of `spec`'s layout of length N.
    fn at<const N: usize>(&self, spec: Spec, x: [f64; N]) -> Result<(AnyKernel<f64>, Noise<f64>, Option<Ou<f64>>)> {
        let p = x.map(f64::exp);
        let lay = Layout::of(spec.family, N);
        let k = spec.build(&p[..lay.kernel])?;
        let ou = lay.ou.then(|| Ou { var: Noise::Relative(p[lay.r_ou()]), ell: p[lay.ell()] });
        Ok((k, Noise::Relative(p[lay.r()]), ou))
    }

    /// u_i = E[e_i^2 | y] / tau, the E step of EM: e_i the white part of sample i's noise (the OU
    /// part and g excluded; the offset at its posterior mean), with posterior mean r_i = rho_i
    /// [Sigma1^-1 y]_i and variance lam (rho_i - rho_i^2 [Sigma1^-1]_ii), rho_i = rho / w_i,
    /// tau = lam_hat rho; the plug-in r_i^2 alone is shrunk by the fit and drives nu and tau to
    /// their lower bounds. Also the posterior-mean part r_i^2 / tau, and l_p at x on `rec`.
    fn standardised<const N: usize>(&self, spec: Spec, x: [f64; N], rec: &Record, st: Option<&grid::Stats>) -> Result<(Vec<f64>, Vec<f64>, f64)> {
        let PosteriorPass { alpha, inv_diag, lam, cost, rho } = self.posterior_pass(spec, x, rec, st, None)?;
        let n = rec.len();
        let (mut u, mut mean) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for (i, (a, d)) in alpha.iter().zip(&inv_diag).enumerate() {
            let rho_i = rho * rec.inv_weight(i);
            let r = rho_i * a;
            let var = lam * (rho_i - rho_i * rho_i * d).max(0.0);
            mean.push(r * r / (lam * rho));
            u.push((r * r + var) / (lam * rho));
        }
        if !u.iter().all(|v| v.is_finite()) {
            return Err(Error::Numerical("the residuals of the Gaussian model are not finite".into()));
        }
        Ok((u, mean, cost))
    }

    /// Iterative reweighting from `f`'s optimum x0 at each of `nus` in turn (ascending, warm; see
    /// student::walk): weights from the residuals (student::weights), then REWEIGHT_STEPS Newton
    /// steps of the hyperparameters on the weighted record, until no weight moves by WEIGHT_TOL;
    /// the nu of lowest cost is kept, and the grid stops where the cost rises (it is unimodal on
    /// the records of method.md section 14). Each pass's Newton starts from the last one's Hessian.
    fn reweight<const N: usize>(
        &self,
        f: &OrderFit,
        x0: [f64; N],
        lo: [f64; N],
        hi: [f64; N],
        start: Start,
        nus: Vec<f64>,
    ) -> Result<(OrderFit, Reweighted, f64)> {
        use crate::noise::student;
        let (rec, opts, spec) = (self.rec, self.opts, f.spec());
        let n = rec.len();
        let mut x = x0;
        // the first weights, and their statistics when given
        let (mut weighted, mut first, mut first_st) = match start {
            Start::Residuals => (rec.clone(), None, None),
            Start::Weights(w) => (rec.clone(), Some(w), None),
            Start::Weighted(w) => (rec.clone().with_weights(Some(w))?, None, None),
            Start::Fixed(r) => (rec.clone(), r.weighted.weights, Some(r.st)),
        };
        // the lag grid's statistics of the weighted record (the search's own while it is unweighted)
        let mut wst = match weighted.weights {
            Some(_) => self.stats_of(&weighted)?.map(std::borrow::Cow::Owned),
            None => self.st.map(std::borrow::Cow::Borrowed),
        };
        let mut evaluations = 0;
        let mut hessian = None;
        // The residuals at the current x on the current weighted record: a level's last ones are the
        // next level's first (the same pass, not repeated).
        let mut at_x: Option<(Vec<f64>, Vec<f64>, f64)> = None;
        let mut best: Option<(OrderFit, Reweighted, f64)> = None;
        for nu in nus {
            let mut last: Option<(Vec<f64>, Minimum<N>)> = None;
            let mut converged = false;
            for _ in 0..self.max_reweight {
                let w = match first.take() {
                    Some(w) => w,
                    None => {
                        let (u, mean, gauss) = match at_x.take() {
                            Some(v) => v,
                            None => self.standardised(spec, x, &weighted, wst.as_deref())?,
                        };
                        let w = student::weights(&u, nu);
                        if let Some((wp, _)) = &last {
                            if wp.iter().zip(&w).all(|(a, b)| (a - b).abs() <= student::WEIGHT_TOL) {
                                converged = true;
                                at_x = Some((u, mean, gauss));
                                break;
                            }
                        }
                        w
                    }
                };
                weighted = rec.clone().with_weights(Some(w.clone()))?;
                let st = match first_st.take() {
                    Some(st) => st,
                    None => self.stats_of(&weighted)?,
                };
                wst = st.map(std::borrow::Cow::Owned);
                let steps = self.steps.min(opts.max_iter);
                let m = newton(|x, g| objective(opts.method, spec, &weighted, wst.as_deref(), x, g), x, lo, hi, n, steps, &mut hessian);
                if !m.f.is_finite() {
                    return Err(Error::Numerical("the reweighted likelihood is not finite".into()));
                }
                evaluations += m.evaluations;
                x = m.x;
                // On a long record's full pass, converged too when the weighted cost no longer moves:
                // at 10^6 samples some weight still moves by WEIGHT_TOL while l_p changes in its 7th digit.
                let stalled = last.as_ref().is_some_and(|(_, p)| (m.f - p.f).abs() <= self.cost_stall * m.f.abs().max(n as f64));
                last = Some((w, m));
                if stalled {
                    converged = true;
                    break;
                }
            }
            let (w, m) = last.ok_or_else(|| Error::Convergence("no reweighting was run".into()))?;
            if at_x.is_none() {
                at_x = Some(self.standardised(spec, x, &weighted, wst.as_deref())?);
            }
            let (_, mean, gauss) = at_x.as_ref().expect("the residuals at x were just computed");
            let mut of = order_fits(&[spec], &[(spec, m)], lo, hi).remove(0);
            of.noise = if f.noise.has_ou() { NoiseModel::OuStudent } else { NoiseModel::Student };
            of.cost = student::cost(*gauss, mean, &w, nu);
            of.converged = converged;
            if best.as_ref().is_some_and(|b| of.cost > b.0.cost) {
                break;
            }
            best = Some((of, Reweighted { weighted: weighted.clone(), st: wst.as_deref().cloned() }, nu));
        }
        let (mut of, weighted, nu) = best.ok_or_else(|| Error::Convergence("no reweighting was run".into()))?;
        of.evaluations = evaluations;
        Ok((of, weighted, nu))
    }

    /// The OU search, from each candidate's white optimum, on the same (sub)sample as the white one.
    fn ou<const NW: usize, const NO: usize>(&self, specs: &[Spec], white: &[OrderFit], lo: [f64; NO], hi: [f64; NO]) -> Result<Vec<OrderFit>> {
        let (rec, opts, coarse_n) = (self.rec, self.opts, self.coarse_n);
        let minima = if rec.len() > coarse_n {
            let coarse = rec.subsample(coarse_n);
            let runs = starts_ou::<NW, NO>(&coarse, opts, specs, white, lo, hi)?;
            let coarse_minima = descend(&coarse, None, opts, &runs, lo, hi);
            // The subsample cannot resolve an OU term shorter than its own spacing, and its optimum can
            // start the full record far off (measured: l_p 2.2x the white optimum's at n = 2e5): start
            // each candidate from the better, on the full record, of it and the full-record white optimum
            // with the OU term at its lower bound.
            let cand: Vec<(Spec, [f64; NO])> = white
                .iter()
                .flat_map(|w| {
                    let xw: [f64; NW] = w.x();
                    let ell = best_of(&coarse_minima, w.spec()).map_or(lo[NW + 1], |m| m.x[NW + 1]);
                    let off: [f64; NO] = std::array::from_fn(|i| if i < NW { xw[i] } else if i == NW { lo[NW] } else { ell });
                    best_of(&coarse_minima, w.spec()).map(|m| (w.spec(), m.x)).into_iter().chain([(w.spec(), off)])
                })
                .collect();
            let values: Vec<f64> = cand.par_iter().map(|&(q, x)| objective(opts.method, q, rec, None, x, false).0).collect();
            let starts: Vec<(Spec, [f64; NO])> = white
                .iter()
                .filter_map(|w| {
                    cand.iter().zip(&values).filter(|((q, _), v)| *q == w.spec() && v.is_finite()).min_by(|a, b| a.1.total_cmp(b.1))
                        .map(|(c, _)| *c)
                })
                .collect();
            if opts.noise == NoiseModel::Auto {
                self.refine_ou::<NW, NO>(&starts, white, lo, hi)
            } else {
                refine(rec, opts, &starts, lo, hi)
            }
        } else {
            let runs = starts_ou::<NW, NO>(rec, opts, specs, white, lo, hi)?;
            descend(rec, None, opts, &runs, lo, hi)
        };
        Ok(order_fits(specs, &minima, lo, hi))
    }

    /// [`refine`] of the OU starts under "auto", less the candidates whose start shows white noise:
    /// the OU term on its lower bound with the gradient pressing it lower, at a cost no better than
    /// the white optimum's. Their optimum is white noise, which auto keeps, and r_ou's lower bound is
    /// not zero: on a long record even r_ou = 1e-10 is a term the likelihood sees (measured, 10^6
    /// samples, q = 3: 35 nats worse than white), so Newton spent 100+ full-record evaluations moving
    /// ell to make it harmless and still ended worse than white noise (benches/plants_table.py P1).
    /// Such a candidate keeps its start, not converged.
    fn refine_ou<const NW: usize, const NO: usize>(
        &self,
        starts: &[(Spec, [f64; NO])],
        white: &[OrderFit],
        lo: [f64; NO],
        hi: [f64; NO],
    ) -> Vec<(Spec, Minimum<NO>)> {
        let (rec, opts) = (self.rec, self.opts);
        let at_start: Vec<(f64, [f64; NO])> = starts.par_iter().map(|&(q, x)| objective(opts.method, q, rec, None, x, true)).collect();
        let mut run = Vec::new();
        let mut out = Vec::new();
        for (&(q, x), &(f, g)) in starts.iter().zip(&at_start) {
            let (free, pg) = projected_gradient(x, g, lo, hi);
            let white_cost = white.iter().find(|w| w.spec() == q).map_or(f64::NEG_INFINITY, |w| w.cost);
            if f.is_finite() && !free[NW] && x[NW] <= lo[NW] && f >= white_cost {
                out.push((q, Minimum { x, f, converged: false, iterations: 0, evaluations: 1, grad_norm: max_abs(&pg) }));
            } else {
                run.push((q, x));
            }
        }
        out.extend(refine(rec, opts, &run, lo, hi));
        out
    }
}

/// Newton on the full record from each (order, start), orders in parallel.
fn refine<const N: usize>(
    rec: &Record,
    opts: &Options,
    starts: &[(Spec, [f64; N])],
    lo: [f64; N],
    hi: [f64; N],
) -> Vec<(Spec, Minimum<N>)> {
    starts
        .par_iter()
        .map(|&(q, x0)| {
            let f = |x: [f64; N], grad: bool| objective(opts.method, q, rec, None, x, grad);
            (q, newton(f, x0, lo, hi, rec.len(), opts.max_iter, &mut None))
        })
        .collect()
}

/// The full-record refinement stops at this relative gradient, max |projected gradient| /
/// max(|l_p|, n): l_p sums over the n samples, so its gradient grows with n and an absolute
/// tolerance would ask for ever more digits as the record grows.
pub const REFINE_REL_GRAD: f64 = 1e-7;
/// A refinement that can make no more progress (its predicted decrease is below the resolution
/// of l_p and the gradient no longer falls) counts as converged up to this relative gradient.
pub const REFINE_REL_GRAD_STALL: f64 = 1e-6;
/// On records of [`DECREMENT_SAMPLES`] or more, the refinement also stops when the Newton step
/// g' B^-1 g (twice the decrease it predicts) is below this. l_p is -2 ln L up to a constant, so its Hessian is twice the Fisher information F and
/// g' B^-1 g / 2 = (x - x*)' F (x - x*) = z^2: the optimum is then located to within 0.022 standard
/// errors in every direction. The relative-gradient test alone cannot be met there on long records:
/// the gradient is a difference of O(n) sums whose last digits are rounding (measured, 10^6 samples,
/// q = 3, r ~ 1e-7: a floor of 1.1e-7 relative, where the line search spent 90 of 101 evaluations
/// on gains of 1e-3 in l_p; benches/plants_table.py, docs/method.md 3.6).
pub const NEWTON_DECREMENT: f64 = 1e-3;
/// The record length from which the Newton decrement ends the refinement. Below it the relative
/// gradient reaches [`REFINE_REL_GRAD`] in a few evaluations (measured: 3e4-sample records of
/// tests/refine.rs, at most 15) and is kept, so that the paths agree beyond the statistics (the
/// dense and structured optima of tests/test_identify.py to 1e-4 in beta; the decrement alone
/// leaves them 1e-3 apart). At 1e6 the relative gradient floors at 1.1e-7 (P1) to 3.7e-6 (P3).
pub const DECREMENT_SAMPLES: usize = 100_000;
/// Below this predicted decrease relative to max(|l_p|, n), l_p cannot tell a better point from a
/// worse one (its sums carry ~1e-16 relative error per term), so steps are judged by the gradient.
const FLAT_DECREASE: f64 = 1e-12;
/// Forward-difference step in the log-parameters for the Hessian from the exact gradient: its
/// O(h) error makes Newton converge at rate ~1e-4 per step, and the gradient's rounding error
/// (~1e-12 relative) stays far below h times the curvature.
const HESSIAN_STEP: f64 = 1e-4;

/// The relative gradient of the refinement: `pg_norm / max(|f|, n)`.
fn relative_gradient(pg_norm: f64, f: f64, n: usize) -> f64 {
    pg_norm / f.abs().max(n as f64)
}

/// The Hessian of `f` at `x` on the `free` variables by forward differences of the exact gradient
/// `g` (N evaluations, in parallel; into the box), symmetrised; pinned rows and columns hold the
/// identity. None if a difference is not finite. Nested duals would give it in one sweep, but the
/// sweep's log-det tangent (d / d) and `Real::chain` carry first derivatives only.
fn hessian<const N: usize>(
    f: &(impl Fn([f64; N], bool) -> (f64, [f64; N]) + Sync),
    x: [f64; N],
    g: [f64; N],
    free: [bool; N],
    hi: [f64; N],
) -> Option<[[f64; N]; N]> {
    let cols: Vec<Option<[f64; N]>> = (0..N)
        .into_par_iter()
        .map(|j| {
            if !free[j] {
                return Some(std::array::from_fn(|i| if i == j { 1.0 } else { 0.0 }));
            }
            let h = if x[j] + HESSIAN_STEP <= hi[j] { HESSIAN_STEP } else { -HESSIAN_STEP };
            let mut xh = x;
            xh[j] += h;
            let (fh, gh) = f(xh, true);
            fh.is_finite().then(|| std::array::from_fn(|i| if free[i] { (gh[i] - g[i]) / h } else { 0.0 }))
        })
        .collect();
    let mut b = [[0.0; N]; N];
    for (j, c) in cols.iter().enumerate() {
        let c = (*c)?;
        for i in 0..N {
            b[i][j] = c[i];
        }
    }
    Some(std::array::from_fn(|i| std::array::from_fn(|j| 0.5 * (b[i][j] + b[j][i]))))
}

/// The Newton step -B^-1 g on the free variables by Cholesky; where B is not positive definite
/// there, shifted by mu I (Levenberg), mu growing from 1e-8 of the largest diagonal.
fn newton_step<const N: usize>(b: &[[f64; N]; N], g: &[f64; N], free: [bool; N]) -> [f64; N] {
    let scale = (0..N).filter(|&i| free[i]).fold(0.0f64, |m, i| m.max(b[i][i].abs())).max(f64::MIN_POSITIVE);
    let mut mu = 0.0;
    for _ in 0..60 {
        let mut l = [[0.0; N]; N];
        let mut ok = true;
        'chol: for i in (0..N).filter(|&i| free[i]) {
            for j in (0..=i).filter(|&j| free[j]) {
                let mut s = b[i][j] + if i == j { mu } else { 0.0 };
                for k in (0..j).filter(|&k| free[k]) {
                    s -= l[i][k] * l[j][k];
                }
                if i == j {
                    if s.is_nan() || s <= 0.0 {
                        ok = false;
                        break 'chol;
                    }
                    l[i][i] = s.sqrt();
                } else {
                    l[i][j] = s / l[j][j];
                }
            }
        }
        if ok {
            let mut z = [0.0; N];
            for i in (0..N).filter(|&i| free[i]) {
                z[i] = ((0..i).filter(|&k| free[k]).fold(-g[i], |s, k| s - l[i][k] * z[k])) / l[i][i];
            }
            let mut d = [0.0; N];
            for i in (0..N).rev().filter(|&i| free[i]) {
                d[i] = ((i + 1..N).filter(|&k| free[k]).fold(z[i], |s, k| s - l[k][i] * d[k])) / l[i][i];
            }
            return d;
        }
        mu = if mu == 0.0 { 1e-8 * scale } else { mu * 10.0 };
    }
    // Not reached for a finite B (mu ends far above its entries); steepest descent otherwise.
    std::array::from_fn(|i| if free[i] { -g[i] / scale } else { 0.0 })
}

/// Where [`newton`]'s Hessian comes from: differences of the gradient at the current point, BFGS
/// updates of those since, or the fallback (a curvature of 1 per sample).
#[derive(Clone, Copy)]
enum Curvature {
    Measured,
    Updated,
    Fallback,
}

/// [`newton`]'s Hessian, the variables it was formed on, and where its curvature comes from.
type Hessian<const N: usize> = ([[f64; N]; N], [bool; N], Curvature);

/// Projected Newton on an N-D box, for the full record from the subsample's optimum: the Hessian
/// from differences of the exact gradient, refreshed after a step the line search had to
/// shorten and when a pinned variable comes free, BFGS-updated in between; an Armijo
/// backtracking safeguard, judged by the projected gradient where the decrease is below the
/// resolution of l_p. Stops at relative gradient [`REFINE_REL_GRAD`]; `n` sets its scale.
/// `b`: the Hessian it starts from (None: measured at x0) and the one it leaves: a reweighting's
/// passes carry it, as their weights and optimum move little from one pass to the next.
fn newton<const N: usize>(
    f: impl Fn([f64; N], bool) -> (f64, [f64; N]) + Sync,
    x0: [f64; N],
    lo: [f64; N],
    hi: [f64; N],
    n: usize,
    max_iter: usize,
    b: &mut Option<Hessian<N>>,
) -> Minimum<N> {
    let mut x = project(x0, lo, hi);
    let (mut fx, mut g) = f(x, true);
    let mut evals = 1;
    let mut converged = false;
    let mut pg_norm = f64::INFINITY;
    let mut it = 0;
    while it < max_iter && fx.is_finite() {
        it += 1;
        let (free, pg) = projected_gradient(x, g, lo, hi);
        pg_norm = max_abs(&pg);
        let rel = relative_gradient(pg_norm, fx, n);
        if rel <= REFINE_REL_GRAD {
            converged = true;
            break;
        }
        let (hess, curvature) = match *b {
            Some((h, was_free, c)) if (0..N).all(|i| was_free[i] || !free[i]) => (h, c),
            _ => {
                evals += free.iter().filter(|&&v| v).count();
                // A curvature of 1 per sample where the differences fail: the line search scales it.
                let (h, c) = match hessian(&f, x, g, free, hi) {
                    Some(h) => (h, Curvature::Measured),
                    None => (identity::<N>().map(|r| r.map(|v| v * n as f64)), Curvature::Fallback),
                };
                *b = Some((h, free, c));
                (h, c)
            }
        };
        let mut d = newton_step(&hess, &pg, free);
        let dn = max_abs(&d);
        if n >= DECREMENT_SAMPLES && dn <= 3.0 && -dot(&pg, &d) <= NEWTON_DECREMENT {
            match curvature {
                Curvature::Measured => {
                    converged = true;
                    break;
                }
                // BFGS updates from a far start can overstate the curvature (measured in a trial of this
                // Newton on the lag grid, P3, PRBS, 10^5 samples, q = 2: a stop at gradient (-87, -25),
                // 9 units of l_p above the optimum): the decrement counts only with the Hessian
                // measured at this point.
                Curvature::Updated => {
                    *b = None;
                    continue;
                }
                Curvature::Fallback => {}
            }
        }
        // Cap the step at a factor e^3 in any hyperparameter.
        if dn > 3.0 {
            d = d.map(|v| v * 3.0 / dn);
        }
        let resolution = FLAT_DECREASE * fx.abs().max(n as f64);
        let flat = -dot(&pg, &d) <= resolution;
        let mut t = 1.0;
        let mut accepted = None;
        for k in 0..30 {
            let xn = project(std::array::from_fn(|i| x[i] + t * d[i]), lo, hi);
            // The full step is taken nearly always: evaluate its gradient at once.
            let (fn_, gn) = f(xn, k == 0);
            evals += 1;
            let ok = if flat {
                k == 0 && fn_.is_finite() && max_abs(&projected_gradient(xn, gn, lo, hi).1) < pg_norm
            } else {
                // min(0, .): the projection can turn the step uphill; never accept an increase.
                fn_.is_finite() && fn_ <= fx + 1e-4 * dot(&g, &std::array::from_fn(|i| xn[i] - x[i])).min(0.0)
            };
            if ok {
                let gn = if k == 0 {
                    gn
                } else {
                    evals += 1;
                    f(xn, true).1
                };
                accepted = Some((xn, fn_, gn, k == 0));
                break;
            }
            // A shorter step would predict a gain below the resolution of l_p: the values cannot judge
            // it (measured, P3, 10^6 samples, where the gradient is off by ~4e-6 relative: 30 trials
            // per failed search).
            if flat || (fn_.is_finite() && -0.5 * t * dot(&pg, &d) <= resolution) {
                break;
            }
            t *= 0.5;
        }
        let Some((xn, fn_, gn, full)) = accepted else {
            converged = rel <= REFINE_REL_GRAD_STALL;
            break;
        };
        let s: [f64; N] = std::array::from_fn(|i| xn[i] - x[i]);
        let yv: [f64; N] = std::array::from_fn(|i| gn[i] - g[i]);
        x = xn;
        fx = fn_;
        g = gn;
        if max_abs(&s) < 1e-12 {
            let (_, pg) = projected_gradient(x, g, lo, hi);
            pg_norm = max_abs(&pg);
            converged = relative_gradient(pg_norm, fx, n) <= REFINE_REL_GRAD_STALL;
            break;
        }
        match (&mut *b, full) {
            // BFGS update of the Hessian: B <- B - B s s' B / (s' B s) + y y' / (y' s).
            (Some((h, _, c)), true) if dot(&s, &yv) > 1e-12 * dot(&s, &s).sqrt() * dot(&yv, &yv).sqrt() => {
                let bs: [f64; N] = std::array::from_fn(|i| dot(&h[i], &s));
                let (sbs, sy) = (dot(&s, &bs), dot(&s, &yv));
                if sbs > 0.0 {
                    *c = Curvature::Updated;
                    for i in 0..N {
                        for j in 0..N {
                            h[i][j] += yv[i] * yv[j] / sy - bs[i] * bs[j] / sbs;
                        }
                    }
                }
            }
            _ => *b = None,
        }
    }
    if it == max_iter && !converged && fx.is_finite() {
        // max_iter reached: judge the last point.
        pg_norm = max_abs(&projected_gradient(x, g, lo, hi).1);
        converged = it > 0 && relative_gradient(pg_norm, fx, n) <= REFINE_REL_GRAD;
    }
    Minimum { x, f: fx, converged, iterations: it, evaluations: evals, grad_norm: pg_norm }
}

/// `fit` of each candidate at a nu: in order, each searching nu (None), until one gives it (the
/// last of the fit's tuple); the rest in parallel, each given that lead's fit (its nu, and the fixed
/// point to start from). The results in
/// the candidates' order, as one pass in order gives them (which stopped at an error the caller
/// returns: the first one in order here too).
fn at_shared_nu<F: Send + Sync>(
    cands: &[&OrderFit],
    fit: impl Fn(&OrderFit, Option<&(OrderFit, F, f64)>) -> Result<Option<(OrderFit, F, f64)>> + Sync,
) -> Vec<Result<Option<(OrderFit, F, f64)>>> {
    let mut out: Vec<Result<Option<(OrderFit, F, f64)>>> = Vec::with_capacity(cands.len());
    for w in cands {
        if out.last().is_some_and(|f| f.as_ref().is_ok_and(|f| f.is_some())) {
            break;
        }
        out.push(fit(w, None));
    }
    let lead = out.last().and_then(|f| f.as_ref().ok()).and_then(|f| f.as_ref());
    let rest: Vec<_> = cands[out.len()..].par_iter().map(|w| fit(w, lead)).collect();
    out.extend(rest);
    out
}

/// The best minimum of each candidate, as an [`OrderFit`] (its [`Layout`] from the length N).
fn order_fits<const N: usize>(specs: &[Spec], minima: &[(Spec, Minimum<N>)], lo: [f64; N], hi: [f64; N]) -> Vec<OrderFit> {
    let mut per_order: Vec<OrderFit> = Vec::new();
    for &spec in specs {
        if let Some(m) = best_of(minima, spec) {
            let lay = Layout::of(spec.family, N);
            let tol = 1e-6;
            let lower = |i: Option<usize>| i.is_some_and(|i| m.x[i] <= lo[i] + tol);
            let upper = |i: Option<usize>| i.is_some_and(|i| m.x[i] >= hi[i] - tol);
            let (ratio, r, r_ou, ell) = ((lay.kernel > 1).then_some(1), Some(lay.r()), lay.ou.then_some(lay.r_ou()), lay.ou.then_some(lay.ell()));
            let value = |i: Option<usize>| i.map_or(0.0, |i| m.x[i].exp());
            per_order.push(OrderFit {
                family: spec.family,
                q: spec.order,
                beta: m.x[0].exp(),
                ratio: value(ratio),
                r: value(r),
                noise: if lay.ou { NoiseModel::Ou } else { NoiseModel::White },
                r_ou: value(r_ou),
                ell: value(ell),
                cost: m.f,
                converged: m.converged,
                iterations: m.iterations,
                evaluations: m.evaluations,
                grad_norm: m.grad_norm,
                at_bound: AtBound {
                    beta_lower: lower(Some(0)),
                    beta_upper: upper(Some(0)),
                    r_lower: lower(r),
                    r_upper: upper(r),
                    ratio_lower: lower(ratio),
                    ratio_upper: upper(ratio),
                    r_ou_lower: lower(r_ou),
                    r_ou_upper: upper(r_ou),
                    ell_lower: lower(ell),
                    ell_upper: upper(ell),
                },
            });
        }
    }
    per_order
}

fn best_order(per_order: &[OrderFit]) -> Result<OrderFit> {
    lowest(per_order, |o| o.cost)
}

/// The candidate of lowest cost (one input's orders and kernels, or a MISO model's orders).
pub(crate) fn lowest<T: Clone>(candidates: &[T], cost: impl Fn(&T) -> f64) -> Result<T> {
    candidates
        .iter()
        .min_by(|a, b| cost(a).total_cmp(&cost(b)))
        .cloned()
        .ok_or_else(|| Error::Convergence("no kernel order reached a finite likelihood".into()))
}

/// lam_hat, tau_hat (and tau_ou) and c* at the chosen optimum.
fn finish(
    rec: &Record,
    st: Option<&grid::Stats>,
    method: Method,
    best: &OrderFit,
    per_order: Vec<OrderFit>,
    beta_bounds: (f64, f64),
    r_bounds: (f64, f64),
    cost_white: f64,
) -> Result<Fit> {
    let k = best.spec().build(&best.theta())?;
    let n = rec.len();
    // With an offset to estimate: its posterior at the optimum, then the posterior of g on y less
    // the offset's mean (docs/method.md section 12); lam_hat and the cost keep the offset's terms.
    let ou = best.noise.has_ou().then_some(Ou { var: Noise::Relative(best.r_ou), ell: best.ell });
    let marginal = match (&rec.offset, st) {
        (None, _) => None,
        (Some(_), st) => {
            let t = eval_terms(method, &k, rec, st, Noise::Relative(best.r), ou)?;
            let off = t.offset.ok_or_else(|| Error::Numerical("the offset's terms were not computed".into()))?;
            Some((t.marginal(n), profiled(n, &t), off.posterior()))
        }
    };
    let delta = marginal.map_or(0.0, |(_, _, (d, _))| d);
    let shifted_rec;
    let shifted_st;
    let (rec, st) = match marginal {
        None => (rec, st),
        Some(_) => {
            shifted_rec = rec.shifted(delta);
            shifted_st = st.map(|s| s.shifted(delta));
            (&shifted_rec, shifted_st.as_ref())
        }
    };
    let (t, rho, rho_ou, w, grid) = match st {
        Some(st) => {
            // The grid path: white noise only, coefficients per knot (GridFit).
            let noise = Noise::Relative(best.r);
            let (t, _) = grid_terms(&k, st, noise, false)?;
            let rho = grid::rho(&k, st, noise)?;
            let post = grid::posterior(&k, st, rho)?;
            let w = post.w.clone();
            (t, rho, 0.0, w, Some(GridFit { grid: st.grid().clone(), posterior: post }))
        }
        None => {
            let mut t = terms_with(method, &k, rec, Noise::Relative(best.r), ou, Want { alpha: true, loo: false })?;
            let alpha = t.alpha.take().ok_or_else(|| Error::Numerical("alpha was not computed".into()))?;
            let rho_ou = if ou.is_some() { Noise::Relative(best.r_ou).rho(&k, rec) } else { 0.0 };
            (t, Noise::Relative(best.r).rho(&k, rec), rho_ou, alpha, None)
        }
    };
    let (lam, cost, offset_std) = match marginal {
        Some(((quad, _, n_eff), cost, (_, var))) => {
            let lam = quad / n_eff as f64;
            (lam, cost, (lam * var).sqrt())
        }
        None => (t.quad.val() / n as f64, profiled(n, &t), 0.0),
    };
    if !(lam > 0.0 && lam.is_finite() && offset_std.is_finite()) {
        return Err(Error::Numerical(format!("lam_hat = {lam:e} at the optimum is not positive and finite")));
    }
    Ok(Fit {
        family: best.family,
        q: best.q,
        lam,
        beta: best.beta,
        ratio: best.ratio,
        tau: rho * lam,
        rho,
        neg_log_likelihood: cost,
        c: w.iter().map(|a| a / lam).collect(),
        beta_bounds,
        r_bounds,
        per_order,
        method,
        noise: best.noise,
        r_ou: best.r_ou,
        rho_ou,
        tau_ou: rho_ou * lam,
        ell: best.ell,
        cost_white,
        grid,
        offset: delta,
        offset_std,
        nu: 0.0,
        weights: rec.weights.clone(),
    })
}
