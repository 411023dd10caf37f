"""The joint posterior of several channels (several inputs, or an input and the free response of
a record that does not start at rest): every channel's bands carry every channel's uncertainty
(docs/method.md section 11). :class:`JointPosterior` is built on first use, from the fit itself
(``_core.MisoFit.posterior``) or, for a model read from a file, from its saved values
(:func:`from_channels`); :func:`joined` gives each channel its view."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

from . import _core
from .inputs import Input
from .persist import frozen

if TYPE_CHECKING:
    from .model import KernelModel

__all__ = ["JointPosterior", "ChannelPosterior", "joined", "from_channels"]


class JointPosterior:
    """The joint posterior of all channels (``_core.MisoPosterior``), built on first use by
    ``build`` (a fit's ``_core.MisoFit.posterior``, or :func:`from_channels`)."""

    def __init__(self, build: "Callable[[], _core.MisoPosterior]") -> None:
        self._build = build
        self._core: "_core.MisoPosterior | None" = None

    def get(self) -> "_core.MisoPosterior":
        if self._core is None:
            self._core = self._build()
        return self._core


def from_channels(t: np.ndarray, inputs: Sequence[Input], channels: Sequence[KernelModel]) -> JointPosterior:
    """A saved model's joint posterior, rebuilt once from its file's values (the record's times, the
    inputs, each channel's (lam, beta, knots) and the shared noise model), as a saved KernelModel
    rebuilds its core model."""
    args = (
        frozen(t), [u.components() for u in inputs], int(channels[0].order), [float(ch.lam) for ch in channels],
        [float(ch.beta) for ch in channels], float(channels[0].tau), [frozen(ch.knots) for ch in channels],
        float(channels[0].tau_ou), float(channels[0].ell),
    )
    return JointPosterior(lambda: _core.MisoPosterior(*args))


class ChannelPosterior:
    """Channel i's view of the joint posterior, with the interface of ``_core.PosteriorCovariance``
    that :class:`KernelModel`'s bands call: each channel's bands carry every channel's uncertainty."""

    def __init__(self, joint: JointPosterior, i: int) -> None:
        self._joint, self._i = joint, i

    def output_variance(self, at: np.ndarray, input: Any) -> np.ndarray:
        return self._joint.get().output_variance(self._i, at, input)

    def predict_variance(self, at: np.ndarray, input: Any) -> np.ndarray:
        return self._joint.get().predict_variance(self._i, at, input)

    def output_covariance(self, at: np.ndarray, input: Any) -> np.ndarray:
        return self._joint.get().output_covariance(self._i, at, input)

    def predict_variance_all(self, at: np.ndarray, inputs: Any) -> np.ndarray:
        """The variance of every channel's output summed (one input per channel): the model's own
        with an estimated initial state (python/ctkrs/initial.py)."""
        return self._joint.get().predict_variance_all(at, inputs)

    def frequency_covariance(self, omega: np.ndarray) -> np.ndarray:
        return self._joint.get().frequency_covariance(self._i, omega)

    def offset_weights(self) -> np.ndarray:
        return self._joint.get().offset_weights(self._i)


def joined(joint: JointPosterior, channels: Sequence[KernelModel]) -> JointPosterior:
    """The joint posterior, injected as each channel's: its bands carry every channel's uncertainty
    (KernelModel._posterior is a cached_property, whose cache slot is the instance dict)."""
    for i, m in enumerate(channels):
        m.__dict__["_posterior"] = ChannelPosterior(joint, i)
    return joint
