"""model.transfer_function on the paper's scenario (issue 4 acceptance, paper section 4.1)."""

import control
import numpy as np
import pytest

import ctkrs


@pytest.fixture(scope="module")
def model(paper_uniform):
    t, y, _ = paper_uniform
    return ctkrs.identify(t, y, ctkrs.Step(0.5, 1.25))


def test_rational_model_is_stable_and_accurate(model):
    rm = model.rational_model()
    assert np.all(control.poles(rm.tf).real < 0)
    assert rm.hinf_error is not None and rm.hinf_error <= 0.01
    assert rm.tf_hinf_error is not None and rm.tf_hinf_error <= 0.01
    assert 1 <= rm.pade_order <= 25
    w = np.logspace(-2, 3, 50)
    exact = model.frequency_response(w)
    approx = np.array([complex(rm.tf(1j * x)) for x in w])
    assert np.max(np.abs(approx - exact)) <= 0.01 * np.max(np.abs(exact))


def test_reduced_third_order_keeps_the_step_response(model, paper_uniform):
    t, _, y0 = paper_uniform
    tf = model.transfer_function(reduce=3)
    assert len(control.poles(tf)) == 3 and np.all(control.poles(tf).real < 0)
    fine = np.linspace(0, 9.5, 19001)
    _, yr = control.step_response(tf * 1.25, T=fine)
    y_hat = model.baseline + np.interp(np.clip(t - 0.5, 0, None), fine, yr)
    assert ctkrs.fit_index(y_hat, y0) >= 95.0
    assert control.dcgain(tf) == pytest.approx(model.dc_gain, rel=0.01)
