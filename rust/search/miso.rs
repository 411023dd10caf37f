//! Several inputs (MISO, issue 14 item 3) on the lag grid: y = sum_i A_i s_i + e with the
//! block-diagonal prior blockdiag(lam scale_i K2_i(beta_i)) ([`grid::Stats::multi`],
//! [`grid::terms_multi`]), hyperparameters by the marginal likelihood.
//!
//! lam is profiled out as for one input. The search runs in x = (ln beta_1 .. ln beta_m,
//! ln s_2 .. ln s_m, ln r) (N = 2m): scale_i = s_i / c_i(beta_i) with c_i the kernel scale of
//! input i alone ([`grid::input_scales`]) and s_1 = 1, so s_i is the prior output variance of
//! channel i relative to channel 1's (unit-free: the box does not depend on the inputs' units),
//! and r = rho / sum_i s_i is the noise ratio of the single-input search (search/mod.rs). With one
//! input the cost is the single-input grid cost in the same (beta, r), hence the same fit.
//! One kernel order q is shared by the inputs and chosen among the candidates by the likelihood
//! (per-input orders would multiply the searches by the number of order combinations).
//!
//! Coloured noise (docs/method.md section 10.4): Sigma_n = tau (I + kappa E), the OU term as a
//! ratio kappa to the white noise, so that the statistics whitened by its Kalman filter
//! ([`grid::Stats::multi_whitened`]) serve every (beta_i, s_i, r) at that (kappa, ell). The search
//! runs in (x_white, ln kappa, ln ell) from the white optimum; the gradient in the two noise
//! parameters is a central difference of the cost at fixed x_white (each difference point is one
//! whitening pass, O(n p^2)), on at most [`OU_SEARCH_SAMPLES`] consecutive samples (the middle of the record); the white
//! part is then re-optimised on every sample at the (kappa, ell) found.
//!
//! A long record's white search runs first on a thinned record with coarser lag grids, then once
//! per order on the record from there ([`search::COARSE_KNOTS`]).

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::likelihood::grid::{self, GridSpec, LagGrid, Posterior, Stats};
use crate::input::Excitation;
use crate::kernels::Spec;
use crate::likelihood::{profiled, Noise};
use crate::noise::whiten::{GridNoise, Whitening};
use crate::search::{self, minimize, Minimum, NoiseModel, BETA_HI_SPACING, BETA_LO_SPAN, COARSE_KNOTS, ELL_HI_SPAN, ELL_LO_SPACING, OU_GRID};
use crate::record::Record;
use crate::scalar::{Dual, Real};

/// Most inputs: the optimiser's dimension N = 2m is a compile-time constant, one build per m.
pub const MAX_INPUTS: usize = 4;
/// Default search box of s_i, the prior output variance of channel i relative to channel 1's.
pub const SCALE_BOUNDS: (f64, f64) = (1e-6, 1e6);
/// Search box of kappa = tau_ou / tau: from an OU term 1e-4 of the white noise (white again) to
/// white noise 1e-4 of the OU term's.
pub const KAPPA_BOUNDS: (f64, f64) = (1e-4, 1e4);
/// Starting values of kappa (with ell on OU_GRID.0 points of its box).
pub const KAPPA_STARTS: [f64; 3] = [0.1, 1.0, 10.0];
/// Most samples the OU search runs on (consecutive, the middle of the record); each of its cost
/// evaluations whitens the record's statistics, O(n p^2).
pub const OU_SEARCH_SAMPLES: usize = 5000;
/// Step in ln kappa and ln ell of the central differences of the OU search's gradient (forward
/// differences, half the whitening passes, took 42 iterations where these took 23: q = 3, 3000
/// samples, two inputs).
const OU_STEP: f64 = 1e-4;
/// The free-response channel's lag grid (docs/method.md section 15): FREE_GRID_UNIFORM intervals
/// of the inputs' h0, then growth by FREE_GRID_RATIO (the inputs': 64, 1.04). Its response is one
/// smooth function of the time since the first sample, not a sum over switches. Measured on the 24
/// records not at rest of benches/initial_state_table.py: DC within 0.03 std and -2 log L within
/// 3 nats of the inputs' grid; growth 1.08 or 1.1 moved DC by up to 0.35 std and -2 log L by 11.
/// At 10^6 samples: 209 knots against 344.
pub const FREE_GRID_RATIO: f64 = 1.06;
pub const FREE_GRID_UNIFORM: usize = 32;

