"""Velocity profile along a path under a velocity-dependent ggv diagram.

Forward pass (acceleration) and backward pass (braking) on a curvature profile, the standard
quasi-steady-state lap-time scheme (Heilmeier et al. 2020, velocity profile of the
minimum-curvature pipeline):

* lateral limit ``ay_max(v) = mu (g + c_down v^2 / m)`` (optional aerodynamic downforce);
* tyre longitudinal force from the friction ellipse, either of the point mass,
  ``F_tyre = mu m g_eff sqrt(1 - (ay / ay_max)^2)``, or — when ``axles`` is given (the racing
  line's profile) — of each axle with its share of the lateral force, the drive / brake split
  and the longitudinal load transfer (:class:`dartmpc.vehicle.traction.TractionLimits`), so
  that the profile is one the car can drive: with a rear-biased load under braking and rear
  drive the first axle to saturate limits the whole car;
* drive force ``min(F_tyre, F_drive_max, P_max / v)``, brake force ``min(F_tyre, F_brake_max)``;
* drag ``c_drag v^2`` and rolling resistance ``c_roll`` oppose the motion in both passes;
* speed cap ``v_max``.

Units: SI (m, s, m/s, m/s^2, N, W, kg); curvature in 1/m, sign ignored.
Closed paths are solved exactly periodic: the passes start at the point of the lowest
cornering-speed limit, whose speed is that limit on the periodic solution, so the profile's start
and end speeds agree without iterating laps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dartmpc.errors import ConfigError
from dartmpc.vehicle.traction import TractionLimits

G = 9.81  # gravitational acceleration, m/s^2


@dataclass(frozen=True)
class AccelLimits:
    """ggv limits of a vehicle (SI units). Defaults: the race car (RACE_CAR)."""

    m: float = 1300.0  # mass, kg
    mu: float = 1.4  # tyre-road friction coefficient
    F_drive_max: float = 1.0 * 1300.0 * G  # maximum drive force at the wheels, N
    P_max: float = 450e3  # maximum drive power, W
    F_brake_max: float = 1.4 * 1300.0 * G  # maximum brake force, N
    c_drag: float = 0.54  # aerodynamic drag, N/(m/s)^2
    c_roll: float = 0.0  # rolling resistance, N
    c_down: float = 0.0  # aerodynamic downforce, N/(m/s)^2
    v_max: float = 80.0  # speed cap, m/s
    axles: TractionLimits | None = None  # per-axle friction ellipses (None: point mass)
    steer_rate_max: float = math.inf  # steering rate the profile may ask for, rad/s
    wheelbase: float = 2.7  # m, for the steering-rate cap

    def __post_init__(self) -> None:
        for name in ("m", "mu", "F_drive_max", "P_max", "F_brake_max", "v_max"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"AccelLimits.{name} must be > 0, got {getattr(self, name)}")
        if not (self.steer_rate_max > 0 and self.wheelbase > 0):
            raise ConfigError("AccelLimits.steer_rate_max and wheelbase must be > 0")
        for name in ("c_drag", "c_roll", "c_down"):
            if getattr(self, name) < 0:
                raise ConfigError(f"AccelLimits.{name} must be >= 0, got {getattr(self, name)}")

    @classmethod
    def from_vehicle(cls, params: Any, *, axles: bool = False,
                     **overrides: float) -> AccelLimits:
        """Limits from a ``dartmpc.vehicle.VehicleParams`` (fields m, mu, F_drive_max, P_max,
        F_brake_max, c_drag, c_roll, v_max; ``c_down`` if present); ``overrides`` win.

        ``axles``: bound the longitudinal force by each axle's friction ellipse
        (:class:`~dartmpc.vehicle.traction.TractionLimits` from the vehicle's axle layout at the
        limits' friction ``mu``; needs ``h_cg`` and no downforce) instead of the point mass."""
        fields: dict[str, Any] = {
            name: float(getattr(params, name))
            for name in cls.__dataclass_fields__
            if name != "axles" and hasattr(params, name)
        }
        fields.update(overrides)
        if axles:
            if fields.get("c_down", 0.0) != 0.0 or not hasattr(params, "h_cg"):
                raise ConfigError("AccelLimits: axle limits need h_cg and no downforce")
            fields["axles"] = TractionLimits.from_vehicle(params, scale=1.0, mu=fields["mu"],
                                                          m=fields["m"])
        return cls(**fields)

    def ay_max(self, v: ArrayLike) -> NDArray[np.float64]:
        """Maximum lateral acceleration at speed ``v`` (m/s^2)."""
        v = np.asarray(v, dtype=float)
        return self.mu * (G + self.c_down * v**2 / self.m)

    def _tyre_force(self, v: NDArray[np.float64], kappa: NDArray[np.float64],
                    drive: bool) -> NDArray:
        if self.axles is not None:
            ay = v * v * np.abs(kappa)
            return self.m * (self.axles.drive_accel(ay) if drive else self.axles.brake_accel(ay))
        ay_max = self.ay_max(v)
        ratio = np.minimum(v**2 * np.abs(kappa) / ay_max, 1.0)
        return self.m * ay_max * np.sqrt(1.0 - ratio**2)

    def ax_max(self, v: ArrayLike, kappa: ArrayLike = 0.0) -> NDArray[np.float64]:
        """Largest forward acceleration at speed ``v`` on curvature ``kappa`` (m/s^2)."""
        v = np.asarray(v, dtype=float)
        kappa = np.asarray(kappa, dtype=float)
        drive = np.minimum(self.F_drive_max, self.P_max / np.maximum(v, 1e-3))
        force = np.minimum(self._tyre_force(v, kappa, True), drive)
        return (force - self.c_drag * v**2 - self.c_roll) / self.m

    def ax_min(self, v: ArrayLike, kappa: ArrayLike = 0.0) -> NDArray[np.float64]:
        """Strongest deceleration at speed ``v`` on curvature ``kappa`` (m/s^2, negative)."""
        v = np.asarray(v, dtype=float)
        kappa = np.asarray(kappa, dtype=float)
        force = np.minimum(self._tyre_force(v, kappa, False), self.F_brake_max)
        return -(force + self.c_drag * v**2 + self.c_roll) / self.m

    def corner_speed(self, kappa: ArrayLike) -> NDArray[np.float64]:
        """Steady-state cornering speed limit ``v^2 |kappa| = ay_max(v)``, capped at v_max.

        With ``axles``: the highest speed at which the driven axles still carry, on top of the
        corner, the drive force that holds the speed against drag and rolling resistance
        (bisection; at high speed the rear's share of the corner plus drag saturates first)."""
        k = np.abs(np.asarray(kappa, dtype=float))
        denom = k - self.mu * self.c_down / self.m
        with np.errstate(divide="ignore", invalid="ignore"):
            v = np.where(denom > 0, np.sqrt(self.mu * G / np.where(denom > 0, denom, 1.0)), np.inf)
        v = np.minimum(v, self.v_max)
        if self.axles is None:
            return v
        lo, hi = np.zeros_like(v), v.copy()
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            ok = self.axles.drive_accel(mid**2 * k) * self.m >= self.c_drag * mid**2 + self.c_roll
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        ok_top = self.axles.drive_accel(v**2 * k) * self.m >= self.c_drag * v**2 + self.c_roll
        return np.where(ok_top, v, lo)


@dataclass(frozen=True, eq=False)
class VelocityProfile:
    """Speed and acceleration at the path samples, and the time to drive the path."""

    vx: NDArray[np.float64]  # m/s at each sample
    ax: NDArray[np.float64]  # m/s^2 at each sample (forward difference towards the next sample)
    lap_time: float  # s, whole path (closed: one lap back to the first sample)


def _passes(
    ds: NDArray, kappa: NDArray, v_lim: NDArray, lim: AccelLimits, v0: float, v_end: float
) -> NDArray:
    """Forward then backward pass over ``len(kappa)`` samples with ``ds[i]`` from i to i+1."""
    n = len(kappa)
    v = v_lim.copy()
    v[0] = min(v[0], v0)
    for i in range(n - 1):
        a = float(lim.ax_max(v[i], kappa[i]))
        v[i + 1] = min(v[i + 1], np.sqrt(max(v[i] ** 2 + 2.0 * a * ds[i], 0.0)))
    v[-1] = min(v[-1], v_end)
    for i in range(n - 2, -1, -1):
        d = -float(lim.ax_min(v[i + 1], kappa[i + 1]))
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2.0 * d * ds[i]))
    return v


