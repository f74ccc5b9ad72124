"""The execution runtime, once: plan selection, late plans, re-stamping, the low-level law
(tube feedback, clipping, underrun braking), the predictor replaying the same law, and the
thread-safe ControllerRuntime."""

from __future__ import annotations

import threading
import time
from dataclasses import replace

import numpy as np
import pytest
from fakes import ScriptedController, StraightReference

from dartmpc import ConfigError, ControllerRuntime, Plan
from dartmpc.control.compensation import DelayCompensation
from dartmpc.control.model.dynamics import ControllerParams
from dartmpc.runtime import TIME_EPS, LowLevelLoop, PlanBuffer, run_cycle
from dartmpc.runtime.buffer import STALE_FRACTION

DMAX = 0.4


def _plan(t_start, u, dt=0.01, **kw):
    return Plan(t_start, dt, np.asarray(u, dtype=float), **kw)


def test_selection_newest_arrived_and_started_plan_with_one_tolerance():
    buf = PlanBuffer()
    buf.push(_plan(0.0, [[0.1, 0.0]] * 50), arrival=0.0)
    buf.push(_plan(0.1, [[0.2, 0.0]] * 50), arrival=0.02)      # waits for its t_start
    buf.push(_plan(0.05, [[0.3, 0.0]] * 50), arrival=0.08)     # arrives later
    assert buf.lookup(0.04)[0].u[0][0] == 0.1                 # plan 1 has not started
    assert buf.lookup(0.07)[0].u[0][0] == 0.1                 # plan 2 has not arrived
    assert buf.lookup(0.08)[0].u[0][0] == 0.3
    entry, k, frac = buf.lookup(0.1 - 0.5 * TIME_EPS)          # float error of sums absorbed
    assert entry.u[0][0] == 0.3 and k == 5 and frac == 0.0
    e, k, _ = buf.lookup(0.1 + 0.2)                            # 0.30000000000000004
    assert e.u[0][0] == 0.3 and k == 25
    assert buf.late_plans == 1 and buf.plans == 3              # plan 2 arrived after t_start


def test_late_part_is_dropped_and_start_on_arrival_plans_are_restamped():
    loop = LowLevelLoop(DMAX, hold_delta=0.0)
    u = [[0.01 * k, 0.0] for k in range(50)]
    loop.receive(_plan(0.0, u), arrival=0.03)                  # late: steps 0..2 never used
    assert loop.command(0.02, None) == (0.0, 0.0)              # no plan yet: hold, no pedal
    assert loop.command(0.03, None)[0] == pytest.approx(0.03)
    loop.receive(_plan(0.0, u, start_on_arrival=True), arrival=0.05)
    assert loop.command(0.05, None)[0] == 0.0                  # u[0] applies on arrival
    assert loop.command(0.06, None)[0] == pytest.approx(0.01)
    c = loop.counters()
    assert c["late_plans"] == 1 and c["plans_arrived"] == 2 and c["no_plan_ticks"] == 1


def test_underrun_brakes_with_the_steering_held_and_bad_commands_brake():
    loop = LowLevelLoop(DMAX, underrun_brake=0.7, hold_delta=0.0)
    loop.receive(_plan(0.0, [[0.05, 0.5]] * 3, dt=0.05), arrival=0.0)
    assert loop.command(0.10, None) == (0.05, 0.5)
    assert loop.command(0.15, None) == (0.05, -0.7)           # ran out
    assert loop.command(0.16, None) == (0.05, -0.7)
    assert loop.counters()["buffer_underruns"] == 2
    loop.receive(_plan(0.2, [[np.nan, 0.3]]), arrival=0.2)
    assert loop.command(0.2, None) == (0.05, -0.7)            # never replay non-finite data


