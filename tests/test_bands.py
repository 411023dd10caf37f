"""Posterior bands (docs/method.md section 11) against dense numpy references.

The references share no code with ctkrs (tests/_dense_reference.py); the solves against Sigma
are refined in extended precision, so they are exact for the double-precision kernel matrices.
Every variance is prior - v' Sigma^-1 v, which loses log10(prior / posterior) digits to
cancellation whatever the algorithm (numpy's own double solve included), so each check asserts
1e-8 relative where that ratio allows it and the stated bound (section 11) elsewhere.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import integrate

import ctkrs
from ctkrs import _core

import _dense_reference as R

EPS = np.finfo(float).eps
STEP = ctkrs.Step(0.0, 1.0).components()
IMPULSE = ctkrs.Impulse(0.0, 1.0).components()


def solve_refined(S: np.ndarray, B: np.ndarray) -> np.ndarray:
    """S^-1 B with the residual taken in extended precision (iterative refinement)."""
    x = np.linalg.solve(S, B)
    sl = S.astype(np.longdouble)
    for _ in range(4):
        r = B.astype(np.longdouble) - sl @ x.astype(np.longdouble)
        x = x + np.linalg.solve(S, r.astype(float))
    return x


def posterior_diag(prior: np.ndarray, V: np.ndarray, S: np.ndarray) -> np.ndarray:
    """diag(prior) - diag(V S^-1 V') for rows of V."""
    X = solve_refined(S, V.T)
    quad = np.einsum("ij,ji->i", V.astype(np.longdouble), X.astype(np.longdouble))
    return (prior.astype(np.longdouble) - quad).astype(float)


def tolerance(prior: np.ndarray, post: np.ndarray) -> np.ndarray:
    """1e-8 relative, or the cancellation bound of section 11 (100 eps prior / posterior) if larger."""
    return np.maximum(1e-8, 100 * EPS * prior / post)


def posterior(t, q, lam, beta, tau, method, tau_ou=None, ell=None) -> "_core.PosteriorCovariance":
    """Sigma of a stable-spline model on the step record t (the bands do not depend on c or y)."""
    zero = np.zeros(t.size)
    core = _core.CoreModel(t, zero, STEP, "ss", q, lam, [beta])
    return core.with_record(t, zero, STEP, method, _core.NoiseTerms(tau, tau_ou, ell)).posterior()


def record(n: int, seed: int) -> np.ndarray:
    return np.sort(np.random.default_rng(seed).uniform(0.0, 10.0, n))


@pytest.mark.parametrize("q", [1, 2, 3, 4])
@pytest.mark.parametrize("method", ["dense", "structured"])
@pytest.mark.parametrize("ou", [False, True])
def test_impulse_and_step_variances_match_the_dense_reference(q, method, ou):
    lam, beta, tau = 2.0, 0.7, 2e-3
    t = record(150, q)
    S = R.output_kernel(t, steps=[(0.0, 1.0)], q=q, lam=lam, beta=beta) + tau * np.eye(t.size)
    rho_ou, ell = (0.5 * tau / lam, 0.4) if ou else (None, None)
    if ou:
        S = S + lam * rho_ou * np.exp(-np.abs(t[:, None] - t[None, :]) / ell)
    pc = posterior(t, q, lam, beta, tau, method, lam * rho_ou if ou else None, ell)
    tt = np.array([0.0, 0.01, 0.3, 1.0, 2.5, 6.0, 9.9, 14.0])
    cases = [
        (IMPULSE, np.diag(R.kernel(tt, tt, q=q, lam=lam, beta=beta)), R.cross_kernel(tt, t, q=q, lam=lam, beta=beta)),
        (STEP, np.diag(R.step_kernel(tt, tt, q=q, lam=lam, beta=beta)), R.step_kernel(tt, t, q=q, lam=lam, beta=beta)),
    ]
    for u, prior, V in cases:
        live = prior > 0
        ref = posterior_diag(prior[live], V[live], S)
        got = pc.output_variance(tt, u)
        assert np.all(got[~live] == 0.0)
        rel = np.abs(got[live] - ref) / ref
        assert np.all(rel <= tolerance(prior[live], ref)), (u[0], rel)


def test_identified_model_std_is_the_reference_on_both_paths():
    t = record(300, 7)
    y = 1 - np.exp(-t / 1.5) + 0.02 * np.random.default_rng(7).standard_normal(t.size)
    tt = np.linspace(0.0, 9.0, 10)
    for method in ("dense", "structured"):
        m = ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), orders=(2,), method=method, noise="white", baseline=None)
        assert m.baseline_std == 0.0
        q, lam, beta = m.order, m.lam, m.beta
        S = R.output_kernel(m.t, steps=[(0.0, 1.0)], q=q, lam=lam, beta=beta) + m.tau * np.eye(m.t.size)
        prior = np.diag(R.kernel(tt, tt, q=q, lam=lam, beta=beta))
        ref = posterior_diag(prior, R.cross_kernel(tt, m.t, q=q, lam=lam, beta=beta), S)
        mean, std = m.impulse_response(tt, std=True)
        np.testing.assert_array_equal(mean, m.impulse_response(tt))
        assert np.all(np.abs(std**2 - ref) / ref <= tolerance(prior, ref))
        # The DC gain's band is the step response's band at a lag where g has died out.
        _, s_far = m.step_response([400.0 / beta], std=True)
        assert m.dc_gain_std == pytest.approx(s_far[0], rel=1e-9)
        # A new measurement adds the noise variance.
        _, s_out = m.predict(tt[1:], std=True)
        _, s_meas = m.predict(tt[1:], std=True, include_noise=True)
        np.testing.assert_allclose(s_meas**2, s_out**2 + m.tau, rtol=1e-12)


