"""The simulated scenario of the paper (section 4.1): identify G0 from a noisy step response.

    python examples/paper_scenario.py --out DIR [--n 2000] [--nonuniform] [--seed 1]

G0(s) = 40 / (s/w1 + 1) * wp^2 / (s^2 + 2 0.3 wp s + wp^2) * (s^2 + 2 0.5 wz s + wz^2) / wz^2,
w1 = 2 pi 1, wp = 2 pi 10, wz = 2 pi 12 rad/s: DC gain 40, a real pole at 1 Hz,
lightly damped poles at 10 Hz, zeros at 12 Hz. A step of 1.25 at t = 0.5 s, n
samples on [0, 10] s (uniform, or uniformly random with --nonuniform), white
noise of 2 % of the peak output. Prints the summary, the FIT (eq. 27) against
the noise-free output, the DC gain, the reduced model (section 3.5) against
G0, and writes DIR/paper_scenario.png.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

import ctkrs
from ctkrs.analysis import format_transfer_function, rational_check
from ctkrs.datasets import paper_scenario, paper_system
from ctkrs.plotting import model_figure
from ctkrs.report import full_summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=".", help="folder for the PNG (default: current folder)")
    ap.add_argument("--n", type=int, default=2000, help="number of samples (default 2000)")
    ap.add_argument("--nonuniform", action="store_true", help="random sample times instead of a uniform grid")
    ap.add_argument("--seed", type=int, default=1, help="noise (and sampling) seed")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    t, y, y0 = paper_scenario(args.n, uniform=not args.nonuniform, seed=args.seed)
    u = ctkrs.Step(0.5, 1.25)
    model = ctkrs.identify(t, y, u)
    chk = rational_check(model)
    sampling = "random" if args.nonuniform else "uniform"
    print(full_summary(model, f"paper scenario: {args.n} {sampling} samples, step of 1.25 at t = 0.5 s, 2 % noise", check=chk))

    live = t > u.time
    fit0 = ctkrs.fit_index(model.predict(t[live]), y0[live])
    g0 = paper_system()
    w = chk.omega
    G0 = np.array([complex(g0(1j * wi)) for wi in w])
    err_exact = float(np.max(np.abs(chk.exact - G0)) / np.max(np.abs(G0)))
    fit_all = ctkrs.fit_index(model.predict(t), y0)
    print(f"\nFIT vs the noise-free output = {fit0:.2f} % (samples after the step; {fit_all:.2f} % over all samples)")
    print(f"DC gain = {model.dc_gain:.4f} (G0: 40)")
    print(f"relative H-inf distance of the exact estimate (eq. 19) from G0 on the grid: {100 * err_exact:.1f} %")
    if chk.reduced_tf is not None:
        err_red = float(np.max(np.abs(chk.reduced_response - G0)) / np.max(np.abs(G0)))
        print(f"reduced model ({chk.reduced_order} states) vs G0: relative H-inf distance {100 * err_red:.1f} %")
        print(f"  G0(s)  = {format_transfer_function(g0)[1]}")
        print(f"  G_r(s) = {format_transfer_function(chk.reduced_tf)[1]}")

    png = os.path.join(args.out, "paper_scenario.png")
    fig = model_figure(model, t, y, check=chk, title="paper scenario", reference=("true system G0", g0))
    fig.savefig(png, dpi=100)
    print(f"plot written to {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
