"""Figures of one closed-loop run (Agg backend): trajectory, signals over s, delays over time.

Files written into the output folder:
- ``trajectory.png``: track boundaries, racing line, ego path coloured by speed (m/s),
  boundary-violation and collision ticks marked, opponent paths and footprints (solid: at the
  start, dashed: at the end);
- ``signals.png``: e1 w.r.t. the racing line (m), speed vs the racing-line profile (m/s),
  steering commanded vs actual (deg), all over the racing line's arc length s (m);
- ``delay.png``: computation delay t_c per high-level cycle and the controller's bound in use
  (ms) over simulation time (s).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection


def _trajectory(path: Path, log, derived, track, reference, opponents, title: str) -> None:
    fig, ax = plt.subplots(figsize=(9, 8), dpi=110)
    left, right = track.boundaries(1.0)
    for b in (left, right):
        ax.plot(b[:, 0], b[:, 1], color="0.25", lw=0.8)
    sr = np.linspace(0.0, reference.length, 2000)
    rl = np.asarray(reference.position(sr))
    ax.plot(rl[:, 0], rl[:, 1], color="0.6", lw=0.7, ls="--", label="racing line")
    xy = log.state[:, :2]
    speed = np.hypot(log.state[:, 3], log.state[:, 4])
    if len(xy) > 1:
        seg = np.stack([xy[:-1], xy[1:]], axis=1)
        lc = LineCollection(seg, cmap="viridis", linewidths=1.8)
        lc.set_array(speed[:-1])
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, label="speed (m/s)", shrink=0.8)
    out = derived.depth > 0.0
    if out.any():
        ax.scatter(xy[out, 0], xy[out, 1], s=14, color="red", marker="x", zorder=5,
                   label=f"outside ({int(out.sum())} ticks)")
    colours = plt.get_cmap("tab10")
    for j, opp in enumerate(opponents):
        col = colours((j + 1) % 10)
        if len(log.t):
            s = np.array([opp.kinematics(float(t))[0] for t in log.t[::10]])
            oxy = np.asarray(track.to_cartesian(track.wrap(s), np.full_like(s, opp.spec.e)))
            ax.plot(oxy[:, 0], oxy[:, 1], color=col, lw=1.2, label=f"{opp.spec.name} path")
            for t, ls in ((log.t[0], "-"), (log.t[-1], "--")):
                box = np.array(opp.corners(float(t)) + (opp.corners(float(t))[0],))
                ax.plot(box[:, 0], box[:, 1], color=col, lw=1.0, ls=ls)
    hit = (derived.gaps <= 0.0).any(axis=1) if derived.gaps.size else np.zeros(len(xy), bool)
    if hit.any():
        ax.scatter(xy[hit, 0], xy[hit, 1], s=22, color="magenta", marker="*", zorder=6,
                   label=f"collision ({int(hit.sum())} ticks)")
    if len(xy):
        ax.plot(*xy[0], marker="o", color="k", label="start")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _signals(path: Path, log, derived, reference, racing_line_speed, title: str) -> None:
    s = derived.s_ref
    # unwrap s for plotting over more than one lap
    s = s + reference.length * np.concatenate([[0], np.cumsum(np.diff(s) < -0.5 * reference.length)])
    fig, axs = plt.subplots(3, 1, figsize=(11, 8), dpi=110, sharex=True)
    axs[0].plot(s, derived.e1, lw=0.9)
    axs[0].axhline(0.0, color="0.5", lw=0.6)
    axs[0].set_ylabel("e1 to racing line (m)")
    axs[1].plot(s, np.hypot(log.state[:, 3], log.state[:, 4]), lw=0.9, label="actual")
    if racing_line_speed is not None:
        axs[1].plot(s, racing_line_speed(derived.s_ref), lw=0.8, ls="--", label="racing line")
    axs[1].set_ylabel("speed (m/s)")
    axs[1].legend(fontsize=8)
    axs[2].plot(s, np.degrees(log.u_cmd[:, 0]), lw=0.8, label="commanded")
    axs[2].plot(s, np.degrees(log.state[:, 6]), lw=0.9, label="actual")
    axs[2].set_ylabel("steering (deg)")
    axs[2].set_xlabel("s along the racing line (m)")
    axs[2].legend(fontsize=8)
    axs[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _delays(path: Path, log, title: str) -> None:
    fig, ax = plt.subplots(figsize=(11, 4), dpi=110)
    ax.plot(log.cycle_t, log.cycle_tc * 1e3, ".", ms=2.5, label="t_c (actual)")
    ax.step(log.cycle_t, log.cycle_bound * 1e3, where="post", lw=1.0, label="bound in use")
    miss = log.cycle_tc > log.cycle_bound
    ax.set_xlabel("time (s)")
    ax.set_ylabel("computation delay (ms)")
    cov = 1.0 - miss.mean() if len(miss) else float("nan")
    ax.set_title(f"{title} — {len(log.cycle_t)} cycles, coverage {cov:.3f}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_run(out_dir: Path, log, derived, track, reference,
             opponents: Sequence = (), *, title: str = "", racing_line_speed=None) -> list[Path]:
    """Write trajectory.png, signals.png and delay.png into ``out_dir``; return their paths.

    ``racing_line_speed(s)`` (optional) adds the velocity profile to the speed panel.
    """
    out_dir = Path(out_dir)
    paths = [out_dir / "trajectory.png", out_dir / "signals.png", out_dir / "delay.png"]
    _trajectory(paths[0], log, derived, track, reference, opponents, title)
    _signals(paths[1], log, derived, reference, racing_line_speed, title)
    _delays(paths[2], log, title)
    return paths
