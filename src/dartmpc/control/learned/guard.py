"""Plan B's safety guard: the paper's actuator-dynamics compensator QP with lane/collision CBFs.

Given a (shifted) initial controller state ``x_0`` and a black-box policy, one guard cycle

1. **rolls the policy out** on the nominal controller model (:func:`policy_rollout`): at each
   step the features ξ_k of the rolled-out state x̂_k give ``û_k = [δ̂_k, p̂_k]``, held for
   ``dt``; ``X̂`` (N+1, 7), ``Û`` (N, 2);
2. **solves** the paper's eq. "actuator_dynamics_compensator" as a
   :class:`~dartmpc.control.qp.tube_mpc.TubeMPC` QP (built once, warm-started) linearised along
   ``(X̂, Û)``:

   min Σ_k q_δ (δ_a,k+1 − δ̂_k)² + q_v (v_x,k − v̂_x,k)² + r_δ δ_k² + r_Δ (δ_k − δ_k−1)²

   subject to the LTV dynamics, ``u_−1 = u_start`` (rate limits from the command in force),
   input limits, the actuator rate limit, the lane CBF (paper eq. "lane_cbf_B"), with
   opponents the linearised collision CBF (:func:`dartmpc.control.traffic.cbf.collision_step_rows`),
   and, given a speed limit ``v_lim(s)``, the hard speed cap of :func:`speed_cap`.

Why a speed cap: the policy knows only the racing line's (reduced-grip) speed profile and brakes
as gently as it was trained to; started above that profile before a corner it reaches the
corner too fast and the car slides whatever the lane and collision rows say, because those rows
act on the kinematic model's (s, e1) only (``docs/tuning.md``, "Plan B"). The cap makes the guard brake onto the
profile (``cap_decel`` × the speed loss of the model's hardest braking, which keeps the QP
feasible).

Why tracking ``δ̂`` with the model's lag state is the paper's objective: with the ZOH
discretisation of ``δ̇_a = K_δ (δ − δ_a)`` and ``δ_a,0 = δ_0 = u_start``, the lag state after k
steps is exactly ``δ_0 + Σ_{i=1}^{k} (δ_i − δ_{i−1}) r_{k−i+1}`` with the unit-step response
``r_i = 1 − exp(−K_δ i Δt)`` (paper's index: command δ_i holds on [(i−1)Δt, iΔt)). Pedal
tracking of ``p̂`` is expressed through the speed the rollout reaches (``q_v``), which the
linear pedal model maps one-to-one to ``p̂``.

CBF rows are soft with an exact ℓ1 penalty (``slack_l1`` on the lane rows, ``collision_slack_l1``
on the collision rows): whenever the hard-constrained QP is feasible and the penalty exceeds the
rows' multipliers the solution satisfies them (up to solver tolerance); otherwise the guard
returns the least-violating commands and reports ``soft_active > 0`` (counted as infeasible).
A collision row of step 1 that no admissible command can meet (the shifted initial state nearly
fixes x_1) is relaxed before the solve to its best value over the commands the QP admits plus
``reach_margin`` (:func:`relax_unreachable_rows`; ``GuardResult.relaxed_rows``): the
least-violating commands for that row without its slack at the penalty, which ADMM needs
thousands of iterations to climb to (``docs/tuning.md``, "Plan B").
The lane rows' multipliers stay below 100 per m on the guard QPs measured (a wild constant
policy's included), so their penalty is 1000 per m: a larger one sets OSQP's dual tolerance
(relative to the largest entry of ``q``) and its conditioning and costs iterations, without
changing a feasible QP's solution (``docs/tuning.md``, "Plan B").

Frames and units: controller state ``[e1, ė1, e2, ė2, v_x, s, δ_a]`` of
:mod:`dartmpc.control.model.dynamics` (m, m/s, rad, rad/s, m/s, m, rad); commands [δ (rad), p (−1..1)].
Proposals and plans carry the car's pedal; the rollouts integrate and the QP optimises the
model's, the car's mapped by the calibrated drive / brake gains
(:class:`~dartmpc.control.model.pedal.PedalMap`, as Plan A's QP).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dartmpc.compiled import kernel_module
from dartmpc.control.base import OpponentObs, StageClock
from dartmpc.control.learned.policy import (
    DEFAULT_FEATURES,
    FeatureConfig,
    Policy,
    checked_call,
    features,
)
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import (
    DYNAMICS_PATTERN,
    ControllerParams,
    TrackCurvature,
    compiled_model_args,
    compiled_policy_rollout,
    discretize_batch,
    rollout,
    zoh_squarings,
)
from dartmpc.control.model.pedal import ONE_GAIN, PedalMap
from dartmpc.control.qp.tube_mpc import MPCConfig, MPCSolution, QPData, QPRefusal, TubeMPC
from dartmpc.control.traffic.cbf import collision_step_rows, pack_step_rows, safe_distances
from dartmpc.errors import ConfigError
from dartmpc.planning.prediction import predict_constant_velocity

I = MODEL.index   # the controller model's state roles

#: Bounds (m/s, rad/s) on ė1, ė2 of the linearisation trajectory (see
#: :meth:`SafetyGuard._linearisation_states`).
LIN_RATE_MAX = (20.0, 3.0)


@dataclass(frozen=True)
class GuardConfig:
    """Horizon, weights and margins of the guard QP.

    ``q_delta`` (1/rad²) weighs δ_a − δ̂, ``q_speed`` (s²/m²) v_x − v̂_x, ``r_delta`` (1/rad²)
    the steering effort R‖δ‖², ``r_rate`` (per step) the command changes from the speed
    ``r_rate_speeds[1]`` (m/s) of the QP's initial state on, ``r_rate_low`` up to
    ``r_rate_speeds[0]``, linear between (:meth:`rate_weight`); ``cbf_lambda`` (1/s)
    the lane-CBF rate; ``lane_margin`` (m) kept between footprint side and boundary;
    ``collision_margin`` (m) added to the collision ellipse's semi-axes, ``collision_gamma``
    the discrete collision-CBF rate; ``pedal_rate`` (1/s); ``e2_max`` (rad); ``v_max`` (m/s);
    ``slack_l1``/``slack_l2`` the exact penalty of the soft lane rows (lateral bounds and lane
    CBF; per m, per m²), ``collision_slack_l1``/``collision_slack_l2`` that of the collision
    rows (per unit of the row's violation); ``eps`` OSQP's absolute tolerance, ``eps_rel`` its
    relative one in the QP without collision rows and ``collision_eps_rel`` in the QP with
    them (a row's stop is ``eps + eps_rel · max|z|``, m or m/s: the QP's progress runs to
    ~60 m over the horizon);
    ``speed_cap`` the hard cap on v_x as a multiple of the speed limit ``v_lim(s)`` given to
    :class:`SafetyGuard` (0: no cap), ``cap_decel`` the fraction of the model's hardest
    braking's speed loss the cap asks for while the car is above it (see :func:`speed_cap`);
    ``reach_margin`` (units of the collision h, dimensionless; ~1 mm of e1 near a 2 m wide
    safe ellipse) above a step-1 collision row's reachable best to which an unreachable row is
    relaxed (:func:`relax_unreachable_rows`; 0 would leave one admissible command: a
    degenerate QP, slower than the soft one);
    ``track_time`` (s): the tracking weights (``q_delta``, ``q_speed``) at step k are scaled
    by ``exp(−k dt / track_time)`` (0: equal along the horizon, Plan B's rollout of the policy
    itself). A proposal that is one command held over the horizon (``dartmpc.gym``'s
    wrapper) is the agent's intent for now, not for the end of the horizon: with equal
    weights the QP follows the held command at the end as hard as at the start, and where the
    agent asks for a sharp correction (holding it would cross the other boundary) the
    compromise barely steers (docs/tuning.md, "Plan B"). ``collision_brake_hold`` (s): after
    a cycle whose collision rows needed their slack (its plan brakes,
    :meth:`SafetyGuard.braking_through`), Plan B's plans keep braking that long while
    opponents are observed, though their QPs solve: the constant-velocity prediction of a
    braking opponent lets the next QP believe the danger gone (docs/tuning.md, "Plan B").
    """

    N: int = 20
    dt: float = 0.05
    q_delta: float = 1e3
    q_speed: float = 1.0
    r_delta: float = 1.0
    # 100 per rad² per step on the steering (Plan A's R_rate) at top speed: at 10 the
    # guard's plans let a ~2 Hz yaw weave of the policy grow at 60-75 m/s into a spin where
    # the cycles are short (IMS, 11-23 ms measured delays); below r_rate_speeds[0] the
    # weight r_rate_low, linear between: at 100 a collision row of step 1 needs a multiplier
    # 24x larger, which costs overtake-turn's QPs ten times the OSQP iterations
    # (docs/tuning.md, "Plan B at top speed")
    r_rate: tuple[float, float] = (100.0, 0.01)
    r_rate_low: tuple[float, float] = (10.0, 0.01)
    r_rate_speeds: tuple[float, float] = (50.0, 60.0)
    cbf_lambda: float = 3.0
    lane_margin: float = 0.3
    collision_margin: float = 0.5
    collision_gamma: float = 0.3
    max_opponents: int = 2
    pedal_rate: float = 5.0
    e2_max: float = 0.8
    v_max: float = 90.0
    # the lane rows' multipliers stay below 100 per m (docs/tuning.md, "Plan B"); the
    # collision rows' reach 1e4 where passing is barely feasible (the QP with collision rows
    # uses collision_slack_* on its lane rows too: GuardConfig.mpc_config)
    slack_l1: float = 1e3
    slack_l2: float = 1e2
    collision_slack_l1: float = 1e4
    collision_slack_l2: float = 1e3
    # OSQP's eps_abs and eps_rel: 1e-4 both lets the guard's QPs turn primal infeasible on
    # dart-gp; a looser eps_rel shortens the speed cap's slow solves on a lap but not the
    # collision rows' (docs/tuning.md, "Plan B")
    eps: float = 1e-5
    eps_rel: float = 3e-5
    collision_eps_rel: float = 1e-5
    speed_cap: float = 1.0
    cap_decel: float = 0.5
    reach_margin: float = 1e-3
    track_time: float = 0.0
    collision_brake_hold: float = 0.5

    def __post_init__(self) -> None:
        if min(self.q_delta, self.q_speed, self.r_delta, *self.r_rate, *self.r_rate_low) < 0:
            raise ConfigError("guard weights must be >= 0")
        if len(self.r_rate) != 2 or len(self.r_rate_low) != 2:
            raise ConfigError("guard r_rate and r_rate_low must be (steering, pedal) pairs")
        if any(lo > 0 and hi == 0 for lo, hi in zip(self.r_rate_low, self.r_rate)):
            raise ConfigError("guard r_rate_low may not weigh an input r_rate leaves free")
        v_lo, v_hi = (tuple(self.r_rate_speeds) + (math.nan,) * 2)[:2]
        if not (len(self.r_rate_speeds) == 2 and 0.0 <= v_lo < v_hi < math.inf):
            raise ConfigError(f"guard r_rate_speeds must be 0 <= v_lo < v_hi (m/s), got "
                              f"{self.r_rate_speeds!r}")
        pen = (self.slack_l1, self.slack_l2, self.collision_slack_l1, self.collision_slack_l2)
        if not all(w > 0 and math.isfinite(w) for w in pen):
            raise ConfigError(f"guard slack penalties must be finite and > 0, got {pen}")
        if self.lane_margin < 0 or self.collision_margin < 0 or self.max_opponents < 0:
            raise ConfigError("guard margins and max_opponents must be >= 0")
        if not 0.0 < self.collision_gamma <= 1.0:
            raise ConfigError("guard collision_gamma must lie in (0, 1]")
        if not (0.0 < self.reach_margin < 1.0):
            raise ConfigError(f"guard reach_margin must lie in (0, 1), got {self.reach_margin!r}")
        if self.speed_cap < 0 or not 0.0 < self.cap_decel <= 1.0:
            raise ConfigError("guard speed_cap must be >= 0 and cap_decel in (0, 1]")
        eps = (self.eps, self.eps_rel, self.collision_eps_rel)
        if not all(0.0 < e < 1.0 for e in eps):
            raise ConfigError(f"guard eps, eps_rel and collision_eps_rel must lie in (0, 1), "
                              f"got {eps}")
        if not (self.collision_brake_hold >= 0 and math.isfinite(self.collision_brake_hold)):
            raise ConfigError(f"guard collision_brake_hold must be finite and >= 0 s, got "
                              f"{self.collision_brake_hold!r}")
        if not (self.track_time >= 0 and math.isfinite(self.track_time)):
            raise ConfigError(f"guard track_time must be finite and >= 0 s, got "
                              f"{self.track_time!r}")

    def rate_weight(self, v: float) -> tuple[float, float]:
        """The command-change weights of a QP starting at speed ``v`` (m/s): ``r_rate_low``
        up to ``r_rate_speeds[0]``, ``r_rate`` from ``r_rate_speeds[1]``, linear between."""
        v_lo, v_hi = self.r_rate_speeds
        f = min(1.0, max(0.0, (float(v) - v_lo) / (v_hi - v_lo))) if math.isfinite(v) else 1.0
        return (self.r_rate_low[0] + f * (self.r_rate[0] - self.r_rate_low[0]),
                self.r_rate_low[1] + f * (self.r_rate[1] - self.r_rate_low[1]))

    def mpc_config(self, traffic: bool = True) -> MPCConfig:
        """The :class:`MPCConfig` realising the guard's objective: with ``traffic`` the QP
        with ``max_opponents`` collision rows per step, whose lane rows take the collision
        rows' penalty too (one scale in the cost: mixed 1e3 / 1e4 cost a third more OSQP
        iterations on overtake-turn's QPs, docs/tuning.md "Plan B"); without, the QP without
        them and the lane penalty ``slack_l1``, ``slack_l2``."""
        Q = [0.0] * MODEL.nx
        Q[I.VX], Q[I.DELTA] = self.q_speed, self.q_delta
        w = None
        if self.track_time > 0:
            w = tuple(math.exp(-k * self.dt / self.track_time) for k in range(self.N + 1))
        return MPCConfig(N=self.N, dt=self.dt, Q=tuple(Q), R=(self.r_delta, 0.0),
                         stage_weights=w, R_rate=self.r_rate, terminal_scale=1.0, cbf_lambda=self.cbf_lambda,
                         slack_l1=self.collision_slack_l1 if traffic else self.slack_l1,
                         slack_l2=self.collision_slack_l2 if traffic else self.slack_l2,
                         extra_slack_l1=self.collision_slack_l1,
                         extra_slack_l2=self.collision_slack_l2,
                         max_extra_rows=self.max_opponents if traffic else 0,
                         eps_abs=self.eps,
                         eps_rel=self.collision_eps_rel if traffic else self.eps_rel,
                         rho=0.1, adaptive_rho=True,   # OSQP's defaults (rho tuned for Plan A)
                         # with collision rows: 10 Ruiz passes and rho adapted at a factor 3,
                         # which halve the tail of the QPs where passing is barely feasible
                         # (a collision row's multiplier climbing from 0 to ~200);
                         # without, Plan A's 2 passes and OSQP's factor 5 (docs/tuning.md,
                         # "Plan B")
                         scaling=10 if traffic else 2,
                         adaptive_rho_tolerance=3.0 if traffic else 5.0,
                         check_termination=10,   # as verified (Plan A checks every 5)
                         max_iter=10000,
                         # discretize_batch's structural zeros left out, as in Plan A's QP
                         dynamics_pattern=DYNAMICS_PATTERN)


def policy_rollout(policy: Policy, x0: NDArray, N: int, dt: float, model: ControllerParams,
                   reference: Any, speed_at: Callable[[NDArray], NDArray],
                   feature_cfg: FeatureConfig = DEFAULT_FEATURES, guess: NDArray | None = None,
                   pedal: PedalMap = ONE_GAIN) -> tuple[NDArray, NDArray] | None:
    """Closed-loop rollout of ``policy`` on the controller model from ``x0`` (7,), the
    policy's (the car's) pedal mapped to the model's by ``pedal``.

    Returns ``(X̂ (N+1, 7), Û (N, 2))`` with ``û_k`` clipped to the command limits (the
    car's pedal), or None when the policy fails or returns non-finite values, or the
    rollout diverges.

    Computed in batched sweeps (one policy call and one compiled model rollout for the whole
    horizon per sweep): the commands ``guess`` (N, 2; None: the policy's at ``x0`` held) are
    rolled out, the policy is evaluated at all N states, and so on until a sweep returns the
    commands it was given — the fixed point, which is the step-by-step rollout's (``û_k``
    depends only on ``x̂_k``, so step k is exact after k + 1 sweeps: at most N + 1; from the
    previous cycle's commands typically 3-5). It equals the step-by-step rollout up to the
    roundoff of features and policy evaluated on a batch instead of one row (float32 policy
    inputs, mostly bit-equal; the size of the difference over a lap: ``docs/tuning.md``,
    "Plan B"). A sweep that fails or diverges on the guess, or no fixed
    point within ``N + 1`` sweeps, falls back to :func:`policy_rollout_stepwise`.

    With the ``fast`` extra, an ONNX policy that is a tanh MLP (``OnnxPolicy.mlp``, what
    ``dartmpc train-policy`` exports), a reference with spline tables and a knot-table speed
    profile (``InterpProfile``), the step-by-step rollout runs compiled instead
    (:func:`dartmpc.control.model.kernels.policy_rollout_mlp`: features, the MLP in float32 and the
    RK4 step in one call; ``guess`` unused; its cost against the sweeps': ``docs/tuning.md``,
    "Plan B"). It equals the step-by-step ONNX Runtime rollout to float32 roundoff.
    """
    compiled = compiled_rollout_args(policy, reference, speed_at)
    if compiled is not None:
        return policy_rollout_compiled(compiled, x0, N, dt, model, feature_cfg, pedal)
    kappa = TrackCurvature(reference)
    lim = np.array([model.delta_max, 1.0])
    U = None if guess is None else np.clip(np.asarray(guess, dtype=float).reshape(N, MODEL.nu),
                                           -lim, lim)
    X = np.tile(np.asarray(x0, dtype=float).reshape(MODEL.nx), (N + 1, 1))
    with np.errstate(all="ignore"):
        for _ in range(N + 2):
            if U is not None:
                X = rollout(x0, pedal.to_model(U), kappa, model, dt)
                if not np.all(np.isfinite(X)):
                    break
            xi = features(reference.wrap(X[:N, I.S]), X[:N, I.E1], X[:N, I.E2], X[:N, I.VX],
                          reference, speed_at, feature_cfg)
            u = checked_call(policy, xi)
            if u is None:
                break
            U_new = np.clip(u, -lim, lim)
            if U is not None and np.array_equal(U_new, U):
                return X, U
            U = U_new
    return policy_rollout_stepwise(policy, x0, N, dt, model, reference, speed_at, feature_cfg,
                                   pedal)


def compiled_rollout_args(policy: Policy, reference: Any, speed_at: Any) -> tuple | None:
    """The tables :func:`kernels.policy_rollout_mlp` takes for this policy, reference and
    speed profile, or None when one of them has none (or without the ``fast`` extra)."""
    mlp = getattr(policy, "mlp", None)
    if (mlp is None or not hasattr(reference, "spline_tables")
            or not hasattr(speed_at, "s_knots") or compiled_policy_rollout() is None):
        return None
    seg, dseg, h = reference.spline_tables()
    return (seg, dseg, h, float(reference.length), bool(reference.closed), speed_at.s_knots,
            speed_at.v_knots, mlp)


def policy_rollout_compiled(args: tuple, x0: NDArray, N: int, dt: float,
                            model: ControllerParams, feature_cfg: FeatureConfig,
                            pedal: PedalMap) -> tuple[NDArray, NDArray] | None:
    """:func:`policy_rollout`'s compiled path on the tables ``args`` of
    :func:`compiled_rollout_args` (not None): ``(X̂, Û)`` or None as there."""
    seg, dseg, h, length, closed, s_knots, v_knots, mlp = args
    X = np.empty((N + 1, MODEL.nx))
    U = np.empty((N, MODEL.nu))
    lim = np.array([model.delta_max, 1.0])
    ok = compiled_policy_rollout()(
        np.asarray(x0, dtype=float).reshape(MODEL.nx), float(dt), 0.01, seg, dseg, h, length,
        closed, s_knots, v_knots, float(feature_cfg.lookahead_time),
        float(feature_cfg.min_lookahead),
        mlp.dims, mlp.wflat, mlp.mean, mlp.std, mlp.spread, mlp.centre, lim,
        np.array(pedal.gains), *compiled_model_args(model), X, U)
    return (X, U) if ok else None


def policy_rollout_stepwise(policy: Policy, x0: NDArray, N: int, dt: float,
                            model: ControllerParams, reference: Any,
                            speed_at: Callable[[NDArray], NDArray],
                            feature_cfg: FeatureConfig = DEFAULT_FEATURES,
                            pedal: PedalMap = ONE_GAIN) -> tuple[NDArray, NDArray] | None:
    """:func:`policy_rollout` one step at a time (one policy call per step)."""
    X = np.empty((N + 1, MODEL.nx))
    U = np.empty((N, MODEL.nu))
    X[0] = x0
    kappa = TrackCurvature(reference)
    lim = np.array([model.delta_max, 1.0])
    for k in range(N):
        x = X[k]
        xi = features(reference.wrap(x[I.S]), x[I.E1], x[I.E2], x[I.VX], reference, speed_at,
                      feature_cfg)
        u = checked_call(policy, xi)
        if u is None:
            return None
        U[k] = np.clip(u[0], -lim, lim)
        X[k + 1] = rollout(x, pedal.to_model(U[k:k + 1]), kappa, model, dt)[-1]
        if not np.all(np.isfinite(X[k + 1])):
            return None
    return X, U


def recovery_rollout(x0: NDArray, N: int, dt: float, model: ControllerParams, reference: Any,
                     speed_at: Callable[[NDArray], NDArray], *, gain_e1: float = 0.5,
                     speed_gain: float = 0.5, pedal: PedalMap = ONE_GAIN
                     ) -> tuple[NDArray, NDArray]:
    """A proposal back to the line for the guard when the policy has none (Plan B's
    recovery): rolled out on the controller model from ``x0`` (7,), one step at a time.

    Steering: the curvature feed-forward ``(l_f + l_r) κ(s)`` minus the heading error and
    ``atan(gain_e1 · e1 / max(v, 1))`` (Stanley's law: the wheels point back to the line,
    the more so the slower the car); pedal ``speed_gain · (v_target − v)`` towards the speed
    profile ``speed_at(s)``; both clipped to the command limits (the car's pedal, mapped to the
    model's by ``pedal``). Defined from any state the
    model can integrate (off the line, slow, standing), unlike a policy trained on the line.
    Returns ``(X̂ (N+1, 7), Û (N, 2))``; a non-finite step holds the last finite state.
    """
    X = np.empty((N + 1, MODEL.nx))
    U = np.empty((N, MODEL.nu))
    X[0] = np.asarray(x0, dtype=float).reshape(MODEL.nx)
    kappa = TrackCurvature(reference)
    L = model.lf + model.lr
    for k in range(N):
        x = X[k]
        s = reference.wrap(x[I.S])
        v = max(float(x[I.VX]), 1.0)
        d = (L * float(np.asarray(reference.curvature(s))) - float(x[I.E2])
             - float(np.arctan(gain_e1 * float(x[I.E1]) / v)))
        p = speed_gain * (float(np.asarray(speed_at(s))) - float(x[I.VX]))
        U[k] = (np.clip(d, -model.delta_max, model.delta_max), np.clip(p, -1.0, 1.0))
        nxt = rollout(x, pedal.to_model(U[k:k + 1]), kappa, model, dt)[-1]
        X[k + 1] = nxt if np.all(np.isfinite(nxt)) else x
    return X, U


def braking_speeds(v0: float, pedal0: float, N: int, dt: float, K_p: float, K_f: float,
                   pedal_rate: float, floor: float = -1.0) -> NDArray:
    """Speeds (m/s) at steps 1..N of the model's hardest braking from ``v0``: the pedal falls
    from ``pedal0`` at ``pedal_rate`` (1/s) to ``floor`` (−1: full braking; a pedal already
    below it stays), ``v̇ = K_p p − K_f v`` integrated exactly."""
    pedal = np.maximum(min(floor, pedal0), pedal0 - pedal_rate * dt * np.arange(1, N + 1))
    a = float(np.exp(-K_f * dt))
    gain = dt if K_f == 0 else (1.0 - a) / K_f
    v = []
    vk = float(v0)
    for pk in pedal.tolist():   # plain floats: the same IEEE operations as numpy's scalars
        vk = a * vk + gain * K_p * pk
        v.append(vk)
    return np.array(v, dtype=float).reshape(N)


def speed_cap(v_lim: NDArray, v_brake: NDArray, v0: float, fraction: float,
              v_max: float) -> NDArray:
    """Upper bounds (m/s) on v_x at steps 1..N:
    ``min(v_max, max(v_lim_k, v_brake_k, v0 − fraction (v0 − v_brake_k)))``.

    ``v_lim`` (N,) the limit at the steps' arc lengths, ``v_brake`` (N,) the speeds of the
    hardest braking from ``v0`` (:func:`braking_speeds`): above the limit the cap asks for
    ``fraction`` (in (0, 1]) of that speed loss, so a plan starting too fast stays feasible."""
    v_brake = np.asarray(v_brake, dtype=float)
    brake = np.maximum(v_brake, v0 - fraction * (v0 - v_brake))   # v_brake > v0: pedal ramps
    return np.minimum(v_max, np.maximum(np.asarray(v_lim, dtype=float), brake))


@dataclass(frozen=True)
class GuardResult:
    """One guard solve: refined commands ``u`` (N, 2) and states ``x`` (N+1, 7), or None."""

    ok: bool
    u: NDArray | None
    x: NDArray | None
    solution: MPCSolution
    data: QPData
    #: the collision rows needed their slack: the pedal is the hardest braking
    #: (:meth:`SafetyGuard.braking_through`)
    collision_brake: bool = False
    relaxed_rows: int = 0   # collision rows relaxed to their reachable best (relax_unreachable_rows)


class SafetyGuard:
    """The guard QP of Plan B (see the module docstring); one instance per controller.

    ``params`` are the identified controller parameters (actuator limits, width),
    ``model`` the parameters of the model the mode uses (its ``K_δ``), ``reference`` the
    racing line as a Track (curvature, lane widths), ``speed_limit(s)`` (m/s, wrapped s) the
    profile the cap ``v_x ≤ speed_cap × speed_limit(s)`` refers to (None: no cap).
    ``brake_stable`` (``(v_bs, p_bs)``: m/s, pedal share; None: none) the calibrated braking
    stability (``brake_stable_speed``, ``brake_stable_pedal``): at the steps whose rollout
    speed exceeds ``v_bs`` the brake pedal is bounded by ``p_bs`` (:meth:`pedal_floor`).
    ``pedal``: the calibrated two-gain map (:class:`~dartmpc.control.model.pedal.PedalMap`;
    default the one-gain model): proposals, ``u_start`` and the results carry the car's
    pedal, the QP the model's.
    """

    def __init__(self, reference: Any, params: ControllerParams, model: ControllerParams,
                 config: GuardConfig | None = None,
                 speed_limit: Callable[[NDArray], NDArray] | None = None,
                 brake_stable: tuple[float, float] | None = None,
                 pedal: PedalMap = ONE_GAIN) -> None:
        self.cfg = cfg = config or GuardConfig()
        self.pedal = pedal
        self.reference = reference
        self.speed_limit = speed_limit
        self.brake_stable = brake_stable
        self.params = params
        self.model = model
        # two fixed-pattern QPs, both built once (as Plan A's): cycles with opponents solve
        # ``mpc`` (max_opponents collision rows per step), cycles without the one without
        # those rows, their zeros and slacks (``mpc_free``: a sixth smaller KKT system)
        self.mpc = self._new_qp(True)
        self.mpc_free = self._new_qp(False) if cfg.max_opponents else self.mpc
        self._qp_last: TubeMPC | None = None
        self._kappa = TrackCurvature(reference)
        self._length = float(reference.length)
        self._closed = bool(getattr(reference, "closed", True))
        # compiled road lookups and collision rows (the numpy paths' arithmetic, the same
        # bits; None without the ``fast`` extra or a reference without the tables)
        self._road = _road_kernels(reference)
        self._rows_kernel = _collision_kernel() if cfg.max_opponents else None
        self._t_steps = cfg.dt * np.arange(cfg.N + 1)
        self._decay = (1.0 - cfg.collision_gamma) ** np.arange(1, cfg.N + 1)
        self._steps1 = np.arange(1, cfg.N + 1)
        self._box_lb = np.empty((cfg.N, 2))
        self._box_lb[:, 0], self._box_lb[:, 1] = -cfg.e2_max, 0.0

    def _floor_at(self, v: float) -> float:
        """:meth:`pedal_floor` of one speed ``v`` (m/s) as a float (NaN: −1, as there)."""
        if self.brake_stable is None:
            return -1.0
        v_bs, p_bs = self.brake_stable
        return -p_bs if v > v_bs else -1.0

    def pedal_floor(self, vx: ArrayLike) -> NDArray:
        """Lowest pedal (−1 .. 0) the guard may command at speed ``vx`` (m/s): −1, or
        −``p_bs`` above the calibrated brake-stable speed ``v_bs`` (``brake_stable``). Above
        ``v_bs`` harder braking turns the car's yaw mode unstable (it spins from a small
        steering correction, which the controller model, damped under braking, does not
        predict); braking at ``p_bs`` from there is the gentlest that still slows the car."""
        v = np.asarray(vx, dtype=float)
        if self.brake_stable is None:
            return np.full(v.shape, -1.0)
        v_bs, p_bs = self.brake_stable
        return np.where(v > v_bs, -p_bs, -1.0)

    def qp_data(self, X_hat: NDArray, U_hat: NDArray, u_start: NDArray,
                opponents: Sequence[OpponentObs] = (), t_offset: float = 0.0) -> QPData:
        """The QP of one cycle around the rollout ``(X̂, Û)``.

        ``u_start`` (2,): command in force when the plan starts; ``opponents`` observed at
        the cycle start, ``t_offset`` (s) the time from that observation to x̂_0. ``Û`` and
        ``u_start`` carry the car's pedal; the QP data the model's (``pedal``).
        """
        cfg, p, ref = self.cfg, self.params, self.reference
        N, dt = cfg.N, cfg.dt
        X_hat = np.asarray(X_hat, dtype=float)
        U_hat = np.asarray(U_hat, dtype=float)
        s = ref.wrap(X_hat[:, I.S])
        half = 0.5 * p.width + cfg.lane_margin
        if self._road is None:
            kap = np.asarray(ref.curvature(s), dtype=float)
            wl = np.asarray(ref.width_left(s), dtype=float) - half
            wr = np.asarray(ref.width_right(s), dtype=float) - half
        else:   # Track.curvature / width_left / width_right in two compiled loops
            (curvature, dseg, h, period), (widths, w_tables) = self._road
            s2 = s.reshape(1, N + 1)
            kap, wl, wr = np.empty((1, N + 1)), np.empty((1, N + 1)), np.empty((1, N + 1))
            curvature(s2, -1.0, dseg, h, period, kap)
            widths(s2, -1.0, *w_tables, wl, wr)
            kap, wl, wr = kap[0], wl[0] - half, wr[0] - half
        X_lin = self._linearisation_states(X_hat, wl, wr)[:N]
        # squarings from the slowest step's lateral rates: at rest 3 gave an exploding
        # model and 10 000-iteration QPs (docs/tuning.md, "Plan B at rest")
        A, B, c = discretize_batch(X_lin, self.pedal.to_model(U_hat), kap[:N], self.model, dt,
                                   squarings=zoh_squarings(X_lin[:, I.VX], self.model, dt))
        x_ref = np.zeros((N + 1, MODEL.nx))
        x_ref[:, I.VX] = X_hat[:, I.VX]
        x_ref[0, I.DELTA] = X_hat[0, I.DELTA]
        x_ref[1:, I.DELTA] = U_hat[:, 0]
        lim = np.array([p.delta_max, 1.0])
        lag = p.delta_rate_max / p.K_delta
        du = np.array([p.delta_rate_max * dt, cfg.pedal_rate * dt])
        u_start = _clip(np.asarray(u_start, dtype=float).reshape(MODEL.nu), -lim, lim)
        x_init = X_hat[0].copy()
        if x_init[I.VX] <= 0.0:
            # braked to rest: the model's pedal would drive it backwards (the delay shift
            # predicts v_x < 0 under a braking plan), the car's brakes hold it. At rest the
            # brake in force is no pedal, else its rate limit and v_x >= 0 leave no feasible
            # plan and the guard stays stopped (docs/tuning.md, "Plan B")
            x_init[I.VX] = 0.0
            u_start[1] = max(u_start[1], 0.0)
        elif u_start[1] < 0.0 and self._stops_under_brake(float(x_init[I.VX]), u_start[1]):
            # nearly at rest under the brake: even its fastest release leaves the model's
            # speed below 0 (the car's brakes stop it there and hold it), so no plan meets
            # v_x >= 0: as at rest, the brake in force is no pedal (0.4 m/s under full
            # braking was primal infeasible: docs/tuning.md, "Plan B at rest")
            u_start[1] = 0.0
        if abs(u_start[0] - X_hat[0, I.DELTA]) > lag + du[0]:
            u_start = np.array([X_hat[0, I.DELTA], u_start[1]])   # keep step 0 feasible
        floor = self.pedal_floor(X_hat[:N, I.VX])
        u_start[1] = max(u_start[1], floor[0])   # a harder brake in force: step 0 feasible
        # the QP's pedal is the model's (PedalMap.model_pedal)
        u_lb, u_ub = np.empty((N, MODEL.nu)), np.empty((N, MODEL.nu))
        u_lb[:, 0], u_ub[:, 0] = -lim[0], lim[0]
        u_lb[:, 1] = self.pedal.model_pedal(floor)
        u_ub[:, 1] = _model_pedal(self.pedal, 1.0)
        u_start[1] = _model_pedal(self.pedal, float(u_start[1]))
        extra_A = extra_b = None
        if opponents and cfg.max_opponents:
            extra_A, extra_b = self._collision_rows(X_hat, opponents, t_offset)
        v_ub = np.full(N, cfg.v_max)
        if self.speed_limit is not None and cfg.speed_cap > 0:
            v_lim = cfg.speed_cap * np.asarray(self.speed_limit(s[1:]), dtype=float)
            v0, m = float(x_init[I.VX]), self.model
            v_brake = braking_speeds(v0, float(u_start[1]), N, dt, m.K_p, m.K_f, cfg.pedal_rate,
                                     floor=_model_pedal(self.pedal, self._floor_at(v0)))
            v_ub = speed_cap(v_lim, v_brake, v0, cfg.cap_decel, cfg.v_max)
        return QPData(
            x_init=x_init, A=A, B=B, c=c, x_ref=x_ref,
            u_lb=u_lb, u_ub=u_ub, u_prev=u_start,
            du_max=du, steer_lag_max=np.full(N, lag), e1_left=wl[1:], e1_right=wr[1:],
            cbf_left=wl[:N], cbf_right=wr[:N],
            box_lb=self._box_lb.copy(), box_ub=_box_ub(cfg.e2_max, v_ub),
            extra_A=extra_A, extra_b=extra_b)

    def _stops_under_brake(self, v0: float, pedal0: float) -> bool:
        """Whether the model's speed from ``v0`` (m/s) falls below 0 within the horizon even
        under the fastest release of the brake ``pedal0`` (the car's pedal, < 0) the QP
        admits: the model pedal rising from it by ``pedal_rate · dt`` per step (from the
        first step on, as the QP's rate rows), ``v̇ = K_p p − K_f v`` integrated exactly."""
        cfg, m = self.cfg, self.model
        p0 = _model_pedal(self.pedal, float(pedal0))
        top = _model_pedal(self.pedal, 1.0)
        ped = np.minimum(top, p0 + cfg.pedal_rate * cfg.dt * self._steps1).tolist()
        a = math.exp(-m.K_f * cfg.dt)
        gain = cfg.dt if m.K_f == 0 else (1.0 - a) / m.K_f
        v = v0
        for pk in ped:   # plain floats: the same IEEE operations as on numpy's scalars
            v = a * v + gain * m.K_p * pk
            if v < 0.0:
                return True
            if pk >= 0.0:
                return False
        return False

    def _linearisation_states(self, X_hat: NDArray, wl: NDArray, wr: NDArray) -> NDArray:
        """The rollout with its lane and heading errors clipped to the feasible box: a wild
        policy's rollout (e.g. |e2| → π/2, where ṡ ∝ 1/cos e2 explodes) would otherwise give
        a useless, ill-conditioned linearisation far from any admissible solution."""
        # np.clip's own ufunc call on each column, with the same bound types (a scalar and
        # an array bound take different loops: clip(-0.0, 0.0, .) keeps -0.0 with a scalar
        # bound and gives 0.0 with an array one)
        cfg = self.cfg
        X = X_hat.copy()
        X[1:, I.E1] = _clip(X[1:, I.E1], -np.maximum(wr[1:], 0.0), np.maximum(wl[1:], 0.0))
        X[1:, I.E2] = _clip(X[1:, I.E2], -cfg.e2_max, cfg.e2_max)
        X[:, I.VX] = _clip(X[:, I.VX], 0.0, cfg.v_max)
        X[:, I.DE1] = _clip(X[:, I.DE1], -LIN_RATE_MAX[0], LIN_RATE_MAX[0])
        X[:, I.DE2] = _clip(X[:, I.DE2], -LIN_RATE_MAX[1], LIN_RATE_MAX[1])
        return X

    def _collision_rows(self, X_hat: NDArray, opponents: Sequence[OpponentObs],
                        t_offset: float) -> tuple[NDArray, NDArray]:
        cfg, p = self.cfg, self.params
        L = self._length if self._closed else None
        if self._rows_kernel is not None:
            rows = self._compiled_collision_rows(X_hat, opponents, t_offset, L)
            if rows is not None:
                return rows
        t_grid = t_offset + cfg.dt * np.arange(cfg.N + 1)
        pred = predict_constant_velocity(list(opponents), t_grid, track_length=L)
        ds, de = zip(*(safe_distances(p.length, p.width, o.length, o.width,
                                      cfg.collision_margin) for o in opponents))
        rows = collision_step_rows(X_hat, pred.s, pred.e, np.array(ds), np.array(de),
                                   gamma=cfg.collision_gamma, track_length=L)
        packed = pack_step_rows([rows], cfg.max_opponents, X_hat)
        return packed.A, packed.b

    def _compiled_collision_rows(self, X_hat: NDArray, opponents: Sequence[OpponentObs],
                                 t_offset: float, L: float | None
                                 ) -> tuple[NDArray, NDArray] | None:
        """:meth:`_collision_rows` by :func:`dartmpc.control.traffic.kernels.guard_collision_rows`
        (the same bits), or None where the numpy path must run: data it would reject with a
        typed error (non-finite observations or time offset, non-positive semi-axes) or more
        opponents in range than the QP has rows (``pack_step_rows``' selection)."""
        cfg, p = self.cfg, self.params
        t0 = float(t_offset)
        if not (math.isfinite(t0) and t0 >= 0.0):
            return None
        opp = np.array([[o.s, o.e, o.vs, o.ve] for o in opponents], dtype=float)
        ds, de = zip(*(safe_distances(p.length, p.width, o.length, o.width,
                                      cfg.collision_margin) for o in opponents))
        d_s, d_e = np.array(ds), np.array(de)
        if not (np.isfinite(opp).all() and (d_s > 0).all() and (d_e > 0).all()
                and np.isfinite(d_s).all() and np.isfinite(d_e).all()):
            return None
        N, M = cfg.N, cfg.max_opponents
        A, b = np.empty((N, M, MODEL.nx)), np.empty((N, M))
        n_near = self._rows_kernel(
            np.ascontiguousarray(X_hat[:, I.S]), np.ascontiguousarray(X_hat[:, I.E1]), opp,
            d_s, d_e, t0 + self._t_steps, self._decay, -1.0 if L is None else L, _MAX_GAP,
            A, b)
        return None if n_near > M else (A, b)

    def solve(self, X_hat: NDArray, U_hat: NDArray, u_start: NDArray,
              opponents: Sequence[OpponentObs] = (), t_offset: float = 0.0,
              clock: StageClock | None = None, budget: float | None = None) -> GuardResult:
        """Refine the policy's plan ``Û`` (see :meth:`qp_data`); never raises on solver
        trouble (``ok`` False). A failed solve is retried once on a freshly built QP, unless
        the cycle's wall-clock ``budget`` (s since ``clock`` started; None: none) is spent:
        the QPs get what is left of it as their time limit (``MPCSolution.capped``).
        ``clock`` (optional) receives the stages ``linearise`` (QP data) and ``qp``."""
        clock = clock or StageClock()
        d = self.qp_data(X_hat, U_hat, u_start, opponents, t_offset)
        clock.lap("linearise")
        if not _valid(d):
            return GuardResult(False, None, None,
                               MPCSolution.refused(QPRefusal.INVALID_DATA), d)
        b_rows = d.extra_b   # before relaxing (the collision_brake test below)
        d, relaxed = relax_unreachable_rows(d, self.cfg.reach_margin)
        X_hat, U_hat = np.asarray(X_hat, dtype=float), self.pedal.to_model(U_hat)
        traffic = d.extra_A is not None
        qp = self.mpc if traffic else self.mpc_free
        if qp is not self._qp_last:   # its multipliers are from another stretch of road
            qp.reset_warm_start()
        rate = self.cfg.rate_weight(float(d.x_init[I.VX]))
        qp.set_rate_weight(rate)
        sol = self._solve_within(qp, d, X_hat, U_hat, clock, budget)
        left = clock.remaining(budget)
        if not sol.ok and (left is None or left > 0.0):
            # once more from a cold start: a stale dual warm start can stall OSQP
            qp = self._new_qp(traffic)
            if traffic:
                self.mpc = qp
            else:
                self.mpc_free = qp
            qp.set_rate_weight(rate)
            sol = self._solve_within(qp, d, X_hat, U_hat, clock, budget)
        self._qp_last = qp
        clock.lap("qp")
        u = None if sol.u is None else self.pedal.to_car(sol.u)
        res = GuardResult(sol.ok, u, sol.x, sol, d, relaxed_rows=relaxed)
        braking = bool(sol.ok and (sol.extra_soft_active or (
            relaxed and _rows_excess(d, sol.x, b_rows) > qp.cfg.soft_tol)))
        return self.braking_through(res) if braking else res

    def braking_through(self, res: GuardResult) -> GuardResult:
        """``res`` (a solved guard QP) with the pedal at :meth:`pedal_floor` (of the plan's
        speeds, m/s) on every step and the states rolled out again from its ``x_init`` under
        it; the QP's steering is kept; ``collision_brake`` set. :meth:`solve` applies it to
        a QP whose collision rows needed their slack; Plan B's strategy also for
        ``GuardConfig.collision_brake_hold`` after one.

        Where the guard cannot keep h ≥ 0 the least-violating solution of the soft QP trades
        the collision rows' slack against tracking the proposal's speed: it may brake late or
        accelerate past an opponent the constant-velocity prediction places too far ahead
        (the guarded policy on ``sudden-braking``: a plan that braked 0.3 s and then asked
        for full drive, replayed into the braking car by the cycles that followed). A
        collision the guard cannot exclude is met at the lowest speed it can reach."""
        u = np.array(res.u, dtype=float)
        u[:, 1] = self.pedal_floor(res.x[:-1, I.VX])
        x = rollout(res.data.x_init, self.pedal.to_model(u), self._kappa, self.model,
                    self.cfg.dt)
        return replace(res, u=u, x=x, collision_brake=True)

    def _new_qp(self, traffic: bool) -> TubeMPC:
        """A fresh guard QP, with the collision rows (``traffic``) or without."""
        return TubeMPC(self.cfg.mpc_config(traffic))

    @staticmethod
    def _solve_within(qp: TubeMPC, d: QPData, X_hat: NDArray, U_hat: NDArray,
                      clock: StageClock, budget: float | None) -> MPCSolution:
        left = clock.remaining(budget)
        if left is not None and left <= 0.0:
            return MPCSolution.refused(QPRefusal.BUDGET_SPENT, capped=True)
        return qp.solve(d, X_hat, U_hat, time_limit=left)


#: numpy's clip ufunc (what ``np.clip`` calls for float arrays with both bounds, without its
#: Python wrappers)
_clip = getattr(getattr(np, "_core", None), "umath", None)
_clip = getattr(_clip, "clip", None) or np.clip


def _model_pedal(pedal: PedalMap, p: float) -> float:
    """:meth:`PedalMap.model_pedal` of one float (the same product; NaN takes ``brake``)."""
    return p * (pedal.drive if p >= 0 else pedal.brake)


def _box_ub(e2_max: float, v_ub: NDArray) -> NDArray:
    """The box rows' upper bounds (N, 2): ``[e2_max, v_ub_k]``."""
    ub = np.empty((v_ub.shape[0], 2))
    ub[:, 0], ub[:, 1] = e2_max, v_ub
    return ub


#: ``collision_step_rows``' default range (m): opponents farther along s from the nominal at
#: every step get no rows (the compiled rows take the same)
_MAX_GAP = 60.0


def _collision_kernel() -> Callable[..., int] | None:
    """:func:`dartmpc.control.traffic.kernels.guard_collision_rows`, or None without numba
    (extra ``fast``; ``DARTMPC_NO_NUMBA=1`` forces the numpy path)."""
    kernels = kernel_module("dartmpc.control.traffic.kernels")
    if kernels is None:
        return None
    guard_collision_rows = kernels.guard_collision_rows
    z, one = np.zeros(2), np.ones(1)   # compiled (or loaded from numba's cache) now
    guard_collision_rows(z, z, np.zeros((1, 4)), one, one, z, one, 10.0, 60.0,
                         np.empty((1, 1, MODEL.nx)), np.empty((1, 1)))
    return guard_collision_rows


def _road_kernels(reference: Any) -> tuple | None:
    """``((road_curvature, dseg, h, period), (road_widths, width args))`` of
    :mod:`dartmpc.planning.kernels` for a Track ``reference`` (its spline and width tables),
    or None (no numba, or a reference without the tables)."""
    if not all(hasattr(reference, a) for a in ("curvature_tables", "width_tables", "closed")):
        return None
    from dartmpc.planning.frenet import compiled_road

    kernels = compiled_road()
    if kernels is None:
        return None
    dseg, h = reference.curvature_tables()
    closed, length = bool(reference.closed), float(reference.length)
    road = ((kernels[0], np.ascontiguousarray(dseg, dtype=float), float(h),
             length if closed else -1.0),
            (kernels[1], (closed, length, *(np.ascontiguousarray(a, dtype=float)
                                            for a in reference.width_tables()))))
    # compiled (or loaded from numba's cache) now for these tables' array types (read-only
    # ones are a signature of their own), not in the first cycle
    (curvature, dseg, h, period), (widths, tables) = road
    s, out = np.zeros((1, 1)), np.empty((3, 1, 1))
    curvature(s, -1.0, dseg, h, period, out[0])
    widths(s, -1.0, *tables, out[1], out[2])
    return road


#: Largest magnitude accepted in the LTV data (beyond it the linearisation is meaningless
#: and OSQP's KKT factorisation fails, printing to stdout).
_DATA_MAX = 1e6


def _rows_excess(d: QPData, x: NDArray, b: NDArray) -> float:
    """Largest violation of the extra rows ``a_{k,j}ᵀ x_k ≤ b_{k,j}`` (k = 1..N, the rows'
    units) at the states ``x`` (N+1, 7): what a relaxed row gave up counts as the slack the
    soft QP would have needed (:meth:`SafetyGuard.solve`'s collision brake)."""
    fin = np.isfinite(b)
    return float((np.einsum("kmi,ki->km", d.extra_A, x[1:]) - b)[fin].max(initial=0.0))


def _valid(d: QPData) -> bool:
    """Finite, moderate QP data (no NaN / −inf bound of an extra row). The largest magnitude
    of the model data is NaN (fails ``<=``) or inf when an entry is: one reduction."""
    small = np.concatenate((d.x_init, d.u_prev, d.e1_left, d.e1_right, d.cbf_left, d.cbf_right))
    if not np.isfinite(small).all():
        return False
    model = (d.A, d.B, d.c, d.x_ref) if d.extra_A is None else (d.A, d.B, d.c, d.x_ref, d.extra_A)
    # one reduction over all of them (the largest of the arrays' largest magnitudes)
    if not float(np.abs(np.concatenate([np.asarray(a).reshape(-1) for a in model])).max()
                 ) <= _DATA_MAX:
        return False
    return d.extra_b is None or not bool(np.any(np.isnan(d.extra_b) | (d.extra_b == -np.inf)))


def step1_row_minima(d: QPData) -> NDArray:
    """The lowest value (M,) each extra row of step 1, ``a_{1,j}ᵀ x̄_1``, takes over the
    commands ``u_0`` that ``d`` admits, on its LTV model from ``x̄_0 = x_init`` (the rows'
    units).

    Closed form, no QP: ``x̄_1 = A_0 x_init + B_0 u_0 + c_0`` is affine in ``u_0`` alone, whose
    admissible set is a box — the input limits, the rate limit from ``u_prev`` and the steering
    lag row on the known ``δ_a,0`` — so the minimum is at the corner the sensitivities
    ``a_{1,j}ᵀ B_0`` point away from, and exact."""
    lo = np.maximum(d.u_lb[0], d.u_prev - d.du_max)
    hi = np.minimum(d.u_ub[0], d.u_prev + d.du_max)
    lag = float(d.steer_lag_max[0])
    lo[0] = max(lo[0], d.x_init[I.DELTA] - lag)
    hi[0] = min(hi[0], d.x_init[I.DELTA] + lag)
    a = d.extra_A[0]                       # (M, 7)
    g = a @ d.B[0]                         # (M, 2) sensitivities to u_0
    free = a @ (d.A[0] @ d.x_init + d.c[0])
    return free + g @ (0.5 * (lo + hi)) - np.abs(g) @ (0.5 * np.maximum(hi - lo, 0.0))


def relax_unreachable_rows(d: QPData, margin: float) -> tuple[QPData, int]:
    """``d`` with each extra row of step 1 that no admissible command meets (its
    :func:`step1_row_minima` above its bound ``b``) relaxed to that best value plus ``margin``
    (the rows' units), and the number of rows relaxed.

    Such a row is a collision row whose state the initial state nearly fixes (the steering
    moves e1_1 by ~0.025 m per rad): violated at any solution, with its soft penalty the QP's
    optimum holds it at that best anyway, its multiplier at the penalty, which OSQP needs
    thousands of iterations to reach. Relaxed, the optimum holds it within ``margin`` of the
    same best without the slack. Rows it can meet are untouched, so every h ≥ 0 the QP can
    keep it still keeps. Later steps are left to the soft rows: relaxing those to a
    reachable-set bound made other guard QPs slower (``docs/tuning.md``, "Plan B")."""
    if d.extra_A is None:
        return d, 0
    best = step1_row_minima(d)
    bad = np.isfinite(d.extra_b[0]) & (best > d.extra_b[0])
    n = int(bad.sum())
    if not n:
        return d, 0
    b = d.extra_b.copy()
    b[0] = np.where(bad, best + margin, b[0])
    return replace(d, extra_b=b), n


def lane_cbf_values(x: NDArray, dt: float, lam: float) -> NDArray:
    """The lane-CBF expression ``(ë1 + λ ė1 + λ² e1)/λ²`` (m) at steps 0..N−1 of ``x`` (N+1, 7),
    with ``ë1_k = (ė1_{k+1} − ė1_k)/dt`` (the guard's and Plan A's discretisation)."""
    x = np.asarray(x, dtype=float)
    dd = (x[1:, I.DE1] - x[:-1, I.DE1]) / dt
    return (dd + lam * x[:-1, I.DE1] + lam**2 * x[:-1, I.E1]) / lam**2
