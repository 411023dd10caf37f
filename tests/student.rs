//! Student-t white noise (issue 23, docs/method.md section 14): the weighted Sigma on the dense and
//! structured paths against each other (value and gradient), unit weights against the unweighted
//! code, the special functions against reference values, the t cost's Gaussian limit, and the
//! search on records with glitches and without.

use ctkrs::input::Excitation;
use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::likelihood::{terms_with, Method, Noise, Ou, Terms, Want};
use ctkrs::search::{fit, NoiseModel, Options};
use ctkrs::record::Record;
use ctkrs::scalar::{Dual, Real};
use ctkrs::noise::student;

type D4 = Dual<4>;

fn lcg(s: &mut u64) -> f64 {
    *s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
}

fn gauss(s: &mut u64) -> f64 {
    let (u, v) = (lcg(s).max(1e-300), lcg(s));
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

/// y = 2 (1 - exp(-t / 1.5)) at n random times on (0, 12], white noise 0.02, and `glitches`
/// samples (every n / (glitches + 1)-th) moved by -1.5 (75 noise std).
fn record(seed: u64, n: usize, glitches: usize) -> (Record, Vec<f64>) {
    let mut s = seed;
    let mut t: Vec<f64> = (0..n).map(|_| 12.0 * lcg(&mut s)).collect();
    t.sort_by(f64::total_cmp);
    let mut y: Vec<f64> = t.iter().map(|&x| 2.0 * (1.0 - (-x / 1.5f64).exp()) + 0.02 * gauss(&mut s)).collect();
    let mut at = Vec::new();
    for g in 1..=glitches {
        let i = g * n / (glitches + 1);
        y[i] -= 1.5;
        at.push(t[i]);
    }
    (Record::new(&t, &y, Excitation::step(0.0, 1.0).unwrap()).unwrap(), at)
}

fn weighted(rec: &Record, seed: u64) -> Record {
    let mut s = seed;
    let w = (0..rec.len()).map(|_| 0.01 + 2.0 * lcg(&mut s)).collect();
    rec.clone().with_weights(Some(w)).unwrap()
}

/// Terms at x = (beta, r, r_ou, ell) with tangents in all four.
fn terms4(method: Method, rec: &Record, x: [f64; 4], ou: bool) -> Terms<D4> {
    let v = |i: usize| D4::var(x[i], i, x[i]);
    let k = AnyKernel::from(StableSpline::new(2, v(0)).unwrap());
    let ou = ou.then(|| Ou { var: Noise::Relative(v(2)), ell: v(3) });
    terms_with(method, &k, rec, Noise::Relative(v(1)), ou, Want { alpha: true, loo: true }).unwrap()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

#[test]
fn weighted_structured_equals_dense_in_value_gradient_and_residuals() {
    let (rec, _) = record(3, 300, 0);
    let rec = weighted(&rec, 9);
    for ou in [false, true] {
        let x = [0.7, 3e-3, 0.05, 0.8];
        let (d, s) = (terms4(Method::Dense, &rec, x, ou), terms4(Method::Structured, &rec, x, ou));
        assert!(close(d.quad.val(), s.quad.val(), 1e-9) && close(d.logdet.val(), s.logdet.val(), 1e-9));
        for i in 0..4 {
            assert!(close(d.quad.tan(i), s.quad.tan(i), 1e-8), "dQ/dx{i}: {} vs {}", d.quad.tan(i), s.quad.tan(i));
            assert!(close(d.logdet.tan(i), s.logdet.tan(i), 1e-8), "dlogdet/dx{i}");
        }
        for (a, b) in d.inv_diag.as_ref().unwrap().iter().zip(s.inv_diag.as_ref().unwrap()) {
            assert!(close(*a, *b, 1e-8));
        }
        for (a, b) in d.loo.as_ref().unwrap().iter().zip(s.loo.as_ref().unwrap()) {
            assert!(close(*a, *b, 1e-8));
        }
    }
}

#[test]
fn weights_enter_as_tau_over_w() {
    // Sigma1 = O1 + rho W^-1: with every weight 1/4 the record's terms are those of rho' = 4 rho.
    let (rec, _) = record(5, 200, 0);
    let quarter = rec.clone().with_weights(Some(vec![0.25; rec.len()])).unwrap();
    let k = AnyKernel::from(StableSpline::new(2, 0.6).unwrap());
    for m in [Method::Dense, Method::Structured] {
        let a = terms_with(m, &k, &quarter, Noise::Rho(1e-3), None, Want::default()).unwrap();
        let b = terms_with(m, &k, &rec, Noise::Rho(4e-3), None, Want::default()).unwrap();
        assert!(close(a.quad, b.quad, 1e-12) && close(a.logdet, b.logdet, 1e-12));
        // unit weights are the unweighted record, bit for bit
        let ones = rec.clone().with_weights(Some(vec![1.0; rec.len()])).unwrap();
        let (c, d) = (
            terms_with(m, &k, &ones, Noise::Rho(1e-3), None, Want::default()).unwrap(),
            terms_with(m, &k, &rec, Noise::Rho(1e-3), None, Want::default()).unwrap(),
        );
        assert_eq!((c.quad.to_bits(), c.logdet.to_bits()), (d.quad.to_bits(), d.logdet.to_bits()));
    }
}

#[test]
fn bad_weights_are_input_errors() {
    let (rec, _) = record(1, 50, 0);
    for w in [vec![1.0; 49], vec![0.0; 50], vec![f64::NAN; 50]] {
        assert!(matches!(rec.clone().with_weights(Some(w)), Err(ctkrs::Error::Input(_))));
    }
}

#[test]
fn ln_gamma_matches_reference_values() {
    // math.lgamma (CPython, correctly rounded to ~1 ulp)
    let refs = [
        (0.1, 2.2527126517342055),
        (0.5, 0.5723649429247004),
        (1.5, -0.12078223763524543),
        (2.5, 0.2846828704729196),
        (5.0, 3.178053830347945),
        (10.5, 13.940625219403763),
        (100.0, 359.1342053695754),
    ];
    for (x, v) in refs {
        assert!((student::ln_gamma(x) - v).abs() <= 2e-14 * v.abs().max(1.0), "lnGamma({x})");
    }
    assert!(student::ln_gamma(1.0).abs() < 1e-15);
}

#[test]
fn t_density_integrates_to_one_and_screen_matches_the_normal_quantile() {
    // int t_nu(z) dz over z in [-400, 400] by the trapezoid rule: 1 less the tails (< 2e-6 at nu = 2.5)
    for nu in student::NU_GRID {
        let h = 1e-3;
        let s: f64 = (-400_000..=400_000).map(|k| {
            let z = k as f64 * h;
            student::log_density(z * z, nu).exp() * h
        }).sum();
        assert!((s - 1.0).abs() < 2e-5, "nu = {nu}: {s}");
    }
    // P(|z| > c) = 0.01 / n: n = 1000 gives c = 4.417173 (scipy.stats.norm.isf(5e-6)), 10^6 gives 5.730729
    assert!((student::screen_threshold(1000).sqrt() - 4.417173).abs() < 1e-4);
    assert!((student::screen_threshold(1_000_000).sqrt() - 5.730729).abs() < 1e-4);
}

#[test]
fn t_cost_tends_to_the_gaussian_at_unit_weights() {
    let mut s = 4;
    let u: Vec<f64> = (0..500).map(|_| gauss(&mut s).powi(2)).collect();
    let w = vec![1.0; u.len()];
    // the gap is O(n / nu): sum (u_i - u_i^2 / 2) / nu + n / (2 nu), plus sum (u_i^3 / 3 - u_i^2 / 2) / nu^2
    // (the expansions of (nu + 1) ln(1 + u / nu) and of C(nu) = -ln(2 pi) / 2 - 1 / (4 nu) + O(nu^-3))
    for nu in [1e3, 1e4, 1e5] {
        let gap = student::cost(-123.0, &u, &w, nu) + 123.0;
        let series: f64 = u.iter().map(|x| (x - x * x / 2.0) / nu + (x * x * x / 3.0 - x * x / 2.0) / (nu * nu)).sum::<f64>()
            + u.len() as f64 / (2.0 * nu);
        assert!((gap - series).abs() < 0.01 * series.abs() + 1e-9, "nu = {nu}: {gap} vs {series}");
    }
    // and a finite nu costs more on normal residuals than on heavy-tailed ones
    assert!(student::cost(0.0, &u, &w, 4.0) > 0.0);
}

#[test]
fn auto_down_weights_the_glitches_and_only_them() {
    for (seed, n, glitches) in [(11, 600, 1), (12, 3000, 3), (13, 20_000, 5)] {
        let (rec, at) = record(seed, n, glitches);
        let mut opts = Options::new(vec![1, 2], if n > 2000 { Method::Structured } else { Method::Dense });
        opts.noise = NoiseModel::Auto;
        let f = fit(&rec, &opts).unwrap();
        assert!(f.noise.heavy_tailed(), "n = {n}: {:?}", f.noise);
        assert_eq!(outliers(&rec, &f), at, "n = {n}");
        let white = {
            let mut o = opts.clone();
            o.noise = NoiseModel::White;
            fit(&rec, &o).unwrap()
        };
        // the glitches make the white fit's noise variance ~ glitches * 1.5^2 / n larger
        assert!(f.tau < 0.5 * white.tau, "tau {} vs white {}", f.tau, white.tau);
    }
}

#[test]
fn auto_keeps_gaussian_noise_on_clean_records() {
    for seed in 20..26 {
        let (rec, _) = record(seed, 800, 0);
        let mut opts = Options::new(vec![1, 2], Method::Dense);
        opts.noise = NoiseModel::Auto;
        let f = fit(&rec, &opts).unwrap();
        assert!(!f.noise.heavy_tailed() && f.weights.is_none(), "seed {seed}: {:?}", f.noise);
    }
}

/// The times of the samples a Student-t fit down-weighted as outliers.
fn outliers(rec: &Record, f: &ctkrs::search::Fit) -> Vec<f64> {
    rec.t.iter().zip(f.weights.as_ref().unwrap()).filter(|(_, &w)| w < student::OUTLIER_WEIGHT).map(|(&t, _)| t).collect()
}

/// A long record's two-stage Student-t fit on `method` (record(seed, 6 x 10^4 samples, `glitches`))
/// against the reweighting on every sample: the same order, nu and outliers (the glitches), each
/// order's t cost to the passes' stopping rule (the weighted cost moves by less than 1e-6 of
/// max(|l_p|, n)) and beta within `beta_tol`, tau within 1e-4.
fn two_stages_reach_the_one_stage_fixed_point(method: Method, seed: u64, glitches: usize, beta_tol: f64) {
    use ctkrs::search::COARSE_SAMPLES;
    let (rec, at) = record(seed, 3 * COARSE_SAMPLES, glitches);
    let mut opts = Options::new(vec![1, 2], method);
    opts.noise = NoiseModel::Student;
    let two = fit(&rec, &opts).unwrap();
    let mut one_stage = opts.clone();
    one_stage.subsample = Some(usize::MAX);
    let one = fit(&rec, &one_stage).unwrap();
    assert_eq!((two.q, two.nu), (one.q, one.nu));
    assert_eq!(outliers(&rec, &two), at);
    assert_eq!(outliers(&rec, &one), at);
    for (a, b) in two.per_order.iter().zip(&one.per_order) {
        assert_eq!(a.q, b.q);
        let tol = 1e-6 * (rec.len() as f64).max(b.cost.abs());
        assert!((a.cost - b.cost).abs() < tol, "q = {}: t cost {} (two stages) against {} (one)", a.q, a.cost, b.cost);
        assert!(close(a.beta, b.beta, beta_tol), "q = {}: beta {} against {}", a.q, a.beta, b.beta);
    }
    assert!(close(two.tau, one.tau, 1e-4), "tau {} against {}", two.tau, one.tau);
}

/// A long record's Student-t fit (every candidate and nu on a subsample with the flagged samples,
/// then passes on the full record from the subsample's weights and optimum, each pass's Newton
/// step from the last one's Hessian) reaches the fixed point of the reweighting on every sample
/// (measured: 0.0014 nats, beta 3e-5). nu was chosen on the subsample before: 8 against 16 here.
#[test]
fn a_long_records_student_fit_reaches_the_one_stage_fixed_point() {
    two_stages_reach_the_one_stage_fixed_point(Method::Structured, 31, 6, 1e-4);
}

/// The lag grid's Student-t fit (weighted statistics, docs/method.md 14.7) on a step record that
/// the structured path also takes: the same order, nu and outliers (exactly the glitches), and
/// beta, tau and the t cost to the grid's interpolation error (measured: beta 3e-4, tau 8e-5,
/// cost 0.3 nats on 3000 samples).
#[test]
fn the_lag_grids_student_fit_matches_the_structured_one() {
    let (rec, at) = record(14, 3000, 3);
    let mut opts = Options::new(vec![1, 2], Method::Structured);
    opts.noise = NoiseModel::Student;
    let sf = fit(&rec, &opts).unwrap();
    opts.method = Method::Grid;
    let gf = fit(&rec, &opts).unwrap();
    assert_eq!(outliers(&rec, &gf), at);
    assert_eq!(outliers(&rec, &sf), at);
    assert_eq!((gf.q, gf.nu), (sf.q, sf.nu));
    assert!(close(gf.beta, sf.beta, 1e-3), "beta {} (grid) against {}", gf.beta, sf.beta);
    assert!(close(gf.tau, sf.tau, 1e-3), "tau {} (grid) against {}", gf.tau, sf.tau);
    assert!((gf.neg_log_likelihood - sf.neg_log_likelihood).abs() < 1.0, "{} against {}", gf.neg_log_likelihood, sf.neg_log_likelihood);
}

/// On the lag grid, too, a long record's two-stage Student-t fit reaches the fixed point of the
/// reweighting on every sample (measured: beta 3.2e-4 apart at t costs 1.3e-3 nats apart: the
/// cost is that flat in beta there).
#[test]
fn a_long_records_student_fit_on_the_lag_grid_reaches_the_one_stage_fixed_point() {
    two_stages_reach_the_one_stage_fixed_point(Method::Grid, 32, 6, 1e-3);
}

/// With many glitches (300 in 6 x 10^4 samples, 100 of them in the subsample's evenly spaced part)
/// the two stages reach the same fixed point. (Leaving the other flagged samples out of the
/// subsample, which then has them at the record's rate, stopped the two stages 0.72 nats short.)
#[test]
fn a_long_record_with_many_glitches_reaches_the_one_stage_fixed_point() {
    two_stages_reach_the_one_stage_fixed_point(Method::Grid, 33, 300, 1e-3);
}
