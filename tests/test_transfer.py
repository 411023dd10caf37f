"""Rational transfer function of the kernel estimate (issue 4).

Checks, in order: eq. 19 (Proposition 3) in the closed form used by
ctkrs.transfer against numerical quadrature of the Laplace integral, the
removable poles at s = -beta h, the Pade approximant of Theorem 2, the rational
model and its balanced reduction on the paper's simulated scenario, a suite
of random stable systems, and the Hankel fit of the TCLab record's rough
estimate. Coefficients c come from the dense reference
(tests/_dense_reference.py), never from ctkrs itself.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.integrate as si
import scipy.linalg as sla
from scipy.optimize import minimize_scalar
from slycot import ab13dd

import _dense_reference as ref
from ctkrs import _core, pade, reduction, transfer
from ctkrs.errors import InputError, NumericalError
from conftest import method_vectors

_P = np.polynomial.polynomial


# ---------------------------------------------------------------- helpers


def _lead_formula(s, c, t, *, steps=None, impulse=None, q, lam, beta):
    """The closed forms of ctkrs.transfer's notes, transcribed literally (T(-beta h) subtracted as written)."""
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    gam = ref.gammas(q)
    B = beta * (2 * q - 1)
    out = np.zeros(s.shape, dtype=complex)
    for d, amp in steps if steps is not None else [impulse]:
        live = t > d
        ci, a = c[live], t[live] - d

        def T(x):
            return np.exp(-np.outer(x, a)) @ (ci * np.exp(-B * a))

        for h in range(q):
            m = 2 * q - h - 1
            dT = T(s) - T(np.array([-beta * h + 0j]))
            if impulse is None:
                out += amp * gam[h] * (
                    dT / (beta * m * (s + beta * h))
                    + (ci.sum() - T(s)) * (s + 2 * beta * m) / (beta * m * (s + beta * m) * (s + B))
                )
            else:
                out += amp * gam[h] * (-dT / (s + beta * h) + T(s) / (s + beta * m))
    return lam * out


def _laplace_quadrature(g, s, kinks, rate):
    """int_0^oo g(t) exp(-s t) dt for several s at once (adaptive Gauss-Kronrod, split at the kinks of g).

    ``rate`` is the slowest decay of g(t) exp(-Re(s) t); the tail beyond 45/rate is below 1e-19.
    """
    s = np.asarray(s, dtype=complex)
    upper = max(kinks) + 45.0 / rate

    def f(x):
        e = g(x) * np.exp(-s * x)
        return np.concatenate([e.real, e.imag])

    val, _ = si.quad_vec(f, 0.0, upper, epsabs=0.0, epsrel=1e-12, points=sorted(kinks), limit=2000)
    return val[: s.size] + 1j * val[s.size :]


def _eval_ss(ss, s):
    """C (sI - A)^-1 B + D at complex s (dense solves)."""
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    n = ss.A.shape[0]
    M = s[:, None, None] * np.eye(n) - ss.A[None]
    x = np.linalg.solve(M, np.broadcast_to(ss.B.astype(complex), (s.size, n, 1)))
    return (ss.C @ x)[:, 0, 0] + ss.D[0, 0]


def _step_response(ss, lags):
    """Unit-step response at the lags, from matrix exponentials of [[A, B], [0, 0]]: one per lag,
    or for uniformly spaced lags a single one and the exact one-step recursion."""
    lags = np.asarray(lags, dtype=float)
    n = ss.A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = ss.A
    M[:n, n] = ss.B[:, 0]
    steps = np.diff(lags)
    if lags.size > 2 and np.allclose(steps, steps[0], rtol=1e-9, atol=0.0):
        E0, E = sla.expm(lags[0] * M), sla.expm(steps[0] * M)
        x = np.empty((lags.size, n))
        x[0] = E0[:n, n]
        for k in range(1, lags.size):
            x[k] = E[:n, :n] @ x[k - 1] + E[:n, n]
    else:
        x = sla.expm(lags[:, None, None] * M[None])[:, :n, n]
    return x @ ss.C[0] + ss.D[0, 0]


def _fit_index(y_hat, y):
    """Eq. 27."""
    return 100.0 * (1.0 - np.linalg.norm(y_hat - y) / np.linalg.norm(y - np.mean(y)))


def _hinf_norm(sys):
    """Exact L-infinity norm of a stable state-space system (SLICOT AB13DD)."""
    n = sys.A.shape[0]
    gpeak, _ = ab13dd("C", "I", "N", "D", n, 1, 1, sys.A, np.eye(n), sys.B, sys.C, sys.D)
    return float(gpeak)


def _modal_step_response(num, den, lags):
    """Unit-step response of a strictly proper num/den with simple poles, from its residues."""
    poles = np.roots(den)
    res = np.polyval(num, poles) / np.polyval(np.polyder(den), poles)
    return np.real(np.expm1(np.outer(lags, poles)) @ (res / poles))


def _tf_to_ss(num, den):
    """A state-space realisation of num/den (numpy order), for simulation."""
    return control.tf2ss(control.tf(num, den))


