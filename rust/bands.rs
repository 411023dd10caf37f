//! Posterior covariances of the identified model's responses (docs/method.md section 11).
//!
//! Conditioned on the identified hyperparameters (empirical Bayes), every response is a linear
//! functional f of g, and
//!     Cov(f, f' | y) = lam [k(f, f') - v_f' Sigma1^-1 v_f'],   v_f = Cov1(f, y),
//! with Sigma = lam Sigma1 (Sigma1 = O1 + rho I, plus rho_ou E with coloured noise). Each path
//! solves against its own factor of Sigma1:
//! - dense: the Cholesky factor L, Z = L^-1 V;
//! - structured: the sweep's L D L', one forward pass per block of right-hand sides, O(n p)
//!   per column, the columns generated per sample (for a step record, from the split form of
//!   K2 and K1: O(q) per sample and column after O(q) exponentials per sample);
//! - grid: the likelihood depends on y through A'A, so A' Sigma1^-1 A = X'X with
//!   X = L_M^-1 R (M = rho I + R K2 R' = L_M L_M', A'A = R'R): (p + 1) x (p + 1) algebra.

use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Accum, Mat, Par, Side};
use num_complex::Complex64 as C64;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::grid::{self, LagGrid, Stats};
use crate::input::{Excitation, Kind};
use crate::kernel::{StableSpline, MAX_ORDER};
use crate::likelihood::Method;
use crate::noise::{Noise, Ou};
use crate::okernel::{active, cross, output_kernel};
use crate::record::{check_finite, Record};
use crate::response::laplace_data;
use crate::structured::{self, Factors};

/// Columns solved together in one pass of the structured sweep (and one rayon task).
const CHUNK: usize = 128;

/// A posterior variance below -NEG_TOL of its prior is not rounding: Sigma1 is too
/// ill-conditioned for the bands.
const NEG_TOL: f64 = 1e-8;

enum Factor {
    /// Lower Cholesky factor of Sigma1.
    Dense(Mat<f64>),
    Structured(Factors),
    /// X = L_M^-1 R, and the grid.
    Grid(Mat<f64>, LagGrid),
}

/// The posterior covariance of the model identified on (t, input) with kernel `k`, lam and
/// the noise ratios: built once (one factorisation), then queried.
pub struct Covariance {
    k: StableSpline<f64>,
    lam: f64,
    rho: f64,
    ou: Option<(f64, f64)>,
    /// The record's times and input (y unused).
    rec: Record,
    factor: Factor,
}

/// What to compute for each query point.
pub enum Query<'a> {
    /// The exact GP functional: outputs for `input` at these times (an impulse at 0 gives g,
    /// a unit step at 0 the step response).
    Output(&'a Excitation, &'a [f64]),
    /// A predicted output for `input` at these times, as the likelihood models it: on the lag
    /// grid the step response interpolated on the knots (and S(L) beyond L); else as `Output`.
    Predict(&'a Excitation, &'a [f64]),
    /// G(j omega): real and imaginary parts, [Re_0, Im_0, Re_1, Im_1, ...].
    Frequency(&'a [f64]),
}

impl Query<'_> {
    fn columns(&self) -> usize {
        match self {
            Query::Output(_, at) | Query::Predict(_, at) => at.len(),
            Query::Frequency(w) => 2 * w.len(),
        }
    }

    /// Columns in one block of the result: 2 (Re, Im) per frequency, 1 per output.
    fn block(&self) -> usize {
        match self {
            Query::Frequency(_) => 2,
            _ => 1,
        }
    }

    /// v = Cov1(query columns c0.., the output at time `t` driven by `input`) into `out`
    /// (c0 even for frequencies).
    fn cross_into(&self, k: &StableSpline<f64>, input: &Excitation, t: f64, c0: usize, out: &mut [f64]) {
        match self {
            Query::Output(e, at) | Query::Predict(e, at) => {
                for (o, &a) in out.iter_mut().zip(&at[c0..]) {
                    *o = cross(k, e, a, input, t);
                }
            }
            Query::Frequency(omega) => {
                for (pair, &w) in out.chunks_mut(2).zip(&omega[c0 / 2..]) {
                    let l = laplace_data(k, input, t, C64::new(0.0, w));
                    pair[0] = l.re;
                    pair[1] = l.im;
                }
            }
        }
    }

    /// Prior covariance at lam = 1 within blocks of `block` columns (row-major per block).
    fn prior(&self, k: &StableSpline<f64>, block: usize) -> Vec<f64> {
        match self {
            Query::Output(e, at) | Query::Predict(e, at) => {
                let mut out = Vec::with_capacity(at.len() * block);
                for b in at.chunks(block) {
                    for &x in b {
                        out.extend(b.iter().map(|&y| cross(k, e, x, e, y)));
                    }
                }
                out
            }
            Query::Frequency(omega) => omega.iter().flat_map(|&w| frequency_prior(k, w)).collect(),
        }
    }
}

