"""Summaries: the typed record of one model's figures, :class:`ModelReport` (``model.report()``), which
``model.summary()`` prints; :func:`miso_summary` (``MisoModel.summary()``); :func:`full_summary`, what
the CLI prints (the summary with the dominant poles and the rational models).

Every number comes from its owner: the FIT from :mod:`ctkrs.metrics` (over the whole
record, MATLAB ``compare``'s convention), the hyperparameters and the search's
per-order results and bound flags from the model, the whiteness test from
:mod:`ctkrs.residuals`, the rational check and the time constants from :mod:`ctkrs.analysis`;
the dead time is measured here (:func:`dead_time`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from ._validate import has_ou
from .diagnostics import outliers_text
from .errors import CtkrsError, InputError
from .metrics import span_and_spacing

if TYPE_CHECKING:
    from .analysis import RationalCheck
    from .miso import MisoModel
    from .model import KernelModel

__all__ = ["ModelReport", "OrderRow", "dead_time", "miso_summary", "full_summary"]


@dataclass(frozen=True)
class OrderRow:
    """One kernel order's search result (a row of ``ModelReport.per_order``)."""

    order: int
    neg_log_likelihood: float | None
    beta: float | None
    r: float | None
    converged: bool
    at_bound: tuple[str, ...]
    chosen: bool
    kernel: str = "ss"
    """"ss" (the stable spline of ``order``) or "dc"."""


