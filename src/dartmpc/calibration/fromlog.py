"""Calibration from a logged drive (``dartmpc calibrate --log LOG.csv``).

Log format: CSV with a header row and the columns :data:`LOG_COLUMNS` (SI units, any order,
extra columns ignored; a run's ``trajectory.csv`` is such a log), one row per sample at a
constant step ``h`` that divides the MPC step (0.05 s; e.g. 0.01 s):

==============  ======  =================================================================
column          unit    meaning
==============  ======  =================================================================
time            s       sample time
x, y            m       CoG position, world frame
psi             rad     heading
vx, vy          m/s     body-frame velocity of the CoG
r               rad/s   yaw rate
delta_cmd       rad     steering command applied to the car from this sample to the next
delta_actual    rad     measured road-wheel angle
pedal           —       pedal in [-1, 1] applied from this sample to the next
==============  ======  =================================================================

Fits (controller-side models of :mod:`dartmpc.vehicle.identify`, same names):

- K_δ: the first-order lag held over one sample, ``δ_{k+1} − δ_k = (1 − e^{−K h})
  (δcmd_k − δ_k)``, least squares over the samples below the rate limit, with the dead time
  (0-10 samples) that fits best; the rate limit: the largest |Δδ|/h when at least 5 samples
  sit within 2 % of it and the lag would have been faster there (else the spec sheet's);
- pedal map: ``a = v̇x − vy r`` (central differences) fitted by ``K_p p − K_f vx`` (all, and
  K_p on drive / brake samples alone) and ``a = K_d p⁺ + K_b p⁻ − (c_roll + c_drag vx²)/m``;
- tyres: per sample with |pedal| < 0.1 and vx > 3 m/s the axle forces of the moment balance
  (as the ramp-steer: ``Fy_f cos δ = (m a_y lr + Iz ṙ)/L``, ``Fy_r = (m a_y lf − Iz ṙ)/L``)
  against the slip angles: Cf, Cr the slopes through the origin where |α| < 0.02 rad, then
  the magic-formula peak and shape (as :func:`dartmpc.vehicle.identify.identify_grip`);
- W per speed bin: the one-MPC-step residuals of the controller model
  (:func:`dartmpc.calibration.onplant.default_models`) from each sample to the one an MPC step
  later, in the Frenet frame of the straight line through the car's pose at the first sample
  (κ = 0; the command of the first sample held), quantile 0.999 × margin 1.2 (the on-plant
  procedure's); bins without samples take the nearest bin's box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from dartmpc.calibration.calibration import IDENTIFIED_KEYS, Calibration, model_key
from dartmpc.errors import ConfigError

LOG_COLUMNS = ("time", "x", "y", "psi", "vx", "vy", "r", "delta_cmd", "delta_actual", "pedal")
"""Required columns of a calibration log (see the module docstring for units)."""


def read_log(path: str | Path) -> dict[str, np.ndarray]:
    """The log's columns (:data:`LOG_COLUMNS`) as float arrays.

    Raises:
        ConfigError: missing file or column, non-numeric values, fewer than 200 rows, or a
            non-constant sample step.
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"calibration log {p}: no such file")
    try:
        with p.open() as fh:
            header = [c.strip() for c in fh.readline().split(",")]
        raw = np.genfromtxt(p, delimiter=",", skip_header=1, filling_values=np.nan)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"calibration log {p}: cannot read ({exc})") from None
    missing = [c for c in LOG_COLUMNS if c not in header]
    if missing:
        raise ConfigError(f"calibration log {p}: missing column '{missing[0]}' "
                          f"(needs {', '.join(LOG_COLUMNS)})")
    raw = np.atleast_2d(raw)
    cols = {c: raw[:, header.index(c)] for c in LOG_COLUMNS}
    if len(cols["time"]) < 200:
        raise ConfigError(f"calibration log {p}: needs at least 200 samples")
    if not all(np.isfinite(v).all() for v in cols.values()):
        raise ConfigError(f"calibration log {p}: non-numeric or missing values")
    h = np.diff(cols["time"])
    if not (h.min() > 0 and h.max() - h.min() < 1e-6):
        raise ConfigError(f"calibration log {p}: the sample step must be constant")
    return cols


