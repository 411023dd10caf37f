"""Issue 22 item 4, measured: noise="auto" for one input on the lag grid. The grid's single-input
search has white noise only; when the white fit's residuals fail the whiteness test, "auto" now fits
the several-input search with this one channel under "auto" (white or OU by BIC, docs/method.md
10.4) and keeps its OU model when BIC chooses it. Prints a markdown table.

    python benches/grid_auto_ou_table.py

Rows: the bundled DaISy heating record, and simulated records that take the lag grid (a PRBS or a logged staircase into 1.5 / (5 s + 1) or -0.8 / ((8 s + 1)(2 s + 1)),
random sample times) with white noise and with OU noise (std 0.1, correlation time 2-6 s) plus 2 %
white noise, three seeds of 3000 samples and one of 50 000 (the OU search's window path). Each row: the noise model the default chose, DC against the truth, the
FIT of predict(t) against the noise-free output, identify's time; and the same for
noise="white" (what "auto" gave before on the grid).
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np

import ctkrs
from ctkrs import datasets

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_miso import K1, K2, prbs, response, staircase, step1, step2  # noqa: E402
from test_miso_ou import ou_noise  # noqa: E402


def simulated(kind: str, seed: int, ou: bool, n: int = 3000):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 300.0, n))
    if kind == "prbs":
        u, step, k = prbs(rng, 1.0, 290.0, 2.0), step1, K1
    else:
        u, step, k = staircase(rng, 3.0, 300.0, 1.0), step2, K2
    y0 = 1.0 + response(step, u, t)
    e = 0.02 * rng.standard_normal(n) + (ou_noise(rng, t, 0.1, 2.0 + 2.0 * (seed % 3)) if ou else 0.0)
    return t, y0 + e, y0, u, k


def fit_pct(y, y0):
    return 100.0 * (1.0 - np.linalg.norm(y - y0) / np.linalg.norm(y0 - y0.mean()))


def run(t, y, u, **kw):
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = ctkrs.identify(t, y, u, **kw)
    return m, time.perf_counter() - t0


def main() -> None:
    rows = []
    d = datasets.daisy_heating()
    rows.append(("DaISy heating (801 samples)", d.t, d.y, None, d.input, None))
    for ou in (False, True):
        for kind in ("prbs", "staircase"):
            for seed in range(3):
                t, y, y0, u, k = simulated(kind, seed, ou)
                rows.append((f"{kind}, {'OU' if ou else 'white'} noise, seed {seed}", t, y, y0, u, k))
        t, y, y0, u, k = simulated("prbs", 0, ou, n=50_000)
        rows.append((f"prbs, {'OU' if ou else 'white'} noise, 50 000 samples", t, y, y0, u, k))
    print("| record | auto: noise | DC (truth) | FIT [%] | s | white: DC | FIT [%] | s |\n|---|---|---|---|---|---|---|---|")
    for label, t, y, y0, u, k in rows:
        auto, ta = run(t, y, u)
        white, tw = run(t, y, u, noise="white")
        f = lambda m: f"{fit_pct(m.predict(t), y0):.2f}" if y0 is not None else "-"  # noqa: E731
        truth = f" ({k:g})" if k is not None else ""
        print(f"| {label} | {auto.noise} ({auto.method}) | {auto.dc_gain:.4g}{truth} | {f(auto)} | {ta:.2f} | "
              f"{white.dc_gain:.4g} | {f(white)} | {tw:.2f} |", flush=True)


if __name__ == "__main__":
    main()
