"""The front door (issue 5): ``ctkrs demo``, ``ctkrs identify`` on CSV logs, the error paths
(exit 2, one line on stderr, no traceback), progress on a terminal, and the figure."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import warnings

import numpy as np
import pytest

import ctkrs
from ctkrs import analysis, cli, datasets, plotting
from ctkrs.cli.options import parse_orders
from ctkrs.csvlog import input_from_column
from ctkrs.report import full_summary

PKG_PARENT = os.path.dirname(os.path.dirname(os.path.abspath(ctkrs.__file__)))


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([PKG_PARENT, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["MPLBACKEND"] = "Agg"
    return env


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    """main() in-process; argparse errors leave through SystemExit."""
    try:
        code = cli.main(argv)
    except SystemExit as e:
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def number(pattern: str, text: str) -> float:
    m = re.search(pattern, text)
    assert m, f"{pattern!r} not in output:\n{text}"
    return float(m.group(1))


def write_csv(path, columns: dict[str, np.ndarray], sep: str = ",") -> str:
    names = list(columns)
    rows = zip(*(columns[n] for n in names))
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(sep.join(names) + "\n")
        for r in rows:
            fh.write(sep.join(repr(float(x)) for x in r) + "\n")
    return str(path)


@pytest.fixture(scope="module")
def tclab():
    return datasets.tclab_step()


@pytest.fixture()
def tclab_csv(tmp_path, tclab):
    """The TCLab record as a user's log: time, heater (100 throughout), temperature."""
    return write_csv(tmp_path / "tclab.csv", {"time": tclab.t, "Q1": np.full(tclab.t.size, 100.0), "T1": tclab.y})


# -- demo ------------------------------------------------------------------------------------


def test_demo_console_entry(tmp_path):
    """`python -m ctkrs demo` as a user runs it: the summary fields, the PNG, no traceback."""
    out_dir = tmp_path / "demo"
    p = subprocess.run([sys.executable, "-m", "ctkrs", "demo", "--out", str(out_dir)], capture_output=True,
                       text=True, env=_env(), timeout=600)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    text = p.stdout
    for field in ("q = ", "lam = ", "beta = ", "tau = ", "FIT on the whole record (MATLAB compare convention) = ", "DC gain = ",
                  "dominant poles:", "reduced transfer function", "G_r(s) = "):
        assert field in text, field
    # measured 97.50 with the OU noise term the default picks (98.79 white, which fitted the sensor noise)
    assert number(r"FIT on the whole record \(MATLAB compare convention\) = ([\d.]+) %", text) > 97.0
    assert number(r"DC gain = ([\d.]+)", text) == pytest.approx(0.31, abs=0.01)  # published 0.31
    taus = re.search(r"dominant poles: tau ([\d.e+-]+) s, tau ([\d.e+-]+) s\n", text)
    assert taus, text
    # the published model's thermal modes are 135 s and 16 s: measured 134.7 s and 15.47 s
    assert float(taus.group(1)) == pytest.approx(135.0, rel=0.05)
    assert float(taus.group(2)) == pytest.approx(16.0, rel=0.1)
    assert re.search(r"\(second-order fit: .*FIT [\d.]+ % to it, FIT [\d.]+ % on the whole record\)", text), \
        "the poles must say where they come from and how well that model fits"
    png = out_dir / "tclab_demo.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_demo_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    code, out, err = run(["demo", "--out", str(f)], capsys)
    assert code == 2 and err.startswith("ctkrs: error:") and err.count("\n") == 1


def test_version(capsys):
    code, out, _ = run(["--version"], capsys)
    assert code == 0 and out.strip() == f"ctkrs {ctkrs.__version__}"


# -- identify --------------------------------------------------------------------------------


def test_identify_step_json_plot(tmp_path, tclab_csv, capsys):
    js, png = tmp_path / "m.json", tmp_path / "m.png"
    code, out, err = run(["identify", tclab_csv, "--time", "time", "--output", "T1", "--step-time", "0",
                          "--amplitude", "100", "--json", str(js), "--plot", str(png)], capsys)
    assert code == 0, err
    assert "Traceback" not in err
    model = ctkrs.load(js)
    assert isinstance(model.input, ctkrs.Step) and model.input.amplitude == 100.0
    assert number(r"DC gain = ([\d.]+)", out) == pytest.approx(model.dc_gain, rel=1e-5)
    assert model.dc_gain == pytest.approx(0.309, abs=0.01)
    assert model.fit_percent > 97.0  # 97.50: noise="auto" picks the OU term (98.79 white)
    assert model.noise == "ou" and not any(model.at_bound.values())
    assert png.read_bytes()[:4] == b"\x89PNG"
    # the JSON is the model's own format
    assert json.loads(js.read_text())["format"] == "ctkrs.KernelModel"


def test_identify_input_column_equals_the_step(tmp_path, tclab_csv, capsys):
    """--input with --initial 0 (heater off before the log) is the same experiment as the step."""
    js_col, js_step = tmp_path / "col.json", tmp_path / "step.json"
    code, _, err = run(["identify", tclab_csv, "--time", "time", "--output", "T1", "--input", "Q1",
                        "--initial", "0", "--json", str(js_col), "--no-rational"], capsys)
    assert code == 0, err
    code, out, err = run(["identify", tclab_csv, "--time", "time", "--output", "T1", "--step-time", "0",
                          "--amplitude", "100", "--json", str(js_step), "--no-rational"], capsys)
    assert code == 0, err
    a, b = ctkrs.load(js_col), ctkrs.load(js_step)
    assert a.input == b.input == ctkrs.Step(0.0, 100.0)
    assert a.dc_gain == pytest.approx(b.dc_gain, rel=1e-9)
    assert "reduced transfer function: not requested (--no-rational)" in out
    assert "(second-order fit: " in out


