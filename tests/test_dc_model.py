"""identify(kernel="dc"): the DC kernel through the one model handle (docs/method.md section 13).

Its bands come from the model's own kernel, checked against a posterior written here by
quadrature of k(t, s) = exp(-beta (t + s) / 2) exp(-gamma |t - s|); dense against structured;
the model file keeps the kernel; the rational model realises the DC estimate."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import ctkrs

GL_X, GL_W = np.polynomial.legendre.leggauss(40)


def gauss(lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    return lo + (hi - lo) * (GL_X + 1) / 2, (hi - lo) / 2 * GL_W


def pieces(lo: float, hi: float, cut: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Gauss-Legendre nodes on [lo, hi], split at ``cut`` where the integrand has a kink."""
    if lo < cut < hi:
        return [gauss(lo, cut), gauss(cut, hi)]
    return [gauss(lo, hi)] if hi > lo else []


def dc_step_cov(a: float, b: float, lam: float, beta: float, gamma: float) -> float:
    """lam int_0^a int_0^b k(u, v) dv du: Cov(S(a), S(b)) of the step responses, by nested
    quadrature (inner split at v = u, outer at u = b, the kinks)."""
    total = 0.0
    for u, wu in pieces(0.0, a, b):
        for ui, wi in zip(u, wu):
            for v, wv in pieces(0.0, b, ui):
                total += wi * np.sum(wv * np.exp(-beta * (ui + v) / 2 - gamma * np.abs(ui - v)))
    return lam * total


def reference_step_std(m: ctkrs.KernelModel, at: np.ndarray) -> np.ndarray:
    """Posterior std of the step response at ``at`` for a unit step at 0, white noise tau."""
    gamma = m.ratio * m.beta
    cov = lambda a, b: dc_step_cov(a, b, m.lam, m.beta, gamma)  # noqa: E731
    t = m.t
    S = np.array([[cov(a, b) for b in t] for a in t]) + m.tau * np.eye(t.size)
    K = np.array([[cov(a, b) for b in t] for a in at])
    prior = np.array([cov(a, a) for a in at])
    return np.sqrt(prior - np.einsum("ij,ij->i", K, np.linalg.solve(S, K.T).T))


def record(n: int, seed: int, span: float = 12.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.05, span, n))
    y = 1.5 * (1 - np.exp(-t / 1.5) * (1 + t / 1.5)) + 0.02 * rng.standard_normal(n)
    return t, y


def identify(t, y, **kw) -> ctkrs.KernelModel:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        return ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), baseline=0.0, kernel="dc", **kw)


def test_dc_bands_match_the_quadrature_posterior():
    t, y = record(14, 1)
    m = identify(t, y, noise="white", method="dense")
    assert m.kernel == "dc" and m.order == 1
    at = np.array([0.3, 2.0, 7.0])
    _, std = m.step_response(at, std=True)
    np.testing.assert_allclose(std, reference_step_std(m, at), rtol=1e-7)
    # the stable spline's band at the same (lam, beta) differs: the bands use the model's kernel
    ss = ctkrs.KernelModel.from_dict({**m.to_dict(), "kernel": {"family": "ss", "ratio": 0.0}})
    assert np.max(np.abs(ss.step_response(at, std=True)[1] / std - 1)) > 1e-3


@pytest.mark.parametrize("noise", ["white", "ou"])
def test_dc_structured_equals_dense_at_the_same_hyperparameters(noise):
    t, y = record(300, 2)
    m = identify(t, y, noise=noise, method="structured")
    assert m.kernel == "dc" and m.noise == noise
    dense = ctkrs.KernelModel.from_dict({**m.to_dict(), "method": "dense"})
    at = np.array([0.0, 0.5, 3.0, 11.0, 30.0])
    for f in ("impulse_response", "step_response"):
        (a, sa), (b, sb) = getattr(m, f)(at, std=True), getattr(dense, f)(at, std=True)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max())
        np.testing.assert_allclose(sa, sb, rtol=1e-8)
    np.testing.assert_allclose(m.dc_gain_std, dense.dc_gain_std, rtol=1e-8)
    ra, rb = m.residuals(), dense.residuals()
    np.testing.assert_allclose(ra.e, rb.e, rtol=1e-7, atol=1e-9 * np.abs(rb.e).max())
    np.testing.assert_allclose(ra.z, rb.z, rtol=1e-7, atol=1e-9)


