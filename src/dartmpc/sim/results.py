"""From a :class:`SimLog` to the metrics of the CLI contract and the run's output files.

``evaluate`` computes the per-tick derived signals (reference Frenet pose, boundary excursion,
opponent gaps) vectorised over the whole log and the metric dict (docs/architecture.md,
"Metric definitions"; evaluated at every low-level tick). ``write_trajectory_csv`` writes them deterministically:
the same log gives a byte-identical file.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dartmpc.angles import wrap_angle
from dartmpc.jsonsafe import json_safe
from dartmpc.sim.geometry import box_corners, box_distance
from dartmpc.sim.metrics import (
    boundary_summary,
    collision_summary,
    corner_excursions,
    count_summary,
    delay_bound_summary,
    ego_corners,
    percentile_summary_ms,
    stage_summary,
    tracking_summary,
)
from dartmpc.sim.opponents import Opponent
from dartmpc.sim.outcome import STOP_OFF_TRACK, outcome_fields
from dartmpc.sim.output import atomic_write_text
from dartmpc.sim.simulator import SimLog

TRAJECTORY_COLUMNS = (
    "time", "x", "y", "psi", "vx", "vy", "r", "delta_cmd", "delta_actual", "pedal",
    "s", "e1", "e2", "s_ref", "violation_m", "min_gap_m", "t_c", "bound",
)
"""trajectory.csv columns: s = centre-line arc length (m); e1, e2, s_ref w.r.t. the controller
reference (racing line); violation_m = deepest footprint excursion (> 0 outside); min_gap_m =
smallest gap to any opponent (empty without opponents); t_c, bound (s) on the first tick at or
after a high-level cycle start (empty elsewhere). A plant with extra signals
(``SimLog.plant_signals``, e.g. wheel speeds) appends one column ``plant_<name>`` each."""


@dataclass(frozen=True)
class Derived:
    """Per-tick signals computed after the run (arrays of length n)."""

    s_ref: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    depth: np.ndarray  # deepest corner excursion (m, > 0: a corner outside)
    gaps: np.ndarray  # (n, n_opponents)
    depth_min: np.ndarray | None = None  # shallowest corner excursion (> 0: wholly outside)


def opponent_gaps(log: SimLog, ego_length: float, ego_width: float,
                  opponents: Sequence[Opponent]) -> np.ndarray:
    """Exact footprint-to-footprint distance (m, 0 = overlap) per tick and opponent (n, n_opp)."""
    n = len(log.t)
    gaps = np.empty((n, len(opponents)))
    if not opponents or n == 0:
        return gaps
    x, y, psi = log.state[:, 0].tolist(), log.state[:, 1].tolist(), log.state[:, 2].tolist()
    for j, opp in enumerate(opponents):
        s = np.array([opp.kinematics(float(t))[0] for t in log.t])
        sw = opp.track.wrap(s)
        oxy = np.asarray(opp.track.to_cartesian(sw, np.full_like(sw, opp.spec.e))).reshape(-1, 2)
        opsi = np.asarray(opp.track.heading(sw), dtype=float).tolist()
        ox, oy = oxy[:, 0].tolist(), oxy[:, 1].tolist()
        L, W = opp.spec.length, opp.spec.width
        for i in range(n):
            a = box_corners(x[i], y[i], psi[i], ego_length, ego_width)
            gaps[i, j] = box_distance(a, box_corners(ox[i], oy[i], opsi[i], L, W))
    return gaps


def derive(log: SimLog, track, reference, ego_length: float, ego_width: float,
           opponents: Sequence[Opponent] = ()) -> Derived:
    """Per-tick reference Frenet pose, boundary excursion and opponent gaps."""
    xy = log.state[:, :2]
    if len(xy):
        s_ref, e1 = (np.asarray(v, dtype=float) for v in reference.to_frenet(xy))
        e2 = wrap_angle(log.state[:, 2] - np.asarray(reference.heading(s_ref), dtype=float))
        corners = ego_corners(log.state[:, 0], log.state[:, 1], log.state[:, 2],
                              ego_length, ego_width)
        exc = corner_excursions(track, corners)
        depth, depth_min = exc.max(axis=1), exc.min(axis=1)
    else:
        s_ref = e1 = e2 = depth = depth_min = np.empty(0)
    return Derived(s_ref, e1, e2, depth, opponent_gaps(log, ego_length, ego_width, opponents),
                   depth_min)


def qp_times_s(log: SimLog) -> list[float]:
    """The QP solve time of every cycle whose plan info reports one (``qp_ms``), in s."""
    return [float(i["qp_ms"]) * 1e-3 for i in log.infos if i.get("qp_ms") is not None]


def fallback_counts(infos: Sequence[dict]) -> dict[str, int]:
    """Fallback cycles by reason (``fallback_reason``: qp_failed, capped, non_finite_state,
    non_finite_time, state_error, error, ...) and by action (``brake``, ``shifted``)."""
    counts: dict[str, int] = {}
    for info in infos:
        if info.get("fallback"):
            for key in (info.get("fallback_reason", "unspecified"),
                        info.get("fallback_kind", "unspecified")):
                counts[key] = counts.get(key, 0) + 1
    return counts


def strategy_count(infos: Sequence[dict], key: str) -> int:
    """A solve strategy's running counter ``key`` (e.g. Plan B's ``recovery_cycles``,
    ``collision_brake_cycles``: :meth:`SolveStrategy.counters
    <dartmpc.control.delay_aware.SolveStrategy.counters>`, in every cycle's ``info``) at the
    run's last cycle that reports it; 0 for a controller without it. The strategy is the one
    source of these counts."""
    for info in reversed(infos):
        if key in info:
            return int(info[key])
    return 0


def evaluate(log: SimLog, derived: Derived) -> dict:
    """The metric part of the result dict (CLI-contract keys plus counters)."""
    speed = np.hypot(log.state[:, 3], log.state[:, 4])
    bounds = boundary_summary(log.t, derived.depth)
    coll = collision_summary(log.t, derived.gaps)
    wholly_out = derived.depth_min is not None and bool(np.any(derived.depth_min > 0.0))
    out: dict = outcome_fields(log.stop_reason, log.stop_reason == STOP_OFF_TRACK or wholly_out,
                               bounds["boundary_violations"], coll["collisions"])
    laps_done = log.completed and bool(log.lap_times)
    out["lap_time_s"] = log.lap_times[0] if laps_done else None
    out["lap_times_s"] = list(log.lap_times)
    out["goal_time_s"] = float(log.sim_time) if log.stop_reason == "goal" else None
    out.update(bounds)
    out.update(coll)
    out.update(tracking_summary(log.t, derived.e1, speed))
    out["plan_ms"] = percentile_summary_ms(log.cycle_wall)
    out["qp_ms"] = percentile_summary_ms(qp_times_s(log))
    out["mpc_ms"] = out["plan_ms"]  # alias of plan_ms (kept for old readers)
    out["cycle_stages_ms"] = stage_summary(log.infos)
    out["cycle_stages_cpu_ms"] = stage_summary(log.infos, "stages_cpu_ms")
    out["plan_cpu_ms"] = count_summary([sum((i.get("stages_cpu_ms") or {}).values())
                                        for i in log.infos])
    out["solver_iterations"] = count_summary([i.get("iterations", 0) for i in log.infos])
    out["capped_cycles"] = int(sum(bool(i.get("capped", False)) for i in log.infos))
    out["infeasible_cycles"] = log.counters["infeasible_cycles"]
    out["fallback_cycles"] = log.counters["fallback_cycles"]
    out["fallbacks"] = fallback_counts(log.infos)
    out["recovery_cycles"] = strategy_count(log.infos, "recovery_cycles")
    out["collision_brake_cycles"] = strategy_count(log.infos, "collision_brake_cycles")
    out["delay_bound"] = delay_bound_summary(log.cycle_tc, log.cycle_bound)
    out["sim_time_s"] = float(log.sim_time)
    out["wall_time_s"] = float(log.wall_time)
    out["stop_reason"] = log.stop_reason
    out["counters"] = dict(log.counters)
    return out


def _fmt(v: float) -> str:
    return repr(float(v))


def write_trajectory_csv(path: Path, log: SimLog, derived: Derived) -> None:
    """Write trajectory.csv (columns :data:`TRAJECTORY_COLUMNS`, one row per tick)."""
    extra = list(log.plant_signals)
    lines = [",".join((*TRAJECTORY_COLUMNS, *(f"plant_{k}" for k in extra)))]
    has_gap = derived.gaps.shape[1] > 0
    gmin = derived.gaps.min(axis=1) if has_gap else None
    for i in range(len(log.t)):
        st = log.state[i]
        c = int(log.cycle_row[i])
        row = [
            _fmt(log.t[i]), *(_fmt(v) for v in st[:6]), _fmt(log.u_cmd[i, 0]), _fmt(st[6]),
            _fmt(log.u_cmd[i, 1]), _fmt(log.s_center[i]), _fmt(derived.e1[i]),
            _fmt(derived.e2[i]), _fmt(derived.s_ref[i]), _fmt(derived.depth[i]),
            _fmt(gmin[i]) if has_gap else "",
            _fmt(log.cycle_tc[c]) if c >= 0 else "",
            _fmt(log.cycle_bound[c]) if c >= 0 else "",
            *(_fmt(log.plant_signals[k][i]) for k in extra),
        ]
        lines.append(",".join(row))
    atomic_write_text(path, "\n".join(lines) + "\n")


def write_result_json(path: Path, result: dict) -> None:
    """Write result.json (NaN/inf as null, numpy values as Python)."""
    atomic_write_text(path, json.dumps(json_safe(result), indent=2, sort_keys=False) + "\n")


