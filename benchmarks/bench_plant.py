"""Plant RK4 cost per step: plain-float kernel vs a straightforward numpy RK4 baseline.

Prints one JSON line: median / p99 microseconds per 2 ms step for `Plant.advance` in 10 ms
chunks (the low-level loop's pattern), the same for a numpy RK4 on `Plant.derivative`, their
ratio, and the real-time factor of the plant alone.
"""

from __future__ import annotations

import json
import time

import numpy as np

from dartmpc.vehicle.params import RACE_CAR
from dartmpc.vehicle.plant import Plant, initial_state

DT, CHUNK, REPS = 0.002, 0.01, 2000


def _time_chunks(step_fn, x0: np.ndarray) -> np.ndarray:
    x, out = x0, np.empty(REPS)
    steps = round(CHUNK / DT)
    for i in range(REPS):
        u = (0.03 * np.sin(0.01 * i), 0.3)
        t0 = time.perf_counter()
        x = step_fn(x, u)
        out[i] = (time.perf_counter() - t0) / steps * 1e6
    return out


def main() -> None:
    plant = Plant(RACE_CAR, dt=DT)

    def numpy_rk4(x: np.ndarray, u) -> np.ndarray:
        for _ in range(round(CHUNK / DT)):
            k1 = plant.derivative(x, u)
            k2 = plant.derivative(x + 0.5 * DT * k1, u)
            k3 = plant.derivative(x + 0.5 * DT * k2, u)
            k4 = plant.derivative(x + DT * k3, u)
            x = x + DT / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x

    x0 = initial_state(v=30.0)
    fast = _time_chunks(lambda x, u: plant.advance(x, u, CHUNK), x0)
    base = _time_chunks(numpy_rk4, x0)
    med, p99 = float(np.median(fast)), float(np.percentile(fast, 99))
    bmed = float(np.median(base))
    print(json.dumps({"bench": "plant_rk4", "vehicle": RACE_CAR.name, "dt_s": DT,
                      "us_per_step_median": round(med, 2), "us_per_step_p99": round(p99, 2),
                      "baseline_numpy_rk4_us_per_step_median": round(bmed, 2),
                      "speedup_vs_baseline": round(bmed / med, 2),
                      "real_time_factor": round(DT * 1e6 / med, 1)}))


if __name__ == "__main__":
    main()
