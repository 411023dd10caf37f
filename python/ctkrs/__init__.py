"""ctkrs: nonparametric continuous-time identification of linear systems.

A Gaussian-process (stable-spline kernel) estimate of the impulse response,
hyperparameters by the marginal likelihood, the transfer function in closed
form, a rational model by Pade and balanced reduction (Scandella et al.,
IFAC-PapersOnLine 54-7, 2021). The likelihood runs in O(n) for long records.
"""

from ._core import OUTLIER_WEIGHT, __version__
from .errors import (
    AssumedInputWarning,
    BoundWarning,
    ConvergenceError,
    ConvergenceWarning,
    CtkrsError,
    InitialStateWarning,
    InputError,
    InputWarning,
    MissingDependencyError,
    ModelFileError,
    NoiseWarning,
    OutlierWarning,
    NumericalError,
    TooLargeError,
)
from .batch import identify_many
from .compare import Comparison, compare
from .identify import fit_index, identify, neg_log_likelihood
from .inputs import Impulse, PiecewiseConstant, Sampled, Step
from .model import KernelModel
from .persist import load
from .record import Record
from .report import ModelReport
from .miso import MisoModel

__all__ = [
    "__version__",
    "OUTLIER_WEIGHT",
    "Step",
    "Impulse",
    "PiecewiseConstant",
    "Sampled",
    "identify",
    "identify_many",
    "neg_log_likelihood",
    "fit_index",
    "KernelModel",
    "MisoModel",
    "load",
    "compare",
    "Comparison",
    "Record",
    "ModelReport",
    "CtkrsError",
    "InputError",
    "NumericalError",
    "ConvergenceError",
    "TooLargeError",
    "ModelFileError",
    "MissingDependencyError",
    "ConvergenceWarning",
    "BoundWarning",
    "NoiseWarning",
    "OutlierWarning",
    "InputWarning",
    "AssumedInputWarning",
    "InitialStateWarning",
]
