//! The constant output offset estimated in the likelihood (baseline "auto", docs/method.md
//! section 12): every path against an explicit dense Sigma1 + v 1 1', structured = dense with
//! and without the OU term, the grid on an exact lattice = dense, tangents against each other
//! and against finite differences, and a fit that recovers a known offset.

mod common;

use common::white_reference::lcg;
use ctkrs::likelihood::grid::{self, LagGrid, Stats};
use ctkrs::input::{Excitation, Kind};
use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::likelihood::{kernel_scale, profiled, terms_with, Method, Noise, Ou, Want};
use ctkrs::kernels::okernel::output_kernel;
use ctkrs::search::{fit, NoiseModel, Options};
use ctkrs::record::Record;
use ctkrs::scalar::Dual;
use faer::{Mat, Side};

type D4 = Dual<4>;

fn gauss(s: &mut u64) -> f64 {
    let (u, v) = (lcg(s).max(1e-300), lcg(s));
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

/// Times: `n_rest` at rest in [-1, 0], n after a train of switches from 0 on; y = offset + the
/// response of 1 / (1.5 s + 1) + noise. Returns the record with its offset estimated.
fn record(seed: u64, n: usize, n_rest: usize, offset: f64, input: &Excitation) -> Record {
    let mut s = seed;
    let mut t: Vec<f64> = (0..n_rest).map(|_| -lcg(&mut s)).collect();
    t.extend((0..n).map(|_| 8.0 * lcg(&mut s) + 1e-3));
    let y: Vec<f64> = t
        .iter()
        .map(|&ti| {
            let resp: f64 =
                input.times.iter().zip(&input.weights).filter(|(d, _)| ti > **d).map(|(d, w)| w * (1.0 - (-(ti - d) / 1.5).exp())).sum();
            offset + resp + 0.02 * gauss(&mut s)
        })
        .collect();
    Record::new(&t, &y, input.clone()).unwrap().with_offset(&t)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// The profiled cost with the offset integrated out, from an explicit dense Sigma1 + v 1 1'
/// (v: the variance of the mean of the samples at rest), no code of the offset path.
fn explicit(q: usize, beta: f64, r: f64, ou: Option<(f64, f64)>, rec: &Record) -> f64 {
    let k = AnyKernel::from(StableSpline::new(q, beta).unwrap());
    let n = rec.len();
    let rho = r * kernel_scale(&k, rec);
    let pre = rec.offset.as_ref().unwrap();
    let n0 = pre.len() as f64;
    let mut v = rho / n0;
    let mut sigma = output_kernel(&k, &rec.input, &rec.t);
    let ou = ou.map(|(r_ou, ell)| (r_ou * kernel_scale(&k, rec), ell));
    if let Some((rho_ou, ell)) = ou {
        let e: f64 = pre.iter().map(|a| pre.iter().map(|b| (-(a - b).abs() / ell).exp()).sum::<f64>()).sum();
        v += rho_ou * e / (n0 * n0);
    }
    for j in 0..n {
        for i in 0..n {
            sigma[(i, j)] += v + if i == j { rho } else { 0.0 } + ou.map_or(0.0, |(ro, ell)| ro * (-(rec.t[i] - rec.t[j]).abs() / ell).exp());
        }
    }
    let llt = sigma.llt(Side::Lower).unwrap();
    let logdet: f64 = (0..n).map(|i| 2.0 * llt.L()[(i, i)].ln()).sum();
    let y = Mat::from_fn(n, 1, |i, _| rec.y[i]);
    use faer::linalg::solvers::Solve;
    let a = llt.solve(&y);
    let quad: f64 = (0..n).map(|i| rec.y[i] * a[(i, 0)]).sum();
    let nf = n as f64;
    nf + nf * (quad / nf).ln() + logdet
}

fn cost4(method: Method, q: usize, rec: &Record, x: [f64; 4]) -> D4 {
    let v = |i: usize| D4::var(x[i], i, x[i]);
    let k = AnyKernel::from(StableSpline::new(q, v(0)).unwrap());
    let ou = (x[2] > 0.0).then(|| Ou { var: Noise::Relative(v(2)), ell: v(3) });
    profiled(rec.len(), &terms_with(method, &k, rec, Noise::Relative(v(1)), ou, Want::default()).unwrap())
}

#[test]
fn every_path_is_the_explicit_dense_likelihood() {
    let train = Excitation::new(Kind::Step, vec![0.0, 2.5, 5.0], vec![1.0, -1.5, 0.8]).unwrap();
    let step = Excitation::step(0.0, 1.0).unwrap();
    for (input, methods) in [(&step, &[Method::Dense, Method::Structured][..]), (&train, &[Method::Dense][..])] {
        for n_rest in [1usize, 30] {
            let rec = record(7 + n_rest as u64, 150, n_rest, 0.3, input);
            for q in 1..=3 {
                for ou in [None, Some((0.05, 0.4))] {
                    let want = explicit(q, 0.8, 1e-3, ou, &rec);
                    for &m in methods {
                        let x = [0.8, 1e-3, ou.map_or(0.0, |o| o.0), ou.map_or(1.0, |o| o.1)];
                        let got = cost4(m, q, &rec, x).v;
                        assert!(rel(got, want) < 1e-9, "{m:?} q={q} n_rest={n_rest} ou={ou:?}: {got} vs {want}");
                    }
                }
            }
        }
    }
}

#[test]
fn structured_tangents_are_the_dense_ones_and_finite_differences() {
    let step = Excitation::step(0.0, 1.0).unwrap();
    for n_rest in [0usize, 5] {
        let rec = record(3, 200, n_rest, -0.4, &step);
        for q in 1..=3 {
            for x in [[0.7, 1e-3, 0.0, 1.0], [0.7, 1e-3, 0.03, 0.5]] {
                let (d, s) = (cost4(Method::Dense, q, &rec, x), cost4(Method::Structured, q, &rec, x));
                assert!(rel(s.v, d.v) < 1e-9, "q={q} n_rest={n_rest}: {} vs {}", s.v, d.v);
                let h = 1e-5;
                let free = if x[2] > 0.0 { 4 } else { 2 };
                for i in 0..free {
                    assert!((s.d[i] - d.d[i]).abs() <= 1e-7 * (1.0 + d.d[i].abs()), "q={q} tangent {i}: {} vs {}", s.d[i], d.d[i]);
                    let at = |sign: f64| {
                        let mut xi = x;
                        xi[i] *= (sign * h).exp();
                        cost4(Method::Structured, q, &rec, xi).v
                    };
                    let fd = (at(1.0) - at(-1.0)) / (2.0 * h);
                    assert!((fd - s.d[i]).abs() <= 1e-5 * (1.0 + s.d[i].abs()), "q={q} tangent {i}: {} vs fd {fd}", s.d[i]);
                }
            }
        }
    }
}

#[test]
fn the_grid_on_an_exact_lattice_is_the_dense_path() {
    // samples and switches on multiples of 0.05 (times at rest too), knots every 0.05
    let step = 0.05;
    let input = Excitation::new(Kind::Step, vec![0.0, 1.5, 3.0, 4.5], vec![1.0, -2.0, 1.5, 0.7]).unwrap();
    let mut s = 11u64;
    for n_rest in [0usize, 4] {
        let mut t: Vec<f64> = (0..n_rest).map(|i| -(i as f64) * step).collect();
        t.extend((0..120).map(|_| (1 + (lcg(&mut s) * 119.0) as usize) as f64 * step));
        let y: Vec<f64> = t.iter().map(|&ti| 0.2 + (ti > 0.0) as u8 as f64 * (ti / 3.0).sin() + 0.02 * gauss(&mut s)).collect();
        let rec = Record::new(&t, &y, input.clone()).unwrap().with_offset(&t);
        let cells = (rec.span() / step).round() as usize;
        let knots = LagGrid::new((0..=cells).map(|j| j as f64 * step).collect()).unwrap();
        let st = Stats::new(&rec, &knots).unwrap();
        for q in 1..=3 {
            let v = |i: usize, x: f64| Dual::<2>::var(x, i, x);
            let k = AnyKernel::from(StableSpline::new(q, v(0, 2.0)).unwrap());
            let noise = Noise::Relative(v(1, 1e-3));
            let d = profiled(rec.len(), &terms_with(Method::Dense, &k, &rec, noise, None, Want::default()).unwrap());
            let g = profiled(rec.len(), &grid::terms(&k, &st, noise, false).unwrap().0);
            assert!(rel(g.v, d.v) < 1e-9, "q={q} n_rest={n_rest}: {} vs {}", g.v, d.v);
            for i in 0..2 {
                assert!((g.d[i] - d.d[i]).abs() <= 1e-7 * (1.0 + d.d[i].abs()), "q={q} tangent {i}: {} vs {}", g.d[i], d.d[i]);
            }
        }
    }
}

#[test]
fn a_fit_recovers_a_known_offset_on_every_path() {
    // A zero-mean train and no sample at rest: the offset is determined by the response alone.
    let train = Excitation::new(Kind::Step, vec![0.0, 2.0, 4.0, 6.0], vec![1.0, -2.0, 2.0, -2.0]).unwrap();
    let step = Excitation::step(0.0, 1.0).unwrap();
    for (input, methods) in [(&step, &[Method::Structured, Method::Dense][..]), (&train, &[Method::Grid, Method::Dense][..])] {
        let rec = record(21, 400, 0, 0.7, input);
        for &m in methods {
            let mut opts = Options::new(vec![1, 2], m);
            opts.noise = NoiseModel::White;
            let f = fit(&rec, &opts).unwrap();
            assert!(f.offset_std > 0.0 && f.offset_std < 0.05, "{m:?}: offset std {}", f.offset_std);
            assert!((f.offset - 0.7).abs() < 4.0 * f.offset_std, "{m:?}: offset {} +- {}", f.offset, f.offset_std);
            // the posterior is on y less the offset: g's integral (the DC gain 1) follows
            let (tk, ek) = f.model_support(&rec).unwrap();
            let dc = ctkrs::posterior::response::Model::new(AnyKernel::from(StableSpline::new(f.q, f.beta).unwrap()), f.lam, &tk, &ek, &f.c).unwrap().dc_gain().unwrap();
            assert!((dc - 1.0).abs() < 0.03, "{m:?}: DC gain {dc}");
        }
    }
}
