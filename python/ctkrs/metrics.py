"""The measures of a model against data or against eq. 19: FIT, relative H-infinity error, span and spacing.

Every other module measures through these (one definition each): the FIT of
:attr:`KernelModel.fit_percent`, of the figure, of the reduced model's output and
of :func:`ctkrs.compare` is :func:`whole_record_fit` / :func:`fit_index` over every
sample of the record (MATLAB ``compare``'s convention, :data:`WHOLE_RECORD`; the one
other variant is labelled :data:`AFTER_START`); every relative
H-infinity error is :func:`relative_hinf`; the record length and sample
spacing that frequency grids and fits are scaled by is :func:`span_and_spacing`.
"""

from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np

from ._validate import array1
from .errors import InputError

__all__ = ["fit_index", "fit_from_residual", "whole_record_fit", "WHOLE_RECORD", "AFTER_START", "relative_hinf",
           "span_and_spacing"]

#: The label of the FIT over every sample of a record (MATLAB ``compare``'s convention), which the
#: summary, the CLI, the figure and :func:`ctkrs.compare` report.
WHOLE_RECORD = "on the whole record (MATLAB compare convention)"
#: The label of the one other variant: the samples after the input starts only.
AFTER_START = "on the samples after the input starts"


def fit_from_residual(residual: np.ndarray, y: np.ndarray) -> float:
    """FIT = 100 (1 - ||residual|| / ||y - mean(y)||) in percent (paper eq. 27); NaN when y is constant."""
    spread = float(np.linalg.norm(y - y.mean()))
    return 100.0 * (1.0 - float(np.linalg.norm(residual)) / spread) if spread > 0 else float("nan")


def fit_index(y_hat: Any, y: Any) -> float:
    """FIT = 100 (1 - ||y_hat - y|| / ||y - mean(y)||) in percent (paper eq. 27)."""
    y_hat, y = array1("y_hat", y_hat), array1("y", y)
    if y_hat.shape != y.shape:
        raise InputError(f"y_hat has {y_hat.size} samples but y has {y.size}")
    if not np.linalg.norm(y - y.mean()) > 0:
        raise InputError("y is constant: FIT (eq. 27) is undefined")
    return fit_from_residual(y_hat - y, y)


def whole_record_fit(y_hat: Any, y: Any, y_pre: Any = None) -> float:
    """FIT (eq. 27) over the whole record, MATLAB ``compare``'s convention: ``y_hat`` and ``y`` at
    the samples after the input starts (baseline removed), ``y_pre`` the samples at or before it
    (baseline removed), where a model at rest predicts the baseline: their residual is ``y_pre``
    itself, and they count in the spread ||y - mean(y)|| too. ``y_pre`` None: the samples after
    the start only (:data:`AFTER_START`). InputError when the whole record is constant."""
    pre = np.zeros(0) if y_pre is None else array1("y_pre", y_pre, allow_empty=True)
    y_hat, y = array1("y_hat", y_hat), array1("y", y)
    return fit_index(np.concatenate([np.zeros(pre.size), y_hat]), np.concatenate([pre, y]))


def relative_hinf(g: np.ndarray, exact: np.ndarray) -> float:
    """max |g - exact| / max |exact| over a frequency grid (both sampled on it); inf when exact is 0 there."""
    ref = float(np.max(np.abs(exact)))
    return float(np.max(np.abs(g - exact)) / ref) if ref > 0 else math.inf


def span_and_spacing(t: np.ndarray, starts: Iterable[float]) -> tuple[float, float]:
    """(T, dt) of a record whose input components start at ``starts``: T = the largest lag t - d
    (1 when there is none), dt = the median gap between the distinct lags t - d > 0 of all
    components (T when there is only one)."""
    t = np.asarray(t, dtype=float)
    lags = np.unique(np.concatenate([t[t > d] - d for d in starts]))
    span = float(lags[-1]) if lags.size else 1.0
    if not (math.isfinite(span) and span > 0):
        span = 1.0
    spacing = float(np.median(np.diff(lags))) if lags.size > 1 else span
    return span, spacing