#[derive(Clone, Debug)]
pub struct MisoOptions {
    pub orders: Vec<usize>,
    /// (lo, hi) of beta, one pair for every input or one per input; `None`: per input from its
    /// own record, as for one input (BETA_LO_SPAN / span after its start, BETA_HI_SPACING /
    /// median spacing).
    pub beta_bounds: Option<Vec<(f64, f64)>>,
    pub r_bounds: (f64, f64),
    pub scale_bounds: (f64, f64),
    /// Grid points in beta (the same fraction of every input's log box) and in r for the starts;
    /// every s_i starts at 1.
    pub grid: (usize, usize),
    /// Quasi-Newton runs per order, from the best grid points.
    pub starts: usize,
    pub max_iter: usize,
    /// Each input's lag grid is built by this from the record after that input starts.
    pub lag_grid: GridSpec,
    /// Estimate a constant output offset in the likelihood (`Record::offset`, baseline "auto").
    pub offset: bool,
    /// The record holds the samples after this time (None: after the earliest input start); at
    /// most that start. Two fits with the same `start` use the same samples, so their costs
    /// compare: the initial-state choice fits "at rest" this way (python/ctkrs/initial.py).
    pub start: Option<f64>,
    /// White, Ou, or Auto (the OU term kept by [`NoiseModel::bic_prefers_ou`]); no Student-t on the grid.
    pub noise: NoiseModel,
    /// The last input is the free-response channel of a record not at rest (a one-switch step
    /// between the first two samples, docs/method.md section 15), on its own coarser lag grid.
    pub free_response: bool,
}

impl MisoOptions {
    /// The single-input defaults of [`search::Options`].
    pub fn new(orders: Vec<usize>) -> Self {
        let o = search::Options::new(orders, crate::likelihood::Method::Grid);
        Self {
            orders: o.orders,
            beta_bounds: None,
            r_bounds: o.r_bounds,
            scale_bounds: SCALE_BOUNDS,
            grid: o.grid,
            starts: o.starts,
            max_iter: o.max_iter,
            lag_grid: o.lag_grid,
            offset: false,
            start: None,
            noise: NoiseModel::White,
            free_response: false,
        }
    }
}

/// Which end of its box a parameter sits on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Ends {
    pub lower: bool,
    pub upper: bool,
}

/// The optimum for one kernel order.
#[derive(Clone, Debug)]
pub struct MisoOrderFit {
    pub q: usize,
    pub betas: Vec<f64>,
    /// s_i (s_1 = 1).
    pub scales: Vec<f64>,
    pub r: f64,
    /// Profiled cost l_p (eq. 7 at lam_hat).
    pub cost: f64,
    pub converged: bool,
    pub iterations: usize,
    pub evaluations: usize,
    pub grad_norm: f64,
    pub beta_at_bound: Vec<Ends>,
    /// s_1 is fixed: never at a bound.
    pub scale_at_bound: Vec<Ends>,
    pub r_at_bound: Ends,
    /// The OU term (kappa, ell) and where it sits in its box; None for white noise.
    pub ou: Option<(Whitening, Ends, Ends)>,
}

/// One input's channel: the paper's model of a unit step at 0 "sampled" at the knots,
/// E[g_i(t) | y] = lam sum_j c_j K1_i(t, k_j), lam the channel's own prior scale.
#[derive(Clone, Debug)]
pub struct Channel {
    pub beta: f64,
    /// lam_hat scale_i: the prior scale of this channel's kernel (the lam of a one-input fit).
    pub lam: f64,
    /// s_i.
    pub scale: f64,
    pub beta_bounds: (f64, f64),
    pub grid: LagGrid,
    /// w_i = lam c (lam-free weights of the knots) and the step-response posterior.
    pub posterior: Posterior,
}

impl Channel {
    /// The coefficients c of the knots k_1..k_p.
    pub fn c(&self) -> Vec<f64> {
        self.posterior.w.iter().map(|w| w / self.lam).collect()
    }
}

