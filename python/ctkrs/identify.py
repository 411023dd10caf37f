"""Identification: validation, baseline, and the Rust core's hyperparameter search.

The cost is the negative log marginal likelihood (paper eq. 7) with the scale
lam profiled out (method.md section 3); (beta, tau/lam) are optimised on a log
scale for each kernel order q in ``orders`` and the order with the lowest cost
is kept.
"""

from __future__ import annotations

import warnings
from contextlib import nullcontext
from typing import TYPE_CHECKING, Any, Iterable, Literal, Sequence

import numpy as np

from . import _core
from . import _validate as v
from . import initial
from ._progress import Stages
from .diagnostics import bound_hits, warn_assumed_input, warn_input_before_record, warn_noise, warn_offset_far_from_rest, warn_outliers, warn_search
from .errors import InitialStateWarning, InputError
from .inputs import Input, Sampled, Step
from .metrics import fit_index
from .model import KernelModel

if TYPE_CHECKING:
    from .miso import MisoModel

__all__ = ["identify", "neg_log_likelihood", "fit_index"]

#: The kernel orders :func:`identify` tries by default.
DEFAULT_ORDERS = (1, 2, 3)
#: identify's default input (docs/interface.md), one object, so that identify tells it from a Step() passed
_ASSUMED_INPUT = Step()


def neg_log_likelihood(
    t: Any, y: Any, input: Input, *, order: int, lam: float, beta: float, tau: float, method: str = "auto"
) -> float:
    """Negative log marginal likelihood l = y' Sigma^-1 y + log det Sigma (eq. 7), Sigma = O + tau I.

    ``y`` is used as given (no baseline removal); samples at or before the
    input start are dropped, as in :func:`identify`.
    """
    t, y = v.samples(t, y)
    return float(
        _core.neg_log_likelihood(
            t,
            y,
            v.input_spec(v.as_input(input)),
            int(v.orders([order])[0]),
            v.positive("lam", lam),
            v.positive("beta", beta),
            v.positive("tau", tau),
            v.method(method),
        )
    )


