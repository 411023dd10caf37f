//! Criterion benchmarks of the lag-grid path (issue 14): the statistics pass (blocked QR of
//! [A y]) at n = 1e5 and 1e6 samples with 1e4 and 1e5 switches, and one likelihood evaluation
//! (value; value and gradient) at p ~ 300 knots, q = 2.
//! Run: `cargo bench --bench grid`; single-threaded figures with RAYON_NUM_THREADS=1.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::hint::black_box;

use ctkrs::likelihood::grid::{GridSpec, LagGrid, Stats};
use ctkrs::input::{Excitation, Kind};
use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::likelihood::{grid_terms, profiled, Noise};
use ctkrs::record::Record;
use ctkrs::scalar::Dual;

#[path = "xorshift.rs"]
mod xorshift;

/// n random non-uniform samples over [0, 100] of a first-order response to m alternating
/// level changes at random times.
fn record(n: usize, m: usize) -> Record {
    let mut uniform = xorshift::uniform();
    let mut t: Vec<f64> = (0..n).map(|_| 100.0 * uniform()).collect();
    t.sort_by(f64::total_cmp);
    let mut d: Vec<f64> = (0..m).map(|k| if k == 0 { 0.0 } else { 100.0 * uniform() }).collect();
    d.sort_by(f64::total_cmp);
    let du: Vec<f64> = (0..m).map(|k| if k == 0 { 1.0 } else if k % 2 == 0 { 2.0 } else { -2.0 }).collect();
    // y from a first-order lag, driven by the levels (exact ZOH recursion), plus noise
    let (mut x, mut now, mut level, mut k) = (0.0, 0.0, 0.0, 0);
    let y: Vec<f64> = t
        .iter()
        .map(|&ti| {
            while k < m && d[k] < ti {
                x = level + (x - level) * (-(d[k] - now)).exp();
                now = d[k];
                level += du[k];
                k += 1;
            }
            x = level + (x - level) * (-(ti - now)).exp();
            now = ti;
            x + 0.01 * (uniform() - 0.5)
        })
        .collect();
    Record::new(&t, &y, Excitation::new(Kind::Step, d, du).unwrap()).unwrap()
}

fn stats(c: &mut Criterion) {
    let mut g = c.benchmark_group("grid_stats");
    g.sample_size(10);
    for (n, m) in [(100_000, 10_000), (1_000_000, 100_000)] {
        let rec = record(n, m);
        let grid = GridSpec::default().build(&rec).unwrap();
        let id = format!("n={n},m={m},p={}", grid.p());
        g.bench_with_input(BenchmarkId::new("build", id), &rec, |b, rec| {
            b.iter(|| black_box(Stats::new(rec, &grid).unwrap().resid()))
        });
    }
    g.finish();
}

fn evaluation(c: &mut Criterion) {
    let mut g = c.benchmark_group("grid_eval");
    g.sample_size(20);
    let rec = record(100_000, 10_000);
    let grid = LagGrid::geometric(0.005, 64, 1.03, rec.span()).unwrap();
    let st = Stats::new(&rec, &grid).unwrap();
    let p = grid.p();
    let k = AnyKernel::from(StableSpline::new(2, 0.8).unwrap());
    g.bench_function(BenchmarkId::new("value", p), |b| {
        b.iter(|| black_box(profiled(rec.len(), &grid_terms(&k, &st, Noise::Relative(1e-4), false).unwrap().0)))
    });
    let kd = AnyKernel::from(StableSpline::new(2, Dual::<2>::var(0.8, 0, 0.8)).unwrap());
    let r = Dual::<2>::var(1e-4, 1, 1e-4);
    g.bench_function(BenchmarkId::new("value_gradient", p), |b| {
        b.iter(|| black_box(profiled(rec.len(), &grid_terms(&kd, &st, Noise::Relative(r), false).unwrap().0)))
    });
    g.finish();
}

criterion_group!(benches, stats, evaluation);
criterion_main!(benches);
