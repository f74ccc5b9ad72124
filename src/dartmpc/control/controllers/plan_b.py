"""Plan B controllers: a learned policy alone (``le-only``) and guarded (``plan-b``).

``le-only`` (:class:`LEOnlyController`) is the delay-unaware black box as trained: each cycle
ξ from the observation (the racing line's Frenet pose, speed ``v_x``) → ``u = [δ, p]``, a plan
of one command held from its arrival (``Plan.start_on_arrival``; ``compute_bound() = 0``).

``plan-b`` (:class:`PlanBController`) is the paper's Plan B: the delay-aware controller
(:class:`~dartmpc.control.delay_aware.DelayAwareController`: the same estimator, shift, plan
history, fallback ladder and counters as Plan A) with the solve strategy :class:`PlanBStrategy`.
Per cycle

1. measured controller state ``x(t) = state_from_observation(obs, reference)`` (the controller);
2. the delay compensation of the mode (:class:`~dartmpc.control.compensation.DelayCompensation`):
   initial state ``x_init`` and ``t_start`` (the controller);
3. the policy rolled out on the nominal model of the mode from ``x_init`` → ``(X̂, Û)``;
4. the guard QP (:class:`~dartmpc.control.learned.guard.SafetyGuard`) → refined ``U``, states ``X``;
5. a :class:`Plan` (``t_start``, ``dt``, ``U``, ``X``) for the buffer and low-level loop;
   with ``PlanBConfig.feedback`` also ``K``, the LQR gain of the controller model.

Recovery (``PlanBConfig.recovery``): when the policy has no proposal (its rollout fails, e.g.
far off the line or standing) or the guard fails on it with no refined plan left to replay,
the guard refines :func:`~dartmpc.control.learned.guard.recovery_rollout` (steer back to the line,
accelerate to the profile) instead; ``info["recovery"]``, ``recovery_cycles`` count those.

Fallbacks (the controller's ladder; ``plan`` never raises): a guard QP without a usable
solution, or capped by its iteration cap or the cycle's wall-clock budget
(``PlanBConfig.cycle_budget``), or a failed policy without recovery → the last refined
(QP-solved) plan shifted to ``t_start`` — never a fallback plan shifted again, so a stale plan
expires N steps after its solve; none left → braking (pedal −1, steering held at the current
angle; above the calibrated brake-stable speed the guard's pedal floor,
:meth:`SafetyGuard.pedal_floor`). ``infeasible_cycles`` counts cycles whose QP needed its
CBF/lane slacks.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dartmpc.control.base import Observation, Plan, default_cycle_budget
from dartmpc.control.compensation import DelayCompensation, model_params_for
from dartmpc.control.delay_aware import Cycle, DelayAwareController, SolveFailure
from dartmpc.control.learned.guard import (
    GuardConfig,
    SafetyGuard,
    compiled_rollout_args,
    policy_rollout,
    policy_rollout_compiled,
    recovery_rollout,
)
from dartmpc.control.learned.policy import (
    FeatureConfig,
    Policy,
    checked_call,
    features,
    load_policy,
)
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import ControllerParams
from dartmpc.control.model.lqr import lqr_terminal
from dartmpc.control.model.pedal import PedalMap, calibrated_gains
from dartmpc.control.qp.tube_mpc import MPCConfig
from dartmpc.errors import ConfigError
from dartmpc.validate import build_settings, check_number

I = MODEL.index


@dataclass(frozen=True)
class LEOnlyConfig:
    """``hold_s``: how long (s) the one-command plan is valid (the next cycle replaces it)."""

    hold_s: float = 0.5
    feature: FeatureConfig = field(default_factory=FeatureConfig)


class LEOnlyController:
    """The learned policy alone, delay-unaware (Controller protocol).

    ``policy``: anything :func:`~dartmpc.control.learned.policy.load_policy` accepts (None = the
    shipped ONNX policy); ``speed_at(s)`` the reference's speed profile (m/s);
    ``delta_max`` (rad) the steering limit the command is clipped to.
    """

    name = "le-only"
    cycle_period: float | None = None   # delay-unaware: the next cycle when the previous ends

    def __init__(self, reference: Any, speed_at: Callable[[NDArray], NDArray], policy: Any = None,
                 *, delta_max: float = 0.4, config: LEOnlyConfig | None = None) -> None:
        self.reference = reference
        self.speed_at = speed_at
        self.policy: Policy = load_policy(policy)
        self.delta_max = float(delta_max)
        self.cfg = config or LEOnlyConfig()
        self.reset(0)

    def reset(self, seed: int) -> None:
        """Forget the fallback counter (the policy is deterministic; seed unused)."""
        self._fallback = 0
        self._cycles = 0

    def command(self, obs: Observation) -> NDArray | None:
        """The policy's command [δ, p] for ``obs`` (clipped) or None if it failed."""
        xi = features(obs.s, obs.e1, obs.e2, float(obs.state[3]), self.reference,
                      self.speed_at, self.cfg.feature)
        u = checked_call(self.policy, xi)
        if u is None:
            return None
        return np.clip(u[0], [-self.delta_max, -1.0], [self.delta_max, 1.0])

    def plan(self, obs: Observation) -> Plan:
        """One command held from its arrival; braking (steering held) if the policy fails."""
        t0 = time.perf_counter()
        self._cycles += 1
        u = self.command(obs)
        fallback = u is None
        if fallback:
            self._fallback += 1
            u = np.array([float(obs.state[6]), -1.0])
        info = {"status": "policy failed" if fallback else "ok", "fallback": fallback,
                "infeasible": False, "fallback_cycles": self._fallback,
                "cycles": self._cycles, "plan_ms": (time.perf_counter() - t0) * 1e3}
        return Plan(t_start=obs.t, dt=self.cfg.hold_s, u=u.reshape(1, MODEL.nu), info=info,
                    start_on_arrival=True)

    def observe_compute_time(self, t_c: float) -> None:
        """Ignored: the policy is delay-unaware."""

    def compute_bound(self) -> float:
        """0: the policy assumes no computation delay."""
        return 0.0

    def feedback_state(self, obs: Observation) -> NDArray:
        """Not used (plans carry no K): the raw measured state."""
        return np.asarray(obs.state, dtype=float)


