"""Dense vs structured: one likelihood evaluation (eq. 7) at several n, and the ratio.

    python benches/bench_ratio.py [n ...]      # default 100 300 1000 4000 8000
"""

from __future__ import annotations

import sys
import time

import numpy as np

from ctkrs import _core


def best_time(f, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    ns = [int(x) for x in sys.argv[1:]] or [100, 300, 1000, 4000, 8000]
    rng = np.random.default_rng(0)
    inp = ("step", [0.0], [1.0])
    print(f"{'n':>6} {'dense [s]':>10} {'structured [s]':>15} {'ratio':>8} {'rel. diff':>10}")
    for n in ns:
        t = np.sort(rng.uniform(0, 10, n))
        y = 1 - np.exp(-t / 2) + 0.01 * rng.standard_normal(n)
        args = (t, y, inp, 2, 1.0, 0.8, 1e-3)
        reps = 3 if n <= 4000 else 1
        dense = best_time(lambda: _core.neg_log_likelihood(*args, "dense"), reps)
        structured = best_time(lambda: _core.neg_log_likelihood(*args, "structured"), 20)
        d, s = _core.neg_log_likelihood(*args, "dense"), _core.neg_log_likelihood(*args, "structured")
        print(f"{n:>6} {dense:>10.4f} {structured:>15.6f} {dense / structured:>8.0f} {abs(d - s) / abs(d):>10.1e}", flush=True)


if __name__ == "__main__":
    main()
