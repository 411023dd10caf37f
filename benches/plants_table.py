"""Issue 24 items 2-3, measured: identify with the defaults on several plants and time scales, not
one record. Prints markdown tables.

    python benches/plants_table.py [--quick] [--seed 0] [--record PLANT INPUT N]

Plants: a seeded random family of five stable plants, G(s) = K prod p_i / (s + p_i) (times
wn^2 / (s^2 + 2 zeta wn s + wn^2) for the resonant ones), DC gain K known. 1-3 real poles
log-uniform over [0.05, 50] rad/s, the first pole of plant k drawn from the k-th fifth of that
range (log scale) so that the family covers the three decades; plants 1 and 3 have a resonant pair
(wn log-uniform over the same range, zeta uniform over [0.1, 0.3]). Span: the settling time
4 / (slowest decay rate) times a tail factor log-uniform over [3, 30] (a fast system logged long:
the settled tail is most of the record).
Inputs: a unit step at t = 0, and a PRBS of levels +-1 (from 0 before t = 0) switching at random
multiples of a bit time 1 / (slowest decay rate) (each bit flips with probability 1/2).
Outputs: the exact response (the partial-fraction sum, below; checked against ctkrs.simulate on a
short record at start-up, which is exact but too slow for 10^6 samples, minutes) at n uniformly
random times on [0, span], plus white noise of std 1 % of the noise-free output's range.
Each row: ctkrs.identify(t, y, u) with the defaults; wall (perf_counter) and CPU time
(process_time: every thread of the process), the load average at the start of the call, the
method, noise model and q chosen, FIT (eq. 27, ctkrs.fit_index) of model.predict(t) against the
noise-free output, the DC gain error, and the warnings raised (counted, never fatal).
Per stage, on the slowest record at the largest n run (each identify the best of two calls):
identify(noise="white") against the default (the difference is the OU search), the residual check
(model.residuals(), recomputed) and one band (model.step_response(t, std=True) on 200 points).
The reference workload (a fixed Cholesky) at the start and the end says how fast the machine was.
"""

from __future__ import annotations

import argparse
import os
import resource
import time
import warnings
from collections import Counter

import numpy as np
from scipy import signal

import ctkrs

LO, HI = 0.05, 50.0
N_PLANTS = 5
RESONANT = (1, 3)
BAND_POINTS = 200


def load() -> str:
    return "{:.2f}/{:.2f}/{:.2f}".format(*os.getloadavg())


def reference() -> str:
    """A fixed workload (Cholesky of a 1500 x 1500 SPD matrix, best of 3 wall times): this machine's
    speed varies between runs (measured: CPU time of the same identify call 1.5-2x apart an hour
    apart, at the same load), so a table's times compare with another's only through this."""
    a = np.random.default_rng(0).standard_normal((1500, 1500))
    a = a @ a.T + 1500 * np.eye(1500)
    best = min(timed(lambda: np.linalg.cholesky(a))[1] for _ in range(3))
    return f"{1e3 * best:.0f} ms"


