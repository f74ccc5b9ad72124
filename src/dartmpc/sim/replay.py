"""A run folder as one object: what the figures and ``dartmpc animate`` replay.

``run --out DIR`` writes ``trajectory.csv`` (per tick), ``result.json`` and ``replay.npz``
(:func:`write_replay`, compressed, float32 geometry; a few hundred kB for a lap), which holds
what the CSV does not:

- ``left``, ``right`` (M, 2): the track's boundaries, 1 m apart; ``closed`` (bool);
- ``ref_s`` (R,), ``ref_xy`` (R, 2), ``ref_psi`` (R,) (unwrapped, rad): the controller's
  reference line (the racing line) every ~1 m, for Frenet → world conversion; ``ref_v``
  (R,) its velocity profile (m/s);
- ``ego_size`` (2,): the ego's footprint length, width (m);
- per high-level cycle c: ``plan_t`` (cycle start, s), ``plan_t_start`` (time of the plan's
  first state, s), ``plan_dt`` (s), ``plan_se`` (C, N + 1, 2) the nominal plan's (s, e1) on
  the reference (m; NaN for a cycle without states, e.g. pure pursuit), ``tube_e1`` (C,) the
  tube's lateral half-width the cycle tightened its lane bounds by (m; NaN when unknown);
- per tick (the rows of trajectory.csv): ``opp_pose`` (n, K, 3) each opponent's footprint
  centre x, y (m) and heading (rad); ``opp_size`` (K, 2) length, width (m); ``opp_names``.

:func:`load_run` reads a folder back into a :class:`RunRecord`; a folder without
``replay.npz`` (older runs) still loads, with ``has_replay`` False.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dartmpc.errors import ConfigError

REPLAY_FILE = "replay.npz"
_S, _E1 = 5, 0  # indices of s and e1 in the controller-model state (dartmpc.control.model.dynamics)


def write_replay(path: str | Path, log: Any, track: Any, reference: Any,
                 opponents: Sequence[Any], ego_size: tuple[float, float],
                 speed_at: Callable[[np.ndarray], np.ndarray] | None = None) -> Path:
    """Write ``replay.npz`` (module docstring) of the run ``log`` (a SimLog); ``speed_at(s)``
    (m/s, optional) is the reference's velocity profile, stored as ``ref_v``."""
    left, right = track.boundaries(1.0)
    n_ref = max(2, int(np.ceil(reference.length)) + 1)
    ref_s = np.linspace(0.0, reference.length, n_ref)
    ref_xy = np.asarray(reference.position(ref_s), dtype=float)
    ref_psi = np.unwrap(np.asarray(reference.heading(ref_s), dtype=float))
    plans = list(log.plans)
    width = max((x.shape[0] for _, _, x in plans if x is not None), default=1)
    plan_se = np.full((len(plans), width, 2), np.nan, dtype=np.float32)
    for c, (_, _, x) in enumerate(plans):
        if x is not None:
            plan_se[c, :x.shape[0], 0] = x[:, _S]
            plan_se[c, :x.shape[0], 1] = x[:, _E1]
    tube = [float(i.get("tube_e1", np.nan)) if not i.get("fallback") else np.nan
            for i in log.infos]
    n = len(log.t)
    opp_pose = np.zeros((n, len(opponents), 3), dtype=np.float32)
    for j, opp in enumerate(opponents):
        opp_pose[:, j] = [opp.pose(float(t))[:3] for t in log.t]
    arrays = {
        "left": left.astype(np.float32), "right": right.astype(np.float32),
        "closed": bool(track.closed), "ref_s": ref_s.astype(np.float32),
        "ref_xy": ref_xy.astype(np.float32), "ref_psi": ref_psi.astype(np.float32),
        "ego_size": np.asarray(ego_size, dtype=float),
        "plan_t": np.asarray(log.cycle_t, dtype=float),
        "plan_t_start": np.array([p[0] for p in plans], dtype=float),
        "plan_dt": np.array([p[1] for p in plans], dtype=float),
        "plan_se": plan_se, "tube_e1": np.asarray(tube, dtype=np.float32).reshape(-1),
        "opp_pose": opp_pose,
        "opp_size": np.array([(o.spec.length, o.spec.width) for o in opponents],
                             dtype=float).reshape(-1, 2),
        "opp_names": np.array([o.spec.name for o in opponents], dtype=str),
    }
    if speed_at is not None:
        arrays["ref_v"] = np.asarray(speed_at(ref_s), dtype=np.float32).reshape(-1)
    out = Path(path)
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}.npz")   # written whole, then renamed
    try:
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out


