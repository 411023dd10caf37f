"""TCLab step test: ctkrs vs the published 2-pole model vs a least-squares FOPDT fit.

    python benches/tclab_table.py       # prints a markdown table (FIT eq. 27 on the record, DC gain)

Every FIT is :func:`ctkrs.compare`'s (MATLAB compare's convention, over the whole record): the
ctkrs model from its identified baseline, the others from the record's level at rest, as
``ctkrs.compare`` and the README report them.
"""

from __future__ import annotations

import control
import numpy as np
from scipy.optimize import least_squares

import ctkrs
from ctkrs import datasets


def fopdt(t: np.ndarray, k: float, tau: float, theta: float) -> np.ndarray:
    """Step response of k e^(-theta s) / (tau s + 1) to a unit step at 0."""
    return np.where(t > theta, k * (1 - np.exp(-(t - theta) / max(tau, 1e-9))), 0.0)


def main() -> None:
    rec = datasets.tclab_step()
    t, y, step = rec.t, rec.y, rec.input
    model = ctkrs.identify(t, y, step)
    published = control.tf([0.31], [16.0 * 135.0, 16.0 + 135.0, 1.0])
    c = ctkrs.compare(rec, model, published)
    rest = c.baseline  # the level at rest every model but ctkrs's own starts from
    res = least_squares(lambda p: rest + step.amplitude * fopdt(t, *p) - y, x0=[0.3, 150.0, 10.0],
                        bounds=([0, 1, 0], [10, 5000, 200]))
    k, tau, theta = res.x
    # the delay exactly: the lag k / (tau s + 1) driven by the step delayed by theta, from the same level
    lag = ctkrs.compare((t, y, ctkrs.Step(step.time + theta, step.amplitude)), control.tf([k], [tau, 1.0]),
                        baseline=rest)
    rows = [
        (f"ctkrs (stable spline, q = {model.order}, defaults)", c.fit[0], model.dc_gain),
        ("published 0.31/((16s+1)(135s+1))", c.fit[1], 0.31),
        (f"least-squares FOPDT (tau {tau:.0f} s, delay {theta:.1f} s)", lag.fit[0], k),
    ]
    print("| model | FIT on the record [%] | DC gain [degC per % heater] |")
    print("|---|---|---|")
    for name, fit, dc in rows:
        print(f"| {name} | {fit:.2f} | {dc:.4f} |")


if __name__ == "__main__":
    main()
