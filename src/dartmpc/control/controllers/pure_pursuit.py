"""Baseline controller: delay-unaware pure pursuit on the racing line + PI speed control.

Steering (Coulter 1992): from the rear axle, aim at the reference point a look-ahead distance
L_d = max(ld_min, ld_gain * v) ahead (m, along the reference from the vehicle's foot point);
with alpha the angle of that point relative to the heading and l_d its distance,
delta = atan(L kappa), kappa = 2 sin(alpha) / l_d (L = wheelbase), plus an optional yaw-rate
damping term k_yaw (v kappa - r) (k_yaw in s; 0 = plain pure pursuit).

Speed: PI control of the pedal to a velocity profile read ``speed_preview`` seconds ahead, times
``speed_scale``, with integrator clamping. The profile is the racing line's, re-solved with the
friction scaled by ``grip`` and the brake force by ``brake_max`` when either is < 1
(:func:`dartmpc.planning.velocity.line_speed_profile`). Braking is limited to pedal >= -brake_max; with
``traction_cap`` the drive pedal is capped at sqrt(1 - (|v_x r| / (grip mu g))^2)
(friction circle, from the measured yaw rate and the nominal mu).

The plan is the command held for ``hold_s`` seconds from the observation time; the controller
knows nothing about delays (compute_bound() is 0, ``compensation`` is ignored).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from types import MappingProxyType

import numpy as np

from dartmpc.control.base import Observation, Plan
from dartmpc.errors import ConfigError
from dartmpc.validate import build_settings


@dataclass(frozen=True)
class PurePursuitConfig:
    """Gains and settings. ld_gain in s, ld_min in m, kp per (m/s), ki per m, hold_s in s."""

    ld_gain: float = 0.55
    ld_min: float = 6.0
    kp: float = 0.5
    ki: float = 0.05
    i_max: float = 5.0
    speed_scale: float = 0.9
    speed_preview: float = 0.4
    hold_s: float = 0.5
    brake_max: float = 0.3
    traction_cap: bool = True
    k_yaw: float = 0.05
    grip: float = 0.6

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool):
                continue
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"pure-pursuit setting {f.name} must be a number >= 0")
        if self.hold_s <= 0 or self.ld_min <= 0 or self.speed_scale <= 0:
            raise ConfigError("pure-pursuit hold_s, ld_min and speed_scale must be > 0")
        if self.brake_max > 1.0:
            raise ConfigError("pure-pursuit brake_max must be in [0, 1]")
        if not 0.0 < self.grip <= 1.0:
            raise ConfigError("pure-pursuit grip must be in (0, 1]")

    @classmethod
    def from_mapping(cls, cfg) -> PurePursuitConfig:
        """Build from a mapping; unknown keys raise ConfigError naming the key."""
        return build_settings(cls, dict(cfg or {}), "pure-pursuit")


class PurePursuit:
    """Pure pursuit + PI speed controller (implements :class:`dartmpc.control.base.Controller`).

    ``reference`` is the racing line as a Track, ``speed_at(s)`` its velocity profile (m/s) on
    the same arc length, ``vehicle`` the controller's VehicleParams (lf, lr, delta_max).
    """

    name = "pure-pursuit"
    cycle_period: float | None = None   # delay-unaware: the next cycle when the previous ends

    def __init__(self, reference, speed_at, vehicle, config: PurePursuitConfig | None = None):
        self.reference = reference
        self.speed_at = speed_at
        self.config = config or PurePursuitConfig()
        self.lr = float(vehicle.lr)
        self.wheelbase = float(vehicle.lf + vehicle.lr)
        self.delta_max = float(vehicle.delta_max)
        self.a_grip = float(vehicle.mu) * 9.81 * self.config.grip
        self.reset(0)

    def reset(self, seed: int) -> None:
        """Clear the speed integrator (the controller is deterministic; seed unused)."""
        self._integral = 0.0
        self._t_prev: float | None = None

    def plan(self, obs: Observation) -> Plan:
        """Steering and pedal for ``obs``, held for ``hold_s`` from ``obs.t``."""
        c = self.config
        x, y, psi, vx = (float(v) for v in obs.state[:4])
        v = max(vx, 0.0)
        ld = max(c.ld_min, c.ld_gain * v)
        st = float(self.reference.wrap(obs.s + ld))
        tx, ty = (float(q) for q in np.asarray(self.reference.position(st)).reshape(2))
        rx, ry = x - self.lr * math.cos(psi), y - self.lr * math.sin(psi)
        dx, dy = tx - rx, ty - ry
        alpha = math.atan2(dy, dx) - psi
        dist = max(math.hypot(dx, dy), 1e-3)
        kappa = 2.0 * math.sin(alpha) / dist
        delta = math.atan(self.wheelbase * kappa) + c.k_yaw * (v * kappa - float(obs.state[5]))
        delta = min(max(delta, -self.delta_max), self.delta_max)

        s_prev = float(self.reference.wrap(obs.s + c.speed_preview * v))
        v_ref = c.speed_scale * float(np.asarray(self.speed_at(s_prev)).reshape(-1)[0])
        err = v_ref - vx
        if self._t_prev is not None:
            dt = max(0.0, obs.t - self._t_prev)
            self._integral = min(max(self._integral + err * dt, -c.i_max), c.i_max)
        self._t_prev = obs.t
        share = 1.0
        if c.traction_cap:
            # friction circle: the drive force gets only the grip that cornering leaves
            a_lat = abs(vx * float(obs.state[5]))
            share = math.sqrt(max(0.0, 1.0 - min(1.0, a_lat / self.a_grip) ** 2))
        pedal = min(max(c.kp * err + c.ki * self._integral, -c.brake_max), share)
        return Plan(
            t_start=obs.t, dt=c.hold_s, u=np.array([[delta, pedal]]),
            info=MappingProxyType({"status": "ok", "v_ref": v_ref, "lookahead_m": ld}),
            start_on_arrival=True,
        )

    def observe_compute_time(self, t_c: float) -> None:
        """Ignored: pure pursuit is delay-unaware."""

    def compute_bound(self) -> float:
        """0: the controller assumes no computation delay."""
        return 0.0

    def feedback_state(self, obs: Observation) -> np.ndarray:
        """Not used (plans carry no K); returns the raw measured state."""
        return np.asarray(obs.state, dtype=float)
