"""identify end to end: the paper's scenario, the bundled TCLab record, bad input, persistence."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from scipy import integrate

import ctkrs
from ctkrs import datasets

STEP = ctkrs.Step(0.5, 1.25)


@pytest.fixture(scope="module")
def uniform_model(paper_uniform):
    t, y, _ = paper_uniform
    return ctkrs.identify(t, y, STEP)


@pytest.mark.parametrize("which", ["paper_uniform", "paper_random"])
def test_paper_scenario_accuracy(which, request):
    t, y, y0 = request.getfixturevalue(which)
    model = ctkrs.identify(t, y, STEP)
    fit = ctkrs.fit_index(model.predict(t), y0)
    assert fit >= 97.0, fit
    assert model.dc_gain == pytest.approx(40.0, rel=0.01)
    assert model.converged and not any(model.at_bound.values())


def test_dense_and_structured_identify_agree(paper_uniform):
    t, y, _ = paper_uniform
    # 1000 samples: the dense path searches a 500-sample subsample first, the structured
    # one the whole record; both must land on the same optimum.
    sl = slice(0, None, 2)
    a = ctkrs.identify(t[sl], y[sl], STEP, method="dense")
    b = ctkrs.identify(t[sl], y[sl], STEP, method="structured")
    assert a.order == b.order
    assert a.beta == pytest.approx(b.beta, rel=1e-4)
    assert a.neg_log_likelihood == pytest.approx(b.neg_log_likelihood, rel=1e-8)
    assert a.converged and b.converged
    grid = np.linspace(0, 12, 50)
    np.testing.assert_allclose(a.predict(grid), b.predict(grid), rtol=1e-4, atol=1e-4 * np.abs(y).max())


@pytest.mark.parametrize("remove_dropout", [True, False])
def test_tclab_record(remove_dropout):
    rec = datasets.tclab_step(remove_dropout=remove_dropout)
    assert rec.t.size == (1001 if remove_dropout else 1002)
    with warnings.catch_warnings():
        # White noise: the optimum beta sits on its default lower bound (README, "beta bound"), and the
        # quantised sensor's residuals are not white.
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        warnings.simplefilter("ignore", ctkrs.NoiseWarning)
        model = ctkrs.identify(rec.t, rec.y, rec.input, noise="white")
        rest = ctkrs.identify(rec.t, rec.y, rec.input, noise="white", baseline="rest")
    assert ctkrs.fit_index(model.predict(rec.t), rec.y) >= 98.0
    assert model.dc_gain == pytest.approx(0.31, rel=0.05)
    assert rest.baseline == pytest.approx(23.48)  # y at the input time (the one sample at rest)
    # "auto" estimates the offset with g: within its posterior std of that sample, and no less sure
    assert abs(model.baseline - 23.48) <= 3 * model.baseline_std
    assert 0 < model.baseline_std <= rest.baseline_std * (1 + 1e-6)
    assert not model.residuals().whiteness.white
    if not remove_dropout:
        return
    # The default (noise="auto") takes the OU term: no bound, white innovations, the same DC gain, and the
    # in-sample FIT drops because the noise is no longer fitted.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ou = ctkrs.identify(rec.t, rec.y, rec.input)
    assert ou.noise == "ou" and not any(ou.at_bound.values())
    assert ou.residuals().whiteness.white
    assert ou.neg_log_likelihood < model.neg_log_likelihood - 100.0  # measured 141 better
    assert ou.dc_gain == pytest.approx(0.31, rel=0.02)
    assert 96.5 <= ctkrs.fit_index(ou.predict(rec.t), rec.y) < ctkrs.fit_index(model.predict(rec.t), rec.y)


def test_predict_matches_dense_posterior_mean(uniform_model):
    from ctkrs import _core

    m = uniform_model
    inp = ("step", [0.5], [1.25])
    tp = np.array([0.3, 0.5, 0.6, 2.0, 9.99, 15.0])
    cross = _core.cross_kernel(tp, inp, m.t, inp, m.order, m.lam, m.beta)
    # Summation order differs: the bound is eps-level in the size of the summands.
    size = np.abs(cross) @ np.abs(m.c)
    assert np.all(np.abs(m.predict(tp) - m.baseline - cross @ m.c) <= 1e-13 * size + 1e-300)
    assert m.predict(tp)[0] == m.baseline  # nothing before the step


def test_impulse_and_frequency_response_are_consistent(uniform_model):
    m = uniform_model
    # Step response of the model = integral of its impulse response (times the amplitude).
    tt = np.linspace(0, 3, 3001)
    g = m.impulse_response(tt)
    step = m.step_response(tt)
    np.testing.assert_allclose(step[1:], integrate.cumulative_trapezoid(g, tt)[0:], rtol=0, atol=1e-5 * 40)
    # G(j w) against a quadrature of the Laplace integral of g.
    tail = np.linspace(0, 20, 40001)
    gt = m.impulse_response(tail)
    for w in (0.0, 0.3, 6.0, 30.0):
        ref = integrate.simpson(gt * np.exp(-1j * w * tail), x=tail)
        got = m.frequency_response([w])[0]
        assert abs(got - ref) <= 1e-6 * 40, (w, got, ref)
    assert m.frequency_response([0.0])[0].real == pytest.approx(m.dc_gain, rel=1e-14)
    # Near the removable pole at s = 0 the response is smooth (no cancellation blow-up).
    tiny = m.frequency_response([1e-12, 1e-9, 1e-6])
    assert np.all(np.abs(tiny - m.dc_gain) < 1e-4 * abs(m.dc_gain))


def test_model_is_immutable_and_round_trips(tmp_path, uniform_model):
    m = uniform_model
    with pytest.raises(AttributeError):
        m.beta = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        m.c[0] = 0.0
    path = tmp_path / "model.json"
    m.save(path)
    back = ctkrs.load(path)
    assert back.to_dict() == m.to_dict()
    grid = np.linspace(0, 10, 7)
    np.testing.assert_array_equal(back.predict(grid), m.predict(grid))
    assert ctkrs.KernelModel.from_dict(json.loads(path.read_text())).dc_gain == m.dc_gain


def test_bad_model_files(tmp_path, uniform_model):
    good = uniform_model.to_dict()
    cases = {
        "truncated.json": json.dumps(good)[:200],
        "foreign.json": json.dumps({"hello": 1}),
        "future.json": json.dumps({**good, "version": 99}),
        "corrupt.json": json.dumps({**good, "c": good["c"][:-1]}),
    }
    for name, text in cases.items():
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(ctkrs.ModelFileError) as err:
            ctkrs.load(p)
        assert name in str(err.value)
    assert "version" in str(pytest.raises(ctkrs.ModelFileError, ctkrs.load, tmp_path / "future.json").value)


def test_save_does_not_clobber_on_failure(tmp_path, uniform_model, monkeypatch):
    p = tmp_path / "keep.json"
    p.write_text("precious")
    monkeypatch.setattr(json, "dump", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("disk full")))
    with pytest.raises(RuntimeError):
        uniform_model.save(p)
    assert p.read_text() == "precious"


GOOD_T = np.linspace(0, 1, 20)
GOOD_Y = np.sin(GOOD_T)


@pytest.mark.parametrize(
    "t,y,inp,needle",
    [
        (GOOD_T, GOOD_Y[:-1], ctkrs.Step(), "equal length"),
        (np.array([0.0, np.nan, 1.0]), np.ones(3), ctkrs.Step(), "not finite"),
        (GOOD_T, np.where(GOOD_T > 0.5, np.inf, 0.0), ctkrs.Step(), "not finite"),
        (GOOD_T.reshape(4, 5), GOOD_Y.reshape(4, 5), ctkrs.Step(), "1-D"),
        (np.array([]), np.array([]), ctkrs.Step(), "empty"),
        (GOOD_T, GOOD_Y, ctkrs.Step(time=5.0), "after the input"),
        (GOOD_T, GOOD_Y, "step", "ctkrs.Step"),
    ],
)
def test_bad_input_raises_input_error(t, y, inp, needle):
    with pytest.raises(ctkrs.InputError, match=needle):
        ctkrs.identify(t, y, inp)


def test_bad_arguments():
    assert issubclass(ctkrs.InputError, ValueError)
    with pytest.raises(ctkrs.InputError, match="zero"):
        ctkrs.Step(0.0, 0.0)
    with pytest.raises(ctkrs.InputError, match="zero"):
        ctkrs.Impulse(0.0, 0.0)
    with pytest.raises(ctkrs.InputError, match="method"):
        ctkrs.identify(GOOD_T, GOOD_Y, ctkrs.Step(0, 1), method="fast")
    with pytest.raises(ctkrs.InputError, match="orders"):
        ctkrs.identify(GOOD_T, GOOD_Y, ctkrs.Step(0, 1), orders=())
    with pytest.raises(ctkrs.InputError, match="order"):
        ctkrs.identify(GOOD_T, GOOD_Y, ctkrs.Step(0, 1), orders=(0,))
    with pytest.raises(ctkrs.InputError, match="baseline"):
        ctkrs.identify(GOOD_T, GOOD_Y, ctkrs.Step(0, 1), baseline="mean")
    with pytest.raises(ctkrs.InputError, match="beta_bounds"):
        ctkrs.identify(GOOD_T, GOOD_Y, ctkrs.Step(0, 1), beta_bounds=(2.0, 1.0))


# The 0.01 sin(40 t) ripple is coloured by construction: its residuals are rightly not white.
@pytest.mark.filterwarnings("ignore::ctkrs.NoiseWarning")
def test_baseline_options():
    t = np.linspace(-1, 5, 120)
    y = 3.0 + np.where(t > 0, 1 - np.exp(-t), 0.0) + 0.01 * np.sin(40 * t)
    u = ctkrs.Step(0, 1)
    assert ctkrs.identify(t, y, u, orders=(1,), noise="white", baseline="rest").baseline == pytest.approx(np.mean(y[t <= 0]))
    m = ctkrs.identify(t, y, u, orders=(1,), noise="white")
    assert abs(m.baseline - 3.0) <= 3 * m.baseline_std < 0.01
    assert ctkrs.identify(t, y, u, baseline=2.5, orders=(1,), noise="white").baseline == 2.5
    assert ctkrs.identify(t, y, u, baseline=None, orders=(1,), noise="white").baseline == 0.0


def test_bound_is_reported_and_warned():
    t = np.linspace(0, 10, 200)
    y = 1 - np.exp(-t / 3) + 0.01 * np.random.default_rng(0).standard_normal(200)
    # A box that excludes the likelihood optimum: the model must say it sits on the bound.
    with pytest.warns(ctkrs.BoundWarning, match="beta_upper"):
        m = ctkrs.identify(t, y, ctkrs.Step(0, 1), orders=(1,), beta_bounds=(0.001, 0.002))
    assert m.at_bound["beta_upper"]
    assert m.beta == pytest.approx(0.002)


def test_unsorted_repeated_times_give_same_model(paper_uniform):
    t, y, _ = paper_uniform
    t, y = t[::4], y[::4]
    perm = np.random.default_rng(5).permutation(t.size)
    a = ctkrs.identify(t, y, STEP, orders=(2,))
    b = ctkrs.identify(t[perm], y[perm], STEP, orders=(2,))
    assert a.beta == b.beta and a.lam == b.lam
    # White noise for the duplicated record: exact copies are perfectly correlated noise, which
    # noise="auto" rightly models with an OU term at its shortest correlation time.
    # Under white noise, exact copies make the innovations non-white (the second copy is predicted
    # exactly): a NoiseWarning, and only that.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.simplefilter("ignore", ctkrs.NoiseWarning)
        c = ctkrs.identify(np.repeat(t, 2), np.repeat(y, 2), STEP, orders=(2,), noise="white")
    assert not c.residuals().whiteness.white
    assert c.n_samples == 2 * a.n_samples
    assert c.dc_gain == pytest.approx(a.dc_gain, rel=0.02)


def test_long_record_coarse_then_full_search():
    """Above 20000 samples the search starts on a subsample and ends on the full record."""
    from conftest import paper_record

    t, y, y0 = paper_record(30000, uniform=False, seed=9)
    m = ctkrs.identify(t, y, STEP)
    assert m.method == "structured" and m.converged
    idx = np.linspace(0, t.size - 1, 3000).astype(int)
    assert ctkrs.fit_index(m.predict(t[idx]), y0[idx]) >= 99.0
    assert m.dc_gain == pytest.approx(40.0, rel=0.01)
    # The returned point is a stationary point of the full-record likelihood.
    from ctkrs import _core

    # on y less the mean at rest, with the offset integrated out (docs/method.md section 12)
    yr = y - np.mean(y[t <= 0.5])
    f, g = _core.profiled_cost(t, yr, ("step", [0.5], [1.25]), m.order, m.beta, m.tau / m.lam / _scale(m), "structured",
                               offset=True)
    # relative gradient (issue 16): the refinement stops at 1e-7
    assert max(abs(g[0]), abs(g[1])) <= 1e-6 * max(abs(f), t.size)
    assert f == pytest.approx(m.neg_log_likelihood, rel=1e-9)


def _scale(m):
    """The kernel scale of r: mean diagonal of O at lam = 1 over 64 evenly spaced samples."""
    from ctkrs import _core

    n = m.t.size
    idx = [j * (n - 1) // 63 for j in range(64)]
    ts = m.t[idx]
    o = _core.cross_kernel(ts, ("step", [0.5], [1.25]), ts, ("step", [0.5], [1.25]), m.order, 1.0, m.beta)
    return float(np.mean(np.diag(o)))


def _staircase_response(t, times, deltas):
    """Noise-free output of the paper's G0 to steps `deltas` at `times` (superposed step responses)."""
    import control

    from conftest import paper_system

    fine = np.linspace(0.0, 10.0, 40001)
    _, s = control.step_response(paper_system(), T=fine)
    return sum(dk * np.interp(np.clip(t - tk, 0.0, None), fine, s) for tk, dk in zip(times, deltas))


