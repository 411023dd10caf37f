"""The ctkrs exception hierarchy.

Every error ctkrs raises on purpose is a :class:`CtkrsError`. The Rust core's
error variants are mapped onto these classes in one place
(``rust/python/errors.rs``); a panic in the core arrives as :class:`InternalError`,
which is not a CtkrsError.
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
    "InternalError",
    "NoiseWarning",
    "InputWarning",
    "AssumedInputWarning",
    "MissingDependencyError",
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


class MissingDependencyError(CtkrsError, ImportError):
    """An optional dependency is not installed; the message names the extra that brings it
    (``pip install "ctkrs[plot]"`` for figures, ``"ctkrs[reduce]"`` for balanced reduction)."""


class ModelFileError(CtkrsError, OSError):
    """A saved model is truncated, corrupted, foreign or from a future format."""


class InternalError(RuntimeError):
    """A bug in ctkrs (a panic caught at the Rust boundary): please report it.

    Deliberately not a :class:`CtkrsError`, so code that handles the user's data errors
    (``identify_many(errors="return")`` among it) never mistakes a bug for one."""


class ConvergenceWarning(UserWarning):
    """The hyperparameter optimiser stopped before converging; the best point is returned."""


class BoundWarning(UserWarning):
    """An optimised hyperparameter sits on its search bound (see ``KernelModel.at_bound``)."""


class NoiseWarning(UserWarning):
    """The model's residuals are not white (Ljung-Box test rejected at the 1 % level): the noise
    is coloured (or the model is wrong), and the likelihood may have explained noise with the
    impulse response. See ``model.residuals()``; try ``noise="ou"`` or decimate the record."""


class OutlierWarning(NoiseWarning):
    """Samples look like glitches: their leave-one-out residuals lie beyond the 1 % Bonferroni level
    of a Gaussian noise model (docs/method.md section 14). ``noise="auto"`` or ``"student"`` models
    the white noise as Student-t and down-weights them (``model.outliers``)."""


class InputWarning(UserWarning):
    """The data and the input are usable but disagree in a way that biases the model (e.g. the
    input starts before the first sample, so the baseline cannot be measured at rest); the
    message says what it implies and what to pass instead."""


class InitialStateWarning(InputWarning):
    """The record does not start at rest: the output holds the free response to the input before
    the first sample. With ``initial_state="auto"`` (the default) the likelihood chose to estimate it
    (``model.initial_response``); ``initial_state="rest"`` assumes rest, ``"estimate"`` always
    estimates it (docs/method.md section 15)."""


class AssumedInputWarning(InputWarning):
    """:func:`ctkrs.identify` was called without an input and assumed its default, a unit step at
    t = 0 (``ctkrs.Step(0, 1)``): a different input gives a wrong gain or timing without any other
    sign. Pass the input (``input=ctkrs.Step(time, amplitude)``, or the one used) to silence it."""
