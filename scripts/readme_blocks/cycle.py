"""The README's cycle-time blocks: the whole high-level cycle per scenario
(``benchmarks/bench_cycle.py``) against issue 19's targets, and laps with the computation
delay measured on the controller's own wall clock (``--compute-delay measured``).
(Block protocol: ``scripts/readme_results.py``.)"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from readme_results import fmt, md_table

#: bench_cycle cases in the table's order, with their label
CASES = (("a-lap", "Plan A, lap of dart-short"),
         ("a-static-obstacle", "Plan A, static-obstacle (1 opponent)"),
         ("a-sudden-braking", "Plan A, sudden-braking (1 opponent)"),
         ("a-overtake-turn", "Plan A, overtake-turn (1 opponent)"),
         ("a-overtake-three", "Plan A, overtake-three (3 opponents)"),
         ("b-lap", "Plan B, lap of dart-short"),
         ("b-overtake-turn", "Plan B, overtake-turn (1 opponent)"),
         ("a-lap-nodelay", "Plan A, lap, no delays (`none`, `const:0`, t_a 0)"))
#: issue 19's targets on this 2-core machine: median / p99 of the whole cycle (ms)
TARGETS = {"a-lap": (1.5, 4.0), "a-overtake-three": (3.0, 8.0), "b-lap": (2.0, 5.0),
           "b-overtake-turn": (2.0, 5.0)}
STAGE_NAMES = {"qp": "QP", "linearise": "linearise", "shift": "shift", "bounds": "bounds",
               "finish": "finish", "rollout": "policy rollout", "planner": "planner",
               "region": "region", "traffic": "traffic", "measure": "measure"}


def _load() -> float | None:
    try:
        return round(os.getloadavg()[0], 1)
    except OSError:
        return None


def run_cycle(ctx) -> dict[str, Any]:
    cases = ",".join(c for c, _ in CASES)
    load0 = _load()
    res = subprocess.run([sys.executable, str(ctx.root / "benchmarks" / "bench_cycle.py"),
                          "--cases", cases, "--no-construction"],
                         capture_output=True, text=True, check=True, cwd=ctx.root)
    line = json.loads(res.stdout.strip().splitlines()[-1])
    line["load_average"] = [load0, _load()]
    line["cpus"] = os.cpu_count()
    return line


def _stages(stages: dict[str, dict[str, float]], n: int = 3) -> str:
    top = sorted(stages.items(), key=lambda kv: -kv[1]["share"])[:n]
    return ", ".join(f"{STAGE_NAMES.get(k, k)} {100 * v['share']:.0f} %" for k, v in top)


def _verdict(case: str, cpu: dict[str, float]) -> str:
    if case not in TARGETS:
        return "—"
    med, p99 = TARGETS[case]
    ok = cpu["median"] <= med and cpu["p99"] <= p99
    return f"{med:g} / {p99:g}: {'met' if ok else '**not met**'}"


def render_cycle(data: dict[str, Any]) -> str:
    rows = []
    for case, label in CASES:
        r = data.get(case)
        if r is None:
            continue
        cpu, wall, it = r["cycle_cpu_ms"], r["cycle_ms"], r["osqp_iterations"]
        safe = r["boundary_violations"] == 0 and r["collisions"] == 0
        rows.append([label, f"{cpu['median']:.2f} / {cpu['p99']:.2f} / {cpu['max']:.2f}",
                     fmt(r["cpu_median_over_baseline"], "{:.2f}"),
                     f"{wall['median']:.1f} / {wall['p99']:.1f} / {wall['max']:.1f}",
                     f"{it['median']:.0f} / {it['max']:.0f}", _stages(r["stages_cpu"]),
                     _verdict(case, cpu),
                     f"{r['capped_cycles']} / {r['fallback_cycles']}",
                     f"{r['boundary_violations']} / {r['collisions']}" if safe
                     else f"**{r['boundary_violations']} / {r['collisions']}**",
                     "yes" if r["completed"] else "no"])
    base = [data[c]["baseline_cpu_ms"]["median"] for c, _ in CASES if c in data]
    load = data.get("load_average") or [None, None]
    table = md_table(["case", "cycle CPU median / p99 / max (ms)", "CPU / baseline",
                      "wall median / p99 / max (ms)", "OSQP iter. median / max",
                      "largest stages (CPU share)", "target median / p99 (ms), on CPU",
                      "capped / fallback cycles", "violations / collisions",
                      "finished (lap or goal)"], rows)
    note = (f"\n\nSame-process baseline (a fixed cold-start Plan A QP + linearisation after "
            f"every cycle): {min(base):.2f}-{max(base):.2f} ms CPU median across the cases; "
            f"load average {fmt(load[0])} → {fmt(load[1])} on {data.get('cpus')} cores while "
            f"it ran; linearisation backend `{data.get('linearisation')}`.")
    paper = [(label, data[c]["paper_implementation"]) for c, label in CASES
             if c in data and data[c].get("paper_implementation")]
    if paper:
        prow = [[label, f"`{p['trace']}`", f"{p['their_mean_ms']:.1f}",
                 f"{p['our_mean_ms']:.2f}", f"{p['speedup']:.1f}x"] for label, p in paper]
        note += "\n\n" + md_table(["case", "the paper's log", "paper's implementation, mean (ms)",
                                    "ours, wall mean (ms)", "speed-up (wall)"], prow)
    return table + note + "\n"


#: laps with the measured computation delay: (track, controller)
MEASURED_RUNS = (("dart-short", "plan-a"), ("dart-short", "plan-b"),
                 ("dart-short", "pure-pursuit"), ("dart-gp", "plan-a"), ("dart-gp", "plan-b"))
MEASURED = {"compensation": "full", "compute_delay": "measured", "actuation_delay": 0.03}


def _measured_lap(track: str, ctrl: str) -> dict[str, Any]:
    """One lap as ``dartmpc run`` runs it, with the process's CPU time of the simulation loop
    (plant, low level, controller) besides its wall time."""
    import time

    from dartmpc.sim.results import derive, evaluate
    from dartmpc.sim.run import prepare
    from dartmpc.sim.scenario import load_scenario
    from dartmpc.sim.simulator import simulate

    env = prepare(load_scenario("lap").with_overrides({**MEASURED, "track": track,
                                                       "controller": ctrl}))
    c0 = time.process_time()
    slog = simulate(env.plant, env.controller, env.delay, track=env.track,
                    reference=env.reference, x0=env.x0, config=env.config, rng=env.rng,
                    opponents=env.opponents)
    cpu = time.process_time() - c0
    veh = env.vehicle
    r = evaluate(slog, derive(slog, env.track, env.reference, veh.length, veh.width,
                              env.opponents))
    return {"track": track, "controller": ctrl, "sim_time_s": r["sim_time_s"],
            "wall_time_s": r["wall_time_s"], "cpu_time_s": cpu, "cycles": len(slog.infos),
            "plan_ms": r["plan_ms"], "plan_cpu_ms": r["plan_cpu_ms"],
            "completed": r["completed"], "boundary_violations": r["boundary_violations"],
            "collisions": r["collisions"], "capped_cycles": r["capped_cycles"],
            "fallback_cycles": r["fallback_cycles"]}


def run_measured(ctx) -> dict[str, Any]:
    load0 = _load()
    rows = [_measured_lap(track, ctrl) for track, ctrl in MEASURED_RUNS]
    return {"rows": rows, "load_average": [load0, _load()], "cpus": os.cpu_count()}


def render_measured(data: dict[str, Any]) -> str:
    rows = []
    for r in data["rows"]:
        speed = r["sim_time_s"] / max(r["wall_time_s"], 1e-9)
        cpu = r["sim_time_s"] / max(r["cpu_time_s"], 1e-9)
        pm, pc = r["plan_ms"], r["plan_cpu_ms"]
        rows.append([f"{r['controller']} on {r['track']}",
                     f"{r['sim_time_s']:.1f} / {r['wall_time_s']:.1f} / {r['cpu_time_s']:.1f}",
                     f"{speed:.1f}x" + ("" if speed >= 3.0 else " (**< 3x**)"), f"{cpu:.1f}x",
                     str(r["cycles"]),
                     f"{fmt(pm.get('median'), '{:.1f}')} / {fmt(pm.get('p99'), '{:.1f}')}",
                     f"{fmt(pc.get('median'), '{:.2f}')} / {fmt(pc.get('p99'), '{:.2f}')}",
                     "yes" if r["completed"] else "**no**",
                     str(r["boundary_violations"]) if r["boundary_violations"] == 0
                     else f"**{r['boundary_violations']}**",
                     f"{r['capped_cycles']} / {r['fallback_cycles']}"])
    load = data.get("load_average") or [None, None]
    return (md_table(["lap (`--compute-delay measured`, full, t_a 0.03 s)",
                      "simulated / wall / CPU time (s)", "faster than real time (wall)",
                      "the same in CPU time", "cycles",
                      "cycle wall median / p99 (ms)", "cycle CPU median / p99 (ms)",
                      "lap finished", "boundary violations", "capped / fallback cycles"], rows)
            + f"\n\nLoad average {fmt(load[0])} → {fmt(load[1])} on {data.get('cpus')} cores "
              "while these ran (the wall clock, hence the delay, includes the waits for a core; "
              "CPU time: the process's, of the simulation loop — plant, low level and "
              "controller).\n")


BLOCKS = [
    {"key": "cycle-time", "title": "The whole high-level cycle per scenario (paper's delays)",
     "command": "python benchmarks/bench_cycle.py --no-construction",
     "run": run_cycle, "render": render_cycle, "expensive": True},
    {"key": "measured-mode", "title": "Laps with the computation delay measured (wall clock)",
     "command": "dartmpc run lap --track dart-short --controller plan-a --compensation full "
                "--compute-delay measured --actuation-delay 0.03 --json",
     "run": run_measured, "render": render_measured, "expensive": True},
]
