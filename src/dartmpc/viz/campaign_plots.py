"""Campaign figures: violation rate vs. actuation delay per mode, lap-time distributions."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def plot_campaign(rows: list[dict[str, Any]], summary: list[dict[str, Any]], out: Path) -> list[Path]:
    """Write ``violation_rate.png`` and ``lap_times.png`` into ``out``; return their paths."""
    paths = [out / "violation_rate.png", out / "lap_times.png"]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    series: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for s in summary:
        if s["violation_rate"] is not None:
            series.setdefault((s["controller"], s["compensation"], s["compute_delay"]), []).append(s)
    for (ctrl, comp, cdel), pts in sorted(series.items()):
        pts = sorted(pts, key=lambda p: p["actuation_delay"])
        xs = [p["actuation_delay"] for p in pts]
        ys = [p["violation_rate"] for p in pts]
        lo = [p["violation_rate"] - p["violation_rate_ci95"][0] for p in pts]
        hi = [p["violation_rate_ci95"][1] - p["violation_rate"] for p in pts]
        ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3, label=f"{ctrl} / {comp} / {cdel}")
    ax.set_xlabel("actuation delay $t_a$ (s)")
    ax.set_ylabel("runs with a boundary violation")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    if series:
        ax.legend(fontsize=8)
    ax.set_title("Boundary-violation rate (95 % Wilson CI)")
    fig.tight_layout()
    fig.savefig(paths[0], dpi=120)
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
    fig.savefig(paths[1], dpi=120)
    plt.close(fig)
    return paths
