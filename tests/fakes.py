"""Small Track-like fakes and model parameters shared by several test modules (import:
``from fakes import ...``; ``tests/`` is on ``sys.path`` through pytest's rootdir conftest)."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from functools import lru_cache

import numpy as np

from dartmpc.actuation import ActuationLog
from dartmpc.control.model.declaration import MODEL
from dartmpc.control.model.dynamics import ControllerParams, f
from dartmpc.vehicle import Plant, identify_all, initial_state
from dartmpc.vehicle.params import RACE_CAR


class StraightReference:
    """A straight closed reference along +x (Track-like): s = x, e = y, lanes 5 m each side."""

    length, closed = 1.0e4, True

    def wrap(self, s):
        return np.mod(s, self.length)

    def to_frenet(self, xy):
        xy = np.asarray(xy, float).reshape(-1, 2)
        return xy[:, 0], xy[:, 1]

    def heading(self, s):
        return np.zeros(np.shape(s))

    curvature = heading

    def width_left(self, s):
        return np.full(np.shape(s), 5.0)

    width_right = width_left


class ScriptedController:
    """Base of the scripted test controllers: subclasses define ``plan(obs)``; the rest of the
    controller protocol is inert (no-op reset and t_c, a constant ``bound`` (s), the measured
    state as the feedback state)."""

    bound = 0.0
    cycle_period = None

    def reset(self, seed):
        pass

    def observe_compute_time(self, t_c):
        pass

    def compute_bound(self):
        return self.bound

    def feedback_state(self, obs):
        return np.asarray(obs.state, dtype=float)


# Identified race-car model parameters (linear tyres) and the same with magic-formula tyres,
# shared by the controller-model tests.
LIN_PARAMS = ControllerParams(m=1300.0, Iz=1800.0, lf=1.3, lr=1.4, Cf=175600.0, Cr=260800.0,
                              K_delta=11.0, K_p=7.56, K_f=0.0566, delta_max=0.4,
                              delta_rate_max=1.2, width=2.0, length=4.6)
SAT_PARAMS = replace(LIN_PARAMS, Fyf_max=9300.0, Fyr_max=8600.0, shape_f=1.35, shape_r=1.3)


@lru_cache(maxsize=1)
def race_car_params() -> ControllerParams:
    """Controller parameters identified on the race-car preset's plant (computed once)."""
    return ControllerParams.from_identification(identify_all(RACE_CAR))


def fd_jacobians(x, u, kappa, p: ControllerParams, h: float = 1e-6):
    """Central-difference ``(∂f/∂x, ∂f/∂u)`` of the controller model ``p`` at ``(x, u, κ)``
    (state steps relative to ``max(1, |x_i|)``)."""
    A = np.empty((MODEL.nx, MODEL.nx))
    B = np.empty((MODEL.nx, MODEL.nu))
    for i in range(MODEL.nx):
        e = np.zeros(MODEL.nx)
        e[i] = h * max(1.0, abs(x[i]))
        A[:, i] = (f(x + e, u, kappa, p) - f(x - e, u, kappa, p)) / (2 * e[i])
    for i in range(MODEL.nu):
        e = np.zeros(MODEL.nu)
        e[i] = h
        B[:, i] = (f(x, u + e, kappa, p) - f(x, u - e, kappa, p)) / (2 * h)
    return A, B


# --- steering logs (dartmpc.actuation tests) ---------------------------------------------

STEER_TICK = 0.01  # low-level tick (s) of the simulated steering logs


def steering_command(T: float, seed: int = 0, amp: float = 0.04) -> np.ndarray:
    """A smooth, band-limited steering command (rad) on the tick grid: a sum of sines."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(T / STEER_TICK)) * STEER_TICK
    u = np.zeros_like(t)
    for freq, a, p in zip(rng.uniform(0.1, 1.5, 6), rng.uniform(0.3, 1.0, 6),
                       rng.uniform(0.0, 2 * math.pi, 6)):
        u += a * np.sin(2 * math.pi * freq * t + p)
    return amp * u / np.max(np.abs(u))


def simulate_steering_log(u: np.ndarray, t_a, K_delta: float, v: float = 20.0,
                          pedal: np.ndarray | None = None) -> ActuationLog:
    """The race car's plant (K_delta replaced) driven by ``u`` issued at the ticks, each acting
    ``t_a(t)`` s later (a number or a function of the issue time); the measured angle, yaw
    rate and speed sampled at the ticks, as the low-level loop records them. ``pedal``: the
    pedal issued with each steering command (delayed with it; None: a constant 0.05, not
    logged); the log's ``pedal`` column is what was issued."""
    plant = Plant(replace(RACE_CAR, K_delta=K_delta))
    delay = t_a if callable(t_a) else (lambda _t: t_a)
    n = u.size
    ped = np.full(n, 0.05) if pedal is None else np.asarray(pedal, float)
    assert ped.shape == (n,), "one pedal per steering command"
    t = np.arange(n) * STEER_TICK
    arrive = np.array([t[k] + delay(t[k]) for k in range(n)])
    assert np.all(np.diff(arrive) >= 0), "the helper needs non-decreasing arrival times"
    x = initial_state(v=v)
    meas = np.empty((n, 3))
    for k in range(n):
        meas[k] = (x[6], x[5], x[3])
        # on [t_k, t_k+1) the newest command that has arrived acts (arrivals split the tick)
        lo, hi = np.searchsorted(arrive, [t[k] + 1e-12, t[k] + STEER_TICK - 1e-12], side="right")
        edges = [t[k], *arrive[lo:hi], t[k] + STEER_TICK]
        for a, b in itertools.pairwise(edges):
            j = int(np.searchsorted(arrive, a + 1e-12, side="right")) - 1
            if b - a > 1e-12:
                x = plant.advance(x, (u[j] if j >= 0 else 0.0,
                                      ped[j] if j >= 0 else ped[0]), b - a)
    return ActuationLog(t, u.copy(), meas[:, 0], meas[:, 1], meas[:, 2], "simulated",
                        None if pedal is None else ped.copy())
