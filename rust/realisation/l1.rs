//! Least-L1 coefficients of the output-kernel system (paper section 3.4).
//!
//! Eq. 5 of the paper, `O (O + tau I) c = O y`, can have infinitely many
//! solutions when the output kernel `O` is (numerically) rank deficient, e.g.
//! with repeated sampling instants or a very smooth kernel. All of them give
//! the same fitted output `O c`. Section 3.4 picks the one with least
//! `||c||_1`, because every nonzero `c_i` is one delayed term of the transfer
//! function (eq. 20), so a sparse `c` gives a simpler model.
//!
//! The method is eqs. 22-24: with `B = O (O + tau I)` and `b = O y`, a
//! complete orthogonal decomposition `B = U T V'` at numerical rank `r`
//! reduces `B c = b` to `r` independent equations, and the least-L1 problem
//! is a linear program solved here with clarabel.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef, Side};

use crate::realisation::cod::{cod_unchecked, dot, first_non_finite, norm2, norm_inf};
pub use crate::realisation::cod::{
    complete_orthogonal_decomposition, complete_orthogonal_decomposition_with_threshold, default_rank_threshold, Cod,
    COD_MAX_DIM,
};
use crate::error::{Error, Result};
use crate::input::Excitation;
use crate::kernels::AnyKernel;
use crate::kernels::okernel::output_kernel;
use crate::record::check_samples;

/// Largest number of samples `n` that [`least_l1_coefficients`] accepts;
/// checked before anything is allocated.
///
/// Everything here is dense. The cost has two parts: forming `B` and its COD
/// (`O(n^3)` when `B` has full rank, `O(n^2 r)` at rank `r`), and the LP,
/// whose `r x n` dense equality block clarabel's sparse LDL (QDLDL) factors
/// at roughly `n r^2` per interior-point iteration (11-17 iterations).
///
/// Measured (release build, 2 cores, whole call):
///
/// | n    | TC kernel (rank)  | O = X X', r = n/2 | r = 0.9 n       | full rank |
/// |------|-------------------|-------------------|-----------------|-----------|
/// | 100  | 0.02 s (82)       | 0.01 s            | 0.02 s          | 0.00 s    |
/// | 300  | 0.05 s (77)       | 0.12 s            | 0.23 s          | 0.03 s    |
/// | 1000 | 0.18 s (32)       | 4.2 s             | 11.5 s, 180 MB  | 0.8 s     |
/// | 2000 | 0.61 s (21)       | TooLarge (3.8 s)  | TooLarge (6.4 s)| 7.7 s, 480 MB |
///
/// (TC kernel: step input, `lam = beta = 1`, `tau = 1e-2`, times uniform on
/// (0, 10].) At `n = 3000` a full-rank COD alone took 46 s and 1.6 GB, and
/// the LP at `r = n - 1` 386 s: 2000 keeps the worst accepted call under
/// ~10 s.
pub const L1_MAX_SAMPLES: usize = 2000;

/// Up to this many samples the LP is solved at any numerical rank: the
/// slowest measured case at `n = 1000` is `r = 900`, 11.5 s.
pub const L1_MAX_SAMPLES_ANY_RANK: usize = 1000;

/// For `n > L1_MAX_SAMPLES_ANY_RANK` the LP is attempted only when
/// `n * r^2 <= L1_MAX_LP_WORK` (`r` the numerical rank, known after the COD).
///
/// Beyond `n ~ 1000` clarabel's AMD ordering classifies the equality rows as
/// dense and the LDL runs about 5x slower per flop: measured `(n, r)` =
/// `(1200, 600)` 33 s, `(1500, 750)` 66 s, but `(1500, 364)` 9.1 s and
/// `(2000, 300)` 10.2 s, i.e. about `8e-8 s * n r^2`; `2e8` caps it near
/// 15 s. Realistic kernels have small `r` (21 at `n = 2000`) and pass.
pub const L1_MAX_LP_WORK: f64 = 2.0e8;

