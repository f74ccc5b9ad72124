"""Issue 19 item 3, as a command: every controller in ``--compute-delay measured`` mode on the
built-in circuits and the 25 real ones (the computation delay is the controller's own
wall-clock time), with the machine's load average recorded at each run's end.

    python scripts/measured_campaign.py            # run both campaigns (1 worker), print the
                                                   # table, write docs/results/measured-campaign.md
    python scripts/measured_campaign.py --render   # re-render the stored runs (no runs)
    python scripts/measured_campaign.py --only builtin --out out/measured --no-write

Campaigns: ``examples/measured_builtin.yaml`` and ``examples/real_tracks_measured.yaml``
(``dartmpc sweep`` each, one worker so the campaign itself does not inflate the measured
delay; finished runs in ``OUT/<campaign>`` are reused while their cache key matches, see
``dartmpc sweep``). Per run: completed, boundary violations, collisions, fallback / capped
cycles, simulated time / wall time of the simulation loop, the whole cycle's wall time
(median / p99 / max, ms), the 1-minute load average when the run ended. A run is *clean*
when it completed with no boundary violation and no collision; *real time x3* when the
simulated lap took at least three times its wall time. The claim of issue 19 (0 violations
with ``full``) is on the delay-aware controllers (``plan-a``, ``plan-b``); the delay-unaware
baselines (``pure-pursuit``, ``le-only``, which ignore ``full``) are listed for comparison.

Wall-clock numbers depend on the machine and its load (this one: 2 cores shared by other
jobs): a run that is not clean or not x3 is rerun alone (``dartmpc run ... --compute-delay
measured``) before blaming the controller; the load column says how busy the machine was.
Exit status 0 when every delay-aware run is clean and x3, 1 otherwise (2: bad input).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGNS = {"builtin": ROOT / "examples" / "measured_builtin.yaml",
             "real": ROOT / "examples" / "real_tracks_measured.yaml"}
DELAY_AWARE = ("plan-a", "plan-b")
DOC = ROOT / "docs" / "results" / "measured-campaign.md"
REALTIME = 3.0


def _load() -> float:
    return float(os.getloadavg()[0])


def run_campaigns(keys: list[str], out: Path, workers: int, render: bool) -> dict[str, Any]:
    """Per campaign key: its name and rows (the flat campaign row plus this script's fields)."""
    from dartmpc.experiments.campaign import CampaignConfig, load_rows, run_campaign

    done: dict[str, Any] = {}
    for key in keys:
        cfg = CampaignConfig.load(CAMPAIGNS[key])
        folder = out / cfg.name
        loads_file = folder / "loads.json"
        loads = json.loads(loads_file.read_text()) if loads_file.is_file() else {}
        info_file = folder / "script.json"   # how the runs were made (workers)
        if not render:
            folder.mkdir(parents=True, exist_ok=True)
            info_file.write_text(json.dumps({"workers": workers}) + "\n")
        info = json.loads(info_file.read_text()) if info_file.is_file() else {}
        if render:
            stored = load_rows(folder)
            rows = [stored[s.run_id] for s in cfg.runs() if s.run_id in stored]
        else:
            folder.mkdir(parents=True, exist_ok=True)
            t0 = time.time()

            def on_row(row: dict[str, Any], n: int, total: int) -> None:
                loads[row["run_id"]] = _load()
                loads_file.write_text(json.dumps(loads, indent=1, sort_keys=True))
                print(f"[{cfg.name} {n}/{total}] {row.get('controller')} "
                      f"{Path(str(row.get('track'))).stem}: {row.get('status')}",
                      file=sys.stderr, flush=True)

            rows = run_campaign(cfg, folder, workers=workers, on_row=on_row)
            print(f"[{cfg.name}] {len(rows)} runs in {time.time() - t0:.0f} s",
                  file=sys.stderr)
        done[key] = {"name": cfg.name, "config": str(CAMPAIGNS[key].relative_to(ROOT)),
                     "workers": info.get("workers"), "runs": len(cfg.runs()),
                     "rows": [_row(folder, r, loads) for r in rows]}
    return done


def _row(folder: Path, row: dict[str, Any], loads: dict[str, float]) -> dict[str, Any]:
    res_file = folder / "runs" / row["run_id"] / "result.json"
    res = json.loads(res_file.read_text()) if res_file.is_file() else {}
    wall, sim = res.get("wall_time_s"), res.get("sim_time_s")
    plan, cpu = res.get("plan_ms") or {}, res.get("plan_cpu_ms") or {}
    return {
        "run_id": row["run_id"], "status": row.get("status"),
        "track": Path(str(row.get("track"))).stem, "controller": row.get("controller"),
        "completed": bool(res.get("completed")),
        "boundary_violations": res.get("boundary_violations"),
        "collisions": res.get("collisions"),
        "fallback_cycles": res.get("fallback_cycles"),
        "capped_cycles": res.get("capped_cycles"),
        "infeasible_cycles": res.get("infeasible_cycles"),
        "lap_time_s": res.get("lap_time_s"), "sim_time_s": sim, "wall_time_s": wall,
        "realtime_factor": (sim / wall) if sim and wall else None,
        "cycle_ms": [plan.get("median"), plan.get("p99"), plan.get("max")],
        "cycle_cpu_ms": ([cpu.get("median"), cpu.get("p99")]   # delay-unaware: not timed
                         if row.get("controller") in DELAY_AWARE else [None, None]),
        "code": (res.get("provenance") or {}).get("code"),
        "stop_reason": res.get("stop_reason"), "load_1min": loads.get(row["run_id"]),
        "error": row.get("error"),
    }


def clean(r: dict[str, Any]) -> bool:
    return bool(r["completed"] and r["boundary_violations"] == 0 and r["collisions"] == 0)


def fast(r: dict[str, Any]) -> bool:
    return r["realtime_factor"] is not None and r["realtime_factor"] >= REALTIME


def _f(v: Any, fmt: str) -> str:
    return "–" if v is None else format(v, fmt)


def markdown(done: dict[str, Any], meta: dict[str, Any]) -> str:
    lines = ["# Measured mode: every controller, the built-in and the real circuits", "",
             "Generated by `python scripts/measured_campaign.py` (issue 19 item 3); do not "
             "edit by hand. The computation delay of every cycle is the controller's own "
             "wall-clock time (`--compute-delay measured`), t_a = 30 ms, full compensation, "
             "seed 0, one lap.", "",
             f"Code of the runs: `{', '.join(meta['code'])}` (`provenance.code`), rendered "
             f"{meta['made']} on {meta['cpus']} CPU(s); "
             f"1-minute load average at the runs' ends {_f(meta['load_min'], '.1f')} to "
             f"{_f(meta['load_max'], '.1f')} (the machine was shared with other jobs: wall-clock "
             "numbers are this machine's under that load, not a benchmark). *load*: the "
             "1-minute load average when the run ended. *cycle CPU*: the controller's thread "
             "CPU time per cycle (`plan_cpu_ms`), which the load does not inflate; the cycle's "
             "wall time over it is how long the cycle waited for a core.", ""]
    for key, camp in done.items():
        rows = camp["rows"]
        aware = [r for r in rows if r["controller"] in DELAY_AWARE]
        lines += [f"## {camp['name']} (`{camp['config']}`)", "",
                  f"{len(rows)} of {camp['runs']} runs of the grid finished; "
                  f"{_f(camp['workers'], 'd')} worker(s).", "",
                  f"Delay-aware runs (plan-a, plan-b): {sum(clean(r) for r in aware)} of "
                  f"{len(aware)} clean (completed, no boundary violation, no collision), "
                  f"{sum(fast(r) for r in aware)} of {len(aware)} at least {REALTIME:g}x "
                  "faster than real time.", "",
                  "| track | controller | completed | boundary viol. | collisions | "
                  "fallback / capped cycles | lap (s) | sim / wall | cycle wall median / "
                  "p99 / max (ms) | cycle CPU median / p99 (ms) | load |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            c = r["cycle_ms"]
            lines.append(
                f"| {r['track']} | {r['controller']} | "
                f"{'yes' if r['completed'] else 'no (' + str(r['stop_reason']) + ')'} | "
                f"{r['boundary_violations']} | {r['collisions']} | "
                f"{r['fallback_cycles']} / {r['capped_cycles']} | {_f(r['lap_time_s'], '.1f')} | "
                f"{_f(r['realtime_factor'], '.2f')} | {_f(c[0], '.2f')} / {_f(c[1], '.2f')} / "
                f"{_f(c[2], '.1f')} | {_f(r['cycle_cpu_ms'][0], '.2f')} / "
                f"{_f(r['cycle_cpu_ms'][1], '.2f')} | {_f(r['load_1min'], '.2f')} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", action="append", choices=sorted(CAMPAIGNS),
                    help="run only this campaign (repeatable; default both)")
    ap.add_argument("--out", default=str(ROOT / "out" / "measured"),
                    help="campaign folders (default out/measured)")
    ap.add_argument("--workers", type=int, default=1,
                    help="worker processes (default 1: the campaign does not load the machine)")
    ap.add_argument("--render", action="store_true", help="render the stored runs, run none")
    ap.add_argument("--no-write", action="store_true", help=f"do not write {DOC.relative_to(ROOT)}")
    ap.add_argument("--doc", default=str(DOC), help="where the Markdown goes")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error("--workers must be >= 1")
    from dartmpc.errors import DartError
    from dartmpc.provenance import fingerprint_id

    load_start = _load()
    try:
        done = run_campaigns(args.only or list(CAMPAIGNS), Path(args.out), args.workers,
                             args.render)
    except DartError as exc:
        print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    codes = sorted({r["code"] for c in done.values() for r in c["rows"] if r["code"]})
    meta = {"code": codes or [fingerprint_id()], "made": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "cpus": os.cpu_count(), "load_start": load_start, "load_end": _load()}
    run_loads = [r["load_1min"] for c in done.values() for r in c["rows"]
                 if r["load_1min"] is not None]
    meta["load_min"] = min(run_loads) if run_loads else None
    meta["load_max"] = max(run_loads) if run_loads else None
    text = markdown(done, meta)
    print(text)
    if not args.no_write:
        doc = Path(args.doc)
        doc.parent.mkdir(parents=True, exist_ok=True)
        doc.write_text(text + "\n")
        doc.with_suffix(".json").write_text(json.dumps({"meta": meta, "campaigns": done},
                                                       indent=1, sort_keys=True) + "\n")
    aware = [r for c in done.values() for r in c["rows"] if r["controller"] in DELAY_AWARE]
    return 0 if all(clean(r) and fast(r) for r in aware) else 1


if __name__ == "__main__":
    sys.exit(main())
