"""The controller-side axle tyre model: the simplified magic formula (no curvature factor).

``F(α) = D sin(C atan(B α))`` with ``B = C_α / (C D)``, so that the slope at zero slip is the
linear cornering stiffness ``C_α`` (N/rad) identified at small slip; ``D`` is the axle's peak
lateral force (N) and ``C`` the shape factor (−, 1 < C < 2: the force peaks at
``α = tan(π / (2 C)) / B`` and falls to ``D sin(C π / 2)`` at large slip). Racing MPCs use
this form with fitted ``B, C, D`` (e.g. Liniger et al., "Optimization-based autonomous racing
of 1:43 scale RC cars", 2015); the plant's Pacejka tyres add a curvature factor ``E``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def magic_formula(alpha: ArrayLike, C_alpha: float, D: float, shape: float
                  ) -> tuple[NDArray, NDArray]:
    """Force ``F(α)`` (N) and slope ``dF/dα`` (N/rad) at slip angles ``alpha`` (rad)."""
    a = np.asarray(alpha, dtype=float)
    B = C_alpha / (shape * D)
    ba = B * a
    theta = shape * np.arctan(ba)
    return D * np.sin(theta), C_alpha * np.cos(theta) / (1.0 + ba * ba)
