"""The README's fault block: the quick fault campaign (``examples/faults_quick.yaml``, seeds
0-1, and ``examples/faults_quick_noise.yaml``, the random process noise over seeds 0-4), per
fault the first level at which each compensation mode has a violation or collision with
Wilson intervals over seeds, and the physics labels (:mod:`dartmpc.experiments.fault_report`).
(Block protocol: ``scripts/readme_results.py``.)"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from readme_results import fmt, md_table

SWEEPS = ("examples/faults_quick.yaml", "examples/faults_quick_noise.yaml")
ROW_KEYS = ("run_id", "status", "compensation", "seed", "fault", "fault_label", "fault_level",
            "boundary_violations", "collisions", "fault_unavoidable", "impact_speed_mps",
            "min_impact_speed_mps", "fault_injected")


def run(ctx) -> dict[str, Any]:
    rows: dict[str, dict[str, Any]] = {}
    for cfg in SWEEPS:   # the fault-free runs of both sweeps are the same runs: kept once
        for r in ctx.sweep(cfg):
            rows.setdefault(r["run_id"], {k: r.get(k) for k in ROW_KEYS})
    return {"rows": list(rows.values())}


def render(data: dict[str, Any]) -> str:
    from dartmpc.experiments.fault_report import first_failures, level_table, report_markdown

    table = level_table(data["rows"])
    head = report_markdown(table, first_failures(table)).split("\n\n| fault | mode |")[0]
    rows = [[r["fault"], r["compensation"], f"{r['level']:g}",
             f"{r['unavoidable_failures']} of {r['runs']}",
             fmt(r["impact_speed_median_mps"], "{:.1f}"),
             fmt(r["min_impact_speed_median_mps"], "{:.1f}"),
             f"{r['braked_to_min']} of {r['unavoidable_failures']}"]
            for r in table if r["unavoidable_failures"]]
    tail = ("Failures the physics check calls unavoidable (impact speeds: medians over those "
            "runs; braked to the minimum = within 1 m/s of it)\n\n"
            + md_table(["fault", "mode", "level", "unavoidable failures", "impact speed (m/s)",
                        "minimal impact speed (m/s)", "braked to the minimum"], rows)
            if rows else "No failure the physics check calls unavoidable.")
    return head + "\n\n" + tail


BLOCKS = [
    {"key": "faults", "title": "Fault campaign (quick): dart-short, first corner",
     "command": "dartmpc sweep examples/faults_quick.yaml; "
                "dartmpc sweep examples/faults_quick_noise.yaml (then OUT/faults.md)",
     "run": run, "render": render, "expensive": True},
]