@dataclass(frozen=True)
class PlanBConfig:
    """Plan B settings: the guard QP (``guard``), the policy's features, and ``feedback``
    (plans carry the LQR gain at ``nominal_speed`` m/s for the low-level loop). Off by
    default: the LQR feedback on x̄ made the car weave off the track
    (docs/tuning.md, "Plan B")."""

    guard: GuardConfig = field(default_factory=GuardConfig)
    feature: FeatureConfig = field(default_factory=FeatureConfig)
    feedback: bool = False
    nominal_speed: float = 30.0
    cycle_budget: float | None = None  # s: wall-clock budget of a cycle (as Plan A's)
    recovery: bool = True   # the guard refines a line-returning proposal when the policy
                            # has none or its proposal failed with no refined plan left
                            # (guard.recovery_rollout), instead of braking
    # m/s: a proposal that leaves the car below ``stall_speed`` over the whole horizon from
    # below it, with no opponent observed, is a stall (the shipped policy brakes at rest:
    # Montreal's stop, docs/tuning.md, "Plan B at rest"): with ``recovery`` the guard refines
    # the recovery proposal instead until the car is at ``drive_off_speed`` (0: off)
    stall_speed: float = 1.0
    drive_off_speed: float = 5.0

    def __post_init__(self) -> None:
        if self.cycle_budget is not None and not self.cycle_budget > 0:
            raise ConfigError("PlanBConfig: cycle_budget must be > 0 s (or null)")
        if not (0.0 <= self.stall_speed <= self.drive_off_speed
                and math.isfinite(self.drive_off_speed)):
            raise ConfigError(f"PlanBConfig: need 0 <= stall_speed <= drive_off_speed < inf "
                              f"(m/s), got {self.stall_speed!r}, {self.drive_off_speed!r}")

    @classmethod
    def from_mapping(cls, cfg: Mapping | None) -> PlanBConfig:
        """From a scenario's ``controller_config``: keys of this class and of
        :class:`GuardConfig` (flat); ``policy`` is handled by the factory. Unknown keys →
        ConfigError naming the key."""
        cfg = dict(cfg or {})
        cfg.pop("policy", None)
        top = {f.name for f in fields(cls)} - {"guard", "feature"}
        gk = {f.name for f in fields(GuardConfig)}
        g, t = {}, {}
        for k, v in cfg.items():
            if k in gk:
                g[k] = v
            elif k in top:
                t[k] = v
            else:
                raise ConfigError(f"unknown plan-b setting {k!r} (known: {sorted(top | gk)})")
        return build_settings(cls, t | {"guard": build_settings(GuardConfig, g, "plan-b")},
                              "plan-b")


