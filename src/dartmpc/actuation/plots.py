"""Figure of the actuation estimators run over a log (``dartmpc identify-delay --plot``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dartmpc.actuation.estimators import METHODS
from dartmpc.actuation.log import ActuationLog, run_on_log


def plot_log_estimates(log: ActuationLog, method: str, params: dict[str, Any],
                       path: str | Path) -> Path:
    """t_a estimate and bound (top) and K_delta (bottom) of each method over the log."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = [m for m in METHODS if m != "prior"] if method == "all" else [method]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for i, m in enumerate(methods):
        tr = run_on_log(log, m, **params)
        c = f"C{i}"
        ax1.plot(tr["t"], tr["t_a"] * 1e3, color=c, lw=1, label=f"{m} estimate")
        ax1.plot(tr["t"], tr["t_a_bound"] * 1e3, color=c, lw=1, ls="--", label=f"{m} bound")
        ax2.plot(tr["t"], tr["K_delta"], color=c, lw=1, label=m)
    ax1.set_ylabel("actuation delay (ms)")
    ax2.set_ylabel("K_delta (1/s)")
    ax2.set_xlabel("time (s)")
    ax1.legend(fontsize=8, ncol=2)
    ax2.legend(fontsize=8)
    fig.suptitle(log.name, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
