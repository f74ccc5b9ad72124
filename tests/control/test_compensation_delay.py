"""Delay compensation: issue-time nominal states, feedback-aware shift prediction, zero-delay
equivalence of the modes, and Plan A's cycle period."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from fakes import StraightReference
from hypothesis import example, given, settings
from hypothesis import strategies as st

from dartmpc.control.base import Plan
from dartmpc.control.compensation import (
    FAST_K_DELTA,
    DelayCompensation,
    issue_time_states,
)
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import ControllerParams, state_from_plant

I = MODEL.index
P = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=176e3, Cr=196e3, K_delta=11.0,
                     K_p=7.5, K_f=0.05, delta_max=0.4, delta_rate_max=1.2, width=2.0,
                     length=4.6)


@settings(max_examples=40, deadline=None)
@given(lead=st.floats(0.0, 0.2), dt=st.floats(0.02, 0.1), n=st.integers(2, 30),
       seed=st.integers(0, 2**16))
def test_issue_time_states_resample_a_linear_trajectory_exactly(lead, dt, n, seed):
    rng = np.random.default_rng(seed)
    x0, rate = rng.normal(size=MODEL.nx), rng.normal(size=MODEL.nx)
    X = x0 + rate * (lead + dt * np.arange(n + 1))[:, None]     # X[k] at lead + k dt
    out = issue_time_states(X, x0, lead, dt)                    # wanted at k dt
    assert out.shape == X.shape
    np.testing.assert_allclose(out, x0 + rate * (dt * np.arange(n + 1))[:, None], atol=1e-9)
    if lead == 0.0:
        assert out is X or np.array_equal(out, X)


@settings(max_examples=40, deadline=None)
@given(lead=st.floats(1e-6, 2.0), dt=st.floats(0.02, 0.1), n=st.integers(2, 30),
       seed=st.integers(0, 2**16))
@example(lead=0.03, dt=0.05, n=30, seed=1)   # t_a within a step: consecutive intervals
@example(lead=0.07, dt=0.05, n=30, seed=2)
def test_issue_time_states_is_np_interp_bit_for_bit(lead, dt, n, seed):
    """The resampling is np.interp of each column (its interval, slope and end rules) done on
    all columns at once: the same floats, also with lead beyond the horizon."""
    rng = np.random.default_rng(seed)
    X, x0 = rng.normal(size=(n + 1, MODEL.nx)) * 100.0, rng.normal(size=MODEL.nx)
    t_src = np.concatenate([[0.0], lead + dt * np.arange(n + 1)])
    src = np.vstack([x0, X])
    want = np.column_stack([np.interp(dt * np.arange(n + 1), t_src, src[:, j])
                            for j in range(MODEL.nx)])
    np.testing.assert_array_equal(issue_time_states(X, x0, lead, dt), want)


def _replay(mode, t_a, K):
    """A compensation with one plan in its history whose feedback is K."""
    comp = DelayCompensation(mode, t_a=t_a, t_h=1.5, model=P)
    X = np.zeros((31, MODEL.nx))
    X[:, I.VX] = 20.0
    X[:, I.S] = 20.0 * 0.05 * np.arange(31)
    X[:, I.DELTA] = 0.0
    plan = Plan(t_start=0.0, dt=0.05, u=np.zeros((30, 2)), x=X, K=K)
    comp.history.push(plan, 0.0)
    return comp


def test_prediction_replays_the_tube_feedback_of_the_low_level_loop():
    """An offset e1 with K on e1 must steer back in the prediction (the loop does so)."""
    K = np.zeros((2, MODEL.nx))
    K[0, I.E1] = -0.05                                           # steer right when left
    x = np.zeros(MODEL.nx)
    x[I.E1], x[I.VX], x[I.S] = 1.0, 20.0, 0.0
    with_fb = _replay("full", 0.03, K).predict(0.0, x, 0.3, 0.0, np.zeros(2))
    without = _replay("full", 0.03, None).predict(0.0, x, 0.3, 0.0, np.zeros(2))
    assert without[I.DELTA] == pytest.approx(0.0, abs=1e-12)
    assert with_fb[I.DELTA] < -0.02                              # ~ -0.05 after the lag
    assert with_fb[I.E2] < without[I.E2] - 1e-3


def _recording_run(overrides):
    """Run a scenario in process; record every cycle's Shift and the plant log."""
    from dartmpc.sim.run import prepare
    from dartmpc.sim.scenario import load_scenario
    from dartmpc.sim.simulator import simulate

    sc = load_scenario("lap").with_overrides(overrides)
    env = prepare(sc)
    c = env.controller
    shifts = []
    orig = c.compensation.shift

    def shift(t, *a, **kw):
        out = orig(t, *a, **kw)
        shifts.append((t, out))
        return out

    c.compensation.shift = shift
    log = simulate(env.plant, c, env.delay, track=env.track,
                   reference=env.reference, x0=env.x0, config=env.config,
                   rng=env.rng)
    return env, log, shifts


