"""The identified model: an immutable value with responses, persistence and plots."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any, Literal, Mapping, Sequence

import numpy as np

from . import _core
from . import _validate as v
from .errors import CtkrsError, InputError, ModelFileError
from .inputs import Impulse, Input, Step, input_from_dict
from .persist import FORMAT, FORMAT_VERSION, at_bound, corrupted, frozen, order_dict, register, write_json

if TYPE_CHECKING:
    import control

    from .report import ModelReport
    from .residuals import Residuals
    from matplotlib.figure import Figure

__all__ = ["KernelModel"]


@dataclass(frozen=True, eq=False)
class KernelModel:
    """A continuous-time model identified with the stable-spline kernel (paper sections 2-3).

    Attributes: ``order`` (q), ``lam``, ``beta``, ``tau`` (white-noise variance),
    ``neg_log_likelihood`` (eq. 7 at the optimum), ``n_samples``, ``baseline``,
    ``input``, the noise model ``noise`` ("white", "ou", "student" or "ou+student") with the OU
    term's variance ``tau_ou`` and correlation time ``ell`` (docs/method.md section 9) and the
    Student-t degrees of freedom ``nu`` and weights (section 14), and the search
    diagnostics ``at_bound``, ``converged``, ``beta_bounds``, ``per_order``, ``method``.
    Responses and predictions are of the noise-free posterior. With ``method="grid"`` the
    model is the step response on the lag grid ``knots`` (docs/method.md section 10).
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
    """c* = Sigma^-1 y (eq. 5; Sigma = O + tau I, plus the OU term with ``noise="ou"``)."""
    noise: Literal["white", "ou", "student", "ou+student"] = "white"
    """The noise model: "white" (paper eq. 2), "ou" (white plus an exponential term), and their
    versions with Student-t white noise, "student" and "ou+student" (docs/method.md section 14)."""
    tau_ou: float = 0.0
    """Variance of the OU noise term (0 for white noise)."""
    ell: float = 0.0
    """Correlation time of the OU noise term, in the units of t (0 for white noise)."""
    baseline_std: float | None = 0.0
    """Std of the baseline's error: for "auto" the posterior std of the offset estimated with g
    (docs/method.md section 12), for "rest" that of the mean at rest; its error moves every
    response, and the bands include it (section 11). 0 for a given baseline, None when unknown (a
    model saved by ctkrs before format 3)."""
    knots: np.ndarray | None = field(default=None, repr=False)
    """The lag grid k_0 = 0 < ... < k_p of ``method="grid"`` (docs/method.md section 10), None
    otherwise; ``c`` then has one entry per knot k_1..k_p: g_hat(t) = lam sum_j c_j K1(t, k_j)."""

    t_pre: np.ndarray | None = field(default=None, repr=False)
    """Sample times at or before the input start (sorted), where the model predicts the baseline; they
    enter the FIT over the whole record (:attr:`fit_percent`). None for a model read from a file
    written before they were kept."""
    y_pre: np.ndarray | None = field(default=None, repr=False)
    """Outputs at ``t_pre`` with the baseline removed (None with ``t_pre``)."""
    kernel: Literal["ss", "dc"] = "ss"
    """The prior on g: "ss", the stable spline of order ``order`` (paper eq. 10), or "dc", the
    diagonal/correlated kernel exp(-beta (t + s) / 2) exp(-gamma |t - s|) (docs/method.md
    section 13; ``order`` is then 1)."""
    ratio: float = 0.0
    """gamma / beta of the "dc" kernel (0 for "ss")."""
    nu: float = 0.0
    """Degrees of freedom of the Student-t white noise (0 for Gaussian noise)."""
    weights: np.ndarray | None = field(default=None, repr=False)
    """The Student-t model's weights w_i at ``t``: sample i's white-noise variance is tau / w_i
    (docs/method.md section 14); None for Gaussian noise. See :attr:`outliers`."""
    initial_response: "KernelModel | None" = field(default=None, repr=False)
    """The estimated free response of a record that does not start at rest (``identify(...,
    initial_state=...)``, docs/method.md section 15): the lag-grid model of a unit step at
    ``initial_response.input.time``, between the first two samples; its output is the free
    response. None for a record taken to start at rest. :meth:`predict` on the identification
    record (``input`` None) includes it, and :attr:`fitted`, the residuals and every FIT on that
    record with it."""

    _baseline_share: float = field(default=1.0, repr=False, compare=False)
    """1 when predict includes the baseline; 0 for a channel of a several-input model, whose part
    of the output does not (the baseline's error d then moves it by -d f(1), not d (1 - f(1)))."""
    _core_model: "_core.CoreModel" = field(default=None, repr=False, compare=False)  # type: ignore[assignment]
    """The Rust model every response is computed by: built once, here or by ``_core.fit``."""

    def __post_init__(self) -> None:
        if self._core_model is None:
            theta = [self.beta] if self.kernel == "ss" else [self.beta, self.ratio]
            core = (
                _core.CoreModel(self.t, self.c, self.input.components(), self.kernel, self.order, self.lam, theta)
                if self.knots is None else _core.CoreModel.on_grid(self.knots, self.c, self.kernel, self.order, self.lam, theta)
            )
            object.__setattr__(self, "_core_model", core)

    @cached_property
    def _fitted_core(self) -> "_core.CoreModel":
        """The core model with its record and noise: what the bands, the residuals and the
        least-L1 coefficients ask (a fit's model carries them already)."""
        core = self._core_model
        if core.has_record:
            return core
        ou = v.has_ou(self.noise)
        noise = _core.NoiseTerms(self.tau, self.tau_ou if ou else None, self.ell if ou else None)
        return core.with_record(self.t, self.y, self.input.components(), self.method, noise, self.weights)

    @classmethod
    def _from_fit(
        cls, f: "_core.Fit", *, input: Input, baseline: float, per_order: "Sequence[_core.OrderFit] | None" = None,
        pre: "tuple[np.ndarray, np.ndarray] | None" = None, baseline_std: float = 0.0,
    ) -> "KernelModel":
        """The model of a core fit; ``per_order`` replaces ``f.per_order`` (orders fitted one at a time);
        ``pre``: the record's (t, y - baseline) at or before the input start (:attr:`t_pre`);
        ``baseline_std``: :attr:`baseline_std`."""
        orders = tuple(f.per_order if per_order is None else per_order)
        return cls(
            order=int(f.order),
            lam=float(f.lam),
            beta=float(f.beta),
            tau=float(f.tau),
            neg_log_likelihood=float(f.neg_log_likelihood),
            baseline=float(baseline),
            baseline_std=float(baseline_std),
            input=input,
            method=str(f.method),
            beta_bounds=tuple(map(float, f.beta_bounds)),  # type: ignore[arg-type]
            r_bounds=tuple(map(float, f.r_bounds)),  # type: ignore[arg-type]
            converged=bool(f.best.converged),
            at_bound=at_bound(f.best.at_bound, f.noise, f.kernel),
            per_order=tuple(order_dict(o) for o in orders),
            t=frozen(f.t),
            y=frozen(f.y),
            c=frozen(f.c),
            noise=str(f.noise),
            tau_ou=float(f.tau_ou),
            ell=float(f.ell),
            knots=None if f.knots is None else frozen(f.knots),
            t_pre=None if pre is None else frozen(pre[0]),
            y_pre=None if pre is None else frozen(pre[1]),
            kernel=str(f.kernel),  # type: ignore[arg-type]
            ratio=float(f.ratio),
            nu=float(f.nu),
            weights=None if f.weights is None else frozen(f.weights),
            _core_model=f.model,
        )

    # -- responses -------------------------------------------------------------------------

    @property
    def prior_label(self) -> str:
        """The prior on g in a few words, as legends and tables name the model: "q = 2" (the
        stable spline of that order) or "DC, gamma / beta = 0.5"."""
        return f"DC, gamma / beta = {self.ratio:.3g}" if self.kernel == "dc" else f"q = {self.order}"

    @property
    def n_samples(self) -> int:
        """Number of samples used (those after the input starts)."""
        return int(self.t.size)

    def predict(
        self, t: Any, input: Input | None = None, *, std: bool = False, include_noise: bool = False,
        as_control: bool = False,
    ) -> Any:
        """Predicted output at times ``t`` (baseline included) for ``input``
        (default: the identification input): y_hat(t') = O(t', t) c (docs/method.md section 4).

        ``std=True`` returns ``(mean, std)``: the posterior standard deviation of the noise-free
        output, conditioned on the identified hyperparameters (empirical Bayes; section 11), and
        with ``include_noise=True`` that of a new measurement (tau, plus tau_ou with OU noise,
        added as the variance of a new record's noise). On the lag grid the band is that of the
        grid's model (the step response interpolated on the knots, as the likelihood used).

        ``as_control=True`` returns a python-control ``TimeResponseData`` (time, output, input)."""
        t = v.array1("t", t, allow_empty=True)
        u = self.input if input is None else v.as_input(input)
        mean = self.baseline + self._core_model.predict(t, u.components())
        free = self.initial_response if input is None else None
        if free is not None:
            mean = mean + free.predict(t)
        if as_control:
            if std or include_noise:
                raise InputError("as_control returns the mean only: call predict(t, std=True) for the band")
            return _time_response(t, mean, u)
        if not std:
            if include_noise:
                raise InputError("include_noise only applies with std=True")
            return mean
        if free is None:
            var = self._posterior.predict_variance(t, u.components())
        else:  # both channels, from their joint posterior
            var = self._posterior.predict_variance_all(t, [u.components(), free.input.components()])
        off = self._offset_model
        if off is not None:
            # y_hat = b_hat + f(y - b_hat): the baseline error d enters as d (1 - f(1))
            f1 = off.predict(t, u.components())
            if free is not None and free._offset_model is not None:
                f1 = f1 + free._offset_model.predict(t, free.input.components())
            var = var + self.baseline_std**2 * (self._baseline_share - f1) ** 2
        if include_noise:
            var = var + self.noise_variance
        return mean, frozen(np.sqrt(var))

    def impulse_response(self, t: Any, std: bool = False) -> Any:
        """Estimated impulse response g_hat(t) (docs/method.md section 4); with ``std=True``
        ``(mean, std)``: the exact posterior std given the identified hyperparameters (empirical
        Bayes) and the baseline's error (:attr:`baseline_std`; section 11)."""
        return self._response(t, Impulse(0.0, 1.0), "impulse_response", std)

    def step_response(self, t: Any, std: bool = False, *, as_control: bool = False) -> Any:
        """Response to a unit step at t = 0, without baseline; with ``std=True`` ``(mean, std)``;
        ``as_control=True``: a python-control ``TimeResponseData`` (time, output, input)."""
        if as_control:
            if std:
                raise InputError("as_control returns the mean only: call step_response(t, std=True) for the band")
            t = v.array1("t", t, allow_empty=True)
            return _time_response(t, self._core_model.step_response(t), Step(0.0, 1.0))
        return self._response(t, Step(0.0, 1.0), "step_response", std)

    def _response(self, t: Any, u: Input, name: str, std: bool) -> Any:
        t = v.array1("t", t, allow_empty=True)
        mean = getattr(self._core_model, name)(t)
        if not std:
            return mean
        var = self._posterior.output_variance(t, u.components())
        off = self._offset_model
        if off is not None:
            var = var + self.baseline_std**2 * getattr(off, name)(t) ** 2
        return mean, frozen(np.sqrt(var))

    def frequency_response(self, omega: Any, std: bool = False) -> Any:
        """Exact G(j omega), omega in rad/s (eq. 19, no rational approximation).

        With ``std=True``: ``(G, std)``, ``std[:, 0]`` the std of |G| and ``std[:, 1]`` that of
        arg G in radians, propagated to first order from the exact posterior covariance of
        (Re G, Im G) (:meth:`frequency_covariance`); they hold where the std is small against |G|."""
        omega = v.array1("omega", omega, allow_empty=True)
        g = self._core_model.frequency_response(omega)
        if not std:
            return g
        cov = self.frequency_covariance(omega)
        mag = np.abs(g)
        safe = np.where(mag > 0, mag, 1.0)
        # d|G| = (Re dRe + Im dIm) / |G|; d arg G = (Re dIm - Im dRe) / |G|^2
        jm = np.stack([g.real, g.imag], axis=1) / safe[:, None]
        jp = np.stack([-g.imag, g.real], axis=1) / (safe**2)[:, None]
        var_m = np.einsum("ni,nij,nj->n", jm, cov, jm)
        var_p = np.einsum("ni,nij,nj->n", jp, cov, jp)
        return g, frozen(np.sqrt(np.maximum(np.stack([var_m, var_p], axis=1), 0.0)))

    def frequency_covariance(self, omega: Any) -> np.ndarray:
        """The posterior covariance of (Re G(j omega), Im G(j omega)), shape (len(omega), 2, 2):
        exact given the identified hyperparameters, with the baseline's error (section 11)."""
        omega = v.array1("omega", omega, allow_empty=True)
        cov = self._posterior.frequency_covariance(omega)
        off = self._offset_model
        if off is not None:
            h = off.frequency_response(omega)
            hv = np.stack([h.real, h.imag], axis=1)
            cov = cov + self.baseline_std**2 * hv[:, :, None] * hv[:, None, :]
        return frozen(cov)

    @property
    def dc_gain_std(self) -> float:
        """Posterior std of G(0) (given the identified hyperparameters, with the baseline's error)."""
        return float(math.sqrt(self.frequency_covariance(np.zeros(1))[0, 0, 0]))

    def sample_impulse_responses(self, t: Any, n: int, seed: int | None = None) -> np.ndarray:
        """``n`` draws of g at times ``t`` from the posterior (given the identified hyperparameters,
        with the baseline's error), shape (n, len(t)): for users who propagate the uncertainty
        themselves. The full covariance at ``t`` costs O(N len(t)^2) on the structured path
        (N samples)."""
        t = v.array1("t", t, allow_empty=True)
        if isinstance(n, bool) or not (isinstance(n, (int, np.integer)) and n >= 1):
            raise InputError(f"n must be a positive integer, got {n!r}")
        cov = self._posterior.output_covariance(t, Impulse(0.0, 1.0).components())
        off = self._offset_model
        if off is not None:
            h = off.impulse_response(t)
            cov = cov + self.baseline_std**2 * np.outer(h, h)
        w, vec = np.linalg.eigh(cov)
        # The covariance is PSD up to rounding: clip its negative rounding eigenvalues.
        root = vec * np.sqrt(np.clip(w, 0.0, None))
        z = np.random.default_rng(seed).standard_normal((int(n), t.size))
        return frozen(self._core_model.impulse_response(t)[None, :] + z @ root.T)

    @cached_property
    def _posterior(self) -> "_core.PosteriorCovariance":
        """Sigma of the record, factored once for every band (docs/method.md section 11)."""
        return self._fitted_core.posterior()

    @cached_property
    def _offset_model(self) -> "_core.CoreModel | None":
        """The estimator's response to a unit offset of the data, f(1), None without baseline error:
        an "auto" baseline off by d moves every response by -d f(1) (section 11)."""
        if not self.baseline_std:
            return None
        return self._core_model.with_coefficients(frozen(self._posterior.offset_weights() / self.lam))

    def rational_model(self, pade_order: int = 25, coefficients: Literal["l2", "l1"] = "l2") -> Any:
        """The stable rational model of eq. 19 (Proposition 3, Pade of the delay sum by Theorem 2,
        or a Hankel realisation of the estimated impulse response when that is more accurate or
        Pade has no stable order: ``.method``), with its relative H-infinity error against
        :meth:`frequency_response` (``.hinf_error``) and the Pade order z actually used
        (``.pade_order``, 0 without a Pade model); see :mod:`ctkrs.transfer`."""
        from .transfer import rational_model
        from .inputs import Impulse

        c = self.coefficients(coefficients)
        core = self._core_model if c is self.c else self._core_model.with_coefficients(c)
        u = self.input
        if self.knots is not None:  # the lag-grid model: a unit step at 0 "sampled" at the knots
            t_sup, kw = self.knots[1:], {"steps": [(0.0, 1.0)]}
        else:
            t_sup = self.t
            kw = {"impulse": (u.time, u.area)} if isinstance(u, Impulse) else {"steps": list(u.steps())}
        return rational_model(
            c, t_sup, lam=self.lam, beta=self.beta, order=self.order, pade_order=pade_order,
            exact=lambda w: core.frequency_response(np.asarray(w, dtype=float)), core=core, **kw,
        )

    def transfer_function(
        self, pade_order: int = 25, reduce: int | float | None = None, coefficients: Literal["l2", "l1"] = "l2"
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

    def coefficients(self, norm: Literal["l2", "l1"] = "l2") -> np.ndarray:
        """The c of eq. 5, O (O + tau I) c = O y. ``"l2"``: c* = (O + tau I)^-1 y;
        ``"l1"``: the least-L1 solution (paper section 3.4; complete orthogonal
        decomposition and an LP solved by clarabel in Rust; dense, so limited
        to ``ctkrs._core.L1_MAX_SAMPLES`` samples). All solutions give the same fitted output.
        White-noise models only: with the OU term (Sigma = O + tau I + tau_ou E) the least-L1
        solutions of eq. 5 would not share the model's fitted output, so InputError."""
        if norm == "l2":
            return self.c
        if norm != "l1":
            raise InputError(f"norm must be 'l2' or 'l1', got {norm!r}")
        c, _rank, _residual, _status = self._fitted_core.least_l1()
        c.setflags(write=False)
        return c

    @property
    def dc_gain(self) -> float:
        """G(0): steady-state output change per unit input change."""
        return float(self._core_model.dc_gain())

    @property
    def noise_variance(self) -> float:
        """The variance of a new sample's noise: tau (white), tau nu / (nu - 2) for Student-t white
        noise, plus tau_ou with the OU term."""
        white = self.tau * self.nu / (self.nu - 2.0) if self.nu else self.tau
        return white + (self.tau_ou if v.has_ou(self.noise) else 0.0)

    @property
    def outliers(self) -> np.ndarray:
        """The times of the samples the Student-t model down-weighted, weight below
        ``ctkrs.OUTLIER_WEIGHT`` (0.1: counted for less than a tenth of a sample with a unit
        standardised residual); empty for Gaussian noise (docs/method.md section 14)."""
        return frozen(self.t[self._outlier_mask])

    @cached_property
    def _outlier_mask(self) -> np.ndarray:
        """Which samples of :attr:`t` are :attr:`outliers` (all False for Gaussian noise)."""
        mask = np.zeros(self.t.size, bool) if self.weights is None else self.weights < _core.OUTLIER_WEIGHT
        mask.setflags(write=False)
        return mask

    @cached_property
    def fitted(self) -> np.ndarray:
        """Fitted output at the identification times (baseline included): the noise-free posterior
        mean O c* (eq. 5), which is y - tau c* for white noise. Read-only (computed once: on the lag
        grid it is a prediction at every sample, which the FIT, the residuals and the figure share)."""
        if self.noise == "white" and self.knots is None:
            return frozen(self.baseline + self.y - self.tau * self.c)
        return frozen(self.predict(self.t))

    @property
    def fit_percent(self) -> float:
        """FIT (eq. 27) of the fitted output over the whole identification record, in percent: MATLAB
        ``compare``'s convention, every sample passed to :func:`ctkrs.identify`, the model predicting
        the baseline at or before the input start (:func:`ctkrs.metrics.whole_record_fit`), less the
        :attr:`outliers` of a Student-t model (a glitch is not the system's output). A model
        without those samples (:attr:`t_pre` None: a file from an older ctkrs) measures the samples
        after the input start only; :attr:`fit_scope` says which. InputError when the record is constant."""
        return self._whole_record_fit(self.fitted - self.baseline)

    def record_fit_of(self, y_hat: Any) -> float:
        """FIT (eq. 27) of an output ``y_hat`` at :attr:`t` (baseline removed; the response from rest
        to :attr:`input`) in the convention of :attr:`fit_percent`: the whole record, less the
        :attr:`outliers`, with the estimated free response (:attr:`initial_response`) added. Every
        FIT on the identification record (this model's, its rational and reduced models', the
        second-order fit's) is this one."""
        return self._whole_record_fit(np.asarray(y_hat, dtype=float) + self._free_response)

    def _whole_record_fit(self, y_hat: np.ndarray) -> float:
        """FIT of the whole output ``y_hat`` at :attr:`t` (free response included), less the outliers."""
        from .metrics import whole_record_fit

        keep = ~self._outlier_mask
        return whole_record_fit(y_hat[keep], self.y[keep], self.y_pre)

    @cached_property
    def _free_response(self) -> np.ndarray:
        """The estimated free response at :attr:`t` (zeros for a record taken to start at rest)."""
        if self.initial_response is None:
            return np.zeros(self.t.size)
        return frozen(self.initial_response.predict(self.t))

    @property
    def fit_scope(self) -> str:
        """What :attr:`fit_percent` is measured over, in words (the label the summary prints)."""
        from .metrics import WHOLE_RECORD, AFTER_START

        k = self.outliers.size
        less = f", less {k} outlier{'s' if k > 1 else ''} (Student-t noise)" if k else ""
        return (WHOLE_RECORD if self.y_pre is not None else AFTER_START) + less

    @cached_property
    def _residuals(self) -> "Residuals":
        from .residuals import analyse

        if self.knots is not None:
            # Lag grid: Sigma is never formed; the ordinary residuals of the fit (p << n effective
            # parameters) stand in for both, whitened by the noise model (white: scaled by its std).
            e = frozen(self.y + self.baseline - self.fitted)
            white = _core.noise_innovations(self.t, e, self.tau, self.tau_ou, self.ell, self.weights)
            return analyse(self.t, e, white, self.input, self.noise)
        r = self._fitted_core.residuals()
        return analyse(self.t, r.loo, r.innovations / math.sqrt(self.lam), self.input, self.noise)

    def residuals(self) -> "Residuals":
        """Residual analysis (docs/method.md section 9): the leave-one-out residuals of the GP,
        their autocorrelation with 99 % bounds and a Ljung-Box test, and (for piecewise-constant
        and sampled inputs) their cross-correlation with the input; ``.plot()`` draws them. The
        tests use the standardised innovations (one-step-ahead prediction errors), which are
        independent under the model. O(n) on the structured path, exact (an n x n inverse) on
        the dense one."""
        return self._residuals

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
            "baseline_std": self.baseline_std,
            "input": self.input.to_dict(),
            "method": self.method,
            "beta_bounds": list(self.beta_bounds),
            "r_bounds": list(self.r_bounds),
            "converged": self.converged,
            "at_bound": dict(self.at_bound),
            "per_order": [dict(o) for o in self.per_order],
            "noise": {"model": self.noise, "tau_ou": self.tau_ou, "ell": self.ell,
                      **({"nu": self.nu, "weights": self.weights.tolist()} if self.weights is not None else {})},
            "kernel": {"family": self.kernel, "ratio": self.ratio},
            **({"grid": {"knots": self.knots.tolist()}} if self.knots is not None else {}),
            **({"pre": {"t": self.t_pre.tolist(), "y": self.y_pre.tolist()}}
               if self.t_pre is not None and self.y_pre is not None else {}),
            **({"initial_state": {"response": self.initial_response.to_dict()}}
               if self.initial_response is not None else {}),
            "t": self.t.tolist(),
            "y": self.y.tolist(),
            "c": self.c.tolist(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "KernelModel":
        """Inverse of :meth:`to_dict`; a foreign or future-format dict raises ModelFileError."""
        if not isinstance(d, Mapping) or d.get("format") != FORMAT:
            raise ModelFileError(f"not a ctkrs model (expected format {FORMAT!r})")
        if d.get("kind") == "miso":
            raise ModelFileError("a several-input model: read it with ctkrs.load or ctkrs.MisoModel.from_dict")
        ver = d.get("version")
        if isinstance(ver, bool) or not isinstance(ver, int) or ver > FORMAT_VERSION or ver < 1:
            raise ModelFileError(
                f"model format version {ver!r} is not supported by this ctkrs (reads up to {FORMAT_VERSION}); "
                "upgrade ctkrs"
            )
        with corrupted("ctkrs model"):
            t, y, c = (frozen(d[k]) for k in ("t", "y", "c"))
            knots = frozen(dict(d["grid"])["knots"]) if ver >= 2 and "grid" in d else None
            pre = dict(d["pre"]) if "pre" in d else None
            t_pre, y_pre = (None, None) if pre is None else (frozen(pre["t"]), frozen(pre["y"]))
            if t_pre is not None and not (t_pre.ndim == y_pre.ndim == 1 and t_pre.size == y_pre.size  # type: ignore[union-attr]
                                          and np.all(np.isfinite(t_pre)) and np.all(np.isfinite(y_pre))):
                raise ValueError("pre: t and y must be finite 1-D arrays of one length")
            support = t.size if knots is None else knots.size - 1
            if not (t.ndim == y.ndim == c.ndim == 1 and t.size == y.size > 0 and c.size == support):
                raise ValueError("t and y must be 1-D arrays of one length, c one entry per sample (or per knot)")
            if not all(np.all(np.isfinite(a)) for a in (t, y, c) + (() if knots is None else (knots,))):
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
            per_order = tuple(dict(o) for o in d["per_order"])
            if not all(isinstance(o.get("order"), int) and not isinstance(o["order"], bool) for o in per_order):
                raise ValueError("each per_order entry needs an integer order")
            noise = dict(d["noise"]) if ver >= 2 else {"model": "white", "tau_ou": 0.0, "ell": 0.0}
            if noise["model"] not in v.NOISE_MODELS[1:]:
                raise ValueError(f"noise model must be one of {v.NOISE_MODELS[1:]}, got {noise['model']!r}")
            tau_ou, ell = float(noise["tau_ou"]), float(noise["ell"])
            heavy = v.heavy_tailed(noise["model"])
            nu = float(noise["nu"]) if heavy else 0.0
            weights = frozen(noise["weights"]) if heavy else None
            if weights is not None and not (weights.shape == t.shape and np.all(np.isfinite(weights)) and np.all(weights > 0)
                                            and math.isfinite(nu) and nu > 2):
                raise ValueError("Student-t noise needs nu > 2 and one positive, finite weight per sample")
            ou = v.has_ou(noise["model"])
            if ou and not (math.isfinite(tau_ou) and tau_ou > 0 and math.isfinite(ell) and ell > 0):
                raise ValueError("the OU noise term needs a positive, finite variance and correlation time")
            kern = dict(d["kernel"]) if ver >= 4 else {"family": "ss", "ratio": 0.0}
            family, ratio = kern["family"], float(kern["ratio"])
            if family not in ("ss", "dc"):
                raise ValueError(f"kernel family must be 'ss' or 'dc', got {family!r}")
            if family == "dc" and not (math.isfinite(ratio) and ratio >= 0):
                raise ValueError("the dc kernel needs a finite gamma / beta >= 0")
            free = None
            if ver >= 6 and "initial_state" in d:
                free = cls.from_dict(dict(d["initial_state"])["response"])
                if knots is None or free.knots is None or not isinstance(free.input, Step) or free.initial_response:
                    raise ValueError("an initial response needs a lag-grid model and a lag-grid step channel")
            model = cls(
                order=order,
                input=input_from_dict(d["input"]),
                method=str(d["method"]),
                beta_bounds=tuple(map(float, d["beta_bounds"])),  # type: ignore[arg-type]
                r_bounds=tuple(map(float, d["r_bounds"])),  # type: ignore[arg-type]
                converged=bool(d["converged"]),
                at_bound={str(k): bool(x) for k, x in dict(d["at_bound"]).items()},
                per_order=per_order,
                t=t,
                y=y,
                c=c,
                knots=knots,
                t_pre=t_pre,
                y_pre=y_pre,
                noise=str(noise["model"]),
                tau_ou=tau_ou if ou else 0.0,
                ell=ell if ou else 0.0,
                nu=nu,
                weights=weights,
                baseline_std=_baseline_std_of(d, ver),
                kernel=family,
                ratio=ratio if family == "dc" else 0.0,
                initial_response=free,
                **scalars,
            )
            if free is not None:
                from .joint import from_channels, joined

                joined(from_channels(t, [model.input, free.input], [model, free]), [model, free])
            return model

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model as JSON (atomically: an existing file is replaced only on success)."""
        write_json(path, self.to_dict())

    # -- display ---------------------------------------------------------------------------

    def plot(
        self, t: Any = None, y: Any = None, *, units: tuple[str, ...] = ("s", ""), input: Input | None = None
    ) -> "Figure":
        """Data and fit, residuals, impulse response, exact Bode magnitude; returns the Figure.

        ``t``, ``y``: the record to show (default: the identification record); ``input``: the input
        that produced ``y``, which the model predicts with (default: the identification input; on
        other times than the identification record's, an :class:`ctkrs.InputWarning` names the
        input used, since a validation record usually has its own)."""
        from .plotting import model_figure

        if input is None and t is not None:
            known = self.t if self.t_pre is None else np.concatenate([self.t_pre, self.t])
            shown = np.sort(v.array1("t", t))
            if not np.array_equal(shown, np.sort(known)):
                from .diagnostics import warn_default_input

                warn_default_input(self.input)
        return model_figure(self, t, y, units=units, input=None if input is None else v.as_input(input))

    def _fit_text(self) -> str:
        """FIT for display: a summary never fails, an undefined FIT says why (issue 17 B)."""
        try:
            return f"{self.fit_percent:.2f} %"
        except InputError as e:
            return f"n/a ({e})"

    def _dc_band_text(self) -> str:
        """" +- 2 std (posterior)" for the summary, or why there is none (a summary never fails)."""
        try:
            sd = self.dc_gain_std
        except CtkrsError as e:
            return f" (no band: {e})"
        note = "" if self.baseline_std is not None else "; without the baseline's error, unknown in this older file"
        return f" +- {2 * sd:.2g} (2 std, posterior{note})"

    def report(self) -> "ModelReport":
        """The model's figures as a typed, frozen record (:class:`ctkrs.report.ModelReport`, ``.to_dict()``):
        FIT over the whole record (MATLAB compare) and MSE over the same samples, the noise std,
        -log marginal likelihood, the per-order search table and the bound flags, the DC gain and
        the dead time. The dead time is the first lag after the input start where the estimated
        response to the input's largest change (A s(lag), or w g(lag) for an impulse) leaves the
        band +-2 posterior std of itself (``step_response(std=True)``; for a model without bands, a
        MISO channel, +-2 x the output noise std sqrt(tau + tau_ou)), the crossing interpolated
        between 4000 even lags over the record; None when it never leaves
        (:func:`ctkrs.report.dead_time`). ``dead_time_noise`` is the lag where it leaves +-2 x the
        output noise std (visible above the noise): the posterior band is left at once when the
        estimate's g(0) is significantly nonzero (TCLab: 0 s, against 5.85 s above the noise)."""
        from .report import model_report

        return model_report(self)

    def summary(self) -> str:
        """A short human-readable description (never raises): :meth:`report` as text."""
        return self.report().text()

    def frd(self, omega: Any) -> "control.FrequencyResponseData":
        """The exact frequency response (eq. 19, :meth:`frequency_response`) at ``omega`` [rad per
        time unit] as a python-control ``FrequencyResponseData``."""
        import control

        w = v.array1("omega", omega)
        if np.any(w < 0):
            raise InputError("omega must be non-negative frequencies in rad per time unit")
        return control.frd(self.frequency_response(w), w)

    def __repr__(self) -> str:
        return (
            f"KernelModel(order={self.order}, lam={self.lam:.6g}, beta={self.beta:.6g}, tau={self.tau:.6g}, "
            f"n_samples={self.n_samples}, dc_gain={self.dc_gain:.6g})"
        )


register(None, KernelModel.from_dict)  # ctkrs.load's reader of a file without a kind


def _time_response(t: np.ndarray, y: np.ndarray, u: Input) -> "control.TimeResponseData":
    """A python-control TimeResponseData of output ``y`` at ``t`` driven by ``u`` (its values at
    ``t``; none for an impulse)."""
    import control

    if isinstance(u, Step):
        uv: np.ndarray | None = np.where(t >= u.time, u.amplitude, 0.0)
    elif isinstance(u, Impulse):
        uv = None
    else:
        uv = np.asarray(u(t), dtype=float)
    return control.TimeResponseData(t, y, inputs=uv, issiso=True, sysname="ctkrs", plot_inputs=uv is not None)


def _baseline_std_of(d: Mapping[str, Any], ver: int) -> float | None:
    """The saved baseline std (format 3 on); None (unknown) for older files."""
    if ver < 3:
        return None
    x = float(d["baseline_std"])
    if not (math.isfinite(x) and x >= 0):
        raise ValueError(f"baseline_std must be finite and >= 0, got {x!r}")
    return x