#[derive(Clone, Debug)]
pub struct MisoFit {
    pub q: usize,
    pub lam: f64,
    /// White-noise variance.
    pub tau: f64,
    /// White or Ou (the model chosen), with tau_ou = kappa tau and ell.
    pub noise: NoiseModel,
    pub ou: Option<Whitening>,
    /// tau / lam.
    pub rho: f64,
    pub r: f64,
    /// eq. 7 at the optimum (lam profiled).
    pub neg_log_likelihood: f64,
    pub r_bounds: (f64, f64),
    pub scale_bounds: (f64, f64),
    pub channels: Vec<Channel>,
    pub per_order: Vec<MisoOrderFit>,
    /// The inputs, one per channel.
    pub inputs: Vec<Excitation>,
    /// The samples used (sorted, after the earliest input start), y less the offset.
    pub t: Vec<f64>,
    pub y: Vec<f64>,
    /// The offset's posterior mean and std (units of y; 0 without `MisoOptions::offset`).
    pub offset: f64,
    pub offset_std: f64,
}

impl MisoFit {
    pub fn best(&self) -> &MisoOrderFit {
        self.per_order.iter().find(|o| o.q == self.q).expect("best order is among the candidates")
    }

    /// Predicted output (without baseline) for new inputs, one per channel: the sum of the channels'
    /// grid predictions, O((n' + m) p).
    pub fn predict(&self, inputs: &[Excitation], at: &[f64]) -> Result<Vec<f64>> {
        if inputs.len() != self.channels.len() {
            return Err(Error::Input(format!(
                "{} inputs for a model of {} inputs; give one input per channel, in the order of identification",
                inputs.len(),
                self.channels.len()
            )));
        }
        let mut out = vec![0.0; at.len()];
        for (ch, e) in self.channels.iter().zip(inputs) {
            for (o, v) in out.iter_mut().zip(grid::predict(&ch.grid, &ch.posterior, e, at)?) {
                *o += v;
            }
        }
        Ok(out)
    }
}

/// What the search works on: the grid statistics of all inputs and the boxes.
struct Problem {
    st: Stats,
    beta_bounds: Vec<(f64, f64)>,
    ell_bounds: (f64, f64),
    t: Vec<f64>,
    y: Vec<f64>,
    inputs: Vec<Excitation>,
    grids: Vec<LagGrid>,
    offset: Option<Vec<f64>>,
    /// The record's start (the earliest input's, or the one asked for).
    anchor: Excitation,
}

impl Problem {
    /// The statistics of the samples (t, y) (the record's, or a window of them) whitened by `ou`.
    fn stats(&self, t: &[f64], y: &[f64], ou: Option<Whitening>) -> Result<Stats> {
        Ok(Stats::multi_whitened(t, y, &self.inputs, &self.grids, &GridNoise::ou(ou))?.with_offset(self.offset.clone()))
    }

    /// The problem on `m` evenly spaced samples (those at rest all kept) with the search boxes of the
    /// whole record, and coarser lag grids ([`GridSpec::coarser`]) built from the thinned record (its
    /// sample spacing, which sets h0, is coarser too): the coarse stage of a long record's search
    /// (search::COARSE_KNOTS).
    fn thinned(&self, m: usize, opts: &MisoOptions) -> Result<Problem> {
        let rec = Record { t: self.t.clone(), y: self.y.clone(), input: self.anchor.clone(), offset: self.offset.clone(), weights: None }
            .subsample(m);
        let grids = (0..self.inputs.len())
            .map(|i| {
                let spec = grid_spec(opts, self.inputs.len(), i).coarser();
                spec.build(&Record::new(&rec.t, &rec.y, self.inputs[i].clone())?)
            })
            .collect::<Result<Vec<_>>>()?;
        let st = Stats::multi(&rec.t, &rec.y, &self.inputs, &grids)?.with_offset(rec.offset.clone());
        Ok(Problem { st, grids, t: rec.t, y: rec.y, offset: rec.offset, inputs: self.inputs.clone(), anchor: self.anchor.clone(), beta_bounds: self.beta_bounds.clone(), ell_bounds: self.ell_bounds })
    }
}

/// Input i's lag grid spec (of `m` inputs): `opts.lag_grid`, the free-response channel's own (see
/// FREE_GRID_RATIO).
fn grid_spec(opts: &MisoOptions, m: usize, i: usize) -> GridSpec {
    if opts.free_response && i + 1 == m { free_grid(&opts.lag_grid) } else { opts.lag_grid.clone() }
}

