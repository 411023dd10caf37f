//! The full-record refinement of long records (issue 16): projected Newton from the subsample's
//! optimum. Its end point must be a stationary point of the full-record likelihood (by the exact
//! dual gradient, independently evaluated here), at few full-record evaluations, with bounds
//! honoured, and bit-identical across runs and thread counts.

mod common;

use common::white_reference::lcg;
use ctkrs::input::Excitation;
use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::likelihood::{profiled, terms_with, Method, Noise, Ou, Want};
use ctkrs::optimize::{fit, Fit, NoiseModel, OrderFit, Options, COARSE_SAMPLES, NEWTON_DECREMENT, REFINE_REL_GRAD_STALL};
use ctkrs::record::Record;
use ctkrs::scalar::Dual;

/// Above COARSE_SAMPLES, so the search refines on the full record.
const N: usize = 30_000;

/// The long-tail record of benches/bench_identify.py: a unit step at t = 1 into
/// 3 / ((2s + 1)(s + 1)(0.5s + 1)), settled (2 %) within 4.4 % of the span [0, 220], N random
/// times, uniform noise of standard deviation ~1 % of the peak.
fn tail_record(seed: u64) -> Record {
    let mut s = seed;
    let tc = [2.0f64, 1.0, 0.5];
    let t: Vec<f64> = (0..N).map(|_| 220.0 * lcg(&mut s)).collect();
    let y: Vec<f64> = t
        .iter()
        .map(|&ti| {
            let a = (ti - 1.0).max(0.0);
            let mut y = 1.0;
            for (i, &c) in tc.iter().enumerate() {
                let den: f64 = tc.iter().enumerate().filter(|&(j, _)| j != i).map(|(_, &d)| c - d).product();
                y -= c * c / den * (-a / c).exp();
            }
            3.0 * y + 0.1 * (lcg(&mut s) - 0.5)
        })
        .collect();
    Record::new(&t, &y, Excitation::step(1.0, 1.0).unwrap()).unwrap()
}

/// Profiled cost and its exact gradient in the log-parameters at (beta, r[, r_ou, ell]) = x.
fn cost_and_gradient_at(rec: &Record, q: usize, x: &[f64]) -> (f64, Vec<f64>) {
    if let [beta, r, r_ou, ell] = *x {
        let x = [beta, r, r_ou, ell];
        let v = |i: usize| Dual::<4>::var(x[i], i, x[i]);
        let k = AnyKernel::from(StableSpline::new(q, v(0)).unwrap());
        let ou = Ou { var: Noise::Relative(v(2)), ell: v(3) };
        let l = profiled(rec.len(), &terms_with(Method::Structured, &k, rec, Noise::Relative(v(1)), Some(ou), Want::default()).unwrap());
        (l.v, l.d.to_vec())
    } else {
        let k = AnyKernel::from(StableSpline::new(q, Dual::<2>::var(x[0], 0, x[0])).unwrap());
        let r = Noise::Relative(Dual::<2>::var(x[1], 1, x[1]));
        let l = profiled(rec.len(), &terms_with(Method::Structured, &k, rec, r, None, Want::default()).unwrap());
        (l.v, l.d.to_vec())
    }
}

fn parameters(o: &OrderFit) -> Vec<f64> {
    if o.noise == NoiseModel::Ou { vec![o.beta, o.r, o.r_ou, o.ell] } else { vec![o.beta, o.r] }
}

fn cost_and_gradient(rec: &Record, o: &OrderFit) -> (f64, Vec<f64>) {
    cost_and_gradient_at(rec, o.q, &parameters(o))
}