/// Prior covariance of (Re G(j w), Im G(j w)) at lam = 1, row-major 2 x 2, from
/// E[G conj G] = sum_h gam_h 2 m_h / ((h + m_h) (beta^2 m_h^2 + w^2)) and
/// E[G G] = sum_h 2 gam_h / ((beta m_h + j w) (beta (h + m_h) + 2 j w)) (method.md section 11).
fn frequency_prior(k: &StableSpline<f64>, w: f64) -> [f64; 4] {
    let b = k.beta;
    let (mut e_abs, mut e_sq) = (0.0, C64::new(0.0, 0.0));
    for h in 0..k.q {
        let (m, hf) = (k.m[h], h as f64);
        e_abs += k.gam[h] * 2.0 * m / ((hf + m) * (b * b * m * m + w * w));
        e_sq += 2.0 * k.gam[h] / (C64::new(b * m, w) * C64::new(b * (hf + m), 2.0 * w));
    }
    if w == 0.0 {
        // G(0) is real: no rounding left in Im's variance.
        return [e_abs, 0.0, 0.0, 0.0];
    }
    let c = e_sq.im / 2.0;
    [(e_abs + e_sq.re) / 2.0, c, c, (e_abs - e_sq.re) / 2.0]
}

impl Covariance {
    /// Factor Sigma1 for the record (t, input) at (beta, rho) and the coloured-noise term
    /// (rho_ou, ell), on `method`'s path (with the model's lag grid `knots` for method grid).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        method: Method,
        k: StableSpline<f64>,
        lam: f64,
        t: &[f64],
        input: &Excitation,
        rho: f64,
        ou: Option<(f64, f64)>,
        knots: Option<&[f64]>,
    ) -> Result<Self> {
        if !(lam.is_finite() && lam > 0.0 && rho.is_finite() && rho > 0.0) {
            return Err(Error::Input(format!("lam and rho must be positive and finite, got {lam:e} and {rho:e}")));
        }
        let rec = Record::new(t, &vec![0.0; t.len()], input.clone())?;
        let factor = match method {
            Method::Dense => {
                crate::dense::check_size(rec.len(), &rec.input)?;
                let mut s = output_kernel(&k, &rec.input, &rec.t);
                let n = rec.len();
                for j in 0..n {
                    s[(j, j)] += rho;
                    if let Some((r, ell)) = ou {
                        for i in 0..n {
                            s[(i, j)] += r * (-(rec.t[i] - rec.t[j]).abs() / ell).exp();
                        }
                    }
                }
                let llt = s.llt(Side::Lower).map_err(|_| Error::NotPositiveDefinite { pivot: 0, value: f64::NAN })?;
                Factor::Dense(llt.L().to_owned())
            }
            Method::Structured => {
                let ou = ou.map(|(r, ell)| Ou { var: Noise::Rho(r), ell });
                Factor::Structured(structured::factors(&k, &rec, Noise::Rho(rho), ou)?)
            }
            Method::Grid => {
                if ou.is_some() {
                    return Err(Error::Input("the lag-grid path has white noise only".into()));
                }
                let knots = knots.ok_or_else(|| Error::Input("method grid needs the model's lag grid".into()))?;
                let grid = LagGrid::new(knots.to_vec())?;
                let st = Stats::new(&rec, &grid)?;
                Factor::Grid(grid::covariance_factor(&k, &st, rho)?, grid)
            }
        };
        Ok(Self { k, lam, rho, ou, rec, factor })
    }

    /// Sigma1^-1 1 at lam = 1 (per sample; on the grid the knot weights A' Sigma1^-1 1): the
    /// estimator's response to a constant offset of the data, which carries the baseline's
    /// error into every response (docs/method.md section 11).
    pub fn offset_weights(&self) -> Result<Vec<f64>> {
        let ones = Record { y: vec![1.0; self.rec.len()], ..self.rec.clone() };
        let ou = self.ou.map(|(r, ell)| Ou { var: Noise::Rho(r), ell });
        match &self.factor {
            Factor::Grid(_, grid) => {
                let st = Stats::new(&ones, grid)?;
                let (_, w) = grid::terms(&self.k, &st, Noise::Rho(self.rho), true)?;
                w.ok_or_else(|| Error::Numerical("the grid weights were not computed".into()))
            }
            Factor::Dense(l) => {
                let mut x = Mat::<f64>::from_fn(ones.len(), 1, |_, _| 1.0);
                solve_lower_triangular_in_place(l.as_ref(), x.as_mut(), Par::rayon(0));
                faer::linalg::triangular_solve::solve_upper_triangular_in_place(l.transpose(), x.as_mut(), Par::rayon(0));
                Ok(x.col(0).iter().copied().collect())
            }
            Factor::Structured(_) => {
                let want = crate::noise::Want { alpha: true, loo: false };
                structured::terms(&self.k, &ones, Noise::Rho(self.rho), ou, want)?
                    .alpha
                    .ok_or_else(|| Error::Numerical("the sweep returned no alpha".into()))
            }
        }
    }

    /// Posterior variances of the columns of `q`; for frequencies the covariance of (Re, Im),
    /// [var Re, cov, cov, var Im] per frequency.
    pub fn variances(&self, q: &Query) -> Result<Vec<f64>> {
        self.blocks(q, q.block())
    }

    /// The full posterior covariance (row-major) of the columns of an output query, to draw samples.
    pub fn covariance(&self, q: &Query) -> Result<Vec<f64>> {
        if matches!(q, Query::Frequency(_)) {
            return Err(Error::Input("the full covariance is for outputs (impulse, step, predicted output)".into()));
        }
        let ncol = q.columns();
        let mut out = self.blocks(q, ncol.max(1))?;
        // The two triangles round differently.
        for i in 0..ncol {
            for j in 0..i {
                let m = 0.5 * (out[i * ncol + j] + out[j * ncol + i]);
                out[i * ncol + j] = m;
                out[j * ncol + i] = m;
            }
        }
        Ok(out)
    }

    /// lam (prior - v' Sigma1^-1 v) within blocks of `block` columns.
    fn blocks(&self, q: &Query, block: usize) -> Result<Vec<f64>> {
        match q {
            Query::Output(_, at) | Query::Predict(_, at) => check_finite("t", at)?,
            Query::Frequency(w) => check_finite("omega", w)?,
        }
        let ncol = q.columns();
        let (prior, reduced) = match (&self.factor, q) {
            (Factor::Grid(x, grid), Query::Predict(e, at)) => grid_predict(&self.k, x, grid, e, at, block)?,
            _ => (q.prior(&self.k, block), self.reduced(q, block)?),
        };
        let mut out: Vec<f64> = prior.iter().zip(&reduced).map(|(p, r)| self.lam * (p - r)).collect();
        if let Some(i) = out.iter().position(|x| !x.is_finite()) {
            return Err(Error::Numerical(format!("posterior covariance entry {i} is not finite")));
        }
        // Column c is entry (j, j), j = c % block, of block c / block; rounding is judged
        // against the largest prior variance of its block (Im G(0) has prior 0).
        let diag = |c: usize| (c / block) * block * block + (c % block) * (block + 1);
        for b0 in (0..ncol).step_by(block) {
            let scale = (b0..b0 + block).map(|c| (self.lam * prior[diag(c)]).abs()).fold(0.0, f64::max);
            for c in b0..b0 + block {
                let x = &mut out[diag(c)];
                if *x < 0.0 {
                    if *x < -NEG_TOL * scale {
                        return Err(Error::Numerical(format!(
                            "posterior variance {x:e} < 0 (prior {:e}): Sigma is too ill-conditioned for the bands",
                            self.lam * prior[diag(c)]
                        )));
                    }
                    *x = 0.0;
                }
            }
        }
        Ok(out)
    }

    /// v' Sigma1^-1 v within blocks of `block` columns, per path.
    fn reduced(&self, q: &Query, block: usize) -> Result<Vec<f64>> {
        let ncol = q.columns();
        let (k, input, t) = (&self.k, &self.rec.input, &self.rec.t);
        match &self.factor {
            Factor::Dense(l) => {
                let n = t.len();
                let mut v = Mat::<f64>::zeros(n, ncol);
                let rows: Vec<Vec<f64>> = t
                    .par_iter()
                    .map(|&ti| {
                        let mut r = vec![0.0; ncol];
                        q.cross_into(k, input, ti, 0, &mut r);
                        r
                    })
                    .collect();
                for (i, r) in rows.iter().enumerate() {
                    for (j, x) in r.iter().enumerate() {
                        v[(i, j)] = *x;
                    }
                }
                solve_lower_triangular_in_place(l.as_ref(), v.as_mut(), Par::rayon(0));
                Ok(grams(&v, block))
            }
            Factor::Grid(x, grid) => {
                let step = Excitation::step(0.0, 1.0)?;
                let kn = &grid.knots()[1..];
                let mut c = Mat::<f64>::zeros(kn.len(), ncol);
                let mut r = vec![0.0; ncol];
                for (j, &kj) in kn.iter().enumerate() {
                    q.cross_into(k, &step, kj, 0, &mut r);
                    for (l, v) in r.iter().enumerate() {
                        c[(j, l)] = *v;
                    }
                }
                let mut y = Mat::<f64>::zeros(x.nrows(), ncol);
                matmul(y.as_mut(), Accum::Replace, x.as_ref(), c.as_ref(), 1.0, Par::Seq);
                Ok(grams(&y, block))
            }
            Factor::Structured(f) => {
                let chunk = if block >= ncol { ncol.max(1) } else { CHUNK - CHUNK % block };
                let starts: Vec<usize> = (0..ncol).step_by(chunk).collect();
                let fast = SplitBasis::new(k, input, t, q);
                let parts: Vec<Vec<f64>> = starts
                    .par_iter()
                    .map(|&c0| {
                        let c1 = (c0 + chunk).min(ncol);
                        let fill = |i: usize, out: &mut [f64]| match &fast {
                            Some(sb) => sb.fill(k, i, c0, out),
                            None => q.cross_into(k, input, t[i], c0, out),
                        };
                        forward_grams(f, t, c1 - c0, block, fill)
                    })
                    .collect();
                Ok(parts.concat())
            }
        }
    }
}

