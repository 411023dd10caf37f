"""Records that do not start at rest (issue 23 item 2): identify(..., initial_state=...), the
free-response channel (python/ctkrs/initial.py, docs/method.md section 15)."""

from __future__ import annotations

import json
import math
import warnings

import control
import numpy as np
import pytest

import ctkrs
from ctkrs import initial
from ctkrs.miso import MisoModel
from ctkrs.simulate import simulate

N = 3000


def plant(kind: int) -> tuple[control.TransferFunction, float, float]:
    """(G, DC gain, slowest decay rate): two real poles, a resonant pair with a real pole, one slow pole."""
    if kind == 0:
        return control.tf([6.0 * 0.3 * 1.1], np.polymul([1, 0.3], [1, 1.1])), 6.0, 0.3
    if kind == 1:
        wn, z, p = 1.5, 0.25, 0.6
        return control.tf([2.5 * wn * wn * p], np.polymul([1, 2 * z * wn, wn * wn], [1, p])), 2.5, z * wn
    return control.tf([30.0 * 0.08], [1, 0.08]), 30.0, 0.08


def mid_transient(seed: int, kind: int, n: int = N, past_bits: int = 8, bits: int = 30):
    """A plant driven by an unlogged staircase of `past_bits` bit times before t = 0, logged under a
    PRBS from t = 0 over `bits` time constants: the logged input takes the system to rest at its
    first level, which it is not."""
    rng = np.random.default_rng(seed)
    g, k, rate = plant(kind)
    bit = 1.0 / rate
    span = bits * bit
    sw_past = -past_bits * bit + bit * np.arange(past_bits)
    lv_past = 2 * rng.uniform(-1, 1, past_bits)
    sw_log = 0.5 * bit * np.arange(int(span / (0.5 * bit)))
    lv_log = rng.choice([-1.0, 1.0], sw_log.size)
    t = np.sort(rng.uniform(0, span, n))
    y0 = simulate(g, t, ctkrs.PiecewiseConstant(np.r_[sw_past, sw_log], np.r_[lv_past, lv_log]))
    y = y0 + 0.01 * np.ptp(y0) * rng.standard_normal(n)
    return t, y, y0, ctkrs.PiecewiseConstant(sw_log, lv_log, initial=lv_log[0]), k


def at_rest(seed: int, kind: int, n: int = N):
    """The same plants under a PRBS from rest."""
    rng = np.random.default_rng(seed)
    g, k, rate = plant(kind)
    bit = 1.0 / rate
    span = 30 * bit
    sw = 0.5 * bit * np.arange(1, int(span / (0.5 * bit)))
    u = ctkrs.PiecewiseConstant(sw, rng.choice([-1.0, 1.0], sw.size))
    t = np.sort(rng.uniform(0, span, n))
    y0 = simulate(g, t, u)
    return t, y0 + 0.01 * np.ptp(y0) * rng.standard_normal(n), y0, u, k


@pytest.mark.parametrize("kind", [0, 1, 2])
def test_auto_estimates_the_free_response_of_a_record_not_at_rest(kind: int) -> None:
    t, y, y0, u, k = mid_transient(kind, kind)
    with pytest.warns(ctkrs.InitialStateWarning, match="does not start at rest"):
        m = ctkrs.identify(t, y, u)
    assert m.initial_response is not None
    assert abs(m.dc_gain / k - 1) < 0.03
    assert abs(m.dc_gain - k) < 3 * m.dc_gain_std
    assert ctkrs.fit_index(m.predict(t), y0) > 97.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the at-rest fit's bound and noise warnings
        rest = ctkrs.identify(t, y, u, initial_state="rest")
    assert rest.initial_response is None
    assert ctkrs.fit_index(rest.predict(t), y0) < 97.0  # what assuming rest costs


@pytest.mark.parametrize("kind", [0, 1, 2])
def test_auto_keeps_rest_on_a_record_at_rest(kind: int) -> None:
    t, y, y0, u, k = at_rest(10 + kind, kind)
    m = ctkrs.identify(t, y, u)
    assert m.initial_response is None
    assert abs(m.dc_gain / k - 1) < 0.01
    # estimating it anyway costs little (the free channel's prior scale goes to its floor, where the
    # channel may say it is not a free response the system makes)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.InitialStateWarning)
        e = ctkrs.identify(t, y, u, initial_state="estimate")
    assert abs(e.dc_gain / m.dc_gain - 1) < 0.01
    assert ctkrs.fit_index(e.predict(t), y0) > ctkrs.fit_index(m.predict(t), y0) - 0.2