/// Stationarity at the end point, as the refinement judges it (optimize::newton): the projected
/// gradient relative to max(|l_p|, n), and the Newton decrement g' H^-1 g over the free components,
/// H by central differences (step 1e-4 in the log-parameters) of the exact gradient. Components
/// pinned at a bound by an outward gradient drop out.
fn stationarity(rec: &Record, o: &OrderFit) -> (f64, f64) {
    let x = parameters(o);
    let (f, g) = cost_and_gradient_at(rec, o.q, &x);
    assert!((f - o.cost).abs() <= 1e-12 * f.abs(), "q = {}: cost {} vs {f}", o.q, o.cost);
    let b = o.at_bound;
    let pinned = [
        (b.beta_lower, b.beta_upper),
        (b.r_lower, b.r_upper),
        (b.r_ou_lower, b.r_ou_upper),
        (b.ell_lower, b.ell_upper),
    ];
    let free: Vec<usize> = (0..x.len()).filter(|&i| !((pinned[i].0 && g[i] > 0.0) || (pinned[i].1 && g[i] < 0.0))).collect();
    let rel = free.iter().fold(0.0f64, |m, &i| m.max(g[i].abs())) / f.abs().max(rec.len() as f64);
    let h = 1e-4;
    let shifted = |i: usize, s: f64| {
        let mut y = x.clone();
        y[i] *= (s * h).exp();
        cost_and_gradient_at(rec, o.q, &y).1
    };
    let m = free.len();
    let mut hess = nalgebra::DMatrix::<f64>::zeros(m, m);
    for (a, &i) in free.iter().enumerate() {
        let (up, down) = (shifted(i, 1.0), shifted(i, -1.0));
        for (c, &j) in free.iter().enumerate() {
            hess[(c, a)] = (up[j] - down[j]) / (2.0 * h);
        }
    }
    let hess = (&hess + hess.transpose()) * 0.5;
    let gf = nalgebra::DVector::from_iterator(m, free.iter().map(|&i| g[i]));
    let dec = hess.cholesky().map_or(f64::INFINITY, |c| gf.dot(&c.solve(&gf)));
    (rel, dec)
}

/// Converged: the relative gradient at REFINE_REL_GRAD_STALL, or the optimum located to within
/// sqrt(NEWTON_DECREMENT / 2) = 0.022 standard errors (twice the decrement: H here is the exact
/// Hessian, the refinement's its BFGS update).
fn assert_stationary(rec: &Record, o: &OrderFit) {
    let (rel, dec) = stationarity(rec, o);
    assert!(o.converged && (rel <= REFINE_REL_GRAD_STALL || dec <= 2.0 * NEWTON_DECREMENT), "q = {}: relative gradient {rel:e}, Newton decrement {dec:e}", o.q);
}

fn white_fit(rec: &Record) -> Fit {
    fit(rec, &Options::new(vec![1, 2, 3], Method::Structured)).unwrap()
}

#[test]
fn refinement_ends_at_a_stationary_point_in_few_evaluations() {
    const { assert!(N > COARSE_SAMPLES) };
    let rec = tail_record(16);
    let f = white_fit(&rec);
    for o in &f.per_order {
        assert_stationary(&rec, o);
        // The old BFGS refinement took 17-73 full-record evaluations per order (issue 16).
        assert!(o.evaluations <= 15, "q = {}: {} full-record evaluations", o.q, o.evaluations);
    }
    let best = f.per_order.iter().min_by(|a, b| a.cost.total_cmp(&b.cost)).unwrap();
    assert_eq!(f.q, best.q);
}

#[test]
fn ou_refinement_ends_at_a_stationary_point() {
    let rec = tail_record(17);
    let mut opts = Options::new(vec![2], Method::Structured);
    opts.noise = NoiseModel::Ou;
    let f = fit(&rec, &opts).unwrap();
    let o = f.best();
    assert_eq!(o.noise, NoiseModel::Ou);
    assert_stationary(&rec, o);
}

/// A box that excludes the optimum: the refinement ends on the bound, stationary on the face.
#[test]
fn refinement_honours_the_bounds() {
    let rec = tail_record(18);
    let mut opts = Options::new(vec![2], Method::Structured);
    let free = fit(&rec, &opts).unwrap();
    let hi = free.beta / 3.0;
    opts.beta_bounds = Some((hi / 100.0, hi));
    let f = fit(&rec, &opts).unwrap();
    let o = f.best();
    assert!((o.beta / hi - 1.0).abs() <= 1e-14, "beta {} vs the bound {hi}", o.beta);
    assert!(o.at_bound.beta_upper && !o.at_bound.beta_lower);
    let (_, g) = cost_and_gradient(&rec, o);
    assert!(g[0] < 0.0, "the cost falls outward, beyond the bound: {g:?}");
    assert_stationary(&rec, o);
    assert!(o.cost > free.best().cost);
}

#[test]
fn refinement_is_bit_identical_across_runs_and_thread_counts() {
    let rec = tail_record(19);
    let bits = |f: &Fit| {
        let mut v: Vec<u64> = f.per_order.iter().flat_map(|o| [o.beta, o.r, o.cost]).map(f64::to_bits).collect();
        v.extend(f.c.iter().map(|c| c.to_bits()));
        v
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| bits(&white_fit(&rec)))
    };
    let one = run(1);
    assert_eq!(one, run(3));
    assert_eq!(one, run(1));
}
