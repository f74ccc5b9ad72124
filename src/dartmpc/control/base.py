"""The controller protocol: what the simulator hands a controller and what it gets back.

Frames and units: SI throughout. ``Observation.s/e1/e2`` and every ``OpponentObs`` are in the
Frenet frame of the controller's reference line (the racing line as a Track): ``s`` arc length
(m), ``e`` lateral offset (m, positive to the left), ``e2`` heading error psi - psi_ref (rad).
"""

from __future__ import annotations

import time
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
    ``pedal_range`` (N, 2) or None: [lowest, highest] car pedal (-1..1) the feedback may move
    ``u[k]``'s pedal to (the traction limits the plan was solved under; ``u[k]``'s own pedal
    always stays allowed).
    ``start_on_arrival``: a delay-unaware plan, re-stamped ``t_start`` = its arrival time by
    the buffer (u[0] applies as soon as it arrives; :mod:`dartmpc.runtime.buffer`).
    ``info`` carries diagnostics: ``status``, ``plan_ms`` (the controller's own wall clock of
    the cycle), ``qp_ms`` (its QP solve alone, when it solves one), ``infeasible`` (bool),
    ``fallback`` (bool), ...
    """

    t_start: float
    dt: float
    u: np.ndarray
    x: np.ndarray | None = None
    K: np.ndarray | None = None
    info: Mapping = field(default_factory=dict)
    pedal_range: np.ndarray | None = None
    start_on_arrival: bool = False


@runtime_checkable
class Controller(Protocol):
    """One high-level controller. The simulator calls, per cycle: ``compute_bound`` is read
    after ``plan`` (the bound that cycle used), then ``observe_compute_time`` with its t_c."""

    name: str
    #: The fixed high-level period (s) the simulator and the runtime must keep (Plan A's
    #: ``fixed`` mode: t_h), or None: the next cycle starts when the previous one finishes.
    cycle_period: float | None

    def reset(self, seed: int) -> None:
        """Forget all internal state; seed any internal randomness."""

    def plan(self, obs: Observation) -> Plan:
        """Run one high-level cycle on ``obs`` and return the plan."""

    def observe_compute_time(self, t_c: float) -> None:
        """Receive the computation time t_c (s) of the cycle just finished."""

    def compute_bound(self) -> float:
        """The controller's bound t̂_c on this cycle's computation time t_c (s): its
        estimator's in every compensation mode (the mode decides whether the shift uses it;
        :mod:`dartmpc.control.delay_aware`), 0 for a controller without one."""

    def feedback_state(self, obs: Observation) -> np.ndarray:
        """Controller-model state (7,) of ``obs`` for the low-level feedback K (x - x_bar)."""


#: Wall-clock budget (s) of one high-level cycle when the computation delay is the measured
#: wall-clock time (``--compute-delay measured``): the QP gets what is left of it as its time
#: limit, and a cycle that runs out is capped (fallback ladder, ``capped_cycles``). A backstop
#: for pathological solves, twice the paper's largest measured delay, generous because a
#: loaded machine stalls ordinary cycles (the measurements:
#: ``docs/tuning.md``, "Cycle budget"). Other delay sources leave the budget off, so the
#: same seed gives the same run.
MEASURED_CYCLE_BUDGET = 0.2


def default_cycle_budget(compute_delay: str | None) -> float | None:
    """:data:`MEASURED_CYCLE_BUDGET` for a ``measured`` compute-delay spec, else None."""
    return MEASURED_CYCLE_BUDGET if str(compute_delay or "").startswith("measured") else None


class StageClock:
    """Wall-clock and thread-CPU time of a cycle's stages (ms), for ``Plan.info["stages_ms"]``
    and ``info["stages_cpu_ms"]``.

    ``lap(name)`` adds the time since the previous lap (or the start) to stage ``name``: two
    clock reads per stage, under a microsecond. The CPU time is the thread's own (it leaves
    out the time the thread waited for a core on a loaded machine). ``ms`` / ``cpu_ms`` map
    stage names to milliseconds in the order they first ran.
    """

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self.cpu_ms: dict[str, float] = {}
        self.t0 = self._t = time.perf_counter()
        self._c = time.thread_time()

    def remaining(self, budget: float | None) -> float | None:
        """Seconds left of ``budget`` (s, wall clock) since the clock started (None: none)."""
        return None if budget is None else budget - (time.perf_counter() - self.t0)

    def lap(self, name: str) -> None:
        """Charge the time since the last lap to ``name``."""
        now, cpu = time.perf_counter(), time.thread_time()
        self.ms[name] = self.ms.get(name, 0.0) + (now - self._t) * 1e3
        self.cpu_ms[name] = self.cpu_ms.get(name, 0.0) + (cpu - self._c) * 1e3
        self._t, self._c = now, cpu
