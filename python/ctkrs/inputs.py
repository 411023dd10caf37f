"""Input signals with closed-form output kernels (method.md section 2).

Each input is an immutable value object and owns its component form
(:meth:`components`): the ``(kind, times, weights)`` superposition of unit steps
or impulses the Rust core takes (docs/method.md section 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, Union

import numpy as np

from .errors import InputError

__all__ = ["Step", "Impulse", "PiecewiseConstant", "Sampled", "Input", "Components", "input_from_dict"]

#: ``(kind, times, weights)``: u(t) = sum_k weights[k] e(t - times[k]), e a unit step or a Dirac impulse.
Components = tuple[Literal["step", "impulse"], list[float], list[float]]


def _step_components(steps: tuple[tuple[float, float], ...]) -> Components:
    return ("step", [s[0] for s in steps], [s[1] for s in steps])


def _finite(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(x):
        raise InputError(f"{name} must be finite, got {x}")
    return x


@dataclass(frozen=True)
class Step:
    """Step of ``amplitude`` at ``time``: u(t) = amplitude for t >= time, 0 before."""

    time: float = 0.0
    amplitude: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", _finite("Step time", self.time))
        amp = _finite("Step amplitude", self.amplitude)
        if amp == 0.0:
            raise InputError("Step amplitude is zero: the output carries no information; pass the actual step size")
        object.__setattr__(self, "amplitude", amp)

    @property
    def start(self) -> float:
        """Time from which the input excites the system."""
        return self.time

    def steps(self) -> tuple[tuple[float, float], ...]:
        """The input as superposed steps ``(time, delta)``."""
        return ((self.time, self.amplitude),)

    def components(self) -> Components:
        """The superposition the Rust core takes: one step."""
        return _step_components(self.steps())

    def to_dict(self) -> dict[str, Any]:
        return {"type": "step", "time": self.time, "amplitude": self.amplitude}


@dataclass(frozen=True)
class Impulse:
    """Dirac impulse of ``area`` at ``time``."""

    time: float = 0.0
    area: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", _finite("Impulse time", self.time))
        area = _finite("Impulse area", self.area)
        if area == 0.0:
            raise InputError("Impulse area is zero: the output carries no information; pass the actual impulse area")
        object.__setattr__(self, "area", area)

    @property
    def start(self) -> float:
        return self.time

    def components(self) -> Components:
        """The superposition the Rust core takes: one impulse."""
        return ("impulse", [self.time], [self.area])

    def to_dict(self) -> dict[str, Any]:
        return {"type": "impulse", "time": self.time, "area": self.area}


@dataclass(frozen=True)
class PiecewiseConstant:
    """Zero-order-hold input: u = values[k] on [times[k], times[k+1]), u = initial before times[0]."""

    times: tuple[float, ...] = field(default=())
    values: tuple[float, ...] = field(default=())
    initial: float = 0.0

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=float).ravel()
        values = np.asarray(self.values, dtype=float).ravel()
        if times.size == 0:
            raise InputError("PiecewiseConstant needs at least one switching time")
        if times.shape != values.shape:
            raise InputError(
                f"PiecewiseConstant: {times.size} switching times but {values.size} values; give one value per time"
            )
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(values))):
            raise InputError("PiecewiseConstant times and values must be finite (no NaN or inf)")
        if np.any(np.diff(times) <= 0):
            raise InputError("PiecewiseConstant switching times must be strictly increasing")
        initial = _finite("PiecewiseConstant initial", self.initial)
        object.__setattr__(self, "times", tuple(float(x) for x in times))
        object.__setattr__(self, "values", tuple(float(x) for x in values))
        object.__setattr__(self, "initial", initial)
        if not any(d != 0.0 for _, d in self.steps()):
            raise InputError("PiecewiseConstant input never changes level: the output carries no information")

    @property
    def start(self) -> float:
        """Time of the first level change (the system is at rest before it; a first value equal to
        ``initial`` is not a change), as the core's input start."""
        return self.steps()[0][0]

    def steps(self) -> tuple[tuple[float, float], ...]:
        """Switching times with the level changes Delta_k (method.md section 2)."""
        levels = (self.initial,) + self.values
        return tuple(
            (t, levels[k + 1] - levels[k]) for k, t in enumerate(self.times) if levels[k + 1] != levels[k]
        )

    def components(self) -> Components:
        """The superposition the Rust core takes: one step per level change."""
        return _step_components(self.steps())

    def __call__(self, t: Any) -> np.ndarray:
        """Evaluate u(t)."""
        t = np.asarray(t, dtype=float)
        idx = np.searchsorted(np.asarray(self.times), t, side="right")
        levels = np.concatenate([[self.initial], self.values])
        return levels[idx]

    def to_dict(self) -> dict[str, Any]:
        return {"type": "piecewise_constant", "times": list(self.times), "values": list(self.values), "initial": self.initial}


