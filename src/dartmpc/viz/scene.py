"""Drawing a run's scene from its folder (:class:`dartmpc.sim.replay.RunRecord`), world frame
(x east, y north, m, equal aspect): the road, the racing line, the ego's footprint with its
tube and planned path, the opponents' footprints at the same key times.

The view of a run with opponents is zoomed on *the action*: the ego's path around its
closest approach to an opponent (footprint gap), :data:`HALF_LENGTH_M` before and after.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.patches import Polygon

from dartmpc.sim.geometry import box_corners
from dartmpc.sim.replay import RunRecord
from dartmpc.viz.axes import legend_outside, start_and_direction

HALF_LENGTH_M = 45.0
"""The action: the ego's path from this far (m, along its path) before its closest approach
to an opponent to this far after it."""

ROAD = "#e9e9e9"
TUBE = "#7fb3e6"
PLAN = "#1f5fa8"


def has_opponents(rec: RunRecord) -> bool:
    """True when the run had opponents (and ``replay.npz`` recorded them)."""
    return rec.has_replay and rec.replay["opp_pose"].shape[1] > 0


def action_ticks(rec: RunRecord, half_length: float = HALF_LENGTH_M) -> tuple[int, int]:
    """First and last tick index (inclusive) of the action (module docstring); the whole run
    without opponents."""
    n = len(rec.t)
    c = closest_tick(rec)
    if n == 0 or c is None:
        return 0, max(n - 1, 0)
    d = _path_length(rec)
    near = np.flatnonzero(np.abs(d - d[c]) <= half_length)
    return int(near[0]), int(near[-1])


def closest_tick(rec: RunRecord) -> int | None:
    """Tick of the smallest footprint gap to an opponent, or None without opponents."""
    gap = rec.traj.get("min_gap_m")
    if gap is None or not np.isfinite(gap).any():
        return None
    return int(np.nanargmin(gap))


def _path_length(rec: RunRecord) -> np.ndarray:
    """Distance (m) the ego has driven at each tick."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(rec.traj["x"]),
                                                     np.diff(rec.traj["y"])))])


def key_ticks(rec: RunRecord, n: int = 4) -> list[int]:
    """About ``n`` ticks spread evenly along the ego's path in the action (a car standing
    still gets one), the closest approach among them."""
    i0, i1 = action_ticks(rec)
    d = _path_length(rec)
    marks = np.linspace(d[i0], d[i1], n)
    ticks = {int(min(i1, max(i0, np.searchsorted(d, m)))) for m in marks}
    c = closest_tick(rec)
    if c is not None:
        gap = 0.15 * max(d[i1] - d[i0], 1.0)
        ticks = {t for t in ticks if abs(d[t] - d[c]) > gap} | {c}
    return sorted(ticks)


def _ego_xy(rec: RunRecord) -> np.ndarray:
    return np.column_stack([rec.traj["x"], rec.traj["y"]])