fn problem(t: &[f64], y: &[f64], inputs: &[Excitation], opts: &MisoOptions) -> Result<Problem> {
    let m = inputs.len();
    if opts.orders.is_empty() {
        return Err(Error::Input("orders is empty; pass at least one kernel order, e.g. orders=(1, 2, 3)".into()));
    }
    for &q in &opts.orders {
        Spec::stable_spline(q).build(&[1.0])?;
    }
    search::check_box("r_bounds", opts.r_bounds)?;
    search::check_box("scale_bounds", opts.scale_bounds)?;
    let given = match &opts.beta_bounds {
        Some(b) if b.len() != 1 && b.len() != m => {
            return Err(Error::Input(format!(
                "{} beta_bounds pairs for {m} inputs; give one pair for all inputs or one per input",
                b.len()
            )))
        }
        b => b.clone(),
    };
    let (mut grids, mut beta_bounds) = (Vec::with_capacity(m), Vec::with_capacity(m));
    for (i, e) in inputs.iter().enumerate() {
        let tag = |err: Error| match err {
            Error::Input(msg) => Error::Input(format!("inputs[{i}]: {msg}")),
            other => other,
        };
        grid::supports(e).map_err(|_| {
            Error::Input(format!(
                "inputs[{i}]: several inputs take steps, piecewise-constant or sampled inputs (the lag-grid path); \
                 an impulse is not supported"
            ))
        })?;
        // Each input's record from its own start: its lag grid and beta box as for one input.
        let rec = Record::new(t, y, e.clone()).map_err(tag)?;
        let b = match &given {
            Some(b) => b[if b.len() == 1 { 0 } else { i }],
            None => (BETA_LO_SPAN / rec.span(), BETA_HI_SPACING / rec.median_spacing()),
        };
        search::check_box(&format!("beta_bounds of inputs[{i}]"), b)?;
        beta_bounds.push(b);
        grids.push(grid_spec(opts, m, i).build(&rec).map_err(tag)?);
    }
    for i in 0..m {
        if let Some(j) = (i + 1..m).find(|&j| proportional(&inputs[i], &inputs[j])) {
            return Err(Error::Input(format!(
                "inputs[{i}] and inputs[{j}] change level at the same times in the same proportions: their channels \
                 are not separately identifiable; drop one of them or identify with their sum"
            )));
        }
    }
    let first = inputs.iter().min_by(|a, b| a.start().total_cmp(&b.start())).expect("at least one input");
    let anchor = match opts.start {
        None => first.clone(),
        Some(s) if s.is_finite() && s <= first.start() => Excitation::step(s, 1.0)?,
        Some(s) => {
            return Err(Error::Input(format!(
                "the record start {s} is after the earliest input start {}: the samples between them would be lost",
                first.start()
            )))
        }
    };
    if opts.free_response && inputs[m - 1].len() != 1 {
        return Err(Error::Input(format!(
            "the free-response channel (the last input) must be one step, got an input of {} switches",
            inputs[m - 1].len()
        )));
    }
    let mut rec = Record::new(t, y, anchor)?;
    if opts.offset {
        rec = rec.with_offset(t);
    }
    if opts.noise.heavy_tailed() {
        return Err(Error::Input(
            "Student-t noise is not available for several inputs (their search reweights no samples); use noise white, ou \
             or auto, or identify one input at a time"
                .into(),
        ));
    }
    let st = Stats::multi(&rec.t, &rec.y, inputs, &grids)?.with_offset(rec.offset.clone());
    let ell_bounds = (ELL_LO_SPACING * rec.median_spacing(), ELL_HI_SPAN * rec.span());
    search::check_box("the OU correlation time's box (from the sample spacing and the span)", ell_bounds)?;
    Ok(Problem { st, beta_bounds, ell_bounds, t: rec.t, y: rec.y, inputs: inputs.to_vec(), grids, offset: rec.offset, anchor: rec.input })
}

/// The free-response channel's grid: `spec` (the inputs' one) with FREE_GRID_UNIFORM intervals of
/// its h0 and growth FREE_GRID_RATIO.
fn free_grid(spec: &GridSpec) -> GridSpec {
    GridSpec { uniform: FREE_GRID_UNIFORM, ratio: FREE_GRID_RATIO, ..spec.clone() }
}

/// Whether b = c a for a constant c: the same switch times, proportional level changes.
fn proportional(a: &Excitation, b: &Excitation) -> bool {
    let sorted = |e: &Excitation| {
        let mut v: Vec<(f64, f64)> = e.times.iter().copied().zip(e.weights.iter().copied()).collect();
        v.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1)));
        v
    };
    let (a, b) = (sorted(a), sorted(b));
    let c = b[0].1 / a[0].1;
    a.len() == b.len() && a.iter().zip(&b).all(|(x, y)| x.0 == y.0 && (y.1 - c * x.1).abs() <= 1e-12 * y.1.abs())
}

