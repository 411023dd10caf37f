"""The one home of each measure (ctkrs.metrics), of the search diagnostics' wording (ctkrs.diagnostics)
and of how the rational check chose its reduced order (analysis.ReducedBy): closed-form values,
and the old import paths are the same objects."""

from __future__ import annotations

import math
import sys
import warnings

import numpy as np
import pytest

import ctkrs
from ctkrs import analysis, diagnostics, frequency, metrics, plotting, transfer
from ctkrs.analysis import ReducedBy


def test_fit_closed_form():
    y, y_hat = np.array([0.0, 1.0, 2.0, 3.0]), np.array([0.0, 1.0, 2.0, 4.0])
    # ||y_hat - y|| = 1, ||y - mean y|| = sqrt(5)
    assert metrics.fit_index(y_hat, y) == pytest.approx(100.0 * (1.0 - 1.0 / math.sqrt(5.0)), rel=1e-15)
    assert metrics.fit_from_residual(y_hat - y, y) == metrics.fit_index(y_hat, y)
    assert metrics.fit_index(y, y) == 100.0
    assert math.isnan(metrics.fit_from_residual(np.ones(3), np.full(3, 2.0)))
    with pytest.raises(ctkrs.InputError, match="constant"):
        metrics.fit_index([1.0, 2.0, 3.0], [2.0, 2.0, 2.0])
    with pytest.raises(ctkrs.InputError, match="3 samples but y has 2"):
        metrics.fit_index([1.0, 2.0, 3.0], [1.0, 2.0])


def test_relative_hinf_closed_form():
    g, exact = np.array([1 + 1j, 2.0]), np.array([1.0, 2j])
    # max |g - exact| = |2 - 2j| = 2 sqrt 2, max |exact| = 2
    assert metrics.relative_hinf(g, exact) == pytest.approx(math.sqrt(2.0), rel=1e-15)
    assert metrics.relative_hinf(g, np.zeros(2)) == math.inf
    import control

    sys = control.tf([1.0], [1.0, 1.0])  # G(j w) = 1 / (1 + j w)
    w = np.array([0.0, 1.0])
    exact = np.array([1.0, 0.5 - 0.5j]) * 2.0  # twice G: the error is max |G| / max |2 G| = 1/2
    assert frequency.relative_hinf_error(sys, w, exact) == pytest.approx(0.5, rel=1e-14)
    with pytest.raises(ctkrs.InputError, match="zero on the whole grid"):
        frequency.relative_hinf_error(sys, w, np.zeros(2))


def test_span_and_spacing_closed_form():
    t = np.array([0.0, 1.0, 1.0, 3.0, 6.0])
    # lags after 0.5: 0.5, 0.5, 2.5, 5.5; after 2: 1, 4 -> distinct 0.5, 1, 2.5, 4, 5.5
    assert metrics.span_and_spacing(t, [0.5, 2.0]) == (5.5, 1.5)
    assert metrics.span_and_spacing(np.array([3.0]), [1.0]) == (2.0, 2.0)  # one lag: the spacing is the span
    assert metrics.span_and_spacing(np.array([0.0]), [1.0]) == (1.0, 1.0)  # no lag at all


def test_one_object_behind_every_old_path():
    identify_module = sys.modules["ctkrs.identify"]  # ctkrs.identify is the function
    assert ctkrs.fit_index is identify_module.fit_index is metrics.fit_index
    assert transfer.relative_hinf_error is frequency.relative_hinf_error
    assert transfer.frequency_response is frequency.frequency_response
    assert transfer.bandwidth_grid is frequency.bandwidth_grid


def test_search_wording():
    assert diagnostics.search_notes({"beta_lower": False, "beta_upper": True}, False) == [
        "optimum on the search bound (beta_upper)",
        "optimiser did not converge",
    ]
    assert diagnostics.search_notes({"beta_lower": False}, True) == []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # stacklevel counts as if warnings.warn stood here: 1 is this line
        diagnostics.warn_search(stuck="order 2", bound="the optimum sits on the search bound (r_upper)", hits=["r_upper"],
                                stacklevel=1)
    assert [w.category for w in caught] == [ctkrs.ConvergenceWarning, ctkrs.BoundWarning]
    assert str(caught[0].message) == (
        "the hyperparameter optimiser did not converge for order 2; the best point found is returned "
        "(model.converged is False)"
    )
    # worded per bound: the upper noise bound says nothing about the record's length
    assert str(caught[1].message) == (
        "the optimum sits on the search bound (r_upper): the white-noise variance at its upper bound: the output is "
        "mostly noise; see model.at_bound"
    )
    assert all(w.filename == __file__ for w in caught)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        diagnostics.warn_search()
    assert caught == []


@pytest.fixture(scope="module")
def small_model(paper_uniform):
    t, y, _ = paper_uniform
    return ctkrs.identify(t[::4], y[::4], ctkrs.Step(0.5, 1.25))


def test_reduced_by(small_model):
    off = analysis.rational_check(small_model, build=False)
    assert not off.requested and off.reduced_by is None and off.full is None
    by_states = analysis.rational_check(small_model, reduce=2)
    assert by_states.requested and by_states.reduced_by is ReducedBy.STATES and by_states.reduced_order == 2
    threshold = analysis.rational_check(small_model, reduce=0.999999, max_states=None)
    assert threshold.reduced_by is ReducedBy.THRESHOLD
    assert threshold.reduced_order > 1, threshold.reduce_note  # so that a cap at 1 bites
    capped = analysis.rational_check(small_model, reduce=0.999999, max_states=1)
    assert capped.reduced_by is ReducedBy.CAPPED and capped.reduced_order == 1
    assert f"keeps {threshold.reduced_order} states, capped at 1" in capped.reduce_note
    labels = {}
    for name, chk in (("states", by_states), ("threshold", threshold), ("capped", capped)):
        fig = plotting.model_figure(small_model, check=chk)
        labels[name] = " | ".join(t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts())
    assert "(requested, sec. 3.5)" in labels["states"]
    assert "(threshold 0.999999, sec. 3.5)" in labels["threshold"]
    assert "(capped, sec. 3.5)" in labels["capped"]


def test_identify_warnings_point_at_the_caller():
    """identify and identify_many warn through diagnostics.warn_search: the warning is the
    caller's line, the message the one wording (advice included)."""
    t = np.linspace(0, 10, 200)
    y = 1 - np.exp(-t / 3) + 0.01 * np.random.default_rng(0).standard_normal(200)
    for call in (lambda: ctkrs.identify(t, y, ctkrs.Step(0, 1), orders=(1,), beta_bounds=(0.001, 0.002)),
                 lambda: ctkrs.identify_many([(t, y, ctkrs.Step())], orders=(1,), beta_bounds=(0.001, 0.002))):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            call()
        assert [w.category for w in caught] == [ctkrs.BoundWarning]
        assert caught[0].filename == __file__
        assert str(caught[0].message).endswith(
            ": beta at its upper bound: the response decays faster than the sampling resolves, or the output is "
            "static (pass beta_bounds to widen the search); see model.at_bound"
        )
