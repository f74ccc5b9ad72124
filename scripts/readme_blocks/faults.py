"""The README's fault block: the quick fault campaign (``examples/faults_quick.yaml``, seeds
0-1, and ``examples/faults_quick_noise.yaml``, the random process noise over seeds 0-4), per
fault the first level at which each compensation mode has a violation or collision with
Wilson intervals over seeds, and the physics labels (:mod:`dartmpc.experiments.fault_report`);
then the opponent campaign ``examples/faults_quick_traffic.yaml`` (sudden-braking, the faults
at the opponent's braking, seeds 0-1), collisions counted, without physics labels.
(Block protocol: ``scripts/readme_results.py``.)"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from readme_results import fmt, md_table

SWEEPS = ("examples/faults_quick.yaml", "examples/faults_quick_noise.yaml")
TRAFFIC = "examples/faults_quick_traffic.yaml"   # sudden-braking: faults at the opponent's brake
ROW_KEYS = ("run_id", "status", "compensation", "seed", "fault", "fault_label", "fault_level",
            "boundary_violations", "collisions", "fault_unavoidable", "impact_speed_mps",
            "min_impact_speed_mps", "fault_injected")


def run(ctx) -> dict[str, Any]:
    rows: dict[str, dict[str, Any]] = {}
    for cfg in SWEEPS:   # the fault-free runs of both sweeps are the same runs: kept once
        for r in ctx.sweep(cfg):
            rows.setdefault(r["run_id"], {k: r.get(k) for k in ROW_KEYS})
    traffic = [{k: r.get(k) for k in ROW_KEYS} for r in ctx.sweep(TRAFFIC)]
    return {"rows": list(rows.values()), "traffic": traffic}


def traffic_table(rows: list[dict[str, Any]]) -> str:
    """First failing level per fault and mode in the opponent campaign, with the collisions
    among the failing runs; no physics label (the check looks at the track boundary only)."""
    from dartmpc.experiments.fault_report import MODES_ORDER, first_failures, level_table

    table = level_table(rows)
    firsts = first_failures(table)
    coll = {(r["fault"], r["compensation"], r["level"]): 0 for r in table}
    for r in rows:
        if r.get("status") == "ok" and (r.get("collisions") or 0) > 0:
            for key in coll:
                if key[1] == r["compensation"] and key[2] == float(r.get("fault_level") or 0.0) \
                        and (not r.get("fault") or key[0] == r.get("fault_label")):
                    coll[key] += 1
    modes = [m for m in MODES_ORDER if any(f["compensation"] == m for f in firsts)]
    cells: dict[str, list[str]] = {}
    for f in firsts:
        lv = f["first_failure_level"]
        if lv is None:
            cell = f"— (≤ {f['max_level']:g})"
        else:
            ci = f["first_failure_ci95"]
            cell = (f"{lv:g}: {f['first_failure_rate']:.2f} [{ci[0]:.2f}, {ci[1]:.2f}], "
                    f"{coll[(f['fault'], f['compensation'], lv)]} collisions")
        cells.setdefault(f["fault"], [""] * len(modes))[modes.index(f["compensation"])] = cell
    return ("With an opponent (sudden-braking on dart-gp: the fault strikes when the car ahead "
            "brakes at μ g, t = 2 s; first level with a violation or collision, failure rate "
            "over seeds [Wilson 95 % CI] and how many of those runs collided; no physics label: "
            "the check looks at the track boundary, not at the opponent)\n\n"
            + md_table(["fault", *modes], [[label, *c] for label, c in cells.items()]))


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
    out = head + "\n\n" + tail
    if data.get("traffic"):
        out += "\n\n" + traffic_table(data["traffic"])
    return out


BLOCKS = [
    {"key": "faults", "title": "Fault campaign (quick): dart-short, first corner",
     "command": "dartmpc sweep examples/faults_quick.yaml; "
                "dartmpc sweep examples/faults_quick_noise.yaml; "
                "dartmpc sweep examples/faults_quick_traffic.yaml (then OUT/faults.md)",
     "run": run, "render": render, "expensive": True},
]