// The COD of B = O (O + tau I) is n x n.
const _: () = assert!(L1_MAX_SAMPLES <= COD_MAX_DIM);

/// Result of [`least_l1_coefficients`].
#[derive(Debug, Clone)]
pub struct L1Solution {
    /// The least-L1 coefficients (length `n`).
    pub c: Vec<f64>,
    /// Numerical rank of `B = O (O + tau I)`.
    pub rank: usize,
    /// `||B c - b||_2 / ||b||_2` with `b = O y` (0 when `b = 0`).
    pub constraint_residual: f64,
    /// What produced `c`: clarabel's final status (`"Solved"`,
    /// `"AlmostSolved"`), followed by `"+polished"` when the interior-point
    /// point was replaced by an exact basic solution (exact zeros); or, with
    /// no LP: `"FullRank"` (unique solution `c*`), `"ZeroRank"` (`B`
    /// numerically zero, `c = 0`), `"ZeroOutput"` (`y = 0`, `c = 0`).
    pub solver_status: String,
}

fn matvec(a: MatRef<'_, f64>, x: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.nrows()];
    for j in 0..a.ncols() {
        let xj = x[j];
        if xj == 0.0 {
            continue;
        }
        for (i, o) in out.iter_mut().enumerate() {
            *o += a[(i, j)] * xj;
        }
    }
    out
}

/// `||B c - b|| / ||b||` (absolute when `b = 0`).
fn relative_residual(bmat: MatRef<'_, f64>, rhs: &[f64], c: &[f64]) -> f64 {
    let bc = matvec(bmat, c);
    let diff: Vec<f64> = bc.iter().zip(rhs).map(|(p, q)| p - q).collect();
    let nb = norm2(rhs);
    let nd = norm2(&diff);
    if nb > 0.0 {
        nd / nb
    } else {
        nd
    }
}

/// Least-L1 solution of eq. 5, `O (O + tau I) c = O y` (paper section 3.4,
/// eqs. 22-24), at the default rank threshold `delta = n eps ||B||_inf`
/// (see [`default_rank_threshold`]).
///
/// `o` is the `n x n` output kernel (symmetric positive semidefinite,
/// possibly rank deficient), `tau > 0` the noise variance, `y` the `n`
/// outputs. Returns the `c` of least `||c||_1` among all solutions; every
/// solution has the same fitted output `O c` as `c* = (O + tau I)^-1 y`, up
/// to the directions dropped at the numerical rank: `||O (c - c*)|| <~
/// (delta / tau) ||c - c*||`.
///
/// Steps: `B = O (O + tau I)`, `b = O y`; COD `B = U T V'` at numerical rank
/// `r` ([`complete_orthogonal_decomposition`]); then the LP
/// `min sum s  s.t.  V' c = V' c*,  c - s <= 0,  -c - s <= 0` over `[c; s]`
/// with clarabel; finally the interior-point point is snapped to an exact
/// basic solution (at most `r` nonzeros) when that is no worse.
///
/// The equality rows are eq. 23, `T V' c = U' b`, multiplied on the left by
/// `T^-1` and with `U' b` written as `T V' c*` (equal in exact arithmetic since
/// `B c* = b`). This is the same feasible set, but its constraint matrix `V'`
/// has orthonormal rows instead of the condition number of `T` (up to
/// `1 / (n eps)`), and `c*` comes from a well-conditioned Cholesky solve, so
/// the interior-point tolerances act on `c` directly and `c*` is exactly
/// feasible. With the literal rows `T V'` the solver enforces the constraint
/// only weakly along the small pivots and returns a point that is neither
/// sparse nor on the rank-`r` feasible set (measured: `AlmostSolved`, 100 of
/// 100 entries nonzero, where this form gives 82 = `r` nonzeros).
///
/// Errors: [`Error::Input`] for a non-square or empty `o`, a length mismatch,
/// non-finite entries, an asymmetric `o`, or `tau <= 0`;
/// [`Error::TooLarge`] when `n > L1_MAX_SAMPLES` (checked before anything is
/// allocated) or when the LP at the found rank would be too large (see
/// [`L1_MAX_LP_WORK`]); [`Error::NotPositiveDefinite`] when `O + tau I` is
/// not; [`Error::Convergence`] / [`Error::Numerical`] when clarabel does not
/// solve the LP (the message names its status; `c*` remains a valid, if not
/// sparse, solution).
pub fn least_l1_coefficients(o: MatRef<'_, f64>, tau: f64, y: &[f64]) -> Result<L1Solution> {
    least_l1_impl(o, tau, y, None)
}

