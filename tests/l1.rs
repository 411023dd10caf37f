//! Integration tests of the least-L1 coefficients (paper section 3.4, eq. 5)
//! on realistic output kernels: a step input at d = 0 through the
//! first-order stable-spline (TC) kernel k(a, b) = lam exp(-beta max(a, b)),
//! so O_ij = K2(t_i, t_j) = int_0^t_i int_0^t_j k(s, u) du ds.

use ctkrs::error::Error;
use ctkrs::realisation::l1::{
    complete_orthogonal_decomposition, complete_orthogonal_decomposition_with_threshold,
    least_l1_coefficients, least_l1_coefficients_with_rtol, Cod, L1Solution, COD_MAX_DIM,
    L1_MAX_SAMPLES,
};
use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef, Side};

const LAM: f64 = 1.0;
const BETA: f64 = 1.0;

/// Closed form of K2 for a >= b:
/// 2 (1 - e^{-beta b}(1 + beta b)) / beta^2 + b (e^{-beta b} - e^{-beta a}) / beta.
fn k2_closed(a: f64, b: f64) -> f64 {
    let (a, b) = if a >= b { (a, b) } else { (b, a) };
    LAM * (2.0 * (1.0 - (-BETA * b).exp() * (1.0 + BETA * b)) / (BETA * BETA)
        + b * ((-BETA * b).exp() - (-BETA * a).exp()) / BETA)
}

/// Gauss-Legendre nodes and weights on [-1, 1] (Newton on P_m).
fn gauss_legendre(m: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(m);
    for i in 0..m {
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (m as f64 + 0.5)).cos();
        let mut dp = 0.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=m {
                let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            dp = m as f64 * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-15 {
                break;
            }
        }
        out.push((x, 2.0 / ((1.0 - x * x) * dp * dp)));
    }
    out
}

/// Composite Gauss-Legendre integral of f over [lo, hi] with `panels` panels.
fn integrate(f: &dyn Fn(f64) -> f64, lo: f64, hi: f64, panels: usize, gl: &[(f64, f64)]) -> f64 {
    if hi <= lo {
        return 0.0;
    }
    let h = (hi - lo) / panels as f64;
    let mut s = 0.0;
    for p in 0..panels {
        let (a, b) = (lo + p as f64 * h, lo + (p + 1) as f64 * h);
        for &(x, w) in gl {
            s += 0.5 * (b - a) * w * f(0.5 * (a + b) + 0.5 * (b - a) * x);
        }
    }
    s
}

/// K2(a, b) by numerical double integration of k, independent of the closed
/// form. Panels break at the kinks (u = s inside, s = b outside).
fn k2_numeric(a: f64, b: f64, gl: &[(f64, f64)]) -> f64 {
    let k = |s: f64, u: f64| LAM * (-BETA * s.max(u)).exp();
    let inner = |s: f64| {
        let m = s.min(b);
        integrate(&|u| k(s, u), 0.0, m, 2, gl) + integrate(&|u| k(s, u), m, b, 2, gl)
    };
    let m = a.min(b);
    integrate(&inner, 0.0, m, 4, gl) + integrate(&inner, m, a, 4, gl)
}

fn kernel_matrix(times: &[f64], f: impl Fn(f64, f64) -> f64) -> Mat<f64> {
    let n = times.len();
    let mut o = Mat::<f64>::zeros(n, n);
    for j in 0..n {
        for i in 0..=j {
            let v = f(times[i], times[j]);
            o[(i, j)] = v;
            o[(j, i)] = v;
        }
    }
    o
}

/// Deterministic uniform noise in [-0.5, 0.5).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
    }
}

/// Noisy step response of 2 / (1.5 s + 1).
fn outputs(times: &[f64], seed: u64) -> Vec<f64> {
    let mut g = Lcg(seed);
    times
        .iter()
        .map(|t| 2.0 * (1.0 - (-t / 1.5f64).exp()) + 0.1 * g.next())
        .collect()
}

