"""Issue 23, why DC +- 2 std misses the truth on some records not at rest: the split of each error
into a bias and a noise part. Prints a markdown table and a summary.

    python benches/initial_state_bias.py

At the hyperparameters the free-response fit found (pinned: every search box a 1e-9 interval around
them), the DC estimate is linear in y, so DC(y) - K = [DC(y0) - K] + DC(y - y0): the estimator's
answer on the noise-free record (its bias) plus the noise part, each in units of the posterior std
of DC. The records are benches/initial_state_table.py's 24 (tests/test_initial_state.py's
mid_transient). A std that is right for the noise leaves the noise part with spread ~1; a bias is
what the std does not hold.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

import ctkrs
from ctkrs import _core, initial
from ctkrs import _validate as v

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_initial_state import mid_transient  # noqa: E402  (the tests' records)

#: Half-width in ln of the pinned search boxes.
EPS = 1e-9


def pin(x: float) -> tuple[float, float]:
    return (x * np.exp(-EPS), x * np.exp(EPS))


def main() -> None:
    warnings.simplefilter("ignore")
    print("| record | z | bias z | noise z | bias in DC |\n|---|---|---|---|---|")
    rows = []
    for past, bits in ((8, 30), (30, 30), (3, 30), (8, 8)):
        for kind in (0, 1, 2):
            for seed in (0, 1):
                t, y, y0, u, k = mid_transient(seed, kind, past_bits=past, bits=bits)
                m = ctkrs.identify(t, y, u, initial_state="estimate")
                step = initial.free_step(t)
                start = min(step.time, u.start)
                f, _, _ = initial.fit(t, y, u, [m.order], "auto", {}, free=True, step=step)
                ch = f.channels
                kw = dict(beta_bounds=[pin(ch[0].beta), pin(ch[1].beta)], scale_bounds=pin(ch[1].scale),
                          r_bounds=pin(f.r), free_response=True)

                def dc(yy: np.ndarray) -> float:
                    base = v.baseline(t, yy, start, "auto")
                    g = _core.fit_miso(t, yy - base, [u.components(), step.components()], [m.order], offset=True,
                                       start=start, **kw)
                    return float(g.channels[0].model.dc_gain())

                std = m.dc_gain_std
                d_y, d_y0 = dc(y), dc(y0)
                row = ((m.dc_gain - k) / std, (d_y0 - k) / std, (d_y - d_y0) / std, 100 * (d_y0 / k - 1))
                rows.append(row)
                print(f"| past {past}, {bits} tau, plant {kind}, seed {seed} | {row[0]:+.2f} | {row[1]:+.2f} | "
                      f"{row[2]:+.2f} | {row[3]:+.3f} % |", flush=True)
    z, bias, noise, _ = np.array(rows).T
    print(f"\n{z.size} records: |z| <= 2 on {np.sum(np.abs(z) <= 2)}; bias z mean {bias.mean():+.2f}, negative on "
          f"{np.sum(bias < 0)}, range {bias.min():+.2f} .. {bias.max():+.2f}; noise z mean {noise.mean():+.2f}, "
          f"spread {noise.std(ddof=1):.2f}")


if __name__ == "__main__":
    main()
