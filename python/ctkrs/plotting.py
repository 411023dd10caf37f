"""matplotlib figures (imported lazily; Agg-safe, no pyplot state).

:func:`model_figure` is what :meth:`ctkrs.KernelModel.plot` draws: the data with
the fitted output (eq. 4 convolved with the input), the residuals and the
autocorrelation of their innovations (the whiteness test), the estimated step
and impulse responses (eq. 4a) and the Bode diagram of the exact transfer
function (eq. 19, Proposition 3) with the rational model (Pade approximant of
the delay sum, Theorem 2) and its balanced reduction (section 3.5) drawn over
it, so that the accuracy of the rational models can be seen; a reduction
beyond :data:`ACCURATE_HINF` is named in the legend as rejected, not drawn. What the figure
shows is measured in :mod:`ctkrs.analysis` (:func:`~ctkrs.analysis.rational_check`).
:func:`miso_figure` is what :meth:`ctkrs.MisoModel.plot` draws, :func:`residuals_figure` what
the residual analysis' ``plot`` draws.

The figure is a :class:`matplotlib.figure.Figure` created directly (never
through ``pyplot``), so it works under any backend, in threads, and leaves no
global state behind; save it with ``fig.savefig(path)``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

# rational_check through its module: patching ctkrs.analysis.rational_check reaches the figure
from ._validate import has_ou
from . import analysis
from .analysis import (
    ACCURATE_HINF,
    DEFAULT_REDUCE,
    RationalCheck,
    ReducedBy,
    format_percent,
    frequency_grid,
    states,
)
from .metrics import fit_from_residual, span_and_spacing
from ._optional import require

if TYPE_CHECKING:
    from .residuals import Residuals
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .inputs import Input
    from .miso import MisoModel
    from .model import KernelModel

__all__ = ["model_figure", "miso_figure", "residuals_figure"]

# -- the figure ------------------------------------------------------------------------------


def _units(units: Sequence[str]) -> tuple[str, str, str]:
    u = tuple(units)
    if len(u) == 2:
        return str(u[0]), str(u[1]), ""
    if len(u) == 3:
        return str(u[0]), str(u[1]), str(u[2])
    raise ValueError(f"units must be (time, output) or (time, output, input), got {units!r}")


def _br(unit: str) -> str:
    return f" [{unit}]" if unit else ""


def _draw_input(ax: "Axes", u: "Input", t0: float, t1: float, u_unit: str, t_unit: str) -> None:
    from .inputs import PiecewiseConstant

    if not isinstance(u, PiecewiseConstant):
        size = f"step of {u.amplitude:g}{' ' + u_unit if u_unit else ''}" if hasattr(u, "amplitude") else f"impulse of area {u.area:g}"
        ax.axvline(u.start, color="0.3", ls=":", lw=1.0, label=f"input {size} at t = {u.start:g} {t_unit}".rstrip())
        return
    tw = ax.twinx()
    times = np.array([t0, *[x for x in u.times if t0 < x < t1], t1])
    tw.step(times, u(times), where="post", color="C1", lw=1.0, alpha=0.6)
    tw.set_ylabel(f"input{_br(u_unit)}", color="C1")
    tw.tick_params(axis="y", colors="C1")
    lo, hi = float(np.min(u(times))), float(np.max(u(times)))
    pad = 0.1 * (hi - lo or 1.0)
    # keep the input trace in the lower third so that it does not hide the data
    tw.set_ylim(lo - pad, hi + 2.2 * (hi - lo + pad))


def _outlier_mask(model: "KernelModel", t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The samples of (t, y) that are the Student-t model's outliers: at an outlier's time with the
    identification record's value there (so a validation record's samples are never marked)."""
    out = np.zeros(t.size, bool)
    mask = model._outlier_mask
    if not mask.any():
        return out
    own = dict(zip(model.t[mask], model.y[mask] + model.baseline))
    for i, (ti, yi) in enumerate(zip(t, y)):
        if ti in own and abs(yi - own[ti]) <= 1e-9 * max(1.0, abs(yi)):
            out[i] = True
    return out


