"""``dartmpc animate``: a run folder replayed as a GIF (Pillow) or MP4 (ffmpeg).

Each frame (world frame, m, north up) shows, left, the whole track with the racing line and
the ego's position; right, a view following the ego (``follow_m`` around it) with the road,
the racing line, the ego's footprint, the plan of the cycle in use (dotted) with the tube
around it (:func:`dartmpc.viz.scene.plan_xy`: planned footprint ± the tube's lateral bound),
the path driven so far and the opponents' footprints; below, the computation time t_c of
every cycle against the bound in use (ms) over the run, a cursor at the frame's time.
Frames are spread evenly over the run up to its :meth:`RunRecord.active_end`, at most
``max_frames`` of them.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib import animation
from matplotlib.patches import Polygon

from dartmpc.errors import ConfigError
from dartmpc.sim.geometry import box_corners
from dartmpc.sim.replay import RunRecord, load_run
from dartmpc.viz.axes import fit_axis
from dartmpc.viz.scene import PLAN, TUBE, cycle_at, draw_road, plan_xy

FORMATS = (".gif", ".mp4")


def check_output(out: str | Path) -> Path:
    """The output path, validated before any work: a known extension, ffmpeg for MP4, a
    writable folder. Raises :class:`ConfigError` naming the problem."""
    p = Path(out)
    ext = p.suffix.lower()
    if ext not in FORMATS:
        raise ConfigError(f"unknown animation format {p.suffix or p.name!r} "
                          f"(use {' or '.join(FORMATS)})")
    if ext == ".mp4" and not animation.FFMpegWriter.isAvailable():
        raise ConfigError("writing .mp4 needs ffmpeg on PATH (not found); write a .gif instead")
    parent = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise ConfigError(f"output {p} is a folder")
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise ConfigError(f"cannot write {p}: folder {parent} does not exist or is not writable")
    return p


def frame_ticks(rec: RunRecord, max_frames: int) -> np.ndarray:
    """Tick indices of the frames: evenly spread in time up to the run's active end."""
    if max_frames < 1:
        raise ConfigError(f"max_frames must be >= 1, got {max_frames}")
    t = rec.t
    end = rec.active_end()
    times = np.linspace(0.0, end, min(max_frames, max(1, int(np.sum(t <= end)))))
    return np.unique(np.clip(np.searchsorted(t, times), 0, len(t) - 1))


