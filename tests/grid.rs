//! The lag-grid path (issue 14) against the dense reference: exact when samples, switches and
//! knots share one uniform grid; tangents against finite differences; the blocked A'A against a
//! naively built A; thread-count independence; the default grid's error on the paper's G0.

use num_complex::Complex64 as C64;

use ctkrs::likelihood::grid::{self, GridSpec, LagGrid, Stats};
use ctkrs::input::{Excitation, Kind};
use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::likelihood::{profiled, terms, Method, Noise};
use ctkrs::search::{fit, Fit, Options};
use ctkrs::record::Record;
use ctkrs::posterior::response::Model;
use ctkrs::scalar::Dual;

fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

fn normal(s: &mut u64) -> f64 {
    let (u1, u2) = (lcg(s).max(1e-300), lcg(s));
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// The paper's G0 (section 4.1): DC gain 40, a real pole at 1 Hz, poles at 10 Hz (zeta 0.3),
/// zeros at 12 Hz (zeta 0.5). Its unit step response is 40 + sum_i c_i e^(p_i t), c_i the
/// residues of G(s)/s at the poles p_i.
fn g0_modes() -> [(C64, C64); 3] {
    let (w1, wp, wz) = (2.0 * std::f64::consts::PI, 20.0 * std::f64::consts::PI, 24.0 * std::f64::consts::PI);
    let zp = 0.3;
    let wd = wp * (1.0f64 - zp * zp).sqrt();
    let poles = [C64::new(-w1, 0.0), C64::new(-zp * wp, wd), C64::new(-zp * wp, -wd)];
    let gain = 40.0 * w1 * wp * wp / (wz * wz);
    let zeros = |s: C64| s * s + s * (2.0 * 0.5 * wz) + wz * wz;
    poles.map(|pi| {
        let den = poles.iter().filter(|&&pk| pk != pi).fold(pi, |d, &pk| d * (pi - pk));
        (pi, gain * zeros(pi) / den)
    })
}

/// Exact output of G0 to steps `du` at `d` (any order) at times `t` (ascending), O(n + m): each
/// mode's state is carried from event to event.
fn g0_output(t: &[f64], d: &[f64], du: &[f64]) -> Vec<f64> {
    let modes = g0_modes();
    let mut sw: Vec<(f64, f64)> = d.iter().copied().zip(du.iter().copied()).collect();
    sw.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut level, mut state, mut now, mut k) = (0.0, [C64::new(0.0, 0.0); 3], f64::NEG_INFINITY, 0);
    let advance = |to: f64, state: &mut [C64; 3], now: &mut f64| {
        if to > *now && now.is_finite() {
            for (x, (p, _)) in state.iter_mut().zip(&modes) {
                *x *= (*p * (to - *now)).exp();
            }
        }
        *now = to;
    };
    let mut out = Vec::with_capacity(t.len());
    for &ti in t {
        // switches strictly before ti act on it (the step response is 0 at lag 0)
        while k < sw.len() && sw[k].0 < ti {
            advance(sw[k].0, &mut state, &mut now);
            level += sw[k].1;
            for (x, (_, c)) in state.iter_mut().zip(&modes) {
                *x += c * sw[k].1;
            }
            k += 1;
        }
        advance(ti, &mut state, &mut now);
        out.push(40.0 * level + state.iter().map(|x| x.re).sum::<f64>());
    }
    out
}

/// Output of G0 to steps `du` at `d` (t ascending), plus white noise of `noise` x peak.
fn g0_record(s: &mut u64, t: &[f64], d: &[f64], du: &[f64], noise: f64) -> (Record, Vec<f64>) {
    let y0 = g0_output(t, d, du);
    let peak = y0.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let y: Vec<f64> = y0.iter().map(|v| v + noise * peak * normal(s)).collect();
    let e = Excitation::new(Kind::Step, d.to_vec(), du.to_vec()).unwrap();
    (Record::new(t, &y, e).unwrap(), y0)
}

#[test]
fn g0_output_is_the_superposed_step_response() {
    // S(0+) = 0 (strictly proper), S(inf) = 40, and the recursion is the superposition of
    // shifted step responses
    let modes = g0_modes();
    let step = |t: f64| if t > 0.0 { 40.0 + modes.iter().map(|(p, c)| (c * (p * t).exp()).re).sum::<f64>() } else { 0.0 };
    assert!(step(1e-9).abs() < 1e-6, "S(0+) = {}", step(1e-9)); // strictly proper
    assert!((step(20.0) - 40.0).abs() < 1e-9);
    let t: Vec<f64> = (0..500).map(|i| 0.013 * i as f64).collect();
    let (d, du) = ([0.5, 3.0, 1.1], [1.25, -1.75, 0.4]);
    let y = g0_output(&t, &d, &du);
    for (ti, yi) in t.iter().zip(&y) {
        let r: f64 = d.iter().zip(&du).map(|(dk, wk)| wk * step(ti - dk)).sum();
        assert!((yi - r).abs() <= 1e-9 * 40.0, "t={ti}: {yi} vs {r}");
    }
}

/// Samples and switches on multiples of `step`: a random subset of the sample grid, switches
/// of alternating sign at random grid points, the first at 0.
fn on_grid(s: &mut u64, step: f64, cells: usize, n: usize, m: usize) -> Record {
    let mut idx: Vec<usize> = (0..n)
        .map(|_| 1 + (lcg(s) * cells as f64) as usize % cells)
        .collect();
    idx.sort();
    let t: Vec<f64> = idx.iter().map(|&i| i as f64 * step).collect();
    let mut d: Vec<f64> = (0..m)
        .map(|k| {
            if k == 0 {
                0.0
            } else {
                ((lcg(s) * cells as f64) as usize) as f64 * step
            }
        })
        .collect();
    d.sort_by(f64::total_cmp);
    let du: Vec<f64> = (0..m)
        .map(|k| if k % 2 == 0 { 1.0 } else { -1.0 } * (0.3 + lcg(s)))
        .collect();
    g0_record(s, &t, &d, &du, 0.02).0
}

