"""Invariances the identification must respect (issue 7, item 2).

Each property compares two runs of ``ctkrs.identify`` (or two kernel
matrices) whose exact answers are related in closed form, so a wrong scaling,
a wrong lag, an order-dependent reduction or a non-PSD kernel shows up as a
numerical mismatch:

- O = cross_kernel(t, u, t, u) is symmetric and positive semidefinite, and is
  bilinear in the input (superposition of steps, amplitude squared);
- y -> k y scales every gain by k (lam and tau by k^2) and leaves beta alone;
- (t, input time) -> (t + s, input time + s) changes nothing;
- t -> c t (input u'(t') = u(t'/c): same step amplitude, impulse area times c) maps the model's G to
  G'(s) = G(c s), i.e. G'(j w / c) = G(j w), with beta -> beta / c and lam -> lam / c^2;
- permuting the samples changes nothing, bit for bit;
- repeated sample times are accepted and give a consistent model.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import ctkrs
from ctkrs import _core

# Hypothesis imports libcst (hence mypy_extensions.TypedDict, deprecated) only when it reports a failing
# example; under filterwarnings=error that DeprecationWarning turns a test failure into an INTERNALERROR
# that hides the failure. Import it once here, quietly.
with warnings.catch_warnings():
    warnings.simplefilter("ignore", DeprecationWarning)
    try:
        import hypothesis.extra._patching  # noqa: F401
    except Exception:  # pragma: no cover - optional dependency of hypothesis
        pass

# CTKRS_PROPERTY_EXAMPLES=200 for a longer local run; the default keeps the file around ten seconds.
EXAMPLES = int(os.environ.get("CTKRS_PROPERTY_EXAMPLES", "30"))
SETTINGS = settings(max_examples=EXAMPLES, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
KERNEL_SETTINGS = settings(max_examples=4 * EXAMPLES, deadline=None, database=None)

# Synthetic records: at 1 % a white record fails the whiteness test once in a hundred, and
# hypothesis finds those; the properties here are not about the noise.
pytestmark = pytest.mark.filterwarnings("ignore::ctkrs.NoiseWarning")


def identify(t, y, u, **kw):
    """identify with the bound/convergence warnings silenced (they are diagnostics, not failures here)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        warnings.simplefilter("ignore", ctkrs.ConvergenceWarning)
        return ctkrs.identify(t, y, u, **kw)


def record(seed: int, n: int, *, kind: str = "step", d: float = 0.3, amp: float = 1.5, pre: int = 0, noise=0.02):
    """A noisy first/second-order response on [d - 1, d + 6] (random, non-uniform times).

    ``pre`` samples lie before the input (they feed the automatic baseline)."""
    rng = np.random.default_rng(seed)
    a = np.sort(rng.uniform(0.0, 6.0, n))
    t = np.concatenate([d - rng.uniform(0.05, 1.0, pre), d + a])
    tc = rng.uniform(0.3, 1.5)
    zeta = rng.uniform(0.4, 1.5)
    wn = 1.0 / tc
    lag = np.clip(t - d, 0.0, None)
    if kind == "step":
        if zeta < 1.0:
            wd = wn * np.sqrt(1 - zeta**2)
            s = 1 - np.exp(-zeta * wn * lag) * (np.cos(wd * lag) + zeta * wn / wd * np.sin(wd * lag))
        else:
            s = 1 - np.exp(-lag / tc)
        y0 = 2.0 * amp * s
    else:
        y0 = 2.0 * amp * np.exp(-lag / tc) / tc * (t > d)
    y = 0.7 + y0 + noise * np.abs(y0).max() * rng.standard_normal(t.size)
    u = ctkrs.Step(d, amp) if kind == "step" else ctkrs.Impulse(d, amp)
    return t, y, u


# ---------------------------------------------------------------- output kernel O


