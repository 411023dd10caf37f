"""What the CLI summary and the figure say about a model: the rational check, record FIT, time constants, TF text.

:func:`rational_check` builds the rational model (eq. 19 with the Pade
approximant of Theorem 2, or the Hankel fit of :mod:`ctkrs.realization`) and
its balanced reduction (section 3.5) once, and measures both against the exact
frequency response (eq. 19) in a typed :class:`RationalCheck`;
:func:`fit_time_constants` gives the poles of a least-squares second-order
fit to the estimated step response (the summary's headline, the same with or
without the rational model), :func:`pole_time_constants` those of the reduced
model when it is accurate, :func:`dominant_time_constants` the latter, else the
former, saying which; each with the FIT of the model they come from; :func:`format_transfer_function` renders a transfer function on one line.
No figures here (:mod:`ctkrs.plotting`), no matplotlib.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .metrics import fit_from_residual, relative_hinf, span_and_spacing

if TYPE_CHECKING:
    from .model import KernelModel

__all__ = [
    "ACCURATE_HINF",
    "DEFAULT_REDUCE",
    "MAX_REDUCED_STATES",
    "WEAK_MODE",
    "ReducedBy",
    "RationalCheck",
    "TimeConstants",
    "frequency_grid",
    "rational_check",
    "record_fit",
    "dominant_time_constants",
    "pole_time_constants",
    "fit_time_constants",
    "second_order_fit",
    "modal_weights",
    "format_transfer_function",
    "format_percent",
    "states",
]

#: A rational model whose relative H-infinity error against eq. 19 (on
#: :func:`frequency_grid`) exceeds this is reported as inaccurate and its poles
#: are not turned into time constants.
ACCURATE_HINF = 0.10

#: Default reduction for the figure and the CLI summary: keep the fewest states whose
#: normalised Hankel singular values add up to more than 0.99 (the paper's rule, section 3.5).
DEFAULT_REDUCE = 0.99

#: A threshold reduction that would keep more states than this is capped here (summary and figure).
MAX_REDUCED_STATES = 4


def _span_and_spacing(model: "KernelModel") -> tuple[float, float]:
    return span_and_spacing(model.t, [float(model.input.start)])


def frequency_grid(model: "KernelModel", n: int = 500) -> np.ndarray:
    """Log-spaced frequencies [rad per time unit] the record can speak about.

    From 0.1 / T (T = record length after the input starts: the DC plateau)
    to pi / dt (dt = median sample spacing: the Nyquist frequency of the
    typical sampling); the exact response (eq. 19) above it is the kernel's
    extrapolation, not information from the data.
    """
    span, dt = _span_and_spacing(model)
    lo, hi = 0.1 / span, math.pi / dt
    if not hi > 10.0 * lo:
        hi = 1e3 * lo
    return np.logspace(math.log10(lo), math.log10(hi), int(n))


def _response(sys: Any, omega: np.ndarray) -> np.ndarray:
    from .frequency import frequency_response

    return frequency_response(sys, omega)


def _one_line(e: BaseException) -> str:
    msg = " ".join(str(e).split())
    return f"{type(e).__name__}: {msg}" if msg else type(e).__name__


class ReducedBy(enum.Enum):
    """How :func:`rational_check` chose the reduced order (``RationalCheck.reduced_by``)."""

    THRESHOLD = "threshold"  #: the Hankel singular value threshold's own order
    CAPPED = "capped"  #: the threshold kept more than ``max_states`` states: capped there
    STATES = "states"  #: the number of states asked for


@dataclass(frozen=True)
class RationalCheck:
    """The exact response (eq. 19) on ``omega`` and the rational models measured against it.

    ``full`` is the rational model of eq. 19 with the Pade approximant of the
    delay sum (Theorem 2), or the realisation of the estimated impulse response
    (Hankel / ERA fit) that :func:`ctkrs.transfer.rational_model` falls back on (``full_method`` =
    ``"pade"`` or ``"fit"``), ``reduced`` its balanced reduction (section 3.5) by
    ``reduce`` (an int: states; a float: Hankel singular value threshold);
    each a python-control system (state space when available, the better
    conditioned realisation), or None when it could not be built, with the
    reason in ``failure`` (``requested`` is False when they were not asked
    for: ``build=False``); ``reduced_by`` (a :class:`ReducedBy`) says how the
    reduced order was chosen and ``reduce_note`` says it in words. ``*_error`` is the relative H-infinity error max |G_r - G| / max |G|
    on ``omega``; ``reduced_fit`` the FIT (eq. 27) of the reduced model's output on
    the identification record (the measure of :attr:`KernelModel.fit_percent`): a
    rough estimate's exact response ripples, and a low-order model can be far from
    it in H-infinity yet fit the record nearly as well.
    """

    omega: np.ndarray
    exact: np.ndarray
    reduce: int | float
    full: Any = None
    full_order: int | None = None
    full_error: float | None = None
    full_response: np.ndarray | None = field(default=None, repr=False)
    reduced: Any = None
    reduced_tf: Any = None
    reduced_order: int | None = None
    reduced_error: float | None = None
    reduced_response: np.ndarray | None = field(default=None, repr=False)
    reduce_note: str = ""
    reduced_fit: float | None = None
    full_method: str = "pade"
    failure: str | None = None
    requested: bool = True
    reduced_by: ReducedBy | None = None
    reduced_method: str = ""
    """How it was reduced, in words (:attr:`ctkrs.reduction.Reduction.method_text`)."""

    @property
    def full_label(self) -> str:
        """How the full rational model was built (``RationalModel.method`` of :mod:`ctkrs.transfer`)."""
        if self.full_method == "fit":
            return ("the Hankel (ERA) realisation of the estimated impulse response (the Pade route, Theorem 2, "
                    "being less accurate or unstable for this estimate, or not that of its kernel)")
        return "the Pade realisation of eq. 19, Theorem 2"

    @property
    def accurate(self) -> bool:
        """True when the reduced model is within :data:`ACCURATE_HINF` of eq. 19."""
        return self.reduced_error is not None and self.reduced_error <= ACCURATE_HINF

    @property
    def rejected(self) -> bool:
        """True when a reduced model was built but misses :data:`ACCURATE_HINF`: the summary and the
        figure report it as rejected, not as the model."""
        return self.reduced is not None and not self.accurate


def rational_check(
    model: "KernelModel",
    reduce: int | float = DEFAULT_REDUCE,
    omega: Any = None,
    pade_order: int = 25,
    max_states: int | None = MAX_REDUCED_STATES,
    build: bool = True,
) -> RationalCheck:
    """Build the rational model (eq. 19 with Theorem 2) and its reduction (section 3.5) once,
    and measure both against the exact frequency response (eq. 19) on ``omega``
    (default :func:`frequency_grid`).

    ``reduce``: an int (states) or a Hankel singular value threshold in (0, 1);
    a threshold that would keep more than ``max_states`` states is capped
    there (a readable summary). ``build=False`` skips the rational models
    (their construction can take a while on long records) and records that
    in ``failure``. Never raises for a model that cannot be made rational:
    the reason is returned in ``failure``."""
    w = frequency_grid(model) if omega is None else np.asarray(omega, dtype=float)
    exact = model.frequency_response(w)
    if not build:
        return RationalCheck(omega=w, exact=exact, reduce=reduce, failure="not requested", requested=False)
    out: dict[str, Any] = {}
    try:
        if hasattr(model, "rational_model"):
            rm = model.rational_model(pade_order)
            full, full_order = rm.ss, rm.order
            out["full_method"] = str(getattr(rm, "method", "pade"))
        else:  # only the interface of interface.md
            rm = None
            full = model.transfer_function(pade_order)
            full_order = len(full.den[0][0]) - 1
        g = _response(full, w)
        out.update(full=full, full_order=full_order, full_response=g, full_error=relative_hinf(g, exact))
    except Exception as e:  # a guard: the figure and the summary must not die with the optional rational model
        return RationalCheck(omega=w, exact=exact, reduce=reduce, failure=_one_line(e))

    def reduced(r: int | float) -> tuple[Any, Any, int, str]:
        if rm is not None:
            red = rm.reduce(r)
            return red.ss, red.tf, int(red.order), red.method_text
        tf = model.transfer_function(pade_order, reduce=r)
        return tf, tf, len(tf.den[0][0]) - 1, "balanced reduction"

    try:
        rsys, rtf, rorder, how = reduced(reduce)
        by, note = ((ReducedBy.THRESHOLD, f"Hankel threshold {reduce:g}") if isinstance(reduce, float)
                    else (ReducedBy.STATES, f"{states(reduce)} requested"))
        if isinstance(reduce, float) and max_states is not None and rorder > max_states:
            by, note = ReducedBy.CAPPED, f"Hankel threshold {reduce:g} keeps {states(rorder)}, capped at {max_states}"
            rsys, rtf, rorder, how = reduced(int(max_states))
        gr = _response(rsys, w)
        out.update(reduced=rsys, reduced_tf=rtf, reduced_order=rorder, reduced_response=gr,
                   reduced_error=relative_hinf(gr, exact), reduce_note=note, reduced_by=by, reduced_method=how)
    except Exception as e:  # the full model stays usable
        out["failure"] = f"reduction failed: {_one_line(e)}"
    if out.get("reduced") is not None:
        try:
            out["reduced_fit"] = record_fit(model, out["reduced"])
        except Exception:  # a guard, as above: the FIT is a side figure of the summary
            out["reduced_fit"] = None
    return RationalCheck(omega=w, exact=exact, reduce=reduce, **out)


def record_fit(model: "KernelModel", sys: Any) -> float | None:
    """FIT (eq. 27) of a stable model's output to the model's own input, on its identification
    record in the convention of :attr:`KernelModel.fit_percent` (the whole record, the system at
    rest before the input, less the outliers: :meth:`KernelModel.record_fit_of`); None if the output
    is not finite.
    The output is exact at any sample times (:func:`ctkrs.simulate.simulate`)."""
    from .simulate import simulate

    y = simulate(sys, model.t, model.input)
    return model.record_fit_of(y) if np.all(np.isfinite(y)) else None


@dataclass(frozen=True)
class TimeConstants:
    """The dominant poles of the identified system [time unit], slowest first, and where they come from.

    ``poles`` are the poles (one per conjugate pair, Im p > 0); ``values`` the time constants
    tau = -1 / p of the real ones only: a complex pair has no time constant and is described by
    its natural frequency and damping (:attr:`pairs`, :meth:`describe`). ``source`` is
    ``"second-order fit"`` (least squares K / (s^2 / wn^2 + 2 zeta s / wn + 1), complex or real
    poles, to the estimated step response over the record: :func:`second_order_fit`, independent
    of the rational model) or ``"reduced model poles"`` (the balanced reduction, used only when
    it is accurate); ``note`` says how; ``fit`` is the FIT (eq. 27) of the second-order step response
    to the estimate's, and ``record_fit`` the FIT of the model the poles come from on the whole
    identification record (:func:`record_fit`), in percent (None when not measured).
    """

    values: tuple[float, ...]
    source: str
    note: str
    poles: tuple[complex, ...] = ()
    fit: float | None = None
    record_fit: float | None = None

    @property
    def pairs(self) -> tuple[tuple[float, float], ...]:
        """(natural frequency wn = |p|, damping zeta = -Re p / |p|) of each complex pair."""
        return tuple((abs(p), -p.real / abs(p)) for p in self.poles if p.imag != 0)

    def describe(self, unit: str = "s") -> str:
        """The modes (a time constant per real pole, wn and zeta per complex pair), then their
        provenance and fit quality on an indented second line."""
        vals = ", ".join(_describe_mode(p, unit, digits=4) for p in self.poles) or "none"
        return f"{vals}\n    ({self.source}: {self.note})"


#: Modes whose share of the step response (|r / p| of the partial fraction, a conjugate pair
#: counted together) is below this fraction of the total are not called dominant.
WEAK_MODE = 0.02


def modal_weights(sys: Any) -> list[tuple[complex, float]]:
    """(pole, weight) per mode of a stable SISO system, one entry per conjugate pair (Im p >= 0).

    The weight |r / p| (r the residue of G(s) = sum r / (s - p) + D) is the
    mode's amplitude in the unit-step response, summed over a conjugate pair;
    the poles come from the eigen-decomposition of the state-space A.
    """
    import control

    ss = sys if isinstance(sys, control.StateSpace) else control.tf2ss(sys)
    A, B, C = (np.asarray(M, dtype=float) for M in (ss.A, ss.B, ss.C))
    lam, V = np.linalg.eig(A)
    res = (C @ V).ravel() * np.linalg.solve(V, B.astype(complex)).ravel()
    weight = np.abs(res / lam)
    out: list[tuple[complex, float]] = []
    used = np.zeros(lam.size, dtype=bool)
    for i in np.argsort(-lam.imag):  # upper half first, then pair each with its conjugate
        if used[i]:
            continue
        used[i] = True
        w = float(weight[i])
        if abs(lam[i].imag) > 1e-12 * abs(lam[i]):
            j = [k for k in range(lam.size) if not used[k]]
            if j:
                k = min(j, key=lambda k: abs(lam[k] - np.conj(lam[i])))
                used[k] = True
                w += float(weight[k])
        p = complex(lam[i].real, abs(lam[i].imag))
        out.append((p, w))
    return out


def _dominant_modes(sys: Any) -> tuple[list[complex], list[tuple[complex, float]]]:
    """Poles of the modes that carry at least WEAK_MODE of the step response (slowest first),
    and the (pole, share) of the weak ones left out."""
    modes = [(p, w) for p, w in modal_weights(sys) if p.real < 0]
    total = sum(w for _, w in modes) or 1.0
    strong = sorted((p for p, w in modes if w >= WEAK_MODE * total), key=lambda p: -p.real)
    weak = [(p, w / total) for p, w in modes if w < WEAK_MODE * total]
    return strong, weak


def _describe_mode(p: complex, t_unit: str = "", digits: int = 3) -> str:
    """A real pole as its time constant, a complex pair as its natural frequency and damping."""
    if p.imag == 0:
        return f"tau {-1.0 / p.real:.{digits}g} {t_unit}".rstrip()
    wn = abs(p)
    return f"complex pair wn {wn:.{digits}g} rad/{t_unit or 'time'}, zeta {-p.real / wn:.{max(2, digits - 1)}g}"


def _second_order_step(t: np.ndarray, k: float, wn: float, zeta: float) -> np.ndarray:
    """Step response of k / (s^2 / wn^2 + 2 zeta s / wn + 1), t >= 0, for any zeta > 0: with a = zeta wn and
    q = wn sqrt(|zeta^2 - 1|), k (1 - e^(-a t) (C(t) + a S(t))) where C, S = cos, sin(q t) / q
    (under-damped) or cosh, sinh(q t) / q (over-damped), written so that neither overflows and the
    critically damped limit (S -> t) is continuous."""
    a = zeta * wn
    q2 = wn * wn * (zeta * zeta - 1.0)
    q = math.sqrt(abs(q2))
    decay = np.exp(-a * t)
    if q2 < 0:
        c, sn = decay * np.cos(q * t), decay * np.sin(q * t) / q
    elif q * float(np.max(t, initial=0.0)) < 1e-6:
        c, sn = decay, decay * t
    else:  # e^(-a t) cosh(q t) = (e^((q - a) t) + e^(-(q + a) t)) / 2, likewise sinh
        up, down = np.exp((q - a) * t), np.exp(-(q + a) * t)
        c, sn = 0.5 * (up + down), 0.5 * (up - down) / q
    return k * (1.0 - c - a * sn)


def second_order_fit(model: "KernelModel") -> tuple[float, float, float, float]:
    """Least-squares K / (s^2 / wn^2 + 2 zeta s / wn + 1) to the estimated unit-step response on
    [0, T] (T = record length after the input starts), from several dampings (0.2 to 3) so that
    both a resonance and two real poles are found; returns (K, wn, zeta, FIT %), the FIT (eq. 27)
    of the fitted step response to the estimate's. zeta >= 1: two real poles; a very large zeta
    is a first-order response (the fast pole collapses)."""
    from scipy.optimize import least_squares

    span, dt = _span_and_spacing(model)
    tg = np.linspace(0.0, span, 800)
    s = np.asarray(model.step_response(tg), dtype=float)
    k0 = float(s[-1]) if s[-1] != 0 else float(model.dc_gain)
    target = 0.632 * k0  # the 63 % rise time sets the starting natural frequency
    idx = np.flatnonzero(np.abs(s) >= abs(target))
    t63 = max(float(tg[idx[0]]) if idx.size else span, dt)

    def resid(x: np.ndarray) -> np.ndarray:
        return _second_order_step(tg, x[0], math.exp(x[1]), math.exp(x[2])) - s

    lo = [-np.inf, math.log(1e-2 / span), math.log(1e-3)]
    hi = [np.inf, math.log(1e2 / dt), math.log(1e3)]
    best = None
    for zeta0 in (0.2, 0.6, 1.25, 3.0):
        # t63 ~ (1 + 1.4 zeta) / wn over these dampings: the start lands near the rise
        x0 = np.clip([k0, math.log((1.0 + 1.4 * zeta0) / t63), math.log(zeta0)], np.add(lo, 1e-6), np.subtract(hi, 1e-6))
        sol = least_squares(resid, x0, bounds=(lo, hi), x_scale="jac")
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None
    k, wn, zeta = float(best.x[0]), math.exp(best.x[1]), math.exp(best.x[2])
    return k, wn, zeta, fit_from_residual(best.fun, s)


def _second_order_poles(wn: float, zeta: float) -> tuple[complex, ...]:
    """The poles of 1 / (s^2 / wn^2 + 2 zeta s / wn + 1), slowest first; one per complex pair."""
    if zeta < 1.0:
        return (complex(-zeta * wn, wn * math.sqrt(1.0 - zeta * zeta)),)
    r = wn * math.sqrt(zeta * zeta - 1.0)
    return (complex(-zeta * wn + r), complex(-zeta * wn - r))


def pole_time_constants(check: RationalCheck, time_unit: str = "s") -> TimeConstants | None:
    """The reduced model's dominant poles (time constants of the real ones), slowest first, or
    None when the reduced model is missing or not within :data:`ACCURATE_HINF` of eq. 19.

    Dominant: the modes that carry at least :data:`WEAK_MODE` of the unit-step
    response (:func:`modal_weights`); a lightly damped pair almost cancelled by
    zeros is left out however slow its envelope, and listed in ``note``."""
    if not check.accurate:
        return None
    strong, weak = _dominant_modes(check.reduced)
    note = (f"{check.reduced_order}-state {check.reduced_method or 'balanced reduction'}, relative H-inf error "
            f"{format_percent(check.reduced_error)} vs eq. 19")
    if check.reduced_fit is not None:
        note += f", FIT {check.reduced_fit:.1f} % on the whole record"
    if weak:
        note += "; weak modes left out (share of the step response): " + ", ".join(
            f"{_describe_mode(p, time_unit)} ({100 * w:.2g} %)" for p, w in weak
        )
    return TimeConstants(
        values=tuple(-1.0 / p.real for p in strong[:4] if p.imag == 0),
        source="reduced model poles",
        note=note,
        poles=tuple(strong[:4]),
        record_fit=check.reduced_fit,
    )


def fit_time_constants(model: "KernelModel", why: str = "") -> TimeConstants:
    """The poles of a least-squares second-order fit to the model's estimated step response over
    the record (:func:`second_order_fit`): independent of the rational model, so the same with or
    without it. Real poles give time constants, a complex pair wn and zeta; a real pole faster
    than half the sample spacing is dropped (a first-order fit). Its quality: the FIT to the
    estimated step response (``fit``) and the FIT of the second-order model on the whole record
    (``record_fit``)."""
    import control

    k, wn, zeta, fit = second_order_fit(model)
    _, dt = _span_and_spacing(model)
    poles = _second_order_poles(wn, zeta)
    what = "K/(s^2/wn^2 + 2 zeta s/wn + 1) least-squares fit to the estimated step response"
    if len(poles) == 2 and -1.0 / poles[1].real < 0.5 * dt:  # below the sampling: a first-order fit
        what += f" (a real pole at tau {-1.0 / poles[1].real:.2g} is below the sample spacing: dropped)"
        poles = poles[:1]
    try:
        on_record = record_fit(model, control.tf([k], [1.0 / wn**2, 2.0 * zeta / wn, 1.0]))
    except Exception:  # a guard: the summary must not die with a side figure
        on_record = None
    rec = f", FIT {on_record:.1f} % on the whole record" if on_record is not None else ""
    return TimeConstants(
        values=tuple(-1.0 / p.real for p in poles if p.imag == 0),
        source="second-order fit",
        note=f"{what}, FIT {fit:.1f} % to it{rec}" + (f"; {why}" if why else ""),
        poles=poles,
        fit=fit,
        record_fit=on_record,
    )


def dominant_time_constants(
    model: "KernelModel", check: RationalCheck | None = None, time_unit: str = "s"
) -> TimeConstants:
    """Dominant time constants of the identified system, robustly.

    If the reduced rational model (section 3.5) is within :data:`ACCURATE_HINF`
    (relative H-infinity) of the exact transfer function (eq. 19), the
    dominant poles give them (:func:`pole_time_constants`). Otherwise (or if it
    cannot be built) the poles of an inaccurate rational model would mislead,
    and a second-order fit to the estimated step response gives them
    (:func:`fit_time_constants`); ``source`` and ``note`` say which.
    """
    chk = rational_check(model) if check is None else check
    from_poles = pole_time_constants(chk, time_unit)
    if from_poles is not None:
        return from_poles
    if chk.failure is not None:
        why = f"no rational model ({chk.failure})"
    else:
        why = f"the reduced rational model is off by {format_percent(chk.reduced_error)} (relative H-inf) vs eq. 19, poles not used"
    return fit_time_constants(model, why)


def _num(x: float, digits: int) -> str:
    return f"{x:.{digits}g}"


def _poly(c: Any, var: str, digits: int) -> str:
    c = list(c)
    deg = len(c) - 1
    terms = []
    for k, a in enumerate(c):
        p = deg - k
        if a == 0:
            continue
        mag = abs(a)
        coef = "" if (mag == 1 and p > 0) else _num(mag, digits)
        mono = "" if p == 0 else (var if p == 1 else f"{var}^{p}")
        body = f"{coef} {mono}".strip()
        terms.append(("-" if a < 0 else "+", body))
    if not terms:
        return "0"
    out = ("-" if terms[0][0] == "-" else "") + terms[0][1]
    for sign, body in terms[1:]:
        out += f" {sign} {body}"
    return out


def _factors(roots: np.ndarray, digits: int) -> tuple[list[str], int]:
    """Time-constant factors (T s + 1) and (s^2/wn^2 + 2 zeta s/wn + 1); roots at 0 are counted."""
    out, at_zero = [], 0
    scale = max(1.0, float(np.max(np.abs(roots)))) if roots.size else 1.0
    for r in sorted((r for r in roots if r.imag >= 0), key=lambda r: abs(r)):
        if abs(r) <= 1e-12 * scale:
            at_zero += 1
        elif abs(r.imag) <= 1e-9 * abs(r):
            T = -1.0 / r.real
            out.append(f"({_num(T, digits)} s + 1)" if T > 0 else f"(1 - {_num(-T, digits)} s)")
        else:
            wn = abs(r)
            zeta = -r.real / wn
            sign = "+" if zeta >= 0 else "-"
            out.append(f"(s^2/{_num(wn, digits)}^2 {sign} 2*{_num(abs(zeta), digits)} s/{_num(wn, digits)} + 1)")
    return out, at_zero


def format_transfer_function(tf: Any, digits: int = 4) -> tuple[str, str]:
    """Two one-line renderings of a SISO python-control transfer function:
    ``(num) / (den)`` in powers of s, and the time-constant form
    K (T s + 1).../((T s + 1)...) with K the gain at s = 0 (when finite)."""
    num = np.atleast_1d(np.asarray(tf.num[0][0], dtype=float))
    den = np.atleast_1d(np.asarray(tf.den[0][0], dtype=float))
    nz = np.flatnonzero(num)
    num = num[nz[0]:] if nz.size else np.zeros(1)
    lead = den[np.flatnonzero(den)[0]]
    num, den = num / lead, den[np.flatnonzero(den)[0]:] / lead
    def wrap(c: np.ndarray) -> str:
        body = _poly(c, "s", digits)
        return f"({body})" if np.count_nonzero(c) > 1 else body

    poly = f"{wrap(num)} / {wrap(den)}"
    zr = np.roots(num) if num.size > 1 else np.zeros(0, complex)
    pr = np.roots(den) if den.size > 1 else np.zeros(0, complex)
    zf, z0 = _factors(zr, digits)
    pf, p0 = _factors(pr, digits)
    if num.size == 1 and num[0] == 0:
        return poly, "0"
    # a_n prod(s - z) / prod(s - p) = K s^(z0 - p0) prod(T s + 1) / prod(T s + 1), K = a_n prod(-z) / prod(-p)
    tiny = 1e-12 * max(1.0, float(np.max(np.abs(np.concatenate([zr, pr]))))) if zr.size + pr.size else 0.0
    k = float(num[0]) * np.prod([-z for z in zr if abs(z) > tiny]) / np.prod([-p for p in pr if abs(p) > tiny])
    k = float(np.real(k))
    rel = z0 - p0
    lead_s = "" if rel <= 0 else (" s" if rel == 1 else f" s^{rel}")
    denf = ([] if rel >= 0 else ["s" if rel == -1 else f"s^{-rel}"]) + pf
    text = _num(k, digits) + lead_s + (" " + "".join(zf) if zf else "")
    if denf:
        body = " ".join(denf) if denf[0].startswith("s") and len(denf) > 1 else "".join(denf)
        text += f" / {body}" if len(denf) == 1 else f" / ({body})"
    return poly, text


def states(n: int) -> str:
    """"1 state", "4 states"."""
    return f"{n} state{'' if n == 1 else 's'}"


def format_percent(e: float | None) -> str:
    """A relative error as a percentage with sensible digits ("n/a" for None or a non-finite value)."""
    if e is None or not math.isfinite(e):
        return "n/a"
    pct = 100.0 * e
    return f"{pct:.0f} %" if pct >= 10 else (f"{pct:.2g} %" if pct >= 1e-3 else f"{pct:.1e} %")
