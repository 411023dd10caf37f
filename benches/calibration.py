"""Issue 15, measured: do the posterior bands cover the truth at their nominal rate?

    python benches/calibration.py [--reps 200] [--n 2000] [--noise auto] [--seed 0]

Monte Carlo on the paper's G0 (ctkrs.datasets.paper_scenario: a step of 1.25 at t = 0.5 s, n
random samples on [0, 10] s, white noise of 2 % of the peak output), one seeded record per
replication, identified with the defaults (orders 1-3, baseline "auto" from the ~100 samples before
the step). For each model: the fraction of 100 lags in [0.02, 2] s where |g_hat - g0| <= 2 std;
whether |G(0) - 40| <= 2 dc_gain_std; and at three frequencies whether ||G_hat| - |G0|| <= 2 std
of |G| (first-order, section 11). A +-2 std Gaussian band covers 95.4 %; the issue asks for a
rate between 85 % and 99 %.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import ctkrs
from ctkrs import datasets

TIMES = np.linspace(0.0, 2.0, 101)  # python-control wants uniform times from 0
LAGS = TIMES[1:]
FREQS_HZ = (0.5, 5.0, 12.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=200)
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--noise", default="auto", choices=("white", "ou", "auto"))
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    import control

    g0 = datasets.paper_system()
    _, g_true = control.impulse_response(g0, T=TIMES)
    g_true = np.asarray(g_true).ravel()[1:]
    w = 2 * np.pi * np.array(FREQS_HZ)
    mag_true = np.abs(np.asarray(g0(1j * w)).ravel())
    imp, dc, freq, orders, noises = [], [], [], [], []
    mags, mag_sd, dcs, dc_sd = [], [], [], []
    start = time.perf_counter()
    for r in range(a.reps):
        t, y, _ = datasets.paper_scenario(a.n, uniform=False, seed=a.seed + r)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = ctkrs.identify(t, y, ctkrs.Step(0.5, 1.25), noise=a.noise)
        g, sd = m.impulse_response(LAGS, std=True)
        imp.append(np.mean(np.abs(g - g_true) <= 2 * sd))
        dc.append(abs(m.dc_gain - 40.0) <= 2 * m.dc_gain_std)
        gw, sw = m.frequency_response(w, std=True)
        freq.append(np.abs(np.abs(gw) - mag_true) <= 2 * sw[:, 0])
        mags.append(np.abs(gw))
        mag_sd.append(sw[:, 0])
        dcs.append(m.dc_gain)
        dc_sd.append(m.dc_gain_std)
        orders.append(m.order)
        noises.append(m.noise)
    wall = time.perf_counter() - start
    freq = np.array(freq)
    print(f"{a.reps} replications, n = {a.n}, noise={a.noise!r}: {wall:.0f} s; orders chosen "
          f"{dict(zip(*np.unique(orders, return_counts=True)))}, noise models {dict(zip(*np.unique(noises, return_counts=True)))}")
    print()
    print("| quantity | coverage of the +-2 std band |")
    print("|---|---|")
    print(f"| g(tau), averaged over 100 lags in [0.02, 2] s | {100 * np.mean(imp):.1f} % "
          f"(per-record quartiles {100 * np.percentile(imp, 25):.0f} / {100 * np.median(imp):.0f} / {100 * np.percentile(imp, 75):.0f} %) |")
    print(f"| DC gain G(0) | {100 * np.mean(dc):.1f} % |")
    for f, c in zip(FREQS_HZ, freq.T):
        print(f"| abs G(j 2 pi {f:g} Hz) | {100 * np.mean(c):.1f} % |")
    # Why a band misses: the estimate's bias (regularisation) against its spread over the
    # replications, and the spread against the mean reported std (conditioning on the
    # hyperparameters leaves their uncertainty out).
    print()
    print("| quantity | truth | mean estimate - truth | spread over records | mean reported std |")
    print("|---|---|---|---|---|")
    print(f"| DC gain | 40 | {np.mean(dcs) - 40:.3g} | {np.std(dcs):.3g} | {np.mean(dc_sd):.3g} |")
    mags, mag_sd = np.array(mags), np.array(mag_sd)
    for j, f in enumerate(FREQS_HZ):
        print(f"| abs G(j 2 pi {f:g} Hz) | {mag_true[j]:.4g} | {mags[:, j].mean() - mag_true[j]:.3g} | "
              f"{mags[:, j].std():.3g} | {mag_sd[:, j].mean():.3g} |")


if __name__ == "__main__":
    main()
