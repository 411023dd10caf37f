"""Student-t noise on the lag grid (docs/method.md 14.7): logged PRBS inputs into two plants, clean
and with 0.5 % glitches (half dropouts to 0, half spikes of +-20 noise std), at 2 x 10^4, 10^5 and
(with --big) 10^6 random sample times: identify with the defaults (noise "auto") against
noise="white". DC error, FIT of predict(t) against the noise-free output (exact:
ctkrs.simulate.simulate), outliers found / glitches put in, wall and CPU seconds.

    python benches/grid_student_table.py [--big] [--sizes 20000,100000]
"""

import argparse
import time
import warnings

import control
import numpy as np

import ctkrs
from ctkrs import datasets
from ctkrs.simulate import simulate

PLANTS = {
    "G0 (paper, 3 poles)": datasets.paper_system(),
    "2 / (s^2 + 1.2 s + 1)": control.tf([2.0], [1.0, 1.2, 1.0]),
}


def record(G, n, seed, share):
    rng = np.random.default_rng(seed)
    span = 10.0 if G is PLANTS["G0 (paper, 3 poles)"] else 200.0
    clock = span / 200
    t = np.sort(rng.uniform(0.0, span, n))
    switch = np.arange(clock, span, clock)
    u = ctkrs.PiecewiseConstant(switch, rng.choice([-1.0, 1.0], switch.size), initial=0.0)
    y0 = simulate(G, t, u)
    sd = 0.01 * np.abs(y0).max()
    y = y0 + sd * rng.standard_normal(n)
    bad = np.sort(rng.choice(np.flatnonzero(t > 2 * clock), int(share * n), replace=False))
    half = bad.size // 2
    y[bad[:half]] = 0.0
    y[bad[half:]] += 20.0 * sd * rng.choice([-1.0, 1.0], bad.size - half)
    return t, y, y0, u, bad


def run(G, t, y, y0, u, noise):
    w0, c0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = ctkrs.identify(t, y, u, noise=noise)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    dc = float(control.dcgain(G))
    return m, 100 * (m.dc_gain / dc - 1), ctkrs.fit_index(m.predict(t), y0), wall, cpu


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--big", action="store_true", help="also 10^6 samples")
    ap.add_argument("--sizes", default="20000,100000")
    a = ap.parse_args()
    sizes = [int(s) for s in a.sizes.split(",")] + ([1_000_000] if a.big else [])
    print("| plant | samples | glitches | default: noise, DC err, FIT, outliers found / in | default [s wall / cpu] | white: DC err, FIT | white [s wall / cpu] | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for name, G in PLANTS.items():
        for n in sizes:
            for share in (0.0, 0.005):
                t, y, y0, u, bad = record(G, n, 1, share)
                m, dc, fit, wall, cpu = run(G, t, y, y0, u, "auto")
                _, dcw, fitw, wallw, cpuw = run(G, t, y, y0, u, "white")
                found = np.isin(t[bad], m.outliers).sum()
                print(f"| {name} | {n} | {bad.size} | {m.noise}, {dc:+.2f} %, {fit:.2f} %, {found} / {bad.size} "
                      f"(+{m.outliers.size - found} other) | {wall:.1f} / {cpu:.1f} | {dcw:+.2f} %, {fitw:.2f} % | "
                      f"{wallw:.1f} / {cpuw:.1f} | {wall / wallw:.1f}x |", flush=True)


if __name__ == "__main__":
    main()
