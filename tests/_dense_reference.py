"""Dense numpy reference of the stable-spline kernel and its integrals (tests only).

Self-contained on purpose: it shares no code with ``ctkrs`` so that the tests
compare two independent derivations. Conventions follow method.md sections 1-4:

    k(a, b)  = lam * sum_h gam_h exp(-beta (m_h max(a, b) + h min(a, b)))
    K1(t, a) = int_0^a k(t, x) dx                      (cross kernel)
    K2(a, b) = int_0^a int_0^b k(x, y) dy dx           (step output kernel)

An input is ``steps``, a sequence of (d_k, Delta_k), or ``impulse``, a pair
(d, A). The exact transfer function is eq. 19 of the paper, written so that the
removable poles at s = -beta h are never formed.
"""

from __future__ import annotations

import math

import numpy as np


def gammas(q: int) -> np.ndarray:
    """gam_h = (-1)^(q+h-1) / (h! (2q-h-1)!), h = 0..q-1 (eq. 10, sign corrected)."""
    return np.array([(-1.0) ** (q + h - 1) / (math.factorial(h) * math.factorial(2 * q - h - 1)) for h in range(q)])


def _mh(q: int) -> np.ndarray:
    return np.array([2 * q - h - 1 for h in range(q)], dtype=float)


def _integral_exp(c: float, x: np.ndarray) -> np.ndarray:
    """int_0^x exp(-c u) du, accurate also for c = 0 and small c x."""
    if c == 0.0:
        return np.asarray(x, dtype=float)
    return -np.expm1(-c * x) / c


def _diff_integral_exp(c1: float, c2: float, x: np.ndarray) -> np.ndarray:
    """int_0^x (exp(-c1 u) - exp(-c2 u)) du without cancellation at small x."""
    x = np.asarray(x, dtype=float)
    out = _integral_exp(c1, x) - _integral_exp(c2, x)
    # below 0.1 the direct difference would lose more than ~1e-14 relative
    small = max(c1, c2) * x < 0.1
    if np.any(small):
        xs = x[small]
        # Series -sum_{k>=2} (-x)^k (c1^(k-1) - c2^(k-1)) / k!: the leading x terms cancel exactly.
        acc = np.zeros_like(xs)
        power = -xs
        for k in range(2, 17):
            power *= -xs
            acc -= power * (c1 ** (k - 1) - c2 ** (k - 1)) / math.factorial(k)
        out[small] = acc
    return out


def _one_minus_exp_times(x: np.ndarray) -> np.ndarray:
    """1 - exp(-x) (1 + x), by series at small x where it is O(x^2)."""
    x = np.asarray(x, dtype=float)
    out = -np.expm1(-x) - x * np.exp(-x)
    small = x < 0.1
    if np.any(small):
        xs = x[small]
        acc = np.zeros_like(xs)
        power = -xs
        for k in range(2, 17):
            power *= -xs
            acc += (k - 1) * power / math.factorial(k)
        out[small] = acc
    return out


def kernel(a, b, *, q: int, lam: float, beta: float) -> np.ndarray:
    """k(a_i, b_j) as a len(a) x len(b) matrix."""
    a = np.asarray(a, dtype=float)[:, None]
    b = np.asarray(b, dtype=float)[None, :]
    hi, lo = np.maximum(a, b), np.minimum(a, b)
    out = np.zeros(np.broadcast(a, b).shape)
    for h, (g, m) in enumerate(zip(gammas(q), _mh(q))):
        out += g * np.exp(-beta * (m * hi + h * lo))
    return lam * out


def cross_kernel(t, a, *, q: int, lam: float, beta: float) -> np.ndarray:
    """K1(t_i, a_j) = int_0^{a_j} k(t_i, x) dx; zero for a_j <= 0."""
    t = np.asarray(t, dtype=float)[:, None]
    a = np.maximum(np.asarray(a, dtype=float)[None, :], 0.0)
    t, a = np.broadcast_arrays(t, a)
    B = beta * (2 * q - 1)
    out = np.zeros(t.shape)
    for h, (g, m) in enumerate(zip(gammas(q), _mh(q))):
        lo = np.minimum(t, a)
        # x < t part: exp(-beta m t) int_0^min(t,a) exp(-beta h x) dx
        part = np.exp(-beta * m * t) * _integral_exp(beta * h, lo)
        # x > t part (only when t < a): exp(-B t) int_0^(a-t) exp(-beta m u) du
        part = part + np.exp(-B * t) * _integral_exp(beta * m, np.maximum(a - t, 0.0))
        out += g * part
    return lam * out


def _k2_pair(hi: np.ndarray, lo: np.ndarray, q: int, beta: float) -> np.ndarray:
    """K2(hi, lo) / lam for hi >= lo >= 0: K2(lo, lo) + int_lo^hi K1(x, lo) dx."""
    B = beta * (2 * q - 1)
    out = np.zeros(hi.shape)
    for h, (g, m) in enumerate(zip(gammas(q), _mh(q))):
        bm = beta * m
        if h == 0:
            diag = 2.0 * _one_minus_exp_times(bm * lo) / bm**2
        else:
            diag = 2.0 / (beta * h) * _diff_integral_exp(bm, B, lo)
        tail = _integral_exp(beta * h, lo) * np.exp(-bm * lo) * _integral_exp(bm, hi - lo)
        out += g * (diag + tail)
    return out


