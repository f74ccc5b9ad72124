"""Vehicle spec sheets: a preset by name or a strict YAML file (``--vehicle NAME|FILE.yaml``).

A spec-sheet file lists :class:`~dartmpc.vehicle.params.VehicleParams` fields, optionally on top
of a preset (``base``). Every key is optional except those the base does not provide (without
``base`` all of ``m`` ... ``v_max`` are required); unknown keys, wrong types and out-of-range
values are :class:`~dartmpc.errors.ConfigError` s naming the key. Units are SI:

=====================  =========  ===========================================================
key                    unit       meaning
=====================  =========  ===========================================================
name                   —          the car's name (default: the file stem)
base                   —          preset to start from (``race-car``, ``passenger-car``, ...)
m                      kg         mass
Iz                     kg m²      yaw moment of inertia about the CoG
lf, lr                 m          CoG to front / rear axle
length, width          m          footprint box (violations, collisions)
h_cg                   m          CoG height (longitudinal load transfer)
delta_max              rad        road-wheel steering angle limit
delta_rate_max         rad/s      road-wheel steering rate limit
F_drive_max            N          maximum drive force at the wheels
P_max                  W          maximum drive power at the wheels
F_brake_max            N          maximum total brake force
v_max                  m/s        speed limiter
driven_axle            —          ``front`` | ``rear`` | ``all`` (sets drive_front_share 1 / 0 /
                                  0.5; give one of the two)
drive_front_share      —          share of the drive force on the front axle, 0..1
brake_front_share      —          brake balance: share of the brake force on the front axle
c_drag                 N/(m/s)²   aerodynamic drag, F = c_drag v²
c_roll                 N          rolling resistance force
mu                     —          tyre-road friction coefficient (peak force / load)
B, B_r                 1/rad      magic-formula stiffness factor, front / rear axle
C, E                   —          magic-formula shape / curvature factor (both axles)
K_delta                1/s        steering servo bandwidth (first-order lag)
load_transfer          bool       model longitudinal load transfer
=====================  =========  ===========================================================

The spec sheet (geometry, mass, footprint, limits, driven axle, brake balance) is what the
controllers may read; the tyre (``mu``, ``B``, ``C``, ``E``, ``B_r``), resistance and servo
(``K_delta``) entries parameterise the ``dartmpc`` plant only — controllers get those from the
calibration (:mod:`dartmpc.calibration`).

Example (``my-car.yaml``)::

    base: passenger-car
    name: my-car
    m: 1620.0
    driven_axle: rear
    brake_front_share: 0.62
"""

from __future__ import annotations

import math
from dataclasses import MISSING, asdict, fields
from pathlib import Path
from typing import Any

import yaml

from dartmpc.errors import ConfigError
from dartmpc.vehicle.params import VehicleParams, get_vehicle, preset_names
from dartmpc.yamlsafe import load_yaml_file

_DRIVEN_AXLE = {"front": 1.0, "rear": 0.0, "all": 0.5}
_FIELDS = {f.name: f for f in fields(VehicleParams)}


def load_vehicle(spec: str | Path | VehicleParams) -> VehicleParams:
    """The spec sheet ``spec``: a VehicleParams (returned as is), a preset name or a YAML file.

    Raises:
        ConfigError: unknown preset, unreadable file, or a schema violation (one line).
    """
    if isinstance(spec, VehicleParams):
        return spec
    text = str(spec)
    if text in preset_names():
        return get_vehicle(text)
    path = Path(text)
    if not (text.endswith((".yaml", ".yml")) or path.is_file()):
        raise ConfigError(f"unknown vehicle {text!r} (a preset: {', '.join(preset_names())}; "
                          "or a spec-sheet YAML file)")
    if not path.is_file():
        raise ConfigError(f"vehicle file {text}: no such file")
    data = load_yaml_file(path, ConfigError, "vehicle file")
    return parse_vehicle(data, where=f"vehicle file {text}", default_name=path.stem)


def parse_vehicle(data: Any, *, where: str = "vehicle", default_name: str = "vehicle",
                  ) -> VehicleParams:
    """Validate a decoded spec-sheet mapping (schema in the module docstring)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: a spec sheet must be a mapping of keys to values")
    allowed = set(_FIELDS) | {"base", "driven_axle"}
    for key in data:
        if key not in allowed:
            raise ConfigError(f"{where}: unknown key '{key}' (allowed: {', '.join(sorted(allowed))})")
    values: dict[str, Any] = {}
    if "base" in data:
        base = data["base"]
        if not isinstance(base, str) or base not in preset_names():
            raise ConfigError(f"{where}: 'base' must be a preset ({', '.join(preset_names())}), "
                              f"got {base!r}")
        values = asdict(get_vehicle(base))
    if "driven_axle" in data:
        if "drive_front_share" in data:
            raise ConfigError(f"{where}: give 'driven_axle' or 'drive_front_share', not both")
        axle = data["driven_axle"]
        if axle not in _DRIVEN_AXLE:
            raise ConfigError(f"{where}: 'driven_axle' must be front|rear|all, got {axle!r}")
        values["drive_front_share"] = _DRIVEN_AXLE[axle]
    for key, value in data.items():
        if key in ("base", "driven_axle"):
            continue
        values[key] = _typed(key, value, where)
    if "name" not in data:
        values["name"] = default_name
    missing = [f.name for f in _FIELDS.values()
               if f.name not in values and f.default is MISSING]
    if missing:
        raise ConfigError(f"{where}: missing key '{missing[0]}' (or give a 'base' preset)")
    try:
        return VehicleParams(**values)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _typed(key: str, value: Any, where: str) -> Any:
    kind = _FIELDS[key].type
    if kind in ("str", str):
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{where}: '{key}' must be a non-empty string, got {value!r}")
        return value
    if kind in ("bool", bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: '{key}' must be true or false, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: '{key}' must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{where}: '{key}' must be finite, got {value!r}")
    return float(value)


def vehicle_to_yaml(params: VehicleParams) -> str:
    """A complete spec-sheet YAML of ``params`` (round-trips through :func:`parse_vehicle`)."""
    return yaml.safe_dump(asdict(params), sort_keys=False)