def plant_family(seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    edges = np.linspace(np.log(LO), np.log(HI), N_PLANTS + 1)
    plants = []
    for k in range(N_PLANTS):
        n_real = int(rng.integers(1, 4))
        poles = [float(np.exp(rng.uniform(edges[k], edges[k + 1])))]
        poles += [float(np.exp(rng.uniform(np.log(LO), np.log(HI)))) for _ in range(n_real - 1)]
        den = np.array([1.0])
        for p in poles:
            den = np.polymul(den, [1.0, p])
        dc_den = float(np.prod(poles))
        rates = list(poles)
        res = None
        if k in RESONANT:
            wn, zeta = float(np.exp(rng.uniform(np.log(LO), np.log(HI)))), float(rng.uniform(0.1, 0.3))
            den = np.polymul(den, [1.0, 2 * zeta * wn, wn * wn])
            dc_den *= wn * wn
            rates.append(zeta * wn)
            res = (wn, zeta)
        K = float(rng.uniform(0.5, 5.0))
        slow = min(rates)
        span = 4.0 / slow * float(np.exp(rng.uniform(np.log(3.0), np.log(30.0))))
        plants.append(dict(k=k, poles=poles, res=res, K=K, num=np.array([K * dc_den]), den=den,
                           slow=slow, span=span))
    return plants


def describe(p: dict) -> str:
    s = ", ".join(f"{x:.3g}" for x in sorted(p["poles"]))
    if p["res"]:
        s += f"; wn {p['res'][0]:.3g}, zeta {p['res'][1]:.2f}"
    return s


def exact_output(p: dict, t: np.ndarray, times: np.ndarray, values: np.ndarray, initial: float) -> np.ndarray:
    """Response from rest of G to the piecewise-constant input at the times t (any order): with
    G(s) = sum r_i / (s - p_i) (distinct poles), y(t) = K u(t) + sum_i (r_i / p_i) z_i(t), where
    z_i(t) = sum over switches t_k <= t of du_k exp(p_i (t - t_k)), propagated switch to switch
    (no growing exponentials). The level before the first switch is `initial` (taken as 0)."""
    r, poles, _ = signal.residue(p["num"], p["den"])
    du = np.diff(np.concatenate([[initial], values]))
    k = np.searchsorted(times, t, side="right") - 1  # the last switch at or before t (-1: none)
    u = np.where(k >= 0, values[np.maximum(k, 0)], initial)
    y = p["K"] * u
    gaps = np.diff(times)
    for ri, pi in zip(r, poles):
        z = np.empty(len(times), complex)
        acc = 0.0 + 0.0j
        for j in range(len(times)):
            acc = (acc * np.exp(pi * gaps[j - 1]) if j else 0.0) + du[j]
            z[j] = acc
        kk = np.maximum(k, 0)
        term = (ri / pi) * z[kk] * np.exp(pi * (t - times[kk]))
        y = y + np.where(k >= 0, term.real, 0.0)
    return y


def prbs(p: dict, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    bit = 1.0 / p["slow"]
    nbits = int(np.ceil(p["span"] / bit))
    flips = rng.random(nbits) < 0.5
    flips[0] = True  # the first bit starts the signal at t = 0
    times = bit * np.flatnonzero(flips)
    values = np.resize([1.0, -1.0], len(times))
    return times, values


def record(p: dict, n: int, kind: str, seed: int):
    rng = np.random.default_rng([seed, p["k"], n, kind == "prbs"])
    t = np.sort(rng.uniform(0.0, p["span"], n))
    if kind == "step":
        times, values = np.array([0.0]), np.array([1.0])
        u = ctkrs.Step(0.0, 1.0)
    else:
        times, values = prbs(p, rng)
        u = ctkrs.PiecewiseConstant(times, values, initial=0.0)
    y0 = exact_output(p, t, times, values, 0.0)
    y = y0 + 0.01 * (y0.max() - y0.min()) * rng.standard_normal(n)
    return t, y, y0, u


def check_exact(plants: list[dict], seed: int) -> float:
    """Largest |exact_output - ctkrs.simulate| / range over short records of every plant and input."""
    import control
    from ctkrs.simulate import simulate

    worst = 0.0
    for p in plants:
        sys = control.tf(p["num"], p["den"])
        for kind in ("step", "prbs"):
            t, _, y0, u = record(p, 2000, kind, seed)
            ref = simulate(sys, t, u)
            worst = max(worst, float(np.max(np.abs(ref - y0)) / (ref.max() - ref.min())))
    return worst


def timed(f):
    w0, c0 = time.perf_counter(), time.process_time()
    out = f()
    return out, time.perf_counter() - w0, time.process_time() - c0


def identify(t, y, u, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        (m, wall, cpu) = timed(lambda: ctkrs.identify(t, y, u, **kw))
    return m, wall, cpu, Counter(w.category.__name__ for w in caught)


def warn_cell(c: Counter) -> str:
    return ", ".join(f"{k.replace('Warning', '')} {v}" for k, v in sorted(c.items())) or "-"


def row(p: dict, n: int, kind: str, seed: int) -> dict:
    """identify with the defaults on one record: its table row (printed) and its times."""
    t, y, y0, u = record(p, n, kind, seed)
    ld = os.getloadavg()[0]
    m, wall, cpu, w = identify(t, y, u)
    fit = ctkrs.fit_index(m.predict(t), y0)
    dc = 100.0 * (m.dc_gain - p["K"]) / p["K"]
    print(f"| P{p['k']} | {n:.0e} | {kind} | {wall:.2f} | {cpu:.2f} | {ld:.2f} | {m.method} | {m.noise} "
          f"| {m.order} | {fit:.2f} | {dc:+.2f} | {warn_cell(w)} |", flush=True)
    return dict(p=p, n=n, kind=kind, wall=wall, cpu=cpu)


def one(p: dict, kind: str, n: int, seed: int) -> None:
    print(f"## one record (seed {seed}; load average at start: {load()}; reference workload: {reference()})\n")
    print(HEADER)
    row(p, n, kind, seed)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\npeak RSS of the process (the record's arrays included): {rss:.0f} MB")


HEADER = ("| plant | n | input | wall [s] | CPU [s] | load 1 min | method | noise | q | FIT vs noise-free [%] | DC error [%] | warnings |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="10^5 samples only")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--record", nargs=3, metavar=("PLANT", "INPUT", "N"),
                    help="one record only, e.g. 1 step 1e7 (the 10^7 target): its row and the peak RSS")
    a = ap.parse_args()
    if a.record:
        one(plant_family(a.seed)[int(a.record[0])], a.record[1], int(float(a.record[2])), a.seed)
        return
    ns = (10**5,) if a.quick else (10**5, 10**6)
    plants = plant_family(a.seed)

    print(f"## ctkrs.identify, defaults, several plants (seed {a.seed}; load average 1/5/15 min at start: {load()}; "
          f"reference workload: {reference()})\n")
    print("| plant | real poles [rad/s]; resonant pair | DC gain | span [s] | slowest decay rate x span |")
    print("|---|---|---|---|---|")
    for p in plants:
        print(f"| P{p['k']} | {describe(p)} | {p['K']:.3g} | {p['span']:.4g} | {p['slow'] * p['span']:.3g} |")
    print(f"\nexact response vs ctkrs.simulate (2000 samples, every plant and input): "
          f"max error / range = {check_exact(plants, a.seed):.1e}\n", flush=True)

    # warm-up: the first residual check imports scipy.stats (about a second); not the bench's
    tw, yw, _, uw = record(plants[0], 2000, "step", a.seed)
    identify(tw, yw, uw)

    print(HEADER)
    rows = [row(p, n, kind, a.seed) for n in ns for p in plants for kind in ("step", "prbs")]
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\npeak RSS of the process: {rss:.0f} MB\n")

    print("| n | input | median wall [s] | worst wall [s] (plant) | median CPU [s] | worst CPU [s] |")
    print("|---|---|---|---|---|---|")
    for n in ns:
        for kind in ("step", "prbs"):
            g = [r for r in rows if r["n"] == n and r["kind"] == kind]
            worst = max(g, key=lambda r: r["wall"])
            print(f"| {n:.0e} | {kind} | {np.median([r['wall'] for r in g]):.2f} | {worst['wall']:.2f} (P{worst['p']['k']}) "
                  f"| {np.median([r['cpu'] for r in g]):.2f} | {max(r['cpu'] for r in g):.2f} |")

    nmax = max(ns)
    worst = max((r for r in rows if r["n"] == nmax), key=lambda r: r["wall"])
    p, kind = worst["p"], worst["kind"]
    t, y, y0, u = record(p, nmax, kind, a.seed)
    print(f"\n### Per stage, the slowest record at n = {nmax:.0e}: P{p['k']}, {kind} (load average at start: {load()})\n")
    # the best of two calls each: the stages are differences of calls
    m, wall, cpu, _ = min((identify(t, y, u) for _ in range(2)), key=lambda r: r[1])
    mw, wall_w, cpu_w, _ = min((identify(t, y, u, noise="white") for _ in range(2)), key=lambda r: r[1])
    m.__dict__.pop("_residuals", None)  # identify's residual check ran once already: recompute it
    _, wall_r, cpu_r = timed(m.residuals)
    tb = np.linspace(0.0, p["span"], BAND_POINTS)
    _, wall_b, cpu_b = timed(lambda: m.step_response(tb, std=True))
    print("| stage | wall [s] | CPU [s] |")
    print("|---|---|---|")
    print(f"| identify, defaults (noise chosen: {m.noise}, method {m.method}) | {wall:.2f} | {cpu:.2f} |")
    print(f"| identify, noise=\"white\" (search + residual check) | {wall_w:.2f} | {cpu_w:.2f} |")
    print(f"| search, white (the line above less the residual check) | {wall_w - wall_r:.2f} | {cpu_w - cpu_r:.2f} |")
    print(f"| OU search (defaults less white) | {wall - wall_w:.2f} | {cpu - cpu_w:.2f} |")
    print(f"| residual check (model.residuals()) | {wall_r:.2f} | {cpu_r:.2f} |")
    print(f"| band (step_response(t, std=True), {BAND_POINTS} points) | {wall_b:.2f} | {cpu_b:.2f} |")
    print(f"\nload average at the end: {load()}; reference workload: {reference()}")


if __name__ == "__main__":
    main()
