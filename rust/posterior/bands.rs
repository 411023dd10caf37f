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
use crate::likelihood::grid::{self, LagGrid, Stats};
use crate::input::{Excitation, Kind};
use crate::kernels::{splits, AnyKernel, Kernel, MAX_RANK};
use crate::likelihood::Method;
use crate::noise::whiten::GridNoise;
use crate::noise::{Noise, Ou};
use crate::kernels::okernel::{active, cross, output_kernel};
use crate::record::{check_finite, Record};
use crate::posterior::response::laplace_data;
use crate::likelihood::structured::{self, Factors};

/// Columns solved together in one pass of the structured sweep (and one rayon task).
const CHUNK: usize = 128;

/// A posterior variance below -NEG_TOL of its prior is not rounding: Sigma1 is too
/// ill-conditioned for the bands.
const NEG_TOL: f64 = 1e-8;

enum Factor {
    /// A factor of Sigma1 over the samples.
    Samples(SampleFactor),
    /// The lag grid: a several-input model with one channel (lam_0 = lam, tau = rho lam).
    Grid(JointCovariance),
}

enum SampleFactor {
    /// Lower Cholesky factor of Sigma1.
    Dense(Mat<f64>),
    Structured(Factors),
}

/// The posterior covariance of the model identified on (t, input) with kernel `k`, lam and
/// the noise ratios: built once (one factorisation), then queried.
pub struct Covariance {
    k: AnyKernel<f64>,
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
    fn cross_into(&self, k: &AnyKernel<f64>, input: &Excitation, t: f64, c0: usize, out: &mut [f64]) {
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
    fn prior(&self, k: &AnyKernel<f64>, block: usize) -> Vec<f64> {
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
/// E[G conj G] = sum_h c_h 2 mu_h / (B (mu_h^2 + w^2)) and
/// E[G G] = sum_h 2 c_h / ((mu_h + j w) (B + 2 j w)) (method.md section 11).
fn frequency_prior(k: &AnyKernel<f64>, w: f64) -> [f64; 4] {
    let bb = k.diag_rate();
    let (mut e_abs, mut e_sq) = (0.0, C64::new(0.0, 0.0));
    for h in 0..k.rank() {
        let m = k.mu(h);
        e_abs += k.c(h) * 2.0 * m / (bb * (m * m + w * w));
        e_sq += 2.0 * k.c(h) / (C64::new(m, w) * C64::new(bb, 2.0 * w));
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
        k: AnyKernel<f64>,
        lam: f64,
        t: &[f64],
        input: &Excitation,
        rho: f64,
        ou: Option<(f64, f64)>,
        knots: Option<&[f64]>,
    ) -> Result<Self> {
        Self::on_record(method, k, lam, Record::new(t, &vec![0.0; t.len()], input.clone())?, rho, ou, knots)
    }

    /// [`Covariance::new`] on a record's times, input and white-noise weights (its y is not used).
    pub fn on_record(
        method: Method,
        k: AnyKernel<f64>,
        lam: f64,
        rec: Record,
        rho: f64,
        ou: Option<(f64, f64)>,
        knots: Option<&[f64]>,
    ) -> Result<Self> {
        if !(lam.is_finite() && lam > 0.0 && rho.is_finite() && rho > 0.0) {
            return Err(Error::Input(format!("lam and rho must be positive and finite, got {lam:e} and {rho:e}")));
        }
        let factor = match method {
            Method::Dense => {
                crate::likelihood::dense::check_size(rec.len(), &rec.input)?;
                let mut s = output_kernel(&k, &rec.input, &rec.t);
                crate::likelihood::dense::add_noise(&mut s, &rec, rho, ou.map(|(r, ell)| (r, 1.0 / ell)));
                let llt = s.llt(Side::Lower).map_err(|_| Error::NotPositiveDefinite { pivot: 0, value: f64::NAN })?;
                Factor::Samples(SampleFactor::Dense(llt.L().to_owned()))
            }
            Method::Structured => {
                let ou = ou.map(|(r, ell)| Ou { var: Noise::Rho(r), ell });
                Factor::Samples(SampleFactor::Structured(structured::factors(&k, &rec, Noise::Rho(rho), ou)?))
            }
            Method::Grid => {
                if ou.is_some() {
                    return Err(Error::Input("a single-input lag-grid model has white noise (its OU term is the several-input search's)".into()));
                }
                let knots = knots.ok_or_else(|| Error::Input("method grid needs the model's lag grid".into()))?;
                let joint = JointCovariance::new(vec![k.clone()], vec![lam], rho * lam, &rec.t, vec![rec.input.clone()], vec![knots.to_vec()], GridNoise { weights: rec.weights.clone(), ou: None })?;
                Factor::Grid(joint)
            }
        };
        Ok(Self { k, lam, rho, ou, rec, factor })
    }

    /// Sigma1^-1 1 at lam = 1 (per sample; on the grid the knot weights A' Sigma1^-1 1): the
    /// estimator's response to a constant offset of the data, which carries the baseline's
    /// error into every response (docs/method.md section 11).
    pub fn offset_weights(&self) -> Result<Vec<f64>> {
        let ones = Record { y: vec![1.0; self.rec.len()], offset: None, ..self.rec.clone() };
        let ou = self.ou.map(|(r, ell)| Ou { var: Noise::Rho(r), ell });
        match &self.factor {
            // lam A' Sigma^-1 1 = A' Sigma1^-1 1
            Factor::Grid(joint) => joint.offset_weights(0),
            Factor::Samples(SampleFactor::Dense(l)) => {
                let mut x = Mat::<f64>::from_fn(ones.len(), 1, |_, _| 1.0);
                solve_lower_triangular_in_place(l.as_ref(), x.as_mut(), Par::rayon(0));
                faer::linalg::triangular_solve::solve_upper_triangular_in_place(l.transpose(), x.as_mut(), Par::rayon(0));
                Ok(x.col(0).iter().copied().collect())
            }
            Factor::Samples(SampleFactor::Structured(_)) => {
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
        match &self.factor {
            Factor::Grid(joint) => joint.variances(0, q),
            Factor::Samples(f) => {
                let lag = self.rec.t.last().copied().unwrap_or(0.0) - self.rec.input.start();
                resolvable(q, lag, |q| self.blocks(f, q, q.block()))
            }
        }
    }

    /// The full posterior covariance (row-major) of the columns of an output query, to draw samples.
    pub fn covariance(&self, q: &Query) -> Result<Vec<f64>> {
        if matches!(q, Query::Frequency(_)) {
            return Err(Error::Input("the full covariance is for outputs (impulse, step, predicted output)".into()));
        }
        let f = match &self.factor {
            Factor::Grid(joint) => return joint.covariance(0, q),
            Factor::Samples(f) => f,
        };
        let ncol = q.columns();
        let mut out = self.blocks(f, q, ncol.max(1))?;
        symmetrise(&mut out, ncol);
        Ok(out)
    }

    /// lam (prior - v' Sigma1^-1 v) within blocks of `block` columns.
    fn blocks(&self, f: &SampleFactor, q: &Query, block: usize) -> Result<Vec<f64>> {
        match q {
            Query::Output(_, at) | Query::Predict(_, at) => check_finite("t", at)?,
            Query::Frequency(w) => check_finite("omega", w)?,
        }
        let reduced = self.reduced(f, q, block)?;
        finish(q.prior(&self.k, block), reduced, self.lam, q.columns(), block)
    }

    /// v' Sigma1^-1 v within blocks of `block` columns, per path.
    fn reduced(&self, f: &SampleFactor, q: &Query, block: usize) -> Result<Vec<f64>> {
        let ncol = q.columns();
        let (k, input, t) = (&self.k, &self.rec.input, &self.rec.t);
        match f {
            SampleFactor::Dense(l) => {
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
            SampleFactor::Structured(f) => {
                let chunk = if block >= ncol { ncol.max(1) } else { CHUNK - CHUNK % block };
                let starts: Vec<usize> = (0..ncol).step_by(chunk).collect();
                let split = SplitBasis::new(k, input, t, q);
                let freq = FrequencyBasis::new(k, input, t, q);
                let parts: Vec<Vec<f64>> = starts
                    .par_iter()
                    .map(|&c0| {
                        let c1 = (c0 + chunk).min(ncol);
                        let fill = |i: usize, out: &mut [f64]| match (&split, &freq) {
                            (Some(sb), _) => sb.fill(k, i, c0, out),
                            (_, Some(fb)) => fb.fill(k, input, t[i], i, c0, out),
                            _ => q.cross_into(k, input, t[i], c0, out),
                        };
                        forward_grams(f, t, c1 - c0, block, fill)
                    })
                    .collect();
                Ok(parts.concat())
            }
        }
    }
}

/// The joint posterior of a several-input model on its stacked lag grid (docs/method.md
/// section 11): Sigma = sum_i lam_i A_i K2_i A_i' + tau I (+ tau_ou E, section 10.4), s = [s_1; ...; s_r]. A functional of
/// channel i has c nonzero on block i only; a predicted output of all channels stacks their
/// design rows.
pub struct JointCovariance {
    ks: Vec<AnyKernel<f64>>,
    lams: Vec<f64>,
    tau: f64,
    t: Vec<f64>,
    inputs: Vec<Excitation>,
    grids: Vec<LagGrid>,
    /// The noise, tau (W^-1 + kappa E): the Student-t weights (section 14) and the OU term
    /// (section 10.4), if any.
    noise: GridNoise,
    /// X = L_M^-1 R of the stacked statistics (lam = 1, scales lam_i), rk x P.
    x: Mat<f64>,
    offsets: Vec<usize>,
}

impl JointCovariance {
    pub fn new(
        ks: Vec<AnyKernel<f64>>,
        lams: Vec<f64>,
        tau: f64,
        t: &[f64],
        inputs: Vec<Excitation>,
        knots: Vec<Vec<f64>>,
        noise: GridNoise,
    ) -> Result<Self> {
        if ks.len() != lams.len() || ks.len() != inputs.len() || ks.len() != knots.len() || ks.is_empty() {
            return Err(Error::Input(format!(
                "{} kernels, {} scales, {} inputs and {} lag grids: give one of each per input",
                ks.len(),
                lams.len(),
                inputs.len(),
                knots.len()
            )));
        }
        if !(tau.is_finite() && tau > 0.0) || lams.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
            return Err(Error::Input(format!("tau and every channel's lam must be positive and finite, got {tau:e} and {lams:?}")));
        }
        let grids = knots.into_iter().map(LagGrid::new).collect::<Result<Vec<_>>>()?;
        let st = Stats::multi_whitened(t, &vec![0.0; t.len()], &inputs, &grids, &noise)?;
        let x = grid::covariance_factor_multi(&ks, &lams, &st, tau)?;
        let mut offsets = vec![0];
        for g in &grids {
            offsets.push(offsets.last().copied().unwrap_or(0) + g.p());
        }
        Ok(Self { ks, lams, tau, t: t.to_vec(), inputs, grids, noise, x, offsets })
    }

    fn channel(&self, i: usize) -> Result<()> {
        if i >= self.ks.len() {
            return Err(Error::Input(format!("channel {i} of a model with {} inputs", self.ks.len())));
        }
        Ok(())
    }

    /// Variances (or (Re, Im) blocks for frequencies) of channel i's responses and predicted
    /// outputs (that channel's part alone, on its grid's model).
    pub fn variances(&self, i: usize, q: &Query) -> Result<Vec<f64>> {
        self.channel(i)?;
        resolvable(q, self.grids[i].horizon(), |q| self.blocks(i, q, q.block()))
    }

    /// The full covariance of channel i's output query (row-major), to draw samples.
    pub fn covariance(&self, i: usize, q: &Query) -> Result<Vec<f64>> {
        if matches!(q, Query::Frequency(_)) {
            return Err(Error::Input("the full covariance is for outputs (impulse, step, predicted output)".into()));
        }
        let n = q.columns();
        let mut out = self.blocks(i, q, n.max(1))?;
        symmetrise(&mut out, n);
        Ok(out)
    }

    fn blocks(&self, i: usize, q: &Query, block: usize) -> Result<Vec<f64>> {
        self.channel(i)?;
        match q {
            Query::Output(_, at) | Query::Predict(_, at) => check_finite("t", at)?,
            Query::Frequency(w) => check_finite("omega", w)?,
        }
        let (k, lam, g) = (&self.ks[i], self.lams[i], &self.grids[i]);
        let (ncol, o) = (q.columns(), self.offsets[i]);
        let mut c = Mat::<f64>::zeros(self.x.ncols(), ncol);
        let prior = if let Query::Predict(e, at) = q {
            let (prior, ci) = grid_rows(k, g, e, at, block)?;
            c.as_mut().subrows_mut(o, g.p()).copy_from(ci.as_ref());
            prior
        } else {
            let step = Excitation::step(0.0, 1.0)?;
            let mut r = vec![0.0; ncol];
            for (j, &kj) in g.knots()[1..].iter().enumerate() {
                q.cross_into(k, &step, kj, 0, &mut r);
                for (l, v) in r.iter().enumerate() {
                    c[(o + j, l)] = *v;
                }
            }
            q.prior(k, block)
        };
        // at lam = lam_i: Sigma = lam_i (A blockdiag(K2_j lam_j / lam_i) A' + tau / lam_i I)
        let mut y = Mat::<f64>::zeros(self.x.nrows(), ncol);
        matmul(y.as_mut(), Accum::Replace, self.x.as_ref(), c.as_ref(), lam, Par::Seq);
        let reduced: Vec<f64> = grams(&y, block).iter().map(|r| r / lam).collect();
        finish(prior, reduced, lam, ncol, block)
    }

    /// Variances of the predicted output (all channels) for `inputs` at `at`, as the likelihood
    /// models it (each channel's step response interpolated on its knots).
    pub fn predict_variances(&self, inputs: &[Excitation], at: &[f64]) -> Result<Vec<f64>> {
        check_finite("t", at)?;
        if inputs.len() != self.ks.len() {
            return Err(Error::Input(format!("{} inputs for a model of {}", inputs.len(), self.ks.len())));
        }
        let p = self.x.ncols();
        let mut a = Mat::<f64>::zeros(at.len(), p);
        let mut c = Mat::<f64>::zeros(p, at.len());
        for (i, ((k, g), e)) in self.ks.iter().zip(&self.grids).zip(inputs).enumerate() {
            let ai = grid::design(e, g, at)?;
            let k2 = grid::knot_kernel_mat(k, g);
            let mut ci = Mat::<f64>::zeros(g.p(), at.len());
            matmul(ci.as_mut(), Accum::Replace, k2.as_ref(), ai.transpose(), self.lams[i], Par::Seq);
            let o = self.offsets[i];
            a.as_mut().subcols_mut(o, g.p()).copy_from(ai.as_ref());
            c.as_mut().subrows_mut(o, g.p()).copy_from(ci.as_ref());
        }
        let prior: Vec<f64> = (0..at.len()).map(|j| a.row(j).iter().zip(c.col(j).iter()).map(|(u, v)| u * v).sum()).collect();
        let mut y = Mat::<f64>::zeros(self.x.nrows(), at.len());
        matmul(y.as_mut(), Accum::Replace, self.x.as_ref(), c.as_ref(), 1.0, Par::Seq);
        finish(prior, grams(&y, 1), 1.0, at.len(), 1)
    }

    /// lam_i A_i' Sigma^-1 1: channel i's knot weights for a record of ones (the baseline's effect).
    pub fn offset_weights(&self, i: usize) -> Result<Vec<f64>> {
        self.channel(i)?;
        let st = Stats::multi_whitened(&self.t, &vec![1.0; self.t.len()], &self.inputs, &self.grids, &self.noise)?;
        let (_, w) = grid::terms_multi(&self.ks, &self.lams, &st, Noise::Rho(self.tau), true)?;
        let w = w.ok_or_else(|| Error::Numerical("the grid weights were not computed".into()))?;
        Ok(w[self.offsets[i]..self.offsets[i + 1]].iter().map(|x| x * self.lams[i]).collect())
    }
}

/// Above this omega * lag the phase omega * t of the data's terms carries less than 1e-4 rad of
/// precision in double arithmetic (rounding eps * omega t), and v' Sigma^-1 v with it.
const MAX_PHASE: f64 = 1e12;

/// `run(q)`, after refusing frequencies whose band double precision cannot resolve.
fn resolvable(q: &Query, lag: f64, run: impl Fn(&Query) -> Result<Vec<f64>>) -> Result<Vec<f64>> {
    if let Query::Frequency(omega) = q {
        check_finite("omega", omega)?;
        let top = MAX_PHASE / lag.max(f64::MIN_POSITIVE);
        if let Some(w) = omega.iter().find(|w| w.abs() > top) {
            return Err(Error::Input(format!(
                "omega = {w:e} is beyond the frequencies whose band double precision resolves (|omega| <= {top:e} \
                 for this record: omega times its longest lag <= {MAX_PHASE:e}); ask for the band at lower frequencies \
                 (G there is below 1e-12 of its low-frequency size)"
            )));
        }
    }
    run(q)
}

/// The two triangles of a covariance round differently: average them.
fn symmetrise(out: &mut [f64], n: usize) {
    for i in 0..n {
        for j in 0..i {
            let m = 0.5 * (out[i * n + j] + out[j * n + i]);
            out[i * n + j] = m;
            out[j * n + i] = m;
        }
    }
}

/// lam (prior - reduced), with the diagonal's rounding below zero set to 0 and a numerical error
/// when it is more than rounding (judged against the largest prior variance of the block).
fn finish(prior: Vec<f64>, reduced: Vec<f64>, lam: f64, ncol: usize, block: usize) -> Result<Vec<f64>> {
    let mut out: Vec<f64> = prior.iter().zip(&reduced).map(|(p, r)| lam * (p - r)).collect();
    if let Some(i) = out.iter().position(|x| !x.is_finite()) {
        return Err(Error::Numerical(format!("posterior covariance entry {i} is not finite")));
    }
    // Column c is entry (j, j), j = c % block, of block c / block (Im G(0) has prior 0).
    let diag = |c: usize| (c / block) * block * block + (c % block) * (block + 1);
    for b0 in (0..ncol).step_by(block) {
        let scale = (b0..b0 + block).map(|c| (lam * prior[diag(c)]).abs()).fold(0.0, f64::max);
        for c in b0..b0 + block {
            let x = &mut out[diag(c)];
            if *x < 0.0 {
                if *x < -NEG_TOL * scale {
                    return Err(Error::Numerical(format!(
                        "posterior variance {x:e} < 0 (prior {:e}): Sigma is too ill-conditioned for the bands",
                        lam * prior[diag(c)]
                    )));
                }
                *x = 0.0;
            }
        }
    }
    Ok(out)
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
    fn new(k: &AnyKernel<f64>, input: &Excitation, t: &[f64], q: &Query) -> Option<Self> {
        let (Query::Output(e, at) | Query::Predict(e, at)) = q else { return None };
        let ((d0, w0), (dq, wq)) = (input.single()?, e.single()?);
        if input.kind != Kind::Step {
            return None;
        }
        if !fast_bases(k) {
            return None;
        }
        let qo = k.rank();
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
        let (bigb, ncol) = (k.diag_rate(), at.len());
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
                    let (mut g, mut ex) = ([0.0; MAX_RANK], [0.0; MAX_RANK]);
                    let f = k.step_split(tau, &mut g[..qo], &mut ex[..qo]);
                    set(0, 1.0, f);
                    for h in 0..qo {
                        set(h + 1, ex[h], g[h]);
                    }
                }
                Kind::Impulse => {
                    let mut c0 = 0.0;
                    for h in 0..qo {
                        let bm = k.mu(h);
                        let em = (-bm * tau).exp();
                        c0 += k.c(h) * (k.decayed_phi(h, tau) + (-bigb * tau).exp() / bm);
                        set(h + 1, -bm * em, -k.c(h) * (-k.nu(h) * tau).exp() / bm);
                    }
                    set(0, 0.0, c0);
                }
            }
        }
        Some(Self { q: qo, rows, kind: e.kind, tau, weight, alpha, beta })
    }

    fn fill(&self, k: &AnyKernel<f64>, i: usize, c0: usize, out: &mut [f64]) {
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
        if k.beta() * a < SPLIT_MIN_BETA_LAG {
            // both lags small: the closed form (few samples, at the start of the record)
            for (c, o) in (c0..).zip(out.iter_mut()) {
                let t = self.tau[c];
                if self.weight[c] != 0.0 && k.beta() * t < SPLIT_MIN_BETA_LAG {
                    *o = self.weight[c] * crate::kernels::okernel::pair_kernel(k, self.kind, t, Kind::Step, a);
                }
            }
        }
    }
}

/// The fast bases below rewrite 1 - e^(-nu_h a) over nu_h, which cancels for 0 < nu_h a << 1:
/// they need every nu_h = 0 or nu_h >= beta (the stable spline: nu_h = beta h) and the split
/// form ([`splits`], always for nu_h >= 0). Other kernels take the exact per-column path.
fn fast_bases(k: &AnyKernel<f64>) -> bool {
    let beta = k.beta();
    (0..k.rank()).all(|h| {
        let nu = k.nu(h);
        nu == 0.0 || nu >= beta
    }) && splits(k, f64::INFINITY)
}

/// Right-hand sides of G(j omega) for a single-step record: the Laplace transform of K1(., a)
/// (response.rs) rewritten so that a pair (sample, frequency) costs one sincos and O(q) complex
/// products, with E_x = e^(-x a) per sample and Z = e^(-j omega a) (method.md section 11):
///   near_h = [1 - Z E_(beta m_h) (1 + phi_h(a) (s + beta m_h))] / ((s + beta m_h)(s + B)),
///   far_h  = [(1 - Z E_B) / (s + B) - E_(beta m_h) (1 - Z E_(beta h)) / (s + beta h)] / (beta m_h),
///   tail_h = Z E_(beta m_h) phi_h(a) / (s + beta m_h),
/// with (1 - Z) / s = a e^(-j omega a / 2) sinc(omega a / 2) for h = 0. Where |s + B| a < 1 these
/// cancel, and the closed form with its series (response.rs) is used.
struct FrequencyBasis {
    q: usize,
    w0: f64,
    d0: f64,
    omega: Vec<f64>,
    /// Per frequency: 1/(s + B), then 1/(s + beta m_h) and 1/(s + beta h) (h >= 1) for each h.
    inv: Vec<C64>,
    /// Per sample: E_(beta m_h), E_(beta h), phi_h (3q entries) and E_B.
    rows: Vec<f64>,
}

impl FrequencyBasis {
    fn new(k: &AnyKernel<f64>, input: &Excitation, t: &[f64], q: &Query) -> Option<Self> {
        let Query::Frequency(omega) = q else { return None };
        let (d0, w0) = input.single()?;
        if input.kind != Kind::Step {
            return None;
        }
        if !fast_bases(k) {
            return None;
        }
        let qo = k.rank();
        let bigb = k.diag_rate();
        let rows = t
            .par_iter()
            .flat_map_iter(|&ti| {
                let a = (ti - d0).max(0.0);
                let mut r = vec![0.0; 3 * qo + 1];
                for h in 0..qo {
                    let nu = k.nu(h);
                    r[h] = (-k.mu(h) * a).exp();
                    r[qo + h] = (-nu * a).exp();
                    r[2 * qo + h] = crate::kernels::phi(nu, a);
                }
                r[3 * qo] = (-bigb * a).exp();
                r
            })
            .collect();
        let one = C64::new(1.0, 0.0);
        let inv = omega
            .iter()
            .flat_map(|&w| {
                let s = C64::new(0.0, w);
                std::iter::once(one / (s + bigb)).chain((0..qo).flat_map(move |h| {
                    let nu = k.nu(h);
                    let bh = if nu == 0.0 { C64::new(0.0, 0.0) } else { one / (s + nu) };
                    [one / (s + k.mu(h)), bh]
                }))
            })
            .collect();
        Some(Self { q: qo, w0, d0, omega: omega.to_vec(), inv, rows })
    }

    fn fill(&self, k: &AnyKernel<f64>, input: &Excitation, t: f64, i: usize, c0: usize, out: &mut [f64]) {
        let a = t - self.d0;
        if a <= 0.0 {
            out.fill(0.0);
            return;
        }
        let q = self.q;
        let r = &self.rows[i * (3 * q + 1)..(i + 1) * (3 * q + 1)];
        let (em, eh, phi, eb) = (&r[..q], &r[q..2 * q], &r[2 * q..3 * q], r[3 * q]);
        let bigb = k.diag_rate();
        let one = C64::new(1.0, 0.0);
        for (j, (pair, &w)) in out.chunks_mut(2).zip(&self.omega[c0 / 2..]).enumerate() {
            let s = C64::new(0.0, w);
            let inv = &self.inv[(c0 / 2 + j) * (1 + 2 * q)..(c0 / 2 + j + 1) * (1 + 2 * q)];
            let l = if (s + bigb).norm() * a < 1.0 {
                laplace_data(k, input, t, s) * (1.0 / self.w0)
            } else {
                let x = 0.5 * w * a;
                let (sin, cos) = x.sin_cos();
                let zh = C64::new(cos, -sin);
                let z = zh * zh;
                let sinc = if x.abs() < 1e-8 { 1.0 } else { sin / x };
                let ib = inv[0];
                let mut acc = C64::new(0.0, 0.0);
                for h in 0..q {
                    let bm = k.mu(h);
                    let ism = inv[1 + 2 * h];
                    let near = (one - z * em[h] * (one + (s + bm) * phi[h])) * ism * ib;
                    // (1 - Z E_(beta h)) / (s + beta h); for h = 0 the sinc form of (1 - Z) / s
                    let second = if k.nu(h) == 0.0 { zh * (a * sinc) } else { (one - z * eh[h]) * inv[2 + 2 * h] };
                    let far = ((one - z * eb) * ib - second * em[h]) * (1.0 / bm);
                    let tail = z * (em[h] * phi[h]) * ism;
                    acc += (near + far + tail) * k.c(h);
                }
                acc
            };
            pair[0] = self.w0 * l.re;
            pair[1] = self.w0 * l.im;
        }
    }
}

/// Prior (within blocks) and c = K2 a' of predicted outputs on one lag grid: the output is a' s
/// with a the design row (grid::design), so Cov1 = a' K2 a and v = K2 a against s.
fn grid_rows(k: &AnyKernel<f64>, grid: &LagGrid, e: &Excitation, at: &[f64], block: usize) -> Result<(Vec<f64>, Mat<f64>)> {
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
    Ok((prior, c))
}


#[cfg(test)]
mod tests {
    use super::*;

    /// The rewritten transform against response.rs's closed form (with its series) per pair,
    /// over 6 decades of frequency and 5 of lag.
    #[test]
    fn frequency_basis_is_the_closed_form() {
        let input = Excitation::step(0.0, 1.0).unwrap();
        let lags: Vec<f64> = (0..=50).map(|i| 10f64.powf(-3.0 + 5.0 * i as f64 / 50.0)).collect();
        let omega: Vec<f64> = (0..=60).map(|i| 10f64.powf(-3.0 + 6.0 * i as f64 / 60.0)).collect();
        for q in 1..=4 {
            for beta in [0.1, 1.0, 10.0] {
                let k = crate::kernels::Spec::stable_spline(q).build(&[beta]).unwrap();
                let fb = FrequencyBasis::new(&k, &input, &lags, &Query::Frequency(&omega)).unwrap();
                let mut out = vec![0.0; 2 * omega.len()];
                for (i, &a) in lags.iter().enumerate() {
                    fb.fill(&k, &input, a, i, 0, &mut out);
                    for (j, &w) in omega.iter().enumerate() {
                        let exact = laplace_data(&k, &input, a, C64::new(0.0, w));
                        let err = (C64::new(out[2 * j], out[2 * j + 1]) - exact).norm();
                        assert!(err <= 1e-11 * exact.norm(), "q={q} beta={beta} a={a} w={w}: {err:e} of {:e}", exact.norm());
                    }
                }
            }
        }
    }
}
