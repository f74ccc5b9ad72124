"""The Plan B guard: CBF conditions hold whenever feasible, safe commands pass unchanged."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest
import scipy.sparse as sp
from fakes import race_car_params
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from dartmpc.control.base import Observation, OpponentObs
from dartmpc.control.compensation import model_params_for
from dartmpc.control.controllers.plan_b import PlanBConfig, PlanBController
from dartmpc.control.learned.guard import (
    GuardConfig,
    SafetyGuard,
    _valid,
    lane_cbf_values,
    policy_rollout,
    relax_unreachable_rows,
    step1_row_minima,
)
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.pedal import PedalMap, calibrated_gains
from dartmpc.control.qp.tube_mpc import TubeMPC
from dartmpc.errors import ConfigError
from dartmpc.track import Track

I = MODEL.index
HALF_WIDTH = 5.0


@lru_cache(maxsize=1)
def _straight() -> Track:
    s = np.linspace(0.0, 600.0, 301)
    return Track.from_centerline("straight", np.column_stack([s, 0 * s]), HALF_WIDTH, HALF_WIDTH,
                                 closed=False)


def _speed(s):
    return np.full(np.shape(s), 25.0)


def _fresh(mode: str) -> SafetyGuard:
    """A new guard (no warm start carried over from unrelated problems)."""
    p = race_car_params()
    return SafetyGuard(_straight(), p, model_params_for(mode, p), GuardConfig())


def _x0(e1, de1, e2, v, delta):
    x = np.zeros(7)
    x[[I.E1, I.DE1, I.E2, I.VX, I.S, I.DELTA]] = [e1, de1, e2, v, 100.0, delta]
    return x


def _const_policy(delta, pedal):
    return lambda xi: np.tile([delta, pedal], (len(xi), 1))


def _hard_feasible(guard: SafetyGuard, d, margin: float = 0.05) -> bool:
    """LP feasibility (HiGHS) of the guard QP with every slack forced to zero and the lane
    rows tightened by ``margin`` (m): a safe command sequence exists with some room."""
    d = replace(d, e1_left=d.e1_left - margin, e1_right=d.e1_right - margin,
                cbf_left=d.cbf_left - margin, cbf_right=d.cbf_right - margin)
    Ax, _, lo, hi = guard.mpc.matrices(d)
    m = guard.mpc
    A = sp.csc_matrix((Ax, m._A_indices, m._A_indptr), shape=(m.m, m.n))
    lo, hi = lo.copy(), hi.copy()
    hi[m.r_slack:] = 0.0          # slacks = 0: the soft rows become hard
    eq = lo == hi
    rows_ub = np.where(~eq & np.isfinite(hi))[0]
    rows_lb = np.where(~eq & np.isfinite(lo))[0]
    A_ub = sp.vstack([A[rows_ub], -A[rows_lb]])
    b_ub = np.concatenate([hi[rows_ub], -lo[rows_lb]])
    res = linprog(np.zeros(m.n), A_ub=A_ub, b_ub=b_ub, A_eq=A[np.where(eq)[0]], b_eq=lo[eq],
                  bounds=(None, None), method="highs")
    return res.status == 0


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(e1=st.floats(-3.0, 3.0), de1=st.floats(-1.5, 1.5), e2=st.floats(-0.05, 0.05),
       v=st.floats(10.0, 40.0), delta=st.floats(-0.4, 0.4), pedal=st.floats(-1.0, 1.0),
       mode=st.sampled_from(["full", "none"]))
def test_guard_output_satisfies_lane_cbf_whenever_feasible(e1, de1, e2, v, delta, pedal, mode):
    g = _fresh(mode)
    x0 = _x0(e1, de1, e2, v, delta * 0.5)
    X_hat, U_hat = policy_rollout(_const_policy(delta, pedal), x0, g.cfg.N, g.cfg.dt, g.model,
                                  _straight(), _speed)
    res = g.solve(X_hat, U_hat, U_hat[0])
    d = res.data
    feasible = _hard_feasible(g, d)
    assume(feasible)
    assert res.ok
    h = lane_cbf_values(res.x, g.cfg.dt, g.cfg.cbf_lambda)
    # the lane rows are soft: with 5 cm of hard room the L1 slack is only solver round-off
    # (an inactive softening, under a millimetre), which the rows may use on top of OSQP's
    # stopping rule eps_abs + eps_rel * max|z| (the QP's s runs to ~40 m)
    slack = res.solution.slack_max
    assert slack < 1e-3
    x_qp = res.x - res.x[0, I.S] * np.eye(7)[I.S]        # the QP's progress is relative
    tol = g.cfg.eps + g.cfg.eps_rel * np.abs(x_qp).max() + slack
    assert np.all(h <= d.cbf_left + tol) and np.all(h >= -d.cbf_right - tol)
    assert np.all(res.x[1:, I.E1] <= d.e1_left + tol)
    assert np.all(res.x[1:, I.E1] >= -d.e1_right - tol)
    assert np.all(np.abs(res.u[:, 0]) <= race_car_params().delta_max + 1e-6)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(e1=st.floats(-1.0, 1.0), v=st.floats(15.0, 30.0), delta=st.floats(-0.004, 0.004),
       pedal=st.floats(-0.3, 0.5))
def test_safe_command_passes_unchanged_without_delays(e1, v, delta, pedal):
    g = _fresh("none")
    x0 = _x0(e1, 0.0, 0.0, v, delta)
    X_hat, U_hat = policy_rollout(_const_policy(delta, pedal), x0, g.cfg.N, g.cfg.dt, g.model,
                                  _straight(), _speed)
    d = g.qp_data(X_hat, U_hat, U_hat[0])
    h = lane_cbf_values(X_hat, g.cfg.dt, g.cfg.cbf_lambda)
    assume(np.all(h < d.cbf_left - 0.2) and np.all(h > -d.cbf_right + 0.2))
    assume(np.all(np.abs(X_hat[1:, I.E1]) < d.e1_left - 0.2))
    res = g.solve(X_hat, U_hat, U_hat[0])
    assert res.ok and res.solution.soft_active == 0
    np.testing.assert_allclose(res.u[:, 0], U_hat[:, 0], atol=2e-3)
    np.testing.assert_allclose(res.u[:, 1], U_hat[:, 1], atol=2e-2)


def test_unsafe_policy_is_overridden_near_the_boundary():
    g = _fresh("full")
    x0 = _x0(2.5, 0.5, 0.02, 30.0, 0.0)
    X_hat, U_hat = policy_rollout(_const_policy(0.2, 0.5), x0, g.cfg.N, g.cfg.dt, g.model,
                                  _straight(), _speed)
    assert X_hat[:, I.E1].max() > HALF_WIDTH       # the policy alone leaves the lane
    res = g.solve(X_hat, U_hat, np.array([0.0, 0.0]))
    assert res.ok
    assert res.x[:, I.E1].max() <= res.data.e1_left.max() + 1e-3
    assert res.u[:, 0].min() < 0.0                   # steers back right


def _behind(pedal: float, s_opp: float, v_opp: float):
    """A fresh guard, its solve of a straight-ahead proposal at ``pedal`` from 30 m/s on the
    centre line behind an opponent at ``s_opp`` (m) driving ``v_opp`` (m/s), the start
    state and the proposal's rollout."""
    g = _fresh("full")
    x0 = _x0(0.0, 0.0, 0.0, 30.0, 0.0)
    X_hat, U_hat = policy_rollout(_const_policy(0.0, pedal), x0, g.cfg.N, g.cfg.dt, g.model,
                                  _straight(), _speed)
    opp = OpponentObs(s=s_opp, e=0.0, vs=v_opp, ve=0.0, length=4.6, width=2.0)
    return g, g.solve(X_hat, U_hat, U_hat[0], [opp]), x0, X_hat