def test_multistep_paper_scenario():
    """Issue 6 acceptance: the paper's G0 under a four-level staircase, 1000 samples, 2 % noise,
    FIT >= 97 % against the noise-free response; then the model predicts the response to another
    staircase (new switching times and levels)."""
    rng = np.random.default_rng(6)
    t = np.linspace(0.0, 10.0, 1000)
    u = ctkrs.PiecewiseConstant([0.5, 3.0, 5.5, 8.0], [1.25, -0.5, 0.75, 0.25], initial=0.0)
    times, deltas = zip(*u.steps())
    y0 = _staircase_response(t, times, deltas)
    y = y0 + 0.02 * np.max(np.abs(y0)) * rng.standard_normal(t.size)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        m = ctkrs.identify(t, y, u)
    live = t > 0.5
    assert ctkrs.fit_index(m.predict(t)[live], y0[live]) >= 97.0
    assert m.dc_gain == pytest.approx(40.0, rel=0.02)
    v = ctkrs.PiecewiseConstant([0.2, 1.7, 4.1, 6.6], [-1.0, 0.5, 1.5, -0.25], initial=0.0)
    vt, vd = zip(*v.steps())
    assert ctkrs.fit_index(m.predict(t, input=v), _staircase_response(t, vt, vd)) >= 97.0
    # the superposed eq. 19: one Pade block per switch (measured 0.2 %)
    assert m.rational_model().hinf_error <= 1e-2