def _fit_hyper(t, y, tau, betas, *, q, steps=None, impulse=None, refine=False):
    """Hyperparameters for the tests: tau fixed at the noise variance, lam maximising the
    marginal likelihood (eq. 7) for each beta on the grid, then the best beta (optionally
    refined between its grid neighbours). One eigendecomposition of O(lam = 1) per beta."""

    def profile(beta):
        O1 = ref.output_kernel(t, steps=steps, impulse=impulse, q=q, lam=1.0, beta=beta)
        e, V = np.linalg.eigh(O1)
        e, z2 = np.maximum(e, 0.0), (V.T @ y) ** 2
        lam0 = (y @ y / y.size) / np.mean(np.diag(O1))

        def nll(log_lam):
            v = np.exp(log_lam) * e + tau
            return np.sum(z2 / v + np.log(v))

        bounds = (math.log(lam0) - 8, math.log(lam0) + 16)
        r = minimize_scalar(nll, bounds=bounds, method="bounded", options={"xatol": 1e-4})
        return r.fun, math.exp(r.x)

    betas = np.asarray(betas, dtype=float)
    fits = [profile(b) for b in betas]
    k = int(np.argmin([f for f, _ in fits]))
    best = (fits[k][0], betas[k], fits[k][1])
    if refine:
        lo, hi = betas[max(k - 1, 0)], betas[min(k + 1, betas.size - 1)]
        r = minimize_scalar(
            lambda lb: profile(math.exp(lb))[0], bounds=(math.log(lo), math.log(hi)), method="bounded", options={"xatol": 0.05}
        )
        if r.fun < best[0]:
            best = (r.fun, math.exp(r.x), profile(math.exp(r.x))[1])
    return best[1], best[2]


def _coefficients(t, y, tau, *, q, lam, beta, steps=None, impulse=None):
    O = ref.output_kernel(t, steps=steps, impulse=impulse, q=q, lam=lam, beta=beta)
    return np.linalg.solve(O + tau * np.eye(t.size), y)


def _paper_system():
    """G0: DC gain 40, real pole at 1 Hz, poles at 10 Hz (damping 0.3), zeros at 12 Hz (damping 0.5)."""
    w1, wp, wz = 2 * np.pi, 2 * np.pi * 10, 2 * np.pi * 12
    num = 40 * w1 * wp**2 / wz**2 * np.array([1.0, 2 * 0.5 * wz, wz**2])
    den = np.polymul([1.0, w1], [1.0, 2 * 0.3 * wp, wp**2])
    return num, den


# ---------------------------------------------------- the dense reference itself

# method.md section 7 (step at d = 0, A = 1, lam = 1.3, beta = 0.7): q, a, b, O(a, b), O(a, a)
_VECTORS = method_vectors("kernel")


@pytest.mark.parametrize("q, a, b, o_ab, o_aa", _VECTORS)
def test_dense_reference_matches_method_vectors(q, a, b, o_ab, o_aa):
    # 1e-12: the small-lag vectors themselves are off by up to 6e-14 (checked against 30-digit quadrature)
    O = ref.step_kernel([a, b], [a, b], q=q, lam=1.3, beta=0.7)
    assert O[0, 1] == pytest.approx(o_ab, rel=1e-12) and O[1, 0] == O[0, 1]
    assert O[0, 0] == pytest.approx(o_aa, rel=1e-12)


@pytest.mark.parametrize("q", [1, 2, 3, 4])
def test_dense_reference_cross_kernel_is_the_integral_of_k(q):
    for t_, a in [(0.3, 1.0), (2.0, 0.5), (1e-3, 2e-3)]:
        def k(x):
            return ref.kernel([t_], [x], q=q, lam=1.3, beta=0.7)[0, 0]

        want = si.quad(k, 0.0, a, points=[t_] if t_ < a else None, epsabs=0.0, epsrel=1e-13)[0]
        assert ref.cross_kernel([t_], [a], q=q, lam=1.3, beta=0.7)[0, 0] == pytest.approx(want, rel=1e-12)


# ---------------------------------------------------- (a) closed forms vs quadrature

_KINDS = {
    "step": dict(steps=[(0.1, 1.3)]),
    "impulse": dict(impulse=(0.1, 0.8)),
    "two-steps": dict(steps=[(0.1, 1.3), (1.5, -0.6)]),
}


@pytest.mark.parametrize("kind", sorted(_KINDS))
@pytest.mark.parametrize("q", [1, 2, 3, 4])
def test_closed_form_matches_laplace_quadrature(q, kind):
    rng = np.random.default_rng(10 * q + len(kind))
    lam, beta = 1.7, 0.9
    t = np.sort(rng.uniform(0.3, 4.0, 5))
    c = rng.normal(size=5)
    kw = _KINDS[kind]
    inputs = kw.get("steps") or [kw["impulse"]]
    kinks = [max(x, 1e-3) for d, _ in inputs for x in t - d if x > 0]
    s = np.array([0.4 + 1.7j, 3.0j, 0.05 + 0.0j, -0.5 * beta + 0.8j, 12.0 - 5.0j])

    def g(x):
        return ref.impulse_response(np.array([x]), c, t, q=q, lam=lam, beta=beta, **kw)[0]

    G_quad = _laplace_quadrature(g, s, kinks, rate=beta * q - 0.5 * beta)
    G_ref = ref.frequency_response(s, c, t, q=q, lam=lam, beta=beta, **kw)
    G_lead = _lead_formula(s, c, t, q=q, lam=lam, beta=beta, **kw)
    scale = np.max(np.abs(G_quad))
    assert np.max(np.abs(G_ref - G_quad)) <= 1e-10 * scale
    assert np.max(np.abs(G_lead - G_quad)) <= 1e-10 * scale


# ---------------------------------------------------- (b) removable poles at s = -beta h


@pytest.mark.parametrize("kind", ["step", "impulse"])
@pytest.mark.parametrize("q", [1, 2, 3, 4])
def test_removable_poles_are_evaluated_stably(q, kind):
    rng = np.random.default_rng(q)
    lam, beta = 1.1, 0.8
    t = np.sort(rng.uniform(0.2, 3.0, 6))
    c = rng.normal(size=6)
    kw = dict(steps=[(0.05, 1.0)]) if kind == "step" else dict(impulse=(0.05, 1.0))
    near = [v for h in range(1, q) for v in (-beta * h, -beta * h + 1e-8, -beta * h + 1e-8j)]
    s = np.array([0.0, 1e-9, 1e-7j] + near, dtype=complex)

    def g(x):
        return ref.impulse_response(np.array([x]), c, t, q=q, lam=lam, beta=beta, **kw)[0]

    # Re(s) >= -beta (q - 1) keeps exp(-beta q t) exp(-s t) decaying at rate >= beta
    G_quad = _laplace_quadrature(g, s, list(t - 0.05), rate=beta * 0.999)
    G_ref = ref.frequency_response(s, c, t, q=q, lam=lam, beta=beta, **kw)
    assert np.all(np.isfinite(G_ref))
    assert np.max(np.abs(G_ref - G_quad)) <= 1e-10 * np.max(np.abs(G_quad))