/// Least-L1 coefficients of an identified model: O = lam * O1 for `input` at the sample
/// times `t`, built densely, then [`least_l1_coefficients`]. Refused above
/// [`L1_MAX_SAMPLES`] before anything is allocated.
pub fn least_l1_for_model(
    k: &AnyKernel<f64>,
    input: &Excitation,
    t: &[f64],
    y: &[f64],
    lam: f64,
    tau: f64,
) -> Result<L1Solution> {
    check_samples(t, y)?;
    if t.len() > L1_MAX_SAMPLES {
        return Err(Error::TooLarge(format!(
            "least-L1 coefficients are dense (an LP in 2n variables): {} samples exceeds the limit of {L1_MAX_SAMPLES}; \
             use the l2 coefficients",
            t.len()
        )));
    }
    let mut o = output_kernel(k, input, t);
    for j in 0..t.len() {
        for i in 0..t.len() {
            o[(i, j)] *= lam;
        }
    }
    least_l1_coefficients(o.as_ref(), tau, y)
}

/// As [`least_l1_coefficients`] with rank threshold `delta = rtol *
/// ||B||_inf` (`B` after scaling `O` to unit max entry). The default is
/// `rtol = n * f64::EPSILON`; the paper's MATLAB call
/// `cod(B, eps(norm(B, inf)))` corresponds to `rtol = f64::EPSILON`.
pub fn least_l1_coefficients_with_rtol(
    o: MatRef<'_, f64>,
    tau: f64,
    y: &[f64],
    rtol: f64,
) -> Result<L1Solution> {
    if !(rtol.is_finite() && rtol >= 0.0) {
        return Err(Error::Input(format!(
            "rank tolerance rtol must be finite and >= 0, got {rtol}"
        )));
    }
    least_l1_impl(o, tau, y, Some(rtol))
}

fn check_l1_input(o: MatRef<'_, f64>, tau: f64, y: &[f64]) -> Result<()> {
    let n = o.nrows();
    if o.ncols() != n {
        return Err(Error::Input(format!(
            "output kernel O must be square, got {} x {}",
            o.nrows(),
            o.ncols()
        )));
    }
    if n == 0 {
        return Err(Error::Input(
            "output kernel O is empty; need at least one sample".into(),
        ));
    }
    if n > L1_MAX_SAMPLES {
        return Err(Error::TooLarge(format!(
            "least-L1 coefficients for n = {n} samples: the dense COD + LP is limited to \
             n <= {L1_MAX_SAMPLES} (L1_MAX_SAMPLES); use the least-squares solution \
             c = (O + tau I)^-1 y, which gives the same fitted output, or subsample the data"
        )));
    }
    if y.len() != n {
        return Err(Error::Input(format!(
            "y has length {} but O is {n} x {n}; they must match",
            y.len()
        )));
    }
    if !(tau.is_finite() && tau > 0.0) {
        return Err(Error::Input(format!(
            "noise variance tau must be finite and > 0, got {tau}"
        )));
    }
    if let Some((i, j)) = first_non_finite(o) {
        return Err(Error::Input(format!(
            "output kernel O has a non-finite entry at ({i}, {j}); remove NaN/inf values"
        )));
    }
    if let Some(i) = y.iter().position(|v| !v.is_finite()) {
        return Err(Error::Input(format!(
            "y has a non-finite entry at index {i}; remove NaN/inf values"
        )));
    }
    // Kernel formulas are symmetric up to rounding; anything larger means
    // the caller built the wrong matrix.
    let sym_tol = 1e-10 * o.norm_max();
    for j in 0..n {
        for i in 0..j {
            let d = (o[(i, j)] - o[(j, i)]).abs();
            if d > sym_tol {
                return Err(Error::Input(format!(
                    "output kernel O is not symmetric: |O[{i},{j}] - O[{j},{i}]| = {d:e} \
                     (> 1e-10 * max|O|); pass a symmetric kernel matrix"
                )));
            }
        }
    }
    Ok(())
}

