"""Build a controller the way the CLI does: :func:`make_controller`.

The wiring that ``dartmpc run`` applies to every controller lives here, so that a caller
building a controller in Python gets the same controller (same start-up, same tube schedule):

1. the track (a :class:`~dartmpc.track.Track`, a built-in name or a file) and the vehicle (a
   ``VehicleParams`` or a preset name) are resolved;
2. the racing line is computed for that vehicle (:func:`plan_racing_line`, or the given one
   is used) and its ``as_reference()`` is the controller's reference line;
3. the identified model parameters come from ``calibration`` (see :func:`identified_mapping`;
   a controller reads only the spec sheet and the calibration);
4. the registered factory (:mod:`dartmpc.control.registry`) builds the controller, which is
   reset with ``seed``.

A controller never reads the plant's true parameters: with ``calibration=None`` the
parameters are *identified* on the vehicle's simulated plant (the paper's experiments,
:mod:`dartmpc.calibration`, run lazily on first use and cached, as the CLI does).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, is_dataclass
from typing import Any

from dartmpc.control import registry
from dartmpc.control.base import Controller


def line_clearance(vehicle) -> dict[str, float]:
    """Racing-line clearance for ``vehicle``: ``w_veh = max(width, 2 k)`` and ``margin = 0.5 k``
    (m), with ``k = min(1, width / 1.6 m)`` the car's size relative to a full-size car (every
    full-size preset: w_veh 2 m, margin 0.5 m; the 1:10 f1tenth car: 0.39 m, 0.10 m); below
    full size also the sampling ``ds = 2.5 k`` and smoothing ``5 k`` (m)."""
    k = min(1.0, float(vehicle.width) / 1.6)
    out = {"w_veh": max(float(vehicle.width), 2.0 * k), "margin": 0.5 * k}
    if k < 1.0:   # a small car on a small circuit: the line's sampling and smoothing scale too
        out |= {"ds": 2.5 * k, "smoothing": 5.0 * k}
    return out


def plan_racing_line(track: Any, vehicle: Any) -> Any:
    """The racing line ``dartmpc run`` computes: minimum curvature on ``track`` for ``vehicle``
    (a VehicleParams, preset name or spec-sheet file) with :func:`line_clearance`."""
    from dartmpc.planning.raceline import compute_racing_line
    from dartmpc.vehicle.spec import load_vehicle

    vehicle = load_vehicle(vehicle)
    return compute_racing_line(track, vehicle=vehicle, **line_clearance(vehicle))


def identified_mapping(calibration: Any, vehicle: Any) -> Mapping:
    """The calibration Mapping (identified ``K_delta``, ``K_p``, ``Cf``, ... and spec-sheet
    values) a factory reads.

    ``calibration``: None (calibrate on dartmpc's simulated plant of ``vehicle``, lazily and
    cached by content hash — :class:`dartmpc.calibration.LazyCalibration`, what ``dartmpc
    run`` uses on its default plant); a path to a calibration file (``dartmpc calibrate
    --out``); a :class:`~dartmpc.calibration.Calibration` or any Mapping of the identified
    values; a dataclass of them (e.g. ``IdentifiedParams``).
    """
    from pathlib import Path

    from dartmpc.calibration import LazyCalibration, load_calibration

    if calibration is None:
        return LazyCalibration(vehicle)
    if isinstance(calibration, (str, Path)):
        return load_calibration(calibration)
    if isinstance(calibration, Mapping):
        return calibration
    if is_dataclass(calibration) and not isinstance(calibration, type):
        return asdict(calibration)
    from dartmpc.errors import ConfigError

    raise ConfigError(f"calibration must be None, a file, a mapping or a dataclass of "
                      f"identified parameters, got {type(calibration).__name__}")


def make_controller(
    name: str = "plan-a",
    *,
    track: Any,
    vehicle: Any = "race-car",
    calibration: Any = None,
    compensation: str = "full",
    actuation_delay: float | str = 0.03,
    compute_delay: str | None = None,
    config: Mapping[str, Any] | None = None,
    racing_line: Any = None,
    seed: int = 0,
    steering_lag: str | None = None,
    actuation_estimator: Mapping[str, Any] | None = None,
    tick: float = 0.01,
) -> Controller:
    """The controller ``name`` exactly as ``dartmpc run`` builds it (module docstring).

    Args:
        name: a registered controller (``plan-a``, ``plan-b``, ``le-only``, ``pure-pursuit``).
        track: a Track, a built-in track name or a track file.
        vehicle: a ``VehicleParams``, a preset name (``race-car``, ...) or a spec-sheet file.
        calibration: the calibration (:func:`identified_mapping`); None = made on the
            vehicle's simulated dartmpc plant, as ``dartmpc run`` does.
        compensation: ``none`` | ``fixed`` | ``computation`` | ``full``.
        actuation_delay: t_a the controller assumes (s), or ``"auto"`` (estimated online,
            :mod:`dartmpc.actuation`).
        compute_delay: the compute-delay spec it runs under (as ``--compute-delay``), or
            None; ``measured`` gives each cycle a wall-clock budget (real-time use).
        config: controller settings (a scenario's ``controller_config``).
        racing_line: a precomputed ``RacingLine`` of ``track`` for ``vehicle`` (None: compute).
        seed: passed to ``controller.reset``.
        steering_lag, actuation_estimator, tick: online actuation estimation
            (:func:`dartmpc.control.registry.make_controller`); ``tick`` is the low-level
            period (s).

    Raises:
        ConfigError / TrackError: unknown controller, mode, vehicle or track.
    """
    from dartmpc.track import load_track
    from dartmpc.vehicle.spec import load_vehicle

    vehicle = load_vehicle(vehicle)
    track = track if hasattr(track, "to_frenet") else load_track(track)
    line = racing_line if racing_line is not None else plan_racing_line(track, vehicle)
    controller = registry.make_controller(
        name, reference=line.as_reference(), racing_line=line, vehicle=vehicle,
        identified=identified_mapping(calibration, vehicle), compensation=compensation,
        compute_delay=compute_delay, actuation_delay=actuation_delay, config=config,
        steering_lag=steering_lag, actuation_estimator=actuation_estimator, tick=tick)
    controller.reset(seed)
    return controller