class _Replay:
    """The figure and the per-frame update of one run's animation."""

    def __init__(self, rec: RunRecord, follow_m: float, title: str) -> None:
        self.rec = rec
        self.follow = follow_m
        self.xy = np.column_stack([rec.traj["x"], rec.traj["y"]])
        self.speed = np.hypot(rec.traj["vx"], rec.traj["vy"])
        self.fig = plt.figure(figsize=(10, 6.4), layout="constrained")
        gs = self.fig.add_gridspec(2, 2, height_ratios=(3.2, 1.2), width_ratios=(1, 1.35))
        self.ax_map = self.fig.add_subplot(gs[0, 0])
        self.ax_zoom = self.fig.add_subplot(gs[0, 1])
        self.ax_delay = self.fig.add_subplot(gs[1, :])
        self.fig.suptitle(title, fontsize=10)
        self._overview()
        self._zoom()
        self._delays()

    def _overview(self) -> None:
        ax = self.ax_map
        draw_road(ax, self.rec)
        ax.plot(self.xy[:, 0], self.xy[:, 1], color="tab:blue", lw=0.8, alpha=0.5)
        self.dot, = ax.plot([], [], "o", color="tab:red", ms=6, zorder=6)
        self.box, = ax.plot([], [], color="tab:red", lw=1.0, zorder=6)
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title("whole track", fontsize=9)

    def _zoom(self) -> None:
        ax, rec = self.ax_zoom, self.rec
        draw_road(ax, rec)
        self.trail, = ax.plot([], [], color="tab:blue", lw=1.4, alpha=0.8, zorder=3,
                              label="driven")
        self.tube = ax.add_patch(Polygon(np.zeros((3, 2)), closed=True, fc=TUBE, ec="none",
                                         alpha=0.5, zorder=2, label="planned footprint ± tube"))
        self.plan, = ax.plot([], [], ls=":", color=PLAN, lw=1.6, zorder=4,
                             label="planned path")
        self.ego = ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, fc="tab:blue",
                                        ec="k", lw=0.8, zorder=6, label="ego"))
        self.opps = []
        if rec.has_replay:
            for j, name in enumerate(str(n) for n in rec.replay["opp_names"]):
                self.opps.append(ax.add_patch(Polygon(
                    np.zeros((4, 2)), closed=True, fc="tab:orange", ec="k", lw=0.8, zorder=5,
                    label=name if j == 0 else None)))
        self.text = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=8,
                            bbox={"fc": "white", "ec": "0.7", "alpha": 0.9})
        ax.set_aspect("equal")
        ax.set_xticks([])   # the view moves: no tick labels to lay out per frame
        ax.set_yticks([])
        ax.set_title(f"following the ego ({2 * self.follow:.0f} m wide)", fontsize=9)
        handles, labels = ax.get_legend_handles_labels()
        self.ax_map.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.02),
                           ncol=2, fontsize=7, frameon=False)

    def _delays(self) -> None:
        ax, traj = self.ax_delay, self.rec.traj
        m = np.isfinite(traj["t_c"])
        t, tc, bound = self.rec.t[m], 1e3 * traj["t_c"][m], 1e3 * traj["bound"][m]
        ax.plot(t, tc, ".", ms=2.5, color="k", label="computation time t_c")
        ax.step(t, bound, where="post", lw=1.0, color="tab:green", label="bound in use")
        miss = tc > bound
        if miss.any():
            ax.plot(t[miss], tc[miss], "x", ms=4, color="tab:red", label="t_c above the bound")
        ax.set_xlim(0.0, max(self.rec.active_end(), 1e-3))
        fit_axis(ax, [tc], {"bound": bound})
        self.cursor = ax.axvline(0.0, color="tab:red", lw=1.2)
        ax.set_xlabel("time (s)", fontsize=8)
        ax.set_ylabel("ms", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=3, fontsize=7,
                  frameon=False, borderaxespad=0.2)

    def update(self, i: int) -> None:
        """Move the artists to tick ``i``."""
        rec, xy = self.rec, self.xy
        x, y = xy[i]
        t = float(rec.t[i])
        size = rec.replay["ego_size"]
        ego = np.asarray(box_corners(x, y, float(rec.traj["psi"][i]), *size))
        self.ego.set_xy(ego)
        self.dot.set_data([x], [y])
        f = self.follow
        self.box.set_data([x - f, x + f, x + f, x - f, x - f], [y - f, y - f, y + f, y + f, y - f])
        j0 = int(np.searchsorted(rec.t, t - 20.0))
        self.trail.set_data(xy[j0:i + 1, 0], xy[j0:i + 1, 1])
        c = cycle_at(rec, t)
        if c is not None:
            path, tube = plan_xy(rec, c)
            self.plan.set_data(path[:, 0], path[:, 1])
            self.tube.set_xy(tube if tube is not None else np.full((3, 2), np.nan))
        for j, patch in enumerate(self.opps):
            pose = rec.replay["opp_pose"][i, j].astype(float)
            patch.set_xy(np.asarray(box_corners(*pose, *rec.replay["opp_size"][j])))
        self.ax_zoom.set_xlim(x - f, x + f)
        self.ax_zoom.set_ylim(y - 0.75 * f, y + 0.75 * f)
        gap = rec.traj["min_gap_m"][i]
        extra = f", gap {gap:.1f} m" if np.isfinite(gap) else ""
        out = " OUTSIDE" if rec.traj["violation_m"][i] > 0 else ""
        self.text.set_text(f"t = {t:5.1f} s, v = {self.speed[i]:4.1f} m/s{extra}{out}")
        self.cursor.set_xdata([t, t])

    def blit_frame(self, i: int, background: Any) -> np.ndarray:
        """Tick ``i`` drawn over the static ``background`` (the figure without the moving
        parts): the follow view in full, the overview's marker and the delay cursor. Returns
        the RGBA pixels."""
        self.update(i)
        canvas = self.fig.canvas
        canvas.restore_region(background)
        renderer = canvas.get_renderer()
        self.ax_zoom.draw(renderer)
        for artist in (self.dot, self.box):
            self.ax_map.draw_artist(artist)
        self.ax_delay.draw_artist(self.cursor)
        return np.asarray(canvas.buffer_rgba()).copy()

    def background(self) -> Any:
        """Draw the figure once with the moving parts hidden and keep its pixels."""
        moving = (self.dot, self.box, self.cursor)
        for artist in moving:
            artist.set_visible(False)
        self.fig.canvas.draw()
        bg = self.fig.canvas.copy_from_bbox(self.fig.bbox)
        for artist in moving:
            artist.set_visible(True)
        return bg