def model_figure(
    model: "KernelModel",
    t: Any = None,
    y: Any = None,
    *,
    units: Sequence[str] = ("s", ""),
    input: "Input | None" = None,
    split: float | None = None,
    check: RationalCheck | None = None,
    reduce: int | float = DEFAULT_REDUCE,
    title: str | None = None,
    reference: tuple[str, Any] | None = None,
) -> "Figure":
    """The model's figure (a matplotlib Figure, no pyplot state).

    Panels: data with the fitted/predicted output and its FIT (eq. 27);
    residuals with the +-2 noise std band (sqrt(tau), or sqrt(tau + tau_ou) with the OU term) and,
    beside them, the autocorrelation of the innovations with its 99 % band and the Ljung-Box
    verdict; the estimated unit-step and impulse responses (eq. 4a) with their +-2 posterior std
    bands; the Bode diagram, magnitude and phase, of the exact transfer
    function (eq. 19) with the rational model (Theorem 2) and its balanced
    reduction (section 3.5) and their relative H-infinity errors in the legend (a reduction
    beyond :data:`ACCURATE_HINF` is listed as rejected and not drawn).

    t, y: the record to show (default: the identification samples). units:
    (time, output) or (time, output, input) unit names. input: the input
    that produced ``y`` when it differs from the identification input (for
    validation on a longer record). split: samples after this time are
    validation data (shaded; FIT reported separately). check: a
    precomputed :func:`ctkrs.analysis.rational_check`; reduce: the reduction to draw.
    title: prefix of the first panel's title. reference: ``(label, G)`` with G
    a python-control system or a callable omega -> G(j omega), drawn on the
    Bode diagram (e.g. the true system of a simulation).
    """
    Figure = require("matplotlib.figure", "a figure").Figure  # the ctkrs[plot] extra

    t_unit, y_unit, u_unit = _units(units)
    u = model.input if input is None else input
    free = input is None and model.initial_response is not None
    if t is None:  # the whole identification record, as model.fit_percent measures it
        pre_t, pre_y = (np.zeros(0), np.zeros(0)) if model.t_pre is None else (model.t_pre, model.y_pre)
        t_data = np.concatenate([pre_t, model.t]).astype(float)
        y_data = np.concatenate([pre_y, model.y]).astype(float) + model.baseline
    else:
        t_data = np.asarray(t, dtype=float).ravel()
        y_data = np.asarray(y, dtype=float).ravel()
        if t_data.shape != y_data.shape:
            raise ValueError(f"t has {t_data.size} samples but y has {y_data.size}")
    order = np.argsort(t_data, kind="stable")
    t_data, y_data = t_data[order], y_data[order]
    span, _ = span_and_spacing(model.t, [float(model.input.start)])
    chk = analysis.rational_check(model, reduce) if check is None else check

    # left half: the record (fit, residuals and their autocorrelation) and the time responses;
    # right half: the Bode diagram
    fig = Figure(figsize=(16, 11), layout="constrained")
    gs = fig.add_gridspec(6, 4)
    ax_fit = fig.add_subplot(gs[0:2, 0:2])
    ax_res = fig.add_subplot(gs[2:4, 0])
    ax_acf = fig.add_subplot(gs[2:4, 1])
    ax_step = fig.add_subplot(gs[4:6, 0])
    ax_imp = fig.add_subplot(gs[4:6, 1], sharex=ax_step)
    ax_mag = fig.add_subplot(gs[0:3, 2:4])
    ax_ph = fig.add_subplot(gs[3:6, 2:4], sharex=ax_mag)
    yl = _br(y_unit)

    # data and fit ---------------------------------------------------------------------------
    t_lo, t_hi = float(t_data.min()), float(t_data.max())
    grid = np.union1d(np.linspace(t_lo, t_hi, 3000), [x for x in _switches(u) if t_lo <= x <= t_hi])
    # input None: the identification record's, with its estimated free response if it has one
    y_hat_grid = model.predict(grid, input=input)
    y_hat = model.predict(t_data, input=input)
    fit_label = f"ctkrs fit ({model.prior_label}{', with the estimated free response' if free else ''})"
    live = t_data > u.start
    n = t_data.size
    ms = 3.0 if n < 300 else (2.0 if n < 3000 else 1.0)
    ax_fit.plot(t_data, y_data, ".", ms=ms, color="0.55", label="data", zorder=2)
    out = _outlier_mask(model, t_data, y_data)
    if out.any():
        ax_fit.plot(t_data[out], y_data[out], "x", ms=6, color="C3", zorder=4,
                    label=f"outliers (down-weighted): {int(out.sum())}")
    if split is None:
        # as model.fit_percent: without the Student-t model's outliers
        k = int(out.sum())
        less = f" less {k} outlier{'s' if k > 1 else ''}" if k else ""
        keep = ~out
        fit_txt = f"FIT {fit_from_residual(y_hat[keep] - y_data[keep], y_data[keep]):.2f} % (whole record{less})" if n > 1 else ""
        ax_fit.plot(grid, y_hat_grid, "C0", lw=1.5, label=fit_label, zorder=3)
    else:
        ident = t_data <= split
        val = t_data > split
        f_id = fit_from_residual(y_hat[ident] - y_data[ident], y_data[ident]) if ident.sum() > 1 else float("nan")
        f_val = fit_from_residual(y_hat[val] - y_data[val], y_data[val]) if val.sum() > 1 else float("nan")
        fit_txt = f"\nFIT {f_id:.1f} % on identification, {f_val:.1f} % on validation (t > {split:g} {t_unit})"
        g_id = grid <= split
        ax_fit.plot(grid[g_id], y_hat_grid[g_id], "C0", lw=1.5, label=fit_label, zorder=3)
        ax_fit.plot(grid[~g_id], y_hat_grid[~g_id], "C3", lw=1.5, label="ctkrs prediction", zorder=3)
        for a in (ax_fit, ax_res):
            a.axvspan(split, t_hi, color="C3", alpha=0.06, lw=0)
        ax_fit.axvline(split, color="C3", lw=0.8, ls="--")
    tb = np.linspace(t_lo, t_hi, BAND_POINTS)
    mb, sb = model.predict(tb, input=input, std=True)
    ax_fit.fill_between(tb, mb - 2 * sb, mb + 2 * sb, color="C0", alpha=0.25, lw=0, zorder=2.5,
                        label="$\\pm 2\\sigma$ posterior band (noise-free output)")
    _draw_input(ax_fit, u, t_lo, t_hi, u_unit, t_unit)
    ax_fit.set(xlabel=f"time [{t_unit}]", ylabel=f"output{yl}", title=f"{title + ': ' if title else ''}data and fit{', ' + fit_txt if fit_txt else ''}".replace(", \n", "\n"))
    ax_fit.legend(loc="best", fontsize="small", markerscale=4)

    # residuals ------------------------------------------------------------------------------
    res = y_data - y_hat
    # The output noise is white plus, with the OU model, the coloured term: its std is the band.
    sd = math.sqrt(model.noise_variance)
    sym = "\\sqrt{\\tau + \\tau_{ou}}" if has_ou(model.noise) else "\\sqrt{\\tau}"
    ax_res.plot(t_data, res, ".", ms=ms, color="C3" if split is None else "0.35")
    ax_res.axhline(0.0, color="k", lw=0.8)
    ax_res.axhspan(-2 * sd, 2 * sd, color="C0", alpha=0.12, lw=0, label=f"$\\pm 2{sym}$ = $\\pm${2 * sd:.3g}")
    r_live = res[live] if live.any() else res
    lim = max(4.0 * sd, float(np.percentile(np.abs(r_live), 99.5)) * 1.2)
    ax_res.set_ylim(-lim, lim)
    n_out = int(np.sum(np.abs(res) > lim))
    ax_res.set(xlabel=f"time [{t_unit}]", ylabel=f"residual{yl}",
               title=f"residuals (noise std {sd:.3g}{' ' + y_unit if y_unit else ''})"
               + (f"\n{n_out} outside the axis" if n_out else ""))
    ax_res.legend(loc="upper right", fontsize="small")

    # whiteness of the residuals: the test behind the NoiseWarning ---------------------------
    w = model.residuals().whiteness
    _draw_acf(ax_acf, w, t_unit)
    ax_acf.set_title(f"residual autocorrelation: {'white' if w.white else 'NOT white'}, p = {w.p_value:.3g}\n"
                     f"(Ljung-Box on {w.dof} lags of the innovations, 1 % level)")

    # step and impulse responses ---------------------------------------------------------------
    tg = np.linspace(0.0, span, 1500)
    g = model.impulse_response(tg)
    big = np.flatnonzero(np.abs(g) > 1e-3 * float(np.max(np.abs(g)))) if np.any(g) else np.array([tg.size - 1])
    t_end = min(span, max(1.3 * float(tg[big[-1]]), 20 * float(tg[1])))
    keep = tg <= t_end
    tb = np.linspace(0.0, t_end, BAND_POINTS)
    per = f"{y_unit or 'output'}/{u_unit or 'input'}"
    dc = model.dc_gain
    _response_panel(ax_step, tg[keep], model.step_response(tg[keep]), *model.step_response(tb, std=True), tb, "C4")
    ax_step.axhline(dc, color="0.5", lw=0.8, ls="-.", label=f"DC gain {dc:.4g}")
    ax_step.legend(loc="lower right", fontsize="small")
    ax_step.set(xlabel=f"time since the input starts [{t_unit}]", ylabel=f"s(t) [{per}]",
                title="estimated unit-step response s(t)")
    _response_panel(ax_imp, tg[keep], g[keep], *model.impulse_response(tb, std=True), tb, "C2")
    ax_imp.legend(loc="upper right", fontsize="small")
    ax_imp.set_xlim(-0.01 * t_end, t_end)
    ax_imp.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4))
    ax_imp.set(xlabel=f"time since the input starts [{t_unit}]", ylabel=f"g(t) [{y_unit or 'output'}/({u_unit or 'input'} {t_unit})]",
               title="estimated impulse response g(t)")

    # Bode -----------------------------------------------------------------------------------
    _bode(ax_mag, ax_ph, model, chk, t_unit, reference, gain_unit=f"{y_unit}/{u_unit}" if y_unit and u_unit else "")
    for a in (ax_fit, ax_res, ax_acf, ax_step, ax_imp):
        a.grid(True, alpha=0.3)
    for a in (ax_mag, ax_ph):
        a.grid(True, which="major", alpha=0.35)
        a.grid(True, which="minor", alpha=0.12)
    return fig