fn least_l1_impl(o: MatRef<'_, f64>, tau: f64, y: &[f64], rtol: Option<f64>) -> Result<L1Solution> {
    check_l1_input(o, tau, y)?;
    let n = o.nrows();

    // Eq. 5 is homogeneous: with O = so * Os, tau = so * taus, y = sy * ys the
    // solutions are c = (sy / so) * cs. Working with unit-size Os and ys
    // keeps B = O (O + tau I) clear of overflow and underflow.
    let so = o.norm_max();
    let sy = y.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if so == 0.0 {
        // O = 0: B = 0 and b = 0, every c solves eq. 5; c = 0 has least L1 norm.
        return Ok(L1Solution {
            c: vec![0.0; n],
            rank: 0,
            constraint_residual: 0.0,
            solver_status: "ZeroRank".into(),
        });
    }
    let taus = tau / so;
    if !taus.is_finite() || taus == 0.0 {
        return Err(Error::Input(format!(
            "tau / max|O| = {tau:e} / {so:e} is not representable; rescale O and tau"
        )));
    }

    // Symmetrise so that B = O O + tau O is exactly what eq. 22 says.
    let os = Mat::<f64>::from_fn(n, n, |i, j| 0.5 * (o[(i, j)] + o[(j, i)]) / so);
    let sy_safe = if sy > 0.0 { sy } else { 1.0 };
    let ycol = Mat::<f64>::from_fn(n, 1, |i, _| y[i] / sy_safe);
    let bmat = form_b(&os, taus);
    let bvec_m = &os * &ycol;
    let bvec: Vec<f64> = (0..n).map(|i| bvec_m[(i, 0)]).collect();
    if first_non_finite(bmat.as_ref()).is_some() {
        return Err(Error::Input(format!(
            "B = O (O + tau I) overflows for tau / max|O| = {taus:e}; tau is far too large"
        )));
    }

    // c* = (O + tau I)^-1 y: one exact solution of eq. 5 (Cholesky is stable
    // here since tau > 0 bounds the condition number by (||O|| + tau) / tau).
    let mut a = os.clone();
    for i in 0..n {
        a[(i, i)] += taus;
    }
    let llt = a.llt(Side::Lower).map_err(|e| {
        let faer::linalg::cholesky::llt::factor::LltError::NonPositivePivot { index } = e;
        let k = index.min(n - 1);
        Error::NotPositiveDefinite {
            pivot: index,
            value: a[(k, k)] * so,
        }
    })?;
    let cstar_m = llt.solve(&ycol);
    let cstar: Vec<f64> = (0..n).map(|i| cstar_m[(i, 0)]).collect();
    let unscale = sy / so;
    let finish = |c: Vec<f64>| -> Vec<f64> { c.into_iter().map(|x| x * unscale).collect() };

    let delta = match rtol {
        Some(t) => t * norm_inf(bmat.as_ref()),
        None => default_rank_threshold(bmat.as_ref()),
    };
    let cod = cod_unchecked(bmat.as_ref(), delta)?;
    let rank = cod.rank;

    if sy == 0.0 {
        // y = 0: b = 0 and c = 0 is the least-L1 solution.
        return Ok(L1Solution {
            c: vec![0.0; n],
            rank,
            constraint_residual: 0.0,
            solver_status: "ZeroOutput".into(),
        });
    }
    if rank == 0 {
        // B is numerically zero: every c solves eq. 5 to within the rank
        // threshold and c = 0 has the least L1 norm.
        let c = vec![0.0; n];
        let res = relative_residual(bmat.as_ref(), &bvec, &c);
        return Ok(L1Solution {
            c,
            rank,
            constraint_residual: res,
            solver_status: "ZeroRank".into(),
        });
    }
    if rank == n {
        // Unique solution: nothing to optimise.
        let res = relative_residual(bmat.as_ref(), &bvec, &cstar);
        return Ok(L1Solution {
            c: finish(cstar),
            rank,
            constraint_residual: res,
            solver_status: "FullRank".into(),
        });
    }
    let work = n as f64 * (rank as f64) * (rank as f64);
    if n > L1_MAX_SAMPLES_ANY_RANK && work > L1_MAX_LP_WORK {
        return Err(Error::TooLarge(format!(
            "least-L1 LP for n = {n} samples at numerical rank r = {rank}: n * r^2 = {work:.2e} \
             exceeds L1_MAX_LP_WORK = {L1_MAX_LP_WORK:.1e} (the dense LP would take minutes); \
             use c = (O + tau I)^-1 y, which gives the same fitted output, or subsample the data"
        )));
    }

    // w = V' c*, scaled to unit max so that clarabel's absolute tolerances
    // are relative to the size of c.
    let v = cod.v.as_ref();
    let cscale = {
        let s = cstar.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        if s > 0.0 {
            s
        } else {
            1.0
        }
    };
    let w: Vec<f64> = (0..rank)
        .map(|k| (0..n).map(|i| v[(i, k)] * cstar[i]).sum::<f64>() / cscale)
        .collect();

    let (c_unit, status) = solve_l1_lp(v, &w)?;
    let c_lp: Vec<f64> = c_unit.iter().map(|x| x * cscale).collect();
    let res_lp = relative_residual(bmat.as_ref(), &bvec, &c_lp);

    // Keep the sparsest exact candidate that is as good as the LP point.
    let l1_lp: f64 = c_lp.iter().map(|x| x.abs()).sum();
    let mut best: Option<(Vec<f64>, f64, usize)> = None;
    for cp in polish_candidates(v, &w, &c_unit) {
        let cp: Vec<f64> = cp.iter().map(|x| x * cscale).collect();
        let res_p = relative_residual(bmat.as_ref(), &bvec, &cp);
        let l1_p: f64 = cp.iter().map(|x| x.abs()).sum();
        let nnz = cp.iter().filter(|x| **x != 0.0).count();
        let ok = res_p <= 10.0 * res_lp.max(1e-12) && l1_p <= l1_lp * (1.0 + 1e-7);
        if ok && best.as_ref().is_none_or(|b| nnz < b.2) {
            best = Some((cp, res_p, nnz));
        }
    }
    let (c, res, polished) = match best {
        Some((cp, res_p, _)) => (cp, res_p, true),
        None => (c_lp, res_lp, false),
    };

    // Our own acceptance test on eq. 22, independent of the solver's scaled
    // residuals: allow what c* itself leaves, plus what dropping the
    // directions below the rank threshold can cost.
    let res_star = relative_residual(bmat.as_ref(), &bvec, &cstar);
    let nb = norm2(&bvec);
    let dropped = if nb > 0.0 {
        10.0 * (cod.truncation + cod.threshold) * norm2(&c) / nb
    } else {
        0.0
    };
    let res_tol = 1e-6f64.max(100.0 * res_star).max(dropped);
    if res > res_tol || res.is_nan() {
        return Err(Error::Numerical(format!(
            "least-L1 LP ended with status {status} but its c violates B c = b: \
             relative residual {res:e} > {res_tol:e}; use c = (O + tau I)^-1 y instead"
        )));
    }

    Ok(L1Solution {
        c: finish(c),
        rank,
        constraint_residual: res,
        solver_status: if polished {
            format!("{status}+polished")
        } else {
            status
        },
    })
}

