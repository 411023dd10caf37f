"""Residual analysis and the noise model (issue 13): the binned Ljung-Box test against its
classical form and its calibration, the leave-one-out residuals and innovations against an
explicit numpy Gaussian-process reference, the NoiseWarning, and the residual figure."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from scipy import stats

import ctkrs
from ctkrs import _core
from ctkrs.datasets import paper_scenario, paper_system
from ctkrs.residuals import WHITENESS_LEVEL, whiteness

G0_STEP = ctkrs.Step(0.5, 1.25)


def ma_record(n: int, seed: int):
    """The paper's G0 step on n random times plus white noise smoothed by a 10-sample moving
    average, at 2 % of the peak output (the issue-13 benchmark recipe)."""
    t, _, y0 = paper_scenario(n, uniform=False, seed=seed, noise=0.0)
    rng = np.random.default_rng(seed + 1000)
    e = np.convolve(rng.standard_normal(n + 9), np.ones(10) / 10, mode="valid")
    return t, y0 + e * 0.02 * np.max(np.abs(y0)) / np.std(e), y0


def identify_quiet(*args, **kw):
    """identify with every warning recorded; returns (model, set of warning classes)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        m = ctkrs.identify(*args, **kw)
    return m, {w.category for w in caught}


# -- the whiteness test ---------------------------------------------------------------------


def _numpy_binned_correlation(t, a, b, spacing, lags):
    """The numpy version residuals.binned_correlation had before it moved to the core (one
    bincount per shift and sign), kept as the reference of its summation order."""
    n = t.size
    lo, hi = int(lags.min()), int(lags.max())
    sums, counts = np.zeros(lags.size), np.zeros(lags.size)
    index = {int(k): i for i, k in enumerate(lags)}
    slot = np.array([index.get(k, -1) for k in range(lo, hi + 1)])
    reach = (max(abs(lo), abs(hi)) + 0.5) * spacing
    span = int(np.max(np.searchsorted(t, t + reach, side="left") - np.arange(n))) if n else 0
    for s in range(0, max(span, 0) + 1):
        d = t[s:] - t[: n - s]
        for sign, (x, y) in ((1, (a[: n - s], b[s:])), (-1, (a[s:], b[: n - s]))):
            if s == 0 and sign == -1:
                continue
            k = np.rint(sign * d / spacing).astype(np.int64)
            ok = (k >= lo) & (k <= hi)
            if not ok.any():
                continue
            pos = slot[k[ok] - lo]
            keep = pos >= 0
            sums += np.bincount(pos[keep], weights=(x[ok] * y[ok])[keep], minlength=lags.size)
            counts += np.bincount(pos[keep], minlength=lags.size)
    return sums, counts


@pytest.mark.parametrize("seed", range(4))
def test_binned_correlation_pairs_by_brute_force_and_numpy(seed):
    """The core's binned correlation: every pair (i, j) enumerated, and the former numpy version
    to the bit (same summation order), on random times with repeats, lags of both signs and gaps."""
    from ctkrs.residuals import binned_correlation

    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 400))
    t = np.sort(np.round(rng.uniform(0.0, 30.0, n), 1))  # repeated times
    a, b = rng.standard_normal(n), rng.standard_normal(n)
    spacing = float(rng.uniform(0.05, 0.5))
    lags = np.array(sorted(rng.choice(np.arange(-12, 13), size=9, replace=False)))
    sums, counts = binned_correlation(t, a, b, spacing, lags)
    ref_s, ref_c = np.zeros(lags.size), np.zeros(lags.size)
    where = {int(k): p for p, k in enumerate(lags)}
    for i in range(n):
        for j in range(i, n):  # each pair once: (i, j) at lag rint(d / spacing), (j, i) at its negative
            d = t[j] - t[i]
            both = [(np.rint(d / spacing), a[i] * b[j])] + ([(np.rint(-d / spacing), a[j] * b[i])] if j > i else [])
            for k, x in both:
                p = where.get(int(k))
                if p is not None:
                    ref_s[p] += x
                    ref_c[p] += 1
    np.testing.assert_array_equal(counts, ref_c)
    np.testing.assert_allclose(sums, ref_s, rtol=1e-12, atol=1e-12 * n)
    np_s, np_c = _numpy_binned_correlation(t, a, b, spacing, lags)
    np.testing.assert_array_equal(counts, np_c)
    np.testing.assert_array_equal(sums, np_s)


