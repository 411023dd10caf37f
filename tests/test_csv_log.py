"""CSV logs as they come (issue 25): ISO 8601 time columns, missing cells (error or drop, with
what was dropped), and the delimiter, through ``Record.from_csv`` and the command line."""

from __future__ import annotations

import datetime
import json

import numpy as np
import pytest

import ctkrs
from ctkrs import cli
from ctkrs.csvlog import read_csv

STEP = ctkrs.Step(2.0, 1.5)


def _lag(t: np.ndarray, seed: int = 0) -> np.ndarray:
    """1.5 / (4 s + 1) after the step at t = 2, from 20.0, with 1 % noise."""
    rng = np.random.default_rng(seed)
    return 20.0 + 1.5 * np.where(t > 2.0, 1.0 - np.exp(-(t - 2.0) / 4.0), 0.0) + 0.015 * rng.standard_normal(t.size)


def _times(n: int = 300, seed: int = 0) -> np.ndarray:
    """Non-uniform times on [0, 30] s at millisecond resolution, starting at 0 (the ISO origin)."""
    ms = np.unique(np.random.default_rng(seed).integers(1, 30_000, n - 1))
    return np.concatenate([[0], ms]) / 1000.0


def _write(path, header: str, rows: list[str]) -> str:
    path.write_text(header + "\n" + "".join(r + "\n" for r in rows), encoding="utf-8")
    return str(path)


def _iso(t: np.ndarray, offset=lambda utc: "") -> list[str]:
    """ISO times of the instants 2024-03-31T00:59:45 UTC + t (CET summer time starts at t = 15 s);
    ``offset(utc)`` gives each one's suffix ("", "Z" or "+HH:MM"), the wall clock shifted to match it."""
    origin = datetime.datetime(2024, 3, 31, 0, 59, 45)
    out = []
    for ms in np.rint(t * 1000).astype(int):
        utc = origin + datetime.timedelta(milliseconds=int(ms))
        suffix = offset(utc)
        shift = 0 if suffix in ("", "Z") else (1 if suffix[0] == "+" else -1) * (60 * int(suffix[1:3]) + int(suffix[4:]))
        wall = utc + datetime.timedelta(minutes=shift)
        out.append(wall.isoformat(timespec="milliseconds") + suffix)
    return out


def _cet(utc: datetime.datetime) -> str:
    """Central European time: summer time (+02:00) from 2024-03-31T01:00 UTC, the wall clock jumping 02:00 -> 03:00."""
    return "+02:00" if utc >= datetime.datetime(2024, 3, 31, 1, 0) else "+01:00"


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    """A numeric-seconds log and its model."""
    t = _times()
    y = _lag(t)
    path = _write(tmp_path_factory.mktemp("twin") / "seconds.csv", "t,y", [f"{a:.3f},{float(b)!r}" for a, b in zip(t, y)])
    rec = ctkrs.Record.from_csv(path, time="t", output="y", input=STEP)
    return t, y, rec, ctkrs.identify(rec.t, rec.y, rec.input)


# -- ISO 8601 times ---------------------------------------------------------------------------


@pytest.mark.parametrize("offset", [lambda utc: "", lambda utc: "Z", lambda utc: "+05:30", _cet],
                         ids=["naive", "Z", "+05:30", "across a summer-time change"])
def test_iso_times_identify_as_their_numeric_twin(tmp_path, twin, offset):
    """Seconds since the earliest time, exactly the twin's floats (so the same model); with offsets
    the times are instants: across the CET -> CEST change (wall clock 02:00 -> 03:00) nothing jumps."""
    t, y, rec0, m0 = twin
    stamps = _iso(t, offset)
    if offset is _cet:
        assert any("T01:59" in s for s in stamps) and any("T03:00" in s for s in stamps)  # the change is in the log
    path = _write(tmp_path / "iso.csv", "time;y", [f"{s};{float(b)!r}" for s, b in zip(stamps, y)])
    rec = ctkrs.Record.from_csv(path, time="time", output="y", input=STEP)
    np.testing.assert_array_equal(rec.t, rec0.t)
    assert rec.source == f"{path}, column 'time': seconds since {stamps[0]}"
    m = ctkrs.identify(rec.t, rec.y, rec.input)
    assert m.dc_gain == pytest.approx(m0.dc_gain, rel=1e-12)
    assert m.neg_log_likelihood == pytest.approx(m0.neg_log_likelihood, rel=1e-12)
    assert m.to_dict() == m0.to_dict()