def identify(
    t: Any,
    y: Any,
    input: "Input | Sequence[Input]" = _ASSUMED_INPUT,
    *,
    orders: Iterable[int] = DEFAULT_ORDERS,
    baseline: Literal["auto", "rest"] | float | None = "auto",
    method: Literal["auto", "dense", "structured", "grid"] = "auto",
    noise: Literal["auto", "white", "ou", "student", "ou+student"] = "auto",
    kernel: Literal["ss", "dc", "auto"] = "ss",
    initial_state: Literal["auto", "rest", "estimate"] = "auto",
    progress: "bool | Stages" = False,
    beta_bounds: Sequence[float] | None = None,
    r_bounds: Sequence[float] | None = None,
    max_iter: int | None = None,
    lag_grid: Any = None,
) -> "KernelModel | MisoModel":
    """Identify a continuous-time model from one record (paper sections 2-3).

    Parameters
    ----------
    t, y : 1-D array-likes of equal length; any sampling (non-uniform,
        unsorted, repeated times), sorted internally.
    input : :class:`Step`, :class:`Impulse`, :class:`PiecewiseConstant` or :class:`Sampled`; a list
        of Step, PiecewiseConstant or Sampled inputs identifies one channel per input (MISO, on the
        lag grid, white or white plus OU noise) and returns a :class:`ctkrs.miso.MisoModel`
        (``progress`` is ignored).
        Not given: a unit step at t = 0, with an :class:`AssumedInputWarning` that says so (pass
        ``input=Step(time, amplitude)`` to silence it).
    orders : kernel orders q to try; the one with the best marginal likelihood wins.
    baseline : ``"auto"`` (a constant output offset estimated with g in the likelihood: its prior
        is the mean of the samples at or before the input start, flat when there are none;
        docs/method.md section 12), ``"rest"`` (that mean, else y at the input time, taken as
        exact), a number, or None (0).
    method : ``"dense"`` (faer Cholesky, O(n^3)), ``"structured"`` (O(n) sweep, a single step or
        impulse), ``"grid"`` (the step response on a lag grid: one O(n p) pass over the record, then
        O(p^3) per evaluation whatever n; piecewise-constant and sampled inputs, docs/method.md
        section 10) or ``"auto"`` (by measured cost).
    noise : ``"white"`` (paper eq. 2), ``"ou"`` (white plus an exponential, Ornstein-Uhlenbeck,
        term: Sigma = O + tau I + tau_ou exp(-|t_i - t_j| / ell); on the lag grid fitted as the
        several-input case with one channel, docs/method.md section 10) or ``"auto"``: the OU term is
        kept when it improves the marginal likelihood by more than BIC asks for two extra
        hyperparameters, -2 log L lower by more than 2 ln n (docs/method.md section 9; on the lag
        grid one input keeps white noise);
        ``"student"`` and ``"ou+student"``: the same with Student-t white noise, robust to glitches
        (each sample's variance tau / w_i by reweighting, nu chosen by the likelihood;
        ``model.outliers``). ``"auto"`` tries them when a Gaussian fit leaves a sample beyond the
        1 % Bonferroni level and keeps them when -2 log L is lower by more than ln n per extra
        hyperparameter (docs/method.md section 14). On the lag grid (one input) "student" only, with
        its statistics weighted (section 14.7); several inputs have Gaussian noise.
    kernel : the prior on g: ``"ss"``, the stable spline of each order in ``orders`` (paper eq.
        10), ``"dc"``, the diagonal/correlated kernel exp(-beta (t + s) / 2) exp(-gamma |t - s|)
        (one more hyperparameter, gamma / beta; ``orders`` does not apply), or ``"auto"``: both,
        the better by the marginal likelihood less ln n per extra hyperparameter (docs/method.md
        section 13, where four records show why "ss" stays the default). One input only.
    initial_state : whether the record starts at rest. ``"rest"``: the system is at rest, at the
        input's level before its first change, until then (paper section 2). ``"estimate"``: the
        output also holds the free response to the unknown input before the first sample, estimated
        as the response of a second channel to a unit step between the first two samples, with its
        own stable-spline prior (``model.initial_response``; on the lag grid with white noise, so
        a Step, PiecewiseConstant or Sampled input that changes level within the record, method
        "auto" or "grid", noise "auto" or "white", kernel "ss"). ``"auto"`` (default): fit at rest,
        and when its residuals fail the whiteness test or beta sits on its lower bound (what an
        unmodelled transient does) and the arguments allow it, fit both on the same samples and keep
        the free response when -2 log L is lower by more than 2 ln n, with an
        :class:`InitialStateWarning` (docs/method.md section 15). One input only.
    progress : show a progress bar (stderr) over the whole call: the search for each kernel order, then
        the residual check (:func:`progress_stages`); it reaches 100 % when identify returns. A
        :class:`ctkrs._progress.Stages` declared with these stages first (and more after, as the CLI's
        rational model and figure) carries them on one bar. Warnings wait until the bar is closed.
    beta_bounds : search box for beta; default (2/span, 10/median spacing) of the record
        (README, "Choice of the beta bound").
    max_iter : quasi-Newton iterations per start (default 200).
    r_bounds : search box for r = (tau/lam) / scale, scale = mean diagonal of O at lam = 1 over 64 evenly spaced samples; default (1e-10, 1e2).
    lag_grid : the knots of method "grid" (docs/method.md section 10), None for the default from
        the record; a dict with any of ``h0`` (spacing near lag 0), ``uniform`` (intervals of width
        h0, default 64), ``ratio`` (growth of the spacing beyond them, default 1.04) and ``horizon``
        (L, default the record span; a list of at most 4 candidates: the marginal likelihood chooses),
        or ``{"knots": k}`` with explicit knots 0 = k_0 < ... < k_p = L.
        Implies method "grid" ("dense" and "structured" are refused); the model keeps the knots.

    Returns an immutable :class:`KernelModel`. Warns (:class:`BoundWarning`)
    when the optimum sits on a search bound, (:class:`ConvergenceWarning`)
    when the optimiser did not converge (both are recorded in the model), and
    (:class:`NoiseWarning`) when the residuals fail the whiteness test at 1 %
    (``model.residuals()``).
    """
    if isinstance(input, (list, tuple)):
        from .miso import identify_miso

        if kernel != "ss":
            raise InputError(f"kernel={kernel!r} takes one input; several inputs use the stable spline (kernel='ss')")
        if v.initial_state(initial_state) == "estimate":
            raise InputError("initial_state='estimate' takes one input; with several, add the free-response channel as "
                             "one more input, ctkrs.Step(time) with time between the first two samples")
        return identify_miso(t, y, input, orders=orders, baseline=baseline, method=method, noise=noise,
                             beta_bounds=beta_bounds, r_bounds=r_bounds, max_iter=max_iter, lag_grid=lag_grid)
    t, y = v.samples(t, y)
    u = v.as_input(input)
    if isinstance(u, Sampled):
        u.check_covers(t)
    v.check_memory(t.size, len(u.components()[1]))
    qs = v.orders(orders)
    grid = v.lag_grid(lag_grid)
    meth = v.grid_method(v.method(method), grid)
    noise_model = v.noise(noise)
    istate = v.initial_state(initial_state)
    base = v.baseline(t, y, u.start, baseline)
    warn_input_before_record(u.start, t, baseline, base)
    kw: dict[str, Any] = dict(grid)
    for name, b in (("beta_bounds", beta_bounds), ("r_bounds", r_bounds)):
        if b is not None:
            kw[name] = v.bounds(name, b)
    if max_iter is not None:
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 0:
            raise InputError(f"max_iter must be a non-negative integer, got {max_iter!r}")
        kw["max_iter"] = int(max_iter)
    spec = v.input_spec(u)
    kw["offset"] = v.estimates_offset(baseline)
    kw["kernel"] = kernel
    yb = y - base
    after = yb[t > u.start]
    if after.size and np.all(after == 0.0):
        raise InputError(
            f"y is constant, equal to the baseline ({base:g}), at every sample after the input starts: the record "
            "carries no response to identify (check the output column and the baseline)"
        )
    free_blocker = initial.blocker(t, u, method, noise_model, kernel, kw)
    if istate == "estimate" and free_blocker is not None:
        raise InputError(f"initial_state='estimate' cannot be used with {free_blocker}")
    if input is _ASSUMED_INPUT:  # after every check: an error in the arguments comes first
        warn_assumed_input()
    # fitted as the several-input case (one search for all orders: the bar moves by blocks)
    as_channels = istate == "estimate" or (
        noise_model == "ou" and kernel == "ss" and _core.resolved_method(t, yb, spec, meth) == "grid")
    at_rest = np.argsort(t, kind="stable")[np.sort(t, kind="stable") <= u.start]

    def search(q: list[int]) -> Any:
        return _by_horizon(lambda **k: _core.fit(t, yb, spec, q, meth, noise_model, **k), kw)

    def model_of(best: Any, per_order: Any) -> KernelModel:
        # the baseline's error (it enters every band): the estimated offset's posterior std for "auto"
        bstd = best.offset_std if kw["offset"] else v.baseline_std(
            t, u.start, baseline, best.tau, best.tau_ou if v.has_ou(best.noise) else 0.0, best.ell)
        if kw["offset"]:
            ou = (best.tau_ou, best.ell) if v.has_ou(best.noise) else (0.0, 0.0)
            warn_offset_far_from_rest(best.offset, v.baseline_std(t, u.start, "rest", best.tau, *ou),
                                      int(np.sum(t <= u.start)), u.start, stacklevel=3)
        b = base + best.offset
        pre = (t[at_rest], y[at_rest] - b)  # for the FIT over the whole record
        return KernelModel._from_fit(best, input=u, baseline=b, per_order=per_order, pre=pre, baseline_std=bstd)

    labels = progress_stages(qs)
    with nullcontext(progress) if isinstance(progress, Stages) else Stages(
            labels, desc="ctkrs identify", enabled=bool(progress)) as bar:
        if as_channels:
            with bar.stage(*labels[:-1]):
                if istate == "estimate":
                    model = _free_response_model(t, y, u, qs, baseline, kw)
                else:
                    ou = _ou_on_the_grid(t, y, u, qs, baseline, kw)
                    assert ou is not None, "noise='ou' fits the OU term"
                    model = ou
            with bar.stage(labels[-1]):
                _warn(model, noise_model)
            return model
        if bar.shown and kernel == "ss":
            # one search per order, so that the bar moves (the joint search runs the orders in parallel, silently;
            # DC has no order, and "auto" compares the families in one search)
            fits = []
            for q, label in zip(qs, labels):
                with bar.stage(label):
                    fits.append(search([q]))
            best, per_order = min(fits, key=lambda f: f.neg_log_likelihood), [f.per_order[0] for f in fits]
        else:
            with bar.stage(*labels[:-1]):
                best, per_order = search(qs), None
        with warnings.catch_warnings(record=True) as rest_warnings:
            # the at-rest model's own warnings (an offset far from the samples at rest) hold only if it is kept
            warnings.simplefilter("always")
            model = model_of(best, per_order)
        rest = model
        with bar.stage(labels[-1]):
            if noise_model == "auto" and _grid_white_only(model, kw) and not model.residuals().whiteness.white:
                model = _ou_by_bic(t, y, u, qs, baseline, kw, model)
            # the comparison is of white-noise fits: where the likelihood chose coloured noise, that is what
            # the residuals showed, and a free-response channel would take it up instead. Student-t noise
            # is compared too: the lag grid's screen flags the first samples of a record not at rest,
            # whose at-rest fit misses the transient (tests/test_initial_state.py)
            if istate == "auto" and free_blocker is None and model.noise in ("white", "student") and _transient_symptoms(model):
                model = _with_initial_state(t, y, u, qs, baseline, kw, model)
            if model is rest:
                for w in rest_warnings:
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
            _warn(model, noise_model)
    return model


