"""Type stubs of the Rust extension ``ctkrs._core`` (rust/python/api.rs, rust/python/types.rs).

The extension is the numerical core behind :mod:`ctkrs`; its functions take
validated arguments from the Python layer (``ctkrs._validate``): float64
numpy arrays (not lists) and inputs as their ``(kind, times, weights)``
components (``Input.components()``: kind ``"step"``, superposed steps of eq. 16
of heights ``weights`` at ``times``, or ``"impulse"``). Results come back as
frozen classes: :class:`Fit` (with its :class:`OrderFit` and :class:`AtBound`)
and the :class:`CoreModel` that computes every response. Errors are raised as
the :mod:`ctkrs.errors` classes, a panic as ``InternalError``.
tests/test_stubs.py keeps this file in step with the built module (names,
parameters, defaults, constants, class members).
"""

from typing import Final, Literal, NoReturn, Sequence, final

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "cross_kernel",
    "neg_log_likelihood",
    "profiled_cost",
    "resolved_method",
    "fit",
    "fit_miso",
    "kernel_weights",
    "outlier_threshold",
    "rest_mean_variance",
    "binned_correlation",
    "noise_innovations",
    "penalised_cost",
    "_raise_error",
    "AtBound",
    "OrderFit",
    "Fit",
    "CoreModel",
    "NoiseTerms",
    "ResidualSeries",
    "PosteriorCovariance",
    "MisoPosterior",
    "MisoChannel",
    "MisoFit",
    "MISO_MAX_INPUTS",
    "L1_MAX_SAMPLES",
    "DENSE_MAX_SAMPLES",
    "AUTO_DENSE_BELOW",
    "MAX_ORDER",
    "OUTLIER_WEIGHT",
    "__version__",
]

_F64 = NDArray[np.float64]
#: ``(kind, times, weights)``: kind "step" (steps of height weights[k] at times[k]) or "impulse".
_InputSpec = tuple[Literal["step", "impulse"], Sequence[float], Sequence[float]]
#: The likelihood paths (``"auto"`` picks one for the record).
_Method = Literal["auto", "dense", "structured", "grid"]
#: The noise models: white (paper eq. 2), white plus an OU term, their Student-t versions, or the best by BIC.
_Noise = Literal["white", "ou", "student", "ou+student", "auto"]
_Fitted = Literal["white", "ou", "student", "ou+student"]
#: The kernel families (docs/method.md section 13): the stable spline, the DC kernel, or the better by BIC.
_Kernel = Literal["ss", "dc"]
_KernelChoice = Literal["ss", "dc", "auto"]

__version__: Final[str]
"""Version of the compiled core (the crate version)."""

L1_MAX_SAMPLES: Final[int]
"""Most samples :meth:`CoreModel.least_l1` accepts (it is dense: an LP in 2n variables, section 3.4)."""

DENSE_MAX_SAMPLES: Final[int]
"""Most samples the dense (faer Cholesky) likelihood path accepts."""

AUTO_DENSE_BELOW: Final[int]
"""``method="auto"`` takes the dense path below this many samples, the structured one from it on."""

MAX_ORDER: Final[int]
"""Largest stable-spline kernel order q accepted (eq. 10)."""

OUTLIER_WEIGHT: Final[float]
"""A Student-t model's sample of weight below this is an outlier (docs/method.md section 14)."""

MISO_MAX_INPUTS: Final[int]
"""Most inputs :func:`fit_miso` accepts."""

def cross_kernel(
    t1: _F64, input1: _InputSpec, t2: _F64, input2: _InputSpec, order: int, lam: float, beta: float
) -> NDArray[np.float64]:
    """Cross kernel matrix lam * Cov(y1(t1_i), y2(t2_j)) of the outputs to two inputs (the o of
    eq. 6 with the stable-spline kernel of eq. 9); ``t2 = t1, input2 = input1`` gives O of eq. 5."""

def neg_log_likelihood(
    t: _F64, y: _F64, input: _InputSpec, order: int, lam: float, beta: float, tau: float, method: _Method
) -> float:
    """Negative log marginal likelihood y' (O + tau I)^-1 y + log det(O + tau I) (eq. 7), not profiled.
    ``method``: "dense", "structured" or "auto"."""

def resolved_method(t: _F64, y: _F64, input: _InputSpec, method: _Method) -> Literal["dense", "structured", "grid"]:
    """The likelihood path ``method`` takes on this record (``"auto"``: the one fit would choose)."""

