"""The options ``ctkrs identify`` and ``ctkrs batch`` share: reading the logs, columns, input, kernel
orders, likelihood path, and what they print."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from .._validate import NOISE_MODELS
from ..errors import InputError
from ..inputs import Impulse, Step
from ..csvlog import CsvLog, input_from_column, read_csv

__all__ = ["add_record_arguments", "input_maker", "parse_orders", "read_log", "show_progress"]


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
    """The reading, column, input, search and printing options shared by ``ctkrs identify`` and ``ctkrs batch``."""
    each = " (every log)" if every_log else ""
    parser.add_argument("--time", required=True, metavar="COL",
                        help="time column: numbers, or ISO 8601 times (2024-05-01T12:00:00.5, with Z or +02:00 on "
                             "every row or on none), read as seconds since the earliest")
    parser.add_argument("--output", required=True, metavar="COL", help="output column")
    parser.add_argument("--delimiter", metavar="D",
                        help="column delimiter, one character or 'tab' (default: guessed among ',', ';' and tab)")
    parser.add_argument("--missing", default="error", choices=("error", "drop"),
                        help="an empty, NaN or NA cell: stop with an error (default), or drop its row (stderr "
                             "says how many rows and which lines)")
    parser.add_argument("--input", metavar="COL", help="logged input column, read as a zero-order hold")
    parser.add_argument("--initial", type=float, metavar="U0",
                        help="with --input: input level before the first sample (default: the first logged value)")
    parser.add_argument("--step-time", type=float, metavar="X", help=f"time of the input step{each}")
    parser.add_argument("--amplitude", type=float, metavar="A", help=f"size of the input step{each}")
    parser.add_argument("--impulse-time", type=float, metavar="X",
                        help=f"time of the input impulse{each} (instead of a step)")
    parser.add_argument("--area", type=float, metavar="A", help=f"area of the input impulse{each}")
    parser.add_argument("--orders", default="1,2,3", metavar="Q,...", help="kernel orders to try (default 1,2,3)")
    parser.add_argument("--method", default="auto", choices=("auto", "dense", "structured", "grid"),
                        help="likelihood path (default auto: by measured cost)")
    parser.add_argument("--noise", default="auto", choices=NOISE_MODELS,
                        help="noise model: white, white plus an exponentially correlated (OU) term, their Student-t "
                             "(heavy-tailed, glitch-robust) versions student and ou+student, or auto (by BIC)")
    parser.add_argument("--kernel", default="ss", choices=("ss", "dc", "auto"),
                        help="prior on the impulse response: ss (stable spline, default), dc (diagonal/correlated) or "
                             "auto (by the likelihood, ln n per extra hyperparameter)")
    parser.add_argument("--initial-state", default="auto", choices=("auto", "rest", "estimate"),
                        help="whether the log starts at rest: rest, estimate (the free response to the unlogged input "
                             "before the first sample) or auto (estimated when the likelihood and its decay say so)")
    parser.add_argument("--baseline", default="auto", type=parse_baseline, metavar="auto|rest|VALUE",
                        help="output level at rest: auto (an offset estimated with the model, default), rest (the "
                             "mean of the samples at or before the input start, taken as exact) or a number")
    shown = parser.add_mutually_exclusive_group()
    shown.add_argument("--quiet", action="store_true",
                       help="print only the files written (no summary, no progress bar); warnings and errors still "
                            "go to stderr")
    shown.add_argument("--progress", action="store_true",
                       help="show the progress bar on stderr even when it is not a terminal (default: on a terminal)")


def show_progress(args: argparse.Namespace) -> bool:
    """Whether to draw the progress bar: --progress always, --quiet never, else when stderr is a terminal."""
    if getattr(args, "progress", False):
        return True
    if getattr(args, "quiet", False):
        return False
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # a closed or replaced stderr
        return False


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


def read_log(path: str, args: argparse.Namespace) -> CsvLog:
    """The columns of one log that --time, --output and --input name, read with --delimiter and --missing."""
    col = getattr(args, "input", None)
    return read_csv(path, [args.time, args.output] + ([col] if col else []), time=args.time,
                    missing=getattr(args, "missing", "error"), delimiter=getattr(args, "delimiter", None), cli=True)


def input_maker(args: argparse.Namespace) -> Any:
    """A function (t, columns) -> Input for a log, from --input/--initial, --step-time/--amplitude or
    --impulse-time/--area (checked here, before any log is read)."""
    col, initial = getattr(args, "input", None), getattr(args, "initial", None)
    kinds: dict[tuple[str, ...], tuple[Any, ...]] = {
        ("--input COL",): (col,),
        ("--step-time X", "--amplitude A"): (getattr(args, "step_time", None), getattr(args, "amplitude", None)),
        ("--impulse-time X", "--area A"): (getattr(args, "impulse_time", None), getattr(args, "area", None)),
    }
    given = [k for k, values in kinds.items() if any(v is not None for v in values)]
    if len(given) != 1:
        raise InputError(("give one input, not several: " if given else "give the input: ") +
                         "--input COL (a logged input column), --step-time X --amplitude A (a step) "
                         "or --impulse-time X --area A (an impulse)")
    flags, values = given[0], kinds[given[0]]
    if None in values:
        raise InputError(f"give both {' and '.join(flags)}")
    if col is not None:
        return lambda t, cols: input_from_column(t, cols[col], initial, name=f"input {col!r}", cli=True)
    if initial is not None:
        raise InputError("--initial goes with --input COL")
    u = Step(*values) if flags[0] == "--step-time X" else Impulse(*values)
    return lambda t, cols: u
