"""Physical vehicle parameters of the plant (the "real" car) and the two documented presets.

All quantities are SI: kg, m, s, rad, N, W. Forces act in the vehicle body frame (x forward,
y left). A controller never reads these directly; it gets identified parameters
(:func:`dartmpc.vehicle.identify.identify_all`).

Preset sources (typical values, not a specific homologated car):

- mass, inertia, axle distances, footprint: spec-sheet ranges for a GT-class race car and a
  C/D-segment passenger car; yaw inertia from the usual estimate I_z ~ m * lf * lr * (0.5..0.55)
  (Rajamani, *Vehicle Dynamics and Control*, 2nd ed., ch. 2; Milliken & Milliken, *Race Car
  Vehicle Dynamics*, ch. 5).
- tyres: Pacejka magic formula with the standard "dry tarmac" shape B ~ 10, C ~ 1.3..1.9,
  E ~ 0.9..0.97 and peak D = mu * Fz (Pacejka, *Tire and Vehicle Dynamics*, 3rd ed., ch. 4);
  mu ~ 1.0 for road tyres, ~ 1.4 for racing slicks. The rear stiffness factor B_r > B gives a
  mildly understeering car (about 0.8 deg/g race car, 1.2 deg/g passenger car; road cars are
  typically 1..4 deg/g, Rajamani sec. 3.5). Linear cornering stiffness per axle Cf = B C mu Fz_f
  is then ~ 176 / 261 kN/rad (race, front / rear) and ~ 111 / 124 kN/rad (passenger).
- steering actuator: first-order lag bandwidth K_delta = 11 1/s, identified in CARLA by the
  paper's authors for the race car, and 30 1/s for the Gazebo Prius (paper, sec. "Experiments").
  Road-wheel angle and rate limits are typical (race: 0.4 rad, 1.2 rad/s; EPS passenger car:
  0.6 rad, 0.8 rad/s at the wheels for ~700 deg/s at the hand wheel and a ratio of ~15).
- powertrain / resistance: drag c_drag = rho/2 * c_W * A (race: c_W A ~ 1.0 m^2 with wings,
  passenger: c_W A ~ 0.66 m^2), rolling resistance c_roll = f_r m g with f_r ~ 0.012..0.015.
"""

from __future__ import annotations

from dataclasses import dataclass

from dartmpc.errors import ConfigError

G: float = 9.81
"""Gravitational acceleration, m/s^2."""


@dataclass(frozen=True)
class VehicleParams:
    """Plant parameters (SI units, body frame x forward / y left).

    Attributes:
        name: preset or user name (``"race-car"``, ``"passenger-car"``, ...).
        m: mass, kg.
        Iz: yaw moment of inertia about the CoG, kg m^2.
        lf: CoG to front axle, m.
        lr: CoG to rear axle, m.
        length: footprint box length, m (violations / collisions).
        width: footprint box width, m.
        h_cg: CoG height above ground, m (longitudinal load transfer).
        mu: tyre-road friction coefficient (-); peak axle force D = mu * Fz.
        B: Pacejka stiffness factor of the front axle, 1/rad.
        C: Pacejka shape factor (both axles), -.
        E: Pacejka curvature factor (both axles), -.
        B_r: Pacejka stiffness factor of the rear axle, 1/rad.
        K_delta: steering actuator bandwidth, 1/s (delta_a' = K_delta (delta - delta_a)).
        delta_max: road-wheel steering angle limit, rad (command and actual).
        delta_rate_max: road-wheel steering rate limit, rad/s.
        F_drive_max: maximum drive force at the wheels, N.
        P_max: maximum drive power at the wheels, W (drive force <= P_max / v).
        F_brake_max: maximum total brake force, N.
        c_drag: aerodynamic drag coefficient, N/(m/s)^2 (F = c_drag v^2).
        c_roll: rolling resistance force, N.
        v_max: speed limiter, m/s (no drive force at or above it).
        drive_front_share: share of the drive force on the front axle (0 = RWD, 1 = FWD).
        brake_front_share: share of the brake force on the front axle (brake balance).
        load_transfer: whether longitudinal (dynamic) load transfer is modelled.
    """

    name: str
    m: float
    Iz: float
    lf: float
    lr: float
    length: float
    width: float
    h_cg: float
    mu: float
    B: float
    C: float
    E: float
    B_r: float
    K_delta: float
    delta_max: float
    delta_rate_max: float
    F_drive_max: float
    P_max: float
    F_brake_max: float
    c_drag: float
    c_roll: float
    v_max: float
    drive_front_share: float = 0.0
    brake_front_share: float = 0.6
    load_transfer: bool = True

    def __post_init__(self) -> None:
        positive = ("m", "Iz", "lf", "lr", "length", "width", "mu", "B", "C", "B_r", "K_delta",
                    "delta_max", "delta_rate_max", "F_drive_max", "P_max", "F_brake_max",
                    "v_max")
        for field in positive:
            if not getattr(self, field) > 0:
                raise ConfigError(f"vehicle parameter {field} must be > 0, got "
                                  f"{getattr(self, field)!r}")
        for field in ("h_cg", "c_drag", "c_roll"):
            if not getattr(self, field) >= 0:
                raise ConfigError(f"vehicle parameter {field} must be >= 0")
        for field in ("drive_front_share", "brake_front_share"):
            if not 0.0 <= getattr(self, field) <= 1.0:
                raise ConfigError(f"vehicle parameter {field} must be in [0, 1]")
        if not self.E <= 1.0:
            raise ConfigError("Pacejka E must be <= 1")

    @property
    def wheelbase(self) -> float:
        """Wheelbase L = lf + lr, m."""
        return self.lf + self.lr

    @property
    def Fz_f(self) -> float:
        """Static front axle load, N."""
        return self.m * G * self.lr / self.wheelbase

    @property
    def Fz_r(self) -> float:
        """Static rear axle load, N."""
        return self.m * G * self.lf / self.wheelbase

    @property
    def Cf(self) -> float:
        """Linear cornering stiffness of the front axle B C D (D = mu Fz_f static), N/rad."""
        return self.B * self.C * self.mu * self.Fz_f

    @property
    def Cr(self) -> float:
        """Linear cornering stiffness of the rear axle B_r C D (D = mu Fz_r static), N/rad."""
        return self.B_r * self.C * self.mu * self.Fz_r

    @property
    def understeer_gradient(self) -> float:
        """Linear bicycle-model understeer gradient K_us = m/L (lr/Cf - lf/Cr), rad/(m/s^2)."""
        return self.m / self.wheelbase * (self.lr / self.Cf - self.lf / self.Cr)


