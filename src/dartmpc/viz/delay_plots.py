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
    an ``x`` in that bound's colour. A bound far above the times (e.g. the 200 ms fixed
    bound) is named as off scale instead of squashing them (:func:`dartmpc.viz.axes.fit_axis`);
    the legend sits under the axes. Returns the written path.
    """
    from dartmpc.viz.axes import fit_axis, legend_below

    t = np.asarray(times, dtype=float) * 1e3
    k = np.arange(t.size)
    fig, ax = plt.subplots(figsize=(10, 5.4), dpi=120, layout="constrained")
    drawn: dict[str, np.ndarray] = {}
    lines = []
    ax.plot(k, t, color="black", lw=1.0, marker=".", ms=3, label="actual computation time",
            zorder=3)
    for i, (name, b) in enumerate(bounds.items()):
        c = _COLORS[i % len(_COLORS)]
        b_ms = np.asarray(b, dtype=float)[:-1] * 1e3
        drawn[f"{name} ({np.median(b_ms):.0f} ms)"] = b_ms
        lines.append(ax.step(k[1:], b_ms, where="mid", color=c, lw=1.1, alpha=0.9,
                             label=f"bound: {name}")[0])
        miss = t[1:] > b_ms
        if miss.any():
            ax.plot(k[1:][miss], t[1:][miss], "x", color=c, ms=6, mew=1.5, zorder=4)
    ax.set_xlabel("cycle")
    ax.set_ylabel("time (ms)")
    ax.set_xlim(0, max(1, t.size - 1))
    ax.grid(alpha=0.3)
    off = fit_axis(ax, [t], drawn)["off_scale"]
    for line, label in zip(lines, drawn):
        if label in off:
            line.set_label(f"{line.get_label()}: {label.split('(')[-1][:-1]}, off scale")
    legend_below(ax, ncol=4)
    if title:
        ax.set_title(f"{title}: computation time and delay bounds (x = a miss)")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out
