"""ctkrs.Record (issue 17, feature 3): from a DataFrame and from a CSV log, datetime times, logged
and given inputs, names and units that reach compare's figure, and the errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import ctkrs
from ctkrs import datasets

pd = pytest.importorskip("pandas")  # the optional extra; the test extra installs it


def _frame():
    t = np.arange(0.0, 60.0, 0.5)
    q = np.where(t >= 10.0, 50.0, 0.0)
    temp = 20.0 + 0.02 * np.where(t > 10.0, 50.0 * (1.0 - np.exp(-(t - 10.0) / 8.0)), 0.0)
    return pd.DataFrame({"time": t, "Q1": q, "T1": temp})


def test_from_dataframe_logged_input():
    df = _frame()
    rec = ctkrs.Record.from_dataframe(df, time="time", output="T1", input="Q1", units={"time": "s", "T1": "degC", "Q1": "%"})
    np.testing.assert_array_equal(rec.t, df["time"].to_numpy())
    np.testing.assert_array_equal(rec.y, df["T1"].to_numpy())
    assert rec.input == ctkrs.Step(10.0, 50.0)  # the zero-order hold of the logged column: one change
    assert (rec.time_unit, rec.output_unit, rec.input_unit) == ("s", "degC", "%")
    assert (rec.output_name, rec.input_name, rec.name) == ("T1", "Q1", "T1")


def test_from_dataframe_datetime_index_and_a_given_input():
    df = _frame()
    df.index = pd.Timestamp("2026-03-01 12:00:00") + pd.to_timedelta(df["time"], unit="s")
    rec = ctkrs.Record.from_dataframe(df, output="T1", input=ctkrs.Step(10.0, 50.0))
    np.testing.assert_allclose(rec.t, df["time"].to_numpy(), atol=1e-9)  # seconds since the first sample
    assert "seconds since 2026-03-01T12:00:00" in rec.source
    with pytest.raises(ctkrs.InputError, match=r"column\(s\) 'T2' not found"):
        ctkrs.Record.from_dataframe(df, output="T2", input="Q1")
    with pytest.raises(ctkrs.InputError, match="initial= goes with a logged input column"):
        ctkrs.Record.from_dataframe(df, output="T1", input=ctkrs.Step(), initial=0.0)


def test_from_csv_equals_from_dataframe_and_labels_compare(tmp_path):
    from matplotlib.figure import Figure

    df = _frame()
    path = tmp_path / "log.csv"
    df.to_csv(path, index=False)
    units = {"T1": "degC"}
    a = ctkrs.Record.from_csv(path, time="time", output="T1", input="Q1", units=units)
    b = ctkrs.Record.from_dataframe(df, time="time", output="T1", input="Q1", units=units)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.y, b.y)
    assert a.input == b.input and a.name == "log.csv" and a.output_unit == "degC"
    m = ctkrs.identify(a.t, a.y + 0.01 * np.random.default_rng(0).standard_normal(a.t.size), a.input, noise="white")
    c = ctkrs.compare(a, m)
    fig = c.plot()
    assert isinstance(fig, Figure)
    assert fig.axes[0].get_ylabel() == "T1 [degC]" and fig.axes[0].get_title().startswith("log.csv: ")
    with pytest.raises(ctkrs.InputError, match="needs time= and output="):
        ctkrs.Record.from_csv(path, output="T1", input="Q1")


def _readme_example(heading: str) -> str:
    """The first python code block under a README heading, as the README has it today."""
    readme = Path(__file__).resolve().parent.parent / "README.md"
    section = readme.read_text(encoding="utf-8").split(f"\n{heading}\n", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def test_readme_comparing_models_example_runs(tmp_path, monkeypatch):
    """Issue 25: the README's "Comparing models" code, run as written on a TCLab-style log.csv whose
    heater column Q1 is 100 from the first row: it gives the model of the bundled record."""
    rec = datasets.tclab_step()
    pd.DataFrame({"t": rec.t, "T1": rec.y, "Q1": np.full(rec.t.size, 100.0)}).to_csv(tmp_path / "log.csv", index=False)
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(_readme_example("### Comparing models, reports, records"), "README.md", "exec"), ns)
    assert ns["rec"].input == ctkrs.Step(0.0, 100.0)  # initial=0: the heater switched on at the first sample
    want = ctkrs.identify(rec.t, rec.y, rec.input)
    assert ns["model"].to_dict() == want.to_dict()
    assert ns["c"].fit[0] == pytest.approx(want.fit_percent, abs=1e-9)  # one FIT per model and record
    assert (tmp_path / "compare.png").stat().st_size > 10_000


def test_logged_input_messages_name_the_python_keyword(tmp_path):
    """A column constant from the first row: the message names initial= in Python (the CLI names
    --initial, tests/test_cli.py), and initial= then reads it as the step at the first sample."""
    path = tmp_path / "log.csv"
    pd.DataFrame({"t": [0.0, 1.0, 2.0], "T1": [20.0, 21.0, 21.5], "Q1": [100.0] * 3}).to_csv(path, index=False)
    with pytest.raises(ctkrs.InputError, match=r"If the step happened at the first sample, give initial= \(the level "
                       r"before it\)$"):
        ctkrs.Record.from_csv(path, time="t", output="T1", input="Q1")
    with pytest.raises(ctkrs.InputError, match=r"^initial= must be finite, got nan$"):
        ctkrs.Record.from_csv(path, time="t", output="T1", input="Q1", initial=float("nan"))
    assert ctkrs.Record.from_csv(path, time="t", output="T1", input="Q1", initial=0.0).input == ctkrs.Step(0.0, 100.0)