def test_collision_rows_keep_the_ellipse_free():
    g, res, _, X_hat = _behind(0.3, 118.0, 18.0)
    assert res.ok
    t = g.cfg.dt * np.arange(g.cfg.N + 1)
    from dartmpc.control.traffic.cbf import safe_distances

    ds, de = safe_distances(4.6, 2.0, 4.6, 2.0, g.cfg.collision_margin)
    h = ((res.x[:, I.S] - (118.0 + 18.0 * t)) / ds) ** 2 + ((res.x[:, I.E1]) / de) ** 2 - 1
    h_policy = ((X_hat[:, I.S] - (118.0 + 18.0 * t)) / ds) ** 2 + (X_hat[:, I.E1] / de) ** 2 - 1
    assert h_policy.min() < 0.0           # the policy alone runs into the opponent
    assert h.min() >= -1e-2               # the guarded plan keeps the ellipse free
    assert not res.collision_brake and res.solution.extra_soft_active == 0


def test_unavoidable_collision_brakes_at_the_hardest_with_consistent_states():
    """A car standing 10 m ahead at 30 m/s: no plan keeps h >= 0, the soft QP's collision
    rows take their slack; the plan then brakes at the pedal floor on every step (whatever
    the proposal's speed asks), keeps the QP's steering, and its states are the model's
    rollout under those commands (the plan a later cycle may replay)."""
    from dartmpc.control.model.dynamics import TrackCurvature, rollout

    g, res, x0, _ = _behind(1.0, 110.0, 0.0)
    assert res.ok and res.solution.extra_soft_active > 0 and res.collision_brake
    np.testing.assert_array_equal(res.u[:, 1], g.pedal_floor(res.x[:-1, I.VX]))
    assert np.all(res.u[:, 1] == -1.0)
    np.testing.assert_allclose(res.u[:, 0], g.pedal.to_car(res.solution.u)[:, 0])
    expected = rollout(x0, g.pedal.to_model(res.u), TrackCurvature(_straight()), g.model,
                       g.cfg.dt)
    np.testing.assert_allclose(res.x, expected)
    assert np.all(np.diff(res.x[:, I.VX]) < 0)      # slower at every step



