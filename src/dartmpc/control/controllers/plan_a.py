"""Plan A: the delay-aware robust tube MPC as a :class:`~dartmpc.control.base.Controller`.

:class:`PlanAController` is the delay-aware controller
(:class:`~dartmpc.control.delay_aware.DelayAwareController`: estimator, compensation and shift,
plan history, fallback ladder, counters) with Plan A's solve strategy :class:`PlanAStrategy`.
Steps 1-2 of a cycle are the controller's (measured state ``x(t)``, the shift to ``x_init`` and
``t_start``; in mode ``none`` the plan starts on its arrival); the strategy's
:meth:`PlanAStrategy.solve` does

3. the problem builder (:class:`~dartmpc.control.qp.plan_a_problem.PlanAProblem`)
   linearises the LTV model along the previous plan shifted to ``t_start`` (first cycle, and
   after a fallback: the measured state held along the line at its speed, not the stale
   plan) and assembles the QP data: references at the predicted ``s_k``, every bound
   tightened by the tube's support function, the traction limit and, with opponents in
   range, the obstacle layer's rows (its module docstring);
4. the QP (:class:`~dartmpc.control.qp.tube_mpc.TubeMPC`, built once; a second one with the
   obstacle layer's extra rows for cycles with opponents in range) → :class:`Plan` with ``K``
   from the tube schedule (or the strategy's own LQR gain when no schedule is given) and the
   traction limits (drive and brake) as ``pedal_range`` (the tube feedback adds no drive or
   brake beyond them). The
   QP's x̄_0 is the state at ``t_x0 = t_start + t_a`` in mode ``full``; the controller
   resamples the emitted ``plan.x`` to ``t_start + k dt`` so that the low-level loop compares
   x(τ) with x̄(τ), not with x̄(τ + t_a) (a v_x t_a error in ``s`` — 2 m at 70 m/s — that the
   pedal row of K turned into full throttle).

A QP without a usable solution, or a cycle whose QP hit ``MPCConfig.max_iter`` or ran out of
``PlanAConfig.cycle_budget`` (``capped``), is a :class:`~dartmpc.control.delay_aware.SolveFailure`
for the controller's ladder. Plan A's rules there: the last emitted plan is replayed (its
``x̄`` too, so the low-level loop keeps the tube feedback) for at most
``fallback_shift_cycles`` cycles in a row and only while the state lies within its tube
(:meth:`PlanAStrategy.may_replay`); then the braking plan (as hard as the friction circle
leaves beside the line's curvature, steering the curvature feed-forward with the tube
feedback on the lane; :meth:`PlanAStrategy.braking_plan`).
``info["stages_ms"]`` times the cycle's stages (measure, shift, linearise, bounds, planner /
region / traffic with opponents, qp, finish).

Controller-state ``s`` inside a plan is continuous (may exceed the lap length ``L``); the
controller's ``feedback_state`` unwraps the measured ``s`` to the last plan's range.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dartmpc.control.base import Plan, default_cycle_budget
from dartmpc.control.compensation import DelayCompensation, model_params_for
from dartmpc.control.delay_aware import (
    Cycle,
    DelayAwareController,
    SolveFailure,
    shift_plan,
)
from dartmpc.control.grip import identified_grip
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import DYNAMICS_PATTERN, ControllerParams, discretize
from dartmpc.control.model.lqr import lqr_terminal
from dartmpc.control.model.pedal import calibrated_gains
from dartmpc.control.qp.plan_a_problem import (
    ZERO_TIGHTENING,
    PlanAProblem,
    Tightening,
    tightening,
)
from dartmpc.control.qp.tube_mpc import MPCConfig, TubeMPC
from dartmpc.control.tube.delay_margin import delayed_gain_share, reaction_speed_scale
from dartmpc.control.tube.robust import operating_point
from dartmpc.errors import ConfigError
from dartmpc.planning.velocity import profile_vehicle
from dartmpc.validate import build_settings, check_number

I = MODEL.index

#: Ratio band of K_delta around the one Plan A's tube was built for within which a new
#: estimate changes the model but not the tube (:meth:`PlanAController.set_steering_lag`).
TUBE_K_BAND = 1.15


@dataclass(frozen=True)
class PlanAConfig:
    """Tuning of Plan A beyond the QP weights (``mpc``).

    lane_margin: m kept free between the footprint's side and the boundary (nominal);
    speed_scale: factor on the racing line's velocity profile; e2_max: rad, bound on the
    heading error; v_max: m/s, bound on v_x; pedal_rate: 1/s, pedal change rate limit;
    lin_squarings / lin_order: scaling-and-squaring Taylor discretisation of the LTV model
    (``lin_squarings`` the fewest squarings: more where the slowest step's lateral rates need
    them, ``dynamics.zoh_squarings``, i.e. near rest);
    tighten_longitudinal: also tighten pedal and v_x bounds by the tube (off by default: they
    are performance limits, not safety limits, and the (v_x, s) part of Z would cap the pedal
    near ±0.5 — the plant clips the pedal anyway); max_tightening: cap on the share of a
    range (δ, e2) and on the lateral margin (m) the tube may take, so that an oversized tube
    (poorly identified W) degrades robustness instead of emptying the QP.

    Why the defaults (the measurements behind each: ``docs/tuning.md``, "Plan A"):

    - the QP weights and the 1.5 s horizon (N = 30, dt = 0.05 s): tuned on the race car at
      zero delay, Q_N from the DARE at ``nominal_speed``;
    - ``saturating_tyres`` and ``combined_slip``: with the paper's linear tyres the MPC weaves
      off the line above ~75 % of the friction;
    - ``grip_scale`` 0.87 / ``brake_limit`` 0.85: the fastest setting that laps the 25 real
      circuits without violations under the paper's delays;
    - ``cautious_grip_scale`` 0.85 / ``cautious_brake_limit`` 0.5 (opponents in view, or late
      by ``cautious_delay``): the racing settings collide or leave the road in the obstacle
      scenarios;
    - ``profile_axles`` on: the point mass's friction ellipse gives the drive force at a corner
      exit the whole car's grip, where only the driven axle carries it on top of its share of
      the corner; the front-driven passenger car then ran wide of the line to get it.
    """

    mpc: MPCConfig = field(default_factory=MPCConfig)
    lane_margin: float = 0.3
    speed_scale: float = 1.0
    e2_max: float = 0.8
    v_max: float = 90.0
    pedal_rate: float = 5.0
    lin_squarings: int = 3
    lin_order: int = 4
    nominal_speed: float = 30.0   # m/s, operating point of the terminal weight / LQR gain
    tighten_longitudinal: bool = False
    brake_limit: float = 0.85     # share of the brake pedal used (full braking saturates the
                                  # unloaded rear axle and spins the race car)
    grip_scale: float = 0.87      # friction share of the speed reference (make_plan_a)
    cautious_grip_scale: float | None = 0.85  # grip_scale while opponents are observed or
                                  # the controller is late (at most grip_scale; None: same)
    cautious_brake_limit: float | None = 0.5  # brake_limit likewise (at most brake_limit)
    cautious_delay: float | None = 0.05  # s: delay (t_a + computation-time bound) from which
                                  # the cautious settings apply fully (linear blend from 0;
                                  # None: delays do not matter, only opponents)
    profile_brake: float | None = None  # brake share of the speed reference (None: brake_limit)
    profile_axles: bool = True    # speed reference from the axles' friction ellipses at
                                  # grip_scale · μ (driven axle, brake balance, load
                                  # transfer; False: the point mass)
    max_tightening: float = 0.75
    delay_gain_share: bool = True    # full mode: the tube gain scaled down to the share its
                                     # loop stays damped with behind the known t_a
                                     # (dartmpc.control.tube.delay_margin)
    reaction_time: float | None = 0.355  # s: reaction time T (t_a + computation-time bound
                                     # + steering lag 1/K_delta) up to which the speed
                                     # reference is driven in full; above it the reference
                                     # scales by sqrt(reaction_time / T) (None: never;
                                     # dartmpc.control.tube.delay_margin.reaction_speed_scale)
    reaction_hold: float = 2.0       # s: a cycle's reaction-time scale is the smallest of
                                     # the cycles of the last reaction_hold s (0: its own)
    fallback_shift_cycles: int = 3   # consecutive fallback cycles that may replay the last
                                     # plan; from the next one on the fallback brakes
    fallback_tube_m: float = 0.5     # m: a measured e1 this far from the replayed plan's
                                     # (beyond its tube margin) brakes at once
    max_lateral_tightening: float = 1.0
    saturating_tyres: bool = True  # magic-formula tyres identified to the limit (False:
                                   # the paper's linear tyres)
    combined_slip: bool = True    # the planned pedal scales the tyre curves (load transfer,
                                  # friction ellipse; h_cg and force split from the spec sheet)
    traction_share: float | None = 0.95  # traction limits on the pedal: share of each
                                         # axle's peak force (at its load under the load
                                         # transfer) its predicted lateral plus drive or
                                         # brake force may use; the tube feedback stays
                                         # inside them too (None: off; saturating tyres)
    traffic_rho_tolerance: float | None = None  # the QP with the obstacle layer's rows:
                                  # OSQP adapts rho when its estimate is off by this factor
                                  # (None: mpc.adaptive_rho_tolerance, as the lap QP; 3 cut the
                                  # race car's tail iterations but not the passenger car's
                                  # fallbacks: docs/tuning.md, "Plan A's traffic QP")
    cycle_budget: float | None = None  # s: wall-clock budget of a cycle; the QP gets the rest
                                       # as its time limit; a cycle out of budget is capped
                                       # (None: only mpc.max_iter; the factory sets
                                       # base.MEASURED_CYCLE_BUDGET in measured mode)

    def __post_init__(self) -> None:
        if self.lane_margin < 0 or self.speed_scale <= 0 or self.e2_max <= 0:
            raise ConfigError("PlanAConfig: lane_margin >= 0, speed_scale > 0, e2_max > 0")
        if self.pedal_rate <= 0 or self.v_max <= 0 or self.nominal_speed <= 0:
            raise ConfigError("PlanAConfig: pedal_rate, v_max, nominal_speed must be > 0")
        if self.profile_brake is not None and not 0 < self.profile_brake <= 1:
            raise ConfigError("PlanAConfig: profile_brake must lie in (0, 1] (or be null)")
        if self.cautious_delay is not None and not self.cautious_delay > 0:
            raise ConfigError("PlanAConfig: cautious_delay must be > 0 (or null)")
        for name in ("grip_scale", "cautious_grip_scale", "brake_limit", "cautious_brake_limit"):
            v = getattr(self, name)
            if v is not None and not 0 < v <= 1:
                raise ConfigError(f"PlanAConfig: {name} must lie in (0, 1]")
        if self.fallback_shift_cycles < 0 or not self.fallback_tube_m >= 0:
            raise ConfigError("PlanAConfig: fallback_shift_cycles >= 0, fallback_tube_m >= 0")
        if self.traction_share is not None and not 0 < self.traction_share <= 1:
            raise ConfigError("PlanAConfig: traction_share must lie in (0, 1] (or be null)")
        if self.cycle_budget is not None and not self.cycle_budget > 0:
            raise ConfigError("PlanAConfig: cycle_budget must be > 0 s (or null)")
        if self.reaction_time is not None and not self.reaction_time > 0:
            raise ConfigError("PlanAConfig: reaction_time must be > 0 s (or null)")
        if not 0 <= self.reaction_hold < math.inf:
            raise ConfigError("PlanAConfig: reaction_hold must be a finite number >= 0 s")
        if self.traffic_rho_tolerance is not None and not (
                1 <= self.traffic_rho_tolerance < math.inf):
            raise ConfigError(f"PlanAConfig: traffic_rho_tolerance must be a finite factor >= 1 "
                              f"(or null), got {self.traffic_rho_tolerance!r}")


def cautious_config(cfg: PlanAConfig) -> PlanAConfig:
    """``cfg`` with the settings Plan A uses while opponents are observed or while it is late:
    grip_scale and brake_limit lowered to ``cautious_grip_scale`` / ``cautious_brake_limit``
    (never raised)."""
    return replace(cfg, grip_scale=min(cfg.grip_scale, cfg.cautious_grip_scale or 1.0),
                   brake_limit=min(cfg.brake_limit, cfg.cautious_brake_limit or 1.0))


@dataclass
class _TubeEntry:
    """What Plan A derives from one tube of the schedule: ``K`` (the tube's gain without the
    progress column), ``h`` its margins, ``shares`` its delayed gain shares."""

    tube: Any
    K: NDArray
    h: Tightening
    shares: dict[tuple[int, float], float] = field(default_factory=dict)


class PlanAStrategy:
    """Plan A's solve strategy for :class:`~dartmpc.control.delay_aware.DelayAwareController`:
    the tube MPC of one cycle (module docstring), its braking plan and replay check.

    Args:
        reference: the reference line as a Track (``RacingLine.as_reference()``): its
            curvature, widths (distances to the circuit boundaries) and Frenet projection.
        speed: ``v(s)`` velocity profile on the reference (m/s), e.g. ``RacingLine.speed_at``.
        params: identified controller-model parameters.
        compensation: ``none`` | ``fixed`` | ``computation`` | ``full`` (the model's lag state
            only in ``full``).
        tube: a ``TubeSchedule`` (``at(vx, kappa) -> Tube``) or None (no tightening, LQR K).
        config: :class:`PlanAConfig`.
        e1_offset: optional ``e1_ref(s)`` (m), e.g. a planner's lateral offset.
        obstacles: optional :class:`~dartmpc.control.traffic.obstacles.ObstacleLayer`; used only in
            cycles whose observation has opponents in its range (planner reference + rows).
        pedal_gains: identified ``(K_p_drive, K_p_brake)`` (m/s² per unit pedal). The QP's
            pedal is the model's (acceleration / K_p); the plan's pedal is mapped to the car's
            pedal by these gains, and the QP bounds are the images of [−1, 1]. None: the
            one-gain model (plan pedal = QP pedal).
        cautious_speed: ``v(s)`` (m/s), the profile at ``PlanAConfig.cautious_grip_scale``
            (None: ``speed``). The reference is ``speed + w (cautious_speed − speed)`` and the
            brake limit blends likewise, with ``w = 1`` in cycles whose observation carries
            opponents and otherwise ``w = min((t_a + computation-time bound) /
            cautious_delay, 1)``: the estimator runs in every compensation mode, so all modes
            of a run drive the same reference. A late controller, or one among other cars,
            keeps a margin from the friction limit to brake and swerve.
    """

    name = "plan-a"
    fixed_period = True       # mode ``fixed`` keeps its period t_h
    replays_fallbacks = True  # a replayed or braking plan may be replayed within the limit
    #: The controller's compensation (set by it; read here: the mode and the step).
    compensation: DelayCompensation
    #: The actuation delay (s) the delay-dependent limits assume this cycle (set by the
    #: controller: its ``actuation.bound_t_a``).
    limits_t_a: Callable[[], float]
    #: Whether the cycle holds the car's speed (the speed reference at most the measured
    #: speed; set by the controller: its ``actuation.warming_up``, the yaw-rate path's
    #: warm-up on its prior).
    hold_speed: Callable[[], bool] = staticmethod(lambda: False)

    def __init__(self, reference: Any, speed: Callable[[NDArray], NDArray],
                 params: ControllerParams, *, compensation: str = "none",
                 tube: Any = None, config: PlanAConfig | None = None,
                 e1_offset: Callable[[NDArray], NDArray] | None = None,
                 obstacles: Any = None, pedal_gains: tuple[float, float] | None = None,
                 drive_rear_share: float = 1.0,
                 cautious_speed: Callable[[NDArray], NDArray] | None = None) -> None:
        self.cfg = cfg = config or PlanAConfig()
        self.obstacles = obstacles
        self.reference = reference
        self.identified = params
        self.model = model_params_for(compensation, params)
        mc = cfg.mpc
        QN, self._K_lqr = lqr_terminal(self.model, mc, cfg.nominal_speed)
        if mc.Q_N is None:
            mc = replace(mc, Q_N=tuple(map(tuple, QN)))
        if mc.dynamics_pattern is None:   # the structural zeros of discretize_batch
            mc = replace(mc, dynamics_pattern=DYNAMICS_PATTERN)
        self.mpc_cfg = mc
        self.N, self.dt = mc.N, mc.dt
        # two fixed-pattern QPs, both built once: cycles without opponents in range (laps)
        # solve the one without extra rows (the traffic rows' zeros and slacks are most of its
        # KKT system: docs/tuning.md, "Plan A"), cycles with a traffic layer the one with
        # mc.max_extra_rows rows per step (its rho adapted at cfg.traffic_rho_tolerance when
        # set)
        self.mpc = TubeMPC(replace(mc, max_extra_rows=0))
        mt = (mc if cfg.traffic_rho_tolerance is None
              else replace(mc, adaptive_rho_tolerance=cfg.traffic_rho_tolerance))
        self.mpc_traffic = (None if obstacles is None
                            else TubeMPC(mt) if mc.max_extra_rows else self.mpc)
        self.tube = tube
        self.problem = PlanAProblem(reference, speed, replace(cfg, mpc=mc), params, self.model,
                                    pedal_gains=pedal_gains, drive_rear_share=drive_rear_share,
                                    cautious_speed=cautious_speed, e1_offset=e1_offset,
                                    cautious_brake=cautious_config(cfg).brake_limit)
        self._tube_cache: dict[int, _TubeEntry] = {}
        self._lqr_shares: dict[tuple[int, float], float] = {}
        self._cache_tubes()
        self.reset()

    @property
    def pedal_gains(self) -> tuple[float, float]:
        """Model pedal per unit of the car's pedal (drive, brake)."""
        return self.problem.ped_hi, self.problem.ped_lo

    @property
    def max_replays(self) -> int:
        """Consecutive fallback cycles that may replay the last plan
        (``PlanAConfig.fallback_shift_cycles``)."""
        return self.cfg.fallback_shift_cycles

    def inject_solver_failures(self, k: int) -> None:
        """Fault injection (:mod:`dartmpc.sim.faults`): the next ``k`` QP solves fail (the
        fallback ladder runs, ``fallback_reason`` ``injected_solver_failure``)."""
        self._fail_solves += int(k)

    def reset(self) -> None:
        """Forget the QP's warm start, the injected failures and the obstacle layer's state."""
        self._fail_solves = 0                   # injected solver failures still to come
        self.measured_grip: float | None = None  # m/s², set by the controller (grip monitor)
        self._qp_t: float | None = None         # t_start of the last solved QP (dual warm start)
        self._qp_last: TubeMPC | None = None    # the QP solved then (None: forget its dual)
        # (t_start s, reaction-time scale) of the cycles within reaction_hold, the scales
        # increasing from the front (its front is the window's smallest)
        self._late: deque[tuple[float, float]] = deque()
        if self.obstacles is not None:
            self.obstacles.reset()

    def steering_lag(self) -> float:
        """K_delta (1/s) of the real actuator in the controller's parameters."""
        return float(self.identified.K_delta)

    #: ``tube_for(model) -> TubeSchedule`` of the calibration (set by :func:`make_plan_a`):
    #: the tube (K, Z) for a new steering lag; None: the tube stays the prior's.
    tube_for: Callable[[ControllerParams], Any] | None = None

    def set_steering_lag(self, K_delta: float) -> ControllerParams:
        """K_delta (1/s) for the model (``full`` mode; returned, for the compensation's
        prediction), the steering-rate row of the QP and, with ``tube_for``, the tube (K, Z): a model whose
        lag differs from the one the tube was built for is not the tube's model. The tube is
        rebuilt when K_delta leaves the band TUBE_K_BAND around the one it was built for (each
        rebuild may compute a disturbance set W: an estimate wandering by a few per cent
        must not trigger one per cycle)."""
        if self._tube_K is None:
            self._tube_K = self._K_built = float(self.identified.K_delta)
        self.identified = replace(self.identified, K_delta=float(K_delta))
        self.model = model_params_for(self.compensation.mode, self.identified)
        self.problem.set_params(self.identified, self.model)
        if self.tube is not None and self.tube_for is not None:
            K = float(K_delta)
            back = K == self._K_built != self._tube_K   # back to the built-for value: exact
            if back or abs(math.log(K / self._tube_K)) > math.log(TUBE_K_BAND):
                self.tube = self.tube_for(self.model)
                self._tube_K = K
                self._cache_tubes()
        return self.model

    #: K_delta (1/s) the tube in use was built for, and the one at construction (None
    #: until the first change).
    _tube_K: float | None = None
    _K_built: float | None = None

    def caution(self, delay: float, opponents: tuple = ()) -> float:
        """Weight ``w`` in [0, 1] of the cautious settings in a cycle with ``opponents`` in
        view and the known ``delay`` (s; t_a + computation-time bound): see
        ``cautious_speed``."""
        if opponents:
            return 1.0
        late = self.cfg.cautious_delay
        if late is None:
            return 0.0
        return min(delay / late, 1.0)

    def reaction_scale(self, delay: float) -> float:
        """Factor (0, 1] on the speed reference for the known ``delay`` (s; t_a +
        computation-time bound; :func:`~dartmpc.control.tube.delay_margin.reaction_speed_scale`)."""
        return reaction_speed_scale(delay, float(self.identified.K_delta), self.cfg.reaction_time)

    def held_reaction_scale(self, t_start: float, delay: float) -> float:
        """The factor on the speed reference in the cycle starting at ``t_start`` (s) with the
        known ``delay`` (s): the smallest :meth:`reaction_scale` of the cycles of the last
        ``PlanAConfig.reaction_hold`` s, this one included. The computation-time bound moves
        from cycle to cycle; followed cycle by cycle, a reaction time near the validated one
        would move the reference by several per cent per cycle (``docs/tuning.md``,
        "Delay margins"). A later controller slows at once; it speeds up again only once the
        larger delay has left the window. A non-finite ``t_start``: this cycle's own scale."""
        k = self.reaction_scale(delay)
        hold, q = self.cfg.reaction_hold, self._late
        if hold <= 0.0 or not math.isfinite(t_start):
            return k
        if q and t_start < q[-1][0]:      # time went back: a new run
            q.clear()
        while q and q[0][0] < t_start - hold:
            q.popleft()
        while q and q[-1][1] >= k:
            q.pop()
        q.append((t_start, k))
        return q[0][1]

    def counters(self) -> dict[str, Any]:
        """The obstacle layer's counters (``info["obstacles"]``), when there is one."""
        return {} if self.obstacles is None else {"obstacles": self.obstacles.counters}

    # --- internals ------------------------------------------------------------------------
    def _tube_at(self, vx: float, kappa: float) -> tuple[NDArray, Tightening]:
        if self.tube is None:
            return self._K_lqr * self._gain_share(self._lqr_shares, self._K_lqr,
                                                  self.cfg.nominal_speed, 0.0), ZERO_TIGHTENING
        e = self._tube_entry(self.tube.at(vx, kappa))
        return e.K * self._gain_share(e.shares, e.K, e.tube.vx, e.tube.kappa), e.h

    def _gain_share(self, shares: dict[tuple[int, float], float], K: NDArray, vx: float,
                    kappa: float) -> float:
        """Share of the gain ``K`` the low-level loop may apply behind the actuation delay the
        controller allows for (:attr:`limits_t_a`; ``full`` mode only;
        :mod:`dartmpc.control.tube.delay_margin`) at the operating point (``vx`` m/s,
        ``kappa`` 1/m), cached in ``shares`` (the gain's own) per (delay in low-level ticks,
        K_delta)."""
        comp = self.compensation
        if comp.mode != "full" or not self.cfg.delay_gain_share:
            return 1.0
        m = round(self.limits_t_a() / comp.step)
        if m <= 0:
            return 1.0
        key = (m, float(self.model.K_delta))
        share = shares.get(key)
        if share is None:
            x, u = operating_point(float(vx), self.model)
            A, B, _ = discretize(x, u, float(kappa), self.model, comp.step)
            share = shares[key] = delayed_gain_share(A, B, K, m)
        return share

    def prefill_gain_shares(self) -> None:
        """The delayed gain share (:meth:`_gain_share`) of every cached tube's gain (without a
        tube: the LQR gain's) at the actuation delay the limits assume now, computed here
        rather than in the first cycle at each of the schedule's operating points (~3 ms
        each: those cycles made the tail of a run with opponents). Called by the controller
        once ``compensation`` and ``limits_t_a`` are set; a share for another delay or
        K_delta is still computed when first needed."""
        if self.tube is None:
            self._tube_at(self.cfg.nominal_speed, 0.0)
        for e in self._tube_cache.values():
            self._gain_share(e.shares, e.K, e.tube.vx, e.tube.kappa)

    def _cache_tubes(self) -> None:
        """Entries for every tube of the schedule in use (no cycle computes one), and only
        those."""
        self._tube_cache.clear()
        for row in getattr(self.tube, "tubes", ()):
            for t in row:
                self._tube_entry(t)

    def _tube_entry(self, tube: Any) -> _TubeEntry:
        """Feedback gain, support-function margins and gain shares of ``tube`` (computed once
        per tube; the entry holds the tube, so its ``id`` stays its own while cached)."""
        e = self._tube_cache.get(id(tube))
        if e is None or e.tube is not tube:
            K = np.array(tube.K, dtype=float)
            K[:, I.S] = 0.0  # the low-level loop tracks speed, not time-indexed progress s
            e = self._tube_cache[id(tube)] = _TubeEntry(tube, K, tightening(tube))
        return e

    def _guess(self, t_start: float, x_init: NDArray, prev: Plan | None
               ) -> tuple[NDArray, NDArray, NDArray]:
        """Linearisation trajectory (X (N+1, 7), U (N, 2)) and u_prev for this cycle: the
        previous plan shifted, or — at the start and after a fallback — the measured state
        held along the reference at its speed.

        A fallback plan is a stale plan (or a braking plan) the car is no longer on: its
        tyres linearised there say the car cannot turn and the QP fails again
        (``docs/tuning.md``, "Plan A")."""
        stale = prev is not None and bool(prev.info.get("fallback"))
        N, dt = self.N, self.dt
        sh = None if stale else shift_plan(prev, t_start, N, dt)
        if sh is not None:
            X, U = sh   # new arrays: modified in place
            X[:, I.S] = x_init[I.S] + (X[:, I.S] - X[0, I.S])
            X[0] = x_init
            U = self.problem.to_model_pedal(U)
            return X, U, U[0].copy()
        X = np.tile(x_init, (N + 1, 1))
        v = max(x_init[I.VX], 1.0)
        X[:, I.S] = x_init[I.S] + v * dt * np.arange(N + 1)
        U = np.zeros((N, MODEL.nu))
        U[:, 0] = x_init[I.DELTA]
        return X, U, np.array([x_init[I.DELTA], 0.0])

    def solve(self, cycle: Cycle) -> Plan | SolveFailure:
        """One cycle's tube MPC (module docstring, steps 3-4) from ``cycle.x_init``."""
        t_start, x_init, opponents = cycle.t_start, cycle.x_init, cycle.obs.opponents
        X, U, u_prev = self._guess(t_start, x_init, cycle.prev)
        problem = self.problem
        lin = problem.linearise(X, U)
        K, h = self._tube_at(float(x_init[I.VX]), float(lin.kappa[0]))
        clock = cycle.clock
        clock.lap("linearise")
        w = self.caution(cycle.t_a + cycle.bound, opponents)
        late = self.held_reaction_scale(t_start, cycle.t_a + cycle.bound)
        x_ref = problem.references(lin.s, w, late)
        if self.hold_speed():
            x_ref[:, I.VX] = np.minimum(x_ref[:, I.VX], float(x_init[I.VX]))
        layer = None
        if self.obstacles is not None and opponents:
            tube = None if self.tube is None else self.tube.at(float(x_init[I.VX]),
                                                                float(lin.kappa[0]))
            clock.lap("bounds")
            layer = self.obstacles.step(opponents, cycle.obs.t, t_start, x_init, X, tube,
                                        clock=clock)
            if layer is not None:
                # the planner slows down for traffic; it never exceeds the speed profile
                # (its candidates hold a speed target from s_0 into the next corner)
                x_ref[:, I.E1] = layer.e1_ref
                x_ref[:, I.VX] = np.minimum(layer.v_ref, x_ref[:, I.VX])
        traction = problem.traction_limits(*lin.forces) if lin.forces else None
        d = problem.assemble(x_init, lin, u_prev, h, w, x_ref, layer, traction)
        qp = self.mpc if layer is None else self.mpc_traffic
        if qp is not self._qp_last:   # its multipliers are from another stretch of road
            qp.reset_warm_start()
        shift = 0 if self._qp_t is None else max(0, round((t_start - self._qp_t) / self.dt))
        clock.lap("bounds")
        left = clock.remaining(self.cfg.cycle_budget)
        if left is not None and left <= 0.0:
            return SolveFailure("cycle budget spent", "capped", capped=True)
        if self._fail_solves > 0:
            self._fail_solves -= 1
            return SolveFailure("injected solver failure", "injected_solver_failure")
        sol = qp.solve(d, X, U, warm_shift=shift, time_limit=left)
        self._qp_last = qp
        clock.lap("qp")
        if not sol.ok:
            return SolveFailure(sol.message, "capped" if sol.capped else "qp_failed",
                                infeasible=sol.infeasible, capped=sol.capped,
                                qp_ms=sol.solve_ms, iterations=sol.iterations)
        self._qp_t = t_start
        infeasible = sol.soft_active > 0
        info = {"status": sol.message, "qp_ms": sol.solve_ms, "iterations": sol.iterations,
                "caution": w, "reaction_scale": late,
                "tube_e1": min(h.e1, self.cfg.max_lateral_tightening),
                "slack": sol.slack_max, "soft_active": sol.soft_active,
                "infeasible": infeasible, "fallback": False}
        # the traction limits (car pedal) bound what the tube feedback adds to the pedal
        span = None
        if traction is not None:
            span = np.empty((traction[0].shape[0], 2))
            np.clip(traction[0] / problem.ped_lo, -1.0, 0.0, out=span[:, 0])
            np.minimum(d.u_ub[:, 1] / problem.ped_hi, 1.0, out=span[:, 1])
        return Plan(t_start=t_start, dt=self.dt, u=problem.to_car_pedal(sol.u), x=sol.x, K=K,
                    info=info, pedal_range=span)

    def may_replay(self, x: NDArray, x_nom: NDArray) -> bool:
        """Whether state ``x`` lies laterally within the tube of a replayed nominal ``x_nom``
        (``|Δe1|`` ≤ its tube margin + ``fallback_tube_m``)."""
        _, h = self._tube_at(float(x_nom[I.VX]), 0.0)
        return abs(float(x[I.E1] - x_nom[I.E1])) <= h.e1 + self.cfg.fallback_tube_m

    def braking_plan(self, t_start: float, x_init: NDArray | None, delta: float,
                     info: dict) -> Plan:
        """Braking along the line from ``x_init`` as hard as the friction circle allows
        (:meth:`braking_profile`); steering = curvature feed-forward + the tube's feedback on
        the lane (``info["braking"]`` ``line``). Where the profile finds the line lost at the
        car's position, and with no state: braking in a straight line (steering 0, the pedal at
        −``brake_limit``, −1 without a state; no nominal states: the low level adds no
        feedback; ``straight``): all the grip goes to the brake, the lowest impact speed
        (``delta`` unused)."""
        N, dt, p = self.N, self.dt, self.model
        if x_init is None:
            return Plan(t_start=t_start, dt=dt, u=np.tile([0.0, -1.0], (N, 1)), info=info)
        v, s, kap, pedal, lost = self.braking_profile(float(x_init[I.VX]), float(x_init[I.S]))
        if lost:   # the line cannot be held: brake in a straight line, no feedback to the line
            info["braking"] = "straight"
            return Plan(t_start=t_start, dt=dt, u=np.tile([0.0, -self.cfg.brake_limit], (N, 1)),
                        info=info)
        info["braking"] = "line"
        delta_ff = np.clip((p.lf + p.lr) * kap, -self.identified.delta_max,
                           self.identified.delta_max)
        X = np.zeros((N + 1, MODEL.nx))
        X[:, I.VX], X[:, I.S], X[:, I.DELTA] = v, s, delta_ff
        U = np.column_stack([delta_ff[:N], pedal])
        K, _ = self._tube_at(float(v[0]), float(kap[0]))
        return Plan(t_start=t_start, dt=dt, u=U, x=X, K=K, info=info)

    def grip(self) -> float:
        """The acceleration (m/s²) the braking plan may ask of the tyres:
        ``PlanAConfig.grip_scale`` × the identified grip
        (:func:`~dartmpc.control.grip.identified_grip`), at most the measured grip
        :attr:`measured_grip` (m/s², None: not measured low)."""
        a = self.cfg.grip_scale * identified_grip(self.identified)
        return a if self.measured_grip is None else min(a, self.measured_grip)

    def braking_profile(self, v0: float, s0: float) -> tuple[NDArray, NDArray, NDArray,
                                                             NDArray, bool]:
        """The braking plan's speeds ``v`` (m/s, N+1), line positions ``s`` (m, N+1),
        curvatures ``κ(s)`` (1/m, N+1), car pedals (N) from speed ``v0`` at ``s0`` and
        whether the line is lost already at ``s0``.

        Each step decelerates by what the friction circle leaves beside the line's lateral
        acceleration v²κ: ``a = sqrt(a_g² − (v²κ)²)`` with ``a_g`` = :meth:`grip` (none when
        the corner alone takes it all: steering first), the drag ``K_f v`` included, the
        pedal at most ``PlanAConfig.brake_limit`` (full braking saturates the unloaded rear
        axle). The deceleration grows as the speed falls, so this greedy profile is the
        lowest speed at every point of the line a car that keeps the line can reach. Where
        v²κ exceeds the whole grip (``a_g`` / ``grip_scale``, or the measured grip) the line
        is lost there whatever the pedal: the step brakes with all of ``a_g``."""
        N, dt, p = self.N, self.dt, self.model
        a_g, brake = self.grip(), float(self.problem.ped_lo) * p.K_p
        a_lost = (a_g / self.cfg.grip_scale if self.measured_grip is None
                  else min(a_g / self.cfg.grip_scale, self.measured_grip))
        v, s, kap = np.empty(N + 1), np.empty(N + 1), np.empty(N + 1)
        pedal = np.empty(N)
        v[0], s[0], lost = max(v0, 0.0), s0, False
        ref = self.reference
        for k in range(N + 1):
            kap[k] = float(ref.curvature(ref.wrap(s[k])))
            if k == N:
                break
            a_lat = v[k] * v[k] * abs(kap[k])
            lost = lost or (k == 0 and a_lat > a_lost)
            a_free = (a_g if a_lat > a_lost
                      else math.sqrt(max(a_g * a_g - a_lat * a_lat, 0.0)))
            share = min(max(a_free - p.K_f * v[k], 0.0) / brake, self.cfg.brake_limit)
            pedal[k] = -share
            v[k + 1] = max(v[k] - dt * (brake * share + p.K_f * v[k]), 0.0)
            s[k + 1] = s[k] + 0.5 * (v[k] + v[k + 1]) * dt
        return v, s, kap, pedal, lost

