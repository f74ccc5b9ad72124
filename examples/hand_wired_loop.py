"""Plan A in a hand-written loop through the public API: the same trajectory as the CLI.

    python examples/hand_wired_loop.py [--track dart-short] [--t-max 6] [--seed 0] [--save F.npz]

``dartmpc run lap --controller plan-a --compensation full --compute-delay paper
--actuation-delay 0.03 --seed 0`` with ``t_max`` set, written out by hand: the plant
(dartmpc's race car), a 100 Hz low-level loop, the actuation delay as a FIFO of commands,
and the high-level cycle through :class:`dartmpc.ControllerRuntime`, told its computation
time by the ``paper`` delay model. With the same seed the states agree with the CLI's
``trajectory.csv`` to 1e-9 (``tests/runtime/test_runtime_examples.py``).
"""

from __future__ import annotations

import argparse
import json
from collections import deque

import numpy as np

import dartmpc
from dartmpc.vehicle import Plant, get_vehicle

TICK = 0.01  # s, the low-level period (100 Hz)


def run(track: str = "dart-short", t_max: float = 6.0, seed: int = 0,
        compute_delay: str = "paper", actuation_delay: float = 0.03) -> dict:
    """Closed loop for ``t_max`` s; returns the per-tick times, states and commands."""
    vehicle = get_vehicle("race-car")
    circuit = dartmpc.load_track(track)
    line = dartmpc.plan_racing_line(circuit, vehicle)       # the CLI's racing line
    controller = dartmpc.make_controller(
        "plan-a", track=circuit, vehicle=vehicle, racing_line=line, compensation="full",
        actuation_delay=actuation_delay, seed=seed)
    runtime = dartmpc.ControllerRuntime(controller, delta_max=vehicle.delta_max)

    # the random streams of `dartmpc run --seed`: simulator (delay samples), plant (noise)
    sim_rng, plant_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    source = dartmpc.parse_compute_delay(compute_delay)
    plant = Plant(vehicle, dt=0.002, rng=plant_rng)
    x = plant.reset(dartmpc.start_state(circuit, line, vehicle))   # flying start on the line

    in_flight: deque = deque()                            # commands on their way (t_a)
    lag = round(actuation_delay / TICK)
    u_plant = (float(x[6]), 0.0)
    next_cycle = 0.0
    times, states, commands = [], [], []
    for k in range(round(t_max / TICK) + 1):
        t = k * TICK
        if t >= next_cycle - 1e-9:                        # a high-level cycle starts
            runtime.replan(t, x, compute_time=lambda wall: source.sample(wall, sim_rng))
            next_cycle = runtime.next_cycle_at
        u = runtime.command(t, x)                         # the 100 Hz low-level loop
        times.append(t)
        states.append(x)
        commands.append(u)
        in_flight.append(u)
        if len(in_flight) > lag:
            u_plant = in_flight.popleft()
        x = plant.advance(x, u_plant, (k + 1) * TICK - t)
    return {"t": np.array(times), "state": np.array(states), "u_cmd": np.array(commands),
            "counters": runtime.counters(), "timings": runtime.timings()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--track", default="dart-short")
    ap.add_argument("--t-max", type=float, default=6.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save", help="write t, state, u_cmd to this .npz file")
    args = ap.parse_args()
    out = run(args.track, args.t_max, args.seed)
    if args.save:
        np.savez(args.save, t=out["t"], state=out["state"], u_cmd=out["u_cmd"])
    print(json.dumps({"ticks": len(out["t"]), "final_state": out["state"][-1].tolist(),
                      "counters": out["counters"]}))


if __name__ == "__main__":
    main()
