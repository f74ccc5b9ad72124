"""Identification of the tube's disturbance box W from plant-vs-model residuals.

Procedure (:func:`identify_disturbance`): for every speed bin, the plant (the "real" car, through
the plant protocol :mod:`dartmpc.plants.base`) drives segments of ``segment_s`` seconds on a constant-curvature
reference (a straight line or a circular arc; speed drawn uniformly in the bin, curvature
uniformly with lateral acceleration ``|v² κ| ≤ lat_accel_frac · g``). The command is held for
one MPC step ``dt`` and equals a tracking law (the bin's discrete LQR on the controller model,
no feedback on s) plus excitation: a sum of three steering sinusoids (0.15–1.2 Hz, total
amplitude ``steer_amp`` rad, random phases) and a pedal offset redrawn every 1 s (uniform in
±``pedal_amp``). Each step gives one residual ``r_k = x_{k+1} − (A_k x_k + B_k u_k + c_k)``
with x from :func:`dartmpc.control.model.dynamics.state_from_plant` and ``(A_k, B_k, c_k)`` the ZOH
linearisation at ``(x_k, u_k, κ)`` — the disturbance the tube MPC sees per step.
``W_bin = margin × quantile(|r|, q)`` per component over the bin's samples (defaults q = 0.999,
margin 1.2), floored at ``floor`` = 1e-4 (so that every side of the box is proper: the fitted
steering lag is exact up to ~1e-16 rad, and a degenerate side makes α of the mRPI test blow up);
``W`` is the component-wise maximum over the bins. All randomness from ``rng``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import ControllerParams, discretize, state_from_plant
from dartmpc.control.model.lqr import dlqr
from dartmpc.control.tube.robust import TubeConfig, operating_point
from dartmpc.errors import ConfigError

G_ACC = 9.81


@dataclass(frozen=True)
class ArcReference:
    """Constant-curvature reference line through the origin with heading +x (κ in 1/m, left
    positive; κ = 0 is the x axis). Provides the Frenet interface ``state_from_plant`` needs."""

    kappa: float

    def to_frenet(self, xy: NDArray) -> tuple[NDArray, NDArray]:
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        if self.kappa == 0.0:
            return xy[:, 0].copy(), xy[:, 1].copy()
        R = 1.0 / self.kappa
        dx, dy = xy[:, 0], xy[:, 1] - R
        rho = np.hypot(dx, dy)
        theta = np.arctan2(dx, -dy * np.sign(R))  # angle travelled from the start
        return np.abs(R) * theta, np.sign(R) * (np.abs(R) - rho)

    def heading(self, s: float | NDArray) -> NDArray:
        return np.asarray(s, dtype=float) * self.kappa

    def curvature(self, s: float | NDArray) -> NDArray:
        return np.full(np.shape(s), self.kappa)

    def plant_pose(self, s: float, e: float) -> tuple[float, float, float]:
        """World pose (x, y, psi_ref) of Frenet point (s, e)."""
        psi = s * self.kappa
        if self.kappa == 0.0:
            return s, e, 0.0
        R = 1.0 / self.kappa
        return (R - e) * math.sin(psi), R - (R - e) * math.cos(psi), psi


@dataclass(frozen=True)
class DisturbanceFit:
    """Result of :func:`identify_disturbance`: ``W`` (7,) and ``W_bins`` (n_bins, 7) half widths
    per MPC step (units of the state components), the raw quantiles before the margin, the
    samples per bin, and the procedure's settings."""

    W: NDArray
    W_bins: NDArray
    quantile_abs: NDArray
    max_abs: NDArray
    n_samples: tuple[int, ...]
    speed_edges: tuple[float, ...]
    quantile: float
    margin: float
    dt: float


