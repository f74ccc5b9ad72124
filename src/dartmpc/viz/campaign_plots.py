"""Campaign figures: violation rate vs. actuation delay per mode (error bars only on points
with several runs), lap-time distributions."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from dartmpc.viz.axes import legend_outside


def plot_campaign(rows: list[dict[str, Any]], summary: list[dict[str, Any]], out: Path) -> list[Path]:
    """Write ``violation_rate.png`` and ``lap_times.png`` into ``out``; return their paths."""
    paths = [out / "violation_rate.png", out / "lap_times.png"]
    fig, ax = plt.subplots(figsize=(9, 4.2), layout="constrained")
    draw_violation_rates(ax, summary)
    fig.savefig(paths[0], dpi=120, bbox_inches="tight")
    plt.close(fig)

    groups: dict[str, list[float]] = {}
    for r in rows:
        if r.get("status") == "ok" and r.get("lap_time_s") is not None:
            key = f"{r['controller']}/{r['compensation']}\nta={r['actuation_delay']:g}"
            groups.setdefault(key, []).append(float(r["lap_time_s"]))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 * len(groups) + 2), 4.2))
    if groups:
        labels = sorted(groups)
        ax.boxplot([groups[k] for k in labels], tick_labels=labels)
        ax.tick_params(axis="x", labelsize=7)
    else:
        ax.text(0.5, 0.5, "no completed laps", ha="center", va="center", transform=ax.transAxes)
    ax.set_ylabel("lap time (s)")
    ax.set_title("Lap-time distribution of completed laps")
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(paths[1], dpi=120, bbox_inches="tight")
    plt.close(fig)
    return paths


def draw_violation_rates(ax, summary: list[dict[str, Any]]) -> str:
    """The violation-rate panel: rates with intervals (``"rates"``) or, when every setting
    has a single run, one mark per run (``"single"``); ``"empty"`` without a finished run.
    Returns which."""
    series: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for s in summary:
        if s["violation_rate"] is not None:
            series.setdefault((s["controller"], s["compensation"], s["compute_delay"]), []).append(s)
    if not series:
        ax.text(0.5, 0.5, "no finished runs", ha="center", va="center", transform=ax.transAxes)
        return "empty"
    single = all(p["runs"] - p.get("errors", 0) <= 1 for pts in series.values() for p in pts)
    if single:
        _single_runs(ax, series)
        return "single"
    _rates(ax, series)
    return "rates"


def _rates(ax, series: dict[tuple[str, str, str], list[dict[str, Any]]]) -> None:
    """Violation rate per actuation delay; a 95 % Wilson interval only on points with several
    runs (a single run is drawn as a hollow diamond without one). Series are shifted apart
    by a fraction of the delay range so that equal rates do not hide each other."""
    allx = [p["actuation_delay"] for pts in series.values() for p in pts]
    dodge = 0.012 * (max(allx) - min(allx) or 1.0)
    for k, ((ctrl, comp, cdel), pts) in enumerate(sorted(series.items())):
        pts = sorted(pts, key=lambda p: p["actuation_delay"])
        xs = np.array([p["actuation_delay"] for p in pts], dtype=float)
        xs = xs + dodge * (k - 0.5 * (len(series) - 1))
        ys = np.array([p["violation_rate"] for p in pts], dtype=float)
        multi = np.array([p["runs"] - p.get("errors", 0) > 1 for p in pts])
        label = f"{ctrl} / {comp} / {cdel}"
        ax.plot(xs, ys, color=f"C{k}", lw=1.0, alpha=0.6)
        if multi.any():
            lo = ys - np.array([p["violation_rate_ci95"][0] for p in pts])
            hi = np.array([p["violation_rate_ci95"][1] for p in pts]) - ys
            ax.errorbar(xs[multi], ys[multi], yerr=[lo[multi], hi[multi]], fmt="o",
                        color=f"C{k}", capsize=3, label=label)
        if (~multi).any():
            ax.plot(xs[~multi], ys[~multi], "D", mfc="white", color=f"C{k}",
                    label=None if multi.any() else label)
    ax.set_xlabel("actuation delay $t_a$ (s)")
    ax.set_ylabel("runs with a boundary violation")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    legend_outside(ax)
    ax.set_title("Boundary-violation rate (bars: 95 % Wilson interval; ◇ = a single run)",
                 fontsize=10)


def _single_runs(ax, series: dict[tuple[str, str, str], list[dict[str, Any]]]) -> None:
    """One run per point: a rate would jump between 0 and 1 like a square wave, so each run
    is a mark on its series' row instead: a red cross with a boundary violation, a green dot
    without."""
    names = sorted(series)
    for k, key in enumerate(names):
        for p in series[key]:
            bad = (p["violation_rate"] or 0) > 0
            ax.plot(p["actuation_delay"], k, "X" if bad else "o", ms=9,
                    color="tab:red" if bad else "tab:green")
    ax.set_yticks(range(len(names)), [" / ".join(n) for n in names], fontsize=8)
    ax.set_ylim(-0.6, len(names) - 0.4)
    ax.set_xlabel("actuation delay $t_a$ (s)")
    ax.grid(alpha=0.3, axis="x")
    ax.plot([], [], "X", color="tab:red", label="boundary violation")
    ax.plot([], [], "o", color="tab:green", label="no violation")
    legend_outside(ax)
    ax.set_title("One run per setting: which settings violate the boundary", fontsize=10)