def profiled_cost(
    t: _F64, y: _F64, input: _InputSpec, order: int, beta: float, r: float, method: _Method, offset: bool = False
) -> tuple[float, tuple[float, float]]:
    """The cost of eq. 7 with lambda profiled out, at (beta, r), r = rho / mean(diag O1), and its
    gradient in (ln beta, ln r); with ``offset``, a constant output offset integrated out (prior
    from the samples at or before the input start, flat without them; docs/method.md section 12)."""

def fit(
    t: _F64,
    y: _F64,
    input: _InputSpec,
    orders: Sequence[int],
    method: _Method,
    noise: _Noise = "white",
    beta_bounds: tuple[float, float] | None = None,
    r_bounds: tuple[float, float] | None = None,
    max_iter: int | None = None,
    grid_h0: float | None = None,
    grid_uniform: int | None = None,
    grid_ratio: float | None = None,
    grid_horizon: float | None = None,
    grid_knots: Sequence[float] | None = None,
    offset: bool = False,
    kernel: _KernelChoice = "ss",
) -> Fit:
    """Hyperparameter search (eq. 7 minimised over beta and tau/lambda for each kernel order q of
    eqs. 9-10, or for the DC kernel over beta and gamma / beta; "auto" takes the best by the cost with
    ln n per extra hyperparameter, docs/method.md section 13) and the coefficients c* = (O + tau I)^-1 y
    solving eq. 5."""

def fit_miso(
    t: _F64,
    y: _F64,
    inputs: Sequence[_InputSpec],
    orders: Sequence[int],
    beta_bounds: Sequence[tuple[float, float]] | None = None,
    r_bounds: tuple[float, float] | None = None,
    scale_bounds: tuple[float, float] | None = None,
    max_iter: int | None = None,
    grid_h0: float | None = None,
    grid_uniform: int | None = None,
    grid_ratio: float | None = None,
    grid_horizon: float | None = None,
    grid_knots: Sequence[float] | None = None,
    offset: bool = False,
    start: float | None = None,
    noise: Literal["white", "ou", "auto"] = "white",
    free_response: bool = False,
) -> MisoFit:
    """Several step inputs at once (MISO) on the lag grid: per input (beta_i, prior scale), one
    shared kernel order and the noise (white, or white plus the OU term; "auto" keeps it by BIC),
    by the marginal likelihood (eq. 7, lambda profiled out).
    ``beta_bounds``: one pair for all inputs or one per input (default: each input's own record).
    ``start``: the record holds the samples after it (default: after the earliest input start).
    ``free_response``: the last input is the free-response channel of a record not at rest (one step
    between the first two samples), on its own coarser lag grid (docs/method.md section 15)."""

def noise_innovations(t: _F64, x: _F64, tau: float, tau_ou: float, ell: float, weights: _F64 | None = None) -> _F64:
    """L^-1 x at ascending times ``t`` with L L' the noise covariance (white ``tau``, ``tau / w_i``
    with Student-t ``weights``, plus the OU term ``tau_ou``, ``ell``; ``tau_ou`` = 0 for none):
    i.i.d. N(0, 1) when x is that noise."""

def rest_mean_variance(t: _F64, tau: float, tau_ou: float, ell: float) -> float:
    """Variance of the mean of samples at times ``t`` under white noise ``tau`` plus the OU term
    (``tau_ou``, correlation time ``ell``; ``tau_ou`` = 0 for none): the prior of the estimated
    offset and the error of the "rest" baseline (docs/method.md section 12)."""