def _free_response_model(t: np.ndarray, y: np.ndarray, u: Input, qs: list[int], baseline: Any,
                         kw: dict[str, Any]) -> KernelModel:
    """initial_state="estimate": the model with the free-response channel (python/ctkrs/initial.py),
    with a warning when its free response is not one the system makes."""
    f, b, bstd = initial.fit(t, y, u, qs, baseline, kw, free=True)
    model = initial.model(f, t, y, u, b, bstd)
    why = initial.implausible(model)
    if why is not None:
        warnings.warn(
            f"the estimated free response is not one the system makes: {why} rather than for the initial "
            "state (compare initial_state='rest'; a longer record settles it)",
            InitialStateWarning,
            stacklevel=3,
        )
    return model


def _ou_on_the_grid(t: np.ndarray, y: np.ndarray, u: Input, qs: list[int], baseline: Any,
                    kw: dict[str, Any], noise: str = "ou") -> KernelModel | None:
    """noise="ou" on the lag grid: the several-input search with this one channel, whose statistics
    the OU term's Kalman filter whitens (docs/method.md section 10.4; the single-input grid search
    has white noise only). With noise "auto" that search chooses by BIC: None when it keeps white."""
    from .miso import as_kernel_model, fit_as_channels

    if isinstance(kw.get("grid_horizon"), tuple):
        raise InputError("a list of lag-grid horizons with noise='ou': pass one horizon (the OU term on the lag grid "
                         "is fitted by the several-input search, which takes one)")
    f, b, bstd = fit_as_channels(t, y, [u], qs, baseline, kw, u.start, noise=noise)
    return as_kernel_model(f, t, y, [u], b, bstd, u.start) if f.noise == "ou" else None


