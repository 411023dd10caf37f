"""Several inputs (MISO, issue 14 item 3): a simulated two-input plant (a first- and a
second-order channel, independent PRBS and staircase inputs, random sample times), the
likelihood against the dense stacked output kernel, one input against the single-input fit,
and the refusals."""

import time

import numpy as np
import pytest

import ctkrs
from ctkrs import _core

K1, T1 = 1.5, 5.0  # 1.5 / (5 s + 1)
K2, T2A, T2B = -0.8, 8.0, 2.0  # -0.8 / ((8 s + 1)(2 s + 1))


def step1(a):
    a = np.asarray(a, dtype=float)
    return np.where(a > 0, K1 * (1 - np.exp(-np.maximum(a, 0) / T1)), 0.0)


def step2(a):
    a = np.maximum(np.asarray(a, dtype=float), 0.0)
    return np.where(a > 0, K2 * (1 - (T2A * np.exp(-a / T2A) - T2B * np.exp(-a / T2B)) / (T2A - T2B)), 0.0)


def response(step, u, t):
    """The exact output to a step-type input: sum_k du_k S(t - d_k)."""
    _, d, du = u.components()
    return np.sum([w * step(t - dk) for dk, w in zip(d, du)], axis=0)


def prbs(rng, t0, t1, dt):
    switch = np.arange(t0, t1, dt)
    levels = rng.choice([0.0, 1.0], switch.size)
    levels[0] = 1.0
    return ctkrs.PiecewiseConstant(switch, levels)