fn uniform_knots(step: f64, cells: usize) -> LagGrid {
    LagGrid::new((0..=cells).map(|j| j as f64 * step).collect()).unwrap()
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

#[test]
fn exact_on_a_shared_uniform_grid() {
    let mut s = 3u64;
    let (step, cells) = (0.05, 200);
    let rec = on_grid(&mut s, step, cells, 160, 9);
    let span_cells = (rec.span() / step).round() as usize;
    // fewer samples than knots (R singular); knots beyond the span (zero columns of A)
    assert!(rec.len() < span_cells);
    for extra in [0usize, 40] {
        let st = Stats::new(&rec, &uniform_knots(step, span_cells + extra)).unwrap();
        for q in 1..=3 {
            for &beta in &[0.5, 3.0, 20.0] {
                let k = AnyKernel::from(StableSpline::new(q, beta).unwrap());
                // down to r = 1e-5: below it cond(O1 + rho I) ~ n / r makes the dense
                // reference itself uncertain at 1e-9. The profiled cost l_p is held to 1e-9
                // everywhere.
                for noise in [
                    Noise::Rho(1e-3),
                    Noise::Relative(1e-3),
                    Noise::Relative(1e-5),
                ] {
                    let d = terms(Method::Dense, &k, &rec, noise, false).unwrap();
                    let (g, _) = grid::terms(&k, &st, noise, false).unwrap();
                    // Q at r = 1e-5 (up to 2e13 here, far from any optimum) carries the
                    // normal equations' cond(A)^2: measured 1e-9 at worst, 2e-12 at r = 1e-3
                    let tol_q = if matches!(noise, Noise::Relative(r) if r < 1e-4) { 1e-8 } else { 1e-9 };
                    assert!(
                        rel(g.quad, d.quad) < tol_q,
                        "q={q} beta={beta} {noise:?}: Q {} vs {}",
                        g.quad,
                        d.quad
                    );
                    assert!(
                        rel(g.logdet, d.logdet) < 1e-9,
                        "q={q} beta={beta} {noise:?}: logdet {} vs {}",
                        g.logdet,
                        d.logdet
                    );
                    let (lg, ld) = (profiled(rec.len(), &g), profiled(rec.len(), &d));
                    assert!(rel(lg, ld) < 1e-9, "q={q} beta={beta}: l_p {lg} vs {ld}");
                }
            }
        }
    }
}

#[test]
fn exact_tangents_match_the_dense_path() {
    let mut s = 5u64;
    let (step, cells) = (0.05, 200);
    let rec = on_grid(&mut s, step, cells, 120, 6);
    let st = Stats::new(
        &rec,
        &uniform_knots(step, (rec.span() / step).round() as usize),
    )
    .unwrap();
    for q in 1..=3 {
        let beta = Dual::<2>::var(2.0, 0, 2.0);
        let r = Dual::<2>::var(1e-4, 1, 1e-4);
        let k = AnyKernel::from(StableSpline::new(q, beta).unwrap());
        let d = profiled(
            rec.len(),
            &terms(Method::Dense, &k, &rec, Noise::Relative(r), false).unwrap(),
        );
        let g = profiled(
            rec.len(),
            &grid::terms(&k, &st, Noise::Relative(r), false).unwrap().0,
        );
        for i in 0..2 {
            assert!(
                (g.d[i] - d.d[i]).abs() <= 1e-7 * (1.0 + d.d[i].abs()),
                "q={q} tangent {i}: {} vs {}",
                g.d[i],
                d.d[i]
            );
        }
    }
}

#[test]
fn exact_posterior_predictions_and_impulse_response() {
    let mut s = 9u64;
    let (step, cells) = (0.05, 200);
    let rec = on_grid(&mut s, step, cells, 150, 7);
    let grid_ = uniform_knots(step, (rec.span() / step).round() as usize);
    let st = Stats::new(&rec, &grid_).unwrap();
    for q in 1..=3 {
        let (beta, rho) = (2.5, 1e-3);
        let k = AnyKernel::from(StableSpline::new(q, beta).unwrap());
        let d = terms(Method::Dense, &k, &rec, Noise::Rho(rho), true).unwrap();
        let lam = d.quad / rec.len() as f64;
        let c: Vec<f64> = d.alpha.unwrap().iter().map(|a| a / lam).collect();
        let dense = Model::new(AnyKernel::from(StableSpline::new(q, beta).unwrap()), lam, &rec.t, &rec.input, &c).unwrap();
        let post = grid::posterior(&k, &st, rho).unwrap();
        // E[g(tau) | y] = sum_j w_j K1(tau, k_j): the model of a unit step at 0 sampled at the knots.
        let unit = Excitation::step(0.0, 1.0).unwrap();
        let cw: Vec<f64> = post.w.iter().map(|w| w / lam).collect();
        let on_knots = Model::new(AnyKernel::from(StableSpline::new(q, beta).unwrap()), lam, &grid_.knots()[1..], &unit, &cw).unwrap();
        let tau: Vec<f64> = (0..80).map(|i| 0.013 * i as f64).collect();
        let (gd, gg) = (
            dense.impulse_response(&tau).unwrap(),
            on_knots.impulse_response(&tau).unwrap(),
        );
        let peak = gd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for i in 0..tau.len() {
            assert!(
                (gd[i] - gg[i]).abs() <= 1e-9 * peak,
                "q={q} g({}) {} vs {}",
                tau[i],
                gg[i],
                gd[i]
            );
        }
        assert!(
            rel(on_knots.dc_gain().unwrap(), dense.dc_gain().unwrap()) < 1e-9,
            "q={q} DC gain"
        );
        // A new staircase on the same grid, lags within the horizon, times in any order.
        let v = Excitation::new(
            Kind::Step,
            vec![0.5, 1.0, 3.35, 6.0],
            vec![-1.0, 2.0, 0.5, -0.7],
        )
        .unwrap();
        let at: Vec<f64> = (0..60)
            .map(|i| 0.5 + ((i * 37) % 160) as f64 * step)
            .collect();
        let (pd, pg) = (
            dense.predict(&v, &at).unwrap(),
            grid::predict(&grid_, &post, &v, &at).unwrap(),
        );
        let peak = pd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for i in 0..at.len() {
            assert!(
                (pd[i] - pg[i]).abs() <= 1e-9 * peak,
                "q={q} y({}) {} vs {}",
                at[i],
                pg[i],
                pd[i]
            );
        }
    }
}

/// Finite differences of the profiled cost in (ln beta, ln r) on a non-uniform record and
/// the default (interpolating) grid.
#[test]
fn gradient_matches_central_differences() {
    let mut s = 17u64;
    let mut t: Vec<f64> = (0..3000).map(|_| 10.0 * lcg(&mut s)).collect();
    t.sort_by(f64::total_cmp);
    let d: Vec<f64> = (0..40)
        .map(|k| 0.2 + 9.0 * k as f64 / 40.0 + 0.1 * lcg(&mut s))
        .collect();
    let du: Vec<f64> = (0..40)
        .map(|k| if k % 2 == 0 { 1.0 } else { -1.0 } * (0.5 + lcg(&mut s)))
        .collect();
    let (rec, _) = g0_record(&mut s, &t, &d, &du, 0.02);
    let st = Stats::new(&rec, &GridSpec::default().build(&rec).unwrap()).unwrap();
    let cost = |q: usize, lb: f64, lr: f64| -> f64 {
        let k = AnyKernel::from(StableSpline::new(q, lb.exp()).unwrap());
        profiled(
            rec.len(),
            &grid::terms(&k, &st, Noise::Relative(lr.exp()), false)
                .unwrap()
                .0,
        )
    };
    for q in 1..=3 {
        for &(lb, lr) in &[(0.5f64, -9.0f64), (2.0, -5.0), (3.5, -12.0)] {
            let k = AnyKernel::from(StableSpline::new(q, Dual::<2>::var(lb.exp(), 0, lb.exp())).unwrap());
            let noise = Noise::Relative(Dual::<2>::var(lr.exp(), 1, lr.exp()));
            let l = profiled(rec.len(), &grid::terms(&k, &st, noise, false).unwrap().0);
            // Dual divides as a * (1/b): 1-ulp differences in K2, amplified by cond(M)
            assert!(
                rel(l.v, cost(q, lb, lr)) < 1e-9,
                "q={q} ({lb},{lr}): {} vs {}",
                l.v,
                cost(q, lb, lr)
            );
            // the cost carries ~1e-12 relative noise (condition of M): a step that FD noise
            // does not dominate, truncation h^2 f''' / 6 ~ 1e-6 relative
            let h = 1e-3;
            let fd = [
                (cost(q, lb + h, lr) - cost(q, lb - h, lr)) / (2.0 * h),
                (cost(q, lb, lr + h) - cost(q, lb, lr - h)) / (2.0 * h),
            ];
            for i in 0..2 {
                assert!(
                    (l.d[i] - fd[i]).abs() <= 2e-5 * (1.0 + fd[i].abs()),
                    "q={q} ({lb},{lr}) {i}: {} vs {}",
                    l.d[i],
                    fd[i]
                );
            }
        }
    }
}

/// Linear-interpolation weights of one lag, written directly (hat functions), for a naive A.
fn hat_row(knots: &[f64], a: f64, w: f64, row: &mut [f64]) {
    let p = knots.len() - 1;
    if a <= 0.0 {
        return;
    }
    if a >= knots[p] {
        row[p - 1] += w;
        return;
    }
    let j = knots.iter().rposition(|&k| k <= a).unwrap();
    let f = (a - knots[j]) / (knots[j + 1] - knots[j]);
    row[j] += w * f;
    if j > 0 {
        row[j - 1] += w * (1.0 - f);
    }
}

#[test]
fn blocked_gram_matches_naive_design() {
    let mut s = 23u64;
    let n = 10_000; // three row blocks
    let mut t: Vec<f64> = (0..n).map(|_| 0.01 + 50.0 * lcg(&mut s)).collect();
    t.sort_by(f64::total_cmp);
    t[7] = t[6]; // a repeated time
    let m = 300;
    let d: Vec<f64> = (0..m).map(|_| 45.0 * lcg(&mut s)).collect();
    let du: Vec<f64> = (0..m).map(|_| lcg(&mut s) - 0.5).collect();
    let y: Vec<f64> = (0..n).map(|_| normal(&mut s)).collect();
    let rec = Record::new(
        &t,
        &y,
        Excitation::new(Kind::Step, d.clone(), du.clone()).unwrap(),
    )
    .unwrap();
    let g = LagGrid::geometric(0.05, 20, 1.06, rec.span()).unwrap();
    let st = Stats::new(&rec, &g).unwrap();
    let p = g.p();
    let mut a = vec![vec![0.0; p]; rec.len()];
    for (i, &ti) in rec.t.iter().enumerate() {
        for (dk, wk) in d.iter().zip(&du) {
            hat_row(g.knots(), ti - dk, *wk, &mut a[i]);
        }
    }
    let design = grid::design(&rec.input, &g, &rec.t).unwrap();
    for i in 0..rec.len() {
        for j in 0..p {
            assert!(
                (design[(i, j)] - a[i][j]).abs() <= 1e-12 * (1.0 + a[i][j].abs()),
                "A[{i},{j}]"
            );
        }
    }
    // R'R = A'A, R'z = A'y, z'z + resid = y'y
    let r = st.r();
    let mut big = 0.0f64;
    for j in 0..p {
        for l in 0..p {
            let v: f64 = (0..rec.len()).map(|i| a[i][j] * a[i][l]).sum();
            let rr: f64 = (0..st.rank).map(|i| r[(i, j)] * r[(i, l)]).sum();
            big = big.max(v.abs());
            assert!(
                (rr - v).abs() <= 1e-10 * (1.0 + v.abs()),
                "A'A[{j},{l}] {rr} vs {v}"
            );
        }
        let v: f64 = (0..rec.len()).map(|i| a[i][j] * rec.y[i]).sum();
        let rz: f64 = (0..st.rank).map(|i| r[(i, j)] * st.z()[i]).sum();
        assert!(
            (rz - v).abs() <= 1e-10 * (1.0 + v.abs()),
            "A'y[{j}] {rz} vs {v}"
        );
    }
    assert!(big > 1.0);
    let yy: f64 = rec.y.iter().map(|v| v * v).sum();
    assert!(rel(st.z().iter().map(|v| v * v).sum::<f64>() + st.resid(), yy) < 1e-12);
    assert!(st.resid() > 0.5 * yy); // y is noise: most of it is outside range(A)
}

#[test]
fn result_does_not_depend_on_the_thread_count() {
    let mut s = 29u64;
    let n = 300_000; // two rounds of tasks
    let mut t: Vec<f64> = (0..n).map(|_| 20.0 * lcg(&mut s)).collect();
    t.sort_by(f64::total_cmp);
    let d: Vec<f64> = (0..2000).map(|k| k as f64 * 0.01).collect();
    let du: Vec<f64> = (0..2000)
        .map(|k| if k % 2 == 0 { 1.0 } else { -1.0 })
        .collect();
    let (rec, _) = g0_record(&mut s, &t, &d, &du, 0.02);
    let g = GridSpec::default().build(&rec).unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let st = Stats::new(&rec, &g).unwrap();
            let k = AnyKernel::from(StableSpline::new(2, Dual::<2>::var(3.0, 0, 3.0)).unwrap());
            let tm = grid::terms(
                &k,
                &st,
                Noise::Relative(Dual::<2>::var(1e-5, 1, 1e-5)),
                false,
            )
            .unwrap()
            .0;
            (st, tm.quad, tm.logdet)
        })
    };
    let (g1, q1, l1) = run(1);
    let (g2, q2, l2) = run(2);
    assert_eq!(g1.r(), g2.r());
    assert_eq!(g1.z(), g2.z());
    assert_eq!(g1.resid().to_bits(), g2.resid().to_bits());
    assert_eq!(q1, q2);
    assert_eq!(l1, l2);
}