def test_a_plan_later_than_half_its_horizon_brakes_in_the_loop_and_the_predictor():
    """A plan arriving more than STALE_FRACTION of its horizon after its t_start is not
    entered mid-horizon: the loop brakes with the steering held until a newer plan takes
    over (counted), and the delay predictor replays the same brake."""
    assert STALE_FRACTION == 0.5
    P = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=176e3, Cr=196e3,
                         K_delta=11.0, K_p=7.5, K_f=0.05, delta_max=DMAX, delta_rate_max=1.2,
                         width=2.0, length=4.6)
    comp = DelayCompensation("full", t_a=0.03, t_h=1.5, model=P)
    loop = LowLevelLoop(DMAX, hold_delta=0.0)
    plans = [(_plan(0.0, [[0.05, 0.5]] * 10, dt=0.05), 0.0),
             (_plan(0.1, [[0.3, 0.8]] * 10, dt=0.05), 0.35),   # 0.25 s late: entered, k = 5
             (_plan(0.4, [[-0.3, 1.0]] * 10, dt=0.05), 0.7),   # 0.3 s of 0.5 late: stale
             (_plan(0.8, [[0.1, 0.2]] * 10, dt=0.05), 0.8)]    # on time: takes over
    x = np.zeros(7)
    sent = {}
    for plan, arrival in plans:
        comp.history.push(plan, arrival)
        entry = loop.receive(plan, arrival)
        for tau in np.arange(arrival, arrival + 0.1, 0.01):
            predicted = comp._sent(tau, None, tau, [x], float(loop.last_delta))
            sent[round(tau, 2)] = loop.command(tau, lambda: x)
            assert tuple(predicted) == sent[round(tau, 2)], tau
        assert entry.stale == (plan.t_start == 0.4)
    assert sent[0.35] == (0.3, 0.8)             # late by half its horizon: still entered
    assert sent[0.7] == sent[0.79] == (0.3, -1.0)   # stale: brake, the steering held
    assert sent[0.8] == (0.1, 0.2)
    c = loop.counters()
    assert c["stale_plans"] == 1 and c["stale_plan_ticks"] == 10 and c["late_plans"] == 2
    assert comp.history.stale_plans == 1


def test_law_adds_tube_feedback_on_the_interpolated_nominal_and_clips():
    K = np.zeros((2, 7))
    K[0, 1], K[1, 3] = -0.1, -0.5
    x = np.zeros((3, 7))
    x[:, 3] = [10.0, 12.0, 14.0]                               # nominal speed 10 -> 14
    loop = LowLevelLoop(DMAX, hold_delta=0.0)
    loop.receive(_plan(0.0, [[0.1, 0.2], [0.1, 0.2]], dt=0.1, x=x, K=K), arrival=0.0)
    state = np.zeros(7)
    state[1], state[3] = 1.0, 11.0                             # 1 m off, on the nominal speed
    d, p = loop.command(0.05, lambda: state)                   # x̄_vx(0.05) = 11
    assert d == pytest.approx(0.1 - 0.1) and p == pytest.approx(0.2)
    state[1], state[3] = -20.0, 5.0
    assert loop.command(0.06, lambda: state) == (DMAX, 1.0)   # clipped to the limits
    loop.receive(_plan(0.1, [[-3.0, -7.0]]), arrival=0.1)
    assert loop.command(0.1, lambda: state) == (-DMAX, -1.0)


def test_feedback_keeps_the_pedal_inside_the_plans_traction_range():
    """The tube feedback moves the pedal at most to the plan's ``pedal_range`` (the traction
    limits its QP was solved under); the plan's own pedal always stays allowed."""
    K = np.zeros((2, 7))
    K[1, 3] = -0.5                                             # behind the plan: more pedal
    x = np.zeros((3, 7))
    x[:, 3] = 20.0
    loop = LowLevelLoop(DMAX, hold_delta=0.0)
    plan = replace(_plan(0.0, [[0.0, 0.3], [0.0, 0.6]], dt=0.1, x=x, K=K),
                   pedal_range=np.array([[-0.2, 0.4], [-0.3, 0.5]]))
    loop.receive(plan, arrival=0.0)
    state = np.zeros(7)
    state[3] = 19.0                                            # 1 m/s slow: +0.5 wanted
    assert loop.command(0.0, lambda: state)[1] == pytest.approx(0.4)
    assert loop.command(0.1, lambda: state)[1] == pytest.approx(0.6)   # ū above its cap
    state[3] = 22.0                                            # 2 m/s fast: -1.0 wanted
    assert loop.command(0.12, lambda: state)[1] == pytest.approx(-0.3)
    free = LowLevelLoop(DMAX, hold_delta=0.0)
    free.receive(replace(plan, pedal_range=None), arrival=0.0)
    state[3] = 19.0
    assert free.command(0.0, lambda: state)[1] == pytest.approx(0.8)


def test_the_predictor_replays_the_same_law():
    """DelayCompensation predicts what the loop sends: clipping and underrun braking too."""
    P = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=176e3, Cr=196e3,
                         K_delta=11.0, K_p=7.5, K_f=0.05, delta_max=DMAX, delta_rate_max=1.2,
                         width=2.0, length=4.6)
    comp = DelayCompensation("full", t_a=0.03, t_h=1.5, model=P)
    loop = LowLevelLoop(DMAX, hold_delta=0.0)
    plan = _plan(0.0, [[0.9, 0.4], [0.1, 2.0]], dt=0.05)
    comp.history.push(plan, 0.0)
    loop.receive(plan, 0.0)
    x = np.zeros(7)
    for tau in (0.0, 0.06, 0.1, 0.12):
        sent = comp._sent(tau, None, tau, [x], float(loop.last_delta))
        assert tuple(sent) == loop.command(tau, lambda: x), tau
    assert tuple(sent) == (0.1, -1.0)                          # underrun in both


