"""PlanAController: discretisation, fallbacks, protocol behaviour and a short closed loop."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from fakes import StraightReference

from dartmpc.control.base import Observation
from dartmpc.control.controllers.plan_a import (
    PlanAConfig,
    PlanAController,
    cautious_config,
)
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import (
    ControllerParams,
    discretize,
    discretize_batch,
    slip_angles,
)
from dartmpc.control.qp.tube_mpc import MPCConfig
from dartmpc.errors import ConfigError

I = MODEL.index

P = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=176e3, Cr=196e3, K_delta=11.0,
                     K_p=7.5, K_f=0.05, delta_max=0.4, delta_rate_max=1.2, width=2.0,
                     length=4.6)


def ctrl(**kw):
    return PlanAController(StraightReference(), lambda s: np.full(np.shape(s), 20.0), P, **kw)


def obs(t, y=0.0, v=20.0, x=0.0, psi=0.0):
    return Observation(t=t, state=np.array([x, y, psi, v, 0.0, 0.0, 0.0]), s=x, e1=y, e2=psi)


def test_batched_discretisation_matches_expm():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(30, 7)) * 0.2
    X[:, I.VX] = rng.uniform(0.5, 70.0, 30)
    U = rng.normal(size=(30, 2)) * 0.2
    kap = rng.normal(size=30) * 0.02
    Ad, Bd, cd = discretize(X, U, kap, P, 0.05)
    A2, B2, c2 = discretize_batch(X, U, kap, P, 0.05)
    scale = np.abs(Ad).max()
    assert np.abs(A2 - Ad).max() < 1e-5 * scale
    assert np.abs(B2 - Bd).max() < 1e-5 * max(1.0, np.abs(Bd).max())
    assert np.abs(c2 - cd).max() < 1e-5 * max(1.0, np.abs(cd).max())
    # forces=True: the same matrices, then the (here linear) axle forces at those states
    A3, B3, c3, Ff, Fr = discretize_batch(X, U, kap, P, 0.05, forces=True)
    assert np.array_equal(A3, A2) and np.array_equal(B3, B2) and np.array_equal(c3, c2)
    af, ar = slip_angles(X[:, I.DE1], X[:, I.E2], X[:, I.DE2], X[:, I.DELTA],
                         np.maximum(X[:, I.VX], 1.0), kap, P)
    np.testing.assert_allclose(Ff, P.Cf * af, rtol=1e-12)
    np.testing.assert_allclose(Fr, P.Cr * ar, rtol=1e-12)


@pytest.mark.parametrize("v", [0.0, 0.5, 1.0, 1.8])
def test_the_qp_model_near_rest_is_the_exact_one_not_an_exploding_one(v):
    """The race car's QP model near a standstill (docs/tuning.md, "Plan A at rest"): with
    the fixed 3 squarings of 0.05 s the lateral rates at ``V_MIN`` put the Taylor polynomial
    out of its reach, the discrete model's spectral radius was ~46 per step (entries off by
    35 against expm) and the race car braked to rest beside static-obstacle's parked car
    planned on a model exploding over the horizon. The squarings now follow the slowest
    step (``zoh_squarings``): stable and within 1e-4 of expm; at speed the same bits as the
    fixed count."""
    from fakes import race_car_params

    c = PlanAController(StraightReference(), lambda s: np.full(np.shape(s), 20.0),
                        race_car_params())
    prob, N, dt = c.solver.problem, c.solver.N, c.solver.dt
    X = np.zeros((N + 1, MODEL.nx))
    X[:, I.VX] = v
    X[:, I.S] = 100.0 + v * dt * np.arange(N + 1)
    X[:, I.E1], X[:, I.DELTA] = 0.4, -0.17       # off the line, steering held
    U = np.zeros((N, MODEL.nu))
    lin = prob.linearise(X, U)
    Ad, _, _ = discretize(X[:N], U, np.zeros(N), prob.model, dt)
    assert np.max(np.abs(np.linalg.eigvals(lin.A))) < 1.0 + 1e-6
    assert np.abs(lin.A - Ad).max() < 1e-4
    # at speed (every step above ~2.5 m/s): the configured count, bit for bit
    X[:, I.VX] = 3.0 + v + 0.5 * np.arange(N + 1)
    lin = prob.linearise(X, U)
    A3 = discretize_batch(X[:N], U, lin.kappa[:N], prob.model, dt,
                          PlanAConfig().lin_squarings, PlanAConfig().lin_order)[0]
    np.testing.assert_array_equal(lin.A, A3)


def test_plan_has_protocol_shapes_and_steers_back_to_the_line():
    c = ctrl()
    plan = c.plan(obs(0.0, y=1.0))
    assert plan.u.shape == (c.solver.N, 2) and plan.x.shape == (c.solver.N + 1, 7) and plan.K.shape == (2, 7)
    assert plan.t_start == 0.0 and plan.dt == c.solver.dt
    assert not plan.info["fallback"] and plan.info["fallback_cycles"] == 0
    assert plan.info["plan_ms"] > plan.info["qp_ms"] > 0
    assert plan.u[:5, 0].mean() < 0                  # offset to the left -> steer right
    assert plan.x[-1, I.E1] < 0.5


def test_solver_failure_falls_back_to_shifted_plan_then_brakes():
    c = ctrl()
    first = c.plan(obs(0.0))
    c.solver.mpc._prob.update_settings(max_iter=1)
    second = c.plan(obs(0.1, y=0.2))                 # 2 steps later, inside the plan's tube
    assert second.info["fallback"] and second.info["fallback_kind"] == "shifted"
    assert np.allclose(second.u[0], first.u[2])
    assert second.info["fallback_cycles"] == 1
    third = c.plan(obs(5.0, y=2.0))                  # previous plan long exhausted
    assert third.info["fallback_kind"] == "brake"
    assert np.all(third.u[:, 1] <= -0.5)  # braking on the friction circle
    assert third.x is not None and np.all(np.diff(third.x[:, I.VX]) <= 0)
    assert third.info["fallback_cycles"] == 2


def test_after_a_fallback_the_qp_is_linearised_at_the_measured_state():
    """A stale plan is no linearisation point: the cycle after a fallback starts from the
    measured state held along the reference (as at the start), a normal cycle from the
    previous plan shifted."""
    c = ctrl()
    c.plan(obs(0.0, y=1.0))
    x = c.feedback_state(obs(0.05, y=0.8, v=21.0))
    X, _, _ = c.solver._guess(0.05, x, c._prev)
    assert not np.allclose(X[5, I.E1], x[I.E1])          # follows the plan back to the line
    c.solver.mpc._prob.update_settings(max_iter=1)
    assert c.plan(obs(0.1, y=0.8, v=21.0)).info["fallback"]
    c.solver.mpc._prob.update_settings(max_iter=4000)
    x = c.feedback_state(obs(0.15, y=0.7, v=21.0))
    X, U, _ = c.solver._guess(0.15, x, c._prev)
    np.testing.assert_array_equal(X[:, I.E1], x[I.E1])
    np.testing.assert_allclose(np.diff(X[:, I.S]), 21.0 * c.solver.dt)
    assert np.all(U[:, 1] == 0.0)
    assert not c.plan(obs(0.15, y=0.7, v=21.0)).info["fallback"]


def test_plan_never_raises_on_garbage_state():
    c = ctrl()
    bad = Observation(t=0.0, state=np.full(7, np.nan), s=0.0, e1=0.0, e2=0.0)
    plan = c.plan(bad)
    assert plan.info["fallback"] and plan.u.shape == (c.solver.N, 2)


def test_feedback_state_unwraps_s_to_the_plan():
    c = ctrl()
    c.position_gate = None   # the synthetic lap's world x jumps by its length: no gate here
    c.plan(obs(0.0, x=StraightReference.length - 1.0))
    x = c.feedback_state(obs(0.05, x=0.5))
    assert x[I.S] == pytest.approx(StraightReference.length + 0.5)


def test_pedal_gains_map_plan_pedal_to_the_car():
    c = ctrl(pedal_gains=(5.5, 12.5))
    plan = c.plan(obs(0.0, v=10.0))                  # far below 20 m/s: accelerate
    assert plan.u[:, 1].max() == pytest.approx(1.0, abs=1e-3)
    c2 = ctrl(pedal_gains=(5.5, 12.5), config=PlanAConfig(brake_limit=0.5))
    plan = c2.plan(obs(0.0, v=35.0))                 # far above: brake at the limit
    assert plan.u[:, 1].min() == pytest.approx(-0.5, abs=1e-3)


def test_short_closed_loop_with_the_plant_keeps_the_lane():
    from dartmpc.vehicle import Plant
    from dartmpc.vehicle.params import RACE_CAR

    c = ctrl(config=PlanAConfig(mpc=MPCConfig(N=20)))
    plant = Plant(RACE_CAR, dt=0.002)
    st = np.array([0.0, 1.5, 0.05, 20.0, 0.0, 0.0, 0.0])
    e1 = []
    for i in range(60):                              # 3 s at 20 Hz, low level at 100 Hz
        t = 0.05 * i
        plan = c.plan(Observation(t=t, state=st, s=st[0], e1=st[1], e2=st[2]))
        for j in range(5):
            x = c.feedback_state(Observation(t=t + 0.01 * j, state=st, s=st[0], e1=st[1],
                                             e2=st[2]))  # straight reference: x, y, psi
            xbar = plan.x[0] + j / 5 * (plan.x[1] - plan.x[0])
            u = np.clip(plan.u[0] + plan.K @ (x - xbar), [-0.4, -1.0], [0.4, 1.0])
            st = plant.advance(st, (float(u[0]), float(u[1])), 0.01)
            e1.append(x[I.E1])
    assert plan.info["fallback_cycles"] == 0
    assert abs(e1[-1]) < 0.2 and max(np.abs(e1)) < 2.0
    assert abs(st[3] - 20.0) < 1.0


def test_traction_limit_leaves_the_rear_axle_what_its_lateral_force_does_not_use():
    from dataclasses import replace

    from dartmpc.control.model.dynamics import axle_force, slip_angles

    sat = replace(P, Fyf_max=9300.0, Fyr_max=8600.0, shape_f=1.35, shape_r=1.3)
    c = PlanAController(StraightReference(), lambda s: np.full(np.shape(s), 20.0), sat,
                        config=PlanAConfig(saturating_tyres=True))
    X = np.zeros((3, 7))
    X[:, I.VX] = 30.0
    X[1, I.E2] = 0.02                      # rear slip 0.02 rad
    X[2, I.E2] = 0.04
    kap = np.zeros(3)
    # the forces come with the linearisation of the same states (computed once per cycle)
    *_, Ff_lin, Fr_lin = discretize_batch(X, np.zeros((3, 2)), kap, c.solver.model, 0.05, forces=True)
    lo, cap = c.solver.problem.traction_limits(Ff_lin, Fr_lin)
    af, ar = slip_angles(X[:, I.DE1], X[:, I.E2], X[:, I.DE2], X[:, I.DELTA], X[:, I.VX], kap, sat)
    Fr = axle_force(ar, sat.Cr, sat.Fyr_max, sat.shape_r)[0]
    np.testing.assert_allclose(Fr_lin, Fr, rtol=1e-12)
    np.testing.assert_allclose(Ff_lin, axle_force(af, sat.Cf, sat.Fyf_max, sat.shape_f)[0],
                               rtol=1e-12)
    expect = np.sqrt((0.95 * sat.Fyr_max) ** 2 - Fr**2) / (sat.m * sat.K_p)
    np.testing.assert_allclose(cap, expect, rtol=1e-12)
    assert cap[0] == pytest.approx(0.95 * 8600.0 / (1300.0 * 7.5))
    assert cap[2] < cap[1] < cap[0]
    assert np.all(lo == -np.inf)           # no brake balance in the model: no brake bound
    # the QP's drive pedal obeys it, and without saturating tyres there is no such bound
    res = c.plan(obs(0.0, y=0.0, v=30.0))
    assert np.all(res.u[:, 1] <= 0.95 * 8600.0 / (1300.0 * 7.5) + 1e-6)
    assert PlanAConfig().traction_share is not None and ctrl().solver.model.saturating is False


def test_traction_limits_follow_the_load_transfer_and_bound_the_brake_too():
    """Front drive: the drive unloads the driven front axle, so its bound is below the static
    one; braking unloads the rear axle, whose share of the brake force and of the corner then
    bounds the brake pedal. At each bound the limiting axle sits on its (load-scaled,
    traction_share) friction ellipse."""
    from dartmpc.control.qp.plan_a_problem import PlanAProblem
    from dartmpc.vehicle.params import G

    sat = replace(P, Fyf_max=9300.0, Fyr_max=8600.0, shape_f=1.35, shape_r=1.3, h_cg=0.55,
                  drive_front_share=1.0, brake_front_share=0.65)
    cfg = replace(PlanAConfig(), mpc=MPCConfig())
    prob = PlanAProblem(StraightReference(), lambda s: np.full(np.shape(s), 20.0), cfg, sat,
                        sat, drive_rear_share=0.0)
    Ff = np.array([0.0, 5000.0, 8000.0, 8600.0])
    Fr = np.array([0.0, 4500.0, 7500.0, 8000.0])
    lo, hi = prob.traction_limits(Ff, Fr)
    share, m, kp = 0.95, sat.m, sat.K_p
    a_hi = hi * kp                                    # drive acceleration, front axle only
    rho_f = 1.0 - sat.h_cg * a_hi / (G * sat.lr)
    np.testing.assert_allclose((m * a_hi) ** 2 + Ff**2, (share * 9300.0 * rho_f) ** 2,
                               rtol=1e-9)
    assert hi[0] < share * 9300.0 / (m * kp)          # below the static-load bound
    assert np.all(np.diff(hi) < 0) and np.all(np.diff(lo) > 0)
    a_lo = -lo * kp                                   # brake deceleration
    rho_f, rho_r = 1 + sat.h_cg * a_lo / (G * sat.lr), 1 - sat.h_cg * a_lo / (G * sat.lf)
    front = (0.65 * m * a_lo) ** 2 + Ff**2 - (share * 9300.0 * rho_f) ** 2
    rear = (0.35 * m * a_lo) ** 2 + Fr**2 - (share * 8600.0 * rho_r) ** 2
    assert np.all(front <= 1e-3) and np.all(rear <= 1e-3)
    np.testing.assert_allclose(np.maximum(front, rear), 0.0, atol=1e-3 * 8600.0**2)
    assert lo[-1] > 0.35 * lo[0]                      # a rear axle near its peak: little brake


def test_a_drive_that_can_saturate_its_axle_gets_no_load_transfer_credit():
    """Rear drive, CoG 0.3 m high: a full drive (5.54 m/s², the race car's calibration) below
    what saturates the rear axle with the load it transfers onto it keeps the credited
    (load-scaled) bound; a drive of 9 m/s² (above the 7.83 m/s² that saturate it) is bounded
    at the axle's static load, which a sliding axle that does not accelerate the car keeps."""
    from dartmpc.control.qp.plan_a_problem import PlanAProblem
    from dartmpc.vehicle.params import G

    sat = replace(P, Fyf_max=9300.0, Fyr_max=8600.0, shape_f=1.35, shape_r=1.3, h_cg=0.3,
                  drive_front_share=0.0, brake_front_share=0.7)
    cfg = replace(PlanAConfig(), mpc=MPCConfig())
    Fr = np.array([0.0, 4000.0, 7000.0])
    Ff = np.zeros(3)
    share, m, kp = 0.95, sat.m, sat.K_p
    gain = sat.h_cg / (G * sat.lf)

    def problem(drive):
        return PlanAProblem(StraightReference(), lambda s: np.full(np.shape(s), 20.0), cfg, sat,
                            sat, pedal_gains=(drive, 12.0), drive_rear_share=1.0)

    a_sat = 8600.0 / (m - 8600.0 * gain)             # m a = peak (1 + gain a)
    weak, strong = problem(5.54), problem(9.0)
    assert weak.drive_grip_ratio() == pytest.approx(5.54 / a_sat, rel=1e-9)
    assert strong.drive_grip_ratio() == pytest.approx(9.0 / a_sat, rel=1e-9)
    assert weak.drive_grip_ratio() < 1.0 < strong.drive_grip_ratio()
    a_weak = weak.traction_limits(Ff, Fr)[1] * kp
    a_strong = strong.traction_limits(Ff, Fr)[1] * kp
    np.testing.assert_allclose((m * a_weak) ** 2 + Fr**2,
                               (share * 8600.0 * (1 + gain * a_weak)) ** 2, rtol=1e-9)
    np.testing.assert_allclose((m * a_strong) ** 2 + Fr**2, (share * 8600.0) ** 2, rtol=1e-9)
    assert np.all(a_strong < a_weak)
    # the brake bound does not depend on the drive
    np.testing.assert_array_equal(weak.traction_limits(Ff, Fr)[0],
                                  strong.traction_limits(Ff, Fr)[0])


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_f1tenth_laps_its_circuit_clean(seed, shared_data):
    """The 1:10 F1TENTH car (rear drive about 1.14 times its rear axle's grip at the
    transferred load) on the 1:10 Spielberg, Plan A full at the paper's delays, calibrated on
    its plant: with the load-transfer credit its drive bound let the pedal spin the car out of
    the second corner (s = 42-45 m); measured 33.43 / 33.19 / 33.25 s, 0 violations, 0 fallbacks."""
    from pathlib import Path

    from dartmpc.sim.run import run_scenario

    spec = Path(__file__).resolve().parents[2] / "examples" / "f1tenth_lap.yaml"
    res = run_scenario(spec, {"seed": seed}, out_dir=None, progress=False)
    assert res["vehicle"] == "f1tenth" and res["compensation"] == "full"
    assert res["completed"] and res["boundary_violations"] == 0, res["stop_reason"]
    assert res["fallback_cycles"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("circuit", ["Monza", "Silverstone", "Budapest"])
def test_f1tenth_laps_the_other_1to10_circuits_clean(circuit, shared_data):
    """The same 1:10 car and settings on three 1:10 circuits of the F1TENTH racetracks that the
    traction fix was not tuned on (it was traced on Spielberg), seed 0: measured (f1t30)
    Monza 35.94 s, Silverstone 45.86 s, Budapest 43.81 s, 0 violations, 0 fallback cycles."""
    from pathlib import Path

    from dartmpc.sim.run import run_scenario

    track = shared_data / "f1tenth-racetracks" / "tracks" / f"{circuit}.csv"
    spec = Path(__file__).resolve().parents[2] / "examples" / "f1tenth_lap.yaml"
    res = run_scenario(spec, {"track": str(track), "seed": 0}, out_dir=None, progress=False)
    assert res["vehicle"] == "f1tenth" and res["compensation"] == "full"
    assert res["track"] == circuit
    assert res["completed"] and res["boundary_violations"] == 0, res["stop_reason"]
    assert res["fallback_cycles"] == 0


def test_circuit_section_through_the_first_corner():
    """Real simulator, first 6 s of dart-short (straight, braking, first corner) with a 50 ms
    computation delay, compensated (uncompensated the car reaches the corner off its plan:
    about 20 infeasible QPs, each caught by the fallback)."""
    from dartmpc.sim.run import run_scenario

    res = run_scenario("lap", {"track": "dart-short", "controller": "plan-a",
                               "compensation": "computation", "compute_delay": "const:0.05",
                               "actuation_delay": 0.0, "t_max": 6.0},
                       out_dir=None, progress=False)
    assert res["boundary_violations"] == 0
    assert res["fallback_cycles"] == 0
    assert res["max_abs_e1_m"] < 1.0
    assert res["mean_speed_mps"] > 20.0


@pytest.mark.slow
@pytest.mark.parametrize("track", ["dart-short", "dart-gp"])
def test_zero_delay_lap_of_builtin_circuit(track, cli):
    """Acceptance: plan-a laps the circuit without boundary violations at zero delay."""
    res = cli("run", "lap", "--controller", "plan-a", "--compensation", "none",
              "--compute-delay", "const:0", "--actuation-delay", "0", "--track", track,
              "--json")
    assert res.code == 0, res.stderr
    out = res.json()
    assert out["completed"] and out["boundary_violations"] == 0
    assert out["fallback_cycles"] == 0
    # issue 4's bar, against the racing line's (axle-ellipse) profile; measured: dart-gp
    # 74.81 s vs 71.88 s (+4.1 %), dart-short 37.25 s vs 35.55 s (+4.8 %)
    assert out["lap_time_s"] <= 1.05 * out["racing_line_lap_time_s"]


@pytest.mark.slow
def test_saturating_tyres_hold_the_line_where_linear_tyres_weave_off():
    """dart-gp at zero delay, speed reference at 85 % of the friction: with the
    paper's linear tyres the MPC overestimates the yaw damping near the limit, weaves and
    leaves the line in the fast left-hander (s ~ 900 m); with the identified magic-formula
    tyres it holds the line."""
    from dartmpc.sim.run import run_scenario

    def run(saturating):
        return run_scenario("lap", {"track": "dart-gp", "controller": "plan-a",
                                    "compensation": "none", "compute_delay": "const:0",
                                    "actuation_delay": 0.0, "t_max": 20.0,
                                    "controller_config": {"saturating_tyres": saturating,
                                                          "grip_scale": 0.85}},
                            out_dir=None, progress=False)

    sat, lin = run(True), run(False)
    assert sat["boundary_violations"] == 0 and sat["max_abs_e1_m"] < 0.5
    assert sat["fallback_cycles"] == 0
    assert lin["max_abs_e1_m"] > 2.0


def test_a_tube_schedule_gets_its_margins_at_construction_not_in_a_cycle():
    from dartmpc.control.tube.robust import TubeSchedule

    W = np.array([9.5e-4, 3.5e-2, 9.3e-4, 2.0e-2, 0.10, 2.5e-3, 1e-4])
    sch = TubeSchedule.build(P, 0.05, W)
    c = ctrl(tube=sch)
    n_tubes = sum(len(row) for row in sch.tubes)
    assert len(c.solver._tube_cache) == n_tubes
    plan = c.plan(obs(0.0, y=0.5))
    assert len(c.solver._tube_cache) == n_tubes
    K = np.array(sch.at(20.0, 0.0).K)
    K[:, I.S] = 0.0
    np.testing.assert_array_equal(plan.K, K)


def test_speed_reference_from_the_axles_is_the_drivable_one():
    """profile_axles: the reference never asks more than the point mass at the same grip and
    is slower at the exits, where the rear-driven car's rear axle limits the drive force."""
    from dartmpc.control.controllers.plan_a import _speed_reference
    from dartmpc.planning.raceline import compute_racing_line
    from dartmpc.track.builtin import builtin_track
    from dartmpc.vehicle.params import RACE_CAR

    line = compute_racing_line(builtin_track("dart-short"))
    s = np.linspace(0.0, line.length, 2000, endpoint=False)
    v_pm = _speed_reference(line, RACE_CAR, PlanAConfig(grip_scale=0.9, profile_axles=False))(s)
    v_ax = _speed_reference(line, RACE_CAR, PlanAConfig(grip_scale=0.9, profile_axles=True))(s)
    assert np.all(v_ax <= v_pm + 1e-9)
    assert np.max(v_pm - v_ax) > 0.8                      # m/s, at some exit
    np.testing.assert_allclose(_speed_reference(line, RACE_CAR, PlanAConfig(
        grip_scale=1.0, profile_brake=1.0, profile_axles=True))(line.s), line.vx, atol=1e-3)


def test_default_speed_reference_asks_no_more_drive_than_the_driven_axle_gives():
    """The default reference (profile_axles) of the front-driven passenger car accelerates out
    of the corners no harder than its front axle carries on top of its share of the corner
    (friction ellipse with load transfer, at grip_scale); the point-mass reference asks more
    (the whole car's friction), and Plan A ran 1.7-1.9 m wide of the line at the exits to get
    it (9 of the 25 real circuits clean)."""
    from dartmpc.control.controllers.plan_a import _speed_reference
    from dartmpc.planning.raceline import compute_racing_line
    from dartmpc.track.builtin import builtin_track
    from dartmpc.vehicle.params import PASSENGER_CAR
    from dartmpc.vehicle.traction import TractionLimits

    line = compute_racing_line(builtin_track("dart-short"), vehicle=PASSENGER_CAR)
    cfg = PlanAConfig()
    assert cfg.profile_axles
    front = TractionLimits.from_vehicle(PASSENGER_CAR, scale=cfg.grip_scale)
    s = np.asarray(line.s, dtype=float)
    ds = np.diff(s)

    def excess(config):
        v = _speed_reference(line, PASSENGER_CAR, config)(s)
        a = (v[1:] ** 2 - v[:-1] ** 2) / (2.0 * ds)                 # m/s², sample to sample
        return np.max(a - front.drive_accel(v[:-1] ** 2 * np.abs(line.kappa[:-1])))

    assert excess(cfg) < 1e-6
    assert excess(replace(cfg, profile_axles=False)) > 0.5         # m/s² beyond the front axle


def test_cautious_settings_apply_among_opponents_and_when_late():
    """Plan A races at grip_scale / brake_limit (0.87 / 0.85) and blends to the cautious
    0.85 / 0.5 when opponents are observed (w = 1) or when it is late: w = (t_a + computation
    bound) / cautious_delay, capped at 1, the same in every compensation mode. Measured with
    the racing settings under the paper's delays: 2 of 25 real circuits with violations,
    overtake-turn off the road, static-obstacle collided."""
    from dartmpc.control.controllers.plan_a import _speed_reference
    from dartmpc.sim.run import prepare
    from dartmpc.sim.scenario import load_scenario
    from dartmpc.vehicle.params import RACE_CAR

    over = {"controller": "plan-a", "compensation": "none", "compute_delay": "const:0",
            "track": "dart-short", "actuation_delay": 0.0}
    env = prepare(load_scenario("lap").with_overrides(over))
    ctrl = env.controller
    s = np.linspace(0.0, ctrl.reference.length, 1500, endpoint=False)
    v_race, v_careful = ctrl.solver.problem.speed(s), ctrl.solver.problem.cautious_speed(s)
    assert np.all(v_careful <= v_race + 1e-9) and np.max(v_race - v_careful) > 1.0
    np.testing.assert_allclose(v_careful, _speed_reference(
        env.racing_line, RACE_CAR, PlanAConfig(grip_scale=0.85, brake_limit=0.5))(s))
    assert ctrl.solver.problem.cautious_brake == 0.5 < ctrl.solver.cfg.brake_limit
    for _ in range(200):              # zero computation times: the bound decays to ~0
        ctrl.observe_compute_time(0.0)
    def caution(c, opponents=()):
        return c.solver.caution(c.actuation.bound_t_a() + c.compute_bound(), opponents)

    assert caution(ctrl) < 0.05
    assert caution(ctrl, (object(),)) == 1.0
    for _ in range(50):
        ctrl.observe_compute_time(0.02)
    w = caution(ctrl)
    assert w == pytest.approx(ctrl.compute_bound() / 0.05) and 0.1 < w < 1.0
    for mode, t_a in (("none", 0.03), ("full", 0.03)):   # t_a alone: same w in every mode
        c = prepare(load_scenario("lap").with_overrides(
            {**over, "compensation": mode, "actuation_delay": t_a})).controller
        for _ in range(200):
            c.observe_compute_time(0.0)
        assert caution(c) == pytest.approx((0.03 + c.compute_bound()) / 0.05)
    same = prepare(load_scenario("lap").with_overrides({**over, "controller_config": {
        "grip_scale": 0.85, "brake_limit": 0.5}})).controller
    assert same.solver.problem.cautious_speed is None and same.solver.problem.cautious_brake == 0.5
    lowered = cautious_config(PlanAConfig(grip_scale=0.6, brake_limit=0.5))
    assert (lowered.grip_scale, lowered.brake_limit) == (0.6, 0.5)   # never raised
    with pytest.raises(ConfigError):
        PlanAConfig(cautious_grip_scale=1.5)
    with pytest.raises(ConfigError):
        PlanAConfig(cautious_delay=0.0)


def _static_obstacle_controller():
    from dartmpc.sim.run import prepare
    from dartmpc.sim.scenario import load_scenario
    from dartmpc.sim.simulator import Observer

    env = prepare(load_scenario("static-obstacle").with_overrides(
        {"compensation": "none", "compute_delay": "const:0", "actuation_delay": 0.0}))
    return env.controller, Observer(env.reference), env.x0


def test_cycles_without_traffic_solve_the_qp_without_extra_rows(monkeypatch):
    """Two fixed-pattern QPs, built once: a cycle without an opponent in range solves the one
    without extra rows (smaller KKT system), a cycle with one the traffic QP with its rows;
    the lean QP gives the traffic QP's solution when no row is active, and after a stretch of
    traffic its multipliers (from another stretch of road) are not reused."""
    from dartmpc.control.base import OpponentObs
    from dartmpc.control.qp.tube_mpc import TubeMPC

    c, observer, x0 = _static_obstacle_controller()
    lean, traffic = c.solver.mpc, c.solver.mpc_traffic
    assert lean.cfg.max_extra_rows == 0 < traffic.cfg.max_extra_rows == c.solver.mpc_cfg.max_extra_rows
    assert lean.m < traffic.m and lean.n < traffic.n
    used, data = [], []
    solve = TubeMPC.solve

    def spy(self, d, *a, **k):
        used.append(self)
        data.append((d, a, k))
        return solve(self, d, *a, **k)

    monkeypatch.setattr(TubeMPC, "solve", spy)
    o = observer.observe(0.0, x0)
    free = c.plan(o)
    assert used == [lean] and not free.info["fallback"]
    d, a, k = data[-1]
    tight = {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 100000}
    u_lean, u_traffic = (solve(TubeMPC(replace(q.cfg, **tight)), d, *a, **k).u
                         for q in (lean, traffic))      # the same QP when no row is given
    np.testing.assert_allclose(u_lean, u_traffic, atol=1e-6)
    np.testing.assert_allclose(c.solver.problem.to_model_pedal(free.u)[:, 0], u_lean[:, 0], atol=1e-3)
    parked = OpponentObs(s=o.s + 40.0, e=-1.75, vs=0.0, ve=0.0, length=4.5, width=1.8)
    busy = c.plan(replace(observer.observe(0.05, x0), opponents=(parked,)))
    assert used[-1] is traffic and data[-1][0].extra_A is not None
    assert not busy.info["fallback"]
    assert lean._y_prev is not None
    c.plan(observer.observe(0.1, x0))
    assert used[-1] is lean


def test_the_traffic_qp_adapts_rho_at_its_own_tolerance():
    """The QP with the obstacle layer's rows adapts OSQP's rho at
    ``PlanAConfig.traffic_rho_tolerance`` when it is set, the lap QP at the MPC's own in any
    case; None (the default) leaves both at the MPC's; a factor below 1 or not finite is a
    ConfigError."""
    from dartmpc.control.controllers.plan_a import PlanAConfig, PlanAStrategy, _split_config

    c, _, _ = _static_obstacle_controller()
    lean, traffic = c.solver.mpc, c.solver.mpc_traffic
    assert PlanAConfig().traffic_rho_tolerance is None
    assert traffic.cfg == replace(lean.cfg, max_extra_rows=traffic.cfg.max_extra_rows)
    assert lean.cfg.adaptive_rho_tolerance == MPCConfig().adaptive_rho_tolerance == 5.0
    s = c.solver
    cfg, _ = _split_config({"traffic_rho_tolerance": 3})
    own = PlanAStrategy(s.reference, s.problem.speed, s.identified, config=cfg,
                        obstacles=s.obstacles)
    assert own.mpc_traffic.cfg.adaptive_rho_tolerance == 3.0
    assert own.mpc.cfg.adaptive_rho_tolerance == 5.0
    assert own.mpc_traffic.cfg == replace(own.mpc.cfg, adaptive_rho_tolerance=3.0,
                                          max_extra_rows=own.mpc_traffic.cfg.max_extra_rows)
    for bad in (0.5, float("inf"), float("nan")):
        with pytest.raises(ConfigError, match="traffic_rho_tolerance"):
            PlanAConfig(traffic_rho_tolerance=bad)


def test_a_reset_controller_plans_like_a_fresh_one():
    """reset() forgets the QPs' multipliers too: the same seed gives the same plans."""
    c, observer, x0 = _static_obstacle_controller()
    first = [c.plan(observer.observe(0.05 * i, x0)).u for i in range(3)]
    c.reset(0)
    again = [c.plan(observer.observe(0.05 * i, x0)).u for i in range(3)]
    for a, b in zip(first, again, strict=True):   # OSQP's re-scaling: roundoff, not 1e-3
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