def step_kernel(a, b, *, q: int, lam: float, beta: float) -> np.ndarray:
    """K2(a_i, b_j), zero when either lag is <= 0."""
    a = np.maximum(np.asarray(a, dtype=float)[:, None], 0.0)
    b = np.maximum(np.asarray(b, dtype=float)[None, :], 0.0)
    a, b = np.broadcast_arrays(a, b)
    return lam * _k2_pair(np.maximum(a, b), np.minimum(a, b), q, beta)


def output_kernel(t, *, steps=None, impulse=None, q: int, lam: float, beta: float) -> np.ndarray:
    """O_ij for sample times t: sum_kl Delta_k Delta_l K2(t_i - d_k, t_j - d_l), or A^2 k(a_i, a_j)."""
    t = np.asarray(t, dtype=float)
    if impulse is not None:
        d, amp = impulse
        a = t - d
        live = (a[:, None] > 0) & (a[None, :] > 0)
        return amp**2 * np.where(live, kernel(a, a, q=q, lam=lam, beta=beta), 0.0)
    O = np.zeros((t.size, t.size))
    for dk, Dk in steps:
        for dl, Dl in steps:
            O += Dk * Dl * step_kernel(t - dk, t - dl, q=q, lam=lam, beta=beta)
    return O


def impulse_response(tau, c, t, *, steps=None, impulse=None, q: int, lam: float, beta: float) -> np.ndarray:
    """g_hat(tau) = sum_i c_i (sum_k Delta_k K1(tau, t_i - d_k)) or A sum_i c_i k(tau, t_i - d)."""
    c = np.asarray(c, dtype=float)
    t = np.asarray(t, dtype=float)
    if impulse is not None:
        d, amp = impulse
        a = t - d
        return amp * kernel(tau, a, q=q, lam=lam, beta=beta) @ np.where(a > 0, c, 0.0)
    g = np.zeros(np.size(tau))
    for dk, Dk in steps:
        g += Dk * cross_kernel(tau, t - dk, q=q, lam=lam, beta=beta) @ c
    return g


def phi1(z: np.ndarray) -> np.ndarray:
    """(1 - exp(-z)) / z, entire; Taylor series near 0 where the quotient cancels."""
    z = np.asarray(z, dtype=complex)
    out = np.empty_like(z)
    small = np.abs(z) < 0.5
    big = ~small
    out[big] = -np.expm1(-z[big]) / z[big]
    zs = z[small]
    acc = np.zeros_like(zs)
    for k in range(17, -1, -1):
        acc = acc * (-zs) + 1.0 / math.factorial(k + 1)
    out[small] = acc
    return out


def frequency_response(s, c, t, *, steps=None, impulse=None, q: int, lam: float, beta: float) -> np.ndarray:
    """Exact G(s) (eq. 19) with every removable pole taken out analytically.

    With T(s) = sum_i c_i exp(-(s + B) a_i) and phi1 entire:
      (T(s) - T(-beta h)) / (s + beta h) = -sum_i c_i exp(-beta m_h a_i) a_i phi1((s + beta h) a_i)
      (Csum - T(s)) / (s + B)            =  sum_i c_i a_i phi1((s + B) a_i)
    """
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    c = np.asarray(c, dtype=float)
    t = np.asarray(t, dtype=float)
    B = beta * (2 * q - 1)
    gam, mh = gammas(q), _mh(q)
    out = np.zeros(s.shape, dtype=complex)
    if impulse is not None:
        d, amp = impulse
        live = t - d > 0
        ci, a = c[live], (t - d)[live]
        T = np.exp(-np.outer(s + B, a)) @ ci
        for h in range(q):
            w = ci * np.exp(-beta * mh[h] * a) * a
            Dh = -phi1(np.outer(s + beta * h, a)) @ w
            out += gam[h] * (-Dh + T / (s + beta * mh[h]))
        return lam * amp * out
    for dk, Dk in steps:
        live = t - dk > 0
        ci, a = c[live], (t - dk)[live]
        E = phi1(np.outer(s + B, a)) @ (ci * a)
        for h in range(q):
            bm = beta * mh[h]
            Dh = -phi1(np.outer(s + beta * h, a)) @ (ci * np.exp(-bm * a) * a)
            out += Dk * gam[h] / bm * (Dh + E * (s + 2 * bm) / (s + bm))
    return lam * out


def grid_design(steps, knots, at) -> np.ndarray:
    """Rows of the lag-grid model (method.md section 10): the step response interpolated linearly
    between knots k_0 = 0 < ... < k_p, S(a) = s_p beyond k_p, summed over the input's steps
    (d_k, Delta_k); one column per knot k_1..k_p."""
    knots = np.asarray(knots, dtype=float)
    at = np.asarray(at, dtype=float)
    p = knots.size - 1
    A = np.zeros((at.size, p))
    for d, wd in steps:
        a = at - d
        for j in range(p):
            e = np.zeros(p + 1)
            e[j + 1] = 1.0
            A[:, j] += wd * np.where(a > 0, np.interp(a, knots, e), 0.0)
    return A
