"""Heavy-tailed noise (issue 23, docs/method.md section 14): what noise="auto" chooses, which samples
it flags and what it costs, on clean and glitched records, real and simulated.

    python benches/student_table.py            # markdown table
    python benches/student_table.py --long     # adds 10^5 and 10^6 samples (minutes)

Rows: the bundled TCLab file raw (one sensor dropout) and with the dropout removed, the DaISy
heating record, the paper scenario (G0, 2000 samples) clean and with 4 glitches of 25 noise std at
random samples, a 20 000-sample unit step into 2 / (1.5 s + 1) with 5 glitches of 75 noise std, and
(--long) that record at 10^5 and 10^6 samples. Each row: the model "auto" chose, the outliers
against the glitches put in, DC against the truth, the FIT on the other samples, identify's time
with "auto" and with "white".
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import ctkrs
from ctkrs import Step, datasets


def glitched_step(n: int, glitches: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """y = 2 (1 - exp(-t / 1.5)) + 0.02 noise at n random times on (0, 60], `glitches` samples -1.5."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 60, n))
    y = 2 * (1 - np.exp(-t / 1.5)) + 0.02 * rng.standard_normal(n)
    bad = (np.arange(1, glitches + 1) * n) // (glitches + 1)
    y[bad] -= 1.5
    return t, y, t[bad]


def paper_glitched(seed: int, glitches: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t, y, y0 = datasets.paper_scenario(2000, uniform=seed % 2 == 0, seed=seed)
    rng = np.random.default_rng(seed)
    bad = np.sort(rng.choice(np.flatnonzero(t > 1.0), glitches, replace=False)) if glitches else np.zeros(0, int)
    y = y.copy()
    y[bad] += rng.choice([-1, 1], bad.size) * 0.5 * np.max(np.abs(y0))
    return t, y, t[bad]


def timed(t, y, u, noise):
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = ctkrs.identify(t, y, u, noise=noise)
    return m, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--long", action="store_true", help="add the 10^5 and 10^6 sample records")
    args = ap.parse_args()
    rows = []
    raw, clean = datasets.tclab_step(remove_dropout=False), datasets.tclab_step()
    rows.append(("TCLab raw (dropout at 93.8 s)", raw.t, raw.y, raw.input, np.array([93.82]), 0.31))
    rows.append(("TCLab, dropout removed", clean.t, clean.y, clean.input, np.zeros(0), 0.31))
    d = datasets.daisy_heating()
    rows.append(("DaISy heating", d.t, d.y, d.input, np.zeros(0), None))
    for seed in (0, 1, 2):
        for g in (0, 4):
            t, y, bad = paper_glitched(seed, g)
            rows.append((f"paper scenario seed {seed}, {g} glitches", t, y, Step(0.5, 1.25), bad, 40.0))
    sizes = [20_000] + ([100_000, 1_000_000] if args.long else [])
    for n in sizes:
        t, y, bad = glitched_step(n, 5)
        rows.append((f"step, {n} samples, 5 glitches", t, y, Step(0, 1), bad, 2.0))
        t, y, _ = glitched_step(n, 0)
        rows.append((f"step, {n} samples, clean", t, y, Step(0, 1), np.zeros(0), 2.0))
    print("| record | auto chose | outliers found / put in | DC (truth) | FIT [%] | auto [s] | white [s] |")
    print("|---|---|---|---|---|---|---|")
    for name, t, y, u, bad, dc in rows:
        m, ta = timed(t, y, u, "auto")
        _, tw = timed(t, y, u, "white")
        hit = np.isin(np.round(m.outliers, 2), np.round(bad, 2)).sum()
        found = f"{m.outliers.size} / {bad.size}" + (f" ({hit} of them)" if bad.size else "")
        nu = f", nu = {m.nu:g}" if m.nu else ""
        truth = f" ({dc:g})" if dc is not None else ""
        print(f"| {name} | {m.noise}{nu} | {found} | {m.dc_gain:.4g}{truth} | {m.fit_percent:.2f} | {ta:.2f} | {tw:.2f} |",
              flush=True)


if __name__ == "__main__":
    main()
