//! The lag-grid likelihood (issue 14, method "grid"): any zero-order-hold input, cost
//! independent of n after one pass over the data.
//!
//! With u = u0 + sum_k du_k H(t - d_k), y(t_i) = sum_k du_k S(t_i - d_k), S the step
//! response. S is carried by its values s_j = S(k_j) at knots 0 = k_0 < ... < k_p = L,
//! linearly interpolated, S(a) = S(L) beyond L, S(0) = 0. Then y = A s + e with A n x p,
//! and the prior of s is exact: s ~ N(0, lam K2), K2[j, l] = K2(k_j, k_l).
//!
//! One pass builds [A y]'[A y] (row blocks, never A whole). Its eigendecomposition (columns
//! equilibrated) gives R (r x p, R'R = A'A, r the numerical rank of A: knots no lag reaches
//! and fewer samples than knots are allowed), z (R'z = A'y, z = Q'y of a QR of A) and
//! |y - P_A y|^2; nothing inverts R. With M = rho I_r + R K2 R' (PSD + rho I, so no inverse
//! of K2 either):
//!   log det (A K2 A' + rho I_n) = (n - r) ln rho + log det M   (Sylvester),
//!   y' (A K2 A' + rho I_n)^-1 y = (y'y - z'z) / rho + z' M^-1 z (push-through identity),
//!   A' (A K2 A' + rho I_n)^-1 y = R' M^-1 z.
//! Each evaluation is O(p^3). Several inputs (MISO) stack their blocks, A = [A_1 ... A_r],
//! with the prior blockdiag(scale_i K2_i(beta_i)) ([`Stats::multi`], [`terms_multi`]).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::{Accum, Mat, Par};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::input::{Excitation, Kind};
use crate::kernels::{splits, AnyKernel, Kernel, MAX_RANK};
use crate::noise::whiten::{Gains, GridNoise, Whitening};
use crate::noise::{Noise, OffsetTerms, Terms};
use crate::record::Record;
use crate::scalar::{KahanSum, Real};

/// Default number of uniform intervals of width h0 from lag 0.
pub const DEFAULT_UNIFORM: usize = 64;
/// Default growth factor of the interval width beyond the uniform part.
pub const DEFAULT_RATIO: f64 = 1.04;
/// Most knots of the exact lattice grid chosen by default for samples and switches on one
/// uniform lattice (an evaluation at p = 600 costs ~ 0.1 s).
pub const EXACT_MAX_KNOTS: usize = 600;
/// Default bound of h0 as a fraction of the horizon (GridSpec::finest).
pub const DEFAULT_FINEST: f64 = 1.0 / 2000.0;
/// Most knots accepted (an evaluation costs ~5 p^3 flops, the statistics 8 p^2 bytes each).
pub const MAX_KNOTS: usize = 4000;
/// Rows per block of A: fixed, so the sums (and the result) do not depend on the thread count.
const BLOCK_ROWS: usize = 4096;
/// Rows per block of [`noise_posterior`], whose blocks stay in cache (no sums across them; at
/// 4096 rows, filling them cost 5x the products at 10^6 samples, 343 knots).
const POSTERIOR_ROWS: usize = 256;
/// Eigenvalues of the unit-diagonal D A'A D below this fraction of the largest are dropped:
/// directions of s the data do not see to working precision (A restricted to the others
/// differs from A by at most sqrt(RANK_TOL) of its column scale).
pub const RANK_TOL: f64 = 1e-13;
/// Row blocks folded serially into one Gram matrix by each parallel task.
const TASK_BLOCKS: usize = 8;
/// Tasks run in parallel per round before their sums are added (bounded memory).
const TASKS_PER_ROUND: usize = 8;
/// Directions of the posterior covariance of s (largest eigenvalues first) the leave-one-out
/// screen computes for every sample ([`noise_posterior`]); the others enter by a bound. Measured at
/// 10^6 samples (G0 under a PRBS, 343 knots): P's 17th eigenvalue times the largest |a_i|^2 is 1 %
/// of the noise ratio, so the bound certifies every glitch-free sample; with P's largest alone, none.
pub const SCREEN_DIRECTIONS: usize = 16;
/// Samples in the subsample that defines the kernel scale (as noise::kernel_scale).
const SCALE_SAMPLES: usize = 64;

/// Knots 0 = k_0 < k_1 < ... < k_p = L of the step response.
#[derive(Clone, Debug, PartialEq)]
pub struct LagGrid {
    knots: Vec<f64>,
}

impl LagGrid {
    /// Explicit knots: finite, strictly increasing, starting at 0, at least one interval.
    pub fn new(knots: Vec<f64>) -> Result<Self> {
        if knots.len() < 2 || knots[0] != 0.0 {
            return Err(Error::Input(format!(
                "the lag grid must start at 0 and have at least 2 knots, got {} knots starting at {:?}",
                knots.len(),
                knots.first()
            )));
        }
        if knots.len() > MAX_KNOTS + 1 {
            return Err(Error::Input(format!(
                "the lag grid has {} intervals, more than {MAX_KNOTS}; use a coarser grid",
                knots.len() - 1
            )));
        }
        if let Some(j) = knots
            .windows(2)
            .position(|w| !(w[1] > w[0] && w[1].is_finite()))
        {
            return Err(Error::Input(format!(
                "lag grid knots must be finite and strictly increasing: knot {} = {} follows {}",
                j + 1,
                knots[j + 1],
                knots[j]
            )));
        }
        Ok(Self { knots })
    }

    /// `uniform` intervals of width `h0`, then widths h0 ratio, h0 ratio^2, ... up to `horizon`
    /// (the last interval is cut, or merged into the previous one when under half its width).
    pub fn geometric(h0: f64, uniform: usize, ratio: f64, horizon: f64) -> Result<Self> {
        if !(h0.is_finite() && h0 > 0.0 && horizon.is_finite() && horizon > 0.0) {
            return Err(Error::Input(format!(
                "lag grid spacing and horizon must be positive and finite, got h0 = {h0}, horizon = {horizon}"
            )));
        }
        if !(ratio.is_finite() && ratio >= 1.0) {
            return Err(Error::Input(format!(
                "lag grid growth ratio must be finite and >= 1, got {ratio}"
            )));
        }
        let mut knots = vec![0.0];
        let mut h = h0;
        let mut j = 0usize;
        while *knots.last().unwrap() < horizon {
            if knots.len() > MAX_KNOTS + 1 {
                return Err(Error::Input(format!(
                    "the lag grid needs more than {MAX_KNOTS} intervals to reach the horizon {horizon} from spacing {h0} \
                     (growth {ratio}); increase the spacing or the growth ratio, or shorten the horizon"
                )));
            }
            let last = *knots.last().unwrap();
            let next = last + h;
            if next >= horizon || horizon - next < 0.5 * h {
                knots.push(horizon);
                if knots.len() > 2 && horizon - last < 0.5 * h {
                    let n = knots.len();
                    knots.remove(n - 2);
                }
                break;
            }
            knots.push(next);
            j += 1;
            if j >= uniform {
                h *= ratio;
            }
        }
        Self::new(knots)
    }

    pub fn knots(&self) -> &[f64] {
        &self.knots
    }

    /// Number of free values p (s_1..s_p; s_0 = S(0) = 0).
    pub fn p(&self) -> usize {
        self.knots.len() - 1
    }

    /// L = k_p.
    pub fn horizon(&self) -> f64 {
        self.knots[self.knots.len() - 1]
    }
}