def read_trajectory(run_dir: Path) -> dict[str, np.ndarray] | None:
    """Columns of ``trajectory.csv`` as float arrays (empty cells → NaN), or None if absent."""
    path = Path(run_dir) / "trajectory.csv"
    if not path.is_file():
        return None
    with path.open() as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = [[float(c) if c not in ("", "nan") else np.nan for c in r] for r in reader]
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    return {name: data[:, i] for i, name in enumerate(header)}


@dataclass
class RunRecord:
    """One run folder in memory (see the module docstring for the arrays' meaning)."""

    path: Path
    result: dict[str, Any]
    traj: dict[str, np.ndarray]
    replay: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def has_replay(self) -> bool:
        """True when the folder had ``replay.npz``."""
        return bool(self.replay)

    @property
    def t(self) -> np.ndarray:
        """Tick times (s)."""
        return self.traj["time"]

    @property
    def label(self) -> str:
        """``controller / compensation`` of the run."""
        return f"{self.result.get('controller', '?')} / {self.result.get('compensation', '?')}"

    def frenet_to_xy(self, s: np.ndarray, e: np.ndarray) -> np.ndarray:
        """World points (…, 2) of reference-frame (s, e1) (m; s wraps on a closed line)."""
        rs, rxy, rpsi = (self.replay[k].astype(float) for k in ("ref_s", "ref_xy", "ref_psi"))
        s = np.asarray(s, dtype=float)
        if bool(self.replay["closed"]):
            s = np.mod(s, rs[-1])
        x = np.interp(s, rs, rxy[:, 0])
        y = np.interp(s, rs, rxy[:, 1])
        psi = np.interp(s, rs, rpsi)
        e = np.asarray(e, dtype=float)
        return np.stack([x - e * np.sin(psi), y + e * np.cos(psi)], axis=-1)

    def active_end(self, v_stop: float = 0.3, pad: float = 0.5) -> float:
        """Time (s) the run's action ends: its last tick, or — for a car that stopped and
        sat still to the time limit — ``pad`` s after the last tick above ``v_stop`` (m/s)."""
        t = self.t
        if not len(t):
            return 0.0
        speed = np.hypot(self.traj["vx"], self.traj["vy"])
        moving = np.flatnonzero(speed > v_stop)
        if not len(moving):
            return float(t[-1])
        return float(min(t[-1], t[moving[-1]] + pad))


def record_of(run_dir: str | Path, result: dict[str, Any]) -> RunRecord:
    """The record of a run folder whose ``result.json`` is still to be written (``result``
    in memory; trajectory.csv and replay.npz already there)."""
    p = Path(run_dir)
    with np.load(p / REPLAY_FILE) as z:
        replay = {k: z[k] for k in z.files}
    return RunRecord(p, result, read_trajectory(p) or {}, replay)


def is_run_dir(path: str | Path) -> bool:
    """True when ``path`` is a folder with a run's ``result.json`` and ``trajectory.csv``."""
    p = Path(path)
    return (p / "result.json").is_file() and (p / "trajectory.csv").is_file()


def load_run(run_dir: str | Path) -> RunRecord:
    """Read a run folder (``run --out``); :class:`ConfigError` when it is not one."""
    p = Path(run_dir)
    if not p.is_dir():
        raise ConfigError(f"run folder {p} does not exist")
    if not is_run_dir(p):
        raise ConfigError(f"{p} is not a run folder (no result.json and trajectory.csv)")
    try:
        result = json.loads((p / "result.json").read_text())
        traj = read_trajectory(p)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot read run folder {p}: {exc}") from exc
    replay: dict[str, np.ndarray] = {}
    if (p / REPLAY_FILE).is_file():
        try:
            with np.load(p / REPLAY_FILE) as z:
                replay = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot read {p / REPLAY_FILE}: {exc}") from exc
    return RunRecord(p, result, traj or {}, replay)
