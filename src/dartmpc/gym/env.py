"""``DartEnv``: one dartmpc scenario as a Gymnasium environment (see :mod:`dartmpc.gym`).

One ``step`` is one high-level cycle of :class:`dartmpc.sim.simulator.Simulation`: the
agent's action becomes a plan of one command held from its arrival, the simulator samples
its computation time t_c from the env's compute-delay source, the command enters the
low-level loop's buffer at t + t_c, reaches the plant t_a later through the actuation FIFO,
acts through the plant's steering lag, and the step returns the observation of the next
cycle start (t + max(t_c, one tick)).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from dartmpc.control.base import Observation, Plan
from dartmpc.errors import ConfigError
from dartmpc.gym.observation import OBS_HIGH, OBS_LOW, ObservationBuilder, action_to_command
from dartmpc.sim.geometry import box_corners, box_distance
from dartmpc.sim.metrics import boundary_excursion, ego_corners

#: The env's delays unless overridden: the paper's computation-delay model and t_a = 30 ms.
DEFAULT_DELAYS = {"compute_delay": "paper", "actuation_delay": 0.03}


@dataclass(frozen=True)
class RewardConfig:
    """Reward weights: ``progress`` per metre of centre-line progress, ``outside`` per second
    with a footprint corner outside the track, ``collision`` per second of footprint overlap
    with an opponent, ``crash`` once when the episode ends off track (CoG beyond the
    simulator's abort distance), with a non-finite state or in a collision."""

    progress: float = 1.0
    outside: float = 100.0
    collision: float = 100.0
    crash: float = 100.0


class DartEnv(gymnasium.Env):
    """A dartmpc scenario (built-in name or YAML path) as an environment.

    ``overrides``: top-level scenario fields (``track``, ``compute_delay``,
    ``actuation_delay``, ``t_max``, ``laps``, ``measurement_noise``, ...; validated like the
    YAML, unknown keys raise :class:`~dartmpc.errors.ScenarioError`), on top of
    :data:`DEFAULT_DELAYS`. ``hold_s`` (s): how long one action stays valid if no newer one
    arrives (then the low-level loop brakes). ``terminate_on_collision``: end the episode at
    the first footprint overlap.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, scenario: str = "lap", *, hold_s: float = 0.5,
                 terminate_on_collision: bool = True, reward: RewardConfig | None = None,
                 **overrides: Any) -> None:
        from dartmpc.sim.scenario import load_scenario

        if not (math.isfinite(hold_s) and hold_s > 0):
            raise ConfigError(f"hold_s must be > 0, got {hold_s!r}")
        sc = load_scenario(scenario).with_overrides({**DEFAULT_DELAYS, **overrides})
        self.scenario = dataclasses.replace(sc, controller="le-only")
        self.world = _world(self.scenario)
        w = self.world
        self.track, self.reference, self.racing_line = w.track, w.reference, w.racing_line
        self.vehicle = w.vehicle
        self.delta_max = float(self.vehicle.delta_max)
        self.actuation_delay = float(self.scenario.actuation_delay)
        self.hold_s = float(hold_s)
        self.terminate_on_collision = bool(terminate_on_collision)
        self.reward_cfg = reward or RewardConfig()
        from dartmpc.control.controllers.plan_b import policy_speed_profile

        self.speed_at = policy_speed_profile(self.racing_line, self.vehicle)
        self._builder = ObservationBuilder(self.reference, self.track, self.speed_at,
                                           self.delta_max)
        self.observation_space = spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        #: Tube-feedback state of plans carrying K (set by a wrapper that sends such plans).
        self.feedback_state = None
        self._sim = None
        self._obs: Observation | None = None

    # --- gymnasium API --------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``seed`` is the run's seed (the CLI's ``--seed``); without it a
        seed is drawn from the env's generator (seeded by the first seeded reset)."""
        super().reset(seed=seed)
        run_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        self._sim = self.world.simulation(run_seed, feedback_state=self.feedback_state)
        self._obs = self._sim.next_cycle()
        self._t_c = 0.0
        self._n_ticks = 0
        self._progress_s: float | None = None
        self.run_seed = run_seed
        self._returned = time.perf_counter()
        return self._observe(), {"t": 0.0, "seed": run_seed}

    def step(self, action: Any):
        """One high-level cycle. ``action``: normalised ``[steer / delta_max, pedal]`` in
        [-1, 1]² (a non-finite action brakes with the steering held and counts as a
        fallback), or a :class:`~dartmpc.control.base.Plan` (a time-stamped command
        sequence, as dartmpc's controllers produce; ``plan.info["compute_bound"]`` (s) is
        logged as the cycle's delay bound) — the interface of the guard wrapper."""
        if self._sim is None or self._obs is None:
            raise ConfigError("DartEnv.step: the episode is over (or not started): call reset()")
        wall = time.perf_counter() - self._returned   # the agent's time (``measured`` sources)
        if isinstance(action, Plan):
            plan, bound = action, float(action.info.get("compute_bound", 0.0))
        else:
            plan, bound = self._command_plan(action), 0.0
        self._t_c = self._sim.submit(plan, wall=wall, bound=bound)
        self._obs = self._sim.next_cycle()
        ticks = self._new_ticks()
        cfg = self.reward_cfg
        tick = self._sim.config.tick
        reward = cfg.progress * ticks["progress_m"] - tick * (
            cfg.outside * ticks["outside_ticks"] + cfg.collision * ticks["overlap_ticks"])
        collided = self.terminate_on_collision and ticks["overlap_ticks"] > 0
        done = self._obs is None or collided
        reason = "collision" if collided else self._sim.stop_reason
        terminated = done and reason != "t_max"
        truncated = done and not terminated
        if done and reason in ("off track", "non-finite state", "collision"):
            reward -= cfg.crash
        obs = self._observe()
        info = {"t": float(self._sim.t), "t_c": self._t_c, "bound": bound,
                "lap_fraction": float(self._sim.lap_fraction),
                "violation_m": ticks["violation_m"], "min_gap_m": ticks["min_gap_m"],
                "fallback": bool(plan.info.get("fallback", False))}
        if done:
            info["stop_reason"] = reason
            info["metrics"] = self.metrics()
            self._obs = None
        self._returned = time.perf_counter()
        return obs, float(reward), terminated, truncated, info

    # --- internals ------------------------------------------------------------------------
    @property
    def cycle_observation(self) -> Observation | None:
        """The measurement of the cycle waiting for its action (None once the episode ended)."""
        return self._obs

    def metrics(self) -> dict[str, Any]:
        """The run's metrics so far (the CLI contract's keys; docs/architecture.md, "Metric definitions")."""
        from dartmpc.sim.results import derive, evaluate

        log = self._sim.log()
        derived = derive(log, self.track, self.reference, self.vehicle.length,
                         self.vehicle.width, self.world.opponents)
        out = evaluate(log, derived)
        out["racing_line_lap_time_s"] = float(self.racing_line.lap_time)
        return out

    def _command_plan(self, action: Any) -> Plan:
        a = np.asarray(action, dtype=float).reshape(-1)
        t = self._obs.t
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            u = (float(self._obs.state[6]), -1.0)
            fallback = True
        else:
            u, fallback = action_to_command(a, self.delta_max), False
        return Plan(t_start=t, dt=self.hold_s, u=np.array([u]),
                    info={"fallback": fallback}, start_on_arrival=True)

    def _observe(self):
        obs = self._obs
        if obs is None:   # the run ended: the final state, measured as a cycle would
            obs = self._sim.observer.observe(self._sim.t, self._sim.state)
        return self._builder.build(obs, self._t_c, float(self._sim.lap_fraction))

    def _new_ticks(self) -> dict[str, Any]:
        """Progress, boundary and opponent signals of the ticks since the last step."""
        t, state, s_c = self._sim.ticks_since(self._n_ticks)
        self._n_ticks += len(t)
        out = {"progress_m": 0.0, "outside_ticks": 0, "overlap_ticks": 0,
               "violation_m": -math.inf, "min_gap_m": None}
        if len(t) == 0:
            out["violation_m"] = None
            return out
        prev = s_c[0] if self._progress_s is None else self._progress_s
        ds = np.diff(np.concatenate([[prev], s_c]))
        if self.track.closed:
            L = float(self.track.length)
            ds = (ds + 0.5 * L) % L - 0.5 * L
        out["progress_m"] = float(ds.sum())
        self._progress_s = float(s_c[-1])
        veh = self.vehicle
        depth = boundary_excursion(self.track, ego_corners(state[:, 0], state[:, 1], state[:, 2],
                                                           veh.length, veh.width))
        out["violation_m"] = float(depth.max())
        out["outside_ticks"] = int(np.count_nonzero(depth > 0.0))
        gaps = [box_distance(box_corners(x[0], x[1], x[2], veh.length, veh.width),
                             o.corners(ti))
                for ti, x in zip(t.tolist(), state.tolist()) for o in self.world.opponents]
        if gaps:
            out["min_gap_m"] = float(min(gaps))
            out["overlap_ticks"] = int(sum(g <= 0.0 for g in gaps))
        return out


_WORLDS: dict[str, Any] = {}


def _world(sc):
    """The scenario's :class:`~dartmpc.sim.run.World`, its racing line computed once per
    process (per distinct scenario) and its own compute-delay source (the source is stateful)."""
    from dartmpc.delay import parse_compute_delay
    from dartmpc.sim.run import prepare_world

    key = repr(sc)
    if key not in _WORLDS:
        _WORLDS[key] = prepare_world(sc)
    return dataclasses.replace(_WORLDS[key], delay=parse_compute_delay(sc.compute_delay))

