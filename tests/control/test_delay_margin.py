"""The tube gain behind a known actuation delay (dartmpc.control.tube.delay_margin)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import ControllerParams, discretize
from dartmpc.control.tube.delay_margin import (
    GAIN_GRID,
    delayed_gain_share,
    delayed_radius,
    reaction_speed_scale,
    reaction_time,
)
from dartmpc.control.tube.robust import TubeSchedule, operating_point
from dartmpc.errors import ConfigError

P = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=175600.0, Cr=195600.0,
                     K_delta=11.0, K_p=7.56, K_f=0.0566, delta_max=0.4, delta_rate_max=1.2,
                     width=2.0, length=4.6)
W = np.array([9.5e-4, 3.5e-2, 9.3e-4, 2.0e-2, 0.10, 2.5e-3, 1e-4])
STEP = 0.01   # the low-level period


def _loop(v: float):
    tube = TubeSchedule.build(P, 0.05, W).at(v)
    x, u = operating_point(v, P)
    A, B, _ = discretize(x, u, 0.0, P, STEP)
    return A, B, tube.K


def test_no_delay_and_the_papers_delay_keep_the_whole_gain():
    A, B, K = _loop(30.0)
    assert delayed_gain_share(A, B, K, 0) == 1.0
    assert delayed_gain_share(A, B, K, 3) == 1.0          # t_a = 0.03 s
    # the augmented matrix with m = 0 is the plain closed loop
    assert delayed_radius(A, B, K, 0, 1.0) < 1.0


@pytest.mark.parametrize("v", [15.0, 30.0])
def test_a_large_delay_lowers_the_gain_to_a_damped_loop(v):
    A, B, K = _loop(v)
    m = 15                                                # t_a = 0.15 s
    share = delayed_gain_share(A, B, K, m)
    assert 0.0 <= share < 1.0
    rho = np.array([delayed_radius(A, B, K, m, a) for a in GAIN_GRID])
    # the full gain is (nearly) undamped or unstable behind the delay; the share keeps at
    # least half of the best decay the gain family reaches
    assert delayed_radius(A, B, K, m, 1.0) > delayed_radius(A, B, K, m, share)
    assert 1.0 - delayed_radius(A, B, K, m, share) >= 0.5 * (1.0 - rho.min()) - 1e-12


def test_the_share_shrinks_as_the_delay_grows():
    A, B, K = _loop(30.0)
    shares = [delayed_gain_share(A, B, K, m) for m in (3, 6, 10, 15, 20)]
    assert all(a >= b for a, b in itertools.pairwise(shares))
    assert shares[0] > shares[-1]


def test_reaction_speed_scale_is_one_up_to_the_validated_reaction_time():
    lag = 1.0 / 11.0
    assert reaction_speed_scale(0.03 + 0.165, 11.0, 0.355) == 1.0   # paper's delays, worst bound
    assert reaction_speed_scale(10.0, 11.0, None) == 1.0
    assert reaction_time(0.2, 11.0) == pytest.approx(0.2 + lag)
    k = reaction_speed_scale(0.3 + 0.115, 11.0, 0.355)
    assert k == pytest.approx(np.sqrt(0.355 / (0.415 + lag)))
    scales = [reaction_speed_scale(d, 11.0, 0.355) for d in (0.3, 0.4, 0.6, 1.0)]
    assert all(a > b for a, b in itertools.pairwise(scales)) and 0.0 < scales[-1] < 1.0
    assert reaction_speed_scale(float("nan"), 11.0, 0.355) == 1.0


def test_plan_a_slows_its_reference_for_a_delay_it_knows():
    from fakes import StraightReference

    from dartmpc.control.base import Observation
    from dartmpc.control.controllers.plan_a import PlanAController

    I = MODEL.index

    def cycle(t_a):
        c = PlanAController(StraightReference(), lambda s: np.full(np.shape(s), 30.0), P,
                            compensation="full", t_a=t_a)
        plan = c.plan(Observation(t=0.0, state=np.array([0.0, 0, 0, 30.0, 0, 0, 0]),
                                  s=0.0, e1=0.0, e2=0.0))
        return c, plan

    c, fast = cycle(0.03)
    assert fast.info["reaction_scale"] == 1.0
    c, slow = cycle(0.5)
    k = slow.info["reaction_scale"]
    assert k == pytest.approx(reaction_speed_scale(0.5 + c.compute_bound(), P.K_delta, 0.355))
    assert k < 0.9
    # the plan slows towards the scaled reference instead of holding 30 m/s
    assert slow.x[-1, I.VX] < fast.x[-1, I.VX] - 1.0


def test_plan_a_uses_the_gain_of_the_schedule_it_holds_after_a_new_steering_lag():
    """A K_delta outside the tube band rebuilds the schedule: every cycle after it uses the
    new schedule's gains (and their own delayed shares), never an entry of the old one."""
    from fakes import StraightReference

    from dartmpc.control.controllers.plan_a import PlanAController

    I = MODEL.index

    first = TubeSchedule.build(P, 0.05, W)
    c = PlanAController(StraightReference(), lambda s: np.full(np.shape(s), 30.0), P,
                        compensation="full", t_a=0.1, tube=first)
    c.solver.tube_for = lambda m: TubeSchedule.build(m, 0.05, W)
    K_old, _ = c.solver._tube_at(30.0, 0.0)
    c.set_steering_lag(P.K_delta * 2.0)
    assert c.solver.tube is not first
    K_new, _ = c.solver._tube_at(30.0, 0.0)
    tube = c.solver.tube.at(30.0, 0.0)
    expected = np.array(tube.K, dtype=float)
    expected[:, I.S] = 0.0
    x, u = operating_point(tube.vx, c.solver.model)
    A, B, _ = discretize(x, u, tube.kappa, c.solver.model, c.compensation.step)
    share = delayed_gain_share(A, B, expected, round(0.1 / c.compensation.step))
    np.testing.assert_allclose(K_new, expected * share)
    assert not np.allclose(K_new, K_old)
    assert len(c.solver._tube_cache) == sum(len(row) for row in c.solver.tube.tubes)


