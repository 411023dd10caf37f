"""The lag-grid path (method "grid", issue 14) through the Python layer: accuracy against the
noise-free response and the dense path, persistence, refusals and the responses it feeds."""

import warnings

import control
import numpy as np
import pytest

import ctkrs
from ctkrs import datasets

G0 = datasets.paper_system()


def simulate(t, u):
    """G0's noise-free response to a zero-order-hold input from rest (fine-grid ZOH simulation)."""
    fine = np.linspace(0.0, t.max(), 40001)
    _, yf = control.forced_response(G0, T=fine, U=u(fine))
    return np.interp(t, fine, yf)


@pytest.fixture(scope="module")
def prbs():
    rng = np.random.default_rng(11)
    t = np.sort(rng.uniform(0.0, 10.0, 5000))
    switch = np.arange(0.0, 10.0, 0.05)
    levels = rng.choice([0.0, 1.0], switch.size)
    levels[0], levels[1] = 0.0, 1.0
    u = ctkrs.PiecewiseConstant(switch[1:], levels[1:], initial=0.0)
    y0 = simulate(t, u)
    y = y0 + 0.02 * np.abs(y0).max() * rng.standard_normal(t.size)
    return t, y, y0, u


@pytest.fixture(scope="module")
def prbs_model(prbs):
    t, y, _, u = prbs
    return ctkrs.identify(t, y, u)


def test_auto_takes_the_grid_and_recovers_g0(prbs, prbs_model):
    t, _, y0, _ = prbs
    m = prbs_model
    assert m.method == "grid" and m.knots is not None and m.knots[0] == 0.0
    assert m.c.size == m.knots.size - 1
    assert ctkrs.fit_index(m.predict(t), y0) >= 99.0
    # 5000 samples: within 2 % (the 1 % of issue 14 is at 10^5 samples, benches/bench_grid.py)
    assert m.dc_gain == pytest.approx(float(control.dcgain(G0)), rel=0.02)
    # predictions for a fresh input (a staircase) against the simulation
    stairs = ctkrs.PiecewiseConstant([1.0, 3.0, 6.0], [1.0, -0.5, 0.7])
    tt = np.linspace(0.0, 10.0, 400)
    assert ctkrs.fit_index(m.predict(tt, stairs) - m.baseline, simulate(tt, stairs)) >= 98.0


def test_grid_matches_dense_on_the_multistep_scenario():
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0.0, 10.0, 600))
    u = ctkrs.PiecewiseConstant([0.5, 3.0, 5.5, 8.0], [1.25, -0.5, 0.75, 0.0])
    y0 = simulate(t, u)
    y = y0 + 0.02 * np.abs(y0).max() * rng.standard_normal(t.size)
    grid = ctkrs.identify(t, y, u, method="grid")
    dense = ctkrs.identify(t, y, u, method="dense", noise="white")
    fits = [ctkrs.fit_index(m.predict(t), y0) for m in (grid, dense)]
    assert abs(fits[0] - fits[1]) <= 0.3, fits
    assert grid.dc_gain == pytest.approx(dense.dc_gain, rel=0.005)
    # the two likelihoods are of the same model (the grid interpolates S): within a few nats
    assert abs(grid.neg_log_likelihood - dense.neg_log_likelihood) <= 4.0


def test_saved_grid_model_predicts_the_same(prbs, prbs_model, tmp_path):
    t, *_ = prbs
    prbs_model.save(tmp_path / "g.json")
    back = ctkrs.load(tmp_path / "g.json")
    np.testing.assert_array_equal(back.knots, prbs_model.knots)
    # the saved c re-derive the step-response posterior: round-off only
    pred = prbs_model.predict(t)
    np.testing.assert_allclose(back.predict(t), pred, rtol=0, atol=1e-9 * np.abs(pred).max())
    assert back.dc_gain == prbs_model.dc_gain
    assert back.to_dict() == prbs_model.to_dict()


def test_rational_model_of_a_grid_fit(prbs_model):
    rm = prbs_model.rational_model()
    assert np.all(np.linalg.eigvals(rm.ss.A).real < 0)
    assert rm.hinf_error < 0.02


def test_residuals_of_a_grid_fit_are_white_on_white_noise(prbs_model):
    w = prbs_model.residuals().whiteness
    assert w.tested and w.white, w.describe()


