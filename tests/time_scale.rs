//! Long records of fast systems (issue 24, docs/method.md section 3.4): at beta x span up to 1e4
//! the kernel's decaying states underflow. The sweep must then carry exact zeros, not
//! subnormals (which cost tens of cycles per operation and, transported by factors close to 1,
//! never round away), and still agree with the dense reference, value and gradient.

use ctkrs::input::{Excitation, Kind};
use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::likelihood::{profiled, terms_with, Method, Noise, Ou, Want};
use ctkrs::record::Record;
use ctkrs::scalar::Dual;
use ctkrs::likelihood::structured::factors;

type D4 = Dual<4>;

fn lcg(state: &mut u64) -> f64 {
    *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

/// n random times on (0, span) and a response with the kernel's time scale 1 / beta, plus noise.
fn record(kind: Kind, n: usize, span: f64, beta: f64, seed: u64) -> Record {
    let mut s = seed;
    let t: Vec<f64> = (0..n).map(|_| span * lcg(&mut s)).collect();
    let y: Vec<f64> = t
        .iter()
        .map(|&t| match kind {
            Kind::Step => 1.0 - (-beta * t).exp(),
            Kind::Impulse => beta * (-beta * t).exp(),
        })
        .map(|v| v + 0.01 * (lcg(&mut s) - 0.5))
        .collect();
    let e = match kind {
        Kind::Step => Excitation::step(0.0, 1.0).unwrap(),
        Kind::Impulse => Excitation::impulse(0.0, 1.0).unwrap(),
    };
    Record::new(&t, &y, e).unwrap()
}

const OU: Ou<f64> = Ou { var: Noise::Relative(0.3), ell: 0.05 };

#[test]
fn sweep_factors_carry_no_subnormals() {
    for kind in [Kind::Step, Kind::Impulse] {
        for q in 1..=3 {
            for beta_span in [1e2, 1e3, 1e4] {
                let rec = record(kind, 20_000, 10.0, beta_span / 10.0, 3);
                let k = AnyKernel::from(StableSpline::new(q, beta_span / 10.0).unwrap());
                for ou in [None, Some(OU)] {
                    let f = factors(&k, &rec, Noise::Relative(1e-3), ou).unwrap();
                    let sub = f.w.iter().chain(&f.d).filter(|x| **x != 0.0 && !x.is_normal()).count();
                    assert_eq!(sub, 0, "{kind:?} q {q} beta x span {beta_span} ou {}: {sub} subnormal factors", ou.is_some());
                }
            }
        }
    }
}

/// Profiled cost with tangents in (ln beta, ln r, ln r_ou, ln ell); white noise keeps r_ou = 0.
fn cost(method: Method, q: usize, rec: &Record, beta: f64, ou: bool) -> D4 {
    let v = |x: f64, i: usize| D4::var(x, i, x);
    let k = AnyKernel::from(StableSpline::new(q, v(beta, 0)).unwrap());
    let ou = ou.then(|| Ou { var: Noise::Relative(v(0.3, 2)), ell: v(0.05, 3) });
    profiled(rec.len(), &terms_with(method, &k, rec, Noise::Relative(v(1e-3, 1)), ou, Want::default()).unwrap())
}

#[test]
fn structured_matches_dense_at_large_beta_times_span() {
    for kind in [Kind::Step, Kind::Impulse] {
        for q in 1..=3 {
            for beta_span in [1e2, 1e3, 1e4] {
                let beta = beta_span / 10.0;
                let rec = record(kind, 600, 10.0, beta, 5);
                for ou in [false, true] {
                    let s = cost(Method::Structured, q, &rec, beta, ou);
                    let d = cost(Method::Dense, q, &rec, beta, ou);
                    // Sigma1 = O1 + rho I with r = 1e-3: cond <= ~n / r = 6e5; the sweep's rounding
                    // is eps cond relative to |l| + n (docs/method.md 3.4).
                    let size = s.v.abs() + rec.len() as f64;
                    let tol = 1e-9 * size;
                    let what = format!("{kind:?} q {q} beta x span {beta_span} ou {ou}");
                    assert!((s.v - d.v).abs() <= tol, "{what}: value {} vs {}", s.v, d.v);
                    for i in 0..4 {
                        assert!((s.d[i] - d.d[i]).abs() <= tol, "{what}: tangent {i} {} vs {}", s.d[i], d.d[i]);
                    }
                }
            }
        }
    }
}
