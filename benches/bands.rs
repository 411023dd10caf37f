//! Criterion benchmarks of the posterior bands (issue 15): on the structured path, a step record
//! of n = 2000 and 1e6 random samples (q = 2), the factorisation and the std of the impulse and
//! step responses at 500 points; the DC gain's and 50 frequencies' covariance at n = 2000.
//! Targets: 500 points in <= 50 ms at n = 2000 and <= 5 s at n = 1e6.
//! Run: `cargo bench --bench bands`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::hint::black_box;

use ctkrs::posterior::bands::{Covariance, Query};
use ctkrs::input::Excitation;
use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::likelihood::Method;

#[path = "xorshift.rs"]
mod xorshift;

fn times(n: usize) -> Vec<f64> {
    let mut uniform = xorshift::uniform();
    let mut t: Vec<f64> = (0..n).map(|_| 10.0 * uniform()).collect();
    t.sort_by(f64::total_cmp);
    t
}

fn bands(c: &mut Criterion) {
    let mut g = c.benchmark_group("bands");
    g.sample_size(10);
    let step = Excitation::step(0.0, 1.0).unwrap();
    let impulse = Excitation::impulse(0.0, 1.0).unwrap();
    let at: Vec<f64> = (0..500).map(|i| 10.0 * i as f64 / 499.0).collect();
    for n in [2000, 1_000_000] {
        let t = times(n);
        let k = AnyKernel::from(StableSpline::new(2, 1.0).unwrap());
        let make = || Covariance::new(Method::Structured, k.clone(), 1.0, &t, &step, 1e-4, None, None).unwrap();
        g.bench_with_input(BenchmarkId::new("factor", n), &n, |b, _| b.iter(|| black_box(make())));
        let cov = make();
        for (name, e) in [("impulse_500", &impulse), ("step_500", &step)] {
            g.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| black_box(cov.variances(&Query::Output(e, &at)).unwrap()))
            });
        }
        if n == 2000 {
            let w: Vec<f64> = (0..50).map(|i| 10f64.powf(-2.0 + 4.0 * i as f64 / 49.0)).collect();
            g.bench_with_input(BenchmarkId::new("frequency_50", n), &n, |b, _| {
                b.iter(|| black_box(cov.variances(&Query::Frequency(&w)).unwrap()))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bands);
criterion_main!(benches);
