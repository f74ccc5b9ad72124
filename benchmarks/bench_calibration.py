"""Building Plan A from a cached calibration (target: <= 2 s) vs calibrating on the plant.

Prints one JSON line: the wall time of ``make_controller("plan-a", ...)`` in a fresh process
whose calibration (W) and tube sets come from the cache (``calibration_for``; the first,
warm-up call of this script fills it if needed), the time of the on-plant calibration of
the same car for comparison (the warm-up; 0 when it was already cached), and the identified
K_delta. ``build_cpu_s``: the process CPU time of the same builds (independent of how many
other processes share the cores); ``process_cpu_s``: the CPU time of the whole fresh process
up to the built controller (imports, racing line, build). ``build_without_numba_s``: the same with ``DARTMPC_NO_NUMBA=1`` (the first
linearisation otherwise loads the ``fast`` extra's compiled kernel, numba's import and cache
load, which is most of the build time on a loaded machine). Car: ``--vehicle`` (default race-car), plant ``--plant`` (default dartmpc), on
dart-short, mode full.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

CHILD = """
import time, sys
from dartmpc.calibration import LazyCalibration
from dartmpc.control.registry import make_controller
from dartmpc.planning.raceline import compute_racing_line
from dartmpc.runtime.build import line_clearance
from dartmpc.track import load_track
from dartmpc.vehicle.spec import load_vehicle
car = load_vehicle(sys.argv[1])
line = compute_racing_line(load_track("dart-short"), vehicle=car, **line_clearance(car))
t0, c0 = time.perf_counter(), time.process_time()
make_controller("plan-a", reference=line.as_reference(), racing_line=line, vehicle=car,
                identified=LazyCalibration(car, sys.argv[2]), compensation="full",
                compute_delay="paper", actuation_delay=0.03)
print(time.perf_counter() - t0, time.process_time() - c0, time.process_time())
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--vehicle", default="race-car")
    ap.add_argument("--plant", default="dartmpc")
    args = ap.parse_args()
    t0 = time.perf_counter()
    warm = subprocess.run([sys.executable, "-c", CHILD, args.vehicle, args.plant], check=True,
                          capture_output=True, text=True)
    first = time.perf_counter() - t0
    def child(env=None) -> list[float]:
        out = subprocess.run([sys.executable, "-c", CHILD, args.vehicle, args.plant],
                             check=True, capture_output=True, text=True, env=env).stdout
        return [float(v) for v in out.split()]

    timed = [child() for _ in range(3)]
    runs = [t[0] for t in timed]
    env = {**os.environ, "DARTMPC_NO_NUMBA": "1"}
    plain = [child(env)[0] for _ in range(3)]
    from dartmpc.calibration import calibration_for
    from dartmpc.vehicle.spec import load_vehicle

    cal = calibration_for(load_vehicle(args.vehicle), args.plant)
    print(json.dumps({"bench": "plan_a_build_from_cached_calibration", "vehicle": args.vehicle,
                      "plant": cal.plant, "build_s": sorted(runs),
                      "build_median_s": sorted(runs)[1], "target_s": 2.0,
                      "build_cpu_s": sorted(t[1] for t in timed),
                      "build_cpu_median_s": sorted(t[1] for t in timed)[1],
                      "process_cpu_s": sorted(t[2] for t in timed),
                      "load_average_1min": os.getloadavg()[0], "cores": os.cpu_count(),
                      "build_without_numba_s": sorted(plain),
                      "first_process_s": first, "first_build_s": float(warm.stdout.split()[0]),
                      "K_delta": cal.identified["K_delta"]}))


if __name__ == "__main__":
    main()