# ---------------------------------------------------- (c) Pade approximant (Theorem 2)


def test_robust_pade_reproduces_classical_exp_pade():
    c = [(-1.0) ** j / math.factorial(j) for j in range(7)]
    a, b = pade.robust_pade(c, 3, 3)
    np.testing.assert_allclose(a, np.array([120.0, -60.0, 12.0, -1.0]) / 120.0, rtol=1e-12)
    np.testing.assert_allclose(b, np.array([120.0, 60.0, 12.0, 1.0]) / 120.0, rtol=1e-12)


def test_delay_sum_taylor_coefficients_in_zeta():
    # Independent check: Taylor coefficients of T(s(zeta)) by FFT on a small circle |zeta| = r.
    rng = np.random.default_rng(3)
    w, a, decay = rng.normal(size=7), rng.uniform(0.1, 2.0, 7), 1.3
    rho = pade.moebius_rho(a, decay)
    r, N = 0.5, 256
    zeta = r * np.exp(2j * np.pi * np.arange(N) / N)
    s = 2 * rho * zeta / (1 - zeta)
    vals = np.exp(-np.outer(s + decay, a)) @ w
    fft = (np.fft.fft(vals) / N).real / r ** np.arange(N)
    coeffs = pade.delay_sum_taylor(w, a, 20, decay=decay)
    np.testing.assert_allclose(coeffs, fft[:21], atol=1e-11 * np.abs(w).sum())


def _series(num, den, n):
    """First n Taylor coefficients of num/den (ascending), by series division."""
    out = np.zeros(n)
    num = np.pad(num, (0, max(0, n - num.size)))
    den = np.pad(den, (0, max(0, n - den.size)))
    for k in range(n):
        out[k] = (num[k] - den[1 : k + 1] @ out[:k][::-1]) / den[0]
    return out


def test_pade_matches_taylor_coefficients_in_s():
    """Theorem 2: the [z/z] approximant matches T's Taylor series at s = 0 through order 2 deg."""
    rng = np.random.default_rng(4)
    w, a, decay = rng.normal(size=9), rng.uniform(0.05, 1.5, 9), 1.0
    ap = pade.pade_delay_sum(w, a, 6, decay=decay)
    x_scale = 2 * ap.rho  # x = s / (2 rho): coefficients of order one
    k = 2 * ap.degree + 1
    exact = np.array([np.sum(w * np.exp(-decay * a) * (-a * x_scale) ** j) / math.factorial(j) for j in range(k)])
    approx = _series(ap.in_x(ap.p), ap.in_x(ap.q), k)
    np.testing.assert_allclose(approx, exact, atol=1e-11 * np.abs(exact).max())
    # num / den in s give the same function
    s = 1j * np.linspace(0.0, 3.0, 7)
    np.testing.assert_allclose(np.polyval(ap.num, s) / np.polyval(ap.den, s), ap(s), rtol=1e-11)
    assert ap.den[-1] == pytest.approx(1.0)


def test_pade_order_decreases_until_hurwitz():
    rng = np.random.default_rng(88)
    w, a = rng.normal(size=40), np.sort(rng.uniform(0.05, 5.0, 40))
    ap = pade.pade_delay_sum(w, a, 12, decay=1.0)
    assert ap.order < 12
    assert np.all(ap.poles.real < 0)
    # the rejected top order really has a pole in the closed right half-plane
    coeffs = pade.delay_sum_taylor(w, a, 24, decay=1.0)
    _, q12 = pade.robust_pade(coeffs, 12, 12)
    lam = _P.polyroots(q12)
    assert np.any((lam / (1 - lam)).real >= 0)


def test_pade_without_any_hurwitz_order_raises():
    # [1/1] of 3 exp(-s) - exp(-2s) has its pole at s = +2
    with pytest.raises(NumericalError):
        pade.pade_delay_sum([3.0, -1.0], [1.0, 2.0], order=1)


@pytest.mark.parametrize(
    "args, kwargs",
    [
        (([1.0, 2.0], [1.0]), {}),
        (([1.0, np.nan], [1.0, 2.0]), {}),
        (([], []), {}),
        (([1.0], [0.0]), {}),
        (([1.0], [-1.0]), {}),
        (([1.0], [1.0]), {"order": 0}),
        (([1.0], [1.0]), {"order": True}),
        (([1.0], [1.0]), {"order": 2.5}),
        (([1.0], [1.0]), {"decay": -1.0}),
        (([1.0], [1.0]), {"tol": 0.0}),
        (([1.0], [1.0]), {"tol": 1.5}),
        (([[1.0]], [[1.0]]), {}),
    ],
)
def test_pade_rejects_bad_arguments(args, kwargs):
    with pytest.raises(InputError):
        pade.pade_delay_sum(*args, **kwargs)


# ---------------------------------------------------- (d) the paper's simulated scenario


@pytest.fixture(scope="module")
def paper():
    """1.25 step at 0.5 s, 200 Hz for 10 s (every 4th sample used: 475), 2 % noise, q = 2."""
    num, den = _paper_system()
    d, amp, q = 0.5, 1.25, 2
    t = (np.arange(1, 2001) / 200.0)[100::4]  # samples after the step only
    truth = _tf_to_ss(num, den)
    y0 = amp * _step_response(truth, t - d)
    sigma = 0.02 * np.max(np.abs(y0))
    y = y0 + sigma * np.random.default_rng(0).normal(size=t.size)
    steps = [(d, amp)]
    beta, lam = _fit_hyper(t, y, sigma**2, [2.0, 3.0, 4.5, 6.0], q=q, steps=steps)
    c = _coefficients(t, y, sigma**2, q=q, lam=lam, beta=beta, steps=steps)

    def exact(w):
        return ref.frequency_response(1j * w, c, t, steps=steps, q=q, lam=lam, beta=beta)

    model = transfer.rational_model(c, t, steps=steps, lam=lam, beta=beta, order=q, exact=exact)
    return dict(t=t, d=d, amp=amp, y0=y0, c=c, q=q, lam=lam, beta=beta, steps=steps, exact=exact, model=model)


