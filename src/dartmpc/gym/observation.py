"""The environments' observation vector and action scaling (layout in :data:`OBS_FIELDS`).

The observation is built from the measurement the simulator hands a controller at a
high-level cycle start (:class:`~dartmpc.control.base.Observation`, the true plant state plus
the scenario's measurement noise) and is clipped to the documented bounds. Frenet quantities
refer to the controller's reference line (the racing line) unless they say "centre line".
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dartmpc.control.base import Observation
from dartmpc.control.learned.policy import DEFAULT_FEATURES, FeatureConfig, features

#: Opponents in the observation: the ``MAX_OPPONENTS`` nearest along the line within
#: ``OPPONENT_RANGE_M`` (m) ahead or behind; empty slots are zeros with ``present`` 0.
MAX_OPPONENTS, OPPONENT_RANGE_M = 2, 200.0

#: (name, low, high, meaning) of each entry, in order.
OBS_FIELDS: tuple[tuple[str, float, float, str], ...] = (
    ("dx", -200.0, 200.0, "policy feature: target waypoint ahead in the body frame, x fwd (m)"),
    ("dy", -200.0, 200.0, "policy feature: target waypoint in the body frame, y left (m)"),
    ("dtheta", -math.pi, math.pi, "policy feature: waypoint heading - ego heading (rad)"),
    ("v_ego", -100.0, 100.0, "policy feature: longitudinal speed v_x (m/s)"),
    ("v_target", 0.0, 100.0, "policy feature: speed profile at the waypoint (m/s)"),
    ("e1", -50.0, 50.0, "lateral offset from the racing line (m, + left)"),
    ("e2", -math.pi, math.pi, "heading error to the racing line (rad)"),
    ("vy", -100.0, 100.0, "lateral body-frame speed (m/s)"),
    ("yaw_rate", -20.0, 20.0, "yaw rate r (rad/s)"),
    ("steer", -1.0, 1.0, "actual steering angle / delta_max"),
    ("room_left", -50.0, 50.0, "CoG to the left boundary (m; < 0 outside)"),
    ("room_right", -50.0, 50.0, "CoG to the right boundary (m; < 0 outside)"),
    ("curvature", -1.0, 1.0, "racing-line curvature at the ego (1/m)"),
    ("t_c_prev", 0.0, 10.0, "computation time of the previous cycle (s; 0 at the start)"),
    ("progress", 0.0, 1.0, "fraction of the episode's distance covered"),
    *((f"opp{i}_{name}", lo, hi, f"opponent slot {i}: {what}")
      for i in range(MAX_OPPONENTS)
      for name, lo, hi, what in (
          ("ds", -OPPONENT_RANGE_M, OPPONENT_RANGE_M, "arc length ahead of the ego (m)"),
          ("de", -50.0, 50.0, "lateral offset minus the ego's (m)"),
          ("dvs", -100.0, 100.0, "speed along the line minus the ego's v_x (m/s)"),
          ("ve", -100.0, 100.0, "its speed across the line (m/s)"),
          ("present", 0.0, 1.0, "1 if the slot holds an opponent"))),
)
OBS_LOW = np.array([f[1] for f in OBS_FIELDS], dtype=np.float32)
OBS_HIGH = np.array([f[2] for f in OBS_FIELDS], dtype=np.float32)
#: Slice of the policy features ξ (the input of a Plan B policy) in the observation.
FEATURES = slice(0, 5)


def action_to_command(action: NDArray, delta_max: float) -> tuple[float, float]:
    """Env action (normalised [steer / delta_max, pedal], clipped to [-1, 1]²) → command
    [δ (rad), p]. Expects finite values (the env brakes on a non-finite action)."""
    a = np.clip(np.asarray(action, dtype=float).reshape(2), -1.0, 1.0)
    return float(a[0]) * delta_max, float(a[1])


def command_to_action(u: NDArray, delta_max: float) -> NDArray:
    """Command [δ (rad), p] → the env's normalised action (float32, clipped to [-1, 1]²)."""
    u = np.asarray(u, dtype=float).reshape(2)
    return np.clip(np.array([u[0] / delta_max, u[1]]), -1.0, 1.0).astype(np.float32)


class ObservationBuilder:
    """Observation vectors (float32, :data:`OBS_FIELDS`) of one environment.

    ``reference`` the racing line as a Track, ``track`` the circuit (boundaries),
    ``speed_at(s)`` the speed profile of the policy features (m/s), ``delta_max`` (rad).
    """

    def __init__(self, reference: Any, track: Any, speed_at: Callable[[NDArray], NDArray],
                 delta_max: float, feature_cfg: FeatureConfig = DEFAULT_FEATURES) -> None:
        self.reference, self.track, self.speed_at = reference, track, speed_at
        self.delta_max = float(delta_max)
        self.feature_cfg = feature_cfg
        self._L = float(reference.length)
        self._closed = bool(getattr(reference, "closed", True))

    def build(self, obs: Observation, t_c_prev: float, progress: float) -> NDArray:
        """The observation vector of the measurement ``obs`` (see :data:`OBS_FIELDS`)."""
        x = np.asarray(obs.state, dtype=float)
        xi = features(obs.s, obs.e1, obs.e2, float(x[3]), self.reference, self.speed_at,
                      self.feature_cfg)[0]
        s_c, e_c = (float(np.asarray(v).reshape(-1)[0])
                    for v in self.track.to_frenet(x[None, :2]))
        wl = float(np.asarray(self.track.width_left(s_c)).reshape(-1)[0])
        wr = float(np.asarray(self.track.width_right(s_c)).reshape(-1)[0])
        kappa = float(np.asarray(self.reference.curvature(obs.s)).reshape(-1)[0])
        out = [*xi, obs.e1, obs.e2, x[4], x[5], x[6] / self.delta_max, wl - e_c, wr + e_c,
               kappa, t_c_prev, progress]
        out += self._opponents(obs, float(x[3]))
        v = np.nan_to_num(np.asarray(out, dtype=float), nan=0.0)
        return np.clip(v, OBS_LOW, OBS_HIGH).astype(np.float32)

    def _opponents(self, obs: Observation, vx: float) -> list[float]:
        rows = []
        for o in obs.opponents:
            ds = o.s - obs.s
            if self._closed:
                ds = (ds + 0.5 * self._L) % self._L - 0.5 * self._L
            if abs(ds) <= OPPONENT_RANGE_M:
                rows.append((abs(ds), [ds, o.e - obs.e1, o.vs - vx, o.ve, 1.0]))
        rows.sort(key=lambda r: r[0])
        flat = [v for _, r in rows[:MAX_OPPONENTS] for v in r]
        return flat + [0.0] * (5 * MAX_OPPONENTS - len(flat))