/// How the default grid is derived from a record; every field can be set.
#[derive(Clone, Debug, PartialEq)]
pub struct GridSpec {
    /// Spacing near lag 0; `None`: when samples and switches lie on one lattice of step T
    /// with L / T <= EXACT_MAX_KNOTS, the knots are the multiples of T (exact); otherwise the
    /// smaller of the median sample spacing and the median spacing between switches, divided by
    /// the smallest integer that brings it to at most `finest` x L (an integer fraction: the
    /// uniform part stays exact on a lattice).
    pub h0: Option<f64>,
    /// Upper bound of the default h0 as a fraction of the horizon: sparse records get a grid
    /// fine enough for their exact lags (measured on G0 at n = 50-200 samples, see
    /// tests/grid.rs auto_threshold_timing).
    pub finest: f64,
    /// Intervals of width h0 from lag 0.
    pub uniform: usize,
    /// Growth factor of the interval width beyond them.
    pub ratio: f64,
    /// L; `None`: the record span from the first switch (no lag is longer).
    pub horizon: Option<f64>,
    /// Explicit knots (0 = k_0 < ... < k_p = L): used as given, the other fields unused.
    pub knots: Option<Vec<f64>>,
}

impl GridSpec {
    /// A long record's coarse search stage's grid (search::COARSE_KNOTS): half the uniform
    /// intervals, twice the growth (about half the knots).
    pub fn coarser(&self) -> GridSpec {
        GridSpec { uniform: (self.uniform / 2).max(1), ratio: 1.0 + 2.0 * (self.ratio - 1.0), ..self.clone() }
    }
}

impl Default for GridSpec {
    fn default() -> Self {
        Self {
            h0: None,
            finest: DEFAULT_FINEST,
            uniform: DEFAULT_UNIFORM,
            ratio: DEFAULT_RATIO,
            horizon: None,
            knots: None,
        }
    }
}

impl GridSpec {
    /// The smaller of the median sample spacing and the median spacing between switches.
    fn base_spacing(rec: &Record) -> f64 {
        let mut d: Vec<f64> = rec.input.times.clone();
        d.sort_by(f64::total_cmp);
        let mut gaps: Vec<f64> = d.windows(2).map(|w| w[1] - w[0]).filter(|&g| g > 0.0).collect();
        let ts = rec.median_spacing();
        if gaps.is_empty() {
            return ts;
        }
        let mid = gaps.len() / 2;
        ts.min(*gaps.select_nth_unstable_by(mid, f64::total_cmp).1)
    }

    /// The step T of a lattice holding every sample and switch (relative to the first switch,
    /// to 1e-9 T) with the horizon a multiple of T, if there is one and it needs at most
    /// EXACT_MAX_KNOTS knots: then knots at the multiples of T make the grid exact.
    fn lattice(rec: &Record, horizon: f64) -> Option<f64> {
        let step = Self::base_spacing(rec);
        let origin = rec.input.start();
        let on = |x: f64| {
            let c = x / step;
            (c - c.round()).abs() <= 1e-9 * c.abs().max(1.0)
        };
        let cells = horizon / step;
        (step > 0.0
            && cells.round() as usize <= EXACT_MAX_KNOTS
            && on(horizon)
            && rec.t.iter().all(|&t| on(t - origin))
            && rec.input.times.iter().all(|&d| on(d - origin)))
        .then_some(step)
    }

    pub fn build(&self, rec: &Record) -> Result<LagGrid> {
        if let Some(k) = &self.knots {
            return LagGrid::new(k.clone());
        }
        let horizon = self.horizon.unwrap_or_else(|| rec.span());
        if self.h0.is_none() {
            if let Some(step) = Self::lattice(rec, horizon) {
                let cells = (horizon / step).round() as usize;
                return LagGrid::new((0..=cells).map(|j| if j == cells { horizon } else { j as f64 * step }).collect());
            }
        }
        let h0 = match self.h0 {
            Some(h) => h,
            None => {
                let base = Self::base_spacing(rec);
                let finest = self.finest * horizon;
                if !(finest > 0.0 && finest.is_finite()) {
                    return Err(Error::Input(format!(
                        "the lag grid's finest fraction of the horizon must be positive and finite, got {}",
                        self.finest
                    )));
                }
                base / (base / finest).ceil().max(1.0)
            }
        };
        LagGrid::geometric(h0.min(horizon), self.uniform, self.ratio, horizon)
    }
}

/// Step input sorted by switch time, times relative to the first switch, with compensated
/// prefix sums P0[k] = sum_{i<k} du_i and P1[k] = sum_{i<k} du_i d_i.
struct Switches {
    origin: f64,
    d: Vec<f64>,
    du: Vec<f64>,
    p0: Vec<f64>,
    p1: Vec<f64>,
}

/// Whether the grid path handles this input: steps (a step, a staircase, any ZOH input).
pub fn supports(input: &Excitation) -> Result<()> {
    if input.kind != Kind::Step {
        return Err(Error::Input(
            "method \"grid\" needs a step or piecewise-constant input; for an impulse input use method \"structured\" \
             or \"dense\""
                .into(),
        ));
    }
    Ok(())
}

impl Switches {
    fn new(input: &Excitation) -> Result<Self> {
        supports(input)?;
        let origin = input.start();
        let mut idx: Vec<usize> = (0..input.len()).collect();
        idx.sort_by(|&i, &j| input.times[i].total_cmp(&input.times[j]));
        let d: Vec<f64> = idx.iter().map(|&i| input.times[i] - origin).collect();
        let du: Vec<f64> = idx.iter().map(|&i| input.weights[i]).collect();
        let (mut s0, mut s1) = (KahanSum::default(), KahanSum::default());
        let (mut p0, mut p1) = (vec![0.0], vec![0.0]);
        for (&w, &di) in du.iter().zip(&d) {
            s0.add(w);
            s1.add(w * di);
            p0.push(s0.value());
            p1.push(s1.value());
        }
        Ok(Self { origin, d, du, p0, p1 })
    }

    /// Number of switches with (relative) time < x.
    #[inline]
    fn count_below(&self, x: f64) -> usize {
        self.d.partition_point(|&d| d < x)
    }
}

/// Rows of A for sample times `t` (ascending) into `out` (t.len() x p, zeroed).
fn fill_rows(sw: &Switches, knots: &[f64], t: &[f64], mut out: faer::MatMut<'_, f64>) {
    visit_rows(sw, knots, t, |i, j, w| out[(i, j)] += w);
}

/// The entries of the rows of A for sample times `t` (ascending), as `add(i, j, a_ij)` (an entry
/// may come in two parts), O(p) per row plus the switches passed: for each knot j a pointer
/// c_j = #{d < t - k_j} moves forward with t; the switches with lag in (k_j, k_{j+1}] are
/// [c_{j+1}, c_j), summed from the prefix sums. The callers choose the layout they write.
#[inline]
fn visit_rows(sw: &Switches, knots: &[f64], t: &[f64], mut add: impl FnMut(usize, usize, f64)) {
    let p = knots.len() - 1;
    let mut c: Vec<usize> = Vec::new();
    for (i, &ti) in t.iter().enumerate() {
        let ti = ti - sw.origin;
        if c.is_empty() {
            c = knots.iter().map(|&k| sw.count_below(ti - k)).collect();
        } else {
            for (cj, &k) in c.iter_mut().zip(knots) {
                let x = ti - k;
                while *cj < sw.d.len() && sw.d[*cj] < x {
                    *cj += 1;
                }
            }
        }
        // Lags beyond L: S = s_p.
        add(i, p - 1, sw.p0[c[p]]);
        for j in 0..p {
            let (lo, hi) = (c[j + 1], c[j]);
            if lo == hi {
                continue;
            }
            let s0 = sw.p0[hi] - sw.p0[lo];
            let s1 = sw.p1[hi] - sw.p1[lo];
            let h = knots[j + 1] - knots[j];
            // sum du (a - k_j) / h with a = t - d, and the rest of s0 on the left knot.
            let right = ((ti - knots[j]) * s0 - s1) / h;
            add(i, j, right);
            if j > 0 {
                add(i, j - 1, s0 - right);
            }
        }
    }
}