def residuals_figure(res: "Residuals") -> "Figure":
    """The residual analysis (:meth:`ctkrs.KernelModel.residuals`): the leave-one-out residuals
    over time, their autocorrelation against the lag with the 99 % band of white noise and the
    Ljung-Box test in the title, and, for a piecewise-constant or sampled input, the
    cross-correlation with the input (99 % band)."""
    Figure = require("matplotlib.figure", "a figure").Figure  # the ctkrs[plot] extra

    rows = 3 if res.xcorr is not None else 2
    fig = Figure(figsize=(8, 2.6 * rows), layout="constrained")
    axes = fig.subplots(rows, 1)
    ax = axes[0]
    ax.plot(res.t, res.e, ".", ms=2, color="C0", label="leave-one-out residual")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("t")
    ax.set_title(f"Residuals ({res.noise} noise model)")
    ax.legend(loc="upper right", fontsize=8)
    w = res.whiteness
    ax = axes[1]
    _draw_acf(ax, w)
    ax.set_title(w.describe(), fontsize=9)
    if res.xcorr is not None and res.xcorr_lags is not None and res.xcorr_bound is not None:
        ax = axes[2]
        ax.vlines(res.xcorr_lags, 0.0, res.xcorr, color="C1", lw=1.5, label="cross-correlation with the input")
        ax.fill_between(res.xcorr_lags, -res.xcorr_bound, res.xcorr_bound, color="0.85", step="mid",
                        label="99 % band (independent)")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel("lag (input leads for lag > 0)")
        ax.legend(loc="upper right", fontsize=8)
    return fig


