"""The time-stamped plan buffer between the high-level cycle and the low-level loop.

A plan enters with its *arrival* time (cycle start + t_c). At a low-level tick τ the buffer
uses the newest plan that has arrived (``arrival ≤ τ``) and whose ``t_start ≤ τ`` — a plan
starting in the future (the "wait" compensation modes) takes over only from its t_start, the
previous plan continues until then. Within a plan, ``u[k]`` holds on
``[t_start + k dt, t_start + (k+1) dt)`` and the nominal state x̄(τ) is interpolated linearly
between ``x[k]`` and ``x[k+1]`` (held at ``x[-1]`` beyond the end). A plan that arrives after
its own t_start is *late*: its late part is never used. A plan that arrives more than
:data:`STALE_FRACTION` of its horizon (``n dt``) after its t_start is *stale*: what is left of
it was planned from a state its unused part was to lead to, so the low-level loop brakes
instead of entering it mid-horizon (:mod:`dartmpc.runtime.law`). A plan with ``start_on_arrival``
(delay-unaware controllers) is re-stamped ``t_start = arrival``. Past the end of the plan in
use the step index is ``k ≥ n`` (a buffer underrun: see :mod:`dartmpc.runtime.law`).

One tolerance, :data:`TIME_EPS` (1e-9 s), absorbs the float error of sums like t + k dt in
every time comparison (selection and step index).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from dartmpc.control.base import Plan

TIME_EPS = 1e-9
"""Tolerance (s) for comparing event times (absorbs float error of sums like t + k dt)."""

STALE_FRACTION = 0.5
"""Share of its horizon ``n dt`` a plan may arrive after its t_start and still be entered
(beyond it the plan is *stale*; ``docs/tuning.md``, "Late plans")."""


class BufferedPlan:
    """A plan in the buffer, converted once to plain floats for the per-tick look-ups.

    ``plan`` (re-stamped if ``start_on_arrival``), ``arrival`` (s), ``t_start``, ``dt`` (s),
    ``u`` (list of (δ, pedal)), ``n`` (number of commands), ``K`` (2, 7) and ``x`` (N + 1, 7)
    or None (no tube feedback unless both are set), ``pedal_range`` (list of n (lo, hi) or
    None: the plan's bounds on the feedback's pedal); ``u_array`` / ``range_array``: the same
    commands and bounds as (n, 2) arrays (copies; the delay shift's compiled look-ups).
    """

    __slots__ = ("K", "_pedal_range", "_u", "arrival", "dt", "n", "plan", "range_array",
                 "t_start", "u_array", "x")

    def __init__(self, plan: Plan, arrival: float) -> None:
        u = np.asarray(plan.u, dtype=float).reshape(-1, 2)
        if u.shape[0] == 0 or not (plan.dt > 0 and math.isfinite(plan.dt)):
            raise ValueError("a Plan needs at least one command and dt > 0")
        if plan.start_on_arrival:
            plan = replace(plan, t_start=arrival)
        self.plan = plan
        self.arrival = float(arrival)
        self.t_start = float(plan.t_start)
        self.dt = float(plan.dt)
        self._u = None   # the commands as Python floats, converted on first use (u)
        self.u_array = np.array(u)
        self.n = int(u.shape[0])
        self.K = None if plan.K is None or plan.x is None else np.asarray(plan.K, dtype=float)
        self.x = None if self.K is None else np.asarray(plan.x, dtype=float)
        rng = plan.pedal_range
        if rng is None or self.K is None:
            self.range_array = None
        else:
            rng = np.asarray(rng, dtype=float)
            self.range_array = (np.array(rng) if rng.shape == (self.n, 2)   # a copy either way
                                else np.array(np.broadcast_to(rng, (self.n, 2))))
        self._pedal_range = None   # converted on first use (pedal_range)

    @property
    def u(self) -> list[tuple[float, float]]:
        """The commands as a list of (δ, pedal) Python floats (the per-tick look-ups read them:
        6x faster than float() per cell), converted at the first use."""
        u = self._u
        if u is None:
            u = self._u = list(map(tuple, self.u_array.tolist()))
        return u

    @property
    def pedal_range(self) -> list[tuple[float, float]] | None:
        """The plan's bounds on the feedback's pedal as a list of n (lo, hi) Python floats, or
        None (converted at the first use)."""
        if self.range_array is None:
            return None
        r = self._pedal_range
        if r is None:
            r = self._pedal_range = list(map(tuple, self.range_array.tolist()))
        return r

    def with_arrival(self, arrival: float) -> BufferedPlan:
        """This entry arriving at ``arrival`` (s) instead (re-stamped where
        ``start_on_arrival``), its converted commands and gains shared, not converted again."""
        new = object.__new__(BufferedPlan)
        for key in self.__slots__:
            setattr(new, key, getattr(self, key))
        new.arrival = float(arrival)
        if self.plan.start_on_arrival:
            new.plan = replace(self.plan, t_start=arrival)
            new.t_start = float(new.plan.t_start)
        return new

    @property
    def late(self) -> bool:
        """True if the plan arrived after its own t_start (its late part is dropped)."""
        return self.arrival > self.t_start + TIME_EPS

    @property
    def stale(self) -> bool:
        """True if the plan arrived more than :data:`STALE_FRACTION` of its horizon after its
        own t_start (the loop brakes instead of entering it)."""
        return self.arrival > self.t_start + STALE_FRACTION * self.n * self.dt + TIME_EPS


Slot = tuple[BufferedPlan, int, float]
"""(plan in use, step index k, fraction in [0, 1] within step k); k ≥ plan.n: run out."""

#: Columns of a :class:`PlanTable` row (one per buffered plan): t_start, arrival, dt (s),
#: command count n, stale (0/1), first row of its nominal in ``X`` and its row count, its
#: gain in ``Ks`` (−1: no tube feedback), first row of its commands in ``U`` and of its
#: pedal bounds in ``R`` (−1: none) — the layout the delay shift's compiled look-ups read
#: (``dartmpc.control.model.kernels.replay_inputs``, ``PLAN_*``).
TABLE_COLUMNS = 10


class PlanTable:
    """The buffered plans packed into arrays, kept up to date as plans enter and leave the
    buffer (the delay shift's compiled look-ups read it twice a cycle; packing the plans
    anew at each read was most of the shift's Python work).

    :meth:`arrays` returns ``(plans, U, X, Ks, R)``: ``plans`` (m, :data:`TABLE_COLUMNS`), one
    row per buffered plan, oldest first; ``U`` / ``R`` the plans' commands / pedal bounds
    (rows, 2), ``X`` their nominal states (rows, nx), ``Ks`` their gains (count, 2, nx), at
    the row offsets the plan rows name. Rows of plans that left the buffer stay in ``U`` …
    ``R`` until the next compaction (when an append would overflow the arrays: the plans in
    the buffer are packed to the front again); no row of ``plans`` points at them.
    """

    def __init__(self, nx: int) -> None:
        self.nx = nx
        self.reset()

    def reset(self) -> None:
        """No plans (the arrays keep their capacity)."""
        if not hasattr(self, "rows"):
            self.rows = np.zeros((16, TABLE_COLUMNS))
            self.U = np.zeros((256, 2))
            self.R = np.zeros((256, 2))
            self.X = np.zeros((256, self.nx))
            self.Ks = np.zeros((16, 2, self.nx))
        self.first = self.count = 0            # live rows: rows[first:count]
        self.nu = self.nr = self.nxr = self.nk = 0   # fill of U, R, X, Ks

    def arrays(self) -> tuple[np.ndarray, ...]:
        """``(plans, U, X, Ks, R)`` (class docstring); views, valid until the next change."""
        return self.rows[self.first:self.count], self.U, self.X, self.Ks, self.R

    def append(self, e: BufferedPlan, entries: list[BufferedPlan]) -> None:
        """Add ``e`` (the newest plan; ``entries`` the buffer's plans with ``e`` last)."""
        n = e.n
        fb = e.K is not None
        x_rows = e.x.shape[0] if fb else 0
        rng = e.range_array is not None
        if (self.count + 1 > self.rows.shape[0] or self.nu + n > self.U.shape[0]
                or (rng and self.nr + n > self.R.shape[0])
                or (fb and (self.nxr + x_rows > self.X.shape[0]
                            or self.nk + 1 > self.Ks.shape[0]
                            or e.x.shape[1] != self.nx))):
            self._repack(entries)
            return
        self._put(e, n, fb, x_rows, rng)

    def _put(self, e: BufferedPlan, n: int, fb: bool, x_rows: int, rng: bool) -> None:
        x_row = k_row = r_row = -1
        if fb:
            x_row, k_row = self.nxr, self.nk
            self.X[x_row:x_row + x_rows] = e.x
            self.Ks[k_row] = e.K
            self.nxr += x_rows
            self.nk += 1
            if rng:
                r_row = self.nr
                self.R[r_row:r_row + n] = e.range_array
                self.nr += n
        else:
            x_rows = 0
        self.U[self.nu:self.nu + n] = e.u_array
        self.rows[self.count] = (e.t_start, e.arrival, e.dt, n, 1.0 if e.stale else 0.0,
                                 x_row, x_rows, k_row, self.nu, r_row)
        self.nu += n
        self.count += 1

    def _repack(self, entries: list[BufferedPlan]) -> None:
        """Every plan of ``entries`` packed from the front, the arrays grown to hold them."""
        nu = sum(e.n for e in entries)
        fb = [e for e in entries if e.K is not None]
        nxr = sum(e.x.shape[0] for e in fb)
        nr = sum(e.n for e in fb if e.range_array is not None)
        nx = fb[-1].x.shape[1] if fb else self.nx
        if nx != self.nx:
            self.nx = nx
            self.X = np.zeros((0, nx))
            self.Ks = np.zeros((0, 2, nx))

        def room(a: np.ndarray, need: int) -> np.ndarray:
            if need <= a.shape[0]:
                return a
            return np.zeros((max(2 * a.shape[0], need),) + a.shape[1:])

        self.rows = room(self.rows, len(entries))
        self.U, self.R = room(self.U, nu), room(self.R, nr)
        self.X, self.Ks = room(self.X, nxr), room(self.Ks, len(fb))
        self.first = self.count = 0
        self.nu = self.nr = self.nxr = self.nk = 0
        for e in entries:
            fb_e = e.K is not None
            self._put(e, e.n, fb_e, e.x.shape[0] if fb_e else 0, e.range_array is not None)

    def drop(self, j: int) -> None:
        """Forget the ``j`` oldest plans."""
        self.first += j

    def replace_last(self, e: BufferedPlan) -> None:
        """The newest plan's start, arrival and stale flag from ``e`` (its arrays unchanged)."""
        row = self.rows[self.count - 1]
        row[0], row[1], row[4] = e.t_start, e.arrival, 1.0 if e.stale else 0.0


class PlanBuffer:
    """Time-stamped plans in arrival order; counts arrived, late and stale plans."""

    def __init__(self, *, table_nx: int | None = None) -> None:
        self._entries: list[BufferedPlan] = []
        self.late_plans = 0
        self.stale_plans = 0
        self.plans = 0
        #: The plans packed into arrays (:class:`PlanTable`, for nominal states of
        #: ``table_nx`` columns), kept as plans enter and leave; None (``table_nx`` None):
        #: not kept.
        self.table: PlanTable | None = None if table_nx is None else PlanTable(table_nx)

    def clear(self) -> None:
        """Forget every plan (counters too)."""
        self._entries.clear()
        self.late_plans = self.stale_plans = self.plans = 0
        if self.table is not None:
            self.table.reset()

    @property
    def empty(self) -> bool:
        """True before the first plan has been pushed."""
        return not self._entries

    def entries(self) -> tuple[BufferedPlan, ...]:
        """The buffered plans (as :meth:`lookup` selects among them), oldest first."""
        return tuple(self._entries)

    def buffered(self) -> tuple[Plan, ...]:
        """The plans held now (re-stamped where ``start_on_arrival``), oldest first."""
        return tuple(e.plan for e in self._entries)

    def push(self, plan: Plan, arrival: float) -> BufferedPlan:
        """Insert ``plan``, available from ``arrival`` (s); arrivals must not decrease."""
        entry = BufferedPlan(plan, arrival)
        self.plans += 1
        self.late_plans += entry.late
        self.stale_plans += entry.stale
        self._entries.append(entry)
        if self.table is not None:
            self.table.append(entry, self._entries)
        return entry

    def set_arrival(self, arrival: float) -> None:
        """Correct the arrival time (s) of the newest plan (e.g. once its t_c is known)."""
        if self._entries:
            old = self._entries[-1]
            self.late_plans -= old.late
            self.stale_plans -= old.stale
            new = old.with_arrival(arrival)
            self.late_plans += new.late
            self.stale_plans += new.stale
            self._entries[-1] = new
            if self.table is not None:
                self.table.replace_last(new)

    def lookup(self, tau: float, *, prune: bool = False) -> Slot | None:
        """The plan in use at ``tau`` (s) with its step index and fraction, or None when no
        arrived plan has started yet. ``prune``: forget the plans older than the one in use
        (for callers whose look-up times never decrease)."""
        entries = self._entries
        for j in range(len(entries) - 1, -1, -1):
            e = entries[j]
            if e.t_start <= tau + TIME_EPS and e.arrival <= tau + TIME_EPS:
                if prune and j > 0:
                    del entries[:j]
                    if self.table is not None:
                        self.table.drop(j)
                q = (tau - e.t_start) / e.dt
                k = max(math.floor(q + TIME_EPS / e.dt), 0)
                return e, k, min(max(q - k, 0.0), 1.0)
        return None


def nominal_state(entry: BufferedPlan, k: int, frac: float) -> np.ndarray:
    """x̄(τ) at step ``k`` and fraction ``frac`` of ``entry`` (needs ``entry.x``)."""
    x = entry.x
    if k + 1 >= x.shape[0]:
        return x[-1]
    if frac == 0.0:
        return x[k]
    return x[k] + frac * (x[k + 1] - x[k])
