"""result.json's strategy counters (``recovery_cycles``, ``collision_brake_cycles``) have one
source: the solve strategy's running counts in the cycles' ``info``."""

from __future__ import annotations

from dartmpc.sim.results import strategy_count


def test_the_last_reporting_cycle_gives_the_count_and_absent_counts_are_zero():
    infos = [{"collision_brake": True, "collision_brake_cycles": 1},
             {"collision_brake": True, "collision_brake_cycles": 2},
             {"fallback": True, "collision_brake_cycles": 2},   # the ladder's cycle keeps it
             {"status": "no counters"}]                          # e.g. a stop without a plan
    assert strategy_count(infos, "collision_brake_cycles") == 2
    assert strategy_count(infos, "recovery_cycles") == 0       # plan-a, pure pursuit: none
    assert strategy_count([], "collision_brake_cycles") == 0