def _passing_data():
    """The QP data of a car at 30 m/s passing an opponent 8 m ahead at 25 m/s, 2.2 m to its
    left: collision rows on every step, reachable ones."""
    g = _fresh("full")
    x0 = _x0(0.0, 0.0, 0.0, 30.0, 0.02)
    X_hat, U_hat = policy_rollout(_const_policy(0.0, 0.1), x0, g.cfg.N, g.cfg.dt, g.model,
                                  _straight(), _speed)
    opp = OpponentObs(s=108.0, e=2.2, vs=25.0, ve=0.0, length=4.6, width=2.0)
    d = g.qp_data(X_hat, U_hat, U_hat[0], [opp])
    assert np.isfinite(d.extra_b[:, 0]).all()
    return g, d, X_hat, g.pedal.to_model(U_hat)


def _ltv_rows(d, U):
    x = np.empty((len(U) + 1, 7))
    x[0] = d.x_init
    for k, u in enumerate(U):
        x[k + 1] = d.A[k] @ x[k] + d.B[k] @ u + d.c[k]
    return np.einsum("kmi,ki->km", d.extra_A, x[1:]), x


def test_step1_row_minima_bound_every_admissible_command_and_are_attained():
    """The closed-form best of each step-1 collision row over the commands the QP admits
    (input box, rate limit from u_prev, the step-0 steering lag) is below the row's value for
    any admissible u_0 on the LTV model, and one corner of that box attains it."""
    _, d, _, _ = _passing_data()
    best = step1_row_minima(d)
    N = d.A.shape[0]
    lag = d.steer_lag_max[0]
    lo = np.maximum(d.u_lb[0], d.u_prev - d.du_max)
    hi = np.minimum(d.u_ub[0], d.u_prev + d.du_max)
    lo[0], hi[0] = max(lo[0], d.x_init[I.DELTA] - lag), min(hi[0], d.x_init[I.DELTA] + lag)
    rng = np.random.default_rng(0)
    U = np.zeros((N, 2))
    for _ in range(300):
        U[0] = rng.uniform(lo, hi)
        assert _ltv_rows(d, U)[0][0, 0] >= best[0] - 1e-12
    corners = [_ltv_rows(d, np.vstack([[a, b], np.zeros((N - 1, 2))]))[0][0, 0]
               for a in (lo[0], hi[0]) for b in (lo[1], hi[1])]
    assert min(corners) == pytest.approx(best[0], abs=1e-12)


def test_an_unreachable_row_is_relaxed_to_its_best_and_solved_without_its_slack():
    """A step-1 collision row 3e-3 beyond what any command reaches (overtake-turn's slow QP:
    its multiplier at the penalty): relaxed to its best + reach_margin, only it; the solve
    holds it there without slack, as the soft QP does with it (both at the reachable best),
    and keeps the other rows."""
    g, d, X_hat, U_hat = _passing_data()
    best = step1_row_minima(d)[0]
    assert best <= d.extra_b[0, 0]
    d_bad = replace(d, extra_b=d.extra_b.copy())
    d_bad.extra_b[0, 0] = best - 3e-3
    d_bad.extra_b[1, 0] -= 1e3           # a later step: left to the soft rows, not relaxed
    margin = g.cfg.reach_margin
    relaxed, n = relax_unreachable_rows(d_bad, margin)
    assert n == 1 and relaxed.extra_b[0, 0] == pytest.approx(best + margin)
    np.testing.assert_array_equal(relaxed.extra_b.ravel()[1:], d_bad.extra_b.ravel()[1:])
    same, none = relax_unreachable_rows(d, margin)
    assert none == 0 and same is d                           # reachable rows: untouched
    d_bad.extra_b[1, 0] += 1e3
    relaxed.extra_b[1, 0] += 1e3
    cfg = g.cfg.mpc_config()
    tol = 1e-3   # the QP's stopping tolerance, in the rows' units (eps_rel · |z|)
    soft = TubeMPC(replace(cfg, eps_abs=1e-9, eps_rel=1e-9, max_iter=200000)).solve(
        d_bad, X_hat, U_hat)
    sol = TubeMPC(cfg).solve(relaxed, X_hat, U_hat)
    assert soft.ok and sol.ok
    assert soft.slack_max > 2e-3 and sol.slack_max < 1e-4
    for s in (soft, sol):
        rows = np.einsum("kmi,ki->km", d.extra_A, s.x[1:])
        assert rows[0, 0] <= best + margin + tol       # held at the reachable best
        fin = np.isfinite(d.extra_b)
        fin[0, 0] = False
        assert np.all(rows[fin] <= d.extra_b[fin] + tol)   # the other rows hold