/// Issue 14's measurement: the default grid on the paper's multi-step scenario (G0, the
/// four-level staircase of tests/test_identify.py, 1000 samples on [0, 10] s, 2 % noise),
/// uniform and random samples, against the exact dense likelihood at hyperparameters near the
/// dense optimum of each order (search::fit, method dense, on these records: q = 1 at
/// beta ~ 11, r ~ 5e-3; q = 2 at 4.0, 3e-3; q = 3 at 2.5, 2e-3), and at two points off it.
#[test]
fn default_grid_error_on_the_paper_multistep_scenario() {
    let d = [0.5, 3.0, 5.5, 8.0];
    let du = [1.25, -1.75, 1.25, -0.5];
    for uniform in [true, false] {
        let mut s = 31u64;
        let mut t: Vec<f64> = (0..1000)
            .map(|i| {
                if uniform {
                    10.0 * i as f64 / 999.0
                } else {
                    10.0 * lcg(&mut s)
                }
            })
            .collect();
        t.sort_by(f64::total_cmp);
        let (rec, _) = g0_record(&mut s, &t, &d, &du, 0.02);
        let g = GridSpec::default().build(&rec).unwrap();
        let st = Stats::new(&rec, &g).unwrap();
        for &(q, beta, r, tol) in &[
            (1, 11.0, 5e-3, 0.2),
            (2, 4.0, 3e-3, 0.2),
            (3, 2.5, 2e-3, 0.2),
            (2, 4.0, 3e-4, 0.2),
            (2, 12.0, 3e-3, 1.0),
        ] {
            {
                let k = AnyKernel::from(StableSpline::new(q, beta).unwrap());
                let ld = profiled(
                    rec.len(),
                    &terms(Method::Dense, &k, &rec, Noise::Relative(r), false).unwrap(),
                );
                let lg = profiled(
                    rec.len(),
                    &grid::terms(&k, &st, Noise::Relative(r), false).unwrap().0,
                );
                println!(
                    "uniform={uniform} p={} q={q} beta={beta} r={r:e}: l_p dense {ld:.3}, grid {lg:.3}, error {:.4} nats",
                    g.p(),
                    lg - ld
                );
                assert!((lg - ld).abs() < tol, "error {} nats", lg - ld);
            }
        }
    }
}

fn fit_index(y: &[f64], truth: &[f64]) -> f64 {
    let mean = truth.iter().sum::<f64>() / truth.len() as f64;
    let num: f64 = y.iter().zip(truth).map(|(a, b)| (a - b) * (a - b)).sum();
    let den: f64 = truth.iter().map(|b| (b - mean) * (b - mean)).sum();
    100.0 * (1.0 - (num / den).sqrt())
}

/// The identified model as `response::Model` sees it, on either path.
fn model<'a>(f: &'a Fit, support: &'a (Vec<f64>, Excitation)) -> Model<'a> {
    Model::new(AnyKernel::from(StableSpline::new(f.q, f.beta).unwrap()), f.lam, &support.0, &support.1, &f.c).unwrap()
}

