"""Student-t white noise through identify (issue 23 item 1, docs/method.md section 14): the raw
bundled TCLab file with its sensor dropout, the paper scenario with glitches, clean records, the
file round trip, the summary and the figure."""

import json
import warnings

import control
import numpy as np
import pytest

import ctkrs
from ctkrs import Step, datasets
from ctkrs.errors import InputError, NoiseWarning
from ctkrs.simulate import simulate


@pytest.fixture(scope="module")
def raw_tclab():
    rec = datasets.tclab_step(remove_dropout=False)
    with warnings.catch_warnings():
        # the residual whiteness test fails at 1 % on this record (p = 0.003; noted in issue 23)
        warnings.simplefilter("ignore", NoiseWarning)
        return ctkrs.identify(rec.t, rec.y, rec.input)


def test_raw_tclab_with_the_defaults_down_weights_the_dropout_alone(raw_tclab):
    m = raw_tclab
    assert m.noise in ("student", "ou+student")
    # the dropout: 21.2 degC at t = 93.8 s between 36.7 and 37.0
    assert m.outliers.size == 1 and abs(m.outliers[0] - 93.8) < 0.05
    assert abs(m.dc_gain / 0.31 - 1) < 0.02
    # FIT on the samples that are not outliers (97.5 % is the defaults' FIT without the dropout)
    assert m.fit_percent >= 97.0
    assert 2.5 <= m.nu <= 100 and np.all(m.weights > 0) and m.weights.size == m.t.size


def test_raw_tclab_summary_and_figure_name_the_outlier(raw_tclab):
    text = raw_tclab.summary()
    assert "1 sample down-weighted as outliers (t = 93.8" in text
    assert f"nu = {raw_tclab.nu:.3g}" in text
    assert f"less 1 outlier (Student-t noise) = {raw_tclab.fit_percent:.2f} %" in text
    fig = raw_tclab.plot()
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert "outliers (down-weighted): 1" in labels
    # the figure's FIT is the model's, also when the record is passed (as the CLI does)
    assert f"FIT {raw_tclab.fit_percent:.2f} % (whole record less 1 outlier)" in fig.axes[0].get_title()
    rec = datasets.tclab_step(remove_dropout=False)
    fig = raw_tclab.plot(rec.t, rec.y)
    assert f"FIT {raw_tclab.fit_percent:.2f} % (whole record less 1 outlier)" in fig.axes[0].get_title()
    # a validation record at the same times but other values marks nothing
    fig = raw_tclab.plot(rec.t, rec.y + 0.01)
    assert "outliers (down-weighted): 1" not in [ln.get_label() for ln in fig.axes[0].get_lines()]


def test_student_model_file_round_trip(raw_tclab, tmp_path):
    p = tmp_path / "m.json"
    raw_tclab.save(p)
    d = json.loads(p.read_text())
    assert d["version"] == 7 and d["noise"]["model"] == raw_tclab.noise and len(d["noise"]["weights"]) == raw_tclab.t.size
    back = ctkrs.load(p)
    assert back.noise == raw_tclab.noise and back.nu == raw_tclab.nu
    np.testing.assert_array_equal(back.weights, raw_tclab.weights)
    np.testing.assert_array_equal(back.outliers, raw_tclab.outliers)
    assert back.fit_percent == raw_tclab.fit_percent
    tg = np.linspace(0, 600, 50)
    np.testing.assert_array_equal(back.step_response(tg, std=True)[1], raw_tclab.step_response(tg, std=True)[1])


def test_clean_tclab_keeps_gaussian_noise():
    rec = datasets.tclab_step()
    m = ctkrs.identify(rec.t, rec.y, rec.input)
    assert m.noise in ("white", "ou") and m.outliers.size == 0 and m.weights is None and m.nu == 0


@pytest.mark.parametrize("seed, uniform", [(0, True), (1, False), (2, True)])
def test_paper_scenario_with_glitches(seed, uniform):
    t, y, y0 = datasets.paper_scenario(2000, uniform=uniform, seed=seed)
    rng = np.random.default_rng(seed)
    bad = np.sort(rng.choice(np.flatnonzero(t > 1.0), 4, replace=False))
    y = y.copy()
    y[bad] += rng.choice([-1, 1], 4) * 0.5 * np.max(np.abs(y0))  # 25 noise std
    m = ctkrs.identify(t, y, Step(0.5, 1.25))
    assert m.noise in ("student", "ou+student")
    np.testing.assert_array_equal(m.outliers, t[bad])
    assert abs(m.dc_gain / 40 - 1) < 0.02
    # a Gaussian model names the glitches and the fix
    with pytest.warns(ctkrs.OutlierWarning, match=f"{bad.size} samples look like glitches.*noise=\"auto\" or \"student\""):
        white = ctkrs.identify(t, y, Step(0.5, 1.25), noise="white")
    assert m.tau < 0.5 * white.tau


def test_clean_paper_scenarios_flag_nothing():
    flagged = 0
    for seed in range(12):
        t, y, _ = datasets.paper_scenario(1000, uniform=seed % 2 == 0, seed=100 + seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NoiseWarning)
            m = ctkrs.identify(t, y, Step(0.5, 1.25))
        flagged += m.outliers.size > 0
    assert flagged <= 1


