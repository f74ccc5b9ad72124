"""dartmpc — Delay-Aware Robust Tube MPC.

Delay-aware safe control for autonomous cars and race cars: online computation-delay bounds
(INFLUENCE), initial-state shifting, robust tube MPC with control barrier functions (Plan A),
and a delay-aware safety guard around any learned policy (Plan B).

Python API (README, "Python API"): :func:`make_controller` builds a controller as the CLI
does; :class:`ControllerRuntime` runs it in your loop (``replan`` for the high-level cycle,
``command`` for the low-level loop); :class:`Simulation` / :func:`simulate` /
:func:`run_scenario` run it in dartmpc's simulator. The names load lazily (``import dartmpc``
stays cheap).
"""

from importlib import import_module
from typing import Any

from dartmpc.errors import (
    ConfigError,
    DartError,
    PolicyError,
    ScenarioError,
    SolverError,
    TraceError,
    TrackError,
)

__version__ = "0.1.0"

_LAZY = {
    "Controller": "dartmpc.control.base",
    "ControllerRuntime": "dartmpc.runtime.controller",
    "Cycle": "dartmpc.runtime.cycle",
    "Observation": "dartmpc.control.base",
    "OpponentObs": "dartmpc.control.base",
    "Plan": "dartmpc.control.base",
    "SimConfig": "dartmpc.sim.simulator",
    "SimLog": "dartmpc.sim.simulator",
    "Simulation": "dartmpc.sim.simulator",
    "compute_racing_line": "dartmpc.planning.raceline",
    "load_track": "dartmpc.track",
    "make_controller": "dartmpc.runtime.build",
    "parse_compute_delay": "dartmpc.delay",
    "plan_racing_line": "dartmpc.runtime.build",
    "run_scenario": "dartmpc.sim.run",
    "simulate": "dartmpc.sim.simulator",
    "start_state": "dartmpc.sim.run",
}

__all__ = [
    "ConfigError",
    "Controller",
    "ControllerRuntime",
    "Cycle",
    "DartError",
    "Observation",
    "OpponentObs",
    "Plan",
    "PolicyError",
    "ScenarioError",
    "SimConfig",
    "SimLog",
    "Simulation",
    "SolverError",
    "TraceError",
    "TrackError",
    "__version__",
    "compute_racing_line",
    "load_track",
    "make_controller",
    "parse_compute_delay",
    "plan_racing_line",
    "run_scenario",
    "simulate",
    "start_state",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'dartmpc' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