/// V_b' V_b for consecutive blocks of `block` columns of `v` (row-major per block).
fn grams(v: &Mat<f64>, block: usize) -> Vec<f64> {
    let ncol = v.ncols();
    let mut out = Vec::with_capacity(ncol * block);
    for b0 in (0..ncol).step_by(block) {
        for a in b0..b0 + block {
            for c in b0..b0 + block {
                out.push(v.col(a).iter().zip(v.col(c).iter()).map(|(x, y)| x * y).sum());
            }
        }
    }
    out
}

/// The structured path's multi-column solve: z = L^-1 v by the sweep's forward recursion
/// (f_r <- phi_r (f_r + w_r z), z = v - sum_r f_r, states stored by r then column so the
/// column loops vectorise), accumulating z z' / d within blocks.
fn forward_grams(f: &Factors, t: &[f64], ncol: usize, block: usize, fill: impl Fn(usize, &mut [f64])) -> Vec<f64> {
    let p = f.p;
    let mut state = vec![0.0; p * ncol];
    let (mut z, mut v) = (vec![0.0; ncol], vec![0.0; ncol]);
    let mut out = vec![0.0; ncol * block];
    let mut phi = [0.0; 10];
    for i in 0..t.len() {
        fill(i, &mut v);
        if i > 0 {
            f.transport(t, i, &mut phi);
            let wp = &f.w[(i - 1) * p..i * p];
            for r in 0..p {
                let (ph, w) = (phi[r], wp[r]);
                for (x, zz) in state[r * ncol..(r + 1) * ncol].iter_mut().zip(&z) {
                    *x = ph * (*x + w * zz);
                }
            }
        }
        z.copy_from_slice(&v);
        for r in 0..p {
            for (zz, x) in z.iter_mut().zip(&state[r * ncol..(r + 1) * ncol]) {
                *zz -= x;
            }
        }
        let inv_d = 1.0 / f.d[i];
        if block == 1 {
            for (o, zz) in out.iter_mut().zip(&z) {
                *o += zz * zz * inv_d;
            }
        } else {
            for (b, o) in z.chunks(block).zip(out.chunks_mut(block * block)) {
                for (a, za) in b.iter().enumerate() {
                    let s = za * inv_d;
                    for (c, zc) in b.iter().enumerate() {
                        o[a * block + c] += s * zc;
                    }
                }
            }
        }
    }
    out
}

