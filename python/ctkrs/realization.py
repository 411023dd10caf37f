"""The estimate's impulse response realised as a stable state-space model (Hankel / ERA fit).

:func:`ctkrs.transfer.rational_model` falls back on this when the Pade model of
eq. 19 misses its tolerance or no order of it is stable: the impulse response
g_hat itself (``_core.CoreModel.impulse_response``) is sampled and realised by the eigensystem
realisation algorithm (:func:`_hankel_fit`), in real modal form, and
:func:`_fit_tf` finds a transfer function of it that polynomial coefficients
can carry.

A rough estimate can need far more states than polynomial coefficients carry:
on the TCLab record (q = 1, beta on its lower bound) g_hat wiggles by ~6 % of
its peak (it follows the quantised sensor) and G(j omega) by about its own size
above ~0.03 rad/s; its Hankel singular values put any stable model of fewer
than ~90 states more than 1 % away (AAK), so the fit's ``ss`` has 100-160
states while its ``tf`` keeps ~25.
"""

from __future__ import annotations

import math

import control
import numpy as np
import scipy.linalg as sla

from .frequency import _pole_grid, bandwidth_grid, frequency_response, relative_hinf_error
from .metrics import relative_hinf, span_and_spacing

__all__: list[str] = []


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


def _hankel_fit(exact, core, t, inputs, tol: float):
    """Stable real modal model of the estimate by the eigensystem realisation algorithm (Kung 1978)
    on samples g_hat(j h) of its impulse response (``core``, a ``_core.CoreModel``; ``t`` its sample
    times, ``inputs`` the input components seen by them).

    Why: by the AAK theorem no stable model of McMillan degree k is closer to G in
    H-infinity than its (k+1)-th Hankel singular value sigma_{k+1}, and the
    realisation from the truncated SVD of the Hankel matrix [g_hat((i + j) h)]
    comes close to that bound. A rough estimate needs many states: on TCLab
    (q = 1) sigma_k / max|G| > 1 % for k <= 90, the fit reaches 1 % with
    ~110-160 states, which neither Pade nor a 24-pole vector fit (10 %, the fallback it replaced) reach.

    h = pi / omega_top, omega_top the highest frequency where |G| reaches
    tol / 10 of its peak (what folds back lies below that), unless the Hankel
    matrix would exceed _HANKEL_MAX; the window covers the tail of ``core.tail()``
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
    rho, rates, lag = core.tail()
    # every tail term decays at least like exp(-beta q tau): bound what lies beyond the window
    left = float(np.sum(np.abs(rho) * np.exp(-rates * (span - lag)) / rates))
    window = span + (math.log(left / floor) / rates.min() if left > floor else 0.0)
    h = max(np.pi / omega_top, window / (_HANKEL_MAX - 1))
    n = int(math.ceil(window / h)) + 1
    g = core.impulse_response(np.arange(2 * n) * h)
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
