"""Scenario YAML: strict schema, built-ins, overrides."""

from __future__ import annotations

import pytest

from dartmpc.errors import ScenarioError
from dartmpc.sim.scenario import builtin_scenario_names, load_scenario


def _write(tmp_path, text, name="sc.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_builtin_lap():
    assert "lap" in builtin_scenario_names()
    sc = load_scenario("lap")
    assert sc.name == "lap" and sc.vehicle == "race-car" and sc.laps == 1
    assert sc.start.s == 0.0 and sc.start.e is None and sc.start.v is None
    assert sc.opponents == ()


def test_full_schema_with_opponents(tmp_path):
    p = _write(tmp_path, """
track: dart-short
compute_delay: const:0.02
actuation_delay: 0.03
seed: 4
measurement_noise: [0.01, 0.01, 0.001, 0, 0, 0, 0]
process_noise: {ax: 0.1, ay: 0.1, yaw: 0.01}
start: {s: 10.0, e: 0.5, v: 12}
controller_config: {ld_gain: 0.5}
opponents:
  - {name: lead, s: 80, v: 12, events: [{t: 3, accel: 8, v: 0}]}
  - {name: cone, kind: obstacle, s: 200, e: -1, length: 1, width: 1}
""")
    sc = load_scenario(p)
    assert sc.name == "sc" and sc.track == "dart-short" and sc.seed == 4
    assert sc.start.v == 12.0 and sc.start.e == 0.5
    assert sc.measurement_noise[2] == 0.001
    lead, cone = sc.opponents
    assert lead.events[0].t == 3.0 and lead.events[0].v == 0.0
    assert cone.kind == "obstacle" and cone.v == 0.0


@pytest.mark.parametrize("text, needle", [
    ("lapz: 2", "lapz"),
    ("laps: two", "laps"),
    ("laps: 1.5", "laps"),
    ("actuation_delay: -0.1", "actuation_delay"),
    ("start: {s: 0, speed: 3}", "speed"),
    ("opponents: [{s: 1, colour: red}]", "colour"),
    ("opponents: [{s: 1, events: [{t: 1, v: 0, jerk: 2}]}]", "jerk"),
    ("opponents: [{name: a}]", "'s'"),
    ("measurement_noise: [1, 2]", "measurement_noise"),
    ("compensation: partial", "compensation"),
    ("seed: true", "seed"),
    ("- 1\n- 2", "mapping"),
])
def test_schema_violations_name_the_problem(tmp_path, text, needle):
    with pytest.raises(ScenarioError, match=needle):
        load_scenario(_write(tmp_path, text))


def test_unknown_scenario_and_bad_yaml(tmp_path):
    with pytest.raises(ScenarioError, match="unknown scenario"):
        load_scenario("no-such-scenario")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(_write(tmp_path, "a: [1, 2"))


def test_overrides_are_validated_and_none_ignored():
    sc = load_scenario("lap").with_overrides({"seed": 3, "laps": None, "actuation_delay": 0.02})
    assert sc.seed == 3 and sc.laps == 1 and sc.actuation_delay == 0.02
    with pytest.raises(ScenarioError, match="actuation_delay"):
        load_scenario("lap").with_overrides({"actuation_delay": -1.0})
    with pytest.raises(ScenarioError, match="unknown key"):
        load_scenario("lap").with_overrides({"speed": 3})


def test_relative_trace_path_resolves_against_the_file(tmp_path):
    (tmp_path / "t.csv").write_text("0.01\n0.02\n")
    sc = load_scenario(_write(tmp_path, "compute_delay: trace:t.csv"))
    assert sc.compute_delay == f"trace:{tmp_path / 't.csv'}"


def test_true_and_assumed_actuation_fields():
    from dartmpc.sim.scenario import parse_scenario

    sc = parse_scenario({"actuation_delay": 0.08, "assumed_actuation_delay": 0.03,
                         "steering_lag": 20, "assumed_steering_lag": "auto",
                         "actuation_delay_schedule": [{"t": 5, "delay": 0.1}],
                         "actuation_estimator": {"method": "xcorr"}}, name="x", source="t")
    assert (sc.actuation_delay, sc.assumed_actuation_delay) == (0.08, 0.03)
    assert (sc.steering_lag, sc.assumed_steering_lag) == (20.0, "auto")
    assert sc.actuation_delay_schedule == ((5.0, 0.1),)
    assert sc.with_overrides({"assumed_actuation_delay": "auto"}).assumed_actuation_delay == "auto"
    assert sc.with_overrides({"assumed_actuation_delay": "0.05"}).assumed_actuation_delay == 0.05


@pytest.mark.parametrize("bad, fragment", [
    ({"assumed_actuation_delay": "soon"}, "number or 'auto'"),
    ({"assumed_actuation_delay": -0.1}, ">= 0"),
    ({"assumed_steering_lag": 0}, "> 0"),
    ({"steering_lag": "auto"}, "steering_lag"),
    ({"actuation_delay_schedule": [{"t": 1}]}, "needs 't' and 'delay'"),
    ({"actuation_delay_schedule": [{"t": 2, "delay": 0.1}, {"t": 1, "delay": 0.0}]},
     "time order"),
    ({"actuation_estimator": {"method": "magic"}}, "unknown"),
])
def test_bad_actuation_fields(bad, fragment):
    from dartmpc.errors import ScenarioError
    from dartmpc.sim.scenario import parse_scenario

    with pytest.raises(ScenarioError, match=fragment):
        parse_scenario(bad, name="x", source="t")
