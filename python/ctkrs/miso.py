"""Several inputs at once (MISO, issue 14): ``ctkrs.identify(t, y, [u1, u2, ...])``.

The output is the sum of one channel per input, y = sum_i g_i * u_i + e, each channel the
stable-spline model of its step response on its own lag grid (method "grid",
docs/method.md section 10) with its own (beta_i, prior scale); one kernel order q for all
channels, white noise or white plus the OU term (section 10.4), all by the marginal likelihood
(rust/search/miso.rs). Each channel is a
:class:`~ctkrs.KernelModel` of that input, so every response of one applies to it
(impulse, step and frequency responses, DC gain, the rational model and transfer function).
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Mapping, Sequence

import numpy as np

from . import _core
from . import _validate as v
from .diagnostics import bound_hits, warn_noise, warn_offset_far_from_rest, warn_search
from .errors import InputError, ModelFileError
from .inputs import Impulse, Input, Sampled
from .joint import JointPosterior, from_channels, joined
from .model import KernelModel
from .persist import FORMAT, FORMAT_VERSION, at_bound, corrupted, frozen, order_dict, register, write_json

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .residuals import Residuals

__all__ = ["MisoModel", "identify_miso", "COLLINEAR_ERROR", "COLLINEAR_WARN"]

#: Inputs whose levels at the sample times correlate beyond 1 - COLLINEAR_ERROR are refused:
#: their channels are not separately identifiable.
COLLINEAR_ERROR = 1e-9
#: Beyond this correlation the split between the channels is poorly determined: a warning.
COLLINEAR_WARN = 0.99


@dataclass(frozen=True, eq=False)
class MisoModel:
    """A model of several inputs: ``channels[i]`` is input i's :class:`KernelModel` (its ``y`` the
    output less the other channels' fitted contributions, so its residuals are the model's).

    Attributes: ``order`` (shared q), ``tau`` (white-noise variance), ``noise`` ("white" or "ou",
    with the properties ``tau_ou`` and ``ell`` of the OU term, 0 without), ``neg_log_likelihood``
    (eq. 7 at the optimum), ``baseline``, ``inputs``, ``t``, ``y`` (baseline removed), ``scales``
    (each channel's prior output variance relative to channel 0's), the search diagnostics
    ``converged``, ``at_bound`` (per channel and shared), ``per_order``; ``method`` is "grid"."""

    channels: tuple[KernelModel, ...]
    inputs: tuple[Input, ...]
    order: int
    tau: float
    neg_log_likelihood: float
    baseline: float
    scales: tuple[float, ...]
    converged: bool
    at_bound: Mapping[str, bool]
    per_order: tuple[Mapping[str, Any], ...]
    t: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)
    method: str = "grid"
    noise: str = "white"
    baseline_std: float = 0.0
    """Std of the "auto" baseline's error (0 for a given baseline): it enters every band."""
    _joint: "JointPosterior | None" = field(default=None, repr=False, compare=False)

    @classmethod
    def _from_fit(cls, f: "_core.MisoFit", inputs: Sequence[Input], baseline: float, baseline_std: float = 0.0) -> "MisoModel":
        t, y = frozen(f.t), frozen(f.y)
        chans = f.channels
        noise, tau_ou, ell = str(f.noise), float(f.tau_ou), float(f.ell)
        parts = [ch.model.predict(t, u.components()) for ch, u in zip(chans, inputs)]
        total = np.sum(parts, axis=0)
        models = tuple(
            KernelModel(
                order=int(f.order), lam=float(ch.lam), beta=float(ch.beta), tau=float(f.tau),
                neg_log_likelihood=float(f.neg_log_likelihood), baseline=0.0, input=u, method="grid",
                beta_bounds=tuple(map(float, ch.beta_bounds)),  # type: ignore[arg-type]
                r_bounds=tuple(map(float, f.r_bounds)),  # type: ignore[arg-type]
                converged=bool(ch.best.converged), at_bound=at_bound(ch.best.at_bound, noise),
                noise=noise, tau_ou=tau_ou, ell=ell,
                per_order=tuple(order_dict(o) for o in ch.per_order),
                t=t, y=frozen(y - (total - part)), c=frozen(ch.c), knots=frozen(ch.knots), _core_model=ch.model,
                baseline_std=baseline_std, _baseline_share=0.0,
            )
            for ch, u, part in zip(chans, inputs, parts)
        )
        joint = joined(JointPosterior(f.posterior), models)
        bounds: dict[str, bool] = {}
        for i, (ch, m) in enumerate(zip(chans, models)):
            bounds[f"beta_lower[{i}]"] = m.at_bound["beta_lower"]
            bounds[f"beta_upper[{i}]"] = m.at_bound["beta_upper"]
            if i:
                bounds[f"scale_lower[{i}]"] = bool(ch.scale_lower)
                bounds[f"scale_upper[{i}]"] = bool(ch.scale_upper)
        for k in ("r_lower", "r_upper", "r_ou_lower", "r_ou_upper", "ell_lower", "ell_upper"):
            if k in models[0].at_bound:
                bounds[k] = models[0].at_bound[k]
        per_order = tuple(
            {**{k: d[k] for k in ("order", "r", "neg_log_likelihood", "converged", "iterations", "evaluations")
                 + (("noise", "r_ou", "ell") if v.has_ou(noise) else ())},
             "betas": [m.per_order[k]["beta"] for m in models]}
            for k, d in enumerate(models[0].per_order)
        )
        model = cls(
            channels=models, inputs=tuple(inputs), order=int(f.order), tau=float(f.tau),
            neg_log_likelihood=float(f.neg_log_likelihood), baseline=float(baseline),
            scales=tuple(float(ch.scale) for ch in chans), converged=all(m.converged for m in models),
            at_bound=bounds, per_order=per_order, t=t, y=y, noise=noise, baseline_std=float(baseline_std), _joint=joint,
        )
        return model

    # -- persistence -----------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """A JSON-safe dict (``kind`` "miso", each channel as :meth:`KernelModel.to_dict`);
        :meth:`from_dict` restores an identical model, its joint bands included."""
        return {
            "format": FORMAT, "version": FORMAT_VERSION, "kind": "miso",
            "channels": [ch.to_dict() for ch in self.channels],
            "order": self.order, "tau": self.tau, "neg_log_likelihood": self.neg_log_likelihood,
            "baseline": self.baseline, "baseline_std": self.baseline_std, "scales": list(self.scales),
            "converged": self.converged, "at_bound": dict(self.at_bound),
            "per_order": [dict(o) for o in self.per_order], "t": self.t.tolist(), "y": self.y.tolist(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "MisoModel":
        """Inverse of :meth:`to_dict`; a foreign or corrupted dict raises ModelFileError."""
        if not isinstance(d, Mapping) or d.get("format") != FORMAT or d.get("kind") != "miso":
            raise ModelFileError(f"not a ctkrs several-input model (expected format {FORMAT!r}, kind 'miso')")
        with corrupted("ctkrs several-input model"):
            channels = tuple(
                dataclasses.replace(KernelModel.from_dict(c), _baseline_share=0.0) for c in d["channels"])
            t, y = frozen(d["t"]), frozen(d["y"])
            if not channels or any(ch.knots is None or ch.order != d["order"] for ch in channels):
                raise ValueError("channels must be lag-grid models of the shared order")
            if not (t.ndim == y.ndim == 1 and t.size == y.size > 0 and np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
                raise ValueError("t and y must be finite 1-D arrays of one length")
            scales = tuple(float(x) for x in d["scales"])
            if len(scales) != len(channels):
                raise ValueError("one scale per channel")
            inputs = tuple(ch.input for ch in channels)
            return cls(
                channels=channels, inputs=inputs, order=int(d["order"]), tau=float(d["tau"]),
                neg_log_likelihood=float(d["neg_log_likelihood"]), baseline=float(d["baseline"]), scales=scales,
                converged=bool(d["converged"]), at_bound={str(k): bool(x) for k, x in dict(d["at_bound"]).items()},
                per_order=tuple(dict(o) for o in d["per_order"]), t=t, y=y, noise=channels[0].noise,
                baseline_std=float(d["baseline_std"]), _joint=joined(from_channels(t, inputs, channels), channels),
            )

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model as JSON (atomically, as :meth:`KernelModel.save`); :func:`ctkrs.load` reads it."""
        write_json(path, self.to_dict())

    # -- responses -------------------------------------------------------------------------

    @property
    def n_inputs(self) -> int:
        return len(self.channels)

    @property
    def n_samples(self) -> int:
        return int(self.t.size)

    @property
    def tau_ou(self) -> float:
        """The OU term's variance (0 for white noise; the channels share the noise model)."""
        return self.channels[0].tau_ou

    @property
    def ell(self) -> float:
        """The OU term's correlation time (0 for white noise)."""
        return self.channels[0].ell

    @property
    def noise_variance(self) -> float:
        """The variance of a new sample's noise."""
        return self.channels[0].noise_variance

    def predict(self, t: Any, inputs: Sequence[Input] | None = None, *, std: bool = False, include_noise: bool = False) -> Any:
        """Predicted output at times ``t`` (baseline included): the sum of the channels' outputs
        to ``inputs`` (default: the identification inputs), one per channel in their order.

        ``std=True`` returns ``(mean, std)`` from the joint posterior of all channels (given the
        identified hyperparameters, with the baseline's error; docs/method.md section 11), of the
        noise-free output, or with ``include_noise=True`` of a new measurement (+ :attr:`noise_variance`)."""
        t = v.array1("t", t, allow_empty=True)
        us = self.inputs if inputs is None else _inputs(inputs, self.n_inputs)
        mean = self.baseline + np.sum([m.predict(t, u) for m, u in zip(self.channels, us)], axis=0)
        if not std:
            if include_noise:
                raise InputError("include_noise only applies with std=True")
            return mean
        if self._joint is None:
            raise InputError("this several-input model has no joint posterior (it was not built by identify)")
        var = self._joint.get().predict_variance_all(t, [u.components() for u in us])
        if self.baseline_std:
            h = np.sum([m._offset_model.predict(t, u.components()) for m, u in zip(self.channels, us)], axis=0)
            var = var + self.baseline_std**2 * (1.0 - h) ** 2
        if include_noise:
            var = var + self.noise_variance
        return mean, frozen(np.sqrt(var))

    def impulse_response(self, t: Any) -> np.ndarray:
        """Each channel's impulse response g_i(t): shape (n_inputs, len(t))."""
        return np.array([m.impulse_response(t) for m in self.channels])

    def step_response(self, t: Any) -> np.ndarray:
        """Each channel's unit step response: shape (n_inputs, len(t))."""
        return np.array([m.step_response(t) for m in self.channels])

    def frequency_response(self, omega: Any) -> np.ndarray:
        """Each channel's exact G_i(j omega) (eq. 19): shape (n_inputs, len(omega))."""
        return np.array([m.frequency_response(omega) for m in self.channels])

    @property
    def dc_gains(self) -> tuple[float, ...]:
        """G_i(0) of each channel: the steady-state output change per unit change of input i."""
        return tuple(m.dc_gain for m in self.channels)

    def transfer_functions(self, pade_order: int = 25, reduce: int | float | None = None) -> list[Any]:
        """Each channel's stable transfer function (:meth:`KernelModel.transfer_function`)."""
        return [m.transfer_function(pade_order, reduce) for m in self.channels]

    @property
    def fitted(self) -> np.ndarray:
        """Fitted output at the identification times (baseline included)."""
        return self.predict(self.t)

    @property
    def fit_percent(self) -> float:
        """FIT (eq. 27) of the fitted output on the identification data, in percent."""
        from .metrics import fit_index

        return fit_index(self.fitted - self.baseline, self.y)

    def residuals(self) -> "Residuals":
        """Residual analysis of the fit (the channels' residuals are these, see the class note); the
        cross-correlation is with the first input. As a grid fit's: the ordinary residuals, whitened
        by the noise model, stand in for the innovations."""
        return self.channels[0].residuals()

    # -- display ---------------------------------------------------------------------------

    def summary(self) -> str:
        """A short human-readable description (never raises; :func:`ctkrs.report.miso_summary`)."""
        from .report import miso_summary

        return miso_summary(self)

    def plot(self, *, units: tuple[str, str] = ("s", "")) -> "Figure":
        """Data and fit, residuals, each channel's step response and exact Bode magnitude
        (:func:`ctkrs.plotting.miso_figure`)."""
        from .plotting import miso_figure

        return miso_figure(self, units)

    def __repr__(self) -> str:
        gains = ", ".join(f"{g:.6g}" for g in self.dc_gains)
        return f"MisoModel(n_inputs={self.n_inputs}, order={self.order}, tau={self.tau:.6g}, n_samples={self.n_samples}, dc_gains=({gains}))"


