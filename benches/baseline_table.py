"""Baseline "auto" (the offset estimated in the likelihood) against "rest" (the mean of the samples
at rest taken as exact) on simulated and real records (docs/method.md section 12).

    python benches/baseline_table.py [--seeds 10]

Simulated records: the paper's G0 from rest, 2 % white noise, so the DC gain is 40 and the
noise-free output is known; the table gives the mean absolute DC error and the mean FIT against
the noise-free output over the seeds. Real records: TCLab (DC gain against the published 0.31) and
DaISy (validation FIT on t > 1000 s after identifying on t <= 1000 s).
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

import ctkrs
from ctkrs import datasets

from bench_grid import daisy_split, simulate

BASELINES = ("auto", "rest")


def staircase(rng: np.random.Generator, n_rest: int):
    """4 levels on [0, 10] s, 1000 random samples, n_rest of them before the first switch."""
    t = np.sort(np.concatenate([rng.uniform(0.0, 0.5, n_rest), rng.uniform(0.5, 10.0, 1000 - n_rest)]))
    return t, ctkrs.PiecewiseConstant([0.5, 3.0, 5.5, 8.0], [1.0, -0.5, 2.0, 0.5], initial=0.0)


def multisine(rng: np.random.Generator):
    """One level per sample, 1024 uniform samples over 10 s (the first at the first switch's time)."""
    t = np.linspace(0.0, 10.0, 1024)
    f = np.array([0.1, 0.3, 0.7, 1.5, 3.0])
    level = np.sin(2 * np.pi * f[:, None] * t[None, :] + rng.uniform(0, 2 * np.pi, (f.size, 1))).sum(0)
    return t, ctkrs.PiecewiseConstant(t[1:], level[1:], initial=0.0)


def prbs(rng: np.random.Generator):
    """10^4 random samples, a switch every 0.02 s between 0 and 1."""
    t = np.sort(rng.uniform(0.0, 10.0, 10_000))
    sw = np.arange(0.02, 10.0, 0.02)
    return t, ctkrs.PiecewiseConstant(sw, rng.choice([0.0, 1.0], sw.size), initial=0.0)


def simulated(name: str, make, seeds: int) -> None:
    err = {b: [] for b in BASELINES}
    fit = {b: [] for b in BASELINES}
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        t, u = make(rng)
        y0 = simulate(t, u)
        y = y0 + 0.02 * np.abs(y0).max() * rng.standard_normal(t.size)
        for b in BASELINES:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                m = ctkrs.identify(t, y, u, baseline=b)
            err[b].append(abs(m.dc_gain / 40.0 - 1.0) * 100)
            fit[b].append(ctkrs.fit_index(m.predict(t), y0))
    cells = " | ".join(f"{np.mean(err[b]):.2f} / {np.max(err[b]):.2f} | {np.mean(fit[b]):.2f}" for b in BASELINES)
    print(f"| {name} | {seeds} | {cells} |", flush=True)


def paper_step(n_rest_window: float):
    def make(rng: np.random.Generator):
        t = np.sort(rng.uniform(0.5 - n_rest_window, 10.0, 2000))
        return t, ctkrs.PiecewiseConstant([0.5], [1.25], initial=0.0)
    return make


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    args = ap.parse_args()
    print("Simulated (G0 from rest, 2 % noise): mean / max |DC error| [%], mean FIT [%] against the noise-free output")
    print()
    print("| record | seeds | auto: DC err mean / max | auto: FIT | rest: DC err mean / max | rest: FIT |")
    print("|---|---|---|---|---|---|")
    simulated("step at 0.5 s, 2000 samples, ~100 at rest", paper_step(0.5), args.seeds)
    simulated("step at 0.5 s, 2000 samples, ~2 at rest", paper_step(0.005), args.seeds)
    simulated("4-level staircase, 1000 samples, 50 at rest", lambda r: staircase(r, 50), args.seeds)
    simulated("4-level staircase, 1000 samples, 2 at rest", lambda r: staircase(r, 2), args.seeds)
    simulated("multisine, 1024 samples, 1 at rest", multisine, args.seeds)
    simulated("PRBS, 10^4 samples, ~20 at rest", prbs, args.seeds)
    print()
    print("Real records")
    print()
    print("| record | noise | auto | rest |")
    print("|---|---|---|---|")
    for drop in (True, False):
        rec = datasets.tclab_step(remove_dropout=drop)
        cells = []
        for b in BASELINES:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                m = ctkrs.identify(rec.t, rec.y, rec.input, baseline=b)
            cells.append(f"DC {m.dc_gain:.4f} (published 0.31), FIT {m.fit_percent:.2f} %, baseline {m.baseline:.3f}")
        print(f"| TCLab step{'' if drop else ', dropout kept'} | auto | {' | '.join(cells)} |", flush=True)
    rec, u_fit, ident, val = daisy_split()
    for noise in ("white", "auto"):
        cells = []
        for b in BASELINES:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                m = ctkrs.identify(rec.t[ident], rec.y[ident], u_fit, noise=noise, baseline=b)
            vf = ctkrs.fit_index(m.predict(rec.t[val], rec.input), rec.y[val])
            cells.append(f"validation FIT {vf:.2f} %, DC {m.dc_gain:.3f}, baseline {m.baseline:.3f}")
        print(f"| DaISy | {noise} | {' | '.join(cells)} |", flush=True)


if __name__ == "__main__":
    main()
