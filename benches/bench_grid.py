"""End-to-end identify on the lag-grid path (issue 14), with the dense path side by side where it
can run. FIT against the noise-free response of the paper's G0; DC gain against 40.

    python benches/bench_grid.py [--skip-long] [--dense]

Cases: a 1024-sample multisine with one level per sample, a PRBS on 10^5 random samples, 10^6
random samples with 10^5 level changes (peak RSS printed), and DaISy (validation FIT). The
simulated records start from rest, so baseline 0 is the truth. Baseline "rest" (the mean of y at
or before the first switch: 1, 200 and ~10 samples here) carries the noise of those few samples as a
constant offset, which a zero-mean input can only explain by a wrong DC gain; "auto" estimates the
offset in the likelihood (docs/method.md section 12).
"""

from __future__ import annotations

import argparse
import resource
import time
import warnings

import numpy as np

import ctkrs
from ctkrs import datasets

G0 = datasets.paper_system()


def simulate(t: np.ndarray, u: ctkrs.PiecewiseConstant) -> np.ndarray:
    """Exact output of G0 from rest: y(t) = sum_{d_k < t} du_k S(t - d_k), S = 40 + sum_i c_i e^(p_i a)
    (c_i the residues of G0(s)/s), each mode carried from switch to switch. (control.forced_response
    on a fine grid was used before: on the 10^5-switch record its error was slowly varying, rms 0.047
    = 19 % of the noise, and it biased the DC gain to 44.6.)"""
    num, den = G0.num[0][0], G0.den[0][0]
    poles = np.roots(den)
    res = np.array([np.polyval(num, p) / (p * np.polyval(np.polyder(den), p)) for p in poles])
    d, du = (np.array(x, dtype=float) for x in zip(*u.steps()))
    state = np.empty((d.size, poles.size), complex)  # modal state just after switch k
    x = np.zeros(poles.size, complex)
    for k in range(d.size):
        x = (x * np.exp(poles * (d[k] - d[k - 1])) if k else x) + res * du[k]
        state[k] = x
    k = np.searchsorted(d, t, side="left") - 1  # the last switch strictly before t
    kk = np.maximum(k, 0)
    modal = (state[kk] * np.exp(np.outer(t - d[kk], poles))).sum(1).real
    return np.where(k >= 0, 40.0 * np.cumsum(du)[kk] + modal, 0.0)


def daisy_split(cut: float = 1000.0):
    """DaISy split for validation: (record, the input up to ``cut``, identification mask t <= cut,
    validation mask t > cut)."""
    rec = datasets.daisy_heating()
    times, values = np.array(rec.input.times), np.array(rec.input.values)
    early = times < cut
    u_fit = ctkrs.PiecewiseConstant(times[early], values[early], initial=rec.input.initial)
    return rec, u_fit, rec.t <= cut, rec.t > cut


def row(name: str, method: str, t, y, y0, u, **kw) -> None:
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        m = ctkrs.identify(t, y, u, method=method, **kw)
    wall = time.perf_counter() - t0
    fit = ctkrs.fit_index(m.predict(t), y0)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    warned = ",".join(sorted({w.category.__name__ for w in caught})) or "-"
    p = "" if m.knots is None else str(m.knots.size - 1)
    base = kw.get("baseline", "auto")
    print(f"| {name} | {m.method} | {base} | {wall:.2f} | {fit:.2f} | {m.dc_gain:.3f} | {m.order} | {p} | {rss:.0f} | {warned} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-long", action="store_true", help="skip the 10^6-sample case")
    ap.add_argument("--dense", action="store_true", help="also run the dense path where it can run")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print("| case | method | baseline | identify [s] | FIT [%] | DC gain | q | knots | peak RSS [MiB] | warnings |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    # multisine, one level per sample (uniform 1024 samples over 10 s)
    t = np.linspace(0.0, 10.0, 1024)
    freqs = np.array([0.1, 0.3, 0.7, 1.5, 3.0])
    level = np.sin(2 * np.pi * freqs[:, None] * t[None, :] + rng.uniform(0, 2 * np.pi, (freqs.size, 1))).sum(0)
    u = ctkrs.PiecewiseConstant(t[1:], level[1:], initial=0.0)
    y0 = simulate(t, u)
    y = y0 + 0.02 * np.abs(y0).max() * rng.standard_normal(t.size)
    row("multisine, 1024 samples, 1023 levels", "auto", t, y, y0, u)
    row("multisine, 1024 samples, 1023 levels", "auto", t, y, y0, u, baseline="rest")
    row("multisine, 1024 samples, 1023 levels", "auto", t, y, y0, u, baseline=0.0)
    if args.dense:
        row("multisine, 1024 samples, 1023 levels", "dense", t, y, y0, u, noise="white")
    # PRBS, 10^5 random samples
    t = np.sort(rng.uniform(0.0, 10.0, 100_000))
    sw = np.arange(0.0, 10.0, 0.02)
    lev = rng.choice([0.0, 1.0], sw.size)
    lev[:2] = (0.0, 1.0)
    u = ctkrs.PiecewiseConstant(sw[1:], lev[1:], initial=0.0)
    y0 = simulate(t, u)
    y = y0 + 0.02 * np.abs(y0).max() * rng.standard_normal(t.size)
    row("PRBS, 10^5 random samples, 499 switches", "auto", t, y, y0, u)
    row("PRBS, 10^5 random samples, 499 switches", "auto", t, y, y0, u, baseline="rest")
    row("PRBS, 10^5 random samples, 499 switches", "auto", t, y, y0, u, baseline=0.0)
    if not args.skip_long:
        t = np.sort(rng.uniform(0.0, 100.0, 1_000_000))
        sw = np.sort(rng.uniform(0.0, 100.0, 100_000))
        lev = rng.normal(size=sw.size)
        u = ctkrs.PiecewiseConstant(sw, lev, initial=0.0)
        y0 = simulate(t, u)
        y = y0 + 0.02 * np.abs(y0).max() * rng.standard_normal(t.size)
        row("10^6 random samples, 10^5 level changes", "auto", t, y, y0, u)
        row("10^6 random samples, 10^5 level changes", "auto", t, y, y0, u, baseline="rest")
        row("10^6 random samples, 10^5 level changes", "auto", t, y, y0, u, baseline=0.0)
    rec, u_fit, ident, val = daisy_split()
    for method in ("grid", "dense"):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = ctkrs.identify(rec.t[ident], rec.y[ident], u_fit, method=method, noise="white")
        wall = time.perf_counter() - t0
        vf = ctkrs.fit_index(m.predict(rec.t[val], rec.input), rec.y[val])
        print(f"| DaISy (fit t <= 1000 s), validation FIT {vf:.2f} % | {m.method} | auto | {wall:.2f} | | {m.dc_gain:.3f} | "
              f"{m.order} | {'' if m.knots is None else m.knots.size - 1} | | |", flush=True)


if __name__ == "__main__":
    main()