def frequency_prior_by_quadrature(w: float, q: int, lam: float, beta: float) -> np.ndarray:
    """Cov(Re G, Im G) of the prior: the inner integral in closed form (the reference's G of a
    single impulse-response sample), the outer one by adaptive quadrature."""

    def inner(x: float) -> complex:
        return R.frequency_response(1j * w, np.array([1.0]), np.array([x]), impulse=(0.0, 1.0), q=q, lam=lam, beta=beta)[0]

    def quad(f):
        # absolute tolerance for parts that vanish (Im at w = 0); the prior scale is lam / beta^2
        return integrate.quad(f, 0.0, np.inf, limit=400, epsabs=1e-14 * lam / beta**2, epsrel=1e-11)[0]

    e_abs = quad(lambda x: (np.exp(-1j * w * x) * np.conj(inner(x))).real)
    e_sq = quad(lambda x: (np.exp(-1j * w * x) * inner(x)).real) + 1j * quad(lambda x: (np.exp(-1j * w * x) * inner(x)).imag)
    return np.array([[(e_abs + e_sq.real) / 2, e_sq.imag / 2], [e_sq.imag / 2, (e_abs - e_sq.real) / 2]])


@pytest.mark.parametrize("q", [1, 3])
def test_frequency_covariance_matches_quadrature_and_the_dense_reference(q):
    lam, beta, tau = 3.0, 0.8, 1e-3
    t = record(100, 11 + q)
    S = R.output_kernel(t, steps=[(0.0, 1.0)], q=q, lam=lam, beta=beta) + tau * np.eye(t.size)
    w = np.array([0.0, 0.3, 2.0, 10.0])
    eye = np.eye(t.size)
    got = {m: posterior(t, q, lam, beta, tau, m).frequency_covariance(w) for m in ("dense", "structured")}
    for k, wk in enumerate(w):
        prior = frequency_prior_by_quadrature(wk, q, lam, beta)
        v = np.array([R.frequency_response(1j * wk, eye[i], t, steps=[(0.0, 1.0)], q=q, lam=lam, beta=beta)[0] for i in range(t.size)])
        X = np.stack([v.real, v.imag])
        post = prior - X @ solve_refined(S, X.T)
        scale = np.abs(post).max()
        for method, cov in got.items():
            assert np.abs(cov[k] - post).max() / scale <= max(1e-8, 100 * EPS * prior[0, 0] / post[0, 0]), (method, wk)
    # G(0) is real: Im has no variance, and Re's is the DC gain's.
    assert got["structured"][0, 1, 1] == 0.0


def test_grid_bands_match_the_grid_model():
    rng = np.random.default_rng(4)
    t = np.sort(rng.uniform(0.0, 30.0, 2500))
    sw = np.arange(1.0, 30.0, 1.5)
    lev = rng.choice([-1.0, 1.0], sw.size)
    u = ctkrs.PiecewiseConstant(tuple(sw), tuple(lev), initial=0.0)
    prev = np.concatenate([[0.0], lev[:-1]])
    y = sum((l - p) * np.where(t > d, 1 - np.exp(-(t - d) / 2.0), 0.0) for d, l, p in zip(sw, lev, prev))
    y = y + 0.02 * rng.standard_normal(t.size)
    m = ctkrs.identify(t, y, u, orders=(2,), method="grid", noise="white", baseline=None)
    assert m.method == "grid"
    kn = m.knots
    _, times, weights = u.components()

    def design(at):
        return R.grid_design(list(zip(times, weights)), kn, at)

    q, lam, beta = m.order, m.lam, m.beta
    A = design(m.t)
    K2 = R.step_kernel(kn[1:], kn[1:], q=q, lam=lam, beta=beta)
    S = A @ K2 @ A.T + m.tau * np.eye(m.t.size)
    tt = np.linspace(0.0, 10.0, 6)
    C = A @ R.cross_kernel(tt, kn[1:], q=q, lam=lam, beta=beta).T
    prior = np.diag(R.kernel(tt, tt, q=q, lam=lam, beta=beta))
    ref = posterior_diag(prior, C.T, S)
    _, std = m.impulse_response(tt, std=True)
    assert np.all(np.abs(std**2 - ref) / ref <= tolerance(prior, ref))
    tp = np.linspace(5.0, 28.0, 5)
    Ap = design(tp)
    cp = K2 @ Ap.T
    prior_p = np.einsum("ij,ji->i", Ap, cp)
    ref_p = posterior_diag(prior_p, (A @ cp).T, S)
    _, std_p = m.predict(tp, std=True)
    assert np.all(np.abs(std_p**2 - ref_p) / ref_p <= tolerance(prior_p, ref_p))