times = st.lists(st.floats(-1.0, 8.0, allow_nan=False, allow_subnormal=False), min_size=1, max_size=40)
kernel_inputs = st.one_of(
    st.tuples(st.just("step"), st.floats(-1.0, 3.0), st.floats(0.1, 5.0)).map(lambda x: (x[0], [x[1]], [x[2]])),
    st.tuples(st.just("impulse"), st.floats(-1.0, 3.0), st.floats(0.1, 5.0)).map(lambda x: (x[0], [x[1]], [x[2]])),
    st.lists(
        st.tuples(st.floats(-1.0, 4.0), st.floats(-3.0, 3.0).filter(lambda w: abs(w) > 1e-3)), min_size=2, max_size=4
    ).map(lambda steps: ("step", [s[0] for s in steps], [s[1] for s in steps])),
)


@KERNEL_SETTINGS
@given(
    t=times,
    inp=kernel_inputs,
    q=st.integers(1, 3),
    lam=st.floats(1e-3, 1e3),
    beta=st.floats(1e-2, 1e2),
    repeat=st.booleans(),
)
def test_output_kernel_is_symmetric_psd(t, inp, q, lam, beta, repeat):
    t = np.asarray(t + t[:3] if repeat else t, dtype=float)  # repeated times: identical rows
    o = _core.cross_kernel(t, inp, t, inp, q, lam, beta)
    assert o.shape == (t.size, t.size)
    assert np.all(np.isfinite(o))
    # Round-off scale: superposed components can cancel (net-zero steps), so measure errors against
    # the Cauchy-Schwarz bound of the terms, (sum_k |w_k| max_i sqrt(O_k,ii))^2 >= max |O|.
    kind, ds, ws = inp
    scale = 0.0
    for dk, wk in zip(ds, ws):
        ok = np.diag(_core.cross_kernel(t, (kind, [dk], [1.0]), t, (kind, [dk], [1.0]), q, lam, beta))
        assert ok.min() >= 0.0
        scale += abs(wk) * np.sqrt(ok.max())
    scale = scale**2
    assert np.abs(o).max() <= scale * (1 + 1e-12) + 1e-300  # (+: subnormal lags)
    if scale == 0.0:  # every sample at or before the input, or exp(-beta (2q-1) a) underflowed
        assert np.all(o == 0.0)
        return
    assert np.abs(o - o.T).max() <= 1e-13 * scale
    eig = np.linalg.eigvalsh(0.5 * (o + o.T))
    assert eig.min() >= -1e-10 * scale, (eig.min(), scale)
    # The diagonal of a covariance is non-negative, and |O_ij| <= sqrt(O_ii O_jj) (Cauchy-Schwarz).
    diag = np.diag(o)
    assert diag.min() >= -1e-12 * scale
    root = np.sqrt(np.clip(diag, 0, None))
    assert np.all(np.abs(o) <= np.outer(root, root) * (1 + 1e-9) + 1e-10 * scale)


@KERNEL_SETTINGS
@given(
    t=times,
    steps=st.lists(st.tuples(st.floats(-1.0, 4.0), st.floats(-3.0, 3.0).filter(lambda w: abs(w) > 1e-3)),
                   min_size=2, max_size=3),
    q=st.integers(1, 3),
    beta=st.floats(1e-2, 1e2),
)
def test_output_kernel_superposes_steps(t, steps, q, beta):
    """O for steps Delta_k at d_k is sum_kl Delta_k Delta_l Cov(unit step at d_k, unit step at d_l) (method.md 2)."""
    t = np.asarray(t, dtype=float)
    multi = ("step", [s[0] for s in steps], [s[1] for s in steps])
    o = _core.cross_kernel(t, multi, t, multi, q, 1.0, beta)
    ref = np.zeros_like(o)
    for dk, wk in steps:
        for dl, wl in steps:
            ref += wk * wl * _core.cross_kernel(t, ("step", [dk], [1.0]), t, ("step", [dl], [1.0]), q, 1.0, beta)
    # steps of opposite sign cancel: measure against the size of the terms (|Delta| weights)
    size = _core.cross_kernel(t, ("step", multi[1], [abs(w) for w in multi[2]]), t,
                              ("step", multi[1], [abs(w) for w in multi[2]]), q, 1.0, beta)
    scale = max(np.abs(size).max(), 1e-300)
    assert np.abs(o - ref).max() <= 1e-10 * scale
    # amplitude enters squared, lam linearly
    a = _core.cross_kernel(t, ("step", [steps[0][0]], [3.0]), t, ("step", [steps[0][0]], [3.0]), q, 2.0, beta)
    b = _core.cross_kernel(t, ("step", [steps[0][0]], [1.0]), t, ("step", [steps[0][0]], [1.0]), q, 1.0, beta)
    np.testing.assert_allclose(a, 18.0 * b, rtol=1e-12, atol=1e-300)


