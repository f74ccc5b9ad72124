"""A plant that blows up ends the run cleanly: stop reason, partial log, result.json."""

import json

import numpy as np

from dartmpc.vehicle import RACE_CAR, Plant


class Exploding(Plant):
    """The race car until t_blow, then NaN."""

    def __init__(self, t_blow: float) -> None:
        super().__init__(RACE_CAR)
        self.t, self.t_blow = 0.0, t_blow

    def reset(self, state):
        self.t = 0.0
        return super().reset(state)

    def advance(self, state, u, duration):
        self.t += duration
        out = super().advance(state, u, duration)
        return np.full(7, np.nan) if self.t > self.t_blow else out


def test_non_finite_plant_state_stops_the_run_with_its_partial_log(tmp_path, monkeypatch):
    from dartmpc import plants
    from dartmpc.sim.run import run_scenario

    monkeypatch.setattr(plants, "make_plant", lambda *a, **k: Exploding(1.5))
    res = run_scenario("lap", {"track": "dart-short", "controller": "pure-pursuit"},
                       out_dir=tmp_path, progress=False)
    assert res["stop_reason"] == "non-finite state" and not res["completed"]
    assert 1.4 < res["sim_time_s"] < 1.6
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved["stop_reason"] == "non-finite state"
    rows = (tmp_path / "trajectory.csv").read_text().splitlines()[1:]
    assert 140 <= len(rows) <= 151 and "nan" not in "".join(rows).lower()