def miso_figure(model: "MisoModel", units: Sequence[str] = ("s", "")) -> "Figure":
    """What :meth:`ctkrs.MisoModel.plot` draws: the data and the fit, the residuals, each channel's
    step response and its exact Bode magnitude (eq. 19). ``units``: (time, output) unit names."""
    Figure = require("matplotlib.figure", "a figure").Figure  # the ctkrs[plot] extra

    t_unit, y_unit = units
    fig = Figure(figsize=(12, 8), layout="constrained")
    ax = fig.subplots(2, 2)
    fitted = model.fitted
    y_data = model.y + model.baseline
    ax[0, 0].plot(model.t, y_data, ".", ms=1.5, color="0.55", label="data")
    ax[0, 0].plot(model.t, fitted, "C0", lw=1.2, label=f"ctkrs fit (q = {model.order}), FIT {model.fit_percent:.2f} %")
    ax[0, 0].set(xlabel=f"time [{t_unit}]", ylabel=f"output {y_unit}".strip(), title="data and model output")
    ax[0, 0].legend(fontsize="small", markerscale=4)
    ax[0, 1].plot(model.t, y_data - fitted, ".", ms=1.5, color="C3")
    ax[0, 1].axhline(0.0, color="k", lw=0.8)
    ax[0, 1].set(xlabel=f"time [{t_unit}]", title=f"residuals (noise std {math.sqrt(model.noise_variance):.3g})")
    span = float(model.t.max() - min(u.start for u in model.inputs))
    tg = np.linspace(0.0, span, 1000)
    w = frequency_grid(model.channels[0])
    for i, m in enumerate(model.channels):
        ax[1, 0].plot(tg, m.step_response(tg), f"C{i}", label=f"channel {i}: DC gain {m.dc_gain:.4g}")
        ax[1, 1].semilogx(w, 20 * np.log10(np.maximum(np.abs(m.frequency_response(w)), 1e-300)), f"C{i}", label=f"channel {i}")
    ax[1, 0].set(xlabel=f"time [{t_unit}]", title="step response of each channel")
    ax[1, 1].set(xlabel=f"frequency [rad/{t_unit}]", ylabel="|G| [dB]", title="exact frequency response (eq. 19)")
    for a in ax.flat:
        a.grid(True, alpha=0.3)
    ax[1, 0].legend(fontsize="small")
    ax[1, 1].legend(fontsize="small")
    return fig


