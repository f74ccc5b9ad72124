"""The calibration: what the paper identifies by experiment on the car, stored as data.

A :class:`Calibration` holds the identified controller model (K_δ, the pedal map, drag,
cornering stiffness and tyre peak forces, the steering-rate limit), the disturbance set W per
speed bin for each controller-model variant, and its provenance. Controllers read it as a
Mapping (spec-sheet geometry and limits + identified values, the field names of
:class:`dartmpc.vehicle.identify.IdentifiedParams`) and ask it for their tube sets
(:meth:`Calibration.tube_schedule`); they never see the plant.

File format (YAML, ``dartmpc calibrate --out F.yaml``; units SI)::

    format: dartmpc-calibration-1
    vehicle: {name: ..., m: ..., ...}        # the complete spec sheet it was made with
    plant: commonroad-std:2                  # or "log:PATH" for a calibration from a log
    identified:                              # IdentifiedParams' identified fields
      K_delta: 19.99        # 1/s        steering servo bandwidth
      delta_rate_max: 0.4   # rad/s      measured steering-rate limit
      K_p: ...              # m/s^2      pedal -> acceleration (one gain)
      K_p_drive: ...        # m/s^2      drive gain;  K_p_brake: brake gain
      K_f: ...              # 1/s        speed damping
      c_drag: ...           # N/(m/s)^2  c_roll: N
      Cf: ...               # N/rad      Cr: N/rad   (linear cornering stiffness per axle)
      Fyf_max: ...          # N          Fyr_max: N  (tyre peak force per axle)
      shape_f: ...          # -          shape_r: -  (magic-formula shape factors)
      brake_stable_speed: . # m/s        braking at brake_stable_pedal (share of the maximum
      brake_stable_pedal: . # -          brake force) keeps the yaw mode damped up to it (optional)
    disturbance:            # W (half widths per MPC step) per model variant and speed bin
      "servo/combined@0.05": {speed_edges: [...], W_bins: [[7 floats] ...], samples: [...]}
    provenance: {created: ISO time, dartmpc: version, code: hash, manoeuvres: {...}, fit: {...}}

Model variant keys: ``servo`` (the calibrated K_δ) or ``K<value>`` (another K_δ, e.g. the
lag-free model of the modes other than ``full``), ``/`` the tyre model (``combined``,
``saturating``, ``linear``), ``@`` the MPC step (s).
"""

from __future__ import annotations

import hashlib
import logging
import os
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from dartmpc.errors import ConfigError
from dartmpc.yamlsafe import load_yaml_file

log = logging.getLogger("dartmpc.calibration")

FORMAT = "dartmpc-calibration-1"

IDENTIFIED_KEYS = ("K_delta", "delta_rate_max", "K_p", "K_p_drive", "K_p_brake", "K_f",
                   "c_drag", "c_roll", "Cf", "Cr", "Fyf_max", "Fyr_max", "shape_f", "shape_r")
"""Identified values a calibration must provide."""

OPTIONAL_KEYS = ("brake_stable_speed", "brake_stable_pedal")
"""Identified values a calibration may provide (the on-plant calibration does; one from a log
has no braking-with-a-pulse manoeuvre): their users fall back to the spec sheet without them."""

SPEC_KEYS = ("name", "m", "Iz", "lf", "lr", "length", "width", "delta_max", "v_max")
"""Spec-sheet values controllers read through the calibration's Mapping view."""

GRIP_TRUST = 1.03
"""The controllers' profile friction is min(spec-sheet mu, GRIP_TRUST x calibrated grip): the
coasting ramp-steer's peak axle forces come out within ±3 % of the tyre's (load transfer and
sampling in the manoeuvre), so a spec sheet within that is kept and a more optimistic one is
capped by what the car showed."""

STEER_RATE_SHARE = 0.5
"""Share of the calibrated steering-rate limit the speed profile may ask for on the line's
curvature changes (v |dκ/ds| L ≤ share · rate); the rest is left to the feedback."""


def model_key(params: Any, dt: float, K_delta: float) -> str:
    """Variant key of a controller model (module docstring) for MPC step ``dt`` (s)."""
    steer = "servo" if params.K_delta == K_delta else f"K{params.K_delta:g}"
    tyres = "combined" if params.combined else "saturating" if params.saturating else "linear"
    return f"{steer}/{tyres}@{dt:g}"