@dataclass(frozen=True)
class ModelReport:
    """A model's figures (``model.report()``), exportable with :meth:`to_dict`.

    ``n_samples`` counts the samples after the input starts (the likelihood's), ``n_before`` those
    at or before it (at rest, where the model predicts its baseline; None for a model file written
    before they were kept); the FIT counts both.
    ``fit_percent`` (None when undefined, ``fit_note`` says why) is the FIT over ``fit_scope``
    (the whole identification record, MATLAB ``compare``'s convention, less a Student-t model's
    outliers); ``mse`` the mean squared
    difference between the data and the fitted output over the same samples; ``noise_std`` the
    white-noise std sqrt(tau) and ``output_noise_std`` the std of all the output noise,
    sqrt(tau + tau_ou) with the OU term; ``neg_log_likelihood`` eq. 7 at the optimum; ``per_order``
    the search per kernel order; ``at_bound`` the bound flags of the chosen order; ``dc_gain`` G(0)
    and ``dc_gain_std`` its posterior std (None without bands; ``dc_band_text`` says it for display);
    ``dead_time`` the lag after the input start where the estimated response first leaves its band
    (:func:`dead_time`; None when it never does): +-2 posterior std of the response, or, for a
    model without posterior bands, the constant ``dead_time_band`` = 2 x the output noise std
    (None when the posterior band was used); ``dead_time_noise`` the lag where it leaves the constant
    band ``noise_band`` = +-2 x the output noise std, where it becomes visible above the noise.
    Both are given because they differ when the estimate's g(0) is significantly nonzero: the
    posterior band is then left at once (TCLab: 0 s, against 5.85 s above the noise)."""

    order: int
    n_samples: int
    n_before: int | None
    kernel: str
    ratio: float
    method: str
    lam: float
    beta: float
    tau: float
    noise: str
    tau_ou: float
    ell: float
    nu: float
    outliers: tuple[float, ...]
    fit_percent: float | None
    fit_scope: str
    fit_note: str
    mse: float
    noise_std: float
    output_noise_std: float
    neg_log_likelihood: float
    per_order: tuple[OrderRow, ...]
    at_bound: Mapping[str, bool]
    converged: bool
    dc_gain: float
    dc_gain_std: float | None
    dc_band_text: str
    dead_time: float | None
    dead_time_band: float | None
    dead_time_noise: float | None
    noise_band: float
    whiteness: str
    notes: tuple[str, ...]
    initial_state: str = ""
    """The estimated initial state in words ("" for a record taken to start at rest)."""

    def to_dict(self) -> dict[str, Any]:
        """A JSON-safe dict (non-finite numbers as None)."""

        def safe(x: Any) -> Any:
            if isinstance(x, float):
                return x if math.isfinite(x) else None
            if isinstance(x, dict):
                return {k: safe(val) for k, val in x.items()}
            if isinstance(x, (list, tuple)):
                return [safe(val) for val in x]
            return x

        d = asdict(self)
        d["at_bound"] = dict(self.at_bound)
        return safe(d)

    def text(self, time_unit: str = "s") -> str:
        """The human-readable summary (``model.summary()``); ``time_unit`` labels the times (default
        "s", what :class:`ctkrs.Record` and the CLI assume)."""
        unit = f" {time_unit}" if time_unit else ""
        fit = f"{self.fit_percent:.2f} %" if self.fit_percent is not None else f"n/a ({self.fit_note})"
        rate = f" 1/{time_unit}" if time_unit else ""
        lines = [
            f"KernelModel: {self._kernel_text()} ({self.method} path), {self._samples_text()}",
            f"  lam = {self.lam:.6g}, beta = {self.beta:.6g}{rate}, tau = {self.tau:.6g} (white noise std {self.noise_std:.4g})",
            *([f"  coloured (OU) noise: std {math.sqrt(self.tau_ou):.4g}, correlation time ell = {self.ell:.4g}{unit}"]
              if has_ou(self.noise) else []),
            *([f"  Student-t white noise: nu = {self.nu:.3g}; {outliers_text(self.outliers, unit)}"]
              if self.nu else []),
            *([f"  initial state: {self.initial_state}"] if self.initial_state else []),
            f"  -log marginal likelihood (eq. 7) = {self.neg_log_likelihood:.6g}",
            f"  FIT {self.fit_scope} = {fit}, MSE {self.mse:.4g}; DC gain = {self.dc_gain:.6g}{self.dc_band_text}",
            f"  dead time: {self._dead_time_text(unit)}",
        ]
        if len(self.per_order) > 1:
            rows = "; ".join(
                f"{'DC' if r.kernel == 'dc' else f'q = {r.order}'}{' (chosen)' if r.chosen else ''}: "
                + (f"{r.neg_log_likelihood:.6g}" if r.neg_log_likelihood is not None else "n/a")
                + (f", on bound {', '.join(r.at_bound)}" if r.at_bound else "")
                + ("" if r.converged else ", not converged")
                for r in self.per_order
            )
            lines.append(f"  -log marginal likelihood per order: {rows}")
        lines.append(f"  residuals ({self.noise} noise model): {self.whiteness}")
        lines += [f"  WARNING: {note}" for note in self.notes]
        return "\n".join(lines)


    def _kernel_text(self) -> str:
        if self.kernel == "dc":
            return f"DC kernel, gamma / beta = {self.ratio:.4g}"
        return f"stable-spline order q = {self.order}"

    def _samples_text(self) -> str:
        after = f"{self.n_samples} sample{'' if self.n_samples == 1 else 's'} after the input starts"
        if self.n_before is None:
            return f"{after} (this older model file did not keep those before it)"
        if self.n_before == 0:
            return f"{after}, none before it"
        return f"{after} and {self.n_before} at or before it (at rest, used for the baseline and counted in the FIT)"

    def _dead_time_text(self, unit: str) -> str:
        """When the estimated response first leaves its bands, in one sentence."""
        def at(x: float | None, does: str, never: str) -> str:
            return f"{does} {x:.4g}{unit} after the input starts" if x is not None else f"{never} over the whole record"

        noise = f"the noise (+-{self.noise_band:.3g}, twice the output noise std)"
        rises = at(self.dead_time_noise if self.dead_time_band is None else self.dead_time,
                   f"rises above {noise}", f"stays within {noise}")
        if self.dead_time_band is not None:  # no posterior band: the noise band is the only one
            return f"the estimated response {rises}"
        left = at(self.dead_time, "leaves its +-2 posterior std band", "stays within its +-2 posterior std band")
        return f"the estimated response {left} and {rises}"


