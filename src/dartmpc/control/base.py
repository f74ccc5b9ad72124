"""The controller protocol: what the simulator hands a controller and what it gets back.

Frames and units: SI throughout. ``Observation.s/e1/e2`` and every ``OpponentObs`` are in the
Frenet frame of the controller's reference line (the racing line as a Track): ``s`` arc length
(m), ``e`` lateral offset (m, positive to the left), ``e2`` heading error psi - psi_ref (rad).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class OpponentObs:
    """One observed opponent in the reference Frenet frame.

    ``s`` (m) and ``e`` (m, + left) locate its footprint centre; ``vs``/``ve`` (m/s) are its
    velocity components along / across the reference; ``length``/``width`` (m) its box.
    """

    s: float
    e: float
    vs: float
    ve: float
    length: float
    width: float


@dataclass(frozen=True)
class Observation:
    """A measurement handed to the controller at time ``t`` (s).

    ``state`` is the measured plant state in the ``PlantState`` layout
    (X, Y, PSI, VX, VY, R, DELTA) — world frame, body-frame velocities.
    """

    t: float
    state: np.ndarray
    s: float
    e1: float
    e2: float
    opponents: tuple[OpponentObs, ...] = ()


@dataclass(frozen=True)
class Plan:
    """A time-stamped command sequence produced by one high-level cycle.

    ``u[k]`` = [delta_cmd (rad), pedal (-1..1)] holds on [t_start + k dt, t_start + (k+1) dt).
    ``x`` (N + 1, 7) are the nominal controller-model states at t_start + k dt and ``K`` (2, 7)
    the tube feedback gain; the low-level loop applies u = u_bar + K (x - x_bar) when both set.
    ``info`` carries diagnostics: ``status``, ``solve_ms``, ``infeasible`` (bool),
    ``fallback`` (bool), ... and ``start_on_arrival`` (bool): a delay-unaware plan whose
    ``t_start`` the simulator replaces by its arrival time (u[0] applies as soon as it arrives).
    """

    t_start: float
    dt: float
    u: np.ndarray
    x: np.ndarray | None = None
    K: np.ndarray | None = None
    info: Mapping = field(default_factory=dict)


@runtime_checkable
class Controller(Protocol):
    """One high-level controller. The simulator calls, per cycle: ``compute_bound`` is read
    after ``plan`` (the bound that cycle used), then ``observe_compute_time`` with its t_c."""

    name: str

    def reset(self, seed: int) -> None:
        """Forget all internal state; seed any internal randomness."""

    def plan(self, obs: Observation) -> Plan:
        """Run one high-level cycle on ``obs`` and return the plan."""

    def observe_compute_time(self, t_c: float) -> None:
        """Receive the computation time t_c (s) of the cycle just finished."""

    def compute_bound(self) -> float:
        """Bound on the computation time t_c in use this cycle (s)."""

    def feedback_state(self, obs: Observation) -> np.ndarray:
        """Controller-model state (7,) of ``obs`` for the low-level feedback K (x - x_bar)."""