def test_binned_correlation_refuses_bad_arguments():
    from ctkrs.residuals import binned_correlation

    t = np.array([0.0, 1.0, 2.0])
    with pytest.raises(ctkrs.InputError, match=r"t must be sorted: t\[2\] = 0.5 < t\[1\] = 1"):
        binned_correlation(np.array([0.0, 1.0, 0.5]), t, t, 0.1, np.array([1]))
    with pytest.raises(ctkrs.InputError, match="spacing must be finite and > 0"):
        binned_correlation(t, t, t, 0.0, np.array([1]))
    with pytest.raises(ctkrs.InputError, match="equal lengths"):
        binned_correlation(t, t[:2], t, 0.1, np.array([1]))
    with pytest.raises(ctkrs.InputError, match="lags is empty"):
        binned_correlation(t, t, t, 0.1, np.array([], dtype=int))


def test_binned_ljung_box_is_classical_on_uniform_samples():
    rng = np.random.default_rng(0)
    n = 600
    t = 0.1 * np.arange(n)
    z = rng.standard_normal(n) + 0.3 * np.r_[0.0, rng.standard_normal(n - 1)]
    w = whiteness(t, z)
    K = w.dof
    assert K == 25
    zc = z - z.mean()
    rho = np.array([np.dot(zc[:-k], zc[k:]) for k in range(1, K + 1)]) / np.dot(zc, zc)
    q_classical = n * (n + 2) * np.sum(rho**2 / (n - np.arange(1, K + 1)))
    assert w.statistic == pytest.approx(q_classical, rel=1e-12)
    assert w.p_value == pytest.approx(stats.chi2.sf(q_classical, K), rel=1e-10)
    np.testing.assert_array_equal(w.pairs, n - np.arange(1, K + 1))
    np.testing.assert_allclose(w.lags, 0.1 * np.arange(1, K + 1), rtol=1e-12)


def test_whiteness_calibrated_on_random_times():
    n, seeds = 800, 200
    p = np.empty(seeds)
    for s in range(seeds):
        rng = np.random.default_rng(100 + s)
        t = np.sort(rng.uniform(0.0, float(n), n))
        p[s] = whiteness(t, rng.standard_normal(n)).p_value
    rate = float(np.mean(p < WHITENESS_LEVEL))
    assert 0.0 <= rate <= 0.03
    # The p-values are uniform under whiteness: also at 10 %, and on average 1/2.
    assert 0.05 <= float(np.mean(p < 0.1)) <= 0.15
    assert abs(float(np.mean(p)) - 0.5) < 0.07


@pytest.mark.parametrize("uniform", [True, False])
def test_whiteness_rejects_ar1(uniform):
    rng = np.random.default_rng(7)
    n = 1000
    t = np.arange(n, dtype=float) if uniform else np.sort(rng.uniform(0.0, float(n), n))
    w = rng.standard_normal(n)
    z = np.empty(n)
    z[0] = w[0]
    for i in range(1, n):
        z[i] = 0.5 * z[i - 1] + w[i]
    res = whiteness(t, z)
    assert not res.white
    assert res.p_value < 1e-10
    if uniform:  # the lag-1 autocorrelation of an AR(1) is its coefficient
        assert res.acf[0] == pytest.approx(0.5, abs=4 / np.sqrt(n))


# -- leave-one-out residuals and innovations -------------------------------------------------


@pytest.fixture(scope="module")
def small_records():
    t, y, _ = paper_scenario(300, uniform=False, seed=3)
    tm, ym, _ = ma_record(300, seed=4)
    records = {"white": (t, y), "ou": (tm, ym)}
    return {k: (identify_quiet(*r, G0_STEP, noise=k, method="dense", orders=(2,))[0], r) for k, r in records.items()}


def explicit_sigma(m) -> np.ndarray:
    comps = m.input.components()
    sigma = _core.cross_kernel(m.t, comps, m.t, comps, m.order, m.lam, m.beta) + m.tau * np.eye(m.t.size)
    if m.noise == "ou":
        sigma += m.tau_ou * np.exp(-np.abs(m.t[:, None] - m.t[None, :]) / m.ell)
    return sigma