@dataclass(frozen=True, eq=False)
class Sampled:
    """A logged input with its own timestamps, held between them (zero-order hold):
    u(t) = u[k] on [t_u[k], t_u[k+1]), and u[-1] after the last sample.

    ``initial``: the level the input held before t_u[0], at which the system was at rest (as
    PiecewiseConstant's ``initial``): a log that starts after the input already moved says so
    here, and the move to u[0] at t_u[0] is a step of the input. None (the default): the system
    is taken to rest at the first level u[0], which the output baseline absorbs. The timestamps
    may differ from the output's, but they must cover its span (checked by :func:`ctkrs.identify`)."""

    t_u: np.ndarray
    u: np.ndarray
    hold: Literal["zoh"] = "zoh"
    initial: float | None = None

    def __post_init__(self) -> None:
        t_u = np.array(self.t_u, dtype=float).ravel() if np.size(self.t_u) else np.zeros(0)
        u = np.array(self.u, dtype=float).ravel() if np.size(self.u) else np.zeros(0)
        if self.hold != "zoh":
            raise InputError(f"Sampled hold must be 'zoh' (zero-order hold), got {self.hold!r}")
        if t_u.shape != u.shape:
            raise InputError(f"Sampled: {t_u.size} input timestamps but {u.size} input values; give one value per timestamp")
        if t_u.size < 2:
            raise InputError("Sampled needs at least 2 input samples")
        for name, x in (("t_u", t_u), ("u", u)):
            bad = ~np.isfinite(x)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise InputError(f"Sampled {name}[{i}] = {x[i]} is not finite; remove or interpolate the NaN/inf input samples")
        d = np.diff(t_u)
        if np.any(d <= 0):
            i = int(np.flatnonzero(d <= 0)[0])
            what = "repeated" if d[i] == 0 else "decreasing"
            raise InputError(
                f"Sampled input timestamps must be strictly increasing: t_u[{i + 1}] = {t_u[i + 1]} is {what} "
                f"(after t_u[{i}] = {t_u[i]}); sort the log and drop duplicate timestamps"
            )
        for name, x in (("t_u", t_u), ("u", u)):
            x.setflags(write=False)
            object.__setattr__(self, name, x)
        if self.initial is not None:
            object.__setattr__(self, "initial", _finite("Sampled initial", self.initial))
        if not self.steps():
            raise InputError("Sampled input never changes level: the output carries no information")

    @property
    def start(self) -> float:
        """Time of the first level change (the system is at rest before it)."""
        return self.steps()[0][0]

    def steps(self) -> tuple[tuple[float, float], ...]:
        """Level changes ``(time, delta)``: from ``initial`` to u[0] at t_u[0], then between samples."""
        rest = self.u[0] if self.initial is None else self.initial
        du = np.diff(self.u, prepend=rest)
        keep = du != 0.0
        return tuple(zip(self.t_u[keep].tolist(), du[keep].tolist()))

    def components(self) -> Components:
        """The superposition the Rust core takes: one step per level change."""
        return _step_components(self.steps())

    def __call__(self, t: Any) -> np.ndarray:
        """Evaluate u(t) (``initial`` before the first timestamp, u[0] when it is None)."""
        idx = np.searchsorted(self.t_u, np.asarray(t, dtype=float), side="right") - 1
        before = self.u[0] if self.initial is None else self.initial
        return np.where(idx < 0, before, self.u[np.maximum(idx, 0)])

    def check_covers(self, t: np.ndarray) -> None:
        """InputError unless the log covers the output times ``t`` (first input sample at or before
        the first output sample; last no more than one input interval before the last output)."""
        if t.size == 0:
            return
        step = float(np.max(np.diff(self.t_u)))
        if self.t_u[0] > t.min() or self.t_u[-1] < t.max() - step:
            raise InputError(
                f"the input log covers [{self.t_u[0]:g}, {self.t_u[-1]:g}] but the output is sampled on "
                f"[{t.min():g}, {t.max():g}]: the input must be known over the whole output record "
                "(trim the output to the logged span, or pass the complete input log)"
            )

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Sampled)
            and np.array_equal(self.t_u, other.t_u)
            and np.array_equal(self.u, other.u)
            and self.hold == other.hold
            and self.initial == other.initial
        )

    def __hash__(self) -> int:
        return hash((self.t_u.tobytes(), self.u.tobytes(), self.hold, self.initial))

    def to_dict(self) -> dict[str, Any]:
        return {"type": "sampled", "t_u": self.t_u.tolist(), "u": self.u.tolist(), "hold": self.hold,
                **({"initial": self.initial} if self.initial is not None else {})}


Input = Union[Step, Impulse, PiecewiseConstant, Sampled]


def input_from_dict(d: dict[str, Any]) -> Input:
    """Inverse of ``Input.to_dict``."""
    kind = d.get("type")
    if kind == "step":
        return Step(d["time"], d["amplitude"])
    if kind == "impulse":
        return Impulse(d["time"], d["area"])
    if kind == "piecewise_constant":
        return PiecewiseConstant(d["times"], d["values"], d.get("initial", 0.0))
    if kind == "sampled":
        return Sampled(d["t_u"], d["u"], d.get("hold", "zoh"), d.get("initial"))
    raise InputError(f"unknown input type {kind!r}; expected 'step', 'impulse', 'piecewise_constant' or 'sampled'")
