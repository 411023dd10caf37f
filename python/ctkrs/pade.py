"""Robust Pade approximation of a delay sum (Theorem 2 of the paper).

The transfer function of eq. 19 is rational except for the delay sum
(eq. 19e / eq. 20)

    T(s) = sum_i w_i exp(-(s + decay) a_i),      a_i > 0,

where ``decay`` = B = beta (2q - 1) in eq. 19e. Theorem 2 replaces T by its
[z/z] Pade approximant around s = 0 and, as the paper does, z starts at
``order`` and decreases until the denominator is Hurwitz.

Floating point needs two choices the theorem leaves open:

* The variable. The Pade approximant is computed in the Moebius variable
  zeta = s / (s + 2 rho), rho = max(decay, 1 / max a_i). Because the map
  fixes 0 and preserves the type (z, z), the [z/z] approximant in zeta *is*
  the [z/z] approximant in s of Theorem 2 (uniqueness of Pade approximants);
  only the numerics differ. The unit disk |zeta| < 1 is the half-plane
  Re s > -rho, which contains the whole imaginary axis and on which
  |T| <= e * sum_i |w_i|: the Taylor coefficients in zeta are bounded
  (Laguerre functions, see :func:`delay_sum_taylor`), whereas in any scaled s
  they decay like 1/j! and the robust algorithm below truncates the degree
  long before the approximant is accurate on the band a transfer function
  needs. Measured H-infinity errors of eq. 19 with the approximant: on the
  paper's scenario 3.9e-5 in zeta, 9.4e-5 with s scaled by 1/B and 7.7e-2
  with s scaled by max a_i (degree cut to 3); on seven random systems zeta
  was better on six, by up to 40x.
* The algorithm: the SVD-based robust Pade of Gonnet, Guettel and Trefethen,
  "Robust Pade approximation via SVD", SIAM Review 55 (2013), instead of the
  Toeplitz solve (21b). It lowers the degrees to the numerical rank of the
  coefficients (tolerance relative to the disk |zeta| <= 1) and so removes the
  spurious pole-zero pairs (Froissart doublets) of the plain formula.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ._validate import positive
from .errors import InputError, NumericalError

__all__ = ["PadeApproximant", "moebius_rho", "delay_sum_taylor", "robust_pade", "pade_delay_sum"]

_P = np.polynomial.polynomial


@dataclass(frozen=True)
class PadeApproximant:
    """T(s) ~ P(zeta) / Q(zeta), zeta = s / (s + 2 rho).

    ``p`` and ``q`` hold ascending coefficients in zeta, q[0] = 1 and
    deg P <= deg Q. ``order`` is the z of the [z/z] type that was accepted;
    the robust algorithm may have lowered the actual degree ``degree`` below it.
    """

    p: np.ndarray
    q: np.ndarray
    rho: float
    order: int

    @property
    def degree(self) -> int:
        """Number of poles (the McMillan degree of the approximant)."""
        return self.q.size - 1

    @property
    def poles(self) -> np.ndarray:
        """Poles in s (all with negative real part)."""
        lam = _roots(self.q)
        return 2.0 * self.rho * lam / (1.0 - lam)

    def in_x(self, c, degree: int | None = None) -> np.ndarray:
        """Ascending coefficients in x = s / (2 rho) of c(zeta) (1 + x)^degree (degree defaults to deg Q).

        Since zeta = x / (1 + x), c(zeta) (1 + x)^degree = sum_j c_j x^j (1 + x)^(degree - j);
        with degree = deg Q this turns P/Q and any c/Q into polynomials in a
        well-scaled s. Needs deg c <= degree.
        """
        c = np.asarray(c, dtype=float)
        degree = self.degree if degree is None else degree
        if c.size - 1 > degree:
            raise InputError(f"polynomial of degree {c.size - 1} exceeds the requested degree {degree}")
        out = np.zeros(degree + 1)
        for j, cj in enumerate(c):
            term = _P.polymul(_P.polypow([0.0, 1.0], j), _P.polypow([1.0, 1.0], degree - j))
            out[: term.size] += cj * term
        return out

    @property
    def num(self) -> np.ndarray:
        """Numerator coefficients in s, highest power first (numpy/control order)."""
        c = self.in_x(self.p)
        return (c / (2.0 * self.rho) ** np.arange(c.size))[::-1]

    @property
    def den(self) -> np.ndarray:
        """Denominator coefficients in s, highest power first; the constant term is 1."""
        c = self.in_x(self.q)
        return (c / (2.0 * self.rho) ** np.arange(c.size))[::-1]

    def zeta(self, s) -> np.ndarray:
        """The approximant's variable zeta = s / (s + 2 rho)."""
        s = np.asarray(s, dtype=complex)
        return s / (s + 2.0 * self.rho)

    def __call__(self, s) -> np.ndarray:
        """Evaluate the approximant at s."""
        z = self.zeta(s)
        return _P.polyval(z, self.p) / _P.polyval(z, self.q)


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


def _nonnegative(name: str, v) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a real number >= 0, got {v!r}") from None
    if not (math.isfinite(x) and x >= 0):
        raise InputError(f"{name} must be a finite number >= 0, got {x}")
    return x