def test_paper_rational_model_is_stable_and_accurate(paper, capsys):
    m = paper["model"]
    assert np.all(np.linalg.eigvals(m.ss.A).real < 0)
    assert np.all(control.poles(m.tf).real < 0)
    assert np.all(m.pade[0].poles.real < 0)
    assert m.tf.isctime(strict=True)
    # the reported errors are those of ss and of tf, on the bandwidth of ss
    omega = transfer.bandwidth_grid(m.ss)
    G = paper["exact"](omega)
    assert m.method == "pade"
    assert m.hinf_error == pytest.approx(transfer.relative_hinf_error(m.ss, omega, G))
    assert m.tf_hinf_error == pytest.approx(transfer.relative_hinf_error(m.tf, omega, G))
    assert m.hinf_error <= 1e-4 and m.tf_hinf_error <= 1e-4  # measured 1.6e-5 both
    # tf and ss are one model
    assert transfer.relative_hinf_error(m.ss, omega, transfer.frequency_response(m.tf, omega)) <= 1e-6
    # the full model reproduces the noise-free step response
    y_full = paper["amp"] * _step_response(m.ss, paper["t"] - paper["d"])
    fit_full = _fit_index(y_full, paper["y0"])
    assert fit_full >= 95.0
    with capsys.disabled():
        print(
            f"\n[paper scenario] beta={paper['beta']:.3g} lam={paper['lam']:.3g} z={m.pade_order} "
            f"states={m.order} rel. H-inf error={m.hinf_error:.2e} FIT(full)={fit_full:.2f} %"
        )


def test_paper_cancellation_at_minus_beta_h_is_exact(paper):
    m, beta, q = paper["model"], paper["beta"], paper["q"]
    poles = np.linalg.eigvals(m.ss.A)
    for h in range(q):
        # an inexact cancellation would leave a pole (with a round-off residue) right at -beta h
        assert np.min(np.abs(poles + beta * h)) > 1e-3 * beta
        s = np.array([-beta * h, -beta * h + 1e-12, -beta * h + 1e-9j])
        G = ref.frequency_response(s, paper["c"], paper["t"], steps=paper["steps"], q=q, lam=paper["lam"], beta=beta)
        np.testing.assert_allclose(_eval_ss(m.ss, s), G, rtol=1e-7)


def test_ill_conditioned_tf_roots_fall_back_to_balanced_realisation(paper, monkeypatch):
    # Stand-in for a polynomial whose computed roots leave the left half-plane (seen on TCLab, q = 1).
    monkeypatch.setattr(transfer, "_assemble_tf", lambda *args: control.tf([1.0], [1.0, -1.0]))
    kw = {k: paper[k] for k in ("lam", "beta", "steps")}
    m = transfer.rational_model(paper["c"], paper["t"], order=paper["q"], exact=paper["exact"], **kw)
    assert np.all(control.poles(m.tf).real < 0)
    omega = transfer.bandwidth_grid(m.ss)
    assert transfer.relative_hinf_error(m.tf, omega, transfer.frequency_response(m.ss, omega)) <= 1e-6
    assert m.tf_hinf_error <= 1e-2


def test_paper_pade_matches_delay_sum_on_band(paper):
    ap = paper["model"].pade[0]
    B = paper["beta"] * (2 * paper["q"] - 1)
    a = paper["t"] - paper["d"]
    w = np.linspace(0.0, B, 200)
    T = np.exp(-np.outer(1j * w + B, a)) @ paper["c"]
    assert np.max(np.abs(ap(1j * w) - T)) <= 1e-9 * np.max(np.abs(T))


@pytest.mark.parametrize("method", ["matchdc", "truncate"])
def test_paper_reduction_to_third_order(paper, method, capsys):
    m = paper["model"]
    red = m.reduce(3, method=method)
    assert red.order == 3
    assert np.all(np.linalg.eigvals(red.ss.A).real < 0)
    assert np.all(control.poles(red.tf).real < 0)
    assert np.all(np.isfinite(red.hsv)) and np.all(red.hsv >= 0) and np.all(np.diff(red.hsv) <= 0)
    assert red.error_bound == pytest.approx(2.0 * red.hsv[3:].sum())
    actual = _hinf_norm(control.parallel(m.ss, -red.ss))
    assert actual <= red.error_bound
    y_red = paper["amp"] * _step_response(red.ss, paper["t"] - paper["d"])
    fit = _fit_index(y_red, paper["y0"])
    if method == "matchdc":
        # balanced residualisation (MATLAB balred's default, used by the paper) keeps the DC gain
        dc = ref.frequency_response([0.0], paper["c"], paper["t"], steps=paper["steps"], q=paper["q"],
                                    lam=paper["lam"], beta=paper["beta"])[0].real
        assert control.dcgain(red.ss) == pytest.approx(dc, rel=1e-7)
        assert fit >= 95.0
    with capsys.disabled():
        print(f"\n[paper, order 3, {method}] FIT={fit:.2f} % H-inf error={actual:.3g} bound={red.error_bound:.3g}")


