"""Reading CSV logs: the numeric columns (:func:`read_csv`) and a logged input column as a zero-order hold (:func:`input_from_column`)."""

from __future__ import annotations

import csv
import io
import math
import re
from typing import Any, Sequence

import numpy as np

from .errors import InputError
from .inputs import Input, PiecewiseConstant, Step

__all__ = ["read_csv", "input_from_column"]

_DECIMAL_COMMA = re.compile(r"[+-]?\d+,\d+([eE][+-]?\d+)?")
_COMMA_HINT = ("; the file looks like it uses a decimal comma (21,5 for 21.5): export it with a decimal point, "
               "or replace the decimal commas with points (keeping ';' or tabs between the columns)")


def _sniff(sample: str) -> type[csv.Dialect] | str:
    try:
        return csv.Sniffer().sniff(sample, delimiters=",;\t")
    except csv.Error:
        return "excel"


def read_csv(path: str, columns: Sequence[str]) -> dict[str, np.ndarray]:
    """The named numeric columns of a CSV file (delimiter ``,``, ``;`` or tab; header row first).

    Raises :class:`ctkrs.InputError` with the file, column and row for an
    unreadable file, a missing column or a cell that is not a finite number.
    """
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            text = fh.read()
    except IsADirectoryError:
        raise InputError(f"{path} is a directory, not a CSV file") from None
    except OSError as e:
        raise InputError(f"cannot read {path}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path} is not a text CSV file (not UTF-8)") from None
    if "\x00" in text:
        raise InputError(f"{path} is not a text CSV file (binary content)")
    if not text.strip():
        raise InputError(f"{path} is empty")
    try:
        reader = csv.reader(io.StringIO(text), _sniff(text[:8192]))
        rows = [r for r in reader if any(cell.strip() for cell in r)]
    except csv.Error as e:
        raise InputError(f"{path} is not a readable CSV file: {e}") from None
    header = [h.strip() for h in rows[0]]
    missing = [c for c in columns if c not in header]
    if missing:
        raise InputError(
            f"{path}: column(s) {', '.join(map(repr, missing))} not found; the header has {', '.join(map(repr, header))}"
        )
    body = rows[1:]
    if not body:
        raise InputError(f"{path} has a header but no data rows")
    for i, r in enumerate(body):
        if len(r) > len(header) and any(cell.strip() for cell in r[len(header):]):
            # "0,5,21,3" under the header "t,y": a decimal comma in a comma-separated file splits each number
            hint = _COMMA_HINT if len(r) >= 2 * len(header) else ""
            raise InputError(f"{path}: line {i + 2} has {len(r)} fields but the header has {len(header)}{hint}")
    out = {}
    for c in dict.fromkeys(columns):
        j = header.index(c)
        vals = np.empty(len(body))
        for i, r in enumerate(body):
            cell = r[j].strip() if j < len(r) else ""
            try:
                x = float(cell)
            except ValueError:
                what = "is empty" if cell == "" else f"is not a number: {cell!r}"
                if _DECIMAL_COMMA.fullmatch(cell):
                    what += _COMMA_HINT
                raise InputError(f"{path}: column {c!r}, line {i + 2} {what}") from None
            if not math.isfinite(x):
                raise InputError(f"{path}: column {c!r}, line {i + 2} is {cell!r}; remove or fill the non-finite samples")
            vals[i] = x
        out[c] = vals
    return out


def input_from_column(t: Any, u: Any, initial: float | None = None, *, name: str = "input") -> "Input":
    """The zero-order-hold input of a logged input column.

    The input switches at the sample times where the logged value changes
    (samples sorted by time) and is ``initial`` before the first sample
    (default: the first logged value, i.e. no change at the first sample).
    One change gives a :class:`ctkrs.Step` of the level difference, several a
    :class:`ctkrs.PiecewiseConstant` (``initial`` = the level before the first
    switch). Only level changes matter: the output baseline absorbs the level.
    Any number of changes: the lag-grid path (method "grid") costs one O((n + m) p)
    pass over the record; memory is checked by :func:`ctkrs.identify`.
    """
    t = np.asarray(t, dtype=float).ravel()
    u = np.asarray(u, dtype=float).ravel()
    if t.shape != u.shape or t.size == 0:
        raise InputError(f"the time and {name} columns must be non-empty and of equal length")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(u))):
        raise InputError(f"the time and {name} columns must be finite")
    order = np.argsort(t, kind="stable")
    t, u = t[order], u[order]
    init = float(u[0]) if initial is None else float(initial)
    if not math.isfinite(init):
        raise InputError(f"--initial must be finite, got {initial!r}")
    prev = np.concatenate([[init], u[:-1]])
    change = np.flatnonzero(u != prev)
    if change.size == 0:
        raise InputError(
            f"the {name} column is constant ({init:g}) and equals the level before the log: no excitation. "
            "If the step happened at the first sample, give --initial (the level before it)"
        )
    times, values = t[change], u[change]
    # several rows at one time stamp: the last value logged at that time holds
    last = np.flatnonzero(np.append(np.diff(times) > 0, True))
    times, values = times[last], values[last]
    if times.size == 1:
        return Step(float(times[0]), float(values[0] - init))
    return PiecewiseConstant(times, values, initial=init)
