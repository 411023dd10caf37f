"""The identified model: an immutable value with responses, persistence and plots."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from . import _core
from . import _validate as v
from .errors import CtkrsError, InputError, ModelFileError
from .inputs import Input, input_from_dict

if TYPE_CHECKING:
    import control
    from matplotlib.figure import Figure

__all__ = ["KernelModel", "load", "FORMAT", "FORMAT_VERSION"]

FORMAT = "ctkrs.KernelModel"
FORMAT_VERSION = 1


def _frozen(a: Any) -> np.ndarray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class KernelModel:
    """A continuous-time model identified with the stable-spline kernel (paper sections 2-3).

    Attributes: ``order`` (q), ``lam``, ``beta``, ``tau`` (noise variance),
    ``neg_log_likelihood`` (eq. 7 at the optimum), ``n_samples``, ``baseline``,
    ``input``, and the search diagnostics ``at_bound``, ``converged``,
    ``beta_bounds``, ``per_order``, ``method``.
    """

    order: int
    lam: float
    beta: float
    tau: float
    neg_log_likelihood: float
    baseline: float
    input: Input
    method: str
    beta_bounds: tuple[float, float]
    r_bounds: tuple[float, float]
    converged: bool
    at_bound: Mapping[str, bool]
    per_order: tuple[Mapping[str, Any], ...]
    t: np.ndarray = field(repr=False)
    """Sample times used for identification (sorted; those after the input start)."""
    y: np.ndarray = field(repr=False)
    """Outputs at ``t`` with the baseline removed."""
    c: np.ndarray = field(repr=False)
    """c* = (O + tau I)^-1 y (eq. 5)."""

    @classmethod
    def _from_fit(cls, f: Mapping[str, Any], *, input: Input, baseline: float) -> "KernelModel":
        best = next(o for o in f["per_order"] if o["order"] == f["order"])
        names = ("beta_lower", "beta_upper", "r_lower", "r_upper")
        def json_safe(x: Any) -> Any:
            return None if isinstance(x, float) and not math.isfinite(x) else x

        per_order = tuple(
            {**{k: json_safe(x) for k, x in o.items()}, "at_bound": dict(zip(names, (bool(x) for x in o["at_bound"])))}
            for o in f["per_order"]
        )
        return cls(
            order=int(f["order"]),
            lam=float(f["lam"]),
            beta=float(f["beta"]),
            tau=float(f["tau"]),
            neg_log_likelihood=float(f["neg_log_likelihood"]),
            baseline=float(baseline),
            input=input,
            method=str(f["method"]),
            beta_bounds=tuple(map(float, f["beta_bounds"])),  # type: ignore[arg-type]
            r_bounds=tuple(map(float, f["r_bounds"])),  # type: ignore[arg-type]
            converged=bool(best["converged"]),
            at_bound=dict(zip(names, (bool(x) for x in best["at_bound"]))),
            per_order=per_order,
            t=_frozen(f["t"]),
            y=_frozen(f["y"]),
            c=_frozen(f["c"]),
        )

    # -- responses -------------------------------------------------------------------------

    @property
    def n_samples(self) -> int:
        """Number of samples used (those after the input starts)."""
        return int(self.t.size)

    def _spec(self, c: np.ndarray | None = None) -> tuple[Any, ...]:
        coef = self.c if c is None else c
        return (self.t, coef, v.input_spec(self.input), self.order, self.lam, self.beta)

    def predict(self, t: Any, input: Input | None = None) -> np.ndarray:
        """Predicted output at times ``t`` (baseline included) for ``input``
        (default: the identification input): y_hat(t') = O(t', t) c (method.md section 4)."""
        t = v.array1("t", t, allow_empty=True)
        u = self.input if input is None else v.as_input(input)
        return self.baseline + _core.predict(self._spec(), t, v.input_spec(u))

    def impulse_response(self, t: Any) -> np.ndarray:
        """Estimated impulse response g_hat(t) (method.md section 4)."""
        return _core.impulse_response(self._spec(), v.array1("t", t, allow_empty=True))

    def step_response(self, t: Any) -> np.ndarray:
        """Response to a unit step at t = 0, without baseline."""
        from .inputs import Step

        return _core.predict(self._spec(), v.array1("t", t, allow_empty=True), v.input_spec(Step(0.0, 1.0)))

    def frequency_response(self, omega: Any) -> np.ndarray:
        """Exact G(j omega), omega in rad/s (eq. 19, no rational approximation)."""
        return _core.frequency_response(self._spec(), v.array1("omega", omega, allow_empty=True))

    def rational_model(self, pade_order: int = 25, coefficients: str = "l2") -> Any:
        """The stable rational model of eq. 19 (Proposition 3, Pade of the delay sum by Theorem 2,
        or a Hankel realisation of the estimated impulse response when that is more accurate or
        Pade has no stable order: ``.method``), with its relative H-infinity error against
        :meth:`frequency_response` (``.hinf_error``) and the Pade order z actually used
        (``.pade_order``, 0 without a Pade model); see :mod:`ctkrs.transfer`."""
        from .transfer import rational_model
        from .inputs import Impulse

        c = self.coefficients(coefficients)
        u = self.input
        kw: dict[str, Any] = (
            {"impulse": (u.time, u.area)} if isinstance(u, Impulse) else {"steps": list(u.steps())}
        )
        return rational_model(
            c, self.t, lam=self.lam, beta=self.beta, order=self.order, pade_order=pade_order,
            exact=lambda w: _core.frequency_response(self._spec(c), np.asarray(w, dtype=float)), **kw,
        )

    def transfer_function(
        self, pade_order: int = 25, reduce: int | float | None = None, coefficients: str = "l2"
    ) -> "control.TransferFunction":
        """Asymptotically stable continuous-time transfer function (python-control).

        ``reduce``: None (full rational model), an int (target order) or a float in
        (0, 1) (keep the fewest Hankel singular values whose normalised cumulative
        sum exceeds it; balanced reduction as in the paper).

        For a rough estimate (e.g. TCLab, q = 1: about 90 states are needed for 1 %) the full
        model has more states than polynomial coefficients carry: the transfer function is
        then a smaller fit (``rational_model().tf_hinf_error`` says how far off), and
        ``rational_model().ss`` is the accurate model."""
        rm = self.rational_model(pade_order, coefficients)
        if reduce is None:
            return rm.tf
        return rm.reduce(reduce).tf

    def coefficients(self, norm: str = "l2") -> np.ndarray:
        """The c of eq. 5, O (O + tau I) c = O y. ``"l2"``: c* = (O + tau I)^-1 y;
        ``"l1"``: the least-L1 solution (paper section 3.4; complete orthogonal
        decomposition and an LP solved by clarabel in Rust; dense, so limited
        to ``ctkrs._core.L1_MAX_SAMPLES`` samples). All solutions give the same fitted output."""
        if norm == "l2":
            return self.c
        if norm != "l1":
            raise InputError(f"norm must be 'l2' or 'l1', got {norm!r}")
        c, _rank, _residual, _status = _core.least_l1(
            self.t, self.y, v.input_spec(self.input), self.order, self.lam, self.beta, self.tau
        )
        c.setflags(write=False)
        return c

    @property
    def dc_gain(self) -> float:
        """G(0): steady-state output change per unit input change."""
        return float(_core.dc_gain(self._spec()))

    @property
    def fitted(self) -> np.ndarray:
        """Fitted output at the identification times (baseline included): O c* = y - tau c* (eq. 5), O(n)."""
        return self.baseline + self.y - self.tau * self.c

    @property
    def fit_percent(self) -> float:
        """FIT (eq. 27) of the fitted output on the identification data, in percent."""
        from .metrics import fit_index

        return fit_index(self.fitted - self.baseline, self.y)

    # -- persistence -----------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """A JSON-safe dict; :meth:`from_dict` restores an identical model."""
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "order": self.order,
            "lam": self.lam,
            "beta": self.beta,
            "tau": self.tau,
            "neg_log_likelihood": self.neg_log_likelihood,
            "baseline": self.baseline,
            "input": self.input.to_dict(),
            "method": self.method,
            "beta_bounds": list(self.beta_bounds),
            "r_bounds": list(self.r_bounds),
            "converged": self.converged,
            "at_bound": dict(self.at_bound),
            "per_order": [dict(o) for o in self.per_order],
            "t": self.t.tolist(),
            "y": self.y.tolist(),
            "c": self.c.tolist(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "KernelModel":
        """Inverse of :meth:`to_dict`; a foreign or future-format dict raises ModelFileError."""
        if not isinstance(d, Mapping) or d.get("format") != FORMAT:
            raise ModelFileError(f"not a ctkrs model (expected format {FORMAT!r})")
        ver = d.get("version")
        if isinstance(ver, bool) or not isinstance(ver, int) or ver > FORMAT_VERSION or ver < 1:
            raise ModelFileError(
                f"model format version {ver!r} is not supported by this ctkrs (reads up to {FORMAT_VERSION}); "
                "upgrade ctkrs"
            )
        try:
            t, y, c = (_frozen(d[k]) for k in ("t", "y", "c"))
            if not (t.ndim == y.ndim == c.ndim == 1 and t.size == y.size == c.size and t.size > 0):
                raise ValueError("t, y and c must be 1-D arrays of one length")
            if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y)) and np.all(np.isfinite(c))):
                raise ValueError("non-finite samples")
            scalars = {k: float(d[k]) for k in ("lam", "beta", "tau", "neg_log_likelihood", "baseline")}
            if not all(math.isfinite(x) for x in scalars.values()):
                raise ValueError("non-finite hyperparameters")
            if not all(scalars[k] > 0 for k in ("lam", "beta", "tau")):
                raise ValueError("lam, beta and tau must be positive")
            order = d["order"]
            if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= _core.MAX_ORDER:
                raise ValueError(f"order must be an integer between 1 and {_core.MAX_ORDER}, got {order!r}")
            if not isinstance(d["input"], Mapping):
                raise ValueError("input must be a mapping")
            return cls(
                order=order,
                input=input_from_dict(d["input"]),
                method=str(d["method"]),
                beta_bounds=tuple(map(float, d["beta_bounds"])),  # type: ignore[arg-type]
                r_bounds=tuple(map(float, d["r_bounds"])),  # type: ignore[arg-type]
                converged=bool(d["converged"]),
                at_bound={str(k): bool(x) for k, x in dict(d["at_bound"]).items()},
                per_order=tuple(dict(o) for o in d["per_order"]),
                t=t,
                y=y,
                c=c,
                **scalars,
            )
        except CtkrsError as e:
            raise ModelFileError(f"corrupted ctkrs model: {e}") from e
        except (KeyError, TypeError, ValueError, OverflowError, AttributeError) as e:
            raise ModelFileError(f"corrupted ctkrs model: {type(e).__name__}: {e}") from e

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model as JSON (atomically: an existing file is replaced only on success)."""
        path = os.fspath(path)
        tmp = f"{path}.tmp-{os.getpid()}"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(self.to_dict(), fh, allow_nan=False)
        os.replace(tmp, path)

    # -- display ---------------------------------------------------------------------------

    def plot(self, t: Any = None, y: Any = None, *, units: tuple[str, str] = ("s", "")) -> "Figure":
        """Data and fit, residuals, impulse response, exact Bode magnitude; returns the Figure."""
        from .plotting import model_figure

        return model_figure(self, t, y, units=units)

    def summary(self) -> str:
        """A short human-readable description."""
        lines = [
            f"KernelModel: stable-spline order q = {self.order}, {self.n_samples} samples ({self.method} path)",
            f"  lam = {self.lam:.6g}, beta = {self.beta:.6g}, tau = {self.tau:.6g} (noise std {math.sqrt(self.tau):.4g})",
            f"  -log marginal likelihood (eq. 7) = {self.neg_log_likelihood:.6g}",
            f"  FIT on the record = {self.fit_percent:.2f} %, DC gain = {self.dc_gain:.6g}",
        ]
        hit = [k for k, on in self.at_bound.items() if on]
        if hit:
            lines.append(f"  WARNING: optimum on the search bound ({', '.join(hit)})")
        if not self.converged:
            lines.append("  WARNING: optimiser did not converge")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (
            f"KernelModel(order={self.order}, lam={self.lam:.6g}, beta={self.beta:.6g}, tau={self.tau:.6g}, "
            f"n_samples={self.n_samples}, dc_gain={self.dc_gain:.6g})"
        )


def load(path: str | os.PathLike[str]) -> KernelModel:
    """Read a model written by :meth:`KernelModel.save`."""
    try:
        with open(path, encoding="utf-8") as fh:
            d = json.load(fh)
    except json.JSONDecodeError as e:
        raise ModelFileError(f"{os.fspath(path)} is not valid JSON (truncated or corrupted?): {e}") from e
    except (RecursionError, ValueError) as e:
        raise ModelFileError(f"{os.fspath(path)} is not a ctkrs model file (unreadable JSON: {type(e).__name__})") from e
    except UnicodeDecodeError as e:
        raise ModelFileError(f"{os.fspath(path)} is not a text JSON file: {e}") from e
    try:
        return KernelModel.from_dict(d)
    except ModelFileError as e:
        raise ModelFileError(f"{os.fspath(path)}: {e}") from e