def test_estimate_is_the_free_response_channel_of_the_several_input_fit() -> None:
    """initial_state="estimate" is the several-input fit of [u, Step(between the first two samples)],
    the step as the free-response channel on its own coarser grid, presented as one input: the same
    fit, responses, fitted output and joint bands. On the inputs' grid for both channels
    (identify(t, y, [u, step])) the DC gain is the same to a small fraction of its std."""
    t, y, _, u, _ = mid_transient(3, 0, n=1500)
    m = ctkrs.identify(t, y, u, initial_state="estimate")
    step = initial.free_step(t)
    assert step.time == pytest.approx(0.5 * (t[0] + t[1]), rel=0, abs=0)
    f, base, bstd = initial.fit(t, y, u, [1, 2, 3], "auto", {}, free=True, step=step)
    miso = MisoModel._from_fit(f, [u, step], base + f.offset, bstd)
    assert len(f.channels[1].knots) < len(f.channels[0].knots)
    plain = ctkrs.identify(t, y, [u, step])
    assert abs(m.dc_gain - plain.dc_gains[0]) < 0.1 * m.dc_gain_std
    assert m.neg_log_likelihood == miso.neg_log_likelihood
    assert m.dc_gain == miso.dc_gains[0]
    assert m.initial_response.dc_gain == miso.dc_gains[1]
    np.testing.assert_allclose(m.fitted, miso.fitted, rtol=1e-12, atol=1e-12 * np.ptp(y))
    np.testing.assert_allclose(m.y, miso.y, rtol=0, atol=0)
    mean, std = m.predict(t[::50], std=True)
    mean_m, std_m = miso.predict(t[::50], std=True)
    np.testing.assert_allclose(mean, mean_m, rtol=1e-12, atol=1e-12 * np.ptp(y))
    np.testing.assert_allclose(std, std_m, rtol=1e-10)
    # a new input: the response from rest, without the record's free response (O(1) here); predict is
    # the grid's model (the step response interpolated on the knots), step_response the exact mean
    np.testing.assert_allclose(m.predict(t, ctkrs.Step(0.0)), m.baseline + m.step_response(t), rtol=0,
                               atol=2e-4 * abs(m.dc_gain))
    assert np.ptp(m.initial_response.predict(t)) > 0.1 * abs(m.dc_gain)
    # the residuals are the record's less the whole fit
    np.testing.assert_allclose(m.residuals().e, m.y + m.baseline - m.fitted, rtol=0, atol=0)


def test_the_record_fit_of_a_rational_model_adds_the_free_response() -> None:
    t, y, _, u, _ = mid_transient(4, 0, n=1500)
    m = ctkrs.identify(t, y, u, initial_state="estimate")
    tf = m.transfer_function()
    fit_tf = m.record_fit_of(simulate(tf, m.t, u))
    assert abs(fit_tf - m.fit_percent) < 0.5
    assert m.fit_percent > 95.0


def test_saved_model_keeps_its_initial_response(tmp_path) -> None:
    t, y, _, u, _ = mid_transient(5, 1, n=1500)
    m = ctkrs.identify(t, y, u, initial_state="estimate")
    path = tmp_path / "m.json"
    m.save(path)
    d = json.loads(path.read_text())
    assert d["version"] == 7 and "initial_state" in d
    back = ctkrs.load(path)
    assert back.initial_response is not None
    assert back.initial_response.input == m.initial_response.input
    tt = np.linspace(t.min(), t.max(), 37)
    # the channels are rebuilt from their knot coefficients c = w / lam: equal to rounding (as
    # test_miso's saved model), ~1e-10 of the output's range
    for a, b in zip(back.predict(tt, std=True), m.predict(tt, std=True)):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.ptp(y))
    assert back.dc_gain_std == pytest.approx(m.dc_gain_std, rel=1e-9)
    assert back.fit_percent == pytest.approx(m.fit_percent, abs=1e-7)
    d["initial_state"]["response"]["input"] = {"type": "impulse", "time": 0.0, "area": 1.0}
    with pytest.raises(ctkrs.ModelFileError, match="initial response"):
        ctkrs.KernelModel.from_dict(d)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(noise="ou"), "noise='ou'"),
        (dict(method="dense"), "method='dense'"),
        (dict(kernel="dc"), "kernel='dc'"),
    ],
)
def test_estimate_refuses_what_it_cannot_fit(kwargs, match) -> None:
    t, y, _, u, _ = mid_transient(6, 0, n=300)
    with pytest.raises(ctkrs.InputError, match=match):
        ctkrs.identify(t, y, u, initial_state="estimate", **kwargs)