def test_guard_solve_counts_relaxed_rows():
    _, res, _, _ = _behind(1.0, 110.0, 0.0)   # standing car 10 m ahead: unreachable rows
    assert res.relaxed_rows > 0 and res.collision_brake
    _, res, _, _ = _behind(0.3, 118.0, 18.0)
    assert res.relaxed_rows == 0

def _obs(t=0.0, e1=0.0, v=25.0):
    state = np.array([100.0, e1, 0.0, v, 0.0, 0.0, 0.0])
    return Observation(t=t, state=state, s=100.0, e1=e1, e2=0.0)


@pytest.mark.parametrize("mode", ["none", "fixed", "computation", "full"])
def test_plan_b_controller_plans_in_every_mode(mode):
    ctrl = PlanBController(_straight(), _speed, race_car_params(), _const_policy(0.0, 0.2),
                           compensation=mode, t_a=0.03, config=PlanBConfig(feedback=True))
    for k in range(3):
        plan = ctrl.plan(_obs(t=0.05 * k))
        ctrl.observe_compute_time(0.02)
        assert not plan.info["fallback"], plan.info
        assert plan.u.shape == (20, 2) and plan.x.shape == (21, 7) and plan.K.shape == (2, 7)
        assert abs(plan.u[0, 1] - 0.2) < 0.05       # the safe policy passes (pedal)
    assert plan.start_on_arrival == (mode == "none")
    if mode != "none":
        assert plan.t_start > 0.1


def test_plan_b_failing_policy_falls_back_and_counts():
    ctrl = PlanBController(_straight(), _speed, race_car_params(), _const_policy(np.nan, 0.0),
                           compensation="full", t_a=0.03, config=PlanBConfig(recovery=False))
    plans = [ctrl.plan(_obs(t=0.05 * k)) for k in range(2)]
    assert all(p.info["fallback"] for p in plans)
    assert plans[-1].info["fallback_cycles"] == 2
    assert np.all(plans[-1].u[:, 1] == -1.0)


def test_plan_b_failing_policy_recovers_and_counts():
    ctrl = PlanBController(_straight(), _speed, race_car_params(), _const_policy(np.nan, 0.0),
                           compensation="full", t_a=0.03)
    plans = [ctrl.plan(_obs(t=0.05 * k)) for k in range(2)]
    assert not any(p.info["fallback"] for p in plans)
    assert plans[-1].info["recovery_cycles"] == 2 and plans[-1].info["fallback_cycles"] == 0
    assert np.all(np.isfinite(plans[-1].u))


def test_decaying_tracking_weights_let_the_guard_start_a_held_correction():
    """The car heads to the right, 2 m right of the line at 33 m/s; the proposal is a left
    correction held over the horizon, which held for 1 s would cross the left boundary. With
    equal tracking weights the QP's compromise barely steers (the shipped policy's seed-1
    departure in the Gymnasium demo); with weights decaying over ``track_time`` it starts
    the correction and stays further from the right boundary, both within the lane."""
    p = race_car_params()
    first, low = {}, {}
    for tt in (0.0, 1.5):
        g = SafetyGuard(_straight(), p, model_params_for("full", p), GuardConfig(track_time=tt))
        x0 = _x0(-2.0, -3.0, -0.05, 33.0, 0.0)
        X_hat, U_hat = policy_rollout(_const_policy(0.15, 0.5), x0, g.cfg.N, g.cfg.dt,
                                      g.model, _straight(), _speed)
        assert X_hat[:, I.E1].max() > HALF_WIDTH        # held, the correction leaves the lane
        res = g.solve(X_hat, U_hat, np.array([0.0, 0.5]))
        assert res.ok and res.solution.soft_active == 0
        assert res.x[1:, I.E1].max() <= res.data.e1_left.max() + 1e-3
        first[tt], low[tt] = float(res.u[0, 0]), float(res.x[:, I.E1].min())
    assert first[0.0] < 0.02 and first[1.5] > 5 * first[0.0], first
    assert low[1.5] > low[0.0] + 0.1, low


