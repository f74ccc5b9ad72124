"""The event-driven clock: zero-delay bit-exactness, delays reaching the plant, cycle
schedule, counters (the buffer and the low-level law: tests/runtime)."""

from __future__ import annotations

import numpy as np
import pytest

from dartmpc.control.base import Observation, Plan
from dartmpc.control.controllers.pure_pursuit import PurePursuit
from dartmpc.delay import parse_compute_delay
from dartmpc.errors import ConfigError
from dartmpc.sim.simulator import Observer, SimConfig, simulate
from dartmpc.track import load_track
from dartmpc.vehicle import RACE_CAR, Plant, initial_state


@pytest.fixture(scope="module")
def track():
    return load_track("dart-short")


def _x0(track, v=15.0):
    x, y = track.position(0.0)
    return initial_state(float(x), float(y), float(track.heading(0.0)), v)


def _speed(v):
    return lambda s: np.full(np.shape(s), v)


class Scripted:
    """Test double: returns plan(obs) from a function; records the observation times."""

    name = "scripted"

    def __init__(self, make_plan):
        self.make_plan = make_plan
        self.times: list[float] = []
        self.tc: list[float] = []

    def reset(self, seed):
        self.times.clear()

    def plan(self, obs: Observation) -> Plan:
        self.times.append(obs.t)
        return self.make_plan(obs, len(self.times) - 1)

    def observe_compute_time(self, t_c):
        self.tc.append(t_c)

    def compute_bound(self):
        return 0.05

    def feedback_state(self, obs):
        return np.asarray(obs.state, dtype=float)


def _run(track, ctrl, delay="const:0", t_a=0.0, t_max=2.0, **cfg):
    return simulate(Plant(RACE_CAR), ctrl, parse_compute_delay(delay), track=track,
                    reference=track, x0=_x0(track), rng=np.random.default_rng(0),
                    config=SimConfig(t_max=t_max, actuation_delay=t_a, **cfg))


def _reference_loop(track, ctrl, n_ticks, tick=0.01):
    """The undelayed loop: one plan per tick from x(t), applied at once."""
    plant = Plant(RACE_CAR)
    obs_builder = Observer(track)
    state = _x0(track)
    states = []
    dmax = RACE_CAR.delta_max
    for k in range(n_ticks):
        t = k * tick
        states.append(state)
        obs = obs_builder.observe(t, state)
        plan = ctrl.plan(obs)
        ctrl.observe_compute_time(0.0)
        u = np.asarray(plan.u[0], dtype=float)
        if plan.K is not None:
            u = u + plan.K @ (ctrl.feedback_state(obs) - plan.x[0])
        u = (min(max(u[0], -dmax), dmax), min(max(u[1], -1.0), 1.0))
        state = plant.advance(state, u, (k + 1) * tick - t)
    return np.array(states)


def test_zero_delays_reproduce_the_undelayed_loop_bit_for_bit(track):
    log = _run(track, PurePursuit(track, _speed(15.0), RACE_CAR), t_max=3.0)
    ref = _reference_loop(track, PurePursuit(track, _speed(15.0), RACE_CAR), len(log.t))
    assert len(log.t) == 301
    assert np.array_equal(log.state, ref)
    assert log.counters["cycles"] == 301
    assert log.counters["late_plans"] == 0
    assert log.counters["buffer_underruns"] == 0


def test_zero_delays_with_tube_feedback_are_bit_exact(track):
    K = np.zeros((2, 7))
    K[0, 1] = -0.01  # steering feedback on y

    def make(obs, i):
        x = np.tile(np.asarray(obs.state) + np.array([0, 0.3, 0, 0, 0, 0, 0]), (3, 1))
        return Plan(obs.t, 0.05, np.array([[0.01, 0.2], [0.0, 0.2]]), x=x, K=K)

    log = _run(track, Scripted(make), t_max=1.0)
    ref = _reference_loop(track, Scripted(make), len(log.t))
    assert np.array_equal(log.state, ref)


def test_commands_reach_the_plant_after_compute_and_actuation_delay(track):
    def make(obs, i):
        return Plan(obs.t, 1.0, np.array([[0.1, 0.0]]))

    log = _run(track, Scripted(make), delay="const:0.05", t_a=0.03, t_max=0.5)
    # first plan arrives at 0.05 (late: t_start = 0) -> issued at the 0.05 tick, acts at 0.08
    delta_a = log.state[:, 6]
    assert np.all(delta_a[log.t <= 0.08 + 1e-12] == 0.0)
    assert delta_a[np.searchsorted(log.t, 0.09)] > 0.0
    assert np.all(log.u_cmd[log.t < 0.05 - 1e-12, 0] == 0.0)
    assert log.u_cmd[5, 0] == 0.1
    assert log.counters["no_plan_ticks"] == 5
    assert log.counters["late_plans"] == log.counters["plans_arrived"]  # all start at obs.t
    # next cycle starts when the previous one finishes: 0, 0.05, 0.10, ...
    assert np.allclose(log.cycle_t[:4], [0.0, 0.05, 0.10, 0.15])
    assert np.allclose(log.cycle_tc, 0.05)


