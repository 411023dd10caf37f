"""ctkrs.compare (issue 17, features 1 and 4): the exact LTI simulation at any sample times, the FIT
per model in MATLAB compare's convention, python-control systems beside a KernelModel, the
figure, and model.frd."""

from __future__ import annotations

import warnings

import control
import numpy as np
import pytest

import ctkrs
from ctkrs import datasets
from ctkrs.simulate import simulate


def _first_order(t, u, tau=1.0, k=1.0):
    """k / (tau s + 1) driven by the steps of u from rest, closed form (0 at each switch instant)."""
    return sum(d * k * np.where(t > s, 1.0 - np.exp(-(t - s) / tau), 0.0) for s, d in u.steps())


def test_simulate_non_uniform_times_against_the_closed_form():
    rng = np.random.default_rng(0)
    t = rng.uniform(-1.0, 12.0, 400)  # unsorted, random spacing, samples before the input too
    u = ctkrs.PiecewiseConstant([0.3, 2.0, 6.5], [1.0, -2.0, 0.5], initial=0.0)
    got = simulate(control.tf([3.0], [2.0, 1.0]), t, u)
    np.testing.assert_allclose(got, _first_order(t, u, tau=2.0, k=3.0), atol=1e-12)
    # a direct feedthrough: (s + 2) / (s + 1) = 1 + 1 / (s + 1); a sample at a switch sees the old level
    t2 = np.array([0.0, 0.3, 0.5, 2.0, 4.0])
    u2 = ctkrs.Step(0.3, 2.0)
    want = np.where(t2 > 0.3, 2.0 * (1.0 + 1.0 - np.exp(-(t2 - 0.3))), 0.0)
    np.testing.assert_allclose(simulate(control.tf([1.0, 2.0], [1.0, 1.0]), t2, u2), want, atol=1e-12)


def test_simulate_uniform_grid_against_a_zoh_discretisation():
    """Switches on the sample grid: python-control's exact ZOH discretisation gives the same output."""
    sys = control.tf([1.0, 0.5], [1.0, 1.2, 2.0, 0.7])  # third order, strictly proper
    ts = 0.1
    t = np.arange(0.0, 30.0, ts)
    levels = np.repeat(np.random.default_rng(1).uniform(-1, 1, 30), 10)
    u = ctkrs.PiecewiseConstant(t[::10], levels[::10], initial=0.0)
    _, want = control.forced_response(control.c2d(sys, ts, "zoh"), T=t, U=u(t))
    np.testing.assert_allclose(simulate(sys, t, u), want, atol=1e-10)


def test_simulate_impulse_train():
    t = np.linspace(0.0, 6.0, 61)
    u = ctkrs.Impulse(1.0, 2.5)
    np.testing.assert_allclose(simulate(control.tf([1.0], [1.0, 1.0]), t, u),
                               np.where(t >= 1.0, 2.5 * np.exp(-(t - 1.0)), 0.0), atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_simulate_modal_path_equals_the_matrix_exponential(seed, monkeypatch):
    """The modal recursion (well-conditioned eigenvectors) against one matrix exponential per gap,
    on random stable systems up to order 6 (real poles and resonant pairs, proper numerators) and
    every input kind, unsorted times before and after the input."""
    import ctkrs.simulate as sim

    rng = np.random.default_rng(seed)
    poles: list[complex] = []
    order = int(rng.integers(1, 7))
    while len(poles) < order:
        if order - len(poles) >= 2 and rng.random() < 0.5:
            wn, z = np.exp(rng.uniform(-2, 2)), rng.uniform(0.05, 0.9)
            poles += [complex(-z * wn, wn * np.sqrt(1 - z * z)), complex(-z * wn, -wn * np.sqrt(1 - z * z))]
        else:
            poles.append(-np.exp(rng.uniform(-2, 2)))
    sys = control.tf(rng.standard_normal(int(rng.integers(1, order + 2))), np.real(np.poly(poles)))
    t = rng.uniform(-1.0, 30.0, 1500)
    u = [ctkrs.Step(1.0, 2.0), ctkrs.Impulse(2.0, 1.5),
         ctkrs.PiecewiseConstant(np.sort(rng.uniform(0.0, 25.0, 6)), rng.standard_normal(6), initial=0.0)][seed % 3]
    ss = control.ss(sys)
    assert sim._modal(*(np.asarray(x, dtype=float) for x in (ss.A, ss.B, ss.C))) is not None
    fast = simulate(sys, t, u)
    monkeypatch.setattr(sim, "_MODAL_COND", 0.0)  # every system takes the matrix exponential
    ref = simulate(sys, t, u)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-11 * np.max(np.abs(ref)))


