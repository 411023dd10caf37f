//! Issue 13 measurements: white against OU (and auto) noise models.
//! (a) the paper's G0, a step, 1e5 random samples, moving-average noise (CSV written by
//!     benches/noise_g0_data.py): DC gain and FIT against the noise-free response;
//! (b) the bundled TCLab step record: cost difference, beta, DC gain, total variation of g_hat;
//! (c) structured likelihood time at n = 1e6 with the OU term against white.
//!
//! Run: python benches/noise_g0_data.py 100000 /tmp/noise_g0.csv
//!      cargo run --release --example noise_measure [/tmp/noise_g0.csv]

use std::time::Instant;

use ctkrs::input::Excitation;
use ctkrs::kernel::StableSpline;
use ctkrs::likelihood::{profiled, terms, terms_with, Method, Noise, Ou, Want};
use ctkrs::optimize::{fit, Fit, NoiseModel, Options};
use ctkrs::record::Record;
use ctkrs::response::Model;

fn read_csv(path: &str) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    text.lines().skip(1).map(|l| l.split(',').map(String::from).collect()).collect()
}

fn fit_model(rec: &Record, noise: NoiseModel, beta_bounds: Option<(f64, f64)>) -> (Fit, f64) {
    let mut opts = Options::new(vec![1, 2, 3], Method::Structured);
    opts.noise = noise;
    opts.beta_bounds = beta_bounds;
    let t0 = Instant::now();
    let f = fit(rec, &opts).unwrap();
    (f, t0.elapsed().as_secs_f64())
}

fn model<'a>(f: &'a Fit, rec: &'a Record) -> Model<'a> {
    Model::new(f.q, f.lam, f.beta, &rec.t, &rec.input, &f.c).unwrap()
}

fn fit_percent(reference: &[f64], y_hat: &[f64]) -> f64 {
    let mean = reference.iter().sum::<f64>() / reference.len() as f64;
    let err: f64 = reference.iter().zip(y_hat).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
    let dev: f64 = reference.iter().map(|a| (a - mean).powi(2)).sum::<f64>().sqrt();
    100.0 * (1.0 - err / dev)
}

/// Total variation of g_hat on [0, span] over its peak |g_hat| (2 for a single clean hump).
fn tv_over_peak(m: &Model, span: f64) -> f64 {
    let grid: Vec<f64> = (0..=4000).map(|i| span * i as f64 / 4000.0).collect();
    let g = m.impulse_response(&grid).unwrap();
    let peak = g.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    g.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>() / peak
}

fn describe(name: &str, f: &Fit, secs: f64) {
    println!(
        "  {name:>5}: chose {:?} q = {} beta = {:.4e} tau = {:.3e} tau_ou = {:.3e} ell = {:.4e} cost = {:.2} \
         (white {:.2}, white - this = {:.1}, 2 ln n = {:.1}) [{secs:.1} s]",
        f.noise,
        f.q,
        f.beta,
        f.tau,
        f.tau_ou,
        f.ell,
        f.neg_log_likelihood,
        f.cost_white,
        f.cost_white - f.neg_log_likelihood,
        2.0 * (f.c.len() as f64).ln()
    );
}

fn g0(path: &str) {
    let rows = read_csv(path);
    let col = |j: usize| rows.iter().map(|r| r[j].trim().parse::<f64>().unwrap()).collect::<Vec<f64>>();
    let (t, y, y0) = (col(0), col(1), col(2));
    let input = Excitation::step(0.5, 1.25).unwrap();
    let rec = Record::new(&t, &y, input.clone()).unwrap();
    // the noise-free output at the record's (sorted, informative) samples
    let clean = Record::new(&t, &y0, input.clone()).unwrap();
    println!("(a) G0, step of 1.25 at 0.5 s, {} samples, 10-sample moving-average noise; true DC gain 40", rec.len());
    for noise in [NoiseModel::White, NoiseModel::Ou, NoiseModel::Auto] {
        let (f, secs) = fit_model(&rec, noise, None);
        let m = model(&f, &rec);
        let y_hat = m.predict(&input, &rec.t).unwrap();
        let dc = m.dc_gain().unwrap();
        describe(&format!("{noise:?}").to_lowercase(), &f, secs);
        println!(
            "         DC gain {dc:.4} ({:+.2} %), FIT vs noise-free {:.3} %, in-sample FIT vs y {:.3} %",
            100.0 * (dc / 40.0 - 1.0),
            fit_percent(&clean.y, &y_hat),
            fit_percent(&rec.y, &y_hat)
        );
    }
}

