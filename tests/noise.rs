//! The coloured-noise term (issue 13): Sigma = lam (O1 + rho I + rho_ou exp(-|t_i - t_j| / ell)).
//! Structured sweep against the dense reference (value, gradient, alpha, leave-one-out
//! residuals), leave-one-out residuals against explicit leave-one-out GP predictions,
//! gradients against finite differences, and the white-noise path against the pre-change code.

mod common;

use common::white_reference::{reference_record, white_reference_lines};
use ctkrs::input::Kind;
use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::likelihood::{kernel_scale, loo_residuals, profiled, terms, terms_with, Method, Noise, Ou, Terms, Want};
use ctkrs::kernels::okernel::output_kernel;
use ctkrs::record::Record;
use ctkrs::scalar::{Dual, Real};
use ctkrs::search::{fit, NoiseModel, Options};
use ctkrs::Error;
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};

type D4 = Dual<4>;

/// Terms at x = (beta, r, r_ou, ell) with tangents in (ln beta, ln r, ln r_ou, ln ell).
fn terms4(method: Method, q: usize, rec: &Record, x: [f64; 4], want: Want) -> Terms<D4> {
    let v = |i: usize| D4::var(x[i], i, x[i]);
    let k = AnyKernel::from(StableSpline::new(q, v(0)).unwrap());
    let ou = Ou { var: Noise::Relative(v(2)), ell: v(3) };
    terms_with(method, &k, rec, Noise::Relative(v(1)), Some(ou), want).unwrap()
}

/// Profiled cost at x (values only).
fn cost(method: Method, q: usize, rec: &Record, x: [f64; 4]) -> f64 {
    let k = AnyKernel::from(StableSpline::new(q, x[0]).unwrap());
    let ou = Ou { var: Noise::Relative(x[2]), ell: x[3] };
    profiled(rec.len(), &terms_with(method, &k, rec, Noise::Relative(x[1]), Some(ou), Want::default()).unwrap())
}

/// A bound on cond(Sigma) at lam = 1: trace over rho, the least eigenvalue the positive
/// semidefinite kernel and OU parts can leave.
fn cond_bound(q: usize, rec: &Record, x: [f64; 4]) -> f64 {
    let k = AnyKernel::from(StableSpline::new(q, x[0]).unwrap());
    let scale = kernel_scale(&k, rec);
    let o = output_kernel(&k, &rec.input, &rec.t);
    let trace: f64 = (0..rec.len()).map(|i| o[(i, i)]).sum();
    (trace + rec.len() as f64 * (x[1] + x[2]) * scale) / (x[1] * scale)
}

fn close(a: f64, b: f64, tol: f64, size: f64) -> bool {
    (a - b).abs() <= tol * size.max(a.abs()).max(b.abs())
}

fn assert_vec_close(what: &str, a: &[f64], b: &[f64], tol: f64) {
    let size = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for i in 0..a.len() {
        assert!(close(a[i], b[i], tol, size), "{what}[{i}]: {} vs {} (size {size:e}, tol {tol:e})", a[i], b[i]);
    }
}

const CASES: [[f64; 4]; 4] = [
    // (beta, r, r_ou, ell): short, medium and long correlation times against the ~0.07 spacing
    [0.4, 1e-2, 0.3, 0.03],
    [1.5, 3e-3, 1.0, 0.3],
    [0.8, 1e-2, 0.1, 2.0],
    [3.0, 5e-2, 2.0, 20.0],
];