def test_identify_input_column_switching_later(tmp_path, tclab, capsys):
    """A logged 0 at the first sample, 100 after: the zero-order hold switches at the second sample."""
    u = np.full(tclab.t.size, 100.0)
    u[0] = 0.0
    path = write_csv(tmp_path / "log.csv", {"t": tclab.t, "u": u, "y": tclab.y}, sep=";")
    js = tmp_path / "m.json"
    code, out, err = run(["identify", path, "--time", "t", "--output", "y", "--input", "u", "--json", str(js),
                          "--no-rational"], capsys)
    assert code == 0, err
    assert ctkrs.load(js).input == ctkrs.Step(float(tclab.t[1]), 100.0)


def test_identify_multistep_column(tmp_path, capsys):
    """The DaISy heating log (every 4th sample, order 1 to keep the dense path quick)."""
    rec = datasets.daisy_heating()
    k = slice(None, None, 4)
    path = write_csv(tmp_path / "heat.csv", {"time": rec.t[k], "volts": rec.input(rec.t[k]), "temp": rec.y[k]})
    js = tmp_path / "m.json"
    code, out, err = run(["identify", path, "--time", "time", "--output", "temp", "--input", "volts",
                          "--initial", "6", "--orders", "1", "--json", str(js), "--no-rational"], capsys)
    assert code == 0, err
    u = ctkrs.load(js).input
    assert isinstance(u, ctkrs.PiecewiseConstant)
    assert u.times == (0.0, 400.0, 800.0, 1000.0, 1200.0, 1400.0)
    assert u.values == (9.0, 4.0, 8.0, 3.0, 7.0, 6.0) and u.initial == 6.0
    assert "6 level changes" in out


def test_input_from_column():
    t = np.array([3.0, 0.0, 1.0, 2.0, 2.0, 4.0])
    u = np.array([5.0, 1.0, 1.0, 2.0, 5.0, 5.0])  # unsorted; two rows at t = 2: the last holds
    got = input_from_column(t, u)
    assert got == ctkrs.Step(2.0, 4.0)
    got = input_from_column([0, 1, 2, 3], [0, 2, 2, -1], initial=0.0)
    assert got == ctkrs.PiecewiseConstant([1.0, 3.0], [2.0, -1.0], initial=0.0)
    with pytest.raises(ctkrs.InputError, match="constant"):
        input_from_column([0, 1, 2], [1, 1, 1])
    # no cap on the level changes (issue 14): a logged signal changing at every sample is a ZOH input
    noisy = np.random.default_rng(0).standard_normal(500)
    got = input_from_column(np.arange(500.0), noisy)
    assert isinstance(got, ctkrs.PiecewiseConstant) and len(got.steps()) == 499
    np.testing.assert_array_equal(got(np.arange(500.0)), noisy)


def test_progress_on_a_terminal(tmp_path, tclab_csv):
    """stderr on a terminal shows the progress bar of identify(progress=True); a pipe does not."""
    pty = pytest.importorskip("pty")
    fcntl, termios, struct, threading = (pytest.importorskip(m) for m in ("fcntl", "termios", "struct", "threading"))
    argv = [sys.executable, "-m", "ctkrs", "identify", tclab_csv, "--time", "time", "--output", "T1",
            "--step-time", "0", "--amplitude", "100", "--no-rational"]
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))  # tqdm draws nothing 0 columns wide
    chunks: list[bytes] = []

    def drain() -> None:  # read while the child writes: a full pty buffer would block it
        while True:
            try:
                b = os.read(master, 65536)
            except OSError:
                return
            if not b:
                return
            chunks.append(b)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        p = subprocess.run(argv, stdout=subprocess.PIPE, stderr=slave, env=_env(), timeout=600)
    finally:
        os.close(slave)
        reader.join(timeout=30)
        os.close(master)
    assert p.returncode == 0
    tty_err = b"".join(chunks).decode(errors="replace")
    assert "ctkrs identify" in tty_err and "100%" in tty_err, tty_err
    piped = subprocess.run(argv, capture_output=True, text=True, env=_env(), timeout=600)
    assert piped.returncode == 0 and "ctkrs identify" not in piped.stderr


# -- error paths -----------------------------------------------------------------------------