RACE_CAR = VehicleParams(
    name="race-car", m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, length=4.6, width=2.0, h_cg=0.3,
    mu=1.4, B=10.0, C=1.9, E=0.97, B_r=16.0, K_delta=11.0, delta_max=0.4, delta_rate_max=1.2,
    F_drive_max=7000.0, P_max=400e3, F_brake_max=16500.0, c_drag=0.6, c_roll=190.0,
    v_max=80.0, drive_front_share=0.0, brake_front_share=0.7,
)
"""Full-size (GT-class) race car on slicks, rear-wheel drive; K_delta as identified in CARLA.

Balance: B_r = 16 (understeer gradient about 0.8 deg/g), a CoG height of 0.3 m and a 70 % front
brake balance keep the car stable under straight-line braking at full pedal from 72 m/s; like a
real car it still oversteers and can spin when braking hard while cornering near the limit
(trail braking beyond the rear axle's combined grip), which controllers must respect."""

PASSENGER_CAR = VehicleParams(
    name="passenger-car", m=1450.0, Iz=2400.0, lf=1.2, lr=1.5, length=4.54, width=1.76,
    h_cg=0.55, mu=1.0, B=10.0, C=1.4, E=0.9, B_r=14.0, K_delta=30.0, delta_max=0.6,
    delta_rate_max=0.8, F_drive_max=5000.0, P_max=110e3, F_brake_max=14000.0, c_drag=0.4,
    c_roll=170.0, v_max=40.0, drive_front_share=1.0, brake_front_share=0.65,
)
"""Front-wheel-drive mid-size passenger car (Prius-like); K_delta as identified in Gazebo."""

F1TENTH = VehicleParams(
    name="f1tenth", m=3.74, Iz=0.04712, lf=0.15875, lr=0.17145, length=0.58, width=0.31,
    h_cg=0.074, mu=1.0489, B=4.718 / 1.3507, C=1.3507, E=-0.0074722, B_r=5.4562 / 1.3507,
    K_delta=50.0, delta_max=0.4189, delta_rate_max=3.2, F_drive_max=3.74 * 9.51,
    P_max=3.74 * 9.51 * 7.319, F_brake_max=3.74 * 9.51, c_drag=0.0, c_roll=0.0, v_max=20.0,
    drive_front_share=0.0, brake_front_share=0.5,
)
"""1:10 F1TENTH race car: the F1TENTH community's published parameters (``f1tenth_gym``,
``gym/f110_gym/envs/f110_env.py`` default ``params``: mu 1.0489, C_Sf 4.718, C_Sr 5.4562 1/rad,
lf 0.15875, lr 0.17145, h 0.074 m, m 3.74 kg, I 0.04712 kg m², steering ±0.4189 rad at
±3.2 rad/s, a_max 9.51 m/s², v_switch 7.319 m/s, v_max 20 m/s, width 0.31, length 0.58 m).
Mapped onto this plant: the gym's linear tyres F_y = mu C_S F_z alpha become magic-formula
axles with the same zero-slip stiffness (B C = C_S) and the CommonRoad tyre's shape factors
(C = p_cy1 = 1.3507, E = p_ey1; the gym's mu is that tyre's p_dy1); its acceleration limit
a_max above v_switch (a_max v_switch / v) becomes F_drive_max = m a_max and
P_max = m a_max v_switch; braking at m a_max split evenly; the gym's bang-bang servo at the
rate limit is a fast first-order lag (50 1/s; the rate limit dominates every step above
0.064 rad); no drag or rolling resistance (the gym has none); rear-wheel drive."""

PRESETS: dict[str, VehicleParams] = {p.name: p for p in (RACE_CAR, PASSENGER_CAR, F1TENTH)}
"""Presets defined here; ``sedan`` (:func:`get_vehicle`) is read from the ``commonroad``
extra's parameter set 2 (:func:`dartmpc.plants.commonroad.spec_sheet`)."""

LAZY_PRESETS: dict[str, tuple[str, int]] = {"sedan": ("commonroad", 2)}
"""Presets built from a third-party parameter set on first use: name -> (source, set id)."""


def preset_names() -> list[str]:
    """Every preset name (defined here or read from a third-party parameter set)."""
    return [*PRESETS, *LAZY_PRESETS]


def get_vehicle(name: str) -> VehicleParams:
    """Return the preset called ``name`` (see :func:`preset_names`).

    Raises:
        ConfigError: the name is not a preset, or its parameter set's package is missing.
    """
    if name in PRESETS:
        return PRESETS[name]
    if name in LAZY_PRESETS:
        from dartmpc.plants.commonroad import spec_sheet

        return spec_sheet(LAZY_PRESETS[name][1], name=name)
    raise ConfigError(f"unknown vehicle {name!r} (choose from {', '.join(preset_names())})")
