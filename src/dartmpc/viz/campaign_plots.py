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
            sk = series_key(r)
            key = "\n".join((f"{sk[0]}/{sk[1]}", *sk[3:], f"ta={r['actuation_delay']:g}"))
            groups.setdefault(key, []).append(float(r["lap_time_s"]))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 * len(groups) + 2), 4.2))
    if groups:
        labels = sorted(groups)
        pos = np.arange(1, len(labels) + 1)
        several = [i for i, k in enumerate(labels) if len(groups[k]) > 1]
        if several:   # a distribution only where there are several laps
            ax.boxplot([groups[labels[i]] for i in several], positions=pos[several])
        for i, k in enumerate(labels):
            if len(groups[k]) == 1:
                ax.plot(pos[i], groups[k][0], "D", mfc="white", color="C0",
                        label="a single lap" if i == min(j for j, kk in enumerate(labels)
                                                         if len(groups[kk]) == 1) else None)
        ax.set_xticks(pos, labels)
        ax.set_xlim(0.4, len(labels) + 0.6)
        ax.tick_params(axis="x", labelsize=7)
        legend_outside(ax)
    else:
        ax.text(0.5, 0.5, "no completed laps", ha="center", va="center", transform=ax.transAxes)
    ax.set_ylabel("lap time (s)")
    ax.set_title("Lap-time distribution of completed laps")
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(paths[1], dpi=120, bbox_inches="tight")
    plt.close(fig)
    return paths


def series_key(s: dict[str, Any]) -> tuple[str, ...]:
    """What a curve of the campaign figures is: controller, compensation, computation delay,
    and — when the campaign sets them — the true steering lag and the controller's assumed
    t_a / K_δ (told the truth, a preset or ``auto`` are different curves, never one)."""
    key = (str(s["controller"]), str(s["compensation"]), str(s["compute_delay"]))
    if s.get("steering_lag") is not None:
        key += (f"K_δ {s['steering_lag']:g}",)
    a, k = s.get("assumed_actuation_delay"), s.get("assumed_steering_lag")
    if a is not None or k is not None:
        key += (f"assumes {'truth' if a is None else a} / {'truth' if k is None else k}",)
    return key


def draw_violation_rates(ax, summary: list[dict[str, Any]]) -> str:
    """The violation-rate panel: rates with intervals (``"rates"``) or, when every setting
    has a single run, one mark per run (``"single"``); ``"empty"`` without a finished run.
    Returns which."""
    series: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for s in summary:
        if s["violation_rate"] is not None:
            series.setdefault(series_key(s), []).append(s)
    if not series:
        ax.text(0.5, 0.5, "no finished runs", ha="center", va="center", transform=ax.transAxes)
        return "empty"
    single = all(p["runs"] - p.get("errors", 0) <= 1 for pts in series.values() for p in pts)
    if single:
        _single_runs(ax, series)
        return "single"
    _rates(ax, series)
    return "rates"


def _rates(ax, series: dict[tuple[str, ...], list[dict[str, Any]]]) -> None:
    """Violation rate per actuation delay; a 95 % Wilson interval only on points with several
    runs (a single run is drawn as a hollow diamond without one). Series are shifted apart
    by a fraction of the delay range so that equal rates do not hide each other."""
    allx = [p["actuation_delay"] for pts in series.values() for p in pts]
    dodge = 0.012 * (max(allx) - min(allx) or 1.0)
    for k, (name, pts) in enumerate(sorted(series.items())):
        pts = sorted(pts, key=lambda p: p["actuation_delay"])
        xs = np.array([p["actuation_delay"] for p in pts], dtype=float)
        xs = xs + dodge * (k - 0.5 * (len(series) - 1))
        ys = np.array([p["violation_rate"] for p in pts], dtype=float)
        multi = np.array([p["runs"] - p.get("errors", 0) > 1 for p in pts])
        label = " / ".join(name)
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


def _single_runs(ax, series: dict[tuple[str, ...], list[dict[str, Any]]]) -> None:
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
