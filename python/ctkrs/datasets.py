"""Bundled real records (with their licence notices in ``ctkrs/data``) and the paper's simulated scenario."""

from __future__ import annotations

from importlib import resources

import numpy as np

from .inputs import PiecewiseConstant, Step
from .record import Record  # the record type (ctkrs.Record), defined with its constructors there

__all__ = ["tclab_step", "daisy_heating", "paper_system", "paper_scenario"]


def _text(*parts: str) -> str:
    return resources.files("ctkrs").joinpath("data", *parts).read_text(encoding="utf-8")


#: The documented sensor dropout of the TCLab file (T1 = 21.22 C where ~36.9 C is true).
TCLAB_DROPOUT_TIME = 93.82


def tclab_step(remove_dropout: bool = True) -> Record:
    """TCLab heater step test (J. Kantor, MIT licence): heater Q1 0 -> 100 at t = 0, sensor T1.

    Published model of this file: G(s) = 0.31 / ((16 s + 1)(135 s + 1)) deg C per unit Q1.
    ``remove_dropout`` drops the one documented sensor dropout sample at
    t = 93.82 s (data/tclab_step/README.md); with it, the likelihood prefers
    a rough kernel that chases the spike.
    """
    import csv
    import io

    rows = list(csv.DictReader(io.StringIO(_text("tclab_step", "step_test_data.csv"))))
    t = np.array([float(r["Time"]) for r in rows])
    y = np.array([float(r["T1"]) for r in rows])
    if remove_dropout:
        keep = np.abs(t - TCLAB_DROPOUT_TIME) > 1e-6
        t, y = t[keep], y[keep]
    return Record(
        name="TCLab heater step test",
        t=t,
        y=y,
        input=Step(0.0, 100.0),
        time_unit="s",
        output_unit="degC",
        input_unit="% heater (Q1)",
        source="github.com/jckantor/TCLab notebooks/step_test_data.csv (MIT licence, (c) 2018 Jeffrey Kantor)",
        time_name="Time",
        output_name="T1",
        input_name="Q1",
    )


def daisy_heating() -> Record:
    """DaISy 99-001 heating system (research use; cite DaISy and Dullerud & Smith 1996).

    Lamp voltage u [V] (piecewise constant, 6 V before t = 0), plate temperature y [deg C], Ts = 2 s.
    """
    data = np.loadtxt(io_lines(_text("daisy_heating", "heating_system.dat")))
    t, u, y = data[:, 0], data[:, 1], data[:, 2]
    change = np.flatnonzero(np.diff(u) != 0) + 1
    times = np.concatenate([[t[0]], t[change]])
    values = np.concatenate([[u[0]], u[change]])
    return Record(
        name="DaISy heating system",
        t=t,
        y=y,
        input=PiecewiseConstant(times, values, initial=6.0),
        time_unit="s",
        output_unit="degC",
        input_unit="V",
        source="DaISy 99-001 (KU Leuven), contributed by R. Smith; research use with attribution",
        output_name="plate temperature",
        input_name="lamp voltage",
    )


def io_lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith(("%", "#"))]


def paper_system():
    """The paper's G0 (section 4.1) as a control.TransferFunction: DC gain 40, a real pole at
    1 Hz, poles at 10 Hz (zeta 0.3), zeros at 12 Hz (zeta 0.5)."""
    import control

    s = control.tf("s")
    wp, wz, w1 = 2 * np.pi * 10, 2 * np.pi * 12, 2 * np.pi * 1
    return 40 / (s / w1 + 1) * wp**2 / (s**2 + 2 * 0.3 * wp * s + wp**2) * (s**2 + 2 * 0.5 * wz * s + wz**2) / wz**2


def paper_scenario(n: int = 2000, *, uniform: bool = True, seed: int = 0, noise: float = 0.02):
    """The paper's simulated record (section 4.1): a step of 1.25 at t = 0.5 s into G0, n samples
    on [0, 10] s (uniform, or uniformly random), white noise of ``noise`` x the peak output.
    Returns (t, y, y0), y0 the noise-free output."""
    import control

    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 10.0, n) if uniform else np.sort(rng.uniform(0.0, 10.0, n))
    fine = np.linspace(0.0, 10.0, 40001)
    _, ys = control.step_response(paper_system() * 1.25, T=fine)
    y0 = np.interp(np.clip(t - 0.5, 0.0, None), fine, ys)
    y = y0 + noise * np.max(np.abs(y0)) * rng.standard_normal(n)
    return t, y, y0
