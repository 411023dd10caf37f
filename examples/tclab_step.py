"""TCLab heater step test (bundled record): identify, summarise, compare, plot.

    python examples/tclab_step.py --out DIR

Identifies the heater Q1 0 -> 100 % step test of the TCLab kit (sensor T1,
1 s sampling, 1000 s; the one documented sensor dropout removed), prints the
model summary, and compares on the whole record (``ctkrs.compare``: FIT, eq. 27, in MATLAB
compare's convention, and DC gain) with

* the published two-pole model of this file, G(s) = 0.31 / ((16 s + 1)(135 s + 1)),
* a least-squares first-order-plus-dead-time fit K e^(-L s) / (T s + 1),

then writes DIR/tclab_step.png (the figure of ctkrs.KernelModel.plot) and
DIR/tclab_step.json (ctkrs.load reads it).
"""

from __future__ import annotations

import argparse
import os
import warnings

import control
import numpy as np
from scipy.optimize import least_squares

import ctkrs
from ctkrs import datasets
from ctkrs.analysis import rational_check
from ctkrs.plotting import model_figure
from ctkrs.report import full_summary


def fopdt(t: np.ndarray, amplitude: float, k: float, tc: float, dead: float) -> np.ndarray:
    """Step response of k exp(-dead s) / (tc s + 1)."""
    lag = np.clip(t - dead, 0.0, None)
    return amplitude * k * (1.0 - np.exp(-lag / tc))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=".", help="folder for the PNG and JSON (default: current folder)")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    rec = datasets.tclab_step()
    step = rec.input
    assert isinstance(step, ctkrs.Step)
    with warnings.catch_warnings():
        # the optimum of beta sits on its lower bound (slow thermal mode, 1000 s record): reported below
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        model = ctkrs.identify(rec.t, rec.y, step)
    chk = rational_check(model)  # the rational models, built once for the summary and the figure
    print(full_summary(model, f"{rec.name}: {rec.t.size} samples, step of {step.amplitude:g} % at t = {step.time:g} s",
                       check=chk))

    # ctkrs.compare: the FIT over the whole record (MATLAB compare), the one model.fit_percent and the
    # summary print; the kernel model starts from its estimated baseline, the others from the level at rest
    s = control.tf("s")
    c = ctkrs.compare(rec, model, 0.31 / ((16 * s + 1) * (135 * s + 1)),
                      names=["ctkrs (stable-spline kernel)", "published 0.31/((16s+1)(135s+1))"])
    amp, base = step.amplitude, c.baseline
    x0 = np.array([0.3, 150.0, 10.0])
    sol = least_squares(lambda p: base + fopdt(rec.t - step.time, amp, *p) - rec.y, x0,
                        bounds=([0, 1e-3, 0], [10, 1e4, 500]))
    k, tc, dead = sol.x
    rows = [
        *zip(c.names, c.fit, (model.dc_gain, 0.31)),
        (f"least-squares FOPDT (T = {tc:.1f} s, L = {dead:.1f} s)",
         ctkrs.fit_index(base + fopdt(rec.t - step.time, amp, k, tc, dead), rec.y), k),
    ]
    print("\ncomparison on the whole record (FIT of eq. 27, MATLAB compare convention):")
    print(f"  {'model':44s} {'FIT [%]':>8s} {'DC gain':>8s}")
    for name, fit, dc in rows:
        print(f"  {name:44s} {fit:8.2f} {dc:8.4f}")
    if any(model.at_bound.values()):
        print(f"note: beta sits on its search bound ({model.beta:.3g}); the record is short for the slowest mode")

    png = os.path.join(args.out, "tclab_step.png")
    # model.plot(units=("s", "degC")) draws the same figure, building the rational models again
    model_figure(model, units=("s", "degC", "%"), check=chk, title="TCLab").savefig(png, dpi=100)
    model.save(os.path.join(args.out, "tclab_step.json"))
    print(f"plot written to {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
