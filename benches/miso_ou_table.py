"""Two inputs with coloured noise (issue 22 item 4, docs/method.md section 10.4): DC gains, their
z-scores against the posterior std and the wall time, noise="white" against the default "auto",
on the records of tests/test_miso_ou.py (OU noise, seeds 1-4) and on white-noise records of the
same plant (where auto must keep white noise and cost about what white does).

    python benches/miso_ou_table.py [--seeds 4] [--long]

``--long`` adds one OU record of 10^5 samples (the OU search then runs on 5000 of them).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import ctkrs  # noqa: E402
from test_miso import K1, K2, prbs, response, staircase, step1, step2  # noqa: E402
from test_miso_ou import ou_noise, two_input_record  # noqa: E402


def white_record(seed: int, n: int = 1500, span: float = 300.0):
    rng = np.random.default_rng(100 + seed)
    t = np.sort(rng.uniform(0.0, span, n))
    u1, u2 = prbs(rng, 1.0, span - 10.0, 2.0), staircase(rng, 3.0, span, 1.25)
    y0 = response(step1, u1, t) + response(step2, u2, t)
    return t, 3.0 + y0 + 0.01 * rng.standard_normal(n), y0, (u1, u2)


def long_record(n: int):
    rng = np.random.default_rng(7)
    span = n / 5.0
    t = np.sort(rng.uniform(0.0, span, n))
    u1, u2 = prbs(rng, 1.0, span - 10.0, 2.0), staircase(rng, 3.0, span, 1.25)
    y0 = response(step1, u1, t) + response(step2, u2, t)
    return t, 3.0 + y0 + ou_noise(rng, t, 0.01, 3.0) + 0.005 * rng.standard_normal(n), y0, (u1, u2)


def row(name: str, rec, noise: str) -> None:
    t, y, y0, us = rec
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = ctkrs.identify(t, y, list(us), noise=noise)
    wall = time.perf_counter() - start
    g = m.dc_gains
    z = [(gi - k) / ch.dc_gain_std for gi, k, ch in zip(g, (K1, K2), m.channels)]
    fit = ctkrs.fit_index(m.predict(t) - m.baseline, y0)
    print(f"| {name} | {t.size} | {noise} | {m.noise} | {100 * (g[0] / K1 - 1):+.2f} % / {100 * (g[1] / K2 - 1):+.2f} % "
          f"| {z[0]:+.2f} / {z[1]:+.2f} | {fit:.2f} | {m.residuals().whiteness.white} | {wall:.1f} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--long", action="store_true")
    a = ap.parse_args()
    print("| record | n | noise asked | chosen | DC error (ch 0 / ch 1) | z = error / std | FIT vs noise-free [%] | white residuals | wall [s] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for seed in range(1, a.seeds + 1):
        rec = two_input_record(seed)
        for noise in ("white", "auto"):
            row(f"OU noise, seed {seed}", rec, noise)
    for seed in range(1, a.seeds + 1):
        rec = white_record(seed)
        for noise in ("white", "auto"):
            row(f"white noise, seed {seed}", rec, noise)
    if a.long:
        rec = long_record(100_000)
        for noise in ("white", "auto"):
            row("OU noise, long", rec, noise)


if __name__ == "__main__":
    main()
