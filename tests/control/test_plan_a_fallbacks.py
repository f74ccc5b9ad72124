"""Plan A's fallback ladder: bounded replay, braking, never a plan on non-finite data."""

from __future__ import annotations

import math

import numpy as np
from fakes import StraightReference
from osqp import SolverStatus

from dartmpc.control.base import Observation
from dartmpc.control.controllers.plan_a import PlanAConfig, PlanAController
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import ControllerParams
from dartmpc.control.qp.tube_mpc import MPCSolution

I = MODEL.index

P = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=176e3, Cr=196e3, K_delta=11.0,
                     K_p=7.5, K_f=0.05, delta_max=0.4, delta_rate_max=1.2, width=2.0,
                     length=4.6)


def ctrl(**kw):
    return PlanAController(StraightReference(), lambda s: np.full(np.shape(s), 20.0), P,
                           compensation="full", t_a=0.03, **kw)


def obs(t, y=0.0, v=20.0, x=None):
    x = 20.0 * t if x is None else x
    return Observation(t=t, state=np.array([x, y, 0.0, v, 0.0, 0.0, 0.0]), s=x, e1=y, e2=0.0)


def _fail(*_a, **_k):
    return MPCSolution(ok=False, status=SolverStatus.OSQP_MAX_ITER_REACHED, x=None, u=None, iterations=4000,
                       solve_ms=1.0)


def _finite(plan) -> bool:
    return bool(np.all(np.isfinite(plan.u)) and (plan.x is None or np.all(np.isfinite(plan.x))))


def test_failed_qps_replay_at_most_n_cycles_then_brake(monkeypatch):
    c = ctrl(config=PlanAConfig(fallback_shift_cycles=2))
    assert not c.plan(obs(0.0)).info["fallback"]
    c.observe_compute_time(0.05)
    monkeypatch.setattr(c.solver.mpc, "solve", _fail)
    kinds = []
    for k in range(1, 6):
        plan = c.plan(obs(0.05 * k))
        c.observe_compute_time(0.05)
        kinds.append(plan.info["fallback_kind"])
        assert plan.info["fallback_reason"] == "qp_failed"
    assert kinds == ["shifted", "shifted", "brake", "brake", "brake"]
    assert np.all(plan.u[:, 1] <= -0.5)  # braking as hard as the friction circle allows


def test_a_state_outside_the_tube_brakes_at_once(monkeypatch):
    c = ctrl()
    c.position_gate = None   # a 3 m step in 0.05 s is an outlier to the gate: no gate here
    c.plan(obs(0.0))
    c.observe_compute_time(0.05)
    monkeypatch.setattr(c.solver.mpc, "solve", _fail)
    plan = c.plan(obs(0.05, y=3.0))          # 3 m off the plan it would replay
    assert plan.info["fallback_kind"] == "brake"


def test_one_nan_measurement_does_not_poison_the_history():
    c = ctrl()
    for k in range(4):
        c.plan(obs(0.05 * k))
        c.observe_compute_time(0.05)
    bad = Observation(t=0.2, state=np.full(7, np.nan), s=math.nan, e1=math.nan, e2=math.nan)
    plan = c.plan(bad)
    c.observe_compute_time(0.05)
    assert plan.info["fallback"] and plan.info["fallback_reason"] == "non_finite_state"
    assert plan.info["fallback_kind"] == "brake" and _finite(plan)
    assert all(_finite(p) for p in c.compensation.history.buffered())
    for k in range(5, 10):
        plan = c.plan(obs(0.05 * k))
        c.observe_compute_time(0.05)
        assert not plan.info["fallback"] and _finite(plan)


def test_nan_time_and_nan_compute_time_never_raise():
    c = ctrl()
    c.plan(obs(0.0))
    c.observe_compute_time(math.nan)
    c.observe_compute_time(-1.0)
    assert math.isfinite(c.compute_bound())
    plan = c.plan(Observation(t=math.nan, state=np.array([1.0, 0, 0, 20.0, 0, 0, 0]), s=1.0,
                              e1=0.0, e2=0.0))
    assert plan.info["fallback_reason"] == "non_finite_time" and math.isfinite(plan.t_start)
    assert np.all(plan.u[:, 1] <= -0.5) and _finite(plan)
    c.observe_compute_time(0.05)
    plan = c.plan(obs(0.1))
    assert not plan.info["fallback"] and plan.x[0, I.VX] > 0
    assert c.estimator.counters["rejected_non_finite"] == 1
    assert c.estimator.counters["rejected_negative"] == 1
