"""TCLab step test: ctkrs vs the published 2-pole model vs a least-squares FOPDT fit.

    python benches/tclab_table.py       # prints a markdown table (FIT eq. 27 on the record, DC gain)
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.optimize import least_squares

import ctkrs
from ctkrs import datasets


def two_pole(t, k, t1, t2):
    """Step response of k / ((t1 s + 1)(t2 s + 1)) to a unit step at 0."""
    if abs(t1 - t2) < 1e-9:
        t2 = t1 * (1 + 1e-6)
    return k * (1 - (t1 * np.exp(-t / t1) - t2 * np.exp(-t / t2)) / (t1 - t2))


def fopdt(t, k, tau, theta):
    return np.where(t > theta, k * (1 - np.exp(-(t - theta) / max(tau, 1e-9))), 0.0)


def main() -> None:
    rec = datasets.tclab_step()
    t, y, amp = rec.t, rec.y, rec.input.amplitude
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        model = ctkrs.identify(t, y, rec.input)
    base = model.baseline
    rows = [("ctkrs (stable spline, q = %d)" % model.order, ctkrs.fit_index(model.predict(t), y), model.dc_gain)]
    published = base + amp * two_pole(t, 0.31, 16.0, 135.0)
    rows.append(("published 0.31/((16s+1)(135s+1))", ctkrs.fit_index(published, y), 0.31))
    res = least_squares(lambda p: base + amp * fopdt(t, *p) - y, x0=[0.3, 150.0, 10.0], bounds=([0, 1, 0], [10, 5000, 200]))
    k, tau, theta = res.x
    rows.append((f"least-squares FOPDT (tau {tau:.0f} s, delay {theta:.1f} s)", ctkrs.fit_index(base + amp * fopdt(t, *res.x), y), k))
    print("| model | FIT on the record [%] | DC gain [degC per % heater] |")
    print("|---|---|---|")
    for name, fit, dc in rows:
        print(f"| {name} | {fit:.2f} | {dc:.4f} |")


if __name__ == "__main__":
    main()
