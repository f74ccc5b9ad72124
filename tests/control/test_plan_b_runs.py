"""Plan B closed loops with the shipped policy at the paper's delays (issue bars): the guarded
policy overtakes in the turn without touching the opponent and laps without leaving the track.

The quick test covers the part of ``overtake-turn`` where an unguarded or badly trained policy
fails: the ego starts 18 % above the policy's speed profile, 70 m behind the opponent, and
must brake onto the profile before the corner (the policy shipped before the over-speed
demonstrations slid into the opponent at t = 3.2 s).
"""

from __future__ import annotations

import pytest

from dartmpc.sim.run import run_scenario

PAPER = {"compute_delay": "paper", "actuation_delay": 0.03, "seed": 0}


def _run(scenario: str, **over):
    return run_scenario(scenario, overrides={**PAPER, **over}, progress=False)


def test_guarded_policy_brakes_before_the_turn_and_keeps_clear_of_the_opponent():
    r = _run("overtake-turn", controller="plan-b", compensation="full", t_max=5.0)
    assert r["collisions"] == 0 and r["boundary_violations"] == 0
    assert r["min_gap_m"] > 0.5
    assert r["fallback_cycles"] == 0
    # the guard's QPs where passing is barely feasible (a collision row of step 1 active):
    # 640 OSQP iterations at most, 6700 with the top-speed steering-rate weight at 25 m/s
    # (docs/tuning.md, "Plan B at top speed"); iteration counts are deterministic
    assert r["solver_iterations"]["max"] <= 1500


@pytest.mark.slow
def test_guarded_policy_overtake_turn_whole_scenario():
    r = _run("overtake-turn", controller="plan-b", compensation="full")
    assert r["collisions"] == 0 and r["boundary_violations"] == 0 and r["min_gap_m"] > 0.5


@pytest.mark.slow
def test_guarded_policy_laps_the_default_circuit_and_the_unguarded_policy_does_not():
    full = _run("lap", controller="plan-b", compensation="full")
    assert full["completed"] and full["boundary_violations"] == 0
    alone = _run("lap", controller="le-only", compensation="none")
    assert alone["boundary_violations"] > 0


def _ims(shared_data):
    return str(shared_data / "racetrack-database" / "tracks" / "IMS.csv")


def test_guarded_policy_does_not_weave_into_a_spin_at_top_speed_with_short_cycles(shared_data):
    """IMS's straight at 64-74 m/s with cycles of 15 ms (issue 19 item 3): with the guard's
    old steering-rate weight (10) the policy's ~2 Hz yaw weave grew into a spin here (78
    infeasible / 56 fallback cycles in these 10 s; the measured run left the track at
    s = 2083 m); docs/tuning.md, "Plan B at top speed"."""
    r = _run("lap", track=_ims(shared_data), controller="plan-b", compensation="full",
             compute_delay="const:0.015", start={"s": 1500.0, "v": 64.0}, t_max=10.0)
    assert r["boundary_violations"] == 0
    assert r["fallback_cycles"] == 0 and r["infeasible_cycles"] == 0


@pytest.mark.slow
def test_guarded_policy_laps_ims_on_the_measured_runs_delay_trace(shared_data):
    """The measured campaign's IMS run replayed from its own delay trace (3479 cycles, mostly
    11-23 ms): it left the track at t = 35.7 s before the fix."""
    from pathlib import Path

    trace = Path(__file__).resolve().parents[2] / "docs/results/ims-plan-b-measured-tc.csv"
    r = _run("lap", track=_ims(shared_data), controller="plan-b", compensation="full",
             compute_delay=f"trace:{trace}")
    assert r["completed"] and r["boundary_violations"] == 0 and r["fallback_cycles"] == 0
