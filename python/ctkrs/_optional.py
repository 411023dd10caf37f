"""The optional dependencies: which extra brings each, and the error that names it.

numpy, scipy and python-control are all a headless worker needs (identify, predict,
responses); figures need matplotlib (``ctkrs[plot]``), balanced reduction slycot
(``ctkrs[reduce]``), :meth:`ctkrs.Record.from_dataframe` a pandas DataFrame
(``ctkrs[pandas]``), clusters dask (``ctkrs[dask]``); ``ctkrs[all]`` brings every one.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from .errors import MissingDependencyError

__all__ = ["EXTRAS", "require"]

#: The extra of each optional top-level module.
EXTRAS = {"matplotlib": "plot", "slycot": "reduce", "pandas": "pandas", "dask": "dask"}


def require(module: str, what: str) -> ModuleType:
    """``importlib.import_module(module)``, or :class:`MissingDependencyError` saying that ``what``
    needs it and which extra installs it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        top = module.split(".")[0]
        raise MissingDependencyError(
            f"{what} needs {top}, which is not installed: pip install \"ctkrs[{EXTRAS.get(top, 'all')}]\" "
            "(or \"ctkrs[all]\" for every extra)"
        ) from None
