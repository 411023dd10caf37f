"""Reading CSV logs: the named columns (:func:`read_csv`; numbers, and ISO 8601 times in the time
column) and a logged input column as a zero-order hold (:func:`input_from_column`)."""

from __future__ import annotations

import csv
import datetime
import io
import math
import re
import warnings
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .errors import InputError, InputWarning
from .inputs import Input, PiecewiseConstant, Step

__all__ = ["CsvLog", "read_csv", "input_from_column"]

_DECIMAL_COMMA = re.compile(r"[+-]?\d+,\d+([eE][+-]?\d+)?")
_COMMA_HINT = ("; the file looks like it uses a decimal comma (21,5 for 21.5): export it with a decimal point, "
               "or replace the decimal commas with points (keeping ';' or tabs between the columns)")
#: ISO 8601 extended format: a date, optionally a time (T or a space), fractional seconds and a UTC offset.
_ISO = re.compile(r"(\d{4})-(\d{2})-(\d{2})(?:[T ](\d{2}):(\d{2})(?::(\d{2})(?:[.,](\d+))?)?(Z|[+-]\d{2}(?::?\d{2})?)?)?")
#: Cells read as missing besides the empty one (lower case): NaN in float's spellings, and R's NA.
_MISSING = frozenset({"nan", "+nan", "-nan", "na"})
#: How many line numbers of dropped rows the warning lists.
_SHOWN = 5


def _option(name: str, cli: bool, value: str = "") -> str:
    """An option as the caller spells it: ``--name value`` on the command line, ``name='value'`` in Python."""
    if cli:
        return f"--{name}" + (f" {value}" if value else "")
    return f"{name}=" + (repr(value) if value else "")


@dataclass(frozen=True)
class CsvLog:
    """What :func:`read_csv` read: ``columns`` (name -> float array, all of one length) and, for a time
    column of ISO 8601 times, ``time_origin``: the earliest time as written (the times are seconds since it)."""

    columns: dict[str, np.ndarray]
    time_origin: str | None = None


def _sniff(sample: str) -> type[csv.Dialect] | str:
    try:
        return csv.Sniffer().sniff(sample, delimiters=",;\t")
    except csv.Error:
        return "excel"


def _delimiter(d: str, cli: bool) -> str:
    if d in ("tab", "\\t"):  # what a shell passes for a tab
        return "\t"
    if len(d) != 1 or d.isalnum() or d in "\"\r\n":
        raise InputError(f"{_option('delimiter', cli)} must be one character other than a letter, digit, quote or "
                         f"newline (e.g. ';', ',' or 'tab'), got {d!r}")
    return d


def _text(path: str) -> str:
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
    return text


