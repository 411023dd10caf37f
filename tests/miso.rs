//! The MISO search (rust/search/miso.rs): with one input it is the single-input grid fit; with two
//! inputs of known first- and second-order plants it recovers each channel's DC gain; refusals.

use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::input::{Excitation, Kind};
use ctkrs::likelihood::Method;
use ctkrs::search::miso::{self, MisoOptions};
use ctkrs::search::{fit, Options};
use ctkrs::record::Record;
use ctkrs::posterior::response::Model;

fn lcg(state: &mut u64) -> f64 {
    *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

fn normal(s: &mut u64) -> f64 {
    let (u1, u2) = (lcg(s).max(1e-300), lcg(s));
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Unit step responses in closed form: K (1 - e^(-a/T)) and K (1 - (T1 e^(-a/T1) - T2 e^(-a/T2)) / (T1 - T2)).
fn first_order(k: f64, tc: f64) -> impl Fn(f64) -> f64 {
    move |a| if a > 0.0 { k * (1.0 - (-a / tc).exp()) } else { 0.0 }
}

fn second_order(k: f64, t1: f64, t2: f64) -> impl Fn(f64) -> f64 {
    move |a| if a > 0.0 { k * (1.0 - (t1 * (-a / t1).exp() - t2 * (-a / t2).exp()) / (t1 - t2)) } else { 0.0 }
}

/// The output of a plant with unit step response `s` to the steps of `e` at times `t`.
fn response(s: &impl Fn(f64) -> f64, e: &Excitation, t: &[f64]) -> Vec<f64> {
    t.iter().map(|&ti| e.times.iter().zip(&e.weights).map(|(d, w)| w * s(ti - d)).sum()).collect()
}

/// A PRBS of levels 0/1 switching with probability 1/2 every `dt` on [t0, t1).
fn prbs(s: &mut u64, t0: f64, t1: f64, dt: f64) -> Excitation {
    let (mut times, mut du, mut level) = (vec![t0], vec![1.0], 1.0);
    let mut t = t0 + dt;
    while t < t1 {
        if lcg(s) < 0.5 {
            times.push(t);
            du.push(if level > 0.5 { -1.0 } else { 1.0 });
            level = 1.0 - level;
        }
        t += dt;
    }
    Excitation::new(Kind::Step, times, du).unwrap()
}

fn random_times(s: &mut u64, n: usize, span: f64) -> Vec<f64> {
    let mut t: Vec<f64> = (0..n).map(|_| span * lcg(s)).collect();
    t.sort_by(f64::total_cmp);
    t
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

#[test]
fn one_input_is_the_single_input_grid_fit() {
    let mut s = 5u64;
    let t = random_times(&mut s, 1500, 60.0);
    let e = prbs(&mut s, 0.5, 50.0, 1.0);
    let y: Vec<f64> = response(&second_order(2.0, 4.0, 1.0), &e, &t).iter().map(|v| v + 0.02 * normal(&mut s)).collect();
    let rec = Record::new(&t, &y, e.clone()).unwrap();
    let siso = fit(&rec, &Options::new(vec![1, 2], Method::Grid)).unwrap();
    let m = miso::fit(&t, &y, std::slice::from_ref(&e), &MisoOptions::new(vec![1, 2])).unwrap();
    let ch = &m.channels[0];
    let g = siso.grid.as_ref().unwrap();
    assert_eq!(m.q, siso.q);
    assert_eq!(ch.grid, g.grid);
    assert_eq!(m.t, rec.t);
    assert!(rel(m.neg_log_likelihood, siso.neg_log_likelihood) < 1e-10, "{} vs {}", m.neg_log_likelihood, siso.neg_log_likelihood);
    for (a, b, what) in [(ch.beta, siso.beta, "beta"), (m.r, siso.best().r, "r"), (ch.lam, siso.lam, "lam"), (m.tau, siso.tau, "tau")] {
        // the same cost to rounding; the optimum to the optimiser's stopping tolerance
        assert!(rel(a, b) < 1e-4, "{what}: {a} vs {b}");
    }
    let c = ch.c();
    let cmax = siso.c.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    assert!(c.iter().zip(&siso.c).all(|(a, b)| (a - b).abs() <= 1e-3 * cmax));
    let dc = |lam: f64, beta: f64, c: &[f64]| {
        let knots = &g.grid.knots()[1..];
        Model::new(AnyKernel::from(StableSpline::new(m.q, beta).unwrap()), lam, knots, &Excitation::step(0.0, 1.0).unwrap(), c).unwrap().dc_gain().unwrap()
    };
    let (dm, ds) = (dc(ch.lam, ch.beta, &c), dc(siso.lam, siso.beta, &siso.c));
    assert!(rel(dm, ds) < 1e-5, "DC gain {dm} vs {ds}");
    assert!(rel(dm, 2.0) < 0.02, "DC gain {dm} vs the true 2");
    // the predictions agree
    let pm = m.predict(std::slice::from_ref(&e), &t).unwrap();
    let ps = g.predict(&e, &t).unwrap();
    assert!(pm.iter().zip(&ps).all(|(a, b)| (a - b).abs() <= 1e-5 * 2.0));
}

#[test]
fn two_inputs_recover_each_channels_dc_gain() {
    let mut s = 17u64;
    let t = random_times(&mut s, 4000, 200.0);
    let (e1, e2) = (prbs(&mut s, 1.0, 190.0, 2.0), prbs(&mut s, 3.0, 190.0, 3.0));
    let (g1, g2) = (first_order(1.5, 5.0), second_order(-0.8, 8.0, 2.0));
    let y0: Vec<f64> = response(&g1, &e1, &t).iter().zip(response(&g2, &e2, &t)).map(|(a, b)| a + b).collect();
    let y: Vec<f64> = y0.iter().map(|v| v + 0.02 * normal(&mut s)).collect();
    let start = std::time::Instant::now();
    let m = miso::fit(&t, &y, &[e1.clone(), e2.clone()], &MisoOptions::new(vec![1, 2, 3])).unwrap();
    let wall = start.elapsed().as_secs_f64();
    let dc: Vec<f64> = m
        .channels
        .iter()
        .map(|ch| Model::new(AnyKernel::from(StableSpline::new(m.q, ch.beta).unwrap()), ch.lam, &ch.grid.knots()[1..], &Excitation::step(0.0, 1.0).unwrap(), &ch.c()).unwrap().dc_gain().unwrap())
        .collect();
    println!("two inputs, n = {}: q = {}, DC gains {dc:?} (true 1.5, -0.8), {wall:.2} s", t.len(), m.q);
    assert!(rel(dc[0], 1.5) < 0.02 && rel(dc[1], -0.8) < 0.02, "{dc:?}");
    // noise std 0.02
    assert!((m.tau.sqrt() - 0.02).abs() < 0.002, "noise std {}", m.tau.sqrt());
    // a fresh pair of inputs: the summed prediction against the truth
    let (f1, f2) = (prbs(&mut s, 0.0, 200.0, 4.0), prbs(&mut s, 0.0, 200.0, 1.5));
    let tt: Vec<f64> = (0..2000).map(|i| 0.1 * i as f64).collect();
    let truth: Vec<f64> = response(&g1, &f1, &tt).iter().zip(response(&g2, &f2, &tt)).map(|(a, b)| a + b).collect();
    let pred = m.predict(&[f1, f2], &tt).unwrap();
    let mean = truth.iter().sum::<f64>() / truth.len() as f64;
    let num: f64 = pred.iter().zip(&truth).map(|(a, b)| (a - b).powi(2)).sum();
    let den: f64 = truth.iter().map(|b| (b - mean).powi(2)).sum();
    let fitp = 100.0 * (1.0 - (num / den).sqrt());
    assert!(fitp >= 98.0, "FIT on a fresh input {fitp}");
}

#[test]
fn miso_refusals() {
    let mut s = 3u64;
    let t = random_times(&mut s, 200, 20.0);
    let y: Vec<f64> = (0..t.len()).map(|_| normal(&mut s)).collect();
    let e = prbs(&mut s, 0.0, 20.0, 1.0);
    let is_input = |r: ctkrs::Result<miso::MisoFit>, needle: &str| match r {
        Err(ctkrs::Error::Input(msg)) => assert!(msg.contains(needle), "{msg}"),
        other => panic!("expected an input error with {needle:?}, got {other:?}"),
    };
    let opts = MisoOptions::new(vec![1]);
    is_input(miso::fit(&t, &y, &[], &opts), "at least one");
    is_input(miso::fit(&t, &y, &vec![e.clone(); 5], &opts), "at most 4");
    is_input(miso::fit(&t, &y, &[e.clone(), Excitation::impulse(1.0, 1.0).unwrap()], &opts), "inputs[1]: several inputs take steps");
    is_input(miso::fit(&t, &y, &[e.clone(), Excitation::step(19.99, 1.0).unwrap()], &opts), "inputs[1]: only");
    let half = Excitation::new(Kind::Step, e.times.clone(), e.weights.iter().map(|w| -0.5 * w).collect()).unwrap();
    is_input(miso::fit(&t, &y, &[e.clone(), half], &opts), "inputs[0] and inputs[1] change level at the same times");
    let mut bad = MisoOptions::new(vec![1]);
    bad.beta_bounds = Some(vec![(0.1, 1.0); 3]);
    is_input(miso::fit(&t, &y, &[e.clone(), e.clone()], &bad), "3 beta_bounds pairs for 2 inputs");
    bad.beta_bounds = Some(vec![(1.0, 0.1)]);
    is_input(miso::fit(&t, &y, &[e.clone(), e], &bad), "beta_bounds of inputs[0]");
}

/// `MisoOptions::start`: the record holds the samples after it, so a fit that starts before the
/// input uses the samples between (the at-rest fit the initial-state choice compares with,
/// python/ctkrs/initial.py); a start after the earliest input would drop some and is refused.
#[test]
fn the_record_start_sets_the_samples() {
    let mut s = 11u64;
    let t = random_times(&mut s, 400, 30.0);
    let e = prbs(&mut s, 2.0, 30.0, 1.5);
    let plant = first_order(3.0, 2.0);
    let y: Vec<f64> = response(&plant, &e, &t).iter().map(|v| v + 0.01 * normal(&mut s)).collect();
    let own = miso::fit(&t, &y, std::slice::from_ref(&e), &MisoOptions::new(vec![1])).unwrap();
    let before = t.iter().filter(|&&ti| ti <= 2.0).count();
    assert!(before > 5, "{before} samples before the input");
    assert_eq!(own.t.len(), t.len() - before);
    let mut early = MisoOptions::new(vec![1]);
    early.start = Some(t[0] - 1.0);
    let all = miso::fit(&t, &y, std::slice::from_ref(&e), &early).unwrap();
    assert_eq!(all.t.len(), t.len());
    // the samples at rest add y ~ 0 where the model predicts 0: the same gain to a fraction of a percent
    let dc = |f: &miso::MisoFit| f.channels[0].posterior.tail_c0;
    assert!(rel(dc(&own), 3.0) < 0.02, "{}", dc(&own));
    assert!(rel(dc(&all), dc(&own)) < 0.01, "{} {}", dc(&all), dc(&own));
    early.start = Some(2.5);
    match miso::fit(&t, &y, std::slice::from_ref(&e), &early) {
        Err(ctkrs::Error::Input(msg)) => assert!(msg.contains("after the earliest input start"), "{msg}"),
        other => panic!("expected an input error, got {other:?}"),
    }
}

/// The OU term on a record longer than OU_SEARCH_SAMPLES (the search on the middle window, the
/// white part then on every sample): one input, 12000 samples, OU noise of std 0.05 and
/// correlation time 2 s over white noise of std 0.01. "auto" keeps the term, finds its
/// correlation time and variance, and the DC gain; the forced white fit's cost is worse by far.
#[test]
fn the_ou_term_on_a_long_record() {
    use ctkrs::search::NoiseModel;
    let mut s = 23u64;
    let t = random_times(&mut s, 12_000, 600.0);
    let e = prbs(&mut s, 1.0, 590.0, 4.0);
    let g = first_order(1.5, 5.0);
    let (sd, ell) = (0.05, 2.0);
    let mut v = sd * normal(&mut s);
    let y: Vec<f64> = response(&g, &e, &t)
        .iter()
        .enumerate()
        .map(|(i, y0)| {
            if i > 0 {
                let f = (-(t[i] - t[i - 1]) / ell).exp();
                v = f * v + sd * (1.0 - f * f).sqrt() * normal(&mut s);
            }
            y0 + v + 0.01 * normal(&mut s)
        })
        .collect();
    let mut opts = MisoOptions::new(vec![1, 2]);
    opts.noise = NoiseModel::Auto;
    let m = miso::fit(&t, &y, &[e.clone()], &opts).unwrap();
    let w = m.ou.expect("auto keeps the OU term");
    assert_eq!(m.noise, NoiseModel::Ou);
    assert!(rel(w.ell, ell) < 0.3, "ell {}", w.ell);
    assert!(rel((w.kappa * m.tau).sqrt(), sd) < 0.2 && rel(m.tau.sqrt(), 0.01) < 0.1, "tau_ou {} tau {}", w.kappa * m.tau, m.tau);
    let ch = &m.channels[0];
    let dc = Model::new(AnyKernel::from(StableSpline::new(m.q, ch.beta).unwrap()), ch.lam, &ch.grid.knots()[1..], &Excitation::step(0.0, 1.0).unwrap(), &ch.c()).unwrap().dc_gain().unwrap();
    assert!(rel(dc, 1.5) < 0.02, "DC {dc}");
    opts.noise = NoiseModel::White;
    let white = miso::fit(&t, &y, &[e], &opts).unwrap();
    assert!(white.ou.is_none() && white.neg_log_likelihood > m.neg_log_likelihood + 1000.0);
}

/// The free-response channel (`free_response`, the last input: one step between the first two
/// samples) gets its own coarser lag grid, FREE_GRID_UNIFORM intervals of the inputs' h0 then
/// growth FREE_GRID_RATIO; the input keeps the default grid. An input of several switches in that
/// place is refused.
#[test]
fn the_free_response_channel_has_its_own_grid() {
    use ctkrs::likelihood::grid::GridSpec;
    let mut s = 5u64;
    let t = random_times(&mut s, 2000, 30.0);
    let e = prbs(&mut s, 0.0, 30.0, 1.5);
    let free = Excitation::step(0.5 * (t[0] + t[1]), 1.0).unwrap();
    let y: Vec<f64> = response(&first_order(2.0, 1.0), &e, &t).iter().map(|v| v + 0.01 * normal(&mut s)).collect();
    let mut o = MisoOptions::new(vec![1]);
    o.start = Some(free.start().min(e.start()));
    o.free_response = true;
    let f = miso::fit(&t, &y, &[e.clone(), free.clone()], &o).unwrap();
    let own = GridSpec::default().build(&Record::new(&t, &y, e.clone()).unwrap()).unwrap();
    let coarse = GridSpec { uniform: miso::FREE_GRID_UNIFORM, ratio: miso::FREE_GRID_RATIO, ..GridSpec::default() };
    let coarse = coarse.build(&Record::new(&t, &y, free.clone()).unwrap()).unwrap();
    assert_eq!(f.channels[0].grid, own);
    assert_eq!(f.channels[1].grid, coarse);
    assert!(coarse.p() < own.p(), "{} knots against {}", coarse.p(), own.p());
    match miso::fit(&t, &y, &[free, e], &o) {
        Err(ctkrs::Error::Input(msg)) => assert!(msg.contains("must be one step"), "{msg}"),
        other => panic!("expected an input error, got {other:?}"),
    }
}

/// A long record's search (more than COARSE_SAMPLES samples) runs first on a thinned record with
/// coarser lag grids, then once per order on the record (search::COARSE_KNOTS). It reaches the optimum
/// of the one-stage search on the same grids (explicit knots: the coarse grids would be no coarser,
/// so the search runs on every sample), every order to the optimiser's tolerance.
#[test]
fn a_long_records_two_stage_search_reaches_the_full_searchs_optimum() {
    use ctkrs::likelihood::grid::GridSpec;
    use ctkrs::search::COARSE_SAMPLES;
    let mut s = 29u64;
    let t = random_times(&mut s, 3 * COARSE_SAMPLES, 200.0);
    let (e1, e2) = (prbs(&mut s, 1.0, 190.0, 2.0), prbs(&mut s, 1.0, 190.0, 3.0));
    let (g1, g2) = (first_order(1.5, 5.0), second_order(-0.8, 8.0, 2.0));
    let y: Vec<f64> =
        response(&g1, &e1, &t).iter().zip(response(&g2, &e2, &t)).map(|(a, b)| a + b + 0.02 * normal(&mut s)).collect();
    let inputs = [e1, e2];
    let opts = MisoOptions::new(vec![1, 2, 3]);
    let two = miso::fit(&t, &y, &inputs, &opts).unwrap();
    let knots = two.channels[0].grid.knots().to_vec();
    assert_eq!(two.channels[1].grid.knots(), &knots[..], "both inputs start together: one default grid");
    let mut one_stage = opts.clone();
    one_stage.lag_grid = GridSpec { knots: Some(knots), ..GridSpec::default() };
    let one = miso::fit(&t, &y, &inputs, &one_stage).unwrap();
    assert_eq!(two.q, one.q);
    assert_eq!(two.per_order.len(), 3);
    for (a, b) in two.per_order.iter().zip(&one.per_order) {
        assert_eq!(a.q, b.q);
        assert!(a.converged && b.converged, "q = {}", a.q);
        assert!((a.cost - b.cost).abs() < 0.05, "q = {}: -2 log L {} (two stages) against {} (one)", a.q, a.cost, b.cost);
        for (x, z) in a.betas.iter().zip(&b.betas) {
            assert!(rel(*x, *z) < 0.01, "q = {}: beta {x} against {z}", a.q);
        }
    }
}
