"""Command line: ``ctkrs demo`` and ``ctkrs identify`` (exit 2 on bad input, no traceback)."""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import warnings
from typing import Sequence

import numpy as np

from .errors import CtkrsError, InputError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        print(f"ctkrs: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _read_csv(path: str, columns: Sequence[str]) -> dict[str, np.ndarray]:
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            header = reader.fieldnames or []
            missing = [c for c in columns if c not in header]
            if missing:
                raise InputError(f"{path}: column(s) {', '.join(map(repr, missing))} not found; columns are {header}")
            rows = list(reader)
    except OSError as e:
        raise InputError(f"cannot read {path}: {e.strerror or e}") from None
    except (UnicodeDecodeError, csv.Error) as e:
        raise InputError(f"{path} is not a readable CSV file: {e}") from None
    out = {}
    for c in columns:
        try:
            out[c] = np.array([float(r[c]) for r in rows])
        except (TypeError, ValueError):
            bad = next(i for i, r in enumerate(rows) if not _is_float(r[c]))
            raise InputError(f"{path}: column {c!r} row {bad + 2} is not a number: {rows[bad][c]!r}") from None
    return out


def _is_float(x: object) -> bool:
    try:
        float(x)  # type: ignore[arg-type]
        return True
    except (TypeError, ValueError):
        return False


def _report(model, title: str) -> str:
    return f"{title}\n{model.summary()}"


def _demo(args: argparse.Namespace) -> int:
    from . import datasets
    from .identify import identify

    rec = datasets.tclab_step()
    model = identify(rec.t, rec.y, rec.input)
    print(_report(model, f"{rec.name}: {rec.t.size} samples, step of {rec.input.amplitude:g} {rec.input_unit} at t = 0"))
    print(f"  (the documented sensor dropout at t = {datasets.TCLAB_DROPOUT_TIME} s is removed)")
    print("  published model (TCLab notebook): G(s) = 0.31 / ((16 s + 1)(135 s + 1)), DC gain 0.31")
    os.makedirs(args.out, exist_ok=True)
    png = os.path.join(args.out, "tclab_demo.png")
    model.plot(units=(rec.time_unit, rec.output_unit)).savefig(png, dpi=110)
    print(f"  plot written to {png}")
    return 0


def _identify(args: argparse.Namespace) -> int:
    from .identify import identify
    from .inputs import Step

    if args.input is not None:
        raise InputError("--input (a logged piecewise-constant input column) is not supported yet; use --step-time and --amplitude")
    if args.step_time is None or args.amplitude is None:
        raise InputError("give --input COL, or both --step-time X and --amplitude A")
    cols = _read_csv(args.file, [args.time, args.output])
    model = identify(cols[args.time], cols[args.output], Step(args.step_time, args.amplitude), progress=sys.stderr.isatty())
    print(_report(model, f"{args.file}: {cols[args.time].size} samples"))
    if args.json:
        model.save(args.json)
        print(f"  model written to {args.json}")
    if args.plot:
        model.plot().savefig(args.plot, dpi=110)
        print(f"  plot written to {args.plot}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = _Parser(prog="ctkrs", description="Continuous-time identification with stable-spline kernels.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    demo = sub.add_parser("demo", help="identify the bundled TCLab heater step test")
    demo.add_argument("--out", default=".", help="folder for the plot (default: current folder)")
    ident = sub.add_parser("identify", help="identify a CSV log")
    ident.add_argument("file")
    ident.add_argument("--time", required=True, help="time column")
    ident.add_argument("--output", required=True, help="output column")
    ident.add_argument("--input", help="logged input column (zero-order hold)")
    ident.add_argument("--step-time", type=float, help="time of the input step")
    ident.add_argument("--amplitude", type=float, help="size of the input step")
    ident.add_argument("--json", help="write the model as JSON")
    ident.add_argument("--plot", help="write a PNG plot")
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            code = _demo(args) if args.command == "demo" else _identify(args)
        for w in caught:
            print(f"ctkrs: warning: {w.message}", file=sys.stderr)
        return code
    except CtkrsError as e:
        print(f"ctkrs: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
