"""The fault campaign's report: per fault, the first level at which each compensation mode has
a violation or collision, with Wilson 95 % intervals over seeds, and the physics labels.

Input: the campaign's rows (:func:`dartmpc.experiments.campaign.run_campaign`, runs with a
``fault`` axis). A run *fails* when it has a boundary violation or a collision
(``boundary_violations`` or ``collisions`` > 0); runs with ``status`` error are counted apart
and never as passes. Rows are grouped by fault (``fault_label``: kind and settings without the
level), compensation mode and level (fault-free runs of the campaign count as level 0 of
every fault); the failure rate's interval is the campaign's Wilson interval
(:func:`dartmpc.experiments.campaign.wilson_interval`, scipy's ``binomtest``).

Per fault and mode: ``first_failure_level`` (the lowest level with a failing run; None: none
failed up to the highest level tested) and ``first_avoidable_failure_level`` (the lowest
level with a failing run that the physics check, :func:`dartmpc.sim.faults.physics_check`,
calls avoidable). In unavoidable failing runs the report compares the run's impact speed with
the physically minimal one (``braked_to_min``: within 1 m/s). ``dartmpc sweep`` writes
``faults.json`` and ``faults.md`` (:func:`write_fault_report`) when the campaign has faults.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from dartmpc.experiments.campaign import wilson_interval

MODES_ORDER = ("full", "computation", "none")
BRAKED_TOLERANCE_MPS = 1.0
"""An unavoidable failure 'braked to the minimum' when its impact speed is at most this much
(m/s) above the physically minimal impact speed."""


def failed(row: Mapping[str, Any]) -> bool:
    """A run with a boundary violation or a collision."""
    return (row.get("boundary_violations") or 0) > 0 or (row.get("collisions") or 0) > 0


def level_table(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per (fault label, compensation, level): runs, errors, failures, rate and its
    Wilson interval, unavoidable runs (failing and all), and over the unavoidable failing
    runs the median impact speed, the median physically minimal one and how many braked to
    within :data:`BRAKED_TOLERANCE_MPS` of it."""
    rows = list(rows)
    labels = list(dict.fromkeys(r.get("fault_label") or _label_of(r["fault"])
                                for r in rows if r.get("fault")))
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for r in rows:
        if not r.get("fault"):   # fault-free: level 0 of every fault
            for label in labels:
                groups.setdefault((label, r["compensation"], 0.0), []).append(r)
            continue
        label = r.get("fault_label") or _label_of(r["fault"])
        level = r.get("fault_level")
        if level is None:
            level = json.loads(r["fault"])["level"]
        groups.setdefault((label, r["compensation"], float(level)), []).append(r)
    out = []
    for (label, mode, level), members in sorted(groups.items(), key=lambda kv: (
            kv[0][0], _mode_key(kv[0][1]), kv[0][2])):
        ok = [r for r in members if r.get("status") == "ok"]
        bad = [r for r in ok if failed(r)]
        unav = [r for r in ok if r.get("fault_unavoidable")]
        unav_bad = [r for r in bad if r.get("fault_unavoidable")]
        hits = [(r["impact_speed_mps"], r["min_impact_speed_mps"]) for r in unav_bad
                if r.get("impact_speed_mps") is not None
                and r.get("min_impact_speed_mps") is not None]
        out.append({
            "fault": label, "compensation": mode, "level": level, "runs": len(members),
            "errors": len(members) - len(ok), "failures": len(bad),
            "failure_rate": len(bad) / len(ok) if ok else None,
            "failure_rate_ci95": wilson_interval(len(bad), len(ok)) if ok else None,
            "unavoidable": len(unav), "unavoidable_failures": len(unav_bad),
            "avoidable_failures": len(bad) - len(unav_bad),
            "impact_speed_median_mps": _median([h[0] for h in hits]),
            "min_impact_speed_median_mps": _median([h[1] for h in hits]),
            "braked_to_min": sum(1 for a, b in hits if a <= b + BRAKED_TOLERANCE_MPS),
        })
    return out


