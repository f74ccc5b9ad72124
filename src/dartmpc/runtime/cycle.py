"""One high-level cycle and its delay bookkeeping.

The order is part of the controller contract (:class:`~dartmpc.control.base.Controller`):
``plan(obs)`` (timed by the wall clock), then the cycle's computation time t_c (measured or
told), ``compute_bound()`` (the bound t̂_c that cycle used), ``observe_compute_time(t_c)``
(the estimator learns t_c; the plan's expected arrival is corrected). The plan is available
to the low-level loop at ``obs.t + t_c``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from dartmpc.control.base import Controller, Observation, Plan
from dartmpc.errors import ConfigError
from dartmpc.runtime.buffer import TIME_EPS


@dataclass(frozen=True)
class Cycle:
    """One high-level cycle: ``t`` (s) its start (the observation time), ``plan``, ``t_c``
    (s) its computation time, ``bound`` (s) the bound t̂_c it used, ``wall`` (s) the
    wall-clock time of ``controller.plan``. ``arrival`` = t + t_c."""

    t: float
    plan: Plan
    t_c: float
    bound: float
    wall: float

    @property
    def arrival(self) -> float:
        """When the plan reaches the low-level buffer (s)."""
        return self.t + self.t_c


def checked_compute_time(t_c: float) -> float:
    """``t_c`` as a float; ConfigError unless finite and ≥ 0 (s)."""
    t_c = float(t_c)
    if not (math.isfinite(t_c) and t_c >= 0.0):
        raise ConfigError(f"computation time must be finite and >= 0, got t_c = {t_c!r}")
    return t_c


def run_cycle(controller: Controller, obs: Observation,
              compute_time: Callable[[float], float] | float | None = None) -> Cycle:
    """Run one cycle of ``controller`` on ``obs`` (see the module docstring).

    ``compute_time``: None = the measured wall-clock time of ``plan``; a number = told t_c
    (s); a callable = ``compute_time(wall)`` (e.g. a compute-delay source's sample).
    """
    w0 = time.perf_counter()
    plan = controller.plan(obs)
    wall = time.perf_counter() - w0
    if compute_time is None:
        t_c = wall
    elif callable(compute_time):
        t_c = compute_time(wall)
    else:
        t_c = compute_time
    t_c = checked_compute_time(t_c)
    bound = float(controller.compute_bound())
    controller.observe_compute_time(t_c)
    return Cycle(float(obs.t), plan, t_c, bound, wall)


def next_cycle_start(t: float, t_c: float, tick: float, period: float | None = None) -> float:
    """When the cycle after one started at ``t`` with computation time ``t_c`` starts (s):
    when it finishes, but at least one low-level ``tick`` later; with a fixed ``period`` (the
    ``fixed`` mode's t_h), on the first multiple of the period at or after that."""
    finish = t + max(t_c, tick)
    if period is not None:
        finish = max(finish, t + period)
        finish = period * math.ceil(finish / period - TIME_EPS / period)
    return finish
