"""The README's large-delay block: Plan A (``full``) told an actuation delay or facing a
computation delay far above the paper's, on both built-in circuits: clean or not, the lap
time and its cost against the paper's delays, and the speed scale the reaction-time rule
applied (:func:`dartmpc.control.tube.delay_margin.reaction_speed_scale`).
(Block protocol: ``scripts/readme_results.py``.)"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from readme_results import fmt, md_table

SWEEPS = ("examples/large_delay_sweep.yaml", "examples/large_compute_delay_sweep.yaml")
ROW_KEYS = ("track", "actuation_delay", "compute_delay", "status", "error", "finished",
            "off_track", "clean", "lap_time_s", "boundary_violations", "max_violation_m",
            "fallback_cycles")


def run(ctx) -> dict[str, Any]:
    rows = []
    for cfg in SWEEPS:
        rows += [{k: r.get(k) for k in ROW_KEYS} for r in ctx.sweep(cfg)]
    return {"rows": rows}


def _level(r: dict[str, Any]) -> str:
    if r["compute_delay"] == "paper":
        return f"t_a {r['actuation_delay']:g} s, computation: paper's"
    return f"t_a {r['actuation_delay']:g} s, computation {r['compute_delay'].split(':')[1]} s"


def _outcome(r: dict[str, Any]) -> str:
    if r.get("status") != "ok":
        return f"error ({r.get('error')})"
    if r["clean"]:
        return "clean"
    head = "finished" if r["finished"] else ("off track" if r["off_track"] else "not finished")
    return f"{head}, {r['boundary_violations']} viol. ({fmt(r['max_violation_m'], '{:.2f}')} m)"


def render(data: dict[str, Any]) -> str:
    rows_in = data["rows"]
    base = {r["track"]: r.get("lap_time_s") for r in rows_in
            if r["compute_delay"] == "paper" and r["actuation_delay"] == 0.03}
    rows = []
    for r in rows_in:
        lap, ref = r.get("lap_time_s"), base.get(r["track"])
        cost = (None if lap is None or ref is None or not r.get("clean")
                else 100.0 * (lap / ref - 1.0))
        rows.append([r["track"], _level(r), _outcome(r), fmt(lap, "{:.2f}"),
                     fmt(cost, "{:+.1f}"), str(r.get("fallback_cycles", "—"))])
    return md_table(["track", "delays", "outcome", "lap time (s)",
                     "cost vs the paper's delays (%)", "fallback cycles"], rows)


BLOCKS = [
    {"key": "large-delay", "title": "Large delays: Plan A, full, seed 0",
     "command": "dartmpc sweep examples/large_delay_sweep.yaml; "
                "dartmpc sweep examples/large_compute_delay_sweep.yaml",
     "run": run, "render": render, "expensive": True},
]
