"""Frequency responses of python-control systems, the grids they are judged on, and their relative H-infinity error.

:func:`frequency_response` evaluates a state-space model or transfer function
(accurately where python-control's own evaluation is not);
:func:`bandwidth_grid` is the grid a stable model's accuracy is measured on;
:func:`relative_hinf_error` is :func:`ctkrs.metrics.relative_hinf` of a system
against sampled exact values, with its arguments checked.
"""

from __future__ import annotations

import control
import numpy as np
import scipy.linalg as sla

from ._validate import positive
from .errors import InputError
from .metrics import relative_hinf
from .pade import _count

__all__ = ["frequency_response", "relative_hinf_error", "bandwidth_grid"]


def frequency_response(sys, omega) -> np.ndarray:
    """G(j omega) of a SISO control.StateSpace or control.TransferFunction, as a complex array.

    State space: complex Schur form, then one triangular solve per frequency
    (agrees with a dense solve per frequency to 1e-14 relative on the TCLab Pade
    models, 1e-9 on the paper scenario's, cond(A) ~ 4e13; 100-200 state fits
    made a dense O(n^3) solve per frequency too slow).
    (control's own evaluation goes through SLICOT TB05AD, measured here to be
    off by tens of percent on companion-form models.)
    """
    w = np.asarray(omega, dtype=float).ravel()
    s = 1j * w
    if isinstance(sys, control.StateSpace):
        n = sys.A.shape[0]
        if n == 0:
            return np.full(w.shape, sys.D[0, 0], dtype=complex)
        # complex Schur form once, then back substitution for all s together: O(n^2) per frequency
        T, Z = sla.schur(sys.A, output="complex")
        b, c = Z.conj().T @ sys.B[:, 0], sys.C[0] @ Z
        x = np.empty((n, s.size), dtype=complex)
        for i in range(n - 1, -1, -1):
            x[i] = (b[i] + T[i, i + 1 :] @ x[i + 1 :]) / (s - T[i, i])
        return c @ x + sys.D[0, 0]
    if isinstance(sys, control.TransferFunction):
        return np.polyval(sys.num[0][0], s) / np.polyval(sys.den[0][0], s)
    raise InputError(f"expected a control.StateSpace or control.TransferFunction, got {type(sys).__name__}")


def relative_hinf_error(sys, omega, G_exact) -> float:
    """max |G_sys(j w) - G_exact(j w)| / max |G_exact(j w)| over the grid omega (rad/s)."""
    w = np.asarray(omega, dtype=float).ravel()
    g = np.asarray(G_exact, dtype=complex).ravel()
    if w.size == 0 or w.shape != g.shape:
        raise InputError(f"omega and G_exact must be non-empty and of equal length, got {w.size} and {g.size}")
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(g))):
        raise InputError("omega and G_exact must be finite")
    if not np.any(g):
        raise InputError("G_exact is zero on the whole grid: a relative error is undefined")
    return relative_hinf(frequency_response(sys, w), g)


def _pole_grid(poles: np.ndarray, points_per_decade: int) -> np.ndarray:
    """Log grid from 1/100 of the slowest pole's modulus to 100 x the fastest, with every |pole|
    and Im(pole) on it (resonance peaks sit near them)."""
    mod = np.abs(poles[np.abs(poles) > 0])
    if mod.size == 0:
        raise InputError("the model has no nonzero poles: its bandwidth is undefined")
    lo, hi = np.log10(mod.min()) - 2.0, np.log10(mod.max()) + 2.0
    w = np.logspace(lo, hi, int(np.ceil((hi - lo) * points_per_decade)) + 1)
    return np.union1d(np.union1d(w, mod), np.abs(poles.imag[poles.imag > 0]))


def bandwidth_grid(sys, *, points_per_decade: int = 100, drop: float = 1e3) -> np.ndarray:
    """Log grid (rad/s) covering a stable model's bandwidth, with every pole's frequency on it.

    From 1/100 of the slowest pole's modulus up to where |G| has fallen below
    max |G| / ``drop`` for good, but no further than 100 x the fastest pole.
    """
    points_per_decade = _count("points_per_decade", points_per_decade, 1)
    drop = positive("drop", drop)
    poles = np.linalg.eigvals(sys.A) if isinstance(sys, control.StateSpace) else np.asarray(control.poles(sys))
    w = _pole_grid(poles, points_per_decade)
    mag = np.abs(frequency_response(sys, w))
    above = np.flatnonzero(mag >= mag.max() / drop)
    return w[: above[-1] + 1] if above.size else w
