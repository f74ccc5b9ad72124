"""Long-run soak: 20 laps of Plan A (> 30 000 high-level cycles) with finite delay bounds."""

from __future__ import annotations

import math

import pytest

from dartmpc.sim.run import run_scenario


@pytest.mark.slow
def test_twenty_laps_end_with_finite_bounds_and_the_coverage_target():
    """``dartmpc run lap --track dart-short --controller plan-a --compensation full
    --compute-delay normal:0.02,0.005 --laps 20``: about 38 000 cycles (one per ~20 ms over
    ~760 s); the estimator stays valid with a finite bound, the bound covers >= 95 % of the
    cycles and the laps stay clean."""
    res = run_scenario("lap", {"track": "dart-short", "controller": "plan-a",
                               "compensation": "full", "compute_delay": "normal:0.02,0.005",
                               "actuation_delay": 0.03, "laps": 20}, progress=False)
    assert res["counters"]["cycles"] >= 30_000
    assert res["completed"] and len(res["lap_times_s"]) == 20
    assert res["estimator"]["status"] == "valid" and math.isfinite(res["estimator"]["bound_s"])
    assert res["delay_bound"]["coverage"] >= 0.95
    assert res["boundary_violations"] == 0
