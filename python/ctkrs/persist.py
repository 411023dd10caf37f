"""The model file format, for both model kinds: :func:`load` reads either, :class:`~ctkrs.KernelModel`
or :class:`~ctkrs.MisoModel` (each writes its own with ``save``, through :func:`write_json`).

A file is one JSON object with ``format`` :data:`FORMAT` and ``version`` (up to
:data:`FORMAT_VERSION`); a several-input model adds ``kind`` "miso" and holds its channels as
KernelModel dicts. The fields are the model's (``to_dict``); the helpers here build those both
kinds share (the frozen arrays, the per-order search records and their bound flags) and turn what a
corrupted file raises into :class:`~ctkrs.errors.ModelFileError`.
"""

from __future__ import annotations

import json
import math
import os
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, Callable, Iterator, Mapping

import numpy as np

from ._validate import has_ou
from .errors import CtkrsError, ModelFileError

if TYPE_CHECKING:
    from . import _core
    from .miso import MisoModel
    from .model import KernelModel

__all__ = ["load", "FORMAT", "FORMAT_VERSION"]

FORMAT = "ctkrs.KernelModel"
#: 2 adds the noise model ("noise": {"model", "tau_ou", "ell"}); version-1 files load as white noise.
#: 4 adds the kernel ("kernel": {"family", "ratio"}); earlier files load as the stable spline.
#: 6 adds the estimated initial state ("initial_state": {"response": a KernelModel dict}).
#: 7: several-input models may carry the OU term (in their channels' "noise"); a reader of 6 would
#: take their bands as white noise's, so it must refuse them.
FORMAT_VERSION = 7

#: ``from_dict`` of each model kind, by the file's ``kind`` (None: a KernelModel, whose files have
#: none). The model modules register theirs: they import this module for the format, so it cannot
#: import them.
_READERS: dict[str | None, Callable[[Mapping[str, Any]], Any]] = {}


def register(kind: str | None, from_dict: Callable[[Mapping[str, Any]], Any]) -> None:
    """Make :func:`load` read files of ``kind`` with ``from_dict``."""
    _READERS[kind] = from_dict


def load(path: str | os.PathLike[str]) -> KernelModel | MisoModel:
    """Read a model written by :meth:`KernelModel.save` or :meth:`ctkrs.MisoModel.save`."""
    try:
        with open(path, encoding="utf-8") as fh:
            d = json.load(fh)
    except json.JSONDecodeError as e:
        raise ModelFileError(f"{os.fspath(path)} is not valid JSON (truncated or corrupted?): {e}") from e
    except (RecursionError, ValueError) as e:
        raise ModelFileError(f"{os.fspath(path)} is not a ctkrs model file (unreadable JSON: {type(e).__name__})") from e
    except UnicodeDecodeError as e:
        raise ModelFileError(f"{os.fspath(path)} is not a text JSON file: {e}") from e
    kind = d.get("kind") if isinstance(d, Mapping) else None
    # an unknown kind is read as a KernelModel, whose from_dict says what is wrong with it
    read = _READERS.get(kind, _READERS[None])
    try:
        return read(d)
    except ModelFileError as e:
        raise ModelFileError(f"{os.fspath(path)}: {e}") from e


def write_json(path: str | os.PathLike[str], d: Mapping[str, Any]) -> None:
    """Write ``d`` as JSON atomically: an existing file is replaced only on success."""
    path = os.fspath(path)
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(d, fh, allow_nan=False)
    os.replace(tmp, path)


@contextmanager
def corrupted(what: str) -> Iterator[None]:
    """Reading a model dict: what its fields raise becomes ModelFileError("corrupted <what>: ...")."""
    try:
        yield
    except ModelFileError:
        raise
    except CtkrsError as e:
        raise ModelFileError(f"corrupted {what}: {e}") from e
    except (KeyError, TypeError, ValueError, OverflowError, AttributeError) as e:
        raise ModelFileError(f"corrupted {what}: {type(e).__name__}: {e}") from e


def frozen(a: Any) -> np.ndarray:
    """A read-only float array: a model's arrays, from a fit or a file, cannot be changed under it."""
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


_BOUND_NAMES = ("beta_lower", "beta_upper", "r_lower", "r_upper")
_OU_BOUND_NAMES = ("r_ou_lower", "r_ou_upper", "ell_lower", "ell_upper")
_DC_BOUND_NAMES = ("ratio_lower", "ratio_upper")


def at_bound(b: "_core.AtBound", noise: str, kernel: str = "ss") -> dict[str, bool]:
    """The bounds that apply to the noise model and the kernel (the OU ones only with the OU
    term, gamma / beta only for DC)."""
    names = _BOUND_NAMES + (_OU_BOUND_NAMES if has_ou(noise) else ()) + (_DC_BOUND_NAMES if kernel == "dc" else ())
    return {name: bool(getattr(b, name)) for name in names}


def order_dict(o: "_core.OrderFit") -> dict[str, Any]:
    """One order's search result as the JSON-safe mapping :attr:`KernelModel.per_order` holds."""

    def json_safe(x: float) -> float | None:
        return x if math.isfinite(x) else None

    out: dict[str, Any] = {
        "order": int(o.order),
        "beta": json_safe(o.beta),
        "r": json_safe(o.r),
        "neg_log_likelihood": json_safe(o.neg_log_likelihood),
        "converged": bool(o.converged),
        "iterations": int(o.iterations),
        "evaluations": int(o.evaluations),
        "grad_norm": json_safe(o.grad_norm),
        "at_bound": at_bound(o.at_bound, o.noise, o.kernel),
    }
    if o.noise != "white":
        out["noise"] = str(o.noise)
    if has_ou(o.noise):
        out.update(r_ou=json_safe(o.r_ou), ell=json_safe(o.ell))
    if o.kernel != "ss":
        out.update(kernel=str(o.kernel), ratio=json_safe(o.ratio))
    return out
