"""Demonstrations and DAgger for the Plan B policy (extra ``learn``).

Data collection runs the ordinary closed loop of :mod:`dartmpc.sim` in a **delay-free**
setting (computation delay ``const:0``, actuation delay 0; the steering actuator's lag is part
of the plant and stays) with a :class:`DemoController` in the loop: every high-level cycle it
*queries* the demonstrator (a registered controller in mode ``none``; default ``plan-a``, the
MPC, see :class:`DemoConfig`) at the observed state, records ``(ξ, u)`` with ``ξ`` the policy
features of the observation and ``u`` the demonstrator's first command ``[δ, p]`` at the plant
input (Plan A's ``Plan.u`` is already in car pedal units), and drives with the demonstrator's
plan (probability β) or the policy's command (1 − β) — DAgger's mixture (Ross et al. 2011):
round 0 is behaviour cloning (β = 1), round i drives with β_i = 0.5^i.

Consistency with run time: ``v_target`` comes from
:func:`~dartmpc.control.controllers.plan_b.policy_speed_profile` (grip 0.6, brake 0.3), the profile
``le-only`` / ``plan-b`` feed the policy, and the MPC demonstrator tracks the *same* profile
(its ``grip_scale`` / ``brake_limit`` are set to those shares), so the label's speed intent is
a function of the features. The MPC is queried every cycle (also when the policy drives), so
its warm start is always its previous cycle's plan from the previous observation.

Diversity: every run starts 3 m before the start line with a lateral offset and heading error
drawn uniformly from ``±start_offset`` m and ``±start_heading`` rad (seeded). Each round also
drives ``overspeed_runs`` short runs per circuit (``overspeed_t`` s) from random points of the
racing line at ``1 + U(overspeed)`` times ``v_target`` there: a policy that never saw the car
faster than its profile brakes no harder than the profile does (``overtake-turn`` starts Plan B
18 % above it). The demonstrator may brake harder than the profile for that
(``brake_limit`` 0.7, Plan A's own, against the profile's 0.3).

:func:`train_dagger` aggregates the rounds on the default circuit and ``dart-short``, refits
the MLP after each round (:func:`dartmpc.learn.imitation.train_policy`), evaluates the policy
alone on a delay-free lap of the default circuit, and stops as soon as it completes that lap
without boundary violations; otherwise it returns the best round's policy. Everything is
deterministic for a given seed (a fresh process, single-threaded torch).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from dartmpc.control.base import Observation, Plan
from dartmpc.control.learned.policy import (
    DEFAULT_FEATURES,
    FeatureConfig,
    checked_call,
    features,
    load_policy,
)
from dartmpc.errors import ConfigError

if TYPE_CHECKING:
    from dartmpc.sim.run import RunSetup

Log = Callable[[str], None]

#: Runs start this far (m) before the start line so that the timed lap begins at once.
START_BEFORE_LINE_M = 3.0
#: Brake pedal share the Plan A demonstrator may use (above the profile it tracks).
EXPERT_BRAKE = 0.7


class DemoController:
    """Records ``(ξ, u_expert)`` each cycle and drives with the expert or the policy.

    ``expert`` is a Controller whose ``plan(obs).u[0]`` is the command for ``obs`` (e.g. Plan A
    in mode ``none``); ``policy`` any policy (None: expert only); ``beta`` the probability of
    driving with the expert's plan in a cycle, drawn from ``rng``. The expert is queried in
    every cycle, whoever drives, and keeps its own warm start (its previous cycle's plan);
    a fallback plan (shifted old plan or braking) is no label: the state stays unlabelled
    (counted in ``unlabelled``): a cold-started MPC would label states it cannot recover
    from (spinning, off the track: full lock and full throttle; ``docs/tuning.md``,
    "DAgger labels").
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
        self.cycle_period: float | None = None   # the rounds set their own (DemoConfig)
        self.xi: list[NDArray] = []
        self.u: list[NDArray] = []
        self.policy_cycles = 0
        self.unlabelled = 0

    def reset(self, seed: int) -> None:
        self.expert.reset(seed)
        self.xi.clear()
        self.u.clear()
        self.policy_cycles = 0
        self.unlabelled = 0

    def plan(self, obs: Observation) -> Plan:
        xi = features(obs.s, obs.e1, obs.e2, float(obs.state[3]), self.reference,
                      self.speed_at, self.feature_cfg)
        plan = self.expert.plan(obs)
        if plan.info.get("fallback", False):
            self.unlabelled += 1
        else:
            self.xi.append(xi[0])
            self.u.append(np.asarray(plan.u[0], dtype=float))
        if self.policy is None or self.rng.random() < self.beta:
            return plan
        u = checked_call(self.policy, xi)
        if u is None:
            return plan
        self.policy_cycles += 1
        u = np.clip(u[0], [-self.delta_max, -1.0], [self.delta_max, 1.0])
        return Plan(t_start=obs.t, dt=self.hold_s, u=u.reshape(1, 2),
                    info={"status": "policy"}, start_on_arrival=True)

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


def default_expert_config(expert: str) -> dict[str, Any]:
    """The demonstrator's ``controller_config`` used when :class:`DemoConfig` gives none:
    for ``plan-a`` the speed reference of ``v_target`` (friction and brake shares of
    :func:`~dartmpc.control.controllers.plan_b.policy_speed_profile`, the point mass's friction
    ellipse as there) and the paper's linear tyres (the shipped policy was trained so), else
    ``{}``."""
    if expert == "plan-a":
        from dartmpc.control.controllers.plan_b import PROFILE_BRAKE, PROFILE_GRIP

        return {"grip_scale": PROFILE_GRIP, "profile_brake": PROFILE_BRAKE,
                "profile_axles": False, "brake_limit": EXPERT_BRAKE, "saturating_tyres": False}
    return {}


@dataclass(frozen=True)
class DemoConfig:
    """Data collection settings.

    ``expert``: the demonstrator (a registered controller, run in mode ``none``);
    ``expert_config``: its ``controller_config`` (None: :func:`default_expert_config`);
    ``tracks``: circuits driven in every round; ``cycle_period`` (s): high-level period of the
    demonstrator (its MPC step); ``t_max`` (s) per run (None: scenario default);
    ``betas``: β of round r is ``betas[min(r, len - 1)]`` (0.5^r); ``start_offset`` (m) and
    ``start_heading`` (rad): half-ranges of the uniform start perturbation of every run.

    The shipped policy is ``train_dagger(seed=0)`` with these defaults: the policy alone
    laps the default circuit cleanly after round 2 (86.8 s, 10291 samples of which 36 % from
    over-speed runs, ~135 s of training on one core, measured 2026-12-12).
    """

    tracks: tuple[str, ...] = ("dart-gp", "dart-short")
    expert: str = "plan-a"
    expert_config: Mapping | None = None
    cycle_period: float = 0.05
    t_max: float | None = None
    betas: tuple[float, ...] = (1.0, 0.5, 0.25, 0.125)
    start_offset: float = 1.0
    start_heading: float = 0.05
    overspeed_runs: int = 6
    overspeed: tuple[float, float] = (0.05, 0.3)
    overspeed_t: float = 6.0

    def __post_init__(self) -> None:
        if not self.tracks or not self.betas or any(not 0 <= b <= 1 for b in self.betas):
            raise ConfigError("DemoConfig: tracks and betas must be non-empty, betas in [0, 1]")
        if self.start_offset < 0 or self.start_heading < 0:
            raise ConfigError("DemoConfig: start perturbations must be >= 0")
        lo, hi = self.overspeed
        if self.overspeed_runs < 0 or not 0 <= lo <= hi or self.overspeed_t <= 0:
            raise ConfigError("DemoConfig: overspeed_runs >= 0, 0 <= overspeed[0] <= "
                              "overspeed[1], overspeed_t > 0")

    def controller_config(self) -> dict[str, Any]:
        """The demonstrator's ``controller_config``."""
        if self.expert_config is None:
            return default_expert_config(self.expert)
        return dict(self.expert_config)


@lru_cache(maxsize=6)
def _prepared(track: str | None, controller: str, config_items: tuple) -> RunSetup:
    """The delay-free ``lap`` environment of ``track`` (racing line, plant, controller, ...),
    cached: the racing line and Plan A's tube cost ~20 s to build. Runs reset the controller
    and take their own start state and random generator."""
    from dartmpc.sim.run import prepare
    from dartmpc.sim.scenario import load_scenario
    from dartmpc.track import DEFAULT_TRACK, load_track

    length = load_track(track or DEFAULT_TRACK).length
    sc = load_scenario("lap").with_overrides({
        "track": track, "controller": controller, "compensation": "none",
        "compute_delay": "const:0", "actuation_delay": 0.0,
        "controller_config": dict(config_items),
        "start": {"s": length - START_BEFORE_LINE_M}})
    return prepare(sc)


def _env(track: str | None, controller: str, controller_config: Mapping) -> RunSetup:
    return _prepared(track, controller, tuple(sorted(controller_config.items())))


def perturbed_start(x0: NDArray, offset: float, heading: float) -> NDArray:
    """Plant state ``x0`` moved ``offset`` m to the left of its heading, turned by ``heading``."""
    x = np.array(x0, dtype=float)
    psi = float(x[2])
    x[0] -= offset * math.sin(psi)
    x[1] += offset * math.cos(psi)
    x[2] = psi + heading
    return x


def _simulate(env: RunSetup, controller: Any, seed: int, x0: NDArray,
              t_max: float | None, cycle_period: float | None) -> dict[str, Any]:
    from dartmpc.delay import parse_compute_delay
    from dartmpc.sim.results import derive, evaluate
    from dartmpc.sim.simulator import simulate

    config = dataclasses.replace(env.config, cycle_period=cycle_period,
                                 **({} if t_max is None else {"t_max": float(t_max)}))
    controller.reset(seed)
    slog = simulate(env.plant, controller, parse_compute_delay("const:0"),
                    track=env.track, reference=env.reference, x0=x0, config=config,
                    rng=np.random.default_rng(seed), opponents=[])
    v = env.vehicle
    return evaluate(slog, derive(slog, env.track, env.reference, v.length, v.width, []))


def overspeed_start(env: RunSetup, speed_at: Callable[[NDArray], NDArray],
                    rng: np.random.Generator, factor: tuple[float, float]) -> NDArray:
    """Plant state on a uniformly drawn point of the racing line, heading along it, at
    ``1 + U(factor)`` times ``speed_at`` there, in steady cornering."""
    from dartmpc.sim.run import cornering_state

    ref = env.reference
    s = float(rng.uniform(0.0, float(ref.length)))
    v = (1.0 + rng.uniform(*factor)) * float(np.asarray(speed_at(np.array([s]))).reshape(-1)[0])
    x, y = np.asarray(ref.position(s)).reshape(2)
    return cornering_state(float(x), float(y), float(ref.heading(s)), v,
                           float(ref.curvature(s)), float(env.vehicle.wheelbase))


def collect(track: str | None, policy: Any = None, beta: float = 1.0, seed: int = 0,
            cfg: DemoConfig = DemoConfig(), overspeed: bool = False
            ) -> tuple[NDArray, NDArray, dict[str, Any]]:
    """One delay-free run on ``track`` with the demonstrator labelling every cycle: a lap
    from a perturbed start, or (``overspeed``) ``cfg.overspeed_t`` s from
    :func:`overspeed_start` (both drawn from ``seed``). Returns ``(ξ (n, 5), u (n, 2),
    metrics)`` (metrics: the run's result dict plus ``policy_cycles``)."""
    from dartmpc.control.controllers.plan_b import policy_speed_profile

    env = _env(track, cfg.expert, cfg.controller_config())
    rng = np.random.default_rng(seed)
    speed_at = policy_speed_profile(env.racing_line, env.vehicle)
    if overspeed:
        x0, t_max = overspeed_start(env, speed_at, rng, cfg.overspeed), cfg.overspeed_t
    else:
        offset = rng.uniform(-cfg.start_offset, cfg.start_offset)
        heading = rng.uniform(-cfg.start_heading, cfg.start_heading)
        x0, t_max = perturbed_start(env.x0, offset, heading), cfg.t_max
    demo = DemoController(env.controller, env.reference, speed_at,
                          policy=policy, beta=beta, rng=rng,
                          delta_max=float(env.vehicle.delta_max))
    metrics = _simulate(env, demo, seed, x0, t_max, cfg.cycle_period)
    xi, u = demo.dataset()
    metrics["policy_cycles"] = demo.policy_cycles
    metrics["unlabelled"] = demo.unlabelled
    return xi, u, metrics


def evaluate_policy(policy: Any, track: str | None = None, seed: int = 0,
                    t_max: float | None = None) -> dict[str, Any]:
    """The policy alone (``le-only``) on a delay-free lap of ``track`` from 3 m before the
    start line (unperturbed): the result dict."""
    from dartmpc.control.controllers.plan_b import LEOnlyController, policy_speed_profile

    env = _env(track, "pure-pursuit", {})
    speed_at = policy_speed_profile(env.racing_line, env.vehicle)
    ctrl = LEOnlyController(env.reference, speed_at, policy,
                            delta_max=float(env.vehicle.delta_max))
    return _simulate(env, ctrl, seed, env.x0, t_max, None)


@dataclass(frozen=True)
class DaggerResult:
    """The selected module (the successful or else the best round's), the aggregated data and
    one summary row per round."""

    net: Any
    xi: NDArray
    u: NDArray
    rounds: list[dict[str, Any]]
    success: bool
    selected_round: int


def _score(row: dict[str, Any]) -> tuple:
    """Order of rounds: completed, then fewer violations, then shorter lap / longer run."""
    lap = row["lap_time_s"] if row["lap_time_s"] is not None else math.inf
    return (row["completed"], -row["boundary_violations"], -lap, row["sim_time_s"])


def train_dagger(seed: int = 0, rounds: int = 3, demo: DemoConfig = DemoConfig(),
                 train: Any = None, log: Log | None = None,
                 eval_track: str | None = None) -> DaggerResult:
    """Behaviour cloning + up to ``rounds`` DAgger rounds (see the module docstring).

    ``train``: a :class:`~dartmpc.learn.imitation.TrainConfig` (its seed is replaced by
    ``seed``). Stops early when the policy alone completes a delay-free lap of ``eval_track``
    (default circuit) with 0 boundary violations; else the best round's policy is selected.
    """
    import copy

    from dartmpc.control.learned.policy import TorchPolicy
    from dartmpc.learn.imitation import TrainConfig, train_policy
    from dartmpc.vehicle import get_vehicle

    say = log or (lambda _m: None)
    tcfg = replace(train or TrainConfig(), seed=seed)
    out_scale = np.array([get_vehicle("race-car").delta_max, 1.0])
    xs: list[NDArray] = []
    us: list[NDArray] = []
    history: list[dict[str, Any]] = []
    net = best = None
    best_row: dict[str, Any] | None = None
    for r in range(rounds + 1):
        beta = demo.betas[min(r, len(demo.betas) - 1)] if net is not None else 1.0
        policy = None if net is None else TorchPolicy(net)
        t0 = time.perf_counter()
        for i, track in enumerate(demo.tracks):
            xi, u, m = collect(track, policy, beta, seed + 1000 * r + i, demo)
            xs.append(xi)
            us.append(u)
            say(f"round {r} ({track}, beta {beta:.3f}): {len(xi)} samples "
                f"({m['policy_cycles']} cycles driven by the policy, {m['unlabelled']} "
                f"unlabelled), completed "
                f"{m['completed']}, violations {m['boundary_violations']}")
            n_over = 0
            for j in range(demo.overspeed_runs):
                xi, u, m = collect(track, policy, beta, seed + 1000 * r + 100 * (j + 1) + i,
                                   demo, overspeed=True)
                xs.append(xi)
                us.append(u)
                n_over += len(xi)
            if demo.overspeed_runs:
                say(f"round {r} ({track}): {n_over} samples from {demo.overspeed_runs} "
                    "over-speed runs")
        X, U = np.concatenate(xs), np.concatenate(us)
        losses: list[float] = []
        net = train_policy(X, U, out_scale, tcfg, log=say, history=losses)
        ev = evaluate_policy(TorchPolicy(net), eval_track, seed)
        row = {"round": r, "beta": beta, "samples": len(X), "loss": losses[-1],
               "completed": bool(ev["completed"]), "lap_time_s": ev["lap_time_s"],
               "boundary_violations": int(ev["boundary_violations"]),
               "max_violation_m": ev["max_violation_m"], "rms_e1_m": ev["rms_e1_m"],
               "sim_time_s": float(ev["sim_time_s"]), "stop_reason": ev["stop_reason"],
               "wall_s": time.perf_counter() - t0}
        history.append(row)
        say(f"round {r}: loss {row['loss']:.3e}; policy alone completed {row['completed']}, "
            f"lap {row['lap_time_s']}, violations {row['boundary_violations']}")
        if best_row is None or _score(row) > _score(best_row):
            best, best_row = copy.deepcopy(net), row
        if row["completed"] and row["boundary_violations"] == 0:
            break
    success = bool(best_row["completed"] and best_row["boundary_violations"] == 0)
    return DaggerResult(best, np.concatenate(xs), np.concatenate(us), history, success,
                        int(best_row["round"]))


def train_and_export(out: str | Path, seed: int = 0, rounds: int = 3,
                     demo: DemoConfig = DemoConfig(), log: Log | None = None) -> dict[str, Any]:
    """:func:`train_dagger` then :func:`~dartmpc.learn.imitation.export_onnx` to ``out``.

    Returns a summary: ``out``, ``size_bytes``, ``seed``, ``success``, ``selected_round``,
    ``samples``, ``rounds`` (per-round rows), ``expert``, ``tracks``, ``train_s`` (s).
    """
    from dartmpc.learn.imitation import export_onnx

    if rounds < 0:
        raise ConfigError(f"rounds must be >= 0, got {rounds}")
    t0 = time.perf_counter()
    res = train_dagger(seed, rounds, demo, log=log)
    path = export_onnx(res.net, out)
    return {"out": str(path), "size_bytes": path.stat().st_size, "seed": seed,
            "success": res.success, "selected_round": res.selected_round,
            "samples": len(res.xi), "rounds": res.rounds, "expert": demo.expert,
            "tracks": list(demo.tracks), "train_s": time.perf_counter() - t0}