/// Below this beta * max(lag, query lag) the pair is evaluated in closed form: the split forms
/// lose ~eps / (beta tau) of K2(tau, a) when both lags are small (a far from tau they are exact
/// to rounding, as the value then carries the size of the split parts).
const SPLIT_MIN_BETA_LAG: f64 = 0.1;

/// Right-hand sides for a single-step record and single-component output queries from the
/// split forms (method.md sections 2 and 11): with data lag a and query lag tau,
/// v = alpha . [F(a), G_h(a)] for a <= tau and beta . [1, e^(-beta m_h a)] for a > tau, so a
/// column costs O(q) per sample once the per-sample parts are computed (in parallel, once).
/// Coefficients are stored by term then column (weights folded in), so the column loop is a
/// branch-free select that vectorises.
struct SplitBasis {
    q: usize,
    /// Per sample: lag a, F(a), G_h(a), e^(-beta m_h a) (2 + 2q entries).
    rows: Vec<f64>,
    kind: Kind,
    tau: Vec<f64>,
    /// Per column: the weight w0 w_query (0 for a column the input does not reach).
    weight: Vec<f64>,
    /// (q + 1) x ncol each.
    alpha: Vec<f64>,
    beta: Vec<f64>,
}

impl SplitBasis {
    fn new(k: &StableSpline<f64>, input: &Excitation, t: &[f64], q: &Query) -> Option<Self> {
        let (Query::Output(e, at) | Query::Predict(e, at)) = q else { return None };
        let ((d0, w0), (dq, wq)) = (input.single()?, e.single()?);
        if input.kind != Kind::Step {
            return None;
        }
        let qo = k.q;
        let width = 2 + 2 * qo;
        let rows: Vec<f64> = t
            .par_iter()
            .flat_map_iter(|&ti| {
                let a = ti - d0;
                let mut r = vec![0.0; width];
                r[0] = a;
                if a > 0.0 {
                    let (g, ex) = r[2..].split_at_mut(qo);
                    r[1] = k.step_split(a, g, ex);
                }
                r
            })
            .collect();
        let (b, bigb, ncol) = (k.beta, k.big_b(), at.len());
        let (mut alpha, mut beta) = (vec![0.0; (qo + 1) * ncol], vec![0.0; (qo + 1) * ncol]);
        let tau: Vec<f64> = at.iter().map(|&tq| tq - dq).collect();
        let weight: Vec<f64> = tau.iter().map(|&x| if active(e.kind, x) { w0 * wq } else { 0.0 }).collect();
        for (c, &tau) in tau.iter().enumerate() {
            let w = weight[c];
            if w == 0.0 {
                continue; // a zero column
            }
            let mut set = |h: usize, a: f64, bt: f64| {
                alpha[h * ncol + c] = w * a;
                beta[h * ncol + c] = w * bt;
            };
            match e.kind {
                Kind::Step => {
                    let (mut g, mut ex) = ([0.0; MAX_ORDER], [0.0; MAX_ORDER]);
                    let f = k.step_split(tau, &mut g[..qo], &mut ex[..qo]);
                    set(0, 1.0, f);
                    for h in 0..qo {
                        set(h + 1, ex[h], g[h]);
                    }
                }
                Kind::Impulse => {
                    let mut c0 = 0.0;
                    for h in 0..qo {
                        let bm = b * k.m[h];
                        let em = (-bm * tau).exp();
                        c0 += k.gam[h] * (em * k.phi(h, tau) + (-bigb * tau).exp() / bm);
                        set(h + 1, -bm * em, -k.gam[h] * (-b * h as f64 * tau).exp() / bm);
                    }
                    set(0, 0.0, c0);
                }
            }
        }
        Some(Self { q: qo, rows, kind: e.kind, tau, weight, alpha, beta })
    }