@dataclass(frozen=True)
class _Split:
    fit: np.ndarray    # sample indices used for fitting W
    held: np.ndarray   # held-out indices (coverage check)


def calibrate_from_log(path: str | Path, vehicle: Any, *, holdout: float = 0.0,
                       block_s: float = 5.0) -> Calibration:
    """Calibrate from the log at ``path`` with spec sheet ``vehicle`` (module docstring).

    ``holdout`` in [0, 0.5): share of the log (every k-th ``block_s`` block) kept out of the W
    fit; the provenance then records the share of held-out residuals inside W.
    """
    L = read_log(path)
    h = float(np.mean(np.diff(L["time"])))
    ident, fit_info = _fit_identified(L, h, vehicle)
    cal = Calibration(vehicle=vehicle, plant=f"log:{Path(path).name}", identified=ident,
                      provenance={"created": datetime.now(UTC).isoformat(
                          timespec="seconds"), "source": "log", "log": str(path),
                          "samples": len(L["time"]), "sample_step_s": h, "fit": fit_info})
    from dartmpc.calibration.onplant import default_models

    split = _split(L["time"], holdout, block_s)
    coverage = {}
    for params, dt in default_models(cal):
        n = round(dt / h)
        if abs(n * h - dt) > 1e-6 or n < 1:
            raise ConfigError(f"calibration log: sample step {h:g} s must divide the MPC step "
                              f"{dt:g} s")
        rows, X, U, Xn, V = _step_pairs(L, n)
        r = _residuals(X, U, Xn, params, dt)
        ok = np.isfinite(r).all(axis=1)
        fit_rows = np.isin(rows, split.fit) & ok
        W_bins, edges, counts = _w_bins(r[fit_rows], V[fit_rows])
        key = model_key(params, dt, ident["K_delta"])
        cal.disturbance[key] = {"speed_edges": list(edges), "W_bins": W_bins.tolist(),
                                "samples": counts}
        if holdout > 0:
            held = np.isin(rows, split.held) & ok
            coverage[key] = _coverage(r[held], V[held], W_bins, edges)
    if coverage:
        cal.provenance["heldout_coverage"] = coverage
    return cal


def _fit_identified(L: dict[str, np.ndarray], h: float, veh: Any) -> tuple[dict, dict]:
    d, dc = L["delta_actual"], L["delta_cmd"]
    k_delta, rate, st = _fit_steering(d, dc, h, veh.delta_rate_max)
    pe = _fit_pedal(L, h, veh.m)
    ty = _fit_tyres(L, h, veh)
    ident = {"K_delta": k_delta, "delta_rate_max": rate, **pe["values"], **ty["values"]}
    return {k: float(ident[k]) for k in IDENTIFIED_KEYS}, {"steering": st, "pedal": pe["info"],
                                                             "tyres": ty["info"]}


def _fit_steering(d: np.ndarray, dc: np.ndarray, h: float, spec_rate: float
                  ) -> tuple[float, float, dict]:
    step = np.abs(np.diff(d)) / h
    top = float(step.max())
    best = None
    for lag in range(11):
        e = (dc[: len(d) - 1 - lag] - d[lag: len(d) - 1])
        y = d[lag + 1:] - d[lag:-1]
        # samples clearly below the rate limit and with a command to follow
        use = (np.abs(y) / h < 0.9 * min(top, spec_rate)) & (np.abs(e) > 1e-5)
        if use.sum() < 20:
            continue
        g = float(e[use] @ y[use] / (e[use] @ e[use]))
        if not 0.0 < g < 1.0:
            continue
        rmse = float(np.sqrt(np.mean((y[use] - g * e[use]) ** 2)))
        if best is None or rmse < best[2]:
            best = (lag, g, rmse, int(use.sum()))
    if best is None:
        raise ConfigError("calibration log: the steering never follows a command; cannot fit K_delta")
    lag, g, rmse, n = best
    k = -math.log(1.0 - g) / h
    near = step >= 0.98 * top
    lagged = np.abs(dc[:-1] - d[:-1]) * k > 1.02 * top
    rate = top if (near & lagged).sum() >= 5 and abs(top / spec_rate - 1) > 0.02 else spec_rate
    return k, rate, {"K_delta_1ps": k, "dead_time_s": lag * h, "rmse_rad": rmse,
                     "samples": n, "max_rate_radps": top, "rate_radps": rate}