/// `at` in ascending order, and where each sorted time came from.
fn sorted_times(at: &[f64]) -> Result<(Vec<usize>, Vec<f64>)> {
    crate::record::check_finite("t", at)?;
    let mut order: Vec<usize> = (0..at.len()).collect();
    order.sort_by(|&i, &j| at[i].total_cmp(&at[j]));
    let sorted = order.iter().map(|&i| at[i]).collect();
    Ok((order, sorted))
}

/// The entries of the rows of A = [A_1 ... A_r] (one column block per input) for ascending times
/// `t`, as `add(i, j, a_ij)` (see [`visit_rows`]).
fn visit_blocks(inputs: &[(Switches, &LagGrid)], t: &[f64], mut add: impl FnMut(usize, usize, f64)) {
    let mut off = 0;
    for (sw, g) in inputs {
        visit_rows(sw, &g.knots, t, |i, j, w| add(i, off + j, w));
        off += g.p();
    }
}

/// Rows of A for any times (any order), as a dense matrix: for small problems and tests.
pub fn design(input: &Excitation, grid: &LagGrid, at: &[f64]) -> Result<Mat<f64>> {
    let sw = Switches::new(input)?;
    let (order, sorted) = sorted_times(at)?;
    let mut rows = Mat::<f64>::zeros(at.len(), grid.p());
    fill_rows(&sw, &grid.knots, &sorted, rows.as_mut());
    let mut out = Mat::<f64>::zeros(at.len(), grid.p());
    for (i, &o) in order.iter().enumerate() {
        out.row_mut(o).copy_from(rows.row(i));
    }
    Ok(out)
}

/// G = [A y 1]'[A y 1] ((p + 2) square, symmetric; the column of ones for the offset of
/// docs/method.md section 12) in one pass over the samples, with each row first whitened by the
/// noise's filter if `white` (then G = X' Sigma_n^-1 X, X = [A y 1]: the OU term of section 10.4,
/// the Student-t weights of section 14, where each row is scaled by sqrt(w_i)): tasks of
/// TASK_BLOCKS row blocks each fold their blocks into one lower triangle, TASKS_PER_ROUND tasks
/// run in parallel, their sums are added in task order. Fixed split and order: the result does
/// not depend on the thread count.
fn gram(inputs: &[(Switches, &LagGrid)], t: &[f64], y: &[f64], white: Option<&Gains>) -> Mat<f64> {
    let (n, p) = (t.len(), inputs.iter().map(|(_, g)| g.p()).sum::<usize>());
    // A one-switch input (a step, e.g. the free-response channel of docs/method.md section 15) has
    // at most two entries per row. Unwhitened, its columns are folded in as sparse rows, O(p) per
    // row, where the dense product costs O(p^2) per row (10^6 samples, two channels of ~340 knots:
    // 4x the one-input pass). The dense product holds the other inputs' columns, y and 1 (with no
    // sparse input: every column, in order, as before).
    // Rows are whitened independently unless the filter carries a state.
    let memory = white.is_some_and(|g| g.memory);
    let scale = |i: usize| white.map_or(1.0, |g| g.inv_sd[i]);
    let sparse: Vec<bool> = inputs.iter().map(|(sw, _)| !memory && sw.d.len() == 1).collect();
    let (mut dense_at, mut sparse_at) = (Vec::new(), Vec::new());
    let mut off = 0;
    for ((_, g), &sp) in inputs.iter().zip(&sparse) {
        (if sp { &mut sparse_at } else { &mut dense_at }).extend(off..off + g.p());
        off += g.p();
    }
    let (pd, ps) = (dense_at.len(), sparse_at.len());
    // where each column of the dense product and of the sparse part sits in G
    let dense_at: Vec<usize> = dense_at.into_iter().chain([p, p + 1]).collect();
    let task_rows = TASK_BLOCKS * BLOCK_ROWS;
    let tasks: Vec<(usize, usize)> =
        (0..n.div_ceil(task_rows)).map(|k| (k * task_rows, ((k + 1) * task_rows).min(n))).collect();
    // The block's rows of the dense product as columns (each row's entries are contiguous as they
    // are filled), whitened in sample order from the filter state `m`.
    let block = |b0: usize, b1: usize, m: &mut [f64]| {
        let mut cols = Mat::<f64>::zeros(pd + 2, b1 - b0);
        let mut doff = 0;
        for ((sw, g), _) in inputs.iter().zip(&sparse).filter(|(_, &sp)| !sp) {
            visit_rows(sw, &g.knots, &t[b0..b1], |i, j, w| cols[(doff + j, i)] += w);
            doff += g.p();
        }
        for i in b0..b1 {
            cols[(pd, i - b0)] = y[i];
            cols[(pd + 1, i - b0)] = 1.0;
        }
        match white {
            Some(g) if g.memory => {
                let mut x = vec![0.0; pd + 2];
                for i in b0..b1 {
                    for (r, xr) in x.iter_mut().enumerate() {
                        *xr = cols[(r, i - b0)];
                    }
                    g.step(i, m, &mut x);
                    for (r, xr) in x.iter().enumerate() {
                        cols[(r, i - b0)] = *xr;
                    }
                }
            }
            Some(g) => {
                for i in b0..b1 {
                    let s = g.inv_sd[i];
                    cols.col_mut(i - b0).iter_mut().for_each(|x| *x *= s);
                }
            }
            None => {}
        }
        cols
    };
    // The sparse inputs' entries of the block's rows, (row, column of the sparse part, value),
    // by row, each (row, column) once.
    let entries = |b0: usize, b1: usize| -> Vec<(usize, usize, f64)> {
        let mut e = Vec::new();
        let mut soff = 0;
        for ((sw, g), _) in inputs.iter().zip(&sparse).filter(|(_, &sp)| sp) {
            visit_rows(sw, &g.knots, &t[b0..b1], |i, j, w| e.push((i, soff + j, w * scale(b0 + i))));
            soff += g.p();
        }
        e.sort_by_key(|&(i, j, _)| (i, j));
        e.dedup_by(|b, a| {
            let same = a.0 == b.0 && a.1 == b.1;
            if same {
                a.2 += b.2;
            }
            same
        });
        e
    };
    // The filter is sequential: one O(n p) pass gives its state where each task starts.
    let mut states = vec![vec![0.0; if memory { pd + 2 } else { 0 }]; tasks.len()];
    if memory {
        let mut m = vec![0.0; pd + 2];
        // (the last task's end state is not needed)
        for (k, &(i0, i1)) in tasks.iter().enumerate().take(tasks.len().saturating_sub(1)) {
            for b0 in (i0..i1).step_by(BLOCK_ROWS) {
                block(b0, (b0 + BLOCK_ROWS).min(i1), &mut m);
            }
            states[k + 1].copy_from_slice(&m);
        }
    }
    let mut acc = Mat::<f64>::zeros(p + 2, p + 2);
    for (round, starts) in tasks.chunks(TASKS_PER_ROUND).zip(states.chunks(TASKS_PER_ROUND)) {
        // per task: the dense product's lower triangle, the sparse columns against the dense ones
        // ((pd + 2) x ps) and the sparse columns' own lower triangle (ps x ps)
        let parts: Vec<(Mat<f64>, Mat<f64>, Mat<f64>)> = round
            .par_iter()
            .zip(starts)
            .map(|(&(i0, i1), m0)| {
                let mut g = Mat::<f64>::zeros(pd + 2, pd + 2);
                let (mut cross, mut own) = (Mat::<f64>::zeros(pd + 2, ps), Mat::<f64>::zeros(ps, ps));
                let mut m = m0.clone();
                for b0 in (i0..i1).step_by(BLOCK_ROWS) {
                    let b1 = (b0 + BLOCK_ROWS).min(i1);
                    let cols = block(b0, b1, &mut m);
                    triangular::matmul(
                        g.as_mut(),
                        BlockStructure::TriangularLower,
                        Accum::Add,
                        cols.as_ref(),
                        BlockStructure::Rectangular,
                        cols.transpose(),
                        BlockStructure::Rectangular,
                        1.0,
                        Par::Seq,
                    );
                    if ps > 0 {
                        let e = entries(b0, b1);
                        for row in e.chunk_by(|a, b| a.0 == b.0) {
                            let x = cols.col(row[0].0);
                            for (a, &(_, j, w)) in row.iter().enumerate() {
                                for (c, xv) in cross.col_mut(j).iter_mut().zip(x.iter()) {
                                    *c += w * xv;
                                }
                                for &(_, l, v) in &row[..=a] {
                                    own[(j.max(l), j.min(l))] += w * v;
                                }
                            }
                        }
                    }
                }
                (g, cross, own)
            })
            .collect();
        for (g, cross, own) in parts {
            for j in 0..pd + 2 {
                for i in j..pd + 2 {
                    let (a, b) = (dense_at[i].max(dense_at[j]), dense_at[i].min(dense_at[j]));
                    acc[(a, b)] += g[(i, j)];
                }
            }
            for j in 0..ps {
                for i in 0..pd + 2 {
                    let (a, b) = (dense_at[i].max(sparse_at[j]), dense_at[i].min(sparse_at[j]));
                    acc[(a, b)] += cross[(i, j)];
                }
                for i in j..ps {
                    acc[(sparse_at[i], sparse_at[j])] += own[(i, j)];
                }
            }
        }
    }
    for j in 0..p + 2 {
        for i in 0..j {
            acc[(i, j)] = acc[(j, i)];
        }
    }
    acc
}

