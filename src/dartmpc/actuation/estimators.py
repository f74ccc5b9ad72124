"""Online estimators of the actuation delay t_a and the steering lag K_delta, with a bound.

The steering actuator of the plant (docs/architecture.md, "Time model"): a command issued at tau acts at
tau + t_a, and the steering angle then follows delta_a' = K_delta (delta - delta_a) (rate
limited). An estimator sees, once per low-level tick (period h, s), what the controller side
knows: the command it issued (rad), the measured steering angle (rad; NaN where it is not
measured), the measured yaw rate (rad/s) and speed (m/s).

Protocol (``ActuationEstimator``): ``update(t, delta_cmd, delta_meas, yaw_rate, vx)`` feeds
one tick; ``estimate`` is the :class:`ActuationEstimate` in use; ``reset()`` forgets
everything. ``estimate.status`` is ``warming-up`` (window not yet full, or no fit confirmed
yet), ``valid`` (the current window identifies both parameters) or ``invalid`` (not excited,
the fit is not identifiable / leaves the prior range, or disagrees with the last ones). The
values in use (``t_a``, ``t_a_bound``, ``K_delta``, ``K_delta_low``) are the last valid
ones, or the prior before the first valid window (``prior`` true; ``t_a_bound`` is then
the upper end of the prior's range, the only bound there is without data): an invalid
window never moves them (an unconfirmed one only raises the bound).

Methods (registry names of :func:`make_actuation_estimator`):

- ``lag-fit``: first-order-lag-plus-dead-time *output-error* fit over a sliding window. For
  each candidate delay d on a grid (``resolution`` s over the prior range) and each K_delta on
  a log grid over its range (``K_steps`` values) the model is simulated over the window from
  the delayed command (u linearly interpolated between ticks: a fractional delay; the
  actuator's rate limit applied), starting at the first measured angle, with the initial
  transient's amplitude fitted; its residual sum of squares against the measured angle is
  the fit. Fitting levels rather than increments keeps the fit unbiased and identifiable under
  sensor noise (an equation-error fit on increments drowns in a 0.5 mrad noise). The point
  estimate is the pair with the least residual (K_delta refined between grid values by a
  parabola in log K); the confidence set is every delay whose best residual is within an
  F-test of the least (SSE_d <= SSE_min (1 + F_{1,n_eff-2}(1 - alpha) / (n_eff - 2)), with
  n_eff the window's length corrected for the residuals' lag-1 autocorrelation);
  ``t_a_bound`` = the set's largest delay + ``resolution``, ``K_delta_low`` = the smallest
  K_delta fitted in the set. ``invalid``: no excitation, a flat residual profile over the
  delays (``min_contrast``), a fit that explains less than ``min_r2`` of the signal, or an
  estimate at the edge of / outside the prior range. The K_delta grid is fine (48 values
  over 2-60 1/s) so that its K_delta error does not trade against the delay
  (``docs/tuning.md``, "Actuation estimator").
  Where the angle runs at the rate limit (a car swinging on a delay it does not know) and
  this fit is not valid, the equation-error fit on the ticks away from the limit (exact on
  clean data, ``invalid`` under noise) decides: it gives a valid estimate earlier on such a
  swing (same section).
  Without steering measurement (``signal: yaw``) the measured yaw rate is fitted instead: the
  command drives the controller's single-track model of ``vehicle`` (cornering
  stiffnesses scaled by the issued pedal's combined slip and load transfer, mass, inertia;
  at the measured speed; :class:`_YawModel`) to a yaw rate w(t), and the same lag plus
  dead time maps the delayed w to the measured yaw rate (the linear maps commute), with a
  free gain for the tyres' departure from the linear model. Ticks below ``min_speed`` and
  beyond ``linear_share`` of the grip are left out; a window is fitted when at least
  ``min_fit_share`` of its ticks remain (``YAW_FIT_SHARE``; the angle path: half). The
  model is not the car (on the race car's plant its point estimate is up to 25 ms off): the
  bound adds ``model_margin`` (default 0.02 s on this path) and the K_delta set is widened
  by ``YAW_K_MARGIN`` (relative; a widened set reaching the prior range's end: ``invalid``,
  the window does not identify K_delta nor the t_a traded against it). Its health: a fit is used only once ``confirm``
  (``YAW_CONFIRM``) consecutive windows agree (t_a and K_delta sets overlapping; until then
  the values in use are held, their bound never below the new window's), and on both paths
  the prior K_delta stays in use while the window's K_delta set holds it.
- ``xcorr``: openpilot-``lagd``-style: the lag of the peak cross-correlation between the
  increments of the delayed command and of the measured angle over the window is the delay
  estimate (biased toward longer delays when the command is smooth and the lag slow: the
  lag's response smears the peak to its far side); bound = the largest lag whose correlation
  is above ``peak_share`` of the peak, + ``resolution``; K_delta from the least squares at
  the peak's lag.
- ``prior``: never estimates; reports the prior (the "assumed" controller as an estimator).

All times are in seconds, angles in rad, K_delta in 1/s.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any, Protocol, runtime_checkable

import numpy as np
from scipy.signal import lfilter
from scipy.stats import f as f_dist

from dartmpc.delay.estimators import build_registered
from dartmpc.errors import ConfigError
from dartmpc.vehicle.params import G, PRESETS, VehicleParams

STATUSES: tuple[str, ...] = ("warming-up", "valid", "invalid")

#: Default prior: the paper's offline actuation delay (s) and range the estimate must lie in.
PRIOR_T_A_S = 0.03
T_A_RANGE_S = (0.0, 0.3)
#: Without a steering-angle sensor (the yaw path) the default prior t_a (s): its first
#: confirmed fit comes seconds into a flying start, and the shift by the prior must not lose
#: the car meanwhile — 0.03 s lost the race car at a true 0.15-0.2 s; 0.1 s at a true 0.2 s
#: on Norisring. The range's middle, with the warm-up holding the speed and the limits on
#: this prior (``ActuationTracker.warming_up``; the cautious braking had lost the sedan on
#: commonroad-std over-shifted; ``docs/tuning.md``, "Online actuation estimation").
YAW_PRIOR_T_A_S = 0.15
#: Default prior steering bandwidth (1/s; the race car's identified value) and its range.
PRIOR_K_DELTA = 11.0
K_DELTA_RANGE = (2.0, 60.0)
#: Added to the yaw-rate path's bound (s): its linear single-track model is not the car
#: (``docs/tuning.md``, "Actuation estimator").
YAW_MODEL_MARGIN_S = 0.02
#: The yaw path's share of a window's ticks that must be in the tyres' linear range for a fit
#: (the angle path: 0.5; ``docs/tuning.md``, "Actuation estimator").
YAW_FIT_SHARE = 0.2
#: Relative widening of the yaw path's K_delta set (its model's K_delta is 8-13 % off on the
#: race car's plant; a set that excludes the prior by less does not leave it).
YAW_K_MARGIN = 0.3
#: Consecutive agreeing valid windows (t_a and K_delta sets overlapping) before the yaw path's
#: estimate is used (the angle path: 1).
YAW_CONFIRM = 3
#: On the angle path a valid window whose t_a set reaches more than this (s) above its point
#: estimate has newest ticks that disagree with the point — a delay that changed within the
#: window (at a steady delay the set is the point + 5-15 ms): the estimate is ``changing``
#: (``docs/tuning.md``, "Online actuation estimation").
CHANGE_SPREAD_S = 0.02
#: ``rest_start`` (the angle path at a controller's run start): the measured angle leaving the
#: first one by more than this (rad) before the delay a fit claims says the actuator was not
#: at rest (``docs/tuning.md``, "Online actuation estimation").
REST_TOL_RAD = 0.002


@dataclass(frozen=True)
class ActuationEstimate:
    """What an estimator reports (s, 1/s). ``t_a``/``K_delta``: point estimates in use;
    ``t_a_bound``: upper confidence bound on t_a; ``K_delta_low``: lower confidence bound on
    K_delta (the slowest actuator the data allow); ``status``: of the latest window;
    ``n``: ticks in that window; ``fresh``: the values come from the latest window;
    ``prior``: no window has been valid yet — ``t_a``/``K_delta`` are the prior and
    ``t_a_bound`` the upper end of its range (a controller shifts by the prior point value
    then, and keeps its speed limits to what the bound allows); ``changing``: the angle
    path's set reaches more than ``CHANGE_SPREAD_S`` above the point (the delay is changing;
    a controller shifts by the bound then, not by the point)."""

    status: str
    t_a: float
    t_a_bound: float
    K_delta: float
    K_delta_low: float
    n: int = 0
    fresh: bool = False
    prior: bool = False
    changing: bool = False

    def as_dict(self) -> dict[str, Any]:
        return {"status": self.status, "t_a_s": self.t_a, "t_a_bound_s": self.t_a_bound,
                "K_delta_1ps": self.K_delta, "K_delta_low_1ps": self.K_delta_low,
                "n": self.n, "fresh": self.fresh, "prior": self.prior,
                "changing": self.changing}


@runtime_checkable
class ActuationEstimator(Protocol):
    """An online estimate of (t_a, K_delta) with an upper bound on t_a."""

    name: str

    def update(self, t: float, delta_cmd: float, delta_meas: float, yaw_rate: float,
               vx: float, pedal: float = math.nan) -> None:
        """Feed one low-level tick at ``t`` (s): issued command, measured angle (NaN: none),
        yaw rate (rad/s), speed (m/s), issued pedal (-1 brake .. 1 drive; NaN: not known)."""
        ...

    @property
    def estimate(self) -> ActuationEstimate:
        """The estimate in use (last valid values, or the prior)."""
        ...

    def reset(self) -> None:
        """Forget all samples (back to the prior)."""
        ...


def _range(name: str, value: Any) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"actuation estimator: {name} must be two numbers [lo, hi]") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
        raise ConfigError(f"actuation estimator: {name} must satisfy 0 <= lo < hi, got {value!r}")
    return lo, hi


def _positive(name: str, value: Any, zero_ok: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"actuation estimator: {name} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and (v >= 0 if zero_ok else v > 0)):
        raise ConfigError(f"actuation estimator: {name} must be {'>= 0' if zero_ok else '> 0'}, "
                          f"got {value!r}")
    return v


class PriorOnly:
    """Never estimates: the prior (``t_a`` s, ``K_delta`` 1/s) with status ``invalid``."""

    name = "prior"

    def __init__(self, prior_t_a: float = PRIOR_T_A_S, prior_K_delta: float = PRIOR_K_DELTA,
                 **_: Any) -> None:
        self._est = ActuationEstimate("invalid", _positive("prior_t_a", prior_t_a, True),
                                      _positive("prior_t_a", prior_t_a, True),
                                      _positive("prior_K_delta", prior_K_delta),
                                      _positive("prior_K_delta", prior_K_delta), prior=True)

    def update(self, t: float, delta_cmd: float, delta_meas: float, yaw_rate: float,
               vx: float, pedal: float = math.nan) -> None:
        """Ignored."""

    @property
    def estimate(self) -> ActuationEstimate:
        return self._est

    def reset(self) -> None:
        """Nothing to forget."""


def _vehicle(value: Any) -> VehicleParams | None:
    if value is None or isinstance(value, VehicleParams):
        return value
    if isinstance(value, str) and value in PRESETS:
        return PRESETS[value]
    raise ConfigError(f"actuation estimator: vehicle must be a preset name "
                      f"({', '.join(PRESETS)}) or vehicle parameters, got {value!r}")


class _YawModel:
    """The controller's single-track model of ``car`` (spec sheet): states (v_y, r), input
    the steering angle, at the measured speed; advanced per tick (explicit substeps small
    enough for its fastest mode). Its tyres are linear in the slip angle with the zero-slip
    cornering stiffnesses scaled per axle by the issued pedal's combined slip, as the plant's
    friction ellipse with load transfer does: the pedal's longitudinal force (brake:
    ``p F_brake_max``; drive: ``p min(F_drive_max, P_max / v)``; split by the brake / drive
    shares) moves load ``m h_cg a_x / L`` between the axles (a_x: that force less drag and
    rolling resistance, over m) and takes ``q = F_x,axle / (mu F_z,axle)`` of each axle's
    ellipse: stiffness x ``(F_z / F_z,static) sqrt(1 - q^2)``. The pedal issued at tau acts
    with the steering issued at tau (both after t_a), so the scaling stays aligned with the
    fit's delayed model output. Braking at half pedal from 70 m/s takes the race car's rear
    stiffness to x 0.74 (the front's x 1.01): on the static stiffnesses the fit put K_delta at
    3.5 1/s there (truth 11; ``docs/tuning.md``, "Online actuation estimation"). Without a
    pedal (NaN) the static stiffnesses."""

    def __init__(self, car: VehicleParams, tick: float, min_speed: float) -> None:
        self.car = car
        self.m, self.Iz, self.lf, self.lr = car.m, car.Iz, car.lf, car.lr
        self.tick, self.min_speed = tick, min_speed
        self.reset()

    def reset(self) -> None:
        self.vy = self.r = 0.0

    def stiffnesses(self, pedal: float, vx: float) -> tuple[float, float]:
        """(Cf, Cr) (N/rad) under the car's pedal ``pedal`` at speed ``vx`` (m/s)."""
        car = self.car
        if not math.isfinite(pedal) or pedal == 0.0:
            return car.Cf, car.Cr
        p = min(max(pedal, -1.0), 1.0)
        v = max(vx, 0.0)
        if p > 0.0:
            fx = p * (min(car.F_drive_max, car.P_max / v) if v > 0.0 else car.F_drive_max)
            front = car.drive_front_share
        else:
            fx, front = p * car.F_brake_max, car.brake_front_share
        g = car.mu * G
        ax = min(max((fx - car.c_drag * v * v - car.c_roll) / car.m, -g), g)
        shift = car.m * car.h_cg * ax / car.wheelbase if car.load_transfer else 0.0
        scales = []
        for fz0, dfz, share in ((car.Fz_f, -shift, front), (car.Fz_r, shift, 1.0 - front)):
            fz = max(fz0 + dfz, 0.05 * fz0)
            q = min(abs(share * fx) / (car.mu * fz), 0.99)
            scales.append(fz / fz0 * math.sqrt(1.0 - q * q))
        return car.Cf * scales[0], car.Cr * scales[1]

    def step(self, delta: float, vx: float, pedal: float = math.nan) -> float:
        """Advance one tick under steering ``delta`` (rad) at speed ``vx`` (m/s) and the
        car's ``pedal``; the yaw rate (rad/s) at the start of the tick."""
        r0 = self.r
        v = max(float(vx), self.min_speed) if math.isfinite(vx) else self.min_speed
        Cf, Cr = self.stiffnesses(pedal, v)
        m, Iz, lf, lr = self.m, self.Iz, self.lf, self.lr
        a11, a12 = -(Cf + Cr) / (m * v), -v - (Cf * lf - Cr * lr) / (m * v)
        a21, a22 = -(Cf * lf - Cr * lr) / (Iz * v), -(Cf * lf * lf + Cr * lr * lr) / (Iz * v)
        b1, b2 = Cf / m, Cf * lf / Iz
        fastest = abs(a11) + abs(a22) + math.sqrt(abs(a12 * a21))
        n = max(1, math.ceil(self.tick * fastest / 0.2))
        h = self.tick / n
        vy, r = self.vy, self.r
        d = float(delta) if math.isfinite(delta) else 0.0
        for _ in range(n):
            dvy = a11 * vy + a12 * r + b1 * d
            dr = a21 * vy + a22 * r + b2 * d
            vy, r = vy + h * dvy, r + h * dr
        self.vy, self.r = vy, r
        return r0


class _WindowEstimator:
    """Sliding-window bookkeeping shared by the fitting estimators.

    ``tick``: sample period h (s; the log's / low-level loop's); ``window``: seconds of samples
    per fit (the first fits, from ``min_window`` s of samples on — after the largest
    candidate delay's worth of history — use what there is: the warm-up on the prior lasts
    ``min_window`` plus that history, not ``window``; a short first window is wider in its
    F-test set, not wrong); ``refit_every``: ticks between
    fits; ``min_excitation``: minimum standard
    deviation of the command over the window (rad) — below it the window is ``invalid``;
    ``rate_max``: actuator rate limit (rad/s; None: no limit); ``signal``: ``angle`` (measured
    steering angle) or ``yaw`` (measured yaw rate and speed through the linear single-track
    model of ``vehicle``, a preset name or :class:`VehicleParams`; ticks below ``min_speed``
    m/s left out; ``model_margin``: s added to the bound, default 0.02 s on the yaw path, 0
    on the angle); ``min_fit_share``: share of a window's ticks a fit needs (the yaw path
    leaves ticks out; default ``YAW_FIT_SHARE`` there, 0.5 on the angle); ``confirm``:
    consecutive agreeing valid windows before a fit is used (default ``YAW_CONFIRM`` on the
    yaw path, 1 on the angle); ``prior_*`` / ``*_range``: the prior and the range a valid
    estimate must lie in (``prior_t_a`` None: ``PRIOR_T_A_S`` on the angle path,
    ``YAW_PRIOR_T_A_S`` on the yaw path); ``rest_start``: the angle path's log starts with
    the actuator at rest at its first measured angle (a controller's run from its first tick
    on; not a log cut anywhere, nor an estimator started mid-run): the history before the
    first tick is taken as that angle, so the first fits come from ``min_window`` s on
    instead of ``min_window`` plus the largest candidate delay (0.52 instead of 0.82 s at
    the defaults). A fit on that assumed history is valid only when the measured angle stayed
    within ``rest_tol`` (rad) of the first one for the delay the fit claims (less one tick):
    an angle moving earlier says the actuator was not at rest. Once the window no longer
    needs it, the assumed history is not used
    (``docs/tuning.md``, "Online actuation estimation").
    """

    name = "window"

    def __init__(self, *, tick: float = 0.01, window: float = 3.0, refit_every: int = 10,
                 min_excitation: float = 0.004, rate_max: float | None = None,
                 signal: str = "angle", vehicle: Any = None,
                 min_speed: float = 3.0, model_margin: float | None = None,
                 linear_share: float = 0.35, min_fit_share: float | None = None,
                 confirm: int | None = None,
                 prior_t_a: float | None = None, t_a_range: Any = T_A_RANGE_S,
                 prior_K_delta: float = PRIOR_K_DELTA, K_delta_range: Any = K_DELTA_RANGE,
                 resolution: float = 0.005, min_window: float = 0.5,
                 rest_start: bool = False, rest_tol: float = REST_TOL_RAD) -> None:
        self.tick = _positive("tick", tick)
        self.window = _positive("window", window)
        if int(refit_every) != refit_every or refit_every < 1:
            raise ConfigError(f"actuation estimator: refit_every must be an integer >= 1, "
                              f"got {refit_every!r}")
        self.refit_every = int(refit_every)
        self.min_excitation = _positive("min_excitation", min_excitation, True)
        self.rate_max = None if rate_max is None else _positive("rate_max", rate_max)
        if signal not in ("angle", "yaw"):
            raise ConfigError(f"actuation estimator: signal must be angle or yaw, got {signal!r}")
        self.vehicle = _vehicle(vehicle)
        if signal == "yaw" and self.vehicle is None:
            raise ConfigError("actuation estimator: signal 'yaw' needs the vehicle (its "
                              "single-track model maps the command to a yaw rate)")
        self.signal = signal
        self.min_speed = _positive("min_speed", min_speed)
        self.linear_share = _positive("linear_share", linear_share)
        self._a_lin = (self.linear_share * self.vehicle.mu * 9.81 if self.vehicle is not None
                       else math.inf)
        # the yaw path fits a linear single-track model, not the car: its confidence set
        # (tight when the data are clean) is widened by this margin (s)
        self.model_margin = (_positive("model_margin", model_margin, True)
                             if model_margin is not None
                             else (YAW_MODEL_MARGIN_S if signal == "yaw" else 0.0))
        yaw = signal == "yaw"
        self.min_fit_share = _positive("min_fit_share", min_fit_share if min_fit_share
                                       is not None else (YAW_FIT_SHARE if yaw else 0.5))
        if not self.min_fit_share <= 1.0:
            raise ConfigError(f"actuation estimator: min_fit_share must be in (0, 1], "
                              f"got {min_fit_share!r}")
        confirm = confirm if confirm is not None else (YAW_CONFIRM if yaw else 1)
        if int(confirm) != confirm or confirm < 1:
            raise ConfigError(f"actuation estimator: confirm must be an integer >= 1, "
                              f"got {confirm!r}")
        self.confirm = int(confirm)
        self.K_margin = YAW_K_MARGIN if yaw else 0.0
        self.t_a_range = _range("t_a_range", t_a_range)
        self.K_range = _range("K_delta_range", K_delta_range)
        if prior_t_a is None:
            prior_t_a = YAW_PRIOR_T_A_S if yaw else PRIOR_T_A_S
        self.prior_t_a = _positive("prior_t_a", prior_t_a, True)
        self.prior_K = _positive("prior_K_delta", prior_K_delta)
        self.resolution = _positive("resolution", resolution)
        self.min_window = _positive("min_window", min_window)
        if not isinstance(rest_start, bool):
            raise ConfigError(f"actuation estimator: rest_start must be true or false, "
                              f"got {rest_start!r}")
        self.rest_start = rest_start and signal == "angle"
        self.rest_tol = _positive("rest_tol", rest_tol)
        lo, hi = self.t_a_range
        self.candidates = lo + self.resolution * np.arange(round((hi - lo) / self.resolution) + 1)
        self._lag_max = math.ceil(self.candidates[-1] / self.tick) + 1
        self._n = round(self.window / self.tick)
        self._n_min = min(self._n, round(self.min_window / self.tick))
        self._yaw = (_YawModel(self.vehicle, self.tick, self.min_speed)
                     if signal == "yaw" else None)
        self.reset()

    def reset(self) -> None:
        cap = self._n + self._lag_max + 2
        self._cmd: deque[float] = deque(maxlen=cap)   # the commands issued
        self._u: deque[float] = deque(maxlen=cap)     # the fit's input (command or model yaw)
        self._y: deque[float] = deque(maxlen=cap)     # the fit's output (angle or yaw rate)
        self._since = 0
        self._streak: list[tuple[float, ...]] = []   # consecutive agreeing valid fits
        # ``rest_start``: ticks seen, the assumed history's length (ticks; 0: none), the
        # first measured angle and the first tick (0-based) whose angle left it by rest_tol
        self._ticks, self._pad = 0, 0
        self._y0: float | None = None
        self._moved_at: int | None = None
        if self._yaw is not None:
            self._yaw.reset()
        self._est = ActuationEstimate("warming-up", self.prior_t_a,
                                      max(self.prior_t_a, self.t_a_range[1]),
                                      self.prior_K, self.prior_K, prior=True)

    @property
    def estimate(self) -> ActuationEstimate:
        return self._est

    def update(self, t: float, delta_cmd: float, delta_meas: float, yaw_rate: float,
               vx: float, pedal: float = math.nan) -> None:
        u = float(delta_cmd)
        y = float(delta_meas)
        x = u
        if self._yaw is not None:
            v = float(vx)
            x = self._yaw.step(u, v, float(pedal))
            r = float(yaw_rate)
            # the linear tyres hold below ``linear_share`` of the grip: beyond it (at the
            # limit, most of a racing corner) the tick is left out of the fit
            linear = math.isfinite(v * r) and abs(v * r) <= self._a_lin
            y = r if math.isfinite(v) and v > self.min_speed and linear else math.nan
        if self.rest_start:
            if self._ticks == 0 and math.isfinite(y):
                # the actuator at rest at the first measured angle before the first tick
                self._y0, self._pad = y, self._lag_max
                for _ in range(self._pad):
                    self._cmd.append(y)
                    self._u.append(y)
                    self._y.append(y)
            if (self._y0 is not None and self._moved_at is None
                    and not abs(y - self._y0) <= self.rest_tol):
                self._moved_at = self._ticks
            self._ticks += 1
        self._cmd.append(u)
        self._u.append(x)
        self._y.append(y)
        self._since += 1
        # with an assumed history, a fit also at the first tick whose real history suffices
        # (where a fit without one comes first): refits from there as without it
        first_real = bool(self._pad) and self._ticks == self._n_min + self._lag_max + 1
        if (len(self._u) >= self._n_min + self._lag_max + 1
                and (self._since >= self.refit_every or first_real)):
            self._since = 0
            self._refit()

    def _refit(self) -> None:
        u = np.fromiter(self._u, float)
        y = np.fromiter(self._y, float)
        padded = 0
        if self._pad:
            padded = max(0, y.size - self._ticks)   # assumed-history entries still held
            if padded and self._ticks >= self._n_min + self._lag_max + 1:
                u, y, padded = u[padded:], y[padded:], 0   # the real history suffices
            elif not padded:
                self._pad = 0
        fit = self.fit(u, y)
        if (fit is not None and padded and self._moved_at is not None
                and self._moved_at < fit[0] / self.tick - 1.0 - 1e-9):
            fit = None   # the angle moved before the delay the fit claims: not at rest
        n = min(self._n, y.size - self._lag_max - 1)
        prev = self._est
        if fit is None:
            self._streak = []
            self._est = replace(prev, status="invalid", n=n, fresh=False)
            return
        t_a, bound, K, K_low, K_high = fit
        last = self._streak[-1] if self._streak else None
        agrees = (last is not None and t_a <= last[1] and last[0] <= bound
                  and K_low <= last[4] and last[3] <= K_high)
        kept = self._streak[len(self._streak) - self.confirm + 1:] if agrees else []
        self._streak = kept + [fit]
        if len(self._streak) < self.confirm:
            # not confirmed yet: the values in use are held, their bound never below the
            # new window's (caution while the data disagree)
            self._est = replace(prev, status="warming-up" if prev.prior else "invalid", n=n,
                                fresh=False, t_a_bound=max(prev.t_a_bound, bound))
            return
        # the prior K_delta is only left when the window's set of K_delta excludes it
        if K_low <= self.prior_K <= K_high:
            K = self.prior_K
        # the yaw path's sets are wide by construction (its model is not the car): their
        # width does not say the delay changed
        changing = self.signal == "angle" and bound - t_a > CHANGE_SPREAD_S + 1e-9
        self._est = ActuationEstimate("valid", t_a, bound, K, min(K_low, K), n=n, fresh=True,
                                      changing=changing)

    def fit(self, u: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float] | None:
        """(t_a, t_a_bound, K_delta, K_delta_low) from the inputs ``u`` and outputs ``y`` on
        the tick grid (the last ``window`` s are fitted), or None when not identifiable."""
        raise NotImplementedError

    # --- shared pieces ---------------------------------------------------------------------
    def _excited(self, n: int) -> bool:
        """The commands of the newest ``n`` ticks vary by at least ``min_excitation``."""
        cmd = np.fromiter(self._cmd, float)[-n - 1:-1]
        return cmd.size > 1 and float(np.std(cmd)) >= self.min_excitation

    def _delayed(self, u: np.ndarray, k: np.ndarray) -> np.ndarray:
        """(M, len(k)): the input u(t_k - d_i) per candidate delay (linear interpolation)."""
        q = self.candidates / self.tick
        j = np.floor(q + 1e-9).astype(int)
        f = (q - j)[:, None]
        idx = k[None, :] - j[:, None]
        return (1.0 - f) * u[idx] + f * u[idx - 1]

    def _regressors(self, u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                  np.ndarray] | None:
        """(X (M, n): u(t_k - d_i) - y_k per candidate, target y_{k+1} - y_k (n,), mask (n,))
        over the last window, or None when the command is not excited."""
        n = min(self._n, y.size - self._lag_max - 1)   # the window grows to ``window``
        if n < self._n_min:
            return None
        end = y.size - 1                      # y[k+1] needed
        k = np.arange(end - n, end)           # fitted ticks
        dy = y[k + 1] - y[k]
        ok = np.isfinite(dy)
        if self.rate_max is not None and self.signal == "angle":
            ok &= np.abs(dy) < 0.9 * self.rate_max * self.tick
        if ok.sum() < max(20, n // 4) or not self._excited(n):
            return None
        ud = self._delayed(u, k)
        return ud - y[k][None, :], dy, ok

    def _in_range(self, t_a: float, K: float) -> bool:
        lo, hi = self.t_a_range
        # the largest candidate is the grid's edge: the truth may lie beyond it
        return (lo <= t_a < hi - 0.5 * self.resolution
                and self.K_range[0] <= K <= self.K_range[1])

    def _gain_to_K(self, a: np.ndarray) -> np.ndarray:
        a = np.clip(a, 1e-9, 1.0 - 1e-9)
        return -np.log1p(-a) / self.tick


@lru_cache(maxsize=1024)
def _f_quantile(q: float, dof: int) -> float:
    """Quantile ``q`` of the F(1, dof) distribution."""
    return float(f_dist.ppf(q, 1, dof))


class LagFit(_WindowEstimator):
    """First-order lag plus dead time, output-error least squares over a grid of delays and
    K_delta, F-test bound (see the module docstring). ``alpha``: the F-test's level (0.01: a
    99 % confidence set); ``min_contrast``: the best residual must be at most this share of
    the median delay's (a flat residual profile does not identify the delay → ``invalid``);
    ``min_r2``: the share of the signal's variance the best fit must explain; ``K_steps``:
    K_delta grid values over its range (log spaced); ``short_window`` (s): the newest part of
    the window is fitted on its own as well — when its confidence set excludes the whole
    window's estimate the delay has changed and the short fit is used; otherwise the bound is
    the larger of the two (None: no short fit)."""

    name = "lag-fit"

    def __init__(self, alpha: float = 0.01, min_contrast: float = 0.5, min_r2: float = 0.8,
                 K_steps: int = 48, short_window: float | None = 1.0, **kw: Any) -> None:
        alpha = float(alpha)
        if not 0.0 < alpha < 1.0:
            raise ConfigError(f"actuation estimator: alpha must be in (0, 1), got {alpha!r}")
        self.alpha = alpha
        self.min_contrast = _positive("min_contrast", min_contrast)
        self.min_r2 = float(min_r2)
        if not 0.0 <= self.min_r2 < 1.0:
            raise ConfigError(f"actuation estimator: min_r2 must be in [0, 1), got {min_r2!r}")
        if int(K_steps) != K_steps or K_steps < 5:
            raise ConfigError(f"actuation estimator: K_steps must be an integer >= 5, "
                              f"got {K_steps!r}")
        self.short_window = None if short_window is None else _positive("short_window",
                                                                         short_window)
        super().__init__(**kw)
        if self.short_window is not None and self.short_window >= self.window:
            raise ConfigError("actuation estimator: short_window must be shorter than window")
        self.K_grid = np.geomspace(self.K_range[0], self.K_range[1], int(K_steps))
        self._a = -np.expm1(-self.K_grid * self.tick)       # per-tick gain of each K

    def fit(self, u: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float] | None:
        n = min(self._n, y.size - self._lag_max - 1)   # the window grows to ``window``
        if n < self._n_min or not self._excited(n):
            return None
        k = np.arange(y.size - n, y.size)
        Z = self._simulate(u, y, k)
        whole = self._profile(Z, y[k])
        if whole is None and self._rate_limited(y[k]):
            # at the rate limit the simulated lag drifts off the car (the limit acts within
            # the tick): the equation-error fit on the ticks away from the limit decides
            reg = self._regressors(u, y)
            if reg is not None:
                X, dy, ok = reg
                whole = self._ee_profile(X[:, ok], dy[ok])
        if self.short_window is None:
            return None if whole is None else whole[:5]
        m = round(self.short_window / self.tick)
        # a short window spent mostly slewing at the rate limit does not identify the delay
        # (a ramp shifted in time is a ramp with an offset, which the free transient absorbs)
        slewing = self._limited_share(y[k[-m - 1:]]) > 0.3
        short = (self._profile(Z[:, :, -m:], y[k[-m:]])
                 if self._excited(m) and not slewing else None)
        if short is None:
            return None if whole is None else whole[:5]
        if whole is None:
            return short[:5]
        lo_i, hi_i = short[5]
        best_whole = round((whole[0] - self.t_a_range[0]) / self.resolution)
        if not lo_i <= best_whole <= hi_i:
            return short[:5]   # the delay changed within the window: the newest data decide
        return (whole[0], max(whole[1], short[1]), whole[2], min(whole[3], short[3]),
                max(whole[4], short[4]))

    def _simulate(self, u: np.ndarray, y: np.ndarray, k: np.ndarray) -> np.ndarray:
        """(M, J, n): the lag model's output at the ticks ``k`` per candidate delay and
        K_delta, driven by the input ``u`` delayed (the initial state's effect,
        c (1 - a)^k, is fitted separately). The lag is linear and commutes with the delay:
        ``u`` is filtered once per K_delta (in C) and the delays are read off by
        interpolation. Only where the measured angle ``y`` reaches 80 % of the actuator's
        rate limit in the window is the limit applied (an explicit loop from the first
        measured angle)."""
        yk = y[k]
        lim = self.rate_max * self.tick if self._rate_limited(yk) else None
        q = self.candidates / self.tick
        jd = np.floor(q + 1e-9).astype(int)
        f = (q - jd)[:, None]
        if lim is None:
            F = np.zeros((self._a.size, u.size + 1))
            for j, a in enumerate(self._a):       # F[j, i]: the state after inputs u[:i]
                F[j, 1:] = lfilter([a], [1.0, a - 1.0], u)
            idx = k[None, :] - jd[:, None]         # (M, n)
            Z = (1.0 - f)[None] * F[:, idx] + f[None] * F[:, idx - 1]   # (J, M, n)
            return np.ascontiguousarray(Z.transpose(1, 0, 2))
        ud = self._delayed(u, k)
        M, n = ud.shape
        ok = np.isfinite(yk)
        y0 = float(yk[np.argmax(ok)]) if ok.any() else 0.0
        a = self._a[None, :]
        K = self.K_grid[None, :]
        r, h = float(self.rate_max), self.tick
        g = r / K                         # the gap below which the lag is not rate limited
        out = np.empty((M, self._a.size, n))
        state = np.full((M, self._a.size), y0)
        for i in range(n):
            out[:, :, i] = state
            e = ud[:, i:i + 1] - state
            ae = np.abs(e)
            # exact over the tick (the command held): at the rate until the gap is r/K,
            # then the exponential of the lag
            t1 = np.maximum(ae - g, 0.0) / r
            rest = np.maximum(h - t1, 0.0)
            step = np.where(ae <= g, a * ae,
                            np.where(t1 >= h, r * h, (ae - g) + g * -np.expm1(-K * rest)))
            state += np.sign(e) * step
        return out

    def _limited_share(self, y: np.ndarray) -> float:
        """Share of the ticks of ``y`` at which the angle moves at >= 80 % of the rate limit."""
        if self.rate_max is None or self.signal != "angle" or y.size < 2:
            return 0.0
        dy = np.abs(np.diff(y))
        return float(np.mean(dy[np.isfinite(dy)] >= 0.8 * self.rate_max * self.tick)
                     if np.isfinite(dy).any() else 0.0)

    def _rate_limited(self, y: np.ndarray) -> bool:
        """The measured angle ``y`` reaches 80 % of the actuator's rate limit somewhere."""
        return bool(self.rate_max is not None and self.signal == "angle"
                    and np.nanmax(np.abs(np.diff(y)), initial=0.0)
                    >= 0.8 * self.rate_max * self.tick)

    def _ee_profile(self, X: np.ndarray, dy: np.ndarray) -> tuple | None:
        """The equation-error fit (increments, rate-limited ticks left out; exact on clean
        data, swamped by sensor noise — then ``invalid``): least squares of the gain per
        candidate delay, the same F-test set."""
        sxx = np.einsum("ij,ij->i", X, X)
        sxy = X @ dy
        if dy.size < 10 or not np.all(sxx > 0):
            return None
        a = sxy / sxx
        sse = np.maximum(float(dy @ dy) - sxy * a, 0.0)
        best = int(np.argmin(sse))
        sse_min = float(sse[best])
        if not sse_min <= self.min_contrast * float(np.median(sse)):
            return None
        K = self._gain_to_K(a)
        t_best, K_best = float(self.candidates[best]), float(K[best])
        if not (0.0 < a[best] < 1.0 and self._in_range(t_best, K_best)):
            return None
        return self._confidence(sse, best, dy - a[best] * X[best], t_best, K, K_best)

    def _profile(self, Z: np.ndarray, y: np.ndarray) -> tuple | None:
        """(t_a, bound, K, K_low, (lo, hi) confidence-set indices) of the output-error fit of
        ``y`` (n,) by the model outputs ``Z`` (M, J, n; :meth:`_simulate`), or None when it
        does not identify the delay."""
        ok = np.isfinite(y)
        if ok.sum() < max(20, self.min_fit_share * y.size):
            return None
        first = int(np.argmax(ok))
        Z, y, ok = Z[:, :, first:], y[first:], ok[first:]
        yo = y[ok]
        var = float(np.sum((yo - yo.mean()) ** 2))
        if not var > 0:
            return None
        yaw = self.signal == "yaw"
        Z = Z[:, :, ok]                                                # (M, J, n')
        kk = np.flatnonzero(ok).astype(float)
        G = (1.0 - self._a)[:, None] ** kk[None, :]                    # (J, n') free response
        Sgg = np.einsum("jk,jk->j", G, G)[None, :]
        Szz = np.einsum("mjk,mjk->mj", Z, Z)
        Szg = np.einsum("mjk,jk->mj", Z, G)
        Szy = Z @ yo
        Sgy = (G @ yo)[None, :]
        Syy = float(yo @ yo)
        if yaw:    # r = g z + c G: both free
            det = Szz * Sgg - Szg * Szg
            with np.errstate(divide="ignore", invalid="ignore"):
                g = (Szy * Sgg - Sgy * Szg) / det
                c = (Szz * Sgy - Szg * Szy) / det
            sse = Syy - g * Szy - c * Sgy
            sse = np.where(np.isfinite(sse) & (det > 0) & (g > 0.2) & (g < 5.0), sse, np.inf)
        else:      # the angle itself: unit gain, the initial transient free
            g = np.ones_like(Szz)
            c = (Sgy - Szg) / Sgg
            # ||y - z - c G||^2 at the least-squares c
            sse = Syy - 2.0 * Szy + Szz - (Sgy - Szg) ** 2 / Sgg
        sse = np.maximum(sse, 0.0)
        prof, K_of, j_best = self._refine(sse)                         # best K per delay
        if not np.isfinite(prof).any():
            return None
        best = int(np.nanargmin(np.where(np.isfinite(prof), prof, np.nan)))
        sse_min = float(prof[best])
        finite = prof[np.isfinite(prof)]
        if not sse_min <= self.min_contrast * float(np.median(finite)):
            return None
        if not 1.0 - sse_min / var >= self.min_r2:
            return None
        t_best, K_best = float(self.candidates[best]), float(K_of[best])
        jb = int(j_best[best])
        if jb in (0, self.K_grid.size - 1) or not self._in_range(t_best, K_best):
            return None
        # the residual of the best grid fit, for its autocorrelation
        r = yo - g[best, jb] * Z[best, jb] - c[best, jb] * G[jb]
        return self._confidence(prof, best, r, t_best, K_of, K_best)

    def _confidence(self, prof: np.ndarray, best: int, r: np.ndarray, t_best: float,
                    K_of: np.ndarray, K_best: float) -> tuple | None:
        """(t_a, bound, K, K_low, (lo, hi)) from the residual profile ``prof`` over the
        delays, its least ``best``, the best fit's residual ``r`` (its lag-1 autocorrelation
        corrects the F-test's degrees of freedom) and K_delta per delay ``K_of``; None when
        the confidence set reaches the grid's edge (the data do not bound the delay)."""
        sse_min = float(prof[best])
        rho = float(np.dot(r[1:], r[:-1]) / max(float(r @ r), 1e-300))
        rho = min(max(rho, 0.0), 0.99)
        dof = int(max(r.size * (1.0 - rho) / (1.0 + rho), 5.0)) - 2
        thresh = sse_min * (1.0 + _f_quantile(1.0 - self.alpha, dof) / dof) + 1e-18
        # the confidence set: the contiguous run of delays around the best within thresh
        lo_i = hi_i = best
        while lo_i > 0 and prof[lo_i - 1] <= thresh:
            lo_i -= 1
        while hi_i + 1 < prof.size and prof[hi_i + 1] <= thresh:
            hi_i += 1
        if hi_i == prof.size - 1:
            return None
        bound = float(self.candidates[hi_i]) + self.resolution + self.model_margin
        K_set = K_of[lo_i:hi_i + 1]
        # the yaw path's K_delta set widened by its model's relative error; reaching the
        # prior range's end there, the window does not identify K_delta (nor, traded
        # against it, t_a: on dart-gp a fit at K 2.5 1/s put t_a at 0.045 s, truth 0.15)
        K_low = float(np.min(K_set[np.isfinite(K_set)])) / (1.0 + self.K_margin)
        K_high = float(np.max(K_set[np.isfinite(K_set)])) * (1.0 + self.K_margin)
        if self.K_margin > 0 and not self.K_range[0] < K_low <= K_high < self.K_range[1]:
            return None
        return (t_best, bound, K_best, min(K_low, K_best), max(K_high, K_best), (lo_i, hi_i))

    def _refine(self, sse: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per delay (rows of ``sse`` (M, J)): the least SSE over K_delta and its K, both at
        the vertex of the parabola (in log K) through the grid's best value and its
        neighbours (the grid values at an edge), and the best grid index."""
        M, J = sse.shape
        j = np.argmin(sse, axis=1)
        rows = np.arange(M)
        jc = np.clip(j, 1, J - 2)
        s0, s1, s2 = sse[rows, jc - 1], sse[rows, jc], sse[rows, jc + 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            den = s0 - 2.0 * s1 + s2
            inner = (j == jc) & np.isfinite(den) & (den > 0)
            step = np.where(inner, 0.5 * (s0 - s2) / den, 0.0)
            step = np.where(np.isfinite(step), step, 0.0)
        step = np.clip(step, -1.0, 1.0)
        dlog = math.log(self.K_grid[1] / self.K_grid[0])
        K = np.exp(np.log(self.K_grid[j]) + step * dlog)
        with np.errstate(invalid="ignore"):
            prof = np.where(inner, s1 - 0.25 * (s0 - s2) * step, sse[rows, j])
        return np.maximum(prof, 0.0), K, j


class CrossCorrelation(_WindowEstimator):
    """openpilot-``lagd``-style: the lag of the peak cross-correlation between the increments
    of the command and of the measured angle; ``peak_share``: the share of the peak whose lag
    range sets the bound."""

    name = "xcorr"

    def __init__(self, peak_share: float = 0.95, **kw: Any) -> None:
        share = float(peak_share)
        if not 0.0 < share < 1.0:
            raise ConfigError(f"actuation estimator: peak_share must be in (0, 1), got {share!r}")
        self.peak_share = share
        super().__init__(**kw)

    def fit(self, u: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float] | None:
        reg = self._regressors(u, y)
        if reg is None:
            return None
        X, dy, ok = reg
        ud = X + (y[-X.shape[1] - 1:-1])[None, :]   # the delayed command u(t_k - d_i)
        du = np.diff(ud, axis=1)
        both = ok[1:] & ok[:-1]
        corr = du[:, both] @ dy[1:][both]
        best = int(np.argmax(corr))
        if not corr[best] > 0:
            return None
        sxx = np.einsum("ij,ij->i", X[:, ok], X[:, ok])
        a = np.einsum("ij,j->i", X[:, ok], dy[ok]) / np.maximum(sxx, 1e-300)
        K = self._gain_to_K(a)
        t_best, K_best = float(self.candidates[best]), float(K[best])
        if not (0.0 < a[best] < 1.0 and self._in_range(t_best, K_best)):
            return None
        # the lag range around the peak above peak_share of it
        lo_i = hi_i = best
        while lo_i > 0 and corr[lo_i - 1] >= self.peak_share * corr[best]:
            lo_i -= 1
        while hi_i + 1 < len(corr) and corr[hi_i + 1] >= self.peak_share * corr[best]:
            hi_i += 1
        if hi_i == len(self.candidates) - 1:
            return None
        bound = float(self.candidates[hi_i]) + self.resolution
        K_set = K[lo_i:hi_i + 1]
        return (t_best, bound, K_best, min(float(np.min(K_set)), K_best),
                max(float(np.max(K_set)), K_best))


_REGISTRY: dict[str, type] = {"lag-fit": LagFit, "xcorr": CrossCorrelation, "prior": PriorOnly}

#: Registry names, in reporting order.
METHODS: tuple[str, ...] = tuple(_REGISTRY)

#: The estimator the controllers use with ``auto`` unless configured otherwise.
DEFAULT_METHOD = "lag-fit"


def make_actuation_estimator(method: str = DEFAULT_METHOD, **params: Any) -> ActuationEstimator:
    """Build the estimator registered as ``method`` with keyword ``params``.

    Raises :class:`ConfigError` for an unknown method or an invalid / unknown parameter.
    """
    return build_registered(_REGISTRY, method, "actuation estimator", params)
