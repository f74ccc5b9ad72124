"""Figures of the paper report: paths per mode on the track, speeds, computation time vs bound.

Reads each run's ``trajectory.csv`` and ``result.json`` from ``OUT/runs/<run id>/``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def read_trajectory(run_dir: Path) -> dict[str, np.ndarray] | None:
    """Columns of ``trajectory.csv`` as float arrays (empty cells → NaN), or None if absent."""
    path = run_dir / "trajectory.csv"
    if not path.is_file():
        return None
    with path.open() as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = [[float(c) if c not in ("", "nan") else np.nan for c in r] for r in reader]
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    return {name: data[:, i] for i, name in enumerate(header)}


def _label(spec: Any) -> str:
    return f"{spec.controller} / {spec.compensation}"


def plot_experiment(key: str, rows: list[tuple[Any, dict[str, Any]]], out_root: Path) -> list[Path]:
    """Write ``figures/<key>_paths.png`` (+ ``_speed``, ``_delay``); return the written paths."""
    runs = []
    for spec, row in rows:
        run_dir = out_root / "runs" / spec.run_id
        traj = read_trajectory(run_dir) if row.get("status") == "ok" else None
        if traj is not None:
            runs.append((spec, row, traj, run_dir))
    if not runs:
        return []
    fig_dir = out_root / "figures"
    fig_dir.mkdir(exist_ok=True)
    written = [_paths(key, runs, fig_dir / f"{key}_paths.png"),
               _speeds(key, runs, fig_dir / f"{key}_speed.png")]
    delay = _delays(key, runs, fig_dir / f"{key}_delay.png")
    return written + ([delay] if delay else [])


def _track_of(run_dir: Path):
    from dartmpc.errors import DartError
    from dartmpc.track import load_track

    try:
        result = json.loads((run_dir / "result.json").read_text())
        return load_track(result["track"])
    except (OSError, KeyError, ValueError, DartError):  # the figure is useful without them
        return None


def _paths(key: str, runs: list, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7.5, 6))
    track = _track_of(runs[0][3])
    if track is not None:
        left, right = track.boundaries(ds=1.0)
        for b in (left, right):
            ax.plot(b[:, 0], b[:, 1], color="0.3", lw=0.8)
    for spec, row, traj, _ in runs:
        ax.plot(traj["x"], traj["y"], lw=1.2,
                label=f"{_label(spec)}: viol {row.get('boundary_violations')}, "
                      f"coll {row.get('collisions')}")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8, loc="best")
    ax.set_title(f"{key}: paths with and without compensation")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _speeds(key: str, runs: list, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7.5, 3.5))
    for spec, _, traj, _ in runs:
        ax.plot(traj["time"], np.hypot(traj["vx"], traj["vy"]), lw=1.0, label=_label(spec))
    ax.set_xlabel("time (s)")
    ax.set_ylabel("speed (m/s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{key}: speed")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _delays(key: str, runs: list, path: Path) -> Path | None:
    with_bound = [(s, t) for s, _, t, _ in runs if "t_c" in t and "bound" in t]
    if not with_bound:
        return None
    spec, traj = next(((s, t) for s, t in with_bound if s.compensation == "full"), with_bound[0])
    m = np.isfinite(traj["t_c"])
    fig, ax = plt.subplots(figsize=(7.5, 3.5))
    ax.plot(traj["time"][m], 1e3 * traj["t_c"][m], lw=1.0, label="actual computation time")
    ax.plot(traj["time"][m], 1e3 * traj["bound"][m], lw=1.0, label="bound in use")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("ms")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{key}: computation time vs. bound ({_label(spec)})")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
