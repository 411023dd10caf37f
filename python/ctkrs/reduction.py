"""Hankel singular values and balanced reduction (paper section 3.5).

The identified model after the Pade step (Theorem 2) has many states; the
paper reduces it with MATLAB's ``balred`` (Varga 1991) to the fewest states
whose normalised Hankel singular values add up to more than a threshold.
SLICOT does the work: AB09AD / AB09ND compute the Hankel singular values from
Cholesky factors of the Gramians (Hammarling's method), so they are never NaN
as sqrt(eig(Wo Wc)) can be, and then either truncate the balanced realisation
or residualise it (singular perturbation approximation, "matchdc": the DC gain
is kept exactly; ``balred``'s default, hence what the paper's reduced model
is). Both obey ||G - G_r||_inf <= 2 * (sum of the discarded singular values).

The default, "auto", truncates a strictly proper model (D = 0) and residualises the others.
Residualisation adds the feedthrough D_r = D - C_2 A_22^-1 B_2 of the discarded states, so a
strictly proper model came back biproper (issue 25, the TCLab demo's 24-state Pade model: a
4-state model with D = 6.4e-4, its magnitude flat at -64 dB and its phase back to -15 deg at
high frequency, 0.24 % off eq. 19); truncation keeps D = 0 (4 states, 0.34 %), its DC gain 0.21 %
off instead of exact.

Why not ``control.hsvd`` / ``control.balred`` (issue 17, measured on the TCLab demo's 24-state Pade
model): ``hsvd`` takes sqrt(eig(Wo Wc)), and its smallest values come out imaginary (up to
4.7e-4 j) where AB09AD's are real and non-negative (down to 3e-20), so the threshold rule would
see complex numbers; ``balred`` calls the same AB09AD/AB09ND with JOB = 'B' but without
equilibration (EQUIL = 'N' fixed), and gives the same 4-state model here (0.258 % relative
H-infinity error either way). One SLICOT path serves both the values and the reduction.

The square-root method (JOB = 'B') is used, not the balancing-free one
(JOB = 'N'): with JOB = 'N' slycot's wrappers corrupt the heap for some orders
(measured here for AB09AD; python-control/Slycot#245 reports it for AB09ND).
"""

from __future__ import annotations

import math
import operator
import warnings
from dataclasses import dataclass

import control
import numpy as np

from ._optional import require
from .errors import InputError, NumericalError

__all__ = ["Reduction", "hankel_singular_values", "balanced_reduction", "reduction_order"]


@dataclass(frozen=True)
class Reduction:
    """A balanced reduction: ``tf``/``ss`` the reduced model, ``order`` its states,
    ``hsv`` the Hankel singular values of the full model (decreasing),
    ``error_bound`` = 2 * sum of the discarded ones, a bound on ||G - G_r||_inf, and
    ``method`` the one used, "matchdc" (residualisation) or "truncate"."""

    tf: control.TransferFunction
    ss: control.StateSpace
    order: int
    hsv: np.ndarray
    error_bound: float
    method: str = "matchdc"

    @property
    def method_text(self) -> str:
        """The method in words, for summaries."""
        return "balanced truncation" if self.method == "truncate" else "balanced residualisation (DC gain kept)"


def _state_space(sys) -> control.StateSpace:
    if isinstance(sys, control.TransferFunction):
        sys = control.tf2ss(sys)
    if not isinstance(sys, control.StateSpace):
        raise InputError(f"expected a control.StateSpace or control.TransferFunction, got {type(sys).__name__}")
    if not sys.isctime(strict=True):
        raise InputError("balanced reduction here is for continuous-time systems only")
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise InputError(f"expected a SISO system, got {sys.ninputs} inputs and {sys.noutputs} outputs")
    if sys.nstates == 0:
        raise InputError("the system has no states: nothing to reduce")
    if not np.all(np.isfinite(sys.A)) or not np.all(np.isfinite(sys.B)) or not np.all(np.isfinite(sys.C)):
        raise InputError("the system matrices must be finite")
    if not np.all(np.linalg.eigvals(sys.A).real < 0):
        raise InputError("the system is not asymptotically stable: Hankel singular values are undefined")
    return sys


_METHODS = ("auto", "matchdc", "truncate")