/// Issue 14 acceptance on the paper's multi-step scenario: the grid fit against the dense fit
/// (same record, orders 1-3): cost, FIT of the impulse responses and of the predictions, DC gain.
#[test]
fn grid_fit_matches_dense_fit_on_the_multistep_scenario() {
    let mut s = 6u64;
    let t: Vec<f64> = (0..1000).map(|i| 10.0 * i as f64 / 999.0).collect();
    let (d, du) = ([0.5, 3.0, 5.5, 8.0], [1.25, -1.75, 1.25, -0.5]);
    let (rec, y0) = g0_record(&mut s, &t, &d, &du, 0.02);
    let fd = fit(&rec, &Options::new(vec![1, 2, 3], Method::Dense)).unwrap();
    let fg = fit(&rec, &Options::new(vec![1, 2, 3], Method::Grid)).unwrap();
    assert_eq!(fg.method, Method::Grid);
    let (sd, sg) = (fd.model_support(&rec).unwrap(), fg.model_support(&rec).unwrap());
    let (md, mg) = (model(&fd, &sd), model(&fg, &sg));
    let tau: Vec<f64> = (0..2000).map(|i| 0.005 * i as f64).collect();
    let (gd, gg) = (md.impulse_response(&tau).unwrap(), mg.impulse_response(&tau).unwrap());
    let live: Vec<usize> = (0..rec.len()).collect();
    let pd = md.predict(&rec.input, &rec.t).unwrap();
    let pg = fg.grid.as_ref().unwrap().predict(&rec.input, &rec.t).unwrap();
    let truth: Vec<f64> = live.iter().map(|&i| y0[i + (t.len() - rec.len())]).collect();
    let (fit_d, fit_g) = (fit_index(&pd, &truth), fit_index(&pg, &truth));
    let (dc_d, dc_g) = (md.dc_gain().unwrap(), mg.dc_gain().unwrap());
    println!(
        "dense q={} cost {:.3} FIT {fit_d:.3} DC {dc_d:.4}; grid q={} p={} cost {:.3} FIT {fit_g:.3} DC {dc_g:.4}; g FIT {:.3}",
        fd.q,
        fd.neg_log_likelihood,
        fg.q,
        fg.grid.as_ref().unwrap().grid.p(),
        fg.neg_log_likelihood,
        fit_index(&gg, &gd)
    );
    assert!((fg.neg_log_likelihood - fd.neg_log_likelihood).abs() < 0.5);
    assert!((fit_g - fit_d).abs() < 0.3, "FIT {fit_g} vs {fit_d}");
    assert!(fit_d > 97.0);
    assert!(fit_index(&gg, &gd) > 99.0, "impulse responses differ");
    assert!(rel(dc_g, dc_d) < 0.005, "DC gain {dc_g} vs {dc_d}");
    assert!(rel(dc_g, 40.0) < 0.02);
    // the posterior step response at the knots is the knot model's own step response
    let gf = fg.grid.as_ref().unwrap();
    let at: Vec<f64> = gf.grid.knots()[1..].to_vec();
    let unit = Excitation::step(0.0, 1.0).unwrap();
    let sm = mg.predict(&unit, &at).unwrap();
    for (a, b) in sm.iter().zip(&gf.posterior.s_hat) {
        assert!((a - b).abs() <= 1e-9 * 40.0, "{a} vs {b}");
    }
}

/// G0 under a PRBS (clock 0.02 s, a level change with probability 1/2 per tick, levels +-1) at n
/// random non-uniform samples over 100 s, 2 % noise: the times, the record and its noise-free output.
fn prbs_g0(seed: u64, n: usize) -> (Vec<f64>, Record, Vec<f64>) {
    let mut s = seed;
    let mut t: Vec<f64> = (0..n).map(|_| 100.0 * lcg(&mut s)).collect();
    t.sort_by(f64::total_cmp);
    let (mut d, mut du, mut level) = (vec![0.0], vec![1.0], 1.0);
    for k in 1..5000 {
        if lcg(&mut s) < 0.5 {
            d.push(0.02 * k as f64);
            du.push(-2.0 * level);
            level = -level;
        }
    }
    let (rec, y0) = g0_record(&mut s, &t, &d, &du, 0.02);
    (t, rec, y0)
}

/// Issue 14 acceptance and timing: G0 under a PRBS, 1e5 random non-uniform samples over 100 s,
/// 2 % noise: FIT >= 99 % against the noise-free output, DC gain within 1 %.
#[test]
fn prbs_of_1e5_samples() {
    let (t, rec, y0) = prbs_g0(41, 100_000);
    let start = std::time::Instant::now();
    let f = fit(&rec, &Options::new(vec![1, 2, 3], Method::Grid)).unwrap();
    let wall = start.elapsed().as_secs_f64();
    let gf = f.grid.as_ref().unwrap();
    let skip = t.len() - rec.len();
    let pg = gf.predict(&rec.input, &rec.t).unwrap();
    let fit_y = fit_index(&pg, &y0[skip..]);
    let support = f.model_support(&rec).unwrap();
    let dc = model(&f, &support).dc_gain().unwrap();
    println!(
        "PRBS n={} m={} p={}: fit wall {wall:.2} s, q={} FIT {fit_y:.3} DC {dc:.4}",
        rec.len(),
        rec.input.len(),
        gf.grid.p(),
        f.q
    );
    assert!(fit_y >= 99.0, "FIT {fit_y}");
    assert!(rel(dc, 40.0) < 0.01, "DC gain {dc}");
}

/// A long record's search on the lag grid runs first on a subsample with coarser lag grids
/// (search::COARSE_KNOTS), then once per order on the record from there: the same optimum as the
/// search on the record's statistics alone (`subsample` above n), every order to the optimiser's
/// tolerance, at fewer evaluations on the record.
#[test]
fn a_long_records_two_stage_grid_search_reaches_the_one_stage_optimum() {
    let (_, rec, _) = prbs_g0(43, 3 * ctkrs::search::COARSE_SAMPLES);
    let opts = Options::new(vec![1, 2, 3], Method::Grid);
    let two = fit(&rec, &opts).unwrap();
    let mut one_stage = opts.clone();
    one_stage.subsample = Some(usize::MAX);
    let one = fit(&rec, &one_stage).unwrap();
    assert_eq!(two.q, one.q);
    for (a, b) in two.per_order.iter().zip(&one.per_order) {
        assert_eq!(a.q, b.q);
        assert!((a.cost - b.cost).abs() < 0.05, "q = {}: -2 log L {} (two stages) against {} (one)", a.q, a.cost, b.cost);
        assert!(rel(a.beta, b.beta) < 0.01, "q = {}: beta {} against {}", a.q, a.beta, b.beta);
    }
    let evaluations = |f: &Fit| f.per_order.iter().map(|o| o.evaluations).sum::<usize>();
    assert!(evaluations(&two) < evaluations(&one), "{} evaluations on the record against {}", evaluations(&two), evaluations(&one));
}

/// The `auto` threshold (likelihood::AUTO_GRID_FROM): identify times on both paths and the
/// grid's cost and FIT differences, for the paper's staircase and a 40-switch train.
/// Run: `cargo test --release --test grid auto_threshold -- --ignored --nocapture`.
#[test]
#[ignore]
fn auto_threshold_timing() {
    let d4 = vec![0.5, 3.0, 5.5, 8.0];
    let du4 = vec![1.25, -1.75, 1.25, -0.5];
    let d40: Vec<f64> = (0..40).map(|k| 0.5 + 0.23 * k as f64).collect();
    let du40: Vec<f64> = (0..40).map(|k| if k % 2 == 0 { 1.0 } else { -1.0 }).collect();
    for (name, d, du) in [("staircase", &d4, &du4), ("40 switches", &d40, &du40)] {
        for n in [50, 100, 200, 400, 800] {
            let mut s = 5u64;
            let mut t: Vec<f64> = (0..n).map(|_| 10.0 * lcg(&mut s)).collect();
            t.sort_by(f64::total_cmp);
            let (rec, y0) = g0_record(&mut s, &t, d, du, 0.02);
            let truth = &y0[t.len() - rec.len()..];
            let mut out = Vec::new();
            for method in [Method::Dense, Method::Grid] {
                let start = std::time::Instant::now();
                let f = fit(&rec, &Options::new(vec![1, 2, 3], method)).unwrap();
                let wall = start.elapsed().as_secs_f64();
                let support = f.model_support(&rec).unwrap();
                let y = model(&f, &support).predict(&rec.input, &rec.t).unwrap();
                out.push((wall, f.neg_log_likelihood, fit_index(&y, truth)));
            }
            println!(
                "{name} n={n}: dense {:.3} s, grid {:.3} s; cost grid - dense {:+.3} nats; FIT dense {:.3} grid {:.3}",
                out[0].0, out[1].0, out[1].1 - out[0].1, out[0].2, out[1].2
            );
        }
    }
}

