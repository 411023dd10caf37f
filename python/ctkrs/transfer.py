"""The identified transfer function (Proposition 3, eq. 19) as a stable rational model.

With B = beta (2q - 1), m_h = 2q - h - 1 and the delay sum of step k
T_k(s) = sum_i c_i exp(-B a_ik) exp(-s a_ik), a_ik = t_i - d_k > 0, eq. 19 with
its removable poles at s = -beta h (h = 0..q-1, s = 0 included) taken out reads

  step input (steps (d_k, Delta_k)):
    G(s) = lam sum_k Delta_k sum_h gam_h [ (T_k(s) - T_k(-beta h)) / (beta m_h (s + beta h))
                                           + (Csum_k - T_k(s)) (s + 2 beta m_h) / (beta m_h (s + beta m_h)(s + B)) ]
  impulse of area A:
    G(s) = lam A sum_h gam_h [ -(T(s) - T(-beta h)) / (s + beta h) + T(s) / (s + beta m_h) ]

with Csum_k = sum_i c_i over the samples after d_k. Each T_k is replaced by its
Hurwitz Pade approximant P(zeta)/Q(zeta), zeta = s / (s + 2 rho) (Theorem 2,
:mod:`ctkrs.pade`), and T_k(-beta h) by the approximant's own value there, so
that the removable pole cancels exactly: with zeta_h = -beta h / (2 rho - beta h),
s + beta h = (2 rho - beta h)(zeta - zeta_h) / (1 - zeta) and so

    (T~(s) - T~(-beta h)) / (s + beta h) = (1 - zeta) R_h(zeta) / ((2 rho - beta h) Q(zeta)),
    R_h = (P - T~(zeta_h) Q) / (zeta - zeta_h)     (synthetic division, round-off remainder dropped).

The model's poles are those of the approximants and -beta m_h, all in the open
left half-plane (Theorem 1). Both inputs share one structure:

    G(s) = sum_k [ N_k / Q_k + (M_k / Q_k) W(s) ]
    step:    N_k = lam Delta_k (1 - zeta) sum_h gam_h R_h / (beta m_h (2 rho - beta h)),
             M_k = lam Delta_k (Csum_k Q_k - P_k),
             W = sum_h gam_h (s + 2 beta m_h) / (beta m_h (s + beta m_h)(s + B))
    impulse: N = -lam A (1 - zeta) sum_h gam_h R_h / (2 rho - beta h),  M = lam A P,
             W = sum_h gam_h / (s + beta m_h)

Numerics (measured on the paper's scenario and on random systems): N, M, Q are
rewritten as polynomials in x = s / (2 rho), where all their coefficients are
O(1). The state-space model puts each block u -> [N/Q; M/Q] in balanced
companion form in x, in parallel, with W in series; it reproduces eq. 19 with
the approximant to round-off. The transfer function is assembled from the same
polynomials in x, then rescaled to s: it agrees with the state space to 1e-5
or better, whereas converting the state space with SLICOT TB04AD (control.ss2tf)
was off by up to 6 %. A companion form in zeta itself was unusable (the
approximant may have a pole near s = -2 rho, i.e. zeta = infinity). The roots
of a transfer function of degree ~25 are ill-conditioned; when those computed
from the assembled coefficients are not all in Re < 0, the transfer function of
a balanced minimal realisation is returned instead (see :func:`rational_model`).

When the Pade model misses the tolerance or no order of it is stable, the
impulse response g_hat itself is realised (:func:`_hankel_fit`). A rough estimate can need far more states than
polynomial coefficients carry: on the TCLab record (q = 1, beta on its lower
bound) g_hat wiggles by ~6 % of its peak (it follows the quantised sensor) and
G(j omega) by about its own size above ~0.03 rad/s; its Hankel singular
values put any stable model of fewer than ~90 states more than 1 % away
(AAK), so ``ss`` has 100-160 states while ``tf`` keeps ~25.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import control
import numpy as np
import scipy.linalg as sla

from ._validate import array1, positive
from .errors import InputError, NumericalError
from .metrics import relative_hinf, span_and_spacing
from .pade import PadeApproximant, _count, pade_delay_sum
from .reduction import Reduction, balanced_reduction

__all__ = ["RationalModel", "rational_model", "bandwidth_grid", "relative_hinf_error", "frequency_response"]

_P = np.polynomial.polynomial


@dataclass(frozen=True)
class RationalModel:
    """Rational approximation of eq. 19.

    ``ss`` is the model: a well-scaled state-space realisation, all poles in
    Re < 0 (prefer it for further numerics: reduction, simulation, frequency
    response); ``hinf_error`` its relative H-infinity error against the exact
    response on its :func:`bandwidth_grid`, when one was supplied. ``tf`` is a
    continuous-time transfer function with computed poles in Re < 0 and
    ``tf_hinf_error`` its error on the same grid: the transfer function of ``ss``
    itself, except when ``ss`` has more states than polynomial coefficients can
    carry (their computed roots leave the left half-plane), and then that of the
    largest Hankel fit of fewer states whose coefficients can (``method="fit"``
    only; measured on TCLab, q = 1: ``ss`` 113 states, 0.8 %, ``tf`` 26, 5.7 %).
    ``pade`` holds one approximant per step (or the impulse), ``pade_order`` the
    largest z used. ``method`` is ``"pade"`` (eq. 19 with the approximants) or
    ``"fit"`` (the Hankel fit of the impulse response, :func:`_hankel_fit`, used
    when the Pade model misses ``tol``; ``pade_hinf_error`` is then the Pade
    model's error). When no Pade order gives a stable model, the fit stands in
    with ``pade=()``, ``pade_order=0`` and ``pade_hinf_error=None``.
    """

    tf: control.TransferFunction
    ss: control.StateSpace
    pade: tuple[PadeApproximant, ...]
    pade_order: int
    hinf_error: float | None = None
    method: str = "pade"
    pade_hinf_error: float | None = None
    tf_hinf_error: float | None = None

    @property
    def order(self) -> int:
        """Number of states of ``ss`` (before any reduction)."""
        return self.ss.nstates

    def reduce(self, reduce: int | float, *, method: str = "matchdc") -> Reduction:
        """Balanced reduction of this model (section 3.5), see :func:`ctkrs.reduction.balanced_reduction`."""
        return balanced_reduction(self.ss, reduce, method=method)


def _gammas(q: int) -> np.ndarray:
    """gam_h of eq. 10 (sign (-1)^(q+h-1), method.md section 1)."""
    return np.array([(-1.0) ** (q + h - 1) / (math.factorial(h) * math.factorial(2 * q - h - 1)) for h in range(q)])


def _synthetic_division(c: np.ndarray, root: float) -> np.ndarray:
    """Ascending coefficients of c(z) / (z - root), dropping the (round-off) remainder.

    Horner deflation from the leading coefficient; |root| < 1 in every use
    here, so the recurrence is contractive and the division stable.
    """
    out = np.zeros(max(c.size - 1, 1))
    acc = 0.0
    for j in range(c.size - 1, 0, -1):
        acc = c[j] + root * acc
        out[j - 1] = acc
    return out


def _block_polynomials(pade: PadeApproximant, csum: float, gain: float, q: int, beta: float, impulse: bool):
    """N, M, Q of one block as ascending polynomials in x = s / (2 rho); deg N < deg Q, deg M <= deg Q."""
    gam = _gammas(q)
    rho, nu = pade.rho, pade.degree
    r_sum = np.zeros(1)
    for h in range(q):
        z_h = -beta * h / (2.0 * rho - beta * h)
        q_h = _P.polyval(z_h, pade.q)
        if not (np.isfinite(q_h) and q_h != 0.0):
            raise NumericalError(f"the Pade denominator vanishes at s = -beta*{h}")
        r_h = _synthetic_division(_P.polysub(pade.p, (_P.polyval(z_h, pade.p) / q_h) * pade.q), z_h)
        w_h = -gam[h] if impulse else gam[h] / (beta * (2 * q - h - 1))
        r_sum = _P.polyadd(r_sum, (w_h / (2.0 * rho - beta * h)) * r_h)
    # (1 - zeta)(1 + x) = 1: N(zeta) (1 + x)^nu = R(zeta) (1 + x)^(nu - 1), exactly of degree nu - 1.
    n_x = gain * pade.in_x(r_sum, nu - 1) if nu > 0 else np.zeros(1)
    m_x = gain * pade.in_x(pade.p if impulse else _P.polysub(csum * pade.q, pade.p))
    return n_x, m_x, pade.in_x(pade.q)


def _block_state_space(n_x: np.ndarray, m_x: np.ndarray, q_x: np.ndarray, rho: float):
    """u -> [N/Q; M/Q] in s: balanced companion form in x = s / (2 rho), then A, B scaled by 2 rho.

    Returns A, B, C (2 x nu) and the feed-through of M/Q (that of N/Q is 0).
    """
    nu = q_x.size - 1
    m = np.zeros(nu + 1)
    m[: m_x.size] = m_x
    d = m[nu] / q_x[nu]
    if nu == 0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((2, 0)), d
    n = np.zeros(nu)
    n[: min(n_x.size, nu)] = n_x[:nu]
    A = np.zeros((nu, nu))
    A[:-1, 1:] = np.eye(nu - 1)
    A[-1, :] = -q_x[:nu] / q_x[nu]
    B = np.zeros((nu, 1))
    B[-1, 0] = 1.0
    C = np.vstack([n, m[:nu] - d * q_x[:nu]]) / q_x[nu]
    # A diagonal similarity evens out the monic companion's coefficient range.
    _, (sc, _) = sla.matrix_balance(A, permute=False, separate=True)
    A = A * (1.0 / sc)[:, None] * sc[None, :]
    return 2.0 * rho * A, 2.0 * rho * (B / sc[:, None]), C * sc[None, :], d


def _w_terms(q: int, beta: float, impulse: bool):
    """W(s) as sum_r res_r / (s + pole_r)^power_r, and its denominator factors (pole, power)."""
    gam = _gammas(q)
    B = beta * (2 * q - 1)
    rates = beta * np.array([2 * q - h - 1 for h in range(q)], dtype=float)
    if impulse:
        terms = [(g, r, 1) for g, r in zip(gam, rates)]
        return terms, [(r, 1) for r in rates]
    # (s + 2 beta m)/((s + beta m)(s + B)) = (m/h)/(s + beta m) + ((h - m)/h)/(s + B)   (h >= 1)
    # (s + 2 B)/(s + B)^2 = 1/(s + B) + B/(s + B)^2                                     (h = 0)
    h = np.arange(1, q)
    r_b = gam[0] / B + float(np.sum(gam[1:] * (h - rates[1:] / beta) / (rates[1:] * h)))
    terms = [(gam[0], B, 2), (r_b, B, 1)] + [(gam[k] / (beta * k), rates[k], 1) for k in range(1, q)]
    return terms, [(B, 2)] + [(r, 1) for r in rates[1:]]


def _w_state_space(q: int, beta: float, impulse: bool):
    """W in modal form; the step's double pole -B is a 2 x 2 Jordan block (states 0, 1)."""
    terms, _ = _w_terms(q, beta, impulse)
    n = len(terms)
    A = -np.diag([pole for _, pole, _ in terms])
    Bw = np.ones((n, 1))
    C = np.array([[res for res, _, _ in terms]])
    if not impulse:
        A[0, 1] = 1.0  # state 0 = state 1 / (s + B) = u / (s + B)^2
        Bw[0, 0] = 0.0
    return A, Bw, C


def _w_polynomials(q: int, beta: float, impulse: bool, scale: float):
    """W = num / den as ascending polynomials in x = s / scale."""
    terms, factors = _w_terms(q, beta, impulse)
    den = np.ones(1)
    for pole, power in factors:
        den = _P.polymul(den, _P.polypow([pole / scale, 1.0], power))
    num = np.zeros(1)
    for res, pole, power in terms:
        # res / (s + pole)^power = (res / scale^power) / (x + pole / scale)^power
        quot = den
        for _ in range(power):
            quot = _synthetic_division(quot, -pole / scale)
        num = _P.polyadd(num, (res / scale**power) * quot)
    return num, den


def _assemble_ss(blocks, w) -> control.StateSpace:
    """G = sum_k (y1_k + W y2_k): the blocks in parallel, W in series with the summed y2."""
    Aw, Bw, Cw = w
    nb = sum(blk[0].shape[0] for blk in blocks)
    nw = Aw.shape[0]
    A = np.zeros((nb + nw, nb + nw))
    Bm = np.zeros((nb + nw, 1))
    C = np.zeros((1, nb + nw))
    d2 = 0.0
    i = 0
    for Ab, Bb, Cb, d in blocks:
        k = Ab.shape[0]
        A[i : i + k, i : i + k] = Ab
        Bm[i : i + k] = Bb
        C[0, i : i + k] = Cb[0]
        A[nb:, i : i + k] = Bw @ Cb[1][None, :]
        d2 += d
        i += k
    A[nb:, nb:] = Aw
    Bm[nb:] = Bw * d2
    C[0, nb:] = Cw[0]
    return control.StateSpace(A, Bm, C, np.zeros((1, 1)))


def _assemble_tf(polys, rhos, q: int, beta: float, impulse: bool) -> control.TransferFunction:
    """G = [sum_k (N_k Wd + M_k Wn) prod_{l != k} Q_l] / (Wd prod_k Q_k), in x = s / (2 min rho)."""
    scale = 2.0 * min(rhos)
    # x_k = s / (2 rho_k) = x * scale / (2 rho_k): coefficient j scales by (scale / (2 rho_k))^j <= 1.
    conv = [[c * (scale / (2.0 * rho)) ** np.arange(c.size) for c in blk] for blk, rho in zip(polys, rhos)]
    wn, wd = _w_polynomials(q, beta, impulse, scale)
    den = wd
    for _, _, q_x in conv:
        den = _P.polymul(den, q_x)
    num = np.zeros(1)
    for k, (n_x, m_x, _) in enumerate(conv):
        part = _P.polyadd(_P.polymul(n_x, wd), _P.polymul(m_x, wn))
        for j, (_, _, q_l) in enumerate(conv):
            if j != k:
                part = _P.polymul(part, q_l)
        num = _P.polyadd(num, part)
    num, den = num / den[0], den / den[0]

    def to_s(c: np.ndarray) -> np.ndarray:
        return (c / scale ** np.arange(c.size))[::-1]

    return control.TransferFunction(to_s(num), to_s(den))


def _pair(name: str, pair) -> tuple[float, float]:
    try:
        d, amp = (float(v) for v in pair)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a (time, amplitude) pair of numbers, got {pair!r}") from None
    if not (math.isfinite(d) and math.isfinite(amp)):
        raise InputError(f"{name} must be finite, got {pair!r}")
    if amp == 0.0:
        raise InputError(f"{name} has zero amplitude: it carries no information")
    return d, amp


def _pade_model(cv, tv, inputs, lam, q, beta, is_impulse, pade_order):
    """tf, ss and the approximants of eq. 19 with one Pade block per input component."""
    B = beta * (2 * q - 1)
    pades, polys, blocks = [], [], []
    for d, amp in inputs:
        live = tv > d
        a, ci = tv[live] - d, cv[live]
        pade = pade_delay_sum(ci, a, pade_order, decay=B)
        n_x, m_x, q_x = _block_polynomials(pade, float(ci.sum()), lam * amp, q, beta, is_impulse)
        pades.append(pade)
        polys.append((n_x, m_x, q_x))
        blocks.append(_block_state_space(n_x, m_x, q_x, pade.rho))

    ss = _assemble_ss(blocks, _w_state_space(q, beta, is_impulse))
    poles = np.linalg.eigvals(ss.A)
    if not np.all(poles.real < 0):
        raise NumericalError(f"the rational model is not asymptotically stable: max Re(pole) = {poles.real.max():.3g}")
    tf = _assemble_tf(polys, [p.rho for p in pades], q, beta, is_impulse)
    if not np.all(control.poles(tf).real < 0):
        # Roots of a high-degree polynomial are ill-conditioned: lightly damped poles of a Hurwitz
        # model can come out with Re > 0 (measured on the TCLab record, q = 1). The transfer
        # function of a balanced minimal realisation represents the same model (measured to 1e-10
        # .. 2e-8) with other coefficients; use it when its computed poles are Hurwitz.
        tf = balanced_reduction(ss, ss.nstates, method="truncate").tf
        if not np.all(control.poles(tf).real < 0):
            raise NumericalError(
                "the rational model is stable but its transfer-function coefficients are too ill-conditioned "
                "for their computed poles to stay in the left half-plane; use RationalModel.ss or a reduction"
            )
    return tf, ss, pades


def rational_model(
    c,
    t,
    steps: Sequence[tuple[float, float]] | None = None,
    impulse: tuple[float, float] | None = None,
    *,
    lam: float,
    beta: float,
    order: int,
    pade_order: int = 25,
    exact: Callable[[np.ndarray], np.ndarray] | None = None,
    tol: float = 1e-2,
) -> RationalModel:
    """Stable rational transfer function of eq. 19 (Proposition 3, Theorem 2).

    c: coefficients of eq. 5, one per sample time t (samples at or before an
    input time are ignored for that input). Exactly one of ``steps`` (a
    sequence of (d_k, Delta_k)) or ``impulse`` ((d, A)). lam, beta, order (= q)
    are the kernel hyperparameters, ``pade_order`` the starting z.

    ``exact`` optionally maps omega (rad/s) to the exact G(j omega); then
    ``hinf_error`` (of ``ss``) and ``tf_hinf_error`` are filled in on
    :func:`bandwidth_grid` of ``ss``. If the Pade model misses ``tol`` (relative
    H-infinity), the estimate's impulse response is realised instead
    (:func:`_hankel_fit`) and returned with ``method="fit"`` when more accurate.
    The Pade route cannot always reach 1 %: its [z/z] approximant at s = 0
    resolves exp(-s a) only for |s| a up to about z, while the Taylor
    coefficients' numerical rank caps z (TCLab record: rank ~10..16 in double
    precision, max a * omega ~ 20..400 on the 0.02..0.4 rad/s part of the band;
    with q = 1 no z above 4 gives a Hurwitz denominator and the model is off by
    90 % or more).
    Raises InputError for bad arguments and NumericalError if the model is not
    asymptotically stable.
    """
    cv, tv = array1("c", c), array1("t", t)
    if cv.size != tv.size:
        raise InputError(f"c has {cv.size} entries but t has {tv.size}; give one coefficient per sample time")
    if (steps is None) == (impulse is None):
        raise InputError("give exactly one of steps=[(time, delta), ...] or impulse=(time, area)")
    lam = positive("lam", lam)
    beta = positive("beta", beta)
    q = _count("order", order, 1)
    pade_order = _count("pade_order", pade_order, 1)
    if impulse is not None:
        inputs = [_pair("impulse", impulse)]
    else:
        inputs = [_pair(f"steps[{k}]", s) for k, s in enumerate(steps)]
        if not inputs:
            raise InputError("steps is empty: give at least one (time, delta)")
    # A component at or after the last sample time is seen by no sample: it adds nothing to eq. 19.
    seen = [(d, amp) for d, amp in inputs if np.any(tv > d)]
    if not seen:
        raise InputError(f"no sample time after the input time {min(d for d, _ in inputs)}: nothing identifies G")
    inputs = seen

    is_impulse = impulse is not None

    def hankel(pades: tuple, pade_order: int, pade_err: float | None) -> RationalModel | None:
        """The Hankel fit as a RationalModel, if it beats ``pade_err`` (None: no Pade model)."""
        fit = _hankel_fit(exact, cv, tv, inputs, q, lam, beta, is_impulse, tol)
        if fit is None:
            return None
        (ss_f, poles, coef, k), candidate = fit
        omega_f = bandwidth_grid(ss_f)
        G_f = exact(omega_f)
        e = relative_hinf_error(ss_f, omega_f, G_f)
        if pade_err is not None and e >= pade_err:
            return None
        tf_f = _fit_tf(poles, coef, k, candidate, omega_f, ss_f)
        if tf_f is None:
            return None
        return RationalModel(tf=tf_f, ss=ss_f, pade=pades, pade_order=pade_order, hinf_error=e, method="fit",
                             pade_hinf_error=pade_err, tf_hinf_error=relative_hinf_error(tf_f, omega_f, G_f))

    try:
        tf, ss, pades = _pade_model(cv, tv, inputs, lam, q, beta, is_impulse, pade_order)
    except NumericalError as err:
        # No stable Pade model (e.g. DaISy: no z in 25..1 gives a Hurwitz denominator): with
        # the exact response at hand the impulse-response realisation still gives one.
        if exact is None:
            raise
        try:
            fit = hankel((), 0, None)
        except (NumericalError, InputError, np.linalg.LinAlgError) as fit_err:
            raise err from fit_err
        if fit is None:
            raise
        return fit
    hinf = tf_hinf = None
    pade_order = max(p.order for p in pades)
    if exact is not None:
        omega = bandwidth_grid(ss)
        G = exact(omega)
        hinf = relative_hinf_error(ss, omega, G)
        tf_hinf = relative_hinf_error(tf, omega, G)
        fit = hankel(tuple(pades), pade_order, hinf) if hinf > tol else None
        if fit is not None:
            return fit
    return RationalModel(tf=tf, ss=ss, pade=tuple(pades), pade_order=pade_order, hinf_error=hinf,
                         pade_hinf_error=hinf, tf_hinf_error=tf_hinf)


def _phi(r: float, u: np.ndarray) -> np.ndarray:
    """int_0^u exp(-r x) dx."""
    return u if r == 0.0 else -np.expm1(-r * u) / r


def _tail(c, t, inputs, q: int, lam: float, beta: float, impulse: bool):
    """Beyond the largest lag L every sample's term of g_hat is in its t > a form, so that
    g_hat(tau) = sum_h rho_h exp(-beta m_h tau) for tau >= L. Returns rho and the rates beta m_h."""
    gam = _gammas(q)
    rho = np.zeros(q)
    for d, amp in inputs:
        live = t > d
        a, ci = t[live] - d, c[live]
        for h in range(q):
            # t > a: k(t, a) = lam sum_h gam_h exp(-beta (m_h t + h a)); a step integrates it over [0, a]
            w = np.exp(-beta * h * a) if impulse else _phi(beta * h, a)
            rho[h] += amp * lam * gam[h] * (ci @ w)
    return rho, beta * (2 * q - 1 - np.arange(q))


def _impulse_response(tau: np.ndarray, c, t, inputs, q: int, lam: float, beta: float, impulse: bool) -> np.ndarray:
    """g_hat(tau) (method.md section 4): the tail of :func:`_tail` plus, for the samples with
    u = a - tau > 0, what their t < a form adds to it. Since m_h + h = 2q - 1 that is
    lam exp(-B tau) sum_h gam_h (exp(-beta m_h u) - exp(-beta h u)) per unit c_i for an impulse,
    and its integral over u, sum_h gam_h (phi_{beta m_h}(u) - phi_{beta h}(u)), for a step."""
    gam = _gammas(q)
    m = 2 * q - 1 - np.arange(q)
    rho, rates = _tail(c, t, inputs, q, lam, beta, impulse)
    g = np.exp(-np.outer(tau, rates)) @ rho
    head = np.zeros(tau.size)
    for d, amp in inputs:
        live = t > d
        a, ci = t[live] - d, c[live]
        rows = max(1, 2_000_000 // a.size)  # bounded memory for long records
        for lo in range(0, tau.size, rows):
            u = a[None, :] - tau[lo : lo + rows, None]
            w = np.where(u > 0.0, ci[None, :], 0.0)
            u = np.maximum(u, 0.0)
            for h in range(q):
                if impulse:
                    f = np.exp(-beta * m[h] * u) - np.exp(-beta * h * u)
                else:
                    f = _phi(beta * m[h], u) - _phi(beta * h, u)
                head[lo : lo + rows] += amp * lam * gam[h] * np.sum(w * f, axis=1)
    return g + np.exp(-beta * (2 * q - 1) * tau) * head


def _modal_block(poles: np.ndarray):
    """A, b of the real modal form: 1 x 1 blocks for real poles, for each pair p, conj p (p listed
    once, Im p > 0) [[Re p, Im p], [-Im p, Re p]] with b = (2, 0); with c = (Re r, Im r) such a
    block is r / (s - p) + conj(r) / (s - conj p)."""
    blocks, bs = [], []
    for p in poles:
        if p.imag == 0.0:
            blocks.append(np.array([[p.real]]))
            bs.append(1.0)
        else:
            blocks.append(np.array([[p.real, p.imag], [-p.imag, p.real]]))
            bs += [2.0, 0.0]
    return sla.block_diag(*blocks), np.array(bs, dtype=float)


def _residues(poles: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pole and its residue of the real modal form (poles, c) of :func:`_modal_block`."""
    pairs: list[tuple[complex, complex]] = []
    k = 0
    for p in poles:
        if p.imag == 0.0:
            pairs.append((p, c[k]))
            k += 1
        else:
            pairs += [(p, c[k] + 1j * c[k + 1]), (np.conj(p), c[k] - 1j * c[k + 1])]
            k += 2
    roots, res = (np.array(v, dtype=complex) for v in zip(*pairs))
    return roots, res


def _pole_residue_tf(poles: np.ndarray, c: np.ndarray, omega: np.ndarray, ss: control.StateSpace):
    """Transfer function of the real modal form (poles, c) of :func:`_modal_block`, built in
    x = s / scale (O(1) coefficients); None unless its computed poles are Hurwitz and it agrees
    with ``ss`` to 1e-6 on omega (beyond ~25 lightly damped poles neither holds, measured on TCLab)."""
    roots, res = _residues(poles, c)
    scale = float(np.exp(np.mean(np.log(np.abs(roots)))))
    x = roots / scale
    den = np.real(np.poly(x))
    num = np.zeros(den.size - 1)
    for j in range(x.size):
        num = num + np.real(res[j] / scale * np.poly(np.delete(x, j)))
    deg = den.size - 1
    den_s = den / scale ** np.arange(deg, -1, -1)
    num_s = num / scale ** np.arange(deg - 1, -1, -1)
    tf = control.TransferFunction(num_s / den_s[-1], den_s / den_s[-1])
    if not np.all(control.poles(tf).real < 0):
        return None
    if relative_hinf_error(tf, omega, frequency_response(ss, omega)) > 1e-6:
        return None
    return tf


# Hankel matrices above this size cost more than a second to decompose (SVD, 2-core machine).
_HANKEL_MAX = 1200
# Schur forms and balanced reductions of the fit cost O(n^3): ~0.5 s at this many states.
_MAX_STATES = 400


def _hankel_fit(exact, c, t, inputs, q: int, lam: float, beta: float, impulse: bool, tol: float):
    """Stable real modal model of the estimate by the eigensystem realisation algorithm (Kung 1978)
    on samples g_hat(j h) of its impulse response (:func:`_impulse_response`).

    Why: by the AAK theorem no stable model of McMillan degree k is closer to G in
    H-infinity than its (k+1)-th Hankel singular value sigma_{k+1}, and the
    realisation from the truncated SVD of the Hankel matrix [g_hat((i + j) h)]
    comes close to that bound. A rough estimate needs many states: on TCLab
    (q = 1) sigma_k / max|G| > 1 % for k <= 90, the fit reaches 1 % with
    ~110-160 states, which neither Pade nor a 24-pole vector fit (10 %, the fallback it replaced) reach.

    h = pi / omega_top, omega_top the highest frequency where |G| reaches
    tol / 10 of its peak (what folds back lies below that), unless the Hankel
    matrix would exceed _HANKEL_MAX; the window covers the tail of :func:`_tail`
    until what it leaves out is below tol / 10 of the peak too. The model
    C exp(A t) B with exp(A h) the realised transition matrix interpolates the
    samples, except for realised modes at the Nyquist frequency pi / h (negative
    real eigenvalues, where |G| < tol / 10), which become real poles. Candidate orders are the counts of h sigma_k (the continuous
    system's Hankel singular values, approximately) above tol 2^(-j/2) max|G|,
    j = 2..14, below _MAX_STATES; the first candidate within ``tol`` is kept,
    else the best once two in a row did not improve on it.

    Returns ((ss, poles, c, k) of that candidate, the candidate builder k ->
    (poles, c, ss)), or None; ss in the real modal form of :func:`_modal_block`.
    """
    span, spacing = span_and_spacing(t, [d for d, _ in inputs])
    lo, hi = math.log10(0.01 / span), math.log10(100.0 * np.pi / spacing)
    probe = np.logspace(lo, hi, int(20 * (hi - lo)) + 1)
    mag = np.abs(np.asarray(exact(probe), dtype=complex))
    if not np.all(np.isfinite(mag)) or mag.max() == 0.0:
        return None
    peak, floor = mag.max(), 0.1 * tol * mag.max()
    omega_top = probe[np.flatnonzero(mag >= floor)[-1]]
    rho, rates = _tail(c, t, inputs, q, lam, beta, impulse)
    # every tail term decays at least like exp(-beta q tau): bound what lies beyond the window
    left = float(np.sum(np.abs(rho) * np.exp(-rates * span) / rates))
    window = span + (math.log(left / floor) / rates.min() if left > floor else 0.0)
    h = max(np.pi / omega_top, window / (_HANKEL_MAX - 1))
    n = int(math.ceil(window / h)) + 1
    g = _impulse_response(np.arange(2 * n) * h, c, t, inputs, q, lam, beta, impulse)
    U, S, Vt = sla.svd(sla.hankel(g[:n], g[n - 1 : 2 * n - 1]))
    counts = sorted({int(np.sum(h * S > tol * peak * 0.5 ** (j / 2))) for j in range(2, 15)} - {0})
    counts = [k for k in counts if k < min(n, _MAX_STATES)] or [1]
    core = U[:, : counts[-1]].T @ sla.hankel(g[1 : n + 1], g[n : 2 * n]) @ Vt[: counts[-1]].T

    def candidate(k: int):
        sq = np.sqrt(S[:k])
        lam_d, W = np.linalg.eig(core[:k, :k] / np.outer(sq, sq))
        if np.linalg.cond(W) > 1e10:  # (nearly) defective: eig does not raise, the residues would be wrong
            raise np.linalg.LinAlgError("defective realised transition matrix")
        r = (U[0, :k] * sq @ W) * np.linalg.solve(W, sq * Vt[:k, 0])
        # lambda = 0 only shapes the sample at t = 0: it has no continuous-time counterpart
        live = lam_d != 0.0
        lam_d, r = lam_d[live], r[live]
        mu = np.log(lam_d.astype(complex)) / h
        # a negative real lambda is a mode at pi / h, where |G| < tol / 10: kept as a real pole
        mu = np.where(lam_d.imag == 0.0, mu.real + 0j, mu)
        # |lambda| >= 1 (none on TCLab): reflect into Re < 0, which keeps the term's modulus on the
        # axis (|lambda| = 1 exactly gets a decay time of 1e9 windows)
        mu = np.where(mu.real < 0.0, mu, -np.maximum(np.abs(mu.real), 1e-9 / window) + 1j * mu.imag)
        keep = mu.imag >= 0.0
        poles = mu[keep]
        coef = np.concatenate([[z.real] if p.imag == 0.0 else [z.real, z.imag] for p, z in zip(poles, r[keep])])
        A, b = _modal_block(poles)
        return poles, coef, control.StateSpace(A, b[:, None], coef[None, :], np.zeros((1, 1)))

    # G(j omega) of a response that ends at the largest lag varies on the scale 2 pi / span, which
    # the bandwidth grid samples less than once per period at 0.3 rad/s on TCLab: judge with up to 8
    # points per period as well, on a superset of the bandwidth grid, term by term (O(k) per frequency)
    step = max(np.pi / (4.0 * span), omega_top / (4 * _HANKEL_MAX))
    dense = np.arange(1, int(omega_top / step) + 1) * step
    G_dense = np.asarray(exact(dense), dtype=complex)
    best, worse = None, 0
    for k in counts:
        try:
            poles, coef, ss = candidate(k)
        except np.linalg.LinAlgError:  # defective realised transition matrix: no modal form
            continue
        roots, res = _residues(poles, coef)
        grid = _pole_grid(roots, 100)
        omega = np.concatenate([grid, dense])
        G = np.concatenate([np.asarray(exact(grid), dtype=complex), G_dense])
        e = relative_hinf((res / (1j * omega[:, None] - roots)).sum(axis=1), G)
        if best is None or e < best[0]:
            best, worse = (e, (ss, poles, coef, k)), 0
        else:
            worse += 1
        # more states stop helping when the samples alias (e.g. TCLab with its sensor dropout kept)
        if e <= tol or worse == 2:
            break
    return None if best is None else (best[1], candidate)


def _fit_tf(poles, coef, k: int, candidate, omega, ss):
    """The transfer function of the k-state Hankel fit ss if trustworthy (:func:`_pole_residue_tf`),
    else of the largest candidate of fewer states whose is (bisection on the order), or None."""
    tf = _pole_residue_tf(poles, coef, omega, ss)
    if tf is not None:
        return tf
    lo, hi = 0, k  # the tf of lo states is trusted (none at 0), that of hi states is not
    while hi - lo > 1:
        mid = (lo + hi) // 2
        try:
            p_m, c_m, ss_m = candidate(mid)
            tf_m = _pole_residue_tf(p_m, c_m, bandwidth_grid(ss_m), ss_m)
        except np.linalg.LinAlgError:
            tf_m = None
        if tf_m is None:
            hi = mid
        else:
            lo, tf = mid, tf_m
    return tf


def frequency_response(sys, omega) -> np.ndarray:
    """G(j omega) of a SISO control.StateSpace or control.TransferFunction, as a complex array.

    State space: complex Schur form, then one triangular solve per frequency
    (agrees with a dense solve per frequency to 1e-14 relative on the TCLab Pade
    models, 1e-9 on the paper scenario's, cond(A) ~ 4e13; 100-200 state fits
    made a dense O(n^3) solve per frequency too slow).
    (control's own evaluation goes through SLICOT TB05AD, measured here to be
    off by tens of percent on companion-form models.)
    """
    w = np.asarray(omega, dtype=float).ravel()
    s = 1j * w
    if isinstance(sys, control.StateSpace):
        n = sys.A.shape[0]
        if n == 0:
            return np.full(w.shape, sys.D[0, 0], dtype=complex)
        # complex Schur form once, then back substitution for all s together: O(n^2) per frequency
        T, Z = sla.schur(sys.A, output="complex")
        b, c = Z.conj().T @ sys.B[:, 0], sys.C[0] @ Z
        x = np.empty((n, s.size), dtype=complex)
        for i in range(n - 1, -1, -1):
            x[i] = (b[i] + T[i, i + 1 :] @ x[i + 1 :]) / (s - T[i, i])
        return c @ x + sys.D[0, 0]
    if isinstance(sys, control.TransferFunction):
        return np.polyval(sys.num[0][0], s) / np.polyval(sys.den[0][0], s)
    raise InputError(f"expected a control.StateSpace or control.TransferFunction, got {type(sys).__name__}")


def relative_hinf_error(sys, omega, G_exact) -> float:
    """max |G_sys(j w) - G_exact(j w)| / max |G_exact(j w)| over the grid omega (rad/s)."""
    w = np.asarray(omega, dtype=float).ravel()
    g = np.asarray(G_exact, dtype=complex).ravel()
    if w.size == 0 or w.shape != g.shape:
        raise InputError(f"omega and G_exact must be non-empty and of equal length, got {w.size} and {g.size}")
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(g))):
        raise InputError("omega and G_exact must be finite")
    if not np.any(g):
        raise InputError("G_exact is zero on the whole grid: a relative error is undefined")
    return relative_hinf(frequency_response(sys, w), g)


def _pole_grid(poles: np.ndarray, points_per_decade: int) -> np.ndarray:
    """Log grid from 1/100 of the slowest pole's modulus to 100 x the fastest, with every |pole|
    and Im(pole) on it (resonance peaks sit near them)."""
    mod = np.abs(poles[np.abs(poles) > 0])
    if mod.size == 0:
        raise InputError("the model has no nonzero poles: its bandwidth is undefined")
    lo, hi = np.log10(mod.min()) - 2.0, np.log10(mod.max()) + 2.0
    w = np.logspace(lo, hi, int(np.ceil((hi - lo) * points_per_decade)) + 1)
    return np.union1d(np.union1d(w, mod), np.abs(poles.imag[poles.imag > 0]))


def bandwidth_grid(sys, *, points_per_decade: int = 100, drop: float = 1e3) -> np.ndarray:
    """Log grid (rad/s) covering a stable model's bandwidth, with every pole's frequency on it.

    From 1/100 of the slowest pole's modulus up to where |G| has fallen below
    max |G| / ``drop`` for good, but no further than 100 x the fastest pole.
    """
    points_per_decade = _count("points_per_decade", points_per_decade, 1)
    drop = positive("drop", drop)
    poles = np.linalg.eigvals(sys.A) if isinstance(sys, control.StateSpace) else np.asarray(control.poles(sys))
    w = _pole_grid(poles, points_per_decade)
    mag = np.abs(frequency_response(sys, w))
    above = np.flatnonzero(mag >= mag.max() / drop)
    return w[: above[-1] + 1] if above.size else w