def test_simulate_repeated_pole_takes_the_matrix_exponential():
    """1 / (s + 1)^3 in companion form is defective: no modal path, and the closed form holds."""
    import ctkrs.simulate as sim

    sys = control.tf([1.0], [1.0, 3.0, 3.0, 1.0])
    ss = control.ss(sys)
    assert sim._modal(*(np.asarray(x, dtype=float) for x in (ss.A, ss.B, ss.C))) is None
    t = np.linspace(0.0, 10.0, 101)
    a = t - 0.5
    want = np.where(a > 0, 1.0 - np.exp(-a) * (1.0 + a + a * a / 2.0), 0.0)
    np.testing.assert_allclose(simulate(sys, t, ctkrs.Step(0.5, 1.0)), want, atol=1e-12)


def test_compare_on_the_identification_record_is_fit_percent():
    """A KernelModel on its own record: compare's FIT is model.fit_percent (predict vs fitted), with
    the offset estimated ("auto", the model starts from its own baseline) and with the mean at rest
    ("rest"). An explicit baseline="rest" re-bases the "auto" model on the data's level at rest, as
    it does every model on a record it was not identified on."""
    rng = np.random.default_rng(2)
    t = np.sort(rng.uniform(-2.0, 10.0, 300))
    u = ctkrs.Step(0.5, 1.0)
    y = 0.7 + _first_order(t, u) + 0.01 * rng.standard_normal(t.size)
    m = ctkrs.identify(t, y, u, noise="white", baseline="rest")
    c = ctkrs.compare((t, y, u), m)
    assert c.fit[0] == pytest.approx(m.fit_percent, abs=1e-9)
    assert c.baseline == m.baseline == c.baselines[0] and c.names == (f"ctkrs (q = {m.order})",)
    ma = ctkrs.identify(t, y, u, noise="white")
    shuffled = rng.permutation(t.size)  # the same samples in another order are the same record
    ca = ctkrs.compare((t[shuffled], y[shuffled], u), ma, control.tf([1.0], [1.0, 1.0]))
    assert ca.fit[0] == pytest.approx(ma.fit_percent, abs=1e-9)
    assert ca.baselines == (ma.baseline, c.baseline) and ca.baseline == c.baseline and ma.baseline != m.baseline
    rest = ctkrs.compare((t, y, u), ma, baseline="rest")
    assert rest.baselines == (c.baseline,)
    np.testing.assert_allclose(rest.predictions[0], ma.predict(t) - ma.baseline + c.baseline, rtol=1e-15)
    assert rest.fit[0] == pytest.approx(ctkrs.fit_index(rest.predictions[0], y), abs=1e-12)
    assert rest.fit[0] != pytest.approx(ma.fit_percent, abs=1e-6)  # the two levels differ: so do the FITs
    # one sample changed: not the identification record any more, the data's level at rest again
    y2 = y.copy()
    y2[-1] += 0.05
    assert ctkrs.compare((t, y2, u), ma).baselines == (c.baseline,)


def test_compare_tclab_is_the_model_fit():
    """Issue 25: compare on the TCLab identification record printed 97.19 % for the model whose
    fit_percent is 97.53 % (the mean at rest, 23.48 degC, against the estimated baseline, 23.38)."""
    rec = datasets.tclab_step()
    m = ctkrs.identify(rec.t, rec.y, rec.input)
    c = ctkrs.compare(rec, m)
    assert c.fit[0] == pytest.approx(m.fit_percent, abs=1e-9)
    assert c.baselines == (m.baseline,) and c.baseline == float(np.mean(rec.y[rec.t <= rec.input.start]))
    assert c.to_dict()["baselines"] == {c.names[0]: m.baseline}
    # the figures the README quotes: from the mean at rest instead, the FIT it printed before
    rest = ctkrs.compare(rec, m, baseline="rest")
    assert rest.baselines == (c.baseline,) and round(c.baseline, 2) == 23.48 and round(m.baseline, 2) == 23.38
    assert round(rest.fit[0], 2) == 97.19 and round(c.fit[0], 2) == 97.53
    assert c.plot().axes[0].get_legend().get_texts()[1].get_text() == f"{c.names[0]}: FIT {m.fit_percent:.2f} %"


