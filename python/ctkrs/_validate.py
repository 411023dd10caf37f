"""Argument checks shared by the public functions: messages say what to fix."""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import InputError
from .inputs import Impulse, Input, PiecewiseConstant, Step


def array1(name: str, x: Any, *, allow_empty: bool = False) -> np.ndarray:
    """A finite, 1-D float64 array (contiguous copy)."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a 1-D array of real numbers") from None
    if a.ndim != 1:
        raise InputError(f"{name} must be 1-D, got an array of shape {a.shape}; pass a flat array (e.g. {name}.ravel())")
    if a.size == 0 and not allow_empty:
        raise InputError(f"{name} is empty; pass at least 3 samples after the input starts")
    bad = ~np.isfinite(a)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{name}[{i}] = {a[i]} is not finite; remove or interpolate the {int(bad.sum())} NaN/inf samples")
    return np.ascontiguousarray(a)


def samples(t: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
    t, y = array1("t", t), array1("y", y)
    if t.shape != y.shape:
        raise InputError(f"t has {t.size} samples but y has {y.size}; pass arrays of equal length")
    return t, y


def input_spec(u: Any) -> tuple[str, list[float], list[float]]:
    """The (kind, times, weights) tuple the Rust core takes."""
    if isinstance(u, Impulse):
        return ("impulse", [u.time], [u.area])
    if isinstance(u, (Step, PiecewiseConstant)):
        steps = u.steps()
        return ("step", [s[0] for s in steps], [s[1] for s in steps])
    raise InputError(f"input must be ctkrs.Step, ctkrs.Impulse or ctkrs.PiecewiseConstant, got {type(u).__name__}")


def orders(x: Any) -> list[int]:
    try:
        out = [int(q) for q in (x if np.iterable(x) else [x])]
    except (TypeError, ValueError):
        raise InputError(f"orders must be integers >= 1, got {x!r}") from None
    if not out or any(q < 1 for q in out) or any(float(q) != float(v) for q, v in zip(out, np.ravel(x))):
        raise InputError(f"orders must be a non-empty sequence of integers >= 1, got {x!r}")
    return sorted(set(out))


def method(m: Any) -> str:
    if m not in ("auto", "dense", "structured"):
        raise InputError(f"method must be 'auto', 'dense' or 'structured', got {m!r}")
    return str(m)


def positive(name: str, x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a positive number, got {x!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise InputError(f"{name} must be positive and finite, got {v}")
    return v


def as_input(u: Any) -> Input:
    input_spec(u)
    return u