#[test]
fn bad_input_is_refused_with_a_message() {
    let input_err = |r: ctkrs::Result<LagGrid>| match r {
        Err(ctkrs::Error::Input(m)) => m,
        other => panic!("expected an input error, got {other:?}"),
    };
    assert!(input_err(LagGrid::new(vec![0.1, 0.2])).contains("start at 0"));
    assert!(input_err(LagGrid::new(vec![0.0, 0.2, 0.2])).contains("strictly increasing"));
    assert!(input_err(LagGrid::new(vec![0.0, f64::NAN])).contains("finite"));
    assert!(input_err(LagGrid::geometric(0.0, 4, 1.1, 1.0)).contains("positive"));
    assert!(input_err(LagGrid::geometric(0.1, 4, 0.9, 1.0)).contains(">= 1"));
    assert!(input_err(LagGrid::geometric(1e-9, 4, 1.0, 1.0)).contains("more than"));
    // explicit knots in a GridSpec are used as given (the other fields unused), and checked
    let t: Vec<f64> = (1..300).map(|i| 0.01 * i as f64).collect();
    let y: Vec<f64> = t.iter().map(|x| x.sin()).collect();
    let rec = Record::new(&t, &y, Excitation::step(0.0, 1.0).unwrap()).unwrap();
    let knots = vec![0.0, 0.05, 0.3, 1.7];
    let spec = GridSpec { knots: Some(knots.clone()), h0: Some(0.5), ..GridSpec::default() };
    assert_eq!(spec.build(&rec).unwrap().knots(), &knots[..]);
    assert!(input_err(GridSpec { knots: Some(vec![0.0, 0.3, 0.2]), ..GridSpec::default() }.build(&rec)).contains("strictly increasing"));
    let t: Vec<f64> = (1..300).map(|i| 0.01 * i as f64).collect();
    let y: Vec<f64> = t.iter().map(|x| x.sin()).collect();
    let imp = Record::new(&t, &y, Excitation::impulse(0.0, 1.0).unwrap()).unwrap();
    for r in [Method::parse("grid", imp.len(), &imp).map(|_| ()), Stats::new(&imp, &uniform_knots(0.01, 10)).map(|_| ())] {
        match r {
            Err(ctkrs::Error::Input(m)) => assert!(m.contains("method \"grid\" needs a step"), "{m}"),
            other => panic!("impulse input accepted: {other:?}"),
        }
    }
    // auto: a single step stays structured; a step train goes to the grid from 200 samples when
    // it has AUTO_GRID_SWITCHES switches or a grid of at most n / 2 knots
    let d12: Vec<f64> = (0..12).map(|k| 0.2 * k as f64).collect();
    let train = Excitation::new(Kind::Step, d12, vec![1.0; 12]).unwrap();
    let stair = Record::new(&t, &y, train).unwrap();
    assert_eq!(Method::parse("auto", stair.len(), &stair).unwrap(), Method::Grid);
    let short = Record::new(&t[..150], &y[..150], stair.input.clone()).unwrap();
    assert_eq!(Method::parse("auto", short.len(), &short).unwrap(), Method::Dense);
    let two = Excitation::new(Kind::Step, vec![0.0, 1.0], vec![1.0, -0.5]).unwrap();
    // on the 0.01 lattice: the exact grid has 298 knots for 299 samples
    let lattice = Record::new(&t, &y, two.clone()).unwrap();
    assert_eq!(Method::parse("auto", lattice.len(), &lattice).unwrap(), Method::Dense);
    let mut s = 3u64;
    let mut tr: Vec<f64> = (0..1000).map(|_| 3.0 * lcg(&mut s)).collect();
    tr.sort_by(f64::total_cmp);
    let yr: Vec<f64> = tr.iter().map(|x| x.sin()).collect();
    let random = Record::new(&tr, &yr, two).unwrap();
    assert_eq!(Method::parse("auto", random.len(), &random).unwrap(), Method::Grid);
    let step = Record::new(&t, &y, Excitation::step(0.0, 1.0).unwrap()).unwrap();
    assert_eq!(Method::parse("auto", step.len(), &step).unwrap(), Method::Structured);
    let g = uniform_knots(0.01, 10);
    let post = |p: usize| grid::Posterior { w: vec![1.0; p], s_hat: vec![1.0; p], tail_c0: 0.0, tail_c: vec![], tail_rate: vec![] };
    assert!(matches!(grid::predict(&g, &post(3), &stair.input, &t), Err(ctkrs::Error::Input(_))));
    assert!(matches!(grid::predict(&g, &post(10), &stair.input, &[f64::NAN]), Err(ctkrs::Error::Input(_))));
    // the dense path's size refusal sends step trains to the grid
    let n = ctkrs::likelihood::dense::DENSE_MAX_SAMPLES + 1;
    match ctkrs::likelihood::dense::check_size(n, &stair.input) {
        Err(ctkrs::Error::TooLarge(m)) => assert!(m.contains("method \"grid\""), "{m}"),
        other => panic!("{other:?}"),
    }
}

/// Issue 14 acceptance on DaISy 99-001 (python/ctkrs/data, as examples/daisy_heating.py):
/// identify on t <= 1000 s, predict t > 1000 s from the whole input (lags beyond the horizon:
/// the exact posterior tail); the grid against the dense path: validation FIT (>= 79 %, within
/// 0.3 points), DC gain, cost.
#[test]
fn daisy_validation_matches_the_dense_path() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/python/ctkrs/data/daisy_heating/heating_system.dat");
    let text = std::fs::read_to_string(path).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('%') && !l.starts_with('#'))
        .map(|l| l.split_whitespace().map(|x| x.parse().unwrap()).collect())
        .collect();
    let (t, u, y): (Vec<f64>, Vec<f64>, Vec<f64>) =
        (rows.iter().map(|r| r[0]).collect(), rows.iter().map(|r| r[1]).collect(), rows.iter().map(|r| r[2]).collect());
    // level changes (6 V before t = 0), baseline y(0): the Python layer's "auto"
    let (mut d, mut du, mut level) = (Vec::new(), Vec::new(), 6.0);
    for (ti, ui) in t.iter().zip(&u) {
        if *ui != level {
            d.push(*ti);
            du.push(ui - level);
            level = *ui;
        }
    }
    let base = y[0];
    let split = 1000.0;
    let early: Vec<usize> = (0..d.len()).filter(|&k| d[k] < split).collect();
    let u_fit = Excitation::new(Kind::Step, early.iter().map(|&k| d[k]).collect(), early.iter().map(|&k| du[k]).collect()).unwrap();
    let u_all = Excitation::new(Kind::Step, d.clone(), du.clone()).unwrap();
    let ident: Vec<usize> = (0..t.len()).filter(|&i| t[i] <= split).collect();
    let ti: Vec<f64> = ident.iter().map(|&i| t[i]).collect();
    let yi: Vec<f64> = ident.iter().map(|&i| y[i] - base).collect();
    let rec = Record::new(&ti, &yi, u_fit).unwrap();
    let val: Vec<usize> = (0..t.len()).filter(|&i| t[i] > split).collect();
    let tv: Vec<f64> = val.iter().map(|&i| t[i]).collect();
    let yv: Vec<f64> = val.iter().map(|&i| y[i] - base).collect();
    let mut res = Vec::new();
    // the exact lattice grid (2 s, p = 500 = n): auto keeps the dense path here
    assert_eq!(Method::parse("auto", rec.len(), &rec).unwrap(), Method::Dense);
    // order 1, the one both paths choose from 1-3 (the grid's q = 2 search alone takes ~60 s at p = 500)
    for method in [Method::Dense, Method::Grid] {
        let f = fit(&rec, &Options::new(vec![1], method)).unwrap();
        if let Some(g) = &f.grid {
            assert_eq!(g.grid.p(), 500);
        }
        let support = f.model_support(&rec).unwrap();
        let m = model(&f, &support);
        let pred = match &f.grid {
            Some(g) => g.predict(&u_all, &tv).unwrap(),
            None => m.predict(&u_all, &tv).unwrap(),
        };
        res.push((fit_index(&pred, &yv), m.dc_gain().unwrap(), f.neg_log_likelihood, f.q));
    }
    println!(
        "DaISy: dense q={} validation FIT {:.3} DC {:.4} cost {:.3}; grid q={} FIT {:.3} DC {:.4} cost {:.3}",
        res[0].3, res[0].0, res[0].1, res[0].2, res[1].3, res[1].0, res[1].1, res[1].2
    );
    assert!(res[1].0 >= 79.0, "grid validation FIT {}", res[1].0);
    assert!((res[1].0 - res[0].0).abs() <= 0.3, "validation FIT {} vs {}", res[1].0, res[0].0);
    assert!(rel(res[1].1, res[0].1) < 0.01, "DC gain {} vs {}", res[1].1, res[0].1);
    assert!((res[1].2 - res[0].2).abs() < 0.5, "cost {} vs {}", res[1].2, res[0].2);
}