def test_compare_daisy_ctkrs_beside_a_two_pole_model():
    """Acceptance: DaISy, ctkrs (fit on t <= 1000 s) beside a 2-pole model of python-control fitted
    by least squares on the same samples (a tfest-style parametric fit), one figure. Each FIT is
    checked against fit_index of an independent prediction: the KernelModel's predict and a ZOH
    discretisation of the 2-pole model (the record is sampled every 2 s, switches on samples)."""
    from matplotlib.figure import Figure
    from scipy.optimize import least_squares

    rec = datasets.daisy_heating()
    ident = rec.t <= 1000.0
    u_all = rec.input
    keep = np.asarray(u_all.times) <= 1000.0
    u_fit = ctkrs.PiecewiseConstant(np.asarray(u_all.times)[keep], np.asarray(u_all.values)[keep], initial=u_all.initial)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # DaISy puts beta on its bound and its residuals are coloured (README)
        m = ctkrs.identify(rec.t[ident], rec.y[ident], u_fit, noise="white")

    def two_pole(x):
        return control.tf([x[0]], [x[1] * x[2], x[1] + x[2], 1.0])

    base = rec.y[0]

    def resid(x):
        return simulate(two_pole(x), rec.t[ident], u_fit) + base - rec.y[ident]

    x = least_squares(resid, [20.0, 200.0, 20.0], bounds=([0, 1, 1], [np.inf, 1e4, 1e4])).x
    tf2 = two_pole(x)
    c = ctkrs.compare(rec, m, tf2)
    # the input starts at the first sample: the output there; the model was identified on part of
    # the record only, so it starts there too
    assert c.baseline == base and c.baselines == (base, base)
    # the model re-based on the data's level at rest (its own is the offset estimated with g)
    assert c.fit[0] == pytest.approx(ctkrs.fit_index(m.predict(rec.t, input=u_all) - m.baseline + base, rec.y), abs=1e-9)
    ts = 2.0
    grid = np.arange(rec.t[0], rec.t[-1] + ts / 2, ts)
    assert np.allclose(grid, rec.t)
    _, y2 = control.forced_response(control.c2d(tf2, ts, "zoh"), T=grid - grid[0], U=u_all(grid) - u_all.initial)
    assert c.fit[1] == pytest.approx(ctkrs.fit_index(y2 + base, rec.y), abs=1e-6)
    assert c.fit[0] > 85.0 and c.fit[1] > 75.0, c.fit  # measured 93.07 % and 85.55 % (79.76 %, 66.0 % on t > 1000 s)
    fig = c.plot()
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0] == "measured" and labels[1] == f"ctkrs (q = {m.order}): FIT {c.fit[0]:.2f} %"
    assert labels[2] == f"ctkrs (q = {m.order}): +-2 posterior std" and labels[3].endswith(f": FIT {c.fit[1]:.2f} %")
    # the band is the model's own predict(std=True), around the compared prediction
    (band,) = ax.collections
    _, sd = m.predict(rec.t, input=u_all, std=True)
    top = band.get_paths()[0].vertices[:, 1].max()
    assert top == pytest.approx(float(np.max(c.predictions[0] + 2 * sd)), rel=1e-12)
    assert ax.get_ylabel() == "plate temperature [degC]" and ax.get_xlabel() == "time [s]"
    assert c.to_dict()["fit"][c.names[1]] == c.fit[1]


def test_compare_rejects_what_it_cannot_simulate():
    t = np.linspace(0.0, 5.0, 50)
    data = (t, _first_order(t, ctkrs.Step()), ctkrs.Step())
    with pytest.raises(ctkrs.InputError, match="model 1: the system is discrete-time"):
        ctkrs.compare(data, control.tf([1.0], [1.0, -0.5], 0.1))
    with pytest.raises(ctkrs.InputError, match="model 1: expected a python-control StateSpace or TransferFunction"):
        ctkrs.compare(data, "1/(s+1)")
    with pytest.raises(ctkrs.InputError, match="at least one model"):
        ctkrs.compare(data)
    with pytest.raises(ctkrs.InputError, match="a ctkrs.Record or a tuple"):
        ctkrs.compare(t, control.tf([1.0], [1.0, 1.0]))
    ss = control.ss(control.tf([1.0], [1.0, 1.0]))
    assert ctkrs.compare(data, ss).fit[0] == pytest.approx(100.0, abs=1e-9)


def test_frd_is_the_exact_response():
    t = np.linspace(0.0, 8.0, 200)
    y = _first_order(t, ctkrs.Step(0.5)) + 0.01 * np.random.default_rng(3).standard_normal(t.size)
    m = ctkrs.identify(t, y, ctkrs.Step(0.5), noise="white")
    w = np.logspace(-2, 1, 30)
    frd = m.frd(w)
    assert isinstance(frd, control.FrequencyResponseData)
    np.testing.assert_array_equal(frd.omega, w)
    np.testing.assert_allclose(frd.frdata[0, 0], m.frequency_response(w), rtol=1e-12)
    np.testing.assert_allclose(frd(1j * w[3]), m.frequency_response(w[3:4])[0], rtol=1e-12)  # control's evaluation
    np.testing.assert_allclose(frd.frdata[0, 0], 1.0 / (1j * w + 1.0), atol=0.05)  # near 1 / (s + 1)
    with pytest.raises(ctkrs.InputError, match="non-negative"):
        m.frd([-1.0, 1.0])
