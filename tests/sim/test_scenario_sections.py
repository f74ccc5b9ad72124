"""Nested controller settings in scenario YAML (``mpc:``, ``guard:``, ``obstacles:``): merged
into the flat settings the factories read, old flat keys still working, unknown keys rejected
(at load time, and by the CLI with exit 2 and one line)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from dartmpc.control.registry import controller_settings, make_controller
from dartmpc.errors import ConfigError, ScenarioError
from dartmpc.sim.scenario import load_scenario


def _write(tmp_path, text, name="sc.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_nested_sections_merge_into_the_flat_settings_and_flat_keys_still_work(tmp_path):
    nested = load_scenario(_write(tmp_path, """
controller: plan-a
controller_config:
  speed_scale: 0.8
  mpc: {N: 12, dt: 0.04}
  obstacles: {range_ahead: 50.0}
"""))
    flat = {"speed_scale": 0.8, "N": 12, "dt": 0.04, "obstacles": {"range_ahead": 50.0}}
    assert controller_settings("plan-a", nested.controller_config) == flat
    assert controller_settings("plan-a", flat) == flat              # the old form, unchanged
    guard = controller_settings("plan-b", {"guard": {"N": 8}, "grip": 0.5})
    assert guard == {"N": 8, "grip": 0.5}


def test_plan_a_built_from_nested_and_flat_settings_is_configured_alike():
    """Through the factory: the nested ``mpc`` section reaches PlanAConfig.mpc as the flat
    keys do (a plain identification, no tube)."""
    from dartmpc.planning.raceline import compute_racing_line
    from dartmpc.track import load_track
    from dartmpc.vehicle import RACE_CAR

    line = compute_racing_line(load_track("dart-short"), vehicle=RACE_CAR)
    ident = {"m": RACE_CAR.m, "Iz": RACE_CAR.Iz, "lf": RACE_CAR.lf, "lr": RACE_CAR.lr,
             "Cf": 80e3, "Cr": 90e3, "K_delta": 10.0, "K_p": 5.0, "K_f": 0.1,
             "delta_max": RACE_CAR.delta_max, "delta_rate_max": RACE_CAR.delta_rate_max,
             "width": RACE_CAR.width, "length": RACE_CAR.length}
    built = []
    for cfg in ({"tube": False, "obstacles": False, "mpc": {"N": 12}},
                {"tube": False, "obstacles": False, "N": 12}):
        ctrl = make_controller("plan-a", reference=line.as_reference(), racing_line=line,
                               vehicle=RACE_CAR, identified=ident, compensation="full",
                               compute_delay="paper", actuation_delay=0.03, config=cfg)
        built.append(ctrl.solver.cfg)
    assert built[0] == built[1] and built[0].mpc.N == 12


def test_bad_sections_are_rejected_naming_the_key(tmp_path):
    with pytest.raises(ScenarioError, match="unknown mpc setting 'horizon'"):
        load_scenario(_write(tmp_path, "controller_config: {mpc: {horizon: 10}}"))
    with pytest.raises(ScenarioError, match="'guard' must be a mapping"):
        load_scenario(_write(tmp_path, "controller_config: {guard: 3}"))
    with pytest.raises(ConfigError, match="plan-a has no 'guard' settings"):
        controller_settings("plan-a", {"guard": {"N": 8}})
    with pytest.raises(ConfigError, match=r"\['N'\] given both"):
        controller_settings("plan-a", {"N": 10, "mpc": {"N": 12}})
    assert controller_settings("plan-a", {"obstacles": False}) == {"obstacles": False}


def test_cli_rejects_an_unknown_section_key_with_exit_2_and_one_line(tmp_path):
    f = _write(tmp_path, "controller: plan-a\ncontroller_config:\n  mpc: {N: 10, horizon: 3}\n")
    proc = subprocess.run([sys.executable, "-m", "dartmpc.cli", "run", str(f), "--json"],
                          check=False, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "unknown mpc setting 'horizon'" in lines[0], proc.stderr
