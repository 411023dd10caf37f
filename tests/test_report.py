"""model.report() (issue 17, feature 2): the typed record's figures against independent
computations, the dead time against the closed form of a delayed first-order plant, to_dict, and
summary() printing it."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

import ctkrs
from ctkrs.report import ModelReport, dead_time


@pytest.fixture(scope="module")
def delayed():
    """K e^(-L s) / (T s + 1), K = 2, L = 2 s, T = 5 s, a unit step at t = 0, white noise 0.01."""
    t = np.linspace(-5.0, 40.0, 900)
    y0 = np.where(t > 2.0, 2.0 * (1.0 - np.exp(-(t - 2.0) / 5.0)), 0.0)
    y = 1.0 + y0 + 0.01 * np.random.default_rng(11).standard_normal(t.size)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        m = ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), noise="white")
    return t, y, m


def test_report_figures(delayed):
    t, y, m = delayed
    r = m.report()
    assert isinstance(r, ModelReport)
    assert r.fit_percent == m.fit_percent and r.fit_scope == m.fit_scope
    y_hat = m.predict(t)  # the core's prediction at every sample, the baseline before the step
    assert r.mse == pytest.approx(float(np.mean((y - y_hat) ** 2)), rel=1e-9)
    assert r.fit_percent == pytest.approx(ctkrs.fit_index(y_hat, y), abs=1e-9)
    assert r.noise_std == pytest.approx(0.01, rel=0.1) and r.noise_std == math.sqrt(m.tau)
    assert r.output_noise_std == math.sqrt(m.tau + m.tau_ou)
    assert r.neg_log_likelihood == m.neg_log_likelihood and r.dc_gain == pytest.approx(2.0, rel=0.02)
    assert r.dc_gain_std == m.dc_gain_std and abs(r.dc_gain - 2.0) < 4 * r.dc_gain_std
    assert f"DC gain = {r.dc_gain:.6g} +- {2 * r.dc_gain_std:.2g} (2 std, posterior)" in r.text()
    assert [row.order for row in r.per_order] == [1, 2, 3]
    chosen = [row for row in r.per_order if row.chosen]
    assert len(chosen) == 1 and chosen[0].order == m.order
    assert chosen[0].neg_log_likelihood == pytest.approx(min(row.neg_log_likelihood for row in r.per_order))
    assert r.at_bound == dict(m.at_bound)
    d = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert d["fit_percent"] == r.fit_percent and d["per_order"][0]["order"] == 1 and d["dead_time"] == r.dead_time


def test_dead_time_of_a_delayed_lag(delayed):
    """A constant band b: the true response 2 (1 - e^(-(t - 2) / 5)) leaves it at 2 - 5 ln(1 - b / 2).
    The report's band is 2 posterior std of the response: the estimate is significantly nonzero
    from a little after the true delay of 2 s."""
    _, _, m = delayed
    band = 2.0 * math.sqrt(m.tau)
    want = 2.0 - 5.0 * math.log(1.0 - band / 2.0)
    assert dead_time(m, band) == pytest.approx(want, abs=0.1)  # the kernel estimate rounds the corner a little
    assert dead_time(m, 10.0) is None  # a band above the whole response is never left
    assert dead_time(m, 0.0) < 1.0
    r = m.report()
    lags = np.linspace(0.0, 35.0, 4000)
    mean, sd = m.step_response(lags, std=True)
    assert r.dead_time_band is None and 1.8 < r.dead_time < 2.6
    assert r.noise_band == 2.0 * r.output_noise_std
    assert r.dead_time_noise == pytest.approx(2.0 - 5.0 * math.log(1.0 - r.noise_band / 2.0), abs=0.1)
    assert np.all(np.abs(mean[lags < r.dead_time - 0.01]) <= 2.0 * sd[lags < r.dead_time - 0.01])
    assert np.abs(mean[lags > r.dead_time + 0.01][0]) > 2.0 * sd[lags > r.dead_time + 0.01][0]


def test_summary_prints_the_report(delayed):
    """The summary's sentences, against counts and figures computed here (issue 25: the samples
    before the input were dropped silently, the dead-time sentence, units)."""
    t, _, m = delayed
    r = m.report()
    text = m.summary()
    assert text == r.text() == r.text("s")
    assert r.n_samples == int(np.sum(t > 0.0)) == 800 and r.n_before == int(np.sum(t <= 0.0)) == 100
    assert (f"KernelModel: stable-spline order q = {m.order} ({m.method} path), 800 samples after the input starts "
            "and 100 at or before it (at rest, used for the baseline and counted in the FIT)") in text
    assert f"FIT on the whole record (MATLAB compare convention) = {r.fit_percent:.2f} %, MSE {r.mse:.4g}" in text
    assert (f"  dead time: the estimated response leaves its +-2 posterior std band {r.dead_time:.4g} s after the "
            f"input starts and rises above the noise (+-{r.noise_band:.3g}, twice the output noise std) "
            f"{r.dead_time_noise:.4g} s after the input starts\n") in text
    assert f"q = {m.order} (chosen): {m.neg_log_likelihood:.6g}" in text
    # the time unit labels every time and rate
    minutes = r.text("min")
    assert f"beta = {m.beta:.6g} 1/min" in minutes and f"{r.dead_time:.4g} min after the input starts" in minutes
    assert " s " not in minutes and not minutes.endswith(" s")


def test_summary_of_coloured_noise_has_units():
    """The OU term's correlation time is a time (issue 25: "ell = 22.68" without a unit)."""
    from ctkrs import datasets

    rec = datasets.tclab_step()
    m = ctkrs.identify(rec.t, rec.y, rec.input)
    assert m.noise == "ou"
    text = m.summary()
    assert f"coloured (OU) noise: std {math.sqrt(m.tau_ou):.4g}, correlation time ell = {m.ell:.4g} s\n" in text
    assert "1000 samples after the input starts and 1 at or before it" in text


