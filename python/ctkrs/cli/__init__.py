"""Command line: ``ctkrs demo``, ``ctkrs identify`` and ``ctkrs batch`` (see ``ctkrs --help``).

``ctkrs demo [--out DIR]`` identifies the bundled TCLab heater step test,
prints the summary (q, lambda, beta, tau of eqs. 7-10, FIT of eq. 27, DC gain,
dominant poles, the reduced transfer function of section 3.5) and
writes ``DIR/tclab_demo.png``.

``ctkrs identify FILE.csv --time COL --output COL (--input COL | --step-time X
--amplitude A | --impulse-time X --area A) [--json OUT.json] [--plot OUT.png]``
does the same for a CSV log. ``--input COL`` reads the logged input as a
zero-order hold: it switches where the logged value changes, and before the
first sample it is ``--initial U0`` (default: the first logged value); one
change makes a :class:`ctkrs.Step`, several a :class:`ctkrs.PiecewiseConstant`.
The time column may hold ISO 8601 times (seconds since the earliest);
``--missing drop`` leaves out the rows with an empty, NaN or NA cell (and says
which on stderr), ``--delimiter D`` sets the column delimiter.

``ctkrs batch DIR ...`` identifies every log of a folder (:mod:`ctkrs.cli.batch`);
the logs are read by :mod:`ctkrs.csvlog` (also behind :class:`ctkrs.Record`), the options the commands share
are :mod:`ctkrs.cli.options`.

Exit status: 0 on success, 2 on a bad file, column, argument or data (one line
on stderr starting ``ctkrs: error:``, no traceback), 130 when interrupted.
Progress bars go to stderr when it is a terminal (always with ``--progress``);
``--quiet`` prints only the files written (warnings and errors still go to stderr).
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from typing import Any, Sequence

import numpy as np

from .._progress import Stages
from ..errors import CtkrsError, InputError
from ..inputs import Impulse, Input, PiecewiseConstant, Step
from ..report import full_summary
from .options import add_record_arguments, input_maker, parse_orders, read_log, show_progress

__all__ = ["main"]

#: Above this many samples the dense O(n^3) path may take minutes; the CLI says so.
_SLOW_DENSE = 1500


class _Parser(argparse.ArgumentParser):
    """argparse with exit status 2 and a one-line message pointing at ``--help``."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"ctkrs: error: {' '.join(message.split())}; see '{self.prog} --help'", file=sys.stderr)
        raise SystemExit(2)


# -- commands --------------------------------------------------------------------------------


def _check_plot_path(path: str) -> None:
    from .._optional import require

    FigureCanvasBase = require("matplotlib.backend_bases", "--plot").FigureCanvasBase  # the ctkrs[plot] extra
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    kinds = FigureCanvasBase.get_supported_filetypes()
    if ext not in kinds:
        raise InputError(
            f"--plot {path}: give a file name ending in one of {', '.join('.' + k for k in sorted(kinds))}"
        )
    _check_out_path("--plot", path)


def _check_out_path(flag: str, path: str) -> None:
    """Before any work: ``path`` can be written (a missing folder is created, as ``--out`` does)."""
    if os.path.isdir(path):
        raise InputError(f"{flag} {path} is a directory; give a file name")
    folder = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as e:
        raise InputError(f"{flag} {path}: cannot create the folder {folder} ({e.strerror})") from None
    if not os.access(folder, os.W_OK):
        raise InputError(f"{flag} {path}: the folder {folder} is not writable")


def _demo(args: argparse.Namespace) -> int:
    from .. import datasets
    from ..identify import identify, progress_stages
    from ..analysis import rational_check
    from ..plotting import model_figure

    from .._optional import require

    require("matplotlib.figure", "ctkrs demo (it writes a figure)")  # before any work
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise InputError(f"--out {args.out} exists and is not a folder")
    os.makedirs(args.out, exist_ok=True)
    png = os.path.join(args.out, "tclab_demo.png")
    _check_out_path("--out", png)
    rec = datasets.tclab_step()
    step = rec.input
    assert isinstance(step, Step)
    head = (
        f"{rec.name}: {rec.t.size} samples, step of {step.amplitude:g} {rec.input_unit} at t = {step.time:g} {rec.time_unit}"
        f" (the documented sensor dropout at t = {datasets.TCLAB_DROPOUT_TIME} s is removed)"
    )
    with Stages(progress_stages() + ["rational model", "summary", "figure"], desc="ctkrs demo",
                enabled=show_progress(args)) as bar:
        model = identify(rec.t, rec.y, step, progress=bar)
        with bar.stage("rational model"):
            chk = rational_check(model)
        with bar.stage("summary"):
            text = full_summary(model, head, time_unit=rec.time_unit, check=chk)
        with bar.stage("figure"):
            fig = model_figure(model, units=(rec.time_unit, rec.output_unit, "%"), check=chk,
                               title="TCLab heater step test",
                               reference=("published model 0.31 / ((135 s + 1)(16 s + 1))", _published_tclab()))
            fig.savefig(png, dpi=100)
    print(text)
    print("  published model (TCLab notebook): G(s) = 0.31 / ((135 s + 1)(16 s + 1)), DC gain 0.31")
    print(f"  plot written to {png}")
    return 0


def _published_tclab() -> Any:
    """The TCLab notebook's model of this step test, as a python-control system."""
    import control

    s = control.tf("s")
    return 0.31 / ((135 * s + 1) * (16 * s + 1))


