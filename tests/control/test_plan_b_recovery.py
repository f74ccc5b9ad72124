"""Plan B's recovery: without a policy proposal (or with a failed one and no plan left to
replay) the guard refines a line-returning proposal, so that the car drives back to the line
instead of braking for the rest of the run."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from fakes import race_car_params

from dartmpc.control.base import Observation
from dartmpc.control.controllers.plan_b import PlanBConfig, PlanBController
from dartmpc.control.learned.guard import recovery_rollout
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import rollout
from dartmpc.track import Track

I = MODEL.index


@lru_cache(maxsize=1)
def _straight() -> Track:
    s = np.linspace(0.0, 800.0, 401)
    return Track.from_centerline("straight-recovery", np.column_stack([s, 0 * s]), 5.0, 5.0,
                                 closed=False)


def _limit(s):
    return np.full(np.shape(s), 20.0)


def _broken_policy(xi):
    raise RuntimeError("policy out of its domain")


def _obs(t: float, x: np.ndarray) -> Observation:
    """Observation of controller state ``x`` on the straight (world x = s, y = e1)."""
    e2, v = float(x[I.E2]), float(x[I.VX])
    vy = (float(x[I.DE1]) - v * np.sin(e2)) / np.cos(e2)
    state = np.array([x[I.S], x[I.E1], e2, v, vy, x[I.DE2], x[I.DELTA]])
    return Observation(t=t, state=state, s=float(x[I.S]), e1=float(x[I.E1]), e2=e2)


def _start(e1: float, v: float) -> np.ndarray:
    x = np.zeros(7)
    x[I.E1], x[I.VX], x[I.S] = e1, v, 50.0
    return x


def test_the_recovery_proposal_steers_back_and_accelerates():
    p = race_car_params()
    X, U = recovery_rollout(_start(2.5, 3.0), 30, 0.05, p, _straight(), _limit)
    assert np.all(np.isfinite(X)) and np.all(np.isfinite(U))
    assert U[0, 0] < 0.0 and U[0, 1] > 0.0           # right, towards e1 = 0; speed up
    assert abs(X[-1, I.E1]) < 2.5 and X[-1, I.VX] > 3.0


def _drive(ctrl: PlanBController, x: np.ndarray, seconds: float):
    """Closed loop on the controller model (plan every 0.05 s, its first command held)."""
    infos = []
    for k in range(round(seconds / 0.05)):
        plan = ctrl.plan(_obs(0.05 * k, x))
        ctrl.observe_compute_time(0.0)
        infos.append(plan.info)
        x = rollout(x, plan.u[:1], 0.0, ctrl.solver.model, 0.05)[-1]
    return x, infos


def test_without_a_policy_plan_b_returns_to_the_line_from_off_line_and_slow():
    ctrl = PlanBController(_straight(), _limit, race_car_params(), _broken_policy, compensation="none")
    x, infos = _drive(ctrl, _start(2.5, 3.0), 10.0)
    assert sum(i["fallback"] for i in infos) == 0
    assert all(i["recovery"] for i in infos)
    assert abs(x[I.E1]) < 0.3 and abs(x[I.E2]) < 0.05
    assert x[I.VX] > 15.0                             # not braked to a standstill


def test_without_recovery_the_same_start_brakes_to_a_standstill():
    ctrl = PlanBController(_straight(), _limit, race_car_params(), _broken_policy, compensation="none",
                           config=PlanBConfig(recovery=False))
    x, infos = _drive(ctrl, _start(2.5, 3.0), 3.0)
    assert all(i["fallback"] and i["fallback_kind"] == "brake" for i in infos)
    assert x[I.VX] < 1.0


@pytest.mark.slow
def test_plan_b_with_a_broken_policy_laps_from_off_the_line_and_slow(monkeypatch):
    """``dartmpc run lap --track dart-short --controller plan-b`` started 2 m off the line at
    3 m/s, with a policy that fails on every call: the guard drives the recovery proposal the
    whole lap (measured: clean, 47.7 s, 632 recovery cycles, no fallback)."""
    from dartmpc.control.controllers import plan_b
    from dartmpc.control.learned.policy import load_policy
    from dartmpc.sim.run import run_scenario

    monkeypatch.setattr(plan_b, "load_policy", lambda p=None: load_policy(_broken_policy))
    r = run_scenario("lap", {"track": "dart-short", "controller": "plan-b",
                             "start": {"s": 0.0, "e": 2.0, "v": 3.0}, "t_max": 120},
                     progress=False)
    assert r["completed"] and r["boundary_violations"] == 0
    assert r["fallback_cycles"] == 0 and r["recovery_cycles"] > 0.9 * r["counters"]["cycles"]
