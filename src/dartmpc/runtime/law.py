"""The low-level law: what the 100 Hz loop issues at a tick τ from the plan buffer.

- no plan has started yet: hold the steering, zero pedal (``NO_PLAN``, not an underrun);
- the plan in use has run out (``k ≥ n``): brake, pedal ``−underrun_brake``, steering held
  (``UNDERRUN``: safety first when the high level is too late);
- the plan in use is *stale* (it arrived more than
  :data:`~dartmpc.runtime.buffer.STALE_FRACTION` of its horizon after its t_start,
  :attr:`~dartmpc.runtime.buffer.BufferedPlan.stale`): the same brake (``STALE``) until a
  newer plan takes over — its remaining commands were planned for the state its unused part
  was to reach, and entered mid-horizon they steer and drive from where the car is not;
- otherwise ``u = ū[k] + K (x(τ) − x̄(τ))`` when the plan carries ``K`` and ``x`` (tube
  feedback; x̄(τ) interpolated, :func:`~dartmpc.runtime.buffer.nominal_state`), else ``ū[k]``
  (``PLAN``); with the plan's ``pedal_range`` the feedback moves the pedal at most to
  ``[min(lo_k, ū_k), max(hi_k, ū_k)]`` (the traction limits of the plan's QP: a car behind or
  ahead of its plan's speed in a corner would otherwise get the drive or brake force its
  axles have no room for on top of the corner).

Every command is clipped to ``|δ| ≤ δ_max`` (rad) and pedal ∈ [−1, 1]; a non-finite command
becomes the underrun brake. "Held" steering is the last command issued. The simulator, the
runtime and the delay-compensation predictor (which replays what the loop will send) all
issue through :func:`issue`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from dartmpc.runtime.buffer import BufferedPlan, PlanBuffer, Slot, nominal_state

NO_PLAN, UNDERRUN, STALE, PLAN = "no_plan", "underrun", "stale", "plan"

UNDERRUN_BRAKE = 1.0
"""Default brake pedal share (0..1) when the plan in use has run out."""

FeedbackError = Callable[[BufferedPlan, int, float], "np.ndarray | None"]
"""(plan, k, frac) -> x(τ) − x̄(τ) (7,) for the tube feedback, or None for none."""


def issue(slot: Slot | None, error: FeedbackError | None, hold_delta: float, *,
          delta_max: float, underrun_brake: float = UNDERRUN_BRAKE
          ) -> tuple[float, float, str]:
    """The command (δ rad, pedal) the low-level loop issues for ``slot`` (a
    :meth:`PlanBuffer.lookup` result) and its kind (``NO_PLAN`` | ``UNDERRUN`` | ``STALE`` |
    ``PLAN``).

    ``error`` is called only when the plan carries K and x (so a measurement is taken only
    then); ``hold_delta``: the steering held without a usable plan (the last command's).
    """
    brake = -underrun_brake
    if slot is None:
        u, kind = (hold_delta, 0.0), NO_PLAN
    else:
        entry, k, frac = slot
        if k >= entry.n:
            u, kind = (hold_delta, brake), UNDERRUN
        elif entry.stale:
            u, kind = (hold_delta, brake), STALE
        else:
            u, kind = entry.u[k], PLAN
            if entry.K is not None and error is not None:
                dx = error(entry, k, frac)
                if dx is not None:
                    fb = entry.K @ dx
                    p = u[1] + float(fb[1])
                    if entry.pedal_range is not None:
                        lo, hi = entry.pedal_range[k]
                        p = min(max(p, min(lo, u[1])), max(hi, u[1]))
                    u = (u[0] + float(fb[0]), p)
    d = min(max(u[0], -delta_max), delta_max)
    p = min(max(u[1], -1.0), 1.0)
    if not (math.isfinite(d) and math.isfinite(p)):
        d, p = hold_delta, brake
    return d, p, kind


class LowLevelLoop:
    """The stateful low-level loop: buffer, held steering, counters (one per run).

    ``delta_max`` (rad): the actuator's steering limit; ``underrun_brake`` (0..1);
    ``hold_delta`` (rad): the steering held before the first command (e.g. the initial
    steering angle; None: taken from the first call's ``hold_delta``).
    Counters: ``no_plan_ticks``, ``buffer_underruns``, ``stale_plan_ticks`` (braked on a stale
    plan) and, from the buffer, ``plans_arrived``, ``late_plans`` and ``stale_plans``.
    """

    def __init__(self, delta_max: float, *, underrun_brake: float = UNDERRUN_BRAKE,
                 hold_delta: float | None = None) -> None:
        if not 0.0 <= underrun_brake <= 1.0:
            raise ValueError(f"underrun_brake must be in [0, 1], got {underrun_brake!r}")
        self.delta_max = float(delta_max)
        self.underrun_brake = float(underrun_brake)
        self.buffer = PlanBuffer()
        self.last_delta = hold_delta
        self.no_plan_ticks = 0
        self.buffer_underruns = 0
        self.stale_plan_ticks = 0
        self._tau = -math.inf   # latest tick so far (plans are pruned only going forward)

    def receive(self, plan, arrival: float) -> BufferedPlan:
        """A plan became available at ``arrival`` (s)."""
        return self.buffer.push(plan, arrival)

    def command(self, tau: float, feedback_state: Callable[[], np.ndarray] | None,
                hold_delta: float = 0.0) -> tuple[float, float]:
        """Issue the command at ``tau`` (s).

        ``feedback_state()`` returns the controller-model state x(τ) for the tube feedback
        (called only for plans with K); ``hold_delta`` is used only before any command.
        """
        if self.last_delta is None:
            self.last_delta = float(hold_delta)
        slot = self.buffer.lookup(tau, prune=tau >= self._tau)
        self._tau = max(self._tau, tau)
        error = None if feedback_state is None else (
            lambda e, k, f: feedback_state() - nominal_state(e, k, f))
        d, p, kind = issue(slot, error, self.last_delta, delta_max=self.delta_max,
                           underrun_brake=self.underrun_brake)
        if kind == NO_PLAN:
            self.no_plan_ticks += 1
        elif kind == UNDERRUN:
            self.buffer_underruns += 1
        elif kind == STALE:
            self.stale_plan_ticks += 1
        self.last_delta = d
        return d, p

    def counters(self) -> dict[str, int]:
        """The loop's counters (see the class docstring)."""
        return {"buffer_underruns": self.buffer_underruns, "no_plan_ticks": self.no_plan_ticks,
                "stale_plan_ticks": self.stale_plan_ticks,
                "late_plans": self.buffer.late_plans, "stale_plans": self.buffer.stale_plans,
                "plans_arrived": self.buffer.plans}