register("miso", MisoModel.from_dict)  # ctkrs.load's reader of kind "miso"


def _inputs(inputs: Any, n: int | None = None) -> tuple[Input, ...]:
    """The inputs of a MISO call: ctkrs step-type inputs, ``n`` of them if given."""
    us = tuple(inputs)
    if not us:
        raise InputError("the list of inputs is empty; pass one ctkrs input per input channel")
    if n is not None and len(us) != n:
        raise InputError(f"{len(us)} inputs for a model of {n} inputs; pass one per channel, in the order of identification")
    out = []
    for i, u in enumerate(us):
        if isinstance(u, np.ndarray) or (np.iterable(u) and not isinstance(u, str)):
            raise InputError(
                f"inputs[{i}] is an array: wrap each logged input with its timestamps, ctkrs.Sampled(t_u, u)"
            )
        u = v.as_input(u)
        if isinstance(u, Impulse):
            raise InputError(
                f"inputs[{i}] is an Impulse: several inputs are identified on the lag grid, which takes Step, "
                "PiecewiseConstant or Sampled inputs"
            )
        out.append(u)
    return tuple(out)


def _levels(u: Input, t: np.ndarray) -> np.ndarray:
    """The input's level at the times ``t`` from its level changes (switches strictly before t act)."""
    _, times, du = u.components()
    order = np.argsort(times)
    csum = np.concatenate([[0.0], np.cumsum(np.asarray(du, dtype=float)[order])])
    return csum[np.searchsorted(np.asarray(times, dtype=float)[order], t, side="left")]


