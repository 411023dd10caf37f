//! The full-record refinement of long records (issue 16): projected Newton from the subsample's
//! optimum. Its end point must be a stationary point of the full-record likelihood (by the exact
//! dual gradient, independently evaluated here), at few full-record evaluations, with bounds
//! honoured, and bit-identical across runs and thread counts.

mod common;

use common::white_reference::lcg;
use ctkrs::input::Excitation;
use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::likelihood::{profiled, terms_with, Method, Noise, Ou, Want};
use ctkrs::search::{fit, Fit, NoiseModel, OrderFit, Options, COARSE_SAMPLES};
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

/// Profiled cost and its exact gradient in the log-parameters at one order's optimum.
fn cost_and_gradient(rec: &Record, o: &OrderFit) -> (f64, Vec<f64>) {
    if o.noise == NoiseModel::Ou {
        let x = [o.beta, o.r, o.r_ou, o.ell];
        let v = |i: usize| Dual::<4>::var(x[i], i, x[i]);
        let k = AnyKernel::from(StableSpline::new(o.q, v(0)).unwrap());
        let ou = Ou { var: Noise::Relative(v(2)), ell: v(3) };
        let l = profiled(rec.len(), &terms_with(Method::Structured, &k, rec, Noise::Relative(v(1)), Some(ou), Want::default()).unwrap());
        (l.v, l.d.to_vec())
    } else {
        let k = AnyKernel::from(StableSpline::new(o.q, Dual::<2>::var(o.beta, 0, o.beta)).unwrap());
        let r = Noise::Relative(Dual::<2>::var(o.r, 1, o.r));
        let l = profiled(rec.len(), &terms_with(Method::Structured, &k, rec, r, None, Want::default()).unwrap());
        (l.v, l.d.to_vec())
    }
}

/// max |projected gradient| / max(|l_p|, n): components pinned at a bound by an outward
/// gradient drop out.
fn relative_gradient(rec: &Record, o: &OrderFit) -> f64 {
    let (f, g) = cost_and_gradient(rec, o);
    assert!((f - o.cost).abs() <= 1e-12 * f.abs(), "q = {}: cost {} vs {f}", o.q, o.cost);
    let b = o.at_bound;
    let pinned = [
        (b.beta_lower, b.beta_upper),
        (b.r_lower, b.r_upper),
        (b.r_ou_lower, b.r_ou_upper),
        (b.ell_lower, b.ell_upper),
    ];
    let pg = g.iter().zip(pinned).map(|(&g, (lo, hi))| if (lo && g > 0.0) || (hi && g < 0.0) { 0.0 } else { g });
    pg.fold(0.0f64, |m, v| m.max(v.abs())) / f.abs().max(rec.len() as f64)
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
        let rel = relative_gradient(&rec, o);
        assert!(o.converged && rel <= 1e-6, "q = {}: relative gradient {rel:e}", o.q);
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
    let rel = relative_gradient(&rec, o);
    assert!(o.converged && rel <= 1e-6, "relative gradient {rel:e}");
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
    let rel = relative_gradient(&rec, o);
    assert!(o.converged && rel <= 1e-6, "relative gradient on the face {rel:e}");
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
