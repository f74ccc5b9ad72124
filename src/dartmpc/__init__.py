"""dartmpc — Delay-Aware Robust Tube MPC.

Delay-aware safe control for autonomous cars and race cars: online computation-delay bounds
(INFLUENCE), initial-state shifting, robust tube MPC with control barrier functions (Plan A),
and a delay-aware safety guard around any learned policy (Plan B).
"""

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

__all__ = [
    "ConfigError",
    "DartError",
    "PolicyError",
    "ScenarioError",
    "SolverError",
    "TraceError",
    "TrackError",
    "__version__",
]