def test_shifted_state_matches_the_plants_true_future_state_with_known_delays():
    """const compute delay + known t_a: x_init = x̂(t + t̂_c + t_a) vs the plant at that time.

    dart-short, 6 s: straight, braking, first corner; shift ≈ 94 ms. Measured maxima: e1
    8 mm, ė1 0.15 m/s, e2 3 mrad, ė2 0.04 rad/s, v_x 0.13 m/s, s 5 mm, δ_a 1.3 mrad (on the
    settled straight, 1–3 s: e1 0.4 mm, ė1 7 mm/s). The tolerances below leave ~2x; ė1 is
    the loosest because in the corner the linear-tyre model's lateral acceleration is a few
    per cent off the Pacejka plant's (model mismatch, not the shift).
    """
    env, log, shifts = _recording_run({
        "track": "dart-short", "controller": "plan-a", "compensation": "full",
        "compute_delay": "const:0.06", "actuation_delay": 0.03, "t_max": 6.0})
    ref, L = env.reference, env.reference.length
    errs, times = [], []
    for t, sh in shifts:
        if t < 0.5 or sh.t_x0 > log.t[-1]:
            continue
        assert sh.horizon == pytest.approx(sh.t_x0 - t) and sh.lead == pytest.approx(0.03)
        plant = np.array([np.interp(sh.t_x0, log.t, log.state[:, j]) for j in range(7)])
        e = state_from_plant(plant, ref) - sh.x_init
        e[I.S] = (e[I.S] + 0.5 * L) % L - 0.5 * L
        errs.append(e)
        times.append(t)
    E, times = np.abs(np.array(errs)), np.array(times)
    assert len(E) > 50
    straight = (times > 1.0) & (times < 3.0)
    assert E[straight, I.E1].max() < 0.002 and E[straight, I.DE1].max() < 0.02
    tol = {I.E1: 0.015, I.E2: 0.005, I.DE1: 0.25, I.DE2: 0.08, I.VX: 0.25, I.S: 0.01,
           I.DELTA: 0.003}
    for i, bound in tol.items():
        assert E[:, i].max() < bound, (i, E[:, i].max())


def _zero_delay_states(mode, env):
    from dartmpc.calibration import calibration_for
    from dartmpc.control.controllers.plan_a import make_plan_a
    from dartmpc.delay import make_estimator
    from dartmpc.sim.simulator import simulate

    cal = calibration_for(replace(env.vehicle, K_delta=FAST_K_DELTA))
    # an instantaneous actuator, known exactly
    identified = replace(cal, identified={**cal.identified, "K_delta": FAST_K_DELTA},
                         on_change=None)
    c = make_plan_a(reference=env.reference, racing_line=env.racing_line,
                    vehicle=replace(env.vehicle, K_delta=FAST_K_DELTA),
                    identified=identified, compensation=mode, actuation_delay=0.0,
                    config={})
    c.estimator = make_estimator("last", initial=0.0)   # the delay (0) is known exactly
    c.reset(0)
    plant = type(env.plant)(replace(env.vehicle, K_delta=FAST_K_DELTA), dt=0.002)
    log = simulate(plant, c, env.delay, track=env.track, reference=env.reference,
                   x0=env.x0, config=env.config, rng=np.random.default_rng(0))
    return log.state


def test_zero_delay_full_run_equals_the_none_run():
    """With t_c = t_a = 0 every mode optimises from x(t) and applies at once.

    'Equal' needs the same controller model: ``full`` models the steering lag, ``none`` a
    fast one (FAST_K_DELTA), so on the race car the runs differ by design. With an
    instantaneous actuator (K_δ = FAST_K_DELTA for plant and controller) and the exact bound
    (0) both trajectories coincide to float noise.
    """
    from dartmpc.sim.run import prepare
    from dartmpc.sim.scenario import load_scenario

    env = prepare(load_scenario("lap").with_overrides({
        "track": "dart-short", "controller": "pure-pursuit", "compute_delay": "const:0",
        "actuation_delay": 0.0, "t_max": 3.0}))
    a, b = _zero_delay_states("full", env), _zero_delay_states("none", env)
    assert a.shape == b.shape and len(a) > 250
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


@pytest.mark.parametrize("mode, period", [("fixed", 1.5), ("full", None), ("none", None),
                                          ("computation", None)])
def test_plan_a_exposes_the_fixed_mode_cycle_period(mode, period):
    from dartmpc.control.controllers.plan_a import PlanAController

    c = PlanAController(StraightReference(), lambda s: np.full(np.shape(s), 20.0), P,
                        compensation=mode, t_a=0.03)
    assert c.cycle_period == (None if period is None else pytest.approx(period))
