"""The README's core result blocks: the quick paper report, laps without delays, delay bounds,
the gallery. (Block protocol: ``scripts/readme_results.py``.)"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from readme_results import fmt, md_table

PAPER = "dartmpc experiment paper --quick"
OUTCOME_KEYS = ("controller", "compensation", "finished", "off_track", "clean", "stop_reason",
                "lap_time_s", "goal_time_s", "boundary_violations", "max_violation_m",
                "collisions", "min_gap_m", "max_abs_e1_m", "fallback_cycles",
                "delay_bound_coverage", "plan_ms_median", "qp_ms_median", "status")


def _rows(ctx, keys: tuple[str, ...]) -> dict[str, list[dict[str, Any]]]:
    paper = ctx.paper()
    return {k: [{c: r.get(c) for c in OUTCOME_KEYS} for r in paper[k]] for k in keys}


def _outcome(r: dict[str, Any]) -> list[str]:
    return [fmt(r["finished"]), fmt(r["off_track"]), fmt(r["clean"])]


def _timing(r: dict[str, Any]) -> list[str]:
    return [fmt(r["plan_ms_median"], "{:.1f}"), fmt(r["qp_ms_median"], "{:.2f}")]


# --- racing lap (Plan A) ------------------------------------------------------------------------

def run_racing(ctx) -> dict[str, Any]:
    return _rows(ctx, ("racing-lap",))


def render_racing(data: dict[str, Any]) -> str:
    rows = [[r["compensation"], *_outcome(r), fmt(r["stop_reason"]),
             fmt(r["lap_time_s"], "{:.2f}"),
             fmt(r["boundary_violations"]), fmt(r["max_abs_e1_m"], "{:.2f}"),
             fmt(r["delay_bound_coverage"], "{:.3f}"), *_timing(r)]
            for r in data["racing-lap"]]
    return md_table(["mode", "finished", "off track", "clean", "stop", "lap (s)", "violations",
                     "max abs e1 (m)", "bound coverage", "plan (ms)", "QP (ms)"], rows)


# --- obstacle scenarios (Plan A) and Plan B -----------------------------------------------------

SCENARIO_OF = {"static-obstacle": "static obstacle (road)", "sudden-braking": "sudden braking",
               "overtake-turn-a": "overtake in a turn", "plan-b-lap": "racing lap",
               "overtake-turn-b": "overtake in a turn"}


def run_obstacles(ctx) -> dict[str, Any]:
    return _rows(ctx, ("static-obstacle", "sudden-braking", "overtake-turn-a"))


def run_plan_b(ctx) -> dict[str, Any]:
    return _rows(ctx, ("plan-b-lap", "overtake-turn-b"))


def _scenario_rows(data: dict[str, Any], with_controller: bool) -> list[list[str]]:
    rows = []
    for key, runs in data.items():
        for r in runs:
            head = [SCENARIO_OF[key]] + ([r["controller"]] if with_controller else [])
            time_s = r["lap_time_s"] if r["lap_time_s"] is not None else r["goal_time_s"]
            rows.append([*head, r["compensation"], *_outcome(r), fmt(r["stop_reason"]),
                         fmt(time_s, "{:.2f}"), fmt(r["boundary_violations"]),
                         fmt(None if r["min_gap_m"] is None else r["collisions"]),
                         fmt(r["min_gap_m"], "{:.2f}"), fmt(r["fallback_cycles"]), *_timing(r)])
    return rows


_SC_HEAD = ["mode", "finished", "off track", "clean", "stop", "time (s)", "violations",
            "collisions", "min gap (m)", "fallback cycles", "plan (ms)", "QP (ms)"]


def render_obstacles(data: dict[str, Any]) -> str:
    return md_table(["scenario", *_SC_HEAD], _scenario_rows(data, False))


def render_plan_b(data: dict[str, Any]) -> str:
    return md_table(["scenario", "controller", *_SC_HEAD], _scenario_rows(data, True))


# --- laps without delays ------------------------------------------------------------------------

NO_DELAY = {"controller": "plan-a", "compensation": "none", "compute_delay": "const:0",
            "actuation_delay": 0.0}


def run_no_delay(ctx) -> list[dict[str, Any]]:
    out = []
    for track in ("dart-gp", "dart-short"):
        r = ctx.run_scenario("lap", {**NO_DELAY, "track": track})
        out.append({"track": track, **{k: r[k] for k in (
            "finished", "clean", "lap_time_s", "racing_line_lap_time_s", "boundary_violations",
            "fallback_cycles", "max_abs_e1_m")}})
    return out


def render_no_delay(data: list[dict[str, Any]]) -> str:
    rows = []
    for r in data:
        lap, ref = r["lap_time_s"], r["racing_line_lap_time_s"]
        rel = None if lap is None else 100.0 * (lap / ref - 1.0)
        rows.append([r["track"], fmt(r["finished"]), fmt(r["clean"]), fmt(lap, "{:.2f}"),
                     fmt(ref, "{:.2f}"), fmt(rel, "{:+.1f} %"), fmt(r["boundary_violations"]),
                     fmt(r["fallback_cycles"]), fmt(r["max_abs_e1_m"], "{:.2f}")])
    return md_table(["track", "finished", "clean", "lap (s)", "racing-line profile (s)",
                     "vs profile", "violations", "fallback cycles", "max abs e1 (m)"], rows)


# --- delay bounds ------------------------------------------------------------------------------

TRACES = ("times_500.txt", "roadA_computation_times.csv")


def run_delay_bounds(ctx) -> dict[str, Any]:
    from dartmpc.delay import load_trace, score_trace

    ref = ctx.shared_data / "reference-traces"
    out: dict[str, Any] = {}
    for name in TRACES:
        times = load_trace(ref / name)
        out[name] = {"n": int(times.size), "methods": {
            m: {k: s[k] for k in ("miss_rate", "mean_overestimate_ms", "longest_miss_run")}
            for m, s in score_trace(times, "all").items()}}
    return out


#: How the table names the estimators (``aci`` is the default, DEFAULT_ESTIMATOR).
METHOD_LABEL = {"influence": "influence (β = 2, the paper's)",
                "aci": "aci (the default: INFLUENCE + adaptive conformal margin)"}


def render_delay_bounds(data: dict[str, Any]) -> str:
    names = list(data)
    methods = list(data[names[0]]["methods"])
    rows = []
    for m in methods:
        cells = [METHOD_LABEL.get(m, m)]
        for n in names:
            s = data[n]["methods"][m]
            cells += [fmt(100 * s["miss_rate"], "{:.1f} %"), fmt(s["mean_overestimate_ms"],
                                                                  "{:.1f}"),
                      fmt(s["longest_miss_run"])]
        rows.append(cells)
    head = ["method"]
    for n in names:
        head += [f"{n}: miss rate", "over-estimate (ms)", "longest miss run"]
    return md_table(head, rows)


# --- against the paper ------------------------------------------------------------------------

#: The paper's outcome of each experiment with full compensation (its Sec. V text and Tables I,
#: II): every one passes without a collision or a lane-boundary violation.
PAPER_FULL = {"static-obstacle": "passes, collision-free",
              "racing-lap": "lap, 0 boundary violations (Table I)",
              "sudden-braking": "brakes and swerves, no collision",
              "overtake-turn-a": "overtakes in the turn, safely",
              "plan-b-lap": "lap within the lane constraints (Table II)",
              "overtake-turn-b": "overtakes in the turn, safely"}


def run_vs_paper(ctx) -> list[dict[str, Any]]:
    paper = ctx.paper()
    out = []
    for key, claim in PAPER_FULL.items():
        for r in paper[key]:
            if r.get("compensation") == "full":
                out.append({"experiment": key, "paper": claim, "controller": r["controller"],
                            **{c: r.get(c) for c in ("finished", "clean", "stop_reason",
                                                     "boundary_violations", "collisions")}})
    return out


#: Why a run is worse than the paper (looked at in its figures and replay); shown under the
#: table for the experiments the data says are worse, "not examined" for one not listed here.
WHY_WORSE = {
    "static-obstacle": "Plan A brakes to a stop beside the parked car instead of passing it",
    "overtake-turn-a": "Plan A follows the slower car through the corner instead of overtaking",
}


def render_vs_paper(data: list[dict[str, Any]]) -> str:
    rows, notes = [], []
    for r in data:
        ours = (f"{'finished' if r['finished'] else 'not finished (' + str(r['stop_reason']) + ')'}"
                f", {r['boundary_violations']} violations, {r['collisions']} collisions")
        rows.append([r["experiment"], r["controller"], r["paper"], ours,
                     "no" if r["clean"] else "**yes**"])
        if not r["clean"]:
            why = WHY_WORSE.get(r["experiment"], "not examined")
            safe = ("safe" if not r["boundary_violations"] and not r["collisions"]
                    else "**not safe**")
            notes.append(f"- `{r['experiment']}` ({r['controller']}): {why}; {safe} "
                         f"({ours}).")
    table = md_table(["experiment", "controller", "paper (full compensation)", "here",
                      "worse than the paper"], rows)
    if notes:
        table += "\nWhere it is worse:\n\n" + "\n".join(notes) + "\n"
    return table


# --- gallery -------------------------------------------------------------------------------------

GALLERY = (("racing-lap_paths.png", "paths with and without compensation"),
           ("racing-lap_delay.png", "computation time vs bound"),
           ("plan-b-lap_speed.png", "Plan B speeds"),
           ("overtake-turn-b_speed.png", "Plan B overtaking in the turn"),
           ("sudden-braking_paths.png", "sudden braking: the ego and the braking car"),
           ("overtake-turn-a_paths.png", "Plan A in the turn behind the slower car"))


def run_gallery(ctx) -> list[list[str]]:
    ctx.paper()
    src = ctx.out / "paper" / "figures"
    dst = ctx.root / "docs" / "gallery"
    dst.mkdir(parents=True, exist_ok=True)
    shown = []
    for name, alt in GALLERY:
        if (src / name).is_file():
            shutil.copyfile(src / name, dst / name)
            shown.append([name, alt])
    return shown


def render_gallery(data: list[list[str]]) -> str:
    cells = [f"![{alt}](docs/gallery/{name})" for name, alt in data]
    rows = [cells[i:i + 2] + [""] * (2 - len(cells[i:i + 2])) for i in range(0, len(cells), 2)]
    return md_table(["", ""], rows)


BLOCKS = [
    {"key": "racing", "title": "Racing lap on dart-short, Plan A, the paper's delays",
     "command": PAPER, "run": run_racing, "render": render_racing},
    {"key": "obstacles", "title": "Obstacle scenarios, Plan A, the paper's delays",
     "command": PAPER, "run": run_obstacles, "render": render_obstacles},
    {"key": "plan-b", "title": "Plan B (learned policy alone vs. guarded), the paper's delays",
     "command": PAPER, "run": run_plan_b, "render": render_plan_b},
    {"key": "no-delay", "title": "Lap times without delays (Plan A)",
     "command": "dartmpc run lap --track T --compensation none --compute-delay const:0 "
                "--actuation-delay 0", "run": run_no_delay, "render": render_no_delay},
    {"key": "delay-bounds", "title": "Delay-bound estimators on the unclipped measured traces",
     "command": "dartmpc delay-bound ../shared/data/reference-traces/TRACE --method all",
     "run": run_delay_bounds, "render": render_delay_bounds},
    {"key": "vs-paper", "title": "Full compensation against the paper's outcomes",
     "command": PAPER, "run": run_vs_paper, "render": render_vs_paper},
    {"key": "gallery", "title": "Figures of the quick paper report", "command": PAPER,
     "run": run_gallery, "render": render_gallery},
]