def dead_time(model: "KernelModel", band: float | None = None, n: int = 4000) -> float | None:
    """The lag after the input start where the estimated response to the identification input's
    largest change first leaves its band, or None when it never does within the record.

    The response is ``A s(lag)`` for a step of size A (the largest level change of a piecewise-
    constant or sampled input), ``w g(lag)`` for an impulse of area w, with s and g the estimated
    unit step and impulse responses, on ``n`` even lags over the record span after the input
    start. ``band`` None: +-2 posterior std of that response at each lag (``step_response(std=True)``:
    where the response is significantly nonzero); a number: that constant band. The
    crossing is interpolated linearly between the two lags around it."""
    from .inputs import Impulse

    span, _ = span_and_spacing(model.t, [float(model.input.start)])
    lags = np.linspace(0.0, span, int(n))
    u = model.input
    impulse = isinstance(u, Impulse)
    amp = abs(u.area) if isinstance(u, Impulse) else max((abs(d) for _, d in u.steps()), default=0.0)
    response = model.impulse_response if impulse else model.step_response
    if band is None:
        mean, sd = response(lags, std=True)
        r, b = np.abs(amp * mean), 2.0 * amp * np.asarray(sd)
    else:
        r, b = np.abs(amp * response(lags)), np.full(lags.size, float(band))
    excess = r - b
    out = np.flatnonzero(excess > 0)
    if out.size == 0:
        return None
    k = int(out[0])
    if k == 0:
        return 0.0
    lo, hi = excess[k - 1], excess[k]
    return float(lags[k - 1] + (0.0 - lo) / (hi - lo) * (lags[k] - lags[k - 1]))


def model_report(model: "KernelModel") -> ModelReport:
    """The :class:`ModelReport` of ``model`` (``model.report()``)."""
    from .diagnostics import bound_hits, search_notes

    try:
        fit: float | None = model.fit_percent
        note = ""
    except InputError as e:
        fit, note = None, str(e)
    resid = model.y - (model.fitted - model.baseline)
    resid = resid[~model._outlier_mask]  # over the samples the FIT counts: without the outliers
    pre = np.zeros(0) if model.y_pre is None else model.y_pre
    mse = float(np.mean(np.concatenate([pre, resid]) ** 2))
    out_std = math.sqrt(model.noise_variance)
    try:
        dc_std: float | None = model.dc_gain_std
    except CtkrsError:  # the band's reason is in dc_band_text
        dc_std = None
    rows = tuple(
        OrderRow(
            order=int(o["order"]),
            neg_log_likelihood=o.get("neg_log_likelihood"),
            beta=o.get("beta"),
            r=o.get("r"),
            converged=bool(o.get("converged", True)),
            at_bound=tuple(bound_hits(o.get("at_bound", {}))),
            chosen=int(o["order"]) == model.order and o.get("kernel", "ss") == model.kernel,
            kernel=str(o.get("kernel", "ss")),
        )
        for o in model.per_order
    )
    return ModelReport(
        order=model.order, n_samples=model.n_samples, n_before=None if model.y_pre is None else int(model.y_pre.size),
        kernel=model.kernel, ratio=model.ratio,
        method=model.method, lam=model.lam, beta=model.beta,
        tau=model.tau, noise=model.noise, tau_ou=model.tau_ou, ell=model.ell,
        nu=model.nu, outliers=tuple(float(x) for x in model.outliers),
        fit_percent=fit, fit_scope=model.fit_scope, fit_note=note, mse=mse, noise_std=math.sqrt(model.tau),
        output_noise_std=out_std, neg_log_likelihood=model.neg_log_likelihood, per_order=rows,
        at_bound=dict(model.at_bound), converged=model.converged, dc_gain=model.dc_gain, dc_gain_std=dc_std,
        dc_band_text=model._dc_band_text(),
        dead_time=dead_time(model), dead_time_band=None,
        dead_time_noise=dead_time(model, 2.0 * out_std), noise_band=2.0 * out_std,
        whiteness=model.residuals().whiteness.describe(), notes=tuple(search_notes(model.at_bound, model.converged)),
        initial_state=_initial_state_text(model),
    )


def _initial_state_text(model: "KernelModel") -> str:
    """The estimated free response in a line: where it starts, how large it is, how fast it decays."""
    free = model.initial_response
    if free is None:
        return ""
    return (f"not at rest: a free response estimated from t = {free.input.time:.6g} (0 there, settling at "
            f"{free.dc_gain:.4g}; range {np.ptp(model._free_response):.4g} over the record; beta_0 = {free.beta:.4g}; model.initial_response)")


