"""dartmpc.sim — event-driven closed-loop simulation, opponents, metrics, scenarios, results.

Public entry points: :func:`run_scenario` (scenario -> result dict + files),
:func:`load_scenario`, :func:`simulate` (the clock itself), :class:`SimConfig`.
"""

from dartmpc.sim.run import run_scenario
from dartmpc.sim.scenario import Scenario, builtin_scenario_names, load_scenario
from dartmpc.sim.simulator import SimConfig, SimLog, simulate

__all__ = [
    "Scenario",
    "SimConfig",
    "SimLog",
    "builtin_scenario_names",
    "load_scenario",
    "run_scenario",
    "simulate",
]
