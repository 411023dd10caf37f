"""The output offset estimated with g (baseline "auto", docs/method.md section 12): the likelihood
against numpy (the restricted likelihood of the contrasts for a flat prior, Sigma1 + v 1 1' with
samples at rest), its gradient against finite differences, the bias of the mean at rest that it
removes, and the calibration of its posterior std."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import ctkrs
from ctkrs import _core

STEP = ("step", [0.0], [1.0])


def _rho(o1: np.ndarray, r: float) -> float:
    """rho = r x the mean diagonal of O1 over 64 evenly spaced samples (the scale-free r)."""
    n = o1.shape[0]
    m = min(n, 64)
    return r * float(np.mean(np.diag(o1)[[j * (n - 1) // (m - 1) for j in range(m)]]))


def _record(seed: int, n_rest: int, n: int = 150):
    rng = np.random.default_rng(seed)
    t = np.sort(np.concatenate([-rng.uniform(0.0, 2.0, n_rest), rng.uniform(0.01, 8.0, n)]))
    y = 0.3 + np.where(t > 0, 1 - np.exp(-np.maximum(t, 0) / 2), 0.0) + 0.02 * rng.standard_normal(t.size)
    return t, y


@pytest.mark.parametrize("method", ["dense", "structured"])
@pytest.mark.parametrize("q", [1, 2, 3])
def test_flat_prior_is_the_restricted_likelihood_of_the_contrasts(method, q):
    """No sample at rest: l_p is (n - 1) + (n - 1) ln(Q' / (n - 1)) + log det(N' Sigma1 N) + ln n for
    N an orthonormal basis of the contrasts (N'1 = 0), y' = N'y, Q' = y' (N' Sigma1 N)^-1 y'."""
    t, y = _record(q, 0)
    beta, r = 0.7, 1e-3
    o1 = _core.cross_kernel(t, STEP, t, STEP, q, 1.0, beta)
    n = t.size
    s1 = o1 + _rho(o1, r) * np.eye(n)
    basis, _ = np.linalg.qr(np.ones((n, 1)), mode="complete")
    nn = basis[:, 1:]
    sc, yc = nn.T @ s1 @ nn, nn.T @ y
    quad = yc @ np.linalg.solve(sc, yc)
    ref = (n - 1) + (n - 1) * np.log(quad / (n - 1)) + np.linalg.slogdet(sc)[1] + np.log(n)
    got, _ = _core.profiled_cost(t, y, STEP, q, beta, r, method, offset=True)
    assert got == pytest.approx(ref, rel=1e-10)


@pytest.mark.parametrize("method", ["dense", "structured"])
@pytest.mark.parametrize("n_rest", [1, 25])
def test_samples_at_rest_give_the_offset_a_prior(method, n_rest):
    """y less the mean m of the samples at rest: y' ~ N(0, lam (Sigma1 + (rho / n0) 1 1'))."""
    t, y = _record(10 + n_rest, n_rest)
    q, beta, r = 2, 0.9, 3e-3
    rest = t <= 0
    post = ~rest
    tp = t[post]
    o1 = _core.cross_kernel(tp, STEP, tp, STEP, q, 1.0, beta)
    rho = _rho(o1, r)
    n = tp.size
    s = o1 + rho * np.eye(n) + rho / n_rest * np.ones((n, n))
    yy = y[post] - y[rest].mean()
    ref = n + n * np.log(yy @ np.linalg.solve(s, yy) / n) + np.linalg.slogdet(s)[1]
    got, _ = _core.profiled_cost(t, y - y[rest].mean(), STEP, q, beta, r, method, offset=True)
    assert got == pytest.approx(ref, rel=1e-10)


@pytest.mark.parametrize("method", ["dense", "structured", "grid"])
@pytest.mark.parametrize("n_rest", [0, 5])
def test_gradient_with_the_offset_against_finite_differences(method, n_rest):
    t, y = _record(3, n_rest, n=300)
    inp = ("step", [0.0, 3.0], [1.0, -0.6]) if method == "grid" else STEP
    q, beta, r = 2, 0.8, 1e-3
    f, (gb, gr) = _core.profiled_cost(t, y, inp, q, beta, r, method, offset=True)
    h = 1e-5

    def at(b, rr):
        return _core.profiled_cost(t, y, inp, q, b, rr, method, offset=True)[0]

    fb = (at(beta * np.exp(h), r) - at(beta * np.exp(-h), r)) / (2 * h)
    fr = (at(beta, r * np.exp(h)) - at(beta, r * np.exp(-h))) / (2 * h)
    assert gb == pytest.approx(fb, rel=1e-5, abs=1e-6 * abs(f))
    assert gr == pytest.approx(fr, rel=1e-5, abs=1e-6 * abs(f))