def test_iso_times_on_the_command_line(tmp_path, twin, capsys):
    t, y, _, m0 = twin
    stamps = _iso(t, _cet)
    path = _write(tmp_path / "iso.csv", "time,y", [f"{s},{float(b)!r}" for s, b in zip(stamps, y)])
    js = tmp_path / "m.json"
    code = cli.main(["identify", path, "--time", "time", "--output", "y", "--step-time", "2", "--amplitude", "1.5",
                     "--no-rational", "--json", str(js)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert f"column 'time' read as ISO 8601 times, seconds since {stamps[0]}" in out
    assert ctkrs.load(js).to_dict() == m0.to_dict()


def test_iso_times_unsorted_with_the_earliest_later(tmp_path):
    """Seconds since the earliest time, wherever its row is; a date alone is midnight; ',' fractions."""
    path = _write(tmp_path / "log.csv", "t;y", ["2024-05-01T00:00:01,25;1", "2024-05-01;2", "2024-05-01 00:01:00;3",
                                                "2024-05-02T00:00:00.000000001;4"])
    log = read_csv(path, ["t", "y"], time="t", delimiter=";")
    np.testing.assert_array_equal(log.columns["t"], [1.25, 0.0, 60.0, 86400.000000001])
    assert log.time_origin == "2024-05-01"


def test_iso_origin_is_the_earliest_row_kept(tmp_path):
    """A dropped row does not set the origin, and a missing first time does not decide the column's form."""
    path = _write(tmp_path / "log.csv", "t,y", [",0", "2024-05-01T00:00:00Z,nan", "2024-05-01T00:00:02Z,1",
                                                "2024-05-01T00:00:03.5Z,2"])
    with pytest.warns(ctkrs.InputWarning, match=r"dropped 2 of 4 data rows .* \(lines 2, 3\)$"):
        log = read_csv(path, ["t", "y"], time="t", missing="drop")
    np.testing.assert_array_equal(log.columns["t"], [0.0, 1.5])
    np.testing.assert_array_equal(log.columns["y"], [1.0, 2.0])
    assert log.time_origin == "2024-05-01T00:00:02Z"


@pytest.mark.parametrize("cells, message", [
    (["0.0", "2024-05-01T12:00:01"],
     "column 't' mixes numbers and ISO 8601 times (line 2: '0.0', line 3: '2024-05-01T12:00:01'); write every time in one form"),
    (["2024-05-01T12:00:00", "1.0"],
     "column 't' mixes numbers and ISO 8601 times (line 2: '2024-05-01T12:00:00', line 3: '1.0'); write every time in one form"),
    (["2024-05-01T12:00:00Z", "2024-05-01T12:00:01"],
     "column 't' mixes times with and without a UTC offset (Z or +02:00) (line 2: '2024-05-01T12:00:00Z', line 3: "
     "'2024-05-01T12:00:01'); give every time an offset, or none"),
    (["2024-05-01T12:00:00", "2024-02-30T12:00:00"], "column 't', line 3 is not a valid time: '2024-02-30T12:00:00'"),
    (["2024-05-01T12:00:00", "2024-05-01T25:00:00"], "line 3 is not a valid time: '2024-05-01T25:00:00' (hour, minute"),
    (["2024-05-01T12:00:00Z", "2024-05-01T12:00:00+24:00"], "(UTC offset out of range)"),
    (["2024-05-01T12:00:00", "noon"], "column 't', line 3 is not an ISO 8601 time (2024-05-01T12:00:00.5, optionally "
                                      "with Z or +02:00): 'noon'"),
])
def test_iso_time_errors_say_what_to_fix(tmp_path, cells, message):
    path = _write(tmp_path / "log.csv", "t,y", [f"{c},{k}" for k, c in enumerate(cells)])
    with pytest.raises(ctkrs.InputError) as e:
        ctkrs.Record.from_csv(path, time="t", output="y", input=ctkrs.Step())
    assert f"{path}: " in str(e.value) and message in str(e.value)


def test_iso_only_in_the_time_column(tmp_path):
    path = _write(tmp_path / "log.csv", "t,y", ["0,2024-05-01", "1,2"])
    with pytest.raises(ctkrs.InputError, match=r"column 'y', line 2 is not a number: '2024-05-01'"):
        ctkrs.Record.from_csv(path, time="t", output="y", input=ctkrs.Step())


# -- missing cells ----------------------------------------------------------------------------


def _holey(tmp_path, twin):
    """The twin's log with missing cells (empty, nan, NA, a NaN time, a short last row) and a blank
    line after line 3, so every later row sits one physical line lower."""
    t, y, _, _ = twin
    rows = [f"{a:.3f},{float(b)!r}" for a, b in zip(t, y)]
    holes = {4: "{t},", 8: "{t},nan", 11: "{t},NA", 19: "NaN,{y}", 30: "{t}, ", 40: ",{y}", len(rows) - 1: "{t}"}
    for k, form in holes.items():
        rows[k] = form.format(t=f"{t[k]:.3f}", y=repr(float(y[k])))
    rows.insert(2, "")
    keep = np.setdiff1d(np.arange(t.size), list(holes))
    lines = sorted(k + 3 for k in holes)  # data row k is on line k + 2, + 1 for the blank line
    return _write(tmp_path / "holey.csv", "t,y", rows), keep, lines


def test_missing_cells_dropped_with_a_warning(tmp_path, twin):
    t, y, _, _ = twin
    path, keep, lines = _holey(tmp_path, twin)
    assert lines[:5] == [7, 11, 14, 22, 33]
    with pytest.warns(ctkrs.InputWarning) as w:
        rec = ctkrs.Record.from_csv(path, time="t", output="y", input=STEP, missing="drop")
    assert len(w) == 1 and w[0].filename == __file__  # points at the caller's line
    assert str(w[0].message) == (f"{path}: dropped 7 of {t.size} data rows with an empty, NaN or NA cell in column(s) "
                                 "'t', 'y' (lines 7, 11, 14, 22, 33 and 2 more)")
    np.testing.assert_array_equal(rec.t, t[keep])
    np.testing.assert_array_equal(rec.y, y[keep])
    with pytest.raises(ctkrs.InputError) as e:
        ctkrs.Record.from_csv(path, time="t", output="y", input=STEP)  # missing="error" is the default
    assert str(e.value) == (f"{path}: column 'y', line 7 is empty; fill the missing samples, or give missing='drop' "
                            "to leave their rows out")


def test_missing_argument_and_nothing_left(tmp_path):
    path = _write(tmp_path / "log.csv", "t,y", ["0,", "1,nan"])
    with pytest.raises(ctkrs.InputError, match=r"missing= must be 'error' or 'drop', got 'skip'"):
        ctkrs.Record.from_csv(path, time="t", output="y", input=STEP, missing="skip")
    with pytest.raises(ctkrs.InputError, match=r"every data row has an empty, NaN or NA cell in column\(s\) 't', 'y'"):
        ctkrs.Record.from_csv(path, time="t", output="y", input=STEP, missing="drop")
    inf = _write(tmp_path / "inf.csv", "t,y", ["0,1", "1,inf"])
    with pytest.raises(ctkrs.InputError, match=r"line 3 is 'inf'; remove or fill the non-finite samples"):
        ctkrs.Record.from_csv(inf, time="t", output="y", input=STEP, missing="drop")  # not missing: a bad sample


def test_missing_drop_on_the_command_line(tmp_path, twin, capsys):
    """One warning line on stderr, the model of the rows kept; the default error names the flag."""
    t, y, _, _ = twin
    path, keep, _ = _holey(tmp_path, twin)
    js = tmp_path / "m.json"
    code = cli.main(["identify", path, "--time", "t", "--output", "y", "--step-time", "2", "--amplitude", "1.5",
                     "--missing", "drop", "--no-rational", "--json", str(js)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert err == (f"ctkrs: warning: {path}: dropped 7 of {t.size} data rows with an empty, NaN or NA cell in "
                   "column(s) 't', 'y' (lines 7, 11, 14, 22, 33 and 2 more)\n")
    assert f"{path}: {keep.size} samples, step of 1.5 at t = 2" in out
    want = ctkrs.identify(t[keep], y[keep], STEP)
    assert ctkrs.load(js).to_dict() == want.to_dict()
    code = cli.main(["identify", path, "--time", "t", "--output", "y", "--step-time", "2", "--amplitude", "1.5"])
    _, err = capsys.readouterr()
    assert code == 2 and err == (f"ctkrs: error: {path}: column 'y', line 7 is empty; fill the missing samples, or give "
                                 "--missing drop to leave their rows out\n")


def test_batch_missing_drop_and_delimiter(tmp_path, twin, capsys):
    """ctkrs batch with --missing drop --delimiter ';': the holey log's warning names it, both logs identified."""
    t, y, _, m0 = twin
    logs = tmp_path / "logs"
    logs.mkdir()
    _write(logs / "full.csv", "t;y", [f"{a:.3f};{float(b)!r}" for a, b in zip(t, y)])
    rows = [f"{a:.3f};{float(b)!r}" for a, b in zip(t, y)]
    rows[10] = f"{t[10]:.3f};"
    _write(logs / "holey.csv", "t;y", rows)
    out = tmp_path / "models"
    code = cli.main(["batch", str(logs), "--time", "t", "--output", "y", "--step-time", "2", "--amplitude", "1.5",
                     "--missing", "drop", "--delimiter", ";", "--out", str(out)])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    assert cap.err == (f"ctkrs: warning: {logs / 'holey.csv'}: dropped 1 of {t.size} data rows with an empty, NaN or NA "
                       "cell in column(s) 't', 'y' (line 12)\n")
    assert ctkrs.load(out / "full.json").to_dict() == m0.to_dict()
    keep = np.arange(t.size) != 10
    assert ctkrs.load(out / "holey.json").to_dict() == ctkrs.identify(t[keep], y[keep], STEP).to_dict()


# -- the delimiter ----------------------------------------------------------------------------


def test_delimiter(tmp_path, twin, capsys):
    """'|' is not among the guessed delimiters: given, it reads the twin's numbers; not given, the
    error says to give it (the keyword in Python, the flag from the shell). 'tab' is a tab."""
    t, y, rec0, _ = twin
    pipe = _write(tmp_path / "pipe.csv", "t|y", [f"{a:.3f}|{float(b)!r}" for a, b in zip(t, y)])
    rec = ctkrs.Record.from_csv(pipe, time="t", output="y", input=STEP, delimiter="|")
    np.testing.assert_array_equal(rec.t, rec0.t)
    np.testing.assert_array_equal(rec.y, rec0.y)
    with pytest.raises(ctkrs.InputError) as e:
        ctkrs.Record.from_csv(pipe, time="t", output="y", input=STEP)
    assert str(e.value) == (f"{pipe}: column(s) 't', 'y' not found; the header has 't|y'; the header is one field: "
                            "give the file's delimiter (delimiter=)")
    semi = _write(tmp_path / "semi.csv", "t;y", [f"{a:.3f};{float(b)!r}" for a, b in zip(t, y)])
    with pytest.raises(ctkrs.InputError) as e:
        ctkrs.Record.from_csv(semi, time="t", output="y", input=STEP, delimiter=",")
    assert str(e.value) == (f"{semi}: column(s) 't', 'y' not found; the header has 't;y'; the header is one field: "
                            "give the file's delimiter (delimiter=)")
    tab = _write(tmp_path / "tab.csv", "t\ty", [f"{a:.3f}\t{float(b)!r}" for a, b in zip(t, y)])
    np.testing.assert_array_equal(read_csv(tab, ["t", "y"], delimiter="tab").columns["y"], rec0.y)
    for bad in ("ab", "x", '"', ""):
        with pytest.raises(ctkrs.InputError, match=r"delimiter= must be one character other than a letter"):
            ctkrs.Record.from_csv(pipe, time="t", output="y", input=STEP, delimiter=bad)
    js = tmp_path / "m.json"
    code = cli.main(["identify", pipe, "--time", "t", "--output", "y", "--step-time", "2", "--amplitude", "1.5",
                     "--delimiter", "|", "--no-rational", "--quiet", "--json", str(js)])
    out, err = capsys.readouterr()
    assert code == 0 and out == f"{js}\n" and err == ""
    assert json.loads(js.read_text())["format"] == "ctkrs.KernelModel"
    code = cli.main(["identify", semi, "--time", "t", "--output", "y", "--step-time", "2", "--amplitude", "1.5",
                     "--delimiter", ","])
    _, err = capsys.readouterr()
    assert code == 2 and err.endswith("the header is one field: give the file's delimiter (--delimiter)\n")


@pytest.mark.parametrize("raw", [",", ",,\n,\n\n"])
def test_a_file_of_delimiters_only_says_so(tmp_path, raw):
    """Found by tests/test_fuzz.py (raw b","): every row blank once the delimiters go."""
    path = tmp_path / "log.csv"
    path.write_text(raw)
    with pytest.raises(ctkrs.InputError, match=r"has no header row: every row is blank"):
        ctkrs.Record.from_csv(path, time="t", output="y", input="u")
