//! Criterion benchmarks: dense O build and likelihood (n = 500, 2000, 4000),
//! structured likelihood value and value+gradient (n = 1e4, 1e5, 1e6), q = 2, white and with the
//! coloured-noise (OU) term (issue 13: within 1.5x of white at n = 1e6); O of step
//! trains (m = 6, 50 switches at n = 1000): merged O(m) sums against the m^2 pairwise closed forms.
//! Run: `cargo bench --bench likelihood`; single-threaded figures with RAYON_NUM_THREADS=1.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::hint::black_box;

use ctkrs::input::Excitation;
use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::likelihood::{profiled, terms, terms_with, Method, Noise, Ou, Want};
use ctkrs::kernels::okernel::{output_kernel, output_kernel_pairwise};
use ctkrs::record::Record;
use ctkrs::scalar::Dual;

#[path = "xorshift.rs"]
mod xorshift;

/// Random non-uniform record of a first-order step response, span 10.
fn record(n: usize) -> Record {
    let mut uniform = xorshift::uniform();
    let t: Vec<f64> = (0..n).map(|_| 10.0 * uniform()).collect();
    let y: Vec<f64> = t.iter().map(|&t| 1.0 - (-t / 2.0f64).exp() + 0.01 * (uniform() - 0.5)).collect();
    Record::new(&t, &y, Excitation::step(0.0, 1.0).unwrap()).unwrap()
}

fn dense(c: &mut Criterion) {
    let mut g = c.benchmark_group("dense");
    g.sample_size(10);
    for n in [500, 2000, 4000] {
        let rec = record(n);
        let k = AnyKernel::from(StableSpline::new(2, 0.8).unwrap());
        g.bench_with_input(BenchmarkId::new("build_O", n), &rec, |b, rec| {
            b.iter(|| black_box(output_kernel(&k, &rec.input, &rec.t)))
        });
        g.bench_with_input(BenchmarkId::new("likelihood", n), &rec, |b, rec| {
            b.iter(|| black_box(terms(Method::Dense, &k, rec, Noise::Relative(1e-4), false).unwrap().quad))
        });
    }
    g.finish();
}

fn structured(c: &mut Criterion) {
    let mut g = c.benchmark_group("structured");
    g.sample_size(10);
    for n in [10_000, 100_000, 1_000_000] {
        let rec = record(n);
        g.bench_with_input(BenchmarkId::new("value", n), &rec, |b, rec| {
            let k = AnyKernel::from(StableSpline::new(2, 0.8).unwrap());
            b.iter(|| black_box(profiled(rec.len(), &terms(Method::Structured, &k, rec, Noise::Relative(1e-4), false).unwrap())))
        });
        g.bench_with_input(BenchmarkId::new("value_and_gradient", n), &rec, |b, rec| {
            let k = AnyKernel::from(StableSpline::new(2, Dual::<2>::var(0.8, 0, 0.8)).unwrap());
            let r = Dual::<2>::var(1e-4, 1, 1e-4);
            b.iter(|| black_box(profiled(rec.len(), &terms(Method::Structured, &k, rec, Noise::Relative(r), false).unwrap())))
        });
        g.bench_with_input(BenchmarkId::new("value_ou", n), &rec, |b, rec| {
            let k = AnyKernel::from(StableSpline::new(2, 0.8).unwrap());
            let ou = Some(Ou { var: Noise::Relative(1e-2), ell: 0.05 });
            b.iter(|| {
                let t = terms_with(Method::Structured, &k, rec, Noise::Relative(1e-4), ou, Want::default()).unwrap();
                black_box(profiled(rec.len(), &t))
            })
        });
        g.bench_with_input(BenchmarkId::new("value_and_gradient_ou", n), &rec, |b, rec| {
            let k = AnyKernel::from(StableSpline::new(2, Dual::<4>::var(0.8, 0, 0.8)).unwrap());
            let r = Dual::<4>::var(1e-4, 1, 1e-4);
            let ou = Some(Ou { var: Noise::Relative(Dual::<4>::var(1e-2, 2, 1e-2)), ell: Dual::<4>::var(0.05, 3, 0.05) });
            b.iter(|| {
                let t = terms_with(Method::Structured, &k, rec, Noise::Relative(r), ou, Want::default()).unwrap();
                black_box(profiled(rec.len(), &t))
            })
        });
    }
    g.finish();
}

fn step_trains(c: &mut Criterion) {
    let mut g = c.benchmark_group("step_train");
    g.sample_size(10);
    let rec = record(1000);
    let k = AnyKernel::from(StableSpline::new(2, 0.8).unwrap());
    for m in [6usize, 50] {
        let times: Vec<f64> = (0..m).map(|i| 9.0 * i as f64 / m as f64).collect();
        let w: Vec<f64> = (0..m).map(|i| if i % 2 == 0 { 1.0 } else { -0.7 }).collect();
        let e = Excitation::new(ctkrs::input::Kind::Step, times, w).unwrap();
        g.bench_with_input(BenchmarkId::new("build_O_merged", m), &e, |b, e| {
            b.iter(|| black_box(output_kernel(&k, e, &rec.t)))
        });
        g.bench_with_input(BenchmarkId::new("build_O_pairwise", m), &e, |b, e| {
            b.iter(|| black_box(output_kernel_pairwise(&k, e, &rec.t)))
        });
    }
    g.finish();
}

criterion_group!(benches, dense, structured, step_trains);
criterion_main!(benches);