def _bad_files(tmp: str) -> dict[str, str]:
    def w(name: str, text: str | bytes) -> str:
        p = os.path.join(tmp, name)
        with open(p, "wb") as fh:
            fh.write(text.encode() if isinstance(text, str) else text)
        return p

    ok = "t,y,u\n" + "".join(f"{i},{i * 0.5},{0 if i < 2 else 1}\n" for i in range(10))
    return {
        "ok": w("ok.csv", ok),
        "empty": w("empty.csv", ""),
        "header_only": w("header.csv", "t,y,u\n"),
        "binary": w("bin.csv", bytes(range(256))),
        "text_cell": w("text.csv", ok.replace("3,1.5,1", "3,warm,1")),
        "empty_cell": w("emptycell.csv", ok.replace("3,1.5,1", "3,,1")),
        "nan_cell": w("nan.csv", ok.replace("3,1.5,1", "3,nan,1")),
        "inf_cell": w("inf.csv", ok.replace("3,1.5,1", "inf,1.5,1")),
        "short_row": w("short.csv", ok.replace("3,1.5,1", "3")),
        "two_rows": w("two.csv", "t,y\n0,1\n1,2\n"),
        "constant_y": w("const.csv", "t,y\n" + "".join(f"{i},1\n" for i in range(6))),
        "constant_u": w("constu.csv", "t,y,u\n" + "".join(f"{i},{i},1\n" for i in range(6))),
        "iso_and_numbers": w("mixed.csv", ok.replace("3,1.5,1", "2024-05-01T12:00:03,1.5,1")),
    }


def _step(*extra: str, log: str = "{ok}") -> list[str]:
    """``ctkrs identify LOG`` of columns t, y with a unit step at 0, then ``extra``."""
    return ["identify", log, "--time", "t", "--output", "y", "--step-time", "0", "--amplitude", "1", *extra]


ERROR_CASES = {
    "missing file": _step(log="{tmp}/nope.csv"),
    "directory": _step(log="{tmp}"),
    "empty file": _step(log="{empty}"),
    "header only": _step(log="{header_only}"),
    "binary file": _step(log="{binary}"),
    "missing time column": ["identify", "{ok}", "--time", "T", "--output", "y", "--step-time", "0", "--amplitude", "1"],
    "missing output column": ["identify", "{ok}", "--time", "t", "--output", "Y", "--step-time", "0", "--amplitude", "1"],
    "missing input column": ["identify", "{ok}", "--time", "t", "--output", "y", "--input", "U"],
    "text cell": _step(log="{text_cell}"),
    "empty cell": _step(log="{empty_cell}"),
    "nan cell": _step(log="{nan_cell}"),
    "inf time": _step(log="{inf_cell}"),
    "short row": _step(log="{short_row}"),
    "too few samples": _step(log="{two_rows}"),
    "step after the data": ["identify", "{ok}", "--time", "t", "--output", "y", "--step-time", "99", "--amplitude", "1"],
    "zero amplitude": ["identify", "{ok}", "--time", "t", "--output", "y", "--step-time", "0", "--amplitude", "0"],
    "constant output": ["identify", "{constant_y}", "--time", "t", "--output", "y", "--step-time", "0.5", "--amplitude", "1"],
    "constant input column": ["identify", "{constant_u}", "--time", "t", "--output", "y", "--input", "u"],
    "structured multi-step": ["identify", "{ok}", "--time", "t", "--output", "y", "--input", "u", "--initial", "-1",
                              "--method", "structured"],
    "amplitude missing": ["identify", "{ok}", "--time", "t", "--output", "y", "--step-time", "0"],
    "area missing": ["identify", "{ok}", "--time", "t", "--output", "y", "--impulse-time", "0"],
    "impulse and step": ["identify", "{ok}", "--time", "t", "--output", "y", "--impulse-time", "0", "--area", "1",
                         "--step-time", "0", "--amplitude", "1"],
    "zero area": ["identify", "{ok}", "--time", "t", "--output", "y", "--impulse-time", "0", "--area", "0"],
    "initial with an impulse": ["identify", "{ok}", "--time", "t", "--output", "y", "--impulse-time", "0", "--area", "1",
                                "--initial", "0"],
    "iso and numbers": _step(log="{iso_and_numbers}"),
    "bad delimiter": _step("--delimiter", "::"),
    "wrong delimiter": _step("--delimiter", ";"),
    "bad missing": _step("--missing", "skip"),
    "quiet and progress": _step("--quiet", "--progress"),
    "batch quiet and progress": ["batch", "{tmp}", "--time", "t", "--output", "y", "--step-time", "0", "--amplitude",
                                 "1", "--out", "{tmp}/o", "--quiet", "--progress"],
    "no input at all": ["identify", "{ok}", "--time", "t", "--output", "y"],
    "input and step": ["identify", "{ok}", "--time", "t", "--output", "y", "--input", "u", "--step-time", "0",
                       "--amplitude", "1"],
    "initial without input": _step("--initial", "0"),
    "bad plot suffix": _step("--plot", "{tmp}/m.xyz"),
    "plot folder under a file": _step("--plot", "{ok}/no/m.png"),
    "json folder under a file": _step("--json", "{ok}/no/m.json"),
    "json is a folder": _step("--json", "{tmp}"),
    "bad orders": _step("--orders", "1,x"),
    "zero order": _step("--orders", "0"),
    "not a number option": ["identify", "{ok}", "--time", "t", "--output", "y", "--step-time", "soon", "--amplitude", "1"],
    "bad method": _step("--method", "fast"),
    "missing required": ["identify", "{ok}", "--time", "t"],
    "unknown option": _step("--x"),
    "unknown command": ["fly"],
    "no command": [],
}


@pytest.mark.parametrize("case", list(ERROR_CASES))
def test_error_exits_2_with_one_line(case, tmp_path, capsys):
    files = _bad_files(str(tmp_path))
    argv = [a.format(tmp=tmp_path, **files) for a in ERROR_CASES[case]]
    code, out, err = run(argv, capsys)
    assert code == 2, (case, out, err)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("ctkrs: error: ") and len(lines[0]) > len("ctkrs: error: ") + 10


