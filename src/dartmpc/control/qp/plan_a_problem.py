"""Plan A's problem builder: the numeric data of one cycle's tube-MPC QP (:class:`PlanAProblem`).

Given the cycle's initial state ``x_init`` and linearisation trajectory, the builder

1. linearises the LTV model along it (:meth:`PlanAProblem.linearise`: vectorised over the
   horizon at the reference curvature ``κ(s_k)`` of the predicted ``s_k``);
2. gives the references at the predicted ``s_k`` (:meth:`PlanAProblem.references`):
   ``e1_ref`` = ``e1_offset`` (0 on the line), ``e2 = 0``, ``v_x,ref`` = ``speed_scale`` ·
   the reaction-time factor · the speed profile blended towards the cautious one;
3. assembles the :class:`~dartmpc.control.qp.tube_mpc.QPData` (:meth:`PlanAProblem.assemble`):
   lateral room = lane width minus half the vehicle width minus ``lane_margin``; every bound
   tightened by the tube's support function (inputs by ``h_Z(Kᵀc)``, states by ``h_Z(a)``;
   the lane-CBF rows by ``h_Z(e_e1)`` like the e1 rows: the robust lane guarantee is the
   tightened e1 bound, the CBF shapes the approach to it), the traction limit on the drive
   pedal, the actuator's rate limit and an obstacle layer's extra rows.

Frames and units: controller state ``[e1, ė1, e2, ė2, v_x, s, δ_a]`` of
:mod:`dartmpc.control.model.dynamics` (m, m/s, rad, rad/s, m/s, m, rad) along the reference
line; the QP's pedal is the model's (acceleration / K_p), the plan's the car's in [-1, 1]
(:meth:`PlanAProblem.to_car_pedal`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import (
    ControllerParams,
    compiled_traction_bounds,
    discretize_batch,
    zoh_squarings,
)
from dartmpc.control.model.pedal import PedalMap
from dartmpc.control.qp.tube_mpc import QPData
from dartmpc.planning.frenet import compiled_road
from dartmpc.track.track import lane_widths
from dartmpc.vehicle.params import G
from dartmpc.vehicle.traction import axle_quadratic, axle_room, axle_room_scalar

I = MODEL.index   # the controller model's state roles


@dataclass(frozen=True)
class Tightening:
    """Support-function margins of one tube (m, rad, pedal units)."""

    e1: float
    e2: float
    vx: float
    delta: float
    pedal: float


def tightening(tube: Any) -> Tightening:
    """The margins ``h_Z`` of ``tube`` (its ``K`` and ``support``) on e1, e2, v_x and on the
    commands through ``Kᵀc``."""
    e = np.eye(MODEL.nx)
    K = np.asarray(tube.K, dtype=float)
    dirs = np.stack([e[I.E1], e[I.E2], e[I.VX], K[0], K[1]])
    h = np.asarray(tube.support(dirs), dtype=float).reshape(-1)
    return Tightening(*map(float, h))


ZERO_TIGHTENING = Tightening(0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Linearisation:
    """The LTV model of one cycle: ``s`` (N+1,) wrapped arc length (m) and ``kappa`` (N+1,)
    curvature (1/m) at the linearisation states; ``A``, ``B``, ``c`` (N, 7, 7), (N, 7, 2),
    (N, 7); ``forces``: the magic-formula tyres' lateral forces (Ff, Fr) (N each, N) at the
    linearisation states when the traction limit needs them, else ()."""

    s: NDArray
    kappa: NDArray
    A: NDArray
    B: NDArray
    c: NDArray
    forces: tuple[NDArray, ...]


class PlanAProblem:
    """Builds the QP data of Plan A's cycles (module docstring).

    Args:
        reference: the reference line as a Track (curvature, widths, ``wrap``).
        speed: ``v(s)`` speed profile (m/s); ``cautious_speed`` the profile at the cautious
            settings (None: ``speed``).
        cfg: :class:`~dartmpc.control.controllers.plan_a.PlanAConfig` (its ``mpc`` completed).
        params: identified controller-model parameters (limits, width); ``model``: the ones
            of the compensation mode (steering lag). Both are replaced when the steering lag
            changes (:meth:`set_params`).
        pedal_gains: identified ``(K_p_drive, K_p_brake)`` (m/s² per unit pedal) or None (the
            one-gain model: plan pedal = QP pedal).
        drive_rear_share: share of the drive force on the rear axle.
        e1_offset: optional ``e1_ref(s)`` (m).
    """

    def __init__(self, reference: Any, speed: Callable[[NDArray], NDArray], cfg: Any,
                 params: ControllerParams, model: ControllerParams, *,
                 pedal_gains: tuple[float, float] | None = None, drive_rear_share: float = 1.0,
                 cautious_speed: Callable[[NDArray], NDArray] | None = None,
                 e1_offset: Callable[[NDArray], NDArray] | None = None,
                 cautious_brake: float | None = None) -> None:
        self.reference = reference
        self.speed, self.cautious_speed = speed, cautious_speed
        self.cfg = cfg
        self.N, self.dt = cfg.mpc.N, cfg.mpc.dt
        self.params, self.model = params, model
        self.e1_offset = e1_offset
        self._drive_rear_share = drive_rear_share
        self.cautious_brake = cfg.brake_limit if cautious_brake is None else cautious_brake
        #: the car's pedal ↔ the QP's (:class:`~dartmpc.control.model.pedal.PedalMap`)
        self.pedal_map = PedalMap.from_gains(pedal_gains, model.K_p)
        # a Track's spline and width tables: the curvature and lane widths along the
        # horizon in the planner's compiled loops (planning.kernels: Track.curvature's /
        # Track.widths' arithmetic, bit for bit; None: the reference's own methods)
        self._road = None
        road = compiled_road()
        if road is not None and all(hasattr(reference, a) for a in
                                    ("curvature_tables", "width_tables", "closed")):
            dseg, h = reference.curvature_tables()
            self._road = (road, (np.ascontiguousarray(dseg, dtype=float), float(h),
                                 float(reference.length) if reference.closed else -1.0),
                          (bool(reference.closed), float(reference.length),
                           *(np.ascontiguousarray(a, dtype=float)
                             for a in reference.width_tables())))
            # compiled (or loaded from numba's cache) for a cycle's argument types now
            one = np.zeros((1, 1))
            road[0](one, -1.0, *self._road[1], np.empty((1, 1)))
            road[1](one, -1.0, *self._road[2], np.empty((1, 1)), np.empty((1, 1)))
        #: (model, its compiled traction rows): rebuilt when the model is replaced
        self._traction_rows: tuple[Any, NDArray | None] = (None, None)

    @property
    def ped_hi(self) -> float:
        """Model pedal per unit of the car's drive pedal."""
        return self.pedal_map.drive

    @property
    def ped_lo(self) -> float:
        """Model pedal per unit of the car's brake pedal."""
        return self.pedal_map.brake

    def set_params(self, params: ControllerParams, model: ControllerParams) -> None:
        """The identified and the mode's model parameters from now on."""
        self.params, self.model = params, model

    def linearise(self, X: NDArray, U: NDArray) -> Linearisation:
        """The LTV model along ``X`` (N+1, 7), ``U`` (N, 2) (model pedal)."""
        cfg, N = self.cfg, self.N
        s = self.reference.wrap(X[:, I.S])
        if self._road is None:
            kap = np.asarray(self.reference.curvature(s), dtype=float)
        else:
            (curvature, _), tables, _ = self._road
            kap = np.empty(s.shape)
            curvature(s.reshape(1, -1), -1.0, *tables, kap.reshape(1, -1))
        traction = cfg.traction_share is not None and self.model.saturating
        # the squarings from the slowest step's lateral rates: cfg.lin_squarings at speed
        # (the same bits), more near rest, where 3 gave the race car's lateral block a
        # spectral radius of ~46 per step (docs/tuning.md, "Plan A at rest")
        squarings = zoh_squarings(X[:N, I.VX], self.model, self.dt, cfg.lin_squarings)
        A, B, c, *forces = discretize_batch(X[:N], U, kap[:N], self.model, self.dt,
                                            squarings, cfg.lin_order, forces=traction)
        return Linearisation(s, kap, A, B, c, tuple(forces))

    def references(self, s: NDArray, caution: float, reaction: float) -> NDArray:
        """Reference states (N+1, 7) at the wrapped arc lengths ``s`` (m): v_x from the
        profile blended by ``caution`` towards the cautious one, scaled by ``speed_scale``
        and the reaction-time factor ``reaction``; e1 from ``e1_offset``."""
        x_ref = np.zeros((self.N + 1, MODEL.nx))
        v_ref = np.asarray(self.speed(s), dtype=float)
        if caution > 0 and self.cautious_speed is not None:
            v_ref = v_ref + caution * (np.asarray(self.cautious_speed(s), dtype=float) - v_ref)
        x_ref[:, I.VX] = self.cfg.speed_scale * reaction * v_ref
        if self.e1_offset is not None:
            x_ref[:, I.E1] = np.asarray(self.e1_offset(s), dtype=float)
        return x_ref

    def assemble(self, x_init: NDArray, lin: Linearisation, u_prev: NDArray, h: Tightening,
                 caution: float, x_ref: NDArray, layer: Any = None,
                 traction: tuple[NDArray, NDArray] | None = None) -> QPData:
        """The QP data of the cycle: ``u_prev`` the command in force before it (model
        pedal), ``h`` the tube's margins, ``caution`` the weight of the cautious brake limit,
        ``layer`` an obstacle layer's step (its extra rows) or None, ``traction`` the cycle's
        :meth:`traction_limits` or None (no tyre forces)."""
        cfg, N, dt, p = self.cfg, self.N, self.dt, self.params
        half = 0.5 * p.width + cfg.lane_margin + min(h.e1, cfg.max_lateral_tightening)
        if self._road is None:
            wl, wr = lane_widths(self.reference, lin.s)
        else:
            (_, widths), _, tables = self._road
            wl, wr = np.empty(lin.s.shape), np.empty(lin.s.shape)
            widths(np.ascontiguousarray(lin.s, dtype=float).reshape(1, -1), -1.0, *tables,
                   wl.reshape(1, -1), wr.reshape(1, -1))
        wl, wr = wl - half, wr - half
        cap = cfg.max_tightening
        dmax = p.delta_max - min(h.delta, cap * p.delta_max)
        hp, hv = (min(h.pedal, cap), h.vx) if cfg.tighten_longitudinal else (0.0, 0.0)
        u_lb = np.empty((N, MODEL.nu))
        u_ub = np.empty((N, MODEL.nu))
        brake = cfg.brake_limit + caution * (self.cautious_brake - cfg.brake_limit)
        u_lb[:] = (-dmax, (-brake + hp) * self.ped_lo)
        u_ub[:] = (dmax, (1.0 - hp) * self.ped_hi)
        if traction is not None:
            # the drive bound only: the QP's model carries the brake's share of the ellipse
            # itself (combined slip); a brake bound here left a car too fast for a hairpin
            # coasting wide (docs/tuning.md, "Plan A")
            np.minimum(u_ub[:, 1], traction[1], out=u_ub[:, 1])
            u_prev = np.array([u_prev[0], min(u_prev[1], u_ub[0, 1])])
        # the real actuator's rate limit, on the nominal (the plant enforces it on the rest)
        lag = p.delta_rate_max / p.K_delta
        du = np.array([p.delta_rate_max * dt, cfg.pedal_rate * dt])
        if abs(u_prev[0] - x_init[I.DELTA]) > lag + du[0] - 1e-9:
            u_prev = np.array([x_init[I.DELTA], u_prev[1]])   # keep step 0 feasible
        e2m = cfg.e2_max - min(h.e2, cap * cfg.e2_max)
        box_lb = np.empty((N, 2))
        box_ub = np.empty((N, 2))
        box_lb[:] = (-e2m, 0.0)
        box_ub[:] = (e2m, cfg.v_max - hv)
        return QPData(x_init=x_init, A=lin.A, B=lin.B, c=lin.c, x_ref=x_ref, u_lb=u_lb,
                      u_ub=u_ub, u_prev=u_prev, du_max=du, steer_lag_max=np.full(N, lag),
                      e1_left=wl[1:], e1_right=wr[1:], cbf_left=wl[:N], cbf_right=wr[:N],
                      box_lb=box_lb, box_ub=box_ub,
                      extra_A=None if layer is None else layer.extra_A,
                      extra_b=None if layer is None else layer.extra_b)

    def traction_limits(self, Ff: NDArray, Fr: NDArray) -> tuple[NDArray, NDArray]:
        """Model-pedal bounds (lower ≤ 0, upper ≥ 0; (N,) each) under which each axle's share
        of the drive or brake force ``m K_p |p|`` and its predicted lateral force (N; ``Ff``,
        ``Fr`` of the magic-formula tyres at the linearisation states) stay inside
        ``traction_share`` times the axle's peak force (friction ellipse) at its load under the
        longitudinal load transfer (``h_cg``: braking unloads the rear axle, driving the front),
        so that the MPC does not plan power oversteer out of a corner (the upper bound, in the
        QP) and the tube feedback adds no brake into one that the unloaded rear axle cannot
        carry on top of its share of the corner (the lower bound, the plan's
        ``pedal_range``). The brake bound
        needs the combined-slip spec values (``h_cg``, ``brake_front_share``); without them
        only the drive bound, at the static loads.

        A car whose full drive can saturate its driven axle on its own
        (:meth:`drive_grip_ratio` > 1) takes the drive bound without the load its
        acceleration would transfer onto the driven axle: that load comes only with the
        acceleration, which a sliding axle the prediction thinks straight does not deliver
        (the drive turns into wheel slip, the axle loses the credited load and its lateral
        reserve: power oversteer). A car whose drive cannot saturate the axle keeps the
        credit: its bound is unchanged."""
        p = self.model
        kernel = compiled_traction_bounds()
        if kernel is not None:   # the same arithmetic, compiled (dartmpc.control.model.kernels)
            if self._traction_rows[0] is not p:
                self._traction_rows = (p, self._axle_rows())
            lo, hi = np.empty(Ff.shape), np.empty(Ff.shape)
            kernel(np.ascontiguousarray(Ff, dtype=float), np.ascontiguousarray(Fr, dtype=float),
                   self._traction_rows[1], float(p.K_p), lo, hi)
            return lo, hi
        share, rear, slope_drive, peaks, credit = self._axle_terms()
        hi = np.full(Ff.shape, np.inf)
        for F_y, peak, part, slope in zip((Ff, Fr), peaks, (1.0 - rear, rear), credit):
            if part > 0:
                hi = np.minimum(hi, axle_room(F_y, peak, part * p.m, slope))
        lo = np.full(Ff.shape, -np.inf)
        if p.brake_front_share is not None:
            bf = p.brake_front_share
            for F_y, peak, part, slope in zip((Ff, Fr), peaks, (bf, 1.0 - bf), slope_drive):
                if part > 0:
                    lo = np.maximum(lo, -axle_room(F_y, peak, part * p.m, -slope))
        return lo / p.K_p, hi / p.K_p

    def _axle_terms(self) -> tuple:
        """``(share, rear, slope_drive, peaks, credit)`` of :meth:`traction_limits` for the
        model in use."""
        p, share = self.model, self.cfg.traction_share
        rear = self._drive_rear_share
        h = p.h_cg or 0.0
        # load change per m/s² of acceleration: (front, rear) ratio to the static load
        slope_drive = (-h / (G * p.lr), h / (G * p.lf))
        peaks = (share * p.Fyf_max, share * p.Fyr_max)
        # a driven axle the pedal alone can saturate gets no credit for the load its own
        # acceleration would transfer onto it (the unloading of a driven front axle stays)
        credit = (slope_drive if self.drive_grip_ratio() <= 1.0
                  else tuple(min(k, 0.0) for k in slope_drive))
        return share, rear, slope_drive, peaks, credit

    def _axle_rows(self) -> NDArray:
        """The compiled traction bounds' axle rows (m, 6) for the model in use (computed once
        per model: they depend on its parameters only)."""
        p = self.model
        _, rear, slope_drive, peaks, credit = self._axle_terms()
        rows = [(j, 1.0, *axle_quadratic(peak, part * p.m, slope), slope)
                for j, (peak, part, slope) in enumerate(zip(peaks, (1.0 - rear, rear),
                                                            credit)) if part > 0]
        if p.brake_front_share is not None:
            bf = p.brake_front_share
            rows += [(j, -1.0, *axle_quadratic(peak, part * p.m, -slope), -slope)
                     for j, (peak, part, slope) in enumerate(zip(peaks, (bf, 1.0 - bf),
                                                                 slope_drive)) if part > 0]
        return np.array(rows, dtype=float).reshape(-1, 6)

    def drive_grip_ratio(self) -> float:
        """The full drive pedal's acceleration (``K_p`` × :attr:`ped_hi`, m/s²) over the
        acceleration at which the drive alone saturates the first driven axle (its peak
        ``Fyf_max`` / ``Fyr_max`` at the load the drive transfers onto or off it, no lateral
        force; :func:`~dartmpc.vehicle.traction.axle_room`): above 1 the pedal alone can
        spin the driven wheels."""
        p, rear = self.model, self._drive_rear_share
        h = p.h_cg or 0.0
        a_sat = math.inf
        for peak, part, slope in ((p.Fyf_max, 1.0 - rear, -h / (G * p.lr)),
                                  (p.Fyr_max, rear, h / (G * p.lf))):
            if part > 0:   # axle_room of no lateral force, in floats (the same number)
                a_sat = min(a_sat, axle_room_scalar(
                    0.0, *axle_quadratic(peak, part * p.m, slope), slope))
        return p.K_p * self.ped_hi / a_sat

    def to_car_pedal(self, U: NDArray) -> NDArray:
        """QP pedal (acceleration / K_p) → the car's pedal in [-1, 1] (a copy of ``U``)."""
        return self.pedal_map.to_car(U)

    def to_model_pedal(self, U: NDArray) -> NDArray:
        """The car's pedal → the QP's (a copy of ``U``)."""
        return self.pedal_map.to_model(U)