def _draw_acf(ax: "Axes", w: Any, t_unit: str = "") -> None:
    """The innovations' autocorrelation against the lag with the 99 % band of white noise."""
    ax.vlines(w.lags, 0.0, w.acf, color="C0", lw=1.5, label="autocorrelation")
    ax.fill_between(w.lags, -w.bound, w.bound, color="0.9", step="mid", label="99 % band (white)")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel(f"lag{_br(t_unit)}")
    ax.legend(loc="upper right", fontsize="small")


def _response_panel(ax: "Axes", t: np.ndarray, r: np.ndarray, rb: np.ndarray, sb: np.ndarray, tb: np.ndarray,
                    color: str) -> None:
    """An estimated response and its +-2 posterior std band (on the coarser ``tb``)."""
    ax.plot(t, r, color, lw=1.5, label="estimate")
    ax.fill_between(tb, rb - 2 * sb, rb + 2 * sb, color=color, alpha=0.25, lw=0, label="$\\pm 2\\sigma$ posterior band")
    ax.axhline(0.0, color="k", lw=0.8)


def _switches(u: "Input") -> list[float]:
    steps = getattr(u, "steps", None)
    return [float(s[0]) for s in steps()] if callable(steps) else [float(u.start)]


def _db(g: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 20.0 * np.log10(np.abs(g))


def _phase(g: np.ndarray) -> np.ndarray:
    ph = np.degrees(np.unwrap(np.angle(g)))
    # the first (lowest) frequency is near DC: put its phase in (-180, 180]
    shift = 360.0 * np.round(ph[0] / 360.0)
    return ph - shift


def _reference_response(g: Any, w: np.ndarray) -> np.ndarray:
    if callable(g) and not hasattr(g, "nstates") and not hasattr(g, "num"):
        return np.asarray(g(w), dtype=complex)
    from .frequency import frequency_response

    return frequency_response(g, w)


def _bode(
    ax_mag: "Axes", ax_ph: "Axes", model: "KernelModel", chk: RationalCheck, t_unit: str,
    reference: tuple[str, Any] | None = None,
    gain_unit: str = "",
) -> None:
    w = chk.omega
    exact_db = _db(chk.exact)
    top = float(np.nanmax(exact_db[np.isfinite(exact_db)])) if np.isfinite(exact_db).any() else 0.0
    bottom = max(float(np.nanmin(exact_db[np.isfinite(exact_db)])), top - 100.0)
    curves: list[tuple[str, np.ndarray | None, dict[str, Any]]] = [
        ("exact G(j$\\omega$) of the estimate", chk.exact, dict(color="C0", lw=2.2))
    ]
    if chk.full_response is None:
        why = "not available" if chk.requested else "not requested"
        curves[0] = (f"exact G(j$\\omega$) of the estimate; rational model {why}", chk.exact, dict(color="C0", lw=2.2))
    else:
        how = "Hankel realisation" if chk.full_method == "fit" else "Pade realisation, Th. 2"
        curves.append((f"rational before reduction, {states(chk.full_order)} ({how}): "
                       f"H$_\\infty$ err {format_percent(chk.full_error)}", chk.full_response, dict(color="C1", lw=1.4, ls="--")))
        if chk.reduced_response is None:
            curves[1] = (curves[1][0] + "; reduction failed", curves[1][1], curves[1][2])
        else:
            short = ("capped" if chk.reduced_by is ReducedBy.CAPPED
                     else f"threshold {chk.reduce:g}" if chk.reduced_by is ReducedBy.THRESHOLD else "requested")
            label = (f"reduced, {states(chk.reduced_order)} ({short}, sec. 3.5): H$_\\infty$ err "
                     f"{format_percent(chk.reduced_error)}")
            # a reduction beyond the tolerance is not the model: named in the legend, not drawn
            curves.append((f"{label} > {100 * ACCURATE_HINF:.0f} %: rejected, not drawn", None, {})
                          if chk.rejected else (label, chk.reduced_response, dict(color="C3", lw=1.4, ls=":")))
    if reference is not None:
        curves.append((str(reference[0]), _reference_response(reference[1], w), dict(color="k", lw=1.0, ls="-", alpha=0.7)))
    phases = []
    for label, g, style in curves:
        if g is None:
            ax_mag.plot([], [], " ", label=label)  # a legend line without a curve
            continue
        ph = _phase(g)
        phases.append(ph)
        ax_mag.semilogx(w, _db(g), label=label, **style)
        ax_ph.semilogx(w, ph, **style)
    band = _bode_band(model, w)
    if band is not None:
        wb, gb, sb = band
        mag = np.abs(gb)
        ax_mag.fill_between(wb, _db(np.maximum(mag - 2 * sb[:, 0], mag * 1e-3)), _db(mag + 2 * sb[:, 0]),
                            color="C0", alpha=0.2, lw=0, label="$\\pm 2\\sigma$ posterior band of |G|")
        ph = np.interp(np.log(wb), np.log(w), _phase(chk.exact))
        ax_ph.fill_between(wb, ph - 2 * np.degrees(sb[:, 1]), ph + 2 * np.degrees(sb[:, 1]), color="C0", alpha=0.2, lw=0)
    else:
        ax_mag.text(0.98, 0.98, f"no band: {model.n_samples} samples x {BODE_BAND_POINTS} frequencies is beyond the\n"
                    "plot's budget; model.frequency_response(omega, std=True) computes it",
                    transform=ax_mag.transAxes, fontsize="small", ha="right", va="top")
    ax_mag.set_ylim(bottom - 0.25 * (top - bottom) - 5.0, top + 10.0)  # room for the legend below the curves
    # Phase axis: everything, unless the exact phase runs away (a rough kernel estimate at
    # frequencies where |G| is down at the noise level unwraps into thousands of degrees);
    # then the band where |G| is within 20 dB of its peak, and say so.
    allph = np.concatenate(phases)
    lo_ph, hi_ph = float(np.min(allph)), float(np.max(allph))
    if hi_ph - lo_ph > 540.0:
        below = np.flatnonzero(exact_db < top - 20.0)
        band = np.arange(w.size) if below.size == 0 else np.arange(max(int(below[0]), 2))
        lo_ph = float(min(np.min(p[band]) for p in phases))
        hi_ph = float(max(np.max(p[band]) for p in phases))
        lo_ph, hi_ph = min(lo_ph, -180.0), max(hi_ph, 0.0)
        if below.size:
            ax_ph.text(0.02, 0.04, f"phase axis limited to the band |G| > peak - 20 dB (up to {w[band[-1]]:.3g} rad/{t_unit});\n"
                       "beyond it the exact (kernel) phase is dominated by noise and leaves the axis",
                       transform=ax_ph.transAxes, fontsize="small", va="bottom",
                       bbox=dict(boxstyle="round", fc="white", ec="0.7", alpha=0.9))
    pad = max(20.0, 0.08 * (hi_ph - lo_ph))
    ax_ph.set_ylim(lo_ph - pad, hi_ph + pad)
    ax_ph.yaxis.set_major_locator(_phase_locator(hi_ph - lo_ph + 2 * pad))
    dc = model.dc_gain
    pm = "" if band is None else f" $\\pm$ {2 * model.dc_gain_std:.2g}"
    ax_mag.axhline(_db(np.array([dc]))[0], color="0.5", lw=0.8, ls="-.", label=f"DC gain {dc:.4g}{pm} ({_db(np.array([dc]))[0]:.1f} dB)")
    ax_mag.set(ylabel=f"magnitude [dB{' re 1 ' + gain_unit if gain_unit else ''}]",
               title="Bode magnitude: exact transfer function (eq. 19) and rational models")
    ax_ph.set(xlabel=f"frequency [rad/{t_unit}]", ylabel="phase [deg]", title="Bode phase (same curves)")
    ax_mag.legend(loc="lower left", fontsize="small")
    ax_mag.set_xlim(w[0], w[-1])


#: Points of the time-domain bands (each is one column of the band solve, O(n) per point).
BAND_POINTS = 300
#: Frequencies of the Bode band, and the most (samples x frequencies) it is drawn for: the exact
#: frequency band costs about 1.4 us per pair (docs/method.md section 11).
BODE_BAND_POINTS = 60
BODE_BAND_MAX_WORK = 2e7





def _bode_band(model: "KernelModel", w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(omega, G, std of |G| and arg G) on a subset of ``w``, or None when too costly or unavailable."""
    if model.n_samples * BODE_BAND_POINTS > BODE_BAND_MAX_WORK:
        return None
    wb = np.geomspace(w[0], w[-1], BODE_BAND_POINTS)
    g, sd = model.frequency_response(wb, std=True)
    return wb, g, sd


def _phase_locator(extent: float) -> Any:
    from matplotlib.ticker import MultipleLocator

    for step in (15, 30, 45, 90, 180, 360, 720):
        if extent / step <= 8:
            return MultipleLocator(step)
    return MultipleLocator(1440)
