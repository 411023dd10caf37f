"""Issue 23 items 2 and 5, measured: records that do not start at rest, and the choice of
initial_state="auto" on records that do. Prints markdown tables.

    python benches/initial_state_table.py [--seeds 2] [--big]

Simulated records (tests/test_initial_state.py's plants: two real poles, a resonant pair with a real
pole, one slow pole): a staircase of `past` bit times before t = 0 that the log does not hold, then
a PRBS (bit 1/2 of the slowest time constant) logged from t = 0 over `bits` time constants, the log
taking the system to rest at its first level; 3000 random sample times, white noise of 1 % of the
output's range. At rest: the same PRBS from rest. Each record: identify with initial_state "rest",
"auto" (the default) and "estimate"; DC error, z = (DC - truth) / dc_gain_std, FIT (eq. 27) of
predict(t) against the noise-free output, whether the free response was kept, wall time.
Real records: the bundled TCLab (raw and without the dropout) and DaISy files, the paper's record.
``--big [--reps 3]``: the cost at 10^6 samples (a PRBS record at rest, three that are not) of the default
and of initial_state "estimate" against the white-noise fit at rest (``noise="white"``, the same
lag-grid path), wall and CPU time. ``--big-only`` skips the 3000-sample tables.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import ctkrs
from ctkrs import datasets

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_initial_state import at_rest, mid_transient  # noqa: E402  (the tests' records)



def timed(fn):
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        out = fn()
    return out, time.perf_counter() - t0, sorted({type(x.message).__name__.replace("Warning", "") for x in w})


def row(label: str, t, y, y0, u, k) -> dict:
    out = {}
    print(f"| {label} |", end="")
    for ist in ("rest", "auto", "estimate"):
        m, dt, ws = timed(lambda: ctkrs.identify(t, y, u, initial_state=ist))
        err = 100 * (m.dc_gain / k - 1) if k else float("nan")
        z = (m.dc_gain - k) / m.dc_gain_std if k else float("nan")
        fit = ctkrs.fit_index(m.predict(t), y0) if y0 is not None else m.fit_percent
        kept = "free" if m.initial_response is not None else "rest"
        out[ist] = (err, z, fit, kept)
        print(f" {err:+.2f} % ({z:+.1f}) {fit:.2f} {kept} {dt:.1f}s {','.join(ws)} |", end="", flush=True)
    print()
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--big", action="store_true")
    ap.add_argument("--big-only", action="store_true", help="the --big table alone")
    ap.add_argument("--reps", type=int, default=3, help="runs per cell of the --big table")
    a = ap.parse_args()
    if a.big_only:
        big(a.reps)
        return
    head = "| record | rest: DC err (z) FIT kept time warnings | auto (default) | estimate |\n|---|---|---|---|"
    print("\n### Records that do not start at rest (3000 samples)\n")
    print(head)
    summary = {"auto": [], "rest": []}
    for past, bits in ((8, 30), (30, 30), (3, 30), (8, 8)):
        for kind in (0, 1, 2):
            for seed in range(a.seeds):
                r = row(f"past {past}, {bits} tau, plant {kind}, seed {seed}",
                        *mid_transient(seed, kind, past_bits=past, bits=bits))
                for key in summary:
                    summary[key].append(r[key])
    for key, rows in summary.items():
        if not rows:
            continue
        errs = np.array([abs(e) for e, *_ in rows])
        zs = np.array([abs(z) for _, z, *_ in rows])
        fits = np.array([f for *_, f, _ in rows])
        kept = sum(x[3] == "free" for x in rows)
        print(f"\n{key}: {len(rows)} records, |DC err| median {np.median(errs):.2f} %, worst {errs.max():.2f} %; "
              f"within 3 %: {np.sum(errs < 3)}; |z| <= 2: {np.sum(zs <= 2)}; FIT >= 97 %: {np.sum(fits >= 97)}; "
              f"free response kept: {kept}")
    print("\n### Records at rest (3000 samples)\n")
    print(head)
    for kind in (0, 1, 2):
        for seed in range(a.seeds):
            row(f"PRBS from rest, plant {kind}, seed {seed}", *at_rest(20 + seed, kind))
    print("\n### Real and paper records (FIT: fit_percent on the record)\n")
    print(head)
    for name, rec in (("TCLab raw", datasets.tclab_step(remove_dropout=False)), ("TCLab", datasets.tclab_step()),
                      ("DaISy", datasets.daisy_heating())):
        print(f"| {name} |", end="")
        for ist in ("rest", "auto", "estimate"):
            try:
                m, dt, ws = timed(lambda: ctkrs.identify(rec.t, rec.y, rec.input, initial_state=ist))
                kept = "free" if m.initial_response is not None else "rest"
                print(f" DC {m.dc_gain:.4g} +- {m.dc_gain_std:.2g}, FIT {m.fit_percent:.2f} {kept} {dt:.1f}s "
                      f"{','.join(ws)} |", end="", flush=True)
            except ctkrs.InputError as e:
                print(f" refused: {str(e)[:60]}... |", end="")
        print()
    t, y, y0 = datasets.paper_scenario()
    row("paper scenario (step of 1.25 at 0.5 s)", t, y, y0, ctkrs.Step(0.5, 1.25), 40.0)
    if a.big:
        big(a.reps)


def big(reps: int) -> None:
    """The cost at 10^6 samples of the default and of "estimate" against the white-noise fit at rest
    (the same lag-grid path): per cell the least wall and CPU time of `reps` interleaved runs (the
    machine's speed varies by up to 1.8x between runs; CPU time, over both cores, is steadier), and the
    ratios of those."""
    print("\n### Cost at 10^6 samples (least of %d runs: wall s / CPU s)\n" % reps)
    print("| record | white, rest | default (auto) | estimate | auto / white | estimate / white |\n|---|---|---|---|---|---|")
    kws = (dict(noise="white", initial_state="rest"), {}, dict(initial_state="estimate"))
    for label, (t, y, _, u, _) in (("PRBS at rest, plant 0", at_rest(1, 0, n=10**6)),
                                    ("not at rest, plant 0", mid_transient(1, 0, n=10**6)),
                                    ("not at rest, plant 1", mid_transient(2, 1, n=10**6)),
                                    ("not at rest, plant 2", mid_transient(3, 2, n=10**6))):
        best = [[np.inf, np.inf] for _ in kws]
        for _ in range(reps):
            for cell, kw in zip(best, kws):
                c0 = time.process_time()
                _, dt, _ = timed(lambda: ctkrs.identify(t, y, u, **kw))
                cell[0], cell[1] = min(cell[0], dt), min(cell[1], time.process_time() - c0)
        ratio = lambda k: f"{best[k][0] / best[0][0]:.2f}x / {best[k][1] / best[0][1]:.2f}x"  # noqa: E731
        print(f"| {label} | " + " | ".join(f"{w:.1f} / {c:.1f}" for w, c in best) + f" | {ratio(1)} | {ratio(2)} |",
              flush=True)

if __name__ == "__main__":
    main()