class PlanAController(DelayAwareController):
    """Plan A: the :class:`~dartmpc.control.delay_aware.DelayAwareController` with
    :class:`PlanAStrategy` (Controller protocol). The arguments are the strategy's, plus ``t_a``
    (s, the actuation delay the controller assumes) and ``estimator`` (the computation-time
    bound estimator, ``dartmpc.delay``; default ``DEFAULT_ESTIMATOR``)."""

    solver: PlanAStrategy

    def __init__(self, reference: Any, speed: Callable[[NDArray], NDArray],
                 params: ControllerParams, *, compensation: str = "none", t_a: float = 0.0,
                 estimator: Any = None, **strategy: Any) -> None:
        super().__init__(PlanAStrategy(reference, speed, params, compensation=compensation,
                                       **strategy),
                         reference, compensation=compensation, t_a=t_a, estimator=estimator)
        self.solver.prefill_gain_shares()

    def inject_solver_failures(self, k: int) -> None:
        """Fault injection (:mod:`dartmpc.sim.faults`): the next ``k`` QP solves fail."""
        self.solver.inject_solver_failures(k)


def plan_a_from_racing_line(line: Any, params: ControllerParams, **kw: Any) -> PlanAController:
    """Plan A on a ``RacingLine``: reference ``line.as_reference()``, speed ``line.speed_at``."""
    return PlanAController(line.as_reference(), line.speed_at, params, **kw)