/// Issue 14 benchmarks, identify-equivalent (search::fit, orders 1-3, method grid) on G0:
/// a 1024-sample multisine (one level per sample) and 1e6 random samples with 1e5 level changes.
/// Run: `cargo test --release --test grid identify_timings -- --ignored --nocapture`.
#[test]
#[ignore]
fn identify_timings() {
    let mut s = 43u64;
    // multisine: 1024 samples at 0.01 s, the input held between samples
    let ts = 0.01;
    let t: Vec<f64> = (1..=1024).map(|i| i as f64 * ts).collect();
    let u: Vec<f64> = (0..1024)
        .map(|i| (1..=20).map(|k| (2.0 * std::f64::consts::PI * k as f64 * i as f64 / 1024.0 + k as f64).sin()).sum::<f64>() / 4.0)
        .collect();
    let du: Vec<f64> = (0..1024).map(|i| if i == 0 { u[0] } else { u[i] - u[i - 1] }).collect();
    let d: Vec<f64> = (0..1024).map(|i| i as f64 * ts).collect();
    let (rec, y0) = g0_record(&mut s, &t, &d, &du, 0.02);
    let start = std::time::Instant::now();
    let f = fit(&rec, &Options::new(vec![1, 2, 3], Method::Grid)).unwrap();
    let wall = start.elapsed().as_secs_f64();
    let pg = f.grid.as_ref().unwrap().predict(&rec.input, &rec.t).unwrap();
    println!(
        "multisine n={} m={} p={}: fit {wall:.2} s, FIT {:.3}",
        rec.len(),
        rec.input.len(),
        f.grid.as_ref().unwrap().grid.p(),
        fit_index(&pg, &y0[t.len() - rec.len()..])
    );
    // 1e6 random samples over 1000 s, 1e5 level changes (random times)
    let n = 1_000_000;
    let mut t: Vec<f64> = (0..n).map(|_| 1000.0 * lcg(&mut s)).collect();
    t.sort_by(f64::total_cmp);
    let mut d: Vec<f64> = (0..100_000).map(|k| if k == 0 { 0.0 } else { 1000.0 * lcg(&mut s) }).collect();
    d.sort_by(f64::total_cmp);
    let du: Vec<f64> = (0..100_000).map(|k| if k == 0 { 1.0 } else if k % 2 == 0 { 2.0 } else { -2.0 }).collect();
    let (rec, y0) = g0_record(&mut s, &t, &d, &du, 0.02);
    let start = std::time::Instant::now();
    let g = GridSpec::default().build(&rec).unwrap();
    let st = Stats::new(&rec, &g).unwrap();
    let stats_wall = start.elapsed().as_secs_f64();
    let start = std::time::Instant::now();
    let f = fit(&rec, &Options::new(vec![1, 2, 3], Method::Grid)).unwrap();
    let wall = start.elapsed().as_secs_f64();
    let pg = f.grid.as_ref().unwrap().predict(&rec.input, &rec.t).unwrap();
    println!(
        "n={} m={} p={} (rank {}): statistics {stats_wall:.2} s, fit {wall:.2} s, FIT {:.3}",
        rec.len(),
        rec.input.len(),
        g.p(),
        st.rank,
        fit_index(&pg, &y0[t.len() - rec.len()..])
    );
}

/// Dense reference for several inputs: Sigma1 = sum_i scale_i O_i(beta_i) + rho I (lam = 1):
/// Q, log det and alpha = Sigma1^-1 y.
fn dense_multi(ks: &[AnyKernel<f64>], scales: &[f64], inputs: &[Excitation], t: &[f64], y: &[f64], rho: f64) -> (f64, f64, Vec<f64>) {
    use faer::linalg::solvers::Solve;
    let n = t.len();
    let mut sigma = faer::Mat::<f64>::zeros(n, n);
    for ((k, sc), e) in ks.iter().zip(scales).zip(inputs) {
        let o = ctkrs::kernels::okernel::output_kernel(k, e, t);
        sigma += o * faer::Scale(*sc);
    }
    for i in 0..n {
        sigma[(i, i)] += rho;
    }
    let llt = sigma.llt(faer::Side::Lower).unwrap();
    let logdet: f64 = (0..n).map(|i| 2.0 * llt.L()[(i, i)].ln()).sum();
    let alpha = llt.solve(faer::Mat::from_fn(n, 1, |i, _| y[i]));
    let alpha: Vec<f64> = (0..n).map(|i| alpha[(i, 0)]).collect();
    (y.iter().zip(&alpha).map(|(a, b)| a * b).sum(), logdet, alpha)
}

