//! Hyperparameter search (method.md section 3): lam profiled out, (beta, r)
//! optimised on a log scale by a box-constrained quasi-Newton method (BFGS
//! with projected gradients and an Armijo line search) using the exact
//! gradient, from the best points of a coarse grid; the order q is chosen
//! over the candidates by the likelihood. Candidates and starts run in
//! parallel (rayon).
//!
//! The noise ratio is searched as r = rho / scale(O1) (likelihood::kernel_scale), which makes the
//! search box independent of the units of t, u and y.

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::grid::{self, GridSpec, LagGrid};
use crate::input::Excitation;
use crate::kernel::StableSpline;
use crate::likelihood::{grid_terms, profiled, terms, Method, Noise, Terms};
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

#[derive(Clone, Debug)]
pub struct Options {
    pub orders: Vec<usize>,
    pub method: Method,
    /// (lo, hi) for beta; `None`: from the record (BETA_LO_SPAN, BETA_HI_SPACING).
    pub beta_bounds: Option<(f64, f64)>,
    pub r_bounds: (f64, f64),
    /// Grid points in beta and in r for the starting points.
    pub grid: (usize, usize),
    /// Quasi-Newton runs per order, from the best distinct grid points.
    pub starts: usize,
    pub max_iter: usize,
    /// The lag grid of [`Method::Grid`] (default: from the record, see [`GridSpec`]).
    pub lag_grid: GridSpec,
}

impl Options {
    pub fn new(orders: Vec<usize>, method: Method) -> Self {
        Self {
            orders,
            method,
            beta_bounds: None,
            r_bounds: R_BOUNDS,
            grid: (6, 5),
            starts: 2,
            max_iter: 200,
            lag_grid: GridSpec::default(),
        }
    }
}

/// Which bounds the optimum of one order touches.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AtBound {
    pub beta_lower: bool,
    pub beta_upper: bool,
    pub r_lower: bool,
    pub r_upper: bool,
}

impl AtBound {
    pub fn any(&self) -> bool {
        self.beta_lower || self.beta_upper || self.r_lower || self.r_upper
    }
}

/// The optimum for one kernel order.
#[derive(Clone, Debug)]
pub struct OrderFit {
    pub q: usize,
    pub beta: f64,
    /// r = rho / scale(O1) at the optimum.
    pub r: f64,
    /// Profiled cost l_p: eq. 7 at (lam_hat, tau_hat).
    pub cost: f64,
    pub converged: bool,
    pub iterations: usize,
    pub evaluations: usize,
    pub at_bound: AtBound,
    pub grad_norm: f64,
}

