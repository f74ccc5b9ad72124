"""Scripted opponents: vehicles on a lateral offset of the centre line, and static obstacles.

An opponent moves along the track's centre line (arc length ``s``, m) at a constant lateral
offset ``e`` (m, + left) with a piecewise-constant-acceleration speed profile, so its state is
an exact, analytic function of time (its "events" — e.g. hard braking at t = 5 s — are the
breakpoints of that profile and need no integration). Its footprint is a length x width box
centred at (s, e) and aligned with the track heading at s. A static obstacle is an opponent
with speed 0 and no events.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from dartmpc.errors import ScenarioError
from dartmpc.sim.geometry import Corners, box_corners


@dataclass(frozen=True)
class SpeedEvent:
    """From time ``t`` (s) accelerate at ``accel`` (m/s^2, sign ignored: towards ``v``) until
    the speed reaches ``v`` (m/s), then hold it. ``accel = inf`` means an instant change."""

    t: float
    accel: float
    v: float


@dataclass(frozen=True)
class OpponentSpec:
    """A scripted opponent. ``s`` (m) and ``v`` (m/s) are its centre-line position and speed
    at t = 0; ``events`` sorted by time; ``kind`` is ``vehicle`` or ``obstacle``."""

    name: str
    s: float
    e: float = 0.0
    v: float = 0.0
    length: float = 4.6
    width: float = 2.0
    kind: str = "vehicle"
    events: tuple[SpeedEvent, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in ("vehicle", "obstacle"):
            raise ScenarioError(f"opponent {self.name!r}: kind must be vehicle or obstacle")
        if self.length <= 0 or self.width <= 0:
            raise ScenarioError(f"opponent {self.name!r}: length and width must be > 0")
        if self.v < 0 or any(ev.v < 0 for ev in self.events):
            raise ScenarioError(f"opponent {self.name!r}: speeds must be >= 0")
        if self.kind == "obstacle" and (self.v != 0.0 or self.events):
            raise ScenarioError(f"opponent {self.name!r}: an obstacle has speed 0 and no events")
        ts = [ev.t for ev in self.events]
        if ts != sorted(ts) or any(t < 0 for t in ts):
            raise ScenarioError(f"opponent {self.name!r}: events must be sorted, t >= 0")


class Opponent:
    """Runtime view of an :class:`OpponentSpec` on a track: exact kinematics in time."""

    def __init__(self, spec: OpponentSpec, track) -> None:
        self.spec = spec
        self.track = track
        # segments (t0, s0, v0, a): constant acceleration a from t0 on
        segs: list[tuple[float, float, float, float]] = []
        t, s, v = 0.0, spec.s, spec.v
        for ev in spec.events:
            if ev.t > t:
                segs.append((t, s, v, 0.0))
                s += v * (ev.t - t)
                t = ev.t
            if ev.v == v:
                continue
            if math.isinf(ev.accel) or ev.accel == 0.0:
                if ev.accel == 0.0:
                    raise ScenarioError(f"opponent {spec.name!r}: event accel must be non-zero")
                v = ev.v
                continue
            a = math.copysign(abs(ev.accel), ev.v - v)
            dur = (ev.v - v) / a
            segs.append((t, s, v, a))
            s += v * dur + 0.5 * a * dur * dur
            t, v = t + dur, ev.v
        segs.append((t, s, v, 0.0))
        self._segs = segs
        self._t0 = [seg[0] for seg in segs]

    def kinematics(self, t: float) -> tuple[float, float]:
        """Centre-line arc length (m, unwrapped) and speed (m/s) at time ``t`` (s)."""
        i = max(0, bisect.bisect_right(self._t0, t) - 1)
        t0, s0, v0, a = self._segs[i]
        dt = max(0.0, t - t0)
        return s0 + v0 * dt + 0.5 * a * dt * dt, v0 + a * dt

    def pose(self, t: float) -> tuple[float, float, float, float]:
        """World pose (x, y, psi) of the footprint centre and speed (m/s) at time ``t``."""
        s, v = self.kinematics(t)
        sw = float(self.track.wrap(s))
        xy = self.track.to_cartesian(sw, self.spec.e)
        x, y = (float(c) for c in xy.reshape(-1, 2)[0])
        return x, y, float(self.track.heading(sw)), v

    def corners(self, t: float) -> Corners:
        """Footprint corners at time ``t`` (world frame, m)."""
        x, y, psi, _ = self.pose(t)
        return box_corners(x, y, psi, self.spec.length, self.spec.width)