@pytest.mark.parametrize("case", ["binary file", "missing output column", "no command"])
def test_error_paths_as_a_process(case, tmp_path):
    """The same through the interpreter: exactly one stderr line, no traceback."""
    files = _bad_files(str(tmp_path))
    argv = [a.format(tmp=tmp_path, **files) for a in ERROR_CASES[case]]
    p = subprocess.run([sys.executable, "-m", "ctkrs", *argv], capture_output=True, text=True, env=_env(), timeout=600)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and p.stderr.startswith("ctkrs: error:")


def test_error_message_says_what_to_fix(tmp_path, capsys):
    files = _bad_files(str(tmp_path))
    _, _, err = run(["identify", files["text_cell"], "--time", "t", "--output", "y", "--step-time", "0",
                     "--amplitude", "1"], capsys)
    assert "column 'y', line 5" in err and "'warm'" in err
    _, _, err = run(["identify", files["ok"], "--time", "t", "--output", "Y", "--step-time", "0", "--amplitude", "1"],
                    capsys)
    assert "'Y'" in err and "'t', 'y', 'u'" in err
    _, _, err = run(["identify", files["constant_u"], "--time", "t", "--output", "y", "--input", "u"], capsys)
    assert err.rstrip().endswith("If the step happened at the first sample, give --initial (the level before it)")
    _, _, err = run(["identify", files["iso_and_numbers"], "--time", "t", "--output", "y", "--step-time", "0",
                     "--amplitude", "1"], capsys)
    assert ("column 't' mixes numbers and ISO 8601 times (line 2: '0', line 5: '2024-05-01T12:00:03'); write every "
            "time in one form") in err
    _, _, err = run(["identify", files["ok"], "--time", "t", "--output", "y", "--impulse-time", "0", "--step-time", "0",
                     "--amplitude", "1"], capsys)
    assert "give one input, not several: --input COL" in err
    _, _, err = run(["identify", files["ok"], "--time", "t", "--output", "y", "--impulse-time", "0"], capsys)
    assert "give both --impulse-time X and --area A" in err


# -- the figure ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tclab_model(tclab):
    # The white-noise model, whose figures (113-state rational model, 4-state reduction) these tests pin.
    with pytest.warns(ctkrs.BoundWarning), pytest.warns(ctkrs.NoiseWarning):
        return ctkrs.identify(tclab.t, tclab.y, tclab.input, noise="white")


def _legend_texts(fig) -> list[str]:
    return [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]


@pytest.fixture(scope="module")
def tclab_check(tclab_model):
    return analysis.rational_check(tclab_model)


def test_plot_returns_a_figure_without_pyplot(tclab_model, tclab_check, tmp_path):
    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure

    before = plt.get_fignums()
    fig = plotting.model_figure(tclab_model, units=("s", "degC"), check=tclab_check)
    assert isinstance(fig, Figure)
    # no pyplot state (python-control imports pyplot, so check its figure registry, not the import)
    assert plt.get_fignums() == before
    titles = " | ".join(ax.get_title() for ax in fig.axes)
    for what in ("data and fit", "residuals", "impulse response", "Bode"):
        assert what in titles
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert "magnitude [dB]" in labels and "phase [deg]" in labels and "output [degC]" in labels
    legend = " | ".join(_legend_texts(fig))
    assert "exact" in legend and "rational" in legend and "reduced" in legend
    fig.savefig(tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 10_000


def test_model_plot_is_the_figure(tclab_model, monkeypatch):
    """model.plot() goes through plotting.model_figure (the rational part stubbed out: it is slow)."""
    from matplotlib.figure import Figure

    real = analysis.rational_check
    monkeypatch.setattr(analysis, "rational_check", lambda m, *a, **k: real(m, build=False))
    fig = tclab_model.plot(units=("s", "degC"))
    assert isinstance(fig, Figure)
    assert any("rational model not requested" in t for t in _legend_texts(fig))


def test_plot_survives_a_failing_rational_model(tclab_model, monkeypatch):
    def boom(*args, **kwargs):
        raise ctkrs.NumericalError("no stable Pade approximant")

    monkeypatch.setattr(ctkrs.KernelModel, "rational_model", boom)
    fig = tclab_model.plot()
    legend = " | ".join(_legend_texts(fig))
    assert "rational model not available" in legend
    assert "reduced" not in legend
    text = full_summary(tclab_model)
    assert "not available (NumericalError: no stable Pade approximant)" in text
    assert "second-order fit" in text  # the dominant poles do not depend on the rational model


def test_time_constants_from_an_accurate_reduced_model(paper_uniform):
    t, y, _ = paper_uniform
    model = ctkrs.identify(t, y, ctkrs.Step(0.5, 1.25))
    chk = analysis.rational_check(model)
    assert chk.accurate, chk
    tc = analysis.dominant_time_constants(model, chk)
    assert tc.source == "reduced model poles"
    # G0's dominant real pole is at 1 Hz: tau = 1 / (2 pi) = 0.159 s
    assert tc.values[0] == pytest.approx(1 / (2 * np.pi), rel=0.15)


def test_poles_of_a_resonance_are_reported_as_a_pair():
    """Issue 17 D: a lightly damped plant 4 / (s^2 + 0.4 s + 4) (wn 2 rad/s, zeta 0.1). The
    summary gives the pair's wn and zeta (not two time constants), says what it comes from and
    how well that fits, and the headline line is the same with and without the rational model."""
    import control

    t = np.linspace(0.0, 30.0, 600)
    _, y0 = control.step_response(control.tf([4.0], [1.0, 0.4, 4.0]), T=t)
    y = y0 + 0.01 * np.random.default_rng(0).standard_normal(t.size)
    m = ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0))
    tc = analysis.fit_time_constants(m)
    assert tc.values == () and len(tc.pairs) == 1
    wn, zeta = tc.pairs[0]
    assert wn == pytest.approx(2.0, rel=0.03) and zeta == pytest.approx(0.1, abs=0.03)
    assert tc.fit > 95.0 and tc.record_fit == pytest.approx(
        analysis.record_fit(m, control.tf([4.0], [1.0, 0.4, 4.0])), abs=1.0)
    with_rational = full_summary(m, check=analysis.rational_check(m))
    without = full_summary(m, check=analysis.rational_check(m, build=False))
    line = re.search(r"  dominant poles: .*\n.*\n", with_rational).group(0)
    assert line in without and "complex pair wn 2" in line and "tau" not in line.split("\n")[0]
    chk = analysis.rational_check(m)
    red = analysis.pole_time_constants(chk)
    assert red is not None and red.record_fit == chk.reduced_fit
    assert any(w == pytest.approx(2.0, rel=0.03) and z == pytest.approx(0.1, abs=0.03) for w, z in red.pairs)
    assert len(red.values) == len([p for p in red.poles if p.imag == 0])  # no time constant for a pair