def _check_collinear(us: Sequence[Input], t: np.ndarray) -> None:
    """InputError when an input never acts on the samples (its level 0 at every one: it changes
    after the last), or when two inputs' levels at the samples are collinear (the channels are then
    not separately identifiable from these samples), a warning when nearly so. An input whose level
    is constant but not 0 changed before the first sample: its channel is a transient (the
    free-response channel of a record not at rest), compared with no other."""
    levels = [_levels(u, t) for u in us]
    for i, lv in enumerate(levels):
        if not np.any(lv):
            raise InputError(f"inputs[{i}] is constant over the samples: it carries no information about its channel")
    for i in range(len(us)):
        for j in range(i + 1, len(us)):
            if np.ptp(levels[i]) == 0.0 or np.ptp(levels[j]) == 0.0:
                continue
            a, b = levels[i] - levels[i].mean(), levels[j] - levels[j].mean()
            na, nb = np.linalg.norm(a), np.linalg.norm(b)
            corr = abs(float(a @ b) / (na * nb))
            if corr >= 1.0 - COLLINEAR_ERROR:
                raise InputError(
                    f"inputs[{i}] and inputs[{j}] are collinear at the sample times (correlation {corr:.12f}): their channels are "
                    "not separately identifiable; drop one of them or identify with their sum"
                )
            if corr > COLLINEAR_WARN:
                warnings.warn(
                    f"inputs[{i}] and inputs[{j}] are nearly collinear at the sample times (correlation {corr:.6f}): the split of "
                    "the output between their channels is poorly determined (check model.channels[i].dc_gain against "
                    "prior knowledge, or excite the inputs independently)",
                    UserWarning,
                    stacklevel=4,
                )