def _delay_sum(weights, lags, decay) -> tuple[np.ndarray, np.ndarray, float]:
    w = _vector("weights", weights)
    a = _vector("lags", lags)
    if w.shape != a.shape:
        raise InputError(f"{w.size} weights but {a.size} lags; give one weight per lag")
    if np.any(a <= 0):
        raise InputError("lags must be positive: samples at or before the input time carry no delay")
    return w, a, _nonnegative("decay", decay)


def moebius_rho(lags, decay: float = 0.0) -> float:
    """rho = max(decay, 1 / max a_i): on Re s > -rho every |w_i exp(-(s + decay) a_i)| < e |w_i|."""
    a = _vector("lags", lags)
    if np.any(a <= 0):
        raise InputError("lags must be positive: samples at or before the input time carry no delay")
    return max(_nonnegative("decay", decay), 1.0 / float(a.max()))


def delay_sum_taylor(weights, lags, n: int, *, decay: float = 0.0, rho: float | None = None) -> np.ndarray:
    """Taylor coefficients t_0..t_n in zeta = s / (s + 2 rho) of T(s) = sum_i w_i exp(-(s + decay) a_i).

    From the Laguerre generating function exp(-x zeta / (1 - zeta)) =
    (1 - zeta) sum_j L_j(x) zeta^j with x_i = 2 rho a_i:
        t_j = sum_i w_i exp((rho - decay) a_i) [l_j(x_i) - l_{j-1}(x_i)],  l_j(x) = exp(-x/2) L_j(x),
    |l_j| <= 1, by the three-term recurrence (forward-stable for the dominant L_j).
    rho defaults to :func:`moebius_rho`, for which (rho - decay) a_i <= 1.
    """
    w, a, decay = _delay_sum(weights, lags, decay)
    n = _count("n", n, 0)
    rho = moebius_rho(a, decay) if rho is None else positive("rho", rho)
    v = w * np.exp((rho - decay) * a)
    x = 2.0 * rho * a
    prev, cur = np.zeros_like(x), np.exp(-0.5 * x)
    out = np.empty(n + 1)
    out[0] = v @ cur
    for j in range(n):
        prev, cur = cur, ((2 * j + 1 - x) * cur - j * prev) / (j + 1)
        out[j + 1] = v @ (cur - prev)
    return out


def robust_pade(coeffs, m: int, n: int, tol: float = 1e-14) -> tuple[np.ndarray, np.ndarray]:
    """Robust [m/n] Pade approximant from Taylor coefficients (Gonnet, Guettel & Trefethen 2013).

    Returns ascending numerator and denominator coefficients (a, b), b[0] = 1,
    with the degrees reduced to what the coefficients determine to relative
    tolerance ``tol`` on the unit disk. A port of the paper's ``padeapprox``.
    """
    m = _count("m", m, 0)
    n = _count("n", n, 0)
    try:
        tol = float(tol)
    except (TypeError, ValueError):
        raise InputError(f"tol must be a number in (0, 1), got {tol!r}") from None
    if not 0.0 < tol < 1.0:
        raise InputError(f"tol is a relative tolerance and must lie in (0, 1), got {tol}")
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
        rank = int(np.sum(sla.svdvals(C) > ts))
        if rank == n:
            break
        # Rank deficiency: the [m/n] block is degenerate, step down the diagonal.
        m, n = max(m - (n - rank), 0), rank
    if n > 0:
        b = sla.svd(C)[2][-1]
        # Reweighting and the final QR keep exact zeros of b (GGT, section 5).
        D = np.abs(b) + np.sqrt(np.finfo(float).eps)
        b = D * sla.qr((C * D).T)[0][:, n]
        b /= np.linalg.norm(b)
        a = Z[: m + 1, : n + 1] @ b
        lead = int(np.flatnonzero(np.abs(b) > tol)[0])
        b, a = b[lead:], a[lead:]
        b = b[: int(np.flatnonzero(np.abs(b) > tol)[-1]) + 1]
    keep = np.flatnonzero(np.abs(a) > ts)
    a = a[: int(keep[-1]) + 1] if keep.size else np.zeros(1)
    return a / b[0], b / b[0]


def pade_delay_sum(weights, lags, order: int = 25, *, decay: float = 0.0, tol: float = 1e-14) -> PadeApproximant:
    """Hurwitz [z/z] Pade approximant of T(s) = sum_i w_i exp(-(s + decay) a_i) (Theorem 2).

    z runs from ``order`` down to 1 (the paper's rule); the first robust
    approximant whose poles all have Re < 0, none at infinity, with
    deg P <= deg Q, is returned. Raises InputError for bad arguments and
    NumericalError when no z >= 1 qualifies.
    """
    w, a, decay = _delay_sum(weights, lags, decay)
    order = _count("order", order, 1)
    rho = moebius_rho(a, decay)
    coeffs = delay_sum_taylor(w, a, 2 * order, decay=decay, rho=rho)
    for z in range(order, 0, -1):
        p, q = robust_pade(coeffs[: 2 * z + 1], z, z, tol)
        lam = _roots(q)
        # lam = 1 is a pole at s = infinity; otherwise s = 2 rho lam / (1 - lam).
        if p.size <= q.size and np.all(np.abs(1.0 - lam) > 0) and np.all((lam / (1.0 - lam)).real < 0):
            return PadeApproximant(p=p, q=q, rho=rho, order=z)
    raise NumericalError(f"no Pade approximant of order z = {order}..1 of the delay sum has a Hurwitz denominator")