/// Profiled cost at the parameter values `p` = (beta_1.., s_2.., r) (not their logs).
fn cost<T: Real, const N: usize>(q: usize, st: &Stats, p: [T; N]) -> Result<T> {
    let m = N / 2;
    let ks = (0..m).map(|i| Spec::stable_spline(q).build(&[p[i]])).collect::<Result<Vec<_>>>()?;
    let c = grid::input_scales(&ks, st)?;
    let scales: Vec<T> = (0..m).map(|i| (if i == 0 { T::cst(1.0) } else { p[m + i - 1] }) / c[i]).collect();
    let (terms, _) = grid::terms_multi(&ks, &scales, st, Noise::Relative(p[N - 1]), false)?;
    Ok(profiled(st.n, &crate::likelihood::checked(terms)?))
}

/// Cost and gradient in x (logs); +inf where not finite (never NaN), as the single-input search's objective.
fn objective<const N: usize>(q: usize, st: &Stats, x: [f64; N], grad: bool) -> (f64, [f64; N]) {
    let p = x.map(f64::exp);
    search::finite_or_inf(if grad {
        cost(q, st, std::array::from_fn::<_, N, _>(|i| Dual::<N>::var(p[i], i, p[i]))).map(|l| (l.v, l.d))
    } else {
        cost(q, st, p).map(|l| (l, [0.0; N]))
    })
}

/// Identify a MISO model: one channel per input (all step inputs), in their order.
pub fn fit(t: &[f64], y: &[f64], inputs: &[Excitation], opts: &MisoOptions) -> Result<MisoFit> {
    match inputs.len() {
        0 => Err(Error::Input("no inputs: pass at least one".into())),
        1 => fit_n::<2, 4>(t, y, inputs, opts),
        2 => fit_n::<4, 6>(t, y, inputs, opts),
        3 => fit_n::<6, 8>(t, y, inputs, opts),
        4 => fit_n::<8, 10>(t, y, inputs, opts),
        m => Err(Error::Input(format!("{m} inputs; at most {MAX_INPUTS} are supported"))),
    }
}

