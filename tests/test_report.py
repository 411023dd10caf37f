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
    _, _, m = delayed
    r = m.report()
    text = m.summary()
    assert text == r.text()
    assert f"FIT on the whole record (MATLAB compare convention) = {r.fit_percent:.2f} %" in text
    assert (f"dead time = {r.dead_time:.4g} (first lag where the estimated response leaves +-2 posterior std of it; "
            f"{r.dead_time_noise:.4g} above +-{r.noise_band:.3g}, twice the output noise std)") in text
    assert f"q = {m.order} (chosen): {m.neg_log_likelihood:.6g}" in text
    assert f"dead time = {r.dead_time:.4g} s (first lag" in r.text("s")