def _multisine(seed: int):
    """A first-order lag (DC gain 2) under a zero-mean multisine changing level every sample, one
    sample at rest, 1 % noise."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 20.0, 800)
    f = np.array([0.05, 0.2, 0.6, 1.3])
    lev = np.sin(2 * np.pi * f[:, None] * t[None, :] + rng.uniform(0, 2 * np.pi, (f.size, 1))).sum(0)
    u = ctkrs.PiecewiseConstant(t[1:], lev[1:], initial=0.0)
    d, du = (np.asarray(x, dtype=float) for x in u.components()[1:])
    y0 = np.array([np.sum(du[d < ti] * 2.0 * (1 - np.exp(-(ti - d[d < ti]) / 0.8))) for ti in t])
    return t, 5.0 + y0 + 0.01 * np.abs(y0).max() * rng.standard_normal(t.size), u


def test_the_mean_at_rest_biases_a_zero_mean_input_and_the_estimate_does_not():
    """The bias the estimate removes (benches/baseline_table.py has the wider table): with one sample
    at rest, "rest" puts its noise on every sample, and a zero-mean input explains it by the DC gain."""
    errs = {"auto": [], "rest": []}
    for seed in range(3):
        t, y, u = _multisine(seed)
        for b in errs:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ctkrs.NoiseWarning)
                m = ctkrs.identify(t, y, u, baseline=b)
            errs[b].append(abs(m.dc_gain / 2.0 - 1.0))
            if b == "auto":
                assert abs(m.baseline - 5.0) <= 3 * m.baseline_std
    assert max(errs["auto"]) < 0.01
    assert max(errs["rest"]) > 0.05


def test_the_offsets_posterior_std_covers_the_truth():
    """Over 60 step records with 3 samples at rest, the true offset lies within +-2 posterior std of
    the estimate at about the stated rate (95 %; the std is conditioned on the hyperparameters)."""
    inside = 0
    stds = []
    for seed in range(60):
        rng = np.random.default_rng(100 + seed)
        t = np.sort(np.concatenate([-rng.uniform(0.0, 1.0, 3), rng.uniform(0.01, 10.0, 200)]))
        y = 0.3 + np.where(t > 0, 1 - np.exp(-np.maximum(t, 0) / 2), 0.0) + 0.05 * rng.standard_normal(t.size)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ctkrs.NoiseWarning)
            m = ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), orders=(1, 2), noise="white")
        stds.append(m.baseline_std)
        inside += abs(m.baseline - 0.3) <= 2 * m.baseline_std
    assert 0.85 <= inside / 60 <= 1.0
    # sharper than the mean of the 3 samples at rest alone (0.05 / sqrt(3)): the response informs it
    assert np.median(stds) < 0.05 / np.sqrt(3)


def test_baseline_names_are_checked():
    t, y = _record(1, 5)
    with pytest.raises(ctkrs.InputError, match="'auto', 'rest', a number or None"):
        ctkrs.identify(t, y, ctkrs.Step(0, 1), baseline="mean")


def test_samples_at_rest_that_contradict_the_response_are_warned_about():
    """A log whose input's declared initial level is not the one the system rested at (1 here, it
    rested at 0): the response implies a level far from the samples at rest, and identify says so.
    The same log with the right initial level identifies without a warning (filterwarnings=error)."""
    rng = np.random.default_rng(4)
    t = np.sort(rng.uniform(-1.0, 10.0, 1500))
    sw = np.arange(0.0, 10.0, 0.05)
    lev = np.sin(2 * np.pi * 0.2 * sw) + 0.5 * np.sin(2 * np.pi * 0.9 * sw)
    right = ctkrs.PiecewiseConstant(sw, lev, initial=0.0)
    _, d, du = right.components()
    d, du = np.asarray(d), np.asarray(du)
    y = 5.0 + np.array([np.sum(du[d < ti] * 2.0 * (1 - np.exp(-(ti - d[d < ti]) / 0.7))) for ti in t])
    y = y + 0.01 * rng.standard_normal(t.size)
    m = ctkrs.identify(t, y, right, noise="white")
    assert abs(m.baseline - 5.0) <= 3 * m.baseline_std
    wrong = ctkrs.PiecewiseConstant(sw, lev, initial=1.0)
    with pytest.warns(ctkrs.InputWarning, match=r"the output level the response implies lies .* from the mean of the \d+ "
                      r"samples at rest .* times their noise std: the system was not at rest at the input's initial level"):
        warnings.simplefilter("ignore", ctkrs.NoiseWarning)  # the misfit also shows in the residuals
        ctkrs.identify(t, y, wrong, noise="white", initial_state="rest")
    # with the default initial_state="auto" the free-response channel takes up the wrong level's
    # response as well (DC 0.90 -> 1.79, truth 2; FIT 60 -> 99 %), and says the record does not start at rest
    with pytest.warns(ctkrs.InitialStateWarning, match="does not start at rest"):
        warnings.simplefilter("ignore", ctkrs.NoiseWarning)
        warnings.filterwarnings("ignore", "the output level the response implies")
        m = ctkrs.identify(t, y, wrong, noise="white")
    assert m.initial_response is not None and abs(m.dc_gain / 2.0 - 1.0) < 0.15


def test_the_rest_mean_variance_is_the_offsets_prior():
    """_core.rest_mean_variance (noise::offset_prior, the one owner of the formula): tau / n0 plus
    tau_ou sum_ij e^(-|t_i - t_j| / ell) / n0^2, in any order of the times; bad arguments refused."""
    rng = np.random.default_rng(12)
    t = rng.uniform(-3.0, 0.0, 25)
    tau, tau_ou, ell = 0.02, 0.5, 0.4
    e = np.exp(-np.abs(t[:, None] - t[None, :]) / ell).sum()
    assert _core.rest_mean_variance(t, tau, tau_ou, ell) == pytest.approx(tau / 25 + tau_ou * e / 625, rel=1e-13)
    assert _core.rest_mean_variance(t, tau, 0.0, 0.0) == pytest.approx(tau / 25, rel=1e-15)
    for bad in [(np.zeros(0), tau, 0.0, 0.0), (t, -1.0, 0.0, 0.0), (t, tau, 0.5, 0.0), (t, tau, -0.5, 1.0)]:
        with pytest.raises(ctkrs.InputError):
            _core.rest_mean_variance(*bad)
