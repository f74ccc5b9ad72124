"""dartmpc.plants — the plant protocol and the plants behind it (``--plant SPEC``).

SPEC is ``dartmpc`` (the default: our nonlinear single track with the vehicle's spec sheet,
:class:`dartmpc.vehicle.plant.Plant`) or ``commonroad-MODEL[:SET][,servo=K][,steer_rate=R][,slip_control=0]``
with MODEL ``ks`` | ``st`` | ``std`` | ``mb`` (:mod:`dartmpc.plants.commonroad`, extra
``commonroad``), SET the CommonRoad parameter set (default 2, the BMW 320i), ``servo`` the
steering servo bandwidth (1/s, default 20) and ``steer_rate`` a steering-rate limit (rad/s)
replacing the parameter set's; ``slip_control=0`` (MB only) removes the adapter's ABS and
traction control (:class:`dartmpc.plants.commonroad.WheelSlipControl`). Examples:
``commonroad-std``, ``commonroad-mb:1``, ``commonroad-st:2,steer_rate=0.8``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dartmpc.errors import ConfigError
from dartmpc.plants.base import Plant

DEFAULT_PLANT = "dartmpc"


@dataclass(frozen=True)
class PlantSpec:
    """A parsed plant spec: ``kind`` (``dartmpc`` | ``commonroad``), CommonRoad ``model``,
    ``set_id``, ``servo`` (1/s), ``steer_rate`` (rad/s, None = the set's) and ``slip_control``
    (MB's ABS and traction control, on unless False)."""

    kind: str
    model: str | None = None
    set_id: int | None = None
    servo: float | None = None
    steer_rate: float | None = None
    slip_control: bool = True

    @property
    def text(self) -> str:
        """Canonical spec string (same plant, same string: the calibration cache key)."""
        if self.kind == "dartmpc":
            return "dartmpc"
        out = f"commonroad-{self.model}:{self.set_id}"
        if self.servo is not None:
            out += f",servo={self.servo:g}"
        if self.steer_rate is not None:
            out += f",steer_rate={self.steer_rate:g}"
        if not self.slip_control:
            out += ",slip_control=0"
        return out


def parse_plant(spec: str) -> PlantSpec:
    """Parse a plant SPEC (module docstring) without building it.

    Raises:
        ConfigError: malformed spec, unknown model or option.
    """
    from dartmpc.plants.commonroad import DEFAULT_SET, MODELS, PARAMETER_SETS

    text = str(spec).strip()
    if text == "dartmpc":
        return PlantSpec("dartmpc")
    if not text.startswith("commonroad-"):
        raise ConfigError(f"unknown plant {text!r} (dartmpc, or commonroad-MODEL[:SET] with "
                          f"MODEL in {', '.join(MODELS)})")
    head, *opts = text[len("commonroad-"):].split(",")
    model, _, set_txt = head.partition(":")
    if model not in MODELS:
        raise ConfigError(f"unknown CommonRoad model {model!r} in plant {text!r} "
                          f"(known: {', '.join(MODELS)})")
    try:
        set_id = int(set_txt) if set_txt else DEFAULT_SET
    except ValueError:
        raise ConfigError(f"plant {text!r}: parameter set must be an integer") from None
    if set_id not in PARAMETER_SETS:
        raise ConfigError(f"plant {text!r}: parameter set must be one of {PARAMETER_SETS}")
    kw: dict[str, float] = {}
    slip_control = True
    for opt in opts:
        key, _, val = opt.partition("=")
        if key == "slip_control":
            if val not in ("0", "1"):
                raise ConfigError(f"plant {text!r}: option slip_control must be 0 or 1")
            if model != "mb":
                raise ConfigError(f"plant {text!r}: slip_control is an option of the MB model")
            slip_control = val == "1"
            continue
        if key not in ("servo", "steer_rate"):
            raise ConfigError(f"plant {text!r}: unknown option {key!r} "
                              "(servo, steer_rate, slip_control)")
        try:
            kw[key] = float(val)
        except ValueError:
            raise ConfigError(f"plant {text!r}: option {key} needs a number") from None
        if not kw[key] > 0:
            raise ConfigError(f"plant {text!r}: option {key} must be > 0")
    return PlantSpec("commonroad", model, set_id, kw.get("servo"), kw.get("steer_rate"),
                     slip_control)


def make_plant(spec: str | PlantSpec, vehicle, *, dt: float = 0.002, noise=None,
               rng: np.random.Generator | None = None) -> Plant:
    """Build the plant ``spec``; ``vehicle`` (VehicleParams) parameterises the ``dartmpc``
    plant. Process ``noise`` (:class:`dartmpc.vehicle.plant.ProcessNoise`) is a feature of the
    ``dartmpc`` plant only.

    Raises:
        ConfigError: bad spec, missing extra, noise on a plant without it.
    """
    ps = spec if isinstance(spec, PlantSpec) else parse_plant(spec)
    if ps.kind == "dartmpc":
        from dartmpc.vehicle.plant import Plant as SingleTrack

        return SingleTrack(vehicle, dt=dt, noise=noise, rng=rng)
    if noise is not None and (noise.ax or noise.ay or noise.yaw):
        raise ConfigError(f"process noise is a feature of the dartmpc plant, not {ps.text}")
    from dartmpc.plants.commonroad import DEFAULT_SERVO, CommonRoadPlant

    return CommonRoadPlant(ps.model, ps.set_id, dt=dt,
                           servo=DEFAULT_SERVO if ps.servo is None else ps.servo,
                           steer_rate=ps.steer_rate, slip_control=ps.slip_control)


__all__ = ["DEFAULT_PLANT", "Plant", "PlantSpec", "make_plant", "parse_plant"]