def _fit_pedal(L: dict[str, np.ndarray], h: float, m: float) -> dict:
    vx, vy, r, p = L["vx"], L["vy"], L["r"], L["pedal"]
    a = np.gradient(vx, h) - vy * r
    sel = vx > 1.0
    p, v, a = p[sel], vx[sel], a[sel]
    A = np.column_stack([p, -v])
    (k_p, k_f), *_ = np.linalg.lstsq(A, a, rcond=None)
    resid = a - A @ np.array([k_p, k_f])
    A2 = np.column_stack([np.maximum(p, 0), np.minimum(p, 0), -np.ones_like(v) / m, -v**2 / m])
    (kd, kb, c_roll, c_drag), *_ = np.linalg.lstsq(A2, a, rcond=None)
    return {"values": {"K_p": float(k_p), "K_f": float(max(k_f, 0.0)), "K_p_drive": float(kd),
                       "K_p_brake": float(kb), "c_roll": float(max(c_roll, 0.0)),
                       "c_drag": float(max(c_drag, 0.0))},
            "info": {"rmse_mps2": float(np.sqrt(np.mean(resid**2))), "samples": int(sel.sum())}}


def _fit_tyres(L: dict[str, np.ndarray], h: float, veh: Any) -> dict:
    from dartmpc.vehicle.tyre import magic_formula

    m, iz, lf, lr = veh.m, veh.Iz, veh.lf, veh.lr
    Lw = lf + lr
    vx, vy, r, d, p = L["vx"], L["vy"], L["r"], L["delta_actual"], L["pedal"]
    ay = np.gradient(vy, h) + vx * r
    dr = np.gradient(r, h)
    sel = (vx > 3.0) & (np.abs(p) < 0.1)
    if sel.sum() < 50:
        raise ConfigError("calibration log: needs at least 50 samples above 3 m/s with "
                          "|pedal| < 0.1 for the tyre fit")
    fyf = ((m * ay * lr + iz * dr) / Lw / np.cos(d))[sel]
    fyr = ((m * ay * lf - iz * dr) / Lw)[sel]
    af = (d - np.arctan((vy + lf * r) / vx))[sel]
    ar = (-np.arctan((vy - lr * r) / vx))[sel]

    def slope(alpha: np.ndarray, fy: np.ndarray) -> float:
        small = np.abs(alpha) < 0.02
        if small.sum() < 20:
            small = np.abs(alpha) <= np.quantile(np.abs(alpha), 0.5)
        return float(alpha[small] @ fy[small] / (alpha[small] @ alpha[small]))

    def peak(alpha: np.ndarray, fy: np.ndarray, c_alpha: float) -> tuple[float, float]:
        top = float(np.max(np.abs(fy)))
        res = least_squares(lambda z: magic_formula(alpha, c_alpha, z[0], z[1])[0] - fy,
                            x0=[top, 1.5], bounds=([0.5 * top, 1.0], [2.0 * top, 2.0]))
        return float(res.x[0]), float(res.x[1])

    cf, cr = slope(af, fyf), slope(ar, fyr)
    if not (cf > 0 and cr > 0):
        raise ConfigError("calibration log: cornering stiffness not identifiable (no cornering?)")
    dfm, shf = peak(af, fyf, cf)
    drm, shr = peak(ar, fyr, cr)
    return {"values": {"Cf": cf, "Cr": cr, "Fyf_max": dfm, "Fyr_max": drm, "shape_f": shf,
                       "shape_r": shr},
            "info": {"samples": int(sel.sum()), "max_abs_alpha_f": float(np.abs(af).max()),
                     "max_abs_alpha_r": float(np.abs(ar).max())}}