fn tclab() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/python/ctkrs/data/tclab_step/step_test_data.csv");
    let rows = read_csv(path);
    // columns: index, Time, Q1, T1, T2; the documented dropout at 93.82 s removed (ctkrs.datasets)
    let (mut t, mut y) = (Vec::new(), Vec::new());
    for r in &rows {
        let (ti, yi) = (r[1].parse::<f64>().unwrap(), r[3].parse::<f64>().unwrap());
        if (ti - 93.82).abs() > 1e-6 {
            t.push(ti);
            y.push(yi);
        }
    }
    // baseline "auto": no sample before the step at 0, so the output at t = 0
    let base = y[t.iter().position(|&v| v == 0.0).unwrap()];
    let y: Vec<f64> = y.iter().map(|v| v - base).collect();
    let rec = Record::new(&t, &y, Excitation::step(0.0, 100.0).unwrap()).unwrap();
    let span = rec.span();
    println!("(b) TCLab step (Q1 0 -> 100), {} samples, published DC gain 0.31", rec.len());
    let hi = 10.0 / rec.median_spacing();
    for (bound, bb) in [("beta >= 2/span", None), ("beta >= 1e-6/span", Some((1e-6 / span, hi)))] {
        println!(" {bound}:");
        for noise in [NoiseModel::White, NoiseModel::Ou, NoiseModel::Auto] {
            let (f, secs) = fit_model(&rec, noise, bb);
            let m = model(&f, &rec);
            let y_hat = m.predict(&rec.input, &rec.t).unwrap();
            describe(&format!("{noise:?}").to_lowercase(), &f, secs);
            println!(
                "         beta at lower bound: {}, DC gain {:.4}, TV(g_hat)/peak {:.2}, in-sample FIT {:.2} %",
                f.best().at_bound.beta_lower,
                m.dc_gain().unwrap(),
                tv_over_peak(&m, span),
                fit_percent(&rec.y, &y_hat)
            );
        }
    }
}

fn timing() {
    let n = 1_000_000;
    let mut s = 0x9E3779B97F4A7C15u64;
    let mut u = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let t: Vec<f64> = (0..n).map(|_| 10.0 * u()).collect();
    let y: Vec<f64> = t.iter().map(|&t| 1.0 - (-t / 2.0f64).exp() + 0.01 * (u() - 0.5)).collect();
    let rec = Record::new(&t, &y, Excitation::step(0.0, 1.0).unwrap()).unwrap();
    let k = StableSpline::new(2, 0.8).unwrap();
    let best = |f: &dyn Fn() -> f64| (0..7).map(|_| {
        let t0 = Instant::now();
        std::hint::black_box(f());
        t0.elapsed().as_secs_f64()
    }).fold(f64::INFINITY, f64::min);
    let white = best(&|| profiled(n, &terms(Method::Structured, &k, &rec, Noise::Relative(1e-4), false).unwrap()));
    let ou = Some(Ou { var: Noise::Relative(1e-2), ell: 0.05 });
    let with_ou = best(&|| profiled(n, &terms_with(Method::Structured, &k, &rec, Noise::Relative(1e-4), ou, Want::default()).unwrap()));
    println!(
        "(c) structured likelihood value, q = 2 step, n = 1e6 (best of 7): white {:.1} ms, OU {:.1} ms, ratio {:.2}",
        1e3 * white,
        1e3 * with_ou,
        with_ou / white
    );
}

fn main() {
    let path = std::env::args().nth(1).unwrap_or_else(|| "/tmp/noise_g0.csv".into());
    timing();
    tclab();
    g0(&path);
}