def _steer_rate_cap(s: NDArray, kappa: NDArray, lim: AccelLimits, closed: bool,
                    length: float | None) -> NDArray:
    """Speed cap (m/s) from the steering rate: steer_rate_max / (wheelbase |dκ/ds|)."""
    if closed and length is not None:
        ss = np.r_[s[-1] - length, s, s[0] + length]
        kk = np.r_[kappa[-1], kappa, kappa[0]]
        dk = np.gradient(kk, ss)[1:-1]
        dk = np.convolve(np.r_[dk[-2:], dk, dk[:2]], np.ones(5) / 5, mode="valid")
    else:
        dk = np.convolve(np.gradient(kappa, s), np.ones(5) / 5, mode="same")
    with np.errstate(divide="ignore"):
        return lim.steer_rate_max / (lim.wheelbase * np.abs(dk))


def velocity_profile(
    s: ArrayLike,
    kappa: ArrayLike,
    limits: AccelLimits | None = None,
    *,
    closed: bool,
    length: float | None = None,
    v_start: float | None = None,
    v_end: float | None = None,
) -> VelocityProfile:
    """Velocity profile on samples at arc lengths ``s`` (m, increasing) with curvature ``kappa``.

    Closed paths need ``length`` (the lap length, > s[-1]); the profile is periodic.
    Open paths start at ``v_start`` and end at ``v_end`` (None: free, i.e. flying start / no
    stop). With a finite ``limits.steer_rate_max`` the speed is also capped where following
    the curvature changes would need more steering rate: ``v wheelbase |dκ/ds| ≤
    steer_rate_max`` (dκ/ds by central differences, averaged over 5 samples).
    """
    lim = limits or AccelLimits()
    s = np.asarray(s, dtype=float)
    kappa = np.asarray(kappa, dtype=float)
    if s.ndim != 1 or s.shape != kappa.shape or len(s) < 2:
        raise ConfigError("velocity_profile needs 1-D s and kappa of equal length >= 2")
    ds = np.diff(s)
    if np.any(ds <= 0):
        raise ConfigError("velocity_profile needs strictly increasing s")
    v_lim = lim.corner_speed(kappa)
    if math.isfinite(lim.steer_rate_max):
        v_lim = np.minimum(v_lim, _steer_rate_cap(s, kappa, lim, closed, length))
    if closed:
        if length is None or length <= s[-1]:
            raise ConfigError("a closed velocity profile needs length > s[-1]")
        ds = np.append(ds, length - s[-1])
        k0 = int(np.argmin(v_lim))
        order = np.r_[np.arange(k0, len(s)), np.arange(0, k0), k0]
        v_ring = _passes(ds[order[:-1]], kappa[order], v_lim[order], lim, v_lim[k0], v_lim[k0])
        vx = np.empty_like(v_lim)
        vx[order[:-1]] = v_ring[:-1]
        v_next = np.roll(vx, -1)
    else:
        v0 = np.inf if v_start is None else float(v_start)
        v1 = np.inf if v_end is None else float(v_end)
        vx = _passes(ds, kappa, v_lim, lim, v0, v1)
        v_next = np.append(vx[1:], vx[-1])
        ds = np.append(ds, 1.0)
    ax = (v_next**2 - vx**2) / (2.0 * ds)
    seg = (ds / np.maximum(0.5 * (vx + v_next), 1e-6))
    lap_time = float(np.sum(seg if closed else seg[:-1]))
    if not closed:
        ax[-1] = ax[-2]
    return VelocityProfile(vx=vx, ax=ax, lap_time=lap_time)


