"""Reading model files: :func:`load` for either kind, :class:`~ctkrs.KernelModel` or
:class:`~ctkrs.MisoModel` (each writes its own with ``save``)."""

from __future__ import annotations

import json
import os
from typing import Mapping

from .errors import ModelFileError
from .miso import MisoModel
from .model import KernelModel

__all__ = ["load"]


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
    try:
        if isinstance(d, Mapping) and d.get("kind") == "miso":
            return MisoModel.from_dict(d)
        return KernelModel.from_dict(d)
    except ModelFileError as e:
        raise ModelFileError(f"{os.fspath(path)}: {e}") from e