/// What every evaluation needs: R (r x p, R'R = A'A on the directions the data see), z
/// (R'z = A'y), |y - P_A y|^2 = y'y - z'z, the kernel-scale Gram, the knots.
#[derive(Clone, Debug)]
pub struct Stats {
    /// One lag grid per input (A = [A_1 ... A_r], s = [s_1; ...; s_r]).
    pub grids: Vec<LagGrid>,
    pub n: usize,
    /// Rank r of A kept (see [`RANK_TOL`]).
    pub rank: usize,
    r: Mat<f64>,
    z: Vec<f64>,
    resid: f64,
    /// z1 with R'z1 = A'1, y'(I - P_A)1 and 1'(I - P_A)1: the offset's statistics.
    z1: Vec<f64>,
    cross: f64,
    perp: f64,
    /// The times at rest when the offset is estimated (`Record::offset`).
    offset: Option<Vec<f64>>,
    /// The OU term the statistics are whitened by (section 10.4), and log det (I + kappa E).
    ou: Option<Whitening>,
    noise_logdet: f64,
    /// (1/m) sum a_i a_i' over the (at most) 64 evenly spaced samples of
    /// noise::kernel_scale, so that <S, K2> is the mean diagonal of A K2 A' there.
    scale_gram: Mat<f64>,
}

impl Stats {
    /// The record's statistics on `grid` (its Student-t weights, if any, whiten the rows): one
    /// pass over the data, O(n p^2), A never stored;
    /// then an O(p^3) eigendecomposition of A'A.
    pub fn new(rec: &Record, grid: &LagGrid) -> Result<Self> {
        let noise = GridNoise { weights: rec.weights.clone(), ou: None };
        Ok(Self::multi_whitened(&rec.t, &rec.y, std::slice::from_ref(&rec.input), std::slice::from_ref(grid), &noise)?
            .with_offset(rec.offset.clone()))
    }

    /// The statistics with the offset estimated from the times at rest `pre` (`Record::offset`).
    pub fn with_offset(self, pre: Option<Vec<f64>>) -> Stats {
        Stats { offset: pre, ..self }
    }

    /// The statistics of y - delta 1 with no offset to estimate (see `Record::shifted`), from the
    /// stored ones: O(p).
    pub fn shifted(&self, delta: f64) -> Stats {
        let z: Vec<f64> = self.z.iter().zip(&self.z1).map(|(a, b)| a - delta * b).collect();
        let resid = (self.resid - 2.0 * delta * self.cross + delta * delta * self.perp).max(0.0);
        Stats { z, resid, cross: self.cross - delta * self.perp, offset: None, ..self.clone() }
    }

    /// Several step inputs (MISO), y = sum_i A_i s_i + e, each on its own grid; `t` ascending.
    pub fn multi(t: &[f64], y: &[f64], inputs: &[Excitation], grids: &[LagGrid]) -> Result<Self> {
        Self::multi_whitened(t, y, inputs, grids, &GridNoise::default())
    }

    /// [`Stats::multi`] with the noise tau (W^-1 + kappa E) of `noise` (the OU term of section
    /// 10.4, the Student-t weights of section 14): the statistics of L^-1 [A y 1], and
    /// log det (W^-1 + kappa E) added to every log det.
    pub fn multi_whitened(t: &[f64], y: &[f64], inputs: &[Excitation], grids: &[LagGrid], noise: &GridNoise) -> Result<Self> {
        crate::record::check_samples(t, y)?;
        if inputs.is_empty() || inputs.len() != grids.len() {
            return Err(Error::Input(format!(
                "{} inputs but {} lag grids; give one grid per input (at least one)",
                inputs.len(),
                grids.len()
            )));
        }
        crate::record::check_sorted("t", t)?;
        let blocks: Vec<(Switches, &LagGrid)> =
            inputs.iter().zip(grids).map(|(e, g)| Switches::new(e).map(|sw| (sw, g))).collect::<Result<_>>()?;
        let (n, p) = (t.len(), grids.iter().map(LagGrid::p).sum::<usize>());
        let gains = noise.gains(t)?;
        let ou = noise.ou;
        let g = gram(&blocks, t, y, gains.as_ref());
        // D A'A D with unit diagonal (D = diag(A'A)^(-1/2); 0 for columns no lag reaches), so
        // the rank cut does not depend on the column scales: A'A = D^-1 V L V' D^-1,
        // R = L^(1/2) V' D^-1, z = L^(-1/2) V' D A'y.
        let dsc: Vec<f64> = (0..p).map(|j| if g[(j, j)] > 0.0 { 1.0 / g[(j, j)].sqrt() } else { 0.0 }).collect();
        let scaled = nalgebra::DMatrix::from_fn(p, p, |i, j| g[(i, j)] * dsc[i] * dsc[j]);
        let eig = scaled.symmetric_eigen();
        let top = eig.eigenvalues.iter().fold(0.0f64, |m, &x| m.max(x));
        if !(top > 0.0 && top.is_finite()) {
            return Err(Error::Input(
                "no sample sees the input on the lag grid (A is zero): the samples must follow the switches".into(),
            ));
        }
        let keep: Vec<usize> = (0..p).filter(|&k| eig.eigenvalues[k] > RANK_TOL * top).collect();
        let rank = keep.len();
        let r = Mat::from_fn(rank, p, |i, j| {
            let k = keep[i];
            if dsc[j] > 0.0 { eig.eigenvalues[k].sqrt() * eig.eigenvectors[(j, k)] / dsc[j] } else { 0.0 }
        });
        let project = |c: usize| -> Vec<f64> {
            keep.iter()
                .map(|&k| (0..p).map(|j| eig.eigenvectors[(j, k)] * dsc[j] * g[(j, c)]).sum::<f64>() / eig.eigenvalues[k].sqrt())
                .collect()
        };
        let (z, z1) = (project(p), project(p + 1));
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let resid = (g[(p, p)] - dot(&z, &z)).max(0.0);
        let (cross, perp) = (g[(p, p + 1)] - dot(&z, &z1), (g[(p + 1, p + 1)] - dot(&z1, &z1)).max(0.0));
        let m = n.min(SCALE_SAMPLES);
        let ts: Vec<f64> = (0..m).map(|j| t[if m == 1 { 0 } else { j * (n - 1) / (m - 1) }]).collect();
        let mut rows = Mat::<f64>::zeros(m, p);
        visit_blocks(&blocks, &ts, |i, j, w| rows[(i, j)] += w);
        let mut scale_gram = Mat::<f64>::zeros(p, p);
        matmul(scale_gram.as_mut(), Accum::Replace, rows.transpose(), rows.as_ref(), 1.0 / m as f64, Par::Seq);
        let noise_logdet = gains.map_or(0.0, |g| g.logdet);
        Ok(Self { grids: grids.to_vec(), n, rank, r, z, resid, z1, cross, perp, offset: None, ou, noise_logdet, scale_gram })
    }

