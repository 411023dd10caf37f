"""The default lower bound of beta, beta >= c / span, measured on the two bundled real records.

    python benches/beta_bound_table.py [--c 0.1 1 2 3 5] [--noise white|ou|auto]

TCLab: the record truncated to its first T seconds; the DC gain against the published 0.31 degC/%.
DaISy heating: identified on t <= 1000 s, validation FIT (eq. 27) on t > 1000 s from the whole input.
Prints a markdown table; "*" marks a beta on its lower bound. --noise is passed to identify
(default white, the paper's model); with auto, "w" marks a record where it kept white noise.
--beta adds the identified beta to each cell.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

import ctkrs
from ctkrs import datasets


def identify(t, y, u, c, noise):
    span = float(np.max(t) - u.start)
    hi = 10.0 / float(np.median(np.diff(t)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        warnings.simplefilter("ignore", ctkrs.NoiseWarning)
        return ctkrs.identify(t, y, u, beta_bounds=(c / span, hi), noise=noise)


def star(m, noise: str, beta: bool) -> str:
    return (("*" if m.at_bound["beta_lower"] else "") + (" w" if noise == "auto" and m.noise == "white" else "")
            + (f" (beta {m.beta:.3g})" if beta else ""))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--c", type=float, nargs="+", default=[0.1, 1.0, 2.0, 3.0, 5.0])
    ap.add_argument("--noise", choices=("white", "ou", "auto"), default="white")
    ap.add_argument("--beta", action="store_true", help="show the identified beta in each cell")
    args = ap.parse_args(argv)
    tc = datasets.tclab_step()
    dh = datasets.daisy_heating()
    u_all = dh.input
    times, values = np.array(u_all.times), np.array(u_all.values)
    u_fit = ctkrs.PiecewiseConstant(times[times < 1000.0], values[times < 1000.0], initial=u_all.initial)
    ident, val = dh.t <= 1000.0, dh.t > 1000.0
    horizons = (200.0, 300.0, 500.0, 1000.0, None)
    head = [f"TCLab DC, T = {T:g} s" if T else "TCLab DC, full" for T in horizons] + ["DaISy validation FIT [%]"]
    print(f"noise = {args.noise}\n")
    print("| c | " + " | ".join(head) + " |")
    print("|---" * (len(head) + 1) + "|")
    for c in args.c:
        cells = []
        for T in horizons:
            keep = np.ones(tc.t.size, bool) if T is None else tc.t - tc.input.start <= T
            m = identify(tc.t[keep], tc.y[keep], tc.input, c, args.noise)
            cells.append(f"{m.dc_gain:.3f}{star(m, args.noise, args.beta)}")
        m = identify(dh.t[ident], dh.y[ident], u_fit, c, args.noise)
        y_hat = m.predict(dh.t, input=u_all)
        cells.append(f"{ctkrs.fit_index(y_hat[val], dh.y[val]):.1f}{star(m, args.noise, args.beta)}")
        print(f"| {c:g} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