class PlanBStrategy:
    """Plan B's solve strategy for :class:`~dartmpc.control.delay_aware.DelayAwareController`:
    the policy's rollout refined by the safety guard (module docstring, steps 3-5).

    Args:
        reference: the racing line as a Track; ``speed_at(s)`` its speed profile (m/s).
        params: identified controller-model parameters.
        policy: anything :func:`~dartmpc.control.learned.policy.load_policy` accepts (None: shipped).
        compensation: ``none`` | ``fixed`` | ``computation`` | ``full`` (the model's lag state
            only in ``full``).
        config: :class:`PlanBConfig`.
        brake_stable: ``(v_bs, p_bs)`` (m/s, pedal share) the calibrated braking stability
            (:meth:`SafetyGuard.pedal_floor`; None: full braking at every speed).
        pedal_gains: calibrated ``(K_p_drive, K_p_brake)`` (m/s² per unit pedal): the
            rollouts, the guard's QP and the delay compensation's prediction map the car's
            pedal to the model's by them (:class:`~dartmpc.control.model.pedal.PedalMap`, as
            Plan A's QP); None: the one-gain model.
    """

    name = "plan-b"
    #: No fixed period in any mode: the ``fixed`` mode shifts by t_h = N·dt but the cycles
    #: run back to back (Plan A's fixed mode, in contrast, keeps t_h as its period).
    fixed_period = False
    #: The ladder replays the last refined (QP-solved) plan only, never a fallback plan
    #: shifted again, for as long as it lasts: a stale plan expires N steps after its solve.
    replays_fallbacks = False
    max_replays = None
    compensation: DelayCompensation   # set by the controller (read: nominal_command)
    limits_t_a: Callable[[], float]   # set by the controller (not used by Plan B)
    hold_speed: Callable[[], bool]    # set by the controller (not used by Plan B)
    measured_grip: float | None = None   # set by the controller (Plan B has no grip monitor)

    def __init__(self, reference: Any, speed_at: Callable[[NDArray], NDArray],
                 params: ControllerParams, policy: Any = None, *, compensation: str = "full",
                 config: PlanBConfig | None = None,
                 brake_stable: tuple[float, float] | None = None,
                 pedal_gains: tuple[float, float] | None = None) -> None:
        self.cfg = cfg = config or PlanBConfig()
        self.reference = reference
        self.speed_at = speed_at
        self.params = params
        self.model = model_params_for(compensation, params)
        self.pedal = PedalMap.from_gains(pedal_gains, self.model.K_p)
        #: model pedal per unit of the car's pedal (drive, brake), read by the compensation
        self.pedal_gains = self.pedal.gains
        self.policy: Policy = load_policy(policy)
        g = cfg.guard
        self.N, self.dt = g.N, g.dt
        self.guard = SafetyGuard(reference, params, self.model, g, speed_limit=speed_at,
                                 brake_stable=brake_stable, pedal=self.pedal)
        x_probe = np.zeros(MODEL.nx)
        x_probe[I.VX] = 10.0   # compiles the policy rollout now, not in the first cycle
        policy_rollout(self.policy, x_probe, self.N, self.dt, self.model, reference, speed_at,
                       cfg.feature, pedal=self.pedal)
        # the compiled rollout's tables of the strategy's own policy (None: policy_rollout's
        # other paths), looked up once instead of every cycle
        self._compiled = compiled_rollout_args(self.policy, reference, speed_at)
        self.K = (lqr_terminal(self.model, MPCConfig(N=g.N, dt=g.dt), cfg.nominal_speed)[1]
                  if cfg.feedback else None)
        self.reset()

    def reset(self) -> None:
        """Forget the last rollout and the recovery and collision-brake counters."""
        self._rollout: tuple[float, NDArray] | None = None   # (t_start, Û) of the last rollout
        self._recovery = 0            # cycles whose guard refined the recovery proposal
        self._collision_brake = 0     # cycles whose plan brakes on softened collision rows
        self._relaxed = 0             # collision rows the guard relaxed to their reachable best
        self._brake_until = -math.inf   # s: plans brake until then (collision_brake_hold)
        self._driving_off = False     # a stall seen: the recovery proposal to drive_off_speed

    def steering_lag(self) -> float:
        """K_delta (1/s) of the real actuator in the controller's parameters."""
        return float(self.params.K_delta)

    def set_steering_lag(self, K_delta: float) -> ControllerParams:
        """K_delta (1/s) for the model and the guard; returns the model (for the
        compensation's prediction)."""
        self.params = replace(self.params, K_delta=float(K_delta))
        self.model = model_params_for(self.compensation.mode, self.params)
        self.guard.params, self.guard.model = self.params, self.model
        return self.model

    def counters(self) -> dict[str, Any]:
        """``recovery_cycles``: cycles whose guard refined the recovery proposal;
        ``collision_brake_cycles``: cycles whose plan brakes because their guard QP needed
        its collision rows' slack (or the give of a relaxed row) or one did within
        ``collision_brake_hold`` (:meth:`SafetyGuard.braking_through
        <dartmpc.control.learned.guard.SafetyGuard.braking_through>`);
        ``relaxed_collision_rows``: step-1 collision rows no admissible command could meet,
        relaxed to their reachable best (:func:`~dartmpc.control.learned.guard.relax_unreachable_rows`)."""
        return {"recovery_cycles": self._recovery,
                "collision_brake_cycles": self._collision_brake,
                "relaxed_collision_rows": self._relaxed}

    def may_replay(self, x: NDArray, x_nominal: NDArray) -> bool:
        """Always: the guard's plan is replayed while it lasts."""
        return True

    def braking_plan(self, t_start: float, start: NDArray | None, delta: float,
                     info: dict) -> Plan:
        """Braking with the steering held at ``delta`` (rad), no nominal states: pedal −1, or
        above the calibrated brake-stable speed the guard's pedal floor at ``start``'s speed."""
        v = np.nan if start is None else float(start[I.VX])
        pedal = float(self.guard.pedal_floor(v)) if math.isfinite(v) else -1.0
        return Plan(t_start=t_start, dt=self.dt, u=np.tile([delta, pedal], (self.N, 1)),
                    info=info)

    def solve(self, cycle: Cycle, policy: Policy | None = None) -> Plan | SolveFailure:
        """Steps 3-5 of the module docstring from ``cycle.x_init``; ``policy`` instead of the
        strategy's own for the rollout (None: its own)."""
        policy = self.policy if policy is None else policy
        t_start, x_init, clock = cycle.t_start, cycle.x_init, cycle.clock
        compiled = self._compiled if policy is self.policy else None
        if compiled is not None:   # policy_rollout's compiled path (no guess), tables kept
            ro = policy_rollout_compiled(compiled, x_init, self.N, self.dt, self.model,
                                          self.cfg.feature, self.pedal)
        else:
            ro = policy_rollout(policy, x_init, self.N, self.dt, self.model, self.reference,
                                self.speed_at, self.cfg.feature,
                                guess=self._rollout_guess(t_start), pedal=self.pedal)
        recovering = ro is None
        if recovering:
            self._rollout = None
            if not self.cfg.recovery:
                return SolveFailure("policy failed", "policy_failed")
            ro = self._recovery_proposal(x_init)
        else:
            self._rollout = (t_start, ro[1])
            if self.cfg.recovery and self._stalls(x_init, ro[0], cycle.obs.opponents):
                recovering = True
                ro = self._recovery_proposal(x_init)
        X_hat, U_hat = ro
        u_start = self.compensation.nominal_command(t_start, cycle.u_hold)
        clock.lap("rollout")
        res = self.guard.solve(X_hat, U_hat, u_start, cycle.obs.opponents, cycle.shift_s,
                               clock=clock, budget=self.cfg.cycle_budget)
        if not res.ok and not recovering and self.cfg.recovery and not cycle.can_replay():
            # no refined plan left to replay: the recovery proposal before braking
            recovering = True
            X_hat, U_hat = self._recovery_proposal(x_init)
            res = self.guard.solve(X_hat, U_hat, u_start, cycle.obs.opponents, cycle.shift_s,
                                   clock=clock, budget=self.cfg.cycle_budget)
        sol = res.solution
        self._relaxed += res.relaxed_rows
        if not res.ok:
            return SolveFailure(sol.message, "capped" if sol.capped else "qp_failed",
                                infeasible=sol.infeasible, capped=sol.capped,
                                qp_ms=sol.solve_ms, iterations=sol.iterations)
        infeasible = sol.soft_active > 0
        t_obs = float(cycle.obs.t)
        if res.collision_brake:
            self._brake_until = t_obs + self.cfg.guard.collision_brake_hold
        elif cycle.obs.opponents and t_obs < self._brake_until:
            res = self.guard.braking_through(res)
        self._recovery += int(recovering)
        self._collision_brake += int(res.collision_brake)
        info = {"status": sol.message, "qp_ms": sol.solve_ms, "iterations": sol.iterations,
                "slack": sol.slack_max, "soft_active": sol.soft_active,
                "relaxed_rows": res.relaxed_rows,
                "infeasible": infeasible, "fallback": False, "recovery": recovering,
                "collision_brake": res.collision_brake,
                "policy_delta0": float(U_hat[0, 0]), "policy_pedal0": float(U_hat[0, 1])}
        return Plan(t_start=t_start, dt=self.dt, u=res.u, x=res.x, K=self.K, info=info)

    def _stalls(self, x_init: NDArray, X_hat: NDArray, opponents: Any) -> bool:
        """Whether the policy's proposal ``X̂`` from ``x_init`` is a stall
        (``PlanBConfig.stall_speed``): with no opponent observed, started below the stall
        speed and below it over the whole horizon; once one is seen, every cycle until the
        car is at ``drive_off_speed`` (or an opponent is observed). Braked to rest on a clear
        road the shipped policy keeps braking (Montreal's stop: pedal −0.11 at v_x = 0) and
        the guard, which tracks the proposal's speed, keeps the car where it stands."""
        cfg = self.cfg
        if opponents or not cfg.stall_speed > 0:
            self._driving_off = False
            return False
        v0 = float(x_init[I.VX])
        if self._driving_off and v0 < cfg.drive_off_speed:
            return True
        self._driving_off = bool(v0 < cfg.stall_speed
                                 and float(np.max(X_hat[:, I.VX])) < cfg.stall_speed)
        return self._driving_off

    def _recovery_proposal(self, x_init: NDArray) -> tuple[NDArray, NDArray]:
        """The guard's proposal when the policy has none or its proposal failed with no
        refined plan left (:func:`~dartmpc.control.learned.guard.recovery_rollout`)."""
        return recovery_rollout(x_init, self.N, self.dt, self.model, self.reference,
                                self.speed_at, pedal=self.pedal)

    def _rollout_guess(self, t_start: float) -> NDArray | None:
        """The previous cycle's policy commands shifted to ``t_start`` (the rollout's first
        sweep; None without one)."""
        if self._rollout is None:
            return None
        t0, U = self._rollout
        m = round((t_start - t0) / self.dt)
        if m < 0 or m >= self.N:
            return None
        return np.concatenate([U[m:], np.repeat(U[-1:], m, axis=0)])