def test_version_1_model_files_still_load(paper_uniform, tmp_path):
    """Format 2 added the noise model, format 3 the baseline's std (issue 15), format 4 the kernel
    (issue 22); a file written before them (version 1, no "noise", "baseline_std" or "kernel") loads
    as white noise and the stable spline, gives the same responses, and its bands (recomputed from
    the saved record) omit the baseline's unknown error."""
    t, y, _ = paper_uniform
    m = ctkrs.identify(t[::4], y[::4], STEP, orders=(2,), noise="white")
    d = m.to_dict()
    assert d["version"] == 7 and d["noise"]["model"] == "white" and d["baseline_std"] > 0
    assert d["kernel"] == {"family": "ss", "ratio": 0.0}
    d["version"] = 1
    del d["noise"], d["baseline_std"], d["kernel"]
    path = tmp_path / "v1.json"
    path.write_text(json.dumps(d))
    old = ctkrs.load(path)
    assert old.noise == "white" and old.tau_ou == 0.0 and old.baseline_std is None
    assert old.dc_gain == m.dc_gain
    np.testing.assert_array_equal(old.predict(t), m.predict(t))
    tt = np.linspace(0.5, 5.0, 4)
    _, s_old = old.step_response(tt, std=True)
    _, s_new = m.step_response(tt, std=True)
    assert np.all(s_old < s_new)
    without = ctkrs.KernelModel.from_dict({**m.to_dict(), "baseline_std": 0.0})
    np.testing.assert_allclose(s_old, without.step_response(tt, std=True)[1], rtol=1e-12)


