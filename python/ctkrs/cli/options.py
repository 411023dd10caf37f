"""The options ``ctkrs identify`` and ``ctkrs batch`` share: columns, input, kernel orders, likelihood path."""

from __future__ import annotations

import argparse
import math
from typing import Any

from ..errors import InputError
from ..inputs import Step
from ..csvlog import input_from_column

__all__ = ["add_record_arguments", "input_maker", "parse_orders"]


def parse_orders(text: Any) -> tuple[int, ...]:
    """``--orders Q,...`` as a tuple (None: the default 1, 2, 3)."""
    if text is None:
        return (1, 2, 3)
    from .._core import MAX_ORDER

    what = f"--orders must be a comma-separated list of integers from 1 to {MAX_ORDER}, got {str(text)!r}"
    try:
        qs = tuple(int(q) for q in str(text).split(",") if q.strip())
    except ValueError:
        raise InputError(what) from None
    if not qs or min(qs) < 1 or max(qs) > MAX_ORDER:
        raise InputError(what)
    return qs


def add_record_arguments(parser: argparse.ArgumentParser, *, every_log: bool = False) -> None:
    """The column, input and search options shared by ``ctkrs identify`` and ``ctkrs batch``."""
    each = " (every log)" if every_log else ""
    parser.add_argument("--time", required=True, metavar="COL", help="time column")
    parser.add_argument("--output", required=True, metavar="COL", help="output column")
    parser.add_argument("--input", metavar="COL", help="logged input column, read as a zero-order hold")
    parser.add_argument("--initial", type=float, metavar="U0",
                        help="with --input: input level before the first sample (default: the first logged value)")
    parser.add_argument("--step-time", type=float, metavar="X", help=f"time of the input step{each}")
    parser.add_argument("--amplitude", type=float, metavar="A", help=f"size of the input step{each}")
    parser.add_argument("--orders", default="1,2,3", metavar="Q,...", help="kernel orders to try (default 1,2,3)")
    parser.add_argument("--method", default="auto", choices=("auto", "dense", "structured", "grid"),
                        help="likelihood path (default auto: by measured cost)")
    parser.add_argument("--noise", default="auto", choices=("auto", "white", "ou"),
                        help="noise model: white, white plus an exponentially correlated (OU) term, or auto (by BIC)")
    parser.add_argument("--baseline", default="auto", type=parse_baseline, metavar="auto|rest|VALUE",
                        help="output level at rest: auto (an offset estimated with the model, default), rest (the "
                             "mean of the samples at or before the input start, taken as exact) or a number")


def parse_baseline(text: str) -> "str | float":
    """--baseline: "auto", "rest" or a finite number."""
    if text in ("auto", "rest"):
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected auto, rest or a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def input_maker(args: argparse.Namespace) -> Any:
    """A function (t, columns) -> Input for a log, from --input/--initial or --step-time/--amplitude
    (checked here, before any log is read)."""
    col, initial = getattr(args, "input", None), getattr(args, "initial", None)
    step_time, amplitude = getattr(args, "step_time", None), getattr(args, "amplitude", None)
    if col is not None:
        if step_time is not None or amplitude is not None:
            raise InputError("give either --input COL or --step-time X --amplitude A, not both")
        return lambda t, cols: input_from_column(t, cols[col], initial, name=f"input {col!r}")
    if step_time is None or amplitude is None:
        raise InputError("give --input COL (a logged input column), or both --step-time X and --amplitude A")
    if initial is not None:
        raise InputError("--initial goes with --input COL")
    u = Step(step_time, amplitude)
    return lambda t, cols: u
