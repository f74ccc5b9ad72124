"""Figures of a racing line: the circuit with the line coloured by speed, and v(s).

World frame x east, y north (m), equal aspect; speeds in m/s. Agg backend (no display).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection

from dartmpc.planning.raceline import RacingLine
from dartmpc.viz.axes import legend_below, start_and_direction


def plot_racing_line(line: RacingLine, path: str | Path, *, dpi: int = 150) -> Path:
    """Write one figure with two panels to ``path``: the track (both boundaries, centre line
    dashed, racing line coloured by speed with a colourbar) and the speed profile over s."""
    track = line.track
    left, right = track.boundaries(ds=1.0)
    span = np.ptp(np.vstack([left, right]), axis=0)
    map_h = 9.0 * float(np.clip(span[1] / max(span[0], 1e-9), 0.35, 1.6))
    fig, (ax_map, ax_v) = plt.subplots(
        2, 1, figsize=(10, map_h + 3.2), gridspec_kw={"height_ratios": [map_h, 3.0]},
        constrained_layout=True,
    )
    for b in (left, right):
        pts = np.vstack([b, b[:1]]) if track.closed else b
        ax_map.plot(pts[:, 0], pts[:, 1], color="k", lw=0.8)
    s_c = np.linspace(0.0, track.length, 2000, endpoint=not track.closed)
    centre = track.position(s_c)
    ax_map.plot(centre[:, 0], centre[:, 1], "--", color="0.6", lw=0.6, label="centre line")
    xy = line.xy
    v = line.vx
    if track.closed:
        xy, v = np.vstack([xy, xy[:1]]), np.r_[v, v[:1]]
    segs = np.stack([xy[:-1], xy[1:]], axis=1)
    lc = LineCollection(segs, cmap="viridis", linewidths=2.0)
    lc.set_array(0.5 * (v[:-1] + v[1:]))
    ax_map.add_collection(lc)
    fig.colorbar(lc, ax=ax_map, label="speed (m/s)", shrink=0.8)
    start_and_direction(ax_map, line.xy, color="r", arrow_m=0.03 * line.length,
                        label="start (s = 0) and direction")
    ax_map.set_aspect("equal")
    ax_map.autoscale_view()
    ax_map.set_xlabel("x (m)")
    ax_map.set_ylabel("y (m)")
    ax_map.set_title(f"{track.name}: racing line, lap time {line.lap_time:.2f} s")
    legend_below(ax_map, ncol=2)
    ax_v.plot(line.s, line.vx, color="C0")
    ax_v.set_xlabel("s along the racing line (m)")
    ax_v.set_ylabel("speed (m/s)")
    ax_v.set_xlim(0.0, line.length)
    ax_v.grid(alpha=0.3)
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
