"""Issue 13, measured: the noise model (noise="white" against noise="auto") on a simulated
coloured-noise record and on the two bundled real records. Prints markdown tables.

    python benches/noise_table.py [--part g0 real] [--n 100000]

g0: the paper's G0 (ctkrs.datasets.paper_system), a step of 1.25 at t = 0.5 s, n samples
    uniformly random on [0, 10] s (paper_scenario(uniform=False, seed=0)), plus white noise
    smoothed by a moving average ten samples wide, scaled to a standard deviation of 2 % of the
    peak output. DC gain against the true 40; FIT
    (eq. 27) of model.predict(t) against the noise-free output on the samples after the step.
real: the bundled TCLab step (dropout removed) and DaISy heating (identified on t <= 1000 s,
    validated on t > 1000 s from the whole input, as examples/daisy_heating.py). TV is the total
    variation of g_hat over its peak, sum |diff g_hat| / max |g_hat|, on 4000 evenly spaced
    points over [0, span], span = last sample time - input start (a clean single hump gives 2).
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import ctkrs
from ctkrs import datasets

NOISES = ("white", "auto")
TV_POINTS = 4000


def g0_record(n: int):
    t, _, y0 = datasets.paper_scenario(n, uniform=False, seed=0, noise=0.0)
    rng = np.random.default_rng(1)
    e = np.convolve(rng.standard_normal(n + 9), np.ones(10) / 10, mode="valid")
    e *= 0.02 * np.max(np.abs(y0)) / np.std(e)
    return t, y0 + e, y0


def run(t, y, u, **kw):
    """identify with every warning recorded; returns (model, wall seconds, warning classes)."""
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        m = ctkrs.identify(t, y, u, **kw)
    return m, time.perf_counter() - t0, {w.category for w in caught}


def noise_cell(m) -> str:
    return f"ou (ell = {m.ell:.3g})" if m.noise == "ou" else "white"


def part_g0(n: int) -> None:
    t, y, y0 = g0_record(n)
    u = ctkrs.Step(0.5, 1.25)
    true_dc = float(datasets.paper_system().dcgain())
    after = t > u.start
    print(f"### G0, step, {n} random samples, MA(10) noise at 2 % of the peak (true DC gain {true_dc:g})\n")
    print("| noise | DC gain | DC error [%] | FIT vs noise-free [%] | q | noise model | beta | NoiseWarning | Ljung-Box p | identify [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for noise in NOISES:
        m, sec, cats = run(t, y, u, noise=noise)
        fit = ctkrs.fit_index(m.predict(t[after]), y0[after])
        err = 100 * (m.dc_gain - true_dc) / true_dc
        p = m.residuals().whiteness.p_value
        print(f"| {noise} | {m.dc_gain:.4f} | {err:+.2f} | {fit:.2f} | {m.order} | {noise_cell(m)} | {m.beta:.4g} "
              f"| {'yes' if ctkrs.NoiseWarning in cats else 'no'} | {p:.3g} | {sec:.1f} |", flush=True)
    print()


def total_variation(m, span: float) -> float:
    g = m.impulse_response(np.linspace(0.0, span, TV_POINTS))
    return float(np.sum(np.abs(np.diff(g))) / np.max(np.abs(g)))


def daisy_split():
    dh = datasets.daisy_heating()
    times, values = np.array(dh.input.times), np.array(dh.input.values)
    u_fit = ctkrs.PiecewiseConstant(times[times < 1000.0], values[times < 1000.0], initial=dh.input.initial)
    return dh, u_fit, dh.t <= 1000.0, dh.t > 1000.0


def part_real() -> None:
    tc = datasets.tclab_step()
    dh, u_fit, ident, val = daisy_split()
    records = (("TCLab", tc.t, tc.y, tc.input, None), ("DaISy", dh.t[ident], dh.y[ident], u_fit, dh))
    print(f"### Bundled records, white against auto (TV on {TV_POINTS} points over [0, span]; * = beta on its lower bound)\n")
    print("| record | noise | eq. 7 cost | q | noise model | beta | beta bounds | DC gain | in-sample FIT [%] | validation FIT [%] | TV | Ljung-Box p | identify [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, t, y, u, full in records:
        span = float(np.max(t) - u.start)
        for noise in NOISES:
            m, sec, _ = run(t, y, u, noise=noise)
            star = "*" if m.at_bound["beta_lower"] else ""
            vfit = "-"
            if full is not None:
                y_hat = m.predict(full.t, input=full.input)
                vfit = f"{ctkrs.fit_index(y_hat[val], full.y[val]):.2f}"
            print(f"| {name} | {noise} | {m.neg_log_likelihood:.2f} | {m.order} | {noise_cell(m)} | {m.beta:.4g}{star} "
                  f"| [{m.beta_bounds[0]:.3g}, {m.beta_bounds[1]:.3g}] | {m.dc_gain:.4f} | {m.fit_percent:.2f} | {vfit} "
                  f"| {total_variation(m, span):.2f} | {m.residuals().whiteness.p_value:.3g} | {sec:.1f} |", flush=True)
    print()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", nargs="+", choices=("g0", "real"), default=["g0", "real"])
    ap.add_argument("--n", type=int, default=100_000, help="samples of the G0 record (default 1e5)")
    args = ap.parse_args(argv)
    if "g0" in args.part:
        part_g0(args.n)
    if "real" in args.part:
        part_real()


if __name__ == "__main__":
    main()