def test_track_time_sets_the_stage_weights_and_is_checked():
    cfg = GuardConfig(track_time=1.0)
    w = np.array(cfg.mpc_config().stage_weights)
    np.testing.assert_allclose(w, np.exp(-np.arange(cfg.N + 1) * cfg.dt / 1.0))
    assert GuardConfig().mpc_config().stage_weights is None
    with pytest.raises(ConfigError, match="track_time"):
        GuardConfig(track_time=-1.0)


@pytest.mark.parametrize("e1, de1, v, steer", [(2.5, 0.5, 30.0, 0.2), (3.0, 1.5, 40.0, 0.4)])
def test_lane_penalty_is_exact_against_a_policy_steering_off(e1, de1, v, steer):
    """The lane rows' ℓ1 penalty (GuardConfig.slack_l1) exceeds their multipliers: against a
    policy steering off the road (hard-feasible QP) the default penalty keeps every lane row
    and steers as a 100x larger one solved to 1e-9 does; a penalty below the multipliers
    (1 per m) softens them by metres — what a too small penalty would do to the guard."""
    p = race_car_params()
    x0 = _x0(e1, de1, 0.02, v, 0.0)
    out = {}
    for pen in (1.0, GuardConfig().slack_l1, 100.0 * GuardConfig().slack_l1):
        cfg = GuardConfig(slack_l1=pen, slack_l2=0.1 * pen)
        if pen > GuardConfig().slack_l1:
            cfg = replace(cfg, eps=1e-9, eps_rel=1e-9)
        g = SafetyGuard(_straight(), p, model_params_for("full", p), cfg)
        X_hat, U_hat = policy_rollout(_const_policy(steer, 0.5), x0, g.cfg.N, g.cfg.dt,
                                      g.model, _straight(), _speed)
        res = g.solve(X_hat, U_hat, np.array([0.0, 0.0]))
        assert res.ok and _hard_feasible(g, res.data)
        d = res.data
        h = lane_cbf_values(res.x, g.cfg.dt, g.cfg.cbf_lambda)
        # OSQP's stopping rule on each row: eps_abs + eps_rel * max|z| (progress relative)
        tol = cfg.eps + cfg.eps_rel * np.abs(res.x - res.x[0, I.S] * np.eye(7)[I.S]).max()
        out[pen] = (max(np.max(h - d.cbf_left), np.max(res.x[1:, I.E1] - d.e1_left)) - tol,
                    res.u)
    default, large = out[GuardConfig().slack_l1], out[100.0 * GuardConfig().slack_l1]
    assert default[0] <= 0.0 and large[0] <= 0.0          # OSQP's tolerance, not softening
    # steering within the stopping rule's error (eps_rel 3e-5: up to ~4 mrad against the
    # exact solve, docs/tuning.md "Plan B"); the 1 per m penalty's plan differs by far more
    np.testing.assert_allclose(default[1][:, 0], large[1][:, 0], atol=4e-3)
    assert out[1.0][0] > 1.0


def test_guard_slack_penalties_are_checked():
    free = GuardConfig(collision_slack_l1=5e3).mpc_config(traffic=False)
    assert free.slack_l1 == GuardConfig().slack_l1 and free.max_extra_rows == 0
    mc = GuardConfig(collision_slack_l1=5e3).mpc_config()
    assert mc.slack_l1 == mc.extra_slack_l1 == 5e3 and mc.max_extra_rows == 2
    with pytest.raises(ConfigError, match="slack"):
        GuardConfig(slack_l1=0.0)


def test_guard_tolerances_per_qp_and_checked():
    """The relative tolerance of the QP without collision rows and of the one with them are
    separate settings (docs/tuning.md, "Plan B"); both absolute tolerances are ``eps``."""
    cfg = GuardConfig(eps=2e-5, eps_rel=4e-5, collision_eps_rel=3e-6)
    free, traffic = cfg.mpc_config(traffic=False), cfg.mpc_config()
    assert (free.eps_abs, free.eps_rel) == (2e-5, 4e-5)
    assert (traffic.eps_abs, traffic.eps_rel) == (2e-5, 3e-6)
    for bad in ({"eps": 0.0}, {"eps_rel": -1e-5}, {"collision_eps_rel": 1.0}):
        with pytest.raises(ConfigError, match="eps"):
            GuardConfig(**bad)


