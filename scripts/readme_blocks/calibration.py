"""The README's calibration blocks: identification recovers known parameters (the plant's
truth is known in simulation), and what building Plan A from a cached calibration costs.
(Block protocol: ``scripts/readme_results.py``.)"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from readme_results import md_table

from dartmpc.errors import ConfigError

#: the log the calibration is fitted to: a pure-pursuit lap of the race car without delays
LOG_RUN = {"track": "dart-short", "controller": "pure-pursuit", "compute_delay": "const:0",
           "actuation_delay": 0.0}
#: CommonRoad plants with a known servo (20 1/s) and steering rate limit (rad/s)
STEERING_PLANTS = (("commonroad-st", 0.4), ("commonroad-st:2,steer_rate=0.8", 0.8))
SERVO_1PS = 20.0


def run_identification(ctx) -> list[dict[str, Any]]:
    from dartmpc.calibration import calibrate_from_log
    from dartmpc.sim.run import run_scenario
    from dartmpc.vehicle import RACE_CAR

    rows: list[dict[str, Any]] = []
    out = ctx.out / "calibration-log"
    run_scenario("lap", LOG_RUN, out_dir=out, progress=False)
    cal = calibrate_from_log(out / "trajectory.csv", RACE_CAR, holdout=0.3)
    cov = cal.provenance["heldout_coverage"]
    for name, truth, tol in (("K_delta", RACE_CAR.K_delta, 0.05), ("Cf", RACE_CAR.Cf, 0.15),
                             ("Cr", RACE_CAR.Cr, 0.15)):
        rows.append({"source": "log of a pure-pursuit lap (race car, dart-short)",
                     "quantity": name, "truth": float(truth), "identified": float(cal[name]),
                     "test_rel_tol": tol})
    for label, key, need in (("W coverage, calibrated model (mode full)",
                              "servo/combined@0.05", 0.99),
                             ("W coverage, lag-free model", "K100/combined@0.05", 0.95)):
        rows.append({"source": "held-out third of that log", "quantity": label,
                     "truth": None, "identified": float(cov[key]), "test_min": need})
    try:
        from dartmpc.plants import make_plant
        from dartmpc.vehicle import get_vehicle
        from dartmpc.vehicle.identify import identify_steering, identify_steering_rate

        sedan = get_vehicle("sedan")
    except (ImportError, ConfigError) as exc:  # the commonroad extra is not installed
        rows.append({"source": "CommonRoad ST", "quantity": "not measured",
                     "error": f"{type(exc).__name__}: {exc}"})
        return rows
    for spec, rate in STEERING_PLANTS:
        car = make_plant(spec, sedan)
        r = identify_steering_rate(sedan, plant=car)
        k = identify_steering(sedan, plant=car, rate=r["rate_radps"], step_rad=0.01)
        rows.append({"source": f"steering steps on {spec} (sedan)", "quantity": "steering rate",
                     "truth": rate, "identified": float(r["rate_radps"]), "test_rel_tol": 1e-3})
        rows.append({"source": f"steering steps on {spec} (sedan)", "quantity": "K_delta",
                     "truth": SERVO_1PS, "identified": float(k["K_delta_1ps"]),
                     "test_rel_tol": 0.05})
    return rows


QUANTITY = {"K_delta": "K_δ (1/s)", "Cf": "C_f (N/rad)", "Cr": "C_r (N/rad)",
            "steering rate": "steering rate (rad/s)"}


def _num(x: float | None) -> str:
    if x is None:
        return "—"
    return f"{x:.4g}" if abs(x) < 1e4 else f"{x:.0f}"


def render_identification(data: list[dict[str, Any]]) -> str:
    rows = []
    for r in data:
        if "error" in r:
            rows.append([r["source"], r["quantity"], "—", "—", "—", r["error"]])
            continue
        truth, got = r["truth"], r["identified"]
        if truth is None:
            err, need = "—", f"≥ {r['test_min']:g}"
        else:
            err = f"{100 * (got / truth - 1):+.2f} %"
            need = f"± {100 * r['test_rel_tol']:g} %"
        rows.append([r["source"], QUANTITY.get(r["quantity"], r["quantity"]), _num(truth),
                     f"{got:.3f}" if truth is None else _num(got), err, need])
    return md_table(["fitted to", "quantity", "truth", "identified", "error",
                     "the test requires"], rows)


def run_build_time(ctx) -> dict[str, Any]:
    res = subprocess.run([sys.executable, str(ctx.root / "benchmarks" / "bench_calibration.py")],
                         capture_output=True, text=True, check=True, cwd=ctx.root)
    line = json.loads(res.stdout.strip().splitlines()[-1])
    return {k: line[k] for k in ("vehicle", "plant", "build_s", "build_median_s", "target_s",
                                 "build_cpu_s", "load_average_1min", "cores",
                                 "build_without_numba_s", "first_process_s")}


def render_build_time(data: dict[str, Any]) -> str:
    def span(xs: list[float]) -> str:
        return f"{min(xs):.2f}-{max(xs):.2f}"

    rows = [["with the `fast` extra's compiled kernels (3 fresh processes)",
             span(data["build_s"]), f"{data['build_median_s']:.2f}"],
            ["without them (`DARTMPC_NO_NUMBA=1`, 3 fresh processes)",
             span(data["build_without_numba_s"]),
             f"{sorted(data['build_without_numba_s'])[1]:.2f}"],
            ["first process (calibrates on the plant when the cache is empty)",
             f"{data['first_process_s']:.2f}", "—"]]
    if "build_cpu_s" in data:   # the process's CPU time: what the build costs on an idle core
        rows.insert(1, ["the same builds, CPU time of the process", span(data["build_cpu_s"]),
                        f"{sorted(data['build_cpu_s'])[1]:.2f}"])
    table = md_table([f"building Plan A ({data['vehicle']}, plant {data['plant']})",
                      "range (s)", "median (s)"], rows)
    if "load_average_1min" in data:
        table += (f"\nWall times measured at a 1-minute load average of "
                  f"{data['load_average_1min']:.1f} on {data['cores']} cores; target "
                  f"{data['target_s']:g} s.\n")
    return table


BLOCKS = [
    {"key": "calibration", "title": "Identification recovers the simulated plants' parameters",
     "command": "pytest tests/calibration/test_calibration.py -k recovers",
     "run": run_identification, "render": render_identification},
    {"key": "build-time", "title": "Building Plan A from a cached calibration",
     "command": "python benchmarks/bench_calibration.py",
     "run": run_build_time, "render": render_build_time},
]