@pytest.mark.parametrize("noise", ["white", "ou"])
def test_loo_residuals_equal_explicit_gp_prediction(small_records, noise):
    m, _ = small_records[noise]
    assert m.method == "dense" and m.noise == noise
    if noise == "ou":
        assert m.tau_ou > 0 and m.ell > 0
    sigma = explicit_sigma(m)
    y = m.y
    n = y.size
    e = np.empty(n)
    for i in range(n):
        rest = np.arange(n) != i
        e[i] = y[i] - sigma[i, rest] @ np.linalg.solve(sigma[np.ix_(rest, rest)], y[rest])
    r = m.residuals()
    assert r.noise == noise
    np.testing.assert_allclose(r.e, e, rtol=1e-8, atol=1e-8 * np.max(np.abs(e)))
    z = np.linalg.solve(np.linalg.cholesky(sigma), y)
    np.testing.assert_allclose(r.z, z, rtol=1e-8, atol=1e-8 * np.max(np.abs(z)))


@pytest.mark.parametrize("noise", ["white", "ou"])
def test_loo_residuals_dense_equals_structured(small_records, noise):
    dense, (t, y) = small_records[noise]
    # The same hyperparameters on the O(n) sweep: the residuals agree to rounding.
    same = dataclasses.replace(dense, method="structured")
    for name in ("e", "z"):
        a, b = getattr(dense.residuals(), name), getattr(same.residuals(), name)
        assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(a))
    # identify on the structured path: the optimiser lands on the same optimum to its own
    # tolerance (hyperparameters ~1e-7 apart), so the residuals agree to about that.
    sm, _ = identify_quiet(t, y, G0_STEP, noise=noise, method="structured", orders=(2,))
    assert sm.method == "structured" and sm.noise == noise
    for name in ("e", "z"):
        a, b = getattr(dense.residuals(), name), getattr(sm.residuals(), name)
        assert np.max(np.abs(a - b)) <= 1e-5 * np.max(np.abs(a))


# -- the noise warning and the noise model ----------------------------------------------------


@pytest.fixture(scope="module")
def ma5000():
    return ma_record(5000, seed=11)


def test_noise_warning_fires_for_white_on_coloured_noise(ma5000):
    t, y, _ = ma5000
    m, cats = identify_quiet(t, y, G0_STEP, noise="white")
    assert ctkrs.NoiseWarning in cats
    w = m.residuals().whiteness
    assert not w.white and w.p_value < WHITENESS_LEVEL


def test_auto_picks_ou_on_coloured_noise(ma5000):
    t, y, y0 = ma5000
    m, _ = identify_quiet(t, y, G0_STEP, noise="auto")
    assert m.noise == "ou"
    assert m.tau_ou > 0 and m.ell > 0
    true_dc = float(paper_system().dcgain())
    assert abs(m.dc_gain - true_dc) <= 0.05 * true_dc
    # and the white model, fitted to the same record, is further off: the coloured noise biases it
    white, _ = identify_quiet(t, y, G0_STEP, noise="white")
    assert abs(m.dc_gain - true_dc) < abs(white.dc_gain - true_dc)


# -- the figure ---------------------------------------------------------------------------------


@pytest.mark.parametrize("piecewise", [False, True])
def test_residual_plot_axes(piecewise):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure

    import control

    rng = np.random.default_rng(5)
    t = np.sort(rng.uniform(0.0, 10.0, 300))
    u = ctkrs.PiecewiseConstant([0.5, 5.0], [1.25, 0.25]) if piecewise else G0_STEP
    fine = np.linspace(0.0, 10.0, 20001)
    y0 = np.interp(t, fine, control.forced_response(paper_system(), T=fine, U=u(fine) if piecewise else
                                                     np.where(fine >= 0.5, 1.25, 0.0)).outputs)
    y = y0 + 0.02 * np.max(np.abs(y0)) * rng.standard_normal(t.size)
    m, _ = identify_quiet(t, y, u, noise="white", orders=(2,))
    r = m.residuals()
    assert (r.xcorr is not None) == piecewise
    fig = r.plot()
    try:
        assert isinstance(fig, Figure)
        assert len(fig.axes) == (3 if piecewise else 2)
    finally:
        plt.close(fig)
