"""The paper's racing comparison (Table I): full compensation vs none at the paper's delays.

Quick tier: the first 10 s of the default circuit (a straight, the first braking zone and
corner); slow tier: the whole lap.
"""

from __future__ import annotations

import pytest

from dartmpc.sim.run import run_scenario

PAPER = {"controller": "plan-a", "compute_delay": "paper", "actuation_delay": 0.03, "seed": 0}


def _run(mode: str, **extra) -> dict:
    return run_scenario("lap", PAPER | {"compensation": mode} | extra, progress=False)


def test_full_compensation_is_safe_and_none_is_worse_on_a_section():
    full = _run("full", t_max=10.0)
    none = _run("none", t_max=10.0)
    assert full["boundary_violations"] == 0
    assert full["max_abs_e1_m"] < 0.5
    assert full["delay_bound"]["coverage"] >= 0.9
    assert (none["boundary_violations"] > 0
            or none["max_abs_e1_m"] > 2 * full["max_abs_e1_m"])


@pytest.mark.slow
def test_full_compensation_completes_the_lap_without_violations():
    full = _run("full")
    assert full["completed"] and full["boundary_violations"] == 0
    none = _run("none")
    assert (not none["completed"]) or none["boundary_violations"] > 0 or (
        none["lap_time_s"] > full["lap_time_s"])
