"""The output of a python-control LTI system for a ctkrs input at any sample times, exactly.

``control.forced_response`` takes only evenly spaced times, and interpolating an
input onto a grid is not exact; :func:`simulate` is what :func:`ctkrs.compare` and
the record FIT of the rational models (:func:`ctkrs.analysis.record_fit`) use.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _validate as v
from .errors import InputError
from .inputs import Input

__all__ = ["simulate"]

# Events whose zero-order holds are computed together.
_CHUNK = 4096
# Above this condition number of the eigenvector matrix the modal recursion (below) is not used:
# its rounding grows like cond(V) eps, here at most ~1e-10 of the state.
_MODAL_COND = 1e6


def simulate(sys: Any, t: Any, input: Input) -> np.ndarray:
    """Output of a continuous-time SISO python-control system (``StateSpace`` or ``TransferFunction``)
    at the times ``t`` (any order and spacing) for a ctkrs ``input``, from rest before it.

    Exact for the input's components: between consecutive event times (samples and switches) the
    input is constant, so the state moves by the zero-order hold of the state space,
    expm([[A, B], [0, 0]] h) = [[Phi, Gamma], [0, 1]]: x <- Phi x + Gamma u (one matrix exponential
    per distinct gap, a chunk of events at a time). An impulse of area w adds B w to the state. A
    sample at a switching instant sees the level before the switch (as ``KernelModel.predict``,
    whose step response is 0 at lag 0), a sample at an impulse instant its right limit. The input's level before its first change
    is 0 here: the record's baseline carries it (:func:`compare`)."""
    import control
    from scipy.linalg import expm

    if not isinstance(sys, control.LTI) or isinstance(sys, control.FrequencyResponseData):
        raise InputError(f"expected a python-control StateSpace or TransferFunction, got {type(sys).__name__}")
    if sys.dt not in (0, None):
        raise InputError(f"the system is discrete-time (dt = {sys.dt}): give a continuous-time model")
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise InputError(f"the system has {sys.ninputs} inputs and {sys.noutputs} outputs; give a SISO model")
    ss = sys if isinstance(sys, control.StateSpace) else control.ss(sys)
    A, B, C, D = (np.asarray(x, dtype=float) for x in (ss.A, ss.B, ss.C, ss.D))
    t = v.array1("t", t, allow_empty=True)
    kind, times, weights = v.as_input(input).components()
    impulse = kind == "impulse"
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A, B[:, 0]
    # events in time order; at a tie a step switches after the sample, an impulse before it
    ev_t = np.concatenate([np.asarray(times, dtype=float), t])
    ev_kind = np.concatenate([np.full(len(times), 0 if impulse else 1), np.full(t.size, 1 if impulse else 0)])
    is_switch = np.concatenate([np.ones(len(times), bool), np.zeros(t.size, bool)])
    ev_idx = np.concatenate([np.arange(len(times)), np.arange(t.size)])
    order = np.lexsort((ev_kind, ev_t))
    ts = ev_t[order]
    gaps = np.diff(ts, prepend=ts[:1])
    modal = _modal(A, B, C)
    if modal is not None:
        return _simulate_modal(*modal, float(D[0, 0]), order, gaps, is_switch, ev_idx, impulse, weights, t.size)
    x, u = np.zeros(n), 0.0
    out = np.zeros(t.size)
    # The zero-order holds of a chunk of events at once (scipy's expm takes a stack of matrices),
    # so memory stays O(CHUNK n^2) however many distinct gaps the times have.
    for c0 in range(0, order.size, _CHUNK):
        chunk = order[c0:c0 + _CHUNK]
        g = gaps[c0:c0 + _CHUNK]
        uniq, which = np.unique(g, return_inverse=True)
        E = expm(M[None, :, :] * uniq[:, None, None])
        phi, gam = E[:, :n, :n], E[:, :n, n]
        for pos, k in enumerate(chunk):
            if g[pos] > 0 and (u != 0.0 or x.any()):
                j = which[pos]
                x = phi[j] @ x + gam[j] * u
            if is_switch[k]:
                if impulse:
                    x = x + B[:, 0] * weights[ev_idx[k]]
                else:
                    u += weights[ev_idx[k]]
            else:
                out[ev_idx[k]] = C[0] @ x + D[0, 0] * u
    return out


def _modal(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(lam, V^-1 B, C V) of A = V diag(lam) V^-1, or None when V is ill-conditioned (repeated or
    nearly repeated poles: a defective A) or A has no states."""
    if A.shape[0] == 0:
        return None
    lam, V = np.linalg.eig(A)
    if not np.all(np.isfinite(lam)) or np.linalg.cond(V) > _MODAL_COND:
        return None
    return lam, np.linalg.solve(V, B[:, 0].astype(complex)), C[0] @ V


def _simulate_modal(lam: np.ndarray, b: np.ndarray, c: np.ndarray, d: float, order: np.ndarray, gaps: np.ndarray,
                    is_switch: np.ndarray, ev_idx: np.ndarray, impulse: bool, weights: Any, n_out: int) -> np.ndarray:
    """simulate's event loop in modal coordinates z = V^-1 x: between events z <- e^(lam h) z +
    u b expm1(lam h) / lam (h where lam = 0), per mode; the output Re(c z) + d u."""
    z, u = np.zeros(lam.size, complex), 0.0
    out = np.zeros(n_out)
    w = np.asarray(weights, dtype=float)
    zero = lam == 0
    safe = np.where(zero, 1.0, lam)
    for c0 in range(0, order.size, _CHUNK):
        chunk = order[c0:c0 + _CHUNK]
        g = gaps[c0:c0 + _CHUNK, None]
        lh = lam[None, :] * g
        phi = np.exp(lh)
        gam = np.where(zero[None, :], g, np.expm1(lh) / safe[None, :]) * b[None, :]
        for pos, k in enumerate(chunk):
            if g[pos, 0] > 0:
                z = phi[pos] * z + gam[pos] * u
            if is_switch[k]:
                if impulse:
                    z = z + b * w[ev_idx[k]]
                else:
                    u += w[ev_idx[k]]
            else:
                out[ev_idx[k]] = (c @ z).real + d * u
    return out