def staircase(rng, t0, t1, dt):
    t_u = np.arange(0.0, t1 + dt, dt)
    u = np.where(t_u < t0, 0.0, np.repeat(rng.normal(size=t_u.size // 4 + 1), 4)[: t_u.size])
    return ctkrs.Sampled(t_u, u)


@pytest.fixture(scope="module")
def plant():
    rng = np.random.default_rng(2024)
    t = np.sort(rng.uniform(0.0, 200.0, 3000))
    u1, u2 = prbs(rng, 1.0, 190.0, 2.0), staircase(rng, 3.0, 200.0, 0.5)
    y0 = response(step1, u1, t) + response(step2, u2, t)
    y = 3.0 + y0 + 0.02 * rng.standard_normal(t.size)
    start = time.perf_counter()
    m = ctkrs.identify(t, y, [u1, u2])
    wall = time.perf_counter() - start
    print(f"two-input identify, n = {t.size}: {wall:.2f} s, DC gains {m.dc_gains} (true {K1}, {K2}), q = {m.order}")
    return t, y, y0, (u1, u2), m


def test_each_channels_dc_gain_and_response(plant):
    t, y, y0, us, m = plant
    assert isinstance(m, ctkrs.MisoModel) and m.n_inputs == 2 and m.method == "grid"
    assert m.dc_gains[0] == pytest.approx(K1, rel=0.02)
    assert m.dc_gains[1] == pytest.approx(K2, rel=0.02)
    assert m.baseline == pytest.approx(3.0, abs=0.05)
    assert np.sqrt(m.tau) == pytest.approx(0.02, rel=0.1)
    tg = np.linspace(0.0, 60.0, 300)
    for ch, step in zip(m.channels, (step1, step2)):
        assert isinstance(ch, ctkrs.KernelModel) and ch.knots is not None
        assert ctkrs.fit_index(ch.step_response(tg), step(tg)) >= 97.0
        # G(0) of the exact frequency response is the DC gain
        assert ch.frequency_response([0.0])[0].real == pytest.approx(ch.dc_gain, rel=1e-9)
    np.testing.assert_allclose(m.step_response(tg)[1], m.channels[1].step_response(tg))
    # immutable, like KernelModel
    import dataclasses

    with pytest.raises(dataclasses.FrozenInstanceError):
        m.order = 1  # type: ignore[misc]
    with pytest.raises(ValueError):
        m.t[0] = 0.0
    # the output is the sum of the channels, and the fit (with its estimated offset) is near the
    # noise-free output (on its true level 3)
    assert ctkrs.fit_index(m.fitted - 3.0, y0[t > min(u.start for u in us)]) >= 99.0


def test_prediction_on_fresh_inputs(plant):
    *_, m = plant
    rng = np.random.default_rng(7)
    f1, f2 = prbs(rng, 0.0, 200.0, 4.0), staircase(rng, 0.0, 200.0, 1.5)
    tt = np.linspace(0.0, 200.0, 2001)
    truth = response(step1, f1, tt) + response(step2, f2, tt)
    assert ctkrs.fit_index(m.predict(tt, [f1, f2]) - m.baseline, truth) >= 98.0
    with pytest.raises(ctkrs.InputError, match="1 inputs for a model of 2 inputs"):
        m.predict(tt, [f1])


def test_rational_models_summary_and_plot(plant):
    *_, m = plant
    for ch in m.channels:
        rm = ch.rational_model()
        assert np.all(np.linalg.eigvals(rm.ss.A).real < 0)
        assert rm.hinf_error < 0.05
    tfs = m.transfer_functions(reduce=4)
    import control

    for tf, g in zip(tfs, (K1, K2)):
        assert float(np.real(control.dcgain(tf))) == pytest.approx(g, rel=0.03)
    s = m.summary()
    assert "2 inputs" in s and "channel 1" in s and "DC gain" in s
    fig = m.plot()
    assert len(fig.axes) == 4
    assert m.residuals().whiteness.white


def dense_cost(t, y, us, m):
    """-log L (eq. 7) with Sigma = sum_i lam_i O_i(beta_i) + tau I, formed densely, and the
    posterior-mean output sum_i lam_i O_i Sigma^-1 y."""
    o = [_core.cross_kernel(t, u.components(), t, u.components(), m.order, ch.lam, ch.beta) for u, ch in zip(us, m.channels)]
    sigma = np.sum(o, axis=0) + m.tau * np.eye(t.size)
    chol = np.linalg.cholesky(sigma)
    z = np.linalg.solve(chol, y)
    alpha = np.linalg.solve(sigma, y)
    return float(z @ z + 2 * np.sum(np.log(np.diag(chol)))), np.sum(o, axis=0) @ alpha


def test_likelihood_equals_the_dense_stacked_kernel_on_a_lattice():
    """Samples and switches on multiples of T: the default grids are the lattices, so the lag-grid
    likelihood is exact (issue 14) and must equal the dense one at the fitted hyperparameters."""
    rng = np.random.default_rng(5)
    step = 0.5
    t = np.sort(rng.choice(np.arange(1, 401), 260, replace=False)) * step
    s1 = np.arange(0, 390, 6) * step
    s2 = np.arange(7, 390, 9) * step
    u1 = ctkrs.PiecewiseConstant(s1, rng.choice([0.0, 1.0], s1.size))
    u2 = ctkrs.PiecewiseConstant(s2, rng.normal(size=s2.size))
    y = response(step1, u1, t) + response(step2, u2, t) + 0.05 * rng.standard_normal(t.size)
    m = ctkrs.identify(t, y, [u1, u2], orders=(1, 2), baseline=None)
    for ch, u in zip(m.channels, (u1, u2)):
        np.testing.assert_allclose(np.diff(ch.knots), step, rtol=1e-12)
        assert ch.knots[-1] == pytest.approx(t.max() - min(u.components()[1]), rel=1e-12)
    nll, fitted = dense_cost(m.t, m.y, (u1, u2), m)
    assert m.neg_log_likelihood == pytest.approx(nll, rel=1e-8)
    np.testing.assert_allclose(m.fitted, fitted, rtol=0, atol=1e-8 * np.abs(fitted).max())


def test_one_input_is_the_single_input_grid_fit(plant):
    t, y, _, (u1, _), _ = plant
    y1 = response(step1, u1, t) + 0.02 * np.random.default_rng(3).standard_normal(t.size)
    mi = ctkrs.identify(t, y1, [u1], orders=(1, 2))
    si = ctkrs.identify(t, y1, u1, orders=(1, 2), method="grid", noise="white")
    ch = mi.channels[0]
    assert mi.order == si.order
    assert mi.neg_log_likelihood == pytest.approx(si.neg_log_likelihood, rel=1e-10)
    # the same cost to rounding; the optimum to the optimiser's stopping tolerance
    for a, b in ((ch.beta, si.beta), (ch.lam, si.lam), (mi.tau, si.tau)):
        assert a == pytest.approx(b, rel=1e-4)
    assert ch.dc_gain == pytest.approx(si.dc_gain, rel=1e-5)
    np.testing.assert_array_equal(ch.knots, si.knots)
    tt = np.linspace(0.0, 200.0, 500)
    np.testing.assert_allclose(mi.predict(tt), si.predict(tt), rtol=0, atol=1e-5 * np.abs(si.predict(tt)).max())


def test_collinear_inputs_are_refused(plant):
    t, y, _, (u1, u2), _ = plant
    twice = ctkrs.PiecewiseConstant(u1.times, 2.0 * np.asarray(u1.values))
    for pair in ([u1, u1], [u1, twice]):
        with pytest.raises(ctkrs.InputError, match="not separately identifiable"):
            ctkrs.identify(t, y, pair)
    # nearly collinear: a warning that the split is poorly determined
    rng = np.random.default_rng(1)
    t_u = np.arange(0.0, 200.5, 0.5)
    near = ctkrs.Sampled(t_u, u1(t_u) + 0.05 * rng.standard_normal(t_u.size))
    with pytest.warns(UserWarning, match="nearly collinear"):
        ctkrs.miso._check_collinear([u1, near], t[t > 1.0])


def test_bad_inputs(plant):
    t, y, _, (u1, u2), _ = plant
    with pytest.raises(ctkrs.InputError, match="t has 3000 samples but y has 2999"):
        ctkrs.identify(t, y[:-1], [u1, u2])
    with pytest.raises(ctkrs.InputError, match="the input log covers"):
        ctkrs.identify(t, y, [u1, ctkrs.Sampled([50.0, 60.0, 250.0], [0.0, 1.0, 0.0])])
    with pytest.raises(ctkrs.InputError, match=r"inputs\[1\] is an Impulse"):
        ctkrs.identify(t, y, [u1, ctkrs.Impulse(1.0)])
    with pytest.raises(ctkrs.InputError, match=r"ctkrs.Sampled\(t_u, u\)"):
        ctkrs.identify(t, y, [u1, u1(t)])
    with pytest.raises(ctkrs.InputError, match="list of inputs is empty"):
        ctkrs.identify(t, y, [])
    with pytest.raises(ctkrs.InputError, match="lag grid only"):
        ctkrs.identify(t, y, [u1, u2], method="dense")
    with pytest.raises(ctkrs.InputError, match="Gaussian noise only"):
        ctkrs.identify(t, y, [u1, u2], noise="ou+student")
    with pytest.raises(ctkrs.InputError, match=r"inputs\[2\] is constant over the samples"):
        ctkrs.identify(t, y, [u1, u2, ctkrs.Step(250.0)], orders=(1,))
    many = [prbs(np.random.default_rng(k), 1.0, 190.0, 2.0) for k in range(_core.MISO_MAX_INPUTS + 1)]
    with pytest.raises(ctkrs.InputError, match="at most"):
        ctkrs.identify(t, y, many, orders=(1,))
    with pytest.raises(ctkrs.InputError, match="3 beta_bounds pairs for 2 inputs"):
        ctkrs.identify(t, y, [u1, u2], beta_bounds=[(0.01, 1.0)] * 3)


def two_pole(k, ta, tb):
    """The unit step response of k / ((ta s + 1)(tb s + 1))."""

    def s(a):
        a = np.maximum(np.asarray(a, dtype=float), 0.0)
        return np.where(a > 0, k * (1 - (ta * np.exp(-a / ta) - tb * np.exp(-a / tb)) / (ta - tb)), 0.0)

    return s


def heater(rng, t1, hold):
    """A heater command: 0, 50 or 100 % held for `hold` s, switching at jittered times."""
    switch = np.arange(0.0, t1, hold) + rng.uniform(0.0, hold / 2)
    levels = rng.choice([0.0, 50.0, 100.0], switch.size)
    levels[0] = 100.0
    return ctkrs.PiecewiseConstant(switch, levels)


def test_simulated_two_heater_plant():
    """A TCLab-like two-heater record (the bundled TCLab data has one heater only): T1 driven by
    heater 1 through the published model of the bundled step test, 0.31 / ((135 s + 1)(16 s + 1)),
    and by heater 2 through a weaker, slower coupling, 0.12 / ((180 s + 1)(40 s + 1)); two hours at
    about 1 Hz (jittered), 0.1 C sensor noise."""
    g11, g12 = two_pole(0.31, 135.0, 16.0), two_pole(0.12, 180.0, 40.0)
    rng = np.random.default_rng(11)
    span = 7200.0
    t = np.sort(np.arange(0.0, span, 1.0) + rng.normal(0.0, 0.01, int(span)))
    q1, q2 = heater(rng, span, 120.0), heater(rng, span, 200.0)
    y = 23.4 + response(g11, q1, t) + response(g12, q2, t) + 0.1 * rng.standard_normal(t.size)
    start = time.perf_counter()
    m = ctkrs.identify(t, y, [q1, q2])
    print(f"two heaters, n = {t.size}: {time.perf_counter() - start:.2f} s, DC gains {m.dc_gains} (true 0.31, 0.12)")
    assert m.dc_gains[0] == pytest.approx(0.31, rel=0.02)
    assert m.dc_gains[1] == pytest.approx(0.12, rel=0.02)
    f1, f2 = heater(rng, span, 90.0), heater(rng, span, 150.0)
    tt = np.arange(0.0, span, 2.0)
    truth = response(g11, f1, tt) + response(g12, f2, tt)
    assert ctkrs.fit_index(m.predict(tt, [f1, f2]) - m.baseline, truth) >= 98.0


def test_channel_bands_are_the_joint_posterior(plant):
    """Channel i's band against the dense numpy reference of the stacked grid model,
    Sigma = sum_j lam_j A_j K2_j A_j' + tau I (the other channel's uncertainty included), and the
    whole output's predicted band against a' Cov(s | y) a over both channels."""
    import _dense_reference as R

    t, y, y0, us, m = plant
    ms = m.channels
    tm = m.t

    def design(u, kn, at):
        _, times, weights = u.components()
        return R.grid_design(list(zip(times, weights)), kn, at)

    A = [design(u, ch.knots, tm) for u, ch in zip(us, ms)]
    K2 = [R.step_kernel(ch.knots[1:], ch.knots[1:], q=ch.order, lam=ch.lam, beta=ch.beta) for ch in ms]
    S = sum(a @ k @ a.T for a, k in zip(A, K2)) + m.tau * np.eye(tm.size)
    tt = np.array([0.5, 2.0, 6.0, 15.0])
    for i, ch in enumerate(ms):
        C = A[i] @ R.cross_kernel(tt, ch.knots[1:], q=ch.order, lam=ch.lam, beta=ch.beta).T
        prior = np.diag(R.kernel(tt, tt, q=ch.order, lam=ch.lam, beta=ch.beta))
        ref = prior - np.einsum("ij,ji->i", C.T, np.linalg.solve(S, C))
        var = ch._posterior.output_variance(tt, ctkrs.Impulse(0.0, 1.0).components())
        np.testing.assert_allclose(var, ref, rtol=1e-7)
        # the band a user gets adds the baseline's error
        _, sd = ch.impulse_response(tt, std=True)
        assert np.all(sd**2 >= var * (1 - 1e-12))
    tp = np.linspace(20.0, 180.0, 5)
    Ap = [design(u, ch.knots, tp) for u, ch in zip(us, ms)]
    Cp = [k @ a.T for a, k in zip(Ap, K2)]
    prior = sum(np.einsum("ij,ji->i", a, c) for a, c in zip(Ap, Cp))
    V = sum(a @ c for a, c in zip(A, Cp))
    ref = prior - np.einsum("ij,ji->i", V.T, np.linalg.solve(S, V))
    h = sum(ch._offset_model.predict(tp, u.components()) for ch, u in zip(ms, us))
    mean, sd = m.predict(tp, std=True)
    np.testing.assert_array_equal(mean, m.predict(tp))
    np.testing.assert_allclose(sd**2, ref + m.baseline_std**2 * (1 - h) ** 2, rtol=1e-7)
    assert m.baseline_std > 0


def test_lag_grid_reaches_every_channel(plant):
    t, y, _, (u1, u2), _ = plant
    m = ctkrs.identify(t, y, [u1, u2], orders=(1,), lag_grid={"h0": 0.5, "uniform": 16, "ratio": 1.08, "horizon": 150.0})
    for ch in m.channels:
        h = np.diff(ch.knots)
        np.testing.assert_allclose(h[:16], 0.5, rtol=1e-12)
        np.testing.assert_allclose(h[17:-2] / h[16:-3], 1.08, rtol=1e-9)
        assert ch.knots[-1] == 150.0
    with pytest.raises(ctkrs.InputError, match="one lag_grid horizon"):
        ctkrs.identify(t, y, [u1, u2], lag_grid={"horizon": [50.0, 150.0]})


def test_a_saved_model_is_the_same_model(plant, tmp_path):
    """MisoModel.save and ctkrs.load: the same responses, DC gains, prediction and joint bands."""
    t, _, _, us, m = plant
    path = tmp_path / "two_heaters.json"
    m.save(path)
    back = ctkrs.load(path)
    assert isinstance(back, ctkrs.MisoModel) and back.n_inputs == 2
    assert back.dc_gains == m.dc_gains and back.baseline == m.baseline and back.baseline_std == m.baseline_std
    tt = np.linspace(0.0, 200.0, 101)
    mean, sd = m.predict(tt, us, std=True)
    mean2, sd2 = back.predict(tt, us, std=True)
    # the channels' models are rebuilt from their knot coefficients: equal to rounding
    np.testing.assert_allclose(mean2, mean, rtol=1e-9)
    np.testing.assert_allclose(sd2, sd, rtol=1e-9)
    for a, b in zip(m.channels, back.channels):
        np.testing.assert_allclose(b.step_response(tt, std=True)[1], a.step_response(tt, std=True)[1], rtol=1e-9)
    # FIT = 100 (1 - |y - y_hat| / |y - mean y|): predictions equal to 1e-9 move it by at most
    # ~1e-7 points here (|y_hat| / |y - mean y| ~ 1)
    assert back.fit_percent == pytest.approx(m.fit_percent, abs=1e-7)
    # a several-input file is not a KernelModel file, and a corrupted one says so
    with pytest.raises(ctkrs.ModelFileError, match="a several-input model: read it with ctkrs.load"):
        ctkrs.KernelModel.from_dict(m.to_dict())
    broken = m.to_dict()
    broken["scales"] = broken["scales"][:1]
    with pytest.raises(ctkrs.ModelFileError, match="one scale per channel"):
        ctkrs.MisoModel.from_dict(broken)


def test_a_bound_hit_by_several_channels_is_explained_once():
    """Two channels on their beta lower bound: the BoundWarning says what that bound means once."""
    from ctkrs.diagnostics import BOUND_ADVICE, bound_advice

    once = bound_advice(["beta_lower"])
    assert once == BOUND_ADVICE["beta_lower"]
    assert bound_advice(["beta_lower", "r_upper", "beta_lower"]) == f"{once}; {BOUND_ADVICE['r_upper']}"
