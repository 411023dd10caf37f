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

__all__ = ["Step", "Impulse", "PiecewiseConstant", "Input", "Components", "input_from_dict"]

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
        return self.times[0]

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


Input = Union[Step, Impulse, PiecewiseConstant]


def input_from_dict(d: dict[str, Any]) -> Input:
    """Inverse of ``Input.to_dict``."""
    kind = d.get("type")
    if kind == "step":
        return Step(d["time"], d["amplitude"])
    if kind == "impulse":
        return Impulse(d["time"], d["area"])
    if kind == "piecewise_constant":
        return PiecewiseConstant(d["times"], d["values"], d.get("initial", 0.0))
    raise InputError(f"unknown input type {kind!r}; expected 'step', 'impulse' or 'piecewise_constant'")
