"""The two-gain pedal map between the car's pedal and the controller model's.

The controller model integrates ``v̇ = K_p p − K_f v`` with one gain ``K_p`` (m/s² per unit
pedal); the calibration also fits the pedal on drive (p ≥ 0) and brake (p ≤ 0) alone,
``K_p_drive`` and ``K_p_brake`` (m/s² per unit pedal). A QP and a rollout on the model use the
*model's* pedal ``p_m = p · K_p_side / K_p`` (so ``K_p p_m`` is the side's calibrated
acceleration); plans carry the *car's* pedal ``p`` in [−1, 1]. Plan A's QP and Plan B's guard
(rollout and QP) map with :class:`PedalMap`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class PedalMap:
    """Model pedal per unit of the car's pedal: ``drive`` (p ≥ 0), ``brake`` (p < 0); both
    1.0: the one-gain model (model pedal = car pedal)."""

    drive: float = 1.0
    brake: float = 1.0

    @classmethod
    def from_gains(cls, gains: tuple[float, float] | None, K_p: float) -> PedalMap:
        """From the calibrated ``(K_p_drive, K_p_brake)`` (m/s² per unit pedal) and the
        model's ``K_p``; None: the one-gain map."""
        if gains is None:
            return cls()
        return cls(float(gains[0]) / K_p, float(gains[1]) / K_p)

    @property
    def gains(self) -> tuple[float, float]:
        """``(drive, brake)``."""
        return self.drive, self.brake

    def model_pedal(self, p: ArrayLike) -> NDArray:
        """The car's pedal → the model's (elementwise)."""
        p = np.asarray(p, dtype=float)
        return p * np.where(p >= 0, self.drive, self.brake)

    def to_model(self, U: NDArray) -> NDArray:
        """Commands ``[δ, car pedal]`` (N, 2) → ``[δ, model pedal]`` (a copy)."""
        U = np.array(U, dtype=float)
        U[:, 1] = self.model_pedal(U[:, 1])
        return U

    def to_car(self, U: NDArray) -> NDArray:
        """Commands ``[δ, model pedal]`` (N, 2) → ``[δ, car pedal]``, the pedal clipped to
        [−1, 1] (a copy)."""
        U = np.array(U, dtype=float)
        p = U[:, 1]
        np.clip(p / np.where(p >= 0, self.drive, self.brake), -1.0, 1.0, out=p)
        return U


def calibrated_gains(identified: Any) -> tuple[float, float] | None:
    """``(K_p_drive, K_p_brake)`` (m/s² per unit pedal) of a calibration (a mapping or an
    object with those attributes), or None when it lacks either."""
    get = identified.get if isinstance(identified, Mapping) else (
        lambda k: getattr(identified, k, None))
    gains = get("K_p_drive"), get("K_p_brake")
    return None if None in gains else (float(gains[0]), float(gains[1]))


ONE_GAIN = PedalMap()
"""The one-gain model's map (model pedal = car pedal)."""
