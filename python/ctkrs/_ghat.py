"""The estimate's impulse response g_hat in numpy, for the Hankel fit (:mod:`ctkrs.realization`).

gam_h of eq. 10, the exponential tail of g_hat beyond the largest lag, and
g_hat itself at any lags. These repeat what the Rust core's response.rs and
kernel.rs compute, and are to be replaced by calls into ``_core``; until then
this is their only copy (:mod:`ctkrs.transfer` takes gam_h from here too).
"""

from __future__ import annotations

import math

import numpy as np

__all__: list[str] = []


def _gammas(q: int) -> np.ndarray:
    """gam_h of eq. 10 (sign (-1)^(q+h-1), method.md section 1)."""
    return np.array([(-1.0) ** (q + h - 1) / (math.factorial(h) * math.factorial(2 * q - h - 1)) for h in range(q)])


def _phi(r: float, u: np.ndarray) -> np.ndarray:
    """int_0^u exp(-r x) dx."""
    return u if r == 0.0 else -np.expm1(-r * u) / r


def _tail(c, t, inputs, q: int, lam: float, beta: float, impulse: bool):
    """Beyond the largest lag L every sample's term of g_hat is in its t > a form, so that
    g_hat(tau) = sum_h rho_h exp(-beta m_h tau) for tau >= L. Returns rho and the rates beta m_h."""
    gam = _gammas(q)
    rho = np.zeros(q)
    for d, amp in inputs:
        live = t > d
        a, ci = t[live] - d, c[live]
        for h in range(q):
            # t > a: k(t, a) = lam sum_h gam_h exp(-beta (m_h t + h a)); a step integrates it over [0, a]
            w = np.exp(-beta * h * a) if impulse else _phi(beta * h, a)
            rho[h] += amp * lam * gam[h] * (ci @ w)
    return rho, beta * (2 * q - 1 - np.arange(q))


def _impulse_response(tau: np.ndarray, c, t, inputs, q: int, lam: float, beta: float, impulse: bool) -> np.ndarray:
    """g_hat(tau) (method.md section 4): the tail of :func:`_tail` plus, for the samples with
    u = a - tau > 0, what their t < a form adds to it. Since m_h + h = 2q - 1 that is
    lam exp(-B tau) sum_h gam_h (exp(-beta m_h u) - exp(-beta h u)) per unit c_i for an impulse,
    and its integral over u, sum_h gam_h (phi_{beta m_h}(u) - phi_{beta h}(u)), for a step."""
    gam = _gammas(q)
    m = 2 * q - 1 - np.arange(q)
    rho, rates = _tail(c, t, inputs, q, lam, beta, impulse)
    g = np.exp(-np.outer(tau, rates)) @ rho
    head = np.zeros(tau.size)
    for d, amp in inputs:
        live = t > d
        a, ci = t[live] - d, c[live]
        rows = max(1, 2_000_000 // a.size)  # bounded memory for long records
        for lo in range(0, tau.size, rows):
            u = a[None, :] - tau[lo : lo + rows, None]
            w = np.where(u > 0.0, ci[None, :], 0.0)
            u = np.maximum(u, 0.0)
            for h in range(q):
                if impulse:
                    f = np.exp(-beta * m[h] * u) - np.exp(-beta * h * u)
                else:
                    f = _phi(beta * m[h], u) - _phi(beta * h, u)
                head[lo : lo + rows] += amp * lam * gam[h] * np.sum(w * f, axis=1)
    return g + np.exp(-beta * (2 * q - 1) * tau) * head
