"""Time ctkrs.identify end to end and print a table.

    python benches/bench_identify.py            # paper scenario, several n, both paths
    python benches/bench_identify.py --long     # adds 1e5 and 1e6 random non-uniform samples (structured)
"""

from __future__ import annotations

import argparse
import resource
import time
import warnings

import numpy as np

import ctkrs
from ctkrs.datasets import paper_scenario


def run(n: int, method: str, uniform: bool) -> tuple[float, float, float, int]:
    t, y, y0 = paper_scenario(n, uniform=uniform, seed=n)
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = ctkrs.identify(t, y, ctkrs.Step(0.5, 1.25), method=method)
    wall = time.perf_counter() - start
    idx = np.linspace(0, n - 1, min(n, 20000)).astype(int)
    return wall, ctkrs.fit_index(m.predict(t[idx]), y0[idx]), m.dc_gain, m.order


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--long", action="store_true")
    ap.add_argument("--dense-max", type=int, default=2000)
    args = ap.parse_args()
    cases = [(n, m, u) for n in (500, 1000, 2000) for m in ("structured", "dense") for u in (True, False)]
    cases = [c for c in cases if c[1] != "dense" or c[0] <= args.dense_max]
    if args.long:
        cases += [(10**5, "structured", False), (10**6, "structured", False)]
    print(f"{'n':>9} {'method':>10} {'sampling':>9} {'wall [s]':>9} {'FIT [%]':>8} {'DC gain':>8} {'q':>2}")
    for n, meth, uni in cases:
        wall, fit, dc, q = run(n, meth, uni)
        print(f"{n:>9} {meth:>10} {'uniform' if uni else 'random':>9} {wall:>9.3f} {fit:>8.2f} {dc:>8.3f} {q:>2}", flush=True)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS of this process: {rss:.0f} MiB")


if __name__ == "__main__":
    main()
