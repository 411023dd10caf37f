//! Posterior covariances (rust/posterior/bands.rs, docs/method.md section 11): the structured sweep's
//! forward solve and split-form right-hand sides against the dense Cholesky path, with and
//! without the coloured-noise term; the lag grid on a shared uniform lattice (where it is exact)
//! against the dense path; the full covariance's diagonal against the variances.

use ctkrs::posterior::bands::{Covariance, Query};
use ctkrs::input::{Excitation, Kind};
use ctkrs::kernels::{AnyKernel, Kernel, StableSpline};
use ctkrs::likelihood::Method;

fn lcg(state: &mut u64) -> f64 {
    *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

fn sorted_times(s: &mut u64, n: usize, span: f64) -> Vec<f64> {
    let mut t: Vec<f64> = (0..n).map(|_| span * lcg(s)).collect();
    t.sort_by(f64::total_cmp);
    t
}

/// |a - b| / max(|b|, floor): the variances lose log10(prior / posterior) digits to the
/// subtraction on both paths, so `floor` is the prior's size times the tolerance.
fn close(a: &[f64], b: &[f64], prior: &[f64], tol: f64) -> Result<(), String> {
    for (i, ((x, y), p)) in a.iter().zip(b).zip(prior).enumerate() {
        if (x - y).abs() > tol * y.abs() + 1e-13 * p.abs() {
            return Err(format!("entry {i}: {x:e} vs {y:e} (prior {p:e})"));
        }
    }
    Ok(())
}

#[test]
fn structured_equals_dense_for_every_order_and_query() {
    let mut s = 7u64;
    let step = Excitation::step(0.5, 1.7).unwrap();
    let t = sorted_times(&mut s, 180, 12.0);
    let at: Vec<f64> = vec![0.0, 0.4, 0.5, 0.52, 1.0, 3.0, 6.5, 11.9, 30.0];
    let omega = [0.0, 0.05, 1.0, 7.0];
    for q in 1..=4 {
        for ou in [None, Some((2e-4, 0.3))] {
            let k = AnyKernel::from(StableSpline::new(q, 0.9).unwrap());
            let make = |m| Covariance::new(m, k.clone(), 2.5, &t, &step, 1e-3, ou, None).unwrap();
            let (dense, fast) = (make(Method::Dense), make(Method::Structured));
            for (kind, e) in [(Kind::Impulse, Excitation::impulse(0.0, 1.0).unwrap()), (Kind::Step, Excitation::step(0.0, 1.0).unwrap())] {
                let q_out = Query::Output(&e, &at);
                let (vd, vs) = (dense.variances(&q_out).unwrap(), fast.variances(&q_out).unwrap());
                let prior: Vec<f64> = at.iter().map(|&a| 2.5 * ctkrs::kernels::okernel::cross(&k, &e, a, &e, a)).collect();
                close(&vs, &vd, &prior, 1e-9).unwrap_or_else(|m| panic!("q={q} ou={ou:?} {kind:?}: {m}"));
                // outputs before the input act carry no uncertainty
                assert_eq!(vs[0] == 0.0, kind == Kind::Step);
            }
            // a predicted output for another input (generic right-hand sides on both paths)
            let two = Excitation::new(Kind::Step, vec![1.0, 4.0], vec![1.0, -0.5]).unwrap();
            let (pd, ps) = (dense.variances(&Query::Predict(&two, &at)).unwrap(), fast.variances(&Query::Predict(&two, &at)).unwrap());
            let prior: Vec<f64> = at.iter().map(|&a| 2.5 * ctkrs::kernels::okernel::cross(&k, &two, a, &two, a)).collect();
            close(&ps, &pd, &prior, 1e-9).unwrap();
            let (fd, fs) = (dense.variances(&Query::Frequency(&omega)).unwrap(), fast.variances(&Query::Frequency(&omega)).unwrap());
            let scale = fd.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            for (x, y) in fs.iter().zip(&fd) {
                assert!((x - y).abs() <= 1e-9 * scale, "q={q}: frequency {x:e} vs {y:e}");
            }
        }
    }
}

#[test]
fn the_full_covariance_holds_the_variances() {
    let mut s = 11u64;
    let step = Excitation::step(0.0, 1.0).unwrap();
    let t = sorted_times(&mut s, 300, 10.0);
    let k = AnyKernel::from(StableSpline::new(2, 0.7).unwrap());
    let cov = Covariance::new(Method::Structured, k, 1.3, &t, &step, 2e-3, None, None).unwrap();
    let imp = Excitation::impulse(0.0, 1.0).unwrap();
    let at: Vec<f64> = (0..40).map(|i| 0.2 * i as f64).collect();
    let q = Query::Output(&imp, &at);
    let (var, full) = (cov.variances(&q).unwrap(), cov.covariance(&q).unwrap());
    for (i, v) in var.iter().enumerate() {
        assert!((full[i * 40 + i] - v).abs() <= 1e-12 * v.abs(), "diag {i}");
        for j in 0..40 {
            assert_eq!(full[i * 40 + j], full[j * 40 + i]);
            // a correlation, so at most 1
            assert!(full[i * 40 + j].abs() <= (var[i] * var[j]).sqrt() * (1.0 + 1e-9));
        }
    }
    assert!(cov.covariance(&Query::Frequency(&[1.0])).is_err());
}

#[test]
fn the_grid_on_a_shared_lattice_is_the_dense_path() {
    // samples, switches and knots on one lattice of step 0.05: the interpolation is exact
    let mut s = 5u64;
    let h = 0.05;
    let mut idx: Vec<usize> = (0..150).map(|_| 1 + (lcg(&mut s) * 199.0) as usize).collect();
    idx.sort();
    idx.dedup();
    let t: Vec<f64> = idx.iter().map(|&i| i as f64 * h).collect();
    let u = Excitation::new(Kind::Step, vec![0.0, 2.0, 5.5], vec![1.0, -1.5, 0.8]).unwrap();
    let knots: Vec<f64> = (0..=200).map(|j| j as f64 * h).collect();
    let k = AnyKernel::from(StableSpline::new(2, 0.6).unwrap());
    let dense = Covariance::new(Method::Dense, k.clone(), 1.0, &t, &u, 1e-2, None, None).unwrap();
    let grid = Covariance::new(Method::Grid, k.clone(), 1.0, &t, &u, 1e-2, None, Some(&knots)).unwrap();
    let imp = Excitation::impulse(0.0, 1.0).unwrap();
    let at: Vec<f64> = vec![0.0, 0.5, 1.3, 4.0, 9.0];
    let prior: Vec<f64> = at.iter().map(|&a| k.k(a, a)).collect();
    let (vd, vg) = (dense.variances(&Query::Output(&imp, &at)).unwrap(), grid.variances(&Query::Output(&imp, &at)).unwrap());
    close(&vg, &vd, &prior, 1e-9).unwrap();
    // predicted outputs at lattice times within the horizon (where the grid's model is exact)
    let tp: Vec<f64> = vec![1.0, 3.05, 7.5, 9.95];
    let (pd, pg) = (dense.variances(&Query::Predict(&u, &tp)).unwrap(), grid.variances(&Query::Predict(&u, &tp)).unwrap());
    let prior: Vec<f64> = tp.iter().map(|&a| ctkrs::kernels::okernel::cross(&k, &u, a, &u, a)).collect();
    close(&pg, &pd, &prior, 1e-9).unwrap();
    // weights of a unit offset: the grid's are A' Sigma1^-1 1, the dense path's Sigma1^-1 1
    assert_eq!(dense.offset_weights().unwrap().len(), t.len());
    assert_eq!(grid.offset_weights().unwrap().len(), knots.len() - 1);
}

#[test]
fn bad_arguments_are_input_errors() {
    let t: Vec<f64> = (1..50).map(|i| i as f64 * 0.1).collect();
    let step = Excitation::step(0.0, 1.0).unwrap();
    let k = AnyKernel::from(StableSpline::new(1, 1.0).unwrap());
    for (lam, rho) in [(0.0, 1e-3), (1.0, -1.0), (f64::NAN, 1e-3)] {
        assert!(matches!(
            Covariance::new(Method::Structured, k.clone(), lam, &t, &step, rho, None, None),
            Err(ctkrs::Error::Input(_))
        ));
    }
    assert!(matches!(Covariance::new(Method::Grid, k.clone(), 1.0, &t, &step, 1e-3, None, None), Err(ctkrs::Error::Input(_))));
    let cov = Covariance::new(Method::Structured, k, 1.0, &t, &step, 1e-3, None, None).unwrap();
    assert!(matches!(cov.variances(&Query::Frequency(&[f64::INFINITY])), Err(ctkrs::Error::Input(_))));
}

#[test]
fn frequencies_beyond_double_precision_are_refused() {
    // omega * lag > 1e12: the phase of the data's terms has lost its digits; an InputError that
    // says where the band ends, never a wrong band or a misleading ill-conditioning error
    let mut s = 3u64;
    let t = sorted_times(&mut s, 120, 10.0);
    let step = Excitation::step(0.0, 1.0).unwrap();
    let k = AnyKernel::from(StableSpline::new(2, 0.8).unwrap());
    for m in [Method::Dense, Method::Structured] {
        let cov = Covariance::new(m, k.clone(), 1.0, &t, &step, 1e-3, None, None).unwrap();
        for w in [1e300, 1e100, 2e11] {
            match cov.variances(&Query::Frequency(&[0.5, w])) {
                Err(ctkrs::Error::Input(msg)) => assert!(msg.contains("lower frequencies"), "{msg}"),
                other => panic!("omega {w:e}: {:?}", other.map(|v| v.len())),
            }
        }
        // just below the limit: a finite band, within the prior
        let v = cov.variances(&Query::Frequency(&[5e10])).unwrap();
        assert!(v.iter().all(|x| x.is_finite()) && v[0] >= 0.0 && v[3] >= 0.0);
    }
}
