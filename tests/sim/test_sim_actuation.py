"""The plant's true actuation delay: schedules, overtaken commands, the estimator's feed."""

from __future__ import annotations

import numpy as np
import pytest
from fakes import ScriptedController

from dartmpc.control.base import Observation, Plan
from dartmpc.delay import parse_compute_delay
from dartmpc.errors import ConfigError
from dartmpc.sim.simulator import SimConfig, simulate
from dartmpc.track import load_track
from dartmpc.vehicle import RACE_CAR, Plant, initial_state


@pytest.fixture(scope="module")
def track():
    return load_track("dart-short")


class OnePlan(ScriptedController):
    """Sends one open-loop plan at t = 0; records what an actuation estimator would see."""

    name = "one-plan"
    actuation_estimator = None

    def __init__(self, u: np.ndarray, dt: float, watch: bool = False) -> None:
        self.u, self.dt = u, dt
        self.seen: list[tuple[float, float, float]] = []
        if watch:
            self.actuation_estimator = object()

    def reset(self, seed):
        self.seen.clear()

    def plan(self, obs: Observation) -> Plan:
        return Plan(0.0, self.dt, self.u)

    def observe_actuation(self, t, u, state):
        self.seen.append((t, u[0], state[6]))


def _run(track, ctrl, schedule, t_a, t_max=1.0):
    x, y = track.position(0.0)
    x0 = initial_state(float(x), float(y), float(track.heading(0.0)), 15.0)
    cfg = SimConfig(t_max=t_max, actuation_delay=t_a, actuation_schedule=schedule,
                    cycle_period=10.0)
    return simulate(Plant(RACE_CAR), ctrl, parse_compute_delay("const:0"), track=track,
                    reference=track, x0=x0, rng=np.random.default_rng(0), config=cfg)


def test_schedule_steps_the_true_delay(track):
    ctrl = OnePlan(np.array([[0.0, 0.0], [0.1, 0.0]]), 0.6)
    log = _run(track, ctrl, ((0.5, 0.1),), 0.03)
    da = log.state[:, 6]
    assert np.all(da[log.t <= 0.7 + 1e-9] == 0.0)      # issued at 0.6, acts at 0.7
    assert da[np.searchsorted(log.t, 0.71)] > 0.0
    assert SimConfig(actuation_delay=0.03, actuation_schedule=((0.5, 0.1),)
                     ).actuation_delay_at(0.49) == 0.03


def test_commands_overtaken_by_a_shorter_delay_are_dropped(track):
    ctrl = OnePlan(np.array([[0.1, 0.0], [0.0, 0.0]]), 0.45)
    log = _run(track, ctrl, ((0.5, 0.0),), 0.1, t_max=0.8)
    da = log.state[:, 6]
    seg = (log.t >= 0.51 - 1e-9) & (log.t <= 0.65)
    # from 0.5 on the 0.0 command acts at once; the 0.1 ones issued before 0.45 that arrive
    # at 0.51-0.54 are older and never act again
    assert np.all(np.diff(da[seg]) <= 1e-12)


def test_estimator_feed_is_the_issued_command_and_measured_angle(track):
    ctrl = OnePlan(np.array([[0.05, 0.0]]), 1.0, watch=True)
    log = _run(track, ctrl, (), 0.03, t_max=0.3)
    seen = np.array(ctrl.seen)
    assert seen.shape[0] == log.t.size
    np.testing.assert_array_equal(seen[:, 0], log.t)
    np.testing.assert_array_equal(seen[:, 1], log.u_cmd[:, 0])
    np.testing.assert_array_equal(seen[:, 2], log.state[:, 6])
    # a controller without an estimator is not fed
    quiet = OnePlan(np.array([[0.05, 0.0]]), 1.0)
    _run(track, quiet, (), 0.03, t_max=0.1)
    assert quiet.seen == []


def test_bad_schedule_raises():
    with pytest.raises(ConfigError, match="actuation_schedule"):
        SimConfig(actuation_schedule=((0.0, -0.1),))