#[test]
fn structured_matches_dense_with_ou() {
    for kind in [Kind::Step, Kind::Impulse] {
        let rec = reference_record(kind, 120, 5);
        for q in 1..=3 {
            for x in CASES {
                let want = Want { alpha: true, loo: true };
                let d = terms4(Method::Dense, q, &rec, x, want);
                let s = terms4(Method::Structured, q, &rec, x, want);
                let tol = (1e-13 * cond_bound(q, &rec, x)).max(1e-8);
                let what = format!("{kind:?} q={q} x={x:?}");
                let (ld, ls) = (profiled(rec.len(), &d), profiled(rec.len(), &s));
                assert!(close(d.quad.v, s.quad.v, tol, 0.0), "{what}: Q {} vs {}", d.quad.v, s.quad.v);
                assert!(close(d.logdet.v, s.logdet.v, tol, 1.0), "{what}: log det {} vs {}", d.logdet.v, s.logdet.v);
                let gsize = ld.d.iter().fold(1.0f64, |m, g| m.max(g.abs()));
                for i in 0..4 {
                    assert!(close(ld.d[i], ls.d[i], tol, gsize), "{what}: gradient {i}: {} vs {}", ld.d[i], ls.d[i]);
                }
                assert_vec_close(&format!("{what} alpha"), d.alpha.as_ref().unwrap(), s.alpha.as_ref().unwrap(), tol);
                assert_vec_close(&format!("{what} loo"), d.loo.as_ref().unwrap(), s.loo.as_ref().unwrap(), tol);
            }
        }
    }
}

#[test]
fn white_loo_structured_matches_dense() {
    for kind in [Kind::Step, Kind::Impulse] {
        let rec = reference_record(kind, 150, 9);
        for q in 1..=3 {
            let k = AnyKernel::from(StableSpline::new(q, 0.7).unwrap());
            let d = loo_residuals(Method::Dense, &k, &rec, Noise::Relative(1e-2), None).unwrap();
            let s = loo_residuals(Method::Structured, &k, &rec, Noise::Relative(1e-2), None).unwrap();
            assert_vec_close(&format!("{kind:?} q={q}"), &d, &s, 1e-8);
        }
    }
}

/// e_i = y_i - Sigma_(i,-i) Sigma_(-i,-i)^-1 y_(-i): the residual of predicting sample i from the others.
#[test]
fn loo_matches_explicit_leave_one_out_prediction() {
    for kind in [Kind::Step, Kind::Impulse] {
        let rec = reference_record(kind, 30, 21);
        let n = rec.len();
        for (q, x) in [(1, CASES[0]), (2, CASES[1]), (3, CASES[2])] {
            let k = AnyKernel::from(StableSpline::new(q, x[0]).unwrap());
            let scale = kernel_scale(&k, &rec);
            let (rho, rho_ou) = (x[1] * scale, x[2] * scale);
            let o = output_kernel(&k, &rec.input, &rec.t);
            let sigma = Mat::from_fn(n, n, |i, j| {
                o[(i, j)] + if i == j { rho } else { 0.0 } + rho_ou * (-(rec.t[i] - rec.t[j]).abs() / x[3]).exp()
            });
            let ou = Ou { var: Noise::Rho(rho_ou), ell: x[3] };
            for method in [Method::Dense, Method::Structured] {
                let loo = loo_residuals(method, &k, &rec, Noise::Rho(rho), Some(ou)).unwrap();
                for i in 0..n {
                    let keep: Vec<usize> = (0..n).filter(|&j| j != i).collect();
                    let s_rest = Mat::from_fn(n - 1, n - 1, |a, b| sigma[(keep[a], keep[b])]);
                    let y_rest = Mat::from_fn(n - 1, 1, |a, _| rec.y[keep[a]]);
                    let sol = s_rest.llt(Side::Lower).unwrap().solve(&y_rest);
                    let pred: f64 = (0..n - 1).map(|a| sigma[(i, keep[a])] * sol[(a, 0)]).sum();
                    let e = rec.y[i] - pred;
                    assert!(close(loo[i], e, 1e-8, 1e-3), "{kind:?} {method:?} q={q} i={i}: {} vs {e}", loo[i]);
                }
            }
        }
    }
}