def read_csv(
    path: str, columns: Sequence[str], *, time: str | None = None, missing: str = "error",
    delimiter: str | None = None, cli: bool = False,
) -> CsvLog:
    """The named columns of a CSV file (header row first).

    ``delimiter``: one character (``"tab"`` for a tab); None guesses among ``,``, ``;`` and tab.
    ``time``: the time column (one of ``columns``), numbers or ISO 8601 times
    (``2024-05-01T12:00:00.250+02:00``; a space may replace the T): these become seconds since the
    earliest one, to the nanosecond. Times with a UTC offset (or ``Z``) are instants, so a log across
    a daylight-saving change stays right; times without one are read as written. A column mixing
    numbers and ISO times, or times with and without an offset, is refused.
    ``missing``: a cell that is empty, NaN or NA is an error (``"error"``), or its row is left out
    (``"drop"``), with an :class:`ctkrs.InputWarning` giving how many rows and their first line numbers.
    ``cli``: name the command-line flags (``--missing drop``) in the messages instead of the keywords.

    Raises :class:`ctkrs.InputError` with the file, column and line for an unreadable file, a
    missing column or a cell that is neither a finite number (a time) nor missing.
    """
    if missing not in ("error", "drop"):
        raise InputError(f"{_option('missing', cli)} must be 'error' or 'drop', got {missing!r}")
    text = _text(path)
    fmt: dict[str, Any] = ({"dialect": _sniff(text[:8192])} if delimiter is None
                           else {"delimiter": _delimiter(delimiter, cli)})
    try:
        reader = csv.reader(io.StringIO(text), **fmt)
        rows = [(reader.line_num, r) for r in reader if "".join(r).strip()]  # physical line numbers; blank rows skipped
    except csv.Error as e:
        raise InputError(f"{path} is not a readable CSV file: {e}") from None
    if not rows:  # e.g. a file of delimiters only: every row is blank
        raise InputError(f"{path} has no header row: every row is blank")
    header = [h.strip() for h in rows[0][1]]
    absent = [c for c in columns if c not in header]
    if absent:
        hint = ""
        if len(header) == 1:  # two columns are always asked for: the file's delimiter was not found
            hint = f"; the header is one field: give the file's delimiter ({_option('delimiter', cli)})"
        raise InputError(f"{path}: column(s) {', '.join(map(repr, absent))} not found; the header has "
                         f"{', '.join(map(repr, header))}{hint}")
    body = rows[1:]
    if not body:
        raise InputError(f"{path} has a header but no data rows")
    for line, r in body:
        if len(r) > len(header) and any(cell.strip() for cell in r[len(header):]):
            # "0,5,21,3" under the header "t,y": a decimal comma in a comma-separated file splits each number
            hint = _COMMA_HINT if len(r) >= 2 * len(header) else ""
            raise InputError(f"{path}: line {line} has {len(r)} fields but the header has {len(header)}{hint}")
    names = list(dict.fromkeys(columns))
    lines = [line for line, _ in body]
    texts = {c: [r[j].strip() if j < len(r) else "" for _, r in body] for c, j in ((c, header.index(c)) for c in names)}
    values: dict[str, np.ndarray] = {}  # NaN where a cell is missing
    ns: list[int | None] | None = None  # the time column's ISO 8601 times, None where missing
    gap = np.zeros(len(body), dtype=bool)
    for c, cells in texts.items():
        if c == time and _ISO.fullmatch(next((x for x in cells if not _missing(x)), "")):
            ns = _iso_ns_column(path, c, cells, lines)
            gap |= np.array([n is None for n in ns])
        else:
            values[c] = _numbers(path, c, cells, lines, time=c == time)
            gap |= np.isnan(values[c])
    if gap.any():
        _missing_rows(path, names, texts, lines, np.flatnonzero(gap), missing, cli)
    keep = np.flatnonzero(~gap)
    out = {c: v[keep] for c, v in values.items()}
    origin = None
    if ns is not None and time is not None:
        first = min(keep, key=ns.__getitem__)
        t0 = ns[first]
        # exact integer nanoseconds, one correctly rounded division each: "...12:00:00.5" gives 0.5 as float("0.5") does
        out[time] = np.array([(ns[k] - t0) / 10**9 for k in keep])  # type: ignore[operator]
        origin = texts[time][first]
    return CsvLog({c: out[c] for c in names}, origin)


def _missing_rows(path: str, names: list[str], texts: dict[str, list[str]], lines: list[int], gone: np.ndarray,
                  missing: str, cli: bool) -> None:
    """The rows ``gone`` have a missing cell: an error naming the first, or (``missing="drop"``) a warning."""
    if missing == "error":
        k = gone[0]
        c = next(c for c in names if _missing(texts[c][k]))
        what = "is empty" if texts[c][k] == "" else f"is {texts[c][k]!r}"
        raise InputError(f"{path}: column {c!r}, line {lines[k]} {what}; fill the missing samples, or give "
                         f"{_option('missing', cli, 'drop')} to leave their rows out")
    cols = ", ".join(map(repr, names))
    if gone.size == len(lines):
        raise InputError(f"{path}: every data row has an empty, NaN or NA cell in column(s) {cols}")
    shown = ", ".join(str(lines[k]) for k in gone[:_SHOWN]) + (f" and {gone.size - _SHOWN} more" if gone.size > _SHOWN else "")
    warnings.warn(f"{path}: dropped {gone.size} of {len(lines)} data rows with an empty, NaN or NA cell in column(s) "
                  f"{cols} (line{'s' if gone.size > 1 else ''} {shown})", InputWarning, stacklevel=4)


def _missing(cell: str) -> bool:
    return cell == "" or cell.lower() in _MISSING


def _numbers(path: str, name: str, cells: list[str], lines: list[int], *, time: bool) -> np.ndarray:
    """The numbers of a column, NaN for a missing cell."""
    vals = np.empty(len(cells))
    for i, cell in enumerate(cells):
        try:
            x = float(cell)  # "nan" parses: missing
        except ValueError:
            if _missing(cell):
                x = math.nan
            elif time and _ISO.fullmatch(cell):
                k = next(k for k, c in enumerate(cells) if not _missing(c))
                raise InputError(_mixed(path, name, "numbers and ISO 8601 times", (lines[k], cells[k]),
                                        (lines[i], cell))) from None
            else:
                what = f"is not a number: {cell!r}"
                if _DECIMAL_COMMA.fullmatch(cell):
                    what += _COMMA_HINT
                raise InputError(f"{path}: column {name!r}, line {lines[i]} {what}") from None
        if math.isinf(x):
            raise InputError(f"{path}: column {name!r}, line {lines[i]} is {cell!r}; remove or fill the non-finite samples")
        vals[i] = x
    return vals