/// MISO (issue 14, item 3): two step inputs with their own kernels and scales, on one lattice:
/// likelihood, tangents (beta_1, beta_2, scale_2, rho), per-input impulse responses and summed
/// predictions against the dense sum of output kernels.
#[test]
fn miso_matches_the_dense_sum_of_kernels() {
    let mut s = 47u64;
    let (step, cells) = (0.05, 200);
    let mut idx: Vec<usize> = (0..220).map(|_| 1 + (lcg(&mut s) * cells as f64) as usize % cells).collect();
    idx.sort();
    let t: Vec<f64> = idx.iter().map(|&i| i as f64 * step).collect();
    let e1 = Excitation::new(Kind::Step, vec![0.0, 2.5, 6.0], vec![1.0, -0.6, 0.8]).unwrap();
    let d2: Vec<f64> = (0..15).map(|k| (10 + 12 * k) as f64 * step).collect();
    let du2: Vec<f64> = (0..15).map(|k| if k % 2 == 0 { 1.0 } else { -1.0 }).collect();
    let e2 = Excitation::new(Kind::Step, d2.clone(), du2.clone()).unwrap();
    let y0: Vec<f64> = g0_output(&t, &e1.times, &e1.weights)
        .iter()
        .zip(g0_output(&t, &d2, &du2))
        .map(|(a, b)| a + 0.3 * b)
        .collect();
    let y: Vec<f64> = y0.iter().map(|v| v + 0.5 * normal(&mut s)).collect();
    let tmax = t[t.len() - 1];
    let g1 = uniform_knots(step, (tmax / step).round() as usize);
    let g2 = uniform_knots(step, ((tmax - d2[0]) / step).round() as usize);
    let inputs = [e1.clone(), e2.clone()];
    let st = Stats::multi(&t, &y, &inputs, &[g1.clone(), g2.clone()]).unwrap();
    assert_eq!(st.p(), g1.p() + g2.p());
    for q in 1..=2 {
        for &(b1, b2, sc2, rho) in &[(3.0, 8.0, 0.2, 1e-2), (1.0, 20.0, 3.0, 1e-3)] {
            let ks = [AnyKernel::from(StableSpline::new(q, b1).unwrap()), AnyKernel::from(StableSpline::new(q, b2).unwrap())];
            let (g, _) = grid::terms_multi(&ks, &[1.0, sc2], &st, Noise::Rho(rho), false).unwrap();
            let (dq, dl, alpha) = dense_multi(&ks, &[1.0, sc2], &inputs, &t, &y, rho);
            assert!(rel(g.quad, dq) < 1e-9 && rel(g.logdet, dl) < 1e-9, "q={q}: Q {} vs {dq}, logdet {} vs {dl}", g.quad, g.logdet);
            // tangents in (ln beta_1, ln beta_2, ln scale_2, ln rho) against central differences
            let cost = |x: [f64; 4]| {
                let ks = [AnyKernel::from(StableSpline::new(q, x[0].exp()).unwrap()), AnyKernel::from(StableSpline::new(q, x[1].exp()).unwrap())];
                profiled(t.len(), &grid::terms_multi(&ks, &[1.0, x[2].exp()], &st, Noise::Rho(x[3].exp()), false).unwrap().0)
            };
            let x = [b1.ln(), b2.ln(), sc2.ln(), rho.ln()];
            let v = |i: usize| Dual::<4>::var(x[i].exp(), i, x[i].exp());
            let kd = [AnyKernel::from(StableSpline::new(q, v(0)).unwrap()), AnyKernel::from(StableSpline::new(q, v(1)).unwrap())];
            let l = profiled(t.len(), &grid::terms_multi(&kd, &[Dual::<4>::var(1.0, 0, 0.0), v(2)], &st, Noise::Rho(v(3)), false).unwrap().0);
            for i in 0..4 {
                let h = 1e-4;
                let (mut xp, mut xm) = (x, x);
                xp[i] += h;
                xm[i] -= h;
                let fd = (cost(xp) - cost(xm)) / (2.0 * h);
                assert!((l.d[i] - fd).abs() <= 1e-5 * (1.0 + fd.abs()), "q={q} tangent {i}: {} vs {fd}", l.d[i]);
            }
            // per-input impulse responses: sum_j w_ij K1(tau, k_ij) against scale_i Cov(g_i(tau), y) alpha
            let post = grid::posterior_multi(&ks, &[1.0, sc2], &st, rho).unwrap();
            let unit = Excitation::step(0.0, 1.0).unwrap();
            let imp = Excitation::impulse(0.0, 1.0).unwrap();
            let tau: Vec<f64> = (0..40).map(|i| 0.031 * i as f64).collect();
            for (i, (sc, g)) in [1.0, sc2].iter().zip([&g1, &g2]).enumerate() {
                let m = Model::new(AnyKernel::from(StableSpline::new(q, ks[i].theta()[0]).unwrap()), 1.0, &g.knots()[1..], &unit, &post[i].w).unwrap();
                let gi = m.impulse_response(&tau).unwrap();
                for (ta, gv) in tau.iter().zip(&gi) {
                    let r: f64 = sc * t.iter().zip(&alpha).map(|(tj, a)| ctkrs::kernels::okernel::cross(&ks[i], &imp, *ta, &inputs[i], *tj) * a).sum::<f64>();
                    assert!((gv - r).abs() <= 1e-9 * (1.0 + r.abs()), "q={q} input {i} g({ta}): {gv} vs {r}");
                }
            }
            // predictions sum the inputs (lags within each horizon)
            let at: Vec<f64> = (0..30).map(|i| (1 + 6 * i) as f64 * step).collect();
            let mut pg = vec![0.0; at.len()];
            for (i, g) in [&g1, &g2].iter().enumerate() {
                for (a, b) in pg.iter_mut().zip(grid::predict(g, &post[i], &inputs[i], &at).unwrap()) {
                    *a += b;
                }
            }
            for (ta, pv) in at.iter().zip(&pg) {
                let r: f64 = [1.0, sc2]
                    .iter()
                    .enumerate()
                    .map(|(i, sc)| sc * t.iter().zip(&alpha).map(|(tj, a)| ctkrs::kernels::okernel::cross(&ks[i], &inputs[i], *ta, &inputs[i], *tj) * a).sum::<f64>())
                    .sum();
                assert!((pv - r).abs() <= 1e-9 * (1.0 + r.abs()), "q={q} y({ta}): {pv} vs {r}");
            }
        }
    }
    // refusals: mismatched counts, unsorted times
    assert!(matches!(grid::terms_multi(&[AnyKernel::from(StableSpline::new(1, 1.0).unwrap())], &[1.0], &st, Noise::Rho(1e-2), false), Err(ctkrs::Error::Input(_))));
    assert!(matches!(Stats::multi(&t, &y, &inputs, std::slice::from_ref(&g1)), Err(ctkrs::Error::Input(_))));
    let mut tu = t.clone();
    tu.swap(3, 40);
    assert!(matches!(Stats::multi(&tu, &y, &inputs, &[g1.clone(), g2.clone()]), Err(ctkrs::Error::Input(_))));
}

/// The whitened Gram (Stats::multi_whitened, docs/method.md 10.4) carries the OU filter's state
/// across row blocks and parallel tasks: over 70000 samples (3 tasks of 8 blocks), y~'y~ =
/// resid + z'z equals |L^-1 y|^2 from the sequential filter, and log det enters the cost.
#[test]
fn whitened_statistics_carry_the_filter_across_blocks() {
    use ctkrs::noise::whiten::{GridNoise, Whitening};
    let mut s = 77u64;
    let n = 70_000;
    let mut t: Vec<f64> = (0..n).map(|_| 700.0 * lcg(&mut s)).collect();
    t.sort_by(f64::total_cmp);
    let y: Vec<f64> = (0..n).map(|_| normal(&mut s)).collect();
    let input = Excitation::step(0.0, 1.0).unwrap();
    let rec = Record::new(&t, &y, input.clone()).unwrap();
    let g = GridSpec { uniform: 8, ratio: 1.3, ..GridSpec::default() }.build(&rec).unwrap();
    let w = Whitening::new(3.0, 0.05).unwrap();
    let st = Stats::multi_whitened(&rec.t, &rec.y, &[input.clone()], &[g.clone()], &GridNoise::ou(Some(w))).unwrap();
    let yy: f64 = w.whiten(&rec.t, &rec.y).iter().map(|v| v * v).sum();
    let zz: f64 = st.z().iter().map(|v| v * v).sum();
    assert!(rel(st.resid() + zz, yy) <= 1e-11, "{} vs {yy}", st.resid() + zz);
    // the cost differs from the unwhitened statistics' by more than the log det alone
    let plain = Stats::multi(&rec.t, &rec.y, &[input], &[g]).unwrap();
    let k = AnyKernel::from(StableSpline::new(1, 1.0).unwrap());
    let (a, _) = grid::terms(&k, &st, Noise::Rho(0.5), false).unwrap();
    let (b, _) = grid::terms(&k, &plain, Noise::Rho(0.5), false).unwrap();
    let logdet = w.gains(&rec.t).logdet;
    assert!(logdet > 0.0 && (a.logdet - b.logdet - logdet).abs() > 1e-6 * logdet);
}

