"""Angles: the one wrap every module uses."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def wrap_pi(a: float | FloatArray) -> float | FloatArray:
    """Angle(s) in (-pi, pi]; a float for a float."""
    if isinstance(a, (float, int)) or np.ndim(a) == 0:  # the scalar case first: it is the hot one
        return math.pi - (math.pi - float(a)) % (2.0 * math.pi)
    return np.pi - np.mod(np.pi - np.asarray(a, float), 2.0 * np.pi)
