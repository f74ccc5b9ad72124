"""The README's block of laps on cars nobody here tuned: the CommonRoad models of the BMW 320i
(ST, STD, MB; steering rate as shipped, 0.4 rad/s, and 0.8 rad/s), each calibrated on itself,
Plan A and Plan B with and without compensation at the paper's delays.
(Block protocol: ``scripts/readme_results.py``.)

The grid of ``examples/commonroad.yaml`` is run in tiers (``examples/commonroad_tiers/*.yaml``,
one ``dartmpc sweep`` each, in priority order on 2 shared cores); :data:`TIERS` lists the tiers
this block reports, so a cell of the full grid outside them reads "not run". The table is
seed 0; the tier ``cr_real_std_b_seeds`` adds seeds 1 and 2 of the Plan B full cells on STD,
reported below it.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from readme_results import md_table

#: the tiers of the grid this block runs (``examples/commonroad_tiers/NAME.yaml``), in order
TIERS = ("cr_mb_short", "cr_short", "cr_short_08", "cr_real_std_a", "cr_real_std_b", "cr_real_mb",
         "cr_real_st", "cr_short_none", "cr_real_08", "cr_short_none_08", "cr_real_none",
         "cr_real_none_08", "cr_real_std_b_seeds")
KEYS = ("track", "plant", "controller", "compensation", "seed", "status", "error", "completed",
        "off_track", "stop_reason", "lap_time_s", "sim_time_s", "boundary_violations",
        "max_abs_e1_m", "fallback_cycles")
COLUMNS = (("plan-a", "full"), ("plan-a", "none"), ("plan-b", "full"), ("plan-b", "none"))
TRACKS = ("dart-short", "Spielberg", "Monza")
PLANTS = ("commonroad-st:2", "commonroad-st:2,steer_rate=0.8", "commonroad-std:2",
          "commonroad-std:2,steer_rate=0.8", "commonroad-mb:2", "commonroad-mb:2,steer_rate=0.8",
          "commonroad-mb:2,slip_control=0")


def _tier_rows(ctx, config: str) -> list[dict[str, Any]]:
    """``ctx.sweep(config)``; when only the campaign's summary outputs (plots) fail after every
    run was stored, the stored rows of this code and install (the same rows)."""
    from dartmpc.experiments.campaign import CampaignConfig, fresh_rows

    try:
        return ctx.sweep(config)
    except ValueError as exc:
        cfg = CampaignConfig.load(ctx.root / config)
        specs = cfg.runs()
        rows = fresh_rows(ctx.root / f"out/sweep-{cfg.name}", specs)
        if len(rows) != len(specs):
            raise
        print(f"[readme]   {cfg.name}: summary outputs failed ({exc}); stored rows used",
              file=sys.stderr)
        return [rows[s.run_id] for s in specs]


def run_commonroad(ctx) -> list[dict[str, Any]]:
    rows = []
    for tier in TIERS:
        for r in _tier_rows(ctx, f"examples/commonroad_tiers/{tier}.yaml"):
            rows.append({k: r.get(k) for k in KEYS} | {"track": Path(str(r["track"])).stem})
    return rows


def _cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return "not run"
    if r["status"] != "ok":
        return f"error: {r['error']}"
    v, e1 = r["boundary_violations"], r["max_abs_e1_m"]
    if r["completed"]:
        text = f"{r['lap_time_s']:.2f} s, {v} violations, max \\|e1\\| {e1:.2f} m"
        if r["fallback_cycles"]:
            text += f", {r['fallback_cycles']} fallback cycles"
        return f"**{text}**" if v else text
    return f"**{r['stop_reason']}** at {r['sim_time_s']:.1f} s ({v} violations)"


def _plant_label(plant: str) -> str:
    model, _, opts = plant.removeprefix("commonroad-").partition(",")
    name = model.split(":")[0].upper()
    rate = "0.8 rad/s" if "steer_rate=0.8" in opts else "0.4 rad/s"
    return f"{name}, {rate}" + (", raw (no ABS / TC)" if "slip_control=0" in opts else "")


def _seeds_line(other: list[dict[str, Any]]) -> str:
    """``other``: the runs of seeds other than 0 (tier ``cr_real_std_b_seeds``); how many are
    clean and each one that is not."""
    if not other:
        return ""
    clean = [r for r in other if r["status"] == "ok" and r["completed"]
             and not r["boundary_violations"]]
    seeds = ", ".join(str(s) for s in sorted({r["seed"] for r in other}))
    cells = sorted({(r["controller"], r["compensation"]) for r in other})
    what = "; ".join(f"{c} {m}" for c, m in cells)
    text = (f"\nOther seeds ({seeds}; {what}, {len(other)} runs): {len(clean)} of "
            f"{len(other)} completed the lap with 0 violations")
    worst = [f"{r['track']} {_plant_label(r['plant'])} seed {r['seed']}: {_cell(r)}"
             for r in other if r not in clean]
    if clean:
        times = [r["lap_time_s"] for r in clean]
        text += f" (lap {min(times):.2f}-{max(times):.2f} s)"
    return text + (": not clean " + "; ".join(worst) if worst else "") + ".\n"


def render_commonroad(data: list[dict[str, Any]]) -> str:
    other = [r for r in data if (r.get("seed") or 0) != 0]
    data = [r for r in data if (r.get("seed") or 0) == 0]
    by = {(r["track"], r["plant"], r["controller"], r["compensation"]): r for r in data}
    rows = []
    for track in TRACKS:
        for plant in PLANTS:
            cells = [by.get((track, plant, c, m)) for c, m in COLUMNS]
            if any(c is not None for c in cells):
                rows.append([track, _plant_label(plant), *[_cell(c) for c in cells]])
    n = len(data)
    clean = sum(1 for r in data if r["status"] == "ok" and r["completed"]
                and not r["boundary_violations"] and r["compensation"] == "full"
                and "slip_control=0" not in r["plant"])
    full = sum(1 for r in data
               if r["compensation"] == "full" and "slip_control=0" not in r["plant"])
    return (md_table(["track", "plant (BMW 320i, steering rate)", "Plan A full", "Plan A none",
                      "Plan B full", "Plan B none"], rows)
            + f"\n{n} runs; with full compensation {clean} of {full} (raw MB aside) completed "
              "the lap with 0 violations. Bold: a violation or a lap not completed.\n"
            + _seeds_line(other))


CIRCUIT_KEYS = ("track", "status", "error", "completed", "stop_reason", "lap_time_s",
                "sim_time_s", "boundary_violations", "max_abs_e1_m", "fallback_cycles")


def _circuit_rows(ctx, config: str) -> list[dict[str, Any]]:
    return [{k: r.get(k) for k in CIRCUIT_KEYS} | {"track": Path(str(r["track"])).stem}
            for r in _tier_rows(ctx, config)]


def _render_circuits(data: list[dict[str, Any]], header: str) -> str:
    rows = [[r["track"], _cell(r)] for r in data]
    clean = sum(1 for r in data if r["status"] == "ok" and r["completed"]
                and not r["boundary_violations"])
    return (md_table(["circuit", header], rows)
            + f"\n{clean} of {len(data)} circuits completed with 0 violations.\n")


def run_passenger(ctx) -> list[dict[str, Any]]:
    return _circuit_rows(ctx, "examples/real_tracks_passenger.yaml")


def render_passenger(data: list[dict[str, Any]]) -> str:
    return _render_circuits(data, "Plan A full (passenger-car, plant dartmpc)")


def run_std(ctx) -> list[dict[str, Any]]:
    return _circuit_rows(ctx, "examples/real_tracks_std.yaml")


def render_std(data: list[dict[str, Any]]) -> str:
    return _render_circuits(data, "Plan A full (sedan, plant commonroad-std, BMW 320i)")


BLOCKS = [
    {"key": "commonroad", "expensive": True,
     "title": "Laps on the CommonRoad models of the BMW 320i, calibrated on each plant",
     "command": "dartmpc sweep examples/commonroad_tiers/TIER.yaml (TIER: "
                + ", ".join(TIERS) + ")",
     "run": run_commonroad, "render": render_commonroad},
    {"key": "real-tracks-passenger", "expensive": True,
     "title": "The 25 real circuits with the passenger-car preset, Plan A full, paper's delays",
     "command": "dartmpc sweep examples/real_tracks_passenger.yaml",
     "run": run_passenger, "render": render_passenger},
    {"key": "real-tracks-std", "expensive": True,
     "title": "The 25 real circuits on the CommonRoad drift model (STD) of the BMW 320i, Plan A "
              "full, paper's delays",
     "command": "dartmpc sweep examples/real_tracks_std.yaml",
     "run": run_std, "render": render_std},
]