@pytest.mark.parametrize("zeta", [0.3, 1.0, 1.0 + 1e-9, 2.5, 40.0])
def test_second_order_step_against_python_control(zeta):
    import control

    from ctkrs.analysis import _second_order_step

    t = np.linspace(0.0, 40.0, 2001)
    wn = 0.7
    _, want = control.step_response(control.tf([1.5], [1.0 / wn**2, 2.0 * zeta / wn, 1.0]), T=t)
    np.testing.assert_allclose(_second_order_step(t, 1.5, wn, zeta), want, atol=1e-9)


def test_format_transfer_function():
    import control

    s = control.tf("s")
    poly, tc_form = analysis.format_transfer_function(0.31 / ((16 * s + 1) * (135 * s + 1)))
    assert tc_form == "0.31 / ((135 s + 1)(16 s + 1))"
    assert poly == "0.0001435 / (s^2 + 0.06991 s + 0.000463)"
    _, tc_form = analysis.format_transfer_function(2 * (1 - 3 * s) / (s * (s**2 + 0.2 * s + 1)))
    assert tc_form == "2 (1 - 3 s) / (s (s^2/1^2 + 2*0.1 s/1 + 1))"


def test_reduced_model_record_fit(tclab_model, tclab_check):
    """The reduced model's FIT on the record (reported next to its H-inf error) against an
    independent simulation: python-control's step response on a fine uniform grid, interpolated."""
    import control

    chk = tclab_check
    fine = np.linspace(0.0, float(tclab_model.t.max() - tclab_model.input.start), 40001)
    _, s = control.step_response(chk.reduced, T=fine)
    y = tclab_model.input.amplitude * np.interp(tclab_model.t - tclab_model.input.start, fine, s)
    # the whole record (MATLAB compare): the sample at the step time is at rest, predicted 0
    want = ctkrs.fit_index(np.concatenate([0 * tclab_model.y_pre, y]), np.concatenate([tclab_model.y_pre, tclab_model.y]))
    assert chk.reduced_fit == pytest.approx(want, abs=0.02)  # measured 96.22 %
    # measured 84.50 %: this fixture's 4-state reduction is rejected (14.6 %); balanced truncation keeps
    # it strictly proper (D = 0), where residualisation gave 96.22 % with D != 0
    assert 80.0 < chk.reduced_fit < tclab_model.fit_percent
    assert f"its output fits the whole record {chk.reduced_fit:.2f} %" in full_summary(tclab_model, check=chk)
    # a multi-step model: superposed step responses
    t = np.linspace(0.0, 10.0, 400)
    u = ctkrs.PiecewiseConstant([0.5, 4.0], [1.0, -0.5])
    y0 = np.where(t > 0.5, 1 - np.exp(-(t - 0.5)), 0.0) - 1.5 * np.where(t > 4.0, 1 - np.exp(-(t - 4.0)), 0.0)
    y = y0 + 0.01 * np.random.default_rng(3).standard_normal(t.size)
    m = ctkrs.identify(t, y, u, orders=(1,))
    one_pole = control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    assert analysis.record_fit(m, one_pole) == pytest.approx(ctkrs.fit_index(y0, y - m.baseline), abs=1e-9)