def test_paper_hankel_singular_values(paper):
    ss = paper["model"].ss
    hsv = reduction.hankel_singular_values(ss)
    assert hsv.size == ss.nstates
    assert np.all(np.isfinite(hsv)) and np.all(hsv >= 0) and np.all(np.diff(hsv) <= 0)
    # independent: Gramians by Bartels-Stewart in complex Schur coordinates, sigma^2 = eig(Wc Wo),
    # for the well-separated leading ones (in the raw coordinates sigma_3 came out 1.7e-6 off a
    # 30-digit mpmath reference, SLICOT's and this one agreed with it to 1e-8)
    T, Z = sla.schur(ss.A, output="complex")
    b, c = Z.conj().T @ ss.B, ss.C @ Z
    Wc = sla.solve_continuous_lyapunov(T, -b @ b.conj().T)
    Wo = sla.solve_continuous_lyapunov(T.conj().T, -c.conj().T @ c)
    lead = np.sort(np.sqrt(np.abs(np.linalg.eigvals(Wc @ Wo))))[::-1][:3]
    # 1e-5: with the packages of a fresh install on 2026-12-24 (numpy 2.4.6, scipy 1.17.1, slycot
    # 0.7.1) the two differ by 4.5e-6 on sigma_2 and sigma_3 (1e-6 held before), on the previous
    # main's core too; which of them moved is not settled (open, see the stop-32 note)
    np.testing.assert_allclose(hsv[:3], lead, rtol=1e-5)
    # the transfer-function path gives the same leading values
    np.testing.assert_allclose(reduction.hankel_singular_values(paper["model"].tf)[:3], hsv[:3], rtol=1e-5)


def test_threshold_rule_picks_fewest_states(paper):
    m = paper["model"]
    for thr in (0.5, 0.9, 0.99, 0.999):
        red = m.reduce(thr)
        cum = np.cumsum(red.hsv) / red.hsv.sum()
        assert cum[red.order - 1] > thr
        assert red.order == 1 or cum[red.order - 2] <= thr
        assert np.all(np.linalg.eigvals(red.ss.A).real < 0)


@pytest.mark.parametrize("bad", [0, -1, 10_000, 0.0, 1.0, 1.5, -0.2, float("nan"), True, "3", None])
def test_reduction_rejects_bad_orders(paper, bad):
    with pytest.raises(InputError):
        paper["model"].reduce(bad)


def test_reduction_rejects_unstable_and_bad_systems():
    with pytest.raises(InputError):
        reduction.hankel_singular_values(control.ss([[1.0]], [[1.0]], [[1.0]], [[0.0]]))
    with pytest.raises(InputError):
        reduction.balanced_reduction(control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), 1, method="bogus")
    with pytest.raises(InputError):
        reduction.balanced_reduction(control.ss([[-1.0]], [[1.0]], [[0.0]], [[0.0]]), 1)
    with pytest.raises(InputError):
        reduction.hankel_singular_values("not a system")


def test_relative_hinf_error_and_grid(paper):
    m = paper["model"]
    omega = transfer.bandwidth_grid(m.tf)
    G = transfer.frequency_response(m.ss, omega)
    assert transfer.relative_hinf_error(m.tf, omega, 1.01 * G) == pytest.approx(0.01 / 1.01, rel=1e-5)
    poles = np.linalg.eigvals(m.ss.A)
    mag = np.abs(G)
    assert omega[0] <= 0.011 * np.min(np.abs(poles))
    assert mag[-1] >= mag.max() / 1e3 and np.all(np.diff(omega) > 0)
    assert np.abs(transfer.frequency_response(m.ss, [omega[-1] * 10])[0]) < mag.max() / 1e3
    with pytest.raises(InputError):
        transfer.relative_hinf_error(m.tf, omega, G[:-1])
    with pytest.raises(InputError):
        transfer.relative_hinf_error(m.tf, omega, 0 * G)


# ---------------------------------------------------- other inputs


def test_impulse_and_superposed_steps_models():
    """The paper's G0 under an impulse and under two superposed steps (1 % noise, q = 2)."""
    num, den = _paper_system()
    truth = _tf_to_ss(num, den)
    t = np.arange(1, 1001) / 100.0
    rng = np.random.default_rng(5)
    cases = {}
    # impulse of area 0.2 at 0.3 s: y0 = 0.2 g0(t - 0.3)
    lags = t - 0.3
    live = lags > 0
    y0 = np.zeros(t.size)
    y0[live] = 0.2 * (truth.C @ sla.expm(lags[live][:, None, None] * truth.A[None]) @ truth.B)[:, 0, 0]
    cases["impulse"] = (dict(impulse=(0.3, 0.2)), y0)
    steps = [(0.5, 1.25), (5.0, -0.75)]
    y0 = sum(dk * np.where(t > tk, _step_response(truth, np.maximum(t - tk, 0.0)), 0.0) for tk, dk in steps)
    cases["steps"] = (dict(steps=steps), y0)
    for name, (kw, y0) in cases.items():
        sub = slice(0, None, 2)
        tt, yy0 = t[sub], y0[sub]
        sigma = 0.01 * np.max(np.abs(yy0))
        y = yy0 + sigma * rng.normal(size=tt.size)
        beta, lam = _fit_hyper(tt, y, sigma**2, [2.0, 4.0], q=2, **kw)
        c = _coefficients(tt, y, sigma**2, q=2, lam=lam, beta=beta, **kw)

        def exact(w, c=c, tt=tt, kw=kw, lam=lam, beta=beta):
            return ref.frequency_response(1j * w, c, tt, q=2, lam=lam, beta=beta, **kw)

        m = transfer.rational_model(c, tt, lam=lam, beta=beta, order=2, exact=exact, **kw)
        assert len(m.pade) == (2 if name == "steps" else 1)
        assert np.all(np.linalg.eigvals(m.ss.A).real < 0) and np.all(control.poles(m.tf).real < 0)
        assert m.hinf_error <= 1e-2, name
        red = m.reduce(0.99)
        assert np.all(control.poles(red.tf).real < 0)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(steps=[(0.0, 1.0)], impulse=(0.0, 1.0)),
        dict(),
        dict(steps=[]),
        dict(steps=[(0.0, 0.0)]),
        dict(steps=[(5.0, 1.0)]),
        dict(steps=[("a", 1.0)]),
        dict(impulse=(0.0, np.inf)),
        dict(steps=[(0.0, 1.0)], lam=0.0),
        dict(steps=[(0.0, 1.0)], beta=np.nan),
        dict(steps=[(0.0, 1.0)], order=0),
        dict(steps=[(0.0, 1.0)], pade_order=0),
        dict(steps=[(0.0, 1.0)], c=np.ones(3)),
        dict(steps=[(0.0, 1.0)], c=np.array([1.0, np.nan, 1.0, 1.0])),
    ],
)
def test_rational_model_rejects_bad_arguments(kwargs):
    args = dict(c=np.ones(4), t=np.array([1.0, 2.0, 3.0, 4.0]), lam=1.0, beta=1.0, order=2)
    args.update(kwargs)
    with pytest.raises(InputError):
        transfer.rational_model(**args)