def identify_disturbance(vehicle, params: ControllerParams, dt: float,
                         rng: np.random.Generator, *, plant=None,
                         speed_edges: tuple[float, ...] = TubeConfig().speed_edges,
                         seconds_per_bin: float = 24.0, segment_s: float = 6.0,
                         lat_accel_frac: float = 0.35, steer_amp: float = 0.01,
                         pedal_amp: float = 0.15, quantile: float = 0.999, margin: float = 1.2,
                         floor: float = 1e-4, plant_dt: float = 0.002) -> DisturbanceFit:
    """Identify the disturbance box W (see the module docstring). ``vehicle``: the spec sheet
    (:class:`dartmpc.vehicle.VehicleParams`: v_max, rated friction mu sizing the curvatures);
    ``plant``: the car (plant protocol; default the ``dartmpc`` plant of ``vehicle`` with step
    ``plant_dt``); ``params``: the controller's identified model; ``dt``: MPC step (s). Speeds
    above ``vehicle.v_max`` are not driven (that bin reuses the previous bin's box)."""
    from dartmpc.vehicle import Plant, PlantState

    if not (0 < quantile <= 1 and margin >= 1 and dt > 0 and floor > 0):
        raise ConfigError("identify_disturbance: need 0 < quantile <= 1, margin >= 1, dt > 0")
    plant = Plant(vehicle, dt=plant_dt) if plant is None else plant
    cfg = TubeConfig(speed_edges=tuple(speed_edges))
    Q, R = np.diag(cfg.q_diag), np.diag(cfg.r_diag)
    n_seg = max(1, round(seconds_per_bin / segment_s))
    steps = round(segment_s / dt)
    W_bins, q_abs, m_abs, counts = [], [], [], []
    for lo, hi in itertools.pairwise(speed_edges):
        if lo >= vehicle.v_max:
            W_bins.append(W_bins[-1]), q_abs.append(q_abs[-1]), m_abs.append(m_abs[-1])
            counts.append(0)
            continue
        hi = min(hi, vehicle.v_max)
        Xs, Us, Ks, Xn = [], [], [], []
        for _ in range(n_seg):
            v_t = float(rng.uniform(lo, hi))
            k_max = lat_accel_frac * vehicle.mu * G_ACC / v_t**2
            kappa = float(rng.uniform(-k_max, k_max))
            ref = ArcReference(kappa)
            x_op, u_op = operating_point(v_t, params)
            A, B, _ = discretize(x_op, u_op, kappa, params, dt)
            K = dlqr(A, B, Q, R)[0]
            K[:, MODEL.index.S] = 0.0
            freq = rng.uniform(0.15, 1.2, 3)
            phase = rng.uniform(0, 2 * np.pi, 3)
            px, py, psi = ref.plant_pose(0.0, 0.0)
            ps = plant.reset(np.array([px, py, psi, v_t, 0.0, v_t * kappa, 0.0]))
            ped_off = 0.0
            for k in range(steps):
                t = k * dt
                x = state_from_plant(ps, ref)
                if k % max(1, round(1.0 / dt)) == 0:
                    ped_off = float(rng.uniform(-pedal_amp, pedal_amp))
                x_ref = x_op.copy()
                x_ref[MODEL.index.S] = x[MODEL.index.S]
                u = u_op + K @ (x - x_ref)
                u[MODEL.input.DELTA] += steer_amp / 3 * np.sin(2 * np.pi * freq * t + phase).sum()
                u[MODEL.input.PEDAL] += ped_off
                u[MODEL.input.DELTA] = np.clip(u[MODEL.input.DELTA], -params.delta_max,
                                            params.delta_max)
                u[MODEL.input.PEDAL] = np.clip(u[MODEL.input.PEDAL], -1.0, 1.0)
                ps = plant.advance(ps, (float(u[0]), float(u[1])), dt)
                Xs.append(x), Us.append(u), Ks.append(kappa)
                Xn.append(state_from_plant(ps, ref))
                if not np.isfinite(ps).all() or ps[PlantState.VX] < 0.5:
                    break
        X, U, Kap, Xn = map(np.asarray, (Xs, Us, Ks, Xn))
        Ad, Bd, cd = discretize(X, U, Kap, params, dt)
        r = Xn - (np.einsum("kij,kj->ki", Ad, X) + np.einsum("kij,kj->ki", Bd, U) + cd)
        a = np.abs(r)
        a = a[np.isfinite(a).all(axis=1)]       # a plant that blew up mid-segment
        if len(a) == 0:
            raise ConfigError(f"disturbance identification: no finite sample in the "
                              f"{lo:g}-{hi:g} m/s bin (the plant blew up)")
        qa = np.quantile(a, quantile, axis=0)
        q_abs.append(qa), m_abs.append(a.max(axis=0)), counts.append(len(X))
        W_bins.append(np.maximum(margin * qa, floor))
    Wb = np.asarray(W_bins)
    return DisturbanceFit(W=Wb.max(axis=0), W_bins=Wb, quantile_abs=np.asarray(q_abs),
                          max_abs=np.asarray(m_abs), n_samples=tuple(counts),
                          speed_edges=tuple(speed_edges), quantile=quantile, margin=margin,
                          dt=dt)