def _grid_white_only(model: KernelModel, kw: dict[str, Any]) -> bool:
    """Whether ``model`` came from the single-input lag-grid search (white or Student-t noise: it has
    no OU term) and the several-input search, which has the OU term, can fit it: the stable
    spline, one horizon."""
    return model.method == "grid" and model.kernel == "ss" and not isinstance(kw.get("grid_horizon"), tuple)


def _ou_by_bic(t: np.ndarray, y: np.ndarray, u: Input, qs: list[int], baseline: Any, kw: dict[str, Any],
               fit: KernelModel) -> KernelModel:
    """noise="auto" for one input on the lag grid, when the white (or Student-t) fit's residuals are
    not white: the several-input search with this one channel under "auto", which keeps the OU term
    when BIC prefers it over white noise (docs/method.md 10.4, as for several inputs), and over the
    Student-t model by their penalised costs; its model then, else ``fit``. Records whose
    white fit passes the whiteness test pay nothing (benches/grid_auto_ou_table.py). An OU term whose
    correlation time sits on its upper bound (the record span) stands in for a drift or for the free
    response of a record not at rest, not for sensor noise: the white fit is kept then, and the
    initial state's check follows (measured: on the records not at rest of tests/test_initial_state.py
    the OU term otherwise takes the free response, with ell on that bound)."""
    with warnings.catch_warnings():
        # the comparison fit's own warnings: the returned model is warned about by the caller
        warnings.simplefilter("ignore")
        ou = _ou_on_the_grid(t, y, u, qs, baseline, kw, noise="auto")
    if ou is None or ou.at_bound.get("ell_upper"):
        return fit
    # a Student-t model (the single-input search's choice over white noise) against the OU model, on
    # the same samples with the penalty of each
    n = fit.t.size
    keep = _core.penalised_cost(fit.noise, n, fit.neg_log_likelihood) <= _core.penalised_cost(ou.noise, n, ou.neg_log_likelihood)
    return fit if fit.noise != "white" and keep else ou


def _transient_symptoms(model: KernelModel) -> bool:
    """What a record that does not start at rest does to an at-rest fit: the residuals fail the
    whiteness test (the unmodelled transient is not noise) or beta sits on its lower bound (the
    slowest dynamics stretched to absorb it)."""
    return bool(model.at_bound.get("beta_lower")) or not model.residuals().whiteness.white