fn uniform_times(n: usize, tmax: f64) -> Vec<f64> {
    (1..=n).map(|i| tmax * i as f64 / n as f64).collect()
}

/// c* = (O + tau I)^-1 y by faer's Cholesky.
fn c_l2(o: MatRef<'_, f64>, tau: f64, y: &[f64]) -> Vec<f64> {
    let n = o.nrows();
    let mut a = o.to_owned();
    for i in 0..n {
        a[(i, i)] += tau;
    }
    let yc = Mat::<f64>::from_fn(n, 1, |i, _| y[i]);
    let c = a.llt(Side::Lower).expect("O + tau I is SPD").solve(&yc);
    (0..n).map(|i| c[(i, 0)]).collect()
}

fn col(x: &[f64]) -> Mat<f64> {
    Mat::from_fn(x.len(), 1, |i, _| x[i])
}

fn l1(x: &[f64]) -> f64 {
    x.iter().map(|v| v.abs()).sum()
}

fn nnz(x: &[f64]) -> usize {
    let m = x.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    x.iter().filter(|v| v.abs() > 1e-9 * m).count()
}

fn b_matrix(o: MatRef<'_, f64>, tau: f64) -> Mat<f64> {
    let n = o.nrows();
    let mut a = o.to_owned();
    for i in 0..n {
        a[(i, i)] += tau;
    }
    o * &a
}

/// ||B c - b|| / ||b||, recomputed here from O.
fn residual(o: MatRef<'_, f64>, tau: f64, y: &[f64], c: &[f64]) -> f64 {
    let b = o * col(y);
    let bc = b_matrix(o, tau) * col(c);
    (&bc - &b).norm_l2() / b.norm_l2()
}

/// ||O c1 - O c2|| / ||O c2||.
fn fit_diff(o: MatRef<'_, f64>, c1: &[f64], c2: &[f64]) -> f64 {
    let f1 = o * col(c1);
    let f2 = o * col(c2);
    (&f1 - &f2).norm_l2() / f2.norm_l2()
}

fn check_cod(b: MatRef<'_, f64>, cod: &Cod) {
    let (m, n, r) = (b.nrows(), b.ncols(), cod.rank);
    assert_eq!(cod.u.shape(), (m, r));
    assert_eq!(cod.t.shape(), (r, r));
    assert_eq!(cod.v.shape(), (n, r));
    let rec = &cod.u * &cod.t * cod.v.transpose();
    let rel = (&rec - b).norm_l2() / b.norm_l2();
    assert!(rel <= 1e-12, "||U T V' - B|| / ||B|| = {rel:e}");
    let eye = Mat::<f64>::identity(r, r);
    let ou = (cod.u.transpose() * &cod.u - &eye).norm_max();
    let ov = (cod.v.transpose() * &cod.v - &eye).norm_max();
    assert!(ou <= 1e-12, "U'U - I = {ou:e}");
    assert!(ov <= 1e-12, "V'V - I = {ov:e}");
    for j in 0..r {
        for i in 0..j {
            assert_eq!(cod.t[(i, j)], 0.0, "T must be lower triangular");
        }
        assert!(cod.t[(j, j)].abs() > 0.0, "T must be nonsingular");
    }
}