def test_fixed_cycle_period(track):
    ctrl = Scripted(lambda obs, i: Plan(obs.t, 1.0, np.array([[0.0, 0.0]])))
    log = _run(track, ctrl, delay="const:0.035", cycle_period=0.05, t_max=0.5)
    assert np.allclose(log.cycle_t[:4], [0.0, 0.05, 0.10, 0.15])
    ctrl2 = Scripted(lambda obs, i: Plan(obs.t, 1.0, np.array([[0.0, 0.0]])))
    log2 = _run(track, ctrl2, delay="const:0.065", cycle_period=0.05, t_max=0.5)
    assert np.allclose(log2.cycle_t[:3], [0.0, 0.10, 0.20])


def test_late_part_of_a_plan_is_dropped(track):
    def make(obs, i):
        return Plan(obs.t, 0.01, np.array([[0.01 * k, 0.0] for k in range(50)]))

    log = _run(track, Scripted(make), delay="const:0.03", t_max=0.2)
    u = dict(zip(np.round(log.t, 6), log.u_cmd[:, 0]))
    # plan 0 arrives at 0.03 -> its steps 0..2 are dropped, u[3] is used at 0.03
    assert u[0.03] == pytest.approx(0.03)
    assert u[0.05] == pytest.approx(0.05)
    assert u[0.06] == pytest.approx(0.03)  # plan 1 (t_start 0.03) arrived at 0.06
    assert log.counters["late_plans"] == log.counters["plans_arrived"]


def test_one_cycle_per_tick_at_most_and_bounds_recorded(track):
    ctrl = Scripted(lambda obs, i: Plan(obs.t, 1.0, np.array([[0.0, 0.0]])))
    log = _run(track, ctrl, delay="const:0.001", t_max=0.3)
    assert np.allclose(np.diff(log.cycle_t), 0.01)
    assert np.all(log.cycle_bound == 0.05)
    assert ctrl.tc == pytest.approx([0.001] * len(ctrl.tc))


def test_seeded_runs_are_identical_and_noise_changes_them(track):
    def go(seed, noise=None):
        return simulate(Plant(RACE_CAR), PurePursuit(track, _speed(15.0), RACE_CAR),
                        parse_compute_delay("normal:0.02,0.005"), track=track, reference=track,
                        x0=_x0(track), rng=np.random.default_rng(seed),
                        config=SimConfig(t_max=2.0, actuation_delay=0.02,
                                         measurement_noise=noise))

    a, b, c = go(1), go(1), go(2)
    assert np.array_equal(a.state, b.state) and np.array_equal(a.cycle_tc, b.cycle_tc)
    assert not np.array_equal(a.cycle_tc, c.cycle_tc)
    n = go(1, (0.1, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert not np.array_equal(a.state, n.state)


def test_bad_settings_raise():
    with pytest.raises(ConfigError):
        SimConfig(actuation_delay=-0.1)
    with pytest.raises(ConfigError):
        SimConfig(cycle_period=0.001)
    with pytest.raises(ConfigError):
        SimConfig(measurement_noise=(0.1,))


def test_lap_timing_from_a_start_just_past_the_line(track):
    from dartmpc.sim.simulator import _LapCounter

    L = track.length
    lc = _LapCounter(track, 0.3, laps=1)  # 0.3 m past the line: timer runs from t = 0
    assert lc.t_cross == 0.0
    t, done = 0.0, False
    while not done:
        t += 0.05
        done = lc.update(t, (0.3 + 10.0 * t) % L)  # 10 m/s along the centre line
    assert lc.lap_times[0] == pytest.approx((L - 0.3) / 10.0, abs=1e-9)
    far = _LapCounter(track, 200.0, laps=1)  # timer starts at the first crossing ahead
    assert far.t_cross is None and far.c0 == L


def test_a_stepped_simulation_equals_simulate_and_enforces_its_protocol(track):
    from dartmpc.sim.simulator import Simulation

    def make(obs, i):
        return Plan(obs.t, 0.05, np.array([[0.02, 0.3], [0.0, 0.3], [0.0, 0.2]]))

    ref = _run(track, Scripted(make), delay="const:0.04", t_a=0.02, t_max=1.0)
    sim = Simulation(Plant(RACE_CAR), None, track=track, reference=track, x0=_x0(track),
                     rng=np.random.default_rng(0),
                     config=SimConfig(t_max=1.0, actuation_delay=0.02))
    with pytest.raises(ConfigError):
        sim.submit(Plan(0.0, 0.05, np.zeros((1, 2))))
    i = 0
    while (obs := sim.next_cycle()) is not None:
        with pytest.raises(ConfigError):
            sim.next_cycle()
        assert sim.submit(make(obs, i), compute_time=0.04) == 0.04
        i += 1
    log = sim.log()
    assert sim.done and sim.stop_reason == "t_max"
    assert np.array_equal(log.state, ref.state) and np.array_equal(log.u_cmd, ref.u_cmd)
    assert log.counters == ref.counters
    K = np.zeros((2, 7))
    sim2 = Simulation(Plant(RACE_CAR), None, track=track, reference=track, x0=_x0(track),
                      rng=np.random.default_rng(0), config=SimConfig(t_max=0.1))
    assert sim2.next_cycle() is not None
    with pytest.raises(ConfigError):   # tube feedback needs feedback_state
        sim2.submit(Plan(0.0, 0.05, np.zeros((2, 2)), x=np.zeros((3, 7)), K=K),
                    compute_time=0.0)