def test_record_fit_impulse_and_defective():
    """record_fit against closed forms: an impulse-identified model and a double pole (defective A)."""
    import control

    t = np.linspace(0.0, 8.0, 300)
    g0 = t * np.exp(-t)  # impulse response of 1 / (s + 1)^2
    y = 0.5 * g0 + 0.002 * np.random.default_rng(4).standard_normal(t.size)
    m = ctkrs.identify(t, y, ctkrs.Impulse(0.0, 0.5), orders=(2,), baseline=None)
    double = control.ss([[-1.0, 1.0], [0.0, -1.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]])  # 1 / (s + 1)^2
    live = t >= 0.0
    # the sample at the impulse itself is not modelled (the lags start after it): predicted at rest
    sim = np.where(t > 0.0, 0.5 * g0, 0.0)
    assert analysis.record_fit(m, double) == pytest.approx(ctkrs.fit_index(sim, y), abs=1e-9)
    assert analysis.record_fit(m, control.tf([1.0], [1.0, 2.0, 1.0])) == pytest.approx(
        analysis.record_fit(m, double), abs=1e-9)  # a TransferFunction is converted


def test_logged_input_changing_at_every_sample(tmp_path, capsys):
    """No cap on the level changes (issue 14): a 500-sample log whose input changes at every sample
    (a first-order lag driven by it from rest, 1 % noise) is identified on the lag grid (3 s; the
    dense path took 178 s)."""
    rng = np.random.default_rng(2)
    n, dt = 500, 0.01
    u = rng.standard_normal(n)
    u[0] = 0.0
    y = np.zeros(n)
    a = np.exp(-dt / 0.2)
    for i in range(1, n):  # exact ZOH discretisation of 1 / (0.2 s + 1)
        y[i] = a * y[i - 1] + (1 - a) * u[i - 1]
    y += 0.01 * rng.standard_normal(n)
    path = tmp_path / "log.csv"
    path.write_text("t,y,u\n" + "".join(f"{i * dt:.4f},{y[i]:.6f},{u[i]:.6f}\n" for i in range(n)))
    code, out, err = run(["identify", str(path), "--time", "t", "--output", "y", "--input", "u",
                          "--json", str(tmp_path / "m.json")], capsys)
    assert code == 0, err
    assert f"read as {n - 1} level changes" in out
    m = ctkrs.load(tmp_path / "m.json")
    assert m.method == "grid"
    assert m.dc_gain == pytest.approx(1.0, rel=0.03)  # measured 1.0105


def test_missing_output_folders_are_created(tmp_path, tclab_csv, capsys):
    """--json and --plot into folders that do not exist yet create them (issue 17 H)."""
    js, png = tmp_path / "a" / "b" / "m.json", tmp_path / "c" / "m.png"
    code, out, err = run(["identify", tclab_csv, "--time", "time", "--output", "T1", "--step-time", "0",
                          "--amplitude", "100", "--noise", "white", "--json", str(js), "--plot", str(png)], capsys)
    assert code == 0, err
    assert ctkrs.load(js).noise == "white"
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_orders_messages_name_the_range(capsys):
    """--orders 9 and 0,9 say the allowed range (issue 17 H), not a tuple or only '>= 1'."""
    from ctkrs._core import MAX_ORDER

    for bad in ("9", "0,9", "1,x"):
        with pytest.raises(ctkrs.InputError, match=rf"integers from 1 to {MAX_ORDER}, got '{bad}'"):
            parse_orders(bad)
    assert parse_orders("3,1") == (3, 1)


def test_help_texts(capsys):
    for argv in (["--help"], ["batch", "--help"]):
        with pytest.raises(SystemExit):
            cli.main(argv)
    out = " ".join(capsys.readouterr().out.split())  # argparse wraps the lines
    assert "logged inputs" in out and "one JSON model per log" in out


def test_step_time_before_the_log_warns(tmp_path, capsys):
    """Issue 17 F from the shell: --step-time -50 on a log starting at 0 warns on stderr, with what
    the baseline then is, and still identifies."""
    t = np.linspace(0.0, 100.0, 200)
    y = 1.0 - np.exp(-(t + 50.0) / 20.0) + 0.002 * np.random.default_rng(6).standard_normal(t.size)
    path = write_csv(tmp_path / "late.csv", {"t": t, "y": y})
    code, out, err = run(["identify", path, "--time", "t", "--output", "y", "--step-time", "-50", "--amplitude", "1",
                          "--noise", "white", "--no-rational"], capsys)
    assert code == 0, err
    assert ("ctkrs: warning: the input starts at t = -50, 50 time units before the first sample (t = 0): baseline "
            "'auto' has no sample at rest, so the offset is estimated with a flat prior") in err


@pytest.mark.parametrize("sep", [";", ","])
def test_decimal_comma_file_gets_a_hint(tmp_path, capsys, sep):
    """Issue 17 H: a decimal-comma export, ';'-separated (cells like '21,5') or ','-separated
    (every row splits into twice the header's fields), fails with the hint."""
    path = tmp_path / "comma.csv"
    path.write_text(f"t{sep}y\n" + "".join(f"{i},0{sep}{20 + i},5\n" for i in range(20)), encoding="utf-8")
    code, _, err = run(["identify", str(path), "--time", "t", "--output", "y", "--step-time", "0", "--amplitude", "1"],
                       capsys)
    assert code == 2 and err.count("\n") == 1
    where = "column 't', line 2 is not a number: '0,0'" if sep == ";" else "line 2 has 4 fields but the header has 2"
    assert f"{path}: {where}; the file looks like it uses a decimal comma (21,5 for 21.5)" in err


