"""Type stubs of the Rust extension ``ctkrs._core`` (rust/python/api.rs).

The extension is the numerical core behind :mod:`ctkrs`; its functions take
validated arguments from the Python layer (``ctkrs._validate``): float64
numpy arrays (not lists), inputs as ``(kind, times, weights)`` tuples with
kind ``"step"`` (superposed steps, eq. 16, of heights ``weights`` at
``times``) or ``"impulse"``, and a fitted model as the tuple
``(t, c, input, order, lam, beta)``. Errors are raised as the
:mod:`ctkrs.errors` classes. tests/test_stubs.py keeps this file in step with
the built module (names, parameters, defaults, constants).
"""

from typing import Any, Final, NoReturn, Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "cross_kernel",
    "neg_log_likelihood",
    "profiled_cost",
    "fit",
    "predict",
    "impulse_response",
    "frequency_response",
    "dc_gain",
    "least_l1",
    "_raise_error",
    "L1_MAX_SAMPLES",
    "DENSE_MAX_SAMPLES",
    "AUTO_DENSE_BELOW",
    "MAX_ORDER",
    "__version__",
]

_F64 = NDArray[np.float64]
#: ``(kind, times, weights)``: kind "step" (steps of height weights[k] at times[k]) or "impulse".
_InputSpec = tuple[str, Sequence[float], Sequence[float]]
#: ``(t, c, input, order, lam, beta)``: sample times, coefficients c of eq. 5, input, kernel order q, lambda, beta.
_ModelSpec = tuple[_F64, _F64, _InputSpec, int, float, float]

__version__: Final[str]
"""Version of the compiled core (the crate version)."""

L1_MAX_SAMPLES: Final[int]
"""Most samples :func:`least_l1` accepts (it is dense: an LP in 2n variables, section 3.4)."""

DENSE_MAX_SAMPLES: Final[int]
"""Most samples the dense (faer Cholesky) likelihood path accepts."""

AUTO_DENSE_BELOW: Final[int]
"""``method="auto"`` takes the dense path below this many samples, the structured one from it on."""

MAX_ORDER: Final[int]
"""Largest stable-spline kernel order q accepted (eq. 10)."""

def cross_kernel(
    t1: _F64, input1: _InputSpec, t2: _F64, input2: _InputSpec, order: int, lam: float, beta: float
) -> NDArray[np.float64]:
    """Cross kernel matrix lam * Cov(y1(t1_i), y2(t2_j)) of the outputs to two inputs (the o of
    eq. 6 with the stable-spline kernel of eq. 9); ``t2 = t1, input2 = input1`` gives O of eq. 5."""

def neg_log_likelihood(
    t: _F64, y: _F64, input: _InputSpec, order: int, lam: float, beta: float, tau: float, method: str
) -> float:
    """Negative log marginal likelihood y' (O + tau I)^-1 y + log det(O + tau I) (eq. 7), not profiled.
    ``method``: "dense", "structured" or "auto"."""

def profiled_cost(
    t: _F64, y: _F64, input: _InputSpec, order: int, beta: float, r: float, method: str
) -> tuple[float, tuple[float, float]]:
    """The cost of eq. 7 with lambda profiled out, at (beta, r), r = rho / mean(diag O1), and its
    gradient in (ln beta, ln r)."""

def fit(
    t: _F64,
    y: _F64,
    input: _InputSpec,
    orders: Sequence[int],
    method: str,
    beta_bounds: tuple[float, float] | None = None,
    r_bounds: tuple[float, float] | None = None,
    grid: tuple[int, int] | None = None,
    starts: int | None = None,
    max_iter: int | None = None,
) -> dict[str, Any]:
    """Hyperparameter search (eq. 7 minimised over beta and tau/lambda for each kernel order q of
    eqs. 9-10) and the coefficients c* = (O + tau I)^-1 y solving eq. 5.

    Returns a dict with ``order``, ``lam``, ``beta``, ``tau``, ``rho``,
    ``neg_log_likelihood``, ``beta_bounds``, ``r_bounds``, ``method``,
    ``per_order`` (one dict per q: ``order``, ``beta``, ``r``,
    ``neg_log_likelihood``, ``converged``, ``iterations``, ``evaluations``,
    ``grad_norm``, ``at_bound``) and the arrays ``c``, ``t``, ``y`` (sorted
    samples after the input starts)."""

def predict(model: _ModelSpec, at: _F64, input: _InputSpec) -> NDArray[np.float64]:
    """Posterior-mean output at times ``at`` for ``input``: the convolution of the estimate of
    eq. 4 with that input, O(at, t) c."""

def impulse_response(model: _ModelSpec, at: _F64) -> NDArray[np.float64]:
    """The estimated impulse response g_hat(t) of eq. 4a at times ``at``."""

def frequency_response(model: _ModelSpec, omega: _F64) -> NDArray[np.complex128]:
    """The exact transfer function G_hat(j omega) of eq. 19 (Proposition 3), omega in rad per
    time unit, without rational approximation."""

def dc_gain(model: _ModelSpec) -> float:
    """G_hat(0) of eq. 19: the steady-state output change per unit input change."""

def least_l1(
    t: _F64, y: _F64, input: _InputSpec, order: int, lam: float, beta: float, tau: float
) -> tuple[NDArray[np.float64], int, float, str]:
    """Least-L1 coefficients (section 3.4, eqs. 22-24): min ||c||_1 subject to
    O (O + tau I) c = O y, by a complete orthogonal decomposition and an LP (clarabel).
    Returns ``(c, rank, constraint_residual, solver_status)``; at most :data:`L1_MAX_SAMPLES` samples."""

def _raise_error(variant: str) -> NoReturn:
    """Raise the Python exception mapped to a core error variant (for the error-mapping test)."""
