"""A measured record: times, output, the input that produced it, names, units and provenance.

:class:`Record` is what the bundled datasets return and what :func:`ctkrs.compare`
takes; :meth:`Record.from_dataframe` builds one from a pandas DataFrame (pandas
is an optional extra, ``pip install "ctkrs[pandas]"``: the method only reads
columns, it never imports pandas) and :meth:`Record.from_csv` from a CSV log (the
reader of ``ctkrs identify``). The names and units label :meth:`ctkrs.Comparison.plot`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from ._validate import array1, as_input
from .errors import InputError
from .inputs import Impulse, Input, PiecewiseConstant, Sampled, Step

__all__ = ["Record"]


@dataclass(frozen=True)
class Record:
    """A measured record: ``t``, ``y``, the ``input`` that produced it, units, names and provenance.

    ``time_name``, ``output_name`` and ``input_name`` are the column names the record came from
    (the plots' labels)."""

    name: str
    t: np.ndarray
    y: np.ndarray
    input: Input
    time_unit: str = "s"
    output_unit: str = ""
    input_unit: str = ""
    source: str = ""
    time_name: str = "t"
    output_name: str = "y"
    input_name: str = "u"

    @classmethod
    def from_dataframe(
        cls,
        df: Any,
        time: str | None = None,
        output: str | None = None,
        input: Any = None,
        *,
        initial: float | None = None,
        units: Mapping[str, str] | None = None,
        name: str | None = None,
    ) -> "Record":
        """The record of the columns of a pandas DataFrame (or any mapping of columns).

        ``time``: the time column, or None for the index. Datetime or timedelta times become
        seconds since the first sample (``source`` says from when). ``output``: the output column.
        ``input``: a logged input column, read as a zero-order hold (it switches where the logged
        value changes and is ``initial`` before the first sample, default the first value: as
        ``ctkrs identify --input``), or a ctkrs input (``Step(...)``, ...). ``units``: column name ->
        unit, e.g. ``{"t": "s", "T1": "degC", "Q1": "%"}``."""
        if output is None or input is None:
            raise InputError("Record.from_dataframe needs output= (a column) and input= (a column or a ctkrs input)")
        columns = list(getattr(df, "columns", df))
        wanted = [c for c in (time, output, input if isinstance(input, str) else None) if c is not None]
        missing = [c for c in wanted if c not in columns]
        if missing:
            raise InputError(f"column(s) {', '.join(map(repr, missing))} not found; the frame has {columns!r}")
        raw_t = df.index if time is None else df[time]
        t, origin = _seconds(np.asarray(raw_t), "the index" if time is None else f"column {time!r}")
        cols = {output: array1(f"column {output!r}", np.asarray(df[output], dtype=float))}
        if isinstance(input, str):
            cols[input] = array1(f"column {input!r}", np.asarray(df[input], dtype=float))
        return cls._of_columns(t, cols, time or "t", output, input, initial, units, name, origin)

    @classmethod
    def from_csv(
        cls,
        path: str | os.PathLike[str],
        time: str | None = None,
        output: str | None = None,
        input: Any = None,
        *,
        initial: float | None = None,
        units: Mapping[str, str] | None = None,
        name: str | None = None,
        missing: str = "error",
        delimiter: str | None = None,
    ) -> "Record":
        """The record of a CSV log (header row), read as ``ctkrs identify`` reads it
        (:func:`ctkrs.csvlog.read_csv`); the other arguments as :meth:`from_dataframe` (``time`` is
        required here).

        ``time``: numbers, or ISO 8601 times (``2024-05-01T12:00:00.5``, with or without ``Z`` or
        ``+02:00`` but the same for every row), which become seconds since the earliest one
        (``source`` says which). ``missing``: ``"error"`` (default) refuses an empty, NaN or NA
        cell; ``"drop"`` leaves its row out and warns (:class:`ctkrs.InputWarning`) how many rows
        and which lines. ``delimiter``: one character (``"tab"`` for a tab), default: guessed
        among ``,``, ``;`` and tab."""
        from .csvlog import read_csv

        if time is None or output is None or input is None:
            raise InputError("Record.from_csv needs time= and output= (columns) and input= (a column or a ctkrs input)")
        path = os.fspath(path)
        log = read_csv(path, [time, output] + ([input] if isinstance(input, str) else []), time=time,
                       missing=missing, delimiter=delimiter)
        source = path if log.time_origin is None else f"{path}, column {time!r}: seconds since {log.time_origin}"
        return cls._of_columns(log.columns[time], log.columns, time, output, input, initial, units,
                               name or os.path.basename(path), source)

    @classmethod
    def _of_columns(
        cls, t: np.ndarray, cols: Mapping[str, np.ndarray], time: str, output: str, input: Any,
        initial: float | None, units: Mapping[str, str] | None, name: str | None, source: str,
    ) -> "Record":
        from .csvlog import input_from_column

        t = array1(f"column {time!r}", t)
        y = cols[output]
        if y.shape != t.shape:
            raise InputError(f"the time has {t.size} samples but the output {output!r} has {y.size}")
        if isinstance(input, str):
            u = input_from_column(t, cols[input], initial, name=f"input {input!r}")
            input_name = input
        else:
            if initial is not None:
                raise InputError("initial= goes with a logged input column (input='name')")
            u, input_name = as_input(input), _input_kind(as_input(input))
        units = dict(units or {})
        return cls(
            name=name or output,
            t=t,
            y=y,
            input=u,
            time_unit=str(units.get(time, "s")),
            output_unit=str(units.get(output, "")),
            input_unit=str(units.get(input, "")) if isinstance(input, str) else "",
            source=source,
            time_name=time,
            output_name=output,
            input_name=input_name,
        )


def _input_kind(u: Input) -> str:
    return {Step: "step", Impulse: "impulse", PiecewiseConstant: "input", Sampled: "input"}.get(type(u), "input")


def _seconds(a: np.ndarray, what: str) -> tuple[np.ndarray, str]:
    """Times as float seconds: datetimes and time deltas since the first sample, with where they start."""
    kind = a.dtype.kind
    if kind == "M":
        a = a.astype("datetime64[ns]")
        return (a - a.min()) / np.timedelta64(1, "s"), f"{what}: seconds since {a.min()}"
    if kind == "m":
        a = a.astype("timedelta64[ns]")
        return (a - a.min()) / np.timedelta64(1, "s"), f"{what}: seconds since {a.min() / np.timedelta64(1, 's'):g} s"
    return a, what
