//! Step trains (issue 6): the merged O(m) sums of the output kernel, its tangents,
//! cross kernels and predictions against the pairwise closed forms of method.md section 2.

use ctkrs::input::{Excitation, Kind};
use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::kernels::okernel::{cross, cross_matrix, merged, output_kernel, output_kernel_with};
use ctkrs::posterior::response::Model;
use ctkrs::scalar::{Dual, Real};

fn lcg(state: &mut u64) -> f64 {
    *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

/// Switches spread over [-1, 1.1 span] (some before the first sample, some after the last),
/// with alternating signs as in a PRBS, and sample times with repeats and samples on switches.
fn case(s: &mut u64, m: usize, n: usize, span: f64) -> (Excitation, Excitation, Vec<f64>) {
    // one switch at -1: the longest lag exceeds the span, so beta span >= 0.1 takes the merged sums
    let times: Vec<f64> = (0..m).map(|i| if i == 0 { -1.0 } else { -1.0 + (1.1 * span + 1.0) * lcg(s) }).collect();
    let w: Vec<f64> = (0..m).map(|i| if i % 2 == 0 { 1.0 } else { -1.0 } * (0.2 + lcg(s))).collect();
    let abs_w = w.iter().map(|x| x.abs()).collect();
    let mut t: Vec<f64> = (0..n).map(|_| span * lcg(s)).collect();
    t.extend_from_slice(&[t[1], t[1], times[0].max(0.0)]);
    (Excitation::new(Kind::Step, times.clone(), w).unwrap(), Excitation::new(Kind::Step, times, abs_w).unwrap(), t)
}

#[test]
fn merged_output_kernel_matches_pairwise_sums() {
    let mut s = 7u64;
    for q in 1..=4 {
        for &beta_t in &[0.1, 3.0, 30.0, 300.0] {
            for &m in &[2usize, 5, 23] {
                let span = 10.0;
                let k = AnyKernel::from(StableSpline::new(q, beta_t / span).unwrap());
                let (e, e_abs, t) = case(&mut s, m, 60, span);
                assert!(merged(&k, &e, &t, &e, &t));
                let o = output_kernel(&k, &e, &t);
                let size = output_kernel(&k, &e_abs, &t);
                let scale = (0..t.len()).map(|i| size[(i, i)]).fold(0.0, f64::max);
                for i in 0..t.len() {
                    for j in 0..t.len() {
                        let r: f64 = cross(&k, &e, t[i], &e, t[j]);
                        // the split form F(b) + e^(-beta m_h a) G_h(b) loses ~eps / (beta b) of the size
                        assert!(
                            (o[(i, j)] - r).abs() <= 1e-11 * scale,
                            "q={q} bT={beta_t} m={m} ({i},{j}): {} vs {r} (scale {scale})",
                            o[(i, j)]
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn merged_tangents_match_pairwise_tangents() {
    let mut s = 11u64;
    for q in 1..=3 {
        let beta = Dual::<1>::var(0.4, 0, 1.0);
        let k = AnyKernel::from(StableSpline::new(q, beta).unwrap());
        let (e, _, t) = case(&mut s, 9, 40, 10.0);
        let (o, tan) = output_kernel_with(&k, &e, &t);
        for i in 0..t.len() {
            for j in 0..t.len() {
                let r: Dual<1> = cross(&k, &e, t[i], &e, t[j]);
                let tol = 1e-11 * (1.0 + r.val().abs() + r.tan(0).abs());
                assert!((o[(i, j)] - r.val()).abs() <= tol && (tan[0][(i, j)] - r.tan(0)).abs() <= tol, "q={q} ({i},{j})");
            }
        }
    }
}

#[test]
fn merged_cross_kernel_of_two_trains_matches_pairwise() {
    let mut s = 13u64;
    let k = AnyKernel::from(StableSpline::new(2, 0.3).unwrap());
    let (e1, _, t1) = case(&mut s, 7, 30, 10.0);
    let (e2, e2_abs, t2) = case(&mut s, 4, 25, 10.0);
    let c = cross_matrix(&k, &e1, &t1, &e2, &t2);
    let size = output_kernel(&k, &e2_abs, &t2);
    let scale = (0..t2.len()).map(|i| size[(i, i)]).fold(0.0, f64::max);
    for i in 0..t1.len() {
        for j in 0..t2.len() {
            let r: f64 = cross(&k, &e1, t1[i], &e2, t2[j]);
            assert!((c[(i, j)] - r).abs() <= 1e-11 * scale, "({i},{j})");
        }
    }
}

/// Predictions of a step-train model for another step train against the exact pairwise sum
/// over the data: large problems use one sweep per pair of components, small ones (and
/// unsorted data) the merged sums.
#[test]
fn step_train_predictions_match_exact_sums() {
    let mut s = 17u64;
    for (q, n, sort) in [(1, 400, true), (2, 400, true), (3, 400, true), (2, 10, true), (2, 400, false)] {
        let span = 10.0;
        let (e, _, mut t) = case(&mut s, 6, n, span);
        if sort {
            t.sort_by(f64::total_cmp);
        }
        let c: Vec<f64> = (0..t.len()).map(|_| lcg(&mut s) - 0.5).collect();
        let (other, _, at) = case(&mut s, 5, 300, 1.2 * span);
        let lam = 2.5;
        let model = Model::new(AnyKernel::from(StableSpline::new(q, 0.5).unwrap()), lam, &t, &e, &c).unwrap();
        let y = model.predict(&other, &at).unwrap();
        let k = AnyKernel::from(StableSpline::new(q, 0.5).unwrap());
        for (i, &tp) in at.iter().enumerate() {
            let (mut r, mut size) = (0.0, 0.0);
            for (tj, cj) in t.iter().zip(&c) {
                let x: f64 = cross(&k, &other, tp, &e, *tj);
                r += lam * x * cj;
                size += (lam * x * cj).abs();
            }
            assert!((y[i] - r).abs() <= 1e-9 * size + 1e-300, "q={q} n={n} sorted={sort} t={tp}: {} vs {r}", y[i]);
        }
    }
}
