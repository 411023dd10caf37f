"""Models side by side on one record: :func:`compare` (MATLAB ``compare``'s FIT) and the exact LTI simulation it uses.

:func:`compare` predicts a record's output with each model, ctkrs
:class:`~ctkrs.KernelModel` or python-control LTI system (a ``tfest``-style parametric
fit), from the record's own input, and measures each with the FIT over every sample
(:func:`ctkrs.metrics.fit_index`, MATLAB ``compare``'s convention); :class:`Comparison`
holds the result and draws it. The LTI systems are simulated by :func:`ctkrs.simulate.simulate`,
exact at any sample times.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Sequence

import numpy as np

from . import _validate as v
from ._optional import require
from .errors import InputError
from .inputs import Input
from .metrics import fit_index
from .simulate import simulate

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["compare", "Comparison", "simulate"]  # simulate: re-exported from ctkrs.simulate


@dataclass(frozen=True, eq=False)
class Comparison:
    """Measured and predicted outputs of one record, per model (:func:`compare`).

    ``fit``: the FIT (eq. 27) of each model over every sample of the record, in percent, MATLAB
    ``compare``'s convention (NaN for a model whose output is not finite); ``predictions``: each
    model's output at ``t`` (baseline included); ``names`` label them; ``baseline`` is the
    output level at rest the predictions start from."""

    t: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)
    input: Input
    names: tuple[str, ...]
    fit: tuple[float, ...]
    predictions: tuple[np.ndarray, ...] = field(repr=False)
    baseline: float
    title: str = ""
    time_unit: str = "s"
    output_unit: str = ""
    output_name: str = "output"
    models: tuple[Any, ...] = field(default=(), repr=False)
    """The models compared, in order (the bands of :meth:`plot` come from them)."""

    def to_dict(self) -> dict[str, Any]:
        """The FIT per model, JSON-safe ({name: FIT or None})."""
        return {"fit": {n: (f if np.isfinite(f) else None) for n, f in zip(self.names, self.fit)},
                "baseline": self.baseline, "n_samples": int(self.t.size)}

    def plot(self, bands: bool = True) -> "Figure":
        """The measured output and each model's prediction over time, FIT per model in the legend
        (a matplotlib Figure, no pyplot state). ``bands``: shade +-2 posterior std of each
        KernelModel's prediction (``predict(std=True)``: the noise-free output given the identified
        hyperparameters), where the model has bands."""
        Figure = require("matplotlib.figure", "a figure").Figure  # the ctkrs[plot] extra

        fig = Figure(figsize=(10, 4.8), layout="constrained")
        ax = fig.add_subplot(1, 1, 1)
        order = np.argsort(self.t, kind="stable")
        t = self.t[order]
        ms = 3.0 if t.size < 300 else (2.0 if t.size < 3000 else 1.0)
        ax.plot(t, self.y[order], ".", ms=ms, color="0.55", label="measured", zorder=2)
        from .model import KernelModel

        for i, (name, f, p) in enumerate(zip(self.names, self.fit, self.predictions)):
            ax.plot(t, p[order], color=f"C{i}", lw=1.5, label=f"{name}: FIT {f:.2f} %", zorder=3)
            m = self.models[i] if i < len(self.models) else None
            if bands and isinstance(m, KernelModel):
                try:
                    _, sd = m.predict(t, input=self.input, std=True)
                except InputError:  # a model without posterior bands (a MISO channel)
                    continue
                ax.fill_between(t, p[order] - 2 * sd, p[order] + 2 * sd, color=f"C{i}", alpha=0.2, lw=0,
                                label=f"{name}: +-2 posterior std", zorder=1)
        # the axis follows the data and the predictions; a wide band may leave it (it is shaded to the edge)
        seen = np.concatenate([self.y, *[p for p in self.predictions if np.all(np.isfinite(p))]])
        lo, hi = float(seen.min()), float(seen.max())
        pad = 0.08 * (hi - lo or 1.0)
        ax.set_ylim(lo - pad, hi + pad)
        unit = f" [{self.output_unit}]" if self.output_unit else ""
        ax.set(xlabel=f"time [{self.time_unit}]", ylabel=f"{self.output_name}{unit}",
               title=f"{self.title + ': ' if self.title else ''}measured and simulated output, FIT over the whole "
                     "record (MATLAB compare)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small", markerscale=4)
        return fig


def _name(m: Any, i: int) -> str:
    from .model import KernelModel

    if isinstance(m, KernelModel):
        return f"ctkrs (q = {m.order})"
    own = getattr(m, "name", None)
    return f"{type(m).__name__} {own}" if own else f"model {i + 1}"


def compare(
    data: Any, *models: Any, baseline: Literal["auto", "rest"] | float | None = "auto", names: Sequence[str] | None = None
) -> Comparison:
    """Each model's output on one record and its FIT there, MATLAB ``compare``'s convention.

    ``data``: a :class:`ctkrs.Record` or ``(t, y, input)``. ``models``: :class:`ctkrs.KernelModel`
    and continuous-time SISO python-control systems (``StateSpace``, ``TransferFunction``), each
    simulated with the record's input from rest (:func:`simulate`; a KernelModel by
    :meth:`~ctkrs.KernelModel.predict`). All start from the same output level at rest,
    ``baseline``: ``"auto"`` or ``"rest"`` (the mean output at or before the input start, else the
    output at it: the level at rest that :func:`ctkrs.identify`'s baseline "rest" takes, and its
    "auto" starts from before estimating the offset with the model), a number, or None (0). The FIT
    is over every sample: 100 (1 - ||y - y_hat|| / ||y - mean(y)||). On the record a KernelModel was
    identified on with baseline "rest", it equals ``model.fit_percent``."""
    from .model import KernelModel
    from .record import Record

    if isinstance(data, Record):
        t, y, u = data.t, data.y, data.input
        meta = dict(title=data.name, time_unit=data.time_unit, output_unit=data.output_unit,
                    output_name=data.output_name)
    else:
        try:
            t, y, u = data
        except (TypeError, ValueError):
            raise InputError("data must be a ctkrs.Record or a tuple (t, y, input)") from None
        meta = {}
    t, y = v.samples(t, y)
    u = v.as_input(u)
    if not models:
        raise InputError("compare needs at least one model")
    if names is not None and len(names) != len(models):
        raise InputError(f"{len(names)} names for {len(models)} models; give one name per model")
    base = v.baseline(t, y, u.start, baseline)
    preds = []
    for i, m in enumerate(models):
        if isinstance(m, KernelModel):
            preds.append(m.predict(t, input=u) - m.baseline + base)
        else:
            try:
                preds.append(simulate(m, t, u) + base)
            except InputError as e:
                raise InputError(f"model {i + 1}: {e}") from None
    fits = tuple(fit_index(p, y) if np.all(np.isfinite(p)) else float("nan") for p in preds)
    for p in preds:
        p.setflags(write=False)
    return Comparison(
        t=t, y=y, input=u, names=tuple(names) if names is not None else tuple(_name(m, i) for i, m in enumerate(models)),
        fit=fits, predictions=tuple(preds), baseline=float(base), models=tuple(models), **meta,
    )
