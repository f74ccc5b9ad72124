"""Run a dartmpc controller in your own loop: :class:`ControllerRuntime`."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from dartmpc.control.base import Controller
from dartmpc.errors import ConfigError
from dartmpc.runtime.cycle import Cycle, next_cycle_start, run_cycle
from dartmpc.runtime.law import UNDERRUN_BRAKE, LowLevelLoop
from dartmpc.runtime.observe import Observer


class ControllerRuntime:
    """A controller's high-level cycle and the low-level loop that executes its plans.

    Call :meth:`replan` for each high-level cycle (any thread) and :meth:`command` at the
    low-level rate (e.g. 100 Hz, another thread); both take the *measured* plant state in the
    ``PlantState`` layout (X, Y, PSI, VX, VY, R, DELTA; world frame, body-frame velocities)
    and times in s on one clock of your choice. The plan of a cycle starting at ``t`` is
    available from ``t + t_c``; t_c is the wall-clock time of ``controller.plan`` (the
    ``measured`` mode) unless the call tells it (``compute_time``). Commands follow
    :mod:`dartmpc.runtime.law` (tube feedback, clipping to ``delta_max`` and the pedal range,
    underrun braking) — the simulator's low-level loop, the same code.

    Thread safety: one lock guards the plan buffer; :meth:`replan` computes the plan outside
    it (a slow plan never blocks :meth:`command`) and only inserts it under the lock.
    Concurrent :meth:`replan` calls are serialised (the controller is stateful).

    Args:
        controller: a :class:`~dartmpc.control.base.Controller` (e.g.
            :func:`dartmpc.make_controller`).
        delta_max: the actuator's steering limit (rad).
        reference: the controller's reference line (Track) for the observations; default
            ``controller.reference``.
        underrun_brake: brake pedal share (0..1) when the plan in use has run out.
        low_level_hz: the rate of :meth:`command` calls (for :attr:`next_cycle_at`).
    """

    def __init__(self, controller: Controller, *, delta_max: float, reference: Any = None,
                 underrun_brake: float = UNDERRUN_BRAKE, low_level_hz: float = 100.0) -> None:
        reference = reference if reference is not None else getattr(controller, "reference", None)
        if reference is None:
            raise ConfigError("ControllerRuntime needs the controller's reference line")
        if not (delta_max > 0 and low_level_hz > 0):
            raise ConfigError("ControllerRuntime: delta_max and low_level_hz must be > 0")
        missing = [m for m in ("plan", "observe_compute_time", "compute_bound",
                               "feedback_state", "cycle_period") if not hasattr(controller, m)]
        if missing:
            raise ConfigError(f"ControllerRuntime: {type(controller).__name__} lacks "
                              f"{', '.join(missing)} of the Controller protocol "
                              "(dartmpc.control.base.Controller)")
        self.controller = controller
        self.tick = 1.0 / float(low_level_hz)
        self._observer = Observer(reference)
        self._loop = LowLevelLoop(float(delta_max), underrun_brake=underrun_brake)
        self._lock = threading.Lock()
        self._planning = threading.Lock()
        self._rows: list[tuple[float, float, float, float]] = []
        self._infeasible = self._fallback = 0
        self.last_cycle: Cycle | None = None
        self.next_cycle_at = 0.0

    @property
    def cycle_period(self) -> float | None:
        """The controller's fixed high-level period (s; ``fixed`` mode) or None."""
        return self.controller.cycle_period

    def replan(self, t: float, measured_state: np.ndarray, opponents: Iterable = (), *,
               compute_time: float | Callable[[float], float] | None = None) -> Cycle:
        """One high-level cycle started at ``t`` (s) on ``measured_state``; returns its
        :class:`~dartmpc.runtime.cycle.Cycle` (plan, t_c, bound, wall).

        ``opponents``: world-frame ``(x, y, psi, v, length, width)`` tuples (m, rad, m/s) or
        :class:`~dartmpc.control.base.OpponentObs` in the reference frame. ``compute_time``:
        None = measured (wall clock), a number = told t_c (s), a callable = f(wall).
        :attr:`next_cycle_at` is then the earliest start of the next cycle (s).
        """
        with self._planning:
            obs = self._observer.observe(float(t), measured_state, opponents)
            cycle = run_cycle(self.controller, obs, compute_time)
            with self._lock:
                self._loop.receive(cycle.plan, cycle.arrival)
                self._rows.append((cycle.t, cycle.t_c, cycle.bound, cycle.wall))
                self._infeasible += bool(cycle.plan.info.get("infeasible", False))
                self._fallback += bool(cycle.plan.info.get("fallback", False))
                self.last_cycle = cycle
                self.next_cycle_at = next_cycle_start(cycle.t, cycle.t_c, self.tick,
                                                      self.cycle_period)
        return cycle

    def command(self, t: float, measured_state: np.ndarray) -> tuple[float, float]:
        """The low-level command (steering angle rad, pedal −1..1) at ``t`` (s)."""
        state = np.array(measured_state, dtype=float)
        t = float(t)

        def feedback() -> np.ndarray:
            return self.controller.feedback_state(self._observer.observe(t, state, ()))

        with self._lock:
            return self._loop.command(t, feedback, hold_delta=float(state[6]))

    def counters(self) -> dict[str, int]:
        """cycles, infeasible_cycles, fallback_cycles, buffer_underruns, no_plan_ticks,
        late_plans, plans_arrived."""
        with self._lock:
            return {"cycles": len(self._rows), "infeasible_cycles": self._infeasible,
                    "fallback_cycles": self._fallback, **self._loop.counters()}

    def timings(self) -> dict[str, np.ndarray]:
        """Per cycle: ``t`` (start, s), ``t_c`` (computation time, s), ``bound`` (the bound
        t̂_c in use, s), ``wall`` (wall-clock of ``plan``, s)."""
        with self._lock:
            a = np.asarray(self._rows, dtype=float).reshape(-1, 4)
        return {"t": a[:, 0], "t_c": a[:, 1], "bound": a[:, 2], "wall": a[:, 3]}
