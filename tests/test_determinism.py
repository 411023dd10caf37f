"""Determinism (issue 7, item 5): the same data give a bit-identical model across runs and thread counts.

The optimiser evaluates its grid and its starts in parallel (rayon) and the
dense kernel is built in parallel; a reduction whose order depended on the
scheduling would show up here as a last-bit difference. Models are compared
through ``json.dumps(model.to_dict())`` (shortest round-trip float repr, so
equal strings mean equal bits) plus a few derived values.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import ctkrs

ROOT = Path(__file__).resolve().parents[1]

# Each case: (name, method, n, input, orders). Sizes keep every fit around a second, but the structured
# record is above AUTO_DENSE_BELOW and the dense one big enough for the parallel kernel build.
# record is above AUTO_DENSE_BELOW and the dense one above okernel's PAR_MIN = 256 (parallel kernel build);
# the derived values use enough points for the parallel predict / frequency_response paths of response.rs.
CASES = [
    ("structured_step", "structured", 400, ("step", 0.2, 1.5), [1, 2, 3]),
    ("structured_impulse", "structured", 300, ("impulse", 0.2, 2.0), [1, 2, 3]),
    ("dense_step", "dense", 300, ("step", 0.2, 1.5), [2]),
    ("dense_small", "dense", 100, ("step", 0.2, 1.5), [1, 2, 3]),
    ("dense_multistep", "dense", 120, ("pwc", [0.2, 2.0], [1.0, -0.5]), [1, 2]),
]

SCRIPT = r"""
import json, sys, warnings
import numpy as np
import ctkrs

def make(kind, *a):
    if kind == "step":
        return ctkrs.Step(*a)
    if kind == "impulse":
        return ctkrs.Impulse(*a)
    return ctkrs.PiecewiseConstant(*a)

out = {}
for name, method, n, inp, orders in json.loads(sys.argv[1]):
    rng = np.random.default_rng(n)
    t = rng.uniform(-0.5, 6.0, n)  # unsorted, some samples before the input
    y = np.sin(t) + 0.05 * rng.standard_normal(n) + 0.3
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = ctkrs.identify(t, y, make(*inp), method=method, orders=orders)
    d = m.to_dict()
    d["derived"] = [m.dc_gain, m.fit_percent, m.predict(np.linspace(-1, 9, 400)).tolist(),
                    [[z.real, z.imag] for z in m.frequency_response(np.logspace(-2, 2, 100))],
                    m.impulse_response(np.linspace(0, 9, 400)).tolist()]
    out[name] = d
print(json.dumps(out))
"""


def run(threads: int | None) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "python") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("RAYON_NUM_THREADS", None)
    if threads is not None:
        env["RAYON_NUM_THREADS"] = str(threads)
    p = subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(CASES)], capture_output=True, text=True,
                       env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


@pytest.fixture(scope="module")
def runs():
    return {"1": run(1), "2": run(2), "default": run(None), "2 again": run(2)}


@pytest.mark.parametrize("name", [c[0] for c in CASES])
def test_bit_identical_across_thread_counts(runs, name):
    one, two, default = (json.dumps(runs[k][name], sort_keys=True) for k in ("1", "2", "default"))
    assert one == two, f"{name}: RAYON_NUM_THREADS=1 and =2 differ"
    assert one == default, f"{name}: RAYON_NUM_THREADS=1 and the default pool differ"


@pytest.mark.parametrize("name", [c[0] for c in CASES])
def test_bit_identical_across_processes(runs, name):
    assert json.dumps(runs["2 again"][name], sort_keys=True) == json.dumps(runs["2"][name], sort_keys=True)


def test_subprocess_models_are_real_fits(runs):
    """Guard against comparing two identical failures: each case converged to a usable model."""
    for name, method, n, _, _ in CASES:
        d = runs["2"][name]
        assert d["method"] == method
        assert d["converged"] is True
        # FIT on the record, percent: y = sin(t) + noise is no LTI response, and noise="auto" lets the OU
        # term take part of it (measured 47.6 on the worst case; above 80 with white noise)
        assert d["derived"][1] > 40.0
        assert len(d["t"]) < n  # samples at or before the input were dropped


@pytest.mark.parametrize("method", ["dense", "structured"])
def test_repeated_runs_in_one_process_are_bit_identical(method):
    rng = np.random.default_rng(7)
    n = 200 if method == "structured" else 100
    t = rng.uniform(0.0, 6.0, n)
    y = 1 - np.exp(-t) + 0.02 * rng.standard_normal(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        dicts = [json.dumps(ctkrs.identify(t, y, ctkrs.Step(0, 1), method=method).to_dict()) for _ in range(3)]
    assert dicts[0] == dicts[1] == dicts[2]


def test_identify_does_not_mutate_its_arguments():
    rng = np.random.default_rng(8)
    t = rng.uniform(0.0, 6.0, 80)
    y = 1 - np.exp(-t) + 0.02 * rng.standard_normal(80)
    t0, y0 = t.copy(), y.copy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        a = ctkrs.identify(t, y, ctkrs.Step(0, 1), orders=(1,))
    assert np.array_equal(t, t0) and np.array_equal(y, y0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        b = ctkrs.identify(t, y, ctkrs.Step(0, 1), orders=(1,))
    assert json.dumps(a.to_dict()) == json.dumps(b.to_dict())
