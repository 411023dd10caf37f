"""Likelihood (eq. 7): method.md vectors, dense vs structured, gradients, numpy reference."""

from __future__ import annotations

import numpy as np
import pytest

import ctkrs
from ctkrs import _core
from conftest import method_vectors

A = np.linspace(0.05, 5, 40)
Y = 1 - np.exp(-A) * np.cos(2 * A) + 0.05 * np.sin(17 * A)

VECTORS = method_vectors("likelihood")


@pytest.mark.parametrize("method", ["dense", "structured"])
@pytest.mark.parametrize("q,lam,beta,tau,want", VECTORS)
def test_method_md_likelihood_vectors(method, q, lam, beta, tau, want):
    got = ctkrs.neg_log_likelihood(A, Y, ctkrs.Step(), order=q, lam=lam, beta=beta, tau=tau, method=method)
    assert got == pytest.approx(want, rel=1e-9)


def numpy_nll(t, y, inp, q, lam, beta, tau):
    """eq. 7 with O from the core's cross kernel and numpy's Cholesky."""
    o = _core.cross_kernel(t, inp, t, inp, q, lam, beta)
    o = 0.5 * (o + o.T)
    chol = np.linalg.cholesky(o + tau * np.eye(t.size))
    z = np.linalg.solve(chol, y)
    return z @ z + 2 * np.log(np.diag(chol)).sum()


def regimes():
    rng = np.random.default_rng(7)
    for q in (1, 2, 3, 4):
        for beta_t in (0.1, 3.0, 30.0, 1000.0):
            for rho in (1e-10, 1e-5, 1.0):
                for sampling in ("uniform", "random", "repeated"):
                    yield q, beta_t, rho, sampling, int(rng.integers(1 << 30))


@pytest.mark.parametrize("q,beta_t,rho,sampling,seed", list(regimes()))
def test_dense_equals_structured(q, beta_t, rho, sampling, seed):
    rng = np.random.default_rng(seed)
    n, span = 150, 10.0
    if sampling == "uniform":
        t = np.linspace(0.0, span, n + 1)[1:]
    elif sampling == "random":
        t = rng.uniform(0, span, n)
    else:
        t = np.repeat(rng.uniform(0, span, n // 3), 3)
    beta = beta_t / span
    y = np.tanh(t) + 0.1 * rng.standard_normal(t.size)
    for inp in (("step", [0.0], [1.5]), ("impulse", [0.0], [0.7])):
        # tau relative to the kernel's scale, as the optimiser searches it.
        scale = np.mean(np.diag(_core.cross_kernel(t, inp, t, inp, q, 1.0, beta)))
        tau = rho * scale
        try:
            dense = _core.neg_log_likelihood(t, y, inp, q, 1.0, beta, tau, "dense")
        except ctkrs.NumericalError:
            # Not positive definite in floating point: the structured path must say so too.
            with pytest.raises(ctkrs.NumericalError):
                _core.neg_log_likelihood(t, y, inp, q, 1.0, beta, tau, "structured")
            continue
        structured = _core.neg_log_likelihood(t, y, inp, q, 1.0, beta, tau, "structured")
        # Relative to the size of the terms (the sum can cancel towards 0). Where
        # Sigma itself is ill-conditioned no method computes y' Sigma^-1 y to better
        # than ~eps * cond(Sigma): the bound widens to that, never beyond it.
        o1 = _core.cross_kernel(t, inp, t, inp, q, 1.0, beta)
        cond = np.linalg.eigvalsh(0.5 * (o1 + o1.T)).max() / tau + 1.0
        size = abs(dense) + t.size
        tol = max(1e-8, 1e-12 * cond)
        assert abs(structured - dense) <= tol * size, (inp[0], dense, structured, f"cond {cond:.1e}")


def test_dense_matches_numpy_reference():
    rng = np.random.default_rng(3)
    t = rng.uniform(0, 5, 80)
    y = np.sin(t) + 0.05 * rng.standard_normal(80)
    for inp in (("step", [0.2, 1.0, 3.0], [1.0, -0.5, 2.0]), ("impulse", [0.0], [1.0])):
        for q in (1, 3):
            got = _core.neg_log_likelihood(t, y, inp, q, 1.7, 0.8, 1e-3, "dense")
            keep = t > min(inp[1])
            ref = numpy_nll(t[keep], y[keep], inp, q, 1.7, 0.8, 1e-3)
            assert got == pytest.approx(ref, rel=1e-10)


@pytest.mark.parametrize("method", ["dense", "structured"])
@pytest.mark.parametrize("q", [1, 2, 3])
def test_gradient_against_finite_differences(method, q):
    rng = np.random.default_rng(q)
    t = np.sort(rng.uniform(0, 8, 120))
    y = 1 - np.exp(-t / 2) + 0.02 * rng.standard_normal(120)
    inp = ("step", [0.0], [1.0])
    beta, r = 0.7, 1e-3
    f, (gb, gr) = _core.profiled_cost(t, y, inp, q, beta, r, method)
    h = 1e-5
    fb = (_core.profiled_cost(t, y, inp, q, beta * np.exp(h), r, method)[0]
          - _core.profiled_cost(t, y, inp, q, beta * np.exp(-h), r, method)[0]) / (2 * h)
    fr = (_core.profiled_cost(t, y, inp, q, beta, r * np.exp(h), method)[0]
          - _core.profiled_cost(t, y, inp, q, beta, r * np.exp(-h), method)[0]) / (2 * h)
    assert gb == pytest.approx(fb, rel=1e-5, abs=1e-6 * abs(f))
    assert gr == pytest.approx(fr, rel=1e-5, abs=1e-6 * abs(f))


def test_tau_gradient_oracle():
    """dl/dtau = -||alpha||^2 + tr(Sigma^-1) (method.md section 3), via the r tangent."""
    rng = np.random.default_rng(11)
    t = np.sort(rng.uniform(0, 6, 60))
    y = np.sin(t) + 0.1 * rng.standard_normal(60)
    inp = ("step", [0.0], [1.0])
    q, beta, r = 2, 0.9, 1e-2
    o1 = _core.cross_kernel(t, inp, t, inp, q, 1.0, beta)
    n = t.size
    # r is relative to the kernel scale: the mean diagonal over 64 evenly spaced samples.
    m = min(n, 64)
    rho = r * np.mean(np.diag(o1)[[j * (n - 1) // (m - 1) for j in range(m)]])
    sigma1 = o1 + rho * np.eye(n)
    lam = y @ np.linalg.solve(sigma1, y) / n
    sigma = lam * sigma1
    alpha = np.linalg.solve(sigma, y)
    dl_dtau = -alpha @ alpha + np.trace(np.linalg.inv(sigma))
    # In the profiled cost at lam_hat, d l_p / d ln r = tau * dl/dtau (envelope theorem in lam).
    for method in ("dense", "structured"):
        _, (_, gr) = _core.profiled_cost(t, y, inp, q, beta, r, method)
        assert gr == pytest.approx(rho * lam * dl_dtau, rel=1e-7)
