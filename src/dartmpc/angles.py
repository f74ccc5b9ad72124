"""The one angle wrap, shared by the observer, the controller model and the run metrics."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

TAU = 2.0 * math.pi


def wrap_scalar(a: float) -> float:
    """One angle ``a`` (rad) wrapped to (−π, π] (C ``fmod`` through ``np.fmod``, which the
    compiled kernels of :mod:`dartmpc.control.model.kernels` compile from this same
    function)."""
    w = np.fmod(a + math.pi, TAU)
    return (w + TAU if w <= 0.0 else w) - math.pi


def wrap_angle(a: float | ArrayLike) -> float | NDArray:
    """Angle(s) ``a`` (rad) wrapped to (−π, π]: a float for a number, an array otherwise."""
    if isinstance(a, (float, int)):
        return float(wrap_scalar(float(a)))
    w = np.fmod(np.asarray(a, dtype=float) + np.pi, TAU)
    return np.where(w <= 0.0, w + TAU, w) - np.pi