    fn fill(&self, k: &StableSpline<f64>, i: usize, c0: usize, out: &mut [f64]) {
        let (q, ncol) = (self.q, self.tau.len());
        let r = &self.rows[i * (2 + 2 * q)..(i + 1) * (2 + 2 * q)];
        let a = r[0];
        if a <= 0.0 {
            out.fill(0.0);
            return;
        }
        // prefix form alpha . [F, G_h], suffix form beta . [1, E_h], then a select; in pieces of
        // 64 columns so the two partial sums live on the stack
        for (piece, out) in out.chunks_mut(64).enumerate() {
            let b0 = c0 + 64 * piece;
            let m = out.len();
            let (mut pre, mut suf) = ([0.0f64; 64], [0.0f64; 64]);
            let (pre, suf) = (&mut pre[..m], &mut suf[..m]);
            for h in 0..=q {
                let (x, y) = if h == 0 { (r[1], 1.0) } else { (r[1 + h], r[1 + q + h]) };
                let (ca, cb) = (&self.alpha[h * ncol + b0..h * ncol + b0 + m], &self.beta[h * ncol + b0..h * ncol + b0 + m]);
                for (p, c) in pre.iter_mut().zip(ca) {
                    *p += c * x;
                }
                for (s, c) in suf.iter_mut().zip(cb) {
                    *s += c * y;
                }
            }
            for ((o, t), (p, s)) in out.iter_mut().zip(&self.tau[b0..b0 + m]).zip(pre.iter().zip(suf.iter())) {
                *o = if a <= *t { *p } else { *s };
            }
        }
        if k.beta * a < SPLIT_MIN_BETA_LAG {
            // both lags small: the closed form (few samples, at the start of the record)
            for (c, o) in (c0..).zip(out.iter_mut()) {
                let t = self.tau[c];
                if self.weight[c] != 0.0 && k.beta * t < SPLIT_MIN_BETA_LAG {
                    *o = self.weight[c] * crate::okernel::pair_kernel(k, self.kind, t, Kind::Step, a);
                }
            }
        }
    }
}