def test_dc_model_file_round_trip(tmp_path):
    t, y = record(200, 3)
    m = identify(t, y, noise="white")
    path = tmp_path / "dc.json"
    m.save(path)
    back = ctkrs.load(path)
    assert (back.kernel, back.ratio, back.beta) == (m.kernel, m.ratio, m.beta)
    at = np.linspace(0, 15, 7)
    np.testing.assert_array_equal(back.step_response(at, std=True)[1], m.step_response(at, std=True)[1])
    np.testing.assert_array_equal(back.predict(at), m.predict(at))
    assert "DC kernel, gamma / beta" in back.summary()


def test_dc_rational_model_is_the_realised_estimate():
    t, y = record(250, 4)
    m = identify(t, y, noise="white")
    rm = m.rational_model()
    # Pade's closed form is the stable spline's: the DC estimate is realised from g_hat
    assert rm.method == "fit" and rm.pade_order == 0
    assert rm.hinf_error < 1e-2
    w = np.logspace(-2, 1, 30)
    import control

    g = np.squeeze(control.frequency_response(rm.ss, w).complex)
    exact = m.frequency_response(w)
    assert np.max(np.abs(g - exact)) <= 1e-2 * np.max(np.abs(exact))


def test_kernel_choice_is_checked_and_auto_picks_by_likelihood():
    t, y = record(200, 5)
    ss = ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), baseline=0.0, noise="white", kernel="ss")
    dc = identify(t, y, noise="white")
    auto = ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), baseline=0.0, noise="white", kernel="auto")
    # "auto" charges DC ln n for its extra hyperparameter (docs/method.md section 13)
    want = dc if dc.neg_log_likelihood + np.log(t.size) < ss.neg_log_likelihood else ss
    assert auto.kernel == want.kernel and auto.neg_log_likelihood == pytest.approx(want.neg_log_likelihood, rel=1e-9)
    with pytest.raises(ctkrs.InputError, match="kernel"):
        ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), kernel="tc")
    with pytest.raises(ctkrs.InputError, match="one input"):
        ctkrs.identify(t, y, [ctkrs.Step(0.0, 1.0), ctkrs.Step(5.0, 1.0)], kernel="dc")


def test_dc_with_the_progress_bar_is_the_same_fit(capsys):
    t, y = record(150, 6)
    quiet = identify(t, y, noise="white")
    shown = identify(t, y, noise="white", progress=True)
    assert shown.kernel == "dc" and shown.neg_log_likelihood == quiet.neg_log_likelihood
    assert "100%" in capsys.readouterr().err


def test_gamma_over_beta_on_its_bound_is_reported():
    """A first-order plant: DC's optimum is the rank-one prior (gamma / beta on its lower bound),
    which the model records and the BoundWarning explains; the spline has no such bound."""
    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(0, 20, 400))
    y = 2 * (1 - np.exp(-t / 2.0)) + 0.02 * rng.standard_normal(t.size)
    with pytest.warns(ctkrs.BoundWarning, match="rank-one prior"):
        m = ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), noise="white", kernel="dc")
    assert m.at_bound["ratio_lower"] and not m.at_bound["ratio_upper"]
    assert m.ratio == pytest.approx(1e-3)
    ss = ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), noise="white", orders=(1,))
    assert "ratio_lower" not in ss.at_bound


def test_cli_identifies_with_the_dc_kernel(tmp_path, capsys):
    from ctkrs import cli

    t, y = record(120, 7)
    csv = tmp_path / "log.csv"
    csv.write_text("t,y\n" + "\n".join(f"{a:.17g},{b:.17g}" for a, b in zip(t, y)) + "\n")
    out = tmp_path / "m.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        assert cli.main(["identify", str(csv), "--time", "t", "--output", "y", "--step-time", "0", "--amplitude", "1",
                         "--kernel", "dc", "--noise", "white", "--baseline", "0", "--no-rational",
                         "--json", str(out)]) == 0
    m = ctkrs.load(out)
    assert m.kernel == "dc"
    assert m.dc_gain == pytest.approx(identify(t, y, noise="white").dc_gain, rel=1e-12)
    assert "DC kernel, gamma / beta" in capsys.readouterr().out


def test_the_prior_is_named_in_the_figures_and_compare():
    t, y = record(150, 8)
    dc = identify(t, y, noise="white")
    assert dc.prior_label == f"DC, gamma / beta = {dc.ratio:.3g}"
    assert ctkrs.compare((t, y, ctkrs.Step(0.0, 1.0)), dc).names[0] == f"ctkrs ({dc.prior_label})"
    ss = ctkrs.identify(t, y, ctkrs.Step(0.0, 1.0), baseline=0.0, noise="white", orders=(2,))
    assert ss.prior_label == "q = 2"