    /// The lag grid of the first (for a single input, the only) input.
    pub fn grid(&self) -> &LagGrid {
        &self.grids[0]
    }

    /// Total number of step-response values, sum of the grids' p.
    pub fn p(&self) -> usize {
        self.grids.iter().map(LagGrid::p).sum()
    }

    /// R (r x p) with R'R = A'A (to RANK_TOL).
    pub fn r(&self) -> faer::MatRef<'_, f64> {
        self.r.as_ref()
    }

    /// z with R'z = A'y.
    pub fn z(&self) -> &[f64] {
        &self.z
    }

    /// |y - P_A y|^2, so that z'z + resid = y'y.
    pub fn resid(&self) -> f64 {
        self.resid
    }

    /// The mean diagonal of A_b K2 A_b' for the columns off..off + p of A and a p x p `k2`.
    fn scale_block<T: Real>(&self, k2: &[T], off: usize, p: usize) -> T {
        let mut s = T::cst(0.0);
        for j in 0..p {
            for l in 0..p {
                s += k2[j * p + l] * self.scale_gram[(off + j, off + l)];
            }
        }
        s
    }
}

/// Each input's kernel scale alone at unit scale: the mean diagonal of A_i K2_i A_i' at the
/// samples of noise::kernel_scale (MISO searches each input's scale relative to it, so the
/// search box does not depend on the units of the inputs; rust/search/miso.rs).
pub fn input_scales<T: Real>(ks: &[AnyKernel<T>], st: &Stats) -> Result<Vec<T>> {
    if ks.len() != st.grids.len() {
        return Err(Error::Input(format!("{} kernels for {} inputs; give one per input", ks.len(), st.grids.len())));
    }
    let mut off = 0;
    Ok(ks
        .iter()
        .zip(&st.grids)
        .map(|(k, g)| {
            let s = st.scale_block(&knot_kernel(k, &g.knots), off, g.p());
            off += g.p();
            s
        })
        .collect())
}

/// From this beta * (shorter lag) on, K2 pairs use the split form of
/// [`Kernel::step_split`] (q products per pair); it loses ~eps / (beta b) of K2's size, so
/// below it (and where the split form would grow, [`splits`]) the pairwise closed form
/// [`Kernel::k2`] is used.
const SPLIT_MIN_BETA_LAG: f64 = 0.1;

/// K2 at the knots k_1..k_p (row-major p x p, symmetric), rows in parallel.
fn knot_kernel<T: Real>(k: &AnyKernel<T>, knots: &[f64]) -> Vec<T> {
    let kn = &knots[1..];
    let (p, q) = (kn.len(), k.rank());
    let split = splits(k, kn.last().copied().unwrap_or(0.0));
    let zero = T::cst(0.0);
    // per knot b: F(b), G_h(b), e^(-beta m_h b)
    let parts: Vec<(T, [T; MAX_RANK], [T; MAX_RANK])> = kn
        .iter()
        .map(|&b| {
            let (mut g, mut e) = ([zero; MAX_RANK], [zero; MAX_RANK]);
            let f = k.step_split(b, &mut g[..q], &mut e[..q]);
            (f, g, e)
        })
        .collect();
    let beta = k.beta().val();
    // row j holds columns l >= j (a = k_l >= b = k_j); the lower half is mirrored below
    let rows: Vec<Vec<T>> = (0..p)
        .into_par_iter()
        .map(|j| {
            let b = kn[j];
            if beta * b < SPLIT_MIN_BETA_LAG || !split {
                return kn[j..].iter().map(|&a| k.k2(a, b)).collect();
            }
            let (f, g, _) = &parts[j];
            parts[j..]
                .iter()
                .map(|(_, _, e)| {
                    let mut s = *f;
                    for h in 0..q {
                        s += e[h] * g[h];
                    }
                    s
                })
                .collect()
        })
        .collect();
    let mut out = vec![zero; p * p];
    for (j, row) in rows.iter().enumerate() {
        for (i, &v) in row.iter().enumerate() {
            out[j * p + j + i] = v;
            out[(j + i) * p + j] = v;
        }
    }
    out
}

/// The prior covariance of s = [s_1; ...; s_r] at lam = 1, blockdiag(scale_i K2_i): its diagonal
/// blocks scale_i K2_i (row-major, p_i x p_i), one kernel and scale per input of `st`. Every
/// product with it goes block by block (the off-diagonal blocks are zero).
fn prior<T: Real>(ks: &[AnyKernel<T>], scales: &[T], st: &Stats) -> Result<Vec<Vec<T>>> {
    if ks.len() != st.grids.len() || scales.len() != st.grids.len() {
        return Err(Error::Input(format!(
            "{} kernels and {} scales for {} inputs; give one of each per input",
            ks.len(),
            scales.len(),
            st.grids.len()
        )));
    }
    if let Some(i) = scales.iter().position(|s| !(s.val() > 0.0 && s.val().is_finite())) {
        return Err(Error::Input(format!("input scales must be positive and finite, got {:?} for input {i}", scales[i].val())));
    }
    Ok(ks.iter().zip(scales).zip(&st.grids).map(|((k, &sc), g)| knot_kernel(k, &g.knots).into_iter().map(|v| v * sc).collect()).collect())
}

/// The blocks' values as matrices, with their first column in s.
fn block_values<T: Real>(blocks: &[Vec<T>], st: &Stats) -> Vec<(usize, Mat<f64>)> {
    let mut off = 0;
    blocks
        .iter()
        .zip(&st.grids)
        .map(|(b, g)| {
            let pi = g.p();
            let at = off;
            off += pi;
            (at, Mat::from_fn(pi, pi, |i, j| b[i * pi + j].val()))
        })
        .collect()
}

