"""The README's small-car block: the 1:10 ``f1tenth`` preset on the 1:10 Spielberg of the
F1TENTH racetracks (``examples/f1tenth_lap.yaml``), calibrated on its own plant.
(Block protocol: ``scripts/readme_results.py``.)"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from readme_results import fmt, md_table

CONFIG = "examples/f1tenth_lap.yaml"
KEEP = ("finished", "off_track", "clean", "stop_reason", "lap_time_s", "racing_line_lap_time_s",
        "boundary_violations", "max_abs_e1_m", "fallback_cycles")


def run_f1tenth(ctx) -> dict[str, Any]:
    res = ctx.run_scenario(str(ctx.root / CONFIG), {})
    return {k: res.get(k) for k in KEEP}


def render_f1tenth(r: dict[str, Any]) -> str:
    return md_table(["run", "finished", "off track", "clean", "lap (s)", "racing line (s)",
                     "violations", "max abs e1 (m)", "fallback cycles"],
                    [["`dartmpc run examples/f1tenth_lap.yaml`", fmt(r["finished"]),
                      fmt(r["off_track"]), fmt(r["clean"]), fmt(r["lap_time_s"], "{:.2f}"),
                      fmt(r["racing_line_lap_time_s"], "{:.2f}"),
                      fmt(r["boundary_violations"]), fmt(r["max_abs_e1_m"], "{:.2f}"),
                      fmt(r["fallback_cycles"])]])


BLOCKS = [
    {"key": "f1tenth", "title": "The 1:10 f1tenth car on the 1:10 Spielberg (Plan A, full)",
     "command": "dartmpc run examples/f1tenth_lap.yaml", "run": run_f1tenth,
     "render": render_f1tenth},
]