/// N = 2m white-noise parameters, NO = N + 2 with the OU term's (ln kappa, ln ell).
fn fit_n<const N: usize, const NO: usize>(t: &[f64], y: &[f64], inputs: &[Excitation], opts: &MisoOptions) -> Result<MisoFit> {
    let m = N / 2;
    let pb = problem(t, y, inputs, opts)?;
    let st = &pb.st;
    let (sb, rb) = (opts.scale_bounds, opts.r_bounds);
    let lo: [f64; N] = std::array::from_fn(|i| match i {
        i if i < m => pb.beta_bounds[i].0.ln(),
        i if i < N - 1 => sb.0.ln(),
        _ => rb.0.ln(),
    });
    let hi: [f64; N] = std::array::from_fn(|i| match i {
        i if i < m => pb.beta_bounds[i].1.ln(),
        i if i < N - 1 => sb.1.ln(),
        _ => rb.1.ln(),
    });
    // Starts: beta_i at the same point of each input's log grid, s_i = 1, r on its grid (with one
    // input, exactly the single-input starting grid).
    let bgrids: Vec<Vec<f64>> = (0..m).map(|i| search::grid(lo[i], hi[i], opts.grid.0)).collect();
    let rgrid = search::grid(lo[N - 1], hi[N - 1], opts.grid.1);
    let mut points: Vec<(usize, [f64; N])> = Vec::new();
    for &q in &opts.orders {
        for j in 0..opts.grid.0.max(1) {
            for &r in &rgrid {
                let x = std::array::from_fn(|i| match i {
                    i if i < m => bgrids[i][j.min(bgrids[i].len() - 1)],
                    i if i < N - 1 => 0.0f64.clamp(lo[i], hi[i]),
                    _ => r,
                });
                points.push((q, x));
            }
        }
    }
    // Quasi-Newton from the best starts of each order.
    let descend = |st: &Stats| -> Result<Vec<(usize, Minimum<N>)>> {
        let runs = search::best_starts(&points, &opts.orders, opts.starts, |q, x| objective(q, st, x, false).0)?;
        Ok(runs.par_iter().map(|&(q, x0)| (q, minimize(|x, grad| objective(q, st, x, grad), x0, lo, hi, opts.max_iter))).collect())
    };
    let coarse = (pb.t.len() > search::COARSE_SAMPLES).then(|| pb.thinned(search::COARSE_SAMPLES, opts));
    let minima: Vec<(usize, Minimum<N>)> = match coarse {
        // A long record: the search on the coarse problem, then one run per order on the record from its
        // coarse optimum (the single-input structured search's two stages, search/mod.rs Search::family).
        Some(Ok(c)) if c.st.p() as f64 <= COARSE_KNOTS * st.p() as f64 => {
            let coarse_minima = descend(&c.st)?;
            let best: Vec<(usize, [f64; N])> = best_per_order(&opts.orders, &coarse_minima).into_iter().map(|(q, mm)| (q, mm.x)).collect();
            best.par_iter().map(|&(q, x0)| (q, minimize(|x, grad| objective(q, st, x, grad), x0, lo, hi, opts.max_iter))).collect()
        }
        // (a subsample that leaves an input too few samples, or one whose grids are about as fine: the
        // search on every sample)
        _ => descend(st)?,
    };
    let best_white = best_per_order(&opts.orders, &minima);
    let whites: Vec<MisoOrderFit> = best_white.iter().map(|&(q, mm)| order_fit(q, mm, lo, hi, None)).collect();
    let white = search::lowest(&whites, |o| o.cost)?;
    if opts.noise == NoiseModel::White {
        return finish(pb, white, whites, opts, None);
    }
    // The OU term searched at the best white order; the other orders at the (kappa, ell) found.
    let &(qw, mw) = best_white.iter().find(|(q, _)| *q == white.q).expect("the best white order has a minimum");
    let forced = opts.noise == NoiseModel::Ou;
    // Each order's OU fit, and the record's statistics whitened at the (kappa, ell) found (built
    // once: the other orders and finish use them).
    let ous = || -> Result<Option<(Vec<MisoOrderFit>, Stats)>> {
        let Some((ou, st_w)) = ou_order::<N, NO>(&pb, qw, mw.x, lo, hi, opts, forced)? else { return Ok(None) };
        let Some((w, ko, eo)) = ou.ou else { return Ok(None) };
        let fits = best_white
            .par_iter()
            .map(|&(q, mm)| {
                if q == qw {
                    return ou.clone();
                }
                let mo = minimize(|x, grad| objective(q, &st_w, x, grad), mm.x, lo, hi, opts.max_iter);
                order_fit(q, &mo, lo, hi, Some((w, ko, eo)))
            })
            .filter(|o| o.cost.is_finite())
            .collect();
        Ok(Some((fits, st_w)))
    };
    // "auto" keeps the white fit when the OU branch fails (a numerically singular whitening, no
    // finite start); a forced OU model reports why.
    let ous = match ous() {
        Ok(o) => o,
        Err(e) if forced => return Err(e),
        Err(_) => None,
    };
    let Some((ous, st_w)) = ous else { return finish(pb, white, whites, opts, None) };
    match search::lowest(&ous, |o| o.cost) {
        Ok(best) if forced || NoiseModel::bic_prefers_ou(pb.st.n, white.cost, best.cost) => finish(pb, best, ous, opts, Some(st_w)),
        Err(e) if forced => Err(e),
        _ => finish(pb, white, whites, opts, None),
    }
}

/// The lowest finite minimum of each order that has one ([`search::best_of`]).
fn best_per_order<'a, const N: usize>(orders: &[usize], minima: &'a [(usize, Minimum<N>)]) -> Vec<(usize, &'a Minimum<N>)> {
    orders.iter().filter_map(|&q| search::best_of(minima, q).map(|mm| (q, mm))).collect()
}

/// The middle `k` of `n` consecutive samples (all when n <= k): consecutive, so that the OU
/// search sees the record's own spacing (a decimated record turns correlation times below its
/// coarser spacing into white noise).
fn window(n: usize, k: usize) -> std::ops::Range<usize> {
    let k = k.min(n);
    let a = (n - k) / 2;
    a..a + k
}