def test_plot_predicts_with_the_given_input(monkeypatch):
    """Issue 17 H: model.plot(t_val, y_val, input=u_val) predicts with u_val (the figure's FIT is that
    of model.predict(t_val, input=u_val)); without input= on a new time base it says which input it uses."""
    from matplotlib.figure import Figure

    def lag(t, u):  # a first-order lag (tau 1) driven by the steps of u from rest
        return sum(d * np.where(t > s, 1.0 - np.exp(-(t - s)), 0.0) for s, d in u.steps())

    rng = np.random.default_rng(8)
    t = np.linspace(0.0, 10.0, 300)
    u_id = ctkrs.PiecewiseConstant([0.5, 5.0], [1.0, -0.5])
    m = ctkrs.identify(t, lag(t, u_id) + 0.01 * rng.standard_normal(t.size), u_id, orders=(1,), noise="white")
    t_val = np.linspace(0.0, 12.0, 250)
    u_val = ctkrs.PiecewiseConstant([1.0, 3.0, 8.0], [2.0, 0.5, 1.5])
    y_val = lag(t_val, u_val) + 0.01 * rng.standard_normal(t_val.size)
    real = analysis.rational_check
    monkeypatch.setattr(analysis, "rational_check", lambda mm, *a, **k: real(mm, build=False))  # slow otherwise
    fig = m.plot(t_val, y_val, input=u_val)
    want = ctkrs.fit_index(m.predict(t_val, input=u_val), y_val)
    assert isinstance(fig, Figure) and want > 95.0
    assert f"FIT {want:.2f} % (whole record)" in fig.axes[0].get_title()
    with pytest.warns(ctkrs.InputWarning, match=r"predicts with the identification input \(PiecewiseConstant "
                      r"with 2 level changes from t = 0.5\); pass input="):
        m.plot(t_val, y_val)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m.plot(t, lag(t, u_id))  # the identification times: no warning


@pytest.mark.parametrize("baseline", ["rest", "0.25"])
def test_baseline_option_is_identifys(tmp_path, capsys, baseline):
    """--baseline rest / a number: the model identify gives with that baseline (the saved file shows it)."""
    rng = np.random.default_rng(8)
    t = np.sort(rng.uniform(-2.0, 10.0, 300))
    y = 0.3 + np.where(t > 0, 1 - np.exp(-np.maximum(t, 0) / 2), 0.0) + 0.01 * rng.standard_normal(t.size)
    path = write_csv(tmp_path / "log.csv", {"t": t, "y": y})
    out = tmp_path / "m.json"
    code, _, err = run(["identify", path, "--time", "t", "--output", "y", "--step-time", "0", "--amplitude", "1",
                        "--noise", "white", "--baseline", baseline, "--no-rational", "--json", str(out)], capsys)
    assert code == 0, err
    b = baseline if baseline == "rest" else float(baseline)
    want = ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), noise="white", baseline=b)
    assert ctkrs.load(out).baseline == pytest.approx(want.baseline, rel=1e-12)
    assert ctkrs.load(out).baseline != ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), noise="white").baseline


def test_a_bad_baseline_option_says_what_it_takes(tmp_path, capsys):
    path = write_csv(tmp_path / "log.csv", {"t": np.arange(10.0), "y": np.arange(10.0)})
    code, _, err = run(["identify", path, "--time", "t", "--output", "y", "--step-time", "0", "--amplitude", "1",
                        "--baseline", "mean"], capsys)
    assert code == 2 and "expected auto, rest or a number, got 'mean'" in err


# -- issue 25: impulse tests, --quiet, --progress -----------------------------------------------


def test_impulse_test_from_the_command_line(tmp_path, capsys):
    """--impulse-time X --area A is identify(t, y, Impulse(X, A)): 1 / (s + 1)^2 hit by an impulse of area 0.5."""
    t = np.linspace(0.0, 8.0, 300)
    y = 1.0 + 0.5 * t * np.exp(-t) + 0.002 * np.random.default_rng(4).standard_normal(t.size)
    path = write_csv(tmp_path / "imp.csv", {"t": t, "y": y})
    js = tmp_path / "m.json"
    code, out, err = run(["identify", path, "--time", "t", "--output", "y", "--impulse-time", "0", "--area", "0.5",
                          "--no-rational", "--json", str(js)], capsys)
    assert code == 0, err
    m = ctkrs.load(js)
    assert m.input == ctkrs.Impulse(0.0, 0.5)
    assert m.to_dict() == ctkrs.identify(t, y, ctkrs.Impulse(0.0, 0.5)).to_dict()
    assert m.dc_gain == pytest.approx(1.0, rel=0.03)  # measured 0.9887
    assert f"{path}: 300 samples, impulse of area 0.5 at t = 0\n" in out


def _lag_logs(folder, n: int = 2) -> None:
    """n small step-test logs (1 / (2 s + 1), step of 1 at t = 1) and a broken one."""
    folder.mkdir()
    t = np.linspace(0.0, 20.0, 200)
    for k in range(n):
        y = np.where(t > 1.0, 1.0 - np.exp(-(t - 1.0) / 2.0), 0.0) + 0.01 * np.random.default_rng(k).standard_normal(t.size)
        write_csv(folder / f"log{k}.csv", {"t": t, "y": y})
    (folder / "broken.csv").write_text("t,y\n0,1\n1,oops\n")