def test_forced_student_on_the_dense_and_structured_paths_agree():
    t, y, y0 = datasets.paper_scenario(600, uniform=False, seed=5)
    y = y.copy()
    y[300] += 10.0
    d = ctkrs.identify(t, y, Step(0.5, 1.25), noise="student", method="dense", orders=(2,))
    s = ctkrs.identify(t, y, Step(0.5, 1.25), noise="student", method="structured", orders=(2,))
    # Both stop the reweighting when no weight moves by 1e-3 (student::WEIGHT_TOL), each near the same
    # fixed point from its own rounding: agreement to a few times that, not to the paths' 1e-9 (at equal
    # weights and hyperparameters, tests/student.rs).
    assert d.noise == s.noise == "student" and d.nu == s.nu
    np.testing.assert_allclose(d.weights, s.weights, atol=5e-3)
    assert abs(d.neg_log_likelihood - s.neg_log_likelihood) < 1e-3 * abs(d.neg_log_likelihood)
    assert abs(d.dc_gain / s.dc_gain - 1) < 1e-3
    np.testing.assert_array_equal(d.outliers, [t[300]])
    np.testing.assert_array_equal(s.outliers, [t[300]])


def test_student_noise_errors_say_what_to_use():
    t, y, _ = datasets.paper_scenario(300)
    with pytest.raises(InputError, match="'student', 'ou\\+student'"):
        ctkrs.identify(t, y, Step(0.5, 1.25), noise="huber")
    with pytest.raises(InputError, match="ou\\+student.*not available on the lag-grid path"):
        ctkrs.identify(t, y, Step(0.5, 1.25), noise="ou+student", method="grid")


G0 = datasets.paper_system()


def glitched_prbs(n, seed, share=0.005):
    """G0 under a PRBS (levels +-1, 0.05 s clock) at n random times over 10 s, 1 % noise (of the
    peak), and ``share`` of the samples glitched: half dropouts to 0, half spikes of +-20 noise std
    (exact: ctkrs.simulate.simulate). The times, the record, its noise-free output, the input, the glitched
    samples' indices and the noise std."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 10.0, n))
    switch = np.arange(0.05, 10.0, 0.05)
    u = ctkrs.PiecewiseConstant(switch, rng.choice([-1.0, 1.0], switch.size), initial=0.0)
    y0 = simulate(G0, t, u)
    sd = 0.01 * np.abs(y0).max()
    y = y0 + sd * rng.standard_normal(n)
    bad = np.sort(rng.choice(np.flatnonzero(t > 0.5), int(share * n), replace=False))
    half = bad.size // 2
    y[bad[:half]] = 0.0
    y[bad[half:]] += 20.0 * sd * rng.choice([-1.0, 1.0], bad.size - half)
    return t, y, y0, u, bad, sd


def test_a_glitched_log_on_the_lag_grid_down_weights_the_glitches():
    # issue 23's acceptance record, with a logged PRBS instead of a step: the lag grid's Student-t model
    t, y, y0, u, bad, sd = glitched_prbs(20_000, 1)
    # no warning: its residuals pass the whiteness test (p = 0.79; filterwarnings = error). They failed
    # it, glitched or clean (p = 0.008 and 0.001), when the noise-free output came from
    # python-control on a 40 001-point grid
    m = ctkrs.identify(t, y, u)
    assert m.method == "grid" and m.noise == "student"
    assert abs(m.dc_gain / float(control.dcgain(G0)) - 1) < 0.02
    assert ctkrs.fit_index(m.predict(t), y0) >= 98.0
    # every sample it down-weights is a glitch, and it finds those that stand out of the noise
    glitch = np.zeros(t.size, bool)
    glitch[bad] = True
    assert np.all(glitch[np.isin(t, m.outliers)])
    visible = bad[np.abs(y[bad] - y0[bad]) > 8 * sd]
    assert np.isin(t[visible], m.outliers).mean() >= 0.95
    # the residual tests, the bands and the file use the weights: the innovations are N(0, 1) but
    # for the heavier tails (unweighted, each glitch would add ~ 20^2 / n to their variance)
    z = m.residuals().z
    assert 0.8 < np.std(z) < 1.2 and np.abs(z).max() < 6.0
    _, std = m.predict(t[:50], std=True)
    assert np.all(np.isfinite(std) & (std > 0))
    back = ctkrs.model.KernelModel.from_dict(m.to_dict())
    np.testing.assert_array_equal(back.outliers, m.outliers)
    np.testing.assert_array_equal(back.predict(t[:50], std=True)[1], std)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NoiseWarning)
        white = ctkrs.identify(t, y, u, noise="white")
    assert m.tau < 0.5 * white.tau


def test_clean_logs_on_the_lag_grid_keep_gaussian_noise():
    for seed in range(4):
        t, y, _, u, _, _ = glitched_prbs(3000, 10 + seed, share=0.0)
        m = ctkrs.identify(t, y, u)
        assert m.method == "grid" and m.noise == "white" and m.outliers.size == 0, seed


def test_several_inputs_refuse_student_noise():
    t = np.linspace(0, 10, 400)
    y = np.tanh(t)
    with pytest.raises(InputError, match="several inputs have Gaussian noise only.*'student'"):
        ctkrs.identify(t, y, [Step(0.0, 1.0), Step(2.0, 1.0)], noise="student")