@pytest.mark.parametrize("method", ["dense", "structured"])
@pytest.mark.parametrize("baseline", ["auto", "rest"])
def test_the_baseline_error_widens_every_band_by_its_exact_effect(method, baseline):
    """y_hat = b_hat + f(y - b_hat): an error d of the baseline moves f by -d f(1), with f(1) the
    estimate from a record of ones, V Sigma^-1 1 (the numpy reference below). The error's variance:
    tau / n0 for the mean of the n0 samples at rest ("rest"); the offset's posterior variance
    1 / (n0 / tau + 1' Sigma^-1 1) when it is estimated with g ("auto", docs/method.md section 12)."""
    rng = np.random.default_rng(8)
    t = np.sort(rng.uniform(-3.0, 10.0, 400))
    y = 0.7 + np.where(t > 0, 1 - np.exp(-np.maximum(t, 0) / 1.5), 0.0) + 0.02 * rng.standard_normal(t.size)
    m = ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), orders=(2,), method=method, noise="white", baseline=baseline)
    n0 = int(np.sum(t <= 0))
    q, lam, beta = m.order, m.lam, m.beta
    S = R.output_kernel(m.t, steps=[(0.0, 1.0)], q=q, lam=lam, beta=beta) + m.tau * np.eye(m.t.size)
    var = m.tau / n0 if baseline == "rest" else 1.0 / (n0 / m.tau + np.sum(solve_refined(S, np.ones(m.t.size))))
    assert m.baseline_std == pytest.approx(math.sqrt(var), rel=1e-9)
    tt = np.array([0.1, 1.0, 4.0, 9.0])
    V = R.step_kernel(tt, m.t, q=q, lam=lam, beta=beta)
    prior = np.diag(R.step_kernel(tt, tt, q=q, lam=lam, beta=beta))
    h = V @ solve_refined(S, np.ones(m.t.size))
    ref = posterior_diag(prior, V, S) + m.baseline_std**2 * h**2
    _, std = m.step_response(tt, std=True)
    np.testing.assert_allclose(std**2, ref, rtol=1e-8)
    # the prediction of the measured output: d (1 - f(1)) at the identification input
    _, sp = m.predict(tt, std=True)
    ref_p = posterior_diag(prior, V, S) + m.baseline_std**2 * (1 - h) ** 2
    np.testing.assert_allclose(sp**2, ref_p, rtol=1e-8)
    # and a saved model keeps it
    assert ctkrs.KernelModel.from_dict(m.to_dict()).dc_gain_std == m.dc_gain_std


def test_the_ou_baseline_std_sums_the_correlated_noise():
    from ctkrs._validate import baseline_std

    rng = np.random.default_rng(9)
    tb = np.sort(rng.uniform(-5.0, 0.0, 40))
    tau, tau_ou, ell = 0.01, 0.3, 0.8
    t = np.concatenate([tb, [1.0, 2.0]])
    E = np.exp(-np.abs(tb[:, None] - tb[None, :]) / ell)
    ref = (tau * tb.size + tau_ou * E.sum()) / tb.size**2
    assert baseline_std(t, 0.0, "rest", tau, tau_ou, ell) ** 2 == pytest.approx(ref, rel=1e-12)
    assert baseline_std(t, 0.0, 0.5, tau, tau_ou, ell) == 0.0
    # without samples before the input: the first sample time's (two tied samples here)
    t2 = np.array([0.5, 0.5, 1.0, 2.0])
    assert baseline_std(t2, 0.0, "rest", tau) == pytest.approx(math.sqrt(tau / 2), rel=1e-15)