#[test]
fn gradient_matches_finite_differences() {
    let rec = reference_record(Kind::Step, 80, 3);
    for method in [Method::Dense, Method::Structured] {
        for q in 1..=3 {
            for x in CASES {
                let l = profiled(rec.len(), &terms4(method, q, &rec, x, Want::default()));
                assert!((l.v - cost(method, q, &rec, x)).abs() <= 1e-12 * l.v.abs());
                for i in 0..4 {
                    // central difference in ln x_i, step 1e-5: truncation ~1e-10 relative
                    let h = 1e-5;
                    let at = |s: f64| {
                        let mut y = x;
                        y[i] *= (s * h).exp();
                        cost(method, q, &rec, y)
                    };
                    let fd = (at(1.0) - at(-1.0)) / (2.0 * h);
                    assert!(
                        (fd - l.d[i]).abs() <= 1e-5 * (1.0 + l.d[i].abs()),
                        "{method:?} q={q} x={x:?} d{i}: dual {} vs fd {fd}",
                        l.d[i]
                    );
                }
            }
        }
    }
}

/// With rho_ou = 0 the OU state of the structured sweep carries exact zeros: the result is
/// the white-noise sweep's, bit for bit (values, tangents, alpha).
#[test]
fn zero_ou_variance_is_bit_identical_to_white() {
    for kind in [Kind::Step, Kind::Impulse] {
        let rec = reference_record(kind, 100, 13);
        for q in 1..=3 {
            let k = AnyKernel::from(StableSpline::new(q, Dual::<2>::var(0.9, 0, 0.9)).unwrap());
            let noise = Noise::Relative(Dual::<2>::var(1e-2, 1, 1e-2));
            let white = terms(Method::Structured, &k, &rec, noise, true).unwrap();
            let ou = Ou { var: Noise::Rho(Dual::<2>::cst(0.0)), ell: Dual::<2>::cst(0.5) };
            let with = terms_with(Method::Structured, &k, &rec, noise, Some(ou), Want { alpha: true, loo: false }).unwrap();
            assert_eq!(white.quad, with.quad, "{kind:?} q={q}");
            assert_eq!(white.logdet, with.logdet, "{kind:?} q={q}");
            assert_eq!(white.alpha, with.alpha, "{kind:?} q={q}");
        }
    }
}

/// The white-noise path (likelihood terms, gradients, alpha, and the fitted optimum) against
/// the bit patterns the pre-change code printed (tests/common/white_reference.rs says how).
#[test]
fn white_noise_path_is_bit_identical_to_pre_change_code() {
    let want: Vec<String> = include_str!("data/white_reference.txt").lines().map(String::from).collect();
    let got = white_reference_lines();
    assert_eq!(want.len(), got.len());
    for (w, g) in want.iter().zip(&got) {
        assert_eq!(w, g);
    }
}

#[test]
fn bad_ou_parameters_are_input_errors() {
    let rec = reference_record(Kind::Step, 20, 1);
    let k = AnyKernel::from(StableSpline::new(1, 1.0).unwrap());
    for (var, ell) in [(1e-2, 0.0), (1e-2, -1.0), (-1e-2, 1.0), (f64::NAN, 1.0), (1e-2, f64::INFINITY)] {
        for method in [Method::Dense, Method::Structured] {
            let ou = Ou { var: Noise::Rho(var), ell };
            match terms_with(method, &k, &rec, Noise::Relative(1e-2), Some(ou), Want::default()) {
                Err(Error::Input(msg)) => assert!(msg.contains("correlation time"), "{msg}"),
                other => panic!("{method:?} ({var}, {ell}): expected an input error, got {other:?}"),
            }
        }
    }
}

