"""Measured grip: a car that finds less friction than it was told gets less lateral force
from its tyres than their slip angles ask for, while they give less than the grip it believes.

:class:`GripMonitor` watches the measurement stream (PlantState layout: world-frame position
and heading, body-frame velocities, the steering angle) and filters (time constant ``tau``, s)
three accelerations (m/s²):

- achieved: the magnitude of the world-frame velocity's change per second between
  measurements (the friction circle's whole use: braking, driving and cornering), and its
  lateral part (normal to the velocity: the turning the tyres give);
- asked: the lateral acceleration the controller's identified linear tyres (cornering
  stiffnesses, never the plant's) give at the measured slip angles
  ``α_f = δ − (v_y + l_f r) / v_x``, ``α_r = −(v_y − l_r r) / v_x`` (rad; body-frame v_x, v_y
  in m/s, yaw rate r in rad/s): ``|C_f α_f cos δ + C_r α_r| / m``, capped at the identified
  grip ``a_grip``. Tyres that give less than their slip angles ask are short of grip; a car
  that merely turns less than the model's steady-state response to its steering is not (a
  steering reversal whose yaw lags the wheel, a foreign car that understeers more than the
  model: both have small slip angles and read as low grip on the steady-state response:
  ``docs/tuning.md``, "Plan A", its fault reactions).

The grip is low (:attr:`low`; :attr:`grip` = the achieved acceleration, what the tyres give
here) when, for ``hold`` s in a row, the asked acceleration is at least ``min_ask`` ×
``a_grip``, the achieved lateral part below ``low_ratio`` × the asked and the achieved whole
below ``total_share`` × ``a_grip``: a car at its known limit (the whole near ``a_grip``) is
merely saturated, not surprised. It clears when the achieved lateral part is above
``clear_ratio`` × the asked again (while asking), or the whole achieved rises above
``regain`` × what it was when the grip was found low (a car braking straight on the measured
grip asks nothing lateral: the grip comes back as deceleration), after ``max_low`` s (the braking plan asks
only what was measured, so it cannot show more: a grip still low is found again within
``hold``) or below ``min_speed`` m/s. No detection in the stream's first ``warmup`` s (the
filters settle) or below ``min_speed``. A time going backwards or a non-finite sample
restarts the filters.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from dartmpc.errors import ConfigError


class GripMonitor:
    """Low-grip detector on the measurement stream (module docstring).

    Args:
        m, lf, lr, Cf, Cr: the controller's identified mass (kg), axle distances (m) and
            cornering stiffnesses (N/rad).
        a_grip: the identified grip (m/s²) the asked acceleration is capped at.
        tau, hold, warmup, max_low: filter time constant and the times (s) of the module
            docstring; min_speed (m/s).
        min_ask, low_ratio, clear_ratio, total_share, regain: thresholds (−) of the module
            docstring.
    """

    def __init__(self, *, m: float, lf: float, lr: float, Cf: float, Cr: float,
                 a_grip: float, tau: float = 0.1, hold: float = 0.1, min_ask: float = 0.4,
                 low_ratio: float = 0.2, clear_ratio: float = 0.8,
                 total_share: float = 0.75, regain: float = 1.25, warmup: float = 0.5,
                 min_speed: float = 5.0, max_low: float = 1.0) -> None:
        vals = {"m": m, "lf": lf, "lr": lr, "Cf": Cf, "Cr": Cr, "a_grip": a_grip, "tau": tau,
                "hold": hold, "warmup": warmup, "min_speed": min_speed, "max_low": max_low}
        for key, v in vals.items():
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"grip monitor: {key}={v!r} must be finite and > 0")
        if not (0 < low_ratio < clear_ratio <= 1 and 0 < min_ask <= 1
                and 0 < total_share <= 1 and regain > 1):
            raise ConfigError("grip monitor: 0 < low_ratio < clear_ratio <= 1, "
                              "0 < min_ask <= 1, 0 < total_share <= 1, regain > 1")
        self.m, self.lf, self.lr = float(m), float(lf), float(lr)
        self.Cf, self.Cr = float(Cf), float(Cr)
        self.a_grip, self.tau, self.hold = float(a_grip), float(tau), float(hold)
        self.min_ask, self.low_ratio, self.clear_ratio = min_ask, low_ratio, clear_ratio
        self.total_share, self.regain = total_share, float(regain)
        self.warmup, self.min_speed, self.max_low = float(warmup), float(min_speed), float(max_low)
        self.detections = 0
        self.reset()

    def reset(self) -> None:
        """Forget the filters (the detection counter stays: it is the run's)."""
        self._t: float | None = None
        self._v: tuple[float, float] | None = None   # the last world-frame velocity (m/s)
        self._since: float | None = None   # start of the current low-grip evidence
        self._t0: float | None = None      # first sample of the stream
        self._low_from = 0.0               # when the grip was found low
        self.achieved = self.achieved_lat = self.asked = 0.0
        self._found = 0.0                  # achieved acceleration when the grip was found low
        self.low = False

    @property
    def grip(self) -> float | None:
        """The measured grip (m/s²) while :attr:`low`, else None."""
        return self.achieved if self.low else None

    def asked_lateral(self, vx: float, vy: float, r: float, delta: float) -> float:
        """Lateral acceleration (m/s², ≥ 0) the identified linear tyres give at the slip angles
        of body-frame velocities ``vx``, ``vy`` (m/s), yaw rate ``r`` (rad/s) and steering
        ``delta`` (rad), capped at ``a_grip`` (module docstring; ``vx`` taken ≥ 1 m/s)."""
        v = max(vx, 1.0)
        alpha_f = delta - (vy + self.lf * r) / v
        alpha_r = -(vy - self.lr * r) / v
        a = abs(self.Cf * alpha_f * math.cos(delta) + self.Cr * alpha_r) / self.m
        return min(a, self.a_grip)

    def update(self, t: float, state: NDArray) -> None:
        """One measurement ``state`` (PlantState layout) at ``t`` (s); plain floats (a numpy
        call on a 2-vector costs more than the arithmetic)."""
        vals = np.asarray(state, dtype=float).reshape(-1).tolist()
        if len(vals) < 7 or not (math.isfinite(t) and all(map(math.isfinite, vals[2:7]))):
            self.reset()
            return
        psi, vx, vy, r = vals[2], vals[3], vals[4], vals[5]
        c, s = math.cos(psi), math.sin(psi)
        v = (vx * c - vy * s, vx * s + vy * c)   # world-frame velocity (m/s)
        if self._t is None or t < self._t:
            if self._t is not None:
                self.reset()
            self._t, self._v, self._t0 = t, v, t
            return
        dt = t - self._t
        if dt <= 0.0:
            return
        acc = ((v[0] - self._v[0]) / dt, (v[1] - self._v[1]) / dt)
        speed = math.hypot(v[0], v[1])
        a_lat = abs(v[0] * acc[1] - v[1] * acc[0]) / speed if speed > 0.5 else 0.0
        w = 1.0 - math.exp(-dt / self.tau)
        self.achieved += w * (math.hypot(acc[0], acc[1]) - self.achieved)
        self.achieved_lat += w * (a_lat - self.achieved_lat)
        self.asked += w * (self.asked_lateral(vx, vy, r, vals[6]) - self.asked)
        self._t, self._v = t, v
        asking = self.asked >= self.min_ask * self.a_grip
        if not self.low:
            evidence = (asking and self.achieved_lat < self.low_ratio * self.asked
                        and self.achieved < self.total_share * self.a_grip
                        and speed >= self.min_speed and t - self._t0 >= self.warmup)
            if not evidence:
                self._since = None
            elif self._since is None:
                self._since = t
            elif t - self._since >= self.hold:
                self.low, self._since, self._found = True, None, self.achieved
                self._low_from = t
                self.detections += 1
        elif (self.achieved > self.regain * self._found or t - self._low_from >= self.max_low
              or speed < self.min_speed
              or (asking and self.achieved_lat > self.clear_ratio * self.asked)):
            self.low = False

    def counters(self) -> dict[str, int]:
        """``detections``: how often the grip was found low."""
        return {"detections": self.detections}


def identified_grip(params) -> float:
    """The grip (m/s²) a controller's identified :class:`~dartmpc.control.model.dynamics.
    ControllerParams` imply: the axles' peak lateral forces per unit mass (saturating tyres),
    else the acceleration of a full pedal ``K_p``."""
    if params.Fyf_max is not None and params.Fyr_max is not None:
        return (float(params.Fyf_max) + float(params.Fyr_max)) / float(params.m)
    return float(params.K_p)


def grip_monitor_for(params) -> GripMonitor | None:
    """A :class:`GripMonitor` on the identified ``params`` (ControllerParams); None when they
    identify no grip (linear tyres without peak forces, e.g. Plan B's guard model): without a
    grip there is nothing to cap the asked acceleration at, nor to tell a car at its known limit
    from a surprised one (Plan B's linear model on the STD sedan read the understeer of Monza's
    50 m/s flying start as low grip)."""
    if params.Fyf_max is None or params.Fyr_max is None:
        return None
    return GripMonitor(m=params.m, lf=params.lf, lr=params.lr, Cf=params.Cf, Cr=params.Cr,
                       a_grip=identified_grip(params))