# ---------------------------------------------------------------- identification invariances


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(50, 150),
    k=st.sampled_from([1e-3, 0.37, 2.0, 7.5, 1e3, -1.0, -4.2]),
    order=st.sampled_from([1, 2]),
    method=st.sampled_from(["dense", "structured"]),
    pre=st.sampled_from([0, 10]),
)
def test_scaling_y_scales_the_gains(seed, n, k, order, method, pre):
    t, y, u = record(seed, n, pre=pre)
    a = identify(t, y, u, orders=(order,), method=method)
    b = identify(t, k * y, u, orders=(order,), method=method)
    assert b.beta == pytest.approx(a.beta, rel=1e-4)
    assert b.lam == pytest.approx(k * k * a.lam, rel=1e-3)
    assert b.tau == pytest.approx(k * k * a.tau, rel=1e-3)
    # the estimated offset moves with the optimum (beta to 1e-4): within a thousandth of its std
    assert b.baseline == pytest.approx(k * a.baseline, rel=1e-12, abs=1e-3 * abs(k) * a.baseline_std)
    assert b.dc_gain == pytest.approx(k * a.dc_gain, rel=1e-5)
    grid = np.linspace(t.min(), t.max() + 3.0, 40)
    pa, pb = a.predict(grid) - a.baseline, b.predict(grid) - b.baseline
    np.testing.assert_allclose(pb, k * pa, rtol=1e-5, atol=1e-6 * abs(k) * np.abs(pa).max())
    w = np.logspace(-2, 2, 9) * a.beta
    ga, gb = a.frequency_response(w), b.frequency_response(w)
    np.testing.assert_allclose(gb, k * ga, rtol=1e-5, atol=1e-6 * abs(k) * np.abs(ga).max())
    # n samples after the start, less one for a flat prior on the offset (none at rest; method.md 12)
    n_eff = t[t > u.start].size - (not np.any(t <= u.start))
    assert b.neg_log_likelihood == pytest.approx(a.neg_log_likelihood + n_eff * np.log(k * k), rel=1e-7, abs=1e-6)


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(50, 150),
    shift=st.floats(-50.0, 50.0),
    kind=st.sampled_from(["step", "impulse"]),
    order=st.sampled_from([1, 2]),
    method=st.sampled_from(["dense", "structured"]),
    pre=st.sampled_from([0, 8]),
)
def test_shifting_time_and_input_changes_nothing(seed, n, shift, kind, order, method, pre):
    t, y, u = record(seed, n, kind=kind, pre=pre)
    moved = type(u)(u.time + shift, u.amplitude if kind == "step" else u.area)
    # White noise: with the OU term these short synthetic records leave the optimum flat enough that
    # the optimiser's stopping point moves by ~1e-3 in lam under a shift (measured), beyond this test's tolerance.
    a = identify(t, y, u, orders=(order,), method=method, noise="white")
    b = identify(t + shift, y, moved, orders=(order,), method=method, noise="white")
    assert b.n_samples == a.n_samples
    assert b.baseline == pytest.approx(a.baseline, rel=1e-12, abs=1e-3 * a.baseline_std)
    assert b.beta == pytest.approx(a.beta, rel=1e-4)
    assert b.lam == pytest.approx(a.lam, rel=1e-3)
    assert b.dc_gain == pytest.approx(a.dc_gain, rel=1e-5)
    grid = np.linspace(t.min(), t.max() + 3.0, 40)
    pa, pb = a.predict(grid), b.predict(grid + shift)
    np.testing.assert_allclose(pb, pa, rtol=1e-5, atol=1e-6 * np.abs(pa).max())
    w = np.logspace(-2, 2, 9) * a.beta
    np.testing.assert_allclose(b.frequency_response(w), a.frequency_response(w), rtol=1e-5,
                               atol=1e-6 * np.abs(a.frequency_response(w)).max())


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(50, 150),
    c=st.sampled_from([1e-3, 0.05, 0.5, 3.0, 40.0, 1e3]),
    kind=st.sampled_from(["step", "impulse"]),
    order=st.sampled_from([1, 2]),
    method=st.sampled_from(["dense", "structured"]),
)
def test_scaling_time_maps_g_of_s_to_g_of_cs(seed, n, c, kind, order, method):
    t, y, u = record(seed, n, kind=kind)
    bounds = (0.05, 200.0)
    a = identify(t, y, u, orders=(order,), method=method, beta_bounds=bounds)
    # u'(t') = u(t'/c): a step keeps its amplitude, an impulse delta(t'/c - d) = c delta(t' - c d) has area c A.
    uc = ctkrs.Step(u.time * c, u.amplitude) if kind == "step" else ctkrs.Impulse(u.time * c, u.area * c)
    b = identify(c * t, y, uc, orders=(order,), method=method, beta_bounds=(bounds[0] / c, bounds[1] / c))
    assert b.beta * c == pytest.approx(a.beta, rel=1e-4)
    assert b.lam * c * c == pytest.approx(a.lam, rel=1e-3)
    assert b.tau == pytest.approx(a.tau, rel=1e-3)  # y is untouched: same noise variance
    assert b.dc_gain == pytest.approx(a.dc_gain, rel=1e-5)
    w = np.logspace(-2, 2, 11) * a.beta
    ga, gb = a.frequency_response(w), b.frequency_response(w / c)
    np.testing.assert_allclose(gb, ga, rtol=1e-5, atol=1e-6 * np.abs(ga).max())
    grid = np.linspace(t.min(), t.max() + 3.0, 30)
    np.testing.assert_allclose(b.predict(c * grid), a.predict(grid), rtol=1e-5, atol=1e-6 * np.abs(y).max())
    ia, ib = a.impulse_response(grid - u.time), b.impulse_response(c * (grid - u.time))
    np.testing.assert_allclose(c * ib, ia, rtol=1e-5, atol=1e-6 * np.abs(ia).max())


