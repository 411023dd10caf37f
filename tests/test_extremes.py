"""Numerical and logical extremes (issue 7, item 3).

Magnitudes of 1e-12 and 1e12 in t and y (the model must be the same one up to
the scaling), the smallest record (n = 3), a constant output, every sample
before the input, a record too long for the dense path, and an optimiser
stopped before convergence.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest

import ctkrs
from ctkrs import _core
from ctkrs.model import KernelModel

IDENTIFY_MODULE = sys.modules["ctkrs.identify"]  # the module (ctkrs.identify is the function)


def identify(t, y, u=ctkrs.Step(), **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        warnings.simplefilter("ignore", ctkrs.ConvergenceWarning)
        return ctkrs.identify(t, y, u, **kw)


def record(n=100, seed=0):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 5.0, n))
    y = 2 * (1 - np.exp(-t / 0.5)) + 0.02 * rng.standard_normal(n)
    return t, y


def assert_finite_model(m):
    for name in ("lam", "beta", "tau", "neg_log_likelihood", "baseline", "dc_gain"):
        assert np.isfinite(getattr(m, name)), name
    assert np.all(np.isfinite(m.c)) and np.all(np.isfinite(m.y)) and np.all(np.isfinite(m.t))
    grid = np.linspace(m.t.min() - 1.0, m.t.max() + 5.0, 25)
    assert np.all(np.isfinite(m.predict(grid)))
    assert np.all(np.isfinite(m.impulse_response(grid)))
    assert np.all(np.isfinite(m.frequency_response(np.logspace(-3, 3, 13) * m.beta)))
    assert m.lam > 0 and m.beta > 0 and m.tau > 0


# ------------------------------------------------------------------ magnitudes


@pytest.fixture(scope="module")
def reference():
    t, y = record()
    return {m: identify(t, y, orders=(2,), method=m) for m in ("dense", "structured")}


@pytest.mark.parametrize("method", ["dense", "structured"])
@pytest.mark.parametrize("ts", [1e-12, 1.0, 1e12])
@pytest.mark.parametrize("ys", [1e-12, 1.0, 1e12])
def test_magnitudes_give_the_scaled_model(reference, method, ts, ys):
    """t -> ts t, y -> ys y: beta / ts, lam ys^2 / ts^2, tau ys^2, gains ys, the same FIT."""
    t, y = record()
    ref = reference[method]
    m = identify(ts * t, ys * y, ctkrs.Step(0.0, 1.0), orders=(2,), method=method)
    assert_finite_model(m)
    assert m.converged
    assert m.fit_percent == pytest.approx(ref.fit_percent, abs=1e-5)
    assert m.dc_gain == pytest.approx(ys * ref.dc_gain, rel=1e-5)
    assert m.beta * ts == pytest.approx(ref.beta, rel=1e-4)
    assert m.lam * ts**2 / ys**2 == pytest.approx(ref.lam, rel=1e-3)
    assert m.tau / ys**2 == pytest.approx(ref.tau, rel=1e-3)
    grid = np.linspace(0.0, 8.0, 30)
    np.testing.assert_allclose(m.predict(ts * grid) / ys, ref.predict(grid), rtol=1e-5, atol=1e-6)
    w = np.logspace(-2, 2, 9) * ref.beta
    np.testing.assert_allclose(m.frequency_response(w / ts) / ys, ref.frequency_response(w), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("method", ["dense", "structured"])
def test_epoch_timestamps_and_large_offsets(reference, method):
    """Unix time in ms (t ~ 1.7e12, 100 ms spacing) and an output offset of 1e6: the same model."""
    t, y = record()
    ref = reference[method]
    t0 = 1.7e12
    m = identify(t0 + 1e3 * t, 1e6 + y, ctkrs.Step(t0, 1.0), orders=(2,), method=method)
    assert_finite_model(m)
    assert m.baseline == pytest.approx(1e6 + ref.baseline, rel=1e-12)  # the offset estimated as on the reference
    assert m.dc_gain == pytest.approx(ref.dc_gain, rel=1e-5)
    assert m.beta * 1e3 == pytest.approx(ref.beta, rel=1e-4)
    grid = np.linspace(0.0, 8.0, 30)
    np.testing.assert_allclose(m.predict(t0 + 1e3 * grid) - 1e6, ref.predict(grid), rtol=1e-6, atol=1e-6)


@pytest.mark.xfail(
    strict=True,
    reason="LIMITATION: identify is not scale-free. y scaled by 1e-160 or 1e160 (Q = y'(O1+rho I)^-1 y "
    "under/overflows) and t scaled by 1e-200 or 1e200 (O1 ~ t^2) raise NumericalError/ConvergenceError although "
    "the problem is the same one up to scaling. Searching on an exactly (power-of-two) rescaled record was tried "
    "and is not enough: the model's own lam in the record's units, ~ (y / (u t))^2, is then out of the float "
    "range (~1e+-320 for y ~ 1e+-160, ~1e-+400 for t ~ 1e+-200), so KernelModel would have to carry its scales",
)
@pytest.mark.parametrize("ts,ys", [(1.0, 1e-160), (1.0, 1e160), (1e-200, 1.0), (1e200, 1.0)])
def test_far_magnitudes_are_still_the_scaled_model(reference, ts, ys):
    t, y = record()
    m = identify(ts * t, ys * y, ctkrs.Step(0.0, 1.0), orders=(2,), method="structured")
    assert m.dc_gain == pytest.approx(ys * reference["structured"].dc_gain, rel=1e-5)


# ------------------------------------------------------------------ smallest records


@pytest.mark.parametrize("kind", ["step", "impulse"])
def test_three_samples(kind):
    t = np.array([0.5, 1.0, 2.0])
    y = np.array([0.4, 0.65, 0.85]) if kind == "step" else np.array([0.6, 0.37, 0.14])
    u = ctkrs.Step(0.0, 1.0) if kind == "step" else ctkrs.Impulse(0.0, 1.0)
    d = identify(t, y, u, orders=(1, 2, 3), method="dense", baseline=None)
    s = identify(t, y, u, orders=(1, 2, 3), method="structured", baseline=None)
    for m in (d, s):
        assert m.n_samples == 3
        assert_finite_model(m)
        assert m.fit_percent > 0.0  # better than the mean of the three samples
    assert s.order == d.order
    assert s.beta == pytest.approx(d.beta, rel=1e-6)
    np.testing.assert_allclose(s.predict(t), d.predict(t), rtol=1e-6, atol=1e-9)


def test_three_samples_with_one_at_the_input_time_is_too_few():
    """Samples at or before the input time carry no information: [0, 1, 2] with a step at 0 leaves 2."""
    with pytest.raises(ctkrs.InputError, match=r"only 2 of 3 samples.*t = 0.*at least 3"):
        ctkrs.identify([0.0, 1.0, 2.0], [0.0, 0.6, 0.9], ctkrs.Step(0.0, 1.0))


# ------------------------------------------------------------------ constant output


@pytest.mark.parametrize("method", ["dense", "structured"])
@pytest.mark.parametrize("t", [np.linspace(-1.0, 5.0, 50), np.linspace(0.1, 5.0, 50)], ids=["pre", "nopre"])
def test_constant_output_is_a_clear_error(method, t):
    """Decision: y constant (zero after the automatic baseline) carries no information about g. The right
    answer is a ctkrs error that says so - not a NaN model, not a model of zero gain pretending to be fitted."""
    with pytest.raises(ctkrs.CtkrsError, match="constant") as err:
        ctkrs.identify(t, np.full(t.size, 3.0), ctkrs.Step(0.0, 2.0), orders=(1, 2), method=method)
    assert "nan" not in str(err.value).lower()


def test_constant_output_is_an_input_error():
    t = np.linspace(0.1, 5.0, 50)
    with pytest.raises(ctkrs.InputError, match="constant"):
        ctkrs.identify(t, np.full(t.size, 3.0), ctkrs.Step(0.0, 2.0), orders=(1,))


@pytest.mark.parametrize("method", ["dense", "structured"])
@pytest.mark.parametrize("baseline", [None, 1.0])
def test_constant_output_with_explicit_baseline_is_a_sane_model(method, baseline):
    """y = 3 against baseline 0 (or 1) after a step of 2 at t = 0: a fast system of DC gain (3 - b) / 2."""
    t = np.linspace(0.1, 5.0, 50)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)  # beta goes to its upper bound (instant response)
        m = ctkrs.identify(t, np.full(t.size, 3.0), ctkrs.Step(0.0, 2.0), orders=(1, 2), baseline=baseline, method=method)
    assert_finite_model(m)
    b = 0.0 if baseline is None else baseline
    assert m.dc_gain == pytest.approx((3.0 - b) / 2.0, rel=1e-6)
    np.testing.assert_allclose(m.predict(t), 3.0, rtol=1e-6)
    assert m.predict([-1.0])[0] == b  # before the step: the baseline exactly


def test_nearly_constant_output_gives_a_tiny_finite_model():
    rng = np.random.default_rng(0)
    t = np.linspace(0.05, 5.0, 60)
    m = identify(t, 5.0 + 1e-13 * rng.standard_normal(t.size), orders=(1,))
    assert_finite_model(m)
    assert abs(m.dc_gain) < 1e-11


# ------------------------------------------------------------------ samples before the input


@pytest.mark.parametrize(
    "u,needle",
    [
        (ctkrs.Step(2.5, 1.0), "t = 2.5"),
        (ctkrs.Impulse(7.25, 1.0), "t = 7.25"),
        (ctkrs.PiecewiseConstant([3.5, 4.0], [1.0, 2.0]), "t = 3.5"),
    ],
)
def test_all_samples_before_the_input_names_the_input_time(u, needle):
    t = np.linspace(0.0, 1.0, 20)
    with pytest.raises(ctkrs.InputError, match=r"only 0 of 20 samples") as err:
        ctkrs.identify(t, np.sin(t), u)
    assert needle in str(err.value)
    with pytest.raises(ctkrs.InputError, match=needle.replace(".", r"\.")):
        ctkrs.neg_log_likelihood(t, np.sin(t), u, order=1, lam=1.0, beta=1.0, tau=0.1)


# ------------------------------------------------------------------ too large for the dense path


def test_too_large_for_dense_names_structured():
    import time

    n = _core.DENSE_MAX_SAMPLES + 1
    t = np.linspace(0.001, 10.0, n)
    y = 1 - np.exp(-t)
    start = time.perf_counter()
    with pytest.raises(ctkrs.TooLargeError, match=r'method "structured"') as err:
        ctkrs.identify(t, y, ctkrs.Step(0, 1), method="dense")
    assert str(n) in str(err.value)
    with pytest.raises(ctkrs.TooLargeError, match=r'method "structured"'):
        ctkrs.neg_log_likelihood(t, y, ctkrs.Step(), order=1, lam=1.0, beta=1.0, tau=0.1, method="dense")
    assert time.perf_counter() - start < 5.0  # refused up front, before any O(n^2) allocation
    assert isinstance(err.value, ValueError)  # TooLargeError is an InputError


def test_too_large_multistep_advice_is_consistent():
    n = _core.DENSE_MAX_SAMPLES + 1
    t = np.linspace(0.001, 10.0, n)
    u = ctkrs.PiecewiseConstant([0.0, 5.0], [1.0, 2.0])
    try:
        with warnings.catch_warnings():
            # y = 1 - exp(-t) is not this input's response: the residuals are rightly not white,
            # noise="auto" takes the OU term for what the input does not explain, noise-free, with the
            # white noise on its lower bound, where the optimiser stops early (noise="ou" gives the same
            # model), and g, left with nothing to explain, may sit on its beta bound
            warnings.simplefilter("ignore", ctkrs.NoiseWarning)
            warnings.simplefilter("ignore", ctkrs.ConvergenceWarning)
            warnings.simplefilter("ignore", ctkrs.BoundWarning)
            m = ctkrs.identify(t, 1 - np.exp(-t), u, orders=(1,), method="auto")
        assert m.method == "grid"  # the lag grid takes step trains of any length
    except ctkrs.TooLargeError as e:
        msg = str(e)
        # The advice must not send the user to a method that refuses this input, nor back to "auto".
        with pytest.raises(ctkrs.InputError) as refused:
            ctkrs.identify(t, 1 - np.exp(-t), u, orders=(1,), method="structured")
        assert not isinstance(refused.value, ctkrs.TooLargeError)
        assert 'method "structured"' not in msg and '"auto"' not in msg, msg


# ------------------------------------------------------------------ non-convergence


@pytest.mark.parametrize("method", ["dense", "structured"])
def test_optimiser_stopped_early_is_flagged(method):
    t, y = record(80)
    spec = ("step", [0.0], [1.0])
    full = _core.fit(t, y, spec, [1, 2], method)
    short = _core.fit(t, y, spec, [1, 2], method, max_iter=1)
    assert all(o.converged for o in full.per_order)
    for o in short.per_order:
        assert o.converged is False
        assert o.iterations == 1
        assert np.isfinite(o.neg_log_likelihood) and np.isfinite(o.beta) and np.isfinite(o.r)
    # The best point found is returned: finite, within its box, and no better than the converged optimum.
    assert np.isfinite(short.neg_log_likelihood) and np.all(np.isfinite(short.c))
    lo, hi = short.beta_bounds
    assert lo <= short.beta <= hi
    assert short.neg_log_likelihood >= full.neg_log_likelihood - 1e-9 * abs(full.neg_log_likelihood)
    m = KernelModel._from_fit(short, input=ctkrs.Step(), baseline=0.0)
    assert m.converged is False
    assert "did not converge" in m.summary()
    assert_finite_model(m)


@pytest.fixture
def max_iter_one(monkeypatch):
    """identify() has no max_iter argument yet: inject max_iter=1 into its call of the core."""
    real = _core.fit

    def fit(*args, **kw):
        kw.setdefault("max_iter", 1)
        return real(*args, **kw)

    monkeypatch.setattr(IDENTIFY_MODULE._core, "fit", fit)


def test_identify_warns_and_flags_non_convergence(max_iter_one, tmp_path):
    t, y = record(80)
    with pytest.warns(ctkrs.ConvergenceWarning, match="did not converge"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ctkrs.BoundWarning)
            m = ctkrs.identify(t, y, ctkrs.Step(0, 1), orders=(1, 2))
    assert m.converged is False
    assert_finite_model(m)
    m.save(tmp_path / "m.json")
    back = ctkrs.load(tmp_path / "m.json")
    assert back.converged is False and back.to_dict() == m.to_dict()


def test_identify_exposes_max_iter():
    """Issue 7 item 3 wants non-convergence testable from Python: identify(..., max_iter=...)."""
    import inspect

    if "max_iter" not in inspect.signature(ctkrs.identify).parameters:
        pytest.xfail("MISSING: ctkrs.identify has no max_iter argument (only ctkrs._core.fit has)")
    t, y = record(80)
    with pytest.warns(ctkrs.ConvergenceWarning):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ctkrs.BoundWarning)
            m = ctkrs.identify(t, y, ctkrs.Step(0, 1), orders=(1,), max_iter=1)
    assert m.converged is False


def test_model_from_zero_iterations_saves(tmp_path):
    t, y = record(60)
    f = _core.fit(t, y, ("step", [0.0], [1.0]), [1], "structured", max_iter=0)
    m = KernelModel._from_fit(f, input=ctkrs.Step(), baseline=0.0)
    assert m.converged is False
    m.save(tmp_path / "m.json")
    assert ctkrs.load(tmp_path / "m.json").to_dict() == m.to_dict()