def test_fit_over_the_whole_record():
    """Issue 17 C: a noisy static gain stepped mid-record. MATLAB compare's FIT counts every
    sample (the model predicts the baseline before the step): about 1 - 0.02 / 0.75; the samples
    after the step alone are noise around a constant, FIT near 0, and labelled as that variant."""
    t = np.linspace(0.0, 10.0, 400)
    y = np.where(t > 5.0, 1.5, 0.0) + 0.02 * np.random.default_rng(1).standard_normal(t.size)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a static gain puts beta on its upper bound
        m = ctkrs.identify(t, y, ctkrs.Step(5.0, 1.0), noise="white")
    y_hat = m.predict(t)  # the core's prediction, independent of fitted = y - tau c
    want = 100.0 * (1.0 - np.linalg.norm(y - y_hat) / np.linalg.norm(y - y.mean()))
    assert m.fit_percent == pytest.approx(want, abs=1e-6)
    assert 95.0 < m.fit_percent < 98.5  # 1 - 0.02 / 0.75 = 97.3 % for the exact model
    assert m.t_pre.size + m.n_samples == t.size and np.all(m.t_pre <= 5.0)
    assert f"FIT on the whole record (MATLAB compare convention) = {m.fit_percent:.2f} %" in m.summary()
    same = ctkrs.KernelModel.from_dict(json.loads(json.dumps(m.to_dict())))
    assert same.fit_percent == m.fit_percent
    d = m.to_dict()
    del d["pre"]
    old = ctkrs.KernelModel.from_dict(d)
    after = ctkrs.fit_index(m.fitted - m.baseline, m.y)
    assert old.fit_percent == after and abs(after) < 20.0
    assert f"FIT on the samples after the input starts = {after:.2f} %" in old.summary()