def _split_config(config: Mapping[str, Any]) -> tuple[PlanAConfig, bool]:
    """PlanAConfig (MPCConfig keys allowed at top level) and the ``tube`` switch."""
    cfg = dict(config)
    use_tube = cfg.pop("tube", True)
    if not isinstance(use_tube, bool):
        raise ConfigError(f"plan-a setting 'tube' must be true or false, got {use_tube!r}")
    plan_names = {f.name for f in fields(PlanAConfig)} - {"mpc"}
    mpc_names = {f.name for f in fields(MPCConfig)}
    unknown = set(cfg) - plan_names - mpc_names
    if unknown:
        raise ConfigError(f"unknown plan-a setting(s) {sorted(unknown)} "
                          f"(known: tube, {', '.join(sorted(plan_names | mpc_names))})")
    mpc = build_settings(MPCConfig, {k: v for k, v in cfg.items() if k in mpc_names},
                         "plan-a")
    plan_kw = {k: v for k, v in cfg.items() if k in plan_names}
    return build_settings(PlanAConfig, plan_kw | {"mpc": mpc}, "plan-a"), use_tube


def _tube_schedule(calibration: Any, params: ControllerParams, dt: float) -> Any:
    """The calibration's tube sets for the model ``params`` at MPC step ``dt`` (s)."""
    if not hasattr(calibration, "tube_schedule"):
        raise ConfigError("Plan A's tube needs a calibration (dartmpc.calibration) with its "
                          "disturbance sets, not a plain mapping; or set tube: false")
    return calibration.tube_schedule(params, dt)


