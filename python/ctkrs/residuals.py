"""Residual analysis (docs/method.md section 9): are the model's residuals white, and
uncorrelated with the input? As MATLAB's ``resid`` and ControlSystemIdentification.jl's
``residualplot``, for any (also non-uniform) sampling.

The residuals shown are the Gaussian process's leave-one-out (predictive) residuals
e_i = [Sigma^-1 y]_i / [Sigma^-1]_ii: y_i minus its prediction from every other sample,
with the identified hyperparameters. They are correlated even when the model is right
(their covariance is Sigma^-1 scaled by its diagonal, far from diagonal under an OU noise
term), so the tests use the standardised innovations z = L^-1 y / sqrt(lam) of
Sigma = lam L L' in time order: the one-step-ahead prediction errors over their standard
deviations, independent N(0, 1) under the model whatever its noise term.

Non-uniform samples: the lags are binned. With Delta the median sample spacing, the
autocorrelation at lag k (k = 1..K) averages z_i z_j over the N_k pairs whose time
difference rounds to k Delta, r_k = sum z_i z_j / (N_k s^2), s^2 the mean square of z.
Under whiteness r_k has standard deviation about 1 / sqrt(N_k) (the 99 % bounds are
+-2.576 / sqrt(N_k)), and the Ljung-Box statistic Q = (n + 2) / n sum_k N_k r_k^2 is
approximately chi-squared with K degrees of freedom. For uniform sampling N_k = n - k and
Q is exactly the classical Ljung-Box statistic.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import stats

from . import _core

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Residuals", "Whiteness", "analyse", "binned_correlation", "input_correlation", "whiteness", "WHITENESS_LEVEL", "DEFAULT_LAGS"]

#: The significance level of the whiteness test behind :class:`ctkrs.NoiseWarning`.
WHITENESS_LEVEL = 0.01
#: Lags tested by default (MATLAB ``resid`` uses 25).
DEFAULT_LAGS = 25
_Z99 = float(stats.norm.ppf(0.995))
#: Fewest samples at distinct times for which the whiteness test is run.
MIN_SAMPLES = 8


def _lag_count(n: int, n_lags: int | None) -> int:
    k = DEFAULT_LAGS if n_lags is None else int(n_lags)
    return max(1, min(k, n // 4))


def binned_correlation(
    t: np.ndarray, a: np.ndarray, b: np.ndarray, spacing: float, lags: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """sum_{pairs} a_i b_j and the pair counts N_k, over the pairs (i, j) whose time difference
    t_j - t_i rounds to lags[k] * spacing (lags are integers, of either sign; t sorted).
    O(n S) with S the largest number of samples within the widest lag, in the Rust core
    (``_core.binned_correlation``: 3.1 s of numpy at 10^6 samples, benches/plants_table.py)."""
    return _core.binned_correlation(np.ascontiguousarray(t, dtype=float), np.ascontiguousarray(a, dtype=float),
                                    np.ascontiguousarray(b, dtype=float), float(spacing), [int(k) for k in lags])


@dataclass(frozen=True)
class Whiteness:
    """The binned autocorrelation of a residual series and its Ljung-Box test."""

    lags: np.ndarray
    """Lags in time units (k Delta, k = 1..K)."""
    acf: np.ndarray
    """Autocorrelation r_k at each lag."""
    bound: np.ndarray
    """99 % bound of r_k under whiteness, 2.576 / sqrt(N_k)."""
    pairs: np.ndarray
    """N_k, the number of sample pairs in each lag bin."""
    statistic: float
    """Ljung-Box Q."""
    dof: int
    """Degrees of freedom of Q (the lags with at least one pair)."""
    p_value: float
    """P(chi^2_dof > Q): small means the residuals are not white (1.0 when not tested)."""

    @property
    def tested(self) -> bool:
        """False when the record is too short for the test (fewer than MIN_SAMPLES distinct times)."""
        return self.dof > 0

    @property
    def white(self) -> bool:
        """Whiteness not rejected at the 1 % level (True when not tested)."""
        return self.p_value >= WHITENESS_LEVEL

    def describe(self) -> str:
        """One line: Q, dof, p and the verdict at 1 %."""
        if not self.tested:
            return f"whiteness not tested (fewer than {MIN_SAMPLES} samples at distinct times)"
        verdict = "white" if self.white else "NOT white"
        return f"Ljung-Box Q = {self.statistic:.4g} on {self.dof} lags, p = {self.p_value:.3g}: residuals {verdict} at 1 %"


def whiteness(t: Any, z: Any, *, n_lags: int | None = None, spacing: float | None = None) -> Whiteness:
    """Binned autocorrelation and Ljung-Box test of the series ``z`` sampled at sorted times ``t``
    (see the module docstring for the binning)."""
    t = np.asarray(t, dtype=float)
    z = np.asarray(z, dtype=float)
    gaps = np.diff(t)[np.diff(t) > 0]
    if gaps.size + 1 < MIN_SAMPLES:
        empty = np.zeros(0)
        return Whiteness(lags=empty, acf=empty, bound=empty, pairs=empty, statistic=0.0, dof=0, p_value=1.0)
    z = z - z.mean()
    n = z.size
    dt = float(np.median(gaps)) if spacing is None else float(spacing)
    k = np.arange(1, _lag_count(n, n_lags) + 1)
    sums, counts = binned_correlation(t, z, z, dt, k)
    s2 = float(np.mean(z * z))
    with np.errstate(invalid="ignore", divide="ignore"):
        acf = np.where(counts > 0, sums / (np.maximum(counts, 1) * s2), 0.0) if s2 > 0 else np.zeros(k.size)
        bound = np.where(counts > 0, _Z99 / np.sqrt(np.maximum(counts, 1)), np.inf)
    used = counts > 0
    q = float((n + 2) / n * np.sum(counts[used] * acf[used] ** 2))
    dof = int(used.sum())
    p = float(stats.chi2.sf(q, dof)) if dof else 1.0
    return Whiteness(lags=k * dt, acf=acf, bound=bound, pairs=counts, statistic=q, dof=dof, p_value=p)


@dataclass(frozen=True)
class Residuals:
    """Residual analysis of an identified model (:meth:`ctkrs.KernelModel.residuals`)."""

    t: np.ndarray
    """Sample times (sorted; those used for identification)."""
    e: np.ndarray
    """Leave-one-out residuals e_i = [Sigma^-1 y]_i / [Sigma^-1]_ii, in output units."""
    z: np.ndarray
    """Standardised innovations (one-step-ahead prediction errors over their std): i.i.d. N(0, 1)
    under the model."""
    whiteness: Whiteness
    """Autocorrelation of z with 99 % bounds and the Ljung-Box test."""
    xcorr_lags: np.ndarray | None
    """Lags (time units, both signs) of the input cross-correlation; None for a single step or impulse."""
    xcorr: np.ndarray | None
    """Cross-correlation of z with the input level u(t_i - lag)."""
    xcorr_bound: np.ndarray | None
    """99 % bounds of ``xcorr`` under independence."""
    noise: str
    """The noise model the residuals are of ("white", "ou", "student" or "ou+student")."""

    def plot(self) -> "Figure":
        """Residuals over time, their autocorrelation and (if any) the input cross-correlation,
        each with its 99 % band; returns the Figure."""
        from .plotting import residuals_figure

        return residuals_figure(self)

    def summary(self) -> str:
        """The whiteness test in one line, and the largest input cross-correlation if any."""
        lines = [self.whiteness.describe()]
        if self.xcorr is not None and self.xcorr_bound is not None and self.xcorr.size:
            over = np.abs(self.xcorr) > self.xcorr_bound
            lines.append(
                f"input cross-correlation: max |r| = {np.max(np.abs(self.xcorr)):.3g}, "
                f"{int(over.sum())} of {self.xcorr.size} lags outside the 99 % band"
            )
        return "\n".join(lines)


def input_correlation(
    t: np.ndarray, z: np.ndarray, u: np.ndarray, n_lags: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Binned cross-correlation of z (at t) with the input levels u (at t) for lags -K..K:
    r_k = sum z_j u_i / (N_k s_z s_u) over pairs with t_j - t_i ~ k Delta."""
    z = z - z.mean()
    u = u - u.mean()
    dt = float(np.median(np.diff(t)[np.diff(t) > 0]))
    kmax = _lag_count(z.size, n_lags)
    k = np.arange(-kmax, kmax + 1)
    sums, counts = binned_correlation(t, u, z, dt, k)
    scale = float(np.sqrt(np.mean(z * z) * np.mean(u * u)))
    if scale == 0.0:
        return k * dt, np.zeros(k.size), np.full(k.size, np.inf)
    r = np.where(counts > 0, sums / (np.maximum(counts, 1) * scale), 0.0)
    bound = np.where(counts > 0, _Z99 / np.sqrt(np.maximum(counts, 1)), np.inf)
    return k * dt, r, bound


def analyse(t: np.ndarray, e: np.ndarray, z: np.ndarray, input: Any, noise: str) -> Residuals:
    """The :class:`Residuals` of a model from its leave-one-out residuals ``e`` and standardised
    innovations ``z`` (unit variance under the model)."""
    white = whiteness(t, z)
    lags = xc = bound = None
    if callable(input) and white.tested:  # a piecewise-constant or sampled input: its level at the sample times
        u = np.asarray(input(t), dtype=float)
        if np.ptp(u) > 0:
            lags, xc, bound = input_correlation(t, z, u)
    for a in (e, z):
        a.setflags(write=False)
    return Residuals(t=t, e=e, z=z, whiteness=white, xcorr_lags=lags, xcorr=xc, xcorr_bound=bound, noise=noise)
