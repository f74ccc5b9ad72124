"""Calibration on the car: the paper's identification manoeuvres against a plant, through the
plant protocol only, and the content-hash cache that makes it a one-time cost.

:func:`calibrate_on_plant` runs, on a fresh plant built from ``--plant`` (no process noise):
a large and a small steering step (rate limit, K_δ), pedal steps and coast-downs (pedal map,
drag), small-amplitude steady cornering (cornering stiffness), a coasting ramp-steer past the
limit (tyre peak forces), braking with a steering pulse (the speed up to which braking keeps
the yaw mode damped) — :mod:`dartmpc.vehicle.identify` — and, per controller-model
variant, the plant-vs-model residuals that give W per speed bin
(:mod:`dartmpc.calibration.disturbance`, seed 0).

:func:`calibration_for` returns the cached calibration of (spec sheet, plant, plant step, code)
or makes it: the key is the sha256 of the complete spec sheet, the canonical plant spec, the
plant step and the source of every module the result depends on (``$DARTMPC_CACHE`` or
``~/.cache/dartmpc``, ``calibration/<key>.yaml``). A variant missing from a cached file is
identified on demand and the file updated. Progress goes to the ``dartmpc.calibration``
logger.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Iterator, Mapping
from dataclasses import asdict, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from dartmpc.calibration.calibration import (
    IDENTIFIED_KEYS,
    OPTIONAL_KEYS,
    Calibration,
    code_hash,
    load_calibration,
    model_key,
)
from dartmpc.calibration.tubes import cache_dir
from dartmpc.errors import ConfigError

log = logging.getLogger("dartmpc.calibration")

CODE_MODULES = ("dartmpc.vehicle.identify", "dartmpc.vehicle.plant", "dartmpc.plants.commonroad",
                "dartmpc.calibration.disturbance", "dartmpc.calibration.onplant",
                "dartmpc.calibration.calibration", "dartmpc.control.model.dynamics",
                "dartmpc.control.tube.robust", "dartmpc.control.compensation")
"""The calibration's modules: their source and that of every dartmpc module they import
(:func:`~dartmpc.calibration.calibration.module_closure`) is part of the cache key."""
CODE = code_hash(CODE_MODULES)
"""The hash of that source when this process started: a process that outlives an edit of these
files keeps writing under the key of the code it runs, not of the files now on disk."""


def default_models(cal: Calibration) -> list[tuple[Any, float]]:
    """The controller models Plan A uses with its default settings: the saturating tyres with
    combined slip, with the calibrated K_δ (mode ``full``) and lag-free (the other modes), at
    the default MPC step."""
    from dartmpc.control.compensation import FAST_K_DELTA
    from dartmpc.control.model.dynamics import ControllerParams
    from dartmpc.control.qp.tube_mpc import MPCConfig

    v = cal.vehicle
    params = ControllerParams.from_identification(
        cal, saturating=True, h_cg=v.h_cg, drive_front_share=v.drive_front_share,
        brake_front_share=v.brake_front_share)
    dt = MPCConfig().dt
    return [(params, dt), (replace(params, K_delta=FAST_K_DELTA), dt)]


def calibrate_on_plant(vehicle: Any, plant: str = "dartmpc", *, plant_dt: float = 0.002,
                       all_models: bool = True) -> Calibration:
    """Calibrate the controllers for spec sheet ``vehicle`` on plant spec ``plant`` (module
    docstring); ``all_models``: identify W for :func:`default_models` now (else on demand)."""
    from dartmpc.plants import make_plant, parse_plant
    from dartmpc.vehicle.identify import identify_on

    ps = parse_plant(plant)
    car = make_plant(ps, vehicle, dt=plant_dt)
    t0 = time.perf_counter()
    log.info("calibrating %s on plant %s: identification manoeuvres ...", vehicle.name, ps.text)
    idn = identify_on(vehicle, car, progress=lambda m: log.info("  %s", m))
    cal = Calibration(
        vehicle=vehicle, plant=ps.text,
        identified={k: float(getattr(idn, k)) for k in IDENTIFIED_KEYS + OPTIONAL_KEYS},
        provenance={"created": datetime.now(UTC).isoformat(timespec="seconds"),
                    "source": "plant", "plant_dt_s": plant_dt, "code": CODE,
                    "dartmpc": _version(),
                    "manoeuvres": "vehicle.identify: steering steps (rate, K_delta), pedal "
                                  "steps + coast-downs, steady cornering, coasting ramp-steer, "
                                  "braking with a steering pulse; "
                                  "calibration.disturbance: seed 0, q 0.999, margin 1.2",
                    "identify_s": round(time.perf_counter() - t0, 2)})
    cal.extend = _extender(vehicle, car)
    if all_models:
        for params, dt in default_models(cal):
            cal.disturbance_for(params, dt)
    return cal


def _extender(vehicle: Any, car: Any):
    from dartmpc.calibration.disturbance import identify_disturbance

    def extend(params: Any, dt: float) -> dict[str, Any]:
        t0 = time.perf_counter()
        key = model_key(params, dt, params.K_delta)
        log.info("  disturbance set W for model %s (plant-vs-model residuals, %d speed bins) ...",
                 key.split("/", 1)[-1], 8)
        fit = identify_disturbance(vehicle, params, dt, np.random.default_rng(0), plant=car)
        log.info("  ... done in %.1f s", time.perf_counter() - t0)
        return {"speed_edges": list(fit.speed_edges), "W_bins": fit.W_bins.tolist(),
                "samples": list(fit.n_samples)}

    return extend


def _version() -> str:
    from dartmpc import __version__

    return __version__


def cache_key(vehicle: Any, plant: str, plant_dt: float,
              overrides: Mapping[str, float] | None = None) -> str:
    """Content hash of (spec sheet, canonical plant spec, plant step, calibration code,
    overridden identified values)."""
    from dartmpc.plants import parse_plant

    ps = parse_plant(plant)
    extra = ""
    if ps.kind == "commonroad":
        from importlib.metadata import PackageNotFoundError, version

        try:
            extra = version("commonroad-vehicle-models")
        except PackageNotFoundError:
            extra = "missing"
    blob = json.dumps({"vehicle": asdict(vehicle), "plant": ps.text, "plant_dt": plant_dt,
                       "code": CODE, "package": extra,
                       **({"overrides": dict(overrides)} if overrides else {})}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def calibration_for(vehicle: Any, plant: str = "dartmpc", *, plant_dt: float = 0.002,
                    cache: bool = True, overrides: Mapping[str, float] | None = None,
                    ) -> Calibration:
    """The calibration of ``vehicle`` on ``plant``: from the cache, or made now (and cached).
    ``overrides``: identified values replaced before W is identified (e.g. an assumed
    K_delta; cached under their own key)."""
    path = cache_dir() / "calibration" / f"{cache_key(vehicle, plant, plant_dt, overrides)}.yaml"
    if cache and path.is_file():
        try:
            cal = load_calibration(path)
        except ConfigError:
            cal = None
        if cal is not None:
            log.info("calibration of %s on %s from the cache (%s)", vehicle.name, cal.plant, path)
            cal.vehicle = vehicle
            cal.extend = _lazy_extender(vehicle, plant, plant_dt)
            cal.on_change = (lambda c: c.save(path))
            return cal
    cal = calibrate_on_plant(vehicle, plant, plant_dt=plant_dt, all_models=False)
    if overrides:
        cal.identified.update({k: float(v) for k, v in overrides.items()})
        cal.provenance["overrides"] = dict(overrides)
    if cache:
        cal.on_change = (lambda c: c.save(path))
        cal.save(path)
    return cal


def _lazy_extender(vehicle: Any, plant: str, plant_dt: float):
    """An extender that builds the plant only when a missing variant is asked for."""
    def extend(params: Any, dt: float) -> dict[str, Any]:
        from dartmpc.plants import make_plant

        return _extender(vehicle, make_plant(plant, vehicle, dt=plant_dt))(params, dt)

    return extend


class LazyCalibration(Mapping):
    """:func:`calibration_for` made on first use (a controller that reads nothing of it, e.g.
    pure pursuit, costs nothing); attribute access is forwarded to the Calibration."""

    def __init__(self, vehicle: Any, plant: str = "dartmpc", plant_dt: float = 0.002,
                 overrides: Mapping[str, float] | None = None) -> None:
        self._args = (vehicle, plant, plant_dt, dict(overrides or {}))
        self._cal: Calibration | None = None

    def load(self) -> Calibration:
        """The calibration (made or read now if needed)."""
        if self._cal is None:
            vehicle, plant, plant_dt, overrides = self._args
            self._cal = calibration_for(vehicle, plant, plant_dt=plant_dt,
                                        overrides=overrides or None)
        return self._cal

    def __getitem__(self, key: str) -> Any:
        return self.load()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.load())

    def __len__(self) -> int:
        return len(self.load())

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.load(), name)


def save_path(path: str | Path) -> Path:
    """``path`` as a Path with a .yaml suffix check."""
    p = Path(path)
    if p.suffix not in (".yaml", ".yml"):
        raise ConfigError(f"calibration output {p} must be a .yaml file")
    return p
