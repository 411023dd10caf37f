"""Least-L1 coefficients through the model (paper section 3.4)."""

import numpy as np
import pytest

import ctkrs
from ctkrs import _core


def test_l1_coefficients_on_a_model():
    t = np.linspace(0.05, 10, 150)
    rng = np.random.default_rng(4)
    y = 1 - np.exp(-t / 2) + 0.01 * rng.standard_normal(t.size)
    m = ctkrs.identify(t, y, ctkrs.Step(0, 1), orders=(2,))
    c2, c1 = m.coefficients("l2"), m.coefficients("l1")
    assert np.abs(c1).sum() <= np.abs(c2).sum() * (1 + 1e-7)
    o = _core.cross_kernel(m.t, ("step", [0.0], [1.0]), m.t, ("step", [0.0], [1.0]), m.order, m.lam, m.beta)
    # The constraint O (O + tau I) c = O y, relative to its right-hand side.
    b = o @ m.y
    assert np.linalg.norm(o @ (o @ c1 + m.tau * c1) - b) <= 1e-6 * np.linalg.norm(b)
    # Same fitted output.
    np.testing.assert_allclose(o @ c1, o @ c2, atol=1e-4 * np.abs(m.y).max())
    with pytest.raises(ctkrs.InputError, match="norm"):
        m.coefficients("l3")


def test_l1_refuses_large_records():
    n = _core.L1_MAX_SAMPLES + 1
    t = np.linspace(0.01, 10, n)
    with pytest.raises(ctkrs.TooLargeError, match="l2"):
        step = ("step", [0.0], [1.0])
        core = _core.CoreModel(t, np.zeros(n), step, "ss", 1, 1.0, [1.0])
        core.with_record(t, np.sin(t), step, "dense", _core.NoiseTerms(1e-2)).least_l1()


def test_l1_coefficients_refuse_a_model_with_ou_noise():
    """Eq. 5 with tau I is the white-noise problem: with the OU term its least-L1 solutions would not
    share the model's fitted output, so they are refused rather than silently different."""
    t = np.linspace(0.05, 10, 150)
    rng = np.random.default_rng(4)
    y = 1 - np.exp(-t / 2) + 0.01 * rng.standard_normal(t.size)
    m = ctkrs.identify(t, y, ctkrs.Step(0, 1), orders=(2,), noise="ou")
    assert m.noise == "ou"
    with pytest.raises(ctkrs.InputError, match="noise='white'"):
        m.coefficients("l1")
    white = ctkrs.identify(t, y, ctkrs.Step(0, 1), orders=(2,), noise="white")
    assert white.coefficients("l1").shape == white.c.shape
