"""Delay compensation: the initial-state shift and the plan time stamps of each mode.

A high-level cycle starts at time ``t`` with the measured controller state ``x(t)``. Its plan
becomes available at ``t + t_c`` (unknown in advance; bounded by the estimator's ``t̂_c``), and a
command issued by the low-level loop at ``τ`` acts on the plant at ``τ + t_a``. The modes
(DESIGN.md, "Compensation modes"):

========== ========================= ======================= ===================== ==========
mode       optimise from             ū_0 issued at           x̄_0 is the state at   actuator
========== ========================= ======================= ===================== ==========
none       x(t)                      arrival (t + t_c)       arrival               no model
fixed      x̂(t + t_h)                t + t_h (wait)          t + t_h               no model
computation x̂(t + t̂_c)              t + t̂_c                t + t̂_c              no model
full       x̂(t + t̂_c + t_a)        t + t̂_c                t + t̂_c + t_a        lag state
========== ========================= ======================= ===================== ==========

``x̂(t + d)`` is predicted by integrating the controller's own nonlinear model from ``x(t)``
under the commands already in the buffer — the plant receives at ``τ`` the command issued at
``τ − t_a`` — including a fractional last step (paper, "Delay-aware robust tube MPC"). "No
model" of the actuator means the model's steering lag is replaced by a fast one
(:data:`FAST_K_DELTA`), i.e. the controller assumes the steering follows its command at once.
In ``fixed`` mode (Su et al. 2013) the high-level cycle runs on the fixed period ``t_h``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from dartmpc.control.base import Plan
from dartmpc.control.model import NX, ControllerParams, KappaSpec, rollout
from dartmpc.errors import ConfigError

MODES: tuple[str, ...] = ("none", "fixed", "computation", "full")

#: Steering bandwidth (1/s) of the controller model when the actuator lag is not modelled.
FAST_K_DELTA = 100.0


def model_params_for(mode: str, identified: ControllerParams) -> ControllerParams:
    """The controller-model parameters a mode uses (the lag only in ``full``)."""
    check_mode(mode)
    return identified if mode == "full" else replace(identified, K_delta=FAST_K_DELTA)


def check_mode(mode: str) -> str:
    """Return ``mode`` or raise ConfigError naming the valid modes."""
    if mode not in MODES:
        raise ConfigError(f"unknown compensation mode {mode!r} (use one of {', '.join(MODES)})")
    return mode


class CommandHistory:
    """The nominal commands this controller has sent, as the low-level buffer executes them.

    The selection rule equals the simulator's buffer: at ``τ`` the newest plan that has arrived
    (``arrival ≤ τ``) and whose ``t_start ≤ τ`` is used; ``u[k]`` holds on
    ``[t_start + k dt, t_start + (k + 1) dt)``, and the last command is held beyond the end.
    """

    def __init__(self, keep: int = 8) -> None:
        self._plans: list[tuple[float, Plan]] = []  # (arrival time, plan), in send order
        self._keep = keep

    def clear(self) -> None:
        self._plans.clear()

    def push(self, plan: Plan, arrival: float) -> None:
        """Record a plan expected to reach the buffer at ``arrival`` (s)."""
        if plan.info.get("start_on_arrival"):
            plan = replace(plan, t_start=arrival)
        self._plans.append((arrival, plan))
        del self._plans[: -self._keep]

    def set_arrival(self, arrival: float) -> None:
        """Correct the arrival time of the newest plan (once its t_c is known)."""
        if self._plans:
            _, plan = self._plans[-1]
            if plan.info.get("start_on_arrival"):
                plan = replace(plan, t_start=arrival)
            self._plans[-1] = (arrival, plan)

    def command_at(self, tau: float) -> NDArray | None:
        """Nominal command [δ, p] in force at time ``tau`` or None if the buffer is empty."""
        for arrival, plan in reversed(self._plans):
            if arrival <= tau + 1e-12 and plan.t_start <= tau + 1e-12:
                k = int(math.floor((tau - plan.t_start) / plan.dt + 1e-9))
                return plan.u[min(max(k, 0), len(plan.u) - 1)]
        return None


@dataclass(frozen=True)
class Shift:
    """Result of :meth:`DelayCompensation.shift`."""

    x_init: NDArray      # controller state the optimisation starts from
    t_start: float | None  # when ū_0 is issued (None: when the plan arrives)
    t_x0: float | None   # time at which the plant should be in x̄_0 (None: on arrival)
    horizon: float       # the shift d (s): x_init = x̂(t + d)


class DelayCompensation:
    """Initial-state shift and time stamps for one mode (see the module docstring).

    ``t_a``: actuation processing delay the controller assumes (s); ``t_h``: the fixed mode's
    period (s); ``model``: the controller-model parameters used for the prediction.
    """

    def __init__(self, mode: str, *, t_a: float, t_h: float, model: ControllerParams,
                 step: float = 0.01) -> None:
        self.mode = check_mode(mode)
        if t_a < 0 or t_h <= 0:
            raise ConfigError(f"delays must be t_a >= 0 and t_h > 0 (got t_a={t_a}, t_h={t_h})")
        self.t_a, self.t_h, self.model, self.step = float(t_a), float(t_h), model, step
        self.history = CommandHistory()

    @property
    def cycle_period(self) -> float | None:
        """Fixed high-level period (fixed mode) or None (next cycle when the previous ends)."""
        return self.t_h if self.mode == "fixed" else None

    def shift(self, t: float, x_meas: NDArray, bound_c: float, kappa: KappaSpec,
              u_hold: NDArray) -> Shift:
        """Predicted initial state and time stamps for a cycle starting at ``t``.

        ``bound_c``: the computation-time bound t̂_c in use (s); ``kappa``: curvature of the
        reference as a callable κ(s) (or constant); ``u_hold``: command assumed where the
        buffer has none (e.g. the current steering and zero pedal at start-up).
        """
        if self.mode == "none":
            return Shift(np.asarray(x_meas, dtype=float), None, None, 0.0)
        if self.mode == "fixed":
            d, t_start, lag = self.t_h, t + self.t_h, 0.0
        elif self.mode == "computation":
            d, t_start, lag = bound_c, t + bound_c, 0.0
        else:
            d, t_start, lag = bound_c + self.t_a, t + bound_c, self.t_a
        x_init = self.predict(t, x_meas, d, kappa, u_hold, lag)
        return Shift(x_init, t_start, t + d, d)

    def predict(self, t: float, x: NDArray, d: float, kappa: KappaSpec, u_hold: NDArray,
                lag: float | None = None) -> NDArray:
        """Controller state at ``t + d`` under the buffered commands (plant sees ``τ − lag``)."""
        lag = self.t_a if lag is None else lag
        if d <= 0:
            return np.asarray(x, dtype=float).reshape(NX)
        n = max(1, math.ceil(d / self.step - 1e-9))
        times = t + self.step * np.arange(n) - lag
        u_seq = np.array([_or(self.history.command_at(float(tau)), u_hold) for tau in times])
        X = rollout(x, u_seq, kappa, self.model, self.step, duration=d)
        return X[-1]


def _or(u: NDArray | None, default: NDArray) -> NDArray:
    return default if u is None else u