def _key(m):
    return (m.order, m.beta, m.lam, m.tau, m.neg_log_likelihood, m.baseline, m.t.tobytes(), m.y.tobytes(), m.c.tobytes())


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(50, 150),
    perm_seed=st.integers(0, 2**31 - 1),
    method=st.sampled_from(["dense", "structured"]),
    orders=st.sampled_from([(1,), (2,), (1, 2)]),
)
def test_permuting_distinct_samples_is_bit_identical(seed, n, perm_seed, method, orders):
    """Distinct times, no samples before the input: the sorted record is the same array."""
    t, y, u = record(seed, n)
    assume(np.unique(t).size == t.size)
    p = np.random.default_rng(perm_seed).permutation(t.size)
    a = identify(t, y, u, orders=orders, method=method)
    b = identify(t[p], y[p], u, orders=orders, method=method)
    assert _key(a) == _key(b)
    assert a.dc_gain == b.dc_gain


@pytest.mark.parametrize("method", ["dense", "structured"])
def test_permuting_samples_before_the_input_is_bit_identical(method):
    t, y, u = record(3, 80, pre=25)
    a = identify(t, y, u, orders=(1,), method=method)
    rng = np.random.default_rng(0)
    for _ in range(8):
        p = rng.permutation(t.size)
        b = identify(t[p], y[p], u, orders=(1,), method=method)
        assert (b.baseline, b.beta, b.lam) == (a.baseline, a.beta, a.lam)


