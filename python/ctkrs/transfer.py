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
impulse response g_hat itself is realised (:mod:`ctkrs.realization`). The
frequency utilities (:func:`frequency_response`, :func:`bandwidth_grid`,
:func:`relative_hinf_error`) live in :mod:`ctkrs.frequency` and are re-exported
here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import control
import numpy as np
import scipy.linalg as sla

from . import _core
from ._validate import array1, positive
from .errors import InputError, NumericalError
from .frequency import bandwidth_grid, frequency_response, relative_hinf_error
from .pade import PadeApproximant, _count, pade_delay_sum
from .realization import _fit_tf, _hankel_fit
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
    ``"fit"`` (the Hankel fit of the impulse response, :func:`ctkrs.realization._hankel_fit`, used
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

    def reduce(self, reduce: int | float, *, method: str = "auto") -> Reduction:
        """Balanced reduction of this model (section 3.5), see :func:`ctkrs.reduction.balanced_reduction`."""
        return balanced_reduction(self.ss, reduce, method=method)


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
    gam = np.asarray(_core.kernel_weights(q))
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
    gam = np.asarray(_core.kernel_weights(q))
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
    core: "_core.CoreModel | None" = None,
) -> RationalModel:
    """Stable rational transfer function of eq. 19 (Proposition 3, Theorem 2).

    c: coefficients of eq. 5, one per sample time t (samples at or before an
    input time are ignored for that input). Exactly one of ``steps`` (a
    sequence of (d_k, Delta_k)) or ``impulse`` ((d, A)). lam, beta, order (= q)
    are the kernel hyperparameters, ``pade_order`` the starting z. ``core``: the model's own
    handle (``KernelModel`` passes it; built from c, t, lam, beta, order when None). Pade's
    closed form is that of the stable spline; a model of another kernel (``core.kernel``, e.g.
    "dc") is realised from its impulse response, which needs ``exact``.

    ``exact`` optionally maps omega (rad/s) to the exact G(j omega); then
    ``hinf_error`` (of ``ss``) and ``tf_hinf_error`` are filled in on
    :func:`bandwidth_grid` of ``ss``. If the Pade model misses ``tol`` (relative
    H-infinity), the estimate's impulse response is realised instead
    (:func:`ctkrs.realization._hankel_fit`) and returned with ``method="fit"`` when more accurate.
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
    if core is None:
        core = _core.CoreModel(
            tv, cv, ("impulse", [inputs[0][0]], [inputs[0][1]]) if is_impulse
            else ("step", [d for d, _ in inputs], [a for _, a in inputs]), "ss", q, lam, [beta],
        )

    def hankel(pades: tuple, pade_order: int, pade_err: float | None) -> RationalModel | None:
        """The Hankel fit as a RationalModel, if it beats ``pade_err`` (None: no Pade model)."""
        fit = _hankel_fit(exact, core, tv, inputs, tol)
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

    if core.kernel != "ss":
        # Pade's closed form (Theorem 2) is the stable spline's: another kernel's estimate is realised.
        if exact is None:
            raise InputError(f"a {core.kernel!r} model's rational model realises its impulse response: give exact=")
        fit = hankel((), 0, None)
        if fit is None:
            raise NumericalError(
                f"no stable realisation of the {core.kernel!r} estimate's impulse response (the rational model of a "
                "kernel other than the stable spline) was found: use the exact frequency response"
            )
        return fit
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


