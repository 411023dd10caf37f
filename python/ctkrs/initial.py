"""Records that do not start at rest (issue 23 item 2; docs/method.md section 15).

A log of a plant that is already running holds, besides the response to the logged input, the free
response x0(t) to the input before the first sample. ctkrs models it as a second channel: the
response to a unit step at t_s, midway between the first two samples, whose impulse response g0
has its own stable-spline prior (its own beta_0 and prior scale, by the marginal likelihood):

    y(t) = b + (g * u)(t) + x0(t) + e(t),     x0(t) = S0(t - t_s) = integral_0^(t - t_s) g0,

so x0 starts at 0 and settles, smoothly, at a constant (with the baseline b: the level the past
leaves behind). Both channels run through the several-input lag-grid search (white noise). "auto"
tries it only when the at-rest fit shows the symptoms of an unmodelled transient (residuals that
fail the whiteness test, or beta on its lower bound), and keeps it when -2 log L, on the same
samples, is lower by more than 2 ln n (BIC for its two hyperparameters) and the estimated free
response is one the system can make (:func:`implausible`: it decays within the record, at a rate
near g's).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from .errors import InputError
from .inputs import Impulse, Input, Step

if TYPE_CHECKING:
    from .model import KernelModel

__all__ = ["free_step", "blocker", "subsample", "fit", "prefers_estimate", "implausible", "model", "RATE_RATIO",
           "COMPARE_SAMPLES"]

#: The options a fit with the initial state takes: those of the lag-grid search with white noise.
_UNSUPPORTED = "the initial state is estimated on the lag grid with white noise and the stable spline"


def free_step(t: np.ndarray) -> Step:
    """The free-response channel's input: a unit step midway between the first two distinct sample
    times (the first sample fixes the baseline, the others see the free response)."""
    ts = np.unique(t)
    if ts.size < 2:
        raise InputError("the record has a single sample time: its initial state cannot be estimated")
    return Step(0.5 * (float(ts[0]) + float(ts[1])), 1.0)


def blocker(t: np.ndarray, u: Input, method: str, noise: str, kernel: str, kw: Mapping[str, Any]) -> str | None:
    """Why the initial state cannot be estimated for these arguments (None: it can)."""
    if isinstance(u, Impulse):
        return "an Impulse input: " + _UNSUPPORTED + " (Step, PiecewiseConstant or Sampled inputs)"
    if method not in ("auto", "grid") or noise not in ("auto", "white") or kernel != "ss":
        return f"method={method!r}, noise={noise!r}, kernel={kernel!r}: " + _UNSUPPORTED + \
            " (method 'grid' or 'auto', noise 'white' or 'auto', kernel 'ss')"
    if isinstance(kw.get("grid_horizon"), tuple):
        return "a list of lag-grid horizons: the initial state takes one horizon"
    if np.unique(t).size < 3:
        return "fewer than three distinct sample times"
    from .miso import _levels

    ts = free_step(t).time
    levels = _levels(u, t[t > ts])
    if levels.size == 0 or np.ptp(levels) == 0.0:
        return ("the input does not change level after the first sample: its response and the free response of "
                "the past are both a step response from the record's start, which the record cannot tell apart")
    return None


#: Above this many samples "auto" compares rest with the free channel on an evenly spaced subsample
#: of this size (the first two samples kept): at 10^6 the two lag-grid fits took 54 s and 32 s,
#: against 6.9 s for the at-rest fit (benches/initial_state_table.py --big).
COMPARE_SAMPLES = 20_000


def subsample(t: np.ndarray, y: np.ndarray, m: int | None = None) -> "tuple[np.ndarray, np.ndarray]":
    """(t, y) sorted by time, or an evenly spaced subsample of ``m`` (default COMPARE_SAMPLES) of them
    that keeps the first two."""
    m = COMPARE_SAMPLES if m is None else m
    order = np.argsort(t, kind="stable")
    if t.size > m:
        order = order[np.unique(np.r_[0, 1, np.linspace(0, t.size - 1, m).astype(np.int64)])]
    return t[order], y[order]


def fit(t: np.ndarray, y: np.ndarray, u: Input, qs: Sequence[int], baseline: Any, kw: Mapping[str, Any],
        *, free: bool, step: Step | None = None) -> "tuple[Any, float, float]":
    """The lag-grid fit on the samples after the free step (``step``, default :func:`free_step`) or the
    input start, if earlier, with the free-response channel (``free``) or at rest: (core fit, baseline,
    std of the baseline's error). Both use the same samples and baseline, so their costs compare."""
    from .miso import fit_as_channels

    step = free_step(t) if step is None else step
    return fit_as_channels(t, y, [u, step] if free else [u], qs, baseline, kw, min(step.time, u.start),
                           free_response=free)


def prefers_estimate(n: int, cost_rest: float, cost_free: float) -> bool:
    """Whether the likelihood prefers the free-response channel: -2 log L lower by more than BIC's
    ln n for each of its two hyperparameters (beta_0 and its prior scale)."""
    return cost_rest - cost_free > 2.0 * math.log(n)


#: The free response x0(t) = C exp(A t) x(0) is made of g's own modes, so its decay rate beta_0 and
#: g's beta should agree. Measured over 39 simulated records that do not start at rest (three
#: plants, past inputs of 3-30 bit times, records of 8-30 time constants; tests/test_initial_state.py,
#: benches/initial_state_table.py): beta_0 / beta from 0.79 to 2.02. Where the channel took up
#: something else, it was 127 (a wrong baseline given: a step at the first sample), 4.1 (DaISy's
#: first 1000 s: DC 21.7 -> -0.54) and 0.15 (all of DaISy: beta_0 on its lower bound, a "free
#: response" that rises by 17 and falls by 50). The window is a factor 3 either way.
RATE_RATIO = 3.0


def implausible(m: "KernelModel") -> str | None:
    """Why the estimated free response of ``m`` is not one of the system's (None: it is): beta_0 on
    its lower bound (at 2 / span the prior decays by one e-fold over the whole record: a smooth
    function of the whole record, which takes up slow dynamics or drift the model misses), or
    beta_0 / beta outside [1 / RATE_RATIO, RATE_RATIO]."""
    free = m.initial_response
    if free is None:
        return "there is no free response"
    if free.at_bound.get("beta_lower", False):
        return (f"it does not decay within the record (beta_0 = {free.beta:.4g} on its lower bound): it may stand "
                "for slow dynamics or drift the model misses")
    ratio = free.beta / m.beta
    if not 1.0 / RATE_RATIO <= ratio <= RATE_RATIO:
        return (f"it decays at a rate unlike the system's (beta_0 / beta = {ratio:.3g}, outside "
                f"[{1 / RATE_RATIO:.3g}, {RATE_RATIO:g}]): it may stand for a baseline error, drift or dynamics "
                "the model misses")
    return None


def model(f: Any, t: np.ndarray, y: np.ndarray, u: Input, base: float, bstd: float,
          step: Step | None = None) -> "KernelModel":
    """The KernelModel of input ``u`` from a fit with the free-response channel (:func:`fit`), the free
    response as :attr:`KernelModel.initial_response`."""
    from .miso import as_kernel_model

    step = free_step(t) if step is None else step
    return as_kernel_model(f, t, y, [u, step], base, bstd, min(step.time, u.start))
