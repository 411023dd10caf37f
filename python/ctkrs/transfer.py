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
from .pade import PadeApproximant, _count, pade_delay_sum
from .reduction import Reduction, balanced_reduction

__all__ = ["RationalModel", "rational_model", "fit_frequency_response", "bandwidth_grid", "relative_hinf_error", "frequency_response"]

_P = np.polynomial.polynomial


@dataclass(frozen=True)
class RationalModel:
    """Rational approximation of eq. 19.

    ``tf`` is the continuous-time transfer function (all poles Re < 0); ``ss``
    the well-scaled state-space realisation of the same model (prefer it for
    further numerics: reduction, simulation, frequency response); ``pade``
    one approximant per step (or the impulse); ``pade_order`` the largest z
    used; ``hinf_error`` the relative H-infinity error of ``tf`` against the
    exact response, when one was supplied. ``method`` is ``"pade"`` (eq. 19
    with the approximants) or ``"fit"`` (the fallback of :func:`fit_frequency_response`,
    used when the Pade model misses ``tol``; ``pade`` then still holds the
    approximants and ``pade_hinf_error`` the Pade model's error).
    """

    tf: control.TransferFunction
    ss: control.StateSpace
    pade: tuple[PadeApproximant, ...]
    pade_order: int
    hinf_error: float | None = None
    method: str = "pade"
    pade_hinf_error: float | None = None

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
    ``hinf_error`` is filled in on :func:`bandwidth_grid` of the model. If that
    error exceeds ``tol`` (relative H-infinity), a stable rational model is
    fitted to ``exact`` instead (:func:`fit_frequency_response`) and returned
    with ``method="fit"`` when it is more accurate. The Pade route cannot
    always reach 1 %: its [z/z] approximant at s = 0 resolves exp(-s a) only
    for |s| a up to about z, while the Taylor coefficients' numerical rank
    caps z (measured on the TCLab record: rank ~10..16 in double precision,
    model error stuck at 9 % for every rho = k / max a, k = 4..30, and z = 10..24,
    accurate to 1e-9 below 0.01 rad/s but not on the 0.02..0.4 rad/s part of
    the band, where max a * omega ~ 20..400).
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

    is_impulse = impulse is not None
    B = beta * (2 * q - 1)
    pades, polys, blocks = [], [], []
    for d, amp in inputs:
        live = tv > d
        if not np.any(live):
            raise InputError(f"no sample time after the input time {d}: nothing identifies G")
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
    hinf = None
    pade_order = max(p.order for p in pades)
    if exact is not None:
        omega = bandwidth_grid(ss)
        hinf = relative_hinf_error(tf, omega, exact(omega))
        if hinf > tol:
            fit = _fit_model(exact, ss, tv, inputs, tol)
            if fit is not None and fit[2] < hinf:
                return RationalModel(tf=fit[0], ss=fit[1], pade=tuple(pades), pade_order=pade_order,
                                     hinf_error=fit[2], method="fit", pade_hinf_error=hinf)
    return RationalModel(tf=tf, ss=ss, pade=tuple(pades), pade_order=pade_order, hinf_error=hinf,
                         pade_hinf_error=hinf)


def _fit_grid(exact, ss: control.StateSpace, t: np.ndarray, inputs) -> np.ndarray:
    """Log grid for the fallback fit: from 1/1000 of the slowest time scale (the Pade model's
    slowest pole, 1 / record span) to 10 x the Nyquist frequency of the finest sampling."""
    mod = np.abs(np.linalg.eigvals(ss.A))
    span = float(t.max() - min(d for d, _ in inputs))
    dt = np.diff(np.unique(t))
    lo = np.log10(min(mod[mod > 0].min() if np.any(mod > 0) else np.inf, 1.0 / span)) - 3.0
    hi = np.log10(max(10.0 * np.pi / dt.min() if dt.size else 1.0, 100.0 * mod.max()))
    return np.logspace(lo, hi, int(np.ceil((hi - lo) * 60)) + 1)