def test_estimate_refuses_a_step_at_the_first_sample() -> None:
    t = np.linspace(0.0, 10.0, 200)
    y = 1 - np.exp(-t)
    with pytest.raises(ctkrs.InputError, match="does not change level after the first sample"):
        ctkrs.identify(t, y, ctkrs.Step(0.0), initial_state="estimate")
    with pytest.raises(ctkrs.InputError, match="Impulse"):
        ctkrs.identify(t, y, ctkrs.Impulse(0.0), initial_state="estimate")
    with pytest.raises(ctkrs.InputError, match="initial_state must be one of"):
        ctkrs.identify(t, y, ctkrs.Step(0.0), initial_state="free")
    with pytest.raises(ctkrs.InputError, match="takes one input"):
        ctkrs.identify(t, y, [ctkrs.Step(0.0), ctkrs.Step(5.0, 2.0)], initial_state="estimate")


def test_bic_rule() -> None:
    n = 1000
    assert initial.prefers_estimate(n, 100.0, 100.0 - 2 * math.log(n) - 1e-9)
    assert not initial.prefers_estimate(n, 100.0, 100.0 - 2 * math.log(n) + 1e-9)


def test_daisy_keeps_rest_where_the_free_channel_would_take_up_drift() -> None:
    """DaISy's heating record: the free channel improves the white fit's -2 log L by ~400 but takes up
    drift (on the inputs' grid its beta_0 sat on the lower bound, a "free response" that rises by 17 and
    falls by 50 within the record; on its own grid beta_0 / beta = 0.32): "estimate" says so, and the
    default keeps rest, with the OU term for the drift (docs/method.md 10), better still."""
    from ctkrs import datasets

    rec = datasets.daisy_heating()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.NoiseWarning)
        m = ctkrs.identify(rec.t, rec.y, rec.input)
    assert m.initial_response is None and m.noise == "ou"
    with pytest.warns(ctkrs.NoiseWarning):
        white = ctkrs.identify(rec.t, rec.y, rec.input, noise="white", initial_state="rest")
    with pytest.warns(ctkrs.InitialStateWarning, match="not one the system makes: it decays at a rate unlike"):
        with pytest.warns(ctkrs.NoiseWarning):
            e = ctkrs.identify(rec.t, rec.y, rec.input, initial_state="estimate")
    assert initial.implausible(e) is not None
    assert white.neg_log_likelihood - e.neg_log_likelihood > 100
    assert e.neg_log_likelihood - m.neg_log_likelihood > 100


def test_compare_estimates_a_new_records_initial_state_exactly() -> None:
    """compare(..., initial_state="estimate"): the true plant on its noise-free output of a record
    that does not start at rest is exact once its free response and level are fitted (least squares
    on exact simulations), and from rest it is not."""
    t, _, y0, u, _ = mid_transient(8, 1, n=800)
    g = plant(1)[0]
    rest = ctkrs.compare((t, y0, u), g)
    est = ctkrs.compare((t, y0, u), g, initial_state="estimate")
    assert rest.fit[0] < 90.0
    assert est.fit[0] > 100.0 - 1e-6
    assert est.initial_state == "estimate"
    fig = est.plot()
    assert "initial state estimated" in fig.axes[0].get_title()


