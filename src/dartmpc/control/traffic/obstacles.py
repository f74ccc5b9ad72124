"""Obstacles and traffic in Plan A: Frenet planner reference, convex region and collision CBFs.

:class:`ObstacleLayer` runs inside :class:`~dartmpc.control.controllers.plan_a.PlanAController` once per
cycle when the observation carries opponents (``Observation.opponents``, reference Frenet
frame: ``s`` arc length (m), ``e`` lateral offset (m, + left), ``vs``/``ve`` (m/s)). Without
opponents in range it returns None and Plan A runs exactly as without the layer. One step:

1. opponents within ``[-range_behind, range_ahead + range_time · v]`` (m) of the ego's
   (shifted) ``s`` are kept; they are predicted from the observation time ``t_obs`` to the
   plan's times (``t_start - t_obs`` is the compensation's look-ahead): at constant velocity
   (the paper), plus — with ``brake_prediction`` — a deceleration seen between two
   consecutive observations (m/s², from the change of ``vs``), held to standstill
   (constant velocity alone predicts a braking opponent too fast: ``docs/tuning.md``,
   "Obstacle layer"). The lateral velocity decays with ``lateral_tau`` (an opponent keeping its lane drifts in the
   racing line's frame only while the line crosses the road);
2. the Werling planner (:mod:`dartmpc.planning.frenet`) runs from the shifted ego state; its
   best collision-free candidate gives the MPC references ``e1_ref(s_k)``, ``v_ref(s_k)`` at
   the nominal's ``s_k`` (Plan A caps ``v_ref`` by its own speed profile). The paths keep
   a speed-dependent extra lateral clearance (``pass_margin_time``). A braking plan
   (``no_free_candidate``) is counted; it is steered beside the nearest opponent ahead
   (``escape_duration``): behind a car that brakes harder than the ego can, braking in lane
   leaves no room, braking while sidestepping early does. After the last opponent left the
   range the planner keeps giving the references (without opponents) until the ego is back
   near ``d_ref``, so the MPC does not snap back to its lane reference at speed;
3. the convex region {A [s, e1]ᵀ ≤ b} (:mod:`dartmpc.planning.region`) around the ego and the
   planned path when every opponent in range is static (moving ones: see ``region_horizon``),
   footprints inflated by the ego's half size, a
   margin and the tube's support in s and e1 (so the region bounds the *nominal* position; the
   lane is pulled in by the same lateral amount). Its rows become the discrete region CBF
   ``h_i(z_k) ≥ (1 − γ)^k h_i(z̄_0)`` on the steps the swept boxes cover. A region failure
   (no free seed, solver error) is counted; the cycle then uses the collision rows only;
4. per opponent in range, the linearised collision CBF around the nominal trajectory (the
   previous plan shifted to this cycle), ``h = ((s − s_o)/d_s)² + ((e1 − e_o)/d_e)² − 1`` with
   the footprint-covering ellipse (:func:`dartmpc.control.traffic.cbf.safe_distances`), unrolled onto
   single steps; each row ``a ᵀ x̄_k ≤ b`` is tightened by the tube, ``b − h_Z(a)``;
5. all rows packed into the QP's fixed ``(N, M, 7)`` extra-row layout (tightest first).

The CBF rate is ``1 − γ = exp(−λ Δt)`` with ``cbf_lambda`` λ (1/s) and the MPC step Δt.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dartmpc.compiled import kernel_module
from dartmpc.control.base import StageClock
from dartmpc.control.traffic.cbf import (
    StepRows,
    collision_step_rows,
    gamma_from_lambda,
    pack_step_rows,
    region_step_rows,
    safe_distances,
)
from dartmpc.errors import ConfigError, SolverError
from dartmpc.track.track import Track
from dartmpc.planning.frenet import FrenetPlan, FrenetPlanner, FrenetPlannerParams, FrenetState
from dartmpc.planning.prediction import (
    Prediction,
    constant_velocity_arrays,
    opponent_arrays,
    signed_gap,
    time_grid,
)
from dartmpc.planning.region import (
    Box,
    ConvexRegion,
    LaneBounds,
    convex_region,
    opponent_boxes,
    preload_iris,
)
from dartmpc.validate import build_settings

E1, DE1, E2, VX, S = 0, 1, 2, 4, 5  # controller-state indices (dartmpc.control.model.dynamics)


def default_backend() -> str:
    """``iris`` when pydrake is installed, else the built-in ``halfplane``."""
    return "iris" if importlib.util.find_spec("pydrake") is not None else "halfplane"


@dataclass(frozen=True)
class ObstacleConfig:
    """Settings of :class:`ObstacleLayer` (m, s, 1/s).

    backend: ``iris`` | ``halfplane`` | None (= :func:`default_backend`); range_ahead /
    range_behind / range_time: opponents within ``[-range_behind, range_ahead + range_time v]``
    of the ego are handled; window_back / window_ahead: the region's s window, ahead grown by
    the distance of one MPC horizon at the current speed; margin_s / margin_e: clearance added
    to the ego's half size in the region and to the collision ellipse; region_horizon: time the
    moving opponents are swept over for the region (its rows act on those steps only); the
    default 0 builds no region while a moving opponent is in range (a box swept from its
    current position blocks the road behind a car that drives away; ``docs/tuning.md``,
    "Obstacle layer") and leaves those cycles to the time-varying collision CBF;
    seed_time: with only static opponents in range the region is grown from the planned
    path's point this far ahead (s; the ego's position when that point is not free), so it
    follows the plan around the obstacle (the ``halfplane`` backend keeps the ego's own
    position in it too when it can, see :func:`~dartmpc.planning.region.convex_region`'s
    ``contain_se``); with moving ones it is grown from the ego;
    static_speed: opponents slower than this are static (region over the whole horizon);
    brake_prediction: extrapolate an observed deceleration (see the module docstring; False =
    constant velocity only); brake_threshold / max_decel: decelerations below the threshold
    are ignored (the reference's geometry alone changes ``vs`` a little in corners), larger
    ones capped (m/s²); lateral_tau: the observed lateral velocity ``ve`` decays with this time
    constant (s; 0 = held): an opponent keeping its lane still drifts in the racing line's
    frame where the line crosses the road (extrapolated over the planner's horizon it makes
    paths through the opponent look free; ``docs/tuning.md``, "Obstacle layer");
    pass_margin_time: extra lateral clearance of the planner's paths per m/s of the ego's
    speed (s; 0.03 → 1.5 m at 50 m/s, 0.36 m at 12 m/s): at speed the planner otherwise picks
    passes that are free by centimetres, which the MPC cannot follow once the plan shifts;
    escape_duration: when the planner finds no free candidate, its braking plan is steered
    beside the nearest opponent ahead over this time (s; 0 = brake in lane, see ``_escape``);
    release_tol: after the last opponent left the range the layer keeps planning (without
    opponents) until the ego is back within this distance (m) of ``d_ref``;
    cbf_lambda: CBF decay rate; planner: FrenetPlannerParams overrides (footprint from the
    controller; ``d_ref`` defaults to the controller's lane offset; the clearances
    ``margin_s``/``margin_e`` default to half the excess of the collision ellipse over the two
    boxes, ``horizon`` to 5 s and ``lat_durations`` to (2, 3, 4) s).
    """

    backend: str | None = None
    range_ahead: float = 60.0
    range_behind: float = 15.0
    range_time: float = 2.0
    window_back: float = 5.0
    window_ahead: float = 15.0
    margin_s: float = 0.5
    margin_e: float = 0.2
    region_horizon: float = 0.0
    seed_time: float = 0.5
    static_speed: float = 0.5
    brake_prediction: bool = True
    brake_threshold: float = 3.0
    max_decel: float = 15.0
    lateral_tau: float = 1.0
    pass_margin_time: float = 0.03
    escape_duration: float = 3.0
    release_tol: float = 0.3
    cbf_lambda: float = 3.0
    planner: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.backend not in (None, "iris", "halfplane"):
            raise ConfigError(f"obstacles.backend must be iris or halfplane, got {self.backend!r}")
        for name in ("range_ahead", "range_behind", "range_time", "window_back", "window_ahead",
                     "margin_s", "margin_e", "region_horizon", "seed_time", "static_speed",
                     "brake_threshold", "max_decel", "lateral_tau", "pass_margin_time",
                     "escape_duration", "release_tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ConfigError(f"obstacles.{name} must be a number >= 0, got {v!r}")
        if not self.cbf_lambda > 0:
            raise ConfigError(f"obstacles.cbf_lambda must be > 0, got {self.cbf_lambda!r}")
        known = {f.name for f in fields(FrenetPlannerParams)} - {"ego_length", "ego_width"}
        bad = set(self.planner) - known
        if bad:
            raise ConfigError(f"unknown obstacles.planner setting(s) {sorted(bad)} "
                              f"(known: {', '.join(sorted(known))})")

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any] | None) -> ObstacleConfig:
        """From a scenario's ``controller_config.obstacles`` mapping (unknown keys: ConfigError)."""
        m = dict(m or {})
        known = {f.name for f in fields(cls)}
        bad = set(m) - known
        if bad:
            raise ConfigError(f"unknown obstacles setting(s) {sorted(bad)} "
                              f"(known: {', '.join(sorted(known))})")
        planner = m.pop("planner", None) or {}
        if not isinstance(planner, Mapping):
            raise ConfigError("obstacles.planner must be a mapping")
        planner = {k: (tuple(v) if isinstance(v, list) else v) for k, v in planner.items()}
        return build_settings(cls, m | {"planner": planner}, "obstacles")


@dataclass(frozen=True)
class ObstacleStep:
    """What one cycle of the layer hands the MPC (N = horizon, M = extra rows per step).

    ``e1_ref``, ``v_ref`` (N+1,): references at the nominal's steps (m, m/s); ``extra_A``
    (N, M, 7), ``extra_b`` (N, M): rows ``a ᵀ x̄_k ≤ b`` for k = 1..N; ``plan``: the planner's
    choice; ``region``: the convex region (None after a failure); ``n_opponents`` in range.
    """

    e1_ref: NDArray
    v_ref: NDArray
    extra_A: NDArray
    extra_b: NDArray
    plan: FrenetPlan
    region: ConvexRegion | None
    n_opponents: int


@dataclass(frozen=True)
class RegionSnapshot:
    """The planning picture of one cycle, for the paper-style region figure (Frenet frame)."""

    t: float
    ego_se: NDArray
    planned_se: NDArray
    region: ConvexRegion
    obstacles: tuple[Box, ...]
    lane: LaneBounds
    inflate: tuple[float, float]
    window: tuple[float, float]
    gap: float


class ObstacleLayer:
    """Per-cycle obstacle handling of Plan A (see the module docstring).

    Args:
        reference: the controller's reference line as a Track (curvature, widths, wrap).
        speed: reference speed ``v(s)`` (m/s) the planner aims for (Plan A's scaled profile).
        ego_length, ego_width: the ego footprint (m).
        N, dt: MPC horizon steps and step (s); max_rows: the QP's extra rows per step.
        config: :class:`ObstacleConfig`; d_ref: lateral offset the planner prefers (m), unless
            ``config.planner`` sets ``d_ref``.
        warm_up: load the region backend (``iris``: pydrake's import, a fraction of a second
            to seconds) now, not at the first cycle with an opponent. The planner's compiled
            kernels (numba's cache, tens of ms) load at construction either way: otherwise
            the first cycle with an opponent in range pays that load in its planner stage
            (issue 19: overtake-turn's first cycle).
    """

    def __init__(self, reference: Any, speed: Callable[[NDArray], NDArray], *,
                 ego_length: float, ego_width: float, N: int, dt: float, max_rows: int,
                 config: ObstacleConfig | None = None, d_ref: float = 0.0,
                 warm_up: bool = True) -> None:
        if max_rows < 1:
            raise ConfigError("the obstacle layer needs max_extra_rows >= 1 in the MPC")
        self.cfg = cfg = config or ObstacleConfig()
        self.reference = reference
        self.L = float(reference.length) if getattr(reference, "closed", False) else None
        self.ego_length, self.ego_width = float(ego_length), float(ego_width)
        self.N, self.dt, self.max_rows = int(N), float(dt), int(max_rows)
        self.backend = cfg.backend or default_backend()
        if self.backend == "iris" and warm_up:
            preload_iris()   # the import (seconds) at construction, not in the first cycle
        self.gamma = gamma_from_lambda(cfg.cbf_lambda, dt)
        # the covering ellipse exceeds the box sum by (sqrt 2 - 1) of it (+ margin) on the axes;
        # longitudinally half of that keeps the planner's paths near the ellipse without a dead
        # zone at its corners (where the box is stricter than the ellipse); laterally the full
        # excess (+ the margin again, for the tube): a passing plan with less lateral room than
        # the ellipse's is cut by the collision CBF only when alongside; a longer look-ahead
        # than the planner's default starts evasive manoeuvres early enough (docs/tuning.md,
        # "Obstacle layer")
        k = np.sqrt(2.0) - 1.0
        clear = {"margin_s": 0.5 * k * self.ego_length + cfg.margin_e,
                 "margin_e": k * self.ego_width + 2.0 * cfg.margin_e,
                 "horizon": 5.0, "lat_durations": (2.0, 3.0, 4.0),
                 "speed_factors": (0.0, 0.4, 0.55, 0.7, 0.85, 1.0),
                 "lon_durations": (2.0, 4.0, 6.0)}
        params = FrenetPlannerParams(**{"d_ref": float(d_ref), **clear, **dict(cfg.planner),
                                        "ego_length": self.ego_length,
                                        "ego_width": self.ego_width})
        self.planner = FrenetPlanner(reference, speed, params, track_length=self.L,
                                     warm_up=True)
        self._planner_params = params
        self._t_mpc = dt * np.arange(self.N + 1)
        self._margins: dict[int, tuple[Any, float, float]] = {}   # id(tube) -> its margins
        # the collision rows in one compiled loop (None: numpy path; collision_step_rows'
        # decay (1 - gamma)^k, k = 1..N, the same array every cycle)
        self._rows_kernel = _rows_kernel() if 0.0 < self.gamma <= 1.0 else None
        self._decay = (1.0 - self.gamma) ** np.arange(1, self.N + 1)
        self.reset()

    def reset(self) -> None:
        """Forget the counters and the stored region snapshot."""
        self._counts = {"obstacle_cycles": 0, "no_free_candidate_cycles": 0,
                        "region_failures": 0}
        self.snapshot: RegionSnapshot | None = None
        self._last_obs: tuple[float, NDArray] | None = None   # (t_obs, vs of every opponent)
        self._engaged = False   # a plan around opponents is being followed (see _release)

    @property
    def counters(self) -> dict[str, int]:
        """Cycles with opponents in range, planner braking cycles, region failures."""
        return dict(self._counts)

    def in_range(self, opponents: Sequence[Any], s0: float, v0: float) -> list[Any]:
        """Opponents whose centre lies within the handled range around the ego's ``s0`` (m)."""
        c = self.cfg
        ahead = c.range_ahead + c.range_time * max(v0, 0.0)
        return [o for o in opponents
                if -c.range_behind <= float(signed_gap(o.s, s0, self.L)) <= ahead]

    def step(self, opponents: Sequence[Any], t_obs: float, t_start: float, x_init: NDArray,
             x_nom: NDArray, tube: Any = None, clock: StageClock | None = None
             ) -> ObstacleStep | None:
        """References and extra rows of one cycle, or None without opponents in range.

        ``opponents`` observed at ``t_obs`` (s); the plan starts at ``t_start`` from the
        (shifted) controller state ``x_init`` (7,); ``x_nom`` (N+1, 7) is the linearisation
        trajectory (previous nominal shifted, ``x_nom[0] = x_init``, s unwrapped); ``tube``
        (``support(dirs)``) tightens the rows, None = no tightening. ``clock`` (optional)
        receives the stages ``planner`` (Frenet planner), ``region`` (convex free space) and
        ``traffic`` (prediction and CBF rows).
        """
        clock = clock or StageClock()
        s0, v0 = float(x_init[S]), float(x_init[VX])
        decel = self._decelerations(opponents, float(t_obs))
        keep = set(map(id, self.in_range(opponents, s0, v0)))
        idx = [i for i, o in enumerate(opponents) if id(o) in keep]
        if not idx:
            released = self._release(x_init, x_nom)
            clock.lap("planner")
            return released
        near = [opponents[i] for i in idx]
        self._counts["obstacle_cycles"] += 1
        cfg = self.cfg
        lead = max(float(t_start) - float(t_obs), 0.0)
        pred_plan, pred = self._predict_on(near, decel[idx], lead + self.planner.t,
                                           lead + self._t_mpc)

        state = self._frenet_state(x_init)
        base = self._planner_params
        self.planner.params = replace(base, margin_e=base.margin_e
                                      + cfg.pass_margin_time * max(v0, 0.0))
        clock.lap("traffic")
        plan = self.planner.plan(state, prediction=pred_plan)
        self._counts["no_free_candidate_cycles"] += int(plan.no_free_candidate)
        if plan.no_free_candidate and cfg.escape_duration > 0:
            plan = self._escape(plan, state, pred_plan)
        clock.lap("planner")
        e1_ref, v_ref = (np.asarray(r, dtype=float) for r in plan.refs(x_nom[:, S]))

        h_s, h_e = (0.0, 0.0) if tube is None else self._tube_margins(tube)
        parts = [self._collision_rows(pred, x_nom, tube)]
        clock.lap("traffic")
        region = self._region(pred, plan, x_init, x_nom, (h_s, h_e), t_start)
        clock.lap("region")
        if region is not None:
            parts.append(self._region_rows(region, pred, x_nom))
        rows = pack_step_rows(parts, self.max_rows, x_nom)
        self._engaged = True
        clock.lap("traffic")
        return ObstacleStep(e1_ref, v_ref, rows.A, rows.b, plan, region, len(near))

    def _release(self, x_init: NDArray, x_nom: NDArray) -> ObstacleStep | None:
        """After the last opponent left the range: while the ego is still more than
        ``release_tol`` (m) off the planner's ``d_ref``, a plan without opponents (a smooth
        return within the planner's limits) instead of None (the MPC's step back to its own
        lane reference at speed spins the car: ``docs/tuning.md``, "Obstacle layer")."""
        d_ref = self.planner.params.d_ref
        if not self._engaged or abs(float(x_init[E1]) - d_ref) <= self.cfg.release_tol:
            self._engaged = False
            return None
        plan = self.planner.plan(self._frenet_state(x_init))
        if plan.no_free_candidate:
            self._engaged = False
            return None
        s_nom = x_nom[:, S]
        rows = pack_step_rows([], self.max_rows, x_nom)
        return ObstacleStep(np.asarray(plan.e1_ref(s_nom), dtype=float),
                            np.asarray(plan.v_ref(s_nom), dtype=float), rows.A, rows.b,
                            plan, None, 0)

    # --- internals ------------------------------------------------------------------------
    def _tube_margins(self, tube: Any) -> tuple[float, float]:
        """The tube's support along +s and +e1 (m), computed once per tube (a tube does not
        change; the entry holds it, so its ``id`` stays its own while cached)."""
        hit = self._margins.get(id(tube))
        if hit is None or hit[0] is not tube:
            if len(self._margins) > 256:   # schedules rebuilt for new steering lags
                self._margins.clear()
            h = np.asarray(tube.support(np.eye(7)[[S, E1]]), float).reshape(2)
            hit = self._margins[id(tube)] = (tube, float(h[0]), float(h[1]))
        return hit[1], hit[2]

    def _decelerations(self, opponents: Sequence[Any], t_obs: float) -> NDArray:
        """Per opponent the deceleration (m/s², >= 0) seen since the previous observation
        (0 without one, with another opponent count, or with ``brake_prediction`` off)."""
        vs = np.array([float(o.vs) for o in opponents])
        last, self._last_obs = self._last_obs, (t_obs, vs)
        if not self.cfg.brake_prediction or last is None or last[1].shape != vs.shape:
            return np.zeros(vs.size)
        dt = t_obs - last[0]
        if not dt > 1e-6:
            return np.zeros(vs.size)
        a = (last[1] - vs) / dt
        return np.where(a >= self.cfg.brake_threshold, np.minimum(a, self.cfg.max_decel), 0.0)

    def _predict_on(self, near: Sequence[Any], decel: NDArray, *grids: NDArray
                    ) -> tuple[Prediction, ...]:
        """:meth:`_predict` on each time grid (s), from one prediction on all their times
        at once (elementwise in time, so each the same as its own; the grids are validated
        as :meth:`_predict` does, each must be ascending)."""
        for g in grids:
            time_grid(g)
        t = np.concatenate(grids)
        s, e, vs, ve, length, width = self._predicted(near, decel, t)
        out, start = [], 0
        for g in grids:
            cols = slice(start, start + g.size)
            start += g.size
            out.append(Prediction(t=g, s=s[:, cols], e=e[:, cols], vs=vs[:, cols],
                                  ve=ve[:, cols], length=length, width=width,
                                  track_length=self.L))
        return tuple(out)

    def _predict(self, near: Sequence[Any], decel: NDArray, t: NDArray) -> Prediction:
        """Constant velocity, plus each opponent's deceleration ``decel`` (m/s²) held until
        it stands; the lateral velocity decays with ``lateral_tau`` (see ObstacleConfig)."""
        t = time_grid(t)
        s, e, vs, ve, length, width = self._predicted(near, decel, t)
        return Prediction(t=t, s=s, e=e, vs=vs, ve=ve, length=length, width=width,
                          track_length=self.L)

    def _predicted(self, near: Sequence[Any], decel: NDArray, t: NDArray
                   ) -> tuple[NDArray, ...]:
        """:meth:`_predict`'s arrays ``s, e, vs, ve`` (n, T), ``length, width`` (n,) on the
        times ``t`` (T,; finite, >= 0, in any order: every operation is elementwise in
        time). Constant velocity (``predict_constant_velocity``'s arithmetic), the lateral
        decay, the held deceleration."""
        s0, e0, vs0, ve0, length, width = opponent_arrays(near)
        s, e, vs, ve = constant_velocity_arrays(s0, e0, vs0, ve0, t, self.L)
        tau = self.cfg.lateral_tau
        if tau > 0:
            decay = np.exp(-t[None, :] / tau)
            e, ve = e0[:, None] + ve0[:, None] * tau * (1.0 - decay), ve0[:, None] * decay
        if not np.any(decel > 0):
            return s, e, vs, ve, length, width
        v0 = vs0[:, None]   # = vs at any time (vs0 * 1.0)
        a = decel[:, None]
        t_stop = np.where(a > 0, v0 / np.maximum(a, 1e-9), np.inf)
        tc = np.minimum(t[None, :], t_stop)
        lost = 0.5 * a * tc**2 + v0 * (t[None, :] - tc)   # distance not driven vs. constant v
        s = s - lost
        if self.L is not None:
            s = np.mod(s, self.L)
        return s, e, np.maximum(v0 - a * t[None, :], 0.0), ve, length, width

    def _escape(self, plan: FrenetPlan, state: FrenetState, pred: Prediction) -> FrenetPlan:
        """The planner's braking plan, steered beside the nearest opponent ahead instead of
        held in lane: a quintic over ``escape_duration`` (s) from the current lateral state
        to the nearer of ``e_o ± (half widths + planner margin_e)`` that fits the lane (m; the
        side with more room when neither fits), ``e_o`` the opponent's predicted offset at the
        end of the planner's horizon. Braking behind a car that stops harder than the ego can
        leaves it no room in lane; braking while sidestepping early at a moderate lateral
        acceleration does (``docs/tuning.md``, "Obstacle layer")."""
        p = self.planner.params
        gaps = signed_gap(pred.s[:, 0], state.s, self.L)
        ahead = np.flatnonzero(gaps > 0)
        if ahead.size == 0:
            return plan
        i = int(ahead[np.argmin(gaps[ahead])])
        half_w = 0.5 * p.ego_width + p.lane_margin
        wl = float(np.asarray(self.reference.width_left(self.reference.wrap(state.s))))
        wr = float(np.asarray(self.reference.width_right(self.reference.wrap(state.s))))
        lo, hi = -wr + half_w, wl - half_w
        e_o = float(pred.e[i, -1])
        clear = 0.5 * (p.ego_width + float(pred.width[i])) + p.margin_e
        sides = np.array([e_o + clear, e_o - clear])
        fits = (sides >= lo) & (sides <= hi)
        if fits.any():
            target = float(sides[fits][np.argmin(np.abs(sides[fits] - state.d))])
        else:
            target = hi if hi - e_o >= e_o - lo else lo
        target = float(np.clip(target, min(lo, hi), max(lo, hi)))
        d, d_d, d_dd = _quintic_held(state.d, state.d_d, state.d_dd, target,
                                     self.cfg.escape_duration, plan.t)
        return replace(plan, d=d, d_d=d_d, d_dd=d_dd, target_offset=target,
                       lat_duration=self.cfg.escape_duration)

    def _frenet_state(self, x: NDArray) -> FrenetState:
        s = float(x[S])
        ref = self.reference
        if isinstance(ref, Track) and ref.closed:
            # Track.wrap's closed-track arithmetic in floats (np.mod is Python's float %),
            # then the Track's one-point curvature (its array path's arithmetic, tested)
            w = s % ref.length
            kap = float(ref.curvature(0.0 if w >= ref.length else w))
        else:
            kap = float(np.asarray(ref.curvature(ref.wrap(s))).reshape(-1)[0])
        q = max(1.0 - kap * float(x[E1]), 0.1)
        s_d = max(float(x[VX]) * float(np.cos(x[E2])) / q, 0.0)
        s_w = s % self.L if self.L is not None else s
        return FrenetState(s=s_w, s_d=s_d, d=float(x[E1]), d_d=float(x[DE1]))

    def _collision_rows(self, pred: Prediction, x_nom: NDArray, tube: Any) -> StepRows:
        d = [safe_distances(self.ego_length, self.ego_width, float(pred.length[i]),
                            float(pred.width[i]), self.cfg.margin_e) for i in range(pred.n)]
        d_s, d_e = np.array([x[0] for x in d]), np.array([x[1] for x in d])
        rows = self._compiled_collision_rows(pred, x_nom, d_s, d_e)
        if rows is None:
            far = float(np.max(np.abs(signed_gap(x_nom[None, :, S], pred.s, self.L)))) + 1.0
            rows = collision_step_rows(x_nom, pred.s, pred.e, d_s, d_e, gamma=self.gamma,
                                       track_length=self.L, max_gap=far)
        if tube is None or rows.A.shape[1] == 0:
            return rows
        h = np.asarray(tube.support(rows.A.reshape(-1, 7)), float).reshape(rows.b.shape)
        return StepRows(rows.A, rows.b - h)

    def _compiled_collision_rows(self, pred: Prediction, x_nom: NDArray, d_s: NDArray,
                                 d_e: NDArray) -> StepRows | None:
        """:func:`~dartmpc.control.traffic.cbf.collision_step_rows` of every opponent
        (``max_gap`` = the largest gap + 1 m) by
        :func:`dartmpc.control.traffic.kernels.layer_collision_rows` (the same bits), or None
        where the numpy path must run: no numba, data it would reject with a typed error
        (shapes, non-finite or non-positive semi-axes) or a NaN gap."""
        kernel = self._rows_kernel
        n1 = self.N + 1
        if (kernel is None or pred.n == 0 or self.N < 1 or x_nom.shape != (n1, 7)
                or pred.s.shape != (pred.n, n1) or pred.e.shape != pred.s.shape
                or not (np.isfinite(d_s).all() and np.isfinite(d_e).all()
                        and (d_s > 0).all() and (d_e > 0).all())):
            return None
        A, b = np.empty((self.N, pred.n, 7)), np.empty((self.N, pred.n))
        n_near = kernel(np.ascontiguousarray(x_nom[:, S], dtype=float),
                        np.ascontiguousarray(x_nom[:, E1], dtype=float),
                        np.ascontiguousarray(pred.s, dtype=float),
                        np.ascontiguousarray(pred.e, dtype=float), d_s, d_e, self._decay,
                        -1.0 if self.L is None else self.L, A, b)
        if n_near < 0:
            return None
        if n_near < pred.n:
            A, b = A[:, :n_near].copy(), b[:, :n_near].copy()
        return StepRows(A, b)

    def _sweep_steps(self, pred: Prediction) -> int:
        """Last MPC step the region's swept boxes cover (0: moving opponents in range and
        ``region_horizon`` = 0, no region)."""
        moving = np.hypot(pred.vs[:, 0], pred.ve[:, 0]) > self.cfg.static_speed
        if not moving.any():
            return self.N
        return int(np.clip(np.floor(self.cfg.region_horizon / self.dt + 1e-9), 0, self.N))

    def _region(self, pred: Prediction, plan: FrenetPlan, x_init: NDArray, x_nom: NDArray,
                h: tuple[float, float], t: float) -> ConvexRegion | None:
        cfg = self.cfg
        k_r = self._sweep_steps(pred)
        if k_r == 0:
            return None
        boxes = opponent_boxes(pred, slice(0, k_r + 1))
        inflate = (0.5 * self.ego_length + cfg.margin_s + h[0],
                   0.5 * self.ego_width + cfg.margin_e + h[1])
        s0, e0 = float(x_init[S]), float(x_init[E1])
        reach = float(np.max(x_nom[:, S]) - s0)
        window = (cfg.window_back, cfg.window_ahead + max(reach, 0.0))
        try:
            lane = LaneBounds.from_road(self.reference, s0, *window, ds=2.0,
                                        track_length=self.L)
            # static scene: grown from the plan ahead (follows it around the obstacle);
            # moving opponents: from the ego (a region it is outside of would pull it in fast)
            t_seed = cfg.seed_time if k_r >= self.N else 0.0
            s_seed, e_seed, _ = plan.at(t_seed)
            path = np.vstack([[s0, e0], plan.se])
            region = convex_region([float(s_seed), float(e_seed)], boxes, lane,
                                   backend=self.backend, inflate=inflate, window=window,
                                   path_se=path, contain_se=[s0, e0], track_length=self.L)
        except (SolverError, ConfigError, RuntimeError):
            self._counts["region_failures"] += 1
            return None
        self._keep_snapshot(t, s0, e0, plan, region, pred, boxes, lane, inflate, window)
        return region

    def _region_rows(self, region: ConvexRegion, pred: Prediction, x_nom: NDArray) -> StepRows:
        rows = region_step_rows(region.A, region.b, x_nom, gamma=self.gamma)
        k_r = self._sweep_steps(pred)
        if k_r >= self.N:
            return rows
        A, b = rows.A.copy(), rows.b.copy()
        A[k_r:] = 0.0
        b[k_r:] = np.inf
        return StepRows(A, b)

    def _keep_snapshot(self, t: float, s0: float, e0: float, plan: FrenetPlan,
                       region: ConvexRegion, pred: Prediction, boxes: list[Box],
                       lane: LaneBounds, inflate: tuple[float, float],
                       window: tuple[float, float]) -> None:
        """Keep the cycle whose ego is closest (s gap, m) to an opponent ahead of it."""
        gaps = signed_gap(pred.s[:, 0], s0, self.L)
        ahead = gaps[gaps > 0]
        gap = float(ahead.min()) if ahead.size else float("inf")
        if self.snapshot is not None and not gap < self.snapshot.gap:
            return
        planned = plan.se.copy()
        planned[:, 0] = s0 + signed_gap(planned[:, 0], s0, self.L)
        shifted = tuple(b.shifted(float(signed_gap(0.5 * (b.s_min + b.s_max), s0, self.L))
                                  + s0 - 0.5 * (b.s_min + b.s_max)) for b in boxes)
        self.snapshot = RegionSnapshot(t=float(t), ego_se=np.array([s0, e0]),
                                       planned_se=planned, region=region, obstacles=shifted,
                                       lane=lane, inflate=inflate, window=window, gap=gap)


def _rows_kernel() -> Callable[..., int] | None:
    """:func:`dartmpc.control.traffic.kernels.layer_collision_rows`, compiled (or loaded from
    numba's cache) now, not in the first cycle with an opponent; None without numba (extra
    ``fast``; ``DARTMPC_NO_NUMBA=1`` forces the numpy path)."""
    kernels = kernel_module("dartmpc.control.traffic.kernels")
    if kernels is None:
        return None
    layer_collision_rows = kernels.layer_collision_rows
    z, one = np.zeros(2), np.ones(1)
    layer_collision_rows(z, z, np.zeros((1, 2)), np.zeros((1, 2)), one, one, one, 10.0,
                         np.empty((1, 1, 7)), np.empty((1, 1)))
    return layer_collision_rows


def _quintic_held(d0: float, v0: float, a0: float, d_T: float, T: float,
                  t: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Quintic from (d0, v0, a0) to (d_T, 0, 0) in T (s), held at d_T afterwards: value,
    first and second derivative on the times ``t`` (s)."""
    h = d_T - d0
    c = np.array([d0, v0, 0.5 * a0, (20 * h - 12 * v0 * T - 3 * a0 * T**2) / (2 * T**3),
                  (-30 * h + 16 * v0 * T + 3 * a0 * T**2) / (2 * T**4),
                  (12 * h - 6 * v0 * T - a0 * T**2) / (2 * T**5)])
    tc = np.minimum(np.asarray(t, float), T)
    P = np.polynomial.polynomial
    return P.polyval(tc, c), P.polyval(tc, P.polyder(c)), P.polyval(tc, P.polyder(c, 2))


def obstacle_layer_for(reference: Any, speed: Callable[[NDArray], NDArray], params: Any,
                       mpc: Any, config: Mapping[str, Any] | None,
                       d_ref: float = 0.0, warm_up: bool = True) -> ObstacleLayer:
    """The layer for a Plan A controller: footprint from ``params`` (ControllerParams),
    horizon and rows from ``mpc`` (MPCConfig), settings from a mapping (ConfigError on bad keys);
    ``warm_up``: load the region backend now (:class:`ObstacleLayer`; the planner's kernels
    load at construction either way)."""
    return ObstacleLayer(reference, speed, ego_length=float(params.length),
                         ego_width=float(params.width), N=mpc.N, dt=mpc.dt,
                         max_rows=mpc.max_extra_rows, config=ObstacleConfig.from_mapping(config),
                         d_ref=d_ref, warm_up=warm_up)