def _with_initial_state(t: np.ndarray, y: np.ndarray, u: Input, qs: list[int], baseline: Any, kw: dict[str, Any],
                        rest: KernelModel) -> KernelModel:
    """initial_state="auto": the at-rest and free-response fits on the same samples (an evenly spaced
    subsample of initial.COMPARE_SAMPLES on longer records); the model with the free response, fitted
    on the whole record, when the likelihood prefers it (initial.prefers_estimate) and it is one the
    system can make (initial.implausible), else ``rest``."""
    step = initial.free_step(t)
    ts, ys = initial.subsample(t, y)
    with warnings.catch_warnings():
        # the comparison fits' own warnings (bounds, an offset far from the one sample at rest)
        # are not the returned model's: that model is warned about by the caller
        warnings.simplefilter("ignore")
        at_rest, _, _ = initial.fit(ts, ys, u, qs, baseline, kw, free=False, step=step)
        free, b, bstd = initial.fit(ts, ys, u, qs, baseline, kw, free=True, step=step)
        n = int(free.t.size)
        cost_rest, cost_free = float(at_rest.neg_log_likelihood), float(free.neg_log_likelihood)
        if not initial.prefers_estimate(n, cost_rest, cost_free):
            return rest
        if ts.size < t.size and initial.implausible(initial.model(free, ts, ys, u, b, bstd, step)) is not None:
            return rest
        if ts.size < t.size:
            free, b, bstd = initial.fit(t, y, u, qs, baseline, kw, free=True, step=step)
    model = initial.model(free, t, y, u, b, bstd, step)
    if initial.implausible(model) is not None:
        return rest
    scope = "" if ts.size == t.size else f" on {n} evenly spaced samples"
    warnings.warn(
        f"the record does not start at rest: the output holds a free response to the input before the first "
        f"sample, which was estimated (model.initial_response; -2 log L{scope} lower by {cost_rest - cost_free:.1f}, "
        f"more than 2 ln n = {2 * np.log(n):.1f}). Pass initial_state='rest' if the system was at rest, or "
        "'estimate' to always estimate it",
        InitialStateWarning,
        stacklevel=4,
    )
    return model


def progress_stages(orders: Iterable[int] = DEFAULT_ORDERS) -> list[str]:
    """The stages of one :func:`identify` call, as its progress bar names them: a search per kernel
    order, then the residual whiteness check behind :class:`NoiseWarning` (on the first call it
    also imports scipy.stats, about a second)."""
    return [f"search q = {q}" for q in v.orders(orders)] + ["residual check"]


def _by_horizon(fit: Any, kw: dict[str, Any]) -> Any:
    """``fit(**kw)``; with candidate horizons (lag_grid horizon a list), one fit per horizon and the
    one of lowest cost (eq. 7 on the same y, so the costs compare; docs/method.md section 10)."""
    hs = kw.get("grid_horizon")
    if not isinstance(hs, tuple):
        return fit(**kw)
    return min((fit(**{**kw, "grid_horizon": h}) for h in hs), key=lambda f: f.neg_log_likelihood)


def _warn(model: KernelModel, noise: str) -> None:
    hit = bound_hits(model.at_bound)
    warn_search(
        stuck=None if model.converged else f"order {model.order}",
        bound=(f"the optimum sits on the search bound ({', '.join(hit)}), beta = {model.beta:.4g} in "
               f"[{model.beta_bounds[0]:.4g}, {model.beta_bounds[1]:.4g}]") if hit else None,
        hits=hit,
        stacklevel=3,
    )
    res = model.residuals()
    if model.weights is None and model.knots is None:
        # z_i^2 = c_i e_i: the leave-one-out residual over its std, squared (docs/method.md 14.4)
        glitches = model.t[model.c * res.e > _core.outlier_threshold(model.n_samples)]
        if glitches.size:
            warn_outliers(glitches, auto=noise == "auto", stacklevel=3)
    white = res.whiteness
    if not white.white:
        warn_noise(f"the residuals are not white ({white.describe()})", ou=v.has_ou(model.noise),
                   auto_tries_ou=model.method != "grid" or model.kernel == "ss",
                   switches_at_samples=_switches_at_samples(model), stacklevel=3)


def _switches_at_samples(model: KernelModel) -> bool:
    """Whether the input changes level at least twice and only at sample times, as an input logged
    with the output and read as a zero-order hold does (a CSV column: ctkrs.csvlog)."""
    steps = getattr(model.input, "steps", None)
    if steps is None:
        return False
    times = np.array([s for s, _ in steps()], dtype=float)
    samples = model.t if model.t_pre is None else np.concatenate([model.t_pre, model.t])
    return times.size >= 2 and bool(np.isin(times, samples).all())