def test_guard_collision_qp_solver_settings_reach_osqp():
    """The QP with collision rows equilibrates with 10 Ruiz passes and adapts rho at a factor
    3, the QP without them keeps Plan A's 2 passes and OSQP's factor 5 (docs/tuning.md,
    "Plan B"); the settings reach the solver, and a factor below 1 is refused."""
    cfg = GuardConfig()
    free, traffic = cfg.mpc_config(traffic=False), cfg.mpc_config()
    assert (free.scaling, free.adaptive_rho_tolerance) == (2, 5.0)
    assert (traffic.scaling, traffic.adaptive_rho_tolerance) == (10, 3.0)
    osqp_settings = TubeMPC(traffic)._prob.settings
    assert (osqp_settings.scaling, osqp_settings.adaptive_rho_tolerance) == (10, 3.0)
    for bad in (0.5, math.inf):
        with pytest.raises(ConfigError, match="adaptive_rho_tolerance"):
            replace(traffic, adaptive_rho_tolerance=bad)


@pytest.mark.parametrize("field, index, value", [
    ("A", (3, 1, 2), np.nan), ("c", (0, 4), 1e7), ("e1_left", (5,), np.inf),
    ("x_init", (0,), np.nan), ("extra_A", (2, 0, 0), np.inf), ("extra_b", (1, 0), -np.inf),
    ("extra_b", (1, 0), np.nan)])
def test_guard_refuses_non_finite_or_huge_data(field, index, value):
    """A NaN, an infinite or a huge (> 1e6) model datum, or an extra row's bound at −inf:
    the guard's check refuses it before OSQP (QPRefusal.INVALID_DATA)."""
    g = _fresh("full")
    X_hat, U_hat = policy_rollout(_const_policy(0.0, 0.2), _x0(0.0, 0.0, 0.0, 25.0, 0.0),
                                  g.cfg.N, g.cfg.dt, g.model, _straight(), _speed)
    opp = [OpponentObs(s=130.0, e=0.0, vs=20.0, ve=0.0, length=4.6, width=2.0)]
    good = g.qp_data(X_hat, U_hat, U_hat[0], opp)
    assert good.extra_A is not None and _valid(good)
    arr = getattr(good, field).copy()
    arr[index] = value
    assert not _valid(replace(good, **{field: arr}))


# --- the calibrated two-gain pedal map (the rollout, the QP and the plan agree on the car's
# pedal; the plan carries the car's pedal) ---------------------------------------------------
PM_DRIVE, PM_BRAKE = 0.75, 1.8   # model pedal per car pedal: weak drive, strong brake (STD)


def _map(p) -> PedalMap:
    return PedalMap.from_gains((PM_DRIVE * p.K_p, PM_BRAKE * p.K_p), p.K_p)


def test_map_round_trip_and_calibration_gains():
    m = PedalMap(PM_DRIVE, PM_BRAKE)
    U = np.array([[0.1, 0.8], [-0.2, -0.5], [0.0, 0.0]])
    np.testing.assert_allclose(m.to_model(U), [[0.1, 0.8 * PM_DRIVE], [-0.2, -0.5 * PM_BRAKE],
                                               [0.0, 0.0]])
    np.testing.assert_allclose(m.to_car(m.to_model(U)), U)
    assert m.to_car(np.array([[0.0, -3.0]]))[0, 1] == -1.0      # clipped to the car's range
    assert calibrated_gains({"K_p_drive": 4.6, "K_p_brake": 11.2}) == (4.6, 11.2)
    assert calibrated_gains({"K_p_drive": 4.6}) is None


@pytest.mark.parametrize("pedal", [-0.4, 0.5])
def test_rollout_and_guard_use_the_side_gain_and_return_the_car_pedal(pedal):
    p = race_car_params()
    model = model_params_for("full", p)
    pm = _map(p)
    g = SafetyGuard(_straight(), p, model, GuardConfig(), pedal=pm)
    x0 = _x0(0.0, 0.0, 0.0, 25.0, 0.0)
    X_hat, U_hat = policy_rollout(_const_policy(0.0, pedal), x0, g.cfg.N, g.cfg.dt, model,
                                  _straight(), _speed, pedal=pm)
    side = PM_DRIVE if pedal > 0 else PM_BRAKE
    # the one-gain model driven by the side's acceleration predicts the same speeds
    X_one, _ = policy_rollout(_const_policy(0.0, pedal * side), x0, g.cfg.N, g.cfg.dt, model,
                              _straight(), _speed)
    np.testing.assert_allclose(X_hat[:, I.VX], X_one[:, I.VX], rtol=1e-9)
    assert abs(X_hat[-1, I.VX] - X_one[-1, I.VX]) < 1e-6
    res = g.solve(X_hat, U_hat, U_hat[0])
    assert res.ok and res.solution.soft_active == 0
    np.testing.assert_allclose(res.u[:, 1], pedal, atol=2e-2)     # the car's pedal passes
    np.testing.assert_allclose(res.x[:, I.VX], X_hat[:, I.VX], atol=0.05)
    d = res.data
    np.testing.assert_allclose(d.u_lb[:, 1], -PM_BRAKE)     # the QP's pedal range is
    np.testing.assert_allclose(d.u_ub[:, 1], PM_DRIVE)     # the image of [-1, 1]


