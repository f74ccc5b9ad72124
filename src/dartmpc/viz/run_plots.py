"""Figures of one closed-loop run, drawn from its folder (a
:class:`dartmpc.sim.replay.RunRecord`; Agg backend), so they can be redrawn without the run.

Files written into the run folder:
- ``trajectory.png``: the whole circuit (an open road: the stretch the run covered), racing
  line, ego path coloured by speed (m/s), start and direction, where a failed run ended,
  boundary-violation and collision ticks, opponents' paths and footprints (at the start,
  filled; at the end, faded); legend outside the map;
- ``signals.png``: e1 w.r.t. the racing line (m), speed vs the racing-line profile (m/s),
  steering commanded vs actual (deg), all over the racing line's arc length s (m);
- ``delay.png``: computation delay t_c per high-level cycle and the controller's bound in use
  (ms) over simulation time (s), to the run's end; a bound far above the delays is named off
  scale rather than squashing them (:func:`dartmpc.viz.axes.fit_axis`).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection

from dartmpc.sim.geometry import box_corners
from dartmpc.sim.replay import RunRecord
from dartmpc.viz.axes import fit_axis, legend_outside, start_and_direction


def _view(rec: RunRecord, pad: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left and upper-right corner (m) of the map: the whole circuit, or on an open
    road the stretch the run covered."""
    xy = np.column_stack([rec.traj["x"], rec.traj["y"]])
    closed = bool(rec.replay["closed"])
    pts = np.vstack([rec.replay["left"], rec.replay["right"]]) if closed or not len(xy) else xy
    return pts.min(0) - pad, pts.max(0) + pad