def _mixed(path: str, name: str, what: str, a: tuple[int, str], b: tuple[int, str],
           fix: str = "write every time in one form") -> str:
    return f"{path}: column {name!r} mixes {what} (line {a[0]}: {a[1]!r}, line {b[0]}: {b[1]!r}); {fix}"


def _iso_ns_column(path: str, name: str, cells: list[str], lines: list[int]) -> list[int | None]:
    """A column of ISO 8601 times as integer nanoseconds (:func:`_iso_ns`), None for a missing cell."""
    ns: list[int | None] = []
    first: tuple[bool, int] | None = None  # whether the first time has an offset, and its row
    for i, cell in enumerate(cells):
        if _missing(cell):
            ns.append(None)
            continue
        m = _ISO.fullmatch(cell)
        if first is None:
            first = (m is not None and m.group(8) is not None, i)
        j = first[1]
        if m is None:
            try:
                float(cell)
            except ValueError:
                raise InputError(f"{path}: column {name!r}, line {lines[i]} is not an ISO 8601 time "
                                 f"(2024-05-01T12:00:00.5, optionally with Z or +02:00): {cell!r}") from None
            raise InputError(_mixed(path, name, "numbers and ISO 8601 times", (lines[j], cells[j]), (lines[i], cell)))
        if first[0] != (m.group(8) is not None):
            raise InputError(_mixed(path, name, "times with and without a UTC offset (Z or +02:00)",
                                    (lines[j], cells[j]), (lines[i], cell), "give every time an offset, or none"))
        try:
            ns.append(_iso_ns(m))
        except ValueError as e:
            raise InputError(f"{path}: column {name!r}, line {lines[i]} is not a valid time: {cell!r} ({e})") from None
    return ns


def _iso_ns(m: re.Match[str]) -> int:
    """Integer nanoseconds since 0001-01-01 of a matched ISO 8601 time (UTC when it has an offset)."""
    year, month, day, hour, minute, second, frac, tz = m.groups()
    days = datetime.date(int(year), int(month), int(day)).toordinal()  # ValueError for a day that does not exist
    h, mi, s = int(hour or 0), int(minute or 0), int(second or 0)
    if h > 23 or mi > 59 or s > 59:
        raise ValueError("hour, minute or second out of range")
    shift = 0
    if tz not in (None, "Z"):
        oh, om = int(tz[1:3]), (int(tz[-2:]) if len(tz) > 3 else 0)
        if oh > 23 or om > 59:
            raise ValueError("UTC offset out of range")
        shift = (1 if tz[0] == "+" else -1) * (oh * 3600 + om * 60)
    secs = days * 86400 + h * 3600 + mi * 60 + s - shift
    return secs * 10**9 + int((frac or "")[:9].ljust(9, "0"))


def input_from_column(t: Any, u: Any, initial: float | None = None, *, name: str = "input", cli: bool = False) -> "Input":
    """The zero-order-hold input of a logged input column.

    The input switches at the sample times where the logged value changes
    (samples sorted by time) and is ``initial`` before the first sample
    (default: the first logged value, i.e. no change at the first sample).
    One change gives a :class:`ctkrs.Step` of the level difference, several a
    :class:`ctkrs.PiecewiseConstant` (``initial`` = the level before the first
    switch). Only level changes matter: the output baseline absorbs the level.
    Any number of changes: the lag-grid path (method "grid") costs one O((n + m) p)
    pass over the record; memory is checked by :func:`ctkrs.identify`. ``cli``: the
    messages name ``--initial`` instead of ``initial=``.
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
        raise InputError(f"{_option('initial', cli)} must be finite, got {initial!r}")
    prev = np.concatenate([[init], u[:-1]])
    change = np.flatnonzero(u != prev)
    if change.size == 0:
        raise InputError(
            f"the {name} column is constant ({init:g}) and equals the level before the log: no excitation. "
            f"If the step happened at the first sample, give {_option('initial', cli)} (the level before it)"
        )
    times, values = t[change], u[change]
    # several rows at one time stamp: the last value logged at that time holds
    last = np.flatnonzero(np.append(np.diff(times) > 0, True))
    times, values = times[last], values[last]
    if times.size == 1:
        return Step(float(times[0]), float(values[0] - init))
    return PiecewiseConstant(times, values, initial=init)