/// The OU search of order q from the white optimum `xw` (see the module note): the best of the
/// starts (kappa in KAPPA_STARTS, ell on its grid, the white part at its optimum), then the
/// quasi-Newton search, on at most OU_SEARCH_SAMPLES consecutive samples; then the white part again on every
/// sample. With the fit, the record's statistics whitened at its (kappa, ell).
/// Unless `forced`, None when no start passes BIC's rule against white noise on its own
/// (on a white-noise record the search then ran for nothing: two inputs, 7200 samples, 47 s
/// against 5 s white; an OU record's starts beat white by hundreds of nats).
fn ou_order<const N: usize, const NO: usize>(
    pb: &Problem,
    q: usize,
    xw: [f64; N],
    lo: [f64; N],
    hi: [f64; N],
    opts: &MisoOptions,
    forced: bool,
) -> Result<Option<(MisoOrderFit, Stats)>> {
    let idx = window(pb.t.len(), OU_SEARCH_SAMPLES);
    let (ts, ys) = (&pb.t[idx.clone()], &pb.y[idx.clone()]);
    let (el, eh) = (pb.ell_bounds.0.ln(), pb.ell_bounds.1.ln());
    let lo_o: [f64; NO] = std::array::from_fn(|i| if i < N { lo[i] } else if i == N { KAPPA_BOUNDS.0.ln() } else { el });
    let hi_o: [f64; NO] = std::array::from_fn(|i| if i < N { hi[i] } else if i == N { KAPPA_BOUNDS.1.ln() } else { eh });
    let whitened = |x: &[f64; NO]| Whitening::new(x[N].exp(), x[N + 1].exp()).and_then(|w| pb.stats(ts, ys, Some(w)));
    let white_part = |x: &[f64; NO]| -> [f64; N] { std::array::from_fn(|i| x[i]) };
    let cost = |x: [f64; NO], grad: bool| -> (f64, [f64; NO]) {
        let Ok(st) = whitened(&x) else { return (f64::INFINITY, [0.0; NO]) };
        let (f, gw) = objective(q, &st, white_part(&x), grad);
        let mut g = [0.0; NO];
        g[..N].copy_from_slice(&gw);
        if grad && f.is_finite() {
            for j in N..NO {
                let at = |d: f64| {
                    let mut xd = x;
                    xd[j] += d;
                    whitened(&xd).map_or(f64::INFINITY, |s| objective(q, &s, white_part(&xd), false).0)
                };
                // one-sided where the other side is not finite (a whitening on the edge of singular)
                g[j] = match (at(OU_STEP), at(-OU_STEP)) {
                    (up, down) if up.is_finite() && down.is_finite() => (up - down) / (2.0 * OU_STEP),
                    (up, _) if up.is_finite() => (up - f) / OU_STEP,
                    (_, down) => (f - down) / OU_STEP,
                };
            }
        }
        if g.iter().all(|v| v.is_finite()) { (f, g) } else { (f64::INFINITY, [0.0; NO]) }
    };
    let ells = search::grid(el, eh, OU_GRID.0);
    let starts: Vec<[f64; NO]> = KAPPA_STARTS
        .iter()
        .flat_map(|&k| ells.iter().map(move |&e| (k, e)))
        .map(|(k, e)| std::array::from_fn(|i| if i < N { xw[i] } else if i == N { k.ln() } else { e }))
        .collect();
    let values: Vec<f64> = starts.par_iter().map(|x| cost(*x, false).0).collect();
    let (x0, &f0) = starts
        .iter()
        .zip(&values)
        .filter(|(_, v)| v.is_finite())
        .min_by(|a, b| a.1.total_cmp(b.1))
        .ok_or_else(|| Error::Numerical("the likelihood with the OU term is not finite at any start".into()))?;
    let windowed = ts.len() < pb.t.len();
    // (on the whole record, the white statistics are the problem's own)
    let white_cost = if windowed { objective(q, &pb.stats(ts, ys, None)?, xw, false).0 } else { objective(q, &pb.st, xw, false).0 };
    if !forced && !NoiseModel::bic_prefers_ou(ts.len(), white_cost, f0) {
        return Ok(None);
    }
    let mut mm = minimize(cost, *x0, lo_o, hi_o, opts.max_iter);
    let w = Whitening::new(mm.x[N].exp(), mm.x[N + 1].exp())?;
    let st = pb.stats(&pb.t, &pb.y, Some(w))?;
    if windowed {
        // The white part on every sample at the (kappa, ell) found.
        let full = minimize(|x, grad| objective(q, &st, x, grad), white_part(&mm.x), lo, hi, opts.max_iter);
        mm.x[..N].copy_from_slice(&full.x);
        mm.f = full.f;
        mm.converged &= full.converged;
        mm.iterations += full.iterations;
        mm.evaluations += full.evaluations;
        mm.grad_norm = full.grad_norm;
    }
    if !mm.f.is_finite() {
        return Err(Error::Convergence("the search with the OU term reached no finite likelihood".into()));
    }
    let ends = |i: usize| Ends { lower: mm.x[i] <= lo_o[i] + BOUND_TOL, upper: mm.x[i] >= hi_o[i] - BOUND_TOL };
    let white = Minimum { x: white_part(&mm.x), f: mm.f, converged: mm.converged, iterations: mm.iterations, evaluations: mm.evaluations, grad_norm: mm.grad_norm };
    Ok(Some((order_fit(q, &white, lo, hi, Some((w, ends(N), ends(N + 1)))), st)))
}

