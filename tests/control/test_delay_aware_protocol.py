"""The delay-aware controller's protocol, the same for every plan plugged into it (issue 20,
item 1): the fallback ladder, its counters, ``compute_bound`` and a plan() that never raises.

Parametrised over the controllers built on :class:`dartmpc.control.delay_aware.DelayAwareController`
(Plan A's tube MPC, Plan B's policy + guard), as ``tests/delay``'s protocol tests run over the
estimators: a new plan plugged in gets the same checks by adding one builder here.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest

from dartmpc.control.base import Observation
from dartmpc.control.compensation import ActuationTracker
from dartmpc.control.controllers.plan_a import PlanAController
from dartmpc.control.controllers.plan_b import PlanBController
from dartmpc.control.delay_aware import DelayAwareController, SolveFailure, SolveStrategy
from dartmpc.control.model.dynamics import ControllerParams
from dartmpc.track import Track

P = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=176e3, Cr=196e3, K_delta=11.0,
                     K_p=7.5, K_f=0.05, delta_max=0.4, delta_rate_max=1.2, width=2.0,
                     length=4.6)


def _speed(s):
    return np.full(np.shape(s), 20.0)


@lru_cache(maxsize=1)
def _straight() -> Track:
    """A 1.5 km straight along +x, 5 m each side (s = x, e = y)."""
    s = np.linspace(0.0, 1500.0, 751)
    return Track.from_centerline("straight-protocol", np.column_stack([s, 0 * s]), 5.0, 5.0,
                                 closed=False)


BUILDERS = {
    "plan-a": lambda mode: PlanAController(_straight(), _speed, P, compensation=mode,
                                           t_a=0.03),
    "plan-b": lambda mode: PlanBController(_straight(), _speed, P, compensation=mode,
                                           t_a=0.03),
}


def obs(t, y=0.0, v=20.0):
    return Observation(t=t, state=np.array([20.0 * t, y, 0.0, v, 0.0, 0.0, 0.0]), s=20.0 * t,
                       e1=y, e2=0.0)


def _fail(cycle, **_):
    return SolveFailure("forced", "qp_failed", infeasible=True, capped=True, qp_ms=1.0,
                        iterations=7)


def _raise(cycle, **_):
    raise RuntimeError("boom")


def _finite(plan) -> bool:
    return bool(np.all(np.isfinite(plan.u)) and (plan.x is None or np.all(np.isfinite(plan.x))))


@pytest.fixture(params=sorted(BUILDERS))
def make(request):
    return BUILDERS[request.param]


def test_every_plan_is_the_composed_controller(make):
    c = make("full")
    assert isinstance(c, DelayAwareController) and c.name == c.solver.name
    # composition: the parts are held, the skeleton has no base class to inherit them from
    assert DelayAwareController.__mro__[1:] == (object,)
    assert isinstance(c.actuation, ActuationTracker) and c.actuation.compensation is c.compensation
    c.set_steering_lag(13.0)                     # the tracker reads the controller's lag
    assert c.actuation.steering_lag() == 13.0 == c.compensation.model.K_delta
    assert c.solver.limits_t_a() == c.actuation.bound_t_a() == c.compensation.t_a
    # every member of the strategy protocol, the ones the controller sets included: the
    # speed hold is the tracker's warm-up, wired for every plan (no capability probing)
    assert isinstance(c.solver, SolveStrategy)
    assert c.solver.hold_speed == c.actuation.warming_up


def test_a_failed_solve_replays_the_solved_plan_then_brakes_and_is_counted(make, monkeypatch):
    c = make("full")
    first = c.plan(obs(0.0))
    c.observe_compute_time(0.05)
    assert not first.info["fallback"]
    assert (first.info["cycles"], first.info["fallback_cycles"], first.info["capped_cycles"]) \
        == (1, 0, 0)
    monkeypatch.setattr(c.solver, "solve", _fail)
    plan = c.plan(obs(0.05))
    c.observe_compute_time(0.05)
    i = plan.info
    assert i["fallback"] and i["fallback_kind"] == "shifted" and i["fallback_reason"] == "qp_failed"
    assert (i["cycles"], i["fallback_cycles"], i["capped_cycles"], i["fallback_streak"]) \
        == (2, 1, 1, 1)
    assert i["infeasible_cycles"] == first.info["infeasible_cycles"] + 1
    assert i["qp_ms"] == 1.0 and i["iterations"] == 7 and _finite(plan)
    # the replayed plan is the solved one moved to the new start (same commands one step on)
    step = round(0.05 / first.dt)
    np.testing.assert_allclose(plan.u[: len(first.u) - step], first.u[step:])
    # far past the solved plan's end nothing is left to replay: braking, pedal -1
    late = c.plan(obs(30.0))
    assert late.info["fallback_kind"] == "brake" and np.all(late.u[:, 1] <= -0.5)
    assert late.info["fallback_cycles"] == 2 and late.info["fallback_streak"] == 2


def test_a_solved_cycle_after_fallbacks_resets_the_streak(make, monkeypatch):
    c = make("full")
    c.plan(obs(0.0))
    c.observe_compute_time(0.05)
    with monkeypatch.context() as m:
        m.setattr(c.solver, "solve", _fail)
        assert c.plan(obs(0.05)).info["fallback_streak"] == 1
        c.observe_compute_time(0.05)
    plan = c.plan(obs(0.1))
    assert not plan.info["fallback"] and plan.info["fallback_cycles"] == 1
    with monkeypatch.context() as m:
        m.setattr(c.solver, "solve", _fail)
        c.observe_compute_time(0.05)
        assert c.plan(obs(0.15)).info["fallback_streak"] == 1


@pytest.mark.parametrize("bad,reason", [
    (Observation(t=math.nan, state=np.array([0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 0.0]), s=0.0,
                 e1=0.0, e2=0.0), "non_finite_time"),
    (Observation(t=0.1, state=np.full(7, np.nan), s=math.nan, e1=math.nan, e2=math.nan),
     "non_finite_state"),
])
def test_non_finite_input_brakes_with_finite_commands(make, bad, reason):
    c = make("full")
    c.plan(obs(0.0))
    c.observe_compute_time(0.05)
    plan = c.plan(bad)
    assert plan.info["fallback"] and plan.info["fallback_reason"] == reason
    assert plan.info["fallback_kind"] == "brake" and np.all(plan.u[:, 1] <= -0.5)
    assert math.isfinite(plan.t_start) and _finite(plan)
    c.observe_compute_time(0.05)
    after = c.plan(obs(0.15))        # the bad cycle left nothing non-finite behind
    assert _finite(after) and math.isfinite(c.compute_bound())


def test_an_exception_in_the_strategy_is_a_counted_fallback(make, monkeypatch):
    c = make("full")
    monkeypatch.setattr(c.solver, "solve", _raise)
    plan = c.plan(obs(0.0))
    assert plan.info["fallback_reason"] == "error" and "boom" in plan.info["status"]
    assert plan.info["fallback_cycles"] == 1 and _finite(plan)


@pytest.mark.parametrize("mode", ["none", "fixed", "computation", "full"])
def test_compute_bound_is_the_estimators_bound_in_every_mode(make, mode):
    """compute_bound means the same for every plan and mode: the estimator's t̂_c (s), also
    in mode ``none`` where the shift does not use it."""
    c = make(mode)
    for k in range(20):
        c.plan(obs(0.05 * k))
        c.observe_compute_time(0.02 + 0.01 * (k % 3))
        assert c.compute_bound() == float(c.estimator.bound) > 0.0
    ref = make("full")
    for k in range(20):
        ref.plan(obs(0.05 * k))
        ref.observe_compute_time(0.02 + 0.01 * (k % 3))
    assert c.compute_bound() == ref.compute_bound()
