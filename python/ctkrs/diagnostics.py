"""The wording of the hyperparameter search's diagnostics (a bound hit, no convergence), in one place.

:func:`ctkrs.identify` warns about one model, :func:`ctkrs.identify_many` and
``ctkrs batch`` about many at once, and the batch summary table notes them per
record; all of them say it with these functions.
"""

from __future__ import annotations

import warnings
from typing import Mapping, Sequence

import numpy as np

from .errors import AssumedInputWarning, BoundWarning, ConvergenceWarning, InputWarning, NoiseWarning, OutlierWarning

__all__ = ["BOUND_ADVICE", "bound_advice", "bound_hits", "search_notes", "warn_search", "warn_noise",
           "warn_input_before_record", "warn_default_input", "warn_assumed_input"]


def bound_hits(at_bound: Mapping[str, bool]) -> list[str]:
    """The names of the search bounds the optimum sits on (``KernelModel.at_bound``)."""
    return [name for name, on in at_bound.items() if on]


def search_notes(at_bound: Mapping[str, bool], converged: bool) -> list[str]:
    """Short notes on a model's search: on a bound, not converged; [] when neither."""
    notes = []
    hit = bound_hits(at_bound)
    if hit:
        notes.append(f"optimum on the search bound ({', '.join(hit)})")
    if not converged:
        notes.append("optimiser did not converge")
    return notes


#: What each search bound means when the optimum sits on it, and what to do.
BOUND_ADVICE = {
    "beta_lower": "beta at its lower bound: the record may be too short for the slowest dynamics "
                  "(pass beta_bounds to widen the search)",
    "beta_upper": "beta at its upper bound: the response decays faster than the sampling resolves, or the "
                  "output is static (pass beta_bounds to widen the search)",
    "r_lower": "the white-noise variance at its lower bound: the output is nearly noise-free at this sampling, "
               "or its noise is coloured (see model.residuals())",
    "r_upper": "the white-noise variance at its upper bound: the output is mostly noise",
    "r_ou_lower": "the coloured-noise variance at its lower bound: the OU term is not needed",
    "r_ou_upper": "the coloured-noise variance at its upper bound: the output is mostly coloured noise",
    "ell_lower": "the noise correlation time at its lower bound (half the sample spacing): the coloured noise "
                 "is not told apart from white noise",
    "ell_upper": "the noise correlation time at its upper bound (the record span): the OU term stands in for a "
                 "drift or an offset (detrend, or check the baseline)",
    "ratio_lower": "the DC kernel's gamma / beta at its lower bound: a rank-one prior, g(t) = x exp(-beta t / 2), a "
                   "first-order response (kernel='ss' describes it with one hyperparameter less)",
    "ratio_upper": "the DC kernel's gamma / beta at its upper bound: an impulse response correlated over almost no "
                   "lag, which stands in for coloured noise or outliers (try noise='ou', or kernel='ss')",
}


def bound_advice(hits: Sequence[str]) -> str:
    """The meaning of each bound in ``hits`` and what to do, joined, once per kind (several inputs
    hit the same bound per channel); see :data:`BOUND_ADVICE`."""
    return "; ".join(BOUND_ADVICE.get(h, h) for h in dict.fromkeys(hits))


def warn_search(
    *, stuck: str | None = None, bound: str | None = None, hits: Sequence[str] = (), stacklevel: int = 2
) -> None:
    """A :class:`ConvergenceWarning` naming what did not converge (``stuck``, e.g. "order 2"), and a
    :class:`BoundWarning` starting with ``bound`` (what sits on a bound), with the advice for each of
    the bounds ``hits``; None skips one. ``stacklevel`` as in :func:`warnings.warn`, for the caller."""
    if stuck:
        warnings.warn(
            f"the hyperparameter optimiser did not converge for {stuck}; the best point found is returned "
            "(model.converged is False)",
            ConvergenceWarning,
            stacklevel=stacklevel + 1,
        )
    if bound:
        advice = f"{bound_advice(hits)}; " if hits else ""
        warnings.warn(f"{bound}: {advice}see model.at_bound", BoundWarning, stacklevel=stacklevel + 1)


# Why the hint of warn_noise's `switches_at_samples` (docs/method.md section 9): a PRBS (1 s clock) into
# 2 / (s^2 + 1.2 s + 1), 3000 random samples over 200 s, its switches moved to the first sample
# after each: FIT 89.96 % against 99.88 % with the true switch times, DC -1.6 %, residuals p = 2e-34
# (the default then takes the OU term, which cannot fit it either).
SWITCH_TIMING_HINT = (
    "; every switch of the input is at a sample time: if the input was logged with the output, each switch "
    "can be up to one sampling interval late, which no model fits; give the input's own switch times (a "
    "PiecewiseConstant, or Sampled with the input's timestamps) or sample faster"
)


def warn_noise(subject: str, *, ou: bool, auto_tries_ou: bool = True, switches_at_samples: bool = False,
               stacklevel: int = 2) -> None:
    """A :class:`NoiseWarning` starting with ``subject`` (whose residuals are not white), with what it
    means and what to try; ``ou``: the model(s) already have the OU noise term; ``auto_tries_ou``:
    noise "auto" would try it (not for the DC kernel on the lag grid, whose search is white only);
    ``switches_at_samples``: every switch of the input is at a sample time (SWITCH_TIMING_HINT)."""
    if ou:
        advice = "decimate the record or check the sensor"
    elif auto_tries_ou:
        advice = 'identify with noise="ou" or "auto", or decimate the record'
    else:
        advice = 'identify with kernel="ss" and noise="ou" or "auto" (the DC kernel on the lag grid has white noise only), or decimate the record'
    if switches_at_samples:
        advice += SWITCH_TIMING_HINT
    warnings.warn(
        f"{subject}: the noise is coloured or the model misses something, and the likelihood may have explained "
        f"noise with the impulse response, so the fit can look better than the model is; see model.residuals(); "
        f"{advice}",
        NoiseWarning,
        stacklevel=stacklevel + 1,
    )


