"""matplotlib figures (imported lazily; Agg-safe, no pyplot state kept)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .model import KernelModel


def model_figure(model: "KernelModel", t: Any = None, y: Any = None, *, units: tuple[str, str] = ("s", "")) -> "Figure":
    """Data and fitted response, residuals, impulse response and the exact Bode magnitude (eq. 19)."""
    from matplotlib.figure import Figure

    t_unit, y_unit = units
    t_data = model.t if t is None else np.asarray(t, dtype=float)
    y_data = model.y + model.baseline if y is None else np.asarray(y, dtype=float)
    span = float(t_data.max() - model.input.start)
    grid = np.linspace(float(t_data.min()), float(t_data.max()), 2000)
    fig = Figure(figsize=(11, 8), layout="constrained")
    ax = fig.subplots(2, 2)
    yl = f" [{y_unit}]" if y_unit else ""
    ax[0, 0].plot(t_data, y_data, ".", ms=2, color="0.5", label="data")
    ax[0, 0].plot(grid, model.predict(grid), "C0", lw=1.5, label=f"ctkrs fit (q = {model.order})")
    ax[0, 0].set(xlabel=f"time [{t_unit}]", ylabel=f"output{yl}", title=f"Fitted response, FIT {model.fit_percent:.2f} %")
    ax[0, 0].legend()
    res = y_data - model.predict(t_data)
    ax[0, 1].plot(t_data, res, ".", ms=2, color="C3")
    ax[0, 1].axhline(0, color="k", lw=0.8)
    ax[0, 1].set(xlabel=f"time [{t_unit}]", ylabel=f"residual{yl}", title=f"Residuals (noise std {np.sqrt(model.tau):.3g})")
    tg = np.linspace(0.0, span, 1000)
    ax[1, 0].plot(tg, model.impulse_response(tg), "C2")
    ax[1, 0].set(xlabel=f"time since input [{t_unit}]", ylabel=f"g(t) [{y_unit or 'output'}/(input {t_unit})]",
                 title="Estimated impulse response")
    w = np.logspace(np.log10(0.05 / span), np.log10(200.0 * model.order / max(span, 1e-300) * 50), 400)
    mag = np.abs(model.frequency_response(w))
    ax[1, 1].loglog(w, mag, "C0", label="exact (eq. 19)")
    ax[1, 1].set(xlabel=f"frequency [rad/{t_unit}]", ylabel="|G(jw)|", title=f"Bode magnitude, DC gain {model.dc_gain:.4g}")
    ax[1, 1].legend()
    for a in ax.flat:
        a.grid(True, which="both", alpha=0.3)
    return fig
