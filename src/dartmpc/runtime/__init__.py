"""dartmpc.runtime — plan execution, shared by the simulator, the delay-compensation
predictor and the public :class:`ControllerRuntime`.

- :mod:`~dartmpc.runtime.buffer`: the time-stamped plan buffer (selection, late plans,
  re-stamping of ``start_on_arrival`` plans, nominal-state interpolation; one tolerance);
- :mod:`~dartmpc.runtime.law`: the low-level law ``u = ū + K (x − x̄)`` with clipping and
  underrun braking (:func:`issue`, the stateful :class:`LowLevelLoop`);
- :mod:`~dartmpc.runtime.cycle`: one high-level cycle and its delay bookkeeping.
"""

from dartmpc.runtime.buffer import TIME_EPS, BufferedPlan, PlanBuffer, nominal_state
from dartmpc.runtime.cycle import Cycle, run_cycle
from dartmpc.runtime.law import UNDERRUN_BRAKE, LowLevelLoop, issue

__all__ = [
    "TIME_EPS",
    "UNDERRUN_BRAKE",
    "BufferedPlan",
    "Cycle",
    "LowLevelLoop",
    "PlanBuffer",
    "issue",
    "nominal_state",
    "run_cycle",
]