class PlanBController(DelayAwareController):
    """Plan B: the :class:`~dartmpc.control.delay_aware.DelayAwareController` with
    :class:`PlanBStrategy` (Controller protocol). The arguments are the strategy's, plus
    ``t_a`` (s, the actuation delay the controller assumes) and ``estimator`` (the
    computation-time bound estimator; default ``DEFAULT_ESTIMATOR``)."""

    solver: PlanBStrategy

    def __init__(self, reference: Any, speed_at: Callable[[NDArray], NDArray],
                 params: ControllerParams, policy: Any = None, *, compensation: str = "full",
                 t_a: float = 0.0, estimator: Any = None,
                 config: PlanBConfig | None = None,
                 brake_stable: tuple[float, float] | None = None,
                 pedal_gains: tuple[float, float] | None = None) -> None:
        super().__init__(PlanBStrategy(reference, speed_at, params, policy,
                                       compensation=compensation, config=config,
                                       brake_stable=brake_stable, pedal_gains=pedal_gains),
                         reference, compensation=compensation, t_a=t_a, estimator=estimator)

    def plan_with(self, obs: Observation, policy: Policy) -> Plan:
        """One high-level cycle whose rollout (step 3) uses ``policy`` instead of the
        controller's own: the guard around another agent's proposal (e.g. its command held
        over the horizon, :class:`dartmpc.gym.guard.HeldCommand`). Never raises."""
        return self.run_cycle(obs, policy=policy)


