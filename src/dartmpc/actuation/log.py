"""Actuation logs: load a CSV of ticks and run the actuation estimators on it offline.

Log format (CSV with a header row; ``#`` lines ignored; one row per low-level tick on a
uniform time grid):

========================== ======== ====================================================
column                     unit     meaning
========================== ======== ====================================================
``time``                   s        tick time (uniform spacing, strictly increasing)
``delta_cmd``              rad      steering command issued at that tick
``delta_meas``             rad      measured steering angle at that tick (optional when
                                    ``r`` is given; empty / NaN cells: not measured)
``r``                      rad/s    measured yaw rate (optional)
``vx``                     m/s      measured speed (required with ``r``)
``pedal``                  -        pedal issued at that tick, -1 (full brake) .. 1 (full
                                    drive) (optional; the yaw path's model scales its tyres
                                    by the pedal's combined slip)
========================== ======== ====================================================

``delta_actual`` is accepted for ``delta_meas``: a run's ``trajectory.csv`` is such a log.
Bad files raise :class:`~dartmpc.errors.TraceError` naming the file and the problem.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dartmpc.actuation.estimators import METHODS, make_actuation_estimator
from dartmpc.delay.traces import read_text
from dartmpc.errors import TraceError

_ALIASES = {"delta_actual": "delta_meas", "t": "time", "yaw_rate": "r", "speed": "vx"}


@dataclass(frozen=True)
class ActuationLog:
    """A loaded log (arrays of equal length; NaN where a signal is absent)."""

    time: np.ndarray
    delta_cmd: np.ndarray
    delta_meas: np.ndarray
    r: np.ndarray
    vx: np.ndarray
    name: str = "log"
    pedal: np.ndarray | None = None   # None: not logged

    @property
    def tick(self) -> float:
        """Sample period (s)."""
        return float(np.median(np.diff(self.time)))

    @property
    def has_angle(self) -> bool:
        return bool(np.isfinite(self.delta_meas).any())


def _float(name: str, row: int, col: str, text: str | None) -> float:
    if text is None or text.strip() == "":
        return math.nan
    try:
        v = float(text)
    except ValueError:
        raise TraceError(f"log {name} row {row}: {col} value {text!r} is not a number") from None
    if math.isinf(v):
        raise TraceError(f"log {name} row {row}: {col} value {text!r} is not finite")
    return v


def load_actuation_log(path: str | Path) -> ActuationLog:
    """Read an actuation log (see the module docstring)."""
    name = Path(path).name
    text = read_text(path, "log")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise TraceError(f"log {name}: empty")
    reader = csv.reader(lines)
    header = [_ALIASES.get(h.strip(), h.strip()) for h in next(reader)]
    for need in ("time", "delta_cmd"):
        if need not in header:
            raise TraceError(f"log {name}: no column {need!r} (columns: {', '.join(header)})")
    has_angle, has_yaw = "delta_meas" in header, "r" in header and "vx" in header
    if not (has_angle or has_yaw):
        raise TraceError(f"log {name}: needs a delta_meas column or both r and vx")
    names = ("time", "delta_cmd", "delta_meas", "r", "vx", "pedal")
    cols = {c: header.index(c) for c in names if c in header}
    data: dict[str, list[float]] = {c: [] for c in names}
    for i, fields in enumerate(reader, start=2):
        for c, values in data.items():
            j = cols.get(c)
            values.append(_float(name, i, c, fields[j] if j is not None and j < len(fields)
                                 else None))
    arr = {c: np.asarray(v, dtype=float) for c, v in data.items()}
    t = arr["time"]
    if t.size < 10:
        raise TraceError(f"log {name}: needs at least 10 rows, has {t.size}")
    if not np.isfinite(t).all() or not np.isfinite(arr["delta_cmd"]).all():
        raise TraceError(f"log {name}: time and delta_cmd must be numbers in every row")
    dt = np.diff(t)
    h = float(np.median(dt))
    if not h > 0 or np.any(dt <= 0) or np.max(np.abs(dt - h)) > 0.01 * h + 1e-9:
        raise TraceError(f"log {name}: time must increase on a uniform grid (median step "
                         f"{h:.6g} s)")
    return ActuationLog(t, arr["delta_cmd"], arr["delta_meas"], arr["r"], arr["vx"], name,
                        arr["pedal"] if "pedal" in cols else None)


def run_on_log(log: ActuationLog, method: str, **params: Any) -> dict[str, np.ndarray]:
    """Feed ``log`` to a fresh estimator tick by tick (``tick`` = the log's step unless given).

    Returns per-tick arrays ``t``, ``status``, ``t_a``, ``t_a_bound``, ``K_delta``,
    ``K_delta_low`` (the estimate in use after that tick).
    """
    params = {"tick": log.tick, **params}
    if not log.has_angle and params.get("signal", "angle") == "angle" and method != "prior":
        params["signal"] = "yaw"
    est = make_actuation_estimator(method, **params)
    n = log.time.size
    pedal = log.pedal if log.pedal is not None else np.full(n, np.nan)
    out = {k: np.empty(n) for k in ("t_a", "t_a_bound", "K_delta", "K_delta_low")}
    status = np.empty(n, dtype=object)
    for i in range(n):
        est.update(log.time[i], log.delta_cmd[i], log.delta_meas[i], log.r[i], log.vx[i],
                   pedal[i])
        e = est.estimate
        status[i] = e.status
        out["t_a"][i], out["t_a_bound"][i] = e.t_a, e.t_a_bound
        out["K_delta"][i], out["K_delta_low"][i] = e.K_delta, e.K_delta_low
    return {"t": log.time, "status": status, **out}


def identify_log(log: ActuationLog, method: str = "all",
                 params: dict[str, Any] | None = None) -> dict[str, dict[str, Any]]:
    """Run one method (or ``"all"`` but ``prior``) over ``log``: per method the final
    estimate, the share of valid ticks and the median of the valid windows' estimates."""
    methods = [m for m in METHODS if m != "prior"] if method == "all" else [method]
    res: dict[str, dict[str, Any]] = {}
    for m in methods:
        tr = run_on_log(log, m, **(params or {}))
        valid = tr["status"] == "valid"
        last = -1
        res[m] = {
            "status": str(tr["status"][last]),
            "valid_fraction": float(valid.mean()),
            "t_a_s": float(tr["t_a"][last]), "t_a_bound_s": float(tr["t_a_bound"][last]),
            "K_delta_1ps": float(tr["K_delta"][last]),
            "K_delta_low_1ps": float(tr["K_delta_low"][last]),
            "median_valid_t_a_s": float(np.median(tr["t_a"][valid])) if valid.any() else None,
            "median_valid_K_delta_1ps": (float(np.median(tr["K_delta"][valid]))
                                         if valid.any() else None),
        }
    return res
