"""Argument checks shared by the public functions: messages say what to fix."""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from .errors import InputError
from .inputs import Components, Impulse, Input, PiecewiseConstant, Sampled, Step, _finite


def array1(name: str, x: Any, *, allow_empty: bool = False) -> np.ndarray:
    """A finite, 1-D float64 array (contiguous copy)."""
    if np.ma.isMaskedArray(x):
        raise InputError(f"{name} is a masked array: drop the masked samples first (e.g. use .compressed() on t and y)")
    kind = getattr(getattr(x, "dtype", None), "kind", None)
    if kind in ("m", "M"):  # before the float conversion, which would give nanoseconds since 1970
        raise InputError(
            f"{name} holds {'datetimes' if kind == 'M' else 'time deltas'}: pass seconds, e.g. "
            f"({name} - {name}[0]) / np.timedelta64(1, 's')"
        )
    try:
        raw = np.asarray(x)
        if np.iscomplexobj(raw):
            raise InputError(f"{name} is complex: pass real samples")
        a = raw.astype(float)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{name} must be a 1-D array of real (float-range) numbers") from None
    if a.ndim != 1:
        raise InputError(f"{name} must be 1-D, got an array of shape {a.shape}; pass a flat array (e.g. {name}.ravel())")
    if a.size == 0 and not allow_empty:
        raise InputError(f"{name} is empty; pass at least 3 samples after the input starts")
    bad = ~np.isfinite(a)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{name}[{i}] = {a[i]} is not finite; remove or interpolate the {int(bad.sum())} NaN/inf samples")
    return np.ascontiguousarray(a)


def samples(t: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
    t, y = array1("t", t), array1("y", y)
    if t.shape != y.shape:
        raise InputError(f"t has {t.size} samples but y has {y.size}; pass arrays of equal length")
    return t, y


def input_spec(u: Any) -> "Components":
    """The (kind, times, weights) components the Rust core takes (owned by the input)."""
    return as_input(u).components()


def orders(x: Any) -> list[int]:
    from ._core import MAX_ORDER

    try:
        out = [int(q) for q in (x if np.iterable(x) else [x])]
        exact = all(float(q) == float(v) for q, v in zip(out, np.ravel(np.asarray(x, dtype=object))))
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"orders must be integers between 1 and {MAX_ORDER}, got {x!r}") from None
    if not out or not exact or any(not 1 <= q <= MAX_ORDER for q in out):
        raise InputError(f"orders must be a non-empty sequence of integers between 1 and {MAX_ORDER}, got {x!r}")
    return sorted(set(out))


def bounds(name: str, b: Any) -> tuple[float, float]:
    """A (lo, hi) search box with 0 < lo < hi < inf."""
    if isinstance(b, (str, bytes)) or not np.iterable(b) or len(b) != 2:
        raise InputError(f"{name} must be a pair (lo, hi), got {b!r}")
    lo, hi = positive(f"{name}[0]", b[0]), positive(f"{name}[1]", b[1])
    if not lo < hi:
        raise InputError(f"{name} must be (lo, hi) with lo < hi, got {tuple(b)}")
    return lo, hi


def method(m: Any) -> str:
    if m not in ("auto", "dense", "structured", "grid"):
        raise InputError(f"method must be 'auto', 'dense', 'structured' or 'grid', got {m!r}")
    return str(m)


#: The keys of ``lag_grid=`` (rust/likelihood/grid.rs GridSpec; docs/method.md section 10).
LAG_GRID_KEYS = ("h0", "uniform", "ratio", "horizon", "knots")
#: Most candidate horizons (each one is a whole search).
MAX_HORIZONS = 4


def lag_grid(spec: Any) -> dict[str, Any]:
    """``lag_grid=`` as the core's keywords: a mapping (or an object with these attributes) with
    any of h0, uniform, ratio, horizon, or explicit knots alone (0 = k_0 < ... < k_p = L)."""
    if spec is None:
        return {}
    if isinstance(spec, Mapping):
        given = dict(spec)
    else:
        given = {k: getattr(spec, k) for k in LAG_GRID_KEYS if getattr(spec, k, None) is not None}
        if not given:
            raise InputError(f"lag_grid must be a dict with keys among {', '.join(LAG_GRID_KEYS)}, got {spec!r}")
    unknown = sorted(set(given) - set(LAG_GRID_KEYS))
    if unknown:
        raise InputError(f"lag_grid has unknown keys {unknown}; use {', '.join(LAG_GRID_KEYS)}")
    given = {k: x for k, x in given.items() if x is not None}
    out: dict[str, Any] = {}
    if "knots" in given:
        if len(given) > 1:
            raise InputError(f"lag_grid: give explicit knots alone, or h0/uniform/ratio/horizon, not both (got {sorted(given)})")
        k = np.asarray(given["knots"], dtype=float)
        if k.ndim != 1 or k.size < 2 or not np.all(np.isfinite(k)) or k[0] != 0.0 or not np.all(np.diff(k) > 0):
            raise InputError("lag_grid knots must be a 1-D array starting at 0, finite and strictly increasing, with at "
                             f"least 2 knots, got {given['knots']!r}")
        return {"grid_knots": k.tolist()}
    if "h0" in given:
        out["grid_h0"] = positive("lag_grid h0", given["h0"])
    if "horizon" in given:
        h = given["horizon"]
        if isinstance(h, (str, bytes)) or not np.iterable(h):
            out["grid_horizon"] = positive("lag_grid horizon", h)
        else:
            hs = tuple(positive(f"lag_grid horizon[{i}]", x) for i, x in enumerate(h))
            if not 1 <= len(hs) <= MAX_HORIZONS:
                raise InputError(f"lag_grid horizon: give one horizon or a list of 1 to {MAX_HORIZONS} candidates, got {len(hs)}")
            out["grid_horizon"] = hs
    if "ratio" in given:
        r = given["ratio"]
        if isinstance(r, bool) or not isinstance(r, (int, float, np.integer, np.floating)) or not (math.isfinite(r) and r >= 1.0):
            raise InputError(f"lag_grid ratio must be a finite number >= 1, got {r!r}")
        out["grid_ratio"] = float(r)
    if "uniform" in given:
        u = given["uniform"]
        if isinstance(u, bool) or not isinstance(u, (int, np.integer)) or u < 0:
            raise InputError(f"lag_grid uniform must be a non-negative integer (intervals of width h0), got {u!r}")
        out["grid_uniform"] = int(u)
    return out


