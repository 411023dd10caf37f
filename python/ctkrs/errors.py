"""The ctkrs exception hierarchy.

Every error ctkrs raises on purpose is a :class:`CtkrsError`. The Rust core's
error variants are mapped onto these classes in one place
(``rust/python/errors.rs``); nothing panics across the FFI boundary.
"""

from __future__ import annotations

__all__ = [
    "CtkrsError",
    "InputError",
    "NumericalError",
    "ConvergenceError",
    "TooLargeError",
    "ConvergenceWarning",
    "BoundWarning",
    "ModelFileError",
]


class CtkrsError(Exception):
    """Base class of every error raised by ctkrs."""


class InputError(CtkrsError, ValueError):
    """The data or arguments are unusable; the message says what to fix."""


class NumericalError(CtkrsError, ArithmeticError):
    """Ill-conditioning, loss of positive definiteness or non-convergence."""


class ConvergenceError(NumericalError):
    """An iterative solver (optimiser, LP) failed to converge."""


class TooLargeError(InputError):
    """The problem is too large for the requested algorithm; the message names the one to use."""


class ModelFileError(CtkrsError, OSError):
    """A saved model is truncated, corrupted, foreign or from a future format."""


class ConvergenceWarning(UserWarning):
    """The hyperparameter optimiser stopped before converging; the best point is returned."""


class BoundWarning(UserWarning):
    """An optimised hyperparameter sits on its search bound (see ``KernelModel.at_bound``)."""
