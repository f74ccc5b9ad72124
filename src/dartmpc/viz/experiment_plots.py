"""Figures of the paper report: paths per mode, speeds, computation time vs bound.

Reads each run's folder ``OUT/runs/<run id>/`` (:func:`dartmpc.sim.replay.load_run`).
Scenarios with opponents are drawn zoomed on the action with the opponents' footprints
(:func:`dartmpc.viz.scene.plot_paths`); each speed trace ends where its run's action ended
(a car that stopped and stood to the time limit ends when it stopped), marked by a dot for a
finished run and a cross for one that did not finish.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from dartmpc.errors import DartError
from dartmpc.sim.replay import RunRecord, load_run
from dartmpc.viz.axes import fit_axis, legend_outside


def _label(spec: Any) -> str:
    return f"{spec.controller} / {spec.compensation}"


def _records(rows: list[tuple[Any, dict[str, Any]]], out_root: Path) -> list[tuple[Any, RunRecord]]:
    runs = []
    for spec, row in rows:
        if row.get("status") != "ok":
            continue
        try:
            runs.append((spec, load_run(out_root / "runs" / spec.run_id)))
        except DartError:  # a row without its folder (e.g. removed by hand): no figure
            continue
    return runs


def plot_experiment(key: str, rows: list[tuple[Any, dict[str, Any]]], out_root: Path) -> list[Path]:
    """Write ``figures/<key>_paths.png`` (+ ``_speed``, ``_delay``); return the written paths."""
    runs = _records(rows, out_root)
    if not runs:
        return []
    fig_dir = out_root / "figures"
    fig_dir.mkdir(exist_ok=True)
    written = [_paths(key, runs, fig_dir / f"{key}_paths.png"),
               speeds([r for _, r in runs], fig_dir / f"{key}_speed.png",
                      title=f"{key}: speed")]
    delay = _delays(key, runs, fig_dir / f"{key}_delay.png")
    return written + ([delay] if delay else [])


def _paths(key: str, runs: list[tuple[Any, RunRecord]], path: Path) -> Path:
    from dartmpc.viz.scene import plot_paths

    return plot_paths([r for _, r in runs], path,
                      title=f"{key}: paths with and without compensation")


def speeds(recs: list[RunRecord], path: Path, *, title: str) -> Path:
    """Write the speed figure of ``recs`` (:func:`draw_speeds`) to ``path``; return it."""
    fig, ax = plt.subplots(figsize=(10, 3.8), layout="constrained")
    draw_speeds(ax, recs)
    legend_outside(ax)
    ax.set_title(f"{title} (● finished, ✕ did not finish)", fontsize=10)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def draw_speeds(ax, recs: list[RunRecord]) -> float:
    """Speed over time of each run, cut at its :meth:`RunRecord.active_end`; the time axis
    ends with the longest of them (returned, s)."""
    t_end = 0.0
    for k, rec in enumerate(recs):
        end = rec.active_end()
        m = rec.t <= end + 1e-9
        speed = np.hypot(rec.traj["vx"], rec.traj["vy"])[m]
        finished = bool(rec.result.get("finished", rec.result.get("completed")))
        why = "" if finished else f" (ended: {rec.result.get('stop_reason', '?')})"
        line, = ax.plot(rec.t[m], speed, lw=1.1, color=f"C{k}", label=rec.label + why)
        if m.any():
            ax.plot(rec.t[m][-1], speed[-1], marker="o" if finished else "X", ms=7,
                    color=line.get_color(), zorder=4)
        t_end = max(t_end, end)
    ax.set_xlim(0.0, max(1.02 * t_end, 1e-3))
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("speed (m/s)")
    ax.grid(alpha=0.3)
    return t_end


def _delays(key: str, runs: list[tuple[Any, RunRecord]], path: Path) -> Path | None:
    with_bound = [(s, r) for s, r in runs if "t_c" in r.traj and "bound" in r.traj]
    if not with_bound:
        return None
    spec, rec = next(((s, r) for s, r in with_bound if s.compensation == "full"), with_bound[0])
    traj = rec.traj
    m = np.isfinite(traj["t_c"])
    fig, ax = plt.subplots(figsize=(10, 3.8), layout="constrained")
    tc, bound = 1e3 * traj["t_c"][m], 1e3 * traj["bound"][m]
    ax.plot(traj["time"][m], tc, ".", ms=3, label="actual computation time")
    ax.step(traj["time"][m], bound, where="post", lw=1.0, label="bound in use")
    miss = tc > bound
    if miss.any():
        ax.plot(traj["time"][m][miss], tc[miss], "x", color="tab:red", ms=4,
                label=f"above the bound ({int(miss.sum())} of {int(m.sum())})")
    ax.set_xlim(0.0, max(float(rec.t[-1]) if len(rec.t) else 0.0, 1e-3))
    fit_axis(ax, [tc], {"bound in use": bound})
    ax.set_xlabel("time (s)")
    ax.set_ylabel("ms")
    ax.grid(alpha=0.3)
    legend_outside(ax)
    ax.set_title(f"{key}: computation time vs. bound ({_label(spec)})", fontsize=10)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path
