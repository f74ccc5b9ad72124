"""The tube sets of a calibration, kept on disk: the mRPI computation (``TubeSchedule.build``,
1-2 s) runs once per (controller model, MPC step, W) and is read back afterwards.

Cache folder: ``$DARTMPC_CACHE`` or ``~/.cache/dartmpc`` (``tubes/<sha256>.pkl``, keyed by the
model parameters, step, W, tube settings and the source of the tube code; written atomically).
Only files this module wrote are read (pickle).
"""

from __future__ import annotations

import hashlib
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np


def cache_dir() -> Path:
    """The cache folder (``$DARTMPC_CACHE`` or ``~/.cache/dartmpc``)."""
    root = os.environ.get("DARTMPC_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "dartmpc"


def cached_tube_schedule(params: Any, dt: float, W_bins: np.ndarray) -> Any:
    """``TubeSchedule.build(params, dt, W_bins)``, from the disk cache when it is there."""
    from dartmpc.calibration.calibration import code_hash
    from dartmpc.control.tube.robust import TubeConfig, TubeSchedule

    W = np.asarray(W_bins, dtype=float)
    h = hashlib.sha256()
    h.update(repr((params, float(dt), TubeConfig())).encode())
    h.update(W.tobytes())
    h.update(code_hash(("dartmpc.control.tube.robust", "dartmpc.control.tube.zonotope",
                        "dartmpc.control.model.dynamics")).encode())
    path = cache_dir() / "tubes" / f"{h.hexdigest()[:32]}.pkl"
    if path.is_file():
        try:
            with path.open("rb") as fh:
                tubes = pickle.load(fh)
            if isinstance(tubes, TubeSchedule):
                return tubes
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError):
            pass
    tubes = TubeSchedule.build(params, dt, W)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with tmp.open("wb") as fh:
            pickle.dump(tubes, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    except OSError:
        pass
    return tubes
