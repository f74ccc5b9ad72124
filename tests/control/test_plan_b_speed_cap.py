"""Plan B: the guard's speed cap (brakes onto the profile, stays feasible when too fast) and
the fallback's expiry (a stale plan is shifted at most N steps, then the car brakes)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from fakes import race_car_params
from hypothesis import given, settings
from hypothesis import strategies as st
from osqp import SolverStatus

from dartmpc.control.base import Observation
from dartmpc.control.compensation import model_params_for
from dartmpc.control.controllers.plan_b import PlanBController
from dartmpc.control.delay_aware import SolveFailure
from dartmpc.control.learned.guard import (
    GuardConfig,
    GuardResult,
    SafetyGuard,
    braking_speeds,
    policy_rollout,
    speed_cap,
)
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.qp.tube_mpc import MPCSolution
from dartmpc.track import Track

I = MODEL.index


@lru_cache(maxsize=1)
def _straight() -> Track:
    s = np.linspace(0.0, 600.0, 301)
    return Track.from_centerline("straight-cap", np.column_stack([s, 0 * s]), 5.0, 5.0,
                                 closed=False)


def _limit(s):
    """25 m/s up to s = 150 m, 15 m/s beyond."""
    return np.where(np.asarray(s) < 150.0, 25.0, 15.0)


@settings(max_examples=60, deadline=None)
@given(v_lim=st.lists(st.floats(0.0, 80.0), min_size=1, max_size=30),
       v0=st.floats(0.0, 90.0), pedal0=st.floats(-1.0, 1.0), fraction=st.floats(0.05, 1.0),
       v_max=st.floats(10.0, 90.0))
def test_speed_cap_is_reachable_and_never_above_limit_and_vmax(v_lim, v0, pedal0, fraction,
                                                               v_max):
    p = race_car_params()
    v_lim = np.array(v_lim)
    v_brake = braking_speeds(v0, pedal0, v_lim.size, 0.05, p.K_p, p.K_f, 5.0)
    assert np.all(np.diff(np.concatenate([[v0], v_brake])) <= 1e-12 + 0.05 * p.K_p)
    cap = speed_cap(v_lim, v_brake, v0, fraction, v_max)
    assert np.all(cap <= v_max)
    # the hardest braking always satisfies the cap (below v_max): the QP stays feasible
    assert np.all(np.minimum(v_brake, v_max) <= cap + 1e-12)
    # where the demanded braking line is below the limit the cap is exactly the limit
    line = np.maximum(v_brake, v0 - fraction * (v0 - v_brake))
    below = line <= v_lim
    np.testing.assert_allclose(cap[below], np.minimum(v_lim, v_max)[below])
    np.testing.assert_allclose(cap[~below], np.minimum(line, v_max)[~below])


def _x0(v, s=100.0):
    x = np.zeros(7)
    x[I.VX], x[I.S] = v, s
    return x


def _const_policy(delta, pedal):
    return lambda xi: np.tile([delta, pedal], (len(xi), 1))


def test_guard_brakes_onto_the_speed_limit_from_above():
    p = race_car_params()
    model = model_params_for("full", p)
    g = SafetyGuard(_straight(), p, model, GuardConfig(), speed_limit=_limit)
    x0 = _x0(35.0, s=120.0)          # 10 m/s above the limit, 30 m before it drops to 15 m/s
    X_hat, U_hat = policy_rollout(_const_policy(0.0, 0.0), x0, g.cfg.N, g.cfg.dt, model,
                                  _straight(), _limit)
    res = g.solve(X_hat, U_hat, U_hat[0])
    assert res.ok and res.solution.soft_active == 0
    cap = res.data.box_ub[:, 1]
    assert np.all(res.x[1:, I.VX] <= cap + 1e-2)     # OSQP tolerance
    assert X_hat[-1, I.VX] > cap[-1] + 1.5           # the coasting policy alone is too fast
    assert res.u[:, 1].min() < -0.3                  # the guard brakes
    # without a limit the same QP keeps the policy's (coasting) pedal
    free = SafetyGuard(_straight(), p, model, GuardConfig()).solve(X_hat, U_hat, U_hat[0])
    assert free.ok and np.abs(free.u[:, 1]).max() < 0.05


def test_speed_cap_zero_disables_the_cap():
    p = race_car_params()
    model = model_params_for("full", p)
    g = SafetyGuard(_straight(), p, model, GuardConfig(speed_cap=0.0), speed_limit=_limit)
    X_hat, U_hat = policy_rollout(_const_policy(0.0, 0.0), _x0(35.0), g.cfg.N, g.cfg.dt, model,
                                  _straight(), _limit)
    assert np.all(g.qp_data(X_hat, U_hat, U_hat[0]).box_ub[:, 1] == g.cfg.v_max)


def _obs(t):
    state = np.array([100.0 + 20.0 * t, 0.0, 0.0, 20.0, 0.0, 0.0, 0.0])
    return Observation(t=t, state=state, s=100.0 + 20.0 * t, e1=0.0, e2=0.0)


def test_failed_solves_shift_the_last_solved_plan_then_brake():
    ctrl = PlanBController(_straight(), _limit, race_car_params(), _const_policy(0.0, 0.1),
                           compensation="none")
    first = ctrl.plan(_obs(0.0))
    assert not first.info["fallback"]

    def failing(X_hat, U_hat, u_start, opponents=(), t_offset=0.0, **_):
        return GuardResult(False, None, None,
                           MPCSolution(False, SolverStatus.OSQP_MAX_ITER_REACHED, None, None, 0, 0.0),
                           None)

    ctrl.solver.guard.solve = failing
    horizon = ctrl.solver.N * ctrl.solver.dt
    kinds = []
    for k in range(1, 30):
        t = 0.05 * k
        plan = ctrl.plan(_obs(t))
        assert plan.info["fallback"]
        kinds.append((t, plan.info["fallback_kind"]))
        if plan.info["fallback_kind"] == "shifted":
            m = round(t / ctrl.solver.dt)
            np.testing.assert_allclose(plan.u[0], first.u[m])   # shifted from the solved plan
    assert all(kind == "shifted" for t, kind in kinds if t < horizon - 1e-9)
    assert all(kind == "brake" for t, kind in kinds if t >= horizon - 1e-9)
    assert np.all(plan.u[:, 1] == -1.0)


def test_above_the_brake_stable_speed_the_guard_brakes_at_most_the_calibrated_pedal():
    """From 35 m/s over a 25/15 m/s limit with brake_stable (28 m/s, 0.2): the steps the
    rollout spends above 28 m/s may brake at most at −0.2 (the QP stays feasible, the speed
    cap's braking line follows the same floor); below it full braking is allowed again."""
    p = race_car_params()
    model = model_params_for("full", p)
    g = SafetyGuard(_straight(), p, model, GuardConfig(), speed_limit=_limit,
                    brake_stable=(28.0, 0.2))
    x0 = _x0(35.0, s=120.0)
    X_hat, U_hat = policy_rollout(_const_policy(0.0, -1.0), x0, g.cfg.N, g.cfg.dt, model,
                                  _straight(), _limit)
    res = g.solve(X_hat, U_hat, np.array([0.0, -1.0]))
    assert res.ok and res.solution.soft_active == 0
    above = X_hat[:-1, I.VX] > 28.0
    assert above[0] and not above.all()
    assert np.all(res.data.u_lb[above, 1] == -0.2) and np.all(res.data.u_lb[~above, 1] == -1.0)
    assert res.u[above, 1].min() >= -0.2 - 1e-3
    np.testing.assert_array_equal(g.pedal_floor(np.array([27.0, 29.0])), [-1.0, -0.2])
    # without a calibrated brake-stable speed the same policy brakes fully from the start
    free = SafetyGuard(_straight(), p, model, GuardConfig(), speed_limit=_limit)
    assert free.solve(X_hat, U_hat, np.array([0.0, -1.0])).u[0, 1] < -0.9


def test_fallback_brake_above_the_brake_stable_speed_uses_the_pedal_floor():
    ctrl = PlanBController(_straight(), _limit, race_car_params(), _const_policy(0.0, 0.1),
                           compensation="none", brake_stable=(15.0, 0.2))
    x = _x0(20.0)
    fail = SolveFailure("test", "qp_failed")
    plan = ctrl.fallback(0.0, x, fail, 0.0)
    assert plan.info["fallback_kind"] == "brake" and np.all(plan.u[:, 1] == -0.2)
    x[I.VX] = 10.0
    assert np.all(ctrl.fallback(0.0, x, fail, 0.0).u[:, 1] == -1.0)
    assert np.all(ctrl.fallback(0.0, None, SolveFailure("test", "error"), 0.0).u[:, 1] == -1.0)


def test_policy_profile_is_capped_at_the_calibrated_brake_stable_speed():
    from dartmpc.control.controllers.plan_b import brake_stability, brake_stable_profile
    from dartmpc.planning.velocity import InterpProfile

    prof = InterpProfile([0.0, 100.0, 200.0], [50.0, 20.0, 45.0], 200.0, closed=True)
    capped = brake_stable_profile(prof, (40.0, 0.2))
    np.testing.assert_allclose(capped(np.array([0.0, 100.0, 150.0, 200.0])),
                               [40.0, 20.0, 30.0, 40.0])
    assert isinstance(capped, InterpProfile)          # knots kept for the compiled rollout
    assert brake_stable_profile(prof, (60.0, 0.2)) is prof and brake_stable_profile(prof, None) is prof
    assert brake_stability({"brake_stable_speed": 40.0, "brake_stable_pedal": 0.2}) == (40.0, 0.2)
    assert brake_stability({"K_delta": 20.0}) is None   # a calibration from a log has none
