"""The command buffer between the high-level controller and the low-level loop.

Plans enter at their arrival time (cycle start + t_c). At a low-level tick tau the buffer uses
the newest arrived plan whose ``t_start <= tau`` (a plan starting in the future — the "wait"
compensation modes — takes over only from its t_start; the previous plan continues until
then). Within a plan, u[k] is held on [t_start + k dt, t_start + (k+1) dt) and the nominal
state x_bar(tau) is interpolated linearly between x[k] and x[k+1]. A plan that arrives after
its own t_start is *late*: its late part is simply never used.
"""

from __future__ import annotations

import math

import numpy as np

from dartmpc.control.base import Plan

TIME_EPS = 1e-9
"""Tolerance (s) for comparing event times (absorbs float error of sums like t + k dt)."""


class _Entry:
    """A plan converted once to plain floats for the per-tick lookups."""

    __slots__ = ("K", "dt", "n", "plan", "t_start", "u", "x")

    def __init__(self, plan: Plan) -> None:
        u = np.asarray(plan.u, dtype=float).reshape(-1, 2)
        if u.shape[0] == 0 or not (plan.dt > 0 and math.isfinite(plan.dt)):
            raise ValueError("a Plan needs at least one command and dt > 0")
        self.plan = plan
        self.t_start = float(plan.t_start)
        self.dt = float(plan.dt)
        self.u = [(float(a), float(b)) for a, b in u]
        self.n = len(self.u)
        self.K = None if plan.K is None or plan.x is None else np.asarray(plan.K, dtype=float)
        self.x = None if self.K is None else np.asarray(plan.x, dtype=float)


class CommandBuffer:
    """Time-stamped plans; counts late plans and underruns (see module docstring)."""

    def __init__(self) -> None:
        self._entries: list[_Entry] = []
        self.late_plans = 0
        self.plans = 0

    def push(self, plan: Plan, arrival: float) -> None:
        """Insert ``plan``, which became available at ``arrival`` (s)."""
        entry = _Entry(plan)
        self.plans += 1
        if arrival > entry.t_start + TIME_EPS:
            self.late_plans += 1
        self._entries.append(entry)

    @property
    def empty(self) -> bool:
        """True before the first plan has arrived."""
        return not self._entries

    def lookup(self, tau: float) -> tuple[_Entry, int, float] | None:
        """The plan in use at ``tau`` with step index k and fraction in [0, 1) within step k.

        Returns None when no arrived plan has started yet. ``k >= entry.n`` means the plan in
        use has run out (buffer underrun). Older entries are pruned once superseded.
        """
        entries = self._entries
        for j in range(len(entries) - 1, -1, -1):
            e = entries[j]
            if e.t_start <= tau + TIME_EPS:
                if j > 0:
                    del entries[:j]
                q = (tau - e.t_start) / e.dt
                k = math.floor(q + TIME_EPS / e.dt)
                k = max(k, 0)
                return e, k, min(max(q - k, 0.0), 1.0)
        return None


def nominal_state(entry: _Entry, k: int, frac: float) -> np.ndarray:
    """x_bar(tau): linear interpolation of the plan's nominal states (needs ``entry.x``)."""
    x = entry.x
    if k + 1 >= x.shape[0]:
        return x[-1]
    if frac == 0.0:
        return x[k]
    return x[k] + frac * (x[k + 1] - x[k])
