"""Figures of the identification experiments (matplotlib, Agg backend, PNG/PDF by suffix)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def plot_steering_identification(result: dict[str, Any], path: str | Path) -> Path:
    """Plot the steering step: command, measured delta_a and the fitted first-order response."""
    t = result["t"]
    fig, ax = plt.subplots(figsize=(6, 3.5), constrained_layout=True)
    ax.plot(t, np.degrees(result["delta_cmd"]), "k--", lw=1, label="command $\\delta$")
    ax.plot(t, np.degrees(result["delta_a"]), lw=2, label="measured $\\delta_a$")
    ax.plot(t, np.degrees(result["delta_fit"]), ":", lw=2,
            label=f"fit $K_\\delta$ = {result['K_delta_1ps']:.2f} 1/s")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("steering angle (deg)")
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_pedal_identification(result: dict[str, Any], path: str | Path) -> Path:
    """Plot measured acceleration vs speed per pedal level with the fitted map K_p p - K_f v."""
    p, v, a = result["p"], result["v"], result["a"]
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    levels = np.unique(p)
    colors = plt.cm.coolwarm(np.linspace(0, 1, levels.size))
    vv = np.linspace(v.min(), v.max(), 50)
    for lvl, col in zip(levels, colors):
        sel = p == lvl
        ax.plot(v[sel], a[sel], ".", color=col, ms=4, label=f"p = {lvl:+.2f}")
        ax.plot(vv, result["K_p"] * lvl - result["K_f"] * vv, "-", color=col, lw=1)
    ax.set_xlabel("$v_x$ (m/s)")
    ax.set_ylabel("$a_x$ (m/s$^2$)")
    ax.set_title(f"$K_p$ = {result['K_p']:.2f} m/s$^2$, $K_f$ = {result['K_f']:.3f} 1/s, "
                 f"$R^2$ = {result['r2']:.3f}", fontsize=10)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