def test_samples_have_the_posterior_mean_and_covariance():
    t = record(200, 5)
    y = 1 - np.exp(-t) + 0.02 * np.random.default_rng(5).standard_normal(t.size)
    m = ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), orders=(2,), noise="white", baseline=None)
    tt = np.array([0.2, 1.0, 3.0])
    draws = m.sample_impulse_responses(tt, 20000, seed=3)
    assert draws.shape == (20000, 3)
    np.testing.assert_array_equal(draws, m.sample_impulse_responses(tt, 20000, seed=3))
    mean, std = m.impulse_response(tt, std=True)
    # 20000 draws: the sample mean is within 5 standard errors, the sample std within 5 %.
    assert np.all(np.abs(draws.mean(axis=0) - mean) < 5 * std / math.sqrt(20000))
    np.testing.assert_allclose(draws.std(axis=0), std, rtol=0.05)
    # and their correlation is the posterior one, not independent points
    cov = posterior(m.t, 2, m.lam, m.beta, m.tau, m.method).output_covariance(tt, IMPULSE)
    np.testing.assert_allclose(np.diag(cov), std**2, rtol=1e-12)
    np.testing.assert_allclose(np.corrcoef(draws.T)[0, 1], cov[0, 1] / (std[0] * std[1]), atol=0.03)


def test_band_arguments_are_checked():
    t = record(100, 2)
    y = 1 - np.exp(-t) + 0.01 * np.random.default_rng(2).standard_normal(t.size)
    m = ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), orders=(1,), noise="white")
    with pytest.raises(ctkrs.InputError, match="include_noise"):
        m.predict(t, include_noise=True)
    with pytest.raises(ctkrs.InputError, match="positive integer"):
        m.sample_impulse_responses(t[:3], 0)
    with pytest.raises(ctkrs.InputError, match="finite"):
        m.impulse_response([0.0, np.nan], std=True)
    core = _core.CoreModel(t, np.zeros(t.size), STEP, "ss", 1, 1.0, [1.0])
    with pytest.raises(ctkrs.InputError, match="method"):
        core.with_record(t, y, STEP, "fast", _core.NoiseTerms(1e-3))
    with pytest.raises(ctkrs.InputError, match="neither"):
        _core.NoiseTerms(1e-3, tau_ou=1e-3)
    with pytest.raises(ctkrs.InputError, match="needs a lag-grid model"):
        core.with_record(t, y, STEP, "grid", _core.NoiseTerms(1e-3))
    with pytest.raises(ctkrs.InputError, match="support"):
        core.with_record(t[1:], y[1:], STEP, "dense", _core.NoiseTerms(1e-3))


def test_bands_cover_the_truth_at_the_stated_rate():
    """Calibration by Monte Carlo (benches/calibration.py runs the full study): a 2nd-order plant,
    2 % noise, 60 seeded records of 500 samples; the +-2 std band of g covers the true g at
    between 85 % and 99 % of (lag, record) pairs, and the DC band covers the true gain likewise."""
    from ctkrs.inputs import Step

    rng = np.random.default_rng(20261216)
    lags = np.linspace(0.05, 8.0, 40)
    g_true = 2.0 * (np.exp(-lags) - np.exp(-2.0 * lags))  # G0 = 2 / ((s + 1)(s + 2)), DC 1
    hits, dc_hits, reps = 0, 0, 60
    for _ in range(reps):
        t = np.sort(rng.uniform(0.0, 10.0, 500))
        s = 1.0 - 2.0 * np.exp(-t) + np.exp(-2.0 * t)
        y = s + 0.02 * np.max(s) * rng.standard_normal(t.size)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ctkrs.NoiseWarning)
            m = ctkrs.identify(t, y, Step(0.0, 1.0), noise="white")
        g, sd = m.impulse_response(lags, std=True)
        hits += int(np.sum(np.abs(g - g_true) <= 2 * sd))
        dc_hits += int(abs(m.dc_gain - 1.0) <= 2 * m.dc_gain_std)
    rate = hits / (reps * lags.size)
    assert 0.85 <= rate <= 0.99, rate
    assert 0.85 <= dc_hits / reps <= 1.0, dc_hits


def test_time_responses_for_python_control():
    """Issue 17 item 4: step_response and predict as control.TimeResponseData."""
    import control

    t = record(120, 4)
    y = 1 - np.exp(-t) + 0.01 * np.random.default_rng(4).standard_normal(t.size)
    m = ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), orders=(1,), noise="white", baseline=None)
    tt = np.linspace(0.0, 8.0, 50)
    r = m.step_response(tt, as_control=True)
    assert isinstance(r, control.TimeResponseData)
    np.testing.assert_array_equal(r.time, tt)
    np.testing.assert_array_equal(r.outputs, m.step_response(tt))
    np.testing.assert_array_equal(r.inputs, np.ones(tt.size))
    u = ctkrs.PiecewiseConstant((1.0, 3.0), (2.0, -1.0), initial=0.0)
    p = m.predict(tt, u, as_control=True)
    np.testing.assert_array_equal(p.outputs, m.predict(tt, u))
    np.testing.assert_array_equal(p.inputs, u(tt))
    with pytest.raises(ctkrs.InputError, match="mean only"):
        m.predict(tt, std=True, as_control=True)
