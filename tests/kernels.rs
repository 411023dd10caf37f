//! The kernel interface (rust/kernels): the DC kernel's closed forms against independent
//! quadrature of k itself, its O(n) sweep against the dense path, and the stable spline seen
//! through the same interface (docs/method.md section 13).

use ctkrs::input::{Excitation, Kind};
use ctkrs::kernels::{AnyKernel, DiagonalCorrelated, Kernel, Spec, StableSpline};
use ctkrs::likelihood::{profiled, terms, Method, Noise};
use ctkrs::search::{fit, Options};
use ctkrs::record::Record;
use ctkrs::scalar::{Dual, Real};
use num_complex::Complex64 as C64;

/// Composite 8-point Gauss-Legendre of f on [a, b] with `panels` panels.
fn gauss<F: Fn(f64) -> f64>(f: F, a: f64, b: f64, panels: usize) -> f64 {
    const X: [f64; 4] = [0.1834346424956498, 0.5255324099163290, 0.7966664774136267, 0.9602898564975363];
    const W: [f64; 4] = [0.3626837833783620, 0.3137066458778873, 0.2223810344533745, 0.1012285362903763];
    let h = (b - a) / panels as f64;
    let mut s = 0.0;
    for p in 0..panels {
        let mid = a + (p as f64 + 0.5) * h;
        for i in 0..4 {
            s += W[i] * (f(mid - 0.5 * h * X[i]) + f(mid + 0.5 * h * X[i]));
        }
    }
    0.5 * h * s
}

/// Complex version (real and imaginary parts separately).
fn gauss_c<F: Fn(f64) -> C64>(f: F, a: f64, b: f64, panels: usize) -> C64 {
    C64::new(gauss(|x| f(x).re, a, b, panels), gauss(|x| f(x).im, a, b, panels))
}

fn dc(beta: f64, ratio: f64) -> AnyKernel<f64> {
    AnyKernel::from(DiagonalCorrelated::new(beta, ratio).unwrap())
}

