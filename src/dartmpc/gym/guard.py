"""``DelaySafetyGuard``: Plan B's delay-aware guard around any agent's actions.

Per step, with the agent's action ``a`` (normalised command) for the cycle's measurement,
the wrapper runs one cycle of :class:`~dartmpc.control.controllers.plan_b.PlanBController` with
:meth:`~dartmpc.control.controllers.plan_b.PlanBController.plan_with` and the proposal
:class:`HeldCommand` (``a`` held over the guard's horizon):

1. the bound t̂_c on the computation time from the delay estimator (INFLUENCE + adaptive
   conformal margin, updated with every step's t_c, which the env reports in ``info``);
2. the initial-state shift of the compensation mode (``none`` | ``computation`` | ``full``,
   and ``fixed``), predicted under the commands already sent;
3. the guard QP (lane CBFs, collision CBFs with the observed opponents, speed cap, actuator
   rate and lag) refining the held proposal, and its fallbacks; the held command is the
   agent's intent for now, so the QP tracks it with weights that decay along the horizon
   (:data:`HELD_TRACK_TIME`: a correction the agent asks for now is followed now, even where
   holding it over the whole horizon would cross the other boundary; ``docs/tuning.md``,
   "Plan B");
4. the refined, time-stamped plan goes to the env (``env.step(plan)``) in place of ``a``.

The agent needs no retraining and sees the env's own observations. A non-finite action
becomes the proposal "brake, steering held" (guarded like any other; counted as a fallback,
``agent_failed``). ``info["guard"]`` reports the cycle: ``status``, ``fallback``,
``agent_failed``, ``infeasible``, the proposed and the issued first command (rad, pedal).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import gymnasium
import numpy as np
from numpy.typing import NDArray

from dartmpc.errors import ConfigError
from dartmpc.gym.observation import action_to_command


class HeldCommand:
    """A Policy (features (n, 5) → commands (n, 2)) proposing one command [δ, p] throughout."""

    def __init__(self, u: NDArray) -> None:
        self.u = np.asarray(u, dtype=float).reshape(1, 2)

    def __call__(self, xi: NDArray) -> NDArray:
        return np.repeat(self.u, np.asarray(xi).reshape(-1, 5).shape[0], axis=0)


#: The wrapper's ``track_time`` (s, :class:`~dartmpc.control.learned.guard.GuardConfig`)
#: unless ``config`` sets one: the held command is tracked with weights decaying as
#: exp(−t / track_time) along the horizon (the guard's horizon, 1 s: e^−1 at its end); equal
#: weights follow the held command at the horizon's end as hard as now (docs/tuning.md,
#: "Plan B").
HELD_TRACK_TIME = 1.0
#: The wrapper's steering-rate weight unless ``config`` sets one: the guard's weight before
#: Plan B's went to 100 (docs/tuning.md, "Plan B at top speed"; the held-command agents were
#: not checked at the new weight, so the wrapper keeps its behaviour).
HELD_R_RATE = (10.0, 0.01)


class DelaySafetyGuard(gymnasium.Wrapper):
    """Wrap a :class:`~dartmpc.gym.env.DartEnv` (directly, or through wrappers that do not
    change actions or observations, e.g. those of ``gymnasium.make``).

    ``compensation``: the guard's mode (``full`` default); ``config``: the ``plan-b``
    settings of a scenario's ``controller_config`` (GuardConfig / PlanBConfig keys, ``grip``
    and ``brake_max`` of the speed profile the guard caps the speed with; ``track_time``
    defaults to :data:`HELD_TRACK_TIME`).
    """

    def __init__(self, env: gymnasium.Env, compensation: str = "full",
                 config: Mapping[str, Any] | None = None) -> None:
        super().__init__(env)
        from dartmpc.control.registry import make_controller
        from dartmpc.gym.env import DartEnv
        from dartmpc.sim.run import world_calibration

        base = env.unwrapped
        if not isinstance(base, DartEnv):
            raise ConfigError(f"DelaySafetyGuard wraps a dartmpc environment, got {base!r}")
        cfg = {"track_time": HELD_TRACK_TIME, "r_rate": HELD_R_RATE, **(config or {})}
        if "policy" in cfg:
            raise ConfigError("DelaySafetyGuard: the agent proposes the commands, no 'policy'")
        self.base = base

        def build():
            return make_controller(
                "plan-b", reference=base.reference, racing_line=base.racing_line,
                vehicle=base.vehicle, identified=world_calibration(base.world),
                compensation=compensation, compute_delay=base.scenario.compute_delay,
                actuation_delay=base.actuation_delay,
                config={**cfg, "policy": HeldCommand(np.zeros(2))})

        self._build = build
        self.controller = build()   # validates the settings now

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        # a fresh guard per episode: its QP's warm start and rollout guess would otherwise
        # carry over from the last episode (same seed, same rollout)
        self.controller = self._build()
        self.base.feedback_state = (self.controller.feedback_state
                                    if self.controller.solver.K is not None else None)
        obs, info = self.env.reset(seed=seed, options=options)
        self.controller.reset(self.base.run_seed)
        return obs, info

    def step(self, action: Any):
        obs_dm = self.base.cycle_observation
        if obs_dm is None:
            return self.env.step(action)   # the env says the episode is over
        a = np.asarray(action, dtype=float).reshape(-1)
        agent_failed = a.shape != (2,) or not np.all(np.isfinite(a))
        if agent_failed:
            # as the env alone: brake with the steering held (and count a fallback), but as
            # the guard's proposal, so the braking plan is guarded and is the one the guard's
            # delay prediction and bound estimator know was sent
            u = np.array([float(np.nan_to_num(obs_dm.state[6])), -1.0])
        else:
            u = np.array(action_to_command(a, self.base.delta_max))
        plan = self.controller.plan_with(obs_dm, HeldCommand(u))
        bound = float(self.controller.compute_bound())
        extra = {"compute_bound": bound}
        if agent_failed:
            extra.update(fallback=True, agent_failed=True)
        plan = replace(plan, info={**plan.info, **extra})
        obs, reward, terminated, truncated, info = self.env.step(plan)
        self.controller.observe_compute_time(info["t_c"])
        pi = plan.info
        info["guard"] = {"status": str(pi.get("status")), "fallback": bool(pi.get("fallback")),
                         "agent_failed": agent_failed,
                         "infeasible": bool(pi.get("infeasible")),
                         "proposed": (float(u[0]), float(u[1])),
                         "issued": (float(plan.u[0, 0]), float(plan.u[0, 1]))}
        return obs, reward, terminated, truncated, info