# ---------------------------------------------------- (e) random stable systems


def _random_system(rng, order):
    """Random stable G with real and complex poles and zeros (some in the right half-plane)."""
    poles = []
    while len(poles) < order:
        if order - len(poles) >= 2 and rng.random() < 0.5:
            wn, z = math.exp(rng.uniform(0.0, math.log(40.0))), rng.uniform(0.15, 0.9)
            poles += [complex(-z * wn, wn * math.sqrt(1 - z * z)), complex(-z * wn, -wn * math.sqrt(1 - z * z))]
        else:
            poles.append(-math.exp(rng.uniform(math.log(0.5), math.log(30.0))))
    zeros = []
    n_zeros = int(rng.integers(0, order))
    while len(zeros) < n_zeros:
        if n_zeros - len(zeros) >= 2 and rng.random() < 0.4:
            wn, z = math.exp(rng.uniform(0.0, math.log(40.0))), rng.uniform(-0.5, 0.9)
            zeros += [complex(-z * wn, wn * math.sqrt(1 - z * z)), complex(-z * wn, -wn * math.sqrt(1 - z * z))]
        else:
            zeros.append(math.exp(rng.uniform(math.log(0.5), math.log(40.0))) * rng.choice([-1.0, 1.0]))
    den = np.real(np.poly(poles))
    num = np.real(np.poly(zeros)) if zeros else np.ones(1)
    num = num * rng.choice([-1.0, 1.0]) * math.exp(rng.uniform(math.log(0.5), math.log(50.0))) * den[-1] / num[-1]
    return num, den, np.array(poles), np.array(zeros)


_SUITE = 24
# Measured over these 24 seeds (q = 2): all below 1e-2, median 2.8e-4, worst 8.6e-3 (seed 2, Pade);
# seeds 6 and 17 (Pade 1.8 % and 1.4 %) take the Hankel fit, 6.5e-3 and 6.7e-3 with 12 and 11 states.
_SUITE_WORST = 1e-2
_SUITE_MEDIAN = 1e-3
_SUITE_WITHIN_1PCT = 24


def test_random_stable_systems(capsys):
    rows, errors = [], []
    for seed in range(_SUITE):
        rng = np.random.default_rng(1000 + seed)
        order = int(rng.integers(1, 6))
        num, den, poles, zeros = _random_system(rng, order)
        slow, fast = np.min(np.abs(poles.real)), np.max(np.abs(poles))
        n, t_end = 200, 8.0 / slow
        d, amp = rng.uniform(0.0, 0.1 * t_end), rng.uniform(0.5, 2.0) * rng.choice([-1.0, 1.0])
        uniform = seed % 2 == 0
        t = d + (np.linspace(t_end / n, t_end, n) if uniform else np.sort(rng.uniform(0.0, t_end, n)))
        y0 = amp * _modal_step_response(num, den, t - d)
        noise = rng.uniform(0.005, 0.05)
        sigma = noise * np.max(np.abs(y0))
        y = y0 + sigma * rng.normal(size=n)
        steps = [(d, amp)]
        # hyperparameters from every other sample (dense eigendecompositions are the cost), c from all
        grid = np.geomspace(0.05 * slow, 3.0 * fast, 6)
        beta, lam = _fit_hyper(t[::2], y[::2], sigma**2, grid, q=2, steps=steps, refine=True)
        c = _coefficients(t, y, sigma**2, q=2, lam=lam, beta=beta, steps=steps)

        def exact(w, c=c, t=t, steps=steps, lam=lam, beta=beta):
            return ref.frequency_response(1j * w, c, t, steps=steps, q=2, lam=lam, beta=beta)

        m = transfer.rational_model(c, t, steps=steps, lam=lam, beta=beta, order=2, exact=exact)
        assert np.all(np.linalg.eigvals(m.ss.A).real < 0), seed
        assert np.all(control.poles(m.tf).real < 0), seed
        every = slice(0, None, 8)  # the FIT on every 8th sample: matrix exponentials are costly
        fit = _fit_index(amp * _step_response(m.ss, t[every] - d), y0[every])
        assert fit >= 90.0, seed
        for reduce in (order, 0.999):
            red = m.reduce(reduce)
            assert np.all(np.linalg.eigvals(red.ss.A).real < 0), (seed, reduce)
            assert np.all(control.poles(red.tf).real < 0), (seed, reduce)
            assert _hinf_norm(control.parallel(m.ss, -red.ss)) <= red.error_bound * (1 + 1e-9) + 1e-12, (seed, reduce)
        errors.append(m.hinf_error)
        omega = transfer.bandwidth_grid(m.ss)
        at = omega[np.argmax(np.abs(transfer.frequency_response(m.ss, omega) - exact(omega)))]
        rows.append(
            f"{seed:3d} ord {order} zeros {len(zeros)} (rhp {int(np.sum(np.real(zeros) > 0))}) "
            f"{'uniform' if uniform else 'random '} noise {100 * noise:4.1f} % beta {beta:7.3g} "
            f"z {m.pade_order:2d} {m.method:4s} states {m.order:2d} H-inf {m.hinf_error:.2e} "
            f"at {at / (3 * beta):5.2f} B FIT {fit:5.1f}"
        )
    errors = np.array(errors)
    with capsys.disabled():
        print(
            "\n[random suite, q = 2]\n" + "\n".join(rows) + f"\nrelative H-inf error: worst {errors.max():.3e}, "
            f"median {np.median(errors):.3e}, {np.sum(errors <= 1e-2)}/{errors.size} within 1 %"
        )
    assert errors.max() <= _SUITE_WORST
    assert np.median(errors) <= _SUITE_MEDIAN
    assert np.sum(errors <= 1e-2) >= _SUITE_WITHIN_1PCT