/// Prior and reduced blocks of predicted outputs on the lag grid: the output is a' s with a
/// the design row (grid::design), so Cov1 = a'K2a' and v = K2 a against s.
fn grid_predict(
    k: &StableSpline<f64>,
    x: &Mat<f64>,
    grid: &LagGrid,
    e: &Excitation,
    at: &[f64],
    block: usize,
) -> Result<(Vec<f64>, Vec<f64>)> {
    let a = grid::design(e, grid, at)?;
    let k2 = grid::knot_kernel_mat(k, grid);
    let mut c = Mat::<f64>::zeros(grid.p(), at.len());
    matmul(c.as_mut(), Accum::Replace, k2.as_ref(), a.transpose(), 1.0, Par::Seq);
    let mut prior = Vec::with_capacity(at.len() * block);
    for b0 in (0..at.len()).step_by(block) {
        for i in b0..b0 + block {
            for j in b0..b0 + block {
                prior.push(a.row(i).iter().zip(c.col(j).iter()).map(|(u, v)| u * v).sum());
            }
        }
    }
    let mut y = Mat::<f64>::zeros(x.nrows(), at.len());
    matmul(y.as_mut(), Accum::Replace, x.as_ref(), c.as_ref(), 1.0, Par::Seq);
    Ok((prior, grams(&y, block)))
}