def test_plan_b_compensation_predicts_with_the_map():
    p = race_car_params()
    gains = (PM_DRIVE * p.K_p, PM_BRAKE * p.K_p)
    ctrl = PlanBController(_straight(), _speed, p, _const_policy(0.0, -0.3),
                           compensation="full", t_a=0.03, pedal_gains=gains)
    np.testing.assert_allclose(ctrl.compensation.pedal_gains, (PM_DRIVE, PM_BRAKE))
    plan = ctrl.plan(_obs(t=0.0))
    assert not plan.info["fallback"], plan.info
    assert abs(plan.u[-1, 1] + 0.3) < 0.05    # the plan carries the car's pedal (ramped to)


@pytest.mark.parametrize("bad", [-0.1, float("inf"), float("nan")])
def test_collision_brake_hold_is_checked(bad):
    with pytest.raises(ConfigError, match="collision_brake_hold"):
        GuardConfig(collision_brake_hold=bad)


@pytest.mark.parametrize("v0", [0.0, -0.05])
@pytest.mark.parametrize("ahead", [False, True])
def test_guard_at_rest_with_the_brake_in_force_drives_off_again(v0, ahead):
    """Braked to rest (sudden-braking: behind the stopped car), brake pedal in force, the
    delay shift predicting v_x ≤ 0 under the braking plan: a policy that asks to drive off
    (steering left, round a car stopped ahead on the right) is followed, the plan's speeds are
    ≥ 0 and it moves off; the car ahead stays outside its ellipse."""
    g = _fresh("full")
    x0 = _x0(0.0, 0.0, 0.0, v0, 0.0)
    X_hat, U_hat = policy_rollout(_const_policy(0.03, 0.4), x0, g.cfg.N, g.cfg.dt, g.model,
                                  _straight(), _speed)
    opp = [OpponentObs(s=112.0, e=-2.5, vs=0.0, ve=0.0, length=4.6, width=2.0)] if ahead else []
    res = g.solve(X_hat, U_hat, np.array([0.0, -1.0]), opp)
    assert res.ok and res.data.x_init[I.VX] == 0.0
    assert res.x[:, I.VX].min() >= -1e-3 and res.x[-1, I.VX] > 0.5
    assert res.x[-1, I.S] > 100.0 + 0.1
    assert res.u[:, 1].max() > 0.1 and res.solution.soft_active == 0
    if ahead:
        from dartmpc.control.traffic.cbf import safe_distances

        ds, de = safe_distances(4.6, 2.0, 4.6, 2.0, g.cfg.collision_margin)
        h = ((res.x[:, I.S] - 112.0) / ds) ** 2 + ((res.x[:, I.E1] + 2.5) / de) ** 2 - 1
        assert h.min() >= -1e-2


