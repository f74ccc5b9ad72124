"""Figure: measured computation time vs. the delay bounds of estimators, over cycles.

In the style of the paper's Fig. "fig1_times": x = high-level cycle index, y = time in ms.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

_COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown",
           "tab:pink", "tab:olive", "tab:cyan", "tab:gray")


def plot_delay_bounds(times: np.ndarray, bounds: Mapping[str, np.ndarray], path: str | Path,
                      *, title: str | None = None) -> Path:
    """Draw actual compute times (s) and each method's bound (s); save a PNG at ``path``.

    ``bounds[name][k]`` is the bound returned after observing ``times[k]``; it is drawn at
    cycle k + 1, where it applies. Cycles whose actual time exceeds a bound are marked with
    an ``x`` in that bound's colour. Returns the written path.
    """
    t = np.asarray(times, dtype=float) * 1e3
    k = np.arange(t.size)
    fig, ax = plt.subplots(figsize=(10, 5), dpi=120)
    ax.plot(k, t, color="black", lw=1.0, marker=".", ms=3, label="actual computation time",
            zorder=3)
    for i, (name, b) in enumerate(bounds.items()):
        c = _COLORS[i % len(_COLORS)]
        b_ms = np.asarray(b, dtype=float)[:-1] * 1e3
        ax.step(k[1:], b_ms, where="mid", color=c, lw=1.1, alpha=0.9, label=f"bound: {name}")
        miss = t[1:] > b_ms
        if miss.any():
            ax.plot(k[1:][miss], t[1:][miss], "x", color=c, ms=6, mew=1.5, zorder=4)
    ax.set_xlabel("cycle")
    ax.set_ylabel("time (ms)")
    ax.set_xlim(0, max(1, t.size - 1))
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, ncol=2, framealpha=0.85)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