#: Friction and brake-force shares of the speed profile the policy sees as ``v_target``: the
#: racing line's own profile assumes the full tyre grip, which the plant cannot hold under
#: braking; the policy is trained and run on the same reduced profile (as pure pursuit's).
PROFILE_GRIP, PROFILE_BRAKE = 0.6, 0.3


def policy_speed_profile(racing_line: Any, vehicle: Any, grip: float = PROFILE_GRIP,
                         brake_max: float = PROFILE_BRAKE) -> Callable[[NDArray], NDArray]:
    """``v(s)`` (m/s) on the racing line re-solved with friction × ``grip`` and brake force ×
    ``brake_max`` (both 1: the racing line's own ``speed_at``)."""
    if not (0.0 < grip <= 1.0 and 0.0 < brake_max <= 1.0):
        raise ConfigError(f"speed-profile grip and brake_max must lie in (0, 1], got "
                          f"{grip}, {brake_max}")
    if grip == 1.0 and brake_max == 1.0:
        return racing_line.speed_at
    from dartmpc.planning.velocity import line_speed_profile

    return line_speed_profile(racing_line, vehicle, grip=grip, brake=brake_max)


def _profile_limits(cfg: dict, who: str) -> tuple[float, float]:
    """``(grip, brake_max)`` of the speed profile, popped from ``cfg`` (each in (0, 1])."""
    return tuple(check_number(cfg.pop(key, default), f"{who} setting '{key}'", lo=0.0,
                              hi=1.0, lo_open=True)
                 for key, default in (("grip", PROFILE_GRIP), ("brake_max", PROFILE_BRAKE)))


