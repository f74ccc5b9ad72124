"""Bounded cycles: an iteration cap or a wall-clock budget that a cycle hits takes the fallback
ladder (previous plan shifted, else braking) and is counted (``capped_cycles``)."""

from __future__ import annotations

import numpy as np
from fakes import StraightReference

from dartmpc.control.base import MEASURED_CYCLE_BUDGET, Observation, default_cycle_budget
from dartmpc.control.controllers.plan_a import PlanAConfig, PlanAController
from dartmpc.control.controllers.plan_b import PlanBConfig, PlanBController
from dartmpc.control.model.dynamics import ControllerParams
from dartmpc.control.qp.tube_mpc import MPCConfig

P = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=176e3, Cr=196e3, K_delta=11.0,
                     K_p=7.5, K_f=0.05, delta_max=0.4, delta_rate_max=1.2, width=2.0,
                     length=4.6)


def _obs(t, v=20.0):
    x = v * t
    return Observation(t=t, state=np.array([x, 0.0, 0.0, v, 0.0, 0.0, 0.0]), s=x, e1=0.0, e2=0.0)


def _plan_a(**cfg):
    return PlanAController(StraightReference(), lambda s: np.full(np.shape(s), 20.0), P,
                           compensation="full", t_a=0.03, config=PlanAConfig(**cfg))


def test_plan_a_iteration_cap_takes_the_fallback_ladder_and_is_counted():
    free = _plan_a().plan(_obs(0.0))
    assert not free.info["fallback"] and free.info["capped_cycles"] == 0
    c = _plan_a(mpc=MPCConfig(max_iter=1))
    plans = [c.plan(_obs(0.05 * k)) for k in range(4)]
    assert [p.info["capped"] for p in plans] == [True] * 4
    assert plans[-1].info["capped_cycles"] == 4 and plans[-1].info["fallback_cycles"] == 4
    assert plans[0].info["fallback_kind"] == "brake"          # no trusted plan: brake
    assert np.all(plans[0].u[:, 1] <= -0.5)  # the friction-circle braking plan
    assert all(p.info["fallback_kind"] in ("shifted", "brake") for p in plans[1:])
    assert all(np.all(p.u[:, 1] <= -0.5) for p in plans)   # only braking plans exist


def test_plan_a_cycle_budget_caps_before_the_qp_and_after_a_good_plan_shifts_it():
    c = _plan_a()
    good = c.plan(_obs(0.0))
    assert not good.info["fallback"]
    c.solver.cfg = PlanAConfig(cycle_budget=1e-9)                     # a budget no cycle can meet
    capped = c.plan(_obs(0.1))
    assert capped.info["capped"] and capped.info["status"] == "cycle budget spent"
    assert capped.info["fallback_kind"] == "shifted"           # the trusted plan, shifted
    np.testing.assert_allclose(capped.u[0], good.u[2])
    assert capped.info["capped_cycles"] == 1 and capped.info["qp_ms"] is None  # no QP solved


def test_stage_times_cover_the_cycle():
    plan = _plan_a().plan(_obs(0.0))
    st = plan.info["stages_ms"]
    assert list(st)[:2] == ["measure", "shift"] and {"linearise", "qp", "finish"} <= set(st)
    assert all(v >= 0.0 for v in st.values())
    assert sum(st.values()) <= plan.info["plan_ms"] + 1e-6


def test_plan_b_budget_caps_the_guard_qp_and_brakes_without_a_trusted_plan():
    from dartmpc.track import Track

    s = np.linspace(0.0, 600.0, 301)
    ref = Track.from_centerline("straight-b", np.column_stack([s, 0 * s]), 5.0, 5.0,
                                closed=False)
    policy = lambda xi: np.tile([0.0, 0.1], (len(xi), 1))
    c = PlanBController(ref, lambda s: np.full(np.shape(s), 25.0), P, policy,
                        compensation="full", t_a=0.03, config=PlanBConfig(cycle_budget=1e-9))
    plan = c.plan(_obs(0.0))
    assert plan.info["capped"] and plan.info["fallback_kind"] == "brake"
    assert np.all(plan.u[:, 1] <= -0.5) and plan.info["capped_cycles"] == 1


def test_measured_mode_gets_the_default_budget_other_sources_none():
    assert default_cycle_budget("measured") == MEASURED_CYCLE_BUDGET
    assert default_cycle_budget("measured*2") == MEASURED_CYCLE_BUDGET
    assert default_cycle_budget("paper") is None and default_cycle_budget(None) is None