def test_the_reaction_scale_holds_the_largest_delay_of_the_last_seconds():
    """A computation-time bound that jitters from cycle to cycle must not move the speed
    reference with it: a late cycle slows the reference at once and for reaction_hold s."""
    from fakes import StraightReference

    from dartmpc.control.controllers.plan_a import PlanAConfig, PlanAController

    c = PlanAController(StraightReference(), lambda s: np.full(np.shape(s), 30.0), P,
                        compensation="full", t_a=0.15)
    st = c.solver
    assert st.cfg.reaction_hold == 2.0
    late, early = 0.15 + 0.165, 0.15 + 0.065           # the paper's bound, high and low
    k_late, k_early = st.reaction_scale(late), st.reaction_scale(early)
    assert k_late < k_early <= 1.0
    assert st.held_reaction_scale(0.0, early) == k_early
    assert st.held_reaction_scale(0.1, late) == k_late          # slows at once
    assert st.held_reaction_scale(0.2, early) == k_late         # and holds
    assert st.held_reaction_scale(2.05, early) == k_late        # still within 2 s of it
    assert st.held_reaction_scale(2.15, early) == k_early       # the late cycle has left
    assert st.held_reaction_scale(1.0, early) == k_early        # time went back: a new run
    assert st.held_reaction_scale(float("nan"), late) == k_late
    st.reset()
    assert st.held_reaction_scale(5.0, early) == k_early
    own = PlanAController(StraightReference(), lambda s: np.full(np.shape(s), 30.0), P,
                          compensation="full", t_a=0.15,
                          config=PlanAConfig(reaction_hold=0.0)).solver
    own.held_reaction_scale(0.0, late)
    assert own.held_reaction_scale(0.1, early) == k_early
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError):
            PlanAConfig(reaction_hold=bad)


@pytest.mark.slow
def test_dart_gp_laps_clean_told_an_actuation_delay_of_0_15_s():
    """The large-delay sweep's dart-gp cell at t_a 0.15 s (Plan A, full, the paper's
    computation delays, seed 0). With the reaction-time scale following the jittering bound
    cycle by cycle (T ≈ 0.30-0.40 s around the validated 0.355 s: the reference moved by up
    to 6 % per cycle) the car chattered between drive and brake in the chicane at s ≈ 1300 m
    and spun (1 violation, 0.36 m, then 2071 fallback cycles); held over 2 s it laps clean
    (measured 79.97 s)."""
    from dartmpc.sim.run import run_scenario

    res = run_scenario("lap", {"track": "dart-gp", "controller": "plan-a",
                               "compensation": "full", "compute_delay": "paper",
                               "actuation_delay": 0.15, "seed": 0},
                       out_dir=None, progress=False)
    assert res["completed"] and res["clean"]
    assert res["boundary_violations"] == 0 and res["fallback_cycles"] == 0
    assert res["max_abs_e1_m"] < 1.0


def test_plan_a_computes_its_schedules_gain_shares_when_built(monkeypatch):
    """No cycle computes a delayed gain share at one of the schedule's operating points (a
    few ms each, which made the tail of a run with opponents): the controller has them all
    once it is built, the same shares a cycle would compute."""
    from fakes import StraightReference

    import dartmpc.control.controllers.plan_a as plan_a

    sched = TubeSchedule.build(P, 0.05, W)
    c = plan_a.PlanAController(StraightReference(), lambda s: np.full(np.shape(s), 30.0), P,
                               compensation="full", t_a=0.1, tube=sched)
    m = round(0.1 / c.compensation.step)
    tubes = [t for row in sched.tubes for t in row]
    want = {}
    for t in tubes:
        K = np.array(t.K, dtype=float)
        K[:, MODEL.index.S] = 0.0
        x, u = operating_point(t.vx, c.solver.model)
        A, B, _ = discretize(x, u, t.kappa, c.solver.model, c.compensation.step)
        want[id(t)] = K * delayed_gain_share(A, B, K, m)

    def computed_in_a_cycle(*a, **k):
        raise AssertionError("a gain share computed after construction")

    monkeypatch.setattr(plan_a, "delayed_gain_share", computed_in_a_cycle)
    for t in tubes:
        K, _ = c.solver._tube_at(t.vx, t.kappa)
        np.testing.assert_array_equal(K, want[id(sched.at(t.vx, t.kappa))])
