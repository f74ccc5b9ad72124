"""System identification on the plant, as the paper does in CARLA / Gazebo.

The controller never reads the plant: it gets an :class:`IdentifiedParams` built from
experiments on the plant (steering step, pedal steps and coast-downs, small-amplitude
steady-state cornering, a coasting ramp-steer, braking with a steering pulse) plus the spec-sheet geometry (m, Iz, lf, lr,
length, width, limits). Every manoeuvre drives the plant through the plant protocol
(:mod:`dartmpc.plants.base`: ``reset`` then ``advance``): ``plant`` (default: the ``dartmpc``
plant of the spec sheet ``params``); ``params`` is read only as the spec sheet (geometry,
mass, steering and speed limits, and the rated friction that sizes the manoeuvres).

Fitted models (controller-side, body frame, SI units):
- steering actuator  delta_a' = K_delta (delta - delta_a)            K_delta in 1/s
- longitudinal       v_x'     = K_p p - K_f v_x                      K_p m/s^2, K_f 1/s
- coast-down         m v_x'   = -(c_roll + c_drag v_x^2)             N, N/(m/s)^2
- lateral (linear)   Fy_f = Cf a_f,  Fy_r = Cr a_r                   N/rad per axle
- lateral (limit)    Fy = D sin(C atan(B a)), B = C_a / (C D) per axle (same Cf, Cr):
                     Fyf_max, Fyr_max = D (N) and shape_f, shape_r = C, from a coasting
                     ramp-steer past the limit
- braking stability  brake_stable_speed (m/s): the highest speed from which braking leaves
                     the yaw mode damped (a steering pulse while braking)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from dartmpc.errors import ConfigError
from dartmpc.vehicle.params import VehicleParams
from dartmpc.vehicle.plant import Plant, PlantState, initial_state
from dartmpc.vehicle.tyre import magic_formula


@dataclass(frozen=True)
class IdentifiedParams:
    """What a controller knows about the car: identified dynamics plus spec-sheet geometry.

    Attributes:
        name: vehicle name.
        m: mass, kg.  Iz: yaw inertia, kg m^2.  lf, lr: CoG to front / rear axle, m.
        length, width: footprint box, m.
        delta_max: steering angle limit, rad.  delta_rate_max: steering rate limit, rad/s.
        v_max: speed limit, m/s.
        K_delta: steering actuator bandwidth, 1/s.
        K_p: pedal -> acceleration gain of the one-gain map (paper), m/s^2 per unit pedal.
        K_p_drive, K_p_brake: the same gain fitted on drive (p >= 0) / brake (p <= 0) only.
        K_f: linear speed damping of the longitudinal model, 1/s.
        c_drag: drag coefficient from the coast-down, N/(m/s)^2.  c_roll: rolling force, N.
        Cf, Cr: linear cornering stiffness per axle, N/rad.
        Fyf_max, Fyr_max: peak lateral force per axle of the fitted magic-formula tyre, N.
        shape_f, shape_r: its shape factors, -.
        brake_stable_speed: highest speed from which braking at ``brake_stable_pedal`` (share
            of the maximum brake force, -) leaves the yaw mode damped, m/s
            (:func:`identify_brake_stability`).
    """

    name: str
    m: float
    Iz: float
    lf: float
    lr: float
    length: float
    width: float
    delta_max: float
    delta_rate_max: float
    v_max: float
    K_delta: float
    K_p: float
    K_p_drive: float
    K_p_brake: float
    K_f: float
    c_drag: float
    c_roll: float
    Cf: float
    Cr: float
    Fyf_max: float
    Fyr_max: float
    shape_f: float
    shape_r: float
    brake_stable_speed: float
    brake_stable_pedal: float

    @property
    def wheelbase(self) -> float:
        """Wheelbase lf + lr, m."""
        return self.lf + self.lr


def identify_steering(params: VehicleParams, *, step_rad: float = 0.02, speed: float = 10.0,
                      duration: float = 1.0, t_step: float = 0.1, sample_dt: float = 0.002,
                      noise_rad: float = 0.0, rng: np.random.Generator | None = None,
                      plant: Any = None, rate: float | None = None) -> dict[str, Any]:
    """Fit K_delta of the first-order steering model to a steering step on the plant.

    The car coasts straight from ``speed`` m/s; at ``t_step`` s the steering command jumps from 0
    to ``step_rad`` rad and delta_a(t) is sampled every ``sample_dt`` s (optionally with
    Gaussian measurement noise of std ``noise_rad`` rad from ``rng``). K_delta and a dead time
    are fitted by nonlinear least squares of the first-order step response over everything
    after the step; the model includes the rate limit (``rate``, default the spec sheet's
    delta_rate_max: a ramp at the limit until K_delta (step - delta_a) falls below it), so a
    large step does not bias the fit.

    Returns:
        dict with ``K_delta_1ps`` (1/s), ``t_offset_s`` (fitted dead time, s), ``rmse_rad``
        (fitted response vs measurement after the step), ``fit_points`` (samples fitted),
        ``step_rad``, ``t_step_s``, ``speed_mps`` and the arrays ``t``, ``delta_cmd``,
        ``delta_a`` (measured) and ``delta_fit`` (rad) for plotting.

    Raises:
        ConfigError: the step is not within the steering limit or the response is unusable.
    """
    if not 0.0 < abs(step_rad) <= params.delta_max:
        raise ConfigError(f"steering step must be in (0, delta_max={params.delta_max}] rad")
    if noise_rad > 0.0 and rng is None:
        raise ConfigError("measurement noise needs an rng")
    plant = Plant(params) if plant is None else plant
    n = round(duration / sample_dt)
    t = np.arange(n + 1) * sample_dt
    x = plant.reset(initial_state(v=speed))
    d_a = np.empty(n + 1)
    d_cmd = np.where(t >= t_step - 1e-12, step_rad, 0.0)
    d_a[0] = x[PlantState.DELTA]
    for i in range(n):
        x = plant.advance(x, (d_cmd[i], 0.0), sample_dt)
        d_a[i + 1] = x[PlantState.DELTA]
    if noise_rad > 0.0:
        d_a = d_a + rng.normal(0.0, noise_rad, d_a.shape)
    after = t >= t_step
    tau, meas = t[after] - t_step, d_a[after]
    reached = np.nonzero(meas / step_rad >= 1.0 - math.exp(-1.0))[0]
    if reached.size == 0 or reached[0] == 0:
        raise ConfigError("steering response does not reach 63 % of the step; cannot fit")
    rate = params.delta_rate_max if rate is None else rate

    def resid(z: np.ndarray) -> np.ndarray:
        return _step_response(tau - z[1], step_rad, z[0], rate) - meas

    fit = least_squares(resid, x0=[1.0 / tau[reached[0]], 0.0],
                        bounds=([1e-3, -0.5 * duration], [1e4, 0.5 * duration]))
    k_delta, t_off = (float(v) for v in fit.x)
    d_fit = np.where(after, _step_response(t - t_step - t_off, step_rad, k_delta, rate), 0.0)
    rmse = float(np.sqrt(np.mean(fit.fun ** 2)))
    return {"K_delta_1ps": float(k_delta), "t_offset_s": float(t_off), "rmse_rad": rmse,
            "fit_points": int(tau.size), "step_rad": float(step_rad), "t_step_s": t_step,
            "speed_mps": speed, "t": t, "delta_cmd": d_cmd, "delta_a": d_a, "delta_fit": d_fit}


def identify_steering_rate(params: VehicleParams, *, plant: Any = None, speed: float = 10.0,
                           duration: float = 0.5, sample_dt: float = 0.002,
                           tolerance: float = 0.02) -> dict[str, Any]:
    """Measure the steering-rate limit from a large steering step (``min(0.3, delta_max / 2)``
    rad from straight coasting at ``speed`` m/s): the largest slope of delta_a (rad/s).

    Returns:
        dict with ``measured_radps``, ``spec_radps`` (the spec sheet's delta_rate_max),
        ``rate_radps`` (the value to use: the spec sheet's when the measurement agrees within
        ``tolerance``, else the measurement) and ``step_rad``.
    """
    plant = Plant(params) if plant is None else plant
    step = min(0.3, 0.5 * params.delta_max)
    x = plant.reset(initial_state(v=speed))
    d = [x[PlantState.DELTA]]
    for _ in range(round(duration / sample_dt)):
        x = plant.advance(x, (step, 0.0), sample_dt)
        d.append(x[PlantState.DELTA])
    measured = float(np.max(np.abs(np.diff(d))) / sample_dt)
    if not (math.isfinite(measured) and measured > 0):
        raise ConfigError("steering-rate identification: the steering angle did not move")
    spec = float(params.delta_rate_max)
    use = spec if abs(measured / spec - 1.0) <= tolerance else measured
    return {"measured_radps": measured, "spec_radps": spec, "rate_radps": use,
            "step_rad": step}


def _step_response(tau: np.ndarray, step: float, k: float, rate: float) -> np.ndarray:
    """Response (rad) of delta_a' = clip(k (step - delta_a), +-rate) from 0, at times tau (s)."""
    tau = np.clip(tau, 0.0, None)
    a = abs(step)
    ramp_to = a - rate / k                      # angle at which the rate limit releases
    if ramp_to <= 0.0:
        y = a * (1.0 - np.exp(-k * tau))
    else:
        t_r = ramp_to / rate
        y = np.where(tau < t_r, rate * tau, a - rate / k * np.exp(-k * (tau - t_r)))
    return math.copysign(1.0, step) * y


def identify_pedal(params: VehicleParams, *, pedals: tuple[float, ...] = (
        -0.6, -0.3, -0.1, 0.0, 0.25, 0.5, 0.75, 1.0), speed_fractions: tuple[float, ...] = (
        0.15, 0.3, 0.45, 0.6, 0.75), step_duration: float = 0.5, sample_dt: float = 0.05,
                   plant: Any = None) -> dict[str, Any]:
    """Fit the pedal map a = K_p p - K_f v from pedal steps and coast-downs on the plant.

    For every pedal level and start speed (fraction of v_max) the car drives straight and the
    pedal is held for ``step_duration`` s; v_x is sampled every ``sample_dt`` s and the
    acceleration is taken by central differences. The p = 0 runs are coast-downs and also give
    m a = -(c_roll + c_drag v^2) (mass from the spec sheet).

    Returns:
        dict with ``K_p`` (m/s^2), ``K_f`` (1/s), ``rmse_mps2``, ``r2`` of the linear map,
        ``K_p_drive`` / ``K_p_brake`` (separate fits), ``c_drag`` (N/(m/s)^2), ``c_roll`` (N),
        ``samples`` and the arrays ``p``, ``v``, ``a`` of all samples.
    """
    plant = Plant(params) if plant is None else plant
    n = round(step_duration / sample_dt)
    ps, vs, acc = [], [], []
    for frac in speed_fractions:
        for ped in pedals:
            x = plant.reset(initial_state(v=frac * params.v_max))
            v = [x[PlantState.VX]]
            for _ in range(n):
                x = plant.advance(x, (0.0, ped), sample_dt)
                v.append(x[PlantState.VX])
            v = np.asarray(v)
            a = (v[2:] - v[:-2]) / (2.0 * sample_dt)
            ps.append(np.full(a.size, ped))
            vs.append(v[1:-1])
            acc.append(a)
    p, v, a = np.concatenate(ps), np.concatenate(vs), np.concatenate(acc)
    A = np.column_stack([p, -v])
    (k_p, k_f), *_ = np.linalg.lstsq(A, a, rcond=None)
    resid = a - A @ np.array([k_p, k_f])
    r2 = 1.0 - float(resid @ resid) / float(((a - a.mean()) ** 2).sum())
    sub = {}
    for key, mask in (("K_p_drive", p >= 0), ("K_p_brake", p <= 0)):
        (kp_i, _), *_ = np.linalg.lstsq(A[mask], a[mask], rcond=None)
        sub[key] = float(kp_i)
    coast = p == 0.0
    (c_roll, c_drag), *_ = np.linalg.lstsq(np.column_stack([np.ones(coast.sum()), v[coast] ** 2]),
                                           -params.m * a[coast], rcond=None)
    return {"K_p": float(k_p), "K_f": float(k_f), "rmse_mps2": float(np.sqrt(np.mean(resid**2))),
            "r2": r2, **sub, "c_drag": float(c_drag), "c_roll": float(c_roll),
            "samples": int(a.size), "p": p, "v": v, "a": a}


def steady_cornering(params: VehicleParams, speed: float, delta: float, *,
                     settle: float = 6.0, average: float = 1.0, plant: Any = None) -> np.ndarray:
    """Drive a constant steering angle ``delta`` (rad) at ``speed`` (m/s) until steady.

    A PI speed loop on the pedal (updated every 20 ms) holds the speed; the returned plant
    state is averaged over the last ``average`` s of ``settle`` s.
    """
    plant = Plant(params) if plant is None else plant
    x = initial_state(v=speed, delta=delta)
    x[PlantState.R] = speed * delta / params.wheelbase
    x = plant.reset(x)
    step = 0.02
    n, n_avg = round(settle / step), round(average / step)
    integ, acc = 0.0, np.zeros(PlantState.SIZE)
    for i in range(n):
        e = speed - x[PlantState.VX]
        integ += e * step
        ped = min(1.0, max(-1.0, 0.5 * e + 1.0 * integ))
        x = plant.advance(x, (delta, ped), step)
        if i >= n - n_avg:
            acc += x
    return acc / n_avg


def identify_lateral(params: VehicleParams, *, speed: float | None = None,
                     deltas: tuple[float, ...] = (-0.012, -0.006, 0.006, 0.012),
                     plant: Any = None) -> dict[str, Any]:
    """Fit linear axle cornering stiffnesses (Cf, Cr) from small-amplitude steady cornering.

    For each steering angle the car settles on a circle at ``speed`` (default
    ``min(15, 0.75 v_max)`` m/s; the angles are scaled by ``min(1, L / 2.5 m)`` so a small
    car corners as gently); with the measured
    (vx, vy, r), steady-state equilibrium and the spec-sheet geometry give the axle forces
    Fy_f cos(delta) = m vx r lr / L and Fy_r = m vx r lf / L, and the slip angles
    a_f = delta - atan((vy + lf r) / vx), a_r = -atan((vy - lr r) / vx). Cf and Cr are
    least-squares slopes through the origin (N/rad per axle).

    Returns:
        dict with ``Cf``, ``Cr`` (N/rad), ``max_ay_mps2`` and the arrays ``alpha_f``,
        ``alpha_r`` (rad), ``Fy_f``, ``Fy_r`` (N).
    """
    m, lf, lr = params.m, params.lf, params.lr
    L = lf + lr
    speed = min(15.0, 0.75 * params.v_max) if speed is None else speed
    scale = min(1.0, L / 2.5)
    af, ar, fyf, fyr, ays = [], [], [], [], []
    for d in (scale * d for d in deltas):
        xs = steady_cornering(params, speed, d, plant=plant)
        vx, vy, r = xs[PlantState.VX], xs[PlantState.VY], xs[PlantState.R]
        ay = vx * r
        af.append(d - math.atan((vy + lf * r) / vx))
        ar.append(-math.atan((vy - lr * r) / vx))
        fyf.append(m * ay * lr / L / math.cos(d))
        fyr.append(m * ay * lf / L)
        ays.append(abs(ay))
    af, ar, fyf, fyr = map(np.asarray, (af, ar, fyf, fyr))
    cf = float(af @ fyf / (af @ af))
    cr = float(ar @ fyr / (ar @ ar))
    return {"Cf": cf, "Cr": cr, "max_ay_mps2": float(max(ays)), "alpha_f": af, "alpha_r": ar,
            "Fy_f": fyf, "Fy_r": fyr}


def identify_grip(params: VehicleParams, Cf: float, Cr: float, *, speed: float | None = None,
                  steer_rate: float = 0.02, sample_dt: float = 0.01,
                  max_sideslip: float = 0.12, plant: Any = None) -> dict[str, Any]:
    """Fit each axle's peak lateral force from a coasting ramp-steer to the friction limit.

    The car coasts (pedal 0, so no longitudinal tyre force) from ``speed`` m/s (default
    ``min(30, 0.75 v_max)``) while the steering command ramps up at ``steer_rate`` rad/s
    (scaled by ``min(1, L / 2.5 m)``); the plant state is sampled every ``sample_dt`` s until
    the sideslip exceeds ``max_sideslip`` rad (the car has passed the limit and starts to
    spin), the speed has halved or the ramp has reached the steering limit. With the lateral acceleration
    ``a_y = v̇y + v_x r`` and the yaw acceleration ``ṙ`` (central differences), the spec-sheet
    geometry gives the axle forces ``Fy_f cos δ = (m a_y lr + Iz ṙ) / L`` and
    ``Fy_r = (m a_y lf − Iz ṙ) / L``; each axle's ``(α, Fy)`` points are fitted by the
    simplified magic formula (:func:`dartmpc.vehicle.tyre.magic_formula`) with the zero-slip
    stiffness held at ``Cf`` / ``Cr``: least squares in the peak force ``D`` and the shape
    factor ``C`` in [1, 2].

    Returns:
        dict with ``Fyf_max``, ``Fyr_max`` (N), ``shape_f``, ``shape_r`` (−),
        ``max_ay_mps2``, the fit's ``rmse_N`` and the arrays ``alpha_f``, ``alpha_r`` (rad),
        ``Fy_f``, ``Fy_r`` (N).
    """
    m, iz, lf, lr = params.m, params.Iz, params.lf, params.lr
    L = lf + lr
    plant = Plant(params) if plant is None else plant
    speed = min(30.0, 0.75 * params.v_max) if speed is None else speed
    steer_rate = steer_rate * min(1.0, L / 2.5)
    x = plant.reset(initial_state(v=speed))
    rows, t = [x.copy()], 0.0
    t_end = params.delta_max / steer_rate + 1.0
    while True:
        t += sample_dt
        x = plant.advance(x, (min(steer_rate * t, params.delta_max), 0.0), sample_dt)
        if not np.isfinite(x).all():
            break
        rows.append(x.copy())
        vx, vy = x[PlantState.VX], x[PlantState.VY]
        if abs(math.atan2(vy, vx)) > max_sideslip or vx < 0.5 * speed or t > t_end:
            break
    X = np.asarray(rows)
    vx, vy, r, d = (X[:, k] for k in (PlantState.VX, PlantState.VY, PlantState.R,
                                      PlantState.DELTA))
    dvy = np.gradient(vy, sample_dt)
    dr = np.gradient(r, sample_dt)
    ay = dvy + vx * r
    sel = slice(1, -1)
    fyf = ((m * ay * lr + iz * dr) / L / np.cos(d))[sel]
    fyr = ((m * ay * lf - iz * dr) / L)[sel]
    af = (d - np.arctan((vy + lf * r) / vx))[sel]
    ar = (-np.arctan((vy - lr * r) / vx))[sel]
    if af.size < 20:
        raise ConfigError(f"grip identification: the ramp-steer from {speed} m/s gave "
                          f"{af.size} samples")

    def fit(alpha: np.ndarray, fy: np.ndarray, C_alpha: float) -> tuple[float, float, np.ndarray]:
        top = float(np.max(np.abs(fy)))
        res = least_squares(lambda z: magic_formula(alpha, C_alpha, z[0], z[1])[0] - fy,
                            x0=[top, 1.5], bounds=([0.5 * top, 1.0], [2.0 * top, 2.0]))
        return float(res.x[0]), float(res.x[1]), res.fun

    dfm, shf, rf = fit(af, fyf, Cf)
    drm, shr, rr = fit(ar, fyr, Cr)
    rmse = float(np.sqrt(np.mean(np.concatenate([rf, rr]) ** 2)))
    return {"Fyf_max": dfm, "Fyr_max": drm, "shape_f": shf, "shape_r": shr,
            "max_ay_mps2": float(np.max(np.abs(ay[sel]))), "rmse_N": rmse, "alpha_f": af,
            "alpha_r": ar, "Fy_f": fyf, "Fy_r": fyr}


BRAKE_TEST_PEDAL = 0.2
"""Brake pedal (share of the maximum brake force) of :func:`identify_brake_stability`; Plan B's
guard brakes at most this hard above the speed it finds (docs/tuning.md, "Plan B")."""


def identify_brake_stability(params: VehicleParams, *, pedal: float = BRAKE_TEST_PEDAL,
                             v_min: float = 20.0, v_step: float = 2.5, pulse: float = 0.02,
                             pulse_s: float = 0.2, settle_s: float = 1.5,
                             sample_dt: float = 0.01, plant: Any = None) -> dict[str, Any]:
    """The highest speed (m/s) from which the car brakes with yaw damping left: braking in a
    straight line with the brake ``pedal`` (share of the maximum brake force), a steering pulse
    of ``pulse`` rad (scaled by ``min(1, L / 2.5 m)``) for the first ``pulse_s`` s, then the
    wheels straight: the yaw rate must decay, ``|r|`` after a further ``settle_s`` s at most
    half its peak during the pulse. Speeds ``v_min``, ``v_min + v_step``, ... up to the spec
    sheet's ``v_max`` are tried in order; the result is the last speed before the first that
    fails (``v_max`` when none fails; ``v_min`` when the first fails). A car whose rear axle
    loses lateral grip under braking (load transfer, combined slip) passes the limit at speed:
    the yaw mode turns unstable and a braking car spins from a small steering correction.

    Returns:
        dict with ``brake_stable_speed`` (m/s), the ``pedal``, the ``speeds`` tried and each
        one's decay ratio ``ratios`` (``|r|`` at the end over its peak during the pulse).
    """
    plant = Plant(params) if plant is None else plant
    d = pulse * min(1.0, params.wheelbase / 2.5)
    n_pulse, n_all = round(pulse_s / sample_dt), round((pulse_s + settle_s) / sample_dt)
    speeds, ratios = [], []
    stable = None
    v = v_min
    while v <= params.v_max + 1e-9:
        x = plant.reset(initial_state(v=v))
        peak, r_end = 0.0, math.inf
        for k in range(n_all):
            x = plant.advance(x, (d if k < n_pulse else 0.0, -pedal), sample_dt)
            if not np.isfinite(x).all():
                break
            r = abs(float(x[PlantState.R]))
            if k < n_pulse:
                peak = max(peak, r)
            r_end = r
        ratio = r_end / peak if peak > 0 else math.inf
        speeds.append(v)
        ratios.append(ratio)
        if not ratio <= 0.5:
            break
        stable = v
        v += v_step
    top = float(params.v_max) if len(ratios) and ratios[-1] <= 0.5 else (
        float(stable) if stable is not None else float(v_min))
    return {"brake_stable_speed": top, "pedal": float(pedal), "speeds": speeds,
            "ratios": ratios}


@lru_cache(maxsize=16)
def identify_all(params: VehicleParams) -> IdentifiedParams:
    """Run all identification experiments on the ``dartmpc`` plant of ``params`` (cached per
    parameter set)."""
    return identify_on(params, Plant(params))


def identify_on(params: VehicleParams, plant: Any,
                progress: Any = None) -> IdentifiedParams:
    """Run all identification experiments on ``plant`` (plant protocol) with the spec sheet
    ``params``; ``progress(message)`` is called before each manoeuvre."""
    say = progress or (lambda _msg: None)
    say("steering steps (rate limit, K_delta)")
    rate = identify_steering_rate(params, plant=plant)["rate_radps"]
    st = identify_steering(params, plant=plant, rate=rate)
    say("pedal steps and coast-downs")
    pe = identify_pedal(params, plant=plant)
    say("steady cornering (cornering stiffness)")
    la = identify_lateral(params, plant=plant)
    say("coasting ramp-steer (tyre peak forces)")
    gr = identify_grip(params, la["Cf"], la["Cr"], plant=plant)
    say("braking with a steering pulse (yaw damping under braking)")
    bs = identify_brake_stability(params, plant=plant)
    return IdentifiedParams(
        name=params.name, m=params.m, Iz=params.Iz, lf=params.lf, lr=params.lr,
        length=params.length, width=params.width, delta_max=params.delta_max,
        delta_rate_max=rate, v_max=params.v_max,
        K_delta=st["K_delta_1ps"], K_p=pe["K_p"], K_p_drive=pe["K_p_drive"],
        K_p_brake=pe["K_p_brake"], K_f=pe["K_f"], c_drag=pe["c_drag"],
        c_roll=pe["c_roll"], Cf=la["Cf"], Cr=la["Cr"],
        Fyf_max=gr["Fyf_max"], Fyr_max=gr["Fyr_max"], shape_f=gr["shape_f"],
        shape_r=gr["shape_r"], brake_stable_speed=bs["brake_stable_speed"],
        brake_stable_pedal=bs["pedal"])