# ---------------------------------------------------- (f) the TCLab record: a rough estimate


@pytest.mark.parametrize("kind", sorted(_KINDS))
@pytest.mark.parametrize("q", [1, 2, 3, 4])
def test_impulse_response_matches_dense_reference(q, kind):
    """The core's g_hat (what the Hankel fit realises) against the dense reference, before and
    beyond the largest lag, where its tail (coef, rate) alone must give it."""
    rng = np.random.default_rng(7 * q + len(kind))
    lam, beta = 1.7, 0.9
    t = np.sort(rng.uniform(0.3, 4.0, 6))
    c = rng.normal(size=6)
    kw = _KINDS[kind]
    inputs = kw.get("steps") or [kw["impulse"]]
    tau = np.concatenate([np.linspace(0.0, 4.0, 41), [4.5, 7.0, 12.0]])
    want = ref.impulse_response(tau, c, t, q=q, lam=lam, beta=beta, **kw)
    comps = ("impulse", [inputs[0][0]], [inputs[0][1]]) if "impulse" in kw else (
        "step", [d for d, _ in inputs], [a for _, a in inputs])
    core = _core.CoreModel(t, c, comps, "ss", q, lam, [beta])
    got = core.impulse_response(tau)
    np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12 * np.abs(want).max())
    coef, rate, lag = core.tail()
    assert lag == pytest.approx(t.max() - min(d for d, _ in inputs), rel=1e-15)
    beyond = tau >= lag
    assert beyond.sum() >= 3
    np.testing.assert_allclose(np.exp(-np.outer(tau[beyond] - lag, rate)) @ coef, want[beyond], rtol=0.0,
                               atol=1e-12 * np.abs(want).max())


@pytest.fixture(scope="module")
def tclab():
    import warnings

    import ctkrs
    from ctkrs import datasets

    with warnings.catch_warnings():
        # The white-noise model: its rough estimate is what these tests are about.
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        warnings.simplefilter("ignore", ctkrs.NoiseWarning)
        r = datasets.tclab_step()
        m = ctkrs.identify(r.t, r.y, r.input, noise="white")
    return m, m.rational_model()


def test_tclab_exact_response_matches_fourier_quadrature(tclab):
    """The target itself: eq. 19 (model.frequency_response) against Simpson's rule on
    model.impulse_response, split at the largest lag, out to where the tail is below 1e-16."""
    m, _ = tclab
    L = float(m.t.max())
    w = np.array([1e-4, 0.01, 0.03, 0.13, 0.3, 1.0, 2.0])
    G_quad = np.zeros(w.size, dtype=complex)
    for lo, hi, n in [(0.0, L, 200_001), (L, L + 40.0 / m.beta, 200_001)]:
        x = np.linspace(lo, hi, n)
        G_quad += si.simpson(m.impulse_response(x)[None, :] * np.exp(-1j * np.outer(w, x)), x=x, axis=1)
    G = m.frequency_response(w)
    assert np.max(np.abs(G - G_quad)) <= 1e-8 * np.max(np.abs(G))  # measured 1.1e-10


def test_tclab_estimate_needs_many_states(tclab):
    """AAK: no stable model of k states is closer than sigma_{k+1} of the Hankel operator.
    Its singular values, from the impulse response sampled every second (h sigma of the Hankel
    matrix; every 0.5 s gives the same count), leave > 1 % for every model below ~90 states:
    the impulse response follows the sensor's 0.32 degC quantisation (beta on its lower bound)."""
    m, rm = tclab
    h = 1.0
    n = int(m.t.max() / h) + 1
    g = m.impulse_response(np.arange(2 * n - 1) * h)
    sigma = h * sla.svdvals(sla.hankel(g[:n], g[n - 1 :]))
    peak = abs(m.frequency_response([0.0])[0])
    needed = int(np.sum(sigma > 1e-2 * peak))
    assert needed >= 60  # measured 90
    assert sigma[4] >= 0.05 * peak  # every model of 1..4 states is off by > 5 %: measured 7.1 %
    assert rm.order > needed


def test_tclab_default_rational_model_within_one_percent(tclab, capsys):
    m, rm = tclab
    assert rm.method == "fit" and rm.pade_hinf_error > 1e-2
    assert np.all(np.linalg.eigvals(rm.ss.A).real < 0)
    omega = transfer.bandwidth_grid(rm.ss)
    G = m.frequency_response(omega)
    assert rm.hinf_error == pytest.approx(transfer.relative_hinf_error(rm.ss, omega, G))
    assert rm.hinf_error <= 1e-2
    # not an artefact of the grid: 16 points per period 2 pi / L of the ripple, up to the grid's top
    L = float(m.t.max())
    fine = np.union1d(omega, np.arange(1, int(omega[-1] * 8 * L / np.pi) + 1) * np.pi / (8 * L))
    dense = transfer.relative_hinf_error(rm.ss, fine, m.frequency_response(fine))
    assert dense <= 1e-2
    # tf: polynomial coefficients cannot carry ~100 lightly damped poles, so a smaller Hankel
    # fit's; its computed poles are Hurwitz and it is what its error says
    assert np.all(control.poles(rm.tf).real < 0)
    n_tf = len(rm.tf.den[0][0]) - 1
    assert 1 <= n_tf < rm.order
    assert rm.tf_hinf_error == pytest.approx(transfer.relative_hinf_error(rm.tf, omega, G))
    assert rm.tf_hinf_error < rm.pade_hinf_error
    with capsys.disabled():
        print(f"\n[TCLab] {rm.order} states: rel. H-inf error {rm.hinf_error:.2e} (dense grid {dense:.2e}); "
              f"tf {n_tf} states: {rm.tf_hinf_error:.2e}; Pade: {rm.pade_hinf_error:.2e}")