def test_a_model_file_without_the_samples_at_rest_says_so(delayed):
    import dataclasses

    _, _, m = delayed
    old = dataclasses.replace(m, t_pre=None, y_pre=None)
    r = old.report()
    assert r.n_before is None and r.fit_scope == ctkrs.metrics.AFTER_START
    assert "800 samples after the input starts (this older model file did not keep those before it)" in r.text()


@pytest.fixture(scope="module")
def resonance():
    """4 / (s^2 + 0.4 s + 4) (wn 2 rad/s, zeta 0.1) from rest, a unit step at t = 0, noise 0.01."""
    import control

    t = np.linspace(0.0, 30.0, 600)
    _, y0 = control.step_response(control.tf([4.0], [1.0, 0.4, 4.0]), T=t)
    return ctkrs.identify(t, y0 + 0.01 * np.random.default_rng(0).standard_normal(t.size), ctkrs.Step(0.0, 1.0))


def test_cli_report_rejects_a_reduction_beyond_its_tolerance(resonance):
    """Issue 25: a reduced model 191 % off was printed as the result. A one-state reduction of a
    resonance is far off: reported as rejected with its error, no G_r; the rational model it came
    from is named for what it is (a realisation before reduction), after the reduced model."""
    from ctkrs import analysis
    from ctkrs.report import full_summary
    from ctkrs.metrics import relative_hinf

    chk = analysis.rational_check(resonance, reduce=1)
    assert chk.reduced_order == 1 and chk.rejected
    # the error stated is the one measured: max |G_r - G| / max |G| on the check's grid
    g1 = ctkrs.frequency.frequency_response(chk.reduced, chk.omega)
    assert chk.reduced_error == pytest.approx(relative_hinf(g1, resonance.frequency_response(chk.omega)), rel=1e-12)
    assert chk.reduced_error > analysis.ACCURATE_HINF
    text = full_summary(resonance, check=chk)
    assert (f"  reduced transfer function: rejected (1 state, balanced truncation of the rational model below, "
            f"section 3.5, 1 state requested; relative H-inf error {analysis.format_percent(chk.reduced_error)} vs the "
            "exact eq. 19, beyond the 10 % tolerance; its output fits the whole record") in text
    assert "G_r(s)" not in text and "reduced model poles" not in text and "1 states" not in text
    full = text.index("  rational model before reduction (")
    assert full > text.index("reduced transfer function") and f": {chk.full_order} states," in text[full:]
    # accepted: the default reduction, within the tolerance, printed as the model, strictly proper as its source
    ok = analysis.rational_check(resonance)
    assert ok.accurate and not ok.rejected
    assert float(ok.full.D[0, 0]) == 0.0 and float(ok.reduced.D[0, 0]) == 0.0
    good = full_summary(resonance, check=ok)
    assert "    G_r(s) = " in good and f"within the 10 % tolerance" in good
    assert analysis.states(1) == "1 state" and analysis.states(4) == "4 states"


def test_figure_panels(resonance):
    """The model figure (issue 25): a step-response panel with its band, the residual
    autocorrelation beside the whiteness verdict, a titled phase axis; a rejected reduction named
    in the legend but not drawn."""
    from matplotlib.figure import Figure

    from ctkrs import analysis
    from ctkrs.plotting import model_figure

    chk = analysis.rational_check(resonance, reduce=1)
    fig = model_figure(resonance, check=chk)
    assert isinstance(fig, Figure)
    by_title = {ax.get_title(): ax for ax in fig.axes}
    w = resonance.residuals().whiteness
    acf_title = (f"residual autocorrelation: {'white' if w.white else 'NOT white'}, p = {w.p_value:.3g}\n"
                 f"(Ljung-Box on {w.dof} lags of the innovations, 1 % level)")
    assert w.white and acf_title in by_title
    bars = by_title[acf_title].collections[0].get_segments()
    np.testing.assert_allclose([seg[1][1] for seg in bars], w.acf, rtol=1e-12)
    step = by_title["estimated unit-step response s(t)"]
    band = step.collections[0].get_paths()[0].vertices[:, 1]
    from ctkrs.plotting import BAND_POINTS

    lags = step.collections[0].get_paths()[0].vertices[1:BAND_POINTS + 1, 0]
    mean, sd = resonance.step_response(lags, std=True)
    assert band.max() == pytest.approx(float(np.max(mean + 2 * sd)), rel=1e-9)
    assert "Bode phase (same curves)" in by_title
    mag = by_title["Bode magnitude: exact transfer function (eq. 19) and rational models"]
    labels = [t.get_text() for t in mag.get_legend().get_texts()]
    rejected = [lab for lab in labels if lab.startswith("reduced, 1 state (requested, sec. 3.5)")]
    assert rejected and rejected[0].endswith("> 10 %: rejected, not drawn")
    drawn = [ln for ln in mag.get_lines() if len(ln.get_xdata())]
    assert all(not ln.get_label().startswith("reduced") for ln in drawn)
    assert any(ln.get_label().startswith(f"rational before reduction, {chk.full_order} states") for ln in drawn)