def test_input_before_the_first_sample_warns():
    """Issue 17 F: a step 50 s before the record (tau 20 s, gain 1). baseline 'rest' then takes the
    first sample, 1 - e^-2.5 = 0.918 of the response: the warning says so and the gain comes out
    small, as it implies; 'auto' estimates the offset with a flat prior, weakly determined (the
    warning says so) and its band says how weakly; a baseline given by the user is taken at rest
    and gives the gain."""
    t = np.linspace(0.0, 100.0, 300)
    y = 1.0 - np.exp(-(t + 50.0) / 20.0) + 0.002 * np.random.default_rng(5).standard_normal(t.size)
    u = ctkrs.Step(-50.0, 1.0)
    with pytest.warns(ctkrs.InputWarning, match=r"the input starts at t = -50, 50 time units before the first sample "
                      r"\(t = 0\): baseline 'rest' has no sample at rest and takes the output at the first sample") as rec:
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        m = ctkrs.identify(t, y, u, noise="white", baseline="rest")
    assert m.baseline == y[0] and f"({y[0]:g})" in str(rec[0].message)
    assert m.dc_gain < 0.2  # only the last 8 % of the response is left above that baseline
    with pytest.warns(ctkrs.InputWarning, match="baseline 'auto' has no sample at rest, so the offset is estimated "
                      "with a flat prior"):
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        ma = ctkrs.identify(t, y, u, noise="white")
    # the truth (gain 1, baseline 0) inside +-2 std, where 'rest' is off by 460 of its std
    assert abs(ma.dc_gain - 1.0) <= 2 * ma.dc_gain_std and abs(ma.baseline) <= 2 * ma.baseline_std
    assert abs(m.dc_gain - 1.0) > 100 * m.dc_gain_std
    with pytest.warns(ctkrs.InputWarning, match="the baseline 0 you gave is taken as the output at rest"):
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        m0 = ctkrs.identify(t, y, u, baseline=0.0, noise="white")
    assert m0.dc_gain == pytest.approx(1.0, abs=0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        warnings.simplefilter("error", ctkrs.InputWarning)  # a step at the first sample is no mistake
        ctkrs.identify(t, np.where(t > 0, 1.0 - np.exp(-t / 20.0), 0.0) + y - y, ctkrs.Step(0.0, 1.0), noise="white")
        tr = np.random.default_rng(3).uniform(0.0, 100.0, 300)  # random samples: the first is 0.11 s after the step, half a spacing
        ctkrs.identify(tr, 1.0 - np.exp(-tr / 20.0), ctkrs.Step(0.0, 1.0), noise="white")
    assert issubclass(ctkrs.InputWarning, UserWarning)


def test_datetime_times_are_refused_with_the_fix():
    """Issue 17 A: datetime64 times gave nonsense; now an InputError that says how to convert."""
    t = np.datetime64("2026-01-01T00:00:00") + (np.linspace(0, 10, 50) * 1e3).astype("timedelta64[ms]")
    with pytest.raises(ctkrs.InputError, match=r"holds datetimes: pass seconds, e.g. \(t - t\[0\]\)"):
        ctkrs.identify(t, np.linspace(0, 1, 50), STEP)
    with pytest.raises(ctkrs.InputError, match="holds time deltas"):
        ctkrs.identify(t - t[0], np.linspace(0, 1, 50), STEP)


def test_summary_of_a_noise_free_static_gain():
    """Issue 17 B: y = 1.5 * step is a valid model whose FIT is undefined (y constant after the
    step); summary() says so instead of raising."""
    t = np.linspace(-1.0, 10.0, 300)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = ctkrs.identify(t, np.where(t > STEP.time, 1.5, 0.0), STEP, noise="white")
    text = m.summary()
    # with the samples before the step, the whole record is not constant: FIT defined, noise-free ~100 %
    assert m.fit_percent > 99.9
    assert "FIT on the whole record (MATLAB compare convention) = " in text
    d = m.to_dict()
    del d["pre"]  # a model file of an older ctkrs: the samples after the step only, constant
    text = ctkrs.KernelModel.from_dict(d).summary()
    assert "FIT on the samples after the input starts = n/a (y is constant" in text
    assert m.dc_gain == pytest.approx(1.5 / STEP.amplitude, rel=1e-3)


# -- issue 25: the progress bar covers the whole call ------------------------------------------


def _recorded_bar(monkeypatch) -> list[tuple]:
    """Events of identify(progress=True): the bar's updates (count after, total, label), the end of the
    residual analysis, the bar's close and the warnings shown, in the order they happen."""
    import ctkrs._progress
    import ctkrs.residuals
    from tqdm.auto import tqdm

    events: list[tuple] = []

    class Recording(tqdm):
        def update(self, n=1):
            events.append(("update", self.n + n, self.total, self.postfix))
            return super().update(n)

        def close(self):
            if not self.disable:  # a closed bar is disabled: close again is a no-op
                events.append(("close",))
            return super().close()

    analyse = ctkrs.residuals.analyse

    def analysed(*a, **k):
        out = analyse(*a, **k)
        events.append(("residuals",))
        return out

    monkeypatch.setattr(ctkrs._progress, "tqdm", Recording)
    monkeypatch.setattr(ctkrs.residuals, "analyse", analysed)
    monkeypatch.setattr(warnings, "showwarning", lambda message, category, *a, **k: events.append(("warning", category)))
    return events


def test_progress_bar_covers_the_whole_call(monkeypatch, capsys):
    """One stage per order, then the residual check; monotone, and at its total once, after the residuals."""
    rec = datasets.tclab_step()
    events = _recorded_bar(monkeypatch)
    model = ctkrs.identify(rec.t, rec.y, rec.input, progress=True)
    updates = [e for e in events if e[0] == "update"]
    counts = [e[1] for e in updates]
    assert [e[2] for e in updates] == [4] * 4 and counts == [1, 2, 3, 4]  # monotone, at the total once
    kinds = [e[0] for e in events]
    assert kinds == ["update"] * 3 + ["residuals", "update", "close"], kinds
    assert updates[2][3] == "search q = 3" and updates[-1][3] == "done"
    err = capsys.readouterr().err
    assert "residual check" in err and "4/4 stages" in err and "search q = 2" in err
    assert model.to_dict() == ctkrs.identify(rec.t, rec.y, rec.input).to_dict()  # the same model, bar or none


def test_progress_holds_warnings_until_the_bar_closes(monkeypatch):
    """Warnings printed mid-bar would share its line: they are shown after it closes, each once."""
    rec = datasets.tclab_step()
    events = _recorded_bar(monkeypatch)
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        ctkrs.identify(rec.t, rec.y, rec.input, noise="white", progress=True)  # beta on its bound, coloured residuals
    kinds = [e[0] for e in events]
    assert kinds[-3:] == ["close", "warning", "warning"], kinds
    assert {e[1] for e in events[-2:]} == {ctkrs.BoundWarning, ctkrs.NoiseWarning}


def test_progress_stages_declared_by_the_caller():
    """A caller's bar carries identify's stages and then its own; out of order is a bug."""
    from ctkrs._progress import Stages
    from ctkrs.identify import progress_stages

    rec = datasets.tclab_step()
    assert progress_stages([3, 1, 1]) == ["search q = 1", "search q = 3", "residual check"]
    for shown in (True, False):
        with Stages(progress_stages((1, 2)) + ["after"], desc="test", enabled=shown) as bar:
            ctkrs.identify(rec.t, rec.y, rec.input, orders=(1, 2), progress=bar)
            with bar.stage("after"):
                pass
    with pytest.raises(AssertionError), Stages(["a", "b"], desc="test", enabled=False) as bar:
        with bar.stage("b"):
            pass


# -- issue 25: identify without an input says what it assumes -----------------------------------


def _step_record() -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(-1.0, 10.0, 150)
    return t, np.where(t > 0, 1 - np.exp(-t / 2), 0.0) + 0.01 * np.random.default_rng(3).standard_normal(t.size)


def test_identify_without_input_warns_of_the_assumed_step():
    t, y = _step_record()
    with pytest.warns(ctkrs.AssumedInputWarning, match=r"unit step at t = 0.*input=ctkrs\.Step\(time, amplitude\)") as rec:
        m = ctkrs.identify(t, y, orders=(1,))
    assert [w.filename for w in rec] == [__file__]  # the caller's line
    assert issubclass(ctkrs.AssumedInputWarning, ctkrs.InputWarning)
    assert m.input == ctkrs.Step(0, 1)  # the documented default, kept
    with pytest.raises(ctkrs.InputError, match="orders"):  # a bad argument is reported first, not the assumption
        ctkrs.identify(t, y, orders=(0,))


def test_identify_with_an_input_does_not_warn_of_it():
    t, y = _step_record()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a = ctkrs.identify(t, y, ctkrs.Step(), orders=(1,))  # the default's value, passed: no assumption
        b = ctkrs.identify(t, y, input=ctkrs.Step(0, 1), orders=(1,))
    with pytest.warns(ctkrs.AssumedInputWarning):
        c = ctkrs.identify(t, y, orders=(1,))
    assert a.to_dict() == b.to_dict() == c.to_dict()


def test_an_input_logged_at_the_sample_times_is_named_in_the_noise_warning():
    # A PRBS (1 s clock) into 2 / (s^2 + 1.2 s + 1) at 3000 random times over 200 s, identified once
    # with its own switch times and once as logged with the output (each switch at the first sample
    # after it): the late switches leave correlated residuals and a worse model, and the warning says
    # why (measured: FIT 99.88 % against 89.96 %, p = 0.041 against 2e-34).
    import control

    from ctkrs.simulate import simulate

    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0.0, 200.0, 3000))
    u = ctkrs.PiecewiseConstant(np.arange(1.0, 200.0), rng.choice([-1.0, 1.0], 199), initial=0.0)
    y0 = simulate(control.tf([2.0], [1.0, 1.2, 1.0]), t, u)
    y = y0 + 0.01 * np.abs(y0).max() * rng.standard_normal(t.size)
    seen = u(t)
    k = np.flatnonzero(np.diff(seen) != 0) + 1
    logged = ctkrs.PiecewiseConstant(t[k], seen[k], initial=0.0)
    true = ctkrs.identify(t, y, u)  # no warning (filterwarnings = error)
    with pytest.warns(ctkrs.NoiseWarning, match="every switch of the input is at a sample time"):
        late = ctkrs.identify(t, y, logged)
    assert ctkrs.fit_index(late.predict(t), y0) < 95.0 < ctkrs.fit_index(true.predict(t), y0)
