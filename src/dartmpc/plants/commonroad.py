"""Adapters for the CommonRoad vehicle models (extra ``commonroad``: the PyPI package
``commonroad-vehicle-models``; Althoff & Würsching, "CommonRoad: Vehicle Models", 2020).

Models: ``ks`` (kinematic single track, rear-axle reference), ``st`` (single track with
linear tyres and load transfer), ``std`` (single-track drift model: Pacejka combined slip,
wheel speeds), ``mb`` (multi-body, 29 states). Parameter sets are the package's own
(``1`` Ford Escort, ``2`` BMW 320i, ``3`` VW Vanagon), read from the package, never retyped.

Inputs (the plant protocol, :mod:`dartmpc.plants.base`):
- steering: a first-order servo ``delta_rate = servo (delta_cmd - delta)`` (1/s, default 20)
  feeds the model's steering-rate input; the model clips it to its rate limit (the parameter
  set's ``steering.v_max``, or ``steer_rate``) and its angle limits;
- pedal: ``a = pedal a_max`` when braking and ``pedal min(a_max, a_max v_switch / v)`` when
  driving (the model's own acceleration limit), into the model's acceleration input; braking
  fades out below 0.05 m/s (no reverse gear).
MB's driveline (four wheels, open differentials: the model splits the brake torque
``T_sb`` / ``1 - T_sb`` and the engine torque ``T_se`` / ``1 - T_se`` front / rear, then equally
left / right, as torque sources whatever the wheel does). Under trail braking into a corner the
load transfer unloads the inside wheels, their half of the axle's brake torque exceeds what
their tyre can hold and they lock (slip 1); at the exit the unloaded inside rear wheel takes
the same drive torque as the loaded one and spins up (500+ rad/s against 60 free rolling); the
car spins and the model returns NaN. A production car has ABS and traction control for exactly
this, so the adapter adds them (:class:`WheelSlipControl`): each wheel's brake torque fades out
linearly between 2/3 and 4/3 of the tyre's peak longitudinal slip (the parameter set's
magic-formula peak, 0.15 for the BMW 320i), each wheel's drive torque likewise for wheel spin;
the rest of the model is untouched (its wheel equations get the difference between the
limited torques and the model's own). Wheel speeds start free rolling per wheel (each
wheel's own ground speed from the yaw rate and steering, not the CoG's). ``slip_control=0``
gives the raw model. What the adapter does not change: the model's tyre normal force is a
linear spring that goes negative when the load transfer lifts a wheel (-960 N on the inside
rear wheel after 0.24 s of full braking at 25 m/s with 0.07 rad of steering), which reverses
that wheel's tyre force, so a lifted wheel can still lock with no brake torque at all.
State mapping (theirs → ours): CoG position (KS: rear axle + lr along the heading), heading,
body-frame velocity (ST/STD: v cos β, v sin β; MB: its x4, x11; KS: v, v lr tan δ / L),
yaw rate, steering angle. Hidden states (wheel speeds, suspension, slip angle) stay in the
adapter; :meth:`CommonRoadPlant.signals` exposes the wheel speeds. Integration: fixed-step
RK4 of the model's right-hand side at ``dt`` (like the ``dartmpc`` plant); a math error or a
non-finite state gives a NaN state (the simulator stops cleanly).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dartmpc.errors import ConfigError

MODELS = ("ks", "st", "std", "mb")
"""CommonRoad models with an adapter."""

PARAMETER_SETS = (1, 2, 3)
"""The package's passenger-car parameter sets (4 is a truck with trailer)."""

DEFAULT_SET = 2
"""BMW 320i."""

DEFAULT_SERVO = 20.0
"""Steering servo bandwidth (1/s) between the steering command and the model's rate input."""

V_STOP = 0.05
"""Speed (m/s) below which braking fades out (tanh), so the car never reverses."""


def _package() -> Any:
    try:
        import vehiclemodels  # noqa: F401  (the commonroad-vehicle-models package)
    except ImportError:
        raise ConfigError("CommonRoad vehicle models need the 'commonroad' extra "
                          "(pip install 'dartmpc[commonroad]')") from None
    import vehiclemodels.vehicle_parameters as vp

    return vp


def parameters(set_id: int, steer_rate: float | None = None) -> Any:
    """The package's parameter set ``set_id`` (an OmegaConf mapping); ``steer_rate`` (rad/s)
    replaces its steering-rate limit."""
    if set_id not in PARAMETER_SETS:
        raise ConfigError(f"CommonRoad parameter set must be one of {PARAMETER_SETS}, got {set_id}")
    p = _package().setup_vehicle_parameters(vehicle_id=set_id)
    if steer_rate is not None:
        if not (math.isfinite(steer_rate) and steer_rate > 0):
            raise ConfigError(f"steer_rate must be > 0 rad/s, got {steer_rate!r}")
        p.steering.v_max, p.steering.v_min = float(steer_rate), -float(steer_rate)
    return p


