"""Plan A driving a plant that is not dartmpc's, in real time, through the public API only.

    python examples/foreign_plant_realtime.py [--duration 20] [--track dart-short]

The "car" is a plain function ``f(x, u)`` written here: a kinematic bicycle with a
first-order steering lag, a drive/brake map and drag, integrated by this script (RK4, 2 ms)
— the controller knows nothing of it (it identified its model on dartmpc's race car, as a
controller on a real car uses a calibration). Its actuation delay (30 ms) is a FIFO here.
Two threads on the wall clock: the 100 Hz low-level loop (``ControllerRuntime.command``)
in the main thread, which also integrates the car up to the current time (the car runs in
real time whether the loop keeps up or not), and the high-level cycle
(``ControllerRuntime.replan``, computation time measured by the wall clock,
``compute_delay="measured"``) in a background thread.

The low-level loop keeps a fixed 10 ms grid: a tick issues one command; a grid slot the loop
could not serve at all (the planning thread or the machine held it past the next slot) is
*missed* and skipped, not caught up in a burst. Python threads share one interpreter lock,
so the script lowers the lock's switch interval for the run (``sys.setswitchinterval``:
the planner yields it within 0.5 ms instead of 5 ms). It reports what it achieved, measured
on the same clock: ``low_level`` = ticks issued and missed, the achieved rate, ticks more
than half a period late, the intervals between ticks; on a loaded machine the rate falls
below 100 Hz and the report says so. At the end it prints one JSON line with the metrics
``dartmpc run`` reports: lap progress, boundary violations (``dartmpc.sim.metrics``),
computation times and the delay-bound coverage.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections import deque

import numpy as np

import dartmpc
from dartmpc.sim.metrics import (
    boundary_excursion,
    boundary_summary,
    delay_bound_summary,
    ego_corners,
    percentile_summary_ms,
)
from dartmpc.vehicle import get_vehicle

WHEELBASE = 2.7      # m
K_STEER = 11.0       # 1/s, steering lag bandwidth
STEER_RATE = 1.2     # rad/s, steering rate limit
DRIVE, BRAKE = 7.5, 11.0   # m/s^2 per unit pedal
DRAG = 0.05          # 1/s
LENGTH, WIDTH = 4.6, 2.0   # m, footprint for the boundary metric
TICK, STEP = 0.01, 0.002   # s: low-level period, integration step
T_A = 0.03           # s, actuation delay of this car
SWITCH_INTERVAL = 0.0005   # s, the interpreter-lock switch interval during the run


def f(x: np.ndarray, u: tuple[float, float]) -> np.ndarray:
    """Kinematic bicycle with steering lag: x = (X, Y, psi, v, delta), u = (delta_cmd, pedal)."""
    _, _, psi, v, delta = x
    d_delta = min(max(K_STEER * (u[0] - delta), -STEER_RATE), STEER_RATE)
    accel = (DRIVE if u[1] >= 0 else BRAKE) * u[1] - DRAG * v
    return np.array([v * math.cos(psi), v * math.sin(psi), v * math.tan(delta) / WHEELBASE,
                     accel if v > 0 or accel > 0 else 0.0, d_delta])


def rk4(x: np.ndarray, u: tuple[float, float], h: float) -> np.ndarray:
    k1 = f(x, u)
    k2 = f(x + 0.5 * h * k1, u)
    k3 = f(x + 0.5 * h * k2, u)
    k4 = f(x + h * k3, u)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def measured(x: np.ndarray) -> np.ndarray:
    """This car's state in dartmpc's PlantState layout (X, Y, PSI, VX, VY, R, DELTA)."""
    X, Y, psi, v, delta = x
    return np.array([X, Y, psi, v, 0.0, v * math.tan(delta) / WHEELBASE, delta])


def run(duration: float = 20.0, track: str = "dart-short") -> dict:
    vehicle = get_vehicle("race-car")           # the controller's calibration source only
    circuit = dartmpc.load_track(track)
    line = dartmpc.plan_racing_line(circuit, vehicle)       # the CLI's racing line
    controller = dartmpc.make_controller("plan-a", track=circuit, vehicle=vehicle,
                                         racing_line=line, compensation="full",
                                         actuation_delay=T_A, compute_delay="measured")
    runtime = dartmpc.ControllerRuntime(controller, delta_max=vehicle.delta_max)

    x0 = dartmpc.start_state(circuit, line, vehicle)
    x = np.array([x0[0], x0[1], x0[2], x0[3], x0[6]])
    lock = threading.Lock()                      # guards the car's state
    stop = threading.Event()
    t0 = time.perf_counter()

    def clock() -> float:
        return time.perf_counter() - t0

    def planner() -> None:                      # the high-level cycle, as fast as it goes
        while not stop.is_set():
            with lock:
                state = measured(x)
            runtime.replan(clock(), state)      # t_c measured by the wall clock

    in_flight: deque = deque()                   # (issue time, command) on their way (T_A)
    u_car = (float(x0[6]), 0.0)                  # the command acting on the car
    t_car = 0.0                                  # the car's physics is integrated up to here
    times, poses, late_ticks, missed = [], [], 0, 0
    n_slots = round(duration / TICK)
    switch = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL)
    thread = threading.Thread(target=planner, daemon=True)
    thread.start()
    try:
        k = 0
        while k < n_slots:
            while clock() < k * TICK:           # 100 Hz on the wall clock
                time.sleep(0.0005)
            now = clock()
            behind = min(math.floor(now / TICK), n_slots) - k
            if behind >= 1:                      # slots k .. k + behind - 1 are gone
                missed += behind
                k += behind
                if k >= n_slots:
                    break
            late_ticks += now > (k + 0.5) * TICK
            with lock:                           # the car runs in real time, up to now
                while t_car < now:
                    while in_flight and in_flight[0][0] + T_A <= t_car:
                        u_car = in_flight.popleft()[1]
                    h = min(STEP, now - t_car)
                    x = rk4(x, u_car, h)
                    t_car += h
                state = measured(x)
            in_flight.append((now, runtime.command(now, state)))
            times.append(now)
            poses.append(state[:3].copy())
            k += 1
    finally:
        stop.set()
        thread.join()
        sys.setswitchinterval(switch)

    P, t = np.array(poses), np.array(times)
    s_c = np.asarray(circuit.to_frenet(P[:, :2])[0], dtype=float)
    progress = np.unwrap(s_c, period=circuit.length)
    depth = boundary_excursion(circuit, ego_corners(P[:, 0], P[:, 1], P[:, 2], LENGTH, WIDTH))
    tim = runtime.timings()
    gaps = np.diff(t)
    return {
        "duration_s": duration,
        "lap_progress": float((progress[-1] - progress[0]) / circuit.length),
        "mean_speed_mps": float((progress[-1] - progress[0]) / t[-1]),
        **boundary_summary(t, depth),
        "cycles": len(tim["t"]),
        "compute_ms": percentile_summary_ms(tim["t_c"]),
        "delay_bound": delay_bound_summary(tim["t_c"], tim["bound"]),
        "counters": runtime.counters(),
        "low_level": {"target_hz": 1.0 / TICK, "achieved_hz": len(t) / duration,
                      "ticks_issued": len(t), "ticks_missed": int(missed),
                      "late_ticks": int(late_ticks),
                      "tick_interval_ms": percentile_summary_ms(gaps)},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="real-time seconds to drive")
    ap.add_argument("--track", default="dart-short")
    args = ap.parse_args()
    print(json.dumps(run(args.duration, args.track)))


if __name__ == "__main__":
    main()