def animate_run(run_dir: str | Path, out: str | Path, *, max_frames: int = 200,
                fps: float = 10.0, dpi: int = 80, follow_m: float = 35.0,
                progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Write the animation of the run folder ``run_dir`` to ``out`` (``.gif`` or ``.mp4``;
    module docstring). ``progress(frame, n_frames)`` is called per written frame. Returns
    ``{"out": path, "frames": n}``. Raises :class:`ConfigError` on bad input, before work."""
    target = check_output(out)
    rec = load_run(run_dir)
    if not rec.has_replay:
        raise ConfigError(f"{run_dir} has no replay.npz (written by `dartmpc run --out` since "
                          "this version): re-run it to animate it")
    if not len(rec.t):
        raise ConfigError(f"{run_dir} has an empty trajectory")
    ticks = frame_ticks(rec, max_frames)
    scene = _Replay(rec, follow_m, f"{rec.result.get('scenario', '')}: {rec.label}")
    scene.fig.set_dpi(dpi)
    scene.update(int(ticks[0]))
    scene.fig.canvas.draw()              # lay out once, then keep the axes where they are
    scene.fig.set_layout_engine("none")
    try:
        if target.suffix.lower() == ".gif":
            _write_gif(scene, ticks, target, fps, progress)
        else:
            writer = animation.FFMpegWriter(fps=fps)
            with writer.saving(scene.fig, str(target), dpi):
                for k, i in enumerate(ticks):
                    scene.update(int(i))
                    writer.grab_frame()
                    if progress is not None:
                        progress(k + 1, len(ticks))
    finally:
        plt.close(scene.fig)
    return {"out": str(target), "frames": len(ticks)}


def _write_gif(scene: _Replay, ticks: np.ndarray, target: Path, fps: float,
               progress: Callable[[int, int], None] | None) -> None:
    """Blitted frames (only the moving parts redrawn) into a looping GIF (Pillow)."""
    from PIL import Image

    bg = scene.background()
    frames: list[Any] = []
    for k, i in enumerate(ticks):
        rgb = Image.fromarray(scene.blit_frame(int(i), bg), "RGBA").convert("RGB")
        if frames:   # one palette for all: unchanged pixels stay equal, Pillow stores the change
            frames.append(rgb.quantize(palette=frames[0], dither=Image.Dither.NONE))
        else:
            frames.append(rgb.quantize(colors=64, method=Image.Quantize.MEDIANCUT,
                                       dither=Image.Dither.NONE))
        if progress is not None:
            progress(k + 1, len(ticks))
    frames[0].save(target, save_all=True, append_images=frames[1:],
                   duration=round(1000.0 / fps), loop=0, optimize=False)
