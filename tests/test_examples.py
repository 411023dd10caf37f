"""The scripts in examples/ run on the bundled data (as a user runs them: a subprocess with
``--out DIR``), write their PNG, and reach the figures measured when they were written.

Measured (2-core development machine, this core): TCLab FIT 97.53 % on the whole record (the
published two-pole model 96.77 %, a least-squares FOPDT 96.84 %), DC gain 0.310; paper
scenario FIT 98.44 % against the noise-free output, DC gain 40.06; DaISy heating FIT
99.66 % on t <= 1000 s and 79.76 % on the validation part t > 1000 s with white noise and the
first sample as baseline (issue 6 target 72 %; beta on its default lower bound 2 / span); with
the defaults (OU noise, offset estimated) 94.06 % and 69.89 %.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import ctkrs

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
PKG_PARENT = str(Path(ctkrs.__file__).resolve().parent.parent)


def run_example(name: str, out: Path, *args: str) -> str:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([PKG_PARENT, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["MPLBACKEND"] = "Agg"
    p = subprocess.run([sys.executable, str(EXAMPLES / name), "--out", str(out), *args], capture_output=True,
                       text=True, env=env, cwd=out.parent, timeout=1200)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "Traceback" not in p.stderr
    return p.stdout


def number(pattern: str, text: str) -> float:
    m = re.search(pattern, text, re.MULTILINE)
    assert m, f"{pattern!r} not in\n{text}"
    return float(m.group(1))


def is_png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 20_000


def test_tclab_step(tmp_path):
    out = tmp_path / "out"
    text = run_example("tclab_step.py", out)
    assert is_png(out / "tclab_step.png")
    fit_kernel = number(r"^\s+ctkrs \(stable-spline kernel\)\s+([\d.]+)", text)
    fit_pub = number(r"^\s+published \S+\s+([\d.]+)", text)
    fit_fopdt = number(r"^\s+least-squares FOPDT .*?\)\s+([\d.]+)", text)
    assert fit_kernel > 97.0  # measured 97.53 with the OU noise term (98.78 white: it fitted the sensor noise)
    assert fit_pub > 95.0 and fit_fopdt > 95.0  # measured 96.77 and 96.84
    assert fit_kernel > max(fit_pub, fit_fopdt)  # on the record, i.e. in-sample
    assert number(r"DC gain = ([\d.]+)", text) == pytest.approx(0.31, abs=0.01)
    model = ctkrs.load(out / "tclab_step.json")
    assert model.dc_gain == pytest.approx(0.31, abs=0.01)
    # one FIT per model and record: the comparison's is the summary's (issue 25: 97.19 against 97.53)
    assert fit_kernel == round(model.fit_percent, 2)
    assert number(r"FIT on the whole record \(MATLAB compare convention\) = ([\d.]+) %", text) == fit_kernel


def test_paper_scenario(tmp_path):
    out = tmp_path / "out"
    text = run_example("paper_scenario.py", out)
    assert is_png(out / "paper_scenario.png")
    assert number(r"FIT vs the noise-free output = ([\d.]+) %", text) > 97.5  # measured 98.44
    assert number(r"^DC gain = ([\d.]+)", text) == pytest.approx(40.0, abs=1.0)  # measured 40.06


def test_daisy_heating(tmp_path):
    out = tmp_path / "out"
    text = run_example("daisy_heating.py", out)
    assert is_png(out / "daisy_heating.png")
    assert number(r"identification FIT = ([\d.]+) %", text) > 93.0  # measured 94.06 (99.66 white, which fitted the drift)
    # measured 69.89 (72.66 before the offset was estimated with g: with the OU term's correlation
    # time near the span, the offset is weakly determined here, 130.1 +- 1.0 against the first
    # sample's 129.32; README "Baseline", benches/baseline_table.py)
    assert number(r"validation FIT = (-?[\d.]+) %", text) >= 69.0
    # Pade has no stable order on this record: the Hankel realisation stands in (measured 0.65 %, 11 states)
    assert "rational model before reduction (the Hankel (ERA) realisation of the estimated impulse response" in text
    assert number(r"rational model before reduction \(the Hankel .*?\): \d+ states, relative H-inf error ([\d.]+) %",
                  text) < 2.0
