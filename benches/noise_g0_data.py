"""Write the issue-13 coloured-noise benchmark record to a CSV for examples/noise_measure.rs.

The paper's G0 (ctkrs.datasets.paper_system), a step of 1.25 at t = 0.5 s, n samples uniformly
random on [0, 10] s, plus white noise smoothed by a moving average ten samples wide, scaled so
that the smoothed noise has standard deviation 0.02 x the peak output (the paper's level).
Columns: t, y, y0 (noise free).

Run: python benches/noise_g0_data.py [n] [out.csv]   (needs numpy and control; loads
python/ctkrs/datasets.py without building the extension)
"""

import importlib.util
import pathlib
import sys
import types

import numpy as np

root = pathlib.Path(__file__).resolve().parents[1] / "python" / "ctkrs"
# ctkrs/__init__ imports the compiled core; datasets.py only needs the pure-Python modules.
sys.modules["ctkrs"] = pkg = types.ModuleType("ctkrs")
pkg.__path__ = [str(root)]
spec = importlib.util.spec_from_file_location("ctkrs.datasets", root / "datasets.py")
sys.modules["ctkrs.datasets"] = datasets = importlib.util.module_from_spec(spec)
spec.loader.exec_module(datasets)

n = int(sys.argv[1]) if len(sys.argv) > 1 else 100_000
out = sys.argv[2] if len(sys.argv) > 2 else "/tmp/noise_g0.csv"
t, _, y0 = datasets.paper_scenario(n, uniform=False, seed=0, noise=0.0)
rng = np.random.default_rng(1)
w = rng.standard_normal(n + 9)
e = np.convolve(w, np.ones(10) / 10, mode="valid")
e *= 0.02 * np.max(np.abs(y0)) / np.std(e)
np.savetxt(out, np.column_stack([t, y0 + e, y0]), delimiter=",", header="t,y,y0", comments="", fmt="%.17g")
print(f"wrote {n} samples to {out}")