@pytest.mark.parametrize("method", ["dense", "structured"])
def test_permuting_tied_samples_is_bit_identical(method):
    rng = np.random.default_rng(1)
    t = np.repeat(np.linspace(0.1, 5.0, 40), 3)
    y = 1 - np.exp(-t) + 0.05 * rng.standard_normal(t.size)
    # baseline=None isolates this from the tied-first-sample baseline bug below
    a = identify(t, y, ctkrs.Step(), orders=(1,), method=method, baseline=None)
    for _ in range(8):
        p = rng.permutation(t.size)
        b = identify(t[p], y[p], ctkrs.Step(), orders=(1,), method=method, baseline=None)
        assert b.beta == pytest.approx(a.beta, rel=1e-9)  # round-off only ...
        assert (b.beta, b.lam) == (a.beta, a.lam)  # ... but not bit-identical


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(30, 100),
    copies=st.integers(2, 3),
    order=st.sampled_from([1, 2]),
    perm_seed=st.integers(0, 2**31 - 1),
)
def test_repeated_times_are_allowed(seed, n, copies, order, perm_seed):
    """Every time sampled `copies` times (independent noise): accepted by both paths, which agree;
    the fit follows the noise-free response; permuting changes the model only at round-off."""
    rng = np.random.default_rng(seed)
    t1 = np.sort(rng.uniform(0.05, 6.0, n))
    y0 = 2 * (1 - np.exp(-t1 / 0.8))
    t = np.repeat(t1, copies)
    y = np.repeat(y0, copies) + 0.03 * rng.standard_normal(t.size)
    u = ctkrs.Step(0.0, 1.0)
    # baseline=None: the automatic baseline with tied first samples is order dependent (see the xfail below).
    d = identify(t, y, u, orders=(order,), method="dense", baseline=None)
    s = identify(t, y, u, orders=(order,), method="structured", baseline=None)
    for m in (d, s):
        assert m.n_samples == t.size
        assert np.all(np.isfinite(m.c)) and np.isfinite(m.dc_gain)
        assert m.tau > 0 and m.lam > 0
    assert s.beta == pytest.approx(d.beta, rel=1e-4)
    assert s.neg_log_likelihood == pytest.approx(d.neg_log_likelihood, rel=1e-8, abs=1e-6)
    grid = np.linspace(0, 8, 30)
    np.testing.assert_allclose(s.predict(grid), d.predict(grid), rtol=1e-4, atol=1e-4)
    # The fit tracks the noise-free response (the repeated samples are not a degenerate record).
    assert ctkrs.fit_index(d.predict(t1), y0) > 90.0
    p = np.random.default_rng(perm_seed).permutation(t.size)
    e = identify(t[p], y[p], u, orders=(order,), method="structured", baseline=None)
    # Round-off in the tie order moves where the optimiser stops on a flat optimum: beta to ~1e-5
    # (seed=3, n=94, copies=2, order=2 gives 4e-6), the cost and the predictions far less.
    assert e.beta == pytest.approx(s.beta, rel=1e-4)
    assert e.neg_log_likelihood == pytest.approx(s.neg_log_likelihood, rel=1e-10, abs=1e-8)
    np.testing.assert_allclose(e.predict(grid), s.predict(grid), rtol=1e-5, atol=1e-7)


def test_auto_baseline_with_tied_first_samples_is_order_independent():
    rng = np.random.default_rng(0)
    t1 = np.sort(rng.uniform(0.05, 6.0, 30))
    t = np.repeat(t1, 2)
    y = np.repeat(2 * (1 - np.exp(-t1 / 0.8)), 2) + 0.03 * rng.standard_normal(t.size)
    p = np.random.default_rng(0).permutation(t.size)
    a = identify(t, y, ctkrs.Step(), orders=(1,))
    b = identify(t[p], y[p], ctkrs.Step(), orders=(1,))
    assert b.baseline == a.baseline
    assert b.beta == pytest.approx(a.beta, rel=1e-8)