class _Slow(ScriptedController):
    """Scripted controller: plan k steers 0.01 k for 40 ticks (+ a tube feedback that is
    zero on the nominal); sleeps ``pause`` s per plan."""

    name = "slow"
    bound = 0.02

    def __init__(self, pause=0.0):
        self.reference = StraightReference()
        self.pause, self.k, self.seen = pause, 0, []

    def reset(self, seed):
        self.k = 0

    def plan(self, obs):
        time.sleep(self.pause)
        self.k += 1
        self.seen.append(obs.t)
        K = np.zeros((2, 7))
        K[0, 1] = -0.1
        x = np.tile(np.asarray(obs.state, dtype=float), (41, 1))
        return Plan(obs.t, 0.01, np.full((40, 2), [0.01 * self.k, 0.5]), x=x, K=K)


def test_runtime_times_cycles_by_wall_clock_or_as_told():
    rt = ControllerRuntime(_Slow(pause=0.02), delta_max=DMAX)
    x = np.zeros(7)
    measured = rt.replan(0.0, x)
    assert measured.t_c >= 0.02 and measured.t_c == measured.wall
    assert rt.command(0.0, x) == (0.0, 0.0)                    # not arrived yet
    assert rt.command(measured.t_c + 1e-6, x)[0] == pytest.approx(0.01)
    told = rt.replan(0.1, x, compute_time=0.05)
    assert told.t_c == 0.05 and told.arrival == pytest.approx(0.15) and told.bound == 0.02
    assert rt.next_cycle_at == pytest.approx(0.15)
    assert rt.command(0.14, x)[0] == pytest.approx(0.01)
    assert rt.command(0.15, x)[0] == pytest.approx(0.02)
    assert list(rt.timings()["t_c"]) == [measured.t_c, 0.05]
    with pytest.raises(ConfigError):
        rt.replan(0.2, x, compute_time=-1.0)
    with pytest.raises(ConfigError):
        run_cycle(_Slow(), rt._observer.observe(0.0, x), float("nan"))


def test_concurrent_replan_and_command_are_consistent():
    """A planning thread and a 'low-level' thread hammer the runtime: no exception, every
    command is one the law can issue from a plan that had arrived, counters add up."""
    ctrl = _Slow(pause=0.001)
    rt = ControllerRuntime(ctrl, delta_max=DMAX)
    x = np.zeros(7)
    x_now = x.copy()
    x_now[1] = 0.5                                             # 0.5 m off: feedback -0.05
    t0 = time.perf_counter()
    errors, commands = [], []
    stop = threading.Event()

    def now():
        return time.perf_counter() - t0

    def planner():
        try:
            while not stop.is_set():
                rt.replan(now(), x)
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    th = threading.Thread(target=planner)
    th.start()
    try:   # at least 3000 commands and 11 plans: a loaded machine may starve the planner
        while (len(commands) < 3000 or ctrl.k <= 10) and now() < 60.0:
            commands.append(rt.command(now(), x_now))
    except Exception as exc:  # noqa: BLE001
        errors.append(exc)
    finally:
        stop.set()
        th.join()
    assert not errors
    c = rt.counters()
    assert c["cycles"] == c["plans_arrived"] == ctrl.k > 10
    valid = {(0.0, 0.0)} | {(round(0.01 * k - 0.05, 9), 0.5) for k in range(1, ctrl.k + 1)}
    bad = [u for u in commands if (round(u[0], 9), u[1]) not in valid]
    assert not bad, bad[:5]
    steer = [d for d, p in commands if p == 0.5]
    assert np.all(np.diff(steer) >= -1e-12)                    # newer plans only, in order


def test_runtime_keeps_the_controllers_cycle_period_and_rejects_a_controller_without_one():
    """``cycle_period`` is a field of the Controller protocol, not a side channel: a fixed
    period sets the next cycle's start; a controller without the field is refused."""
    ctrl = _Slow()
    ctrl.cycle_period = 0.1
    rt = ControllerRuntime(ctrl, delta_max=DMAX)
    rt.replan(0.0, np.zeros(7), compute_time=0.03)
    assert rt.next_cycle_at == pytest.approx(0.1)          # the period, not t_c = 0.03

    class _NoPeriod:
        reference = StraightReference()

        def plan(self, obs): ...
        def observe_compute_time(self, t_c): ...
        def compute_bound(self): ...
        def feedback_state(self, obs): ...

    with pytest.raises(ConfigError, match="cycle_period"):
        ControllerRuntime(_NoPeriod(), delta_max=DMAX)