/// `B = O O + tau O` for a symmetric `O`.
fn form_b(os: &Mat<f64>, tau: f64) -> Mat<f64> {
    let n = os.nrows();
    let mut bmat = os * os;
    for j in 0..n {
        for i in 0..n {
            bmat[(i, j)] += tau * os[(i, j)];
        }
    }
    bmat
}

/// Solves `min ||c||_1 s.t. V' c = w` as the LP over `x = [c; s]`:
/// `min 1's` with `[V', 0] x = w` (zero cone) and `c - s <= 0`,
/// `-c - s <= 0` (nonnegative cone on the slacks).
fn solve_l1_lp(v: MatRef<'_, f64>, w: &[f64]) -> Result<(Vec<f64>, String)> {
    let n = v.nrows();
    let r = v.ncols();
    let m = r + 2 * n;

    // CSC of A (m x 2n). Column j < n: dense V'[:, j] = V[j, :], then +1 in
    // row r + j and -1 in row r + n + j. Column n + j: -1 in both.
    let nnz = n * r + 4 * n;
    let mut colptr = Vec::with_capacity(2 * n + 1);
    let mut rowval = Vec::with_capacity(nnz);
    let mut nzval = Vec::with_capacity(nnz);
    colptr.push(0);
    for j in 0..n {
        for k in 0..r {
            rowval.push(k);
            nzval.push(v[(j, k)]);
        }
        rowval.push(r + j);
        nzval.push(1.0);
        rowval.push(r + n + j);
        nzval.push(-1.0);
        colptr.push(rowval.len());
    }
    for j in 0..n {
        rowval.push(r + j);
        nzval.push(-1.0);
        rowval.push(r + n + j);
        nzval.push(-1.0);
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(m, 2 * n, colptr, rowval, nzval);
    let p = CscMatrix::<f64>::zeros((2 * n, 2 * n));
    let mut q = vec![0.0; 2 * n];
    for qj in q.iter_mut().skip(n) {
        *qj = 1.0;
    }
    let mut bl = vec![0.0; m];
    bl[..r].copy_from_slice(w);
    let cones = [
        SupportedConeT::ZeroConeT(r),
        SupportedConeT::NonnegativeConeT(2 * n),
    ];

    let settings = DefaultSettingsBuilder::<f64>::default()
        .verbose(false)
        .max_iter(200)
        .build()
        .map_err(|e| Error::Numerical(format!("clarabel settings rejected: {e}")))?;
    let mut solver = DefaultSolver::new(&p, &q, &a, &bl, &cones, settings)
        .map_err(|e| Error::Numerical(format!("clarabel rejected the least-L1 LP: {e:?}")))?;
    solver.solve();
    let sol = &solver.solution;
    let status = format!("{:?}", sol.status);
    match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {}
        SolverStatus::MaxIterations
        | SolverStatus::MaxTime
        | SolverStatus::InsufficientProgress => {
            return Err(Error::Convergence(format!(
                "least-L1 LP did not converge: clarabel status {status} after {} \
                 iterations; use c = (O + tau I)^-1 y instead",
                sol.iterations
            )));
        }
        _ => {
            return Err(Error::Numerical(format!(
                "least-L1 LP failed: clarabel status {status} (the LP is feasible and \
                 bounded, so this is numerical trouble); use c = (O + tau I)^-1 y instead"
            )));
        }
    }
    if sol.x.len() != 2 * n || sol.x.iter().any(|x| !x.is_finite()) {
        return Err(Error::Numerical(format!(
            "least-L1 LP returned a non-finite point with status {status}"
        )));
    }
    Ok((sol.x[..n].to_vec(), status))
}

