"""Time ctkrs.identify end to end and print a table.

    python benches/bench_identify.py            # paper scenario, several n, both paths
    python benches/bench_identify.py --long     # issue 16: two records of 10^6 random samples, orders 1-3
    python benches/bench_identify.py --long --huge   # adds 10^7 samples of the long-tail record

``--long`` times the paper's record and a long-tail record (a step into a third-order plant that
settles within 5 % of the span, then a settled tail), both with 10^6 uniformly random samples,
and prints the wall and CPU time (the machine may be shared: CPU time is the steadier figure),
the FIT against the noise-free response, and per order the iterations and full-record evaluations of the search. ``--huge`` runs
the long-tail record at 10^7 samples in a child process, so its peak RSS is its own.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
import warnings

import numpy as np

import ctkrs
from ctkrs.datasets import paper_scenario

# The long-tail plant: K / ((T1 s + 1)(T2 s + 1)(T3 s + 1)), a unit step at TAIL_STEP, span
# [0, TAIL_SPAN]; it settles (2 %) within 4.4 % of the span (settling_fraction).
TAIL_GAIN, TAIL_T, TAIL_STEP, TAIL_SPAN = 3.0, (2.0, 1.0, 0.5), 1.0, 220.0


def tail_response(t: np.ndarray) -> np.ndarray:
    """Noise-free step response of the long-tail plant (partial fractions, distinct poles)."""
    s = np.clip(t - TAIL_STEP, 0.0, None)
    y = np.ones_like(s)
    for i, ti in enumerate(TAIL_T):
        a = ti ** (len(TAIL_T) - 1) / np.prod([ti - tj for j, tj in enumerate(TAIL_T) if j != i])
        y -= a * np.exp(-s / ti)
    return TAIL_GAIN * y


def tail_scenario(n: int, seed: int, noise: float = 0.02) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n uniformly random samples of the long-tail record, white noise of `noise` x the peak."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, TAIL_SPAN, n))
    y0 = tail_response(t)
    return t, y0 + noise * np.max(np.abs(y0)) * rng.standard_normal(n), y0


def settling_fraction() -> float:
    """The 2 % settling time after the step, as a fraction of the span."""
    s = np.linspace(0.0, TAIL_SPAN, 2_000_001)
    y = tail_response(s + TAIL_STEP)
    outside = np.nonzero(np.abs(y - TAIL_GAIN) > 0.02 * TAIL_GAIN)[0]
    return float(s[outside[-1]] / TAIL_SPAN)


def run(n: int, method: str, uniform: bool) -> tuple[float, float, float, int]:
    t, y, y0 = paper_scenario(n, uniform=uniform, seed=n)
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = ctkrs.identify(t, y, ctkrs.Step(0.5, 1.25), method=method)
    wall = time.perf_counter() - start
    idx = np.linspace(0, n - 1, min(n, 20000)).astype(int)
    return wall, ctkrs.fit_index(m.predict(t[idx]), y0[idx]), m.dc_gain, m.order


def run_long(record: str, n: int, noise: str) -> dict:
    """identify on one long record (orders 1-3, structured): wall time, FIT, per-order search."""
    if record == "paper":
        t, y, y0 = paper_scenario(n, uniform=False, seed=n)
        step = ctkrs.Step(0.5, 1.25)
    else:
        t, y, y0 = tail_scenario(n, seed=n)
        step = ctkrs.Step(TAIL_STEP, 1.0)
    start, cpu = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = ctkrs.identify(t, y, step, orders=(1, 2, 3), method="structured", noise=noise)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    idx = np.linspace(0, n - 1, min(n, 20000)).astype(int)
    return {
        "record": record,
        "n": n,
        "wall": wall,
        "cpu": cpu,
        "fit": ctkrs.fit_index(m.predict(t[idx]), y0[idx]),
        "q": m.order,
        "noise": m.noise,
        "per_order": m.per_order,
        "rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def print_long(r: dict) -> None:
    print(f"{r['record']:>6} n = {r['n']:.0e}: wall {r['wall']:.2f} s (CPU {r['cpu']:.2f} s), FIT {r['fit']:.2f} %, q = {r['q']}, "
          f"noise {r['noise']}, peak RSS {r['rss_mib']:.0f} MiB", flush=True)
    for o in r["per_order"]:
        print(f"       q = {o['order']}: {o['iterations']:>3} iterations, {o['evaluations']:>3} full-record evaluations, "
              f"converged {o['converged']}, |grad| {o['grad_norm']:.2e}, -2 ln L {o['neg_log_likelihood']:.6f}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--long", action="store_true", help="the issue 16 records at 10^6 samples")
    ap.add_argument("--huge", action="store_true", help="with --long: the long-tail record at 10^7 samples too")
    ap.add_argument("--noise", default="auto", choices=("auto", "white", "ou"))
    ap.add_argument("--dense-max", type=int, default=2000)
    ap.add_argument("--one", nargs=2, metavar=("RECORD", "N"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(run_long(args.one[0], int(args.one[1]), args.noise)))
        return
    if args.long:
        print(f"long-tail record: settles (2 %) within {100 * settling_fraction():.1f} % of the span")
        for record in ("paper", "tail"):
            print_long(run_long(record, 10**6, args.noise))
        if args.huge:
            out = subprocess.run([sys.executable, __file__, "--noise", args.noise, "--one", "tail", str(10**7)],
                                 check=True, capture_output=True, text=True).stdout
            print_long(json.loads(out))
        return
    cases = [(n, m, u) for n in (500, 1000, 2000) for m in ("structured", "dense") for u in (True, False)]
    cases = [c for c in cases if c[1] != "dense" or c[0] <= args.dense_max]
    print(f"{'n':>9} {'method':>10} {'sampling':>9} {'wall [s]':>9} {'FIT [%]':>8} {'DC gain':>8} {'q':>2}")
    for n, meth, uni in cases:
        wall, fit, dc, q = run(n, meth, uni)
        print(f"{n:>9} {meth:>10} {'uniform' if uni else 'random':>9} {wall:>9.3f} {fit:>8.2f} {dc:>8.3f} {q:>2}", flush=True)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS of this process: {rss:.0f} MiB")


if __name__ == "__main__":
    main()
