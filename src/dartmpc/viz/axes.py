"""Axis choices shared by the figures: a log or clipped axis when one series would squash
the rest, legends outside the data, time axes cut at the run's end, direction and start markers."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

SQUASH_RATIO = 2.5
"""A series whose median lies this many times above the 99th percentile of the data that
matters is drawn off scale (the axis is clipped below it) instead of squashing that data."""

LOG_SPAN = 30.0
"""Data whose 99.9th percentile exceeds its 5th this many times gets a log axis."""


def _positive(v) -> np.ndarray:
    v = np.asarray(v, dtype=float).ravel()
    return v[np.isfinite(v) & (v > 0)]


def fit_axis(ax, main: Iterable, others: Mapping[str, np.ndarray] | None = None, *,
             ratio: float = SQUASH_RATIO, log_span: float = LOG_SPAN) -> dict[str, Any]:
    """Choose ``ax``'s y axis for the series ``main`` (what the figure is about) and
    ``others`` (label → values, e.g. bounds): a log scale when ``main`` spans more than
    ``log_span``; otherwise a linear axis clipped just above every series but those whose
    median exceeds ``ratio`` times ``main``'s 99th percentile, which are named at the top
    edge as off scale. Returns ``{"scale": "log"|"linear", "off_scale": [labels],
    "ylim": (lo, hi)}``; call after drawing."""
    data = [_positive(v) for v in main]
    data = np.concatenate(data) if data else np.empty(0)
    others = dict(others or {})
    info: dict[str, Any] = {"scale": "linear", "off_scale": [], "ylim": ax.get_ylim()}
    if not data.size:
        return info
    p99 = float(np.percentile(data, 99))
    if float(np.percentile(data, 99.9)) > log_span * float(np.percentile(data, 5)):
        ax.set_yscale("log")
        info["scale"] = "log"
        info["ylim"] = ax.get_ylim()
        return info
    kept = [data]
    for label, v in others.items():
        pv = _positive(v)
        if pv.size and float(np.median(pv)) > ratio * p99:
            info["off_scale"].append(label)
        elif pv.size:
            kept.append(pv)
    if info["off_scale"]:
        allv = np.concatenate(kept)
        lo, hi = float(allv.min()), float(np.percentile(allv, 99.9))
        span = hi - lo
        ax.set_ylim(max(0.0, lo - 0.08 * span), hi + 0.15 * span)
        names = ", ".join(info["off_scale"])
        ax.text(0.995, 0.985, f"off scale above: {names}", transform=ax.transAxes,
                ha="right", va="top", fontsize=8, color="0.25",
                bbox={"fc": "white", "ec": "0.7", "alpha": 0.9, "pad": 2})
    info["ylim"] = ax.get_ylim()
    return info


def legend_outside(ax, **kw) -> None:
    """A legend to the right of the axes (never over the data)."""
    handles, _ = ax.get_legend_handles_labels()
    if handles:
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
                  fontsize=kw.pop("fontsize", 8), frameon=False, **kw)


def legend_below(ax, ncol: int = 3, **kw) -> None:
    """A legend under the axes (for wide figures)."""
    handles, _ = ax.get_legend_handles_labels()
    if handles:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), borderaxespad=0.0,
                  ncol=ncol, fontsize=kw.pop("fontsize", 8), frameon=False, **kw)


def start_and_direction(ax, xy: np.ndarray, *, color: str = "k", arrow_m: float = 8.0,
                        label: str = "start") -> None:
    """Mark the first point of the path ``xy`` (n, 2) (m) and an arrow in its direction of
    travel, about ``arrow_m`` m long."""
    xy = np.asarray(xy, dtype=float)
    if not len(xy):
        return
    ax.plot(*xy[0], marker="o", ms=6, mfc="white", mec=color, mew=1.5, ls="none",
            label=label, zorder=7)
    step = np.cumsum(np.r_[0.0, np.hypot(*np.diff(xy, axis=0).T)])
    j = int(np.searchsorted(step, arrow_m))
    if 0 < j < len(xy):
        ax.annotate("", xy=xy[j], xytext=xy[0], zorder=7,
                    arrowprops={"arrowstyle": "-|>", "color": color, "lw": 1.5})


def end_of(t: np.ndarray, end: float) -> np.ndarray:
    """Mask of the samples of ``t`` up to ``end`` (s)."""
    return np.asarray(t) <= end + 1e-9
