"""Figures of a run with opponents (Agg backend): the scene on the track and a convex region.

- ``scene.png`` (world frame, m): track boundaries, the ego path coloured by speed (m/s), the
  opponents' footprints at a few times (ego footprint at the same times, matching labels),
  collisions (footprint overlap, red crosses) and boundary violations marked; the view is
  zoomed on the part of the track the run covered.
- ``region.png`` (Frenet frame (s, e1) of the controller's reference, m): the convex region of
  the cycle whose ego was closest behind an opponent, with the lane, the footprints and their
  inflated boxes, the planned path and the ego (paper Fig. "iris_fig", via
  :func:`dartmpc.viz.region_plots.plot_region`); only when the controller kept one.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.patches import Polygon

from dartmpc.sim.geometry import box_corners


def _scene(path: Path, log: Any, derived: Any, track: Any, opponents: Sequence[Any],
           ego_size: tuple[float, float], title: str, n_snapshots: int) -> Path:
    fig, ax = plt.subplots(figsize=(10, 7), dpi=110)
    xy = log.state[:, :2]
    pts = [xy] + [np.array([o.pose(float(t))[:2] for t in log.t[::20]]) for o in opponents]
    allp = np.vstack([p for p in pts if len(p)])
    lo, hi = allp.min(0) - 25.0, allp.max(0) + 25.0
    left, right = track.boundaries(1.0)
    for b in (left, right):
        ax.plot(b[:, 0], b[:, 1], color="0.25", lw=0.9)
    speed = np.hypot(log.state[:, 3], log.state[:, 4])
    if len(xy) > 1:
        lc = LineCollection(np.stack([xy[:-1], xy[1:]], axis=1), cmap="viridis", linewidths=2)
        lc.set_array(speed[:-1])
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, label="ego speed (m/s)", shrink=0.8)
    idx = np.linspace(0, len(log.t) - 1, n_snapshots).round().astype(int) if len(log.t) else []
    cmap = plt.get_cmap("plasma")
    for j, i in enumerate(idx):
        t = float(log.t[i])
        col = cmap(j / max(len(idx) - 1, 1))
        ego = box_corners(*(float(v) for v in log.state[i, :3]), *ego_size)
        ax.add_patch(Polygon(np.asarray(ego), closed=True, fc="none", ec=col, lw=1.2))
        for k, opp in enumerate(opponents):
            c = np.asarray(opp.corners(t))
            ax.add_patch(Polygon(c, closed=True, fc=col, ec="k", lw=0.6, alpha=0.7,
                                 label=f"t = {t:.1f} s" if k == 0 else None))
    gaps = derived.gaps
    if gaps.size:
        hit = gaps.min(axis=1) <= 0.0
        if hit.any():
            ax.scatter(xy[hit, 0], xy[hit, 1], s=30, c="red", marker="x", zorder=6,
                       label=f"collision ({int(hit.sum())} ticks)")
    out = derived.depth > 0.0
    if out.any():
        ax.scatter(xy[out, 0], xy[out, 1], s=12, c="magenta", marker=".", zorder=5,
                   label=f"outside the track ({int(out.sum())} ticks)")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{title}\nopponent footprints (filled) and ego (outline) at the same times")
    ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_scenario(out_dir: str | Path, log: Any, derived: Any, track: Any,
                  opponents: Sequence[Any], *, ego_size: tuple[float, float],
                  controller: Any = None, title: str = "", n_snapshots: int = 5) -> list[Path]:
    """Write ``scene.png`` and, when ``controller.obstacles.snapshot`` exists, ``region.png``
    into ``out_dir``; return the paths written. ``ego_size`` = (length, width) (m)."""
    from dartmpc.viz.region_plots import plot_region

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [_scene(out / "scene.png", log, derived, track, opponents, ego_size, title,
                    n_snapshots)]
    snap = getattr(getattr(controller, "obstacles", None), "snapshot", None)
    if snap is not None:
        s0 = float(snap.ego_se[0])
        paths.append(plot_region(
            out / "region.png", snap.region, list(snap.obstacles), snap.lane,
            inflate=snap.inflate, planned_se=snap.planned_se, ego_se=snap.ego_se,
            window=(s0 - snap.window[0], s0 + snap.window[1]),
            title=f"{title}: convex region at t = {snap.t:.2f} s ({snap.region.backend})"))
    return paths