def outliers_text(times: Sequence[float], unit: str = "", shown: int = 5, what: str = "down-weighted as outliers") -> str:
    """How many samples (the Student-t model down-weighted, or ``what``) and the first few times."""
    if not len(times):
        return f"no sample {what}"
    first = ", ".join(f"{x:.6g}" for x in times[:shown]) + (", ..." if len(times) > shown else "")
    return f"{len(times)} sample{'s' * (len(times) > 1)} {what} (t = {first}{unit})"


def warn_outliers(times: np.ndarray, *, auto: bool, stacklevel: int = 2) -> None:
    """An :class:`OutlierWarning` naming the samples that look like glitches (``times``) and the fix;
    ``auto``: the model came from noise="auto", whose Student-t model did not win by the likelihood."""
    what = outliers_text(times, what="look like glitches")
    fix = ('the Student-t noise model did not fit better by the likelihood; noise="student" forces it'
           if auto else 'identify with noise="auto" or "student" to down-weight them')
    warnings.warn(
        f"{what}: their leave-one-out residuals lie beyond the 1 % level of the Gaussian noise model, and each "
        f"pulls the fit toward it; {fix}, or remove them from the record",
        OutlierWarning,
        stacklevel=stacklevel + 1,
    )


def warn_input_before_record(start: float, t: np.ndarray, baseline: object, level: float, *, stacklevel: int = 2) -> None:
    """An :class:`InputWarning` when the input starts at ``start`` well before the first sample of ``t``:
    by more than 20 median sample spacings and 5 % of the time from the input to the last sample (a
    randomly sampled record whose first sample falls a little after a step at 0 is no mistake, nor
    a logger started a moment late). ``baseline`` is what the caller passed ("auto", "rest", a number
    or None), ``level`` the baseline used."""
    first = float(t.min())
    spacing = np.diff(np.unique(t))
    if spacing.size == 0 or not first - start > max(20.0 * float(np.median(spacing)), 0.05 * (float(t.max()) - start)):
        return
    gap = f"the input starts at t = {start:g}, {first - start:g} time units before the first sample (t = {first:g})"
    if isinstance(baseline, str) and baseline == "auto":
        what = ("baseline 'auto' has no sample at rest, so the offset is estimated with a flat prior from the "
                "response alone, which is weakly determined where the response is slow. Pass baseline= the output "
                "level before the input, or check the step time (a different time origin?)")
    elif isinstance(baseline, str):
        what = (f"baseline 'rest' has no sample at rest and takes the output at the first sample ({level:g}), which "
                "already holds that much of the response: the baseline is biased towards the response and the "
                "gain is underestimated. Pass baseline= the output level before the input, or check the step "
                "time (a different time origin?)")
    else:
        what = (f"the baseline {level:g} you gave is taken as the output at rest before the input; the response "
                "before the first sample is not observed. Check the step time (a different time origin?)")
    warnings.warn(f"{gap}: {what}", InputWarning, stacklevel=stacklevel + 1)


#: The estimated offset may sit this many std of the mean at rest away from that mean before
#: identify warns: under the model the distance is below one std (the posterior shrinks it).
OFFSET_REST_SIGMAS = 5.0


def warn_offset_far_from_rest(delta: float, rest_std: float, n_rest: int, start: float, *, stacklevel: int = 2) -> None:
    """An :class:`InputWarning` when the offset estimated with g (baseline "auto") lies more than
    OFFSET_REST_SIGMAS std of the mean of the ``n_rest`` samples at rest away from that mean (by
    ``delta``): the samples at rest contradict the response."""
    if n_rest == 0 or not abs(delta) > OFFSET_REST_SIGMAS * rest_std:
        return
    warnings.warn(
        f"the output level the response implies lies {delta:+.4g} from the mean of the {n_rest} samples at rest "
        f"(at or before t = {start:g}), {abs(delta) / rest_std:.0f} times their noise std: the system was not at rest "
        "at the input's initial level before the input started (check that level, e.g. --initial), or the output "
        "drifts. The model takes the estimated level; baseline='rest' would take the samples' mean",
        InputWarning,
        stacklevel=stacklevel + 1,
    )


def warn_default_input(u: object, *, stacklevel: int = 2) -> None:
    """An :class:`InputWarning`: a plot of other times than the identification record's predicts
    with the identification input ``u``, as no input was given."""
    warnings.warn(
        f"model.plot(t, y) on other times than the identification record predicts with the identification input "
        f"({_input_text(u)}); pass input= the input that produced y",
        InputWarning,
        stacklevel=stacklevel + 1,
    )


def warn_assumed_input(*, stacklevel: int = 2) -> None:
    """An :class:`AssumedInputWarning`: identify was given no input and takes its default."""
    warnings.warn(
        "identify was given no input and assumes a unit step at t = 0 (ctkrs.Step(0, 1)); another step time or "
        "amplitude would make the model's timing or gain wrong without any other sign. Pass the input, e.g. "
        "input=ctkrs.Step(time, amplitude), to silence this warning",
        AssumedInputWarning,
        stacklevel=stacklevel + 1,
    )


def _input_text(u: object) -> str:
    """A short description of an input (a Sampled log's repr would print its arrays)."""
    steps = getattr(u, "steps", None)
    if callable(steps) and not hasattr(u, "amplitude"):
        return f"{type(u).__name__} with {len(steps())} level changes from t = {getattr(u, 'start'):g}"
    return repr(u)
