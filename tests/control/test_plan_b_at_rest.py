"""Plan B braked to rest drives off again (issue 19 item 3: in measured mode Plan B stopped
for good on IMS, Montreal, Monza, Sakhir and Shanghai). At rest the guard's discretisation
(3 squarings of 0.05 s) exploded (spectral radius ~46 per step), every guard QP ran to its
10 000-iteration cap, under the measured mode's cycle budget every cycle was capped and the
fallback braked the car where it stood (docs/tuning.md, "Plan B at rest")."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from fakes import race_car_params

from dartmpc.control.base import Observation
from dartmpc.control.compensation import model_params_for
from dartmpc.control.controllers.plan_b import PlanBConfig, PlanBController
from dartmpc.control.learned.guard import GuardConfig, SafetyGuard, policy_rollout
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import rollout
from dartmpc.track import Track

I = MODEL.index


@lru_cache(maxsize=1)
def _straight() -> Track:
    s = np.linspace(0.0, 800.0, 401)
    return Track.from_centerline("straight-rest", np.column_stack([s, 0 * s]), 5.0, 5.0,
                                 closed=False)


def _limit(s):
    return np.full(np.shape(s), 20.0)


def _at_rest(e1: float = 0.39, e2: float = 0.045, delta: float = -0.17) -> np.ndarray:
    """Montreal's stop (trace replay, t = 90.6 s): at rest 0.39 m off the line, steering
    held at -0.17 rad."""
    x = np.zeros(7)
    x[[I.E1, I.E2, I.S, I.DELTA]] = e1, e2, 100.0, delta
    return x


@pytest.mark.parametrize("v0", [0.0, 0.4, -0.3])
@pytest.mark.parametrize("policy", [(0.0, 0.5), (0.17, 1.0), (-0.2, 0.3)])
def test_guard_qp_at_rest_solves_in_bounded_iterations(v0, policy):
    """The guard QP of a car at (or predicted just below / above) rest, the brake in force,
    a policy asking to drive off: solved, clean, far below the cap, and it drives off."""
    p = race_car_params()
    g = SafetyGuard(_straight(), p, model_params_for("full", p), GuardConfig(),
                    speed_limit=_limit)
    x0 = _at_rest()
    x0[I.VX] = v0
    def const(xi):
        return np.tile(policy, (len(xi), 1))

    X_hat, U_hat = policy_rollout(const, x0, g.cfg.N, g.cfg.dt, g.model, _straight(), _limit)
    res = g.solve(X_hat, U_hat, np.array([-0.17, -1.0]))
    assert res.ok and res.solution.message == "solved", res.solution.message
    assert res.solution.iterations <= 1000
    assert res.solution.soft_active == 0
    assert res.x[-1, I.VX] > 0.5 and res.x[-1, I.S] > 100.1
    assert np.all(np.abs(res.x[:, I.E1]) < 5.0)


def _obs(t: float, x: np.ndarray) -> Observation:
    e2, v = float(x[I.E2]), float(x[I.VX])
    vy = (float(x[I.DE1]) - v * np.sin(e2)) / np.cos(e2)
    state = np.array([x[I.S], x[I.E1], e2, v, vy, x[I.DE2], x[I.DELTA]])
    return Observation(t=t, state=state, s=float(x[I.S]), e1=float(x[I.E1]), e2=e2)


def test_plan_b_braked_to_rest_drives_off_with_no_fallback():
    """The shipped policy and guard, closed loop on the controller model (a plan every
    0.05 s, its first command held), from rest with the brake and steering of Montreal's
    stop in force: no capped or fallback cycle, every guard QP well below the cap, and the
    car is moving at > 5 m/s after 3 s."""
    ctrl = PlanBController(_straight(), _limit, race_car_params(), compensation="none")
    x = _at_rest()
    model = ctrl.solver.model
    infos = []
    for k in range(60):
        plan = ctrl.plan(_obs(0.05 * k, x))
        ctrl.observe_compute_time(0.0)
        infos.append(plan.info)
        x = rollout(x, plan.u[:1], 0.0, model, 0.05)[-1]
        x[I.VX] = max(x[I.VX], 0.0)   # the car's brakes hold it at rest
    assert not any(i["fallback"] for i in infos)
    assert max(i["iterations"] for i in infos) <= 1000
    assert x[I.VX] > 5.0 and abs(x[I.E1]) < 1.0


def _braking_at_rest(xi):
    """Montreal's stop: the shipped policy at rest asks for the brake (-0.11) and -0.17 rad."""
    return np.tile([-0.17, -0.11], (len(xi), 1))


def _closed_loop(ctrl: PlanBController, seconds: float):
    x, infos = _at_rest(), []
    for k in range(round(seconds / 0.05)):
        plan = ctrl.plan(_obs(0.05 * k, x))
        ctrl.observe_compute_time(0.0)
        infos.append(plan.info)
        x = rollout(x, plan.u[:1], 0.0, ctrl.solver.model, 0.05)[-1]
        x[I.VX] = max(x[I.VX], 0.0)
    return x, infos


def test_a_policy_that_brakes_at_rest_is_a_stall_and_the_recovery_drives_off():
    """A proposal that keeps the car at rest on a clear road is a stall: the guard refines
    the recovery proposal until drive_off_speed, the car moves on (stall_speed 0: it stays
    where it stands, as on main)."""
    ctrl = PlanBController(_straight(), _limit, race_car_params(), _braking_at_rest,
                           compensation="none")
    x, infos = _closed_loop(ctrl, 4.0)
    assert not any(i["fallback"] for i in infos)
    assert infos[0]["recovery"] and x[I.S] > 100.0 + 5.0
    assert ctrl.solver.counters()["recovery_cycles"] >= 10
    held = PlanBController(_straight(), _limit, race_car_params(), _braking_at_rest,
                           compensation="none", config=PlanBConfig(stall_speed=0.0))
    x, infos = _closed_loop(held, 2.0)
    assert not any(i["recovery"] for i in infos) and x[I.S] < 100.0 + 0.05


@pytest.mark.parametrize("bad", [(-1.0, 5.0), (6.0, 5.0), (1.0, float("inf"))])
def test_stall_speeds_are_checked(bad):
    from dartmpc.errors import ConfigError

    with pytest.raises(ConfigError, match="stall_speed"):
        PlanBConfig(stall_speed=bad[0], drive_off_speed=bad[1])
