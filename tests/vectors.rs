//! method.md section 7 test vectors, and dense vs structured agreement.

use ctkrs::input::{Excitation, Kind};
use ctkrs::kernels::{AnyKernel, Kernel, StableSpline};
use ctkrs::likelihood::{neg_log_likelihood, Method};
use ctkrs::kernels::okernel::cross;
use ctkrs::record::Record;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// Rows `tag q x1 x2 x3 x4` of tests/data/method_vectors.txt (method.md section 7).
fn vectors(tag: &str) -> Vec<(usize, [f64; 4])> {
    include_str!("data/method_vectors.txt")
        .lines()
        .filter_map(|l| {
            let mut f = l.split_whitespace();
            (f.next() == Some(tag)).then(|| {
                let q = f.next().unwrap().parse().unwrap();
                let x: Vec<f64> = f.map(|v| v.parse().unwrap()).collect();
                (q, [x[0], x[1], x[2], x[3]])
            })
        })
        .collect()
}

#[test]
fn output_kernel_vectors() {
    // q, a, b, O(a,b), O(a,a) at lam = 1.3, beta = 0.7, unit step at 0.
    let cases = vectors("kernel");
    assert_eq!(cases.len(), 8);
    let step = Excitation::step(0.0, 1.0).unwrap();
    for (q, [a, b, oab, oaa]) in cases {
        let k = AnyKernel::from(StableSpline::new(q, 0.7).unwrap());
        let lam = 1.3;
        let got_ab = lam * cross(&k, &step, a, &step, b);
        let got_ba = lam * cross(&k, &step, b, &step, a);
        let got_aa = lam * cross(&k, &step, a, &step, a);
        let diag = lam * k.k2_diag(a);
        assert!(rel(got_ab, oab) < 1e-12, "q={q} O({a},{b}) = {got_ab:e}, want {oab:e}");
        assert_eq!(got_ab, got_ba, "symmetry");
        assert!(rel(got_aa, oaa) < 1e-12, "q={q} O({a},{a}) = {got_aa:e}, want {oaa:e}");
        assert!(rel(diag, oaa) < 1e-12);
        // Semiseparable generators reproduce the same entry (a <= b here).
        let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
        let mut v = vec![0.0; q + 1];
        let diag_lo = k.generators(Kind::Step, lo, &[(-0.7 * lo).exp()], &mut v);
        assert!(rel(lam * diag_lo, lam * k.k2_diag(lo)) < 1e-12);
        let mut gen = v[0];
        for h in 0..q {
            gen += (-k.mu(h) * (hi - lo)).exp() * v[h + 1];
        }
        assert!(rel(lam * gen, oab) < 1e-10, "q={q} generators {:e} vs {oab:e}", lam * gen);
    }
}

fn likelihood_data() -> (Vec<f64>, Vec<f64>) {
    let a: Vec<f64> = (0..40).map(|i| 0.05 + (5.0 - 0.05) * i as f64 / 39.0).collect();
    let y = a.iter().map(|&a| 1.0 - (-a).exp() * (2.0 * a).cos() + 0.05 * (17.0 * a).sin()).collect();
    (a, y)
}

#[test]
fn likelihood_vectors_both_paths() {
    let cases = vectors("likelihood");
    assert_eq!(cases.len(), 6);
    let (t, y) = likelihood_data();
    let rec = Record::new(&t, &y, Excitation::step(0.0, 1.0).unwrap()).unwrap();
    for (q, [lam, beta, tau, want]) in cases {
        for method in [Method::Dense, Method::Structured] {
            let k = AnyKernel::from(StableSpline::new(q, beta).unwrap());
            let got = neg_log_likelihood(method, &k, lam, tau, &rec).unwrap();
            // The issue asks for 1e-9; the tau = 1e-4 cases have a condition number ~1e7.
            assert!(rel(got, want) < 1e-9, "{method:?} q={q}: {got:.12e} vs {want:.12e}");
        }
    }
}
