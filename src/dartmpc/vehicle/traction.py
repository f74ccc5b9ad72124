"""Friction-ellipse limits on the longitudinal force of a two-axle car (quasi-steady state).

A point-mass ggv diagram lets the whole car's friction carry the drive force at a corner exit;
a rear-wheel-drive car has only its rear axle for it, and that axle already carries its share
of the corner. This module gives, for a lateral acceleration ``a_y``, the largest drive and
brake accelerations that keep every axle inside its friction ellipse (the racing line's
velocity profile uses them, :meth:`dartmpc.planning.velocity.AccelLimits.from_vehicle`):

* lateral force split by the steady-state moment balance ``F_yf = m a_y l_r / L``,
  ``F_yr = m a_y l_f / L``;
* vertical loads with longitudinal load transfer ``F_zf = m (g l_r − a_x h) / L``,
  ``F_zr = m (g l_f + a_x h) / L`` (a_x > 0 accelerating);
* axle i may carry ``F_xi ≤ sqrt((μ' F_zi)² − F_yi²)`` with ``μ' = scale · μ``; drive and brake
  forces are split by the vehicle's drive / brake shares, so the total force is limited by the
  first axle to saturate. The load transfer depends on the force itself: per axle the bound
  is the first root of a quadratic in a (exact, vectorised).

Units: SI (m, s, N, kg); results are accelerations ``F / m`` (m/s², ≥ 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dartmpc.errors import ConfigError
from dartmpc.vehicle.params import G


@dataclass(frozen=True)
class TractionLimits:
    """Axle layout and friction of the friction-ellipse bound.

    m (kg), mu (-), lf / lr (m, CoG to the axles), h_cg (m), drive_front_share /
    brake_front_share (0..1, share of the drive / brake force on the front axle), scale: share
    of the friction that may be used (0 < scale <= 1).
    """

    m: float
    mu: float
    lf: float
    lr: float
    h_cg: float
    drive_front_share: float
    brake_front_share: float
    scale: float = 1.0

    def __post_init__(self) -> None:
        if not (self.m > 0 and self.mu > 0 and self.lf > 0 and self.lr > 0 and self.h_cg >= 0):
            raise ConfigError("TractionLimits: m, mu, lf, lr must be > 0 and h_cg >= 0")
        if not 0 < self.scale <= 1:
            raise ConfigError(f"TractionLimits.scale must be in (0, 1], got {self.scale}")
        for name in ("drive_front_share", "brake_front_share"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"TractionLimits.{name} must be in [0, 1]")

    @classmethod
    def from_vehicle(cls, vehicle: Any, scale: float = 1.0, **overrides: float) -> TractionLimits:
        """From a :class:`dartmpc.vehicle.VehicleParams`; ``overrides`` replace fields."""
        kw: dict[str, float] = {
            "m": vehicle.m, "mu": vehicle.mu, "lf": vehicle.lf, "lr": vehicle.lr,
            "h_cg": vehicle.h_cg, "drive_front_share": vehicle.drive_front_share,
            "brake_front_share": vehicle.brake_front_share, "scale": scale}
        kw.update(overrides)
        return cls(**kw)

    def accel_bounds_ay(self, ay: ArrayLike) -> tuple[NDArray, NDArray]:
        """Largest drive and brake accelerations (m/s², both ≥ 0) at lateral acceleration
        ``ay`` (m/s², sign ignored), elementwise."""
        return self.drive_accel(ay), self.brake_accel(ay)

    def drive_accel(self, ay: ArrayLike) -> NDArray:
        """Largest drive acceleration (m/s², ≥ 0) at lateral acceleration ``ay`` (m/s²)."""
        ay = np.abs(np.asarray(ay, dtype=float))
        return np.minimum(self._axle(ay, self.drive_front_share, self.lr, -1.0),
                          self._axle(ay, 1.0 - self.drive_front_share, self.lf, 1.0))

    def brake_accel(self, ay: ArrayLike) -> NDArray:
        """Largest brake deceleration (m/s², ≥ 0) at lateral acceleration ``ay`` (m/s²)."""
        ay = np.abs(np.asarray(ay, dtype=float))
        return np.minimum(self._axle(ay, self.brake_front_share, self.lr, 1.0),
                          self._axle(ay, 1.0 - self.brake_front_share, self.lf, -1.0))

    def _axle(self, ay: NDArray, share: float, arm: float, gain: float) -> NDArray:
        """Largest a ≥ 0 (m/s²) with ``(share m a)² + F_y² ≤ (μ' F_z(a))²`` on one axle,
        ``F_y = m ay arm / L``, ``F_z(a) = m (g arm + gain h a) / L`` (gain +1: the axle gains
        load with a; :func:`axle_room`). Units: m/s²; ``inf`` when the axle never limits."""
        L = self.lf + self.lr
        peak = self.scale * self.mu * self.m * G * arm / L   # μ' F_z at a = 0
        return axle_room(self.m * ay * arm / L, peak, share * self.m,
                         gain * self.h_cg / (G * arm))

    def accel_bounds(self, vx: ArrayLike, kappa: ArrayLike) -> tuple[NDArray, NDArray]:
        """The same bounds on a path: ``a_y = vx² |kappa|`` (m/s, 1/m)."""
        vx = np.asarray(vx, dtype=float)
        return self.accel_bounds_ay(vx * vx * np.abs(np.asarray(kappa, dtype=float)))


def axle_room(F_y: ArrayLike, peak: float, mass_part: float, slope: float) -> NDArray:
    """Largest acceleration magnitude ``a`` ≥ 0 (m/s²) with ``(mass_part a)² + F_y² ≤
    (peak (1 + slope a))²``: an axle carrying ``mass_part`` (kg) of the longitudinal force
    ``m a`` and the lateral force ``F_y`` (N) inside its friction ``peak`` (N, at the static
    load) scaled by its load ratio ``1 + slope a`` (``slope`` in 1/(m/s²): the longitudinal
    load transfer, negative for the axle it unloads). The first crossing of the quadratic from
    a = 0 (exact, vectorised): 0 when ``F_y`` alone saturates the axle, ``inf`` when it never
    limits, at most the lift-off ``-1/slope``."""
    F_y = np.asarray(F_y, dtype=float)
    A, B, peak2 = axle_quadratic(peak, mass_part, slope)
    C = F_y * F_y - peak2
    disc = B * B - 4.0 * A * C
    root = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        if A > 0:
            a = (-B + root) / (2.0 * A)
        elif A < 0:
            smaller = (-B + root) / (2.0 * A)
            a = np.where((disc > 0) & (smaller >= 0), smaller, np.inf)
        else:
            a = np.full_like(F_y, np.inf) if B <= 0 else -C / B
    a = np.where(C > 0, 0.0, a)
    if slope < 0:
        a = np.minimum(a, -1.0 / slope)                # the axle would lift off
    return np.maximum(a, 0.0)


def axle_quadratic(peak: float, mass_part: float, slope: float) -> tuple[float, float, float]:
    """The coefficients ``(A, B, peak²)`` of :func:`axle_room`'s quadratic ``A a² + B a + C``
    (``C = F_y² − peak²``; arguments as there)."""
    return mass_part * mass_part - (peak * slope) ** 2, -2.0 * peak * peak * slope, peak * peak


def axle_room_scalar(F_y: float, A: float, B: float, peak2: float, slope: float) -> float:
    """:func:`axle_room` of one lateral force ``F_y`` (N) from its quadratic's coefficients
    (:func:`axle_quadratic`): the same arithmetic in floats, NaN propagated as numpy does —
    the source of the compiled traction limits (:mod:`dartmpc.control.model.kernels`; tested
    equal to :func:`axle_room`)."""
    C = F_y * F_y - peak2
    disc = B * B - 4.0 * A * C
    root = math.sqrt(disc if (disc >= 0.0 or disc != disc) else 0.0)
    if A > 0:
        a = (-B + root) / (2.0 * A)
    elif A < 0:
        smaller = (-B + root) / (2.0 * A)
        a = smaller if (disc > 0 and smaller >= 0) else math.inf
    else:
        a = math.inf if B <= 0 else -C / B
    if C > 0:
        a = 0.0
    if slope < 0:
        lift = -1.0 / slope
        a = a if (a <= lift or a != a) else lift      # np.minimum
    return a if (a >= 0.0 or a != a) else 0.0         # np.maximum
