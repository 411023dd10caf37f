"""Robust Pade approximation of a delay sum (Theorem 2 of the paper).

The transfer function of eq. 19 is rational except for the delay sum
T(s) = sum_i w_i exp(-s a_i) (eq. 19e / eq. 20). Theorem 2 replaces it by its
[z/z] Pade approximant around s = 0 and, as the paper does, z starts at
``order`` and decreases until the denominator is Hurwitz.

Two numerical choices make this work in floating point:

* The variable is scaled, x = s * scale. The robust algorithm below returns an
  approximant accurate to ``tol`` on the unit disk |x| <= 1, so ``scale`` fixes
  the disk |s| <= 1/scale on which T is matched. The disk must not be larger
  than the one on which the sum has no exponential growth: there
  |T(s)| <= e * sum_i |w_i| bounds every Taylor coefficient, none overflows and
  the coefficients carry no cancellation beyond that of the w_i themselves.
  For generic weights that disk has radius 1/max(a_i) (the default scale).
* The Pade coefficients come from the SVD-based robust algorithm of Gonnet,
  Guettel and Trefethen, "Robust Pade approximation via SVD", SIAM Review 55
  (2013), instead of solving the Toeplitz system (21b): it lowers the degrees
  to the numerical rank and so removes the spurious pole-zero pairs
  (Froissart doublets) that make the plain formula unstable.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .errors import InputError, NumericalError

__all__ = ["PadeApproximant", "delay_sum_taylor", "robust_pade", "pade_delay_sum"]

_P = np.polynomial.polynomial


@dataclass(frozen=True)
class PadeApproximant:
    """T(s) ~ P(s) / Q(s) in the scaled variable x = s * scale.

    ``p`` and ``q`` hold ascending coefficients of P and Q in x, with
    q[0] = 1 (the normalisation of eq. 21a) and deg P <= deg Q. ``order`` is
    the z of the [z/z] type that was accepted; the robust algorithm may have
    lowered the actual degrees below it.
    """

    p: np.ndarray
    q: np.ndarray
    scale: float
    order: int

    @property
    def num(self) -> np.ndarray:
        """Numerator coefficients in s, highest power first (numpy/control order)."""
        return (self.p * self.scale ** np.arange(self.p.size))[::-1]

    @property
    def den(self) -> np.ndarray:
        """Denominator coefficients in s, highest power first; the constant term is 1."""
        return (self.q * self.scale ** np.arange(self.q.size))[::-1]

    @property
    def poles(self) -> np.ndarray:
        """Poles in s (all with negative real part)."""
        return _roots(self.q) / self.scale

    def __call__(self, s) -> np.ndarray:
        """Evaluate P(s) / Q(s)."""
        x = np.asarray(s, dtype=complex) * self.scale
        return _P.polyval(x, self.p) / _P.polyval(x, self.q)


def _roots(c: np.ndarray) -> np.ndarray:
    return _P.polyroots(c) if c.size > 1 else np.zeros(0, dtype=complex)


def _vector(name: str, v) -> np.ndarray:
    arr = np.asarray(v, dtype=float)
    if arr.ndim != 1 or arr.size == 0:
        raise InputError(f"{name} must be a non-empty 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite (no NaN or inf)")
    return arr


def _count(name: str, v, minimum: int) -> int:
    if isinstance(v, bool):
        raise InputError(f"{name} must be an integer >= {minimum}, got {v!r}")
    try:
        k = operator.index(v)
    except TypeError:
        raise InputError(f"{name} must be an integer >= {minimum}, got {v!r}") from None
    if k < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}, got {k}")
    return k


def _positive(name: str, v) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a positive real number, got {v!r}") from None
    if not (np.isfinite(x) and x > 0):
        raise InputError(f"{name} must be a positive finite number, got {x}")
    return x


def delay_sum_taylor(weights, lags, n: int, scale: float) -> np.ndarray:
    """Taylor coefficients t_0..t_n of T(x / scale) = sum_i w_i exp(-x a_i / scale) at x = 0.

    t_j = sum_i w_i (-a_i / scale)^j / j! (Theorem 2), each term built by the
    recurrence term_j = term_{j-1} * (-a_i / scale) / j, which never forms a
    power or a factorial on its own (no overflow), and summed pairwise.
    """
    w = _vector("weights", weights)
    a = _vector("lags", lags)
    if w.shape != a.shape:
        raise InputError(f"{w.size} weights but {a.size} lags; give one weight per lag")
    n = _count("n", n, 0)
    ratio = -a / _positive("scale", scale)
    term = w.copy()
    out = np.empty(n + 1)
    out[0] = term.sum()
    for j in range(1, n + 1):
        term *= ratio / j
        out[j] = term.sum()
    return out


def robust_pade(coeffs, m: int, n: int, tol: float = 1e-14) -> tuple[np.ndarray, np.ndarray]:
    """Robust [m/n] Pade approximant from Taylor coefficients (Gonnet, Guettel & Trefethen 2013).

    Returns ascending numerator and denominator coefficients (a, b), b[0] = 1,
    with the degrees reduced to what the coefficients determine to relative
    tolerance ``tol``. A line-by-line port of the paper's ``padeapprox``.
    """
    m = _count("m", m, 0)
    n = _count("n", n, 0)
    tol = _positive("tol", tol)
    if tol >= 1:
        raise InputError(f"tol is a relative tolerance and must be below 1, got {tol}")
    given = _vector("coeffs", coeffs)
    c = np.zeros(m + n + 1)
    k = min(given.size, c.size)
    c[:k] = given[:k]
    ts = tol * np.linalg.norm(c)
    if np.linalg.norm(c[: m + 1], np.inf) <= tol * np.linalg.norm(c, np.inf):
        return np.zeros(1), np.ones(1)
    while True:
        if n == 0:
            a, b = c[: m + 1].copy(), np.ones(1)
            break
        row = np.zeros(n + 1)
        row[0] = c[0]
        Z = sla.toeplitz(c[: m + n + 1], row)
        C = Z[m + 1 : m + n + 1, :]
        rho = int(np.sum(sla.svdvals(C) > ts))
        if rho == n:
            break
        # Rank deficiency: the [m/n] block is degenerate, step down the diagonal.
        m, n = max(m - (n - rho), 0), rho
    if n > 0:
        b = sla.svd(C)[2][-1]
        # Reweighting and the final QR keep exact zeros of b (GGT, section 5).
        D = np.abs(b) + np.sqrt(np.finfo(float).eps)
        Qf = sla.qr((C * D).T)[0]
        b = D * Qf[:, n]
        b /= np.linalg.norm(b)
        a = Z[: m + 1, : n + 1] @ b
        lead = int(np.flatnonzero(np.abs(b) > tol)[0])
        b, a = b[lead:], a[lead:]
        b = b[: int(np.flatnonzero(np.abs(b) > tol)[-1]) + 1]
    keep = np.flatnonzero(np.abs(a) > ts)
    a = a[: int(keep[-1]) + 1] if keep.size else np.zeros(1)
    return a / b[0], b / b[0]


def pade_delay_sum(weights, lags, order: int = 25, *, scale: float | None = None, tol: float = 1e-14) -> PadeApproximant:
    """Hurwitz [z/z] Pade approximant of T(s) = sum_i w_i exp(-s a_i) (Theorem 2).

    z runs from ``order`` down to 1 (the paper's rule) and the first robust
    approximant with a Hurwitz denominator and deg P <= deg Q is returned.
    ``scale`` (seconds) defaults to max(a_i); pass a smaller one when the
    weights decay so that T is bounded on a larger disk (see the module notes).

    Raises InputError for bad arguments and NumericalError when no z >= 1 gives
    a Hurwitz denominator.
    """
    w = _vector("weights", weights)
    a = _vector("lags", lags)
    if w.shape != a.shape:
        raise InputError(f"{w.size} weights but {a.size} lags; give one weight per lag")
    if np.any(a <= 0):
        raise InputError("lags must be positive: samples at or before the input time carry no delay")
    order = _count("order", order, 1)
    scale = float(a.max()) if scale is None else _positive("scale", scale)
    coeffs = delay_sum_taylor(w, a, 2 * order, scale)
    for z in range(order, 0, -1):
        p, q = robust_pade(coeffs[: 2 * z + 1], z, z, tol)
        if p.size <= q.size and np.all(_roots(q).real < 0):
            return PadeApproximant(p=p, q=q, scale=scale, order=z)
    raise NumericalError(
        f"no Pade approximant of order z = {order}..1 of the delay sum has a Hurwitz denominator"
    )