/// The common checks of an L1 solution against c* = (O + tau I)^-1 y.
/// Fitted outputs must agree up to what the rank truncation allows: the
/// dropped directions have sigma_B = lam (lam + tau) <= delta, so
/// lam <= delta / tau and ||O (c - c*)|| <= (delta / tau) ||c - c*||; checked
/// with a factor 2 plus 1e-8 for the LP tolerance, and never above `fit_cap`.
fn check_l1(o: MatRef<'_, f64>, tau: f64, y: &[f64], sol: &L1Solution, fit_cap: f64) -> Vec<f64> {
    let n = o.nrows();
    let cs = c_l2(o, tau, y);
    assert_eq!(sol.c.len(), n);
    assert!(
        sol.solver_status.starts_with("Solved")
            || sol.solver_status.starts_with("AlmostSolved")
            || sol.solver_status == "FullRank",
        "status {}",
        sol.solver_status
    );
    let res = residual(o, tau, y, &sol.c);
    assert!(res <= 1e-9, "recomputed ||Bc - b|| / ||b|| = {res:e}");
    assert!(
        sol.constraint_residual <= 1e-9,
        "reported {}",
        sol.constraint_residual
    );
    assert!(
        (res - sol.constraint_residual).abs() <= 1e-10,
        "reported residual {} vs recomputed {res}",
        sol.constraint_residual
    );
    let (a1, a2) = (l1(&sol.c), l1(&cs));
    assert!(
        a1 <= a2 * (1.0 + 1e-7),
        "||c_l1||_1 = {a1} > ||c*||_1 = {a2}"
    );
    let fd = fit_diff(o, &sol.c, &cs);
    let b = b_matrix(o, tau);
    let b_inf = (0..n)
        .map(|i| (0..n).map(|j| b[(i, j)].abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let delta = n as f64 * f64::EPSILON * b_inf;
    let dc: Vec<f64> = sol.c.iter().zip(&cs).map(|(a, b)| a - b).collect();
    let bound = delta / tau * col(&dc).norm_l2() / (o * col(&cs)).norm_l2();
    let fit_tol = (2.0 * bound + 1e-8).min(fit_cap);
    assert!(
        fd <= fit_tol,
        "fitted outputs differ by {fd:e} > {fit_tol:e} (bound {bound:e})"
    );
    assert!(nnz(&sol.c) <= nnz(&cs), "L1 solution is denser than c*");
    if sol.solver_status.ends_with("+polished") {
        let exact = sol.c.iter().filter(|x| **x != 0.0).count();
        assert!(
            exact <= sol.rank,
            "basic solution has {exact} > r = {} nonzeros",
            sol.rank
        );
    }
    cs
}

#[test]
fn k2_closed_form_matches_double_integral() {
    let gl = gauss_legendre(10);
    for &(a, b) in &[(0.3, 0.1), (1.0, 1.0), (2.5, 0.7), (0.2, 4.0), (7.3, 6.1)] {
        let (num, cf) = (k2_numeric(a, b, &gl), k2_closed(a, b));
        assert!(
            (num - cf).abs() <= 1e-12 * cf.abs().max(1e-3),
            "K2({a}, {b}): {num} vs {cf}"
        );
    }
}

#[test]
fn cod_reproduces_b_of_a_realistic_kernel() {
    let tau = 1e-2;
    let o = kernel_matrix(&uniform_times(120, 10.0), k2_closed);
    let b = b_matrix(o.as_ref(), tau);
    let cod = complete_orthogonal_decomposition(b.as_ref()).unwrap();
    assert!(cod.rank > 10 && cod.rank < 120, "rank {}", cod.rank);
    check_cod(b.as_ref(), &cod);
    // The pivoted-QR rank agrees with the SVD count at the same threshold.
    let sv = b.singular_values().unwrap();
    let r_svd = sv.iter().filter(|s| **s > cod.threshold).count();
    assert!(
        cod.rank.abs_diff(r_svd) <= 3,
        "QR rank {} vs SVD rank {r_svd}",
        cod.rank
    );
}

#[test]
fn cod_rank_is_revealed_with_repeated_sampling_times() {
    // 60 distinct times, each sampled twice: O has exactly duplicated rows.
    // (faer's own col_piv_qr reports |R_77| ~ 1e-21 here, i.e. rank 7.)
    let times: Vec<f64> = (0..120).map(|i| 10.0 * (i / 2 + 1) as f64 / 60.0).collect();
    let o = kernel_matrix(&times, k2_closed);
    let b = b_matrix(o.as_ref(), 1e-2);
    let cod = complete_orthogonal_decomposition(b.as_ref()).unwrap();
    check_cod(b.as_ref(), &cod);
    let sv = b.singular_values().unwrap();
    let r_svd = sv.iter().filter(|s| **s > cod.threshold).count();
    assert!(
        cod.rank <= 60,
        "rank {} exceeds the 60 distinct times",
        cod.rank
    );
    assert!(
        cod.rank.abs_diff(r_svd) <= 3,
        "QR rank {} vs SVD rank {r_svd}",
        cod.rank
    );
}

#[test]
fn cod_of_exactly_low_rank_and_rectangular_matrices() {
    let mut g = Lcg(3);
    let x = Mat::<f64>::from_fn(50, 5, |_, _| g.next());
    let o = &x * x.transpose();
    let b = b_matrix(o.as_ref(), 0.1);
    let cod = complete_orthogonal_decomposition(b.as_ref()).unwrap();
    assert_eq!(cod.rank, 5);
    check_cod(b.as_ref(), &cod);

    let l = Mat::<f64>::from_fn(7, 2, |_, _| g.next());
    let rt = Mat::<f64>::from_fn(2, 4, |_, _| g.next());
    let a = &l * &rt; // 7 x 4, rank 2
    let cod = complete_orthogonal_decomposition(a.as_ref()).unwrap();
    assert_eq!(cod.rank, 2);
    check_cod(a.as_ref(), &cod);
    let cod = complete_orthogonal_decomposition(a.transpose()).unwrap();
    assert_eq!(cod.rank, 2);
    check_cod(a.transpose(), &cod);

    // A huge threshold gives rank 0; an empty matrix is fine too.
    let cod = complete_orthogonal_decomposition_with_threshold(a.as_ref(), 1e10).unwrap();
    assert_eq!(
        (cod.rank, cod.u.shape(), cod.v.shape()),
        (0, (7, 0), (4, 0))
    );
    let empty = Mat::<f64>::zeros(0, 3);
    assert_eq!(
        complete_orthogonal_decomposition(empty.as_ref())
            .unwrap()
            .rank,
        0
    );
}

#[test]
fn cod_rejects_bad_input() {
    let mut a = Mat::<f64>::identity(3, 3);
    a[(1, 2)] = f64::NAN;
    assert!(matches!(
        complete_orthogonal_decomposition(a.as_ref()),
        Err(Error::Input(_))
    ));
    let a = Mat::<f64>::identity(3, 3);
    assert!(matches!(
        complete_orthogonal_decomposition_with_threshold(a.as_ref(), -1.0),
        Err(Error::Input(_))
    ));
    let one = 1.0;
    let big = MatRef::from_repeated_ref(&one, COD_MAX_DIM + 1, 2);
    assert!(matches!(
        complete_orthogonal_decomposition(big),
        Err(Error::TooLarge(_))
    ));
}

#[test]
fn l1_on_tc_kernel_built_by_quadrature() {
    let gl = gauss_legendre(8);
    let times = uniform_times(80, 10.0);
    let o = kernel_matrix(&times, |a, b| k2_numeric(a, b, &gl));
    let y = outputs(&times, 11);
    let tau = 1e-2;
    let sol = least_l1_coefficients(o.as_ref(), tau, &y).unwrap();
    assert!(
        sol.rank < 80,
        "expected a numerically rank-deficient B, rank {}",
        sol.rank
    );
    check_l1(o.as_ref(), tau, &y, &sol, 1e-4);
}

#[test]
fn l1_on_tc_kernel_is_sparser_with_smaller_l1_norm() {
    for &(n, tau) in &[(100usize, 1e-2), (150, 1e-3)] {
        let times = uniform_times(n, 10.0);
        let o = kernel_matrix(&times, k2_closed);
        let y = outputs(&times, n as u64);
        let sol = least_l1_coefficients(o.as_ref(), tau, &y).unwrap();
        let cs = check_l1(o.as_ref(), tau, &y, &sol, 1e-4);
        assert!(sol.rank < n);
        // Strictly better than c* when the solution set is not a point.
        assert!(
            l1(&sol.c) < 0.99 * l1(&cs),
            "n = {n}: {} vs {}",
            l1(&sol.c),
            l1(&cs)
        );
        assert!(nnz(&sol.c) < n, "n = {n}: no sparsity gained");
    }
}

#[test]
fn l1_with_low_rank_kernel_uses_at_most_rank_terms() {
    // O = X X' with five exponential modes: rank(B) = 5 exactly.
    let n = 100;
    let times = uniform_times(n, 10.0);
    let x = Mat::<f64>::from_fn(n, 5, |i, k| (-(k as f64 + 0.5) * times[i]).exp());
    let o = &x * x.transpose();
    let y = outputs(&times, 5);
    let tau = 1e-2;
    let sol = least_l1_coefficients(o.as_ref(), tau, &y).unwrap();
    assert_eq!(sol.rank, 5);
    let cs = check_l1(o.as_ref(), tau, &y, &sol, 1e-8);
    assert!(
        sol.c.iter().filter(|c| **c != 0.0).count() <= 5,
        "c = {:?}",
        sol.c
    );
    assert!(l1(&sol.c) < 0.5 * l1(&cs));
}

#[test]
fn l1_with_repeated_times_keeps_one_term_per_time() {
    let times: Vec<f64> = (0..120).map(|i| 10.0 * (i / 2 + 1) as f64 / 60.0).collect();
    let o = kernel_matrix(&times, k2_closed);
    let y = outputs(&times, 9);
    let tau = 1e-2;
    let sol = least_l1_coefficients(o.as_ref(), tau, &y).unwrap();
    assert!(sol.rank <= 60);
    check_l1(o.as_ref(), tau, &y, &sol, 1e-4);
    // Duplicated rows can share one coefficient: the basic solution never
    // splits it over both copies (c* splits it evenly).
    for p in 0..60 {
        let (a, b) = (sol.c[2 * p], sol.c[2 * p + 1]);
        assert!(
            a == 0.0 || b == 0.0,
            "time {p}: both copies nonzero ({a}, {b})"
        );
    }
}

#[test]
fn l1_is_scale_invariant_and_survives_extreme_scales() {
    let times = uniform_times(60, 6.0);
    let o = kernel_matrix(&times, k2_closed);
    let y = outputs(&times, 1);
    let tau = 1e-2;
    let base = least_l1_coefficients(o.as_ref(), tau, &y).unwrap();
    for &(so, sy) in &[(1e-150, 1.0), (1e150, 1.0), (1.0, 1e-200), (1e6, 1e6)] {
        let os = Mat::<f64>::from_fn(60, 60, |i, j| o[(i, j)] * so);
        let ys: Vec<f64> = y.iter().map(|v| v * sy).collect();
        let sol = least_l1_coefficients(os.as_ref(), tau * so, &ys).unwrap();
        assert_eq!(sol.rank, base.rank, "scale ({so:e}, {sy:e})");
        let diff: f64 = sol
            .c
            .iter()
            .zip(&base.c)
            .map(|(a, b)| (a * so / sy - b).abs())
            .sum::<f64>();
        assert!(
            diff <= 1e-9 * l1(&base.c),
            "scale ({so:e}, {sy:e}): diff {diff:e}"
        );
    }
}

#[test]
fn l1_trivial_cases() {
    let o = kernel_matrix(&uniform_times(20, 2.0), k2_closed);
    let sol = least_l1_coefficients(o.as_ref(), 0.1, &[0.0; 20]).unwrap();
    assert_eq!(sol.c, vec![0.0; 20]);
    assert_eq!(sol.solver_status, "ZeroOutput");
    let z = Mat::<f64>::zeros(4, 4);
    let sol = least_l1_coefficients(z.as_ref(), 0.1, &[1.0, 2.0, 3.0, 4.0]).unwrap();
    assert_eq!((sol.rank, sol.c.clone()), (0, vec![0.0; 4]));
    // A well-conditioned O has a unique solution: c = c*.
    let mut e = Mat::<f64>::identity(5, 5);
    e[(0, 1)] = 0.2;
    e[(1, 0)] = 0.2;
    let y = [1.0, -2.0, 0.5, 0.0, 3.0];
    let sol = least_l1_coefficients(e.as_ref(), 0.5, &y).unwrap();
    assert_eq!((sol.rank, sol.solver_status.as_str()), (5, "FullRank"));
    let cs = c_l2(e.as_ref(), 0.5, &y);
    for (a, b) in sol.c.iter().zip(&cs) {
        assert!((a - b).abs() <= 1e-14);
    }
}

#[test]
fn paper_threshold_keeps_at_least_as_many_directions() {
    let times = uniform_times(100, 10.0);
    let o = kernel_matrix(&times, k2_closed);
    let y = outputs(&times, 2);
    let def = least_l1_coefficients(o.as_ref(), 1e-2, &y).unwrap();
    let paper = least_l1_coefficients_with_rtol(o.as_ref(), 1e-2, &y, f64::EPSILON).unwrap();
    assert!(paper.rank >= def.rank, "{} < {}", paper.rank, def.rank);
    assert!(paper.constraint_residual <= 1e-9);
    assert!(matches!(
        least_l1_coefficients_with_rtol(o.as_ref(), 1e-2, &y, f64::NAN),
        Err(Error::Input(_))
    ));
}

#[test]
fn l1_rejects_bad_input() {
    let o = kernel_matrix(&uniform_times(6, 3.0), k2_closed);
    let y = vec![1.0; 6];
    let input = |r: Result<L1Solution, Error>, what: &str| match r {
        Err(Error::Input(msg)) => assert!(msg.contains(what), "message {msg:?} lacks {what:?}"),
        other => panic!("expected Error::Input about {what}, got {other:?}"),
    };
    let rect = Mat::<f64>::zeros(6, 5);
    input(least_l1_coefficients(rect.as_ref(), 0.1, &y), "square");
    let empty = Mat::<f64>::zeros(0, 0);
    input(least_l1_coefficients(empty.as_ref(), 0.1, &[]), "empty");
    input(least_l1_coefficients(o.as_ref(), 0.1, &y[..5]), "length");
    for tau in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        input(least_l1_coefficients(o.as_ref(), tau, &y), "tau");
    }
    let mut bad = o.clone();
    bad[(2, 3)] = f64::NAN;
    input(least_l1_coefficients(bad.as_ref(), 0.1, &y), "non-finite");
    let mut yb = y.clone();
    yb[4] = f64::INFINITY;
    input(least_l1_coefficients(o.as_ref(), 0.1, &yb), "non-finite");
    let mut asym = o.clone();
    asym[(0, 5)] += 1e-3;
    input(least_l1_coefficients(asym.as_ref(), 0.1, &y), "symmetric");
    // Not PSD enough: O + tau I is indefinite.
    let neg = Mat::<f64>::from_fn(3, 3, |i, j| if i == j { -2.0 } else { 0.0 });
    assert!(matches!(
        least_l1_coefficients(neg.as_ref(), 1.0, &[1.0; 3]),
        Err(Error::NotPositiveDefinite { .. })
    ));
}

#[test]
fn l1_too_large_is_rejected_before_allocating() {
    // A zero-stride view: an (L1_MAX_SAMPLES + 1)^2 "matrix" backed by one f64,
    // so the test proves the size check comes before any n x n work.
    let one = 1.0;
    let n = L1_MAX_SAMPLES + 1;
    let o = MatRef::from_repeated_ref(&one, n, n);
    let y = vec![0.0; n];
    match least_l1_coefficients(o, 0.1, &y) {
        Err(Error::TooLarge(msg)) => assert!(msg.contains("L1_MAX_SAMPLES"), "{msg}"),
        other => panic!("expected TooLarge, got {other:?}"),
    }
    // Wrong y length on a huge O is still reported as too large, not read.
    assert!(matches!(
        least_l1_coefficients(o, 0.1, &[]),
        Err(Error::TooLarge(_))
    ));
}
