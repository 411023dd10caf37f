"""identify, predict and rational_model wall times on the paper scenario and TCLab (issue 12:
the typed seam must not slow them down). Run it under two installs to compare, interleaved:

    python benches/bench_seam.py --reps 5

Prints one line per call with the best of ``--reps`` runs. White noise throughout, so that an
install without the noise model (``identify`` without ``noise=``) runs the same computation.
"""

from __future__ import annotations

import argparse
import inspect
import warnings

import numpy as np
from bench_ratio import best_time as best  # benches/ is on the path when run as a script

import ctkrs
from ctkrs import datasets


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()
    white = {"noise": "white"} if "noise" in inspect.signature(ctkrs.identify).parameters else {}
    warnings.simplefilter("ignore")
    t, y, _ = datasets.paper_scenario(n=2000, seed=1)
    tclab = datasets.tclab_step()
    rows = []
    for name, (tt, yy, u) in (("paper n=2000", (t, y, ctkrs.Step(0.5, 1.25))), ("tclab n=1001", (tclab.t, tclab.y, tclab.input))):
        model = ctkrs.identify(tt, yy, u, **white)
        tp = np.linspace(tt.min(), tt.max(), 5000)
        rows.append((name, "identify", best(lambda: ctkrs.identify(tt, yy, u, **white), args.reps)))
        rows.append((name, "predict 5000", best(lambda: model.predict(tp), args.reps)))
        rows.append((name, "frequency_response 500", best(lambda: model.frequency_response(np.logspace(-4, 2, 500)), args.reps)))
        rows.append((name, "rational_model", best(lambda: model.rational_model(), max(1, args.reps // 2))))
    for name, what, sec in rows:
        print(f"| {name} | {what} | {sec * 1e3:.1f} ms |")


if __name__ == "__main__":
    main()