/// The raw DC kernel, written from its definition (not from the family's terms).
fn k_raw(beta: f64, gamma: f64, t: f64, s: f64) -> f64 {
    (-beta * (t + s) / 2.0).exp() * (-gamma * (t - s).abs()).exp()
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// Ratios on both sides of the TC point 0.5 (nu > 0, nu < 0), next to it (nu -> 0, the series),
/// and at both ends of the search box.
const RATIOS: [f64; 7] = [1e-3, 0.05, 0.4999999, 0.5, 0.5000001, 3.0, 100.0];

#[test]
fn dc_k_k1_k2_are_the_integrals_of_k() {
    for &beta in &[0.3, 2.0] {
        for &ratio in &RATIOS {
            let k = dc(beta, ratio);
            let gamma = beta * ratio;
            for &(a, b) in &[(0.01, 0.02), (0.7, 0.3), (2.5, 4.0), (6.0, 6.0)] {
                // the exponent's rounding: a few eps times its size
                let raw = k_raw(beta, gamma, a, b);
                assert!(rel(k.k(a, b), raw) < 4e-16 * (1.0 + raw.ln().abs()), "k beta={beta} ratio={ratio}");
                // K1(t, a) = int_0^a k(t, x) dx, split at the kink x = t
                let p1 = 200 + (4.0 * gamma * b) as usize;
                let k1 = gauss(|x| k_raw(beta, gamma, a, x), 0.0, b.min(a), p1) + if b > a { gauss(|x| k_raw(beta, gamma, a, x), a, b, p1) } else { 0.0 };
                assert!(rel(k.k1(a, b), k1) < 1e-12, "K1({a}, {b}) beta={beta} ratio={ratio}: {:e} vs {k1:e}", k.k1(a, b));
                // K2(a, b) = int_0^a K1(x, b) dx: the inner integral by quadrature too
                // panels resolve the correlation length 1 / gamma
                let (pin, pout) = (40 + (gamma * b) as usize, 60 + (gamma * a) as usize);
                let inner = |x: f64| gauss(|y| k_raw(beta, gamma, x, y), 0.0, x.min(b), pin) + if b > x { gauss(|y| k_raw(beta, gamma, x, y), x, b, pin) } else { 0.0 };
                // inner() has a kink at x = b: split there too
                let k2 = gauss(inner, 0.0, a.min(b), pout) + if a > b { gauss(inner, b, a, pout) } else { 0.0 };
                assert!(rel(k.k2(a, b), k2) < 1e-10, "K2({a}, {b}) beta={beta} ratio={ratio}: {:e} vs {k2:e}", k.k2(a, b));
                assert!(rel(k.k2(b, a), k.k2(a, b)) < 1e-15);
            }
            assert!(rel(k.k2_diag(1.7), k.k2(1.7, 1.7)) < 1e-15);
        }
    }
}

#[test]
fn dc_laplace_transforms_are_the_integrals() {
    for &beta in &[0.5, 2.0] {
        for &ratio in &RATIOS {
            let k = dc(beta, ratio);
            let gamma = beta * ratio;
            let mu = beta * (0.5 + ratio);
            for &a in &[0.05, 1.0, 3.0] {
                for &w in &[0.0, 0.3, 2.0, 7.0] {
                    let s = C64::new(0.0, w);
                    let e = |t: f64| C64::new(0.0, -w * t).exp();
                    // beyond `far` the integrands are below 1e-20 of their scale
                    let far = a + 46.0 / mu.min(beta);
                    let lk = gauss_c(|t| e(t) * k_raw(beta, gamma, t, a), 0.0, a, 100) + gauss_c(|t| e(t) * k_raw(beta, gamma, t, a), a, far, 4000);
                    let got = k.laplace_k(s, a);
                    assert!((got - lk).norm() < 1e-11 * lk.norm(), "L[k] a={a} w={w} beta={beta} ratio={ratio}: {got} vs {lk}");
                    let lk1 = gauss_c(|t| e(t) * k.k1(t, a), 0.0, a, 100) + gauss_c(|t| e(t) * k.k1(t, a), a, far, 4000);
                    let got = k.laplace_k1(s, a);
                    assert!((got - lk1).norm() < 1e-11 * lk1.norm(), "L[K1] a={a} w={w} beta={beta} ratio={ratio}: {got} vs {lk1}");
                }
            }
        }
    }
}

/// The semiseparable generators and the split form rebuild K2 (a >= b) for DC as for the spline.
#[test]
fn generators_and_split_form_rebuild_k2() {
    let mut kernels: Vec<AnyKernel<f64>> = RATIOS.iter().map(|&r| dc(0.8, r)).collect();
    kernels.extend((1..=3).map(|q| AnyKernel::from(StableSpline::new(q, 0.8).unwrap())));
    for k in &kernels {
        let (rates, nc) = k.carried_rates();
        // (1000, 990): e^(-mu b) underflows, the split form's G(b) must not become 0 / 0
        for &(a, b) in &[(0.4, 0.1), (3.0, 2.0), (9.0, 0.5), (1000.0, 990.0)] {
            if !ctkrs::kernels::splits(k, a) {
                continue;
            }
            let mut e = [1.0; 2];
            for j in 0..nc {
                e[j] = (-rates[j] * b).exp();
            }
            let mut row = [0.0; 9];
            let diag = k.generators(Kind::Step, b, &e, &mut row);
            let mut phi = [0.0; 9];
            let mut eg = [1.0; 2];
            for j in 0..nc {
                eg[j] = (-rates[j] * (a - b)).exp();
            }
            k.transport(Kind::Step, &eg, &mut phi);
            let got: f64 = (0..k.sweep_rank(Kind::Step)).map(|r| phi[r] * row[r]).sum();
            assert!(rel(got, k.k2(a, b)) < 1e-12, "{:?}: generators {got:e} vs {:e}", k.spec(), k.k2(a, b));
            assert!(rel(diag, k.k2(b, b)) < 1e-13);
            let (mut g, mut ex) = ([0.0; 8], [0.0; 8]);
            let f = k.step_split(b, &mut g, &mut ex);
            let split: f64 = f + (0..k.rank()).map(|h| (-k.mu(h) * a).exp() * g[h]).sum::<f64>();
            assert!(rel(split, k.k2(a, b)) < 1e-11, "{:?}: split {split:e} vs {:e}", k.spec(), k.k2(a, b));
        }
    }
}

fn record(kind: Kind, n: usize, seed: u64) -> Record {
    let mut s = seed;
    let mut u = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let t: Vec<f64> = (0..n).map(|_| 10.0 * u()).collect();
    let y: Vec<f64> = t
        .iter()
        .map(|&t| match kind {
            Kind::Step => 2.0 * (1.0 - (-t / 2.0f64).exp() * (1.0 + t / 2.0)),
            Kind::Impulse => t / 4.0 * (-t / 2.0f64).exp(),
        })
        .map(|v| v + 0.02 * (u() - 0.5))
        .collect();
    let e = match kind {
        Kind::Step => Excitation::step(0.0, 1.0).unwrap(),
        Kind::Impulse => Excitation::impulse(0.0, 1.0).unwrap(),
    };
    Record::new(&t, &y, e).unwrap()
}

/// The structured sweep with the DC kernel against the dense Cholesky: value and both tangents
/// (ln beta, ln ratio) of the profiled likelihood, to 1e-9.
#[test]
fn dc_structured_sweep_equals_dense() {
    for kind in [Kind::Step, Kind::Impulse] {
        let rec = record(kind, 150, 3);
        for &ratio in &[0.01, 0.4999, 0.5, 2.0, 40.0] {
            let v = |x: f64, i: usize| Dual::<3>::var(x, i, x);
            let k = Spec::dc().build(&[v(0.7, 0), v(ratio, 1)]).unwrap();
            let noise = Noise::Relative(v(1e-3, 2));
            let d = profiled(rec.len(), &terms(Method::Dense, &k, &rec, noise, false).unwrap());
            let s = profiled(rec.len(), &terms(Method::Structured, &k, &rec, noise, false).unwrap());
            assert!(rel(s.v, d.v) < 1e-9, "{kind:?} ratio={ratio}: {} vs {}", s.v, d.v);
            for i in 0..3 {
                assert!((s.d[i] - d.d[i]).abs() < 1e-7 * (1.0 + d.d[i].abs()), "{kind:?} ratio={ratio} tangent {i}: {} vs {}", s.d[i], d.d[i]);
            }
        }
    }
}

/// The tangent in ln(gamma / beta) is the derivative: against a central difference.
#[test]
fn dc_ratio_tangent_is_the_derivative() {
    let rec = record(Kind::Step, 80, 5);
    for &ratio in &[0.1, 0.5, 3.0] {
        let cost = |r: f64| {
            let k = Spec::dc().build(&[0.7, r]).unwrap();
            profiled(rec.len(), &terms(Method::Dense, &k, &rec, Noise::Relative(1e-3), false).unwrap())
        };
        let k = Spec::dc().build(&[Dual::<3>::cst(0.7), Dual::<3>::var(ratio, 1, ratio)]).unwrap();
        let d = profiled(rec.len(), &terms(Method::Dense, &k, &rec, Noise::Relative(Dual::<3>::cst(1e-3)), false).unwrap());
        let h: f64 = 1e-5;
        let fd = (cost(ratio * h.exp()) - cost(ratio * (-h).exp())) / (2.0 * h);
        assert!((d.d[1] - fd).abs() < 1e-5 * (1.0 + fd.abs()), "ratio={ratio}: {} vs {fd}", d.d[1]);
    }
}

/// kernel "dc" at gamma = beta / 2 is the order-1 stable spline; the search with both families
/// keeps each family's optimum, and dense and structured searches agree.
#[test]
fn dc_contains_tc_and_searches_agree() {
    let rec = record(Kind::Step, 200, 9);
    let tc = Spec::dc().build(&[0.9, 0.5]).unwrap();
    let ss1 = Spec::stable_spline(1).build(&[0.9]).unwrap();
    for &(a, b) in &[(0.3, 0.2), (5.0, 1.0)] {
        assert!(rel(tc.k2(a, b), ss1.k2(a, b)) < 1e-13);
    }
    let mut opts = Options::new(vec![1, 2], Method::Dense);
    opts.families = vec![ctkrs::kernels::Family::DiagonalCorrelated];
    let dense = fit(&rec, &opts).unwrap();
    opts.method = Method::Structured;
    let sweep = fit(&rec, &opts).unwrap();
    assert_eq!(dense.family, ctkrs::kernels::Family::DiagonalCorrelated);
    assert!((dense.neg_log_likelihood - sweep.neg_log_likelihood).abs() < 1e-6, "{} vs {}", dense.neg_log_likelihood, sweep.neg_log_likelihood);
    assert!(rel(dense.ratio, sweep.ratio) < 1e-3, "{} vs {}", dense.ratio, sweep.ratio);
    // The DC search can reach the q = 1 spline, so its optimum is no worse than it.
    let mut ss = Options::new(vec![1], Method::Dense);
    ss.families = vec![ctkrs::kernels::Family::StableSpline];
    let q1 = fit(&rec, &ss).unwrap();
    assert!(dense.neg_log_likelihood <= q1.neg_log_likelihood + 1e-6, "{} vs {}", dense.neg_log_likelihood, q1.neg_log_likelihood);
}

/// The generators as they were formed term by term below FAST_LIMIT: phi_h and S_h each with its
/// own series or expm1 (StableSpline::phi, s_h), e^(-beta m_h b) by its own exp. Accurate to
/// ~1e-15 but for K2(b, b), where the difference form of S_h (B' beta b >= 0.5) loses ~eps / (beta b).
fn per_term_generators<T: Real>(k: &StableSpline<T>, b: f64, out: &mut [T]) {
    let mut f = T::cst(0.0);
    for h in 0..k.q {
        let g = (k.beta * -(k.m[h] * b)).exp() * k.phi(h, b) / (k.beta * k.m[h]);
        f += (k.s_h(h, b) + g) * k.gam[h];
        out[h + 1] = -g * k.gam[h];
    }
    out[0] = f;
}

/// K2(b, b) = sum_h gam_h 2 int_0^b e^(-beta m_h y) phi_h(y) dy and its tangent in ln beta by
/// quadrature of positive integrands (d/d ln beta of e^(-beta m y) phi_h(y) is
/// -e^(-beta m y) (beta m y phi_h(y) + y (beta h y) f_2(beta h y))), so neither cancels.
fn k2_diag_quadrature(q: usize, beta: f64, b: f64) -> (f64, f64) {
    let k = StableSpline::new(q, beta).unwrap();
    let (mut v, mut d) = (0.0, 0.0);
    for h in 0..q {
        let (m, hf) = (k.m[h], h as f64);
        let s = gauss(|y| 2.0 * (-beta * m * y).exp() * k.phi(h, y), 0.0, b, 4);
        let ds = gauss(
            |y| -2.0 * (-beta * m * y).exp() * (beta * m * y * k.phi(h, y) + y * beta * hf * y * ctkrs::scalar::fk(2, beta * hf * y)),
            0.0,
            b,
            4,
        );
        v += k.gam[h] * s;
        d += k.gam[h] * ds;
    }
    (v, d)
}

/// Below beta b = 0.5 the step generators are positive sums over powers of e^(-beta b) with one
/// series for every h (method.md section 2.4). From beta b = 1e-8 to 0.5, q = 1..3, value and
/// tangent agree to 1e-14 relative with the per-term forms, and K2(b, b) with quadrature.
#[test]
fn shared_small_lag_generators_are_accurate() {
    let (mut worst_v, mut worst_d) = (0.0f64, 0.0f64);
    for q in 1..=3 {
        for &beta in &[0.8, 3e-3] {
            let k = StableSpline::new(q, Dual::<1>::var(beta, 0, beta)).unwrap();
            let kf = StableSpline::new(q, beta).unwrap();
            for i in 0..=64 {
                let x = (1e-8f64.ln() + (0.4999f64 / 1e-8).ln() * i as f64 / 64.0).exp();
                let b = x / beta;
                let (mut got, mut want) = ([Dual::<1>::cst(0.0); 4], [Dual::<1>::cst(0.0); 4]);
                let diag = k.step_generators(b, &mut got[..q + 1]);
                per_term_generators(&k, b, &mut want[..q + 1]);
                let (dv, dd) = k2_diag_quadrature(q, beta, b);
                let pairs = got[..q + 1].iter().zip(&want[..q + 1]).map(|(g, w)| (*g, w.v, w.d[0]));
                for (j, (g, v, d)) in pairs.chain([(diag, dv, dd)]).enumerate() {
                    worst_v = worst_v.max(rel(g.v, v));
                    worst_d = worst_d.max(rel(g.d[0], d));
                    assert!(rel(g.v, v) < 1e-14, "q {q}, beta b {x:e}, {j}: {:e} vs {v:e}", g.v);
                    assert!(rel(g.d[0], d) < 1e-14, "q {q}, beta b {x:e}, {j}: tangent {:e} vs {d:e}", g.d[0]);
                }
                // The value path (f64) is the Dual's value.
                let mut plain = [0.0; 4];
                assert_eq!(kf.step_generators(b, &mut plain[..q + 1]), diag.v);
            }
        }
    }
    println!("largest relative difference: value {worst_v:e}, tangent {worst_d:e}");
}