def identify_miso(
    t: Any,
    y: Any,
    inputs: Any,
    *,
    orders: Any = (1, 2, 3),
    baseline: Literal["auto", "rest"] | float | None = "auto",
    method: str = "auto",
    noise: str = "auto",
    beta_bounds: Any = None,
    r_bounds: Any = None,
    max_iter: int | None = None,
    lag_grid: Any = None,
) -> MisoModel:
    """:func:`ctkrs.identify` with a list of inputs (see there and :class:`MisoModel`).

    ``beta_bounds``: one (lo, hi) pair for every input or a list of one pair per input. Methods
    other than "grid" ("auto" takes it) and Student-t noise are not available for several inputs;
    ``noise`` "white", "ou" or "auto" (the OU term kept by the likelihood with BIC's penalty).
    """
    t, y = v.samples(t, y)
    us = _inputs(inputs)
    if v.method(method) not in ("auto", "grid"):
        raise InputError(f"several inputs are identified on the lag grid only: use method 'grid' or 'auto', got {method!r}")
    if v.heavy_tailed(v.noise(noise)):
        raise InputError(f"several inputs have Gaussian noise only (the lag-grid path's statistics are unweighted): use "
                         f"noise 'white', 'ou' or 'auto', got {noise!r}")
    for u in us:
        if isinstance(u, Sampled):
            u.check_covers(t)
    v.check_memory(t.size, sum(len(u.components()[1]) for u in us))
    qs = v.orders(orders)
    start = min(u.start for u in us)
    base = v.baseline(t, y, start, baseline)
    yb = y - base
    after = t > start
    if after.any() and np.all(yb[after] == 0.0):
        raise InputError(
            f"y is constant, equal to the baseline ({base:g}), at every sample after the inputs start: the record "
            "carries no response to identify (check the output column and the baseline)"
        )
    _check_collinear(us, t[after])
    kw: dict[str, Any] = v.lag_grid(lag_grid)
    if isinstance(kw.get("grid_horizon"), tuple):
        raise InputError("several inputs take one lag_grid horizon, not a list of candidates")
    if beta_bounds is not None:
        pairs = beta_bounds if np.iterable(beta_bounds) and len(beta_bounds) and np.iterable(beta_bounds[0]) else [beta_bounds]
        kw["beta_bounds"] = [v.bounds("beta_bounds", b) for b in pairs]
    if r_bounds is not None:
        kw["r_bounds"] = v.bounds("r_bounds", r_bounds)
    if max_iter is not None:
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 0:
            raise InputError(f"max_iter must be a non-negative integer, got {max_iter!r}")
        kw["max_iter"] = int(max_iter)
    f, bstd = fit_channels(t, yb, us, qs, baseline, {**kw, "noise": noise}, start)
    model = MisoModel._from_fit(f, us, base + f.offset, bstd)
    _warn(model)
    return model


