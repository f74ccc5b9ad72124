"""The delay-aware controller: one cycle skeleton that Plan A and Plan B plug a solve strategy into.

:class:`DelayAwareController` owns what every delay-aware controller shares: the
computation-time bound estimator, the delay compensation (:class:`~dartmpc.control.compensation.
DelayCompensation`: the shift and the history of the plans sent), the actuation bookkeeping
(:class:`~dartmpc.control.compensation.ActuationTracker`), the last plans, the fallback ladder
and the counters — as parts it holds, not base classes. What differs between the plans is one
:class:`SolveStrategy`: Plan A's tube MPC (:mod:`dartmpc.control.controllers.plan_a`), Plan B's
policy and safety guard (:mod:`dartmpc.control.controllers.plan_b`).

One cycle (:meth:`DelayAwareController.plan`, never raises):

1. an observation without a finite time stamp: nothing can be scheduled, the ladder runs at the
   last finite time (``non_finite_time``);
2. the observation completed (an unmeasured steering angle from the controller's actuator
   model) and the actuation estimate put in use (t_a bound, K_delta): the controller's
   :class:`~dartmpc.control.compensation.ActuationTracker`, ``actuation``;
3. the measured controller state and the compensation's shift with the bound in use →
   ``x_init`` and the plan's ``t_start`` (``obs.t`` in mode ``none``: the plan starts on its
   arrival, ``Plan.start_on_arrival``); stages ``measure``, ``shift``; an exception here →
   the ladder (``state_error``);
4. a non-finite ``x_init`` → the ladder (``non_finite_state``); the grip monitor
   (:mod:`dartmpc.control.grip`) finding the tyres give less than asked → the ladder without
   a replay (``low_grip``: the plans were built on the grip the car does not have; the
   strategy's braking plan uses the measured grip); else the strategy's
   ``solve`` on the :class:`Cycle` returns a solved :class:`~dartmpc.control.base.Plan` or a
   :class:`SolveFailure` (→ the ladder); an exception → the ladder (``error``);
5. finish: the counters into ``info``; ``x̄`` resampled onto the command-issue grid
   ``t_start + k dt`` (:func:`~dartmpc.control.compensation.issue_time_states`; the internal
   copy keeps the optimisation grid, for the next cycle's linearisation and the replays); a
   non-finite ``x̄`` dropped with its ``K`` (no NaN nominal reaches the history); the plan
   pushed to the compensation's history at its expected arrival ``t + compute_bound()``
   (corrected by :meth:`observe_compute_time`).

The fallback ladder (:meth:`DelayAwareController.fallback`; ``info["fallback_reason"]`` says
why, ``info["fallback_kind"]`` what it did):

1. ``shifted``: the replay source shifted to ``t_start`` (:func:`shift_plan`) — only with the
   state known (finite), the failure allowing it (``SolveFailure.replay``), the plan finite,
   at most ``strategy.max_replays`` fallbacks in a row (None: until the plan runs out) and the
   strategy's ``may_replay`` check. The replay source
   is the last emitted plan when ``strategy.replays_fallbacks`` (Plan A: a replayed or braking
   plan may be replayed again within the limit), else the last solved one (Plan B: a stale plan
   expires N steps after its solve);
2. ``brake``: the strategy's braking plan from the state — or, the state unknown, from the
   replay source's state at ``t_start``; None when there is neither.

Counters in every plan's ``info``: ``cycles``, ``infeasible_cycles`` (a failed QP that was
infeasible, or a solved one that needed its slacks), ``fallback_cycles``, ``capped_cycles``
(iteration cap or cycle budget), ``fallback_streak`` in fallback plans, plus the strategy's
own (:meth:`SolveStrategy.counters`).

``compute_bound()`` is the estimator's bound t̂_c (s) on this cycle's computation time in every
compensation mode (DESIGN.md: ``delay_bound.coverage`` scores "the bound in use"; the
estimator runs in every mode). The mode decides what uses it: the shift in ``computation`` and
``full``; in every mode the plan's expected arrival and Plan A's caution and reaction-time
blends (so that all modes of a run drive the same reference). Controllers without an estimator
(pure pursuit, ``le-only``) assume no computation delay and return 0.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from dartmpc.angles import wrap_angle
from dartmpc.control.base import Observation, Plan, StageClock
from dartmpc.control.compensation import (
    ActuationTracker,
    DelayCompensation,
    Shift,
    issue_time_states,
)
from dartmpc.control.gate import PositionGate
from dartmpc.control.grip import GripMonitor, grip_monitor_for
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import (
    ControllerParams,
    TrackCurvature,
    state_from_observation,
    warm_up,
)

I = MODEL.index


@dataclass(frozen=True)
class Cycle:
    """What a strategy's ``solve`` gets for one cycle.

    ``obs``: the (completed) observation; ``t_start`` (s): when ū_0 is issued; ``x_init``
    (7,): the finite shifted controller state the plan starts from (at ``t_start + t_a`` in
    mode ``full``); ``shift_s`` (s): the shift d, ``x_init = x̂(obs.t + d)``; ``u_hold`` [δ,
    0]: the measured steering held; ``bound`` (s): :meth:`DelayAwareController.compute_bound`;
    ``t_a`` (s): the actuation delay the delay-dependent limits assume this cycle (the
    controller's ``actuation.bound_t_a``: the t_a in use, or with t_a estimated online its upper
    bound); ``prev``: the last emitted plan
    (internal copy, optimisation grid) or None; ``clock``: the cycle's stage clock;
    ``can_replay()``: whether the ladder would have a plan to shift to ``t_start``.
    """

    obs: Observation
    t_start: float
    x_init: NDArray
    shift_s: float
    u_hold: NDArray
    bound: float
    t_a: float
    prev: Plan | None
    clock: StageClock
    can_replay: Callable[[], bool]


@dataclass(frozen=True)
class SolveFailure:
    """A strategy's cycle without a usable plan: ``status`` the text for ``info``, ``reason``
    the ``fallback_reason`` (qp_failed, capped, policy_failed, ...); ``infeasible`` /
    ``capped`` for the counters; ``qp_ms`` / ``iterations`` of a QP solved in vain (None / 0:
    none); ``replay`` False: the last plans are not to be trusted either (the ladder brakes
    at once)."""

    status: str
    reason: str
    infeasible: bool = False
    capped: bool = False
    qp_ms: float | None = None
    iterations: int = 0
    replay: bool = True


@runtime_checkable
class SolveStrategy(Protocol):
    """What a plan plugs into :class:`DelayAwareController`.

    ``name``: the controller's name; ``N``, ``dt`` (s): the plans' horizon and step;
    ``model``: the controller-model parameters of the compensation mode (the prediction's);
    ``pedal_gains``: model pedal per unit of the car's pedal (drive, brake); ``fixed_period``:
    mode ``fixed`` keeps its period t_h as the cycle period (else the cycles run back to back);
    ``replays_fallbacks`` / ``max_replays``: the ladder's replay rules (module docstring);
    ``compensation``: set by the controller, read only (the mode, the step, the t_a in use);
    ``limits_t_a()``: set by the controller, the actuation delay (s) the delay-dependent
    limits assume (its ``actuation.bound_t_a``); ``hold_speed()``: set by the controller,
    whether this cycle holds the car's speed (its ``actuation.warming_up``: the yaw-rate
    path's actuation estimate still on its prior; a strategy may ignore it, Plan B does);
    ``measured_grip``: set by the controller every cycle, the grip monitor's measured grip
    (m/s², None: not found low), which a braking plan must not ask more of.
    """

    name: str
    N: int
    dt: float
    model: ControllerParams
    pedal_gains: tuple[float, float]
    fixed_period: bool
    replays_fallbacks: bool
    max_replays: int | None
    compensation: DelayCompensation
    limits_t_a: Callable[[], float]
    hold_speed: Callable[[], bool]
    measured_grip: float | None

    def reset(self) -> None:
        """Forget the strategy's own per-run state (warm starts, its counters)."""

    def solve(self, cycle: Cycle, **kw: Any) -> Plan | SolveFailure:
        """One cycle's plan (``info`` with ``status``, ``infeasible``, ``fallback`` False)."""

    def may_replay(self, x: NDArray, x_nominal: NDArray) -> bool:
        """Whether the state ``x`` may follow a replayed plan whose nominal is ``x_nominal``."""

    def braking_plan(self, t_start: float, start: NDArray | None, delta: float,
                     info: dict) -> Plan:
        """The ladder's braking plan from ``start`` (None: unknown), ``delta`` (rad) the
        steering held."""

    def counters(self) -> dict[str, Any]:
        """The strategy's own counters for ``info``."""

    def steering_lag(self) -> float:
        """K_delta (1/s) of the real actuator in the strategy's model."""

    def set_steering_lag(self, K_delta: float) -> ControllerParams:
        """Use ``K_delta`` (1/s) from now on; returns the new :attr:`model`."""


def shift_plan(plan: Plan | None, t_start: float, N: int, dt: float
               ) -> tuple[NDArray, NDArray] | None:
    """``plan``'s (x̄ (N+1, 7), ū (N, 2)) shifted to ``t_start`` (s) and padded to N steps (the
    last state held, its ``s`` extrapolated at its speed), or None: no plan, no nominal, a
    non-finite one (never replay a plan built on non-finite data), another step than ``dt``,
    or ``t_start`` before it or past its end."""
    if (plan is None or plan.x is None or not math.isfinite(t_start)
            or not (_finite(plan.x) and _finite(plan.u))):
        return None
    m = round((t_start - plan.t_start) / plan.dt)
    if m < 0 or m >= N or abs(plan.dt - dt) > 1e-12:
        return None
    x, u = np.asarray(plan.x), np.asarray(plan.u)
    X = np.empty((x.shape[0],) + x.shape[1:], dtype=np.result_type(x))
    U = np.empty((u.shape[0],) + u.shape[1:], dtype=np.result_type(u))
    nx, nu = x.shape[0] - m, u.shape[0] - m   # the rest of the plan, then its last row held
    X[:nx], U[:nu] = x[m:], u[m:]
    if m:
        X[nx:], U[nu:] = x[-1], u[-1]
        X[N + 1 - m:, I.S] = plan.x[-1, I.S] + plan.x[-1, I.VX] * dt * np.arange(1, m + 1)
    return X, U


class DelayAwareController:
    """The delay-aware controller of a strategy (module docstring; Controller protocol).

    Args:
        solver: the plan's :class:`SolveStrategy`.
        reference: the reference line as a Track (its curvature for the shift, its length).
        compensation: ``none`` | ``fixed`` | ``computation`` | ``full``.
        t_a: actuation processing delay the controller assumes (s).
        estimator: computation-time bound estimator (``dartmpc.delay``); default
            ``DEFAULT_ESTIMATOR``, wrapped in its health monitor
            (:func:`dartmpc.delay.health.monitored`).

    Its parts: ``estimator`` (the bound t̂_c), ``compensation`` (the shift and the history of
    the plans sent), ``actuation`` (:class:`~dartmpc.control.compensation.ActuationTracker`:
    the actuation estimate in use and the model of an unmeasured steering angle) and
    ``solver`` (the strategy).
    """

    def __init__(self, solver: SolveStrategy, reference: Any, *, compensation: str,
                 t_a: float, estimator: Any = None) -> None:
        self.solver = solver
        self.name = solver.name
        self.reference = reference
        self.kappa = TrackCurvature(reference)   # κ(s) (1/m) at an unwrapped s
        warm_up(solver.model, self.kappa)
        from dartmpc.delay import DEFAULT_ESTIMATOR
        from dartmpc.delay.health import monitored

        self._length = float(reference.length)   # m
        self._closed = bool(getattr(reference, "closed", True))
        self.estimator = monitored(DEFAULT_ESTIMATOR.build() if estimator is None
                                   else estimator)
        self.compensation = DelayCompensation(compensation, t_a=t_a, t_h=solver.N * solver.dt,
                                              model=solver.model,
                                              s_period=self._length if self._closed else None,
                                              pedal_gains=solver.pedal_gains)
        self.actuation = ActuationTracker(self.compensation, self.steering_lag,
                                          self.set_steering_lag)
        solver.compensation, solver.limits_t_a = self.compensation, self.actuation.bound_t_a
        solver.hold_speed = self.actuation.warming_up
        self.reset(0)

    # --- Controller protocol --------------------------------------------------------------
    def reset(self, seed: int) -> None:
        """Forget the last plans, the counters, the plans sent and the estimator's state."""
        self._prev: Plan | None = None     # the last emitted plan (optimisation grid)
        self._solved: Plan | None = None   # the last solved plan
        self._infeasible = self._fallback = self._capped = self._cycles = 0
        self._streak = 0                   # consecutive fallback cycles
        self._t_last = 0.0                 # last finite observation time (s)
        self._pending_t: float | None = None
        self._x_start: NDArray | None = None   # this cycle's x̂(t_start) and t_x0 − t_start
        self._lead = 0.0
        self._clock = StageClock()         # this cycle's stage times (info["stages_ms"])
        self.compensation.history.clear()
        self.position_gate = PositionGate()   # the measured position's outlier gate
        self.grip_monitor = grip_monitor_for(self.solver.model)
        if hasattr(self.estimator, "reset"):
            self.estimator.reset()
        self.solver.reset()
        self.actuation.reset()

    @property
    def cycle_period(self) -> float | None:
        """High-level period the simulator must keep (mode ``fixed`` of a strategy with a
        fixed period: t_h, s), else None."""
        return self.compensation.cycle_period if self.solver.fixed_period else None

    def compute_bound(self) -> float:
        """The estimator's bound t̂_c (s) on this cycle's computation time, in every mode
        (module docstring)."""
        return float(self.estimator.bound)

    @property
    def actuation_estimator(self) -> Any:
        """The online (t_a, K_delta) estimator in use (None: the told values), which the
        simulator feeds through :meth:`observe_actuation`."""
        return self.actuation.estimator

    @property
    def watches_actuation(self) -> bool:
        """Whether the told actuator is checked on every tick
        (:meth:`ActuationTracker.watch <dartmpc.control.compensation.ActuationTracker.watch>`),
        which the simulator feeds through :meth:`observe_actuation`."""
        return self.actuation.watching

    def observe_actuation(self, t: float, u: tuple[float, float], state: NDArray) -> None:
        """One low-level tick (s): the issued command ``u`` = (δ rad, pedal) and the measured
        plant state (:meth:`ActuationTracker.observe
        <dartmpc.control.compensation.ActuationTracker.observe>`)."""
        self.actuation.observe(t, u, state)

    def observe_compute_time(self, t_c: float) -> None:
        """Update the bound estimator and the arrival time of the last plan (a time that is
        not a computation time — NaN, negative — is rejected by the estimator and the plan
        is assumed to arrive at the bound)."""
        bound = float(self.estimator.bound)
        self.estimator.update(t_c)
        t = float(t_c)
        if not (math.isfinite(t) and t >= 0.0):
            t = bound
        if self._pending_t is not None:
            self.compensation.history.set_arrival(self._pending_t + t)

    #: The outlier gate on the measured position (None: every measurement is believed).
    position_gate: PositionGate | None = None
    #: The low-grip detector on the measurements (None: none).
    grip_monitor: GripMonitor | None = None

    def complete_observation(self, obs: Observation) -> Observation:
        """``obs`` through the :attr:`position_gate` (a rejected position replaced by the
        dead-reckoned one, its ``s`` (m), ``e1`` (m), ``e2`` (rad) projected again onto the
        reference), seen by the :attr:`grip_monitor`, and with an unmeasured steering angle
        (NaN) replaced by the actuator model's (:meth:`ActuationTracker.complete_observation
        <dartmpc.control.compensation.ActuationTracker.complete_observation>`)."""
        gate = self.position_gate
        if gate is not None:
            raw = np.asarray(obs.state, dtype=float)
            gated = gate(float(obs.t), raw)
            if gated is not raw and not np.array_equal(gated[:2], raw[:2]):
                s, e1 = self.reference.to_frenet(np.asarray(gated[:2]).reshape(1, 2))
                s, e1 = float(np.asarray(s).reshape(-1)[0]), float(np.asarray(e1).reshape(-1)[0])
                e2 = wrap_angle(float(gated[2]) - float(self.reference.heading(s)))
                obs = replace(obs, state=gated, s=s, e1=e1, e2=e2)
        if self.grip_monitor is not None:
            self.grip_monitor.update(float(obs.t), np.asarray(obs.state, dtype=float))
        return self.actuation.complete_observation(obs)

    def feedback_state(self, obs: Observation) -> NDArray:
        """Controller state of ``obs`` with ``s`` unwrapped next to the last plan's ``s``."""
        x = state_from_observation(self.complete_observation(obs), self.reference)
        if self._prev is not None and self._prev.x is not None and self._closed:
            s0, L = float(self._prev.x[0, I.S]), self._length
            x[I.S] = s0 + ((x[I.S] - s0 + 0.5 * L) % L - 0.5 * L)
        return x

    def steering_lag(self) -> float:
        """K_delta (1/s) of the real actuator in the controller's model."""
        return self.solver.steering_lag()

    def set_steering_lag(self, K_delta: float) -> None:
        """Use ``K_delta`` (1/s) in the strategy's model and the compensation's prediction."""
        self.compensation.model = self.solver.set_steering_lag(float(K_delta))

    def plan(self, obs: Observation) -> Plan:
        """One high-level cycle (never raises; module docstring)."""
        return self.run_cycle(obs)

    def run_cycle(self, obs: Observation, **solve_kw: Any) -> Plan:
        """:meth:`plan` with ``solve_kw`` passed to the strategy's ``solve``."""
        t0 = time.perf_counter()
        self._clock = clock = StageClock()
        self._cycles += 1
        self._x_start, self._lead = None, 0.0
        if not math.isfinite(obs.t):   # no time stamp: nothing can be scheduled, brake
            plan = self.fallback(self._t_last, None,
                                 SolveFailure("non-finite time", "non_finite_time"),
                                 _held(obs))
            return self._finish(plan, t0, self._t_last, {})
        self._t_last = float(obs.t)
        obs = self.complete_observation(obs)
        actuation = self.actuation.apply_estimate(float(obs.t))
        try:
            u_hold, shift, t_start = self._measure_and_shift(obs, clock)
            x_init = np.asarray(shift.x_init, dtype=float).copy()
            self._x_start, self._lead = shift.x_start, shift.lead
            extra: dict[str, Any] = {"shift_s": float(shift.horizon)}
            on_arrival = shift.t_start is None
            if actuation is not None:
                extra["actuation"] = actuation
        except Exception as exc:  # noqa: BLE001 - plan() must not raise
            plan = self.fallback(obs.t, None, SolveFailure(f"state error: {exc}",
                                                           "state_error"), _held(obs))
            return self._finish(plan, t0, obs.t, {})
        if not _finite(x_init):
            plan = self.fallback(t_start, None, SolveFailure("non-finite state",
                                                             "non_finite_state"),
                                 float(u_hold[0]))
            return self._finish(plan, t0, obs.t, extra, on_arrival)
        grip = None if self.grip_monitor is None else self.grip_monitor.grip
        self.solver.measured_grip = grip
        if grip is not None:   # the tyres give less than the plan asks: brake on what they give
            plan = self.fallback(t_start, x_init,
                                 SolveFailure(f"low grip: {grip:.2f} m/s^2", "low_grip",
                                              replay=False),
                                 float(x_init[I.DELTA]))
            return self._finish(plan, t0, obs.t, extra, on_arrival)
        plan = self._solve(obs, t_start, x_init, float(shift.horizon), u_hold, **solve_kw)
        return self._finish(plan, t0, obs.t, extra, on_arrival)

    def _measure_and_shift(self, obs: Observation, clock: StageClock
                           ) -> tuple[NDArray, Shift, float]:
        """Step 3 of a cycle: the measured controller state of ``obs`` (stage ``measure``)
        and the compensation's shift from it with the bound in use, the current steering held
        where the buffer has no command (stage ``shift``). Returns ``(u_hold, shift,
        t_start)``: that held command ``[δ, 0]``, the shift and the plan's start (s; ``obs.t``
        when it starts on arrival)."""
        x_meas = state_from_observation(obs, self.reference)
        u_hold = np.array([x_meas[I.DELTA], 0.0])
        clock.lap("measure")
        shift = self.compensation.shift(obs.t, x_meas, self.compute_bound(), self.kappa, u_hold)
        clock.lap("shift")
        return u_hold, shift, (obs.t if shift.t_start is None else float(shift.t_start))

    def solve_from(self, t_start: float, x_init: NDArray, opponents: tuple = ()) -> Plan:
        """The strategy's plan (or the ladder's) from the controller state ``x_init`` at
        ``t_start`` (s) — the cycle's solve alone, without the measurement, the shift, the
        counters in ``info`` and the history (benchmarks and tests of a strategy)."""
        x = np.asarray(x_init, dtype=float).copy()
        obs = Observation(t_start, np.full(7, np.nan), float(x[I.S]), float(x[I.E1]),
                          float(x[I.E2]), tuple(opponents))
        return self._solve(obs, t_start, x, 0.0, np.array([x[I.DELTA], 0.0]))

    def _solve(self, obs: Observation, t_start: float, x_init: NDArray, shift_s: float,
               u_hold: NDArray, **solve_kw: Any) -> Plan:
        """Step 4 of a cycle: the strategy's solve on a finite ``x_init``, then the ladder."""
        cycle = Cycle(obs, t_start, x_init, shift_s, u_hold, self.compute_bound(),
                      self.actuation.bound_t_a(), self._prev, self._clock,
                      lambda: self._replay_source(t_start) is not None)
        delta = float(x_init[I.DELTA])
        try:
            res = self.solver.solve(cycle, **solve_kw)
            return (self.fallback(t_start, x_init, res, delta) if isinstance(res, SolveFailure)
                    else self._accept(res))
        except Exception as exc:  # noqa: BLE001 - plan() must not raise
            return self.fallback(t_start, x_init,
                                 SolveFailure(f"error: {type(exc).__name__}: {exc}", "error"),
                                 delta)

    # --- the fallback ladder and the counters ---------------------------------------------
    def _accept(self, plan: Plan) -> Plan:
        self._streak = 0
        self._infeasible += int(bool(plan.info.get("infeasible", False)))
        self._prev = self._solved = plan
        return plan

    def _replay_source(self, t_start: float) -> tuple[Plan, tuple[NDArray, NDArray]] | None:
        src = self._prev if self.solver.replays_fallbacks else self._solved
        sh = shift_plan(src, t_start, self.solver.N, self.solver.dt)
        return None if sh is None else (src, sh)

    def fallback(self, t_start: float, x_init: NDArray | None, failure: SolveFailure,
                 delta: float) -> Plan:
        """The fallback ladder for ``failure`` at ``t_start`` (s) from the state ``x_init``
        (None: unknown), ``delta`` (rad) the steering a braking plan may hold (module
        docstring); counts the cycle."""
        st = self.solver
        self._fallback += 1
        self._streak += 1
        self._infeasible += int(failure.infeasible)
        self._capped += int(failure.capped)
        info: dict[str, Any] = {"status": failure.status, "infeasible": failure.infeasible,
                                "fallback": True, "capped": failure.capped,
                                "fallback_reason": failure.reason,
                                "fallback_streak": self._streak,
                                "qp_ms": failure.qp_ms,   # None: no QP solved
                                "iterations": failure.iterations,
                                "slack": 0.0, "soft_active": 0}
        source = self._replay_source(t_start)
        known = x_init is not None and bool(np.all(np.isfinite(x_init)))
        if (source is not None and known and failure.replay
                and (st.max_replays is None or self._streak <= st.max_replays)
                and st.may_replay(x_init, source[1][0][0])):
            src, (X, U) = source
            info["fallback_kind"] = "shifted"
            plan = Plan(t_start=t_start, dt=st.dt, u=U, x=X, K=src.K, info=info)
        else:
            info["fallback_kind"] = "brake"
            start = x_init if known else (source[1][0][0] if source is not None else None)
            if not math.isfinite(t_start):
                t_start, start = self._t_last, None
            plan = st.braking_plan(t_start, start, delta, info)
        self._prev = plan
        return plan

    def _finish(self, plan: Plan, t0: float, t_obs: float, extra: dict,
                on_arrival: bool = False) -> Plan:
        info = dict(plan.info)
        info.update(extra)
        info.update(cycles=self._cycles, infeasible_cycles=self._infeasible,
                    fallback_cycles=self._fallback, capped_cycles=self._capped)
        for key in ("position_gate", "grip_monitor"):
            part = getattr(self, key)
            if part is not None:
                info[key] = part.counters()
        info.update(self.solver.counters())
        final = _replan(plan, info=info, start_on_arrival=on_arrival)
        if self._prev is plan:
            self._prev = final   # kept with x̄ on the optimisation grid (t_x0 + k dt)
        if self._solved is plan:
            self._solved = final
        x = final.x
        if (x is not None and self._lead > 0.0 and self._x_start is not None
                and _finite(self._x_start)):
            x = issue_time_states(x, self._x_start, self._lead, final.dt)
        if x is not None and not _finite(x):
            final = _replan(final, x=None, K=None)   # no NaN nominal reaches the history
        elif x is not final.x:
            final = _replan(final, x=x)
        self._pending_t = t_obs if math.isfinite(t_obs) else self._t_last
        self.compensation.history.push(final, self._pending_t + self.compute_bound())
        self._clock.lap("finish")
        info["stages_ms"], info["stages_cpu_ms"] = self._clock.ms, self._clock.cpu_ms
        info["plan_ms"] = (time.perf_counter() - t0) * 1e3
        return final


def _replan(plan: Plan, **changes: Any) -> Plan:
    """``dataclasses.replace(plan, **changes)``, for a :class:`Plan` itself without its field
    machinery (the same fields; subclasses through ``replace``)."""
    if type(plan) is not Plan:
        return replace(plan, **changes)
    g = changes.get
    return Plan(g("t_start", plan.t_start), g("dt", plan.dt), g("u", plan.u), g("x", plan.x),
                g("K", plan.K), g("info", plan.info), g("pedal_range", plan.pedal_range),
                g("start_on_arrival", plan.start_on_arrival))


def _finite(a: NDArray) -> bool:
    """Whether every entry of ``a`` is finite (``np.all(np.isfinite(a))``): one sum first,
    finite only when every entry is; the entries themselves only when it is not (NaN or
    ±inf among them, or finite entries whose sum overflows)."""
    a = np.asarray(a)
    if math.isfinite(float(np.add.reduce(a, axis=None))):
        return True
    return bool(np.isfinite(a).all())


def _held(obs: Observation) -> float:
    """The measured steering angle of ``obs`` (rad; 0 when it is not finite)."""
    return float(np.nan_to_num(np.asarray(obs.state, dtype=float)[6]))
