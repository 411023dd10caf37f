"""Output kernels against method.md section 7 vectors and independent quadrature."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from ctkrs import _core
from conftest import method_vectors

STEP = ("step", [0.0], [1.0])

VECTORS = method_vectors("kernel")


def stable_spline(q: int, lam: float, beta: float):
    """k_q(a, b) written from paper eq. 10 (sign corrected, method.md section 1)."""
    gam = [(-1) ** (q + h - 1) / (math.factorial(h) * math.factorial(2 * q - h - 1)) for h in range(q)]

    def k(a, b):
        hi, lo = max(a, b), min(a, b)
        return lam * sum(g * math.exp(-beta * ((2 * q - h - 1) * hi + h * lo)) for h, g in enumerate(gam))

    return k


def quad2(k, a, b):
    """int_0^a int_0^b k(x, y) dy dx, split along the diagonal where k has a kink."""
    f = lambda y, x: k(x, y)  # noqa: E731
    lo = min(a, b)
    # Square [0, lo]^2 split on the diagonal, plus the rectangle beyond it.
    tri1, _ = integrate.dblquad(f, 0, lo, lambda x: 0, lambda x: x, epsabs=0, epsrel=1e-13)
    tri2, _ = integrate.dblquad(f, 0, lo, lambda x: x, lambda x: lo, epsabs=0, epsrel=1e-13)
    if a > b:
        rect, _ = integrate.dblquad(f, b, a, lambda x: 0, lambda x: b, epsabs=0, epsrel=1e-13)
    elif b > a:
        rect, _ = integrate.dblquad(lambda y, x: k(y, x), a, b, lambda x: 0, lambda x: a, epsabs=0, epsrel=1e-13)
    else:
        rect = 0.0
    return tri1 + tri2 + rect


@pytest.mark.parametrize("q,a,b,oab,oaa", VECTORS)
def test_method_md_vectors(q, a, b, oab, oaa):
    o = _core.cross_kernel(np.array([a, b]), STEP, np.array([a, b]), STEP, q, 1.3, 0.7)
    assert o[0, 1] == pytest.approx(oab, rel=1e-12)
    assert o[1, 0] == o[0, 1]
    assert o[0, 0] == pytest.approx(oaa, rel=1e-12)


@pytest.mark.parametrize("q", [1, 2, 3, 4, 5, 6])
def test_step_kernel_against_quadrature(q):
    rng = np.random.default_rng(q)
    lam, beta, d, amp = 0.8, float(rng.uniform(0.3, 2.0)), 0.4, -1.7
    lags = np.array([0.03, 0.7, 2.5, 4.0])
    o = _core.cross_kernel(lags + d, ("step", [d], [amp]), lags + d, ("step", [d], [amp]), q, lam, beta)
    k = stable_spline(q, lam, beta)
    for i, j in [(0, 1), (1, 2), (2, 3), (3, 3), (0, 0), (3, 0)]:
        ref = amp**2 * quad2(k, lags[i], lags[j])
        assert o[i, j] == pytest.approx(ref, rel=2e-9, abs=1e-15), (i, j)


@pytest.mark.parametrize("q", [1, 2, 4])
def test_impulse_and_mixed_kernels_against_quadrature(q):
    lam, beta = 1.1, 0.9
    k = stable_spline(q, lam, beta)
    t = np.array([0.2, 1.5, 3.0])
    imp = ("impulse", [0.1], [2.0])
    o = _core.cross_kernel(t, imp, t, imp, q, lam, beta)
    for i in range(3):
        for j in range(3):
            assert o[i, j] == pytest.approx(4.0 * k(t[i] - 0.1, t[j] - 0.1), rel=1e-13)
    # Cov(g(t), step response at lag a) = int_0^a k(t, x) dx.
    mixed = _core.cross_kernel(t, ("impulse", [0.0], [1.0]), t, STEP, q, lam, beta)
    for i in range(3):
        for j in range(3):
            ref = integrate.quad(lambda x: k(t[i], x), 0, t[j], points=[t[i]] if t[i] < t[j] else None, epsrel=1e-13)[0]
            assert mixed[i, j] == pytest.approx(ref, rel=1e-10)


def test_superposed_steps_and_non_uniform_times():
    q, lam, beta = 2, 1.0, 0.6
    times, deltas = [0.0, 1.0, 2.5], [1.0, -2.0, 0.5]
    t = np.array([3.0, 0.5, 0.5, 2.0, 4.2])  # unsorted, repeated
    pwc = ("step", times, deltas)
    o = _core.cross_kernel(t, pwc, t, pwc, q, lam, beta)
    single = lambda a, b: _core.cross_kernel(np.array([a]), STEP, np.array([b]), STEP, q, lam, beta)[0, 0]  # noqa: E731
    for i in range(t.size):
        for j in range(t.size):
            ref = sum(
                dk * dl * single(t[i] - tk, t[j] - tl)
                for tk, dk in zip(times, deltas)
                for tl, dl in zip(times, deltas)
                if t[i] > tk and t[j] > tl
            )
            assert o[i, j] == pytest.approx(ref, rel=1e-13, abs=1e-15)
    np.testing.assert_allclose(o, o.T, rtol=1e-14, atol=0)
    assert np.linalg.eigvalsh(o).min() > -1e-12 * np.abs(o).max()
    assert o[1, 2] == o[1, 1]  # repeated time: identical rows