@pytest.mark.slow
def test_closed_loop_tracks_a_delay_step_and_stays_clean():
    """examples/actuation_step.yaml: t_a steps 0.03 -> 0.1 s at 18 s on dart-short (on a
    straight: the estimator holds its value until the next corner excites the steering)."""
    from pathlib import Path

    from dartmpc.sim.run import run_scenario

    path = Path(__file__).resolve().parents[2] / "examples" / "actuation_step.yaml"
    res = run_scenario(path, progress=False)
    assert res["completed"] and res["boundary_violations"] == 0
    act = res["actuation"]
    (step,) = act["tracking"]
    assert step["to_s"] == pytest.approx(0.1)
    assert step["settle_s"] is not None and step["settle_s"] <= 6.0
    assert act["t_a_abs_error_ms"] <= 10.0 and act["K_delta_rel_error"] <= 0.1
    # the shift takes the whole bound while the estimate is changing: the t_a in use covers
    # the truth as often as the bound does (shift capped at the point + 5 ms: 0.867)
    assert act["used_coverage"] >= 0.95


@pytest.mark.slow
def test_auto_is_clean_where_the_warm_up_on_the_prior_lost_the_car():
    """dart-short, true t_a 0.15 s, both estimated online: told the truth laps clean; before
    the speed limits assumed the prior range's end during the warm-up, the 0.03 s prior
    let the car swing off at ~2.7 s (the first valid estimate, exact, comes at 1.38 s)."""
    from dartmpc.sim.run import run_scenario

    res = run_scenario("lap", {"track": "dart-short", "actuation_delay": 0.15,
                               "assumed_actuation_delay": "auto",
                               "assumed_steering_lag": "auto"}, progress=False)
    assert res["completed"] and res["boundary_violations"] == 0
    act = res["actuation"]
    assert act["first_valid_s"] is not None and act["first_valid_s"] <= 2.0
    assert act["bound_coverage"] >= 0.95


@pytest.mark.slow
def test_yaw_path_auto_is_clean_and_its_bound_covers_the_truth_on_the_log(tmp_path):
    """No steering-angle sensor, dart-short, true t_a 0.15 s, both estimated online. Told the
    truth laps clean; before the yaw path had its own validity (a share of linear ticks,
    three agreeing windows, the prior K_delta kept unless excluded) and the shift was capped
    at the point estimate + SHIFT_SPREAD_S, one window at 1.6 s (bound 0.26 s) made the
    compensation shift by 0.26 s and the car left the track at 3.5 s. The run's log
    (trajectory.csv, the angle column dropped) replayed offline: the bound covers the truth
    on every valid tick."""
    from dataclasses import replace

    import numpy as np

    from dartmpc.actuation import load_actuation_log, run_on_log
    from dartmpc.sim.run import run_scenario
    from dartmpc.vehicle.params import RACE_CAR

    res = run_scenario("lap", {"track": "dart-short", "actuation_delay": 0.15,
                               "assumed_actuation_delay": "auto",
                               "assumed_steering_lag": "auto", "steering_measured": False},
                       out_dir=tmp_path, progress=False)
    assert res["completed"] and res["boundary_violations"] == 0
    act = res["actuation"]
    assert act["bound_coverage"] == 1.0 and act["K_delta_rel_error"] <= 0.1
    log = load_actuation_log(tmp_path / "trajectory.csv")
    log = replace(log, delta_meas=np.full(log.time.size, np.nan))
    tr = run_on_log(log, "lag-fit", vehicle=RACE_CAR, rate_max=RACE_CAR.delta_rate_max)
    valid = tr["status"] == "valid"
    assert valid.mean() > 0.3
    assert np.all(tr["t_a_bound"][valid] >= 0.15 - 1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("track, t_a, seed", [("dart-short", 0.2, 1), ("dart-gp", 0.15, 0)])
def test_yaw_path_warm_up_on_its_own_prior_keeps_the_car(track, t_a, seed):
    """No steering-angle sensor, both estimated online, told the truth clean in each. With
    the paper's 0.03 s as the yaw path's prior the car was lost before the first confirmed
    fit (dart-short 0.2 s seed 1 off at 4.2 s, dart-gp 0.15 s seed 0 off at 3.8 s: the
    swing built at racing speed on a shift 0.12-0.17 s short); its prior is
    YAW_PRIOR_T_A_S now."""
    from dartmpc.sim.run import run_scenario

    res = run_scenario("lap", {"track": track, "actuation_delay": t_a, "seed": seed,
                               "assumed_actuation_delay": "auto",
                               "assumed_steering_lag": "auto", "steering_measured": False},
                       progress=False)
    assert res["completed"] and res["boundary_violations"] == 0
    act = res["actuation"]
    assert act["first_valid_s"] is not None and act["bound_coverage"] >= 0.95