def spec_sheet(set_id: int = DEFAULT_SET, *, name: str | None = None,
               steer_rate: float | None = None) -> Any:
    """The spec sheet (:class:`~dartmpc.vehicle.params.VehicleParams`) of parameter set
    ``set_id``, read from the package: mass, yaw inertia, axle distances ``a``/``b``,
    footprint ``l``/``w``, CoG height ``h_cg``, steering limits, ``a_max`` (drive force
    m a_max up to ``v_switch``, then power m a_max v_switch; brake force m a_max), ``v_max``,
    engine / brake split ``T_se`` / ``T_sb`` (driven axle, brake balance). For the
    ``dartmpc`` plant: magic-formula axles from the package's tyre (peak ``p_dy1``, shape
    ``p_cy1``, curvature ``p_ey1``, zero-slip stiffness ``-p_ky1`` per unit load, both axles),
    the servo :data:`DEFAULT_SERVO`, no drag or rolling resistance (the models have none)."""
    from dartmpc.vehicle.params import VehicleParams

    p = parameters(set_id, steer_rate)
    t, lon = p.tire, p.longitudinal
    B = -float(t.p_ky1) / (float(t.p_cy1) * float(t.p_dy1))
    a_max = float(lon.a_max)
    return VehicleParams(
        name=name or f"commonroad-{set_id}", m=float(p.m), Iz=float(p.I_z), lf=float(p.a),
        lr=float(p.b), length=float(p.l), width=float(p.w), h_cg=float(p.h_cg),
        mu=float(t.p_dy1), B=B, C=float(t.p_cy1), E=float(t.p_ey1), B_r=B,
        K_delta=DEFAULT_SERVO, delta_max=float(p.steering.max),
        delta_rate_max=float(p.steering.v_max), F_drive_max=float(p.m) * a_max,
        P_max=float(p.m) * a_max * float(lon.v_switch), F_brake_max=float(p.m) * a_max,
        c_drag=0.0, c_roll=0.0, v_max=float(lon.v_max), drive_front_share=float(p.T_se),
        brake_front_share=float(p.T_sb))


def peak_slip(tire: Any) -> float:
    """Longitudinal slip (-) of the magic formula's force peak (pure slip, no camber) of a
    CommonRoad tyre parameter set: the first maximum of sin(C atan(B k - E (B k - atan B k)))
    with B = p_kx1 / (p_cx1 p_dx1), on a 1e-4 grid up to slip 1."""
    C, E = float(tire.p_cx1), float(tire.p_ex1)
    B = float(tire.p_kx1) / (C * float(tire.p_dx1))
    k = np.linspace(0.0, 1.0, 10001)
    F = np.sin(C * np.arctan(B * k - E * (B * k - np.arctan(B * k))))
    return float(k[int(np.argmax(F))])


class WheelSlipControl:
    """ABS and traction control of the MB adapter (module docstring): per wheel, the brake
    torque (and the drive torque) is scaled by a factor that falls linearly from 1 at slip
    ``lo`` to 0 at slip ``hi`` (braking slip for the brake, wheel-spin slip for the drive);
    ``lo``, ``hi`` = 2/3 and 4/3 of the tyre's :func:`peak_slip`.

    The slips and wheel ground speeds are the MB model's own formulas
    (``vehicle_dynamics_mb``: slip 1 - R_w omega / u_w, u_w the wheel's ground speed along its
    heading, kinematic below 0.1 m/s where the model sets the slips to 0)."""

    def __init__(self, p: Any) -> None:
        from vehiclemodels.utils.acceleration_constraints import acceleration_constraints

        self.p = p
        self._accel = acceleration_constraints
        k = peak_slip(p.tire)
        self.lo, self.hi = 2.0 * k / 3.0, 4.0 * k / 3.0
        fb, fe = float(p.T_sb), float(p.T_se)
        self._brake = (0.5 * fb, 0.5 * fb, 0.5 * (1 - fb), 0.5 * (1 - fb))
        self._drive = (0.5 * fe, 0.5 * fe, 0.5 * (1 - fe), 0.5 * (1 - fe))

    def ground_speeds(self, x: list[float]) -> tuple[float, float, float, float]:
        """Each wheel's ground speed along its heading (m/s, >= 0): lf, rf, lr, rr."""
        p = self.p
        d, vx, r, vy = x[2], x[3], x[5], x[10]
        c, s = math.cos(d), math.sin(d)
        lat = (vy + p.a * r) * s
        return (max((vx + 0.5 * p.T_f * r) * c + lat, 0.0),
                max((vx - 0.5 * p.T_f * r) * c + lat, 0.0),
                max(vx + 0.5 * p.T_r * r, 0.0), max(vx - 0.5 * p.T_r * r, 0.0))

    def _fade(self, slip: float) -> float:
        return min(max((self.hi - slip) / (self.hi - self.lo), 0.0), 1.0)

    def correct(self, x: list[float], f: list[float], a: float) -> None:
        """Add to the wheel equations of ``f`` (the model's right-hand side at ``x`` under
        acceleration input ``a``) the difference between the limited and the model's torques."""
        p = self.p
        if abs(x[3]) < 0.1:
            return
        a = self._accel(x[3], a, p.longitudinal)
        T = p.m * p.R_w * a
        shares = self._brake if a <= 0.0 else self._drive
        for i, u_w in enumerate(self.ground_speeds(x)):
            j = 23 + i
            if x[j] < 0.0 or u_w <= 0.0:
                continue
            slip = 1.0 - p.R_w * x[j] / u_w
            fade = self._fade(slip if a <= 0.0 else -slip)
            f[j] += (fade - 1.0) * shares[i] * T / p.I_y_w


