"""The plant: nonlinear dynamic single-track ("bicycle") model of the real car.

State (:class:`PlantState` layout, 7 floats):
    X, Y   position of the CoG in the world frame, m
    PSI    heading (counter-clockwise from world +x), rad (not wrapped by the plant)
    VX, VY body-frame velocity of the CoG (x forward, y left), m/s
    R      yaw rate, rad/s
    DELTA  actual road-wheel steering angle delta_a, rad
Command u = (delta_cmd rad, pedal in [-1, 1]); both are clipped to their limits.

Model:
- Pacejka magic formula per axle, Fy = D sin(C atan(B a - E (B a - atan(B a)))), D = mu Fz,
  slip angles a_f = delta_a - atan((vy + lf r) / vx), a_r = -atan((vy - lr r) / vx);
- friction ellipse: the longitudinal axle force is clipped to mu Fz and the lateral force is
  scaled by sqrt(1 - (Fx / (mu Fz))^2);
- axle loads: static distribution plus (optional) longitudinal load transfer
  m a_x h_cg / L, with a_x estimated from the commanded longitudinal forces;
- steering actuator: delta_a' = clip(K_delta (delta - delta_a), +-delta_rate_max), command
  clipped to +-delta_max;
- pedal p > 0: drive force p min(F_drive_max, P_max / v) (zero at v >= v_max), split by
  drive_front_share; p < 0: brake force |p| F_brake_max split by brake_front_share; drag
  c_drag v^2 and rolling resistance c_roll. Resistive forces are multiplied by
  tanh(vx / V_EPS) so they vanish at standstill: a braked car at rest stays at rest and the
  car never reverses (the pedal has no reverse gear);
- low speed: the derivative is blended linearly into a kinematic single-track model between
  V_KIN_LO and V_KIN_HI (vy and r relax to their kinematic values with time constant TAU_KIN),
  which removes the slip-angle singularity at v -> 0;
- optional process noise: additive body-frame accelerations (see :class:`ProcessNoise`).

Integration: fixed-step RK4 in plain Python floats (about 10-20 us per step on one core).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dartmpc.errors import ConfigError
from dartmpc.vehicle.params import G, VehicleParams

V_KIN_LO: float = 0.5
"""Below this speed (m/s) the plant is purely kinematic."""
V_KIN_HI: float = 1.5
"""Above this speed (m/s) the plant is purely dynamic."""
TAU_KIN: float = 0.05
"""Relaxation time constant (s) of vy and r toward their kinematic values at low speed."""
V_EPS: float = 0.05
"""Speed scale (m/s) of the tanh that makes resistive forces vanish at standstill."""


class PlantState:
    """Named indices into the plant state vector."""

    X, Y, PSI, VX, VY, R, DELTA = range(7)
    SIZE = 7


@dataclass(frozen=True)
class ProcessNoise:
    """Additive white process noise on the body-frame accelerations.

    Each value is the standard deviation of a disturbance held constant over one plant step of
    the nominal length ``dt``: ax (m/s^2, on vx'), ay (m/s^2, on vy'), yaw (rad/s^2, on r').
    For a shorter (final fractional) step h the std is scaled by sqrt(dt / h), so the variance
    of the velocity increment grows linearly with elapsed time however a duration is split.
    """

    ax: float = 0.0
    ay: float = 0.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        if min(self.ax, self.ay, self.yaw) < 0:
            raise ConfigError("process noise standard deviations must be >= 0")


Kernel = Callable[..., tuple]


def _make_derivative(p: VehicleParams) -> Kernel:
    """Build the derivative f(x, y, psi, vx, vy, r, da, dcmd, pedal, wx, wy, wr) -> 7-tuple.

    All parameters are bound as closure constants; the body is plain float arithmetic.
    """
    m, iz, lf, lr = p.m, p.Iz, p.lf, p.lr
    L = lf + lr
    inv_m, inv_iz, inv_L = 1.0 / m, 1.0 / iz, 1.0 / L
    Bf, Br, Cs, E, mu = p.B, p.B_r, p.C, p.E, p.mu
    fz_f0, fz_r0 = m * G * lr / L, m * G * lf / L
    dtr = m * p.h_cg / L if p.load_transfer else 0.0
    fz_min = 0.05 * min(fz_f0, fz_r0)
    kd, rate = p.K_delta, p.delta_rate_max
    fdmax, pmax, fbmax, vmax = p.F_drive_max, p.P_max, p.F_brake_max, p.v_max
    dfs, bfs = p.drive_front_share, p.brake_front_share
    cd, cr = p.c_drag, p.c_roll
    amax = mu * G
    atan, sin, cos, tan, sqrt, tanh = math.atan, math.sin, math.cos, math.tan, math.sqrt, math.tanh
    blend_span = V_KIN_HI - V_KIN_LO
    inv_tau = 1.0 / TAU_KIN

    def f(x, y, psi, vx, vy, r, da, dcmd, ped, wx, wy, wr):
        cpsi, spsi = cos(psi), sin(psi)
        # steering actuator (first-order lag with rate limit)
        dd = kd * (dcmd - da)
        if dd > rate:
            dd = rate
        elif dd < -rate:
            dd = -rate
        # longitudinal forces commanded at the axles
        sgn = tanh(vx / V_EPS)
        if ped > 0.0:
            fd = 0.0
            if vx < vmax:
                fd = pmax / vx if vx * fdmax > pmax else fdmax
                fd *= ped
            fxf, fxr = dfs * fd, (1.0 - dfs) * fd
        else:
            fb = ped * fbmax * sgn
            fxf, fxr = bfs * fb, (1.0 - bfs) * fb
        fres = (cd * vx * vx + cr) * sgn
        # axle loads with longitudinal load transfer (a_x from commanded forces)
        ax = (fxf + fxr - fres) * inv_m
        if ax > amax:
            ax = amax
        elif ax < -amax:
            ax = -amax
        fzf = fz_f0 - dtr * ax
        fzr = fz_r0 + dtr * ax
        fzf = max(fzf, fz_min)
        fzr = max(fzr, fz_min)
        # friction limit on the longitudinal forces
        dmf, dmr = mu * fzf, mu * fzr
        if fxf > dmf:
            fxf = dmf
        elif fxf < -dmf:
            fxf = -dmf
        if fxr > dmr:
            fxr = dmr
        elif fxr < -dmr:
            fxr = -dmr
        cda, sda = cos(da), sin(da)
        if vx < V_KIN_HI:
            # kinematic single-track model: vy, r relax to their kinematic values
            vx_k = (fxf * cda + fxr - fres) * inv_m
            td = tan(da)
            vy_k = ((vx * lr * td * inv_L) - vy) * inv_tau
            r_k = ((vx * td * inv_L) - r) * inv_tau
            if vx <= V_KIN_LO:
                return (vx * cpsi - vy * spsi, vx * spsi + vy * cpsi, r,
                        vx_k + wx, vy_k + wy, r_k + wr, dd)
            w = (vx - V_KIN_LO) / blend_span
        else:
            w = 1.0
        # dynamic single-track model with Pacejka lateral forces and the friction ellipse
        af = da - atan((vy + lf * r) / vx)
        ar = -atan((vy - lr * r) / vx)
        bf = Bf * af
        br = Br * ar
        qf = fxf / dmf
        qr = fxr / dmr
        fyf = dmf * sqrt(1.0 - qf * qf) * sin(Cs * atan(bf - E * (bf - atan(bf))))
        fyr = dmr * sqrt(1.0 - qr * qr) * sin(Cs * atan(br - E * (br - atan(br))))
        fy_front = fyf * cda + fxf * sda
        vx_d = (fxr + fxf * cda - fyf * sda - fres) * inv_m + vy * r
        vy_d = (fyr + fy_front) * inv_m - vx * r
        r_d = (lf * fy_front - lr * fyr) * inv_iz
        if w < 1.0:
            v1 = 1.0 - w
            vx_d = w * vx_d + v1 * vx_k
            vy_d = w * vy_d + v1 * vy_k
            r_d = w * r_d + v1 * r_k
        return (vx * cpsi - vy * spsi, vx * spsi + vy * cpsi, r,
                vx_d + wx, vy_d + wy, r_d + wr, dd)

    return f


class Plant:
    """The real car: fixed-step RK4 integration of the nonlinear single-track model
    (implements the plant protocol :class:`dartmpc.plants.base.Plant`, spec ``dartmpc``).

    Args:
        params: physical parameters of the car.
        dt: nominal integration step, s.
        noise: optional process noise; requires ``rng``.
        rng: random generator for the process noise.
    """

    def __init__(self, params: VehicleParams, dt: float = 0.002,
                 noise: ProcessNoise | None = None,
                 rng: np.random.Generator | None = None) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigError(f"plant step dt must be > 0, got {dt!r}")
        if noise is not None and (noise.ax or noise.ay or noise.yaw) and rng is None:
            raise ConfigError("process noise needs an rng (numpy.random.Generator)")
        self.params = params
        self.dt = float(dt)
        self.noise = noise if noise is not None and (noise.ax or noise.ay or noise.yaw) else None
        self.rng = rng
        self._f = _make_derivative(params)
        self._kernels: dict[tuple[float, float], Kernel] = {(1.0, 1.0): self._f}

    name = "dartmpc"
    """Plant spec of this plant (:mod:`dartmpc.plants`)."""
    fault_conditions = ("mu", "rate", "noise")
    """Conditions :meth:`set_conditions` can change (:mod:`dartmpc.sim.faults`)."""

    def set_conditions(self, *, mu_scale: float = 1.0, rate_scale: float = 1.0,
                       noise: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Change the road and the car from now on (fault injection, :mod:`dartmpc.sim.faults`):
        friction mu x ``mu_scale``, steering-rate limit x ``rate_scale`` (both in (0, 1]),
        process ``noise`` (ax m/s^2, ay m/s^2, yaw rad/s^2; zeros: none; needs ``rng``)."""
        if not (0.0 < mu_scale <= 1.0 and 0.0 < rate_scale <= 1.0):
            raise ConfigError(f"plant conditions: mu_scale and rate_scale in (0, 1], got "
                              f"{mu_scale!r}, {rate_scale!r}")
        key = (float(mu_scale), float(rate_scale))
        if key not in self._kernels:
            p = self.params
            self._kernels[key] = _make_derivative(dataclasses.replace(
                p, mu=p.mu * key[0], delta_rate_max=p.delta_rate_max * key[1]))
        self._f = self._kernels[key]
        nz = ProcessNoise(*(float(v) for v in noise))
        if (nz.ax or nz.ay or nz.yaw) and self.rng is None:
            raise ConfigError("process noise needs an rng (numpy.random.Generator)")
        self.noise = nz if (nz.ax or nz.ay or nz.yaw) else None

    @property
    def delta_max(self) -> float:
        """Steering command limit, rad."""
        return self.params.delta_max

    def reset(self, state: np.ndarray) -> np.ndarray:
        """Plant protocol: no hidden state, ``state`` as a float array."""
        return np.array(state, dtype=float)

    def signals(self) -> dict[str, float]:
        """Plant protocol: no extra signals."""
        return {}

    def derivative(self, state: np.ndarray, u: tuple[float, float]) -> np.ndarray:
        """Noise-free state derivative dx/dt (PlantState layout) under command ``u``."""
        dcmd, ped = self._clip(u)
        return np.array(self._f(*(float(v) for v in state), dcmd, ped, 0.0, 0.0, 0.0))

    def _clip(self, u: tuple[float, float]) -> tuple[float, float]:
        dcmd, ped = float(u[0]), float(u[1])
        if not (math.isfinite(dcmd) and math.isfinite(ped)):
            raise ConfigError(f"plant command must be finite, got {u!r}")
        dm = self.params.delta_max
        return min(max(dcmd, -dm), dm), min(max(ped, -1.0), 1.0)

    def advance(self, state: np.ndarray, u: tuple[float, float], duration: float) -> np.ndarray:
        """Integrate under constant command ``u`` for ``duration`` seconds.

        Takes floor(duration / dt) RK4 steps of ``dt`` and one final fractional step for the
        remainder, so the returned state is exactly at ``duration`` (event times are exact).
        ``duration == 0`` returns a copy of ``state``.

        Raises:
            ConfigError: negative or non-finite duration, non-finite command.
        """
        if not (math.isfinite(duration) and duration >= 0.0):
            raise ConfigError(f"advance duration must be finite and >= 0, got {duration!r}")
        dcmd, ped = self._clip(u)
        dt = self.dt
        n = int(duration / dt + 1e-9)
        rem = duration - n * dt
        if rem < 1e-9 * dt:
            rem = 0.0
        steps = [dt] * n
        if rem > 0.0:
            steps.append(rem)
        if self.noise is not None:
            nz = self.noise
            z = self.rng.standard_normal((len(steps), 3)).tolist()
            ws = []
            for h, (a, b, c) in zip(steps, z):
                k = math.sqrt(dt / h)
                ws.append((nz.ax * k * a, nz.ay * k * b, nz.yaw * k * c))
        else:
            ws = [(0.0, 0.0, 0.0)] * len(steps)
        f = self._f
        x, y, psi, vx, vy, r, da = (float(v) for v in state)
        for h, (wx, wy, wr) in zip(steps, ws):
            h2 = 0.5 * h
            k1 = f(x, y, psi, vx, vy, r, da, dcmd, ped, wx, wy, wr)
            k2 = f(x + h2 * k1[0], y + h2 * k1[1], psi + h2 * k1[2], vx + h2 * k1[3],
                   vy + h2 * k1[4], r + h2 * k1[5], da + h2 * k1[6], dcmd, ped, wx, wy, wr)
            k3 = f(x + h2 * k2[0], y + h2 * k2[1], psi + h2 * k2[2], vx + h2 * k2[3],
                   vy + h2 * k2[4], r + h2 * k2[5], da + h2 * k2[6], dcmd, ped, wx, wy, wr)
            k4 = f(x + h * k3[0], y + h * k3[1], psi + h * k3[2], vx + h * k3[3],
                   vy + h * k3[4], r + h * k3[5], da + h * k3[6], dcmd, ped, wx, wy, wr)
            h6 = h / 6.0
            x += h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
            y += h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
            psi += h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
            vx += h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
            vy += h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
            r += h6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5])
            da += h6 * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6])
        return np.array((x, y, psi, vx, vy, r, da))


def initial_state(x: float = 0.0, y: float = 0.0, psi: float = 0.0, v: float = 0.0,
                  delta: float = 0.0) -> np.ndarray:
    """Plant state at pose (x m, y m, psi rad) driving straight at forward speed ``v`` m/s."""
    return np.array((x, y, psi, v, 0.0, 0.0, delta), dtype=float)