class _Line:
    """Straight reference through a pose (Frenet interface of ``state_from_plant``)."""

    def __init__(self, x: float, y: float, psi: float) -> None:
        self.x, self.y, self.psi = x, y, psi
        self.c, self.s = math.cos(psi), math.sin(psi)

    def to_frenet(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        dx, dy = xy[:, 0] - self.x, xy[:, 1] - self.y
        return self.c * dx + self.s * dy, -self.s * dx + self.c * dy

    def heading(self, s: Any) -> np.ndarray:
        return np.full(np.shape(s), self.psi)

    def curvature(self, s: Any) -> np.ndarray:
        return np.zeros(np.shape(s))


def _step_pairs(L: dict[str, np.ndarray], n: int):
    from dartmpc.control.model.dynamics import state_from_plant

    st = np.column_stack([L[k] for k in ("x", "y", "psi", "vx", "vy", "r", "delta_actual")])
    U = np.column_stack([L["delta_cmd"], L["pedal"]])
    idx = np.arange(len(st) - n)
    idx = idx[st[idx, 3] > 1.0]
    X, Xn = [], []
    for k in idx:
        ref = _Line(st[k, 0], st[k, 1], st[k, 2])
        X.append(state_from_plant(st[k], ref))
        Xn.append(state_from_plant(st[k + n], ref))
    return idx, np.asarray(X), U[idx], np.asarray(Xn), st[idx, 3]


def _residuals(X, U, Xn, params, dt) -> np.ndarray:
    from dartmpc.control.model.dynamics import discretize

    Ad, Bd, cd = discretize(X, U, np.zeros(len(X)), params, dt)
    return Xn - (np.einsum("kij,kj->ki", Ad, X) + np.einsum("kij,kj->ki", Bd, U) + cd)


def _w_bins(r: np.ndarray, v: np.ndarray, quantile: float = 0.999, margin: float = 1.2,
            floor: float = 1e-4):
    from dartmpc.control.tube.robust import TubeConfig

    edges = TubeConfig().speed_edges
    b = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, len(edges) - 2)
    W, counts = [None] * (len(edges) - 1), []
    for i in range(len(edges) - 1):
        a = np.abs(r[b == i])
        counts.append(len(a))
        if len(a) >= 20:
            W[i] = np.maximum(margin * np.quantile(a, quantile, axis=0), floor)
    have = [i for i, w in enumerate(W) if w is not None]
    if not have:
        raise ConfigError("calibration log: too few samples above 1 m/s for W")
    for i in range(len(W)):
        if W[i] is None:
            W[i] = W[min(have, key=lambda j: abs(j - i))]
    return np.asarray(W), edges, counts


def _coverage(r: np.ndarray, v: np.ndarray, W: np.ndarray, edges) -> float:
    b = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, len(edges) - 2)
    inside = (np.abs(r) <= W[b]).all(axis=1)
    return float(inside.mean()) if len(inside) else float("nan")


def _split(t: np.ndarray, holdout: float, block_s: float) -> _Split:
    idx = np.arange(len(t))
    if holdout <= 0:
        return _Split(idx, idx[:0])
    if not holdout < 0.5:
        raise ConfigError("holdout must be in [0, 0.5)")
    every = max(2, round(1.0 / holdout))
    block = ((t - t[0]) // block_s).astype(int)
    held = block % every == every - 1
    return _Split(idx[~held], idx[held])
