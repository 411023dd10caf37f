"""Issue 22, measured: the stable spline against the DC kernel (docs/method.md section 13) on
real and simulated records, through ``_core.fit(kernel=...)`` (``identify`` does not offer the
option yet). Prints a markdown table: the profiled cost l_p (eq. 7, -2 log L up to a constant),
the DC gain, and which kernel ``kernel="auto"`` keeps (lowest l_p + ln n per extra hyperparameter).

    python benches/kernel_table.py

Records: the bundled TCLab step (dropout removed), DaISy heating identified on t <= 1000 s, the
paper's G0 scenario (2000 uniform samples, 2 % white noise; DC 40), and a lightly damped plant
1 / (s^2 / w^2 + 2 zeta s / w + 1), w = 2 pi 0.5 rad/s, zeta = 0.1 (DC 1), stepped at 0.5 s and
sampled on 1500 random times over 20 s with 1 % white noise. The offset is estimated as by
``identify(baseline="auto")``; the method is "auto".
"""

from __future__ import annotations

import numpy as np

from ctkrs import _core, _validate as v, datasets
from ctkrs.inputs import Step


def records():
    r = datasets.tclab_step()
    yield "TCLab", np.asarray(r.t, float), np.asarray(r.y, float), r.input, None
    d = datasets.daisy_heating()
    keep = np.asarray(d.t) <= 1000.0
    yield "DaISy (t <= 1000 s)", np.asarray(d.t, float)[keep], np.asarray(d.y, float)[keep], d.input, None
    t, y, _ = datasets.paper_scenario()
    yield "paper G0", t, y, Step(0.5, 1.25), 40.0
    import control

    w, zeta = 2 * np.pi * 0.5, 0.1
    g = control.tf([w**2], [1, 2 * zeta * w, w**2])
    rng = np.random.default_rng(4)
    t = np.sort(rng.uniform(0.0, 20.0, 1500))
    fine = np.linspace(0.0, 20.0, 40001)
    _, s = control.step_response(g, T=fine)
    y0 = np.interp(np.clip(t - 0.5, 0.0, None), fine, s)
    yield "resonant (zeta 0.1)", t, y0 + 0.01 * rng.standard_normal(t.size), Step(0.5, 1.0), 1.0


def main() -> None:
    print("| record | noise | l_p ss (order) | l_p dc (gamma/beta) | DC gain ss | DC gain dc | auto keeps |")
    print("|---|---|---|---|---|---|---|")
    for name, t, y, u, truth in records():
        spec = v.input_spec(u)
        base = v.baseline(t, y, u.start, "auto")
        for noise in ("white", "auto"):
            f = {k: _core.fit(t, y - base, spec, [1, 2, 3], "auto", noise, offset=True, kernel=k) for k in ("ss", "dc", "auto")}
            ss, dc = f["ss"], f["dc"]
            want = f" (truth {truth:g})" if truth is not None else ""
            print(f"| {name}{want} | {noise} | {ss.neg_log_likelihood:.2f} ({ss.order}) | {dc.neg_log_likelihood:.2f} "
                  f"({dc.ratio:.3g}) | {ss.model.dc_gain():.4g} | {dc.model.dc_gain():.4g} | {f['auto'].kernel} |")


if __name__ == "__main__":
    main()
