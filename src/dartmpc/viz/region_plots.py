"""The (s, e1) plane of a convex free region, like the paper's Fig. "iris_fig".

Axes: s arc length (m) horizontally, e1 lateral offset (m, + left) vertically.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon, Rectangle
from numpy.typing import ArrayLike

from dartmpc.planning.region import Box, ConvexRegion, LaneBounds
from dartmpc.viz.axes import legend_outside

_REGION_COLOURS = {"iris": "#f2c200", "halfplane": "#3a8fd9"}


def plot_region(
    path: str | Path,
    regions: ConvexRegion | Sequence[ConvexRegion],
    obstacles: Sequence[Box],
    lane: LaneBounds,
    *,
    inflate: tuple[float, float] = (0.0, 0.0),
    planned_se: ArrayLike | None = None,
    ego_se: ArrayLike | None = None,
    window: tuple[float, float] | None = None,
    title: str = "Convex free region in the Frenet frame",
) -> Path:
    """Draw lane bounds (raw and pulled in by the inflation), opponents' footprints and their
    inflated boxes, one or more regions (coloured by backend), their seeds, the ego and the
    planned path; write a PNG to ``path`` and return it."""
    regs = [regions] if isinstance(regions, ConvexRegion) else list(regions)
    fig, ax = plt.subplots(figsize=(10, 4.2), layout="constrained")
    ax.plot(lane.s, lane.left, "k-", lw=1.5, label="lane bounds")
    ax.plot(lane.s, lane.right, "k-", lw=1.5)
    if inflate[1] > 0:
        ax.plot(lane.s, lane.left - inflate[1], "k:", lw=1, label="bounds − ego half width")
        ax.plot(lane.s, lane.right + inflate[1], "k:", lw=1)
    for i, box in enumerate(obstacles):
        ax.add_patch(Rectangle((box.s_min, box.e_min), box.s_max - box.s_min,
                               box.e_max - box.e_min, color="#c0392b", alpha=0.85,
                               label="opponent" if i == 0 else None))
        g = box.inflated(*inflate)
        ax.add_patch(Rectangle((g.s_min, g.e_min), g.s_max - g.s_min, g.e_max - g.e_min,
                               fill=False, ec="#c0392b", ls="--",
                               label="inflated obstacle" if i == 0 else None))
    for reg in regs:
        colour = _REGION_COLOURS.get(reg.backend, "#2ca02c")
        V = reg.vertices()
        ax.add_patch(Polygon(V, closed=True, fc=colour, ec=colour, alpha=0.35, lw=2,
                             label=f"region ({reg.backend}, {len(reg.b)} rows, "
                                   f"{reg.area:.0f} m²)"))
        ax.plot(*reg.seed, "o", color=colour, mec="k", ms=7)
    if planned_se is not None:
        P = np.asarray(planned_se, float)
        ax.plot(P[:, 0], P[:, 1], "g-", lw=2, label="planned path")
    if ego_se is not None:
        ax.plot(*np.asarray(ego_se, float), "k^", ms=9, label="ego")
    if window is not None:
        ax.set_xlim(*window)
    ax.set_ylim(float(np.min(lane.right)) - 0.5, float(np.max(lane.left)) + 0.5)
    ax.set_xlabel("s (m)")
    ax.set_ylabel("e1 (m, + left)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    legend_outside(ax)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out