/// The identified hyperparameters and coefficients.
#[derive(Clone, Debug)]
pub struct Fit {
    pub q: usize,
    pub lam: f64,
    pub beta: f64,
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
    /// The lag-grid estimate, for [`Method::Grid`].
    pub grid: Option<GridFit>,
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
        self.per_order.iter().find(|o| o.q == self.q).expect("best order is among the candidates")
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

type D2 = Dual<2>;

/// The likelihood terms on the grid statistics when given (built once per record), else by
/// `method` on the record.
fn eval_terms<T: Real>(
    method: Method,
    k: &StableSpline<T>,
    rec: &Record,
    st: Option<&grid::Stats>,
    noise: Noise<T>,
) -> Result<Terms<T>> {
    match st {
        Some(st) => grid_terms(k, st, noise, false).map(|(t, _)| t),
        None => terms(method, k, rec, noise, false),
    }
}

/// Profiled cost and gradient in (ln beta, ln r); +inf where the matrix is
/// numerically not positive definite (never NaN). `st`: the grid statistics of `rec`
/// for [`Method::Grid`].
fn objective(method: Method, q: usize, rec: &Record, st: Option<&grid::Stats>, x: [f64; 2], grad: bool) -> (f64, [f64; 2]) {
    let (beta, r) = (x[0].exp(), x[1].exp());
    let eval = || -> Result<(f64, [f64; 2])> {
        if grad {
            let k = StableSpline::new(q, D2::var(beta, 0, beta))?;
            let t = eval_terms(method, &k, rec, st, Noise::Relative(D2::var(r, 1, r)))?;
            let l = profiled(rec.len(), &t);
            Ok((l.v, l.d))
        } else {
            let k = StableSpline::new(q, beta)?;
            let t = eval_terms(method, &k, rec, st, Noise::Relative(r))?;
            Ok((profiled(rec.len(), &t), [0.0; 2]))
        }
    };
    match eval() {
        Ok((v, g)) if v.is_finite() && g.iter().all(|x| x.is_finite()) => (v, g),
        _ => (f64::INFINITY, [0.0; 2]),
    }
}

struct Minimum {
    x: [f64; 2],
    f: f64,
    converged: bool,
    iterations: usize,
    evaluations: usize,
    grad_norm: f64,
}

fn project(x: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> [f64; 2] {
    [x[0].clamp(lo[0], hi[0]), x[1].clamp(lo[1], hi[1])]
}

/// Free variables (not pinned at a bound by an outward gradient) and the gradient
/// projected on them.
fn projected_gradient(x: [f64; 2], g: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> ([bool; 2], [f64; 2]) {
    let free = [0, 1].map(|i| !((x[i] <= lo[i] && g[i] > 0.0) || (x[i] >= hi[i] && g[i] < 0.0)));
    (free, [0, 1].map(|i| if free[i] { g[i] } else { 0.0 }))
}

/// Projected BFGS on a 2-D box. `f(x, true)` returns value and gradient,
/// `f(x, false)` the value only: line-search trials skip the gradient, which
/// on the dense path costs an O(n^3) inverse.
fn minimize(
    f: impl Fn([f64; 2], bool) -> (f64, [f64; 2]),
    x0: [f64; 2],
    lo: [f64; 2],
    hi: [f64; 2],
    max_iter: usize,
) -> Minimum {
    let mut x = project(x0, lo, hi);
    let (mut fx, mut g) = f(x, true);
    let mut evals = 1;
    let mut h = [[1.0, 0.0], [0.0, 1.0]];
    let mut converged = false;
    let mut pg_norm = f64::INFINITY;
    let mut it = 0;
    while it < max_iter && fx.is_finite() {
        it += 1;
        let (free, pg) = projected_gradient(x, g, lo, hi);
        pg_norm = pg[0].abs().max(pg[1].abs());
        if pg_norm <= 1e-7 * (1.0 + fx.abs()) {
            converged = true;
            break;
        }
        let mut d = [0, 1].map(|i| if free[i] { -(h[i][0] * pg[0] + h[i][1] * pg[1]) } else { 0.0 });
        if d[0] * g[0] + d[1] * g[1] >= 0.0 {
            h = [[1.0, 0.0], [0.0, 1.0]];
            d = [-pg[0], -pg[1]];
        }
        // Cap the step at a factor e^3 in beta or r.
        let dn = d[0].abs().max(d[1].abs());
        if dn > 3.0 {
            d = [d[0] * 3.0 / dn, d[1] * 3.0 / dn];
        }
        let mut t = 1.0;
        let mut accepted = None;
        for _ in 0..40 {
            let xn = project([x[0] + t * d[0], x[1] + t * d[1]], lo, hi);
            let (fn_, _) = f(xn, false);
            evals += 1;
            let decrease = g[0] * (xn[0] - x[0]) + g[1] * (xn[1] - x[1]);
            if fn_.is_finite() && fn_ <= fx + 1e-4 * decrease {
                let (fg, gn) = f(xn, true);
                evals += 1;
                if fg.is_finite() {
                    accepted = Some((xn, fg, gn));
                }
                break;
            }
            t *= 0.5;
        }
        let Some((xn, fn_, gn)) = accepted else {
            // No decrease along a descent direction: at a minimum to working precision.
            converged = pg_norm <= 1e-3 * (1.0 + fx.abs());
            break;
        };
        let s = [xn[0] - x[0], xn[1] - x[1]];
        let yv = [gn[0] - g[0], gn[1] - g[1]];
        let sy = s[0] * yv[0] + s[1] * yv[1];
        let small_step = s[0].abs().max(s[1].abs()) < 1e-10;
        let small_change = (fx - fn_).abs() <= 1e-14 * (1.0 + fx.abs());
        x = xn;
        fx = fn_;
        g = gn;
        if small_step || small_change {
            let (_, pg) = projected_gradient(x, g, lo, hi);
            pg_norm = pg[0].abs().max(pg[1].abs());
            converged = pg_norm <= 1e-3 * (1.0 + fx.abs());
            break;
        }
        if sy > 1e-12 * (s[0] * s[0] + s[1] * s[1]).sqrt() * (yv[0] * yv[0] + yv[1] * yv[1]).sqrt() {
            // BFGS update of the inverse Hessian: H <- (I - rho s y') H (I - rho y s') + rho s s'.
            let rho = 1.0 / sy;
            let hy = [h[0][0] * yv[0] + h[0][1] * yv[1], h[1][0] * yv[0] + h[1][1] * yv[1]];
            let yhy = yv[0] * hy[0] + yv[1] * hy[1];
            for i in 0..2 {
                for j in 0..2 {
                    h[i][j] += -rho * (hy[i] * s[j] + s[i] * hy[j]) + (rho * rho * yhy + rho) * s[i] * s[j];
                }
            }
        }
    }
    Minimum { x, f: fx, converged, iterations: it, evaluations: evals, grad_norm: pg_norm }
}

/// Geometric grid of `k` points on [lo, hi] in log space.
fn grid(lo: f64, hi: f64, k: usize) -> Vec<f64> {
    if k <= 1 {
        return vec![0.5 * (lo + hi)];
    }
    (0..k).map(|i| lo + (hi - lo) * i as f64 / (k - 1) as f64).collect()
}

fn check_options(opts: &Options, rec: &Record) -> Result<((f64, f64), (f64, f64))> {
    if opts.orders.is_empty() {
        return Err(Error::Input("orders is empty; pass at least one kernel order, e.g. orders=(1, 2, 3)".into()));
    }
    let beta_bounds = match opts.beta_bounds {
        Some(b) => b,
        None => (BETA_LO_SPAN / rec.span(), BETA_HI_SPACING / rec.median_spacing()),
    };
    for (name, (lo, hi)) in [("beta_bounds", beta_bounds), ("r_bounds", opts.r_bounds)] {
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
            return Err(Error::Input(format!("{name} must satisfy 0 < lo < hi < inf, got ({lo}, {hi})")));
        }
    }
    Ok((beta_bounds, opts.r_bounds))
}

/// Above this many samples the search runs first on an evenly spaced subsample of this size.
pub const COARSE_SAMPLES: usize = 20_000;
/// The same for the dense path, whose evaluations cost O(n^3).
pub const COARSE_SAMPLES_DENSE: usize = 500;

/// Starting points: the best distinct points of a log grid, per order.
fn starts(
    rec: &Record,
    st: Option<&grid::Stats>,
    opts: &Options,
    lo: [f64; 2],
    hi: [f64; 2],
) -> Result<Vec<(usize, [f64; 2])>> {
    let bgrid = grid(lo[0], hi[0], opts.grid.0);
    let rgrid = grid(lo[1], hi[1], opts.grid.1);
    let mut points: Vec<(usize, [f64; 2])> = Vec::new();
    for &q in &opts.orders {
        for &b in &bgrid {
            points.extend(rgrid.iter().map(|&r| (q, [b, r])));
        }
    }
    let values: Vec<f64> = points.par_iter().map(|&(q, x)| objective(opts.method, q, rec, st, x, false).0).collect();
    let mut runs = Vec::new();
    for &q in &opts.orders {
        let mut cand: Vec<(f64, [f64; 2])> = points
            .iter()
            .zip(&values)
            .filter(|((pq, _), v)| *pq == q && v.is_finite())
            .map(|((_, x), &v)| (v, *x))
            .collect();
        cand.sort_by(|a, b| a.0.total_cmp(&b.0));
        runs.extend(cand.into_iter().take(opts.starts.max(1)).map(|(_, x)| (q, x)));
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
fn descend(
    rec: &Record,
    st: Option<&grid::Stats>,
    opts: &Options,
    runs: &[(usize, [f64; 2])],
    lo: [f64; 2],
    hi: [f64; 2],
) -> Vec<(usize, Minimum)> {
    runs.par_iter()
        .map(|&(q, x0)| (q, minimize(|x, grad| objective(opts.method, q, rec, st, x, grad), x0, lo, hi, opts.max_iter)))
        .collect()
}

fn best_of(minima: &[(usize, Minimum)], q: usize) -> Option<&Minimum> {
    minima.iter().filter(|(mq, m)| *mq == q && m.f.is_finite()).map(|(_, m)| m).min_by(|a, b| a.f.total_cmp(&b.f))
}

/// Identify (q, lam, beta, tau) and c for a record (method.md section 3).
pub fn fit(rec: &Record, opts: &Options) -> Result<Fit> {
    let (beta_bounds, r_bounds) = check_options(opts, rec)?;
    for &q in &opts.orders {
        StableSpline::new(q, 1.0)?;
    }
    if opts.method == Method::Dense {
        crate::dense::check_size(rec.len(), &rec.input)?;
    }
    let lo = [beta_bounds.0.ln(), r_bounds.0.ln()];
    let hi = [beta_bounds.1.ln(), r_bounds.1.ln()];
    // The grid statistics are built once; evaluations on them cost O(p^3) whatever n, so the
    // grid path needs no subsample stage.
    let st = match opts.method {
        Method::Grid => Some(grid::Stats::new(rec, &opts.lag_grid.build(rec)?)?),
        _ => None,
    };
    let st = st.as_ref();
    let coarse_n = match opts.method {
        Method::Structured => COARSE_SAMPLES,
        Method::Dense => COARSE_SAMPLES_DENSE,
        Method::Grid => usize::MAX,
    };
    let minima = if rec.len() > coarse_n {
        // Long record: search on an evenly spaced subsample, then descend on the full
        // record from each order's coarse optimum (a few full-data evaluations).
        let coarse = rec.subsample(coarse_n);
        let runs = starts(&coarse, None, opts, lo, hi)?;
        let coarse_minima = descend(&coarse, None, opts, &runs, lo, hi);
        let refined: Vec<(usize, [f64; 2])> =
            opts.orders.iter().filter_map(|&q| best_of(&coarse_minima, q).map(|m| (q, m.x))).collect();
        descend(rec, None, opts, &refined, lo, hi)
    } else {
        let runs = starts(rec, st, opts, lo, hi)?;
        descend(rec, st, opts, &runs, lo, hi)
    };
    let mut per_order: Vec<OrderFit> = Vec::new();
    for &q in &opts.orders {
        if let Some(m) = best_of(&minima, q) {
            let tol = 1e-6;
            per_order.push(OrderFit {
                q,
                beta: m.x[0].exp(),
                r: m.x[1].exp(),
                cost: m.f,
                converged: m.converged,
                iterations: m.iterations,
                evaluations: m.evaluations,
                grad_norm: m.grad_norm,
                at_bound: AtBound {
                    beta_lower: m.x[0] <= lo[0] + tol,
                    beta_upper: m.x[0] >= hi[0] - tol,
                    r_lower: m.x[1] <= lo[1] + tol,
                    r_upper: m.x[1] >= hi[1] - tol,
                },
            });
        }
    }
    let best = per_order
        .iter()
        .min_by(|a, b| a.cost.total_cmp(&b.cost))
        .ok_or_else(|| Error::Convergence("no kernel order reached a finite likelihood".into()))?
        .clone();
    finish(rec, st, opts.method, &best, per_order, beta_bounds, r_bounds)
}

/// lam_hat, tau_hat and c* at the chosen optimum.
fn finish(
    rec: &Record,
    st: Option<&grid::Stats>,
    method: Method,
    best: &OrderFit,
    per_order: Vec<OrderFit>,
    beta_bounds: (f64, f64),
    r_bounds: (f64, f64),
) -> Result<Fit> {
    let k = StableSpline::new(best.q, best.beta)?;
    let n = rec.len();
    if let Some(st) = st {
        let noise = Noise::Relative(best.r);
        let (t, _) = grid_terms(&k, st, noise, false)?;
        let lam = t.quad.val() / n as f64;
        let rho = grid::rho(&k, st, noise)?;
        let post = grid::posterior(&k, st, rho)?;
        return Ok(Fit {
            q: best.q,
            lam,
            beta: best.beta,
            tau: rho * lam,
            rho,
            neg_log_likelihood: profiled(n, &t),
            c: post.w.iter().map(|w| w / lam).collect(),
            beta_bounds,
            r_bounds,
            per_order,
            method,
            grid: Some(GridFit { grid: st.grid().clone(), posterior: post }),
        });
    }
    let t = terms(method, &k, rec, Noise::Relative(best.r), true)?;
    let lam = t.quad.val() / n as f64;
    let rho = Noise::Relative(best.r).rho(&k, rec);
    let alpha = t.alpha.as_ref().ok_or_else(|| Error::Numerical("alpha was not computed".into()))?;
    let c: Vec<f64> = alpha.iter().map(|a| a / lam).collect();
    Ok(Fit {
        q: best.q,
        lam,
        beta: best.beta,
        tau: rho * lam,
        rho,
        neg_log_likelihood: profiled(n, &t),
        c,
        beta_bounds,
        r_bounds,
        per_order,
        method,
        grid: None,
    })
}
