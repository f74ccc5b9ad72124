"""A run's online actuation estimates against the plant's truth: trace, score, CSV, plot.

The controller reports its estimate in each plan's ``info["actuation"]``
(:meth:`~dartmpc.control.compensation.ActuationTracker.apply_estimate`); the
truth (the simulator's t_a at each cycle start, the plant's K_delta) is only read here, after
the run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dartmpc.actuation import score_actuation

_COLUMNS = ("time", "status", "t_a_s", "t_a_bound_s", "t_a_used_s", "K_delta_1ps",
            "K_delta_low_1ps", "K_delta_used_1ps", "true_t_a_s", "true_K_delta_1ps",
            "t_a_limits_s")


def actuation_trace(log: Any, config: Any, true_K_delta: float) -> dict[str, np.ndarray] | None:
    """Per-cycle arrays (columns of ``actuation.csv``) or None when the controller did not
    estimate. ``config``: the run's SimConfig (its ``actuation_delay_at``)."""
    rows = [(i, info["actuation"]) for i, info in enumerate(log.infos)
            if isinstance(info, dict) and "actuation" in info]
    if not rows:
        return None
    idx = np.array([i for i, _ in rows])
    t = np.asarray(log.cycle_t)[idx]
    out: dict[str, np.ndarray] = {"time": t,
                                  "status": np.array([a["status"] for _, a in rows], dtype=object)}
    for key in ("t_a_s", "t_a_bound_s", "t_a_used_s", "t_a_limits_s", "K_delta_1ps",
                "K_delta_low_1ps", "K_delta_used_1ps"):
        out[key] = np.array([float(a[key]) for _, a in rows])
    out["true_t_a_s"] = np.array([config.actuation_delay_at(float(x)) for x in t])
    out["true_K_delta_1ps"] = np.full(t.shape, float(true_K_delta))
    return out


def score_run(trace: dict[str, np.ndarray]) -> dict[str, Any]:
    """:func:`~dartmpc.actuation.score_actuation` of the trace, plus the t_a the compensation
    used (median / max, s) and its coverage of the truth over the whole run."""
    res = score_actuation(trace["time"], trace["status"], trace["t_a_s"], trace["t_a_bound_s"],
                          trace["K_delta_1ps"], trace["true_t_a_s"], trace["true_K_delta_1ps"])
    used, truth = trace["t_a_used_s"], trace["true_t_a_s"]
    res["t_a_used_median_s"] = float(np.median(used))
    res["t_a_used_max_s"] = float(np.max(used))
    res["used_coverage"] = float(np.mean(used >= truth - 1e-9))
    res["final_status"] = str(trace["status"][-1])
    return res


def write_actuation_csv(path: Path, trace: dict[str, np.ndarray]) -> None:
    """One row per high-level cycle, columns ``_COLUMNS``."""
    lines = [",".join(_COLUMNS)]
    for i in range(trace["time"].size):
        lines.append(",".join(str(trace[c][i]) if c == "status" else f"{trace[c][i]:.6g}"
                              for c in _COLUMNS))
    Path(path).write_text("\n".join(lines) + "\n")


def plot_actuation(path: Path, trace: dict[str, np.ndarray], title: str = "") -> Path:
    """Estimate, bound and the value in use vs the truth over the run (two panels: t_a, K)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = trace["time"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    valid = trace["status"] == "valid"
    for ax in (ax1, ax2):
        ax.fill_between(t, 0, 1, where=~valid, transform=ax.get_xaxis_transform(),
                        color="0.9", step="post", label="not valid (held)")
    ax1.step(t, trace["true_t_a_s"] * 1e3, where="post", color="k", lw=3, alpha=0.5,
             label="true t_a")
    ax1.step(t, trace["t_a_s"] * 1e3, where="post", color="tab:blue", lw=1, label="estimate")
    ax1.step(t, trace["t_a_bound_s"] * 1e3, where="post", color="tab:red", lw=1,
             label="upper bound")
    ax1.step(t, trace["t_a_used_s"] * 1e3, where="post", color="tab:orange", lw=1, ls="--",
             label="shift of the compensation")
    ax1.step(t, trace["t_a_limits_s"] * 1e3, where="post", color="tab:green", lw=1, ls=":",
             label="assumed by the delay limits")
    ax1.set_ylabel("actuation delay (ms)")
    ax1.legend(loc="upper left", fontsize=8, ncol=3)
    ax2.step(t, trace["true_K_delta_1ps"], where="post", color="k", lw=3, alpha=0.5,
             label="true K_delta")
    ax2.step(t, trace["K_delta_1ps"], where="post", color="tab:blue", lw=1, label="estimate")
    ax2.step(t, trace["K_delta_low_1ps"], where="post", color="tab:red", lw=1,
             label="lower bound")
    ax2.step(t, trace["K_delta_used_1ps"], where="post", color="tab:orange", lw=1, ls="--",
             label="used by the model")
    ks = np.concatenate([trace[k] for k in ("true_K_delta_1ps", "K_delta_1ps", "K_delta_low_1ps",
                                              "K_delta_used_1ps")])
    ax2.set_ylim(0.8 * float(ks.min()), 1.2 * float(ks.max()))   # no offset axis on a flat line
    ax2.set_ylabel("steering lag K_delta (1/s)")
    ax2.set_xlabel("time (s)")
    ax2.legend(loc="upper left", fontsize=8, ncol=3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
