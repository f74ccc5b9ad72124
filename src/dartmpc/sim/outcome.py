"""How a run ends and what it counts as: the stop rules and the outcome fields.

Metric definitions (docs/architecture.md, "Metric definitions"):

- ``finished``: the requested laps were completed (stop reason ``completed``), or the
  scenario's goal was reached (stop reason ``goal``). ``completed`` is an alias of it.
- ``off_track``: at some tick the ego's footprint (its length x width box) was *wholly*
  outside the track, i.e. every corner beyond the same or another boundary. This ends the run
  (stop reason ``off track``).
- ``clean``: finished, 0 boundary violations and 0 collisions.

A scenario goal (``goal: {past: NAME, distance: M}``) is reached when the ego's centre-line
progress (unwrapped arc length of its CoG, m) is ``M`` m ahead of opponent ``NAME``'s centre
at the same time: past the obstacle or opponent and a distance on. The run stops there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from dartmpc.errors import ScenarioError
from dartmpc.sim.geometry import box_corners

STOP_COMPLETED = "completed"
STOP_GOAL = "goal"
STOP_OFF_TRACK = "off track"
FINISHED_REASONS = frozenset({STOP_COMPLETED, STOP_GOAL})


@dataclass(frozen=True)
class Goal:
    """Scenario goal: ``distance`` m (centre-line progress) past opponent ``past``'s centre."""

    past: str
    distance: float = 20.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.distance) and self.distance >= 0):
            raise ScenarioError(f"goal: 'distance' must be >= 0, got {self.distance!r}")


class StopRules:
    """Per-tick stop tests of the simulator beyond laps, t_max and non-finite states.

    ``projector`` is a fresh :class:`dartmpc.sim.frenet.LocalProjector` of the track (used for
    the footprint corners only, so the caller's warm start is not disturbed); ``length`` and
    ``width`` the ego footprint (m; 0 and 0: the CoG alone); ``goal`` and the run's
    ``opponents`` for the goal test.
    """

    def __init__(self, projector, length: float, width: float, goal: Goal | None = None,
                 opponents: Sequence = ()) -> None:
        self._proj = projector
        self._size = (float(length), float(width))
        self._goal_opp = None
        self._goal_dist = 0.0
        if goal is not None:
            by_name = {o.spec.name: o for o in opponents}
            if goal.past not in by_name:
                raise ScenarioError(f"goal: no opponent named {goal.past!r} "
                                    f"(opponents: {', '.join(by_name) or 'none'})")
            self._goal_opp = by_name[goal.past]
            self._goal_dist = goal.distance

    def footprint_outside(self, x: float, y: float, psi: float, cog_excursion: float) -> bool:
        """True when every footprint corner is outside the track (``cog_excursion`` = the CoG's
        distance beyond the nearer boundary, m; <= 0 inside: then no corner test is needed)."""
        if cog_excursion <= 0.0:
            return False
        for cx, cy in box_corners(x, y, psi, *self._size):
            _, e, wl, wr = self._proj.project(cx, cy)
            if max(e - wl, -wr - e) <= 0.0:
                return False
        return True

    def goal_reached(self, t: float, progress: float) -> bool:
        """True once the ego's unwrapped centre-line ``progress`` (m) at time ``t`` (s) is the
        goal distance past the goal opponent's centre."""
        if self._goal_opp is None:
            return False
        return progress >= self._goal_opp.kinematics(t)[0] + self._goal_dist


def outcome_fields(stop_reason: str, off_track: bool, boundary_violations: int,
                   collisions: int) -> dict[str, bool]:
    """``finished``, ``off_track``, ``clean`` and the alias ``completed`` (see module doc)."""
    finished = stop_reason in FINISHED_REASONS
    return {"finished": finished, "off_track": bool(off_track),
            "clean": bool(finished and boundary_violations == 0 and collisions == 0),
            "completed": finished}