def plot_trajectory(rec: RunRecord, path: Path, title: str) -> Path:
    """``trajectory.png`` (module docstring)."""
    from dartmpc.viz.scene import draw_road, has_opponents

    xy = np.column_stack([rec.traj["x"], rec.traj["y"]])
    lo, hi = _view(rec)
    span = np.maximum(hi - lo, 1.0)
    fig, ax = plt.subplots(figsize=(11, float(np.clip(8.5 * span[1] / span[0], 3.0, 8.0)) + 1.6),
                           dpi=110, layout="constrained")
    draw_road(ax, rec)
    speed = np.hypot(rec.traj["vx"], rec.traj["vy"])
    if len(xy) > 1:
        lc = LineCollection(np.stack([xy[:-1], xy[1:]], axis=1), cmap="viridis",
                            linewidths=1.8, zorder=3)
        lc.set_array(speed[:-1])
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, label="speed (m/s)", orientation="horizontal", shrink=0.5,
                     aspect=40)
    out = rec.traj["violation_m"] > 0.0
    if out.any():
        ax.scatter(xy[out, 0], xy[out, 1], s=6, color="red", marker="x", lw=0.8, zorder=5,
                   label=f"footprint outside the track ({int(out.sum())} ticks)")
    if has_opponents(rec):
        poses = rec.replay["opp_pose"].astype(float)
        colours = plt.get_cmap("tab10")
        for j, name in enumerate(str(n) for n in rec.replay["opp_names"]):
            col = colours((j + 1) % 10)
            moving = np.ptp(poses[:, j, :2], axis=0).max() > 0.1
            if moving:
                ax.plot(poses[:, j, 0], poses[:, j, 1], color=col, lw=1.2, label=f"{name} path")
            for k, i in enumerate((0, -1)[:1 + moving]):
                box = np.asarray(box_corners(*poses[i, j], *rec.replay["opp_size"][j]))
                ax.fill(box[:, 0], box[:, 1], fc=col, ec="k", lw=0.8, zorder=4,
                        alpha=0.85 if k == 0 else 0.4,
                        label=f"{name} at {'the start' if k == 0 else 'the end'}")
    gap = rec.traj["min_gap_m"]
    hit = np.nan_to_num(gap, nan=np.inf) <= 0.0
    if hit.any():
        ax.scatter(xy[hit, 0], xy[hit, 1], s=22, color="magenta", marker="*", zorder=6,
                   label=f"collision ({int(hit.sum())} ticks)")
    start_and_direction(ax, xy, arrow_m=min(40.0, 0.05 * float(span.max())))
    stop = rec.result.get("stop_reason")
    if len(xy) > 1 and stop != "completed":
        ax.plot(*xy[-1], marker="s", color="k", ls="none", zorder=7, label=f"end ({stop})")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    legend_outside(ax)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_signals(rec: RunRecord, path: Path, title: str) -> Path:
    """``signals.png`` (module docstring)."""
    length = float(rec.replay["ref_s"][-1])
    s_ref = rec.traj["s_ref"]
    # unwrap s for plotting over more than one lap
    s = s_ref + length * np.concatenate([[0], np.cumsum(np.diff(s_ref) < -0.5 * length)])
    fig, axs = plt.subplots(3, 1, figsize=(11, 8), dpi=110, sharex=True, layout="constrained")
    axs[0].plot(s, rec.traj["e1"], lw=0.9)
    axs[0].axhline(0.0, color="0.5", lw=0.6)
    axs[0].set_ylabel("e1 to racing line (m)")
    axs[1].plot(s, np.hypot(rec.traj["vx"], rec.traj["vy"]), lw=0.9, label="actual")
    if "ref_v" in rec.replay:
        v_ref = np.interp(s_ref, rec.replay["ref_s"], rec.replay["ref_v"])
        axs[1].plot(s, v_ref, lw=0.8, ls="--", label="racing line")
    axs[1].set_ylabel("speed (m/s)")
    axs[2].plot(s, np.degrees(rec.traj["delta_cmd"]), lw=0.8, label="commanded")
    axs[2].plot(s, np.degrees(rec.traj["delta_actual"]), lw=0.9, label="actual")
    axs[2].set_ylabel("steering (deg)")
    axs[2].set_xlabel("s along the racing line (m)")
    for ax in axs[1:]:
        legend_outside(ax)
    if len(s):
        axs[2].set_xlim(float(s.min()), float(s.max()))
    axs[0].set_title(title)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_delays(rec: RunRecord, path: Path, title: str) -> Path:
    """``delay.png`` (module docstring)."""
    fig, ax = plt.subplots(figsize=(11, 4), dpi=110, layout="constrained")
    m = np.isfinite(rec.traj["t_c"])
    t, tc, bound = rec.t[m], 1e3 * rec.traj["t_c"][m], 1e3 * rec.traj["bound"][m]
    ax.plot(t, tc, ".", ms=2.5, label="t_c (actual)")
    ax.step(t, bound, where="post", lw=1.0, label="bound in use")
    miss = tc > bound
    if miss.any():
        ax.plot(t[miss], tc[miss], "x", color="tab:red", ms=4,
                label=f"t_c above the bound ({int(miss.sum())})")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("computation delay (ms)")
    ax.set_xlim(0.0, max(float(rec.t[-1]) if len(rec.t) else 0.0, 1e-3))
    fit_axis(ax, [tc], {"bound in use": bound})
    cov = (rec.result.get("delay_bound") or {}).get("coverage")
    cov_txt = f", coverage {cov:.3f}" if isinstance(cov, (int, float)) else ""
    n = (rec.result.get("counters") or {}).get("cycles", int(m.sum()))
    ax.set_title(f"{title} — {n} cycles{cov_txt}")
    legend_outside(ax)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_run(out_dir: str | Path, rec: RunRecord, *, title: str = "") -> list[Path]:
    """Write trajectory.png, signals.png and delay.png of ``rec`` into ``out_dir``; return
    their paths."""
    out = Path(out_dir)
    return [plot_trajectory(rec, out / "trajectory.png", title),
            plot_signals(rec, out / "signals.png", title),
            plot_delays(rec, out / "delay.png", title)]