def _describe(u: Input, column: str | None) -> str:
    src = f" (from column {column!r})" if column else ""
    if isinstance(u, Step):
        return f"step of {u.amplitude:g} at t = {u.time:g}{src}"
    if isinstance(u, Impulse):
        return f"impulse of area {u.area:g} at t = {u.time:g}"
    assert isinstance(u, PiecewiseConstant)
    return f"{len(u.steps())} input level changes from t = {u.start:g}{src}"


def _identify(args: argparse.Namespace) -> int:
    from ..identify import identify, progress_stages
    from ..analysis import rational_check
    from ..plotting import model_figure

    make_input = input_maker(args)
    orders = parse_orders(args.orders)
    if args.json:
        _check_out_path("--json", args.json)
    if args.plot:
        _check_plot_path(args.plot)

    def say(text: str) -> None:  # what --quiet leaves out
        if not args.quiet:
            print(text, flush=True)

    log = read_log(args.file, args)
    t, y = log.columns[args.time], log.columns[args.output]
    if log.time_origin is not None:
        say(f"{args.file}: column {args.time!r} read as ISO 8601 times, seconds since {log.time_origin}")
    u = make_input(t, log.columns)
    if isinstance(u, PiecewiseConstant):
        n_live = int(np.sum(t > u.start))
        say(f"{args.file}: input {args.input!r} read as {len(u.steps())} level changes (zero-order hold)")
        if n_live > _SLOW_DENSE and args.method == "dense":
            say(f"  note: the dense O(n^3) path with {n_live} samples may take minutes; --method grid does not")
    # --no-rational still measures the exact frequency response the summary and the figure use
    rational = "frequency response" if args.no_rational else "rational model"
    labels = progress_stages(orders) + [rational, "summary"] + (["figure"] if args.plot else [])
    with Stages(labels, desc="ctkrs identify", enabled=show_progress(args)) as bar:
        model = identify(t, y, u, orders=orders, method=args.method, noise=args.noise, kernel=args.kernel, baseline=args.baseline,
                         initial_state=args.initial_state, progress=bar)
        with bar.stage(rational):
            chk = rational_check(model, build=not args.no_rational)
        with bar.stage("summary"):
            text = full_summary(model, f"{args.file}: {t.size} samples, {_describe(u, args.input)}",
                                time_unit=args.time_unit, check=chk)
        if args.plot:
            with bar.stage("figure"):
                units = (args.time_unit, args.output_unit or "", args.input_unit or "")
                fig = model_figure(model, t, y, units=units, check=chk, title=os.path.basename(args.file))
                fig.savefig(args.plot, dpi=100)
    say(text)
    # --quiet: only the files written, one path per line
    if args.json:
        model.save(args.json)
        print(args.json if args.quiet else f"  model written to {args.json}")
    if args.plot:
        print(args.plot if args.quiet else f"  plot written to {args.plot}")
    return 0


def _parser() -> _Parser:
    from .._core import __version__

    parser = _Parser(prog="ctkrs", description="Continuous-time identification of linear systems from step tests and logged inputs "
                     "(stable-spline kernels, any sampling).")
    parser.add_argument("--version", action="version", version=f"ctkrs {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="{demo,identify,batch}")
    demo = sub.add_parser("demo", help="identify the bundled TCLab heater step test",
                          description="Identify the bundled TCLab heater step test, print the model, write DIR/tclab_demo.png.")
    demo.add_argument("--out", default=".", metavar="DIR", help="folder for tclab_demo.png (default: current folder)")
    ident = sub.add_parser(
        "identify", help="identify a CSV log",
        description="Identify a continuous-time model from a CSV log (header row, one column per signal).",
        epilog="Example: ctkrs identify log.csv --time t --output y --step-time 0 --amplitude 100 --json m.json --plot m.png"
               " (an impulse test: --impulse-time 0 --area 2 instead of the step)",
    )
    ident.add_argument("file", metavar="FILE.csv")
    add_record_arguments(ident)
    ident.add_argument("--no-rational", action="store_true",
                       help="skip the rational and reduced transfer functions (faster on long records); "
                            "the dominant poles come from a second-order fit to the step response either way")
    ident.add_argument("--json", metavar="OUT.json", help="write the model (ctkrs.load reads it)")
    ident.add_argument("--plot", metavar="OUT.png", help="write the figure")
    ident.add_argument("--time-unit", default="s", metavar="U", help="time unit for the labels (default s)")
    ident.add_argument("--output-unit", default="", metavar="U", help="output unit for the plot labels")
    ident.add_argument("--input-unit", default="", metavar="U", help="input unit for the plot labels")
    from .batch import add_batch_arguments

    add_batch_arguments(sub.add_parser(
        "batch", help="identify a folder of CSV logs (locally or on a Dask cluster)",
        description="Identify every CSV log of a folder with the same columns and input, locally or on a Dask "
                    "cluster (--scheduler); writes one JSON model per log and summary.csv to --out."))
    return parser


def _show_warning(message: Warning | str, category: type[Warning], *args: Any, **kwargs: Any) -> None:
    sys.stdout.flush()
    print(f"ctkrs: warning: {' '.join(str(message).split())}", file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ctkrs`` console script and ``python -m ctkrs``; returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.showwarning = _show_warning
            if args.command == "batch":
                from .batch import batch_main

                return batch_main(args)
            return _demo(args) if args.command == "demo" else _identify(args)
    except CtkrsError as e:
        sys.stdout.flush()
        print(f"ctkrs: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except OSError as e:  # writing the JSON or the plot
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        print(f"ctkrs: error: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ctkrs: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
