"""Demonstrations and DAgger for the Plan B policy (extra ``learn``).

Data collection runs the ordinary closed loop of :mod:`dartmpc.sim` in a **delay-free**
setting (computation delay ``const:0``, actuation delay 0; the steering actuator's lag is part
of the plant and stays) with a :class:`DemoController` in the loop: every high-level cycle it
asks the demonstrator (a registered controller in mode ``none``: ``plan-a``, the MPC, or
``pure-pursuit``, the default, see :class:`DemoConfig`) for its plan,
records ``(ξ, u)`` with ``ξ`` the policy features of the observation (``v_target`` from
:func:`~dartmpc.control.plan_b.policy_speed_profile`, as at run time) and ``u`` the
demonstrator's first command ``[δ, p]``, and drives with the demonstrator's plan (probability
β) or the policy's command (1 − β) — DAgger's mixture (Ross et al. 2011): round 0 is
behaviour cloning (β = 1), later rounds let the policy visit its own states.

:func:`train_dagger` aggregates the rounds on the default circuit and ``dart-short``, refits
the MLP after each round (:func:`dartmpc.learn.imitation.train_policy`), and stops as soon as
the policy alone completes a delay-free lap of the default circuit without boundary
violations. Everything is deterministic for a given seed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dartmpc.control.base import Observation, Plan
from dartmpc.control.policy import (
    DEFAULT_FEATURES,
    FeatureConfig,
    checked_call,
    features,
    load_policy,
)
from dartmpc.errors import ConfigError

Log = Callable[[str], None]

#: Runs start this far (m) before the start line so that the timed lap begins at once.
START_BEFORE_LINE_M = 3.0


class DemoController:
    """Records ``(ξ, u_expert)`` each cycle and drives with the expert or the policy.

    ``expert`` is a Controller whose ``plan(obs).u[0]`` is the command for ``obs`` (e.g. Plan A
    in mode ``none``); ``policy`` any policy (None: expert only); ``beta`` the probability of
    driving with the expert's plan in a cycle, drawn from ``rng``.
    """

    def __init__(self, expert: Any, reference: Any, speed_at: Callable[[NDArray], NDArray], *,
                 policy: Any = None, beta: float = 1.0, rng: np.random.Generator | None = None,
                 delta_max: float = 0.4, hold_s: float = 0.5,
                 feature_cfg: FeatureConfig = DEFAULT_FEATURES) -> None:
        if not 0.0 <= beta <= 1.0 or (policy is None and beta < 1.0):
            raise ConfigError(f"beta must lie in [0, 1] (1 without a policy), got {beta}")
        self.expert, self.reference, self.speed_at = expert, reference, speed_at
        self.policy = None if policy is None else load_policy(policy)
        self.beta, self.rng = beta, rng or np.random.default_rng(0)
        self.delta_max, self.hold_s, self.feature_cfg = delta_max, hold_s, feature_cfg
        self.name = f"demo({getattr(expert, 'name', 'expert')})"
        self.xi: list[NDArray] = []
        self.u: list[NDArray] = []
        self._expert_plan = True

    def reset(self, seed: int) -> None:
        self.expert.reset(seed)
        self.xi.clear()
        self.u.clear()

    def plan(self, obs: Observation) -> Plan:
        xi = features(obs.s, obs.e1, obs.e2, float(obs.state[3]), self.reference,
                      self.speed_at, self.feature_cfg)
        plan = self.expert.plan(obs)
        if not plan.info.get("fallback", False):
            self.xi.append(xi[0])
            self.u.append(np.asarray(plan.u[0], dtype=float))
        self._expert_plan = self.policy is None or self.rng.random() < self.beta
        if self._expert_plan:
            return plan
        u = checked_call(self.policy, xi)
        if u is None:
            return plan
        u = np.clip(u[0], [-self.delta_max, -1.0], [self.delta_max, 1.0])
        return Plan(t_start=obs.t, dt=self.hold_s, u=u.reshape(1, 2),
                    info={"status": "policy", "start_on_arrival": True})

    def observe_compute_time(self, t_c: float) -> None:
        self.expert.observe_compute_time(t_c)

    def compute_bound(self) -> float:
        return float(self.expert.compute_bound())

    def feedback_state(self, obs: Observation) -> NDArray:
        return self.expert.feedback_state(obs)

    def dataset(self) -> tuple[NDArray, NDArray]:
        """Recorded ``(ξ (n, 5), u (n, 2))``."""
        return (np.asarray(self.xi, dtype=float).reshape(-1, 5),
                np.asarray(self.u, dtype=float).reshape(-1, 2))


@dataclass(frozen=True)
class DemoConfig:
    """Data collection settings.

    ``expert``: the demonstrator. The shipped policy was trained from ``pure-pursuit``: with
    ``plan-a`` (tracks the line far tighter, rms e1 0.05 m on dart-short) the cloned policy
    did not yet complete the default circuit alone (measured 2026-12-12, seed 0, 3 rounds).
    ``tracks``: circuits driven in every round; ``cycle_period`` (s): high-level period of the
    demonstrator in the delay-free simulation (its MPC step); ``expert_config``: the
    demonstrator's ``controller_config``; ``t_max`` (s) per run (None: scenario default);
    ``betas``: β of round r is ``betas[min(r, len - 1)]``.
    """

    tracks: tuple[str, ...] = ("dart-gp", "dart-short")
    expert: str = "pure-pursuit"
    expert_config: Mapping = field(default_factory=dict)
    cycle_period: float = 0.05
    t_max: float | None = None
    betas: tuple[float, ...] = (1.0, 0.5, 0.25, 0.0)


def _env(track: str | None, controller: str, controller_config: Mapping, seed: int,
         t_max: float | None, cycle_period: float | None) -> dict[str, Any]:
    from dartmpc.sim.run import prepare
    from dartmpc.sim.scenario import load_scenario
    from dartmpc.track import DEFAULT_TRACK, load_track

    length = load_track(track or DEFAULT_TRACK).length
    sc = load_scenario("lap").with_overrides({
        "track": track, "controller": controller, "compensation": "none",
        "compute_delay": "const:0", "actuation_delay": 0.0, "seed": seed, "t_max": t_max,
        "cycle_period": cycle_period, "controller_config": dict(controller_config),
        "start": {"s": length - START_BEFORE_LINE_M}})
    return prepare(sc)


def _simulate(env: dict[str, Any], controller: Any) -> dict[str, Any]:
    from dartmpc.sim.results import derive, evaluate
    from dartmpc.sim.simulator import simulate

    slog = simulate(env["plant"], controller, env["delay"], track=env["track"],
                    reference=env["reference"], x0=env["x0"], config=env["config"],
                    rng=env["rng"], opponents=env["opponents"])
    v = env["vehicle"]
    return evaluate(slog, derive(slog, env["track"], env["reference"], v.length, v.width, []))


def collect(track: str | None, policy: Any = None, beta: float = 1.0, seed: int = 0,
            cfg: DemoConfig = DemoConfig()) -> tuple[NDArray, NDArray, dict[str, Any]]:
    """One delay-free run on ``track`` with the demonstrator labelling every cycle.

    Returns ``(ξ (n, 5), u (n, 2), metrics)`` (metrics: the run's result dict).
    """
    from dartmpc.control.plan_b import policy_speed_profile

    env = _env(track, cfg.expert, cfg.expert_config, seed, cfg.t_max, cfg.cycle_period)
    speed_at = policy_speed_profile(env["racing_line"], env["vehicle"])
    demo = DemoController(env["controller"], env["reference"], speed_at,
                          policy=policy, beta=beta, rng=np.random.default_rng(seed),
                          delta_max=float(env["vehicle"].delta_max))
    demo.reset(seed)
    metrics = _simulate(env, demo)
    xi, u = demo.dataset()
    return xi, u, metrics


def evaluate_policy(policy: Any, track: str | None = None, seed: int = 0,
                    t_max: float | None = None) -> dict[str, Any]:
    """The policy alone (``le-only``) on a delay-free lap of ``track``: the result dict."""
    from dartmpc.control.plan_b import LEOnlyController, policy_speed_profile

    env = _env(track, "pure-pursuit", {}, seed, t_max, None)
    speed_at = policy_speed_profile(env["racing_line"], env["vehicle"])
    ctrl = LEOnlyController(env["reference"], speed_at, policy,
                            delta_max=float(env["vehicle"].delta_max))
    return _simulate(env, ctrl)


@dataclass(frozen=True)
class DaggerResult:
    """The trained module, the aggregated data and one summary row per round."""

    net: Any
    xi: NDArray
    u: NDArray
    rounds: list[dict[str, Any]]
    success: bool


def train_dagger(seed: int = 0, rounds: int = 3, demo: DemoConfig = DemoConfig(),
                 train: Any = None, log: Log | None = None,
                 eval_track: str | None = None) -> DaggerResult:
    """Behaviour cloning + up to ``rounds`` DAgger rounds (see the module docstring).

    ``train``: a :class:`~dartmpc.learn.imitation.TrainConfig` (its seed is replaced by
    ``seed``). Stops early when the policy alone completes a delay-free lap of ``eval_track``
    (default circuit) with 0 boundary violations.
    """
    from dartmpc.control.policy import TorchPolicy
    from dartmpc.learn.imitation import TrainConfig, train_policy
    from dartmpc.vehicle import get_vehicle

    say = log or (lambda _m: None)
    tcfg = replace(train or TrainConfig(), seed=seed)
    out_scale = np.array([get_vehicle("race-car").delta_max, 1.0])
    xs: list[NDArray] = []
    us: list[NDArray] = []
    history: list[dict[str, Any]] = []
    net = None
    success = False
    for r in range(rounds + 1):
        beta = demo.betas[min(r, len(demo.betas) - 1)] if net is not None else 1.0
        policy = None if net is None else TorchPolicy(net)
        t0 = time.perf_counter()
        for i, track in enumerate(demo.tracks):
            xi, u, m = collect(track, policy, beta, seed + 1000 * r + i, demo)
            xs.append(xi)
            us.append(u)
            say(f"round {r} ({track}, beta {beta:.2f}): {len(xi)} samples, "
                f"completed {m['completed']}, violations {m['boundary_violations']}")
        X, U = np.concatenate(xs), np.concatenate(us)
        net = train_policy(X, U, out_scale, tcfg, log=say)
        ev = evaluate_policy(TorchPolicy(net), eval_track, seed)
        row = {"round": r, "beta": beta, "samples": len(X),
               "completed": bool(ev["completed"]), "lap_time_s": ev["lap_time_s"],
               "boundary_violations": int(ev["boundary_violations"]),
               "max_violation_m": ev["max_violation_m"], "rms_e1_m": ev["rms_e1_m"],
               "wall_s": time.perf_counter() - t0}
        history.append(row)
        say(f"round {r}: policy alone completed {row['completed']}, lap "
            f"{row['lap_time_s']}, violations {row['boundary_violations']}")
        if row["completed"] and row["boundary_violations"] == 0:
            success = True
            break
    return DaggerResult(net, np.concatenate(xs), np.concatenate(us), history, success)


def train_and_export(out: str | Path, seed: int = 0, rounds: int = 3,
                     demo: DemoConfig = DemoConfig(), log: Log | None = None) -> dict[str, Any]:
    """:func:`train_dagger` then :func:`~dartmpc.learn.imitation.export_onnx` to ``out``.

    Returns a summary: ``out``, ``size_bytes``, ``seed``, ``success``, ``samples``,
    ``rounds`` (per-round rows), ``train_s`` (wall-clock, s).
    """
    from dartmpc.learn.imitation import export_onnx

    if rounds < 0:
        raise ConfigError(f"rounds must be >= 0, got {rounds}")
    t0 = time.perf_counter()
    res = train_dagger(seed, rounds, demo, log=log)
    path = export_onnx(res.net, out)
    return {"out": str(path), "size_bytes": path.stat().st_size, "seed": seed,
            "success": res.success, "samples": len(res.xi), "rounds": res.rounds,
            "expert": demo.expert, "tracks": list(demo.tracks),
            "train_s": time.perf_counter() - t0}
