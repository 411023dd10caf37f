//! The structured likelihood's cost across time scales (issue 24, docs/method.md section 3.4):
//! one evaluation (value; value and gradient) for q = 1, 2, 3, white and OU noise, on records
//! whose beta x span runs from 1 to 1e4, beside a C-style reference loop that does one exp and
//! one transport per sample and state (the least any sweep of that rank can do). The cost should
//! not depend on beta x span.
//!
//! Run: `cargo bench --bench time_scale` (CTKRS_BENCH_N samples, default 1e6; best of
//! CTKRS_BENCH_REPS evaluations, default 5, in thread CPU time). A plain main, not criterion: the point is one
//! table of ratios across scales within one run, on a shared machine.

use std::hint::black_box;

use ctkrs::input::Excitation;
use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::likelihood::{profiled, terms_with, Method, Noise, Ou, Want};
use ctkrs::record::Record;
use ctkrs::scalar::Dual;

#[path = "xorshift.rs"]
mod xorshift;

const SPAN: f64 = 60.0;
const SCALES: [f64; 5] = [1.0, 10.0, 100.0, 1e3, 1e4];

fn env(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}

/// n random samples over [0, SPAN] of a first-order step response whose time constant is
/// the kernel's (2 / beta), with noise 1% of the step.
fn record(n: usize, beta: f64) -> Record {
    let mut uniform = xorshift::uniform();
    let t: Vec<f64> = (0..n).map(|_| SPAN * uniform()).collect();
    let y: Vec<f64> = t.iter().map(|&t| 1.0 - (-beta * t / 2.0).exp() + 0.01 * (uniform() - 0.5)).collect();
    Record::new(&t, &y, Excitation::step(0.0, 1.0).unwrap()).unwrap()
}

/// Best of `reps` CPU times of `f` on this thread, in seconds: time the scheduler gives other
/// jobs on a shared machine is not counted.
fn best(reps: usize, mut f: impl FnMut() -> f64) -> f64 {
    (0..reps)
        .map(|_| {
            let start = thread_cpu_time();
            black_box(f());
            thread_cpu_time() - start
        })
        .fold(f64::INFINITY, f64::min)
}

#[repr(C)]
struct Timespec {
    sec: i64,
    nsec: i64,
}

extern "C" {
    fn clock_gettime(clock: i32, tp: *mut Timespec) -> i32;
}

/// CLOCK_THREAD_CPUTIME_ID (Linux), in seconds.
fn thread_cpu_time() -> f64 {
    let mut ts = Timespec { sec: 0, nsec: 0 };
    // SAFETY: clock_gettime writes one timespec to a valid pointer.
    let rc = unsafe { clock_gettime(3, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
    ts.sec as f64 + 1e-9 * ts.nsec as f64
}

/// The C-style reference: per sample, one exp per state and the transport of a P-vector
/// (rates beta kappa_r as in the step sweep, plus 1 / ell for OU).
fn reference(t: &[f64], y: &[f64], rates: &[f64]) -> f64 {
    let mut f = [0.0f64; 8];
    let mut acc = 0.0;
    for i in 1..t.len() {
        let dt = t[i] - t[i - 1];
        for (fr, &c) in f.iter_mut().zip(rates) {
            *fr = (-c * dt).exp() * (*fr + y[i - 1]);
            acc += *fr;
        }
    }
    acc
}

fn main() {
    let n = env("CTKRS_BENCH_N", 1_000_000);
    let reps = env("CTKRS_BENCH_REPS", 5);
    println!("structured likelihood, n = {n}, span {SPAN}, best of {reps} (thread CPU time): ms per evaluation (ratio to the reference loop)");
    print!("{:<3} {:<5} {:<9}", "q", "noise", "what");
    for s in SCALES {
        print!(" | {:>17}", format!("beta span {s:e}"));
    }
    println!(" | worst/best | median/best (of the ms)");
    let ell = SPAN / 200.0;
    let records: Vec<Record> = SCALES.iter().map(|s| record(n, s / SPAN)).collect();
    for q in 1..=3usize {
        for ou in [false, true] {
            for grad in [false, true] {
                let mut times = Vec::new();
                let mut cells = Vec::new();
                for (s, rec) in SCALES.iter().zip(&records) {
                    let (beta, rec) = (s / SPAN, rec);
                    let mut rates: Vec<f64> = std::iter::once(0.0).chain((0..q).map(|h| beta * (2 * q - h - 1) as f64)).collect();
                    if ou {
                        rates.push(1.0 / ell);
                    }
                    let t_ref = best(reps, || reference(&rec.t, &rec.y, &rates));
                    let t_eval = match (grad, ou) {
                        (false, _) => {
                            let k = AnyKernel::from(StableSpline::new(q, beta).unwrap());
                            let o = ou.then_some(Ou { var: Noise::Relative(1e-2), ell });
                            best(reps, || profiled(n, &terms_with(Method::Structured, &k, rec, Noise::Relative(1e-4), o, Want::default()).unwrap()))
                        }
                        // Tangents as the optimiser seeds them: (ln beta, ln r), and (ln r_ou, ln ell) with OU.
                        (true, false) => {
                            let k = AnyKernel::from(StableSpline::new(q, Dual::<2>::var(beta, 0, beta)).unwrap());
                            let r = Noise::Relative(Dual::<2>::var(1e-4, 1, 1e-4));
                            best(reps, || profiled(n, &terms_with(Method::Structured, &k, rec, r, None, Want::default()).unwrap()).v)
                        }
                        (true, true) => {
                            let k = AnyKernel::from(StableSpline::new(q, Dual::<4>::var(beta, 0, beta)).unwrap());
                            let r = Noise::Relative(Dual::<4>::var(1e-4, 1, 1e-4));
                            let o = Some(Ou { var: Noise::Relative(Dual::<4>::var(1e-2, 2, 1e-2)), ell: Dual::<4>::var(ell, 3, ell) });
                            best(reps, || profiled(n, &terms_with(Method::Structured, &k, rec, r, o, Want::default()).unwrap()).v)
                        }
                    };
                    times.push(t_eval);
                    cells.push(format!("{:.1} ({:.1})", 1e3 * t_eval, t_eval / t_ref));
                }
                print!("{:<3} {:<5} {:<9}", q, if ou { "OU" } else { "white" }, if grad { "grad" } else { "value" });
                for c in &cells {
                    print!(" | {c:>17}");
                }
                times.sort_by(f64::total_cmp);
                let lo = times[0];
                println!(" | {:>10.2} | {:>11.2}", times[times.len() - 1] / lo, times[times.len() / 2] / lo);
            }
        }
    }
}
