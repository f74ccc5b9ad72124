"""The paper's three obstacle scenarios with Plan A at the paper's delays (fixed seed).

Quick tier: shortened variants (start closer to the event, shorter t_max, no tube) that still
contain the avoidance manoeuvre; slow tier: the shipped scenarios as they are, `full` mode.
"""

from __future__ import annotations

import json

import pytest

from dartmpc.sim.run import run_scenario
from dartmpc.sim.scenario import load_scenario

PAPER = {"compute_delay": "paper", "actuation_delay": 0.03, "seed": 0}
NAMES = ("static-obstacle", "sudden-braking", "overtake-turn")

QUICK = {
    "static-obstacle": {"start": {"s": 210.0, "e": -1.75, "v": 12.0}, "t_max": 7.0},
    "sudden-braking": {"t_max": 6.0},
    "overtake-turn": {"t_max": 7.0},
}


def _quick(name: str):
    sc = load_scenario(name)
    cc = {**sc.controller_config, "tube": False}
    return sc.with_overrides({**PAPER, **QUICK[name], "compensation": "full",
                              "controller_config": cc})


def test_scenarios_are_shipped_and_strict():
    for name in NAMES:
        sc = load_scenario(name)
        assert sc.controller == "plan-a" and sc.opponents
    sb = load_scenario("sudden-braking").opponents[0]
    assert sb.events[0].t == 2.0 and sb.events[0].v == 0.0
    sc = load_scenario("sudden-braking")
    assert 20.0 <= sb.s - sc.start.s <= 30.0 and abs(sb.v - sc.start.v) <= 0.2 * sc.start.v
    ot = load_scenario("overtake-turn")
    assert 40.0 <= ot.opponents[0].s - ot.start.s <= 80.0
    assert 13.0 <= sb.events[0].accel <= 14.5          # about mu g of the race car
    so = load_scenario("static-obstacle")
    assert so.track == "dart-road" and so.vehicle == "passenger-car"
    assert so.opponents[0].kind == "obstacle" and so.opponents[0].e == -1.75


@pytest.mark.parametrize("name", NAMES)
def test_quick_variant_is_safe_with_full_compensation(name, tmp_path):
    res = run_scenario(_quick(name), out_dir=tmp_path, progress=False)
    assert res["collisions"] == 0, res["min_gap_m"]
    assert res["boundary_violations"] == 0, res["max_violation_m"]
    assert res["min_gap_m"] > 0.0
    files = json.loads((tmp_path / "result.json").read_text())["files"]
    assert any(f.endswith("scene.png") for f in files)
    assert (tmp_path / "scene.png").stat().st_size > 0
    if name == "static-obstacle":   # regions are built while only static opponents are near
        assert (tmp_path / "region.png").stat().st_size > 0


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_full_scenario_is_safe_with_full_compensation(name, tmp_path):
    res = run_scenario(name, {**PAPER, "compensation": "full"}, out_dir=tmp_path,
                       progress=False)
    assert res["collisions"] == 0, res["min_gap_m"]
    assert res["boundary_violations"] == 0, res["max_violation_m"]
    if name == "overtake-turn":   # was 101: each fallback's stale plan the next linearisation
        assert res["fallback_cycles"] <= 5, res["fallback_cycles"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", (1, 2, 3))
@pytest.mark.parametrize("name", ("sudden-braking", "overtake-turn"))
def test_racing_scenarios_are_safe_on_other_delay_samples(name, seed):
    """Seeds 1-3 (other computation-delay samples): 5 of these 6 runs left the road while
    each fallback's stale plan was the next linearisation point and the cautious brake share
    was 0.7 (braking while swerving at 37 m/s spun the race car)."""
    res = run_scenario(name, {**PAPER, "seed": seed, "compensation": "full"}, progress=False)
    assert res["collisions"] == 0, res["min_gap_m"]
    assert res["boundary_violations"] == 0, res["max_violation_m"]
    assert res["fallback_cycles"] <= 5, res["fallback_cycles"]


@pytest.mark.slow
@pytest.mark.parametrize("mode", ("none", "fixed", "computation", "full"))
def test_static_obstacle_is_safe_with_the_builtin_region_backend(mode, tmp_path):
    """The core install's region backend (no pydrake): was 1 boundary violation of 3.4-4.0 m
    in modes computation / full (a region excluding the ego, see convex_region's contain_se)."""
    sc = load_scenario("static-obstacle")
    cc = {**sc.controller_config,
          "obstacles": {**(sc.controller_config.get("obstacles") or {}), "backend": "halfplane"}}
    res = run_scenario(sc.with_overrides({**PAPER, "compensation": mode,
                                          "controller_config": cc}),
                       out_dir=tmp_path, progress=False)
    assert res["collisions"] == 0, res["min_gap_m"]
    assert res["boundary_violations"] == 0, res["max_violation_m"]
    assert res["max_abs_e1_m"] < 2.5