def grid_method(meth: str, grid: dict[str, Any]) -> str:
    """A lag grid asks for method "grid": "auto" takes it, "dense" and "structured" are refused."""
    if not grid:
        return meth
    if meth in ("dense", "structured"):
        raise InputError(f"lag_grid is for method 'grid' (or 'auto'), got method {meth!r}")
    return "grid"


#: The noise models identify takes (docs/interface.md): the Rust core's names.
NOISE_MODELS = ("auto", "white", "ou", "student", "ou+student")


def has_ou(noise: str) -> bool:
    """Whether a fitted noise model (``KernelModel.noise``) has the OU term."""
    return noise in ("ou", "ou+student")


def heavy_tailed(noise: str) -> bool:
    """Whether a fitted noise model (``KernelModel.noise``) has Student-t white noise."""
    return noise in ("student", "ou+student")


INITIAL_STATES = ("auto", "rest", "estimate")


def initial_state(s: Any) -> str:
    if s not in INITIAL_STATES:
        raise InputError(f"initial_state must be one of {', '.join(map(repr, INITIAL_STATES))}, got {s!r}")
    return str(s)


def noise(m: Any) -> str:
    if m not in NOISE_MODELS:
        raise InputError(f"noise must be one of {', '.join(map(repr, NOISE_MODELS))}, got {m!r}")
    return str(m)


#: Bytes held per sample and per input level change while identifying (the arrays in Python,
#: their copies in Rust, the sorted record and the lag-grid row blocks): the Rust fit of
#: n = 10^6 samples with m = 10^5 changes peaked at 278 MB (253 bytes per point, tests/grid.rs
#: identify_timings); 300 leaves room for the Python copies.
BYTES_PER_POINT = 300


def available_memory() -> int | None:
    """Bytes of physical memory available now (Linux /proc/meminfo), None where unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_memory(n: int, m: int) -> None:
    """TooLargeError before any work when n samples and m level changes will not fit in memory."""
    from .errors import TooLargeError

    need, have = BYTES_PER_POINT * (n + m), available_memory()
    if have is not None and need > have:
        raise TooLargeError(
            f"{n} samples and {m} input level changes need about {need / 2**30:.1f} GiB, but {have / 2**30:.1f} GiB "
            "are available: decimate the record or split it"
        )


def finite(name: str, value: Any) -> float:
    """A finite real number, or InputError naming ``name`` (the inputs' own check)."""
    return _finite(name, value)


def positive(name: str, x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{name} must be a positive number, got {x!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise InputError(f"{name} must be positive and finite, got {v}")
    return v


def as_input(u: Any) -> Input:
    """``u`` itself if it is a ctkrs input, else InputError."""
    if not isinstance(u, (Step, Impulse, PiecewiseConstant, Sampled)):
        raise InputError(
            f"input must be ctkrs.Step, ctkrs.Impulse, ctkrs.PiecewiseConstant or ctkrs.Sampled, got {type(u).__name__}"
        )
    return u


def estimates_offset(baseline: Any) -> bool:
    """Whether ``baseline`` asks for the offset to be estimated in the likelihood ("auto")."""
    return isinstance(baseline, str) and baseline == "auto"


def baseline(t: np.ndarray, y: np.ndarray, start: float, baseline: Any) -> float:
    """The output level at rest: for "auto" and "rest" the mean of y at or before ``start`` (the
    samples the likelihood drops), else of the first sample time's samples; a number; or None (0). With "auto"
    the likelihood then estimates what remains of the offset (docs/method.md section 12)."""
    if baseline is None:
        return 0.0
    if isinstance(baseline, str):
        if baseline not in ("auto", "rest"):
            raise InputError(f"baseline must be 'auto', 'rest', a number or None, got {baseline!r}")
        # fsum is exactly rounded, so the mean does not depend on the sample order.
        at = _at_rest(t, start)
        return math.fsum(y[at]) / int(at.sum())
    return finite("baseline ('auto', 'rest', a number or None)", baseline)


def baseline_std(t: np.ndarray, start: float, baseline: Any, tau: float, tau_ou: float = 0.0, ell: float = 0.0) -> float:
    """Std of the "rest" baseline's error under the identified noise model (0 when the baseline is
    given; "auto" has its posterior std from the likelihood): the mean of the n0 samples at or
    before ``start``, else of the first sample time's samples (white variance tau, plus the OU term
    tau_ou exp(-|dt| / ell) when tau_ou > 0)."""
    if not (isinstance(baseline, str) and baseline == "rest"):
        return 0.0
    from . import _core

    return math.sqrt(_core.rest_mean_variance(t[_at_rest(t, start)], tau, tau_ou, ell))


def _at_rest(t: np.ndarray, start: float) -> np.ndarray:
    """The samples at rest: at or before the input start, else those of the first sample time (the
    input started before the record)."""
    before = t <= start
    return before if before.any() else t == t.min()