/// Candidate exact solutions near an interior-point point `c` of
/// `min ||c||_1 s.t. V' c = w`, with exact zeros.
///
/// Interior-point methods stop near, not at, a vertex (and on a degenerate
/// optimal face, e.g. duplicated samples, at its centre), so entries that
/// should be zero come out as ~1e-6 relative. Candidates: (1) a basic
/// solution: take indices in decreasing `|c_i|`, keep those whose rows of `V`
/// are linearly independent until `r` are kept, solve the square system
/// `V_S' c_S = w`; (2) the thresholded support with the minimum-2-norm
/// solution on it. The caller keeps a candidate only if it satisfies the
/// constraint and its `||c||_1` is no larger than the LP's.
fn polish_candidates(v: MatRef<'_, f64>, w: &[f64], c: &[f64]) -> Vec<Vec<f64>> {
    let n = v.nrows();
    let r = v.ncols();
    let mut out = Vec::new();
    let cmax = c.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    if cmax == 0.0 || r == 0 || r >= n {
        return out;
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| c[j].abs().total_cmp(&c[i].abs()));

    // (1) Greedy basis by modified Gram-Schmidt (twice) on the rows of V.
    let mut basis: Vec<Vec<f64>> = Vec::with_capacity(r);
    let mut chosen: Vec<usize> = Vec::with_capacity(r);
    for &i in &order {
        if chosen.len() == r {
            break;
        }
        let row: Vec<f64> = (0..r).map(|k| v[(i, k)]).collect();
        let rn = norm2(&row);
        if rn == 0.0 {
            continue;
        }
        let mut x = row;
        for _ in 0..2 {
            for q in &basis {
                let d = dot(q, &x);
                for (xi, qi) in x.iter_mut().zip(q) {
                    *xi -= d * qi;
                }
            }
        }
        let xn = norm2(&x);
        if xn > 1e-6 * rn {
            for xi in x.iter_mut() {
                *xi /= xn;
            }
            basis.push(x);
            chosen.push(i);
        }
    }
    if chosen.len() == r {
        let m = Mat::<f64>::from_fn(r, r, |k, l| v[(chosen[l], k)]);
        let rhs = Mat::<f64>::from_fn(r, 1, |k, _| w[k]);
        let sol = m.partial_piv_lu().solve(&rhs);
        let mut cp = vec![0.0; n];
        for (l, &i) in chosen.iter().enumerate() {
            cp[i] = sol[(l, 0)];
        }
        if cp.iter().all(|x| x.is_finite()) {
            out.push(cp);
        }
    }

    // (2) Thresholded support, minimum 2-norm: c_S = Q (R')^-1 w with V_S = Q R.
    let thr = 1e-6 * cmax;
    let support: Vec<usize> = (0..n).filter(|&i| c[i].abs() > thr).collect();
    let ns = support.len();
    if ns >= r && ns < n {
        let mmat = Mat::<f64>::from_fn(ns, r, |i, k| v[(support[i], k)]);
        let qr = mmat.qr();
        let rr = qr.thin_R();
        let dmax = (0..r).fold(0.0f64, |a, k| a.max(rr[(k, k)].abs()));
        let dmin = (0..r).fold(f64::INFINITY, |a, k| a.min(rr[(k, k)].abs()));
        if dmin > 1e-10 * dmax {
            let mut zv = vec![0.0; r];
            for k in 0..r {
                let mut s = w[k];
                for l in 0..k {
                    s -= rr[(l, k)] * zv[l];
                }
                zv[k] = s / rr[(k, k)];
            }
            let qt = qr.compute_thin_Q();
            let mut cp = vec![0.0; n];
            for (i, &si) in support.iter().enumerate() {
                cp[si] = (0..r).map(|k| qt[(i, k)] * zv[k]).sum();
            }
            if cp.iter().all(|x| x.is_finite()) {
                out.push(cp);
            }
        }
    }
    out
}
