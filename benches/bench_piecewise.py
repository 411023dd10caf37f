"""Piecewise-constant inputs (issue 6): cost of the output kernel and of one likelihood
evaluation for m switches at n samples, and why there is no O(n) path for m > 1.

    python benches/bench_piecewise.py [--n 5000] [--m 6 50 500] [--rank-n 800] [--identify 2000 5000]

Prints two markdown tables (three with --identify):
1. seconds for the dense O build (``cross_kernel``) and for one dense likelihood evaluation
   (``neg_log_likelihood``, build + Cholesky), q = 2, PRBS-like levels at random switch times;
   the structured sweep is shown for m = 1 (it refuses m > 1).
2. numerical rank (singular values > 1e-13 of the largest) of off-diagonal blocks O[I:, :I]
   of the superposed O: a semiseparable matrix of rank p would give <= p for every I;
3. with --identify N ...: identify end to end (orders 1-3, dense path) on N samples of a
   first-order lag (time constant span/10) driven by the same kind of train, 2 % noise, with
   its FIT against the noise-free output.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ctkrs import _core


def train(rng, m: int, span: float):
    times = np.sort(rng.uniform(0.0, 0.9 * span, m))
    times[0] = 0.0
    levels = rng.choice([-1.0, 1.0], m) * rng.uniform(0.5, 1.5, m)
    deltas = np.diff(np.concatenate([[0.0], levels]))
    return ("step", times.tolist(), deltas.tolist())


def timed(f):
    t0 = time.perf_counter()
    out = f()
    return time.perf_counter() - t0, out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=5000)
    ap.add_argument("--m", type=int, nargs="+", default=[6, 50, 500])
    ap.add_argument("--rank-n", type=int, default=800)
    ap.add_argument("--identify", type=int, nargs="*", default=[], metavar="N")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    span, q, lam, beta = 1000.0, 2, 1.0, 0.01
    t = np.sort(rng.uniform(0.0, span, args.n))
    print(f"n = {args.n}, q = {q}, beta * span = {beta * span:g}")
    print("| m | O build [s] | dense likelihood [s] | structured likelihood [s] |")
    print("|---|---|---|---|")
    for m in [1, *args.m]:
        u = train(rng, m, span)
        y = rng.normal(size=t.size)
        tb, O = timed(lambda: _core.cross_kernel(t, u, t, u, q, lam, beta))
        tau = 1e-3 * float(np.mean(np.diag(O)))
        del O
        td, _ = timed(lambda: _core.neg_log_likelihood(t, y, u, q, lam, beta, tau, "dense"))
        ts = f"{timed(lambda: _core.neg_log_likelihood(t, y, u, q, lam, beta, tau, 'structured'))[0]:.4f}" if m == 1 else "n/a (m > 1)"
        print(f"| {m} | {tb:.3f} | {td:.3f} | {ts} |", flush=True)

    n = args.rank_n
    tr = np.sort(rng.uniform(0.0, span, n))
    print(f"\nnumerical rank of O[I:, :I] (n = {n}, tolerance 1e-13):")
    print("| m | q | m (q+1) | rank at I = n/4, n/2, 3n/4 |")
    print("|---|---|---|---|")
    for m in (1, 2, 6):
        u = train(rng, m, span)
        for qq in (1, 2):
            O = _core.cross_kernel(tr, u, tr, u, qq, 1.0, beta)
            ranks = []
            for i in (n // 4, n // 2, 3 * n // 4):
                s = np.linalg.svd(O[i:, :i], compute_uv=False)
                ranks.append(int(np.sum(s > 1e-13 * s[0])))
            print(f"| {m} | {qq} | {m * (qq + 1)} | {', '.join(map(str, ranks))} |", flush=True)

    if args.identify:
        import warnings

        import ctkrs

        print("\nidentify, orders 1-3 (first-order lag, time constant span / 10, 2 % noise):")
        print("| n | m | wall [s] | q | FIT vs noise-free [%] |")
        print("|---|---|---|---|---|")
        for n in args.identify:
            for m in args.m:
                if m > 50:
                    continue  # 64 s per evaluation at n = 5000 (table 1): not an interactive case
                kind, times, deltas = train(rng, m, span)
                tt = np.sort(rng.uniform(0.0, span, n))
                tc = span / 10.0
                y0 = sum(dk * np.where(tt > tk, 1.0 - np.exp(-(tt - tk) / tc), 0.0) for tk, dk in zip(times, deltas))
                y = y0 + 0.02 * np.max(np.abs(y0)) * rng.standard_normal(n)
                u = ctkrs.PiecewiseConstant(times, np.cumsum(deltas), initial=0.0)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", ctkrs.BoundWarning)
                    wall, model = timed(lambda: ctkrs.identify(tt, y, u))
                live = tt > times[0]
                fit = ctkrs.fit_index(model.predict(tt)[live], y0[live])
                print(f"| {n} | {m} | {wall:.1f} | {model.order} | {fit:.2f} |", flush=True)


if __name__ == "__main__":
    main()
