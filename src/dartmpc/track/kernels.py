"""Compiled evaluations of a Track's spline (the ``fast`` extra: numba), for the compiled
kernels of the controller model (:mod:`dartmpc.control.model.kernels`) and the Frenet
planner (:mod:`dartmpc.planning.kernels`). Imported only by them: the track package itself
does not need numba."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def cubic_derivatives(dseg: np.ndarray, h: float, x: float
                      ) -> tuple[float, float, float, float]:
    """``(x', y', x'', y'')`` of ``UniformCubic`` at an already wrapped arc length ``x`` (m):
    the segment ``floor(x / h)`` (ends clipped) of its derivative table ``dseg`` (n, 4, 2)
    with knot step ``h`` (m) — ``UniformCubic.curvature``'s operations, so the same bits. The
    curvature is ``(x' y'' − y' x'') / |(x', y')|³``, divided by the caller under its own
    error model."""
    n = dseg.shape[0]
    j = min(max(math.floor(x / h), 0), n - 1)
    u = x - j * h
    d1x = (dseg[j, 0, 0] * u + dseg[j, 1, 0]) * u + dseg[j, 2, 0]
    d1y = (dseg[j, 0, 1] * u + dseg[j, 1, 1]) * u + dseg[j, 2, 1]
    d2x = dseg[j, 3, 0] * u + dseg[j, 1, 0]
    d2y = dseg[j, 3, 1] * u + dseg[j, 1, 1]
    return d1x, d1y, d2x, d2y
