"""``dartmpc experiment paper``: every experiment of the paper, in each relevant mode, one report.

Experiments (paper section → scenario, controller, modes):

- Static obstacle avoidance (road, Plan A) → ``static-obstacle``, plan-a, none/fixed/computation/full
- Racing lap (Plan A, Table I) → ``lap``, plan-a, none/computation/full
- Sudden braking (Plan A) → ``sudden-braking``, plan-a, none/full
- Overtaking in a turn (Plan A) → ``overtake-turn``, plan-a, none/full
- Path following, racing (Plan B, Table II) → ``lap``, le-only/none and plan-b none/full
- Overtaking at a turn (Plan B) → ``overtake-turn``, le-only/none and plan-b none/full

All runs use the paper's delays: ``--compute-delay paper --actuation-delay 0.03``, seed 0.
Runs go through the campaign machinery (:mod:`dartmpc.experiments.campaign`): they run on a
process pool, are stored as they finish and an interrupted report resumes. ``quick`` runs the
racing experiments on the tight circuit ``dart-short`` (a lap of about a minute of simulated
time instead of two) so the whole report takes a few minutes on 2 cores.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dartmpc.experiments.campaign import RunSpec, execute_run, fresh_rows, store_row

PAPER_COMPUTE_DELAY = "paper"
PAPER_ACTUATION_DELAY = 0.03


@dataclass(frozen=True)
class Experiment:
    """One experiment of the paper: a scenario run with several (controller, mode) pairs."""

    key: str
    title: str
    scenario: str
    runs: tuple[tuple[str, str], ...]  # (controller, compensation)
    racing: bool = True                # on a race circuit (quick mode swaps the track)


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment("static-obstacle", "Static obstacle avoidance (road, Plan A)", "static-obstacle",
               (("plan-a", "none"), ("plan-a", "fixed"), ("plan-a", "computation"),
                ("plan-a", "full")), racing=False),
    Experiment("racing-lap", "Racing lap (Plan A, paper Table I)", "lap",
               (("plan-a", "none"), ("plan-a", "computation"), ("plan-a", "full"))),
    Experiment("sudden-braking", "Sudden braking of the opponent ahead (Plan A)", "sudden-braking",
               (("plan-a", "none"), ("plan-a", "full")), racing=False),
    Experiment("overtake-turn-a", "Overtaking in a turn (Plan A)", "overtake-turn",
               (("plan-a", "none"), ("plan-a", "full")), racing=False),
    Experiment("plan-b-lap", "Path following, racing (Plan B, paper Table II)", "lap",
               (("le-only", "none"), ("plan-b", "none"), ("plan-b", "full"))),
    Experiment("overtake-turn-b", "Overtaking at a turn (Plan B)", "overtake-turn",
               (("le-only", "none"), ("plan-b", "none"), ("plan-b", "full")), racing=False),
)

QUICK_TRACK = "dart-short"
FULL_TRACK = "dart-gp"

#: Columns of the report tables: (result key, header, format). Outcomes as defined in
#: docs/architecture.md, "Metric definitions" (``finished``: laps done or the scenario's goal
#: reached; ``off_track``: footprint wholly
#: outside, which ends the run; ``clean``: finished, 0 violations, 0 collisions); timing:
#: ``plan_ms`` the whole high-level cycle, ``qp_ms`` its QP solve alone (medians, wall clock).
TABLE: tuple[tuple[str, str, str], ...] = (
    ("finished", "finished", "{}"),
    ("off_track", "off track", "{}"),
    ("clean", "clean", "{}"),
    ("lap_time_s", "lap time (s)", "{:.2f}"),
    ("boundary_violations", "boundary violations", "{}"),
    ("max_violation_m", "max violation (m)", "{:.2f}"),
    ("collisions", "collisions", "{}"),
    ("min_gap_m", "min gap (m)", "{:.2f}"),
    ("rms_e1_m", "RMS e1 (m)", "{:.3f}"),
    ("max_abs_e1_m", "max abs e1 (m)", "{:.2f}"),
    ("delay_bound_coverage", "delay-bound coverage", "{:.3f}"),
    ("plan_ms_median", "plan median (ms)", "{:.2f}"),
    ("qp_ms_median", "QP median (ms)", "{:.2f}"),
)

#: Cells that do not apply to a run print as an em dash: collisions without opponents.
NOT_APPLICABLE = {"collisions": "min_gap_m"}


TERMS = ("*finished*: the laps done or the scenario's goal reached (past the obstacle or "
         "opponent and a distance on); *off track*: the footprint wholly outside the track (this "
         "ends the run); *clean*: finished with 0 boundary violations and 0 collisions; — : not "
         "applicable. *plan*: wall clock of one whole high-level cycle (prediction, planner, "
         "region, linearisation, QP); *QP*: the solve alone (medians, ms, on the machine that "
         "ran the report).")


def specs_for(exp: Experiment, quick: bool, seed: int = 0,
              car: Mapping[str, str | None] | None = None) -> list[RunSpec]:
    """The runs of one experiment; ``car``: optional ``vehicle`` / ``plant`` /
    ``calibration`` for every run (None: the scenario's)."""
    track = (QUICK_TRACK if quick else FULL_TRACK) if exp.racing else ""
    return [RunSpec(exp.scenario, track, ctrl, mode, PAPER_COMPUTE_DELAY, PAPER_ACTUATION_DELAY,
                    seed, **dict(car or {})) for ctrl, mode in exp.runs]


def run_paper(out: str | Path, *, quick: bool = False, workers: int = 2,
              only: tuple[str, ...] = (), car: Mapping[str, str | None] | None = None,
              on_row: Callable[[dict[str, Any], int, int], None] | None = None) -> Path:
    """Run every experiment (or those in ``only``) and write ``OUT/report.md``; return its path."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    out_root = Path(out)
    out_root.mkdir(parents=True, exist_ok=True)
    exps = [e for e in EXPERIMENTS if not only or e.key in only]
    plan = [(e, s) for e in exps for s in specs_for(e, quick, car=car)]
    finished = fresh_rows(out_root, [s for _, s in plan])
    todo = [s for _, s in plan if s.run_id not in finished]
    done = len(plan) - len(todo)
    with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        futures = [pool.submit(execute_run, s, str(out_root)) for s in todo]
        for fut in as_completed(futures):
            row = fut.result()
            store_row(out_root, row)
            finished[row["run_id"]] = row
            done += 1
            if on_row is not None:
                on_row(row, done, len(plan))
    results = {e.key: [(s, finished[s.run_id]) for s in specs_for(e, quick, car=car)]
               for e in exps}
    return write_report(results, exps, out_root, quick)


def write_report(results: dict[str, list[tuple[RunSpec, dict[str, Any]]]],
                 exps: list[Experiment], out_root: Path, quick: bool) -> Path:
    """Markdown report with one table and its figures per experiment, plus ``report.json``."""
    from dartmpc.viz.experiment_plots import plot_experiment

    mode = f"quick mode (racing on {QUICK_TRACK})" if quick else "full mode"
    delays = (f"Delays: compute `{PAPER_COMPUTE_DELAY}` (built-in model of the paper's measured "
              f"computation times), actuation {PAPER_ACTUATION_DELAY * 1000:.0f} ms; seed 0; "
              f"{mode}.")
    lines = ["# dartmpc — the paper's experiments", "", delays, "", TERMS, ""]
    summary: dict[str, list[dict[str, Any]]] = {}
    for exp in exps:
        rows = results[exp.key]
        lines += [f"## {exp.title}", "", table_markdown(rows), ""]
        figs = plot_experiment(exp.key, rows, out_root)
        lines += [f"![{f.stem}]({f.relative_to(out_root).as_posix()})" for f in figs] + [""]
        gif = animate_experiment(exp.key, rows, out_root)
        if gif is not None:
            spec = gif[1]
            cmd = f"dartmpc animate {(out_root / 'runs' / spec.run_id).as_posix()}"
            lines += [f"Replay of {spec.controller} / {spec.compensation} (`{cmd}`):", "",
                      f"![{exp.key} replay]({gif[0].relative_to(out_root).as_posix()})", ""]
        summary[exp.key] = [{"controller": s.controller, "compensation": s.compensation,
                             "run_id": s.run_id, **{k: r.get(k) for k, _, _ in TABLE},
                             "status": r.get("status"), "error": r.get("error")}
                            for s, r in rows]
    report = out_root / "report.md"
    report.write_text("\n".join(lines))
    (out_root / "report.json").write_text(json.dumps(summary, indent=2))
    return report


REPORT_ANIMATION = {"max_frames": 80, "dpi": 60, "fps": 8.0}
"""Size of the report's animations: 80 frames of 600 x 384 px (a few hundred kB each)."""


def animate_experiment(key: str, rows: list[tuple[RunSpec, dict[str, Any]]],
                       out_root: Path) -> tuple[Path, RunSpec] | None:
    """``figures/<key>.gif``: the replay of the experiment's fully compensated run (else its
    last run); kept while newer than that run's ``replay.npz``. None when no run can be
    animated (failed, or a folder from before replays were written)."""
    from dartmpc.errors import DartError
    from dartmpc.viz.animation import animate_run

    ok = [(s, r) for s, r in rows if r.get("status") == "ok"]
    if not ok:
        return None
    spec = next((s for s, _ in reversed(ok) if s.compensation == "full"), ok[-1][0])
    run_dir = out_root / "runs" / spec.run_id
    gif = out_root / "figures" / f"{key}.gif"
    replay = run_dir / "replay.npz"
    if gif.is_file() and replay.is_file() and gif.stat().st_mtime >= replay.stat().st_mtime:
        return gif, spec
    try:
        gif.parent.mkdir(parents=True, exist_ok=True)
        animate_run(run_dir, gif, **REPORT_ANIMATION)
    except DartError:
        return None
    return gif, spec


def table_markdown(rows: list[tuple[RunSpec, dict[str, Any]]]) -> str:
    """One Markdown table row per run: the run's own result values, formatted."""
    head = "| controller | mode | " + " | ".join(h for _, h, _ in TABLE) + " |"
    sep = "|" + "---|" * (len(TABLE) + 2)
    body = []
    for spec, row in rows:
        if row.get("status") != "ok":
            cells = [f"error: {row.get('error', '')}"] + [""] * (len(TABLE) - 1)
        else:
            cells = [format_cell(None if row.get(NOT_APPLICABLE.get(k, k)) is None
                                 else row.get(k), fmt) for k, _, fmt in TABLE]
        body.append(f"| {spec.controller} | {spec.compensation} | " + " | ".join(cells) + " |")
    return "\n".join([head, sep, *body])


def format_cell(value: Any, fmt: str) -> str:
    """Format one table cell; missing values print as an em dash, booleans as yes / no."""
    if value is None or value == "":
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    try:
        return fmt.format(value)
    except (ValueError, TypeError):
        return str(value)