def test_tclab_reduction_of_the_fit(tclab):
    m, rm = tclab
    red = rm.reduce(4)
    assert red.order == 4
    assert np.all(np.linalg.eigvals(red.ss.A).real < 0) and np.all(control.poles(red.tf).real < 0)
    assert np.all(np.isfinite(red.hsv)) and np.all(np.diff(red.hsv) <= 0)
    assert _hinf_norm(control.parallel(rm.ss, -red.ss)) <= red.error_bound
    # the fit is strictly proper: the default reduction truncates, and stays strictly proper; its DC
    # gain is within the bound of the fit's, itself within its error of eq. 19's
    assert red.method == "truncate" and float(rm.ss.D[0, 0]) == 0.0 and float(red.ss.D[0, 0]) == 0.0
    assert abs(control.dcgain(red.ss) - control.dcgain(rm.ss)) <= red.error_bound
    assert abs(control.dcgain(rm.ss) - m.dc_gain) <= rm.hinf_error * abs(m.dc_gain)
    # residualisation keeps the DC gain exactly, at the price of a feedthrough
    dc = rm.reduce(4, method="matchdc")
    assert dc.method == "matchdc" and control.dcgain(dc.ss) == pytest.approx(control.dcgain(rm.ss), rel=1e-6)
    assert float(dc.ss.D[0, 0]) != 0.0
    # the paper's threshold rule keeps most of the states of such a rough estimate, stably
    big = rm.reduce(0.99)
    assert 20 < big.order < rm.order
    assert np.all(np.linalg.eigvals(big.ss.A).real < 0)


def test_tclab_demo_reduction_is_strictly_proper():
    """Issue 25: the demo's 4-state reduction (default noise) had D = 6.4e-4 (balanced
    residualisation): its magnitude flattened at -64 dB and its phase climbed back to -15 deg
    while the legend said 0.24 %. Now D = 0 like the 24-state Pade model, the phase rolls off to
    -90 deg, and the stated error is the measured one: against the exact H-infinity norm of
    full - reduced (SLICOT AB13DD, all frequencies) over max |G|, which differs from the error
    against eq. 19 by at most the full model's own error."""
    import ctkrs
    from ctkrs import analysis, datasets
    from ctkrs.frequency import frequency_response
    from ctkrs.plotting import model_figure

    rec = datasets.tclab_step()
    m = ctkrs.identify(rec.t, rec.y, rec.input)
    chk = analysis.rational_check(m)
    assert chk.full_method == "pade" and chk.reduced_order == 4 and chk.accurate
    assert float(chk.full.D[0, 0]) == 0.0 and float(chk.reduced.D[0, 0]) == 0.0
    exact = _hinf_norm(control.parallel(chk.full, -chk.reduced)) / float(np.max(np.abs(chk.exact)))
    assert abs(chk.reduced_error - exact) <= chk.full_error  # measured 0.3425 % against 0.3420 %
    assert chk.reduced_error < 0.005
    top = frequency_response(chk.reduced, chk.omega[-1:] * np.array([1.0, 10.0]))
    assert np.all(np.degrees(np.angle(top)) < -85.0)  # measured -91.6 and -90.2 deg (was -15)
    assert abs(top[1]) == pytest.approx(abs(top[0]) / 10.0, rel=0.01)  # -20 dB per decade, no floor
    fig = model_figure(m, check=chk)
    labels = [t.get_text() for t in fig.axes[5].get_legend().get_texts()]  # the magnitude axes
    assert f"reduced, 4 states (threshold 0.99, sec. 3.5): H$_\\infty$ err {analysis.format_percent(chk.reduced_error)}" in labels


def test_default_reduction_of_a_biproper_system_keeps_its_dc_gain():
    """A system with a feedthrough is residualised ("auto" -> "matchdc"): the DC gain is exact."""
    sys = control.ss(control.tf([1.0, 3.0], [1.0, 3.0, 2.0]) + 0.5)  # DC gain 2
    red = reduction.balanced_reduction(sys, 1)
    assert red.method == "matchdc" and red.method_text.startswith("balanced residualisation")
    assert control.dcgain(red.ss) == pytest.approx(2.0, rel=1e-12)
    cut = reduction.balanced_reduction(sys, 1, method="truncate")
    assert cut.ss.D[0, 0] == pytest.approx(0.5, rel=1e-12) and abs(control.dcgain(cut.ss) - 2.0) > 1e-3


def test_step_after_the_last_sample_adds_nothing():
    """A switch at or after the last sample time (a log cut at a level change) is seen by no
    sample: the rational model is the one without it (it used to raise InputError)."""
    t = np.linspace(0.05, 4.0, 80)
    c = np.exp(-t) * np.cos(3 * t)
    kw = dict(lam=2.0, beta=1.5, order=2)
    base = transfer.rational_model(c, t, steps=[(0.0, 1.0)], **kw)
    cut = transfer.rational_model(c, t, steps=[(0.0, 1.0), (4.0, -3.0), (7.0, 2.0)], **kw)
    w = np.logspace(-2, 2, 50)
    np.testing.assert_allclose(transfer.frequency_response(cut.ss, w), transfer.frequency_response(base.ss, w),
                               rtol=1e-12, atol=0)
    assert len(cut.pade) == 1