fn lcg(state: &mut u64) -> f64 {
    *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

fn gauss(s: &mut u64) -> f64 {
    let (u, v) = (lcg(s).max(1e-300), lcg(s));
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

/// y = 1 - exp(-t / 1.5) at n uniformly random times on (0, span], plus exact OU noise
/// (standard deviation `sd_ou`, correlation time `ell`) and white noise `sd_white`.
fn ou_record(seed: u64, n: usize, span: f64, ell: f64, sd_ou: f64, sd_white: f64) -> Record {
    let mut s = seed;
    let mut t: Vec<f64> = (0..n).map(|_| span * lcg(&mut s)).collect();
    t.sort_by(f64::total_cmp);
    let mut x = sd_ou * gauss(&mut s);
    let y: Vec<f64> = (0..n)
        .map(|i| {
            if i > 0 {
                let a = (-(t[i] - t[i - 1]) / ell).exp();
                x = a * x + sd_ou * (1.0 - a * a).sqrt() * gauss(&mut s);
            }
            1.0 - (-t[i] / 1.5f64).exp() + x + sd_white * gauss(&mut s)
        })
        .collect();
    Record::new(&t, &y, ctkrs::input::Excitation::step(0.0, 1.0).unwrap()).unwrap()
}

#[test]
fn noise_model_parses_and_rejects_unknown_names() {
    assert_eq!(NoiseModel::parse("white").unwrap(), NoiseModel::White);
    assert_eq!(NoiseModel::parse("ou").unwrap(), NoiseModel::Ou);
    assert_eq!(NoiseModel::parse("auto").unwrap(), NoiseModel::Auto);
    assert_eq!(NoiseModel::parse("student").unwrap(), NoiseModel::Student);
    assert_eq!(NoiseModel::parse("ou+student").unwrap(), NoiseModel::OuStudent);
    for m in [NoiseModel::White, NoiseModel::Ou, NoiseModel::Student, NoiseModel::OuStudent, NoiseModel::Auto] {
        assert_eq!(NoiseModel::parse(m.name()).unwrap(), m);
    }
    match NoiseModel::parse("pink") {
        Err(Error::Input(msg)) => assert!(msg.contains("\"white\", \"ou\", \"student\", \"ou+student\" or \"auto\""), "{msg}"),
        other => panic!("{other:?}"),
    }
}

/// Simulated OU noise: the fit recovers its variance and correlation time, and auto keeps it.
#[test]
fn fit_recovers_ou_noise_parameters() {
    let (ell, sd_ou, sd_white) = (0.3, 0.05, 0.01);
    let rec = ou_record(42, 3000, 30.0, ell, sd_ou, sd_white);
    let mut opts = Options::new(vec![1, 2], Method::Structured);
    opts.noise = NoiseModel::Auto;
    let f = fit(&rec, &opts).unwrap();
    assert_eq!(f.noise, NoiseModel::Ou, "cost white {} vs ou {}", f.cost_white, f.neg_log_likelihood);
    assert!(NoiseModel::bic_prefers_ou(rec.len(), f.cost_white, f.neg_log_likelihood));
    // ~100 correlation times in the record: ell and tau_ou to ~15 % (1 sigma)
    assert!((f.ell / ell - 1.0).abs() < 0.35, "ell {} vs {ell}", f.ell);
    assert!((f.tau_ou / (sd_ou * sd_ou) - 1.0).abs() < 0.35, "tau_ou {} vs {}", f.tau_ou, sd_ou * sd_ou);
    assert!((f.tau / (sd_white * sd_white) - 1.0).abs() < 0.5, "tau {} vs {}", f.tau, sd_white * sd_white);
    assert!((f.rho_ou - f.r_ou * kernel_scale(&AnyKernel::from(StableSpline::new(f.q, f.beta).unwrap()), &rec)).abs() <= 1e-12 * f.rho_ou);
    assert!((f.tau_ou - f.rho_ou * f.lam).abs() <= 1e-12 * f.tau_ou);
    // the Fit's residuals are the leave-one-out residuals at its hyperparameters
    let k = AnyKernel::from(StableSpline::new(f.q, f.beta).unwrap());
    let ou = Ou { var: Noise::Rho(f.rho_ou), ell: f.ell };
    assert_eq!(f.residuals(&rec).unwrap(), loo_residuals(f.method, &k, &rec, Noise::Rho(f.rho), Some(ou)).unwrap());
    // white noise: forcing the white model gives the white cost recorded in the OU fit
    let white = fit(&rec, &Options::new(vec![1, 2], Method::Structured)).unwrap();
    assert_eq!(white.noise, NoiseModel::White);
    assert_eq!(white.cost_white, white.best().cost);
    assert!((white.neg_log_likelihood - f.cost_white).abs() <= 1e-9 * f.cost_white.abs());
}

/// On white noise, auto keeps the white model in at least 95 % of 100 seeded records.
#[test]
fn auto_keeps_white_noise_on_white_records() {
    let mut kept = 0;
    for seed in 0..100u64 {
        let rec = ou_record(1000 + seed, 200, 10.0, 1.0, 0.0, 0.02);
        let mut opts = Options::new(vec![1, 2], Method::Structured);
        opts.noise = NoiseModel::Auto;
        let f = fit(&rec, &opts).unwrap();
        assert!(f.neg_log_likelihood <= f.cost_white + 1e-12 * f.cost_white.abs(), "seed {seed}: {} vs white {} ({:?})", f.neg_log_likelihood, f.cost_white, f.noise);
        kept += (f.noise == NoiseModel::White) as usize;
    }
    eprintln!("auto kept white noise in {kept} of 100 white records");
    assert!(kept >= 95, "auto kept white noise in {kept} of 100 white records");
}

/// The OU search gives the same optimum on the dense and the structured path.
#[test]
fn ou_fit_dense_matches_structured() {
    let rec = ou_record(7, 300, 10.0, 0.2, 0.05, 0.01);
    let fits: Vec<_> = [Method::Dense, Method::Structured]
        .map(|m| {
            let mut opts = Options::new(vec![1, 2], m);
            opts.noise = NoiseModel::Ou;
            fit(&rec, &opts).unwrap()
        })
        .into();
    let (d, s) = (&fits[0], &fits[1]);
    assert_eq!((d.q, d.noise, s.noise), (s.q, NoiseModel::Ou, NoiseModel::Ou));
    assert!((d.neg_log_likelihood - s.neg_log_likelihood).abs() <= 1e-6 * d.neg_log_likelihood.abs());
    for (name, a, b) in [("beta", d.beta, s.beta), ("tau", d.tau, s.tau), ("tau_ou", d.tau_ou, s.tau_ou), ("ell", d.ell, s.ell)] {
        assert!((a / b - 1.0).abs() < 1e-3, "{name}: dense {a} vs structured {b}");
    }
}

/// The OU term's Kalman filter (rust/noise/whiten.rs) is the Cholesky factor of I + kappa E: L^-1 x
/// and log det against faer's dense Cholesky at random irregular times, gaps from 1e-4 ell to 10 ell.
#[test]
fn the_ou_filter_is_the_cholesky_factor() {
    use ctkrs::noise::whiten::Whitening;
    let mut s = 0x9e3779b97f4a7c15u64;
    let mut next = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let n = 120;
    let (kappa, ell) = (7.5, 0.8);
    let mut t = vec![0.3];
    for _ in 1..n {
        let gap = ell * 10f64.powf(-4.0 + 5.0 * next());
        t.push(t.last().unwrap() + gap);
    }
    let x: Vec<f64> = (0..n).map(|_| next() - 0.5).collect();
    let sigma = faer::Mat::<f64>::from_fn(n, n, |i, j| kappa * (-(t[i] - t[j]).abs() / ell).exp() + if i == j { 1.0 } else { 0.0 });
    let llt = sigma.llt(faer::Side::Lower).expect("I + kappa E is positive definite");
    let l = llt.L();
    let mut z = faer::Mat::<f64>::from_fn(n, 1, |i, _| x[i]);
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(l, z.as_mut(), faer::Par::Seq);
    let w = Whitening::new(kappa, ell).unwrap();
    let got = w.whiten(&t, &x);
    let scale = got.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for i in 0..n {
        assert!((got[i] - z[(i, 0)]).abs() <= 1e-12 * scale, "sample {i}: {} vs {}", got[i], z[(i, 0)]);
    }
    let logdet: f64 = (0..n).map(|i| 2.0 * l[(i, i)].ln()).sum();
    let g = w.gains(&t);
    assert!((g.logdet - logdet).abs() <= 1e-12 * logdet.abs(), "{} vs {logdet}", g.logdet);
    assert!(Whitening::new(0.0, 1.0).is_err() && Whitening::new(1.0, f64::NAN).is_err());
}
