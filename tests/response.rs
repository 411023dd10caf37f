//! O((n + m) q) prediction sweeps against the exact pairwise sums (issue 3, item 3).

use ctkrs::input::Excitation;
use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::kernels::okernel::cross;
use ctkrs::posterior::response::fast;

fn lcg(state: &mut u64) -> f64 {
    *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

#[test]
fn sweeps_match_exact_sums() {
    let step = Excitation::step(0.0, 1.0).unwrap();
    let imp = Excitation::impulse(0.0, 1.0).unwrap();
    let mut s = 42u64;
    for q in 1..=4 {
        for &beta_t in &[0.1, 3.0, 30.0, 300.0] {
            let span = 10.0;
            let beta = beta_t / span;
            let k = AnyKernel::from(StableSpline::new(q, beta).unwrap());
            let mut b: Vec<f64> = (0..300).map(|_| span * lcg(&mut s)).collect();
            b.extend_from_slice(&[b[3], b[3], b[10]]); // repeated times
            b.sort_by(f64::total_cmp);
            let c: Vec<f64> = (0..b.len()).map(|_| lcg(&mut s) - 0.5).collect();
            let mut a: Vec<f64> = (0..200).map(|_| 1.3 * span * lcg(&mut s) - 1.0).collect();
            a.extend_from_slice(&[b[0], b[5], b[5], 0.0]); // queries on data points and at 0
            a.sort_by(f64::total_cmp);
            let fast_y = fast::step_step(&k, &b, &c, &a);
            let fast_g = fast::impulse_step(&k, &b, &c, &a);
            for (i, &ai) in a.iter().enumerate() {
                let (mut y, mut ysize, mut g, mut gsize) = (0.0, 0.0, 0.0, 0.0);
                for (bj, cj) in b.iter().zip(&c) {
                    let ky: f64 = cross(&k, &step, ai, &step, *bj);
                    let kg: f64 = cross(&k, &imp, ai, &step, *bj);
                    y += ky * cj;
                    ysize += (ky * cj).abs();
                    g += kg * cj;
                    gsize += (kg * cj).abs();
                }
                // 1e-6 relative to the size of the sum (issue 3: predictions to 1e-6).
                assert!((fast_y[i] - y).abs() <= 1e-6 * ysize + 1e-300, "q={q} bT={beta_t} a={ai}: {} vs {y}", fast_y[i]);
                assert!((fast_g[i] - g).abs() <= 1e-6 * gsize + 1e-300, "q={q} bT={beta_t} t={ai}: {} vs {g}", fast_g[i]);
            }
        }
    }
}
