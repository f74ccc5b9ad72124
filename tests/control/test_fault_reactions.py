"""The controller's reactions to the fault campaign's failures: the position gate (a
localisation jump is an outlier), the friction-circle braking plan (after k solver failures the
ladder brakes on a plan the tyres can carry), the grip monitor (less grip than told → braking
on the measured grip, straight once the line is lost). Unit tests on synthetic streams; the
slow tier runs the campaign's failing cases on dart-short's first corner."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dartmpc.control.gate import PositionGate
from dartmpc.control.grip import GripMonitor

DT = 0.01   # s: the low level's measurement period


def _straight(t, v=30.0, y=0.0):
    """PlantState of a car at v m/s along +x at time t (s), y m left of the x axis."""
    return np.array([v * t, y, 0.0, v, 0.0, 0.0, 0.0])


def test_gate_rejects_a_jump_and_dead_reckons_through_it():
    g = PositionGate()
    for k in range(50):
        out = g(k * DT, _straight(k * DT))
        np.testing.assert_array_equal(out, _straight(k * DT))
    for k in range(50, 150):                       # 1 s with the position 2 m to the left
        out = g(k * DT, _straight(k * DT, y=2.0))
        assert out[1] == pytest.approx(0.0, abs=1e-9)
        assert out[0] == pytest.approx(30.0 * k * DT, abs=1e-6)
    out = g(1.5, _straight(1.5))                   # the jump ends: believed again
    np.testing.assert_array_equal(out, _straight(1.5))
    assert g.counters() == {"rejected": 100, "relocalised": 0}


def test_gate_believes_a_persistent_offset_after_max_coast():
    g = PositionGate(max_coast_s=0.5)
    g(0.0, _straight(0.0))
    ys = [g(k * DT, _straight(k * DT, y=3.0))[1] for k in range(1, 100)]
    assert ys[0] == pytest.approx(0.0, abs=1e-9) and ys[-1] == 3.0
    assert g.relocalised == 1 and 45 <= g.rejected <= 55


def test_gate_passes_a_frozen_stream_and_a_hard_but_physical_manoeuvre():
    g = PositionGate()
    held = _straight(0.0)
    for k in range(30):                            # a dropout: the same sample repeated
        np.testing.assert_array_equal(g(k * DT, held), held)
    g2 = PositionGate()
    a = 14.0                                       # m/s² sideways: the tyres' limit
    for k in range(100):
        t = k * DT
        st = np.array([30.0 * t, 0.5 * a * t * t, 0.0, 30.0, a * t, 0.0, 0.0])
        np.testing.assert_array_equal(g2(t, st), st)
    assert g.rejected == g2.rejected == 0


def _monitor():
    # the race car's identified values (m, axle distances, cornering stiffness, grip)
    return GripMonitor(m=1300.0, lf=1.3, lr=1.4, Cf=1.76e5, Cr=2.61e5, a_grip=13.7)


def _corner(mon, v, delta, a_lat, seconds=1.0):
    """Feed ``mon`` a car at v m/s steering delta rad that turns with a_lat m/s² (no body
    slip: the rear slip angle is that of the yaw rate alone)."""
    psi, x, y = 0.0, 0.0, 0.0
    for k in range(int(seconds / DT)):
        r = a_lat / v
        psi += r * DT
        x, y = x + v * math.cos(psi) * DT, y + v * math.sin(psi) * DT
        mon.update(k * DT, np.array([x, y, psi, v, 0.0, r, delta]))
    return mon


def _bicycle(mon, v, delta, *, Cf=1.76e5, Cr=2.61e5, Iz=1500.0, seconds=2.0):
    """Feed ``mon`` a linear bicycle car (the race car's m, lf, lr; tyres Cf, Cr N/rad, yaw
    inertia Iz kg m²) at v m/s steering ``delta(t)`` rad, from the steady state at delta(0)."""
    m, lf, lr = 1300.0, 1.3, 1.4
    A = np.array([[-(Cf + Cr) / (m * v), -(Cf * lf - Cr * lr) / (m * v) - v],
                  [-(Cf * lf - Cr * lr) / (Iz * v), -(Cf * lf * lf + Cr * lr * lr) / (Iz * v)]])
    B = np.array([Cf / m, Cf * lf / Iz])
    z = np.linalg.solve(A, -B * delta(0.0))        # (v_y m/s, r rad/s)
    psi = x = y = 0.0
    for k in range(int(seconds / DT)):
        t = k * DT
        mon.update(t, np.array([x, y, psi, v, z[0], z[1], delta(t)]))
        z = np.linalg.solve(np.eye(2) - DT * A, z + DT * B * delta(t))
        psi += z[1] * DT
        x += (v * math.cos(psi) - z[0] * math.sin(psi)) * DT
        y += (v * math.sin(psi) + z[0] * math.cos(psi)) * DT
    return mon


def test_grip_monitor_flags_tyres_that_give_far_less_than_their_slip_angles_ask():
    v, delta, a_low = 28.0, 0.1, 2.0
    ask = _monitor().asked_lateral(v, 0.0, a_low / v, delta)
    assert ask > 8.0 and a_low < 0.2 * ask
    low = _corner(_monitor(), v, delta, a_low)
    assert low.low and low.grip == pytest.approx(a_low, rel=0.05) and low.detections >= 1
    ok = _bicycle(_monitor(), v, lambda t: 0.06)   # the identified tyres, 0.06 rad: ~12 m/s²
    assert ok.asked > 8.0 and not ok.low and ok.detections == 0


def test_grip_monitor_reads_no_low_grip_into_a_slow_steering_reversal():
    """A car that understeers more and yaws slower than the identified model (tyres 0.4 as
    stiff, twice the yaw inertia) reverses its steering at 38 m/s: its yaw lags the wheel and
    it turns far less than the model's steady-state response to the steering, but its tyres
    give what their slip angles ask. The steady-state ask found low grip there (the STD
    sedan at Zandvoort, 64.4 s: a straight braking fallback at 33 m/s spun it off track)."""
    mon = _bicycle(_monitor(), 38.0, lambda t: 0.05 - 0.1 * min(max(t - 1.0, 0.0) / 0.3, 1.0),
                   Cf=0.4 * 1.76e5, Cr=0.4 * 2.61e5, Iz=3000.0)
    assert mon.detections == 0


def test_grip_monitor_clears_when_the_grip_returns_as_deceleration():
    mon = _corner(_monitor(), 28.0, 0.1, 1.0)
    assert mon.low
    v, t0 = 28.0, 1.0
    for k in range(40):                            # straight braking at 12 m/s²
        t = t0 + k * DT
        mon.update(t, np.array([0.0, 0.0, 0.0, v - 12.0 * (t - t0), 0.0, 0.0, 0.0]))
    assert not mon.low


def test_grip_monitor_only_on_a_model_that_identifies_grip(plan_a_on_dart_short):
    from dartmpc.sim.run import prepare
    from dartmpc.sim.scenario import load_scenario

    assert plan_a_on_dart_short.solver.model.Fyf_max is not None
    assert isinstance(plan_a_on_dart_short.grip_monitor, GripMonitor)
    plan_b = prepare(load_scenario("lap").with_overrides(
        {"track": "dart-short", "controller": "plan-b"})).controller
    assert plan_b.solver.model.Fyf_max is None      # the guard's linear tyres
    assert plan_b.grip_monitor is None              # a linear model cannot tell low grip


@pytest.fixture(scope="module")
def plan_a_on_dart_short():
    from dartmpc.sim.run import prepare
    from dartmpc.sim.scenario import load_scenario

    env = prepare(load_scenario("lap").with_overrides({"track": "dart-short"}))
    return env.controller


def test_braking_plan_stays_inside_the_friction_circle(plan_a_on_dart_short):
    st = plan_a_on_dart_short.solver
    v, _s, kap, pedal, lost = st.braking_profile(32.0, 110.0)   # the first braking zone
    assert not lost and v[-1] < 15.0
    a_long = -np.diff(v) / st.dt
    a_lat = v[:-1] ** 2 * np.abs(kap[:-1])
    assert np.all(np.hypot(a_long, a_lat) <= st.grip() * 1.001)
    assert np.all(pedal >= -st.cfg.brake_limit) and np.all(pedal <= 0.0)


def test_braking_plan_brakes_straight_where_the_line_is_lost(plan_a_on_dart_short):
    st = plan_a_on_dart_short.solver
    try:
        st.measured_grip = 3.0                      # m/s²: the car is on ice
        s_corner = 165.0
        assert 32.0 ** 2 * abs(float(st.reference.curvature(s_corner))) > 3.0
        x = np.zeros(7)
        x[4], x[5] = 32.0, s_corner
        plan = st.braking_plan(0.0, x, 0.0, {})
        assert plan.info["braking"] == "straight" and plan.x is None and plan.K is None
        np.testing.assert_array_equal(plan.u[:, 0], 0.0)
        np.testing.assert_array_equal(plan.u[:, 1], -st.cfg.brake_limit)
    finally:
        st.measured_grip = None


def _campaign_run(fault, seed=0):
    from dartmpc.sim.run import run_scenario
    from dartmpc.sim.scenario import load_scenario

    sc = load_scenario("lap").with_overrides({"track": "dart-short", "t_max": 8.0,
                                              "seed": seed, "faults": [fault]})
    return run_scenario(sc, progress=False)


@pytest.mark.slow
@pytest.mark.parametrize("fault", [
    {"kind": "localisation_jump", "level": 2.0, "s": 110.0, "duration": 1.0},
    {"kind": "solver_failure", "level": 40, "s": 110.0},
])
def test_full_rides_out_the_avoidable_campaign_failures(fault):
    """Both left dart-short's first corner before (README block ``faults``)."""
    res = _campaign_run(fault)
    assert res["boundary_violations"] == 0 and res["collisions"] == 0
    assert not res["faults"][0]["physics"]["unavoidable"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_full_finds_an_actuator_later_than_told_and_estimates_it(seed):
    """+0.2 s of actuation delay at s = 110, told 0.03 s: 1 violation of 0.66 m on both seeds
    before (an undamped swing after the first corner); the actuator watch raises one alarm
    and the estimator's t_a takes over the shift."""
    res = _campaign_run({"kind": "actuation_delay", "level": 0.2, "s": 110.0}, seed)
    assert res["actuation_watch"]["alarms"] == 1
    assert res["boundary_violations"] == 0 and res["collisions"] == 0


@pytest.mark.slow
def test_full_brakes_near_the_minimal_impact_speed_on_a_friction_drop():
    res = _campaign_run({"kind": "friction_drop", "level": 0.5, "s": 110.0, "length": 80.0})
    f = res["faults"][0]
    assert res["fallbacks"].get("low_grip", 0) > 0 and res["grip_monitor"]["detections"] >= 1
    assert f["physics"]["unavoidable"]
    assert f["impact_speed_mps"] <= f["physics"]["min_impact_speed_mps"] + 1.0


def test_grip_monitor_never_holds_a_stopped_car():
    """A low grip found once expires after max_low and below min_speed (the passenger car on
    dart-gp sat in low_grip braking for 3438 cycles before: the braking plan asked only the
    grip measured, so the grip could never show itself again)."""
    mon = _corner(_monitor(), 28.0, 0.1, 1.0)
    assert mon.low
    t0 = 1.0
    for k in range(int(mon.max_low / DT) + 2):      # braking exactly at the grip found
        t = t0 + k * DT
        mon.update(t, np.array([0.0, 0.0, 0.0, 28.0 - mon.achieved * (t - t0), 0.0, 0.0, 0.0]))
    assert not mon.low
    stopped = _corner(_monitor(), 28.0, 0.1, 1.0)
    stopped.update(1.0, np.array([0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0]))
    assert not stopped.low



def _late_angle(t_a, delta=0.06, K_delta=11.0):
    """The steering angle (rad) of an actuator commanded ``delta`` rad from t = 1 s that acts
    ``t_a`` s later and follows with the lag ``K_delta`` (1/s), as a function of t (s)."""
    return lambda t: delta * -math.expm1(-K_delta * max(t - 1.0 - t_a, 0.0))


@pytest.mark.parametrize("t_a", [0.03, 0.23, 0.33])
def test_grip_monitor_reads_a_late_actuator_as_late_not_as_low_grip(t_a):
    """The ask is taken at the slip angles of the *measured* steering angle, yaw rate and
    lateral velocity, so an actuation delay (the angle itself comes late: the campaign's
    actuation_delay fault, +0.2 s at s = 110) delays asked and achieved alike: no detection
    at any delay, while tyres giving 0.15 of what the identified ones would are found low at
    every delay (the friction drop)."""
    late = _bicycle(_monitor(), 28.0, _late_angle(t_a), seconds=2.5)
    assert late.asked > 8.0 and late.detections == 0 and not late.low
    slippery = _bicycle(_monitor(), 28.0, _late_angle(t_a), Cf=0.15 * 1.76e5,
                        Cr=0.15 * 2.61e5, seconds=2.5)
    assert slippery.detections >= 1
