"""Scoring actuation-delay / steering-lag estimates against the truth over a run.

Rows are samples in time (a log's ticks or a run's high-level cycles), each with the
estimate in use then. Scored rows are those from the first ``valid`` one on (before it the
estimator reports its prior, which is the prior's merit, not the estimator's).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dartmpc.errors import ConfigError


def score_actuation(t: np.ndarray, status: np.ndarray, t_a: np.ndarray, t_a_bound: np.ndarray,
                    K_delta: np.ndarray, true_t_a: np.ndarray | float,
                    true_K_delta: np.ndarray | float, *, tol_s: float = 0.01,
                    tol_rel: float = 0.1) -> dict[str, Any]:
    """Score an estimate trace (times ``t`` s, ``status`` strings, ``t_a``/``t_a_bound`` s,
    ``K_delta`` 1/s) against the truth (scalars or per-row arrays).

    Returns ``valid_fraction`` (rows with status valid), ``first_valid_s`` (time of the
    first valid row; None if never), over scored rows: ``t_a_abs_error_ms`` (median and max
    of |t_a - truth|), ``K_delta_rel_error`` (median |K/K_true - 1|), ``bound_coverage``
    (share with t_a_bound >= truth), ``bound_margin_ms`` (median t_a_bound - truth), and for
    every change of the true t_a: ``tracking`` entries {``t_s``, ``from_s``, ``to_s``,
    ``settle_s``: time after the change from which |t_a - truth| <= ``tol_s`` holds up to the
    next change (None: never), ``bound_covers_s``: likewise for t_a_bound >= truth}.
    """
    t = np.asarray(t, dtype=float)
    n = t.size
    if n == 0:
        raise ConfigError("score_actuation needs at least one row")
    status = np.asarray(status)
    arrays = [np.asarray(a, dtype=float) for a in (t_a, t_a_bound, K_delta)]
    if any(a.shape != t.shape for a in arrays) or status.shape != t.shape:
        raise ConfigError("score_actuation: t, status and the estimates must have one length")
    ta, tb, K = arrays
    truth = np.broadcast_to(np.asarray(true_t_a, dtype=float), t.shape)
    Kt = np.broadcast_to(np.asarray(true_K_delta, dtype=float), t.shape)
    valid = status == "valid"
    out: dict[str, Any] = {"rows": int(n), "valid_fraction": float(valid.mean()),
                           "first_valid_s": float(t[valid][0]) if valid.any() else None}
    if not valid.any():
        out.update({"t_a_abs_error_ms": None, "t_a_abs_error_max_ms": None,
                    "K_delta_rel_error": None, "bound_coverage": None, "bound_margin_ms": None,
                    "tracking": []})
        return out
    sel = np.arange(n) >= int(np.argmax(valid))
    err = np.abs(ta[sel] - truth[sel])
    out["t_a_abs_error_ms"] = float(np.median(err) * 1e3)
    out["t_a_abs_error_max_ms"] = float(np.max(err) * 1e3)
    out["K_delta_rel_error"] = float(np.median(np.abs(K[sel] / Kt[sel] - 1.0)))
    out["bound_coverage"] = float(np.mean(tb[sel] >= truth[sel] - 1e-9))
    out["bound_margin_ms"] = float(np.median(tb[sel] - truth[sel]) * 1e3)
    changes = np.flatnonzero(np.abs(np.diff(truth)) > 1e-12) + 1
    tracking = []
    for j, i0 in enumerate(changes):
        i1 = changes[j + 1] if j + 1 < len(changes) else n
        seg = slice(i0, i1)
        tracking.append({
            "t_s": float(t[i0]), "from_s": float(truth[i0 - 1]), "to_s": float(truth[i0]),
            "settle_s": _settle(t[seg], np.abs(ta[seg] - truth[seg]) <= tol_s + 1e-12, t[i0]),
            "bound_covers_s": _settle(t[seg], tb[seg] >= truth[seg] - 1e-9, t[i0]),
            "K_settle_s": _settle(t[seg], np.abs(K[seg] / Kt[seg] - 1.0) <= tol_rel, t[i0]),
        })
    out["tracking"] = tracking
    return out


def _settle(t: np.ndarray, ok: np.ndarray, t0: float) -> float | None:
    """Time after ``t0`` from which ``ok`` holds to the end of the segment (None: it never
    does; 0 when it holds throughout)."""
    if ok.size == 0 or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    if bad.size == 0:
        return 0.0
    i = int(bad[-1]) + 1
    return float(t[i] - t0)