def _slicot_reduce(ss: control.StateSpace, nr: int, method: str):
    """AB09ND (matchdc) or AB09AD (truncate), with equilibration.

    A request above the minimal order is lowered to it; SLICOT warns about
    that (SlycotResultWarning), which is expected here and silenced narrowly.
    """
    slycot = require("slycot", "balanced reduction (SLICOT AB09AD/AB09ND)")  # the ctkrs[reduce] extra
    ab09ad, ab09nd = slycot.ab09ad, slycot.ab09nd
    SlycotArithmeticError = slycot.exceptions.SlycotArithmeticError
    SlycotResultWarning = slycot.exceptions.SlycotResultWarning
    n = ss.nstates
    # Fortran-ordered copies: f2py would otherwise overwrite the caller's B and C in place.
    A, B, C, D = (np.array(M, dtype=float, order="F") for M in (ss.A, ss.B, ss.C, ss.D))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SlycotResultWarning)
            if method == "matchdc":
                nr_out, Ar, Br, Cr, Dr, _, hsv = ab09nd(
                    "C", "B", "S", n, 1, 1, A, B, C, D, nr=nr, alpha=0.0, tol1=0.0, tol2=0.0
                )
            else:
                nr_out, Ar, Br, Cr, hsv = ab09ad("C", "B", "S", n, 1, 1, A, B, C, nr=nr, tol=0.0)
                Dr = D
    except SlycotArithmeticError as exc:
        raise NumericalError(f"balanced reduction failed in SLICOT: {exc}") from exc
    hsv = np.asarray(hsv, dtype=float)
    if not np.all(np.isfinite(hsv)) or np.any(hsv < 0):
        raise NumericalError("Hankel singular values are not finite and non-negative")
    nr_out = int(nr_out)
    return nr_out, Ar[:nr_out, :nr_out], Br[:nr_out, :], Cr[:, :nr_out], np.asarray(Dr, dtype=float), hsv


def hankel_singular_values(sys) -> np.ndarray:
    """Hankel singular values of a stable SISO system, decreasing (never NaN)."""
    ss = _state_space(sys)
    return _slicot_reduce(ss, ss.nstates, "truncate")[5]


def reduction_order(hsv, reduce) -> int:
    """States to keep: ``reduce`` itself (an int) or, for a float threshold in (0, 1), the
    fewest leading states whose normalised cumulative Hankel singular values exceed it
    (the paper's rule, section 3.5)."""
    hsv = np.asarray(hsv, dtype=float)
    n = hsv.size
    if isinstance(reduce, bool):
        raise InputError(f"reduce must be an int (order) or a float in (0, 1) (threshold), got {reduce!r}")
    if isinstance(reduce, (int, np.integer)):
        k = operator.index(reduce)
        if not 1 <= k <= n:
            raise InputError(f"reduce = {k}: the target order must be between 1 and {n}, the model's number of states")
        return k
    if isinstance(reduce, (float, np.floating)):
        thr = float(reduce)
        if not (math.isfinite(thr) and 0.0 < thr < 1.0):
            raise InputError(f"reduce = {thr}: a threshold must lie in (0, 1); pass an int for an explicit order")
        total = hsv.sum()
        if total == 0.0:
            return 1
        cum = np.cumsum(hsv) / total
        return int(min(np.searchsorted(cum, thr, side="right") + 1, n))
    raise InputError(f"reduce must be an int (order) or a float in (0, 1) (threshold), got {reduce!r}")


def balanced_reduction(sys, reduce, *, method: str = "auto") -> Reduction:
    """Balanced reduction of a stable SISO system to ``reduce`` states (int) or by the
    Hankel singular value threshold ``reduce`` in (0, 1) (section 3.5).

    method: "matchdc" (balanced residualisation, DC gain kept, as MATLAB's
    ``balred`` used in the paper), "truncate" (balanced truncation, D kept), or
    "auto" (the default): truncation for a strictly proper system, which then stays
    strictly proper, residualisation otherwise. The reduced order can come out below
    the request when the realisation is not minimal (states with numerically zero
    Hankel singular value are dropped).
    """
    if method not in _METHODS:
        raise InputError(f"method must be one of {_METHODS}, got {method!r}")
    ss = _state_space(sys)
    if method == "auto":
        method = "truncate" if not np.any(np.asarray(ss.D)) else "matchdc"
    hsv = hankel_singular_values(ss)
    if hsv[0] == 0.0:
        raise InputError("the system is zero (all Hankel singular values vanish): nothing to reduce")
    k = reduction_order(hsv, reduce)
    nr, Ar, Br, Cr, Dr, _ = _slicot_reduce(ss, k, method)
    if not np.all(np.linalg.eigvals(Ar).real < 0):
        raise NumericalError("the reduced model is not asymptotically stable")
    red = control.StateSpace(Ar, Br, Cr, Dr)
    return Reduction(
        tf=control.ss2tf(red), ss=red, order=nr, hsv=hsv, error_bound=float(2.0 * hsv[nr:].sum()), method=method
    )