def _fit_model(exact, ss, t, inputs, tol):
    """Best of :func:`fit_frequency_response` by its error on its own :func:`bandwidth_grid`."""
    omega = _fit_grid(exact, ss, t, inputs)
    G = np.asarray(exact(omega), dtype=complex)
    if not np.all(np.isfinite(G)):
        return None
    best = None
    # Beyond 24 poles the fits measured no better (TCLab: 0.106-0.114 for n = 6..24) and cost grows as n^2.
    for n in range(2, 25, 2):
        try:
            tf_f, ss_f = fit_frequency_response(omega, G, n)
            e = relative_hinf_error(tf_f, bandwidth_grid(ss_f), exact(bandwidth_grid(ss_f)))
        except (NumericalError, np.linalg.LinAlgError, InputError):
            continue
        if best is None or e < best[2]:
            best = (tf_f, ss_f, e)
        if e <= 0.5 * tol:
            break
    return best


def _vf_basis(s: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Real-parameter partial-fraction basis: 1/(s - p) for real p; for each pair p, conj p
    (p listed once, Im p > 0) 1/(s - p) + 1/(s - conj p) and j/(s - p) - j/(s - conj p)."""
    cols = []
    for p in poles:
        if p.imag == 0.0:
            cols.append(1.0 / (s - p.real))
        else:
            u, v = 1.0 / (s - p), 1.0 / (s - np.conj(p))
            cols += [u + v, 1j * (u - v)]
    return np.stack(cols, axis=1)


def _vf_block(poles: np.ndarray):
    """A, b of the real modal form matching :func:`_vf_basis` column by column."""
    blocks, bs = [], []
    for p in poles:
        if p.imag == 0.0:
            blocks.append(np.array([[p.real]]))
            bs.append(1.0)
        else:
            blocks.append(np.array([[p.real, p.imag], [-p.imag, p.real]]))
            bs += [2.0, 0.0]
    return sla.block_diag(*blocks), np.array(bs, dtype=float).ravel()


def _stable_poles(lam: np.ndarray, floor: float) -> np.ndarray:
    """Reflect unstable poles into the left half-plane; one entry per real pole / conjugate pair."""
    lam = np.where(lam.real > -floor, -np.abs(lam.real) - floor + 1j * lam.imag, lam)
    real = lam[np.abs(lam.imag) <= 1e-12 * np.abs(lam)].real
    cplx = lam[lam.imag > 1e-12 * np.abs(lam)]
    return np.concatenate([real.astype(complex), cplx])


def fit_frequency_response(omega, G, n: int, *, iterations: int = 12):
    """Stable strictly proper real model of McMillan degree ~n fitted to G(j omega) (vector fitting).

    Gustavsen & Semlyen's vector fitting (1999) with relaxed-free pole relocation, unstable
    poles reflected into Re < 0 after every iteration, then a linear least-squares fit of the
    residues with the final poles (absolute error, matching :func:`relative_hinf_error`).
    Returns (tf, ss); ss is the real modal form, tf its transfer function (balanced
    realisation's coefficients if the direct ones have non-Hurwitz computed roots).
    """
    w = np.asarray(omega, dtype=float).ravel()
    g = np.asarray(G, dtype=complex).ravel()
    n = _count("n", n, 1)
    s = 1j * w
    wpos = w[w > 0]
    floor = 1e-6 * wpos.min()
    beta = np.logspace(np.log10(wpos.min()), np.log10(wpos.max()), max(n // 2, 1))
    poles = -beta / 100.0 + 1j * beta
    if n % 2:
        poles = np.concatenate([[-wpos.min() + 0j], poles])
    for _ in range(iterations):
        Phi = _vf_basis(s, poles)
        K = np.hstack([Phi, -g[:, None] * Phi])
        M = np.vstack([K.real, K.imag])
        rhs = np.concatenate([g.real, g.imag])
        sc = np.linalg.norm(M, axis=0)
        sc[sc == 0] = 1.0
        x = np.linalg.lstsq(M / sc, rhs, rcond=None)[0] / sc
        ct = x[Phi.shape[1]:]
        A, b = _vf_block(poles)
        lam = np.linalg.eigvals(A - np.outer(b, ct))
        if not np.all(np.isfinite(lam)):
            raise NumericalError("vector fitting diverged")
        poles = _stable_poles(lam, floor)
    Phi = _vf_basis(s, poles)
    M = np.vstack([Phi.real, Phi.imag])
    sc = np.linalg.norm(M, axis=0)
    sc[sc == 0] = 1.0
    c = np.linalg.lstsq(M / sc, np.concatenate([g.real, g.imag]), rcond=None)[0] / sc
    A, b = _vf_block(poles)
    ss = control.StateSpace(A, b[:, None], c[None, :], np.zeros((1, 1)))
    if not np.all(np.linalg.eigvals(A).real < 0):
        raise NumericalError("the fitted model is not asymptotically stable")
    scale = float(np.exp(np.mean(np.log(np.abs(np.linalg.eigvals(A))))))
    # Transfer function from poles and residues, in x = s / scale (O(1) coefficients).
    roots = []
    for p in poles:
        roots += [p] if p.imag == 0.0 else [p, np.conj(p)]
    roots = np.array(roots) / scale
    den = np.real(np.poly(roots))
    num = np.zeros(den.size - 1)
    k = 0
    for p in poles:
        if p.imag == 0.0:
            r = [(c[k], p)]
            k += 1
        else:
            r = [(c[k] + 1j * c[k + 1], p), (c[k] - 1j * c[k + 1], np.conj(p))]
            k += 2
        for res, pk in r:
            others = np.poly(np.delete(roots, np.argmin(np.abs(roots - pk / scale))))
            num = num + np.real(res / scale * others)
    # in x: G = sum res/(scale (x - p/scale)); back to s: coefficient of x^j -> s^j / scale^j
    deg = den.size - 1
    den_s = den / scale ** np.arange(deg, -1, -1)
    num_s = num / scale ** np.arange(deg - 1, -1, -1)
    tf = control.TransferFunction(num_s / den_s[-1], den_s / den_s[-1])
    omega_chk = w[:: max(w.size // 200, 1)]
    if not np.all(control.poles(tf).real < 0) or relative_hinf_error(
        tf, omega_chk, frequency_response(ss, omega_chk)
    ) > 1e-6:
        tf = balanced_reduction(ss, ss.nstates, method="truncate").tf
        if not np.all(control.poles(tf).real < 0):
            raise NumericalError("the fitted transfer function's computed poles are not Hurwitz")
    return tf, ss


def frequency_response(sys, omega) -> np.ndarray:
    """G(j omega) of a SISO control.StateSpace or control.TransferFunction, as a complex array.

    State space: one dense solve per frequency. (control's own evaluation goes
    through SLICOT TB05AD, measured here to be off by tens of percent on
    companion-form models.)
    """
    w = np.asarray(omega, dtype=float).ravel()
    s = 1j * w
    if isinstance(sys, control.StateSpace):
        A, B, C, D = sys.A, sys.B, sys.C, sys.D
        n = A.shape[0]
        if n == 0:
            return np.full(w.shape, D[0, 0], dtype=complex)
        M = s[:, None, None] * np.eye(n) - A[None, :, :]
        x = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (w.size, n, 1)))
        return (C @ x)[:, 0, 0] + D[0, 0]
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
    ref = np.max(np.abs(g))
    if ref == 0.0:
        raise InputError("G_exact is zero on the whole grid: a relative error is undefined")
    return float(np.max(np.abs(frequency_response(sys, w) - g)) / ref)


def bandwidth_grid(sys, *, points_per_decade: int = 100, drop: float = 1e3) -> np.ndarray:
    """Log grid (rad/s) covering a stable model's bandwidth, with every pole's frequency on it.

    From 1/100 of the slowest pole's modulus up to where |G| has fallen below
    max |G| / ``drop`` for good, but no further than 100 x the fastest pole.
    """
    points_per_decade = _count("points_per_decade", points_per_decade, 1)
    drop = positive("drop", drop)
    poles = np.linalg.eigvals(sys.A) if isinstance(sys, control.StateSpace) else np.asarray(control.poles(sys))
    mod = np.abs(poles[np.abs(poles) > 0])
    if mod.size == 0:
        raise InputError("the model has no nonzero poles: its bandwidth is undefined")
    lo, hi = np.log10(mod.min()) - 2.0, np.log10(mod.max()) + 2.0
    w = np.logspace(lo, hi, int(np.ceil((hi - lo) * points_per_decade)) + 1)
    # resonance peaks sit near |pole| and Im(pole): put them on the grid
    w = np.union1d(np.union1d(w, mod), np.abs(poles.imag[poles.imag > 0]))
    mag = np.abs(frequency_response(sys, w))
    above = np.flatnonzero(mag >= mag.max() / drop)
    return w[: above[-1] + 1] if above.size else w
