"""Outcome fields and stop rules: off track = footprint wholly outside (ends the run), goals."""

from __future__ import annotations

import numpy as np
import pytest
from fakes import ScriptedController

from dartmpc.control.base import Plan
from dartmpc.delay import parse_compute_delay
from dartmpc.errors import ScenarioError
from dartmpc.sim.opponents import Opponent, OpponentSpec
from dartmpc.sim.outcome import Goal, outcome_fields
from dartmpc.sim.results import derive, evaluate
from dartmpc.sim.scenario import parse_scenario
from dartmpc.sim.simulator import SimConfig, simulate
from dartmpc.track import load_track
from dartmpc.vehicle import RACE_CAR, Plant, initial_state


class Constant(ScriptedController):
    """Test double: the same command every cycle (a hard left turn leaves the track)."""

    name = "constant"

    def __init__(self, delta, pedal):
        self.u = np.array([[delta, pedal]])

    def plan(self, obs):
        return Plan(t_start=obs.t, dt=0.01, u=np.repeat(self.u, 50, axis=0), info={})


@pytest.fixture(scope="module")
def track():
    return load_track("dart-short")


def _run(track, ctrl, t_max=20.0, goal=None, opponents=()):
    x, y = track.position(0.0)
    x0 = initial_state(float(x), float(y), float(track.heading(0.0)), 15.0)
    return simulate(Plant(RACE_CAR), ctrl, parse_compute_delay("const:0"), track=track,
                    reference=track, x0=x0, rng=np.random.default_rng(0), opponents=opponents,
                    config=SimConfig(t_max=t_max, goal=goal,
                                     footprint=(RACE_CAR.length, RACE_CAR.width)))


def test_footprint_wholly_outside_ends_the_run_and_counts_as_off_track(track):
    log = _run(track, Constant(0.3, 0.2))
    assert log.stop_reason == "off track" and log.sim_time < 10.0
    d = derive(log, track, track, RACE_CAR.length, RACE_CAR.width)
    # the run ends at the first tick with every corner outside: the tick before had one inside
    assert d.depth_min[-1] > 0 and np.all(d.depth_min[:-1] <= 1e-6)
    res = evaluate(log, d)
    assert res["off_track"] and not res["finished"] and not res["clean"]
    assert res["completed"] is res["finished"] and res["lap_time_s"] is None
    assert res["boundary_violations"] >= 1


def test_goal_past_an_obstacle_finishes_and_stops_the_run(track):
    box = Opponent(OpponentSpec("box", s=60.0, e=5.0, length=1.0, width=1.0, kind="obstacle"),
                   track)
    from dartmpc.control.controllers.pure_pursuit import PurePursuit

    ctrl = PurePursuit(track, lambda s: np.full(np.shape(s), 15.0), RACE_CAR)
    log = _run(track, ctrl, goal=Goal("box", 20.0), opponents=[box])
    assert log.stop_reason == "goal"
    # progress 20 m past the box at s = 60 m, at ~15 m/s from s = 0: about 5.3 s
    assert 4.5 < log.sim_time < 6.5
    res = evaluate(log, derive(log, track, track, RACE_CAR.length, RACE_CAR.width, [box]))
    assert res["finished"] and not res["off_track"] and res["goal_time_s"] == log.sim_time
    assert res["clean"] == (res["boundary_violations"] == 0 and res["collisions"] == 0)


def test_time_limit_before_the_goal_is_not_finished(track):
    box = Opponent(OpponentSpec("box", s=500.0, e=5.0, kind="obstacle"), track)
    from dartmpc.control.controllers.pure_pursuit import PurePursuit

    ctrl = PurePursuit(track, lambda s: np.full(np.shape(s), 15.0), RACE_CAR)
    log = _run(track, ctrl, t_max=2.0, goal=Goal("box", 0.0), opponents=[box])
    res = evaluate(log, derive(log, track, track, RACE_CAR.length, RACE_CAR.width, [box]))
    assert log.stop_reason == "t_max" and not res["finished"] and not res["clean"]


@pytest.mark.parametrize("stop, viol, coll, finished, clean", [
    ("completed", 0, 0, True, True), ("goal", 0, 0, True, True), ("goal", 1, 0, True, False),
    ("completed", 0, 2, True, False), ("t_max", 0, 0, False, False),
    ("off track", 3, 0, False, False),
])
def test_outcome_fields(stop, viol, coll, finished, clean):
    out = outcome_fields(stop, stop == "off track", viol, coll)
    assert out == {"finished": finished, "off_track": stop == "off track", "clean": clean,
                   "completed": finished}


def test_scenario_goal_is_validated():
    ops = [{"name": "car", "s": 10.0}]
    sc = parse_scenario({"opponents": ops, "goal": {"past": "car", "distance": 5}},
                        name="x", source="t")
    assert sc.goal == Goal("car", 5.0)
    with pytest.raises(ScenarioError, match="no opponent named 'bus'"):
        parse_scenario({"opponents": ops, "goal": {"past": "bus"}}, name="x", source="t")
    with pytest.raises(ScenarioError, match="distance"):
        parse_scenario({"opponents": ops, "goal": {"past": "car", "distance": -1}},
                       name="x", source="t")
    with pytest.raises(ScenarioError, match="unknown key 'after'"):
        parse_scenario({"opponents": ops, "goal": {"past": "car", "after": 1}},
                       name="x", source="t")


def test_every_builtin_obstacle_scenario_has_a_goal():
    from dartmpc.sim.scenario import builtin_scenario_names, load_scenario

    for name in builtin_scenario_names():
        sc = load_scenario(name)
        assert (sc.goal is not None) == bool(sc.opponents), name
        if sc.goal:
            assert sc.goal.past in [o.name for o in sc.opponents]