def test_quiet_prints_only_the_files_written(tmp_path, tclab_csv, capsys):
    js, png = tmp_path / "m.json", tmp_path / "m.png"
    code, out, err = run(["identify", tclab_csv, "--time", "time", "--output", "T1", "--step-time", "0", "--amplitude",
                          "100", "--no-rational", "--quiet", "--json", str(js), "--plot", str(png)], capsys)
    assert code == 0 and (out, err) == (f"{js}\n{png}\n", "")
    assert ctkrs.load(js).input == ctkrs.Step(0.0, 100.0) and png.read_bytes()[:4] == b"\x89PNG"
    logs, models = tmp_path / "logs", tmp_path / "models"
    _lag_logs(logs)
    code, out, err = run(["batch", str(logs), "--time", "t", "--output", "y", "--step-time", "1", "--amplitude", "1",
                          "--orders", "1", "--quiet", "--out", str(models)], capsys)
    assert code == 2  # broken.csv
    assert out.splitlines() == [str(models / "log0.json"), str(models / "log1.json"), str(models / "summary.csv")]
    assert err.startswith("ctkrs: error: ") and "broken.csv" in err and err.count("\n") == 1


def test_show_progress(monkeypatch):
    """--progress draws the bar on any stderr, --quiet on none, else only on a terminal."""
    import argparse
    import io

    from ctkrs.cli.options import show_progress

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    ns = argparse.Namespace
    for stderr, plain in ((Terminal(), True), (io.StringIO(), False)):
        monkeypatch.setattr(sys, "stderr", stderr)
        assert show_progress(ns(quiet=False, progress=False)) is plain
        assert show_progress(ns(quiet=True, progress=False)) is False
        assert show_progress(ns(quiet=False, progress=True)) is True


def test_progress_into_a_pipe(tmp_path):
    """--progress draws the bars of identify and of batch on a piped stderr (the bar reaches 100 %)."""
    logs = tmp_path / "logs"
    _lag_logs(logs, n=1)
    (logs / "broken.csv").unlink()
    common = ["--time", "t", "--output", "y", "--step-time", "1", "--amplitude", "1", "--orders", "1", "--progress"]
    for argv, bar in ((["identify", str(logs / "log0.csv"), *common, "--no-rational"], "ctkrs identify"),
                      (["batch", str(logs), *common, "--out", str(tmp_path / "models")], "ctkrs identify_many")):
        p = subprocess.run([sys.executable, "-m", "ctkrs", *argv], capture_output=True, text=True, env=_env(), timeout=600)
        assert p.returncode == 0, p.stderr
        assert bar in p.stderr and "100%" in p.stderr, p.stderr


def test_progress_covers_the_command(tmp_path, capsys):
    """ctkrs identify --progress: one bar over the search, the residual check, the rational model, the
    summary and the figure, at 100 % only once the figure is written (it was at 100 % after the search)."""
    logs = tmp_path / "logs"
    _lag_logs(logs, n=1)
    png = tmp_path / "m.png"
    code, out, err = run(["identify", str(logs / "log0.csv"), "--time", "t", "--output", "y", "--step-time", "1",
                          "--amplitude", "1", "--orders", "1", "--progress", "--plot", str(png)], capsys)
    assert code == 0, err
    draws = [m.groups() for m in re.finditer(r"(\d+)/(\d+) stages \[[^,\]]*(?:, ([^\]]*?))?\s*\]", err)]
    counts = [int(n) for n, _, _ in draws]
    assert {int(total) for _, total, _ in draws} == {5} and counts == sorted(counts), err
    running = [label for _, _, label in draws if label]
    assert list(dict.fromkeys(running)) == ["search q = 1", "residual check", "rational model", "summary", "figure",
                                            "done"], err
    assert [label for n, _, label in draws if n == "5"] == ["done"] * 2, err  # the last update, and the bar closing
    assert png.exists() and "reduced transfer function" in out


@pytest.mark.parametrize("options", [["--initial-state", "estimate"], ["--noise", "ou", "--initial-state", "rest"]])
def test_identify_fits_as_channels_with_the_progress_stages(tmp_path, capsys, options):
    """The fits that run as the several-input case (the free response of a record not at rest, the OU
    term on the lag grid) go through the CLI's progress stages (they crashed it) and give identify's
    model of the same log."""
    from test_initial_state import mid_transient

    t, y, _, u, k = mid_transient(1, 2, n=1500)
    path = write_csv(tmp_path / "running.csv", {"time": t, "u": u(t), "y": y})
    js = tmp_path / "m.json"
    code, out, err = run(["identify", path, "--time", "time", "--output", "y", "--input", "u", "--orders", "2",
                          "--no-rational", "--json", str(js), *options], capsys)
    assert code == 0, err
    m = ctkrs.load(js)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # what the CLI printed as warnings
        ref = ctkrs.identify(t, y, m.input, orders=(2,), **{o.lstrip("-").replace("-", "_"): v
                                                            for o, v in zip(options[::2], options[1::2])})
    assert m.method == ref.method == "grid"
    assert m.dc_gain == pytest.approx(ref.dc_gain, rel=1e-9)
    if "estimate" in options:
        # (the input as logged at 1500 random sample times is too late by up to a sample gap at each switch:
        # here that error exceeds the noise, and the DC gain is far off with a band that says so)
        assert m.initial_response is not None and abs(m.dc_gain - k) < 2 * m.dc_gain_std, (m.dc_gain, m.dc_gain_std)
    else:
        assert m.noise == "ou" and m.initial_response is None