class CommonRoadPlant:
    """A CommonRoad model behind the plant protocol (module docstring: inputs, mapping).

    Args:
        model: ``ks`` | ``st`` | ``std`` | ``mb``.
        set_id: parameter set (1, 2, 3).
        dt: RK4 step, s.
        servo: steering servo bandwidth, 1/s.
        steer_rate: steering-rate limit override, rad/s (None: the parameter set's).
        slip_control: MB only: ABS and traction control (:class:`WheelSlipControl`); False
            runs the raw model.
    """

    def __init__(self, model: str, set_id: int = DEFAULT_SET, *, dt: float = 0.002,
                 servo: float = DEFAULT_SERVO, steer_rate: float | None = None,
                 slip_control: bool = True) -> None:
        if model not in MODELS:
            raise ConfigError(f"unknown CommonRoad model {model!r} (known: {', '.join(MODELS)})")
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigError(f"plant step dt must be > 0, got {dt!r}")
        if not (math.isfinite(servo) and servo > 0):
            raise ConfigError(f"servo bandwidth must be > 0 1/s, got {servo!r}")
        self.model, self.set_id, self.servo = model, set_id, float(servo)
        self.p = parameters(set_id, steer_rate)
        opts = "" if servo == DEFAULT_SERVO else f",servo={servo:g}"
        opts += "" if steer_rate is None else f",steer_rate={steer_rate:g}"
        opts += "" if slip_control or model != "mb" else ",slip_control=0"
        self.name = f"commonroad-{model}:{set_id}{opts}"
        self.dt = float(dt)
        self.delta_max = float(self.p.steering.max)
        self._f = _rhs(model)
        self._a_max = float(self.p.longitudinal.a_max)
        self._v_switch = float(self.p.longitudinal.v_switch)
        self._L = float(self.p.a + self.p.b)
        self._slip = WheelSlipControl(self.p) if model == "mb" and slip_control else None
        self._last: NDArray | None = None
        self._full: list[float] | None = None
        self._rate = (float(self.p.steering.v_min), float(self.p.steering.v_max))

    fault_conditions = ("rate",)
    """Conditions :meth:`set_conditions` can change (:mod:`dartmpc.sim.faults`)."""

    def set_conditions(self, *, mu_scale: float = 1.0, rate_scale: float = 1.0,
                       noise: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Scale the steering-rate limit by ``rate_scale`` (in (0, 1]) from now on (fault
        injection); friction and process noise are not features of the CommonRoad models."""
        if mu_scale != 1.0 or any(noise):
            raise ConfigError(f"plant {self.name}: only the steering-rate limit can change")
        if not 0.0 < rate_scale <= 1.0:
            raise ConfigError(f"plant conditions: rate_scale in (0, 1], got {rate_scale!r}")
        self.p.steering.v_min, self.p.steering.v_max = (v * rate_scale for v in self._rate)

    # --- state mapping -------------------------------------------------------------------
    def _theirs(self, s: NDArray) -> list[float]:
        x, y, psi, vx, vy, r, d = (float(v) for v in s)
        p = self.p
        if self.model == "ks":
            return [x - p.b * math.cos(psi), y - p.b * math.sin(psi), d, vx, psi]
        st = [x, y, d, math.hypot(vx, vy), psi, r, math.atan2(vy, vx) if vx > 0 else 0.0]
        if self.model == "st":
            return st
        if self.model == "std":
            from vehiclemodels.init_std import init_std

            return list(init_std(st, p))
        from vehiclemodels.init_mb import init_mb

        full = list(init_mb(st, p))
        if self._slip is not None:   # free rolling per wheel, not at the CoG's speed
            full[23:27] = [u / p.R_w for u in self._slip.ground_speeds(full)]
        return full

    def _ours(self, x: list[float]) -> NDArray:
        p = self.p
        if self.model == "ks":
            xr, yr, d, v, psi = x
            tan = math.tan(d)
            return np.array((xr + p.b * math.cos(psi), yr + p.b * math.sin(psi), psi, v,
                             v * p.b * tan / self._L, v * tan / self._L, d))
        if self.model in ("st", "std"):
            v, beta = x[3], x[6]
            return np.array((x[0], x[1], x[4], v * math.cos(beta), v * math.sin(beta), x[5], x[2]))
        return np.array((x[0], x[1], x[4], x[3], x[10], x[5], x[2]))

    def _speed(self, x: list[float]) -> float:
        return x[3] * math.cos(x[6]) if self.model in ("st", "std") else x[3]

    # --- protocol ------------------------------------------------------------------------
    def reset(self, state: NDArray) -> NDArray:
        """Put the car in ``state``; wheel speeds free rolling, suspension at rest."""
        self._full = self._theirs(np.asarray(state, dtype=float))
        self._last = self._ours(self._full)
        return self._last

    def advance(self, state: NDArray, u: tuple[float, float], duration: float) -> NDArray:
        """RK4 steps of ``dt`` plus a fractional last step under the constant command ``u``."""
        if not (math.isfinite(duration) and duration >= 0.0):
            raise ConfigError(f"advance duration must be finite and >= 0, got {duration!r}")
        if self._last is None or not (state is self._last or np.array_equal(state, self._last)):
            self.reset(state)
        dcmd = min(max(float(u[0]), -self.delta_max), self.delta_max)
        ped = min(max(float(u[1]), -1.0), 1.0)
        n = int(duration / self.dt + 1e-9)
        steps = [self.dt] * n
        rem = duration - n * self.dt
        if rem > 1e-9 * self.dt:
            steps.append(rem)
        x = self._full
        try:
            for h in steps:
                x = self._rk4(x, dcmd, ped, h)
            out = self._ours(x)
        except (ArithmeticError, ValueError):
            x, out = [math.nan] * len(x), np.full(7, math.nan)
        if not np.isfinite(out).all():
            out = np.full(7, math.nan)
        self._full, self._last = x, out
        return out

    def signals(self) -> dict[str, float]:
        """Wheel angular speeds (rad/s) of STD / MB; the slip angle of ST / STD (rad)."""
        x = self._full
        if x is None:
            return {}
        if self.model == "std":
            return {"omega_f_radps": x[7], "omega_r_radps": x[8], "beta_rad": x[6]}
        if self.model == "st":
            return {"beta_rad": x[6]}
        if self.model == "mb":
            return {"omega_lf_radps": x[23], "omega_rf_radps": x[24], "omega_lr_radps": x[25],
                    "omega_rr_radps": x[26], "roll_rad": x[6]}
        return {}

    # --- integration ---------------------------------------------------------------------
    def _inputs(self, x: list[float], dcmd: float, ped: float) -> list[float]:
        v = self._speed(x)
        if ped > 0.0:
            a = ped * (self._a_max if v <= self._v_switch else self._a_max * self._v_switch / v)
        else:
            a = ped * self._a_max * math.tanh(max(v, 0.0) / V_STOP)
        return [self.servo * (dcmd - x[2]), a]

    def _rhs(self, x: list[float], dcmd: float, ped: float) -> list[float]:
        u = self._inputs(x, dcmd, ped)
        f = self._f(list(x), u, self.p)
        if self._slip is not None:
            self._slip.correct(x, f, u[1])
        return f

    def _rk4(self, x: list[float], dcmd: float, ped: float, h: float) -> list[float]:
        f = self._rhs
        k1 = f(x, dcmd, ped)
        x2 = [a + 0.5 * h * b for a, b in zip(x, k1)]
        k2 = f(x2, dcmd, ped)
        x3 = [a + 0.5 * h * b for a, b in zip(x, k2)]
        k3 = f(x3, dcmd, ped)
        x4 = [a + h * b for a, b in zip(x, k3)]
        k4 = f(x4, dcmd, ped)
        out = [a + h / 6.0 * (b + 2.0 * (c + d) + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
        if self.model == "std":
            out[7], out[8] = max(out[7], 0.0), max(out[8], 0.0)
        elif self.model == "mb":
            for i in range(23, 27):
                out[i] = max(out[i], 0.0)
        return out


def _rhs(model: str) -> Callable[..., list]:
    _package()
    if model == "ks":
        from vehiclemodels.vehicle_dynamics_ks import vehicle_dynamics_ks as f
    elif model == "st":
        from vehiclemodels.vehicle_dynamics_st import vehicle_dynamics_st as f
    elif model == "std":
        from vehiclemodels.vehicle_dynamics_std import vehicle_dynamics_std as f
    else:
        from vehiclemodels.vehicle_dynamics_mb import vehicle_dynamics_mb as f
    return f