def test_compare_with_the_initial_state_on_a_new_record() -> None:
    """A model identified on one record that does not start at rest, compared on another: with the
    new record's initial state estimated its FIT is the true plant's, to 0.1 point; a model that
    assumed rest when identified is worse there; on its own record a model keeps its own free
    response (FIT = fit_percent)."""
    t, y, _, u, _ = mid_transient(0, 0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        e = ctkrs.identify(t, y, u)
        r = ctkrs.identify(t, y, u, initial_state="rest")
    assert e.initial_response is not None and r.initial_response is None
    own = ctkrs.compare((t, y, u), e)
    assert own.fit[0] == pytest.approx(e.fit_percent, abs=1e-9)
    t2, y2, _, u2, _ = mid_transient(7, 0)
    c = ctkrs.compare((t2, y2, u2), e, r, plant(0)[0], initial_state="estimate")
    assert abs(c.fit[0] - c.fit[2]) < 0.1
    assert c.fit[1] < c.fit[0] - 1.0
    with pytest.raises(ctkrs.InputError, match="initial_state must be"):
        ctkrs.compare((t2, y2, u2), e, initial_state="auto")


def test_figure_and_summary_show_the_free_response() -> None:
    """The fit panel predicts with the free response (its FIT is fit_percent, not the from-rest one),
    and the summary names it."""
    import matplotlib

    matplotlib.use("Agg")
    t, y, _, u, _ = mid_transient(9, 2, n=1200)
    m = ctkrs.identify(t, y, u, initial_state="estimate")
    ax = m.plot().axes[0]
    assert f"FIT {m.fit_percent:.2f} %" in ax.get_title()
    assert any("with the estimated free response" in line.get_label() for line in ax.get_lines())
    text = m.summary()
    assert "initial state: not at rest" in text and f"{m.initial_response.input.time:.6g}" in text
    assert "initial state" not in ctkrs.identify(*at_rest(1, 2, n=800)[:2], at_rest(1, 2, n=800)[3]).summary()


def test_long_records_compare_on_a_subsample(monkeypatch) -> None:
    """Above initial.COMPARE_SAMPLES the choice is made on an evenly spaced subsample (first two
    samples kept) and the free channel then fitted on the whole record: the same choice and, to the
    band, the same DC as comparing on every sample."""
    t, y, _, u, k = mid_transient(2, 0, n=4000)
    full = ctkrs.identify(t, y, u, initial_state="estimate")
    monkeypatch.setattr(initial, "COMPARE_SAMPLES", 1000)
    ts, ys = initial.subsample(t, y)
    assert ts.size <= 1002 and ts[0] == t.min() and ts[1] == np.sort(t)[1]
    with pytest.warns(ctkrs.InitialStateWarning, match=r"on \d+ evenly spaced samples"):
        m = ctkrs.identify(t, y, u)
    assert m.initial_response is not None and m.n_samples == full.n_samples
    assert m.dc_gain == pytest.approx(full.dc_gain, rel=1e-12)
    assert abs(m.dc_gain - k) < 3 * m.dc_gain_std


def test_a_batch_says_once_which_records_do_not_start_at_rest() -> None:
    recs = [(t, y, u) for t, y, _, u, _ in (mid_transient(3, 0, n=800), at_rest(4, 0, n=800))]
    with pytest.warns(ctkrs.InitialStateWarning, match=r"1 of 2 records do not start at rest \(records 0\)"):
        models = ctkrs.identify_many(recs)
    assert models[0].initial_response is not None and models[1].initial_response is None


@pytest.mark.parametrize("kind", [0, 1])
def test_a_first_level_equal_to_initial_is_not_the_input_start(kind: int) -> None:
    """PiecewiseConstant(times, values, initial=values[0]): the first time is no change of level, so
    the input starts at the first change (as in the core) and the samples before it are at rest. On a
    record whose past is removed (the true free response subtracted), the at-rest fit is unbiased;
    with the start at times[0] the baseline was the first sample alone while the offset prior took
    every sample up to the first change (z +2.9 to +6.5 on these records)."""
    t, y, y0, u, k = mid_transient(1, kind)
    assert u.values[0] == u.initial
    assert u.start == u.steps()[0][0] > u.times[0]
    x = y0 - simulate(plant(kind)[0], t, u)
    m = ctkrs.identify(t, y - x + x[0], u, initial_state="rest")
    assert abs(m.dc_gain - k) < 2.0 * m.dc_gain_std
    assert abs(m.dc_gain / k - 1) < 0.002