@pytest.mark.parametrize("name", ["dart-gp", "dart-road"])
def test_compiled_qp_data_is_the_numpy_paths_to_the_bit(name):
    """The guard's road lookups and collision rows in compiled loops (extra ``fast``) give
    the numpy path's QP data bit for bit — on a closed circuit across the lap's end and on an
    open road, with opponents ahead, beside, at the ego's centre, out of range and moving
    sideways, one to three of them (three in range: more than the QP's rows, the numpy
    path's selection) — and data the numpy path rejects are still rejected with its error."""
    pytest.importorskip("numba")
    from dartmpc.track import load_track

    tr = load_track(name)
    p = race_car_params()
    g = SafetyGuard(tr, p, model_params_for("full", p), GuardConfig(), speed_limit=_speed)
    assert g._road is not None and g._rows_kernel is not None
    rng = np.random.default_rng(1)
    N = g.cfg.N
    starts = (tr.length - 25.0, 3.0, 700.0) if tr.closed else (5.0, 150.0, tr.length - 30.0)
    checked = 0
    for s0 in starts:
        for trial in range(12):
            x0 = _x0(rng.uniform(-1.5, 1.5), rng.uniform(-1, 1), rng.uniform(-0.1, 0.1),
                     rng.uniform(5.0, 40.0), rng.uniform(-0.1, 0.1))
            x0[I.S] = s0
            X = np.tile(x0, (N + 1, 1))
            X[:, I.S] = s0 + x0[I.VX] * g.cfg.dt * np.arange(N + 1)
            X[:, I.E1] += rng.normal(0.0, 0.3, N + 1)
            U = np.column_stack([rng.uniform(-0.1, 0.1, N), rng.uniform(-1, 1, N)])
            gaps = rng.choice([2.0, 15.0, 40.0, 58.0, 90.0, -10.0], size=1 + trial % 3)
            opps = [OpponentObs(s=float((s0 + gap) % tr.length if tr.closed else s0 + gap),
                                e=float(rng.uniform(-2, 2)), vs=float(rng.uniform(0, 30)),
                                ve=float(rng.uniform(-1, 1)), length=4.5, width=1.9)
                    for gap in gaps]
            if trial == 0:   # an opponent exactly at the ego's centre (the ray's fallback)
                opps[0] = replace(opps[0], s=float(X[0, I.S] % tr.length if tr.closed
                                                   else X[0, I.S]),
                                  e=float(X[0, I.E1]), vs=0.0, ve=0.0)
            t_off = float(rng.uniform(0.0, 0.1))
            got = g.qp_data(X, U, U[0], opps, t_off)
            road, rows = g._road, g._rows_kernel
            g._road = g._rows_kernel = None
            try:
                want = g.qp_data(X, U, U[0], opps, t_off)
            finally:
                g._road, g._rows_kernel = road, rows
            for f in ("A", "B", "c", "e1_left", "e1_right", "cbf_left", "cbf_right",
                      "extra_A", "extra_b", "box_ub", "x_init"):
                a, b = getattr(got, f), getattr(want, f)
                assert a.tobytes() == b.tobytes(), (f, s0, trial)
            checked += 1
    assert checked == 36
    bad = [OpponentObs(s=float("nan"), e=0.0, vs=0.0, ve=0.0, length=4.5, width=1.9)]
    X = np.tile(_x0(0.0, 0.0, 0.0, 20.0, 0.0), (N + 1, 1))
    with pytest.raises(ConfigError, match="non-finite"):
        g.qp_data(X, np.zeros((N, 2)), np.zeros(2), bad, 0.0)
    with pytest.raises(ConfigError, match="time grid"):
        g.qp_data(X, np.zeros((N, 2)), np.zeros(2), bad[:0] + [replace(bad[0], s=10.0)], -0.5)


def test_rate_weight_rises_with_speed_and_is_checked():
    """The steering-rate weight: r_rate_low up to r_rate_speeds[0], r_rate from [1] (the IMS
    weave, 60-75 m/s), linear between; docs/tuning.md, "Plan B at top speed"."""
    cfg = GuardConfig()
    assert cfg.rate_weight(0.0) == cfg.rate_weight(45.0) == cfg.r_rate_low == (10.0, 0.01)
    assert cfg.rate_weight(60.0) == cfg.rate_weight(75.0) == cfg.r_rate == (100.0, 0.01)
    assert cfg.rate_weight(55.0) == pytest.approx((55.0, 0.01))
    assert cfg.rate_weight(float("nan")) == cfg.r_rate   # unknown speed: the damped weight
    held = GuardConfig(r_rate=(10.0, 0.01))          # dartmpc.gym's HELD_R_RATE: constant
    assert held.rate_weight(30.0) == held.rate_weight(80.0) == (10.0, 0.01)
    for bad in ({"r_rate_speeds": (60.0, 50.0)}, {"r_rate_speeds": (-1.0, 5.0)},
                {"r_rate_low": (-1.0, 0.01)}, {"r_rate_low": (10.0,)},
                {"r_rate": (100.0, 0.0), "r_rate_low": (10.0, 0.01)}):
        with pytest.raises(ConfigError):
            GuardConfig(**bad)


def test_guard_solves_at_the_weight_of_its_initial_speed():
    g = _fresh("full")
    for v, want in ((20.0, (10.0, 0.01)), (70.0, (100.0, 0.01)), (55.0, (55.0, 0.01))):
        X, U = policy_rollout(_const_policy(0.02, 0.1), _x0(0.5, 0.0, 0.0, v, 0.0), 20, 0.05,
                              g.model, g.reference, _speed)
        res = g.solve(X, U, np.array([0.0, 0.1]))
        assert res.ok and g.mpc_free.rate_weight == pytest.approx(want)