/// rho for this kernel on the grid (the scale of [`Stats`] for relative noise).
pub fn rho<T: Real>(k: &AnyKernel<T>, st: &Stats, noise: Noise<T>) -> Result<T> {
    Ok(match noise {
        Noise::Rho(r) => r,
        Noise::Relative(_) => rho_with(&prior(std::slice::from_ref(k), &[T::cst(1.0)], st)?, st, noise),
    })
}

fn rho_with<T: Real>(blocks: &[Vec<T>], st: &Stats, noise: Noise<T>) -> T {
    match noise {
        Noise::Rho(r) => r,
        Noise::Relative(r) => {
            let (mut s, mut off) = (T::cst(0.0), 0);
            for (b, g) in blocks.iter().zip(&st.grids) {
                s += st.scale_block(b, off, g.p());
                off += g.p();
            }
            r * s
        }
    }
}

/// Q, log det with tangents, and (if `want_w`) w = A'(A K2 A' + rho I)^-1 y.
/// `Terms::alpha` is None: the n-vector is never formed.
pub fn terms<T: Real>(k: &AnyKernel<T>, st: &Stats, noise: Noise<T>, want_w: bool) -> Result<(Terms<T>, Option<Vec<f64>>)> {
    terms_multi(std::slice::from_ref(k), &[T::cst(1.0)], st, noise, want_w)
}

/// [`terms`] for several inputs (MISO): prior blockdiag(scale_i K2_i(beta_i)), one kernel and
/// scale per input (lam profiled out as for one input; fix one scale, e.g. the first, to 1).
/// Tangents flow from the kernels' beta, the scales and the noise.
pub fn terms_multi<T: Real>(
    ks: &[AnyKernel<T>],
    scales: &[T],
    st: &Stats,
    noise: Noise<T>,
    want_w: bool,
) -> Result<(Terms<T>, Option<Vec<f64>>)> {
    let (p, rk) = (st.p(), st.rank);
    let k2 = prior(ks, scales, st)?;
    let rho = rho_with(&k2, st, noise);
    let rv = rho.val();
    if !(rv > 0.0 && rv.is_finite()) {
        return Err(Error::Numerical(format!("noise ratio rho = {rv:e} is not positive and finite")));
    }
    let kv = block_values(&k2, st);
    let m = m_factor(st, &kv, rv)?;
    let l = m.as_ref();
    let free = st.n as f64 - rk as f64;
    let mut logdet = free * rv.ln() + st.noise_logdet;
    for i in 0..rk {
        let d = l[(i, i)];
        if !(d > 0.0 && d.is_finite()) {
            return Err(Error::NotPositiveDefinite { pivot: i, value: d * d });
        }
        logdet += 2.0 * d.ln();
    }
    // lz = L^-1 z, v = M^-1 z = L^-T lz; with the offset, the same for z1 (column 2). Sigma1^-1 =
    // (I - P_A) / rho + Q M^-1 Q', so x' Sigma1^-1 w = x'(I - P_A)w / rho + zx' M^-1 zw.
    let with_ones = st.offset.is_some();
    let mut x = Mat::from_fn(rk, 1 + with_ones as usize, |i, c| if c == 0 { st.z[i] } else { st.z1[i] });
    solve_lower_triangular_in_place(l, x.as_mut(), Par::Seq);
    let dotc = |a: usize, b: usize| (0..rk).map(|i| x[(i, a)] * x[(i, b)]).sum::<f64>();
    let quad = st.resid / rv + dotc(0, 0);
    let bs = with_ones.then(|| (st.cross / rv + dotc(0, 1), st.perp / rv + dotc(1, 1)));
    solve_upper_triangular_in_place(l.transpose(), x.as_mut(), Par::Seq);
    // u = R' v = A' Sigma1^-1 y (and u1 = A' Sigma1^-1 1)
    let col = |c: usize| -> (Vec<f64>, Vec<f64>) {
        let v: Vec<f64> = x.col(c).iter().copied().collect();
        let u = (0..p).map(|j| (0..rk).map(|i| st.r[(i, j)] * v[i]).sum()).collect();
        (v, u)
    };
    let (v, u) = col(0);
    let ou = st.ou.map(|w| (rho * w.kappa, T::cst(1.0 / w.ell)));
    let prior = st.offset.as_ref().and_then(|pre| crate::noise::offset_prior(pre, rho, ou));
    let offset = |db: &[f64], ds: &[f64]| {
        bs.map(|(b, s)| OffsetTerms { b: T::with_tangents(b, db), s: T::with_tangents(s, ds), v: prior })
    };
    if T::NT == 0 {
        let terms = Terms { quad: T::cst(quad), logdet: T::cst(logdet), alpha: None, loo: None, inv_diag: None, innovations: None, offset: offset(&[], &[]) };
        return Ok((terms, want_w.then_some(u)));
    }
    // W = R' M^-1 R = X'X with X = L^-1 R, its diagonal blocks (where the tangents of K2 are);
    // tr M^-1 = |L^-1|_F^2
    let mut xr = st.r.clone();
    solve_lower_triangular_in_place(l, xr.as_mut(), Par::Seq);
    let ws: Vec<Mat<f64>> = kv
        .iter()
        .map(|(off, b)| {
            let x = xr.as_ref().subcols(*off, b.ncols());
            let mut w = Mat::<f64>::zeros(b.ncols(), b.ncols());
            matmul(w.as_mut(), Accum::Replace, x.transpose(), x, 1.0, Par::Seq);
            w
        })
        .collect();
    let mut linv = Mat::<f64>::identity(rk, rk);
    solve_lower_triangular_in_place(l, linv.as_mut(), Par::Seq);
    let tr_minv: f64 = (0..rk).map(|j| (j..rk).map(|i| linv[(i, j)] * linv[(i, j)]).sum::<f64>()).sum();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    // d(x' Sigma1^-1 w) = -(u_x' dK2 u_w + drho (Sigma1^-1 x)'(Sigma1^-1 w)), where
    // (Sigma1^-1 x)'(Sigma1^-1 w) = x'(I - P_A)w / rho^2 + v_x'v_w. One pass over each dK2 gives
    // the trace and every form: (y, y), with the offset (y, 1) and (1, 1).
    let ones = with_ones.then(|| col(1));
    let mut forms: Vec<(&[f64], &[f64], f64)> = vec![(&u, &u, dot(&v, &v) + st.resid / (rv * rv))];
    if let Some((v1, u1)) = &ones {
        forms.push((&u, u1, dot(&v, v1) + st.cross / (rv * rv)));
        forms.push((u1, u1, dot(v1, v1) + st.perp / (rv * rv)));
    }
    let (mut dq, mut dl, mut db, mut ds) = (vec![0.0; T::NT], vec![0.0; T::NT], vec![0.0; T::NT], vec![0.0; T::NT]);
    for t in 0..T::NT {
        let mut tr = 0.0;
        let mut uku = vec![0.0; forms.len()];
        for ((blk, w), (off, _)) in k2.iter().zip(&ws).zip(&kv) {
            let pi = w.ncols();
            for j in 0..pi {
                for l2 in 0..pi {
                    let d = blk[j * pi + l2].tan(t);
                    tr += w[(j, l2)] * d;
                    for (acc, (ux, uw, _)) in uku.iter_mut().zip(&forms) {
                        *acc += ux[off + j] * d * uw[off + l2];
                    }
                }
            }
        }
        let drho = rho.tan(t);
        let form = |k: usize| -uku[k] - drho * forms[k].2;
        dq[t] = form(0);
        dl[t] = tr + drho * tr_minv + free * drho / rv;
        if ones.is_some() {
            db[t] = form(1);
            ds[t] = form(2);
        }
    }
    let terms = Terms {
        quad: T::with_tangents(quad, &dq),
        logdet: T::with_tangents(logdet, &dl),
        alpha: None,
        loo: None,
        inv_diag: None,
        innovations: None,
        offset: offset(&db, &ds),
    };
    Ok((terms, want_w.then_some(u)))
}