def fit_as_channels(t: np.ndarray, y: np.ndarray, us: Sequence[Input], qs: Sequence[int], baseline: Any,
                    kw: Mapping[str, Any], start: float, *, noise: str = "white",
                    free_response: bool = False) -> "tuple[_core.MisoFit, float, float]":
    """A single-input identify fitted as the several-input case: the lag-grid fit of inputs ``us``
    (the input, and the free-response channel last with ``free_response``) on the samples after
    ``start``, with identify's checked keywords ``kw`` and the baseline at ``start``: (core fit,
    baseline, std of the baseline's error). What the OU term on the lag grid and the initial state
    (python/ctkrs/initial.py) run; :func:`as_kernel_model` presents the result."""
    base = v.baseline(t, y, start, baseline)
    grid_kw = {k: x for k, x in kw.items() if k.startswith("grid_") or k in ("r_bounds", "max_iter")}
    if "beta_bounds" in kw:
        grid_kw["beta_bounds"] = [kw["beta_bounds"]]
    f, bstd = fit_channels(t, y - base, us, qs, baseline, {**grid_kw, "noise": noise, "free_response": free_response},
                           start)
    return f, base, bstd


def as_kernel_model(f: "_core.MisoFit", t: np.ndarray, y: np.ndarray, us: Sequence[Input], base: float,
                    bstd: float, start: float) -> KernelModel:
    """The KernelModel of input ``us[0]`` from a several-input fit of ``us`` on the samples after
    ``start`` (:func:`fit_as_channels`): channel 0, with the whole record as its ``y`` and the samples
    at or before ``start`` at rest (for the FIT), a second channel (the free response) as
    :attr:`KernelModel.initial_response`, and the joint posterior of all channels behind every band."""
    miso = MisoModel._from_fit(f, us, base + f.offset, bstd)
    ch, *free = miso.channels
    pre = t <= start
    out = dataclasses.replace(
        ch, y=miso.y, initial_response=free[0] if free else None, t_pre=frozen(t[pre]),
        y_pre=frozen(y[pre] - miso.baseline), baseline=miso.baseline, _baseline_share=1.0,
    )
    assert miso._joint is not None, "a fitted MisoModel has its joint posterior"
    joined(miso._joint, [out, *free])
    return out


def fit_channels(t: np.ndarray, yb: np.ndarray, us: Sequence[Input], qs: Sequence[int], baseline: Any,
                 kw: Mapping[str, Any], start: float) -> "tuple[_core.MisoFit, float]":
    """The core fit of checked arguments on the samples after ``start`` (``yb``: y less the baseline
    at ``start``), and the std of the baseline's error; warns when an estimated offset contradicts
    the samples at rest (at or before ``start``). What identify_miso and the initial-state fits run."""
    offset = v.estimates_offset(baseline)
    f = _core.fit_miso(t, yb, [u.components() for u in us], list(qs), offset=offset, start=start, **kw)
    noise = (float(f.tau), float(f.tau_ou), float(f.ell))
    bstd = f.offset_std if offset else v.baseline_std(t, start, baseline, *noise)
    if offset:
        warn_offset_far_from_rest(float(f.offset), v.baseline_std(t, start, "rest", *noise),
                                  int(np.sum(t <= start)), start, stacklevel=4)
    return f, float(bstd)


def _warn(model: MisoModel) -> None:
    hit = bound_hits(model.at_bound)
    warn_search(
        stuck=None if model.converged else f"order {model.order} (several inputs)",
        bound=f"the optimum sits on the search bound ({', '.join(hit)})" if hit else None,
        hits=[h.split("[")[0] for h in hit],
        stacklevel=4,
    )
    white = model.residuals().whiteness
    if not white.white:
        warn_noise(f"the residuals are not white ({white.describe()})", ou=v.has_ou(model.noise), stacklevel=4)