/// Distance in ln of a parameter from its bound within which it counts as on it.
const BOUND_TOL: f64 = 1e-6;

fn order_fit<const N: usize>(q: usize, mm: &Minimum<N>, lo: [f64; N], hi: [f64; N], ou: Option<(Whitening, Ends, Ends)>) -> MisoOrderFit {
    let m = N / 2;
    let ends = |i: usize| Ends { lower: mm.x[i] <= lo[i] + BOUND_TOL, upper: mm.x[i] >= hi[i] - BOUND_TOL };
    MisoOrderFit {
        q,
        betas: (0..m).map(|i| mm.x[i].exp()).collect(),
        scales: (0..m).map(|i| if i == 0 { 1.0 } else { mm.x[m + i - 1].exp() }).collect(),
        r: mm.x[N - 1].exp(),
        cost: mm.f,
        converged: mm.converged,
        iterations: mm.iterations,
        evaluations: mm.evaluations,
        grad_norm: mm.grad_norm,
        beta_at_bound: (0..m).map(ends).collect(),
        scale_at_bound: (0..m).map(|i| if i == 0 { Ends::default() } else { ends(m + i - 1) }).collect(),
        r_at_bound: ends(N - 1),
        ou,
    }
}

/// lam_hat, tau_hat and the channels' posteriors at the chosen optimum; `whitened`: the record's
/// statistics at its OU term (None: white noise, the problem's own).
fn finish(pb: Problem, best: MisoOrderFit, per_order: Vec<MisoOrderFit>, opts: &MisoOptions, whitened: Option<Stats>) -> Result<MisoFit> {
    let ou = best.ou.map(|(w, _, _)| w);
    let st = whitened.as_ref().unwrap_or(&pb.st);
    let ks = best.betas.iter().map(|&b| Spec::stable_spline(best.q).build(&[b])).collect::<Result<Vec<_>>>()?;
    let c = grid::input_scales(&ks, st)?;
    let scales: Vec<f64> = best.scales.iter().zip(&c).map(|(s, ci)| s / ci).collect();
    // rho = r x (the kernel scale of the stacked prior) = r sum_i s_i.
    let rho = best.r * best.scales.iter().sum::<f64>();
    let (terms, _) = grid::terms_multi(&ks, &scales, st, Noise::Rho(rho), false)?;
    let n = st.n;
    let (quad, _, n_eff) = terms.marginal(n);
    let lam = quad / n_eff as f64;
    if !(lam > 0.0 && lam.is_finite()) {
        return Err(Error::Numerical(format!("the profiled scale lam = {lam:e} is not positive and finite")));
    }
    // With the offset: the channels' posteriors on y less its posterior mean (docs/method.md section 12).
    let (delta, var) = terms.offset.map_or((0.0, 0.0), |o| o.posterior());
    let shifted = st.shifted(delta);
    let posts = grid::posterior_multi(&ks, &scales, &shifted, rho)?;
    let channels = posts
        .into_iter()
        .enumerate()
        .map(|(i, posterior)| Channel {
            beta: best.betas[i],
            lam: lam * scales[i],
            scale: best.scales[i],
            beta_bounds: pb.beta_bounds[i],
            grid: st.grids[i].clone(),
            posterior,
        })
        .collect();
    Ok(MisoFit {
        q: best.q,
        lam,
        tau: rho * lam,
        noise: if ou.is_some() { NoiseModel::Ou } else { NoiseModel::White },
        ou,
        rho,
        r: best.r,
        neg_log_likelihood: profiled(n, &terms),
        r_bounds: opts.r_bounds,
        scale_bounds: opts.scale_bounds,
        channels,
        per_order,
        inputs: pb.inputs,
        t: pb.t,
        y: pb.y.iter().map(|v| v - delta).collect(),
        offset: delta,
        offset_std: (lam * var).sqrt(),
    })
}
