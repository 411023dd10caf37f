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

__all__ = ["compare", "Comparison"]


@dataclass(frozen=True, eq=False)
class Comparison:
    """Measured and predicted outputs of one record, per model (:func:`compare`).

    ``fit``: the FIT (eq. 27) of each model over every sample of the record, in percent, MATLAB
    ``compare``'s convention (NaN for a model whose output is not finite); ``predictions``: each
    model's output at ``t`` (baseline included); ``names`` label them; ``baselines`` the output
    level each prediction starts from, and ``baseline`` the record's level at rest (the
    ``baseline`` argument), which every model starts from except, with ``baseline="auto"``, a
    KernelModel on its own identification record: that one starts from its identified baseline
    (:attr:`KernelModel.baseline`, the offset estimated with g), so that its FIT is its
    ``fit_percent``."""

    t: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)
    input: Input
    names: tuple[str, ...]
    fit: tuple[float, ...]
    predictions: tuple[np.ndarray, ...] = field(repr=False)
    baseline: float
    baselines: tuple[float, ...] = ()
    title: str = ""
    time_unit: str = "s"
    output_unit: str = ""
    output_name: str = "output"
    models: tuple[Any, ...] = field(default=(), repr=False)
    """The models compared, in order (the bands of :meth:`plot` come from them)."""
    initial_state: Literal["rest", "estimate"] = "rest"
    """"rest": every prediction starts from rest; "estimate": each adds the free response of its own
    dynamics from the initial state that fits this record best (:func:`compare`)."""

    def to_dict(self) -> dict[str, Any]:
        """The FIT per model, JSON-safe ({name: FIT or None})."""
        return {"fit": {n: (f if np.isfinite(f) else None) for n, f in zip(self.names, self.fit)},
                "baseline": self.baseline, "baselines": dict(zip(self.names, self.baselines)),
                "n_samples": int(self.t.size)}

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
            if bands and isinstance(m, KernelModel) and self.initial_state == "rest":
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
                     "record (MATLAB compare)" + ("\ninitial state estimated for each model (free response of its "
                                                  "own dynamics)" if self.initial_state == "estimate" else ""))
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small", markerscale=4)
        return fig


def _name(m: Any, i: int) -> str:
    from .model import KernelModel

    if isinstance(m, KernelModel):
        return f"ctkrs ({m.prior_label})"
    own = getattr(m, "name", None)
    return f"{type(m).__name__} {own}" if own else f"model {i + 1}"


def _identified_on(m: Any, t: np.ndarray, y: np.ndarray, u: Input) -> bool:
    """True when ``m`` was identified on these very samples and input (its samples at rest and after
    the input start, with its baseline added back: equal to rounding)."""
    if m.t_pre is None or m.y_pre is None or m.input != u or m.t_pre.size + m.t.size != t.size:
        return False
    mt = np.concatenate([m.t_pre, m.t])
    my = np.concatenate([m.y_pre, m.y]) + m.baseline
    a, b = np.lexsort((y, t)), np.lexsort((my, mt))  # the same order for both, ties in t included
    scale = float(np.max(np.abs(y)))
    return bool(np.array_equal(t[a], mt[b]) and np.allclose(y[a], my[b], rtol=0.0, atol=1e-12 * scale))


