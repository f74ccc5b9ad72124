"""A controller's settings are validated before the long work of a run or a campaign
(racing line, calibration): :func:`dartmpc.control.registry.check_settings`."""

from __future__ import annotations

import pytest

from dartmpc.control.registry import CONTROLLERS, SETTINGS_CHECKS, check_settings
from dartmpc.errors import ConfigError
from dartmpc.sim.scenario import builtin_scenario_names, load_scenario


def test_every_controller_has_a_settings_check():
    assert set(SETTINGS_CHECKS) == set(CONTROLLERS)


@pytest.mark.parametrize("name", builtin_scenario_names())
def test_builtin_scenarios_settings_pass_for_their_controller(name):
    sc = load_scenario(name)
    check_settings(sc.controller, sc.controller_config, sc.compute_delay)


@pytest.mark.parametrize("controller, config", [
    ("plan-a", {"e1_offset": -1.75, "obstacles": {"planner": {}}}),
    ("plan-a", {"mpc": {"N": 20}, "tube": False, "obstacles": False}),
    ("plan-b", {"grip": 0.9, "brake_max": 0.8, "policy": "x.onnx", "N": 20}),
    ("plan-b", {"guard": {"N": 20}}),
    ("le-only", {"hold_s": 0.3, "grip": 0.9}),
    ("pure-pursuit", {"grip": 0.9}),
])
def test_good_settings_pass(controller, config):
    check_settings(controller, config, "measured")
    check_settings(controller, config, "paper")


@pytest.mark.parametrize("controller, config, needle", [
    ("plan-b", {"e1_offset": -1.75}, "e1_offset"),        # Plan A's setting (issue 19 bug)
    ("plan-b", {"grip": 1.5}, "grip"),
    ("plan-b", {"grip": "high"}, "grip"),
    ("plan-b", {"mpc": {"N": 20}}, "mpc"),
    ("plan-a", {"e1_offset": "left"}, "e1_offset"),
    ("plan-a", {"nope": 1}, "nope"),
    ("plan-a", {"obstacles": {"planner": 3}}, "planner"),
    ("plan-a", {"obstacles": {"bogus": 1}}, "bogus"),
    ("plan-a", {"tube": "yes"}, "tube"),
    ("le-only", {"hold_s": -1.0}, "hold_s"),
    ("le-only", {"N": 20}, "N"),
    ("pure-pursuit", {"e1_offset": 1.0}, "e1_offset"),
    ("no-such", {}, "no-such"),
])
def test_bad_settings_raise_config_error_naming_them(controller, config, needle):
    with pytest.raises(ConfigError, match=needle):
        check_settings(controller, config, "paper")


def test_factories_reject_what_the_check_rejects():
    """The check is the factories' own parsing: Plan B's factory refuses Plan A's offset."""
    from dartmpc.control.controllers.plan_b import plan_b_settings

    with pytest.raises(ConfigError, match="e1_offset"):
        plan_b_settings({"e1_offset": 1.0})
    _, limits, cfg = plan_b_settings({"grip": 0.9}, "measured")
    assert limits[0] == 0.9 and cfg.cycle_budget is not None