def first_failures(table: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (fault label, compensation): the levels tested, ``first_failure_level`` and
    ``first_avoidable_failure_level`` (None: no failure up to ``max_level``) with the failure
    rate and interval at the first failing level."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for row in table:
        groups.setdefault((row["fault"], row["compensation"]), []).append(row)
    out = []
    for (label, mode), rows in sorted(groups.items(),
                                      key=lambda kv: (kv[0][0], _mode_key(kv[0][1]))):
        rows = sorted(rows, key=lambda r: r["level"])
        first = next((r for r in rows if r["failures"] > 0), None)
        first_av = next((r for r in rows if r["avoidable_failures"] > 0), None)
        out.append({
            "fault": label, "compensation": mode, "levels": [r["level"] for r in rows],
            "max_level": rows[-1]["level"],
            "first_failure_level": None if first is None else first["level"],
            "first_failure_rate": None if first is None else first["failure_rate"],
            "first_failure_ci95": None if first is None else first["failure_rate_ci95"],
            "first_failure_runs": None if first is None else first["runs"],
            "first_avoidable_failure_level": None if first_av is None else first_av["level"],
        })
    return out


def report_markdown(table: list[Mapping[str, Any]], firsts: list[Mapping[str, Any]]) -> str:
    """Two Markdown tables: first failing level per fault (one column per mode) and the full
    per-level table."""
    modes = [m for m in MODES_ORDER if any(f["compensation"] == m for f in firsts)]
    modes += sorted({f["compensation"] for f in firsts} - set(modes))
    by = {(f["fault"], f["compensation"]): f for f in firsts}
    labels = list(dict.fromkeys(f["fault"] for f in firsts))
    lines = [("First level with a violation or collision (failure rate over seeds [Wilson 95 % "
              "CI]; '—': none up to the highest level tested; *avoidable* = the first level "
              "whose failure the physics check calls avoidable)"), "",
             "| fault | " + " | ".join(modes) + " |", "|---|" + "---|" * len(modes)]
    for label in labels:
        cells = []
        for m in modes:
            f = by.get((label, m))
            if f is None:
                cells.append("")
            elif f["first_failure_level"] is None:
                cells.append(f"— (≤ {f['max_level']:g})")
            else:
                ci = f["first_failure_ci95"]
                av = f["first_avoidable_failure_level"]
                cells.append(f"{f['first_failure_level']:g}: {f['first_failure_rate']:.2f} "
                             f"[{ci[0]:.2f}, {ci[1]:.2f}]"
                             + ("" if av is None else f", avoidable from {av:g}"))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", ("| fault | mode | level | runs | errors | failures [95 % CI] | unavoidable "
                   "(failing) | impact / minimal speed (m/s), braked to min |"),
              "|---|---|---|---|---|---|---|---|"]
    for r in table:
        ci = r["failure_rate_ci95"]
        rate = "—" if ci is None else f"{r['failures']} ({r['failure_rate']:.2f} [{ci[0]:.2f}, {ci[1]:.2f}])"
        imp = ("" if r["impact_speed_median_mps"] is None else
               f"{r['impact_speed_median_mps']:.1f} / {r['min_impact_speed_median_mps']:.1f}, "
               f"{r['braked_to_min']} of {r['unavoidable_failures']}")
        lines.append(f"| {r['fault']} | {r['compensation']} | {r['level']:g} | {r['runs']} "
                     f"| {r['errors']} | {rate} | {r['unavoidable']} ({r['unavoidable_failures']}) "
                     f"| {imp} |")
    return "\n".join(lines) + "\n"


def write_fault_report(rows: Iterable[Mapping[str, Any]], out_root: str | Path) -> Path:
    """Write ``faults.json`` (``levels``: :func:`level_table`, ``first``:
    :func:`first_failures`) and ``faults.md`` into ``out_root``; returns the Markdown path."""
    table = level_table(rows)
    firsts = first_failures(table)
    out = Path(out_root)
    (out / "faults.json").write_text(json.dumps({"levels": table, "first": firsts}, indent=2))
    md = out / "faults.md"
    md.write_text(report_markdown(table, firsts))
    return md


def _label_of(fault_json: str) -> str:
    from dartmpc.sim.faults import parse_fault

    return parse_fault(json.loads(fault_json), "fault").label


def _mode_key(mode: str) -> tuple[int, str]:
    return (MODES_ORDER.index(mode) if mode in MODES_ORDER else len(MODES_ORDER), mode)


def _median(values: list[float]) -> float | None:
    if not values:
        return None
    import numpy as np

    return float(np.median(values))
