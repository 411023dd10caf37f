"""Several inputs with coloured noise (issue 22 item 4, docs/method.md section 10.4): the lag
grid's statistics whitened by the OU term's Kalman filter. The likelihood, the fitted output and
the joint bands against the dense stacked kernel with Sigma = sum_i lam_i O_i + tau I + tau_ou E on
a lattice (where the grid is exact); the innovations against a dense Cholesky; two inputs with OU
noise, where white noise misses both DC gains; the file round trip; the refusals."""

import warnings

import numpy as np
import pytest

import ctkrs
from ctkrs import _core
from test_miso import K1, K2, prbs, response, staircase, step1, step2


def ou_noise(rng, t, sd, ell):
    """An OU path at the sample times (exact discretisation)."""
    e = np.empty(t.size)
    e[0] = sd * rng.standard_normal()
    for i in range(1, t.size):
        f = np.exp(-(t[i] - t[i - 1]) / ell)
        e[i] = f * e[i - 1] + sd * np.sqrt(1.0 - f * f) * rng.standard_normal()
    return e


def ou_matrix(t, tau, tau_ou, ell):
    return tau * np.eye(t.size) + tau_ou * np.exp(-np.abs(t[:, None] - t[None, :]) / ell)


def test_innovations_are_the_dense_cholesky():
    rng = np.random.default_rng(7)
    t = np.sort(rng.uniform(0.0, 30.0, 200))
    x = rng.standard_normal(t.size)
    tau, tau_ou, ell = 0.3, 2.0, 1.7
    ref = np.linalg.solve(np.linalg.cholesky(ou_matrix(t, tau, tau_ou, ell)), x)
    np.testing.assert_allclose(_core.noise_innovations(t, x, tau, tau_ou, ell), ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    # white noise: x / sqrt(tau) exactly
    np.testing.assert_array_equal(_core.noise_innovations(t, x, tau, 0.0, 0.0), x / np.sqrt(tau))
    with pytest.raises(ctkrs.InputError, match=r"t must be sorted: t\[1\] = .* < t\[0\] = "):
        _core.noise_innovations(t[::-1].copy(), x, tau, tau_ou, ell)


@pytest.fixture(scope="module")
def lattice():
    """Samples and switches on multiples of 1 s (the default grids are exact), OU noise of
    correlation time 4 s and std 0.1 over white noise of std 0.02."""
    rng = np.random.default_rng(11)
    step = 1.0
    t = np.sort(rng.choice(np.arange(1, 151), 120, replace=False)) * step
    s1, s2 = np.arange(0, 140, 6) * step, np.arange(7, 140, 9) * step
    u1 = ctkrs.PiecewiseConstant(s1, rng.choice([0.0, 1.0], s1.size))
    u2 = ctkrs.PiecewiseConstant(s2, rng.normal(size=s2.size))
    y = response(step1, u1, t) + response(step2, u2, t) + ou_noise(rng, t, 0.1, 4.0) + 0.02 * rng.standard_normal(t.size)
    m = ctkrs.identify(t, y, [u1, u2], orders=(1, 2), baseline=None, noise="ou")
    return t, y, (u1, u2), m


def test_ou_likelihood_and_fit_equal_the_dense_stacked_kernel(lattice):
    t, y, us, m = lattice
    assert m.noise == "ou" and m.tau_ou > 0 and m.ell > 0
    assert all(ch.noise == "ou" and ch.tau_ou == m.tau_ou and ch.ell == m.ell for ch in m.channels)
    o = [_core.cross_kernel(m.t, u.components(), m.t, u.components(), m.order, ch.lam, ch.beta) for u, ch in zip(us, m.channels)]
    sigma = np.sum(o, axis=0) + ou_matrix(m.t, m.tau, m.tau_ou, m.ell)
    chol = np.linalg.cholesky(sigma)
    z = np.linalg.solve(chol, m.y)
    assert m.neg_log_likelihood == pytest.approx(float(z @ z + 2 * np.sum(np.log(np.diag(chol)))), rel=1e-8)
    fitted = np.sum(o, axis=0) @ np.linalg.solve(sigma, m.y)
    np.testing.assert_allclose(m.fitted, fitted, rtol=0, atol=1e-8 * np.abs(fitted).max())
    # the OU search's optimum: the forced OU fit is the likelihood's choice over white noise here
    with pytest.warns(ctkrs.NoiseWarning):
        white = ctkrs.identify(t, y, list(us), orders=(1, 2), baseline=None, noise="white")
    assert m.neg_log_likelihood < white.neg_log_likelihood - 2 * np.log(t.size)
    auto = ctkrs.identify(t, y, list(us), orders=(1, 2), baseline=None, noise="auto")
    assert auto.noise == "ou" and auto.neg_log_likelihood == pytest.approx(m.neg_log_likelihood, rel=1e-12)


def test_ou_bands_are_the_dense_posterior(lattice):
    """Channel i's impulse-response band against the dense posterior with the OU term in Sigma."""
    _, _, us, m = lattice
    tt = np.array([0.5, 2.0, 6.0, 15.0])
    o = [_core.cross_kernel(m.t, u.components(), m.t, u.components(), m.order, ch.lam, ch.beta) for u, ch in zip(us, m.channels)]
    sigma = np.sum(o, axis=0) + ou_matrix(m.t, m.tau, m.tau_ou, m.ell)
    imp = ctkrs.Impulse(0.0, 1.0).components()
    for ch, u in zip(m.channels, us):
        c = _core.cross_kernel(m.t, u.components(), tt, imp, m.order, ch.lam, ch.beta)
        prior = np.diag(_core.cross_kernel(tt, imp, tt, imp, m.order, ch.lam, ch.beta))
        ref = prior - np.einsum("ij,ij->j", c, np.linalg.solve(sigma, c))
        np.testing.assert_allclose(ch._posterior.output_variance(tt, imp), ref, rtol=1e-7)
    # the residual tests whiten by the noise model: white under it
    assert m.residuals().whiteness.white


def two_input_record(seed, n=1500, span=300.0):
    """The plant of test_miso under a PRBS and a staircase held 5 s, OU noise of std 0.01 and
    correlation time 3 s over white noise of std 0.005 (seeds 1-4: auto within 0.5 % of both DC
    gains, |z| < 0.7; white 7-196 % off)."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, span, n))
    u1, u2 = prbs(rng, 1.0, span - 10.0, 2.0), staircase(rng, 3.0, span, 1.25)
    y0 = response(step1, u1, t) + response(step2, u2, t)
    y = 3.0 + y0 + ou_noise(rng, t, 0.01, 3.0) + 0.005 * rng.standard_normal(t.size)
    return t, y, y0, (u1, u2)


def test_two_inputs_with_ou_noise_recover_both_dc_gains():
    """Issue 22's acceptance: noise="auto" keeps the OU term and recovers both DC gains within 2 %,
    with the truth inside DC +- 2 std; white noise misses (its residuals say so)."""
    t, y, y0, us = two_input_record(1)
    with pytest.warns(ctkrs.NoiseWarning):
        white = ctkrs.identify(t, y, list(us), noise="white")
    assert max(abs(white.dc_gains[0] / K1 - 1), abs(white.dc_gains[1] / K2 - 1)) > 0.02
    m = ctkrs.identify(t, y, list(us))
    assert m.noise == "ou" and m.ell == pytest.approx(3.0, rel=0.5)
    for ch, k in zip(m.channels, (K1, K2)):
        assert ch.dc_gain == pytest.approx(k, rel=0.02)
        assert abs(ch.dc_gain - k) <= 2 * ch.dc_gain_std
    assert ctkrs.fit_index(m.predict(t) - m.baseline, y0) >= 98.0
    assert "coloured noise (OU)" in m.summary()


def test_white_noise_keeps_white(tmp_path):
    """A record with white noise: auto keeps white noise (BIC), and an OU model's file round trip
    keeps its noise model and joint bands."""
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0.0, 150.0, 1200))
    u1, u2 = prbs(rng, 1.0, 140.0, 2.0), staircase(rng, 3.0, 150.0, 0.5)
    y = response(step1, u1, t) + response(step2, u2, t) + 0.02 * rng.standard_normal(t.size)
    m = ctkrs.identify(t, y, [u1, u2])
    assert m.noise == "white" and m.tau_ou == 0.0
    ou = ctkrs.identify(t, y, [u1, u2], noise="ou")
    assert ou.noise == "ou"
    path = tmp_path / "ou.json"
    ou.save(path)
    back = ctkrs.load(path)
    assert (back.noise, back.tau_ou, back.ell) == (ou.noise, ou.tau_ou, ou.ell)
    tt = np.linspace(0.0, 150.0, 41)
    np.testing.assert_allclose(back.predict(tt, [u1, u2], std=True)[1], ou.predict(tt, [u1, u2], std=True)[1], rtol=1e-9)


def test_student_noise_is_refused_for_several_inputs(lattice):
    t, y, us, _ = lattice
    with pytest.raises(ctkrs.InputError, match="Gaussian noise only"):
        ctkrs.identify(t, y, list(us), noise="student")


def test_one_input_with_ou_noise_on_the_lag_grid_is_the_dense_fit():
    """noise="ou" for one input on the lag grid runs the several-input search with one channel (the
    single-input grid search has white noise only). On a lattice, where the grid is exact, its
    optimum is the dense path's: the same cost, DC and noise, found by another search."""
    rng = np.random.default_rng(5)
    t = np.sort(rng.choice(np.arange(1, 251), 220, replace=False)).astype(float)
    s = np.arange(0, 240, 5).astype(float)
    u = ctkrs.PiecewiseConstant(s, rng.choice([0.0, 1.0], s.size))
    y = 1.0 + response(step1, u, t) + ou_noise(rng, t, 0.1, 6.0) + 0.02 * rng.standard_normal(t.size)
    grid = ctkrs.identify(t, y, u, orders=(2,), noise="ou")  # "auto" takes the lag grid here
    dense = ctkrs.identify(t, y, u, orders=(2,), method="dense", noise="ou")
    assert grid.method == "grid" and dense.method == "dense" and grid.noise == dense.noise == "ou"
    assert grid.converged and dense.converged
    # the same likelihood (exact on the lattice), optimised by two searches: equal to their tolerance
    assert abs(grid.neg_log_likelihood - dense.neg_log_likelihood) < 1e-3, (grid.neg_log_likelihood, dense.neg_log_likelihood)
    for name in ("dc_gain", "dc_gain_std", "beta", "tau", "tau_ou", "ell"):
        a, b = getattr(grid, name), getattr(dense, name)
        assert abs(a / b - 1) < 1e-3, (name, a, b)
    np.testing.assert_allclose(grid.fitted, dense.fitted, rtol=0, atol=2e-3 * np.ptp(dense.fitted))
    # white noise on the grid misses the DC gain the OU fit finds (truth: K1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        white = ctkrs.identify(t, y, u, orders=(2,), method="grid", noise="white", initial_state="rest")
    assert abs(grid.dc_gain / K1 - 1) < abs(white.dc_gain / K1 - 1)
    # whose residuals are not white, and the advice is the options that help on the grid
    noise = [str(w.message) for w in caught if w.category is ctkrs.NoiseWarning]
    assert noise and 'identify with noise="ou" or "auto"' in noise[0], noise
    # the default ("auto"): the single-input grid search's white fit fails the whiteness test, so the
    # several-input search with this channel chooses by BIC, and takes the OU term: the OU fit
    auto = ctkrs.identify(t, y, u, orders=(2,))
    assert auto.method == "grid" and auto.noise == "ou"
    assert auto.neg_log_likelihood == grid.neg_log_likelihood and auto.dc_gain == grid.dc_gain


def test_one_input_on_the_lag_grid_keeps_white_noise_when_its_residuals_are_white():
    """The default on a one-input lag-grid record with white noise: the white fit passes the
    whiteness test and is kept as the single-input search gave it (noise="white" gives the same model)."""
    rng = np.random.default_rng(6)
    t = np.sort(rng.uniform(0.0, 300.0, 1500))
    u = prbs(rng, 1.0, 290.0, 2.0)
    y = 1.0 + response(step1, u, t) + 0.02 * rng.standard_normal(t.size)
    auto = ctkrs.identify(t, y, u)
    white = ctkrs.identify(t, y, u, noise="white")
    assert auto.method == "grid" and auto.noise == "white" and auto.residuals().whiteness.white
    assert auto.neg_log_likelihood == white.neg_log_likelihood and auto.dc_gain == white.dc_gain
    assert abs(auto.dc_gain / K1 - 1) < 0.02