/// One-switch inputs (steps, as the free-response channel) are folded into the Gram as sparse
/// rows, the other inputs by the dense product: with two steps around a staircase, over 70000
/// samples (3 parallel tasks), R'R = A'A and R'z = A'y of the whole design A = [A_1 A_2 A_3] to
/// 1e-10, every cross block included.
#[test]
fn step_channels_are_folded_in_sparse() {
    let mut s = 71u64;
    let n = 70_000;
    let mut t: Vec<f64> = (0..n).map(|_| 0.01 + 50.0 * lcg(&mut s)).collect();
    t.sort_by(f64::total_cmp);
    let d: Vec<f64> = (0..40).map(|_| 45.0 * lcg(&mut s)).collect();
    let du: Vec<f64> = (0..40).map(|_| lcg(&mut s) - 0.5).collect();
    let inputs = [
        Excitation::step(0.005, 1.0).unwrap(),
        Excitation::new(Kind::Step, d, du).unwrap(),
        Excitation::step(20.0, -0.7).unwrap(),
    ];
    let grids = [
        LagGrid::geometric(0.05, 10, 1.1, 50.0).unwrap(),
        LagGrid::geometric(0.1, 8, 1.2, 50.0).unwrap(),
        LagGrid::geometric(0.2, 5, 1.15, 30.0).unwrap(),
    ];
    let y: Vec<f64> = (0..n).map(|_| normal(&mut s)).collect();
    let st = Stats::multi(&t, &y, &inputs, &grids).unwrap();
    let blocks: Vec<_> = inputs.iter().zip(&grids).map(|(e, g)| grid::design(e, g, &t).unwrap()).collect();
    let col = |c: usize| -> Vec<f64> {
        let mut c = c;
        for b in &blocks {
            if c < b.ncols() {
                return (0..n).map(|i| b[(i, c)]).collect();
            }
            c -= b.ncols();
        }
        unreachable!()
    };
    let p = st.p();
    let cols: Vec<Vec<f64>> = (0..p).map(col).collect();
    let (r, z) = (st.r(), st.z());
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut big = 0.0f64;
    for j in 0..p {
        for l in 0..=j {
            let v = dot(&cols[j], &cols[l]);
            let rr: f64 = (0..st.rank).map(|i| r[(i, j)] * r[(i, l)]).sum();
            big = big.max(v.abs());
            assert!((rr - v).abs() <= 1e-10 * (1.0 + v.abs()), "A'A[{j},{l}] {rr} vs {v}");
        }
        let v = dot(&cols[j], &y);
        let rz: f64 = (0..st.rank).map(|i| r[(i, j)] * z[i]).sum();
        assert!((rz - v).abs() <= 1e-10 * (1.0 + v.abs()), "A'y[{j}] {rz} vs {v}");
    }
    assert!(big > 100.0);
}

/// Student-t weights on the lag grid (docs/method.md 14.7): the weighted statistics' Q and
/// log det, and the noise posterior of the E step (alpha = Sigma1^-1 y, diag Sigma1^-1), against
/// the dense Sigma1 = A K2 A' + rho W^-1 of the design A, over 3000 samples (one block of rows
/// and a partial one) under a staircase, weights from 0.01 to 1.5.
#[test]
fn weighted_statistics_and_noise_posterior_match_the_dense_design() {
    use faer::linalg::solvers::{DenseSolveCore, Solve};
    let mut s = 83u64;
    let n = 3000;
    let mut t: Vec<f64> = (0..n).map(|_| 0.01 + 30.0 * lcg(&mut s)).collect();
    t.sort_by(f64::total_cmp);
    let d: Vec<f64> = (0..12).map(|k| 2.0 * k as f64).collect();
    let du: Vec<f64> = (0..12).map(|_| lcg(&mut s) - 0.5).collect();
    let input = Excitation::new(Kind::Step, d, du.clone()).unwrap();
    let (_, y0) = g0_record(&mut s, &t, &input.times, &du, 0.0);
    let mut w: Vec<f64> = (0..n).map(|_| 0.2 + 1.3 * lcg(&mut s)).collect();
    w[17] = 0.01;
    w[2500] = 0.03;
    let y: Vec<f64> = y0.iter().zip(&w).map(|(v, wi)| v + 0.05 * normal(&mut s) / wi.sqrt()).collect();
    let rec = Record::new(&t, &y, input.clone()).unwrap().with_weights(Some(w.clone())).unwrap();
    let g = GridSpec { uniform: 16, ratio: 1.1, ..GridSpec::default() }.build(&rec).unwrap();
    let st = Stats::new(&rec, &g).unwrap();
    let k = AnyKernel::from(StableSpline::new(2, 0.7).unwrap());
    let rho = 3e-3;
    let (terms, _) = grid::terms(&k, &st, Noise::Rho(rho), false).unwrap();
    let (alpha, inv_diag) = grid::noise_posterior(&k, &st, &rec, rho, None).unwrap();
    // the dense reference
    let a = grid::design(&input, &g, &rec.t).unwrap();
    let k2 = grid::knot_kernel_mat(&k, &g);
    let mut sigma = &a * &k2 * a.transpose();
    for i in 0..n {
        sigma[(i, i)] += rho / w[i];
    }
    let llt = sigma.llt(faer::Side::Lower).unwrap();
    let logdet: f64 = (0..n).map(|i| 2.0 * llt.L()[(i, i)].ln()).sum();
    let x = llt.solve(faer::Mat::from_fn(n, 1, |i, _| rec.y[i]));
    let quad: f64 = (0..n).map(|i| rec.y[i] * x[(i, 0)]).sum();
    let inv = llt.inverse();
    assert!(rel(terms.quad, quad) <= 1e-9, "Q {} vs {quad}", terms.quad);
    assert!((terms.logdet - logdet).abs() <= 1e-9 * logdet.abs().max(n as f64), "log det {} vs {logdet}", terms.logdet);
    let worst = |u: &[f64], v: &dyn Fn(usize) -> f64| (0..n).map(|i| (u[i] - v(i)).abs() / v(i).abs().max(1e-300)).fold(0.0, f64::max);
    let alpha_scale = (0..n).map(|i| x[(i, 0)].abs()).fold(0.0, f64::max);
    let e_alpha = (0..n).map(|i| (alpha[i] - x[(i, 0)]).abs()).fold(0.0, f64::max) / alpha_scale;
    assert!(e_alpha <= 1e-8, "alpha off by {e_alpha:e} of its largest entry");
    let e_diag = worst(&inv_diag, &|i| inv[(i, i)]);
    assert!(e_diag <= 1e-8, "diag Sigma1^-1 off by {e_diag:e} (relative)");
    // the leverage term matters here: diag Sigma1^-1 differs from w / rho
    let lev = (0..n).map(|i| 1.0 - inv[(i, i)] * rho / w[i]).fold(0.0, f64::max);
    assert!(lev > 1e-3, "{lev}");
    // the screen: exact where alpha_i^2 / [Sigma1^-1]_ii exceeds the bound, else a lower bound of
    // the diagonal entry that keeps it at or below (the glitch-free samples of a long record)
    let z2 = |i: usize| x[(i, 0)] * x[(i, 0)] / inv[(i, i)];
    let mut sorted: Vec<f64> = (0..n).map(z2).collect();
    sorted.sort_by(f64::total_cmp);
    let bound = sorted[n - 20];
    let (sa, sd) = grid::noise_posterior(&k, &st, &rec, rho, Some(bound)).unwrap();
    assert_eq!(sa, alpha);
    let mut bounded = 0;
    for i in 0..n {
        if z2(i) > bound * (1.0 + 1e-6) {
            assert!((sd[i] - inv[(i, i)]).abs() <= 1e-8 * inv[(i, i)], "sample {i} above the bound: {} vs {}", sd[i], inv[(i, i)]);
        } else {
            assert!(sd[i] <= inv[(i, i)] * (1.0 + 1e-8) && sa[i] * sa[i] <= bound * sd[i] * (1.0 + 1e-8), "sample {i}");
            bounded += (sd[i] != inv_diag[i]) as usize;
        }
    }
    assert!(bounded > n / 2, "the bound served {bounded} of {n} samples");
}