def window(recs: Sequence[RunRecord], pad: float = 6.0, min_span: float = 40.0,
           aspect: float = 1.5) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) (m) around the action of every run in ``recs``: the ego paths and the
    opponents' footprints in it, widened to at least ``min_span`` and towards ``aspect``
    (width / height) so that a straight stretch does not become a thin strip."""
    pts = []
    for rec in recs:
        i0, i1 = action_ticks(rec)
        pts.append(_ego_xy(rec)[i0:i1 + 1])
        if has_opponents(rec):
            pts.append(rec.replay["opp_pose"][i0:i1 + 1, :, :2].reshape(-1, 2).astype(float))
    allp = np.vstack([p for p in pts if len(p)])
    allp = allp[np.isfinite(allp).all(axis=1)]
    lo, hi = allp.min(0) - pad, allp.max(0) + pad
    c, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    half[0] = max(half[0], 0.5 * min_span)
    if half[0] < aspect * half[1]:
        half[0] = aspect * half[1]
    elif half[0] > 2.5 * aspect * half[1]:
        half[1] = half[0] / (2.5 * aspect)
    return c[0] - half[0], c[0] + half[0], c[1] - half[1], c[1] + half[1]


def _figsize(view: tuple[float, float, float, float], width: float = 11.0,
             map_width: float = 7.6) -> tuple[float, float]:
    """Figure size (in) for a map of ``view`` ``map_width`` in wide, with the legend to its
    right and the colour bar and title above and below."""
    x0, x1, y0, y1 = view
    return width, map_width * (y1 - y0) / (x1 - x0) + 1.7


def draw_road(ax, rec: RunRecord, *, racing_line: bool = True) -> None:
    """The road surface (grey), its edges and (dashed) the racing line."""
    left, right = (rec.replay[k].astype(float) for k in ("left", "right"))
    ax.add_patch(Polygon(np.vstack([left, right[::-1]]), closed=True, fc=ROAD, ec="none",
                         zorder=0))
    for b in (left, right):
        pts = np.vstack([b, b[:1]]) if bool(rec.replay["closed"]) else b
        ax.plot(pts[:, 0], pts[:, 1], color="0.3", lw=1.0, zorder=1)
    if racing_line:
        ref = rec.replay["ref_xy"].astype(float)
        ax.plot(ref[:, 0], ref[:, 1], color="0.55", lw=0.8, ls=(0, (6, 4)), zorder=1,
                label="racing line (reference)")


def footprint(ax, x: float, y: float, psi: float, size: Sequence[float], **kw) -> Polygon:
    """Add the ``size`` = (length, width) (m) box at pose (x, y, psi) to ``ax``."""
    patch = Polygon(np.asarray(box_corners(x, y, psi, float(size[0]), float(size[1]))),
                    closed=True, **kw)
    ax.add_patch(patch)
    return patch


def cycle_at(rec: RunRecord, t: float) -> int | None:
    """Index of the last high-level cycle started at or before ``t`` (s) with a plan."""
    if not rec.has_replay or not len(rec.replay["plan_t"]):
        return None
    c = int(np.searchsorted(rec.replay["plan_t"], t + 1e-9)) - 1
    se = rec.replay["plan_se"]
    while c >= 0 and not np.isfinite(se[c, 0, 0]):
        c -= 1
    return c if c >= 0 else None


def plan_xy(rec: RunRecord, c: int) -> tuple[np.ndarray, np.ndarray | None]:
    """World points of cycle ``c``'s planned CoG path (m) and, when the tube size is known,
    the outline of the footprint's tube around it: the planned path ± (half the ego's width +
    the tube's lateral deviation bound), where the controller keeps the car's sides."""
    se = rec.replay["plan_se"][c].astype(float)
    se = se[np.isfinite(se).all(axis=1)]
    path = rec.frenet_to_xy(se[:, 0], se[:, 1])
    h = float(rec.replay["tube_e1"][c]) if c < len(rec.replay["tube_e1"]) else float("nan")
    if not np.isfinite(h) or h < 0:
        return path, None
    half = 0.5 * float(rec.replay["ego_size"][1]) + h
    left = rec.frenet_to_xy(se[:, 0], se[:, 1] + half)
    right = rec.frenet_to_xy(se[:, 0], se[:, 1] - half)
    return path, np.vstack([left, right[::-1]])


def draw_plan(ax, rec: RunRecord, c: int | None, *, label: bool = True, alpha: float = 1.0):
    """The planned path of cycle ``c`` (dotted) and its tube (shaded); artists returned."""
    if c is None:
        return []
    path, tube = plan_xy(rec, c)
    out = []
    if tube is not None:
        out.append(ax.add_patch(Polygon(tube, closed=True, fc=TUBE, ec="none",
                                        alpha=0.45 * alpha, zorder=2,
                                        label="planned footprint ± tube" if label else None)))
    out += ax.plot(path[:, 0], path[:, 1], color=PLAN, lw=1.3, ls=":", alpha=alpha, zorder=4,
                   label="planned path" if label else None)
    return out


def _speed_path(ax, fig, rec: RunRecord, i0: int, i1: int) -> None:
    xy = _ego_xy(rec)[i0:i1 + 1]
    speed = np.hypot(rec.traj["vx"], rec.traj["vy"])[i0:i1 + 1]
    if len(xy) < 2:
        return
    lc = LineCollection(np.stack([xy[:-1], xy[1:]], axis=1), cmap="viridis", linewidths=2.2,
                        zorder=3)
    lc.set_array(speed[:-1])
    ax.add_collection(lc)
    fig.colorbar(lc, ax=ax, label="ego speed (m/s)", orientation="horizontal", shrink=0.6,
                 pad=0.02, aspect=40)


def _mark_events(ax, rec: RunRecord, i0: int = 0, i1: int | None = None) -> None:
    xy = _ego_xy(rec)
    sl = slice(i0, None if i1 is None else i1 + 1)
    viol = rec.traj.get("violation_m")
    if viol is not None:
        out = np.zeros(len(xy), bool)
        out[sl] = viol[sl] > 0.0
        if out.any():
            ax.scatter(xy[out, 0], xy[out, 1], s=10, c="red", marker="x", zorder=6,
                       label=f"footprint outside the track ({int(out.sum())} ticks)")
    gap = rec.traj.get("min_gap_m")
    if gap is not None and np.isfinite(gap).any():
        hit = np.zeros(len(xy), bool)
        hit[sl] = np.nan_to_num(gap[sl], nan=np.inf) <= 0.0
        if hit.any():
            ax.scatter(xy[hit, 0], xy[hit, 1], s=30, c="magenta", marker="*", zorder=6,
                       label=f"collision ({int(hit.sum())} ticks)")


def draw_opponents(ax, rec: RunRecord, ticks: Sequence[int], colours: Sequence) -> None:
    """Each opponent's footprint at ``ticks`` (filled, in the tick's colour); a static one
    once."""
    poses = rec.replay["opp_pose"].astype(float)
    sizes = rec.replay["opp_size"]
    names = [str(n) for n in rec.replay["opp_names"]]
    for j in range(poses.shape[1]):
        static = np.allclose(poses[:, j], poses[0, j])
        for k, (i, col) in enumerate(zip(ticks, colours)):
            if static and k:
                break
            footprint(ax, *poses[i, j], sizes[j], fc="0.35" if static else col, ec="k",
                      lw=0.8, alpha=0.85, zorder=5,
                      label=(f"{names[j]} (static)" if static else
                             f"{names[j]} at the same times") if k == 0 else None)


def plot_scene(rec: RunRecord, path: str | Path, *, title: str = "") -> Path:
    """``scene.png``: the action of one run with opponents (module docstring)."""
    view = window([rec])
    fig, ax = plt.subplots(figsize=_figsize(view), dpi=110, layout="constrained")
    draw_road(ax, rec)
    i0, i1 = action_ticks(rec)
    _speed_path(ax, fig, rec, i0, i1)
    ticks = key_ticks(rec)
    cmap = plt.get_cmap("plasma")
    cols = [cmap(0.1 + 0.75 * k / max(len(ticks) - 1, 1)) for k in range(len(ticks))]
    size = rec.replay["ego_size"]
    closest = closest_tick(rec)
    focus = closest if closest in ticks else ticks[len(ticks) // 2]
    draw_plan(ax, rec, cycle_at(rec, float(rec.t[focus])))
    for i, col in zip(ticks, cols):
        t = float(rec.t[i])
        x, y, psi = (float(rec.traj[c][i]) for c in ("x", "y", "psi"))
        footprint(ax, x, y, psi, size, fc="none", ec=col, lw=2.0, zorder=6,
                  label=f"ego at t = {t:.1f} s")
        ax.annotate(f"{t:.1f} s", (x, y), xytext=(0, 9), textcoords="offset points",
                    ha="center", fontsize=7, color=col, zorder=8,
                    bbox={"fc": "white", "ec": "none", "alpha": 0.7, "pad": 0.5})
    if has_opponents(rec):
        draw_opponents(ax, rec, ticks, cols)
    _mark_events(ax, rec, i0, i1)
    start_and_direction(ax, _ego_xy(rec)[i0:], label="ego entering the view"
                        if i0 else "start")
    x0, x1, y0, y1 = view
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    gap = rec.result.get("min_gap_m")
    sub = f"min gap {gap:.2f} m, " if isinstance(gap, (int, float)) else ""
    ax.set_title(f"{title}\n{sub}{rec.result.get('collisions')} collisions, "
                 f"{rec.result.get('boundary_violations')} boundary violations", fontsize=10)
    legend_outside(ax)
    out = Path(path)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


def plot_paths(recs: Sequence[RunRecord], path: str | Path, *, title: str) -> Path:
    """Several runs of one scenario on one map (one colour per run): zoomed on the action
    when they had opponents (each run's footprint at its closest approach, the opponents at
    the key times of the first run), else the whole circuit. Legend outside."""
    zoom = any(has_opponents(r) for r in recs)
    view = window(recs) if zoom else None
    fig, ax = plt.subplots(figsize=_figsize(view) if zoom else (11, 7.5), dpi=110,
                           layout="constrained")
    base = next((r for r in reversed(recs) if r.has_replay), None)   # e.g. the compensated
    if base is not None:
        draw_road(ax, base)
    colours = plt.get_cmap("tab10")
    for k, rec in enumerate(recs):
        col = colours(k)
        i0, i1 = action_ticks(rec) if zoom else (0, len(rec.t) - 1)
        xy = _ego_xy(rec)[i0:i1 + 1]
        res = rec.result
        gap = res.get("min_gap_m")
        extra = f", min gap {gap:.2f} m" if zoom and isinstance(gap, (int, float)) else ""
        coll = f", {res.get('collisions')} coll." if has_opponents(rec) else ""
        line, = ax.plot(xy[:, 0], xy[:, 1], color=col, lw=1.6, zorder=3,
                label=f"{rec.label}: {res.get('boundary_violations')} viol.{coll}{extra}")
        if len(xy) and not zoom:
            ax.plot(*xy[-1], marker="s", ms=5, color=col, zorder=6)
        c = closest_tick(rec) if zoom else None
        if c is not None and rec.has_replay:
            pose = [float(rec.traj[n][c]) for n in ("x", "y", "psi")]
            footprint(ax, *pose, rec.replay["ego_size"], fc="none", ec=col, lw=1.8, zorder=6)
            line.set_label(f"{line.get_label()} at t = {rec.t[c]:.1f} s")
            for j in range(rec.replay["opp_pose"].shape[1]):   # the opponent at that time
                footprint(ax, *rec.replay["opp_pose"][c, j].astype(float),
                          rec.replay["opp_size"][j], fc=col, ec="k", lw=0.6, alpha=0.45,
                          hatch="///", zorder=5.5)
    if base is not None and zoom:
        c = closest_tick(base)
        if c is not None:   # the compensated run's plan and tube at its closest approach
            draw_plan(ax, base, cycle_at(base, float(base.t[c])))
        ticks = key_ticks(base)
        grey = [plt.get_cmap("Greys")(0.35 + 0.5 * k / max(len(ticks) - 1, 1))
                for k in range(len(ticks))]
        draw_opponents(ax, base, ticks, grey)
        poses = base.replay["opp_pose"].astype(float)
        for j in range(poses.shape[1]):
            if np.allclose(poses[:, j], poses[0, j]):
                continue   # a static obstacle: no times
            last = None
            for i in ticks:
                x, y, _ = poses[i, j]
                if last is not None and np.hypot(x - last[0], y - last[1]) < 6.0:
                    continue   # (nearly) standing: one label
                last = (x, y)
                ax.annotate(f"{base.t[i]:.1f} s", (x, y), xytext=(0, -12),
                            textcoords="offset points", ha="center", fontsize=7, zorder=8)
    if recs:
        first = recs[0]
        i0 = action_ticks(first)[0] if zoom else 0
        xy0 = _ego_xy(first)
        span = float(np.ptp(xy0, axis=0).max()) if len(xy0) else 0.0
        start_and_direction(ax, xy0[i0:], label="start" if not i0 else
                            "ego entering the view", arrow_m=max(8.0, 0.05 * span))
    if view is not None:
        x0, x1, y0, y1 = view
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
    else:
        ax.autoscale_view()
    ax.set_aspect("equal")
    if not zoom and base is not None:
        _inset_of_ends(ax, recs, base)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title + ("\nego footprint at its closest approach (outline) with the opponent "
                          "then (hatched, same colour); grey: opponent at the times shown"
                          if zoom else "\n■ = where the run ended"),
                 fontsize=10)
    legend_outside(ax)
    out = Path(path)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


#: how much of a run's path before its end (m) the inset of :func:`_inset_of_ends` shows
END_PATH_M = 60.0


def _inset_of_ends(ax, recs: Sequence[RunRecord], base: RunRecord) -> None:
    """An inset (right of the map, under the legend) zoomed on where the runs that did not
    finish ended: their last :data:`END_PATH_M` m, the footprint at the end, the footprint
    outside the track marked, the last plan and its tube; the zoomed area outlined on the map.
    Nothing when every run finished."""
    ends = [(k, r) for k, r in enumerate(recs)
            if len(r.t) and not r.result.get("finished", r.result.get("completed", True))]
    if not ends:
        return
    colours = plt.get_cmap("tab10")
    pts = []
    for _, r in ends:
        d = _path_length(r)
        pts.append(_ego_xy(r)[d >= d[-1] - END_PATH_M])
    allp = np.vstack(pts)
    c = 0.5 * (allp.min(0) + allp.max(0))
    half = max(0.5 * float(np.ptp(allp, axis=0).max()) + 8.0, 20.0)
    ins = ax.inset_axes([1.04, 0.0, 0.5, 0.5])
    draw_road(ins, base, racing_line=True)
    for (k, r), seg in zip(ends, pts):
        col = colours(k)
        ins.plot(seg[:, 0], seg[:, 1], color=col, lw=1.6, zorder=3)
        x, y, psi = (float(r.traj[n][-1]) for n in ("x", "y", "psi"))
        if r.has_replay:
            footprint(ins, x, y, psi, r.replay["ego_size"], fc="none", ec=col, lw=1.8,
                      zorder=6)
            draw_plan(ins, r, cycle_at(r, float(r.t[-1])), label=False, alpha=0.8)
        viol = r.traj.get("violation_m")
        if viol is not None:
            xy = _ego_xy(r)
            out = viol > 0.0
            ins.scatter(xy[out, 0], xy[out, 1], s=8, c="red", marker="x", zorder=6)
    ins.set_xlim(c[0] - half, c[0] + half)
    ins.set_ylim(c[1] - half, c[1] + half)
    ins.set_aspect("equal")
    ins.tick_params(labelsize=7)
    ins.set_title("where the unfinished runs ended (footprint at the end, last plan and "
                  "tube; x: footprint outside the track)", fontsize=7, wrap=True)
    ax.indicate_inset_zoom(ins, edgecolor="0.3")
