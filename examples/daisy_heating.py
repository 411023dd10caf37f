"""DaISy 99-001 heating system (bundled record): a multi-step input, fit and validation.

    python examples/daisy_heating.py --out DIR [--split 1000]

A halogen lamp heats a steel plate; the lamp voltage is piecewise constant
(6 V before t = 0, then 9, 4, 8, 3, 7, 6 V, ctkrs.PiecewiseConstant) and the
plate temperature is sampled every 2 s for 1600 s. The model is identified on
t <= SPLIT (the input switches before SPLIT), then the output after SPLIT is
predicted from the whole input with model.predict(t, input=...) and compared
with the measurement (validation FIT, eq. 27). Writes DIR/daisy_heating.png.

The plant is mildly nonlinear (radiation) and DaISy notes a drift in the data
(6 V reads about 129 degC at the start and 121 degC at the end); the
likelihood puts beta on its lower bound (2 / span by default), i.e. it would
explain part of the record by an even slower mode: the validation FIT follows
that bound (README, "Choice of the beta bound").
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import numpy as np

import ctkrs
from ctkrs import datasets
from ctkrs.analysis import rational_check
from ctkrs.plotting import model_figure
from ctkrs.report import full_summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=".", help="folder for the PNG (default: current folder)")
    ap.add_argument("--split", type=float, default=1000.0, help="end of the identification window [s] (default 1000)")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    rec = datasets.daisy_heating()
    u_all = rec.input
    assert isinstance(u_all, ctkrs.PiecewiseConstant)
    times, values = np.array(u_all.times), np.array(u_all.values)
    early = times < args.split
    u_fit = ctkrs.PiecewiseConstant(times[early], values[early], initial=u_all.initial)
    ident = rec.t <= args.split
    val = rec.t > args.split

    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ctkrs.BoundWarning)
        model = ctkrs.identify(rec.t[ident], rec.y[ident], u_fit)
    elapsed = time.perf_counter() - t0
    chk = rational_check(model)
    print(full_summary(model, f"{rec.name}: identification on t <= {args.split:g} s ({int(ident.sum())} samples, "
                              f"{len(u_fit.steps())} input level changes), {elapsed:.1f} s", check=chk))
    for w in caught:
        print(f"note: {w.message}")

    y_hat = model.predict(rec.t, input=u_all)
    live = ident & (rec.t > u_fit.start)
    fit_id = ctkrs.fit_index(y_hat[live], rec.y[live])
    fit_val = ctkrs.fit_index(y_hat[val], rec.y[val])
    rmse = float(np.sqrt(np.mean((y_hat[val] - rec.y[val]) ** 2)))
    print(f"\nidentification FIT = {fit_id:.2f} %")
    print(f"validation FIT = {fit_val:.2f} % (t > {args.split:g} s, {int(val.sum())} samples, RMS error {rmse:.2f} degC)")
    print(f"DC gain = {model.dc_gain:.3f} degC/V")

    png = os.path.join(args.out, "daisy_heating.png")
    fig = model_figure(model, rec.t, rec.y, units=("s", "degC", "V"), input=u_all, split=args.split, check=chk,
                       title="DaISy heating")
    fig.savefig(png, dpi=100)
    print(f"plot written to {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