def binned_correlation(
    t: _F64, a: _F64, b: _F64, spacing: float, lags: Sequence[int]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sums of a_i b_j and pair counts over the pairs of sorted times t whose difference, over
    ``spacing`` and rounded half to even, is each of ``lags`` (docs/method.md section 9)."""

def penalised_cost(noise: str, n: int, cost: float) -> float:
    """``cost`` plus ln ``n`` per hyperparameter of ``noise`` beyond white noise (OU 2, Student-t 1):
    what noise="auto" compares (docs/method.md section 14.4)."""

def outlier_threshold(n: int) -> float:
    """The squared leave-one-out z beyond which one of ``n`` Gaussian samples is a glitch at the 1 %
    Bonferroni level (the screen of noise="auto", docs/method.md 14.4)."""
    ...

def kernel_weights(order: int) -> list[float]:
    """gam_h, h = 0..q-1, of the stable-spline kernel of order q (eq. 10, sign (-1)^(q+h-1))."""

def _raise_error(variant: str) -> NoReturn:
    """Raise the Python exception mapped to a core error variant (for the error-mapping test)."""

@final
class AtBound:
    """Which search bounds the optimum of one kernel order touches."""

    @property
    def beta_lower(self) -> bool: ...
    @property
    def beta_upper(self) -> bool: ...
    @property
    def r_lower(self) -> bool: ...
    @property
    def r_upper(self) -> bool: ...
    @property
    def r_ou_lower(self) -> bool: ...
    @property
    def r_ou_upper(self) -> bool: ...
    @property
    def ell_lower(self) -> bool: ...
    @property
    def ell_upper(self) -> bool: ...
    @property
    def ratio_lower(self) -> bool:
        """gamma / beta of the DC kernel on its lower bound (False for the stable spline)."""
    @property
    def ratio_upper(self) -> bool: ...

@final
class OrderFit:
    """The optimum of the profiled likelihood for one kernel order q (or the DC kernel)."""

    @property
    def kernel(self) -> _Kernel: ...
    @property
    def order(self) -> int: ...
    @property
    def beta(self) -> float: ...
    @property
    def ratio(self) -> float:
        """gamma / beta of the DC kernel (0 for the stable spline)."""
    @property
    def r(self) -> float:
        """r = rho / mean(diag O1) at the optimum (the scale-free noise ratio)."""
    @property
    def noise(self) -> _Fitted: ...
    @property
    def r_ou(self) -> float:
        """rho_ou / mean(diag O1) at the optimum (0 for white noise)."""
    @property
    def ell(self) -> float:
        """OU correlation time (0 for white noise)."""
    @property
    def neg_log_likelihood(self) -> float: ...
    @property
    def converged(self) -> bool: ...
    @property
    def iterations(self) -> int: ...
    @property
    def evaluations(self) -> int: ...
    @property
    def grad_norm(self) -> float: ...
    @property
    def at_bound(self) -> AtBound: ...

@final
class Fit:
    """The identified hyperparameters of the best order, the search per order, the samples used
    (sorted, after the input starts, baseline removed) and the model they define."""

    @property
    def kernel(self) -> _Kernel: ...
    @property
    def order(self) -> int: ...
    @property
    def lam(self) -> float: ...
    @property
    def beta(self) -> float: ...
    @property
    def ratio(self) -> float:
        """gamma / beta of the DC kernel (0 for the stable spline)."""
    @property
    def tau(self) -> float: ...
    @property
    def rho(self) -> float: ...
    @property
    def neg_log_likelihood(self) -> float: ...
    @property
    def beta_bounds(self) -> tuple[float, float]: ...
    @property
    def r_bounds(self) -> tuple[float, float]: ...
    @property
    def method(self) -> Literal["dense", "structured", "grid"]: ...
    @property
    def knots(self) -> _F64 | None:
        """The lag grid k_0 = 0 < ... < k_p of method "grid" (None on the other paths)."""
    @property
    def noise(self) -> _Fitted: ...
    @property
    def tau_ou(self) -> float: ...
    @property
    def ell(self) -> float: ...
    @property
    def neg_log_likelihood_white(self) -> float:
        """The best white-noise cost over the orders (what noise="auto" compares against)."""
    @property
    def nu(self) -> float:
        """Degrees of freedom of Student-t white noise (0 for Gaussian noise)."""
    @property
    def weights(self) -> _F64 | None:
        """The Student-t weights w_i at ``t`` (noise variance tau / w_i), None for Gaussian noise."""
    @property
    def offset(self) -> float:
        """The estimated offset's posterior mean (units of y; ``y`` is less it), 0 when not estimated."""
    @property
    def offset_std(self) -> float:
        """Its posterior std (units of y), 0 when not estimated."""
    @property
    def per_order(self) -> list[OrderFit]: ...
    @property
    def best(self) -> OrderFit: ...
    @property
    def t(self) -> _F64: ...
    @property
    def y(self) -> _F64: ...
    @property
    def c(self) -> _F64: ...
    @property
    def model(self) -> CoreModel: ...

@final
class CoreModel:
    """An identified model (rust/identified.rs): the kernel and its hyperparameters, the support
    (sample times and input, or the lag grid), c of eq. 5 and, for a fit, its record and noise.
    Every response, band, residual and coefficient of :class:`ctkrs.KernelModel` is one of its
    methods, so no hyperparameter is passed twice."""

    def __new__(
        cls, t: _F64, c: _F64, input: _InputSpec, kernel: _Kernel, order: int, lam: float, theta: Sequence[float]
    ) -> CoreModel:
        """``theta``: ``[beta]`` for "ss" (of ``order``), ``[beta, gamma / beta]`` for "dc" (order 1)."""
    @staticmethod
    def on_grid(
        knots: _F64, c: _F64, kernel: _Kernel, order: int, lam: float, theta: Sequence[float]
    ) -> CoreModel:
        """The model of a lag-grid fit: knots k_0 = 0 < ... < k_p and c of k_1..k_p."""
    def with_record(
        self, t: _F64, y: _F64, input: _InputSpec, method: Literal["dense", "structured", "grid"], noise: NoiseTerms,
        weights: _F64 | None = None,
    ) -> CoreModel:
        """This model with the record it was identified on (y after the input start, baseline
        removed), its path and its noise: what the bands, residuals and least-L1 coefficients need."""
    def with_coefficients(self, c: _F64) -> CoreModel:
        """The same model (support, record) with coefficients ``c``."""
    def posterior(self) -> PosteriorCovariance:
        """Sigma of the record, factored once on the model's path."""
    def residuals(self) -> ResidualSeries:
        """The leave-one-out residuals and the innovations on the record (method.md section 9), in
        the order of the sorted samples after the input starts; not on the lag grid."""
    def least_l1(self) -> tuple[NDArray[np.float64], int, float, str]:
        """Least-L1 coefficients (section 3.4, eqs. 22-24): min ||c||_1 subject to
        O (O + tau I) c = O y, by a complete orthogonal decomposition and an LP (clarabel).
        Returns ``(c, rank, constraint_residual, solver_status)``; at most :data:`L1_MAX_SAMPLES` samples."""
    @property
    def has_record(self) -> bool:
        """Whether the model carries its record (a fit's does; a several-input channel's does not)."""
    @property
    def kernel(self) -> _Kernel: ...
    @property
    def order(self) -> int: ...
    @property
    def lam(self) -> float: ...
    @property
    def beta(self) -> float: ...
    @property
    def ratio(self) -> float:
        """gamma / beta of the DC kernel (0 for the stable spline)."""
    def predict(self, at: _F64, input: _InputSpec) -> _F64:
        """Posterior-mean output at times ``at`` for ``input``: the convolution of the estimate of
        eq. 4 with that input, O(at, t) c."""
    def impulse_response(self, at: _F64) -> _F64:
        """The estimated impulse response g_hat(t) of eq. 4a at times ``at``."""
    def step_response(self, at: _F64) -> _F64:
        """The response to a unit step at t = 0."""
    def frequency_response(self, omega: _F64) -> NDArray[np.complex128]:
        """The exact transfer function G_hat(j omega) of eq. 19 (Proposition 3), omega in rad per
        time unit, without rational approximation."""
    def dc_gain(self) -> float:
        """G_hat(0) of eq. 19: the steady-state output change per unit input change."""
    def tail(self) -> tuple[_F64, _F64, float]:
        """(coef, rate, lag) with g_hat(tau) = sum_h coef_h exp(-rate_h (tau - lag)) from the largest
        lag on (referred to it, the coefficients stay finite for every kernel)."""

@final
class NoiseTerms:
    """Sigma's noise as a value, in the units of y^2: white ``tau`` (paper eq. 2), plus the OU
    term of variance ``tau_ou`` and correlation time ``ell`` when both are given."""

    def __new__(cls, tau: float, tau_ou: float | None = None, ell: float | None = None) -> NoiseTerms: ...
    @property
    def kind(self) -> Literal["white", "ou"]: ...
    @property
    def tau(self) -> float: ...
    @property
    def tau_ou(self) -> float:
        """0 for white noise."""
    @property
    def ell(self) -> float:
        """0 for white noise."""

@final
class PosteriorCovariance:
    """Sigma of an identified model's record, factored once on its path (dense Cholesky, the
    structured sweep's L D L', or the lag grid's (p + 1)-square algebra): every posterior band
    is a query against it, conditioned on the identified hyperparameters (method.md section 11).
    Only a model gives one (:meth:`CoreModel.posterior`)."""

    def output_variance(self, at: _F64, input: _InputSpec) -> _F64:
        """Posterior variances of the outputs for ``input`` at ``at`` (an impulse at 0 gives g,
        a unit step at 0 the step response)."""
    def predict_variance(self, at: _F64, input: _InputSpec) -> _F64:
        """Posterior variances of predicted outputs as the likelihood models them (on the lag
        grid, the step response interpolated on the knots)."""
    def output_covariance(self, at: _F64, input: _InputSpec) -> NDArray[np.float64]:
        """The full posterior covariance of the outputs at ``at``, len(at) square."""
    def frequency_covariance(self, omega: _F64) -> NDArray[np.float64]:
        """Posterior covariance of (Re G(j omega), Im G(j omega)), shape (len(omega), 2, 2)."""
    def offset_weights(self) -> _F64:
        """Sigma1^-1 1 at lam = 1 (knot weights on the grid): the estimator's response to a
        constant offset of the data, which carries the baseline's error."""

@final
class MisoPosterior:
    """The joint posterior of a several-input model on its stacked lag grid: channel ``i``'s bands
    carry every channel's uncertainty (method.md section 11)."""

    def __new__(
        cls,
        t: _F64,
        inputs: Sequence[_InputSpec],
        order: int,
        lams: Sequence[float],
        betas: Sequence[float],
        tau: float,
        knots: Sequence[_F64],
        tau_ou: float = 0.0,
        ell: float = 0.0,
    ) -> MisoPosterior: ...
    def output_variance(self, i: int, at: _F64, input: _InputSpec) -> _F64:
        """Posterior variances of channel ``i``'s outputs (g or S of the channel)."""
    def predict_variance(self, i: int, at: _F64, input: _InputSpec) -> _F64:
        """Posterior variances of channel ``i``'s part of the output for ``input``."""
    def predict_variance_all(self, at: _F64, inputs: Sequence[_InputSpec]) -> _F64:
        """Posterior variances of the whole predicted output, one input per channel."""
    def output_covariance(self, i: int, at: _F64, input: _InputSpec) -> NDArray[np.float64]:
        """The full posterior covariance of channel ``i``'s outputs at ``at``."""
    def frequency_covariance(self, i: int, omega: _F64) -> NDArray[np.float64]:
        """Covariance of (Re, Im) of channel ``i``'s G(j omega), shape (len(omega), 2, 2)."""
    def offset_weights(self, i: int) -> _F64:
        """lam_i A_i' Sigma^-1 1: channel ``i``'s knot weights for a record of ones."""

@final
class ResidualSeries:
    """A model's residuals on its record (sorted sample order)."""

    @property
    def loo(self) -> _F64:
        """Leave-one-out residuals e_i = [Sigma^-1 y]_i / [Sigma^-1]_ii."""
    @property
    def innovations(self) -> _F64:
        """L^-1 y with Sigma = lam L L'; divided by sqrt(lam) they are i.i.d. N(0, 1) under the model."""

@final
class MisoChannel:
    """One input's channel of a :class:`MisoFit`: g_hat_i(t) = lam sum_j c_j K1(t, k_j) on its lag grid."""

    @property
    def beta(self) -> float: ...
    @property
    def lam(self) -> float:
        """The channel's prior scale (the fit's lambda times its scale)."""
    @property
    def scale(self) -> float:
        """The channel's prior output variance relative to the first channel's."""
    @property
    def beta_bounds(self) -> tuple[float, float]: ...
    @property
    def scale_lower(self) -> bool: ...
    @property
    def scale_upper(self) -> bool: ...
    @property
    def per_order(self) -> list[OrderFit]:
        """The search of each order as this channel sees it (its beta, the shared r and cost)."""
    @property
    def best(self) -> OrderFit: ...
    @property
    def knots(self) -> _F64: ...
    @property
    def c(self) -> _F64: ...
    @property
    def model(self) -> CoreModel: ...

@final
class MisoFit:
    """A MISO fit: the shared order, scale and noise, and one :class:`MisoChannel` per input."""

    @property
    def order(self) -> int: ...
    @property
    def lam(self) -> float: ...
    @property
    def tau(self) -> float: ...
    @property
    def noise(self) -> Literal["white", "ou"]: ...
    @property
    def tau_ou(self) -> float: ...
    @property
    def ell(self) -> float: ...
    @property
    def rho(self) -> float: ...
    @property
    def r(self) -> float: ...
    @property
    def neg_log_likelihood(self) -> float: ...
    @property
    def r_bounds(self) -> tuple[float, float]: ...
    @property
    def scale_bounds(self) -> tuple[float, float]: ...
    @property
    def offset(self) -> float:
        """The estimated offset's posterior mean (units of y; ``y`` is less it), 0 when not estimated."""
    @property
    def offset_std(self) -> float:
        """Its posterior std (units of y), 0 when not estimated."""
    @property
    def t(self) -> _F64: ...
    @property
    def y(self) -> _F64: ...
    @property
    def channels(self) -> list[MisoChannel]: ...
    def posterior(self) -> MisoPosterior:
        """The joint posterior of all channels at this fit's hyperparameters, noise and lag grids."""