def line_speed_profile(line: Any, vehicle: Any, *, grip: float = 1.0, brake: float = 1.0,
                       axles: bool = False, steer_rate: float = math.inf,
                       length: float | None = None) -> InterpProfile:
    """``v(s)`` (m/s) on a racing line (``RacingLine``: ``s``, ``kappa``, ``length``,
    ``track.closed``) re-solved with the friction of ``vehicle`` times ``grip``, its brake force
    times ``brake``, the axles' friction ellipses (``axles``) and the steering rate
    ``steer_rate`` (rad/s) — the speed reference of every controller (a grip margin below the
    racing line's own profile).

    Closed lines: periodic with period ``length`` (default ``line.length``; a controller that
    measures ``s`` on ``line.as_reference()`` passes that track's length). Open lines: solved
    open (flying start, no stop) and held at the end values outside ``[0, s[-1]]``.
    """
    lim = AccelLimits.from_vehicle(vehicle, axles=axles, F_brake_max=brake * vehicle.F_brake_max,
                                   mu=grip * vehicle.mu, steer_rate_max=steer_rate)
    s_line = np.asarray(line.s, dtype=float)
    if not bool(line.track.closed):
        v_open = velocity_profile(s_line, line.kappa, lim, closed=False).vx
        return InterpProfile(s_line, v_open, float(line.length), closed=False)
    L = float(line.length if length is None else length)
    prof = velocity_profile(s_line, line.kappa, lim, closed=True, length=L)
    return InterpProfile(np.append(s_line, L), np.append(prof.vx, prof.vx[0]), L, closed=True)


class InterpProfile:
    """``v(s)``: ``np.interp`` on knots ``s_knots`` / ``v_knots`` (m, m/s), ``s`` taken modulo
    ``length`` when ``closed`` (else held at the end values). The knots are public for
    compiled evaluations (:func:`dartmpc.control.model.kernels.policy_rollout_mlp`)."""

    def __init__(self, s_knots: ArrayLike, v_knots: ArrayLike, length: float,
                 closed: bool) -> None:
        self.s_knots = np.ascontiguousarray(s_knots, dtype=float)
        self.v_knots = np.ascontiguousarray(v_knots, dtype=float)
        self.length, self.closed = float(length), bool(closed)

    def __call__(self, s: ArrayLike) -> NDArray:
        s = np.asarray(s, dtype=float)
        return np.interp(np.mod(s, self.length) if self.closed else s, self.s_knots,
                         self.v_knots)


def profile_vehicle(vehicle: Any, calibration: Any) -> tuple[Any, float]:
    """The spec sheet for the speed profile and the steering rate (rad/s) it may ask for:
    the calibration's (friction capped by the calibrated grip, share of the calibrated
    steering-rate limit) when it has them, else ``vehicle`` without a rate cap."""
    if hasattr(calibration, "controller_vehicle"):
        return calibration.controller_vehicle(), float(calibration.steer_rate_limit())
    return vehicle, float("inf")