/// L with L L' = M = rho I + R K2 R' (K2 at lam = 1, its diagonal blocks in `kv`): the factor
/// every evaluation solves with; it reads the lower triangle only.
fn m_factor(st: &Stats, kv: &[(usize, Mat<f64>)], rv: f64) -> Result<Mat<f64>> {
    let (p, rk) = (st.p(), st.rank);
    let mut rkm = Mat::<f64>::zeros(rk, p);
    for (off, b) in kv {
        let pi = b.ncols();
        matmul(rkm.as_mut().subcols_mut(*off, pi), Accum::Replace, st.r.as_ref().subcols(*off, pi), b.as_ref(), 1.0, Par::Seq);
    }
    let mut m = Mat::<f64>::zeros(rk, rk);
    matmul(m.as_mut(), Accum::Replace, rkm.as_ref(), st.r.transpose(), 1.0, Par::Seq);
    for i in 0..rk {
        m[(i, i)] += rv;
    }
    let mut buf = MemBuffer::new(cholesky_in_place_scratch::<f64>(rk, Par::Seq, Default::default()));
    cholesky_in_place(m.as_mut(), Default::default(), Par::Seq, MemStack::new(&mut buf), Default::default())
        .map_err(|_| Error::NotPositiveDefinite { pivot: 0, value: f64::NAN })?;
    Ok(m)
}

/// X = L^-1 R (rk x p), so that A' Sigma1^-1 A = X'X at lam = 1 (Sigma1 = A K2 A' + rho I,
/// A = Q R): what the posterior covariances on the grid need (rust/posterior/bands.rs).
pub fn covariance_factor(k: &AnyKernel<f64>, st: &Stats, rho: f64) -> Result<Mat<f64>> {
    covariance_factor_multi(std::slice::from_ref(k), &[1.0], st, rho)
}

/// [`covariance_factor`] for several inputs: prior blockdiag(scale_i K2_i) on s = [s_1; ...].
pub fn covariance_factor_multi(ks: &[AnyKernel<f64>], scales: &[f64], st: &Stats, rho: f64) -> Result<Mat<f64>> {
    let kv = block_values(&prior(ks, scales, st)?, st);
    let m = m_factor(st, &kv, rho)?;
    let mut x = st.r.clone();
    solve_lower_triangular_in_place(m.as_ref(), x.as_mut(), Par::Seq);
    Ok(x)
}

/// K2 at the knots k_1..k_p as a matrix (lam = 1).
pub fn knot_kernel_mat(k: &AnyKernel<f64>, grid: &LagGrid) -> Mat<f64> {
    let p = grid.p();
    let k2 = knot_kernel(k, &grid.knots);
    Mat::from_fn(p, p, |i, j| k2[i * p + j])
}

/// The posterior at fixed (beta, rho): w = A' Sigma1^-1 y and the posterior mean of s, s_hat = K2 w
/// (both lam-free: Sigma = lam Sigma1, Cov(s) = lam K2), and E[S(a) | y] beyond the horizon.
#[derive(Clone, Debug)]
pub struct Posterior {
    pub w: Vec<f64>,
    pub s_hat: Vec<f64>,
    /// E[S(a) | y] = sum_j w_j K2(a, k_j) for a >= L (every k_j <= a):
    /// c0 + sum_h c_h e^(-beta m_h a) by the split form of K2, so a sweep sums it over switches.
    pub tail_c0: f64,
    pub tail_c: Vec<f64>,
    /// beta m_h, h = 0..q-1.
    pub tail_rate: Vec<f64>,
}

pub fn posterior(k: &AnyKernel<f64>, st: &Stats, rho: f64) -> Result<Posterior> {
    Ok(posterior_multi(std::slice::from_ref(k), &[1.0], st, rho)?.remove(0))
}

/// One [`Posterior`] per input, with the scale folded in (w_i := scale_i w_i, so that
/// E[g_i(t) | y] = sum_j w_ij K1(t, k_ij) and s_hat_i = K2_i w_i as for one input).
pub fn posterior_multi(ks: &[AnyKernel<f64>], scales: &[f64], st: &Stats, rho: f64) -> Result<Vec<Posterior>> {
    let (_, w) = terms_multi(ks, scales, st, Noise::Rho(rho), true)?;
    let w = w.ok_or_else(|| Error::Numerical("w was not computed".into()))?;
    let mut off = 0;
    let mut out = Vec::with_capacity(ks.len());
    for ((k, sc), grid) in ks.iter().zip(scales).zip(&st.grids) {
        let p = grid.p();
        let w: Vec<f64> = w[off..off + p].iter().map(|x| x * sc).collect();
        off += p;
        out.push(Posterior::from_weights(k, grid, w)?);
    }
    Ok(out)
}