def plan_a_settings(config: Mapping[str, Any] | None, compute_delay: str | None = None
                    ) -> tuple[PlanAConfig, bool, float, Any]:
    """``(PlanAConfig, tube, e1_offset, obstacles)`` of a flat ``plan-a`` ``config`` (a
    ``measured`` ``compute_delay`` sets ``cycle_budget`` unless given), validated without
    building anything (:func:`dartmpc.control.registry.check_settings`; the obstacle
    settings' values too)."""
    from dartmpc.control.traffic.obstacles import ObstacleConfig

    rest = dict(config or {})
    rest.setdefault("cycle_budget", default_cycle_budget(compute_delay))
    obstacles_cfg = rest.pop("obstacles", {})
    offset = float(check_number(rest.pop("e1_offset", 0.0), "plan-a setting 'e1_offset' (m)",
                                lo=-100.0, hi=100.0))
    cfg, use_tube = _split_config(rest)
    if obstacles_cfg is not False:
        ObstacleConfig.from_mapping(obstacles_cfg)
    return cfg, use_tube, offset, obstacles_cfg


def make_plan_a(*, reference: Any, racing_line: Any, vehicle: Any, identified: Mapping,
                compensation: str, actuation_delay: float, config: Mapping[str, Any],
                compute_delay: str | None = None, **_: Any) -> PlanAController:
    """Registry factory (keyword arguments of :func:`dartmpc.control.registry.make_controller`).

    ``identified`` is the calibration (:class:`dartmpc.calibration.Calibration`): the model,
    and the tube (K, Z) from its disturbance set W for the mode's model; the speed profile
    from its limits (:func:`profile_vehicle`). ``config``: PlanAConfig / MPCConfig field names, plus ``tube: false`` to run
    without tightening (own LQR gain), ``e1_offset`` (m, constant lateral reference, e.g. the
    right lane of a road) and ``obstacles`` (:class:`~dartmpc.control.traffic.obstacles.ObstacleConfig`
    keys, or false to ignore opponents; default: the layer with default settings). With a
    ``measured`` ``compute_delay`` the cycle has a wall-clock budget
    (:data:`~dartmpc.control.base.MEASURED_CYCLE_BUDGET`) unless ``config`` sets
    ``cycle_budget``.
    """
    from dartmpc.control.traffic.obstacles import obstacle_layer_for

    cfg, use_tube, offset, obstacles_cfg = plan_a_settings(config, compute_delay)
    spec = ({"h_cg": vehicle.h_cg, "drive_front_share": vehicle.drive_front_share,
             "brake_front_share": vehicle.brake_front_share}
            if cfg.combined_slip and cfg.saturating_tyres else {})
    params = ControllerParams.from_identification(identified,
                                                  saturating=cfg.saturating_tyres, **spec)
    model = model_params_for(compensation, params)
    tube = _tube_schedule(identified, model, cfg.mpc.dt) if use_tube else None
    car, steer_rate = profile_vehicle(vehicle, identified)
    speed = _speed_reference(racing_line, car, cfg, steer_rate)
    careful = cautious_config(cfg)
    cautious = speed if careful == cfg else _speed_reference(racing_line, car, careful,
                                                             steer_rate)
    # the obstacle layer's region backend (the iris import: most of a build from a cached
    # calibration) loads at construction only where a cycle's wall-clock time counts (a cycle
    # budget, i.e. ``measured`` compute delays); otherwise at the first cycle with an opponent
    # in range, and never on a car that meets none. The planner's compiled kernels (numba's
    # cache, tens of ms) load at construction always (issue 19)
    layer = None if obstacles_cfg is False else obstacle_layer_for(
        reference, lambda s: cfg.speed_scale * np.asarray(cautious(s), dtype=float), params,
        cfg.mpc, obstacles_cfg, d_ref=offset, warm_up=cfg.cycle_budget is not None)
    e1_offset = None if offset == 0.0 else (lambda s: np.full(np.shape(s), offset))
    ctrl = PlanAController(reference, speed, params, compensation=compensation,
                           t_a=actuation_delay, tube=tube, config=cfg, e1_offset=e1_offset,
                           obstacles=layer, pedal_gains=calibrated_gains(identified),
                           drive_rear_share=1.0 - float(vehicle.drive_front_share),
                           cautious_speed=None if cautious is speed else cautious)
    if tube is not None:
        ctrl.solver.tube_for = lambda m: _tube_schedule(identified, m, cfg.mpc.dt)
    return ctrl


def _speed_reference(line: Any, vehicle: Any, cfg: PlanAConfig,
                     steer_rate: float = float("inf")) -> Callable[[NDArray], NDArray]:
    """The racing line's velocity profile recomputed with the braking the controller uses
    (``profile_brake``, default ``brake_limit``), ``grip_scale`` · μ and the steering rate
    ``steer_rate`` (rad/s); on a closed line periodic on the reference's arc length."""
    from dartmpc.planning.velocity import line_speed_profile

    brake = cfg.brake_limit if cfg.profile_brake is None else cfg.profile_brake
    return line_speed_profile(line, vehicle, grip=cfg.grip_scale, brake=brake,
                              axles=cfg.profile_axles, steer_rate=steer_rate,
                              length=float(line.as_reference().length))
