"""Figures of a run with opponents (Agg backend): the scene on the track and a convex region.

- ``scene.png`` (world frame, m): zoomed on the action (:mod:`dartmpc.viz.scene`): the road,
  the ego path coloured by speed (m/s), the ego's footprint with its planned path and tube and
  the opponents' footprints at a few key times (the closest approach among them, matching
  colours and time labels), start and direction, collisions and boundary violations marked;
- ``region.png`` (Frenet frame (s, e1) of the controller's reference, m): the convex region of
  the cycle whose ego was closest behind an opponent, with the lane, the footprints and their
  inflated boxes, the planned path and the ego (paper Fig. "iris_fig", via
  :func:`dartmpc.viz.region_plots.plot_region`); only when the controller kept one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dartmpc.sim.replay import RunRecord


def plot_scenario(out_dir: str | Path, rec: RunRecord, *, controller: Any = None,
                  title: str = "") -> list[Path]:
    """Write ``scene.png`` of the run ``rec`` and, when ``controller.solver.obstacles.snapshot``
    exists, ``region.png`` into ``out_dir``; return the paths written."""
    from dartmpc.viz.region_plots import plot_region
    from dartmpc.viz.scene import plot_scene

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [plot_scene(rec, out / "scene.png", title=title)]
    solver = getattr(controller, "solver", controller)   # a delay-aware controller's strategy
    snap = getattr(getattr(solver, "obstacles", None), "snapshot", None)
    if snap is not None:
        s0 = float(snap.ego_se[0])
        paths.append(plot_region(
            out / "region.png", snap.region, list(snap.obstacles), snap.lane,
            inflate=snap.inflate, planned_se=snap.planned_se, ego_se=snap.ego_se,
            window=(s0 - snap.window[0], s0 + snap.window[1]),
            title=f"{title}: convex region at t = {snap.t:.2f} s ({snap.region.backend})"))
    return paths
