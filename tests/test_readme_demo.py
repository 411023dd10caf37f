"""The README's demo output against the code (issue 25: the README quoted a correlation time of
23.5 s where the code printed 22.68 s, a reduction error of 0.26 % against 0.24 %, other poles).

`ctkrs demo` is run here and its output compared with the README's block: the same text, and
each number equal to the printed one (integers exactly, a decimal to one unit of its last
digit, the most two runs on different machines were seen to differ by). Every number of the
paragraph after the block is then one of the block's (rounded to the digits quoted) or one of
the few figures measured below.
"""

from __future__ import annotations

import re
import warnings
from decimal import ROUND_HALF_EVEN, Decimal
from pathlib import Path

import pytest

import ctkrs
from ctkrs import analysis, cli, datasets

README = Path(__file__).resolve().parent.parent / "README.md"
_NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")
_INTRO = "`ctkrs demo --out demo` prints"


def _readme_parts() -> tuple[str, str]:
    """(the demo-output block, the paragraph after it) of README.md."""
    text = README.read_text()
    start = text.index(_INTRO)
    body = text.index("```text\n", start) + len("```text\n")
    end = text.index("\n```\n", body)
    after = text.index("\n\n", end + 1) + 2
    return text[body:end], text[after:text.index("\n\n", after)]


def _unit(s: str) -> Decimal:
    """One unit of the last printed digit of a number string ("6.0962e-05" -> 1e-9)."""
    mantissa, _, exp = s.lstrip("+-").partition("e")
    decimals = len(mantissa.partition(".")[2])
    return Decimal(1).scaleb(-decimals + (int(exp) if exp else 0))


def _agree(readme: str, printed: str) -> bool:
    if "." not in readme and "e" not in readme:  # counts, orders, states: exactly
        return readme == printed
    return abs(Decimal(readme) - Decimal(printed)) <= _unit(readme)


def _rounds_to(quoted: str, value: str) -> bool:
    """``value`` rounded to the digits of ``quoted`` is ``quoted`` (0.310358 -> "0.3104")."""
    return Decimal(value).quantize(_unit(quoted), rounding=ROUND_HALF_EVEN) == Decimal(quoted)


@pytest.fixture(scope="module")
def demo_output(tmp_path_factory):
    import contextlib
    import io

    out = tmp_path_factory.mktemp("readme") / "demo"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert cli.main(["demo", "--out", str(out)]) == 0
    return buf.getvalue().rstrip("\n").replace(f"{out}/tclab_demo.png", "demo/tclab_demo.png")


def test_readme_block_is_what_the_demo_prints(demo_output):
    block, _ = _readme_parts()
    assert _NUMBER.sub("#", block) == _NUMBER.sub("#", demo_output), \
        "README demo block differs in its text from `ctkrs demo`: paste the new output"
    quoted, printed = _NUMBER.findall(block), _NUMBER.findall(demo_output)
    off = [(a, b) for a, b in zip(quoted, printed) if not _agree(a, b)]
    assert not off, f"README demo block numbers drifted (README, printed): {off}"


def test_readme_paragraph_quotes_the_printed_numbers(demo_output):
    """Each number of the paragraph is the demo's (to its digits) or one measured here: the eq. 7
    difference to white noise, the DC gain with the mean at rest, the white-noise reduction's
    error, and the residualised reduction's 0.24 % the paragraph says was shown before."""
    from ctkrs.frequency import frequency_response
    from ctkrs.metrics import relative_hinf
    from ctkrs.reduction import balanced_reduction

    _, paragraph = _readme_parts()
    rec = datasets.tclab_step()
    m = ctkrs.identify(rec.t, rec.y, rec.input)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)  # white noise puts beta on its bound (README)
        warnings.simplefilter("ignore", ctkrs.NoiseWarning)
        white = ctkrs.identify(rec.t, rec.y, rec.input, noise="white")
    rest = ctkrs.identify(rec.t, rec.y, rec.input, baseline="rest")
    chk = analysis.rational_check(m)
    residualised = balanced_reduction(chk.full, 4, method="matchdc").ss
    assert float(residualised.D[0, 0]) != 0.0  # the feedthrough the paragraph describes
    measured = [
        str(white.neg_log_likelihood - m.neg_log_likelihood),
        str(rest.dc_gain), str(2 * rest.dc_gain_std),
        str(100 * analysis.rational_check(white).reduced_error),
        str(100 * relative_hinf(frequency_response(residualised, chk.omega), chk.exact)),
    ]
    known = _NUMBER.findall(demo_output) + measured
    stray = [x for x in _NUMBER.findall(paragraph) if not any(_rounds_to(x, k) for k in known)]
    assert not stray, f"README paragraph numbers not printed by the demo nor measured here: {stray}"


def test_the_number_check_catches_drift():
    """The comparison itself: the README's old figures fail it, a last-digit jitter passes."""
    assert not _agree("23.5", "22.68") and not _agree("0.26", "0.24") and not _agree("24", "25")
    assert _agree("22.68", "22.69") and _agree("6.0962e-05", "6.0963e-05") and not _agree("6.0962e-05", "6.0972e-05")
    assert _rounds_to("0.3104", "0.310358") and not _rounds_to("0.3104", "0.3093") and _rounds_to("141", "140.86")


def test_readme_tclab_table_is_what_the_bench_prints(capsys):
    """benches/tclab_table.py measures every FIT with ctkrs.compare; the README's table is its output
    (issue 25: the README quoted 96.95 and 96.82 % where compare gives 96.77 and 96.84 %)."""
    import runpy

    runpy.run_path(str(README.parent / "benches" / "tclab_table.py"), run_name="__main__")
    rows = capsys.readouterr().out.strip().splitlines()
    assert len(rows) == 5 and rows[0].startswith("| model |")
    missing = [r for r in rows if r not in README.read_text().splitlines()]
    assert not missing, f"README TCLab table drifted from benches/tclab_table.py: {missing}"