def compare(
    data: Any, *models: Any, baseline: Literal["auto", "rest"] | float | None = "auto", names: Sequence[str] | None = None,
    initial_state: Literal["rest", "estimate"] = "rest",
) -> Comparison:
    """Each model's output on one record and its FIT there, MATLAB ``compare``'s convention.

    ``data``: a :class:`ctkrs.Record` or ``(t, y, input)``. ``models``: :class:`ctkrs.KernelModel`
    and continuous-time SISO python-control systems (``StateSpace``, ``TransferFunction``), each
    simulated with the record's input from rest (:func:`simulate`; a KernelModel by
    :meth:`~ctkrs.KernelModel.predict`). All start from the same output level at rest,
    ``baseline``: ``"auto"`` or ``"rest"`` (the mean output at or before the input start, else the
    output at it: the level at rest that :func:`ctkrs.identify`'s baseline "rest" takes, and its
    "auto" starts from before estimating the offset with the model), a number, or None (0). With
    ``"auto"`` a KernelModel compared on its own identification record (the same samples) starts
    from its identified baseline instead, the one its ``fit_percent`` is measured from: one FIT per
    model and record, whoever prints it (TCLab: 97.53 % from the estimated 23.38 degC; from the
    mean at rest, 23.48 degC, 97.19 %). The FIT is over every sample: 100 (1 - ||y - y_hat|| /
    ||y - mean(y)||).

    ``initial_state``: ``"rest"`` (default) simulates every model from rest; ``"estimate"`` adds, as
    MATLAB's ``compare`` with an estimated initial condition does, the free response
    C exp(A (t - t_0)) x_0 of each model's own state space (a KernelModel's: its
    :meth:`~ctkrs.KernelModel.transfer_function`) from the state x_0 at the first sample that fits
    the record best in least squares; a KernelModel on its own identification record with an
    estimated initial state keeps its own (:attr:`~ctkrs.KernelModel.initial_response`). The
    figure says so, and then shows no bands (the fitted x_0 has none)."""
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
    if initial_state not in ("rest", "estimate"):
        raise InputError(f"initial_state must be 'rest' or 'estimate', got {initial_state!r}")
    base = v.baseline(t, y, u.start, baseline)
    preds, bases = [], []
    for i, m in enumerate(models):
        if isinstance(m, KernelModel):
            own = baseline == "auto" and _identified_on(m, t, y, u)
            bases.append(m.baseline if own else base)
            # on its own record, a model with an estimated initial state predicts with it
            own_free = own and m.initial_response is not None
            pred = m.predict(t, input=None if own_free else u) - m.baseline + bases[-1]
            if initial_state == "estimate" and not own_free:
                pred = pred + free_response(m.transfer_function(), t, y - pred)
            preds.append(pred)
        else:
            bases.append(base)
            try:
                pred = simulate(m, t, u) + base
                preds.append(pred + free_response(m, t, y - pred) if initial_state == "estimate" else pred)
            except InputError as e:
                raise InputError(f"model {i + 1}: {e}") from None
    fits = tuple(fit_index(p, y) if np.all(np.isfinite(p)) else float("nan") for p in preds)
    for p in preds:
        p.setflags(write=False)
    return Comparison(
        t=t, y=y, input=u, names=tuple(names) if names is not None else tuple(_name(m, i) for i, m in enumerate(models)),
        fit=fits, predictions=tuple(preds), baseline=float(base), baselines=tuple(float(b) for b in bases),
        models=tuple(models), initial_state=initial_state, **meta,
    )


def free_response(sys: Any, t: np.ndarray, r: np.ndarray) -> np.ndarray:
    """A constant plus the free response C exp(A (t - t_0)) x_0 of ``sys`` (python-control, SISO) at
    ``t``, from the state x_0 at the first sample t_0, fitted to ``r`` in least squares (MATLAB
    ``compare``'s estimated initial condition). The constant is there because a record that does not
    start at rest has no samples at rest to measure its baseline from: the level the past input left
    is unknown too. Basis column i is the response to an impulse at t_0 through B = e_i, exact at any
    sample times (:func:`simulate`); directions the record does not see (singular values below 1e-10
    of the largest) are left at 0."""
    import control

    from .inputs import Impulse

    ss = control.ss(sys)
    a, c = np.asarray(ss.A, dtype=float), np.asarray(ss.C, dtype=float)
    k = a.shape[0]
    t0 = float(np.min(t))
    basis = np.column_stack([np.ones(t.size)] + [
        simulate(control.ss(a, np.eye(k)[:, [i]], c, np.zeros((1, 1))), t, Impulse(t0, 1.0)) for i in range(k)])
    x0, *_ = np.linalg.lstsq(basis, r, rcond=1e-10)
    return basis @ x0