def _profile(racing_line: Any, vehicle: Any, limits: tuple[float, float]
             ) -> Callable[[NDArray], NDArray]:
    return policy_speed_profile(racing_line, vehicle, *limits)


def brake_stable_profile(speed_at: Callable[[NDArray], NDArray],
                         brake_stable: tuple[float, float] | None
                         ) -> Callable[[NDArray], NDArray]:
    """``speed_at`` (m/s) capped at the calibrated brake-stable speed ``v_bs`` of
    ``brake_stable = (v_bs, p_bs)`` (:func:`brake_stability`); unchanged without one or when
    ``v_bs`` is at or above the profile's top speed. Above ``v_bs`` the guard brakes gently
    (:meth:`SafetyGuard.pedal_floor`), so the profile's braking zones must start below it."""
    if brake_stable is None:
        return speed_at
    cap = float(brake_stable[0])
    if not hasattr(speed_at, "v_knots"):
        return lambda s: np.minimum(np.asarray(speed_at(s), dtype=float), cap)
    if cap >= float(np.max(speed_at.v_knots)):
        return speed_at
    from dartmpc.planning.velocity import InterpProfile

    return InterpProfile(speed_at.s_knots, np.minimum(speed_at.v_knots, cap), speed_at.length,
                         speed_at.closed)