def miso_summary(model: "MisoModel") -> str:
    """The several-input model's summary (``MisoModel.summary()``; never raises): the shared order and
    noise, the FIT, each channel's hyperparameters and DC gain, the whiteness test, the search's notes."""
    from .diagnostics import search_notes

    try:
        fit = f"{model.fit_percent:.2f} %"
    except InputError as e:
        fit = f"n/a ({e})"
    lines = [
        f"MisoModel: {model.n_inputs} inputs, stable-spline order q = {model.order}, {model.n_samples} samples (grid path)",
        f"  tau = {model.tau:.6g} (noise std {math.sqrt(model.tau):.4g}), -log marginal likelihood (eq. 7) = "
        f"{model.neg_log_likelihood:.6g}",
        *([f"  coloured noise (OU): tau_ou = {model.tau_ou:.6g} (std {math.sqrt(model.tau_ou):.4g}), "
           f"correlation time ell = {model.ell:.6g}"] if has_ou(model.noise) else []),
        f"  FIT on the record = {fit}",
    ]
    for i, (m, s) in enumerate(zip(model.channels, model.scales)):
        lines.append(
            f"  channel {i}: beta = {m.beta:.6g}, lam = {m.lam:.6g}, relative prior scale {s:.4g}, "
            f"DC gain = {m.dc_gain:.6g}, {m.knots.size - 1} knots"
        )
    lines.append(f"  residuals ({'white + OU' if has_ou(model.noise) else 'white'} noise model): "
                 f"{model.residuals().whiteness.describe()}")
    lines += [f"  WARNING: {note}" for note in search_notes(model.at_bound, model.converged)]
    return "\n".join(lines)


def full_summary(
    model: "KernelModel", title: str | None = None, *, time_unit: str = "s", check: "RationalCheck | None" = None
) -> str:
    """What the CLI prints about a model: :meth:`KernelModel.summary` (q, lambda, beta, tau,
    eq. 7, FIT on the whole record, DC gain); the dominant poles of a second-order fit to the
    estimated step response (:func:`ctkrs.analysis.fit_time_constants`: time constants for
    real poles, natural frequency and damping for a complex pair, with the fit's FIT to the
    step response and on the record), which do not depend on the rational model and so stay
    the same with ``--no-rational``; the reduced model's dominant poles when it is accurate
    (:func:`ctkrs.analysis.pole_time_constants`, with its H-inf error and record FIT); the reduced
    transfer function (balanced reduction, section 3.5) with its accuracy against the exact one
    (eq. 19), or why it was rejected (beyond :data:`ctkrs.analysis.ACCURATE_HINF`: then no G_r is shown); and
    last the rational model it was reduced from, for what it is (the Pade realisation, whose
    states are the approximant's, not the plant's order)."""
    from .analysis import (
        ACCURATE_HINF,
        fit_time_constants,
        format_percent,
        format_transfer_function,
        pole_time_constants,
        rational_check,
        states,
    )

    chk = rational_check(model) if check is None else check
    lines = [title] if title else []
    lines.append(model.report().text(time_unit))  # model.summary() with the time unit
    lines.append(f"  dominant poles: {fit_time_constants(model).describe(time_unit)}")
    from_poles = pole_time_constants(chk, time_unit)
    if from_poles is not None:
        lines.append(f"  reduced model poles: {from_poles.describe(time_unit)}")
    if not chk.requested:
        lines.append("  reduced transfer function: not requested (--no-rational)")
    elif chk.full_response is None or chk.reduced_tf is None:
        lines.append(f"  reduced transfer function: not available ({chk.failure})")
    else:
        how = (f"{states(chk.reduced_order)}, {chk.reduced_method} of the rational model below, section 3.5,"
               f" {chk.reduce_note}; relative H-inf error {format_percent(chk.reduced_error)} vs the exact eq. 19")
        if chk.rejected:
            fit = (f"; its output fits the whole record {chk.reduced_fit:.2f} % (the kernel model {model._fit_text()})"
                   if chk.reduced_fit is not None else "")
            lines.append(f"  reduced transfer function: rejected ({how}, beyond the {100 * ACCURATE_HINF:.0f} % tolerance{fit});"
                         " use the kernel model or the rational model below")
        else:
            lines.append(f"  reduced transfer function ({how}, within the {100 * ACCURATE_HINF:.0f} % tolerance):")
            poly, tc_form = format_transfer_function(chk.reduced_tf)
            lines.append(f"    G_r(s) = {tc_form}")
            lines.append(f"           = {poly}")
    if chk.full_response is not None:
        lines.append(
            f"  rational model before reduction ({chk.full_label}): {states(chk.full_order)},"
            f" relative H-inf error {format_percent(chk.full_error)} vs eq. 19; its states are those of the"
            + (" realisation" if chk.full_method == "fit" else " Pade approximant of the delay sum")
            + ", not the plant's order"
        )
    return "\n".join(lines)