/// What the Student-t E step and the leave-one-out screen need of the noise on the lag grid
/// (docs/method.md 14.7), at lam = 1 with Sigma1 = A K2 A' + rho W^-1 (the record's weights W;
/// white noise, no offset: the caller shifts y by the offset's mean): alpha = Sigma1^-1 y and
/// diag Sigma1^-1, per sample of `rec`, whose statistics `st` are. By the push-through identity
/// alpha_i = (w_i / rho) (y_i - a_i' s_hat) and [Sigma1^-1]_ii = (w_i / rho) (1 - v_i), with
/// v_i = w_i h_i / rho the leverage and h_i = a_i' P a_i, P = K2 - (X K2)'(X K2) the posterior
/// covariance of s (X of [`covariance_factor`]); P = C C' from its eigendecomposition, so h_i =
/// |C' a_i|^2: O(p c) per sample, c the rank of P.
///
/// `screen = Some(b)`: only whether alpha_i^2 / [Sigma1^-1]_ii exceeds b is asked (the
/// leave-one-out screen, z_i^2 > threshold at b = threshold lam). h_i is at most its part on the
/// SCREEN_DIRECTIONS directions of P's largest eigenvalues plus the next eigenvalue times
/// |a_i|^2: a sample that this bound of its leverage already keeps at or below b gets the lower
/// bound of its diagonal entry, in O(p SCREEN_DIRECTIONS); h_i is completed for the others (on a
/// long record, the few samples that stand out).
pub fn noise_posterior(k: &AnyKernel<f64>, st: &Stats, rec: &Record, rho: f64, screen: Option<f64>) -> Result<(Vec<f64>, Vec<f64>)> {
    if st.ou.is_some() || st.offset.is_some() || st.n != rec.len() || st.grids.len() != 1 {
        return Err(Error::Input("the lag grid's noise posterior is for one input's white noise, offset removed".into()));
    }
    let grid = st.grid();
    let p = grid.p();
    let post = posterior(k, st, rho)?;
    let x = covariance_factor(k, st, rho)?;
    let k2 = knot_kernel_mat(k, grid);
    let mut xk = Mat::<f64>::zeros(x.nrows(), p);
    matmul(xk.as_mut(), Accum::Replace, x.as_ref(), k2.as_ref(), 1.0, Par::Seq);
    let mut pm = k2.clone();
    matmul(pm.as_mut(), Accum::Add, xk.transpose(), xk.as_ref(), -1.0, Par::Seq);
    let eig = pm
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|_| Error::Numerical("the eigendecomposition of the posterior covariance on the lag grid did not converge".into()))?;
    let (vals, vecs) = (eig.S().column_vector(), eig.U());
    // P is PSD: the eigenvalues below rounding (those of K2's size times eps) are dropped; C' by
    // rows, largest eigenvalue first
    let top = vals.iter().fold(0.0f64, |m, &v| m.max(v.abs()));
    let keep: Vec<usize> = (0..p).rev().filter(|&c| vals[c] > 1e-14 * top).collect();
    let ct = Mat::from_fn(keep.len(), p, |c, j| vals[keep[c]].sqrt() * vecs[(j, keep[c])]);
    let lead = SCREEN_DIRECTIONS.min(keep.len());
    // what the other directions add to h_i at most, per |a_i|^2 (with a margin for rounding)
    let rest = keep.get(lead).map_or(1e-14 * top, |&c| vals[c]) * (1.0 + 1e-8);
    let sw = Switches::new(&rec.input)?;
    let out: Vec<(Vec<f64>, Vec<f64>)> = rec
        .t
        .par_chunks(POSTERIOR_ROWS)
        .enumerate()
        .map(|(b, ts)| {
            let i0 = b * POSTERIOR_ROWS;
            let mut rows = Mat::<f64>::zeros(p, ts.len());
            visit_rows(&sw, &grid.knots, ts, |i, j, v| rows[(j, i)] += v);
            let first = if screen.is_some() { lead } else { ct.nrows() };
            let mut ca = Mat::<f64>::zeros(first, ts.len());
            matmul(ca.as_mut(), Accum::Replace, ct.as_ref().subrows(0, first), rows.as_ref(), 1.0, Par::Seq);
            let (mut alpha, mut diag, mut rest_of) = (Vec::with_capacity(ts.len()), Vec::with_capacity(ts.len()), Vec::new());
            for i in 0..ts.len() {
                let a = rows.col(i);
                let f: f64 = a.iter().zip(&post.s_hat).map(|(a, s)| a * s).sum();
                let wr = 1.0 / (rho * rec.inv_weight(i0 + i));
                let al = wr * (rec.y[i0 + i] - f);
                let h: f64 = ca.col(i).iter().map(|v| v * v).sum();
                let d = match screen {
                    None => wr - wr * wr * h,
                    Some(bound) => {
                        let lower = wr - wr * wr * (h + rest * a.iter().map(|v| v * v).sum::<f64>());
                        if lower > 0.0 && al * al <= bound * lower {
                            lower
                        } else {
                            rest_of.push(i);
                            wr - wr * wr * h
                        }
                    }
                };
                alpha.push(al);
                diag.push(d);
            }
            if !rest_of.is_empty() {
                // the screen's samples above the bound: h_i completed by the other directions
                let sel = Mat::from_fn(p, rest_of.len(), |j, c| rows[(j, rest_of[c])]);
                let mut cr = Mat::<f64>::zeros(ct.nrows() - lead, rest_of.len());
                matmul(cr.as_mut(), Accum::Replace, ct.as_ref().subrows(lead, ct.nrows() - lead), sel.as_ref(), 1.0, Par::Seq);
                for (c, &i) in rest_of.iter().enumerate() {
                    let wr = 1.0 / (rho * rec.inv_weight(i0 + i));
                    diag[i] -= wr * wr * cr.col(c).iter().map(|v| v * v).sum::<f64>();
                }
            }
            (alpha, diag)
        })
        .collect();
    let (alpha, inv_diag): (Vec<Vec<f64>>, Vec<Vec<f64>>) = out.into_iter().unzip();
    Ok((alpha.concat(), inv_diag.concat()))
}

impl Posterior {
    /// The posterior of the step response from its weights w = lam A' Sigma^-1 y on the knots of
    /// `grid` (what a saved model keeps): s_hat = K2 w and the tail beyond L.
    pub fn from_weights(k: &AnyKernel<f64>, grid: &LagGrid, w: Vec<f64>) -> Result<Posterior> {
        let p = grid.p();
        if w.len() != p {
            return Err(Error::Input(format!("{} weights for a lag grid of {p} knots", w.len())));
        }
        let k2 = knot_kernel(k, &grid.knots);
        let s_hat = (0..p).map(|j| (0..p).map(|l| k2[j * p + l] * w[l]).sum()).collect();
        let q = k.rank();
        if !splits(k, grid.horizon()) {
            return Err(Error::Input(format!(
                "the lag grid's posterior beyond its horizon needs the split form of K2, which overflows for this kernel \
                 (gamma / beta = {:.3} of the DC kernel over a horizon of {:e}); use method dense or structured, or kernel ss",
                k.theta().get(1).copied().unwrap_or(0.0),
                grid.horizon()
            )));
        }
        let (mut tail_c0, mut tail_c) = (0.0, vec![0.0; q]);
        let (mut g, mut e) = ([0.0; MAX_RANK], [0.0; MAX_RANK]);
        for (&b, wj) in grid.knots[1..].iter().zip(&w) {
            tail_c0 += wj * k.step_split(b, &mut g[..q], &mut e[..q]);
            for h in 0..q {
                tail_c[h] += wj * g[h];
            }
        }
        let tail_rate = (0..q).map(|h| k.mu(h)).collect();
        Ok(Posterior { w, s_hat, tail_c0, tail_c, tail_rate })
    }
}

/// Predicted output for any step input at any times, O((n_new + m) p), rows never stored
/// beyond a block: A_new s_hat for lags up to L (the likelihood's model), and beyond L the
/// exact E[S(a) | y] of [`Posterior`] (continuous at L), summed by one sweep in time.
pub fn predict(grid: &LagGrid, post: &Posterior, input: &Excitation, at: &[f64]) -> Result<Vec<f64>> {
    let s_hat = &post.s_hat;
    if s_hat.len() != grid.p() || post.tail_c.len() != post.tail_rate.len() {
        return Err(Error::Input(format!("{} step-response values for a grid of {} knots", s_hat.len(), grid.p())));
    }
    let sw = Switches::new(input)?;
    let (order, sorted) = sorted_times(at)?;
    let p = grid.p();
    let vals: Vec<Vec<f64>> = sorted
        .par_chunks(BLOCK_ROWS)
        .map(|ts| {
            let mut v = vec![0.0; ts.len()];
            visit_rows(&sw, &grid.knots, ts, |i, j, w| v[i] += w * s_hat[j]);
            v
        })
        .collect();
    // Switches with lag > L entered A as s_hat_p each; replace by the tail. acc_h carries
    // sum du_k e^(-rate_h (t - d_k)) over them from sample to sample (times relative to origin).
    let (l, q) = (grid.horizon(), post.tail_rate.len());
    let (mut acc, mut entered, mut now, mut k) = (vec![0.0; q], 0usize, f64::NEG_INFINITY, 0usize);
    let mut out = vec![0.0; at.len()];
    for ((&i, v), &t) in order.iter().zip(vals.into_iter().flatten()).zip(&sorted) {
        let t = t - sw.origin;
        if now.is_finite() {
            for (a, r) in acc.iter_mut().zip(&post.tail_rate) {
                *a *= (-r * (t - now)).exp();
            }
        }
        now = t;
        while k < sw.d.len() && sw.d[k] < t - l {
            for (a, r) in acc.iter_mut().zip(&post.tail_rate) {
                *a += sw.du[k] * (-r * (t - sw.d[k])).exp();
            }
            entered = k + 1;
            k += 1;
        }
        let level = sw.p0[entered];
        let tail: f64 = post.tail_c0 * level + post.tail_c.iter().zip(&acc).map(|(c, a)| c * a).sum::<f64>();
        out[i] = v - s_hat[p - 1] * level + tail;
    }
    Ok(out)
}
