"""The deterministic event-driven closed loop: plant, low-level loop, buffer, high-level cycles.

Events (time, priority) are processed in time order; at equal times the order is
cycle start < plan arrival < low-level tick < actuation arrival, so with zero delays a cycle
started at a tick is used by that same tick and its command reaches the plant immediately —
exactly the undelayed loop (one plan per tick, applied at once). Between consecutive event
times the plant is integrated with ``Plant.advance`` (fixed RK4 steps + a fractional last
step, so event times are exact).

- Low-level ticks at ``k / low_level_hz`` (index-based, no accumulated round-off).
- A high-level cycle starting at t observes the (optionally noisy) state x(t), calls
  ``controller.plan``, and its plan arrives at t + t_c with
  t_c = ``compute_delay.sample(wall-clock of plan, rng)``. The next cycle starts when the
  previous one finishes, but at least one low-level tick later (so t_c = 0 gives one cycle per
  tick); with ``cycle_period`` set, on the first multiple of the period at or after the finish.
- The tick at tau takes u from the buffer (see :mod:`dartmpc.runtime.buffer`), adds the tube
  feedback K (feedback_state(obs(tau)) - x_bar(tau)) when the plan carries K and x, clips to
  the actuator limits and sends it into the actuation queue: it reaches the plant at
  tau + t_a (t_a = 0: immediately; ``actuation_schedule`` steps t_a during the run, and a
  command overtaken by a newer one under a shorter delay is dropped). Before the first plan arrives the low-level loop holds
  the initial steering angle with zero pedal (not an underrun); after the plan in use has run
  out it brakes (pedal = -underrun_brake, steering held) and counts a buffer underrun.
- Opponents are analytic functions of time (:mod:`dartmpc.sim.opponents`), their speed events
  need no clock events.
- :class:`Simulation` is this loop steppable from outside (the caller is the high-level
  controller: ``next_cycle`` → Observation, ``submit`` ← Plan); :func:`simulate` steps it
  with a :class:`~dartmpc.control.base.Controller`.
- The run stops after ``laps`` laps along the centre line, when the scenario's goal is
  reached (``config.goal``), at ``t_max``, when the state becomes non-finite (the plant blew
  up: checked right after every integration, before anything observes the state; the log
  keeps every finite tick), or when the ego's footprint (``config.footprint``) is wholly
  outside the track (:mod:`dartmpc.sim.outcome`).
- The plant is driven through the plant protocol (:mod:`dartmpc.plants.base`): ``reset(x0)``
  once, then ``advance``; its ``signals()`` (hidden states) are logged per tick.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from dartmpc.control.base import Controller, Observation, Plan
from dartmpc.errors import ConfigError
from dartmpc.runtime.buffer import TIME_EPS
from dartmpc.runtime.cycle import checked_compute_time, next_cycle_start, run_cycle
from dartmpc.runtime.law import LowLevelLoop
from dartmpc.runtime.observe import Observer
from dartmpc.sim.faults import Fault, FaultInjector, fault_records
from dartmpc.sim.frenet import LocalProjector
from dartmpc.sim.opponents import Opponent
from dartmpc.sim.outcome import STOP_GOAL, STOP_OFF_TRACK, Goal, StopRules

_CYCLE, _ARRIVAL, _TICK, _ACTUATION = range(4)

START_TOLERANCE_M = 1.0
"""A start this close past s = 0 (m) is a start on the line (lap timed from t = 0)."""


@dataclass(frozen=True)
class SimConfig:
    """Clock and loop settings. Times in s, rates in Hz.

    ``measurement_noise``: std of additive Gaussian noise per PlantState component (7 values,
    SI units) on every observation; None = exact measurements. ``steering_measured``: False
    hides the steering angle (NaN in every observation: a car without a steering-angle
    sensor; the controller models it from its commands). ``faults``: injected faults
    (:mod:`dartmpc.sim.faults`); ``process_noise``: the plant's own process noise as
    ``(("ax", m/s^2), ("ay", m/s^2), ("yaw", rad/s^2))`` (a process_noise fault adds to it).
    """

    t_max: float = 300.0
    low_level_hz: float = 100.0
    actuation_delay: float = 0.0
    cycle_period: float | None = None
    laps: int = 1
    measurement_noise: tuple[float, ...] | None = None
    underrun_brake: float = 1.0
    goal: Goal | None = None
    footprint: tuple[float, float] | None = None
    actuation_schedule: tuple[tuple[float, float], ...] = ()
    steering_measured: bool = True
    faults: tuple[Fault, ...] = ()
    process_noise: tuple[tuple[str, float], ...] = ()

    def actuation_delay_at(self, t: float) -> float:
        """The plant's true actuation delay (s) for a command issued at ``t`` (s): the last
        ``(time, delay)`` step of ``actuation_schedule`` at or before ``t``, else
        ``actuation_delay``."""
        d = self.actuation_delay
        for t_k, d_k in self.actuation_schedule:
            if t + TIME_EPS >= t_k:
                d = d_k
        return d

    def __post_init__(self) -> None:
        def bad(what: str) -> ConfigError:
            return ConfigError(f"simulation setting {what}")

        if not (math.isfinite(self.t_max) and self.t_max > 0):
            raise bad(f"t_max must be > 0, got {self.t_max!r}")
        if not (math.isfinite(self.low_level_hz) and self.low_level_hz > 0):
            raise bad(f"low_level_hz must be > 0, got {self.low_level_hz!r}")
        if not (math.isfinite(self.actuation_delay) and self.actuation_delay >= 0):
            raise bad(f"actuation_delay must be >= 0, got {self.actuation_delay!r}")
        if self.cycle_period is not None and not (
            math.isfinite(self.cycle_period) and self.cycle_period >= 1.0 / self.low_level_hz - TIME_EPS
        ):
            raise bad(f"cycle_period must be >= one low-level tick, got {self.cycle_period!r}")
        if self.laps < 1:
            raise bad(f"laps must be >= 1, got {self.laps!r}")
        if self.measurement_noise is not None and (
            len(self.measurement_noise) != 7 or min(self.measurement_noise) < 0
        ):
            raise bad("measurement_noise must be 7 standard deviations >= 0")
        if not 0.0 <= self.underrun_brake <= 1.0:
            raise bad(f"underrun_brake must be in [0, 1], got {self.underrun_brake!r}")
        if self.footprint is not None and not min(self.footprint) > 0:
            raise bad(f"footprint (length, width) must be > 0, got {self.footprint!r}")
        for t_k, d_k in self.actuation_schedule:
            if not (math.isfinite(t_k) and t_k >= 0 and math.isfinite(d_k) and d_k >= 0):
                raise bad(f"actuation_schedule entries must be (t >= 0, delay >= 0), "
                          f"got {(t_k, d_k)!r}")

    @property
    def tick(self) -> float:
        """Low-level period (s)."""
        return 1.0 / self.low_level_hz


@dataclass
class SimLog:
    """Everything a run produced. Per-tick rows (``t``, ``state`` (n, 7) true plant state,
    ``u_cmd`` (n, 2) command issued by the low-level loop, ``cycle_row`` index into the cycle
    arrays of the cycle that started in (t_k-1, t_k], else -1); per-cycle arrays; counters.
    ``plans[c]`` = (t_start (s), dt (s), x̄ (N + 1, 7) or None): cycle c's nominal plan in the
    controller-model state layout, as the controller returned it."""

    t: np.ndarray
    state: np.ndarray
    u_cmd: np.ndarray
    s_center: np.ndarray
    cycle_row: np.ndarray
    cycle_t: np.ndarray
    cycle_tc: np.ndarray
    cycle_bound: np.ndarray
    cycle_wall: np.ndarray
    counters: dict[str, int]
    lap_times: list[float]
    completed: bool
    stop_reason: str
    sim_time: float
    wall_time: float
    infos: list[dict] = field(default_factory=list)
    plant_signals: dict[str, np.ndarray] = field(default_factory=dict)
    plans: list[tuple[float, float, np.ndarray | None]] = field(default_factory=list)
    faults: list[dict] = field(default_factory=list)


def _snap(t: float, tick: float) -> float:
    """Snap an event time onto the low-level grid when within TIME_EPS of a tick."""
    k = round(t / tick)
    g = k * tick
    return g if abs(t - g) < TIME_EPS else t


class _LapCounter:
    """Unwrapped centre-line progress; lap k completes when progress passes c0 + k L.

    Closed tracks: the timer starts when the car crosses s = 0 (c0 = L ahead of a start at
    s0 > 0); a start less than ``START_TOLERANCE_M`` past the line counts as on it (timer
    from t = 0, c0 = 0). Open tracks: timer from t = 0, done 1 m before the end.
    """

    def __init__(self, track, s0: float, laps: int) -> None:
        self.L = float(track.length)
        self.closed = bool(track.closed)
        self.laps = laps
        self.s_unw = s0
        self.s_prev = s0
        self.t_prev = 0.0
        if self.closed:
            self.c0 = 0.0 if s0 < START_TOLERANCE_M else self.L  # first crossing ahead
        else:
            self.c0 = 0.0
        self.t_cross = 0.0 if self.c0 == 0.0 else None
        self.lap_times: list[float] = []

    def update(self, t: float, s: float) -> bool:
        """Feed the centre-line s at time t; True once all laps are done."""
        ds = s - self.s_prev
        if self.closed:
            if ds > 0.5 * self.L:
                ds -= self.L
            elif ds < -0.5 * self.L:
                ds += self.L
        s_new = self.s_unw + ds
        target = (
            self.c0 + (len(self.lap_times) + 1) * self.L if self.closed else self.L - 1.0
        )
        if self.t_cross is None and s_new >= self.c0 > self.s_unw:
            self.t_cross = self._interp(t, s_new, self.c0)
        elif self.t_cross is not None and s_new >= target > self.s_unw:
            t_hit = self._interp(t, s_new, target)
            done_before = self.t_cross + sum(self.lap_times)
            self.lap_times.append(t_hit - done_before)
        self.s_unw, self.s_prev, self.t_prev = s_new, s, t
        return len(self.lap_times) >= (self.laps if self.closed else 1)

    def _interp(self, t: float, s_new: float, mark: float) -> float:
        if s_new == self.s_unw:
            return t
        return self.t_prev + (t - self.t_prev) * (mark - self.s_unw) / (s_new - self.s_unw)

    def fraction(self) -> float:
        """Fraction of the requested distance covered so far (0..1)."""
        total = self.L * (self.laps if self.closed else 1)
        start = self.c0 if self.closed else 0.0
        return min(1.0, max(0.0, (self.s_unw - start) / total)) if self.t_cross is not None else 0.0


class Simulation:
    """One closed loop that a caller steps cycle by cycle: the caller is the high-level
    controller (see the module docstring for the clock and the low-level loop).

    Contract:

    - ``next_cycle()`` processes events (plant integration, low-level ticks, plan arrivals,
      actuation arrivals) until the next high-level cycle starts and returns that cycle's
      :class:`Observation` (at that time, with the configured measurement noise), or None
      once the run has stopped (``done``; then ``stop_reason`` says why). Calling it again
      before ``submit`` raises :class:`~dartmpc.errors.ConfigError`.
    - ``submit(plan, ...)`` hands over the plan of the cycle returned last. Its computation
      time t_c is ``compute_time`` when given (s, told by the caller), else
      ``compute_delay.sample(wall, rng)`` — ``wall`` (s) is the caller's wall-clock time of
      the cycle (used by the ``measured`` sources). The plan arrives in the buffer at
      t + t_c; the next cycle starts at t + max(t_c, one tick) (with ``cycle_period``: on the
      first multiple of the period at or after that). ``bound`` (s) is the computation-time
      bound the controller used this cycle (logged, e.g. for the delay-bound coverage);
      ``plan.info`` is logged and its ``infeasible`` / ``fallback`` flags are counted.
      Returns t_c.
    - Plans carrying ``K`` and ``x`` get the tube feedback K (x − x̄) at each tick with
      x = ``feedback_state(observation)`` (a controller's :meth:`Controller.feedback_state`);
      a Simulation without ``feedback_state`` refuses such plans.
    - ``log()`` returns the :class:`SimLog` of the ticks so far (complete once ``done``).
    - ``watch_actuation(t, u, measured_state)``, when given, is called at every tick with the
      command ``u`` = (δ, pedal) just issued and the measured plant state (the input of a
      controller's online actuation estimator, :mod:`dartmpc.actuation`).
    - ``config.faults`` are injected (:class:`~dartmpc.sim.faults.FaultInjector`); a
      ``solver_failure`` fault calls ``solver_faults(k)`` (a controller's
      ``inject_solver_failures``) at the first cycle after its onset.

    The random stream ``rng`` is drawn in event order (observation noise, then t_c of that
    cycle, ...), so a caller that submits the same plans gets the same trajectory.
    """

    def __init__(
        self,
        plant,
        compute_delay,
        *,
        track,
        reference,
        x0: np.ndarray,
        config: SimConfig,
        rng: np.random.Generator,
        opponents: Sequence[Opponent] = (),
        feedback_state: Callable[[Observation], np.ndarray] | None = None,
        progress: Callable[[float, float], None] | None = None,
        watch_actuation: Callable[[float, tuple[float, float], np.ndarray], None] | None = None,
        solver_faults: Callable[[int], None] | None = None,
    ) -> None:
        self.plant = plant
        self.watch_actuation = watch_actuation
        self._applied_issue = -math.inf   # issue time of the command acting on the plant
        self.compute_delay = compute_delay
        self.config = config
        self.rng = rng
        self.feedback_state = feedback_state
        self.progress = progress
        self._tick = config.tick
        self.faults = (FaultInjector(config.faults, plant, track_length=float(track.length),
                                     closed=bool(track.closed), tick=config.tick,
                                     base_noise=dict(config.process_noise))
                       if config.faults else None)
        self.solver_faults = solver_faults
        if solver_faults is None and any(f.kind == "solver_failure" and f.active_level
                                         for f in config.faults):
            raise ConfigError("fault solver_failure needs a controller that can fail its "
                              "solver on purpose (plan-a)")
        self.observer = Observer(reference, opponents, config.measurement_noise, rng,
                                 unmeasured=() if config.steering_measured else (6,),
                                 perturb=None if self.faults is None else self.faults.measure)
        self._proj = LocalProjector(track)
        s0 = self._proj.project(float(x0[0]), float(x0[1]))[0]
        self._laps = _LapCounter(track, s0, config.laps)
        self._stops = StopRules(LocalProjector(track), *(config.footprint or (0.0, 0.0)),
                                goal=config.goal, opponents=opponents)
        self._loop = LowLevelLoop(float(plant.delta_max),
                                  underrun_brake=config.underrun_brake, hold_delta=float(x0[6]))
        self.state = plant.reset(np.array(x0, dtype=float))
        self.t = 0.0
        self._u_plant = (float(x0[6]), 0.0)
        self._cycles = {"cycles": 0, "infeasible_cycles": 0, "fallback_cycles": 0}
        self._rows_t: list[float] = []
        self._rows_x: list[np.ndarray] = []
        self._rows_u: list[tuple[float, float]] = []
        self._rows_s: list[float] = []
        self._rows_c: list[int] = []
        self._rows_sig: list[dict[str, float]] = []
        self._cyc_t: list[float] = []
        self._cyc_tc: list[float] = []
        self._cyc_b: list[float] = []
        self._cyc_w: list[float] = []
        self._infos: list[dict] = []
        self._plans: list[tuple[float, float, np.ndarray | None]] = []
        self._pending_cycle = -1
        self._heap: list = [(0.0, _CYCLE, 0, None), (0.0, _TICK, 1, 0)]
        self._seq = 2
        self.stop_reason = "t_max"
        self.done = False
        self._k_tick = 0
        self._cycle_t: float | None = None   # start of the cycle awaiting its plan
        self._wall0 = time.perf_counter()
        self._wall_end: float | None = None

    def _push(self, t: float, kind: int, payload) -> None:
        heapq.heappush(self._heap, (t, kind, self._seq, payload))
        self._seq += 1

    def next_cycle(self) -> Observation | None:
        """Run until the next high-level cycle starts; its observation (None once done)."""
        if self._cycle_t is not None:
            raise ConfigError("Simulation.next_cycle: submit the pending cycle's plan first")
        while not self.done and self._heap:
            te, kind, _, payload = heapq.heappop(self._heap)
            if te > self.t:
                self.state = self.plant.advance(self.state, self._u_plant, te - self.t)
                self.t = te
                if not np.isfinite(self.state).all():
                    self.stop_reason, self.done = "non-finite state", True
                    break
            if kind == _ACTUATION:
                t_issue, u = payload
                if t_issue >= self._applied_issue:   # never replace a newer command
                    self._applied_issue, self._u_plant = t_issue, u
            elif kind == _TICK:
                self._low_level_tick()
            elif kind == _CYCLE:
                self._cycle_t = self.t
                if self.faults is not None and (k := self.faults.solver_failures_due(self.t)):
                    self.solver_faults(k)
                return self.observer.observe(self.t, self.state)
            else:  # _ARRIVAL
                self._loop.receive(payload, self.t)
        if self._wall_end is None:
            self._wall_end = time.perf_counter()
        return None

    def submit(self, plan: Plan, *, wall: float = 0.0, bound: float = math.nan,
               compute_time: float | None = None) -> float:
        """Hand over the pending cycle's ``plan``; returns its computation time t_c (s)."""
        t = self._cycle_t
        if t is None:
            raise ConfigError("Simulation.submit: no cycle is waiting for a plan")
        t_c = checked_compute_time(self.sample_compute_time(wall) if compute_time is None
                                   else compute_time)
        if plan.K is not None and plan.x is not None and self.feedback_state is None:
            raise ConfigError("Simulation.submit: a plan with tube feedback (K, x) needs "
                              "feedback_state")
        self._cycle_t = None
        info = dict(plan.info) if plan.info else {}
        c = self._cycles
        c["cycles"] += 1
        c["infeasible_cycles"] += bool(info.get("infeasible", False))
        c["fallback_cycles"] += bool(info.get("fallback", False))
        self._pending_cycle = len(self._cyc_t)
        self._cyc_t.append(t)
        self._cyc_tc.append(t_c)
        self._cyc_b.append(float(bound))
        self._cyc_w.append(float(wall))
        self._infos.append(info)
        self._plans.append((float(plan.t_start), float(plan.dt), plan.x))
        tick = self._tick
        if self.faults is None or not self.faults.drop_plan(t):
            self._push(_snap(t + t_c, tick), _ARRIVAL, plan)
        finish = next_cycle_start(t, t_c, tick, self.config.cycle_period)
        self._push(_snap(finish, tick), _CYCLE, None)
        return t_c

    def sample_compute_time(self, wall: float) -> float:
        """t_c (s) from the compute-delay source for a cycle of ``wall`` s (draws ``rng``),
        lengthened by a ``compute_spike`` fault."""
        if self.compute_delay is None:
            raise ConfigError("Simulation: no compute-delay source, pass compute_time")
        t_c = float(self.compute_delay.sample(wall, self.rng))
        if self.faults is not None and self._cycle_t is not None:
            t_c = self.faults.compute_time(self._cycle_t, t_c)
        return t_c

    def _low_level_tick(self) -> None:
        t, state, cfg = self.t, self.state, self.config
        fb, seen = self.feedback_state, []
        st = state.tolist()
        s_c, e_c, wl, wr = self._proj.project(st[0], st[1])
        if self.faults is not None:
            self.faults.on_tick(t, state, s_c, self._laps.s_unw)

        def feedback() -> np.ndarray:   # only for plans with tube feedback
            obs = self.observer.observe(t, state)
            seen.append(obs.state)
            return fb(obs)

        d, p = self._loop.command(t, None if fb is None else feedback)
        meas = seen[0] if seen else None
        t_a = cfg.actuation_delay_at(t) if cfg.actuation_schedule else cfg.actuation_delay
        if self.faults is not None:
            t_a += self.faults.extra_actuation_delay(t)
        if t_a == 0.0:
            self._u_plant, self._applied_issue = (d, p), t
        else:
            self._push(_snap(t + t_a, self._tick), _ACTUATION, (t, (d, p)))
        if self.watch_actuation is not None:
            if meas is None:
                meas = self.observer.observe(t, state).state
            self.watch_actuation(t, (d, p), meas)
        self._rows_t.append(t)
        self._rows_x.append(state)
        self._rows_u.append((d, p))
        self._rows_s.append(s_c)
        self._rows_c.append(self._pending_cycle)
        self._rows_sig.append(self.plant.signals())
        self._pending_cycle = -1
        if self._laps.update(t, s_c):
            self.stop_reason, self.done = "completed", True
        elif self._stops.footprint_outside(st[0], st[1], st[2], max(e_c - wl, -wr - e_c)):
            self.stop_reason, self.done = STOP_OFF_TRACK, True
        elif self._stops.goal_reached(t, self._laps.s_unw):
            self.stop_reason, self.done = STOP_GOAL, True
        self._k_tick += 1
        t_next = self._k_tick * self._tick
        if self.done or t_next > cfg.t_max + TIME_EPS:
            self.done = True
            return
        self._push(t_next, _TICK, self._k_tick)
        if self.progress is not None and self._k_tick % max(1, round(cfg.low_level_hz)) == 0:
            self.progress(t, self._laps.fraction())

    def ticks_since(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Time (n,), true plant state (n, 7) and centre-line s (n,) of the ticks from the
        k-th on (a stepping caller's view of the log without copying all of it)."""
        return (np.asarray(self._rows_t[k:]), np.asarray(self._rows_x[k:]).reshape(-1, 7),
                np.asarray(self._rows_s[k:]))

    @property
    def counters(self) -> dict[str, int]:
        """cycles, buffer_underruns, no_plan_ticks, infeasible_cycles, fallback_cycles,
        late_plans, plans_arrived, stale_plans, stale_plan_ticks (so far;
        :mod:`dartmpc.runtime.law`)."""
        loop, c = self._loop.counters(), self._cycles
        return {"cycles": c["cycles"], "buffer_underruns": loop["buffer_underruns"],
                "no_plan_ticks": loop["no_plan_ticks"],
                "infeasible_cycles": c["infeasible_cycles"],
                "fallback_cycles": c["fallback_cycles"],
                "late_plans": loop["late_plans"], "plans_arrived": loop["plans_arrived"],
                "stale_plans": loop["stale_plans"],
                "stale_plan_ticks": loop["stale_plan_ticks"]}

    @property
    def lap_fraction(self) -> float:
        """Fraction (0..1) of the requested laps covered so far along the centre line."""
        return self._laps.fraction()

    def log(self) -> SimLog:
        """The :class:`SimLog` of the run so far (complete once ``done``)."""
        counters = self.counters
        end = self._wall_end if self._wall_end is not None else time.perf_counter()
        return SimLog(
            t=np.asarray(self._rows_t),
            state=np.asarray(self._rows_x).reshape(-1, 7),
            u_cmd=np.asarray(self._rows_u).reshape(-1, 2),
            s_center=np.asarray(self._rows_s),
            cycle_row=np.asarray(self._rows_c, dtype=int),
            cycle_t=np.asarray(self._cyc_t),
            cycle_tc=np.asarray(self._cyc_tc),
            cycle_bound=np.asarray(self._cyc_b),
            cycle_wall=np.asarray(self._cyc_w),
            counters=counters,
            lap_times=list(self._laps.lap_times),
            completed=self.stop_reason == "completed",
            stop_reason=self.stop_reason,
            sim_time=self.t,
            wall_time=end - self._wall0,
            infos=list(self._infos),
            plant_signals={k: np.array([row.get(k, math.nan) for row in self._rows_sig])
                           for k in dict.fromkeys(k for row in self._rows_sig for k in row)},
            plans=list(self._plans),
            faults=fault_records(self.faults, self._infos),
        )


def simulate(plant, controller: Controller, compute_delay, *,
             stop: Callable[[], bool] | None = None, **sim_options) -> SimLog:
    """Run one closed loop (see module docstring) and return its :class:`SimLog`.

    ``sim_options``: :class:`Simulation`'s keywords (``track``, ``reference``, ``x0``,
    ``config``, ``rng``, ``opponents``, ``progress``) — ``feedback_state`` and
    ``watch_actuation`` come from ``controller``. Once ``stop()`` is true the run ends before
    the next cycle (``stop_reason`` "interrupted"). A :class:`Simulation` stepped with
    ``controller``: per cycle ``plan``, then the sampled t_c, ``compute_bound`` (the bound
    that cycle used), ``observe_compute_time(t_c)`` (:func:`dartmpc.runtime.cycle.run_cycle`);
    a controller whose ``actuation_estimator`` is not None or that ``watches_actuation`` (or any controller with
    ``observe_actuation`` when the steering angle is not measured: it models the angle from
    its commands) gets every tick's ``observe_actuation(t, u, measured_state)``.
    """
    config = sim_options["config"]
    wants = (getattr(controller, "actuation_estimator", None) is not None
             or getattr(controller, "watches_actuation", False)
             or (not config.steering_measured and hasattr(controller, "observe_actuation")))
    watch = controller.observe_actuation if wants else None
    sim = Simulation(plant, compute_delay, feedback_state=controller.feedback_state,
                     watch_actuation=watch,
                     solver_faults=getattr(controller, "inject_solver_failures", None),
                     **sim_options)
    while (obs := sim.next_cycle()) is not None:
        if stop is not None and stop():
            sim.stop_reason, sim.done = "interrupted", True
            break
        c = run_cycle(controller, obs, sim.sample_compute_time)
        sim.submit(c.plan, wall=c.wall, bound=c.bound, compute_time=c.t_c)
    return sim.log()