def brake_stability(identified: Any) -> tuple[float, float] | None:
    """``(brake_stable_speed, brake_stable_pedal)`` of a calibration (m/s, pedal share), or
    None when it has none (a calibration from a log)."""
    get = identified.get if hasattr(identified, "get") else (
        lambda k, d=None: getattr(identified, k, d))
    v, p = get("brake_stable_speed", None), get("brake_stable_pedal", None)
    return None if v is None or p is None else (float(v), float(p))


def _controller_params(identified: Mapping, vehicle: Any) -> ControllerParams:
    return ControllerParams.from_identification(
        identified, **({} if "width" in identified else {"width": float(vehicle.width),
                                                          "length": float(vehicle.length)}))


def le_only_settings(config: Mapping | None) -> tuple[Any, tuple[float, float], LEOnlyConfig]:
    """``(policy, (grip, brake_max), LEOnlyConfig)`` of an ``le-only`` ``config``, validated
    without building anything (:func:`dartmpc.control.registry.check_settings`)."""
    cfg = dict(config or {})
    policy = cfg.pop("policy", None)
    unknown = set(cfg) - {"hold_s", "grip", "brake_max"}
    if unknown:
        raise ConfigError(f"unknown le-only setting {min(unknown)!r} "
                          "(known: policy, hold_s, grip, brake_max)")
    limits = _profile_limits(cfg, "le-only")
    if "hold_s" in cfg:
        cfg["hold_s"] = check_number(cfg["hold_s"], "le-only setting 'hold_s' (s)", lo=0.0,
                                     lo_open=True)
    return policy, limits, LEOnlyConfig(**cfg)


def make_le_only(*, reference, racing_line, vehicle, config, **_: Any) -> LEOnlyController:
    """Registry factory of ``le-only`` (``config``: ``policy`` path, ``hold_s``, ``grip``,
    ``brake_max`` of the speed profile)."""
    policy, limits, cfg = le_only_settings(config)
    return LEOnlyController(reference, _profile(racing_line, vehicle, limits), policy,
                            delta_max=float(vehicle.delta_max), config=cfg)


def plan_b_settings(config: Mapping | None, compute_delay: str | None = None
                    ) -> tuple[Any, tuple[float, float], PlanBConfig]:
    """``(policy, (grip, brake_max), PlanBConfig)`` of a ``plan-b`` ``config`` (a
    ``measured`` ``compute_delay`` sets ``cycle_budget`` unless given), validated without
    building anything (:func:`dartmpc.control.registry.check_settings`)."""
    cfg = dict(config or {})
    cfg.setdefault("cycle_budget", default_cycle_budget(compute_delay))
    limits = _profile_limits(cfg, "plan-b")
    return cfg.get("policy"), limits, PlanBConfig.from_mapping(cfg)


def make_plan_b(*, reference, racing_line, vehicle, identified, compensation, actuation_delay,
                config, compute_delay: str | None = None, **_: Any) -> PlanBController:
    """Registry factory of ``plan-b`` (``config``: ``policy`` path, ``grip``/``brake_max`` of
    the speed profile, PlanBConfig/GuardConfig keys; a ``measured`` ``compute_delay`` sets
    ``cycle_budget`` to :data:`~dartmpc.control.base.MEASURED_CYCLE_BUDGET` unless given)."""
    from dartmpc.planning.velocity import profile_vehicle

    policy, limits, settings = plan_b_settings(config, compute_delay)
    brake = brake_stability(identified)
    speed_at = brake_stable_profile(
        _profile(racing_line, profile_vehicle(vehicle, identified)[0], limits), brake)
    return PlanBController(reference, speed_at,
                           _controller_params(identified, vehicle), policy,
                           compensation=compensation, t_a=actuation_delay,
                           config=settings, brake_stable=brake,
                           pedal_gains=calibrated_gains(identified))

