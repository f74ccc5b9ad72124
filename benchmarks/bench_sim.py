"""Simulator throughput: simulated seconds per wall second for a lap of the default circuit.

Pure pursuit (the lap scenario's controller and settings), 2 ms RK4 plant step, 100 Hz
low-level loop, `paper` computation delays and t_a = 0.03 s. Baseline in the same process:
the plant alone (Plant.advance over the same simulated time in 10 ms chunks). Prints ONE JSON
line: medians over repeats of the real-time factors, the loop's overhead over the plant, and
the controller's per-cycle wall-clock (median, p99).

    .venv/bin/python benchmarks/bench_sim.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    from dartmpc.sim.run import prepare
    from dartmpc.sim.scenario import load_scenario
    from dartmpc.sim.simulator import simulate
    from dartmpc.vehicle import Plant

    sc = load_scenario("lap").with_overrides({"compute_delay": "paper", "actuation_delay": 0.03})
    with contextlib.redirect_stdout(io.StringIO()):
        env0 = prepare(sc)
    sim_rates, plant_rates, cycle_wall, sim_times, completed = [], [], [], [], []
    for _ in range(args.repeats):
        with contextlib.redirect_stdout(io.StringIO()):
            env = prepare(sc)
        t0 = time.perf_counter()
        log = simulate(env.plant, env.controller, env.delay, track=env.track,
                       reference=env.reference, x0=env.x0, config=env.config,
                       rng=env.rng, opponents=env.opponents)
        wall = time.perf_counter() - t0
        sim_rates.append(log.sim_time / wall)
        sim_times.append(log.sim_time)
        completed.append(log.completed)
        cycle_wall.extend(log.cycle_wall.tolist())
        # baseline: the plant alone over the same simulated time, 10 ms chunks
        plant = Plant(env0.vehicle, dt=sc.plant_dt)
        x = np.array(env0.x0, dtype=float)
        n = round(log.sim_time / 0.01)
        t0 = time.perf_counter()
        for k in range(n):
            x = plant.advance(x, (0.0, 0.1), 0.01)
        plant_rates.append(n * 0.01 / (time.perf_counter() - t0))
    sim_rate = float(np.median(sim_rates))
    plant_rate = float(np.median(plant_rates))
    cw = np.asarray(cycle_wall) * 1e3
    print(json.dumps({
        "bench": "sim_lap_pure_pursuit",
        "track": env0.track.name,
        "repeats": args.repeats,
        "sim_time_s": float(np.median(sim_times)),
        "completed": all(completed),
        "realtime_factor_median": sim_rate,
        "realtime_factor_min": float(np.min(sim_rates)),
        "plant_only_realtime_factor_median": plant_rate,
        "ratio_vs_plant_only": sim_rate / plant_rate,
        "controller_ms_median": float(np.median(cw)),
        "controller_ms_p99": float(np.percentile(cw, 99)),
        "target_realtime_factor": 50.0,
    }))


if __name__ == "__main__":
    main()
