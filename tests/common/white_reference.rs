//! White-noise values of the pre-change code, as bit patterns: the generator of
//! tests/data/white_reference.txt. It uses only the API that existed before issue 13
//! (`likelihood::terms`, `search::fit`), so the same source runs against the old tree:
//! copy it to examples/ of the pre-change commit and `cargo run --release --example white_reference`.
//! One line is not the pre-change code's: "fit step dense" was regenerated when the BFGS line search
//! began to stop halving below the resolution of l (docs/method.md 3.6): that search had accepted a
//! gain below 1e-9, and its optimum moved by at most 2.8e-6 relative in the hyperparameters, at the
//! same cost to 1.5e-10 (1.4e-13 relative). The "terms" lines, the likelihood itself, are unchanged.
//! The "structured" step lines were regenerated when the step generators below FAST_LIMIT became
//! sums over powers of e^(-beta b) (issue 24, docs/method.md 2.4): they moved by at most 1.3e-12
//! relative (a gradient; values 1e-13, the fit's optimum 8.9e-12 at a cost 8.4e-14 away), each less
//! than the structured path already differed from the dense one there.

use ctkrs::input::{Excitation, Kind};
use ctkrs::kernels::{AnyKernel, StableSpline};
use ctkrs::likelihood::{profiled, terms, Method, Noise};
use ctkrs::search::{fit, Options};
use ctkrs::record::Record;
use ctkrs::scalar::Dual;

/// A 64-bit LCG, uniform on [0, 1).
pub fn lcg(state: &mut u64) -> f64 {
    *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

/// A first-order-ish response at random non-uniform times with uniform noise.
pub fn reference_record(kind: Kind, n: usize, seed: u64) -> Record {
    let mut s = seed;
    let t: Vec<f64> = (0..n).map(|_| 8.0 * lcg(&mut s)).collect();
    let y: Vec<f64> = t
        .iter()
        .map(|&t| match kind {
            Kind::Step => 1.3 * (1.0 - (-t / 1.5f64).exp()),
            Kind::Impulse => 0.7 * (-t / 1.5f64).exp() / 1.5,
        })
        .map(|v| v + 0.02 * (lcg(&mut s) - 0.5))
        .collect();
    let e = match kind {
        Kind::Step => Excitation::step(0.0, 1.3).unwrap(),
        Kind::Impulse => Excitation::impulse(0.0, 0.7).unwrap(),
    };
    Record::new(&t, &y, e).unwrap()
}

/// FNV-1a over the bit patterns of a vector.
fn digest(x: &[f64]) -> u64 {
    x.iter().fold(0xcbf29ce484222325u64, |h, v| (h ^ v.to_bits()).wrapping_mul(0x100000001b3))
}

/// One line per case: name, then bit patterns in hex.
pub fn white_reference_lines() -> Vec<String> {
    let mut out = Vec::new();
    for (kn, kind) in [("step", Kind::Step), ("impulse", Kind::Impulse)] {
        let rec = reference_record(kind, 120, 17);
        for (mn, method) in [("dense", Method::Dense), ("structured", Method::Structured)] {
            for q in 1..=3 {
                for &(beta, r) in &[(0.4, 1e-3), (2.5, 3e-2)] {
                    let k = AnyKernel::from(StableSpline::new(q, Dual::<2>::var(beta, 0, beta)).unwrap());
                    let t = terms(method, &k, &rec, Noise::Relative(Dual::<2>::var(r, 1, r)), true).unwrap();
                    let l = profiled(rec.len(), &t);
                    let kv = AnyKernel::from(StableSpline::new(q, beta).unwrap());
                    let tv = terms(method, &kv, &rec, Noise::Relative(r), true).unwrap();
                    let bits = [t.quad.v, t.logdet.v, l.v, l.d[0], l.d[1], tv.quad, tv.logdet];
                    let hex: Vec<String> = bits.iter().map(|b| format!("{:016x}", b.to_bits())).collect();
                    out.push(format!(
                        "terms {kn} {mn} {q} {beta} {r} {} {:016x} {:016x}",
                        hex.join(" "),
                        digest(t.alpha.as_ref().unwrap()),
                        digest(tv.alpha.as_ref().unwrap())
                    ));
                }
            }
            let f = fit(&rec, &Options::new(vec![1, 2], method)).unwrap();
            let mut v = vec![f.lam, f.beta, f.tau, f.neg_log_likelihood];
            for o in &f.per_order {
                v.extend([o.beta, o.r, o.cost]);
            }
            let hex: Vec<String> = v.iter().map(|b| format!("{:016x}", b.to_bits())).collect();
            out.push(format!("fit {kn} {mn} {} {} {:016x}", f.q, hex.join(" "), digest(&f.c)));
        }
    }
    out
}
