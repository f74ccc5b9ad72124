"""The README's cycle-time blocks: the whole high-level cycle in closed-loop runs at the paper's
delays (``benchmarks/bench_cycle.py``), against the targets and the paper's own implementation,
and the measured mode (``--compute-delay measured``). (Block protocol:
``scripts/readme_results.py``.)"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from readme_results import fmt, md_table

#: the cases of the table (``bench_cycle.py --cases``) and how the README names them
CASES = {"a-lap": "Plan A, lap of dart-short",
         "a-overtake-three": "Plan A, overtake-three (3 opponents)",
         "b-lap": "Plan B, lap of dart-short",
         "a-lap-nodelay": "Plan A, lap, no delays (`none`, `const:0`, t_a 0)"}
#: issue 19's targets on this 2-core machine, median / p99 of the whole cycle (ms); used when the
#: benchmark does not report its own (``target_ms`` per case)
TARGETS_MS = {"a-lap": (1.5, 4.0), "a-overtake-three": (3.0, 8.0), "b-lap": (2.0, 5.0)}
BENCH = "python benchmarks/bench_cycle.py --cases " + ",".join(CASES) + " --no-construction"
#: the measured-mode runs (wall clock as the computation delay)
MEASURED = (("plan-a", "dart-short"), ("plan-b", "dart-short"))


def run_cycle(ctx) -> dict[str, Any]:
    cmd = [sys.executable, str(ctx.root / "benchmarks" / "bench_cycle.py"),
           "--cases", ",".join(CASES), "--no-construction"]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=ctx.root)
    if res.returncode != 0:
        raise SystemExit(f"bench_cycle.py failed: {res.stderr.strip()[-500:]}")
    out = json.loads(res.stdout.strip().splitlines()[-1])
    for case in CASES:
        out[case].setdefault("target_ms", TARGETS_MS.get(case))
    return out


def _largest_stages(stages: dict[str, dict[str, float]], n: int = 3) -> str:
    top = sorted(stages.items(), key=lambda kv: -kv[1]["share"])[:n]
    return ", ".join(f"{k} {100 * v['share']:.0f} %" for k, v in top)


def _iters(it: Any) -> str:
    if isinstance(it, dict):
        return f"{fmt(it.get('median'), '{:.0f}')} / {fmt(it.get('max'), '{:.0f}')}"
    return fmt(it)


def _clean(c: dict[str, Any]) -> str:
    finished = c.get("finished", c.get("completed"))
    if finished and not c["boundary_violations"] and not c["collisions"]:
        return "yes"
    return (f"no ({'finished' if finished else 'not finished'}, "
            f"{c['boundary_violations']} viol., {c['collisions']} coll.)")


def render_cycle(data: dict[str, Any]) -> str:
    rows = []
    for case, name in CASES.items():
        c = data[case]
        cpu, wall = c["cycle_cpu_ms"], c["cycle_ms"]
        rows.append([name, f"{cpu['median']:.2f} / {cpu['p99']:.2f}",
                     f"{c['cpu_median_over_baseline']:.2f}",
                     f"{wall['median']:.1f} / {wall['p99']:.1f}", _iters(c["osqp_iterations"]),
                     _largest_stages(c["stages_cpu"]), str(c["capped_cycles"]),
                     str(c["fallback_cycles"]), _clean(c), f"{c['sim_over_cpu']:.1f}"])
    base = [data[k]["baseline_cpu_ms"]["median"] for k in CASES]
    table = md_table(["case", "CPU median / p99 (ms)", "CPU / baseline",
                      "wall median / p99 (ms)", "OSQP iter. median / max",
                      "largest stages (CPU share)", "capped", "fallback", "clean",
                      "simulated s per CPU s"], rows)
    table += (f"\nBaseline (a fixed cold-start Plan A QP + linearisation, same process): "
              f"{min(base):.2f}-{max(base):.2f} ms CPU median.\n\n")
    rows = []
    for case, name in CASES.items():
        c, tgt = data[case], data[case].get("target_ms")
        if not tgt:
            continue
        cpu = c["cycle_cpu_ms"]
        met = cpu["median"] <= tgt[0] and cpu["p99"] <= tgt[1]
        rows.append([name, f"{tgt[0]:g} / {tgt[1]:g}", f"{cpu['median']:.2f} / {cpu['p99']:.2f}",
                     "yes" if met else "**no**"])
    table += md_table(["target (issue 19)", "target median / p99 (ms)",
                       "measured CPU median / p99 (ms)", "met"], rows)
    rows = []
    for case, name in CASES.items():
        ref = data[case].get("paper_implementation")
        if not ref:
            continue
        rows.append([name, f"`{ref['trace']}`", f"{ref['their_mean_ms']:.1f}",
                     f"{ref['our_mean_ms']:.1f}", f"{ref['speedup']:.1f}x"])
    if rows:
        table += "\n" + md_table(["against the paper's implementation", "its logged times",
                                  "its mean (ms)", "our wall mean (ms)", "speed-up"], rows)
    return table


def run_measured(ctx) -> list[dict[str, Any]]:
    rows = []
    for ctrl, track in MEASURED:
        res = ctx.run_scenario("lap", {"track": track, "controller": ctrl,
                                       "compensation": "full", "compute_delay": "measured",
                                       "actuation_delay": 0.03})
        rows.append({"controller": ctrl, "track": track,
                     **{k: res.get(k) for k in ("finished", "off_track", "clean", "lap_time_s",
                                                "boundary_violations", "sim_time_s",
                                                "wall_time_s", "capped_cycles",
                                                "fallback_cycles", "stop_reason")},
                     "plan_ms": res.get("plan_ms")})
    return rows


def render_measured(data: list[dict[str, Any]]) -> str:
    rows = []
    for r in data:
        pm = r.get("plan_ms") or {}
        speed = (r["sim_time_s"] / r["wall_time_s"]) if r.get("wall_time_s") else None
        rows.append([r["controller"], r["track"], fmt(r["finished"]), fmt(r["clean"]),
                     fmt(r["lap_time_s"], "{:.2f}"), fmt(r["boundary_violations"]),
                     fmt(pm.get("median"), "{:.1f}"), fmt(pm.get("p99"), "{:.1f}"),
                     fmt(r["capped_cycles"]), fmt(speed, "{:.2f}")])
    return md_table(["controller", "track", "finished", "clean", "lap (s)", "violations",
                     "plan median (ms)", "plan p99 (ms)", "capped cycles",
                     "simulated s per wall s"], rows)


BLOCKS = [
    {"key": "cycle-time", "title": "The whole high-level cycle at the paper's delays",
     "command": BENCH, "run": run_cycle, "render": render_cycle, "expensive": True},
    {"key": "measured-mode", "title": "The wall clock as the computation delay (measured mode)",
     "command": "dartmpc run lap --track dart-short --controller C --compute-delay measured",
     "run": run_measured, "render": render_measured},
]