@dataclass
class Calibration(Mapping):
    """A calibration (module docstring). ``vehicle``: the spec sheet; ``plant``: the plant
    spec (or ``log:PATH``); ``identified``: IDENTIFIED_KEYS -> value; ``disturbance``: model
    key -> {speed_edges, W_bins, samples}; ``provenance``: free-form record.

    ``extend``: optional callable(params, dt) -> {speed_edges, W_bins, samples} that
    identifies W for a model variant the calibration lacks (set by the on-plant calibration;
    a calibration read from a file has none and raises for a missing variant).
    """

    vehicle: Any
    plant: str
    identified: dict[str, float]
    disturbance: dict[str, dict[str, Any]] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    extend: Callable[[Any, float], dict[str, Any]] | None = field(default=None, repr=False,
                                                                  compare=False)
    on_change: Callable[[Calibration], None] | None = field(default=None, repr=False,
                                                            compare=False)

    def __post_init__(self) -> None:
        missing = [k for k in IDENTIFIED_KEYS if k not in self.identified]
        if missing:
            raise ConfigError(f"calibration lacks identified value '{missing[0]}'")
        for k, v in self.identified.items():
            if not (isinstance(v, (int, float)) and np.isfinite(v)):
                raise ConfigError(f"calibration value {k} must be a finite number, got {v!r}")

    # --- Mapping view: spec-sheet geometry/limits + identified values ---------------------
    def _view(self) -> dict[str, Any]:
        spec = {k: getattr(self.vehicle, k) for k in SPEC_KEYS}
        return {**spec, **self.identified}

    def __getitem__(self, key: str) -> Any:
        return self._view()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._view())

    def __len__(self) -> int:
        return len(self._view())

    # --- what controllers ask for ----------------------------------------------------------
    def disturbance_for(self, params: Any, dt: float) -> np.ndarray:
        """W per speed bin (n_bins, 7) for the controller model ``params`` at MPC step ``dt``.

        Raises:
            ConfigError: the variant is missing and the calibration cannot identify it.
        """
        key = model_key(params, dt, self.identified["K_delta"])
        if key not in self.disturbance:
            if self.extend is None:
                raise ConfigError(f"calibration has no disturbance set for model {key!r} "
                                  f"(has: {', '.join(self.disturbance) or 'none'}); "
                                  "recalibrate on the plant")
            self.disturbance[key] = self.extend(params, dt)
            if self.on_change is not None:
                self.on_change(self)
        return np.asarray(self.disturbance[key]["W_bins"], dtype=float)

    def tube_schedule(self, params: Any, dt: float) -> Any:
        """The tube sets (:class:`dartmpc.control.tube.robust.TubeSchedule`) of ``params`` at ``dt``
        from this calibration's W (kept on disk next to the calibration cache, so a second
        process builds Plan A without the mRPI computation)."""
        from dartmpc.calibration.tubes import cached_tube_schedule

        return cached_tube_schedule(params, dt, self.disturbance_for(params, dt))

    def controller_vehicle(self) -> Any:
        """The spec sheet the controllers' speed profiles use: friction
        min(mu, GRIP_TRUST x calibrated grip) (:data:`GRIP_TRUST`)."""
        v = self.vehicle
        grip = min(self.identified["Fyf_max"] / v.Fz_f, self.identified["Fyr_max"] / v.Fz_r)
        return replace(v, mu=min(v.mu, GRIP_TRUST * grip))

    def steer_rate_limit(self) -> float:
        """Steering rate (rad/s) the speed profile may ask for (:data:`STEER_RATE_SHARE`)."""
        return STEER_RATE_SHARE * float(self.identified["delta_rate_max"])

    # --- files -------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain data (the YAML file's content)."""
        return {"format": FORMAT, "vehicle": asdict(self.vehicle), "plant": self.plant,
                "identified": {k: float(self.identified[k])
                               for k in IDENTIFIED_KEYS + OPTIONAL_KEYS if k in self.identified},
                "disturbance": {k: {"speed_edges": [float(e) for e in d["speed_edges"]],
                                    "W_bins": np.asarray(d["W_bins"], float).tolist(),
                                    "samples": [int(n) for n in d.get("samples", [])]}
                                for k, d in self.disturbance.items()},
                "provenance": _plain(self.provenance)}

    def save(self, path: str | Path) -> Path:
        """Write the YAML file atomically (temp file + rename); returns its path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))
        os.replace(tmp, path)
        return path


def _plain(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration YAML (module docstring).

    Raises:
        ConfigError: missing or unreadable file, wrong format, missing values (one line).
    """
    from dartmpc.vehicle.spec import parse_vehicle

    p = Path(path)
    where = f"calibration {p}"
    if not p.is_file():
        raise ConfigError(f"{where}: no such file")
    data = load_yaml_file(p, ConfigError, "calibration")
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ConfigError(f"{where}: not a {FORMAT} file")
    allowed = {"format", "vehicle", "plant", "identified", "disturbance", "provenance"}
    for key in data:
        if key not in allowed:
            raise ConfigError(f"{where}: unknown key '{key}'")
    vehicle = parse_vehicle(data.get("vehicle"), where=f"{where}: vehicle")
    ident = data.get("identified")
    if not isinstance(ident, dict):
        raise ConfigError(f"{where}: 'identified' must be a mapping")
    for key in ident:
        if key not in IDENTIFIED_KEYS + OPTIONAL_KEYS:
            raise ConfigError(f"{where}: unknown identified value '{key}'")
    dist = data.get("disturbance") or {}
    for key, d in dist.items():
        ok = isinstance(d, dict) and {"speed_edges", "W_bins"} <= set(d)
        W = np.asarray(d.get("W_bins") if ok else [], dtype=float)
        if not ok or W.ndim != 2 or W.shape[1] != 7 or len(d["speed_edges"]) != len(W) + 1 \
                or not np.isfinite(W).all() or (W <= 0).any():
            raise ConfigError(f"{where}: disturbance {key!r} needs speed_edges and W_bins "
                              "(n_bins x 7 positive half widths, n_bins + 1 edges)")
    try:
        return Calibration(vehicle=vehicle, plant=str(data.get("plant", "?")),
                           identified={k: v for k, v in ident.items()},
                           disturbance=dict(dist), provenance=data.get("provenance") or {})
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def module_closure(modules: tuple[str, ...]) -> list[str]:
    """``modules`` and every module of their top-level package (``dartmpc``) that they import,
    directly or through each other, at module level or inside a function (read from the
    source; nothing is imported), sorted."""
    import ast
    import importlib.util

    def origin(name: str) -> Path | None:
        spec = importlib.util.find_spec(name)
        return Path(spec.origin) if spec and spec.origin and Path(spec.origin).is_file() else None

    def is_package(name: str) -> bool:
        spec = importlib.util.find_spec(name)
        return bool(spec and spec.submodule_search_locations)

    roots = {m.split(".")[0] for m in modules}
    seen: set[str] = set()
    todo = list(modules)
    while todo:
        name = todo.pop()
        path = None if name in seen else origin(name)
        if path is None:
            continue
        seen.add(name)
        package = name if is_package(name) else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_bytes())):
            if isinstance(node, ast.Import):
                todo += [a.name for a in node.names if a.name.split(".")[0] in roots]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.rsplit(".", node.level - 1)[0]
                    mod = f"{base}.{node.module}" if node.module else base
                else:
                    mod = node.module or ""
                if mod.split(".")[0] in roots:
                    todo.append(mod)
                    if is_package(mod):  # ``from pkg import submodule``
                        todo += [f"{mod}.{a.name}" for a in node.names
                                 if origin(f"{mod}.{a.name}") is not None]
    return sorted(seen)


def code_hash(modules: tuple[str, ...]) -> str:
    """sha256 (16 hex digits) of the source text of ``modules`` and of every ``dartmpc``
    module they depend on (:func:`module_closure`): an edit anywhere in the calibration's
    code gives a new key."""
    import importlib.util

    h = hashlib.sha256()
    for name in module_closure(modules):
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.origin:
            h.update(name.encode() + b"\0" + Path(spec.origin).read_bytes())
    return h.hexdigest()[:16]