def test_grid_refusals(prbs, prbs_model):
    t, y, _, u = prbs
    # noise="ou" on the grid takes the stable spline (tests/test_miso_ou.py); the DC kernel is refused
    with pytest.raises(ctkrs.InputError, match="lag-grid path .* for this kernel.*use kernel 'ss'"):
        ctkrs.identify(t, y, u, method="grid", noise="ou", kernel="dc")
    with pytest.raises(ctkrs.InputError, match="per lag-grid knot"):
        prbs_model.coefficients("l1")
    with pytest.raises(ctkrs.InputError, match="needs a step or piecewise-constant input"):
        ctkrs.identify(t, y, ctkrs.Impulse(0.0, 1.0), method="grid")


def test_sampled_input_on_the_grid():
    """A logged input with its own timestamps (every 0.01 s, random levels) on 3000 random output times."""
    rng = np.random.default_rng(5)
    t_u = np.arange(0.0, 10.0001, 0.01)
    u_log = np.repeat(rng.normal(size=t_u.size // 10 + 1), 10)[: t_u.size]
    u_log[0] = 0.0
    u = ctkrs.Sampled(t_u, u_log)
    t = np.sort(rng.uniform(0.0, 10.0, 3000))
    y0 = simulate(t, u)
    y = y0 + 0.02 * np.abs(y0).max() * rng.standard_normal(t.size)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = ctkrs.identify(t, y, u)
    assert m.method == "grid"
    assert ctkrs.fit_index(m.predict(t), y0) >= 98.5
    assert m.dc_gain == pytest.approx(float(control.dcgain(G0)), rel=0.02)


def test_memory_is_checked_before_work(prbs, monkeypatch):
    from ctkrs import _validate

    t, y, _, u = prbs
    monkeypatch.setattr(_validate, "available_memory", lambda: 10**6)  # 1 MB left
    with pytest.raises(ctkrs.TooLargeError, match=r"need about .* GiB, but .* GiB are available"):
        ctkrs.identify(t, y, u)
    monkeypatch.setattr(_validate, "available_memory", lambda: None)  # unknown: no refusal
    assert ctkrs.identify(t[:400], y[:400], u, orders=(1,)).n_samples > 0


def _staircase_on_a_lattice():
    """721 samples every 0.01 s and 6 switches on the same lattice: 710 lag cells, more than the
    600 of the default exact grid, so the default grid is geometric there."""
    rng = np.random.default_rng(8)
    t = 0.01 * np.arange(721)
    u = ctkrs.PiecewiseConstant([0.1, 1.2, 2.5, 3.3, 5.0, 6.1], [1.0, -0.5, 0.8, 0.2, -1.0, 0.4], initial=0.0)
    y0 = simulate(t, u)
    return t, y0 + 0.02 * np.abs(y0).max() * rng.standard_normal(t.size), y0, u


def test_explicit_lattice_knots_match_the_dense_path():
    t, y, _, u = _staircase_on_a_lattice()
    knots = 0.01 * np.arange(711)  # every lag t_i - d_k is a knot: the grid is exact
    kw = dict(orders=(2,), noise="white", baseline=0.0)
    grid = ctkrs.identify(t, y, u, lag_grid={"knots": knots}, **kw)
    dense = ctkrs.identify(t, y, u, method="dense", **kw)
    default = ctkrs.identify(t, y, u, method="grid", **kw)
    assert grid.method == "grid"
    np.testing.assert_array_equal(grid.knots, knots)
    assert default.knots.size - 1 < 700  # geometric, not the lattice
    assert abs(grid.neg_log_likelihood - dense.neg_log_likelihood) <= 1e-4
    assert grid.dc_gain == pytest.approx(dense.dc_gain, rel=1e-4)
    # the default grid against the dense path on this record (measured: see README, the lag grid)
    assert abs(default.neg_log_likelihood - dense.neg_log_likelihood) <= 1.0
    assert default.dc_gain == pytest.approx(dense.dc_gain, rel=0.005)


def test_lag_grid_options_build_the_grid_asked_for():
    t, y, _, u = _staircase_on_a_lattice()
    m = ctkrs.identify(t, y, u, orders=(1,), lag_grid={"h0": 0.01, "uniform": 32, "ratio": 1.05, "horizon": 5.0})
    h = np.diff(m.knots)
    np.testing.assert_allclose(h[:32], 0.01, rtol=1e-12)
    np.testing.assert_allclose(h[33:-2] / h[32:-3], 1.05, rtol=1e-9)
    assert m.knots[-1] == 5.0 and m.knots[0] == 0.0
    # an object with the same attributes works as the dict does
    spec = type("Spec", (), {"h0": 0.01, "uniform": 32, "ratio": 1.05, "horizon": 5.0})()
    np.testing.assert_array_equal(ctkrs.identify(t, y, u, orders=(1,), lag_grid=spec).knots, m.knots)


def test_candidate_horizons_are_chosen_by_the_likelihood():
    t, y, _, u = _staircase_on_a_lattice()
    kw = dict(orders=(2,), noise="white")
    single = [ctkrs.identify(t, y, u, lag_grid={"horizon": h}, **kw) for h in (2.0, 7.1)]
    both = ctkrs.identify(t, y, u, lag_grid={"horizon": [2.0, 7.1]}, **kw)
    best = min(single, key=lambda m: m.neg_log_likelihood)
    assert both.neg_log_likelihood == best.neg_log_likelihood
    np.testing.assert_array_equal(both.knots, best.knots)


@pytest.mark.parametrize("spec, match", [
    ({"spacing": 0.1}, "unknown keys"),
    ({"knots": [0.0, 1.0], "h0": 0.1}, "knots alone"),
    ({"knots": [0.1, 1.0]}, "starting at 0"),
    ({"knots": [0.0, 1.0, 1.0]}, "strictly increasing"),
    ({"ratio": 0.9}, ">= 1"),
    ({"uniform": -1}, "non-negative integer"),
    ({"h0": 0.0}, "positive"),
    ({"horizon": [1.0, 2.0, 3.0, 4.0, 5.0]}, "1 to 4"),
    ("fine", "must be a dict"),
])
def test_bad_lag_grids_are_input_errors(spec, match):
    t, y, _, u = _staircase_on_a_lattice()
    with pytest.raises(ctkrs.InputError, match=match):
        ctkrs.identify(t, y, u, lag_grid=spec)


def test_lag_grid_needs_the_grid_method():
    t, y, _, u = _staircase_on_a_lattice()
    for method in ("dense", "structured"):
        with pytest.raises(ctkrs.InputError, match="lag_grid is for method 'grid'"):
            ctkrs.identify(t, y, u, method=method, lag_grid={"ratio": 1.02})
    # a grid of more than MAX_KNOTS intervals is refused by the core, with the reason
    with pytest.raises(ctkrs.InputError, match="more than 4000"):
        ctkrs.identify(t, y, u, lag_grid={"h0": 1e-5, "ratio": 1.0})


@pytest.mark.parametrize("kind", ["prbs", "multisine"])
def test_issue_14_acceptance_on_10_5_random_samples(kind):
    """Issue 14: G0 under a PRBS and under a multisine, 10^5 random non-uniform samples, 2 % noise,
    defaults (the offset estimated with g): FIT >= 99 % against the noise-free output, DC gain within
    1 %. Simulated exactly (ctkrs.simulate: state-space zero-order hold between events)."""
    from ctkrs.simulate import simulate as exact

    rng = np.random.default_rng(14)
    t = np.sort(rng.uniform(0.0, 10.0, 100_000))
    switch = np.arange(0.01, 10.0, 0.01)
    if kind == "prbs":
        levels = rng.choice([-1.0, 1.0], switch.size)
    else:
        f = np.array([0.1, 0.4, 1.1, 2.7])
        levels = np.sin(2 * np.pi * f[:, None] * switch[None, :] + rng.uniform(0, 2 * np.pi, (f.size, 1))).sum(0)
    u = ctkrs.PiecewiseConstant(switch, levels, initial=0.0)
    y0 = exact(G0, t, u)
    y = y0 + 0.02 * np.abs(y0).max() * rng.standard_normal(t.size)
    m = ctkrs.identify(t, y, u)
    assert m.method == "grid"
    assert ctkrs.fit_index(m.predict(t), y0) >= 99.0
    assert m.dc_gain == pytest.approx(40.0, rel=0.01)
